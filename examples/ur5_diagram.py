"""A user's own Drake diagram with the virtual collision sensor wired in.

The Universal Robots UR5 of the ``example-robot-data`` package (``pip install
example-robot-data``), loaded as its vendor ships it (``drake_plant``'s arm-file
preparation removes the file's weld to ``world`` and converts its STL collision
meshes to OBJ; Drake's ``Parser`` then reads it), Drake's own
``InverseDynamicsController`` tracking a cyclic ``PiecewisePolynomial``
pick-and-place program, and a box on the table. In the last cycle the pick point is
taught 12 cm too low, and the wrist hits the box.

The sensor glue is the block marked below: an internal model whose link masses
are 5 % wrong, the currents of the drives (joint-side torque constants: I = tau /
k_t), and the sensor learning its sensitivity over the first three cycles.

Run it::

    python examples/ur5_diagram.py [--sensor c|python|fmu]

It prints the first contact (from Drake's contact results), the sensor's
detection and the sensitivity it learned.
"""

from __future__ import annotations

import argparse

import numpy as np
from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_plant.packages import package_folders
from drake_plant.plant.arm_files import prepare_arm_file
from vcs_fmu import SensorParams
from vcs_fmu.drake import add_collision_sensor, add_contact_monitor, internal_model_context

TIME_STEP_S = 1e-3
#: Joint-side torque constants, N m/A: estimates for a UR5-sized harmonic-drive arm
#: (as scenarios/ur5.toml; Universal Robots publishes none).
TORQUE_CONSTANT_NM_A = [13.5, 13.5, 13.5, 9.5, 9.5, 9.5]
HOME_DEG = [0, -90, 90, -90, -90, 0]
PICK_DEG = [40, -60, 90, -120, -90, 0]
PICK_TOO_LOW_DEG = [40, -50, 95, -135, -90, 0]       # the wrist 12 cm lower: into the box
DWELL_S, MOVE_S = 0.4, 1.2
PERIOD_S = 2 * (DWELL_S + MOVE_S)
CYCLES = 5
#: The box on the table under the pick point (its top 10 cm above the arm's base).
BOX_SIZE_M, BOX_CENTRE_M = [0.2, 0.2, 0.2], [0.43, 0.50, 0.0]


def add_ur5(plant: MultibodyPlant):
    """The example-robot-data UR5, unmodified, prepared for Drake and welded to the world."""
    packages = package_folders(
        {"example-robot-data": "dist:example-robot-data/cmeel.prefix/share/example-robot-data"})
    prepared = prepare_arm_file(packages["example-robot-data"]
                                / "robots/ur_description/urdf/ur5_robot.urdf", packages)
    parser = Parser(plant)
    for name, folder in prepared.packages.items():
        parser.package_map().Add(name, str(folder))
    (ur5,) = parser.AddModels(str(prepared.path))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", ur5))
    return ur5


def program(cycles: int = CYCLES) -> PiecewisePolynomial:
    """The cyclic pick-and-place reference q(t), rad: dwell, to pick, dwell, back; the last
    cycle's pick point is the one taught too low."""
    breaks, knots = [], []
    for c in range(cycles):
        pick = np.radians(PICK_TOO_LOW_DEG if c == cycles - 1 else PICK_DEG)
        home = np.radians(HOME_DEG)
        t0 = c * PERIOD_S
        for t, q in ((0.0, home), (DWELL_S, home), (DWELL_S + MOVE_S, pick),
                     (2 * DWELL_S + MOVE_S, pick)):
            breaks.append(t0 + t)
            knots.append(q)
    breaks.append(cycles * PERIOD_S)
    knots.append(np.radians(HOME_DEG))
    q = np.array(knots).T
    return PiecewisePolynomial.CubicHermite(breaks, q, np.zeros_like(q))


def build_cell(builder: DiagramBuilder, q_traj: PiecewisePolynomial):
    """The UR5, the box, Drake's InverseDynamicsController tracking ``q_traj``: the plant,
    the arm, the controller's plant (the arm alone) and the reference source of [q; v]."""
    plant, _ = AddMultibodyPlantSceneGraph(builder, TIME_STEP_S)
    ur5 = add_ur5(plant)
    X_box = RigidTransform(BOX_CENTRE_M)
    plant.RegisterCollisionGeometry(plant.world_body(), X_box, Box(*BOX_SIZE_M), "box",
                                    CoulombFriction(0.5, 0.5))
    plant.RegisterVisualGeometry(plant.world_body(), X_box, Box(*BOX_SIZE_M), "box",
                                 [0.7, 0.5, 0.3, 1.0])
    plant.Finalize()
    controller_plant = MultibodyPlant(TIME_STEP_S)
    add_ur5(controller_plant)
    controller_plant.Finalize()
    n = controller_plant.num_velocities()
    controller = builder.AddSystem(InverseDynamicsController(
        controller_plant, kp=np.full(n, 100.0), ki=np.zeros(n), kd=np.full(n, 20.0),
        has_reference_acceleration=True))
    x_ref = builder.AddSystem(TrajectorySource(q_traj, output_derivative_order=1))
    vd_ref = builder.AddSystem(TrajectorySource(q_traj.MakeDerivative(2)))
    builder.Connect(plant.get_state_output_port(ur5), controller.get_input_port_estimated_state())
    builder.Connect(x_ref.get_output_port(), controller.get_input_port_desired_state())
    builder.Connect(vd_ref.get_output_port(), controller.get_input_port_desired_acceleration())
    builder.Connect(controller.get_output_port_control(), plant.get_actuation_input_port(ur5))
    return plant, ur5, controller_plant, (x_ref.get_output_port(), vd_ref.get_output_port())


def simulate(diagram, plant, ur5, sensor, duration_s: float):
    """Run from the program's start; the context at the end."""
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), ur5, np.radians(HOME_DEG))
    simulator.AdvanceTo(duration_s)
    return context


def summary(context, sensor, collision_log, monitor) -> dict:
    """First contact, first flag, detection delay, false alarms, learned ``coll_bias``."""
    log = collision_log.FindLog(context)
    time, flags = log.sample_times(), log.data().T > 0.5
    contacts = monitor.contacts(context)
    onset = contacts[0].first_contact_time_s if contacts else None
    flagged = np.flatnonzero(flags.any(axis=1))
    before = flagged if onset is None else flagged[time[flagged] < onset]
    after = np.array([], dtype=int) if onset is None else flagged[time[flagged] >= onset]
    detection = float(time[after[0]]) if after.size else None
    coll_bias = sensor.GetOutputPort("coll_bias").Eval(sensor.GetMyContextFromRoot(context))
    return {"first_contact_s": onset,
            "contact_bodies": (contacts[0].body, contacts[0].other_body) if contacts else None,
            "detection_s": detection,
            "detection_delay_s": None if detection is None else detection - onset,
            "axes": (np.flatnonzero(flags[after[0]]) + 1).tolist() if after.size else [],
            "false_alarm_samples": int(before.size),
            "coll_bias_a": np.asarray(coll_bias).tolist()}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sensor", choices=("c", "python", "fmu"), default="c")
    args = parser.parse_args(argv)

    builder = DiagramBuilder()
    q_traj = program()
    plant, ur5, controller_plant, reference = build_cell(builder, q_traj)
    # --- the sensor glue ---
    wrong_model = internal_model_context(controller_plant, mass_frac=0.05)
    vcs = add_collision_sensor(
        builder, plant, ur5, torque_constant_nm_a=TORQUE_CONSTANT_NM_A, reference=reference,
        internal_model=controller_plant, internal_model_context=wrong_model,
        sensor=args.sensor, noise_rms_a=0.02, quantization_a=0.005,
        params=SensorParams(n_joints=6, learning_cycles=3, cycle_period_s=PERIOD_S))
    collision_log = LogVectorOutput(vcs.get_collision_output_port(), builder, TIME_STEP_S)
    # --- end of the sensor glue ---
    monitor = add_contact_monitor(builder, plant, ur5)       # the ground truth
    diagram = builder.Build()
    context = simulate(diagram, plant, ur5, vcs.sensor, CYCLES * PERIOD_S)

    result = summary(context, vcs.sensor, collision_log, monitor)
    if result["first_contact_s"] is None:
        print("no contact")
    else:
        print(f"first contact at {result['first_contact_s']:.3f} s "
              f"({result['contact_bodies'][0]} on {result['contact_bodies'][1]})")
    if result["detection_s"] is None:
        print("collision not detected")
    else:
        print(f"collision detected at {result['detection_s']:.3f} s, "
              f"{1000 * result['detection_delay_s']:.0f} ms after the first contact, "
              f"on axes {result['axes']}")
    print(f"false alarm samples before the contact: {result['false_alarm_samples']}")
    print("learned coll_bias (A): " + ", ".join(f"{v:.3f}" for v in result["coll_bias_a"]))
    return result


if __name__ == "__main__":
    main()
