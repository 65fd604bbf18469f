"""A joint the program never moves: eq. (7) averages its residue over the whole run, so a
step that stays (a dress pack or a tool changed, which the internal model does not know)
is flagged for a second at most (``steady_rebase_s``), never for the rest of the run, while
a collision on that joint is still flagged at once. Python reference and C core alike."""

from __future__ import annotations

import numpy as np
import pytest

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import CSensor
from vcs_fmu.testing.synthetic import add_offset, inject_collision, program_currents

PROGRAM = dict(n_joints=6, moves=4, move_s=(0.5, 1.2), dwell_s=0.3, noise_rms_a=0.03,
               gain_error=0.05, seed=1)
STILL = 3           # the joint this program keeps still (its I_DM never leaves steady)


def _program():
    tr = program_currents(cycles=30, wait_s=(0.0, 1.0), **PROGRAM)
    assert np.ptp(tr.model_current[:, STILL]) < 0.05 * np.ptp(tr.model_current[:, 0])
    return tr


def _flagged_s(out, joint):
    return float(out.collision[:, joint].sum()) * 1e-3


@pytest.mark.parametrize(("sensor_cls", "offset_a"), [(CSensor, 0.3), (CSensor, 0.5),
                                                    (VirtualCollisionSensor, 0.3)],
                         ids=["c-0.3", "c-0.5", "python-0.3"])
def test_an_offset_on_a_still_joint_is_flagged_for_a_second_at_most(sensor_cls, offset_a):
    base = _program()
    onset = base.moves[15 * 4][0] + 0.3
    tr = add_offset(base, onset, joints=tuple(range(6)), offset_a=offset_a)
    out = sensor_cls(SensorParams()).run(tr.measured_current, tr.model_current,
                                         tr.time >= 0.5)
    flags = np.flatnonzero(out.collision[:, STILL])
    assert flags.size and tr.time[flags[0]] >= onset
    assert tr.time[flags[-1]] - onset <= 1.2          # one steady_rebase_s and the settling
    # without the rebase (a window longer than the run): flagged to the end
    long = sensor_cls(SensorParams(steady_rebase_s=1e4)).run(
        tr.measured_current, tr.model_current, tr.time >= 0.5)
    assert _flagged_s(long, STILL) > 0.5 * (tr.time[-1] - onset)


def test_a_collision_on_the_still_joint_is_still_flagged_at_once():
    tr = _program()
    onset = tr.moves[25 * 4 + 1][0] + 0.2
    hit = inject_collision(tr, onset, joints=(STILL,), rise_a_per_s=25.0, peak_a=2.5)
    out = CSensor(SensorParams()).run(hit.measured_current, hit.model_current,
                                      hit.time >= 0.5)
    k0 = int(np.searchsorted(hit.time, onset))
    first = np.flatnonzero(out.collision[k0:, STILL])
    assert first.size and first[0] * 1e-3 <= 0.06
    assert not out.collision[:k0, STILL].any()
