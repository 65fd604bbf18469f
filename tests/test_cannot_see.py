"""The sensor says when it cannot see (``cannot_see``, SensorParams.blind_*): raised before
learning ends for a measured current in N m or a gear ratio on one side only, never for a
correctly wired sensor; the Python reference and the C core agree to the bit, the FMU gives
the output and a warning in its log; replays and simulations warn in one line."""

from __future__ import annotations

import numpy as np
import pytest

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import CSensor
from vcs_fmu.testing.synthetic import cyclic_currents

PERIOD_S = 2.0


def _trace(n=3, cycles=6, seed=0):
    tr = cyclic_currents(n_joints=n, cycles=cycles, period_s=PERIOD_S, seed=seed)
    req = np.zeros(len(tr.measured_current), bool)
    req[10:] = True
    return tr, req


def _params(n=3):
    return SensorParams(n_joints=n, learning_cycles=3, cycle_period_s=PERIOD_S)


@pytest.mark.parametrize(("why", "scale"), [
    ("measured current in N m (k_t = 15 N m/A)", [1.0, 15.0, 1.0]),
    ("a motor-side torque constant without its gear ratio on the measured side",
     [100.0, 1.0, 1.0]),
    ("a model current in N m", [1.0, 1.0, 1.0 / 12.0]),
])
def test_a_wrong_unit_raises_cannot_see_before_learning_ends(why, scale):
    tr, req = _trace()
    meas = tr.measured_current * np.array(scale)
    out = VirtualCollisionSensor(_params()).run(meas, tr.model_current, req)
    wrong = int(np.argmax(np.abs(np.log(scale))))
    raised = np.flatnonzero(out.cannot_see[:, wrong])
    learning_end = 3 * PERIOD_S
    assert raised.size and out.time[raised[0]] < learning_end, why
    assert not out.cannot_see[:, [j for j in range(3) if j != wrong]].any(), why
    c = CSensor(_params()).run(meas, tr.model_current, req)
    np.testing.assert_array_equal(c.cannot_see, out.cannot_see)
    np.testing.assert_array_equal(c.coll_bias, out.coll_bias)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_correctly_wired_sensor_never_raises_it(seed):
    tr, req = _trace(n=6, cycles=8, seed=seed)
    out = VirtualCollisionSensor(_params(6)).run(tr.measured_current, tr.model_current, req)
    assert out.adapt_state[-1] == 3 or (out.adapt_state == 3).any()      # learning ended
    assert not out.cannot_see.any()


def test_a_sensor_never_asked_to_adapt_is_not_judged():
    tr, _ = _trace()
    out = VirtualCollisionSensor(_params()).run(tr.measured_current * 20.0, tr.model_current)
    assert not out.cannot_see.any()


def test_a_new_adaptation_request_judges_the_currents_afresh():
    tr, req = _trace(cycles=10)
    meas = tr.measured_current.copy()
    meas[:, 1] *= 15.0                         # wrong first ...
    half = len(meas) // 2
    meas[half:, 1] = tr.measured_current[half:, 1]       # ... then the wiring is fixed
    req2 = req.copy()
    req2[half - 5:half] = False                # a second rising edge at the fix
    out = VirtualCollisionSensor(_params()).run(meas, tr.model_current, req2)
    assert out.cannot_see[half - 1, 1] and not out.cannot_see[-1, 1]
    c = CSensor(_params()).run(meas, tr.model_current, req2)
    np.testing.assert_array_equal(c.cannot_see, out.cannot_see)


def test_the_fmu_outputs_cannot_see_and_logs_one_warning(tmp_path_factory):
    from support.fmu_traces import built_fmu

    from vcs_fmu.fmu_instance import FmuCoSimulation

    tr, req = _trace(n=6, cycles=1)
    with FmuCoSimulation(built_fmu(tmp_path_factory, "2")) as fmu:
        seen = []
        for k in range(1500):
            fmu.set("measured_current", tr.measured_current[k] * np.array([1, 1, 20, 1, 1, 1]))
            fmu.set("model_current", tr.model_current[k])
            fmu.set("adapt_request", bool(req[k]))
            fmu.do_step(0.001)
            seen.append(list(fmu.get("cannot_see")))
    seen = np.array(seen, dtype=bool)
    assert seen[-1].tolist() == [False, False, True, False, False, False]
    warnings = [m for m in fmu.messages if m[1] == "logStatusWarning"]
    assert len(warnings) == 1 and "joint 3" in warnings[0][2] and "cannot see" in warnings[0][2]


def test_a_replay_summary_warns_in_one_line(tmp_path):
    from vcs_fmu.results import summary_lines
    from vcs_fmu.tracefile import write_csv

    tr, req = _trace()
    n = 3
    names = (["time"] + [f"measured_current_{j + 1}" for j in range(n)]
             + [f"model_current_{j + 1}" for j in range(n)] + ["adapt_request"])
    data = np.column_stack([np.arange(len(req)) * 0.001, tr.measured_current * [1, 15, 1],
                            tr.model_current, req.astype(float)])
    write_csv(tmp_path / "log.csv", names, data, "%.9g")
    from vcs_fmu.replay import replay

    result = replay(tmp_path / "log.csv", _params(), out_dir=tmp_path / "out", plots=False)
    assert result["cannot_see"]["joints"] == [2]
    lines = [s for s in summary_lines(result) if "cannot see" in s]
    assert len(lines) == 1 and "joint 2 from" in lines[0]
