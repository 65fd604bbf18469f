"""The momentum-observer baseline reconstructs an external joint torque."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from drake_plant.evaluation.momentum_observer import MomentumObserver, detect, thresholds_from_soak

DT = 1e-3


def _acrobot_run(tau_ext):
    """Acrobot from the Drake wheel, constant motor torque, an external torque on joint 1."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=DT)
    Parser(plant).AddModelsFromUrl("package://drake/examples/acrobot/Acrobot.urdf")
    plant.Finalize()
    builder.Connect(builder.AddSystem(ConstantVectorSource([0.5])).get_output_port(),
                    plant.get_actuation_input_port())
    builder.Connect(builder.AddSystem(ConstantVectorSource(tau_ext)).get_output_port(),
                    plant.get_applied_generalized_force_input_port())
    log = LogVectorOutput(plant.get_state_output_port(), builder, DT)
    diagram = builder.Build()
    sim = Simulator(diagram)
    plant.SetPositions(plant.GetMyMutableContextFromRoot(sim.get_mutable_context()), [0.3, 0.2])
    sim.AdvanceTo(2.0)
    x = log.FindLog(sim.get_context()).data().T
    return plant, x[:, :2], x[:, 2:]


def test_residual_converges_to_the_external_torque_and_stays_near_zero_without_one():
    plant, q, qd = _acrobot_run([0.0, 0.0])
    # the acrobot's only actuator is on the elbow: motor torque [0, 0.5]
    current = np.tile([0.0, 0.5], (q.shape[0], 1))
    obs = MomentumObserver(plant, plant.CreateDefaultContext(), [1.0, 1.0], gain=50.0)
    r_free = obs.residual(q, qd, current, DT)
    assert np.abs(r_free[200:]).max() < 0.05

    plant2, q2, qd2 = _acrobot_run([0.8, 0.0])
    obs2 = MomentumObserver(plant2, plant2.CreateDefaultContext(), [1.0, 1.0], gain=50.0)
    r_ext = obs2.residual(q2, qd2, current, DT)
    np.testing.assert_allclose(r_ext[500:, 0], 0.8, atol=0.05)
    thr = thresholds_from_soak(r_free[200:])
    assert detect(r_ext[200:], thr)[:, 0].all()
    assert not detect(r_free[200:], thr).any()
