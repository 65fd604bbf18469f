"""``contact_force.png`` of ``vcs simulate``: the ground truth beside the sensor's input.

Contact force per obstacle (Drake's contact results) and the unfiltered
residue I - I_DM per axis: the whole run (up to a little after the last
event) and a zoom on the force of each collision, with the event markers and
the layout of the per-joint plots (:mod:`vcs_fmu.plots`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vcs_fmu.plots import (
    MAX_ZOOMS,
    collision_windows,
    draw_markers,
    event_markers,
    marker_handles,
    minmax_decimate,
    panels_figure,
    shown_until,
    whole_run_title,
    zoom_title,
)

__all__ = ["contact_force_figure", "plot_contact_force"]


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
    fig, (top, mid), zooms = panels_figure(len(windows), top_rows=2)
    sel = time <= shown
    if obstacle_names:
        td, fd = minmax_decimate(time[sel], force[sel], max_points)
        for k, name in enumerate(obstacle_names):
            top.plot(td, fd[:, k], lw=1.0, label=f"contact force {name}")
    draw_markers(top, markers, 0.0, shown)
    top.set_title(whole_run_title(f"{title}: ground truth (Drake contact results)", shown,
                               duration_s), fontsize=10)
    top.set_ylabel("force (N)")
    handles, _ = top.get_legend_handles_labels()
    top.legend(handles=handles + marker_handles(markers), fontsize=7, loc="upper left",
               bbox_to_anchor=(1.005, 1.0), borderaxespad=0.0)
    td, rd = minmax_decimate(time[sel], resid[sel], max_points)
    for k in range(resid.shape[1]):
        mid.plot(td, rd[:, k], lw=0.6, label=f"axis {k + 1}")
    draw_markers(mid, markers, 0.0, shown)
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
        draw_markers(ax, markers, t0, t1)
        ax.set_xlim(t0, t1)
        ax.grid(True, lw=0.3)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("force (N)")
        ax.set_title(zoom_title(result, j, len(result.get("collisions", []))), fontsize=9)
    if not zooms:
        mid.set_xlabel("time (s)")
    return fig


def plot_contact_force(out: Path, signals: dict, result: dict, obstacle_names: list[str],
                       title: str, duration_s: float, max_points: int = 4000) -> Path:
    """``contact_force.png`` (:func:`contact_force_figure`) in ``out``; its path."""
    fig = contact_force_figure(signals, result, obstacle_names, title, duration_s, max_points)
    p = Path(out) / "contact_force.png"
    fig.savefig(p, dpi=100)
    return p
