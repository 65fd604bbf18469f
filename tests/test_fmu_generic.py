"""One prebuilt FMU binary per FMI version serves every number of joints, with no compiler."""

from __future__ import annotations

import zipfile

import pytest
from fmpy import read_model_description
from support.fmu_traces import program_trace, run_fmu_per_sample
from test_back_to_back import assert_same

from fmu_build import native_binary
from fmu_build.build import build_fmu, validate
from vcs_cli import main
from vcs_fmu import SensorParams, native
from vcs_fmu.fmu_instance import FmuCoSimulation
from vcs_fmu.sensor import VirtualCollisionSensor
from vcs_fmu.signals import sensor_start_values


@pytest.fixture
def no_compiler(monkeypatch, tmp_path):
    """PATH without cc, gcc or clang and CC naming no program."""
    empty = tmp_path / "empty-bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.setenv("CC", "no-such-compiler-vcs")
    assert native.find_c_compiler() is None


def _binary(fmu) -> bytes:
    with zipfile.ZipFile(fmu) as zf:
        (name,) = [n for n in zf.namelist() if n.startswith("binaries/")]
        return zf.read(name)


@pytest.mark.parametrize("fmi_version", ["2", "3"])
@pytest.mark.parametrize("n_joints", [1, 3, 6, 7])
def test_build_fmu_without_a_compiler_equals_the_reference_for_any_joints(
        tmp_path, no_compiler, capsys, fmi_version, n_joints):
    out = tmp_path / f"sensor{n_joints}.fmu"
    assert main(["build-fmu", "--joints", str(n_joints), "--fmi-version", fmi_version,
                 "--out", str(out)]) == 0
    assert "no problems" in capsys.readouterr().out
    # the package's binary, the same bytes for every number of joints
    assert _binary(out) == native_binary.fmu_binary_path(fmi_version).read_bytes()
    md = read_model_description(str(out))
    names = {v.name for v in md.modelVariables}
    assert (f"residue[{n_joints}]" in names) == (fmi_version == "2")
    assert f"residue[{n_joints + 1}]" not in names
    # a program with random waits and noise; a held collision on joints 1 and 2 when
    # there are three joints or more
    collision = 2.0 if n_joints >= 3 else None
    trace = program_trace(n_joints=n_joints, cycles=5, collision_after_s=collision,
                          seed=10 + n_joints)
    params = SensorParams(n_joints=n_joints)
    ref = VirtualCollisionSensor(params).run(trace.measured_current, trace.model_current,
                                             trace.adapt_request)
    with FmuCoSimulation(out, start_values=sensor_start_values(params)) as fmu:
        got = run_fmu_per_sample(fmu, trace)
    assert_same(ref, got, f"FMI {fmi_version}, {n_joints} joints")
    if collision is not None:
        assert ref.first_detection()[0] is not None     # the trace exercises detection


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_start_values_of_the_parameter_file_reach_the_generic_binary(tmp_path, no_compiler,
                                                                    fmi_version):
    params = SensorParams(n_joints=2, alpha=2.5, noise_k=4.5)
    out = build_fmu(tmp_path / "s.fmu", n_joints=2, fmi_version=fmi_version, params=params)
    assert validate(out) == []
    with FmuCoSimulation(out) as fmu:     # no start values given: the FMU's own
        assert float(fmu.get("alpha")[0]) == 2.5
        assert float(fmu.get("noise_k")[0]) == 4.5


def test_an_fmu_whose_resources_are_from_another_build_is_refused(tmp_path, no_compiler):
    a = build_fmu(tmp_path / "a.fmu", n_joints=3, fmi_version="2")
    b = build_fmu(tmp_path / "b.fmu", n_joints=4, fmi_version="2")
    mixed = tmp_path / "mixed.fmu"
    with zipfile.ZipFile(a) as za, zipfile.ZipFile(b) as zb, zipfile.ZipFile(mixed, "w") as zm:
        for name in za.namelist():
            source = zb if name == "resources/vcs_variables.txt" else za
            zm.writestr(name, source.read(name))
    with pytest.raises(Exception, match="(?i)instantiat"):
        with FmuCoSimulation(mixed):
            pass
