"""The package's native libraries: loaded from the package, one policy when missing or stale."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import drake_plant.plant.native_library  # noqa: F401 - declares the drives' library
from vcs_cli import main
from vcs_fmu import native
from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision
from vcs_fmu.tracefile import write_signals_csv

ROOT = Path(__file__).resolve().parent.parent
QUICK = ROOT / "scenarios" / "quick_box.toml"


def _native_dir(tmp_path: Path, *names: str) -> Path:
    """A copy of the package's native folder holding only libraries ``names``."""
    folder = tmp_path / "_native"
    folder.mkdir()
    for name in names:
        lib = native.LIBRARIES[name]
        shutil.copy2(native.library_path(name), folder / lib.file_name)
        shutil.copy2(native.NATIVE_DIR / f"{name}.sha256", folder / f"{name}.sha256")
    return folder


def _one_error_line(stderr: str, command: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f"vcs {command}: error: "), stderr
    return lines[0]


@pytest.fixture(scope="module")
def log_csv(tmp_path_factory):
    tr = inject_collision(cyclic_currents(cycles=8, seed=4), 14.4, joints=(1,))
    path = tmp_path_factory.mktemp("log") / "run.csv"
    write_signals_csv(path, tr.time, {"measured_current": tr.measured_current,
                                    "model_current": tr.model_current,
                                    "adapt_request": (tr.time >= 0.5).astype(float)})
    return path


def test_the_libraries_are_the_packages_and_named_for_the_platform(monkeypatch):
    for name in native.LIBRARIES:
        path = native.library_path(name)
        assert path.parent == native.NATIVE_DIR and path.name == f"lib{name}.so"
    monkeypatch.setattr(native.platform, "system", lambda: "Darwin")
    assert native.LIBRARIES["vcs_core"].file_name == "libvcs_core.dylib"
    monkeypatch.setattr(native.platform, "system", lambda: "Windows")
    assert native.LIBRARIES["vcs_drives"].file_name == "libvcs_drives.dll"


def test_replay_without_the_c_core_is_one_line_naming_the_rebuild_and_the_reference(
        log_csv, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(native, "NATIVE_DIR", _native_dir(tmp_path, "vcs_drives"))
    assert main(["replay", str(log_csv), "--out", str(tmp_path / "c")]) == 2
    line = _one_error_line(capsys.readouterr().err, "replay")
    assert "libvcs_core.so" in line and "is missing" in line
    assert "pip install ." in line and "make native" in line and "--sensor python" in line
    assert not (tmp_path / "c" / "result.json").exists()
    # the reference needs no native library
    assert main(["replay", str(log_csv), "--sensor", "python", "--out",
                 str(tmp_path / "py")]) == 0
    assert json.loads((tmp_path / "py" / "result.json").read_text())["sensor"] == "python"


def test_simulate_without_the_c_core_is_the_same_error_and_python_still_runs(
        tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(native, "NATIVE_DIR", _native_dir(tmp_path, "vcs_drives"))
    assert main(["simulate", str(QUICK), "--quiet", "--out", str(tmp_path / "c")]) == 2
    line = _one_error_line(capsys.readouterr().err, "simulate")
    assert "the C core" in line and "is missing" in line and "--sensor python" in line
    assert main(["simulate", str(QUICK), "--quiet", "--sensor", "python", "--out",
                 str(tmp_path / "py")]) == 0
    result = json.loads((tmp_path / "py" / "result.json").read_text())
    assert result["sensor"] == "python"


def test_drives_without_their_library_fail_and_their_numpy_backend_still_runs(
        tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(native, "NATIVE_DIR", _native_dir(tmp_path, "vcs_core"))
    assert main(["simulate", str(QUICK), "--quiet", "--sensor", "python", "--out",
                 str(tmp_path / "py")]) == 2
    line = _one_error_line(capsys.readouterr().err, "simulate")
    assert "drives" in line and "libvcs_drives.so" in line and "backend='numpy'" in line
    from drake_plant.plant.drives import ArmDrivesAndController

    assert ArmDrivesAndController._choose_backend("numpy") == "numpy"
    with pytest.raises(native.NativeLibraryError, match="is missing"):
        ArmDrivesAndController._choose_backend("auto")


@pytest.mark.skipif(native.find_c_compiler() is None, reason="no C compiler")
def test_a_library_older_than_its_sources_is_refused_until_rebuilt(tmp_path, monkeypatch):
    lib = native.LIBRARIES["vcs_drives"]
    src = tmp_path / "csrc"
    shutil.copytree(lib.src_dir, src)
    copy = native.NativeLibrary(lib.name, src, lib.sources, lib.headers, lib.what, lib.without)
    monkeypatch.setitem(native.LIBRARIES, "vcs_drives", copy)
    out_dir = tmp_path / "_native"
    native.build_library("vcs_drives", out_dir / copy.file_name)
    assert native.library_path("vcs_drives", out_dir) == out_dir / copy.file_name
    with open(src / "vcs_drives.c", "a") as f:         # a checkout after a change
        f.write("\n/* changed */\n")
    with pytest.raises(native.NativeLibraryError) as info:
        native.library_path("vcs_drives", out_dir)
    assert "older than its sources" in str(info.value) and "make native" in str(info.value)
    assert "\n" not in str(info.value)
    native.build_library("vcs_drives", out_dir / copy.file_name)
    assert native.library_path("vcs_drives", out_dir).is_file()


def test_a_library_that_does_not_load_is_the_same_one_line_error(tmp_path, monkeypatch):
    folder = _native_dir(tmp_path, "vcs_drives")
    lib = native.LIBRARIES["vcs_core"]
    (folder / lib.file_name).write_bytes(b"not a shared library")
    (folder / "vcs_core.sha256").write_text(native.source_hash(lib))
    with pytest.raises(native.NativeLibraryError) as info:
        native.load_library("vcs_core", native.library_path("vcs_core", folder))
    assert "does not load" in str(info.value) and "--sensor python" in str(info.value)
    assert "\n" not in str(info.value)
