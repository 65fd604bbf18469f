"""Real outputs against their JSON Schemas: ``result.json`` of ``vcs replay`` and ``vcs simulate``,
the rows of ``cases.parquet`` of ``vcs campaign``.

The outputs are made cheaply: a replay of a short synthetic log (random-free cyclic program,
noise, a model error, one collision), ``scenarios/quick_box.toml`` simulated, and the tiny
campaign run serially. Each schema must accept them, describe every field they hold, and
refuse a damaged copy.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest

jsonschema = pytest.importorskip("jsonschema")

from vcs_cli import main  # noqa: E402
from vcs_fmu.params import SensorParams  # noqa: E402
from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision  # noqa: E402
from vcs_fmu.tracefile import write_signals_csv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ONSET_S = 6.4


def _schema(package: str, name: str) -> dict:
    schema = json.loads(files(package).joinpath(name).read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return schema


@pytest.fixture(scope="module")
def result_schema():
    return _schema("vcs_fmu.schemas", "result.schema.json")


@pytest.fixture(scope="module")
def cases_schema():
    return _schema("drake_plant.evaluation.schemas", "cases.schema.json")


def _replay(tmp: Path, labelled: bool) -> dict:
    tr = inject_collision(cyclic_currents(cycles=4, seed=3), ONSET_S, joints=(1, 4))
    columns = {"measured_current": tr.measured_current, "model_current": tr.model_current,
               "adapt_request": (tr.time >= 0.5).astype(float)}
    if labelled:
        columns["label"] = ((tr.time >= ONSET_S) & (tr.time < ONSET_S + 0.2)).astype(float)
    log = tmp / "log.csv"
    write_signals_csv(log, tr.time, columns)
    (tmp / "params.toml").write_text("learning_cycles = 2\ncycle_period_s = 2.0\n")
    out = tmp / "out"
    assert main(["replay", str(log), "--params", str(tmp / "params.toml"), "--out", str(out),
                 "--no-plots"]) == 0
    return json.loads((out / "result.json").read_text())


@pytest.fixture(scope="module")
def replay_result(tmp_path_factory):
    return _replay(tmp_path_factory.mktemp("replay"), labelled=True)


@pytest.fixture(scope="module")
def simulate_result(tmp_path_factory):
    out = tmp_path_factory.mktemp("simulate") / "out"
    assert main(["simulate", str(ROOT / "scenarios" / "quick_box.toml"), "--out", str(out),
                 "--quiet"]) == 0
    return json.loads((out / "result.json").read_text())


@pytest.fixture(scope="module")
def tiny_campaign(tmp_path_factory):
    from drake_plant.evaluation import campaign

    out = tmp_path_factory.mktemp("tiny")
    campaign.run_campaign(ROOT / "scenarios" / "campaigns" / "tiny.toml", out, serial=True,
                          quiet=True, report=False)
    return out / "cases.parquet"


def _undescribed(value, schema: dict, root: dict, where: str = "") -> list[str]:
    """Keys of ``value`` (recursively) that the schema names nowhere."""
    if "$ref" in schema:
        schema = root["$defs"][schema["$ref"].rsplit("/", 1)[1]]
    missing = []
    if isinstance(value, dict):
        props = schema.get("properties")
        if props is None:                  # a free-form table (per obstacle, per parameter)
            return []
        for key, v in value.items():
            if key not in props:
                missing.append(f"{where}.{key}")
            else:
                missing += _undescribed(v, props[key], root, f"{where}.{key}")
    elif isinstance(value, list) and isinstance(schema.get("items"), dict):
        for v in value:
            missing += _undescribed(v, schema["items"], root, f"{where}[]")
    return missing


def test_a_replay_result_matches_its_schema(result_schema, replay_result):
    jsonschema.validate(replay_result, result_schema)
    assert replay_result["collisions"][0]["detected"]          # the log's collision, scored
    assert replay_result["collisions"][0]["axes_detected"][0] >= 1
    assert _undescribed(replay_result, result_schema, result_schema) == []


def test_a_replay_without_ground_truth_matches_its_schema(result_schema, tmp_path):
    result = _replay(tmp_path, labelled=False)
    assert result["collisions"] is None and result["false_alarms"] is None
    jsonschema.validate(result, result_schema)


def test_a_simulate_result_matches_its_schema(result_schema, simulate_result):
    jsonschema.validate(simulate_result, result_schema)
    assert simulate_result["collisions"][0]["obstacle"] == "cardboard_box"
    assert simulate_result["collisions"][0]["peak_contact_force"] > 20.0
    assert _undescribed(simulate_result, result_schema, result_schema) == []


def test_result_json_records_every_sensor_parameter(replay_result, simulate_result):
    fields = {f.name for f in dataclasses.fields(SensorParams)}
    assert set(replay_result["sensor_params"]) == fields
    assert set(simulate_result["sensor_params"]) == fields


def test_the_result_schema_refuses_a_damaged_result(result_schema, replay_result):
    for damage in (lambda r: r.pop("collisions"),
                   lambda r: r["collisions"][0].update(axes_detected=[0]),   # axes are 1-based
                   lambda r: r.update(sensor="matlab"),
                   lambda r: r["adaptation"].update(requested="yes"),
                   lambda r: r.update(dt=0.0)):
        bad = copy.deepcopy(replay_result)
        damage(bad)
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, result_schema)


def test_every_row_of_a_campaign_matches_the_cases_schema(cases_schema, tiny_campaign):
    import pyarrow.parquet as pq

    from drake_plant.evaluation.campaign_file import load_campaign

    table = pq.read_table(tiny_campaign)
    rows = table.to_pylist()
    factors = [f.key for f in load_campaign(ROOT / "scenarios" / "campaigns" /
                                            "tiny.toml").factors]
    assert len(rows) == 4 * 2                              # 4 cases x 2 detectors
    for row in rows:
        jsonschema.validate(row, cases_schema)
        assert row["status"] == "ok" and row["detected"] is True
    # the columns in the documented order, then one per factor; their Arrow types
    described = list(cases_schema["properties"])
    assert table.schema.names == described + factors
    for name in described:
        assert str(table.schema.field(name).type) == cases_schema["properties"][name][
            "x-arrow-type"], name


def test_the_cases_schema_refuses_a_damaged_row(cases_schema, tiny_campaign):
    import pyarrow.parquet as pq

    row = pq.read_table(tiny_campaign).to_pylist()[0]
    for damage in (lambda r: r.pop("detection_delay"),
                   lambda r: r.update(status="fine"),
                   lambda r: r.update(false_alarms=-1),
                   lambda r: r.update(error="a message on an ok row")):
        bad = copy.deepcopy(row)
        damage(bad)
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, cases_schema)
    assert np.isfinite(row["wall_s"])
