"""The report of ``vcs evaluate``: tables shaped like the paper's, PNGs, evaluation.json.

:func:`write_report` turns the assembled evaluation (see
:func:`drake_plant.evaluation.evaluate.assemble`) and the raw task results (for the
figures) into ``report.md``; every number in it comes from the run that
wrote it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from drake_plant.evaluation.checks import all_detected_no_false_alarm, reduction_pct
from drake_plant.evaluation.report_figures import (
    DETECTORS,
    fig_contact_onset,
    fig_detection_times,
    fig_electrode,
    fig_materials,
    fig_reaction,
    fig_sensitivity,
    fig_soak,
    onset_curves,
    sensitivity_rows,
)
from drake_plant.evaluation.report_figures import detection_time_s as _dt
from drake_plant.evaluation.report_figures import first_summary as _first
from drake_plant.sensors import SENSOR_MODES

__all__ = ["summary_lines", "write_json", "write_report"]

DOT, DASH = "●", "–"



def _ms(x: float | None) -> str:
    return "missed" if x is None else f"{1000 * x:.0f} ms"


def _s(x: float | None, digits: int = 3) -> str:
    return "missed" if x is None else f"{x:.{digits}f}"


def _f(x: float | None, digits: int = 0) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _axes_cells(axes: list[int], n: int = 6) -> str:
    return " | ".join(DOT if j in axes else DASH for j in range(1, n + 1))


def _fa(summary: dict | None) -> str:
    if summary is None:
        return "–"
    return str(len(summary.get("false_alarms", [])))


def _paper_adaptive(t: dict):
    """The paper's adaptive sensor of a test: the preset "paper" (an evaluation from
    before it existed: "adaptive")."""
    return t["paper"] if t.get("paper") is not None else t["adaptive"]


def _default_sensor(t: dict):
    """The default sensor of a test (the cycle envelope on): "adaptive" beside the
    paper's preset, else "envelope"."""
    return t.get("adaptive") if t.get("paper") is not None else t.get("envelope")


def table1(ev: dict) -> list[str]:
    """Table 1: detection times basic vs adaptive (the paper's sensor, preset "paper"),
    ours and the paper's; the observer's and the default sensor's beside them."""
    lines = ["| Performed test | DT adapt (s) | DT basic (s) | Reduction % | "
             "paper DT adapt (s) | paper DT basic (s) | paper reduction % | "
             "observer DT (s) | default sensor DT (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for t in ev["tests"]:
        if t["table"] != 1:
            continue
        a, b = _dt(_paper_adaptive(t)), _dt(t["basic"])
        red = reduction_pct(b, a)
        lines.append(f"| {t['label']} | {_s(a)} | {_s(b)} | {_f(red, 1)} | "
                     f"{_s(t.get('paper_dt_adapt_s'))} | {_s(t.get('paper_dt_basic_s'))} | "
                     f"{_f(t.get('paper_reduction_pct'), 1)} | {_s(_dt(t.get('observer')))} | "
                     f"{_s(_dt(_default_sensor(t)))} |")
    return lines


def table2(ev: dict) -> list[str]:
    """Table 2: axes that detect the collision, basic and adaptive (and the observer)."""
    lines = ["| | Performed test | Ax 1 | Ax 2 | Ax 3 | Ax 4 | Ax 5 | Ax 6 |",
             "|---|---|---|---|---|---|---|---|"]
    for mode in DETECTORS:
        title = mode.capitalize()
        for t in ev["tests"]:
            if t["table"] != 1 or t.get(mode) is None:
                continue
            c = _first(t[mode])
            axes = c["axes_detected"] if c else []
            lines.append(f"| {title} | {t['label']} | {_axes_cells(axes)} |")
    return lines


def table3(ev: dict) -> list[str]:
    """Table 3: detection times per material (adaptive: the preset "paper"), ours and the
    paper's; the observer's and the default sensor's beside them."""
    lines = ["| Performed test | DT adapt (s) | paper DT adapt (s) | DT basic (s) | "
             "observer DT (s) | default sensor DT (s) |", "|---|---|---|---|---|---|"]
    for t in ev["tests"]:
        if t["table"] != 3:
            continue
        lines.append(f"| {t['label']} | {_s(_dt(_paper_adaptive(t)))} | "
                     f"{_s(t.get('paper_dt_adapt_s'))} | {_s(_dt(t['basic']))} | "
                     f"{_s(_dt(t.get('observer')))} | {_s(_dt(_default_sensor(t)))} |")
    return lines


def table4(ev: dict) -> list[str]:
    """Table 4: axes that detect, per material (adaptive), ours and the paper's."""
    lines = ["| | Performed test | Ax 1 | Ax 2 | Ax 3 | Ax 4 | Ax 5 | Ax 6 |",
             "|---|---|---|---|---|---|---|---|"]
    for who in ("ours", "paper", "envelope"):
        for t in ev["tests"]:
            if t["table"] != 3 or (who == "envelope" and _default_sensor(t) is None):
                continue
            if who == "paper":
                axes = t.get("paper_axes_adapt") or []
            else:
                c = _first(_paper_adaptive(t) if who == "ours" else _default_sensor(t))
                axes = c["axes_detected"] if c else []
            title = "Default sensor (ours)" if who == "envelope" else f"Adaptive ({who})"
            lines.append(f"| {title} | {t['label']} | {_axes_cells(axes)} |")
    return lines


def false_alarm_table(ev: dict) -> list[str]:
    """False alarms of every detector on every run."""
    lines = ["| Run | simulated (s) | " + " | ".join(DETECTORS) + " |",
             "|---|---|" + "---|" * len(DETECTORS)]

    def cells(x: dict) -> str:
        return " | ".join(_fa(x.get(m)) for m in DETECTORS)

    soak = ev.get("soak")
    if soak:
        obs = "0 (thresholds set here)" if "observer" in soak else "–"
        lines.append(f"| soak ({soak['cycles']:.0f} cycles, no contact) | "
                     f"{soak['duration_s']:.0f} | "
                     + " | ".join(obs if m == "observer" else _fa(soak.get(m))
                                  for m in DETECTORS) + " |")
    for t in ev["tests"]:
        lines.append(f"| {t['name']} | {t['duration_s']:.1f} | {cells(t)} |")
    for p in ev.get("payload_left", []):
        lines.append(f"| payload_left +{p['added_kg']:g} kg | – | {cells(p)} |")
    if "electrode" in ev:
        lines.append(f"| electrode | – | {cells(ev['electrode'])} |")
    return lines


def _flag(summary: dict | None) -> str:
    c = _first(summary)
    if c is None:
        return "–"
    if not c["detected"]:
        return "not flagged"
    return f"flagged after {_ms(c['detection_delay'])}, axes {c['axes_detected']}"


def payload_table(ev: dict) -> list[str]:
    """Remark 1: a workpiece left in the gripper."""
    lines = ["| workpiece left (kg) | true / declared payload (kg) | "
             + " | ".join(DETECTORS) + " |", "|---|---|" + "---|" * len(DETECTORS)]
    for p in ev.get("payload_left", []):
        m = p["meta"]
        lines.append(f"| {p['added_kg']:g} | {m.get('payload_after_kg', 0):.1f} / "
                     f"{m.get('payload_declared_kg', 0):.1f} | "
                     + " | ".join(_flag(p.get(d)) for d in DETECTORS) + " |")
    return lines


def electrode_table(ev: dict) -> list[str]:
    """The stuck welding electrode."""
    e = ev["electrode"]
    lines = ["| detector | detection after | spring force reached at detection (N) | axes |",
             "|---|---|---|---|"]
    for mode in DETECTORS:
        c = _first(e.get(mode))
        if c is None:
            continue
        lines.append(f"| {mode} | {_ms(c['detection_delay']) if c['detected'] else 'missed'} | "
                     f"{_f(c.get('force_at_detection_n'))} | {c['axes_detected']} |")
    return lines


def gearbox_table(ev: dict) -> list[str]:
    """The same hit with rigid joints and elastic gearboxes of scaled stiffness."""
    g = ev["gearbox"]
    w = 1e3 * g["rows"][0]["impact_window_s"] if g["rows"] else 30
    lines = [f"| gearboxes | stiffness axes 1-6 (Nm/rad) | peak force of the first {w:.0f} ms "
             f"(N) | peak force (N) | DT basic | DT adaptive | DT envelope | DT observer | "
             f"false alarms (basic / adaptive / envelope / observer) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in g["rows"]:
        k = r["gear_stiffness_nm_rad"]
        ks = (", ".join(f"{v:.3g}" for v in k) if isinstance(k, list) else f"{k:.3g}")
        name = "rigid" if r["scale"] == 0 else f"{r['scale']:g} x catalogue"
        fas = " / ".join(_fa(r.get(m)) for m in DETECTORS)
        lines.append(f"| {name} | {ks if r['scale'] else '–'} | {_f(r['impact_peak_n'])} | "
                     f"{_f(r['peak_force_n'])} | {_ms(_dt(r.get('basic')))} | "
                     f"{_ms(_dt(r.get('adaptive')))} | {_ms(_dt(r.get('envelope')))} | "
                     f"{_ms(_dt(r.get('observer')))} | {fas} |")
    return lines


def baseline_table(ev: dict) -> list[str]:
    """The momentum observer beside the sensor, per test."""
    lines = ["| test | adaptive DT | basic DT | observer DT | observer axes | "
             "observer false alarms | sensor (adaptive) false alarms | envelope DT | "
             "envelope false alarms |",
             "|---|---|---|---|---|---|---|---|---|"]
    for t in ev["tests"]:
        if t.get("observer") is None:
            continue
        c = _first(t["observer"])
        lines.append(f"| {t['name']} | {_ms(_dt(t['adaptive']))} | {_ms(_dt(t['basic']))} | "
                     f"{_ms(_dt(t['observer']))} | {c['axes_detected'] if c else '–'} | "
                     f"{len(t['observer']['false_alarms'])} | "
                     f"{len(t['adaptive']['false_alarms'])} | "
                     f"{_ms(_dt(t.get('envelope')))} | {_fa(t.get('envelope'))} |")
    return lines


def sensitivity_table(ev: dict) -> list[str]:
    """Smallest contact force detected, per material and location."""
    rows = sensitivity_rows(ev)
    lines = ["| test | speed scale | peak contact force (N) | force reached at detection: "
             + " | ".join(f"{m} (N)" for m in DETECTORS) + " |",
             "|---|---|---|" + "---|" * len(DETECTORS)]

    def cell(r, m):
        return _f(r[m]) if r[m + "_detected"] else "missed"

    for r in rows:
        lines.append(f"| {r['label']} | {r['scale']:g} | {_f(r['peak_n'])} | "
                     + " | ".join(cell(r, m) for m in DETECTORS) + " |")
    lines += ["", "| test | smallest force detected: "
              + " | ".join(f"{m} (N)" for m in DETECTORS) + " |",
              "|---|" + "---|" * len(DETECTORS)]
    for name in dict.fromkeys(r["label"] for r in rows):
        sel = [r for r in rows if r["label"] == name]
        lo = {m: min((r[m] for r in sel if r[m] is not None), default=None)
              for m in DETECTORS}
        lines.append(f"| {name} | " + " | ".join(_f(lo[m]) for m in DETECTORS) + " |")
    return lines


def reaction_table(ev: dict) -> list[str]:
    """Peak contact force with the stop reaction against no reaction."""
    lines = ["| test | peak force, no reaction (N) | stop, adaptive in the loop (N) | "
             "DT in the loop | stop, basic in the loop (N) | DT in the loop |",
             "|---|---|---|---|---|---|"]
    for t in ev["tests"]:
        ra, rb = t.get("reaction_adaptive"), t.get("reaction_basic")
        if ra is None and rb is None:
            continue
        none = t["events"][0]["peak_contact_force"] if t["events"] else None

        def cell(r):
            if r is None:
                return "–", "–"
            c = _first(r)
            return _f(r["first_peak_force_n"]), _ms(c["detection_delay"]) if c and \
                c["detected"] else "missed"

        a, ad = cell(ra)
        b, bd = cell(rb)
        lines.append(f"| {t['name']} | {_f(none)} | {a} | {ad} | {b} | {bd} |")
    if "electrode" in ev:
        e = ev["electrode"]
        c = _first({"collisions": e.get("stop_collisions") or []})
        lines.append(f"| electrode (spring force) | {_f(e['none_peak_force_n'])} | "
                     f"{_f(e['stop_peak_force_n'])} | "
                     f"{_ms(c['detection_delay']) if c and c['detected'] else 'missed'} | – | – |")
        if "stop_envelope_peak_force_n" in e:
            c = _first({"collisions": e.get("stop_envelope_collisions") or []})
            lines.append(f"| electrode (spring force), envelope sensor in the loop | "
                         f"{_f(e['none_peak_force_n'])} | {_f(e['stop_envelope_peak_force_n'])} | "
                         f"{_ms(c['detection_delay']) if c and c['detected'] else 'missed'} | "
                         f"– | – |")
    return lines


def extra_test_lines(ev: dict) -> list[str]:
    """What each extra collision test is (a scenario file the plan does not name), from
    its scenario's ``[scenario] description``, with what every detector did on it."""
    extra = [t for t in ev["tests"] if t.get("table") == 0]
    if not extra:
        return []
    lines = ["Extra collision tests (scenario files of the folder that the plan does not "
             "name), as their scenario files describe them; DT per detector (basic, "
             "adaptive, envelope, observer):", ""]
    for t in extra:
        dts = ", ".join(f"{m} {_ms(_dt(t.get(m)))}" for m in ("basic", "adaptive", "envelope",
                                                            "observer") if t.get(m) is not None)
        desc = t.get("description") or "(no description)"
        lines.append(f"- `{t.get('file', t['name'])}`: {desc}. {dts}.")
    return lines + [""]


def envelope_standby_lines(ev: dict) -> list[str]:
    """Where the envelope sensor's cycle envelope stood down (program no longer matched)."""
    runs = [("soak", ev.get("soak") or {})]
    runs += [(t["name"], t) for t in ev["tests"]]
    runs += [(f"payload_left +{p['added_kg']:g} kg", p) for p in ev.get("payload_left", [])]
    if "electrode" in ev:
        runs.append(("electrode", ev["electrode"]))
    down = []
    for name, x in runs:
        sb = (x.get("envelope") or {}).get("envelope_standby")
        if sb and sb["stood_down"]:
            down.append(f"{name} at {sb['first_time_s']:.2f} s")
    if not any((x.get("envelope") or {}).get("envelope_standby") for _, x in runs):
        return []
    return ["- envelope: the cycle envelope stood down (program changed: only the paper's "
            "test left) in " + ", ".join(down) if down else
            "- envelope: the cycle envelope never stood down"]


# -- figures ------------------------------------------------------------------------


#: Times after the contact onset at which the onset table gives the force, s.
ONSET_TIMES_S = (0.001, 0.002, 0.005, 0.010, 0.020, 0.050)


def contact_onset_table(ev: dict, results: dict) -> list[str]:
    """Force of the first contact at fixed times after its onset, per material test."""
    curves = onset_curves(ev, results)
    if not curves:
        return []
    head = " | ".join(f"F at {1000 * x:g} ms (N)" for x in ONSET_TIMES_S)
    lines = [f"| Performed test | {head} | peak in 50 ms (N) |",
             "|---|" + "---|" * (len(ONSET_TIMES_S) + 1)]
    for t, tt, ff in curves:
        cells = []
        for x in ONSET_TIMES_S:
            k = int(np.searchsorted(tt, x - 1e-9))
            cells.append(_f(float(ff[k])) if k < len(ff) else "-")
        lines.append(f"| {t['label']} | {' | '.join(cells)} | {_f(float(ff.max()))} |")
    return lines


def material_table() -> list[str]:
    """The materials table (drake_plant/plant/data/materials.toml) with its sources."""
    from drake_plant.plant.materials import load_materials

    lines = ["| material | E_h (Pa) | Hunt-Crossley d (s/m) | point stiffness (N/m) | "
             "source |", "|---|---|---|---|---|"]
    for m in load_materials().values():
        src = " ".join(m.source.split())
        lines.append(f"| {m.name} | {m.hydroelastic_modulus_pa:.3g} | "
                     f"{m.hunt_crossley_dissipation_s_m:g} | {m.point_stiffness_n_m:.3g} | "
                     f"{src} |")
    return lines


# -- the report ---------------------------------------------------------------------------
def summary_lines(ev: dict) -> list[str]:
    """A short human summary for the terminal."""
    lines = [f"vcs evaluate: {len(ev['tests'])} collision tests"]
    for t in ev["tests"]:
        lines.append(f"  {t['name']}: DT " + ", ".join(f"{m} {_ms(_dt(t.get(m)))}"
                                                      for m in DETECTORS))
    soak = ev.get("soak")
    if soak:
        lines.append(f"  soak {soak['duration_s']:.0f} s: false alarms "
                     + ", ".join(f"{m} {_fa(soak.get(m))}" for m in SENSOR_MODES))
    problems = all_detected_no_false_alarm(ev)
    lines.append("  every collision detected, no false alarm of the adaptive sensor" if not
                 problems else "  problems: " + "; ".join(problems))
    return lines


def write_report(ev: dict, results: dict, out: Path) -> Path:
    """Write ``report.md``, the PNGs and ``evaluation.json`` into ``out``."""
    out = Path(out)
    figs = {
        "detection_times": fig_detection_times(ev, out / "detection_times.png"),
        "materials": fig_materials(ev, results, out / "materials.png"),
        "contact_onset": fig_contact_onset(ev, results, out / "contact_onset.png"),
        "sensitivity": fig_sensitivity(ev, out / "sensitivity.png"),
        "reaction": fig_reaction(ev, out / "reaction.png"),
        "soak": fig_soak(ev, results, out / "soak.png"),
        "electrode": fig_electrode(ev, results, out / "electrode.png"),
    }
    write_json(out / "evaluation.json", ev)
    md: list[str] = [f"# {ev['title']}", ""]
    md += [f"Generated by `{ev['command']}` in {ev['wall_time_s'] / 60:.1f} min "
           f"(sensor: {ev['sensor']} reference{' replays' if ev['sensor'] == 'python' else ''})."
           + f" Code: `{ev.get('code_version', 'unknown')}`."
           + (" **Reduced set** (make test)." if ev.get("reduced") else ""), ""]
    md += ["Paper: Indri, Trapani, Lazzero, *Development of a Virtual Collision Sensor for "
           "Industrial Robots*, Sensors 2017, 17, 1148, Section 6. DT = detection time after "
           "the contact onset (Drake contact force above 1 N). Basic = the paper's basic "
           "sensor: constant Coll_bias0 (no adaptation request) and alpha = 1 (Remark 4); "
           "adaptive = three learning cycles, then Set and Adapt; "
           "envelope = the adaptive sensor with the cycle envelope on "
           "(`SensorParams(cycle_envelope=True)`, a test beyond the paper that also runs "
           "while the arm moves; its flags are "
           "the OR of the paper's test and the envelope's). "
           "Each scenario is simulated once without reaction and the recorded currents are "
           "replayed through the three sensor modes and the momentum observer; the reaction "
           "runs have the (adaptive or basic) sensor in the loop (there its flags are the "
           "replay's one sample later: the "
           "sensor's discrete update reads the drive output of the previous step; a test "
           "asserts it).", ""]

    def fig(key, caption):
        if figs.get(key):
            md.extend([f"![{caption}]({figs[key].name})", ""])

    if any(t["table"] == 1 for t in ev["tests"]):
        md += ["## Table 1: detection times, basic against adaptive (15 kg cardboard box)", ""]
        md += table1(ev) + [""]
        md += ["## Table 2: axes that detect the collision", "",
               "Paper (Table 2; its cells are not legible in our copy of the text): the "
               "basic version detects with no more than two axes, the adaptive one with "
               "almost all joints, in some cases all of them.", ""]
        md += table2(ev) + [""]
    if any(t["table"] == 3 for t in ev["tests"]):
        md += ["## Table 3: detection times per material (adaptive sensor)", ""]
        md += table3(ev) + [""]
        md += ["## Table 4: axes that detect the collision per material (adaptive sensor)", ""]
        md += table4(ev) + [""]
    fig("detection_times", "detection times")
    fig("materials", "materials")
    onset = contact_onset_table(ev, results)
    if onset:
        md += ["## Contact force of the first 50 ms, per material", "",
               "The recorded runs (no reaction), from the onset (force above 1 N). The "
               "materials table, with the source of every constant, follows.", ""]
        md += onset + [""]
        fig("contact_onset", "contact force of the first 50 ms")
        md += material_table() + [""]
    md += ["## False alarms", ""]
    soak = ev.get("soak")
    if soak:
        m = soak.get("meta", {})
        md += [f"Soak: {soak['duration_s']:.0f} s simulated ({soak['cycles']:.0f} cycles of "
               f"{soak['period_s']:.2f} s) without contact, current noise, friction warm-up and "
               f"payload declared {m.get('payload_declared_kg', 0):.1f} kg for "
               f"{m.get('payload_true_kg', 0):.1f} kg carried "
               f"(scenario `{ev.get('soak_file', 'soak.toml')}`).", ""]
        for mode in SENSOR_MODES:
            x = soak.get(mode)
            if x and x["false_alarms"]:
                fa = x["false_alarms"]
                axes = sorted({a for f in fa for a in f["axes"]})
                md.append(f"- {mode}: {len(fa)} false alarms, first at {fa[0]['time']:.1f} s, "
                          f"axes {axes}")
            elif x:
                md.append(f"- {mode}: no false alarm")
        if soak.get("adaptive", {}).get("coll_bias"):
            cb = ", ".join(f"{v:.3f}" for v in soak["adaptive"]["coll_bias"])
            md.append(f"- adaptive: learned sensitivity applied at "
                      f"{soak['adaptive']['set_time']:.1f} s; Coll_bias at the end of the "
                      f"hour [{cb}] A (Coll_bias0 = 1 A)")
        md += envelope_standby_lines(ev)
        md.append("")
    md += false_alarm_table(ev) + [""]
    fig("soak", "soak")
    if ev.get("payload_left"):
        md += ["## Remark 1: a workpiece left in the gripper", "",
               "The payload grows by the workpiece's mass at the start of \"up from place\" "
               "in cycle 4 (after the learning); the internal model keeps the declared "
               "payload.", ""]
        md += payload_table(ev) + [""]
    if "electrode" in ev:
        e = ev["electrode"]
        md += ["## The stuck welding electrode", "",
               f"At the end of the weld dwell in cycle 4 ({e['attach_time_s']:.3f} s) a spring "
               f"of {e['spec']['stiffness_n_m']:.0f} N/m and {e['spec']['damping_n_s_m']:.0f} "
               f"N s/m ties the TCP to the weld point; it tears at "
               f"{e['spec']['break_force_n']:.0f} N.", ""]
        md += electrode_table(ev) + [""]
        fig("electrode", "electrode")
    if ev.get("gearbox"):
        g = ev["gearbox"]
        md += ["## Elastic gearboxes: the same hit, softer gearboxes", "",
               f"`{g['file']}` (recorded without reaction) with rigid joints and with elastic "
               f"joints: each joint's motor-side rotor tied to its link by the gearbox spring "
               f"and damper (`drake_plant/plant/elastic.py`), the stiffness of "
               f"`{g['stiffness_from']}` (reducer catalogue values, cited there) times the "
               f"factor, the damping times its square root (the same damping ratio). The "
               f"controller's internal model stays rigid.", ""]
        md += gearbox_table(ev) + [""]
    if ev.get("observer"):
        o = ev["observer"]
        thr = ", ".join(f"{v:.2f}" for v in o["threshold_nm"])
        md += ["## Baseline: generalised-momentum observer (De Luca and Mattone)", "",
               f"Fed by the controller's internal model (the same wrong masses, inertias, "
               f"friction and torque constants), gain K_O = 50 1/s; constant thresholds "
               f"{o['margin']:g} x the largest |r_i| of the soak: [{thr}] Nm.", ""]
        md += baseline_table(ev) + [""]
        md += extra_test_lines(ev)
        md += ["The observer reads what a drive has: the motor-side encoder position "
               "(quantised, `[drives] encoder_counts_per_rev`) and the drive's velocity "
               "estimate (backward difference through a first-order filter), never the "
               "plant's state, and the same noisy, quantised "
               "measured currents as the sensor; its thresholds come from the soak's "
               "program (the default pick-and-place cycle), applied unchanged to every "
               "other program.", ""]
    if any(t.get("sweep") for t in ev["tests"]):
        md += ["## Sensitivity: smallest contact force detected", "",
               "Each Table 1 / Table 3 test again with its linear moves slower (approach "
               "speed); the force is the largest ground-truth contact force from the onset "
               "to the detection sample (what the contact had reached when it was noticed). "
               "The smallest over the sweep is the smallest contact force detected.", ""]
        md += sensitivity_table(ev) + [""]
        fig("sensitivity", "sensitivity")
    if any(t.get("reaction_adaptive") for t in ev["tests"]):
        md += ["## Reaction: peak contact force, stop against no reaction", ""]
        md += reaction_table(ev) + [""]
        fig("reaction", "reaction")
    md += ["## Regenerate", "", f"`{ev['command']}` (two worker processes; progress on "
           "stderr). Each scenario is in the folder; the plan, the paper's numbers and the "
           "electrode, payload and observer settings are in its `evaluation.toml`.", ""]
    problems = all_detected_no_false_alarm(ev)
    md += ["## Checks", ""]
    md += (["Every collision detected by both sensors; no false alarm of the adaptive sensor."]
           if not problems else [f"- {p}" for p in problems])
    md.append("")
    path = out / "report.md"
    path.write_text("\n".join(md))
    return path


def write_json(path: Path, ev: dict) -> None:
    """``evaluation.json``."""
    from vcs_fmu.results import json_default

    path.write_text(json.dumps(ev, indent=1, default=json_default) + "\n")
