"""Per-step cost of the testbed's drives: numpy reference against the C arithmetic.

Builds the drives system of a scenario (default ``scenarios/default.toml``) alone,
fixes its inputs at the start pose, and times its two per-step Python calls as
Drake makes them at every 1 ms step: the discrete update (``_update`` /
``_update_c``) and the ``joint_torque`` output (``_calc_torque`` /
``_calc_torque_c``), on the normal path (no reaction). Also times a bare
ctypes call of the C kernel (the binding's overhead). Prints microseconds per
call, best of ``--repeat`` rounds (the machine may be shared).

Usage::

    .venv/bin/python benchmarks/drives_speed.py [SCENARIO.toml] [--calls N] [--repeat N]
"""

from __future__ import annotations

import argparse
import time
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _best_us(fn, calls: int, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "default.toml"))
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()

    from pydrake.systems.framework import BasicVector

    from drake_plant.plant import cdrives
    from drake_plant.plant.drives import ArmDrivesAndController
    from drake_plant.scenario import load_scenario
    from drake_plant.testbed import build_testbed

    sc = load_scenario(args.scenario)
    sc.obstacles = []
    tb = build_testbed(sc, drives_backend="numpy")
    ds = tb.drives_system
    print(f"scenario {args.scenario}: {tb.n_joints} joints; us per call, best of "
          f"{args.repeat} x {args.calls} calls")
    for backend in ("numpy", "c"):
        system = ArmDrivesAndController(
            tb.reference, tb.i_dm_table, tb.model, ds.drives, ds.settings, tb.designs,
            tb.scenario.reaction, tb.adapt_request_s, 10, backend=backend)
        context = system.CreateDefaultContext()
        n = system.n
        system.GetInputPort("arm_state").FixValue(context, [*tb.reference.q[0], *[0.01] * n])
        system.GetInputPort("collision_any").FixValue(context, [0.0])
        values = system.AllocateDiscreteVariables()
        out = BasicVector(n)
        update = system._update_c if backend == "c" else system._update
        torque = system._calc_torque_c if backend == "c" else system._calc_torque
        u = _best_us(partial(update, context, values), args.calls, args.repeat)
        t = _best_us(partial(torque, context, out), args.calls, args.repeat)
        print(f"  {backend:6s}: update {u:6.2f}, joint_torque {t:6.2f}, sum {u + t:6.2f}")
        if backend == "c":
            k = system._kernel
            c = _best_us(partial(k.update, cdrives.NORMAL), args.calls, args.repeat)
            print(f"  C kernel alone (one ctypes call, bound struct): {c:6.2f}")


if __name__ == "__main__":
    main()
