"""The testbed diagram: arm plant, drives and controller, sensor, ground truth.

:func:`build_testbed` wires, from a :class:`~drake_plant.scenario.Scenario`::

    MultibodyPlant (arm + obstacles, discrete, 1 ms) --arm_state--> ArmDrivesAndController
    ArmDrivesAndController --joint_torque--> plant actuation
    ArmDrivesAndController --measured_current, model_current, adapt_request,
                             supervision_scale--> sensor
    sensor --collision_any--> ArmDrivesAndController (reaction: none, stop, retract)
    plant --contact_results--> ContactForceMonitor (ground truth, not seen by the sensor)

The sensor is passed in: any System with input ports ``measured_current``,
``model_current``, ``adapt_request`` (and ``supervision_scale``, wired when the
sensor has it) and output ports ``collision_any`` and the
other sensor signals (``vcs_fmu.drake.VirtualCollisionSensorSystem``, or an
FMU wrapped as a System); ``None`` builds the testbed without a sensor.
:func:`run_testbed` simulates it, places the obstacles at their times and
returns every logged signal and the ground-truth scoring.
"""

from __future__ import annotations

import time as wall
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_plant.plant import obstacles as obs
from drake_plant.plant import reference_cache
from drake_plant.plant.arm import add_arm, arm_joints, drive_data, tcp_frame_and_offset
from drake_plant.plant.control_design import design_all
from drake_plant.plant.drives import ArmDrivesAndController, DriveSettings
from drake_plant.plant.elastic import add_rotors
from drake_plant.plant.internal_model import InternalModel
from drake_plant.plant.trajectory import ArmKinematics, ReferenceTable
from drake_plant.scenario import Scenario, ScenarioError, per_joint
from drake_plant.schedule import RunSchedule
from vcs_fmu.drake.contact import ContactForceMonitor, contact_events
from vcs_fmu.drake.diagram import connect_sensor
from vcs_fmu.sensor import AdaptState
from vcs_fmu.signals import OUTPUTS, names

__all__ = ["SENSOR_SIGNALS", "ArmModel", "Cell", "RunResult", "Testbed", "adaptation_summary",
           "add_cell", "advance", "build_testbed", "check_drives_deliver", "check_placements",
           "collect", "cycle_reference", "load_arm", "run_length", "run_testbed",
           "score_contacts", "sensor_params"]

SENSOR_SIGNALS = names(OUTPUTS)


@dataclass
class ArmModel:
    """The arm alone (continuous plant): kinematics, internal model, design."""

    plant: MultibodyPlant
    instance: Any
    drives: Any
    kinematics: ArmKinematics
    joint_names: list[str]


@dataclass
class Testbed:
    """A built testbed; see :func:`build_testbed`."""

    scenario: Scenario
    diagram: Any
    plant: MultibodyPlant
    scene_graph: Any
    arm_instance: Any
    drives_system: ArmDrivesAndController
    monitor: ContactForceMonitor
    sensor_system: Any
    reference: ReferenceTable
    i_dm_table: np.ndarray
    model: InternalModel
    designs: list
    placed: list
    loggers: dict
    arm_geometry_ids: list
    duration_s: float
    dt: float
    adapt_request_s: float | None
    joint_names: list[str]
    n_joints: int
    meshcat: Any = None
    visualizer: Any = None
    rotors: Any = None      # plant.elastic rotors of elastic joints, None when rigid


@dataclass
class RunResult:
    """Everything a run produced: signals (time first), contacts, scoring."""

    signals: dict[str, np.ndarray]
    events: list
    collisions: list
    false_alarms: list
    obstacle_names: list[str]
    wall_time_s: float
    extra: dict = field(default_factory=dict)


def load_arm(scenario: Scenario) -> ArmModel:
    """The arm alone in a continuous plant, with its drive data and kinematics."""
    plant = MultibodyPlant(0.0)
    instance = add_arm(plant, scenario)
    plant.Finalize()
    drives = drive_data(plant, instance, scenario)
    frame, offset = tcp_frame_and_offset(plant, instance, scenario)
    n = plant.num_velocities()
    task = scenario.arm.cartesian_task or ("pose" if n >= 6 else "position")
    if task not in ("pose", "position"):
        raise ScenarioError(f"{scenario.path}: [arm] cartesian_task: must be 'pose' or "
                            f"'position', got {task!r}")
    kin = ArmKinematics(plant, frame, offset, full_pose=(task == "pose"))
    return ArmModel(plant, instance, drives, kin, [j.name() for j in arm_joints(plant, instance)])


def cycle_reference(scenario: Scenario, arm: ArmModel, dt: float) -> ReferenceTable:
    """The reference table of one cycle of the scenario's program (solved once per process
    for the same program, drives and kinematics: :mod:`drake_plant.plant.reference_cache`)."""
    n = arm.plant.num_velocities()
    home = np.radians(per_joint(f"{scenario.path}: [program] home_deg",
                                scenario.program.home_deg, n))
    return reference_cache.reference(scenario.moves, home, arm.drives, arm.kinematics, dt,
                                     str(scenario.path) + ":")


def sensor_params(scenario: Scenario, n_joints: int, dt: float, cycle_period_s: float):
    """``vcs_fmu.SensorParams`` from ``[sensor]``: n and dt from the testbed; the
    cycle period from the program when learning is given in cycles."""
    from vcs_fmu.params import SensorParams

    d = dict(scenario.sensor)
    if d.get("learning_cycles", 0) and "cycle_period_s" not in d:
        d["cycle_period_s"] = cycle_period_s
    try:
        return SensorParams.from_dict(d, n_joints=n_joints, dt=dt)
    except ValueError as exc:
        raise ScenarioError(f"{scenario.path}: [sensor] {exc}") from None


def run_length(scenario: Scenario, period_s: float, dt: float) -> tuple[float, float | None]:
    """Duration of the run and the adapt-request time, in s."""
    run = scenario.run
    duration = run.duration_s if run.duration_s is not None else run.cycles * period_s
    duration = round(duration / dt) * dt
    req = run.adapt_request_s
    if req is None and run.adapt_request_cycle is not None:
        req = (run.adapt_request_cycle - 1) * period_s
    return duration, req


@dataclass
class Cell:
    """The plant and scene graph of a testbed: arm, obstacles (parked), floor."""

    plant: MultibodyPlant
    scene_graph: Any
    instance: Any
    arm_geometry_ids: list
    placed: list
    rotors: Any = None      # plant.elastic rotors of elastic joints, None when rigid


def add_cell(builder: DiagramBuilder, scenario: Scenario, cycle_period_s: float,
             arm: ArmModel | None = None) -> Cell:
    """Add the scenario's discrete ``MultibodyPlant`` and ``SceneGraph`` to ``builder``:
    the arm (rigid hydroelastic), the rotors of its elastic joints (when ``arm``'s drives
    have any), the obstacles and their floor, the collision filters.

    :func:`build_testbed` wires the drives, sensor and loggers around it; the speed
    benchmark steps it alone (the floor of the testbed's cost)."""
    approx = scenario.run.contact_approximation
    config = MultibodyPlantConfig(time_step=scenario.run.time_step_s,
                                  discrete_contact_approximation=approx,
                                  contact_model="hydroelastic_with_fallback")
    plant, scene_graph = AddMultibodyPlant(config, builder)
    instance = add_arm(plant, scenario)
    rotors = (add_rotors(plant, instance, arm.drives, arm.joint_names, approx,
                         f"{scenario.path}:") if arm is not None and arm.drives.elastic else None)
    arm_geoms = obs.make_arm_rigid_hydroelastic(plant, scene_graph, instance)
    placed = obs.add_obstacles(plant, scenario.obstacles, cycle_period_s,
                               str(scenario.path) + ":")
    floor = obs.add_floor(plant) if placed else None
    plant.Finalize()
    if rotors is not None:
        rotors.finalize()
    filters = scene_graph.collision_filter_manager()
    filters.Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(arm_geoms)))
    pads = [g for p in placed for g in p.pad_ids]
    if pads:    # the arm touches an obstacle's own geometry, never its support pads
        filters.Apply(CollisionFilterDeclaration().ExcludeBetween(GeometrySet(arm_geoms),
                                                                  GeometrySet(pads)))
    if floor is not None:
        filters.Apply(CollisionFilterDeclaration().ExcludeBetween(
            GeometrySet(floor), obs.floor_filter(plant, floor, arm_geoms, placed)))
    joints = arm_joints(plant, instance)
    acts = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices(instance)]
    if [a.joint().name() for a in acts] != [j.name() for j in joints]:
        raise ScenarioError(f"{scenario.arm_path}: actuators must be declared in joint order")
    return Cell(plant, scene_graph, instance, arm_geoms, placed, rotors)


def build_testbed(scenario: Scenario, sensor_system=None, meshcat=None,
                  arm: ArmModel | None = None,
                  reference: ReferenceTable | None = None,
                  drives_backend: str = "auto", check_drives: bool = True) -> Testbed:
    """Build the diagram of a scenario.

    Parameters
    ----------
    scenario : Scenario
        From :func:`drake_plant.scenario.load_scenario`.
    sensor_system : System, optional
        The virtual collision sensor (ports as in :mod:`vcs_fmu.drake`); None: no sensor,
        no reaction.
    meshcat : Meshcat, optional
        Adds a MeshcatVisualizer (30 Hz) for a replay page.
    arm : ArmModel, optional
        A pre-built arm (saves parsing twice).
    reference : ReferenceTable, optional
        The cycle reference of ``scenario`` on ``arm`` (:func:`cycle_reference`),
        if the caller has it already (saves solving the program's inverse
        kinematics twice). Only with ``arm``.
    drives_backend : {"auto", "c", "numpy"}
        Who computes the drives' step (:class:`ArmDrivesAndController` ``backend``):
        the same results to the last bit, C faster.
    check_drives : bool
        Refuse a program the drives cannot deliver (:func:`check_drives_deliver`,
        default); False builds it anyway, for a study of what saturation does.

    Returns
    -------
    Testbed

    Raises
    ------
    ValueError
        Bad scenario values, an obstacle that intersects the arm when placed.
    FileNotFoundError
        A missing arm file.
    """
    dt = scenario.run.time_step_s
    if reference is not None and arm is None:
        raise ValueError("build_testbed: a reference needs the arm it was computed on")
    arm = arm or load_arm(scenario)
    n = arm.plant.num_velocities()
    ref = reference if reference is not None else cycle_reference(scenario, arm, dt)
    model = InternalModel(arm.plant, arm.instance, arm.drives, scenario)
    i_dm = model.table(ref.q, ref.qd, ref.qdd)
    if check_drives:
        check_drives_deliver(scenario, arm, i_dm, dt)
    duration, adapt_s = run_length(scenario, ref.period_s, dt)
    n_steps = int(round(duration / dt))

    d = scenario.drives
    w = f"{scenario.path}: [drives]"
    settings = DriveSettings(
        current_loop_bandwidth_hz=d.current_loop_bandwidth_hz,
        noise_rms_a=np.array(per_joint(f"{w} noise_rms_a", d.noise_rms_a, n)),
        quantization_a=np.array(per_joint(f"{w} quantization_a", d.quantization_a, n)),
        friction_smoothing_rad_s=d.friction_smoothing_rad_s,
        warmup_factor_start=d.warmup_factor_start, warmup_tau_s=d.warmup_tau_s,
        drift_per_hour=d.drift_per_hour, seed=d.seed,
        encoder_counts_per_rev=np.array(per_joint(f"{w} encoder_counts_per_rev",
                                                  d.encoder_counts_per_rev, n)),
        velocity_filter_hz=d.velocity_filter_hz)
    ctx = arm.plant.CreateDefaultContext()
    arm.plant.SetPositions(ctx, ref.q[0])
    inertias = np.diag(arm.plant.CalcMassMatrix(ctx))
    designs = design_all(inertias, arm.drives.viscous_nm_s, arm.drives.torque_constant_nm_a,
                         settings.current_loop_bandwidth_hz, dt, scenario.controller, n,
                         f"{scenario.path}: [controller]")

    builder = DiagramBuilder()
    cell = add_cell(builder, scenario, ref.period_s, arm)
    plant, scene_graph, instance = cell.plant, cell.scene_graph, cell.instance
    arm_geoms, placed = cell.arm_geometry_ids, cell.placed
    rotors = cell.rotors

    drives_sys = builder.AddSystem(ArmDrivesAndController(
        ref, i_dm, model, arm.drives, settings, designs, scenario.reaction, adapt_s, n_steps,
        anti_windup=scenario.controller.anti_windup,
        rotors=rotors, backend=drives_backend))
    drives_sys.set_name("drives_and_controller")
    builder.Connect(plant.get_state_output_port(instance), drives_sys.GetInputPort("arm_state"))
    builder.Connect(drives_sys.GetOutputPort("joint_torque"),
                    plant.get_actuation_input_port(instance))
    if rotors is not None:      # elastic joints: the drives turn the rotors (plant.elastic)
        builder.Connect(plant.get_state_output_port(rotors.instance),
                        drives_sys.GetInputPort("motor_state"))
        builder.Connect(drives_sys.GetOutputPort("motor_torque"),
                        plant.get_actuation_input_port(rotors.instance))
        rotors.set_default_angles(drives_sys.rotor_angles_at_start(ref.q[0]))
    monitor = builder.AddSystem(ContactForceMonitor(plant, instance, [p.bodies for p in placed]))
    monitor.set_name("ground_truth")
    builder.Connect(plant.get_contact_results_output_port(), monitor.GetInputPort(
        "contact_results"))
    builder.Connect(plant.get_generalized_contact_forces_output_port(instance),
                    monitor.GetInputPort("arm_contact_forces"))

    loggers = {}
    loggers["drives_log"] = LogVectorOutput(drives_sys.GetOutputPort("log"), builder, dt)
    loggers["arm_state"] = LogVectorOutput(plant.get_state_output_port(instance), builder, dt)
    loggers["contact_force"] = LogVectorOutput(monitor.GetOutputPort("contact_force"), builder,
                                               dt)
    if sensor_system is not None:
        ack_s = scenario.run.acknowledge_s
        ack = None
        if ack_s is not None and sensor_system.HasInputPort("acknowledge"):
            from vcs_fmu.drake.diagram import AcknowledgeSource

            ack = builder.AddSystem(AcknowledgeSource(
                ack_s if isinstance(ack_s, list) else [ack_s])).get_acknowledge_output_port()
        connect_sensor(
            builder, sensor_system,
            measured_current=drives_sys.GetOutputPort("measured_current"),
            model_current=drives_sys.GetOutputPort("model_current"),
            adapt_request=drives_sys.GetOutputPort("adapt_request"),
            supervision_scale=(drives_sys.GetOutputPort("supervision_scale")
                               if sensor_system.HasInputPort("supervision_scale") else None),
            acknowledge=ack)
        builder.Connect(sensor_system.GetOutputPort("collision_any"),
                        drives_sys.GetInputPort("collision_any"))
        if sensor_system.HasOutputPort("signals"):
            # one logger for every sensor output (the Python system packs them)
            loggers["sensor_signals"] = LogVectorOutput(
                sensor_system.GetOutputPort("signals"), builder, dt)
        else:
            for name in SENSOR_SIGNALS:
                if sensor_system.HasOutputPort(name):
                    loggers[name] = LogVectorOutput(sensor_system.GetOutputPort(name), builder,
                                                    dt)
    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

        params = MeshcatVisualizerParams()
        params.publish_period = 1.0 / 30.0
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    diagram = builder.Build()
    tb = Testbed(scenario=scenario, diagram=diagram, plant=plant, scene_graph=scene_graph,
                 arm_instance=instance, drives_system=drives_sys, monitor=monitor,
                 sensor_system=sensor_system, reference=ref, i_dm_table=i_dm, model=model,
                 designs=designs, placed=placed, loggers=loggers, arm_geometry_ids=arm_geoms,
                 duration_s=duration, dt=dt, adapt_request_s=adapt_s, joint_names=arm.joint_names,
                 n_joints=n, meshcat=meshcat, visualizer=visualizer, rotors=rotors)
    check_placements(tb)
    return tb


def check_drives_deliver(scenario: Scenario, arm: ArmModel, i_dm: np.ndarray, dt: float) -> None:
    """Refuse a program whose feedforward current (the internal model's, eq. 2) exceeds a
    drive's current limit: the arm cannot run it, and the run would look like one that
    did. The message names the joint, the torque needed and the key to set."""
    d = arm.drives
    peak = np.max(np.abs(i_dm), axis=0)
    over = np.flatnonzero(peak > d.current_limit_a)
    if not over.size:
        return
    j = int(over[np.argmax(peak[over] / d.current_limit_a[over])])
    k = int(np.argmax(np.abs(i_dm[:, j])))
    k_t = d.torque_constant_nm_a[j]
    others = f" (and {', '.join(arm.joint_names[i] for i in over if i != j)})" \
        if over.size > 1 else ""
    raise ScenarioError(
        f"{scenario.path}: [drives] current_limit_a: joint {arm.joint_names[j]!r}{others} "
        f"needs {peak[j] * k_t:.3g} N m at {k * dt:.3f} s of the cycle (the internal model: "
        f"{peak[j]:.3g} A at {k_t:g} N m/A), more than its drive delivers (current_limit_a "
        f"{d.current_limit_a[j]:g} A x torque_constant_nm_a {k_t:g} = "
        f"{d.current_limit_a[j] * k_t:.3g} N m); set current_limit_a >= "
        f"{1.2 * peak[j]:.3g} for it, or a larger torque_constant_nm_a, or slower moves")


def _arm_q_at(tb: Testbed, t: float) -> np.ndarray:
    return tb.reference.q[tb.reference.index(t)]


def check_placements(tb: Testbed) -> None:
    """Raise ``ValueError`` if an obstacle is placed after the end of the run or intersects
    the arm when it is placed."""
    context = tb.diagram.CreateDefaultContext()
    pc = tb.plant.GetMyMutableContextFromRoot(context)
    sc = tb.scene_graph.GetMyContextFromRoot(context)
    obs.park_all(tb.plant, pc, tb.placed)
    for ob in tb.placed:
        if ob.place_time_s >= tb.duration_s:
            key = "place_cycle" if ob.spec.place_cycle is not None else "place_time_s"
            raise ScenarioError(
                f"{tb.scenario.path}: [[obstacles]] {ob.spec.name!r} {key}: placed at t = "
                f"{ob.place_time_s:.3f} s, not before the end of the run "
                f"({tb.duration_s:.3f} s); the obstacle would never be placed")
        tb.plant.SetPositions(pc, tb.arm_instance, _arm_q_at(tb, ob.place_time_s))
        obs.place(tb.plant, pc, ob)
        hits = obs.intersections(tb.plant, tb.scene_graph, pc, sc, tb.arm_geometry_ids,
                                 ob.bodies)
        if hits:
            arm_body, ob_body, depth = hits[0]
            raise ScenarioError(
                f"{tb.scenario.path}: [[obstacles]] {ob.spec.name!r}: intersects the arm "
                f"(link {arm_body!r} inside {ob_body!r} by {depth * 1000:.0f} mm) when placed "
                f"at t = {ob.place_time_s:.3f} s; move it (position_m) or change place_cycle / "
                f"place_time_s")


def run_testbed(tb: Testbed, progress: Callable[[float, float], None] | None = None,
                chunk_s: float = 0.25) -> RunResult:
    """Simulate the testbed for its duration and score the sensor against the truth.

    Parameters
    ----------
    tb : Testbed
    progress : callable, optional
        ``progress(t_sim_s, duration_s)`` after each chunk.
    chunk_s : float
        Simulated time between progress calls, in s.
    """
    simulator = Simulator(tb.diagram)
    context = simulator.get_mutable_context()
    pc = tb.plant.GetMyMutableContextFromRoot(context)
    tb.plant.SetPositions(pc, tb.arm_instance, tb.reference.q[0])
    tb.plant.SetVelocities(pc, tb.arm_instance, np.zeros(tb.n_joints))
    obs.park_all(tb.plant, pc, tb.placed)
    dc = tb.drives_system.GetMyMutableContextFromRoot(context)
    tb.drives_system.set_initial_state(dc, tb.reference.q[0])
    if tb.meshcat is not None:
        tb.visualizer.StartRecording()
    simulator.Initialize()
    report = None if progress is None else (lambda t: progress(t, tb.duration_s))
    wall_s, sleep_log, brakes = advance(tb, simulator, chunk_s, after_chunk=report)
    if tb.meshcat is not None:
        tb.visualizer.StopRecording()
        tb.visualizer.PublishRecording()
    res = collect(tb, context, wall_s)
    res.extra["sleep_wake"] = sleep_log
    res.extra["brakes"] = brakes
    return res


def advance(tb: Testbed, simulator, chunk_s: float = 0.25,
            actions: list[tuple[float, Callable[[], None]]] | None = None,
            after_chunk: Callable[[float], None] | None = None) -> tuple[float, list[dict]]:
    """Advance an initialised simulator of ``tb`` to the end of its run.

    The events between steps (placements, ``actions`` as ``(time_s, fn)``, sleeping
    obstacles, the holding brakes after a reaction) are
    :class:`~drake_plant.schedule.RunSchedule`'s; ``after_chunk(t)`` is called every
    ``chunk_s`` of simulated time and at the end.

    Returns the wall time of the loop (s), the sleep/wake changes (``time``,
    ``obstacle``, ``change``) and the brakes' record (None if they never engaged:
    ``time_s``, ``max_joint_speed_rad_s`` just before the joints were locked).
    """
    schedule = RunSchedule(tb, simulator.get_mutable_context(), chunk_s, actions)
    t0 = wall.perf_counter()
    while not schedule.finished:
        t = schedule.next_time()
        simulator.AdvanceTo(t)
        schedule.act(t)
        if after_chunk is not None and schedule.report_due:
            after_chunk(t)
    wall_s = wall.perf_counter() - t0
    return wall_s, schedule.sleep_log(), schedule.brakes


def collect(tb: Testbed, context, wall_s: float) -> RunResult:
    """Gather the logs of a finished run into arrays and score it."""
    n = tb.n_joints
    signals: dict[str, np.ndarray] = {}
    time = None
    for name, logger in tb.loggers.items():
        log = logger.FindLog(context)
        data = log.data().T.copy()
        if time is None:
            time = log.sample_times().copy()
        signals[name] = data[: len(time)]
    signals["time"] = time
    if "sensor_signals" in signals:
        from vcs_fmu.drake import unpack_signals

        packed = unpack_signals(signals.pop("sensor_signals"), n)
        signals.update({k: v for k, v in packed.items() if k in SENSOR_SIGNALS})
        for key in ("collision_any", "adapt_state"):
            signals[key] = signals[key][:, None]      # as logged from a size-1 port
    signals.update(tb.drives_system.split_log(signals.pop("drives_log")))
    state = signals.pop("arm_state")
    signals["position"] = state[:, :n]
    signals["velocity"] = state[:, n:]
    for key in ("collision_any", "adapt_state"):
        if key in signals:
            signals[key] = signals[key][:, 0]
    names = [p.spec.name for p in tb.placed]
    force = signals["contact_force"][:, : len(names)] if names else np.zeros((len(time), 0))
    signals["contact_force"] = force
    run = tb.scenario.run
    all_events = contact_events(time, force, names, run.contact_threshold_n,
                                run.contact_gap_s)
    events = [ev for ev in all_events if ev.peak_contact_force >= run.min_collision_force_n]
    collision = signals.get("collision", np.zeros((len(time), n)))
    collisions, touches, false_alarms = score_contacts(
        time, collision > 0.5, all_events, run.min_collision_force_n, run.detection_window_s)
    dc = tb.drives_system.GetMyContextFromRoot(context)
    drives_final = tb.drives_system.named_state(tb.drives_system.state_vector(dc))
    pc = tb.plant.GetMyContextFromRoot(context)
    final = {p.spec.name: tb.plant.EvalBodyPoseInWorld(pc, p.body).translation().tolist()
             for p in tb.placed}
    return RunResult(signals=signals, events=events, collisions=collisions,
                     false_alarms=false_alarms, obstacle_names=names, wall_time_s=wall_s,
                     extra={"final_obstacle_position_m": final, "touches": touches,
                            "drives_final_state": drives_final})


def score_contacts(time, flags, events, min_force_n: float, window_s: float):
    """Score the sensor's flags against every contact of the ground truth.

    A contact whose force reaches ``min_force_n`` is a collision; a lighter one
    (a fingertip brushing a box, a box settling against the stopped arm) is a
    touch. Both are scored alike (:func:`vcs_fmu.results.score_detections`): a flag
    raised during a touch is that touch detected, never a false alarm.

    Returns
    -------
    collisions, touches : list of dict
        As ``score_detections``' collisions (``detected``, ``detection_time``, ...).
    false_alarms : list of dict
        Flags during no contact: ``time``, ``axes``.
    """
    from vcs_fmu.results import score_detections

    scored, false_alarms = score_detections(
        time, flags,
        [dict(onset_time=ev.onset_time, end_time=ev.end_time, obstacle=ev.obstacle,
              peak_contact_force=ev.peak_contact_force) for ev in events],
        window_s=window_s)
    heavy = [ev.peak_contact_force >= min_force_n for ev in events]
    collisions = [c for c, h in zip(scored, heavy, strict=True) if h]
    touches = [c for c, h in zip(scored, heavy, strict=True) if not h]
    return collisions, touches, false_alarms


def adaptation_summary(tb: Testbed, res: RunResult) -> dict:
    """``adaptation`` of result.json: requested, set_time, final coll_bias per joint.

    ``set_time`` is read from the sensor's own ``adapt_state`` output (every
    implementation has it, the FMU's included): the first sample after LEARNING,
    where the Set service applied the learned sensitivity (Section 4).
    """
    sig = res.signals
    out = {"requested": tb.adapt_request_s is not None and tb.adapt_request_s < tb.duration_s,
           "request_time": tb.adapt_request_s, "set_time": None, "coll_bias": None}
    if "coll_bias" in sig:
        out["coll_bias"] = [float(v) for v in sig["coll_bias"][-1]]
    if "adapt_state" in sig and out["requested"]:
        learning = np.asarray(sig["adapt_state"]) == AdaptState.LEARNING
        first = int(np.argmax(learning))
        if learning[first]:
            after = np.flatnonzero(~learning[first:])
            if after.size:
                out["set_time"] = float(sig["time"][first + after[0]])
    return out
