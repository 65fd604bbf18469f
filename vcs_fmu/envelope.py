"""The cycle envelope: a collision test beyond the paper that also runs while the arm moves.

Reference implementation (the specification) of the optional test switched on
by ``SensorParams(cycle_envelope=True)``; ``vcs_fmu/csrc/vcs_core.c``
(``envelope_step`` and the ``env_*`` functions) performs the same
floating-point operations in the same order. The design and its reasons are in
the section "Beyond the paper: cycle envelope" of the module docstring of
:mod:`vcs_fmu.sensor`; this module is the step-by-step specification.

It runs once per sample, after the paper's per-joint steps 1 to 7 and before
its steps 8 to 10 (which leave out of a joint's learning a sample flagged here
on it), and sees only what steps 1 to 7 computed: the filtered model current I_DM,f of
every joint (``_Joint.ym``), the residue R (eq. 1), the paper's collision
flags and input faults, and the state of the sensitivity FSM (Figure 10).

One sample (E is the envelope state)
------------------------------------
a. Mode, from the sensitivity FSM: on the INIT sample (a rising edge of
   ``adapt_request``) the learned envelope is dropped and E.mode = LEARNING;
   recording starts at the first move start during LEARNING. When the FSM
   leaves LEARNING (or never entered it), the recording is folded (step f)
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
   the robot waits.
c. Learning (mode LEARNING, FSM in LEARNING): every segment seen from the
   first move start on is recorded as an *occurrence*: per bin and joint, the
   range [rlo, rhi] of I_DM,f over the bin's samples (the program's clock
   face) and the band [lo, hi] of R. A sample flagged by the paper's test or
   an input fault is left out of its joint's band (a bin opened on one starts
   empty), a faulty one also out of the range of I_DM,f. When the
   ``envelope_bins`` bins (or as many occurrences) are used up, the recording
   stops where it is (its last occurrence partial) and only the move starts
   are counted (``n_late``) until learning ends: the Set service may wait
   for a reliable estimate (issue 10) far beyond the learning time, and a
   long learning phase is no reason to stand down.
d. Tracking (mode ARMED): the segments repeat in the learned order (a move
   start moves on to the next learned segment). At every sample, I_DM,f of
   every joint (but faulty ones) must lie in the learned range of its bin
   widened by envelope_match_tol (a changed program shows in I_DM before the
   current loop makes it show in R); beyond its learned length a live segment
   may only be quiet (its bin stays the last learned one); and a live segment
   that freezes more than one bin before its learned length is another
   program. Any mismatch: mode STANDBY (output ``envelope_standby``) before
   the test, until the next adaptation request.
e. Adaptation and test (mode ARMED): b = the segment's bin (at most the last
   learned one). A *visit* of a bin is the run of samples that the live
   segment spends on it (the frozen bin of a dwell is one visit, however long
   the wait). When a sample belongs to another bin than the visit in progress
   (or is a move start), that visit ends: unless a sample of it was flagged
   (``collision_any``: either test, any joint), each joint's bound of its bin
   that the range [vlo, vhi] of R over the visit exceeds moves towards it by
   a = B * dt / envelope_tau_s of the gap (at most 1), first order like eq.
   14: once per visit, so a bin visited for one sample follows a drift as
   closely as one visited for B, and a long wait does not speed it up. Then
   the test: bin b's band widened by margin_i = envelope_margin *
   coll_bias0_i; ``envelope_collision[i]`` = R outside it (not on an input
   fault; bins with no unflagged learned sample do not test).
   ``collision[i]`` becomes the OR with the paper's flag. Every sample enters
   the visit's range of R (of the joints without an input fault); a sample
   flagged on any joint spoils the visit: it teaches nothing.
f. Fold (at the end of learning): occurrence K - 1 is the segment in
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

import math
from array import array

__all__ = [
    "ARMED",
    "LEARNING",
    "OFF",
    "STANDBY",
    "WAITING",
    "EnvelopeState",
    "envelope_step",
]

#: Modes of the envelope (values shared with the C core).
OFF, WAITING, LEARNING, ARMED, STANDBY = 0, 1, 2, 3, 4
#: States of the sensitivity FSM the envelope follows (AdaptState values).
_INIT, _LEARNING = 1, 2


class EnvelopeState:
    """State of the cycle envelope of one sensor (all joints).

    Per bin (``envelope_bins`` of them) and joint, flat ``[bin * n + joint]``:
    ``rlo``, ``rhi`` (range of I_DM,f, A), ``lo``, ``hi`` (band of R, A). Per
    segment (at most one per bin): ``seg_first`` (its first bin), ``seg_nb``
    (its bins).
    """

    __slots__ = (
        "mode", "n", "started", "yp", "dp", "quiet", "t_bin", "t_pos", "frozen", "in_seg",
        "n_occ", "used", "overflow", "n_seg", "cur", "n_late",
        "v_bin", "v_spoiled", "vlo", "vhi",
        "rlo", "rhi", "lo", "hi", "seg_first", "seg_nb",
    )

    def __init__(self, n_joints: int, capacity: int, enabled: bool) -> None:
        self.mode = WAITING if enabled else OFF
        self.n = n_joints
        self.started = False              # yp, dp hold a previous sample
        self.yp = [0.0] * n_joints        # I_DM,f of the previous sample
        self.dp = [0.0] * n_joints        # its derivative
        self.quiet = 0                    # samples since the program was last active
        self.t_bin = 0                    # bin of the live segment
        self.t_pos = 0                    # sample within that bin
        self.frozen = False               # the live segment stays on its bin
        self.in_seg = False               # a move start was seen
        self.n_occ = 0                    # occurrences recorded (learning)
        self.used = 0                     # bins in use
        self.overflow = False             # the recording is full (learning goes on)
        self.n_seg = 0                    # M, segments of the learned cycle
        self.cur = 0                      # learned segment of the live one
        self.n_late = 0                   # move starts since the recording filled
        self.v_bin = -1                   # bin of the visit in progress (-1: none)
        self.v_spoiled = False            # a sample of that visit was flagged
        self.vlo = [math.inf] * n_joints  # range of R over that visit's samples
        self.vhi = [-math.inf] * n_joints
        size = capacity * n_joints if enabled else 0
        self.rlo = array("d", bytes(8 * size))
        self.rhi = array("d", bytes(8 * size))
        self.lo = array("d", bytes(8 * size))
        self.hi = array("d", bytes(8 * size))
        cap = capacity if enabled else 0
        self.seg_first = array("i", bytes(4 * cap))
        self.seg_nb = array("i", bytes(4 * cap))

    def __deepcopy__(self, memo) -> EnvelopeState:
        new = object.__new__(EnvelopeState)
        for name in EnvelopeState.__slots__:
            v = getattr(self, name)
            if isinstance(v, array):
                v = v.__copy__()
            elif isinstance(v, list):
                v = v[:]
            setattr(new, name, v)
        return new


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
    """Step f: find the period of the recording and unite its occurrences."""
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


def envelope_step(E: EnvelopeState, p, joints, adapt_state: int, res, col, fault):
    """One sample of the cycle envelope (steps a to e of the module docstring).

    Parameters
    ----------
    E : EnvelopeState
    p : SensorParams
    joints : list of per-joint states (``ym``: I_DM,f of this sample)
    adapt_state : state of the sensitivity FSM after step 0 of this sample
    res, col, fault : per-joint R, the paper's collision flags, input faults
        (lists; ``col`` is OR-ed with the envelope's flags in place)

    Returns
    -------
    list of bool
        ``envelope_collision`` per joint.
    """
    n = E.n
    ecol = [False] * n
    if E.mode == OFF:
        return ecol
    inv_dt = 1.0 / p.dt
    ym = [j.ym for j in joints]
    tol = p.envelope_match_tol

    # a. Mode, from the sensitivity FSM.
    if adapt_state == _INIT:
        E.mode = LEARNING
        E.n_occ = 0
        E.used = 0
        E.overflow = False
        E.n_late = 0
        E.n_seg = 0
        E.v_bin = -1
    elif E.mode == LEARNING and adapt_state != _LEARNING:
        _fold(E, tol)

    # b. Program clock, from I_DM,f.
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

    # c. Learning: record the segments.
    if E.mode == LEARNING:
        if adapt_state != _LEARNING:
            return ecol
        if E.overflow:
            # the recording is full: count the segments it no longer records
            if move_start and E.n_late < 2**31 - 1:
                E.n_late += 1
            return ecol
        if move_start:
            if E.n_occ < len(E.seg_first):
                E.seg_first[E.n_occ] = E.used
                E.seg_nb[E.n_occ] = 0
                E.n_occ += 1
                _open_bin(E, ym, res, col, fault)
            else:
                E.overflow = True
                E.n_late = 1
        elif E.n_occ > 0:
            if new_bin:
                _open_bin(E, ym, res, col, fault)
            else:
                _record(E, ym, res, col, fault)
        return ecol
    if E.mode != ARMED:
        return ecol

    # d. Tracking: the live segment must follow the learned program.
    if move_start:
        E.cur = E.cur + 1 if E.cur + 1 < E.n_seg else 0
    nb = E.seg_nb[E.cur]
    first = E.seg_first[E.cur]
    b = E.t_bin if E.t_bin < nb else nb - 1
    if (not move_start and active and E.t_bin >= nb) or (froze and E.t_bin < nb - 2) \
            or not _on_program(E, ym, first + b, tol, fault):
        E.mode = STANDBY
        return ecol

    # e. Adaptation at the end of a bin's visit, then the test.
    lo, hi = E.lo, E.hi
    k = first + b
    vlo, vhi = E.vlo, E.vhi
    if move_start or k != E.v_bin:
        if E.v_bin >= 0 and not E.v_spoiled:
            _adapt(E, p, E.v_bin)
        E.v_bin = k
        E.v_spoiled = False
        for i in range(n):
            vlo[i] = math.inf
            vhi[i] = -math.inf
    base = k * n
    margin_k, bias0 = p.envelope_margin, p.coll_bias0
    any_col = False
    for i in range(n):
        if fault[i]:
            any_col = any_col or col[i]
            continue
        r = res[i]
        if r > vhi[i]:
            vhi[i] = r
        if r < vlo[i]:
            vlo[i] = r
        h = hi[base + i]
        lw = lo[base + i]
        if lw <= h:
            m = margin_k * bias0[i]
            if r > h + m or r < lw - m:
                ecol[i] = True
                col[i] = True
        any_col = any_col or col[i]
    if any_col:
        E.v_spoiled = True      # the visit's range holds a flagged sample: never applied
    return ecol


def _adapt(E: EnvelopeState, p, k: int) -> None:
    """Step e: the band of bin k moves towards the range of R over its visit."""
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
