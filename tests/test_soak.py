"""An hour of a work cell at 1 kHz: no false alarm, and the same
detection at minute 60 as at minute 2.

The trace is :func:`vcs_fmu.testing.synthetic.work_cell_currents`: six joints, random
waits for the part, six moves with dwells and reversals per cycle, 50 mA of
sensor noise, a model that is 4-15 % wrong and a friction that warms up. It
runs through the C core (:class:`vcs_fmu.ccore.CSensor`), which equals the
Python specification sample for sample (``test_back_to_back.py``), to keep the
hour at a few seconds.
"""

from __future__ import annotations

import numpy as np
import pytest

from vcs_fmu.params import SensorParams
from vcs_fmu.testing.synthetic import inject_collision, work_cell_currents

pytestmark = pytest.mark.slow

ccore = pytest.importorskip("vcs_fmu.ccore")


@pytest.fixture(scope="module")
def hour():
    return work_cell_currents(duration_s=3600.0, seed=7)


def params_for(trace, mode):
    """"basic" and "paper": the paper's sensors as published (the presets); "adaptive":
    the default sensor (the cycle envelope on)."""
    p = SensorParams(n_joints=6, learning_cycles=3, cycle_period_s=trace.cycle_period_s)
    return {"basic": p.basic(), "paper": p.paper(), "adaptive": p}[mode]


def request(trace, mode):
    req = np.zeros(len(trace.time), dtype=bool)
    if mode != "basic":
        req[5:] = True                      # adaptation requested at the start
    return req


def run(trace, mode):
    params = params_for(trace, mode)
    sensor = ccore.CSensor(params)
    return sensor, sensor.run(trace.measured_current, trace.model_current,
                              request(trace, mode))


def collision_at_minute(trace, minute):
    """A held collision (joints 2 and 3, 30 A/s up to 2 A) 0.4 s into the transfer
    move (the 4th) of the last cycle that starts 20 s before ``minute``."""
    c = int(np.searchsorted(trace.cycle_starts_s, 60.0 * minute - 20.0)) - 1
    onset = float(trace.move_starts_s[c, 3]) + 0.4
    return onset, inject_collision(trace, onset, joints=(1, 2), rise_a_per_s=30.0, peak_a=2.0)


@pytest.mark.parametrize("mode", ["basic", "paper", "adaptive"])
def test_an_hour_of_work_cell_has_no_false_alarm(hour, mode):
    sensor, out = run(hour, mode)
    assert not out.collision_any.any()
    tested = out.joint_state != 1
    ratio = np.where(tested, np.abs(out.residue) / out.threshold, 0.0)
    assert ratio.max() < 1.0
    if mode == "adaptive":
        assert sensor.envelope_mode == 3           # the cycle envelope armed to the end
    if mode != "basic":
        assert sensor.set_time is not None and sensor.set_time < 120.0
        applied = out.coll_bias[int(round(sensor.set_time / sensor.params.dt))]
        assert np.all(applied < 0.5)          # the learned sensitivity, far below Coll_bias0
    else:
        assert sensor.set_time is None and np.all(out.coll_bias == 1.0)


@pytest.mark.parametrize("mode", ["basic", "paper", "adaptive"])
def test_a_collision_at_minute_60_is_detected_as_the_same_at_minute_2(hour, mode):
    delays, axes = [], []
    for minute in (2, 60):
        onset, hit = collision_at_minute(hour, minute)
        _, out = run(hit, mode)
        k0 = int(round(onset / 0.001))
        assert not out.collision_any[:k0].any()
        flagged = np.flatnonzero(out.collision_any[k0:k0 + 500])
        assert flagged.size, f"minute {minute}: missed"
        delays.append(int(flagged[0]))
        axes.append(set(np.flatnonzero(out.collision[k0 + flagged[0]]).tolist()))  # first
    assert abs(delays[1] - delays[0]) <= 10, delays          # ms
    assert max(delays) <= 100
    # the same axes first (with two tests, one joint's flag may lead the other's by a sample)
    assert axes[0] <= axes[1] or axes[1] <= axes[0], axes
