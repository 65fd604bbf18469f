"""The cycle envelope through the ordinary changes of a cell, with default parameters.

Programs of our own (``vcs_fmu.testing.synthetic.program_currents``: four joint moves per cycle with
dwells, a model with a gain error, a lagging current loop, 30 mA rms noise), run by the C
core (``tests/test_back_to_back.py`` holds it equal to the Python reference), the
adaptation requested at 0.5 s, ``cycle_envelope=True`` and every other parameter the
default. The collisions rise on joints 2 and 3 and then hold, starting while the arm moves.
"""

from __future__ import annotations

import numpy as np
import pytest

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import CSensor, find_c_compiler
from vcs_fmu.envelope import ARMED
from vcs_fmu.testing.synthetic import add_offset, inject_collision, program_currents

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")

REQUEST_S = 0.5
PARAMS = SensorParams(cycle_envelope=True)
PROGRAM = dict(n_joints=6, moves=4, move_s=(0.5, 1.2), dwell_s=0.3, noise_rms_a=0.03,
               gain_error=0.05, seed=1)


def run(trace, params=PARAMS, request_s=REQUEST_S, sensor_cls=CSensor):
    sensor = sensor_cls(params)
    return sensor, sensor.run(trace.measured_current, trace.model_current,
                              trace.time >= request_s)


def held(trace, onset_s, peak_a, rise_s, sign=1.0):
    """``peak_a`` reached in ``rise_s`` on joints 2 and 3 from ``onset_s``, then held."""
    hit = inject_collision(trace, onset_s, joints=(1, 2), rise_a_per_s=peak_a / rise_s,
                           peak_a=peak_a)
    hit.measured_current[:] = trace.measured_current + sign * (hit.measured_current
                                                               - trace.measured_current)
    return hit


def delays_in_last_cycle(trace, clean, peak_a, rise_s, fractions, request_s=REQUEST_S,
                         cycle_moves=4):
    """Held collisions starting at ``fractions`` of every move of the last complete cycle:
    per onset, whether the envelope was armed there, the delay of the first flag (s, None:
    missed), whether the envelope's test flagged it, and the flags before the onset that
    the clean run does not have. (A collision that is still rising when the program goes
    still may be flagged by the paper's test first: the envelope leaves a still program's
    joints to it once they leave the moving state.)"""
    found = []
    for m, (start, end) in enumerate(trace.moves[-2 * cycle_moves:-cycle_moves]):
        for f in fractions:
            onset = start + f * (end - start)
            k0 = int(np.searchsorted(trace.time, onset))
            _, out = run(held(trace, onset, peak_a, rise_s, 1.0 if m % 2 else -1.0),
                         request_s=request_s)
            after = np.flatnonzero(out.collision_any[k0:])
            delay = None if after.size == 0 else float(trace.time[k0 + after[0]] - onset)
            by_envelope = bool(out.envelope_collision[k0:k0 + 100].any())
            early = int(out.collision_any[:k0].sum() - clean.collision_any[:k0].sum())
            found.append((onset, not clean.envelope_standby[k0], delay, by_envelope, early))
    return found


@pytest.mark.parametrize("wait_s", [(0.0, 0.0), (-0.5, 1.5)], ids=["no waits", "random waits"])
def test_a_program_that_repeats_exactly_is_folded_and_a_light_collision_is_caught_anywhere(
        wait_s):
    """40 cycles of a program on the controller's clock (``continuous_time``: every cycle is
    sampled at another phase of it, as a sensor whose clock is not the controller's sees
    it), without waits and with random waits: the envelope arms after learning and stays
    armed, flags nothing, and a light held collision (0.5 A, half of Coll_bias0, in 0.1 s)
    starting at 20 points of the last cycle, moving, is flagged by the envelope within
    100 ms at every one (measured: 26 to 60 ms). Before, the fold found no period (the
    occurrences of a segment differed by a bin and by more than the ampere tolerance where
    I_DM is steep): it stood down at the Set for good and missed them."""
    tr = program_currents(cycles=40, wait_s=wait_s, continuous_time=True, **PROGRAM)
    sensor, clean = run(tr)
    assert sensor.envelope_mode == ARMED
    armed_from = np.flatnonzero(~clean.envelope_standby & (tr.time > 30.0))[0]
    assert not clean.envelope_standby[armed_from:].any()
    assert not clean.envelope_collision.any()
    for onset, armed, delay, _by_envelope, early in delays_in_last_cycle(
            tr, clean, 0.5, 0.1, (0.1, 0.3, 0.5, 0.7, 0.9)):
        assert armed and early == 0, onset
        assert delay is not None and delay <= 0.1, (onset, delay)


@pytest.mark.parametrize("joints", [(1,), tuple(range(6))], ids=["one joint", "all joints"])
@pytest.mark.parametrize("offset_a", [0.1, 0.3, 0.5])
def test_an_offset_shared_by_the_whole_program_gives_at_most_a_short_burst(joints, offset_a):
    """A constant offset appears in the measured current mid-move in cycle 20 of 40 (a dress
    pack changed, which the model does not know), on one joint or on all: the envelope
    flags at most a burst of 0.25 s after it (measured: none at 0.1 A, 108 to 117 ms at 0.3
    and 0.5 A: the rest of the move, until the next dwell's offset step), then tracks the
    new offset, stays armed, and flags a held collision (2.5 A in 80 ms) starting mid-move
    in the last cycle within 60 ms. Before, an offset above the margin (0.2 A) was flagged
    on every sample to the end of the run: the band learned only from unflagged visits."""
    base = program_currents(cycles=40, wait_s=(0.0, 1.0), **PROGRAM)
    onset = base.moves[19 * 4][0] + 0.3
    tr = add_offset(base, onset, joints=joints, offset_a=offset_a)
    sensor, clean = run(tr)
    assert sensor.envelope_mode == ARMED
    flagged = np.flatnonzero(clean.envelope_collision.any(axis=1))
    assert flagged.size == 0 or (tr.time[flagged[0]] >= onset
                                 and tr.time[flagged[-1]] - onset <= 0.25), \
        tr.time[flagged[[0, -1]]]
    for onset_hit, armed, delay, by_envelope, early in delays_in_last_cycle(
            tr, clean, 2.5, 0.08, (0.5,)):
        assert armed and early == 0, onset_hit
        assert delay is not None and delay <= 0.06 and by_envelope, (onset_hit, delay)


@pytest.mark.parametrize("case", ["first cycle from home", "two variants", "speed override"])
def test_a_changed_start_alternating_variants_and_an_override_raise_no_envelope_alarm(case):
    """A first cycle that starts from a home pose 1.6 x as far (the request at power-on, so
    the learning sees it), two program variants that alternate cycle by cycle, and the
    speed override turned down to 50 % after cycle 12: the envelope raises no alarm; it
    leaves the first cycle out of the fold, learns the two variants as one period of two
    cycles, and after the override stands down and re-learns on its own (no adaptation
    request) once the slower program repeats. It is armed at the end, and a held collision
    (2.5 A in 80 ms) starting mid-move in the last cycle is flagged within 60 ms. Before,
    the first two stood down at the Set and the override for good."""
    kw = {"first cycle from home": dict(cycles=20, home_distance=1.6),
          "two variants": dict(cycles=24, changed_program_seed=11, alternate=True),
          "speed override": dict(cycles=30, override=0.5, override_after_cycles=12)}[case]
    request_s = 0.0 if case == "first cycle from home" else REQUEST_S
    tr = program_currents(wait_s=(0.0, 1.0), **kw, **PROGRAM)
    sensor, clean = run(tr, request_s=request_s)
    assert not clean.envelope_collision.any()
    assert sensor.envelope_mode == ARMED and not clean.envelope_standby[-1]
    if case == "two variants":
        assert sensor.envelope_mode == ARMED
    if case == "speed override":
        change_s = tr.moves[12 * 4][0]
        down = np.flatnonzero(clean.envelope_standby & (tr.time >= change_s))
        assert down.size and tr.time[down[0]] <= tr.moves[12 * 4][1]    # within its move
    moves = 8 if case == "two variants" else 4
    for onset, armed, delay, _by_envelope, early in delays_in_last_cycle(
            tr, clean, 2.5, 0.08, (0.5,), request_s=request_s, cycle_moves=moves):
        assert armed and early == 0, onset
        assert delay is not None and delay <= 0.06, (onset, delay)


def test_the_envelope_ends_its_own_learning_with_default_parameters_on_a_long_cycle():
    """A cycle of about 9 s (four moves of 1.5 to 2.5 s): with the default learning time
    (10 s) the recording holds one cycle and a part at its end; the envelope stands down
    for the rest of the second cycle only and arms at the first full repetition (the move
    start that closes the second recorded cycle), whatever the Set service does. It then
    flags a light collision mid-move in the last cycle. Before, it folded at the Set and,
    with fewer than two repetitions, stood down for good."""
    tr = program_currents(cycles=8, wait_s=(0.0, 0.0), **{**PROGRAM, "move_s": (1.5, 2.5)})
    assert tr.cycle_period_s > 8.0
    sensor = CSensor(PARAMS)
    req = tr.time >= REQUEST_S
    armed_at = None
    chunk = 100
    for k in range(0, tr.time.size, chunk):
        sensor.run(tr.measured_current[k:k + chunk], tr.model_current[k:k + chunk],
                   req[k:k + chunk])
        if armed_at is None and sensor.envelope_mode == ARMED:
            armed_at = tr.time[min(k + chunk, tr.time.size) - 1]
    # the recording starts at the first move start after the request; it holds two full
    # cycles at the move start eight moves later
    j0 = next(j for j, m in enumerate(tr.moves) if m[0] > REQUEST_S)
    repeated = tr.moves[j0 + 2 * 4][0]
    assert repeated > REQUEST_S + 10.0              # after the learning time
    assert armed_at is not None
    # (a move may hold a quiet instant, so a cycle may have more segments than moves: the
    # repetition may close a little earlier than at a move's start)
    assert REQUEST_S + 10.0 + tr.cycle_period_s <= armed_at <= repeated + 0.15, armed_at
    _, clean = run(tr)
    for onset, armed, delay, _by_envelope, early in delays_in_last_cycle(
            tr, clean, 0.5, 0.1, (0.5,)):
        assert armed and early == 0 and delay is not None and delay <= 0.1, \
            onset


def test_a_contact_while_supervision_is_muted_raises_no_envelope_flag_and_teaches_nothing():
    """A held contact (1.5 A in 0.1 s, mid-move) in the armed
    envelope: with ``supervision_scale`` 0 for the whole contact (an intended contact: a
    gripper closing, a press) the envelope flags nothing and neither its band nor its
    offset moves; with the scale at 1 the same contact is flagged; at 3 (less sensitive:
    three times the margin) a contact of 0.4 A, flagged at 1, is not."""
    tr = program_currents(cycles=5, wait_s=(0.0, 0.0), **PROGRAM)
    params = PARAMS.replace(learning_time_s=8.0)    # three cycles of 4.6 s in 5 (speed)
    move = tr.moves[4 * 4 + 1]
    onset = move[0] + 0.3 * (move[1] - move[0])
    k0 = int(np.searchsorted(tr.time, onset)) - 30
    req = tr.time >= REQUEST_S

    def contact(peak_a, scale):
        hit = held(tr, onset, peak_a, 0.1)
        sensor = VirtualCollisionSensor(params)
        sensor.run(hit.measured_current[:k0], hit.model_current[:k0], req[:k0])
        assert sensor.envelope_mode == ARMED
        # the visit in progress at the change of scale ends on a later sample (and may
        # then learn from its samples before the change): the contact starts 30 ms on
        sensor.run(hit.measured_current[k0:k0 + 25], hit.model_current[k0:k0 + 25],
                   req[k0:k0 + 25], supervision_scale=np.full(25, scale))
        E0 = sensor._state.envelope.copy()
        rest = len(hit.time) - (k0 + 25)
        out = sensor.run(hit.measured_current[k0 + 25:], hit.model_current[k0 + 25:],
                         req[k0 + 25:], supervision_scale=np.full(rest, scale))
        E = sensor._state.envelope
        moved = (list(E.hi) != list(E0.hi) or list(E.lo) != list(E0.lo) or E.off != E0.off)
        return out.envelope_collision.any(), moved, E.mode

    flagged, moved, mode = contact(1.5, 0.0)
    assert not flagged and not moved and mode == ARMED
    assert contact(1.5, 1.0)[0]
    assert contact(0.4, 1.0)[0] and not contact(0.4, 3.0)[0]


def test_replay_reports_when_the_envelope_stood_down_and_re_armed(tmp_path, capsys):
    """``vcs replay`` of a log whose program changes after 8 cycles, in blocks: the trace
    has ``envelope_standby`` and ``envelope_collision``, ``result.json`` an ``envelope``
    record (stood down within the changed program's first move, because the model currents
    left the learned program, re-armed later with no request, no flag), and the summary
    says so."""
    from vcs_fmu.replay import replay
    from vcs_fmu.tracefile import write_signals_csv

    tr = program_currents(cycles=20, wait_s=(0.0, 1.0), changed_program_seed=11,
                          change_after_cycles=8, **PROGRAM)
    log = tmp_path / "cell.csv"
    write_signals_csv(log, tr.time, {"measured_current": tr.measured_current,
                                     "model_current": tr.model_current,
                                     "adapt_request": (tr.time >= REQUEST_S).astype(float)})
    out = tmp_path / "out"
    result = replay(log, PARAMS, out, plots=False, trace="csv", block_rows=7000)
    env = result["envelope"]
    change = tr.moves[8 * 4]
    downs = [d for d in env["stood_down"] if d["time"] >= change[0]]
    assert downs and downs[0]["time"] <= change[1]
    assert downs[0]["reason"] == "the model currents left the learned program"
    assert env["rearmed_times"] and env["rearmed_times"][-1] > downs[0]["time"]
    assert not env["standby_at_end"] and env["flagged_samples"] == 0
    header = (out / "trace.csv").open().readline().strip().split(",")
    assert "envelope_standby" in header and "envelope_collision_1" in header
    from vcs_fmu.results import envelope_lines

    text = "\n".join(envelope_lines(result))
    assert "armed at the end" in text and "left the learned program" in text
