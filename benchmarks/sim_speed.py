"""Simulation speed of the testbed: simulated seconds per wall-clock second.

Every figure is printed with its goal (issue 13) and beside the floor:

- **floor**: the same ``MultibodyPlant`` and ``SceneGraph`` as the scenario's
  testbed (:func:`drake_plant.testbed.add_cell`: arm, obstacles parked as at
  the start, floor, filters), stepped with fixed actuation (the arm's gravity
  torque at the start pose) and no Python system, in one ``AdvanceTo``. No
  testbed can be faster than this; the aim is the full testbed within
  1.5 x of it.
- **testbed alone** (no sensor), **python / c / fmu sensor in the loop**:
  ``simulate_scenario`` without outputs, the loop only (``RunResult.wall_time_s``).
- **whole process**: ``vcs simulate SCENARIO --sensor S`` as a user runs it,
  start-up, trace.csv and plots included (wall time of the child process).

The machine may be shared: each round measures every figure once, one after
the other, and the rounds are repeated (``--repeat``); the summary gives the
median, best and worst of each, and the median ratio of its wall time to the
floor's within the same round (ratios hold up better than rates on a busy
machine).

Usage::

    .venv/bin/python benchmarks/sim_speed.py [SCENARIO.toml] [--cycles N]
        [--sensor python|c|fmu|none|all] [--process c,python|none] [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

#: Goals of issue 13, simulated s per wall s (None: no goal, shown for comparison).
GOALS = {"floor": None, "none": None, "python": 5.0, "c": 10.0, "fmu": None,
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


def measure_floor(path: Path, cycles: float | None) -> tuple[float, float]:
    """(simulated s, wall s) of the plant and scene graph alone, fixed actuation."""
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
    t0 = time.perf_counter()
    simulator.AdvanceTo(duration)
    return duration, time.perf_counter() - t0


def measure(path: Path, sensor: str, cycles: float | None) -> tuple[float, float, float]:
    """(simulated s, wall s of the simulation loop, wall s including set-up)."""
    from drake_plant.simulate import simulate_scenario

    sc = _scenario(path, cycles)
    t0 = time.perf_counter()
    _result, res, tb = simulate_scenario(sc, sensor=sensor, out_dir=None, plots=False,
                                         write_trace=False)
    total = time.perf_counter() - t0
    return tb.duration_s, res.wall_time_s, total


def measure_process(path: Path, sensor: str, cycles: float | None) -> tuple[float, float]:
    """(simulated s, wall s) of a whole ``vcs simulate`` child process with its outputs."""
    import json

    sc_path = path
    with tempfile.TemporaryDirectory(prefix="vcs-bench-") as tmp:
        if cycles is not None:      # a copy of the scenario with the run shortened
            sc_path = Path(tmp) / path.name
            sc_path.write_text(f"extends = {str(path.resolve())!r}\n[run]\ncycles = {cycles}\n")
        out = Path(tmp) / "out"
        vcs = Path(sys.executable).with_name("vcs")
        t0 = time.perf_counter()
        subprocess.run([str(vcs), "simulate", str(sc_path), "--sensor", sensor, "--out", str(out),
                        "--quiet"], check=True, stdout=subprocess.DEVNULL)
        wall_s = time.perf_counter() - t0
        duration = json.loads((out / "result.json").read_text())["duration"]
    return duration, wall_s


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
    args = parser.parse_args()
    if args.repeat < 1:
        parser.error("--repeat: at least 1")
    sensors = ["none", "python", "c", "fmu"] if args.sensor == "all" else [args.sensor]
    procs = [] if args.process == "none" else [s.strip() for s in args.process.split(",")]
    path = Path(args.scenario)
    figures = ["floor", *sensors, *(f"process {s}" for s in procs)]
    print(f"scenario {args.scenario}")
    rates: dict[str, list[float]] = {f: [] for f in figures}
    ratio: dict[str, list[float]] = {f: [] for f in figures}
    for r in range(args.repeat):
        floor_wall = None
        for fig in list(figures):
            extra = ""
            try:
                if fig == "floor":
                    sim, loop = measure_floor(path, args.cycles)
                    floor_wall = loop / sim
                elif fig.startswith("process "):
                    sim, loop = measure_process(path, fig.split()[1], args.cycles)
                else:
                    sim, loop, total = measure(path, fig, args.cycles)
                    extra = f"; set-up {total - loop:.1f} s"
            except (ValueError, subprocess.CalledProcessError) as exc:
                print(f"  {fig:15s}: skipped ({exc})")
                figures.remove(fig)
                continue
            rates[fig].append(sim / loop)
            x = (loop / sim) / floor_wall if floor_wall else float("nan")
            ratio[fig].append(x)
            print(f"  round {r + 1} {fig:15s}: {sim:6.1f} simulated s in {loop:6.1f} wall s -> "
                  f"{sim / loop:5.1f} simulated s per wall s ({1e6 * loop / (sim / 1e-3):4.0f} "
                  f"us per 1 ms step, {x:4.2f} x floor{extra})", flush=True)
    print(f"summary over {args.repeat} round(s), simulated s per wall s; x floor = wall time "
          f"over the floor's in the same round (aim: testbed within {FLOOR_FACTOR_GOAL} x):")
    for fig in figures:
        goal = GOALS.get(fig)
        met = "" if goal is None else (
            f"goal >= {goal:g}: {'met' if statistics.median(rates[fig]) >= goal else 'NOT met'}")
        print(f"  {fig:15s}: median {statistics.median(rates[fig]):5.1f}, best "
              f"{max(rates[fig]):5.1f}, worst {min(rates[fig]):5.1f}; "
              f"{statistics.median(ratio[fig]):4.2f} x floor  {met}")


if __name__ == "__main__":
    main()
