"""Arm files as vendors publish them: packages, meshes Drake cannot read, a base welded to
world, materials defined twice, joints that are not the arm's, and the published UR5 and
Panda of example-robot-data run unmodified with a box hit."""

from __future__ import annotations

import json
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from drake_plant.packages import ArmFileError, package_folders, resolve_uri
from drake_plant.plant.arm_files import prepare_arm_file
from drake_plant.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def _stl_box(path: Path, size: float = 0.1) -> Path:
    import trimesh

    trimesh.creation.box(extents=[size, size, size]).export(str(path))
    return path


def _vendor_package(tmp_path: Path) -> Path:
    """A ROS-style package: package.xml, an URDF with package:// STL meshes, a weld to world,
    a material defined twice, a gripper with a prismatic finger that mimics another."""
    pkg = tmp_path / "my_arm_description"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    (pkg / "package.xml").write_text(
        "<package format='3'><name>my_arm_description</name></package>")
    _stl_box(pkg / "meshes" / "link.stl")
    link = textwrap.dedent("""
        <link name="{name}">
          <inertial><mass value="{mass}"/><origin xyz="0 0 0.1"/>
            <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
          <visual><geometry><mesh filename="package://my_arm_description/meshes/link.dae"/>
            </geometry><material name="grey"/></visual>
          <collision><geometry><mesh filename="package://my_arm_description/meshes/link.stl"/>
            </geometry></collision>
        </link>""")
    joints = []
    names = ["base", "l1", "l2", "l3", "finger_a", "finger_b"]
    body = "".join(link.format(name=n, mass=1.0) for n in names)
    for parent, child, kind, extra in [
            ("base", "l1", "revolute", ""), ("l1", "l2", "revolute", ""),
            ("l2", "l3", "revolute", ""), ("l3", "finger_a", "prismatic", ""),
            ("l3", "finger_b", "prismatic", '<mimic joint="j_finger_a"/>')]:
        joints.append(f"""
        <joint name="j_{child}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
          <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
          <limit effort="50" velocity="2" lower="-3" upper="3"/>{extra}
          <safety_controller k_velocity="1"/></joint>""")
    (pkg / "urdf" / "arm.urdf").write_text(textwrap.dedent(f"""
        <?xml version="1.0"?>
        <robot name="my_arm">
          <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
          <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
          <link name="world"/>
          <joint name="world_joint" type="fixed"><parent link="world"/><child link="base"/>
          </joint>
          {body}
          {"".join(joints)}
          <transmission name="t_finger"><joint name="j_finger_a"/></transmission>
        </robot>
        """).strip() + "\n")
    return pkg


def test_a_vendor_urdf_is_prepared_for_drake_and_parses(tmp_path, monkeypatch):
    monkeypatch.setenv("VCS_CACHE", str(tmp_path / "cache"))
    pkg = _vendor_package(tmp_path)
    with pytest.raises(RuntimeError):        # as published, Drake refuses it
        plant = MultibodyPlant(0.0)
        parser = Parser(plant)
        parser.package_map().Add("my_arm_description", str(pkg))
        parser.AddModels(str(pkg / "urdf" / "arm.urdf"))
        plant.WeldFrames(plant.world_frame(), plant.GetBodyByName("base").body_frame())
        plant.Finalize()
    prepared = prepare_arm_file(pkg / "urdf" / "arm.urdf", locked_joints=["j_finger_a"],
                                locked_positions_deg=[0.02])
    text = " ".join(prepared.notes)
    assert "welds 'base' to world" in text
    assert "grey" in text                               # the material defined twice
    assert "j_finger_a" in text and "j_finger_b" in text
    assert "1 collision meshes converted" not in text and "6 collision meshes" in text
    assert "6 visual meshes" in text
    assert prepared.arm_joints == ["j_l1", "j_l2", "j_l3"]
    assert prepared.locked == {"j_finger_a": 0.02, "j_finger_b": 0.0}   # prismatic: metres
    assert prepared.packages["my_arm_description"] == pkg.resolve()   # from package.xml
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    parser.package_map().Add("my_arm_description", str(pkg))
    (model,) = parser.AddModels(str(prepared.path))
    plant.WeldFrames(plant.world_frame(), plant.GetBodyByName("base").body_frame())
    plant.Finalize()
    assert plant.num_velocities() == 3
    # the locked finger sits where it was locked: 0.3 m above l3 plus 0.02 m along y
    ctx = plant.CreateDefaultContext()
    X_l3 = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName("l3"))
    X_f = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName("finger_a"))
    np.testing.assert_allclose(X_l3.inverse().multiply(X_f).translation(), [0, 0.02, 0.3],
                               atol=1e-12)
    # converted once: a second preparation reuses the cached meshes and copy
    meshes = sorted((tmp_path / "cache" / "arms" / "meshes").glob("*.obj"))
    assert len(meshes) == 1                             # one mesh content, one OBJ
    again = prepare_arm_file(pkg / "urdf" / "arm.urdf", locked_joints=["j_finger_a"],
                             locked_positions_deg=[0.02])
    assert again.path == prepared.path


def test_a_revolute_joint_held_fixed_turns_its_child(tmp_path, monkeypatch):
    monkeypatch.setenv("VCS_CACHE", str(tmp_path / "cache"))
    pkg = _vendor_package(tmp_path)
    prepared = prepare_arm_file(pkg / "urdf" / "arm.urdf", joints=["j_l1", "j_l2"],
                                locked_joints=["j_l3"], locked_positions_deg=[90.0])
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    parser.package_map().Add("my_arm_description", str(pkg))
    parser.AddModels(str(prepared.path))
    plant.WeldFrames(plant.world_frame(), plant.GetBodyByName("base").body_frame())
    plant.Finalize()
    assert plant.num_velocities() == 2
    ctx = plant.CreateDefaultContext()
    X = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName("l2")).inverse().multiply(
        plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName("l3")))
    np.testing.assert_allclose(X.rotation().matrix()[:, 0], [0, 0, -1], atol=1e-12)


def test_an_unknown_package_is_one_line_naming_it_and_how_to_give_it(tmp_path):
    with pytest.raises(ArmFileError) as e:
        resolve_uri("package://nowhere_pkg/urdf/a.urdf", tmp_path, {}, "s.toml: [arm] file")
    msg = str(e.value)
    assert "\n" not in msg and "'nowhere_pkg'" in msg and "[arm] packages" in msg
    with pytest.raises(ArmFileError, match="no installed distribution 'no-such-dist'"):
        package_folders({"x": "dist:no-such-dist/share"})
    with pytest.raises(ArmFileError, match="not found"):
        package_folders({"x": "missing_folder"}, tmp_path / "s.toml")


def test_packages_relative_to_the_scenario_and_inside_a_pip_distribution(tmp_path):
    pkg = _vendor_package(tmp_path)
    assert package_folders({"p": "my_arm_description"}, tmp_path / "s.toml") == {"p": pkg}
    folder = package_folders({"e": "dist:example-robot-data/cmeel.prefix/share/"
                                   "example-robot-data"})["e"]
    assert (folder / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf").is_file()


def test_a_scenario_names_a_missing_package_in_one_line(tmp_path):
    (tmp_path / "s.toml").write_text(
        'extends = "%s"\n[arm]\nfile = "package://nothere/urdf/a.urdf"\n'
        % (SCENARIOS / "ur5.toml"))
    with pytest.raises(ScenarioError) as e:
        load_scenario(tmp_path / "s.toml")
    assert "'nothere'" in str(e.value) and "\n" not in str(e.value)


def test_a_bad_arm_joint_name_is_refused_with_the_file_s_joints(tmp_path):
    pkg = _vendor_package(tmp_path)
    with pytest.raises(ArmFileError, match="no joint 'j_l9'.*j_l1"):
        prepare_arm_file(pkg / "urdf" / "arm.urdf", joints=["j_l1", "j_l9"])
    with pytest.raises(ArmFileError, match="is one of the arm's joints"):
        prepare_arm_file(pkg / "urdf" / "arm.urdf", locked_joints=["j_l2"])


@pytest.mark.slow
@pytest.mark.parametrize(("name", "n_joints"), [("ur5", 6), ("panda", 7)])
def test_published_arms_run_unmodified_and_detect_the_box(name, n_joints, tmp_path):
    """The example-robot-data UR5 and Panda through vcs simulate with default sensor
    parameters: the box hit is detected, no false alarm."""
    from vcs_cli import main

    out = tmp_path / name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["simulate", str(SCENARIOS / f"{name}.toml"), "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert len(result["sensor_params"]["coll_bias0"]) == n_joints
    assert [c["detected"] for c in result["collisions"]] == [True]
    assert result["collisions"][0]["detection_delay"] < 0.05
    assert result["false_alarms"] == []
    assert len(list(out.glob("joint*.png"))) == n_joints


@pytest.mark.parametrize(("file", "tcp_link", "arm_joints"), [
    ("xarm_description/urdf/xarm7.urdf", "link7", [f"joint{i}" for i in range(1, 8)]),
    ("z1_description/urdf/z1.urdf", "link06", [f"joint{i}" for i in range(1, 7)]),
    ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector",
     [f"j2s6s200_joint_{i}" for i in range(1, 7)]),
    ("ur_description/urdf/ur10_robot.urdf", "tool0",
     ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
      "wrist_2_joint", "wrist_3_joint"]),
])
def test_other_published_arms_load_by_scenario_alone(file, tcp_link, arm_joints, tmp_path):
    """xArm7 (a weld to world), Z1 (a revolute gripper joint), Kinova (DAE collision meshes,
    continuous joints), UR10: the arm's joints, nothing else movable."""
    from drake_plant.plant.arm import add_arm
    from drake_plant.plant.arm import arm_joints as joints_of

    (tmp_path / "s.toml").write_text(textwrap.dedent(f"""
        extends = "{SCENARIOS / 'ur5.toml'}"
        [arm]
        file = "package://example-robot-data/robots/{file}"
        tcp_link = "{tcp_link}"
        [drives]
        rotor_inertia_kg_m2 = 1e-5
        torque_constant_nm_a = 10.0
        current_limit_a = 10.0
        coulomb_nm = 1.0
        viscous_nm_s = 1.0
        max_accel_deg_s2 = 400.0
        """))
    sc = load_scenario(tmp_path / "s.toml")
    plant = MultibodyPlant(0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        instance = add_arm(plant, sc)
    plant.Finalize()
    assert [j.name() for j in joints_of(plant, instance)] == arm_joints
    assert plant.num_velocities() == len(arm_joints)
    assert plant.num_actuators() == len(arm_joints)


def test_the_same_file_in_two_folders_uses_each_folder_s_meshes(tmp_path, monkeypatch):
    """A prepared copy names relative meshes by absolute path: the same file in another
    folder (a new test folder, a moved checkout) is prepared anew, never pointed at the
    first folder's meshes."""
    import trimesh

    monkeypatch.setenv("VCS_CACHE", str(tmp_path / "cache"))
    urdf = textwrap.dedent("""
        <?xml version="1.0"?>
        <robot name="r"><link name="world"/>
          <joint name="w" type="fixed"><parent link="world"/><child link="base"/></joint>
          <link name="base"><collision><geometry><mesh filename="cap.obj"/></geometry>
          </collision></link>
          <link name="l1"><inertial><mass value="1"/>
            <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
          </link>
          <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
            <axis xyz="0 0 1"/><limit effort="1" velocity="1" lower="-1" upper="1"/></joint>
        </robot>""").strip() + "\n"
    paths = []
    for name in ("a", "b"):
        folder = tmp_path / name
        folder.mkdir()
        trimesh.creation.box(extents=[0.1, 0.1, 0.1]).export(str(folder / "cap.obj"))
        (folder / "arm.urdf").write_text(urdf)
        paths.append(prepare_arm_file(folder / "arm.urdf").path)
    assert paths[0] != paths[1]
    assert str(tmp_path / "b" / "cap.obj") in paths[1].read_text()
    assert str(tmp_path / "a") not in paths[1].read_text()
