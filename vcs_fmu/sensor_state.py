"""The state of the reference sensor (:mod:`vcs_fmu.sensor`): named states, per-joint state by step.

Everything the sensor remembers between samples lives here, in slotted
dataclasses: :class:`_Joint` per joint (its fields grouped by the step of the
module docstring of :mod:`vcs_fmu.sensor` that uses them), :class:`SensorState`
for the whole sensor (the sensitivity FSM, the cycle envelope's
:class:`vcs_fmu.envelope.EnvelopeState`). ``copy()`` gives an independent copy
(as ``copy.deepcopy`` does, faster): a Drake context holds the state as
abstract state, and an FMU-like master may roll a step back.
"""

from __future__ import annotations

import dataclasses
from array import array
from enum import IntEnum

from vcs_fmu.envelope import EnvelopeState
from vcs_fmu.params import SensorParams

__all__ = [
    "IMPULSE",
    "MOVING",
    "REVERSING",
    "REVERSING_DM",
    "STAT_START_SAMPLES",
    "STEADY",
    "UNSAFE_STATES",
    "AdaptState",
    "JointState",
    "SensorState",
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


# The states by name, bound once (an IntEnum member read from its class costs a lookup).
STEADY = JointState.STEADY
MOVING = JointState.MOVING
REVERSING = JointState.REVERSING
REVERSING_DM = JointState.REVERSING_DM
IMPULSE = JointState.IMPULSE
#: The states Section 3.2 calls "surely unsafe".
UNSAFE_STATES = frozenset((REVERSING, REVERSING_DM, IMPULSE))

#: The default of ``SensorParams.stat_start_samples`` (the samples over which the
#: noise statistics start as a plain mean and variance; the reason is there).
STAT_START_SAMPLES = SensorParams.stat_start_samples


@dataclasses.dataclass(slots=True)
class _Joint:
    """State of one joint, by step; :meth:`initial` makes that of a new sensor."""

    init: bool = False               # a finite sample was seen
    # 1. pre-processing: filter states (2 per section) and the latest values
    zi: list = dataclasses.field(default_factory=list)    # low-pass of I
    zm: list = dataclasses.field(default_factory=list)    # low-pass of I_DM
    yi: float = 0.0                  # filtered I
    ym: float = 0.0                  # filtered I_DM
    di: float = 0.0                  # dI/dt
    dm: float = 0.0                  # dI_DM/dt
    ddm: float = 0.0                 # d2I_DM/dt2
    # 3. motion FSM and its noise statistics
    mu: float = 0.0                  # mean of e = dI/dt - dI_DM/dt
    var: float = 0.0                 # variance of e (floored when used)
    n_stat: int = 0                  # samples mu and var learned from
    trend_i: int = 0                 # last significant sign of dI/dt
    trend_dm: int = 0                # last significant sign of dI_DM/dt
    last_changed_i: bool = False     # I changed trend after I_DM
    state: JointState = STEADY
    unsafe_n: int = 0                # samples in the current unsafe episode
    # 4. model error, steady (eqs. 7, 8)
    r_prev: float = 0.0              # |R| of the previous sample
    ss_rt: float = 0.0               # |R(t_ss)|
    ss_max: float = 0.0              # err_ss: running max of |R|
    ss_sum: float = 0.0              # sum of err_ss over the steady interval
    ss_n: int = 0                    # N
    m_ss: float = 0.0                # m_err held between T_s samples
    ss_restart: bool = False         # samples that learn nothing came: eq. (7) starts afresh
    ss_flagged_n: int = 0            # steady samples flagged without a break (steady_rebase_s)
    # 4. model error, unsteady (eqs. 9-11): err_us, two ring buffers and their sums
    us_max: float = 0.0              # err_us: running max of |R|
    buf_err: array = dataclasses.field(default_factory=lambda: array("d"))  # err_us(tau)
    buf_dev: array = dataclasses.field(default_factory=lambda: array("d"))  # (ERR_us - err_us)^2
    buf_pos: int = 0
    buf_n: int = 0
    sum_err: float = 0.0
    sum_dev: float = 0.0
    m_us: float = 0.0                # unsteady m_err of the samples before
    u_ym0: float = 0.0               # filtered I_DM at the start of the unsafe episode
    m_err: float = 0.0               # m_err of the latest sample
    # 5. and 8. sensitivity (eq. 14) and bias estimation (eqs. 12, 13, 16)
    c_ident: float = 0.0             # Coll_Ident
    c0: float = 0.0                  # Coll_0
    c_target: float = 0.0            # max(Coll_Ident^(k), floor)
    adapt_count: int = 0             # t_adapt = adapt_count * dt
    g_ref: float = 0.0               # max(Coll_Ident, coll_bias_min) at its last growth
    var_ss: float = 0.0              # variance of e in the steady state only (sigma_R)
    n_ss: int = 0                    # samples var_ss learned from
    # outputs of the latest finite sample, held on an input fault
    o_res: float = 0.0
    o_cb: float = 0.0
    o_thr: float = 0.0
    o_thri: float = 0.0
    # 8. flagged episodes after the Set service (a hit does not teach Coll_Ident)
    ep: bool = False                 # in a flagged episode (until abs(R) <= S_Ident for T_s)
    ep_quiet: int = 0                # samples of the episode since abs(R) > S_Ident
    ep_teach: bool = False           # the episode recurs: it teaches
    rep_n: int = 0                   # consecutive episodes at the same point of the program
    rep_ym: float = 0.0              # filtered I_DM at the start of the latest episode
    rep_away: bool = False           # I_DM left that point since (the program went on)
    # 11. beyond the paper: can the sensor see? (SensorParams.blind_*)
    bl_n: int = 0                    # samples summed since the last request
    bl_f: int = 0                    # samples flagged since (not summed)
    bl_mm: float = 0.0               # sum of the filtered I squared
    bl_dm: float = 0.0               # sum of the filtered I_DM squared
    o_blind: bool = False            # cannot_see of the latest finite sample
    # acknowledge: what the paper's test flagged in the latest flagged episode
    ack_peak: float = 0.0            # largest abs(R) - m_err it flagged (eq. 13's estimate)

    @classmethod
    def initial(cls, n_sections: int, buffer_len: int, coll_bias0: float,
                coll_bias_min: float) -> _Joint:
        # ring buffers as arrays of doubles: they copy several times faster than lists
        return cls(zi=[0.0] * (2 * n_sections), zm=[0.0] * (2 * n_sections),
                   buf_err=array("d", bytes(8 * buffer_len)),
                   buf_dev=array("d", bytes(8 * buffer_len)),
                   c0=coll_bias0, c_target=coll_bias0, g_ref=coll_bias_min, o_cb=coll_bias0)

    def copy(self) -> _Joint:
        """An independent copy: every field, the filter states and ring buffers copied."""
        return dataclasses.replace(self, zi=self.zi[:], zm=self.zm[:],
                                   buf_err=self.buf_err[:], buf_dev=self.buf_dev[:])


@dataclasses.dataclass(slots=True)
class SensorState:
    """The whole state of a sensor: per-joint states, the sensitivity FSM, the envelope.

    :meth:`copy` (and ``copy.deepcopy``) give independent copies, so a Drake
    context can hold it as abstract state and an FMU-like master can roll back.
    """

    joints: list                     # _Joint per joint
    envelope: EnvelopeState          # the cycle envelope beyond the paper
    adapt_state: AdaptState = AdaptState.IDLE
    req_prev: bool = False           # adapt_request of the previous sample
    learn_count: int = 0             # LEARNING samples so far
    adapt_active: bool = False       # the adaptation law (14) runs
    k: int = 0                       # samples processed
    set_time: float | None = None    # time the Set service applied, s
    last: tuple | None = None        # outputs of the latest sample (lists, never changed)
    growth_k: int = 0                # sample of the last growth of any Coll_Ident
    learn_end_k: int = -1            # sample the learning time passed (-1: not yet)
    set_k: int = -1                  # sample of the Set service (-1: not yet)
    set_by_limit: bool = False       # learning_max_s, not a reliable estimate, ended learning
    #: supervision_scale of the sample being processed (set at the start of each
    #: step: 0 during the start-up hold, a NaN input read as 1); both tests read it
    supervision_scale: float = 1.0
    ack_prev: bool = False           # acknowledge of the previous sample
    ack_quiet: int = 0               # samples since the latest flag of either test (saturates)

    @classmethod
    def initial(cls, params: SensorParams, n_sections: int) -> SensorState:
        joints = [_Joint.initial(n_sections, params.us_buffer_len, params.coll_bias0[i],
                                 params.coll_bias_min[i]) for i in range(params.n_joints)]
        envelope = EnvelopeState.empty(params.n_joints, params.envelope_bins,
                                       params.cycle_envelope)
        return cls(joints=joints, envelope=envelope, ack_quiet=params.ts_steady_samples)

    def copy(self) -> SensorState:
        """An independent copy of every joint, the FSM and the envelope."""
        return dataclasses.replace(self, joints=[j.copy() for j in self.joints],
                                   envelope=self.envelope.copy())
