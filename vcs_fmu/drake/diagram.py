"""The collision sensor in a user's own Drake diagram, in a few lines.

A robot in a ``MultibodyPlant``, a controller (Drake's ``InverseDynamicsController``,
say) tracking a reference trajectory: :func:`add_collision_sensor` adds what the
sensor needs around it and wires it:

- :class:`ModelCurrentSystem`: the model currents I_DM (eq. 2) of the reference,
  by the inverse dynamics of an internal model the user passes (their controller's
  plant, or the same with wrong parameters: a plant context with changed masses,
  :func:`internal_model_context`);
- :class:`MeasuredCurrentSystem`: the plant's applied actuation (or measured joint
  torques) as the drives' measured currents, with optional noise and quantisation;
- :class:`AdaptRequestSource`: the adaptation request, a rising edge at a given time;
- :class:`AcknowledgeSource`: the operator's acknowledge, a pulse at given times;
- the sensor itself (``sensor="c"``, the C core; ``"python"``, the reference;
  ``"fmu"``, the FMU), returned with the others in a :class:`CollisionSensor`.

:func:`add_contact_monitor` adds the ground truth for a user's own verification
tests (:class:`vcs_fmu.drake.ContactMonitor`).

Current convention
------------------
Torques become currents by the drive's torque constant, per joint:

- joint side (``gear_ratio`` not given): I = tau / k_t, with k_t in N m/A at the
  joint (the motor's torque constant times the gear ratio), the testbed's convention
  (``[drives] torque_constant_nm_a``);
- motor side (``gear_ratio`` N given): I = tau / (N k_t), with k_t the motor's
  torque constant in N m/A.

tau is the joint torque Drake applies (a ``MultibodyPlant``'s actuation is the
joint-side effort; a gear ratio there only adds the reflected rotor inertia N^2 I_r to
M(q)). Both currents use the same convention and the same operations, so a model
that matches the arm gives a residue of zero; the sensor sees only the two currents.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import MatrixGain, TrajectorySource

from vcs_fmu.drake.contact import ContactMonitor
from vcs_fmu.drake.factory import SENSOR_KINDS, make_sensor_system
from vcs_fmu.params import SensorParams

__all__ = ["IMPLAUSIBLE_CURRENT_A", "AcknowledgeSource", "AdaptRequestSource", "CollisionSensor",
           "MeasuredCurrentSystem", "ModelCurrentSystem", "SensorWiringWarning",
           "add_collision_sensor", "add_contact_monitor", "connect_sensor",
           "internal_model_context", "torque_per_ampere"]


def torque_per_ampere(n: int, torque_constant_nm_a, gear_ratio=None) -> np.ndarray:
    """The divisor of the current convention, per joint: k_t (joint side) or N k_t
    (motor side), in N m/A (see the module docstring).

    Raises
    ------
    ValueError
        A value that is not positive and finite, or a sequence not of length ``n``.
    """
    def per_joint(name, value):
        a = np.broadcast_to(np.asarray(value, dtype=float), (n,)) if np.ndim(value) == 0 \
            else np.asarray(value, dtype=float)
        if a.shape != (n,):
            raise ValueError(f"{name}: needs {n} values (one per joint), got {a.size}")
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ValueError(f"{name}: must be positive and finite, got {a.tolist()}")
        return a

    k = per_joint("torque_constant_nm_a", torque_constant_nm_a)
    if gear_ratio is None:
        return k.copy()
    return per_joint("gear_ratio", gear_ratio) * k


def _nonnegative(name: str, value, n: int) -> np.ndarray:
    a = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy() if np.ndim(value) == 0 \
        else np.asarray(value, dtype=float)
    if a.shape != (n,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name}: needs {n} finite values >= 0 (or one), got {value!r}")
    return a


class _TorqueToCurrent(LeafSystem):
    """I = tau / (N k_t), joint by joint: the one division of both currents."""

    def __init__(self, divisor: np.ndarray) -> None:
        super().__init__()
        self._divisor = np.array(divisor, dtype=float)
        n = self._divisor.size
        self._tau = self.DeclareVectorInputPort("torque", n)
        self.DeclareVectorOutputPort("current", n, self._calc)

    def _calc(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._tau.Eval(context) / self._divisor)


class ModelCurrentSystem(Diagram):
    """Model currents I_DM of a reference (eq. 2) by an internal model's inverse dynamics.

    .. pydrake_system::

        name: ModelCurrentSystem
        input_ports:
        - x_ref
        - vd_ref
        output_ports:
        - model_current

    ``x_ref`` is the reference state [q; v] (what
    ``TrajectorySource(q_traj, output_derivative_order=1)`` gives), ``vd_ref``
    its acceleration (``TrajectorySource(q_traj.MakeDerivative(2))``).
    ``model_current`` is tau / (N k_t), in A, with tau = M^(q) vd + C^(q, v) v -
    tau_g^(q) - tau_app^ from Drake's ``InverseDynamics`` on the internal model
    (force elements such as joint damping included): the current the controller's
    model predicts. Direct feedthrough, no state.

    Parameters
    ----------
    internal_model : MultibodyPlant
        A finalized plant of the arm alone (as ``InverseDynamicsController``
        takes), one actuated joint per velocity, in the order of the actuators:
        the user's controller plant.
    torque_constant_nm_a : float or sequence of float
        Per joint, N m/A: at the joint without ``gear_ratio``, of the motor with it.
    gear_ratio : float or sequence of float, optional
        Per joint; given: currents on the motor side, I = tau / (N k_t).
    internal_model_context : Context, optional
        A context of ``internal_model`` whose parameters differ from the
        plant's (wrong masses, inertias, payload: :func:`internal_model_context`);
        copied at construction. Default: the plant's default parameters.
    """

    def __init__(self, internal_model, torque_constant_nm_a, gear_ratio=None, *,
                 internal_model_context=None) -> None:
        super().__init__()
        n = internal_model.num_velocities()
        if internal_model.num_actuated_dofs() != n:
            raise ValueError(f"internal_model: needs one actuated joint per velocity (a plant "
                             f"of the arm alone), has {n} velocities and "
                             f"{internal_model.num_actuated_dofs()} actuated dofs")
        divisor = torque_per_ampere(n, torque_constant_nm_a, gear_ratio)
        builder = DiagramBuilder()
        inverse = builder.AddNamedSystem("inverse_dynamics", InverseDynamics(
            internal_model, InverseDynamics.InverseDynamicsMode.kInverseDynamics,
            internal_model_context))
        current = builder.AddNamedSystem("torque_to_current", _TorqueToCurrent(divisor))
        builder.Connect(inverse.get_output_port_generalized_force(), current.get_input_port())
        builder.ExportInput(inverse.get_input_port_estimated_state(), "x_ref")
        builder.ExportInput(inverse.get_input_port_desired_acceleration(), "vd_ref")
        builder.ExportOutput(current.get_output_port(), "model_current")
        builder.BuildInto(self)
        self.set_name("model_current")
        self._plant = internal_model        # InverseDynamics keeps a reference only
        #: The divisor of the convention, N k_t or k_t per joint, N m/A.
        self.torque_per_ampere = divisor

    def get_x_ref_input_port(self):
        """The ``x_ref`` input port, [q; v] of the reference."""
        return self.GetInputPort("x_ref")

    def get_vd_ref_input_port(self):
        """The ``vd_ref`` input port, the reference's acceleration."""
        return self.GetInputPort("vd_ref")

    def get_model_current_output_port(self):
        """The ``model_current`` output port, A."""
        return self.GetOutputPort("model_current")


class MeasuredCurrentSystem(LeafSystem):
    """Measured motor currents from the joint torques the plant applies.

    .. pydrake_system::

        name: MeasuredCurrentSystem
        input_ports:
        - actuation
        output_ports:
        - measured_current

    ``measured_current`` = Q(tau / (N k_t) + e_k), in A: ``actuation`` is the
    plant's applied actuation (``get_net_actuation_output_port(model_instance)``)
    or measured joint torques, in N m; e_k the current sensor's noise, Gaussian of
    ``noise_rms_a`` per joint, one draw per sample k = floor(t / ``dt``) (held
    between samples); Q rounds to a multiple of ``quantization_a`` (the current
    sensor's resolution; 0: none). The noise is a function of the sample index and
    of the ``seed``, a numeric parameter of the context
    (``context.get_mutable_numeric_parameter(0).SetAtIndex(0, seed)``): reproducible,
    the same after a clone or a reset, different per seed. Direct feedthrough, no
    state.

    Parameters
    ----------
    torque_constant_nm_a, gear_ratio
        The convention of :class:`ModelCurrentSystem`.
    n_joints : int, optional
        Needed only when both are scalars and cannot say it (default 6).
    noise_rms_a : float or sequence of float
        Per joint, A (default 0: none).
    quantization_a : float or sequence of float
        Per joint, A (default 0: none).
    seed : int
        Default seed of the noise.
    dt : float
        The sample period of the noise, s (the sensor's, default 1 ms).
    """

    def __init__(self, torque_constant_nm_a, gear_ratio=None, *, n_joints: int | None = None,
                 noise_rms_a=0.0, quantization_a=0.0, seed: int = 0, dt: float = 1e-3) -> None:
        super().__init__()
        n = n_joints or next((np.size(v) for v in (torque_constant_nm_a, gear_ratio,
                                                   noise_rms_a, quantization_a)
                              if v is not None and np.ndim(v) > 0), 6)
        self._divisor = torque_per_ampere(n, torque_constant_nm_a, gear_ratio)
        self._noise = _nonnegative("noise_rms_a", noise_rms_a, n)
        self._quant = _nonnegative("quantization_a", quantization_a, n)
        if not dt > 0:
            raise ValueError(f"dt: must be > 0, got {dt}")
        self._dt = float(dt)
        self._tau = self.DeclareVectorInputPort("actuation", n)
        self.DeclareNumericParameter(BasicVector([float(int(seed))]))
        self.DeclareVectorOutputPort("measured_current", n, self._calc)
        self.set_name("measured_current")

    def get_actuation_input_port(self):
        """The ``actuation`` input port, joint torques in N m."""
        return self._tau

    def get_measured_current_output_port(self):
        """The ``measured_current`` output port, A."""
        return self.get_output_port(0)

    def _calc(self, context, output: BasicVector) -> None:
        current = self._tau.Eval(context) / self._divisor
        if self._noise.any():
            seed = int(context.get_numeric_parameter(0).GetAtIndex(0))
            k = math.floor(context.get_time() / self._dt + 1e-6)
            draw = np.random.default_rng((seed, k)).standard_normal(current.size)
            current = current + self._noise * draw
        if self._quant.any():
            q = np.where(self._quant > 0, self._quant, 1.0)
            current = np.where(self._quant > 0, np.round(current / q) * q, current)
        output.SetFromVector(current)


class AdaptRequestSource(LeafSystem):
    """The sensor's adaptation request: 0, then 1 from ``time_s`` on (a rising edge).

    .. pydrake_system::

        name: AdaptRequestSource
        output_ports:
        - adapt_request

    Drake has no step source. The edge starts the sensor's Init, Learning, Set
    and Adapt (Section 4 of the paper) at the first sensor sample at or after
    ``time_s`` (times within 1 ns count as reached). ``time_s=None``: never.

    Parameters
    ----------
    time_s : float or None
        Time of the rising edge, s.
    """

    def __init__(self, time_s: float | None = 0.0) -> None:
        super().__init__()
        if time_s is not None and not (math.isfinite(time_s) and time_s >= 0):
            raise ValueError(f"time_s: must be a finite time >= 0 or None, got {time_s}")
        self.time_s = time_s
        self.DeclareVectorOutputPort("adapt_request", 1, self._calc,
                                     prerequisites_of_calc={self.time_ticket()})
        self.set_name("adapt_request")

    def get_adapt_request_output_port(self):
        """The ``adapt_request`` output port (0.0 or 1.0)."""
        return self.get_output_port(0)

    def _calc(self, context, output: BasicVector) -> None:
        on = self.time_s is not None and context.get_time() >= self.time_s - 1e-9
        output.SetAtIndex(0, 1.0 if on else 0.0)


class AcknowledgeSource(LeafSystem):
    """The operator's acknowledge: 1 for ``pulse_s`` from each of ``times_s``, else 0.

    .. pydrake_system::

        name: AcknowledgeSource
        output_ports:
        - acknowledge

    Each rising edge tells the sensor that its latest flagged episode was no
    collision (``VirtualCollisionSensor.step``'s ``acknowledge``).

    Parameters
    ----------
    times_s : sequence of float
        Times of the rising edges, s.
    pulse_s : float
        How long the input stays high, s (default 0.1: a button press).
    """

    def __init__(self, times_s, pulse_s: float = 0.1) -> None:
        super().__init__()
        times = [float(t) for t in times_s]
        if not all(math.isfinite(t) and t >= 0 for t in times):
            raise ValueError(f"times_s: must be finite times >= 0, got {times_s!r}")
        if not (math.isfinite(pulse_s) and pulse_s > 0):
            raise ValueError(f"pulse_s: must be a positive time, got {pulse_s!r}")
        self.times_s = sorted(times)
        self.pulse_s = float(pulse_s)
        self.DeclareVectorOutputPort("acknowledge", 1, self._calc,
                                     prerequisites_of_calc={self.time_ticket()})
        self.set_name("acknowledge")

    def get_acknowledge_output_port(self):
        """The ``acknowledge`` output port (0.0 or 1.0)."""
        return self.get_output_port(0)

    def _calc(self, context, output: BasicVector) -> None:
        t = context.get_time()
        on = any(t0 - 1e-9 <= t < t0 + self.pulse_s - 1e-9 for t0 in self.times_s)
        output.SetAtIndex(0, 1.0 if on else 0.0)


def internal_model_context(plant, mass_frac=0.05, model_instance=None):
    """A context of ``plant`` whose link masses are wrong by ``mass_frac``.

    The internal model of a real controller is identified, never exact: pass the
    context to :class:`ModelCurrentSystem` (``internal_model_context``). Link k
    (of those with mass, base to tool) gets mass m_k (1 + f_k), the centre of mass
    and unit inertia kept.

    Parameters
    ----------
    plant : MultibodyPlant
        Finalized.
    mass_frac : float or sequence of float
        One fraction for every link, or one per link with mass (signs may mix).
    model_instance : ModelInstanceIndex, optional
        Only the bodies of this instance (default all).
    """
    context = plant.CreateDefaultContext()
    indices = (plant.GetBodyIndices(model_instance) if model_instance is not None
               else [BodyIndex(i) for i in range(plant.num_bodies())])
    bodies = [b for b in (plant.get_body(i) for i in indices) if b.default_mass() > 0]
    fracs = np.broadcast_to(np.asarray(mass_frac, dtype=float), (len(bodies),)) \
        if np.ndim(mass_frac) == 0 else np.asarray(mass_frac, dtype=float)
    if fracs.shape != (len(bodies),) or np.any(fracs <= -1):
        raise ValueError(f"mass_frac: one value > -1, or one per link with mass "
                         f"({len(bodies)}), got {mass_frac!r}")
    for body, f in zip(bodies, fracs, strict=True):
        body.SetMass(context, body.default_mass() * (1.0 + f))
    return context


@dataclass
class CollisionSensor:
    """What :func:`add_collision_sensor` added: the sensor and the systems feeding it."""

    #: The sensor (ports as :class:`vcs_fmu.drake.CollisionSensorSystem`).
    sensor: object
    model_current: ModelCurrentSystem
    measured_current: MeasuredCurrentSystem
    adapt_request: AdaptRequestSource
    #: The reference sources added for a trajectory (None when ports were given).
    reference_state: TrajectorySource | None = None
    reference_acceleration: TrajectorySource | None = None

    def get_collision_any_output_port(self):
        """The sensor's ``collision_any`` output port."""
        return self.sensor.GetOutputPort("collision_any")

    def get_collision_output_port(self):
        """The sensor's per-joint ``collision`` output port."""
        return self.sensor.GetOutputPort("collision")

    def get_coll_bias_output_port(self):
        """The sensor's per-joint ``coll_bias`` output port (the sensitivity, A)."""
        return self.sensor.GetOutputPort("coll_bias")


#: A current no drive of a robot arm carries at its joint's effort limit, A: above it the
#: torque constant is most likely a motor-side one given without its gear ratio.
IMPLAUSIBLE_CURRENT_A = 300.0


class SensorWiringWarning(UserWarning):
    """The sensor's wiring in a user's diagram looks wrong (a unit, a gear ratio)."""


def _check_current_scale(plant, model_instance, per_amp: np.ndarray) -> None:
    """Warn when a joint's effort limit is an implausible current (see
    :data:`IMPLAUSIBLE_CURRENT_A`): a motor-side torque constant without ``gear_ratio``."""
    acts = sorted((plant.get_joint_actuator(a) for a in
                   plant.GetJointActuatorIndices(model_instance)),
                  key=lambda a: a.joint().velocity_start())
    for i, act in enumerate(acts):
        amps = act.effort_limit() / per_amp[i]
        if math.isfinite(amps) and amps > IMPLAUSIBLE_CURRENT_A:
            warnings.warn(f"add_collision_sensor: joint {act.joint().name()!r}: its effort "
                          f"limit {act.effort_limit():g} N m is {amps:.3g} A at "
                          f"{per_amp[i]:g} N m/A, a current no arm's drive carries: a "
                          "motor-side torque constant needs gear_ratio (else every current "
                          "is the gear ratio times too large)", SensorWiringWarning,
                          stacklevel=3)
            return


def _floating_base(plant, model_instance) -> str | None:
    """The name of the instance's base body when Drake gave it a free joint (it was welded
    to nothing), else None."""
    for b in plant.GetBodyIndices(model_instance):
        body = plant.get_body(b)
        if body.is_floating_base_body():
            return body.name()
    return None


def _arm_actuation(plant, model_instance, where: str) -> tuple[int, np.ndarray | None]:
    """The number of the arm's actuated joints and, when its actuators are not declared
    in joint order, the matrix P taking the actuation (actuator order) to joint torques
    (joint order); refuses an arm the sensor cannot be right on, naming the cause."""
    name = plant.GetModelInstanceName(model_instance)
    base = _floating_base(plant, model_instance)
    if base is not None:
        raise ValueError(f"{where}: model instance {name!r} has a floating base ({base!r} is "
                         "welded to nothing, so Drake gave it 6 free degrees of freedom): the "
                         "internal model of a fixed-base arm cannot be right for it; weld the "
                         "base before Finalize: plant.WeldFrames(plant.world_frame(), "
                         f"plant.GetFrameByName({base!r}, instance))")
    acts = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices(model_instance)]
    if not acts:
        raise ValueError(f"{where}: model instance {name!r} has no actuators (its file "
                         "declares none, or only transmissions Drake ignores): add one per "
                         "arm joint in joint order before Finalize (plant.AddJointActuator, "
                         "or drake_plant.arms.add_published_arm)")
    bad = [a for a in acts if a.joint().num_velocities() != 1]
    if bad:
        raise ValueError(f"{where}: actuator {bad[0].name()!r} drives joint "
                         f"{bad[0].joint().name()!r} of {bad[0].joint().num_velocities()} "
                         "velocities; the sensor takes one-dof joints")
    starts = np.array([a.joint().velocity_start() for a in acts])
    order = np.argsort(starts, kind="stable")
    if np.array_equal(order, np.arange(len(acts))):
        return len(acts), None
    perm = np.zeros((len(acts), len(acts)))
    perm[np.arange(len(acts)), order] = 1.0
    return len(acts), perm


def add_collision_sensor(builder: DiagramBuilder, plant, model_instance, *,
                         torque_constant_nm_a, reference, gear_ratio=None,
                         internal_model=None, internal_model_context=None,
                         sensor: str = "c", params: SensorParams | None = None,
                         adapt_request_time_s: float | None = 0.0,
                         noise_rms_a=0.0, quantization_a=0.0, noise_seed: int = 0,
                         actuation=None, supervision_scale=None) -> CollisionSensor:
    """Add the virtual collision sensor for one arm of ``plant`` and wire it.

    The model currents come from ``reference`` by the inverse dynamics of
    ``internal_model`` (:class:`ModelCurrentSystem`), the measured currents from the
    arm's applied actuation (:class:`MeasuredCurrentSystem`), the adaptation request
    from an :class:`AdaptRequestSource`; currents follow the convention of the module
    docstring. The caller reads the sensor's outputs (``collision_any``,
    ``collision``, ``coll_bias``, ...), and feeds ``collision_any`` to a reaction
    if the controller has one.

    Parameters
    ----------
    builder : DiagramBuilder
        Holding ``plant``.
    plant : MultibodyPlant
        The finalized plant.
    model_instance : ModelInstanceIndex
        The arm, its base welded; one actuator per one-dof joint, declared in any order
        (the measured actuation is put in joint order).
    torque_constant_nm_a : float or sequence of float
        Per joint, N m/A (joint side; motor side with ``gear_ratio``).
    reference : Trajectory or (OutputPort, OutputPort)
        The joint reference q(t) (the sources of [q; v] and of the acceleration are
        added: :attr:`CollisionSensor.reference_state` and
        ``reference_acceleration``, which the controller may share), or the two
        ports giving [q; v] and vd.
    gear_ratio : float or sequence of float, optional
        Per joint; given: motor-side currents.
    internal_model : MultibodyPlant, optional
        The arm alone, finalized (the controller's plant). Default ``plant``, when
        it holds no other degree of freedom.
    internal_model_context : Context, optional
        Its parameters, if wrong on purpose (:func:`internal_model_context`).
    sensor : {"c", "python", "fmu"}
        The C core (default), the Python reference, or the FMU.
    params : SensorParams, optional
        Default: ``SensorParams(n_joints=n, dt=plant.time_step())`` (1 ms for a
        continuous plant).
    adapt_request_time_s : float or None
        When the adaptation is requested, s (default 0: at the start); None: never
        (the paper's basic sensor, with ``alpha = 1``).
    noise_rms_a, quantization_a, noise_seed
        The measured currents' noise and resolution (:class:`MeasuredCurrentSystem`).
    actuation : OutputPort, optional
        Joint torques to measure (default ``plant.get_net_actuation_output_port(
        model_instance)``). A discrete plant in its default configuration samples
        that port: it gives the torque applied over the last step, 0 at t = 0. The
        controller's output port gives the torque of the current step.
    supervision_scale : OutputPort, optional
        Connected to the sensor's ``supervision_scale`` input when given.

    Returns
    -------
    CollisionSensor

    Raises
    ------
    ValueError
        A plant the sensor cannot be right on, with the cause named: a floating base (the
        internal model is fixed-base), an instance with no actuators, an actuator of a
        joint that is not one-dof; sizes that do not match the arm, a sensor ``dt`` that
        is not a whole number of plant steps, an unknown ``sensor``.

    Examples
    --------
    The glue of ``examples/ur5_diagram.py`` (the whole diagram, run, with its output:
    the site's examples gallery), where ``plant``, ``ur5``, ``controller_plant`` (the
    controller's model of the arm) and ``reference`` (the output ports of the reference
    [q; v] and vd) are the user's diagram's::

        wrong_model = internal_model_context(controller_plant, mass_frac=0.05)
        vcs = add_collision_sensor(
            builder, plant, ur5, torque_constant_nm_a=[13.5, 13.5, 13.5, 9.5, 9.5, 9.5],
            reference=reference, internal_model=controller_plant,
            internal_model_context=wrong_model, sensor="c", noise_rms_a=0.02,
            quantization_a=0.005,
            params=SensorParams(n_joints=6, learning_cycles=3, cycle_period_s=3.2))
        collision_log = LogVectorOutput(vcs.get_collision_output_port(), builder, 1e-3)
    """
    if sensor not in SENSOR_KINDS:
        raise ValueError(f"sensor: one of {', '.join(SENSOR_KINDS)}, got {sensor!r}")
    n, perm = _arm_actuation(plant, model_instance, "add_collision_sensor")
    _check_current_scale(plant, model_instance,
                         torque_per_ampere(n, torque_constant_nm_a, gear_ratio))
    if internal_model is None:
        if plant.num_velocities() != n:
            raise ValueError(f"add_collision_sensor: the plant has {plant.num_velocities()} "
                             f"velocities, the arm {n}: pass internal_model, a plant of the "
                             "arm alone (the controller's)")
        internal_model = plant
    if internal_model.num_velocities() != n:
        raise ValueError(f"internal_model: {internal_model.num_velocities()} velocities, "
                         f"the arm has {n} actuated joints")
    step = plant.time_step()
    if params is None:
        params = SensorParams(n_joints=n, dt=step if step > 0 else 1e-3)
    if params.n_joints != n:
        raise ValueError(f"params.n_joints: {params.n_joints}, the arm has {n} joints")
    if step > 0:
        ratio = params.dt / step
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(f"params.dt: {params.dt} s is not a whole number of the plant's "
                             f"time steps ({step} s)")

    model = builder.AddSystem(ModelCurrentSystem(
        internal_model, torque_constant_nm_a, gear_ratio,
        internal_model_context=internal_model_context))
    measured = builder.AddSystem(MeasuredCurrentSystem(
        torque_constant_nm_a, gear_ratio, n_joints=n, noise_rms_a=noise_rms_a,
        quantization_a=quantization_a, seed=noise_seed, dt=params.dt))
    request = builder.AddSystem(AdaptRequestSource(adapt_request_time_s))
    if isinstance(reference, tuple):
        x_ref, vd_ref = reference
        reference_state = reference_acceleration = None
    else:
        reference_state = builder.AddNamedSystem(
            "reference_state", TrajectorySource(reference, output_derivative_order=1))
        reference_acceleration = builder.AddNamedSystem(
            "reference_acceleration", TrajectorySource(reference.MakeDerivative(2)))
        x_ref = reference_state.get_output_port()
        vd_ref = reference_acceleration.get_output_port()
    builder.Connect(x_ref, model.get_x_ref_input_port())
    builder.Connect(vd_ref, model.get_vd_ref_input_port())
    if actuation is None:
        actuation = plant.get_net_actuation_output_port(model_instance)
        if perm is not None:        # actuators declared out of joint order: reorder
            reorder = builder.AddNamedSystem("actuation_in_joint_order", MatrixGain(perm))
            builder.Connect(actuation, reorder.get_input_port())
            actuation = reorder.get_output_port()
    builder.Connect(actuation, measured.get_actuation_input_port())
    system = connect_sensor(
        builder, make_sensor_system(sensor, params),
        measured_current=measured.get_measured_current_output_port(),
        model_current=model.get_model_current_output_port(),
        adapt_request=request.get_adapt_request_output_port(),
        supervision_scale=supervision_scale)
    return CollisionSensor(system, model, measured, request, reference_state,
                           reference_acceleration)


def connect_sensor(builder: DiagramBuilder, system, *, measured_current, model_current,
                   adapt_request=None, supervision_scale=None, **optional_inputs):
    """Add a sensor system to ``builder`` and connect it to currents the diagram has.

    What :func:`add_collision_sensor` does once it has made the two currents, for a
    diagram that computes them itself (drives that model the current sensor, a
    controller that outputs its model's currents: the testbed is one).

    Parameters
    ----------
    builder : DiagramBuilder
    system : CollisionSensorSystem or FmuSensorSystem
        The sensor (:func:`make_sensor_system`); not yet in ``builder``.
    measured_current, model_current : OutputPort
        Per joint, A.
    adapt_request, supervision_scale : OutputPort, optional
        Left unconnected when not given: no adaptation request, and a scale of 1.
    **optional_inputs : OutputPort or None
        Any other input of the sensor, by port name (an input the system does not
        have raises ``ValueError``); None leaves it unconnected.

    Returns
    -------
    The system, added.

    Examples
    --------
    The sensor on two currents a diagram already has (here constant sources):

    >>> from pydrake.systems.analysis import Simulator
    >>> from pydrake.systems.framework import DiagramBuilder
    >>> from pydrake.systems.primitives import ConstantVectorSource
    >>> from vcs_fmu import SensorParams
    >>> from vcs_fmu.drake import CoreCollisionSensorSystem, connect_sensor
    >>> builder = DiagramBuilder()
    >>> measured = builder.AddSystem(ConstantVectorSource([1.0, 2.0]))
    >>> model = builder.AddSystem(ConstantVectorSource([1.0, 2.0]))
    >>> sensor = connect_sensor(builder, CoreCollisionSensorSystem(SensorParams(n_joints=2)),
    ...                         measured_current=measured.get_output_port(),
    ...                         model_current=model.get_output_port())
    >>> simulator = Simulator(builder.Build())
    >>> _ = simulator.AdvanceTo(0.5)
    >>> context = sensor.GetMyContextFromRoot(simulator.get_context())
    >>> sensor.get_collision_any_output_port().Eval(context)
    array([0.])
    """
    inputs = {"measured_current": measured_current, "model_current": model_current,
              "adapt_request": adapt_request, "supervision_scale": supervision_scale,
              **optional_inputs}
    unknown = sorted(name for name, port in inputs.items()
                     if port is not None and not system.HasInputPort(name))
    if unknown:
        raise ValueError(f"connect_sensor: the sensor has no input {unknown[0]!r}")
    builder.AddSystem(system)
    for name, port in inputs.items():
        if port is not None:
            builder.Connect(port, system.GetInputPort(name))
    return system


def add_contact_monitor(builder: DiagramBuilder, plant, model_instance, other_bodies=None, *,
                        threshold_n: float = 1.0, period_s: float | None = None
                        ) -> ContactMonitor:
    """Add the ground truth of a user's verification test: first contact time and force
    per body pair of ``model_instance`` (:class:`ContactMonitor`), wired to the plant's
    contact results. After a simulation, ``monitor.contacts(root_context)`` lists them.
    """
    monitor = builder.AddNamedSystem("contact_monitor", ContactMonitor(
        plant, model_instance, other_bodies, threshold_n=threshold_n, period_s=period_s))
    builder.Connect(plant.get_contact_results_output_port(),
                    monitor.get_contact_results_input_port())
    builder.Connect(plant.get_generalized_contact_forces_output_port(model_instance),
                    monitor.get_generalized_contact_forces_input_port())
    return monitor
