/*
 * The model behind the FMI wrappers: variables by value reference, the FMU's
 * modes, the communication step, the FMU state and the log.  Shared by
 * fmi2_functions.c and fmi3_functions.c (one of the two is compiled, chosen by
 * FMI_VERSION in the generated vcs_variables.h).  No FMI header is included
 * here or in vcs_core: the wrappers translate FMI types to these.
 */
#ifndef VCS_MODEL_H
#define VCS_MODEL_H

#include <stddef.h>
#include <stdint.h>

#include "vcs_core.h"
#include "vcs_variables.h"

#ifndef FMI_VERSION
#error "FMI_VERSION must be defined (vcs_variables.h, written by fmu_build)"
#endif

/* Statuses, in the order of fmi2Status / fmi3Status. */
typedef enum {
    VCS_OK = 0,
    VCS_WARNING = 1,
    VCS_DISCARD = 2,
    VCS_ERROR = 3,
    VCS_FATAL = 4
} VcsStatus;

/* Modes of the FMI state machine (co-simulation). */
typedef enum {
    VCS_MODE_INSTANTIATED = 1,
    VCS_MODE_INITIALIZATION = 2,
    VCS_MODE_STEP = 4,
    VCS_MODE_TERMINATED = 8,
    VCS_MODE_ERROR = 16
} VcsMode;

/* Value kinds the wrappers pass (the C type of the values array). */
typedef enum {
    VCS_VALUE_FLOAT64 = 0, /* double                        */
    VCS_VALUE_INT32 = 1,   /* int32_t: Integer / Int32      */
    VCS_VALUE_INT64 = 2,   /* int64_t: FMI 3 Enumeration    */
    VCS_VALUE_BOOL_INT = 3,/* int: fmi2Boolean              */
    VCS_VALUE_BOOL_U8 = 4  /* bool / uint8_t: fmi3Boolean   */
} VcsValueKind;

/* Log sink: status, category (one of the LogCategories) and the message. */
typedef void (*VcsModelLogFn)(void *env, const char *instance_name, VcsStatus status,
                              const char *category, const char *message);

/* One row of the variable table (read from resources/vcs_variables.txt). */
#define VCS_MAX_NAME 64
typedef struct {
    uint32_t vr;
    char base[VCS_MAX_NAME]; /* signal or parameter name             */
    int32_t first;      /* 0-based first joint                       */
    int32_t count;      /* elements: 1, or n for FMI 3 arrays        */
    int32_t start;      /* index into the start values, -1: none     */
} VcsVariableInfo;

/* The variable table of an FMU (vcs_variables_file.c). */
typedef struct {
    char token[64];
    uint64_t digest;        /* FNV-1a of the table after its token line (the token's
                               last group carries its low 48 bits)            */
    int32_t n_joints, buffer_capacity, envelope_capacity;
    int32_t n_vars, n_starts;
    VcsVariableInfo *vars;  /* n_vars rows, row i of value reference i */
    double *starts;
} VcsVariableTable;

/* Read resources/vcs_variables.txt: 0, or -1 with the reason in err.  resources: the
 * resources folder as a file: URI (FMI 2 fmuResourceLocation, percent escapes decoded)
 * when is_uri, else a native path taken as it is (FMI 3 resourcePath). */
int vcs_variables_read(const char *resources, int is_uri, VcsAllocFn alloc, VcsFreeFn free_fn,
                       void *mem_env, VcsVariableTable *table, char *err, size_t err_len);
void vcs_variables_free(VcsVariableTable *table, VcsFreeFn free_fn, void *mem_env);

/* FMU states one instance holds at once (getFMUState / deSerializeFMUState). */
#define VCS_MAX_FMU_STATES 64
/* The longest communication step, in samples: a step runs every sample, so a
 * step of 1e12 s would not return; 1e8 samples is a day at 1 kHz. */
#define VCS_MAX_STEP_SAMPLES 1.0e8

/* Where a variable lives, resolved once at instantiation. */
typedef enum { VT_REAL, VT_INT, VT_BOOL, VT_ENUM } VcsVarType;
/* VK_CONSTANT: n_joints, the structural constant the FMU is built for (read-only) */
typedef enum { VK_TIME, VK_INPUT, VK_OUTPUT, VK_PARAM, VK_CONSTANT } VcsVarKind;

/* A variable: the model's own inputs, or the core's parameters and outputs
 * reached through the functions of vcs_core.h (never its memory). */
typedef struct {
    VcsVarType type;
    VcsVarKind kind;
    int32_t ref;        /* VK_INPUT: VcsInputRef; VK_PARAM, VK_CONSTANT: parameter
                           index; VK_OUTPUT: VcsOutputRef                           */
    size_t offset;      /* VK_OUTPUT of a joint: offsetof in VcsJointOutput          */
    int32_t first;      /* 0-based first joint                                       */
    int32_t count;
    int32_t start;
    int32_t per_joint;  /* 1: one element per joint (all rows of the name: n in all)  */
} VcsBinding;

typedef struct {
    uint32_t magic;
    char instance_name[128];
    VcsModelLogFn log;
    void *log_env;
    VcsAllocFn alloc;
    VcsFreeFn free;
    void *mem_env;
    int log_events;     /* category logEvents enabled  */
    int log_calls;      /* category logCalls enabled   */
    VcsMode mode;
    double start_time;
    double time;        /* the communication point the FMU reached     */
    int stop_time_defined;
    double stop_time;   /* the experiment's stop time, if defined      */
    int64_t step_k0;    /* sample count at exit of initialization */
    VcsVariableTable table;     /* joints, variables, start values (resources) */
    double *measured_current;   /* n_joints each, allocated at instantiation */
    double *model_current;
    int32_t adapt_request;
    int32_t acknowledge;
    double supervision_scale;
    VcsSensor *core;
    /* The FMU states this instance handed out and has not freed: a state is
     * looked up here before it is read, so a freed state or another instance's
     * is refused, never dereferenced. */
    void *states[VCS_MAX_FMU_STATES];
    int param_dt;       /* index of dt in the core's parameter table       */
    int param_n_joints; /* index of n_joints                               */
    VcsBinding *bind;           /* table.n_vars, by value reference    */
    uint64_t blind_logged;      /* joints (the first 64) whose cannot_see was logged */
} VcsModel;

/* Instantiate: NULL on failure (then reported through log if possible).
 * resources: the FMU's resources folder, a file: URI when resources_is_uri (FMI 2), else
 * a native path (FMI 3); its variable table resources/vcs_variables.txt says the joints,
 * the variables and their start values, and must be the one the model description (the
 * token) was built with. */
VcsModel *vcs_model_new(const char *instance_name, const char *token, const char *resources,
                        int resources_is_uri, VcsModelLogFn log,
                        void *log_env, VcsAllocFn alloc, VcsFreeFn free_fn, void *mem_env,
                        int logging_on);
void vcs_model_free(VcsModel *m);

VcsStatus vcs_model_set_debug_logging(VcsModel *m, int logging_on, size_t n_categories,
                                      const char *const categories[]);
/* The experiment (FMI 2 setupExperiment, FMI 3 enterInitializationMode's arguments):
 * its start time and, when stop_defined, the stop time no step may pass. */
VcsStatus vcs_model_setup_experiment(VcsModel *m, double start_time, int stop_defined,
                                     double stop_time);
VcsStatus vcs_model_enter_initialization(VcsModel *m, double start_time);
/* One communication step from t (the time the FMU reached) to t + h: runs every sample
 * of the sample clock start + k dt that lies in [t, t + h), inputs held. */
VcsStatus vcs_model_exit_initialization(VcsModel *m);
VcsStatus vcs_model_do_step(VcsModel *m, double t, double h);
VcsStatus vcs_model_terminate(VcsModel *m);
VcsStatus vcs_model_reset(VcsModel *m);

VcsStatus vcs_model_get(VcsModel *m, VcsValueKind kind, const uint32_t vr[], size_t n_vr,
                        void *values, size_t n_values);
VcsStatus vcs_model_set(VcsModel *m, VcsValueKind kind, const uint32_t vr[], size_t n_vr,
                        const void *values, size_t n_values);

/* FMU state: an opaque copy made with the instance's allocator. */
VcsStatus vcs_model_get_state(VcsModel *m, void **state);
VcsStatus vcs_model_set_state(VcsModel *m, const void *state);
VcsStatus vcs_model_free_state(VcsModel *m, void **state);
VcsStatus vcs_model_state_size(VcsModel *m, const void *state, size_t *size);
VcsStatus vcs_model_serialize(VcsModel *m, const void *state, unsigned char *buf, size_t size);
VcsStatus vcs_model_deserialize(VcsModel *m, const unsigned char *buf, size_t size,
                                void **state);

/* Report an error or a message (category chosen from the status). */
void vcs_model_log(VcsModel *m, VcsStatus status, const char *category, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;

/* Nonzero if m is a live instance (NULL and foreign pointers give 0). */
int vcs_model_valid(const VcsModel *m);

#endif /* VCS_MODEL_H */
