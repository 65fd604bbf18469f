"""`vcs replay`: reading recorded currents, scoring, outputs, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from vcs_fmu.cli import main
from vcs_fmu.replay import read_trace, write_trace_csv
from vcs_fmu.synthetic import cyclic_currents, inject_collision

ONSET = 14.4


@pytest.fixture(scope="module")
def labelled_csv(tmp_path_factory):
    tr = inject_collision(cyclic_currents(cycles=8, seed=1), ONSET, joints=(1,))
    label = ((tr.time >= ONSET) & (tr.time < ONSET + 0.2)).astype(float)
    path = tmp_path_factory.mktemp("rec") / "run.csv"
    write_trace_csv(path, tr.time, {"measured_current": tr.measured_current,
                                    "model_current": tr.model_current,
                                    "adapt_request": (tr.time >= 0.5).astype(float),
                                    "label": label})
    return path


def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))
    return path


def test_replay_detects_labelled_collision_and_writes_outputs(labelled_csv, tmp_path, capsys):
    params = tmp_path / "p.toml"
    params.write_text("learning_cycles = 3\ncycle_period_s = 2.0\n")
    out = tmp_path / "out"
    assert main(["replay", str(labelled_csv), "--params", str(params), "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert len(result["collisions"]) == 1
    col = result["collisions"][0]
    assert col["detected"] and col["axes_detected"] == [2]
    assert 0 < col["detection_delay"] < 0.05
    assert result["false_alarms"] == []
    assert result["adaptation"]["requested"] and result["adaptation"]["set_time"] > 6.0
    # every parameter the run used (a reader can tell basic from adaptive, alpha included)
    from vcs_fmu.params import SensorParams

    expected = SensorParams(learning_cycles=3, cycle_period_s=2.0).to_dict()
    got = dict(result["sensor_params"])
    assert got.pop("dt") == pytest.approx(expected.pop("dt"))    # the file's sampling period
    assert got == expected
    # when Set happened and why: after the learning time, on a reliable estimate
    ad = result["adaptation"]
    assert ad["learning_end_time"] <= ad["set_time"]
    assert ad["last_growth_time"] <= ad["set_time"] - 2.0 + 1e-9     # one cycle stable
    assert ad["set_reason"].startswith("learning time 6 s passed")
    assert sorted(p.name for p in out.glob("joint*.png")) == [f"joint{i}.png" for i in range(1, 7)]
    header = (out / "trace.csv").read_text().splitlines()[0].split(",")
    for name in ("time", "residue_1", "threshold_6", "joint_state_3", "collision_any",
                 "adapt_state", "measured_current_1", "model_current_6"):
        assert name in header
    assert "DETECTED" in capsys.readouterr().out


def test_rtde_column_names_are_recognised(tmp_path):
    t = np.arange(50) * 0.002
    header = ["timestamp"] + [f"actual_current_{j}" for j in range(6)] + \
        [f"target_current_{j}" for j in range(6)] + ["actual_q_0"]
    rows = [[ti] + [1.0] * 12 + [0.3] for ti in t]
    rec = read_trace(_write(tmp_path / "ur.csv", header, rows))
    assert rec.measured_current.shape == (50, 6)
    assert rec.dt == pytest.approx(0.002)
    assert rec.columns[0][0] == "actual_current_0"


def test_custom_prefixes(tmp_path):
    header = ["sec", "imeas1", "imeas2", "idm1", "idm2"]
    rows = [[k * 0.001, 1, 2, 1, 2] for k in range(20)]
    rec = read_trace(_write(tmp_path / "c.csv", header, rows), time_column="sec",
                     measured_prefix="imeas", model_prefix="idm")
    assert rec.model_current.shape == (20, 2)


GOOD = ["time", "measured_current_1", "model_current_1"]


@pytest.mark.parametrize("header,rows,message", [
    (GOOD, [], "no data rows"),
    (GOOD, [[0, 1, 1], [0.001, "nan", 1]], "row 3, column 'measured_current_1'"),
    (GOOD, [[0, 1, 1], [0.001, 1, "inf"]], "row 3, column 'model_current_1'"),
    (GOOD, [[0, 1, 1], [0.001, 1, "abc"]], "not a number"),
    (GOOD, [[0, 1, 1], [0.001, 1]], "row 3 has 2 fields"),
    (GOOD, [[0, 1, 1], [0.001, 1, 1], [0.001, 1, 1]], "row 4: time"),
    (GOOD, [[0, 1, 1], [0.001, 1, 1], [0.0025, 1, 1]], "non-uniform sampling"),
    (["time", "measured_current_1"], [[0, 1], [0.001, 1]], "'model_current_1': missing"),
    (["time", "measured_current_1", "model_current_1", "model_current_2"],
     [[0, 1, 1, 1], [0.001, 1, 1, 1]], "'model_current_2': extra"),
    (["sec", "measured_current_1", "model_current_1"], [[0, 1, 1], [0.001, 1, 1]],
     "no time column"),
    (["time", "x"], [[0, 1], [0.001, 1]], "no current columns"),
])
def test_bad_files_are_refused_with_the_row_or_column(tmp_path, header, rows, message):
    path = _write(tmp_path / "bad.csv", header, rows)
    with pytest.raises(ValueError, match=message.replace("[", r"\[")):
        read_trace(path)


def test_empty_file_and_joint_count_mismatch(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(ValueError, match="empty"):
        read_trace(empty)
    path = _write(tmp_path / "two.csv", GOOD, [[0, 1, 1], [0.001, 1, 1]])
    with pytest.raises(ValueError, match="the parameters say 6"):
        read_trace(path, n_joints=6)


def test_command_line_bad_input_exits_nonzero_without_traceback(tmp_path):
    path = _write(tmp_path / "bad.csv", GOOD, [[0, 1, 1], [0.001, "nan", 1]])
    proc = subprocess.run([sys.executable, "-m", "vcs_fmu.cli", "replay", str(path),
                           "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "row 3, column 'measured_current_1'" in proc.stderr
    assert "Traceback" not in proc.stderr
    missing = subprocess.run([sys.executable, "-m", "vcs_fmu.cli", "replay",
                              str(tmp_path / "nope.csv")], capture_output=True, text=True)
    assert missing.returncode == 2 and "no such file" in missing.stderr
    assert "Traceback" not in missing.stderr
