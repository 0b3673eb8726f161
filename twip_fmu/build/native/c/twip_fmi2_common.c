/* The FMI 2.0 functions and helpers the native plants' adapters share: compiled into each
   adapter's translation unit (twip_fmi2.c, twip_motor_fmi2.c include it last), after the hooks
   twip_fmi2_common.h declares. See twip_fmi2_common.h for the contract, the adapters for what
   each FMU adds. */
#include "twip_fmi2_common.h"

static const char *const PHASE_NAME[PHASE_COUNT] = {
    "instantiated", "initialization mode", "step mode", "event mode", "continuous-time mode",
    "terminated",
};

static const char *const CATEGORY[CATEGORY_COUNT] = {
    "logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal", "logAll",
};

static const char STATE_MAGIC[8] = TWIP_STATE_MAGIC;

/* -- messages ------------------------------------------------------------------------------ */

/* v as Python's repr writes it: the shortest digits that read back as v, in fixed notation for
   decimal exponents -4 to 15, else d.ddde+XX. The Python FMU's messages print numbers so. */
static void repr(double v, char *out, size_t size)
{
    char buf[40], digits[24];
    int precision, exponent = 0, n = 0, i, at;
    const char *p;
    char *end = out + size - 1, *o = out;
    if (size == 0) return;
    if (isnan(v)) { snprintf(out, size, "nan"); return; }
    if (isinf(v)) { snprintf(out, size, v > 0 ? "inf" : "-inf"); return; }
    if (v == 0.0) { snprintf(out, size, signbit(v) ? "-0.0" : "0.0"); return; }
    for (precision = 0; precision < 17; ++precision) {
        snprintf(buf, sizeof buf, "%.*e", precision, v);
        if (strtod(buf, NULL) == v) break;
    }
    /* Digits before the exponent, whatever the locale's decimal separator. */
    for (p = buf; *p && *p != 'e' && *p != 'E'; ++p) {
        if (*p >= '0' && *p <= '9' && n < (int)sizeof digits - 1) digits[n++] = *p;
    }
    if (*p) exponent = atoi(p + 1);
    while (n > 1 && digits[n - 1] == '0') --n;
    digits[n] = '\0';
#define PUT(ch) do { if (o < end) *o++ = (ch); } while (0)
    if (v < 0) PUT('-');
    if (exponent >= -4 && exponent < 16) {
        if (exponent >= 0) {
            for (i = 0; i <= exponent; ++i) PUT(i < n ? digits[i] : '0');
            PUT('.');
            if (n > exponent + 1) {
                for (i = exponent + 1; i < n; ++i) PUT(digits[i]);
            } else {
                PUT('0');
            }
        } else {
            PUT('0');
            PUT('.');
            for (i = 0; i < -exponent - 1; ++i) PUT('0');
            for (i = 0; i < n; ++i) PUT(digits[i]);
        }
    } else {
        PUT(digits[0]);
        if (n > 1) {
            PUT('.');
            for (i = 1; i < n; ++i) PUT(digits[i]);
        }
        PUT('e');
        PUT(exponent < 0 ? '-' : '+');
        at = exponent < 0 ? -exponent : exponent;
        if (at >= 100) PUT((char)('0' + at / 100));
        PUT((char)('0' + at / 10 % 10));
        PUT((char)('0' + at % 10));
    }
#undef PUT
    *o = '\0';
}

static void format(char *out, size_t size, const char *fmt, ...)
{
    va_list args;
    va_start(args, fmt);
    vsnprintf(out, size, fmt, args);
    va_end(args);
}

/* format, after what out already holds (truncated at size). */
static void append(char *out, size_t size, const char *fmt, ...)
{
    va_list args;
    const size_t used = strlen(out);
    if (used + 1 >= size) return;
    va_start(args, fmt);
    vsnprintf(out + used, size - used, fmt, args);
    va_end(args);
}

static void emit(const fmi2CallbackFunctions *cb, fmi2String name, fmi2Status status,
                 const char *category, const char *text)
{
    /* FMI 2.0's logger takes a printf format: a "%" in the text must not read stray
       arguments. The messages come from this file, the variable table and numbers; only a
       category name passed by the host could carry one. */
    char escaped[2 * TWIP_MESSAGE_SIZE];
    size_t i = 0;
    for (; *text && i + 2 < sizeof escaped; ++text) {
        if (*text == '%') escaped[i++] = '%';
        escaped[i++] = *text;
    }
    escaped[i] = '\0';
    cb->logger(cb->componentEnvironment, name, status, category, escaped);
}

static void log_message(const instance *m, fmi2Status status, const char *text)
{
    int category;
    switch (status) {
    case fmi2Warning: category = CAT_WARNING; break;
    case fmi2Discard: category = CAT_DISCARD; break;
    case fmi2Error: category = CAT_ERROR; break;
    case fmi2Fatal: category = CAT_FATAL; break;
    default: category = CAT_ALL; break;
    }
    if (m->cb.logger == NULL) return;
    if (status == fmi2OK || status == fmi2Pending || status == fmi2Discard) {
        if (!m->logging_on || !(m->categories & (1u << category))) return;
    }
    emit(&m->cb, m->name, status, CATEGORY[category], text);
}

/* The instance is failed from now on; the first reason is the one every refusal repeats. */
static void reject(instance *m, const char *message)
{
    if (!m->s.failed) {
        m->s.failed = 1;
        format(m->s.failure, sizeof m->s.failure, "%s", message);
    }
    log_message(m, fmi2Error, message);
}

/* A call this FMU does not provide: text logged with status, which the call returns (fmi2Error
   without an instance to log to). */
static fmi2Status refuse_call(fmi2Component c, fmi2Status status, const char *text)
{
    if (c == NULL) return fmi2Error;
    log_message((const instance *)c, status, text);
    return status;
}

/* Each of the nvr value references refused by call ("getString:", "setString rejected:"): the
   FMU has no variable of the type. A get is an error logged, a set a rejected value (the
   instance is failed, as by any rejected value); fmi2Error unless nvr is 0. No instance or no
   value references: fmi2Error, nothing logged. */
static fmi2Status none_of_type(fmi2Component c, const char *call, const fmi2ValueReference vr[],
                               size_t nvr, const char *type)
{
    instance *m = (instance *)c;
    char message[TWIP_MESSAGE_SIZE];
    const int rejects = strncmp(call, "set", 3) == 0;
    size_t i;
    if (m == NULL || (nvr > 0 && vr == NULL)) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        format(message, sizeof message, "%s value reference %u: this FMU has no %s", call, vr[i],
               type);
        if (rejects) {
            reject(m, message);
        } else {
            log_message(m, fmi2Error, message);
        }
    }
    return nvr > 0 ? fmi2Error : fmi2OK;
}

/* 0 if the instance is in phase, where caller may run; else 1, the instance failed with the
   refusal "<caller> called in <its phase>". */
static int out_of_phase(instance *m, const char *caller, int phase)
{
    char message[TWIP_MESSAGE_SIZE];
    if (m->s.phase == phase) return 0;
    format(message, sizeof message, "%s called in %s", caller, PHASE_NAME[m->s.phase]);
    reject(m, message);
    return 1;
}

/* 0 if the time t is finite; else 1, the instance failed with "<what> = <t> is not finite". */
static int not_finite_time(instance *m, const char *what, double t)
{
    char message[TWIP_MESSAGE_SIZE], text[32];
    if (isfinite(t)) return 0;
    repr(t, text, sizeof text);
    format(message, sizeof message, "%s = %s is not finite", what, text);
    reject(m, message);
    return 1;
}

static int unusable(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                    const void *value)
{
    return c == NULL || (nvr > 0 && (vr == NULL || value == NULL));
}

static fmi2Status not_of_type(instance *m, const char *call, fmi2ValueReference vr,
                              const char *what, int set)
{
    char message[TWIP_MESSAGE_SIZE];
    format(message, sizeof message, "%s: value reference %u is not %s variable", call, vr, what);
    if (set) {
        reject(m, message);
    } else {
        log_message(m, fmi2Error, message);
    }
    return fmi2Error;
}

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

/* -- values -------------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    instance *m = (instance *)c;
    fmi2Status status = fmi2OK;
    double dy[TWIP_N_STATES];
    int have_dy = 0;
    output_cache cache;
    size_t i;
    if (unusable(c, vr, nvr, value)) return fmi2Error;
    cache.have = 0;
    for (i = 0; i < nvr; ++i) {
        const twip_variable *v = vr[i] < TWIP_N_VARIABLES ? &twip_variables[vr[i]] : NULL;
        switch (v != NULL && !is_integer(v) ? (int)v->kind : -1) {
        case TWIP_PARAMETER:
        case TWIP_INPUT:
            value[i] = m->s.values[vr[i]];
            break;
        case TWIP_STATE:
        case TWIP_CALCULATED:
            if (read_output(m, v, vr[i], &cache, &value[i]) != fmi2OK) status = fmi2Error;
            break;
        case TWIP_DERIVATIVE:
            if (!have_dy) derivatives(&m->s, dy);
            have_dy = 1;
            value[i] = dy[v->index];
            if (!isfinite(value[i])) status = not_finite(m, "getReal", v, value[i], m->s.y);
            break;
        default:
            value[i] = 0.0;
            status = not_of_type(m, "getReal", vr[i], "a Real", 0);
        }
    }
    return status;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    instance *m = (instance *)c;
    fmi2Status status = fmi2OK;
    size_t i;
    if (unusable(c, vr, nvr, value)) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        if (vr[i] == TWIP_VR_FALLEN) {
            value[i] = m->s.fallen ? fmi2True : fmi2False;
        } else {
            value[i] = fmi2False;
            status = not_of_type(m, "getBoolean", vr[i], "a Boolean", 0);
        }
    }
    return status;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    size_t i;
    if (unusable(c, vr, nvr, value)) return fmi2Error;
    for (i = 0; i < nvr; ++i) value[i] = "";
    return none_of_type(c, "getString:", vr, nvr, "String");
}

static fmi2Status set_value(instance *m, fmi2ValueReference vr, double value, int integer)
{
    const char *call = integer ? "setInteger rejected" : "setReal rejected";
    char why[TWIP_MESSAGE_SIZE], message[TWIP_MESSAGE_SIZE];
    const twip_variable *v = vr < TWIP_N_VARIABLES ? &twip_variables[vr] : NULL;
    if (v == NULL || v->kind == TWIP_BOOLEAN || is_integer(v) != integer)
        return not_of_type(m, call, vr, integer ? "an Integer" : "a Real", 1);
    if (!settable(m, v, why, sizeof why) || !valid(v, value, why, sizeof why)) {
        /* The value is not applied: the previous one stays. */
        format(message, sizeof message, "%s: %s", call, why);
        reject(m, message);
        return fmi2Error;
    }
    if (v->kind == TWIP_STATE) {
        m->s.y[v->index] = value;
    } else {
        m->s.values[vr] = value;
        /* Kept current so that calculated outputs read before initialization are right. */
        if (v->kind == TWIP_PARAMETER) twip_coefficients(m->s.values, m->s.k);
    }
    return fmi2OK;
}

TWIP_SET_VALUES(fmi2SetReal, fmi2Real, 0)

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    instance *m = (instance *)c;
    char message[TWIP_MESSAGE_SIZE], name[32];
    size_t i;
    (void)value;
    if (m == NULL || (nvr > 0 && vr == NULL)) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        /* The same reasons as the Python FMU's (twip_fmu/table_slave.py): the only Boolean,
           fallen, is a calculated output. */
        if (vr[i] == TWIP_VR_FALLEN) {
            format(name, sizeof name, "%s", twip_variables[TWIP_VR_FALLEN].name);
            format(message, sizeof message,
                   "setBoolean rejected: %s is a calculated output and cannot be set", name);
        } else {
            format(message, sizeof message,
                   "setBoolean rejected: value reference %u is not a Boolean variable", vr[i]);
        }
        reject(m, message);
    }
    return nvr > 0 ? fmi2Error : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)value;
    return none_of_type(c, "setString rejected:", vr, nvr, "String");
}

/* -- FMU state ----------------------------------------------------------------------------- */

/* The memory of an FMU state of size bytes: existing, else allocated with the instance's
   callbacks (the FMI 3.0 adapter's are calloc and free); NULL, logged, when out of memory. The
   FMI 3.0 adapter keeps its own state (the FMI 2.0 one and more) with these functions too. */
static void *state_memory(const instance *m, const char *caller, void *existing, size_t size)
{
    char message[TWIP_MESSAGE_SIZE];
    void *state = existing != NULL ? existing : m->cb.allocateMemory(1, size);
    if (state == NULL) {
        format(message, sizeof message, "%s: out of memory", caller);
        log_message(m, fmi2Error, message);
    }
    return state;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    instance *m = (instance *)c;
    void *state;
    if (m == NULL || FMUstate == NULL) return fmi2Error;
    state = state_memory(m, "getFMUstate", *FMUstate, sizeof(model_state));
    if (state == NULL) return fmi2Error;
    memcpy(state, &m->s, sizeof m->s);
    *FMUstate = state;
    return fmi2OK;
}

/* -- validating a state -------------------------------------------------------------------- */

/* Each check below writes the reason into why and returns 0 if the state fails it. A state is
   data from outside (a host's buffer, bytes from a file): every field is checked as fmi2SetReal
   checks a value, so that no restored state can make a call hang, crash or return NaN. */

static int is_flag(double v) { return v == 0.0 || v == 1.0; }

static int is_count(double v) { return v >= 0.0 && v <= 9007199254740992.0 && v == floor(v); }

static int all_finite(const double *v, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

/* "the state's <field> = <value>; valid: <range>", returning 0. */
static int bad_field(char *why, size_t size, const char *field, double value, const char *range)
{
    char text[32];
    repr(value, text, sizeof text);
    format(why, size, "the state's %s = %s; valid: %s", field, text, range);
    return 0;
}

static int solver_ok(const model_state *s, char *why, size_t size)
{
    const twip_solver *v = &s->solver;
    const int running = s->phase == PHASE_STEP || s->phase == PHASE_EVENT
                        || s->phase == PHASE_CONTINUOUS;
    char range[64];
    int i;
    format(range, sizeof range, "%g <= rtol < 1", TWIP_MIN_TOLERANCE);
    if (!(v->rtol >= TWIP_MIN_TOLERANCE && v->rtol < 1.0))
        return bad_field(why, size, "solver rtol", v->rtol, range);
    if (v->atol != v->rtol) return bad_field(why, size, "solver atol", v->atol, "atol = rtol");
    if (running && v->rtol != s->tolerance)
        return bad_field(why, size, "solver rtol", v->rtol, "the state's tolerance");
    format(range, sizeof range, "%g", TWIP_DOP853_H_MAX);
    if (v->h_max != TWIP_DOP853_H_MAX) return bad_field(why, size, "solver h_max", v->h_max, range);
    if (!is_flag(v->has_h)) return bad_field(why, size, "solver has_h", v->has_h, "0 or 1");
    if (!is_flag(v->has_event))
        return bad_field(why, size, "solver has_event", v->has_event, "0 or 1");
    if (!is_flag(v->has_k)) return bad_field(why, size, "solver has_k", v->has_k, "0 or 1");
    if (!is_flag(v->has_segment))
        return bad_field(why, size, "solver has_segment", v->has_segment, "0 or 1");
    if (!is_flag(v->has_key)) return bad_field(why, size, "solver has_key", v->has_key, "0 or 1");
    if (!is_flag(v->just_rejected))
        return bad_field(why, size, "solver just_rejected", v->just_rejected, "0 or 1");
    format(range, sizeof range, "0 < h <= %g s", TWIP_DOP853_H_MAX);
    if (v->has_h && !(v->h > 0.0 && v->h <= v->h_max))
        return bad_field(why, size, "solver step size h", v->h, range);
    if (!isfinite(v->t)) return bad_field(why, size, "solver time t", v->t, "a finite number");
    for (i = 0; i < TWIP_N_STATES; ++i) {
        if (!isfinite(v->y[i]))
            return bad_field(why, size, "solver state y", v->y[i], "finite numbers");
    }
    if (!(v->err_prev >= 1e-4 && v->err_prev <= 1.0))
        return bad_field(why, size, "solver err_prev", v->err_prev, "1e-4 <= err_prev <= 1");
    if (v->has_event && !isfinite(v->event_time))
        return bad_field(why, size, "solver event_time", v->event_time, "a finite number");
    if (v->has_k && !all_finite(v->k, TWIP_N_STATES)) {
        format(why, size, "the state's solver stage k is not finite; valid: finite numbers");
        return 0;
    }
    if (v->has_segment) {
        if (!isfinite(v->segment_t0) || v->segment_t0 > v->t)
            return bad_field(why, size, "solver segment_t0", v->segment_t0,
                             "a finite number <= the solver's t");
        format(range, sizeof range, "0 < segment_h <= %g s", TWIP_DOP853_H_MAX);
        if (!(v->segment_h > 0.0 && v->segment_h <= v->h_max))
            return bad_field(why, size, "solver segment_h", v->segment_h, range);
        if (!all_finite(&v->rows[0][0], TWIP_N_STATES * TWIP_DOP853_ROWS)) {
            format(why, size, "the state's solver dense output is not finite; valid: finite "
                   "numbers");
            return 0;
        }
    }
    if (v->has_key && v->key != s->rhs_id)
        return bad_field(why, size, "solver key", v->key, "the state's rhs_id");
    if (!is_count(v->steps)) return bad_field(why, size, "solver steps", v->steps, "a count");
    if (!is_count(v->rejected))
        return bad_field(why, size, "solver rejected", v->rejected, "a count");
    return 1;
}

static int state_ok(const instance *m, const model_state *s, char *why, size_t size)
{
    char check[TWIP_MESSAGE_SIZE];
    double k[TWIP_N_COEFFICIENTS];
    const int before_exit = s->phase == PHASE_INSTANTIATED || s->phase == PHASE_INITIALIZATION;
    int vr, i, nan_inputs = 0;
    const char *end;
    if (memchr(s->guid, '\0', sizeof s->guid) == NULL || strcmp(s->guid, TWIP_GUID) != 0) {
        format(why, size, "the state is not of this FMU (another FMU or build, GUID %s)",
               TWIP_GUID);
        return 0;
    }
    if (s->type != m->s.type) {
        format(why, size, "the state is of an instance of the other FMU type");
        return 0;
    }
    if (s->phase < 0 || s->phase >= PHASE_COUNT
        || (s->type == fmi2CoSimulation
            && (s->phase == PHASE_EVENT || s->phase == PHASE_CONTINUOUS))
        || (s->type == fmi2ModelExchange && s->phase == PHASE_STEP)) {
        format(why, size, "the state has no valid phase (%d)", s->phase);
        return 0;
    }
    if (s->fallen != 0 && s->fallen != 1) {
        format(why, size, "the state's fallen = %d; valid: 0 or 1", s->fallen);
        return 0;
    }
    end = memchr(s->failure, '\0', sizeof s->failure);
    if ((s->failed != 0 && s->failed != 1) || end == NULL
        || (s->failed == 1) != (s->failure[0] != '\0')) {
        format(why, size, "the state's failure record is malformed");
        return 0;
    }
    for (i = 0; s->failure + i < end; ++i) {
        if (s->failure[i] < ' ' || s->failure[i] > '~') {
            format(why, size, "the state's failure message is not printable text");
            return 0;
        }
    }
    for (vr = 0; vr < TWIP_N_VARIABLES; ++vr) {
        const twip_variable *v = &twip_variables[vr];
        if (v->kind == TWIP_PARAMETER || v->kind == TWIP_INPUT) {
            if (!valid(v, s->values[vr], check, sizeof check)) {
                format(why, size, "the state's %s", check);
                return 0;
            }
        } else if (s->values[vr] != 0.0) {
            format(why, size, "the state's slot of %s (value reference %d) holds a value; "
                   "valid: 0", v->name, vr);
            return 0;
        } else if (v->kind == TWIP_STATE
                   && !(before_exit ? valid(v, s->y[v->index], check, sizeof check)
                                    : (isfinite(s->y[v->index]) != 0
                                       || valid(v, s->y[v->index], check, sizeof check)))) {
            /* Before initialization a state is a start value, with its range; after it, the
               solution, any finite value (Model Exchange may go past the ground). */
            format(why, size, "the state's %s", check);
            return 0;
        }
    }
    if (s->fallen && s->type == fmi2CoSimulation) {
        if (fabs(s->y[TWIP_PHI]) != HALF_PI)
            return bad_field(why, size, "phi", s->y[TWIP_PHI], "+-pi/2 once fallen");
        for (i = 0; i < TWIP_N_SPEEDS; ++i) {
            if (s->y[twip_speeds[i]] != 0.0)
                return bad_field(why, size, state_variable(twip_speeds[i])->name,
                                 s->y[twip_speeds[i]], "0 once fallen");
        }
    }
    twip_coefficients(s->values, k);
    if (memcmp(k, s->k, sizeof k) != 0) {
        format(why, size, "the state's coefficients do not match its parameters");
        return 0;
    }
    if (!isfinite(s->time)) return bad_field(why, size, "time", s->time, "a finite number");
    {
        model_state slack;
        set_time(&slack, s->time);
        if (slack.time_slack != s->time_slack)
            return bad_field(why, size, "time_slack", s->time_slack, "1e-9 max(1, |time|)");
    }
    format(check, sizeof check, "%g <= tolerance < 1", TWIP_MIN_TOLERANCE);
    if (!(s->tolerance >= TWIP_MIN_TOLERANCE && s->tolerance < 1.0))
        return bad_field(why, size, "tolerance", s->tolerance, check);
    for (i = 0; i < TWIP_N_INPUTS; ++i) {
        if (isnan(s->rhs_inputs[i])) {
            ++nan_inputs;
        } else if (!valid(&twip_variables[twip_input_vr[i]], s->rhs_inputs[i], check,
                          sizeof check)) {
            format(why, size, "the state's solver input %s", check);
            return 0;
        }
    }
    if (nan_inputs != 0 && nan_inputs != TWIP_N_INPUTS) {
        format(why, size, "the state's solver inputs are partly unset; valid: all or none");
        return 0;
    }
    if (!is_count(s->rhs_id)) return bad_field(why, size, "rhs_id", s->rhs_id, "a count");
    if (!adapter_state_ok(s, why, size)) return 0;
    return solver_ok(s, why, size);
}

/* 0 if s is a state this instance can take, else -1 with the reason logged. */
static int acceptable(const instance *m, const model_state *s, const char *caller)
{
    char message[TWIP_MESSAGE_SIZE], why[TWIP_MESSAGE_SIZE];
    if (state_ok(m, s, why, sizeof why)) return 0;
    format(message, sizeof message, "%s rejected: %s; the instance is unchanged", caller, why);
    log_message(m, fmi2Error, message);
    return -1;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    instance *m = (instance *)c;
    if (m == NULL) return fmi2Error;
    if (FMUstate == NULL) {
        log_message(m, fmi2Error, "setFMUstate rejected: the state is NULL");
        return fmi2Error;
    }
    if (acceptable(m, (const model_state *)FMUstate, "setFMUstate") != 0) return fmi2Error;
    memcpy(&m->s, FMUstate, sizeof m->s);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    instance *m = (instance *)c;
    if (m == NULL || FMUstate == NULL) return fmi2Error;
    if (*FMUstate != NULL) m->cb.freeMemory(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

static unsigned long long checksum(const void *data, size_t size)
{
    const unsigned char *p = (const unsigned char *)data;
    unsigned long long hash = 14695981039346656037ULL;
    size_t i;
    for (i = 0; i < size; ++i) {
        hash ^= p[i];
        hash *= 1099511628211ULL;
    }
    return hash;
}

/* The serialized form of a state: a state_header, then the state's bytes. Writes it into out
   (size bytes) and returns 0, else logs what the call needs and returns -1. */
static int serialize_state(const instance *m, const char *caller, const state_kind *kind,
                           const void *state, void *out, size_t size)
{
    state_header header;
    char message[TWIP_MESSAGE_SIZE];
    if (state == NULL || out == NULL || size != sizeof header + kind->size) {
        format(message, sizeof message, "%s: needs a state and %lu bytes", caller,
               (unsigned long)(sizeof header + kind->size));
        log_message(m, fmi2Error, message);
        return -1;
    }
    memset(&header, 0, sizeof header);
    memcpy(header.magic, kind->magic, sizeof header.magic);
    format(header.guid, sizeof header.guid, "%s", TWIP_GUID);
    header.size = kind->size;
    header.checksum = checksum(state, kind->size);
    memcpy(out, &header, sizeof header);
    memcpy((char *)out + sizeof header, state, kind->size);
    return 0;
}

/* 0 if the serialized bytes in (size bytes) are a state of this FMU, undamaged, that
   kind->acceptable takes: then it is in *FMUstate (the host's state, else new memory). Else -1
   with the reason logged, and *FMUstate as it was. */
static int deserialize_state(const instance *m, const char *caller, const state_kind *kind,
                             const void *owner, const void *in, size_t size, void **FMUstate)
{
    state_header header;
    char message[TWIP_MESSAGE_SIZE];
    void *candidate; /* aligned: the host's bytes may sit at any address */
    if (in == NULL || size != sizeof header + kind->size) {
        format(message, sizeof message, "%s rejected: the bytes are not a state of this FMU "
               "(wrong size: %lu bytes; valid: %lu)", caller, (unsigned long)size,
               (unsigned long)(sizeof header + kind->size));
        log_message(m, fmi2Error, message);
        return -1;
    }
    memcpy(&header, in, sizeof header);
    if (memcmp(header.magic, kind->magic, sizeof header.magic) != 0
        || strncmp(header.guid, TWIP_GUID, sizeof header.guid) != 0
        || header.size != kind->size) {
        format(message, sizeof message, "%s rejected: the bytes are not a state of this FMU "
               "(another FMU, build or layout)", caller);
        log_message(m, fmi2Error, message);
        return -1;
    }
    candidate = state_memory(m, caller, NULL, kind->size);
    if (candidate == NULL) return -1;
    memcpy(candidate, (const char *)in + sizeof header, kind->size);
    if (checksum(candidate, kind->size) != header.checksum) {
        format(message, sizeof message, "%s rejected: the bytes are damaged (their checksum "
               "does not match)", caller);
        log_message(m, fmi2Error, message);
        m->cb.freeMemory(candidate);
        return -1;
    }
    if (kind->acceptable(owner, candidate, caller) != 0) {
        m->cb.freeMemory(candidate);
        return -1;
    }
    if (*FMUstate == NULL) {
        *FMUstate = candidate;
    } else {
        memcpy(*FMUstate, candidate, kind->size);
        m->cb.freeMemory(candidate);
    }
    return 0;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    if (c == NULL || size == NULL) return fmi2Error;
    *size = sizeof(state_header) + ((const instance *)c)->state->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    const instance *m = (const instance *)c;
    if (m == NULL) return fmi2Error;
    return serialize_state(m, "serializeFMUstate", m->state, FMUstate, serializedState, size) == 0
               ? fmi2OK : fmi2Error;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    const instance *m = (const instance *)c;
    if (m == NULL || FMUstate == NULL) return fmi2Error;
    return deserialize_state(m, "deSerializeFMUstate", m->state, m->state_owner, serializedState,
                             size, FMUstate) == 0 ? fmi2OK : fmi2Error;
}

/* -- Model Exchange ------------------------------------------------------------------------ */

/* 0 if the Model Exchange call may proceed in this instance now; else -1, logged. */
static int me_allowed(instance *m, const char *caller, unsigned phases)
{
    char message[TWIP_MESSAGE_SIZE];
    if (m->s.type != fmi2ModelExchange) {
        format(message, sizeof message, "%s: a Model Exchange function, but the instance was "
               "instantiated for Co-Simulation", caller);
    } else if (m->s.failed) {
        format(message, sizeof message, "%s refused: an earlier call failed: %s", caller,
               m->s.failure);
    } else if (!(phases & (1u << m->s.phase))) {
        format(message, sizeof message, "%s called in %s", caller, PHASE_NAME[m->s.phase]);
    } else {
        return 0;
    }
    log_message(m, fmi2Error, message);
    return -1;
}

#define IN(p) (1u << (p))
#define EVALUATION_PHASES (IN(PHASE_INITIALIZATION) | IN(PHASE_EVENT) | IN(PHASE_CONTINUOUS) \
                           | IN(PHASE_TERMINATED))

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    instance *m = (instance *)c;
    if (m == NULL) return fmi2Error;
    if (me_allowed(m, "enterEventMode", IN(PHASE_EVENT) | IN(PHASE_CONTINUOUS))) return fmi2Error;
    m->s.phase = PHASE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    instance *m = (instance *)c;
    char message[TWIP_MESSAGE_SIZE], text[32];
    if (m == NULL || eventInfo == NULL) return fmi2Error;
    if (me_allowed(m, "newDiscreteStates", IN(PHASE_EVENT))) return fmi2Error;
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    if (!m->s.fallen && fabs(m->s.y[TWIP_PHI]) >= HALF_PI) {
        rest_on_ground(&m->s);
        eventInfo->valuesOfContinuousStatesChanged = fmi2True;
        repr(m->s.time, text, sizeof text);
        format(message, sizeof message, "the body reached the ground at t = %s s; the states "
               "stay there", text);
        log_message(m, fmi2OK, message);
    }
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    instance *m = (instance *)c;
    if (m == NULL) return fmi2Error;
    if (me_allowed(m, "enterContinuousTimeMode", IN(PHASE_EVENT))) return fmi2Error;
    m->s.phase = PHASE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    instance *m = (instance *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (m == NULL || enterEventMode == NULL || terminateSimulation == NULL) return fmi2Error;
    if (me_allowed(m, "completedIntegratorStep", IN(PHASE_CONTINUOUS))) return fmi2Error;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    instance *m = (instance *)c;
    if (m == NULL) return fmi2Error;
    if (me_allowed(m, "setTime", IN(PHASE_EVENT) | IN(PHASE_CONTINUOUS))) return fmi2Error;
    if (not_finite_time(m, "setTime rejected: time", time)) return fmi2Error;
    set_time(&m->s, time);
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    instance *m = (instance *)c;
    char message[TWIP_MESSAGE_SIZE];
    size_t i;
    if (m == NULL) return fmi2Error;
    if (me_allowed(m, "setContinuousStates", IN(PHASE_CONTINUOUS))) return fmi2Error;
    if (x == NULL || nx != TWIP_N_STATES) {
        format(message, sizeof message, "setContinuousStates rejected: nx = %lu, the FMU has "
               "%d states", (unsigned long)nx, TWIP_N_STATES);
        reject(m, message);
        return fmi2Error;
    }
    /* Any finite value: an integrator may try a state past the event before it locates it. */
    for (i = 0; i < nx; ++i) {
        if (!isfinite(x[i])) {
            const twip_variable *v = state_variable((int)i);
            char text[32];
            repr(x[i], text, sizeof text);
            format(message, sizeof message, "setContinuousStates rejected: %s = %s is not a "
                   "finite number; valid: any finite value [%s]", v->name, text, v->unit);
            reject(m, message);
            return fmi2Error;
        }
    }
    memcpy(m->s.y, x, sizeof m->s.y);
    return fmi2OK;
}

static fmi2Status check_size(instance *m, const char *caller, const void *array, size_t n,
                             size_t expected)
{
    char message[TWIP_MESSAGE_SIZE];
    if (array != NULL && n == expected) return fmi2OK;
    format(message, sizeof message, "%s: needs an array of %lu, got %lu", caller,
           (unsigned long)expected, (unsigned long)n);
    log_message(m, fmi2Error, message);
    return fmi2Error;
}

/* The instance c if the Model Exchange call caller may run in its phase now (one of phases)
   with an array of the expected size; else NULL, logged. */
static instance *me_array(fmi2Component c, const char *caller, unsigned phases,
                          const void *array, size_t n, size_t expected)
{
    instance *m = (instance *)c;
    if (m == NULL || me_allowed(m, caller, phases) || check_size(m, caller, array, n, expected))
        return NULL;
    return m;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives_[], size_t nx)
{
    instance *m = me_array(c, "getDerivatives", EVALUATION_PHASES, derivatives_, nx,
                           TWIP_N_STATES);
    int i;
    if (m == NULL) return fmi2Error;
    derivatives(&m->s, derivatives_);
    for (i = 0; i < TWIP_N_STATES; ++i) {
        if (!isfinite(derivatives_[i])) {
            int vr;
            for (vr = 0; vr < TWIP_N_VARIABLES; ++vr) {
                if (twip_variables[vr].kind == TWIP_DERIVATIVE && twip_variables[vr].index == i)
                    break;
            }
            return not_finite(m, "getDerivatives", &twip_variables[vr], derivatives_[i],
                              m->s.y);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    instance *m = me_array(c, "getEventIndicators", EVALUATION_PHASES, eventIndicators, ni, 1);
    if (m == NULL) return fmi2Error;
    /* Positive while upright; after the fall a constant, so that no further event fires. */
    eventIndicators[0] = m->s.fallen ? 1.0 : HALF_PI - fabs(m->s.y[TWIP_PHI]);
    if (!isfinite(eventIndicators[0])) {
        return not_finite(m, "getEventIndicators", state_variable(TWIP_PHI), m->s.y[TWIP_PHI],
                          m->s.y);
    }
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    instance *m = me_array(c, "getContinuousStates", EVALUATION_PHASES, x, nx, TWIP_N_STATES);
    if (m == NULL) return fmi2Error;
    memcpy(x, m->s.y, sizeof m->s.y);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    instance *m = me_array(c, "getNominalsOfContinuousStates",
                           EVALUATION_PHASES | IN(PHASE_INSTANTIATED), x_nominal, nx,
                           TWIP_N_STATES);
    size_t i;
    if (m == NULL) return fmi2Error;
    /* Metres, radians and their rates: all of order one for this robot. */
    for (i = 0; i < nx; ++i) x_nominal[i] = 1.0;
    return fmi2OK;
}

/* -- Co-Simulation ------------------------------------------------------------------------- */

/* A refused step changes nothing. Its status follows the Python FMU (fmi2Discard), but after a
   failure the instance is in FMI's error state and says so (fmi2Error). */
static fmi2Status refuse_step(instance *m)
{
    char message[TWIP_MESSAGE_SIZE];
    if (m->s.phase == PHASE_TERMINATED) {
        log_message(m, fmi2Error, "doStep rejected: the instance is terminated (fmi2Reset "
                    "starts it anew)");
        return fmi2Discard;
    }
    if (m->s.phase != PHASE_STEP) {
        format(message, sizeof message, "doStep rejected: the instance is in %s, not in step "
               "mode (call exitInitializationMode first)", PHASE_NAME[m->s.phase]);
        log_message(m, fmi2Error, message);
        return fmi2Discard;
    }
    format(message, sizeof message, "doStep refused: an earlier call failed: %s", m->s.failure);
    log_message(m, fmi2Error, message);
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    instance *m = (instance *)c;
    model_state *s;
    char message[TWIP_MESSAGE_SIZE], a[32], b[32], error[TWIP_MESSAGE_SIZE];
    double lag, t_end, y[TWIP_N_STATES], y_before[TWIP_N_STATES];
    int fallen_before;
    fmi2Status published;
    (void)noSetFMUStatePriorToCurrentPoint; /* a state saved earlier stays valid regardless */
    if (m == NULL) return fmi2Error;
    s = &m->s;
    if (s->type != fmi2CoSimulation) {
        log_message(m, fmi2Error, "doStep: a Co-Simulation function, but the instance was "
                    "instantiated for Model Exchange");
        return fmi2Error;
    }
    if (TWIP_DO_NOTHING) { /* the benchmarks' floor: the same call, no work */
        set_time(s, currentCommunicationPoint + communicationStepSize);
        return fmi2OK;
    }
    if (s->phase != PHASE_STEP || s->failed) return refuse_step(m);
    if (!(communicationStepSize > 0.0 && communicationStepSize <= TWIP_MAX_STEP_SIZE)) {
        repr(communicationStepSize, a, sizeof a);
        format(message, sizeof message, "doStep rejected: communicationStepSize = %s; valid: 0 "
               "< step size <= %g s", a, TWIP_MAX_STEP_SIZE);
        log_message(m, fmi2Error, message);
        return fmi2Discard;
    }
    lag = currentCommunicationPoint - s->time;
    if (!(-s->time_slack <= lag && lag <= s->time_slack)) { /* NaN fails too */
        repr(currentCommunicationPoint, a, sizeof a);
        repr(s->time, b, sizeof b);
        format(message, sizeof message, "doStep rejected: currentCommunicationPoint = %s, but "
               "the last step ended at %s", a, b);
        log_message(m, fmi2Error, message);
        return fmi2Discard;
    }
    t_end = currentCommunicationPoint + communicationStepSize;
    memcpy(y_before, s->y, sizeof y_before);
    fallen_before = s->fallen;
    if (!s->fallen) {
        twip_rhs rhs;
        int i, changed = 0, failure;
        rhs.k = s->k;
        inputs(s, rhs.u);
        for (i = 0; i < TWIP_N_INPUTS; ++i) changed |= rhs.u[i] != s->rhs_inputs[i];
        if (changed) {
            /* A new right-hand side: the solver restarts at the communication point. */
            memcpy(s->rhs_inputs, rhs.u, sizeof rhs.u);
            s->rhs_id += 1.0;
        }
        /* Into y, not s->y: a failed step leaves the outputs where the last good one did. */
        failure = twip_solver_advance(&s->solver, &rhs, s->rhs_id, currentCommunicationPoint,
                                      t_end, 1, y, error, sizeof error);
        if (failure != TWIP_SOLVER_OK) {
            repr(currentCommunicationPoint, a, sizeof a);
            repr(s->solver.t, b, sizeof b);
            format(message, sizeof message, "doStep failed at t = %s: %s at t = %s", a, error, b);
            if (failure == TWIP_SOLVER_BUDGET || failure == TWIP_SOLVER_UNDERFLOW) {
                /* Too many or too small steps: the tolerance is part of the cause. */
                repr(s->solver.h, a, sizeof a);
                repr(s->solver.rtol, b, sizeof b);
                append(message, sizeof message, " (step size %s s, tolerance %s)", a, b);
            }
            explain(s, s->solver.y, failure == TWIP_SOLVER_NOT_FINITE, message, sizeof message);
            reject(m, message);
            return fmi2Error;
        }
        for (i = 0; i < TWIP_N_STATES; ++i) {
            if (!isfinite(y[i])) { /* the dense output of huge values can overflow */
                repr(currentCommunicationPoint, a, sizeof a);
                repr(y[i], b, sizeof b);
                format(message, sizeof message, "doStep failed at t = %s: %s = %s is not "
                       "finite", a, state_variable(i)->name, b);
                explain(s, s->solver.y, 1, message, sizeof message);
                reject(m, message);
                return fmi2Error;
            }
        }
        memcpy(s->y, y, sizeof y);
        if (s->solver.has_event && s->solver.event_time <= t_end) {
            rest_on_ground(s);
            repr(s->solver.event_time, a, sizeof a);
            format(message, sizeof message, "the body reached the ground at t = %s s; the "
                   "states stay there", a);
            log_message(m, fmi2OK, message);
        }
    }
    published = publish_step(m, y_before, fallen_before, currentCommunicationPoint,
                             communicationStepSize);
    if (published != fmi2OK) return published;
    set_time(s, t_end);
    return fmi2OK;
}

static fmi2Status refuse_optional(fmi2Component c, fmi2Status status, const char *text)
{
    return refuse_call(c, status, text);
}

/* The time the last step ended at: doStep fails as a whole, so that is the state's time. */
static double last_successful_time(fmi2Component c) { return ((const instance *)c)->s.time; }

#include "twip_fmi2_optional.c"
