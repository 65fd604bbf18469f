"""Per-joint plots of the sensor signals, one PNG per joint, after Figure 11 of the paper.

Each figure shows |R| (the residue), the threshold applied in the collision
test S_coll = alpha S, the identified threshold S_Ident, the collision flags
as marks, the joint's motion-FSM state as background bands, and event
markers. One module for both commands:

- ``vcs simulate`` (:func:`plot_joints`, :func:`joint_figure`): a whole-run
  panel on top and one zoom panel per collision of the ground truth (at full
  resolution, from a little before the onset to a little after the
  detection). The whole-run panel is decimated to at most ``max_points`` per
  line by keeping the minimum and the maximum of each bucket of samples
  (:func:`minmax_decimate`), so a 1 ms peak of a 40 s run survives; it ends a
  little after the last event (:func:`shown_until`: contacts, detections,
  false alarms, the Set instant, the stop), not at the end of the run, and
  says so in its title when it cuts; events are vertical lines of one style
  per kind, named in the legend, which sits outside the data, right of the
  panel, so no label can cover another.
- ``vcs replay`` (:func:`plot_replay_joints`), whose log may be longer than
  memory: :class:`ReplayPlotData` keeps, block after block, the minimum and
  maximum of a fixed number of buckets and the windows around the first
  detections; the whole run is drawn as min/max envelopes, the windows as
  zoom panels.

Figures are :class:`matplotlib.figure.Figure` objects with their own Agg
canvas (:func:`new_figure`): no pyplot state, and the backend a user chose
for matplotlib is left alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

__all__ = [
    "MARKER_STYLES",
    "STATE_COLOURS",
    "Marker",
    "ReplayPlotData",
    "collision_windows",
    "draw_markers",
    "event_markers",
    "joint_figure",
    "marker_handles",
    "minmax_decimate",
    "new_figure",
    "panels_figure",
    "plot_joint",
    "plot_joints",
    "plot_replay_joints",
    "shown_until",
    "subplots",
    "whole_run_title",
    "zoom_title",
]

#: Background colour per joint state (steady white, as in the paper's Figure 2).
STATE_COLOURS = {
    0: ("steady", "#ffffff"),
    1: ("moving", "#dbe9f6"),
    2: ("reversing", "#fde0c5"),
    3: ("reversing_dm", "#fff3b0"),
    4: ("impulse", "#f6c6c6"),
}

#: Line colour and style per kind of event marker (named in the legend).
MARKER_STYLES = {
    "contact onset": ("navy", "-"),
    "detected": ("m", "--"),
    "false alarm": ("tab:orange", ":"),
    "Set (learned sensitivity applied)": ("tab:green", "-."),
    "arm stopped": ("0.35", ":"),
}
#: ``vcs simulate``: zoom window around a collision: from this long before the onset ...
ZOOM_BEFORE_S = 0.25
#: ... to this long after the later of onset and detection, in s.
ZOOM_AFTER_S = 0.5
#: The whole-run panel ends this long after the last event, in s.
AFTER_LAST_EVENT_S = 1.0
#: Zoom panels drawn at most (the first collisions of the run).
MAX_ZOOMS = 4


#: ``vcs replay``: zoom panels per plot: the first detections (and labelled onsets) ...
REPLAY_MAX_ZOOMS = 8
#: ... each from this long before to this long after its centre, in s.
REPLAY_ZOOM_BEFORE_S = 0.3
REPLAY_ZOOM_AFTER_S = 0.5
#: ``vcs replay``: buckets (min and max each) of the whole-run panel.
PLOT_BUCKETS = 2000


def new_figure(**kwargs) -> Figure:
    """A :class:`~matplotlib.figure.Figure` (``kwargs`` as for it) on its own Agg canvas:
    drawn and saved without pyplot and without choosing matplotlib's backend."""
    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def subplots(*grid, figsize=None, layout=None, **kwargs):
    """``(figure, axes)``: :func:`new_figure` with a grid of panels
    (:meth:`~matplotlib.figure.Figure.subplots` of ``grid`` and ``kwargs``)."""
    fig = new_figure(figsize=figsize, layout=layout)
    return fig, fig.subplots(*grid, **kwargs)


def _states(ax, time: np.ndarray, states: np.ndarray, t0: float = -np.inf,
            t1: float = np.inf) -> None:
    """Background bands of the non-steady joint states (within [t0, t1])."""
    time = np.asarray(time)
    states = np.asarray(states)
    if time.size == 0:
        return
    dt = float(time[1] - time[0]) if time.size > 1 else 1.0
    change = np.flatnonzero(np.diff(states)) + 1
    starts = np.concatenate(([0], change))
    stops = np.concatenate((change, [states.size]))
    for a, b in zip(starts, stops, strict=True):
        s = int(states[a])
        if s == 0 or time[b - 1] + dt < t0 or time[a] > t1:
            continue
        ax.axvspan(time[a], time[b - 1] + dt, color=STATE_COLOURS[s][1], lw=0, zorder=0)


#: Colour of the band along the bottom edge of a joint panel where neither test ran.
BLIND_COLOUR = "0.25"


def _blind(ax, time: np.ndarray, blind: np.ndarray, t0: float = -np.inf,
           t1: float = np.inf) -> None:
    """A band along the bottom edge of ``ax`` over the samples where neither the paper's
    test nor the cycle envelope tested the joint (within [t0, t1])."""
    time = np.asarray(time)
    blind = np.asarray(blind, dtype=bool)
    if time.size == 0 or not blind.any():
        return
    dt = float(time[1] - time[0]) if time.size > 1 else 1.0
    edges = np.diff(np.concatenate(([0], blind.astype(np.int8), [0])))
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        if time[b - 1] + dt < t0 or time[a] > t1:
            continue
        ax.axvspan(time[a], time[b - 1] + dt, ymin=0.0, ymax=0.04, color=BLIND_COLOUR, lw=0,
                   zorder=1)


def blind_samples(signals: dict, joint: int, hold_s: float = 0.0) -> np.ndarray | None:
    """Samples of ``joint`` (0-based) that neither test tested: the paper's test is off in
    the moving state (eq. 3), on an input fault and in the start-up hold, the envelope
    when ``envelope_tested`` is 0. None when the signals lack the envelope's output."""
    if "envelope_tested" not in signals or "joint_state" not in signals:
        return None
    time = np.asarray(signals["time"])
    state = np.rint(np.asarray(signals["joint_state"])[:, joint])
    fault = np.asarray(signals.get("input_fault", np.zeros_like(signals["joint_state"])))
    paper = (state != 1) & (fault[:, joint] < 0.5) & (time >= hold_s - 1e-9)
    return ~paper & ~(np.asarray(signals["envelope_tested"])[:, joint] > 0.5)


def _state_handles(prefix: str = "") -> list:
    return [Patch(color=c, label=f"{prefix}{name}", ec="0.7") for name, c in STATE_COLOURS.values()]


def plot_joint(ax, time, residue, threshold, threshold_ident, collision, joint_state,
               markers=()) -> None:
    """Draw one joint's panel on ``ax`` at full resolution (a zoom of ``vcs replay``)."""
    time = np.asarray(time)
    _states(ax, time, joint_state)
    ax.plot(time, np.abs(residue), color="tab:red", lw=0.8, label="|R|")
    ax.plot(time, threshold, color="k", lw=1.0, label=r"$\alpha S$ (applied)")
    if threshold_ident is not None:
        ax.plot(time, threshold_ident, color="tab:green", lw=0.8, ls="--",
                label=r"$S_{Ident}$ (identified)")
    col = np.asarray(collision, dtype=bool)
    if col.any():
        ax.plot(time[col], np.abs(np.asarray(residue))[col], "x", color="m", ms=4,
                label="collision")
    for t, label, colour in markers:
        ax.axvline(t, color=colour, lw=1.0, ls=":")
        ax.text(t, 1.0, label, transform=ax.get_xaxis_transform(), fontsize=7,
                color=colour, ha="left", va="top", rotation=90)
    ax.set_ylabel("current (A)")
    ax.grid(True, lw=0.3)



@dataclass(frozen=True)
class Marker:
    """An event to mark: time (s) and kind (a key of :data:`MARKER_STYLES`)."""

    time: float
    kind: str


def event_markers(result: dict, signals: dict | None = None,
                  max_false_alarms: int = 20) -> list[Marker]:
    """The events of a run's ``result.json`` dict (and, with ``signals``, the time
    the arm stopped after a reaction: the path rate reached 0)."""
    out = []
    for c in result.get("collisions", []):
        out.append(Marker(c["onset_time"], "contact onset"))
        if c.get("detected"):
            out.append(Marker(c["detection_time"], "detected"))
    for fa in result.get("false_alarms", [])[:max_false_alarms]:
        out.append(Marker(fa["time"], "false alarm"))
    st = (result.get("adaptation") or {}).get("set_time")
    if st is not None:
        out.append(Marker(st, "Set (learned sensitivity applied)"))
    if signals is not None and "path_rate" in signals and len(signals["time"]):
        rate = np.asarray(signals["path_rate"])
        stopped = np.flatnonzero(np.abs(rate) < 1e-12)
        if stopped.size:
            out.append(Marker(float(signals["time"][stopped[0]]), "arm stopped"))
    return sorted(out, key=lambda m: m.time)


def shown_until(markers: list[Marker], duration_s: float) -> float:
    """End of the whole-run panel: a little after the last event, never past the run."""
    if not markers:
        return duration_s
    return min(duration_s, max(m.time for m in markers) + AFTER_LAST_EVENT_S)


def collision_windows(result: dict, duration_s: float) -> list[tuple[float, float]]:
    """The zoom window of each collision of ``result`` (s), in order of onset."""
    out = []
    for c in result.get("collisions", []):
        onset = c["onset_time"]
        last = max(onset, c["detection_time"] if c.get("detected") else onset)
        out.append((max(0.0, onset - ZOOM_BEFORE_S), min(duration_s, last + ZOOM_AFTER_S)))
    return out


def minmax_decimate(time: np.ndarray, values: np.ndarray,
                    max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``max_points`` points of a line that keep its extremes.

    The samples are cut into buckets of equal length; each bucket becomes two
    points at its first sample's time, its minimum and its maximum (in the
    order they occur), so every peak of the original is drawn at its height.

    Parameters
    ----------
    time : ndarray, shape (T,)
    values : ndarray, shape (T,) or (T, m)
        Columns are decimated independently (same buckets).
    max_points : int
        At least 2.

    Returns
    -------
    time, values
        The originals if ``T <= max_points``; else at most ``max_points`` + 1
        points (the last bucket may be shorter).
    """
    time = np.asarray(time)
    values = np.asarray(values)
    T = time.size
    if T <= max_points:
        return time, values
    size = -(-T // (max(2, max_points) // 2))        # samples per bucket
    k = -(-T // size)                               # buckets, the last one maybe shorter
    pad = k * size - T                              # ... filled with its last sample
    body = np.concatenate([values, np.repeat(values[-1:], pad, axis=0)])
    body = body.reshape((k, size) + values.shape[1:])
    lo_i, hi_i = body.argmin(axis=1), body.argmax(axis=1)
    lo = np.take_along_axis(body, lo_i[:, None], 1)[:, 0]
    hi = np.take_along_axis(body, hi_i[:, None], 1)[:, 0]
    first = np.where(lo_i <= hi_i, lo, hi)
    second = np.where(lo_i <= hi_i, hi, lo)
    out_v = np.stack([first, second], axis=1).reshape((2 * k,) + values.shape[1:])
    return np.repeat(time[::size], 2), out_v


def draw_markers(ax, markers: list[Marker], t0: float, t1: float) -> None:
    for m in markers:
        if t0 <= m.time <= t1:
            colour, style = MARKER_STYLES[m.kind]
            ax.axvline(m.time, color=colour, ls=style, lw=1.1, zorder=3)


def marker_handles(markers: list[Marker]) -> list:
    kinds = [k for k in MARKER_STYLES if any(m.kind == k for m in markers)]
    return [Line2D([], [], color=MARKER_STYLES[k][0], ls=MARKER_STYLES[k][1], lw=1.1, label=k)
            for k in kinds]


def panels_figure(n_zooms: int, top_rows: int = 1):
    """A figure with ``top_rows`` full-width panels and a row of ``n_zooms`` zoom panels.

    Fixed margins, the right fifth kept for the legends (outside the data):
    matplotlib's constrained layout would cost about as much as drawing."""
    rows = top_rows + (1 if n_zooms else 0)
    height = 3.3 * rows
    fig = new_figure(figsize=(12, height))
    grid = fig.add_gridspec(rows, max(1, n_zooms), left=0.065, right=0.80,
                            top=1.0 - 0.32 / height, bottom=0.5 / height, hspace=0.42,
                            wspace=0.28)
    tops = [fig.add_subplot(grid[r, :]) for r in range(top_rows)]
    zooms = [fig.add_subplot(grid[top_rows, j]) for j in range(n_zooms)]
    return fig, tops, zooms


def whole_run_title(title: str, shown: float, duration: float) -> str:
    if shown < duration - 1e-9:
        return (f"{title}: whole run, shown to {shown:.1f} s of {duration:.1f} s "
                f"(nothing happens after the last event)")
    return f"{title}: whole run ({duration:.1f} s)"


def _joint_panel(ax, time, res, thr, ident, col, state, t0, t1, markers,
                 max_points: int | None, blind=None) -> None:
    sel = (time >= t0) & (time <= t1)
    t = time[sel]
    _states(ax, t, state[sel], t0, t1)
    if blind is not None:
        _blind(ax, t, blind[sel], t0, t1)
    lines = np.column_stack([np.abs(res[sel]), thr[sel]]
                            + ([ident[sel]] if ident is not None else []))
    td, ld = (t, lines) if max_points is None else minmax_decimate(t, lines, max_points)
    ax.plot(td, ld[:, 0], color="tab:red", lw=0.8, label="|R|")
    ax.plot(td, ld[:, 1], color="k", lw=1.0, label=r"$\alpha S$ (applied)")
    if ident is not None:
        ax.plot(td, ld[:, 2], color="tab:green", lw=0.8, ls="--",
                label=r"$S_{Ident}$ (identified)")
    flagged = col[sel]
    if flagged.any():
        ax.plot(t[flagged], np.abs(res[sel])[flagged], "x", color="m", ms=4,
                label="collision flag")
    draw_markers(ax, markers, t0, t1)
    ax.set_xlim(t0, t1)
    ax.grid(True, lw=0.3)


def joint_figure(signals: dict, result: dict, title: str, duration_s: float, joint: int,
                 max_points: int = 4000):
    """The figure of axis ``joint`` (0-based): whole run plus a zoom per collision."""
    time = np.asarray(signals["time"])
    markers = event_markers(result, signals)
    shown = shown_until(markers, duration_s)
    windows = collision_windows(result, duration_s)[:MAX_ZOOMS]
    n_col = len(result.get("collisions", []))
    ident = signals.get("threshold_ident")
    states = _state_handles("state: ")
    i = joint
    args = (np.asarray(signals["residue"])[:, i], np.asarray(signals["threshold"])[:, i],
            None if ident is None else np.asarray(ident)[:, i],
            np.asarray(signals["collision"])[:, i] > 0.5,
            np.asarray(signals["joint_state"])[:, i])
    hold = (result.get("sensor_params") or {}).get("startup_hold_s", 0.0) or 0.0
    blind = blind_samples(signals, i, hold)
    if blind is not None:
        states = states + [Patch(color=BLIND_COLOUR, label="neither test (blind)")]
    fig, (top,), zooms = panels_figure(len(windows))
    _joint_panel(top, time, *args, 0.0, shown, markers, max_points, blind)
    top.set_title(whole_run_title(f"{title} axis {i + 1}", shown, duration_s), fontsize=10)
    top.set_ylabel("current (A)")
    handles, _ = top.get_legend_handles_labels()
    top.legend(handles=handles + marker_handles(markers) + states, fontsize=7,
               loc="upper left", bbox_to_anchor=(1.005, 1.0), borderaxespad=0.0)
    for j, (ax, (t0, t1)) in enumerate(zip(zooms, windows, strict=True)):
        _joint_panel(ax, time, *args, t0, t1, markers, None, blind)
        ax.set_title(zoom_title(result, j, n_col), fontsize=9)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("current (A)")
    if not zooms:
        top.set_xlabel("time (s)")
    return fig


def plot_joints(out: Path, signals: dict, result: dict, title: str, duration_s: float,
                max_points: int = 4000, joints=None) -> list[Path]:
    """``joint<i>.png`` per axis (:func:`joint_figure`) in ``out``, for the axes
    ``joints`` (0-based; default all); their paths."""
    paths = []
    n = np.asarray(signals["residue"]).shape[1]
    for i in (range(n) if joints is None else joints):
        fig = joint_figure(signals, result, title, duration_s, i, max_points)
        p = Path(out) / f"joint{i + 1}.png"
        fig.savefig(p, dpi=100)
        paths.append(p)
    return paths


def zoom_title(result: dict, j: int, n: int) -> str:
    c = result["collisions"][j]
    what = (f"detected after {1e3 * c['detection_delay']:.0f} ms" if c.get("detected")
            else "missed")
    more = f" (first {MAX_ZOOMS} of {n})" if n > MAX_ZOOMS and j == 0 else ""
    return f"zoom: collision {j + 1}{more} with {c['obstacle']} at {c['onset_time']:.3f} s, {what}"



# -- vcs replay -----------------------------------------------------------------------

_PLOT_KEYS = ("residue", "threshold", "threshold_ident")


class ReplayPlotData:
    """What ``vcs replay`` keeps for its plots, block after block: the min/max buckets of
    the whole run (``bucket`` samples each) and the windows around the detections.

    :meth:`add` takes each block's sensor trace and the sample numbers of the
    window centres in it; :meth:`finish` returns the ``whole`` and ``zooms`` of
    :func:`plot_replay_joints`.
    """

    def __init__(self, n: int, bucket: int, dt: float) -> None:
        self.n = n
        self.bucket = max(1, bucket)
        self.dt = dt
        self.t0: list[np.ndarray] = []
        self.lo: dict[str, list[np.ndarray]] = {k: [] for k in _PLOT_KEYS}
        self.hi: dict[str, list[np.ndarray]] = {k: [] for k in _PLOT_KEYS}
        self.col: list[np.ndarray] = []
        self.state: list[np.ndarray] = []
        self._tail: dict[str, np.ndarray] | None = None
        self.before = int(round(REPLAY_ZOOM_BEFORE_S / dt))
        self.after = int(round(REPLAY_ZOOM_AFTER_S / dt))
        self._hist: dict[str, np.ndarray] | None = None
        self._hist_k0 = 0
        self.zooms: list[dict] = []     # {"centre", "k0", "k1", "parts"}

    def _rows(self, time, trace) -> dict[str, np.ndarray]:
        d = {"time": time, "residue": np.abs(trace.residue), "threshold": trace.threshold,
             "threshold_ident": trace.threshold_ident, "collision": trace.collision,
             "joint_state": trace.joint_state}
        return d

    def add(self, k0: int, time, trace, centres) -> None:
        rows = self._rows(time, trace)
        self._add_buckets(rows)
        self._add_zooms(k0, rows, centres)

    def _add_buckets(self, rows) -> None:
        if self._tail is not None:
            rows = {k: np.concatenate((self._tail[k], v)) for k, v in rows.items()}
        T = rows["time"].shape[0]
        m = T // self.bucket
        cut = m * self.bucket
        self._tail = {k: v[cut:].copy() for k, v in rows.items()}   # rows may be views
        if m == 0:
            return
        b = self.bucket
        self.t0.append(rows["time"][:cut:b])
        for k in _PLOT_KEYS:
            v = rows[k][:cut].reshape(m, b, self.n)
            self.lo[k].append(v.min(axis=1))
            self.hi[k].append(v.max(axis=1))
        self.col.append(rows["collision"][:cut].reshape(m, b, self.n).any(axis=1))
        self.state.append(rows["joint_state"][:cut].reshape(m, b, self.n).max(axis=1))

    def _add_zooms(self, k0, rows, centres) -> None:
        for c in centres:
            if len(self.zooms) >= REPLAY_MAX_ZOOMS:
                break
            if self.zooms and c <= self.zooms[-1]["k1"] - self.after // 2:
                continue    # inside the last window
            self.zooms.append({"k0": max(0, c - self.before), "k1": c + self.after,
                               "parts": [], "next": max(0, c - self.before)})
        hist = self._hist
        if hist is not None:
            data = {k: np.concatenate((hist[k], v)) for k, v in rows.items()}
            g0 = self._hist_k0
        else:
            data, g0 = rows, k0
        g1 = g0 + data["time"].shape[0]
        for z in self.zooms:
            a, b = max(z["next"], g0), min(z["k1"], g1)
            if a < b:
                z["parts"].append({k: v[a - g0:b - g0].copy() for k, v in data.items()})
                z["next"] = b
        keep = min(self.before, g1 - g0)
        self._hist = {k: v[g1 - g0 - keep:].copy() for k, v in data.items()}
        self._hist_k0 = g1 - keep

    def finish(self):
        if self._tail is not None and self._tail["time"].shape[0]:
            b, self.bucket = self.bucket, self._tail["time"].shape[0]
            tail, self._tail = self._tail, None
            self._add_buckets(tail)
            self.bucket = b
        whole = {"time": np.concatenate(self.t0) if self.t0 else np.zeros(0),
                 "collision": np.concatenate(self.col) if self.col else None,
                 "joint_state": np.concatenate(self.state) if self.state else None}
        for k in _PLOT_KEYS:
            whole[k + "_lo"] = np.concatenate(self.lo[k]) if self.lo[k] else None
            whole[k + "_hi"] = np.concatenate(self.hi[k]) if self.hi[k] else None
        zooms = []
        for z in self.zooms:
            if z["parts"]:
                zooms.append({k: np.concatenate([p[k] for p in z["parts"]])
                              for k in z["parts"][0]})
        return whole, zooms


def _envelope(time, lo, hi):
    """A line through (t, lo), (t, hi) of each bucket: every peak of the bucket drawn."""
    t = np.repeat(np.asarray(time), 2)
    y = np.empty(t.size)
    y[0::2] = lo
    y[1::2] = hi
    return t, y


def plot_replay_joints(whole: dict, zooms: list[dict], out_dir: str | Path,
                       prefix: str = "joint", markers=(), title: str = "") -> list[Path]:
    """Write one PNG per joint of a streamed replay; return their paths.

    Parameters
    ----------
    whole : dict
        The whole run in buckets of consecutive samples: ``time`` (m,) the
        first time of each bucket; ``residue_lo`` / ``residue_hi`` (m, n) the
        least and largest |R| of the bucket, likewise ``threshold_*`` and
        ``threshold_ident_*``; ``collision`` (m, n) any flag in the bucket;
        ``joint_state`` (m, n) the largest state code in it. Drawn as
        envelopes, so a one-sample peak stays visible however long the log.
    zooms : list of dict
        Windows at full resolution (``time``, ``residue`` (|R|), ``threshold``,
        ``threshold_ident``, ``collision``, ``joint_state``), one panel each
        under the whole run (four per row).
    markers : sequence of (time_s, label, colour)
        Vertical lines (collision onsets, the Set instant).
    """
    out_dir = Path(out_dir)
    time = whole["time"]
    if time.size == 0:
        return []
    n = whole["residue_lo"].shape[1]
    ncol = min(4, max(1, len(zooms)))
    zrows = -(-len(zooms) // ncol) if zooms else 0
    legend_states = _state_handles()
    paths = []
    for i in range(n):
        fig = new_figure(figsize=(12, 3.6 + 2.6 * zrows), layout="constrained")
        grid = fig.add_gridspec(1 + zrows, ncol, height_ratios=[1.4] + [1] * zrows)
        ax = fig.add_subplot(grid[0, :])
        _states(ax, time, whole["joint_state"][:, i])
        ax.plot(*_envelope(time, whole["residue_lo"][:, i], whole["residue_hi"][:, i]),
                color="tab:red", lw=0.6, label="|R| (min/max per bucket)")
        ax.plot(*_envelope(time, whole["threshold_lo"][:, i], whole["threshold_hi"][:, i]),
                color="k", lw=0.8, label=r"$\alpha S$ (applied)")
        ax.plot(*_envelope(time, whole["threshold_ident_lo"][:, i],
                           whole["threshold_ident_hi"][:, i]),
                color="tab:green", lw=0.6, ls="--", label=r"$S_{Ident}$ (identified)")
        col = whole["collision"][:, i]
        if col.any():
            ax.plot(time[col], whole["residue_hi"][col, i], "x", color="m", ms=4,
                    label="collision")
        for t, _label, colour in markers:
            ax.axvline(t, color=colour, lw=1.0, ls=":")
        ax.set_ylabel("current (A)")
        ax.set_xlabel("time (s)")
        ax.grid(True, lw=0.3)
        ax.set_title(f"{title} axis {i + 1}".strip())
        handles, _ = ax.get_legend_handles_labels()
        ax.legend(handles=handles + legend_states, fontsize=7, ncol=1, loc="upper left",
                  bbox_to_anchor=(1.005, 1.0))
        for z, zd in enumerate(zooms):
            axz = fig.add_subplot(grid[1 + z // ncol, z % ncol])
            t0, t1 = float(zd["time"][0]), float(zd["time"][-1])
            plot_joint(axz, zd["time"], zd["residue"][:, i], zd["threshold"][:, i],
                       zd["threshold_ident"][:, i], zd["collision"][:, i],
                       zd["joint_state"][:, i], [m for m in markers if t0 <= m[0] <= t1])
            axz.set_title(f"zoom {t0:.3f} to {t1:.3f} s", fontsize=8)
            axz.tick_params(labelsize=7)
        p = out_dir / f"{prefix}{i + 1}.png"
        fig.savefig(p, dpi=100)
        paths.append(p)
    return paths
