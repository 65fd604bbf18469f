/*
 * Virtual collision sensor, C core: the algorithm of vcs_fmu/sensor.py.
 *
 * Indri, Trapani, Lazzero, "Development of a Virtual Collision Sensor for
 * Industrial Robots", Sensors 2017, 17, 1148.  The Python module
 * vcs_fmu/sensor.py is the specification; the core performs the same
 * floating-point operations in the same order (compile with
 * -ffp-contract=off and without -ffast-math), and a back-to-back test keeps
 * the two equal.
 *
 * C99, no FMI types, no globals.  All memory of an instance comes from one
 * allocator call in vcs_sensor_new(); stepping never allocates.  The whole
 * state of an instance lives behind its opaque handle, so several instances
 * run side by side.
 *
 * The sources, one idea each (all of them make the core):
 *   vcs_params.c    the parameter table (names, types, defaults), its access
 *                   and its validation
 *   vcs_lowpass.c   the Butterworth design and the residue's noise ratio
 *   vcs_life.c      life cycle: allocation, configuration, reset
 *   vcs_sensor.c    one sample: the paper's steps
 *   vcs_adapt.c     its step 0, the sensitivity FSM and its services
 *   vcs_envelope.c  the cycle envelope, beyond the paper
 *   vcs_batch.c     many samples in one call, trace buffers, output access
 *   vcs_state.c     state serialisation
 *   vcs_internal.h  the private layout shared by these files
 */
#ifndef VCS_CORE_H
#define VCS_CORE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define VCS_CORE_VERSION 7
/* filter_order is 1..8, so at most 4 second-order sections. */
#define VCS_MAX_FILTER_ORDER 8
#define VCS_MAX_SECTIONS 4

/* Motion FSM states (Section 3.2, Figure 6); values as JointState in Python. */
typedef enum {
    VCS_STEADY = 0,
    VCS_MOVING = 1,
    VCS_REVERSING = 2,
    VCS_REVERSING_DM = 3,
    VCS_IMPULSE = 4
} VcsJointState;

/* Sensitivity FSM states (Section 4, Figure 10); values as AdaptState. */
typedef enum {
    VCS_IDLE = 0,
    VCS_INIT = 1,
    VCS_LEARNING = 2,
    VCS_ADAPT = 3
} VcsAdaptState;

/* Modes of the cycle envelope (OFF ... in vcs_fmu/envelope.py). */
typedef enum {
    VCS_ENV_OFF = 0,
    VCS_ENV_WAITING = 1,
    VCS_ENV_LEARNING = 2,
    VCS_ENV_ARMED = 3,
    VCS_ENV_STANDBY = 4
} VcsEnvelopeMode;

/* Bits of the adapt_request argument of vcs_sensor_step (and of each byte of
 * vcs_sensor_run's adapt_request): bit 0 AdaptReq, bit 1 acknowledge (its rising
 * edge after a stop says the latest flagged episode was no collision). */
#define VCS_ADAPT_REQUEST 1
#define VCS_ACKNOWLEDGE 2
/* Flagged visits of an episode the envelope records for an acknowledge. */
#define VCS_ACK_VISITS 256

/* Message levels of the log callback. */
typedef enum { VCS_LOG_EVENT = 0, VCS_LOG_WARNING = 1, VCS_LOG_ERROR = 2 } VcsLogLevel;

/* calloc-like allocator and its free, with a user environment pointer. */
typedef void *(*VcsAllocFn)(void *env, size_t count, size_t size);
typedef void (*VcsFreeFn)(void *env, void *ptr);
/* Receives events (collision onset, adaptation phases) and warnings (input
 * faults).  May be NULL.  Called only when something happens, never per
 * sample in normal operation. */
typedef void (*VcsLogFn)(void *env, VcsLogLevel level, const char *message);

/* One instance: opaque (its layout is private to the core). */
typedef struct VcsSensor VcsSensor;

/* What an instance is created for: its joints and the largest parameters it
 * can take, all memory allocated once for them.  alloc and free may be NULL
 * (then calloc and free). */
typedef struct {
    int32_t n_joints;          /* 1 .. 100000                                   */
    int32_t max_buffer_len;    /* largest us_buffer_len, 1 .. 1e6               */
    int32_t envelope_capacity; /* largest envelope_bins with cycle_envelope on,
                                  0 .. 1e6 (0: the envelope cannot be switched on) */
    VcsAllocFn alloc;
    VcsFreeFn free;
    void *mem_env;
} VcsCapacities;

/* A rejected parameter: field name as in SensorParams, joint (1-based, 0 for
 * a scalar field) and what is wrong.  Both strings are static. */
typedef struct {
    const char *field;
    int joint;
    const char *what;
} VcsParamError;

/* Outputs of the last sample of one joint, in the order of
 * vcs_fmu.signals.PER_JOINT_OUTPUTS (checked by tests/test_signals.py). */
typedef struct {
    double residue;         /* R_i, eq. (1), A              */
    double model_error;     /* m_err,i, eqs. (8)/(9), A     */
    double coll_bias;       /* Coll_bias,i, eq. (14), A     */
    double threshold;       /* S_coll,i, eqs. (4), (17), A  */
    double threshold_ident; /* S_Ident,i, eq. (12), A       */
    int32_t collision;      /* eq. (3) or an input fault    */
    int32_t joint_state;    /* VcsJointState                */
    int32_t input_fault;    /* NaN or Inf in this sample    */
    int32_t envelope_collision; /* the cycle envelope's test fired */
    int32_t envelope_tested;    /* the cycle envelope's test ran on this joint */
    int32_t cannot_see;     /* currents of another scale, or a sensitivity out of scale */
} VcsJointOutput;

/* Pointers to caller-owned arrays that vcs_sensor_run() fills, sample after
 * sample (row-major, T x n for per-joint signals, T for the others).  Any
 * pointer may be NULL: that signal is not stored.  In the order of
 * vcs_fmu.signals.OUTPUTS (checked by tests/test_signals.py). */
typedef struct {
    double *residue;
    double *model_error;
    double *coll_bias;
    double *threshold;
    double *threshold_ident;
    uint8_t *collision;
    uint8_t *collision_any;
    int8_t *joint_state;
    int8_t *adapt_state;
    uint8_t *input_fault;
    uint8_t *envelope_collision;
    uint8_t *envelope_tested;
    uint8_t *envelope_standby;
    uint8_t *envelope_armed;
    uint8_t *cannot_see;
} VcsTraceBuffers;

/* -- parameters (vcs_params.c): one table, names as SensorParams ------------- */

/* VCS_PARAM_BOOL is an int32_t 0 / 1. */
typedef enum { VCS_PARAM_REAL = 0, VCS_PARAM_INT = 1, VCS_PARAM_BOOL = 2 } VcsParamType;

typedef struct {
    const char *name;     /* the SensorParams field                   */
    VcsParamType type;
    int per_joint;        /* 1: one value per joint                   */
    double default_value; /* the SensorParams default (every joint's) */
} VcsParamInfo;

/* The parameters in the order of the SensorParams fields. */
int vcs_param_count(void);
const VcsParamInfo *vcs_param_info(int index);
/* Index of a parameter by name, or -1. */
int vcs_param_index(const char *name);

/* Parameter `index` of `sensor` for `joint` (0-based; ignored for a scalar
 * parameter), to be changed before vcs_sensor_configure().  _real for a
 * VCS_PARAM_REAL, _int for a VCS_PARAM_INT or VCS_PARAM_BOOL (stored as
 * given: the check of vcs_sensor_configure rejects a bool other than 0, 1).
 * Return 0, or -1 for a bad index, joint or type. */
int vcs_param_set_real(VcsSensor *sensor, int index, int32_t joint, double value);
int vcs_param_set_int(VcsSensor *sensor, int index, int32_t joint, int32_t value);
int vcs_param_get_real(const VcsSensor *sensor, int index, int32_t joint, double *value);
int vcs_param_get_int(const VcsSensor *sensor, int index, int32_t joint, int32_t *value);

/* Every parameter back to its default; the instance is then unconfigured. */
void vcs_sensor_restore_defaults(VcsSensor *sensor);

/* Butterworth low-pass as scipy.signal.butter(order, cutoff_hz, fs=1/dt,
 * output="sos"): rows (b0, b1, b2, a1, a2).  Returns the number of sections,
 * or -1 for an order outside 1..8 or a cut-off outside (0, Nyquist). */
int vcs_design_lowpass(int32_t order, double cutoff_hz, double dt,
                       double sos[VCS_MAX_SECTIONS][5]);

/* -- life cycle (vcs_life.c) -------------------------------------------------- */

/* Bytes one instance needs (the single allocation of vcs_sensor_new), 0 for
 * capacities out of range. */
size_t vcs_sensor_memory_size(const VcsCapacities *capacities);

/* A new instance with the default parameters, not yet configured.  NULL if a
 * capacity is out of range or the allocation fails. */
VcsSensor *vcs_sensor_new(const VcsCapacities *capacities);
void vcs_sensor_free(VcsSensor *sensor);
void vcs_sensor_set_logger(VcsSensor *sensor, VcsLogFn log, void *log_env);

/* Validate the parameters, derive the filter and sample counts and reset.
 * Returns 0, or -1 with *error set (error may be NULL); the instance then
 * stays unconfigured and refuses to step. */
int vcs_sensor_configure(VcsSensor *sensor, VcsParamError *error);

/* Return to the state after vcs_sensor_configure() (parameters kept). */
void vcs_sensor_reset(VcsSensor *sensor);

/* -- stepping ------------------------------------------------------------------- */

/* One sample: currents in A (n values each), adapt_request 0 or 1 (or with
 * VCS_ACKNOWLEDGE or-ed in: the acknowledge input high),
 * supervision_scale 1 for normal supervision (above 1 less sensitive: both
 * tests' thresholds times the scale; 0 or below muted; anything but 1 learns
 * nothing; NaN counts as 1).
 * Returns 0, or -1 if the instance is not configured or a pointer is NULL. */
int vcs_sensor_step(VcsSensor *sensor, const double *measured_current,
                    const double *model_current, int adapt_request,
                    double supervision_scale);

/* T samples in one call (vcs_batch.c): measured and model currents T x n
 * row-major, adapt_request T values (NULL: never; bits as for vcs_sensor_step),
 * supervision_scale T values
 * (NULL: 1 throughout), outputs stored into *out (NULL: none).  hold_inputs
 * != 0 uses row 0 of the inputs (and adapt_request[0], supervision_scale[0])
 * for every sample: the inputs held over a communication step.  Returns 0 or -1. */
int vcs_sensor_run(VcsSensor *sensor, int64_t T, const double *measured_current,
                   const double *model_current, const uint8_t *adapt_request,
                   const double *supervision_scale, int hold_inputs,
                   const VcsTraceBuffers *out);

/* -- outputs and status (vcs_batch.c) -------------------------------------------- */

/* Outputs of the last sample. */
const VcsJointOutput *vcs_sensor_output(const VcsSensor *sensor, int32_t joint);
/* Every output of the last sample as 11 n + 4 doubles: per joint (blocks of n)
 * residue, model_error, coll_bias, threshold, threshold_ident, collision,
 * joint_state, input_fault, envelope_collision, envelope_tested, cannot_see; then
 * collision_any, adapt_state, envelope_standby and envelope_armed (flags 0 / 1).
 * The layout of the Drake systems' `signals` port, vcs_fmu.signals.PACKED_OUTPUTS
 * (checked by tests/test_signals.py).  Returns 0 or -1. */
int vcs_sensor_outputs_packed(const VcsSensor *sensor, double *out);
int vcs_sensor_collision_any(const VcsSensor *sensor);
int vcs_sensor_input_fault_any(const VcsSensor *sensor);
int vcs_sensor_adapt_state(const VcsSensor *sensor);
int64_t vcs_sensor_sample_count(const VcsSensor *sensor);
/* Sample at which the Set service applied the learned sensitivity, or -1. */
int64_t vcs_sensor_set_sample(const VcsSensor *sensor);
/* Sample at which the learning time had passed (Set then waits for a
 * reliable estimate), or -1. */
int64_t vcs_sensor_learning_end_sample(const VcsSensor *sensor);
/* Sample of the last growth of any joint's Coll_Ident since Init (by more
 * than learning_growth_tol; the reliability test of the Set service). */
int64_t vcs_sensor_growth_sample(const VcsSensor *sensor);
/* 1 if the upper bound learning_max_s ended the last learning phase (Set applied
 * an estimate that was still growing), 0 if a reliable estimate did. */
int vcs_sensor_set_by_limit(const VcsSensor *sensor);
/* Coll_Ident of one joint, eq. (13), in A. */
double vcs_sensor_coll_ident(const VcsSensor *sensor, int32_t joint);
/* Mode of the cycle envelope (VcsEnvelopeMode) and its standby flag. */
int vcs_sensor_envelope_mode(const VcsSensor *sensor);
int vcs_sensor_envelope_standby(const VcsSensor *sensor);
int vcs_sensor_envelope_armed(const VcsSensor *sensor);

/* -- state serialisation (vcs_state.c) ------------------------------------------ */

/* Bytes of a serialised state (parameters and state, header included). */
size_t vcs_sensor_state_size(const VcsSensor *sensor);
/* Write the state into buf (size bytes).  Returns the bytes written or 0 if
 * size is too small or a pointer is NULL. */
size_t vcs_sensor_state_get(const VcsSensor *sensor, void *buf, size_t size);
/* Restore a state written by vcs_sensor_state_get of an instance with the
 * same n_joints and a capacity large enough.  Returns 0 or -1 (bad header,
 * size or content; the instance is then unchanged). */
int vcs_sensor_state_set(VcsSensor *sensor, const void *buf, size_t size);

#ifdef __cplusplus
}
#endif

#endif /* VCS_CORE_H */
