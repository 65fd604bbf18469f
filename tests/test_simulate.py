"""``vcs simulate``: the shipped scenarios detect their collisions, outputs are complete."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drake_plant.scenario import load_scenario
from drake_plant.sensors import default_sensor_kind
from drake_plant.simulate import simulate_scenario

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"


def _short(name: str, **run):
    """A scenario with its obstacle placed in cycle 1 and no adaptation (basic sensor)."""
    sc = load_scenario(SCEN / name)
    for ob in sc.obstacles:
        ob.place_cycle = 1
    sc.run.update(dict(cycles=1.0, adapt_request_s=None), **run)
    return sc


def test_vcs_simulate_runs_the_c_core_by_default():
    assert default_sensor_kind() == "c"


@pytest.mark.slow
def test_default_scenario_detects_its_collision_and_writes_every_output(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "vcs_cli", "simulate",
                           str(SCEN / "default.toml"), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "DETECTED" in proc.stdout
    result = json.loads((out / "result.json").read_text())
    for key in ("scenario", "sensor", "dt", "duration", "collisions", "false_alarms",
                "adaptation"):
        assert key in result
    # without --sensor: the C core when it can be compiled, else the reference
    assert result["sensor"] == default_sensor_kind() and result["dt"] == 0.001
    (col,) = result["collisions"]
    assert col["obstacle"] == "cardboard_box" and col["detected"]
    assert 0.0 <= col["detection_delay"] < 0.1
    assert col["axes_detected"] and all(1 <= a <= 6 for a in col["axes_detected"])
    assert 20.0 < col["peak_contact_force"] < 5000.0
    # The box is placed after three learning cycles, adaptation was requested at 0 s.
    period = result["testbed"]["cycle_period_s"]
    assert col["onset_time"] > 3 * period
    ad = result["adaptation"]
    # Set at the end of the three cycles, or later when Coll_Ident was still growing
    assert ad["requested"] and ad["set_time"] >= 3 * period - 0.01
    assert len(ad["coll_bias"]) == 6
    assert "learning time" in ad["set_reason"] and ad["learning_end_time"] <= ad["set_time"]
    # every parameter the run used, at the top level (DESIGN.md)
    assert result["sensor_params"]["alpha"] == 1.1
    assert result["sensor_params"]["learning_cycles"] == 3
    assert result["false_alarms"] == []
    with open(out / "trace.csv") as f:
        header = next(csv.reader(f))
    for name in ("time", "measured_current_1", "model_current_6", "residue_3", "threshold_2",
                 "collision_1", "joint_state_4", "contact_force_cardboard_box"):
        assert name in header
    for i in range(1, 7):
        assert (out / f"joint{i}.png").stat().st_size > 10_000
    assert (out / "contact_force.png").stat().st_size > 10_000


@pytest.mark.slow
def test_other_arm_detects_with_default_sensor_parameters():
    sc = load_scenario(SCEN / "test_arm.toml")
    assert sc.sensor == {"learning_cycles": 3}   # nothing tuned for this robot
    result, res, tb = simulate_scenario(sc, out_dir=None, plots=False, write_trace=False)
    assert tb.n_joints == 4
    (col,) = result["collisions"]
    assert col["detected"] and col["detection_delay"] < 0.1
    assert result["false_alarms"] == []


@pytest.mark.slow
def test_reactions_limit_the_collision():
    peak, impulse, held = {}, {}, {}
    for mode in ("none", "stop", "retract"):
        sc = _short("tb_nr.toml")
        sc.reaction.mode = mode
        result, res, _tb = simulate_scenario(sc, out_dir=None, plots=False, write_trace=False)
        (col,) = result["collisions"]
        assert col["detected"]
        peak[mode] = col["peak_contact_force"]
        force = res.signals["contact_force"][:, 0]
        impulse[mode] = float(np.sum(force) * 1e-3)
        # force 0.1 s after the detection, once a stop (50 ms ramp) has acted
        held[mode] = force[np.searchsorted(res.signals["time"], col["detection_time"] + 0.1)]
        if mode == "stop":
            after = res.signals["time"] > col["detection_time"] + 0.2
            assert np.all(res.signals["path_rate"][after] == 0.0)
    # The box on its stiff table takes the impact peak within about 15 ms of the
    # onset, before a reaction can act, so reacting lowers the peak little (a few
    # per cent to 15 %); what it limits is the force that follows: a stop holds
    # a fraction of it, and retracting ends the contact.
    assert peak["stop"] < peak["none"] and peak["retract"] < peak["none"]
    assert held["stop"] < 0.5 * held["none"]
    assert held["retract"] < 0.1 * held["none"]
    assert impulse["retract"] < 0.2 * impulse["none"]


@pytest.mark.slow
def test_retract_runs_back_along_the_path():
    sc = _short("post_steel.toml")
    result, res, tb = simulate_scenario(sc, out_dir=None, plots=False, write_trace=False)
    (col,) = result["collisions"]
    assert col["detected"] and col["obstacle"] == "steel_column"
    assert np.min(res.signals["path_rate"]) == pytest.approx(-0.5)
    # The contact ends: the arm left the column.
    force = res.signals["contact_force"][:, 0]
    assert force[-1] < 1.0


@pytest.mark.slow
def test_html_replay_page_is_self_contained(tmp_path):
    sc = _short("lr_nr.toml", cycles=0.5)
    sc.obstacles = []
    simulate_scenario(sc, out_dir=tmp_path, html=True, plots=False, write_trace=False)
    from pydrake.geometry import Meshcat

    page = (tmp_path / "replay.html").read_text()
    assert "<html" in page[:2000].lower()
    assert 'src="http' not in page          # nothing fetched: opens without a server
    empty = Meshcat().StaticHtml()
    assert len(page) > len(empty) + 100_000  # the recorded scene and animation are embedded
