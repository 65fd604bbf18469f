"""Run an FMI 2 co-simulation FMU of the sensor in OSP libcosim (``libcosimpy``), one sample
per step, and save its outputs.

Run as a program, in a process of its own (libcosim's native code can end a process, so
the test that calls it survives a crash)::

    python tests/support/libcosim_run.py SENSOR.fmu INPUTS.npz OUTPUTS.npz

``INPUTS.npz`` holds ``dt`` (s), ``measured_current`` and ``model_current`` (T, n) in A
and ``adapt_request`` (T,);
``OUTPUTS.npz`` gets, per sample, ``residue``, ``threshold`` (T, n), ``collision`` (T, n),
``collision_any`` (T,), and the Integer copies ``joint_state_code`` (T, n) and
``adapt_state_code`` (T,) (libcosim drops enumeration variables: the FMU is built with
``integer_enum_copies``).
"""

from __future__ import annotations

import sys

import numpy as np
from fmpy import read_model_description


def _references(fmu: str) -> dict[str, list[int]]:
    """Value references by base name (``residue[2]`` -> ``residue``), in joint order."""
    out: dict[str, list[int]] = {}
    for v in read_model_description(fmu).modelVariables:
        out.setdefault(v.name.split("[")[0], []).append(v.valueReference)
    return out


def run(fmu: str, inputs: str, outputs: str) -> None:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    data = np.load(inputs)
    dt, measured, model = float(data["dt"]), data["measured_current"], data["model_current"]
    request = data["adapt_request"]
    vr = _references(fmu)
    execution = CosimExecution.from_step_size(step_size=round(dt * 1e9))   # nanoseconds
    slave = CosimLocalSlave(fmu_path=fmu, instance_name="sensor")
    index = execution.add_local_slave(local_slave=slave)
    if index < 0:
        raise SystemExit(f"libcosim could not add {fmu}")
    manipulator = CosimManipulator.create_override()
    observer = CosimObserver.create_last_value()
    execution.add_manipulator(manipulator=manipulator)
    execution.add_observer(observer=observer)
    reals = ("residue", "threshold")
    bools = ("collision", "collision_any")
    ints = ("joint_state_code", "adapt_state_code")
    rec: dict[str, list] = {name: [] for name in (*reals, *bools, *ints)}
    for k in range(measured.shape[0]):
        manipulator.slave_real_values(index, vr["measured_current"], list(measured[k]))
        manipulator.slave_real_values(index, vr["model_current"], list(model[k]))
        manipulator.slave_boolean_values(index, vr["adapt_request"], [bool(request[k])])
        if not execution.step():
            raise SystemExit(f"libcosim: step {k} failed")
        for name in reals:
            rec[name].append(observer.last_real_values(index, vr[name]))
        for name in bools:
            rec[name].append(observer.last_boolean_values(index, vr[name]))
        for name in ints:
            rec[name].append(observer.last_integer_values(index, vr[name]))
    arrays = {name: np.array(values) for name, values in rec.items()}
    for name in ("collision_any", "adapt_state_code"):
        arrays[name] = arrays[name][:, 0]
    np.savez(outputs, **arrays)


if __name__ == "__main__":
    run(*sys.argv[1:4])
