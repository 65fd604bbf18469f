/*
 * FMU states (see vcs_model.h): the copies an instance hands out, kept in its registry
 * so that a freed state or another instance's is refused, never dereferenced; their
 * serialised form is the copy itself.
 */
#include "vcs_model_internal.h"

#include <string.h>

#define VCS_FMUSTATE_MAGIC 0x56535433u /* "VST3": the currents follow the header */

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
    buf = vcs_model_alloc(m, size);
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
    if (vcs_model_not_allowed(m, "getFMUState", STATE_MODES)) return VCS_ERROR;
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
    if (vcs_model_not_allowed(m, "setFMUState", STATE_MODES)) return VCS_ERROR;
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
