/*
 * The FMU's life and modes (see vcs_model.h): instantiation from the variable table,
 * initialization, the communication step, terminate, reset and free.
 */
#include "vcs_model_internal.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

int vcs_model_valid(const VcsModel *m) { return m != NULL && m->magic == VCS_MODEL_MAGIC; }

/* One warning per joint the first time its cannot_see output rises (until a reset). */
static void log_cannot_see(VcsModel *m) {
    int32_t i;
    for (i = 0; i < m->table.n_joints && i < 64; i++) {
        const VcsJointOutput *o = vcs_sensor_output(m->core, i);
        if (o != NULL && o->cannot_see && !((m->blind_logged >> i) & 1u)) {
            m->blind_logged |= (uint64_t)1 << i;
            vcs_model_log(m, VCS_WARNING, "logStatusWarning",
                          "t = %.3f s: joint %d: the sensor cannot see (cannot_see): measured "
                          "and model currents of another scale (a unit, a gear ratio?), or a "
                          "learned sensitivity large against the currents", m->time,
                          (int)i + 1);
        }
    }
}

void *vcs_model_alloc(VcsModel *m, size_t size) { return m->alloc(m->mem_env, 1, size); }

/* Free what an instance owns, then the instance (m->core may be NULL). */
static void model_release(VcsModel *m) {
    VcsFreeFn free_fn = m->free;
    void *env = m->mem_env;
    if (m->core != NULL) vcs_sensor_free(m->core);
    if (m->bind != NULL) free_fn(env, m->bind);
    if (m->measured_current != NULL) free_fn(env, m->measured_current);
    if (m->model_current != NULL) free_fn(env, m->model_current);
    vcs_variables_free(&m->table, free_fn, env);
    free_fn(env, m);
}

/* The low 48 bits of the table's digest, as the token's last group carries them
 * ("{xxxxxxxx-xxxx-xxxx-xxxx-xxxxxxxxxxxx}"); -1 if the token is not of that shape. */
static int token_digest(const char *token, uint64_t *out) {
    size_t len = strlen(token), i;
    uint64_t v = 0;
    if (len < 14 || token[len - 1] != '}' || token[len - 14] != '-') return -1;
    for (i = len - 13; i < len - 1; i++) {
        int c = (unsigned char)token[i];
        int d = c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10 : -1;
        if (d < 0) return -1;
        v = v << 4 | (uint64_t)d;
    }
    *out = v;
    return 0;
}

VcsModel *vcs_model_new(const char *instance_name, const char *token, const char *resources,
                        int resources_is_uri, VcsModelLogFn log, void *log_env,
                        VcsAllocFn alloc, VcsFreeFn free_fn, void *mem_env, int logging_on) {
    uint64_t digest = 0;
    VcsModel tmp, *m;
    char err[512];
    int i, n;
    memset(&tmp, 0, sizeof tmp);
    tmp.log = log;
    tmp.log_env = log_env;
    snprintf(tmp.instance_name, sizeof tmp.instance_name, "%s",
             instance_name != NULL ? instance_name : "?");
    if (instance_name == NULL || instance_name[0] == '\0') {
        vcs_model_log(&tmp, VCS_ERROR, "logStatusError", "instantiate: missing instance name");
        return NULL;
    }
    if (alloc == NULL || free_fn == NULL) {
        vcs_model_log(&tmp, VCS_ERROR, "logStatusError", "instantiate: no memory functions");
        return NULL;
    }
    if (vcs_variables_read(resources, resources_is_uri, alloc, free_fn, mem_env, &tmp.table, err,
                           sizeof err) != 0) {
        vcs_model_log(&tmp, VCS_ERROR, "logStatusError", "instantiate: %s", err);
        return NULL;
    }
    if (token == NULL || strcmp(token, tmp.table.token) != 0) {
        vcs_model_log(&tmp, VCS_ERROR, "logStatusError",
                      "instantiate: token %s does not match this FMU's resources (%s): the"
                      " model description and the resources come from different builds",
                      token != NULL ? token : "(null)", tmp.table.token);
        vcs_variables_free(&tmp.table, free_fn, mem_env);
        return NULL;
    }
    if (token_digest(token, &digest) != 0 ||
        digest != (tmp.table.digest & 0xffffffffffffULL)) {
        vcs_model_log(&tmp, VCS_ERROR, "logStatusError",
                      "instantiate: resources/vcs_variables.txt is not the variable table this"
                      " FMU's model description was built with (the file was changed after"
                      " the build: build the FMU again, vcs build-fmu)");
        vcs_variables_free(&tmp.table, free_fn, mem_env);
        return NULL;
    }
    m = (VcsModel *)alloc(mem_env, 1, sizeof(VcsModel));
    if (m == NULL) {
        vcs_model_log(&tmp, VCS_ERROR, "logStatusError", "instantiate: out of memory");
        vcs_variables_free(&tmp.table, free_fn, mem_env);
        return NULL;
    }
    memcpy(m, &tmp, sizeof tmp);
    m->alloc = alloc;
    m->free = free_fn;
    m->mem_env = mem_env;
    m->log_events = logging_on ? 1 : 0;
    m->blind_logged = 0;
    m->log_calls = 0;
    n = m->table.n_joints;
    m->measured_current = (double *)alloc(mem_env, (size_t)n, sizeof(double));
    m->model_current = (double *)alloc(mem_env, (size_t)n, sizeof(double));
    m->bind = (VcsBinding *)alloc(mem_env, (size_t)m->table.n_vars, sizeof(VcsBinding));
    if (m->measured_current != NULL && m->model_current != NULL && m->bind != NULL) {
        VcsCapacities caps;
        caps.n_joints = n;
        caps.max_buffer_len = m->table.buffer_capacity;
        caps.envelope_capacity = m->table.envelope_capacity;
        caps.alloc = alloc;
        caps.free = free_fn;
        caps.mem_env = mem_env;
        m->core = vcs_sensor_new(&caps);
    }
    m->param_dt = vcs_param_index("dt");
    m->param_n_joints = vcs_param_index("n_joints");
    if (m->core == NULL) {
        vcs_model_log(m, VCS_ERROR, "logStatusError", "instantiate: out of memory");
        model_release(m);
        return NULL;
    }
    vcs_sensor_set_logger(m->core, vcs_model_core_log, m);
    for (i = 0; i < m->table.n_vars; i++) {
        const VcsVariableInfo *v = &m->table.vars[i];
        if (v->vr != (uint32_t)i || vcs_model_bind(v, n, &m->bind[i]) != 0) {
            vcs_model_log(m, VCS_ERROR, "logStatusError",
                          "instantiate: variable table entry %d (%s) does not fit the model", i,
                          v->base);
            model_release(m);
            return NULL;
        }
    }
    if (vcs_model_check_table(m, err, sizeof err) != 0) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "instantiate: resources/vcs_variables.txt does not fit the model: %s",
                      err);
        model_release(m);
        return NULL;
    }
    vcs_model_apply_starts(m);
    vcs_sensor_reset(m->core);
    m->mode = VCS_MODE_INSTANTIATED;
    m->magic = VCS_MODEL_MAGIC;
    return m;
}

void vcs_model_free(VcsModel *m) {
    int i;
    if (!vcs_model_valid(m)) return;
    m->magic = 0;
    for (i = 0; i < VCS_MAX_FMU_STATES; i++) {   /* states the master did not free */
        if (m->states[i] != NULL) m->free(m->mem_env, m->states[i]);
        m->states[i] = NULL;
    }
    model_release(m);
}

/* ------------------------------------------------------------------------ */
/* Modes                                                                    */
/* ------------------------------------------------------------------------ */

VcsStatus vcs_model_setup_experiment(VcsModel *m, double start_time, int stop_defined,
                                     double stop_time) {
#if FMI_VERSION == 2
    const char *fn = "fmi2SetupExperiment";
#else
    const char *fn = "fmi3EnterInitializationMode";
#endif
    if (vcs_model_not_allowed(m, fn, VCS_MODE_INSTANTIATED)) return VCS_ERROR;
    if (!isfinite(start_time)) {
        vcs_model_log(m, VCS_ERROR, "logStatusError", "%s: start time is not finite", fn);
        return VCS_ERROR;
    }
    if (stop_defined && !(stop_time >= start_time)) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "%s: stop time %.17g s is not at or after the start time %.17g s", fn,
                      stop_time, start_time);
        return VCS_ERROR;
    }
    m->start_time = start_time;
    m->time = start_time;
    m->stop_time_defined = stop_defined ? 1 : 0;
    m->stop_time = stop_defined ? stop_time : 0.0;
    return VCS_OK;
}

VcsStatus vcs_model_enter_initialization(VcsModel *m, double start_time) {
    if (vcs_model_not_allowed(m, "enterInitializationMode", VCS_MODE_INSTANTIATED)) return VCS_ERROR;
    if (!isfinite(start_time)) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "enterInitializationMode: start time is not finite");
        return VCS_ERROR;
    }
    m->start_time = start_time;
    m->time = start_time;
    m->mode = VCS_MODE_INITIALIZATION;
    vcs_model_log(m, VCS_OK, "logCalls", "enterInitializationMode(startTime=%g)", start_time);
    return VCS_OK;
}

/* The core's sample period dt, s. */
static double core_dt(const VcsModel *m) {
    double dt = 0.0;
    (void)vcs_param_get_real(m->core, m->param_dt, 0, &dt);
    return dt;
}

VcsStatus vcs_model_exit_initialization(VcsModel *m) {
    VcsParamError e;
    int32_t n_joints = 0;
    if (vcs_model_not_allowed(m, "exitInitializationMode", VCS_MODE_INITIALIZATION)) return VCS_ERROR;
    (void)vcs_param_get_int(m->core, m->param_n_joints, 0, &n_joints);
    if (n_joints != m->table.n_joints) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "invalid parameter n_joints = %d: this FMU was built for %d joints"
                      " (vcs build-fmu --joints %d)", (int)n_joints,
                      (int)m->table.n_joints, (int)n_joints);
        m->mode = VCS_MODE_ERROR;
        return VCS_ERROR;
    }
    if (vcs_sensor_configure(m->core, &e) != 0) {
        if (e.joint > 0)
            vcs_model_log(m, VCS_ERROR, "logStatusError", "invalid parameter %s[%d]: %s",
                          e.field, e.joint, e.what);
        else
            vcs_model_log(m, VCS_ERROR, "logStatusError", "invalid parameter %s: %s", e.field,
                          e.what);
        m->mode = VCS_MODE_ERROR;
        return VCS_ERROR;
    }
    m->step_k0 = vcs_sensor_sample_count(m->core);
    m->mode = VCS_MODE_STEP;
    vcs_model_log(m, VCS_OK, "logCalls", "exitInitializationMode: %d joints, dt = %g s",
                  (int)m->table.n_joints, core_dt(m));
    return VCS_OK;
}

/* How far a communication point may lie from the time the FMU reached, and a step's
 * end from a sample or the stop time: 1e-6 dt (the round-off of a master's t + h and
 * of start + k dt), and a few units of the last place of t for long runs. */
static double time_tolerance(double dt, double t) { return 1e-6 * dt + 4 * DBL_EPSILON * fabs(t); }

VcsStatus vcs_model_do_step(VcsModel *m, double t, double h) {
    double dt, tol, end, target;
    int64_t done;
    if (vcs_model_not_allowed(m, "doStep", VCS_MODE_STEP)) return VCS_ERROR;
    dt = core_dt(m);
    if (!(isfinite(t) && isfinite(h) && h > 0)) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "doStep: communication step size %g s must be positive and finite", h);
        return VCS_ERROR;
    }
    tol = time_tolerance(dt, m->time);
    if (fabs(t - m->time) > tol) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "doStep: currentCommunicationPoint is %.17g s, expected %.17g s (the time"
                      " the FMU reached; setFMUState returns to a saved time)", t, m->time);
        return VCS_ERROR;
    }
    if (m->stop_time_defined && t + h > m->stop_time + time_tolerance(dt, m->stop_time)) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "doStep: a step of %.17g s from %.17g s ends at %.17g s, past the stop"
                      " time %.17g s", h, t, t + h, m->stop_time);
        return VCS_ERROR;
    }
    /* the samples start + k dt before t + h (within the tolerance) have all run */
    end = (t + h - m->start_time) / dt;
    target = ceil(end - 1e-6);
    done = vcs_sensor_sample_count(m->core) - m->step_k0;
    if (!(target - (double)done <= VCS_MAX_STEP_SAMPLES)) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "doStep: communication step size %.17g s is %.3g samples of dt = %.17g s,"
                      " more than the %.3g one step runs; use shorter steps", h,
                      target - (double)done, dt, VCS_MAX_STEP_SAMPLES);
        return VCS_ERROR;
    }
    if (target > (double)done) {
        /* the two discrete inputs as the core's request bits, held over the step */
        const uint8_t req = (uint8_t)((m->adapt_request ? VCS_ADAPT_REQUEST : 0) |
                                      (m->acknowledge ? VCS_ACKNOWLEDGE : 0));
        vcs_sensor_run(m->core, (int64_t)target - done, m->measured_current, m->model_current,
                       &req, &m->supervision_scale, 1, NULL);
    }
    m->time = t + h;
    log_cannot_see(m);
    return vcs_sensor_input_fault_any(m->core) ? VCS_WARNING : VCS_OK;
}

VcsStatus vcs_model_terminate(VcsModel *m) {
    if (vcs_model_not_allowed(m, "terminate", VCS_MODE_INITIALIZATION | VCS_MODE_STEP))
        return VCS_ERROR;
    m->mode = VCS_MODE_TERMINATED;
    return VCS_OK;
}

VcsStatus vcs_model_reset(VcsModel *m) {
    vcs_sensor_restore_defaults(m->core);
    vcs_model_apply_starts(m);
    vcs_sensor_reset(m->core);
    m->blind_logged = 0;
    m->time = 0.0;
    m->start_time = 0.0;
    m->stop_time_defined = 0;
    m->stop_time = 0.0;
    m->step_k0 = 0;
    m->mode = VCS_MODE_INSTANTIATED;
    return VCS_OK;
}
