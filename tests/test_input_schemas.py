"""The JSON Schemas of scenario and campaign files: made from the models that read the files,
shipped as they are made, true of every shipped file and not vacuous."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from drake_plant.evaluation.plan import PLAN_FILE
from drake_plant.input_schemas import SCHEMA_DIR, input_schemas, text_of
from drake_plant.scenario import ScenarioError, load_scenario

jsonschema = pytest.importorskip("jsonschema")

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"
CAMPAIGNS = sorted((SCEN / "campaigns").glob("*.toml"))
SCENARIOS = sorted(p for p in SCEN.rglob("*.toml")
                   if p.parent.name != "campaigns" and p.name != PLAN_FILE)


def _schema(name: str) -> dict:
    schema = json.loads((SCHEMA_DIR / name).read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return schema


@pytest.mark.parametrize("name", sorted(input_schemas()))
def test_the_shipped_schema_is_the_one_the_models_make(name):
    assert (SCHEMA_DIR / name).read_text() == text_of(input_schemas()[name]), \
        f"run python -m drake_plant.input_schemas ({name} is stale)"


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: str(p.relative_to(SCEN)))
def test_every_shipped_scenario_file_is_valid_for_the_schema(path):
    jsonschema.validate(tomllib.loads(path.read_text()), _schema("scenario.schema.json"))


@pytest.mark.parametrize("path", CAMPAIGNS, ids=lambda p: p.name)
def test_every_shipped_campaign_file_is_valid_for_the_schema(path):
    jsonschema.validate(tomllib.loads(path.read_text()), _schema("campaign.schema.json"))


@pytest.mark.parametrize(("doc", "why"), [
    ({"drives": {"torque_constnat_nm_a": 1.0}}, "Additional properties"),
    ({"drives": {"current_limit_a": -3.0}}, "minimum"),
    ({"drives": {"current_limit_a": 5000.0}}, "maximum"),
    ({"reaction": {"mode": "halt"}}, "is not one of"),
    ({"run": {"cycles": "five"}}, "not of type"),
    ({"program": {"moves": [{"to_deg": [0.0]}]}}, "'kind' is a required property"),
    ({"obstacles": [{"name": "box", "position_m": [1.0, 2.0]}]}, "too short"),
    ({"sensor": {"alfa": 0.9}}, "Additional properties"),
])
def test_the_scenario_schema_refuses_what_the_loader_refuses(doc, why):
    with pytest.raises(jsonschema.ValidationError) as err:
        jsonschema.validate(doc, _schema("scenario.schema.json"))
    assert why in str(err.value) or why in repr(err.value.schema)


def test_the_campaign_schema_refuses_an_unknown_method():
    with pytest.raises(jsonschema.ValidationError, match="is not one of"):
        jsonschema.validate({"campaign": {"scenario": "a.toml", "method": "latin"}},
                            _schema("campaign.schema.json"))


def test_a_file_naming_its_schema_loads(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(f'"$schema" = "{SCHEMA_DIR / "scenario.schema.json"}"\n'
                 f'extends = "{SCEN / "quick_box.toml"}"\n[run]\ncycles = 2\n')
    assert load_scenario(p).run.cycles == 2.0


def test_every_problem_of_a_file_is_in_the_one_message(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(f'extends = "{SCEN / "quick_box.toml"}"\n'
                 '[drives]\ncurrent_limit_a = -1.0\nseed = 1.5\nnoise_rms_a = 3.0\n'
                 '[reaction]\nmood = "calm"\n'
                 '[[program.moves]]\nkind = "joint"\n')
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    lines = str(err.value).splitlines()
    assert lines[0] == f"{p}: 5 problems:"
    assert [line.strip().split(": ", 1)[0] for line in lines[1:]] == [str(p)] * 5
    text = str(err.value)
    for part in ("[drives] current_limit_a: must be > 0, got -1.0",
                 "[drives] seed: must be an integer, got 1.5",
                 "[drives] noise_rms_a: 3.0 is implausibly large",
                 "[reaction] mood: unknown key",
                 "[[program.moves]] #1 to_deg: a joint move needs its target in deg"):
        assert part in text, part
