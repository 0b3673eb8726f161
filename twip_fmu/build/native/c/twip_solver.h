/* Adaptive DOP853 with dense output, PI step-size control and a terminal event: the native FMU's
   solver, a port of twip_fmu/integrator.py (class Dop853) step for step, so that both FMUs take
   the same steps and agree to round-off. The method's arithmetic (one step, its dense output) is
   generated from the tableau into twip_dop853.c.

   The solver holds a node (t, y) at the end of its last step. While the right-hand side stays the
   same (the same rhs_id) it steps past the requested time and answers from the dense output of
   the step that covers it; when a new right-hand side arrives (the held inputs changed) it
   restarts from the state at the start of the request and lands its steps on the requested end.

   Plain data, no pointers: an FMU state copies it with memcpy. */
#ifndef TWIP_SOLVER_H
#define TWIP_SOLVER_H

#include <stddef.h>

#include "twip_dop853.h"

typedef struct {
    double rtol, atol, h_max;
    double h;                  /* proposed next step, valid if has_h */
    double t;                  /* the node */
    double y[TWIP_N_STATES];
    double err_prev;           /* the PI controller's memory */
    double event_time;         /* valid if has_event */
    double k[TWIP_N_STATES];   /* f(y) for the current right-hand side, valid if has_k */
    double segment_t0, segment_h;
    double rows[TWIP_N_STATES][TWIP_DOP853_ROWS]; /* dense output, valid if has_segment */
    double key;                /* rhs_id of the right-hand side in use; valid if has_key */
    double steps, rejected;    /* counters (doubles: the struct is all doubles, no padding) */
    double has_h, has_event, has_k, has_segment, has_key, just_rejected; /* 0 or 1 */
} twip_solver;

enum {
    TWIP_SOLVER_OK = 0,
    TWIP_SOLVER_UNDERFLOW = -1,  /* the step size fell below the round-off of t */
    TWIP_SOLVER_NOT_FINITE = -2, /* the derivatives, the error estimate or a state overflowed */
    TWIP_SOLVER_BUDGET = -3      /* more than TWIP_MAX_STEP_ATTEMPTS steps in one call */
};

/* A solver with tolerances rtol = atol and no history. */
void twip_solver_init(twip_solver *s, double tolerance);
/* Forget all history and start from y at t. */
void twip_solver_start(twip_solver *s, double t, const double *y);
/* The state at t_end (into out), integrating from the state at t_start, which must lie within
   the last step taken. rhs_id identifies the right-hand side f: equal ids, equal f. With
   with_event, integration stops where |phi| reaches pi/2, located to ~1e-13 s: event_time then
   holds the time, and once t_end reaches it, the node (at the root) is the answer.
   Returns 0, or one of the failures below with a message in error (the time, the step size):
   the work of one call is bounded by TWIP_MAX_STEP_ATTEMPTS steps. On failure out is not
   written; the solver may have moved on and must be restarted (or restored) before reuse. */
int twip_solver_advance(twip_solver *s, const twip_rhs *f, double rhs_id, double t_start,
                        double t_end, int with_event, double *out, char *error,
                        size_t error_size);

#endif
