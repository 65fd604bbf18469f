"""The virtual collision sensor: the reference implementation (the specification).

Indri, Trapani, Lazzero, "Development of a Virtual Collision Sensor for
Industrial Robots", Sensors 2017, 17, 1148, Sections 2 to 5. The sensor sees
two signals per joint, the measured motor current I_i and the current I_DM,i
predicted by the controller's internal dynamic model, and nothing else; it
flags a collision on joint i when the filtered residue leaves a threshold made
of an on-line estimate of the model's error and a learned sensitivity.

This module (with :mod:`vcs_fmu.sensor_model_error`, step 4, and
:mod:`vcs_fmu.sensor_noise`) is the readable specification; the C core
(``vcs_fmu/csrc``) is what the FMU ships. Both perform the same floating-point
operations in the same order, and the back-to-back tests keep them equal to the
bit. Any change here is made there in the same commit. The readings of the paper it takes,
with their reasons and measurements: ``docs/design/paper-readings.md``.

One sample (the order of the steps is part of the specification)
----------------------------------------------------------------
0. Sensitivity FSM (Section 4, Figure 10), once for all joints: IDLE -> INIT
   on a rising edge of ``adapt_request`` (from any state; ignored with
   alpha = 1, the basic sensor: S_coll would equal S_Ident after Set, Section
   5); INIT -> LEARNING on the next sample; LEARNING -> ADAPT once
   ``learning_samples`` LEARNING samples have passed *and* the estimate is
   reliable: no joint's max(Coll_Ident, coll_bias_min) grew by more than
   ``learning_growth_tol`` over the last ``learning_stable_samples``, or at
   ``learning_max_samples`` LEARNING samples whatever the estimate. Leaving
   LEARNING applies the Set service (eq. 15) and the Adapt service (t_adapt
   unlocked); ADAPT -> IDLE on the next sample, the adaptation law (14) left
   active. :attr:`VirtualCollisionSensor.set_record` says when and why.

Per joint i, on a finite sample of both currents:

1. Pre-processing (Sections 3.2, 5): both currents through the same
   Butterworth low-pass (:func:`design_lowpass`, second-order sections in
   transposed direct form II, started at steady state on the first sample);
   backward differences give dI/dt, dI_DM/dt and d2I_DM/dt2.
2. Residue, eq. (1): R = I_f - I_DM,f.

Then, with every joint's I_DM,f and R known, the cycle envelope's clock and
test (beyond the paper, off by default: :mod:`vcs_fmu.envelope`), and per
joint:

3. Motion FSM (Sections 3.2, 3.2.1) from the derivative error
   e = dI/dt - dI_DM/dt, its on-line mean mu and standard deviation sigma
   (exponentially weighted, time constant ``noise_tau_s``; a plain mean and
   variance over the first ``stat_start_samples`` samples; sigma never below
   ``noise_floor``). A derivative is "outside the limits" when its magnitude
   exceeds noise_k sigma; its sign is then its trend. The FSM is a graph
   (Figure 6):

   - from **steady**: stay while |dI_DM/dt| <= steady_rate_limit and
     |d2I_DM/dt2| <= steady_accel_limit, otherwise go to **moving**;
   - from any other state: **steady** when both I_DM derivatives are within
     ``steady_entry_ratio`` times those limits; else, in this order,
     **impulse** when |e - mu| > impulse_k sigma; **moving** when
     |e - mu| <= noise_k sigma (Figure 8a) or both derivatives are outside the
     limits with the same sign (Figure 8b); otherwise **reversing** when the
     measured current changed trend last, **reversing_dm** when I_DM did (or
     neither yet);
   - an unsafe state (reversing, reversing_dm, impulse) goes back to moving
     only after ``unsafe_min_dwell_s`` in the unsafe states.
4. Model error. Steady, eqs. (7), (8): err_ss is the running maximum of |R|
   since the steady state was entered, ERR_ss = (|R(t_ss)| + sum err_ss) /
   (N + 1) with |R(t_ss)| the residue of the sample before the entry; m_err
   takes ERR_ss on the entry sample and every T_s after it. Unsteady, eqs.
   (9) to (11): err_us is the running maximum of |R| since an unsteady state
   was entered, pushed into a ring buffer of ``us_buffer_len`` samples kept
   across unsteady intervals; ERR_us is its mean (eq. 11), est_err = ERR_us +
   3 sqrt(mean of (ERR_us - err_us)^2) (eq. 10), m_err = delta est_err +
   (1 - delta) err_us (eq. 9). A moving sample (and the first unsteady one)
   enters the estimator here, as it is not tested; an unsafe sample is tested
   with the m_err of the samples before the unsafe episode plus
   ``unsafe_model_ratio`` times the change of the filtered I_DM since the
   episode began (a model error scales the current the model predicts: a move
   faster than any before is not flagged through a model error held from a
   slower one), and enters the estimator in step 10.
5. Sensitivity, eq. (14): with the adaptation active Coll_bias = C +
   exp(-t_adapt / tau_a) (Coll_0 - C), C = max(Coll_Ident, floor), floor =
   max(coll_bias_min, noise_bias_k sigma_R) with sigma_R the residue's noise
   (the steady spread of e times :func:`residue_noise_ratio`); before any
   adaptation (Remark 3) Coll_bias = Coll_bias0.
6. Thresholds: S = m_err + Coll_bias (eq. 4), S_coll = alpha S (eq. 17),
   S_Ident = m_err + Coll_Ident (eq. 12).
7. Collision test, eq. (3): |R| > S_coll times the sample's supervision
   scale (0: muted), in every state but moving.
8. Bias estimation block (Figure 9), in parallel with the test (Figure 12b)
   where the test runs: if |R| > S_Ident, Coll_Ident = |R| - m_err (eq. 13);
   with the adaptation active a new estimate k: Coll_0 = Coll_bias,
   t_adapt = 0 (eq. 16), for this joint only. After the Set service the
   samples of a flagged episode (a flag until |R| has been back under
   S_Ident for T_s) do not teach, unless the episode is the
   ``recurrence_cycles``-th in a row to start at the same point of the
   program (I_DM, on a later pass): a model change, applied at once.
9. With the adaptation active, t_adapt advances by dt.
10. Learning after the test, never from a sample whose |R| > S_coll: an
    unsafe sample enters eqs. (9)-(11); a steady or moving one the noise
    statistics of step 3 with e - mu clipped to the noise limits (so a contact
    under the threshold widens them, by up to about 0.8 % per sample), and a
    steady one also the residue-noise variance of step 5. At a supervision
    scale other than 1 nothing is learned (step 4 holds m_err; eq. 7 restarts
    afresh after); during ``startup_hold_s`` the scale is 0 but the noise
    statistics learn. A NaN scale counts as 1.

Then the envelope's learning (:func:`vcs_fmu.envelope.envelope_learn`).

Which reading of the paper, and why (``docs/design/paper-readings.md``)
------------------------------------------------------------------------
- The basic sensor (Remark 4) is S = m_err + Coll_bias0 with alpha = 1.
- The unsafe states are tested (Section 3.2 calls them "surely unsafe"), with
  the model error of the samples before the unsafe episode, as eq. (8) holds
  the steady one: err_us including the tested sample would give m_err >=
  (1 - delta) |R| and leave the test blind for delta <= 1 - 1/alpha. It grows
  with I_DM's change during the episode by ``unsafe_model_ratio``.
- Steady is left for moving (Section 3.2), with an entry hysteresis and a
  minimum unsafe dwell so that the FSM does not chatter.
- The noise limits learn the noise, not a contact (step 10), and their floor
  sits under the noise of the filtered derivatives.
- Learning ends on a reliable estimate (Section 4), as step 0 says.
- The bias block runs in parallel with the test (Figures 9 and 12b).

Kept as published: no test in the moving state, so a collision that starts
while moving and stops growing before the state changes is absorbed into
m_err (eqs. 7, 9) unflagged; Coll_Ident only grows (eq. 13).

Input faults
------------
A NaN or infinite sample on either current of joint i sets ``input_fault[i]``
and asserts ``collision[i]``: a sensor that cannot see must stop the robot.
The joint's state is left as it was (the sample never enters the filters or
the statistics), its other outputs hold their last values, and it resumes with
the next finite sample.

Beyond the paper: cycle envelope
--------------------------------
``SensorParams(cycle_envelope=True)`` adds a second test that runs in every
state, the moving state included, against the band the residue kept at the
same point of the repeating program during learning; its specification is
:mod:`vcs_fmu.envelope`, its design ``docs/design/envelope.md``. The paper's
outputs stay those of the paper's sensor, except that ``collision[i]`` is the
OR of both tests, and a sample the envelope flags on joint i stays out of that
joint's learning: out of the estimator of step 4, the bias block of step 8 and
step 10 (it is still reported with the m_err the estimator would give with it).
"""

from __future__ import annotations

import math

import numpy as np

from vcs_fmu.envelope import (
    ARMED,
    STANDBY,
    EnvelopeMode,
    envelope_acknowledge,
    envelope_episode_starts,
    envelope_learn,
    envelope_test,
)
from vcs_fmu.lowpass import (
    design_lowpass,
    filter_steady_start,
    filter_step_pair,
    residue_noise_ratio,
)
from vcs_fmu.params import SensorParams
from vcs_fmu.sensor_model_error import (
    model_error_steady,
    model_error_unsafe,
    model_error_unsteady,
    unsteady_estimate,
)
from vcs_fmu.sensor_noise import noise_sigma, noise_statistics
from vcs_fmu.sensor_outputs import (
    SensorSample,
    SensorTrace,
    as_vector,
    check_run_inputs,
    per_joint_arrays,
    set_record,
)
from vcs_fmu.sensor_state import (
    IMPULSE,
    MOVING,
    REVERSING,
    REVERSING_DM,
    STEADY,
    UNSAFE_STATES,
    AdaptState,
    JointState,
    SensorState,
    _Joint,
)
from vcs_fmu.signals import PER_JOINT_OUTPUTS, TRACE_DTYPES

__all__ = [
    "AdaptState",
    "JointState",
    "SensorSample",
    "SensorState",
    "SensorTrace",
    "VirtualCollisionSensor",
    "check_run_inputs",
    "design_lowpass",
    "set_record",
]


class VirtualCollisionSensor:
    """The virtual collision sensor of Indri et al. (2017), n joints.

    Parameters
    ----------
    params : SensorParams, optional
        Every parameter; default ``SensorParams()`` (6 joints, 1 kHz).

    Notes
    -----
    The algorithm, step by step with its equation numbers, is in the module
    docstring; the methods after ``_update`` are its steps, in its order, with
    the model-error estimators of step 4 in :mod:`vcs_fmu.sensor_model_error`
    and the noise statistics of steps 3 and 10 in :mod:`vcs_fmu.sensor_noise`. Feed
    one sample at a time with :meth:`step`, or whole arrays with :meth:`run`;
    both give the same results. :meth:`get_state` and :meth:`set_state` copy
    and restore the whole state (a co-simulation master may roll a step back).

    Examples
    --------
    >>> sensor = VirtualCollisionSensor(SensorParams(n_joints=2))
    >>> out = sensor.step([1.0, 2.0], [1.0, 2.0])
    >>> bool(out.collision_any)
    False
    """

    def __init__(self, params: SensorParams | None = None) -> None:
        self.params = params if params is not None else SensorParams()
        if not isinstance(self.params, SensorParams):
            raise TypeError("params must be a SensorParams")
        p = self.params
        # (b0, b1, b2, a1, a2) per section, plain floats for the scalar loop
        self._sos = [tuple(float(v) for v in (s[0], s[1], s[2], s[4], s[5]))
                     for s in design_lowpass(p)]
        self._noise_ratio = residue_noise_ratio(self._sos, p)
        # Derived once from the (frozen) parameters, with the operations each
        # sample would otherwise repeat.
        self._inv_dt = 1.0 / p.dt
        self._noise_weight = p.dt / p.noise_tau_s      # of the noise statistics (step 10)
        self._growth_factor = 1.0 + p.learning_growth_tol
        self._ts_samples = p.ts_steady_samples
        self._rebase_samples = p.steady_rebase_samples
        self._dwell_samples = p.unsafe_min_dwell_samples
        self._learning_samples = p.learning_samples
        self._learning_stable_samples = p.learning_stable_samples
        self._learning_max_samples = p.learning_max_samples
        self._hold_samples = p.startup_hold_samples
        self._stat_start = p.stat_start_samples
        # I_DM tolerance of "the same point of the program" (step 8), per joint
        self._rep_tol = [p.recurrence_match * c for c in p.coll_bias0]
        self._blind_samples = p.blind_check_samples
        self._blind_floor2 = p.blind_floor_a * p.blind_floor_a
        self._blind_scale2 = p.blind_scale_limit * p.blind_scale_limit
        self._blind_sens2 = p.blind_sensitivity_limit * p.blind_sensitivity_limit
        # the steady limits of row 1 times steady_entry_ratio: the entry hysteresis
        self._rate_entry = [p.steady_entry_ratio * v for v in p.steady_rate_limit]
        self._accel_entry = [p.steady_entry_ratio * v for v in p.steady_accel_limit]
        self.reset()

    # -- state ---------------------------------------------------------------
    def reset(self) -> None:
        """Return to the state after construction."""
        self._state = SensorState.initial(self.params, len(self._sos))

    def get_state(self) -> SensorState:
        """An independent copy of the whole state, for :meth:`set_state`."""
        return self._state.copy()

    def set_state(self, state: SensorState) -> None:
        """Restore a state taken by :meth:`get_state` (of a sensor with the same n)."""
        if not isinstance(state, SensorState) or len(state.joints) != self.params.n_joints:
            raise ValueError("state: not a SensorState of a sensor with the same n_joints")
        self._state = state.copy()

    @property
    def set_time(self) -> float | None:
        """Time at which the Set service applied the learned sensitivity, s."""
        return self._state.set_time

    @property
    def set_record(self) -> dict:
        """When the Set service applied and why (Section 4: "the imposed learning
        time has passed and a reliable Coll_Ident vector has been determined").

        Returns a dict with ``set_time`` (s, None before Set),
        ``learning_end_time`` (s, when the learning time had passed, None
        before) and ``last_growth_time`` (s, last growth of any joint's
        Coll_Ident by more than ``learning_growth_tol`` since Init); times
        from the first sample, as ``set_time``.
        """
        S = self._state
        return set_record(self.params, None if S.set_k < 0 else S.set_k,
                          None if S.learn_end_k < 0 else S.learn_end_k, S.growth_k,
                          S.set_by_limit)

    @property
    def adapt_state(self) -> AdaptState:
        """Current state of the sensitivity FSM."""
        return AdaptState(self._state.adapt_state)

    @property
    def coll_ident(self) -> np.ndarray:
        """Coll_Ident per joint (eq. 13), in A."""
        return np.array([j.c_ident for j in self._state.joints])

    @property
    def envelope_mode(self) -> EnvelopeMode:
        """Mode of the cycle envelope: ``vcs_fmu.envelope.OFF``, ``WAITING`` (no
        adaptation request yet), ``LEARNING``, ``ARMED`` (testing) or ``STANDBY``."""
        return self._state.envelope.mode

    # -- one sample ------------------------------------------------------------
    def step(self, measured_current, model_current, adapt_request: bool = False,
             supervision_scale: float = 1.0, acknowledge: bool = False) -> SensorSample:
        """Process one sample.

        Parameters
        ----------
        measured_current : array_like, shape (n,)
            I_i, measured motor currents, in A.
        model_current : array_like, shape (n,)
            I_DM,i, currents of the internal dynamic model (eq. 2), in A.
        adapt_request : bool
            AdaptReq; its rising edge starts Init, Learning, Set, Adapt.
        supervision_scale : float
            1 normal supervision; above 1 less sensitive (both tests' thresholds
            times the scale), below 1 more sensitive, 0 (or below) muted; while it
            is not 1 nothing is learned. NaN counts as 1.
        acknowledge : bool
            Its rising edge (after a stop) says the latest flagged episode was no
            collision: it teaches the test that flagged it, where it flagged (the
            paper's test: the Coll_Ident of the episode applied at once; the envelope:
            the band of the bins it flagged), and nothing else.

        Returns
        -------
        SensorSample
        """
        n = self.params.n_joints
        meas = as_vector("measured_current", measured_current, n)
        model = as_vector("model_current", model_current, n)
        per_joint = per_joint_arrays(self._update(meas, model, bool(adapt_request),
                                                  float(supervision_scale), bool(acknowledge)))
        return SensorSample(**per_joint, collision_any=bool(per_joint["collision"].any()),
                            adapt_state=self._state.adapt_state,
                            envelope_standby=self._state.envelope.mode == STANDBY,
                            envelope_armed=self._state.envelope.mode == ARMED)

    def run(self, measured_current, model_current, adapt_request=None,
            progress=None, supervision_scale=None, acknowledge=None) -> SensorTrace:
        """Process whole arrays, sample after sample, from the current state.

        Parameters
        ----------
        measured_current, model_current : array_like, shape (T, n)
            Currents in A.
        adapt_request : array_like of bool, shape (T,), optional
            AdaptReq per sample (default: never).
        progress : callable, optional
            Called as ``progress(k, T)`` every 10,000 samples.
        supervision_scale : array_like of float, shape (T,), optional
            The ``supervision_scale`` of :meth:`step` per sample (default: 1).
        acknowledge : array_like of bool, shape (T,), optional
            The ``acknowledge`` of :meth:`step` per sample (default: never).

        Returns
        -------
        SensorTrace
        """
        n = self.params.n_joints
        meas, model, req_arr, scale_arr = check_run_inputs(
            n, measured_current, model_current, adapt_request, supervision_scale)
        T = meas.shape[0]
        req = [False] * T if req_arr is None else [bool(v) for v in req_arr]
        scale = [1.0] * T if scale_arr is None else scale_arr.tolist()
        if acknowledge is None:
            ack = [False] * T
        else:
            ack_arr = np.asarray(acknowledge).reshape(-1)
            if ack_arr.shape[0] != T:
                raise ValueError(f"acknowledge: expected {T} samples, got {ack_arr.shape[0]}")
            ack = [bool(v) for v in ack_arr]
        t0 = self._state.k
        # one flat list per output, sample after sample (no list kept per sample:
        # millions of them would keep the garbage collector busy)
        cols = [[] for _ in PER_JOINT_OUTPUTS]
        extend = [c.extend for c in cols]
        adapt = []
        standby = []
        armed = []
        meas_l = meas.tolist()
        model_l = model.tolist()
        for k in range(T):
            for add, values in zip(extend, self._update(meas_l[k], model_l[k], req[k],
                                                                scale[k], ack[k]),
                                   strict=True):
                add(values)
            adapt.append(self._state.adapt_state)
            standby.append(self._state.envelope.mode == STANDBY)
            armed.append(self._state.envelope.mode == ARMED)
            if progress is not None and k % 10_000 == 0:
                progress(k, T)
        per_joint = {name: a.reshape(T, n) for name, a in per_joint_arrays(cols).items()}
        return SensorTrace(
            time=(t0 + np.arange(T)) * self.params.dt, **per_joint,
            collision_any=per_joint["collision"].any(axis=1),
            adapt_state=np.array(adapt, dtype=TRACE_DTYPES["enum"]),
            envelope_standby=np.array(standby, dtype=TRACE_DTYPES["bool"]),
            envelope_armed=np.array(armed, dtype=TRACE_DTYPES["bool"]),
        )

    def advance(self, state: SensorState, measured_current: list[float],
                model_current: list[float], adapt_request: bool,
                supervision_scale: float = 1.0, acknowledge: bool = False) -> tuple:
        """Advance ``state`` by one sample, in place, and make it this sensor's state.

        For a host that keeps the state itself (the Drake system keeps it in
        its context): no copy and no input check. The currents are lists of
        n floats in A.

        Returns
        -------
        The per-joint outputs of the sample, one list each, in the order of
        :data:`vcs_fmu.signals.PER_JOINT_OUTPUTS`.
        """
        self._state = state
        return self._update(measured_current, model_current, adapt_request,
                            supervision_scale, acknowledge)

    # -- the algorithm: one sample, the steps of the module docstring in order ---
    def _update(self, meas, model, req: bool, scale: float, ack: bool = False) -> tuple:
        """One sample for all joints; returns the per-joint output lists."""
        S = self._state
        joints = S.joints
        n = len(joints)
        if scale != scale:
            scale = 1.0                  # NaN: normal supervision
        if S.k < self._hold_samples:
            scale = 0.0                  # the start-up hold: the sensor only watches
        S.supervision_scale = scale
        self._sensitivity_fsm(req)                                  # step 0
        if ack and not S.ack_prev:
            self._acknowledge()
        S.ack_prev = ack
        learning = S.adapt_state == AdaptState.INIT or S.adapt_state == AdaptState.LEARNING
        fault = [False] * n
        for i in range(n):
            j = joints[i]
            x_i = meas[i]
            x_m = model[i]
            if math.isfinite(x_i) and math.isfinite(x_m):
                self._preprocess(j, x_i, x_m)                       # step 1
                j.o_res = j.yi - j.ym                                    # step 2, eq. (1)
            else:
                fault[i] = True          # input fault: the joint's state holds
        residue = [j.o_res for j in joints]
        ym = [j.ym for j in joints]
        env = S.envelope
        flagged, env_tested = envelope_test(env, self.params, ym, residue, fault,
                                S.adapt_state == AdaptState.INIT, S.supervision_scale,
                                            [j.init and j.state != MOVING for j in joints])
        collision = [True] * n           # asserted on an input fault
        tested_flag = False
        for i in range(n):
            if not fault[i]:
                paper = self._joint_steps(i, joints[i], flagged[i], learning, scale)
                collision[i] = paper or flagged[i]
                if collision[i]:
                    if not tested_flag:
                        tested_flag = True
                        self._flagged_sample()
                    if paper:
                        x = abs(residue[i]) - joints[i].m_err
                        if x > joints[i].ack_peak:
                            joints[i].ack_peak = x
        if not tested_flag and S.ack_quiet < self._ts_samples:
            S.ack_quiet += 1
        envelope_learn(env, self.params, ym, residue, collision, fault, S.supervision_scale)
        for i in range(n):
            if not fault[i]:
                self._can_see(joints[i], scale == 1.0 and learning,      # step 11
                              S.adapt_active, collision[i])
        S.k += 1
        S.last = (residue, [j.m_err for j in joints], [j.o_cb for j in joints],
                  [j.o_thr for j in joints], [j.o_thri for j in joints], collision,
                  [j.state for j in joints], fault, flagged, env_tested,
                  [j.o_blind for j in joints])
        return S.last

    def _can_see(self, j: _Joint, learn: bool, active: bool, flagged: bool) -> None:
        """Step 11, beyond the paper: ``cannot_see`` of a joint (SensorParams.blind_*).

        Judged on the samples an adaptation learns from (``learn``: Init and Learning,
        supervision scale 1), which the paper asks to be collision-free, and held
        after the Set service: the joint flagged (``flagged``: either test) in more of
        them than not; or, from the sums
        of the squared filtered currents of the samples not flagged, the measured and
        model currents of another scale (rms ratio over ``blind_scale_limit``, each at
        least ``blind_floor_a``), or after the Set service a Coll_bias over
        ``blind_sensitivity_limit`` times the rms of the currents. A collision is left
        out of the sums; a sensor flagging most of the time is itself one that cannot
        see. Compared as sums (no square root: the same in C to the bit)."""
        if learn:
            if flagged:
                j.bl_f += 1
            else:
                j.bl_n += 1
                j.bl_mm += j.yi * j.yi
                j.bl_dm += j.ym * j.ym
        n = j.bl_n
        if n + j.bl_f < self._blind_samples:
            j.o_blind = False
            return
        if j.bl_f > n:
            j.o_blind = True
            return
        a = j.bl_mm
        b = j.bl_dm
        fl = self._blind_floor2 * n
        big = a if a > b else b
        if big < fl:
            big = fl
        lim = self._blind_scale2
        j.o_blind = (a > lim * (b if b > fl else fl) or b > lim * (a if a > fl else fl)
                     or (active and (j.o_cb * j.o_cb) * n > self._blind_sens2 * big))

    def _joint_steps(self, i: int, j: _Joint, flagged: bool, learning: bool,
                     scale: float) -> bool:
        """Steps 3 to 10 of joint i, after its steps 1 and 2; ``flagged``: the
        envelope's test flagged this sample of the joint; ``scale``: the sample's
        supervision scale (learning only at 1). Returns the paper's test."""
        p = self.params
        r_abs = abs(j.o_res)
        active = self._state.adapt_active
        learn = scale == 1.0

        # 3. Motion FSM (Sections 3.2, 3.2.1, Figure 6).
        sigma = noise_sigma(j, p.noise_floor[i])
        band = p.noise_k * sigma                 # the noise limits mu +/- band
        dev = (j.di - j.dm) - j.mu               # e - mu
        prev = j.state if j.init else None       # None: the first sample
        state = self._motion_fsm(i, j, prev, sigma, band, dev)

        # 4. Model error: steady (eqs. 7, 8) or unsteady (eqs. 9-11).
        entering_unsteady = prev == STEADY or prev is None
        if state == STEADY:
            m_err = model_error_steady(j, prev, r_abs, learn, self._ts_samples)
        elif state == MOVING or entering_unsteady:
            m_err = model_error_unsteady(p, j, r_abs, entering_unsteady,
                                         flagged or not learn)
        else:
            # unsafe: that of the samples before, grown with I_DM's change since the
            # episode began (a model error scales the current the model predicts)
            m_err = model_error_unsafe(p, j, prev not in UNSAFE_STATES)
        j.m_err = m_err

        # 5. Sensitivity, eq. (14).
        cb = self._coll_bias(j, active)

        # 6. Thresholds, eqs. (4), (17), (12).
        thr = p.alpha * (m_err + cb)
        thri = m_err + j.c_ident

        # 7. Collision test, eq. (3), skipped in the moving state, against the
        # threshold times the supervision scale (muted at 0).
        tested = state != MOVING
        col = tested and scale > 0.0 and r_abs > scale * thr
        # A still joint flagged for steady_rebase_s without a break: eq. (7) starts
        # afresh from the next sample (a changed model, not a collision).
        if state == STEADY and col and learn:
            j.ss_flagged_n += 1
            if self._rebase_samples and j.ss_flagged_n >= self._rebase_samples:
                j.ss_restart = True
                j.ss_flagged_n = 0
        else:
            j.ss_flagged_n = 0
        j.r_prev = r_abs
        j.init = True
        j.o_cb = cb
        j.o_thr = thr
        j.o_thri = thri

        # 8. Bias estimation block (Figure 9), in parallel with the test; after
        # the Set service, not from a flagged episode unless it recurs.
        if j.rep_n > 0 and not j.rep_away and abs(j.ym - j.rep_ym) > self._rep_tol[i]:
            j.rep_away = True             # the program left the point of the last episode
        if active and (col or flagged):
            if not j.ep:
                self._episode_starts(i, j)
            j.ep_quiet = 0
        elif j.ep:
            if r_abs > thri:
                j.ep_quiet = 0
            else:
                j.ep_quiet += 1
                if j.ep_quiet >= self._ts_samples:
                    j.ep = False          # back under S_Ident for T_s: the episode is over
        if tested and r_abs > thri and not flagged and learn \
                and not (active and j.ep and not j.ep_teach):
            self._bias_estimation(i, j, r_abs, m_err, cb, learning, active, active and j.ep)

        # 9. t_adapt advances by dt.
        if active:
            j.adapt_count += 1

        # 10. Learning after the test, not from a sample over either threshold.
        # During the start-up hold the noise statistics learn (the motion FSM needs
        # its limits when the hold ends); at a supervision scale other than 1 nothing.
        if not (r_abs > thr or flagged):
            if state in UNSAFE_STATES:
                if learn and not entering_unsteady:
                    unsteady_estimate(p, j, r_abs, keep=True)
            elif learn or self._state.k < self._hold_samples:
                noise_statistics(j, dev, band, state == STEADY, self._noise_weight,
                                 self._stat_start)
        return col

    def _sensitivity_fsm(self, req: bool) -> None:
        """Step 0: the sensitivity FSM of Figure 10 and its services Init, Set, Adapt."""
        p = self.params
        S = self._state
        edge = req and not S.req_prev
        S.req_prev = req
        st = S.adapt_state
        if edge:
            # Init service: Coll_Ident = 0, t_adapt = 0 and locked.
            st = AdaptState.INIT
            S.adapt_active = False
            if p.alpha <= 1.0:
                # alpha = 1 is the basic sensor: S_coll would equal S_Ident
                # after Set (Section 5), so the request is ignored
                return
            for i, j in enumerate(S.joints):
                j.adapt_count = 0
                j.c_ident = 0.0
                j.g_ref = p.coll_bias_min[i]
                j.c0 = j.o_cb            # continue from the applied sensitivity
                j.ep = False
                j.rep_n = 0
                j.bl_n = 0               # step 11 judges the currents afresh
                j.bl_f = 0
                j.bl_mm = 0.0
                j.bl_dm = 0.0
            S.growth_k = S.k
            S.learn_end_k = -1
            S.set_k = -1
            S.set_by_limit = False
            S.set_time = None
            S.adapt_state = st
            return
        if st == AdaptState.INIT:
            st = AdaptState.LEARNING
            S.learn_count = 0
        elif st == AdaptState.ADAPT:
            st = AdaptState.IDLE
        if st == AdaptState.LEARNING:
            if S.learn_count >= self._learning_samples:
                if S.learn_end_k < 0:
                    S.learn_end_k = S.k
                stable = S.k - S.growth_k >= self._learning_stable_samples
                if stable or S.learn_count >= self._learning_max_samples:
                    # LearningEnd on a reliable estimate (no joint's Coll_Ident grew
                    # for learning_stable_s) or at learning_max_s. Set service
                    # (eq. 15), then Adapt.
                    for i, j in enumerate(S.joints):
                        j.c_target = max(j.c_ident, self._bias_floor(i, j))
                        j.c0 = j.c_target
                        j.adapt_count = 0
                    S.adapt_active = True
                    S.set_time = S.k * p.dt
                    S.set_k = S.k
                    S.set_by_limit = not stable
                    st = AdaptState.ADAPT
            S.learn_count += 1
        S.adapt_state = st

    def _flagged_sample(self) -> None:
        """A sample flagged by either test: after T_s without one, a new flagged
        episode, the one an ``acknowledge`` teaches."""
        S = self._state
        if S.ack_quiet >= self._ts_samples:
            for j in S.joints:
                j.ack_peak = 0.0
            envelope_episode_starts(S.envelope)
        S.ack_quiet = 0

    def _acknowledge(self) -> None:
        """``acknowledge`` (its rising edge): the latest flagged episode was no collision.
        Each joint the paper's test flagged in it learns the episode's estimate of eq. (13),
        the largest abs(R) - m_err flagged, applied at once (as Set applies the learned
        estimate; before any adaptation as Coll_bias, Remark 3); the envelope takes the
        bins it flagged into their bands. Nothing else changes."""
        S = self._state
        for i, j in enumerate(S.joints):
            if j.ack_peak > 0.0:
                if j.ack_peak > j.c_ident:
                    j.c_ident = j.ack_peak
                if S.adapt_active:
                    j.c_target = max(j.c_ident, self._bias_floor(i, j))
                    j.c0 = j.c_target
                    j.adapt_count = 0
                elif j.ack_peak > j.c0:
                    j.c0 = j.ack_peak
                j.ack_peak = 0.0
        envelope_acknowledge(S.envelope)

    def _preprocess(self, j: _Joint, x_i: float, x_m: float) -> None:
        """Step 1: the same low-pass on both currents, then backward differences."""
        sos = self._sos
        first = not j.init
        if first:
            filter_steady_start(sos, j.zi, x_i)
            filter_steady_start(sos, j.zm, x_m)
        y_i, y_m = filter_step_pair(sos, j.zi, j.zm, x_i, x_m)
        if first:
            j.yi = y_i
            j.ym = y_m
        inv_dt = self._inv_dt
        d_m = (y_m - j.ym) * inv_dt
        j.di = (y_i - j.yi) * inv_dt
        j.ddm = (d_m - j.dm) * inv_dt
        j.dm = d_m
        j.yi = y_i
        j.ym = y_m

    def _motion_fsm(self, i: int, j: _Joint, prev: JointState | None, sigma: float,
                         band: float, dev: float) -> JointState:
        """Step 3: the motion FSM (Section 3.2, Figures 6 and 8); the graph of the
        module docstring. ``prev`` is None on the first sample (any state may follow)."""
        p = self.params
        d_i = j.di
        d_m = j.dm
        s_i = 1 if d_i > band else (-1 if d_i < -band else 0)
        s_m = 1 if d_m > band else (-1 if d_m < -band else 0)
        if s_m != 0 and s_m != j.trend_dm:
            j.trend_dm = s_m
            j.last_changed_i = False
        if s_i != 0 and s_i != j.trend_i:
            j.trend_i = s_i
            j.last_changed_i = True
        rate_m = abs(d_m)
        acc_m = abs(j.ddm)
        if prev == STEADY:
            # steady is left, for the moving state, past its limits
            if rate_m > p.steady_rate_limit[i] or acc_m > p.steady_accel_limit[i]:
                state = MOVING
            else:
                state = STEADY
        elif rate_m <= self._rate_entry[i] and acc_m <= self._accel_entry[i]:
            state = STEADY                 # I_DM steady, within the hysteresis
        elif abs(dev) > p.impulse_k * sigma:
            state = IMPULSE
        elif abs(dev) <= band:
            state = MOVING                 # Figure 8a
        elif s_i != 0 and s_i == s_m:
            state = MOVING                 # Figure 8b
        elif j.last_changed_i:
            state = REVERSING
        else:
            state = REVERSING_DM
        was_unsafe = prev in UNSAFE_STATES
        if state == MOVING and was_unsafe and j.unsafe_n < self._dwell_samples:
            state = prev                   # minimum dwell in the unsafe states
        if state in UNSAFE_STATES:
            j.unsafe_n = j.unsafe_n + 1 if was_unsafe else 1
        j.state = state
        return state

    def _coll_bias(self, j: _Joint, active: bool) -> float:
        """Step 5: Coll_bias of eq. (14); Coll_0 until an adaptation (Remark 3)."""
        if not active:
            return j.c0
        decay = math.exp(-(j.adapt_count * self.params.dt) / self.params.tau_a_s)
        return j.c_target + decay * (j.c0 - j.c_target)

    def _episode_starts(self, i: int, j: _Joint) -> None:
        """Step 8, after the Set service: a flagged episode starts on joint i. It
        teaches when it is the ``recurrence_cycles``-th in a row to start at the same
        point of the program (I_DM within ``recurrence_match`` of the previous) on a
        later pass (I_DM left that point in between); on the same pass (the release
        of a held contact) it goes on as the episode before."""
        j.ep = True
        if j.rep_n > 0 and not j.rep_away:
            return
        if j.rep_n > 0 and abs(j.ym - j.rep_ym) <= self._rep_tol[i]:
            j.rep_n += 1
        else:
            j.rep_n = 1
        j.rep_ym = j.ym
        j.rep_away = False
        j.ep_teach = j.rep_n >= self.params.recurrence_cycles

    def _bias_estimation(self, i: int, j: _Joint, r_abs: float, m_err: float, cb: float,
                         learning: bool, active: bool, recurring: bool) -> None:
        """Step 8, |R| > S_Ident: Coll_Ident by eq. (13); a new estimate k, eq. (16),
        applied at once in a recurring episode (a model change, as Set applies)."""
        j.c_ident = r_abs - m_err
        if learning and j.c_ident > j.g_ref * self._growth_factor:
            # the value Set would apply, max(Coll_Ident, coll_bias_min), grew
            j.g_ref = j.c_ident
            self._state.growth_k = self._state.k
        if active:
            j.c_target = max(j.c_ident, self._bias_floor(i, j))
            j.c0 = j.c_target if recurring else cb
            j.adapt_count = 0

    def _bias_floor(self, i: int, j: _Joint) -> float:
        """Smallest Coll_bias the Set service or a new estimate applies on joint i:
        max(coll_bias_min, noise_bias_k sigma_R)."""
        f = self.params.noise_bias_k * (math.sqrt(j.var_ss) * self._noise_ratio)
        mn = self.params.coll_bias_min[i]
        return f if f > mn else mn
