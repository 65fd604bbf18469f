"""Robot files as vendors publish them, in the scenario route and in a user's diagram alike:
actuators in any order or none, transmissions Drake ignores, chains with a torso and a
gripper, effort limits below the drives', and plants the sensor cannot be right on refused
with the true cause named."""

from __future__ import annotations

import math
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from drake_plant.arms import add_published_arm
from drake_plant.plant.arm import ArmFileNote
from drake_plant.plant.arm_files import prepare_arm_file
from drake_plant.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _arm_urdf(tmp_path: Path, transmissions: str, effort: float = 200.0) -> Path:
    """A torso joint, three arm joints, a gripper finger; ``transmissions`` as given."""
    link = ('<link name="{n}"><inertial><mass value="2"/><origin xyz="0 0 0.15"/>'
            '<inertia ixx="0.02" iyy="0.02" izz="0.02" ixy="0" ixz="0" iyz="0"/></inertial>'
            '<collision><origin xyz="0 0 0.15"/><geometry><box size="0.08 0.08 0.25"/>'
            '</geometry></collision></link>')
    names = ["base", "torso", "l1", "l2", "l3", "finger"]
    chain = [("torso_joint", "base", "torso", "0 0 1"), ("j1", "torso", "l1", "0 0 1"),
             ("j2", "l1", "l2", "0 1 0"), ("j3", "l2", "l3", "0 1 0"),
             ("gripper_finger_joint", "l3", "finger", "0 1 0")]
    joints = "".join(
        f'<joint name="{j}" type="revolute"><parent link="{p}"/><child link="{c}"/>'
        f'<origin xyz="0 0 0.3"/><axis xyz="{a}"/>'
        f'<limit effort="{effort}" velocity="2" lower="-3" upper="3"/></joint>'
        for j, p, c, a in chain)
    path = tmp_path / "arm.urdf"
    path.write_text(textwrap.dedent(f"""<?xml version="1.0"?>
        <robot name="arm" xmlns:drake="http://drake.mit.edu">
        {''.join(link.format(n=n) for n in names)}
        {joints}
        {transmissions}
        </robot>"""))
    return path


def _simple(joint: str, ratio: float = 1.0) -> str:
    return (f'<transmission name="t_{joint}"><type>transmission_interface/SimpleTransmission'
            f'</type><joint name="{joint}"/><actuator name="m_{joint}">'
            f'<drake:gear_ratio value="{ratio}"/></actuator></transmission>')


DIFFERENTIAL = ('<transmission name="wrist" type="pr2_mechanism_model/WristTransmission">'
                '<rightActuator name="r"/><leftActuator name="l"/>'
                '<flexJoint name="j2"/><rollJoint name="j3"/></transmission>')


def _actuated(path: Path, tcp_link: str):
    prepared = prepare_arm_file(path, tool_link=tcp_link)
    plant = MultibodyPlant(0.0)
    add = add_published_arm(plant, path, tcp_link=tcp_link)
    plant.Finalize()
    acts = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices(add.instance)]
    assert [a.joint().name() for a in acts] == prepared.arm_joints
    return [(a.joint().name(), a.default_gear_ratio()) for a in acts], prepared.notes


@pytest.mark.parametrize("transmissions", [
    _simple("j3", 50) + _simple("j1", 100) + _simple("j2", 80),       # out of order
    "",                                                               # none
    _simple("j1", 100) + DIFFERENTIAL,                                # a differential
], ids=["out-of-order", "none", "differential"])
def test_actuators_are_made_in_joint_order_whatever_the_file_declares(tmp_path, transmissions):
    path = _arm_urdf(tmp_path, transmissions)
    acts, notes = _actuated(path, "l3")
    assert [name for name, _ in acts] == ["j1", "j2", "j3"]
    text = " ".join(notes)
    if transmissions.startswith(_simple("j3", 50)):
        assert dict(acts) == {"j1": 100.0, "j2": 80.0, "j3": 50.0}     # gear data kept
        assert "another order: j3, j1, j2" in text
    elif not transmissions:
        assert "the file declares none" in text
    else:
        assert "WristTransmission: j2, j3" in text and "Drake does not model" in text


def test_an_automatic_chain_leaves_torso_and_gripper_joints_out_with_a_note(tmp_path):
    path = _arm_urdf(tmp_path, "")
    prepared = prepare_arm_file(path)
    assert prepared.arm_joints == ["j1", "j2", "j3"]
    note = next(n for n in prepared.notes if "left out" in n)
    assert "torso_joint" in note and "gripper_finger_joint" in note
    assert set(prepared.locked) >= {"torso_joint", "gripper_finger_joint"}


def _scenario(tmp_path: Path, urdf: Path, drives: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(textwrap.dedent(f"""
        [arm]
        file = "{urdf}"
        tcp_link = "l3"
        [drives]
        {drives}
        coulomb_nm = 0.5
        viscous_nm_s = 0.5
        max_accel_deg_s2 = 300.0
        [program]
        home_deg = [0, 30, 30]
        [[program.moves]]
        kind = "joint"
        to_deg = [20, 40, 20]
        """))
    return p


def test_the_scenario_route_runs_a_file_with_actuators_out_of_order(tmp_path):
    from drake_plant.testbed import build_testbed

    urdf = _arm_urdf(tmp_path, _simple("j3") + _simple("j1") + _simple("j2"))
    sc = load_scenario(_scenario(tmp_path, urdf, "torque_constant_nm_a = 10.0\n"
                                                 "current_limit_a = 20.0"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ArmFileNote)
        tb = build_testbed(sc)
    assert tb.joint_names == ["j1", "j2", "j3"]
    assert any("actuators made in joint order" in str(w.message) for w in caught)


def test_effort_limits_below_the_drives_give_way_to_the_drive_data_with_a_note(tmp_path):
    from drake_plant.testbed import load_arm

    urdf = _arm_urdf(tmp_path, "", effort=5.0)           # less than holding the arm needs
    sc = load_scenario(_scenario(tmp_path, urdf, "torque_constant_nm_a = 10.0\n"
                                                 "current_limit_a = 20.0"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ArmFileNote)
        arm = load_arm(sc)
    limits = [arm.plant.get_joint_actuator(a).effort_limit()
              for a in arm.plant.GetJointActuatorIndices(arm.instance)]
    assert limits == [math.inf] * 3              # Drake no longer clamps the drives' torque
    note = next(str(w.message) for w in caught if "effort limits" in str(w.message))
    assert "j2 5 < 200" in note and "the drives' limits apply" in note


def test_drives_that_cannot_hold_the_program_are_refused_naming_joint_torque_and_key(tmp_path):
    from drake_plant.testbed import build_testbed

    urdf = _arm_urdf(tmp_path, "")
    sc = load_scenario(_scenario(tmp_path, urdf, "torque_constant_nm_a = 1.0\n"
                                                 "current_limit_a = 2.0"))
    with pytest.raises(ScenarioError) as err:
        build_testbed(sc)
    msg = str(err.value)
    assert "[drives] current_limit_a: joint 'j2'" in msg and "N m" in msg
    assert "set current_limit_a >=" in msg and "\n" not in msg


# -- a user's diagram ------------------------------------------------------------------------
def _diagram_plant(urdf: Path, weld: bool = True, actuators: bool = True, order=None):
    from pydrake.math import RigidTransform

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 1e-3)
    (arm,) = Parser(plant).AddModels(str(urdf))
    if weld:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base", arm),
                         RigidTransform())
    for name in (order or ["torso_joint", "j1", "j2", "j3", "gripper_finger_joint"]) \
            if actuators else []:
        plant.AddJointActuator(f"a_{name}", plant.GetJointByName(name, arm), 100.0)
    plant.Finalize()
    return builder, plant, arm


def _controller(urdf: Path):
    controller = MultibodyPlant(1e-3)
    (c_arm,) = Parser(controller).AddModels(str(urdf))
    controller.WeldFrames(controller.world_frame(), controller.GetFrameByName("base", c_arm))
    for name in ["torso_joint", "j1", "j2", "j3", "gripper_finger_joint"]:
        controller.AddJointActuator(f"a_{name}", controller.GetJointByName(name, c_arm), 100.0)
    controller.Finalize()
    return controller


def _add_sensor(builder, plant, arm, urdf: Path):
    from pydrake.systems.primitives import ConstantVectorSource

    from vcs_fmu.drake import add_collision_sensor

    n = 5
    x = builder.AddSystem(ConstantVectorSource(np.zeros(2 * n)))
    vd = builder.AddSystem(ConstantVectorSource(np.zeros(n)))
    return add_collision_sensor(builder, plant, arm, torque_constant_nm_a=2.0,
                                reference=(x.get_output_port(), vd.get_output_port()),
                                internal_model=_controller(urdf), sensor="python")


@pytest.fixture
def urdf(tmp_path):
    return _arm_urdf(tmp_path, "")


def test_a_floating_base_is_refused_naming_the_base_and_the_weld(urdf):
    builder, plant, arm = _diagram_plant(urdf, weld=False)
    with pytest.raises(ValueError, match=r"floating base \('base' is welded to nothing.*"
                                         r"WeldFrames"):
        _add_sensor(builder, plant, arm, urdf)


def test_an_instance_without_actuators_is_refused_naming_the_actuators_not_the_model(urdf):
    builder, plant, arm = _diagram_plant(urdf, actuators=False)
    with pytest.raises(ValueError, match="has no actuators") as err:
        _add_sensor(builder, plant, arm, urdf)
    assert "internal_model" not in str(err.value)


def test_actuators_out_of_joint_order_are_measured_in_joint_order(urdf):
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.primitives import ConstantVectorSource

    order = ["j3", "torso_joint", "gripper_finger_joint", "j1", "j2"]
    builder, plant, arm = _diagram_plant(urdf, order=order)
    vcs = _add_sensor(builder, plant, arm, urdf)
    u = np.array([3.0, 1.0, 5.0, 2.0, 4.0])          # torques in the actuators' order
    src = builder.AddSystem(ConstantVectorSource(u))
    builder.Connect(src.get_output_port(), plant.get_actuation_input_port(arm))
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(0.003)
    ctx = vcs.measured_current.GetMyContextFromRoot(sim.get_context())
    measured = vcs.measured_current.get_measured_current_output_port().Eval(ctx)
    # joint order: torso_joint, j1, j2, j3, gripper_finger_joint; I = tau / 2 N m/A
    np.testing.assert_allclose(measured, np.array([1.0, 2.0, 4.0, 3.0, 5.0]) / 2.0)


def test_add_published_arm_prepares_the_panda_in_one_call_with_a_self_collision_filter():
    from importlib import metadata

    try:
        metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (pip install -e .[dev])")
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    arm = add_published_arm(
        plant, "package://example-robot-data/robots/panda_description/urdf/panda.urdf",
        packages={"example-robot-data":
                  "dist:example-robot-data/cmeel.prefix/share/example-robot-data"},
        scene_graph=scene_graph)
    plant.Finalize()
    assert arm.joints == [f"panda_joint{i}" for i in range(1, 8)]
    acts = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices(arm.instance)]
    assert [a.joint().name() for a in acts] == arm.joints
    assert plant.num_velocities() == 7 and not plant.GetFloatingBaseBodies()
    ctx = scene_graph.CreateDefaultContext()
    inspector = scene_graph.get_query_output_port().Eval(ctx).inspector()
    assert inspector.GetCollisionCandidates() == set()     # the arm alone: no pair to collide
    assert any("self-collision filter" in n for n in arm.notes)


def test_a_motor_side_torque_constant_without_gear_ratio_is_warned_in_one_line(urdf):
    from pydrake.systems.primitives import ConstantVectorSource

    from vcs_fmu.drake import SensorWiringWarning, add_collision_sensor

    builder, plant, arm = _diagram_plant(urdf)
    n = 5
    x = builder.AddSystem(ConstantVectorSource(np.zeros(2 * n)))
    vd = builder.AddSystem(ConstantVectorSource(np.zeros(n)))
    with pytest.warns(SensorWiringWarning, match=r"effort limit 100 N m is 1e\+03 A.*"
                                                 r"needs gear_ratio") as caught:
        add_collision_sensor(builder, plant, arm, torque_constant_nm_a=0.1,   # a motor's k_t
                             reference=(x.get_output_port(), vd.get_output_port()),
                             internal_model=_controller(urdf), sensor="python")
    assert len(caught) == 1 and "\n" not in str(caught[0].message)
    builder, plant, arm = _diagram_plant(urdf)
    x = builder.AddSystem(ConstantVectorSource(np.zeros(2 * n)))
    vd = builder.AddSystem(ConstantVectorSource(np.zeros(n)))
    with warnings.catch_warnings():
        warnings.simplefilter("error", SensorWiringWarning)
        add_collision_sensor(builder, plant, arm, torque_constant_nm_a=0.1, gear_ratio=100.0,
                             reference=(x.get_output_port(), vd.get_output_port()),
                             internal_model=_controller(urdf), sensor="python")
