"""Drives, friction, joint regulators and the program, in one vectorised system.

One Python system for all joints keeps the testbed fast (a Drake event per
system per step dominates the cost of small Python systems). Per joint i, every
control period dt:

1. Program: the path coordinate s (samples into the cycle) advances by the
   path rate r (1 in normal running). A reaction to ``collision_any`` changes
   r: "stop" ramps it to 0 in ``stop_time_s`` (a category 1 stop), then holds
   the position the arm actually reached (integrator cleared); "retract" ramps
   it to -0.5, runs the path backwards for ``retract_time_s``, then stops and
   holds the same way. With ``[reaction] brakes`` (default), the holding
   brakes engage ``brake_delay_s`` after the reference has stopped (stop
   category 1, IEC 60204-1 9.2.2: power is removed once the stop is
   achieved): the testbed's loop locks the arm's joints
   (:func:`drake_plant.testbed.advance`) and calls :meth:`engage_brakes`,
   after which the drives are off: reference := encoder reading, I_DM = 0,
   integrator cleared, so the command current is exactly 0 and the motor
   current decays through the current loop. The reference is the cycle table at s:
   q_d = Q(s), q'_d = Q'(s) r, q''_d = Q''(s) r^2 + Q'(s) r'.
2. Feedforward: I_ff = I_DM, eq. (2), from the precomputed table of the
   internal model (it depends only on the reference), or computed on line from
   the time-scaled reference during a reaction.
3. Encoders: the joint position the controller sees is the motor-side
   encoder's, q_enc = round(theta N C / 2 pi) 2 pi / (N C) (``C =
   encoder_counts_per_rev`` per motor revolution, N the gear ratio, theta the
   motor position in joint units); its velocity is estimated as a drive does:
   the backward difference of q_enc, through a first-order low-pass of
   ``velocity_filter_hz``. Neither the controller nor the observer ever sees
   the plant's exact state.
   Regulator: I_r = Kp e + Ki int(e) + Kd e', e = q_d - q_enc, then
   I = I_ff + I_r saturated at the current limit, with back-calculation
   anti-windup of time constant T_t = sqrt(Kd / Ki) (Astrom and Hagglund,
   Advanced PID Control, 2006, sec. 3.5).
4. Current loop: the motor current follows the command through a first-order
   lag of bandwidth f_c (exact zero-order-hold discretisation,
   a = exp(-2 pi f_c dt)).
5. Current sensor: measured current = quantised(motor current + Gaussian
   noise of ``noise_rms_a``) with step ``quantization_a``.
6. Rigid joint (gear stiffness 0): the torque into the plant is
   tau = K_I I_motor - w(t) (F_c tanh(q'/v_s) + F_v q'), friction smooth
   through zero velocity, scaled by the warm-up factor
   w(t) = 1 + (w_0 - 1) exp(-t / tau_w) + drift t (a cold gearbox has more
   friction; it drifts as the robot warms up); theta = q.
7. Elastic joint (gear stiffness k > 0): the joint's motor side is a rotor
   body of the plant (:mod:`drake_plant.plant.elastic`: reflected rotor
   inertia N^2 J_r, tied to the link by the gearbox spring-damper, all
   integrated implicitly by Drake's SAP solver). The torque of item 6 goes
   to the rotor, with the friction taken at the rotor's speed (the
   friction of a geared joint is mostly on the motor side of the
   compliance); the encoder reads the rotor angle. The regulator's velocity
   gain is capped at Kd <= ``KD_MOTOR_LIMIT`` J_m / (K_I dt): above the
   gearbox resonance it acts on the rotor alone, and a 1 ms loop on that
   small inertia with a larger gain oscillates at 160 Hz (measured on the
   NS12-class arm: 30 A limit cycles); a drive runs its velocity loop
   faster for that reason.

The sensor sees ``measured_current`` and ``model_current`` only; with them
come ``adapt_request`` and ``supervision_scale``, the program's signals to it:
the scale is the ``supervision_scale`` of the move the reference sample
belongs to (a contact the program means; 1 elsewhere), taken at the same path
position as I_DM.

.. pydrake_system::

    name: ArmDrivesAndController
    input_ports:
    - arm_state
    - collision_any
    - motor_state (elastic joints only: the rotors' theta, theta')
    output_ports:
    - joint_torque
    - measured_current
    - model_current
    - adapt_request
    - supervision_scale
    - command_current
    - motor_current
    - reference_position
    - path_rate
    - motor_torque (elastic joints only)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_plant.plant.arm import DriveData
from drake_plant.plant.control_design import JointDesign
from drake_plant.plant.internal_model import InternalModel
from drake_plant.plant.trajectory import ReferenceTable

__all__ = ["HOLD_BRAKED", "HOLD_NONE", "HOLD_SERVO", "KD_MOTOR_LIMIT", "ArmDrivesAndController",
           "DriveSettings"]


@dataclass
class DriveSettings:
    """Drive properties shared by the joints (from ``[drives]``), units in names."""

    current_loop_bandwidth_hz: float
    noise_rms_a: np.ndarray
    quantization_a: np.ndarray
    friction_smoothing_rad_s: float
    warmup_factor_start: float
    warmup_tau_s: float
    drift_per_hour: float
    seed: int
    encoder_counts_per_rev: np.ndarray | None = None
    velocity_filter_hz: float = 0.0

    def warmup_factor(self, t_s: float) -> float:
        """Friction scale w(t) at time t (s), 1 when warm."""
        return (1.0 + (self.warmup_factor_start - 1.0) * math.exp(-t_s / self.warmup_tau_s)
                + self.drift_per_hour * t_s / 3600.0)


#: Largest Kd K_I dt / J_m of an elastic joint's regulator (see ArmDrivesAndController).
KD_MOTOR_LIMIT = 0.5

# State layout: blocks of n, then scalars.
_I_MOTOR, _INTEG, _I_MEAS, _I_DM, _I_CMD, _Q_REF, _THETA, _OMEGA, _Q_ENC, _V_ENC = range(10)
_N_BLOCKS = 10
_S, _RATE, _T_REACT, _ADAPT, _STEP, _HOLD = range(6)
_N_SCALARS = 6
#: Values of the _HOLD scalar: running (or in a reaction's ramp), holding the
#: position reached (servo on), braked (servo off).
HOLD_NONE, HOLD_SERVO, HOLD_BRAKED = 0.0, 1.0, 2.0


class ArmDrivesAndController(LeafSystem):
    """Program, feedforward, PID, current loop, current sensor and friction.

    Parameters
    ----------
    reference : ReferenceTable
        One cycle of q_d, q'_d, q''_d.
    i_dm_table : ndarray, shape (N, n)
        I_DM of eq. (2) for every reference sample, in A.
    model : InternalModel
        For I_DM during a reaction (time-scaled reference).
    drives : DriveData
        True drive constants (with gear stiffness > 0 on a joint: elastic).
    rotors : Rotors, optional
        The plant's rotors (:mod:`drake_plant.plant.elastic`) of the elastic
        joints: their state comes in on ``motor_state``, their torque goes out
        on ``motor_torque``.
    settings : DriveSettings
        Current loop, noise, friction smoothing, warm-up.
    gains : list of JointDesign
        Regulator gains.
    reaction : dict
        ``[reaction]`` of the scenario.
    adapt_request_s : float or None
        Time from which ``adapt_request`` is 1 (None: never).
    n_steps : int
        Length of the run in steps (sizes the noise table).
    anti_windup : bool
        Back-calculation on (True) or off.
    backend : {"auto", "c", "numpy"}
        Who does the per-step arithmetic: ``"numpy"`` the reference code of
        this class; ``"c"`` the same operations in C
        (:mod:`drake_plant.plant.cdrives`, the library built with the package;
        equal to the last bit); ``"auto"`` (default) C, and a
        :class:`~vcs_fmu.native.NativeLibraryError` if that library is missing or
        stale.
    """

    def __init__(self, reference: ReferenceTable, i_dm_table: np.ndarray, model: InternalModel,
                 drives: DriveData, settings: DriveSettings, gains: list[JointDesign],
                 reaction: dict, adapt_request_s: float | None, n_steps: int,
                 anti_windup: bool = True, rotors=None, backend: str = "auto"):
        super().__init__()
        if backend not in ("auto", "c", "numpy"):
            raise ValueError(f"ArmDrivesAndController backend: {backend!r}, expected "
                             "'auto', 'c' or 'numpy'")
        n = reference.q.shape[1]
        self.n = n
        self.dt = reference.dt
        self.ref = reference
        self.i_dm_table = i_dm_table
        self.model = model
        self.drives = drives
        self.settings = settings
        self.kp = np.array([g.kp_a_rad for g in gains])
        self.ki = np.array([g.ki_a_rad_s for g in gains])
        self.kd = np.array([g.kd_a_s_rad for g in gains])
        with np.errstate(divide="ignore"):
            tt = np.sqrt(self.kd / self.ki)
        self.aw_gain = np.where((self.ki > 0) & anti_windup, 1.0 / (self.ki * tt), 0.0)
        self.aw_gain = np.nan_to_num(self.aw_gain)
        self.k_i = drives.torque_constant_nm_a
        self.k_gear = np.asarray(drives.gear_stiffness_nm_rad, float)
        self.c_gear = np.asarray(drives.gear_damping_nm_s_rad, float)
        self.rotor_index = np.zeros(0, int) if rotors is None else rotors.joint_index
        self.rotor_state_index = (np.zeros(0, int) if rotors is None
                                  else rotors.state_joint_index)
        self.elastic_mask = np.zeros(n, bool)
        self.elastic_mask[self.rotor_index] = True
        self.elastic = bool(self.rotor_index.size)
        self.j_motor = np.asarray(drives.reflected_inertia_kg_m2, float)
        if self.elastic:
            # The regulator's velocity gain acts on the motor inertia alone above the
            # gearbox resonance; sampled at dt it is stable only for Kd K_I dt / J_m
            # well below 1 (a drive runs its velocity loop faster for that reason).
            # Elastic joints get Kd <= KD_MOTOR_LIMIT J_m / (K_I dt).
            kd_max = KD_MOTOR_LIMIT * self.j_motor / (self.k_i * self.dt)
            self.kd = np.where(self.elastic_mask, np.minimum(self.kd, kd_max), self.kd)
        counts = (np.zeros(n) if settings.encoder_counts_per_rev is None
                  else np.broadcast_to(np.asarray(settings.encoder_counts_per_rev, float), (n,)))
        ratio = np.where(np.asarray(drives.gear_ratio, float) > 0, drives.gear_ratio, 1.0)
        self.encoder_step_rad = np.where(counts > 0, 2 * np.pi / np.maximum(counts, 1) / ratio,
                                         0.0)
        self._enc_inv = np.where(counts > 0, 1.0 / np.where(counts > 0, self.encoder_step_rad,
                                                            1.0), 0.0)
        self._enc_on = counts > 0
        f_v = settings.velocity_filter_hz
        self.vel_lag = math.exp(-2 * math.pi * f_v * self.dt) if f_v > 0 else 0.0
        self.i_max = drives.current_limit_a
        self.lag = math.exp(-2 * math.pi * settings.current_loop_bandwidth_hz * self.dt)
        self.reaction_mode = reaction.mode
        self.stop_time = reaction.stop_time_s
        self.retract_time = reaction.retract_time_s
        self.brakes = bool(reaction.brakes) and reaction.mode != "none"
        self.brake_delay = reaction.brake_delay_s
        self.adapt_request_s = adapt_request_s
        rng = np.random.default_rng(settings.seed)
        self.noise = rng.standard_normal((n_steps + 2, n)) * settings.noise_rms_a
        self.quant = np.asarray(settings.quantization_a, float)
        self._quantise = bool(np.all(self.quant > 0))
        self._inv_quant = 1.0 / np.where(self.quant > 0, self.quant, 1.0)
        if not self._quantise and np.any(self.quant > 0):
            raise ValueError("[drives] quantization_a: must be > 0 on every joint or 0 on all")
        # Cache of the constant I_DM while holding (a pure function of s; not state).
        self._hold_cache = None
        # The sensor's supervision scale per reference sample; its state group is
        # written only by a program that changes it.
        self._scale_table = reference.supervision_scale()
        self._scale_varies = bool(np.any(self._scale_table != 1.0))
        self._out_scale = self._scale_table[:1].copy()

        # The default state is already the start of the program (at rest on the
        # reference, motor current = I_DM(0)): a fresh context needs no set-up.
        # Group 0 is the whole state. The signals read at every step (by the sensor
        # and the logger) are also state groups of their own, so that their output
        # ports are Drake's own state ports: no Python call per evaluation.
        whole, meas, model, adapt = self._state_groups(self.initial_state(reference.q[0]))
        self._state_index = self.DeclareDiscreteState(whole)
        self._meas_index = self.DeclareDiscreteState(meas)
        self._dm_index = self.DeclareDiscreteState(model)
        self._adapt_index = self.DeclareDiscreteState(adapt)
        self._scale_index = self.DeclareDiscreteState(self._scale_table[:1].copy())
        self.arm_state_port = self.DeclareVectorInputPort("arm_state", 2 * n)
        self.collision_port = self.DeclareVectorInputPort("collision_any", 1)
        state_only = {self.discrete_state_ticket(self._state_index)}
        self.backend = self._choose_backend(backend)
        if self.backend == "c":
            self._bind_kernel()
        calc_torque, update = ((self._calc_torque_c, self._update_c) if self.backend == "c"
                               else (self._calc_torque, self._update))
        self.DeclareVectorOutputPort(
            "joint_torque", n, calc_torque,
            prerequisites_of_calc=state_only | {self.arm_state_port.ticket()})
        self.DeclareStateOutputPort("measured_current", self._meas_index)
        self.DeclareStateOutputPort("model_current", self._dm_index)
        self.DeclareStateOutputPort("adapt_request", self._adapt_index)
        self.DeclareStateOutputPort("supervision_scale", self._scale_index)
        if self.elastic:
            m = self.rotor_index.size
            self.motor_state_port = self.DeclareVectorInputPort("motor_state", 2 * m)
            self.DeclareVectorOutputPort(
                "motor_torque", m, self._calc_motor_torque,
                prerequisites_of_calc=state_only | {self.motor_state_port.ticket()})
        for name, block in (("command_current", _I_CMD), ("motor_current", _I_MOTOR),
                            ("reference_position", _Q_REF)):
            self.DeclareVectorOutputPort(name, n, self._block_calc(block),
                                         prerequisites_of_calc=state_only)
        self.DeclareVectorOutputPort("path_rate", 1, self._scalar_calc(_RATE),
                                     prerequisites_of_calc=state_only)
        # Everything worth logging in one port.
        self.DeclareStateOutputPort("log", self._state_index)
        self.DeclarePeriodicDiscreteUpdateEvent(self.dt, 0.0, update)

    # -- state ----------------------------------------------------------------
    def initial_state(self, q0: np.ndarray) -> np.ndarray:
        """Discrete state at t = 0: at rest on the reference, motor current = I_DM(0)."""
        n = self.n
        x = np.zeros(_N_BLOCKS * n + _N_SCALARS)
        idm0 = self.i_dm_table[0]
        x[_I_MOTOR * n:(_I_MOTOR + 1) * n] = idm0
        x[_I_MEAS * n:(_I_MEAS + 1) * n] = idm0
        x[_I_DM * n:(_I_DM + 1) * n] = idm0
        x[_I_CMD * n:(_I_CMD + 1) * n] = idm0
        x[_Q_REF * n:(_Q_REF + 1) * n] = q0
        # Elastic joints start wound up by the torque that holds the arm: theta = q + tau/k.
        wind = np.where(self.elastic_mask, self.k_i * idm0 / np.where(self.elastic_mask,
                                                                      self.k_gear, 1.0), 0.0)
        x[_THETA * n:(_THETA + 1) * n] = q0 + wind
        # The encoder reads the motor, wound up ahead of the reference: the integrator
        # starts holding that error, so that the first command is I_DM(0) (equilibrium).
        with np.errstate(divide="ignore", invalid="ignore"):
            x[_INTEG * n:(_INTEG + 1) * n] = np.where(self.ki > 0, self.kp * wind / self.ki, 0.0)
        x[_Q_ENC * n:(_Q_ENC + 1) * n] = self._encoder(q0 + wind)
        x[_N_BLOCKS * n + _RATE] = 1.0
        x[_N_BLOCKS * n + _T_REACT] = -1.0
        return x

    def _state_groups(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        """The discrete state groups for the whole state ``x``: x itself, the measured
        current, the model current and adapt_request."""
        n = self.n
        return (x, x[_I_MEAS * n:(_I_MEAS + 1) * n], x[_I_DM * n:(_I_DM + 1) * n],
                x[_N_BLOCKS * n + _ADAPT:][:1])

    def _encoder(self, theta: np.ndarray) -> np.ndarray:
        """The encoders' reading of motor positions ``theta`` (joint units), in rad."""
        return np.where(self._enc_on, np.round(theta * self._enc_inv) * self.encoder_step_rad,
                        theta)

    def set_initial_state(self, context, q0: np.ndarray) -> None:
        """Put ``context`` (this system's) at the start of the program at ``q0``."""
        groups = self._state_groups(self.initial_state(q0))
        for index, value in zip((self._state_index, self._meas_index, self._dm_index,
                                 self._adapt_index), groups, strict=True):
            context.SetDiscreteState(index, value)
        context.SetDiscreteState(self._scale_index, self._scale_table[:1].copy())

    def state_vector(self, context) -> np.ndarray:
        """The whole discrete state (group 0) of this system's ``context``."""
        return context.get_discrete_state(self._state_index).get_value()

    def _block_calc(self, block):
        n = self.n

        def calc(context, output: BasicVector):
            x = context.get_discrete_state(0).get_value()
            output.SetFromVector(x[block * n:(block + 1) * n])
        return calc

    def _scalar_calc(self, index):
        off = _N_BLOCKS * self.n + index

        def calc(context, output: BasicVector):
            output.SetAtIndex(0, context.get_discrete_state(0).GetAtIndex(off))
        return calc

    def split_log(self, data: np.ndarray) -> dict[str, np.ndarray]:
        """Named signals from samples of the ``log`` port (rows = samples)."""
        n = self.n
        sc = _N_BLOCKS * n
        out = {}
        for name, block in (("motor_current", _I_MOTOR), ("measured_current", _I_MEAS),
                            ("model_current", _I_DM), ("command_current", _I_CMD),
                            ("reference_position", _Q_REF), ("motor_position", _THETA),
                            ("motor_velocity", _OMEGA), ("encoder_position", _Q_ENC),
                            ("encoder_velocity", _V_ENC)):
            out[name] = data[:, block * n:(block + 1) * n]
        out["path_rate"] = data[:, sc + _RATE]
        out["adapt_request"] = data[:, sc + _ADAPT]
        return out

    def named_state(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """The discrete state vector as named arrays (``integral_rad_s``: int(e) dt)."""
        n = self.n
        out = self.split_log(np.asarray(x)[None, :])
        out = {k: v[0] for k, v in out.items()}
        out["integral_rad_s"] = np.asarray(x)[_INTEG * n:(_INTEG + 1) * n].copy()
        return out

    def _calc_torque(self, context, output: BasicVector):
        n = self.n
        x = context.get_discrete_state(0).get_value()
        v = self.arm_state_port.Eval(context)[n:]
        t = x[_N_BLOCKS * n + _STEP] * self.dt
        w = self.settings.warmup_factor(t)
        fric = w * (self.drives.coulomb_nm * np.tanh(v / self.settings.friction_smoothing_rad_s)
                    + self.drives.viscous_nm_s * v)
        tau = self.k_i * x[_I_MOTOR * n:(_I_MOTOR + 1) * n] - fric
        if self.elastic:    # an elastic joint's torque goes to its rotor (motor_torque)
            tau = np.where(self.elastic_mask, 0.0, tau)
        output.SetFromVector(tau)

    def _calc_motor_torque(self, context, output: BasicVector):
        n, m = self.n, self.rotor_index.size
        x = context.get_discrete_state(0).get_value()
        omega = np.zeros(n)
        omega[self.rotor_state_index] = self.motor_state_port.Eval(context)[m:]
        j = self.rotor_index
        omega = omega[j]
        w = self.settings.warmup_factor(x[_N_BLOCKS * n + _STEP] * self.dt)
        fric = w * (self.drives.coulomb_nm[j]
                    * np.tanh(omega / self.settings.friction_smoothing_rad_s)
                    + self.drives.viscous_nm_s[j] * omega)
        output.SetFromVector(self.k_i[j] * x[_I_MOTOR * n:(_I_MOTOR + 1) * n][j] - fric)

    def rotor_angles_at_start(self, q0: np.ndarray) -> np.ndarray:
        """Rotor angles of the start (at rest, wound up by the holding torque), rad,
        in the order of the rotors' actuators (``Rotors.joints``)."""
        j = self.rotor_index
        return q0[j] + self.k_i[j] * self.i_dm_table[0][j] / self.k_gear[j]

    # -- reaction -------------------------------------------------------------
    def reaction_length_s(self) -> float:
        """Time from the start of a reaction until its reference stands still, s."""
        ts = self.stop_time
        return ts if self.reaction_mode == "stop" else 1.5 * ts + self.retract_time

    def brake_time_s(self, t_react: float) -> float | None:
        """When the holding brakes engage after a reaction that began at ``t_react``
        (s): ``brake_delay_s`` after the reference stood still; None without brakes."""
        if not self.brakes or t_react < 0:
            return None
        return t_react + self.reaction_length_s() + self.brake_delay

    def reaction_time_s(self, context) -> float:
        """When the reaction began (s), -1 before one (this system's ``context``)."""
        return float(self.state_vector(context)[_N_BLOCKS * self.n + _T_REACT])

    def engage_brakes(self, context) -> None:
        """The drives go off (this system's ``context``): from the next update on,
        reference := encoder reading, I_DM = 0, integrator cleared, command current 0.
        Called by the loop that locks the joints (:func:`drake_plant.testbed.advance`)."""
        x = context.get_discrete_state(self._state_index).get_value().copy()
        x[_N_BLOCKS * self.n + _HOLD] = HOLD_BRAKED
        context.SetDiscreteState(self._state_index, x)

    def _rate(self, tau: float) -> tuple[float, float]:
        """Path rate r and its derivative r' (1/s) tau s after the reaction began."""
        ts = self.stop_time
        if self.reaction_mode == "stop":
            if tau < ts:
                return 1.0 - tau / ts, -1.0 / ts
            return 0.0, 0.0
        # retract: 1 -> -0.5 in ts, hold for retract_time, -0.5 -> 0 in ts / 2
        if tau < ts:
            return 1.0 - 1.5 * tau / ts, -1.5 / ts
        if tau < ts + self.retract_time:
            return -0.5, 0.0
        if tau < 1.5 * ts + self.retract_time:
            return -0.5 + (tau - ts - self.retract_time) / ts, 1.0 / ts
        return 0.0, 0.0

    def _lookup(self, table: np.ndarray, s: float) -> np.ndarray:
        N = table.shape[0]
        k0 = math.floor(s)
        f = s - k0
        a = table[k0 % N]
        if f < 1e-12:
            return a
        return a + f * (table[(k0 + 1) % N] - a)

    def _reaction_reference(self, s: float, tau: float, hold: float, q_enc: np.ndarray,
                            q_ref_held: np.ndarray):
        """The reference of a step tau s into a reaction (stop, retract, then hold).

        Returns ``(rate, q_ref, qd_ref, i_dm, hold, clear)``: the path rate, the joint
        reference, its rate, the model current, the hold flag after the step and whether
        the integrator is cleared. Stopped, the drives hold the position the arm actually
        reached (reference := encoder reading on the first stopped step, integrator
        cleared), as a stop with brakes does, rather than keep pushing towards a reference
        inside the obstacle.
        """
        rate, rate_dot = self._rate(tau)
        clear = False
        if rate == 0.0 and rate_dot == 0.0:
            if hold == HOLD_NONE:
                q_ref = q_enc.copy()
                clear = True
                hold = HOLD_SERVO
            else:
                q_ref = q_ref_held
            qd_ref = np.zeros(self.n)
            key = q_ref.tobytes()
            if self._hold_cache is None or self._hold_cache[0] != key:
                # I_DM of a still arm is constant: computed once per hold.
                self._hold_cache = (key, self.model.currents(q_ref, qd_ref, qd_ref))
            return rate, q_ref, qd_ref, self._hold_cache[1], hold, clear
        q_ref = self._lookup(self.ref.q, s)
        qd_tab = self._lookup(self.ref.qd, s)
        qdd_tab = self._lookup(self.ref.qdd, s)
        qd_ref = qd_tab * rate
        i_dm = self.model.currents(q_ref, qd_ref, qdd_tab * rate * rate + qd_tab * rate_dot)
        return rate, q_ref, qd_ref, i_dm, hold, clear

    # -- update ---------------------------------------------------------------
    def _update(self, context, discrete_state):
        n = self.n
        dt = self.dt
        x = context.get_discrete_state(0).get_value()
        sc = _N_BLOCKS * n
        s, t_react, step = x[sc + _S], x[sc + _T_REACT], int(x[sc + _STEP])
        hold = x[sc + _HOLD]
        t = step * dt
        qv = self.arm_state_port.Eval(context)
        q, v = qv[:n], qv[n:]
        if self.elastic:
            m = self.rotor_index.size
            rot = self.motor_state_port.Eval(context)
            theta, omega = q.copy(), v.copy()
            theta[self.rotor_state_index] = rot[:m]
            omega[self.rotor_state_index] = rot[m:]
        else:
            theta, omega = q, v
        # Encoders (motor side) and the drive's velocity estimate: all the controller sees.
        q_enc = self._encoder(theta)
        v_enc = (self.vel_lag * x[_V_ENC * n:(_V_ENC + 1) * n]
                 + (1.0 - self.vel_lag) * (q_enc - x[_Q_ENC * n:(_Q_ENC + 1) * n]) / dt)

        if self.reaction_mode != "none" and t_react < 0 and self.collision_port.HasValue(context):
            if self.collision_port.Eval(context)[0] > 0.5:
                t_react = t
        if t_react < 0:
            rate = 1.0
            k = int(round(s)) % self.ref.n_samples
            q_ref = self.ref.q[k]
            qd_ref = self.ref.qd[k]
            i_dm = self.i_dm_table[k]
        elif hold == HOLD_BRAKED:
            # Braked, drives off: no command (e = 0, e' = 0, I_DM = 0, no integral);
            # the path stands still.
            rate = 0.0
            q_ref = q_enc
            qd_ref = v_enc
            x = x.copy()
            x[_INTEG * n:(_INTEG + 1) * n] = 0.0
            i_dm = np.zeros(n)
        else:
            rate, q_ref, qd_ref, i_dm, hold, clear = self._reaction_reference(
                s, t - t_react, hold, q_enc, x[_Q_REF * n:(_Q_REF + 1) * n])
            if clear:
                x = x.copy()
                x[_INTEG * n:(_INTEG + 1) * n] = 0.0

        integ = x[_INTEG * n:(_INTEG + 1) * n]
        e = q_ref - q_enc
        i_cmd = i_dm + self.kp * e + self.ki * integ + self.kd * (qd_ref - v_enc)
        i_sat = np.minimum(np.maximum(i_cmd, -self.i_max), self.i_max)
        integ = integ + dt * (e + self.aw_gain * (i_sat - i_cmd))
        i_motor = self.lag * x[_I_MOTOR * n:(_I_MOTOR + 1) * n] + (1.0 - self.lag) * i_sat
        meas = i_motor + self.noise[min(step + 1, len(self.noise) - 1)]
        if self._quantise:
            meas = np.round(meas * self._inv_quant) * self.quant

        adapt = 1.0 if (self.adapt_request_s is not None and t >= self.adapt_request_s) else 0.0
        # Block order: _I_MOTOR, _INTEG, _I_MEAS, _I_DM, _I_CMD, _Q_REF, _THETA, _OMEGA,
        # _Q_ENC, _V_ENC; then the scalars _S, _RATE, _T_REACT, _ADAPT, _STEP, _HOLD.
        new = np.concatenate([i_motor, integ, meas, i_dm, i_sat, q_ref, theta, omega,
                              q_enc, v_enc, (s + rate, rate, t_react, adapt, step + 1.0, hold)])
        discrete_state.get_mutable_vector(0).SetFromVector(new)
        discrete_state.get_mutable_vector(1).SetFromVector(meas)
        discrete_state.get_mutable_vector(2).SetFromVector(i_dm)
        discrete_state.get_mutable_vector(3).SetAtIndex(0, adapt)
        if self._scale_varies:
            discrete_state.get_mutable_vector(self._scale_index).SetAtIndex(
                0, self._scale_table[int(round(s)) % self.ref.n_samples])

    # -- C backend ------------------------------------------------------------
    # The same step as _update and _calc_torque, with the per-joint arithmetic in C
    # (drake_plant.plant.cdrives): equal to the last bit (tests/test_drives_c.py).
    # Python copies the inputs into fixed buffers, decides the reaction (rare, kept
    # here: it calls the internal model) and writes the C code's result into the
    # state.
    @staticmethod
    def _choose_backend(backend: str) -> str:
        if backend != "auto":
            return backend
        from drake_plant.plant.native_library import DRIVES
        from vcs_fmu.native import library_path

        library_path(DRIVES.name)       # NativeLibraryError if missing or stale
        return "c"

    def _bind_kernel(self) -> None:
        from drake_plant.plant import cdrives

        n = self.n
        st = self.settings
        d = self.drives
        per_joint = dict(kp=self.kp, ki=self.ki, kd=self.kd, aw_gain=self.aw_gain,
                         i_max=self.i_max, enc_on=self._enc_on, enc_inv=self._enc_inv,
                         enc_step_rad=self.encoder_step_rad, quant=self.quant,
                         inv_quant=self._inv_quant, k_i=self.k_i, coulomb_nm=d.coulomb_nm,
                         viscous_nm_s=d.viscous_nm_s, elastic=self.elastic_mask)
        k = cdrives.DrivesKernel(
            n, self.dt, self.vel_lag, self.lag, self.adapt_request_s,
            (st.warmup_factor_start, st.warmup_tau_s, st.drift_per_hour), per_joint,
            self._quantise, self.ref.q, self.ref.qd, self.i_dm_table, self.noise,
            _N_BLOCKS * n + _N_SCALARS)
        if self.elastic:
            # theta, omega: the arm state with the rotors' in the elastic joints
            k.bind_motor_buffers(np.zeros(n), np.zeros(n))
        self._kernel = k
        self._k_mode = (cdrives.NORMAL, cdrives.ENCODERS, cdrives.REGULATE, cdrives.OFF)
        sc = _N_BLOCKS * n
        self._sc = sc
        # Views of the result, for the state groups of the signals.
        self._out_meas = k.out[_I_MEAS * n:(_I_MEAS + 1) * n]
        self._out_dm = k.out[_I_DM * n:(_I_DM + 1) * n]
        self._out_adapt = k.out[sc + _ADAPT:sc + _ADAPT + 1]
        self._reacts = self.reaction_mode != "none"

    def _calc_torque_c(self, context, output: BasicVector):
        k = self._kernel
        np.copyto(k.x, context.get_discrete_state(0).get_value())
        np.copyto(k.v, self.arm_state_port.Eval(context)[self.n:])
        # tanh by numpy, as the reference (its SIMD tanh is not the C library's)
        np.divide(k.v, self.settings.friction_smoothing_rad_s, out=k.tanh_v)
        np.tanh(k.tanh_v, out=k.tanh_v)
        k.torque()
        output.SetFromVector(k.tau)

    def _update_c(self, context, discrete_state):
        k = self._kernel
        x = k.x
        np.copyto(x, context.get_discrete_state(0).get_value())
        if self.elastic:
            qv = self.arm_state_port.Eval(context)
            n, m = self.n, self.rotor_index.size
            rot = self.motor_state_port.Eval(context)
            k.theta[:] = qv[:n]
            k.omega[:] = qv[n:]
            k.theta[self.rotor_state_index] = rot[:m]
            k.omega[self.rotor_state_index] = rot[m:]
        else:
            np.copyto(k.qv, self.arm_state_port.Eval(context))
        sc = self._sc
        t_react = x[sc + _T_REACT]
        s = x[sc + _S]                  # the path position of this step's reference
        if self._reacts and t_react < 0 and self.collision_port.HasValue(context):
            if self.collision_port.Eval(context)[0] > 0.5:
                t_react = int(x[sc + _STEP]) * self.dt
        if t_react < 0:
            k.update(self._k_mode[0])
        else:
            self._reaction_step_c(t_react)
        # (DiscreteValues.set_value: one call per group, half the cost of
        # get_mutable_vector(i).SetFromVector)
        discrete_state.set_value(0, k.out)
        discrete_state.set_value(1, self._out_meas)
        discrete_state.set_value(2, self._out_dm)
        discrete_state.set_value(3, self._out_adapt)
        if self._scale_varies:
            self._out_scale[0] = self._scale_table[int(round(s)) % self.ref.n_samples]
            discrete_state.set_value(self._scale_index, self._out_scale)

    def _reaction_step_c(self, t_react: float) -> None:
        """A step of a reaction (stop, retract, hold): the reference as in _update,
        into the kernel's buffers; encoders and regulator in C."""
        k = self._kernel
        n = self.n
        x = k.x
        sc = self._sc
        s, hold = x[sc + _S], x[sc + _HOLD]
        if hold == HOLD_BRAKED:
            k.update(self._k_mode[3])       # braked, drives off: the whole step (see _update)
            return
        t = int(x[sc + _STEP]) * self.dt
        k.update(self._k_mode[1])           # encoders: q_enc, v_enc into k.out
        rate, q_ref, qd_ref, i_dm, hold, clear = self._reaction_reference(
            s, t - t_react, hold, k.out[_Q_ENC * n:(_Q_ENC + 1) * n],
            x[_Q_REF * n:(_Q_REF + 1) * n])
        k.q_ref[:] = q_ref
        k.qd_ref[:] = qd_ref
        k.i_dm[:] = i_dm
        k.reaction[:] = (s + rate, rate, t_react, hold, 1.0 if clear else 0.0)
        k.update(self._k_mode[2])
