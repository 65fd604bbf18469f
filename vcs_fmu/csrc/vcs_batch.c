/*
 * Many samples in one call (the batch entry point of vcs replay, campaigns and
 * the FMU's communication step), the trace buffers it fills, and the outputs
 * of the last sample, one by one or packed.
 */
#include "vcs_internal.h"

static void store(const VcsSensor *s, int64_t t, const VcsTraceBuffers *o) {
    const size_t n = (size_t)s->n_joints;
    const size_t row = (size_t)t * n;
    size_t i;
    for (i = 0; i < n; i++) {
        const VcsJointOutput *jo = &s->joints[i].out;
        if (o->residue) o->residue[row + i] = jo->residue;
        if (o->model_error) o->model_error[row + i] = jo->model_error;
        if (o->coll_bias) o->coll_bias[row + i] = jo->coll_bias;
        if (o->threshold) o->threshold[row + i] = jo->threshold;
        if (o->threshold_ident) o->threshold_ident[row + i] = jo->threshold_ident;
        if (o->collision) o->collision[row + i] = (uint8_t)jo->collision;
        if (o->joint_state) o->joint_state[row + i] = (int8_t)jo->joint_state;
        if (o->input_fault) o->input_fault[row + i] = (uint8_t)jo->input_fault;
        if (o->envelope_collision)
            o->envelope_collision[row + i] = (uint8_t)jo->envelope_collision;
        if (o->cannot_see) o->cannot_see[row + i] = (uint8_t)jo->cannot_see;
        if (o->envelope_tested) o->envelope_tested[row + i] = (uint8_t)jo->envelope_tested;
    }
    if (o->collision_any) o->collision_any[t] = (uint8_t)s->collision_any;
    if (o->adapt_state) o->adapt_state[t] = (int8_t)s->adapt_state;
    if (o->envelope_standby) o->envelope_standby[t] = (uint8_t)s->envelope_standby;
    if (o->envelope_armed) o->envelope_armed[t] = (uint8_t)s->envelope_armed;
}

/* store() with every pointer given: no test per value. */
static void store_all(const VcsSensor *s, int64_t t, const VcsTraceBuffers *o) {
    const size_t n = (size_t)s->n_joints;
    const size_t row = (size_t)t * n;
    const VcsJoint *joints = s->joints;
    double *restrict res = o->residue + row, *restrict merr = o->model_error + row;
    double *restrict cb = o->coll_bias + row, *restrict thr = o->threshold + row;
    double *restrict thri = o->threshold_ident + row;
    uint8_t *restrict col = o->collision + row, *restrict flt = o->input_fault + row;
    uint8_t *restrict ecol = o->envelope_collision + row, *restrict etst = o->envelope_tested + row;
    uint8_t *restrict blind = o->cannot_see + row;
    int8_t *restrict st = o->joint_state + row;
    size_t i;
    for (i = 0; i < n; i++) {
        const VcsJointOutput *jo = &joints[i].out;
        res[i] = jo->residue;
        merr[i] = jo->model_error;
        cb[i] = jo->coll_bias;
        thr[i] = jo->threshold;
        thri[i] = jo->threshold_ident;
        col[i] = (uint8_t)jo->collision;
        st[i] = (int8_t)jo->joint_state;
        flt[i] = (uint8_t)jo->input_fault;
        ecol[i] = (uint8_t)jo->envelope_collision;
        blind[i] = (uint8_t)jo->cannot_see;
        etst[i] = (uint8_t)jo->envelope_tested;
    }
    o->collision_any[t] = (uint8_t)s->collision_any;
    o->adapt_state[t] = (int8_t)s->adapt_state;
    o->envelope_standby[t] = (uint8_t)s->envelope_standby;
    o->envelope_armed[t] = (uint8_t)s->envelope_armed;
}

static int stores_all(const VcsTraceBuffers *o) {
    return o->residue && o->model_error && o->coll_bias && o->threshold &&
           o->threshold_ident && o->collision && o->collision_any && o->joint_state &&
           o->adapt_state && o->input_fault && o->envelope_collision && o->envelope_tested &&
           o->envelope_standby && o->envelope_armed && o->cannot_see;
}

int vcs_sensor_run(VcsSensor *s, int64_t T, const double *meas, const double *model,
                   const uint8_t *req, const double *scale, int hold,
                   const VcsTraceBuffers *out) {
    int64_t t;
    const size_t n = s == NULL ? 0 : (size_t)s->n_joints;
    if (s == NULL || meas == NULL || model == NULL || !s->configured || T < 0) return -1;
    if (out != NULL && stores_all(out)) {
        for (t = 0; t < T; t++) {
            const size_t row = hold ? 0 : (size_t)t * n;
            int r = req == NULL ? 0 : req[hold ? 0 : t] & (VCS_ADAPT_REQUEST | VCS_ACKNOWLEDGE);
            double g = scale == NULL ? 1.0 : scale[hold ? 0 : t];
            vcs_sensor_update(s, meas + row, model + row, r, g);
            store_all(s, t, out);
        }
        return 0;
    }
    for (t = 0; t < T; t++) {
        const size_t row = hold ? 0 : (size_t)t * n;
        int r = req == NULL ? 0 : req[hold ? 0 : t] & (VCS_ADAPT_REQUEST | VCS_ACKNOWLEDGE);
        double g = scale == NULL ? 1.0 : scale[hold ? 0 : t];
        vcs_sensor_update(s, meas + row, model + row, r, g);
        if (out != NULL) store(s, t, out);
    }
    return 0;
}

const VcsJointOutput *vcs_sensor_output(const VcsSensor *s, int32_t joint) {
    if (s == NULL || joint < 0 || joint >= s->n_joints) return NULL;
    return &s->joints[joint].out;
}

int vcs_sensor_outputs_packed(const VcsSensor *s, double *out) {
    size_t i, n;
    if (s == NULL || out == NULL) return -1;
    n = (size_t)s->n_joints;
    for (i = 0; i < n; i++) {
        const VcsJointOutput *jo = &s->joints[i].out;
        out[i] = jo->residue;
        out[n + i] = jo->model_error;
        out[2 * n + i] = jo->coll_bias;
        out[3 * n + i] = jo->threshold;
        out[4 * n + i] = jo->threshold_ident;
        out[5 * n + i] = jo->collision ? 1.0 : 0.0;
        out[6 * n + i] = (double)jo->joint_state;
        out[7 * n + i] = jo->input_fault ? 1.0 : 0.0;
        out[8 * n + i] = jo->envelope_collision ? 1.0 : 0.0;
        out[9 * n + i] = jo->envelope_tested ? 1.0 : 0.0;
        out[10 * n + i] = jo->cannot_see ? 1.0 : 0.0;
    }
    out[11 * n] = s->collision_any ? 1.0 : 0.0;
    out[11 * n + 1] = (double)s->adapt_state;
    out[11 * n + 2] = s->envelope_standby ? 1.0 : 0.0;
    out[11 * n + 3] = s->envelope_armed ? 1.0 : 0.0;
    return 0;
}

int vcs_sensor_collision_any(const VcsSensor *s) { return s == NULL ? 0 : s->collision_any; }
int vcs_sensor_input_fault_any(const VcsSensor *s) { return s == NULL ? 0 : s->input_fault_any; }
int vcs_sensor_adapt_state(const VcsSensor *s) { return s == NULL ? 0 : s->adapt_state; }
int64_t vcs_sensor_sample_count(const VcsSensor *s) { return s == NULL ? 0 : s->k; }
int64_t vcs_sensor_set_sample(const VcsSensor *s) { return s == NULL ? -1 : s->set_sample; }
int64_t vcs_sensor_learning_end_sample(const VcsSensor *s) {
    return s == NULL ? -1 : s->learn_end_sample;
}
int64_t vcs_sensor_growth_sample(const VcsSensor *s) { return s == NULL ? 0 : s->growth_sample; }
int vcs_sensor_set_by_limit(const VcsSensor *s) { return s == NULL ? 0 : s->set_by_limit; }

int vcs_sensor_envelope_mode(const VcsSensor *s) { return s == NULL ? 0 : s->env.mode; }
int vcs_sensor_envelope_standby(const VcsSensor *s) {
    return s == NULL ? 0 : s->envelope_standby;
}
int vcs_sensor_envelope_armed(const VcsSensor *s) {
    return s == NULL ? 0 : s->envelope_armed;
}

double vcs_sensor_coll_ident(const VcsSensor *s, int32_t joint) {
    if (s == NULL || joint < 0 || joint >= s->n_joints) return 0.0;
    return s->joints[joint].c_ident;
}
