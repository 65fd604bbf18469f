/*
 * The model behind the FMI wrappers (see vcs_model.h).  FMI-free: the
 * wrappers fmi2_functions.c / fmi3_functions.c translate FMI types.
 */
#include "vcs_model.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#define VCS_MODEL_MAGIC 0x564d4f44u  /* "VMOD" */
#define VCS_FMUSTATE_MAGIC 0x56535433u /* "VST3": the currents follow the header */

/* ------------------------------------------------------------------------ */
/* Logging                                                                  */
/* ------------------------------------------------------------------------ */

static int category_enabled(const VcsModel *m, const char *category) {
    if (strcmp(category, "logEvents") == 0) return m->log_events;
    if (strcmp(category, "logCalls") == 0) return m->log_calls;
    return 1; /* logStatusWarning, logStatusError: always */
}

void vcs_model_log(VcsModel *m, VcsStatus status, const char *category, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (m == NULL || m->log == NULL || fmt == NULL) return;
    if (category == NULL)
        category = status >= VCS_ERROR ? "logStatusError"
                   : status == VCS_WARNING ? "logStatusWarning" : "logEvents";
    if (!category_enabled(m, category)) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->log(m->log_env, m->instance_name, status, category, buf);
}

/* Messages of the core: events and input-fault warnings. */
static void core_log(void *env, VcsLogLevel level, const char *message) {
    VcsModel *m = (VcsModel *)env;
    if (level == VCS_LOG_EVENT)
        vcs_model_log(m, VCS_OK, "logEvents", "%s", message);
    else if (level == VCS_LOG_WARNING)
        vcs_model_log(m, VCS_WARNING, "logStatusWarning", "%s", message);
    else
        vcs_model_log(m, VCS_ERROR, "logStatusError", "%s", message);
}

int vcs_model_valid(const VcsModel *m) { return m != NULL && m->magic == VCS_MODEL_MAGIC; }

static const char *mode_name(VcsMode mode) {
    switch (mode) {
    case VCS_MODE_INSTANTIATED: return "instantiated";
    case VCS_MODE_INITIALIZATION: return "initialization mode";
    case VCS_MODE_STEP: return "step mode";
    case VCS_MODE_TERMINATED: return "terminated";
    default: return "error";
    }
}

/* Refuse a call outside the modes in mask. */
static int not_allowed(VcsModel *m, const char *fn, int mask) {
    if ((int)m->mode & mask) return 0;
    vcs_model_log(m, VCS_ERROR, "logStatusError", "%s: not allowed in %s", fn,
                  mode_name(m->mode));
    return 1;
}

/* ------------------------------------------------------------------------ */
/* Variables                                                                */
/* ------------------------------------------------------------------------ */

typedef struct {
    const char *name;
    VcsVarType type;
    size_t offset; /* in VcsJointOutput */
} OutputField;

/* vcs_fmu.signals.PER_JOINT_OUTPUTS with their types (checked by tests/test_signals.py). */
static const OutputField JOINT_OUTPUTS[] = {
    {"residue", VT_REAL, offsetof(VcsJointOutput, residue)},
    {"model_error", VT_REAL, offsetof(VcsJointOutput, model_error)},
    {"coll_bias", VT_REAL, offsetof(VcsJointOutput, coll_bias)},
    {"threshold", VT_REAL, offsetof(VcsJointOutput, threshold)},
    {"threshold_ident", VT_REAL, offsetof(VcsJointOutput, threshold_ident)},
    {"collision", VT_BOOL, offsetof(VcsJointOutput, collision)},
    {"joint_state", VT_ENUM, offsetof(VcsJointOutput, joint_state)},
    {"input_fault", VT_BOOL, offsetof(VcsJointOutput, input_fault)},
    {"envelope_collision", VT_BOOL, offsetof(VcsJointOutput, envelope_collision)},
    {"envelope_tested", VT_BOOL, offsetof(VcsJointOutput, envelope_tested)},
};

/* What an input or an output variable is (VcsBinding.ref). */
typedef enum {
    IN_MEASURED,
    IN_MODEL,
    IN_ADAPT_REQUEST,
    IN_SUPERVISION_SCALE,
    IN_ACKNOWLEDGE
} VcsInputRef;
typedef enum {
    OUT_JOINT,            /* a field of the joint's VcsJointOutput (VcsBinding.offset) */
    OUT_COLLISION_ANY,
    OUT_INPUT_FAULT_ANY,
    OUT_ENVELOPE_STANDBY,
    OUT_ENVELOPE_ARMED,
    OUT_ADAPT_STATE
} VcsOutputRef;

static int bind_variable(const VcsVariableInfo *v, int32_t n_joints, VcsBinding *b) {
    size_t i;
    b->count = v->count;
    b->start = v->start;
    b->first = v->first;
    b->ref = 0;
    b->offset = 0;
    if (v->first < 0 || v->count < 1 || v->first + v->count > n_joints) return -1;
    if (strcmp(v->base, "time") == 0) {
        b->type = VT_REAL; b->kind = VK_TIME;
        return 0;
    }
    if (strcmp(v->base, "measured_current") == 0 || strcmp(v->base, "model_current") == 0) {
        b->type = VT_REAL; b->kind = VK_INPUT;
        b->ref = v->base[1] == 'e' ? IN_MEASURED : IN_MODEL;
        return 0;
    }
    if (strcmp(v->base, "adapt_request") == 0) {
        b->type = VT_BOOL; b->kind = VK_INPUT; b->ref = IN_ADAPT_REQUEST;
        return 0;
    }
    if (strcmp(v->base, "acknowledge") == 0) {
        if (v->count != 1) return -1;
        b->type = VT_BOOL; b->kind = VK_INPUT; b->ref = IN_ACKNOWLEDGE;
        return 0;
    }
    if (strcmp(v->base, "supervision_scale") == 0) {
        if (v->count != 1) return -1;
        b->type = VT_REAL; b->kind = VK_INPUT; b->ref = IN_SUPERVISION_SCALE;
        return 0;
    }
    for (i = 0; i < sizeof JOINT_OUTPUTS / sizeof JOINT_OUTPUTS[0]; i++) {
        if (strcmp(v->base, JOINT_OUTPUTS[i].name) == 0) {
            b->type = JOINT_OUTPUTS[i].type; b->kind = VK_OUTPUT;
            b->ref = OUT_JOINT; b->offset = JOINT_OUTPUTS[i].offset;
            return 0;
        }
    }
    /* vcs build-fmu --integer-enum-copies: Integer copies of the enumeration outputs */
    if (strcmp(v->base, "joint_state_code") == 0) {
        b->type = VT_INT; b->kind = VK_OUTPUT;
        b->ref = OUT_JOINT; b->offset = offsetof(VcsJointOutput, joint_state);
        return 0;
    }
    if (strcmp(v->base, "adapt_state_code") == 0) {
        b->type = VT_INT; b->kind = VK_OUTPUT; b->ref = OUT_ADAPT_STATE;
        return 0;
    }
    if (strcmp(v->base, "collision_any") == 0) {
        b->type = VT_BOOL; b->kind = VK_OUTPUT; b->ref = OUT_COLLISION_ANY;
        return 0;
    }
    if (strcmp(v->base, "input_fault_any") == 0) {
        b->type = VT_BOOL; b->kind = VK_OUTPUT; b->ref = OUT_INPUT_FAULT_ANY;
        return 0;
    }
    if (strcmp(v->base, "envelope_standby") == 0) {
        b->type = VT_BOOL; b->kind = VK_OUTPUT; b->ref = OUT_ENVELOPE_STANDBY;
        return 0;
    }
    if (strcmp(v->base, "envelope_armed") == 0) {
        b->type = VT_BOOL; b->kind = VK_OUTPUT; b->ref = OUT_ENVELOPE_ARMED;
        return 0;
    }
    if (strcmp(v->base, "adapt_state") == 0) {
        b->type = VT_ENUM; b->kind = VK_OUTPUT; b->ref = OUT_ADAPT_STATE;
        return 0;
    }
    {
        int idx = vcs_param_index(v->base);
        const VcsParamInfo *info = vcs_param_info(idx);
        if (info == NULL) return -1;
        b->type = info->type == VCS_PARAM_REAL ? VT_REAL
                  : info->type == VCS_PARAM_BOOL ? VT_BOOL : VT_INT;
        b->kind = strcmp(v->base, "n_joints") == 0 ? VK_CONSTANT : VK_PARAM;
        b->ref = idx;
        if (!info->per_joint && v->count != 1) return -1;
        return 0;
    }
}

/* Element k of a Real variable. */
static double read_real(const VcsModel *m, const VcsBinding *b, int k) {
    const int32_t joint = b->first + k;
    double v = 0.0;
    switch (b->kind) {
    case VK_TIME: return m->time;
    case VK_INPUT: return b->ref == IN_MEASURED ? m->measured_current[joint]
                          : b->ref == IN_MODEL ? m->model_current[joint]
                                               : m->supervision_scale;
    case VK_OUTPUT:
        memcpy(&v, (const char *)vcs_sensor_output(m->core, joint) + b->offset, sizeof v);
        return v;
    case VK_PARAM:
    case VK_CONSTANT: (void)vcs_param_get_real(m->core, b->ref, joint, &v); return v;
    }
    return v;
}

/* Element k of an Integer, Boolean or Enumeration variable. */
static int32_t read_int(const VcsModel *m, const VcsBinding *b, int k) {
    const int32_t joint = b->first + k;
    int32_t v = 0;
    switch (b->kind) {
    case VK_TIME: return 0;
    case VK_INPUT: return b->ref == IN_ACKNOWLEDGE ? m->acknowledge : m->adapt_request;
    case VK_OUTPUT:
        switch ((VcsOutputRef)b->ref) {
        case OUT_JOINT:
            memcpy(&v, (const char *)vcs_sensor_output(m->core, joint) + b->offset, sizeof v);
            return v;
        case OUT_COLLISION_ANY: return vcs_sensor_collision_any(m->core);
        case OUT_INPUT_FAULT_ANY: return vcs_sensor_input_fault_any(m->core);
        case OUT_ENVELOPE_STANDBY: return vcs_sensor_envelope_standby(m->core);
        case OUT_ENVELOPE_ARMED: return vcs_sensor_envelope_armed(m->core);
        case OUT_ADAPT_STATE: return vcs_sensor_adapt_state(m->core);
        }
        return 0;
    case VK_PARAM:
    case VK_CONSTANT: (void)vcs_param_get_int(m->core, b->ref, joint, &v); return v;
    }
    return v;
}

/* Set element k of an input or a parameter (check_refs refused the others). */
static void write_real(VcsModel *m, const VcsBinding *b, int k, double v) {
    const int32_t joint = b->first + k;
    if (b->kind == VK_INPUT) {
        if (b->ref == IN_MEASURED)
            m->measured_current[joint] = v;
        else if (b->ref == IN_MODEL)
            m->model_current[joint] = v;
        else
            m->supervision_scale = v;
    } else if (b->kind == VK_PARAM) {
        (void)vcs_param_set_real(m->core, b->ref, joint, v);
    }
}

static void write_int(VcsModel *m, const VcsBinding *b, int k, int32_t v) {
    if (b->kind == VK_INPUT && b->ref == IN_ACKNOWLEDGE)
        m->acknowledge = v;
    else if (b->kind == VK_INPUT)
        m->adapt_request = v;
    else if (b->kind == VK_PARAM)
        (void)vcs_param_set_int(m->core, b->ref, b->first + k, v);
}

static void apply_start_values(VcsModel *m) {
    int i, k;
    for (i = 0; i < m->table.n_vars; i++) {
        VcsBinding *b = &m->bind[i];
        if (b->start < 0 || (b->kind != VK_INPUT && b->kind != VK_PARAM)) continue;
        for (k = 0; k < b->count; k++) {
            double v = m->table.starts[b->start + k];
            if (b->type == VT_REAL)
                write_real(m, b, k, v);
            else
                write_int(m, b, k, (int32_t)v);
        }
    }
}

static void *model_alloc(VcsModel *m, size_t size) { return m->alloc(m->mem_env, 1, size); }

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

VcsModel *vcs_model_new(const char *instance_name, const char *token, const char *resources,
                        VcsModelLogFn log, void *log_env, VcsAllocFn alloc, VcsFreeFn free_fn,
                        void *mem_env, int logging_on) {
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
    if (vcs_variables_read(resources, alloc, free_fn, mem_env, &tmp.table, err,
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
    vcs_sensor_set_logger(m->core, core_log, m);
    for (i = 0; i < m->table.n_vars; i++) {
        const VcsVariableInfo *v = &m->table.vars[i];
        if (v->vr != (uint32_t)i || bind_variable(v, n, &m->bind[i]) != 0) {
            vcs_model_log(m, VCS_ERROR, "logStatusError",
                          "instantiate: variable table entry %d (%s) does not fit the model", i,
                          v->base);
            model_release(m);
            return NULL;
        }
    }
    apply_start_values(m);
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

VcsStatus vcs_model_set_debug_logging(VcsModel *m, int on, size_t n, const char *const cats[]) {
    size_t i;
    if (!on) {
        m->log_events = 0;
        m->log_calls = 0;
        return VCS_OK;
    }
    if (n == 0) {
        m->log_events = 1;
        m->log_calls = 1;
        return VCS_OK;
    }
    if (cats == NULL) {
        vcs_model_log(m, VCS_ERROR, "logStatusError", "setDebugLogging: categories is NULL");
        return VCS_ERROR;
    }
    for (i = 0; i < n; i++) {
        const char *c = cats[i];
        if (c == NULL) {
            vcs_model_log(m, VCS_ERROR, "logStatusError", "setDebugLogging: category is NULL");
            return VCS_ERROR;
        }
        if (strcmp(c, "logEvents") == 0) m->log_events = 1;
        else if (strcmp(c, "logCalls") == 0) m->log_calls = 1;
        else if (strcmp(c, "logStatusWarning") != 0 && strcmp(c, "logStatusError") != 0) {
            vcs_model_log(m, VCS_ERROR, "logStatusError",
                          "setDebugLogging: unknown log category \"%s\" (known: logEvents,"
                          " logStatusWarning, logStatusError, logCalls)", c);
            return VCS_ERROR;
        }
    }
    return VCS_OK;
}

/* ------------------------------------------------------------------------ */
/* Modes                                                                    */
/* ------------------------------------------------------------------------ */

VcsStatus vcs_model_enter_initialization(VcsModel *m, double start_time) {
    if (not_allowed(m, "enterInitializationMode", VCS_MODE_INSTANTIATED)) return VCS_ERROR;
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
    if (not_allowed(m, "exitInitializationMode", VCS_MODE_INITIALIZATION)) return VCS_ERROR;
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

VcsStatus vcs_model_do_step(VcsModel *m, double t, double h) {
    double dt, ratio, n;
    int64_t samples;
    if (not_allowed(m, "doStep", VCS_MODE_STEP)) return VCS_ERROR;
    dt = core_dt(m);
    if (!(isfinite(t) && isfinite(h) && h > 0)) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "doStep: communication step size %g s must be positive and finite", h);
        return VCS_ERROR;
    }
    ratio = h / dt;
    n = nearbyint(ratio);
    if (n > VCS_MAX_STEP_SAMPLES && fabs(h - n * dt) <= 1e-6 * dt) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "doStep: communication step size %.17g s is %.3g samples, more than the"
                      " %.3g one step runs; use shorter steps", h, n, VCS_MAX_STEP_SAMPLES);
        return VCS_ERROR;
    }
    if (!(n >= 1 && n <= VCS_MAX_STEP_SAMPLES) || fabs(h - n * dt) > 1e-6 * dt) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "doStep: communication step size %.17g s is not a whole multiple of the"
                      " sample period dt = %.17g s (h/dt = %.9g); use a step of k*dt", h, dt,
                      ratio);
        return VCS_ERROR;
    }
    samples = (int64_t)n;
    {
        /* the two discrete inputs as the core's request bits, held over the step */
        const uint8_t req = (uint8_t)((m->adapt_request ? VCS_ADAPT_REQUEST : 0) |
                                      (m->acknowledge ? VCS_ACKNOWLEDGE : 0));
        vcs_sensor_run(m->core, samples, m->measured_current, m->model_current, &req,
                       &m->supervision_scale, 1, NULL);
    }
    m->time = t + h;
    return vcs_sensor_input_fault_any(m->core) ? VCS_WARNING : VCS_OK;
}

VcsStatus vcs_model_terminate(VcsModel *m) {
    if (not_allowed(m, "terminate", VCS_MODE_INITIALIZATION | VCS_MODE_STEP))
        return VCS_ERROR;
    m->mode = VCS_MODE_TERMINATED;
    return VCS_OK;
}

VcsStatus vcs_model_reset(VcsModel *m) {
    vcs_sensor_restore_defaults(m->core);
    apply_start_values(m);
    vcs_sensor_reset(m->core);
    m->time = 0.0;
    m->start_time = 0.0;
    m->step_k0 = 0;
    m->mode = VCS_MODE_INSTANTIATED;
    return VCS_OK;
}

/* ------------------------------------------------------------------------ */
/* Get and set                                                              */
/* ------------------------------------------------------------------------ */

static int kind_fits(VcsValueKind kind, VcsVarType type) {
    switch (kind) {
    case VCS_VALUE_FLOAT64: return type == VT_REAL;
#if FMI_VERSION == 2
    case VCS_VALUE_INT32: return type == VT_INT || type == VT_ENUM;
#else
    case VCS_VALUE_INT32: return type == VT_INT;
#endif
    case VCS_VALUE_INT64: return type == VT_ENUM;
    case VCS_VALUE_BOOL_INT:
    case VCS_VALUE_BOOL_U8: return type == VT_BOOL;
    }
    return 0;
}

static const char *KIND_NAMES[] = {"Float64/Real", "Int32/Integer", "Int64/Enumeration",
                                   "Boolean", "Boolean"};

/* Check the value references and the number of values before touching any. */
static int check_refs(VcsModel *m, const char *fn, VcsValueKind kind, const uint32_t vr[],
                      size_t n_vr, const void *values, size_t n_values, int setting) {
    size_t i, total = 0;
    if (n_vr == 0) return 0;
    if (vr == NULL || values == NULL) {
        vcs_model_log(m, VCS_ERROR, "logStatusError", "%s: null pointer for %s", fn,
                      vr == NULL ? "the value references" : "the values");
        return -1;
    }
    for (i = 0; i < n_vr; i++) {
        const VcsBinding *b;
        if (vr[i] >= (uint32_t)m->table.n_vars) {
            vcs_model_log(m, VCS_ERROR, "logStatusError", "%s: unknown value reference %u", fn,
                          (unsigned)vr[i]);
            return -1;
        }
        b = &m->bind[vr[i]];
        if (!kind_fits(kind, b->type)) {
            vcs_model_log(m, VCS_ERROR, "logStatusError",
                          "%s: variable %s (value reference %u) is not of type %s", fn,
                          m->table.vars[vr[i]].base, (unsigned)vr[i], KIND_NAMES[kind]);
            return -1;
        }
        if (setting) {
            if (b->kind == VK_OUTPUT || b->kind == VK_TIME || b->kind == VK_CONSTANT) {
                vcs_model_log(m, VCS_ERROR, "logStatusError",
                              "%s: variable %s (value reference %u) is %s and cannot be set",
                              fn, m->table.vars[vr[i]].base, (unsigned)vr[i],
                              b->kind == VK_OUTPUT ? "an output"
                              : b->kind == VK_TIME ? "the independent variable"
                              : "a constant (the FMU is built for its joints: vcs build-fmu"
                                " --joints)");
                return -1;
            }
            if (b->kind == VK_PARAM &&
                !(m->mode & (VCS_MODE_INSTANTIATED | VCS_MODE_INITIALIZATION))) {
                vcs_model_log(m, VCS_ERROR, "logStatusError",
                              "%s: parameter %s has variability fixed: set it before the end of"
                              " initialization", fn, m->table.vars[vr[i]].base);
                return -1;
            }
        }
        total += (size_t)b->count;
    }
    if (total != n_values) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "%s: %u values given, the variables have %u", fn, (unsigned)n_values,
                      (unsigned)total);
        return -1;
    }
    return 0;
}

VcsStatus vcs_model_get(VcsModel *m, VcsValueKind kind, const uint32_t vr[], size_t n_vr,
                        void *values, size_t n_values) {
    size_t i, at = 0;
    int k;
    if (not_allowed(m, "get", VCS_MODE_INITIALIZATION | VCS_MODE_STEP | VCS_MODE_TERMINATED |
                                   VCS_MODE_ERROR))
        return VCS_ERROR;
    if (check_refs(m, "get", kind, vr, n_vr, values, n_values, 0) != 0) return VCS_ERROR;
    /* in initialization mode the outputs follow the parameters (threshold = alpha
     * coll_bias0 ...): refresh them, unless a restored FMU state has run samples */
    if (m->mode == VCS_MODE_INITIALIZATION && vcs_sensor_sample_count(m->core) == 0)
        vcs_sensor_reset(m->core);
    for (i = 0; i < n_vr; i++) {
        const VcsBinding *b = &m->bind[vr[i]];
        for (k = 0; k < b->count; k++, at++) {
            switch (kind) {
            case VCS_VALUE_FLOAT64: ((double *)values)[at] = read_real(m, b, k); break;
            case VCS_VALUE_INT32: ((int32_t *)values)[at] = read_int(m, b, k); break;
            case VCS_VALUE_INT64: ((int64_t *)values)[at] = read_int(m, b, k); break;
            case VCS_VALUE_BOOL_INT: ((int *)values)[at] = read_int(m, b, k) != 0; break;
            case VCS_VALUE_BOOL_U8: ((uint8_t *)values)[at] = read_int(m, b, k) != 0; break;
            }
        }
    }
    return VCS_OK;
}

VcsStatus vcs_model_set(VcsModel *m, VcsValueKind kind, const uint32_t vr[], size_t n_vr,
                        const void *values, size_t n_values) {
    size_t i, at = 0;
    int k;
    if (not_allowed(m, "set", VCS_MODE_INSTANTIATED | VCS_MODE_INITIALIZATION | VCS_MODE_STEP))
        return VCS_ERROR;
    if (check_refs(m, "set", kind, vr, n_vr, values, n_values, 1) != 0) return VCS_ERROR;
    for (i = 0; i < n_vr; i++) {
        const VcsBinding *b = &m->bind[vr[i]];
        for (k = 0; k < b->count; k++, at++) {
            switch (kind) {
            case VCS_VALUE_FLOAT64: write_real(m, b, k, ((const double *)values)[at]); break;
            case VCS_VALUE_INT32: write_int(m, b, k, ((const int32_t *)values)[at]); break;
            case VCS_VALUE_INT64: {
                int64_t v = ((const int64_t *)values)[at];
                write_int(m, b, k, (v > INT32_MAX || v < INT32_MIN) ? -1 : (int32_t)v);
                break;
            }
            case VCS_VALUE_BOOL_INT:
                write_int(m, b, k, ((const int *)values)[at] != 0);
                break;
            case VCS_VALUE_BOOL_U8:
                write_int(m, b, k, ((const uint8_t *)values)[at] != 0);
                break;
            }
        }
    }
    return VCS_OK;
}

/* ------------------------------------------------------------------------ */
/* FMU state                                                                */
/* ------------------------------------------------------------------------ */

typedef struct {
    uint32_t magic;
    uint32_t n_joints;
    uint64_t size;       /* bytes of the whole state, header included */
    double start_time, time;
    int64_t step_k0;
    int32_t adapt_request;
    int32_t acknowledge;
    double supervision_scale;
} ModelStateHeader;
/* After the header: measured_current and model_current (n_joints doubles each), then the
 * core's state. */
#define CURRENTS_SIZE(m) (2 * (size_t)(m)->table.n_joints * sizeof(double))

#define STATE_MODES (VCS_MODE_INSTANTIATED | VCS_MODE_INITIALIZATION | VCS_MODE_STEP | \
                     VCS_MODE_TERMINATED)

/* The slot of a state this instance holds, -1 if it is not one (freed, another
 * instance's, or not a state at all). */
static int state_slot(const VcsModel *m, const void *state) {
    int i;
    if (state == NULL) return -1;
    for (i = 0; i < VCS_MAX_FMU_STATES; i++)
        if (m->states[i] == state) return i;
    return -1;
}

/* A new state buffer of `size` bytes, registered; NULL (logged) when none. */
static void *new_state(VcsModel *m, size_t size, const char *what) {
    int i;
    void *buf;
    for (i = 0; i < VCS_MAX_FMU_STATES && m->states[i] != NULL; i++) {}
    if (i == VCS_MAX_FMU_STATES) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "%s: this instance already holds %d FMU states; free some first", what,
                      VCS_MAX_FMU_STATES);
        return NULL;
    }
    buf = model_alloc(m, size);
    if (buf == NULL) {
        vcs_model_log(m, VCS_ERROR, "logStatusError", "%s: out of memory", what);
        return NULL;
    }
    m->states[i] = buf;
    return buf;
}

static void drop_state(VcsModel *m, int slot) {
    m->free(m->mem_env, m->states[slot]);
    m->states[slot] = NULL;
}

static VcsStatus not_ours(VcsModel *m, const char *what) {
    vcs_model_log(m, VCS_ERROR, "logStatusError",
                  "%s: not an FMU state of this instance (freed, or another instance's)", what);
    return VCS_ERROR;
}

VcsStatus vcs_model_get_state(VcsModel *m, void **state) {
    size_t core_size, size;
    ModelStateHeader h;
    unsigned char *buf;
    if (not_allowed(m, "getFMUState", STATE_MODES)) return VCS_ERROR;
    if (state == NULL) {
        vcs_model_log(m, VCS_ERROR, "logStatusError", "getFMUState: null pointer");
        return VCS_ERROR;
    }
    core_size = vcs_sensor_state_size(m->core);
    size = sizeof h + CURRENTS_SIZE(m) + core_size;
    if (*state != NULL) { /* FMI: overwrite a state given back by the master */
        ModelStateHeader old;
        int slot = state_slot(m, *state);
        if (slot < 0) return not_ours(m, "getFMUState");
        memcpy(&old, *state, sizeof old);
        if (old.size != size) {
            drop_state(m, slot);
            *state = NULL;
        }
    }
    buf = (unsigned char *)(*state != NULL ? *state : new_state(m, size, "getFMUState"));
    if (buf == NULL) return VCS_ERROR;
    memset(&h, 0, sizeof h);
    h.magic = VCS_FMUSTATE_MAGIC;
    h.n_joints = (uint32_t)m->table.n_joints;
    h.size = size;
    h.start_time = m->start_time;
    h.time = m->time;
    h.step_k0 = m->step_k0;
    h.adapt_request = m->adapt_request;
    h.acknowledge = m->acknowledge;
    h.supervision_scale = m->supervision_scale;
    memcpy(buf, &h, sizeof h);
    memcpy(buf + sizeof h, m->measured_current, CURRENTS_SIZE(m) / 2);
    memcpy(buf + sizeof h + CURRENTS_SIZE(m) / 2, m->model_current, CURRENTS_SIZE(m) / 2);
    if (vcs_sensor_state_get(m->core, buf + sizeof h + CURRENTS_SIZE(m), core_size)
        != core_size) {
        if (*state == NULL) drop_state(m, state_slot(m, buf));
        vcs_model_log(m, VCS_ERROR, "logStatusError", "getFMUState: core state failed");
        return VCS_ERROR;
    }
    *state = buf;
    return VCS_OK;
}

static int state_header(const VcsModel *m, const void *state, size_t limit,
                        ModelStateHeader *h) {
    if (state == NULL || limit < sizeof *h) return -1;
    memcpy(h, state, sizeof *h);
    if (h->magic != VCS_FMUSTATE_MAGIC || h->n_joints != (uint32_t)m->table.n_joints ||
        h->size < sizeof *h + CURRENTS_SIZE(m) || h->size > limit)
        return -1;
    return 0;
}

VcsStatus vcs_model_set_state(VcsModel *m, const void *state) {
    ModelStateHeader h;
    const unsigned char *buf = (const unsigned char *)state;
    if (not_allowed(m, "setFMUState", STATE_MODES)) return VCS_ERROR;
    if (state_slot(m, state) < 0) return not_ours(m, "setFMUState");
    if (state_header(m, state, (size_t)-1, &h) != 0 ||
        vcs_sensor_state_set(m->core, buf + sizeof h + CURRENTS_SIZE(m),
                             (size_t)h.size - sizeof h - CURRENTS_SIZE(m)) != 0) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "setFMUState: not a state of this FMU (or of another number of joints)");
        return VCS_ERROR;
    }
    m->start_time = h.start_time;
    m->time = h.time;
    m->step_k0 = h.step_k0;
    memcpy(m->measured_current, buf + sizeof h, CURRENTS_SIZE(m) / 2);
    memcpy(m->model_current, buf + sizeof h + CURRENTS_SIZE(m) / 2, CURRENTS_SIZE(m) / 2);
    m->adapt_request = h.adapt_request;
    m->acknowledge = h.acknowledge;
    m->supervision_scale = h.supervision_scale;
    return VCS_OK;
}

VcsStatus vcs_model_free_state(VcsModel *m, void **state) {
    int slot;
    if (state == NULL || *state == NULL) return VCS_OK;   /* FMI: freeing NULL is a no-op */
    slot = state_slot(m, *state);
    if (slot < 0) return not_ours(m, "freeFMUState");
    drop_state(m, slot);
    *state = NULL;
    return VCS_OK;
}

VcsStatus vcs_model_state_size(VcsModel *m, const void *state, size_t *size) {
    ModelStateHeader h;
    if (state_slot(m, state) < 0) return not_ours(m, "serializedFMUStateSize");
    if (size == NULL || state_header(m, state, (size_t)-1, &h) != 0) {
        vcs_model_log(m, VCS_ERROR, "logStatusError", "serializedFMUStateSize: bad state");
        return VCS_ERROR;
    }
    *size = (size_t)h.size;
    return VCS_OK;
}

VcsStatus vcs_model_serialize(VcsModel *m, const void *state, unsigned char *buf, size_t size) {
    ModelStateHeader h;
    if (state_slot(m, state) < 0) return not_ours(m, "serializeFMUState");
    if (buf == NULL || state_header(m, state, (size_t)-1, &h) != 0 || size < h.size) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "serializeFMUState: bad state or buffer too small");
        return VCS_ERROR;
    }
    memcpy(buf, state, (size_t)h.size);
    return VCS_OK;
}

VcsStatus vcs_model_deserialize(VcsModel *m, const unsigned char *buf, size_t size,
                                void **state) {
    ModelStateHeader h;
    void *copy;
    if (state == NULL || state_header(m, buf, size, &h) != 0 || h.size != size) {
        vcs_model_log(m, VCS_ERROR, "logStatusError",
                      "deserializeFMUState: not a serialised state of this FMU");
        return VCS_ERROR;
    }
    if (*state != NULL && state_slot(m, *state) < 0) return not_ours(m, "deserializeFMUState");
    copy = new_state(m, size, "deserializeFMUState");
    if (copy == NULL) return VCS_ERROR;
    memcpy(copy, buf, size);
    if (*state != NULL) drop_state(m, state_slot(m, *state));
    *state = copy;
    return VCS_OK;
}
