"""Every shipped program runs ten collision-free cycles without a false alarm.

The testbed runs without obstacles, and the reference sensor
(:class:`vcs_fmu.VirtualCollisionSensor`, default parameters plus the
scenario's ``[sensor]``) processes the two currents it would see in the loop,
with the scenario's adaptation request. Without a collision the sensor's
output does not act on the arm (the reaction needs ``collision_any``), so this
equals the closed loop as long as no alarm is raised, and a single alarm
fails the test either way.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drake_plant.scenario import load_scenario
from drake_plant.testbed import build_testbed, run_testbed, sensor_params

SCEN = Path(__file__).resolve().parent.parent / "scenarios"

# One scenario per distinct program (the material tests reuse tb_nr's program,
# post_steel reuses lr_nr's); soak adds warm-up and drift to the default cycle.
PROGRAMS = ["default", "tb_nr", "tb_eos", "lr_nr", "lr_eos", "test_arm", "soak"]


def collision_free_alarms(name: str, cycles: float = 10.0):
    """Run ``cycles`` obstacle-free cycles; return (false alarms, trace, testbed)."""
    from vcs_fmu import VirtualCollisionSensor
    from vcs_fmu.results import score_detections

    sc = load_scenario(SCEN / f"{name}.toml")
    sc.obstacles = []
    sc.run.cycles = cycles
    sc.run.duration_s = None
    tb = build_testbed(sc)
    res = run_testbed(tb)
    params = sensor_params(sc, tb.n_joints, tb.dt, tb.reference.period_s)
    sig = res.signals
    trace = VirtualCollisionSensor(params).run(sig["measured_current"], sig["model_current"],
                                               sig["adapt_request"] > 0.5)
    _coll, alarms = score_detections(trace.time, trace.collision, [])
    return alarms, trace, tb


@pytest.mark.slow
@pytest.mark.parametrize("name", PROGRAMS)
def test_ten_collision_free_cycles_raise_no_false_alarm(name):
    alarms, trace, tb = collision_free_alarms(name)
    assert trace.time[-1] >= 10 * tb.reference.period_s - 0.01
    assert alarms == [], f"{name}: false alarms {alarms[:5]}"
    # The test is not vacuous: the sensor tested in every cycle (not only "moving")
    # and the residue was far from zero.
    assert np.mean(trace.joint_state != 1) > 0.2
    assert np.max(np.abs(trace.residue)) > 0.1


@pytest.mark.slow
def test_offline_sensor_equals_the_sensor_in_the_loop():
    """The premise of the test above: same inputs, same outputs, sample for sample."""
    from vcs_fmu import VirtualCollisionSensor
    from vcs_fmu.drake import VirtualCollisionSensorSystem

    sc = load_scenario(SCEN / "lr_nr.toml")
    sc.obstacles = []
    sc.run.cycles = 1.0
    params = sensor_params(sc, 6, 0.001, 4.8)
    tb = build_testbed(sc, VirtualCollisionSensorSystem(params))
    res = run_testbed(tb)
    sig = res.signals
    trace = VirtualCollisionSensor(params).run(sig["measured_current"], sig["model_current"],
                                               sig["adapt_request"] > 0.5)
    # The loop's sensor output at sample k is its state after the update at k - 1.
    np.testing.assert_array_equal(sig["residue"][1:], trace.residue[:-1])
    np.testing.assert_array_equal(sig["threshold"][1:], trace.threshold[:-1])
    np.testing.assert_array_equal(sig["joint_state"][1:], trace.joint_state[:-1])
