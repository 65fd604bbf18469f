"""Steps per second of the Python reference sensor's ``run``, and of the C core's.

6 joints, a 60 s synthetic cyclic trace at 1 kHz (60,000 samples), with
adaptation requested. Goals: Python at least 20,000 steps/s (issue 2, 20 x
real time); the C core batch at least 5,000,000 steps/s (issue 13; measured
in detail, FMU included, by ``benchmarks/fmu_speed.py``). Usage:
``.venv/bin/python benchmarks/sensor_speed.py [--seconds 60]``.
"""

from __future__ import annotations

import argparse
import time

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import CSensor
from vcs_fmu.synthetic import cyclic_currents


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="trace length, s")
    ap.add_argument("--repeat", type=int, default=3, help="runs; the best is reported")
    args = ap.parse_args()
    params = SensorParams(learning_cycles=3, cycle_period_s=2.0)
    trace = cyclic_currents(n_joints=6, cycles=int(args.seconds / 2.0), seed=0)
    request = trace.time >= 1.0
    T = trace.time.size
    best = float("inf")
    for _ in range(args.repeat):
        sensor = VirtualCollisionSensor(params)
        t0 = time.perf_counter()
        sensor.run(trace.measured_current, trace.model_current, request)
        best = min(best, time.perf_counter() - t0)
    rate = T / best
    print(f"python reference run(): {T} samples x 6 joints in {best:.3f} s "
          f"(best of {args.repeat}) = {rate:,.0f} steps/s = {rate * params.dt:.1f} x real time "
          f"(goal 20,000 steps/s: {'met' if rate >= 20_000 else 'NOT met'})")
    c = CSensor(params)
    out = CSensor.trace_buffers(T, 6)
    best_c = float("inf")
    for _ in range(args.repeat):
        c.reset()
        t0 = time.perf_counter()
        c.run(trace.measured_current, trace.model_current, request, out=out)
        best_c = min(best_c, time.perf_counter() - t0)
    rate_c = T / best_c
    print(f"C core run() into reused buffers: {T} samples x 6 joints in {best_c:.4f} s = "
          f"{rate_c:,.0f} steps/s = {rate_c / rate:.0f} x Python "
          f"(goal 5,000,000 steps/s: {'met' if rate_c >= 5e6 else 'NOT met'})")


if __name__ == "__main__":
    main()
