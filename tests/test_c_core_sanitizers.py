"""The C core and the FMI API under AddressSanitizer and UndefinedBehaviorSanitizer.

Two C test programs (``vcs_fmu/csrc/tests/test_vcs_core.c`` for the core,
``fmu_build/csrc/tests/test_fmi_api.c`` for misuse of the FMI 2 and FMI 3
API) are compiled with ``-fsanitize=address,undefined`` and run; any memory
error, undefined behaviour or failed check makes them exit non-zero.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from fmu_build.build import find_c_compiler, fmi_headers_dir, stage_sources
from fmu_build.model_description import C_SOURCES
from vcs_fmu.ccore import C_FLAGS, CORE_SOURCES

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "vcs_fmu" / "csrc"
SAN = C_FLAGS["sanitize"]

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")


def _compile_and_run(sources, includes, exe: Path, defines=()) -> subprocess.CompletedProcess:
    cc = find_c_compiler().split()
    cmd = [*cc, *SAN, *defines, *[f"-I{i}" for i in includes], *map(str, sources), "-o",
           str(exe), "-lm"]
    comp = subprocess.run(cmd, capture_output=True, text=True)
    assert comp.returncode == 0, comp.stderr
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    return subprocess.run([str(exe)], capture_output=True, text=True, env=env, timeout=300)


def test_c_core_unit_tests_pass_under_sanitizers(tmp_path):
    run = _compile_and_run([*(CORE / n for n in CORE_SOURCES), CORE / "tests" / "test_vcs_core.c"],
                           [CORE], tmp_path / "test_vcs_core")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "all C core tests passed" in run.stdout


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_fmi_api_misuse_never_crashes_under_sanitizers(tmp_path, fmi_version):
    stage = tmp_path / "fmu"
    stage.mkdir()
    stage_sources(stage, 3, fmi_version)
    src = stage / "sources"
    sources = [src / n for n in C_SOURCES]
    sources.append(ROOT / "fmu_build" / "csrc" / "tests" / "test_fmi_api.c")
    run = _compile_and_run(sources, [src, fmi_headers_dir()], tmp_path / "test_fmi_api",
                           defines=[f'-DVCS_TEST_RESOURCES="{stage / "resources"}"'])
    assert run.returncode == 0, run.stdout + run.stderr
    assert f"FMI {fmi_version} API tests passed" in run.stdout
