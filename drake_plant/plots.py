"""The PNGs of ``vcs simulate``: the run at a glance and a zoom on every collision.

Each figure has a whole-run panel on top and, below it, one zoom panel per
collision (the ground truth's contacts, at full resolution, from a little
before the onset to a little after the detection). The whole-run panel:

- is decimated to at most ``max_points`` per line by keeping the minimum and
  the maximum of each bucket of samples (:func:`minmax_decimate`), so a
  1 ms peak of a 40 s run survives;
- ends a little after the last event (:func:`shown_until`: contacts,
  detections, false alarms, the Set instant, the stop), not at the end of
  the run, and says so in its title when it cuts;
- marks events with vertical lines of one style per kind, named in the
  legend, which sits outside the data, right of the panel: no text is drawn
  over the data, so no label can cover another.

``joint<i>.png``: |R| against the applied threshold (and S_Ident), collision
flags, the motion-FSM state as background bands (after Figure 11 of the
paper). ``contact_force.png``: contact force per obstacle and the
unfiltered residue I - I_DM per axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from vcs_fmu.plots import STATE_COLOURS  # noqa: E402

__all__ = ["MARKER_STYLES", "Marker", "collision_windows", "contact_force_figure", "event_markers",
           "joint_figure", "minmax_decimate", "plot_contact_force", "plot_joints", "shown_until"]

#: Line colour and style per kind of event marker (named in the legend).
MARKER_STYLES = {
    "contact onset": ("navy", "-"),
    "detected": ("m", "--"),
    "false alarm": ("tab:orange", ":"),
    "Set (learned sensitivity applied)": ("tab:green", "-."),
    "arm stopped": ("0.35", ":"),
}
#: Zoom window around a collision: from this long before the onset ...
ZOOM_BEFORE_S = 0.25
#: ... to this long after the later of onset and detection, in s.
ZOOM_AFTER_S = 0.5
#: The whole-run panel ends this long after the last event, in s.
AFTER_LAST_EVENT_S = 1.0
#: Zoom panels drawn at most (the first collisions of the run).
MAX_ZOOMS = 4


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


def _draw_markers(ax, markers: list[Marker], t0: float, t1: float) -> None:
    for m in markers:
        if t0 <= m.time <= t1:
            colour, style = MARKER_STYLES[m.kind]
            ax.axvline(m.time, color=colour, ls=style, lw=1.1, zorder=3)


def _marker_handles(markers: list[Marker]) -> list:
    kinds = [k for k in MARKER_STYLES if any(m.kind == k for m in markers)]
    return [Line2D([], [], color=MARKER_STYLES[k][0], ls=MARKER_STYLES[k][1], lw=1.1, label=k)
            for k in kinds]


def _figure(n_zooms: int, top_rows: int = 1):
    """A figure with ``top_rows`` full-width panels and a row of ``n_zooms`` zoom panels.

    Fixed margins, the right fifth kept for the legends (outside the data):
    matplotlib's constrained layout would cost about as much as drawing."""
    rows = top_rows + (1 if n_zooms else 0)
    height = 3.3 * rows
    fig = plt.figure(figsize=(12, height))
    grid = fig.add_gridspec(rows, max(1, n_zooms), left=0.065, right=0.80,
                            top=1.0 - 0.32 / height, bottom=0.5 / height, hspace=0.42,
                            wspace=0.28)
    tops = [fig.add_subplot(grid[r, :]) for r in range(top_rows)]
    zooms = [fig.add_subplot(grid[top_rows, j]) for j in range(n_zooms)]
    return fig, tops, zooms


def _whole_title(title: str, shown: float, duration: float) -> str:
    if shown < duration - 1e-9:
        return (f"{title}: whole run, shown to {shown:.1f} s of {duration:.1f} s "
                f"(nothing happens after the last event)")
    return f"{title}: whole run ({duration:.1f} s)"


def _states(ax, time: np.ndarray, states: np.ndarray, t0: float, t1: float) -> None:
    """Background bands of the non-steady joint states within [t0, t1]."""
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


def _joint_panel(ax, time, res, thr, ident, col, state, t0, t1, markers,
                 max_points: int | None) -> None:
    sel = (time >= t0) & (time <= t1)
    t = time[sel]
    _states(ax, t, state[sel], t0, t1)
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
    _draw_markers(ax, markers, t0, t1)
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
    states = [Patch(color=c, ec="0.7", label=f"state: {name}")
              for name, c in STATE_COLOURS.values()]
    i = joint
    args = (np.asarray(signals["residue"])[:, i], np.asarray(signals["threshold"])[:, i],
            None if ident is None else np.asarray(ident)[:, i],
            np.asarray(signals["collision"])[:, i] > 0.5,
            np.asarray(signals["joint_state"])[:, i])
    fig, (top,), zooms = _figure(len(windows))
    _joint_panel(top, time, *args, 0.0, shown, markers, max_points)
    top.set_title(_whole_title(f"{title} axis {i + 1}", shown, duration_s), fontsize=10)
    top.set_ylabel("current (A)")
    handles, _ = top.get_legend_handles_labels()
    top.legend(handles=handles + _marker_handles(markers) + states, fontsize=7,
               loc="upper left", bbox_to_anchor=(1.005, 1.0), borderaxespad=0.0)
    for j, (ax, (t0, t1)) in enumerate(zip(zooms, windows, strict=True)):
        _joint_panel(ax, time, *args, t0, t1, markers, None)
        ax.set_title(_zoom_title(result, j, n_col), fontsize=9)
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
        plt.close(fig)
        paths.append(p)
    return paths


def _zoom_title(result: dict, j: int, n: int) -> str:
    c = result["collisions"][j]
    what = (f"detected after {1e3 * c['detection_delay']:.0f} ms" if c.get("detected")
            else "missed")
    more = f" (first {MAX_ZOOMS} of {n})" if n > MAX_ZOOMS and j == 0 else ""
    return f"zoom: collision {j + 1}{more} with {c['obstacle']} at {c['onset_time']:.3f} s, {what}"


def contact_force_figure(signals: dict, result: dict, obstacle_names: list[str], title: str,
                         duration_s: float, max_points: int = 4000):
    """Contact force per obstacle and the unfiltered residue per axis: whole run plus a
    zoom on the force of each collision."""
    time = np.asarray(signals["time"])
    markers = event_markers(result, signals)
    shown = shown_until(markers, duration_s)
    windows = collision_windows(result, duration_s)[:MAX_ZOOMS]
    force = np.asarray(signals["contact_force"])
    resid = np.asarray(signals["measured_current"]) - np.asarray(signals["model_current"])
    fig, (top, mid), zooms = _figure(len(windows), top_rows=2)
    sel = time <= shown
    if obstacle_names:
        td, fd = minmax_decimate(time[sel], force[sel], max_points)
        for k, name in enumerate(obstacle_names):
            top.plot(td, fd[:, k], lw=1.0, label=f"contact force {name}")
    _draw_markers(top, markers, 0.0, shown)
    top.set_title(_whole_title(f"{title}: ground truth (Drake contact results)", shown,
                               duration_s), fontsize=10)
    top.set_ylabel("force (N)")
    handles, _ = top.get_legend_handles_labels()
    top.legend(handles=handles + _marker_handles(markers), fontsize=7, loc="upper left",
               bbox_to_anchor=(1.005, 1.0), borderaxespad=0.0)
    td, rd = minmax_decimate(time[sel], resid[sel], max_points)
    for k in range(resid.shape[1]):
        mid.plot(td, rd[:, k], lw=0.6, label=f"axis {k + 1}")
    _draw_markers(mid, markers, 0.0, shown)
    mid.set_ylabel("I - I_DM (A)")
    mid.set_title("unfiltered residue per axis", fontsize=9)
    mid.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0), borderaxespad=0.0)
    for ax in (top, mid):
        ax.set_xlim(0.0, shown)
        ax.grid(True, lw=0.3)
    for j, (ax, (t0, t1)) in enumerate(zip(zooms, windows, strict=True)):
        z = (time >= t0) & (time <= t1)
        for k, name in enumerate(obstacle_names):
            ax.plot(time[z], force[z, k], lw=1.0, label=name)
        _draw_markers(ax, markers, t0, t1)
        ax.set_xlim(t0, t1)
        ax.grid(True, lw=0.3)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("force (N)")
        ax.set_title(_zoom_title(result, j, len(result.get("collisions", []))), fontsize=9)
    if not zooms:
        mid.set_xlabel("time (s)")
    return fig


def plot_contact_force(out: Path, signals: dict, result: dict, obstacle_names: list[str],
                       title: str, duration_s: float, max_points: int = 4000) -> Path:
    """``contact_force.png`` (:func:`contact_force_figure`) in ``out``; its path."""
    fig = contact_force_figure(signals, result, obstacle_names, title, duration_s, max_points)
    p = Path(out) / "contact_force.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    return p
