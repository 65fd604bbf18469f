/*
 * FMI 2.0 co-simulation API: a thin wrapper around vcs_model (compiled only
 * when vcs_variables.h says FMI_VERSION 2).
 */
#include "vcs_variables.h"

#if FMI_VERSION == 2

#include <string.h>

#include "fmi2Functions.h"
#include "vcs_model.h"

/* Callbacks of the importer, kept for the whole life of the instance. */
typedef struct {
    fmi2CallbackFunctions cb;
} Fmi2Env;

static void *env_alloc(void *env, size_t n, size_t size) {
    return ((Fmi2Env *)env)->cb.allocateMemory(n, size);
}

static void env_free(void *env, void *p) { ((Fmi2Env *)env)->cb.freeMemory(p); }

static void env_log(void *env, const char *instance_name, VcsStatus status,
                    const char *category, const char *message) {
    Fmi2Env *e = (Fmi2Env *)env;
    if (e->cb.logger != NULL)
        e->cb.logger(e->cb.componentEnvironment, instance_name, (fmi2Status)status, category,
                     "%s", message);
}

#define MODEL(c) ((VcsModel *)(c))
#define CHECK(c)                                  \
    do {                                          \
        if (!vcs_model_valid(MODEL(c))) return fmi2Error; \
    } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    CHECK(c);
    return (fmi2Status)vcs_model_set_debug_logging(MODEL(c), loggingOn, nCategories,
                                                   (const char *const *)categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Fmi2Env *env;
    VcsModel *m;
    (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL ||
        functions->freeMemory == NULL) {
        if (functions != NULL && functions->logger != NULL)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "fmi2Instantiate: memory callbacks missing");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        if (functions->logger != NULL)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError",
                              "fmi2Instantiate: this FMU supports co-simulation only");
        return NULL;
    }
    env = (Fmi2Env *)functions->allocateMemory(1, sizeof(Fmi2Env));
    if (env == NULL) return NULL;
    env->cb = *functions;
    m = vcs_model_new(instanceName, fmuGUID, fmuResourceLocation, 1, env_log, env,
                      env_alloc, env_free, env, loggingOn);
    if (m == NULL) {
        functions->freeMemory(env);
        return NULL;
    }
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Fmi2Env *env;
    if (!vcs_model_valid(MODEL(c))) return;
    env = (Fmi2Env *)MODEL(c)->mem_env;
    vcs_model_free(MODEL(c));
    env->cb.freeMemory(env);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    CHECK(c);
    return (fmi2Status)vcs_model_setup_experiment(MODEL(c), startTime, stopTimeDefined,
                                                  stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK(c);
    return (fmi2Status)vcs_model_enter_initialization(MODEL(c), MODEL(c)->start_time);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK(c);
    return (fmi2Status)vcs_model_exit_initialization(MODEL(c));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK(c);
    return (fmi2Status)vcs_model_terminate(MODEL(c));
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK(c);
    return (fmi2Status)vcs_model_reset(MODEL(c));
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK(c);
    return (fmi2Status)vcs_model_get(MODEL(c), VCS_VALUE_FLOAT64, vr, nvr, value, nvr);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    CHECK(c);
    return (fmi2Status)vcs_model_get(MODEL(c), VCS_VALUE_INT32, vr, nvr, value, nvr);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    CHECK(c);
    return (fmi2Status)vcs_model_get(MODEL(c), VCS_VALUE_BOOL_INT, vr, nvr, value, nvr);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)value;
    CHECK(c);
    if (nvr == 0) return fmi2OK;
    vcs_model_log(MODEL(c), VCS_ERROR, "logStatusError",
                  "fmi2GetString: value reference %u is not a String variable (the FMU has none)",
                  vr != NULL ? (unsigned)vr[0] : 0u);
    return fmi2Error;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK(c);
    return (fmi2Status)vcs_model_set(MODEL(c), VCS_VALUE_FLOAT64, vr, nvr, value, nvr);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    CHECK(c);
    return (fmi2Status)vcs_model_set(MODEL(c), VCS_VALUE_INT32, vr, nvr, value, nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    CHECK(c);
    return (fmi2Status)vcs_model_set(MODEL(c), VCS_VALUE_BOOL_INT, vr, nvr, value, nvr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)value;
    CHECK(c);
    if (nvr == 0) return fmi2OK;
    vcs_model_log(MODEL(c), VCS_ERROR, "logStatusError",
                  "fmi2SetString: value reference %u is not a String variable (the FMU has none)",
                  vr != NULL ? (unsigned)vr[0] : 0u);
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK(c);
    return (fmi2Status)vcs_model_get_state(MODEL(c), FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK(c);
    return (fmi2Status)vcs_model_set_state(MODEL(c), FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK(c);
    return (fmi2Status)vcs_model_free_state(MODEL(c), FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    CHECK(c);
    return (fmi2Status)vcs_model_state_size(MODEL(c), FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    CHECK(c);
    return (fmi2Status)vcs_model_serialize(MODEL(c), FMUstate, (unsigned char *)serializedState,
                                           size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    CHECK(c);
    return (fmi2Status)vcs_model_deserialize(MODEL(c), (const unsigned char *)serializedState,
                                             size, FMUstate);
}

static fmi2Status unsupported(fmi2Component c, const char *fn) {
    CHECK(c);
    vcs_model_log(MODEL(c), VCS_ERROR, "logStatusError", "%s: not supported by this FMU", fn);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c);
    return (fmi2Status)vcs_model_do_step(MODEL(c), currentCommunicationPoint,
                                         communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return unsupported(c, "fmi2CancelStep (doStep never returns fmi2Pending)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CHECK(c);
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = MODEL(c)->time;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetRealStatus");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK(c);
    if (s == fmi2Terminated && value != NULL) {
        *value = fmi2False;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}

/* Model Exchange: not provided (the model description declares CoSimulation only).  The
 * functions exist so that importers which resolve every FMI 2 symbol when loading the
 * binary (fmuloader and others) load it; each one returns fmi2Error. */
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    return unsupported(c, "fmi2EnterEventMode (Model Exchange)");
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    (void)eventInfo;
    return unsupported(c, "fmi2NewDiscreteStates (Model Exchange)");
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return unsupported(c, "fmi2EnterContinuousTimeMode (Model Exchange)");
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return unsupported(c, "fmi2CompletedIntegratorStep (Model Exchange)");
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    return unsupported(c, "fmi2SetTime (Model Exchange)");
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x; (void)nx;
    return unsupported(c, "fmi2SetContinuousStates (Model Exchange)");
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives; (void)nx;
    return unsupported(c, "fmi2GetDerivatives (Model Exchange)");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators; (void)ni;
    return unsupported(c, "fmi2GetEventIndicators (Model Exchange)");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x; (void)nx;
    return unsupported(c, "fmi2GetContinuousStates (Model Exchange)");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal; (void)nx;
    return unsupported(c, "fmi2GetNominalsOfContinuousStates (Model Exchange)");
}

#else
/* FMI 3 build: this file is empty (ISO C wants a declaration). */
typedef int vcs_fmi2_functions_unused;
#endif
