"""Steps per second of the C batch entry point, the FMU stepped through fmpy, and Python.

One run on one trace: 6 joints, a synthetic cyclic trace at 1 kHz (default
60 s = 60,000 samples) with adaptation requested, through

1. the C core's batch entry point ``vcs_sensor_run`` (ctypes, every output
   stored into arrays),
2. the FMU (FMI 2 and FMI 3, built into a temporary folder) stepped one
   sample per ``doStep`` through fmpy: set both current vectors, ``doStep``,
   get ``collision_any`` - the loop of a co-simulation master,
3. the Python reference ``VirtualCollisionSensor.run``.

Goals (issue 4): batch at least 1,000,000 steps/s and at least 50 x the
Python reference. Usage: ``.venv/bin/python benchmarks/fmu_speed.py
[--seconds 60] [--fmu-seconds 10] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from fmu_build.build import build_fmu
from fmu_build.variables import sensor_start_values
from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import CSensor
from vcs_fmu.fmu_system import FmuCoSimulation
from vcs_fmu.synthetic import cyclic_currents


def best_of(repeat: int, fn) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def fmu_loop(path: Path, params: SensorParams, meas: np.ndarray, model: np.ndarray,
             request: np.ndarray) -> float:
    """Wall time of one sample per doStep through fmpy's FMU classes."""
    with FmuCoSimulation(path, start_values=sensor_start_values(params)) as sim:
        f = sim.fmu
        fmi3 = sim.fmi3
        vm = sim.variable("measured_current").vrs
        vd = sim.variable("model_current").vrs
        vr = sim.variable("adapt_request").vrs
        vc = sim.variable("collision_any").vrs
        set_real = f.setFloat64 if fmi3 else f.setReal
        dt = params.dt
        rows_m = meas.tolist()
        rows_d = model.tolist()
        req = request.tolist()
        t0 = time.perf_counter()
        t = 0.0
        for k in range(len(rows_m)):
            set_real(vm, rows_m[k])
            set_real(vd, rows_d[k])
            f.setBoolean(vr, [req[k]])
            f.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
            f.getBoolean(vc)
            t += dt
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="trace length, s")
    ap.add_argument("--fmu-seconds", type=float, default=10.0,
                    help="part of the trace stepped through fmpy, s")
    ap.add_argument("--repeat", type=int, default=3, help="runs; the best is reported")
    args = ap.parse_args()
    params = SensorParams(learning_cycles=3, cycle_period_s=2.0)
    trace = cyclic_currents(n_joints=6, cycles=max(1, int(args.seconds / 2.0)), seed=0)
    meas, model = trace.measured_current, trace.model_current
    request = trace.time >= 1.0
    T = trace.time.size
    n_fmu = min(T, int(round(args.fmu_seconds / params.dt)))

    def c_batch():
        CSensor(params).run(meas, model, request)

    CSensor(params)       # compile the core before timing
    t_c = best_of(args.repeat, c_batch)
    t_py = best_of(args.repeat, lambda: VirtualCollisionSensor(params).run(meas, model, request))
    rates = {"C batch (vcs_sensor_run)": T / t_c}
    with tempfile.TemporaryDirectory() as tmp:
        for v in ("2", "3"):
            path = build_fmu(Path(tmp) / f"s{v}.fmu", n_joints=6, fmi_version=v)
            t_f = min(fmu_loop(path, params, meas[:n_fmu], model[:n_fmu], request[:n_fmu])
                      for _ in range(args.repeat))
            rates[f"FMU FMI {v} through fmpy (1 sample/doStep)"] = n_fmu / t_f
    rates["Python reference run()"] = T / t_py
    py = rates["Python reference run()"]
    print(f"trace: {T} samples x 6 joints at dt = {params.dt} s (fmpy loop: first {n_fmu}), "
          f"best of {args.repeat}")
    for name, rate in rates.items():
        print(f"  {name:45s} {rate:14,.0f} steps/s  {rate / py:8.1f} x Python  "
              f"{rate * params.dt:10.1f} x real time")
    batch = rates["C batch (vcs_sensor_run)"]
    print(f"goals: batch >= 1,000,000 steps/s: {'met' if batch >= 1e6 else 'NOT met'}; "
          f"batch >= 50 x Python: {'met' if batch >= 50 * py else 'NOT met'} "
          f"({batch / py:.0f} x)")


if __name__ == "__main__":
    main()
