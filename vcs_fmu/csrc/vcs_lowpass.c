/*
 * The low-pass of step 1 (eq. 1), designed as scipy.signal.butter(...,
 * output="sos") does it, and the noise ratio of its residue.
 */
#include "vcs_internal.h"

#include <string.h>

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

/* sigma_R / sigma_dR/dt of white noise through the low-pass (residue_noise_ratio
 * in sensor.py): dt sqrt(sum h^2 / sum (h_k - h_(k-1))^2) over 20 / (f_c dt)
 * samples of the impulse response h. */
double vcs_residue_noise_ratio(const double (*sos)[5], int n_sections, double cutoff_hz,
                               double dt) {
    double z[2 * VCS_MAX_SECTIONS];
    double prev = 0.0, s0 = 0.0, s1 = 0.0;
    int64_t n = (int64_t)ceil(20.0 / (cutoff_hz * dt)), k;
    memset(z, 0, sizeof z);
    for (k = 0; k < n; k++) {
        double y = vcs_filter_step(sos, n_sections, z, k == 0 ? 1.0 : 0.0);
        double d;
        s0 += y * y;
        d = y - prev;
        s1 += d * d;
        prev = y;
    }
    return dt * sqrt(s0 / s1);
}
