/*
 * Unit tests of the C core, meant to run under AddressSanitizer and
 * UndefinedBehaviorSanitizer (tests/test_c_core_sanitizers.py compiles and
 * runs them with -fsanitize=address,undefined).  Exit status 0: all passed.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vcs_core.h"

static int failures = 0;

#define CHECK(cond)                                                              \
    do {                                                                         \
        if (!(cond)) {                                                           \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
            failures++;                                                          \
        }                                                                        \
    } while (0)

/* an allocator that counts its calls */
typedef struct { int allocs, frees; } Counter;

static void *count_alloc(void *env, size_t n, size_t size) {
    ((Counter *)env)->allocs++;
    return calloc(n, size);
}

static void count_free(void *env, void *p) {
    ((Counter *)env)->frees++;
    free(p);
}

/* a reproducible pseudo-random number in [-1, 1) */
static double lcg(unsigned long *s) {
    *s = *s * 6364136223846793005ul + 1442695040888963407ul;
    return (double)((*s >> 11) & 0xfffffffful) / 2147483648.0 - 1.0;
}

/* T samples of n joints: moves, noise, a collision ramp on joint 1 after t_col */
static void make_trace(int T, int n, double dt, int t_col, double *meas, double *model) {
    unsigned long seed = 12345u;
    int k, j;
    for (k = 0; k < T; k++) {
        double t = k * dt;
        for (j = 0; j < n; j++) {
            double m = 2.0 + j + 3.0 * sin(2.0 * 3.141592653589793 * 0.5 * t + j);
            double x = 1.05 * m + 0.1 + 0.01 * lcg(&seed);
            if (t_col >= 0 && k >= t_col && j == 1) x += 80.0 * (k - t_col) * dt;
            model[k * n + j] = m;
            meas[k * n + j] = x;
        }
    }
}

/* an instance for n joints, buffers of cap samples and env_cap envelope bins */
static VcsSensor *new_sensor_env(int n, int cap, int env_cap, Counter *c) {
    VcsCapacities caps;
    VcsSensor *s;
    memset(&caps, 0, sizeof caps);
    caps.n_joints = n;
    caps.max_buffer_len = cap;
    caps.envelope_capacity = env_cap;
    caps.alloc = c ? count_alloc : NULL;
    caps.free = c ? count_free : NULL;
    caps.mem_env = c;
    s = vcs_sensor_new(&caps);
    CHECK(s != NULL);
    return s;
}

/* A sensor without room for the cycle envelope: the envelope off (it is on by default). */
static VcsSensor *new_sensor(int n, int cap, Counter *c) {
    VcsSensor *s = new_sensor_env(n, cap, 0, c);
    CHECK(vcs_param_set_int(s, vcs_param_index("cycle_envelope"), 0, 0) == 0);
    return s;
}

/* a scalar parameter by name */
static void set_real(VcsSensor *s, const char *name, double v) {
    CHECK(vcs_param_set_real(s, vcs_param_index(name), 0, v) == 0);
}

static void set_int(VcsSensor *s, const char *name, int32_t v) {
    CHECK(vcs_param_set_int(s, vcs_param_index(name), 0, v) == 0);
}

/* a per-joint parameter of one joint (0-based) */
static void set_joint(VcsSensor *s, const char *name, int32_t joint, double v) {
    CHECK(vcs_param_set_real(s, vcs_param_index(name), joint, v) == 0);
}

static void test_memory_is_allocated_once(void) {
    enum { T = 3000, N = 6 };
    static double meas[T * N], model[T * N];
    static double residue[T * N];
    static uint8_t col_any[T];
    VcsTraceBuffers out;
    Counter c = {0, 0};
    VcsSensor *s = new_sensor(N, 200, &c);
    VcsParamError e;
    make_trace(T, N, 0.001, 2000, meas, model);
    CHECK(c.allocs == 1);
    CHECK(vcs_sensor_configure(s, &e) == 0);
    memset(&out, 0, sizeof out);
    out.residue = residue;
    out.collision_any = col_any;
    CHECK(vcs_sensor_run(s, T, meas, model, NULL, NULL, 0, &out) == 0);
    CHECK(c.allocs == 1); /* nothing allocated after instantiation */
    {
        int k, first = -1;
        for (k = 0; k < T; k++)
            if (col_any[k] && first < 0) first = k;
        CHECK(first >= 2000 && first < 2200); /* the ramp is detected, not before */
        for (k = 0; k < T * N; k++) CHECK(isfinite(residue[k]));
    }
    vcs_sensor_free(s);
    CHECK(c.frees == 1);
}

static void test_step_equals_batch(void) {
    enum { T = 2500, N = 3 };
    static double meas[T * N], model[T * N], r1[T * N], r2[T * N];
    static uint8_t req[T];
    VcsTraceBuffers out;
    VcsSensor *a = new_sensor(N, 200, NULL), *b = new_sensor(N, 200, NULL);
    int k, j;
    make_trace(T, N, 0.001, 1800, meas, model);
    for (k = 0; k < T; k++) req[k] = k > 100;
    set_real(a, "learning_time_s", 1.0);
    set_real(b, "learning_time_s", 1.0);
    set_real(a, "learning_stable_s", 0.05);
    set_real(b, "learning_stable_s", 0.05);
    CHECK(vcs_sensor_configure(a, NULL) == 0);
    CHECK(vcs_sensor_configure(b, NULL) == 0);
    memset(&out, 0, sizeof out);
    out.residue = r1;
    CHECK(vcs_sensor_run(a, T, meas, model, req, NULL, 0, &out) == 0);
    for (k = 0; k < T; k++) {
        CHECK(vcs_sensor_step(b, meas + k * N, model + k * N, req[k], 1.0) == 0);
        for (j = 0; j < N; j++) r2[k * N + j] = vcs_sensor_output(b, j)->residue;
    }
    CHECK(memcmp(r1, r2, sizeof r1) == 0);
    CHECK(vcs_sensor_adapt_state(a) == vcs_sensor_adapt_state(b));
    CHECK(vcs_sensor_set_sample(a) > 0 && vcs_sensor_set_sample(a) == vcs_sensor_set_sample(b));
    vcs_sensor_free(a);
    vcs_sensor_free(b);
}

static void test_state_round_trip(void) {
    enum { T = 1500, N = 2 };
    static double meas[T * N], model[T * N], ra[T * N], rb[T * N];
    VcsTraceBuffers out;
    VcsSensor *s = new_sensor(N, 50, NULL), *other = new_sensor(N, 50, NULL);
    size_t size, written;
    unsigned char *buf;
    make_trace(T, N, 0.001, -1, meas, model);
    set_int(s, "us_buffer_len", 37);
    CHECK(vcs_sensor_configure(s, NULL) == 0);
    CHECK(vcs_sensor_run(s, 700, meas, model, NULL, NULL, 0, NULL) == 0);
    size = vcs_sensor_state_size(s);
    buf = (unsigned char *)malloc(size);
    CHECK(vcs_sensor_state_get(s, buf, size - 1) == 0); /* too small */
    written = vcs_sensor_state_get(s, buf, size);
    CHECK(written == size);
    memset(&out, 0, sizeof out);
    out.residue = ra;
    CHECK(vcs_sensor_run(s, T - 700, meas + 700 * N, model + 700 * N, NULL, NULL, 0, &out) == 0);
    /* restore into another instance (unconfigured, other parameters) */
    CHECK(vcs_sensor_state_set(other, buf, size) == 0);
    out.residue = rb;
    CHECK(vcs_sensor_run(other, T - 700, meas + 700 * N, model + 700 * N, NULL, NULL, 0, &out) == 0);
    CHECK(memcmp(ra, rb, (size_t)(T - 700) * N * sizeof(double)) == 0);
    /* bad states are refused and change nothing */
    CHECK(vcs_sensor_state_set(other, buf, size - 8) == -1);
    buf[0] ^= 0xff;
    CHECK(vcs_sensor_state_set(other, buf, size) == -1);
    buf[0] ^= 0xff;
    CHECK(vcs_sensor_state_set(other, NULL, size) == -1);
    CHECK(vcs_sensor_state_set(other, buf, 3) == -1);
    {
        VcsSensor *three = new_sensor(3, 50, NULL);
        CHECK(vcs_sensor_state_set(three, buf, size) == -1); /* other n_joints */
        vcs_sensor_free(three);
    }
    {
        VcsSensor *small = new_sensor(N, 10, NULL); /* buffer capacity below 37 */
        CHECK(vcs_sensor_state_set(small, buf, size) == -1);
        vcs_sensor_free(small);
    }
    free(buf);
    vcs_sensor_free(s);
    vcs_sensor_free(other);
}

static void test_input_fault(void) {
    double meas[2] = {1.0, 2.0}, model[2] = {1.0, 2.0};
    VcsSensor *s = new_sensor(2, 200, NULL);
    int k;
    CHECK(vcs_sensor_configure(s, NULL) == 0);
    for (k = 0; k < 100; k++) CHECK(vcs_sensor_step(s, meas, model, 0, 1.0) == 0);
    CHECK(!vcs_sensor_collision_any(s));
    meas[0] = NAN;
    CHECK(vcs_sensor_step(s, meas, model, 0, 1.0) == 0);
    CHECK(vcs_sensor_output(s, 0)->input_fault == 1);
    CHECK(vcs_sensor_output(s, 0)->collision == 1);
    CHECK(vcs_sensor_output(s, 1)->input_fault == 0);
    CHECK(vcs_sensor_collision_any(s) && vcs_sensor_input_fault_any(s));
    meas[0] = 1.0;
    model[1] = INFINITY;
    CHECK(vcs_sensor_step(s, meas, model, 0, 1.0) == 0);
    CHECK(vcs_sensor_output(s, 0)->input_fault == 0 && vcs_sensor_output(s, 1)->input_fault == 1);
    model[1] = 2.0;
    for (k = 0; k < 10; k++) CHECK(vcs_sensor_step(s, meas, model, 0, 1.0) == 0);
    CHECK(!vcs_sensor_collision_any(s) && !vcs_sensor_input_fault_any(s));
    CHECK(isfinite(vcs_sensor_output(s, 0)->residue));
    vcs_sensor_free(s);
}

static void expect_bad(const char *field, int joint, void (*mutate)(VcsSensor *)) {
    VcsSensor *s = new_sensor(3, 200, NULL);
    VcsParamError e;
    double meas[3] = {0, 0, 0};
    memset(&e, 0, sizeof e);
    mutate(s);
    CHECK(vcs_sensor_configure(s, &e) == -1);
    CHECK(e.field != NULL && strcmp(e.field, field) == 0);
    if (e.field != NULL && strcmp(e.field, field) != 0)
        fprintf(stderr, "  expected %s, got %s (%s)\n", field, e.field, e.what);
    CHECK(e.joint == joint);
    CHECK(e.what != NULL && strlen(e.what) > 0);
    CHECK(vcs_sensor_step(s, meas, meas, 0, 1.0) == -1); /* unconfigured: refuses */
    vcs_sensor_free(s);
}

static void m_dt(VcsSensor *s) { set_real(s, "dt", 0.0); }
static void m_nan_dt(VcsSensor *s) { set_real(s, "dt", NAN); }
static void m_cutoff(VcsSensor *s) { set_real(s, "filter_cutoff_hz", 600.0); }
static void m_order(VcsSensor *s) { set_int(s, "filter_order", 9); }
static void m_rate(VcsSensor *s) { set_joint(s, "steady_rate_limit", 2, -1.0); }
static void m_bias0(VcsSensor *s) { set_joint(s, "coll_bias0", 1, 0.0); }
static void m_bias_inf(VcsSensor *s) { set_joint(s, "coll_bias0", 0, INFINITY); }
static void m_bmin(VcsSensor *s) { set_joint(s, "coll_bias_min", 0, -0.1); }
static void m_impulse(VcsSensor *s) { set_real(s, "impulse_k", 2.0); }
static void m_delta(VcsSensor *s) { set_real(s, "delta", 1.5); }
static void m_buf(VcsSensor *s) { set_int(s, "us_buffer_len", 0); }
static void m_cap(VcsSensor *s) { set_int(s, "us_buffer_len", 201); }
static void m_alpha(VcsSensor *s) { set_real(s, "alpha", 0.99); }
static void m_tau(VcsSensor *s) { set_real(s, "tau_a_s", 0.0); }
static void m_cycles(VcsSensor *s) { set_int(s, "learning_cycles", 3); }
static void m_n(VcsSensor *s) { set_int(s, "n_joints", 4); }
static void m_noise_tau(VcsSensor *s) { set_real(s, "noise_tau_s", 0.0001); }
static void m_learn(VcsSensor *s) { set_real(s, "learning_time_s", 1e300); }

static void test_invalid_parameters_are_named(void) {
    expect_bad("dt", 0, m_dt);
    expect_bad("dt", 0, m_nan_dt);
    expect_bad("filter_cutoff_hz", 0, m_cutoff);
    expect_bad("filter_order", 0, m_order);
    expect_bad("steady_rate_limit", 3, m_rate);
    expect_bad("coll_bias0", 2, m_bias0);
    expect_bad("coll_bias0", 1, m_bias_inf);
    expect_bad("coll_bias_min", 1, m_bmin);
    expect_bad("impulse_k", 0, m_impulse);
    expect_bad("delta", 0, m_delta);
    expect_bad("us_buffer_len", 0, m_buf);
    expect_bad("us_buffer_len", 0, m_cap);
    expect_bad("alpha", 0, m_alpha);
    expect_bad("tau_a_s", 0, m_tau);
    expect_bad("cycle_period_s", 0, m_cycles);
    expect_bad("n_joints", 0, m_n);
    expect_bad("noise_tau_s", 0, m_noise_tau);
    expect_bad("learning_time_s", 0, m_learn);
}

static void test_null_and_bad_arguments(void) {
    double sos[VCS_MAX_SECTIONS][5];
    double x[2] = {0, 0};
    VcsSensor *s;
    {
        VcsCapacities caps;
        memset(&caps, 0, sizeof caps);
        caps.n_joints = 0;
        caps.max_buffer_len = 10;
        CHECK(vcs_sensor_new(&caps) == NULL && vcs_sensor_memory_size(&caps) == 0);
        caps.n_joints = 2;
        caps.max_buffer_len = 0;
        CHECK(vcs_sensor_new(&caps) == NULL && vcs_sensor_memory_size(&caps) == 0);
        caps.max_buffer_len = 10;
        caps.envelope_capacity = -1;
        CHECK(vcs_sensor_new(&caps) == NULL && vcs_sensor_memory_size(&caps) == 0);
        CHECK(vcs_sensor_new(NULL) == NULL && vcs_sensor_memory_size(NULL) == 0);
    }
    CHECK(vcs_sensor_step(NULL, x, x, 0, 1.0) == -1);
    CHECK(vcs_sensor_run(NULL, 1, x, x, NULL, NULL, 0, NULL) == -1);
    CHECK(vcs_sensor_configure(NULL, NULL) == -1);
    CHECK(vcs_sensor_state_size(NULL) == 0);
    CHECK(vcs_sensor_output(NULL, 0) == NULL);
    vcs_sensor_free(NULL);
    vcs_sensor_reset(NULL);
    s = new_sensor(2, 10, NULL);
    set_int(s, "us_buffer_len", 10);
    CHECK(vcs_sensor_configure(s, NULL) == 0);
    CHECK(vcs_sensor_step(s, NULL, x, 0, 1.0) == -1);
    CHECK(vcs_sensor_run(s, -1, x, x, NULL, NULL, 0, NULL) == -1);
    CHECK(vcs_sensor_output(s, 2) == NULL);
    CHECK(vcs_sensor_output(s, -1) == NULL);
    CHECK(vcs_param_set_real(s, vcs_param_index("coll_bias0"), 5, 1.0) == -1);
    CHECK(vcs_param_set_real(s, 999, 0, 1.0) == -1);
    CHECK(vcs_param_set_real(s, vcs_param_index("coll_bias0"), 2, 1.0) == -1);
    {
        /* the type must fit, and a value set is the value got */
        double d = 0.0;
        int32_t v = 0;
        int ia = vcs_param_index("alpha"), ib = vcs_param_index("us_buffer_len");
        CHECK(vcs_param_set_int(s, ia, 0, 2) == -1 && vcs_param_set_real(s, ib, 0, 2.0) == -1);
        CHECK(vcs_param_get_int(s, ia, 0, &v) == -1 && vcs_param_get_real(s, ib, 0, &d) == -1);
        CHECK(vcs_param_get_real(s, ia, 0, NULL) == -1 && vcs_param_get_real(NULL, ia, 0, &d) == -1);
        CHECK(vcs_param_get_real(s, ia, 0, &d) == 0 && d == 1.1);
        CHECK(vcs_param_get_int(s, ib, 0, &v) == 0 && v == 10);
        CHECK(vcs_param_info(ia)->default_value == 1.1 && vcs_param_info(-1) == NULL);
        CHECK(vcs_param_info(ib)->default_value == 200.0);
    }
    CHECK(vcs_param_index("nope") == -1 && vcs_param_index(NULL) == -1);
    CHECK(vcs_param_count() == 43);
    CHECK(vcs_design_lowpass(0, 10.0, 0.001, sos) == -1);
    CHECK(vcs_design_lowpass(9, 10.0, 0.001, sos) == -1);
    CHECK(vcs_design_lowpass(2, 500.0, 0.001, sos) == -1);
    CHECK(vcs_design_lowpass(2, NAN, 0.001, sos) == -1);
    CHECK(vcs_design_lowpass(2, 10.0, 0.001, NULL) == -1);
    {
        int order;
        for (order = 1; order <= 8; order++) {
            int ns = vcs_design_lowpass(order, 499.9, 0.001, sos), i, k;
            CHECK(ns == (order + 1) / 2);
            for (i = 0; i < ns; i++)
                for (k = 0; k < 5; k++) CHECK(isfinite(sos[i][k]));
            ns = vcs_design_lowpass(order, 0.01, 0.001, sos);
            CHECK(ns == (order + 1) / 2);
        }
    }
    vcs_sensor_free(s);
}

/* A cyclic program: per joint a smooth move out and back with dwells, then a
 * wait of 0 to 0.1 s (pseudo-random) between cycles; measured = 1.05 model +
 * offset + noise. */
static int make_program(int T, int n, double *meas, double *model) {
    unsigned long seed = 777u;
    int k = 0, j, cycles = 0;
    const int move = 300, dwell = 150;
    while (k < T) {
        int wait = (int)(50.0 * (lcg(&seed) + 1.0)), c;
        int len = 2 * (move + dwell) + wait;
        for (c = 0; c < len && k < T; c++, k++) {
            double x;
            if (c < move)
                x = 0.5 * (1.0 - cos(3.141592653589793 * c / move));
            else if (c < move + dwell)
                x = 1.0;
            else if (c < 2 * move + dwell)
                x = 0.5 * (1.0 + cos(3.141592653589793 * (c - move - dwell) / move));
            else
                x = 0.0;
            for (j = 0; j < n; j++) {
                double m = 1.0 + j + (2.0 + j) * x;
                model[k * n + j] = m;
                meas[k * n + j] = 1.05 * m + 0.1 + 0.01 * lcg(&seed);
            }
        }
        cycles++;
    }
    return cycles;
}

static void test_envelope_allocates_once_and_round_trips(void) {
    enum { T = 9000, N = 3, H = 6000 };
    static double meas[T * N], model[T * N], r1[T * N], r2[T * N];
    static uint8_t req[T], env1[T * N], env2[T * N];
    VcsTraceBuffers out;
    Counter c = {0, 0};
    VcsSensor *a = new_sensor_env(N, 200, 512, &c);
    VcsSensor *b = new_sensor_env(N, 200, 512, NULL);
    VcsSensor *small = new_sensor_env(N, 200, 0, NULL);
    VcsSensor *both[2];
    VcsParamError e;
    size_t size;
    void *blob;
    int k, i;
    CHECK(a != NULL && b != NULL && small != NULL);
    CHECK(c.allocs == 1);
    CHECK(make_program(T, N, meas, model) > 5);
    for (k = 0; k < T; k++) req[k] = k > 100;
    both[0] = a;
    both[1] = b;
    for (i = 0; i < 2; i++) {
        set_int(both[i], "cycle_envelope", 1);
        set_int(both[i], "envelope_bins", 512);
        set_real(both[i], "learning_time_s", 3.5);
        CHECK(vcs_sensor_configure(both[i], &e) == 0);
    }
    /* more bins than the capacity: refused, naming envelope_bins */
    set_int(small, "cycle_envelope", 1);
    CHECK(vcs_sensor_configure(small, &e) == -1 && strcmp(e.field, "envelope_bins") == 0);
    set_int(small, "cycle_envelope", 0);
    CHECK(vcs_sensor_configure(small, &e) == 0);
    memset(&out, 0, sizeof out);
    out.residue = r1;
    out.envelope_collision = env1;
    CHECK(vcs_sensor_run(a, H, meas, model, req, NULL, 0, &out) == 0);
    CHECK(vcs_sensor_envelope_mode(a) == VCS_ENV_ARMED);
    CHECK(c.allocs == 1); /* learning and folding allocate nothing */
    /* roll b onto a's state, then both continue identically */
    size = vcs_sensor_state_size(a);
    blob = malloc(size);
    CHECK(blob != NULL && vcs_sensor_state_get(a, blob, size) == size);
    CHECK(vcs_sensor_state_set(b, blob, size) == 0);
    CHECK(vcs_sensor_state_set(small, blob, size) == -1); /* no room for the envelope */
    CHECK(vcs_sensor_state_set(b, blob, size - 1) == -1);
    out.residue = r1 + H * N;
    out.envelope_collision = env1 + H * N;
    CHECK(vcs_sensor_run(a, T - H, meas + H * N, model + H * N, req + H, NULL, 0, &out) == 0);
    out.residue = r2 + H * N;
    out.envelope_collision = env2 + H * N;
    CHECK(vcs_sensor_run(b, T - H, meas + H * N, model + H * N, req + H, NULL, 0, &out) == 0);
    CHECK(memcmp(r1 + H * N, r2 + H * N, sizeof(double) * (T - H) * N) == 0);
    CHECK(memcmp(env1 + H * N, env2 + H * N, (size_t)(T - H) * N) == 0);
    CHECK(vcs_sensor_envelope_mode(a) == VCS_ENV_ARMED && vcs_sensor_envelope_standby(a) == 0);
    for (k = 0; k < T * N; k++) CHECK(env1[k] == 0); /* no alarm on the clean program */
    CHECK(c.allocs == 1);
    free(blob);
    vcs_sensor_free(a);
    vcs_sensor_free(b);
    vcs_sensor_free(small);
    CHECK(c.frees == 1);
}

static int events = 0, warnings = 0;

static void count_log(void *env, VcsLogLevel level, const char *msg) {
    (void)env;
    CHECK(msg != NULL && strlen(msg) > 0);
    if (level == VCS_LOG_EVENT) events++;
    if (level == VCS_LOG_WARNING) warnings++;
}

static void test_log_messages(void) {
    enum { T = 3000, N = 2 };
    static double meas[T * N], model[T * N];
    static uint8_t req[T];
    VcsSensor *s = new_sensor(N, 200, NULL);
    int k;
    make_trace(T, N, 0.001, 2500, meas, model);
    for (k = 0; k < T; k++) req[k] = k >= 10;
    meas[50 * N] = NAN;
    meas[51 * N] = NAN;
    vcs_sensor_set_logger(s, count_log, NULL);
    set_real(s, "learning_time_s", 1.0);
    CHECK(vcs_sensor_configure(s, NULL) == 0);
    CHECK(vcs_sensor_run(s, T, meas, model, req, NULL, 0, NULL) == 0);
    CHECK(warnings == 1);  /* one warning per fault onset, not per sample */
    CHECK(events >= 4);    /* init, learning, adapt, idle, collision */
    vcs_sensor_free(s);
}

int main(void) {
    test_envelope_allocates_once_and_round_trips();
    test_memory_is_allocated_once();
    test_step_equals_batch();
    test_state_round_trip();
    test_input_fault();
    test_invalid_parameters_are_named();
    test_null_and_bad_arguments();
    test_log_messages();
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("all C core tests passed\n");
    return 0;
}
