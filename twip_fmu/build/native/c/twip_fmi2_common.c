/* The FMI 2.0 functions and helpers the native plants' adapters share: compiled into each
   adapter's translation unit (twip_fmi2.c, twip_motor_fmi2.c include it last), after the hooks
   twip_fmi2_common.h declares. See twip_fmi2_common.h for the contract, the adapters for what
   each FMU adds.

   This file holds the model's state, the checks of values and the life cycle (instantiation
   to fmi2Reset); it includes the rest of the core by concern, each part once and in this
   order, since a part uses what the ones before it define:
   - twip_fmi2_messages.c: the messages and the refusals every call shares;
   - twip_fmi2_values.c: the get and set calls;
   - twip_fmi2_fmu_state.c: the FMU state, its checks and its serialized form;
   - twip_fmi2_me_cs.c: the Model Exchange calls and fmi2DoStep;
   - twip_fmi2_optional.c (shared with the native controller): the optional and status calls.
   The parts are no translation units of their own (each refuses to compile alone): the
   builders copy them into sources/ and list only the adapter in SourceFiles. */
#include "twip_fmi2_common.h"
#define TWIP_FMI2_COMMON_C /* the parts below check that they are included from here */

static const char *const PHASE_NAME[PHASE_COUNT] = {
    "instantiated", "initialization mode", "step mode", "event mode", "continuous-time mode",
    "terminated",
};

static const char *const CATEGORY[CATEGORY_COUNT] = {
    "logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal", "logAll",
};

static const char STATE_MAGIC[8] = TWIP_STATE_MAGIC;

#include "twip_fmi2_messages.c"

/* -- the model's state --------------------------------------------------------------------- */

static void set_time(model_state *s, double t)
{
    s->time = t;
    /* Masters compute communication points in their own arithmetic: accept round-off. */
    s->time_slack = 1e-9 * (t > 1.0 ? t : (t < -1.0 ? -t : 1.0));
}

static void start_values(model_state *s)
{
    int vr, i;
    memset(s, 0, sizeof *s);
    format(s->guid, sizeof s->guid, "%s", TWIP_GUID);
    for (vr = 0; vr < TWIP_N_VARIABLES; ++vr) {
        const twip_variable *v = &twip_variables[vr];
        if (v->kind == TWIP_PARAMETER || v->kind == TWIP_INPUT) s->values[vr] = v->start;
        if (v->kind == TWIP_STATE) s->y[v->index] = v->start;
    }
    s->tolerance = TWIP_DEFAULT_TOLERANCE;
    set_time(s, 0.0);
    twip_solver_init(&s->solver, TWIP_DEFAULT_TOLERANCE);
    for (i = 0; i < TWIP_N_INPUTS; ++i) s->rhs_inputs[i] = NAN; /* never equal: rebind */
    adapter_start_values(s);
    s->phase = PHASE_INSTANTIATED;
    twip_coefficients(s->values, s->k);
}

static void inputs(const model_state *s, double *u)
{
    int i;
    for (i = 0; i < TWIP_N_INPUTS; ++i) u[i] = s->values[twip_input_vr[i]];
}

/* The body lies on the ground: phi at exactly +-pi/2, every speed zero. */
static void rest_on_ground(model_state *s)
{
    int i;
    s->fallen = 1;
    s->y[TWIP_PHI] = copysign(HALF_PI, s->y[TWIP_PHI]);
    for (i = 0; i < TWIP_N_SPEEDS; ++i) s->y[twip_speeds[i]] = 0.0;
}

static void derivatives(const model_state *s, double *dy)
{
    double u[TWIP_N_INPUTS];
    if (s->fallen) {
        memset(dy, 0, TWIP_N_STATES * sizeof *dy);
        return;
    }
    inputs(s, u);
    twip_derivatives(s->k, s->y, u, dy);
}

/* The table's row of the state y[index]. */
static const twip_variable *state_variable(int index)
{
    int vr;
    for (vr = 0; vr < TWIP_N_VARIABLES; ++vr) {
        if (twip_variables[vr].kind == TWIP_STATE && twip_variables[vr].index == index) break;
    }
    return &twip_variables[vr < TWIP_N_VARIABLES ? vr : 0];
}

/* Appends to out what makes the equations overflow at the state y: the derivatives that are not
   finite there, and the variables of extreme magnitude (beyond 1e100 or below 1e-100), or if
   none is and with_largest, the largest. Off the hot path: only a failure calls it. */
static void explain(const model_state *s, const double *y, int with_largest, char *out,
                    size_t size)
{
    double u[TWIP_N_INPUTS], dy[TWIP_N_STATES], k[TWIP_N_COEFFICIENTS], largest = -1.0;
    char text[32];
    int vr, i, listed = 0, largest_vr = -1, coefficients_finite = 1;
    twip_coefficients(s->values, k);
    for (i = 0; i < TWIP_N_COEFFICIENTS; ++i) coefficients_finite &= isfinite(k[i]) != 0;
    if (!coefficients_finite) append(out, size, "; the parameters overflow the equations");
    inputs(s, u);
    twip_derivatives(k, y, u, dy);
    for (vr = 0; vr < TWIP_N_VARIABLES; ++vr) {
        const twip_variable *v = &twip_variables[vr];
        if (v->kind != TWIP_DERIVATIVE || isfinite(dy[v->index])) continue;
        repr(dy[v->index], text, sizeof text);
        append(out, size, "%s %s = %s", listed++ ? "," : "; not finite:", v->name, text);
    }
    listed = 0;
    for (vr = 0; vr < TWIP_N_VARIABLES; ++vr) {
        const twip_variable *v = &twip_variables[vr];
        double value, magnitude;
        if (v->kind == TWIP_PARAMETER || v->kind == TWIP_INPUT) {
            value = s->values[vr];
        } else if (v->kind == TWIP_STATE) {
            value = y[v->index];
        } else {
            continue;
        }
        magnitude = fabs(value);
        if (!(magnitude <= largest)) {
            largest = magnitude;
            largest_vr = vr;
        }
        if (!(magnitude <= 1e100) || (magnitude > 0.0 && magnitude < 1e-100)) {
            repr(value, text, sizeof text);
            append(out, size, "%s %s = %s [%s]", listed++ ? "," : "; extreme values:",
                   v->name, text, v->unit);
        }
    }
    if (listed == 0 && largest_vr >= 0 && with_largest) {
        const twip_variable *v = &twip_variables[largest_vr];
        repr(v->kind == TWIP_STATE ? y[v->index] : s->values[largest_vr], text, sizeof text);
        append(out, size, "; the largest value: %s = %s [%s]", v->name, text, v->unit);
    }
}

/* Logs that an output computed at the state y is not finite; fmi2Error. A read changes nothing:
   the instance is not failed by it. */
static fmi2Status not_finite(const instance *m, const char *caller, const twip_variable *v,
                             double value, const double *y)
{
    char message[TWIP_MESSAGE_SIZE], text[32], time[32];
    repr(value, text, sizeof text);
    repr(m->s.time, time, sizeof time);
    format(message, sizeof message, "%s: %s = %s is not finite at t = %s", caller, v->name,
           text, time);
    explain(&m->s, y, 1, message, sizeof message);
    log_message(m, fmi2Error, message);
    return fmi2Error;
}

/* -- checks, as twip_fmu/slave.py and twip_fmu/variables.py make them --------------------- */

/* 1 if v can be set now; else 0 with the reason in why. */
static int settable(const instance *m, const twip_variable *v, char *why, size_t size)
{
    const int before_exit = m->s.phase == PHASE_INSTANTIATED
                            || m->s.phase == PHASE_INITIALIZATION;
    switch (v->kind) {
    case TWIP_INPUT:
        if (m->s.phase != PHASE_TERMINATED) return 1;
        format(why, size, "%s: the instance is terminated", v->name);
        return 0;
    case TWIP_PARAMETER:
    case TWIP_STATE:
        if (before_exit) return 1;
        format(why, size, "%s can only be set before exitInitializationMode (it is %s); the "
               "instance is in %s", v->name,
               v->kind == TWIP_PARAMETER ? "a fixed parameter" : "a state",
               PHASE_NAME[m->s.phase]);
        return 0;
    case TWIP_DERIVATIVE:
        format(why, size, "%s is a state derivative and cannot be set", v->name);
        return 0;
    default:
        format(why, size, "%s is a calculated output and cannot be set", v->name);
        return 0;
    }
}

/* 1 if value is in the variable's range; else 0 with the reason in why. */
static int valid(const twip_variable *v, double value, char *why, size_t size)
{
    char text[32];
    const int finite = isfinite(value);
    const int low_bad = v->has_min && (v->min_exclusive ? value <= v->min : value < v->min);
    const int high_bad = v->has_max && value > v->max;
    const int whole = !is_integer(v) || (value == floor(value) && fabs(value) <= 2147483647.0);
    if (finite && whole && !low_bad && !high_bad) return 1; /* the hot path: every step */
    repr(value, text, sizeof text);
    /* Python prints an Integer's value as an int: 4096, not 4096.0. */
    if (finite && whole && is_integer(v)) format(text, sizeof text, "%.0f", value);
    if (finite && !whole) {
        format(why, size, "%s = %s is not a 32-bit integer; valid: %s", v->name, text,
               v->valid_range);
    } else if (!finite) {
        format(why, size, "%s = %s is not a finite number; valid: %s", v->name, text,
               v->valid_range);
    } else {
        format(why, size, "%s = %s [%s] is out of range; valid: %s", v->name, text, v->unit,
               v->valid_range);
    }
    return 0;
}

/* -- common functions ---------------------------------------------------------------------- */

static int acceptable(const instance *m, const model_state *s, const char *caller);

static int model_state_acceptable(const void *owner, const void *state, const char *caller)
{
    return acceptable((const instance *)owner, (const model_state *)state, caller);
}

/* The state an instance serializes unless the FMI 3.0 adapter gives it its own. */
static const state_kind MODEL_STATE = {STATE_MAGIC, sizeof(model_state), model_state_acceptable};

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    instance *m = (instance *)c;
    size_t i;
    int j;
    unsigned enabled = 0;
    char message[TWIP_MESSAGE_SIZE];
    if (m == NULL) return fmi2Error;
    if (nCategories > 0 && categories == NULL) {
        log_message(m, fmi2Error, "setDebugLogging: categories is NULL");
        return fmi2Error;
    }
    for (i = 0; i < nCategories; ++i) {
        for (j = 0; j < CATEGORY_COUNT; ++j) {
            if (categories[i] != NULL && strcmp(categories[i], CATEGORY[j]) == 0) break;
        }
        if (j == CATEGORY_COUNT) {
            format(message, sizeof message, "setDebugLogging: unknown log category %s; valid: "
                   "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal, logAll",
                   categories[i] != NULL ? categories[i] : "(NULL)");
            log_message(m, fmi2Error, message);
            return fmi2Error;
        }
        enabled |= 1u << j;
    }
    m->logging_on = loggingOn != fmi2False;
    m->categories = nCategories == 0 ? ALL_CATEGORIES : enabled;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    instance *m;
    char message[TWIP_MESSAGE_SIZE];
    const char *name = instanceName != NULL ? instanceName : "";
    (void)fmuResourceLocation; /* the model needs no resources */
    (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        if (functions != NULL && functions->logger != NULL) {
            emit(functions, name, fmi2Error, CATEGORY[CAT_ERROR],
                 "fmi2Instantiate: allocateMemory and freeMemory are required");
        }
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, TWIP_GUID) != 0) {
        if (functions->logger != NULL) {
            format(message, sizeof message, "fmi2Instantiate: GUID %s is not this FMU's, %s",
                   fmuGUID != NULL ? fmuGUID : "(NULL)", TWIP_GUID);
            emit(functions, name, fmi2Error, CATEGORY[CAT_ERROR], message);
        }
        return NULL;
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        if (functions->logger != NULL) {
            emit(functions, name, fmi2Error, CATEGORY[CAT_ERROR],
                 "fmi2Instantiate: fmuType is neither fmi2ModelExchange nor fmi2CoSimulation");
        }
        return NULL;
    }
    /* allocateMemory zeroes, as calloc does (FMI 2.0): no byte of an instance is undefined. */
    m = (instance *)functions->allocateMemory(1, sizeof *m);
    if (m == NULL) return NULL;
    m->name = (char *)functions->allocateMemory(strlen(name) + 1, 1);
    if (m->name == NULL) {
        functions->freeMemory(m);
        return NULL;
    }
    memcpy(m->name, name, strlen(name) + 1);
    m->cb = *functions;
    m->logging_on = loggingOn != fmi2False;
    m->categories = ALL_CATEGORIES;
    m->state = &MODEL_STATE;
    m->state_owner = m;
    start_values(&m->s);
    m->s.type = fmuType;
    return m;
}

void fmi2FreeInstance(fmi2Component c)
{
    instance *m = (instance *)c;
    fmi2CallbackFreeMemory release;
    if (m == NULL) return;
    release = m->cb.freeMemory;
    release(m->name);
    release(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    instance *m = (instance *)c;
    char message[TWIP_MESSAGE_SIZE], text[32];
    (void)stopTimeDefined; /* the model runs for as long as it is stepped */
    (void)stopTime;
    if (m == NULL || out_of_phase(m, "setupExperiment", PHASE_INSTANTIATED)) return fmi2Error;
    if (not_finite_time(m, "setupExperiment: startTime", startTime)) return fmi2Error;
    set_time(&m->s, startTime);
    if (toleranceDefined) {
        if (isfinite(tolerance) && tolerance >= TWIP_MIN_TOLERANCE && tolerance < 1.0) {
            m->s.tolerance = tolerance;
        } else if (isfinite(tolerance) && tolerance > 0.0 && tolerance < 1.0) {
            /* Below it the error test asks for less than the round-off of a step: every step
               is rejected until the step size underflows. */
            repr(tolerance, text, sizeof text);
            format(message, sizeof message, "setupExperiment: tolerance = %s is below %g, the "
                   "smallest DOP853 can honour in double precision; using %g", text,
                   TWIP_MIN_TOLERANCE, TWIP_MIN_TOLERANCE);
            m->s.tolerance = TWIP_MIN_TOLERANCE;
            log_message(m, fmi2Warning, message);
            return fmi2Warning;
        } else {
            repr(tolerance, text, sizeof text);
            format(message, sizeof message, "setupExperiment: tolerance = %s ignored (valid: 0 "
                   "< tolerance < 1); using %g", text, TWIP_DEFAULT_TOLERANCE);
            log_message(m, fmi2Warning, message);
            return fmi2Warning;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    instance *m = (instance *)c;
    if (m == NULL || out_of_phase(m, "enterInitializationMode", PHASE_INSTANTIATED))
        return fmi2Error;
    m->s.phase = PHASE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    instance *m = (instance *)c;
    int i;
    if (m == NULL || out_of_phase(m, "exitInitializationMode", PHASE_INITIALIZATION))
        return fmi2Error;
    twip_coefficients(m->s.values, m->s.k);
    for (i = 0; i < TWIP_N_INPUTS; ++i) m->s.rhs_inputs[i] = NAN;
    twip_solver_init(&m->s.solver, m->s.tolerance);
    adapter_initial_state(&m->s);
    if (fabs(m->s.y[TWIP_PHI]) >= HALF_PI) rest_on_ground(&m->s);
    twip_solver_start(&m->s.solver, m->s.time, m->s.y);
    m->s.phase = m->s.type == fmi2CoSimulation ? PHASE_STEP : PHASE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    instance *m = (instance *)c;
    if (m == NULL) return fmi2Error;
    m->s.phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    instance *m = (instance *)c;
    int type;
    if (m == NULL) return fmi2Error;
    type = m->s.type;
    start_values(&m->s);
    m->s.type = type;
    return fmi2OK;
}

#include "twip_fmi2_values.c"
#include "twip_fmi2_fmu_state.c"
#include "twip_fmi2_me_cs.c"

static fmi2Status refuse_optional(fmi2Component c, fmi2Status status, const char *text)
{
    return refuse_call(c, status, text);
}

/* The time the last step ended at: doStep fails as a whole, so that is the state's time. */
static double last_successful_time(fmi2Component c) { return ((const instance *)c)->s.time; }

#include "twip_fmi2_optional.c"
