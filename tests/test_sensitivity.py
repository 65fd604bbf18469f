"""Sensitivity learning and adaptation (Section 4, Figures 9 and 10, eqs. 12 to 16).

The FSM IDLE -> INIT -> LEARNING -> ADAPT -> IDLE with exact sample counts,
the Set service (eq. 15) with the ``coll_bias_min`` floor, the adaptation law
(14) after a new Coll_Ident estimate (eq. 16), Remark 3 and the rising-edge
semantics of AdaptReq.

The scenarios keep I_DM constant (the joint is steady, so every sample is
tested) and T_s long (100 s), so that m_err is the residue of the first sample,
0.1 A, for the whole run; the residue then is 0.1 A plus raised-cosine bumps,
and Coll_Ident = max(|R| - m_err) can be computed by hand from the filtered
bumps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.reference import bump, expected_residue

from vcs_fmu.params import SensorParams
from vcs_fmu.sensor import AdaptState, VirtualCollisionSensor

IDLE, INIT, LEARNING, ADAPT = (AdaptState.IDLE, AdaptState.INIT, AdaptState.LEARNING,
                               AdaptState.ADAPT)
M_ERR = 0.1          # the residue of the first sample, held as m_err (T_s = 100 s)


def params_for(n_joints=1, **changes):
    # a reliability window of one sample: Set at the end of the learning time unless
    # Coll_Ident grows on its very last sample (the wait is tested on its own below)
    base = dict(n_joints=n_joints, ts_steady_s=100.0, coll_bias0=1.0, learning_time_s=0.2,
                learning_stable_s=0.001)
    base.update(changes)
    return SensorParams(startup_hold_s=0.0, **base)


def currents(n, bumps, n_joints):
    """Measured = 0.1 A + bumps (list of (joint, start, width, height)); model = 0."""
    measured = np.full((n, n_joints), M_ERR)
    for joint, start, width, height in bumps:
        measured[:, joint] += bump(n, start, width, height)
    return measured, np.zeros((n, n_joints))


def request(n, *ranges):
    """AdaptReq true on each [start, stop) range."""
    req = np.zeros(n, dtype=bool)
    for start, stop in ranges:
        req[start:stop] = True
    return req


def expected_adapt_states(n, edge, learning_samples):
    states = np.full(n, int(IDLE))
    states[edge] = INIT
    states[edge + 1:edge + 1 + learning_samples] = LEARNING
    states[edge + 1 + learning_samples] = ADAPT
    return states


# -- the FSM of Figure 10 -----------------------------------------------------------
@pytest.mark.parametrize(("changes", "learning_samples"), [
    (dict(learning_time_s=0.01), 10),
    (dict(learning_time_s=0.0254), 25),                              # rounded to a sample
    (dict(learning_cycles=2, cycle_period_s=0.005, learning_time_s=99.0), 10),
    (dict(learning_cycles=3, cycle_period_s=0.012, dt=0.002), 18),
])
def test_fsm_goes_idle_init_learning_adapt_idle_with_exact_sample_counts(changes,
                                                                         learning_samples):
    params = params_for(**changes)
    assert params.learning_samples == learning_samples
    n = 60
    measured, model = currents(n, [], 1)
    sensor = VirtualCollisionSensor(params)
    trace = sensor.run(measured, model, request(n, (5, n)))
    np.testing.assert_array_equal(trace.adapt_state,
                                  expected_adapt_states(n, 5, learning_samples))
    assert sensor.adapt_state == IDLE
    assert sensor.set_time == pytest.approx((5 + 1 + learning_samples) * params.dt)


def test_zero_learning_time_goes_from_init_straight_to_adapt():
    params = params_for(learning_time_s=0.0)
    measured, model = currents(10, [], 1)
    trace = VirtualCollisionSensor(params).run(measured, model, request(10, (3, 4)))
    np.testing.assert_array_equal(trace.adapt_state, [0, 0, 0, INIT, ADAPT, 0, 0, 0, 0, 0])


def test_held_request_does_not_restart_init():
    params = params_for(learning_time_s=0.01)
    n = 80
    measured, model = currents(n, [], 1)
    trace = VirtualCollisionSensor(params).run(measured, model, request(n, (5, n)))
    assert np.count_nonzero(trace.adapt_state == INIT) == 1
    assert np.count_nonzero(trace.adapt_state == ADAPT) == 1
    assert np.all(trace.adapt_state[17:] == IDLE)


def test_a_new_rising_edge_during_learning_restarts_init():
    params = params_for(learning_time_s=0.01)
    n = 60
    measured, model = currents(n, [], 1)
    trace = VirtualCollisionSensor(params).run(measured, model, request(n, (5, 7), (12, 14)))
    assert trace.adapt_state[11] == LEARNING
    np.testing.assert_array_equal(trace.adapt_state[12:], expected_adapt_states(n, 12, 10)[12:])
    np.testing.assert_array_equal(trace.adapt_state[:12], [0] * 5 + [INIT] + [LEARNING] * 6)


def test_a_rising_edge_in_every_sample_pair_keeps_restarting_init():
    params = params_for(learning_time_s=0.01)
    n = 40
    req = (np.arange(n) % 4) < 2                                     # edge every 4 samples
    measured, model = currents(n, [], 1)
    trace = VirtualCollisionSensor(params).run(measured, model, req)
    assert not np.any(trace.adapt_state == ADAPT)
    np.testing.assert_array_equal(trace.adapt_state[::4], [INIT] * 10)


def test_init_discards_the_previous_coll_ident():
    params = params_for(learning_time_s=0.01)
    n = 500
    measured, model = currents(n, [(0, 10, 60, 0.5)], 1)
    sensor = VirtualCollisionSensor(params)
    sensor.run(measured[:400], model[:400])
    assert sensor.coll_ident[0] > 0.3                                # learned from the bump
    out = sensor.step(measured[400], model[400], adapt_request=True)
    assert out.adapt_state == INIT
    assert sensor.coll_ident[0] == pytest.approx(0.0, abs=1e-9)      # flat residue again


# -- Remark 3 -------------------------------------------------------------------------
def test_remark3_without_request_coll_bias_stays_coll_bias0_while_coll_ident_learns():
    params = params_for(n_joints=2, coll_bias0=[0.7, 1.3], tau_a_s=0.01)
    n = 1500
    measured, model = currents(n, [(0, 100, 60, 0.3), (0, 800, 60, 0.5), (1, 300, 80, 0.4)], 2)
    sensor = VirtualCollisionSensor(params)
    trace = sensor.run(measured, model)
    assert np.all(trace.coll_bias[:, 0] == 0.7)
    assert np.all(trace.coll_bias[:, 1] == 1.3)
    assert np.all(trace.adapt_state == IDLE)
    # Coll_Ident kept learning (eq. 13): several estimates on joint 1, the last the largest
    s_ident = trace.threshold_ident[:, 0]
    assert len(np.unique(s_ident)) > 10
    r = np.abs(expected_residue(params, measured, model))
    np.testing.assert_allclose(sensor.coll_ident, r.max(axis=0) - M_ERR, rtol=1e-12)
    assert not trace.collision_any.any()


# -- Set (eq. 15) and the floor ---------------------------------------------------------
def learning_scenario(coll_bias_min=0.2):
    """Two joints; a big bump before the request (to be discarded by Init), one bump
    each during learning: joint 1 learns 0.1 + ~0.4 A, joint 2 learns less than the floor."""
    params = params_for(n_joints=2, coll_bias_min=coll_bias_min, learning_time_s=0.3)
    n = 800
    measured, model = currents(n, [(0, 20, 60, 0.8), (0, 250, 60, 0.5), (1, 300, 60, 0.1)], 2)
    req = request(n, (150, n))
    return params, measured, model, req


def test_set_applies_the_learned_coll_ident_with_the_coll_bias_min_floor():
    params, measured, model, req = learning_scenario(coll_bias_min=0.2)
    sensor = VirtualCollisionSensor(params)
    trace = sensor.run(measured, model, req)
    k_adapt = 150 + 1 + params.learning_samples
    assert trace.adapt_state[k_adapt] == ADAPT
    r = np.abs(expected_residue(params, measured, model))
    learned = np.max(r[150:k_adapt], axis=0) - M_ERR        # eq. (13) over INIT + LEARNING
    assert learned[0] > 0.2 > learned[1] > 0.0
    expected = np.maximum(learned, 0.2)                     # eq. (15), floored
    np.testing.assert_allclose(trace.coll_bias[k_adapt], expected, rtol=1e-12)
    np.testing.assert_allclose(trace.coll_bias[k_adapt:], np.tile(expected, (800 - k_adapt, 1)),
                               rtol=1e-12)                  # no new estimate: it stays
    # before the Set, and during Init and Learning, Coll_bias0
    assert np.all(trace.coll_bias[:k_adapt] == 1.0)
    # the bump before the request was discarded: it was bigger than what was applied
    assert np.max(r[:150, 0]) - M_ERR > learned[0] + 0.2
    assert sensor.set_time == pytest.approx(k_adapt * params.dt)


def test_set_with_no_virtual_collision_during_learning_applies_coll_bias_min():
    params = params_for(n_joints=2, coll_bias_min=[0.05, 0.3], learning_time_s=0.05)
    n = 200
    measured = np.full((n, 2), 2.0)
    trace = VirtualCollisionSensor(params).run(measured, measured, request(n, (10, n)))
    k_adapt = 10 + 1 + 50
    np.testing.assert_array_equal(trace.coll_bias[k_adapt:], np.tile([0.05, 0.3], (n - k_adapt, 1)))
    np.testing.assert_allclose(trace.threshold[k_adapt:],
                               np.tile(1.1 * np.array([0.05, 0.3]), (n - k_adapt, 1)), rtol=1e-12)


def test_thresholds_drop_at_set_so_a_smaller_residue_is_a_collision():
    """Figure 11: after Set the applied threshold falls from alpha (m_err + Coll_bias0)."""
    params, measured, model, req = learning_scenario()
    k_adapt = 150 + 1 + params.learning_samples
    late = bump(800, 650, 60, 0.9)
    measured = measured + late[:, None]
    basic = VirtualCollisionSensor(params).run(measured, model)
    adapted = VirtualCollisionSensor(params).run(measured, model, req)
    assert adapted.threshold[k_adapt, 0] < 0.6
    assert basic.threshold[k_adapt, 0] == pytest.approx(1.1 * (M_ERR + 1.0))
    assert not basic.collision[:, 0].any()
    assert adapted.collision[650:710, 0].any()
    assert not adapted.collision[:650].any()


def test_second_request_keeps_the_applied_coll_bias_during_learning():
    params, measured, model, req = learning_scenario()
    k_adapt = 150 + 1 + params.learning_samples
    req2 = req.copy()
    req2[600:] = False
    req2[650:] = True                                       # a second rising edge at 650
    trace = VirtualCollisionSensor(params).run(measured, model, req2)
    applied = trace.coll_bias[k_adapt]
    assert trace.adapt_state[650] == INIT
    np.testing.assert_array_equal(trace.coll_bias[650:800], np.tile(applied, (150, 1)))
    assert np.all(applied < 1.0)


# -- the adaptation law, eqs. (14) and (16) ---------------------------------------------
TAU_A = 0.05


def adaptation_scenario():
    """One joint: Set at sample 461, then at 550 a bump above S_Ident but below S_coll."""
    params = params_for(learning_time_s=0.3, tau_a_s=TAU_A, coll_bias_min=0.05)
    n = 1300
    measured, model = currents(n, [(0, 250, 60, 0.3), (0, 550, 60, 0.325)], 1)
    req = request(n, (150, n))
    return params, measured, model, req


def last_estimate(params, measured, model, k_from):
    """The last sample at which eq. (13) fires after ``k_from``: the peak of the bump."""
    r = np.abs(expected_residue(params, measured, model))[:, 0]
    k_last = k_from + int(np.argmax(r[k_from:]))
    return k_last, r[k_last] - M_ERR


def test_coll_bias_after_a_new_estimate_relaxes_from_coll_bias_at_that_instant():
    """Eq. (16): Coll_0 = Coll_bias at the estimate; then eq. (14) with tau_a."""
    params, measured, model, req = adaptation_scenario()
    trace = VirtualCollisionSensor(params).run(measured, model, req)
    cb = trace.coll_bias[:, 0]
    k_adapt = 150 + 1 + params.learning_samples
    k_last, target = last_estimate(params, measured, model, 500)
    assert not trace.collision_any.any()
    coll_0 = cb[k_last]
    assert target > cb[k_adapt] + 0.015                     # the new estimate is larger
    # while the residue rises every sample is a new estimate (eq. 16 restarts the law):
    # Coll_bias may only creep, not jump, towards the target
    assert cb[k_adapt] <= coll_0 <= cb[k_adapt] + 0.1 * (target - cb[k_adapt])
    # the approach to the target is geometric with ratio exp(-dt / tau_a) ...
    gap = cb[k_last + 1:k_last + 300] - target              # 6 tau_a: the gap is still > 1e-5 A
    ratio = gap[1:] / gap[:-1]
    np.testing.assert_allclose(ratio, math.exp(-params.dt / TAU_A), rtol=1e-9)
    # ... and starts from Coll_bias at the estimate (at most one step of the law away)
    one_step = (target - coll_0) * (1 - math.exp(-params.dt / TAU_A))
    assert 0.0 <= cb[k_last + 1] - coll_0 <= one_step + 1e-12
    assert cb[-1] == pytest.approx(target, abs=1e-6)        # 14 tau_a later: there
    np.testing.assert_allclose(trace.threshold[:, 0], 1.1 * (M_ERR + cb), rtol=1e-12)


def test_coll_bias_follows_the_closed_form_of_eq14_from_the_estimate_instant():
    """t_adapt = 0 on the sample of the last estimate and advances by dt after it."""
    params, measured, model, req = adaptation_scenario()
    trace = VirtualCollisionSensor(params).run(measured, model, req)
    cb = trace.coll_bias[:, 0]
    k_last, target = last_estimate(params, measured, model, 500)
    coll_0 = cb[k_last]
    k = np.arange(k_last, len(cb))
    t_adapt = (k - k_last) * params.dt
    closed_form = target + np.exp(-t_adapt / TAU_A) * (coll_0 - target)
    np.testing.assert_allclose(cb[k_last:], closed_form, rtol=1e-12)


def test_after_set_the_adaptation_law_holds_coll_bias_until_a_new_estimate():
    params, measured, model, req = adaptation_scenario()
    trace = VirtualCollisionSensor(params).run(measured, model, req)
    k_adapt = 150 + 1 + params.learning_samples
    cb = trace.coll_bias[:, 0]
    assert np.all(cb[k_adapt:540] == cb[k_adapt])           # Coll_0 = target: eq. (14) is flat
    assert cb[k_adapt] < 0.3


def test_a_new_estimate_on_one_joint_does_not_move_coll_bias_of_another():
    """t_adapt and Coll_0 are per joint (Figure 9, eq. 16)."""
    params = params_for(n_joints=2, learning_time_s=0.2, tau_a_s=0.1)
    n = 1200
    measured, model = currents(n, [(0, 50, 60, 0.3), (1, 80, 60, 0.5),       # learning
                                   (0, 400, 60, 0.32),                        # new estimate, j1
                                   (1, 700, 60, 0.52)], 2)                    # new estimate, j2
    trace = VirtualCollisionSensor(params).run(measured, model, request(n, (10, n)))
    cb1 = trace.coll_bias[:, 0]
    k1, target1 = last_estimate(params, measured[:, :1], model[:, :1], 380)
    assert not trace.collision_any.any()
    assert trace.coll_bias[750, 1] > trace.coll_bias[690, 1]                # joint 2 adapting
    # joint 1 approaches its own target monotonically, whatever joint 2 does
    assert np.all(np.diff(cb1[k1:]) >= 0.0)
    coll_0 = cb1[k1]
    t_adapt = (np.arange(k1, n) - k1) * params.dt
    np.testing.assert_allclose(cb1[k1:], target1 + np.exp(-t_adapt / 0.1) * (coll_0 - target1),
                               rtol=1e-12)
