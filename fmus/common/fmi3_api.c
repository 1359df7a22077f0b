/*
 * flexobs FMU framework -- the FMI 3.0 Co-Simulation front end.
 *
 * Every fmi3* entry point: checks the instance and the state machine (which call is allowed in
 * which mode), then delegates to fmu_core.c.  Entry points this FMU does not support (Model
 * Exchange, Scheduled Execution, derivatives, configuration mode, ...) return fmi3Error with a
 * logged reason.  Compiled with a model_vars.h that defines MODEL_NX, the same file is the
 * FMI 3.0 Model Exchange front end instead (fmu_core.h, "Model Exchange"); then the
 * Co-Simulation entry points are refused.  Compile this file (not fmi2_api.c) for the FMI 3.0
 * binary.
 */
#include "fmu_core.h" /* first: floating-point pragmas */

#include <string.h>

#if defined(FMI_VERSION) && FMI_VERSION != 3
#error "fmi3_api.c builds the FMI 3.0 binary; compile fmi2_api.c for FMI 2.0"
#endif

#include "fmi3Functions.h"

/* The FMI signatures are fixed; many arguments are meaningless for this FMU. */
#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif

#define M_GET (FMU_INIT | FMU_EVENT | FMU_STEP | FMU_TERMINATED)
#define M_SET (FMU_INSTANTIATED | FMU_INIT | FMU_EVENT | FMU_STEP)

/* Resolve the instance and check the state machine; returns fmi3Error if not allowed. */
#define BEGIN(name, modes)                                                                      \
    FmuInstance *I = fmu_instance(instance); /* NULL: not a live instance */                    \
    const char *FN = name;                                                                      \
    (void)FN;                                                                                   \
    if (!I) return fmi3Error;                                                                   \
    if (!(I->s.mode & (modes)) && !fmu_allowed(I, FN, (modes))) return fmi3Error

#define UNSUPPORTED(name)                                                                       \
    FmuInstance *I = fmu_instance(instance); /* NULL: not a live instance */                    \
    if (!I) return fmi3Error;                                                                   \
    return (fmi3Status)fmu_unsupported(I, name)

/* FMI 3 messages may reference variables as #<vr>#, so a literal '#' is written '##'. */
static void emit3(const FmuInstance *I, FmuStatus status, const char *category,
                  const char *message) {
    char text[2 * sizeof I->logbuf];
    size_t n = 0;
    fmi3LogMessageCallback cb = (fmi3LogMessageCallback)I->importer_logger;
    if (!cb) return;
    for (; *message && n + 2 < sizeof text; message++) {
        if (*message == '#') text[n++] = '#';
        text[n++] = *message;
    }
    text[n] = '\0';
    cb(I->importer_env, (fmi3Status)status, category, text);
}

static void log_without_instance(fmi3LogMessageCallback cb, fmi3InstanceEnvironment env,
                                 const char *message) {
    if (cb) cb(env, fmi3Error, "logStatusError", message);
}

/* ------------------------------------------------------------------------------------------ */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    BEGIN("fmi3SetDebugLogging", FMU_ANY_MODE);
    return (fmi3Status)fmu_set_debug_logging(I, FN, loggingOn, nCategories, categories);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
#if defined(MODEL_NX) /* the Model Exchange flavour (fmu_core.h) */
    return fmu_create("fmi3InstantiateModelExchange", instanceName, instantiationToken, 3, emit3,
                      (FmuGenericFunction)logMessage, instanceEnvironment, loggingOn, NULL, NULL);
#endif
    log_without_instance(logMessage, instanceEnvironment,
                         "fmi3InstantiateModelExchange: " MODEL_NAME
                         " is a Co-Simulation FMU only");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    const char *FN = "fmi3InstantiateCoSimulation";
    FmuInstance *I;
#if defined(MODEL_NX)
    log_without_instance(logMessage, instanceEnvironment,
                         "fmi3InstantiateCoSimulation: " MODEL_NAME
                         " is a Model Exchange FMU only");
    return NULL;
#endif
    I = fmu_create(FN, instanceName, instantiationToken, 3, emit3,
                                (FmuGenericFunction)logMessage, instanceEnvironment, loggingOn,
                                NULL, NULL);
    if (!I) return NULL;
    if (!eventModeUsed) {
        fmu_fail(I, "%s: eventModeUsed must be true: %s has the input clock 'tick' (FMI 3.0 "
                    "requires Event Mode for FMUs with clocks)", FN, MODEL_NAME);
        fmu_destroy(I);
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        fmu_fail(I, "%s: intermediate update is not supported (providesIntermediateUpdate = "
                    "false)", FN);
        fmu_destroy(I);
        return NULL;
    }
    return I;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    log_without_instance(logMessage, instanceEnvironment,
                         "fmi3InstantiateScheduledExecution: " MODEL_NAME
                         " is a Co-Simulation FMU only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { fmu_destroy(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    FmuStatus st;
    BEGIN("fmi3EnterInitializationMode", FMU_INSTANTIATED);
    st = fmu_setup_experiment(I, FN, startTime, stopTimeDefined, stopTime);
    if (st != FMU_OK) return (fmi3Status)st;
#if defined(MODEL_NX)
    fmu_me_setup_time(I);
#endif
    return (fmi3Status)fmu_enter_initialization(I, FN);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    BEGIN("fmi3ExitInitializationMode", FMU_INIT);
#if defined(MODEL_NX)
    return (fmi3Status)fmu_me_exit_initialization(I, FN);
#else
    return (fmi3Status)fmu_exit_initialization(I, FN);
#endif
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    BEGIN("fmi3EnterEventMode", FMU_STEP);
    return (fmi3Status)fmu_enter_event_mode(I, FN);
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    BEGIN("fmi3Terminate", FMU_EVENT | FMU_STEP);
    return (fmi3Status)fmu_terminate(I, FN);
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    BEGIN("fmi3Reset", FMU_ANY_MODE);
    return (fmi3Status)fmu_reset(I);
}

/* ---- getters and setters ------------------------------------------------------------------ */

#define NO_VARIABLES_GET(fname, ctype, tname)                                                   \
    fmi3Status fname(fmi3Instance instance, const fmi3ValueReference valueReferences[],         \
                     size_t nValueReferences, ctype values[], size_t nValues) {                  \
        BEGIN(#fname, M_GET);                                                                   \
        return (fmi3Status)fmu_no_variables_of_type(I, FN, tname, valueReferences,              \
                                                    nValueReferences);                          \
    }

#define NO_VARIABLES_SET(fname, ctype, tname)                                                   \
    fmi3Status fname(fmi3Instance instance, const fmi3ValueReference valueReferences[],         \
                     size_t nValueReferences, const ctype values[], size_t nValues) {            \
        BEGIN(#fname, M_SET);                                                                   \
        return (fmi3Status)fmu_no_variables_of_type(I, FN, tname, valueReferences,              \
                                                    nValueReferences);                          \
    }

NO_VARIABLES_GET(fmi3GetFloat32, fmi3Float32, "Float32")
NO_VARIABLES_GET(fmi3GetInt8, fmi3Int8, "Int8")
NO_VARIABLES_GET(fmi3GetUInt8, fmi3UInt8, "UInt8")
NO_VARIABLES_GET(fmi3GetInt16, fmi3Int16, "Int16")
NO_VARIABLES_GET(fmi3GetUInt16, fmi3UInt16, "UInt16")
NO_VARIABLES_GET(fmi3GetUInt32, fmi3UInt32, "UInt32")
NO_VARIABLES_GET(fmi3GetInt64, fmi3Int64, "Int64")
NO_VARIABLES_GET(fmi3GetUInt64, fmi3UInt64, "UInt64")
NO_VARIABLES_GET(fmi3GetString, fmi3String, "String")
NO_VARIABLES_SET(fmi3SetFloat32, fmi3Float32, "Float32")
NO_VARIABLES_SET(fmi3SetInt8, fmi3Int8, "Int8")
NO_VARIABLES_SET(fmi3SetUInt8, fmi3UInt8, "UInt8")
NO_VARIABLES_SET(fmi3SetInt16, fmi3Int16, "Int16")
NO_VARIABLES_SET(fmi3SetUInt16, fmi3UInt16, "UInt16")
NO_VARIABLES_SET(fmi3SetUInt32, fmi3UInt32, "UInt32")
NO_VARIABLES_SET(fmi3SetInt64, fmi3Int64, "Int64")
NO_VARIABLES_SET(fmi3SetUInt64, fmi3UInt64, "UInt64")
NO_VARIABLES_SET(fmi3SetString, fmi3String, "String")

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    BEGIN("fmi3GetFloat64", M_GET);
    return (fmi3Status)fmu_get(I, FN, FMU_FLOAT64, valueReferences, nValueReferences, values,
                               nValues);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    BEGIN("fmi3GetInt32", M_GET);
    return (fmi3Status)fmu_get(I, FN, FMU_INT32, valueReferences, nValueReferences, values,
                               nValues);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    BEGIN("fmi3GetBoolean", M_GET);
    return (fmi3Status)fmu_get(I, FN, FMU_BOOLEAN, valueReferences, nValueReferences, values,
                               nValues);
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    BEGIN("fmi3GetBinary", M_GET);
    return (fmi3Status)fmu_no_variables_of_type(I, FN, "Binary", valueReferences,
                                                nValueReferences);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    BEGIN("fmi3SetFloat64", M_SET);
    return (fmi3Status)fmu_set(I, FN, FMU_FLOAT64, valueReferences, nValueReferences, values,
                               nValues);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    BEGIN("fmi3SetInt32", M_SET);
    return (fmi3Status)fmu_set(I, FN, FMU_INT32, valueReferences, nValueReferences, values,
                               nValues);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    BEGIN("fmi3SetBoolean", M_SET);
    return (fmi3Status)fmu_set(I, FN, FMU_BOOLEAN, valueReferences, nValueReferences, values,
                               nValues);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    BEGIN("fmi3SetBinary", M_SET);
    return (fmi3Status)fmu_no_variables_of_type(I, FN, "Binary", valueReferences,
                                                nValueReferences);
}

/* ---- clocks ------------------------------------------------------------------------------- */

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    BEGIN("fmi3GetClock", FMU_INIT | FMU_EVENT | FMU_STEP);
    return (fmi3Status)fmu_get_clocks(I, FN, valueReferences, nValueReferences, values);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    BEGIN("fmi3SetClock", FMU_EVENT);
    return (fmi3Status)fmu_set_clocks(I, FN, valueReferences, nValueReferences, values);
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    size_t i;
    FmuStatus st;
    BEGIN("fmi3GetIntervalDecimal", FMU_INIT | FMU_EVENT | FMU_STEP);
    st = fmu_check_clock_refs(I, FN, valueReferences, nValueReferences);
    if (st != FMU_OK) return (fmi3Status)st;
    if (nValueReferences > 0 && (!intervals || !qualifiers))
        return (fmi3Status)fmu_fail(I, "%s: NULL intervals or qualifiers", FN);
    for (i = 0; i < nValueReferences; i++) {
        intervals[i] = MODEL_TS;
        qualifiers[i] = I->s.mode == FMU_INIT ? fmi3IntervalChanged : fmi3IntervalUnchanged;
    }
    return fmi3OK;
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    size_t i;
    FmuStatus st;
    BEGIN("fmi3GetIntervalFraction", FMU_INIT | FMU_EVENT | FMU_STEP);
    st = fmu_check_clock_refs(I, FN, valueReferences, nValueReferences);
    if (st != FMU_OK) return (fmi3Status)st;
    if (nValueReferences > 0 && (!counters || !resolutions || !qualifiers))
        return (fmi3Status)fmu_fail(I, "%s: NULL counters, resolutions or qualifiers", FN);
    for (i = 0; i < nValueReferences; i++) {
        counters[i] = MODEL_TS_COUNTER;
        resolutions[i] = MODEL_TS_RESOLUTION;
        qualifiers[i] = I->s.mode == FMU_INIT ? fmi3IntervalChanged : fmi3IntervalUnchanged;
    }
    return fmi3OK;
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    size_t i;
    FmuStatus st;
    BEGIN("fmi3GetShiftDecimal", FMU_INIT | FMU_EVENT | FMU_STEP);
    st = fmu_check_clock_refs(I, FN, valueReferences, nValueReferences);
    if (st != FMU_OK) return (fmi3Status)st;
    if (nValueReferences > 0 && !shifts) return (fmi3Status)fmu_fail(I, "%s: NULL shifts", FN);
    for (i = 0; i < nValueReferences; i++) shifts[i] = 0.0;
    return fmi3OK;
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    size_t i;
    FmuStatus st;
    BEGIN("fmi3GetShiftFraction", FMU_INIT | FMU_EVENT | FMU_STEP);
    st = fmu_check_clock_refs(I, FN, valueReferences, nValueReferences);
    if (st != FMU_OK) return (fmi3Status)st;
    if (nValueReferences > 0 && (!counters || !resolutions))
        return (fmi3Status)fmu_fail(I, "%s: NULL counters or resolutions", FN);
    for (i = 0; i < nValueReferences; i++) {
        counters[i] = 0;
        resolutions[i] = 1;
    }
    return fmi3OK;
}

#define CONSTANT_CLOCK(name)                                                                    \
    BEGIN(name, FMU_ANY_MODE);                                                                  \
    return (fmi3Status)fmu_fail(I, "%s: clock 'tick' has intervalVariability = constant; its "  \
                                   "interval and shift cannot be set", FN)

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    CONSTANT_CLOCK("fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    CONSTANT_CLOCK("fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    CONSTANT_CLOCK("fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    CONSTANT_CLOCK("fmi3SetShiftFraction");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    BEGIN("fmi3UpdateDiscreteStates", FMU_EVENT);
#if defined(MODEL_NX) /* Model Exchange: the time events on the sub-step grid */
    {
        double next = 0.0;
        FmuStatus st = fmu_me_update(I, FN, &next);
        if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
        if (terminateSimulation) *terminateSimulation = fmi3False;
        if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
        if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
        if (nextEventTimeDefined) *nextEventTimeDefined = fmi3True;
        if (nextEventTime) *nextEventTime = next;
        return (fmi3Status)st;
    }
#endif
    /* One update per tick suffices: no event iteration, no FMU-internal time events (the
     * importer schedules the input clock from its constant interval). */
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return (fmi3Status)fmu_update_discrete_states(I, FN);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    UNSUPPORTED("fmi3EvaluateDiscreteStates");
}

/* ---- FMU state ---------------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN("fmi3GetFMUState", FMU_ANY_MODE);
    return (fmi3Status)fmu_get_state(I, FN, FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    BEGIN("fmi3SetFMUState", FMU_ANY_MODE);
    return (fmi3Status)fmu_set_state(I, FN, FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN("fmi3FreeFMUState", FMU_ANY_MODE);
    return (fmi3Status)fmu_free_state(I, FN, FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    BEGIN("fmi3SerializedFMUStateSize", FMU_ANY_MODE);
    if (!size) return (fmi3Status)fmu_fail(I, "%s: size is NULL", FN);
    *size = fmu_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    BEGIN("fmi3SerializeFMUState", FMU_ANY_MODE);
    return (fmi3Status)fmu_serialize(I, FN, FMUState, serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    BEGIN("fmi3DeserializeFMUState", FMU_ANY_MODE);
    return (fmi3Status)fmu_deserialize(I, FN, serializedState, size, FMUState);
}

/* ---- Co-Simulation ------------------------------------------------------------------------ */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    BEGIN("fmi3EnterStepMode", FMU_EVENT);
#if defined(MODEL_NX)
    return (fmi3Status)fmu_unsupported(I, "fmi3EnterStepMode (Model Exchange FMU)");
#endif
    return (fmi3Status)fmu_enter_step_mode(I, FN);
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    FmuStatus st;
    BEGIN("fmi3DoStep", FMU_STEP);
#if defined(MODEL_NX)
    return (fmi3Status)fmu_unsupported(I, "fmi3DoStep (Model Exchange FMU)");
#endif
    /* The tick is an input clock: the importer, not the FMU, decides when to enter Event Mode. */
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    st = fmu_do_step(I, FN, currentCommunicationPoint, communicationStepSize);
    if (lastSuccessfulTime) *lastSuccessfulTime = fmu_time(I);
    return (fmi3Status)st;
}

/* ---- not supported ------------------------------------------------------------------------ */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    UNSUPPORTED("fmi3GetNumberOfVariableDependencies (see ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    UNSUPPORTED("fmi3GetVariableDependencies (see ModelStructure)");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    UNSUPPORTED("fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    UNSUPPORTED("fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterConfigurationMode (no structural parameters)");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3ExitConfigurationMode (no structural parameters)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    UNSUPPORTED("fmi3GetOutputDerivatives (maxOutputDerivativeOrder = 0)");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    UNSUPPORTED("fmi3ActivateModelPartition (Scheduled Execution)");
}

/* Model Exchange only */

#if defined(MODEL_NX) /* ---- Model Exchange (FMI 3.0 Sec. 3) ---- */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    BEGIN("fmi3EnterContinuousTimeMode", FMU_EVENT);
    return (fmi3Status)fmu_me_enter_continuous_time(I, FN);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    BEGIN("fmi3CompletedIntegratorStep", FMU_STEP);
    if (!enterEventMode || !terminateSimulation)
        return (fmi3Status)fmu_fail(I, "%s: NULL output argument", FN);
    *enterEventMode = fmi3False; /* time events only, announced by nextEventTime */
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    BEGIN("fmi3SetTime", FMU_EVENT | FMU_STEP);
    return (fmi3Status)fmu_me_set_time(I, FN, time);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    BEGIN("fmi3SetContinuousStates", FMU_EVENT | FMU_STEP);
    return (fmi3Status)fmu_me_set_states(I, FN, continuousStates, nContinuousStates);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    BEGIN("fmi3GetContinuousStateDerivatives", M_GET);
    return (fmi3Status)fmu_me_get_derivatives(I, FN, derivatives, nContinuousStates);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    BEGIN("fmi3GetEventIndicators", M_GET);
    return (fmi3Status)fmu_me_check_no_indicators(I, FN, nEventIndicators);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    BEGIN("fmi3GetContinuousStates", M_GET);
    return (fmi3Status)fmu_me_get_states(I, FN, continuousStates, nContinuousStates);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    BEGIN("fmi3GetNominalsOfContinuousStates", M_GET);
    return (fmi3Status)fmu_me_get_nominals(I, FN, nominals, nContinuousStates);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    BEGIN("fmi3GetNumberOfEventIndicators", FMU_ANY_MODE);
    if (!nEventIndicators) return (fmi3Status)fmu_fail(I, "%s: NULL argument", FN);
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    BEGIN("fmi3GetNumberOfContinuousStates", FMU_ANY_MODE);
    if (!nContinuousStates) return (fmi3Status)fmu_fail(I, "%s: NULL argument", FN);
    *nContinuousStates = MODEL_NX;
    return fmi3OK;
}
#else
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterContinuousTimeMode (Model Exchange)");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    UNSUPPORTED("fmi3CompletedIntegratorStep (Model Exchange)");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    UNSUPPORTED("fmi3SetTime (Model Exchange)");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    UNSUPPORTED("fmi3SetContinuousStates (Model Exchange)");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    UNSUPPORTED("fmi3GetContinuousStateDerivatives (Model Exchange)");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    UNSUPPORTED("fmi3GetEventIndicators (Model Exchange)");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    UNSUPPORTED("fmi3GetContinuousStates (Model Exchange)");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    UNSUPPORTED("fmi3GetNominalsOfContinuousStates (Model Exchange)");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    UNSUPPORTED("fmi3GetNumberOfEventIndicators (Model Exchange)");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    UNSUPPORTED("fmi3GetNumberOfContinuousStates (Model Exchange)");
}
#endif
