"""Packaging: every data file the code reads is declared the way setuptools wants it."""

from __future__ import annotations

import fnmatch
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from setuptools import find_namespace_packages

from vcs_fmu.ccore import CORE_HEADERS, CORE_SOURCES

ROOT = Path(__file__).resolve().parent.parent
CONFIG = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
#: Data files the installed code needs, relative to the repository.
NEEDED = (*(f"vcs_fmu/csrc/{name}" for name in (*CORE_SOURCES, *CORE_HEADERS)),
          "fmu_build/csrc/vcs_model_modes.c",
          "vcs_fmu/csrc/vcs_glibc_compat.h", "drake_plant/plant/csrc/vcs_drives.c",
          "drake_plant/plant/csrc/vcs_drives.h", "drake_plant/plant/models/ns12_like.urdf",
          "drake_plant/plant/data/materials.toml")


def _tracked() -> list[str]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip("not a git checkout")
    return out.stdout.split()


def _packages() -> list[str]:
    find = CONFIG["packages"]["find"]
    return find_namespace_packages(str(ROOT), include=find["include"], exclude=find["exclude"])


def test_every_non_python_file_of_a_package_folder_is_declared_package_data():
    packages = set(_packages())
    data = CONFIG["package-data"]
    for path in _tracked():
        parts = Path(path).parts
        package = ".".join(parts[:-1])
        if package not in packages or path.endswith((".py", ".md")):   # code, documentation
            continue
        globs = data.get(package, [])
        assert any(fnmatch.fnmatch(parts[-1], g) for g in globs), \
            f"{path}: in package {package} but not in its package-data"
    for path in NEEDED:
        assert ".".join(Path(path).parts[:-1]) in packages, path


def test_c_test_programs_stay_out_of_the_install():
    assert not any(p.endswith(".tests") for p in _packages())


@pytest.mark.slow
def test_wheel_builds_without_ignored_package_warnings_and_holds_the_data(tmp_path):
    src = tmp_path / "src"
    for path in _tracked():
        (src / path).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / path, src / path)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "-w",
                           str(tmp_path / "dist"), str(src)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "would be ignored" not in proc.stdout + proc.stderr
    (wheel,) = (tmp_path / "dist").glob("vcs_fmu-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for path in NEEDED:
        assert path in names, path
    assert not any("/tests/" in n for n in names)
