"""The `vcs` command line: sub-commands, parameters files, errors without tracebacks."""

from __future__ import annotations

import subprocess
import sys

import fmpy

from vcs_cli import main


def test_build_fmu_takes_start_values_from_a_parameter_file(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text("[sensor]\nalpha = 1.25\ncoll_bias0 = [0.5, 0.6]\n")
    out = tmp_path / "s.fmu"
    assert main(["build-fmu", "--joints", "2", "--fmi-version", "2", "--params", str(params),
                 "--out", str(out)]) == 0
    start = {v.name: v.start for v in fmpy.read_model_description(str(out)).modelVariables}
    assert float(start["alpha"]) == 1.25
    assert float(start["coll_bias0[2]"]) == 0.6


def test_bad_parameter_file_is_reported_by_name(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text("alpha = 0.9\n")
    proc = subprocess.run([sys.executable, "-m", "vcs_cli", "build-fmu", "--params",
                           str(params), "--out", str(tmp_path / "x.fmu")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "alpha" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x.fmu").exists()
