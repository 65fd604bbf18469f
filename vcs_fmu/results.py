"""Scoring detections against ground truth, and the ``result.json`` of a run.

Used by ``vcs replay`` (ground truth from a label column), ``vcs simulate``
(ground truth from Drake's contact results) and ``vcs evaluate``.

Rules
-----
- A *detection episode* is a run of samples with ``collision_any`` true.
- A real collision (an *event*, from its onset to its end) is detected by the
  first episode that starts in [onset, end + ``window_s``]; its detection
  delay is the start of that episode minus the onset.
- ``axes_detected`` are the joints (1-based) flagged at any sample from the
  onset to ``axes_window_s`` after the detection (and not after the end of
  the event window): the axes "able to detect the collision" of the paper's
  Tables 2 and 4.
- An episode that starts outside every event window is a false alarm; its
  ``axes`` are the joints flagged on its first sample.
- ``result.json`` gives times to the microsecond and forces to 0.1 N
  (:func:`write_result`); the run's parameters are written exactly.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path, PurePath
from typing import Any

import numpy as np

from vcs_fmu.sensor_state import MOVING

__all__ = [
    "CannotSeeLog",
    "CoverageLog",
    "cannot_see_line",
    "coverage_lines",
    "episodes",
    "events_from_labels",
    "json_default",
    "json_safe",
    "score_detections",
    "score_flagged",
    "summary_lines",
    "write_result",
]


def episodes(collision_any: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) sample index of each run of true values."""
    c = np.asarray(collision_any, dtype=bool).astype(np.int8)
    if c.size == 0:
        return []
    edges = np.diff(np.concatenate(([0], c, [0])))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def events_from_labels(time: np.ndarray, label: np.ndarray, obstacle: str = "label"):
    """Ground-truth events from a 0/1 label per sample (runs of 1)."""
    return [{"onset_time": float(time[a]), "end_time": float(time[b]), "obstacle": obstacle,
             "peak_contact_force": None} for a, b in episodes(np.asarray(label) > 0.5)]


def score_detections(time, collision, events, window_s: float = 0.5,
                     axes_window_s: float = 0.2):
    """Match detections to ground-truth events.

    Parameters
    ----------
    time : (T,) s.
    collision : (T, n) bool, per-joint collision flags of the sensor.
    events : list of dict
        Each with ``onset_time`` and optionally ``end_time`` (s),
        ``obstacle`` and ``peak_contact_force`` (N).
    window_s : float
        How long after the end of an event a detection still counts, s.
    axes_window_s : float
        How long after the detection flagged joints count as detecting axes, s.

    Returns
    -------
    collisions : list of dict
        One per event: ``onset_time``, ``obstacle``, ``detected``,
        ``detection_time``, ``detection_delay``, ``axes_detected``,
        ``peak_contact_force``.
    false_alarms : list of dict
        Each ``time`` and ``axes`` (1-based).
    """
    time = np.asarray(time, dtype=float)
    collision = np.asarray(collision, dtype=bool)
    if collision.ndim == 1:
        collision = collision[:, None]
    index = np.flatnonzero(collision.any(axis=1))
    return score_flagged(index, time[index], collision[index], events, window_s, axes_window_s)


def score_flagged(index, time, mask, events, window_s: float = 0.5,
                  axes_window_s: float = 0.2):
    """:func:`score_detections` from the flagged samples only.

    The samples without any flag change nothing in the scoring, so a
    streaming replay keeps only these: ``index`` (m,) their sample numbers
    (increasing; consecutive numbers make one episode), ``time`` (m,) their
    times in s, ``mask`` (m, n) their per-joint flags. Same results as
    :func:`score_detections` on the whole arrays.
    """
    index = np.asarray(index, dtype=np.int64)
    time = np.asarray(time, dtype=float)
    mask = np.asarray(mask, dtype=bool)
    if index.size:
        brk = np.flatnonzero(np.diff(index) != 1)
        starts = np.concatenate(([0], brk + 1)).tolist()
    else:
        starts = []
    used = set()
    collisions = []
    windows = []
    for ev in events:
        onset = float(ev["onset_time"])
        end = ev.get("end_time")
        end = onset if end is None else max(float(end), onset)
        w_end = end + window_s
        windows.append((onset, w_end))
        hit = None
        for idx, a in enumerate(starts):
            if onset <= time[a] <= w_end:
                hit = idx
                break
        rec: dict[str, Any] = {
            "onset_time": onset,
            "obstacle": ev.get("obstacle"),
            "detected": hit is not None,
            "detection_time": None,
            "detection_delay": None,
            "axes_detected": [],
            "peak_contact_force": ev.get("peak_contact_force"),
        }
        if hit is not None:
            used.add(hit)
            t_det = float(time[starts[hit]])
            rec["detection_time"] = t_det
            rec["detection_delay"] = t_det - onset
            sl = (time >= onset) & (time <= min(t_det + axes_window_s, w_end))
            rec["axes_detected"] = [int(j) + 1 for j in np.flatnonzero(mask[sl].any(axis=0))]
        collisions.append(rec)
    false_alarms = []
    for idx, a in enumerate(starts):
        if idx in used:
            continue
        t = float(time[a])
        if any(lo <= t <= hi for lo, hi in windows):
            continue   # a later episode of an already detected collision
        false_alarms.append({"time": t, "axes": [int(j) + 1 for j in np.flatnonzero(mask[a])]})
    return collisions, false_alarms


def set_reason(params, request_time: float | None, set_time: float | None) -> dict[str, Any]:
    """When the Set service applied and why, from the request and Set times.

    For runs whose sensor state is not at hand (a Drake diagram logs only the
    signals): the learning time ends ``params.learning_duration_s`` after the
    Init sample (the sample after the request); any wait beyond it was the
    reliability test (no Coll_Ident grew by more than
    ``params.learning_growth_tol`` for ``params.learning_stable_s``), unless
    Set came at the upper bound ``params.learning_max_s``.
    Returns ``learning_end_time``, ``set_by`` ("stable estimate" or
    "learning_max_s") and ``set_reason`` (None without a request).
    A Set within 10 samples of the end of the learning time counts as at once:
    signals logged in a Drake diagram lag the sensor's own clock by a sample or
    two.
    """
    if request_time is None:
        return {"learning_end_time": None, "set_by": None, "set_reason": None}
    dt = params.dt
    end = request_time + dt + params.learning_samples * dt
    limit = request_time + dt + params.learning_max_samples * dt
    window = params.learning_stable_samples * dt
    tol = 100 * params.learning_growth_tol
    set_by = None
    if set_time is None:
        reason = (f"not applied: learning time {params.learning_duration_s:g} s, then no "
                  f"Coll_Ident growth over {tol:g} % for {window:g} s, not both reached")
    elif set_time >= limit - 10 * dt and limit > end + 10 * dt:
        set_by = "learning_max_s"
        reason = (f"learning time {params.learning_duration_s:g} s passed at {end:.3f} s; "
                  f"Coll_Ident still grew by more than {tol:g} % within {window:g} s: "
                  f"learning ended at its upper bound learning_max_s, "
                  f"{params.learning_max_samples * dt:g} s")
    else:
        set_by = "stable estimate"
        waited = set_time - end
        reason = (f"learning time {params.learning_duration_s:g} s passed at {end:.3f} s; "
                  f"Set when no Coll_Ident had grown by more than {tol:g} % for "
                  f"{window:g} s" + (f": waited {waited:.3f} s for a reliable estimate"
                                     if waited > 10 * dt else ": at once"))
    return {"learning_end_time": end, "set_by": set_by, "set_reason": reason}


class EnvelopeLog:
    """What the cycle envelope did over a run, block by block, for ``result.json``.

    :meth:`add` takes each block's ``time`` (T,), ``envelope_standby`` (T,) and
    ``envelope_collision`` (T, n); :meth:`record` gives the ``envelope`` record:
    ``stood_down`` (each ``time`` and ``reason``), ``rearmed_times`` (the ends of
    those stand-downs), ``standby_s``, ``flagged_samples`` and ``first_flag_time``;
    None when the envelope is off. A stand-down before the envelope was ever
    armed means the program had not repeated by the end of the learning time;
    after, that the model currents left the learned program (a changed program,
    a speed override): the envelope then re-learns and re-arms on its own.
    """

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.prev = False
        self.ever_armed = False
        self.down: list[dict] = []
        self.up: list[float] = []
        self.standby_s = 0.0
        self.flagged = 0
        self.first_flag: float | None = None

    def add(self, time, standby, envelope_collision, armed=None) -> None:
        """One block; ``armed`` (T,), the ``envelope_armed`` output, tells a stand-down
        after arming from one before (without it, only a re-arm or a flag tells)."""
        if not self.enabled or len(time) == 0:
            return
        sb = np.asarray(standby, bool).reshape(-1)
        was_armed = None if armed is None else np.asarray(armed, bool).reshape(-1)
        dt = float(time[1] - time[0]) if len(time) > 1 else 0.0
        self.standby_s += float(sb.sum()) * dt
        flags = np.asarray(envelope_collision, bool)
        flags = flags.any(axis=1) if flags.ndim == 2 else flags
        if flags.any() and self.first_flag is None:
            self.first_flag = float(time[np.argmax(flags)])
        self.flagged += int(flags.sum())
        edges = np.flatnonzero(np.diff(np.concatenate(([self.prev], sb)).astype(np.int8)))
        for k in edges:
            if sb[k] and was_armed is not None and was_armed[:k].any():
                self.ever_armed = True
            if sb[k]:
                reason = ("the model currents left the learned program" if self.ever_armed
                          else "the program had not repeated by the end of the learning time")
                self.down.append({"time": float(time[k]), "reason": reason})
            else:
                self.up.append(float(time[k]))
                self.ever_armed = True
        if flags.any() or (was_armed is not None and was_armed.any()):
            self.ever_armed = True
        self.prev = bool(sb[-1])

    def record(self) -> dict[str, Any] | None:
        if not self.enabled:
            return None
        return {"stood_down": self.down, "rearmed_times": self.up,
                "standby_at_end": self.prev, "standby_s": self.standby_s,
                "flagged_samples": self.flagged, "first_flag_time": self.first_flag}


class CoverageLog:
    """Which test covered each joint's samples over a run, block by block, for
    ``result.json``'s ``coverage``.

    A sample of joint i is tested by the paper's test when its motion FSM is not in
    the moving state (eq. 3), its input is not faulty and it is past the start-up
    hold (``startup_hold_s``: the sensor only watches); by the cycle envelope when
    its output ``envelope_tested`` is set. :meth:`add` takes each block's ``time``
    (T,), ``joint_state``, ``input_fault`` and ``envelope_tested`` (T, n) and
    ``envelope_armed`` (T,); :meth:`record` gives per joint the fractions of the
    samples tested by the paper's test, by the envelope, by either and by neither,
    and the time the envelope was armed. (A sample at a ``supervision_scale`` of 0,
    an intended contact, counts as tested.)
    """

    def __init__(self, n_joints: int, hold_s: float = 0.0) -> None:
        self.n = n_joints
        self.hold_s = hold_s
        self.samples = 0
        self.paper = np.zeros(n_joints, dtype=np.int64)
        self.envelope = np.zeros(n_joints, dtype=np.int64)
        self.either = np.zeros(n_joints, dtype=np.int64)
        self.armed = 0
        self.dt = 0.0

    def add(self, time, joint_state, input_fault, envelope_tested, envelope_armed) -> None:
        time = np.asarray(time, dtype=float).reshape(-1)
        if time.size == 0:
            return
        if time.size > 1 and self.dt == 0.0:
            self.dt = float(time[1] - time[0])
        watched = (time >= self.hold_s - 1e-9)[:, None]
        paper = (np.asarray(joint_state).reshape(time.size, -1) != MOVING) \
            & ~np.asarray(input_fault, bool).reshape(time.size, -1) & watched
        env = np.asarray(envelope_tested, bool).reshape(time.size, -1)
        self.samples += time.size
        self.paper += paper.sum(axis=0)
        self.envelope += env.sum(axis=0)
        self.either += (paper | env).sum(axis=0)
        self.armed += int(np.asarray(envelope_armed, bool).sum())

    def record(self) -> dict[str, Any] | None:
        if self.samples == 0:
            return None
        f = 1.0 / self.samples
        joints = [{"joint": i + 1, "paper": float(self.paper[i] * f),
                   "envelope": float(self.envelope[i] * f),
                   "either": float(self.either[i] * f),
                   "neither": float(1.0 - self.either[i] * f)} for i in range(self.n)]
        return {"joints": joints, "envelope_armed_s": self.armed * self.dt,
                "samples": self.samples}


def coverage_lines(result: dict[str, Any]) -> list[str]:
    """Summary lines of a ``result.json`` dict's ``coverage`` (none without one)."""
    cov = result.get("coverage")
    if not cov:
        return []
    js = cov["joints"]

    def pct(key):
        return " ".join(f"{100 * j[key]:.0f}" for j in js)

    return [f"  coverage per joint, % of samples: paper's test {pct('paper')}; "
            f"envelope {pct('envelope')}; neither {pct('neither')}",
            f"    (the envelope armed {cov['envelope_armed_s']:.1f} s)"]


#: Sections of a result written exactly (the parameters of the run).
_EXACT_KEYS = frozenset({"sensor_params", "params", "dt", "wall_s"})
#: Rounding of result.json: times to the microsecond, forces to 0.1 N.
TIME_DECIMALS = 6
FORCE_DECIMALS = 1


def _rounding(key: str, inherited: int | None) -> int | None:
    """Decimals for the floats under ``key`` (None: exact)."""
    if key in _EXACT_KEYS:
        return None
    if "force" in key:
        return FORCE_DECIMALS
    if key in ("time", "duration") or key.endswith(("_time", "_delay", "_time_s", "_delay_s",
                                                     "duration_s")):
        return TIME_DECIMALS
    return inherited


def json_safe(obj, decimals: int | None = None):
    """JSON-safe: numpy scalars to Python, NaN/Inf to None, times and forces rounded.

    A float is rounded by the nearest enclosing key that names a time
    (``time``, ``duration``, ``*_time``, ``*_delay``: to the microsecond)
    or a force (``*force*``: to 0.1 N); the parameters of the run
    (``sensor_params``, ``dt``) are written exactly. ``decimals`` rounds the
    floats outside such keys (None: exact). Anything else JSON cannot write
    goes to :func:`json_default` when dumped.
    """
    if isinstance(obj, dict):
        return {k: json_safe(v, _rounding(str(k), decimals)) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v, decimals) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist(), decimals)
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        if not math.isfinite(obj):
            return None
        if decimals is not None:
            return round(obj, decimals)
    return obj


def json_default(obj, unknown: Callable[[Any], Any] | None = None):
    """The ``default`` of ``json.dumps``: what JSON cannot write, as what it can.

    numpy arrays to lists, numpy scalars to Python numbers, paths to strings,
    sets to lists; anything else to ``unknown(obj)`` (e.g. ``str``), or a
    ``TypeError`` without ``unknown``. Floats are left as they are (``json``
    writes NaN as ``NaN``; :func:`json_safe` makes them None). For a ``default``
    with an ``unknown``: ``functools.partial(json_default, unknown=str)``.
    """
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, PurePath):
        return str(obj)
    if isinstance(obj, (set, frozenset)):
        return list(obj)
    if unknown is not None:
        return unknown(obj)
    raise TypeError(f"Object of type {type(obj).__name__} is not JSON serializable")


def write_result(path: str | Path, result: dict[str, Any]) -> Path:
    """Write ``result.json`` (pretty, JSON-safe) and return its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(json_safe(result), indent=2, default=json_default) + "\n")
    return path


def envelope_lines(result: dict[str, Any]) -> list[str]:
    """Summary lines of the cycle envelope of a ``result.json`` dict (none when off)."""
    env = result.get("envelope")
    if env is None:
        return []
    downs = env.get("stood_down") or []
    state = "standing down at the end" if env.get("standby_at_end") else "armed at the end"
    lines = [f"  cycle envelope: {state}; {len(downs)} stand-down(s), "
             f"{env.get('flagged_samples', 0)} flagged sample(s)"]
    ups = list(env.get("rearmed_times") or [])
    for k, d in enumerate(downs[:5]):
        again = f", re-armed at {ups[k]:.3f} s" if k < len(ups) else ""
        lines.append(f"    stood down at {d['time']:.3f} s ({d['reason']}){again}")
    return lines


class CannotSeeLog:
    """The first time each joint's ``cannot_see`` output rose, over blocks of a run."""

    def __init__(self) -> None:
        self.first: dict[int, float] = {}

    def add(self, time, cannot_see) -> None:
        """One block: ``time`` (T,), ``cannot_see`` (T, n)."""
        flags = np.asarray(cannot_see, dtype=bool)
        if flags.size == 0 or not flags.any():
            return
        for j in np.flatnonzero(flags.any(axis=0)):
            if int(j) + 1 not in self.first:
                self.first[int(j) + 1] = float(time[int(np.argmax(flags[:, j]))])

    def record(self) -> dict[str, Any]:
        """``cannot_see`` of result.json: ``joints`` (1-based) and ``first_time`` per joint."""
        joints = sorted(self.first)
        return {"joints": joints, "first_time": [self.first[j] for j in joints]}


def cannot_see_line(result: dict[str, Any]) -> str | None:
    """The one-line warning of a result whose sensor said it cannot see (None: it did not)."""
    rec = result.get("cannot_see") or {}
    if not rec.get("joints"):
        return None
    where = ", ".join(f"joint {j} from {t:.3f} s" for j, t in zip(rec["joints"],
                                                                   rec["first_time"],
                                                                   strict=True))
    return (f"warning: the sensor cannot see (cannot_see) on {where}: measured and model "
            f"currents of another scale (a unit, N m for A? a gear ratio on one side?), or a "
            f"learned sensitivity large against the currents")


def summary_lines(result: dict[str, Any], action: str | None = None) -> list[str]:
    """A short human summary of a ``result.json`` dict.

    ``action`` says what happened in the first line: "simulated" (``vcs simulate``,
    the sensor in the loop of the testbed) or "replayed" (recorded currents through
    the sensor); by default "simulated" for a result with a ``testbed`` record,
    else "replayed".
    """
    if action is None:
        action = "simulated" if "testbed" in result else "replayed"
    how = {"simulated": "simulated on the testbed with the {} sensor in the loop",
           "replayed": "of recorded currents replayed through the {} sensor"}
    what = how.get(action, action + " with the {} sensor").format(result.get("sensor"))
    lines = [f"{result.get('scenario')}: {result.get('duration', 0):.2f} s {what}"]
    cols = result.get("collisions") or []
    for c in cols:
        if c["detected"]:
            force = c.get("peak_contact_force")
            f = f", peak force {force:.0f} N" if force is not None else ""
            lines.append(f"  collision with {c['obstacle']} at {c['onset_time']:.3f} s: DETECTED "
                         f"after {1e3 * c['detection_delay']:.0f} ms by axes "
                         f"{c['axes_detected']}{f}")
        else:
            lines.append(f"  collision with {c['obstacle']} at {c['onset_time']:.3f} s: MISSED")
    fa = result.get("false_alarms") or []
    lines.append(f"  false alarms: {len(fa)}"
                 + (f" (first at {fa[0]['time']:.3f} s, axes {fa[0]['axes']})" if fa else ""))
    lines += envelope_lines(result)
    lines += coverage_lines(result)
    ad = result.get("adaptation") or {}
    if ad.get("requested"):
        st = ad.get("set_time")
        lines.append("  adaptation: " + (f"learned sensitivity applied at {st:.3f} s"
                                         if st is not None else "requested, not yet applied"))
        if ad.get("set_reason"):
            lines.append(f"    ({ad['set_reason']})")
    warning = cannot_see_line(result)
    if warning:
        lines.insert(1, "  " + warning)
    return lines
