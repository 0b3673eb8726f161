/* What the two FMI 3.0 adapters (twip_fmi3.c, twip_lqr_fmi3.c) share, and what each must give
   twip_fmi3_common.c, which it includes at the end of its single translation unit.

   Each adapter compiles its FMI 2.0 adapter into the same translation unit with
   FMI2_FUNCTION_PREFIX set, so fmi2DoStep, fmi2GetBoolean, ... name that adapter's hidden
   functions here too; the shared code calls them on inner(instance). It holds the host side
   of the logger (host3, forward_log), the argument checks of array-valued calls, the calls
   that only forward (debug logging, freeing, Boolean values), the entry points whose long
   signatures the standard fixes (instantiation, fmi3DoStep, fmi3UpdateDiscreteStates: each
   checks its arguments and hands the rest to the adapter's hook) and the part of FMI 3.0 that
   neither FMU has: the types without a variable (Float32, the integers, String, Binary,
   Clock), per-element dependencies, directional and adjoint derivatives, configuration mode,
   clocks, Scheduled Execution and output derivatives. Each refusal is written once, so both
   FMUs word it alike.

   Before this header an adapter defines TWIP_FMI3_MESSAGE_SIZE (its FMI 2.0 code's message
   buffer) and TWIP_FMI3_BATCHED_VALUES; before twip_fmi3_common.c,
   TWIP_FMI3_NO_SCHEDULED_EXECUTION (the refusal of fmi3InstantiateScheduledExecution, naming
   the interfaces offered instead), TWIP_FMI3_N_EVENT_INDICATORS and
   TWIP_FMI3_N_CONTINUOUS_STATES. */
#ifndef TWIP_FMI3_COMMON_H
#define TWIP_FMI3_COMMON_H

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "third_party/fmi2Functions.h"
#include "third_party/fmi3Functions.h"

#ifndef TWIP_FMI3_MESSAGE_SIZE
#error "define TWIP_FMI3_MESSAGE_SIZE, the FMI 2.0 adapter's message size, before this header"
#endif
#ifndef TWIP_FMI3_BATCHED_VALUES
#error "define TWIP_FMI3_BATCHED_VALUES: 1 for one fmi2GetReal/SetReal per call, 0 for one each"
#endif

/* The host's logger, the FMI 2.0 instance's componentEnvironment (forward_log's). */
typedef struct {
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log;
} host3;

/* The FMI 2.0 status as FMI 3.0's: the same numbers up to fmi2Fatal (fmi2Pending has none). */
static fmi3Status status3(fmi2Status status)
{
    return status <= fmi2Fatal ? (fmi3Status)status : fmi3Error;
}

/* The FMI 2.0 code's logger: its messages arrive as printf formats ("%" doubled). */
static void forward_log(fmi2ComponentEnvironment environment, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    const host3 *host = (const host3 *)environment;
    char text[2 * TWIP_FMI3_MESSAGE_SIZE];
    va_list args;
    (void)name; /* an FMI 3.0 host tells its instances apart by instanceEnvironment */
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    host->log(host->environment, status3(status), category, text);
}

/* The FMI 2.0 adapter's fmi2Instantiate (hidden under its prefix). */
typedef fmi2Component (*instantiate2)(fmi2String instanceName, fmi2Type fmuType,
                                      fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                      const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                      fmi2Boolean loggingOn);

/* A new FMI 3.0 instance of size bytes, zeroed (the adapter's instance struct, whose first
   member is its host3), and in *inner the FMI 2.0 instance it wraps, made by instantiate. The
   host3 gets the host's logger, to which forward_log hands the FMI 2.0 code's messages (it
   logs its refusals, a wrong token, before it returns NULL); the FMI 2.0 memory is calloc and
   free, since FMI 3.0 has no memory callbacks. NULL, nothing allocated, if either fails. */
static void *new_instance3(size_t size, fmi2Component *inner, instantiate2 instantiate,
                           fmi3String instanceName, fmi2Type type, fmi3String token,
                           fmi3Boolean loggingOn, fmi3InstanceEnvironment environment,
                           fmi3LogMessageCallback logMessage)
{
    host3 *host = (host3 *)calloc(1, size);
    if (host == NULL) return NULL;
    host->environment = environment;
    host->log = logMessage;
    {
        const fmi2CallbackFunctions callbacks = {
            logMessage != NULL ? forward_log : NULL, calloc, free, NULL, host,
        };
        *inner = instantiate(instanceName, type, token, NULL, &callbacks, fmi2False,
                             loggingOn ? fmi2True : fmi2False);
    }
    if (*inner == NULL) {
        free(host);
        return NULL;
    }
    return host;
}

/* 0 if fmi3DoStep's out arguments can be written, then set to "no event, no early return, go
   on"; else 1. */
static int step_outputs(fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                        fmi3Boolean *earlyReturn, const fmi3Float64 *lastSuccessfulTime)
{
    if (eventHandlingNeeded == NULL || terminateSimulation == NULL || earlyReturn == NULL
        || lastSuccessfulTime == NULL)
        return 1;
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    return 0;
}

/* Given by each adapter: the FMI 2.0 instance that does the work of a non-NULL instance, the
   instance's error log (through the FMI 2.0 instance's logger and categories), and the refusal
   that also fails the instance (the FMI 2.0 code's reject). */
static fmi2Component inner(fmi3Instance instance);
static void log_error3(fmi3Instance instance, const char *text);
static void reject3(fmi3Instance instance, const char *text);

/* Given by each adapter: whether the instance is in the instantiated phase (else
   fmi3EnterInitializationMode is refused), with the phase's name in *name; and what it undoes
   of its own when the instance is terminated or reset. */
static int instantiated3(fmi3Instance instance, const char **name);
static void leave_modes3(fmi3Instance instance);

/* Given by each adapter: whether a value reference is a Float64 the FMI 3.0 adapter adds (time,
   ...), not the FMI 2.0 code's; its value; the refusal (logged, the instance failed) to set it. */
static int added_float64(fmi3ValueReference vr);
static fmi2Status get_added_float64(fmi3Instance instance, fmi3ValueReference vr,
                                    fmi3Float64 *value);
static fmi2Status set_added_float64(fmi3Instance instance, fmi3ValueReference vr);

/* What fmi3InstantiateModelExchange and fmi3InstantiateCoSimulation pass on to the adapter's
   instantiate3: their arguments that the adapters use (the Co-Simulation flags false in Model
   Exchange). */
typedef struct {
    fmi3String name, token;
    fmi2Type type;
    fmi3Boolean logging_on, event_mode_used, early_return_allowed;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log;
} instantiation3;

/* Given by each adapter: a new instance as asked, or NULL with the refusal logged to how->log
   (when there is one). twip_fmi3_common.c refuses what neither FMU offers first. */
static fmi3Instance instantiate3(const instantiation3 *how);

/* What fmi3DoStep passes on to the adapter's do_step3, its out arguments checked and set to
   "no event, no early return, go on". */
typedef struct {
    fmi3Float64 t, h;
    fmi2Boolean no_set_prior;
    fmi3Boolean *event_handling_needed, *early_return;
    fmi3Float64 *last_successful_time;
} step3;

/* Given by each adapter: fmi3DoStep of a non-NULL instance. */
static fmi2Status do_step3(fmi3Instance instance, const step3 *step);

/* Given by each adapter: fmi3UpdateDiscreteStates of a non-NULL instance, into info (zeroed). */
static fmi2Status discrete_states3(fmi3Instance instance, fmi2EventInfo *info);

/* In twip_fmi3_common.c. A get or set of a type this FMU has no variable of, an error per value
   reference; a set (set != 0) fails the instance, as fmi2SetInteger does. */
static fmi3Status absent(fmi3Instance instance, const char *caller, const char *type,
                         const fmi3ValueReference vr[], size_t n, int set);

/* In twip_fmi3_common.c. An optional FMI 3.0 function this FMU does not provide: logs text,
   returns fmi3Error. */
static fmi3Status not_provided(fmi3Instance instance, const char *text);

/* In twip_fmi3_common.c. 0 if an array-valued call's arguments can be read and it passes one
   value per value reference (every variable of both FMUs is a scalar); else 1, logged when
   there is an instance to log to. The FMI 2.0 functions then check every value reference. */
static int bad_arguments(fmi3Instance instance, const char *caller, const void *vr, size_t nvr,
                         const void *values, size_t nValues);

#endif
