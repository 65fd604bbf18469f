"""The figures of the ``vcs evaluate`` report, and the readings of a test they share with
its tables (:mod:`drake_plant.evaluation.report`): detection times, the materials, the
contact onset, the sensitivity sweep, the reaction, the soak and the stuck electrode.
Each ``fig_*`` writes one PNG and returns its path (None when the evaluation has no data
for it).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from drake_plant.sensors import SENSOR_MODES
from vcs_fmu.plots import subplots

__all__ = ["DETECTORS", "detection_time_s", "fig_contact_onset", "fig_detection_times",
           "fig_electrode", "fig_materials", "fig_reaction", "fig_sensitivity", "fig_soak",
           "first_summary", "onset_curves", "sensitivity_rows"]

#: Every detector column, in order: the sensor modes, then the momentum observer.
DETECTORS = (*SENSOR_MODES, "observer")


def first_summary(summary: dict | None) -> dict | None:
    if not summary:
        return None
    cols = summary.get("collisions") or []
    return cols[0] if cols else None


def detection_time_s(summary: dict | None) -> float | None:
    c = first_summary(summary)
    return c["detection_delay"] if c and c["detected"] else None


def sensitivity_rows(ev: dict) -> list[dict]:
    """One row per test and approach speed: force at detection, basic and adaptive."""
    rows = []
    for t in ev["tests"]:
        if t["table"] == 0:
            continue
        entries = [{"scale": 1.0, **{m: t.get(m) for m in DETECTORS},
                    "events": t["events"]}] + \
            list(t.get("sweep", []))
        for x in sorted(entries, key=lambda e: -e["scale"]):
            row = {"name": t["name"], "label": t["label"], "scale": x["scale"]}
            ev0 = x["events"][0] if x["events"] else None
            row["peak_n"] = ev0["peak_contact_force"] if ev0 else None
            for mode in DETECTORS:
                c = first_summary(x.get(mode))
                row[mode] = c.get("force_at_detection_n") if c and c["detected"] else None
                row[mode + "_detected"] = bool(c and c["detected"])
            rows.append(row)
    return rows


def fig_detection_times(ev: dict, path: Path) -> Path | None:
    """Bars: detection time per test, ours (basic, adaptive, observer) and the paper's."""
    tests = [t for t in ev["tests"] if t["table"] in (1, 3)]
    if not tests:
        return None
    fig, ax = subplots(figsize=(10, 4), layout="constrained")
    x = np.arange(len(tests))
    series = [("basic (ours)", lambda t: detection_time_s(t["basic"]), "tab:orange", None),
              ("adaptive (ours)", lambda t: detection_time_s(t["adaptive"]), "tab:blue", None),
              ("observer (ours)", lambda t: detection_time_s(t.get("observer")), "tab:gray", None),
              ("basic (paper)", lambda t: t.get("paper_dt_basic_s"), "tab:orange", "//"),
              ("adaptive (paper)", lambda t: t.get("paper_dt_adapt_s"), "tab:blue", "//")]
    w = 0.16
    for i, (label, get, colour, hatch) in enumerate(series):
        vals = [get(t) for t in tests]
        h = [1000 * v if v is not None else 0 for v in vals]
        ax.bar(x + (i - 2) * w, h, w, label=label, color=colour if hatch is None else "white",
               edgecolor=colour, hatch=hatch)
    ax.set_xticks(x, [t["label"] for t in tests], rotation=15, fontsize=8)
    ax.set_ylabel("detection time (ms)")
    ax.set_title("Detection time per test (Tables 1 and 3): ours and the paper's")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", lw=0.3)
    fig.savefig(path, dpi=90)
    return path


def fig_materials(ev: dict, results: dict, path: Path) -> Path | None:
    """Figure 15 analogue: residue of the first detecting axis, aligned at detection."""
    tests = [t for t in ev["tests"] if t["table"] == 3]
    figs = [(t, results.get(f"test {t['file']}", {}).get("figure")) for t in tests]
    figs = [(t, f) for t, f in figs if f]
    if not figs:
        return None
    fig, axes = subplots(2, 1, figsize=(9, 5.5), sharex=True, layout="constrained")
    for t, f in figs:
        j = (f["first_axes"] or [6])[0] - 1
        tt = 1000 * np.asarray(f["t"])
        line = axes[0].plot(tt, np.abs(np.asarray(f["residue"])[:, j]), lw=1.0,
                            label=f"{t['label']}: |R| axis {j + 1}")
        axes[0].plot(tt, np.asarray(f["threshold"])[:, j], lw=0.8, ls="--",
                     color=line[0].get_color())
        if f["force"]:
            axes[1].plot(tt, f["force"], lw=1.0, label=t["label"])
    top = max(float(np.max(np.asarray(f["threshold"])[:, (f["first_axes"] or [6])[0] - 1]))
              for _, f in figs)
    axes[0].set_ylim(0, 4 * top)
    axes[0].axvline(0, color="m", ls=":", lw=1)
    axes[1].axvline(0, color="m", ls=":", lw=1)
    axes[0].set_ylabel("|R| and S_coll (A)")
    axes[0].set_title("Collisions with three materials, adaptive sensor, aligned at detection "
                      "(cf. paper Figure 15)")
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel("contact force (N)")
    axes[1].set_xlabel("time from detection (ms)")
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.grid(True, lw=0.3)
    fig.savefig(path, dpi=90)
    return path


def onset_curves(ev: dict, results: dict, span_s: float = 0.05) -> list[tuple[dict, np.ndarray,
                                                                               np.ndarray]]:
    """(test, time from onset in s, force in N) of the first contact of each table-3 test."""
    out = []
    for t in ev["tests"]:
        if t["table"] != 3:
            continue
        r = results.get(f"test {t['file']}", {})
        if "time" not in r or "force" not in r or not r.get("events"):
            continue
        time = np.asarray(r["time"], float)
        force = np.asarray(r["force"], float)
        t0 = float(r["events"][0]["onset_time"])
        dt = float(time[1] - time[0])
        k0 = int(round((t0 - time[0]) / dt))
        k1 = min(len(time), k0 + int(round(span_s / dt)) + 1)
        out.append((t, time[k0:k1] - t0, force[k0:k1]))
    return out


def fig_contact_onset(ev: dict, results: dict, path: Path) -> Path | None:
    """Contact force of the first 50 ms of the first contact, per material test."""
    curves = onset_curves(ev, results)
    if not curves:
        return None
    fig, ax = subplots(figsize=(9, 3.8), layout="constrained")
    for t, tt, ff in curves:
        ax.plot(1000 * tt, ff, lw=1.2, marker=".", ms=3, label=t["label"])
    ax.set_xlabel("time from contact onset (ms)")
    ax.set_ylabel("contact force (N)")
    ax.set_title("First 50 ms of the contact, per material (no reaction; 1 ms samples)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=90)
    return path


def fig_sensitivity(ev: dict, path: Path) -> Path | None:
    """Force at detection against approach-speed scale, per test."""
    rows = sensitivity_rows(ev)
    if not rows:
        return None
    fig, ax = subplots(figsize=(9, 4.5), layout="constrained")
    for name in dict.fromkeys(r["label"] for r in rows):
        sel = sorted((r for r in rows if r["label"] == name), key=lambda r: r["scale"])
        s = [r["scale"] for r in sel]
        line = ax.plot(s, [r["adaptive"] if r["adaptive"] is not None else np.nan for r in sel],
                       "o-", label=f"{name} adaptive")
        ax.plot(s, [r["basic"] if r["basic"] is not None else np.nan for r in sel], "s--",
                color=line[0].get_color(), alpha=0.6)
        ax.plot(s, [r["observer"] if r["observer"] is not None else np.nan for r in sel], "^:",
                color=line[0].get_color(), alpha=0.6)
    ax.set_xlabel("approach speed, fraction of the test's (1 = Section 6 test)")
    ax.set_ylabel("contact force reached at detection (N)")
    ax.set_yscale("log")
    ax.set_title("Sensitivity: force reached before detection "
                 "(solid adaptive, dashed basic, dotted observer)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, which="both", lw=0.3)
    fig.savefig(path, dpi=90)
    return path


def fig_reaction(ev: dict, path: Path) -> Path | None:
    """Peak contact force: no reaction against stop (adaptive / basic in the loop)."""
    tests = [t for t in ev["tests"] if t.get("reaction_adaptive") or t.get("reaction_basic")]
    if not tests:
        return None
    fig, ax = subplots(figsize=(10, 4), layout="constrained")
    x = np.arange(len(tests))
    w = 0.27
    none = [t["events"][0]["peak_contact_force"] if t["events"] else 0 for t in tests]
    sa = [t.get("reaction_adaptive", {}).get("first_peak_force_n", 0) for t in tests]
    sb = [t.get("reaction_basic", {}).get("first_peak_force_n", 0) for t in tests]
    ax.bar(x - w, none, w, label="no reaction", color="tab:red")
    ax.bar(x, sb, w, label="stop, basic sensor", color="tab:orange")
    ax.bar(x + w, sa, w, label="stop, adaptive sensor", color="tab:blue")
    ax.set_xticks(x, [t["name"] for t in tests], rotation=15, fontsize=8)
    ax.set_ylabel("peak contact force (N)")
    ax.set_title("Reaction: peak force of the first contact")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", lw=0.3)
    fig.savefig(path, dpi=90)
    return path


def fig_soak(ev: dict, results: dict, path: Path) -> Path | None:
    """The hour of the soak: how close each detector came to a false alarm."""
    b = results.get("soak: basic sensor")
    a = results.get("soak: adaptive sensor")
    o = results.get("soak: observer")
    if not (a or b):
        return None
    period = ev.get("soak", {}).get("period_s") or 1.0
    w = max(1, int(math.ceil(period)))

    def per_cycle(r):
        from scipy.ndimage import maximum_filter1d

        return maximum_filter1d(r, size=w, mode="nearest")

    fig, ax = subplots(figsize=(10, 4), layout="constrained")
    for x, label, colour in ((b, "basic: max |R| / S_coll", "tab:orange"),
                             (a, "adaptive: max |R| / S_coll", "tab:blue")):
        if x is None:
            continue
        r = per_cycle(np.asarray(x["ratio_max_per_s"]).max(axis=1))
        ax.plot(np.arange(len(r)) / 60.0, r, lw=0.8, color=colour, label=label)
    if o is not None and ev.get("observer"):
        thr = np.asarray(ev["observer"]["threshold_nm"])
        r = per_cycle((np.asarray(o["res_max_per_s"]) / thr).max(axis=1))
        ax.plot(np.arange(len(r)) / 60.0, r, lw=0.8, color="tab:gray",
                label="observer: max |r| / threshold")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("largest ratio over a cycle and the joints")
    ax.set_title("Soak: residue over threshold (a false alarm is a ratio above 1)")
    ax.legend(fontsize=8)
    ax.grid(True, lw=0.3)
    fig.savefig(path, dpi=90)
    return path


def fig_electrode(ev: dict, results: dict, path: Path) -> Path | None:
    """Spring force of the stuck electrode, without reaction and with the stop."""
    x = results.get("electrode")
    if x is None:
        return None
    t = np.asarray(x["time"])
    t0 = x["attach_time_s"]
    sel = (t > t0 - 0.2) & (t < t0 + 1.5)
    fig, ax = subplots(figsize=(9, 3.5), layout="constrained")
    ax.plot(t[sel] - t0, np.asarray(x["force"])[sel], label="no reaction", color="tab:red")
    ax.plot(t[sel] - t0, np.asarray(x["stop_force"])[:len(t)][sel], label="stop (adaptive)",
            color="tab:blue")
    for mode, colour in (("basic", "tab:orange"), ("adaptive", "tab:blue")):
        c = first_summary(x[mode])
        if c and c["detected"]:
            ax.axvline(c["detection_time"] - t0, color=colour, ls=":",
                       label=f"{mode} detects (replay)")
    ax.set_xlabel("time from sticking (s)")
    ax.set_ylabel("spring force (N)")
    ax.set_title("Stuck welding electrode")
    ax.legend(fontsize=8)
    ax.grid(True, lw=0.3)
    fig.savefig(path, dpi=90)
    return path
