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
   status: one implementation of the refusals for both FMI versions. */
#define FMI2_FUNCTION_PREFIX twip_fmi2_
#include "twip_fmi2.c"

#include "fmi3Functions.h"
#include "twip_fmi3_config.h"

/* The FMI 2.0 calls take the host's value references as they are. */
typedef char value_references_match[sizeof(fmi2ValueReference) == sizeof(fmi3ValueReference)
                                    ? 1 : -1];

typedef struct {
    instance *m; /* the FMI 2.0 instance that does the work */
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log;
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

static fmi3Status status3(fmi2Status status)
{
    return status <= fmi2Fatal ? (fmi3Status)status : fmi3Error;
}

/* The FMI 2.0 code's logger: its messages arrive as printf formats ("%" doubled). */
static void forward_log(fmi2ComponentEnvironment environment, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    const instance3 *w = (const instance3 *)environment;
    char text[2 * TWIP_MESSAGE_SIZE];
    va_list args;
    (void)name; /* an FMI 3.0 host tells its instances apart by instanceEnvironment */
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    w->log(w->environment, status3(status), category, text);
}

static void log3(const instance3 *w, fmi2Status status, const char *text)
{
    log_message(w->m, status, text);
}

static instance3 *instantiate(fmi3String instanceName, fmi2Type type,
                              fmi3String instantiationToken, fmi3Boolean loggingOn,
                              fmi3InstanceEnvironment environment,
                              fmi3LogMessageCallback logMessage, const char *caller)
{
    instance3 *w;
    char message[TWIP_MESSAGE_SIZE];
    if (instantiationToken == NULL || strcmp(instantiationToken, TWIP_GUID) != 0) {
        if (logMessage != NULL) {
            format(message, sizeof message, "%s: instantiationToken %s is not this FMU's, %s",
                   caller, instantiationToken != NULL ? instantiationToken : "(NULL)",
                   TWIP_GUID);
            logMessage(environment, fmi3Error, CATEGORY[CAT_ERROR], message);
        }
        return NULL;
    }
    w = (instance3 *)calloc(1, sizeof *w);
    if (w == NULL) return NULL;
    w->environment = environment;
    w->log = logMessage;
    {
        const fmi2CallbackFunctions callbacks = {
            logMessage != NULL ? forward_log : NULL, calloc, free, NULL, w,
        };
        w->m = (instance *)twip_fmi2_fmi2Instantiate(instanceName, type, TWIP_GUID, NULL,
                                                     &callbacks, fmi2False,
                                                     loggingOn ? fmi2True : fmi2False);
    }
    if (w->m == NULL) {
        free(w);
        return NULL;
    }
    return w;
}

/* -- common functions ---------------------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    return status3(twip_fmi2_fmi2SetDebugLogging(w->m, loggingOn ? fmi2True : fmi2False,
                                                 nCategories, categories));
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)resourcePath; /* the model needs no resources */
    (void)visible;
    return instantiate(instanceName, fmi2ModelExchange, instantiationToken, loggingOn,
                       instanceEnvironment, logMessage, "fmi3InstantiateModelExchange");
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    instance3 *w;
    (void)resourcePath;
    (void)visible;
    (void)intermediateUpdate; /* providesIntermediateUpdate = false: never called */
    if (nRequiredIntermediateVariables > 0 && logMessage != NULL) {
        (void)requiredIntermediateVariables;
        logMessage(instanceEnvironment, fmi3Error, CATEGORY[CAT_ERROR],
                   "fmi3InstantiateCoSimulation: requiredIntermediateVariables given, but this "
                   "FMU provides no intermediate update (providesIntermediateUpdate = false)");
    }
    if (nRequiredIntermediateVariables > 0) return NULL;
    w = instantiate(instanceName, fmi2CoSimulation, instantiationToken, loggingOn,
                    instanceEnvironment, logMessage, "fmi3InstantiateCoSimulation");
    if (w != NULL) {
        w->event_mode_used = eventModeUsed;
        w->early_return_allowed = earlyReturnAllowed;
    }
    return w;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessage != NULL) {
        logMessage(instanceEnvironment, fmi3Error, CATEGORY[CAT_ERROR],
                   "fmi3InstantiateScheduledExecution: this FMU offers Model Exchange and "
                   "Co-Simulation only");
    }
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return;
    twip_fmi2_fmi2FreeInstance(w->m);
    free(w);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    instance3 *w = (instance3 *)instance;
    fmi2Status setup;
    char message[TWIP_MESSAGE_SIZE];
    if (w == NULL) return fmi3Error;
    if (w->m->s.phase != PHASE_INSTANTIATED) {
        format(message, sizeof message, "enterInitializationMode called in %s",
               PHASE_NAME[w->m->s.phase]);
        reject(w->m, message);
        return fmi3Error;
    }
    setup = twip_fmi2_fmi2SetupExperiment(w->m, toleranceDefined ? fmi2True : fmi2False,
                                          tolerance, startTime,
                                          stopTimeDefined ? fmi2True : fmi2False, stopTime);
    if (setup > fmi2Warning) return status3(setup);
    if (twip_fmi2_fmi2EnterInitializationMode(w->m) != fmi2OK) return fmi3Error;
    return status3(setup);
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

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    w->cs_event = 0;
    return status3(twip_fmi2_fmi2Terminate(w->m));
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    w->cs_event = 0;
    return status3(twip_fmi2_fmi2Reset(w->m));
}

/* -- values -------------------------------------------------------------------------------- */

/* 1 if the call passes one value per value reference (every variable here is a scalar). */
static int scalars(instance3 *w, const char *caller, size_t nValueReferences, size_t nValues)
{
    char message[TWIP_MESSAGE_SIZE];
    if (nValues == nValueReferences) return 1;
    format(message, sizeof message, "%s: nValues = %lu, but nValueReferences = %lu; every "
           "variable of this FMU is a scalar", caller, (unsigned long)nValues,
           (unsigned long)nValueReferences);
    log3(w, fmi2Error, message);
    return 0;
}

static fmi2Status fall_indicator(instance3 *w, fmi3Float64 *value)
{
    const model_state *s = &w->m->s;
    /* Positive while upright; after the fall a constant, so that no further event fires. */
    *value = s->fallen ? 1.0 : HALF_PI - fabs(s->y[TWIP_PHI]);
    if (isfinite(*value)) return fmi2OK;
    return not_finite(w->m, "getFloat64", state_variable(TWIP_PHI), s->y[TWIP_PHI], s->y);
}

/* 1 if a value reference is one of the variables FMI 3.0 adds: the event indicator, time. */
static int has_fmi3_variable(const fmi3ValueReference vr[], size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        if (vr[i] == TWIP_VR_FALL_INDICATOR || vr[i] == TWIP_VR_TIME) return 1;
    }
    return 0;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    instance3 *w = (instance3 *)instance;
    fmi2Status status = fmi2OK, one;
    size_t i;
    if (w == NULL || (nValueReferences > 0 && (valueReferences == NULL || values == NULL)))
        return fmi3Error;
    if (!scalars(w, "getFloat64", nValueReferences, nValues)) return fmi3Error;
    if (!has_fmi3_variable(valueReferences, nValueReferences)) {
        /* One call: the derivatives are computed once for all that are asked for. */
        return status3(twip_fmi2_fmi2GetReal(w->m, (const fmi2ValueReference *)valueReferences,
                                             nValueReferences, values));
    }
    for (i = 0; i < nValueReferences; ++i) {
        const fmi2ValueReference vr = valueReferences[i];
        if (vr == TWIP_VR_FALL_INDICATOR) {
            one = fall_indicator(w, &values[i]);
        } else if (vr == TWIP_VR_TIME) {
            values[i] = w->m->s.time;
            one = fmi2OK;
        } else {
            one = twip_fmi2_fmi2GetReal(w->m, &vr, 1, &values[i]);
        }
        if (one > status) status = one;
    }
    return status3(status);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    instance3 *w = (instance3 *)instance;
    fmi2Status status = fmi2OK, one;
    size_t i;
    if (w == NULL || (nValueReferences > 0 && (valueReferences == NULL || values == NULL)))
        return fmi3Error;
    if (!scalars(w, "setFloat64", nValueReferences, nValues)) return fmi3Error;
    if (!has_fmi3_variable(valueReferences, nValueReferences)) {
        return status3(twip_fmi2_fmi2SetReal(w->m, (const fmi2ValueReference *)valueReferences,
                                             nValueReferences, values));
    }
    for (i = 0; i < nValueReferences; ++i) {
        const fmi2ValueReference vr = valueReferences[i];
        if (vr == TWIP_VR_FALL_INDICATOR) {
            reject(w->m, "setReal rejected: " TWIP_FALL_INDICATOR_NAME " is a calculated "
                   "output and cannot be set");
            one = fmi2Error;
        } else if (vr == TWIP_VR_TIME) {
            reject(w->m, "setReal rejected: " TWIP_TIME_NAME " is the independent variable and "
                   "cannot be set (fmi3EnterInitializationMode's startTime, fmi3DoStep and, "
                   "in Model Exchange, fmi3SetTime set it)");
            one = fmi2Error;
        } else {
            one = twip_fmi2_fmi2SetReal(w->m, &vr, 1, &values[i]);
        }
        if (one > status) status = one;
    }
    return status3(status);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues)
{
    instance3 *w = (instance3 *)instance;
    fmi2Status status = fmi2OK, one;
    size_t i;
    if (w == NULL || (nValueReferences > 0 && (valueReferences == NULL || values == NULL)))
        return fmi3Error;
    if (!scalars(w, "getBoolean", nValueReferences, nValues)) return fmi3Error;
    for (i = 0; i < nValueReferences; ++i) {
        const fmi2ValueReference vr = valueReferences[i];
        fmi2Boolean value = fmi2False;
        one = twip_fmi2_fmi2GetBoolean(w->m, &vr, 1, &value);
        values[i] = value != fmi2False;
        if (one > status) status = one;
    }
    return status3(status);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    instance3 *w = (instance3 *)instance;
    fmi2Status status = fmi2OK, one;
    size_t i;
    if (w == NULL || (nValueReferences > 0 && (valueReferences == NULL || values == NULL)))
        return fmi3Error;
    if (!scalars(w, "setBoolean", nValueReferences, nValues)) return fmi3Error;
    for (i = 0; i < nValueReferences; ++i) {
        const fmi2ValueReference vr = valueReferences[i];
        const fmi2Boolean value = values[i] ? fmi2True : fmi2False;
        one = twip_fmi2_fmi2SetBoolean(w->m, &vr, 1, &value);
        if (one > status) status = one;
    }
    return status3(status);
}

/* A get or set of a type this FMU has no variable of: an error per value reference; a set
   fails the instance, as fmi2SetInteger does. */
static fmi3Status absent(instance3 *w, const char *caller, const char *type,
                         const fmi3ValueReference vr[], size_t n, int set)
{
    char message[TWIP_MESSAGE_SIZE];
    size_t i;
    if (w == NULL || (n > 0 && vr == NULL)) return fmi3Error;
    for (i = 0; i < n; ++i) {
        format(message, sizeof message, "%s%s: value reference %u: this FMU has no %s", caller,
               set ? " rejected" : "", (unsigned)vr[i], type);
        if (set) {
            reject(w->m, message);
        } else {
            log3(w, fmi2Error, message);
        }
    }
    return n > 0 ? fmi3Error : fmi3OK;
}

#define NO_GET(TYPE, NAME)                                                                     \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, TYPE values[], size_t nValues)           \
    {                                                                                          \
        if (values != NULL) memset(values, 0, nValues * sizeof *values);                       \
        return absent((instance3 *)instance, "get" #NAME, #NAME, valueReferences,              \
                      nValueReferences, 0);                                                    \
    }
#define NO_SET(TYPE, NAME)                                                                     \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, const TYPE values[], size_t nValues)     \
    {                                                                                          \
        (void)values;                                                                          \
        (void)nValues;                                                                         \
        return absent((instance3 *)instance, "set" #NAME, #NAME, valueReferences,              \
                      nValueReferences, 1);                                                    \
    }
#define NO_TYPE(TYPE, NAME) NO_GET(TYPE, NAME) NO_SET(TYPE, NAME)

NO_TYPE(fmi3Float32, Float32)
NO_TYPE(fmi3Int8, Int8)
NO_TYPE(fmi3UInt8, UInt8)
NO_TYPE(fmi3Int16, Int16)
NO_TYPE(fmi3UInt16, UInt16)
NO_TYPE(fmi3Int32, Int32)
NO_TYPE(fmi3UInt32, UInt32)
NO_TYPE(fmi3Int64, Int64)
NO_TYPE(fmi3UInt64, UInt64)
NO_SET(fmi3String, String)

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3String values[], size_t nValues)
{
    size_t i;
    for (i = 0; values != NULL && i < nValues; ++i) values[i] = "";
    return absent((instance3 *)instance, "getString", "String", valueReferences,
                  nValueReferences, 0);
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues)
{
    size_t i;
    for (i = 0; i < nValues; ++i) {
        if (valueSizes != NULL) valueSizes[i] = 0;
        if (values != NULL) values[i] = NULL;
    }
    return absent((instance3 *)instance, "getBinary", "Binary", valueReferences,
                  nValueReferences, 0);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return absent((instance3 *)instance, "setBinary", "Binary", valueReferences,
                  nValueReferences, 1);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    size_t i;
    for (i = 0; values != NULL && i < nValueReferences; ++i) values[i] = fmi3ClockInactive;
    return absent((instance3 *)instance, "getClock", "Clock", valueReferences, nValueReferences,
                  0);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)values;
    return absent((instance3 *)instance, "setClock", "Clock", valueReferences, nValueReferences,
                  1);
}

/* An optional FMI 3.0 function this FMU does not provide: fmi3Error with the reason. */
static fmi3Status not_provided(fmi3Instance instance, const char *text)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    log3(w, fmi2Error, text);
    return fmi3Error;
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference;
    if (nDependencies != NULL) *nDependencies = 0;
    return not_provided(instance, "getNumberOfVariableDependencies: not provided "
                        "(providesPerElementDependencies = false; see ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return not_provided(instance, "getVariableDependencies: not provided "
                        "(providesPerElementDependencies = false; see ModelStructure)");
}

/* -- FMU state ----------------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    instance3 *w = (instance3 *)instance;
    state3 *state;
    if (w == NULL || FMUState == NULL) return fmi3Error;
    state = (state3 *)(*FMUState != NULL ? *FMUState : calloc(1, sizeof(state3)));
    if (state == NULL) {
        log3(w, fmi2Error, "getFMUState: out of memory");
        return fmi3Error;
    }
    memcpy(&state->s, &w->m->s, sizeof state->s);
    state->cs_event = w->cs_event;
    state->reserved = 0;
    *FMUState = state;
    return fmi3OK;
}

/* 0 if the state can be taken (the FMI 2.0 FMU's checks, then the event mode flag); else -1,
   logged. */
static int acceptable3(instance3 *w, const state3 *state, const char *caller)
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

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    (void)FMUState;
    if (instance == NULL || size == NULL) return fmi3Error;
    *size = sizeof(state_header) + sizeof(state3);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    instance3 *w = (instance3 *)instance;
    state_header header;
    char message[TWIP_MESSAGE_SIZE];
    if (w == NULL) return fmi3Error;
    if (FMUState == NULL || serializedState == NULL
        || size != sizeof header + sizeof(state3)) {
        format(message, sizeof message, "serializeFMUState: needs a state and %lu bytes",
               (unsigned long)(sizeof header + sizeof(state3)));
        log3(w, fmi2Error, message);
        return fmi3Error;
    }
    memset(&header, 0, sizeof header);
    memcpy(header.magic, STATE3_MAGIC, sizeof header.magic);
    format(header.guid, sizeof header.guid, "%s", TWIP_GUID);
    header.size = sizeof(state3);
    header.checksum = checksum(FMUState, sizeof(state3));
    memcpy(serializedState, &header, sizeof header);
    memcpy(serializedState + sizeof header, FMUState, sizeof(state3));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    instance3 *w = (instance3 *)instance;
    state_header header;
    state3 candidate; /* an aligned copy: the host's bytes may sit at any address */
    state3 *state;
    char message[TWIP_MESSAGE_SIZE];
    if (w == NULL || FMUState == NULL) return fmi3Error;
    if (serializedState == NULL || size != sizeof header + sizeof(state3)) {
        format(message, sizeof message, "deserializeFMUState rejected: the bytes are not a "
               "state of this FMU (wrong size: %lu bytes; valid: %lu)", (unsigned long)size,
               (unsigned long)(sizeof header + sizeof(state3)));
        log3(w, fmi2Error, message);
        return fmi3Error;
    }
    memcpy(&header, serializedState, sizeof header);
    if (memcmp(header.magic, STATE3_MAGIC, sizeof header.magic) != 0
        || strncmp(header.guid, TWIP_GUID, sizeof header.guid) != 0
        || header.size != sizeof(state3)) {
        log3(w, fmi2Error, "deserializeFMUState rejected: the bytes are not a state of this "
             "FMU (another FMU, build or layout)");
        return fmi3Error;
    }
    memcpy(&candidate, serializedState + sizeof header, sizeof candidate);
    if (checksum(&candidate, sizeof candidate) != header.checksum) {
        log3(w, fmi2Error, "deserializeFMUState rejected: the bytes are damaged (their "
             "checksum does not match)");
        return fmi3Error;
    }
    if (acceptable3(w, &candidate, "deserializeFMUState") != 0) return fmi3Error;
    state = (state3 *)(*FMUState != NULL ? *FMUState : calloc(1, sizeof(state3)));
    if (state == NULL) {
        log3(w, fmi2Error, "deserializeFMUState: out of memory");
        return fmi3Error;
    }
    memcpy(state, &candidate, sizeof *state);
    *FMUState = state;
    return fmi3OK;
}

/* -- not provided: derivatives, configuration, clocks -------------------------------------- */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return not_provided(instance, "getDirectionalDerivative: not provided "
                        "(providesDirectionalDerivatives = false)");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return not_provided(instance, "getAdjointDerivative: not provided "
                        "(providesAdjointDerivatives = false)");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return not_provided(instance, "enterConfigurationMode: this FMU has no structural "
                        "parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return not_provided(instance, "exitConfigurationMode: this FMU has no structural "
                        "parameters");
}

#define NO_CLOCKS "this FMU has no clocks"

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    return not_provided(instance, "getIntervalDecimal: " NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return not_provided(instance, "getIntervalFraction: " NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return not_provided(instance, "getShiftDecimal: " NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return not_provided(instance, "getShiftFraction: " NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    return not_provided(instance, "setIntervalDecimal: " NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return not_provided(instance, "setIntervalFraction: " NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return not_provided(instance, "setShiftDecimal: " NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return not_provided(instance, "setShiftFraction: " NO_CLOCKS);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return not_provided(instance, "evaluateDiscreteStates: " NO_CLOCKS);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference;
    (void)activationTime;
    return not_provided(instance, "activateModelPartition: Scheduled Execution is not offered");
}

/* -- events -------------------------------------------------------------------------------- */

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    instance3 *w = (instance3 *)instance;
    fmi2EventInfo info;
    fmi2Status status;
    if (w == NULL || discreteStatesNeedUpdate == NULL || terminateSimulation == NULL
        || nominalsOfContinuousStatesChanged == NULL || valuesOfContinuousStatesChanged == NULL
        || nextEventTimeDefined == NULL || nextEventTime == NULL)
        return fmi3Error;
    memset(&info, 0, sizeof info);
    if (w->m->s.type == fmi2ModelExchange) {
        status = twip_fmi2_fmi2NewDiscreteStates(w->m, &info);
    } else {
        /* Co-Simulation: the step that found the fall has already put the body on the
           ground; the event only shows the host the instant. */
        status = cs_event_allowed(w, "updateDiscreteStates", 1) ? fmi2Error : fmi2OK;
    }
    *discreteStatesNeedUpdate = info.newDiscreteStatesNeeded != fmi2False;
    *terminateSimulation = info.terminateSimulation != fmi2False;
    *nominalsOfContinuousStatesChanged = info.nominalsOfContinuousStatesChanged != fmi2False;
    *valuesOfContinuousStatesChanged = info.valuesOfContinuousStatesChanged != fmi2False;
    *nextEventTimeDefined = info.nextEventTimeDefined != fmi2False;
    *nextEventTime = info.nextEventTime;
    return status3(status);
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

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    return status3(twip_fmi2_fmi2SetContinuousStates(w->m, continuousStates, nContinuousStates));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives_[],
                                             size_t nContinuousStates)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    return status3(twip_fmi2_fmi2GetDerivatives(w->m, derivatives_, nContinuousStates));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    return status3(twip_fmi2_fmi2GetEventIndicators(w->m, eventIndicators, nEventIndicators));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    return status3(twip_fmi2_fmi2GetContinuousStates(w->m, continuousStates, nContinuousStates));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    instance3 *w = (instance3 *)instance;
    if (w == NULL) return fmi3Error;
    return status3(twip_fmi2_fmi2GetNominalsOfContinuousStates(w->m, nominals,
                                                               nContinuousStates));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    if (instance == NULL || nEventIndicators == NULL) return fmi3Error;
    *nEventIndicators = 1;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    if (instance == NULL || nContinuousStates == NULL) return fmi3Error;
    *nContinuousStates = TWIP_N_STATES;
    return fmi3OK;
}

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

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    return not_provided(instance, "getOutputDerivatives: not provided "
                        "(maxOutputDerivativeOrder = 0)");
}

/* The FMI 2.0 step; with earlyReturnAllowed it ends at the fall, the body on the ground, and
   with eventModeUsed it asks for event mode there. Without, the outputs are the FMI 2.0 FMU's
   at every communication point. */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    instance3 *w = (instance3 *)instance;
    fmi2Status status;
    int was_fallen;
    if (w == NULL || eventHandlingNeeded == NULL || terminateSimulation == NULL
        || earlyReturn == NULL || lastSuccessfulTime == NULL)
        return fmi3Error;
    *eventHandlingNeeded = false;
    *terminateSimulation = false;
    *earlyReturn = false;
    *lastSuccessfulTime = w->m->s.time;
    if (w->cs_event) {
        log3(w, fmi2Error, "doStep rejected: the instance is in event mode (call "
             "fmi3EnterStepMode first)");
        return fmi3Error;
    }
    was_fallen = w->m->s.fallen;
    status = twip_fmi2_fmi2DoStep(w->m, currentCommunicationPoint, communicationStepSize,
                                  noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    if (status == fmi2OK && !was_fallen && w->m->s.fallen && w->early_return_allowed
        && !TWIP_DO_NOTHING) {
        const double t_fall = w->m->s.solver.event_time;
        if (t_fall < w->m->s.time) {
            set_time(&w->m->s, t_fall);
            *earlyReturn = true;
        }
        *eventHandlingNeeded = w->event_mode_used != 0;
    }
    *lastSuccessfulTime = w->m->s.time;
    return status3(status);
}
