/*
 * Virtual collision sensor, C core.  See vcs_core.h and the module docstring
 * of vcs_fmu/sensor.py (the specification): the numbered steps 0 to 9 below
 * are the steps of that docstring, the equation numbers those of the paper.
 */
#include "vcs_core.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define VCS_STATE_MAGIC 0x56435331u /* "VCS1" */

/* ------------------------------------------------------------------------ */
/* Parameters                                                               */
/* ------------------------------------------------------------------------ */

#define P_SCALAR(name, type) {#name, type, 0, offsetof(VcsParams, name)}
#define P_JOINT(name) {#name, VCS_PARAM_REAL, 1, offsetof(VcsJointParams, name)}

/* Every field of SensorParams, in its order. */
static const VcsParamInfo PARAM_TABLE[] = {
    P_SCALAR(n_joints, VCS_PARAM_INT),
    P_SCALAR(dt, VCS_PARAM_REAL),
    P_SCALAR(filter_cutoff_hz, VCS_PARAM_REAL),
    P_SCALAR(filter_order, VCS_PARAM_INT),
    P_JOINT(steady_rate_limit),
    P_JOINT(steady_accel_limit),
    P_SCALAR(noise_tau_s, VCS_PARAM_REAL),
    P_SCALAR(noise_k, VCS_PARAM_REAL),
    P_SCALAR(impulse_k, VCS_PARAM_REAL),
    P_JOINT(noise_floor),
    P_SCALAR(steady_entry_ratio, VCS_PARAM_REAL),
    P_SCALAR(unsafe_min_dwell_s, VCS_PARAM_REAL),
    P_SCALAR(ts_steady_s, VCS_PARAM_REAL),
    P_SCALAR(delta, VCS_PARAM_REAL),
    P_SCALAR(us_buffer_len, VCS_PARAM_INT),
    P_SCALAR(alpha, VCS_PARAM_REAL),
    P_JOINT(coll_bias0),
    P_JOINT(coll_bias_min),
    P_SCALAR(noise_bias_k, VCS_PARAM_REAL),
    P_SCALAR(tau_a_s, VCS_PARAM_REAL),
    P_SCALAR(learning_time_s, VCS_PARAM_REAL),
    P_SCALAR(learning_cycles, VCS_PARAM_INT),
    P_SCALAR(cycle_period_s, VCS_PARAM_REAL),
    P_SCALAR(learning_growth_tol, VCS_PARAM_REAL),
    P_SCALAR(learning_stable_s, VCS_PARAM_REAL),
    P_SCALAR(cycle_envelope, VCS_PARAM_BOOL),
    P_SCALAR(envelope_bin_s, VCS_PARAM_REAL),
    P_SCALAR(envelope_bins, VCS_PARAM_INT),
    P_SCALAR(envelope_quiet_s, VCS_PARAM_REAL),
    P_JOINT(envelope_match_tol),
    P_SCALAR(envelope_margin, VCS_PARAM_REAL),
    P_SCALAR(envelope_tau_s, VCS_PARAM_REAL),
};

#define N_PARAMS ((int)(sizeof(PARAM_TABLE) / sizeof(PARAM_TABLE[0])))

int vcs_param_count(void) { return N_PARAMS; }

const VcsParamInfo *vcs_param_info(int index) {
    if (index < 0 || index >= N_PARAMS) return NULL;
    return &PARAM_TABLE[index];
}

int vcs_param_index(const char *name) {
    int i;
    if (name == NULL) return -1;
    for (i = 0; i < N_PARAMS; i++) {
        if (strcmp(PARAM_TABLE[i].name, name) == 0) return i;
    }
    return -1;
}

void *vcs_sensor_param_address(VcsSensor *s, int index, int32_t joint) {
    const VcsParamInfo *info = vcs_param_info(index);
    if (s == NULL || info == NULL) return NULL;
    if (info->per_joint) {
        if (joint < 0 || joint >= s->n_joints) return NULL;
        return (char *)&s->jparams[joint] + info->offset;
    }
    return (char *)&s->params + info->offset;
}

void vcs_params_default(VcsParams *p, VcsJointParams *jp, int32_t n_joints) {
    int32_t i;
    if (p != NULL) {
        p->n_joints = n_joints;
        p->dt = 0.001;
        p->filter_cutoff_hz = 15.0;
        p->filter_order = 2;
        p->noise_tau_s = 0.5;
        p->noise_k = 3.0;
        p->impulse_k = 12.0;
        p->steady_entry_ratio = 0.5;
        p->unsafe_min_dwell_s = 0.02;
        p->ts_steady_s = 0.2;
        p->delta = 0.5;
        p->us_buffer_len = 200;
        p->alpha = 1.1;
        p->noise_bias_k = 8.0;
        p->tau_a_s = 300.0;
        p->learning_time_s = 10.0;
        p->learning_cycles = 0;
        p->cycle_period_s = 0.0;
        p->learning_growth_tol = 0.05;
        p->learning_stable_s = 0.0;
        p->cycle_envelope = 0;
        p->envelope_bin_s = 0.01;
        p->envelope_bins = 8192;
        p->envelope_quiet_s = 0.05;
        p->envelope_margin = 0.2;
        p->envelope_tau_s = 0.2;
    }
    if (jp != NULL) {
        for (i = 0; i < n_joints; i++) {
            jp[i].steady_rate_limit = 1.0;
            jp[i].steady_accel_limit = 50.0;
            jp[i].noise_floor = 0.05;
            jp[i].coll_bias0 = 1.0;
            jp[i].coll_bias_min = 0.05;
            jp[i].envelope_match_tol = 0.05;
        }
    }
}

static int fail(VcsParamError *e, const char *field, int joint, const char *what) {
    if (e != NULL) {
        e->field = field;
        e->joint = joint;
        e->what = what;
    }
    return -1;
}

/* isfinite() for every real parameter: SensorParams rejects NaN and Inf. */
static int is_finite_real(double x) { return isfinite(x) ? 1 : 0; }

/* Learning time in samples, int(round(duration / dt)) with round half to
 * even as Python's round (nearbyint in the default rounding mode). */
static double learning_duration_s(const VcsParams *p) {
    if (p->learning_cycles > 0) return (double)p->learning_cycles * p->cycle_period_s;
    return p->learning_time_s;
}

/* Window of the Set service's reliability test (SensorParams.learning_stable_samples). */
static double stable_window_s(const VcsParams *p) {
    if (p->learning_stable_s > 0) return p->learning_stable_s;
    return p->cycle_period_s > 0 ? p->cycle_period_s : p->learning_time_s;
}

#define VCS_MAX_SAMPLES 4.0e18 /* counts are int64 */

int vcs_params_check(const VcsParams *p, const VcsJointParams *jp, int32_t capacity,
                     VcsParamError *e) {
    int i, j, n;
    double nyquist;
    if (p == NULL || jp == NULL) return fail(e, "params", 0, "is a null pointer");
    n = p->n_joints;
    if (n < 1) return fail(e, "n_joints", 0, "must be a positive integer");
    /* every real must be finite, as SensorParams.__post_init__ demands */
    for (i = 0; i < N_PARAMS; i++) {
        const VcsParamInfo *info = &PARAM_TABLE[i];
        if (info->type != VCS_PARAM_REAL) continue;
        if (info->per_joint) {
            for (j = 0; j < n; j++) {
                double v = *(const double *)((const char *)&jp[j] + info->offset);
                if (!is_finite_real(v)) return fail(e, info->name, j + 1, "must be finite");
            }
        } else {
            double v = *(const double *)((const char *)p + info->offset);
            if (!is_finite_real(v)) return fail(e, info->name, 0, "must be finite");
        }
    }
    /* SensorParams._validate, rule after rule, in its order */
    if (!(p->dt > 0)) return fail(e, "dt", 0, "must be positive (s)");
    nyquist = 0.5 / p->dt;
    if (!(0 < p->filter_cutoff_hz && p->filter_cutoff_hz < nyquist))
        return fail(e, "filter_cutoff_hz", 0, "must be below the Nyquist frequency 1/(2 dt)"
                    " and positive (Hz)");
    if (!(1 <= p->filter_order && p->filter_order <= 8))
        return fail(e, "filter_order", 0, "must be 1 to 8");
    for (j = 0; j < n; j++)
        if (!(jp[j].steady_rate_limit > 0))
            return fail(e, "steady_rate_limit", j + 1, "must be positive on every joint");
    for (j = 0; j < n; j++)
        if (!(jp[j].steady_accel_limit > 0))
            return fail(e, "steady_accel_limit", j + 1, "must be positive on every joint");
    for (j = 0; j < n; j++)
        if (!(jp[j].noise_floor > 0))
            return fail(e, "noise_floor", j + 1, "must be positive on every joint");
    for (j = 0; j < n; j++)
        if (!(jp[j].coll_bias0 > 0))
            return fail(e, "coll_bias0", j + 1, "must be positive on every joint");
    for (j = 0; j < n; j++)
        if (!(jp[j].coll_bias_min >= 0)) return fail(e, "coll_bias_min", j + 1, "must be >= 0");
    if (!(p->noise_tau_s >= p->dt)) return fail(e, "noise_tau_s", 0, "must be at least dt");
    if (!(p->noise_k > 0)) return fail(e, "noise_k", 0, "must be positive");
    if (!(p->impulse_k > p->noise_k)) return fail(e, "impulse_k", 0, "must be above noise_k");
    if (!(p->ts_steady_s >= p->dt)) return fail(e, "ts_steady_s", 0, "must be at least dt");
    if (!(0.0 <= p->delta && p->delta <= 1.0)) return fail(e, "delta", 0, "must be in [0, 1]");
    if (!(1 <= p->us_buffer_len && p->us_buffer_len <= 1000000))
        return fail(e, "us_buffer_len", 0, "must be 1 to 1e6 samples");
    if (p->us_buffer_len > capacity)
        return fail(e, "us_buffer_len", 0, "exceeds the buffer capacity this instance was"
                    " created with");
    if (!(p->alpha >= 1.0))
        return fail(e, "alpha", 0, "must be at least 1 (eq. 17; 1: the basic sensor)");
    if (!(p->tau_a_s > 0)) return fail(e, "tau_a_s", 0, "must be positive (s)");
    if (!(p->learning_time_s >= 0)) return fail(e, "learning_time_s", 0, "must be >= 0 (s)");
    if (!(p->learning_cycles >= 0)) return fail(e, "learning_cycles", 0, "must be >= 0");
    if (!(p->cycle_period_s >= 0)) return fail(e, "cycle_period_s", 0, "must be >= 0 (s)");
    if (p->learning_cycles > 0 && !(p->cycle_period_s > 0))
        return fail(e, "cycle_period_s", 0, "must be positive when learning_cycles is set");
    if (!(p->steady_entry_ratio > 0 && p->steady_entry_ratio <= 1.0))
        return fail(e, "steady_entry_ratio", 0, "must be in (0, 1]");
    if (!(p->unsafe_min_dwell_s >= 0))
        return fail(e, "unsafe_min_dwell_s", 0, "must be >= 0 (s)");
    if (!(p->learning_growth_tol >= 0))
        return fail(e, "learning_growth_tol", 0, "must be >= 0");
    if (!(p->noise_bias_k >= 0)) return fail(e, "noise_bias_k", 0, "must be >= 0");
    if (!(p->learning_stable_s >= 0)) return fail(e, "learning_stable_s", 0, "must be >= 0 (s)");
    /* the cycle envelope (checked also when off, as SensorParams) */
    if (!(p->cycle_envelope == 0 || p->cycle_envelope == 1))
        return fail(e, "cycle_envelope", 0, "must be true or false");
    if (!(p->envelope_bin_s >= p->dt))
        return fail(e, "envelope_bin_s", 0, "must be at least dt (a bin holds one sample or more)");
    if (!(1 <= p->envelope_bins && p->envelope_bins <= 1000000))
        return fail(e, "envelope_bins", 0,
                    "must be 1 to 1e6 bins (memory: 32 bytes per bin and joint)");
    if (!(p->envelope_quiet_s >= p->dt))
        return fail(e, "envelope_quiet_s", 0,
                    "must be at least dt (a move starts after one steady sample or more)");
    for (j = 0; j < n; j++)
        if (!(jp[j].envelope_match_tol > 0))
            return fail(e, "envelope_match_tol", j + 1,
                        "must be positive on every joint (I_DM repeats only to rounding)");
    if (!(p->envelope_margin > 0))
        return fail(e, "envelope_margin", 0,
                    "must be positive (the learned band alone flags every new noise peak)");
    if (!(p->envelope_tau_s >= p->dt))
        return fail(e, "envelope_tau_s", 0, "must be at least dt (s; the step of a visit,"
                    " bin_s / tau, is capped at 1)");
    /* limits of the C implementation (Python integers are unbounded) */
    if (!(learning_duration_s(p) / p->dt < VCS_MAX_SAMPLES))
        return fail(e, p->learning_cycles > 0 ? "cycle_period_s" : "learning_time_s", 0,
                    "gives more than 4e18 learning samples");
    if (!(p->ts_steady_s / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "ts_steady_s", 0, "gives more than 4e18 samples");
    if (!(p->unsafe_min_dwell_s / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "unsafe_min_dwell_s", 0, "gives more than 4e18 samples");
    if (!(stable_window_s(p) / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "learning_stable_s", 0, "gives more than 4e18 samples");
    if (!(p->envelope_bin_s / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "envelope_bin_s", 0, "gives more than 4e18 samples");
    if (!(p->envelope_quiet_s / p->dt < VCS_MAX_SAMPLES))
        return fail(e, "envelope_quiet_s", 0, "gives more than 4e18 samples");
    return 0;
}

/* ------------------------------------------------------------------------ */
/* Butterworth design, as scipy.signal.butter(..., output="sos")            */
/* ------------------------------------------------------------------------ */
/*
 * The same steps as scipy 1.17 (buttap, lp2lp_zpk, bilinear_zpk, zpk2sos with
 * pairing "nearest") and the same arithmetic as numpy's complex loops:
 * products (ar br - ai bi, ar bi + ai br) and Smith's division.  Zeros of a
 * Butterworth low-pass are all real (-1, and 0 padded for an odd order), so
 * only the branches of zpk2sos reachable with real zeros exist here.
 */

typedef struct { double re, im; } Cplx;

static Cplx c_mul(Cplx a, Cplx b) {
    Cplx r;
    r.re = a.re * b.re - a.im * b.im;
    r.im = a.re * b.im + a.im * b.re;
    return r;
}

/* numpy's complex division (Smith's method). */
static Cplx c_div(Cplx a, Cplx b) {
    Cplx r;
    double br_abs = fabs(b.re), bi_abs = fabs(b.im);
    if (br_abs >= bi_abs) {
        if (br_abs == 0 && bi_abs == 0) {
            r.re = a.re / br_abs;
            r.im = a.im / br_abs;
        } else {
            double rat = b.im / b.re;
            double scl = 1.0 / (b.re + b.im * rat);
            r.re = (a.re + a.im * rat) * scl;
            r.im = (a.im - a.re * rat) * scl;
        }
    } else {
        double rat = b.re / b.im;
        double scl = 1.0 / (b.im + b.re * rat);
        r.re = (a.re * rat + a.im) * scl;
        r.im = (a.im * rat - a.re) * scl;
    }
    return r;
}

/* sqrt(re^2 + im^2), not hypot: hypot is versioned GLIBC_2.35 and the FMU must load on
 * glibc 2.28.  |z| only ranks poles and zeros here (idx_worst, nearest_zero, is_real), and
 * on Butterworth designs the ranks equal numpy.abs's: test_c_core checks them bit for bit. */
static double c_abs(Cplx a) { return sqrt(a.re * a.re + a.im * a.im); }

/* index of the "worst" pole: closest to the unit circle (first on ties) */
static int idx_worst(const Cplx *p, const int *use, int n) {
    int i, best = -1;
    double best_v = 0.0;
    for (i = 0; i < n; i++) {
        double v;
        if (!use[i]) continue;
        v = fabs(1.0 - c_abs(p[i]));
        if (best < 0 || v < best_v) {
            best = i;
            best_v = v;
        }
    }
    return best;
}

/* index of the real zero nearest to pole p1 (first on ties), -1 if none */
static int nearest_zero(const double *z, const int *zuse, int nz, Cplx p1) {
    int i, best = -1;
    double best_v = 0.0;
    for (i = 0; i < nz; i++) {
        Cplx d;
        double v;
        if (!zuse[i]) continue;
        d.re = z[i] - p1.re;
        d.im = 0.0 - p1.im;
        v = c_abs(d);
        if (best < 0 || v < best_v) {
            best = i;
            best_v = v;
        }
    }
    return best;
}

/* poly() of two real zeros: [1, -z1 - z2, z1 z2] */
static void poly_zeros(double z1, double z2, double b[3]) {
    b[0] = 1.0;
    b[1] = -z1 + -z2;
    b[2] = (-z1) * (-z2);
}

/* real part of poly() of two poles: [1, -p1 - p2, p1 p2] */
static void poly_poles(Cplx p1, Cplx p2, double a[3]) {
    Cplx m1, m2;
    m1.re = -p1.re; m1.im = -p1.im;
    m2.re = -p2.re; m2.im = -p2.im;
    a[0] = 1.0;
    a[1] = m1.re + m2.re;
    a[2] = c_mul(m1, m2).re;
}

int vcs_design_lowpass(int32_t order, double cutoff_hz, double dt,
                       double sos[VCS_MAX_SECTIONS][5]) {
    const double pi = 3.141592653589793;
    Cplx pa[VCS_MAX_FILTER_ORDER];      /* analog poles (buttap, lp2lp)     */
    Cplx pz[VCS_MAX_FILTER_ORDER + 1];  /* digital poles (bilinear), padded */
    double zz[VCS_MAX_FILTER_ORDER + 1];/* digital zeros, padded            */
    Cplx p[VCS_MAX_FILTER_ORDER + 1];   /* after _cplxreal                  */
    int puse[VCS_MAX_FILTER_ORDER + 1], zuse[VCS_MAX_FILTER_ORDER + 1];
    double fs, wn, warped, k, fs2 = 4.0;
    Cplx prod, one = {1.0, 0.0};
    int i, n_p, n_z, n_c, n_sections, si, m;

    if (order < 1 || order > VCS_MAX_FILTER_ORDER || sos == NULL) return -1;
    fs = 1.0 / dt;
    wn = cutoff_hz / (fs / 2);            /* iirfilter: Wn / (fs/2) */
    if (!(wn > 0 && wn < 1)) return -1;
    warped = 2 * 2.0 * tan(pi * wn / 2.0); /* pre-warping, internal fs = 2 */

    /* buttap: p = -exp(1j pi m / (2N)), m = -N+1, -N+3, ..., N-1;
     * lp2lp_zpk: p *= warped, k = warped**N */
    for (i = 0; i < order; i++) {
        double theta;
        m = -order + 1 + 2 * i;
        theta = (pi * (double)m) * (1.0 / (double)(2 * order));
        pa[i].re = -cos(theta) * warped;
        pa[i].im = -sin(theta) * warped;
    }
    k = 1.0 * pow(warped, (double)order);

    /* bilinear_zpk: p_z = (fs2 + p) / (fs2 - p); zeros at -1;
     * k_z = k real(1 / prod(fs2 - p)) */
    prod.re = 0.0;
    prod.im = 0.0;
    for (i = 0; i < order; i++) {
        Cplx num, den;
        num.re = fs2 + pa[i].re;
        num.im = pa[i].im;
        den.re = fs2 - pa[i].re;
        den.im = 0.0 - pa[i].im;
        pz[i] = c_div(num, den);
        prod = (i == 0) ? den : c_mul(prod, den);
        zz[i] = -1.0;
    }
    k = k * c_div(one, prod).re;

    /* zpk2sos, pairing "nearest": pad an odd order with a pole and a zero
     * at 0 */
    n_p = order;
    n_z = order;
    if (order % 2 == 1) {
        pz[n_p].re = 0.0;
        pz[n_p].im = 0.0;
        n_p++;
        zz[n_z++] = 0.0;
    }
    n_sections = (order + 1) / 2;

    /* _cplxreal: sort by (real, |imag|); complex pairs (one per pair, the
     * one with imag > 0) first, then the real ones */
    {
        Cplx sorted[VCS_MAX_FILTER_ORDER + 1];
        const double tol = 100 * 2.220446049250313e-16;
        int a, b;
        for (a = 0; a < n_p; a++) sorted[a] = pz[a];
        for (a = 1; a < n_p; a++) { /* stable insertion sort */
            Cplx x = sorted[a];
            b = a - 1;
            while (b >= 0 && (sorted[b].re > x.re ||
                              (sorted[b].re == x.re && fabs(sorted[b].im) > fabs(x.im)))) {
                sorted[b + 1] = sorted[b];
                b--;
            }
            sorted[b + 1] = x;
        }
        n_c = 0;
        for (a = 0; a < n_p; a++) {
            int is_real = fabs(sorted[a].im) <= tol * c_abs(sorted[a]);
            if (!is_real && sorted[a].im > 0) {
                /* zc = (zp + conj(zn)) / 2 with zn the exact conjugate */
                p[n_c].re = (sorted[a].re + sorted[a].re) * 0.5;
                p[n_c].im = (sorted[a].im + sorted[a].im) * 0.5;
                n_c++;
            }
        }
        b = n_c;
        for (a = 0; a < n_p; a++) {
            int is_real = fabs(sorted[a].im) <= tol * c_abs(sorted[a]);
            if (is_real) {
                p[b].re = sorted[a].re;
                p[b].im = 0.0;
                b++;
            }
        }
        n_p = b;
        /* zeros are real: sort ascending */
        for (a = 1; a < n_z; a++) {
            double x = zz[a];
            b = a - 1;
            while (b >= 0 && zz[b] > x) {
                zz[b + 1] = zz[b];
                b--;
            }
            zz[b + 1] = x;
        }
    }
    for (i = 0; i < n_p; i++) puse[i] = 1;
    for (i = 0; i < n_z; i++) zuse[i] = 1;

    for (si = n_sections - 1; si >= 0; si--) {
        int i1 = idx_worst(p, puse, n_p), i2, iz1, iz2, any_real = 0;
        Cplx p1, p2;
        double b[3], a[3];
        if (i1 < 0) return -1;
        p1 = p[i1];
        puse[i1] = 0;
        for (i = 0; i < n_p; i++)
            if (puse[i] && i >= n_c) any_real = 1;
        if (i1 >= n_c && !any_real) {
            /* special case (1): last remaining real pole, zeros [z1, 0] */
            Cplx zero = {0.0, 0.0};
            iz1 = nearest_zero(zz, zuse, n_z, p1);
            if (iz1 < 0) return -1;
            zuse[iz1] = 0;
            poly_zeros(zz[iz1], 0.0, b);
            poly_poles(p1, zero, a);
        } else {
            if (i1 >= n_c) {
                /* real pole: pair with the worst remaining real pole */
                int ruse[VCS_MAX_FILTER_ORDER + 1];
                for (i = 0; i < n_p; i++) ruse[i] = puse[i] && i >= n_c;
                i2 = idx_worst(p, ruse, n_p);
                if (i2 < 0) return -1;
                p2 = p[i2];
                puse[i2] = 0;
            } else {
                p2.re = p1.re;
                p2.im = -p1.im;
            }
            iz1 = nearest_zero(zz, zuse, n_z, p1);
            if (iz1 < 0) return -1; /* as many zeros as poles: never */
            zuse[iz1] = 0;
            iz2 = nearest_zero(zz, zuse, n_z, p1);
            if (iz2 < 0) return -1;
            zuse[iz2] = 0;
            poly_zeros(zz[iz1], zz[iz2], b);
            poly_poles(p1, p2, a);
        }
        sos[si][0] = b[0];
        sos[si][1] = b[1];
        sos[si][2] = b[2];
        sos[si][3] = a[1];
        sos[si][4] = a[2];
    }
    /* put the gain in the first section */
    sos[0][0] *= k;
    sos[0][1] *= k;
    sos[0][2] *= k;
    return n_sections;
}

/* ------------------------------------------------------------------------ */
/* Life cycle                                                               */
/* ------------------------------------------------------------------------ */

static void *default_alloc(void *env, size_t count, size_t size) {
    (void)env;
    return calloc(count, size);
}

static void default_free(void *env, void *ptr) {
    (void)env;
    free(ptr);
}

static size_t align8(size_t n) { return (n + 7u) & ~(size_t)7u; }

size_t vcs_sensor_memory_size_ex(int32_t n_joints, int32_t capacity, int32_t env_capacity) {
    size_t n, c, ec;
    if (n_joints < 1 || capacity < 1 || env_capacity < 0) return 0;
    n = (size_t)n_joints;
    c = (size_t)capacity;
    ec = (size_t)env_capacity;
    return align8(sizeof(VcsSensor)) + align8(n * sizeof(VcsJointParams)) +
           align8(n * sizeof(VcsJoint)) + align8(n * sizeof(VcsJointScratch)) +
           2 * n * c * sizeof(double) +
           /* the cycle envelope: yp, dp, vlo, vhi; rlo, rhi, lo, hi; seg_first, seg_nb */
           4 * n * sizeof(double) + 4 * ec * n * sizeof(double) +
           align8(2 * ec * sizeof(int32_t));
}

size_t vcs_sensor_memory_size(int32_t n_joints, int32_t capacity) {
    return vcs_sensor_memory_size_ex(n_joints, capacity, 0);
}

VcsSensor *vcs_sensor_new(int32_t n_joints, int32_t capacity, VcsAllocFn alloc,
                          VcsFreeFn free_fn, void *mem_env) {
    return vcs_sensor_new_ex(n_joints, capacity, 0, alloc, free_fn, mem_env);
}

VcsSensor *vcs_sensor_new_ex(int32_t n_joints, int32_t capacity, int32_t env_capacity,
                             VcsAllocFn alloc, VcsFreeFn free_fn, void *mem_env) {
    size_t size;
    char *mem;
    VcsSensor *s;
    if (n_joints < 1 || n_joints > 100000 || capacity < 1 || capacity > 1000000) return NULL;
    if (env_capacity < 0 || env_capacity > 1000000) return NULL;
    if (alloc == NULL || free_fn == NULL) {
        alloc = default_alloc;
        free_fn = default_free;
    }
    size = vcs_sensor_memory_size_ex(n_joints, capacity, env_capacity);
    mem = (char *)alloc(mem_env, 1, size);
    if (mem == NULL) return NULL;
    memset(mem, 0, size);
    s = (VcsSensor *)mem;
    mem += align8(sizeof(VcsSensor));
    s->jparams = (VcsJointParams *)mem;
    mem += align8((size_t)n_joints * sizeof(VcsJointParams));
    s->joints = (VcsJoint *)mem;
    mem += align8((size_t)n_joints * sizeof(VcsJoint));
    s->scratch = (VcsJointScratch *)mem;
    mem += align8((size_t)n_joints * sizeof(VcsJointScratch));
    s->buf_err = (double *)mem;
    s->buf_dev = s->buf_err + (size_t)n_joints * (size_t)capacity;
    s->env_yp = s->buf_dev + (size_t)n_joints * (size_t)capacity;
    s->env_dp = s->env_yp + n_joints;
    s->env_vlo = s->env_dp + n_joints;
    s->env_vhi = s->env_vlo + n_joints;
    s->env_rlo = s->env_vhi + n_joints;
    s->env_rhi = s->env_rlo + (size_t)env_capacity * (size_t)n_joints;
    s->env_lo = s->env_rhi + (size_t)env_capacity * (size_t)n_joints;
    s->env_hi = s->env_lo + (size_t)env_capacity * (size_t)n_joints;
    s->env_seg_first = (int32_t *)(s->env_hi + (size_t)env_capacity * (size_t)n_joints);
    s->env_seg_nb = s->env_seg_first + env_capacity;
    s->envelope_capacity = env_capacity;
    s->alloc = alloc;
    s->free = free_fn;
    s->mem_env = mem_env;
    s->n_joints = n_joints;
    s->buffer_capacity = capacity;
    vcs_params_default(&s->params, s->jparams, n_joints);
    s->configured = 0;
    s->set_sample = -1;
    s->learn_end_sample = -1;
    return s;
}

void vcs_sensor_free(VcsSensor *s) {
    if (s == NULL) return;
    s->free(s->mem_env, s);
}

void vcs_sensor_set_logger(VcsSensor *s, VcsLogFn log, void *log_env) {
    if (s == NULL) return;
    s->log = log;
    s->log_env = log_env;
}

VcsParams *vcs_sensor_params(VcsSensor *s) { return s == NULL ? NULL : &s->params; }

VcsJointParams *vcs_sensor_joint_params(VcsSensor *s, int32_t joint) {
    if (s == NULL || joint < 0 || joint >= s->n_joints) return NULL;
    return &s->jparams[joint];
}

static double filter_step(const double (*sos)[5], int ns, double *z, double x);

/* sigma_R / sigma_dR/dt of white noise through the low-pass (residue_noise_ratio
 * in sensor.py): dt sqrt(sum h^2 / sum (h_k - h_(k-1))^2) over 20 / (f_c dt)
 * samples of the impulse response h. */
static double residue_noise_ratio(const VcsSensor *s) {
    double z[2 * VCS_MAX_SECTIONS];
    double prev = 0.0, s0 = 0.0, s1 = 0.0;
    int64_t n = (int64_t)ceil(20.0 / (s->params.filter_cutoff_hz * s->params.dt)), k;
    memset(z, 0, sizeof z);
    for (k = 0; k < n; k++) {
        double y = filter_step((const double (*)[5])s->sos, s->n_sections, z, k == 0 ? 1.0 : 0.0);
        double d;
        s0 += y * y;
        d = y - prev;
        s1 += d * d;
        prev = y;
    }
    return s->params.dt * sqrt(s0 / s1);
}

int vcs_sensor_configure(VcsSensor *s, VcsParamError *e) {
    VcsParamError local;
    double sos[VCS_MAX_SECTIONS][5];
    int ns;
    if (e == NULL) e = &local;
    if (s == NULL) return fail(e, "sensor", 0, "is a null pointer");
    s->configured = 0;
    if (s->params.n_joints != s->n_joints)
        return fail(e, "n_joints", 0, "differs from the number of joints of this instance");
    if (vcs_params_check(&s->params, s->jparams, s->buffer_capacity, e) != 0) return -1;
    if (s->params.cycle_envelope && s->params.envelope_bins > s->envelope_capacity)
        return fail(e, "envelope_bins", 0, "exceeds the envelope capacity this instance was"
                    " created with");
    memset(sos, 0, sizeof(sos));
    ns = vcs_design_lowpass(s->params.filter_order, s->params.filter_cutoff_hz, s->params.dt,
                            sos);
    if (ns < 1) return fail(e, "filter_cutoff_hz", 0, "gives no valid low-pass filter");
    s->n_sections = ns;
    memcpy(s->sos, sos, sizeof(sos));
    {
        /* SensorParams.ts_steady_samples and .learning_samples */
        double ts = nearbyint(s->params.ts_steady_s / s->params.dt);
        double ls = nearbyint(learning_duration_s(&s->params) / s->params.dt);
        double eb = nearbyint(s->params.envelope_bin_s / s->params.dt);
        double eq = nearbyint(s->params.envelope_quiet_s / s->params.dt);
        double dw = nearbyint(s->params.unsafe_min_dwell_s / s->params.dt);
        double sw = nearbyint(stable_window_s(&s->params) / s->params.dt);
        s->ts_steady_samples = ts < 1.0 ? 1 : (int64_t)ts;
        s->learning_samples = (int64_t)ls;
        s->envelope_bin_samples = eb < 1.0 ? 1 : (int64_t)eb;
        s->envelope_quiet_samples = eq < 1.0 ? 1 : (int64_t)eq;
        s->unsafe_dwell_samples = (int64_t)dw;
        s->learning_stable_samples = sw < 1.0 ? 1 : (int64_t)sw;
    }
    s->noise_ratio = residue_noise_ratio(s);
    s->configured = 1;
    vcs_sensor_reset(s);
    return 0;
}

void vcs_sensor_reset(VcsSensor *s) {
    int32_t i;
    if (s == NULL) return;
    for (i = 0; i < s->n_joints; i++) {
        VcsJoint *j = &s->joints[i];
        double cb0 = s->jparams[i].coll_bias0;
        memset(j, 0, sizeof(*j));
        j->init = 0;
        j->state = VCS_STEADY;
        j->c0 = cb0;
        j->c_target = cb0;
        j->g_ref = s->jparams[i].coll_bias_min;
        j->o_cb = cb0;
        /* outputs before the first sample: as the FMU start values */
        j->out.coll_bias = cb0;
        j->out.threshold = s->params.alpha * cb0;
        j->out.joint_state = VCS_STEADY;
        /* the buffers are written before they are read: no need to clear */
    }
    s->adapt_state = VCS_IDLE;
    s->req_prev = 0;
    s->learn_count = 0;
    s->adapt_active = 0;
    s->k = 0;
    s->set_sample = -1;
    s->learn_end_sample = -1;
    s->growth_sample = 0;
    s->collision_any = 0;
    s->input_fault_any = 0;
    /* the cycle envelope (EnvelopeState.__init__) */
    memset(&s->env, 0, sizeof s->env);
    s->env.mode = s->params.cycle_envelope ? VCS_ENV_WAITING : VCS_ENV_OFF;
    s->env.v_bin = -1;
    s->envelope_standby = 0;
    for (i = 0; i < s->n_joints; i++) {
        s->env_yp[i] = 0.0;
        s->env_dp[i] = 0.0;
        s->env_vlo[i] = INFINITY;
        s->env_vhi[i] = -INFINITY;
    }
}

/* ------------------------------------------------------------------------ */
/* The algorithm                                                            */
/* ------------------------------------------------------------------------ */

static void log_msg(VcsSensor *s, VcsLogLevel level, const char *msg) {
    if (s->log != NULL) s->log(s->log_env, level, msg);
}

static const char *ADAPT_NAMES[] = {"idle", "init", "learning", "adapt"};

/* Smallest Coll_bias the Set service or a new estimate applies on joint i:
 * max(coll_bias_min, noise_bias_k sigma_R) (VirtualCollisionSensor._bias_floor). */
static double bias_floor(const VcsSensor *s, int32_t i) {
    const VcsJoint *j = &s->joints[i];
    double f = s->params.noise_bias_k * (sqrt(j->var_ss) * s->noise_ratio);
    double mn = s->jparams[i].coll_bias_min;
    return f > mn ? f : mn;
}

/* Step 0: the sensitivity FSM of Figure 10 and its services. */
static void adapt_fsm(VcsSensor *s, int req) {
    int edge = req && !s->req_prev;
    int32_t st = s->adapt_state, prev = s->adapt_state, i;
    s->req_prev = req;
    if (edge) {
        if (s->params.alpha <= 1.0) {
            /* alpha = 1 is the basic sensor: S_coll would equal S_Ident after
             * Set (Section 5), so the request is ignored */
            if (s->log != NULL) {
                char buf[128];
                snprintf(buf, sizeof buf, "sample %lld: adaptation request ignored: alpha = 1"
                         " is the basic sensor", (long long)s->k);
                log_msg(s, VCS_LOG_WARNING, buf);
            }
            return;
        }
        /* Init service: Coll_Ident = 0, t_adapt = 0 and locked. */
        s->adapt_active = 0;
        for (i = 0; i < s->n_joints; i++) {
            s->joints[i].adapt_count = 0;
            s->joints[i].c_ident = 0.0;
            s->joints[i].g_ref = s->jparams[i].coll_bias_min;
            s->joints[i].c0 = s->joints[i].o_cb; /* continue from the applied sensitivity */
        }
        s->growth_sample = s->k;
        s->learn_end_sample = -1;
        s->set_sample = -1;
        s->adapt_state = VCS_INIT;
        if (s->log != NULL) {
            char buf[128];
            snprintf(buf, sizeof buf, "sample %lld: adaptation requested: %s -> init",
                     (long long)s->k, ADAPT_NAMES[prev]);
            log_msg(s, VCS_LOG_EVENT, buf);
        }
        return;
    }
    if (st == VCS_INIT) {
        st = VCS_LEARNING;
        s->learn_count = 0;
    } else if (st == VCS_ADAPT) {
        st = VCS_IDLE;
    }
    if (st == VCS_LEARNING) {
        if (s->learn_count >= s->learning_samples) {
            if (s->learn_end_sample < 0) s->learn_end_sample = s->k;
            if (s->k - s->growth_sample >= s->learning_stable_samples) {
                /* LearningEnd on a reliable estimate: no joint's Coll_Ident grew
                 * for learning_stable_s.  Set service (eq. 15), then Adapt. */
                for (i = 0; i < s->n_joints; i++) {
                    VcsJoint *j = &s->joints[i];
                    double mn = bias_floor(s, i);
                    j->c_target = (mn > j->c_ident) ? mn : j->c_ident;
                    j->c0 = j->c_target;
                    j->adapt_count = 0;
                }
                s->adapt_active = 1;
                s->set_sample = s->k;
                st = VCS_ADAPT;
            }
        } else {
            s->learn_count += 1;
        }
    }
    s->adapt_state = st;
    if (st != prev && s->log != NULL) {
        char buf[128];
        snprintf(buf, sizeof buf, "sample %lld: adaptation %s -> %s%s", (long long)s->k,
                 ADAPT_NAMES[prev], ADAPT_NAMES[st],
                 st == VCS_ADAPT ? " (Set service applied the learned sensitivity)" : "");
        log_msg(s, VCS_LOG_EVENT, buf);
    }
}

/* Set transposed-DF-II section states to the steady state of input x0. */
static void filter_steady_start(const double (*sos)[5], int ns, double *z, double x0) {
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
static double filter_step(const double (*sos)[5], int ns, double *z, double x) {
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

/* Eqs. (9)-(11): one unsteady sample into err_us and the ring buffers;
 * returns est_err (eq. 10).  VirtualCollisionSensor._push_unsteady. */
static double push_unsteady(VcsJoint *j, double *buf_err, double *buf_dev, double r_abs,
                            int32_t buf_len) {
    double err_us, big_err, d, d2, mean_dev;
    int32_t pos;
    if (r_abs > j->us_max) j->us_max = r_abs;
    err_us = j->us_max;
    pos = j->buf_pos;
    if (j->buf_n == buf_len) {
        j->sum_err -= buf_err[pos];
        j->sum_dev -= buf_dev[pos];
    } else {
        j->buf_n += 1;
    }
    buf_err[pos] = err_us;
    j->sum_err += err_us;
    big_err = j->sum_err / (double)j->buf_n;                  /* eq. (11) */
    d = big_err - err_us;
    d2 = d * d;
    buf_dev[pos] = d2;
    j->sum_dev += d2;
    j->buf_pos = pos + 1 < buf_len ? pos + 1 : 0;
    mean_dev = j->sum_dev / (double)j->buf_n;
    if (mean_dev < 0.0) mean_dev = 0.0; /* running-sum round-off */
    return big_err + 3.0 * sqrt(mean_dev);                    /* eq. (10) */
}

/* ------------------------------------------------------------------------ */
/* Beyond the paper: the cycle envelope (steps a to f of vcs_fmu/envelope.py) */
/* ------------------------------------------------------------------------ */

/* Occurrences a and b (b after a; partial_b: still being recorded) of the
 * recording are the same segment of the program. */
static int env_same_occurrence(const VcsSensor *s, int32_t a, int32_t b, int partial_b) {
    const size_t n = (size_t)s->n_joints;
    int32_t fa = s->env_seg_first[a], fb = s->env_seg_first[b];
    int32_t na = s->env_seg_nb[a], nb = s->env_seg_nb[b], k, m;
    size_t i;
    if (partial_b) nb -= 1; /* its last bin is not complete */
    m = na < nb ? na : nb;
    for (k = 0; k < m; k++) {
        size_t pa = (size_t)(fa + k) * n, pb = (size_t)(fb + k) * n;
        for (i = 0; i < n; i++) {
            double tol = s->jparams[i].envelope_match_tol;
            if (fabs(s->env_rlo[pa + i] - s->env_rlo[pb + i]) > tol ||
                fabs(s->env_rhi[pa + i] - s->env_rhi[pb + i]) > tol)
                return 0;
        }
    }
    return 1;
}

/* Step f: find the period of the recording and unite its occurrences. */
static void env_fold(VcsSensor *s) {
    VcsEnvelope *E = &s->env;
    const size_t n = (size_t)s->n_joints;
    double *rlo = s->env_rlo, *rhi = s->env_rhi, *lo = s->env_lo, *hi = s->env_hi;
    int32_t K = E->n_occ, M, period = 0, k, m;
    if (K < 2) {
        E->mode = VCS_ENV_STANDBY;
        return;
    }
    for (M = 1; M <= K / 2; M++) {
        int ok = 1;
        for (k = 0; k < K - M; k++) {
            if (!env_same_occurrence(s, k, k + M, k + M == K - 1)) {
                ok = 0;
                break;
            }
        }
        if (ok) {
            period = M;
            break;
        }
    }
    if (period == 0) {
        E->mode = VCS_ENV_STANDBY;
        return;
    }
    for (m = 0; m < period; m++) {
        int32_t fm = s->env_seg_first[m], last = s->env_seg_nb[m] - 1;
        for (k = m + period; k < K; k += period) {
            int32_t fk = s->env_seg_first[k], b;
            for (b = 0; b < s->env_seg_nb[k]; b++) {
                size_t dst = (size_t)(fm + (b < last ? b : last)) * n;
                size_t src = (size_t)(fk + b) * n;
                size_t i;
                for (i = 0; i < n; i++) {
                    if (hi[src + i] > hi[dst + i]) hi[dst + i] = hi[src + i];
                    if (lo[src + i] < lo[dst + i]) lo[dst + i] = lo[src + i];
                    if (rhi[src + i] > rhi[dst + i]) rhi[dst + i] = rhi[src + i];
                    if (rlo[src + i] < rlo[dst + i]) rlo[dst + i] = rlo[src + i];
                }
            }
        }
    }
    /* each bin's band: the union with its neighbours in the segment */
    for (m = 0; m < period; m++) {
        int32_t fm = s->env_seg_first[m], nb = s->env_seg_nb[m], b;
        size_t i;
        for (i = 0; i < n; i++) {
            double prev_hi = hi[(size_t)fm * n + i], prev_lo = lo[(size_t)fm * n + i];
            for (b = 0; b < nb; b++) {
                size_t k = (size_t)(fm + b) * n + i;
                double cur_hi = hi[k], cur_lo = lo[k];
                double h = cur_hi > prev_hi ? cur_hi : prev_hi;
                double lw = cur_lo < prev_lo ? cur_lo : prev_lo;
                if (b + 1 < nb) {
                    if (hi[k + n] > h) h = hi[k + n];
                    if (lo[k + n] < lw) lw = lo[k + n];
                }
                hi[k] = h;
                lo[k] = lw;
                prev_hi = cur_hi;
                prev_lo = cur_lo;
            }
        }
    }
    E->n_seg = period;
    E->used = s->env_seg_first[period - 1] + s->env_seg_nb[period - 1];
    /* the live segment: K - 1, or later by the move starts not recorded */
    E->cur = (int32_t)(((int64_t)K - 1 + E->n_late) % period);
    E->mode = VCS_ENV_ARMED;
}

/* Learning: a new bin for the occurrence being recorded (or overflow).  A
 * joint whose sample is a collision or an input fault starts its band empty. */
static void env_open_bin(VcsSensor *s) {
    VcsEnvelope *E = &s->env;
    const size_t n = (size_t)s->n_joints;
    size_t base, i;
    if (E->used >= s->params.envelope_bins) {
        E->overflow = 1;
        return;
    }
    base = (size_t)E->used * n;
    for (i = 0; i < n; i++) {
        const VcsJoint *j = &s->joints[i];
        s->env_rlo[base + i] = j->ym;
        s->env_rhi[base + i] = j->ym;
        if (j->out.collision || j->out.input_fault) {
            s->env_hi[base + i] = -INFINITY;
            s->env_lo[base + i] = INFINITY;
        } else {
            s->env_hi[base + i] = j->out.residue;
            s->env_lo[base + i] = j->out.residue;
        }
    }
    E->used += 1;
    s->env_seg_nb[E->n_occ - 1] += 1;
}

/* Learning: one more sample into the bin being recorded. */
static void env_record(VcsSensor *s) {
    const size_t n = (size_t)s->n_joints;
    const size_t base = (size_t)(s->env.used - 1) * n;
    size_t i;
    for (i = 0; i < n; i++) {
        const VcsJoint *j = &s->joints[i];
        size_t k = base + i;
        double y = j->ym, r = j->out.residue;
        if (j->out.input_fault) continue;
        if (y < s->env_rlo[k]) s->env_rlo[k] = y;
        if (y > s->env_rhi[k]) s->env_rhi[k] = y;
        if (!j->out.collision) {
            if (r > s->env_hi[k]) s->env_hi[k] = r;
            if (r < s->env_lo[k]) s->env_lo[k] = r;
        }
    }
}

/* I_DM,f of every joint (but faulty ones) in the learned range of bin k, within tol. */
static int env_on_program(const VcsSensor *s, int32_t k) {
    const size_t n = (size_t)s->n_joints;
    const size_t base = (size_t)k * n;
    size_t i;
    for (i = 0; i < n; i++) {
        const VcsJoint *j = &s->joints[i];
        double tol = s->jparams[i].envelope_match_tol;
        if (j->out.input_fault) continue;
        if (j->ym < s->env_rlo[base + i] - tol || j->ym > s->env_rhi[base + i] + tol) return 0;
    }
    return 1;
}

/* Step e: the band of bin k moves towards the range of R over its visit. */
static void env_adapt(VcsSensor *s, int32_t k) {
    const size_t n = (size_t)s->n_joints;
    const size_t base = (size_t)k * n;
    double a = (double)s->envelope_bin_samples * s->params.dt / s->params.envelope_tau_s;
    size_t i;
    if (a > 1.0) a = 1.0;
    for (i = 0; i < n; i++) {
        size_t j = base + i;
        if (s->env_lo[j] <= s->env_hi[j]) {
            if (s->env_vhi[i] > s->env_hi[j]) s->env_hi[j] += a * (s->env_vhi[i] - s->env_hi[j]);
            if (s->env_vlo[i] < s->env_lo[j]) s->env_lo[j] += a * (s->env_vlo[i] - s->env_lo[j]);
        }
    }
}

/* One sample of the cycle envelope, after steps 1 to 7 of every joint and
 * before their steps 8 to 10 (vcs_fmu/envelope.py, envelope_step): sets
 * out.envelope_collision, OR-s it into out.collision and returns 1 if it
 * flagged a joint.  Reads I_DM,f (ym), R, the collision flags and input
 * faults of this sample and the state of the sensitivity FSM. */
static int envelope_step(VcsSensor *s) {
    VcsEnvelope *E = &s->env;
    const VcsParams *p = &s->params;
    const int32_t n = s->n_joints;
    const int32_t adapt_state = s->adapt_state;
    const double inv_dt = 1.0 / p->dt;
    int32_t i, nb, b, first;
    size_t base;
    int active = 0, move_start, new_bin = 0, froze = 0, any_col = 0, any_env = 0;

    for (i = 0; i < n; i++) s->joints[i].out.envelope_collision = 0;
    if (E->mode == VCS_ENV_OFF) return 0;

    /* a. Mode, from the sensitivity FSM. */
    if (adapt_state == VCS_INIT) {
        E->mode = VCS_ENV_LEARNING;
        E->n_occ = 0;
        E->used = 0;
        E->overflow = 0;
        E->n_late = 0;
        E->n_seg = 0;
        E->v_bin = -1;
    } else if (E->mode == VCS_ENV_LEARNING && adapt_state != VCS_LEARNING) {
        env_fold(s);
        if (s->log != NULL) {
            char buf[160];
            if (E->mode == VCS_ENV_ARMED)
                snprintf(buf, sizeof buf, "sample %lld: cycle envelope armed: %d segments per"
                         " cycle, %d bins", (long long)s->k, (int)E->n_seg, (int)E->used);
            else
                snprintf(buf, sizeof buf, "sample %lld: cycle envelope not learned: the"
                         " model currents did not repeat (or needed more than envelope_bins)",
                         (long long)s->k);
            log_msg(s, VCS_LOG_EVENT, buf);
        }
    }

    /* b. Program clock, from I_DM,f. */
    if (!E->started) {
        for (i = 0; i < n; i++) {
            s->env_yp[i] = s->joints[i].ym;
            s->env_dp[i] = 0.0;
        }
        E->started = 1;
    }
    for (i = 0; i < n; i++) {
        double y = s->joints[i].ym, d, dd;
        if (s->joints[i].out.input_fault) {
            /* I_DM,f is held: keep the derivatives, judge by the last one */
            if (fabs(s->env_dp[i]) > s->jparams[i].steady_rate_limit) active = 1;
            continue;
        }
        d = (y - s->env_yp[i]) * inv_dt;
        dd = (d - s->env_dp[i]) * inv_dt;
        s->env_yp[i] = y;
        s->env_dp[i] = d;
        if (fabs(d) > s->jparams[i].steady_rate_limit ||
            fabs(dd) > s->jparams[i].steady_accel_limit)
            active = 1;
    }
    move_start = active && E->quiet >= 1;
    E->quiet = active ? 0 : E->quiet + 1;
    if (move_start) {
        E->t_bin = 0;
        E->t_pos = 0;
        E->frozen = 0;
        E->in_seg = 1;
        new_bin = 1;
    } else if (E->in_seg) {
        E->t_pos += 1;
        if (E->t_pos == s->envelope_bin_samples) {
            E->t_pos = 0;
            if (!E->frozen) {
                if (E->quiet >= s->envelope_quiet_samples) {
                    E->frozen = 1;
                    froze = 1;
                } else {
                    E->t_bin += 1;
                    new_bin = 1;
                }
            }
        }
    }

    /* c. Learning: record the segments. */
    if (E->mode == VCS_ENV_LEARNING) {
        if (adapt_state != VCS_LEARNING) goto done;
        if (E->overflow) {
            /* the recording is full: count the segments it no longer records */
            if (move_start && E->n_late < INT32_MAX) E->n_late += 1;
            goto done;
        }
        if (move_start) {
            if (E->n_occ < p->envelope_bins) {
                s->env_seg_first[E->n_occ] = E->used;
                s->env_seg_nb[E->n_occ] = 0;
                E->n_occ += 1;
                env_open_bin(s);
            } else {
                E->overflow = 1;
                E->n_late = 1;
            }
        } else if (E->n_occ > 0) {
            if (new_bin)
                env_open_bin(s);
            else
                env_record(s);
        }
        goto done;
    }
    if (E->mode != VCS_ENV_ARMED) goto done;

    /* d. Tracking: the live segment must follow the learned program. */
    if (move_start) E->cur = E->cur + 1 < E->n_seg ? E->cur + 1 : 0;
    nb = s->env_seg_nb[E->cur];
    first = s->env_seg_first[E->cur];
    b = E->t_bin < nb ? E->t_bin : nb - 1;
    if ((!move_start && active && E->t_bin >= nb) || (froze && E->t_bin < nb - 2) ||
        !env_on_program(s, first + b)) {
        E->mode = VCS_ENV_STANDBY;
        goto done;
    }

    /* e. Adaptation at the end of a bin's visit, then the test. */
    {
        const int32_t kb = first + b;
        if (move_start || kb != E->v_bin) {
            if (E->v_bin >= 0 && !E->v_spoiled) env_adapt(s, E->v_bin);
            E->v_bin = kb;
            E->v_spoiled = 0;
            for (i = 0; i < n; i++) {
                s->env_vlo[i] = INFINITY;
                s->env_vhi[i] = -INFINITY;
            }
        }
        base = (size_t)kb * (size_t)n;
    }
    for (i = 0; i < n; i++) {
        VcsJointOutput *o = &s->joints[i].out;
        double h, lw, r;
        if (o->input_fault) {
            any_col = any_col || o->collision;
            continue;
        }
        r = o->residue;
        if (r > s->env_vhi[i]) s->env_vhi[i] = r;
        if (r < s->env_vlo[i]) s->env_vlo[i] = r;
        h = s->env_hi[base + (size_t)i];
        lw = s->env_lo[base + (size_t)i];
        if (lw <= h) {
            double m = p->envelope_margin * s->jparams[i].coll_bias0;
            if (r > h + m || r < lw - m) {
                if (!o->collision && s->log != NULL) {
                    char buf[160];
                    snprintf(buf, sizeof buf, "sample %lld: joint %d: envelope collision,"
                             " R = %.6g A outside [%.6g, %.6g] A", (long long)s->k,
                             (int)i + 1, r, lw - m, h + m);
                    log_msg(s, VCS_LOG_EVENT, buf);
                }
                o->envelope_collision = 1;
                o->collision = 1;
                any_env = 1;
            }
        }
        any_col = any_col || o->collision;
    }
    if (any_col) E->v_spoiled = 1; /* the visit's range holds a flagged sample: never applied */
done:
    if (E->mode == VCS_ENV_STANDBY && !s->envelope_standby && s->log != NULL) {
        char buf[160];
        snprintf(buf, sizeof buf, "sample %lld: cycle envelope stands down until the next"
                 " adaptation request", (long long)s->k);
        log_msg(s, VCS_LOG_EVENT, buf);
    }
    s->envelope_standby = E->mode == VCS_ENV_STANDBY;
    return any_env;
}

/* (m % ts_n) == 0 for m >= 0, ts_n >= 1; a 32-bit division when both fit
 * (several times cheaper than a 64-bit one on common x86 cores). */
static int steady_period_starts(int64_t m, int64_t ts_n) {
    if ((uint64_t)m <= UINT32_MAX && (uint64_t)ts_n <= UINT32_MAX)
        return (uint32_t)m % (uint32_t)ts_n == 0;
    return m % ts_n == 0;
}

/* One sample for all joints (VirtualCollisionSensor._update). */
static void update(VcsSensor *s, const double *meas, const double *model, int req) {
    const VcsParams *p = &s->params;
    const double dt = p->dt;
    const double inv_dt = 1.0 / dt;
    const double a_n = dt / p->noise_tau_s;
    const double noise_k = p->noise_k;
    const double impulse_k = p->impulse_k;
    const double delta = p->delta;
    const double alpha = p->alpha;
    const int32_t buf_len = p->us_buffer_len;
    const int64_t ts_n = s->ts_steady_samples;
    const int64_t dwell_n = s->unsafe_dwell_samples;
    const double entry_ratio = p->steady_entry_ratio;
    const double growth_f = 1.0 + p->learning_growth_tol;
    const int ns = s->n_sections;
    const double (*sos)[5] = (const double (*)[5])s->sos;
    const size_t cap = (size_t)s->buffer_capacity;
    double decay;
    /* exp() of eq. (14) depends on the joint only through t_adapt: joints
     * with the same count (all of them after the Set service) share one
     * call per sample.  Same arguments, same result: no bit changes. */
    int64_t decay_count = -1;
    double decay_value = 1.0;
    int active, learning, env_on, any_col = 0, any_fault = 0;
    int32_t i;

    adapt_fsm(s, req);
    env_on = s->env.mode != VCS_ENV_OFF;
    active = s->adapt_active;
    learning = s->adapt_state == VCS_INIT || s->adapt_state == VCS_LEARNING;

    for (i = 0; i < s->n_joints; i++) {
        VcsJoint *j = &s->joints[i];
        const VcsJointParams *jp = &s->jparams[i];
        double *buf_err = s->buf_err + (size_t)i * cap;
        double *buf_dev = s->buf_dev + (size_t)i * cap;
        double x_i = meas[i], x_m = model[i];
        double y_i, y_m, d_i, d_m, dd_m, r, r_abs, sigma, band, e, dev;
        double m_err, cb, thr, thri, rate_m, acc_m;
        int s_i, s_m, prev_state, state, tested, col, push;
        VcsJointScratch *sc = &s->scratch[i];

        sc->taken = 0;
        if (!(isfinite(x_i) && isfinite(x_m))) {
            /* Input fault: hold the state, assert the collision. */
            if (!j->out.input_fault && s->log != NULL) {
                char buf[160];
                snprintf(buf, sizeof buf,
                         "sample %lld: joint %d: %s current is not finite (%s): input fault,"
                         " collision asserted",
                         (long long)s->k, (int)i + 1, isfinite(x_i) ? "model" : "measured",
                         isnan(isfinite(x_i) ? x_m : x_i) ? "NaN" : "Inf");
                log_msg(s, VCS_LOG_WARNING, buf);
            }
            j->out.residue = j->o_res;
            j->out.model_error = j->m_err;
            j->out.coll_bias = j->o_cb;
            j->out.threshold = j->o_thr;
            j->out.threshold_ident = j->o_thri;
            j->out.collision = 1;
            j->out.joint_state = j->state;
            j->out.input_fault = 1;
            any_col = 1;
            any_fault = 1;
            continue;
        }

        /* 1. Pre-processing: the same low-pass on both currents. */
        if (!j->init) {
            filter_steady_start(sos, ns, j->zi, x_i);
            filter_steady_start(sos, ns, j->zm, x_m);
        }
        y_i = filter_step(sos, ns, j->zi, x_i);
        y_m = filter_step(sos, ns, j->zm, x_m);
        if (!j->init) {
            j->yi = y_i;
            j->ym = y_m;
        }
        d_i = (y_i - j->yi) * inv_dt;
        d_m = (y_m - j->ym) * inv_dt;
        dd_m = (d_m - j->dm) * inv_dt;
        j->yi = y_i;
        j->ym = y_m;
        j->di = d_i;
        j->dm = d_m;

        /* 2. Residue, eq. (1). */
        r = y_i - y_m;
        r_abs = fabs(r);

        /* 3. Motion FSM (Sections 3.2, 3.2.1; the graph in sensor.py). */
        sigma = sqrt(j->var);
        if (sigma < jp->noise_floor) sigma = jp->noise_floor;
        band = noise_k * sigma;
        e = d_i - d_m;
        dev = e - j->mu;
        s_i = d_i > band ? 1 : (d_i < -band ? -1 : 0);
        s_m = d_m > band ? 1 : (d_m < -band ? -1 : 0);
        if (s_m != 0 && s_m != j->trend_dm) {
            j->trend_dm = s_m;
            j->last_changed_i = 0;
        }
        if (s_i != 0 && s_i != j->trend_i) {
            j->trend_i = s_i;
            j->last_changed_i = 1;
        }
        prev_state = j->state;
        if (!j->init) prev_state = -1; /* first sample: enter whichever state */
        rate_m = fabs(d_m);
        acc_m = fabs(dd_m);
        if (prev_state == VCS_STEADY) {
            /* steady is left, for the moving state, past its limits */
            if (rate_m > jp->steady_rate_limit || acc_m > jp->steady_accel_limit)
                state = VCS_MOVING;
            else
                state = VCS_STEADY;
        } else if (rate_m <= entry_ratio * jp->steady_rate_limit &&
                   acc_m <= entry_ratio * jp->steady_accel_limit)
            state = VCS_STEADY;                 /* steady (I_DM only), within the hysteresis */
        else if (fabs(dev) > impulse_k * sigma)
            state = VCS_IMPULSE;                         /* impulse */
        else if (fabs(dev) <= band)
            state = VCS_MOVING;                          /* moving, Figure 8a */
        else if (s_i != 0 && s_i == s_m)
            state = VCS_MOVING;                          /* moving, Figure 8b */
        else if (j->last_changed_i)
            state = VCS_REVERSING;                       /* reversing */
        else
            state = VCS_REVERSING_DM;                    /* reversing_dm */
        if (state == VCS_MOVING && prev_state >= VCS_REVERSING && j->unsafe_n < dwell_n)
            state = prev_state; /* minimum dwell in the unsafe states */
        if (state >= VCS_REVERSING) j->unsafe_n = prev_state >= VCS_REVERSING ? j->unsafe_n + 1 : 1;
        j->state = state;

        /* 4. Model error estimate. */
        push = 0;
        if (state == VCS_STEADY) {
            double err_ss;
            if (prev_state != VCS_STEADY) {
                /* entering the steady state at t_ss, eq. (7) */
                j->ss_rt = j->init ? j->r_prev : r_abs;
                j->ss_max = r_abs;
                j->ss_sum = 0.0;
                j->ss_n = 0;
            }
            if (r_abs > j->ss_max) j->ss_max = r_abs;
            j->ss_sum += j->ss_max;
            j->ss_n += 1;
            err_ss = (j->ss_rt + j->ss_sum) / (double)(j->ss_n + 1); /* eq. (7) */
            if (steady_period_starts(j->ss_n - 1, ts_n)) j->m_ss = err_ss; /* eq. (8) */
            m_err = j->m_ss;
        } else {
            if (prev_state == VCS_STEADY || prev_state == -1)
                j->us_max = 0.0; /* entering an unsteady state */
            if (state == VCS_MOVING || prev_state == VCS_STEADY || prev_state == -1) {
                /* moving (no test): the estimator takes this sample now (with the
                 * envelope on, what it overwrites is kept, so that step 10 can take
                 * the sample back out if the envelope flags it) */
                double est_err;
                if (env_on) {
                    int32_t pos = j->buf_pos;
                    sc->taken = 1;
                    sc->t_us_max = j->us_max;
                    sc->t_buf_pos = pos;
                    sc->t_buf_n = j->buf_n;
                    sc->t_sum_err = j->sum_err;
                    sc->t_sum_dev = j->sum_dev;
                    sc->t_buf_err = buf_err[pos];
                    sc->t_buf_dev = buf_dev[pos];
                    sc->t_m_us = j->m_us;
                }
                est_err = push_unsteady(j, buf_err, buf_dev, r_abs, buf_len);
                j->m_us = delta * est_err + (1.0 - delta) * j->us_max; /* eq. (9) */
            } else {
                push = 1; /* unsafe: test first, learn after */
            }
            m_err = j->m_us;
        }
        j->m_err = m_err;

        /* 5. Sensitivity, eq. (14) (Remark 3: Coll_0 until adaptation). */
        if (active) {
            if (j->adapt_count != decay_count) {
                decay_count = j->adapt_count;
                decay_value = exp(-((double)decay_count * dt) / p->tau_a_s);
            }
            decay = decay_value;
            cb = j->c_target + decay * (j->c0 - j->c_target);
        }
        else
            cb = j->c0;

        /* 6. Thresholds, eqs. (4), (17), (12). */
        thr = alpha * (m_err + cb);
        thri = m_err + j->c_ident;

        /* 7. Collision test, eq. (3), skipped in the moving state. */
        tested = state != VCS_MOVING;
        col = tested && r_abs > thr;

        if (col && !j->out.collision && s->log != NULL) {
            char buf[160];
            snprintf(buf, sizeof buf, "sample %lld: joint %d: collision, |R| = %.6g A > S_coll"
                     " = %.6g A", (long long)s->k, (int)i + 1, r_abs, thr);
            log_msg(s, VCS_LOG_EVENT, buf);
        }
        j->r_prev = r_abs;
        j->init = 1;
        j->o_res = r;
        j->o_cb = cb;
        j->o_thr = thr;
        j->o_thri = thri;
        j->out.residue = r;
        j->out.model_error = m_err;
        j->out.coll_bias = cb;
        j->out.threshold = thr;
        j->out.threshold_ident = thri;
        j->out.collision = col;
        j->out.joint_state = state;
        j->out.input_fault = 0;
        any_col |= col;
        sc->r_abs = r_abs;
        sc->m_err = m_err;
        sc->cb = cb;
        sc->thr = thr;
        sc->thri = thri;
        sc->dev = dev;
        sc->band = band;
        sc->tested = tested;
        sc->push = push;
        sc->state = state;
    }
    /* Beyond the paper: the cycle envelope, OR-ed into the collision flags. */
    any_col |= envelope_step(s);

    /* Steps 8 to 10 of every joint come after both tests: a sample the envelope
     * flagged on joint i stays out of joint i's learning (the bias block, eq. 13,
     * and step 10) as a sample over the paper's threshold stays out of step 10. */
    for (i = 0; i < s->n_joints; i++) {
        VcsJoint *j = &s->joints[i];
        VcsJointScratch *sc = &s->scratch[i];
        double *buf_err = s->buf_err + (size_t)i * cap;
        double *buf_dev = s->buf_dev + (size_t)i * cap;
        const int env = j->out.envelope_collision;
        const double r_abs = sc->r_abs, m_err = sc->m_err, cb = sc->cb, thr = sc->thr;
        const double thri = sc->thri, dev = sc->dev, band = sc->band;
        const int tested = sc->tested, push = sc->push, state = sc->state;
        int over;
        if (j->out.input_fault) continue;

        /* 8. Bias estimation block (Figure 9), eq. (13), eq. (16), in parallel
         * with the main test. */
        if (tested && r_abs > thri && !env) {
            j->c_ident = r_abs - m_err;
            if (learning && j->c_ident > j->g_ref * growth_f) {
                /* the value Set would apply, max(Coll_Ident, coll_bias_min), grew */
                j->g_ref = j->c_ident;
                s->growth_sample = s->k;
            }
            if (active) {
                double mn = bias_floor(s, i);
                j->c0 = cb;
                j->c_target = (mn > j->c_ident) ? mn : j->c_ident;
                j->adapt_count = 0;
            }
        }

        /* 9. With the adaptation active, this joint's t_adapt advances by dt
         * (it is 0 on the sample of the Set service or of a new estimate). */
        if (active) j->adapt_count += 1;

        /* 10. Learning after the test: the unsteady estimator takes an unsafe
         * sample, and the noise statistics a steady or moving one, unless its
         * residue is over the threshold. */
        over = r_abs > thr || env;
        if (env && sc->taken) {
            /* the envelope flagged a sample the estimator took in step 4: out again */
            int32_t pos = sc->t_buf_pos;
            j->us_max = sc->t_us_max;
            j->buf_pos = pos;
            j->buf_n = sc->t_buf_n;
            j->sum_err = sc->t_sum_err;
            j->sum_dev = sc->t_sum_dev;
            buf_err[pos] = sc->t_buf_err;
            buf_dev[pos] = sc->t_buf_dev;
            j->m_us = sc->t_m_us;
        }
        if (push && !over) (void)push_unsteady(j, buf_err, buf_dev, r_abs, buf_len);
        if (state <= VCS_MOVING && !over) {
            double dv = dev <= band ? dev : band, w;
            if (dv < -band) dv = -band;
            /* start-up (Remark 2): plain mean and variance of the first
             * VCS_STAT_START_SAMPLES samples, then the exponential weight */
            w = a_n;
            if (j->n_stat < VCS_STAT_START_SAMPLES) {
                j->n_stat += 1;
                if (1.0 / (double)j->n_stat > a_n) w = 1.0 / (double)j->n_stat;
            }
            j->mu += w * dv;
            j->var += w * (dv * dv - j->var);
            if (state == VCS_STEADY) {
                /* the residue's noise, for the noise floor of Coll_bias */
                w = a_n;
                if (j->n_ss < VCS_STAT_START_SAMPLES) {
                    j->n_ss += 1;
                    if (1.0 / (double)j->n_ss > a_n) w = 1.0 / (double)j->n_ss;
                }
                j->var_ss += w * (dv * dv - j->var_ss);
            }
        }
    }
    s->k += 1;
    s->collision_any = any_col;
    s->input_fault_any = any_fault;
}

int vcs_sensor_step(VcsSensor *s, const double *meas, const double *model, int req) {
    if (s == NULL || meas == NULL || model == NULL || !s->configured) return -1;
    update(s, meas, model, req ? 1 : 0);
    return 0;
}

static void store(const VcsSensor *s, int64_t t, const VcsTraceBuffers *o) {
    const size_t n = (size_t)s->n_joints;
    const size_t row = (size_t)t * n;
    size_t i;
    for (i = 0; i < n; i++) {
        const VcsJointOutput *jo = &s->joints[i].out;
        if (o->residue) o->residue[row + i] = jo->residue;
        if (o->model_error) o->model_error[row + i] = jo->model_error;
        if (o->coll_bias) o->coll_bias[row + i] = jo->coll_bias;
        if (o->threshold) o->threshold[row + i] = jo->threshold;
        if (o->threshold_ident) o->threshold_ident[row + i] = jo->threshold_ident;
        if (o->collision) o->collision[row + i] = (uint8_t)jo->collision;
        if (o->joint_state) o->joint_state[row + i] = (int8_t)jo->joint_state;
        if (o->input_fault) o->input_fault[row + i] = (uint8_t)jo->input_fault;
        if (o->envelope_collision)
            o->envelope_collision[row + i] = (uint8_t)jo->envelope_collision;
    }
    if (o->collision_any) o->collision_any[t] = (uint8_t)s->collision_any;
    if (o->adapt_state) o->adapt_state[t] = (int8_t)s->adapt_state;
    if (o->envelope_standby) o->envelope_standby[t] = (uint8_t)s->envelope_standby;
}

/* store() with every pointer given: no test per value. */
static void store_all(const VcsSensor *s, int64_t t, const VcsTraceBuffers *o) {
    const size_t n = (size_t)s->n_joints;
    const size_t row = (size_t)t * n;
    const VcsJoint *joints = s->joints;
    double *restrict res = o->residue + row, *restrict merr = o->model_error + row;
    double *restrict cb = o->coll_bias + row, *restrict thr = o->threshold + row;
    double *restrict thri = o->threshold_ident + row;
    uint8_t *restrict col = o->collision + row, *restrict flt = o->input_fault + row;
    uint8_t *restrict ecol = o->envelope_collision + row;
    int8_t *restrict st = o->joint_state + row;
    size_t i;
    for (i = 0; i < n; i++) {
        const VcsJointOutput *jo = &joints[i].out;
        res[i] = jo->residue;
        merr[i] = jo->model_error;
        cb[i] = jo->coll_bias;
        thr[i] = jo->threshold;
        thri[i] = jo->threshold_ident;
        col[i] = (uint8_t)jo->collision;
        st[i] = (int8_t)jo->joint_state;
        flt[i] = (uint8_t)jo->input_fault;
        ecol[i] = (uint8_t)jo->envelope_collision;
    }
    o->collision_any[t] = (uint8_t)s->collision_any;
    o->adapt_state[t] = (int8_t)s->adapt_state;
    o->envelope_standby[t] = (uint8_t)s->envelope_standby;
}

static int stores_all(const VcsTraceBuffers *o) {
    return o->residue && o->model_error && o->coll_bias && o->threshold &&
           o->threshold_ident && o->collision && o->collision_any && o->joint_state &&
           o->adapt_state && o->input_fault && o->envelope_collision && o->envelope_standby;
}

int vcs_sensor_run(VcsSensor *s, int64_t T, const double *meas, const double *model,
                   const uint8_t *req, int hold, const VcsTraceBuffers *out) {
    int64_t t;
    const size_t n = s == NULL ? 0 : (size_t)s->n_joints;
    if (s == NULL || meas == NULL || model == NULL || !s->configured || T < 0) return -1;
    if (out != NULL && stores_all(out)) {
        for (t = 0; t < T; t++) {
            const size_t row = hold ? 0 : (size_t)t * n;
            int r = req == NULL ? 0 : (req[hold ? 0 : t] != 0);
            update(s, meas + row, model + row, r);
            store_all(s, t, out);
        }
        return 0;
    }
    for (t = 0; t < T; t++) {
        const size_t row = hold ? 0 : (size_t)t * n;
        int r = req == NULL ? 0 : (req[hold ? 0 : t] != 0);
        update(s, meas + row, model + row, r);
        if (out != NULL) store(s, t, out);
    }
    return 0;
}

const VcsJointOutput *vcs_sensor_output(const VcsSensor *s, int32_t joint) {
    if (s == NULL || joint < 0 || joint >= s->n_joints) return NULL;
    return &s->joints[joint].out;
}

int vcs_sensor_outputs_packed(const VcsSensor *s, double *out) {
    size_t i, n;
    if (s == NULL || out == NULL) return -1;
    n = (size_t)s->n_joints;
    for (i = 0; i < n; i++) {
        const VcsJointOutput *jo = &s->joints[i].out;
        out[i] = jo->residue;
        out[n + i] = jo->model_error;
        out[2 * n + i] = jo->coll_bias;
        out[3 * n + i] = jo->threshold;
        out[4 * n + i] = jo->threshold_ident;
        out[5 * n + i] = jo->collision ? 1.0 : 0.0;
        out[6 * n + i] = (double)jo->joint_state;
        out[7 * n + i] = jo->input_fault ? 1.0 : 0.0;
        out[8 * n + i] = jo->envelope_collision ? 1.0 : 0.0;
    }
    out[9 * n] = s->collision_any ? 1.0 : 0.0;
    out[9 * n + 1] = (double)s->adapt_state;
    out[9 * n + 2] = s->envelope_standby ? 1.0 : 0.0;
    return 0;
}

int vcs_sensor_collision_any(const VcsSensor *s) { return s == NULL ? 0 : s->collision_any; }
int vcs_sensor_input_fault_any(const VcsSensor *s) { return s == NULL ? 0 : s->input_fault_any; }
int vcs_sensor_adapt_state(const VcsSensor *s) { return s == NULL ? 0 : s->adapt_state; }
int64_t vcs_sensor_sample_count(const VcsSensor *s) { return s == NULL ? 0 : s->k; }
int64_t vcs_sensor_set_sample(const VcsSensor *s) { return s == NULL ? -1 : s->set_sample; }
int64_t vcs_sensor_learning_end_sample(const VcsSensor *s) {
    return s == NULL ? -1 : s->learn_end_sample;
}
int64_t vcs_sensor_growth_sample(const VcsSensor *s) { return s == NULL ? 0 : s->growth_sample; }

int vcs_sensor_envelope_mode(const VcsSensor *s) { return s == NULL ? 0 : s->env.mode; }
int vcs_sensor_envelope_standby(const VcsSensor *s) {
    return s == NULL ? 0 : s->envelope_standby;
}

double vcs_sensor_coll_ident(const VcsSensor *s, int32_t joint) {
    if (s == NULL || joint < 0 || joint >= s->n_joints) return 0.0;
    return s->joints[joint].c_ident;
}

/* ------------------------------------------------------------------------ */
/* State serialisation                                                      */
/* ------------------------------------------------------------------------ */
/*
 * Layout: header, VcsParams, n VcsJointParams, the scalar state, n VcsJoint,
 * then per joint buf_n values of buf_err and of buf_dev; then the cycle
 * envelope: EnvScalars, yp and dp (n each), rlo, rhi, lo and hi of the bins in use
 * (used x n each) and seg_first, seg_nb of its segments (env_seg_count).  A
 * raw copy of the structs: a state restores into the same build on the same
 * platform (what FMI asks of a serialised FMU state).
 */

typedef struct {
    uint32_t magic;
    uint32_t version;
    int32_t n_joints;
    int32_t configured;
    uint64_t size;
    uint64_t struct_sizes;   /* sizes of the structs, a cheap layout check */
} StateHeader;

typedef struct {
    int32_t n_sections;
    double sos[VCS_MAX_SECTIONS][5];
    int64_t ts_steady_samples, learning_samples, unsafe_dwell_samples, learning_stable_samples;
    double noise_ratio;
    int32_t adapt_state, req_prev;
    int64_t learn_count;
    int32_t adapt_active;
    int64_t k, set_sample, learn_end_sample, growth_sample;
    int32_t collision_any, input_fault_any;
} StateScalars;

typedef struct {
    int64_t envelope_bin_samples, envelope_quiet_samples;
    int32_t envelope_standby, pad;
    VcsEnvelope env;
} EnvScalars;

static uint64_t struct_sizes(void) {
    return ((uint64_t)sizeof(VcsParams) << 48) ^ ((uint64_t)sizeof(VcsJointParams) << 32) ^
           ((uint64_t)sizeof(VcsJoint) << 16) ^ (uint64_t)sizeof(StateScalars) ^
           ((uint64_t)sizeof(EnvScalars) << 8);
}

/* Segment entries in use: the learned cycle once folded, else the recording. */
static int32_t env_seg_count(const VcsEnvelope *E) {
    return E->n_seg > 0 ? E->n_seg : E->n_occ;
}

/* Bytes of the envelope part of a serialised state. */
static size_t env_state_size(int32_t n, const VcsEnvelope *E) {
    return sizeof(EnvScalars) + 4 * (size_t)n * sizeof(double) +
           4 * (size_t)E->used * (size_t)n * sizeof(double) +
           2 * (size_t)env_seg_count(E) * sizeof(int32_t);
}

size_t vcs_sensor_state_size(const VcsSensor *s) {
    size_t size;
    int32_t i;
    if (s == NULL) return 0;
    size = sizeof(StateHeader) + sizeof(VcsParams) +
           (size_t)s->n_joints * (sizeof(VcsJointParams) + sizeof(VcsJoint)) +
           sizeof(StateScalars);
    for (i = 0; i < s->n_joints; i++) size += 2 * (size_t)s->joints[i].buf_n * sizeof(double);
    return size + env_state_size(s->n_joints, &s->env);
}

size_t vcs_sensor_state_get(const VcsSensor *s, void *buf, size_t size) {
    size_t need = vcs_sensor_state_size(s), n;
    StateHeader h;
    StateScalars sc;
    char *w = (char *)buf;
    int32_t i;
    if (s == NULL || buf == NULL || size < need) return 0;
    memset(&h, 0, sizeof h);
    h.magic = VCS_STATE_MAGIC;
    h.version = VCS_CORE_VERSION;
    h.n_joints = s->n_joints;
    h.configured = s->configured;
    h.size = (uint64_t)need;
    h.struct_sizes = struct_sizes();
    memset(&sc, 0, sizeof sc);
    sc.n_sections = s->n_sections;
    memcpy(sc.sos, s->sos, sizeof sc.sos);
    sc.ts_steady_samples = s->ts_steady_samples;
    sc.learning_samples = s->learning_samples;
    sc.unsafe_dwell_samples = s->unsafe_dwell_samples;
    sc.noise_ratio = s->noise_ratio;
    sc.learning_stable_samples = s->learning_stable_samples;
    sc.learn_end_sample = s->learn_end_sample;
    sc.growth_sample = s->growth_sample;
    sc.adapt_state = s->adapt_state;
    sc.req_prev = s->req_prev;
    sc.learn_count = s->learn_count;
    sc.adapt_active = s->adapt_active;
    sc.k = s->k;
    sc.set_sample = s->set_sample;
    sc.collision_any = s->collision_any;
    sc.input_fault_any = s->input_fault_any;
    memcpy(w, &h, sizeof h);
    w += sizeof h;
    memcpy(w, &s->params, sizeof s->params);
    w += sizeof s->params;
    n = (size_t)s->n_joints;
    memcpy(w, s->jparams, n * sizeof(VcsJointParams));
    w += n * sizeof(VcsJointParams);
    memcpy(w, &sc, sizeof sc);
    w += sizeof sc;
    memcpy(w, s->joints, n * sizeof(VcsJoint));
    w += n * sizeof(VcsJoint);
    for (i = 0; i < s->n_joints; i++) {
        size_t m = (size_t)s->joints[i].buf_n * sizeof(double);
        size_t off = (size_t)i * (size_t)s->buffer_capacity;
        memcpy(w, s->buf_err + off, m);
        w += m;
        memcpy(w, s->buf_dev + off, m);
        w += m;
    }
    {
        /* the cycle envelope */
        EnvScalars es;
        size_t m = (size_t)s->env.used * n * sizeof(double);
        size_t g = (size_t)env_seg_count(&s->env) * sizeof(int32_t);
        memset(&es, 0, sizeof es);
        es.envelope_bin_samples = s->envelope_bin_samples;
        es.envelope_quiet_samples = s->envelope_quiet_samples;
        es.envelope_standby = s->envelope_standby;
        es.env = s->env;
        memcpy(w, &es, sizeof es);
        w += sizeof es;
        memcpy(w, s->env_yp, n * sizeof(double));
        w += n * sizeof(double);
        memcpy(w, s->env_dp, n * sizeof(double));
        w += n * sizeof(double);
        memcpy(w, s->env_vlo, n * sizeof(double));
        w += n * sizeof(double);
        memcpy(w, s->env_vhi, n * sizeof(double));
        w += n * sizeof(double);
        memcpy(w, s->env_rlo, m);
        w += m;
        memcpy(w, s->env_rhi, m);
        w += m;
        memcpy(w, s->env_lo, m);
        w += m;
        memcpy(w, s->env_hi, m);
        w += m;
        memcpy(w, s->env_seg_first, g);
        w += g;
        memcpy(w, s->env_seg_nb, g);
        w += g;
    }
    return need;
}

int vcs_sensor_state_set(VcsSensor *s, const void *buf, size_t size) {
    const char *r = (const char *)buf;
    StateHeader h;
    StateScalars sc;
    EnvScalars env_sc;
    VcsParams params;
    size_t n, need, off, env_off = 0;
    int32_t i;
    if (s == NULL || buf == NULL || size < sizeof h) return -1;
    memcpy(&h, r, sizeof h);
    if (h.magic != VCS_STATE_MAGIC || h.version != VCS_CORE_VERSION ||
        h.n_joints != s->n_joints || h.struct_sizes != struct_sizes() || h.size != size)
        return -1;
    n = (size_t)s->n_joints;
    need = sizeof h + sizeof(VcsParams) + n * (sizeof(VcsJointParams) + sizeof(VcsJoint)) +
           sizeof(StateScalars);
    if (size < need) return -1;
    /* check the content before changing anything */
    memcpy(&params, r + sizeof h, sizeof params);
    if (params.us_buffer_len > s->buffer_capacity || params.us_buffer_len < 1) return -1;
    memcpy(&sc, r + sizeof h + sizeof params + n * sizeof(VcsJointParams), sizeof sc);
    if (sc.n_sections < 0 || sc.n_sections > VCS_MAX_SECTIONS) return -1;
    if (sc.adapt_state < VCS_IDLE || sc.adapt_state > VCS_ADAPT) return -1;
    if (h.configured && (sc.n_sections < 1 || sc.ts_steady_samples < 1 ||
                         sc.learning_stable_samples < 1 || sc.unsafe_dwell_samples < 0))
        return -1;
    off = sizeof h + sizeof params + n * sizeof(VcsJointParams) + sizeof sc;
    {
        size_t total = need;
        for (i = 0; i < s->n_joints; i++) {
            VcsJoint jt;
            memcpy(&jt, r + off + (size_t)i * sizeof(VcsJoint), sizeof jt);
            if (jt.buf_n < 0 || jt.buf_n > params.us_buffer_len || jt.buf_pos < 0 ||
                jt.buf_pos >= params.us_buffer_len || jt.state < VCS_STEADY ||
                jt.state > VCS_IMPULSE || jt.ss_n < 0)
                return -1;
            total += 2 * (size_t)jt.buf_n * sizeof(double);
        }
        /* the cycle envelope: check its scalars and segment table */
        if (size < total + sizeof(EnvScalars)) return -1;
        memcpy(&env_sc, r + total, sizeof env_sc);
        {
            const VcsEnvelope *E = &env_sc.env;
            int32_t cap = s->envelope_capacity, g = env_seg_count(E), k;
            const char *first, *nb;
            if (E->mode < VCS_ENV_OFF || E->mode > VCS_ENV_STANDBY || E->used < 0 ||
                E->used > cap || E->n_occ < 0 || E->n_occ > cap || E->n_seg < 0 ||
                E->n_seg > E->n_occ || E->cur < 0 || (E->n_seg > 0 && E->cur >= E->n_seg) ||
                E->t_bin < 0 || E->t_pos < 0 || E->quiet < 0 ||
                E->v_bin < -1 || E->v_bin >= cap ||
                (E->n_occ > 0 && E->used < 1) ||
                env_sc.envelope_bin_samples < 1 || env_sc.envelope_quiet_samples < 1 ||
                E->t_pos >= env_sc.envelope_bin_samples ||
                (E->mode != VCS_ENV_OFF && params.envelope_bins > cap) ||
                (E->mode == VCS_ENV_ARMED && E->n_seg < 1))
                return -1;
            env_off = total;
            total += env_state_size(s->n_joints, E);
            if (total != size) return -1;
            first = r + total - 2 * (size_t)g * sizeof(int32_t);
            nb = first + (size_t)g * sizeof(int32_t);
            for (k = 0; k < g; k++) {
                int32_t f, c;
                memcpy(&f, first + (size_t)k * sizeof f, sizeof f);
                memcpy(&c, nb + (size_t)k * sizeof c, sizeof c);
                if (f < 0 || c < 0 || f > E->used - c ||
                    (E->mode == VCS_ENV_ARMED && c < 1))
                    return -1;
            }
        }
    }
    /* all good: copy */
    s->params = params;
    memcpy(s->jparams, r + sizeof h + sizeof params, n * sizeof(VcsJointParams));
    s->configured = h.configured;
    s->n_sections = sc.n_sections;
    memcpy(s->sos, sc.sos, sizeof s->sos);
    s->ts_steady_samples = sc.ts_steady_samples;
    s->learning_samples = sc.learning_samples;
    s->unsafe_dwell_samples = sc.unsafe_dwell_samples;
    s->noise_ratio = sc.noise_ratio;
    s->learning_stable_samples = sc.learning_stable_samples;
    s->learn_end_sample = sc.learn_end_sample;
    s->growth_sample = sc.growth_sample;
    s->adapt_state = sc.adapt_state;
    s->req_prev = sc.req_prev;
    s->learn_count = sc.learn_count;
    s->adapt_active = sc.adapt_active;
    s->k = sc.k;
    s->set_sample = sc.set_sample;
    s->collision_any = sc.collision_any;
    s->input_fault_any = sc.input_fault_any;
    memcpy(s->joints, r + off, n * sizeof(VcsJoint));
    off += n * sizeof(VcsJoint);
    for (i = 0; i < s->n_joints; i++) {
        size_t m = (size_t)s->joints[i].buf_n * sizeof(double);
        size_t b = (size_t)i * (size_t)s->buffer_capacity;
        memcpy(s->buf_err + b, r + off, m);
        off += m;
        memcpy(s->buf_dev + b, r + off, m);
        off += m;
    }
    {
        /* the cycle envelope */
        const char *e = r + env_off + sizeof env_sc;
        size_t m = (size_t)env_sc.env.used * n * sizeof(double);
        size_t g = (size_t)env_seg_count(&env_sc.env) * sizeof(int32_t);
        s->envelope_bin_samples = env_sc.envelope_bin_samples;
        s->envelope_quiet_samples = env_sc.envelope_quiet_samples;
        s->envelope_standby = env_sc.envelope_standby;
        s->env = env_sc.env;
        memcpy(s->env_yp, e, n * sizeof(double));
        e += n * sizeof(double);
        memcpy(s->env_dp, e, n * sizeof(double));
        e += n * sizeof(double);
        memcpy(s->env_vlo, e, n * sizeof(double));
        e += n * sizeof(double);
        memcpy(s->env_vhi, e, n * sizeof(double));
        e += n * sizeof(double);
        memcpy(s->env_rlo, e, m);
        e += m;
        memcpy(s->env_rhi, e, m);
        e += m;
        memcpy(s->env_lo, e, m);
        e += m;
        memcpy(s->env_hi, e, m);
        e += m;
        memcpy(s->env_seg_first, e, g);
        e += g;
        memcpy(s->env_seg_nb, e, g);
    }
    return 0;
}
