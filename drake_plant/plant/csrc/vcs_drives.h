/* Per-step arithmetic of the testbed's drives (drake_plant/plant/drives.py) in C.
 *
 * The numpy code of ArmDrivesAndController (backend "numpy") is the reference;
 * these functions do the same operations in the same order, so that the state
 * sequences are equal to the last bit (tests/test_drives_c.py). Compile with
 * -ffp-contract=off and without -ffast-math (vcs_fmu.ccore.C_FLAGS["core"]).
 *
 * Not the sensor: the sensor's C core is vcs_fmu/csrc/ (vcs_core.h).
 *
 * State layout (drives.py): ten blocks of n joints, then six scalars:
 *   I_MOTOR, INTEG, I_MEAS, I_DM, I_CMD, Q_REF, THETA, OMEGA, Q_ENC, V_ENC;
 *   S, RATE, T_REACT, ADAPT, STEP, HOLD.
 *
 * Every array is owned by the caller (numpy); the struct only points at them,
 * set once when the drives system is built. No allocation, no globals.
 */
#ifndef VCS_DRIVES_H
#define VCS_DRIVES_H

#include <stdint.h>

typedef struct {
    int32_t n;              /* joints */
    int32_t quantise;       /* 1: the measured current is quantised */
    int32_t has_adapt;      /* 1: adapt_request is 1 from adapt_request_s on */
    int32_t pad_;
    int64_t n_samples;      /* rows of the reference tables (one cycle) */
    int64_t noise_rows;     /* rows of the noise table */
    double dt_s;            /* control period */
    double vel_lag;         /* velocity estimate low-pass pole, exp(-2 pi f_v dt) */
    double current_lag;     /* current loop pole, exp(-2 pi f_c dt) */
    double adapt_request_s;
    double warmup_start;    /* w_0 */
    double warmup_tau_s;    /* tau_w */
    double drift_per_hour;
    /* per joint, n each */
    const double *kp, *ki, *kd, *aw_gain, *i_max;
    const uint8_t *enc_on;  /* 1: the joint has a motor encoder */
    const double *enc_inv, *enc_step_rad;
    const double *quant, *inv_quant;
    const double *k_i, *coulomb_nm, *viscous_nm_s;
    const uint8_t *elastic; /* 1: the torque goes to the rotor (joint_torque 0) */
    /* tables, row-major: n_samples x n (reference), noise_rows x n */
    const double *ref_q, *ref_qd, *i_dm_table, *noise;
    /* per-step buffers */
    const double *x;                        /* the state at the step (group 0) */
    const double *theta, *omega;            /* motor positions and velocities */
    const double *q_ref, *qd_ref, *i_dm;    /* reference of a reaction (mode 2) */
    const double *reaction;                 /* s_next, rate, t_react, hold, clear_integral */
    double *out;                            /* the state after the step */
    const double *v;                        /* joint velocities (torque) */
    const double *tanh_v;                   /* tanh(v / v_s), numpy's (torque) */
    double *tau;                            /* joint torque out */
} VcsDrives;

/* What vcs_drives_update does. */
enum {
    VCS_DRIVES_NORMAL = 0,      /* the whole step on the cycle table (no reaction) */
    VCS_DRIVES_ENCODERS = 1,    /* only the encoders (out: THETA, OMEGA, Q_ENC, V_ENC) */
    VCS_DRIVES_REGULATE = 2,    /* the rest of the step, reference from q_ref, qd_ref, i_dm */
    VCS_DRIVES_OFF = 3          /* the whole step of braked drives (no command) */
};

/* sizeof(VcsDrives), for the binding to check its mirror of the struct. */
int64_t vcs_drives_struct_size(void);

/* One control period; returns 0, or -1 for an unknown mode. */
int vcs_drives_update(const VcsDrives *d, int mode);

/* joint_torque = K_I I_motor - w(t) (F_c tanh(q'/v_s) + F_v q'), 0 on elastic joints. */
void vcs_drives_torque(const VcsDrives *d);

#endif
