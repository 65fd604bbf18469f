"""The paper's sensor left on in a cell: hits after Set, learning that ends, move starts,
intended contact.

Programs as cells run them (:func:`vcs_fmu.testing.synthetic.program_currents`: random
waits between cycles, sensor noise, a model error, a friction drift), default
sensor parameters unless a test says why not. The long runs use the C core
(the back-to-back test at the end holds it to the Python reference on the same
paths of the algorithm).
"""

from __future__ import annotations

import numpy as np
import pytest

from vcs_fmu.ccore import CSensor
from vcs_fmu.params import SensorParams
from vcs_fmu.sensor import AdaptState, VirtualCollisionSensor
from vcs_fmu.testing.synthetic import inject_collision, program_currents

MOVES = 4                      # moves per cycle of program_currents (its default)


def cell_program(cycles: int, seed: int = 3):
    """A cell's cyclic program: random waits of 0-1.5 s, 30 mA noise, a 5 % model
    error, friction warming up by 10 %."""
    return program_currents(n_joints=6, cycles=cycles, wait_s=(0.0, 1.5), friction_drift=0.1,
                            seed=seed)


def dwell_point(trace, cycle: int, move: int = 1, after_s: float = 0.05) -> float:
    """A time in the dwell after ``move`` of ``cycle``, s."""
    return trace.moves[cycle * MOVES + move][1] + after_s


def request_at_start(trace) -> np.ndarray:
    req = np.zeros(trace.time.shape[0], dtype=bool)
    req[:5] = True
    return req


def first_flag_delay(out, onset_s: float, joints, dt: float, within_s: float = 0.5):
    k = int(round(onset_s / dt))
    hits = np.flatnonzero(out.collision[k:k + int(within_s / dt), list(joints)].any(axis=1))
    return None if hits.size == 0 else hits[0] * dt


# -- a hit does not numb the sensor ------------------------------------------------------

def test_a_cleared_collision_leaves_the_sensitivity_for_the_next_one():
    # 2.5 A on two joints, held 0.5 s and cleared, in cycle 10; the same collision at the
    # same point of cycle 39. Measured: 17 ms and 17 ms, coll_bias before the second
    # 1.11 x that before the first (on the code that learns from every flag: 16 ms and
    # 44 ms, 2.8 x and 17 x).
    tr = cell_program(40)
    joints = (1, 2)
    first, second = dwell_point(tr, 10), dwell_point(tr, 39)
    hit = inject_collision(tr, first, joints=joints, peak_a=2.5, duration_s=0.5)
    hit = inject_collision(hit, second, joints=joints, peak_a=2.5, duration_s=0.5)
    p = SensorParams()
    out = CSensor(p).run(hit.measured_current, hit.model_current, request_at_start(tr))
    d1 = first_flag_delay(out, first, joints, p.dt)
    d2 = first_flag_delay(out, second, joints, p.dt)
    assert d1 is not None and d2 is not None
    assert d2 <= d1 + 0.010
    cb1 = out.coll_bias[int(round(first / p.dt)) - 1, list(joints)]
    cb2 = out.coll_bias[int(round(second / p.dt)) - 1, list(joints)]
    assert np.all(cb2 <= 1.5 * cb1), (cb1, cb2)


def _cycle_of(trace, t: float) -> int:
    starts = np.array([trace.moves[c * MOVES][0] for c in range(len(trace.moves) // MOVES)])
    return int(np.searchsorted(starts, t, side="right") - 1)


def test_a_false_alarm_repeating_every_cycle_after_set_stops_within_three_cycles():
    # A model change after Set: from cycle 12 on, a 1 A bump for 0.1 s at the same
    # point of every cycle on the joint that moves most (a dress pack snagging). It is
    # flagged in cycles 12, 13 and 14 and never after: the third episode at the same
    # point teaches and applies at once (on the code that learns every flag through
    # eq. 14's 300 s time constant it is flagged in every cycle to the end, 12 to 29).
    tr = cell_program(30)
    joint = int(np.argmax(np.ptp(tr.model_current, axis=0)))
    bumped = tr
    for c in range(12, 30):
        bumped = inject_collision(bumped, dwell_point(tr, c, move=2, after_s=0.12),
                                  joints=(joint,), rise_a_per_s=60.0, peak_a=1.0,
                                  duration_s=0.1)
    p = SensorParams()
    sensor = CSensor(p)
    out = sensor.run(bumped.measured_current, bumped.model_current, request_at_start(tr))
    assert sensor.set_time is not None and sensor.set_time < tr.moves[12 * MOVES][0]
    flagged = {_cycle_of(tr, k * p.dt) for k in np.flatnonzero(out.collision[:, joint])
               if k * p.dt > tr.moves[12 * MOVES][0]}
    assert flagged and max(flagged) <= 14, sorted(flagged)
    assert min(flagged) == 12


# -- learning ends -------------------------------------------------------------------------

def test_learning_ends_at_learning_max_s_when_the_estimate_keeps_growing():
    # A false alarm that grows by 30 % every cycle during learning keeps Coll_Ident
    # growing: Set never waited out its stability window on the code without the bound;
    # here learning ends at three learning times (30 s) and says so.
    tr = cell_program(12)
    grown = tr
    for c in range(12):
        grown = inject_collision(grown, dwell_point(tr, c, after_s=0.12), joints=(1,),
                                 rise_a_per_s=60.0, peak_a=0.4 * 1.3 ** c, duration_s=0.1)
    p = SensorParams()
    sensor = CSensor(p)
    sensor.run(grown.measured_current, grown.model_current, request_at_start(tr))
    rec = sensor.set_record
    assert rec["set_by"] == "learning_max_s", rec
    # Init on the first sample, learning from the second: 30 s of learning samples
    assert rec["set_time"] == pytest.approx(p.dt + p.learning_max_samples * p.dt, abs=2 * p.dt)
    assert "learning_max_s" in rec["set_reason"]


def test_learning_max_s_defaults_to_three_learning_times_and_never_below_one():
    assert SensorParams().learning_max_samples == 30_000
    p = SensorParams(learning_cycles=3, cycle_period_s=8.0)
    assert p.learning_max_samples == 72_000
    assert SensorParams(learning_max_s=2.0).learning_max_samples == 10_000


# -- move starts: a move faster than any before -----------------------------------------------

def _from_home(home_distance: float, seed: int = 1):
    # a cell switched on, standing 1 s for its first part, a 10 % model error; the first
    # move of the first cycle starts from home, home_distance x as far, in the same time
    return program_currents(n_joints=6, cycles=12, wait_s=(0.0, 1.5), friction_drift=0.1,
                            gain_error=0.1, lead_s=1.0, home_distance=home_distance,
                            seed=seed)


def test_a_first_move_from_home_does_not_alarm_and_a_collision_after_it_is_on_time():
    # The first move, 1.6 x further than the program's own, enters the impulse state on
    # its acceleration ramp; with the model error held from the dwell the residue of
    # the model's 10 % error crossed the threshold: 19 alarm samples on joint 5 from
    # 1.095 s on the code without the unsafe states' model ratio. Now none, anywhere
    # before the collision, and the collision at the end of the run is flagged after
    # 13 ms, as on the run whose first cycle is ordinary (13 ms).
    p = SensorParams()
    delays = []
    for home in (1.6, 1.0):
        tr = _from_home(home)
        onset = dwell_point(tr, 11, move=MOVES - 1)
        hit = inject_collision(tr, onset, joints=(1, 2), peak_a=2.5, duration_s=0.5)
        out = CSensor(p).run(hit.measured_current, hit.model_current, request_at_start(tr))
        k_c = int(round(onset / p.dt))
        if home != 1.0:
            first = slice(int(round(tr.moves[0][0] / p.dt)),
                          int(round((tr.moves[0][1] + 0.3) / p.dt)))
            assert not out.collision[first].any(), np.flatnonzero(out.collision[first])
            assert not out.collision[:k_c].any()
        delays.append(first_flag_delay(out, onset, (1, 2), p.dt))
    assert delays[0] is not None and delays[1] is not None
    assert delays[0] <= delays[1] + 0.010, delays


def test_a_collision_starting_within_a_move_is_still_flagged_in_the_unsafe_states():
    # 2.5 A at 100 A/s on the joint that moves most, at 10, 30 and 50 % of each move of
    # the last cycle: flagged within 100 ms at every point (measured 10-31 ms), most of
    # them in the impulse or reversing state.
    tr = _from_home(1.0)
    joint = int(np.argmax(np.ptp(tr.model_current, axis=0)))
    p = SensorParams()
    req = request_at_start(tr)
    states = []
    for m in range(MOVES):
        a, b = tr.moves[-MOVES + m]
        for frac in (0.1, 0.3, 0.5):
            onset = a + frac * (b - a)
            hit = inject_collision(tr, onset, joints=(joint,), rise_a_per_s=100.0,
                                   peak_a=2.5, duration_s=0.3)
            out = CSensor(p).run(hit.measured_current, hit.model_current, req)
            d = first_flag_delay(out, onset, (joint,), p.dt, within_s=0.1)
            assert d is not None, (m, frac)
            states.append(int(out.joint_state[int(round((onset + d) / p.dt)), joint]))
    assert sum(s != 0 for s in states) >= len(states) // 2, states


# -- intended contact: supervision_scale ------------------------------------------------

def _held_contact(scale_during: float, params: SensorParams | None = None):
    tr = cell_program(8)
    onset = dwell_point(tr, 6)
    hit = inject_collision(tr, onset, joints=(1,), rise_a_per_s=60.0, peak_a=2.0,
                           duration_s=0.4)
    scale = np.ones(tr.time.shape[0])
    k0 = int(round((onset - 0.05) / 0.001))
    k1 = int(round((onset + 0.6) / 0.001))
    scale[k0:k1] = scale_during
    p = params if params is not None else SensorParams()
    sensor = CSensor(p)
    out = sensor.run(hit.measured_current, hit.model_current, request_at_start(tr),
                     supervision_scale=scale)
    return tr, sensor, out, k0, k1


def test_a_held_contact_at_supervision_scale_0_raises_no_flag_and_teaches_nothing():
    tr, sensor, out, k0, k1 = _held_contact(0.0)
    assert sensor.set_time is not None and sensor.set_time < k0 * 0.001
    assert not out.collision[k0:k1].any()
    # coll_bias only goes on along eq. (14) towards the target it had (no new estimate)
    np.testing.assert_allclose(out.coll_bias[k1], out.coll_bias[k0 - 1], rtol=1e-3)
    # Coll_Ident unchanged: S_Ident - m_err is Coll_Ident
    ident = out.threshold_ident - out.model_error
    np.testing.assert_allclose(ident[k1], ident[k0 - 1], rtol=0, atol=1e-12)
    # no model-error lock from the contact: m_err after it as before it
    assert out.model_error[k1, 1] < out.model_error[k0 - 1, 1] + 0.1
    # and the same contact at scale 1 is flagged
    _, _, out1, _, _ = _held_contact(1.0)
    assert out1.collision[k0:k1, 1].any()


def test_supervision_scale_above_1_relaxes_the_test_by_its_factor():
    # the paper's test: a contact flagged at 1 (2 A, about 5 x the threshold) is not at 10
    # (the cycle envelope's margin is times the scale: tests/test_envelope.py)
    paper = SensorParams().paper()
    _, _, out10, k0, k1 = _held_contact(10.0, paper)
    assert not out10.collision[k0:k1].any()
    _, _, out1, _, _ = _held_contact(1.0, paper)
    assert out1.collision[k0:k1, 1].any()


# -- the Python reference and the C core on these paths -----------------------------------

def test_new_paths_back_to_back_python_and_c_equal_to_the_bit():
    # short learning, hits after Set (a recurring one), a muted stretch, a relaxed one,
    # a NaN scale (normal supervision), the start-up hold
    tr = program_currents(n_joints=6, cycles=9, wait_s=(0.0, 1.5), friction_drift=0.1,
                          gain_error=0.1, lead_s=1.0, home_distance=1.6, seed=5)
    p = SensorParams(learning_time_s=4.0)
    x = tr
    for c in range(3, 9):
        x = inject_collision(x, dwell_point(tr, c, move=2), joints=(2,), rise_a_per_s=20.0,
                             peak_a=0.8, duration_s=0.15)
    x = inject_collision(x, dwell_point(tr, 5), joints=(1, 3), peak_a=2.0, duration_s=0.4)
    T = tr.time.shape[0]
    scale = np.ones(T)
    scale[int(0.6 * T):int(0.65 * T)] = 0.0
    scale[int(0.7 * T):int(0.72 * T)] = 2.5
    scale[int(0.8 * T):int(0.8 * T) + 50] = np.nan
    req = request_at_start(tr)
    py = VirtualCollisionSensor(p).run(x.measured_current, x.model_current, req,
                                       supervision_scale=scale)
    c = CSensor(p).run(x.measured_current, x.model_current, req, supervision_scale=scale)
    for name in ("residue", "model_error", "coll_bias", "threshold", "threshold_ident"):
        assert np.array_equal(getattr(py, name), getattr(c, name)), name
    for name in ("collision", "joint_state", "adapt_state"):
        assert np.array_equal(getattr(py, name), getattr(c, name)), name
    assert py.collision.any() and (py.adapt_state == AdaptState.IDLE).any()
