"""The readings of the paper the sensor takes (docs/design/paper-readings.md), one behaviour each.

- Remark 4: the basic sensor is S = m_err + Coll_bias0, alpha = 1.
- Section 3.2 / Remark 4: reversing, reversing_dm and impulse are "surely unsafe"
  states where a collision must be detectable; the collision test there uses the
  model error built from the samples before the unsafe episode.
- Section 3.2: the FSM leaves steady for moving, with hysteresis and a minimum
  dwell in the unsafe states, so it does not chatter.
- Section 3.2.1: on-line noise limits learn the noise, not a contact, and their
  floor sits under the noise.
- Section 4: the Set service waits for a reliable Coll_Ident.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.reference import piecewise_ramp

from vcs_fmu.params import PAPER_SENSOR, SensorParams
from vcs_fmu.sensor import AdaptState, JointState, VirtualCollisionSensor

DT = 0.001


def ramp(n, slopes, start=0.0):
    return piecewise_ramp(n, DT, slopes, start)


# -- Remark 4: the basic sensor ------------------------------------------------------
def test_basic_sensor_has_alpha_one_and_threshold_m_err_plus_coll_bias0():
    params = SensorParams(startup_hold_s=0.0, n_joints=1, alpha=1.0, ts_steady_s=100.0)
    n = 300
    model = np.full(n, 2.0)
    measured = model + 0.1
    trace = VirtualCollisionSensor(params).run(measured[:, None], model[:, None])
    np.testing.assert_allclose(trace.threshold[:, 0], trace.model_error[:, 0] + 1.0,
                               rtol=1e-12)


def test_basic_params_carry_alpha_one_and_keep_every_other_field():
    params = SensorParams(startup_hold_s=0.0,
                          n_joints=3, coll_bias0=[1.0, 2.0, 3.0], learning_cycles=3,
                          cycle_period_s=8.0)
    basic = params.basic()
    assert basic.alpha == 1.0 and params.alpha == 1.1
    # the paper's sensor with alpha = 1: every field but those of the preset "paper"
    assert basic.replace(alpha=params.alpha) == params.paper()
    assert params.paper().replace(**{k: getattr(params, k) for k in PAPER_SENSOR}) == params
    assert basic.to_dict()["alpha"] == 1.0          # what a result.json records
    assert not basic.cycle_envelope and basic.startup_hold_s == 0.0


def test_an_adaptation_request_with_alpha_one_is_ignored():
    """Section 5: with alpha = 1, S_coll would equal S_Ident after Set."""
    params = SensorParams(startup_hold_s=0.0, n_joints=1, alpha=1.0, learning_time_s=0.01)
    n = 100
    x = np.full((n, 1), 1.0)
    sensor = VirtualCollisionSensor(params)
    trace = sensor.run(x, x, np.ones(n, dtype=bool))
    assert np.all(trace.adapt_state == AdaptState.IDLE)
    assert sensor.set_time is None and np.all(trace.coll_bias == 1.0)


# -- Section 3.2, Remark 4: the unsafe states are testable ------------------------------
def reversal_collision(delta: float, n: int = 900):
    """I_DM rises at 2 A/s; the measured current follows (0.3 A above it) and then
    reverses at sample 400 while I_DM goes on rising: the joint is in reversing
    and the residue grows at 4 A/s, as when an obstacle holds the joint back."""
    params = SensorParams(startup_hold_s=0.0,
                          n_joints=1, dt=DT, delta=delta, noise_tau_s=1e9, noise_floor=0.5)
    model = ramp(n, [(100, 2.0)])
    measured = ramp(n, [(100, 2.0), (400, -2.0)]) + 0.3
    return params, measured, model


def unsteady_bound_before(sensor, params):
    """delta est_err + Coll_bias from the sensor's state: est_err of eq. (10) from the
    eq. (10)/(11) buffers (the estimate the test of the next sample can rely on)."""
    j = sensor.get_state().joints[0]
    big_err = j.sum_err / j.buf_n
    est_err = big_err + 3.0 * math.sqrt(max(j.sum_dev / j.buf_n, 0.0))
    return params.delta * est_err + params.coll_bias0[0]


@pytest.mark.parametrize("delta", [0.5, 0.05], ids=["paper_delta", "figure5_delta_0.05"])
def test_collision_in_reversing_at_1_5_times_delta_est_err_plus_coll_bias_is_flagged(delta):
    """Read with err_us taking |R| before the test, m_err >= (1 - delta) |R| and a
    collision would need about 2.4 (delta est_err + Coll_bias); with delta <= 1 - 1/alpha
    (0.05 of Figure 5) it could never be flagged."""
    params, measured, model = reversal_collision(delta)
    sensor = VirtualCollisionSensor(params)
    k_rev = None
    flagged = None
    bound = None
    for k in range(len(model)):
        out = sensor.step([measured[k]], [model[k]])
        state = int(out.joint_state[0])
        if k_rev is None and state == JointState.REVERSING:
            k_rev = k
        if k_rev is None:
            bound = unsteady_bound_before(sensor, params) if sensor.get_state().joints[
                0].buf_n else None
            continue
        if abs(out.residue[0]) >= 1.5 * bound:
            assert state == JointState.REVERSING          # still reversing there
            flagged = bool(out.collision[0]) or bool(flagged)
            break
        flagged = flagged or bool(out.collision[0])
    assert k_rev is not None and bound is not None and bound > 1.0
    assert flagged, "a residue of 1.5 (delta est_err + Coll_bias) in reversing went unflagged"


def test_no_combination_of_delta_and_alpha_leaves_the_unsafe_states_untestable():
    """With the threshold built from the samples before the unsafe episode, every
    delta in [0, 1] and alpha >= 1 leaves a finite threshold there: nothing to refuse."""
    for alpha in (1.1, 2.0, 1.0):
        for delta in (0.0, 0.05, 0.09, 0.5, 1.0):
            params, measured, model = reversal_collision(delta, n=1400)   # |R| to 4.3 A
            params = params.replace(alpha=alpha)
            trace = VirtualCollisionSensor(params).run(measured[:, None], model[:, None])
            assert trace.collision[:, 0].any(), (delta, alpha)


# -- Section 3.2: no chatter ---------------------------------------------------------
def state_changes(states):
    return int(np.count_nonzero(np.diff(np.asarray(states, dtype=int))))


def test_model_current_derivative_hovering_at_the_steady_limit_does_not_flip_the_state():
    """|dI_DM/dt| oscillates around steady_rate_limit (1 A/s) for 2 s."""
    n = 2000
    t = np.arange(n) * DT
    # slope 1 A/s plus a ripple whose filtered derivative is about +/- 0.15 A/s
    model = 1.0 * t + 0.15 / (2 * np.pi * 5.0) * np.sin(2 * np.pi * 5.0 * t)
    params = SensorParams(startup_hold_s=0.0, n_joints=1, dt=DT)
    trace = VirtualCollisionSensor(params).run(model[:, None], model[:, None])
    states = trace.joint_state[:, 0]
    assert np.any(states == JointState.STEADY) and np.any(states != JointState.STEADY)
    # without the hysteresis: one steady entry and exit per crossing, about 20 in 2 s
    assert state_changes(states) <= 3


def test_derivative_error_hovering_at_the_noise_limit_does_not_flip_every_sample():
    """e = dI/dt - dI_DM/dt sits on the noise limit (1.5 A/s) with 5 mA of sensor
    noise on top, while I_DM rises: read afresh each sample, every noise crossing would
    be a state change."""
    n = 1500
    t = np.arange(n) * DT
    params = SensorParams(startup_hold_s=0.0, n_joints=1, dt=DT, noise_tau_s=1e9, noise_floor=0.5)
    model = ramp(n, [(100, 3.0)])
    rng = np.random.default_rng(2)
    measured = (model + np.where(t > 0.3, -1.5 * (t - 0.3), 0.0)
                + 0.005 * rng.standard_normal(n))
    trace = VirtualCollisionSensor(params).run(measured[:, None], model[:, None])
    states = trace.joint_state[400:, 0]
    assert np.any(states == JointState.MOVING) and np.any(states == JointState.REVERSING)
    # at most one return to moving per 20 ms (unsafe_min_dwell_s): <= 2 changes per 20 ms
    # (131 changes in these 1.1 s without the dwell)
    assert state_changes(states) <= 2 * len(states) * DT / 0.02 + 2


# -- Section 3.2.1: noise limits ---------------------------------------------------------
def steady_with_noise(n, noise_a=0.02, seed=4):
    rng = np.random.default_rng(seed)
    model = np.full(n, 2.0)
    return model + noise_a * rng.standard_normal(n), model


def sigma_of(sensor):
    return math.sqrt(sensor.get_state().joints[0].var)


def test_noise_limits_follow_20_ma_of_sensor_noise_not_the_floor():
    params = SensorParams(startup_hold_s=0.0, n_joints=1, dt=DT)
    measured, model = steady_with_noise(3000)
    sensor = VirtualCollisionSensor(params)
    sensor.run(measured[:, None], model[:, None])
    # about 0.33 A/s of derivative noise: the limits are the noise's, well above the floor
    assert 0.25 < sigma_of(sensor) < 0.45
    assert sigma_of(sensor) > 2.0 * params.noise_floor[0]


def test_a_contact_during_steady_does_not_widen_the_noise_limits():
    params = SensorParams(startup_hold_s=0.0, n_joints=1, dt=DT)
    measured, model = steady_with_noise(4000)
    sensor = VirtualCollisionSensor(params)
    sensor.run(measured[:2000, None], model[:2000, None])
    before = sigma_of(sensor)
    # a contact: the measured current rises at 60 A/s to 4 A and stays, I_DM steady
    contact = np.clip(60.0 * (np.arange(2000) * DT), 0.0, 4.0)
    trace = sensor.run((measured[2000:] + contact)[:, None], model[2000:, None])
    assert np.all(trace.joint_state[:, 0] == JointState.STEADY)
    assert trace.collision[:, 0].any()
    assert sigma_of(sensor) < 1.3 * before


# -- Section 4: Set waits for a reliable estimate ----------------------------------------
def test_set_waits_until_coll_ident_stopped_growing_for_the_stable_window():
    """A virtual collision at the end of the learning time raises Coll_Ident: Set
    waits learning_stable_s after it instead of applying at the end of the time."""
    from support.reference import bump

    params = SensorParams(startup_hold_s=0.0,
                          n_joints=1, dt=DT, ts_steady_s=100.0, learning_time_s=0.2,
                          learning_stable_s=0.1)
    n = 800
    model = np.zeros(n)
    measured = 0.1 + bump(n, 180, 60, 0.4)          # a bump peaking at 210: after Init + 0.2 s
    sensor = VirtualCollisionSensor(params)
    req = np.zeros(n, dtype=bool)
    req[5:] = True
    trace = sensor.run(measured[:, None], model[:, None], req)
    rec = sensor.set_record
    k_end = 5 + 1 + params.learning_samples                    # the old Set sample
    assert rec["learning_end_time"] == pytest.approx(k_end * DT)
    assert trace.adapt_state[k_end] == AdaptState.LEARNING     # not applied on time alone
    k_growth = int(round(rec["last_growth_time"] / DT))
    assert k_growth > 180
    k_set = int(round(sensor.set_time / DT))
    assert k_set == k_growth + params.learning_stable_samples
    assert trace.adapt_state[k_set] == AdaptState.ADAPT
    assert "waited" in rec["set_reason"] and "reliable" in rec["set_reason"]


def test_result_json_set_reason_tells_a_wait_from_a_set_at_the_end_of_learning():
    from vcs_fmu.results import set_reason

    params = SensorParams(startup_hold_s=0.0, learning_cycles=3, cycle_period_s=8.0)
    end = 0.5 + 0.001 + 24.0                        # Init sample after the request, then 3 cycles
    on_time = set_reason(params, 0.5, end + 0.002)  # a logged Set a sample or two late
    assert on_time["learning_end_time"] == pytest.approx(end)
    assert on_time["set_reason"].endswith("at once")
    late = set_reason(params, 0.5, end + 3.0)
    assert "waited 3.000 s for a reliable estimate" in late["set_reason"]
    assert set_reason(params, None, None) == {"learning_end_time": None, "set_by": None,
                                              "set_reason": None}
    assert set_reason(params, 0.5, None)["set_reason"].startswith("not applied")
