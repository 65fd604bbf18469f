"""The cycle envelope: a collision test beyond the paper that also runs while the arm moves.

Reference implementation (the specification) of the optional test switched on
by ``SensorParams(cycle_envelope=True)``; the C core performs the same
floating-point operations in the same order. Why it exists and how it is
designed: ``docs/design/envelope.md``; where it sits in a sample: the module
docstring of :mod:`vcs_fmu.sensor`.

It sees only what the paper's sensor computes: the filtered model current
I_DM,f of every joint, the residue R (eq. 1), the paper's collision flags, the
input faults and the state of the sensitivity FSM (Figure 10). Each sample has
two halves. :func:`envelope_test` runs beside the paper's test, after the
pre-processing of every joint and before the paper's steps 3 to 10 (so a
sample it flags on a joint can be kept out of that joint's learning from the
start); :func:`envelope_learn` runs after the paper's steps, when the paper's
flags are known.

One sample (E is the envelope state)
------------------------------------
:func:`envelope_test`:

a. Mode, from the sensitivity FSM: on the INIT sample (a rising edge of
   ``adapt_request``) the learned envelope is dropped and E.mode = LEARNING;
   recording starts at the first move start during LEARNING. When the FSM
   leaves LEARNING (or never entered it), the recording is folded (step g)
   into the envelope: mode ARMED, or STANDBY if the recording does not repeat.
b. Program clock, from I_DM only: per joint, backward differences of I_DM,f
   (d, dd as step 1 of the paper); the program is *active* when any joint has
   |d| > steady_rate_limit or |dd| > steady_accel_limit (the paper's row 1,
   negated; a joint with an input fault keeps its last d and counts as active
   if |d| exceeds the limit). ``quiet`` counts the samples since the last
   active one. A *move start* is an active sample after a quiet one: a
   segment of the program begins there (so a wait, whatever its length, zero
   included, only delays the next segment). Within a segment, samples run in
   bins of B = envelope_bin_samples; a new bin opens every B samples, until a
   bin boundary finds quiet >= Q = envelope_quiet_samples: the segment is then
   *frozen* on its last bin, which covers the rest of the dwell however long
   the robot waits. The clock's reading of the sample (``move_start``,
   ``new_bin``) is kept for :func:`envelope_learn`.
c. Tracking (mode ARMED): the segments repeat in the learned order (a move
   start moves on to the next learned segment). At every sample, I_DM,f of
   every joint (but faulty ones) must lie in the learned range of its bin
   widened by envelope_match_tol (a changed program shows in I_DM before the
   current loop makes it show in R); beyond its learned length a live segment
   may only be quiet (its bin stays the last learned one); and a live segment
   that freezes more than one bin before its learned length is another
   program. Any mismatch: mode STANDBY (output ``envelope_standby``) before
   the test, until the next adaptation request.
d. Adaptation and test (mode ARMED): b = the segment's bin (at most the last
   learned one). A *visit* of a bin is the run of samples that the live
   segment spends on it (the frozen bin of a dwell is one visit, however long
   the wait). When a sample belongs to another bin than the visit in progress
   (or is a move start), that visit ends: unless a sample of it was flagged
   (step f), each joint's bound of its bin that the range [vlo, vhi] of R
   over the visit exceeds moves towards it by a = B * dt / envelope_tau_s of
   the gap (at most 1), first order like eq. 14: once per visit, so a bin
   visited for one sample follows a drift as closely as one visited for B,
   and a long wait does not speed it up. Then the test: bin b's band widened
   by margin_i = envelope_margin * coll_bias0_i; ``envelope_collision[i]`` =
   R outside it (not on an input fault; bins with no unflagged learned sample
   do not test). The sensor's ``collision[i]`` is the OR with the paper's flag.

:func:`envelope_learn`:

e. Recording (mode LEARNING, FSM in LEARNING): every segment seen from the
   first move start on is recorded as an *occurrence*: per bin and joint, the
   range [rlo, rhi] of I_DM,f over the bin's samples (the program's clock
   face) and the band [lo, hi] of R. A sample flagged by the paper's test or
   an input fault is left out of its joint's band (a bin opened on one starts
   empty), a faulty one also out of the range of I_DM,f. When the
   ``envelope_bins`` bins (or as many occurrences) are used up, the recording
   stops where it is (its last occurrence partial) and only the move starts
   are counted (``n_late``) until learning ends: the Set service may wait for
   a reliable estimate far beyond the learning time, and a long learning
   phase is no reason to stand down.
f. The visit learns (mode ARMED, the test ran): R of every joint without an
   input fault enters the visit's range [vlo, vhi]; a sample flagged on any
   joint (``collision_any``: either test, or an input fault) spoils the
   visit: it teaches nothing (step d).

g. Fold (at the end of learning, step a): occurrence K - 1 is the segment in
   progress (partial). The program's period M is the smallest number of
   segments for which occurrence k matches occurrence k + M for every k
   (ranges of I_DM,f of their common bins within envelope_match_tol, the
   last bin of the partial occurrence left out); every segment must have
   been seen twice in the recording, the second time possibly partial
   (K >= 2 M).
   Occurrences m + M, m + 2 M, ... are united into occurrence m (bins beyond
   its length into its last bin), in place; then each bin's band becomes the
   union of its own and its neighbours' in the segment (one bin of timing
   tolerance, so the test reads one bin); the live segment continues as
   (K - 1 + n_late) mod M (n_late: move starts after the recording filled).
"""

from __future__ import annotations

import dataclasses
import math
from array import array
from enum import IntEnum

__all__ = [
    "ARMED",
    "LEARNING",
    "OFF",
    "STANDBY",
    "WAITING",
    "EnvelopeMode",
    "EnvelopeState",
    "envelope_learn",
    "envelope_test",
]


class EnvelopeMode(IntEnum):
    """Modes of the envelope (values shared with the C core)."""

    OFF = 0          # switched off (``cycle_envelope`` false)
    WAITING = 1      # no adaptation request yet
    LEARNING = 2     # recording the program
    ARMED = 3        # testing
    STANDBY = 4      # stood down until the next adaptation request


OFF = EnvelopeMode.OFF
WAITING = EnvelopeMode.WAITING
LEARNING = EnvelopeMode.LEARNING
ARMED = EnvelopeMode.ARMED
STANDBY = EnvelopeMode.STANDBY


@dataclasses.dataclass(slots=True)
class EnvelopeState:
    """State of the cycle envelope of one sensor (all joints).

    Per bin (``envelope_bins`` of them) and joint, flat ``[bin * n + joint]``:
    ``rlo``, ``rhi`` (range of I_DM,f, A), ``lo``, ``hi`` (band of R, A). Per
    segment (at most one per bin): ``seg_first`` (its first bin), ``seg_nb``
    (its bins). :meth:`empty` makes the state of a new sensor; ``copy.deepcopy``
    and the faster :meth:`copy` give independent copies.
    """

    n: int                            # joints
    mode: EnvelopeMode = OFF
    started: bool = False             # yp, dp hold a previous sample
    yp: list = dataclasses.field(default_factory=list)   # I_DM,f of the previous sample
    dp: list = dataclasses.field(default_factory=list)   # its derivative
    quiet: int = 0                    # samples since the program was last active
    t_bin: int = 0                    # bin of the live segment
    t_pos: int = 0                    # sample within that bin
    frozen: bool = False              # the live segment stays on its bin
    in_seg: bool = False              # a move start was seen
    move_start: bool = False          # the clock's reading of the latest sample (step b)
    new_bin: bool = False             # ... and whether it opened a bin
    n_occ: int = 0                    # occurrences recorded (learning)
    used: int = 0                     # bins in use
    overflow: bool = False            # the recording is full (learning goes on)
    n_seg: int = 0                    # M, segments of the learned cycle
    cur: int = 0                      # learned segment of the live one
    n_late: int = 0                   # move starts since the recording filled
    v_bin: int = -1                   # bin of the visit in progress (-1: none)
    v_spoiled: bool = False           # a sample of that visit was flagged
    vlo: list = dataclasses.field(default_factory=list)  # range of R over that visit
    vhi: list = dataclasses.field(default_factory=list)
    rlo: array = dataclasses.field(default_factory=lambda: array("d"))
    rhi: array = dataclasses.field(default_factory=lambda: array("d"))
    lo: array = dataclasses.field(default_factory=lambda: array("d"))
    hi: array = dataclasses.field(default_factory=lambda: array("d"))
    seg_first: array = dataclasses.field(default_factory=lambda: array("i"))
    seg_nb: array = dataclasses.field(default_factory=lambda: array("i"))

    @classmethod
    def empty(cls, n_joints: int, capacity: int, enabled: bool) -> EnvelopeState:
        """The state of a new sensor: ``capacity`` bins (none when not ``enabled``)."""
        size = capacity * n_joints if enabled else 0
        cap = capacity if enabled else 0
        return cls(n=n_joints, mode=WAITING if enabled else OFF,
                   yp=[0.0] * n_joints, dp=[0.0] * n_joints,
                   vlo=[math.inf] * n_joints, vhi=[-math.inf] * n_joints,
                   rlo=array("d", bytes(8 * size)), rhi=array("d", bytes(8 * size)),
                   lo=array("d", bytes(8 * size)), hi=array("d", bytes(8 * size)),
                   seg_first=array("i", bytes(4 * cap)), seg_nb=array("i", bytes(4 * cap)))

    def copy(self) -> EnvelopeState:
        """An independent copy: every field, its lists and arrays copied."""
        return dataclasses.replace(self, **{
            name: getattr(self, name)[:] for name in _SEQUENCE_FIELDS})


#: Fields of ``EnvelopeState`` that hold a list or an array (copied by ``copy``).
_SEQUENCE_FIELDS = tuple(f.name for f in dataclasses.fields(EnvelopeState)
                         if f.default_factory is not dataclasses.MISSING)


def _same_occurrence(E: EnvelopeState, a: int, b: int, partial_b: bool, tol) -> bool:
    """Occurrences a and b (b after a; ``partial_b``: still being recorded) of the
    recording are the same segment of the program."""
    fa, fb = E.seg_first[a], E.seg_first[b]
    na, nb = E.seg_nb[a], E.seg_nb[b]
    if partial_b:
        nb -= 1                     # its last bin is not complete
    n = E.n
    rlo, rhi = E.rlo, E.rhi
    for k in range(na if na < nb else nb):
        pa = (fa + k) * n
        pb = (fb + k) * n
        for i in range(n):
            if abs(rlo[pa + i] - rlo[pb + i]) > tol[i] or abs(rhi[pa + i] - rhi[pb + i]) > tol[i]:
                return False
    return True


def _fold(E: EnvelopeState, tol) -> None:
    """Step g: find the period of the recording and unite its occurrences."""
    K = E.n_occ
    if K < 2:
        E.mode = STANDBY
        return
    period = 0
    for M in range(1, K // 2 + 1):
        ok = True
        for k in range(K - M):
            if not _same_occurrence(E, k, k + M, k + M == K - 1, tol):
                ok = False
                break
        if ok:
            period = M
            break
    if period == 0:
        E.mode = STANDBY
        return
    n = E.n
    rlo, rhi, lo, hi = E.rlo, E.rhi, E.lo, E.hi
    for m in range(period):
        fm = E.seg_first[m]
        last = E.seg_nb[m] - 1
        for k in range(m + period, K, period):
            fk = E.seg_first[k]
            for b in range(E.seg_nb[k]):
                dst = (fm + (b if b < last else last)) * n
                src = (fk + b) * n
                for i in range(n):
                    if hi[src + i] > hi[dst + i]:
                        hi[dst + i] = hi[src + i]
                    if lo[src + i] < lo[dst + i]:
                        lo[dst + i] = lo[src + i]
                    if rhi[src + i] > rhi[dst + i]:
                        rhi[dst + i] = rhi[src + i]
                    if rlo[src + i] < rlo[dst + i]:
                        rlo[dst + i] = rlo[src + i]
    for m in range(period):
        fm = E.seg_first[m]
        nb = E.seg_nb[m]
        for i in range(n):
            prev_hi = hi[fm * n + i]
            prev_lo = lo[fm * n + i]
            for b in range(nb):
                k = (fm + b) * n + i
                cur_hi = hi[k]
                cur_lo = lo[k]
                h = cur_hi if cur_hi > prev_hi else prev_hi
                lw = cur_lo if cur_lo < prev_lo else prev_lo
                if b + 1 < nb:
                    if hi[k + n] > h:
                        h = hi[k + n]
                    if lo[k + n] < lw:
                        lw = lo[k + n]
                hi[k] = h
                lo[k] = lw
                prev_hi = cur_hi
                prev_lo = cur_lo
    E.n_seg = period
    E.used = E.seg_first[period - 1] + E.seg_nb[period - 1]
    E.cur = (K - 1 + E.n_late) % period     # later by the move starts not recorded
    E.mode = ARMED


def _open_bin(E: EnvelopeState, ym, res, col, fault) -> None:
    """Learning: a new bin for the occurrence being recorded (or overflow)."""
    if E.used >= len(E.seg_first):
        E.overflow = True
        return
    n = E.n
    base = E.used * n
    for i in range(n):
        E.rlo[base + i] = ym[i]
        E.rhi[base + i] = ym[i]
        if col[i] or fault[i]:
            E.hi[base + i] = -math.inf
            E.lo[base + i] = math.inf
        else:
            E.hi[base + i] = res[i]
            E.lo[base + i] = res[i]
    E.used += 1
    E.seg_nb[E.n_occ - 1] += 1


def _record(E: EnvelopeState, ym, res, col, fault) -> None:
    """Learning: one more sample into the bin being recorded."""
    base = (E.used - 1) * E.n
    for i in range(E.n):
        if fault[i]:
            continue
        k = base + i
        if ym[i] < E.rlo[k]:
            E.rlo[k] = ym[i]
        if ym[i] > E.rhi[k]:
            E.rhi[k] = ym[i]
        if not col[i]:
            if res[i] > E.hi[k]:
                E.hi[k] = res[i]
            if res[i] < E.lo[k]:
                E.lo[k] = res[i]


def _on_program(E: EnvelopeState, ym, k: int, tol, fault) -> bool:
    """I_DM,f of every joint (but faulty ones) in the learned range of bin k, within tol."""
    rlo, rhi = E.rlo, E.rhi
    base = k * E.n
    for i in range(E.n):
        if fault[i]:
            continue
        y = ym[i]
        if y < rlo[base + i] - tol[i] or y > rhi[base + i] + tol[i]:
            return False
    return True


def envelope_test(E: EnvelopeState, p, ym, res, fault, init: bool, learning: bool) -> list:
    """The first half of a sample: steps a to d of the module docstring.

    Parameters
    ----------
    E : EnvelopeState
    p : SensorParams
    ym, res, fault : lists, per joint
        I_DM,f (held on an input fault), R (eq. 1) and the input faults of this sample.
    init, learning : bool
        The sensitivity FSM is in INIT (this is the sample of the Init service), or
        in LEARNING, after its step of this sample.

    Returns
    -------
    list of bool
        ``envelope_collision`` per joint.
    """
    n = E.n
    ecol = [False] * n
    if E.mode == OFF:
        return ecol
    tol = p.envelope_match_tol

    # a. Mode, from the sensitivity FSM.
    if init:
        E.mode = LEARNING
        E.n_occ = 0
        E.used = 0
        E.overflow = False
        E.n_late = 0
        E.n_seg = 0
        E.v_bin = -1
    elif E.mode == LEARNING and not learning:
        _fold(E, tol)

    # b. Program clock, from I_DM,f.
    active, froze = _program_clock(E, p, ym, fault)
    if E.mode != ARMED:
        return ecol

    # c. Tracking: the live segment must follow the learned program.
    if E.move_start:
        E.cur = E.cur + 1 if E.cur + 1 < E.n_seg else 0
    nb = E.seg_nb[E.cur]
    first = E.seg_first[E.cur]
    b = E.t_bin if E.t_bin < nb else nb - 1
    if (not E.move_start and active and E.t_bin >= nb) or (froze and E.t_bin < nb - 2) \
            or not _on_program(E, ym, first + b, tol, fault):
        E.mode = STANDBY
        return ecol

    # d. Adaptation at the end of a bin's visit, then the test.
    k = first + b
    if E.move_start or k != E.v_bin:
        if E.v_bin >= 0 and not E.v_spoiled:
            _adapt(E, p, E.v_bin)
        E.v_bin = k
        E.v_spoiled = False
        for i in range(n):
            E.vlo[i] = math.inf
            E.vhi[i] = -math.inf
    lo, hi = E.lo, E.hi
    base = k * n
    margin_k, bias0 = p.envelope_margin, p.coll_bias0
    for i in range(n):
        if fault[i]:
            continue
        r = res[i]
        h = hi[base + i]
        lw = lo[base + i]
        if lw <= h:
            m = margin_k * bias0[i]
            if r > h + m or r < lw - m:
                ecol[i] = True
    return ecol


def envelope_learn(E: EnvelopeState, ym, res, col, fault, learning: bool) -> None:
    """The second half of a sample: steps e and f of the module docstring.

    ``col`` is the sensor's ``collision`` of this sample per joint (the paper's test
    OR the envelope's, asserted on an input fault); the other arguments are those
    of :func:`envelope_test` for the same sample.
    """
    if E.mode == LEARNING:
        if learning:                # e. Recording (not on the sample of the Init service)
            _record_sample(E, ym, res, col, fault)
    elif E.mode == ARMED:
        # f. The visit learns the range of R, unless a sample of it is flagged.
        vlo, vhi = E.vlo, E.vhi
        for i in range(E.n):
            if fault[i]:
                continue
            r = res[i]
            if r > vhi[i]:
                vhi[i] = r
            if r < vlo[i]:
                vlo[i] = r
        if any(col):
            E.v_spoiled = True      # the visit's range holds a flagged sample: never applied


def _program_clock(E: EnvelopeState, p, ym, fault) -> tuple[bool, bool]:
    """Step b: advance the program clock by one sample; returns whether the program
    is active and whether the live segment froze on this sample (``E.move_start`` and
    ``E.new_bin`` say whether a segment or a bin began)."""
    n = E.n
    inv_dt = 1.0 / p.dt
    if not E.started:
        for i in range(n):
            E.yp[i] = ym[i]
            E.dp[i] = 0.0
        E.started = True
    active = False
    yp, dp = E.yp, E.dp
    rate_limit, accel_limit = p.steady_rate_limit, p.steady_accel_limit
    for i in range(n):
        if fault[i]:
            # I_DM,f is held: keep the derivatives, judge by the last one
            if abs(dp[i]) > rate_limit[i]:
                active = True
            continue
        d = (ym[i] - yp[i]) * inv_dt
        dd = (d - dp[i]) * inv_dt
        yp[i] = ym[i]
        dp[i] = d
        if abs(d) > rate_limit[i] or abs(dd) > accel_limit[i]:
            active = True
    move_start = active and E.quiet >= 1
    E.quiet = 0 if active else E.quiet + 1
    new_bin = False
    froze = False
    if move_start:
        E.t_bin = 0
        E.t_pos = 0
        E.frozen = False
        E.in_seg = True
        new_bin = True
    elif E.in_seg:
        E.t_pos += 1
        if E.t_pos == p.envelope_bin_samples:
            E.t_pos = 0
            if not E.frozen:
                if E.quiet >= p.envelope_quiet_samples:
                    E.frozen = True
                    froze = True
                else:
                    E.t_bin += 1
                    new_bin = True
    E.move_start = move_start
    E.new_bin = new_bin
    return active, froze


def _record_sample(E: EnvelopeState, ym, res, col, fault) -> None:
    """Step e: one sample of the learning phase into the recording."""
    if E.overflow:
        # the recording is full: count the segments it no longer records
        if E.move_start and E.n_late < 2**31 - 1:
            E.n_late += 1
        return
    if E.move_start:
        if E.n_occ < len(E.seg_first):
            E.seg_first[E.n_occ] = E.used
            E.seg_nb[E.n_occ] = 0
            E.n_occ += 1
            _open_bin(E, ym, res, col, fault)
        else:
            E.overflow = True
            E.n_late = 1
    elif E.n_occ > 0:
        if E.new_bin:
            _open_bin(E, ym, res, col, fault)
        else:
            _record(E, ym, res, col, fault)


def _adapt(E: EnvelopeState, p, k: int) -> None:
    """Step d: the band of bin k moves towards the range of R over its visit."""
    a = p.envelope_bin_samples * p.dt / p.envelope_tau_s
    if a > 1.0:
        a = 1.0
    n = E.n
    lo, hi, vlo, vhi = E.lo, E.hi, E.vlo, E.vhi
    base = k * n
    for i in range(n):
        j = base + i
        if lo[j] <= hi[j]:
            if vhi[i] > hi[j]:
                hi[j] += a * (vhi[i] - hi[j])
            if vlo[i] < lo[j]:
                lo[j] += a * (vlo[i] - lo[j])
