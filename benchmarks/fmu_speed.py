"""Steps per second of the C batch entry point, the FMU stepped through fmpy, and Python.

One run on one trace: 6 joints, a synthetic cyclic trace at 1 kHz (default
60 s = 60,000 samples) with adaptation requested, through

1. the C core's batch entry point ``vcs_sensor_run`` through
   :meth:`vcs_fmu.ccore.CSensor.run`, every output stored: into new arrays
   (a fresh sensor and fresh memory per run, what a one-off call costs) and
   into reused buffers (``out=``, what ``vcs replay`` does block after block);
2. the FMU (FMI 2 and FMI 3, built into a temporary folder), one sample per
   ``doStep``, the loop of a co-simulation master, in two call patterns:
   fmpy's convenience methods (``setReal``, ``doStep``, ``getBoolean``: new
   ctypes arrays on every call; inputs set, ``collision_any`` read), and the
   fastest pattern fmpy allows (its ctypes functions ``fmi2SetReal`` ...
   ``fmi2DoStep`` called directly with arrays allocated once; inputs set,
   every output read);
3. the same FMI 2 loop in C, without Python (``benchmarks/csrc/fmi2_loop.c``,
   compiled here): what the FMU itself costs per sample;
4. the Python reference ``VirtualCollisionSensor.run``.

Wall times are the best of ``--repeat`` runs; for the C core the thread CPU
time is printed too (other processes on the machine inflate wall time, not
CPU time). Goals (issue 13): batch >= 5,000,000 steps/s; FMU through fmpy
<= 5 us per sample; issue 14: the batch with the cycle envelope on (armed after
learning, checked) >= 1,000,000 steps/s, measured in the same run as without.
Usage: ``.venv/bin/python benchmarks/fmu_speed.py
[--seconds 60] [--fmu-seconds 10] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from fmu_build.build import build_fmu
from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import CSensor, find_c_compiler
from vcs_fmu.fmu_instance import FmuCoSimulation
from vcs_fmu.signals import FMU_OUTPUTS, sensor_start_values
from vcs_fmu.testing.synthetic import cyclic_currents

HERE = Path(__file__).resolve().parent


def best_of(repeat: int, fn, clock=time.perf_counter) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def fmu_loop_convenience(sim: FmuCoSimulation, dt, meas, model, request) -> float:
    """fmpy's methods, as most scripts call them; wall and CPU time of the loop."""
    f = sim.fmu
    vm = sim.variable("measured_current").vrs
    vd = sim.variable("model_current").vrs
    vr = sim.variable("adapt_request").vrs
    vc = sim.variable("collision_any").vrs
    set_real = f.setFloat64 if sim.fmi3 else f.setReal
    rows_m, rows_d, req = meas.tolist(), model.tolist(), request.tolist()
    t = 0.0
    t0, c0 = time.perf_counter(), time.thread_time()
    for k in range(len(rows_m)):
        set_real(vm, rows_m[k])
        set_real(vd, rows_d[k])
        f.setBoolean(vr, [req[k]])
        f.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        f.getBoolean(vc)
        t += dt
    return time.perf_counter() - t0, time.thread_time() - c0


def _output_groups(sim: FmuCoSimulation):
    """Value references of every output, grouped by FMI type."""
    groups = {"real": [], "bool": [], "int": []}
    for sig in FMU_OUTPUTS:
        v = sim.variable(sig.name)
        kind = {"Real": "real", "Float64": "real", "Boolean": "bool"}.get(v.type, "int")
        groups[kind].append(v)
    return groups


def fmu_loop_direct(sim: FmuCoSimulation, dt, meas, model, request) -> float:
    """fmpy's ctypes functions with arrays allocated once; every output read."""
    f = sim.fmu
    fn = f._functions           # fmpy's table of the binary's functions, argtypes set
    inst = f.component
    n = meas.shape[1]
    vin = sim.variable("measured_current").vrs + sim.variable("model_current").vrs
    groups = _output_groups(sim)
    u32 = ctypes.c_uint32
    vr_in = (u32 * len(vin))(*vin)
    vr_req = (u32 * 1)(*sim.variable("adapt_request").vrs)
    vr_out = {k: (u32 * sum(len(v.vrs) for v in vs))(*[r for v in vs for r in v.vrs])
              for k, vs in groups.items()}
    n_out = {k: sum(v.size for v in vs) for k, vs in groups.items()}
    inputs = np.ascontiguousarray(np.hstack([meas, model]))
    req = np.ascontiguousarray(request, dtype=np.uint8 if sim.fmi3 else np.int32)
    # a pointer per row, made before the loop (fmpy's functions take typed pointers)
    p_real = ctypes.POINTER(ctypes.c_double)
    p_req = ctypes.POINTER(ctypes.c_bool if sim.fmi3 else ctypes.c_int)
    in_rows = [ctypes.cast(inputs.ctypes.data + k * inputs.strides[0], p_real)
               for k in range(inputs.shape[0])]
    req_rows = [ctypes.cast(req.ctypes.data + k * req.itemsize, p_req)
                for k in range(req.shape[0])]
    out_real = (ctypes.c_double * n_out["real"])()
    if sim.fmi3:
        out_bool = (ctypes.c_bool * n_out["bool"])()
        out_int = (ctypes.c_int64 * n_out["int"])()
        set_f, set_b = fn["fmi3SetFloat64"], fn["fmi3SetBoolean"]
        do_step = fn["fmi3DoStep"]
        get_f, get_b, get_i = fn["fmi3GetFloat64"], fn["fmi3GetBoolean"], fn["fmi3GetInt64"]
        ev, term, early = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()
        last = ctypes.c_double()
        refs = (ctypes.byref(ev), ctypes.byref(term), ctypes.byref(early), ctypes.byref(last))
        nvr = {k: len(vr_out[k]) for k in vr_out}
        t = 0.0
        t0, c0 = time.perf_counter(), time.thread_time()
        for k in range(inputs.shape[0]):
            st = set_f(inst, vr_in, 2, in_rows[k], 2 * n)
            st |= set_b(inst, vr_req, 1, req_rows[k], 1)
            st |= do_step(inst, t, dt, True, *refs)
            st |= get_f(inst, vr_out["real"], nvr["real"], out_real, n_out["real"])
            st |= get_b(inst, vr_out["bool"], nvr["bool"], out_bool, n_out["bool"])
            st |= get_i(inst, vr_out["int"], nvr["int"], out_int, n_out["int"])
            if st > 1:
                raise RuntimeError(f"FMI 3 call failed at sample {k}")
            t += dt
        return time.perf_counter() - t0, time.thread_time() - c0
    out_bool = (ctypes.c_int * n_out["bool"])()
    out_int = (ctypes.c_int * n_out["int"])()
    set_r, set_b = fn["fmi2SetReal"], fn["fmi2SetBoolean"]
    do_step = fn["fmi2DoStep"]
    get_r, get_b, get_i = fn["fmi2GetReal"], fn["fmi2GetBoolean"], fn["fmi2GetInteger"]
    n_in = len(vin)
    t = 0.0
    t0, c0 = time.perf_counter(), time.thread_time()
    for k in range(inputs.shape[0]):
        st = set_r(inst, vr_in, n_in, in_rows[k])
        st |= set_b(inst, vr_req, 1, req_rows[k])
        st |= do_step(inst, t, dt, 1)
        st |= get_r(inst, vr_out["real"], n_out["real"], out_real)
        st |= get_b(inst, vr_out["bool"], n_out["bool"], out_bool)
        st |= get_i(inst, vr_out["int"], n_out["int"], out_int)
        if st > 1:
            raise RuntimeError(f"FMI 2 call failed at sample {k}")
        t += dt
    return time.perf_counter() - t0, time.thread_time() - c0


def fmu_loop_c(path: Path, meas, model, tmp: Path) -> float | None:
    """CPU time per sample of the FMI 2 loop in C (s), or None without a C compiler."""
    cc = find_c_compiler()
    if cc is None:
        return None
    import fmpy
    from fmpy import extract, read_model_description

    exe = tmp / "fmi2_loop"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([*cc.split(), "-O2", "-std=c99", "-D_POSIX_C_SOURCE=199309L",
                    "-I", str(headers), str(HERE / "csrc" / "fmi2_loop.c"), "-o", str(exe),
                    "-ldl"], check=True)
    md = read_model_description(str(path))
    unzip = Path(extract(str(path), unzipdir=str(tmp / "unz")))
    binary = next((unzip / "binaries").rglob("*.so"))
    with FmuCoSimulation(path, initialize=False) as sim:
        vin = sim.variable("measured_current").vrs + sim.variable("model_current").vrs
        vreq = sim.variable("adapt_request").vrs
        groups = _output_groups(sim)
    vrs = {k: [r for v in vs for r in v.vrs] for k, vs in groups.items()}
    text = " ".join(map(str, vin + vreq + vrs["real"] + vrs["bool"] + vrs["int"])) + "\n"
    text += "\n".join(" ".join(repr(float(x)) for x in r)
                      for r in np.hstack([meas, model]))
    proc = subprocess.run([str(exe), str(binary), md.guid, (unzip / "resources").as_uri(),
                           str(meas.shape[0]), str(len(vin)), str(len(vrs["real"])),
                           str(len(vrs["bool"])), str(len(vrs["int"]))],
                          input=text, capture_output=True, text=True)
    if proc.returncode != 0:
        print(f"  (C loop failed: {proc.returncode} {proc.stderr.strip()})")
        return None
    return float(proc.stdout.split()[0]) * 1e-9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="trace length, s")
    ap.add_argument("--fmu-seconds", type=float, default=10.0,
                    help="part of the trace stepped through fmpy, s")
    ap.add_argument("--repeat", type=int, default=3, help="runs; the best is reported")
    args = ap.parse_args()
    params = SensorParams(learning_cycles=3, cycle_period_s=2.0)
    trace = cyclic_currents(n_joints=6, cycles=max(1, int(args.seconds / 2.0)), seed=0)
    meas = np.ascontiguousarray(trace.measured_current)
    model = np.ascontiguousarray(trace.model_current)
    request = trace.time >= 1.0
    T = trace.time.size
    n_fmu = min(T, int(round(args.fmu_seconds / params.dt)))
    dt = params.dt

    CSensor(params)       # compile the core before timing
    fresh = lambda: CSensor(params).run(meas, model, request)  # noqa: E731
    reused_sensor = CSensor(params)
    buffers = CSensor.trace_buffers(T, 6)
    reused = lambda: reused_sensor.run(meas, model, request, out=buffers)  # noqa: E731
    # issue 14: the same with the cycle envelope on (armed after learning: checked below)
    env_sensor = CSensor(params.replace(cycle_envelope=True))
    env_buffers = CSensor.trace_buffers(T, 6)
    env_modes = []

    def reused_envelope():
        env_sensor.run(meas, model, request, out=env_buffers)
        env_modes.append(env_sensor.envelope_mode)

    c_rates = {}
    for name, fn in (("new arrays", fresh), ("reused buffers (out=)", reused),
                     ("reused buffers, cycle envelope on", reused_envelope)):
        c_rates[name] = (T / best_of(args.repeat, fn),
                         T / best_of(args.repeat, fn, time.thread_time))
    t_py = best_of(args.repeat, lambda: VirtualCollisionSensor(params).run(meas, model, request))
    fmu_us = {}
    c_side_us = None
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for v in ("2", "3"):
            path = build_fmu(tmp / f"s{v}.fmu", n_joints=6, fmi_version=v)
            for pattern, loop in (("fmpy methods", fmu_loop_convenience),
                                  ("fmpy ctypes functions, arrays allocated once",
                                   fmu_loop_direct)):
                best = (float("inf"), float("inf"))
                for _ in range(args.repeat):
                    with FmuCoSimulation(path, start_values=sensor_start_values(params)) as s:
                        w, c = loop(s, dt, meas[:n_fmu], model[:n_fmu], request[:n_fmu])
                        best = (min(best[0], w), min(best[1], c))
                fmu_us[(v, pattern)] = (1e6 * best[0] / n_fmu, 1e6 * best[1] / n_fmu)
            if v == "2":
                c_side = fmu_loop_c(path, meas[:n_fmu], model[:n_fmu], tmp)
                c_side_us = None if c_side is None else 1e6 * c_side
    py = T / t_py
    print(f"trace: {T} samples x 6 joints at dt = {dt} s (FMU loops: first {n_fmu}), "
          f"best of {args.repeat}; pid {os.getpid()}")
    print("C core batch, CSensor.run (vcs_sensor_run), every output stored:")
    for name, (wall, cpu) in c_rates.items():
        print(f"  {name:28s} {wall:12,.0f} steps/s wall  {cpu:12,.0f} steps/s CPU  "
              f"{wall / py:6.0f} x Python")
    print("sensor FMU, one sample per doStep (set inputs, doStep, get outputs):")
    for (v, pattern), (wall, cpu) in fmu_us.items():
        print(f"  FMI {v}, {pattern:44s} {wall:7.2f} us/sample wall  {cpu:7.2f} CPU")
    if c_side_us is not None:
        print(f"  FMI 2, the same loop in C (no Python)                        "
              f"{c_side_us:7.2f} CPU  <- what the FMU itself costs")
    print(f"Python reference run(): {py:,.0f} steps/s")
    batch_wall, batch_cpu = c_rates["reused buffers (out=)"]
    fastest_wall = min(w for w, _ in fmu_us.values())
    fastest_cpu = min(c for _, c in fmu_us.values())
    print("goals (issue 13; wall time counts other processes on the machine, CPU time not):")
    print(f"  C core batch, 6 joints >= 5,000,000 steps/s: {batch_wall:,.0f} wall "
          f"({'met' if batch_wall >= 5e6 else 'NOT met'}), {batch_cpu:,.0f} CPU "
          f"({'met' if batch_cpu >= 5e6 else 'NOT met'}); reused buffers")
    print(f"  sensor FMU through fmpy, one sample per doStep <= 5 us: {fastest_wall:.2f} us wall "
          f"({'met' if fastest_wall <= 5 else 'NOT met'}), {fastest_cpu:.2f} us CPU "
          f"({'met' if fastest_cpu <= 5 else 'NOT met'}); fastest pattern")
    env_wall, env_cpu = c_rates["reused buffers, cycle envelope on"]
    armed = bool(env_modes) and all(m == 3 for m in env_modes)   # vcs_fmu.envelope.ARMED
    print(f"  (issue 14) C core batch with the cycle envelope on (armed: {armed}) >= 1,000,000 "
          f"steps/s: {env_wall:,.0f} wall ({'met' if env_wall >= 1e6 else 'NOT met'}), "
          f"{env_cpu:,.0f} CPU ({'met' if env_cpu >= 1e6 else 'NOT met'})")


if __name__ == "__main__":
    main()
