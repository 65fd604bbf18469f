"""Elastic joints: a motor-side rotor per joint, tied to its link by the gearbox spring.

Per elastic joint i (``gear_stiffness_nm_rad`` k_i > 0), the testbed plant gets,
in a model instance of its own (``rotors``):

- a rotor body on the joint's parent link, turning about the joint's axis on a
  revolute joint of its own, with the reflected rotor inertia J_m = N^2 J_r
  about that axis (in joint units: the rotor angle theta is the motor angle
  divided by the gear ratio N). Its transverse inertia is J_m / 2 (a thin disc,
  the least a rigid body with J_m about one axis may have) and its mass 1 g
  on the axis (no gravity torque). The arm's actuator of that joint then has
  no rotor inertia: N^2 J_r is on the rotor, not also in the link's M(q).
- an actuator on the rotor joint: the drive's torque K_I I_motor minus the
  friction, which sits here, on the motor side of the compliance (the friction
  of a geared joint is mostly in the reducer's input stage and the motor
  bearings).
- the gearbox: a compliant distance constraint between a point of the rotor
  and a point of the link, both at radius r from the axis and 90 deg apart.
  Its length changes by r cos(45 deg) (q - theta) for small twists, so a
  spring k_d = 2 k / r^2 and damper c_d = 2 c / r^2 along it is the torsional
  spring-damper tau = k (theta - q) + c (theta' - q') on the joint (the
  twist of a gearbox is milliradians: the linearisation error is of the
  order of the twist squared). Drake's discrete SAP solver integrates
  constraints implicitly, together with the contacts: one momentum-conserving
  implicit step for link, rotor and spring, stable at the 1 ms step for any
  stiffness.

The internal model and the regulator design use the rigid arm (with N^2 J_r in
M(q)), as controllers' models are.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.tree import RevoluteJoint, RotationalInertia, SpatialInertia

from drake_plant.plant.arm import DriveData
from drake_plant.scenario import ScenarioError

__all__ = ["ROTOR_ARM_M", "Rotors", "add_rotors"]

#: Radius at which the gearbox spring's end points sit on rotor and link, m.
ROTOR_ARM_M = 0.1
#: Mass of a rotor body (on the axis), kg: a rigid body needs one; 1 g changes nothing.
_ROTOR_MASS_KG = 1e-3


class Rotors:
    """The rotors added to a plant: their model instance and the joints they drive.

    Attributes
    ----------
    instance : ModelInstanceIndex
        The ``rotors`` model instance.
    joint_index : ndarray of int
        For each rotor actuator (the order of the instance's actuation input),
        the index of its joint in the arm's joint order.
    state_joint_index : ndarray of int
        The same for the instance's state (theta, theta'), whose order is the
        plant's tree order; set by :meth:`finalize`.
    joints : list of RevoluteJoint
        The rotor joints, in actuator order.
    """

    def __init__(self, instance, joint_index, joints):
        self.instance = instance
        self.joint_index = np.asarray(joint_index, int)
        self.state_joint_index = self.joint_index.copy()
        self.joints = joints

    def finalize(self) -> None:
        """After ``plant.Finalize()``: the state order of the rotors."""
        order = np.argsort([j.velocity_start() for j in self.joints])
        self.state_joint_index = self.joint_index[order]

    def set_default_angles(self, theta: np.ndarray) -> None:
        """Rotor angles of a new context (one per rotor, rad, joint units)."""
        for j, th in zip(self.joints, theta, strict=True):
            j.set_default_angle(float(th))


def _perpendicular(axis: np.ndarray) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    trial = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = trial - a * (a @ trial)
    return u / np.linalg.norm(u)


def add_rotors(plant, instance, drives: DriveData, joint_names: list[str],
               contact_approximation: str, where: str = "") -> Rotors:
    """Add the rotor and gearbox spring of every elastic joint, before ``Finalize()``.

    Parameters
    ----------
    plant : MultibodyPlant
        Discrete, not finalized, with a SAP-based contact approximation.
    instance : ModelInstanceIndex
        The arm.
    drives : DriveData
        Gear ratios, rotor inertias, ``gear_stiffness_nm_rad`` and
        ``gear_damping_nm_s_rad`` in the order of ``joint_names``.
    joint_names : list of str
        The arm's one-dof joints in plant velocity order.
    contact_approximation : str
        ``[run] contact_approximation``: TAMSI has no compliant constraints.
    where : str
        Prefix of error messages (the scenario file).
    """
    if contact_approximation == "tamsi":
        raise ScenarioError(f"{where} [run] contact_approximation: elastic joints need a "
                            "SAP-based "
                            "approximation (lagged, similar or sap), not tamsi; or set "
                            "[drives] gear_stiffness_nm_rad = 0 for a rigid gearbox")
    rotors = plant.AddModelInstance("rotors")
    acts = {}
    for a in plant.GetJointActuatorIndices():      # (no-argument overload before Finalize)
        act = plant.get_joint_actuator(a)
        if act.model_instance() == instance:
            acts[act.joint().name()] = act
    r = ROTOR_ARM_M
    index, joints = [], []
    for i, name in enumerate(joint_names):
        k = float(drives.gear_stiffness_nm_rad[i])
        if k <= 0:
            continue
        jm = float(drives.reflected_inertia_kg_m2[i])
        if jm <= 0:
            raise ScenarioError(f"{where} [drives] rotor_inertia_kg_m2: joint {name!r} is elastic "
                                f"(gear_stiffness_nm_rad > 0) and needs a rotor inertia > 0")
        joint = plant.GetJointByName(name, instance)
        axis = np.asarray(joint.revolute_axis(), float)
        axis = axis / np.linalg.norm(axis)
        u1 = _perpendicular(axis)
        u2 = np.cross(axis, u1)
        # Rotational inertia about the axis J_m, transverse J_m / 2, in the joint frame.
        inertia = jm * (0.5 * np.eye(3) + 0.5 * np.outer(axis, axis))
        body = plant.AddRigidBody(f"rotor_{name}", rotors, SpatialInertia.MakeFromCentralInertia(
            _ROTOR_MASS_KG, np.zeros(3), RotationalInertia(
                inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                inertia[1, 2])))
        rotor_joint = plant.AddJoint(RevoluteJoint(f"rotor_joint_{name}", joint.frame_on_parent(),
                                                   body.body_frame(), axis, 0.0))
        plant.AddJointActuator(f"rotor_motor_{name}", rotor_joint, float("inf"))
        X_BJc = joint.frame_on_child().GetFixedPoseInBodyFrame()
        p_link = RigidTransform(X_BJc) @ (r * u2)
        plant.AddDistanceConstraint(body, r * u1, joint.child_body(), p_link, r * np.sqrt(2.0),
                                    2.0 * k / r ** 2,
                                    2.0 * float(drives.gear_damping_nm_s_rad[i]) / r ** 2)
        if name in acts:
            acts[name].set_default_rotor_inertia(0.0)
        index.append(i)
        joints.append(rotor_joint)
    return Rotors(rotors, index, joints)
