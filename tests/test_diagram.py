"""The sensor in a user's own Drake diagram: model and measured currents, the adaptation
request, the wiring helper and the public ground-truth contact monitor."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Box, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    CoulombFriction,
    MultibodyPlant,
)
from pydrake.multibody.tree import MultibodyForces, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from vcs_fmu import AdaptState, SensorParams
from vcs_fmu.drake import (
    AdaptRequestSource,
    MeasuredCurrentSystem,
    ModelCurrentSystem,
    add_collision_sensor,
    add_contact_monitor,
    internal_model_context,
)

ARM = Path(__file__).resolve().parents[1] / "drake_plant" / "plant" / "models" / \
    "test_arm_4dof.urdf"
KT = [8.0, 12.0, 10.0, 4.0]


def _arm(plant: MultibodyPlant):
    (arm,) = Parser(plant).AddModels(str(ARM))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base", arm))
    return arm


def _arm_plant(time_step: float = 1e-3) -> MultibodyPlant:
    plant = MultibodyPlant(time_step)
    _arm(plant)
    plant.Finalize()
    return plant


def _eval_model_current(system, x, vd):
    context = system.CreateDefaultContext()
    system.get_x_ref_input_port().FixValue(context, x)
    system.get_vd_ref_input_port().FixValue(context, vd)
    return system.get_model_current_output_port().Eval(context)


def test_model_current_is_the_wrong_model_s_inverse_dynamics_over_the_torque_constant():
    plant = _arm_plant()
    n = plant.num_velocities()
    wrong = internal_model_context(plant, mass_frac=0.1)
    rng = np.random.default_rng(3)
    x, vd = rng.uniform(-1, 1, 2 * n), rng.uniform(-2, 2, n)
    # the inverse dynamics computed here by hand on the wrong parameters
    plant.SetPositionsAndVelocities(wrong, x)
    forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(wrong, forces)
    tau = plant.CalcInverseDynamics(wrong, vd, forces)
    joint_side = _eval_model_current(ModelCurrentSystem(
        plant, KT, internal_model_context=wrong), x, vd)
    np.testing.assert_allclose(joint_side, tau / np.array(KT), rtol=1e-12, atol=1e-12)
    # the model error shows: the true parameters give other currents
    true = _eval_model_current(ModelCurrentSystem(plant, KT), x, vd)
    assert np.max(np.abs(true - joint_side)) > 1e-2
    # motor side, I = tau / (N k_t)
    gear = [100.0, 120.0, 80.0, 50.0]
    motor_side = _eval_model_current(ModelCurrentSystem(
        plant, 0.1, gear, internal_model_context=wrong), x, vd)
    np.testing.assert_allclose(motor_side, tau / (0.1 * np.array(gear)), rtol=1e-12, atol=1e-12)


def test_model_and_measured_currents_agree_when_the_model_is_the_arm():
    """The same convention on both sides: a perfect model, the arm held by its exact
    gravity torque, gives a residue of zero."""
    plant = _arm_plant()
    n = plant.num_velocities()
    context = plant.CreateDefaultContext()
    q = np.array([0.3, -0.6, 0.9, 0.2])
    plant.SetPositions(context, q)
    gravity = -plant.CalcGravityGeneralizedForces(context)
    model = _eval_model_current(ModelCurrentSystem(plant, KT, 50.0), np.r_[q, np.zeros(n)],
                                np.zeros(n))
    measured = MeasuredCurrentSystem(KT, 50.0)
    mc = measured.CreateDefaultContext()
    measured.get_actuation_input_port().FixValue(mc, gravity)
    np.testing.assert_allclose(measured.get_measured_current_output_port().Eval(mc), model,
                               rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(model)) > 1e-3                 # gravity loads the arm


def test_measured_current_noise_is_reproducible_held_per_sample_and_seeded_in_the_context():
    tau = np.array([10.0, -20.0, 5.0, 1.0])
    system = MeasuredCurrentSystem(KT, noise_rms_a=0.02, quantization_a=0.005, seed=7)
    context = system.CreateDefaultContext()
    system.get_actuation_input_port().FixValue(context, tau)
    port = system.get_measured_current_output_port()

    def at(ctx, t):
        ctx.SetTime(t)
        return port.Eval(ctx).copy()

    samples = np.array([at(context, k * 1e-3) for k in range(3000)])
    clean = tau / np.array(KT)
    noise = samples - clean
    assert np.all(np.abs(noise.std(axis=0) - 0.02) < 0.002), noise.std(axis=0)
    np.testing.assert_allclose(samples / 0.005, np.round(samples / 0.005), atol=1e-9)
    assert np.array_equal(at(context, 0.0101), at(context, 0.0109))     # held in a sample
    assert not np.array_equal(at(context, 0.0101), at(context, 0.0111))
    clone = context.Clone()
    assert np.array_equal(at(clone, 1.234), at(context, 1.234))
    clone.get_mutable_numeric_parameter(0).SetAtIndex(0, 8.0)          # another seed
    assert not np.array_equal(at(clone, 1.234), at(context, 1.234))
    quiet = MeasuredCurrentSystem(KT)
    qc = quiet.CreateDefaultContext()
    quiet.get_actuation_input_port().FixValue(qc, tau)
    assert np.array_equal(quiet.get_measured_current_output_port().Eval(qc), clean)


def test_adapt_request_source_rises_once_at_its_time():
    source = AdaptRequestSource(0.3)
    context = source.CreateDefaultContext()
    port = source.get_adapt_request_output_port()
    values = []
    for t in (0.0, 0.299, 300 * 1e-3, 0.3, 5.0):
        context.SetTime(t)
        values.append(port.Eval(context)[0])
    assert values == [0.0, 0.0, 1.0, 1.0, 1.0]
    never = AdaptRequestSource(None)
    nc = never.CreateDefaultContext()
    nc.SetTime(1e6)
    assert never.get_adapt_request_output_port().Eval(nc)[0] == 0.0
    with pytest.raises(ValueError, match="time_s"):
        AdaptRequestSource(-1.0)


def _cell():
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 1e-3)
    arm = _arm(plant)
    plant.Finalize()
    hold = builder.AddSystem(ConstantVectorSource(np.zeros(plant.num_actuators())))
    builder.Connect(hold.get_output_port(), plant.get_actuation_input_port(arm))
    return builder, plant, arm


@pytest.mark.parametrize(("kwargs", "message"), [
    (dict(params=SensorParams(n_joints=6)), "n_joints"),
    (dict(params=SensorParams(n_joints=4, dt=0.0015)), "whole number"),
    (dict(sensor="matlab"), "sensor"),
    (dict(torque_constant_nm_a=[1.0, 2.0]), "4 values"),
])
def test_add_collision_sensor_refuses_what_does_not_fit_the_arm(kwargs, message):
    builder, plant, arm = _cell()
    args = dict(torque_constant_nm_a=KT, reference=(None, None))
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        add_collision_sensor(builder, plant, arm, **args)


def test_add_collision_sensor_asks_for_an_internal_model_when_the_plant_holds_more():
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 1e-3)
    arm = _arm(plant)
    plant.AddRigidBody("free_box", plant.AddModelInstance("box"),
                       SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1))
    plant.Finalize()
    with pytest.raises(ValueError, match="internal_model"):
        add_collision_sensor(builder, plant, arm, torque_constant_nm_a=KT,
                             reference=(None, None))


def _held_arm(measure_controller: bool, **sensor_args):
    """The arm held still at q0 by an inverse-dynamics controller of a perfect model,
    the sensor wired by add_collision_sensor (measuring the controller's torques, or the
    plant's own sampled net actuation). Returns (builder, plant, arm, vcs, q0)."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 1e-3)
    arm = _arm(plant)
    plant.Finalize()
    from pydrake.systems.controllers import InverseDynamicsController
    from pydrake.trajectories import PiecewisePolynomial

    control = _arm_plant()
    n = control.num_velocities()
    q0 = np.array([0.3, -0.6, 0.9, 0.2])
    q_traj = PiecewisePolynomial.ZeroOrderHold([0.0, 10.0], np.c_[q0, q0])
    controller = builder.AddSystem(InverseDynamicsController(
        control, np.full(n, 100.0), np.zeros(n), np.full(n, 20.0), False))
    fields = {k: v for k, v in sensor_args.items() if k != "adapt_request_time_s"}
    vcs = add_collision_sensor(
        builder, plant, arm, torque_constant_nm_a=KT, reference=q_traj,
        internal_model=control, noise_rms_a=0.01,
        actuation=controller.get_output_port_control() if measure_controller else None,
        adapt_request_time_s=sensor_args.get("adapt_request_time_s", 0.0),
        params=SensorParams(n_joints=n, **fields))
    builder.Connect(vcs.reference_state.get_output_port(),
                    controller.get_input_port_desired_state())
    builder.Connect(plant.get_state_output_port(arm), controller.get_input_port_estimated_state())
    builder.Connect(controller.get_output_port_control(), plant.get_actuation_input_port(arm))
    return builder, plant, arm, vcs, q0


def _run_from(builder, plant, arm, q0, t_end_s: float):
    """Build the diagram, start the arm at ``q0``, simulate to ``t_end_s``; the root
    context."""
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), arm, q0)
    simulator.AdvanceTo(t_end_s)
    return context


def test_add_collision_sensor_wires_a_held_arm_without_false_alarm():
    """The arm held still by its gravity torques from a perfect model: every input of the
    sensor connected, learning run, no flag, coll_bias learned near its floor. (The
    controller's torques are measured: the plant's sampled actuation port is 0 at t = 0.)"""
    builder, plant, arm, vcs, q0 = _held_arm(True, learning_time_s=1.0)
    flags = LogVectorOutput(vcs.get_collision_any_output_port(), builder, 1e-3)
    states = LogVectorOutput(vcs.sensor.GetOutputPort("adapt_state"), builder, 1e-3)
    context = _run_from(builder, plant, arm, q0, 3.0)
    sc = vcs.sensor.GetMyContextFromRoot(context)
    assert not flags.FindLog(context).data().any()
    seen = states.FindLog(context).data()[0]
    assert AdaptState.LEARNING in seen and seen[-1] == AdaptState.IDLE     # learned, Set
    coll_bias = vcs.get_coll_bias_output_port().Eval(sc)
    assert np.all(coll_bias < 0.2) and np.any(coll_bias != SensorParams().coll_bias0[0])


def test_contact_monitor_records_the_first_contact_and_its_force_per_body_pair():
    """A 2 kg ball dropped 0.1 m onto a box welded to the world: first contact when it
    falls that far (sqrt(2 h / g) = 0.143 s), force at least its weight once it rests;
    the record is state in the context."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 1e-3)
    ball_instance = plant.AddModelInstance("ball")
    ball = plant.AddRigidBody("ball", ball_instance,
                              SpatialInertia.SolidSphereWithMass(2.0, 0.05))
    friction = CoulombFriction(0.5, 0.5)
    plant.RegisterCollisionGeometry(ball, RigidTransform(), Sphere(0.05), "ball", friction)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0, 0, -0.05]),
                                    Box(1, 1, 0.1), "table", friction)
    plant.Finalize()
    monitor = add_contact_monitor(builder, plant, ball_instance)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetFreeBodyPose(pc, ball, RigidTransform([0, 0, 0.15]))
    start = context.Clone()
    assert monitor.contacts(context) == []
    simulator.AdvanceTo(1.0)
    (contact,) = monitor.contacts(context)
    assert (contact.body, contact.other_body) == ("ball", plant.world_body().name())
    assert abs(contact.first_contact_time_s - np.sqrt(2 * 0.1 / 9.81)) < 0.003
    assert contact.first_contact_force_n > 1.0
    assert contact.peak_force_n >= 2.0 * 9.81
    forces = monitor.get_contact_force_output_port().Eval(monitor.GetMyContextFromRoot(context))
    assert abs(forces[0] - 2.0 * 9.81) < 0.5                # at rest: its weight
    again = Simulator(diagram, start)
    again.AdvanceTo(1.0)
    assert monitor.contacts(again.get_context()) == [contact]


def _first_dwell_thresholds(**sensor_fields):
    """A diagram as a new user builds it: the plant's default configuration (its sampled
    net actuation, 0 at t = 0) measured, the arm held still by an inverse-dynamics
    controller, the adaptation requested at t = 0; the sensor's thresholds over its
    first dwell (1 s)."""
    builder, plant, arm, vcs, q0 = _held_arm(False, **sensor_fields)
    thr = LogVectorOutput(vcs.sensor.GetOutputPort("threshold"), builder, 1e-3)
    log = thr.FindLog(_run_from(builder, plant, arm, q0, 1.0))
    return log.sample_times(), log.data()


def test_a_default_diagram_requesting_adaptation_at_t0_blinds_no_joint_in_its_first_dwell():
    # The first measured sample is 0 A (the sampled actuation port), a residue of the
    # whole gravity current. With the start-up hold every threshold stays at alpha (m_err
    # + Coll_bias0) after the hold (measured at most 1.105 A); without it (startup_hold_s
    # = 0) that residue locks m_err: the shoulder's threshold sits at 17.8 A and the
    # elbow's at 7.1 A for the whole dwell.
    t, thr = _first_dwell_thresholds()
    after_hold = t > SensorParams().startup_hold_s
    assert thr[:, after_hold].max() < 1.5, thr[:, after_hold].max(axis=1)
    t0, thr0 = _first_dwell_thresholds(startup_hold_s=0.0)
    assert thr0[1, t0 > 0.3].min() > 3.0, thr0[:, t0 > 0.3].max(axis=1)
