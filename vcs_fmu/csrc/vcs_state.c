/*
 * State serialisation: the whole state of an instance into a buffer and back
 * (what FMI's FMU state and the Drake systems' context hold).
 */
#include "vcs_internal.h"

#include <string.h>

#define VCS_STATE_MAGIC 0x56435331u /* "VCS1" */

/*
 * Layout: header, VcsParams, n VcsJointParams, the scalar state, n VcsJoint,
 * then per joint buf_n values of buf_err and of buf_dev; then the cycle
 * envelope: EnvScalars, the recorded flagged visits (ack_bin, ack_lo, ack_hi: ack_n
 * entries), yp, dp, vlo, vhi, off, wlo and whi (n each), rlo, rhi, lo and hi of the bins in use
 * (used x n each), seg_first, seg_nb of its segments (env_seg_count) and rep (used).  A
 * raw copy of the structs: a state restores into the same build on the same
 * platform (what FMI asks of a serialised FMU state).
 */

typedef struct {
    uint32_t magic;
    uint32_t version;
    int32_t n_joints;
    int32_t configured;
    uint64_t size;
    uint64_t struct_sizes;   /* sizes of the structs, a cheap layout check */
} StateHeader;

typedef struct {
    int32_t n_sections;
    double sos[VCS_MAX_SECTIONS][5];
    int64_t ts_steady_samples, learning_samples, unsafe_dwell_samples, learning_stable_samples;
    int64_t learning_max_samples, startup_hold_samples;
    double noise_ratio;
    int32_t adapt_state, req_prev;
    int64_t learn_count;
    int32_t ack_prev, pad2;
    int64_t ack_quiet;
    int32_t adapt_active;
    int64_t k, set_sample, learn_end_sample, growth_sample;
    int32_t collision_any, input_fault_any;
    int32_t set_by_limit, pad;
    double supervision_scale;
} StateScalars;

typedef struct {
    int64_t envelope_bin_samples, envelope_quiet_samples;
    int32_t envelope_standby, envelope_armed;
    VcsEnvelope env;
} EnvScalars;

static uint64_t struct_sizes(void) {
    return ((uint64_t)sizeof(VcsParams) << 48) ^ ((uint64_t)sizeof(VcsJointParams) << 32) ^
           ((uint64_t)sizeof(VcsJoint) << 16) ^ (uint64_t)sizeof(StateScalars) ^
           ((uint64_t)sizeof(EnvScalars) << 8);
}

/* Segment entries in use: the learned cycle once folded, else the recording. */
static int32_t env_seg_count(const VcsEnvelope *E) {
    return E->n_seg > 0 ? E->n_seg : E->n_occ;
}

/* Bytes of the envelope part of a serialised state. */
static size_t env_state_size(int32_t n, const VcsEnvelope *E) {
    return sizeof(EnvScalars) + (size_t)E->ack_n * (sizeof(int32_t) + 2 * (size_t)n * sizeof(double)) +
           7 * (size_t)n * sizeof(double) +
           4 * (size_t)E->used * (size_t)n * sizeof(double) +
           2 * (size_t)env_seg_count(E) * sizeof(int32_t) + (size_t)E->used * sizeof(int32_t);
}

size_t vcs_sensor_state_size(const VcsSensor *s) {
    size_t size;
    int32_t i;
    if (s == NULL) return 0;
    size = sizeof(StateHeader) + sizeof(VcsParams) +
           (size_t)s->n_joints * (sizeof(VcsJointParams) + sizeof(VcsJoint)) +
           sizeof(StateScalars);
    for (i = 0; i < s->n_joints; i++) size += 2 * (size_t)s->joints[i].buf_n * sizeof(double);
    return size + env_state_size(s->n_joints, &s->env);
}

size_t vcs_sensor_state_get(const VcsSensor *s, void *buf, size_t size) {
    size_t need = vcs_sensor_state_size(s), n;
    StateHeader h;
    StateScalars sc;
    char *w = (char *)buf;
    int32_t i;
    if (s == NULL || buf == NULL || size < need) return 0;
    memset(&h, 0, sizeof h);
    h.magic = VCS_STATE_MAGIC;
    h.version = VCS_CORE_VERSION;
    h.n_joints = s->n_joints;
    h.configured = s->configured;
    h.size = (uint64_t)need;
    h.struct_sizes = struct_sizes();
    memset(&sc, 0, sizeof sc);
    sc.n_sections = s->n_sections;
    memcpy(sc.sos, s->sos, sizeof sc.sos);
    sc.ts_steady_samples = s->ts_steady_samples;
    sc.learning_samples = s->learning_samples;
    sc.unsafe_dwell_samples = s->unsafe_dwell_samples;
    sc.noise_ratio = s->noise_ratio;
    sc.learning_stable_samples = s->learning_stable_samples;
    sc.learning_max_samples = s->learning_max_samples;
    sc.startup_hold_samples = s->startup_hold_samples;
    sc.set_by_limit = s->set_by_limit;
    sc.supervision_scale = s->supervision_scale;
    sc.learn_end_sample = s->learn_end_sample;
    sc.growth_sample = s->growth_sample;
    sc.adapt_state = s->adapt_state;
    sc.req_prev = s->req_prev;
    sc.ack_prev = s->ack_prev;
    sc.ack_quiet = s->ack_quiet;
    sc.learn_count = s->learn_count;
    sc.adapt_active = s->adapt_active;
    sc.k = s->k;
    sc.set_sample = s->set_sample;
    sc.collision_any = s->collision_any;
    sc.input_fault_any = s->input_fault_any;
    memcpy(w, &h, sizeof h);
    w += sizeof h;
    memcpy(w, &s->params, sizeof s->params);
    w += sizeof s->params;
    n = (size_t)s->n_joints;
    memcpy(w, s->jparams, n * sizeof(VcsJointParams));
    w += n * sizeof(VcsJointParams);
    memcpy(w, &sc, sizeof sc);
    w += sizeof sc;
    memcpy(w, s->joints, n * sizeof(VcsJoint));
    w += n * sizeof(VcsJoint);
    for (i = 0; i < s->n_joints; i++) {
        size_t m = (size_t)s->joints[i].buf_n * sizeof(double);
        size_t off = (size_t)i * (size_t)s->buffer_capacity;
        memcpy(w, s->buf_err + off, m);
        w += m;
        memcpy(w, s->buf_dev + off, m);
        w += m;
    }
    {
        /* the cycle envelope */
        EnvScalars es;
        size_t m = (size_t)s->env.used * n * sizeof(double);
        size_t g = (size_t)env_seg_count(&s->env) * sizeof(int32_t);
        memset(&es, 0, sizeof es);
        es.envelope_bin_samples = s->envelope_bin_samples;
        es.envelope_quiet_samples = s->envelope_quiet_samples;
        es.envelope_standby = s->envelope_standby;
        es.envelope_armed = s->envelope_armed;
        es.env = s->env;
        memcpy(w, &es, sizeof es);
        w += sizeof es;
        {   /* the flagged visits recorded for an acknowledge */
            const size_t a = (size_t)s->env.ack_n;
            memcpy(w, s->env_ack_bin, a * sizeof(int32_t));
            w += a * sizeof(int32_t);
            memcpy(w, s->env_ack_lo, a * n * sizeof(double));
            w += a * n * sizeof(double);
            memcpy(w, s->env_ack_hi, a * n * sizeof(double));
            w += a * n * sizeof(double);
        }
        memcpy(w, s->env_yp, n * sizeof(double));
        w += n * sizeof(double);
        memcpy(w, s->env_dp, n * sizeof(double));
        w += n * sizeof(double);
        memcpy(w, s->env_vlo, n * sizeof(double));
        w += n * sizeof(double);
        memcpy(w, s->env_vhi, n * sizeof(double));
        w += n * sizeof(double);
        memcpy(w, s->env_off, n * sizeof(double));
        w += n * sizeof(double);
        memcpy(w, s->env_wlo, n * sizeof(double));
        w += n * sizeof(double);
        memcpy(w, s->env_whi, n * sizeof(double));
        w += n * sizeof(double);
        memcpy(w, s->env_rlo, m);
        w += m;
        memcpy(w, s->env_rhi, m);
        w += m;
        memcpy(w, s->env_lo, m);
        w += m;
        memcpy(w, s->env_hi, m);
        w += m;
        memcpy(w, s->env_seg_first, g);
        w += g;
        memcpy(w, s->env_seg_nb, g);
        w += g;
        memcpy(w, s->env_rep, (size_t)s->env.used * sizeof(int32_t));
        w += (size_t)s->env.used * sizeof(int32_t);
    }
    return need;
}

int vcs_sensor_state_set(VcsSensor *s, const void *buf, size_t size) {
    const char *r = (const char *)buf;
    StateHeader h;
    StateScalars sc;
    EnvScalars env_sc;
    VcsParams params;
    size_t n, need, off, env_off = 0;
    int32_t i;
    if (s == NULL || buf == NULL || size < sizeof h) return -1;
    memcpy(&h, r, sizeof h);
    if (h.magic != VCS_STATE_MAGIC || h.version != VCS_CORE_VERSION ||
        h.n_joints != s->n_joints || h.struct_sizes != struct_sizes() || h.size != size)
        return -1;
    n = (size_t)s->n_joints;
    need = sizeof h + sizeof(VcsParams) + n * (sizeof(VcsJointParams) + sizeof(VcsJoint)) +
           sizeof(StateScalars);
    if (size < need) return -1;
    /* check the content before changing anything */
    memcpy(&params, r + sizeof h, sizeof params);
    if (params.us_buffer_len > s->buffer_capacity || params.us_buffer_len < 1) return -1;
    memcpy(&sc, r + sizeof h + sizeof params + n * sizeof(VcsJointParams), sizeof sc);
    if (sc.n_sections < 0 || sc.n_sections > VCS_MAX_SECTIONS) return -1;
    if (sc.adapt_state < VCS_IDLE || sc.adapt_state > VCS_ADAPT) return -1;
    if (h.configured && (sc.n_sections < 1 || sc.ts_steady_samples < 1 ||
                         sc.learning_stable_samples < 1 || sc.unsafe_dwell_samples < 0 ||
                         sc.learning_max_samples < sc.learning_samples ||
                         sc.startup_hold_samples < 0))
        return -1;
    off = sizeof h + sizeof params + n * sizeof(VcsJointParams) + sizeof sc;
    {
        size_t total = need;
        for (i = 0; i < s->n_joints; i++) {
            VcsJoint jt;
            memcpy(&jt, r + off + (size_t)i * sizeof(VcsJoint), sizeof jt);
            if (jt.buf_n < 0 || jt.buf_n > params.us_buffer_len || jt.buf_pos < 0 ||
                jt.buf_pos >= params.us_buffer_len || jt.state < VCS_STEADY ||
                jt.state > VCS_IMPULSE || jt.ss_n < 0)
                return -1;
            total += 2 * (size_t)jt.buf_n * sizeof(double);
        }
        /* the cycle envelope: check its scalars and segment table */
        if (size < total + sizeof(EnvScalars)) return -1;
        memcpy(&env_sc, r + total, sizeof env_sc);
        {
            const VcsEnvelope *E = &env_sc.env;
            int32_t cap = s->envelope_capacity, g = env_seg_count(E), k;
            const char *first, *nb;
            if (E->mode < VCS_ENV_OFF || E->mode > VCS_ENV_STANDBY || E->used < 0 ||
                E->used > cap || E->n_occ < 0 || E->n_occ > cap || E->n_seg < 0 ||
                E->n_seg > E->n_occ || E->cur < 0 || (E->n_seg > 0 && E->cur >= E->n_seg) ||
                E->t_bin < 0 || E->t_pos < 0 || E->quiet < 0 || E->learn_k < 0 ||
                E->v_len < 0 || E->why < 0 || E->why > 4 ||
                E->ack_n < 0 || E->ack_n > s->ack_capacity ||
                E->v_bin < -1 || E->v_bin >= cap ||
                (E->n_occ > 0 && E->used < 1) ||
                env_sc.envelope_bin_samples < 1 || env_sc.envelope_quiet_samples < 1 ||
                E->t_pos >= env_sc.envelope_bin_samples ||
                (E->mode != VCS_ENV_OFF && params.envelope_bins > cap) ||
                (E->mode == VCS_ENV_ARMED && E->n_seg < 1))
                return -1;
            env_off = total;
            total += env_state_size(s->n_joints, E);
            if (total != size) return -1;
            for (k = 0; k < E->ack_n; k++) { /* recorded visits name bins in use */
                int32_t b;
                memcpy(&b, r + env_off + sizeof env_sc + (size_t)k * sizeof b, sizeof b);
                if (b < 0 || b >= E->used) return -1;
            }
            first = r + total - (2 * (size_t)g + (size_t)E->used) * sizeof(int32_t);
            nb = first + (size_t)g * sizeof(int32_t);
            for (k = 0; k < g; k++) {
                int32_t f, c;
                memcpy(&f, first + (size_t)k * sizeof f, sizeof f);
                memcpy(&c, nb + (size_t)k * sizeof c, sizeof c);
                if (f < 0 || c < 0 || f > E->used - c ||
                    (E->mode == VCS_ENV_ARMED && c < 1))
                    return -1;
            }
        }
    }
    /* all good: copy */
    s->params = params;
    memcpy(s->jparams, r + sizeof h + sizeof params, n * sizeof(VcsJointParams));
    s->configured = h.configured;
    s->n_sections = sc.n_sections;
    memcpy(s->sos, sc.sos, sizeof s->sos);
    s->ts_steady_samples = sc.ts_steady_samples;
    s->learning_samples = sc.learning_samples;
    s->unsafe_dwell_samples = sc.unsafe_dwell_samples;
    s->noise_ratio = sc.noise_ratio;
    s->learning_stable_samples = sc.learning_stable_samples;
    s->learning_max_samples = sc.learning_max_samples;
    s->startup_hold_samples = sc.startup_hold_samples;
    s->set_by_limit = sc.set_by_limit;
    s->supervision_scale = sc.supervision_scale;
    s->learn_end_sample = sc.learn_end_sample;
    s->growth_sample = sc.growth_sample;
    s->adapt_state = sc.adapt_state;
    s->req_prev = sc.req_prev;
    s->ack_prev = sc.ack_prev;
    s->ack_quiet = sc.ack_quiet;
    s->learn_count = sc.learn_count;
    s->adapt_active = sc.adapt_active;
    s->k = sc.k;
    s->set_sample = sc.set_sample;
    s->collision_any = sc.collision_any;
    s->input_fault_any = sc.input_fault_any;
    memcpy(s->joints, r + off, n * sizeof(VcsJoint));
    off += n * sizeof(VcsJoint);
    for (i = 0; i < s->n_joints; i++) {
        size_t m = (size_t)s->joints[i].buf_n * sizeof(double);
        size_t b = (size_t)i * (size_t)s->buffer_capacity;
        memcpy(s->buf_err + b, r + off, m);
        off += m;
        memcpy(s->buf_dev + b, r + off, m);
        off += m;
    }
    {
        /* the cycle envelope */
        const char *e = r + env_off + sizeof env_sc;
        const size_t a = (size_t)env_sc.env.ack_n;
        size_t m = (size_t)env_sc.env.used * n * sizeof(double);
        size_t g = (size_t)env_seg_count(&env_sc.env) * sizeof(int32_t);
        s->envelope_bin_samples = env_sc.envelope_bin_samples;
        s->envelope_quiet_samples = env_sc.envelope_quiet_samples;
        s->envelope_standby = env_sc.envelope_standby;
        s->envelope_armed = env_sc.envelope_armed;
        s->env = env_sc.env;
        memcpy(s->env_ack_bin, e, a * sizeof(int32_t));
        e += a * sizeof(int32_t);
        memcpy(s->env_ack_lo, e, a * n * sizeof(double));
        e += a * n * sizeof(double);
        memcpy(s->env_ack_hi, e, a * n * sizeof(double));
        e += a * n * sizeof(double);
        memcpy(s->env_yp, e, n * sizeof(double));
        e += n * sizeof(double);
        memcpy(s->env_dp, e, n * sizeof(double));
        e += n * sizeof(double);
        memcpy(s->env_vlo, e, n * sizeof(double));
        e += n * sizeof(double);
        memcpy(s->env_vhi, e, n * sizeof(double));
        e += n * sizeof(double);
        memcpy(s->env_off, e, n * sizeof(double));
        e += n * sizeof(double);
        memcpy(s->env_wlo, e, n * sizeof(double));
        e += n * sizeof(double);
        memcpy(s->env_whi, e, n * sizeof(double));
        e += n * sizeof(double);
        memcpy(s->env_rlo, e, m);
        e += m;
        memcpy(s->env_rhi, e, m);
        e += m;
        memcpy(s->env_lo, e, m);
        e += m;
        memcpy(s->env_hi, e, m);
        e += m;
        memcpy(s->env_seg_first, e, g);
        e += g;
        memcpy(s->env_seg_nb, e, g);
        e += g;
        memcpy(s->env_rep, e, (size_t)env_sc.env.used * sizeof(int32_t));
    }
    return 0;
}
