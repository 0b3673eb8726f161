/* FMI 2.0 Co-Simulation adapter of the native LQR controller (TWIP_LQR_native).

   The control law is twip_fmu/fmu/controller.py's wheel_torques, operation for operation (the
   build compiles with -ffp-contract=off), and the step contract its TWIP_LQR slave's: doStep(t, h)
   reads the inputs set before it and outputs the command at t + h; exitInitializationMode
   computes the first command. Refusals are the Python controller's, reported the native way
   (as the native plant does, twip_fmu/build/native/__init__.py):

   - a rejected value (non-finite, out of the table's range, a parameter after initialization,
     an output, an unknown value reference) is not applied: the set call returns fmi2Error, the
     instance fails, and every later fmi2DoStep returns fmi2Error with the first reason until
     fmi2Reset (or fmi2SetFMUstate with a state saved before);
   - a command whose sum overflows fails the step (or exitInitializationMode) with fmi2Error, the
     outputs keeping their last finite values;
   - a refused doStep argument (step size, communication point, phase) returns fmi2Discard and
     changes nothing;
   - an FMU state is plain data with the build's GUID and a checksum; fmi2SetFMUstate and
     fmi2DeSerializeFMUstate check every field as fmi2SetReal checks a value and refuse a bad
     one with fmi2Error, leaving the instance as it was.

   Errors reach the logger whatever loggingOn says. */
#define TWIP_LQR_FMI2_C /* its parts check that they are included from here */
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "third_party/fmi2Functions.h"
#include "twip_lqr.h"

enum { INSTANTIATED, INITIALIZING, STEPPING, TERMINATED };
static const char *const PHASE_NAME[] = {"instantiated", "initialization mode", "step mode",
                                         "terminated"};
/* The longest communication step accepted [s], as the Python slaves (table_slave.py). */
#define MAX_STEP_SIZE 1e4
#define STATE_MAGIC "twip-lqr-state-2"
#define MESSAGE_SIZE 512

/* Everything a later call depends on. The fields leave no padding, and the unused bytes of the
   character arrays stay zero, so that the checksum of a copy (memcpy) is that of the original. */
typedef struct {
    char magic[24];
    char guid[40]; /* sizes that are multiples of 8 leave no padding before the doubles */
    double values[LQR_N_VARIABLES]; /* Booleans as 0.0 or 1.0 */
    int phase;
    int failed;
    char failure[MESSAGE_SIZE]; /* the first failure, the cause of every later refusal */
    double time;
    double last_successful_time;
    uint64_t checksum;
} lqr_state;
/* Compile-time checks (C99 has no static_assert): the tag and the GUID fit their fields. */
typedef char lqr_magic_fits[sizeof STATE_MAGIC <= 24 ? 1 : -1];
typedef char lqr_guid_fits[sizeof LQR_GUID <= 40 ? 1 : -1];

typedef struct {
    lqr_state s;
    fmi2CallbackFunctions callbacks;
    fmi2CallbackAllocateMemory allocate;
    fmi2CallbackFreeMemory release;
    char name[128];
    int logging_on;
} lqr_instance;

/* FNV-1a (64-bit offset basis and prime) over the state's bytes up to the checksum. Layout 1
   started from a mistyped basis, one digit short: its states are refused by their magic. */
static uint64_t checksum(const lqr_state *s)
{
    const unsigned char *p = (const unsigned char *)s;
    uint64_t h = 14695981039346656037u;
    size_t i;
    for (i = 0; i < offsetof(lqr_state, checksum); ++i) h = (h ^ p[i]) * 1099511628211u;
    return h;
}

static void log_message(lqr_instance *c, fmi2Status status, const char *category,
                        const char *message)
{
    char format[2 * MESSAGE_SIZE];
    size_t i, n = 0;
    if (c->callbacks.logger == NULL || (status == fmi2OK && !c->logging_on)) return;
    /* The logger's message is a printf format that hosts format, and some hosts show it
       without its arguments: the text itself, with every % doubled. */
    for (i = 0; message[i] != '\0' && n + 2 < sizeof format; ++i) {
        if (message[i] == '%') format[n++] = '%';
        format[n++] = message[i];
    }
    format[n] = '\0';
    c->callbacks.logger(c->callbacks.componentEnvironment, c->name, status, category, format);
}

static void log_error(lqr_instance *c, const char *message)
{
    log_message(c, fmi2Error, "logStatusError", message);
}

static void log_discard(lqr_instance *c, const char *message)
{
    log_message(c, fmi2Discard, "logStatusDiscard", message);
}

/* Fail the instance: the first reason is kept and logged; returns fmi2Error. */
static fmi2Status reject(lqr_instance *c, const char *message)
{
    if (!c->s.failed) {
        c->s.failed = 1;
        memset(c->s.failure, 0, sizeof c->s.failure);
        snprintf(c->s.failure, sizeof c->s.failure, "%s", message);
    }
    log_error(c, message);
    return fmi2Error;
}

static void valid_range(const lqr_variable *v, char *out, size_t size)
{
    const char *space = v->unit[0] != '\0' ? " " : "";
    if (!v->has_min && !v->has_max) {
        snprintf(out, size, "any finite value%s%s", space, v->unit);
    } else if (v->has_min && v->has_max) {
        snprintf(out, size, "%g %s %s <= %g%s%s", v->min, v->min_exclusive ? "<" : "<=",
                 v->name, v->max, space, v->unit);
    } else if (v->has_min) {
        snprintf(out, size, "%g %s %s%s%s", v->min, v->min_exclusive ? "<" : "<=", v->name,
                 space, v->unit);
    } else {
        snprintf(out, size, "%s <= %g%s%s", v->name, v->max, space, v->unit);
    }
}

/* Why value is not valid for the variable (the table's check), or 0 if it is. */
static int check_value(fmi2ValueReference vr, double value, char *why, size_t size)
{
    const lqr_variable *v = &lqr_variables[vr];
    char range[160];
    if (v->type == LQR_BOOLEAN) {
        if (value == 0.0 || value == 1.0) return 0;
        snprintf(why, size, "%s = %.17g; valid: true or false", v->name, value);
        return 1;
    }
    valid_range(v, range, sizeof range);
    if (!isfinite(value)) {
        snprintf(why, size, "%s = %.17g is not a finite number; valid: %s", v->name, value,
                 range);
        return 1;
    }
    if ((v->has_min && (v->min_exclusive ? value <= v->min : value < v->min))
        || (v->has_max && value > v->max)) {
        snprintf(why, size, "%s = %.17g [%s] is out of range; valid: %s", v->name, value,
                 v->unit, range);
        return 1;
    }
    return 0;
}

/* Why the variable cannot be set in the phase, or 0 if it can. */
static int not_settable(const lqr_variable *v, int phase, char *why, size_t size)
{
    if (v->causality == LQR_INPUT) {
        if (phase != TERMINATED) return 0;
        snprintf(why, size, "%s: the instance is terminated", v->name);
        return 1;
    }
    if (v->causality == LQR_PARAMETER) {
        if (phase == INSTANTIATED || phase == INITIALIZING) return 0;
        snprintf(why, size, "%s can only be set before exitInitializationMode (it is a fixed "
                 "parameter); the instance is in %s", v->name, PHASE_NAME[phase]);
        return 1;
    }
    snprintf(why, size, "%s is a calculated output and cannot be set", v->name);
    return 1;
}

/* ----------------------------------------------------------------------------------------- */
/* The control law: twip_fmu.fmu.controller.wheel_torques */

static const char *const GAIN_NAME[6] = {"K_x", "K_phi", "K_x_dot", "K_phi_dot", "K_psi",
                                         "K_psi_dot"};
static const char *const ERROR_NAME[6] = {"(x - x_ref)", "phi", "(x_dot - v_ref)", "phi_dot",
                                          "(psi - psi_ref)", "psi_dot"};

/* The command from the values as they are now, published as the outputs; 0 (outputs
   unchanged) and the message in why if it overflows. */
static int command(double *values, char *why, size_t size)
{
    const double x = values[LQR_VR_x], psi = values[LQR_VR_psi], phi = values[LQR_VR_phi];
    const double x_dot = values[LQR_VR_x_dot], psi_dot = values[LQR_VR_psi_dot];
    const double phi_dot = values[LQR_VR_phi_dot];
    const double x_ref = values[LQR_VR_x_ref], v_ref = values[LQR_VR_v_ref];
    const double psi_ref = values[LQR_VR_psi_ref];
    const double tau_max = values[LQR_VR_tau_max];
    const double position_error = values[LQR_VR_track_speed] != 0.0 ? 0.0 : x - x_ref;
    const double gains[6] = {values[LQR_VR_K_x], values[LQR_VR_K_phi], values[LQR_VR_K_x_dot],
                             values[LQR_VR_K_phi_dot], values[LQR_VR_K_psi],
                             values[LQR_VR_K_psi_dot]};
    const double errors[6] = {position_error, phi, x_dot - v_ref, phi_dot, psi - psi_ref,
                              psi_dot};
    double tau_sum = -(gains[0] * errors[0] + gains[1] * errors[1] + gains[2] * errors[2]
                       + gains[3] * errors[3]);
    double tau_diff = -(gains[4] * errors[4] + gains[5] * errors[5]);
    double limit, room, tau_L, tau_R;
    int saturated = 0;
    if (!isfinite(tau_sum + tau_diff)) {
        size_t used = (size_t)snprintf(why, size, "the torque command overflows: ");
        int i, listed = 0;
        for (i = 0; i < 6 && used < size; ++i) {
            const double term = gains[i] * errors[i];
            if (isfinite(term) && fabs(term) <= 1e300) continue;
            used += (size_t)snprintf(why + used, size - used, "%s%s * %s = %.17g * %.17g",
                                     listed++ ? ", " : "", GAIN_NAME[i], ERROR_NAME[i],
                                     gains[i], errors[i]);
        }
        if (used < size)
            snprintf(why + used, size - used, "%s; valid: gains whose products with the errors "
                     "stay finite", listed ? "" : "the sum of the terms");
        return 0;
    }
    limit = 2.0 * tau_max;
    if (fabs(tau_sum) > limit) {
        tau_sum = copysign(limit, tau_sum);
        saturated = 1;
    }
    room = limit - fabs(tau_sum);
    if (fabs(tau_diff) > room) {
        tau_diff = copysign(room, tau_diff);
        saturated = 1;
    }
    /* Python's min(max(v, -tau_max), tau_max): the clamp only removes the rounding of the
       half-sums at the limit. */
    tau_L = 0.5 * (tau_sum - tau_diff);
    tau_L = -tau_max > tau_L ? -tau_max : tau_L;
    tau_L = tau_max < tau_L ? tau_max : tau_L;
    tau_R = 0.5 * (tau_sum + tau_diff);
    tau_R = -tau_max > tau_R ? -tau_max : tau_R;
    tau_R = tau_max < tau_R ? tau_max : tau_R;
    values[LQR_VR_tau_L] = tau_L;
    values[LQR_VR_tau_R] = tau_R;
    values[LQR_VR_saturated] = saturated ? 1.0 : 0.0;
    return 1;
}

static fmi2Status publish_command(lqr_instance *c, const char *caller)
{
    char why[MESSAGE_SIZE - 64], message[MESSAGE_SIZE];
    if (command(c->s.values, why, sizeof why)) return fmi2OK;
    snprintf(message, sizeof message, "%s failed at t = %.17g: %s", caller, c->s.time, why);
    return reject(c, message);
}

/* ----------------------------------------------------------------------------------------- */
/* Instances */

static void start_values(lqr_state *s)
{
    int i;
    for (i = 0; i < LQR_N_VARIABLES; ++i) s->values[i] = lqr_variables[i].start;
    s->phase = INSTANTIATED;
    s->failed = 0;
    memset(s->failure, 0, sizeof s->failure);
    s->time = 0.0;
    s->last_successful_time = 0.0;
}

static void *fallback_allocate(size_t n, size_t size) { return calloc(n, size); }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    fmi2CallbackAllocateMemory allocate;
    lqr_instance *c;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL) return NULL;
    allocate = functions->allocateMemory != NULL ? functions->allocateMemory : fallback_allocate;
    c = (lqr_instance *)allocate(1, sizeof *c);
    if (c == NULL) return NULL;
    memset(c, 0, sizeof *c);
    c->callbacks = *functions;
    c->allocate = allocate;
    c->release = functions->allocateMemory != NULL && functions->freeMemory != NULL
        ? functions->freeMemory : free;
    strncpy(c->name, instanceName != NULL ? instanceName : "", sizeof c->name - 1);
    c->logging_on = loggingOn != fmi2False;
    if (fmuType != fmi2CoSimulation) {
        log_error(c, "fmi2Instantiate: " LQR_MODEL_IDENTIFIER " is a co-simulation FMU only; "
                  "valid: fmuType fmi2CoSimulation");
        c->release(c);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, LQR_GUID) != 0) {
        char message[256];
        snprintf(message, sizeof message, "fmi2Instantiate: GUID %.64s is not this build's; "
                 "valid: %s (the modelDescription.xml of this FMU)",
                 fmuGUID != NULL ? fmuGUID : "(null)", LQR_GUID);
        log_error(c, message);
        c->release(c);
        return NULL;
    }
    memcpy(c->s.magic, STATE_MAGIC, sizeof STATE_MAGIC);
    memcpy(c->s.guid, LQR_GUID, sizeof LQR_GUID);
    start_values(&c->s);
    return c;
}

void fmi2FreeInstance(fmi2Component component)
{
    lqr_instance *c = (lqr_instance *)component;
    if (c != NULL) c->release(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn,
                               size_t nCategories, const fmi2String categories[])
{
    (void)nCategories;
    (void)categories;
    ((lqr_instance *)component)->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

/* 0 if the instance is in phase, where caller may run; else 1, the instance failed with the
   refusal "<caller> called in <its phase>". */
static int out_of_phase(lqr_instance *c, const char *caller, int phase)
{
    char message[160];
    if (c->s.phase == phase) return 0;
    snprintf(message, sizeof message, "%s called in %s", caller, PHASE_NAME[c->s.phase]);
    reject(c, message);
    return 1;
}

fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    lqr_instance *c = (lqr_instance *)component;
    char message[160];
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (out_of_phase(c, "setupExperiment", INSTANTIATED)) return fmi2Error;
    if (!isfinite(startTime)) {
        snprintf(message, sizeof message, "setupExperiment: startTime = %.17g is not finite",
                 startTime);
        return reject(c, message);
    }
    c->s.time = c->s.last_successful_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component component)
{
    lqr_instance *c = (lqr_instance *)component;
    if (out_of_phase(c, "enterInitializationMode", INSTANTIATED)) return fmi2Error;
    c->s.phase = INITIALIZING;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component component)
{
    lqr_instance *c = (lqr_instance *)component;
    if (out_of_phase(c, "exitInitializationMode", INITIALIZING)) return fmi2Error;
    c->s.phase = STEPPING;
    if (c->s.failed) return fmi2Error;
    return publish_command(c, "exitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component component)
{
    ((lqr_instance *)component)->s.phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component component)
{
    start_values(&((lqr_instance *)component)->s);
    return fmi2OK;
}

/* ----------------------------------------------------------------------------------------- */
/* Values */
#include "twip_lqr_fmi2_values.c"

/* ----------------------------------------------------------------------------------------- */
/* Co-simulation */

fmi2Status fmi2DoStep(fmi2Component component, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    lqr_instance *c = (lqr_instance *)component;
    const double t = currentCommunicationPoint, h = communicationStepSize;
    char message[MESSAGE_SIZE + 64], caller[96];
    double slack, lag;
    fmi2Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (c->s.phase == TERMINATED) {
        log_discard(c, "doStep rejected: the instance is terminated (fmi2Reset starts it anew)");
        return fmi2Discard;
    }
    if (c->s.phase != STEPPING) {
        snprintf(message, sizeof message, "doStep rejected: the instance is in %s, not in step "
                 "mode (call exitInitializationMode first)", PHASE_NAME[c->s.phase]);
        log_discard(c, message);
        return fmi2Discard;
    }
    if (c->s.failed) {
        snprintf(message, sizeof message, "doStep refused: an earlier call failed: %s",
                 c->s.failure);
        log_error(c, message);
        return fmi2Error;
    }
    if (!(0.0 < h && h <= MAX_STEP_SIZE)) { /* NaN fails both comparisons */
        snprintf(message, sizeof message, "doStep rejected: communicationStepSize = %.17g; "
                 "valid: 0 < step size <= %g s", h, MAX_STEP_SIZE);
        log_discard(c, message);
        return fmi2Discard;
    }
    /* Masters compute communication points in their own arithmetic: accept round-off, as the
       Python slaves do. */
    slack = 1e-9 * (fabs(c->s.time) > 1.0 ? fabs(c->s.time) : 1.0);
    lag = t - c->s.time;
    if (!(-slack <= lag && lag <= slack)) {
        snprintf(message, sizeof message, "doStep rejected: currentCommunicationPoint = %.17g, "
                 "but the last step ended at %.17g", t, c->s.time);
        log_discard(c, message);
        return fmi2Discard;
    }
    snprintf(caller, sizeof caller, "doStep(%.17g, %.17g)", t, h);
    status = publish_command(c, caller);
    if (status != fmi2OK) return status;
    c->s.time = t + h;
    c->s.last_successful_time = c->s.time;
    return fmi2OK;
}

/* ----------------------------------------------------------------------------------------- */
/* FMU state */
#include "twip_lqr_fmi2_state.c"

static fmi2Status refuse_optional(fmi2Component component, fmi2Status status, const char *text)
{
    if (component == NULL) return fmi2Error;
    if (status == fmi2Discard) {
        log_discard((lqr_instance *)component, text);
    } else {
        log_error((lqr_instance *)component, text);
    }
    return status;
}

static double last_successful_time(fmi2Component component)
{
    return ((const lqr_instance *)component)->s.last_successful_time;
}

#include "twip_fmi2_optional.c"
