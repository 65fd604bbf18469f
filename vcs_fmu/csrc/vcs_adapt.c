/*
 * Step 0 of a sample: the sensitivity FSM of Section 4 (Figure 10) and its
 * services Init, Set (eq. 15) and Adapt; the Set service waits for a reliable
 * estimate (no joint's Coll_Ident grew for learning_stable_s).
 */
#include "vcs_internal.h"

#include <stdio.h>

static const char *ADAPT_NAMES[] = {"idle", "init", "learning", "adapt"};

/* Smallest Coll_bias the Set service or a new estimate applies on joint i:
 * max(coll_bias_min, noise_bias_k sigma_R) (VirtualCollisionSensor._bias_floor). */
double vcs_bias_floor(const VcsSensor *s, int32_t i) {
    const VcsJoint *j = &s->joints[i];
    double f = s->params.noise_bias_k * (sqrt(j->var_ss) * s->noise_ratio);
    double mn = s->jparams[i].coll_bias_min;
    return f > mn ? f : mn;
}

/* Step 0: the sensitivity FSM of Figure 10 and its services. */
void vcs_adapt_fsm(VcsSensor *s, int req) {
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
                vcs_log(s, VCS_LOG_WARNING, buf);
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
            s->joints[i].ep = 0;
            s->joints[i].rep_n = 0;
            s->joints[i].bl_n = 0;          /* step 11 judges the currents afresh */
            s->joints[i].bl_f = 0;
            s->joints[i].bl_mm = 0.0;
            s->joints[i].bl_dm = 0.0;
        }
        s->growth_sample = s->k;
        s->learn_end_sample = -1;
        s->set_sample = -1;
        s->set_by_limit = 0;
        s->adapt_state = VCS_INIT;
        if (s->log != NULL) {
            char buf[128];
            snprintf(buf, sizeof buf, "sample %lld: adaptation requested: %s -> init",
                     (long long)s->k, ADAPT_NAMES[prev]);
            vcs_log(s, VCS_LOG_EVENT, buf);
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
            int stable = s->k - s->growth_sample >= s->learning_stable_samples;
            if (stable || s->learn_count >= s->learning_max_samples) {
                /* LearningEnd on a reliable estimate (no joint's Coll_Ident grew
                 * for learning_stable_s) or at learning_max_s.  Set service
                 * (eq. 15), then Adapt. */
                for (i = 0; i < s->n_joints; i++) {
                    VcsJoint *j = &s->joints[i];
                    double mn = vcs_bias_floor(s, i);
                    j->c_target = (mn > j->c_ident) ? mn : j->c_ident;
                    j->c0 = j->c_target;
                    j->adapt_count = 0;
                }
                s->adapt_active = 1;
                s->set_sample = s->k;
                s->set_by_limit = !stable;
                st = VCS_ADAPT;
            }
        }
        s->learn_count += 1;
    }
    s->adapt_state = st;
    if (st != prev && s->log != NULL) {
        char buf[128];
        snprintf(buf, sizeof buf, "sample %lld: adaptation %s -> %s%s", (long long)s->k,
                 ADAPT_NAMES[prev], ADAPT_NAMES[st],
                 st != VCS_ADAPT ? ""
                 : s->set_by_limit ? " (Set service applied the learned sensitivity at"
                                     " learning_max_s, the estimate still growing)"
                                   : " (Set service applied the learned sensitivity)");
        vcs_log(s, VCS_LOG_EVENT, buf);
    }
}

/* The rising edge of acknowledge (VirtualCollisionSensor._acknowledge): the latest
 * flagged episode was no collision.  Each joint the paper's test flagged in it
 * learns the episode's estimate of eq. (13), the largest abs(R) - m_err flagged,
 * applied at once (as Set applies the learned estimate; before any adaptation as
 * Coll_bias, Remark 3); the envelope takes the bins it flagged into their bands. */
void vcs_acknowledge(VcsSensor *s) {
    int32_t i;
    for (i = 0; i < s->n_joints; i++) {
        VcsJoint *j = &s->joints[i];
        if (j->ack_peak > 0.0) {
            if (j->ack_peak > j->c_ident) j->c_ident = j->ack_peak;
            if (s->adapt_active) {
                double mn = vcs_bias_floor(s, i);
                j->c_target = (mn > j->c_ident) ? mn : j->c_ident;
                j->c0 = j->c_target;
                j->adapt_count = 0;
            } else if (j->ack_peak > j->c0) {
                j->c0 = j->ack_peak;
            }
            j->ack_peak = 0.0;
        }
    }
    vcs_envelope_acknowledge(s);
    if (s->log != NULL) {
        char buf[96];
        snprintf(buf, sizeof buf, "sample %lld: acknowledged: the latest flagged episode"
                 " taught", (long long)s->k);
        vcs_log(s, VCS_LOG_EVENT, buf);
    }
}
