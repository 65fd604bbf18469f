"""Typed scenarios and ``extends``: merge rules, errors naming the right file, the paper plan."""

from __future__ import annotations

import dataclasses
import subprocess
import tomllib
from pathlib import Path

import pytest

from drake_plant.evaluation.plan import PLAN_FILE, load_plan
from drake_plant.scenario import (
    Run,
    ScenarioError,
    load_raw,
    load_scenario,
    merge,
    scenario_from_raw,
)

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"
PAPER = SCEN / "paper"
PAPER_SCENARIOS = sorted(p for p in PAPER.glob("*.toml") if p.name != PLAN_FILE)


def _plain(value):
    """Section models as dicts (``model_dump``), recursively, for comparing scenarios."""
    if hasattr(value, "model_dump"):
        return value.model_dump()
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def _fields(sc) -> dict:
    return {f.name: _plain(getattr(sc, f.name)) for f in dataclasses.fields(sc)
            if f.name != "path"}


def _child(tmp_path: Path, text: str, base: str = "tb_nr.toml", name: str = "child.toml") -> Path:
    """A scenario in ``tmp_path/sub`` extending a copy of a shipped one in ``tmp_path``."""
    (tmp_path / base).write_text((SCEN / base).read_text())
    (tmp_path / "sub").mkdir(exist_ok=True)
    p = tmp_path / "sub" / name
    p.write_text(f'extends = "../{base}"\n' + text)
    return p


def test_sections_are_typed_with_their_defaults_from_the_dataclass():
    sc = load_scenario(SCEN / "tb_nr.toml")
    assert isinstance(sc.run, Run)
    assert sc.run.time_step_s == Run().time_step_s == 0.001
    assert sc.run.cycles == 4.0 and sc.arm.tcp_link == "payload"
    assert sc.moves is sc.program.moves and sc.moves[1].name == "top to bottom"


def test_extends_inherits_everything_it_does_not_override(tmp_path):
    p = _child(tmp_path, "[run]\ncycles = 6\n")   # the box comes in cycle 4: at least 4
    child, base = load_scenario(p), load_scenario(SCEN / "tb_nr.toml")
    assert child.run.cycles == 6.0
    child.run.cycles = base.run.cycles
    assert _fields(child) == _fields(base)


def test_tables_merge_key_by_key_and_obstacles_by_name(tmp_path):
    p = _child(tmp_path, '[drives]\nseed = 7\n\n'
               '[[obstacles]]\nname = "cardboard_box"\nposition_m = [0.92, 0.1, 0.5]\n'
               'support = { material = "steel" }\n\n'
               '[[obstacles]]\nname = "post"\nshape = "sphere"\nradius_m = 0.1\n'
               'position_m = [0.0, 1.5, 0.1]\nmaterial = "steel"\nfixed = true\n')
    sc = load_scenario(p)
    assert sc.drives.seed == 7 and sc.drives.noise_rms_a == 0.02
    box, post = sc.obstacles
    assert (box.name, post.name) == ("cardboard_box", "post")
    assert box.position_m == [0.92, 0.1, 0.5]
    assert box.mass_kg == 15.0 and box.place_cycle == 4          # kept from the base
    assert box.support.material == "steel" and box.support.size_m == [0.6, 0.6, 0.3]


def test_other_arrays_are_replaced_whole(tmp_path):
    p = _child(tmp_path, '[[program.moves]]\nkind = "dwell"\ntime_s = 1.0\n')
    sc = load_scenario(p)
    assert [(m.kind, m.time_s) for m in sc.moves] == [("dwell", 1.0)]
    assert sc.program.home_deg == [0, -9, 18.9, 0, 80.1, 0]


def test_empty_obstacle_array_removes_the_inherited_obstacles(tmp_path):
    sc = load_scenario(_child(tmp_path, "obstacles = []\n"))
    assert sc.obstacles == []


def test_setting_duration_drops_the_inherited_cycles(tmp_path):
    sc = load_scenario(_child(tmp_path, "[run]\nduration_s = 10.0\nadapt_request_cycle = 2\n"))
    assert (sc.run.cycles, sc.run.duration_s) == (None, 10.0)
    assert (sc.run.adapt_request_s, sc.run.adapt_request_cycle) == (None, 2)


def test_merge_changes_neither_argument():
    base = {"run": {"cycles": 4}, "obstacles": [{"name": "a", "mass_kg": 1.0}]}
    over = {"run": {"duration_s": 3.0}, "obstacles": [{"name": "a", "mass_kg": 2.0}]}
    before = (repr(base), repr(over))
    out = merge(base, over)
    assert out == {"run": {"duration_s": 3.0}, "obstacles": [{"name": "a", "mass_kg": 2.0}]}
    assert (repr(base), repr(over)) == before


def test_error_in_the_extended_file_names_that_file(tmp_path):
    p = _child(tmp_path, "[run]\ncycles = 2\n")
    base = tmp_path / "tb_nr.toml"
    base.write_text(base.read_text().replace("[reaction]", "[reaction]\nmood = 3"))
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    assert str(err.value).startswith(f"{base}: [reaction] mood: unknown key")


def test_error_in_an_overriding_key_names_the_overriding_file(tmp_path):
    p = _child(tmp_path, '[[obstacles]]\nname = "cardboard_box"\nmass_kg = -1.0\n')
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    assert str(err.value).startswith(f"{p}: [[obstacles]] 'cardboard_box' mass_kg: must be > 0")


def test_invalid_toml_in_the_extended_file_names_it(tmp_path):
    p = _child(tmp_path, "")
    (tmp_path / "tb_nr.toml").write_text("[run\n")
    with pytest.raises(ScenarioError, match=rf"^{tmp_path / 'tb_nr.toml'}: not valid TOML"):
        load_scenario(p)


def test_a_cycle_of_extends_is_an_error(tmp_path):
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    with pytest.raises(ScenarioError, match=r"extends: a cycle of extends .*a\.toml"):
        load_scenario(tmp_path / "a.toml")
    (tmp_path / "self.toml").write_text('extends = "self.toml"\n')
    with pytest.raises(ScenarioError, match="a cycle of extends"):
        load_scenario(tmp_path / "self.toml")


def test_missing_or_malformed_extends_is_named(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('extends = "nowhere.toml"\n')
    with pytest.raises(FileNotFoundError, match=r"s\.toml: extends: .*nowhere\.toml"):
        load_scenario(p)
    p.write_text("extends = 3\n")
    with pytest.raises(ScenarioError, match=r"s\.toml: extends: must be a file name"):
        load_scenario(p)


def test_raw_dict_can_be_changed_before_typing(tmp_path):
    raw = load_raw(_child(tmp_path, "[run]\ncycles = 6\n"))
    raw.data["obstacles"][0]["position_m"][1] = 0.25
    sc = scenario_from_raw(raw)
    assert sc.obstacles[0].position_m == [0.92, 0.25, 0.5]
    raw.data["run"]["cycles"] = "two"
    with pytest.raises(ScenarioError, match=r"child\.toml: \[run\] cycles: must be a number"):
        scenario_from_raw(raw)


@pytest.mark.parametrize("path", sorted(SCEN.glob("*.toml")) + PAPER_SCENARIOS,
                         ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_every_shipped_scenario_loads(path):
    sc = load_scenario(path)
    assert sc.moves and sc.arm_path.is_file()


def test_every_scenario_the_paper_plan_names_loads():
    plan = load_plan(PAPER)
    named = [t["file"] for t in plan["table1"] + plan["table3"]]
    named += [plan[k]["file"] for k in ("soak", "payload_left", "electrode")]
    extra = [t["file"] for t in plan["extra"]]          # run as extra collision tests
    assert sorted(named + extra) == sorted(p.name for p in PAPER_SCENARIOS)
    for f in named + extra:
        assert load_scenario(PAPER / f).name


@pytest.mark.parametrize("path", PAPER_SCENARIOS, ids=lambda p: p.stem)
def test_paper_scenario_differs_from_what_it_extends_only_where_it_says(path):
    text = tomllib.loads(path.read_text())
    if "extends" not in text:
        pytest.skip("a full scenario of its own")
    sc, base = load_scenario(path), load_scenario(path.parent / text["extends"])
    changed = {k for k in _fields(sc) if _fields(sc)[k] != _fields(base)[k]}
    sections = set(text) - {"extends"}
    # A changed section is one the file names (given, the set of keys set, follows them).
    assert changed - {"given", "name", "description"} <= sections
    assert changed, "an override that changes nothing"


OLD_PLAN = "af00ec9"   # the last commit with full copies in scenarios/paper/


def _git_show(rev_path: str) -> str | None:
    try:
        out = subprocess.run(["git", "show", rev_path], cwd=ROOT, capture_output=True,
                             text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


@pytest.mark.parametrize("path", PAPER_SCENARIOS, ids=lambda p: p.stem)
def test_paper_scenario_equals_its_former_full_copy(path, tmp_path):
    old = _git_show(f"{OLD_PLAN}:scenarios/paper/{path.name}")
    if old is None:
        pytest.skip(f"no git history with {OLD_PLAN} here")
    (tmp_path / path.name).write_text(old)
    former = _fields(load_scenario(tmp_path / path.name))
    # Deliberate changes since: issue 11 gave the 15 kg carton a material of its own
    # (a crushable shell, drake_plant/plant/data/materials.toml).
    for ob in former["obstacles"]:
        if ob["name"] == "cardboard_box" and ob["material"] == "paper_cardboard":
            ob["material"] = "corrugated_box"
    assert _fields(load_scenario(path)) == former
