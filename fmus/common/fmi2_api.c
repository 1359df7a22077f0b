/*
 * flexobs FMU framework -- the FMI 2.0 Co-Simulation front end.
 *
 * Fixed communication step Ts: fmi2DoStep(t_k, Ts) runs the discrete update of tick k (with the
 * inputs set at t_k) and then the continuous sub-steps over [t_k, t_k + Ts].  Outputs are
 * recomputed whenever an input changed.  The asynchronous / derivative parts of Co-Simulation
 * return fmi2Error with a logged reason.  Compiled with a model_vars.h that defines MODEL_NX,
 * the same file is the FMI 2.0 Model Exchange front end instead (fmu_core.h, "Model
 * Exchange"); then fmi2DoStep is refused.  Compile this file (not fmi3_api.c) for the FMI 2.0
 * binary.
 */
#include "fmu_core.h" /* first: floating-point pragmas */

#include <string.h>

#if defined(FMI_VERSION) && FMI_VERSION != 2
#error "fmi2_api.c builds the FMI 2.0 binary; compile fmi3_api.c for FMI 3.0"
#endif

#include "fmi2Functions.h"

/* The FMI signatures are fixed; many arguments are meaningless for this FMU. */
#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif

#if defined(MODEL_NX) /* Model Exchange: Event Mode, and FMU_STEP is Continuous-Time Mode */
#define M_ALIVE (FMU_ANY_MODE)
#define M_GET (FMU_INIT | FMU_EVENT | FMU_STEP | FMU_TERMINATED | FMU_ERROR_STATE)
#define M_SET (FMU_INSTANTIATED | FMU_INIT | FMU_EVENT | FMU_STEP)
#define M_RUNNING (FMU_EVENT | FMU_STEP)
#define FMU_TYPE fmi2ModelExchange
#define FMU_TYPE_TEXT "a Model Exchange FMU only (fmuType = fmi2CoSimulation)"
#else
#define M_ALIVE (FMU_INSTANTIATED | FMU_INIT | FMU_STEP | FMU_TERMINATED | FMU_ERROR_STATE)
#define M_GET (FMU_INIT | FMU_STEP | FMU_TERMINATED | FMU_ERROR_STATE)
#define M_SET (FMU_INSTANTIATED | FMU_INIT | FMU_STEP)
#define M_RUNNING FMU_STEP
#define FMU_TYPE fmi2CoSimulation
#define FMU_TYPE_TEXT "a Co-Simulation FMU only (fmuType = fmi2ModelExchange)"
#endif

#define BEGIN(name, modes)                                                                      \
    FmuInstance *I = fmu_instance(c); /* NULL: not a live instance */                           \
    const char *FN = name;                                                                      \
    (void)FN;                                                                                   \
    if (!I) return fmi2Error;                                                                   \
    if (!(I->s.mode & (modes)) && !fmu_allowed(I, FN, (modes))) return fmi2Error

#define UNSUPPORTED(name)                                                                       \
    FmuInstance *I = fmu_instance(c); /* NULL: not a live instance */                           \
    if (!I) return fmi2Error;                                                                   \
    return (fmi2Status)fmu_unsupported(I, name)

/* The FMI 2 logger is printf-like and references variables as #r<vr>#: escape '%' and '#'. */
static void emit2(const FmuInstance *I, FmuStatus status, const char *category,
                  const char *message) {
    char text[2 * sizeof I->logbuf];
    size_t n = 0;
    fmi2CallbackLogger cb = (fmi2CallbackLogger)I->importer_logger;
    if (!cb) return;
    for (; *message && n + 2 < sizeof text; message++) {
        if (*message == '#' || *message == '%') text[n++] = *message;
        text[n++] = *message;
    }
    text[n] = '\0';
    cb(I->importer_env, I->name, (fmi2Status)status, category, text);
}

/* ------------------------------------------------------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN("fmi2SetDebugLogging", M_ALIVE);
    return (fmi2Status)fmu_set_debug_logging(I, FN, loggingOn != 0, nCategories, categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    const char *FN = "fmi2Instantiate";
    FmuInstance *I = fmu_create(
        FN, instanceName, fmuGUID, 2, emit2,
        functions ? (FmuGenericFunction)functions->logger : NULL,
        functions ? functions->componentEnvironment : NULL, loggingOn != 0,
        functions ? functions->allocateMemory : NULL, functions ? functions->freeMemory : NULL);
    if (!I) return NULL;
    if (fmuType != FMU_TYPE) {
        fmu_fail(I, "%s: %s is " FMU_TYPE_TEXT, FN, MODEL_NAME);
        fmu_destroy(I);
        return NULL;
    }
    return I;
}

void fmi2FreeInstance(fmi2Component c) { fmu_destroy(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    FmuStatus st;
    BEGIN("fmi2SetupExperiment", FMU_INSTANTIATED);
    st = fmu_setup_experiment(I, FN, startTime, stopTimeDefined != 0, stopTime);
#if defined(MODEL_NX)
    if (st == FMU_OK) st = fmu_me_setup_time(I);
#endif
    return (fmi2Status)st;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN("fmi2EnterInitializationMode", FMU_INSTANTIATED);
    return (fmi2Status)fmu_enter_initialization(I, FN);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN("fmi2ExitInitializationMode", FMU_INIT);
#if defined(MODEL_NX)
    return (fmi2Status)fmu_me_exit_initialization(I, FN);
#else
    return (fmi2Status)fmu_exit_initialization(I, FN);
#endif
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN("fmi2Terminate", M_RUNNING);
    return (fmi2Status)fmu_terminate(I, FN);
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN("fmi2Reset", M_ALIVE);
    return (fmi2Status)fmu_reset(I);
}

/* ---- getters and setters ------------------------------------------------------------------ */

/* One body for every fmi2Get<Type>/fmi2Set<Type>: the state check, then the core's call. */
#define GETTER(fname, ctype, ...)                                                               \
    fmi2Status fname(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,                \
                     ctype value[]) {                                                           \
        BEGIN(#fname, M_GET);                                                                   \
        return (fmi2Status)__VA_ARGS__;                                                         \
    }

#define SETTER(fname, ctype, ...)                                                               \
    fmi2Status fname(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,                \
                     const ctype value[]) {                                                     \
        BEGIN(#fname, M_SET);                                                                   \
        return (fmi2Status)__VA_ARGS__;                                                         \
    }

GETTER(fmi2GetReal, fmi2Real, fmu_get(I, FN, FMU_FLOAT64, vr, nvr, value, nvr))
GETTER(fmi2GetInteger, fmi2Integer, fmu_get(I, FN, FMU_INT32, vr, nvr, value, nvr))
GETTER(fmi2GetBoolean, fmi2Boolean, fmu_get(I, FN, FMU_BOOLEAN, vr, nvr, value, nvr))
#if MODEL_NUM_STRINGS > 0 /* packed tables (fmu_packed.c) */
GETTER(fmi2GetString, fmi2String, fmu_get(I, FN, FMU_STRING, vr, nvr, (void *)value, nvr))
#else
GETTER(fmi2GetString, fmi2String, fmu_no_variables_of_type(I, FN, "String", vr, nvr))
#endif

SETTER(fmi2SetReal, fmi2Real, fmu_set(I, FN, FMU_FLOAT64, vr, nvr, value, nvr))
SETTER(fmi2SetInteger, fmi2Integer, fmu_set(I, FN, FMU_INT32, vr, nvr, value, nvr))
SETTER(fmi2SetBoolean, fmi2Boolean, fmu_set(I, FN, FMU_BOOLEAN, vr, nvr, value, nvr))
#if MODEL_NUM_STRINGS > 0
SETTER(fmi2SetString, fmi2String, fmu_set(I, FN, FMU_STRING, vr, nvr, (const void *)value, nvr))
#else
SETTER(fmi2SetString, fmi2String, fmu_no_variables_of_type(I, FN, "String", vr, nvr))
#endif

/* ---- FMU state ---------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2GetFMUstate", M_ALIVE);
    return (fmi2Status)fmu_get_state(I, FN, FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    BEGIN("fmi2SetFMUstate", M_ALIVE);
    return (fmi2Status)fmu_set_state(I, FN, FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2FreeFMUstate", M_ALIVE);
    return (fmi2Status)fmu_free_state(I, FN, FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", M_ALIVE);
    if (!size) return (fmi2Status)fmu_fail(I, "%s: size is NULL", FN);
    *size = fmu_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    BEGIN("fmi2SerializeFMUstate", M_ALIVE);
    return (fmi2Status)fmu_serialize(I, FN, FMUstate, (uint8_t *)serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    BEGIN("fmi2DeSerializeFMUstate", M_ALIVE);
    return (fmi2Status)fmu_deserialize(I, FN, (const uint8_t *)serializedState, size, FMUstate);
}

/* ---- Co-Simulation ------------------------------------------------------------------------ */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    BEGIN("fmi2DoStep", FMU_STEP);
#if defined(MODEL_NX)
    return (fmi2Status)fmu_unsupported(I, "fmi2DoStep (Model Exchange FMU)");
#else
    return (fmi2Status)fmu_do_tick_step(I, FN, currentCommunicationPoint, communicationStepSize);
#endif
}

/* fmi2Get*Status knows one kind each: FMU_OK if `value` may be written with kind s. */
static FmuStatus status_kind(FmuInstance *I, const char *fn, const void *value, fmi2StatusKind s,
                             fmi2StatusKind known, const char *known_name) {
    if (!value) return fmu_fail(I, "%s: value is NULL", fn);
    if (s != known) return fmu_fail(I, "%s: only %s is available", fn, known_name);
    return FMU_OK;
}
#define M_STATUS (FMU_STEP | FMU_TERMINATED | FMU_ERROR_STATE)

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN("fmi2GetRealStatus", M_STATUS);
    if (status_kind(I, FN, value, s, fmi2LastSuccessfulTime, "fmi2LastSuccessfulTime"))
        return fmi2Error;
    *value = fmu_time(I);
    return fmi2OK;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN("fmi2GetBooleanStatus", M_STATUS);
    if (status_kind(I, FN, value, s, fmi2Terminated, "fmi2Terminated")) return fmi2Error;
    *value = fmi2False; /* the FMU never asks to stop */
    return fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    UNSUPPORTED("fmi2GetStatus (fmi2DoStep never returns fmi2Pending)");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    UNSUPPORTED("fmi2GetIntegerStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    UNSUPPORTED("fmi2GetStringStatus (fmi2DoStep never returns fmi2Pending)");
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    UNSUPPORTED("fmi2CancelStep (fmi2DoStep is synchronous)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    UNSUPPORTED("fmi2SetRealInputDerivatives (canInterpolateInputs = false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    UNSUPPORTED("fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder = 0)");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    UNSUPPORTED("fmi2GetDirectionalDerivative");
}

/* ---- Model Exchange (FMI 2.0 Sec. 3.2) -------------------------------------------------------- */

#if defined(MODEL_NX)
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    BEGIN("fmi2EnterEventMode", FMU_STEP);
    return (fmi2Status)fmu_enter_event_mode(I, FN);
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    double next = 0.0;
    FmuStatus st;
    BEGIN("fmi2NewDiscreteStates", FMU_EVENT);
    if (!eventInfo) return (fmi2Status)fmu_fail(I, "%s: eventInfo is NULL", FN);
    st = fmu_me_update(I, FN, &next);
    eventInfo->newDiscreteStatesNeeded = fmi2False; /* all due events handled in one call */
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False; /* events never reset states */
    eventInfo->nextEventTimeDefined = fmi2True;
    eventInfo->nextEventTime = next;
    return (fmi2Status)st;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    BEGIN("fmi2EnterContinuousTimeMode", FMU_EVENT);
    return (fmi2Status)fmu_me_enter_continuous_time(I, FN);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    BEGIN("fmi2CompletedIntegratorStep", FMU_STEP);
    if (!enterEventMode || !terminateSimulation)
        return (fmi2Status)fmu_fail(I, "%s: NULL output argument", FN);
    *enterEventMode = fmi2False; /* time events only, announced by nextEventTime */
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    BEGIN("fmi2SetTime", M_RUNNING);
    return (fmi2Status)fmu_me_set_time(I, FN, time);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    BEGIN("fmi2SetContinuousStates", M_RUNNING);
    return (fmi2Status)fmu_me_set_states(I, FN, x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    BEGIN("fmi2GetDerivatives", M_GET);
    return (fmi2Status)fmu_me_get_derivatives(I, FN, derivatives, nx);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    BEGIN("fmi2GetEventIndicators", M_GET);
    return (fmi2Status)fmu_me_check_no_indicators(I, FN, ni);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    BEGIN("fmi2GetContinuousStates", M_GET);
    return (fmi2Status)fmu_me_get_states(I, FN, x, nx);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    BEGIN("fmi2GetNominalsOfContinuousStates", M_GET);
    return (fmi2Status)fmu_me_get_nominals(I, FN, x_nominal, nx);
}
#else
/* Co-Simulation: the Model Exchange entry points exist (an importer may look them up) and
 * refuse every call */
#define ME_ONLY(fn, params)                                                                     \
    fmi2Status fn params { UNSUPPORTED(#fn " (Model Exchange)"); }
ME_ONLY(fmi2EnterEventMode, (fmi2Component c))
ME_ONLY(fmi2NewDiscreteStates, (fmi2Component c, fmi2EventInfo *fmi2eventInfo))
ME_ONLY(fmi2EnterContinuousTimeMode, (fmi2Component c))
ME_ONLY(fmi2CompletedIntegratorStep, (fmi2Component c,
        fmi2Boolean noSetFMUStatePriorToCurrentPoint, fmi2Boolean *enterEventMode,
        fmi2Boolean *terminateSimulation))
ME_ONLY(fmi2SetTime, (fmi2Component c, fmi2Real time))
ME_ONLY(fmi2SetContinuousStates, (fmi2Component c, const fmi2Real x[], size_t nx))
ME_ONLY(fmi2GetDerivatives, (fmi2Component c, fmi2Real derivatives[], size_t nx))
ME_ONLY(fmi2GetEventIndicators, (fmi2Component c, fmi2Real eventIndicators[], size_t ni))
ME_ONLY(fmi2GetContinuousStates, (fmi2Component c, fmi2Real x[], size_t nx))
ME_ONLY(fmi2GetNominalsOfContinuousStates, (fmi2Component c, fmi2Real x_nominal[], size_t nx))
#undef ME_ONLY
#endif
