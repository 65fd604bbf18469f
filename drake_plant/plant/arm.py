"""The arm: its model file in a MultibodyPlant, and the drive data of each joint.

Drake reads the kinematics, masses, joint limits, gear ratios and rotor
inertias from the URDF/SDFormat file. The data Drake has no tag for (torque
constant K_I of eq. (2), current limit, friction, acceleration limit) come
from ``<vcs:drive joint="..." .../>`` elements in the same file, and
``[drives]`` of the scenario overrides or completes them; an arm file without
them (any other robot) runs when the scenario gives them.

Arm files as vendors write them (ROS-Industrial, manufacturers' description
packages) run as they are: massless links on fixed joints (``base_link_inertia``,
``flange``, ``tool0``), mesh geometry, and ``<transmission>`` blocks of either
style. Drake ignores ``<mechanicalReduction>`` (it warns); we read it as the
gear ratio when the file has no ``drake:gear_ratio``, and ``[drives]
gear_ratio`` / ``rotor_inertia_kg_m2`` override both. Precedence, for every
drive quantity: the scenario, then the file.

Elastic joints: ``gear_stiffness_nm_rad`` and ``gear_damping_nm_s_rad`` (from
``[drives]`` or ``<vcs:drive gear_stiffness_nm_rad=... gear_damping_nm_s_rad=...>``)
couple the motor side to the link; absent or 0 on every joint is a rigid
gearbox (see :mod:`drake_plant.plant.drives`).
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointIndex, RevoluteJoint

from drake_plant.packages import ArmFileError
from drake_plant.plant.arm_files import prepare_arm_file
from drake_plant.scenario import Scenario, ScenarioError, per_joint

__all__ = ["DriveData", "add_arm", "arm_joints", "deg", "drive_data", "read_drive_elements",
           "tcp_frame_and_offset"]

_DRIVE_ATTRS = {
    "torque_constant": "torque_constant_nm_a",
    "current_limit": "current_limit_a",
    "coulomb_nm": "coulomb_nm",
    "viscous_nm_s": "viscous_nm_s",
    "max_accel_deg_s2": "max_accel_deg_s2",
}
#: Optional drive attributes (absent everywhere: 0, a rigid gearbox).
_OPTIONAL_ATTRS = {
    "gear_stiffness_nm_rad": "gear_stiffness_nm_rad",
    "gear_damping_nm_s_rad": "gear_damping_nm_s_rad",
}


@dataclass
class DriveData:
    """Per-joint drive constants, arrays of length n (joint order of the plant).

    Attributes
    ----------
    torque_constant_nm_a : ndarray
        K_I, joint torque per motor current, in Nm/A (eq. 2).
    current_limit_a : ndarray
        Peak current the drive delivers, in A.
    coulomb_nm, viscous_nm_s : ndarray
        Coulomb friction in Nm and viscous friction in Nm s/rad, at the
        joint, warm.
    max_accel_rad_s2, max_vel_rad_s : ndarray
        Planner limits, in rad/s^2 and rad/s.
    lower_rad, upper_rad : ndarray
        Joint position limits, in rad.
    gear_ratio, rotor_inertia_kg_m2 : ndarray
        From the scenario or the model file (Drake adds N^2 J_r to M(q) of a
        rigid arm; an elastic one carries it on the motor side instead).
    gear_stiffness_nm_rad, gear_damping_nm_s_rad : ndarray
        Torsional stiffness and damping of the gearbox, link side (0: rigid).
    """

    torque_constant_nm_a: np.ndarray
    current_limit_a: np.ndarray
    coulomb_nm: np.ndarray
    viscous_nm_s: np.ndarray
    max_accel_rad_s2: np.ndarray
    max_vel_rad_s: np.ndarray
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    gear_ratio: np.ndarray
    rotor_inertia_kg_m2: np.ndarray
    gear_stiffness_nm_rad: np.ndarray = None
    gear_damping_nm_s_rad: np.ndarray = None

    def __post_init__(self):
        n = len(self.torque_constant_nm_a)
        if self.gear_stiffness_nm_rad is None:
            self.gear_stiffness_nm_rad = np.zeros(n)
        if self.gear_damping_nm_s_rad is None:
            self.gear_damping_nm_s_rad = np.zeros(n)

    @property
    def elastic(self) -> bool:
        """True if any joint has a gearbox stiffness > 0 (joints with 0 stay rigid)."""
        return bool(np.any(self.gear_stiffness_nm_rad > 0))

    @property
    def reflected_inertia_kg_m2(self) -> np.ndarray:
        """Rotor inertia reflected to the joint, N^2 J_r, in kg m^2."""
        return self.gear_ratio ** 2 * self.rotor_inertia_kg_m2


def read_drive_elements(path: Path) -> dict[str, dict[str, float]]:
    """The ``<vcs:drive>`` elements of a model file, by joint name."""
    out: dict[str, dict[str, float]] = {}
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ScenarioError(f"{path}: not a valid XML model file: {exc}") from None
    for el in root.iter():
        if isinstance(el.tag, str) and el.tag.endswith("}drive") and "joint" in el.attrib:
            vals = {}
            for k, v in el.attrib.items():
                if k in _DRIVE_ATTRS or k in _OPTIONAL_ATTRS:
                    try:
                        vals[_DRIVE_ATTRS.get(k) or _OPTIONAL_ATTRS[k]] = float(v)
                    except ValueError:
                        raise ScenarioError(f"{path}: vcs:drive joint={el.attrib['joint']!r} "
                                            f"{k}: not a number: {v!r}") from None
            out[el.attrib["joint"]] = vals
    return out


def read_mechanical_reductions(path: Path) -> dict[str, float]:
    """Gear ratios from ``<mechanicalReduction>`` of a URDF's transmissions, by joint.

    Both styles: ``<transmission><joint name=.../><actuator><mechanicalReduction>``
    (ros_control) and ``<transmission type=...><joint/><actuator/><mechanicalReduction>``
    (the older one, the element directly in the transmission).
    """
    out: dict[str, float] = {}
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError:
        return out
    for tr in root.iter("transmission"):
        joint = tr.find("joint")
        if joint is None or "name" not in joint.attrib:
            continue
        el = tr.find("actuator/mechanicalReduction")
        if el is None:
            el = tr.find("mechanicalReduction")
        if el is None or el.text is None:
            continue
        try:
            out[joint.attrib["name"]] = float(el.text)
        except ValueError:
            raise ScenarioError(f"{path}: transmission of joint {joint.attrib['name']!r}: "
                                f"mechanicalReduction is not a number: {el.text!r}") from None
    return out


def _joints_in_chain_order(plant: MultibodyPlant, instance) -> list:
    """The one-dof joints of ``instance`` before Finalize, ordered from the base out
    (by the depth of their child link; plant velocity order for a serial arm)."""
    joints = [plant.get_joint(JointIndex(int(ji))) for ji in plant.GetJointIndices(instance)]
    parent_of = {j.child_body().index(): j.parent_body().index() for j in joints}

    def depth(body_index) -> int:
        d = 0
        while body_index in parent_of and d < 10_000:
            body_index = parent_of[body_index]
            d += 1
        return d
    one_dof = [j for j in joints if j.num_velocities() == 1]
    return sorted(one_dof, key=lambda j: depth(j.child_body().index()))


def _set_gear_data(plant: MultibodyPlant, instance, scenario: Scenario,
                   file_gear: dict[str, dict[str, float]] | None = None) -> None:
    """Gear ratios and rotor inertias of the arm's actuators before Finalize:
    ``[drives]`` first, then the file's ``drake:`` tags (``file_gear``: those of
    transmissions the prepared copy no longer holds), then ``mechanicalReduction``."""
    file_gear = file_gear or {}
    path = scenario.arm_path
    joints = _joints_in_chain_order(plant, instance)
    acts = {}
    for a in plant.GetJointActuatorIndices():      # (no-argument overload before Finalize)
        act = plant.get_joint_actuator(a)
        if act.model_instance() == instance:
            acts[act.joint().name()] = act
    d = scenario.drives
    where = f"{scenario.path}: [drives]"
    n = len(joints)
    ratios = None if d.gear_ratio is None else per_joint(f"{where} gear_ratio", d.gear_ratio, n)
    rotors = None if d.rotor_inertia_kg_m2 is None else per_joint(
        f"{where} rotor_inertia_kg_m2", d.rotor_inertia_kg_m2, n)
    reductions = read_mechanical_reductions(path) if ratios is None else {}
    for i, j in enumerate(joints):
        act = acts.get(j.name())
        if act is None:
            continue
        kept = file_gear.get(j.name(), {})
        if ratios is not None:
            act.set_default_gear_ratio(ratios[i])
        elif "gear_ratio" in kept:
            act.set_default_gear_ratio(kept["gear_ratio"])
        elif act.default_gear_ratio() == 1.0 and j.name() in reductions:
            act.set_default_gear_ratio(reductions[j.name()])
        if rotors is not None:
            act.set_default_rotor_inertia(rotors[i])
        elif "rotor_inertia" in kept:
            act.set_default_rotor_inertia(kept["rotor_inertia"])


class ArmFileNote(UserWarning):
    """What was changed to load a vendor's arm file (:mod:`drake_plant.plant.arm_files`)."""


def prepare_scenario_arm(scenario: Scenario):
    """The scenario's arm file made loadable
    (:func:`~drake_plant.plant.arm_files.prepare_arm_file`), each note issued once as an
    :class:`ArmFileNote` warning."""
    a = scenario.arm
    where = f"{scenario.path}: [arm]"
    positions = a.locked_positions_deg
    if positions is not None and not isinstance(positions, list):
        positions = [positions] * len(a.locked_joints or [])
    for key in ("joints", "locked_joints"):
        value = getattr(a, key)
        if value is not None and not all(isinstance(v, str) and v for v in value):
            raise ScenarioError(f"{where} {key}: must be a list of joint names, got {value!r}")
    try:
        prepared = prepare_arm_file(scenario.arm_path, scenario.arm_packages, joints=a.joints,
                                    locked_joints=a.locked_joints,
                                    locked_positions_deg=positions, tool_link=a.tcp_link,
                                    where=where)
    except ArmFileError as exc:
        raise ScenarioError(str(exc)) from None
    for note in prepared.notes:
        warnings.warn(f"{prepared.source.name}: {note}", ArmFileNote, stacklevel=3)
    return prepared


def add_arm(plant: MultibodyPlant, scenario: Scenario):
    """Parse the scenario's arm file into ``plant`` and weld its base.

    Vendor files are loaded as published (:mod:`drake_plant.plant.arm_files`): their
    packages resolved, meshes Drake cannot read converted, a weld to ``world`` replaced by
    the scenario's base pose, joints that are not the arm's held fixed; an arm joint with
    no actuator in the file gets one (its effort limit from the file).

    Returns
    -------
    model_instance : ModelInstanceIndex
    """
    prepared = prepare_scenario_arm(scenario)
    path = prepared.path
    parser = Parser(plant, "arm")
    for name, folder in prepared.packages.items():
        if not parser.package_map().Contains(name):
            parser.package_map().Add(name, str(folder))
    try:
        models = parser.AddModels(str(path))
    except RuntimeError as exc:
        raise ScenarioError(f"{prepared.source}: Drake could not parse the arm file: "
                            f"{str(exc).splitlines()[0]}") from None
    if len(models) != 1:
        raise ScenarioError(f"{prepared.source}: must hold exactly one model, "
                            f"found {len(models)}")
    instance = models[0]
    bodies = plant.GetBodyIndices(instance)
    base = plant.get_body(bodies[0])
    X = RigidTransform(np.array(scenario.arm.base_xyz_m))
    plant.WeldFrames(plant.world_frame(), base.body_frame(), X)
    _add_missing_actuators(plant, instance, prepared.effort)
    _set_gear_data(plant, instance, scenario, prepared.gear)
    _drive_limits_win(plant, instance, scenario, prepared.source.name)
    return instance


def _drive_values(scenario: Scenario, joints: list[str]) -> dict[str, np.ndarray] | None:
    """Torque constant, current limit and friction per joint from ``[drives]`` and the
    file's ``<vcs:drive>`` (None when a value is missing: :func:`drive_data` says which)."""
    file_drives = read_drive_elements(scenario.arm_path)
    d = scenario.drives
    out = {}
    for key in ("torque_constant_nm_a", "current_limit_a", "coulomb_nm", "viscous_nm_s"):
        given = getattr(d, key)
        if given is not None:
            if isinstance(given, list) and len(given) != len(joints):
                return None
            out[key] = np.array(per_joint("", given, len(joints)))
            continue
        col = [file_drives.get(j, {}).get(key) for j in joints]
        if any(v is None for v in col):
            return None
        out[key] = np.array(col, float)
    return out


def _drive_limits_win(plant: MultibodyPlant, instance, scenario: Scenario, file_name: str) -> None:
    """The drives' limits (current limit x torque constant) are the arm's: an effort limit
    of the file that Drake would clamp the drives' torque at is lifted, with a note when it
    is below what the scenario's drives deliver (Drake clamps actuation silently)."""
    joints = _joints_in_chain_order(plant, instance)
    names = [j.name() for j in joints]
    values = _drive_values(scenario, names)
    if values is None:
        return
    acts = {}
    for a in plant.GetJointActuatorIndices():      # (no-argument overload before Finalize)
        act = plant.get_joint_actuator(a)
        if act.model_instance() == instance:
            acts[act.joint().name()] = act
    w = max(1.0, scenario.drives.warmup_factor_start)
    lifted = []
    for i, j in enumerate(joints):
        act = acts.get(j.name())
        if act is None:
            continue
        drive = values["torque_constant_nm_a"][i] * values["current_limit_a"][i]
        vmax = j.velocity_upper_limits()[0] if math.isfinite(
            j.velocity_upper_limits()[0]) else 10.0
        bound = drive + w * (values["coulomb_nm"][i] + values["viscous_nm_s"][i] * abs(vmax))
        limit = act.effort_limit()
        if limit < bound:
            act.set_effort_limit(math.inf)
            if limit < drive:
                lifted.append(f"{j.name()} {limit:g} < {drive:.3g}")
    if lifted:
        warnings.warn(f"{file_name}: effort limits below what the scenario's drives deliver "
                      f"([drives] current_limit_a x torque_constant_nm_a, N m): "
                      f"{', '.join(lifted)}; the drives' limits apply", ArmFileNote,
                      stacklevel=3)


def _add_missing_actuators(plant: MultibodyPlant, instance, effort: dict[str, float]) -> None:
    """An actuator for each one-dof joint of the arm that the file gives none."""
    have = {plant.get_joint_actuator(a).joint().name()
            for a in plant.GetJointActuatorIndices()       # (no-argument overload: not final)
            if plant.get_joint_actuator(a).model_instance() == instance}
    for j in _joints_in_chain_order(plant, instance):
        if j.name() not in have:
            plant.AddJointActuator(f"{j.name()}_actuator", j, effort.get(j.name(), math.inf))


def arm_joints(plant: MultibodyPlant, instance) -> list[RevoluteJoint]:
    """The actuated one-dof joints of the arm, in plant velocity order."""
    joints = []
    for ji in plant.GetJointIndices(instance):
        j = plant.get_joint(JointIndex(int(ji)))
        if j.num_velocities() == 1:
            joints.append(j)
    joints.sort(key=lambda j: j.velocity_start())
    return joints


def drive_data(plant: MultibodyPlant, instance, scenario: Scenario) -> DriveData:
    """Collect the drive constants per joint from the model file and the scenario.

    The scenario's ``[drives]`` values win over the file's ``<vcs:drive>``.
    A quantity given by neither raises ``ValueError`` naming the key.
    """
    joints = arm_joints(plant, instance)
    n = len(joints)
    file_drives = read_drive_elements(scenario.arm_path)
    d = scenario.drives
    where = f"{scenario.path}: [drives]"
    values = {}
    missing: dict[str, list[str]] = {}
    for key in _DRIVE_ATTRS.values():
        if getattr(d, key) is not None:
            values[key] = np.array(per_joint(f"{where} {key}", getattr(d, key), n))
            continue
        col = [file_drives.get(j.name(), {}).get(key) for j in joints]
        if any(v is None for v in col):
            missing[key] = [j.name() for j, v in zip(joints, col, strict=True) if v is None]
            continue
        values[key] = np.array(col)
    if missing:
        raise ScenarioError(_missing_drive_data(scenario, plant, instance, joints, missing))
    for key in _OPTIONAL_ATTRS.values():
        if getattr(d, key) is not None:
            values[key] = np.array(per_joint(f"{where} {key}", getattr(d, key), n))
        else:
            values[key] = np.array([file_drives.get(j.name(), {}).get(key, 0.0) for j in joints])
    actuators = {plant.get_joint_actuator(a).joint().name(): plant.get_joint_actuator(a)
                 for a in plant.GetJointActuatorIndices(instance)}
    missing = [j.name() for j in joints if j.name() not in actuators]
    if missing:
        raise ScenarioError(f"{scenario.arm_path}: joint {missing[0]!r} has no actuator "
                            f"(give it a nonzero effort limit / transmission)")
    vel = np.array([j.velocity_upper_limits()[0] for j in joints])
    if not np.all(np.isfinite(vel)) or np.any(vel <= 0):
        raise ScenarioError(f"{scenario.arm_path}: every joint needs a velocity limit")
    return DriveData(
        torque_constant_nm_a=values["torque_constant_nm_a"],
        current_limit_a=values["current_limit_a"],
        coulomb_nm=values["coulomb_nm"],
        viscous_nm_s=values["viscous_nm_s"],
        max_accel_rad_s2=np.radians(values["max_accel_deg_s2"]),
        max_vel_rad_s=vel,
        lower_rad=np.array([j.position_lower_limits()[0] for j in joints]),
        upper_rad=np.array([j.position_upper_limits()[0] for j in joints]),
        gear_ratio=np.array([actuators[j.name()].default_gear_ratio() for j in joints]),
        rotor_inertia_kg_m2=np.array([actuators[j.name()].default_rotor_inertia()
                                      for j in joints]),
        gear_stiffness_nm_rad=values["gear_stiffness_nm_rad"],
        gear_damping_nm_s_rad=values["gear_damping_nm_s_rad"],
    )


#: What each drive key is, for the block a missing-data message offers.
_DRIVE_HELP = {
    "torque_constant_nm_a": "K_I, joint side: motor Kt x gear ratio, N m/A",
    "current_limit_a": "peak current of the drive, A",
    "coulomb_nm": "Coulomb friction at the joint, N m",
    "viscous_nm_s": "viscous friction at the joint, N m s/rad",
    "max_accel_deg_s2": "planner's acceleration limit, deg/s^2",
}


def _missing_drive_data(scenario: Scenario, plant: MultibodyPlant, instance, joints: list,
                        missing: dict[str, list[str]]) -> str:
    """One message for every drive key the scenario and the file leave out, with a
    ``[drives]`` block to paste: placeholders scaled from the file's effort and velocity
    limits (a drive of 10 A that delivers the effort limit, friction 2 % and 1 % of it,
    the acceleration that reaches the speed limit in 0.25 s), to replace with the
    drives' data."""
    names = [j.name() for j in joints]
    limits = {plant.get_joint_actuator(a).joint().name(): plant.get_joint_actuator(a)
              .effort_limit() for a in plant.GetJointActuatorIndices(instance)}
    effort = np.array([limits.get(n, math.inf) for n in names])
    effort = np.where(np.isfinite(effort) & (effort > 0), effort, 100.0)
    vel = np.array([j.velocity_upper_limits()[0] for j in joints])
    vel = np.where(np.isfinite(vel) & (vel > 0), vel, math.pi)
    guess = {"current_limit_a": np.full(len(joints), 10.0),
             "torque_constant_nm_a": effort / 10.0,
             "coulomb_nm": 0.02 * effort, "viscous_nm_s": 0.01 * effort,
             "max_accel_deg_s2": np.degrees(vel) / 0.25}

    def fmt(v: np.ndarray) -> str:
        return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"

    lines = [f"{key} = {fmt(guess[key])}   # {_DRIVE_HELP[key]}" for key in _DRIVE_ATTRS.values()
             if key in missing]
    what = "; ".join(f"{key} ({'every joint' if len(js) == len(names) else ', '.join(js)})"
                     for key, js in missing.items())
    return (f"{scenario.path}: [drives]: the arm file {scenario.arm_path.name} gives no "
            f"drive data for {what}: give them in the scenario, one value per joint "
            f"({', '.join(names)}); a block to paste, placeholders from the file's effort "
            f"and velocity limits, to replace with the drives' data:\n[drives]\n"
            + "\n".join(lines))


def tcp_frame_and_offset(plant: MultibodyPlant, instance, scenario: Scenario):
    """The tool frame (a body frame of the arm) and the TCP offset in it, in m.

    Without ``[arm] tcp_link``: the link the last arm joint moves, and on from it the
    links welded one after the other (a flange, a tool frame) while there is only one."""
    name = scenario.arm.tcp_link
    if name is None:
        body = _end_of_chain(plant, instance)
    else:
        if not plant.HasBodyNamed(name, instance):
            raise ScenarioError(f"{scenario.path}: [arm] tcp_link: no link {name!r} in "
                                f"{scenario.arm_path.name}")
        body = plant.GetBodyByName(name, instance)
    return body.body_frame(), np.array(scenario.arm.tcp_offset_m)


def _end_of_chain(plant: MultibodyPlant, instance):
    """The link at the end of the arm's chain (see :func:`tcp_frame_and_offset`)."""
    joints = [plant.get_joint(JointIndex(int(ji))) for ji in plant.GetJointIndices(instance)]
    arm = arm_joints(plant, instance)
    if not arm:
        return plant.get_body(plant.GetBodyIndices(instance)[-1])
    body = arm[-1].child_body()
    for _ in range(len(joints)):
        welded = [j for j in joints if j.parent_body().index() == body.index()
                  and j.num_velocities() == 0]
        if len(welded) != 1:
            break
        body = welded[0].child_body()
    return body


def deg(values) -> np.ndarray:
    """Degrees to radians for a list."""
    return np.array([math.radians(v) for v in values])
