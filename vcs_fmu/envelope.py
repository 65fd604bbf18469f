"""The cycle envelope: a collision test beyond the paper that also runs while the arm moves.

Reference implementation (the specification) of the optional test switched on
by ``SensorParams(cycle_envelope=True)``; the C core performs the same
floating-point operations in the same order. Why it exists and how it is
designed: ``docs/design/envelope.md``; where it sits in a sample: the module
docstring of :mod:`vcs_fmu.sensor`.

It sees only what the paper's sensor computes: the filtered model current
I_DM,f of every joint, the residue R (eq. 1), the paper's collision flags, the
input faults, the Init service of the sensitivity FSM (Figure 10) and the
``supervision_scale`` input. Each sample has two halves. :func:`envelope_test`
runs beside the paper's test, after the pre-processing of every joint and
before the paper's steps 3 to 10 (so a sample it flags on a joint can be kept
out of that joint's learning from the start); :func:`envelope_learn` runs
after the paper's steps, when the paper's flags are known.

One sample (E is the envelope state)
------------------------------------
:func:`envelope_test`:

a. Mode: on the INIT sample (a rising edge of ``adapt_request``) the learned
   envelope is dropped and E.mode = LEARNING, the recording restarted (step
   e) and the learning clock ``learn_k`` set to 0; in LEARNING and STANDBY
   ``learn_k`` counts the samples since.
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
c. Fold (modes LEARNING and STANDBY, at a move start once ``learn_k`` has
   reached the learning time ``learning_samples``): the recording's complete
   occurrences (step e) are searched for the program's period (step g). Found:
   mode ARMED on this sample. Not found: mode STANDBY (the recording goes on,
   and the fold is tried again at the next move start; a full recording
   starts again from this move start). The envelope thus arms at the end of
   the learning time or at the first full repetition of the program after it,
   whatever the Set service of the paper does.
d. Tracking (mode ARMED): the segments repeat in the learned order (a move
   start moves on to the next learned segment). At every sample, I_DM,f of
   every joint (but faulty ones) must lie in the learned range of its bin or
   of a neighbour in the segment, widened by envelope_match_tol (a changed
   program shows in I_DM before the current loop makes it show in R; the
   neighbours make it independent of where a sample falls within a bin);
   beyond its learned length a live segment may only be quiet (its bin stays
   the last learned one); and a live segment that freezes more than one bin
   before its learned length is another program. Any mismatch: mode STANDBY
   (output ``envelope_standby``, ``why`` the reason) before the test; the
   learned envelope is dropped, ``learn_k`` restarts and the recording starts
   again: the envelope re-learns the program it now sees and re-arms by step
   c once that repeats, with no adaptation request.
e. Visits, the offset and the test (mode ARMED): b = the segment's bin (at
   most the last learned one). A *visit* of a bin is the run of samples that
   the live segment spends on it (the frozen bin of a dwell is one visit,
   however long the wait). When a sample belongs to another bin than the
   visit in progress (or is a move start), that visit ends: unless it was
   spoiled (step f) or frozen, each joint's band of its bin moves towards the
   range [vlo, vhi] of R - off over the visit by a = B * dt / envelope_tau_s of
   the gap (at most 1), both bounds and both ways, first order like eq. 14:
   once per visit, so a bin visited for one sample follows a drift as closely
   as one visited for B, and a long wait does not speed it up. Then the test,
   when ``supervision_scale`` s > 0: the band of bin b united with its
   neighbours' in the segment, widened by margin_i = envelope_margin *
   coll_bias0_i * s; ``envelope_collision[i]`` = R - off_i outside it (not on
   an input fault; bins with no unflagged learned sample do not test). The
   sensor's ``collision[i]`` is the OR with the paper's flag.

:func:`envelope_learn`:

f. The visit (mode ARMED): R - off of every joint without an input fault
   enters the visit's range [vlo, vhi]; a sample flagged on any joint
   (``collision_any``: either test, or an input fault) spoils the visit, and
   so does one with s != 1 or an input fault, which also *mutes* it. A frozen
   visit (its segment froze while on it) that has lasted 2 B samples, not
   muted, flagged or not, moves the offset once (the way eq. 7 tracks the
   steady model error): per joint, dev = mid(vlo, vhi) - mid(lo, hi) of the
   bin; off_i += dev when |dev| <= coll_bias0_i. A change of the residue
   shared by the whole program (a dress pack, a tool, a warm restart) thus
   costs at most the rest of the move it appears in and the first 2 B
   samples of the next dwell; a step larger than coll_bias0 is a collision,
   never absorbed.
g. Recording (modes LEARNING and STANDBY): every segment seen from the first
   move start on is recorded as an *occurrence*: per bin and joint, the range
   [rlo, rhi] of I_DM,f over the bin's samples (the program's clock face) and
   the band [lo, hi] of R. A sample flagged by the paper's test, an input
   fault or a sample with s != 1 is left out of its joint's band (a bin
   opened on one starts empty), a faulty one also out of the range of I_DM,f.
   When the ``envelope_bins`` bins (or as many occurrences) are used up, the
   recording stops where it is (its last occurrence partial: left out of the
   fold) and only the move starts are counted (``n_late``).

h. The fold (step c), over the K complete occurrences: the program's period
   is the smallest number of segments M for which a run of occurrences s ..
   K - 1 with K - s >= 2 M repeats with period M: occurrence k matches k + M
   (their lengths within one bin, and over their common bins the ranges of
   I_DM,f overlap within envelope_match_tol: a shift of a sample within a bin,
   where I_DM is steep, changes the range but never separates it) for every k
   from s on, with s the smallest such start for that M. Occurrences before s
   (a first cycle from home, a prefix that never repeats) are left out;
   alternating program variants make one period of all their segments.
   Occurrences s + m + M, s + m + 2 M, ... are united into occurrence s + m
   (bins beyond its length into its last bin), in place, and become learned
   segment m; the live segment continues as (L - s) mod M, L the number of
   move starts since the recording began. The offsets start at 0.
"""

from __future__ import annotations

import dataclasses
import math
from array import array
from enum import IntEnum

__all__ = [
    "ACK_VISITS",
    "ARMED",
    "LEARNING",
    "OFF",
    "STANDBY",
    "WAITING",
    "EnvelopeMode",
    "EnvelopeState",
    "StandbyReason",
    "envelope_acknowledge",
    "envelope_episode_starts",
    "envelope_learn",
    "envelope_test",
]

#: Flagged visits of the latest flagged episode that an ``acknowledge`` can teach (the
#: first ones of a longer episode; 2.56 s of flagged bins with the default bin).
ACK_VISITS = 256


class EnvelopeMode(IntEnum):
    """Modes of the envelope (values shared with the C core)."""

    OFF = 0          # switched off (``cycle_envelope`` false)
    WAITING = 1      # no adaptation request yet
    LEARNING = 2     # recording the program, within the learning time
    ARMED = 3        # testing
    STANDBY = 4      # not testing: recording until the program repeats


class StandbyReason(IntEnum):
    """Why the envelope stands down (``EnvelopeState.why``; values shared with the C core)."""

    NONE = 0
    NOT_REPEATED = 1     # the recording holds no repetition of the program (yet)
    OFF_PROGRAM = 2      # I_DM,f left the learned range of its point of the program
    LONGER = 3           # a segment went on moving beyond its learned length
    SHORTER = 4          # a segment ended more than one bin before its learned length


OFF = EnvelopeMode.OFF
WAITING = EnvelopeMode.WAITING
LEARNING = EnvelopeMode.LEARNING
ARMED = EnvelopeMode.ARMED
STANDBY = EnvelopeMode.STANDBY


@dataclasses.dataclass(slots=True)
class EnvelopeState:
    """State of the cycle envelope of one sensor (all joints).

    Per bin (``envelope_bins`` of them) and joint, flat ``[bin * n + joint]``:
    ``rlo``, ``rhi`` (range of I_DM,f, A), ``lo``, ``hi`` (band of R - off, A).
    Per segment (at most one per bin): ``seg_first`` (its first bin), ``seg_nb``
    (its bins). Per bin: ``rep``, the visits in a row the envelope's test flagged.
    :meth:`empty` makes the state of a new sensor; ``copy.deepcopy``
    and the faster :meth:`copy` give independent copies.
    """

    n: int                            # joints
    mode: EnvelopeMode = OFF
    why: StandbyReason = StandbyReason.NONE   # reason of the latest stand-down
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
    learn_k: int = 0                  # samples since the learning (or re-learning) began
    n_occ: int = 0                    # occurrences recorded
    used: int = 0                     # bins in use
    overflow: bool = False            # the recording is full
    n_seg: int = 0                    # M, segments of the learned cycle
    cur: int = 0                      # learned segment of the live one
    n_late: int = 0                   # move starts since the recording filled
    v_bin: int = -1                   # bin of the visit in progress (-1: none)
    v_len: int = 0                    # its samples so far
    v_spoiled: bool = False           # a sample of that visit was flagged or muted
    v_muted: bool = False             # ... muted (supervision_scale != 1, input fault)
    v_frozen: bool = False            # its segment froze while on it
    w_muted: bool = False             # a sample of the still window was muted
    v_flagged: bool = False           # the envelope's test flagged a sample of that visit
    vlo: list = dataclasses.field(default_factory=list)  # range of R - off over that visit
    vhi: list = dataclasses.field(default_factory=list)
    off: list = dataclasses.field(default_factory=list)  # offset of R per joint, A
    wlo: list = dataclasses.field(default_factory=list)  # range of R - off over the window
    whi: list = dataclasses.field(default_factory=list)  # of still samples (step f)
    rlo: array = dataclasses.field(default_factory=lambda: array("d"))
    rhi: array = dataclasses.field(default_factory=lambda: array("d"))
    lo: array = dataclasses.field(default_factory=lambda: array("d"))
    hi: array = dataclasses.field(default_factory=lambda: array("d"))
    seg_first: array = dataclasses.field(default_factory=lambda: array("i"))
    seg_nb: array = dataclasses.field(default_factory=lambda: array("i"))
    rep: array = dataclasses.field(default_factory=lambda: array("i"))  # per bin
    ack_n: int = 0                    # flagged visits of the latest episode recorded
    ack_bin: array = dataclasses.field(default_factory=lambda: array("i"))  # their bins
    ack_lo: array = dataclasses.field(default_factory=lambda: array("d"))   # and ranges
    ack_hi: array = dataclasses.field(default_factory=lambda: array("d"))   # of R - off

    @classmethod
    def empty(cls, n_joints: int, capacity: int, enabled: bool) -> EnvelopeState:
        """The state of a new sensor: ``capacity`` bins (none when not ``enabled``)."""
        size = capacity * n_joints if enabled else 0
        cap = capacity if enabled else 0
        return cls(n=n_joints, mode=WAITING if enabled else OFF,
                   yp=[0.0] * n_joints, dp=[0.0] * n_joints,
                   vlo=[math.inf] * n_joints, vhi=[-math.inf] * n_joints,
                   off=[0.0] * n_joints,
                   wlo=[math.inf] * n_joints, whi=[-math.inf] * n_joints,
                   rlo=array("d", bytes(8 * size)), rhi=array("d", bytes(8 * size)),
                   lo=array("d", bytes(8 * size)), hi=array("d", bytes(8 * size)),
                   seg_first=array("i", bytes(4 * cap)), seg_nb=array("i", bytes(4 * cap)),
                   rep=array("i", bytes(4 * cap)),
                   ack_bin=array("i", bytes(4 * ACK_VISITS)),
                   ack_lo=array("d", bytes(8 * ACK_VISITS * n_joints)),
                   ack_hi=array("d", bytes(8 * ACK_VISITS * n_joints)))

    def copy(self) -> EnvelopeState:
        """An independent copy: every field, its lists and arrays copied."""
        return dataclasses.replace(self, **{
            name: getattr(self, name)[:] for name in _SEQUENCE_FIELDS})


#: Fields of ``EnvelopeState`` that hold a list or an array (copied by ``copy``).
_SEQUENCE_FIELDS = tuple(f.name for f in dataclasses.fields(EnvelopeState)
                         if f.default_factory is not dataclasses.MISSING)


def _restart(E: EnvelopeState, mode: EnvelopeMode, why: StandbyReason) -> None:
    """Drop the learned envelope and the recording; learn again from now."""
    E.mode = mode
    E.why = why
    E.learn_k = 0
    E.n_occ = 0
    E.used = 0
    E.overflow = False
    E.n_late = 0
    E.n_seg = 0
    E.v_bin = -1
    E.ack_n = 0
    for i in range(E.n):
        E.off[i] = 0.0


def _same_occurrence(E: EnvelopeState, a: int, b: int, tol) -> bool:
    """Complete occurrences a and b of the recording are the same segment of the
    program: lengths within one bin, ranges of I_DM,f overlapping within tol."""
    fa, fb = E.seg_first[a], E.seg_first[b]
    na, nb = E.seg_nb[a], E.seg_nb[b]
    if na - nb > 1 or nb - na > 1:
        return False
    n = E.n
    rlo, rhi = E.rlo, E.rhi
    for k in range(na if na < nb else nb):
        pa = (fa + k) * n
        pb = (fb + k) * n
        for i in range(n):
            if rlo[pb + i] > rhi[pa + i] + tol[i] or rlo[pa + i] > rhi[pb + i] + tol[i]:
                return False
    return True


def _fold(E: EnvelopeState, tol) -> bool:
    """Step h: find the period of the recording and unite its occurrences; True
    when found (mode ARMED)."""
    K = E.n_occ - 1 if E.overflow else E.n_occ     # complete occurrences
    period = 0
    first = 0
    for M in range(1, K // 2 + 1):
        k = K - M - 1
        while k >= 0 and _same_occurrence(E, k, k + M, tol):
            k -= 1
        if K - (k + 1) >= 2 * M:
            period = M
            first = k + 1
            break
    if period == 0:
        return False
    n = E.n
    rlo, rhi, lo, hi = E.rlo, E.rhi, E.lo, E.hi
    for m in range(first, first + period):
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
        E.seg_first[m] = E.seg_first[first + m]
        E.seg_nb[m] = E.seg_nb[first + m]
    E.n_seg = period
    E.used = E.seg_first[period - 1] + E.seg_nb[period - 1]
    # the live segment: move start number n_occ + n_late of the recording
    E.cur = (E.n_occ + E.n_late - first - 1) % period
    E.mode = ARMED
    E.why = StandbyReason.NONE
    E.v_bin = -1
    for i in range(n):
        E.off[i] = 0.0
    return True


def _open_bin(E: EnvelopeState, ym, res, col, fault) -> None:
    """Recording: a new bin for the occurrence being recorded (or overflow)."""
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
    E.rep[E.used] = 0
    E.used += 1
    E.seg_nb[E.n_occ - 1] += 1


def _record(E: EnvelopeState, ym, res, col, fault) -> None:
    """Recording: one more sample into the bin being recorded."""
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


def _on_program(E: EnvelopeState, ym, first: int, nb: int, b: int, tol, fault) -> bool:
    """I_DM,f of every joint (but faulty ones) in the learned range of bin b of the
    segment or of a neighbour, within tol."""
    rlo, rhi = E.rlo, E.rhi
    n = E.n
    k0 = first + (b - 1 if b > 0 else b)
    k1 = first + (b + 1 if b + 1 < nb else b)
    for i in range(n):
        if fault[i]:
            continue
        lw = rlo[k0 * n + i]
        h = rhi[k0 * n + i]
        for k in range(k0 + 1, k1 + 1):
            if rlo[k * n + i] < lw:
                lw = rlo[k * n + i]
            if rhi[k * n + i] > h:
                h = rhi[k * n + i]
        y = ym[i]
        if y < lw - tol[i] or y > h + tol[i]:
            return False
    return True


def envelope_test(E: EnvelopeState, p, ym, res, fault, init: bool,
                  scale: float = 1.0, paper_tests=None) -> list:
    """The first half of a sample: steps a to e of the module docstring.

    Parameters
    ----------
    E : EnvelopeState
    p : SensorParams
    ym, res, fault : lists, per joint
        I_DM,f (held on an input fault), R (eq. 1) and the input faults of this sample.
    init : bool
        The sensitivity FSM is in INIT (this is the sample of the Init service).
    scale : float
        ``supervision_scale`` of this sample (1 normal, above 1 less sensitive, 0 muted).
    paper_tests : list of bool, optional
        Per joint, the paper's test tested the joint on the previous sample (its state
        was not moving); while the program is still the envelope leaves such a joint to
        it (default: no joint).

    Returns
    -------
    (list of bool, list of bool)
        ``envelope_collision`` and ``envelope_tested`` per joint.
    """
    n = E.n
    ecol = [False] * n
    tested = [False] * n
    if E.mode == OFF:
        return ecol, tested
    tol = p.envelope_match_tol
    if paper_tests is None:
        paper_tests = ecol

    # a. Mode, and the learning clock.
    if init:
        _restart(E, LEARNING, StandbyReason.NONE)
    elif E.mode == LEARNING or E.mode == STANDBY:
        E.learn_k += 1

    # b. Program clock, from I_DM,f.
    active, froze = _program_clock(E, p, ym, fault)

    # c. Fold, at a move start once the learning time has passed.
    if (E.mode == LEARNING or E.mode == STANDBY) and E.move_start \
            and E.learn_k >= p.learning_samples:
        if not _fold(E, tol):
            if E.mode == LEARNING:
                E.why = StandbyReason.NOT_REPEATED
            E.mode = STANDBY
            if E.overflow:              # full: record again from this move start
                E.n_occ = 0
                E.used = 0
                E.overflow = False
                E.n_late = 0
    if E.mode != ARMED:
        return ecol, tested

    # d. Tracking: the live segment must follow the learned program.
    if E.move_start:
        E.cur = E.cur + 1 if E.cur + 1 < E.n_seg else 0
    nb = E.seg_nb[E.cur]
    first = E.seg_first[E.cur]
    b = E.t_bin if E.t_bin < nb else nb - 1
    why = StandbyReason.NONE
    if not E.move_start and active and E.t_bin >= nb:
        why = StandbyReason.LONGER
    elif froze and E.t_bin < nb - 2:
        why = StandbyReason.SHORTER
    elif not _on_program(E, ym, first, nb, b, tol, fault):
        why = StandbyReason.OFF_PROGRAM
    if why != StandbyReason.NONE:
        _restart(E, STANDBY, why)
        return ecol, tested

    # e. Visits: adaptation at the end of a bin's visit; then the test.
    k = first + b
    if E.move_start or k != E.v_bin:
        if E.v_bin >= 0 and not E.v_frozen:
            _end_visit(E, p, E.v_bin)
        E.v_bin = k
        E.v_len = 0
        E.v_spoiled = False
        E.v_muted = False
        E.v_frozen = False
        E.v_flagged = False
        for i in range(n):
            E.vlo[i] = math.inf
            E.vhi[i] = -math.inf
    if E.frozen:
        E.v_frozen = True
    E.v_len += 1
    if scale > 0.0:
        lo, hi, off = E.lo, E.hi, E.off
        k0 = first + (b - 1 if b > 0 else b)
        k1 = first + (b + 1 if b + 1 < nb else b)
        margin_k, bias0 = p.envelope_margin, p.coll_bias0
        still = E.quiet > 0
        for i in range(n):
            if fault[i]:
                continue
            r = res[i] - off[i]
            h = hi[k0 * n + i]
            lw = lo[k0 * n + i]
            for kk in range(k0 + 1, k1 + 1):
                if hi[kk * n + i] > h:
                    h = hi[kk * n + i]
                if lo[kk * n + i] < lw:
                    lw = lo[kk * n + i]
            if lw <= h:
                m = margin_k * bias0[i] * scale
                left = still and paper_tests[i]     # to the paper's test
                tested[i] = not left
                if r > h + m or r < lw - m:
                    # outside: the visit teaches nothing; flagged unless left to the
                    # paper's test (the program still, the joint not moving)
                    E.v_spoiled = True
                    if not left:
                        ecol[i] = True
                        E.v_flagged = True
    return ecol, tested


def envelope_learn(E: EnvelopeState, p, ym, res, col, fault, scale: float = 1.0) -> None:
    """The second half of a sample: steps f and g of the module docstring.

    ``col`` is the sensor's ``collision`` of this sample per joint (the paper's test
    OR the envelope's, asserted on an input fault); the other arguments are those
    of :func:`envelope_test` for the same sample.
    """
    if E.mode == LEARNING or E.mode == STANDBY:
        # g. Recording; a sample with scale != 1 teaches no band
        if scale != 1.0:
            col = [True] * E.n
        _record_sample(E, ym, res, col, fault)
    elif E.mode == ARMED:
        # f. The visit's range of R - off; spoiled by a flag, muted by a scale != 1.
        vlo, vhi, off = E.vlo, E.vhi, E.off
        faulty = False
        for i in range(E.n):
            if fault[i]:
                faulty = True
                continue
            r = res[i] - off[i]
            if r > vhi[i]:
                vhi[i] = r
            if r < vlo[i]:
                vlo[i] = r
        if any(col):
            E.v_spoiled = True      # the visit's range holds a flagged sample: never applied
        if scale != 1.0 or faulty:
            E.v_spoiled = True
            E.v_muted = True
        # the window of still samples: every 2 B of them the offset follows R (step f)
        wlo, whi = E.wlo, E.whi
        if E.quiet == 0:
            E.w_muted = False
            for i in range(E.n):
                wlo[i] = math.inf
                whi[i] = -math.inf
        else:
            for i in range(E.n):
                if not fault[i]:
                    r = res[i] - off[i]
                    if r > whi[i]:
                        whi[i] = r
                    if r < wlo[i]:
                        wlo[i] = r
            if scale != 1.0 or faulty:
                E.w_muted = True
            if E.quiet % (2 * p.envelope_bin_samples) == 0:
                if not E.w_muted:
                    _track_offset(E, p, E.v_bin)
                E.w_muted = False
                for i in range(E.n):
                    wlo[i] = math.inf
                    whi[i] = -math.inf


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
    """Step g: one sample into the recording."""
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


def _end_visit(E: EnvelopeState, p, k: int) -> None:
    """Step e: the end of a visit of bin k (not frozen). Flagged by the envelope's
    test: one more visit in a row; the ``recurrence_cycles``-th teaches the band the
    visit's range. Otherwise, unless spoiled, the slow adaptation and the count
    back to 0."""
    if E.v_flagged:
        if E.ack_n < ACK_VISITS:         # for an acknowledge of this episode
            base = E.ack_n * E.n
            for i in range(E.n):
                E.ack_lo[base + i] = E.vlo[i]
                E.ack_hi[base + i] = E.vhi[i]
            E.ack_bin[E.ack_n] = k
            E.ack_n += 1
        E.rep[k] += 1
        if E.rep[k] >= p.recurrence_cycles:
            _teach(E, k)
            E.rep[k] = 0
    elif not E.v_spoiled:
        E.rep[k] = 0
        _adapt(E, p, k)


def _teach(E: EnvelopeState, k: int) -> None:
    """The band of bin k takes in the range of R - off over the visit."""
    n = E.n
    lo, hi, vlo, vhi = E.lo, E.hi, E.vlo, E.vhi
    base = k * n
    for i in range(n):
        j = base + i
        if vlo[i] <= vhi[i]:
            if vhi[i] > hi[j]:
                hi[j] = vhi[i]
            if vlo[i] < lo[j]:
                lo[j] = vlo[i]


def envelope_episode_starts(E: EnvelopeState) -> None:
    """A flagged episode starts (a flag of either test after T_s without one): the
    visits recorded for an acknowledge are those of the episode before; drop them."""
    E.ack_n = 0


def envelope_acknowledge(E: EnvelopeState) -> None:
    """``acknowledge``: the latest flagged episode was no collision. Every bin the
    envelope flagged in it (recorded visits, and the visit in progress when flagged)
    takes in the range of R - off over that visit; nothing else changes."""
    if E.mode != ARMED:
        E.ack_n = 0
        return
    n = E.n
    lo, hi = E.lo, E.hi
    for m in range(E.ack_n):
        k = E.ack_bin[m]
        for i in range(n):
            a, b = E.ack_lo[m * n + i], E.ack_hi[m * n + i]
            j = k * n + i
            if a <= b:
                if b > hi[j]:
                    hi[j] = b
                if a < lo[j]:
                    lo[j] = a
        E.rep[k] = 0
    E.ack_n = 0
    if E.v_bin >= 0 and E.v_flagged:
        _teach(E, E.v_bin)
        E.rep[E.v_bin] = 0


def _adapt(E: EnvelopeState, p, k: int) -> None:
    """Step e: the band of bin k moves towards the range of R - off over its visit,
    both bounds, both ways."""
    a = p.envelope_bin_samples * p.dt / p.envelope_tau_s
    if a > 1.0:
        a = 1.0
    n = E.n
    lo, hi, vlo, vhi = E.lo, E.hi, E.vlo, E.vhi
    base = k * n
    for i in range(n):
        j = base + i
        if lo[j] <= hi[j] and vlo[i] <= vhi[i]:
            hi[j] += a * (vhi[i] - hi[j])
            lo[j] += a * (vlo[i] - lo[j])


def _track_offset(E: EnvelopeState, p, k: int) -> None:
    """Step f: the offset of every joint moves by the shift of the middle of its
    range over the window of still samples from the middle of the band of bin k, when
    the residue held still over the window (its spread at most the band's plus the
    margin: a change still rising through the filter is taken in a later window) and
    the offset it gives is at most coll_bias0 (a residue further from the learned one
    is a collision; a return towards it is always taken)."""
    n = E.n
    lo, hi, vlo, vhi, off = E.lo, E.hi, E.wlo, E.whi, E.off
    base = k * n
    for i in range(n):
        j = base + i
        if lo[j] <= hi[j] and vlo[i] <= vhi[i]:
            dev = 0.5 * (vlo[i] + vhi[i]) - 0.5 * (lo[j] + hi[j])
            flat = vhi[i] - vlo[i] <= hi[j] - lo[j] + p.envelope_margin * p.coll_bias0[i]
            if flat and abs(off[i] + dev) <= p.coll_bias0[i]:
                off[i] += dev
