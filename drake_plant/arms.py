"""A published arm file in a user's own Drake diagram, in one call.

Arm files as robot vendors publish them (ROS description packages, ``example-robot-data``)
need more than ``Parser(plant).AddModels(file)`` before the collision sensor can be right
on them. :func:`add_published_arm` does all of it, before ``plant.Finalize()``:

- **packages**: ``package://NAME/...`` resolved through ``packages`` (name -> folder,
  ``dist:DISTRIBUTION/PATH`` for a pip-installed one), the ``package.xml`` files upward
  from the file and ``ROS_PACKAGE_PATH`` (:mod:`drake_plant.packages`);
- **meshes** Drake cannot read for collision (STL, DAE) converted to OBJ once, in a cache;
  a weld of the base to ``world`` in the file removed (``X_WB`` places the base);
  materials defined twice kept once (:mod:`drake_plant.plant.arm_files`);
- **locked joints**: every movable joint that is not the arm's (fingers, a torso lift, a
  head, the other arm) made fixed, at ``locked_positions`` or 0; the arm is ``joints``,
  else the revolute chain to ``tcp_link``, else the longest one without its torso-like
  start and gripper-like end;
- **actuators**: one per arm joint, in joint order, whatever the file declares (none, out
  of order, a differential transmission Drake ignores), gear ratio and rotor inertia kept
  from the file's simple transmissions; effort limits from the file's ``<limit effort>``
  (Drake clamps actuation at them silently: ``effort_limits=False`` lifts them when the
  drives' own limits are modelled elsewhere);
- **the base welded** to the world at ``X_WB``;
- **the self-collision filter**: no contact between the arm's own bodies (a published
  file's collision meshes often overlap at the joints and around a torso; without the
  filter the arm can jam against itself with kN of contact force).

What it assumes: one arm per call (call it once per arm of a two-arm robot, each with
its ``joints``), a fixed base, one-dof joints; the plant registered with a SceneGraph for
the filter (``AddMultibodyPlantSceneGraph``; a plant without one, the controller's, gets
no filter and needs none). The same call on the controller's own plant gives the arm
alone, with the same joints, for ``InverseDynamicsController`` and the sensor's internal
model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.tree import JointIndex

from drake_plant.packages import ArmFileError, package_folders
from drake_plant.plant.arm_files import PreparedArm, prepare_arm_file

__all__ = ["PublishedArm", "add_published_arm"]


@dataclass
class PublishedArm:
    """What :func:`add_published_arm` added: the model instance, the arm's joints (joint
    order), the base body, the notes on what was changed and the prepared file."""

    instance: object
    joints: list[str]
    base: str
    prepared: PreparedArm
    notes: list[str] = field(default_factory=list)


def _root_body(plant, instance):
    children = set()
    for ji in plant.GetJointIndices(instance):
        children.add(plant.get_joint(JointIndex(int(ji))).child_body().index())
    for b in plant.GetBodyIndices(instance):
        if b not in children:
            return plant.get_body(b)
    return plant.get_body(plant.GetBodyIndices(instance)[0])


def add_published_arm(plant, file: str | Path, *, packages: dict | None = None,
                      X_WB: RigidTransform | None = None, joints: list[str] | None = None,
                      tcp_link: str | None = None, locked_joints: list[str] | None = None,
                      locked_positions: list[float] | None = None,
                      effort_limits: bool = True, scene_graph=None,
                      model_name: str | None = None) -> PublishedArm:
    """Parse a published arm file into ``plant`` (not finalized), ready for the sensor.

    Parameters
    ----------
    plant : MultibodyPlant
        Not finalized.
    file : path or str
        The URDF (or SDFormat), or a ``package://`` URI resolved through ``packages``.
    packages : dict, optional
        Package name -> folder (absolute, or ``dist:DISTRIBUTION/PATH``).
    X_WB : RigidTransform, optional
        Pose of the arm's base in the world (default: the origin).
    joints, tcp_link, locked_joints, locked_positions : optional
        Which joints are the arm's and where the others are held (degrees, metres for a
        prismatic joint); see the module docstring.
    effort_limits : bool
        Keep the file's effort limits (default) or lift them (infinite).
    scene_graph : SceneGraph, optional
        The plant's scene graph, for the self-collision filter; required when the plant is
        registered with one.
    model_name : str, optional
        The model instance's name (default: the file's), so that two arms of one file can
        be added.

    Returns
    -------
    PublishedArm

    Raises
    ------
    ValueError
        (:class:`~drake_plant.packages.ArmFileError`) A package not known, a joint name not
        in the file, no arm chain; the message names the file and what to give. No
        ``scene_graph`` for a plant that has one.
    """
    folders = package_folders(packages)
    text = str(file)
    if text.startswith("package://"):
        from drake_plant.packages import resolve_uri

        file = resolve_uri(text, Path.cwd(), folders, "add_published_arm file")
    file = Path(file)
    if not file.is_file():
        raise ArmFileError(f"add_published_arm: {str(file)!r}: no such arm file")
    positions = list(locked_positions) if locked_positions is not None else None
    prepared = prepare_arm_file(file, folders, joints=joints, locked_joints=locked_joints,
                                locked_positions_deg=positions, tool_link=tcp_link,
                                where="add_published_arm")
    parser = Parser(plant, model_name) if model_name else Parser(plant)
    for name, folder in prepared.packages.items():
        if not parser.package_map().Contains(name):
            parser.package_map().Add(name, str(folder))
    try:
        models = parser.AddModels(str(prepared.path))
    except RuntimeError as exc:
        raise ArmFileError(f"{file}: Drake could not parse the arm file: "
                           f"{str(exc).splitlines()[0]}") from None
    if len(models) != 1:
        raise ArmFileError(f"{file}: must hold exactly one model, found {len(models)}")
    instance = models[0]
    base = _root_body(plant, instance)
    plant.WeldFrames(plant.world_frame(), base.body_frame(), X_WB or RigidTransform())

    # actuators: one per arm joint, in joint order (the prepared file declares none
    # out of order); gear data of the transmissions it no longer holds
    have = {plant.get_joint_actuator(a).joint().name(): plant.get_joint_actuator(a)
            for a in plant.GetJointActuatorIndices()
            if plant.get_joint_actuator(a).model_instance() == instance}
    for name in prepared.arm_joints:
        joint = plant.GetJointByName(name, instance)
        act = have.get(name)
        if act is None:
            act = plant.AddJointActuator(f"{name}_actuator", joint,
                                         prepared.effort.get(name, math.inf))
        gear = prepared.gear.get(name, {})
        if "gear_ratio" in gear:
            act.set_default_gear_ratio(gear["gear_ratio"])
        if "rotor_inertia" in gear:
            act.set_default_rotor_inertia(gear["rotor_inertia"])
        if not effort_limits:
            act.set_effort_limit(math.inf)

    notes = list(prepared.notes)
    geometries = [g for b in plant.GetBodyIndices(instance)
                  for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
    if geometries and plant.geometry_source_is_registered():
        if scene_graph is None:
            raise ValueError("add_published_arm: pass scene_graph= (the plant's, as "
                             "AddMultibodyPlantSceneGraph returns it): the arm needs its "
                             "self-collision filter")
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(GeometrySet(geometries)))
        notes.append(f"no contact between the arm's own {len(geometries)} collision "
                     f"geometries (self-collision filter)")
    return PublishedArm(instance, list(prepared.arm_joints), base.name(), prepared, notes)
