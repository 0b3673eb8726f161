/* DOP853 driver: a port of twip_fmu/integrator.py (class Dop853). Comparisons and min/max are
   written as the Python code evaluates them (Python's max(a, b) is b only if b > a), so that
   both FMUs make the same step-size decisions. */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "twip_solver.h"

#define HALF_PI 1.5707963267948966

static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

/* integrator.py's _SCAN_BELOW and _flushed: an accepted step whose error norm is this small sets
   the components of its state, derivative and dense output below the smallest normal double to
   0 (arithmetic on subnormal numbers is slow: a plant held at rest ran 4 times slower a step). */
#define SCAN_BELOW 1e-250

static void flush(double *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (fabs(v[i]) < DBL_MIN) v[i] = 0.0; /* NaN compares false and stays */
    }
}

static double fall_event(const double *y)
{
    return fabs(y[TWIP_PHI]) - HALF_PI;
}

void twip_solver_init(twip_solver *s, double tolerance)
{
    memset(s, 0, sizeof *s);
    s->rtol = tolerance;
    s->atol = tolerance;
    s->h_max = TWIP_DOP853_H_MAX;
    s->err_prev = 1e-4;
}

void twip_solver_start(twip_solver *s, double t, const double *y)
{
    s->t = t;
    memcpy(s->y, y, sizeof s->y);
    s->has_h = 0.0;
    s->has_event = 0.0;
    s->err_prev = 1e-4;
    s->just_rejected = 0.0;
    s->has_key = 0.0;
    s->has_k = 0.0;
    s->has_segment = 0.0;
}

/* Hairer's starting-step heuristic: h ~ 0.01 |y| / |y'| in the error norm. */
static double initial_step(const twip_solver *s, const double *y, const double *k1)
{
    double d0 = 0.0, d1 = 0.0, h0;
    int i;
    for (i = 0; i < TWIP_N_STATES; ++i) {
        const double scale = s->atol + s->rtol * fabs(y[i]);
        d0 += (y[i] / scale) * (y[i] / scale);
        d1 += (k1[i] / scale) * (k1[i] / scale);
    }
    d0 = sqrt(d0 / TWIP_N_STATES);
    d1 = sqrt(d1 / TWIP_N_STATES);
    h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    return py_min(h0, s->h_max);
}

static void segment_at(const twip_solver *s, double t, double *out)
{
    twip_dop853_evaluate((const double (*)[TWIP_DOP853_ROWS])s->rows,
                         (t - s->segment_t0) / s->segment_h, out);
}

/* Root of the fall event along the step from y, by Illinois regula falsi on the step size:
   re-stepping the same formula with a shorter step is as accurate as the step itself, which an
   interpolant would not quite be. Leaves the located step's end in y_hi and its stages in k. */
static double locate(const twip_solver *s, const twip_rhs *f, const double *y, double h,
                     double *y_hi, twip_stages k)
{
    double lo = 0.0, g_lo = fall_event(y);
    double hi = h, g_hi = fall_event(y_hi);
    double y_mid[TWIP_N_STATES];
    double k0[TWIP_N_STATES];
    int side = 0, iteration;
    memcpy(k0, k[0], sizeof k0);
    for (iteration = 0; iteration < 100; ++iteration) {
        double mid, g_mid;
        if (hi - lo <= 1e-13) break;
        mid = (lo * g_hi - hi * g_lo) / (g_hi - g_lo);
        if (!(lo < mid && mid < hi)) mid = 0.5 * (lo + hi);
        memcpy(k[0], k0, sizeof k0);
        twip_dop853_step(f, y, mid, s->atol, s->rtol, y_mid, k);
        g_mid = fall_event(y_mid);
        if (g_mid >= 0.0) {
            hi = mid;
            memcpy(y_hi, y_mid, sizeof y_mid);
            g_hi = g_mid;
            if (side == 1) g_lo *= 0.5;
            side = 1;
        } else {
            lo = mid;
            g_lo = g_mid;
            if (side == -1) g_hi *= 0.5;
            side = -1;
        }
    }
    memcpy(k[0], k0, sizeof k0);
    twip_dop853_step(f, y, hi, s->atol, s->rtol, y_hi, k);
    return hi;
}

int twip_solver_advance(twip_solver *s, const twip_rhs *f, double rhs_id, double t_start,
                        double t_end, int with_event, double *out, char *error,
                        size_t error_size)
{
    twip_stages k;
    int landing, tiny, attempts = 0;
    if (s->has_key && s->key == rhs_id && t_end < s->t && s->has_segment) {
        segment_at(s, t_end, out); /* the hot path: answered by the step already taken */
        return 0;
    }
    if (s->has_event && t_end >= s->event_time) {
        memcpy(out, s->y, sizeof s->y);
        return 0;
    }
    landing = !(s->has_key && s->key == rhs_id);
    if (landing) {
        if (t_start < s->t && s->has_segment) {
            /* The last step ran ahead with the old right-hand side: restart from the state at
               t_start, which the previous call returned from the same dense output. */
            double y[TWIP_N_STATES];
            segment_at(s, t_start, y);
            s->t = t_start;
            memcpy(s->y, y, sizeof y);
            s->has_event = 0.0;
        }
        s->has_key = 1.0;
        s->key = rhs_id;
        s->has_k = 0.0;
        s->has_segment = 0.0;
    }
    while (s->t < t_end && !s->has_event) {
        double y_new[TWIP_N_STATES];
        double h, e, remaining;
        int fired, i;
        if (++attempts > TWIP_MAX_STEP_ATTEMPTS) {
            snprintf(error, error_size, "more than %d step attempts in one call: the "
                     "solution needs steps far below the communication step",
                     TWIP_MAX_STEP_ATTEMPTS);
            return TWIP_SOLVER_BUDGET;
        }
        if (s->has_k) {
            memcpy(k[0], s->k, sizeof s->k);
        } else {
            twip_derivatives(f->k, s->y, f->u, k[0]);
        }
        if (!s->has_h) {
            s->h = initial_step(s, s->y, k[0]);
            s->has_h = 1.0;
        }
        /* NaN, 0 or negative (an overflowing starting step, or restored that way) would never
           advance t, and NaN passes no comparison below. */
        if (!(s->h > 0.0)) {
            snprintf(error, error_size, "no starting step size can be computed (the "
                     "derivatives or their norm overflow)");
            s->has_h = 0.0; /* no step size rather than an impossible one */
            return TWIP_SOLVER_NOT_FINITE;
        }
        remaining = t_end - s->t;
        if (landing && s->h >= remaining * 0.99) {
            h = remaining; /* land exactly on t_end; stretch a little rather than leave a sliver */
        } else {
            h = py_min(s->h, s->h_max);
        }
        e = twip_dop853_step(f, s->y, h, s->atol, s->rtol, y_new, k);
        if (!(e <= 1.0)) { /* also catches NaN */
            double factor;
            if (!isfinite(e)) {
                /* An overflow in the equations: a smaller step does not cure huge values. */
                snprintf(error, error_size, "the error estimate is %s: the equations "
                         "overflow", isnan(e) ? "nan" : "inf");
                return TWIP_SOLVER_NOT_FINITE;
            }
            factor = TWIP_DOP853_SAFETY * pow(e, -TWIP_DOP853_EXPONENT);
            s->rejected += 1.0;
            s->h = h * py_max(TWIP_DOP853_FAC_MIN, factor);
            memcpy(s->k, k[0], sizeof s->k);
            s->has_k = 1.0;
            s->just_rejected = 1.0;
            if (s->h < 1e-14 * py_max(1.0, fabs(s->t))) {
                snprintf(error, error_size, "step size underflow: the solution is not smooth");
                return TWIP_SOLVER_UNDERFLOW;
            }
            continue;
        }
        /* A state that overflows within an accepted step (its error is measured relative to
           itself, so inf passes) must not become the answer. */
        for (i = 0; i < TWIP_N_STATES; ++i) {
            if (!isfinite(y_new[i])) {
                snprintf(error, error_size, "a state overflows within a step");
                return TWIP_SOLVER_NOT_FINITE;
            }
        }
        s->steps += 1.0;
        fired = with_event && fall_event(y_new) >= 0.0;
        if (fired) h = locate(s, f, s->y, h, y_new, k);
        tiny = e < SCAN_BELOW;
        if (tiny) flush(y_new, TWIP_N_STATES);
        if (!landing) {
            twip_dop853_dense(f, s->y, y_new, h, k, s->rows);
            if (tiny) flush(&s->rows[0][0], TWIP_N_STATES * TWIP_DOP853_ROWS);
            s->segment_t0 = s->t;
            s->segment_h = h;
            s->has_segment = 1.0;
        }
        s->t = h == remaining ? t_end : s->t + h;
        memcpy(s->y, y_new, sizeof y_new);
        memcpy(s->k, k[TWIP_DOP853_F_NEW], sizeof s->k);
        if (tiny) flush(s->k, TWIP_N_STATES);
        s->has_k = 1.0;
        if (fired) {
            s->event_time = s->t;
            s->has_event = 1.0;
            break;
        }
        if (!(h == remaining && h < s->h)) {
            /* A step cut short to land on t_end says nothing about the next step's size. */
            double factor, growth;
            e = py_max(e, 1e-10);
            factor = TWIP_DOP853_SAFETY * pow(e, -TWIP_DOP853_ALPHA)
                     * pow(s->err_prev, TWIP_DOP853_BETA);
            growth = s->just_rejected ? 1.0 : TWIP_DOP853_FAC_MAX;
            s->h = py_min(s->h_max, h * py_min(growth, py_max(TWIP_DOP853_FAC_MIN, factor)));
            s->err_prev = py_max(e, 1e-4);
        }
        s->just_rejected = 0.0;
    }
    if (t_end >= s->t) {
        memcpy(out, s->y, sizeof s->y); /* landed, or the event fired before t_end */
    } else {
        segment_at(s, t_end, out);
    }
    return 0;
}
