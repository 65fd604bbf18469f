"""Recorded testbed runs for the evaluation, with the few things it adds from outside.

The evaluation (:mod:`drake_plant.evaluation.evaluate`) records each scenario once with
the reaction off and no sensor in the loop (a sensor without a reaction does
not act on the plant), then replays the two currents through the basic
sensor, the adaptive sensor and the momentum observer. Runs that need the
sensor in the loop (the stop reaction) go through the same function.

Built on :func:`drake_plant.testbed.build_testbed` without changing it, this
module adds:

- a *stuck electrode* (the paper's introduction: at the end of a weld the
  tool stays attached to the workpiece): from ``attach_time_s`` a stiff
  spring-damper ties the TCP to the point where it was, applied through the
  plant's (otherwise unconnected) ``applied_spatial_force`` input from a
  simulator monitor every step; it lets go when its force exceeds
  ``break_force_n`` (the weld tears). Its force is the ground truth;
- a *payload change* at a given time (a workpiece left in the gripper,
  Remark 1): the payload body's mass in the plant context is raised, the
  controller's internal model keeps the declared one;
- logs drained every chunk, so an hour at 1 kHz stays in memory as the few
  arrays the replays need.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from drake_plant.plant import obstacles as obs
from drake_plant.plant.arm import tcp_frame_and_offset
from drake_plant.plant.internal_model import InternalModel
from drake_plant.scenario import Scenario
from drake_plant.sensors import BASIC_SENSOR, ENVELOPE_SENSOR
from drake_plant.testbed import (
    Testbed,
    advance,
    build_testbed,
    cycle_reference,
    load_arm,
    sensor_params,
)
from vcs_fmu.drake.contact import contact_events
from vcs_fmu.drake.factory import make_sensor_system

__all__ = ["KEPT_SIGNALS", "PayloadChange", "Recording", "StuckElectrode",
           "internal_model_of", "record", "scaled_speed", "scenario_copy"]

#: Signals kept from every run (after splitting the drives' log, as in testbed.collect).
KEPT_SIGNALS = ("measured_current", "model_current", "adapt_request", "arm_state",
                "contact_force", "path_rate", "collision", "encoder_position",
                "encoder_velocity")


@dataclass
class StuckElectrode:
    """A spring-damper from the TCP to its position at ``attach_time_s``.

    Parameters
    ----------
    attach_time_s : float
        When the electrode sticks, s.
    stiffness_n_m : float
        Spring stiffness, N/m.
    damping_n_s_m : float
        Damping, N s/m.
    break_force_n : float
        The weld tears when the spring force exceeds it, N.
    """

    attach_time_s: float
    stiffness_n_m: float = 1.0e5
    damping_n_s_m: float = 500.0
    break_force_n: float = 2000.0


@dataclass
class PayloadChange:
    """The true payload mass rises by ``added_kg`` at ``time_s`` (model unchanged)."""

    time_s: float
    added_kg: float


@dataclass
class Recording:
    """The signals of one run (time first) and its ground truth.

    ``events`` are dicts as :func:`vcs_fmu.results.score_detections` takes
    them; ``force`` is the ground-truth force per source (obstacles, then the
    electrode if any), N.
    """

    name: str
    time: np.ndarray
    measured_current: np.ndarray
    model_current: np.ndarray
    adapt_request: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    force: np.ndarray
    force_names: list[str]
    events: list[dict]
    dt: float
    period_s: float
    params: Any
    window_s: float
    wall_s: float
    collision: np.ndarray | None = None
    path_rate: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        """Length of the run, s."""
        return float(len(self.time) * self.dt)


def scenario_copy(sc: Scenario, **sections: dict) -> Scenario:
    """A deep copy of a scenario with ``{section: {key: value}}`` changes."""
    out = copy.deepcopy(sc)
    for section, values in sections.items():
        getattr(out, section).update(values)
    return out


def scaled_speed(sc: Scenario, scale: float) -> Scenario:
    """A copy whose linear moves run at ``scale`` times their speed (approach speed)."""
    out = copy.deepcopy(sc)
    for mv in out.moves:
        if mv.kind == "linear":
            mv.speed_m_s *= scale
    out.name = f"{sc.name}_v{scale:g}"
    return out


def _payload_body(tb: Testbed):
    name = tb.scenario.arm.payload_link or "payload"
    if not tb.plant.HasBodyNamed(name, tb.arm_instance):
        raise ValueError(f"{tb.scenario.path}: payload change needs a payload link ({name!r})")
    return tb.plant.GetBodyByName(name, tb.arm_instance)


def record(sc: Scenario, sensor: str | None = None, adaptive: bool = True,
           reaction: str = "none", electrode: StuckElectrode | None = None,
           payload: PayloadChange | None = None,
           progress: Callable[[float, float], None] | None = None,
           chunk_s: float = 5.0, envelope: bool = False) -> Recording:
    """Simulate a scenario and keep what the evaluation needs.

    Parameters
    ----------
    sc : Scenario
    sensor : {None, "python", "c", "fmu"}
        A sensor in the loop (None: none, the run is for replays).
    adaptive : bool
        With a sensor in the loop: request adaptation as the scenario says
        (True) or never (False, the basic sensor: Coll_bias0 throughout and
        :data:`drake_plant.sensors.BASIC_SENSOR`, alpha = 1).
    reaction : {"none", "stop", "retract"}
        Replaces ``[reaction] mode``.
    electrode, payload : optional
        A stuck electrode / a payload change (see the module docstring).
    progress : callable, optional
        ``progress(t_sim_s, duration_s)`` after each chunk.
    chunk_s : float
        Simulated time between log drains and progress calls, s.
    envelope : bool
        With an adaptive sensor in the loop: the envelope sensor
        (:data:`drake_plant.sensors.ENVELOPE_SENSOR`, the cycle envelope on).

    Returns
    -------
    Recording
    """
    run = {"mode": reaction}
    sc = scenario_copy(sc, reaction=run)
    if sensor is not None and not adaptive:
        sc.run.adapt_request_s = None
        sc.run.adapt_request_cycle = None
    dt = sc.run.time_step_s
    arm = load_arm(sc)
    n = arm.plant.num_velocities()
    if sensor is None:
        # No sensor in the loop: the testbed's own reference gives the cycle period
        # (the reference is the costly part of building; made once, not twice).
        tb = build_testbed(sc, None, arm=arm)
        params = sensor_params(sc, n, dt, tb.reference.period_s)
        return _simulate(tb, params, electrode, payload, progress, chunk_s)
    ref = cycle_reference(sc, arm, dt)
    params = sensor_params(sc, n, dt, ref.period_s)
    if not adaptive:
        params = params.replace(**BASIC_SENSOR)
    elif envelope:
        params = params.replace(**ENVELOPE_SENSOR)
    tb = build_testbed(sc, make_sensor_system(sensor, params), arm=arm)
    return _simulate(tb, params, electrode, payload, progress, chunk_s)


def _simulate(tb: Testbed, params, electrode, payload, progress, chunk_s) -> Recording:
    plant = tb.plant
    n = tb.n_joints
    dt = tb.dt
    simulator = Simulator(tb.diagram)
    context = simulator.get_mutable_context()
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(pc, tb.arm_instance, tb.reference.q[0])
    plant.SetVelocities(pc, tb.arm_instance, np.zeros(n))
    obs.park_all(plant, pc, tb.placed)
    dc = tb.drives_system.GetMyMutableContextFromRoot(context)
    tb.drives_system.set_initial_state(dc, tb.reference.q[0])
    n_steps = int(round(tb.duration_s / dt))

    actions: list[tuple[float, Callable[[], None]]] = []
    meta: dict[str, Any] = {}
    if payload is not None:
        body = _payload_body(tb)
        m0 = body.get_mass(pc)
        meta["payload_true_kg"] = m0
        meta["payload_after_kg"] = m0 + payload.added_kg
        actions.append((payload.time_s,
                        lambda: body.SetMass(pc, m0 + payload.added_kg)))

    spring_force = np.zeros(n_steps + 2)
    if electrode is not None:
        frame, offset = tcp_frame_and_offset(plant, tb.arm_instance, tb.scenario)
        body = frame.body()
        port = plant.get_applied_spatial_force_input_port()
        world = plant.world_frame()
        state = {"anchor": None, "prev": None, "broken": False}

        def monitor(root_context):
            t = root_context.get_time()
            k = int(round(t / dt))
            if state["broken"] or t < electrode.attach_time_s - 1e-9:
                return EventStatus.Succeeded()
            p = plant.CalcPointsPositions(pc, frame, offset.reshape(3, 1), world)[:, 0]
            if state["anchor"] is None:
                state["anchor"] = p.copy()
                state["prev"] = p.copy()
            v = (p - state["prev"]) / dt
            state["prev"] = p.copy()
            f = -electrode.stiffness_n_m * (p - state["anchor"]) - electrode.damping_n_s_m * v
            mag = float(np.linalg.norm(f))
            force = ExternallyAppliedSpatialForce()
            force.body_index = body.index()
            force.p_BoBq_B = offset
            if mag > electrode.break_force_n:
                state["broken"] = True
                meta["electrode_break_time_s"] = t
                f = np.zeros(3)
                mag = 0.0
            force.F_Bq_W = SpatialForce(np.zeros(3), f)
            port.FixValue(pc, [force])
            if k < len(spring_force):
                spring_force[k] = mag
            return EventStatus.Succeeded()

        simulator.set_monitor(monitor)

    simulator.Initialize()
    chunks: dict[str, list[np.ndarray]] = {}
    times: list[np.ndarray] = []
    end = tb.duration_s
    last_logged = -1.0
    first_logger = next(iter(tb.loggers))

    def drain():
        nonlocal last_logged
        st = tb.loggers[first_logger].FindMutableLog(context).sample_times().copy()
        keep = st > last_logged + 0.5 * dt
        got: dict[str, np.ndarray] = {}
        for name, logger in tb.loggers.items():
            log = logger.FindMutableLog(context)
            got[name] = log.data().T.copy()[: len(st)][keep]
            log.Clear()
        if "drives_log" in got:
            got.update(tb.drives_system.split_log(got.pop("drives_log")))
        if "sensor_signals" in got:                # the sensor's packed port
            from vcs_fmu.drake import unpack_signals

            got.update(unpack_signals(got.pop("sensor_signals"), n))
        for name in KEPT_SIGNALS:
            if name in got:
                value = got[name]
                chunks.setdefault(name, []).append(value.reshape(len(value), -1))
        times.append(st[keep])
        if st.size:
            last_logged = max(last_logged, float(st[-1]))

    def after_chunk(t: float) -> None:
        drain()
        if progress is not None:
            progress(t, end)

    wall_s, sleep_log, brakes = advance(tb, simulator, chunk_s, actions, after_chunk)

    time = np.concatenate(times)
    sig = {name: np.concatenate(parts) for name, parts in chunks.items()}
    names = [p.spec.name for p in tb.placed]
    force = sig["contact_force"][:, : len(names)] if names else np.zeros((len(time), 0))
    if electrode is not None:
        k = np.clip(np.round(time / dt).astype(int), 0, len(spring_force) - 1)
        force = np.hstack([force, spring_force[k][:, None]])
        names = names + ["stuck_electrode"]
    run = tb.scenario.run
    all_events = contact_events(time, force, names, run.contact_threshold_n,
                                run.contact_gap_s)
    # As testbed.collect: touches below min_collision_force_n are listed, not scored.
    min_force = run.min_collision_force_n
    events = [dict(onset_time=ev.onset_time, end_time=ev.end_time, obstacle=ev.obstacle,
                   peak_contact_force=ev.peak_contact_force)
              for ev in all_events if ev.peak_contact_force >= min_force]
    meta["touches"] = [dict(onset_time=ev.onset_time, obstacle=ev.obstacle,
                            peak_contact_force=ev.peak_contact_force)
                       for ev in all_events if ev.peak_contact_force < min_force]
    if payload is not None:
        events.append(dict(onset_time=payload.time_s, end_time=float(time[-1]),
                           obstacle=f"payload +{payload.added_kg:g} kg",
                           peak_contact_force=None))
        events.sort(key=lambda e: e["onset_time"])
    meta["payload_declared_kg"] = tb.model.payload_declared_kg
    meta["sleep_wake"] = sleep_log
    meta["brakes"] = brakes
    meta.setdefault("payload_true_kg", tb.model.payload_true_kg)
    return Recording(
        name=tb.scenario.name, time=time,
        measured_current=sig["measured_current"][:, :n], model_current=sig["model_current"][:, :n],
        adapt_request=sig["adapt_request"][:, 0] > 0.5,
        # What the controller and the observer see: the motor-side encoders, not the plant.
        position=sig["encoder_position"][:, :n], velocity=sig["encoder_velocity"][:, :n],
        force=force, force_names=names,
        events=events, dt=dt, period_s=tb.reference.period_s, params=params,
        window_s=run.detection_window_s, wall_s=wall_s,
        collision=(sig["collision"][:, :n] > 0.5) if "collision" in sig else None,
        path_rate=sig["path_rate"][:, 0] if "path_rate" in sig else None, meta=meta)


def internal_model_of(sc: Scenario):
    """The controller's internal model of a scenario (for the observer), and dt."""
    arm = load_arm(sc)
    return InternalModel(arm.plant, arm.instance, arm.drives, sc)
