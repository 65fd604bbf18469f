"""`vcs replay`: reading recorded currents, scoring, outputs, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from vcs_cli import main
from vcs_fmu import SensorParams
from vcs_fmu.logs import read_trace
from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision
from vcs_fmu.tracefile import write_signals_csv

ONSET = 14.4


@pytest.fixture(scope="module")
def labelled_csv(tmp_path_factory):
    # (cleared after 0.2 s as labelled: a contact held on would be flagged again by the
    # cycle envelope as the program moves on, past the label)
    tr = inject_collision(cyclic_currents(cycles=8, seed=1), ONSET, joints=(1,), duration_s=0.2)
    label = ((tr.time >= ONSET) & (tr.time < ONSET + 0.2)).astype(float)
    path = tmp_path_factory.mktemp("rec") / "run.csv"
    write_signals_csv(path, tr.time, {"measured_current": tr.measured_current,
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
    proc = subprocess.run([sys.executable, "-m", "vcs_cli", "replay", str(path),
                           "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "row 3, column 'measured_current_1'" in proc.stderr
    assert "Traceback" not in proc.stderr
    missing = subprocess.run([sys.executable, "-m", "vcs_cli", "replay",
                              str(tmp_path / "nope.csv")], capture_output=True, text=True)
    assert missing.returncode == 2 and "no such file" in missing.stderr
    assert "Traceback" not in missing.stderr


# -- streaming replay and its rough edges ---------------------------------------------------

from vcs_cli import build_parser as _build_parser  # noqa: E402
from vcs_fmu.replay import replay  # noqa: E402


@pytest.fixture(scope="module")
def long_csv(tmp_path_factory):
    """Two minutes, 6 joints, two labelled collisions, adaptation requested."""
    tr = cyclic_currents(cycles=60, seed=3)
    # axis 2 first, axis 4 40 ms later: one episode, more axes than on its first sample
    for onset, joints in ((40.3, (1,)), (40.34, (3,)), (95.1, (0, 4))):
        tr = inject_collision(tr, onset, joints=joints)
    label = (((tr.time >= 40.3) & (tr.time < 40.5)) | ((tr.time >= 95.1) & (tr.time < 95.3)))
    path = tmp_path_factory.mktemp("long") / "long.csv"
    write_signals_csv(path, tr.time, {"measured_current": tr.measured_current,
                                    "model_current": tr.model_current,
                                    "adapt_request": (tr.time >= 0.5).astype(float),
                                    "label": label.astype(float)})
    return path


def _comparable(result):
    return {k: v for k, v in result.items() if k not in ("sensor", "plots", "trace_file")}


@pytest.mark.slow
def test_c_and_python_replays_of_a_long_log_give_the_same_result(long_csv, tmp_path):
    params = SensorParams(learning_cycles=3, cycle_period_s=2.0)
    runs = {}
    for sensor in ("c", "python"):
        out = tmp_path / sensor
        # small blocks: the sensor state is carried over 24 block boundaries
        replay(long_csv, params, out, plots=False, sensor=sensor, block_rows=5000)
        runs[sensor] = json.loads((out / "result.json").read_text())
    assert runs["c"]["sensor"] == "c" and runs["python"]["sensor"] == "python"
    assert _comparable(runs["c"]) == _comparable(runs["python"])
    assert runs["c"]["collisions"][0]["detected"] and len(runs["c"]["detections"]) >= 1
    # one block or many: the same result
    replay(long_csv, params, tmp_path / "whole", plots=False, block_rows=1 << 20)
    whole = json.loads((tmp_path / "whole" / "result.json").read_text())
    assert _comparable(whole) == _comparable(runs["c"])


def test_detection_axes_are_every_axis_flagged_in_the_episode(long_csv, tmp_path):
    out = tmp_path / "o"
    replay(long_csv, SensorParams(), out, plots=False, trace="csv")
    result = json.loads((out / "result.json").read_text())
    data = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    flags = np.column_stack([data[f"collision_{j}"] for j in range(1, 7)]) > 0.5
    wider = 0
    for d in result["detections"]:
        sl = (data["time"] >= d["time"] - 1e-9) & (data["time"] <= d["end_time"] + 1e-9)
        assert d["axes"] == [int(j) + 1 for j in np.flatnonzero(flags[sl].any(axis=0))]
        wider += len(d["axes"]) > int(flags[sl][0].sum())
    assert wider >= 1     # an episode where more axes flag than on its first sample


def test_result_times_are_rounded_to_the_microsecond(long_csv, tmp_path):
    out = tmp_path / "o"
    raw = replay(long_csv, SensorParams(learning_cycles=3, cycle_period_s=2.0), out,
                 plots=False, trace="none")
    result = json.loads((out / "result.json").read_text())

    def times(r):
        t = [r["duration"], r["adaptation"]["set_time"]]
        for c in r["collisions"]:
            t += [c["onset_time"], c["detection_time"], c["detection_delay"]]
        return [x for x in t + [d["time"] for d in r["detections"]] if x is not None]

    assert times(result) == [round(x, 6) for x in times(raw)]
    assert times(result) != times(raw)      # there was float noise to remove
    assert not (out / "trace.csv").exists() and not (out / "trace.parquet").exists()


def test_parquet_log_and_trace_give_the_csv_result(long_csv, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    import pyarrow.csv as pacsv

    log = tmp_path / "long.parquet"
    pq.write_table(pacsv.read_csv(long_csv), log)
    a = replay(long_csv, None, tmp_path / "a", plots=False, trace="none")
    b = replay(log, None, tmp_path / "b", plots=False, trace="parquet")
    assert _comparable(a) | {"scenario": None} == _comparable(b) | {"scenario": None}
    table = pq.read_table(tmp_path / "b" / "trace.parquet")
    assert table.num_rows == a["samples"] == 120_000
    assert {"time", "residue_1", "collision_any", "joint_state_6"} <= set(table.column_names)


def test_whole_run_plot_and_a_zoom_per_detection(long_csv, tmp_path):
    out = tmp_path / "o"
    result = replay(long_csv, None, out, plots=True, trace="none")
    assert sorted(p.name for p in out.glob("*.png")) == [f"joint{i}.png" for i in range(1, 7)]
    assert len(result["plots"]) == 6


def test_replay_into_an_earlier_replay_leaves_no_stale_plots(long_csv, tmp_path):
    out = tmp_path / "o"
    replay(long_csv, None, out, plots=True, trace="none")
    one = _write(tmp_path / "one.csv", GOOD, [[k * 0.001, 1.0, 1.0] for k in range(300)])
    assert main(["replay", str(one), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.glob("*.png")) == ["joint1.png"]


def _vcs(*args):
    return subprocess.run([sys.executable, "-m", "vcs_cli", "replay", *map(str, args)],
                          capture_output=True, text=True)


def test_output_on_a_file_or_under_a_file_is_one_line_and_leaves_nothing(tmp_path):
    log = _write(tmp_path / "ok.csv", GOOD, [[k * 0.001, 1.0, 1.0] for k in range(50)])
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    for out, words in ((a_file, "is a file"), (a_file / "sub", "is a file")):
        proc = _vcs(log, "--out", out)
        assert proc.returncode == 2, proc.stderr
        assert words in proc.stderr and str(a_file) in proc.stderr
        assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert a_file.read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.csv", "taken"]


def test_messages_name_the_file_and_print_plain_numbers(tmp_path):
    missing = _write(tmp_path / "m.csv", ["time", "measured_current_1"], [[0, 1], [0.001, 1]])
    proc = _vcs(missing, "--out", tmp_path / "o1")
    assert proc.returncode == 2 and str(missing) in proc.stderr and "model_current_1" in proc.stderr
    back = _write(tmp_path / "b.csv", GOOD, [[0, 1, 1], [1.198, 1, 1], [1.197, 1, 1]])
    proc = _vcs(back, "--out", tmp_path / "o2")
    assert proc.returncode == 2 and "row 4: time 1.197 does not increase" in proc.stderr
    assert "np.float64" not in proc.stderr
    params = tmp_path / "p.toml"
    params.write_text("alpha = 0.5\n")
    ok = _write(tmp_path / "ok.csv", GOOD, [[k * 0.001, 1.0, 1.0] for k in range(50)])
    proc = _vcs(ok, "--params", params, "--out", tmp_path / "o3")
    assert proc.returncode == 2 and proc.stderr.count(str(params)) == 1 and "alpha" in proc.stderr
    assert "np.float64" not in proc.stderr
    assert not any(p.name.startswith(("o1", "o2", "o3", ".o")) for p in tmp_path.iterdir())


def test_a_file_the_fast_reader_refuses_is_read_exactly(tmp_path):
    rows = [[k * 0.001, 1.0 + 0.001 * k, 1.0] for k in range(400)]
    text = ",".join(GOOD) + "\n" + "".join(f" {a} , {b},{c} \n" + ("\n,,\n" if k == 7 else "")
                                           for k, (a, b, c) in enumerate(rows))
    spaced = tmp_path / "spaced.csv"
    spaced.write_text(text)
    plain = _write(tmp_path / "plain.csv", GOOD, rows)
    a = replay(spaced, None, None)
    b = replay(plain, None, None)
    assert a["samples"] == b["samples"] == 400
    assert _comparable(a) | {"scenario": None} == _comparable(b) | {"scenario": None}


def test_every_replay_option_has_help():
    parser = _build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for action in sub.choices["replay"]._actions:
        assert action.help, action.dest


def test_label_events_found_block_by_block_equal_those_of_the_whole_label():
    from vcs_fmu.replay import _LabelEvents
    from vcs_fmu.results import events_from_labels

    rng = np.random.default_rng(0)
    for _ in range(100):
        label = (rng.random(50) < 0.4).astype(float)
        t = np.arange(50) * 0.1
        cuts = [0, *sorted(rng.choice(np.arange(1, 50), size=4, replace=False)), 50]
        found = _LabelEvents()
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            found.add(t[a:b], label[a:b])
        assert found.events == [[e["onset_time"], e["end_time"]]
                                for e in events_from_labels(t, label)]
