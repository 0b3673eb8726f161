/* FMI 3.0 Co-Simulation adapter of the native LQR controller (TWIP_LQR_fmi3): a thin layer
   over the FMI 2.0 adapter, as twip_fmi3.c is over the plant's.

   twip_lqr_fmi2.c is compiled into this translation unit with FMI2_FUNCTION_PREFIX set, so that
   its fmi2 functions become internal (twip_lqr_fmi2_fmi2DoStep, ... hidden by
   -fvisibility=hidden). Every FMI 3.0 call maps onto the FMI 2.0 call that does the same work,
   so the law, the checks, the refusals and their messages, the FMU state and its validation are
   one implementation for both FMI versions: the same inputs give the same commands, bit for bit.
   What FMI 3.0 adds is written here:
   - the logger (no printf format) and the memory (calloc and free: FMI 3.0 has no memory
     callbacks) of the FMI 2.0 instance are adapters to the host's;
   - array-valued calls (nValues) are checked to be scalars, the other FMI 3.0 types refused;
   - the independent variable time is a variable (LQR_VR_TIME, after the table's);
   - Co-Simulation only, without event mode (hasEventMode = false): the controller has no
     events, and a step never returns early.
   The calls that only forward, the Float64 and Boolean loops, and all that neither native
   FMI 3.0 FMU has are twip_fmi3_common.c's, shared with twip_fmi3.c and included at the end. */
#define FMI2_FUNCTION_PREFIX twip_lqr_fmi2_
#include "twip_lqr_fmi2.c"

#define TWIP_FMI3_MESSAGE_SIZE MESSAGE_SIZE
/* One fmi2GetReal (fmi2SetReal) per value reference: fmi2GetReal stops at the first bad one,
   and this FMU reports every bad one. */
#define TWIP_FMI3_BATCHED_VALUES 0
#include "twip_fmi3_common.h"

/* The independent variable, right after the table's variables (controller.py writes it so). */
#define LQR_VR_TIME LQR_N_VARIABLES

typedef char lqr_value_references_match[sizeof(fmi2ValueReference) == sizeof(fmi3ValueReference)
                                        ? 1 : -1];

typedef struct {
    host3 host; /* first: new_instance3 fills it */
    lqr_instance *c; /* the FMI 2.0 instance that does the work */
} lqr_instance3;

static fmi2Component inner(fmi3Instance instance) { return ((lqr_instance3 *)instance)->c; }

static void log_error3(fmi3Instance instance, const char *text)
{
    log_error(((lqr_instance3 *)instance)->c, text);
}

static void reject3(fmi3Instance instance, const char *text)
{
    reject(((lqr_instance3 *)instance)->c, text);
}

/* -- common functions ---------------------------------------------------------------------- */

static fmi3Instance instantiate3(const instantiation3 *how)
{
    lqr_instance3 *w;
    fmi2Component c;
    const char *refusal = NULL;
    /* A step never returns early: earlyReturnAllowed has nothing to allow. */
    if (how->type != fmi2CoSimulation) {
        refusal = "fmi3InstantiateModelExchange: " LQR_MODEL_IDENTIFIER " is a Co-Simulation "
                  "FMU only; valid: fmi3InstantiateCoSimulation";
    } else if (how->event_mode_used) {
        refusal = "fmi3InstantiateCoSimulation: eventModeUsed = true, but this FMU has no event "
                  "mode (hasEventMode = false); valid: eventModeUsed = false";
    }
    if (refusal != NULL) {
        if (how->log != NULL) how->log(how->environment, fmi3Error, "logStatusError", refusal);
        return NULL;
    }
    w = (lqr_instance3 *)new_instance3(sizeof *w, &c, twip_lqr_fmi2_fmi2Instantiate, how->name,
                                       fmi2CoSimulation, how->token, how->logging_on,
                                       how->environment, how->log);
    if (w != NULL) w->c = (lqr_instance *)c;
    return w;
}

static int instantiated3(fmi3Instance instance, const char **name)
{
    const lqr_instance *c = ((const lqr_instance3 *)instance)->c;
    *name = PHASE_NAME[c->s.phase];
    return c->s.phase == INSTANTIATED;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    lqr_instance3 *w = (lqr_instance3 *)instance;
    if (w == NULL) return fmi3Error;
    return status3(twip_lqr_fmi2_fmi2ExitInitializationMode(w->c));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    return not_provided(instance, "enterEventMode: this FMU has no event mode (hasEventMode = "
                        "false)");
}

/* No mode beyond the FMI 2.0 instance's phase: nothing to leave. */
static void leave_modes3(fmi3Instance instance) { (void)instance; }

/* -- values -------------------------------------------------------------------------------- */

/* The variable FMI 3.0 adds: time. */
static int added_float64(fmi3ValueReference vr) { return vr == LQR_VR_TIME; }

static fmi2Status get_added_float64(fmi3Instance instance, fmi3ValueReference vr,
                                    fmi3Float64 *value)
{
    (void)vr;
    *value = ((const lqr_instance3 *)instance)->c->s.time;
    return fmi2OK;
}

static fmi2Status set_added_float64(fmi3Instance instance, fmi3ValueReference vr)
{
    (void)vr;
    return reject(((lqr_instance3 *)instance)->c, "setReal rejected: time is the independent "
                  "variable and cannot be set (fmi3EnterInitializationMode's startTime and "
                  "fmi3DoStep set it)");
}

/* -- FMU state: the FMI 2.0 adapter's (plain data, the build's GUID, a checksum) ----------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    lqr_instance3 *w = (lqr_instance3 *)instance;
    if (w == NULL || FMUState == NULL) return fmi3Error;
    return status3(twip_lqr_fmi2_fmi2GetFMUstate(w->c, FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    lqr_instance3 *w = (lqr_instance3 *)instance;
    if (w == NULL) return fmi3Error;
    return status3(twip_lqr_fmi2_fmi2SetFMUstate(w->c, FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    lqr_instance3 *w = (lqr_instance3 *)instance;
    if (w == NULL) return fmi3Error;
    return status3(twip_lqr_fmi2_fmi2FreeFMUstate(w->c, FMUState));
}

/* -- events: none (hasEventMode = false) ------------------------------------------------------ */

static fmi2Status discrete_states3(fmi3Instance instance, fmi2EventInfo *info)
{
    (void)info;
    log_error3(instance, "updateDiscreteStates: this FMU has no event mode (hasEventMode = "
               "false)");
    return fmi2Error;
}

/* -- Model Exchange: not offered; exported because hosts load every FMI 3.0 function ------- */

#define NOT_ME(CALL) CALL ": this FMU is Co-Simulation only (no ModelExchange element)"

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    return not_provided(instance, NOT_ME("enterContinuousTimeMode"));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return not_provided(instance, NOT_ME("completedIntegratorStep"));
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    return not_provided(instance, NOT_ME("setTime"));
}

/* The calls on an array of the states or event indicators, of which it has none. */
#define NO_ARRAY(NAME, TYPE, CALL)                                                             \
    fmi3Status fmi3##NAME(fmi3Instance instance, TYPE values[], size_t n)                      \
    {                                                                                          \
        (void)values;                                                                          \
        (void)n;                                                                               \
        return not_provided(instance, NOT_ME(CALL));                                           \
    }

NO_ARRAY(SetContinuousStates, const fmi3Float64, "setContinuousStates")
NO_ARRAY(GetContinuousStateDerivatives, fmi3Float64, "getContinuousStateDerivatives")
NO_ARRAY(GetEventIndicators, fmi3Float64, "getEventIndicators")
NO_ARRAY(GetContinuousStates, fmi3Float64, "getContinuousStates")
NO_ARRAY(GetNominalsOfContinuousStates, fmi3Float64, "getNominalsOfContinuousStates")

/* -- Co-Simulation ------------------------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    return not_provided(instance, "enterStepMode: this FMU has no event mode (hasEventMode = "
                        "false); it is in step mode after fmi3ExitInitializationMode");
}

/* The FMI 2.0 step: the command at t + h from the inputs set before it. */
static fmi2Status do_step3(fmi3Instance instance, const step3 *step)
{
    lqr_instance *c = ((lqr_instance3 *)instance)->c;
    const fmi2Status status = twip_lqr_fmi2_fmi2DoStep(c, step->t, step->h, step->no_set_prior);
    *step->last_successful_time = c->s.last_successful_time;
    return status;
}

/* The functions both FMI 3.0 adapters answer alike, on what this one gives them. */
#define TWIP_FMI3_NO_SCHEDULED_EXECUTION                                                      \
    LQR_MODEL_IDENTIFIER " is a Co-Simulation FMU only; valid: fmi3InstantiateCoSimulation"
/* No states and no event indicators: the true answers, so a host's inquiry succeeds. */
#define TWIP_FMI3_N_EVENT_INDICATORS 0
#define TWIP_FMI3_N_CONTINUOUS_STATES 0
#include "twip_fmi3_common.c"
