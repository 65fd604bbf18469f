"""``vcs evaluate``: the paper's experiments on the testbed, a soak and a baseline.

:func:`evaluate` runs a folder of scenarios and writes a report
(``report.md``, PNGs, ``evaluation.json`` and one ``result.json`` per run)
with tables shaped like Tables 1 to 4 of Indri, Trapani, Lazzero, Sensors
2017, 17, 1148 (Section 6), the paper's numbers beside ours.

The folder's ``evaluation.toml`` (optional) is the plan: which scenarios are
the paper's Table 1/2 tests (linear moves against the 15 kg cardboard box) and
Table 3/4 tests (vertical move into stacks of three materials), with the
paper's values; the false-alarm soak; the workpiece left in the gripper
(Remark 1); the stuck welding electrode; the observer's settings and the
approach-speed sweep. Without it every scenario in the folder is a collision
test.

How each number is obtained
---------------------------
- Every scenario is simulated once with the reaction off and no sensor in the
  loop (a sensor without a reaction does not act on the plant); the two
  recorded currents are replayed through the *basic* sensor (no adaptation
  request: Coll_bias0 throughout, Remark 3) and the *adaptive* sensor (the
  scenario's request: three learning cycles, then Set and Adapt) and the
  *envelope* sensor (beyond the paper: the adaptive sensor with
  ``cycle_envelope=True``; all three in ``drake_plant.sensors.SENSOR_MODES``), and the
  recorded positions, velocities and currents through the momentum observer
  (:mod:`drake_plant.evaluation.momentum_observer`) fed by the controller's own wrong
  internal model. Scoring is :func:`vcs_fmu.results.score_detections`
  against Drake's contact forces; detection time (DT) = detection delay after
  the contact onset; a test's DT is its first contact's.
- The observer's constant thresholds are ``margin`` times the largest |r_i|
  of the soak (as low as the soak allows without a false alarm); its
  false alarms on the soak are zero by construction, those on every other run
  are counted.
- Sensitivity: each table test again with its linear moves slower; the
  contact force at the detection sample is what the sensor needed.
- Reaction: each table test once more with the sensor in the loop and the
  scenario's reaction (stop), adaptive and basic: peak contact force against
  the recording without reaction.

The simulations and replays are tasks on Dask
(:class:`~drake_plant.evaluation.engine.Engine`, the engine of ``vcs
campaign``): a local cluster of two single-threaded worker processes by
default, or any scheduler (``--scheduler``; its workers then need the output
folder on a shared file system, as the tasks write the per-run
``result.json`` files and the soak's arrays there). Progress lines go to
stderr.
"""

from __future__ import annotations

import subprocess
import time as wall
from pathlib import Path
from typing import Any

import numpy as np

from drake_plant.evaluation import report
from drake_plant.evaluation.engine import Engine, log
from drake_plant.evaluation.plan import load_plan
from drake_plant.evaluation.tasks import (
    SENSOR_MODES,
    force_until,
    task_collision,
    task_electrode,
    task_gearbox,
    task_payload,
    task_reaction,
    task_soak_observer,
    task_soak_record,
    task_soak_sensor,
    task_sweep,
)
from drake_plant.sensors import replay_kind
from vcs_fmu.results import score_detections

__all__ = ["assemble", "cli_evaluate", "code_version", "evaluate", "run_tasks"]


# -- the whole evaluation -------------------------------------------------------------
def evaluate(folder: str | Path, out_dir: str | Path = "out/report", sensor: str = "python",
             workers: int | None = 2, reduced: bool = False,
             soak_duration_s: float | None = None, sweep: bool = True, reaction: bool = True,
             scheduler: str | None = None) -> dict:
    """Run the plan of a folder and write the report.

    Parameters
    ----------
    folder : path
        Scenario files and, optionally, ``evaluation.toml``.
    out_dir : path
        Where ``report.md``, the PNGs, ``evaluation.json`` and ``runs/`` go.
    sensor : {"python", "c", "fmu"}
        The sensor of the in-loop runs, as ``vcs simulate --sensor``; the
        replays run the reference for "python", else the C core (the FMU's
        code: :func:`drake_plant.sensors.replay_kind`).
    workers : int, optional
        Worker processes of the local Dask cluster (default 2; None: one per
        core; 1 runs in this process).
    reduced : bool
        The reduced set of ``make test``: the first Table 1 test, the first
        Table 3 test, the electrode and the largest payload error, a soak of
        ``soak_duration_s`` (default 120 s), no sweep and no reaction runs.
    soak_duration_s : float, optional
        Shortens the soak (default: the scenario's hour).
    sweep, reaction : bool
        Run the approach-speed sweep / the in-loop reaction runs.
    scheduler : str, optional
        Address of a running Dask scheduler to run the tasks on instead.

    Returns
    -------
    dict
        What ``evaluation.json`` holds.
    """
    replay_kind(sensor)                      # an unknown name fails here, before any run
    t_start = wall.perf_counter()
    plan = load_plan(Path(folder))
    folder = plan["folder"]
    out = Path(out_dir)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    gain = float(plan["observer"].get("gain_1_s", 50.0))
    margin = float(plan["observer"].get("margin", 1.1))
    scales = [s for s in plan["evaluation"].get("speed_scales", [1.0, 0.5, 0.25]) if s != 1.0]
    tests = ([dict(t, table=1) for t in plan["table1"]] + [dict(t, table=3) for t in plan["table3"]]
             + [dict(t, table=0) for t in plan["extra"]])
    payload = plan["payload_left"]
    added = list(payload["added_kg"]) if payload else []
    if reduced:
        tests = ([dict(plan["table1"][0], table=1)] if plan["table1"] else []) + \
                ([dict(plan["table3"][0], table=3)] if plan["table3"] else [])
        if not tests:
            tests = [dict(t, table=0) for t in plan["extra"][:2]]
        added = added[-1:]
        sweep = False
        reaction = False
        if soak_duration_s is None:
            soak_duration_s = 120.0
    if soak_duration_s is None and plan["soak"]:
        soak_duration_s = plan["soak"].get("duration_s")

    tasks: list[tuple[str, Any, tuple]] = []
    npz = str((out / "runs" / "soak_record.npz").resolve())
    if plan["soak"]:
        soak_path = str(folder / plan["soak"]["file"])
        tasks.append(("soak: record", task_soak_record, (soak_path, npz, soak_duration_s)))
    for t in tests:
        p = str(folder / t["file"])
        tasks.append((f"test {t['file']}", task_collision, (p, sensor, gain, str(out))))
    if plan["electrode"]:
        tasks.append(("electrode", task_electrode, (str(folder / plan["electrode"]["file"]),
                                                    sensor, gain, dict(plan["electrode"]))))
    for kg in added:
        tasks.append((f"payload +{kg:g} kg", task_payload,
                      (str(folder / payload["file"]), sensor, gain,
                       int(payload.get("cycle", 4)), payload["segment"], float(kg))))
    gearbox = plan.get("gearbox")
    if gearbox and not reduced:
        for scale in gearbox["scales"]:
            tasks.append((f"gearbox x{scale:g}", task_gearbox,
                          (str(folder / gearbox["file"]), sensor, gain, scale,
                           str(gearbox["stiffness_from"]))))
    for t in tests:
        if t["table"] == 0:
            continue
        p = str(folder / t["file"])
        if reaction:
            for adaptive in (True, False):
                tasks.append((f"reaction {t['file']} {'adaptive' if adaptive else 'basic'}",
                              task_reaction, (p, sensor, adaptive)))
        if sweep:
            for s in scales:
                tasks.append((f"sweep {t['file']} x{s:g}", task_sweep, (p, sensor, s, gain)))

    def follow_ups(key: str) -> list[tuple[str, Any, tuple]]:
        """Tasks that need a finished one: the soak's replays need its recording."""
        if key == "soak: record" and plan["soak"]:
            return [("soak: observer", task_soak_observer, (soak_path, npz, gain)),
                    *((f"soak: {mode} sensor", task_soak_sensor,
                       (soak_path, npz, sensor, mode)) for mode in SENSOR_MODES)]
        return []

    results = run_tasks(tasks, follow_ups, workers=workers, scheduler=scheduler,
                        title=f"vcs evaluate: {folder} -> {out}")
    Path(npz).unlink(missing_ok=True)

    ev = assemble(plan, tests, results, margin, sensor)
    ev["wall_time_s"] = wall.perf_counter() - t_start
    ev["command"] = ("vcs evaluate " + str(folder) + f" --out {out}"
                     + (f" --sensor {sensor}" if sensor != "python" else ""))
    ev["reduced"] = reduced
    ev["code_version"] = code_version()
    report.write_report(ev, results, out)
    return ev


def run_tasks(tasks: list[tuple[str, Any, tuple]], follow_ups=None, workers: int | None = 2,
              scheduler: str | None = None, title: str = "tasks") -> dict[str, Any]:
    """Run ``(key, fn, args)`` tasks on the engine, in their order; results by key.

    ``follow_ups(key)`` (optional) returns tasks to add when ``key`` has
    finished; they go before those still waiting. A task that raised (or
    whose worker died too often) stops the batch with its exception.
    """
    t0 = wall.perf_counter()
    total = len(tasks)
    results: dict[str, Any] = {}
    with Engine(workers=workers, scheduler=scheduler) as engine:
        log(f"{title} ({total} tasks {engine.describe()})")
        if engine.dashboard_link:
            log(f"  Dask dashboard: {engine.dashboard_link}")
        for i, (key, fn, args) in enumerate(tasks):
            engine.submit(key, fn, *args, priority=-i)
        for key, res in engine.completed():
            if isinstance(res, BaseException):
                log(f"[{wall.perf_counter() - t0:6.0f} s] {key} failed: {res!r}")
                raise res
            results[key] = res
            log(f"[{wall.perf_counter() - t0:6.0f} s] {len(results)}/{total} tasks done ({key}), "
                f"{engine.running()} running")
            for k2, fn, args in (follow_ups(key) if follow_ups else []):
                total += 1
                engine.submit(k2, fn, *args, priority=1)
    return results


def code_version() -> str:
    """``git describe`` of the checkout the evaluation ran from ("+dirty" if changed)."""
    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty=+dirty"], cwd=root,
                             capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def _observer_scoring(residual, time, events, thr, force=None, window_s=0.5):
    flags = np.abs(residual) > thr
    cols, fas = score_detections(time, flags, events, window_s=window_s)
    if force is not None:
        for c in cols:
            c["force_at_detection_n"] = (force_until(time, force, c["onset_time"],
                                                     c["detection_time"])
                                         if c["detected"] else None)
    return cols, fas


def assemble(plan: dict, tests: list[dict], results: dict, margin: float, sensor: str) -> dict:
    """The JSON-able evaluation: every table's rows from the task results."""
    ev: dict[str, Any] = {"title": plan["evaluation"].get("title", "Evaluation"),
                          "sensor": sensor, "tests": [], "observer": {}}
    thr = None
    if "soak: observer" in results:
        so = results["soak: observer"]
        thr = margin * np.asarray(so["max_abs_residual_nm"])
        ev["observer"] = {"margin": margin, "threshold_nm": thr.tolist(),
                          "soak_max_abs_residual_nm": so["max_abs_residual_nm"]}
    for t in tests:
        r = results.get(f"test {t['file']}")
        if r is None:
            continue
        row = {k: v for k, v in t.items()}
        row.update({m: r[m] for m in SENSOR_MODES})
        row.update(name=r["name"], description=r.get("description", ""), events=r["events"],
                   peak_force_none_n=r["peak_force_none_n"], duration_s=r["duration_s"])
        if thr is not None:
            cols, fas = _observer_scoring(r["observer_residual"], r["time"], r["events"], thr,
                                          r["force"])
            row["observer"] = {"collisions": cols, "false_alarms": fas}
        for adaptive in (True, False):
            rr = results.get(f"reaction {t['file']} {'adaptive' if adaptive else 'basic'}")
            if rr is not None:
                row["reaction_" + ("adaptive" if adaptive else "basic")] = rr
        row["sweep"] = []
        for k in sorted(k for k in results if k.startswith(f"sweep {t['file']} ")):
            x = results[k]
            sw = {key: x[key] for key in ("name", "scale", "speed_m_s", *SENSOR_MODES,
                                          "events")}
            if thr is not None:
                cols, fas = _observer_scoring(x["observer_residual"], x["time"], x["events"],
                                              thr, x["force"])
                sw["observer"] = {"collisions": cols, "false_alarms": fas}
            row["sweep"].append(sw)
        ev["tests"].append(row)
    if "soak: record" in results:
        sr = results["soak: record"]
        ev["soak"] = {"duration_s": sr["duration_s"], "period_s": sr["period_s"],
                      "cycles": sr["duration_s"] / sr["period_s"], "meta": sr["meta"],
                      "record_wall_s": sr["wall_s"]}
        for mode in SENSOR_MODES:
            key = f"soak: {mode} sensor"
            if key in results:
                x = results[key]
                ev["soak"][mode] = {"false_alarms": x["false_alarms"], "set_time": x["set_time"],
                                    "coll_bias": x["coll_bias"],
                                    "envelope_standby": x.get("envelope_standby")}
        if "soak: observer" in results:
            ev["soak"]["observer"] = {"false_alarms": [], "note": "thresholds set from this run"}
    pay = []
    for k in sorted((k for k in results if k.startswith("payload +")),
                    key=lambda k: results[k]["added_kg"]):
        x = results[k]
        row = {"added_kg": x["added_kg"], "time_s": x["time_s"], "meta": x["meta"],
               **{m: x[m] for m in SENSOR_MODES}}
        if thr is not None:
            cols, fas = _observer_scoring(x["observer_residual"], x["time"], x["events"], thr)
            row["observer"] = {"collisions": cols, "false_alarms": fas}
        pay.append(row)
    ev["payload_left"] = pay
    gb = []
    for k in sorted((k for k in results if k.startswith("gearbox x")),
                    key=lambda k: (results[k]["scale"] != 0.0, -results[k]["scale"])):
        x = results[k]
        row = {key: x[key] for key in ("name", "scale", "gear_stiffness_nm_rad",
                                       "gear_damping_nm_s_rad", "events", "impact_peak_n",
                                       "impact_window_s", "peak_force_n", *SENSOR_MODES)}
        if thr is not None:
            cols, fas = _observer_scoring(x["observer_residual"], x["time"], x["events"], thr,
                                          x["force"])
            row["observer"] = {"collisions": cols, "false_alarms": fas}
        gb.append(row)
    if gb:
        ev["gearbox"] = {"file": plan["gearbox"]["file"],
                         "stiffness_from": Path(plan["gearbox"]["stiffness_from"]).name,
                         "rows": gb}
    if "electrode" in results:
        x = results["electrode"]
        row = {k: x[k] for k in ("attach_time_s", "spec", "events", "meta", *SENSOR_MODES,
                                 "stop_peak_force_n", "none_peak_force_n", "stop_collisions")}
        for k in ("stop_envelope_peak_force_n", "stop_envelope_collisions"):
            if k in x:
                row[k] = x[k]
        if thr is not None:
            cols, fas = _observer_scoring(x["observer_residual"], x["time"], x["events"], thr,
                                          x["force"])
            row["observer"] = {"collisions": cols, "false_alarms": fas}
        ev["electrode"] = row
    return ev


def cli_evaluate(args) -> int:
    """Entry of ``vcs evaluate FOLDER [--out DIR] [--sensor python|c|fmu]``."""
    out = Path(args.out) if getattr(args, "out", None) else Path("out/report")
    ev = evaluate(args.folder, out, sensor=getattr(args, "sensor", "python"),
                  workers=getattr(args, "workers", None),
                  scheduler=getattr(args, "scheduler", None))

    for line in report.summary_lines(ev):
        print(line)
    print(f"  report: {out / 'report.md'} ({ev['wall_time_s'] / 60:.1f} min)")
    return 0
