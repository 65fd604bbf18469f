"""The FMUs in importers we did not write, built fresh for FMI 2 and 3 and 1, 6 and 7 joints.

- OSP libcosim (``libcosimpy``, FMI 2): the sensor one sample per step, in a process of its
  own (a crash in its native code must not end the test run); its outputs equal the Python
  reference bit for bit. libcosimpy 0.0.6 supports FMI 2 only: it segfaults in
  ``cosim_execution_add_slave`` on any FMI 3 FMU (the Reference-FMUs' own too), so the FMI 3
  case is skipped with that reason. libcosim drops enumeration variables: the FMU is built
  with ``integer_enum_copies``.
- FMU Manipulation Toolbox's checker (``fmutool -check``): the generic conformity checks and
  the semantic checks against FMI 2.0 and 3.0 find nothing.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support.fmu_traces import synthetic_trace

from fmu_build.build import build_fmu
from vcs_fmu import SensorParams, VirtualCollisionSensor

HERE = Path(__file__).resolve().parent
JOINTS = [1, 6, 7]
LIBCOSIM_FMI3 = ("libcosimpy 0.0.6 segfaults in cosim_execution_add_slave on any FMI 3 FMU "
                 "(the Reference-FMUs' own too): OSP libcosim runs FMI 2 here")


@pytest.mark.parametrize("n_joints", JOINTS)
@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_libcosim_runs_the_fmu_bit_for_bit_as_the_reference(tmp_path, fmi_version, n_joints):
    if fmi_version == "3":
        pytest.skip(LIBCOSIM_FMI3)
    pytest.importorskip("libcosimpy")
    fmu = build_fmu(tmp_path / "sensor.fmu", n_joints=n_joints, fmi_version=fmi_version,
                    integer_enum_copies=True)
    trace = synthetic_trace(n_joints=n_joints, duration_s=4.0, collision_time_s=3.1,
                            collision_joints=(0,), adapt_request_time_s=0.5)
    np.savez(tmp_path / "in.npz", dt=trace.dt, measured_current=trace.measured_current,
             model_current=trace.model_current, adapt_request=trace.adapt_request)
    run = subprocess.run([sys.executable, str(HERE / "support" / "libcosim_run.py"), str(fmu),
                          str(tmp_path / "in.npz"), str(tmp_path / "out.npz")],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    out = np.load(tmp_path / "out.npz")
    ref = VirtualCollisionSensor(SensorParams(n_joints=n_joints)).run(
        trace.measured_current, trace.model_current, trace.adapt_request)
    assert ref.collision_any.any() and (ref.adapt_state != 0).any()
    for name in ("residue", "threshold", "collision", "collision_any"):
        np.testing.assert_array_equal(out[name], getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(out["joint_state_code"], ref.joint_state)
    np.testing.assert_array_equal(out["adapt_state_code"], ref.adapt_state)


@pytest.mark.parametrize("n_joints", JOINTS)
@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_fmu_manipulation_toolbox_checker_finds_nothing(tmp_path, fmi_version, n_joints):
    fmutool = Path(sys.executable).parent / "fmutool"
    if not fmutool.exists():
        pytest.skip("fmu-manipulation-toolbox is not installed (pip install -e '.[dev]')")
    fmu = build_fmu(tmp_path / "sensor.fmu", n_joints=n_joints, fmi_version=fmi_version)
    run = subprocess.run([str(fmutool), "-input", str(fmu), "-check"], capture_output=True,
                         text=True, timeout=600)
    report = run.stdout + run.stderr
    assert run.returncode == 0, report
    assert f"This FMU seems to be compliant with FMI-{fmi_version}.0" in report, report
    assert f"No semantic error against the FMI-{fmi_version} standard" in report, report
    assert not [line for line in report.splitlines()
                if line.startswith(("ERROR", "WARNING"))], report
