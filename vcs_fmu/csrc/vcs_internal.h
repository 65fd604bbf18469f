/*
 * The private layout of the C core, shared by its sources (see vcs_core.h for
 * the list) and by nothing else: the FMU and the ctypes binding reach an
 * instance through the functions of vcs_core.h only.
 */
#ifndef VCS_INTERNAL_H
#define VCS_INTERNAL_H

#include <math.h>

#include "vcs_core.h"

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
    double unsafe_model_ratio; /* fraction of the change of I_DM */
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
    double learning_max_s;     /* s  */
    int32_t recurrence_cycles;
    double recurrence_match;   /* fraction of coll_bias0 */
    double startup_hold_s;     /* s  */
    double steady_rebase_s;    /* s  */
    int32_t stat_start_samples;
    /* the cycle envelope, beyond the paper (vcs_fmu/envelope.py) */
    int32_t cycle_envelope;    /* 0 / 1 */
    double envelope_bin_s;     /* s  */
    int32_t envelope_bins;
    double envelope_quiet_s;   /* s  */
    double envelope_margin;    /* fraction of coll_bias0 */
    double envelope_tau_s;     /* s  */
    /* can the sensor see? beyond the paper (step 11, vcs_fmu/sensor.py _can_see) */
    double blind_check_s;      /* s  */
    double blind_scale_limit;
    double blind_floor_a;      /* A  */
    double blind_sensitivity_limit;
} VcsParams;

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
    double u_ym0;                   /* filtered I_DM at the start of the unsafe episode */
    int64_t unsafe_n;               /* samples in the current unsafe episode */
    double g_ref;                   /* max(Coll_Ident, coll_bias_min) at its last growth */
    int64_t n_stat;                 /* samples the noise statistics learned from */
    double var_ss;                  /* variance of e in the steady state only */
    int64_t n_ss;                   /* samples var_ss learned from */
    double o_res, o_cb, o_thr, o_thri;
    /* step 8 after the Set service: flagged episodes (sensor.py _episode_starts) */
    int32_t ep, ep_teach;
    int64_t rep_n;
    double rep_ym;
    int32_t rep_away, ss_restart;
    int64_t ss_flagged_n;           /* steady samples flagged without a break */
    int64_t ep_quiet;
    /* step 11, beyond the paper: sums of the squared filtered currents since the request */
    int64_t bl_n, bl_f;             /* samples summed; samples flagged (not summed) */
    double bl_mm, bl_dm;
    /* acknowledge: the largest abs(R) - m_err the paper's test flagged in the
     * latest flagged episode (eq. 13's estimate of it) */
    double ack_peak;
    VcsJointOutput out;             /* outputs of the last sample */
} VcsJoint;

/* What the later steps of a sample take from its earlier ones, per joint: steps
 * 4 and 5 to 7 from steps 1 to 3 (r, r_abs, prev_state, state, dev, band; fault:
 * a faulty input, the joint skips steps 1 to 10), and steps 8 to 10 from steps 1
 * to 7 (the list `later` of VirtualCollisionSensor._update).  Scratch of one
 * sample, not state.  t_*: the unsteady estimator as it was before a moving
 * sample entered it in step 4 (`taken`), restored if the envelope flags that
 * sample. */
typedef struct {
    double r, r_abs, m_err, cb, thr, thri, dev, band;
    int32_t tested, push, state, prev_state, taken, fault;
    int32_t paper_col, pad;     /* the paper's test flagged this sample */
    double t_us_max, t_sum_err, t_sum_dev, t_buf_err, t_buf_dev, t_m_us;
    int32_t t_buf_pos, t_buf_n;
} VcsJointScratch;

/* Scalar state of the cycle envelope (EnvelopeState in vcs_fmu/envelope.py,
 * same names).  Its arrays live in the instance's single allocation:
 * per joint yp, dp, vlo, vhi, off, wlo, whi; per bin and joint rlo, rhi, lo, hi (bin-major);
 * per bin seg_first, seg_nb, rep.  Memory: 32 bytes per bin of capacity and joint,
 * plus 12 bytes per bin, plus 56 bytes per joint. */
typedef struct {
    int32_t mode;               /* VcsEnvelopeMode             */
    int32_t why;                /* reason of the latest stand-down (StandbyReason) */
    int32_t started;
    int32_t frozen;
    int64_t quiet;
    int64_t t_pos;
    int64_t learn_k;            /* samples since the learning (or re-learning) began */
    int64_t v_len;              /* samples of the visit in progress */
    int32_t t_bin;
    int32_t in_seg;
    int32_t n_occ;
    int32_t used;
    int32_t overflow;           /* the recording is full */
    int32_t n_seg;
    int32_t cur;
    int32_t n_late;             /* move starts since the recording filled */
    int32_t v_bin;              /* bin of the visit in progress (-1: none) */
    int32_t v_spoiled;          /* a sample of that visit was flagged or muted */
    int32_t v_muted;            /* ... muted (supervision_scale != 1, input fault) */
    int32_t v_frozen;           /* its segment froze while on it */
    int32_t w_muted;            /* a sample of the still window was muted */
    int32_t v_flagged;          /* the envelope's test flagged a sample of that visit */
    int32_t ack_n;              /* flagged visits of the latest episode recorded */
} VcsEnvelope;

/* One instance (the opaque VcsSensor of vcs_core.h). */
struct VcsSensor {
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
    int64_t learning_max_samples;   /* upper bound of LEARNING (learning_max_s) */
    int64_t startup_hold_samples;
    int64_t steady_rebase_samples;
    int64_t blind_check_samples;
    double noise_ratio;         /* sigma_R / sigma_dR/dt of the low-pass, s */
    /* state of the sensitivity FSM and the clock */
    int32_t adapt_state;
    int32_t req_prev;
    int32_t ack_prev;           /* acknowledge of the previous sample */
    int64_t ack_quiet;          /* samples since the latest flag of either test (saturates) */
    int64_t learn_count;
    int32_t adapt_active;
    int64_t k;                  /* samples processed            */
    int64_t set_sample;         /* sample of the Set service, -1 */
    int64_t learn_end_sample;   /* sample the learning time passed, -1 */
    int64_t growth_sample;      /* last growth of any Coll_Ident since Init */
    int32_t set_by_limit;       /* learning_max_s, not a reliable estimate, ended learning */
    /* supervision_scale of the sample being processed (set at the start of each
     * sample: 0 during the start-up hold, a NaN input read as 1); both tests read it */
    double supervision_scale;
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
    int32_t envelope_armed;     /* output: mode is ARMED        */
    VcsEnvelope env;
    double *env_yp, *env_dp;    /* n_joints each                */
    double *env_vlo, *env_vhi;  /* n_joints each: R - off over the visit */
    double *env_off;            /* n_joints: offset of R (step f)  */
    double *env_wlo, *env_whi;  /* n_joints each: R - off over the still window */
    double *env_rlo, *env_rhi;  /* envelope_capacity x n_joints  */
    double *env_lo, *env_hi;    /* envelope_capacity x n_joints  */
    int32_t *env_seg_first, *env_seg_nb; /* envelope_capacity    */
    int32_t *env_rep;           /* envelope_capacity: visits in a row flagged */
    int32_t ack_capacity;       /* VCS_ACK_VISITS with the envelope, else 0 */
    int32_t *env_ack_bin;       /* ack_capacity: bins of the recorded flagged visits */
    double *env_ack_lo, *env_ack_hi; /* ack_capacity x n_joints: their ranges of R - off */
    VcsJointScratch *scratch;   /* n_joints entries: one sample's, not state */
};


/* -- vcs_params.c ----------------------------------------------------------- */

/* The defaults of SensorParams for n joints (from the parameter table). */
void vcs_params_default(VcsParams *params, VcsJointParams *joint_params, int32_t n_joints);
/* Check every rule of SensorParams._validate (and the buffer capacity of the
 * instance).  Returns 0 and leaves *error untouched when all is well, or -1
 * with *error naming the first bad field. */
int vcs_params_check(const VcsParams *params, const VcsJointParams *joint_params,
                     int32_t buffer_capacity, VcsParamError *error);
/* Fill *error (may be NULL) and return -1. */
int vcs_param_fail(VcsParamError *error, const char *field, int joint, const char *what);
/* The learning duration, s: learning_cycles cycle_period_s, else learning_time_s. */
double vcs_learning_duration_s(const VcsParams *params);
/* Window of the Set service's reliability test, s (SensorParams.learning_stable_samples). */
double vcs_stable_window_s(const VcsParams *params);
/* Upper bound of the learning phase, s, before the floor of the learning duration
 * (SensorParams.learning_max_samples). */
double vcs_learning_max_s(const VcsParams *params);

/* -- vcs_lowpass.c ---------------------------------------------------------- */

/* sigma_R / sigma_dR/dt of white noise through the low-pass, s. */
double vcs_residue_noise_ratio(const double (*sos)[5], int n_sections, double cutoff_hz,
                               double dt);

/* Set transposed-DF-II section states to the steady state of input x0. */
static inline void vcs_filter_steady_start(const double (*sos)[5], int ns, double *z,
                                           double x0) {
    double x = x0;
    int i;
    for (i = 0; i < ns; i++) {
        double b0 = sos[i][0], b1 = sos[i][1], b2 = sos[i][2], a1 = sos[i][3], a2 = sos[i][4];
        double y = x * ((b0 + b1 + b2) / (1.0 + a1 + a2));
        double z1 = b2 * x - a2 * y;
        double z0 = b1 * x - a1 * y + z1;
        z[2 * i] = z0;
        z[2 * i + 1] = z1;
        x = y;
    }
}

/* One sample through the cascade of sections (transposed direct form II). */
static inline double vcs_filter_step(const double (*sos)[5], int ns, double *z, double x) {
    int i;
    for (i = 0; i < ns; i++) {
        double b0 = sos[i][0], b1 = sos[i][1], b2 = sos[i][2], a1 = sos[i][3], a2 = sos[i][4];
        double y = b0 * x + z[2 * i];
        z[2 * i] = b1 * x - a1 * y + z[2 * i + 1];
        z[2 * i + 1] = b2 * x - a2 * y;
        x = y;
    }
    return x;
}

/* -- vcs_adapt.c ------------------------------------------------------------ */

/* Step 0: the sensitivity FSM and its services, on the adaptation request. */
void vcs_adapt_fsm(VcsSensor *sensor, int adapt_request);
/* The rising edge of acknowledge (sensor.py _acknowledge): the latest flagged
 * episode was no collision; it teaches the test that flagged it, where it flagged. */
void vcs_acknowledge(VcsSensor *sensor);
/* Smallest Coll_bias the Set service or a new estimate applies on joint i:
 * max(coll_bias_min, noise_bias_k sigma_R). */
double vcs_bias_floor(const VcsSensor *sensor, int32_t joint);

/* -- vcs_sensor.c ----------------------------------------------------------- */

/* One sample for all joints (VirtualCollisionSensor._update); configured. */
void vcs_sensor_update(VcsSensor *sensor, const double *measured, const double *model,
                       int adapt_request, double supervision_scale);

/* -- vcs_envelope.c ---------------------------------------------------------- */

/* The envelope's state as after EnvelopeState.__init__ (by vcs_sensor_reset). */
void vcs_envelope_reset(VcsSensor *sensor);
/* One sample of the cycle envelope, after steps 1 to 7 of every joint and
 * before their steps 8 to 10: sets out.envelope_collision, OR-s it into
 * out.collision and returns 1 if it flagged a joint. */
int vcs_envelope_step(VcsSensor *sensor);
/* A flagged episode starts: drop the visits recorded for an acknowledge. */
void vcs_envelope_episode_starts(VcsSensor *sensor);
/* acknowledge: the bins the envelope flagged in the latest episode take in their ranges. */
void vcs_envelope_acknowledge(VcsSensor *sensor);

/* -- messages ----------------------------------------------------------------- */

static inline void vcs_log(const VcsSensor *s, VcsLogLevel level, const char *msg) {
    if (s->log != NULL) s->log(s->log_env, level, msg);
}

#endif /* VCS_INTERNAL_H */
