"""``DIR/report.md`` of a campaign: detection probability and false-alarm rate with exact bounds.

Statistics
----------
- Probability of detection per detector: k of the n cases with at least
  one collision had every collision detected. Its one-sided 95 % lower bound
  is the exact Clopper-Pearson bound, the p with P(X >= k | n, p) = 0.05:
  ``beta.ppf(0.05, k, n - k + 1)`` (0 when k = 0), the lower end of the
  two-sided 90 % interval. "At least p_low with 95 % confidence".
- False alarms per hour: k alarms in T hours simulated (every ok case of the
  detector); the exact one-sided 95 % Poisson upper bound
  ``chi2.ppf(0.95, 2 k + 2) / 2 / T``.
- The same per level of each factor (a range factor in four equal bins).
- Distributions of the detection delay and of the contact force at
  detection (the largest of each case); the worst cases (missed first, then
  the longest delays) with the command that reruns one alone.
"""

from __future__ import annotations

import json
import math
import shlex
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["clopper_pearson", "detection_stats", "false_alarm_stats", "poisson_upper",
           "rerun_command", "summarize", "summary_lines", "write_report"]

CONFIDENCE = 0.95


def clopper_pearson(k: int, n: int, confidence: float = CONFIDENCE,
                    sided: str = "lower") -> tuple[float, float]:
    """Exact (Clopper-Pearson) bounds of a binomial proportion k / n.

    Parameters
    ----------
    k, n : int
        Successes and trials (0 <= k <= n, n >= 1).
    confidence : float
        Confidence level.
    sided : {"lower", "two"}
        ``"lower"``: the one-sided bound, returned as ``(low, 1.0)``;
        ``"two"``: the two-sided interval ``(low, high)``.
    """
    from scipy.stats import beta

    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"clopper_pearson: need 0 <= k <= n and n >= 1, got k={k}, n={n}")
    tail = 1.0 - confidence if sided == "lower" else (1.0 - confidence) / 2.0
    low = 0.0 if k == 0 else float(beta.ppf(tail, k, n - k + 1))
    if sided == "lower":
        return low, 1.0
    if sided != "two":
        raise ValueError(f"clopper_pearson: sided must be 'lower' or 'two', got {sided!r}")
    high = 1.0 if k == n else float(beta.ppf(1.0 - tail, k + 1, n - k))
    return low, high


def poisson_upper(k: int, confidence: float = CONFIDENCE) -> float:
    """Exact one-sided upper bound of a Poisson mean after observing k events."""
    from scipy.stats import chi2

    return float(chi2.ppf(confidence, 2 * k + 2) / 2.0)


def _counted(r: dict) -> bool:
    """A row the statistics count: it ran, and its case did what its scenario says."""
    return r["status"] == "ok" and r.get("valid") is not False


def detection_stats(rows: list[dict]) -> dict[str, Any]:
    """Probability of detection of valid ok rows with collisions: k, n, p, one-sided lower
    bound (an invalid case is counted apart, never here)."""
    hit = [r for r in rows if _counted(r) and (r["n_collisions"] or 0) > 0]
    n = len(hit)
    k = sum(bool(r["detected"]) for r in hit)
    if n == 0:
        return {"k": 0, "n": 0, "p": None, "low": None}
    return {"k": k, "n": n, "p": k / n, "low": clopper_pearson(k, n)[0]}


def false_alarm_stats(rows: list[dict]) -> dict[str, Any]:
    """False alarms per hour of valid ok rows: count, hours, rate, one-sided upper bound."""
    ok = [r for r in rows if _counted(r)]
    k = int(sum(r["false_alarms"] or 0 for r in ok))
    hours = sum(r["simulated_s"] or 0.0 for r in ok) / 3600.0
    if hours <= 0:
        return {"k": k, "hours": 0.0, "rate": None, "high": None}
    return {"k": k, "hours": hours, "rate": k / hours, "high": poisson_upper(k) / hours}


def _levels(campaign, rows: list[dict]) -> list[tuple[str, str, list[dict]]]:
    """(factor key, level label, rows) for each level of each factor."""
    out = []
    for f in campaign.factors:
        vals = [r[f.key] for r in rows]
        if f.values is not None:
            for v in f.values:
                out.append((f.key, repr(v) if isinstance(v, str) else f"{v:g}"
                            if isinstance(v, float) else str(v),
                            [r for r, x in zip(rows, vals, strict=True) if x == v]))
        else:
            lo, hi = f.range
            edges = np.linspace(lo, hi, 5)
            for a, b in zip(edges[:-1], edges[1:], strict=True):
                last = b == edges[-1]
                sel = [r for r, x in zip(rows, vals, strict=True)
                       if x is not None and a <= x and (x < b or (last and x <= b))]
                out.append((f.key, f"[{a:.4g}, {b:.4g}{']' if last else ')'}", sel))
    return out


def _as_given(path) -> str:
    """A campaign file's path relative to the working folder when it is inside it (what a
    user typed, and no folder of this machine in a report that is shared)."""
    path = Path(path)
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def summarize(campaign, rows: list[dict]) -> dict[str, Any]:
    """The numbers of the report, JSON-able."""
    out: dict[str, Any] = {"campaign": campaign.name, "file": _as_given(campaign.path),
                           "n_cases": campaign.n_cases, "sensors": {}, "confidence": CONFIDENCE}
    cases_with_rows = {r["case"] for r in rows}
    out["cases_done"] = len(cases_with_rows)
    for s in campaign.sensors:
        rs = [r for r in rows if r["sensor"] == s]
        delays = [r["detection_delay"] for r in rs if r["status"] == "ok"
                  and r["detection_delay"] is not None]
        forces = [r["force_at_detection"] for r in rs if r["status"] == "ok"
                  and r["force_at_detection"] is not None]
        out["sensors"][s] = {
            "rows": len(rs), "errors": sum(r["status"] != "ok" for r in rs),
            "invalid": sum(r["status"] == "ok" and r.get("valid") is False for r in rs),
            "no_collision": sum(r["status"] == "ok" and not r["n_collisions"] for r in rs),
            "detection": detection_stats(rs), "false_alarms": false_alarm_stats(rs),
            "delay_s": _quantiles(delays), "force_n": _quantiles(forces),
            "levels": [{"factor": key, "level": label, "detection": detection_stats(sel),
                        "false_alarms": false_alarm_stats(sel)}
                       for key, label, sel in _levels(campaign, rs)]}
    return out


def _quantiles(x: list[float]) -> dict[str, float] | None:
    if not x:
        return None
    a = np.asarray(x, float)
    return {"min": float(a.min()), "median": float(np.median(a)),
            "p95": float(np.quantile(a, 0.95)), "max": float(a.max())}


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _ms(x: float | None) -> str:
    return "-" if x is None else f"{1e3 * x:.0f} ms"


def _rate(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def summary_lines(summary: dict[str, Any]) -> list[str]:
    """A few lines for the terminal."""
    lines = [f"campaign {summary['campaign']}: {summary['cases_done']}/{summary['n_cases']} "
             f"cases"]
    for s, st in summary["sensors"].items():
        d, fa = st["detection"], st["false_alarms"]
        lines.append(f"  {s:>9}: detected {d['k']}/{d['n']} = {_pct(d['p'])} "
                     f"(>= {_pct(d['low'])} at 95 %), false alarms {fa['k']} in "
                     f"{fa['hours']:.2f} h (<= {_rate(fa['high'])}/h at 95 %), "
                     f"{st['errors']} errors, {st['invalid']} invalid")
    return lines


def rerun_command(campaign, k: int, out: Path) -> str:
    """The command that runs case ``k`` of ``campaign`` alone."""
    return (f"vcs campaign {shlex.quote(str(campaign.path))} --case {k} "
            f"--out {shlex.quote(str(out))}")


def _worst(campaign, rows: list[dict], out: Path, n: int = 8) -> list[dict]:
    ok = [r for r in rows if r["status"] == "ok" and (r["n_collisions"] or 0) > 0]
    missed = sorted((r for r in ok if not r["detected"]), key=lambda r: r["case"])
    slow = sorted((r for r in ok if r["detected"]), key=lambda r: -(r["detection_delay"] or 0))
    errors = [r for r in rows if r["status"] != "ok"]
    picked = (missed + slow)[:n] + errors[:3]
    return [dict(r, command=rerun_command(campaign, r["case"], out)) for r in picked]


def _figures(campaign, rows: list[dict], summary: dict, out: Path) -> list[str]:
    from vcs_fmu.plots import subplots

    names = []
    sensors = list(campaign.sensors)
    fig, ax = subplots(figsize=(6, 3.2))
    x = np.arange(len(sensors))
    p = [summary["sensors"][s]["detection"]["p"] or 0.0 for s in sensors]
    low = [summary["sensors"][s]["detection"]["low"] or 0.0 for s in sensors]
    ax.bar(x, p, color="#8ab", label="detected fraction")
    ax.scatter(x, low, color="k", marker="_", s=400, zorder=3,
               label="95 % lower bound (Clopper-Pearson)")
    ax.set_xticks(x, sensors)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("probability of detection")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "detection.png", dpi=110)
    names.append("detection.png")
    for col, label, scale, fname in (("detection_delay", "detection delay, ms", 1e3,
                                      "delay.png"),
                                     ("force_at_detection", "contact force at detection, N",
                                      1.0, "force.png")):
        fig, ax = subplots(figsize=(6, 3.2))
        data = [[r[col] * scale for r in rows if r["sensor"] == s and r["status"] == "ok"
                 and r[col] is not None] for s in sensors]
        allv = [v for d in data for v in d]
        if allv:
            bins = np.linspace(min(allv), max(allv) + 1e-9, 25)
            for s, d in zip(sensors, data, strict=True):
                if d:
                    ax.hist(d, bins=bins, histtype="step", lw=1.5, label=f"{s} ({len(d)})")
            ax.legend(fontsize=8)
        ax.set_xlabel(label)
        ax.set_ylabel("cases")
        fig.tight_layout()
        fig.savefig(out / fname, dpi=110)
        names.append(fname)
    return names


def write_report(campaign, rows: list[dict], out: str | Path,
                 wall_s: float | None = None) -> dict[str, Any]:
    """Write ``report.md``, its figures and ``summary.json``; returns the summary."""
    out = Path(out)
    summary = summarize(campaign, rows)
    summary["wall_s"] = wall_s
    figs = _figures(campaign, rows, summary, out)
    L = [f"# Campaign {campaign.name}", "",
         f"`{campaign.path}`: base scenario `{campaign.scenario_path}`, "
         f"{campaign.n_cases} cases ({campaign.method}"
         + (f", {campaign.samples} samples" if campaign.samples else "")
         + f", seed {campaign.seed}), detectors {', '.join(campaign.sensors)}, "
         f"replays through the {campaign.replay} sensor. "
         f"{summary['cases_done']} cases have results"
         + (f"; this run took {wall_s / 60:.1f} min." if wall_s is not None else "."), "",
         "Each case is recorded once on the testbed (no sensor in the loop, reaction off) and "
         "replayed through every detector. A case *detects* when every collision in it (a "
         "contact of at least the scenario's `min_collision_force_n`) is detected. "
         "Bounds are exact and one-sided at 95 %: the Clopper-Pearson lower bound of the "
         "probability of detection (`beta.ppf(0.05, k, n-k+1)`) and the Poisson upper bound "
         "of the false-alarm rate (`chi2.ppf(0.95, 2k+2)/2/T`).", "",
         "## Probability of detection and false alarms", "",
         "| detector | cases with a collision | detected | P(detect) | >= (95 %) | "
         "false alarms | hours | per hour | <= per hour (95 %) | errors | invalid |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s, st in summary["sensors"].items():
        d, fa = st["detection"], st["false_alarms"]
        L.append(f"| {s} | {d['n']} | {d['k']} | {_pct(d['p'])} | {_pct(d['low'])} | "
                 f"{fa['k']} | {fa['hours']:.3f} | {_rate(fa['rate'])} | {_rate(fa['high'])} | "
                 f"{st['errors']} | {st['invalid']} |")
    L += ["", "![detection](detection.png)", ""]
    invalid = [r for r in rows if r["status"] == "ok" and r.get("valid") is False]
    if invalid:
        L += [f"Invalid cases (the case did not do what its scenario says; counted apart, "
              f"never in P(detect) or the false-alarm rate): {len(invalid)} rows.", "",
              "| case | detector | verdict |", "|---|---|---|"]
        L += [f"| {r['case']} | {r['sensor']} | {r['validity']} |" for r in invalid[:20]]
        L.append("")
    none = {s: st["no_collision"] for s, st in summary["sensors"].items() if st["no_collision"]}
    if none:
        L += [f"Cases without a collision (not counted in P(detect)): {none}.", ""]
    L += ["## Detection delay and force at detection", "",
          "| detector | delay min | median | 95 % | max | force min | median | 95 % | max |",
          "|---|---|---|---|---|---|---|---|---|"]
    for s, st in summary["sensors"].items():
        dq, fq = st["delay_s"] or {}, st["force_n"] or {}
        L.append(f"| {s} | " + " | ".join(_ms(dq.get(k)) for k in ("min", "median", "p95",
                                                                      "max"))
                 + " | " + " | ".join("-" if fq.get(k) is None else f"{fq[k]:.0f} N"
                                      for k in ("min", "median", "p95", "max")) + " |")
    L += ["", "![delay](delay.png)", "", "![force](force.png)", ""]
    if campaign.factors:
        L += ["## Per factor level", "",
              "| factor | level | detector | detected | P(detect) | >= (95 %) | "
              "false alarms per hour | <= (95 %) |", "|---|---|---|---|---|---|---|---|"]
        for s, st in summary["sensors"].items():
            for lv in st["levels"]:
                d, fa = lv["detection"], lv["false_alarms"]
                L.append(f"| `{lv['factor']}` | {lv['level']} | {s} | {d['k']}/{d['n']} | "
                         f"{_pct(d['p'])} | {_pct(d['low'])} | {_rate(fa['rate'])} | "
                         f"{_rate(fa['high'])} |")
        L.append("")
    L += ["## Worst cases", "",
          "Missed cases first, then the longest delays, then errors. Each line's command "
          "reruns that case alone (`cases/<case>/scenario.toml` is the case as a scenario file "
          "for `vcs simulate`).", "",
          "| case | detector | status | detected | delay | force | factors | rerun |",
          "|---|---|---|---|---|---|---|---|"]
    for r in _worst(campaign, rows, out):
        fac = ", ".join(f"{f.key}={r[f.key]:.4g}" if isinstance(r[f.key], float)
                        else f"{f.key}={r[f.key]}" for f in campaign.factors)
        status = r["status"] if r["status"] == "ok" else f"error: {r['error'][:80]}"
        force = r["force_at_detection"]
        L.append(f"| {r['case']} | {r['sensor']} | {status} | {r['detected']} | "
                 f"{_ms(r['detection_delay'])} | "
                 f"{'-' if force is None else f'{force:.0f} N'} | {fac} | `{r['command']}` |")
    L += ["", f"Figures: {', '.join(figs)}; numbers: `summary.json`; rows: `cases.parquet`.", ""]
    (out / "report.md").write_text("\n".join(L))
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_finite) + "\n")
    return summary


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return str(x)
