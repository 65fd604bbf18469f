"""The cycle envelope (beyond the paper): what it catches, and when it keeps quiet.

The traces are a cyclic 6-joint program of our own (``vcs_fmu.testing.synthetic.program_currents``):
four joint moves per cycle with dwells, a random wait between cycles (the robot waits for
parts), a model with a gain error on inertia and gravity, a lagging current loop and 30 mA
rms sensor noise. The adaptation is requested at 0.5 s; the learning time is 15 s (three
cycles and more), and every other learning parameter is the default: the Set service then
waits for a reliable estimate (no Coll_Ident growth over a window that is, with
no ``cycle_period_s`` given, the learning time again), which comes about 37 s into these
traces; the envelope learns over the whole of it. The scans over many runs use the C
core, which the back-to-back tests hold equal to the Python reference
(``tests/test_back_to_back.py`` has envelope cases); one point of each scan is checked on
the Python reference too.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import CSensor, find_c_compiler
from vcs_fmu.envelope import ARMED, OFF, STANDBY, WAITING, StandbyReason
from vcs_fmu.sensor_state import MOVING
from vcs_fmu.testing.synthetic import inject_collision, program_currents

needs_cc = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")

REQUEST_S = 0.5
# The default learning parameters (the Set service waits for a reliable estimate)
PARAMS = SensorParams(cycle_envelope=True, learning_time_s=15.0)
PROGRAM = dict(n_joints=6, moves=4, move_s=(0.5, 1.2), dwell_s=0.3, noise_rms_a=0.03,
               gain_error=0.05, seed=1)


def run(sensor_cls, params, trace):
    req = trace.time >= REQUEST_S
    sensor = sensor_cls(params)
    return sensor, sensor.run(trace.measured_current, trace.model_current, req)


def held_collision(trace, onset_s, sign=1.0, peak_a=2.5, rise_s=0.08):
    """``peak_a`` (default 2.5 A, 2.5 Coll_bias0) reached in ``rise_s`` on joints 2 and 3,
    then held."""
    hit = inject_collision(trace, onset_s, joints=(1, 2), rise_a_per_s=peak_a / rise_s,
                           peak_a=peak_a)
    hit.measured_current[:] = trace.measured_current + sign * (hit.measured_current
                                                               - trace.measured_current)
    return hit


def first_alarm(trace, out, onset_s):
    after = np.flatnonzero(out.collision_any & (trace.time >= onset_s))
    before = np.flatnonzero(out.collision_any & (trace.time >= 1.0) & (trace.time < onset_s))
    delay = None if after.size == 0 else float(trace.time[after[0]] - onset_s)
    return delay, before.size


@pytest.fixture(scope="module")
def waits_trace():
    return program_currents(cycles=11, wait_s=(0.0, 1.0), **PROGRAM)


@needs_cc
@pytest.mark.parametrize(("peak_a", "rise_s", "within_s", "gain_s"), [
    (2.5, 0.08, 0.040, 0.005),      # a hard hit: the envelope is sooner by 5 ms or more
    (1.0, 0.30, 0.130, 0.050),      # a slow push: sooner by 50 ms or more
], ids=["hard hit", "slow push"])
def test_a_held_collision_that_starts_mid_move_is_flagged_with_the_envelope_sooner(
        waits_trace, peak_a, rise_s, within_s, gain_s):
    """Eight points of a cycle after learning, a collision that starts while the arm moves
    and then holds on two joints, pushing with and against the current (a hard hit: 2.5 x
    Coll_bias0 in 80 ms; a slow push: 1 x Coll_bias0 in 0.3 s): the envelope flags every
    one in time, raises nothing before, is never later than the paper's sensor alone, and
    is sooner somewhere by the gain (measured on these traces: up to 11 ms on the hard hit,
    up to 185 ms on the slow push). The paper's sensor, testing the unsafe states against
    the model error held from before the unsafe episode, catches them too, later: the
    envelope's gain is the time it does not wait for a non-moving state."""
    tr = waits_trace
    set_s = run(CSensor, PARAMS, tr)[0].set_time
    moves = [m for m in tr.moves if m[0] > set_s + 1.0][:4]
    onsets = [m[0] + f * (m[1] - m[0]) for m in moves for f in (0.1, 0.9)]
    gains = []
    for k, onset in enumerate(onsets):
        hit = held_collision(tr, onset, sign=1.0 if k % 3 else -1.0, peak_a=peak_a,
                             rise_s=rise_s)
        delay, early = first_alarm(hit, run(CSensor, PARAMS, hit)[1], onset)
        assert early == 0, onset
        assert delay is not None and delay <= within_s, (onset, delay)
        delay_paper, _ = first_alarm(hit, run(CSensor, PARAMS.replace(cycle_envelope=False),
                                               hit)[1], onset)
        paper = np.inf if delay_paper is None else delay_paper
        assert delay <= paper, (onset, delay, delay_paper)
        gains.append(paper - delay)
    assert max(gains) >= gain_s     # sooner somewhere in the cycle
    # the Python reference flags the first point as the C core does
    hit = held_collision(tr, onsets[0], sign=-1.0, peak_a=peak_a, rise_s=rise_s)
    out_c = run(CSensor, PARAMS, hit)[1]
    out_py = run(VirtualCollisionSensor, PARAMS, hit)[1]
    np.testing.assert_array_equal(out_py.envelope_collision, out_c.envelope_collision)
    assert out_py.envelope_collision.any()


@needs_cc
def test_a_light_held_collision_mid_move_is_flagged_with_the_envelope_and_missed_without(
        waits_trace):
    """A light collision (0.5 x Coll_bias0 in 0.1 s on two joints, then held) that starts
    while the arm moves: the envelope flags it at every one of eight points of the cycle;
    the paper's sensor alone misses some of them entirely (measured: 3 of 8): nothing
    tests the moving state, and at the next steady entry the held residue is taken into
    m_err (eq. 7) (docs/design/paper-readings.md, "What is kept as published")."""
    tr = waits_trace
    set_s = run(CSensor, PARAMS, tr)[0].set_time
    moves = [m for m in tr.moves if m[0] > set_s + 1.0][:4]
    onsets = [m[0] + f * (m[1] - m[0]) for m in moves for f in (0.1, 0.9)]
    missed = 0
    for k, onset in enumerate(onsets):
        hit = held_collision(tr, onset, sign=1.0 if k % 3 else -1.0, peak_a=0.5, rise_s=0.1)
        delay, early = first_alarm(hit, run(CSensor, PARAMS, hit)[1], onset)
        assert early == 0 and delay is not None and delay <= 0.08, (onset, delay)
        paper, _ = first_alarm(hit, run(CSensor, PARAMS.replace(cycle_envelope=False), hit)[1],
                               onset)
        missed += paper is None
    assert missed >= 2


@needs_cc
def test_cycles_with_random_waits_zero_included_raise_no_alarm():
    """30 cycles with waits of 0 to 2 s between them (a quarter of them no wait at all):
    the envelope tracks the program through every one (armed to the end, never standing
    down) and raises no alarm."""
    tr = program_currents(cycles=30, wait_s=(-0.6, 2.0), **PROGRAM)
    sensor, out = run(CSensor, PARAMS, tr)
    armed = tr.time > sensor.set_time
    assert sensor.envelope_mode == ARMED
    assert not out.envelope_standby.any()
    assert not out.envelope_collision.any()
    assert not out.collision_any[armed].any()


@needs_cc
def test_a_changed_program_makes_the_envelope_stand_down_without_alarm_until_relearned():
    """After 8 cycles the robot runs another program from the same home pose: the envelope
    stands down within its first move (``envelope_standby``), flags nothing, and stays down
    until the next adaptation request, after which it learns the new program and arms."""
    tr = program_currents(cycles=20, wait_s=(0.0, 1.0), changed_program_seed=11,
                          change_after_cycles=8, **PROGRAM)
    change_s = tr.moves[8 * 4][0]
    req = (tr.time >= REQUEST_S) & ~((tr.time > change_s + 5.0) & (tr.time < change_s + 5.1))
    sensor = CSensor(PARAMS)
    out = sensor.run(tr.measured_current, tr.model_current, req)
    down = np.flatnonzero(out.envelope_standby)
    assert down.size and change_s <= tr.time[down[0]] <= tr.moves[8 * 4][1]
    assert out.envelope_standby[(tr.time >= tr.time[down[0]]) & (tr.time < change_s + 5.1)].all()
    assert not out.envelope_collision.any()
    assert sensor.envelope_mode == ARMED and not out.envelope_standby[-1]   # relearned


def _hour(params, drift, seconds=3600.0, chunk_cycles=20):
    """C core over an hour of the program in pieces (friction warm-up on absolute time)."""
    sensor = CSensor(params)
    t0, piece, stats = 0.0, 0, dict(envelope=0, standby=0, after_set=0)
    while t0 < seconds:
        tr = program_currents(cycles=chunk_cycles, wait_s=(0.0, 1.0), friction_drift=drift,
                              drift_tau_s=1200.0, start_time_s=t0,
                              **{**PROGRAM, "seed": 100 + piece, "program_seed": PROGRAM["seed"]})
        out = sensor.run(tr.measured_current, tr.model_current, tr.time >= REQUEST_S)
        stats["envelope"] += int(out.envelope_collision.any(axis=1).sum())
        stats["standby"] += int(out.envelope_standby.sum())
        if sensor.set_time is not None:
            stats["after_set"] += int(out.collision_any[tr.time > sensor.set_time].sum())
        t0 = tr.time[-1] + 0.001
        piece += 1
    return sensor, stats


@needs_cc
@pytest.mark.slow
def test_an_hour_of_friction_warm_up_raises_no_alarm():
    """An hour of the program while the friction falls by 20 % (warm-up, time constant 20
    minutes; the model's gain error stays): the envelope stays armed and raises no alarm,
    because its band follows the drift (like eq. 14). Without that adaptation (a time
    constant of 10^9 s) the same hour alarms: the drift is larger than the margin."""
    sensor, stats = _hour(PARAMS, drift=-0.2)
    assert sensor.envelope_mode == ARMED
    assert stats == dict(envelope=0, standby=0, after_set=0)
    _, frozen = _hour(PARAMS.replace(envelope_tau_s=1e9), drift=-0.2)
    assert frozen["envelope"] > 0


@needs_cc
def test_the_envelope_never_learns_from_flagged_samples(waits_trace):
    """A 3 A collision held on joint 2 for ten cycles after learning is flagged all along,
    and the band as tested (learned band plus offset) is the same after it as before (to
    the few samples of its onset): neither the adaptation nor the offset takes it. The same
    ten cycles with an offset of half the margin (0.1 A), inside it and so not flagged, do
    move the band as tested: the adaptation is live.
    (alpha = 100 keeps the paper's test out of it: only the envelope's own flags gate here.)"""
    tr = program_currents(cycles=20, wait_s=(0.0, 1.0), **PROGRAM)
    req = tr.time >= REQUEST_S
    start = tr.moves[9 * 4][0] - 0.05               # a dwell, after the Set
    end = tr.moves[19 * 4][0] - 0.05
    k0, k1 = np.searchsorted(tr.time, [start, end])

    def band_change(offset_a):
        meas = tr.measured_current.copy()
        meas[k0:k1, 1] += offset_a
        # (recurrence_cycles: a deviation at the same point of every cycle is not taught)
        sensor = VirtualCollisionSensor(PARAMS.replace(alpha=100.0, recurrence_cycles=10**6))
        first = sensor.run(meas[:k0], tr.model_current[:k0], req[:k0])
        assert sensor._state.envelope.mode == ARMED and not first.collision_any.any()
        before = copy.deepcopy(sensor._state.envelope)
        out = sensor.run(meas[k0:k1], tr.model_current[k0:k1], req[k0:k1])
        env = sensor._state.envelope

        def applied(E, name):        # joint 2's band as tested: learned band plus offset
            return np.asarray(getattr(E, name)[:env.used * E.n]).reshape(-1, E.n)[:, 1] \
                + E.off[1]

        change = max(np.max(np.abs(applied(env, "hi") - applied(before, "hi"))),
                     np.max(np.abs(applied(env, "lo") - applied(before, "lo"))))
        return change, out

    change, out = band_change(3.0)
    moving = out.joint_state[20:, 1] == MOVING    # (a still joint is the paper's test's)
    assert out.envelope_collision[20:, 1][moving].mean() > 0.99      # flagged all along ...
    assert change < 0.01                                      # ... and never learned
    offset = 0.5 * PARAMS.envelope_margin
    change_small, out_small = band_change(offset)
    assert not out_small.collision_any.any()
    assert change_small > 0.3 * offset          # 1 - 0.95^10 = 40 % of it in ten visits


def test_the_envelope_leaves_the_papers_signals_unchanged(waits_trace):
    """On by default, off in the paper's preset; switched on, the paper's own outputs are
    those of the paper's sensor (it is additive), and on a collision-free trace
    ``collision`` is the same too."""
    assert SensorParams().cycle_envelope is True
    assert VirtualCollisionSensor(SensorParams())._state.envelope.mode == WAITING
    assert VirtualCollisionSensor(SensorParams().paper())._state.envelope.mode == OFF
    tr = waits_trace
    k = int(45.0 / 0.001)
    short = type(tr)(tr.time[:k], tr.measured_current[:k], tr.model_current[:k],
                     tr.cycle_period_s)
    sensor, on = run(VirtualCollisionSensor, PARAMS, short)
    _, off = run(VirtualCollisionSensor, PARAMS.replace(cycle_envelope=False), short)
    assert sensor._state.envelope.mode == ARMED
    for name in ("residue", "model_error", "coll_bias", "threshold", "threshold_ident",
                 "joint_state", "adapt_state", "collision"):
        np.testing.assert_array_equal(getattr(on, name), getattr(off, name), err_msg=name)
    assert not off.envelope_collision.any() and not off.envelope_standby.any()


def test_a_restored_state_continues_the_envelope_identically(waits_trace):
    """get_state / set_state carry the learned envelope: a sensor restored mid-run (armed)
    continues exactly as the one that ran through, and copies do not share its arrays."""
    onset = next(m[0] for m in waits_trace.moves if m[0] > 44.0) + 0.1
    tr = held_collision(waits_trace, onset)
    k, end = int(41.0 / 0.001), int(49.0 / 0.001)
    req = tr.time >= REQUEST_S
    a = VirtualCollisionSensor(PARAMS)
    a.run(tr.measured_current[:k], tr.model_current[:k], req[:k])
    snapshot = a.get_state()
    assert snapshot.envelope.mode == ARMED
    b = VirtualCollisionSensor(PARAMS)
    b.set_state(snapshot)
    ra = a.run(tr.measured_current[k:end], tr.model_current[k:end], req[k:end])
    assert ra.envelope_collision.any()
    assert snapshot.envelope.hi is not b._state.envelope.hi
    rb = b.run(tr.measured_current[k:end], tr.model_current[k:end], req[k:end])
    for name, value in ra.as_dict().items():
        np.testing.assert_array_equal(value, getattr(rb, name), err_msg=name)


def test_a_program_that_does_not_repeat_during_learning_stands_down():
    """Learning that sees no repetition (less than two cycles by the end of its 3 s, and
    no complete second one in the trace) cannot place the program: the envelope stands
    down at the first move start after the learning time (its own end of learning, not
    the Set's), stays down, and flags nothing."""
    tr = program_currents(cycles=2, wait_s=(0.0, 0.0), **PROGRAM)
    sensor, out = run(VirtualCollisionSensor, PARAMS.replace(learning_time_s=3.0), tr)
    assert sensor.envelope_mode == STANDBY
    assert sensor._state.envelope.why == StandbyReason.NOT_REPEATED
    end = REQUEST_S + 3.0
    move = next(m for m in tr.moves if m[0] > end)
    down = np.flatnonzero(out.envelope_standby)[0]
    assert move[0] <= tr.time[down] <= move[0] + 0.05
    assert out.envelope_standby[down:].all()
    assert not out.envelope_collision.any()


@needs_cc
@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_the_fmu_state_carries_the_learned_envelope(tmp_path_factory, fmi_version):
    """FMU state get/set includes the envelope: an instance that never learned, given the
    state of one that did, flags the same mid-move collision at the same samples
    (``envelope_collision``) and reports ``envelope_standby`` as it does."""
    from support.fmu_traces import built_fmu, program_trace

    from vcs_fmu.fmu_instance import FmuCoSimulation
    from vcs_fmu.signals import sensor_start_values

    trace = program_trace(collision_after_s=8.0)
    params = SensorParams(cycle_envelope=True, learning_time_s=4.5)
    save_k, end_k = 7900, 8700
    start = sensor_start_values(params)
    path = built_fmu(tmp_path_factory, fmi_version)

    def steps(fmu, k0, k1):
        out = []
        for k in range(k0, k1):
            fmu.set("measured_current", trace.measured_current[k])
            fmu.set("model_current", trace.model_current[k])
            fmu.set("adapt_request", bool(trace.adapt_request[k]))
            fmu.do_step(trace.dt)
            out.append(np.concatenate([fmu.get("envelope_collision"), fmu.get("collision"),
                                       fmu.get("envelope_standby")]))
        return np.array(out)

    with FmuCoSimulation(path, start_values=start) as fmu, \
            FmuCoSimulation(path, "other", start_values=start) as other:
        steps(fmu, 0, save_k)
        saved = fmu.get_state()
        a = steps(fmu, save_k, end_k)
        other.set_state(saved, time=save_k * trace.dt)
        b = steps(other, save_k, end_k)
    n = params.n_joints
    assert a[:, :n].any()                          # the envelope flags the collision ...
    assert not a[:, 2 * n].any()                   # ... armed, not standing down
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("system_name", ["VirtualCollisionSensorSystem",
                                         "CoreCollisionSensorSystem"])
def test_both_drake_systems_output_the_envelope_as_the_reference(system_name):
    """The Drake port: ``envelope_collision`` and ``envelope_standby`` ports (and their
    place in ``signals``) of both sensor systems follow the reference sample by sample,
    on a program with a held collision in mid-move and then a change of program."""
    pytest.importorskip("pydrake")
    if system_name == "CoreCollisionSensorSystem" and find_c_compiler() is None:
        pytest.skip("no C compiler")
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial
    from support.fmu_traces import program_trace

    import vcs_fmu.drake as drake_systems
    from vcs_fmu.signals import unpack_signals

    trace = program_trace(cycles=8, collision_after_s=6.0, changed_program_seed=7,
                          change_after_cycles=6)
    params = SensorParams(cycle_envelope=True, learning_time_s=4.5)
    T = trace.n_samples
    t = np.arange(T) * trace.dt
    builder = DiagramBuilder()
    sensor = builder.AddSystem(getattr(drake_systems, system_name)(params))
    for name, data in (("measured_current", trace.measured_current),
                       ("model_current", trace.model_current),
                       ("adapt_request", trace.adapt_request.astype(float)[:, None])):
        tt = np.append(t, t[-1] + trace.dt)
        dd = np.vstack([data, data[-1:]]).T
        src = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(tt, dd)))
        builder.Connect(src.get_output_port(), sensor.GetInputPort(name))
    logs = {name: LogVectorOutput(sensor.GetOutputPort(name), builder, trace.dt)
            for name in ("envelope_collision", "envelope_standby", "signals")}
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(t[-1])
    context = sim.get_context()
    ref = VirtualCollisionSensor(params).run(trace.measured_current, trace.model_current,
                                             trace.adapt_request)
    times = logs["signals"].FindLog(context).sample_times()
    k = np.round(times / trace.dt).astype(int)[1:] - 1       # the logger lags one update
    ecol = logs["envelope_collision"].FindLog(context).data().T[1:] > 0.5
    standby = logs["envelope_standby"].FindLog(context).data().T[1:, 0] > 0.5
    packed = unpack_signals(logs["signals"].FindLog(context).data().T[1:], params.n_joints)
    assert ref.envelope_collision.any() and ref.envelope_standby.any()
    np.testing.assert_array_equal(ecol, ref.envelope_collision[k])
    np.testing.assert_array_equal(standby, ref.envelope_standby[k])
    np.testing.assert_array_equal(packed["envelope_collision"] > 0.5, ref.envelope_collision[k])
    np.testing.assert_array_equal(packed["envelope_standby"] > 0.5, ref.envelope_standby[k])


def _learning_state(j):
    """What a joint has learned: the bias block (Coll_Ident, eq. 13; its adaptation, eq. 16),
    the unsteady estimator (eqs. 9-11) and the noise statistics (step 10)."""
    return (j.c_ident, j.c0, j.c_target, j.us_max, j.buf_n, j.buf_pos, j.sum_err, j.sum_dev,
            j.m_us, j.mu, j.var, j.var_ss, list(j.buf_err), list(j.buf_dev))


def test_a_sample_only_the_envelope_flags_teaches_none_of_the_papers_learning(waits_trace):
    """A held collision mid-move (2.5 A on joints 2 and 3), the Python reference sample by
    sample: on every sample the envelope flags on a joint, that joint's bias block
    (Coll_Ident, eq. 13 and 16), unsteady estimator (eqs. 9-11, which the moving state
    feeds before any test) and noise statistics are as they were before the sample. The
    same samples without the envelope do teach them (the known limit this removes), and
    the C core follows the reference on every output."""
    tr = waits_trace
    set_s = run(CSensor, PARAMS, tr)[0].set_time
    move = next(m for m in tr.moves if m[0] > set_s + 1.0)
    onset = move[0] + 0.1 * (move[1] - move[0])
    hit = held_collision(tr, onset)
    req = hit.time >= REQUEST_S
    k0 = int(np.searchsorted(hit.time, onset)) - 5
    k1 = k0 + 600

    def stepped(params):
        sensor = VirtualCollisionSensor(params)
        sensor.run(hit.measured_current[:k0], hit.model_current[:k0], req[:k0])
        kept = changed = 0
        for k in range(k0, k1):
            before = [_learning_state(j) for j in sensor._state.joints]
            out = sensor.step(hit.measured_current[k], hit.model_current[k], bool(req[k]))
            after = [_learning_state(j) for j in sensor._state.joints]
            for i in (1, 2):
                if params.cycle_envelope and out.envelope_collision[i]:
                    # err_us restarts at 0 when an unsteady interval begins (eq. 9):
                    # that is no learning
                    assert after[i][3] in (before[i][3], 0.0), (k, i)
                    assert after[i][:3] + after[i][4:] == before[i][:3] + before[i][4:], (k, i)
                    kept += 1
                elif not params.cycle_envelope and after[i] != before[i]:
                    changed += 1
        return kept, changed

    kept, _ = stepped(PARAMS)
    assert kept >= 200                      # flagged (and kept out) through the push
    _, changed = stepped(PARAMS.replace(cycle_envelope=False))
    assert changed >= 200                   # the paper's sensor learns from them
    out_py = run(VirtualCollisionSensor, PARAMS, hit)[1]
    out_c = run(CSensor, PARAMS, hit)[1]
    for name, value in out_py.as_dict().items():
        np.testing.assert_allclose(np.asarray(getattr(out_c, name), dtype=float),
                                   np.asarray(value, dtype=float), rtol=0, atol=1e-9,
                                   err_msg=name)


@needs_cc
def test_learning_longer_than_the_envelope_memory_still_arms_on_what_it_recorded(waits_trace):
    """With bins for only about 2.5 cycles, used up before the learning time (15 s) ends,
    the recording stops when they are full, the envelope counts the segments it no longer
    records, and at the first move start after the learning time it arms on the right
    segment: no alarm before a held mid-move collision, which it then flags; the Python
    reference does the same, sample for sample."""
    # learning_max_s beyond the wait, so that the Set waits for the reliability test
    params = PARAMS.replace(envelope_bins=900, learning_max_s=100.0)
    tr = waits_trace
    sensor, clean = run(CSensor, params, tr)
    assert sensor.envelope_mode == ARMED and sensor.set_time > 30.0
    assert not clean.envelope_collision.any() and not clean.envelope_standby.any()
    move = next(m for m in tr.moves if m[0] > sensor.set_time + 1.0)
    onset = move[0] + 0.5 * (move[1] - move[0])
    hit = held_collision(tr, onset)
    out = run(CSensor, params, hit)[1]
    after = hit.time >= onset
    assert not out.envelope_collision[~after].any()
    assert out.envelope_collision[after & (hit.time < onset + 0.04)].any()
    out_py = run(VirtualCollisionSensor, params, hit)[1]
    np.testing.assert_array_equal(out_py.envelope_collision, out.envelope_collision)
    np.testing.assert_array_equal(out_py.envelope_standby, out.envelope_standby)


def _two_segment_cycle(n_cycles, residue):
    """Drive the envelope itself (``envelope_test``, then ``envelope_learn``) through a
    cycle whose first segment ends in a bin of one sample: 10 samples of rise of I_DM,f
    (bin 0), 1 steady sample (bin 1, visited for that one sample), then the next segment
    falls back (10 samples) and dwells (120 samples). ``residue(cycle, k)`` gives R; a
    learning phase of 4 cycles comes first (R 0), then ``n_cycles`` armed. Returns the
    state, the flags per armed cycle and the band of the two bins of the first segment
    after every armed cycle."""
    from types import SimpleNamespace

    from vcs_fmu.envelope import EnvelopeState, envelope_learn, envelope_test

    def envelope_step(E, p, joints, adapt_state, res, col, fault):
        """One sample of the envelope; ``adapt_state`` that of the sensitivity FSM."""
        ym = [j.ym for j in joints]
        flags, _ = envelope_test(E, p, ym, res, fault, adapt_state == 1)
        envelope_learn(E, p, ym, res, [c or f for c, f in zip(col, flags, strict=True)],
                       fault)
        return flags

    # learning: the 4 cycles (564 samples) cover the learning time (500 samples)
    p = SensorParams(n_joints=1, cycle_envelope=True, steady_accel_limit=1e9,
                     learning_time_s=0.5)
    ym = np.concatenate([0.02 * np.arange(1, 11), [0.2], 0.2 - 0.02 * np.arange(1, 11),
                         np.zeros(120)])
    E = EnvelopeState.empty(1, 64, True)
    joint = SimpleNamespace(ym=0.0)
    for _ in range(130):                                        # steady before the program
        envelope_step(E, p, [joint], 0, [0.0], [False], [False])
    flags, bands = [], []
    for c in range(-4, n_cycles):
        learning = c < 0
        hit = False
        for k, y in enumerate(ym):
            joint.ym = float(y)
            state = (1 if c == -4 and k == 0 else 2) if learning else 3
            r = 0.0 if learning else residue(c, k)
            hit = envelope_step(E, p, [joint], state, [r], [False], [False])[0] or hit
        if not learning:
            assert E.mode == ARMED and E.n_seg == 2
            seg = [m for m in range(2) if E.seg_nb[m] == 2]       # the rise: 2 bins
            assert len(seg) == 1
            first = E.seg_first[seg[0]]
            flags.append(hit)
            bands.append([(E.lo[first + b], E.hi[first + b]) for b in (0, 1)])
    return E, np.array(flags), np.array(bands)


def test_the_band_follows_drift_as_fast_in_a_bin_visited_for_one_sample():
    """The band adapts once per visit of a bin, by bin_s / tau of the gap to the range R
    took over the visit: a bin visited for a single sample per cycle (here the steady
    sample that ends a segment, in the hour soak of the evaluation the one at 4.49 s into
    the cycle) follows a drift as closely as a bin visited for ten. R drifts up by 5 mA
    per cycle for 300 cycles: no flag, and both bins lag the drift by about 5 mA / 0.05 =
    0.1 A. (Adapted per sample above the band instead, the one-sample bin would close
    0.5 % of the gap per cycle: measured, it lagged 1.5 A and, margin 0.2, was flagged
    from cycle 44 on, in 256 of the 300 cycles, and once flagged a bin learns nothing.)
    The drift is that of the moving part (friction); the dwell stays at 0, so the offset
    the dwells track stays 0."""
    drift = 0.005
    _, flags, bands = _two_segment_cycle(300, lambda c, k: drift * (c + 1) if k < 11 else 0.0)
    assert not flags.any()
    lag = drift * 300 - bands[-1, :, 1]                   # R minus hi, per bin
    assert np.all(np.abs(lag - drift * 20) < 0.03), lag
    assert abs(lag[1] - lag[0]) < 0.01


def test_a_visit_with_a_flagged_sample_teaches_the_band_nothing():
    """One sample 1 A above the band in bin 0 of the first segment, in an armed cycle
    where the other nine samples of the visit sit 0.1 A above it (inside the margin): the
    sample is flagged and bin 0 does not move, not even towards the nine unflagged
    samples; the cycle after, the same nine samples alone do move it."""
    def residue(c, k):
        if c >= 1 and k < 10:
            return 1.0 if (c == 1 and k == 5) else 0.1
        return 0.0

    _, flags, bands = _two_segment_cycle(3, residue)
    assert flags.tolist() == [False, True, False]
    hi0 = bands[:, 0, 1]
    assert hi0[1] == hi0[0] == 0.0                           # the visit with the flag
    assert hi0[2] == pytest.approx(0.05 * 0.1)               # an unflagged visit
