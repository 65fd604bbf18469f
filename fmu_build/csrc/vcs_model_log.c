/*
 * The model's log (see vcs_model.h): categories, the messages of the core, calls
 * refused in the wrong mode, and setDebugLogging.
 */
#include "vcs_model_internal.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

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
void vcs_model_core_log(void *env, VcsLogLevel level, const char *message) {
    VcsModel *m = (VcsModel *)env;
    if (level == VCS_LOG_EVENT)
        vcs_model_log(m, VCS_OK, "logEvents", "%s", message);
    else if (level == VCS_LOG_WARNING)
        vcs_model_log(m, VCS_WARNING, "logStatusWarning", "%s", message);
    else
        vcs_model_log(m, VCS_ERROR, "logStatusError", "%s", message);
}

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
int vcs_model_not_allowed(VcsModel *m, const char *fn, int mask) {
    if ((int)m->mode & mask) return 0;
    vcs_model_log(m, VCS_ERROR, "logStatusError", "%s: not allowed in %s", fn,
                  mode_name(m->mode));
    return 1;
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
