"""A 7-axis sensor FMU (a Panda, an xArm7): ``vcs build-fmu --joints 7`` passes fmpy's
validation and runs sample for sample as the Python reference on a 7-joint program."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description
from support.fmu_traces import program_trace, run_fmu_per_sample

from fmu_build.build import find_c_compiler, validate
from vcs_cli import main
from vcs_fmu import SensorParams, VirtualCollisionSensor

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")
N = 7
FLOATS = ("residue", "model_error", "coll_bias", "threshold", "threshold_ident")
EXACT = ("collision", "joint_state", "input_fault", "collision_any", "adapt_state",
         "envelope_collision", "envelope_standby")
_BUILT: dict[str, object] = {}


def seven_axis_fmu(tmp_path_factory, fmi_version: str):
    """Built once per session by the command line, as a user builds it."""
    if fmi_version not in _BUILT:
        out = tmp_path_factory.mktemp(f"fmu7_{fmi_version}") / "Panda.fmu"
        assert main(["build-fmu", "--joints", str(N), "--fmi-version", fmi_version,
                     "--out", str(out)]) == 0
        _BUILT[fmi_version] = out
    return _BUILT[fmi_version]


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_a_7_joint_fmu_passes_fmpy_validation_with_7_joint_variables(tmp_path_factory,
                                                                    fmi_version):
    path = seven_axis_fmu(tmp_path_factory, fmi_version)
    assert validate(path) == []
    md = read_model_description(str(path))
    by_name = {v.name: v for v in md.modelVariables}
    assert int(by_name["n_joints"].start) == N
    for base in ("measured_current", "model_current", "residue", "collision", "coll_bias0"):
        if fmi_version == "2":
            assert f"{base}[{N}]" in by_name and f"{base}[{N + 1}]" not in by_name, base
        else:
            assert by_name[base].shape == (N,), base


# The program of the back-to-back tests on 7 joints: random waits, noise, a model error,
# adaptation requested, a held collision on joints 2 and 3 (1-based) after learning; and
# the same with the cycle envelope on, whose band is learned and folded per joint.
CASES = {
    "adaptive": ({}, dict(learning_time_s=3.0)),
    "envelope": ({}, dict(cycle_envelope=True, learning_time_s=4.5, envelope_bin_s=0.007,
                          envelope_tau_s=0.05)),
}


@pytest.mark.parametrize("fmi_version", ["2", "3"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_a_7_joint_fmu_equals_the_python_reference_sample_by_sample(tmp_path_factory,
                                                                   fmi_version, case):
    from vcs_fmu.fmu_instance import FmuCoSimulation
    from vcs_fmu.signals import sensor_start_values

    trace_kw, params_kw = CASES[case]
    trace = program_trace(n_joints=N, collision_after_s=8.0, **trace_kw)
    params = SensorParams(n_joints=N, **params_kw)
    ref = VirtualCollisionSensor(params).run(trace.measured_current, trace.model_current,
                                             trace.adapt_request)
    flagged = np.flatnonzero(ref.collision_any)
    assert np.any(flagged >= trace.collision_sample)         # the trace exercises detection
    with FmuCoSimulation(seven_axis_fmu(tmp_path_factory, fmi_version),
                         start_values=sensor_start_values(params)) as fmu:
        out = run_fmu_per_sample(fmu, trace)
    for name in FLOATS:
        a, b = np.asarray(getattr(ref, name)), np.asarray(out[name])
        assert a.shape == b.shape == (trace.n_samples, N), name
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-9, err_msg=name)
    for name in EXACT:
        np.testing.assert_array_equal(np.asarray(out[name]).astype(np.int64),
                                      np.asarray(getattr(ref, name)).astype(np.int64),
                                      err_msg=name)
    assert np.ptp(ref.residue[:, N - 1]) > 0.1          # the seventh joint carries a program
