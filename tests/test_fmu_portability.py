"""The FMU beyond this machine: what its binary needs, exports and declares.

- every glibc symbol at a version no newer than 2.28 (manylinux_2_28), read from the ELF
  dynamic symbol table by :mod:`support.elf` (no binutils needed);
- RPATH ``$ORIGIN`` (FMI 3.0 section 2.5);
- the FMI 2 binary exports the Model Exchange functions, which return fmi2Error;
- ``InitialUnknowns`` declare their dependencies: parameters only, never an input;
- ``n_joints`` a constant, not a settable parameter;
- ``--integer-enum-copies``: Integer outputs equal to the enumerations over a trace.
"""

from __future__ import annotations

import ctypes
import platform
import re
import subprocess
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from support.elf import read_elf
from support.fmu_traces import built_fmu, synthetic_trace

from fmu_build.build import build_fmu, platform_dir
from fmu_build.variables import ENUM_COPY_SUFFIX
from vcs_fmu.ccore import find_c_compiler
from vcs_fmu.fmu_instance import FmuCoSimulation

pytestmark = [
    pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler"),
]
linux_only = pytest.mark.skipif(platform.system() != "Linux", reason="ELF checks: Linux")
VERSIONS = ["2", "3"]
#: manylinux_2_28: RHEL 8 / AlmaLinux 8, Debian 10, Ubuntu 18.10 and newer.
MAX_GLIBC = (2, 28)

FMI2_MODEL_EXCHANGE = (
    "fmi2EnterEventMode", "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep", "fmi2SetTime", "fmi2SetContinuousStates",
    "fmi2GetDerivatives", "fmi2GetEventIndicators", "fmi2GetContinuousStates",
    "fmi2GetNominalsOfContinuousStates",
)


def _glibc(version: str) -> tuple[int, ...]:
    return tuple(int(x) for x in re.fullmatch(r"GLIBC_([\d.]+)", version).group(1).split("."))


def binary_of(fmu, tmp_path, fmi_version):
    with zipfile.ZipFile(fmu) as zf:
        name = next(n for n in zf.namelist()
                    if n.startswith(f"binaries/{platform_dir(fmi_version)}/"))
        zf.extract(name, tmp_path)
    return tmp_path / name


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """Both FMI versions, 3 joints, with the Integer copies of the enumerations."""
    folder = tmp_path_factory.mktemp("portable")
    return {v: build_fmu(folder / f"vcs{v}.fmu", n_joints=3, fmi_version=v,
                         integer_enum_copies=True) for v in VERSIONS}


# -- the symbol reader itself --------------------------------------------------------------
@linux_only
def test_symbol_reader_sees_the_version_of_a_libm_function(tmp_path):
    # the check below is only as good as the reader: a library that calls hypot, built
    # here, needs it at the version this libm exports (GLIBC_2.35 on glibc >= 2.35)
    src = tmp_path / "h.c"
    src.write_text("#include <math.h>\ndouble f(double x, double y) { return hypot(x, y); }\n")
    lib = tmp_path / "libh.so"
    subprocess.run([*find_c_compiler().split(), "-O2", "-fPIC", "-shared", str(src), "-o",
                    str(lib), "-lm"], check=True)
    info = read_elf(lib)
    assert "f" in info.exported()
    assert info.needed_versions()["hypot"].startswith("GLIBC_2.")
    assert info.rpath == [] and info.runpath == []


# -- the binaries --------------------------------------------------------------------------
@linux_only
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_binary_needs_no_glibc_symbol_newer_than_2_28(fmus, tmp_path, fmi_version):
    needed = read_elf(binary_of(fmus[fmi_version], tmp_path, fmi_version)).needed_versions()
    assert {"exp", "pow", "sqrt"} <= set(needed)       # the reader found the libm calls
    too_new = {name: v for name, v in needed.items() if _glibc(v) > MAX_GLIBC}
    assert too_new == {}
    assert "hypot" not in needed


@linux_only
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_binary_searches_its_own_folder_rpath_origin(fmus, tmp_path, fmi_version):
    info = read_elf(binary_of(fmus[fmi_version], tmp_path, fmi_version))
    assert info.rpath == ["$ORIGIN"]


def test_fmi2_binary_exports_model_exchange_stubs_that_return_error(fmus, tmp_path):
    lib = ctypes.CDLL(str(binary_of(fmus["2"], tmp_path, "2")))
    for name in FMI2_MODEL_EXCHANGE:
        getattr(lib, name)                              # resolves (AttributeError if not)
    fmi2_error = 3
    # with an invalid instance (NULL) every stub returns fmi2Error without touching it
    for name in ("fmi2EnterEventMode", "fmi2EnterContinuousTimeMode"):
        f = getattr(lib, name)
        f.argtypes, f.restype = [ctypes.c_void_p], ctypes.c_int
        assert f(None) == fmi2_error, name
    f = lib.fmi2SetTime
    f.argtypes, f.restype = [ctypes.c_void_p, ctypes.c_double], ctypes.c_int
    assert f(None, 0.0) == fmi2_error
    f = lib.fmi2GetDerivatives
    f.argtypes, f.restype = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t], ctypes.c_int
    buf = (ctypes.c_double * 1)()
    assert f(None, buf, 0) == fmi2_error


def test_fmi2_model_exchange_stub_on_a_live_instance_logs_and_returns_error(fmus, tmp_path):
    with FmuCoSimulation(fmus["2"]) as fmu:
        lib = fmu.fmu.dll
        f = lib.fmi2SetTime
        f.argtypes, f.restype = [ctypes.c_void_p, ctypes.c_double], ctypes.c_int
        assert f(fmu.fmu.component, 0.0) == 3
        assert "fmi2SetTime (Model Exchange): not supported" in fmu.messages[-1][2]


def _declared_functions(header: str) -> set[str]:
    from fmu_build.build import fmi_headers_dir

    text = (fmi_headers_dir() / header).read_text()
    return set(re.findall(r"typedef\s+\w+\s*\*?\s*(fmi[23]\w+)TYPE\s*\(", text))


@linux_only
@pytest.mark.parametrize(("fmi_version", "header"), [("2", "fmi2FunctionTypes.h"),
                                                      ("3", "fmi3FunctionTypes.h")])
def test_binary_exports_every_function_of_the_fmi_headers(fmus, tmp_path, fmi_version, header):
    # importers that resolve every symbol when they load the binary (fmuloader) need all
    declared = _declared_functions(header)
    assert len(declared) > 40
    exported = read_elf(binary_of(fmus[fmi_version], tmp_path, fmi_version)).exported()
    assert declared - exported == set()


def test_fmi3_model_exchange_instantiation_returns_null(fmus, tmp_path):
    lib = ctypes.CDLL(str(binary_of(fmus["3"], tmp_path, "3")))
    f = lib.fmi3InstantiateModelExchange
    f.restype = ctypes.c_void_p
    f.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_bool,
                  ctypes.c_bool, ctypes.c_void_p, ctypes.c_void_p]
    assert f(b"x", b"{}", None, False, False, None, None) is None


# -- the model descriptions ----------------------------------------------------------------
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_fmpy_validation_is_clean_with_the_integer_copies(fmus, fmi_version):
    assert list(validate_fmu(str(fmus[fmi_version]))) == []


def _model_structure(fmu):
    with zipfile.ZipFile(fmu) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    return root


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_initial_unknowns_depend_on_parameters_never_on_inputs(fmus, fmi_version):
    root = _model_structure(fmus[fmi_version])
    if fmi_version == "2":
        variables = root.find("ModelVariables").findall("ScalarVariable")
        key = {str(i): v for i, v in enumerate(variables, start=1)}
        unknowns = root.find("ModelStructure/InitialUnknowns").findall("Unknown")
        ref = "index"
    else:
        key = {v.get("valueReference"): v for v in root.find("ModelVariables")}
        unknowns = root.find("ModelStructure").findall("InitialUnknown")
        ref = "valueReference"
    outputs = {k for k, v in key.items()
               if v.get("causality") == "output" and v.get("initial") == "calculated"}
    assert {u.get(ref) for u in unknowns} == outputs
    for u in unknowns:
        deps = u.get("dependencies")
        assert deps is not None, key[u.get(ref)].get("name")   # absent: depends on all
        causalities = {key[d].get("causality") for d in deps.split()}
        assert causalities == {"parameter"}, key[u.get(ref)].get("name")
    names = {key[d].get("name").split("[")[0] for d in unknowns[0].get("dependencies").split()}
    assert {"alpha", "coll_bias0"} <= names


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_n_joints_is_a_constant_the_fmu_was_built_for(fmus, fmi_version):
    md = read_model_description(str(fmus[fmi_version]))
    v = next(v for v in md.modelVariables if v.name == "n_joints")
    assert (v.causality, v.variability, int(v.start)) == ("output", "constant", 3)
    with FmuCoSimulation(fmus[fmi_version], initialize=False) as fmu:
        with pytest.raises(FMICallException):
            fmu.set("n_joints", 3)                      # not even to the built value
        assert "n_joints" in fmu.messages[-1][2] and "constant" in fmu.messages[-1][2]
        fmu.initialize()
        assert int(np.ravel(fmu.get("n_joints"))[0]) == 3


# -- the Integer copies --------------------------------------------------------------------
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_integer_copies_equal_the_enumerations_over_a_trace(fmus, fmi_version):
    md = read_model_description(str(fmus[fmi_version]))
    types = {v.name.split("[")[0]: v.type for v in md.modelVariables}
    assert types["joint_state_code"] in ("Integer", "Int32")
    assert types["adapt_state_code"] in ("Integer", "Int32")
    trace = synthetic_trace(n_joints=3, duration_s=3.0, collision_time_s=2.5,
                            adapt_request_time_s=0.2)
    pairs = [("joint_state", "joint_state" + ENUM_COPY_SUFFIX),
             ("adapt_state", "adapt_state" + ENUM_COPY_SUFFIX)]
    seen = {name: set() for name, _ in pairs}
    with FmuCoSimulation(fmus[fmi_version]) as fmu:
        for k in range(trace.n_samples):
            fmu.set("measured_current", trace.measured_current[k])
            fmu.set("model_current", trace.model_current[k])
            fmu.set("adapt_request", bool(trace.adapt_request[k]))
            fmu.do_step(trace.dt)
            for enum, code in pairs:
                e, c = np.ravel(fmu.get(enum)), np.ravel(fmu.get(code))
                np.testing.assert_array_equal(c, e, err_msg=f"{enum} at sample {k}")
                seen[enum].update(int(x) for x in e)
    assert len(seen["joint_state"]) >= 3 and len(seen["adapt_state"]) >= 3   # not trivial


def test_without_the_option_there_are_no_integer_copies(tmp_path_factory):
    md = read_model_description(str(built_fmu(tmp_path_factory, "2")))
    assert not any(v.name.startswith("joint_state_code") for v in md.modelVariables)
