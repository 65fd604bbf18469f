/*
 * What the model's sources share beyond vcs_model.h (private to fmu_build/csrc):
 *
 *   vcs_model_log.c        the log, its categories, calls refused in the wrong mode
 *   vcs_model_variables.c  the variable table bound to the model and the core; get, set
 *   vcs_model_modes.c      instantiation, the modes, the communication step, reset, free
 *   vcs_model_fmu_state.c  the FMU states an instance hands out
 *
 * As in modelica/Reference-FMUs, the generic FMI machine (modes, step, state) is apart
 * from what the sensor's variables are.
 */
#ifndef VCS_MODEL_INTERNAL_H
#define VCS_MODEL_INTERNAL_H

#include "vcs_model.h"

#define VCS_MODEL_MAGIC 0x564d4f44u  /* "VMOD" */

/* The core's messages (events, input-fault warnings) into the model's log. */
void vcs_model_core_log(void *env, VcsLogLevel level, const char *message);
/* Nonzero (and an error logged) if the instance's mode is not one of mask. */
int vcs_model_not_allowed(VcsModel *m, const char *fn, int mask);

/* Bind a row of the variable table: 0, or -1 if the row names no variable of the
 * model or does not fit the joints. */
int vcs_model_bind(const VcsVariableInfo *v, int32_t n_joints, VcsBinding *b);
/* The table as a whole: every variable's rows hold each of its elements once, in
 * order (n_joints for a per-joint variable, 1 otherwise): 0, or -1 with why in err. */
int vcs_model_check_table(const VcsModel *m, char *err, size_t err_len);
/* Write the table's start values into the inputs and the parameters. */
void vcs_model_apply_starts(VcsModel *m);

/* size bytes, zeroed, from the instance's allocator (NULL when none). */
void *vcs_model_alloc(VcsModel *m, size_t size);

#endif /* VCS_MODEL_INTERNAL_H */
