"""Steps per second of the Python reference sensor's ``run``, and of the C core's.

6 joints, a 60 s synthetic cyclic trace at 1 kHz (60,000 samples), with
adaptation requested. Goals: Python at least 20,000 steps/s (20 x real time:
the reference is written as the specification, and this is its floor); the C
core batch at least 5,000,000 steps/s (measured in detail, FMU included, by
``benchmarks/fmu_speed.py``).

Also, per sample and in CPU time (less disturbed by a shared machine than wall
time), what the Python sensor costs in a Drake loop: ``advance()`` on a state
the host keeps (what ``VirtualCollisionSensorSystem`` calls), and each sensor
system alone in a ``Simulator`` with its inputs fixed anew before every
sample (``FixValue`` three times and one ``AdvanceTo`` per sample: the same
harness cost for both, so their difference is what the Python sensor costs
more than the C core in the loop). Usage:
``.venv/bin/python benchmarks/sensor_speed.py [--seconds 60] [--repeat 3]
[--system-seconds 10]``.
"""

from __future__ import annotations

import argparse
import time

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import CSensor
from vcs_fmu.testing.synthetic import cyclic_currents


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="trace length, s")
    ap.add_argument("--repeat", type=int, default=3, help="runs; the best is reported")
    ap.add_argument("--system-seconds", type=float, default=10.0,
                    help="trace length for advance() and the Drake systems, s (0: skip)")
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

    if args.system_seconds > 0:
        _per_sample_in_the_loop(params, args.system_seconds, args.repeat)


def _per_sample_in_the_loop(params, seconds: float, repeat: int) -> None:
    """CPU us per sample of advance() and of each Drake sensor system in a Simulator."""
    from pydrake.systems.analysis import Simulator

    from vcs_fmu.drake import CoreCollisionSensorSystem, VirtualCollisionSensorSystem

    trace = cyclic_currents(n_joints=6, cycles=max(1, int(seconds / 2.0)), seed=0)
    meas, model = trace.measured_current, trace.model_current
    req = (trace.time >= 1.0).tolist()
    meas_l, model_l = meas.tolist(), model.tolist()
    T = len(req)
    best = float("inf")
    for _ in range(repeat):
        sensor = VirtualCollisionSensor(params)
        state = sensor.get_state()
        advance = sensor.advance
        t0 = time.process_time()
        for k in range(T):
            advance(state, meas_l[k], model_l[k], req[k])
        best = min(best, time.process_time() - t0)
    print(f"python advance(): {1e6 * best / T:.2f} us CPU per sample (6 joints, best of {repeat})")
    per_sample = {}
    for cls in (VirtualCollisionSensorSystem, CoreCollisionSensorSystem):
        system = cls(params)
        best = float("inf")
        for _ in range(repeat):
            sim = Simulator(system)
            context = sim.get_mutable_context()
            ports = (system.get_measured_current_input_port(),
                     system.get_model_current_input_port(),
                     system.get_adapt_request_input_port())
            sim.Initialize()
            t0 = time.process_time()
            for k in range(T):
                ports[0].FixValue(context, meas[k])
                ports[1].FixValue(context, model[k])
                ports[2].FixValue(context, [1.0 if req[k] else 0.0])
                sim.AdvanceTo((k + 0.5) * params.dt)
            best = min(best, time.process_time() - t0)
        per_sample[cls.__name__] = 1e6 * best / T
        print(f"{cls.__name__} in a Simulator: {per_sample[cls.__name__]:.2f} us CPU per "
              f"sample (FixValue x 3 + AdvanceTo per sample, best of {repeat})")
    extra = (per_sample["VirtualCollisionSensorSystem"]
             - per_sample["CoreCollisionSensorSystem"])
    print(f"the Python sensor in the loop costs {extra:.2f} us CPU per sample more than the C core")


if __name__ == "__main__":
    main()
