/*
 * FMI 3.0 co-simulation API: a thin wrapper around vcs_model (compiled only
 * when vcs_variables.h says FMI_VERSION 3).  Exported without a function
 * prefix: FMI3_FUNCTION_PREFIX must not be defined (fmpy's CMake project
 * defines it empty on Windows only).
 */
#include "vcs_variables.h"

#if FMI_VERSION == 3

#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "vcs_model.h"

/* The importer's log callback and environment. */
typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Fmi3Env;

static void *mem_alloc(void *env, size_t n, size_t size) {
    (void)env;
    return calloc(n, size);
}

static void mem_free(void *env, void *p) {
    (void)env;
    free(p);
}

static void env_log(void *env, const char *instance_name, VcsStatus status,
                    const char *category, const char *message) {
    Fmi3Env *e = (Fmi3Env *)env;
    (void)instance_name;
    if (e->log != NULL) e->log(e->env, (fmi3Status)status, category, message);
}

#define MODEL(c) ((VcsModel *)(c))
#define CHECK(c)                                          \
    do {                                                  \
        if (!vcs_model_valid(MODEL(c))) return fmi3Error; \
    } while (0)

static fmi3Status unsupported(fmi3Instance c, const char *fn) {
    CHECK(c);
    vcs_model_log(MODEL(c), VCS_ERROR, "logStatusError", "%s: not supported by this FMU", fn);
    return fmi3Error;
}

/* Get/set of a type the FMU has no variable of: fine for no references. */
static fmi3Status no_such_type(fmi3Instance c, const char *fn, const fmi3ValueReference vr[],
                               size_t nvr) {
    CHECK(c);
    if (nvr == 0) return fmi3OK;
    vcs_model_log(MODEL(c), VCS_ERROR, "logStatusError",
                  "%s: value reference %u is not a variable of this type (the FMU has none)",
                  fn, vr != NULL ? (unsigned)vr[0] : 0u);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    CHECK(c);
    return (fmi3Status)vcs_model_set_debug_logging(MODEL(c), loggingOn, nCategories,
                                                   (const char *const *)categories);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn;
    if (logMessage != NULL)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    Fmi3Env *env;
    VcsModel *m;
    (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)intermediateUpdate;
    if (eventModeUsed || nRequiredIntermediateVariables > 0) {
        if (logMessage != NULL)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: this FMU has no event mode and no"
                       " intermediate variables");
        return NULL;
    }
    env = (Fmi3Env *)calloc(1, sizeof(Fmi3Env));
    if (env == NULL) return NULL;
    env->env = instanceEnvironment;
    env->log = logMessage;
    m = vcs_model_new(instanceName, instantiationToken, resourcePath, 0, env_log, env,
                      mem_alloc, mem_free, NULL, loggingOn);
    if (m == NULL) {
        free(env);
        return NULL;
    }
    return m;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn; (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage != NULL)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) {
    void *env;
    if (!vcs_model_valid(MODEL(c))) return;
    env = MODEL(c)->log_env;
    vcs_model_free(MODEL(c));
    free(env);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    VcsStatus status;
    (void)toleranceDefined; (void)tolerance;
    CHECK(c);
    status = vcs_model_setup_experiment(MODEL(c), startTime, stopTimeDefined, stopTime);
    if (status != VCS_OK) return (fmi3Status)status;
    return (fmi3Status)vcs_model_enter_initialization(MODEL(c), startTime);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    CHECK(c);
    return (fmi3Status)vcs_model_exit_initialization(MODEL(c));
}

fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterEventMode (the FMU has no event mode)");
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    CHECK(c);
    return (fmi3Status)vcs_model_terminate(MODEL(c));
}

fmi3Status fmi3Reset(fmi3Instance c) {
    CHECK(c);
    return (fmi3Status)vcs_model_reset(MODEL(c));
}

/* -- get and set ------------------------------------------------------------ */

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    CHECK(c);
    return (fmi3Status)vcs_model_get(MODEL(c), VCS_VALUE_FLOAT64, vr, nvr, values, nValues);
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int32 values[], size_t nValues) {
    CHECK(c);
    return (fmi3Status)vcs_model_get(MODEL(c), VCS_VALUE_INT32, vr, nvr, values, nValues);
}

fmi3Status fmi3GetInt64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int64 values[], size_t nValues) {
    CHECK(c);
    return (fmi3Status)vcs_model_get(MODEL(c), VCS_VALUE_INT64, vr, nvr, values, nValues);
}

fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Boolean values[], size_t nValues) {
    CHECK(c);
    return (fmi3Status)vcs_model_get(MODEL(c), VCS_VALUE_BOOL_U8, vr, nvr, values, nValues);
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    CHECK(c);
    return (fmi3Status)vcs_model_set(MODEL(c), VCS_VALUE_FLOAT64, vr, nvr, values, nValues);
}

fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int32 values[], size_t nValues) {
    CHECK(c);
    return (fmi3Status)vcs_model_set(MODEL(c), VCS_VALUE_INT32, vr, nvr, values, nValues);
}

fmi3Status fmi3SetInt64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int64 values[], size_t nValues) {
    CHECK(c);
    return (fmi3Status)vcs_model_set(MODEL(c), VCS_VALUE_INT64, vr, nvr, values, nValues);
}

fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues) {
    CHECK(c);
    return (fmi3Status)vcs_model_set(MODEL(c), VCS_VALUE_BOOL_U8, vr, nvr, values, nValues);
}

#define NO_TYPE_GET(T, CT)                                                                   \
    fmi3Status fmi3Get##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,        \
                          CT values[], size_t nValues) {                                    \
        (void)values; (void)nValues;                                                        \
        return no_such_type(c, "fmi3Get" #T, vr, nvr);                                      \
    }
#define NO_TYPE_SET(T, CT)                                                                   \
    fmi3Status fmi3Set##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,        \
                          const CT values[], size_t nValues) {                              \
        (void)values; (void)nValues;                                                        \
        return no_such_type(c, "fmi3Set" #T, vr, nvr);                                      \
    }

NO_TYPE_GET(Float32, fmi3Float32)
NO_TYPE_GET(Int8, fmi3Int8)
NO_TYPE_GET(UInt8, fmi3UInt8)
NO_TYPE_GET(Int16, fmi3Int16)
NO_TYPE_GET(UInt16, fmi3UInt16)
NO_TYPE_GET(UInt32, fmi3UInt32)
NO_TYPE_GET(UInt64, fmi3UInt64)
NO_TYPE_GET(String, fmi3String)
NO_TYPE_SET(Float32, fmi3Float32)
NO_TYPE_SET(Int8, fmi3Int8)
NO_TYPE_SET(UInt8, fmi3UInt8)
NO_TYPE_SET(Int16, fmi3Int16)
NO_TYPE_SET(UInt16, fmi3UInt16)
NO_TYPE_SET(UInt32, fmi3UInt32)
NO_TYPE_SET(UInt64, fmi3UInt64)
NO_TYPE_SET(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    return no_such_type(c, "fmi3GetBinary", vr, nvr);
}

fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    return no_such_type(c, "fmi3SetBinary", vr, nvr);
}

fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    (void)values;
    return no_such_type(c, "fmi3GetClock", vr, nvr);
}

fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    (void)values;
    return no_such_type(c, "fmi3SetClock", vr, nvr);
}

/* -- dependencies and derivatives: not provided ------------------------------ */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    return unsupported(c, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return unsupported(c, "fmi3GetVariableDependencies");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(c, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(c, "fmi3GetAdjointDerivative");
}

/* -- FMU state ---------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    CHECK(c);
    return (fmi3Status)vcs_model_get_state(MODEL(c), FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState FMUState) {
    CHECK(c);
    return (fmi3Status)vcs_model_set_state(MODEL(c), FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    CHECK(c);
    return (fmi3Status)vcs_model_free_state(MODEL(c), FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState FMUState, size_t *size) {
    CHECK(c);
    return (fmi3Status)vcs_model_state_size(MODEL(c), FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    CHECK(c);
    return (fmi3Status)vcs_model_serialize(MODEL(c), FMUState, serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    CHECK(c);
    return (fmi3Status)vcs_model_deserialize(MODEL(c), serializedState, size, FMUState);
}

/* -- configuration, clocks, discrete states, model exchange: not provided ----- */

fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterConfigurationMode (no structural parameters)");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3ExitConfigurationMode (no structural parameters)");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)intervals; (void)qualifiers;
    return no_such_type(c, "fmi3GetIntervalDecimal", vr, nvr);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)counters; (void)resolutions; (void)qualifiers;
    return no_such_type(c, "fmi3GetIntervalFraction", vr, nvr);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    (void)shifts;
    return no_such_type(c, "fmi3GetShiftDecimal", vr, nvr);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)counters; (void)resolutions;
    return no_such_type(c, "fmi3GetShiftFraction", vr, nvr);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    (void)intervals;
    return no_such_type(c, "fmi3SetIntervalDecimal", vr, nvr);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)counters; (void)resolutions;
    return no_such_type(c, "fmi3SetIntervalFraction", vr, nvr);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)shifts;
    return no_such_type(c, "fmi3SetShiftDecimal", vr, nvr);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)counters; (void)resolutions;
    return no_such_type(c, "fmi3SetShiftFraction", vr, nvr);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    return unsupported(c, "fmi3EvaluateDiscreteStates");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined; (void)nextEventTime;
    return unsupported(c, "fmi3UpdateDiscreteStates (the FMU has no event mode)");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterContinuousTimeMode");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return unsupported(c, "fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    (void)time;
    return unsupported(c, "fmi3SetTime");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    return unsupported(c, "fmi3SetContinuousStates");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates;
    return unsupported(c, "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators;
    return unsupported(c, "fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    return unsupported(c, "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates;
    return unsupported(c, "fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *nEventIndicators) {
    CHECK(c);
    if (nEventIndicators == NULL) return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *nContinuousStates) {
    CHECK(c);
    if (nContinuousStates == NULL) return fmi3Error;
    *nContinuousStates = 0;
    return fmi3OK;
}

/* -- co-simulation ---------------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    CHECK(c);
    if (MODEL(c)->mode == VCS_MODE_STEP) return fmi3OK; /* already there (no event mode) */
    return unsupported(c, "fmi3EnterStepMode (the FMU has no event mode)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return unsupported(c, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    fmi3Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c);
    if (eventHandlingNeeded == NULL || terminateSimulation == NULL || earlyReturn == NULL ||
        lastSuccessfulTime == NULL) {
        vcs_model_log(MODEL(c), VCS_ERROR, "logStatusError", "fmi3DoStep: null pointer");
        return fmi3Error;
    }
    status = (fmi3Status)vcs_model_do_step(MODEL(c), currentCommunicationPoint,
                                           communicationStepSize);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = MODEL(c)->time;
    return status;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return unsupported(c, "fmi3ActivateModelPartition");
}

#else
/* FMI 2 build: this file is empty (ISO C wants a declaration). */
typedef int vcs_fmi3_functions_unused;
#endif
