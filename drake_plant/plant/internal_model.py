"""The controller's internal dynamic model, deliberately wrong: I_DM of eq. (2).

I_DM = K_I^-1 (M^(q_d) q''_d + n^(q_d, q'_d)), with M^ and n^ (Coriolis,
gravity and friction) of a model whose parameters differ from the true arm's
by the amounts of ``[model_error]``: link masses and central inertias, rotor
inertias, Coulomb and viscous friction, the torque constants, and the declared
payload (Remark 1 of the paper: a payload declared a little wrong is the most
common model error in practice). Drake's inverse dynamics on the arm plant
with a context whose parameters are changed computes M^ q'' + C^ q' - g^;
friction is added from the model's friction constants.

Defaults: masses 3-8 %, inertias 10-15 % (signs mixed), friction -10 %
Coulomb and +15 % viscous, rotor inertias +5 %, torque constants +2 %, the
payload declared 5 % light; the errors of a good identified model of an
industrial arm are a few percent in masses and larger in inertias and
friction (e.g. Swevers et al., IEEE Trans. Robot. Autom. 13(5), 1997,
identification of industrial robot dynamics; friction varying tens of percent
with temperature).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces, SpatialInertia

from drake_plant.plant.arm import DriveData
from drake_plant.scenario import Scenario, ScenarioError, per_joint

__all__ = ["InternalModel"]


class InternalModel:
    """The wrong model of the arm and its current prediction, eq. (2).

    Parameters
    ----------
    plant : MultibodyPlant
        Finalized plant holding only the arm (welded base), true parameters.
    instance : ModelInstanceIndex
        The arm.
    drives : DriveData
        True drive constants; the model's are derived with the errors.
    scenario : Scenario
        ``[model_error]``, ``[arm] payload_link`` and ``[drives]`` smoothing.
    """

    def __init__(self, plant: MultibodyPlant, instance, drives: DriveData, scenario: Scenario):
        self.plant = plant
        self.context = plant.CreateDefaultContext()
        self.forces = MultibodyForces(plant)
        me = scenario.model_error
        where = f"{scenario.path}: [model_error]"
        n = plant.num_velocities()
        payload_name = scenario.arm.payload_link
        if payload_name is None and plant.HasBodyNamed("payload", instance):
            payload_name = "payload"
        # The moving links with mass: massless frames of vendor files (base_link_inertia,
        # flange, tool0) have no mass or inertia to get wrong, and Drake refuses a
        # spatial inertia of mass 0 built from a central inertia.
        bodies = [b for b in (plant.get_body(i) for i in plant.GetBodyIndices(instance)[1:])
                  if b.default_mass() > 0]
        payload = None
        if payload_name is not None:
            if not plant.HasBodyNamed(payload_name, instance):
                raise ScenarioError(f"{scenario.path}: [arm] payload_link: no link "
                                    f"{payload_name!r} in {scenario.arm_path.name}")
            payload = plant.GetBodyByName(payload_name, instance)
            bodies = [b for b in bodies if b.index() != payload.index()]
            if payload.default_mass() <= 0:
                raise ScenarioError(f"{scenario.path}: [arm] payload_link: link "
                                    f"{payload_name!r} has no mass")
        self.link_names = [b.name() for b in bodies]
        mass_frac = _per_link(where, "mass_frac", me.mass_frac, len(bodies),
                              "mass_frac" in scenario.given.get("model_error", ()))
        inertia_frac = _per_link(where, "inertia_frac", me.inertia_frac, len(bodies),
                                 "inertia_frac" in scenario.given.get("model_error", ()))
        for b, fm, fi in zip(bodies, mass_frac, inertia_frac, strict=True):
            M = b.default_spatial_inertia()
            m = M.get_mass()
            p = M.get_com()
            I_cm = M.Shift(p).CalcRotationalInertia()
            b.SetSpatialInertiaInBodyFrame(
                self.context,
                SpatialInertia.MakeFromCentralInertia(m * (1 + fm), p, I_cm * (1 + fi)))
        self.payload_true_kg = payload.default_mass() if payload is not None else 0.0
        declared = me.payload_declared_kg
        if declared is None:
            declared = 0.95 * self.payload_true_kg
        if payload is not None:
            payload.SetMass(self.context, max(declared, 1e-9))
        self.payload_declared_kg = declared if payload is not None else 0.0
        rotor = per_joint(f"{where} rotor_inertia_frac", me.rotor_inertia_frac, n)
        for a, f in zip(plant.GetJointActuatorIndices(instance), rotor, strict=True):
            act = plant.get_joint_actuator(a)
            act.SetRotorInertia(self.context, act.default_rotor_inertia() * (1 + f))
        kf = np.array(per_joint(f"{where} torque_constant_frac", me.torque_constant_frac, n))
        self.torque_constant_nm_a = drives.torque_constant_nm_a * (1 + kf)
        self.coulomb_nm = drives.coulomb_nm * (
            1 + np.array(per_joint(f"{where} coulomb_frac", me.coulomb_frac, n)))
        self.viscous_nm_s = drives.viscous_nm_s * (
            1 + np.array(per_joint(f"{where} viscous_frac", me.viscous_frac, n)))
        self.smoothing_rad_s = scenario.drives.friction_smoothing_rad_s

    def torques(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Model joint torques M^ q'' + n^ (gravity, Coriolis, friction), in Nm."""
        self.plant.SetPositionsAndVelocities(self.context, np.concatenate([q, qd]))
        self.plant.CalcForceElementsContribution(self.context, self.forces)
        tau = self.plant.CalcInverseDynamics(self.context, qdd, self.forces)
        return tau + self.coulomb_nm * np.tanh(qd / self.smoothing_rad_s) + self.viscous_nm_s * qd

    def currents(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """I_DM of eq. (2), in A."""
        return self.torques(q, qd, qdd) / self.torque_constant_nm_a

    def table(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """I_DM for every sample of a reference (arrays of shape (N, n)), in A."""
        return np.array([self.currents(q[k], qd[k], qdd[k]) for k in range(q.shape[0])])


def _per_link(where: str, key: str, value, count: int, strict: bool) -> list[float]:
    if not isinstance(value, list):
        return [float(value)] * count
    if strict and len(value) != count:
        raise ScenarioError(f"{where} {key}: needs {count} values (one per moving link), "
                            f"got {len(value)}")
    return [float(value[i % len(value)]) for i in range(count)]
