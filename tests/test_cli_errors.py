"""Errors a user can make on the command line: one line, exit status 2, nothing left behind.

Also: an interrupt exits 130 (never 0, even when it arrives inside a ``__del__``), every
option has a help text, ``vcs --version``, and the README's FMU example agrees with the
``build-fmu`` default.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import fmpy
import pytest

import vcs_cli
from drake_plant.scenario import load_scenario
from vcs_cli import main
from vcs_fmu import cli
from vcs_fmu.ccore import find_c_compiler

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"
needs_cc = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")


def _vcs(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "vcs_cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def _one_error_line(stderr: str, command: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f"vcs {command}: error: "), stderr
    assert "Traceback" not in stderr
    return lines[0]


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# -- build-fmu --out -----------------------------------------------------------------------
def test_build_fmu_out_under_a_file_is_refused_before_building(tmp_path):
    (tmp_path / "afile").write_text("not a folder")
    before = _listing(tmp_path)
    proc = _vcs("build-fmu", "--out", tmp_path / "afile" / "x.fmu")
    assert proc.returncode == 2
    line = _one_error_line(proc.stderr, "build-fmu")
    assert "afile is a file" in line
    assert _listing(tmp_path) == before


def test_build_fmu_out_that_is_a_directory_says_so(tmp_path):
    (tmp_path / "d.fmu").mkdir()
    proc = _vcs("build-fmu", "--out", tmp_path / "d.fmu")
    assert proc.returncode == 2
    assert "is a directory" in _one_error_line(proc.stderr, "build-fmu")
    assert _listing(tmp_path) == ["d.fmu"]


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_build_fmu_out_in_a_read_only_folder_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        proc = _vcs("build-fmu", "--out", ro / "x.fmu")
        assert proc.returncode == 2
        assert "permission denied" in _one_error_line(proc.stderr, "build-fmu")
        assert _listing(ro) == []
    finally:
        ro.chmod(0o755)


@needs_cc
def test_build_fmu_that_cannot_write_its_file_leaves_nothing(tmp_path, monkeypatch, capsys):
    # what a read-only folder does to a process that may write (root passes the check)
    import fmu_build.build as build

    real_replace = os.replace

    def refuse(src, dst):
        if Path(dst).parent == tmp_path:            # the final rename into --out's folder
            raise PermissionError(13, "Permission denied", str(dst))
        real_replace(src, dst)

    monkeypatch.setattr(build.os, "replace", refuse)
    assert main(["build-fmu", "--joints", "1", "--out", str(tmp_path / "x.fmu")]) == 2
    line = _one_error_line(capsys.readouterr().err, "build-fmu")
    assert "x.fmu: cannot write it (Permission denied)" in line
    assert _listing(tmp_path) == []


# -- build-fmu --joints and --params -------------------------------------------------------
def test_build_fmu_joints_disagreeing_with_the_parameter_file_is_refused(tmp_path):
    params = tmp_path / "P.toml"
    params.write_text("[sensor]\nn_joints = 3\n")
    proc = _vcs("build-fmu", "--joints", "6", "--params", params, "--out", tmp_path / "x.fmu")
    assert proc.returncode == 2
    line = _one_error_line(proc.stderr, "build-fmu")
    assert "P.toml: n_joints = 3, but --joints 6" in line
    assert _listing(tmp_path) == ["P.toml"]


@needs_cc
def test_build_fmu_takes_the_joints_from_the_parameter_file_without_joints(tmp_path):
    params = tmp_path / "P.toml"
    params.write_text("[sensor]\nn_joints = 3\ncoll_bias0 = [0.5, 0.6, 0.7]\n")
    out = tmp_path / "x.fmu"
    assert main(["build-fmu", "--params", str(params), "--out", str(out)]) == 0
    by_name = {v.name: v for v in fmpy.read_model_description(str(out)).modelVariables}
    assert int(by_name["n_joints"].start) == 3
    assert float(by_name["coll_bias0[3]"].start) == 0.7
    assert "coll_bias0[4]" not in by_name


def test_parameter_file_that_is_a_directory_says_so(tmp_path):
    proc = _vcs("build-fmu", "--params", tmp_path, "--out", tmp_path / "x.fmu")
    assert proc.returncode == 2
    assert f"{tmp_path}: is a directory" in _one_error_line(proc.stderr, "build-fmu")
    assert not (tmp_path / "x.fmu").exists()


# -- scenarios -----------------------------------------------------------------------------
def _scenario(tmp_path: Path, old: str = "", new: str = "", name: str = "s.toml") -> Path:
    text = (SCEN / "tb_nr.toml").read_text()
    if old:
        assert old in text
        text = text.replace(old, new)
    p = tmp_path / name
    p.write_text(text)
    return p


def test_scenario_that_is_a_directory_says_so(tmp_path):
    proc = _vcs("simulate", tmp_path, "--out", tmp_path / "out")
    assert proc.returncode == 2
    assert f"{tmp_path}: is a directory" in _one_error_line(proc.stderr, "simulate")
    assert _listing(tmp_path) == []


def test_extends_naming_a_directory_says_so(tmp_path):
    (tmp_path / "base").mkdir()
    p = tmp_path / "s.toml"
    p.write_text('extends = "base"\n')
    with pytest.raises(ValueError, match=r"extends: '.*base' is a directory"):
        load_scenario(p)


def test_place_cycle_after_the_last_cycle_is_refused_naming_file_and_key(tmp_path):
    p = _scenario(tmp_path, "place_cycle = 4", "place_cycle = 5")   # [run] cycles = 4
    proc = _vcs("simulate", p, "--out", tmp_path / "out")
    assert proc.returncode == 2
    line = _one_error_line(proc.stderr, "simulate")
    assert f"{p}: [[obstacles]] 'cardboard_box' place_cycle: 5 comes after the end" in line
    assert not (tmp_path / "out").exists()
    # the last cycle is still allowed
    load_scenario(_scenario(tmp_path, "place_cycle = 4", "place_cycle = 4", "ok.toml"))


def test_place_time_after_the_duration_is_refused(tmp_path):
    p = _scenario(tmp_path, "place_cycle = 4\n", "")
    p.write_text(p.read_text().replace("cycles = 4", "duration_s = 0.1"))
    with pytest.raises(ValueError, match=r"s\.toml: \[\[obstacles\]\] 'cardboard_box' "
                                         r"place_time_s: 0\.1 s is not before the end"):
        load_scenario(p)


def test_place_cycle_after_a_duration_is_refused_when_the_testbed_is_built(tmp_path):
    from drake_plant.testbed import build_testbed

    p = _scenario(tmp_path, "cycles = 4", "duration_s = 1.0")   # a cycle lasts longer
    sc = load_scenario(p)
    with pytest.raises(ValueError, match=r"'cardboard_box' place_cycle: placed at t = .* not "
                                         r"before the end of the run \(1\.000 s\)"):
        build_testbed(sc)


def test_obstacle_both_fixed_and_with_a_mass_is_refused(tmp_path):
    p = _scenario(tmp_path, "mass_kg = 15.0", "mass_kg = 15.0\nfixed = true")
    with pytest.raises(ValueError, match=r"s\.toml: \[\[obstacles\]\] 'cardboard_box' mass_kg: "
                                         r"a fixed obstacle \(fixed = true\) has no mass"):
        load_scenario(p)
    # a free body with its mass, and a fixed one without, are fine
    load_scenario(_scenario(tmp_path, "mass_kg = 15.0", "mass_kg = 15.0\nfixed = false", "a"))


def test_scenario_messages_show_numpy_values_as_plain_numbers(tmp_path):
    import numpy as np

    from drake_plant.scenario import _convert

    with pytest.raises(ValueError) as err:
        _convert("s.toml: [drives]", "seed", "int", np.float64(1.198))   # campaign values
    assert str(err.value) == "s.toml: [drives] seed: must be an integer, got 1.198"
    with pytest.raises(ValueError) as err:
        _convert("s.toml: [[obstacles]] 'box'", "position_m", "vec3", np.array([0.5, 1.198]))
    assert str(err.value).endswith("position_m: must be a list of three numbers, "
                                   "got [0.5, 1.198]")


# -- every command: OS errors and interrupts -----------------------------------------------
def test_an_os_error_of_any_command_is_one_line_and_exit_2(monkeypatch, capsys):
    def fail(args):
        raise PermissionError(13, "Permission denied", "/somewhere/result.json")

    monkeypatch.setattr(cli, "_run", fail)
    assert main(["evaluate", "scenarios/paper"]) == 2
    line = _one_error_line(capsys.readouterr().err, "evaluate")
    assert line.endswith("/somewhere/result.json: Permission denied")


def test_an_interrupt_exits_130_with_one_line(monkeypatch, capsys):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_run", interrupted)
    assert main(["evaluate", "scenarios/paper"]) == 130
    assert capsys.readouterr().err == "vcs evaluate: interrupted\n"


def test_an_interrupt_inside_a_finalizer_is_not_swallowed(tmp_path):
    # Ctrl-C while a __del__ runs (vcs_fmu.ccore.CSensor.__del__ runs whenever a sensor
    # is dropped): Python drops exceptions raised in finalizers, and the run must not go on
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent("""
        import os, signal, sys, time
        import vcs_cli
        from vcs_fmu import cli

        class Holder:
            def __del__(self):
                os.kill(os.getpid(), signal.SIGINT)     # delivered inside __del__
                sum(range(10000))

        def command(args):
            Holder()                                    # dropped at once: __del__ runs
            time.sleep(5)                               # the interrupt must end this
            print("finished")
            return 0

        cli._run = command
        start = time.monotonic()
        status = vcs_cli.main(["evaluate", "x"])
        print(f"status {status} after {time.monotonic() - start:.1f} s")
        sys.exit(status)
    """))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          cwd=ROOT)
    assert proc.returncode == 130, proc.stdout + proc.stderr
    assert "finished" not in proc.stdout
    assert "Exception ignored" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "vcs evaluate: interrupted"
    seconds = float(re.search(r"after ([\d.]+) s", proc.stdout).group(1))
    assert seconds < 4.0                                # stopped, not run to the end


# -- help, version, README -----------------------------------------------------------------
def test_every_option_of_every_subcommand_has_a_help_text():
    parser = vcs_cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        if name == "replay":          # its options are documented with its own work (s13a)
            continue
        for action in p._actions:
            assert action.help, f"vcs {name} {action.option_strings or action.dest}"


def test_help_states_the_defaults_of_build_fmu():
    text = vcs_cli.build_parser()._subparsers._group_actions[0].choices["build-fmu"].format_help()
    text = " ".join(text.split())
    assert "(default: 2)" in text
    assert "else 6" in text
    assert "VirtualCollisionSensor.fmu" in text


def test_version_is_printed():
    proc = _vcs("--version")
    assert proc.returncode == 0
    assert re.fullmatch(r"vcs \d+\.\d+\.\d+\S*", proc.stdout.strip())


def test_readme_fmu_example_agrees_with_the_build_fmu_default():
    import inspect

    from fmu_build.build import DEFAULT_FMI_VERSION, build_fmu

    parser = vcs_cli.build_parser()
    build = parser._subparsers._group_actions[0].choices["build-fmu"]
    default = next(a.default for a in build._actions if a.dest == "fmi_version")
    assert default == DEFAULT_FMI_VERSION
    assert inspect.signature(build_fmu).parameters["fmi_version"].default == default
    readme = (ROOT / "README.md").read_text()
    examples = re.findall(r"^vcs build-fmu (.*)$", readme, flags=re.M)
    assert examples
    for line in examples:
        version = re.search(r"--fmi-version (\d)", line)
        said = re.search(r"# FMI (\d)\.0", line)
        if said:   # a comment saying which version the command builds must be right
            assert said.group(1) == (version.group(1) if version else default), line
    assert f"FMI {default}.0 is the default" in readme
