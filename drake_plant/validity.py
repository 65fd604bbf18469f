"""Whether a run did what its scenario says: the ``validity`` record of ``result.json``.

A verification tool may fail; it must never give a result that looks normal and is
wrong. Every testbed run checks itself after it ran, from its own logs, and says so in
one verdict (the first line of the ``vcs simulate`` summary, a column of campaign rows):

``tracking``
    The arm followed the program: the largest difference between the reference and the
    joint position, outside contacts and reactions, is at most :data:`TRACKING_LIMIT_RAD`
    on every joint (the worst joint, how far, when).
``effort``
    No torque the drives asked for was clamped by a joint's effort limit (Drake clamps
    actuation at the limit silently): which joint, for how long.
``current_limit``
    No drive sat at its current limit outside contacts and reactions for longer than
    :data:`SATURATION_LIMIT_S` (a program that asks more than the drive has).
``cycles``
    The program ran its planned cycles, or what stopped it (a reaction: to a detected
    collision, or to a false alarm).
``obstacles``
    Every obstacle the program's reference passes through (a kinematic sweep of the arm's
    collision geometry along the reference after the obstacle is placed) was touched;
    a stop before the planned contact is said (a note: the contact was not tested).
``learning``
    With adaptation requested, the sensor finished learning, and its learned sensitivity
    ``coll_bias`` is in proportion to the currents it sees: at most
    :data:`SENSITIVITY_LIMIT` times the smaller of the joint's 99th-percentile measured
    and model currents (each at least :data:`NOISE_FLOOR` times its current sensor's
    noise). A larger one means a collision must more than double the currents to be seen
    (measured current in another unit, a torque constant without its gear ratio). A
    sensitivity learned after the program stopped (a reaction) is said, not judged.
``scale``
    Measured and model currents of one scale: their rms in normal running within a
    factor :data:`SCALE_LIMIT` on every joint whose model current stands above the noise
    (another unit, N m for A, or a gear ratio on one side only, is a factor of 10-100).

Every limit is a property of the check, not of a robot: a joint regulator that tracks
a program does so to a small fraction of a degree; one that lags a degree does not
follow it. A check's status is ``ok``, ``note`` (said, the run stays valid) or
``failed`` (the run is invalid).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["NOISE_FLOOR", "SATURATION_LIMIT_S", "SCALE_LIMIT", "SENSITIVITY_LIMIT",
           "TRACKING_LIMIT_RAD", "check", "check_testbed_run", "learning_check",
           "normal_running", "planned_contacts", "scale_check", "validity_record", "verdict_line"]

#: Largest tracking error of a run that follows its program, rad (1 deg; m for a
#: prismatic joint). A joint regulator with feedforward tracks to hundredths of a degree.
TRACKING_LIMIT_RAD = math.radians(1.0)
#: Longest time a drive may sit at its current limit outside contacts and reactions, s:
#: a few samples at an acceleration peak are what a drive does, more is a program the
#: drive cannot run.
SATURATION_LIMIT_S = 0.005
#: Largest learned sensitivity, as a multiple of the currents the sensor sees.
SENSITIVITY_LIMIT = 1.0
#: Multiple of the current sensor's noise (rms + resolution) below which a joint's
#: current is taken as noise when judging its sensitivity.
NOISE_FLOOR = 5.0
#: Largest ratio of the rms measured current to the rms model current (or its inverse) of
#: a correctly wired sensor: model errors of tens of percent, not a factor of 3.
SCALE_LIMIT = 3.0
#: Penetration (m) from which the reference is taken to pass through an obstacle.
_PLANNED_DEPTH_M = 0.003
#: Step of the sweep along the reference, s.
_SWEEP_STEP_S = 0.01


def check(name: str, status: str, text: str, **details: Any) -> dict[str, Any]:
    """One check of the record: ``name``, ``status`` (ok, note, failed), ``text``."""
    assert status in ("ok", "note", "failed"), status
    return {"name": name, "status": status, "text": text, **details}


def _spans(mask: np.ndarray, time: np.ndarray, dt: float) -> tuple[float, float | None]:
    """Total time ``mask`` is true (s) and its first time (None: never)."""
    on = np.flatnonzero(mask)
    return (float(on.size * dt), float(time[on[0]]) if on.size else None)


def _normal(time: np.ndarray, path_rate: np.ndarray, contact: np.ndarray,
            guard_s: float, dt: float) -> np.ndarray:
    """Samples of normal running: the program at full rate, no contact within ``guard_s``."""
    rate_ok = path_rate >= 1.0 - 1e-12
    k = max(1, int(round(guard_s / dt)))
    near = np.convolve(contact.astype(float), np.ones(2 * k + 1), mode="same") > 0
    stopped = np.cumsum(~rate_ok) > 0          # from the first reaction sample on
    return rate_ok & ~near & ~stopped


def normal_running(tb, sig: dict[str, np.ndarray]) -> np.ndarray:
    """Samples of normal running of a run's signals: the program at full rate, before any
    reaction, no contact within 0.1 s."""
    force = sig["contact_force"]
    time = sig["time"] if "time" in sig else np.arange(len(force)) * tb.dt
    contact = (force.max(axis=1) > tb.scenario.run.contact_threshold_n if force.size
               else np.zeros(len(time), bool))
    return _normal(time, np.asarray(sig["path_rate"]).reshape(-1), contact, 0.1, tb.dt)


def check_testbed_run(tb, time: np.ndarray, sig: dict[str, np.ndarray], events: list,
                   planned: dict[str, float | None], detections: list | None = None,
                   false_alarms: list | None = None) -> list[dict[str, Any]]:
    """The checks of a run that do not depend on the sensor (see the module docstring).

    Parameters
    ----------
    tb : Testbed
    time : ndarray (T,)
    sig : dict
        ``position``, ``velocity``, ``reference_position``, ``command_current``,
        ``motor_current``, ``path_rate``, ``contact_force`` (T, obstacles).
    events : list
        Every contact of the ground truth (touches included), with ``onset_time`` and
        ``obstacle``.
    planned : dict
        Obstacle name -> time the reference first passes through it (None: never), from
        :func:`planned_contacts`.
    detections, false_alarms : list, optional
        The sensor's scored collisions and false alarms (what a reaction answered).
    """
    dt = tb.dt
    names = tb.joint_names
    n = tb.n_joints
    drives = tb.drives_system.drives
    force = sig["contact_force"]
    contact = (force.max(axis=1) > tb.scenario.run.contact_threshold_n if force.size
               else np.zeros(len(time), bool))
    rate = np.asarray(sig["path_rate"]).reshape(-1)
    normal = _normal(time, rate, contact, 0.1, dt)
    out = []

    # tracking
    err = np.abs(sig["reference_position"][:, :n] - sig["position"][:, :n])
    if normal.any():
        e = np.where(normal[:, None], err, 0.0)
        k, j = np.unravel_index(int(np.argmax(e)), e.shape)
        worst = float(e[k, j])
        text = (f"worst tracking error {math.degrees(worst):.3g} deg on {names[j]} at "
                f"{time[k]:.3f} s")
        status = "ok" if worst <= TRACKING_LIMIT_RAD else "failed"
        if status == "failed":
            text = (f"the arm did not follow the program: {names[j]} was "
                    f"{math.degrees(worst):.3g} deg off its reference at {time[k]:.3f} s "
                    f"(limit {math.degrees(TRACKING_LIMIT_RAD):g} deg)")
        out.append(check("tracking", status, text, joint=names[j], error_rad=worst,
                         time_s=float(time[k]), limit_rad=TRACKING_LIMIT_RAD))
    else:
        out.append(check("tracking", "note", "no sample of normal running to judge",
                         joint=None, error_rad=None, time_s=None,
                         limit_rad=TRACKING_LIMIT_RAD))

    # effort limits: the torque the drives apply (as ArmDrivesAndController computes it)
    limits = np.array([tb.plant.get_joint_actuator(a).effort_limit()
                       for a in tb.plant.GetJointActuatorIndices(tb.arm_instance)][:n])
    settings = tb.drives_system.settings
    w = np.array([settings.warmup_factor(t) for t in time])[:, None]
    v = sig["velocity"][:, :n]
    tau = (drives.torque_constant_nm_a * sig["motor_current"][:, :n]
           - w * (drives.coulomb_nm * np.tanh(v / settings.friction_smoothing_rad_s)
                  + drives.viscous_nm_s * v))
    rigid = ~(np.asarray(drives.gear_stiffness_nm_rad) > 0)
    clamped = (np.abs(tau) > limits * (1 + 1e-9)) & rigid
    hits = []
    for j in range(n):
        total, first = _spans(clamped[:, j], time, dt)
        if total > 0:
            hits.append({"joint": names[j], "duration_s": total, "first_time_s": first,
                         "peak_torque_nm": float(np.max(np.abs(tau[:, j]))),
                         "effort_limit_nm": float(limits[j])})
    if hits:
        h = max(hits, key=lambda x: x["duration_s"])
        out.append(check("effort", "failed",
                         f"torque clamped by the effort limit on {len(hits)} joint(s): "
                         f"{h['joint']} for {h['duration_s']:.3f} s from {h['first_time_s']:.3f} "
                         f"s (asked {h['peak_torque_nm']:.3g} N m, limit "
                         f"{h['effort_limit_nm']:.3g} N m)", joints=hits))
    else:
        out.append(check("effort", "ok", "no torque clamped by an effort limit", joints=[]))

    # current limits
    i_max = drives.current_limit_a
    at_limit = np.abs(sig["command_current"][:, :n]) >= i_max * (1 - 1e-9)
    sat = []
    for j in range(n):
        total, first = _spans(at_limit[:, j] & normal, time, dt)
        anywhere, _ = _spans(at_limit[:, j], time, dt)
        if total > 0 or anywhere > 0:
            sat.append({"joint": names[j], "duration_s": total, "first_time_s": first,
                        "duration_with_contact_s": anywhere,
                        "current_limit_a": float(i_max[j])})
    long = [s for s in sat if s["duration_s"] > SATURATION_LIMIT_S]
    if long:
        s = max(long, key=lambda x: x["duration_s"])
        out.append(check("current_limit", "failed",
                         f"the drive of {s['joint']} sat at its current limit "
                         f"({s['current_limit_a']:g} A) for {s['duration_s']:.3f} s of normal "
                         f"running from {s['first_time_s']:.3f} s: the program asks more than "
                         f"the drive has ([drives] current_limit_a, or slower moves)",
                         joints=sat))
    elif sat:
        s = max(sat, key=lambda x: x["duration_with_contact_s"])
        out.append(check("current_limit", "ok",
                         f"current limit reached only in contact or briefly ({s['joint']}: "
                         f"{s['duration_with_contact_s']:.3f} s in all)", joints=sat))
    else:
        out.append(check("current_limit", "ok", "no drive at its current limit", joints=[]))

    # cycles
    period = tb.reference.period_s
    planned_cycles = tb.duration_s / period
    slow = np.flatnonzero(rate < 1.0 - 1e-12)
    if slow.size == 0:
        out.append(check("cycles", "ok", f"{planned_cycles:.3g} of {planned_cycles:.3g} "
                         f"cycles ran", planned=planned_cycles, ran=planned_cycles,
                         stopped_at_s=None, cause=None))
        stop_t = None
    else:
        stop_t = float(time[slow[0]])
        cause, status = "a reaction", "note"
        hits_before = [c for c in (detections or []) if c.get("detected")
                       and c.get("detection_time") is not None
                       and c["detection_time"] <= stop_t + 2 * dt]
        alarms = [f for f in (false_alarms or []) if f["time"] <= stop_t + 2 * dt]
        if hits_before:
            cause, status = (f"the reaction to the collision with {hits_before[-1]['obstacle']} "
                             f"detected at {hits_before[-1]['detection_time']:.3f} s"), "ok"
        elif alarms:
            cause = f"the reaction to a false alarm at {alarms[-1]['time']:.3f} s"
        ran = stop_t / period
        out.append(check("cycles", status, f"the program stopped at {stop_t:.3f} s, "
                         f"{ran:.2f} of {planned_cycles:.3g} cycles: {cause}",
                         planned=planned_cycles, ran=ran, stopped_at_s=stop_t, cause=cause))

    # obstacles
    met = {}
    for ev in events:
        name = ev["obstacle"] if isinstance(ev, dict) else ev.obstacle
        t = ev["onset_time"] if isinstance(ev, dict) else ev.onset_time
        met.setdefault(name, t)
    rows, failed, notes = [], [], []
    for name, t_plan in planned.items():
        t_met = met.get(name)
        row = {"obstacle": name, "planned_contact_s": t_plan, "met_s": t_met}
        if t_met is not None:
            row["status"] = "met"
        elif t_plan is None:
            row["status"] = "not in the path"
        elif stop_t is not None and stop_t < t_plan:
            row["status"] = "not reached"
            notes.append(f"{name} not reached: the program stopped at {stop_t:.3f} s, before "
                         f"its planned contact at {t_plan:.3f} s")
        else:
            row["status"] = "missed"
            failed.append(f"{name} never touched although the reference passes through it "
                          f"at {t_plan:.3f} s")
        rows.append(row)
    if failed:
        out.append(check("obstacles", "failed", "; ".join(failed), obstacles=rows))
    elif notes:
        out.append(check("obstacles", "note", "; ".join(notes), obstacles=rows))
    else:
        said = ", ".join(f"{r['obstacle']} {r['status']}" for r in rows) or "no obstacles"
        out.append(check("obstacles", "ok", said, obstacles=rows))
    return out


def _scale(currents, noise_a) -> np.ndarray:
    """The current a joint sees: the 99th percentile of its magnitude, at least
    :data:`NOISE_FLOOR` times its current sensor's noise."""
    seen = np.percentile(np.abs(np.asarray(currents, float)), 99, axis=0)
    return np.maximum(seen, NOISE_FLOOR * np.asarray(noise_a, float))


def learning_check(requested: bool, set_time: float | None, coll_bias, measured_current,
                   noise_a, joint_names: list[str], model_current=None,
                   program_stop_s: float | None = None) -> dict[str, Any]:
    """The ``learning`` check: learning ended, and the learned sensitivity is in
    proportion to the currents (see the module docstring): at most
    :data:`SENSITIVITY_LIMIT` times the smaller of the measured and the model current's
    scale. A sensitivity learned after the program stopped (a reaction) is not judged."""
    if not requested:
        return check("learning", "ok", "no adaptation requested", ended=None, ratio=None)
    if set_time is None:
        return check("learning", "note", "learning had not ended when the run ended",
                     ended=False, ratio=None)
    if program_stop_s is not None and set_time > program_stop_s:
        return check("learning", "note", f"learning ended at {set_time:.3f} s, after the "
                     f"program stopped at {program_stop_s:.3f} s: what it learned from the "
                     f"stopped arm is not judged", ended=True, ratio=None)
    if coll_bias is None or measured_current is None or len(measured_current) == 0:
        return check("learning", "ok", f"learned sensitivity applied at {set_time:.3f} s",
                     ended=True, ratio=None)
    scale = _scale(measured_current, noise_a)
    if model_current is not None and len(model_current):
        scale = np.minimum(scale, _scale(model_current, noise_a))
    ratio = np.asarray(coll_bias, float) / np.where(scale > 0, scale, np.inf)
    j = int(np.argmax(ratio))
    text = (f"learned sensitivity applied at {set_time:.3f} s; largest against the currents "
            f"seen: {joint_names[j]}, {ratio[j]:.3g} x")
    status = "ok"
    if ratio[j] > SENSITIVITY_LIMIT:
        status = "failed"
        text = (f"the sensor cannot see on {joint_names[j]}: it learned a sensitivity of "
                f"{coll_bias[j]:.3g} A against currents of {scale[j]:.3g} A "
                f"({ratio[j]:.3g} x; limit {SENSITIVITY_LIMIT:g} x): check the current's "
                f"unit (A) and the torque constants' side (joint or motor, gear ratio)")
    return check("learning", status, text, ended=True, ratio=ratio.tolist(),
                 worst_joint=joint_names[j])


def scale_check(measured_current, model_current, noise_a, joint_names: list[str],
                mask=None) -> dict[str, Any]:
    """The ``scale`` check: measured and model currents of one scale (their rms over the
    samples of ``mask``, normal running without contact, within a factor
    :data:`SCALE_LIMIT`), judged on the joints whose model current stands above the
    noise; another scale is another unit (N m for A) or a gear ratio on one side only."""
    meas = np.asarray(measured_current, float)
    model = np.asarray(model_current, float)
    if mask is not None:
        meas, model = meas[mask], model[mask]
    if len(meas) == 0:
        return check("scale", "note", "no sample to judge the currents' scale",
                     scale_ratio=None)
    rms_meas = np.sqrt(np.mean(meas ** 2, axis=0))
    rms_model = np.sqrt(np.mean(model ** 2, axis=0))
    floor = NOISE_FLOOR * np.asarray(noise_a, float) * np.ones(meas.shape[1])
    judged = rms_model > floor
    ratio = np.where(judged, rms_meas / np.where(judged, rms_model, 1.0), 1.0)
    off = np.abs(np.log(ratio))
    j = int(np.argmax(off))
    if judged.any() and (ratio[j] > SCALE_LIMIT or ratio[j] < 1.0 / SCALE_LIMIT):
        return check("scale", "failed",
                     f"measured and model currents of another scale on {joint_names[j]}: rms "
                     f"{rms_meas[j]:.3g} against {rms_model[j]:.3g} ({ratio[j]:.3g} x): one "
                     f"of them in another unit (N m for A) or with a gear ratio the other "
                     f"lacks", scale_ratio=ratio.tolist(), worst_joint=joint_names[j])
    return check("scale", "ok", f"measured and model currents of one scale (largest ratio "
                 f"{ratio[j]:.3g} x on {joint_names[j]})", scale_ratio=ratio.tolist(),
                 worst_joint=joint_names[j])


def validity_record(checks: list[dict[str, Any]]) -> dict[str, Any]:
    """``validity`` of ``result.json``: ``valid``, ``verdict`` (one line) and ``checks``."""
    failed = [c for c in checks if c["status"] == "failed"]
    return {"valid": not failed, "verdict": verdict_line(checks), "checks": checks}


def verdict_line(checks: list[dict[str, Any]]) -> str:
    """One line: "valid: ..." or "INVALID: <first failure> (+k more)"."""
    failed = [c for c in checks if c["status"] == "failed"]
    if failed:
        more = f" (+{len(failed) - 1} more in result.json validity)" if len(failed) > 1 else ""
        return f"INVALID: {failed[0]['text']}{more}"
    notes = [c["text"] for c in checks if c["status"] == "note"]
    by = {c["name"]: c for c in checks}
    facts = []
    if by.get("tracking", {}).get("error_rad") is not None:
        facts.append(f"tracking within {math.degrees(by['tracking']['error_rad']):.2g} deg")
    met = [f"{r['obstacle']} met at {r['met_s']:.3f} s"
           for r in by.get("obstacles", {}).get("obstacles", []) if r["status"] == "met"]
    facts += met
    return "valid: the run did what its scenario says" + (
        f" ({', '.join(facts)})" if facts else "") + (
        f"; note: {'; '.join(notes)}" if notes else "")


def planned_contacts(tb) -> dict[str, float | None]:
    """Obstacle name -> the first time (s) the reference puts the arm's collision geometry
    into the obstacle (by at least a few mm) after it is placed; None: never."""
    from drake_plant.plant import obstacles as obs

    if not tb.placed:
        return {}
    context = tb.diagram.CreateDefaultContext()
    pc = tb.plant.GetMyMutableContextFromRoot(context)
    sg = tb.scene_graph.GetMyContextFromRoot(context)
    obs.park_all(tb.plant, pc, tb.placed)
    for ob in tb.placed:
        obs.place(tb.plant, pc, ob)
    out = {}
    times = np.arange(0.0, tb.duration_s, _SWEEP_STEP_S)
    first = {ob.spec.name: None for ob in tb.placed}
    pending = {ob.spec.name: ob for ob in tb.placed}
    for t in times:
        live = [ob for ob in pending.values() if ob.place_time_s <= t]
        if not live:
            continue
        tb.plant.SetPositions(pc, tb.arm_instance, tb.reference.q[tb.reference.index(t)])
        for ob in live:
            hits = obs.intersections(tb.plant, tb.scene_graph, pc, sg, tb.arm_geometry_ids,
                                     [ob.body])
            if any(depth >= _PLANNED_DEPTH_M for _, _, depth in hits):
                first[ob.spec.name] = float(t)
                del pending[ob.spec.name]
        if not pending:
            break
    out.update(first)
    return out
