/*
 * Beyond the paper: the cycle envelope (steps a to f of vcs_fmu/envelope.py).
 * It learns, while the sensitivity FSM learns, the band of the residue over
 * each bin of the repeating program (found from I_DM,f alone), and afterwards
 * tests the residue against it also in the moving state.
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
    for (i = 0; i < s->n_joints; i++) {
        s->env_yp[i] = 0.0;
        s->env_dp[i] = 0.0;
        s->env_vlo[i] = INFINITY;
        s->env_vhi[i] = -INFINITY;
    }
}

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
int vcs_envelope_step(VcsSensor *s) {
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
            vcs_log(s, VCS_LOG_EVENT, buf);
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
                    vcs_log(s, VCS_LOG_EVENT, buf);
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
        vcs_log(s, VCS_LOG_EVENT, buf);
    }
    s->envelope_standby = E->mode == VCS_ENV_STANDBY;
    return any_env;
}
