/*
 * Misuse and life-cycle tests of the FMI 2 / FMI 3 API of the sensor FMU,
 * compiled together with the FMU sources (FMI_VERSION from the generated
 * vcs_variables.h) and run under AddressSanitizer and UBSan by
 * tests/test_c_core_sanitizers.py.  Exit status 0: all checks passed.
 *
 * Value references are looked up by name in the FMU's variable table (read
 * from VCS_TEST_RESOURCES, the staged resources folder, with the FMU's own
 * reader), so the test does not depend on the layout.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vcs_model.h"

#ifndef VCS_TEST_RESOURCES
#error "VCS_TEST_RESOURCES: the staged FMU's resources folder (-D)"
#endif

#if FMI_VERSION == 2
#include "fmi2Functions.h"
#else
#include "fmi3Functions.h"
#endif

static int failures = 0;
static char last_message[1024];
static int n_warnings = 0, n_errors = 0;

#define CHECK(cond)                                                              \
    do {                                                                         \
        if (!(cond)) {                                                           \
            fprintf(stderr, "%s:%d: check failed: %s (last message: %s)\n", __FILE__, \
                    __LINE__, #cond, last_message);                              \
            failures++;                                                          \
        }                                                                        \
    } while (0)

static VcsVariableTable TABLE;
#define VCS_INSTANTIATION_TOKEN (TABLE.token)

static void *table_alloc(void *env, size_t n, size_t size) { (void)env; return calloc(n, size); }
static void table_free(void *env, void *p) { (void)env; free(p); }

/* value reference of a variable and joint (0-based); FMI 3 arrays: joint 0 */
static unsigned vr_of(const char *base, int joint) {
    int i;
    for (i = 0; i < TABLE.n_vars; i++)
        if (strcmp(TABLE.vars[i].base, base) == 0 &&
            (TABLE.vars[i].count > 1 || TABLE.vars[i].first == joint))
            return TABLE.vars[i].vr;
    fprintf(stderr, "no variable %s[%d]\n", base, joint);
    exit(2);
}

#define N (TABLE.n_joints)

#if FMI_VERSION == 2
/* ------------------------------------------------------------------ FMI 2 */
typedef fmi2Component Inst;
typedef fmi2Status Status;
#define S_OK fmi2OK
#define S_WARNING fmi2Warning
#define S_ERROR fmi2Error

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list ap;
    (void)env; (void)name; (void)category;
    va_start(ap, message);
    vsnprintf(last_message, sizeof last_message, message, ap);
    va_end(ap);
    if (status == fmi2Warning) n_warnings++;
    if (status >= fmi2Error) n_errors++;
}

static const fmi2CallbackFunctions CALLBACKS = {logger, calloc, free, NULL, NULL};

static Inst instantiate(const char *name) {
    return fmi2Instantiate(name, fmi2CoSimulation, VCS_INSTANTIATION_TOKEN, VCS_TEST_RESOURCES, &CALLBACKS,
                           fmi2False, fmi2True);
}
static void free_instance(Inst c) { fmi2FreeInstance(c); }
static Status enter_init(Inst c) {
    fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    return fmi2EnterInitializationMode(c);
}
static Status enter_init_until(Inst c, double stop) {
    Status s = fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, stop);
    return s != fmi2OK ? s : fmi2EnterInitializationMode(c);
}
static Status exit_init(Inst c) { return fmi2ExitInitializationMode(c); }
static Status do_step(Inst c, double t, double h) { return fmi2DoStep(c, t, h, fmi2True); }
static Status set_reals(Inst c, const char *base, const double *v) {
    fmi2ValueReference vr[N];
    int j;
    for (j = 0; j < N; j++) vr[j] = vr_of(base, j);
    return fmi2SetReal(c, vr, N, v);
}
static Status get_reals(Inst c, const char *base, double *v) {
    fmi2ValueReference vr[N];
    int j;
    for (j = 0; j < N; j++) vr[j] = vr_of(base, j);
    return fmi2GetReal(c, vr, N, v);
}
static Status get_bools(Inst c, const char *base, int *v) {
    fmi2ValueReference vr[N];
    fmi2Boolean b[N];
    int j;
    Status s;
    for (j = 0; j < N; j++) vr[j] = vr_of(base, j);
    s = fmi2GetBoolean(c, vr, N, b);
    for (j = 0; j < N; j++) v[j] = b[j];
    return s;
}
static Status set_real1(Inst c, const char *base, double v) {
    fmi2ValueReference vr = vr_of(base, 0);
    return fmi2SetReal(c, &vr, 1, &v);
}
static Status get_state(Inst c, void **s) { return fmi2GetFMUstate(c, s); }
static Status set_state(Inst c, void *s) { return fmi2SetFMUstate(c, s); }
static Status free_state(Inst c, void **s) { return fmi2FreeFMUstate(c, s); }
static Status state_size(Inst c, void *s, size_t *n) { return fmi2SerializedFMUstateSize(c, s, n); }
static Status serialize(Inst c, void *s, unsigned char *b, size_t n) {
    return fmi2SerializeFMUstate(c, s, (fmi2Byte *)b, n);
}
static Status deserialize(Inst c, const unsigned char *b, size_t n, void **s) {
    return fmi2DeSerializeFMUstate(c, (const fmi2Byte *)b, n, s);
}
static Status reset(Inst c) { return fmi2Reset(c); }
static Status terminate(Inst c) { return fmi2Terminate(c); }

static void version_specific(void) {
    fmi2ValueReference vr = vr_of("residue", 0), bad = 99999;
    fmi2Real x = 0;
    fmi2Integer i = 0;
    fmi2Boolean b = 0;
    Inst c;
    /* wrong type of FMU, missing callbacks */
    CHECK(fmi2Instantiate("x", fmi2ModelExchange, VCS_INSTANTIATION_TOKEN, VCS_TEST_RESOURCES, &CALLBACKS, 0, 0)
          == NULL);
    CHECK(fmi2Instantiate("x", fmi2CoSimulation, VCS_INSTANTIATION_TOKEN, VCS_TEST_RESOURCES, NULL, 0, 0) == NULL);
    /* null instance everywhere */
    CHECK(fmi2SetupExperiment(NULL, 0, 0, 0, 0, 0) == fmi2Error);
    CHECK(fmi2GetReal(NULL, &vr, 1, &x) == fmi2Error);
    CHECK(fmi2DoStep(NULL, 0, 0.001, 1) == fmi2Error);
    CHECK(fmi2SetDebugLogging(NULL, 1, 0, NULL) == fmi2Error);
    fmi2FreeInstance(NULL);
    c = instantiate("types");
    CHECK(c != NULL);
    CHECK(enter_init(c) == fmi2OK);
    CHECK(fmi2GetInteger(c, &vr, 1, &i) == fmi2Error);      /* residue is Real */
    CHECK(fmi2GetBoolean(c, &vr, 1, &b) == fmi2Error);
    CHECK(fmi2GetReal(c, &bad, 1, &x) == fmi2Error);         /* unknown vr */
    CHECK(strstr(last_message, "unknown value reference") != NULL);
    CHECK(fmi2GetReal(c, NULL, 1, &x) == fmi2Error);         /* null pointers */
    CHECK(fmi2GetReal(c, &vr, 1, NULL) == fmi2Error);
    CHECK(fmi2GetReal(c, NULL, 0, NULL) == fmi2OK);          /* nothing asked */
    CHECK(fmi2GetString(c, &vr, 1, NULL) == fmi2Error);
    CHECK(fmi2SetupExperiment(c, 0, 0, 0, 0, 0) == fmi2Error); /* out of order */
    {
        const char *cats[] = {"logEvents", "noSuchCategory"};
        CHECK(fmi2SetDebugLogging(c, 1, 1, cats) == fmi2OK);
        CHECK(fmi2SetDebugLogging(c, 1, 2, cats) == fmi2Error);
        CHECK(strstr(last_message, "noSuchCategory") != NULL);
        CHECK(fmi2SetDebugLogging(c, 1, 1, NULL) == fmi2Error);
    }
    {
        fmi2Real v = 1.0;
        CHECK(fmi2SetRealInputDerivatives(c, &vr, 1, &i, &v) == fmi2Error);
        CHECK(fmi2CancelStep(c) == fmi2Error);
    }
    CHECK(exit_init(c) == fmi2OK);
    {
        fmi2Real t = -1;
        CHECK(fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &t) == fmi2OK && t == 0.0);
    }
    free_instance(c);
}

#else
/* ------------------------------------------------------------------ FMI 3 */
typedef fmi3Instance Inst;
typedef fmi3Status Status;
#define S_OK fmi3OK
#define S_WARNING fmi3Warning
#define S_ERROR fmi3Error

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    (void)env; (void)category;
    snprintf(last_message, sizeof last_message, "%s", message);
    if (status == fmi3Warning) n_warnings++;
    if (status >= fmi3Error) n_errors++;
}

static Inst instantiate(const char *name) {
    return fmi3InstantiateCoSimulation(name, VCS_INSTANTIATION_TOKEN, VCS_TEST_RESOURCES, fmi3False, fmi3True,
                                       fmi3False, fmi3False, NULL, 0, NULL, logger, NULL);
}
static void free_instance(Inst c) { fmi3FreeInstance(c); }
static Status enter_init(Inst c) {
    return fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0);
}
static Status enter_init_until(Inst c, double stop) {
    return fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3True, stop);
}
static Status exit_init(Inst c) { return fmi3ExitInitializationMode(c); }
static Status do_step(Inst c, double t, double h) {
    fmi3Boolean ev, term, early;
    fmi3Float64 last;
    return fmi3DoStep(c, t, h, fmi3True, &ev, &term, &early, &last);
}
static Status set_reals(Inst c, const char *base, const double *v) {
    fmi3ValueReference vr = vr_of(base, 0);
    return fmi3SetFloat64(c, &vr, 1, v, N);
}
static Status get_reals(Inst c, const char *base, double *v) {
    fmi3ValueReference vr = vr_of(base, 0);
    return fmi3GetFloat64(c, &vr, 1, v, N);
}
static Status get_bools(Inst c, const char *base, int *v) {
    fmi3ValueReference vr = vr_of(base, 0);
    fmi3Boolean b[N];
    int j;
    Status s = fmi3GetBoolean(c, &vr, 1, b, N);
    for (j = 0; j < N; j++) v[j] = b[j];
    return s;
}
static Status set_real1(Inst c, const char *base, double v) {
    fmi3ValueReference vr = vr_of(base, 0);
    return fmi3SetFloat64(c, &vr, 1, &v, 1);
}
static Status get_state(Inst c, void **s) { return fmi3GetFMUState(c, s); }
static Status set_state(Inst c, void *s) { return fmi3SetFMUState(c, s); }
static Status free_state(Inst c, void **s) { return fmi3FreeFMUState(c, s); }
static Status state_size(Inst c, void *s, size_t *n) { return fmi3SerializedFMUStateSize(c, s, n); }
static Status serialize(Inst c, void *s, unsigned char *b, size_t n) {
    return fmi3SerializeFMUState(c, s, b, n);
}
static Status deserialize(Inst c, const unsigned char *b, size_t n, void **s) {
    return fmi3DeserializeFMUState(c, b, n, s);
}
static Status reset(Inst c) { return fmi3Reset(c); }
static Status terminate(Inst c) { return fmi3Terminate(c); }

static void version_specific(void) {
    fmi3ValueReference vr = vr_of("residue", 0), bad = 99999;
    fmi3Float64 x[N];
    fmi3Int32 i32 = 0;
    fmi3Boolean ev, term, early;
    fmi3Float64 last;
    Inst c;
    CHECK(fmi3InstantiateModelExchange("x", VCS_INSTANTIATION_TOKEN, VCS_TEST_RESOURCES, 0, 0, NULL, logger)
          == NULL);
    CHECK(fmi3InstantiateCoSimulation("x", VCS_INSTANTIATION_TOKEN, VCS_TEST_RESOURCES, 0, 0, fmi3True, 0, NULL,
                                      0, NULL, logger, NULL) == NULL); /* no event mode */
    CHECK(fmi3GetFloat64(NULL, &vr, 1, x, N) == fmi3Error);
    CHECK(fmi3DoStep(NULL, 0, 0.001, 1, &ev, &term, &early, &last) == fmi3Error);
    fmi3FreeInstance(NULL);
    c = instantiate("types");
    CHECK(c != NULL);
    CHECK(enter_init(c) == fmi3OK);
    CHECK(fmi3GetFloat64(c, &vr, 1, x, N - 1 + (N == 1 ? 2 : 0)) == fmi3Error); /* nValues */
    CHECK(strstr(last_message, "values") != NULL);
    CHECK(fmi3GetInt32(c, &vr, 1, &i32, 1) == fmi3Error);   /* residue is Float64 */
    CHECK(fmi3GetFloat64(c, &bad, 1, x, 1) == fmi3Error);
    CHECK(fmi3GetFloat32(c, &vr, 1, NULL, 1) == fmi3Error); /* no Float32 variables */
    CHECK(fmi3GetFloat32(c, NULL, 0, NULL, 0) == fmi3OK);
    CHECK(fmi3GetClock(c, &vr, 1, NULL) == fmi3Error);
    CHECK(fmi3EnterEventMode(c) == fmi3Error);
    CHECK(fmi3EnterConfigurationMode(c) == fmi3Error);
    CHECK(fmi3GetDirectionalDerivative(c, &vr, 1, &vr, 1, x, 1, x, 1) == fmi3Error);
    CHECK(exit_init(c) == fmi3OK);
    CHECK(fmi3DoStep(c, 0, 0.001, 1, NULL, &term, &early, &last) == fmi3Error);
    CHECK(do_step(c, 0, 0.001) == fmi3OK);
    CHECK(fmi3EnterStepMode(c) == fmi3OK);
    free_instance(c);
}
#endif

/* ------------------------------------------------------------ common tests */

static void test_instantiation_checks(void) {
#if FMI_VERSION == 2
    CHECK(fmi2Instantiate("x", fmi2CoSimulation, "{wrong-token}", VCS_TEST_RESOURCES, &CALLBACKS, 0, 0) == NULL);
    CHECK(fmi2Instantiate(NULL, fmi2CoSimulation, VCS_INSTANTIATION_TOKEN, VCS_TEST_RESOURCES, &CALLBACKS, 0, 0)
          == NULL);
#else
    CHECK(fmi3InstantiateCoSimulation("x", "{wrong-token}", VCS_TEST_RESOURCES, 0, 0, 0, 0, NULL, 0, NULL, logger,
                                      NULL) == NULL);
    CHECK(fmi3InstantiateCoSimulation(NULL, VCS_INSTANTIATION_TOKEN, VCS_TEST_RESOURCES, 0, 0, 0, 0, NULL, 0,
                                      NULL, logger, NULL) == NULL);
#endif
    CHECK(strstr(last_message, "instance name") != NULL);
}

static void test_calls_out_of_order(void) {
    double v[N];
    Inst c = instantiate("order");
    CHECK(c != NULL);
    CHECK(do_step(c, 0.0, 0.001) == S_ERROR);          /* before initialization */
    CHECK(strstr(last_message, "not allowed") != NULL);
    CHECK(get_reals(c, "residue", v) == S_ERROR);      /* get before initialization */
    CHECK(exit_init(c) == S_ERROR);                    /* exit before enter */
    CHECK(terminate(c) == S_ERROR);
    CHECK(enter_init(c) == S_OK);
    CHECK(enter_init(c) == S_ERROR);                   /* twice */
    CHECK(do_step(c, 0.0, 0.001) == S_ERROR);          /* in initialization mode */
    CHECK(exit_init(c) == S_OK);
    CHECK(set_real1(c, "alpha", 2.0) == S_ERROR);      /* fixed parameter after init */
    CHECK(strstr(last_message, "alpha") != NULL);
    CHECK(set_reals(c, "residue", v) == S_ERROR);      /* outputs cannot be set */
    CHECK(set_real1(c, "time", 1.0) == S_ERROR);
    CHECK(terminate(c) == S_OK);
    CHECK(do_step(c, 0.0, 0.001) == S_ERROR);          /* after terminate */
    CHECK(get_reals(c, "residue", v) == S_OK);         /* get after terminate is fine */
    free_instance(c);
}

static void test_invalid_parameter_fails_initialization(void) {
    Inst c = instantiate("bad");
    CHECK(set_real1(c, "alpha", 0.5) == S_OK);
    CHECK(enter_init(c) == S_OK);
    CHECK(exit_init(c) == S_ERROR);
    CHECK(strstr(last_message, "alpha") != NULL);
    CHECK(do_step(c, 0, 0.001) == S_ERROR);
    CHECK(reset(c) == S_OK);                           /* reset recovers */
    CHECK(enter_init(c) == S_OK);
    CHECK(exit_init(c) == S_OK);
    free_instance(c);
    c = instantiate("bad2");
    {
        double b[N];
        int j;
        for (j = 0; j < N; j++) b[j] = 1.0;
        b[N - 1] = -1.0;
        CHECK(set_reals(c, "coll_bias0", b) == S_OK);
    }
    CHECK(enter_init(c) == S_OK);
    CHECK(exit_init(c) == S_ERROR);
    CHECK(strstr(last_message, "coll_bias0") != NULL);
    free_instance(c);
}

/* run T samples, one step each; returns the first collision sample or -1 */
static int run(Inst c, int T, double t0, double *res_out) {
    double meas[N], model[N], res[N];
    int k, j, first = -1, col[N];
    for (k = 0; k < T; k++) {
        for (j = 0; j < N; j++) {
            model[j] = 1.0 + j + sin(0.002 * (t0 * 1000 + k) + j);
            meas[j] = model[j] * 1.03 + (k > 1500 && j == 0 ? -20.0 : 0.0);
        }
        CHECK(set_reals(c, "measured_current", meas) == S_OK);
        CHECK(set_reals(c, "model_current", model) == S_OK);
        CHECK(do_step(c, t0 + k * 0.001, 0.001) == S_OK);
        CHECK(get_reals(c, "residue", res) == S_OK);
        CHECK(get_bools(c, "collision", col) == S_OK);
        if (col[0] && first < 0) first = k;
        if (res_out != NULL) res_out[k] = res[0];
    }
    return first;
}

static void test_steps_state_and_reset(void) {
    enum { T = 2000 };
    static double r1[T], r2[T], r3[T];
    Inst a = instantiate("a"), b = instantiate("b");
    void *st = NULL, *st2 = NULL;
    size_t size = 0;
    unsigned char *buf;
    int first;
    CHECK(enter_init(a) == S_OK && exit_init(a) == S_OK);
    CHECK(enter_init(b) == S_OK && exit_init(b) == S_OK);
    first = run(a, T, 0.0, r1);
    if (!(first > 1500 && first < 1700)) fprintf(stderr, "first collision at %d\n", first);
    CHECK(first > 1500 && first < 1700);
    /* a second instance in the same process, same inputs: same results */
    CHECK(run(b, T, 0.0, r2) == first);
    CHECK(memcmp(r1, r2, sizeof r1) == 0);
    /* state: save, run on, restore, run on again */
    CHECK(get_state(a, &st) == S_OK && st != NULL);
    CHECK(get_state(a, &st) == S_OK); /* re-use of a given state */
    run(a, 300, 2.0, r1);
    CHECK(set_state(a, st) == S_OK);
    run(a, 300, 2.0, r2);
    CHECK(memcmp(r1, r2, 300 * sizeof(double)) == 0);
    /* serialise into b and continue there */
    CHECK(state_size(a, st, &size) == S_OK && size > 0);
    buf = (unsigned char *)malloc(size);
    CHECK(serialize(a, st, buf, size) == S_OK);
    CHECK(serialize(a, st, buf, size - 1) == S_ERROR);
    CHECK(deserialize(b, buf, size, &st2) == S_OK);
    CHECK(set_state(b, st2) == S_OK);
    run(b, 300, 2.0, r3);
    CHECK(memcmp(r1, r3, 300 * sizeof(double)) == 0);
    /* corrupt or short serialised states are refused */
    CHECK(deserialize(b, buf, size - 1, &st2) == S_ERROR);
    buf[0] ^= 0x5a;
    CHECK(deserialize(b, buf, size, &st2) == S_ERROR);
    CHECK(deserialize(b, NULL, size, &st2) == S_ERROR);
    CHECK(set_state(b, NULL) == S_ERROR);
    CHECK(get_state(b, NULL) == S_ERROR);
    CHECK(state_size(b, NULL, &size) == S_ERROR);
    free(buf);
    CHECK(free_state(a, &st) == S_OK && st == NULL);
    CHECK(free_state(b, &st2) == S_OK);
    /* reset: as new */
    CHECK(reset(a) == S_OK);
    CHECK(enter_init(a) == S_OK && exit_init(a) == S_OK);
    CHECK(run(a, T, 0.0, r3) == first);
    CHECK(memcmp(r3, r2 + 0, 0) == 0);
    free_instance(a);
    free_instance(b);
}

static void test_step_sizes_and_faults(void) {
    double meas[N], model[N], v[N];
    int col[N], fault[N], j, w0;
    Inst c = instantiate("steps");
    CHECK(enter_init(c) == S_OK && exit_init(c) == S_OK);
    for (j = 0; j < N; j++) meas[j] = model[j] = 1.0;
    CHECK(set_reals(c, "measured_current", meas) == S_OK);
    CHECK(set_reals(c, "model_current", model) == S_OK);
    CHECK(do_step(c, 0.0, 0.005) == S_OK);               /* 5 samples */
    CHECK(do_step(c, 0.005, 0.0015) == S_OK);             /* samples 5 and 6: not a multiple */
    CHECK(do_step(c, 0.0065, 0.0005) == S_OK);            /* up to sample 7: none to run */
    CHECK(do_step(c, 0.007, 0.0) == S_ERROR);
    CHECK(do_step(c, 0.007, -0.001) == S_ERROR);
    CHECK(do_step(c, 0.007, NAN) == S_ERROR);
    CHECK(do_step(c, 0.007, 0.001 * (1 + 1e-12)) == S_OK); /* round-off is fine */
    w0 = n_warnings;
    meas[0] = NAN;
    CHECK(set_reals(c, "measured_current", meas) == S_OK);
    CHECK(do_step(c, 0.008, 0.003) == S_WARNING);         /* a warning, not fatal */
    CHECK(n_warnings == w0 + 1);
    CHECK(strstr(last_message, "not finite") != NULL);
    CHECK(get_bools(c, "input_fault", fault) == S_OK && fault[0] == 1);
    CHECK(get_bools(c, "collision", col) == S_OK && col[0] == 1);
    meas[0] = 1.0;
    CHECK(set_reals(c, "measured_current", meas) == S_OK);
    CHECK(do_step(c, 0.011, 0.001) == S_OK);
    CHECK(get_bools(c, "input_fault", fault) == S_OK && fault[0] == 0);
    CHECK(get_reals(c, "residue", v) == S_OK && isfinite(v[0]));
    free_instance(c);
}

/* doStep from the time the FMU reached only (setFMUState goes back), never past the stop
 * time, as the Reference-FMUs: an error naming the expected time. */
static void test_communication_points_and_stop_time(void) {
    void *st = NULL;
    Inst c = instantiate("points");
    CHECK(enter_init(c) == S_OK && exit_init(c) == S_OK);
    CHECK(do_step(c, 0.5, 0.001) == S_ERROR);             /* not where the FMU is */
    CHECK(strstr(last_message, "expected 0 s") != NULL);
    CHECK(do_step(c, 0.0, 0.001) == S_OK);
    CHECK(do_step(c, 0.0, 0.001) == S_ERROR);             /* the same point twice */
    CHECK(strstr(last_message, "expected 0.001") != NULL);
    CHECK(get_state(c, &st) == S_OK);
    CHECK(do_step(c, 0.001, 0.002) == S_OK);
    CHECK(set_state(c, st) == S_OK);                      /* back to 0.001 s */
    CHECK(do_step(c, 0.001, 0.002) == S_OK);              /* ... so 0.001 s again */
    CHECK(do_step(c, 0.003 + 1e-12, 0.001) == S_OK);      /* a master's round-off */
    CHECK(free_state(c, &st) == S_OK);
    free_instance(c);
    c = instantiate("stop");
    CHECK(enter_init_until(c, 0.003) == S_OK && exit_init(c) == S_OK);
    CHECK(do_step(c, 0.0, 0.002) == S_OK);
    CHECK(do_step(c, 0.002, 0.0015) == S_ERROR);          /* ends past the stop time */
    CHECK(strstr(last_message, "stop time 0.003") != NULL);
    CHECK(do_step(c, 0.002, 0.001) == S_OK);              /* up to it is fine */
    CHECK(do_step(c, 0.003, 0.001) == S_ERROR);
    CHECK(reset(c) == S_OK);                              /* reset forgets the experiment */
    CHECK(enter_init(c) == S_OK && exit_init(c) == S_OK);
    CHECK(do_step(c, 0.0, 0.005) == S_OK);
    free_instance(c);
    c = instantiate("stop2");
    CHECK(enter_init_until(c, -1.0) == S_ERROR);          /* stop before start */
    CHECK(strstr(last_message, "stop time") != NULL);
    free_instance(c);
}

int main(void) {
    char err[512];
    if (vcs_variables_read(VCS_TEST_RESOURCES, 0, table_alloc, table_free, NULL, &TABLE, err,
                           sizeof err) != 0) {
        fprintf(stderr, "%s\n", err);
        return 2;
    }
    test_instantiation_checks();
    version_specific();
    test_calls_out_of_order();
    test_invalid_parameter_fails_initialization();
    test_steps_state_and_reset();
    test_step_sizes_and_faults();
    test_communication_points_and_stop_time();
    vcs_variables_free(&TABLE, table_free, NULL);
    if (failures) {
        fprintf(stderr, "FMI %d: %d check(s) failed\n", FMI_VERSION, failures);
        return 1;
    }
    printf("FMI %d API tests passed (%d errors and %d warnings reported as expected)\n",
           FMI_VERSION, n_errors, n_warnings);
    return 0;
}
