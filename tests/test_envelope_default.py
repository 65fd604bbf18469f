"""The default sensor (the cycle envelope on) in cells that repeat and in cells that vary.

Defaults only (``SensorParams(n_joints=6, dt=0.001)``), the adaptation requested at 0.5 s,
the C core (``tests/test_back_to_back.py`` holds it equal to the Python reference). The
programs are our own: exactly repeating out-and-back moves of several shapes, and the
synthetic cell of :func:`vcs_fmu.synthetic.program_currents`.
"""

from __future__ import annotations

import numpy as np
import pytest

from vcs_fmu import SensorParams
from vcs_fmu.ccore import CSensor, find_c_compiler
from vcs_fmu.envelope import ARMED
from vcs_fmu.testing.synthetic import (
    JointMotion,
    OneLinkJoints,
    RealRobot,
    SyntheticProgram,
    add_offset,
    inject_collision,
    program_currents,
)

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")

PARAMS = SensorParams(n_joints=6, dt=0.001)
REQUEST_S = 0.5
CELL = dict(n_joints=6, moves=4, move_s=(0.5, 1.2), dwell_s=0.3, noise_rms_a=0.03,
            gain_error=0.05, seed=3)


def run(meas, model, time, params=PARAMS, acknowledge=None):
    sensor = CSensor(params)
    return sensor, sensor.run(meas, model, time >= REQUEST_S, acknowledge=acknowledge)


def _trapezoid(u, move_s, ramp_s):
    """Velocity of a trapezoidal move of unit length, at times ``u`` from its start."""
    a = 1.0 / (ramp_s * (move_s - ramp_s))
    v = np.where(u < ramp_s, a * u, np.where(u < move_s - ramp_s, a * ramp_s, a * (move_s - u)))
    return np.where((u < 0) | (u > move_s), 0.0, v)


def out_and_back(smooth_s, dwell_s, move_s=1.2, ramp_s=0.3, cycles=10, phase=0.37, n=6,
                 seed=0):
    """Every joint out and back once per cycle (trapezoidal moves, smoothed over
    ``smooth_s`` or not, each followed by a dwell of ``dwell_s``), sampled at ``phase``
    of a sample, the model current repeating exactly from cycle to cycle, no waits.
    Returns time, measured and model currents and the cycle period."""
    rng = np.random.default_rng(seed)
    dt = 0.001
    period = 2 * (move_s + dwell_s)
    nc = int(round(period / dt))
    tc = (np.arange(nc) + phase) * dt
    shifts = np.linspace(-smooth_s / 2, smooth_s / 2, 31) if smooth_s > 0 else [0.0]

    def vel(u):
        return np.mean([_trapezoid(u + s, move_s, ramp_s) for s in shifts], axis=0)

    d = rng.uniform(0.5, 1.5, n)
    qd1 = np.outer(vel(tc) - vel(tc - move_s - dwell_s), d)
    q1 = rng.uniform(-1.0, 0.0, n) + np.cumsum(qd1, axis=0) * dt
    qdd1 = np.gradient(np.concatenate([qd1[-1:], qd1, qd1[:1]]), dt, axis=0)[1:-1]
    T = cycles * nc
    motion = JointMotion(dt, np.arange(T) * dt, np.tile(q1, (cycles, 1)),
                         np.tile(qd1, (cycles, 1)), np.tile(qdd1, (cycles, 1)))
    joints = OneLinkJoints(inertia=rng.uniform(0.2, 1.0, n), viscous=rng.uniform(0.5, 2.0, n),
                           coulomb=rng.uniform(0.1, 0.5, n), gravity=rng.uniform(0.0, 6.0, n))
    program = SyntheticProgram(motion, joints, RealRobot(1.05, 1.05, offset_a=0.05),
                               noise_rms_a=0.03)
    return motion.time, program.measured_current(rng), program.model_current(), period


def held(meas, time, onset, peak_a, rise_s, joints=(1, 2)):
    out = meas.copy()
    bump = np.minimum(np.clip(time - onset, 0.0, None) * peak_a / rise_s, peak_a)
    for j in joints:
        out[:, j] += bump
    return out


@pytest.mark.parametrize("dwell_s", [0.8, 0.2])
@pytest.mark.parametrize("smooth_s", [0.0, 0.06], ids=["unsmoothed", "smoothed 60 ms"])
def test_an_exactly_repeating_program_stays_armed_and_catches_light_collisions(smooth_s,
                                                                              dwell_s):
    """Out and back with dwells of 0.8 s or 0.2 s, the moves smoothed or not, sampled at a
    fraction of a sample: the envelope arms after learning and stays armed to the end,
    flags nothing, and a light held collision (0.5 A, half of Coll_bias0, in 0.1 s) that
    starts mid-move is flagged within 100 ms at every point tried."""
    time, meas, model, period = out_and_back(smooth_s, dwell_s)
    sensor, clean = run(meas, model, time)
    assert sensor.envelope_mode == ARMED
    armed = np.flatnonzero(clean.envelope_armed)
    assert armed.size and clean.envelope_armed[armed[0]:].all()     # never stood down
    assert not clean.collision_any[time > 1.0].any()
    start = period * 8
    for f in (0.15, 0.35, 0.5, 0.65):          # within the out move (1.2 s) of cycle 9
        onset = start + f * 1.2
        k0 = int(np.searchsorted(time, onset))
        _, out = run(held(meas, time, onset, 0.5, 0.1), model, time)
        after = np.flatnonzero(out.collision_any[k0:])
        assert after.size and after[0] <= 100, (onset, after[:1])
        assert not out.collision_any[:k0][time[:k0] > 1.0].any()


def test_an_offset_that_appears_while_the_arm_is_still_raises_no_envelope_flag():
    """+0.3 A on two joints that appears in a dwell, 0.1 s after a move ended (a part
    dropped, a missed pick, a dress pack): the envelope takes it into its offset before the
    next move starts, flags nothing and stays armed, testing the moves that follow."""
    base = program_currents(cycles=30, wait_s=(0.0, 1.0), **CELL)
    onset = base.moves[15 * 4][1] + 0.1
    tr = add_offset(base, onset, joints=(1, 2), offset_a=0.3)
    sensor, out = run(tr.measured_current, tr.model_current, tr.time)
    k0 = int(np.searchsorted(tr.time, onset))
    assert sensor.envelope_mode == ARMED and out.envelope_armed[k0:].all()
    assert not out.envelope_collision[k0:].any()
    next_move = int(np.searchsorted(tr.time, tr.moves[15 * 4 + 1][0]))
    assert out.envelope_tested[next_move:next_move + 500, 1:3].any(axis=0).all()


def _bumped(cycles, from_cycle):
    """A 1 A bump of 0.1 s on joint 2 in the middle of the second move of every cycle from
    ``from_cycle`` on: a false alarm at the same point of the program."""
    tr = program_currents(cycles=cycles, wait_s=(0.0, 1.0), **CELL)
    bumped = tr
    for c in range(from_cycle, cycles):
        start, end = tr.moves[c * 4 + 1]
        hit = inject_collision(bumped, 0.5 * (start + end), joints=(1,), rise_a_per_s=20.0,
                               peak_a=1.0, duration_s=0.05)
        bumped = type(tr)(**{**tr.__dict__, "measured_current": hit.measured_current})
    return tr, bumped


def _flagged_cycles(tr, out, joint=1):
    starts = np.array([tr.moves[c * 4][0] for c in range(len(tr.moves) // 4)])
    k = np.flatnonzero(out.collision[:, joint] & (tr.time > 1.0))
    return sorted({int(np.searchsorted(starts, tr.time[i], side="right") - 1) for i in k})


def test_a_false_alarm_that_recurs_at_the_same_point_is_flagged_in_three_cycles_at_most():
    """The bump from cycle 12 of 24, mid-move (where only the envelope tests): flagged in
    cycles 12 to 14, then taught to the band (``recurrence_cycles`` 3)."""
    tr, bumped = _bumped(24, 12)
    sensor, out = run(bumped.measured_current, bumped.model_current, tr.time)
    assert sensor.envelope_mode == ARMED
    cycles = _flagged_cycles(tr, out)
    assert cycles and min(cycles) == 12 and max(cycles) <= 14, cycles


def test_an_acknowledged_false_alarm_is_not_flagged_again():
    """The same bump, acknowledged after its first flag: never flagged again; without the
    acknowledge it is flagged in the next cycle too."""
    tr, bumped = _bumped(20, 12)
    _, plain = run(bumped.measured_current, bumped.model_current, tr.time)
    first = int(np.flatnonzero(plain.collision[:, 1] & (tr.time > 1.0))[0])
    ack = np.zeros(tr.time.shape, dtype=bool)
    ack[first + 500:first + 600] = True           # the operator, 0.5 s after the stop
    _, out = run(bumped.measured_current, bumped.model_current, tr.time, acknowledge=ack)
    assert _flagged_cycles(tr, out) == [12]
    assert 13 in _flagged_cycles(tr, plain)


def test_the_paper_preset_is_one_key_away(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('[sensor]\npreset = "paper"\nalpha = 1.2\n')
    p = SensorParams.from_toml(path)
    assert p == SensorParams().paper().replace(alpha=1.2)
    assert not p.cycle_envelope and p.startup_hold_s == 0.0 and p.recurrence_cycles == 1
    assert p.steady_rebase_s == 0.0 and p.unsafe_model_ratio == 0.0
    assert SensorParams.from_dict({"preset": "basic"}) == SensorParams().basic()
    with pytest.raises(ValueError, match="preset: unknown sensor preset 'papr'"):
        SensorParams.from_dict({"preset": "papr"})
