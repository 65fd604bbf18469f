"""Readers fuzzed: logs for ``vcs replay`` (CSV and Parquet) and the scenario, campaign and
parameter TOML loaders. Whatever the file holds, the answer is a valid result or a one-line
error naming the file; never a traceback.

The examples are drawn by hypothesis with a fixed seed (``derandomize``), so a run in CI
is the same run every time; ``VCS_FUZZ_EXAMPLES`` raises the count for a longer search.
"""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drake_plant.evaluation.campaign_file import load_campaign
from drake_plant.scenario import load_scenario
from vcs_cli import main
from vcs_fmu import SensorParams

ROOT = Path(__file__).resolve().parents[1]
N = int(os.environ.get("VCS_FUZZ_EXAMPLES", "40"))
FUZZ = settings(max_examples=N, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow, HealthCheck.data_too_large])

NAMES = ["time", "t", "timestamp", "measured_current_1", "measured_current_2",
         "model_current_1", "model_current_2", "measured_current[1]", "model_current[1]",
         "actual_current_0", "target_current_0", "adapt_request", "label", "x", "ü時", "",
         "time ", "measured_current_1"]
CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-10**30, max_value=10**30).map(str),
    st.sampled_from(["", "nan", "inf", "-inf", "1e308", "1e309", "-0", "0x10", "abc",
                     "1,5", '"1"', "true", "ü", " 1 ", "1e-320"]),
    st.text(max_size=6))


def _replay(path: Path, out: Path) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = main(["replay", str(path), "--out", str(out), "--no-plots",
                       "--trace", "none"])
    return status, err.getvalue()


def _assert_result_or_one_line_error(status: int, err: str, path: Path) -> None:
    assert status in (0, 2), (status, err)
    if status == 2:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1, err
        assert lines[0].startswith("vcs replay: error:") and path.name in lines[0], err


@st.composite
def csv_logs(draw) -> bytes:
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=300))
    header = draw(st.lists(st.sampled_from(NAMES), min_size=0, max_size=7))
    if draw(st.booleans()):                    # mostly a log that could be valid
        header = ["time", "measured_current_1", "model_current_1"] + header[:2]
    rows = []
    n = draw(st.integers(0, 40))
    for k in range(n):
        if draw(st.integers(0, 4)) == 0:
            row = draw(st.lists(CELLS, max_size=len(header) + 2))
        else:
            width = max(len(header) - 1, 0)
            row = [f"{k * 0.001:.3f}"] + [f"{v:.3f}" for v in draw(
                st.lists(st.floats(-5, 5), min_size=width, max_size=width))]
        rows.append(",".join(row))
    text = "\n".join([",".join(header), *rows])
    if draw(st.booleans()):
        text = text[: draw(st.integers(0, len(text)))]            # cut anywhere
    return text.encode(draw(st.sampled_from(["utf-8", "utf-16", "latin-1"])),
                       errors="replace")


def _replay_bytes(data: bytes, name: str, tmp_path_factory) -> None:
    """Replay a log file holding ``data``: a result or a one-line error naming it."""
    folder = tmp_path_factory.mktemp("log")
    path = folder / name
    path.write_bytes(data)
    status, err = _replay(path, folder / "out")
    _assert_result_or_one_line_error(status, err, path)


@FUZZ
@given(data=csv_logs())
def test_any_csv_log_replays_or_fails_in_one_line(data, tmp_path_factory):
    _replay_bytes(data, "log.csv", tmp_path_factory)


@st.composite
def parquet_logs(draw) -> bytes:
    kind = draw(st.integers(0, 3))
    if kind == 0:
        return draw(st.binary(max_size=200))
    n = draw(st.integers(0, 30))
    names = draw(st.lists(st.sampled_from(NAMES), min_size=1, max_size=6))
    if draw(st.booleans()):
        names = ["time", "measured_current_1", "model_current_1"] + names[:2]
    cols = {}
    for i, name in enumerate(names):
        typ = draw(st.sampled_from(["f8", "i8", "str", "bool", "f4"]))
        key = name if name not in cols else f"{name}"
        if typ == "str":
            arr = pa.array(draw(st.lists(st.text(max_size=4), min_size=n, max_size=n)))
        elif typ == "bool":
            arr = pa.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
        elif typ == "i8":
            arr = pa.array(draw(st.lists(st.integers(-2**62, 2**62), min_size=n, max_size=n)),
                           pa.int64())
        else:
            vals = np.arange(n) * 0.001 if name == "time" and draw(st.booleans()) else \
                draw(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32),
                              min_size=n, max_size=n))
            arr = pa.array(np.asarray(vals, dtype=typ))
        cols[f"{key}\x00{i}"] = (key, arr)
    table = pa.Table.from_arrays([a for _k, a in cols.values()],
                                 names=[k for k, _a in cols.values()])   # duplicates allowed
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    data = sink.getvalue().to_pybytes()
    if kind == 3:
        data = data[: draw(st.integers(0, len(data)))]
    return data


@FUZZ
@given(data=parquet_logs())
def test_any_parquet_log_replays_or_fails_in_one_line(data, tmp_path_factory):
    _replay_bytes(data, "log.parquet", tmp_path_factory)


# -- TOML loaders ------------------------------------------------------------------------
VALUES = st.one_of(st.integers(-10**20, 10**20), st.floats(allow_nan=True),
                   st.booleans(), st.text(max_size=8),
                   st.lists(st.floats(-10, 10), max_size=8),
                   st.lists(st.text(max_size=3), max_size=3),
                   st.dictionaries(st.text(max_size=4), st.integers(), max_size=2))


def _toml_value(v) -> str:
    import tomli_w

    return tomli_w.dumps({"v": v})[4:].strip()


def _loads_or_one_line_error(load, path: Path):
    try:
        return load(path)
    except (ValueError, FileNotFoundError) as exc:       # ScenarioError, CampaignError
        msg = str(exc)
        assert "\n" not in msg.strip(), msg
        assert path.name in msg or str(path) in msg, msg
        return None


SCENARIO_KEYS = {
    "arm": ["file", "base_xyz_m", "tcp_link", "tcp_offset_m", "packages", "joints",
            "locked_joints", "locked_positions_deg", "cartesian_task"],
    "drives": ["torque_constant_nm_a", "noise_rms_a", "seed", "gear_ratio",
               "encoder_counts_per_rev", "velocity_filter_hz"],
    "run": ["cycles", "adapt_request_s", "time_step_s", "min_collision_force_n"],
    "reaction": ["mode", "brakes", "brake_delay_s"],
    "sensor": ["alpha", "learning_cycles", "coll_bias0", "filter_order", "cycle_envelope"],
    "program": ["home_deg"],
}


@st.composite
def scenario_texts(draw) -> str:
    if draw(st.integers(0, 9)) == 0:
        return draw(st.text(max_size=200))
    lines = [f'extends = "{ROOT / "scenarios" / "test_arm.toml"}"']
    for section in draw(st.lists(st.sampled_from(sorted(SCENARIO_KEYS)), max_size=3,
                                 unique=True)):
        lines.append(f"[{section}]")
        for key in draw(st.lists(st.sampled_from(SCENARIO_KEYS[section] + ["nonsense"]),
                                 max_size=3, unique=True)):
            lines.append(f"{key} = {_toml_value(draw(VALUES))}")
    if draw(st.booleans()):
        lines += ["[[obstacles]]", f"name = {_toml_value(draw(st.text(max_size=5)))}",
                  f"mass_kg = {_toml_value(draw(VALUES))}"]
    return "\n".join(lines) + "\n"


@FUZZ
@given(text=scenario_texts())
def test_any_scenario_file_loads_or_fails_in_one_line(text, tmp_path_factory):
    path = tmp_path_factory.mktemp("sc") / "fuzz.toml"
    path.write_text(text)
    _loads_or_one_line_error(load_scenario, path)


@st.composite
def campaign_texts(draw) -> str:
    if draw(st.integers(0, 9)) == 0:
        return draw(st.text(max_size=200))
    lines = ["[campaign]"]
    fields = {"name": st.text(max_size=5), "scenario": st.sampled_from(
        ["../quick_box.toml", "nowhere.toml", ""]), "sensors": st.lists(st.sampled_from(
            ["basic", "adaptive", "envelope", "observer", "x"]), max_size=3),
        "method": st.sampled_from(["grid", "random", "sobol", "other"]),
        "samples": VALUES, "seed": VALUES, "replay": st.sampled_from(["c", "python", "fmu"])}
    for key in draw(st.lists(st.sampled_from(sorted(fields)), max_size=7, unique=True)):
        lines.append(f"{key} = {_toml_value(draw(fields[key]))}")
    for _ in range(draw(st.integers(0, 2))):
        lines += ["[[factors]]", "key = " + _toml_value(draw(st.sampled_from(
            ["drives.seed", "obstacles.cardboard_box.mass_kg", "sensor.alpha",
             "obstacles.cardboard_box.position_m[1]", "run.nope", "x", "drives.seed[3]"]))),
                  ("values" if draw(st.booleans()) else "range") + " = "
                  + _toml_value(draw(VALUES))]
    return "\n".join(lines) + "\n"


@FUZZ
@given(text=campaign_texts())
def test_any_campaign_file_loads_or_fails_in_one_line(text, tmp_path_factory):
    folder = tmp_path_factory.mktemp("camp")
    (folder / "sub").mkdir()
    path = folder / "sub" / "fuzz.toml"
    path.write_text(text)
    import shutil

    for name in ("quick_box.toml", "test_arm.toml"):
        shutil.copy(ROOT / "scenarios" / name, folder / name)
    _loads_or_one_line_error(load_campaign, path)


PARAM_FIELDS = ["n_joints", "dt", "alpha", "filter_order", "filter_cutoff_hz", "coll_bias0",
                "learning_cycles", "cycle_period_s", "us_buffer_len", "noise_k", "delta",
                "cycle_envelope", "envelope_margin", "tau_a_s", "nonsense"]


@st.composite
def param_texts(draw) -> str:
    if draw(st.integers(0, 9)) == 0:
        return draw(st.text(max_size=200))
    head = "[sensor]\n" if draw(st.booleans()) else ""
    keys = draw(st.lists(st.sampled_from(PARAM_FIELDS), max_size=5, unique=True))
    return head + "".join(f"{k} = {_toml_value(draw(VALUES))}\n" for k in keys)


@FUZZ
@given(text=param_texts())
def test_any_parameter_file_loads_or_fails_in_one_line(text, tmp_path_factory):
    path = tmp_path_factory.mktemp("par") / "params.toml"
    path.write_text(text)
    params = _loads_or_one_line_error(SensorParams.from_toml, path)
    if params is not None:
        assert params.n_joints >= 1


@pytest.mark.parametrize("name", ["empty.csv", "empty.parquet"])
def test_an_empty_log_is_a_one_line_error(name, tmp_path):
    path = tmp_path / name
    path.write_bytes(b"")
    status, err = _replay(path, tmp_path / "out")
    assert status == 2
    _assert_result_or_one_line_error(status, err, path)


# -- what the fuzzing found, kept as plain regression tests ---------------------------------
def test_a_csv_log_that_is_not_utf8_text_names_the_file(tmp_path):
    path = tmp_path / "binary.csv"
    path.write_bytes(b"\x80\x81time,measured_current_1\n")
    status, err = _replay(path, tmp_path / "out")
    assert status == 2 and "binary.csv: not a UTF-8 text file" in err


def test_a_parquet_log_with_a_column_twice_is_a_one_line_error(tmp_path):
    path = tmp_path / "twice.parquet"
    t = np.arange(5) * 0.001
    pq.write_table(pa.Table.from_arrays([pa.array(t), pa.array(t), pa.array(t), pa.array(t)],
                                        names=["time", "measured_current_1",
                                               "model_current_1", "time"]), path)
    status, err = _replay(path, tmp_path / "out")
    assert status == 2 and "twice.parquet: column 'time' appears 2 times" in err


def test_a_log_sampled_too_slowly_for_the_filter_names_the_file_and_the_rate(tmp_path):
    path = tmp_path / "slow.csv"
    path.write_text("time,measured_current_1,model_current_1\n"
                    + "".join(f"{k},0.1,0.1\n" for k in range(20)))
    status, err = _replay(path, tmp_path / "out")
    assert status == 2
    assert "slow.csv: sampled every 1 s (1 Hz)" in err and "filter_cutoff_hz" in err
