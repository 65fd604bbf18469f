/*
 * The life cycle of an instance: its one allocation (vcs_sensor_new), its
 * configuration from the parameters (vcs_sensor_configure: the filter and the
 * durations in samples) and its reset to the state before the first sample.
 */
#include "vcs_internal.h"

#include <stdlib.h>
#include <string.h>

static void *default_alloc(void *env, size_t count, size_t size) {
    (void)env;
    return calloc(count, size);
}

static void default_free(void *env, void *ptr) {
    (void)env;
    free(ptr);
}

static size_t align8(size_t n) { return (n + 7u) & ~(size_t)7u; }

static int capacities_fit(const VcsCapacities *c) {
    return c != NULL && c->n_joints >= 1 && c->n_joints <= 100000 && c->max_buffer_len >= 1 &&
           c->max_buffer_len <= 1000000 && c->envelope_capacity >= 0 &&
           c->envelope_capacity <= 1000000;
}

size_t vcs_sensor_memory_size(const VcsCapacities *caps) {
    size_t n, c, ec, ac;
    if (!capacities_fit(caps)) return 0;
    n = (size_t)caps->n_joints;
    c = (size_t)caps->max_buffer_len;
    ec = (size_t)caps->envelope_capacity;
    ac = ec > 0 ? VCS_ACK_VISITS : 0;
    return align8(sizeof(VcsSensor)) + align8(n * sizeof(VcsJointParams)) +
           align8(n * sizeof(VcsJoint)) + align8(n * sizeof(VcsJointScratch)) +
           2 * n * c * sizeof(double) +
           /* the cycle envelope: yp, dp, vlo, vhi, off, wlo, whi; rlo, rhi, lo, hi;
            * ack_lo, ack_hi; seg_first, seg_nb, rep; ack_bin */
           7 * n * sizeof(double) + 4 * ec * n * sizeof(double) + 2 * ac * n * sizeof(double) +
           align8((3 * ec + ac) * sizeof(int32_t));
}

VcsSensor *vcs_sensor_new(const VcsCapacities *caps) {
    size_t size;
    char *mem;
    VcsSensor *s;
    VcsAllocFn alloc;
    VcsFreeFn free_fn;
    int32_t n_joints, capacity, env_capacity;
    if (!capacities_fit(caps)) return NULL;
    n_joints = caps->n_joints;
    capacity = caps->max_buffer_len;
    env_capacity = caps->envelope_capacity;
    alloc = caps->alloc;
    free_fn = caps->free;
    if (alloc == NULL || free_fn == NULL) {
        alloc = default_alloc;
        free_fn = default_free;
    }
    size = vcs_sensor_memory_size(caps);
    mem = (char *)alloc(caps->mem_env, 1, size);
    if (mem == NULL) return NULL;
    memset(mem, 0, size);
    s = (VcsSensor *)mem;
    mem += align8(sizeof(VcsSensor));
    s->jparams = (VcsJointParams *)mem;
    mem += align8((size_t)n_joints * sizeof(VcsJointParams));
    s->joints = (VcsJoint *)mem;
    mem += align8((size_t)n_joints * sizeof(VcsJoint));
    s->scratch = (VcsJointScratch *)mem;
    mem += align8((size_t)n_joints * sizeof(VcsJointScratch));
    s->buf_err = (double *)mem;
    s->buf_dev = s->buf_err + (size_t)n_joints * (size_t)capacity;
    s->env_yp = s->buf_dev + (size_t)n_joints * (size_t)capacity;
    s->env_dp = s->env_yp + n_joints;
    s->env_vlo = s->env_dp + n_joints;
    s->env_vhi = s->env_vlo + n_joints;
    s->env_off = s->env_vhi + n_joints;
    s->env_wlo = s->env_off + n_joints;
    s->env_whi = s->env_wlo + n_joints;
    s->env_rlo = s->env_whi + n_joints;
    s->env_rhi = s->env_rlo + (size_t)env_capacity * (size_t)n_joints;
    s->env_lo = s->env_rhi + (size_t)env_capacity * (size_t)n_joints;
    s->env_hi = s->env_lo + (size_t)env_capacity * (size_t)n_joints;
    s->ack_capacity = env_capacity > 0 ? VCS_ACK_VISITS : 0;
    s->env_ack_lo = s->env_hi + (size_t)env_capacity * (size_t)n_joints;
    s->env_ack_hi = s->env_ack_lo + (size_t)s->ack_capacity * (size_t)n_joints;
    s->env_seg_first = (int32_t *)(s->env_ack_hi + (size_t)s->ack_capacity * (size_t)n_joints);
    s->env_seg_nb = s->env_seg_first + env_capacity;
    s->env_rep = s->env_seg_nb + env_capacity;
    s->env_ack_bin = s->env_rep + env_capacity;
    s->envelope_capacity = env_capacity;
    s->alloc = alloc;
    s->free = free_fn;
    s->mem_env = caps->mem_env;
    s->n_joints = n_joints;
    s->buffer_capacity = capacity;
    vcs_params_default(&s->params, s->jparams, n_joints);
    s->configured = 0;
    s->set_sample = -1;
    s->learn_end_sample = -1;
    return s;
}

void vcs_sensor_free(VcsSensor *s) {
    if (s == NULL) return;
    s->free(s->mem_env, s);
}

void vcs_sensor_set_logger(VcsSensor *s, VcsLogFn log, void *log_env) {
    if (s == NULL) return;
    s->log = log;
    s->log_env = log_env;
}

int vcs_sensor_configure(VcsSensor *s, VcsParamError *e) {
    VcsParamError local;
    double sos[VCS_MAX_SECTIONS][5];
    int ns;
    if (e == NULL) e = &local;
    if (s == NULL) return vcs_param_fail(e, "sensor", 0, "is a null pointer");
    s->configured = 0;
    if (s->params.n_joints != s->n_joints)
        return vcs_param_fail(e, "n_joints", 0,
                              "differs from the number of joints of this instance");
    if (vcs_params_check(&s->params, s->jparams, s->buffer_capacity, e) != 0) return -1;
    if (s->params.cycle_envelope && s->params.envelope_bins > s->envelope_capacity)
        return vcs_param_fail(e, "envelope_bins", 0, "exceeds the envelope capacity this"
                              " instance was created with");
    memset(sos, 0, sizeof(sos));
    ns = vcs_design_lowpass(s->params.filter_order, s->params.filter_cutoff_hz, s->params.dt,
                            sos);
    if (ns < 1) return vcs_param_fail(e, "filter_cutoff_hz", 0, "gives no valid low-pass filter");
    s->n_sections = ns;
    memcpy(s->sos, sos, sizeof(sos));
    {
        /* SensorParams.ts_steady_samples and .learning_samples: int(round(duration / dt))
         * with round half to even as Python's round (nearbyint in the default rounding
         * mode) */
        double ts = nearbyint(s->params.ts_steady_s / s->params.dt);
        double ls = nearbyint(vcs_learning_duration_s(&s->params) / s->params.dt);
        double eb = nearbyint(s->params.envelope_bin_s / s->params.dt);
        double eq = nearbyint(s->params.envelope_quiet_s / s->params.dt);
        double dw = nearbyint(s->params.unsafe_min_dwell_s / s->params.dt);
        double sw = nearbyint(vcs_stable_window_s(&s->params) / s->params.dt);
        double lm = nearbyint(vcs_learning_max_s(&s->params) / s->params.dt);
        double sh = nearbyint(s->params.startup_hold_s / s->params.dt);
        double rb = nearbyint(s->params.steady_rebase_s / s->params.dt);
        double bc = nearbyint(s->params.blind_check_s / s->params.dt);
        s->ts_steady_samples = ts < 1.0 ? 1 : (int64_t)ts;
        s->learning_samples = (int64_t)ls;
        s->envelope_bin_samples = eb < 1.0 ? 1 : (int64_t)eb;
        s->envelope_quiet_samples = eq < 1.0 ? 1 : (int64_t)eq;
        s->unsafe_dwell_samples = (int64_t)dw;
        s->learning_stable_samples = sw < 1.0 ? 1 : (int64_t)sw;
        s->learning_max_samples = (int64_t)lm < s->learning_samples ? s->learning_samples
                                                                     : (int64_t)lm;
        s->startup_hold_samples = (int64_t)sh;
        /* 0: no rebase (SensorParams.steady_rebase_samples) */
        s->steady_rebase_samples = s->params.steady_rebase_s <= 0 ? 0
                                   : rb < 1.0 ? 1 : (int64_t)rb;
        s->blind_check_samples = bc < 1.0 ? 1 : (int64_t)bc;
    }
    s->noise_ratio = vcs_residue_noise_ratio((const double (*)[5])s->sos, s->n_sections,
                                             s->params.filter_cutoff_hz, s->params.dt);
    s->configured = 1;
    vcs_sensor_reset(s);
    return 0;
}

void vcs_sensor_reset(VcsSensor *s) {
    int32_t i;
    if (s == NULL) return;
    for (i = 0; i < s->n_joints; i++) {
        VcsJoint *j = &s->joints[i];
        double cb0 = s->jparams[i].coll_bias0;
        memset(j, 0, sizeof(*j));
        j->init = 0;
        j->state = VCS_STEADY;
        j->c0 = cb0;
        j->c_target = cb0;
        j->g_ref = s->jparams[i].coll_bias_min;
        j->o_cb = cb0;
        /* outputs before the first sample: as the FMU start values */
        j->out.coll_bias = cb0;
        j->out.threshold = s->params.alpha * cb0;
        j->out.joint_state = VCS_STEADY;
        /* the buffers are written before they are read: no need to clear */
    }
    s->adapt_state = VCS_IDLE;
    s->req_prev = 0;
    s->ack_prev = 0;
    s->ack_quiet = s->ts_steady_samples;
    s->learn_count = 0;
    s->adapt_active = 0;
    s->k = 0;
    s->set_sample = -1;
    s->learn_end_sample = -1;
    s->growth_sample = 0;
    s->set_by_limit = 0;
    s->supervision_scale = 1.0;
    s->collision_any = 0;
    s->input_fault_any = 0;
    vcs_envelope_reset(s);
}
