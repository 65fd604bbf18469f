/*
 * Virtual collision sensor, C core: the algorithm of vcs_fmu/sensor.py.
 *
 * Indri, Trapani, Lazzero, "Development of a Virtual Collision Sensor for
 * Industrial Robots", Sensors 2017, 17, 1148.  The Python module
 * vcs_fmu/sensor.py is the specification; this file performs the same
 * floating-point operations in the same order (compile with
 * -ffp-contract=off and without -ffast-math), and a back-to-back test keeps
 * the two equal.
 *
 * C99, no FMI types, no globals.  All memory of an instance comes from one
 * allocator call in vcs_sensor_new() / vcs_sensor_new_ex(); stepping never
 * allocates.  The whole
 * state of an instance lives in its VcsSensor, so several instances run side
 * by side.
 */
#ifndef VCS_CORE_H
#define VCS_CORE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define VCS_CORE_VERSION 3
/* filter_order is 1..8, so at most 4 second-order sections. */
#define VCS_MAX_FILTER_ORDER 8
#define VCS_MAX_SECTIONS 4
/* Samples of plain mean and variance at the start of the noise statistics
 * (sensor.py STAT_START_SAMPLES). */
#define VCS_STAT_START_SAMPLES 50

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

/* Message levels of the log callback. */
typedef enum { VCS_LOG_EVENT = 0, VCS_LOG_WARNING = 1, VCS_LOG_ERROR = 2 } VcsLogLevel;

/* calloc-like allocator and its free, with a user environment pointer. */
typedef void *(*VcsAllocFn)(void *env, size_t count, size_t size);
typedef void (*VcsFreeFn)(void *env, void *ptr);
/* Receives events (collision onset, adaptation phases) and warnings (input
 * faults).  May be NULL.  Called only when something happens, never per
 * sample in normal operation. */
typedef void (*VcsLogFn)(void *env, VcsLogLevel level, const char *message);

/* Per-joint parameters (fields of SensorParams listed in PER_JOINT_FIELDS). */
typedef struct {
    double steady_rate_limit;  /* A/s   */
    double steady_accel_limit; /* A/s^2 */
    double noise_floor;        /* A/s   */
    double coll_bias0;         /* A     */
    double coll_bias_min;      /* A     */
    double envelope_match_tol; /* A     */
} VcsJointParams;

/* Scalar parameters: the other fields of SensorParams, same names. */
typedef struct {
    int32_t n_joints;
    double dt;                 /* s  */
    double filter_cutoff_hz;   /* Hz */
    int32_t filter_order;
    double noise_tau_s;        /* s  */
    double noise_k;
    double impulse_k;
    double steady_entry_ratio;
    double unsafe_min_dwell_s; /* s  */
    double ts_steady_s;        /* s  */
    double delta;
    int32_t us_buffer_len;
    double alpha;
    double noise_bias_k;
    double tau_a_s;            /* s  */
    double learning_time_s;    /* s  */
    int32_t learning_cycles;
    double cycle_period_s;     /* s  */
    double learning_growth_tol;
    double learning_stable_s;  /* s  */
    /* the cycle envelope, beyond the paper (vcs_fmu/envelope.py) */
    int32_t cycle_envelope;    /* 0 / 1 */
    double envelope_bin_s;     /* s  */
    int32_t envelope_bins;
    double envelope_quiet_s;   /* s  */
    double envelope_margin;    /* fraction of coll_bias0 */
    double envelope_tau_s;     /* s  */
} VcsParams;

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
} VcsJointOutput;

/* State of one joint: the fields of _Joint in sensor.py, same names. */
typedef struct {
    int32_t init;
    double zi[2 * VCS_MAX_SECTIONS]; /* filter state of I    */
    double zm[2 * VCS_MAX_SECTIONS]; /* filter state of I_DM */
    double yi, ym, di, dm;
    double mu, var;
    int32_t trend_i, trend_dm, last_changed_i, state;
    double r_prev, ss_rt, ss_max, ss_sum;
    int64_t ss_n;
    double m_ss;
    double us_max;
    int32_t buf_pos, buf_n;
    double sum_err, sum_dev;
    double m_err, c_ident, c0, c_target;
    int64_t adapt_count;            /* t_adapt = adapt_count dt (eq. 14) */
    double m_us;                    /* unsteady m_err of the samples before (eq. 9) */
    int64_t unsafe_n;               /* samples in the current unsafe episode */
    double g_ref;                   /* max(Coll_Ident, coll_bias_min) at its last growth */
    int64_t n_stat;                 /* samples the noise statistics learned from */
    double var_ss;                  /* variance of e in the steady state only */
    int64_t n_ss;                   /* samples var_ss learned from */
    double o_res, o_cb, o_thr, o_thri;
    VcsJointOutput out;             /* outputs of the last sample */
} VcsJoint;

/* What steps 8 to 10 of a sample take from its steps 1 to 7, per joint (the
 * list `later` of VirtualCollisionSensor._update): scratch of one sample, not
 * state.  t_*: the unsteady estimator as it was before a moving sample entered
 * it in step 4 (`taken`), restored if the envelope flags that sample. */
typedef struct {
    double r_abs, m_err, cb, thr, thri, dev, band;
    int32_t tested, push, state, taken;
    double t_us_max, t_sum_err, t_sum_dev, t_buf_err, t_buf_dev, t_m_us;
    int32_t t_buf_pos, t_buf_n;
} VcsJointScratch;

/* Modes of the cycle envelope (OFF ... in vcs_fmu/envelope.py). */
typedef enum {
    VCS_ENV_OFF = 0,
    VCS_ENV_WAITING = 1,
    VCS_ENV_LEARNING = 2,
    VCS_ENV_ARMED = 3,
    VCS_ENV_STANDBY = 4
} VcsEnvelopeMode;

/* Scalar state of the cycle envelope (EnvelopeState in vcs_fmu/envelope.py,
 * same names).  Its arrays live in the instance's single allocation:
 * per joint yp, dp, vlo, vhi; per bin and joint rlo, rhi, lo, hi (bin-major);
 * per bin seg_first, seg_nb.  Memory: 32 bytes per bin of capacity and joint,
 * plus 8 bytes per bin, plus 32 bytes per joint. */
typedef struct {
    int32_t mode;               /* VcsEnvelopeMode             */
    int32_t started;
    int64_t quiet;
    int64_t t_pos;
    int32_t t_bin;
    int32_t frozen;
    int32_t in_seg;
    int32_t n_occ;
    int32_t used;
    int32_t overflow;           /* the recording is full (learning goes on) */
    int32_t n_seg;
    int32_t cur;
    int32_t n_late;             /* move starts since the recording filled */
    int32_t v_bin;              /* bin of the visit in progress (-1: none) */
    int32_t v_spoiled;          /* a sample of that visit was flagged */
    int32_t pad;
} VcsEnvelope;

/* One instance.  Treat as opaque outside vcs_core.c; the layout is public
 * only so that the struct can be inspected in a debugger. */
typedef struct {
    /* memory */
    VcsAllocFn alloc;
    VcsFreeFn free;
    void *mem_env;
    VcsLogFn log;
    void *log_env;
    int32_t n_joints;           /* fixed at creation            */
    int32_t buffer_capacity;    /* largest us_buffer_len        */
    /* parameters */
    VcsParams params;
    VcsJointParams *jparams;    /* n_joints entries             */
    int32_t configured;         /* vcs_sensor_configure passed  */
    /* derived from the parameters by vcs_sensor_configure */
    int32_t n_sections;
    double sos[VCS_MAX_SECTIONS][5]; /* b0, b1, b2, a1, a2      */
    int64_t ts_steady_samples;
    int64_t learning_samples;
    int64_t unsafe_dwell_samples;
    int64_t learning_stable_samples;
    double noise_ratio;         /* sigma_R / sigma_dR/dt of the low-pass, s */
    /* state of the sensitivity FSM and the clock */
    int32_t adapt_state;
    int32_t req_prev;
    int64_t learn_count;
    int32_t adapt_active;
    int64_t k;                  /* samples processed            */
    int64_t set_sample;         /* sample of the Set service, -1 */
    int64_t learn_end_sample;   /* sample the learning time passed, -1 */
    int64_t growth_sample;      /* last growth of any Coll_Ident since Init */
    int32_t collision_any;
    int32_t input_fault_any;
    /* per-joint state */
    VcsJoint *joints;           /* n_joints entries             */
    double *buf_err;            /* n_joints x buffer_capacity   */
    double *buf_dev;            /* n_joints x buffer_capacity   */
    /* the cycle envelope, beyond the paper */
    int32_t envelope_capacity;  /* largest envelope_bins        */
    int64_t envelope_bin_samples;
    int64_t envelope_quiet_samples;
    int32_t envelope_standby;   /* output: mode is STANDBY      */
    VcsEnvelope env;
    double *env_yp, *env_dp;    /* n_joints each                */
    double *env_vlo, *env_vhi;  /* n_joints each: R over the visit */
    double *env_rlo, *env_rhi;  /* envelope_capacity x n_joints  */
    double *env_lo, *env_hi;    /* envelope_capacity x n_joints  */
    int32_t *env_seg_first, *env_seg_nb; /* envelope_capacity    */
    VcsJointScratch *scratch;   /* n_joints entries: one sample's, not state */
} VcsSensor;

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
    uint8_t *envelope_standby;
} VcsTraceBuffers;

/* -- parameters ---------------------------------------------------------- */

/* The defaults of SensorParams for n joints. */
void vcs_params_default(VcsParams *params, VcsJointParams *joint_params, int32_t n_joints);

/* Check every rule of SensorParams._validate (and the capacity of this
 * instance).  Returns 0 and leaves *error untouched when all is well, or -1
 * with *error naming the first bad field. */
int vcs_params_check(const VcsParams *params, const VcsJointParams *joint_params,
                     int32_t buffer_capacity, VcsParamError *error);

/* Butterworth low-pass as scipy.signal.butter(order, cutoff_hz, fs=1/dt,
 * output="sos"): rows (b0, b1, b2, a1, a2).  Returns the number of sections,
 * or -1 for an order outside 1..8 or a cut-off outside (0, Nyquist). */
int vcs_design_lowpass(int32_t order, double cutoff_hz, double dt,
                       double sos[VCS_MAX_SECTIONS][5]);

/* -- life cycle ----------------------------------------------------------- */

/* Bytes one instance needs (the single allocation of vcs_sensor_new). */
size_t vcs_sensor_memory_size(int32_t n_joints, int32_t buffer_capacity);
/* The same with room for a cycle envelope of envelope_capacity bins. */
size_t vcs_sensor_memory_size_ex(int32_t n_joints, int32_t buffer_capacity,
                                 int32_t envelope_capacity);

/* A new instance with the default parameters, not yet configured.  alloc and
 * free may be NULL (then calloc and free).  NULL if n_joints < 1,
 * buffer_capacity < 1 or the allocation fails. */
VcsSensor *vcs_sensor_new(int32_t n_joints, int32_t buffer_capacity, VcsAllocFn alloc,
                          VcsFreeFn free_fn, void *mem_env);
/* vcs_sensor_new with room for a cycle envelope of up to envelope_capacity
 * bins (0: the envelope cannot be switched on; vcs_sensor_new gives 0). */
VcsSensor *vcs_sensor_new_ex(int32_t n_joints, int32_t buffer_capacity,
                             int32_t envelope_capacity, VcsAllocFn alloc, VcsFreeFn free_fn,
                             void *mem_env);
void vcs_sensor_free(VcsSensor *sensor);
void vcs_sensor_set_logger(VcsSensor *sensor, VcsLogFn log, void *log_env);

/* The parameters, to be changed before vcs_sensor_configure(). */
VcsParams *vcs_sensor_params(VcsSensor *sensor);
VcsJointParams *vcs_sensor_joint_params(VcsSensor *sensor, int32_t joint);

/* Validate the parameters, derive the filter and sample counts and reset.
 * Returns 0, or -1 with *error set (error may be NULL); the instance then
 * stays unconfigured and refuses to step. */
int vcs_sensor_configure(VcsSensor *sensor, VcsParamError *error);

/* Return to the state after vcs_sensor_configure() (parameters kept). */
void vcs_sensor_reset(VcsSensor *sensor);

/* -- stepping --------------------------------------------------------------- */

/* One sample: currents in A (n values each), adapt_request 0 or 1.
 * Returns 0, or -1 if the instance is not configured or a pointer is NULL. */
int vcs_sensor_step(VcsSensor *sensor, const double *measured_current,
                    const double *model_current, int adapt_request);

/* T samples in one call: measured and model currents T x n row-major,
 * adapt_request T values (NULL: never), outputs stored into *out (NULL: none).
 * hold_inputs != 0 uses row 0 of the inputs (and adapt_request[0]) for every
 * sample: the inputs held over a communication step.  Returns 0 or -1. */
int vcs_sensor_run(VcsSensor *sensor, int64_t T, const double *measured_current,
                   const double *model_current, const uint8_t *adapt_request,
                   int hold_inputs, const VcsTraceBuffers *out);

/* Outputs of the last sample. */
const VcsJointOutput *vcs_sensor_output(const VcsSensor *sensor, int32_t joint);
/* Every output of the last sample as 9 n + 3 doubles: per joint (blocks of n)
 * residue, model_error, coll_bias, threshold, threshold_ident, collision,
 * joint_state, input_fault, envelope_collision; then collision_any, adapt_state
 * and envelope_standby (flags 0 / 1).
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
/* Coll_Ident of one joint, eq. (13), in A. */
double vcs_sensor_coll_ident(const VcsSensor *sensor, int32_t joint);
/* Mode of the cycle envelope (VcsEnvelopeMode) and its standby flag. */
int vcs_sensor_envelope_mode(const VcsSensor *sensor);
int vcs_sensor_envelope_standby(const VcsSensor *sensor);

/* -- state serialisation ------------------------------------------------------ */

/* Bytes of a serialised state (parameters and state, header included). */
size_t vcs_sensor_state_size(const VcsSensor *sensor);
/* Write the state into buf (size bytes).  Returns the bytes written or 0 if
 * size is too small or a pointer is NULL. */
size_t vcs_sensor_state_get(const VcsSensor *sensor, void *buf, size_t size);
/* Restore a state written by vcs_sensor_state_get of an instance with the
 * same n_joints and a capacity large enough.  Returns 0 or -1 (bad header,
 * size or content; the instance is then unchanged). */
int vcs_sensor_state_set(VcsSensor *sensor, const void *buf, size_t size);

/* -- parameter table (names as SensorParams, for generic access) ------------ */

/* VCS_PARAM_BOOL is stored as int32_t 0 / 1. */
typedef enum { VCS_PARAM_REAL = 0, VCS_PARAM_INT = 1, VCS_PARAM_BOOL = 2 } VcsParamType;

typedef struct {
    const char *name;
    VcsParamType type;
    int per_joint;        /* 1: in VcsJointParams, else in VcsParams */
    size_t offset;        /* offsetof into that struct                */
} VcsParamInfo;

int vcs_param_count(void);
const VcsParamInfo *vcs_param_info(int index);
/* Index of a parameter by name, or -1. */
int vcs_param_index(const char *name);
/* Address of parameter `index` of `sensor` for joint (0-based; ignored for a
 * scalar parameter).  NULL for a bad index or joint. */
void *vcs_sensor_param_address(VcsSensor *sensor, int index, int32_t joint);

#ifdef __cplusplus
}
#endif

#endif /* VCS_CORE_H */
