"""The sensor as a whole: synthetic cyclic robot, input faults and the Python API.

The synthetic traces (``vcs_fmu.testing.synthetic``) are a 6-joint point-to-point
program with a 2 s period: per move an acceleration ramp, a constant-velocity
cruise and a deceleration ramp, then a dwell. Learning takes three cycles
(``learning_cycles=3``, Section 6); collisions are injected after it, where the
collision-free run says the joint is steady (a dwell, or a cruise whose I_DM is
flat), because in the moving state the paper skips the test.
"""

from __future__ import annotations

import math
from array import array

import numpy as np
import pytest

from vcs_fmu.params import SensorParams
from vcs_fmu.sensor import (
    AdaptState,
    JointState,
    SensorState,
    VirtualCollisionSensor,
)
from vcs_fmu.signals import FLOAT_SIGNALS
from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision

PERIOD_S = 2.0
DT = 0.001


def params_for(n_joints, **changes):
    """Three learning cycles of 2 s at 1 kHz, other parameters by default."""
    base = dict(n_joints=n_joints, dt=DT, learning_cycles=3, cycle_period_s=PERIOD_S)
    return SensorParams(**{**base, **changes})


PARAMS = params_for(6)
CYCLE = int(round(PERIOD_S / DT))
SIGNAL_NAMES = ("residue", "model_error", "coll_bias", "threshold", "threshold_ident",
                "collision", "collision_any", "joint_state", "adapt_state", "input_fault")


def adapt_from_start(n):
    """AdaptReq raised on the first sample and held: learning covers cycles 1 to 3."""
    return np.ones(n, dtype=bool)


def run(trace, adapt=True, params=PARAMS):
    sensor = VirtualCollisionSensor(params)
    n = len(trace.time)
    out = sensor.run(trace.measured_current, trace.model_current,
                     adapt_from_start(n) if adapt else None)
    return sensor, out


@pytest.fixture(scope="module")
def program():
    """Six cycles, collision free, and the sensor's trace of them with adaptation."""
    trace = cyclic_currents(n_joints=6, cycles=6, dt=DT, period_s=PERIOD_S, seed=0)
    sensor, out = run(trace)
    return trace, sensor, out


def steady_onset(clean, joint, t_from_s, t_to_s, hold=80):
    """First sample in [t_from, t_to) from which ``joint`` stays steady ``hold`` samples."""
    steady = clean.joint_state[:, joint] == JointState.STEADY
    for k in range(int(round(t_from_s / DT)), int(round(t_to_s / DT))):
        if steady[k:k + hold].all():
            return k
    return None


# -- collision free ------------------------------------------------------------------
def test_learning_three_cycles_then_set_and_adapt(program):
    trace, sensor, out = program
    n_learn = PARAMS.learning_samples
    assert n_learn == 3 * CYCLE
    np.testing.assert_array_equal(out.adapt_state[:n_learn + 3],
                                  [AdaptState.INIT] + [AdaptState.LEARNING] * n_learn
                                  + [AdaptState.ADAPT, AdaptState.IDLE])
    assert sensor.set_time == pytest.approx((n_learn + 1) * DT)
    # Set applied the learned sensitivity, below Coll_bias0 and not below the floor
    applied = out.coll_bias[n_learn + 1]
    assert np.all(applied < 0.5) and np.all(applied >= 0.05)
    assert np.all(out.coll_bias[:n_learn + 1] == 1.0)


def test_no_false_alarm_in_six_collision_free_cycles(program):
    _, _, out = program
    assert not out.collision_any.any()
    assert not out.input_fault.any()
    # the test did run: every joint spent at least 10 % of the time steady
    assert np.all((out.joint_state == JointState.STEADY).mean(axis=0) > 0.1)


def test_no_false_alarm_with_constant_coll_bias0(program):
    trace, _, _ = program
    _, out = run(trace, adapt=False)
    assert not out.collision_any.any()
    assert np.all(out.coll_bias == 1.0)


# -- collisions in dwell and cruise --------------------------------------------------
CASES = {
    "dwell_joint2": (1, 8.8, 9.0),
    "dwell_joint5": (4, 9.8, 10.0),
    "dwell_joint6_cycle6": (5, 11.8, 12.0),
    "cruise": (None, 9.2, 9.6),          # a joint whose I_DM is flat while cruising
}


def collision_case(program, name):
    trace, _, clean = program
    joint, t_from, t_to = CASES[name]
    joints = [joint] if joint is not None else range(6)
    for j in joints:
        k_on = steady_onset(clean, j, t_from, t_to)
        if k_on is not None:
            return j, k_on, inject_collision(trace, k_on * DT, joints=(j,))
    pytest.fail(f"{name}: no steady stretch in [{t_from}, {t_to}) s")


@pytest.mark.parametrize("name", list(CASES))
def test_collision_is_detected_on_its_joint_and_earlier_with_adapted_sensitivity(program, name):
    j, k_on, hit = collision_case(program, name)
    _, adapted = run(hit, adapt=True)
    _, basic = run(hit, adapt=False)
    for out in (adapted, basic):
        assert not out.collision_any[:k_on].any()
        k_det, joints = out.first_detection()
        assert k_det is not None and joints == [j + 1]
    delay_adapted = adapted.first_detection()[0] - k_on
    delay_basic = basic.first_detection()[0] - k_on
    assert adapted.coll_bias[k_on, j] < 0.5 * basic.coll_bias[k_on, j]
    assert delay_adapted < delay_basic
    assert delay_adapted <= 20                             # ms: "some tens of ms" at most
    # the collision is flagged on that joint only, for as long as it lasts in steady
    steady_after = adapted.joint_state[k_on:k_on + 80, j] == JointState.STEADY
    assert steady_after.all()
    assert adapted.collision[k_on + delay_adapted:k_on + 80, j].all()
    others = np.delete(adapted.collision[k_on:k_on + 80], j, axis=1)
    assert not others.any()


def test_collision_in_an_acceleration_ramp_is_not_tested_while_moving(program):
    """Section 3.2: moving is a safe state. A collision that starts while both
    derivatives rise together stays 'moving' and is not flagged there by the paper's
    sensor (the preset "paper": no cycle envelope), even on samples where |R| exceeds
    S_coll (a collision that starts in a ramp may even be absorbed by m_err and never be
    flagged: eqs. 9-11 track the residue)."""
    trace, _, clean = program
    j, k_on = 3, int(round(9.1 / DT))                      # joint 4, ramp of the 2nd move
    assert np.all(clean.joint_state[k_on - 20:k_on + 10, j] == JointState.MOVING)
    hit = inject_collision(trace, k_on * DT, joints=(j,))
    _, out = run(hit, params=PARAMS.paper())
    states = out.joint_state[k_on:k_on + 300, j]
    moving = states == JointState.MOVING
    r = np.abs(out.residue[k_on:k_on + 300, j])
    assert moving[:15].all()                               # the collision starts in moving
    assert r.max() > 1.5                                   # the residue grows past 1.5 A
    assert np.count_nonzero(moving) >= 100                 # mostly while moving
    assert not out.collision[k_on:k_on + 300, j][moving].any()
    # the same collision in the dwell is flagged within 20 ms
    k_dwell = steady_onset(clean, j, 9.8, 10.0)
    _, dwell = run(inject_collision(trace, k_dwell * DT, joints=(j,)))
    assert dwell.first_detection()[0] - k_dwell <= 20


@pytest.mark.slow
def test_no_false_alarm_in_200_collision_free_cycles_with_adaptation():
    trace = cyclic_currents(n_joints=6, cycles=200, dt=DT, period_s=PERIOD_S, seed=1)
    sensor, out = run(trace)
    assert not out.collision_any.any()
    assert sensor.set_time == pytest.approx((PARAMS.learning_samples + 1) * DT)
    after = out.coll_bias[PARAMS.learning_samples + 1:]
    assert np.all(np.isfinite(after)) and np.all(after >= 0.05) and np.all(after < 1.0)


# -- input faults --------------------------------------------------------------------
def small_trace(n_joints=3, cycles=1, seed=4):
    return cyclic_currents(n_joints=n_joints, cycles=cycles, dt=DT, period_s=PERIOD_S, seed=seed)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("which", ["measured", "model"])
def test_input_fault_flags_collision_on_that_joint_only_and_holds_its_state(bad, which):
    trace = small_trace()
    meas, model = trace.measured_current.copy(), trace.model_current.copy()
    k_bad, j = 700, 1
    (meas if which == "measured" else model)[k_bad, j] = bad
    clean = VirtualCollisionSensor(params_for(3)).run(
        trace.measured_current, trace.model_current)
    faulty = VirtualCollisionSensor(params_for(3)).run(meas, model)
    assert faulty.input_fault[k_bad].tolist() == [False, True, False]
    assert faulty.collision[k_bad].tolist() == [False, True, False]
    assert faulty.collision_any[k_bad]
    assert np.count_nonzero(faulty.input_fault) == 1
    # the other joints do not notice
    for name in FLOAT_SIGNALS + ("collision", "joint_state"):
        a, b = getattr(faulty, name), getattr(clean, name)
        np.testing.assert_array_equal(np.delete(a, j, axis=1), np.delete(b, j, axis=1))
    # the faulty joint holds its outputs of the previous sample
    for name in FLOAT_SIGNALS + ("joint_state",):
        assert getattr(faulty, name)[k_bad, j] == getattr(faulty, name)[k_bad - 1, j]
    assert np.all(np.isfinite(faulty.residue))


@pytest.mark.parametrize("k_bad", [0, 1, 700, 701])
def test_after_an_input_fault_the_joint_continues_as_if_the_bad_sample_never_came(k_bad):
    trace = small_trace(n_joints=1)
    # no start-up hold: the hold lasts a time, which a bad sample in it also takes
    params = params_for(1, startup_hold_s=0.0)
    meas = trace.measured_current.copy()
    meas[k_bad, 0] = math.nan
    with_fault = VirtualCollisionSensor(params).run(meas, trace.model_current)
    without = VirtualCollisionSensor(params).run(np.delete(trace.measured_current, k_bad, axis=0),
                                                 np.delete(trace.model_current, k_bad, axis=0))
    for name in FLOAT_SIGNALS + ("joint_state", "collision"):
        a = np.delete(getattr(with_fault, name), k_bad, axis=0)
        np.testing.assert_array_equal(a, getattr(without, name), err_msg=name)
    assert with_fault.collision[k_bad, 0] and with_fault.input_fault[k_bad, 0]


def test_a_run_of_faulty_samples_keeps_the_collision_asserted():
    trace = small_trace()
    meas = trace.measured_current.copy()
    meas[500:520, 2] = math.nan
    out = VirtualCollisionSensor(params_for(3)).run(meas, trace.model_current)
    assert out.collision[500:520, 2].all() and out.collision_any[500:520].all()
    assert not out.collision[520:, 2].any() and not out.collision[:500].any()


# -- the Python API ------------------------------------------------------------------
def api_inputs(n=3000):
    trace = small_trace(cycles=2)
    meas = trace.measured_current[:n].copy()
    model = trace.model_current[:n]
    meas[1234, 0] = math.nan
    req = np.zeros(n, dtype=bool)
    req[100:] = True
    params = params_for(3, learning_cycles=0, learning_time_s=1.0, tau_a_s=0.5)
    return params, meas, model, req


def assert_traces_equal(a, b):
    for name in ("time",) + SIGNAL_NAMES:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_step_and_run_give_identical_results():
    params, meas, model, req = api_inputs()
    trace = VirtualCollisionSensor(params).run(meas, model, req)
    sensor = VirtualCollisionSensor(params)
    samples = [sensor.step(meas[k], model[k], adapt_request=req[k]) for k in range(len(req))]
    assert trace.adapt_state.max() == AdaptState.ADAPT                  # the run adapted
    for name in FLOAT_SIGNALS + ("collision", "joint_state", "input_fault"):
        stepped = np.array([getattr(s, name) for s in samples])
        np.testing.assert_array_equal(stepped, getattr(trace, name), err_msg=name)
    np.testing.assert_array_equal([s.collision_any for s in samples], trace.collision_any)
    np.testing.assert_array_equal([s.adapt_state for s in samples], trace.adapt_state)


def test_run_in_pieces_equals_one_run_and_time_continues():
    params, meas, model, req = api_inputs()
    whole = VirtualCollisionSensor(params).run(meas, model, req)
    sensor = VirtualCollisionSensor(params)
    first = sensor.run(meas[:1000], model[:1000], req[:1000])
    second = sensor.run(meas[1000:], model[1000:], req[1000:])
    np.testing.assert_allclose(second.time, np.arange(1000, 3000) * DT, rtol=0, atol=1e-12)
    for name in ("time",) + SIGNAL_NAMES:
        joined = np.concatenate([getattr(first, name), getattr(second, name)])
        np.testing.assert_array_equal(joined, getattr(whole, name), err_msg=name)


def test_get_state_set_state_round_trip_replays_identically():
    params, meas, model, req = api_inputs()
    sensor = VirtualCollisionSensor(params)
    sensor.run(meas[:1500], model[:1500], req[:1500])
    snapshot = sensor.get_state()
    assert isinstance(snapshot, SensorState)
    a = sensor.run(meas[1500:], model[1500:], req[1500:])
    sensor.set_state(snapshot)
    b = sensor.run(meas[1500:], model[1500:], req[1500:])
    assert_traces_equal(a, b)
    # and on a fresh sensor, twice from the same snapshot (the snapshot is not consumed)
    other = VirtualCollisionSensor(params)
    other.set_state(snapshot)
    assert_traces_equal(a, other.run(meas[1500:], model[1500:], req[1500:]))
    other.set_state(snapshot)
    assert_traces_equal(a, other.run(meas[1500:], model[1500:], req[1500:]))


def test_get_state_is_an_independent_copy():
    params, meas, model, req = api_inputs()
    sensor = VirtualCollisionSensor(params)
    sensor.run(meas[:1500], model[:1500], req[:1500])
    snapshot = sensor.get_state()
    before = (snapshot.joints[0].zi[:], snapshot.joints[0].buf_err[:], snapshot.k)
    sensor.run(meas[1500:], model[1500:], req[1500:])
    assert (snapshot.joints[0].zi, snapshot.joints[0].buf_err, snapshot.k) == before


def test_get_state_copies_every_field_of_every_joint():
    params, meas, model, req = api_inputs()
    sensor = VirtualCollisionSensor(params)
    sensor.run(meas[:1500], model[:1500], req[:1500])
    live = sensor._state                                     # white box: the state it runs on
    snapshot = sensor.get_state()
    for joint, copied in zip(live.joints, snapshot.joints, strict=True):
        for name in type(joint).__slots__:
            assert getattr(copied, name) == getattr(joint, name), name
            value = getattr(joint, name)
            if isinstance(value, list):
                assert getattr(copied, name) is not value, f"{name} is shared"
    for name in type(live).__slots__:
        if name == "envelope":                               # the cycle envelope's state
            for slot in type(live.envelope).__slots__:
                value = getattr(live.envelope, slot)
                assert getattr(snapshot.envelope, slot) == value, slot
                if isinstance(value, (list, array)):
                    assert getattr(snapshot.envelope, slot) is not value, f"{slot} is shared"
        elif name != "joints":
            assert getattr(snapshot, name) == getattr(live, name), name


def test_reset_returns_to_the_state_after_construction():
    params, meas, model, req = api_inputs()
    fresh = VirtualCollisionSensor(params).run(meas, model, req)
    sensor = VirtualCollisionSensor(params)
    sensor.run(meas, model, req)
    assert sensor.set_time is not None and np.any(sensor.coll_ident > 0.0)
    sensor.reset()
    assert sensor.adapt_state == AdaptState.IDLE and sensor.set_time is None
    assert np.all(sensor.coll_ident == 0.0)
    assert_traces_equal(fresh, sensor.run(meas, model, req))


def test_set_state_rejects_a_state_of_another_size_or_type():
    three = VirtualCollisionSensor(params_for(3))
    two = VirtualCollisionSensor(params_for(2))
    with pytest.raises(ValueError, match=r"^state\b"):
        three.set_state(two.get_state())
    with pytest.raises(ValueError, match=r"^state\b"):
        three.set_state({"joints": []})


@pytest.mark.parametrize(("args", "name"), [
    (([1.0, 2.0], [1.0, 2.0, 3.0]), "measured_current"),
    (([1.0, 2.0, 3.0], [1.0, 2.0]), "model_current"),
    (([1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0]), "measured_current"),
    ((np.ones((2, 3)), [1.0, 2.0, 3.0]), "measured_current"),
])
def test_step_with_a_wrong_shape_raises_naming_the_argument(args, name):
    sensor = VirtualCollisionSensor(params_for(3))
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        sensor.step(*args)


def test_step_rejects_a_two_dimensional_array_even_with_n_values():
    sensor = VirtualCollisionSensor(params_for(6))
    with pytest.raises(ValueError, match=r"^measured_current\b"):
        sensor.step(np.ones((2, 3)), np.ones(6))


@pytest.mark.parametrize(("meas", "model", "req", "name"), [
    (np.ones(10), np.ones((10, 3)), None, "measured_current"),
    (np.ones((10, 3)), np.ones((10, 2)), None, "model_current"),
    (np.ones((10, 2)), np.ones((10, 2)), None, "measured_current"),
    (np.ones((10, 3)), np.ones((9, 3)), None, "model_current"),
    (np.ones((10, 3)), np.ones((10, 3)), np.ones(9, bool), "adapt_request"),
    (np.ones((10, 3, 1)), np.ones((10, 3, 1)), None, "measured_current"),
])
def test_run_with_a_wrong_shape_raises_naming_the_argument(meas, model, req, name):
    sensor = VirtualCollisionSensor(params_for(3))
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        sensor.run(meas, model, req)


def test_a_rejected_call_leaves_the_state_untouched():
    params, meas, model, req = api_inputs()
    sensor = VirtualCollisionSensor(params)
    sensor.run(meas[:100], model[:100])
    with pytest.raises(ValueError):
        sensor.step([1.0], [1.0])
    with pytest.raises(ValueError):
        sensor.run(meas[100:], model[100:, :2])
    reference = VirtualCollisionSensor(params)
    reference.run(meas[:100], model[:100])
    assert_traces_equal(reference.run(meas[100:], model[100:]), sensor.run(meas[100:], model[100:]))


def test_params_must_be_sensor_params():
    with pytest.raises(TypeError, match="SensorParams"):
        VirtualCollisionSensor({"n_joints": 2})


def test_run_of_zero_samples_returns_an_empty_trace():
    sensor = VirtualCollisionSensor(params_for(2))
    out = sensor.run(np.empty((0, 2)), np.empty((0, 2)))
    assert out.residue.shape == (0, 2) and out.collision_any.shape == (0,)
    assert out.first_detection() == (None, [])


def test_trace_as_dict_and_first_detection():
    trace = small_trace()
    hit = inject_collision(trace, 0.9, joints=(2,))
    out = VirtualCollisionSensor(params_for(3)).run(hit.measured_current,
                                                                 hit.model_current)
    d = out.as_dict()
    assert list(d)[0] == "time" and set(SIGNAL_NAMES) <= set(d)
    k, joints = out.first_detection()
    assert k == int(np.flatnonzero(out.collision_any)[0]) and joints == [3]
    assert k * DT >= 0.9


def test_progress_is_reported_every_10000_samples():
    calls = []
    sensor = VirtualCollisionSensor(params_for(1))
    sensor.run(np.zeros((25_000, 1)), np.zeros((25_000, 1)),
               progress=lambda k, total: calls.append((k, total)))
    assert calls == [(0, 25_000), (10_000, 25_000), (20_000, 25_000)]
