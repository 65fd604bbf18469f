"""The virtual collision sensor: the reference implementation (the specification).

Indri, Trapani, Lazzero, "Development of a Virtual Collision Sensor for
Industrial Robots", Sensors 2017, 17, 1148, Sections 2 to 5. The sensor sees
two signals per joint, the measured motor current I_i and the current I_DM,i
predicted by the controller's internal dynamic model, and nothing else.

This module is the readable specification; ``vcs_fmu/csrc/vcs_core.c`` is the
C implementation the FMU ships. Both perform the same floating-point
operations in the same order, and a back-to-back test keeps them equal. Any
change here is made there in the same commit.

One sample, per joint i (the order of the steps is part of the specification)
-------------------------------------------------------------------------------
0. Sensitivity FSM (Section 4, Figure 10), once for all joints, at the start
   of the sample: IDLE -> INIT on a rising edge of ``adapt_request`` (from any
   state; ignored with alpha = 1, the basic sensor: S_coll would equal S_Ident
   after Set, Section 5); INIT -> LEARNING on the next sample; LEARNING ->
   ADAPT once ``params.learning_samples`` LEARNING samples have passed *and*
   the estimate is reliable (Section 4: "until the imposed learning time has
   passed and a reliable Coll_Ident vector has been determined"): no joint's
   max(Coll_Ident, coll_bias_min) grew by more than ``learning_growth_tol``
   over the last ``learning_stable_samples`` (one cycle by default). Leaving
   LEARNING applies the Set service (eq. 15) and the Adapt service (t_adapt
   unlocked); ADAPT -> IDLE on the next sample, with the adaptation law (14)
   left active. :attr:`VirtualCollisionSensor.set_record` says when and why.
1. Pre-processing (Sections 3.2, 5): both currents through the same
   Butterworth low-pass (``filter_order``, ``filter_cutoff_hz``, designed by
   :func:`scipy.signal.butter` for the sample rate 1/dt, run as second-order
   sections in transposed direct form II, started at steady state on the first
   sample); backward differences give dI/dt and d2I/dt2 of both.
2. Residue, eq. (1): R = I_f - I_DM,f (both filtered).
3. Motion FSM (Sections 3.2, 3.2.1), from the derivative error
   e = dI/dt - dI_DM/dt, its on-line mean mu and standard deviation sigma
   (exponentially weighted, time constant ``noise_tau_s``, a plain mean and
   variance over the first ``STAT_START_SAMPLES`` samples, sigma never below
   ``noise_floor``), the noise limits Th_max/min = mu +/- noise_k sigma and the
   impulse limits mu +/- impulse_k sigma. A derivative is "outside the limits"
   when its magnitude exceeds noise_k sigma; its sign is then its trend.

   The FSM is a graph (Figure 6), not a table read afresh each sample:

   - from **steady**: stay while |dI_DM/dt| <= steady_rate_limit and
     |d2I_DM/dt2| <= steady_accel_limit; otherwise go to **moving** ("the
     steady state is abandoned, and the FSM switches to the moving state",
     Section 3.2), never straight to an unsafe state;
   - from any other state: **steady** when both I_DM derivatives are within
     ``steady_entry_ratio`` times their limits (the hysteresis); else, in this
     order, **impulse** when |e - mu| > impulse_k sigma; **moving** when
     |e - mu| <= noise_k sigma (Figure 8a) or both derivatives are outside the
     limits with the same sign (Figure 8b); otherwise **reversing** when the
     measured current changed trend last, **reversing_dm** when I_DM did (or
     neither yet);
   - an unsafe state (reversing, reversing_dm, impulse) goes back to moving
     only after ``unsafe_min_dwell_s`` in the unsafe states (the dwell only
     prolongs testing).
4. Model error estimate:
   steady state, eqs. (7) and (8): err_ss is the running maximum of |R| since
   the steady state was entered, ERR_ss = (|R(t_ss)| + sum err_ss) / (N + 1)
   with |R(t_ss)| the residue of the last sample before the transition;
   m_err takes ERR_ss on the entry sample and every T_s after it and holds it
   in between.
   Every other state (unsteady), eqs. (9) to (11): err_us is the running
   maximum of |R| since the unsteady state was entered; it is pushed into a
   ring buffer of ``us_buffer_len`` samples that persists across unsteady
   intervals; ERR_us is the mean of that buffer (eq. 11); the squared
   differences (ERR_us(tau) - err_us(tau))^2 go into a second ring buffer of
   the same length, and est_err = ERR_us + 3 sqrt(mean of it) (eq. 10);
   m_err = delta est_err + (1 - delta) err_us (eq. 9). In the moving state
   (and on the first unsteady sample) the estimator takes the sample before
   the (skipped) test. In an unsafe state the test of this sample uses the
   m_err of the samples before the unsafe episode (the last moving sample's),
   and the estimator takes the sample after the test (step 10).
5. Sensitivity, eq. (14): with the adaptation active,
   Coll_bias = C + exp(-t_adapt / tau_a) (Coll_0 - C), C = max(Coll_Ident,
   floor), floor = max(coll_bias_min, noise_bias_k sigma_R) with sigma_R the
   residue's noise (the steady-state spread of e times the low-pass filter's
   ratio of output to derivative noise, :func:`residue_noise_ratio`); before
   any adaptation (Remark 3) Coll_bias = Coll_0 = Coll_bias0.
6. Thresholds: S = m_err + Coll_bias (eq. 4), S_coll = alpha S (eq. 17),
   S_Ident = m_err + Coll_Ident (eq. 12).
7. Collision test, eq. (3): Collision = |R| > S_coll, tested in every state
   but moving (false in moving). Steps 1 to 7 run for every joint, then the
   cycle envelope's test if it is on (see "Beyond the paper" below), then
   steps 8 to 10 for every joint.
8. Bias estimation block (Figure 9, always active), in parallel with the
   main test (Figure 12b) in the states where the test runs: if |R| > S_Ident,
   Coll_Ident = |R| - m_err (eq. 13), flagged or not; with the adaptation
   active this is a new estimate k: Coll_0 = Coll_bias, t_adapt = 0 (eq. 16),
   for this joint only (Figure 9 is per joint, and so is t_adapt).
9. With the adaptation active, the joint's t_adapt advances by dt, so that
   t_adapt = 0 on the sample of the Set service or of a new estimate and
   Coll_bias(t) follows eq. (14) in closed form from that sample on.
10. Learning after the test, never from a sample whose |R| > S_coll: an
    unsafe sample enters eqs. (9)-(11); a steady or moving sample enters the
    noise statistics of step 3 with its deviation e - mu clipped to the noise
    limits (a contact cannot widen them by more than about 0.8 % a sample),
    and a steady one also the residue-noise variance of step 5.

Which reading of the paper, and why
-----------------------------------
- *Basic means basic.* Remark 4 compares the adaptive sensor with "the basic
  version" of [15] and says alpha worsens the sensitivity by about
  (alpha - 1): the basic sensor is S = m_err + Coll_bias0 with alpha = 1,
  which SensorParams accepts (alpha >= 1).
- *The unsafe states are tested.* Section 3.2 calls reversing and impulse
  "surely unsafe states, in which the anomalous currents behavior may be due
  to a collision". Reading eq. (9) with err_us including the sample under
  test gives m_err >= (1 - delta) |R|: a collision was flagged there only
  when |R| > alpha (delta est_err + Coll_bias) / (1 - alpha (1 - delta)),
  2.44 (0.5 est_err + Coll_bias) with the defaults; alpha cost 22 % there
  instead of Remark 4's 10 %; and with delta <= 1 - 1/alpha (0.09 for
  alpha = 1.1, so Figure 5's delta = 0.05) never. Testing each sample before
  the estimator takes it is not enough on its own: through the 15 Hz filter a
  residue step rises by at most 4.3 % of its height per sample, so |R(t-dt)|
  ~ |R(t)| and the bound stays about 2.3. The test in an unsafe state
  therefore uses the model error of the samples before the unsafe episode
  (as eq. (8) holds the steady one for T_s): S_coll = alpha (m_err(before) +
  Coll_bias), (alpha - 1) = 10 % as Remark 4 says, finite for every delta in
  [0, 1], so no combination of delta and alpha leaves a state untestable and
  SensorParams has none to refuse.
- *Steady is left for moving* (Section 3.2, quoted above) and the FSM does
  not chatter: the entry hysteresis and the minimum unsafe dwell. On the
  default scenario (``vcs simulate scenarios/default.toml``, 40.2 s) the
  joint state changed 1.74 times per second per joint before (0.92 to 2.91 on
  the six joints) and 1.55 after (0.95 to 2.46).
- *On-line bounds that are on-line.* The derivative-noise floor is 0.05 A/s,
  under the 0.33 A/s that 20 mA of sensor noise gives after the filter (it
  was 0.5 A/s, above it); samples over the threshold, and the part of a
  deviation beyond the limits, are kept out of the statistics.
- *Learning ends on a reliable estimate* (Section 4, the LEARNING state), as
  step 0 defines it.
- *The two blocks run in parallel* (Figures 9 and 12b, eq. 13 "when the
  collision condition |R| > S_Ident holds"): a noise peak over both
  thresholds still teaches the sensitivity (this was gated on the main test,
  our choice then).

What remains (kept as published)
--------------------------------
- No test runs in the moving state, which includes both derivatives outside
  the limits with the same sign: a collision that pushes the current the way
  I_DM is already going is not tested until the state changes, and while
  moving the estimator takes its residue: a residue that rises slowly while
  moving still lifts err_us with it, so when an unsafe state follows, the
  held m_err already contains (1 - delta) of the rise. A collision of 60 A/s
  starting in an acceleration ramp of the synthetic program rises past 4 A
  and is never flagged (``test_sensor_system.py``).
- A residue absorbed while untested becomes part of |R(t_ss)| in eq. (7)
  when the steady state is entered: a collision whose force then stops
  growing is not flagged. A robot that keeps pushing against an obstacle (its
  reference moving on) keeps raising the residue and is flagged.
- Testing the unsafe states costs sensitivity elsewhere: the bias block now
  learns the residue's swings there, so the learned Coll_bias is larger (at
  the end of the default scenario 0.13 to 0.37 A on the six joints, was 0.06
  to 0.35 A; the box is still detected, after 10 ms, was 9 ms).
- Coll_Ident only grows (eq. 13); with the adaptation active Coll_bias
  follows it up with tau_a and never comes down.

Input faults
------------
A NaN or infinite sample on either current of joint i sets ``input_fault[i]``
and asserts ``collision[i]``: a sensor that cannot see must stop the robot.
The joint's internal state is left as it was (the bad sample never enters the
filters or the statistics) and its other outputs hold their last values; the
joint resumes with the next finite sample.

Beyond the paper: cycle envelope
--------------------------------
``SensorParams(cycle_envelope=True)`` adds a second test that runs in every
state, the moving state included (off by default: the default sensor is the
paper's). Its specification, step by step, is :mod:`vcs_fmu.envelope`; it
runs after step 7 of every joint and before steps 8 to 10 of any. It changes
nothing of the paper's outputs (they are those of the paper's sensor), except
that ``collision[i]`` becomes the OR of both tests (``envelope_collision[i]``
says the envelope's test fired, ``envelope_standby`` that it stands down), and
a sample the envelope flags on joint i stays out of that joint's learning:
out of the bias block (step 8, eqs. 13 and 16), out of step 10, and out of
the unsteady estimator (eqs. 9-11) that the moving state feeds in step 4
before any test (step 10 takes it back out: the estimator's running max,
ring-buffer entries, sums and held m_err as they were before it). A sample
the paper's test flags keeps the paper's treatment (the bias block takes it,
Figures 9 and 12b; step 10 does not).

Why: a collision that starts during a move and then stops growing is never
flagged by the paper's test (see above). Industrial programs repeat, though
(the paper's closing words count on "the cyclical nature of the industrial
applications"), and the sensor already learns for a few cycles after an
adaptation request. The envelope learns, during that learning phase (the
sensitivity FSM in LEARNING: its own notion of when learning ends is the
FSM's), the band [lo, hi] of the residue R of every joint at every point of
the program, and flags R outside the band widened by a margin
(``envelope_margin`` times ``coll_bias0``).

The point of the program, without a period and without positions: I_DM is
computed from the reference trajectory, so it repeats exactly from cycle to
cycle and is a clock of the program. A *segment* starts whenever I_DM starts
to change after being steady on every joint (the paper's row 1 limits), and
within it time runs in bins of ``envelope_bin_s`` from that start; once I_DM
has been steady for ``envelope_quiet_s`` the segment stays on its last bin,
so a wait for parts of any length (zero included) only delays the next
segment. The learned cycle is the shortest sequence of segments that the
recording repeats (the ranges of I_DM,f per bin agree within
``envelope_match_tol``), each seen twice (learning should cover three
cycles, as the paper's). Afterwards every sample must find I_DM,f within the
learned range of its bin: a changed program (another move, a stop in the
middle of one, a robot jogged by hand) shows in I_DM before the current loop
shows it in R, and the envelope stands down (``envelope_standby``) before it
can raise a false alarm, until the next adaptation request. The band adapts
slowly to drift such as friction warm-up (like eq. 14): at the end of each
visit of a bin it moves towards the range R took over the visit by
``envelope_bin_s / envelope_tau_s`` of the gap, once per visit whatever its
length (a bin at the end of a segment may be visited for one sample), and
never from a visit in which a sample was flagged as a collision by either
test on any joint. Memory: ``envelope_bins`` bins (all
learned cycles together), 32 bytes per bin and joint, allocated once.

What it does not do: it is blind until an adaptation request has been
learned, and after it stands down; it needs the program to repeat (a robot
whose path depends on sensed part positions changes I_DM from cycle to cycle
and keeps it standing down); an input fault while I_DM moves fast may make
it stand down; a steady sample it flags still enters eq. (7) (as a steady
sample the paper's test flags does: eq. 7 takes the sample before its test).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from array import array
from enum import IntEnum

import numpy as np
from scipy import signal

from vcs_fmu.envelope import OFF, STANDBY, EnvelopeState, envelope_step
from vcs_fmu.params import SensorParams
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
]


class JointState(IntEnum):
    """States of the per-joint motion FSM (Section 3.2, Figure 6)."""

    STEADY = 0
    MOVING = 1
    REVERSING = 2
    REVERSING_DM = 3
    IMPULSE = 4


class AdaptState(IntEnum):
    """States of the sensitivity learning and adaptation FSM (Figure 10)."""

    IDLE = 0
    INIT = 1
    LEARNING = 2
    ADAPT = 3


#: Samples over which the noise statistics start as a plain mean and variance
#: (about +/- 20 % on a standard deviation) before the exponential weight of
#: ``noise_tau_s`` takes over; from a zero variance the limits would sit at the
#: floor, and flag impulses on noise, for hundreds of samples.
STAT_START_SAMPLES = 50


def design_lowpass(params: SensorParams) -> np.ndarray:
    """Butterworth low-pass of Section 3.2 as second-order sections.

    Parameters
    ----------
    params : SensorParams
        Uses ``filter_order``, ``filter_cutoff_hz`` and ``dt``.

    Returns
    -------
    sos : ndarray, shape (n_sections, 6)
        Rows ``[b0, b1, b2, 1, a1, a2]`` of :func:`scipy.signal.butter` with
        ``fs = 1/dt`` (bilinear transform with frequency pre-warping, so the
        -3 dB point is exactly at the cut-off).
    """
    return signal.butter(params.filter_order, params.filter_cutoff_hz,
                         btype="low", fs=1.0 / params.dt, output="sos")


@dataclasses.dataclass
class SensorSample:
    """Outputs of one sample (arrays of length n, ``adapt_state`` a scalar).

    Attributes
    ----------
    residue : R_i of eq. (1), filtered, in A.
    model_error : m_err,i of eqs. (8)/(9), in A.
    coll_bias : Coll_bias,i of eq. (14), in A.
    threshold : S_coll,i = alpha (m_err,i + Coll_bias,i), eqs. (4), (17), in A.
    threshold_ident : S_Ident,i = m_err,i + Coll_Ident,i, eq. (12), in A.
    collision : Collision_i of eq. (3) (or an input fault), bool.
    collision_any : any joint in collision.
    joint_state : :class:`JointState` per joint (int).
    adapt_state : :class:`AdaptState` (int).
    input_fault : NaN or Inf seen on joint i in this sample.
    envelope_collision : the cycle envelope's test fired on joint i (always
        false with ``cycle_envelope`` off); ``collision`` includes it.
    envelope_standby : the cycle envelope stands down: the program no longer
        matches the learned one (or did not repeat during learning), until
        the next adaptation request.
    """

    residue: np.ndarray
    model_error: np.ndarray
    coll_bias: np.ndarray
    threshold: np.ndarray
    threshold_ident: np.ndarray
    collision: np.ndarray
    collision_any: bool
    joint_state: np.ndarray
    adapt_state: int
    input_fault: np.ndarray
    envelope_collision: np.ndarray
    envelope_standby: bool


@dataclasses.dataclass
class SensorTrace:
    """Outputs of :meth:`VirtualCollisionSensor.run`, time first.

    Float signals have shape (T, n) in A; ``collision`` and ``input_fault``
    are bool (T, n); ``joint_state`` int (T, n); ``collision_any`` bool (T,);
    ``adapt_state`` int (T,); ``time`` in s, (T,), sample k at k dt;
    ``envelope_collision`` bool (T, n) and ``envelope_standby`` bool (T,) (the
    cycle envelope, see :class:`SensorSample`).
    """

    time: np.ndarray
    residue: np.ndarray
    model_error: np.ndarray
    coll_bias: np.ndarray
    threshold: np.ndarray
    threshold_ident: np.ndarray
    collision: np.ndarray
    collision_any: np.ndarray
    joint_state: np.ndarray
    adapt_state: np.ndarray
    input_fault: np.ndarray
    envelope_collision: np.ndarray
    envelope_standby: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        """Every signal by name (``time`` first)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def first_detection(self) -> tuple[int | None, list[int]]:
        """Index of the first sample with ``collision_any`` and its joints (1-based)."""
        hits = np.flatnonzero(self.collision_any)
        if hits.size == 0:
            return None, []
        k = int(hits[0])
        return k, [int(j) + 1 for j in np.flatnonzero(self.collision[k])]


class _Joint:
    """State of one joint: plain floats and ints, copied by value."""

    __slots__ = (
        "init", "zi", "zm", "yi", "ym", "di", "dm",
        "mu", "var", "trend_i", "trend_dm", "last_changed_i", "state",
        "r_prev", "ss_rt", "ss_max", "ss_sum", "ss_n", "m_ss",
        "us_max", "buf_err", "buf_dev", "buf_pos", "buf_n", "sum_err", "sum_dev",
        "m_err", "c_ident", "c0", "c_target", "adapt_count",
        "m_us", "unsafe_n", "g_ref", "n_stat", "var_ss", "n_ss",
        "o_res", "o_cb", "o_thr", "o_thri",
    )

    def __init__(self, n_sections: int, buffer_len: int, coll_bias0: float,
                 g_ref0: float) -> None:
        self.init = False
        self.zi = [0.0] * (2 * n_sections)   # filter state of I (2 per section)
        self.zm = [0.0] * (2 * n_sections)   # filter state of I_DM
        self.yi = 0.0                        # previous filtered I
        self.ym = 0.0                        # previous filtered I_DM
        self.di = 0.0                        # previous dI/dt
        self.dm = 0.0                        # previous dI_DM/dt
        self.mu = 0.0                        # mean of e = dI/dt - dI_DM/dt
        self.var = 0.0                       # variance of e (floored when used)
        self.trend_i = 0                     # last significant sign of dI/dt
        self.trend_dm = 0                    # last significant sign of dI_DM/dt
        self.last_changed_i = False          # True when I changed trend after I_DM
        self.state = int(JointState.STEADY)
        self.r_prev = 0.0                    # |R| of the previous sample
        self.ss_rt = 0.0                     # |R(t_ss)| of eq. (7)
        self.ss_max = 0.0                    # err_ss: running max of |R| (eq. 7)
        self.ss_sum = 0.0                    # sum of err_ss over the steady interval
        self.ss_n = 0                        # N of eq. (7)
        self.m_ss = 0.0                      # m_err held between T_s samples (eq. 8)
        self.us_max = 0.0                    # err_us: running max of |R| (eq. 9)
        # ring buffers of doubles (an array copies several times faster than a list)
        self.buf_err = array("d", bytes(8 * buffer_len))   # err_us(tau) (eqs. 10, 11)
        self.buf_dev = array("d", bytes(8 * buffer_len))   # (ERR_us - err_us)^2 (eq. 10)
        self.buf_pos = 0
        self.buf_n = 0
        self.sum_err = 0.0
        self.sum_dev = 0.0
        self.m_err = 0.0
        self.c_ident = 0.0                   # Coll_Ident (eqs. 12, 13)
        self.c0 = coll_bias0                 # Coll_0 of eq. (14)
        self.c_target = coll_bias0           # max(Coll_Ident^(k), coll_bias_min)
        self.adapt_count = 0                 # t_adapt = adapt_count * dt (eq. 14)
        self.m_us = 0.0                      # unsteady m_err of the samples before (eq. 9)
        self.unsafe_n = 0                    # samples in the current unsafe episode
        self.g_ref = g_ref0                  # max(Coll_Ident, coll_bias_min) at its last growth
        self.n_stat = 0                      # samples the noise statistics learned from
        self.var_ss = 0.0                    # variance of e in the steady state only
        self.n_ss = 0                        # samples var_ss learned from
        self.o_res = 0.0
        self.o_cb = coll_bias0
        self.o_thr = 0.0
        self.o_thri = 0.0

    def __deepcopy__(self, memo) -> _Joint:
        # explicit, attribute by attribute: a Drake context copies the state once
        # per sample, and this is several times faster than a generic loop
        new = object.__new__(_Joint)
        new.init = self.init
        new.zi = self.zi[:]
        new.zm = self.zm[:]
        new.yi = self.yi
        new.ym = self.ym
        new.di = self.di
        new.dm = self.dm
        new.mu = self.mu
        new.var = self.var
        new.trend_i = self.trend_i
        new.trend_dm = self.trend_dm
        new.last_changed_i = self.last_changed_i
        new.state = self.state
        new.r_prev = self.r_prev
        new.ss_rt = self.ss_rt
        new.ss_max = self.ss_max
        new.ss_sum = self.ss_sum
        new.ss_n = self.ss_n
        new.m_ss = self.m_ss
        new.us_max = self.us_max
        new.buf_err = self.buf_err.__copy__()
        new.buf_dev = self.buf_dev.__copy__()
        new.buf_pos = self.buf_pos
        new.buf_n = self.buf_n
        new.sum_err = self.sum_err
        new.sum_dev = self.sum_dev
        new.m_err = self.m_err
        new.c_ident = self.c_ident
        new.c0 = self.c0
        new.c_target = self.c_target
        new.adapt_count = self.adapt_count
        new.m_us = self.m_us
        new.unsafe_n = self.unsafe_n
        new.g_ref = self.g_ref
        new.n_stat = self.n_stat
        new.var_ss = self.var_ss
        new.n_ss = self.n_ss
        new.o_res = self.o_res
        new.o_cb = self.o_cb
        new.o_thr = self.o_thr
        new.o_thri = self.o_thri
        return new



class SensorState:
    """The whole state of a sensor: per-joint states and the sensitivity FSM.

    Copies (``copy.deepcopy``) are fast and independent, so a Drake context
    can hold it as abstract state and an FMU-like master can roll back.
    """

    __slots__ = ("joints", "adapt_state", "req_prev", "learn_count", "adapt_active",
                 "k", "set_time", "last", "growth_k", "learn_end_k", "set_k", "envelope")

    def __init__(self, params: SensorParams, n_sections: int) -> None:
        self.joints = [_Joint(n_sections, params.us_buffer_len, params.coll_bias0[i],
                              params.coll_bias_min[i]) for i in range(params.n_joints)]
        self.adapt_state = int(AdaptState.IDLE)
        self.req_prev = False
        self.learn_count = 0
        self.adapt_active = False
        self.k = 0                    # samples processed
        self.set_time = None          # time the Set service applied, s
        self.last = None              # outputs of the last sample (tuple of lists)
        self.growth_k = 0             # sample of the last growth of any Coll_Ident
        self.learn_end_k = -1         # sample the learning time passed (-1: not yet)
        self.set_k = -1               # sample of the Set service (-1: not yet)
        # the cycle envelope beyond the paper (vcs_fmu.envelope)
        self.envelope = EnvelopeState(params.n_joints, params.envelope_bins,
                                      params.cycle_envelope)

    def __deepcopy__(self, memo) -> SensorState:
        new = object.__new__(SensorState)
        new.joints = [j.__deepcopy__(memo) for j in self.joints]
        for name in SensorState.__slots__[1:-1]:
            setattr(new, name, getattr(self, name))
        new.envelope = self.envelope.__deepcopy__(memo)
        return new


class VirtualCollisionSensor:
    """The virtual collision sensor of Indri et al. (2017), n joints.

    Parameters
    ----------
    params : SensorParams, optional
        Every parameter; default ``SensorParams()`` (6 joints, 1 kHz).

    Notes
    -----
    The algorithm, step by step with its equation numbers, is in the module
    docstring. Feed one sample at a time with :meth:`step`, or whole arrays
    with :meth:`run`; both give the same results. :meth:`get_state` and
    :meth:`set_state` copy and restore the whole state (a co-simulation master
    may roll a step back).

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
        sos = design_lowpass(self.params)
        # (b0, b1, b2, a1, a2) per section, plain floats for the scalar loop
        self._sos = [tuple(float(v) for v in (s[0], s[1], s[2], s[4], s[5])) for s in sos]
        self._noise_ratio = residue_noise_ratio(self._sos, self.params)
        # Per-sample constants, derived once from the (frozen) parameters with
        # the same operations _update would repeat at every sample.
        p = self.params
        self._constants = (
            p.dt,                            # dt
            1.0 / p.dt,                      # inv_dt
            p.dt / p.noise_tau_s,            # a_n: weight of the noise statistics
            p.noise_k, p.impulse_k, p.delta, p.alpha,
            p.us_buffer_len, p.ts_steady_samples, p.tau_a_s,
            p.unsafe_min_dwell_samples,
            1.0 + p.learning_growth_tol,     # growth_f
        )
        # the learning time and the window of the reliability test, in samples
        self._learning_samples = p.learning_samples
        self._learning_stable_samples = p.learning_stable_samples
        # per joint: noise floor of sigma, the steady limits of row 1, and the
        # same limits times steady_entry_ratio (the hysteresis of the entry)
        self._joint_limits = [
            (p.noise_floor[i], p.steady_rate_limit[i], p.steady_accel_limit[i],
             p.steady_entry_ratio * p.steady_rate_limit[i],
             p.steady_entry_ratio * p.steady_accel_limit[i])
            for i in range(p.n_joints)]
        self.reset()

    # -- state ---------------------------------------------------------------
    def reset(self) -> None:
        """Return to the state after construction."""
        self._state = SensorState(self.params, len(self._sos))

    def get_state(self) -> SensorState:
        """An independent copy of the whole state, for :meth:`set_state`."""
        return copy.deepcopy(self._state)

    def set_state(self, state: SensorState) -> None:
        """Restore a state taken by :meth:`get_state` (of a sensor with the same n)."""
        if not isinstance(state, SensorState) or len(state.joints) != self.params.n_joints:
            raise ValueError("state: not a SensorState of a sensor with the same n_joints")
        self._state = copy.deepcopy(state)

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
                          None if S.learn_end_k < 0 else S.learn_end_k, S.growth_k)

    @property
    def adapt_state(self) -> AdaptState:
        """Current state of the sensitivity FSM."""
        return AdaptState(self._state.adapt_state)

    @property
    def coll_ident(self) -> np.ndarray:
        """Coll_Ident per joint (eq. 13), in A."""
        return np.array([j.c_ident for j in self._state.joints])

    @property
    def envelope_mode(self) -> int:
        """Mode of the cycle envelope: ``vcs_fmu.envelope.OFF``, ``WAITING`` (no
        adaptation request yet), ``LEARNING``, ``ARMED`` (testing) or ``STANDBY``."""
        return self._state.envelope.mode

    # -- one sample ------------------------------------------------------------
    def step(self, measured_current, model_current, adapt_request: bool = False) -> SensorSample:
        """Process one sample.

        Parameters
        ----------
        measured_current : array_like, shape (n,)
            I_i, measured motor currents, in A.
        model_current : array_like, shape (n,)
            I_DM,i, currents of the internal dynamic model (eq. 2), in A.
        adapt_request : bool
            AdaptReq; its rising edge starts Init, Learning, Set, Adapt.

        Returns
        -------
        SensorSample
        """
        n = self.params.n_joints
        meas = _as_vector("measured_current", measured_current, n)
        model = _as_vector("model_current", model_current, n)
        per_joint = _per_joint_arrays(self._update(meas, model, bool(adapt_request)))
        return SensorSample(**per_joint, collision_any=bool(per_joint["collision"].any()),
                            adapt_state=self._state.adapt_state,
                            envelope_standby=self._state.envelope.mode == STANDBY)

    def run(self, measured_current, model_current, adapt_request=None,
            progress=None) -> SensorTrace:
        """Process whole arrays, sample after sample, from the current state.

        Parameters
        ----------
        measured_current, model_current : array_like, shape (T, n)
            Currents in A.
        adapt_request : array_like of bool, shape (T,), optional
            AdaptReq per sample (default: never).
        progress : callable, optional
            Called as ``progress(k, T)`` every 10,000 samples.

        Returns
        -------
        SensorTrace
        """
        n = self.params.n_joints
        meas, model, req_arr = check_run_inputs(n, measured_current, model_current,
                                                adapt_request)
        T = meas.shape[0]
        req = [False] * T if req_arr is None else [bool(v) for v in req_arr]
        t0 = self._state.k
        # one flat list per output, sample after sample (no list kept per sample:
        # millions of them would keep the garbage collector busy)
        cols = [[] for _ in PER_JOINT_OUTPUTS]
        extend = [c.extend for c in cols]
        adapt = []
        standby = []
        env = self._state.envelope
        meas_l = meas.tolist()
        model_l = model.tolist()
        update = self._update
        for k in range(T):
            for add, values in zip(extend, update(meas_l[k], model_l[k], req[k]), strict=True):
                add(values)
            adapt.append(self._state.adapt_state)
            standby.append(env.mode == STANDBY)
            if progress is not None and k % 10_000 == 0:
                progress(k, T)
        per_joint = {name: a.reshape(T, n) for name, a in _per_joint_arrays(cols).items()}
        return SensorTrace(
            time=(t0 + np.arange(T)) * self.params.dt, **per_joint,
            collision_any=per_joint["collision"].any(axis=1),
            adapt_state=np.array(adapt, dtype=TRACE_DTYPES["enum"]),
            envelope_standby=np.array(standby, dtype=TRACE_DTYPES["bool"]),
        )

    def advance(self, state: SensorState, measured_current: list[float],
                model_current: list[float], adapt_request: bool) -> tuple:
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
        return self._update(measured_current, model_current, adapt_request)

    # -- the algorithm -----------------------------------------------------------
    def _adapt_fsm(self, req: bool) -> None:
        """Step 0: the sensitivity FSM of Figure 10 and its services."""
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
            S.growth_k = S.k
            S.learn_end_k = -1
            S.set_k = -1
            S.set_time = None
            S.adapt_state = int(st)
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
                if S.k - S.growth_k >= self._learning_stable_samples:
                    # LearningEnd on a reliable estimate: no joint's Coll_Ident
                    # grew for learning_stable_s. Set service (eq. 15), then Adapt.
                    for i, j in enumerate(S.joints):
                        j.c_target = max(j.c_ident, self._bias_floor(i, j))
                        j.c0 = j.c_target
                        j.adapt_count = 0
                    S.adapt_active = True
                    S.set_time = S.k * p.dt
                    S.set_k = S.k
                    st = AdaptState.ADAPT
            else:
                S.learn_count += 1
        S.adapt_state = int(st)

    def _bias_floor(self, i: int, j: _Joint) -> float:
        """Smallest Coll_bias the Set service or a new estimate applies on joint i:
        max(coll_bias_min, noise_bias_k sigma_R)."""
        f = self.params.noise_bias_k * (math.sqrt(j.var_ss) * self._noise_ratio)
        mn = self.params.coll_bias_min[i]
        return f if f > mn else mn

    @staticmethod
    def _push_unsteady(j: _Joint, r_abs: float, buf_len: int) -> float:
        """Eqs. (9)-(11): one unsteady sample into err_us and the ring buffers;
        returns est_err (eq. 10)."""
        if r_abs > j.us_max:
            j.us_max = r_abs
        err_us = j.us_max
        pos = j.buf_pos
        if j.buf_n == buf_len:
            j.sum_err -= j.buf_err[pos]
            j.sum_dev -= j.buf_dev[pos]
        else:
            j.buf_n += 1
        j.buf_err[pos] = err_us
        j.sum_err += err_us
        big_err = j.sum_err / j.buf_n                        # eq. (11)
        d = big_err - err_us
        d2 = d * d
        j.buf_dev[pos] = d2
        j.sum_dev += d2
        j.buf_pos = pos + 1 if pos + 1 < buf_len else 0
        mean_dev = j.sum_dev / j.buf_n
        if mean_dev < 0.0:
            mean_dev = 0.0       # running-sum round-off
        return big_err + 3.0 * math.sqrt(mean_dev)           # eq. (10)

    def _update(self, meas, model, req: bool):
        """One sample for all joints; returns the per-joint output lists."""
        p = self.params
        S = self._state
        self._adapt_fsm(req)
        (dt, inv_dt, a_n, noise_k, impulse_k, delta, alpha, buf_len, ts_n, tau_a,
         dwell_n, growth_f) = self._constants
        sos = self._sos
        active = S.adapt_active
        push_us = self._push_unsteady
        learning = S.adapt_state == AdaptState.INIT or S.adapt_state == AdaptState.LEARNING
        isfinite = math.isfinite
        sqrt = math.sqrt

        n = p.n_joints
        o_res = [0.0] * n
        o_me = [0.0] * n
        o_cb = [0.0] * n
        o_thr = [0.0] * n
        o_thri = [0.0] * n
        o_col = [False] * n
        o_js = [0] * n
        o_fault = [False] * n
        later = [None] * n       # what steps 8 to 10 take from steps 1 to 7, per joint
        env_on = S.envelope.mode != OFF
        taken = [None] * n       # the unsteady estimator before a moving sample entered it
        for i, (j, x_i, x_m, limits) in enumerate(zip(S.joints, meas, model,
                                                      self._joint_limits, strict=True)):
            if not (isfinite(x_i) and isfinite(x_m)):
                # Input fault: hold the state, assert the collision.
                o_res[i] = j.o_res
                o_me[i] = j.m_err
                o_cb[i] = j.o_cb
                o_thr[i] = j.o_thr
                o_thri[i] = j.o_thri
                o_col[i] = True
                o_js[i] = j.state
                o_fault[i] = True
                continue

            # 1. Pre-processing: the same low-pass on both currents.
            if not j.init:
                _filter_steady_start(sos, j.zi, x_i)
                _filter_steady_start(sos, j.zm, x_m)
            y_i, y_m = _filter_step_pair(sos, j.zi, j.zm, x_i, x_m)
            if not j.init:
                j.yi = y_i
                j.ym = y_m
            d_i = (y_i - j.yi) * inv_dt
            d_m = (y_m - j.ym) * inv_dt
            dd_m = (d_m - j.dm) * inv_dt
            j.yi = y_i
            j.ym = y_m
            j.di = d_i
            j.dm = d_m

            # 2. Residue, eq. (1).
            r = y_i - y_m
            r_abs = abs(r)

            # 3. Motion FSM (the graph in the module docstring).
            floor, rate_limit, accel_limit, rate_entry, accel_entry = limits
            sigma = sqrt(j.var)
            if sigma < floor:
                sigma = floor
            band = noise_k * sigma
            e = d_i - d_m
            dev = e - j.mu
            s_i = 1 if d_i > band else (-1 if d_i < -band else 0)
            s_m = 1 if d_m > band else (-1 if d_m < -band else 0)
            if s_m != 0 and s_m != j.trend_dm:
                j.trend_dm = s_m
                j.last_changed_i = False
            if s_i != 0 and s_i != j.trend_i:
                j.trend_i = s_i
                j.last_changed_i = True
            prev_state = j.state
            if not j.init:
                prev_state = -1          # first sample: enter whichever state
            rate_m = abs(d_m)
            acc_m = abs(dd_m)
            if prev_state == 0:
                # steady is left, for the moving state, past its limits
                if rate_m > rate_limit or acc_m > accel_limit:
                    state = 1
                else:
                    state = 0
            elif rate_m <= rate_entry and acc_m <= accel_entry:
                state = 0                  # steady (I_DM only), within the hysteresis
            elif abs(dev) > impulse_k * sigma:
                state = 4                                    # impulse
            elif abs(dev) <= band:
                state = 1                                    # moving (Figure 8a)
            elif s_i != 0 and s_i == s_m:
                state = 1                                    # moving (Figure 8b)
            elif j.last_changed_i:
                state = 2                                    # reversing
            else:
                state = 3                                    # reversing_dm
            if state == 1 and prev_state >= 2 and j.unsafe_n < dwell_n:
                state = prev_state       # minimum dwell in the unsafe states
            if state >= 2:
                j.unsafe_n = j.unsafe_n + 1 if prev_state >= 2 else 1
            j.state = state

            # 4. Model error estimate.
            push = False
            if state == 0:
                if prev_state != 0:
                    # entering the steady state at t_ss, eq. (7)
                    j.ss_rt = j.r_prev if j.init else r_abs
                    j.ss_max = r_abs
                    j.ss_sum = 0.0
                    j.ss_n = 0
                if r_abs > j.ss_max:
                    j.ss_max = r_abs
                j.ss_sum += j.ss_max
                j.ss_n += 1
                err_ss = (j.ss_rt + j.ss_sum) / (j.ss_n + 1)          # eq. (7)
                if (j.ss_n - 1) % ts_n == 0:
                    j.m_ss = err_ss                                  # eq. (8)
                m_err = j.m_ss
            else:
                if prev_state == 0 or prev_state == -1:
                    j.us_max = 0.0       # entering an unsteady state
                if state == 1 or prev_state == 0 or prev_state == -1:
                    # moving (no test): the estimator takes this sample now (with
                    # the envelope on, what it overwrites is kept, so that step 10
                    # can take the sample back out if the envelope flags it)
                    if env_on:
                        pos = j.buf_pos
                        taken[i] = (j.us_max, pos, j.buf_n, j.sum_err, j.sum_dev,
                                    j.buf_err[pos], j.buf_dev[pos], j.m_us)
                    est_err = push_us(j, r_abs, buf_len)
                    j.m_us = delta * est_err + (1.0 - delta) * j.us_max   # eq. (9)
                else:
                    push = True          # unsafe: test first, learn after
                m_err = j.m_us
            j.m_err = m_err

            # 5. Sensitivity, eq. (14) (Remark 3: Coll_0 until adaptation).
            if active:
                decay = math.exp(-(j.adapt_count * dt) / tau_a)
                cb = j.c_target + decay * (j.c0 - j.c_target)
            else:
                cb = j.c0

            # 6. Thresholds, eqs. (4), (17), (12).
            thr = alpha * (m_err + cb)
            thri = m_err + j.c_ident

            # 7. Collision test, eq. (3), skipped in the moving state.
            tested = state != 1
            col = tested and r_abs > thr

            j.r_prev = r_abs
            j.init = True
            j.o_res = r
            j.o_cb = cb
            j.o_thr = thr
            j.o_thri = thri
            o_res[i] = r
            o_me[i] = m_err
            o_cb[i] = cb
            o_thr[i] = thr
            o_thri[i] = thri
            o_col[i] = col
            o_js[i] = state
            later[i] = (r_abs, m_err, cb, thr, thri, tested, push, state, dev, band)
        # Beyond the paper: the cycle envelope (vcs_fmu.envelope), OR-ed into o_col.
        o_env = envelope_step(S.envelope, p, S.joints, S.adapt_state, o_res, o_col, o_fault)
        # Steps 8 to 10 of every joint come after both tests: a sample the envelope
        # flagged on joint i stays out of joint i's learning (the bias block, eq. 13,
        # and step 10) as a sample over the paper's threshold stays out of step 10.
        for i, (j, fault, flagged) in enumerate(zip(S.joints, o_fault, o_env, strict=True)):
            if fault:
                continue
            r_abs, m_err, cb, thr, thri, tested, push, state, dev, band = later[i]
            # 8. Bias estimation block (Figure 9), eq. (13), eq. (16), in
            # parallel with the main test.
            if tested and r_abs > thri and not flagged:
                j.c_ident = r_abs - m_err
                if learning and j.c_ident > j.g_ref * growth_f:
                    # the value Set would apply, max(Coll_Ident, coll_bias_min), grew
                    j.g_ref = j.c_ident
                    S.growth_k = S.k
                if active:
                    j.c0 = cb
                    j.c_target = max(j.c_ident, self._bias_floor(i, j))
                    j.adapt_count = 0

            # 9. With the adaptation active, t_adapt advances by dt (it is 0
            # on the sample of the Set service or of a new estimate).
            if active:
                j.adapt_count += 1

            # 10. Learning after the test: the unsteady estimator takes an
            # unsafe sample, and the noise statistics a steady or moving one,
            # unless its residue is over the threshold.
            over = r_abs > thr or flagged
            if flagged and taken[i] is not None:
                # the envelope flagged a sample the estimator took in step 4: out again
                (j.us_max, pos, j.buf_n, j.sum_err, j.sum_dev, j.buf_err[pos],
                 j.buf_dev[pos], j.m_us) = taken[i]
                j.buf_pos = pos
            if push and not over:
                push_us(j, r_abs, buf_len)
            if state <= 1 and not over:
                dv = dev if dev <= band else band
                if dv < -band:
                    dv = -band
                # start-up (Remark 2): plain mean and variance of the first
                # STAT_START_SAMPLES samples, then the exponential weight
                w = a_n
                if j.n_stat < STAT_START_SAMPLES:
                    j.n_stat += 1
                    if 1.0 / j.n_stat > a_n:
                        w = 1.0 / j.n_stat
                j.mu += w * dv
                j.var += w * (dv * dv - j.var)
                if state == 0:
                    # the residue's noise, for the noise floor of Coll_bias
                    w = a_n
                    if j.n_ss < STAT_START_SAMPLES:
                        j.n_ss += 1
                        if 1.0 / j.n_ss > a_n:
                            w = 1.0 / j.n_ss
                    j.var_ss += w * (dv * dv - j.var_ss)

        S.k += 1
        S.last = (o_res, o_me, o_cb, o_thr, o_thri, o_col, o_js, o_fault, o_env)
        return S.last


def residue_noise_ratio(sos, params: SensorParams) -> float:
    """sigma_R / sigma_dR/dt of white noise through the low-pass, dimension s.

    From the filter's impulse response h over 20 / (f_c dt) samples:
    dt sqrt(sum h^2 / sum (h_k - h_(k-1))^2), the ratio of the residue's noise
    to the noise of its backward-difference derivative (1 / (2 pi f_c) for a
    second-order Butterworth well below Nyquist). ``sos`` rows are
    (b0, b1, b2, a1, a2).
    """
    n = int(math.ceil(20.0 / (params.filter_cutoff_hz * params.dt)))
    z = [0.0] * (2 * len(sos))
    prev = 0.0
    s0 = 0.0
    s1 = 0.0
    for k in range(n):
        y = _filter_step(sos, z, 1.0 if k == 0 else 0.0)
        s0 += y * y
        d = y - prev
        s1 += d * d
        prev = y
    return params.dt * math.sqrt(s0 / s1)


def set_record(params: SensorParams, set_k: int | None, learn_end_k: int | None,
               growth_k: int) -> dict:
    """``adaptation`` entries of result.json that say when Set applied and why.

    Parameters
    ----------
    params : SensorParams
    set_k, learn_end_k : int or None
        Samples of the Set service and of the end of the learning time.
    growth_k : int
        Sample of the last growth of any joint's Coll_Ident since Init.
    """
    dt = params.dt
    window = params.learning_stable_samples * dt
    out = {"set_time": None if set_k is None else set_k * dt,
           "learning_end_time": None if learn_end_k is None else learn_end_k * dt,
           "last_growth_time": growth_k * dt, "set_reason": None}
    if set_k is not None:
        waited = (set_k - (learn_end_k if learn_end_k is not None else set_k)) * dt
        out["set_reason"] = (
            f"learning time {params.learning_duration_s:g} s passed at "
            f"{out['learning_end_time']:.3f} s; no Coll_Ident grew by more than "
            f"{100 * params.learning_growth_tol:g} % for {window:g} s (last growth at "
            f"{out['last_growth_time']:.3f} s)"
            + (f": waited {waited:.3f} s for a reliable estimate" if waited > 0 else ""))
    elif learn_end_k is not None:
        out["set_reason"] = (f"learning time passed at {out['learning_end_time']:.3f} s; "
                             f"waiting for no Coll_Ident growth over {window:g} s "
                             f"(last growth at {out['last_growth_time']:.3f} s)")
    return out


def _per_joint_arrays(columns) -> dict[str, np.ndarray]:
    """The per-joint outputs (lists in the order of ``PER_JOINT_OUTPUTS``) as arrays by name."""
    return {s.name: np.array(c, dtype=TRACE_DTYPES[s.kind])
            for s, c in zip(PER_JOINT_OUTPUTS, columns, strict=True)}


def _filter_steady_start(sos, z, x0: float) -> None:
    """Set transposed-DF-II section states to the steady state of input x0."""
    x = x0
    q = 0                                   # z[q], z[q + 1]: the section's two states
    for b0, b1, b2, a1, a2 in sos:
        y = x * ((b0 + b1 + b2) / (1.0 + a1 + a2))
        z1 = b2 * x - a2 * y
        z0 = b1 * x - a1 * y + z1
        z[q] = z0
        z[q + 1] = z1
        x = y
        q += 2


def _filter_step(sos, z, x: float) -> float:
    """One sample through the cascade of sections (transposed direct form II)."""
    q = 0                                   # z[q], z[q + 1]: the section's two states
    for b0, b1, b2, a1, a2 in sos:
        y = b0 * x + z[q]
        z[q] = b1 * x - a1 * y + z[q + 1]
        z[q + 1] = b2 * x - a2 * y
        x = y
        q += 2
    return x


def _filter_step_pair(sos, z_a, z_b, x_a: float, x_b: float) -> tuple[float, float]:
    """Two signals, one sample each, through the same cascade: ``_filter_step`` of
    both (the same operations in the same order), in one pass over the sections."""
    q = 0                                   # z[q], z[q + 1]: the section's two states
    for b0, b1, b2, a1, a2 in sos:
        y = b0 * x_a + z_a[q]
        z_a[q] = b1 * x_a - a1 * y + z_a[q + 1]
        z_a[q + 1] = b2 * x_a - a2 * y
        x_a = y
        y = b0 * x_b + z_b[q]
        z_b[q] = b1 * x_b - a1 * y + z_b[q + 1]
        z_b[q + 1] = b2 * x_b - a2 * y
        x_b = y
        q += 2
    return x_a, x_b


def check_run_inputs(n: int, measured_current, model_current, adapt_request=None):
    """Check the arrays of a whole run; return them as float (T, n), (T, n) and (T,) or None.

    Raises ``ValueError`` naming the argument whose shape is wrong.
    """
    meas = np.asarray(measured_current, dtype=float)
    model = np.asarray(model_current, dtype=float)
    for name, arr in (("measured_current", meas), ("model_current", model)):
        if arr.ndim != 2 or arr.shape[1] != n:
            raise ValueError(f"{name}: expected shape (T, {n}), got {arr.shape}")
    if meas.shape != model.shape:
        raise ValueError(f"model_current: shape {model.shape} differs from "
                         f"measured_current {meas.shape}")
    req = None
    if adapt_request is not None:
        req = np.asarray(adapt_request).reshape(-1)
        if req.shape[0] != meas.shape[0]:
            raise ValueError(f"adapt_request: expected {meas.shape[0]} samples, "
                             f"got {req.shape[0]}")
    return meas, model, req


def _as_vector(name: str, value, n: int) -> list[float]:
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1:
        raise ValueError(f"{name}: expected shape ({n},), got {arr.shape}")
    arr = arr.reshape(-1)
    if arr.shape[0] != n:
        raise ValueError(f"{name}: expected {n} values, got {arr.shape[0]}")
    return arr.tolist()
