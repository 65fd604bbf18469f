/*
 * Beyond the paper: the cycle envelope (steps a to h of vcs_fmu/envelope.py).
 * It learns, from an adaptation request on, the band of the residue over each
 * bin of the repeating program (found from I_DM,f alone), and afterwards tests
 * the residue against it also in the moving state; it re-learns on its own
 * when the program changes.
 */
#include "vcs_internal.h"

#include <stdio.h>
#include <string.h>

void vcs_envelope_reset(VcsSensor *s) {
    int32_t i;
    memset(&s->env, 0, sizeof s->env);
    s->env.mode = s->params.cycle_envelope ? VCS_ENV_WAITING : VCS_ENV_OFF;
    s->env.v_bin = -1;
    s->envelope_standby = 0;
    s->envelope_armed = 0;
    for (i = 0; i < s->n_joints; i++) {
        s->env_yp[i] = 0.0;
        s->env_dp[i] = 0.0;
        s->env_vlo[i] = INFINITY;
        s->env_vhi[i] = -INFINITY;
        s->env_off[i] = 0.0;
        s->env_wlo[i] = INFINITY;
        s->env_whi[i] = -INFINITY;
    }
}

/* Drop the learned envelope and the recording; learn again from now. */
static void env_restart(VcsSensor *s, int32_t mode, int32_t why) {
    VcsEnvelope *E = &s->env;
    int32_t i;
    E->mode = mode;
    E->why = why;
    E->learn_k = 0;
    E->n_occ = 0;
    E->used = 0;
    E->overflow = 0;
    E->n_late = 0;
    E->n_seg = 0;
    E->v_bin = -1;
    E->ack_n = 0;
    for (i = 0; i < s->n_joints; i++) s->env_off[i] = 0.0;
}

/* Complete occurrences a and b of the recording are the same segment of the
 * program: lengths within one bin, ranges of I_DM,f overlapping within tol. */
static int env_same_occurrence(const VcsSensor *s, int32_t a, int32_t b) {
    const size_t n = (size_t)s->n_joints;
    int32_t fa = s->env_seg_first[a], fb = s->env_seg_first[b];
    int32_t na = s->env_seg_nb[a], nb = s->env_seg_nb[b], k, m;
    size_t i;
    if (na - nb > 1 || nb - na > 1) return 0;
    m = na < nb ? na : nb;
    for (k = 0; k < m; k++) {
        size_t pa = (size_t)(fa + k) * n, pb = (size_t)(fb + k) * n;
        for (i = 0; i < n; i++) {
            double tol = s->jparams[i].envelope_match_tol;
            if (s->env_rlo[pb + i] > s->env_rhi[pa + i] + tol ||
                s->env_rlo[pa + i] > s->env_rhi[pb + i] + tol)
                return 0;
        }
    }
    return 1;
}

/* Step h: find the period of the recording and unite its occurrences; 1 when
 * found (mode ARMED). */
static int env_fold(VcsSensor *s) {
    VcsEnvelope *E = &s->env;
    const size_t n = (size_t)s->n_joints;
    double *rlo = s->env_rlo, *rhi = s->env_rhi, *lo = s->env_lo, *hi = s->env_hi;
    int32_t K = E->overflow ? E->n_occ - 1 : E->n_occ; /* complete occurrences */
    int32_t M, period = 0, first = 0, k, m;
    size_t i;
    for (M = 1; M <= K / 2; M++) {
        k = K - M - 1;
        while (k >= 0 && env_same_occurrence(s, k, k + M)) k--;
        if (K - (k + 1) >= 2 * M) {
            period = M;
            first = k + 1;
            break;
        }
    }
    if (period == 0) return 0;
    for (m = first; m < first + period; m++) {
        int32_t fm = s->env_seg_first[m], last = s->env_seg_nb[m] - 1;
        for (k = m + period; k < K; k += period) {
            int32_t fk = s->env_seg_first[k], b;
            for (b = 0; b < s->env_seg_nb[k]; b++) {
                size_t dst = (size_t)(fm + (b < last ? b : last)) * n;
                size_t src = (size_t)(fk + b) * n;
                for (i = 0; i < n; i++) {
                    if (hi[src + i] > hi[dst + i]) hi[dst + i] = hi[src + i];
                    if (lo[src + i] < lo[dst + i]) lo[dst + i] = lo[src + i];
                    if (rhi[src + i] > rhi[dst + i]) rhi[dst + i] = rhi[src + i];
                    if (rlo[src + i] < rlo[dst + i]) rlo[dst + i] = rlo[src + i];
                }
            }
        }
    }
    for (m = 0; m < period; m++) {
        s->env_seg_first[m] = s->env_seg_first[first + m];
        s->env_seg_nb[m] = s->env_seg_nb[first + m];
    }
    E->n_seg = period;
    E->used = s->env_seg_first[period - 1] + s->env_seg_nb[period - 1];
    /* the live segment: move start number n_occ + n_late of the recording */
    E->cur = (int32_t)(((int64_t)E->n_occ + E->n_late - first - 1) % period);
    E->mode = VCS_ENV_ARMED;
    E->why = 0;
    E->v_bin = -1;
    for (i = 0; i < n; i++) s->env_off[i] = 0.0;
    return 1;
}

/* Recording: a new bin for the occurrence being recorded (or overflow).  A
 * joint whose sample is a collision, an input fault or muted starts its band
 * empty. */
static void env_open_bin(VcsSensor *s, int mute) {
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
        if (j->out.collision || mute || j->out.input_fault) {
            s->env_hi[base + i] = -INFINITY;
            s->env_lo[base + i] = INFINITY;
        } else {
            s->env_hi[base + i] = j->out.residue;
            s->env_lo[base + i] = j->out.residue;
        }
    }
    s->env_rep[E->used] = 0;
    E->used += 1;
    s->env_seg_nb[E->n_occ - 1] += 1;
}

/* Recording: one more sample into the bin being recorded. */
static void env_record(VcsSensor *s, int mute) {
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
        if (!(j->out.collision || mute)) {
            if (r > s->env_hi[k]) s->env_hi[k] = r;
            if (r < s->env_lo[k]) s->env_lo[k] = r;
        }
    }
}

/* Step g: one sample into the recording. */
static void env_record_sample(VcsSensor *s, int move_start, int new_bin) {
    VcsEnvelope *E = &s->env;
    const int mute = s->supervision_scale != 1.0;
    if (E->overflow) {
        /* the recording is full: count the segments it no longer records */
        if (move_start && E->n_late < INT32_MAX) E->n_late += 1;
        return;
    }
    if (move_start) {
        if (E->n_occ < s->params.envelope_bins) {
            s->env_seg_first[E->n_occ] = E->used;
            s->env_seg_nb[E->n_occ] = 0;
            E->n_occ += 1;
            env_open_bin(s, mute);
        } else {
            E->overflow = 1;
            E->n_late = 1;
        }
    } else if (E->n_occ > 0) {
        if (new_bin)
            env_open_bin(s, mute);
        else
            env_record(s, mute);
    }
}

/* I_DM,f of every joint (but faulty ones) in the learned range of bin b of the
 * segment (first, nb) or of a neighbour, within tol. */
static int env_on_program(const VcsSensor *s, int32_t first, int32_t nb, int32_t b) {
    const size_t n = (size_t)s->n_joints;
    const int32_t k0 = first + (b > 0 ? b - 1 : b), k1 = first + (b + 1 < nb ? b + 1 : b);
    size_t i;
    for (i = 0; i < n; i++) {
        const VcsJoint *j = &s->joints[i];
        double tol = s->jparams[i].envelope_match_tol, lw, h;
        int32_t k;
        if (j->out.input_fault) continue;
        lw = s->env_rlo[(size_t)k0 * n + i];
        h = s->env_rhi[(size_t)k0 * n + i];
        for (k = k0 + 1; k <= k1; k++) {
            if (s->env_rlo[(size_t)k * n + i] < lw) lw = s->env_rlo[(size_t)k * n + i];
            if (s->env_rhi[(size_t)k * n + i] > h) h = s->env_rhi[(size_t)k * n + i];
        }
        if (j->ym < lw - tol || j->ym > h + tol) return 0;
    }
    return 1;
}

/* Step e: the band of bin k moves towards the range of R - off over its visit,
 * both bounds, both ways. */
static void env_adapt(VcsSensor *s, int32_t k) {
    const size_t n = (size_t)s->n_joints;
    const size_t base = (size_t)k * n;
    double a = (double)s->envelope_bin_samples * s->params.dt / s->params.envelope_tau_s;
    size_t i;
    if (a > 1.0) a = 1.0;
    for (i = 0; i < n; i++) {
        size_t j = base + i;
        if (s->env_lo[j] <= s->env_hi[j] && s->env_vlo[i] <= s->env_vhi[i]) {
            s->env_hi[j] += a * (s->env_vhi[i] - s->env_hi[j]);
            s->env_lo[j] += a * (s->env_vlo[i] - s->env_lo[j]);
        }
    }
}

/* The band of bin k takes in the range of R - off over the visit. */
static void env_teach(VcsSensor *s, int32_t k) {
    const size_t n = (size_t)s->n_joints;
    const size_t base = (size_t)k * n;
    size_t i;
    for (i = 0; i < n; i++) {
        size_t j = base + i;
        if (s->env_vlo[i] <= s->env_vhi[i]) {
            if (s->env_vhi[i] > s->env_hi[j]) s->env_hi[j] = s->env_vhi[i];
            if (s->env_vlo[i] < s->env_lo[j]) s->env_lo[j] = s->env_vlo[i];
        }
    }
}

/* Step e: the end of a visit of bin k (not frozen).  Flagged by the envelope's
 * test: one more visit in a row; the recurrence_cycles-th teaches the band the
 * visit's range.  Otherwise, unless spoiled, the slow adaptation and the count
 * back to 0. */
static void env_end_visit(VcsSensor *s, int32_t k) {
    if (s->env.v_flagged) {
        VcsEnvelope *E = &s->env;
        if (E->ack_n < s->ack_capacity) { /* for an acknowledge of this episode */
            const size_t n = (size_t)s->n_joints, base = (size_t)E->ack_n * n;
            size_t i;
            for (i = 0; i < n; i++) {
                s->env_ack_lo[base + i] = s->env_vlo[i];
                s->env_ack_hi[base + i] = s->env_vhi[i];
            }
            s->env_ack_bin[E->ack_n] = k;
            E->ack_n += 1;
        }
        s->env_rep[k] += 1;
        if (s->env_rep[k] >= s->params.recurrence_cycles) {
            env_teach(s, k);
            s->env_rep[k] = 0;
        }
    } else if (!s->env.v_spoiled) {
        s->env_rep[k] = 0;
        env_adapt(s, k);
    }
}

/* Step f: the offset of every joint moves by the shift of the middle of its
 * range over the window of still samples from the middle of the band of bin k,
 * when the residue held still over the window (spread at most the band's plus
 * the margin) and the offset it gives is at most coll_bias0. */
static void env_track_offset(VcsSensor *s, int32_t k) {
    const size_t n = (size_t)s->n_joints;
    const size_t base = (size_t)k * n;
    size_t i;
    for (i = 0; i < n; i++) {
        size_t j = base + i;
        if (s->env_lo[j] <= s->env_hi[j] && s->env_wlo[i] <= s->env_whi[i]) {
            double dev = 0.5 * (s->env_wlo[i] + s->env_whi[i]) -
                         0.5 * (s->env_lo[j] + s->env_hi[j]);
            int flat = s->env_whi[i] - s->env_wlo[i] <=
                       s->env_hi[j] - s->env_lo[j] +
                           s->params.envelope_margin * s->jparams[i].coll_bias0;
            if (flat && fabs(s->env_off[i] + dev) <= s->jparams[i].coll_bias0)
                s->env_off[i] += dev;
        }
    }
}

void vcs_envelope_episode_starts(VcsSensor *s) { s->env.ack_n = 0; }

void vcs_envelope_acknowledge(VcsSensor *s) {
    VcsEnvelope *E = &s->env;
    const size_t n = (size_t)s->n_joints;
    int32_t m;
    size_t i;
    if (E->mode != VCS_ENV_ARMED) {
        E->ack_n = 0;
        return;
    }
    for (m = 0; m < E->ack_n; m++) {
        const int32_t k = s->env_ack_bin[m];
        for (i = 0; i < n; i++) {
            const double a = s->env_ack_lo[(size_t)m * n + i], b = s->env_ack_hi[(size_t)m * n + i];
            const size_t j = (size_t)k * n + i;
            if (a <= b) {
                if (b > s->env_hi[j]) s->env_hi[j] = b;
                if (a < s->env_lo[j]) s->env_lo[j] = a;
            }
        }
        s->env_rep[k] = 0;
    }
    E->ack_n = 0;
    if (E->v_bin >= 0 && E->v_flagged) {
        env_teach(s, E->v_bin);
        s->env_rep[E->v_bin] = 0;
    }
}

static const char *const env_reasons[] = {
    "", "the program has not repeated yet", "the model currents left the learned program",
    "a move went on beyond its learned length", "a move ended before its learned length"};

/* Step c and the tracking of step d: stand down (or wait) with a message. */
static void env_log_mode(const VcsSensor *s, int32_t prev_mode) {
    char buf[200];
    const VcsEnvelope *E = &s->env;
    if (s->log == NULL || E->mode == prev_mode) return;
    if (E->mode == VCS_ENV_ARMED)
        snprintf(buf, sizeof buf, "sample %lld: cycle envelope armed: %d segments per cycle,"
                 " %d bins", (long long)s->k, (int)E->n_seg, (int)E->used);
    else if (E->mode == VCS_ENV_STANDBY)
        snprintf(buf, sizeof buf, "sample %lld: cycle envelope stands down (%s); it re-arms"
                 " once the program repeats", (long long)s->k, env_reasons[E->why]);
    else
        return;
    vcs_log(s, VCS_LOG_EVENT, buf);
}

/* One sample of the cycle envelope, after steps 1 to 7 of every joint and
 * before their steps 8 to 10 (vcs_fmu/envelope.py, envelope_test then
 * envelope_learn): sets out.envelope_collision, OR-s it into out.collision and
 * returns 1 if it flagged a joint.  Reads I_DM,f (ym), R, the collision flags
 * and input faults of this sample, the Init service and supervision_scale. */
int vcs_envelope_step(VcsSensor *s) {
    VcsEnvelope *E = &s->env;
    const VcsParams *p = &s->params;
    const int32_t n = s->n_joints;
    const double inv_dt = 1.0 / p->dt, scale = s->supervision_scale;
    const int32_t prev_mode = E->mode;
    int32_t i, nb = 0, b = 0, first = 0;
    int active = 0, move_start, new_bin = 0, froze = 0, any_col = 0, any_env = 0;

    for (i = 0; i < n; i++) {
        s->joints[i].out.envelope_collision = 0;
        s->joints[i].out.envelope_tested = 0;
    }
    if (E->mode == VCS_ENV_OFF) return 0;

    /* a. Mode, and the learning clock. */
    if (s->adapt_state == VCS_INIT)
        env_restart(s, VCS_ENV_LEARNING, 0);
    else if (E->mode == VCS_ENV_LEARNING || E->mode == VCS_ENV_STANDBY)
        E->learn_k += 1;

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

    /* c. Fold, at a move start once the learning time has passed. */
    if ((E->mode == VCS_ENV_LEARNING || E->mode == VCS_ENV_STANDBY) && move_start &&
        E->learn_k >= s->learning_samples && !env_fold(s)) {
        if (E->mode == VCS_ENV_LEARNING) E->why = 1;
        E->mode = VCS_ENV_STANDBY;
        if (E->overflow) { /* full: record again from this move start */
            E->n_occ = 0;
            E->used = 0;
            E->overflow = 0;
            E->n_late = 0;
        }
    }

    /* d. Tracking: the live segment must follow the learned program. */
    if (E->mode == VCS_ENV_ARMED) {
        int32_t why = 0;
        if (move_start) E->cur = E->cur + 1 < E->n_seg ? E->cur + 1 : 0;
        nb = s->env_seg_nb[E->cur];
        first = s->env_seg_first[E->cur];
        b = E->t_bin < nb ? E->t_bin : nb - 1;
        if (!move_start && active && E->t_bin >= nb)
            why = 3;
        else if (froze && E->t_bin < nb - 2)
            why = 4;
        else if (!env_on_program(s, first, nb, b))
            why = 2;
        if (why) env_restart(s, VCS_ENV_STANDBY, why);
    }

    if (E->mode == VCS_ENV_ARMED) {
        /* e. Visits: adaptation at the end of a bin's visit; then the test. */
        const int32_t kb = first + b;
        const int32_t k0 = first + (b > 0 ? b - 1 : b), k1 = first + (b + 1 < nb ? b + 1 : b);
        int faulty = 0;
        if (move_start || kb != E->v_bin) {
            if (E->v_bin >= 0 && !E->v_frozen) env_end_visit(s, E->v_bin);
            E->v_bin = kb;
            E->v_len = 0;
            E->v_spoiled = 0;
            E->v_muted = 0;
            E->v_frozen = 0;
            E->v_flagged = 0;
            for (i = 0; i < n; i++) {
                s->env_vlo[i] = INFINITY;
                s->env_vhi[i] = -INFINITY;
            }
        }
        if (E->frozen) E->v_frozen = 1;
        E->v_len += 1;
        for (i = 0; i < n; i++) {
            VcsJointOutput *o = &s->joints[i].out;
            double h, lw, r;
            int32_t k;
            if (o->input_fault) {
                faulty = 1;
                any_col = any_col || o->collision;
                continue;
            }
            /* f. The visit's range of R - off. */
            r = o->residue - s->env_off[i];
            if (r > s->env_vhi[i]) s->env_vhi[i] = r;
            if (r < s->env_vlo[i]) s->env_vlo[i] = r;
            if (scale > 0.0) {
                h = s->env_hi[(size_t)k0 * (size_t)n + (size_t)i];
                lw = s->env_lo[(size_t)k0 * (size_t)n + (size_t)i];
                for (k = k0 + 1; k <= k1; k++) {
                    const size_t q = (size_t)k * (size_t)n + (size_t)i;
                    if (s->env_hi[q] > h) h = s->env_hi[q];
                    if (s->env_lo[q] < lw) lw = s->env_lo[q];
                }
                if (lw <= h) {
                    double m = p->envelope_margin * s->jparams[i].coll_bias0 * scale;
                    /* outside: the visit teaches nothing; flagged unless left to the
                     * paper's test (the program still, the joint not moving on the
                     * previous sample) */
                    const int outside = r > h + m || r < lw - m;
                    const int left = E->quiet > 0 && s->scratch[i].prev_state >= 0 &&
                                     s->scratch[i].prev_state != VCS_MOVING;
                    o->envelope_tested = !left;
                    if (outside) E->v_spoiled = 1;
                    if (outside && !left) {
                        if (!o->collision && s->log != NULL) {
                            char buf[160];
                            snprintf(buf, sizeof buf, "sample %lld: joint %d: envelope"
                                     " collision, R = %.6g A outside [%.6g, %.6g] A",
                                     (long long)s->k, (int)i + 1, o->residue,
                                     lw - m + s->env_off[i], h + m + s->env_off[i]);
                            vcs_log(s, VCS_LOG_EVENT, buf);
                        }
                        o->envelope_collision = 1;
                        o->collision = 1;
                        any_env = 1;
                        E->v_flagged = 1;
                    }
                }
            }
            any_col = any_col || o->collision;
        }
        /* a flagged sample spoils the visit; supervision_scale != 1 or a fault mutes it */
        if (any_col) E->v_spoiled = 1;
        if (scale != 1.0 || faulty) {
            E->v_spoiled = 1;
            E->v_muted = 1;
        }
        /* the window of still samples: every 2 B of them the offset follows R (step f) */
        if (E->quiet == 0) {
            E->w_muted = 0;
            for (i = 0; i < n; i++) {
                s->env_wlo[i] = INFINITY;
                s->env_whi[i] = -INFINITY;
            }
        } else {
            for (i = 0; i < n; i++) {
                double r;
                if (s->joints[i].out.input_fault) continue;
                r = s->joints[i].out.residue - s->env_off[i];
                if (r > s->env_whi[i]) s->env_whi[i] = r;
                if (r < s->env_wlo[i]) s->env_wlo[i] = r;
            }
            if (scale != 1.0 || faulty) E->w_muted = 1;
            if (E->quiet % (2 * s->envelope_bin_samples) == 0) {
                if (!E->w_muted) env_track_offset(s, E->v_bin);
                E->w_muted = 0;
                for (i = 0; i < n; i++) {
                    s->env_wlo[i] = INFINITY;
                    s->env_whi[i] = -INFINITY;
                }
            }
        }
    } else if (E->mode == VCS_ENV_LEARNING || E->mode == VCS_ENV_STANDBY) {
        env_record_sample(s, move_start, new_bin);
    }
    env_log_mode(s, prev_mode);
    s->envelope_standby = E->mode == VCS_ENV_STANDBY;
    s->envelope_armed = E->mode == VCS_ENV_ARMED;
    return any_env;
}
