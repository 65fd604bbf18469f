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
  scenario's request: three learning cycles, then Set and Adapt), and the
  recorded positions, velocities and currents through the momentum observer
  (:mod:`drake_plant.momentum_observer`) fed by the controller's own wrong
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

Two worker processes run the simulations and replays; progress lines go to
stderr.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import sys
import time as wall
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

PLAN_FILE = "evaluation.toml"
#: Keys allowed in the plan, per section.
_PLAN_KEYS = {
    "evaluation": {"title", "speed_scales"},
    "table1": {"file", "label", "paper_dt_adapt_s", "paper_dt_basic_s", "paper_reduction_pct"},
    "table3": {"file", "label", "paper_dt_adapt_s", "paper_axes_adapt"},
    "soak": {"file", "duration_s"},
    "payload_left": {"file", "cycle", "segment", "added_kg"},
    "electrode": {"file", "cycle", "segment", "stiffness_n_m", "damping_n_s_m", "break_force_n"},
    "observer": {"gain_1_s", "margin"},
}
SOAK_CHUNK = 100_000


def log(msg: str) -> None:
    """One progress line on stderr."""
    print(msg, file=sys.stderr, flush=True)


# -- the plan -------------------------------------------------------------------
def load_plan(folder: Path) -> dict[str, Any]:
    """Read ``folder/evaluation.toml`` (or make a plan from the scenario files).

    Raises
    ------
    ValueError
        The folder does not exist or holds no scenario; an unknown key; a
        scenario named in the plan is missing.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder of scenario files")
    files = sorted(p.name for p in folder.glob("*.toml") if p.name != PLAN_FILE)
    if not files:
        raise ValueError(f"{folder}: no scenario files (*.toml)")
    plan: dict[str, Any] = {"evaluation": {}, "table1": [], "table3": [], "soak": None,
                            "payload_left": None, "electrode": None, "observer": {}}
    pf = folder / PLAN_FILE
    if pf.is_file():
        try:
            data = tomllib.loads(pf.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{pf}: not valid TOML: {exc}") from None
        for section, value in data.items():
            if section not in _PLAN_KEYS:
                raise ValueError(f"{pf}: [{section}]: unknown section "
                                 f"(known: {', '.join(sorted(_PLAN_KEYS))})")
            items = value if isinstance(value, list) else [value]
            for item in items:
                bad = sorted(set(item) - _PLAN_KEYS[section])
                if bad:
                    raise ValueError(f"{pf}: [{section}] {bad[0]}: unknown key "
                                     f"(known: {', '.join(sorted(_PLAN_KEYS[section]))})")
                if "file" in _PLAN_KEYS[section] and "file" not in item:
                    raise ValueError(f"{pf}: [{section}] file: required key missing")
                if "file" in item and item["file"] not in files:
                    raise ValueError(f"{pf}: [{section}] file: {item['file']!r} not in {folder}")
            plan[section] = value
    named = {t["file"] for t in plan["table1"] + plan["table3"]}
    for key in ("soak", "payload_left", "electrode"):
        if plan[key]:
            named.add(plan[key]["file"])
    plan["extra"] = [{"file": f, "label": Path(f).stem} for f in files if f not in named]
    plan["folder"] = folder
    return plan


# -- replays ----------------------------------------------------------------------
def make_sensor(params, kind: str):
    """The sensor for replays: the Python reference or the C core the FMU ships."""
    if kind == "python":
        from vcs_fmu import VirtualCollisionSensor

        return VirtualCollisionSensor(params)
    if kind == "fmu":
        from vcs_fmu.ccore import CSensor

        return CSensor(params)
    raise ValueError(f"--sensor: unknown sensor {kind!r} (python, fmu)")


def replay(rec, adaptive: bool, kind: str):
    """Replay a recording through the sensor; returns (trace, set_time_s)."""
    sensor = make_sensor(rec.params, kind)
    req = rec.adapt_request if adaptive else None
    trace = sensor.run(rec.measured_current, rec.model_current, req)
    return trace, sensor.set_time


def score(rec, collision: np.ndarray) -> tuple[list, list]:
    """Collisions and false alarms of per-joint flags against a recording's truth."""
    from vcs_fmu.results import score_detections

    return score_detections(rec.time, collision, rec.events, window_s=rec.window_s)


def force_at(rec, coll: dict) -> float | None:
    """Largest ground-truth force of a collision's source from its onset to its detection, N.

    The force the contact had reached when the detector noticed it: the
    smallest such force over an approach-speed sweep is the sensitivity.
    """
    if not coll["detected"] or coll["obstacle"] not in rec.force_names:
        return None
    return force_until(rec.time, rec.force[:, rec.force_names.index(coll["obstacle"])],
                       coll["onset_time"], coll["detection_time"])


def force_until(time: np.ndarray, force: np.ndarray, onset_s: float, detection_s: float) -> float:
    """max of ``force`` over [onset_s, detection_s] (samples of ``time``), N."""
    dt = float(time[1] - time[0])
    a = min(max(int(round((onset_s - time[0]) / dt)), 0), len(force) - 1)
    b = min(max(int(round((detection_s - time[0]) / dt)), a), len(force) - 1)
    return float(np.max(force[a:b + 1]))


def observer_residual(sc, rec, gain: float) -> np.ndarray:
    """Momentum-observer residual (T, n), Nm, of a recording, with the scenario's model."""
    from drake_plant.eval_runs import internal_model_of
    from drake_plant.momentum_observer import MomentumObserver

    m = internal_model_of(sc)

    def friction(qd):
        return m.coulomb_nm * np.tanh(qd / m.smoothing_rad_s) + m.viscous_nm_s * qd

    ob = MomentumObserver(m.plant, m.context, m.torque_constant_nm_a, friction=friction,
                          gain=gain)
    return ob.residual(rec.position, rec.velocity, rec.measured_current, rec.dt)


def _sensor_summary(rec, trace, set_time, mode: str) -> dict:
    cols, fas = score(rec, trace.collision)
    for c in cols:
        c["force_at_detection_n"] = force_at(rec, c)
    return {"mode": mode, "collisions": cols, "false_alarms": fas, "set_time": set_time,
            "coll_bias": trace.coll_bias[-1].tolist() if len(trace.time) else None}


def _result_json(out: Path, rec, summary: dict, sensor: str) -> None:
    from vcs_fmu.results import write_result

    write_result(out / "result.json", {
        "scenario": rec.name, "sensor": f"{sensor} ({summary['mode']}, replayed)",
        "dt": rec.dt, "duration": rec.duration_s, "collisions": summary["collisions"],
        "false_alarms": summary["false_alarms"],
        "adaptation": {"requested": summary["mode"] == "adaptive",
                       "set_time": summary.get("set_time"),
                       "coll_bias": summary.get("coll_bias")},
        # the parameters the replay ran with (make_sensor(rec.params, ...))
        "sensor_params": rec.params.to_dict()})


def _window(rec, trace, t_center: float, before_s: float = 0.3, after_s: float = 0.15) -> dict:
    k0 = max(0, int(round((t_center - before_s) / rec.dt)))
    k1 = min(len(rec.time), int(round((t_center + after_s) / rec.dt)))
    sl = slice(k0, k1)
    return {"t": (rec.time[sl] - t_center).tolist(),
            "residue": trace.residue[sl].tolist(), "threshold": trace.threshold[sl].tolist(),
            "measured": rec.measured_current[sl].tolist(),
            "force": rec.force[sl].max(axis=1).tolist() if rec.force.shape[1] else []}


# -- tasks (run in worker processes) ----------------------------------------------------
def task_collision(path: str, sensor: str, gain: float, out: str) -> dict:
    """A collision test: record, replay basic and adaptive, observer residual."""
    from drake_plant.eval_runs import record
    from drake_plant.scenario import load_scenario

    t0 = wall.perf_counter()
    sc = load_scenario(path)
    rec = record(sc)
    res: dict[str, Any] = {"name": sc.name, "file": Path(path).name, "events": rec.events,
                           "duration_s": rec.duration_s, "period_s": rec.period_s,
                           "record_wall_s": rec.wall_s}
    figure = None
    for mode in ("basic", "adaptive"):
        trace, set_time = replay(rec, mode == "adaptive", sensor)
        summ = _sensor_summary(rec, trace, set_time, mode)
        res[mode] = summ
        _result_json(Path(out) / "runs" / sc.name / mode, rec, summ, sensor)
        first = summ["collisions"][0] if summ["collisions"] else None
        if mode == "adaptive" and first and first["detected"]:
            figure = _window(rec, trace, first["detection_time"])
            k = int(round(first["detection_time"] / rec.dt))
            figure["first_axes"] = [int(j) + 1 for j in np.flatnonzero(trace.collision[k])]
    res["figure"] = figure
    r = observer_residual(sc, rec, gain)
    res["observer_residual"] = r.astype(np.float32)
    res["time"] = rec.time
    res["force"] = rec.force.max(axis=1) if rec.force.shape[1] else np.zeros(len(rec.time))
    res["peak_force_none_n"] = max((e["peak_contact_force"] or 0.0 for e in rec.events),
                                   default=0.0)
    res["wall_s"] = wall.perf_counter() - t0
    log(f"  done {sc.name}: recorded {rec.duration_s:.1f} s, replayed basic/adaptive/observer "
        f"in {res['wall_s']:.0f} s")
    return res


def task_reaction(path: str, sensor: str, adaptive: bool) -> dict:
    """A collision test with the sensor in the loop and the scenario's reaction."""
    from drake_plant.eval_runs import record
    from drake_plant.scenario import load_scenario

    t0 = wall.perf_counter()
    sc = load_scenario(path)
    mode = sc.reaction["mode"] if sc.reaction["mode"] != "none" else "stop"
    rec = record(sc, sensor=sensor, adaptive=adaptive, reaction=mode)
    cols, fas = score(rec, rec.collision)
    peak = max((e["peak_contact_force"] or 0.0 for e in rec.events), default=0.0)
    first_peak = rec.events[0]["peak_contact_force"] if rec.events else 0.0
    log(f"  done {sc.name} with the {'adaptive' if adaptive else 'basic'} sensor in the loop "
        f"({mode}) in {wall.perf_counter() - t0:.0f} s")
    return {"name": sc.name, "adaptive": adaptive, "reaction": mode, "collisions": cols,
            "false_alarms": fas, "peak_force_n": peak, "first_peak_force_n": first_peak}


def task_sweep(path: str, sensor: str, scale: float, gain: float) -> dict:
    """A collision test with its linear moves at ``scale`` times their speed."""
    from drake_plant.eval_runs import record, scaled_speed
    from drake_plant.scenario import load_scenario

    t0 = wall.perf_counter()
    base = load_scenario(path)
    sc = scaled_speed(base, scale)
    sc.run["cycles"] = min(base.run["cycles"] or 5.0, 4.5)
    rec = record(sc)
    speeds = sorted({mv.speed_m_s for mv in sc.moves if mv.kind == "linear"})
    out = {"name": base.name, "scale": scale, "speed_m_s": speeds[-1] if speeds else None}
    for mode in ("basic", "adaptive"):
        trace, set_time = replay(rec, mode == "adaptive", sensor)
        out[mode] = _sensor_summary(rec, trace, set_time, mode)
    out["events"] = rec.events
    out["observer_residual"] = observer_residual(sc, rec, gain).astype(np.float32)
    out["time"] = rec.time
    out["force"] = rec.force.max(axis=1) if rec.force.shape[1] else np.zeros(len(rec.time))
    log(f"  done {base.name} at {scale:g} x speed in {wall.perf_counter() - t0:.0f} s")
    return out


def task_payload(path: str, sensor: str, gain: float, cycle: int, segment: str,
                 added_kg: float) -> dict:
    """The workpiece left in the gripper (Remark 1): payload + added_kg mid-run."""
    from drake_plant.eval_runs import PayloadChange, record
    from drake_plant.scenario import load_scenario

    t0 = wall.perf_counter()
    sc = load_scenario(path)
    t_change = segment_time(sc, cycle, segment)
    rec = record(sc, payload=PayloadChange(time_s=t_change, added_kg=added_kg))
    out: dict[str, Any] = {"name": sc.name, "added_kg": added_kg, "time_s": t_change,
                           "meta": rec.meta, "events": rec.events}
    for mode in ("basic", "adaptive"):
        trace, set_time = replay(rec, mode == "adaptive", sensor)
        out[mode] = _sensor_summary(rec, trace, set_time, mode)
    out["observer_residual"] = observer_residual(sc, rec, gain).astype(np.float32)
    out["time"] = rec.time
    log(f"  done {sc.name} +{added_kg:g} kg in {wall.perf_counter() - t0:.0f} s")
    return out


def task_electrode(path: str, sensor: str, gain: float, spec: dict) -> dict:
    """The stuck welding electrode: record, replay, observer; then in the loop with stop."""
    from drake_plant.eval_runs import StuckElectrode, record
    from drake_plant.scenario import load_scenario

    t0 = wall.perf_counter()
    sc = load_scenario(path)
    t_attach = segment_time(sc, spec.get("cycle", 4), spec["segment"])
    el = StuckElectrode(attach_time_s=t_attach,
                        stiffness_n_m=spec.get("stiffness_n_m", 1.0e5),
                        damping_n_s_m=spec.get("damping_n_s_m", 500.0),
                        break_force_n=spec.get("break_force_n", 2000.0))
    rec = record(sc, electrode=el)
    out: dict[str, Any] = {"name": sc.name, "attach_time_s": t_attach, "spec": vars(el),
                           "events": rec.events, "meta": rec.meta}
    for mode in ("basic", "adaptive"):
        trace, set_time = replay(rec, mode == "adaptive", sensor)
        out[mode] = _sensor_summary(rec, trace, set_time, mode)
    out["observer_residual"] = observer_residual(sc, rec, gain).astype(np.float32)
    out["time"] = rec.time
    out["force"] = rec.force[:, -1]
    stop = record(sc, sensor=sensor, adaptive=True,
                  reaction=sc.reaction["mode"] if sc.reaction["mode"] != "none" else "stop",
                  electrode=el)
    out["stop_peak_force_n"] = float(stop.force[:, -1].max())
    out["none_peak_force_n"] = float(rec.force[:, -1].max())
    out["stop_collisions"], _ = score(stop, stop.collision)
    out["stop_force"] = stop.force[:, -1]
    log(f"  done {sc.name} (stuck electrode) in {wall.perf_counter() - t0:.0f} s")
    return out


def task_soak_record(path: str, npz: str, duration_s: float | None) -> dict:
    """Simulate the soak (no sensor) and save the arrays the replays need."""
    from drake_plant.eval_runs import record
    from drake_plant.scenario import load_scenario

    sc = load_scenario(path)
    if duration_s is not None:
        sc.run["duration_s"] = float(duration_s)
        sc.run["cycles"] = None
    state = {"next": 0.0}

    def progress(t, end):
        if t >= state["next"] or t >= end:
            log(f"  soak: simulated {t:7.0f} / {end:.0f} s")
            state["next"] += max(end / 10, 1.0)

    rec = record(sc, progress=progress, chunk_s=10.0)
    np.savez(npz, measured=rec.measured_current, model=rec.model_current,
             request=rec.adapt_request, position=rec.position, velocity=rec.velocity,
             time=rec.time, period=rec.period_s)
    return {"name": sc.name, "duration_s": rec.duration_s, "period_s": rec.period_s,
            "events": rec.events, "wall_s": rec.wall_s, "meta": rec.meta,
            "params": rec.params.to_dict(), "dt": rec.dt}


def _per_bin(x: np.ndarray, k: int, how: str) -> np.ndarray:
    m = (len(x) // k) * k
    v = x[:m].reshape(-1, k, *x.shape[1:])
    return v.max(axis=1) if how == "max" else v.min(axis=1)


def task_soak_sensor(path: str, npz: str, sensor: str, adaptive: bool) -> dict:
    """Replay the soak through the basic or the adaptive sensor, in chunks."""
    from drake_plant.scenario import load_scenario
    from drake_plant.testbed import sensor_params
    from vcs_fmu.results import score_detections

    t0 = wall.perf_counter()
    sc = load_scenario(path)
    d = np.load(npz)
    meas, model, req, time = d["measured"], d["model"], d["request"], d["time"]
    period = float(d["period"])
    dt = sc.run["time_step_s"]
    params = sensor_params(sc, meas.shape[1], dt, period)
    s = make_sensor(params, sensor)
    T = len(time)
    coll = np.zeros((T, meas.shape[1]), bool)
    ratio_max = []
    thr_min = []
    res_max = []
    for a in range(0, T, SOAK_CHUNK):
        b = min(T, a + SOAK_CHUNK)
        tr = s.run(meas[a:b], model[a:b], req[a:b] if adaptive else None)
        coll[a:b] = tr.collision
        k = 1000
        r = np.abs(tr.residue)
        res_max.append(_per_bin(r, k, "max"))
        thr_min.append(_per_bin(tr.threshold, k, "min"))
        ratio_max.append(_per_bin(r / tr.threshold, k, "max"))
        if a // SOAK_CHUNK % 6 == 0:
            log(f"  soak {'adaptive' if adaptive else 'basic'} sensor: "
                f"{b * dt:6.0f} / {T * dt:.0f} s")
        last = tr
    _, fas = score_detections(time, coll, [], window_s=0.5)
    mode = "adaptive" if adaptive else "basic"
    log(f"  done soak through the {mode} sensor: {len(fas)} false alarms "
        f"({wall.perf_counter() - t0:.0f} s)")
    return {"mode": mode, "false_alarms": fas, "set_time": s.set_time,
            "coll_bias": last.coll_bias[-1].tolist(),
            "res_max_per_s": np.concatenate(res_max), "thr_min_per_s": np.concatenate(thr_min),
            "ratio_max_per_s": np.concatenate(ratio_max)}


def task_soak_observer(path: str, npz: str, gain: float) -> dict:
    """The observer's residual over the soak: its per-joint maximum sets the thresholds."""
    from drake_plant.eval_runs import Recording
    from drake_plant.scenario import load_scenario

    t0 = wall.perf_counter()
    sc = load_scenario(path)
    d = np.load(npz)
    rec = Recording(name="soak", time=d["time"], measured_current=d["measured"],
                    model_current=d["model"], adapt_request=d["request"],
                    position=d["position"], velocity=d["velocity"],
                    force=np.zeros((len(d["time"]), 0)), force_names=[], events=[],
                    dt=sc.run["time_step_s"], period_s=0.0, params=None, window_s=0.5,
                    wall_s=0.0)
    r = np.abs(observer_residual(sc, rec, gain))
    log(f"  done soak through the momentum observer ({wall.perf_counter() - t0:.0f} s)")
    return {"max_abs_residual_nm": r.max(axis=0).tolist(),
            "res_max_per_s": _per_bin(r, 1000, "max"),
            "time_of_max_s": (r.argmax(axis=0) * rec.dt).tolist()}


def segment_time(sc, cycle: int, segment: str) -> float:
    """Start time (s) of the program segment named ``segment`` in cycle ``cycle``."""
    from drake_plant.testbed import cycle_reference, load_arm

    arm = load_arm(sc)
    ref = cycle_reference(sc, arm, sc.run["time_step_s"])
    for seg in ref.segments:
        if seg.name == segment:
            return (cycle - 1) * ref.period_s + seg.start * ref.dt
    raise ValueError(f"{sc.path}: no program segment named {segment!r} "
                     f"(segments: {', '.join(s.name for s in ref.segments)})")


# -- scheduling -----------------------------------------------------------------------
class Scheduler:
    """At most ``workers`` tasks at a time; later-added urgent tasks jump the queue."""

    def __init__(self, workers: int):
        self.workers = workers
        ctx = mp.get_context("spawn")
        self.pool = ctx.Pool(workers) if workers > 1 else None
        self.queue: list[tuple[str, Any, tuple]] = []
        self.running: dict[str, Any] = {}
        self.results: dict[str, Any] = {}
        self.t0 = wall.perf_counter()
        self.total = 0

    def add(self, key: str, fn, *args, urgent: bool = False) -> None:
        self.total += 1
        item = (key, fn, args)
        if urgent:
            self.queue.insert(0, item)
        else:
            self.queue.append(item)

    def _start(self, on_done) -> None:
        while self.queue and len(self.running) < max(1, self.workers):
            key, fn, args = self.queue.pop(0)
            log(f"[{wall.perf_counter() - self.t0:6.0f} s] start {key}")
            if self.pool is None:
                self.results[key] = fn(*args)
                self._done(key)
                if on_done:
                    on_done(key, self)
            else:
                self.running[key] = self.pool.apply_async(fn, args)

    def _done(self, key: str) -> None:
        log(f"[{wall.perf_counter() - self.t0:6.0f} s] {len(self.results)}/{self.total} "
            f"tasks done ({key})")

    def run(self, on_done=None) -> dict:
        try:
            while self.queue or self.running:
                self._start(on_done)
                if self.pool is None:
                    continue
                wall.sleep(0.2)
                for key, ar in list(self.running.items()):
                    if ar.ready():
                        self.results[key] = ar.get()
                        del self.running[key]
                        self._done(key)
                        if on_done:
                            on_done(key, self)
        finally:
            if self.pool is not None:
                self.pool.terminate()
                self.pool.join()
        return self.results


# -- the whole evaluation -------------------------------------------------------------
def evaluate(folder: str | Path, out_dir: str | Path = "out/report", sensor: str = "python",
             workers: int = 2, reduced: bool = False, soak_duration_s: float | None = None,
             sweep: bool = True, reaction: bool = True) -> dict:
    """Run the plan of a folder and write the report.

    Parameters
    ----------
    folder : path
        Scenario files and, optionally, ``evaluation.toml``.
    out_dir : path
        Where ``report.md``, the PNGs, ``evaluation.json`` and ``runs/`` go.
    sensor : {"python", "fmu"}
        Replays through the Python reference or the C core the FMU ships; the
        in-loop runs use ``vcs simulate``'s sensor of that name.
    workers : int
        Worker processes (2 on this machine's two cores; 1 runs in-process).
    reduced : bool
        The reduced set of ``make test``: the first Table 1 test, the first
        Table 3 test, the electrode and the largest payload error, a soak of
        ``soak_duration_s`` (default 120 s), no sweep and no reaction runs.
    soak_duration_s : float, optional
        Shortens the soak (default: the scenario's hour).
    sweep, reaction : bool
        Run the approach-speed sweep / the in-loop reaction runs.

    Returns
    -------
    dict
        What ``evaluation.json`` holds.
    """
    from drake_plant import eval_report

    if sensor not in ("python", "fmu"):
        raise ValueError(f"--sensor: unknown sensor {sensor!r} (python, fmu)")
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

    sched = Scheduler(workers)
    npz = str((out / "runs" / "soak_record.npz").resolve())
    if plan["soak"]:
        soak_path = str(folder / plan["soak"]["file"])
        sched.add("soak: record", task_soak_record, soak_path, npz, soak_duration_s)
    for t in tests:
        p = str(folder / t["file"])
        sched.add(f"test {t['file']}", task_collision, p, sensor, gain, str(out))
    if plan["electrode"]:
        sched.add("electrode", task_electrode, str(folder / plan["electrode"]["file"]), sensor,
                  gain, dict(plan["electrode"]))
    for kg in added:
        sched.add(f"payload +{kg:g} kg", task_payload, str(folder / payload["file"]), sensor,
                  gain, int(payload.get("cycle", 4)), payload["segment"], float(kg))
    for t in tests:
        if t["table"] == 0:
            continue
        p = str(folder / t["file"])
        if reaction:
            for adaptive in (True, False):
                sched.add(f"reaction {t['file']} {'adaptive' if adaptive else 'basic'}",
                          task_reaction, p, sensor, adaptive)
        if sweep:
            for s in scales:
                sched.add(f"sweep {t['file']} x{s:g}", task_sweep, p, sensor, s, gain)

    def on_done(key, sch):
        if key == "soak: record" and plan["soak"]:
            sch.add("soak: observer", task_soak_observer, soak_path, npz, gain, urgent=True)
            sch.add("soak: basic sensor", task_soak_sensor, soak_path, npz, sensor, False,
                    urgent=True)
            sch.add("soak: adaptive sensor", task_soak_sensor, soak_path, npz, sensor, True,
                    urgent=True)

    log(f"vcs evaluate: {folder} -> {out} ({sched.total} tasks, {workers} workers)")
    results = sched.run(on_done)
    Path(npz).unlink(missing_ok=True)

    ev = assemble(plan, tests, results, margin, sensor)
    ev["wall_time_s"] = wall.perf_counter() - t_start
    ev["command"] = ("vcs evaluate " + str(folder) + f" --out {out}"
                     + (f" --sensor {sensor}" if sensor != "python" else ""))
    ev["reduced"] = reduced
    ev["code_version"] = code_version()
    eval_report.write_report(ev, results, out)
    return ev


def code_version() -> str:
    """``git describe`` of the checkout the evaluation ran from ("+dirty" if changed)."""
    import subprocess

    root = Path(__file__).resolve().parent.parent
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty=+dirty"], cwd=root,
                             capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def _observer_scoring(residual, time, events, thr, force=None, window_s=0.5):
    from vcs_fmu.results import score_detections

    flags = np.abs(residual) > thr
    cols, fas = score_detections(time, flags, events, window_s=window_s)
    if force is not None:
        for c in cols:
            c["force_at_detection_n"] = (force_until(time, force, c["onset_time"],
                                                     c["detection_time"])
                                         if c["detected"] else None)
    return cols, fas


def _first(summary: dict) -> dict | None:
    cols = summary.get("collisions") or []
    return cols[0] if cols else None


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
        row.update(name=r["name"], events=r["events"], basic=r["basic"], adaptive=r["adaptive"],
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
            sw = {key: x[key] for key in ("name", "scale", "speed_m_s", "basic", "adaptive",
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
        for mode in ("basic", "adaptive"):
            key = f"soak: {mode} sensor"
            if key in results:
                x = results[key]
                ev["soak"][mode] = {"false_alarms": x["false_alarms"], "set_time": x["set_time"],
                                    "coll_bias": x["coll_bias"]}
        if "soak: observer" in results:
            ev["soak"]["observer"] = {"false_alarms": [], "note": "thresholds set from this run"}
    pay = []
    for k in sorted((k for k in results if k.startswith("payload +")),
                    key=lambda k: results[k]["added_kg"]):
        x = results[k]
        row = {"added_kg": x["added_kg"], "time_s": x["time_s"], "meta": x["meta"],
               "basic": x["basic"], "adaptive": x["adaptive"]}
        if thr is not None:
            cols, fas = _observer_scoring(x["observer_residual"], x["time"], x["events"], thr)
            row["observer"] = {"collisions": cols, "false_alarms": fas}
        pay.append(row)
    ev["payload_left"] = pay
    if "electrode" in results:
        x = results["electrode"]
        row = {k: x[k] for k in ("attach_time_s", "spec", "events", "meta", "basic", "adaptive",
                                 "stop_peak_force_n", "none_peak_force_n", "stop_collisions")}
        if thr is not None:
            cols, fas = _observer_scoring(x["observer_residual"], x["time"], x["events"], thr,
                                          x["force"])
            row["observer"] = {"collisions": cols, "false_alarms": fas}
        ev["electrode"] = row
    return ev


def reduction_pct(dt_basic: float | None, dt_adapt: float | None) -> float | None:
    """Reduction of the detection time, in percent of the basic one (Table 1)."""
    if dt_basic is None or dt_adapt is None or dt_basic <= 0:
        return None
    return 100.0 * (dt_basic - dt_adapt) / dt_basic


def all_detected_no_false_alarm(ev: dict) -> list[str]:
    """Problems found (empty when every collision was detected without a false alarm).

    Checked: every contact of every test and the electrode by both sensors,
    the largest payload error by the adaptive sensor, no false alarm of the
    adaptive sensor anywhere (soak included), none of the basic sensor in the
    tests.
    """
    problems = []
    for t in ev["tests"]:
        for mode in ("basic", "adaptive"):
            for c in t[mode]["collisions"]:
                if not c["detected"]:
                    problems.append(f"{t['name']}: {mode} missed the contact at "
                                    f"{c['onset_time']:.3f} s")
            if t[mode]["false_alarms"]:
                problems.append(f"{t['name']}: {mode}: {len(t[mode]['false_alarms'])} "
                                f"false alarms")
    if "electrode" in ev:
        for mode in ("basic", "adaptive"):
            for c in ev["electrode"][mode]["collisions"]:
                if not c["detected"]:
                    problems.append(f"electrode: {mode} missed it")
    if ev.get("payload_left"):
        big = ev["payload_left"][-1]
        if not any(c["detected"] for c in big["adaptive"]["collisions"]):
            problems.append(f"payload +{big['added_kg']:g} kg not flagged by the adaptive sensor")
    soak = ev.get("soak", {})
    if "adaptive" in soak and soak["adaptive"]["false_alarms"]:
        problems.append(f"soak: {len(soak['adaptive']['false_alarms'])} false alarms of the "
                        f"adaptive sensor")
    return problems


def cli_evaluate(args) -> int:
    """Entry of ``vcs evaluate FOLDER [--out DIR] [--sensor python|fmu]``."""
    out = Path(args.out) if getattr(args, "out", None) else Path("out/report")
    ev = evaluate(args.folder, out, sensor=getattr(args, "sensor", "python"))
    from drake_plant.eval_report import summary_lines

    for line in summary_lines(ev):
        print(line)
    print(f"  report: {out / 'report.md'} ({ev['wall_time_s'] / 60:.1f} min)")
    return 0


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, float) and not math.isfinite(o):
        return None
    raise TypeError(type(o))


def write_json(path: Path, ev: dict) -> None:
    """``evaluation.json``."""
    path.write_text(json.dumps(ev, indent=1, default=_json_default) + "\n")
