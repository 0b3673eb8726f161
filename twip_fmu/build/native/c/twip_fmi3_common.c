/* The FMI 3.0 functions both native FMI 3.0 adapters answer alike (twip_fmi3_common.h says
   which and why). Included at the end of twip_fmi3.c and twip_lqr_fmi3.c, after what each
   gives it (twip_fmi3_common.h); not a translation unit of its own. */
#include <stdlib.h>
#include <string.h>

#include "twip_fmi3_common.h"

#if !defined TWIP_FMI3_NO_SCHEDULED_EXECUTION || !defined TWIP_FMI3_N_EVENT_INDICATORS \
    || !defined TWIP_FMI3_N_CONTINUOUS_STATES
#error "define TWIP_FMI3_NO_SCHEDULED_EXECUTION and the two TWIP_FMI3_N_ before this file"
#endif

static fmi3Status not_provided(fmi3Instance instance, const char *text)
{
    if (instance == NULL) return fmi3Error;
    log_error3(instance, text);
    return fmi3Error;
}

static int bad_arguments(fmi3Instance instance, const char *caller, const void *vr, size_t nvr,
                         const void *values, size_t nValues)
{
    char message[TWIP_FMI3_MESSAGE_SIZE];
    if (instance == NULL) return 1;
    if (nvr > 0 && (vr == NULL || values == NULL)) return 1;
    if (nValues == nvr) return 0;
    snprintf(message, sizeof message, "%s: nValues = %lu, but nValueReferences = %lu; every "
             "variable of this FMU is a scalar", caller, (unsigned long)nValues,
             (unsigned long)nvr);
    log_error3(instance, message);
    return 1;
}

static fmi3Status absent(fmi3Instance instance, const char *caller, const char *type,
                         const fmi3ValueReference vr[], size_t n, int set)
{
    char message[TWIP_FMI3_MESSAGE_SIZE];
    size_t i;
    if (instance == NULL || (n > 0 && vr == NULL)) return fmi3Error;
    for (i = 0; i < n; ++i) {
        snprintf(message, sizeof message, "%s%s: value reference %u: this FMU has no %s", caller,
                 set ? " rejected" : "", (unsigned)vr[i], type);
        if (set) {
            reject3(instance, message);
        } else {
            log_error3(instance, message);
        }
    }
    return n > 0 ? fmi3Error : fmi3OK;
}

/* -- calls that only forward --------------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    if (instance == NULL) return fmi3Error;
    return status3(fmi2SetDebugLogging(inner(instance), loggingOn ? fmi2True : fmi2False,
                                       nCategories, categories));
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    const instantiation3 how = {instanceName, instantiationToken, fmi2ModelExchange, loggingOn,
                                fmi3False, fmi3False, instanceEnvironment, logMessage};
    (void)resourcePath; /* neither model needs resources */
    (void)visible;
    return instantiate3(&how);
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
    const instantiation3 how = {instanceName, instantiationToken, fmi2CoSimulation, loggingOn,
                                eventModeUsed, earlyReturnAllowed, instanceEnvironment,
                                logMessage};
    (void)resourcePath;
    (void)visible;
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate; /* providesIntermediateUpdate = false: never called */
    if (nRequiredIntermediateVariables > 0) {
        if (logMessage != NULL)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: requiredIntermediateVariables given, but "
                       "this FMU provides no intermediate update (providesIntermediateUpdate = "
                       "false)");
        return NULL;
    }
    return instantiate3(&how);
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
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: " TWIP_FMI3_NO_SCHEDULED_EXECUTION);
    }
    return NULL;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    fmi2EventInfo info;
    fmi2Status status;
    if (instance == NULL || discreteStatesNeedUpdate == NULL || terminateSimulation == NULL
        || nominalsOfContinuousStatesChanged == NULL || valuesOfContinuousStatesChanged == NULL
        || nextEventTimeDefined == NULL || nextEventTime == NULL)
        return fmi3Error;
    memset(&info, 0, sizeof info);
    status = discrete_states3(instance, &info);
    *discreteStatesNeedUpdate = info.newDiscreteStatesNeeded != fmi2False;
    *terminateSimulation = info.terminateSimulation != fmi2False;
    *nominalsOfContinuousStatesChanged = info.nominalsOfContinuousStatesChanged != fmi2False;
    *valuesOfContinuousStatesChanged = info.valuesOfContinuousStatesChanged != fmi2False;
    *nextEventTimeDefined = info.nextEventTimeDefined != fmi2False;
    *nextEventTime = info.nextEventTime;
    return status3(status);
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    const step3 step = {currentCommunicationPoint, communicationStepSize,
                        noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False,
                        eventHandlingNeeded, earlyReturn, lastSuccessfulTime};
    if (instance == NULL
        || step_outputs(eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime))
        return fmi3Error;
    return status3(do_step3(instance, &step));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    if (instance == NULL || nEventIndicators == NULL) return fmi3Error;
    *nEventIndicators = TWIP_FMI3_N_EVENT_INDICATORS;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    if (instance == NULL || nContinuousStates == NULL) return fmi3Error;
    *nContinuousStates = TWIP_FMI3_N_CONTINUOUS_STATES;
    return fmi3OK;
}

/* The FMI 2.0 setup and initialization in one; refused, the instance failed, outside the
   instantiated phase. The worse status of the two. */
fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    char message[TWIP_FMI3_MESSAGE_SIZE];
    const char *phase;
    fmi2Status setup, enter;
    if (instance == NULL) return fmi3Error;
    if (!instantiated3(instance, &phase)) {
        snprintf(message, sizeof message, "enterInitializationMode called in %s", phase);
        reject3(instance, message);
        return fmi3Error;
    }
    setup = fmi2SetupExperiment(inner(instance), toleranceDefined ? fmi2True : fmi2False,
                                tolerance, startTime, stopTimeDefined ? fmi2True : fmi2False,
                                stopTime);
    if (setup > fmi2Warning) return status3(setup);
    enter = fmi2EnterInitializationMode(inner(instance));
    return status3(enter > setup ? enter : setup);
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    if (instance == NULL) return fmi3Error;
    leave_modes3(instance);
    return status3(fmi2Terminate(inner(instance)));
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    if (instance == NULL) return fmi3Error;
    leave_modes3(instance);
    return status3(fmi2Reset(inner(instance)));
}

/* The FMU state's serialization: the FMI 2.0 code's, on the state the adapter gave it. */
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    if (instance == NULL) return fmi3Error;
    return status3(fmi2SerializedFMUstateSize(inner(instance), FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    if (instance == NULL || (size > 0 && serializedState == NULL)) return fmi3Error;
    return status3(fmi2SerializeFMUstate(inner(instance), FMUState, (fmi2Byte *)serializedState,
                                         size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    if (instance == NULL || FMUState == NULL || (size > 0 && serializedState == NULL))
        return fmi3Error;
    return status3(fmi2DeSerializeFMUstate(inner(instance), (const fmi2Byte *)serializedState,
                                           size, FMUState));
}

/* The instance first holds the FMI 2.0 instance, then itself: both were calloc'ed. */
void fmi3FreeInstance(fmi3Instance instance)
{
    if (instance == NULL) return;
    fmi2FreeInstance(inner(instance));
    free(instance);
}

/* 1 if a value reference is one of the Float64 variables the FMI 3.0 adapter adds. */
static int has_added_float64(const fmi3ValueReference vr[], size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        if (added_float64(vr[i])) return 1;
    }
    return 0;
}

/* One value of fmi3GetFloat64 (get) or fmi3SetFloat64 (set): an added variable through the
   adapter, a table's variable through the FMI 2.0 call. */
static fmi2Status float64_value(fmi3Instance instance, fmi2ValueReference vr, fmi3Float64 *get,
                                const fmi3Float64 *set)
{
    if (added_float64(vr)) {
        return get != NULL ? get_added_float64(instance, vr, get) : set_added_float64(instance, vr);
    }
    return get != NULL ? fmi2GetReal(inner(instance), &vr, 1, get)
                       : fmi2SetReal(inner(instance), &vr, 1, set);
}

/* One value of fmi3GetBoolean (get) or fmi3SetBoolean (set), FMI 3.0's bool to FMI 2.0's int. */
static fmi2Status boolean_value(fmi3Instance instance, fmi2ValueReference vr, fmi3Boolean *get,
                                const fmi3Boolean *set)
{
    fmi2Boolean value = set != NULL && *set ? fmi2True : fmi2False;
    fmi2Status status;
    if (set != NULL) return fmi2SetBoolean(inner(instance), &vr, 1, &value);
    status = fmi2GetBoolean(inner(instance), &vr, 1, &value);
    *get = value != fmi2False;
    return status;
}

/* fmi3GetFloat64 and fmi3SetFloat64 (float64 != 0), fmi3GetBoolean and fmi3SetBoolean: a get
   fills get, a set reads set (the other is NULL). With TWIP_FMI3_BATCHED_VALUES, a Float64
   call that names none of the added variables is one FMI 2.0 call; else one value at a time,
   so that every bad value reference is reported. The worst status. */
static fmi3Status values3(fmi3Instance instance, const char *caller, int float64,
                          const fmi3ValueReference vr[], size_t nvr, void *get, const void *set,
                          size_t nValues)
{
    fmi2Status status = fmi2OK, one;
    size_t i;
    if (bad_arguments(instance, caller, vr, nvr, get != NULL ? get : set, nValues))
        return fmi3Error;
    if (float64 && TWIP_FMI3_BATCHED_VALUES && !has_added_float64(vr, nvr)) {
        const fmi2ValueReference *vr2 = (const fmi2ValueReference *)vr;
        return status3(get != NULL ? fmi2GetReal(inner(instance), vr2, nvr, (fmi3Float64 *)get)
                                   : fmi2SetReal(inner(instance), vr2, nvr,
                                                 (const fmi3Float64 *)set));
    }
    for (i = 0; i < nvr; ++i) {
        if (float64) {
            one = float64_value(instance, vr[i], get != NULL ? (fmi3Float64 *)get + i : NULL,
                                set != NULL ? (const fmi3Float64 *)set + i : NULL);
        } else {
            one = boolean_value(instance, vr[i], get != NULL ? (fmi3Boolean *)get + i : NULL,
                                set != NULL ? (const fmi3Boolean *)set + i : NULL);
        }
        if (one > status) status = one;
    }
    return status3(status);
}

/* The value calls of the types the FMUs have: values3 with a get's values or a set's. */
#define GET_VALUES(TYPE, NAME, FLOAT64)                                                        \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, TYPE values[], size_t nValues)           \
    {                                                                                          \
        return values3(instance, "get" #NAME, FLOAT64, valueReferences, nValueReferences,       \
                       values, NULL, nValues);                                                 \
    }
#define SET_VALUES(TYPE, NAME, FLOAT64)                                                        \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, const TYPE values[], size_t nValues)     \
    {                                                                                          \
        return values3(instance, "set" #NAME, FLOAT64, valueReferences, nValueReferences,       \
                       NULL, values, nValues);                                                 \
    }

GET_VALUES(fmi3Float64, Float64, 1)
SET_VALUES(fmi3Float64, Float64, 1)
GET_VALUES(fmi3Boolean, Boolean, 0)
SET_VALUES(fmi3Boolean, Boolean, 0)

/* -- types without a variable -------------------------------------------------------------- */

#define NO_GET(TYPE, NAME)                                                                     \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, TYPE values[], size_t nValues)           \
    {                                                                                          \
        if (values != NULL) memset(values, 0, nValues * sizeof *values);                       \
        return absent(instance, "get" #NAME, #NAME, valueReferences, nValueReferences, 0);     \
    }
#define NO_SET(TYPE, NAME)                                                                     \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, const TYPE values[], size_t nValues)     \
    {                                                                                          \
        (void)values;                                                                          \
        (void)nValues;                                                                         \
        return absent(instance, "set" #NAME, #NAME, valueReferences, nValueReferences, 1);     \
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
    return absent(instance, "getString", "String", valueReferences, nValueReferences, 0);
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
    return absent(instance, "getBinary", "Binary", valueReferences, nValueReferences, 0);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return absent(instance, "setBinary", "Binary", valueReferences, nValueReferences, 1);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    size_t i;
    for (i = 0; values != NULL && i < nValueReferences; ++i) values[i] = fmi3ClockInactive;
    return absent(instance, "getClock", "Clock", valueReferences, nValueReferences, 0);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)values;
    return absent(instance, "setClock", "Clock", valueReferences, nValueReferences, 1);
}

/* -- not provided: dependencies, derivatives, configuration, clocks ------------------------ */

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

/* The directional and adjoint derivatives take the same arguments. */
#define NO_DERIVATIVE(NAME, TEXT)                                                              \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference unknowns[],       \
                             size_t nUnknowns, const fmi3ValueReference knowns[],              \
                             size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,           \
                             fmi3Float64 sensitivity[], size_t nSensitivity)                   \
    {                                                                                          \
        (void)unknowns;                                                                        \
        (void)nUnknowns;                                                                       \
        (void)knowns;                                                                          \
        (void)nKnowns;                                                                         \
        (void)seed;                                                                            \
        (void)nSeed;                                                                           \
        (void)sensitivity;                                                                     \
        (void)nSensitivity;                                                                    \
        return not_provided(instance, TEXT);                                                   \
    }

NO_DERIVATIVE(DirectionalDerivative, "getDirectionalDerivative: not provided "
              "(providesDirectionalDerivatives = false)")
NO_DERIVATIVE(AdjointDerivative, "getAdjointDerivative: not provided "
              "(providesAdjointDerivatives = false)")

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

/* The clock functions: ARGUMENTS after the value references, each cast to void by UNUSED. */
#define NO_CLOCK(NAME, CALL, ARGUMENTS, UNUSED)                                                \
    fmi3Status fmi3##NAME(fmi3Instance instance, const fmi3ValueReference valueReferences[],   \
                          size_t nValueReferences, ARGUMENTS)                                  \
    {                                                                                          \
        (void)valueReferences;                                                                 \
        (void)nValueReferences;                                                                \
        UNUSED;                                                                                \
        return not_provided(instance, CALL ": this FMU has no clocks");                        \
    }
/* A macro argument holding commas. */
#define ARGS(...) __VA_ARGS__

NO_CLOCK(GetIntervalDecimal, "getIntervalDecimal",
         ARGS(fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]),
         ((void)intervals, (void)qualifiers))
NO_CLOCK(GetIntervalFraction, "getIntervalFraction",
         ARGS(fmi3UInt64 counters[], fmi3UInt64 resolutions[],
              fmi3IntervalQualifier qualifiers[]),
         ((void)counters, (void)resolutions, (void)qualifiers))
NO_CLOCK(GetShiftDecimal, "getShiftDecimal", fmi3Float64 shifts[], (void)shifts)
NO_CLOCK(GetShiftFraction, "getShiftFraction",
         ARGS(fmi3UInt64 counters[], fmi3UInt64 resolutions[]),
         ((void)counters, (void)resolutions))
NO_CLOCK(SetIntervalDecimal, "setIntervalDecimal", const fmi3Float64 intervals[],
         (void)intervals)
NO_CLOCK(SetIntervalFraction, "setIntervalFraction",
         ARGS(const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]),
         ((void)counters, (void)resolutions))
NO_CLOCK(SetShiftDecimal, "setShiftDecimal", const fmi3Float64 shifts[], (void)shifts)
NO_CLOCK(SetShiftFraction, "setShiftFraction",
         ARGS(const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]),
         ((void)counters, (void)resolutions))

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return not_provided(instance, "evaluateDiscreteStates: this FMU has no clocks");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference;
    (void)activationTime;
    return not_provided(instance, "activateModelPartition: Scheduled Execution is not offered");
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
