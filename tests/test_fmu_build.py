"""Building the FMU: model description, packaging, validation, ``vcs build-fmu``."""

from __future__ import annotations

import dataclasses
import zipfile

import pytest
from fmpy import read_model_description
from support.fmu_traces import built_fmu

from fmu_build.build import build_fmu, find_c_compiler, validate
from fmu_build.native_binary import FMU_MODEL_HEADERS, FMU_MODEL_SOURCES
from fmu_build.variables import PARAM_UNITS, check_units_cover_params, param_descriptions
from vcs_cli import main
from vcs_fmu import SensorParams
from vcs_fmu.params import PER_JOINT_FIELDS

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")
N = 6


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_fmpy_validation_reports_no_problem(tmp_path_factory, fmi_version):
    assert validate(built_fmu(tmp_path_factory, fmi_version)) == []


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_every_sensor_parameter_is_an_fmu_parameter_with_unit_description_and_start(
        tmp_path_factory, fmi_version):
    md = read_model_description(str(built_fmu(tmp_path_factory, fmi_version)))
    by_name = {v.name: v for v in md.modelVariables}
    defaults = SensorParams(n_joints=N)
    for f in dataclasses.fields(SensorParams):
        if f.name == "n_joints":        # the FMU's constant (test_fmu_portability.py)
            continue
        value = getattr(defaults, f.name)
        if f.name in PER_JOINT_FIELDS and fmi_version == "2":
            variables = [by_name[f"{f.name}[{j + 1}]"] for j in range(N)]
            starts = [float(v.start) for v in variables]
        else:
            variables = [by_name[f.name]]
            bools = {"true": 1.0, "false": 0.0}
            starts = [bools[s] if s in bools else float(s)
                      for s in str(variables[0].start).split()]
        expected = list(value) if isinstance(value, tuple) else [value]
        assert starts == expected, f.name
        for v in variables:
            assert v.causality == "parameter" and v.variability == "fixed", f.name
            assert v.description and len(v.description) > 20, f.name
            if v.type in ("Real", "Float64"):
                assert v.unit == PARAM_UNITS[f.name], f.name


def test_fmi2_uses_per_joint_scalars_and_fmi3_arrays(tmp_path_factory):
    md2 = read_model_description(str(built_fmu(tmp_path_factory, "2")))
    md3 = read_model_description(str(built_fmu(tmp_path_factory, "3")))
    names2 = {v.name for v in md2.modelVariables}
    for base in ("measured_current", "model_current", "residue", "collision", "joint_state",
                 "coll_bias0", "threshold"):
        assert {f"{base}[{j}]" for j in range(1, N + 1)} <= names2
    arrays3 = {v.name: v for v in md3.modelVariables}
    for base in ("measured_current", "residue", "collision", "coll_bias0"):
        assert arrays3[base].shape == (N,)
    for scalar in ("adapt_request", "collision_any", "adapt_state", "input_fault_any"):
        assert scalar in names2 and arrays3[scalar].shape in (None, ())
    assert {v.name: v.causality for v in md2.modelVariables}["measured_current[1]"] == "input"


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_fmu_parameters_are_the_c_parameter_table_with_its_types_and_defaults(fmi_version):
    # the FMU binds each parameter by name to the C core's table: every one must be
    # there, with the same type, joints and default start value
    from fmu_build.variables import build_variables
    from vcs_fmu.ccore import param_table

    table = {row["name"]: row for row in param_table()}
    n = 3
    params = [v for v in build_variables(n, fmi_version)
              if v.causality == "parameter" or v.base == "n_joints"]
    assert sorted({v.base for v in params}) == sorted(table)
    fmi_type = {"real": "Real", "int": "Integer", "bool": "Boolean"}
    for v in params:
        row = table[v.base]
        assert v.type == fmi_type[row["type"]], v.name
        assert v.per_joint == row["per_joint"], v.name
        expected = n if v.base == "n_joints" else row["default"]
        assert v.start == (expected,) * v.count, v.name


def test_descriptions_come_from_the_sensor_params_docstring():
    d = param_descriptions()
    assert set(d) == {f.name for f in dataclasses.fields(SensorParams)}
    assert "Nyquist" in d["filter_cutoff_hz"]
    check_units_cover_params()


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_fmu_packs_binary_and_sources(tmp_path_factory, fmi_version):
    from vcs_fmu.ccore import CORE_HEADERS, CORE_SOURCES

    with zipfile.ZipFile(built_fmu(tmp_path_factory, fmi_version)) as zf:
        names = set(zf.namelist())
        listing = zf.read("sources/buildDescription.xml" if fmi_version == "3"
                          else "modelDescription.xml").decode()
    assert "modelDescription.xml" in names
    for src in (*CORE_SOURCES, *CORE_HEADERS, *FMU_MODEL_SOURCES, *FMU_MODEL_HEADERS,
                "vcs_variables.h"):
        assert f"sources/{src}" in names
    for src in (*CORE_SOURCES, *FMU_MODEL_SOURCES):
        assert f'name="{src}"' in listing, src      # what fmpy compile builds
    assert any(n.startswith("binaries/") and n.endswith(".so") for n in names)
    assert ("sources/buildDescription.xml" in names) == (fmi_version == "3")


@pytest.mark.parametrize("fmi_version", [pytest.param("2", marks=pytest.mark.slow), "3"])
def test_fmpy_compile_rebuilds_the_binary_from_the_sources(tmp_path, tmp_path_factory,
                                                          fmi_version):
    import shutil
    import subprocess
    import sys

    src = built_fmu(tmp_path_factory, fmi_version)
    fmu = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(fmu, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/"):
                zout.writestr(item, zin.read(item.filename))
    if shutil.which("cmake") is None:
        pytest.skip("no cmake")
    proc = subprocess.run([sys.executable, "-m", "fmpy.cli", "compile", str(fmu)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert validate(fmu) == []
    from fmpy import simulate_fmu

    res = simulate_fmu(str(fmu), stop_time=0.01, output=["collision_any"])
    assert not res["collision_any"].any()


def test_cli_build_fmu_writes_a_valid_fmu(tmp_path, capsys):
    out = tmp_path / "sensor2.fmu"
    assert main(["build-fmu", "--joints", "2", "--fmi-version", "3", "--out", str(out)]) == 0
    assert "no problems" in capsys.readouterr().out
    md = read_model_description(str(out))
    assert md.fmiVersion == "3.0"
    assert {v.name: v for v in md.modelVariables}["residue"].shape == (2,)


def test_cli_build_fmu_compile_without_a_c_compiler_says_so_plainly(tmp_path, capsys,
                                                                    monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-vcs")
    code = main(["build-fmu", "--compile", "--out", str(tmp_path / "x.fmu")])
    err = capsys.readouterr().err
    assert code == 2
    assert "no C compiler found" in err and "\n" not in err.strip()
    assert not (tmp_path / "x.fmu").exists()


@pytest.mark.parametrize(("argv", "message"), [
    (["--joints", "0"], "joints"),
    (["--out", "sensor.zip"], ".fmu"),
])
def test_cli_build_fmu_rejects_bad_arguments(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(["build-fmu", *argv]) == 2
    assert message in capsys.readouterr().err


def test_build_fmu_with_other_parameter_start_values(tmp_path):
    params = SensorParams(n_joints=2, alpha=1.3, coll_bias0=[2.0, 3.0])
    path = build_fmu(tmp_path / "tuned.fmu", n_joints=2, fmi_version="2", params=params)
    by_name = {v.name: v for v in read_model_description(str(path)).modelVariables}
    assert float(by_name["alpha"].start) == 1.3
    assert float(by_name["coll_bias0[2]"].start) == 3.0
    from vcs_fmu.fmu_instance import FmuCoSimulation

    with FmuCoSimulation(path) as fmu:       # the binary applies the same start values
        assert fmu.get("alpha")[0] == 1.3
        assert list(fmu.get("coll_bias0")) == [2.0, 3.0]
        assert list(fmu.get("threshold")) == [1.3 * 2.0, 1.3 * 3.0]
