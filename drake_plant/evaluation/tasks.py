"""The tasks of ``vcs evaluate``, each run in a worker process: record, replay, score.

Every scenario is simulated once with the reaction off and no sensor in the
loop (:func:`drake_plant.evaluation.runs.record`); the two recorded currents
are replayed through each sensor mode of :data:`drake_plant.sensors.SENSOR_MODES`
(the basic sensor: no adaptation request, alpha = 1; the adaptive sensor; the
envelope sensor: the adaptive one with the cycle envelope on), and the
recorded positions, velocities and currents through the momentum
observer fed by the controller's own wrong internal model.
Scoring is :func:`vcs_fmu.results.score_detections` against Drake's contact
forces. A task takes and returns plain values (paths, numbers, dicts of
arrays), so it can run in a spawned process.
"""

from __future__ import annotations

import math
import time as wall
from pathlib import Path
from typing import Any

import numpy as np

from drake_plant.evaluation.engine import log
from drake_plant.evaluation.momentum_observer import MomentumObserver
from drake_plant.evaluation.runs import (
    PayloadChange,
    Recording,
    StuckElectrode,
    internal_model_of,
    record,
    scaled_speed,
)
from drake_plant.scenario import load_scenario
from drake_plant.sensors import SENSOR_MODES, replay_kind
from drake_plant.testbed import cycle_reference, load_arm, sensor_params
from vcs_fmu.interface import make_sensor
from vcs_fmu.results import score_detections, write_result

__all__ = ["SENSOR_MODES", "envelope_standby", "force_at", "force_until", "make_sensor",
           "observer_residual", "replay", "replay_params", "score",
           "segment_time", "task_collision", "task_electrode", "task_gearbox", "task_payload",
           "task_reaction",
           "task_soak_observer", "task_soak_record", "task_soak_sensor", "task_sweep"]

SOAK_CHUNK = 100_000


# -- replays ----------------------------------------------------------------------
def replay_params(params, mode: str):
    """The parameters of a replay in sensor mode ``mode`` (a key of ``SENSOR_MODES``)."""
    changes = SENSOR_MODES[mode][1]
    return params.replace(**changes) if changes else params


def replay(rec, mode: str, kind: str):
    """Replay a recording through the sensor of mode ``mode``; returns (trace, set_time_s)."""
    sensor = make_sensor(kind, replay_params(rec.params, mode))
    req = rec.adapt_request if SENSOR_MODES[mode][0] else None
    trace = sensor.run(rec.measured_current, rec.model_current, req)
    return trace, sensor.set_time


def envelope_standby(params, standby: np.ndarray, dt: float, t0: float = 0.0) -> dict | None:
    """Whether and when the cycle envelope stood down (None: the envelope is off).

    ``standby`` is the trace's ``envelope_standby`` (T,); ``t0`` the time of its
    first sample, s.
    """
    if not params.cycle_envelope:
        return None
    k = np.flatnonzero(np.asarray(standby, bool))
    return {"stood_down": bool(len(k)),
            "first_time_s": float(t0 + k[0] * dt) if len(k) else None,
            "standby_s": float(len(k) * dt)}


def score(rec, collision: np.ndarray) -> tuple[list, list]:
    """Collisions and false alarms of per-joint flags against a recording's truth."""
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
    params = replay_params(rec.params, mode)
    return {"mode": mode, "collisions": cols, "false_alarms": fas, "set_time": set_time,
            "coll_bias": trace.coll_bias[-1].tolist() if len(trace.time) else None,
            "envelope_standby": envelope_standby(params, trace.envelope_standby, rec.dt,
                                                 float(rec.time[0]) if len(rec.time) else 0.0),
            "sensor_params": params.to_dict()}


def _result_json(out: Path, rec, summary: dict, sensor: str) -> None:
    write_result(out / "result.json", {
        "scenario": rec.name, "sensor": f"{sensor} ({summary['mode']}, replayed)",
        "dt": rec.dt, "duration": rec.duration_s, "collisions": summary["collisions"],
        "false_alarms": summary["false_alarms"],
        "adaptation": {"requested": SENSOR_MODES[summary["mode"]][0],
                       "set_time": summary.get("set_time"),
                       "coll_bias": summary.get("coll_bias")},
        "envelope_standby": summary.get("envelope_standby"),
        "sensor_params": summary.get("sensor_params")})


def _window(rec, trace, t_center: float, before_s: float = 0.3, after_s: float = 0.15) -> dict:
    k0 = max(0, int(round((t_center - before_s) / rec.dt)))
    k1 = min(len(rec.time), int(round((t_center + after_s) / rec.dt)))
    sl = slice(k0, k1)
    return {"t": (rec.time[sl] - t_center).tolist(),
            "residue": trace.residue[sl].tolist(), "threshold": trace.threshold[sl].tolist(),
            "measured": rec.measured_current[sl].tolist(),
            "force": rec.force[sl].max(axis=1).tolist() if rec.force.shape[1] else []}


def _replays(sc, rec, sensor: str, gain: float) -> dict:
    """A recording through every sensor mode, and the observer's residual."""
    out: dict[str, Any] = {}
    for mode in SENSOR_MODES:
        trace, set_time = replay(rec, mode, replay_kind(sensor))
        out[mode] = _sensor_summary(rec, trace, set_time, mode)
    out["observer_residual"] = observer_residual(sc, rec, gain).astype(np.float32)
    out["time"] = rec.time
    return out


def _loop_reaction(sc) -> str:
    """The reaction of an in-loop run: the scenario's, "stop" if it has none."""
    return sc.reaction.mode if sc.reaction.mode != "none" else "stop"


# -- tasks (run in worker processes) ----------------------------------------------------
def task_collision(path: str, sensor: str, gain: float, out: str) -> dict:
    """A collision test: record, replay every sensor mode, observer residual."""
    t0 = wall.perf_counter()
    sc = load_scenario(path)
    rec = record(sc)
    res: dict[str, Any] = {"name": sc.name, "file": Path(path).name,
                           "description": sc.description, "events": rec.events,
                           "duration_s": rec.duration_s, "period_s": rec.period_s,
                           "record_wall_s": rec.wall_s}
    figure = None
    for mode in SENSOR_MODES:
        trace, set_time = replay(rec, mode, replay_kind(sensor))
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
    log(f"  done {sc.name}: recorded {rec.duration_s:.1f} s, replayed "
        f"{'/'.join(SENSOR_MODES)}/observer in {res['wall_s']:.0f} s")
    return res


def task_reaction(path: str, sensor: str, adaptive: bool) -> dict:
    """A collision test with the sensor in the loop and the scenario's reaction."""
    t0 = wall.perf_counter()
    sc = load_scenario(path)
    mode = _loop_reaction(sc)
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
    t0 = wall.perf_counter()
    base = load_scenario(path)
    sc = scaled_speed(base, scale)
    sc.run.cycles = min(base.run.cycles or 5.0, 4.5)
    rec = record(sc)
    speeds = sorted({mv.speed_m_s for mv in sc.moves if mv.kind == "linear"})
    out = {"name": base.name, "scale": scale, "speed_m_s": speeds[-1] if speeds else None}
    out.update(_replays(sc, rec, sensor, gain), events=rec.events)
    out["force"] = rec.force.max(axis=1) if rec.force.shape[1] else np.zeros(len(rec.time))
    log(f"  done {base.name} at {scale:g} x speed in {wall.perf_counter() - t0:.0f} s")
    return out


def _scaled(value, factor: float):
    """A scalar or per-joint ``[drives]`` value times ``factor``."""
    if isinstance(value, list | tuple | np.ndarray):
        return [factor * float(v) for v in value]
    return factor * float(value)


def task_gearbox(path: str, sensor: str, gain: float, scale: float, stiffness_from: str,
                 window_s: float = 0.03) -> dict:
    """A collision test with elastic gearboxes: ``stiffness_from``'s ``[drives]``
    gear_stiffness_nm_rad times ``scale`` (0: rigid joints) and its damping times
    sqrt(scale) (the same damping ratio); recorded without reaction, replayed through
    every sensor mode and the observer. Adds the largest contact force of the first
    ``window_s`` of the first contact (the impact peak)."""
    t0 = wall.perf_counter()
    sc = load_scenario(path)
    src = load_scenario(stiffness_from).drives
    sc.drives.gear_stiffness_nm_rad = _scaled(src.gear_stiffness_nm_rad, scale)
    sc.drives.gear_damping_nm_s_rad = _scaled(src.gear_damping_nm_s_rad, math.sqrt(scale))
    rec = record(sc)
    out = {"name": sc.name, "scale": scale, "events": rec.events,
           "gear_stiffness_nm_rad": sc.drives.gear_stiffness_nm_rad,
           "gear_damping_nm_s_rad": sc.drives.gear_damping_nm_s_rad}
    out.update(_replays(sc, rec, sensor, gain))
    out["force"] = rec.force.max(axis=1) if rec.force.shape[1] else np.zeros(len(rec.time))
    onset = rec.events[0]["onset_time"] if rec.events else None
    out["impact_peak_n"] = (None if onset is None else
                            force_until(rec.time, out["force"], onset, onset + window_s))
    out["impact_window_s"] = window_s
    out["peak_force_n"] = max((e["peak_contact_force"] or 0.0 for e in rec.events),
                              default=0.0)
    log(f"  done {sc.name} with gearboxes at {scale:g} x {Path(stiffness_from).name}'s "
        f"stiffness in {wall.perf_counter() - t0:.0f} s")
    return out


def task_payload(path: str, sensor: str, gain: float, cycle: int, segment: str,
                 added_kg: float) -> dict:
    """The workpiece left in the gripper (Remark 1): payload + added_kg mid-run."""
    t0 = wall.perf_counter()
    sc = load_scenario(path)
    t_change = segment_time(sc, cycle, segment)
    rec = record(sc, payload=PayloadChange(time_s=t_change, added_kg=added_kg))
    out: dict[str, Any] = {"name": sc.name, "added_kg": added_kg, "time_s": t_change,
                           "meta": rec.meta, "events": rec.events}
    out.update(_replays(sc, rec, sensor, gain))
    log(f"  done {sc.name} +{added_kg:g} kg in {wall.perf_counter() - t0:.0f} s")
    return out


def task_electrode(path: str, sensor: str, gain: float, spec: dict) -> dict:
    """The stuck welding electrode: record, replay, observer; then in the loop with stop."""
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
    out.update(_replays(sc, rec, sensor, gain))
    out["force"] = rec.force[:, -1]
    stop = record(sc, sensor=sensor, adaptive=True,
                  reaction=_loop_reaction(sc),
                  electrode=el)
    out["stop_peak_force_n"] = float(stop.force[:, -1].max())
    out["none_peak_force_n"] = float(rec.force[:, -1].max())
    out["stop_collisions"], _ = score(stop, stop.collision)
    out["stop_force"] = stop.force[:, -1]
    # the envelope sensor in the loop too: the electrode is where it is faster
    stop_env = record(sc, sensor=sensor, adaptive=True, envelope=True,
                      reaction=_loop_reaction(sc), electrode=el)
    out["stop_envelope_peak_force_n"] = float(stop_env.force[:, -1].max())
    out["stop_envelope_collisions"], _ = score(stop_env, stop_env.collision)
    log(f"  done {sc.name} (stuck electrode) in {wall.perf_counter() - t0:.0f} s")
    return out


def task_soak_record(path: str, npz: str, duration_s: float | None) -> dict:
    """Simulate the soak (no sensor) and save the arrays the replays need."""
    sc = load_scenario(path)
    if duration_s is not None:
        sc.run.duration_s = float(duration_s)
        sc.run.cycles = None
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


def task_soak_sensor(path: str, npz: str, sensor: str, mode: str) -> dict:
    """Replay the soak through the sensor of mode ``mode`` (``SENSOR_MODES``), in chunks."""
    t0 = wall.perf_counter()
    sc = load_scenario(path)
    d = np.load(npz)
    meas, model, req, time = d["measured"], d["model"], d["request"], d["time"]
    period = float(d["period"])
    dt = sc.run.time_step_s
    adaptive = SENSOR_MODES[mode][0]
    params = replay_params(sensor_params(sc, meas.shape[1], dt, period), mode)
    s = make_sensor(replay_kind(sensor), params)
    T = len(time)
    coll = np.zeros((T, meas.shape[1]), bool)
    ratio_max = []
    thr_min = []
    res_max = []
    standby = np.zeros(T, bool)
    for a in range(0, T, SOAK_CHUNK):
        b = min(T, a + SOAK_CHUNK)
        tr = s.run(meas[a:b], model[a:b], req[a:b] if adaptive else None)
        coll[a:b] = tr.collision
        standby[a:b] = tr.envelope_standby
        k = 1000
        r = np.abs(tr.residue)
        res_max.append(_per_bin(r, k, "max"))
        thr_min.append(_per_bin(tr.threshold, k, "min"))
        ratio_max.append(_per_bin(r / tr.threshold, k, "max"))
        if a // SOAK_CHUNK % 6 == 0:
            log(f"  soak {mode} sensor: "
                f"{b * dt:6.0f} / {T * dt:.0f} s")
        last = tr
    _, fas = score_detections(time, coll, [], window_s=0.5)
    log(f"  done soak through the {mode} sensor: {len(fas)} false alarms "
        f"({wall.perf_counter() - t0:.0f} s)")
    return {"mode": mode, "false_alarms": fas, "set_time": s.set_time,
            "coll_bias": last.coll_bias[-1].tolist(), "sensor_params": params.to_dict(),
            "envelope_standby": envelope_standby(params, standby, dt, float(time[0])),
            "res_max_per_s": np.concatenate(res_max), "thr_min_per_s": np.concatenate(thr_min),
            "ratio_max_per_s": np.concatenate(ratio_max)}


def task_soak_observer(path: str, npz: str, gain: float) -> dict:
    """The observer's residual over the soak: its per-joint maximum sets the thresholds."""
    t0 = wall.perf_counter()
    sc = load_scenario(path)
    d = np.load(npz)
    rec = Recording(name="soak", time=d["time"], measured_current=d["measured"],
                    model_current=d["model"], adapt_request=d["request"],
                    position=d["position"], velocity=d["velocity"],
                    force=np.zeros((len(d["time"]), 0)), force_names=[], events=[],
                    dt=sc.run.time_step_s, period_s=0.0, params=None, window_s=0.5,
                    wall_s=0.0)
    r = np.abs(observer_residual(sc, rec, gain))
    log(f"  done soak through the momentum observer ({wall.perf_counter() - t0:.0f} s)")
    return {"max_abs_residual_nm": r.max(axis=0).tolist(),
            "res_max_per_s": _per_bin(r, 1000, "max"),
            "time_of_max_s": (r.argmax(axis=0) * rec.dt).tolist()}


def segment_time(sc, cycle: int, segment: str) -> float:
    """Start time (s) of the program segment named ``segment`` in cycle ``cycle``."""

    arm = load_arm(sc)
    ref = cycle_reference(sc, arm, sc.run.time_step_s)
    for seg in ref.segments:
        if seg.name == segment:
            return (cycle - 1) * ref.period_s + seg.start * ref.dt
    raise ValueError(f"{sc.path}: no program segment named {segment!r} "
                     f"(segments: {', '.join(s.name for s in ref.segments)})")
