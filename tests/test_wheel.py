"""The built wheel: loads on manylinux_2_28 hosts, runs the C core with no compiler around."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision
from vcs_fmu.tracefile import write_signals_csv

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
#: manylinux_2_28: RHEL 8 / AlmaLinux 8, Debian 10, Ubuntu 18.10 and newer.
MANYLINUX_GLIBC = (2, 28)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """``pip wheel`` of a copy of the tracked files (no build left over from the checkout)."""
    tmp = tmp_path_factory.mktemp("wheel")
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if files.returncode != 0:
        pytest.skip("not a git checkout")
    src = tmp / "src"
    for path in files.stdout.split():
        if (ROOT / path).is_file():
            (src / path).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / path, src / path)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w",
                           str(tmp / "dist"), str(src)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (built,) = (tmp / "dist").glob("vcs_fmu-*.whl")
    return built


def test_auditwheel_reports_manylinux_2_28_or_older(wheel):
    auditwheel = (shutil.which("auditwheel", path=str(Path(sys.executable).parent))
                  or shutil.which("auditwheel"))
    if auditwheel is None:
        pytest.skip("auditwheel is not installed (pip install -e '.[dev]')")
    proc = subprocess.run([auditwheel, "show", str(wheel)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    tag = re.search(r'platform tag:\s*"manylinux_(\d+)_(\d+)_', proc.stdout)
    assert tag, proc.stdout
    assert (int(tag.group(1)), int(tag.group(2))) <= MANYLINUX_GLIBC, proc.stdout


@pytest.fixture(scope="module")
def fresh_venv(wheel, tmp_path_factory) -> Path:
    """A new venv with the wheel installed and the dependencies of this one (a .pth file:
    nothing downloaded)."""
    venv = tmp_path_factory.mktemp("venv") / "env"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                          capture_output=True, text=True, check=True).stdout.strip()
    (Path(site) / "main_venv.pth").write_text(sysconfig.get_path("purelib") + "\n")
    proc = subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--no-index",
                           str(wheel)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return venv


def _no_compiler_env(venv: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("CC", "PYTHONPATH")}
    env["PATH"] = str(venv / "bin")
    for name in ("cc", "gcc", "clang"):
        assert shutil.which(name, path=env["PATH"]) is None, name
    return env


def _vcs(venv: Path, *args, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(venv / "bin" / "vcs"), *args], capture_output=True, text=True,
                          env=_no_compiler_env(venv), cwd=cwd)


def test_the_installed_package_is_the_wheels(fresh_venv, tmp_path):
    proc = subprocess.run([str(fresh_venv / "bin" / "python"), "-c",
                           "import vcs_fmu.native as n; print(n.library_path('vcs_core'))"],
                          capture_output=True, text=True, env=_no_compiler_env(fresh_venv),
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert Path(proc.stdout.strip()).is_relative_to(fresh_venv), proc.stdout


def test_simulate_runs_the_c_core_without_a_compiler(fresh_venv, tmp_path):
    scenario = tmp_path / "wheel_check.toml"
    scenario.write_text(f'extends = "{ROOT / "scenarios" / "quick_box.toml"}"\n\n'
                        '[scenario]\nname = "wheel_check"\n')
    proc = _vcs(fresh_venv, "simulate", str(scenario), "--quiet", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result["sensor"] == "c"
    assert "compil" not in proc.stderr


def test_replay_runs_the_c_core_without_a_compiler(fresh_venv, tmp_path):
    tr = inject_collision(cyclic_currents(cycles=8, seed=5), 14.4, joints=(1,))
    log = tmp_path / "run.csv"
    write_signals_csv(log, tr.time, {"measured_current": tr.measured_current,
                                   "model_current": tr.model_current,
                                   "adapt_request": (tr.time >= 0.5).astype(float)})
    params = tmp_path / "paper.toml"
    params.write_text('preset = "paper"\n')        # the published sensor: one episode
    proc = _vcs(fresh_venv, "replay", str(log), "--out", "out", "--params", str(params),
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result["sensor"] == "c" and len(result["detections"]) == 1


def test_build_fmu_packs_a_valid_fmu_without_a_compiler(fresh_venv, tmp_path):
    for version, joints in (("2", "3"), ("3", "7")):
        out = tmp_path / f"sensor{version}.fmu"
        proc = _vcs(fresh_venv, "build-fmu", "--joints", joints, "--fmi-version", version,
                    "--out", str(out), cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert "fmpy validation: no problems" in proc.stdout
        check = subprocess.run(
            [str(fresh_venv / "bin" / "python"), "-c",
             "import sys; from fmpy import simulate_fmu; "
             "r = simulate_fmu(sys.argv[1], stop_time=0.05, output=['collision_any']); "
             "print(len(r), bool(r['collision_any'].any()))", str(out)],
            capture_output=True, text=True, env=_no_compiler_env(fresh_venv), cwd=tmp_path)
        assert check.returncode == 0, check.stderr[-2000:]
        assert check.stdout.split() == ["51", "False"], check.stdout
