/*
 * The model's variables (see vcs_model.h): each row of the variable table bound to
 * an input of the model or to a parameter or an output of the core, read, written,
 * given its start value, and the get and set calls that reach them by value reference.
 */
#include "vcs_model_internal.h"

#include <stdio.h>
#include <string.h>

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
    {"cannot_see", VT_BOOL, offsetof(VcsJointOutput, cannot_see)},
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

int vcs_model_bind(const VcsVariableInfo *v, int32_t n_joints, VcsBinding *b) {
    size_t i;
    b->count = v->count;
    b->start = v->start;
    b->first = v->first;
    b->ref = 0;
    b->offset = 0;
    b->per_joint = 0;
    if (v->first < 0 || v->count < 1 || v->first + v->count > n_joints) return -1;
    if (strcmp(v->base, "time") == 0) {
        b->type = VT_REAL; b->kind = VK_TIME;
        return 0;
    }
    if (strcmp(v->base, "measured_current") == 0 || strcmp(v->base, "model_current") == 0) {
        b->type = VT_REAL; b->kind = VK_INPUT; b->per_joint = 1;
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
            b->type = JOINT_OUTPUTS[i].type; b->kind = VK_OUTPUT; b->per_joint = 1;
            b->ref = OUT_JOINT; b->offset = JOINT_OUTPUTS[i].offset;
            return 0;
        }
    }
    /* vcs build-fmu --integer-enum-copies: Integer copies of the enumeration outputs */
    if (strcmp(v->base, "joint_state_code") == 0) {
        b->type = VT_INT; b->kind = VK_OUTPUT; b->per_joint = 1;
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
        b->per_joint = info->per_joint ? 1 : 0;
        if (!info->per_joint && v->count != 1) return -1;
        return 0;
    }
}

int vcs_model_check_table(const VcsModel *m, char *err, size_t err_len) {
    int32_t i, j;
    const VcsVariableTable *t = &m->table;
    for (i = 0; i < t->n_vars; i++) {
        const char *name = t->vars[i].base;
        int32_t want = m->bind[i].per_joint ? t->n_joints : 1, next = 0;
        for (j = 0; j < i && strcmp(t->vars[j].base, name) != 0; j++) {}
        if (j < i) continue;                  /* the name's rows were checked at row j */
        for (j = i; j < t->n_vars; j++) {
            if (strcmp(t->vars[j].base, name) != 0) continue;
            if (t->vars[j].first != next) {
                snprintf(err, err_len, "the rows of %s repeat or skip an element", name);
                return -1;
            }
            next += t->vars[j].count;
        }
        if (next != want) {
            snprintf(err, err_len, "%s has %d element(s), the table's n_joints is %d", name,
                     (int)next, (int)t->n_joints);
            return -1;
        }
    }
    return 0;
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

void vcs_model_apply_starts(VcsModel *m) {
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
    if (vcs_model_not_allowed(m, "get", VCS_MODE_INITIALIZATION | VCS_MODE_STEP | VCS_MODE_TERMINATED |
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
    if (vcs_model_not_allowed(m, "set", VCS_MODE_INSTANTIATED | VCS_MODE_INITIALIZATION | VCS_MODE_STEP))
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
