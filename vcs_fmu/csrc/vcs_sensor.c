/*
 * The sensor: one sample of the algorithm (vcs_life.c: the life cycle of an
 * instance), step after step as the module docstring of vcs_fmu/sensor.py (the
 * specification) numbers them, with the paper's equation numbers.  One
 * sample: step 0 (the sensitivity FSM, vcs_adapt.c), steps 1 to 7 of every
 * joint (in three passes over the joints: steps 1 to 3, 4, 5 to 7), the cycle
 * envelope (vcs_envelope.c), then steps 8 to 10 of every joint.
 */
#include "vcs_internal.h"

#include <stdio.h>

/* ------------------------------------------------------------------------ */
/* Helpers of steps 4 and 5                                                 */
/* ------------------------------------------------------------------------ */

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

/* (m % ts_n) == 0 for m >= 0, ts_n >= 1; a 32-bit division when both fit
 * (several times cheaper than a 64-bit one on common x86 cores). */
static int steady_period_starts(int64_t m, int64_t ts_n) {
    if ((uint64_t)m <= UINT32_MAX && (uint64_t)ts_n <= UINT32_MAX)
        return (uint32_t)m % (uint32_t)ts_n == 0;
    return m % ts_n == 0;
}


/* ------------------------------------------------------------------------ */
/* Steps 1 to 10 of one joint                                               */
/* ------------------------------------------------------------------------ */

/* What a sample holds fixed for all joints: the parameters as the steps use
 * them and the state of the sensitivity FSM after step 0. */
typedef struct {
    double dt, inv_dt, a_n, noise_k, impulse_k, delta, alpha, entry_ratio, growth_f, tau_a_s;
    double unsafe_ratio;
    int32_t buf_len;
    int64_t ts_n, dwell_n, rebase_n;
    int ns;
    const double (*sos)[5];
    size_t cap;
    int active, learning, env_on;
    /* the sample's supervision scale; learn: it is 1 (anything else learns nothing) */
    double scale;
    int learn;
    int learn_noise; /* learn, or the start-up hold: the noise statistics learn */
    int64_t stat_start;
    /* exp() of eq. (14) depends on the joint only through t_adapt: joints with
     * the same count (all of them after the Set service) share one call per
     * sample.  Same arguments, same result: no bit changes. */
    int64_t decay_count;
    double decay_value;
} SampleContext;

/* Input fault: a measured or model current that is not finite.  The joint's
 * state is held, its outputs repeat the last sample's and the collision is
 * asserted. */
static void hold_on_input_fault(VcsSensor *s, int32_t i, double x_i, double x_m) {
    VcsJoint *j = &s->joints[i];
    if (!j->out.input_fault && s->log != NULL) {
        char buf[160];
        snprintf(buf, sizeof buf,
                 "sample %lld: joint %d: %s current is not finite (%s): input fault,"
                 " collision asserted",
                 (long long)s->k, (int)i + 1, isfinite(x_i) ? "model" : "measured",
                 isnan(isfinite(x_i) ? x_m : x_i) ? "NaN" : "Inf");
        vcs_log(s, VCS_LOG_WARNING, buf);
    }
    j->out.residue = j->o_res;
    j->out.model_error = j->m_err;
    j->out.coll_bias = j->o_cb;
    j->out.threshold = j->o_thr;
    j->out.threshold_ident = j->o_thri;
    j->out.collision = 1;
    j->out.joint_state = j->state;
    j->out.input_fault = 1;
}

/* Step 1, pre-processing: the same low-pass on both currents (started in its
 * steady state on the first sample), and the derivatives of the filtered
 * currents; returns dI_DM/dt's derivative, d^2 I_DM / dt^2. */
static double preprocess(VcsJoint *j, const SampleContext *c, double x_i, double x_m) {
    double y_i, y_m, d_i, d_m, dd_m;
    if (!j->init) {
        vcs_filter_steady_start(c->sos, c->ns, j->zi, x_i);
        vcs_filter_steady_start(c->sos, c->ns, j->zm, x_m);
    }
    y_i = vcs_filter_step(c->sos, c->ns, j->zi, x_i);
    y_m = vcs_filter_step(c->sos, c->ns, j->zm, x_m);
    if (!j->init) {
        j->yi = y_i;
        j->ym = y_m;
    }
    d_i = (y_i - j->yi) * c->inv_dt;
    d_m = (y_m - j->ym) * c->inv_dt;
    dd_m = (d_m - j->dm) * c->inv_dt;
    j->yi = y_i;
    j->ym = y_m;
    j->di = d_i;
    j->dm = d_m;
    return dd_m;
}

/* Step 3: the motion FSM (Sections 3.2, 3.2.1; the graph in sensor.py) from
 * the derivatives of step 1, the noise band and the deviation of
 * dI/dt - dI_DM/dt from its mean.  Returns the new state. */
static int motion_fsm(VcsJoint *j, const VcsJointParams *jp, const SampleContext *c,
                      int prev_state, double dd_m, double sigma, double band, double dev) {
    const double d_i = j->di, d_m = j->dm;
    double rate_m, acc_m;
    int s_i, s_m, state;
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
    rate_m = fabs(d_m);
    acc_m = fabs(dd_m);
    if (prev_state == VCS_STEADY) {
        /* steady is left, for the moving state, past its limits */
        if (rate_m > jp->steady_rate_limit || acc_m > jp->steady_accel_limit)
            state = VCS_MOVING;
        else
            state = VCS_STEADY;
    } else if (rate_m <= c->entry_ratio * jp->steady_rate_limit &&
               acc_m <= c->entry_ratio * jp->steady_accel_limit)
        state = VCS_STEADY;                 /* steady (I_DM only), within the hysteresis */
    else if (fabs(dev) > c->impulse_k * sigma)
        state = VCS_IMPULSE;                         /* impulse */
    else if (fabs(dev) <= band)
        state = VCS_MOVING;                          /* moving, Figure 8a */
    else if (s_i != 0 && s_i == s_m)
        state = VCS_MOVING;                          /* moving, Figure 8b */
    else if (j->last_changed_i)
        state = VCS_REVERSING;                       /* reversing */
    else
        state = VCS_REVERSING_DM;                    /* reversing_dm */
    if (state == VCS_MOVING && prev_state >= VCS_REVERSING && j->unsafe_n < c->dwell_n)
        state = prev_state; /* minimum dwell in the unsafe states */
    if (state >= VCS_REVERSING) j->unsafe_n = prev_state >= VCS_REVERSING ? j->unsafe_n + 1 : 1;
    j->state = state;
    return state;
}

/* Step 4 in the steady state: m_err from the running maximum of |R| since the
 * steady state was entered at t_ss (eq. 7), held for ts_steady_s (eq. 8).  A
 * sample that learns nothing holds m_err, and the next sample that learns
 * starts eq. (7) afresh, as the first sample of a sensor does. */
static double model_error_steady(VcsJoint *j, const SampleContext *c, int prev_state,
                                 double r_abs) {
    double err_ss;
    if (!c->learn) {
        j->ss_restart = 1;
        return j->m_ss;
    }
    if (prev_state != VCS_STEADY || j->ss_restart) {
        /* entering the steady state at t_ss, eq. (7) */
        j->ss_rt = j->init && !j->ss_restart ? j->r_prev : r_abs;
        j->ss_restart = 0;
        j->ss_max = r_abs;
        j->ss_sum = 0.0;
        j->ss_n = 0;
    }
    if (r_abs > j->ss_max) j->ss_max = r_abs;
    j->ss_sum += j->ss_max;
    j->ss_n += 1;
    err_ss = (j->ss_rt + j->ss_sum) / (double)(j->ss_n + 1); /* eq. (7) */
    if (steady_period_starts(j->ss_n - 1, c->ts_n)) j->m_ss = err_ss; /* eq. (8) */
    return j->m_ss;
}

/* Step 4 in an unsteady state: the estimator of eqs. (9)-(11) takes a moving
 * sample (and the first of an unsteady episode) now; an unsafe one waits for
 * the test (*push: step 10 takes it unless it is over the threshold).  With
 * the envelope on, what a taken sample overwrites is kept in the scratch, so
 * that step 10 can take it back out if the envelope flags it. */
static double model_error_unsteady(VcsJoint *j, VcsJointScratch *sc, const SampleContext *c,
                                   double *buf_err, double *buf_dev, int state,
                                   int prev_state, double r_abs, int *push) {
    if (prev_state == VCS_STEADY || prev_state == -1)
        j->us_max = 0.0; /* entering an unsteady state */
    if (state == VCS_MOVING || prev_state == VCS_STEADY || prev_state == -1) {
        double est_err;
        if (c->env_on || !c->learn) {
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
        est_err = push_unsteady(j, buf_err, buf_dev, r_abs, c->buf_len);
        j->m_us = c->delta * est_err + (1.0 - c->delta) * j->us_max; /* eq. (9) */
        return j->m_us;
    }
    /* unsafe: test first, learn after, with the m_err of the samples before the
     * episode grown with I_DM's change since it began (a model error scales the
     * current the model predicts) */
    *push = 1;
    if (prev_state < VCS_REVERSING) j->u_ym0 = j->ym;
    return j->m_us + c->unsafe_ratio * fabs(j->ym - j->u_ym0);
}

/* Step 5: the sensitivity Coll_bias, eq. (14) (Remark 3: Coll_0 until adaptation). */
static double sensitivity(const VcsJoint *j, SampleContext *c) {
    double decay;
    if (c->active) {
        if (j->adapt_count != c->decay_count) {
            c->decay_count = j->adapt_count;
            c->decay_value = exp(-((double)c->decay_count * c->dt) / c->tau_a_s);
        }
        decay = c->decay_value;
        return j->c_target + decay * (j->c0 - j->c_target);
    }
    return j->c0;
}

/* Steps 1 to 3 of joint i: filter, residue and motion FSM; what the later
 * steps need goes into the joint's scratch.  Steps 1 to 3, 4 and 5 to 7 run
 * as three passes over the joints (vcs_sensor_update): each pass has the
 * same arithmetic as one joint after the other, but the long chains of
 * divisions and square roots of different joints (the filters, sigma, eqs.
 * 10 and 11) are independent within a pass, so the processor overlaps them. */
static void steps_1_to_3(VcsSensor *s, int32_t i, const SampleContext *c, double x_i,
                         double x_m) {
    VcsJoint *j = &s->joints[i];
    const VcsJointParams *jp = &s->jparams[i];
    VcsJointScratch *sc = &s->scratch[i];
    double dd_m, r, sigma, band, e, dev;
    int prev_state;

    /* 1. Pre-processing. */
    dd_m = preprocess(j, c, x_i, x_m);

    /* 2. Residue, eq. (1). */
    r = j->yi - j->ym;
    sc->r = r;
    sc->r_abs = fabs(r);

    /* 3. Motion FSM, on the noise band of dI/dt - dI_DM/dt. */
    sigma = sqrt(j->var);
    if (sigma < jp->noise_floor) sigma = jp->noise_floor;
    band = c->noise_k * sigma;
    e = j->di - j->dm;
    dev = e - j->mu;
    prev_state = j->state;
    if (!j->init) prev_state = -1; /* first sample: enter whichever state */
    sc->prev_state = prev_state;
    sc->state = motion_fsm(j, jp, c, prev_state, dd_m, sigma, band, dev);
    sc->dev = dev;
    sc->band = band;
}

/* Step 4 of joint i: the model error estimate (eqs. 7-11). */
static void step_4(VcsSensor *s, int32_t i, const SampleContext *c) {
    VcsJoint *j = &s->joints[i];
    VcsJointScratch *sc = &s->scratch[i];
    int push = 0;
    if (sc->state == VCS_STEADY) {
        j->m_err = model_error_steady(j, c, sc->prev_state, sc->r_abs);      /* eqs. 7, 8 */
    } else {
        double *buf_err = s->buf_err + (size_t)i * c->cap;
        double *buf_dev = s->buf_dev + (size_t)i * c->cap;
        j->m_err = model_error_unsteady(j, sc, c, buf_err, buf_dev, sc->state,
                                        sc->prev_state, sc->r_abs, &push);  /* eqs. 9-11 */
    }
    sc->push = push;
    sc->m_err = j->m_err;
}

/* Steps 5 to 7 of joint i: sensitivity, thresholds and the collision test,
 * and the joint's outputs.  Returns the collision flag. */
static int steps_5_to_7(VcsSensor *s, int32_t i, SampleContext *c) {
    VcsJoint *j = &s->joints[i];
    VcsJointScratch *sc = &s->scratch[i];
    const double r = sc->r, r_abs = sc->r_abs, m_err = sc->m_err;
    const int state = sc->state;
    double cb, thr, thri;
    int tested, col;

    /* 5. Sensitivity, eq. (14). */
    cb = sensitivity(j, c);

    /* 6. Thresholds, eqs. (4), (17), (12). */
    thr = c->alpha * (m_err + cb);
    thri = m_err + j->c_ident;

    /* 7. Collision test, eq. (3), skipped in the moving state, against the
     * threshold times the supervision scale (muted at 0). */
    tested = state != VCS_MOVING;
    col = tested && c->scale > 0.0 && r_abs > c->scale * thr;
    /* A still joint flagged for steady_rebase_s without a break: eq. (7) starts
     * afresh from the next sample (a changed model, not a collision). */
    if (state == VCS_STEADY && col && c->learn) {
        j->ss_flagged_n += 1;
        if (c->rebase_n > 0 && j->ss_flagged_n >= c->rebase_n) {
            j->ss_restart = 1;
            j->ss_flagged_n = 0;
        }
    } else {
        j->ss_flagged_n = 0;
    }

    if (col && !j->out.collision && s->log != NULL) {
        char buf[160];
        snprintf(buf, sizeof buf, "sample %lld: joint %d: collision, |R| = %.6g A > S_coll"
                 " = %.6g A", (long long)s->k, (int)i + 1, r_abs, thr);
        vcs_log(s, VCS_LOG_EVENT, buf);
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
    sc->cb = cb;
    sc->thr = thr;
    sc->thri = thri;
    sc->tested = tested;
    return col;
}

/* Step 8, after the Set service: a flagged episode starts on joint i.  It
 * teaches when it is the recurrence_cycles-th in a row to start at the same
 * point of the program (I_DM within recurrence_match of the previous) on a
 * later pass (I_DM left that point in between); on the same pass (the release
 * of a held contact) it goes on as the episode before. */
static void episode_starts(VcsSensor *s, int32_t i, double tol) {
    VcsJoint *j = &s->joints[i];
    j->ep = 1;
    if (j->rep_n > 0 && !j->rep_away) return;
    if (j->rep_n > 0 && fabs(j->ym - j->rep_ym) <= tol)
        j->rep_n += 1;
    else
        j->rep_n = 1;
    j->rep_ym = j->ym;
    j->rep_away = 0;
    j->ep_teach = j->rep_n >= s->params.recurrence_cycles;
}

/* Step 8: the bias estimation block (Figure 9) in parallel with the main test:
 * Coll_Ident from a sample over S_Ident (eqs. 12, 13); while learning, the
 * growth the Set service's reliability test watches; with the adaptation
 * active, a new target of eq. (14) (eq. 16).  A sample the envelope flagged
 * stays out, and so does, after the Set service, a flagged episode (until
 * |R| is back under S_Ident) unless it recurs: its estimate then applies at
 * once.  Only at a supervision scale of 1. */
static void bias_identification(VcsSensor *s, int32_t i, const SampleContext *c, int env) {
    VcsJoint *j = &s->joints[i];
    const VcsJointScratch *sc = &s->scratch[i];
    const double tol = s->params.recurrence_match * s->jparams[i].coll_bias0;
    if (j->rep_n > 0 && !j->rep_away && fabs(j->ym - j->rep_ym) > tol)
        j->rep_away = 1; /* the program left the point of the last episode */
    if (c->active && j->out.collision) {
        if (!j->ep) episode_starts(s, i, tol);
        j->ep_quiet = 0;
    } else if (j->ep) {
        if (sc->r_abs > sc->thri) {
            j->ep_quiet = 0;
        } else {
            j->ep_quiet += 1;
            /* back under S_Ident for T_s: the episode is over */
            if (j->ep_quiet >= c->ts_n) j->ep = 0;
        }
    }
    if (sc->tested && sc->r_abs > sc->thri && !env && c->learn &&
        !(c->active && j->ep && !j->ep_teach)) {
        j->c_ident = sc->r_abs - sc->m_err;
        if (c->learning && j->c_ident > j->g_ref * c->growth_f) {
            /* the value Set would apply, max(Coll_Ident, coll_bias_min), grew */
            j->g_ref = j->c_ident;
            s->growth_sample = s->k;
        }
        if (c->active) {
            double mn = vcs_bias_floor(s, i);
            j->c_target = (mn > j->c_ident) ? mn : j->c_ident;
            j->c0 = j->ep ? j->c_target : sc->cb; /* a recurring episode: at once */
            j->adapt_count = 0;
        }
    }
}

/* Step 10: learning after the test.  The unsteady estimator takes an unsafe
 * sample, and the noise statistics (Remark 2) a steady or moving one, unless
 * its residue is over the threshold or the envelope flagged it (a sample the
 * estimator took in step 4 is then taken back out). */
static void learn_after_test(VcsSensor *s, int32_t i, const SampleContext *c, int env) {
    VcsJoint *j = &s->joints[i];
    const VcsJointScratch *sc = &s->scratch[i];
    double *buf_err = s->buf_err + (size_t)i * c->cap;
    double *buf_dev = s->buf_dev + (size_t)i * c->cap;
    const double dev = sc->dev, band = sc->band;
    const int over = sc->r_abs > sc->thr || env;
    if ((env || !c->learn) && sc->taken) {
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
    if (sc->push && !over && c->learn)
        (void)push_unsteady(j, buf_err, buf_dev, sc->r_abs, c->buf_len);
    /* during the start-up hold the noise statistics learn (the motion FSM needs
     * its limits when the hold ends); at a supervision scale other than 1 nothing */
    if (sc->state <= VCS_MOVING && !over && c->learn_noise) {
        double dv = dev <= band ? dev : band, w;
        if (dv < -band) dv = -band;
        /* start-up (Remark 2): plain mean and variance of the first
         * stat_start_samples samples, then the exponential weight */
        w = c->a_n;
        if (j->n_stat < c->stat_start) {
            j->n_stat += 1;
            if (1.0 / (double)j->n_stat > c->a_n) w = 1.0 / (double)j->n_stat;
        }
        j->mu += w * dv;
        j->var += w * (dv * dv - j->var);
        if (sc->state == VCS_STEADY) {
            /* the residue's noise, for the noise floor of Coll_bias */
            w = c->a_n;
            if (j->n_ss < c->stat_start) {
                j->n_ss += 1;
                if (1.0 / (double)j->n_ss > c->a_n) w = 1.0 / (double)j->n_ss;
            }
            j->var_ss += w * (dv * dv - j->var_ss);
        }
    }
}

/* ------------------------------------------------------------------------ */
/* One sample                                                               */
/* ------------------------------------------------------------------------ */

/* Step 11, beyond the paper: cannot_see of joint i (SensorParams.blind_*; sensor.py
 * _can_see).  From the learning phase's samples at supervision scale 1: a
 * joint flagged in more of them than not; or, from the sums of the squared filtered
 * currents of the samples not flagged, the measured and model currents of another
 * scale (rms ratio over blind_scale_limit, each at least blind_floor_a), or after
 * the Set service a Coll_bias over blind_sensitivity_limit times the rms of the
 * currents.  Compared as sums, no square root: the reference's operations, to the bit. */
static void can_see(VcsSensor *s, int32_t i, int learn, int active) {
    VcsJoint *j = &s->joints[i];
    const VcsParams *p = &s->params;
    double a, b, fl, big, lim, n;
    if (learn) {
        if (j->out.collision) {
            j->bl_f += 1;
        } else {
            j->bl_n += 1;
            j->bl_mm += j->yi * j->yi;
            j->bl_dm += j->ym * j->ym;
        }
    }
    if (j->bl_n + j->bl_f < s->blind_check_samples) {
        j->out.cannot_see = 0;
        return;
    }
    if (j->bl_f > j->bl_n) {
        j->out.cannot_see = 1;
        return;
    }
    n = (double)j->bl_n;
    a = j->bl_mm;
    b = j->bl_dm;
    fl = (p->blind_floor_a * p->blind_floor_a) * n;
    big = a > b ? a : b;
    if (big < fl) big = fl;
    lim = p->blind_scale_limit * p->blind_scale_limit;
    j->out.cannot_see = a > lim * (b > fl ? b : fl) || b > lim * (a > fl ? a : fl) ||
                        (active && (j->o_cb * j->o_cb) * n >
                                       (p->blind_sensitivity_limit * p->blind_sensitivity_limit)
                                       * big);
}

void vcs_sensor_update(VcsSensor *s, const double *meas, const double *model, int req,
                       double scale) {
    const VcsParams *p = &s->params;
    SampleContext c;
    int any_col = 0, any_fault = 0;
    int32_t i;

    c.dt = p->dt;
    c.inv_dt = 1.0 / c.dt;
    c.a_n = c.dt / p->noise_tau_s;
    c.noise_k = p->noise_k;
    c.impulse_k = p->impulse_k;
    c.delta = p->delta;
    c.alpha = p->alpha;
    c.entry_ratio = p->steady_entry_ratio;
    c.growth_f = 1.0 + p->learning_growth_tol;
    c.tau_a_s = p->tau_a_s;
    c.unsafe_ratio = p->unsafe_model_ratio;
    c.buf_len = p->us_buffer_len;
    c.ts_n = s->ts_steady_samples;
    c.rebase_n = s->steady_rebase_samples;
    c.dwell_n = s->unsafe_dwell_samples;
    c.ns = s->n_sections;
    c.sos = (const double (*)[5])s->sos;
    c.cap = (size_t)s->buffer_capacity;
    c.decay_count = -1;
    c.decay_value = 1.0;
    c.stat_start = p->stat_start_samples;
    if (isnan(scale)) scale = 1.0;                  /* NaN: normal supervision */
    if (s->k < s->startup_hold_samples) scale = 0.0; /* the start-up hold: only watch */
    s->supervision_scale = scale;
    c.scale = scale;
    c.learn = scale == 1.0;
    c.learn_noise = c.learn || s->k < s->startup_hold_samples;

    /* 0. The sensitivity FSM and its services; then an acknowledge. */
    vcs_adapt_fsm(s, (req & VCS_ADAPT_REQUEST) != 0);
    {
        const int ack = (req & VCS_ACKNOWLEDGE) != 0;
        if (ack && !s->ack_prev) vcs_acknowledge(s);
        s->ack_prev = ack;
    }
    c.env_on = s->env.mode != VCS_ENV_OFF;
    c.active = s->adapt_active;
    c.learning = s->adapt_state == VCS_INIT || s->adapt_state == VCS_LEARNING;

    /* 1 to 7: three passes over the joints (see steps_1_to_3).  A joint with a
     * faulty input skips them; it is held in the third pass, in joint order. */
    for (i = 0; i < s->n_joints; i++) {
        const double x_i = meas[i], x_m = model[i];
        VcsJointScratch *sc = &s->scratch[i];
        sc->taken = 0;
        sc->fault = !(isfinite(x_i) && isfinite(x_m));
        if (!sc->fault) steps_1_to_3(s, i, &c, x_i, x_m);
    }
    for (i = 0; i < s->n_joints; i++)
        if (!s->scratch[i].fault) step_4(s, i, &c);
    for (i = 0; i < s->n_joints; i++) {
        if (s->scratch[i].fault) {
            hold_on_input_fault(s, i, meas[i], model[i]);
            any_col = 1;
            any_fault = 1;
            continue;
        }
        any_col |= steps_5_to_7(s, i, &c);
        s->scratch[i].paper_col = s->joints[i].out.collision;
    }
    /* Beyond the paper: the cycle envelope, OR-ed into the collision flags. */
    any_col |= vcs_envelope_step(s);

    /* The flagged episode an acknowledge teaches: a flag of either test after T_s
     * without one starts it; the paper's test records its largest abs(R) - m_err. */
    {
        int flagged = 0;
        for (i = 0; i < s->n_joints; i++)
            if (!s->scratch[i].fault && s->joints[i].out.collision) flagged = 1;
        if (flagged) {
            if (s->ack_quiet >= s->ts_steady_samples) {
                for (i = 0; i < s->n_joints; i++) s->joints[i].ack_peak = 0.0;
                vcs_envelope_episode_starts(s);
            }
            s->ack_quiet = 0;
            for (i = 0; i < s->n_joints; i++) {
                VcsJoint *j = &s->joints[i];
                if (!s->scratch[i].fault && s->scratch[i].paper_col) {
                    const double x = fabs(j->out.residue) - j->out.model_error;
                    if (x > j->ack_peak) j->ack_peak = x;
                }
            }
        } else if (s->ack_quiet < s->ts_steady_samples) {
            s->ack_quiet += 1;
        }
    }

    /* Steps 8 to 10 of every joint come after both tests: a sample the envelope
     * flagged on joint i stays out of joint i's learning (the bias block, eq. 13,
     * and step 10) as a sample over the paper's threshold stays out of step 10. */
    for (i = 0; i < s->n_joints; i++) {
        const int env = s->joints[i].out.envelope_collision;
        if (s->joints[i].out.input_fault) continue;
        bias_identification(s, i, &c, env);                        /* eqs. 12, 13, 16 */
        /* 9. With the adaptation active, this joint's t_adapt advances by dt
         * (it is 0 on the sample of the Set service or of a new estimate). */
        if (c.active) s->joints[i].adapt_count += 1;
        learn_after_test(s, i, &c, env);
        can_see(s, i, c.learn && c.learning, c.active);             /* step 11 */
    }
    s->k += 1;
    s->collision_any = any_col;
    s->input_fault_any = any_fault;
}

int vcs_sensor_step(VcsSensor *s, const double *meas, const double *model, int req,
                    double supervision_scale) {
    if (s == NULL || meas == NULL || model == NULL || !s->configured) return -1;
    vcs_sensor_update(s, meas, model, req & (VCS_ADAPT_REQUEST | VCS_ACKNOWLEDGE),
                      supervision_scale);
    return 0;
}
