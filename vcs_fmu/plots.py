"""Plots of the sensor signals, one PNG per joint, after Figure 11 of the paper.

Each figure shows |R| (the residue), the threshold applied in the collision
test S_coll = alpha S, the identified threshold S_Ident, the collision flags
as marks, the joint's motion-FSM state as background bands, and optional
vertical lines (collision onsets, the Set instant).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

__all__ = [
    "STATE_COLOURS",
    "plot_joint",
    "plot_sensor_joints",
]

#: Background colour per joint state (steady white, as in the paper's Figure 2).
STATE_COLOURS = {
    0: ("steady", "#ffffff"),
    1: ("moving", "#dbe9f6"),
    2: ("reversing", "#fde0c5"),
    3: ("reversing_dm", "#fff3b0"),
    4: ("impulse", "#f6c6c6"),
}


def _runs(values: np.ndarray):
    """(start, stop, value) of runs of equal values (stop exclusive)."""
    if values.size == 0:
        return []
    change = np.flatnonzero(np.diff(values)) + 1
    starts = np.concatenate(([0], change))
    stops = np.concatenate((change, [values.size]))
    return [(int(a), int(b), int(values[a])) for a, b in zip(starts, stops, strict=True)]


def plot_joint(ax, time, residue, threshold, threshold_ident, collision, joint_state,
               markers=()) -> None:
    """Draw one joint's panel on ``ax``."""
    time = np.asarray(time)
    dt = float(time[1] - time[0]) if time.size > 1 else 1.0
    for a, b, s in _runs(np.asarray(joint_state)):
        if s != 0:
            ax.axvspan(time[a], time[b - 1] + dt, color=STATE_COLOURS[s][1], lw=0, zorder=0)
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


def plot_sensor_joints(trace: dict, out_dir: str | Path, prefix: str = "joint",
                       markers=(), title: str = "", max_points: int = 200_000,
                       zoom: tuple[float, float] | None = None) -> list[Path]:
    """Write one PNG per joint; return their paths.

    Parameters
    ----------
    trace : dict
        ``time`` (T,), ``residue``, ``threshold``, ``threshold_ident``,
        ``collision``, ``joint_state`` (T, n).
    out_dir : path
        Folder for ``{prefix}{i}.png``, i 1-based.
    markers : sequence of (time_s, label, colour)
        Vertical lines, e.g. collision onsets and the Set instant.
    max_points : int
        Longer traces are decimated (every k-th sample; collision marks kept).
    zoom : (t0, t1), optional
        Adds a second panel over this time window at full resolution (for
        instance around a collision onset).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    time = np.asarray(trace["time"])
    T = time.size
    step = max(1, T // max_points)
    n = np.asarray(trace["residue"]).shape[1]
    paths = []
    legend_states = [Patch(color=c, label=name, ec="0.7") for name, c in STATE_COLOURS.values()]
    keys = ("residue", "threshold", "threshold_ident", "collision", "joint_state")
    data = {k: (None if trace.get(k) is None else np.asarray(trace[k])) for k in keys}
    for i in range(n):
        rows = 2 if zoom is not None else 1
        fig, axes = plt.subplots(rows, 1, figsize=(11, 3.6 * rows), layout="constrained",
                                 squeeze=False)
        ax = axes[0, 0]
        col = data["collision"][:, i]
        sl = slice(None, None, step)
        ident = data["threshold_ident"]
        plot_joint(ax, time[sl], data["residue"][sl, i], data["threshold"][sl, i],
                   None if ident is None else ident[sl, i],
                   col if step == 1 else _any_in_blocks(col, step),
                   data["joint_state"][sl, i], markers)
        ax.set_title(f"{title} axis {i + 1}".strip())
        handles, _ = ax.get_legend_handles_labels()
        ax.legend(handles=handles + legend_states, fontsize=7, ncol=2, loc="upper left")
        if zoom is not None:
            z = (time >= zoom[0]) & (time <= zoom[1])
            axz = axes[1, 0]
            if z.any():
                plot_joint(axz, time[z], data["residue"][z, i], data["threshold"][z, i],
                           None if ident is None else ident[z, i], col[z],
                           data["joint_state"][z, i],
                           [m for m in markers if zoom[0] <= m[0] <= zoom[1]])
            axz.set_title(f"zoom {zoom[0]:.2f} to {zoom[1]:.2f} s", fontsize=9)
        axes[-1, 0].set_xlabel("time (s)")
        p = out_dir / f"{prefix}{i + 1}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def _any_in_blocks(col: np.ndarray, step: int) -> np.ndarray:
    """For decimated plots: a block of `step` samples is marked if any sample is."""
    T = col.size
    k = -(-T // step)
    pad = np.zeros(k * step, dtype=bool)
    pad[:T] = col
    return pad.reshape(k, step).any(axis=1)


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
    legend_states = [Patch(color=c, label=name, ec="0.7") for name, c in STATE_COLOURS.values()]
    paths = []
    for i in range(n):
        fig = plt.figure(figsize=(12, 3.6 + 2.6 * zrows), layout="constrained")
        grid = fig.add_gridspec(1 + zrows, ncol, height_ratios=[1.4] + [1] * zrows)
        ax = fig.add_subplot(grid[0, :])
        dt = float(time[1] - time[0]) if time.size > 1 else 1.0
        for a, b, s in _runs(whole["joint_state"][:, i]):
            if s != 0:
                ax.axvspan(time[a], time[b - 1] + dt, color=STATE_COLOURS[s][1], lw=0,
                           zorder=0)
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
        plt.close(fig)
        paths.append(p)
    return paths
