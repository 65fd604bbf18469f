"""Simulation speed of the testbed: simulated seconds per wall-clock second.

Every figure is printed with its goal (issue 13) and beside the floor:

- **floor**: the same ``MultibodyPlant`` and ``SceneGraph`` as the scenario's
  testbed (:func:`drake_plant.testbed.add_cell`: arm, obstacles parked as at
  the start, floor, filters), stepped with fixed actuation (the arm's gravity
  torque at the start pose) and no Python system, in one ``AdvanceTo``. No
  testbed can be faster than this; the aim is the full testbed within
  1.5 x of it.
- **floor moving**: the same plant and scene graph moving along the program
  (obstacles parked), driven by Drake's own C++ systems (reference source, PID,
  feedforward): the plant's cost of the motion with no Python system, the floor
  of the testbed's free phase.
- **testbed alone** (no sensor), **python / c / fmu sensor in the loop**:
  ``simulate_scenario`` without outputs, the loop only (``RunResult.wall_time_s``).
- **whole process**: ``vcs simulate SCENARIO --sensor S`` as a user runs it,
  start-up, trace.csv and plots included (wall time of the child process).

Every figure is measured in a fresh Python process. The machine may be
shared: each round measures every figure once, one after the other, and the
rounds are repeated (``--repeat``); the summary gives the median, best and
worst of each, the median ratio of its wall time to the floor's within the
same round, and the simulated seconds per CPU second (set-up included), which
a busy machine disturbs less than wall time. ``--before DIR`` measures every
figure also with the code of another checkout, in the same rounds (before
and after a change, in one run). A scenario inside this checkout is read, for
the other checkout, from the same path in it (its own version of the file:
``scenarios/default.toml`` is each checkout's default scenario).

Usage::

    .venv/bin/python benchmarks/sim_speed.py [SCENARIO.toml] [--cycles N]
        [--sensor python|c|fmu|none|all] [--process c,python|none] [--repeat N]
        [--before DIR]
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

#: Goals of issue 13, simulated s per wall s (None: no goal, shown for comparison).
GOALS = {"floor": None, "floor moving": None, "none": None, "python": 5.0, "c": 10.0, "fmu": None,
         "process c": 5.0, "process python": 5.0}
#: The full testbed should be within this factor of the floor (wall time).
FLOOR_FACTOR_GOAL = 1.5


def _scenario(path: Path, cycles: float | None):
    from drake_plant.scenario import load_scenario

    sc = load_scenario(path)
    if cycles is not None:
        sc.run.cycles = cycles
        sc.run.duration_s = None
    return sc


def measure_floor(path: Path, cycles: float | None) -> tuple[float, float, float, float]:
    """(simulated s, wall s, wall s, CPU s) of the plant and scene graph alone, fixed
    actuation (the loop only: the set-up is not the floor's)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from drake_plant.plant import obstacles as obs
    from drake_plant.testbed import add_cell, cycle_reference, load_arm, run_length

    sc = _scenario(path, cycles)
    dt = sc.run.time_step_s
    arm = load_arm(sc)
    ref = cycle_reference(sc, arm, dt)
    duration, _ = run_length(sc, ref.period_s, dt)
    builder = DiagramBuilder()
    cell = add_cell(builder, sc, ref.period_s)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant = cell.plant
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(pc, cell.instance, ref.q[0])
    obs.park_all(plant, pc, cell.placed)
    # hold the start pose: the gravity torque of the arm's joints, fixed
    tau_g = plant.CalcGravityGeneralizedForces(pc)
    v_arm = plant.GetVelocities(pc, cell.instance)       # shape only
    sel = np.zeros(plant.num_velocities(), bool)
    plant.SetVelocities(pc, cell.instance, np.ones_like(v_arm))
    sel[:] = plant.GetVelocities(pc) > 0.5
    plant.SetVelocities(pc, cell.instance, np.zeros_like(v_arm))
    plant.get_actuation_input_port(cell.instance).FixValue(pc, -tau_g[sel])
    simulator.Initialize()
    t0, c0 = time.perf_counter(), time.process_time()
    simulator.AdvanceTo(duration)
    wall_s = time.perf_counter() - t0
    return duration, wall_s, wall_s, time.process_time() - c0


def measure_floor_moving(path: Path, cycles: float | None) -> tuple[float, float, float, float]:
    """(simulated s, wall s, wall s, CPU s) of the same plant and scene graph moving along the
    scenario's program, obstacles parked, driven by Drake's own C++ systems only: a
    ``TrajectorySource`` of the cycle's reference, a ``PidController`` with the drives' gains
    (in torque: K_I Kp, K_I Ki, K_I Kd) and the internal model's feedforward torque
    (K_I I_DM). The plant's own cost of the motion, without any Python system: the floor of
    the testbed's free phase."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.controllers import PidController
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Adder, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from drake_plant.plant import obstacles as obs
    from drake_plant.testbed import add_cell, build_testbed, load_arm, run_length

    sc = _scenario(path, cycles)
    dt = sc.run.time_step_s
    arm = load_arm(sc)
    bare = copy.copy(sc)
    bare.obstacles = []         # (a shortened run may end before the placements)
    tb = build_testbed(bare, None, arm=arm)       # the drives' gains and the reference
    drives = tb.drives_system
    ref = tb.reference
    duration, _ = run_length(sc, ref.period_s, dt)
    steps = int(round(duration / dt)) + 2
    rows = np.arange(steps) % ref.n_samples
    t = np.arange(steps) * dt
    desired = np.hstack([ref.q[rows], ref.qd[rows]]).T
    feedforward = (drives.k_i * tb.i_dm_table[rows]).T
    builder = DiagramBuilder()
    cell = add_cell(builder, sc, ref.period_s)
    plant = cell.plant
    k_i = drives.k_i
    pid = builder.AddSystem(PidController(k_i * drives.kp, k_i * drives.ki, k_i * drives.kd))
    src = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(t, desired)))
    ff = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(t, feedforward)))
    add = builder.AddSystem(Adder(2, tb.n_joints))
    builder.Connect(plant.get_state_output_port(cell.instance),
                    pid.get_input_port_estimated_state())
    builder.Connect(src.get_output_port(), pid.get_input_port_desired_state())
    builder.Connect(pid.get_output_port_control(), add.get_input_port(0))
    builder.Connect(ff.get_output_port(), add.get_input_port(1))
    builder.Connect(add.get_output_port(), plant.get_actuation_input_port(cell.instance))
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(pc, cell.instance, ref.q[0])
    obs.park_all(plant, pc, cell.placed)
    simulator.Initialize()
    t0, c0 = time.perf_counter(), time.process_time()
    simulator.AdvanceTo(duration)
    wall_s = time.perf_counter() - t0
    return duration, wall_s, wall_s, time.process_time() - c0


class _ChunkClock:
    """Stands in for ``vcs_fmu.progress.SimulatedTimeProgress``: the wall time at every progress
    call of the loop (each chunk of simulated time), to split the loop's cost by phase."""

    marks: list[tuple[float, float]] = []

    def __init__(self, enabled: bool = False, *args, **kwargs) -> None:
        _ChunkClock.marks = [(0.0, time.perf_counter())]

    def __call__(self, t_sim: float, duration: float) -> None:
        _ChunkClock.marks.append((t_sim, time.perf_counter()))

    def done(self) -> None:
        pass


def phases(marks: list[tuple[float, float]], t: np.ndarray, contact: np.ndarray | None,
           dt: float) -> tuple[float, float, float]:
    """(us per step of the chunks without contact, of the chunks with contact, share of
    simulated time in contact) from the chunk clock and the logged contact force; NaN
    where a phase is absent."""
    free = [0.0, 0.0]
    touch = [0.0, 0.0]
    for (t0, w0), (t1, w1) in zip(marks[:-1], marks[1:], strict=True):
        steps = (t1 - t0) / dt
        if steps <= 0:
            continue
        sel = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
        hit = contact is not None and bool(np.any(contact[sel] > 1.0))
        acc = touch if hit else free
        acc[0] += w1 - w0
        acc[1] += steps
    total = free[1] + touch[1]
    return (1e6 * free[0] / free[1] if free[1] else float("nan"),
            1e6 * touch[0] / touch[1] if touch[1] else float("nan"),
            touch[1] / total if total else float("nan"))


def measure(path: Path, sensor: str, cycles: float | None) -> tuple[float, ...]:
    """(simulated s, wall s of the simulation loop, wall s including set-up, CPU s of this
    process including set-up, us per step without contact, with contact, share of the
    run in contact)."""
    import drake_plant.simulate as simulate

    sc = _scenario(path, cycles)
    simulate.SimulatedTimeProgress = _ChunkClock   # the loop reports each chunk to it
    t0, c0 = time.perf_counter(), time.process_time()
    _result, res, tb = simulate.simulate_scenario(sc, sensor=sensor, out_dir=None, plots=False,
                                                  write_trace=False, quiet=False)
    wall_total, cpu = time.perf_counter() - t0, time.process_time() - c0
    sig = res.signals
    force = sig.get("contact_force")
    contact = None if force is None or not np.size(force) else np.max(
        np.asarray(force).reshape(len(sig["time"]), -1), axis=1)
    return (tb.duration_s, res.wall_time_s, wall_total, cpu,
            *phases(_ChunkClock.marks, np.asarray(sig["time"]), contact, tb.dt))


def measure_process(path: Path, sensor: str, cycles: float | None,
                    tree: Path | None = None) -> tuple[float, float, float, float]:
    """(simulated s, wall s, wall s, CPU s) of a whole ``vcs simulate`` child process
    (``python -m vcs_cli``, as the ``vcs`` script runs it; ``vcs_fmu.cli`` in a checkout
    that has no ``vcs_cli``) with its outputs; with ``tree``, the code of that checkout."""
    import json
    import resource

    sc_path = path
    with tempfile.TemporaryDirectory(prefix="vcs-bench-") as tmp:
        if cycles is not None:      # a copy of the scenario with the run shortened
            sc_path = Path(tmp) / path.name
            sc_path.write_text(f"extends = {str(path.resolve())!r}\n[run]\ncycles = {cycles}\n")
        out = Path(tmp) / "out"
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        entry = "vcs_cli" if ((tree or ROOT) / "vcs_cli").is_dir() else "vcs_fmu.cli"
        subprocess.run([sys.executable, "-m", entry, "simulate", str(sc_path),
                        "--sensor", sensor, "--out", str(out), "--quiet"], check=True,
                       stdout=subprocess.DEVNULL, env=_env(tree), cwd=tree or ROOT)
        wall_s = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        duration = json.loads((out / "result.json").read_text())["duration"]
    return duration, wall_s, wall_s, cpu_s


def _env(tree: Path | None) -> dict:
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")])
    return env


def scenario_in(tree: Path | None, path: Path) -> Path:
    """``path`` as ``tree`` has it: a file inside this checkout maps to the same relative
    path in ``tree``; any other file is used as it is."""
    if tree is None:
        return path
    try:
        return tree / path.relative_to(ROOT)
    except ValueError:
        return path


def measure_in_child(fig: str, path: Path, cycles: float | None,
                     tree: Path | None) -> tuple[float, float, float, float]:
    """One figure measured in a fresh Python process, with the code of ``tree`` (default:
    this checkout) and its copy of the scenario (:func:`scenario_in`): (simulated s, loop
    wall s, wall s with set-up, CPU s)."""
    path = scenario_in(tree, path)
    if fig.startswith("process "):
        return measure_process(path, fig.split()[1], cycles, tree)
    call = ("measure_floor(path, cycles)" if fig == "floor"
            else "measure_floor_moving(path, cycles)" if fig == "floor moving"
            else f"measure(path, {fig!r}, cycles)")
    code = (f"import sys, json; sys.path.insert(1, {str(Path(__file__).parent)!r}); "
            f"from pathlib import Path; import sim_speed as b; path = Path({str(path)!r}); "
            f"cycles = {cycles!r}; print(json.dumps(b.{call}))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=_env(tree), cwd=tree or ROOT)
    if proc.returncode != 0:
        raise ValueError(proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed")
    return tuple(json.loads(proc.stdout.strip().splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "default.toml"))
    parser.add_argument("--cycles", type=float, default=None,
                        help="cycles to run (default: the scenario's)")
    parser.add_argument("--sensor", default="all", choices=["python", "c", "fmu", "none", "all"],
                        help="sensors in the loop to measure (default all)")
    parser.add_argument("--process", default="c,python",
                        help="sensors of the whole-process figure, comma separated, or 'none' "
                             "(default c,python)")
    parser.add_argument("--repeat", type=int, default=3, help="rounds (default 3)")
    parser.add_argument("--before", default=None, metavar="DIR",
                        help="also measure every figure but the floor with the code of this "
                             "checkout (e.g. a `git worktree` of main), in the same rounds")
    args = parser.parse_args()
    if args.repeat < 1:
        parser.error("--repeat: at least 1")
    sensors = ["none", "python", "c", "fmu"] if args.sensor == "all" else [args.sensor]
    procs = [] if args.process == "none" else [s.strip() for s in args.process.split(",")]
    path = Path(args.scenario).resolve()
    dt = _scenario(path, None).run.time_step_s
    trees = {"after": None} if args.before is None else {
        "before": Path(args.before).resolve(), "after": None}
    figures = [("floor", "after"), ("floor moving", "after")] + [
        (f, t) for f in [*sensors, *(f"process {s}" for s in procs)] for t in trees]
    print(f"scenario {args.scenario}; every figure in a fresh process; the floor: same plant "
          f"and scene graph, fixed actuation, no Python system; the moving floor: the same "
          f"along the program, driven by Drake's C++ systems only")
    for which, tree in trees.items():
        if tree is not None:
            print(f"  {which}: code and scenario of {tree} ({scenario_in(tree, path)})")
    rates: dict = {f: [] for f in figures}
    cpu_rates: dict = {f: [] for f in figures}
    ratio: dict = {f: [] for f in figures}
    phase_us: dict = {f: [] for f in figures}
    for r in range(args.repeat):
        floor_wall = None
        for key in list(figures):
            fig, which = key
            try:
                sim, loop, total, cpu, *split = measure_in_child(fig, path, args.cycles,
                                                                 trees[which])
            except (ValueError, subprocess.CalledProcessError) as exc:
                print(f"  {fig} ({which}): skipped ({exc})")
                figures.remove(key)
                continue
            if fig == "floor":
                floor_wall = loop / sim
            rates[key].append(sim / loop)
            cpu_rates[key].append(sim / cpu)
            x = (loop / sim) / floor_wall if floor_wall else float("nan")
            ratio[key].append(x)
            setup = "" if fig == "floor" or fig.startswith("process") else (
                f"; set-up {total - loop:.1f} s")
            label = f"{fig} ({which})" if args.before else fig
            print(f"  round {r + 1} {label:24s}: {sim:5.1f} simulated s in {loop:5.1f} wall s "
                  f"-> {sim / loop:5.1f} per wall s ({1e6 * loop * dt / sim:4.0f} us per "
                  f"{1e3 * dt:g} ms step, {x:4.2f} x floor{setup}); {sim / cpu:5.1f} per CPU s",
                  flush=True)
            if split and floor_wall:
                free_us, touch_us, share = split
                phase_us[key].append((free_us, touch_us))
                floor_us = 1e6 * floor_wall * dt
                print(f"      the loop by phase: {free_us:4.0f} us per step without contact "
                      f"({free_us / floor_us:4.2f} x floor), {touch_us:4.0f} us per "
                      f"step in contact ({touch_us / floor_us:4.2f} x floor), "
                      f"{100 * share:.0f} % of the run in contact", flush=True)
    print(f"summary over {args.repeat} round(s): simulated s per wall s (median, best, worst); "
          f"x floor = wall time over the floor's in the same round (aim: the testbed within "
          f"{FLOOR_FACTOR_GOAL} x); simulated s per CPU s (median; the loop and set-up of the "
          f"process, robust to a shared machine):")
    for key in figures:
        fig, which = key
        goal = GOALS.get(fig)
        med = statistics.median(rates[key])
        met = "" if goal is None else f"  goal >= {goal:g}: {'met' if med >= goal else 'NOT met'}"
        label = f"{fig} ({which})" if args.before else fig
        print(f"  {label:24s}: {med:5.1f}, {max(rates[key]):5.1f}, {min(rates[key]):5.1f}; "
              f"{statistics.median(ratio[key]):5.2f} x floor; "
              f"{statistics.median(cpu_rates[key]):5.1f} per CPU s{met}")
        if phase_us[key]:
            free = statistics.median(p[0] for p in phase_us[key])
            touch = statistics.median(p[1] for p in phase_us[key])
            print(f"  {'':24s}  by phase (median): {free:4.0f} us per step without contact, "
                  f"{touch:4.0f} us per step in contact")


if __name__ == "__main__":
    main()
