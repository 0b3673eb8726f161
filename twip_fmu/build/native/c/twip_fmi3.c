/* FMI 3.0 Co-Simulation and Model Exchange for the TWIP plant: a thin layer over the FMI 2.0
   adapter. It knows no physics and repeats none of the FMI 2.0 FMU's checks.

   twip_fmi2.c is compiled into this translation unit with FMI2_FUNCTION_PREFIX set, so that its
   fmi2 functions become internal (twip_fmi2_fmi2DoStep, ... hidden by -fvisibility=hidden) and
   its instance, checks, messages, state validation and serialization helpers are at hand here.
   Every FMI 3.0 call maps onto the FMI 2.0 call that does the same work; what FMI 3.0 adds is
   written here:
   - the logger (fmi3LogMessageCallback, no printf format) and the memory (calloc and free: FMI
     3.0 has no memory callbacks) of the FMI 2.0 instance are adapters to the host's;
   - array-valued calls (nValues) are checked to be scalars, the other FMI 3.0 types refused;
   - the fall's event indicator is a variable, fall_indicator (TWIP_VR_FALL_INDICATOR), and
     so is the independent variable, time (TWIP_VR_TIME);
   - Co-Simulation may return early at the fall (earlyReturnAllowed) and then asks for event
     mode (eventModeUsed); the FMU state records whether the instance is in that event mode.
   A rejected value, step or state gets the FMI 2.0 FMU's message, word for word, and the same
   status: one implementation of the refusals for both FMI versions. The calls that only
   forward, the Float64 and Boolean loops, and all that neither native FMI 3.0 FMU has (other
   types, clocks, derivatives, ...) are twip_fmi3_common.c's, shared with twip_lqr_fmi3.c and
   included at the end; this file gives it what twip_fmi3_common.h lists (inner, log_error3,
   reject3, instantiate3, do_step3, discrete_states3, the phase and modes, the added Float64s). */
#define FMI2_FUNCTION_PREFIX twip_fmi2_
#include "twip_fmi2.c"

#define TWIP_FMI3_MESSAGE_SIZE TWIP_MESSAGE_SIZE
/* One fmi2GetReal (fmi2SetReal) for all the table's variables of a call, when it names none of
   the added ones: the derivatives are computed once. */
#define TWIP_FMI3_BATCHED_VALUES 1
#include "twip_fmi3_common.h"
#include "twip_fmi3_config.h"

/* The FMI 2.0 calls take the host's value references as they are. */
typedef char value_references_match[sizeof(fmi2ValueReference) == sizeof(fmi3ValueReference)
                                    ? 1 : -1];

typedef struct {
    host3 host; /* first: new_instance3 fills it */
    instance *m; /* the FMI 2.0 instance that does the work */
    int event_mode_used, early_return_allowed;
    int cs_event; /* Co-Simulation in event mode (only with eventModeUsed) */
} instance3;

/* What fmi3GetFMUState saves: the FMI 2.0 instance's state and the event mode flag. No
   padding: model_state's size is a multiple of 8. */
typedef struct {
    model_state s;
    int cs_event, reserved;
} state3;
static const char STATE3_MAGIC[8] = {'T', 'W', 'I', 'P', 's', 't', 'a', '3'};

static void log3(const instance3 *w, fmi2Status status, const char *text)
{
    log_message(w->m, status, text);
}

static fmi2Component inner(fmi3Instance instance) { return ((instance3 *)instance)->m; }

static void log_error3(fmi3Instance instance, const char *text)
{
    log3((const instance3 *)instance, fmi2Error, text);
}

static void reject3(fmi3Instance instance, const char *text)
{
    reject(((instance3 *)instance)->m, text);
}

static int acceptable3(const instance3 *w, const state3 *state, const char *caller);

static int state3_acceptable(const void *owner, const void *state, const char *caller)
{
    return acceptable3((const instance3 *)owner, (const state3 *)state, caller);
}

static const state_kind STATE3 = {STATE3_MAGIC, sizeof(state3), state3_acceptable};

/* -- common functions ---------------------------------------------------------------------- */

static fmi3Instance instantiate3(const instantiation3 *how)
{
    const char *caller = how->type == fmi2ModelExchange ? "fmi3InstantiateModelExchange"
                                                        : "fmi3InstantiateCoSimulation";
    instance3 *w;
    fmi2Component m;
    char message[TWIP_MESSAGE_SIZE];
    if (how->token == NULL || strcmp(how->token, TWIP_GUID) != 0) {
        if (how->log != NULL) {
            format(message, sizeof message, "%s: instantiationToken %s is not this FMU's, %s",
                   caller, how->token != NULL ? how->token : "(NULL)", TWIP_GUID);
            how->log(how->environment, fmi3Error, CATEGORY[CAT_ERROR], message);
        }
        return NULL;
    }
    w = (instance3 *)new_instance3(sizeof *w, &m, twip_fmi2_fmi2Instantiate, how->name,
                                   how->type, TWIP_GUID, how->logging_on, how->environment,
                                   how->log);
    if (w == NULL) return NULL;
    w->m = (instance *)m;
    w->event_mode_used = how->event_mode_used;
    w->early_return_allowed = how->early_return_allowed;
    /* The FMI 2.0 code serializes this adapter's state (the event mode flag too). */
    w->m->state = &STATE3;
    w->m->state_owner = w;
    return w;
}

static int instantiated3(fmi3Instance instance, const char **name)
{
    const model_state *s = &((const instance3 *)instance)->m->s;
    *name = PHASE_NAME[s->phase];
    return s->phase == PHASE_INSTANTIATED;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    instance3 *w = (instance3 *)instance;
    fmi2Status status;
    if (w == NULL) return fmi3Error;
    status = twip_fmi2_fmi2ExitInitializationMode(w->m);
    /* FMI 3.0: a Co-Simulation instance with eventModeUsed starts in event mode. */
    if (status == fmi2OK && w->m->s.type == fmi2CoSimulation) w->cs_event = w->event_mode_used;
    return status3(status);
}

/* 0 if a Co-Simulation instance may enter or leave event mode now; else -1, logged. */
static int cs_event_allowed(instance3 *w, const char *caller, int in_event)
{
    char message[TWIP_MESSAGE_SIZE];
    if (!w->event_mode_used) {
        format(message, sizeof message, "%s: Co-Simulation event mode needs eventModeUsed = "
               "true at fmi3InstantiateCoSimulation", caller);
    } else if (w->m->s.failed) {
        format(message, sizeof message, "%s refused: an earlier call failed: %s", caller,
               w->m->s.failure);
    } else if (w->m->s.phase != PHASE_STEP || w->cs_event != in_event) {
        format(message, sizeof message, "%s called in %s", caller,
               w->cs_event ? "event mode" : PHASE_NAME[w->m->s.phase]);
    } else {
        return 0;
    }
    log3(w, fmi2Error, message);
    return -1;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    if (w->m->s.type == fmi2ModelExchange) return status3(twip_fmi2_fmi2EnterEventMode(w->m));
    if (cs_event_allowed(w, "enterEventMode", 0)) return fmi3Error;
    w->cs_event = 1;
    return fmi3OK;
}

/* Terminated or reset, a Co-Simulation instance is no longer in event mode. */
static void leave_modes3(fmi3Instance instance) { ((instance3 *)instance)->cs_event = 0; }

/* -- values -------------------------------------------------------------------------------- */

static fmi2Status fall_indicator(const instance3 *w, fmi3Float64 *value)
{
    const model_state *s = &w->m->s;
    /* Positive while upright; after the fall a constant, so that no further event fires. */
    *value = s->fallen ? 1.0 : HALF_PI - fabs(s->y[TWIP_PHI]);
    if (isfinite(*value)) return fmi2OK;
    return not_finite(w->m, "getFloat64", state_variable(TWIP_PHI), s->y[TWIP_PHI], s->y);
}

/* The variables FMI 3.0 adds: the event indicator and time. */
static int added_float64(fmi3ValueReference vr)
{
    return vr == TWIP_VR_FALL_INDICATOR || vr == TWIP_VR_TIME;
}

static fmi2Status get_added_float64(fmi3Instance instance, fmi3ValueReference vr,
                                    fmi3Float64 *value)
{
    const instance3 *w = (const instance3 *)instance;
    if (vr == TWIP_VR_FALL_INDICATOR) return fall_indicator(w, value);
    *value = w->m->s.time;
    return fmi2OK;
}

static fmi2Status set_added_float64(fmi3Instance instance, fmi3ValueReference vr)
{
    instance3 *w = (instance3 *)instance;
    if (vr == TWIP_VR_FALL_INDICATOR) {
        reject(w->m, "setReal rejected: " TWIP_FALL_INDICATOR_NAME " is a calculated output "
               "and cannot be set");
    } else {
        reject(w->m, "setReal rejected: " TWIP_TIME_NAME " is the independent variable and "
               "cannot be set (fmi3EnterInitializationMode's startTime, fmi3DoStep and, in "
               "Model Exchange, fmi3SetTime set it)");
    }
    return fmi2Error;
}

/* -- FMU state ----------------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    instance3 *w = (instance3 *)instance;
    state3 *state;
    if (w == NULL || FMUState == NULL) return fmi3Error;
    state = (state3 *)state_memory(w->m, "getFMUState", *FMUState, sizeof(state3));
    if (state == NULL) return fmi3Error;
    memcpy(&state->s, &w->m->s, sizeof state->s);
    state->cs_event = w->cs_event;
    state->reserved = 0;
    *FMUState = state;
    return fmi3OK;
}

/* 0 if the state can be taken (the FMI 2.0 FMU's checks, then the event mode flag); else -1,
   logged. */
static int acceptable3(const instance3 *w, const state3 *state, const char *caller)
{
    char message[TWIP_MESSAGE_SIZE];
    if (acceptable(w->m, &state->s, caller) != 0) return -1;
    if (state->reserved == 0 && (state->cs_event == 0
                                 || (state->cs_event == 1 && w->event_mode_used
                                     && state->s.phase == PHASE_STEP))) {
        return 0;
    }
    format(message, sizeof message, "%s rejected: the state's event mode flag = %d; valid: 0, "
           "or 1 in Co-Simulation step phase with eventModeUsed; the instance is unchanged",
           caller, state->cs_event);
    log3(w, fmi2Error, message);
    return -1;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    instance3 *w = (instance3 *)instance;
    const state3 *state = (const state3 *)FMUState;
    if (w == NULL) return fmi3Error;
    if (state == NULL) {
        log3(w, fmi2Error, "setFMUState rejected: the state is NULL");
        return fmi3Error;
    }
    if (acceptable3(w, state, "setFMUState") != 0) return fmi3Error;
    memcpy(&w->m->s, &state->s, sizeof w->m->s);
    w->cs_event = state->cs_event;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    if (instance == NULL || FMUState == NULL) return fmi3Error;
    free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

/* -- events -------------------------------------------------------------------------------- */

static fmi2Status discrete_states3(fmi3Instance instance, fmi2EventInfo *info)
{
    instance3 *w = (instance3 *)instance;
    if (w->m->s.type == fmi2ModelExchange) return twip_fmi2_fmi2NewDiscreteStates(w->m, info);
    /* Co-Simulation: the step that found the fall has already put the body on the ground; the
       event only shows the host the instant. */
    return cs_event_allowed(w, "updateDiscreteStates", 1) ? fmi2Error : fmi2OK;
}

/* -- Model Exchange ------------------------------------------------------------------------ */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    return status3(twip_fmi2_fmi2EnterContinuousTimeMode(w->m));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation)
{
    instance3 *w = (instance3 *)instance;
    fmi2Boolean event = fmi2False, terminate = fmi2False;
    fmi2Status status;
    if (w == NULL || enterEventMode == NULL || terminateSimulation == NULL) return fmi3Error;
    status = twip_fmi2_fmi2CompletedIntegratorStep(
        w->m, noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False, &event, &terminate);
    *enterEventMode = event != fmi2False;
    *terminateSimulation = terminate != fmi2False;
    return status3(status);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    return status3(twip_fmi2_fmi2SetTime(w->m, time));
}

/* The Model Exchange calls on an array of the states or event indicators: the FMI 2.0 call on
   the same array, which checks its size. */
#define FORWARD_ARRAY(NAME, TYPE, FMI2_CALL)                                                   \
    fmi3Status fmi3##NAME(fmi3Instance instance, TYPE values[], size_t n)                      \
    {                                                                                          \
        if (instance == NULL) return fmi3Error;                                                \
        return status3(FMI2_CALL(inner(instance), values, n));                                 \
    }

FORWARD_ARRAY(SetContinuousStates, const fmi3Float64, twip_fmi2_fmi2SetContinuousStates)
FORWARD_ARRAY(GetContinuousStateDerivatives, fmi3Float64, twip_fmi2_fmi2GetDerivatives)
FORWARD_ARRAY(GetEventIndicators, fmi3Float64, twip_fmi2_fmi2GetEventIndicators)
FORWARD_ARRAY(GetContinuousStates, fmi3Float64, twip_fmi2_fmi2GetContinuousStates)
FORWARD_ARRAY(GetNominalsOfContinuousStates, fmi3Float64,
              twip_fmi2_fmi2GetNominalsOfContinuousStates)

/* -- Co-Simulation ------------------------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    if (w->m->s.type != fmi2CoSimulation) {
        log3(w, fmi2Error, "enterStepMode: a Co-Simulation function, but the instance was "
             "instantiated for Model Exchange");
        return fmi3Error;
    }
    if (cs_event_allowed(w, "enterStepMode", 1)) return fmi3Error;
    w->cs_event = 0;
    return fmi3OK;
}

/* The FMI 2.0 step; with earlyReturnAllowed it ends at the fall, the body on the ground, and
   with eventModeUsed it asks for event mode there. Without, the outputs are the FMI 2.0 FMU's
   at every communication point. */
static fmi2Status do_step3(fmi3Instance instance, const step3 *step)
{
    instance3 *w = (instance3 *)instance;
    fmi2Status status;
    int was_fallen;
    *step->last_successful_time = w->m->s.time;
    if (w->cs_event) {
        log3(w, fmi2Error, "doStep rejected: the instance is in event mode (call "
             "fmi3EnterStepMode first)");
        return fmi2Error;
    }
    was_fallen = w->m->s.fallen;
    status = twip_fmi2_fmi2DoStep(w->m, step->t, step->h, step->no_set_prior);
    if (status == fmi2OK && !was_fallen && w->m->s.fallen && w->early_return_allowed
        && !TWIP_DO_NOTHING) {
        const double t_fall = w->m->s.solver.event_time;
        if (t_fall < w->m->s.time) {
            set_time(&w->m->s, t_fall);
            *step->early_return = true;
        }
        *step->event_handling_needed = w->event_mode_used != 0;
    }
    *step->last_successful_time = w->m->s.time;
    return status;
}

/* The functions both FMI 3.0 adapters answer alike, on what this one gives them. */
#define TWIP_FMI3_NO_SCHEDULED_EXECUTION "this FMU offers Model Exchange and Co-Simulation only"
#define TWIP_FMI3_N_EVENT_INDICATORS 1 /* the fall */
#define TWIP_FMI3_N_CONTINUOUS_STATES TWIP_N_STATES
#include "twip_fmi3_common.c"
