"""Simulation speed of the testbed: simulated seconds per wall-clock second.

Runs the default scenario (or the one given) with each sensor in the loop and
prints the ratio (goal: at least 5), and the testbed alone (no sensor) for
comparison, so the cost of the sensor implementation is visible. The machine
may be shared: each round runs every sensor once, one after the other, and the
rounds are repeated (``--repeat``); the summary gives the median and the best
round of each, and the ratio of each sensor's wall time to the testbed alone
within the same round.

Usage::

    .venv/bin/python benchmarks/sim_speed.py [SCENARIO.toml] [--cycles N]
        [--sensor python|c|fmu|none|all] [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def measure(path: Path, sensor: str, cycles: float | None) -> tuple[float, float, float]:
    """(simulated s, wall s of the simulation loop, wall s including set-up)."""
    from drake_plant.scenario import load_scenario
    from drake_plant.simulate import simulate_scenario

    sc = load_scenario(path)
    if cycles is not None:
        sc.run.cycles = cycles
        sc.run.duration_s = None
    t0 = time.perf_counter()
    result, res, tb = simulate_scenario(sc, sensor=sensor, out_dir=None, plots=False,
                                        write_trace=False)
    total = time.perf_counter() - t0
    return tb.duration_s, res.wall_time_s, total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "default.toml"))
    parser.add_argument("--cycles", type=float, default=None,
                        help="cycles to run (default: the scenario's)")
    parser.add_argument("--sensor", default="all", choices=["python", "c", "fmu", "none", "all"])
    parser.add_argument("--repeat", type=int, default=3, help="rounds (default 3)")
    args = parser.parse_args()
    if args.repeat < 1:
        parser.error("--repeat: at least 1")
    sensors = ["none", "python", "c", "fmu"] if args.sensor == "all" else [args.sensor]
    print(f"scenario {args.scenario}")
    rates: dict[str, list[float]] = {s: [] for s in sensors}
    walls: dict[str, list[float]] = {s: [] for s in sensors}
    sim = 0.0
    for r in range(args.repeat):
        for sensor in list(sensors):
            try:
                sim, loop, total = measure(Path(args.scenario), sensor, args.cycles)
            except ValueError as exc:
                print(f"  sensor {sensor:6s}: skipped ({exc})")
                sensors.remove(sensor)
                continue
            rates[sensor].append(sim / loop)
            walls[sensor].append(loop)
            label = "testbed only" if sensor == "none" else f"{sensor} sensor in the loop"
            print(f"  round {r + 1} sensor {sensor:6s}: {sim:6.1f} simulated s in {loop:6.1f} "
                  f"wall s -> {sim / loop:4.1f} simulated s per wall s ({label}; "
                  f"{1e6 * loop / (sim / 1e-3):.0f} us per 1 ms step; set-up "
                  f"{total - loop:.1f} s)", flush=True)
    print(f"summary over {args.repeat} round(s), simulated s per wall s (goal: at least 5):")
    for sensor in sensors:
        line = (f"  {sensor:6s}: median {statistics.median(rates[sensor]):4.1f}, "
                f"best {max(rates[sensor]):4.1f}, worst {min(rates[sensor]):4.1f}")
        if sensor != "none" and "none" in sensors:
            ratio = [w / b for w, b in zip(walls[sensor], walls["none"], strict=True)]
            line += (f"; wall time / testbed alone in the same round: median "
                     f"{statistics.median(ratio):.2f}")
        print(line)


if __name__ == "__main__":
    main()
