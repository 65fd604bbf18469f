"""The cycle envelope: a collision test beyond the paper that also runs while the arm moves.

Reference implementation (the specification) of the optional test switched on
by ``SensorParams(cycle_envelope=True)``; ``vcs_fmu/csrc/vcs_core.c``
(``envelope_*`` functions) performs the same floating-point operations in the
same order. The design and its reasons are in the section "Beyond the paper:
cycle envelope" of the module docstring of :mod:`vcs_fmu.sensor`; this module
is the step-by-step specification of one sample.

It runs once per sample, after the paper's per-joint steps 1 to 9, and sees
only what those steps already computed: the filtered model current I_DM,f of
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
   negated). ``quiet`` counts the samples since the last active one. A *move
   start* is an active sample after at least Q = envelope_quiet_samples quiet
   ones: a segment of the program begins there. Within a segment, samples run
   in bins of B = envelope_bin_samples; a new bin opens every B samples,
   until a bin boundary finds quiet >= Q: the segment is then *frozen* on its
   last bin, which covers the rest of the dwell however long the robot waits.
c. Learning (mode LEARNING, FSM in LEARNING): every segment seen from the
   first move start on is recorded as an *occurrence*: per bin, the I_DM,f of
   every joint at the bin's first sample (its reference, the program's clock
   face) and the band [lo, hi] of R over the bin's samples, per joint. A
   sample flagged by the paper's test (or an input fault) is left out of its
   joint's band. More bins than ``envelope_bins`` make the learning fail.
d. Tracking (mode ARMED): the segments repeat in the learned order. At a move
   start the next learned segment must start at the same I_DM,f (every joint
   within envelope_match_tol), and at every new bin inside the learned
   length the bin's reference must match; a live segment that opens two bins
   beyond its learned length, or freezes more than one bin before it, is
   another program too. Any mismatch: mode STANDBY (the output
   ``envelope_standby``) until the next adaptation request.
e. Test and adaptation (mode ARMED): b = the segment's bin (at most the last
   learned one); the band of bins b-1, b, b+1 of the segment (one bin of
   timing tolerance) widened by margin_i = envelope_margin * coll_bias0_i;
   ``envelope_collision[i]`` = R outside it (not on an input fault; a bin
   with no unflagged learned sample does not test). ``collision[i]`` becomes
   the OR with the paper's flag. Then, when no joint is flagged
   (``collision_any`` false), each joint's bound that R exceeds moves towards
   R by dt / envelope_tau_s of the gap (first-order, like eq. 14): the band
   follows drift, never a flagged sample.
f. Fold (at the end of learning): occurrence K - 1 is the partial segment in
   progress. The program's period M is the smallest number of segments with
   occurrence k matching occurrence k + M (references of the common bins
   within envelope_match_tol; complete occurrences also of the same length
   within one bin) for every k; it must be seen at least twice complete
   (K - 1 >= 2 M). Occurrences m + M, m + 2 M, ... are united into
   occurrence m (bins beyond its length into its last bin), in place; the
   live segment continues as (K - 1) mod M.
"""

from __future__ import annotations

import math
from array import array

#: Modes of the envelope (values shared with the C core).
OFF, WAITING, LEARNING, ARMED, STANDBY = 0, 1, 2, 3, 4
#: States of the sensitivity FSM the envelope follows (AdaptState values).
_INIT, _LEARNING = 1, 2


class EnvelopeState:
    """State of the cycle envelope of one sensor (all joints).

    Per bin (``envelope_bins`` of them) and joint, flat ``[bin * n + joint]``:
    ``ref`` (I_DM,f at the bin's first sample, A), ``lo`` and ``hi`` (band of
    R, A). Per segment (at most one per bin): ``seg_first`` (its first bin),
    ``seg_nb`` (its bins).
    """

    __slots__ = (
        "mode", "n", "started", "yp", "dp", "quiet", "t_bin", "t_pos", "frozen", "in_seg",
        "n_occ", "used", "overflow", "n_seg", "cur",
        "ref", "lo", "hi", "seg_first", "seg_nb",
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
        self.overflow = False             # learning ran out of bins
        self.n_seg = 0                    # M, segments of the learned cycle
        self.cur = 0                      # learned segment of the live one
        size = capacity * n_joints if enabled else 0
        self.ref = array("d", bytes(8 * size))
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


def _matches(E: EnvelopeState, ym, b: int, tol) -> bool:
    """I_DM,f of every joint within tol of the reference of bin b."""
    base = b * E.n
    ref = E.ref
    for i in range(E.n):
        if abs(ym[i] - ref[base + i]) > tol[i]:
            return False
    return True


def _same_occurrence(E: EnvelopeState, a: int, b: int, complete: bool, tol) -> bool:
    """Occurrences a and b of the recording are the same segment of the program."""
    fa, fb = E.seg_first[a], E.seg_first[b]
    na, nb = E.seg_nb[a], E.seg_nb[b]
    if complete and abs(na - nb) > 1:
        return False
    n = E.n
    ref = E.ref
    for k in range(na if na < nb else nb):
        pa = (fa + k) * n
        pb = (fb + k) * n
        for i in range(n):
            if abs(ref[pa + i] - ref[pb + i]) > tol[i]:
                return False
    return True


def _fold(E: EnvelopeState, tol) -> None:
    """Step f: find the period of the recording and unite its occurrences."""
    K = E.n_occ
    if E.overflow or K < 3:
        E.mode = STANDBY
        return
    period = 0
    for M in range(1, (K - 1) // 2 + 1):
        ok = True
        for k in range(K - M):
            if not _same_occurrence(E, k, k + M, k + M < K - 1, tol):
                ok = False
                break
        if ok:
            period = M
            break
    if period == 0:
        E.mode = STANDBY
        return
    n = E.n
    lo, hi = E.lo, E.hi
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
    E.n_seg = period
    E.used = E.seg_first[period - 1] + E.seg_nb[period - 1]
    E.cur = (K - 1) % period
    E.mode = ARMED


def _open_bin(E: EnvelopeState, ym, res, flagged) -> None:
    """Learning: a new bin for the occurrence being recorded (or overflow)."""
    if E.used >= len(E.seg_first):
        E.overflow = True
        return
    n = E.n
    base = E.used * n
    for i in range(n):
        E.ref[base + i] = ym[i]
        if flagged[i]:
            E.hi[base + i] = -math.inf
            E.lo[base + i] = math.inf
        else:
            E.hi[base + i] = res[i]
            E.lo[base + i] = res[i]
    E.used += 1
    E.seg_nb[E.n_occ - 1] += 1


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

    # a. Mode, from the sensitivity FSM.
    if adapt_state == _INIT:
        E.mode = LEARNING
        E.n_occ = 0
        E.used = 0
        E.overflow = False
        E.n_seg = 0
    elif E.mode == LEARNING and adapt_state != _LEARNING:
        _fold(E, p.envelope_match_tol)

    # b. Program clock, from I_DM,f.
    if not E.started:
        for i in range(n):
            E.yp[i] = ym[i]
            E.dp[i] = 0.0
        E.started = True
    active = False
    for i in range(n):
        d = (ym[i] - E.yp[i]) * inv_dt
        dd = (d - E.dp[i]) * inv_dt
        E.yp[i] = ym[i]
        E.dp[i] = d
        if abs(d) > p.steady_rate_limit[i] or abs(dd) > p.steady_accel_limit[i]:
            active = True
    q = p.envelope_quiet_samples
    move_start = active and E.quiet >= q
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
                if E.quiet >= q:
                    E.frozen = True
                    froze = True
                else:
                    E.t_bin += 1
                    new_bin = True

    tol = p.envelope_match_tol
    # c. Learning: record the segments.
    if E.mode == LEARNING:
        if adapt_state != _LEARNING or E.overflow:
            return ecol
        flagged = [col[i] or fault[i] for i in range(n)]
        if move_start:
            if E.n_occ < len(E.seg_first) and E.used < len(E.seg_first):
                E.seg_first[E.n_occ] = E.used
                E.seg_nb[E.n_occ] = 0
                E.n_occ += 1
                _open_bin(E, ym, res, flagged)
            else:
                E.overflow = True
        elif E.n_occ > 0:
            if new_bin:
                _open_bin(E, ym, res, flagged)
            else:
                base = (E.used - 1) * n
                for i in range(n):
                    if not flagged[i]:
                        if res[i] > E.hi[base + i]:
                            E.hi[base + i] = res[i]
                        if res[i] < E.lo[base + i]:
                            E.lo[base + i] = res[i]
        return ecol
    if E.mode != ARMED:
        return ecol

    # d. Tracking: the live segment must follow the learned program.
    if move_start:
        nxt = E.cur + 1
        if nxt == E.n_seg:
            nxt = 0
        if _matches(E, ym, E.seg_first[nxt], tol):
            E.cur = nxt
        else:
            E.mode = STANDBY
            return ecol
    nb = E.seg_nb[E.cur]
    if new_bin and not move_start:
        if E.t_bin < nb:
            if not _matches(E, ym, E.seg_first[E.cur] + E.t_bin, tol):
                E.mode = STANDBY
                return ecol
        elif E.t_bin > nb:
            E.mode = STANDBY
            return ecol
    if froze and E.t_bin < nb - 2:
        E.mode = STANDBY
        return ecol

    # e. Test, then adaptation from unflagged samples.
    b = E.t_bin if E.t_bin < nb else nb - 1
    first = E.seg_first[E.cur]
    b0 = b - 1 if b > 0 else 0
    b1 = b + 1 if b + 1 < nb else nb - 1
    lo, hi = E.lo, E.hi
    any_col = False
    for i in range(n):
        if fault[i]:
            any_col = any_col or col[i]
            continue
        h = -math.inf
        lw = math.inf
        for bb in range(b0, b1 + 1):
            k = (first + bb) * n + i
            if hi[k] > h:
                h = hi[k]
            if lo[k] < lw:
                lw = lo[k]
        if lw <= h:
            m = p.envelope_margin * p.coll_bias0[i]
            r = res[i]
            if r > h + m or r < lw - m:
                ecol[i] = True
                col[i] = True
        any_col = any_col or col[i]
    if not any_col:
        a = p.dt / p.envelope_tau_s
        base = (first + b) * n
        for i in range(n):
            k = base + i
            if lo[k] <= hi[k]:
                r = res[i]
                if r > hi[k]:
                    hi[k] += a * (r - hi[k])
                elif r < lo[k]:
                    lo[k] += a * (r - lo[k])
    return ecol
