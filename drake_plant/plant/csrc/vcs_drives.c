/* Per-step arithmetic of the testbed's drives: see vcs_drives.h.
 *
 * Each line mirrors an expression of ArmDrivesAndController's numpy code
 * (drake_plant/plant/drives.py), in the same order of operations: numpy
 * evaluates a + b * c + d as ((a + b * c) + d), elementwise, each operation
 * rounded (no FMA: -ffp-contract=off). np.round rounds half to even, as
 * nearbyint does in the default rounding mode; np.maximum / np.minimum are
 * written out with numpy's NaN rule.
 */
#include "vcs_drives.h"

#include <math.h>
#include <string.h>

enum { I_MOTOR, INTEG, I_MEAS, I_DM, I_CMD, Q_REF, THETA, OMEGA, Q_ENC, V_ENC, N_BLOCKS };
enum { S, RATE, T_REACT, ADAPT, STEP, HOLD };
enum { R_S_NEXT, R_RATE, R_T_REACT, R_HOLD, R_CLEAR };

int64_t vcs_drives_struct_size(void) { return (int64_t)sizeof(VcsDrives); }

/* np.maximum / np.minimum of two doubles (NaN in the first argument wins, then the second). */
static double np_maximum(double a, double b) { return (a >= b || isnan(a)) ? a : b; }
static double np_minimum(double a, double b) { return (a <= b || isnan(a)) ? a : b; }

/* Encoders (motor side) and the drive's velocity estimate (drives.py, item 3). */
static void encoders(const VcsDrives *d)
{
    const int n = d->n;
    const double *x = d->x;
    double *out = d->out;
    const double one_minus = 1.0 - d->vel_lag;
    for (int i = 0; i < n; ++i) {
        const double th = d->theta[i];
        /* q_enc = round(theta / step) step (np.where: theta without an encoder) */
        const double q_enc = d->enc_on[i] ? nearbyint(th * d->enc_inv[i]) * d->enc_step_rad[i]
                                          : th;
        /* v_enc = lag v_enc + (1 - lag) (q_enc - q_enc_prev) / dt */
        const double v_enc = d->vel_lag * x[V_ENC * n + i]
                             + one_minus * (q_enc - x[Q_ENC * n + i]) / d->dt_s;
        out[THETA * n + i] = th;
        out[OMEGA * n + i] = d->omega[i];
        out[Q_ENC * n + i] = q_enc;
        out[V_ENC * n + i] = v_enc;
    }
}

/* PID with back-calculation anti-windup, saturation, current loop, current sensor
 * (items 3-5), on the encoder readings already in out. */
static void regulate(const VcsDrives *d, const double *q_ref, const double *qd_ref,
                     const double *i_dm, int clear_integral, int64_t step)
{
    const int n = d->n;
    const double *x = d->x;
    double *out = d->out;
    const double one_minus = 1.0 - d->current_lag;
    int64_t row = step + 1;
    if (row > d->noise_rows - 1)
        row = d->noise_rows - 1;
    const double *noise = d->noise + row * n;
    for (int i = 0; i < n; ++i) {
        const double q_enc = out[Q_ENC * n + i], v_enc = out[V_ENC * n + i];
        const double integ = clear_integral ? 0.0 : x[INTEG * n + i];
        const double e = q_ref[i] - q_enc;
        const double dm = i_dm ? i_dm[i] : 0.0;     /* NULL: the drives are off */
        const double i_cmd = dm + d->kp[i] * e + d->ki[i] * integ
                             + d->kd[i] * (qd_ref[i] - v_enc);
        const double i_sat = np_minimum(np_maximum(i_cmd, -d->i_max[i]), d->i_max[i]);
        const double integ_new = integ + d->dt_s * (e + d->aw_gain[i] * (i_sat - i_cmd));
        const double i_motor = d->current_lag * x[I_MOTOR * n + i] + one_minus * i_sat;
        double meas = i_motor + noise[i];
        if (d->quantise)
            meas = nearbyint(meas * d->inv_quant[i]) * d->quant[i];
        out[I_MOTOR * n + i] = i_motor;
        out[INTEG * n + i] = integ_new;
        out[I_MEAS * n + i] = meas;
        out[I_DM * n + i] = dm;
        out[I_CMD * n + i] = i_sat;
        out[Q_REF * n + i] = q_ref[i];
    }
}

int vcs_drives_update(const VcsDrives *d, int mode)
{
    const int n = d->n;
    const double *sc = d->x + N_BLOCKS * n;
    double *out_sc = d->out + N_BLOCKS * n;
    const int64_t step = (int64_t)sc[STEP];
    const double t = (double)step * d->dt_s;
    const double adapt = (d->has_adapt && t >= d->adapt_request_s) ? 1.0 : 0.0;
    switch (mode) {
    case VCS_DRIVES_NORMAL: {
        encoders(d);
        /* k = int(round(s)) % N */
        int64_t k = (int64_t)nearbyint(sc[S]) % d->n_samples;
        if (k < 0)
            k += d->n_samples;
        regulate(d, d->ref_q + k * n, d->ref_qd + k * n, d->i_dm_table + k * n, 0, step);
        out_sc[S] = sc[S] + 1.0;
        out_sc[RATE] = 1.0;
        out_sc[T_REACT] = sc[T_REACT];
        out_sc[HOLD] = sc[HOLD];
        break;
    }
    case VCS_DRIVES_ENCODERS:
        encoders(d);
        return 0;
    case VCS_DRIVES_OFF:
        /* braked: reference := encoder reading, I_DM = 0, integrator cleared (the
           numpy code's HOLD_BRAKED branch); the path stands still */
        encoders(d);
        regulate(d, d->out + Q_ENC * n, d->out + V_ENC * n, NULL, 1, step);
        out_sc[S] = sc[S] + 0.0;
        out_sc[RATE] = 0.0;
        out_sc[T_REACT] = sc[T_REACT];
        out_sc[HOLD] = sc[HOLD];
        break;
    case VCS_DRIVES_REGULATE: {
        const double *r = d->reaction;
        regulate(d, d->q_ref, d->qd_ref, d->i_dm, r[R_CLEAR] != 0.0, step);
        out_sc[S] = r[R_S_NEXT];
        out_sc[RATE] = r[R_RATE];
        out_sc[T_REACT] = r[R_T_REACT];
        out_sc[HOLD] = r[R_HOLD];
        break;
    }
    default:
        return -1;
    }
    out_sc[ADAPT] = adapt;
    out_sc[STEP] = (double)step + 1.0;
    return 0;
}

void vcs_drives_torque(const VcsDrives *d)
{
    const int n = d->n;
    const double t = d->x[N_BLOCKS * n + STEP] * d->dt_s;
    /* w(t) = 1 + (w_0 - 1) exp(-t / tau_w) + drift t / 3600 (DriveSettings.warmup_factor) */
    const double w = 1.0 + (d->warmup_start - 1.0) * exp(-t / d->warmup_tau_s)
                     + d->drift_per_hour * t / 3600.0;
    for (int i = 0; i < n; ++i) {
        const double fric = w * (d->coulomb_nm[i] * d->tanh_v[i] + d->viscous_nm_s[i] * d->v[i]);
        const double tau = d->k_i[i] * d->x[I_MOTOR * n + i] - fric;
        d->tau[i] = d->elastic[i] ? 0.0 : tau;
    }
}
