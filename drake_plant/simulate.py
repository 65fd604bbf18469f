"""``vcs simulate``: run a scenario on the Drake testbed with the sensor in the loop.

:func:`simulate_scenario` is the one call behind the command: it loads and
validates the scenario, builds the testbed with the chosen sensor, runs it,
scores the sensor against Drake's contact results and writes, into the
output folder (whole or not at all: written into a temporary sibling and
renamed into place at the end, :func:`vcs_fmu.outputs.atomic_output_dir`, so
an interrupt leaves nothing or the earlier result):

- ``result.json`` (scenario, sensor, dt, duration, collisions,
  false_alarms, adaptation, ``validity``: whether the run did what its scenario
  says, :mod:`drake_plant.validity`; plus a ``testbed`` record: arm, controller
  design, reaction, simulation speed);
- ``trace.csv``: time and, per joint, every current (measured, model,
  command, motor), position and reference, every sensor signal, and the
  contact force per obstacle (readable by ``vcs replay``);
- ``joint<i>.png``: |R| against the applied threshold with the joint states
  as background bands, events marked; ``contact_force.png``: contact force
  per obstacle and the unfiltered residue; each the whole run (up to a little
  after the last event) and a zoom on every collision
  (:mod:`vcs_fmu.plots`, :mod:`drake_plant.plots`);
- with ``html=True``, ``replay.html``: a self-contained Meshcat replay page.
"""

from __future__ import annotations

import contextlib
import math
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from drake_plant.plant.arm import ArmFileNote
from drake_plant.scenario import Scenario, load_scenario
from drake_plant.sensors import default_sensor_kind
from drake_plant.testbed import (
    RunResult,
    Testbed,
    adaptation_summary,
    build_testbed,
    cycle_reference,
    load_arm,
    run_testbed,
    sensor_params,
)
from vcs_fmu.drake.factory import make_sensor_system
from vcs_fmu.outputs import OutputError, atomic_output_dir
from vcs_fmu.progress import SimulatedTimeProgress

#: Exit code of ``vcs simulate --strict`` for a run that is not valid.
EXIT_INVALID = 3

__all__ = ["EXIT_INVALID", "cli_simulate", "make_result", "run_validity", "simulate_scenario",
           "summary", "trace_columns", "write_outputs", "write_plots", "write_trace_csv"]


def simulate_scenario(scenario: str | Path | Scenario, sensor: str | None = None,
                      out_dir: str | Path | None = None, html: bool = False,
                      quiet: bool = True, plots: bool = True, write_trace: bool = True,
                      overrides: dict[str, dict[str, Any]] | None = None):
    """Run one scenario and write its outputs.

    Parameters
    ----------
    scenario : path or Scenario
        The scenario file (or an already loaded one).
    sensor : {"c", "python", "fmu", "none"}, optional
        Which sensor implementation runs in the loop (:data:`~vcs_fmu.drake.factory.SENSOR_KINDS`);
        default :func:`~drake_plant.sensors.default_sensor_kind`, the C core.
    out_dir : path, optional
        Output folder (default ``out/<scenario name>``); None with
        ``write_trace=False`` and ``plots=False`` writes nothing.
    html : bool
        Also write ``replay.html`` (Meshcat).
    quiet : bool
        No progress display.
    plots, write_trace : bool
        Write the PNGs / ``trace.csv``.
    overrides : dict, optional
        ``{section: {key: value}}`` applied after loading (tests use it to
        shorten runs), e.g. ``{"run": {"cycles": 1.0}}``.

    Returns
    -------
    result : dict
        The content of ``result.json``.
    run : RunResult
    testbed : Testbed

    Examples
    --------
    >>> from drake_plant.simulate import simulate_scenario
    >>> result, run, testbed = simulate_scenario("scenarios/quick_box.toml", plots=False,
    ...                                          write_trace=False)
    >>> [(c["obstacle"], c["detected"], c["axes_detected"]) for c in result["collisions"]]
    [('cardboard_box', True, [1, 2, 3])]

    ``examples/first_simulation.py`` writes the outputs too (the site's examples gallery).
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if sensor is None:
        sensor = default_sensor_kind()
    for section, values in (overrides or {}).items():
        getattr(sc, section).update(values)
    if out_dir is None and (plots or write_trace or html):
        out_dir = Path("out") / sc.name
    # Checked and opened before the run (a bad folder fails in a second, not after it);
    # filled after it and renamed into place only when complete.
    folder = (atomic_output_dir(out_dir) if out_dir is not None
              else contextlib.nullcontext(None))
    with folder as tmp:
        dt = sc.run.time_step_s
        arm = load_arm(sc)
        ref = cycle_reference(sc, arm, dt)
        n = arm.plant.num_velocities()
        params = sensor_params(sc, n, dt, ref.period_s)
        sensor_system = make_sensor_system(sensor, params)
        meshcat = None
        if html:
            from pydrake.geometry import Meshcat

            meshcat = Meshcat()
        tb = build_testbed(sc, sensor_system, meshcat=meshcat, arm=arm, reference=ref)
        progress = SimulatedTimeProgress(not quiet)
        res = run_testbed(tb, progress=progress)
        progress.done()
        result = make_result(tb, res, sensor, params)
        if tmp is not None:
            write_outputs(tmp, tb, res, result, write_trace=write_trace, plots=plots,
                          html_page=meshcat.StaticHtml() if html else None)
    return result, res, tb


def _adaptation_with_reason(tb: Testbed, res: RunResult, params) -> dict:
    """``adaptation`` of result.json, with when the Set service applied and why."""
    from vcs_fmu.results import set_reason

    ad = adaptation_summary(tb, res)
    if params is not None and ad["requested"]:
        ad.update(set_reason(params, ad["request_time"], ad["set_time"]))
    return ad


def write_outputs(out: Path, tb: Testbed, res: RunResult, result: dict, write_trace: bool = True,
                  plots: bool = True, html_page: str | None = None) -> list[Path]:
    """Write ``result.json`` and, as asked, ``trace.csv``, the PNGs and ``replay.html``
    into the folder ``out`` (which exists); return the paths written.

    With a spare core, a forked child writes ``trace.csv`` and the first joints'
    plots while this process draws the others (:func:`vcs_fmu.outputs.alongside`;
    the files are the same either way)."""
    from vcs_fmu.outputs import alongside, spare_cores
    from vcs_fmu.results import write_result

    paths = [out / "result.json"]
    write_result(paths[0], result)
    n_plots = tb.n_joints if plots and "residue" in res.signals else 0
    side = spare_cores() > 0 and (write_trace or n_plots) and plots
    # The child's share: the trace (about 2.5 figures' worth of time) and the first
    # joints' figures, so that both halves take about as long.
    k = (max(0, min(n_plots, round((n_plots + 1 - (2.5 if write_trace else 0)) / 2)))
         if side else 0)
    child_paths = ([out / "trace.csv"] if write_trace else []) + [
        out / f"joint{i + 1}.png" for i in range(k)]

    def child_work() -> None:
        if write_trace:
            write_trace_csv(out / "trace.csv", tb, res)
        if k:
            write_plots(out, tb, res, result, joints=range(k), contact=False)

    with alongside(child_work, enabled=bool(side)):
        if plots:
            mine = write_plots(out, tb, res, result, joints=range(k, n_plots))
    paths += child_paths
    if plots:
        paths += mine
    if html_page is not None:
        paths.append(out / "replay.html")
        paths[-1].write_text(html_page)
    return paths


def _envelope_record(sig: dict, params) -> dict | None:
    """The ``envelope`` record of ``result.json`` (:class:`vcs_fmu.results.EnvelopeLog`)."""
    from vcs_fmu.results import EnvelopeLog

    on = params is not None and params.cycle_envelope and "envelope_standby" in sig
    log = EnvelopeLog(bool(on))
    if on:
        log.add(sig["time"], sig["envelope_standby"], sig["envelope_collision"] > 0.5,
                np.asarray(sig["envelope_armed"]) > 0.5 if "envelope_armed" in sig else None)
    return log.record()


def _coverage_record(sig: dict, params) -> dict | None:
    """The ``coverage`` record of ``result.json`` (:class:`vcs_fmu.results.CoverageLog`)."""
    from vcs_fmu.results import CoverageLog

    if params is None or "joint_state" not in sig or "envelope_tested" not in sig:
        return None
    log = CoverageLog(params.n_joints, params.startup_hold_s)
    log.add(sig["time"], np.rint(sig["joint_state"]), sig["input_fault"] > 0.5,
            sig["envelope_tested"] > 0.5, np.asarray(sig["envelope_armed"]) > 0.5)
    return log.record()


def run_validity(tb: Testbed, res: RunResult, adaptation: dict) -> dict:
    """The ``validity`` record of a run (:mod:`drake_plant.validity`)."""
    from drake_plant.validity import (
        check_testbed_run,
        learning_check,
        normal_running,
        planned_contacts,
        scale_check,
        validity_record,
    )

    sig = res.signals
    contacts = list(res.collisions) + list(res.extra.get("touches", []))
    checks = check_testbed_run(tb, sig["time"], sig, contacts, planned_contacts(tb),
                               res.collisions, res.false_alarms)
    settings = tb.drives_system.settings
    noise = np.asarray(settings.noise_rms_a) + np.asarray(settings.quantization_a)
    n = tb.n_joints
    stop = next(c for c in checks if c["name"] == "cycles")["stopped_at_s"]
    checks.append(scale_check(sig["measured_current"][:, :n], sig["model_current"][:, :n],
                              noise, tb.joint_names, normal_running(tb, sig)))
    checks.append(learning_check(
        adaptation.get("requested", False), adaptation.get("set_time"),
        adaptation.get("coll_bias"), sig["measured_current"][:, :n], noise, tb.joint_names,
        model_current=sig["model_current"][:, :n], program_stop_s=stop))
    return validity_record(checks)


def _cannot_see_record(sig: dict) -> dict:
    """``cannot_see`` of ``result.json``: the joints whose sensor said it cannot see, and
    from when (:class:`vcs_fmu.results.CannotSeeLog`)."""
    from vcs_fmu.results import CannotSeeLog

    log = CannotSeeLog()
    if "cannot_see" in sig:
        log.add(sig["time"], sig["cannot_see"] > 0.5)
    return log.record()


def make_result(tb: Testbed, res: RunResult, sensor: str, params) -> dict:
    """The ``result.json`` dict of a run (the common fields, ``validity`` and a ``testbed``
    record)."""
    sig = res.signals
    adaptation = _adaptation_with_reason(tb, res, params)
    peak = {name: float(np.max(sig["contact_force"][:, i])) if len(sig["time"]) else 0.0
            for i, name in enumerate(res.obstacle_names)}
    first_det = None
    if "collision_any" in sig:
        on = np.flatnonzero(sig["collision_any"] > 0.5)
        first_det = float(sig["time"][on[0]]) if on.size else None
    return {
        "scenario": tb.scenario.name,
        "scenario_file": str(tb.scenario.path),
        "sensor": sensor,
        "dt": tb.dt,
        "duration": tb.duration_s,
        "collisions": res.collisions,
        "false_alarms": res.false_alarms,
        "adaptation": adaptation,
        "validity": run_validity(tb, res, adaptation),
        "envelope": _envelope_record(sig, params),
        "cannot_see": _cannot_see_record(sig),
        "coverage": _coverage_record(sig, params),
        "sensor_params": params.to_dict() if params is not None else None,
        "testbed": {
            "arm_file": str(tb.scenario.arm_path),
            "joints": tb.joint_names,
            "cycle_period_s": tb.reference.period_s,
            "cycles": tb.duration_s / tb.reference.period_s,
            "reaction": tb.scenario.reaction.mode,
            "first_collision_any_time": first_det,
            "peak_contact_force_by_obstacle": peak,
            "touches_below_min_collision_force": res.extra.get("touches", []),
            "obstacle_placement_time": {p.spec.name: p.place_time_s for p in tb.placed},
            "obstacle_sleep_wake": res.extra.get("sleep_wake", []),
            "brakes": res.extra.get("brakes"),
            "payload_true_kg": tb.model.payload_true_kg,
            "payload_declared_kg": tb.model.payload_declared_kg,
            "controller": [
                {"joint": i + 1, "kp_a_rad": d.kp_a_rad, "ki_a_rad_s": d.ki_a_rad_s,
                 "kd_a_s_rad": d.kd_a_s_rad, "inertia_kg_m2": d.inertia_kg_m2,
                 "crossover_hz": d.crossover_hz, "phase_margin_deg": d.phase_margin_deg,
                 "gain_margin_db": d.gain_margin_db,
                 "gain_reduction_margin_db": d.gain_reduction_margin_db,
                 "closed_loop_bandwidth_hz": d.bandwidth_hz}
                for i, d in enumerate(tb.designs)],
            "max_abs_residue_a": (np.max(np.abs(sig["measured_current"] - sig["model_current"]),
                                         axis=0).tolist() if len(sig["time"]) else []),
            "wall_time_s": res.wall_time_s,
            "sim_seconds_per_wall_second": (tb.duration_s / res.wall_time_s
                                            if res.wall_time_s > 0 else None),
            "sensor_params": params.to_dict() if params is not None else None,
        },
    }


def trace_columns(tb: Testbed, res: RunResult) -> tuple[list[str], np.ndarray]:
    """Column names and data of ``trace.csv`` (time first)."""
    sig = res.signals
    n = tb.n_joints
    names = ["time"]
    cols = [sig["time"][:, None]]
    per_joint = ("measured_current", "model_current", "command_current", "motor_current",
                 "position", "reference_position", "residue", "threshold", "threshold_ident",
                 "model_error",
                 "coll_bias", "collision", "joint_state", "input_fault", "envelope_collision",
                 "envelope_tested")
    for key in per_joint:
        if key in sig:
            names += [f"{key}_{i + 1}" for i in range(n)]
            cols.append(sig[key][:, :n])
    for key in ("collision_any", "adapt_request", "adapt_state", "envelope_standby",
                "envelope_armed", "path_rate"):
        if key in sig:
            names.append(key)
            cols.append(np.reshape(sig[key], (-1, 1)))
    for i, name in enumerate(res.obstacle_names):
        names.append(f"contact_force_{name}")
        cols.append(sig["contact_force"][:, i:i + 1])
    if res.obstacle_names:
        names.append("contact")
        thr = tb.scenario.run.contact_threshold_n
        cols.append((sig["contact_force"].max(axis=1, keepdims=True) > thr).astype(float))
    return names, np.hstack(cols)


def write_trace_csv(path: Path, tb: Testbed, res: RunResult, rows_per_block: int = 4096) -> None:
    """Write every logged signal to a CSV file (header line, then ``%.7g`` values:
    :func:`vcs_fmu.tracefile.write_csv`, the file ``numpy.savetxt`` writes)."""
    from vcs_fmu.tracefile import write_csv

    names, data = trace_columns(tb, res)
    write_csv(path, names, data, "%.7g", rows_per_block)


def write_plots(out: Path, tb: Testbed, res: RunResult, result: dict,
                joints: range | None = None, contact: bool = True) -> list[Path]:
    """Per-joint sensor plots (``joints``, 0-based; default all) and the contact-force
    plot (``contact``) (:mod:`vcs_fmu.plots`, :mod:`drake_plant.plots`); their paths."""
    from drake_plant.plots import plot_contact_force
    from vcs_fmu.plots import plot_joints

    sig = res.signals
    paths = []
    if "residue" in sig:
        paths += plot_joints(out, sig, result, tb.scenario.name, tb.duration_s, joints=joints)
    if contact:
        paths.append(plot_contact_force(out, sig, result, res.obstacle_names,
                                        tb.scenario.name, tb.duration_s))
    return paths


def summary(result: dict) -> list[str]:
    """Human summary lines (the sensor's, then the testbed's)."""
    from vcs_fmu.results import summary_lines

    lines = summary_lines(result, action="simulated")
    if result.get("validity"):
        lines.insert(0, f"validity: {result['validity']['verdict']}")
    tbr = result["testbed"]
    peaks = ", ".join(f"{k} {v:.0f} N" for k, v in tbr["peak_contact_force_by_obstacle"].items())
    for t in tbr.get("touches_below_min_collision_force", []):
        how = (f"detected after {t['detection_delay'] * 1e3:.0f} ms by axes "
               f"{t['axes_detected']}" if t.get("detected") else "not flagged")
        lines.append(f"  touch of {t['obstacle']} at {t['onset_time']:.3f} s (peak "
                     f"{t['peak_contact_force']:.0f} N, under the collision force): {how}")
    lines.append(f"  reaction: {tbr['reaction']}; peak contact force: {peaks or 'no obstacles'}")
    ctl = tbr["controller"]

    def span(key, fmt):
        vals = [c[key] for c in ctl]
        return f"{min(vals):{fmt}}-{max(vals):{fmt}}"

    lines.append(f"  controller (python-control, linearised joints): crossover "
                 f"{span('crossover_hz', '.1f')} Hz, phase margin "
                 f"{span('phase_margin_deg', '.0f')} deg, closed-loop bandwidth "
                 f"{span('closed_loop_bandwidth_hz', '.0f')} Hz")
    def db_range(key):
        vals = sorted({round(abs(c[key])) for c in ctl if math.isfinite(c[key])})
        return None if not vals else f"{vals[0]}" if len(vals) == 1 else f"{vals[0]}-{vals[-1]}"

    up, down = db_range("gain_margin_db"), db_range("gain_reduction_margin_db")
    if up and down:
        lines.append(f"  gain margin {up} dB; the loop is conditionally stable (integral "
                     f"action on a 1/s joint): a gain {down} dB lower would destabilise it too")
    elif up:
        lines.append(f"  gain margin {up} dB")
    if tbr["sim_seconds_per_wall_second"]:
        lines.append(f"  {tbr['cycles']:.1f} cycles of {tbr['cycle_period_s']:.2f} s; "
                     f"{tbr['sim_seconds_per_wall_second']:.1f} simulated s per wall s")
    return lines


def _show_notes(caught: list) -> None:
    """The arm file's notes once each, as ``note:`` lines; other warnings as Python shows
    them."""
    seen = set()
    for w in caught:
        if issubclass(w.category, ArmFileNote):
            text = str(w.message)
            if text not in seen:
                seen.add(text)
                print(f"vcs simulate: note: {text}", file=sys.stderr)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def cli_simulate(args) -> int:
    """Entry of ``vcs simulate`` (registered by :mod:`drake_plant.cli`); returns the exit code."""
    sc = load_scenario(args.scenario)
    out = Path(args.out) if args.out else Path("out") / sc.name
    sensor = getattr(args, "sensor", None)
    if sensor is None:
        sensor = default_sensor_kind()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ArmFileNote)
            result, _res, _tb = simulate_scenario(sc, sensor=sensor, out_dir=out,
                                                  html=getattr(args, "html", False),
                                                  quiet=getattr(args, "quiet", False))
    except OutputError as exc:
        print(f"vcs simulate: error: {exc}", file=sys.stderr)
        return 2
    finally:
        _show_notes(caught)
    for line in summary(result):
        print(line)
    print(f"  outputs in {out}/ (result.json, trace.csv, *.png"
          f"{', replay.html' if getattr(args, 'html', False) else ''})")
    if getattr(args, "strict", False) and not result["validity"]["valid"]:
        print(f"vcs simulate: error: the run is invalid (--strict): "
              f"{result['validity']['verdict']}", file=sys.stderr)
        return EXIT_INVALID
    return 0
