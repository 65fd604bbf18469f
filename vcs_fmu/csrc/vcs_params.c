/*
 * The parameters of the C core: one table of every SensorParams field (name,
 * type, per joint or not, default), access to an instance's values by table
 * index, and the validation of SensorParams._validate, rule after rule.
 * tests/test_c_core.py checks the table against vcs_fmu.params.SensorParams
 * (fields, order, types, per-joint fields, defaults).
 */
#include "vcs_internal.h"

#include <string.h>

/* A table row: what vcs_param_info shows, and where the value lives. */
typedef struct {
    VcsParamInfo info;
    size_t offset; /* offsetof into VcsJointParams (per joint) or VcsParams */
} ParamEntry;

#define P_SCALAR(name, type, def) {{#name, type, 0, def}, offsetof(VcsParams, name)}
#define P_JOINT(name, def) {{#name, VCS_PARAM_REAL, 1, def}, offsetof(VcsJointParams, name)}

/* Every field of SensorParams, in its order, with its default (the reasons
 * for each are in the docstring of SensorParams). */
static const ParamEntry PARAM_TABLE[] = {
    P_SCALAR(n_joints, VCS_PARAM_INT, 6),
    P_SCALAR(dt, VCS_PARAM_REAL, 0.001),
    P_SCALAR(filter_cutoff_hz, VCS_PARAM_REAL, 15.0),
    P_SCALAR(filter_order, VCS_PARAM_INT, 2),
    P_JOINT(steady_rate_limit, 1.0),
    P_JOINT(steady_accel_limit, 50.0),
    P_SCALAR(noise_tau_s, VCS_PARAM_REAL, 0.5),
    P_SCALAR(noise_k, VCS_PARAM_REAL, 3.0),
    P_SCALAR(impulse_k, VCS_PARAM_REAL, 12.0),
    P_JOINT(noise_floor, 0.05),
    P_SCALAR(steady_entry_ratio, VCS_PARAM_REAL, 0.5),
    P_SCALAR(unsafe_min_dwell_s, VCS_PARAM_REAL, 0.02),
    P_SCALAR(unsafe_model_ratio, VCS_PARAM_REAL, 0.05),
    P_SCALAR(ts_steady_s, VCS_PARAM_REAL, 0.2),
    P_SCALAR(delta, VCS_PARAM_REAL, 0.5),
    P_SCALAR(us_buffer_len, VCS_PARAM_INT, 200),
    P_SCALAR(alpha, VCS_PARAM_REAL, 1.1),
    P_JOINT(coll_bias0, 1.0),
    P_JOINT(coll_bias_min, 0.05),
    P_SCALAR(noise_bias_k, VCS_PARAM_REAL, 8.0),
    P_SCALAR(tau_a_s, VCS_PARAM_REAL, 300.0),
    P_SCALAR(learning_time_s, VCS_PARAM_REAL, 10.0),
    P_SCALAR(learning_cycles, VCS_PARAM_INT, 0),
    P_SCALAR(cycle_period_s, VCS_PARAM_REAL, 0.0),
    P_SCALAR(learning_growth_tol, VCS_PARAM_REAL, 0.05),
    P_SCALAR(learning_stable_s, VCS_PARAM_REAL, 0.0),
    P_SCALAR(learning_max_s, VCS_PARAM_REAL, 0.0),
    P_SCALAR(recurrence_cycles, VCS_PARAM_INT, 3),
    P_SCALAR(recurrence_match, VCS_PARAM_REAL, 0.1),
    P_SCALAR(startup_hold_s, VCS_PARAM_REAL, 0.3),
    P_SCALAR(steady_rebase_s, VCS_PARAM_REAL, 1.0),
    P_SCALAR(stat_start_samples, VCS_PARAM_INT, 50),
    P_SCALAR(cycle_envelope, VCS_PARAM_BOOL, 1),
    P_SCALAR(envelope_bin_s, VCS_PARAM_REAL, 0.01),
    P_SCALAR(envelope_bins, VCS_PARAM_INT, 8192),
    P_SCALAR(envelope_quiet_s, VCS_PARAM_REAL, 0.05),
    P_JOINT(envelope_match_tol, 0.05),
    P_SCALAR(envelope_margin, VCS_PARAM_REAL, 0.2),
    P_SCALAR(envelope_tau_s, VCS_PARAM_REAL, 0.2),
    P_SCALAR(blind_check_s, VCS_PARAM_REAL, 1.0),
    P_SCALAR(blind_scale_limit, VCS_PARAM_REAL, 3.0),
    P_SCALAR(blind_floor_a, VCS_PARAM_REAL, 0.1),
    P_SCALAR(blind_sensitivity_limit, VCS_PARAM_REAL, 10.0),
};

#define N_PARAMS ((int)(sizeof(PARAM_TABLE) / sizeof(PARAM_TABLE[0])))

int vcs_param_count(void) { return N_PARAMS; }

const VcsParamInfo *vcs_param_info(int index) {
    if (index < 0 || index >= N_PARAMS) return NULL;
    return &PARAM_TABLE[index].info;
}

int vcs_param_index(const char *name) {
    int i;
    if (name == NULL) return -1;
    for (i = 0; i < N_PARAMS; i++) {
        if (strcmp(PARAM_TABLE[i].info.name, name) == 0) return i;
    }
    return -1;
}

/* Where parameter `index` lives in p / jp for `joint`; NULL for a bad index or joint. */
static char *param_slot(VcsParams *p, VcsJointParams *jp, int32_t n_joints, int index,
                        int32_t joint) {
    const ParamEntry *e;
    if (index < 0 || index >= N_PARAMS) return NULL;
    e = &PARAM_TABLE[index];
    if (e->info.per_joint) {
        if (joint < 0 || joint >= n_joints) return NULL;
        return (char *)&jp[joint] + e->offset;
    }
    return (char *)p + e->offset;
}

static char *sensor_slot(const VcsSensor *s, int index, int32_t joint, int want_real) {
    if (s == NULL || index < 0 || index >= N_PARAMS) return NULL;
    if ((PARAM_TABLE[index].info.type == VCS_PARAM_REAL) != want_real) return NULL;
    return param_slot((VcsParams *)&s->params, s->jparams, s->n_joints, index, joint);
}

int vcs_param_set_real(VcsSensor *s, int index, int32_t joint, double value) {
    char *slot = sensor_slot(s, index, joint, 1);
    if (slot == NULL) return -1;
    memcpy(slot, &value, sizeof value);
    return 0;
}

int vcs_param_set_int(VcsSensor *s, int index, int32_t joint, int32_t value) {
    char *slot = sensor_slot(s, index, joint, 0);
    if (slot == NULL) return -1;
    memcpy(slot, &value, sizeof value);
    return 0;
}

int vcs_param_get_real(const VcsSensor *s, int index, int32_t joint, double *value) {
    const char *slot = sensor_slot(s, index, joint, 1);
    if (slot == NULL || value == NULL) return -1;
    memcpy(value, slot, sizeof *value);
    return 0;
}

int vcs_param_get_int(const VcsSensor *s, int index, int32_t joint, int32_t *value) {
    const char *slot = sensor_slot(s, index, joint, 0);
    if (slot == NULL || value == NULL) return -1;
    memcpy(value, slot, sizeof *value);
    return 0;
}

void vcs_params_default(VcsParams *p, VcsJointParams *jp, int32_t n_joints) {
    int i;
    int32_t j;
    for (i = 0; i < N_PARAMS; i++) {
        const ParamEntry *e = &PARAM_TABLE[i];
        if (e->info.per_joint) {
            if (jp == NULL) continue;
            for (j = 0; j < n_joints; j++)
                memcpy((char *)&jp[j] + e->offset, &e->info.default_value, sizeof(double));
        } else if (p != NULL) {
            if (e->info.type == VCS_PARAM_REAL) {
                memcpy((char *)p + e->offset, &e->info.default_value, sizeof(double));
            } else {
                int32_t v = (int32_t)e->info.default_value;
                memcpy((char *)p + e->offset, &v, sizeof v);
            }
        }
    }
    if (p != NULL) p->n_joints = n_joints;
}

void vcs_sensor_restore_defaults(VcsSensor *s) {
    if (s == NULL) return;
    vcs_params_default(&s->params, s->jparams, s->n_joints);
    s->configured = 0;
}

static int fail(VcsParamError *e, const char *field, int joint, const char *what) {
    if (e != NULL) {
        e->field = field;
        e->joint = joint;
        e->what = what;
    }
    return -1;
}

int vcs_param_fail(VcsParamError *e, const char *field, int joint, const char *what) {
    return fail(e, field, joint, what);
}

/* isfinite() for every real parameter: SensorParams rejects NaN and Inf. */
static int is_finite_real(double x) { return isfinite(x) ? 1 : 0; }

double vcs_learning_duration_s(const VcsParams *p) {
    if (p->learning_cycles > 0) return (double)p->learning_cycles * p->cycle_period_s;
    return p->learning_time_s;
}

/* Window of the Set service's reliability test (SensorParams.learning_stable_samples). */
double vcs_stable_window_s(const VcsParams *p) {
    if (p->learning_stable_s > 0) return p->learning_stable_s;
    return p->cycle_period_s > 0 ? p->cycle_period_s : p->learning_time_s;
}

double vcs_learning_max_s(const VcsParams *p) {
    if (p->learning_max_s > 0) return p->learning_max_s;
    return 3.0 * vcs_learning_duration_s(p);
}

#define VCS_MAX_SAMPLES 4.0e18 /* counts are int64 */

int vcs_params_check(const VcsParams *p, const VcsJointParams *jp, int32_t capacity,
                     VcsParamError *e) {
    int i, j, n;
    double nyquist;
    if (p == NULL || jp == NULL) return fail(e, "params", 0, "is a null pointer");
    n = p->n_joints;
    if (n < 1) return fail(e, "n_joints", 0, "must be a positive integer");
    /* every real must be finite, as SensorParams.__post_init__ demands */
    for (i = 0; i < N_PARAMS; i++) {
        const ParamEntry *info = &PARAM_TABLE[i];
        if (info->info.type != VCS_PARAM_REAL) continue;
        if (info->info.per_joint) {
            for (j = 0; j < n; j++) {
                double v = *(const double *)((const char *)&jp[j] + info->offset);
                if (!is_finite_real(v)) return fail(e, info->info.name, j + 1, "must be finite");
            }
        } else {
            double v = *(const double *)((const char *)p + info->offset);
            if (!is_finite_real(v)) return fail(e, info->info.name, 0, "must be finite");
        }
    }
    /* SensorParams._validate, rule after rule, in its order */
    if (!(p->dt > 0)) return fail(e, "dt", 0, "must be positive (s)");
    nyquist = 0.5 / p->dt;
    if (!(0 < p->filter_cutoff_hz && p->filter_cutoff_hz < nyquist))
        return fail(e, "filter_cutoff_hz", 0, "must be below the Nyquist frequency 1/(2 dt)"
                    " and positive (Hz)");
    if (!(1 <= p->filter_order && p->filter_order <= 8))
        return fail(e, "filter_order", 0, "must be 1 to 8");
    for (j = 0; j < n; j++)
        if (!(jp[j].steady_rate_limit > 0))
            return fail(e, "steady_rate_limit", j + 1, "must be positive on every joint");
    for (j = 0; j < n; j++)
        if (!(jp[j].steady_accel_limit > 0))
            return fail(e, "steady_accel_limit", j + 1, "must be positive on every joint");
    for (j = 0; j < n; j++)
        if (!(jp[j].noise_floor > 0))
            return fail(e, "noise_floor", j + 1, "must be positive on every joint");
    for (j = 0; j < n; j++)
        if (!(jp[j].coll_bias0 > 0))
            return fail(e, "coll_bias0", j + 1, "must be positive on every joint");
    for (j = 0; j < n; j++)
        if (!(jp[j].coll_bias_min >= 0)) return fail(e, "coll_bias_min", j + 1, "must be >= 0");
    if (!(p->noise_tau_s >= p->dt)) return fail(e, "noise_tau_s", 0, "must be at least dt");
    if (!(p->noise_k > 0)) return fail(e, "noise_k", 0, "must be positive");
    if (!(p->impulse_k > p->noise_k)) return fail(e, "impulse_k", 0, "must be above noise_k");
    if (!(p->ts_steady_s >= p->dt)) return fail(e, "ts_steady_s", 0, "must be at least dt");
    if (!(0.0 <= p->delta && p->delta <= 1.0)) return fail(e, "delta", 0, "must be in [0, 1]");
    if (!(1 <= p->us_buffer_len && p->us_buffer_len <= 1000000))
        return fail(e, "us_buffer_len", 0, "must be 1 to 1e6 samples");
    if (p->us_buffer_len > capacity)
        return fail(e, "us_buffer_len", 0, "exceeds the buffer capacity this instance was"
                    " created with");
    if (!(p->alpha >= 1.0))
        return fail(e, "alpha", 0, "must be at least 1 (eq. 17; 1: the basic sensor)");
    if (!(p->tau_a_s > 0)) return fail(e, "tau_a_s", 0, "must be positive (s)");
    if (!(p->learning_time_s >= 0)) return fail(e, "learning_time_s", 0, "must be >= 0 (s)");
    if (!(p->learning_cycles >= 0)) return fail(e, "learning_cycles", 0, "must be >= 0");
    if (!(p->cycle_period_s >= 0)) return fail(e, "cycle_period_s", 0, "must be >= 0 (s)");
    if (p->learning_cycles > 0 && !(p->cycle_period_s > 0))
        return fail(e, "cycle_period_s", 0, "must be positive when learning_cycles is set");
    if (!(p->steady_entry_ratio > 0 && p->steady_entry_ratio <= 1.0))
        return fail(e, "steady_entry_ratio", 0, "must be in (0, 1]");
    if (!(p->unsafe_min_dwell_s >= 0))
        return fail(e, "unsafe_min_dwell_s", 0, "must be >= 0 (s)");
    if (!(p->unsafe_model_ratio >= 0 && p->unsafe_model_ratio <= 10))
        return fail(e, "unsafe_model_ratio", 0, "must be 0 to 10");
    if (!(p->learning_growth_tol >= 0))
        return fail(e, "learning_growth_tol", 0, "must be >= 0");
    if (!(p->noise_bias_k >= 0)) return fail(e, "noise_bias_k", 0, "must be >= 0");
    if (!(p->learning_stable_s >= 0)) return fail(e, "learning_stable_s", 0, "must be >= 0 (s)");
    if (!(p->learning_max_s >= 0)) return fail(e, "learning_max_s", 0, "must be >= 0 (s)");
    if (!(1 <= p->recurrence_cycles && p->recurrence_cycles <= 1000000))
        return fail(e, "recurrence_cycles", 0, "must be 1 to 1e6");
    if (!(p->recurrence_match > 0)) return fail(e, "recurrence_match", 0, "must be positive");
    if (!(p->startup_hold_s >= 0)) return fail(e, "startup_hold_s", 0, "must be >= 0 (s)");
    if (!(p->steady_rebase_s >= 0))
        return fail(e, "steady_rebase_s", 0, "must be >= 0 (s; 0: off)");
    if (!(1 <= p->stat_start_samples && p->stat_start_samples <= 1000000))
        return fail(e, "stat_start_samples", 0, "must be 1 to 1e6 samples");
    /* the cycle envelope (checked also when off, as SensorParams) */
    if (!(p->cycle_envelope == 0 || p->cycle_envelope == 1))
        return fail(e, "cycle_envelope", 0, "must be true or false");
    if (!(p->envelope_bin_s >= p->dt))
        return fail(e, "envelope_bin_s", 0, "must be at least dt (a bin holds one sample or more)");
    if (!(1 <= p->envelope_bins && p->envelope_bins <= 1000000))
        return fail(e, "envelope_bins", 0,
                    "must be 1 to 1e6 bins (memory: 32 bytes per bin and joint)");
    if (!(p->envelope_quiet_s >= p->dt))
        return fail(e, "envelope_quiet_s", 0,
                    "must be at least dt (a move starts after one steady sample or more)");
    for (j = 0; j < n; j++)
        if (!(jp[j].envelope_match_tol > 0))
            return fail(e, "envelope_match_tol", j + 1,
                        "must be positive on every joint (I_DM repeats only to rounding)");
    if (!(p->envelope_margin > 0))
        return fail(e, "envelope_margin", 0,
                    "must be positive (the learned band alone flags every new noise peak)");
    if (!(p->envelope_tau_s >= p->dt))
        return fail(e, "envelope_tau_s", 0, "must be at least dt (s; the step of a visit,"
                    " bin_s / tau, is capped at 1)");
    if (!(p->blind_check_s >= p->dt))
        return fail(e, "blind_check_s", 0, "must be at least dt (s)");
    if (!(p->blind_scale_limit > 1))
        return fail(e, "blind_scale_limit", 0,
                    "must be above 1 (currents of one scale have a ratio of 1)");
    if (!(p->blind_floor_a > 0)) return fail(e, "blind_floor_a", 0, "must be positive (A)");
    if (!(p->blind_sensitivity_limit > 0))
        return fail(e, "blind_sensitivity_limit", 0, "must be positive");
    /* limits of the C implementation (Python integers are unbounded) */
    if (!(vcs_learning_duration_s(p) / p->dt < VCS_MAX_SAMPLES))
        return fail(e, p->learning_cycles > 0 ? "cycle_period_s" : "learning_time_s", 0,
                    "gives more than 4e18 learning samples");
    if (!(p->ts_steady_s / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "ts_steady_s", 0, "gives more than 4e18 samples");
    if (!(p->unsafe_min_dwell_s / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "unsafe_min_dwell_s", 0, "gives more than 4e18 samples");
    if (!(vcs_stable_window_s(p) / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "learning_stable_s", 0, "gives more than 4e18 samples");
    if (!(vcs_learning_max_s(p) / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "learning_max_s", 0, "gives more than 4e18 samples");
    if (!(p->startup_hold_s / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "startup_hold_s", 0, "gives more than 4e18 samples");
    if (!(p->envelope_bin_s / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "envelope_bin_s", 0, "gives more than 4e18 samples");
    if (!(p->envelope_quiet_s / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "envelope_quiet_s", 0, "gives more than 4e18 samples");
    if (!(p->blind_check_s / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "blind_check_s", 0, "gives more than 4e18 samples");
    return 0;
}

