"""examples/ur5_diagram.py: a user's diagram (the example-robot-data UR5, Drake's
InverseDynamicsController, a box) detects the hit; the same diagram wired by hand gives the
same detections and learned biases; its sensor glue is about 10 lines."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcs_fmu import SensorParams

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "ur5_diagram.py"


def _example():
    spec = importlib.util.spec_from_file_location("ur5_diagram", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_example_s_sensor_glue_is_at_most_about_10_lines():
    lines = EXAMPLE.read_text().splitlines()
    start = next(i for i, s in enumerate(lines) if "--- the sensor glue ---" in s)
    end = next(i for i, s in enumerate(lines) if "--- end of the sensor glue ---" in s)
    glue = [s for s in lines[start + 1:end] if s.strip() and not s.strip().startswith("#")]
    assert 0 < len(glue) <= 10, glue
    assert any("add_collision_sensor(" in s for s in glue)


@pytest.mark.slow
def test_the_example_runs_and_detects_the_box_hit_without_false_alarm():
    run = subprocess.run([sys.executable, str(EXAMPLE)], capture_output=True, text=True,
                         cwd=ROOT, timeout=600)
    assert run.returncode == 0, run.stderr
    assert "collision detected at" in run.stdout and "false alarm samples before the " \
        "contact: 0" in run.stdout, run.stdout


def _hand_wired(example):
    """The example's diagram with the sensor systems added and connected one by one."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from vcs_fmu import SensorParams
    from vcs_fmu.drake import (
        AdaptRequestSource,
        CoreCollisionSensorSystem,
        MeasuredCurrentSystem,
        ModelCurrentSystem,
        add_contact_monitor,
        internal_model_context,
    )

    builder = DiagramBuilder()
    plant, ur5, controller_plant, (x_ref, vd_ref) = example.build_cell(builder,
                                                                       example.program())
    kt = example.TORQUE_CONSTANT_NM_A
    model = builder.AddSystem(ModelCurrentSystem(
        controller_plant, kt,
        internal_model_context=internal_model_context(controller_plant, mass_frac=0.05)))
    measured = builder.AddSystem(MeasuredCurrentSystem(kt, noise_rms_a=0.02,
                                                       quantization_a=0.005))
    request = builder.AddSystem(AdaptRequestSource(0.0))
    sensor = builder.AddSystem(CoreCollisionSensorSystem(SensorParams(
        n_joints=6, learning_cycles=3, cycle_period_s=example.PERIOD_S)))
    builder.Connect(x_ref, model.GetInputPort("x_ref"))
    builder.Connect(vd_ref, model.GetInputPort("vd_ref"))
    builder.Connect(plant.get_net_actuation_output_port(ur5), measured.GetInputPort("actuation"))
    builder.Connect(measured.GetOutputPort("measured_current"),
                    sensor.GetInputPort("measured_current"))
    builder.Connect(model.GetOutputPort("model_current"), sensor.GetInputPort("model_current"))
    builder.Connect(request.GetOutputPort("adapt_request"), sensor.GetInputPort("adapt_request"))
    log = LogVectorOutput(sensor.GetOutputPort("collision"), builder, example.TIME_STEP_S)
    monitor = add_contact_monitor(builder, plant, ur5)
    diagram = builder.Build()
    context = example.simulate(diagram, plant, ur5, sensor, example.CYCLES * example.PERIOD_S)
    return example.summary(context, sensor, log, monitor)


@pytest.mark.slow
def test_the_example_equals_the_same_diagram_wired_by_hand():
    example = _example()
    helper = example.main([])
    by_hand = _hand_wired(example)
    assert helper["detection_s"] is not None and helper["detection_delay_s"] < 0.05
    assert helper["false_alarm_samples"] == 0
    assert helper == by_hand                     # detections and learned coll_bias, bit for bit
    assert np.all(np.asarray(helper["coll_bias_a"]) != SensorParams().coll_bias0)   # learned


@pytest.mark.slow
@pytest.mark.parametrize("sensor", ["python", "fmu"])
def test_the_example_gives_the_same_results_with_every_sensor(sensor):
    example = _example()
    assert example.main(["--sensor", sensor]) == example.main(["--sensor", "c"])
