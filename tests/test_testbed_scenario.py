"""Scenario files: strict validation with messages that name the key or file."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from drake_plant.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _base() -> str:
    return (SCEN / "tb_nr.toml").read_text()


def test_unknown_key_is_named(tmp_path):
    p = _write(tmp_path, _base().replace("[reaction]", "[reaction]\nmood = 3"))
    with pytest.raises(ValueError, match=r"\[reaction\] mood: unknown key"):
        load_scenario(p)


def test_unknown_section_is_named(tmp_path):
    p = _write(tmp_path, _base() + "\n[gripper]\nforce = 2\n")
    with pytest.raises(ValueError, match=r"\[gripper\]: unknown section"):
        load_scenario(p)


def test_unknown_move_key_is_named(tmp_path):
    p = _write(tmp_path, _base().replace("speed_m_s = 0.4", "speed_mm_s = 400", 1))
    with pytest.raises(ValueError, match=r"#2 speed_mm_s: unknown key"):
        load_scenario(p)


def test_wrong_type_is_named(tmp_path):
    p = _write(tmp_path, _base().replace("cycles = 4", 'cycles = "four"'))
    with pytest.raises(ValueError, match=r"\[run\] cycles: must be a number"):
        load_scenario(p)


def test_speed_in_wrong_unit_is_rejected(tmp_path):
    p = _write(tmp_path, _base().replace("speed_m_s = 0.4", "speed_m_s = 400", 1))
    with pytest.raises(ValueError, match=r"speed_m_s: 400.0 is implausibly large"):
        load_scenario(p)


def test_fraction_given_as_percent_is_rejected(tmp_path):
    p = _write(tmp_path, _base() + "\n[model_error]\ncoulomb_frac = 10\n")
    with pytest.raises(ValueError, match=r"\[model_error\] coulomb_frac: fractions"):
        load_scenario(p)


def test_unknown_material_is_named(tmp_path):
    from drake_plant.testbed import build_testbed

    p = _write(tmp_path, _base().replace('material = "corrugated_box"', 'material = "cheese"'))
    with pytest.raises(ValueError, match=r"'cardboard_box' material: unknown material 'cheese'"):
        build_testbed(load_scenario(p))


def test_missing_arm_file_is_named(tmp_path):
    p = _write(tmp_path, _base().replace('file = "ns12_like.urdf"', 'file = "nope.urdf"'))
    with pytest.raises(FileNotFoundError, match=r"nope.urdf"):
        load_scenario(p)


def test_sensor_parameter_error_is_named(tmp_path):
    from drake_plant.testbed import sensor_params

    p = _write(tmp_path, _base().replace("learning_cycles = 3", "learning_cycles = 3\nalfa = 2"))
    with pytest.raises(ValueError, match=r"\[sensor\] alfa: unknown sensor parameter"):
        sensor_params(load_scenario(p), 6, 0.001, 4.0)


def test_obstacle_intersecting_the_arm_when_placed_is_rejected(tmp_path):
    from drake_plant.testbed import build_testbed

    # Put the box where the tool is at the start of the cycle (TCP 0.9, 0, 1.1 m).
    text = _base().replace("position_m = [0.92, 0.0, 0.5]", "position_m = [0.92, 0.0, 1.1]")
    text = text.replace('support = { size_m = [0.6, 0.6, 0.3], material = "wood" }\n', "")
    p = _write(tmp_path, text)
    with pytest.raises(ValueError, match=r"'cardboard_box': intersects the arm"):
        build_testbed(load_scenario(p))


def test_unreachable_linear_move_is_named(tmp_path):
    from drake_plant.testbed import cycle_reference, load_arm

    p = _write(tmp_path, _base().replace("by_m = [0.0, 0.0, -0.5]", "by_m = [3.0, 0.0, 0.0]"))
    sc = load_scenario(p)
    with pytest.raises(ValueError, match=r"#2: the arm cannot reach"):
        cycle_reference(sc, load_arm(sc), 0.001)


def test_joint_target_outside_limits_is_named(tmp_path):
    from drake_plant.testbed import cycle_reference, load_arm

    p = _write(tmp_path, _base().replace("home_deg = [0, -9, 18.9, 0, 80.1, 0]",
                                         "home_deg = [0, -9, 18.9, 0, 170, 0]"))
    sc = load_scenario(p)
    with pytest.raises(ValueError, match=r"home_deg: joint 5 at 170.0 deg is outside"):
        cycle_reference(sc, load_arm(sc), 0.001)


def test_arm_file_without_drive_data_needs_it_in_the_scenario(tmp_path):
    from drake_plant.testbed import load_arm

    text = (SCEN / "test_arm.toml").read_text().replace(
        "coulomb_nm = [15.0, 15.0, 8.0, 1.5]\n", "")
    sc = load_scenario(_write(tmp_path, text))
    with pytest.raises(ValueError, match=r"\[drives\] coulomb_nm: the arm file"):
        load_arm(sc)


def test_cli_bad_scenario_exits_nonzero_with_one_line_and_no_traceback(tmp_path):
    p = _write(tmp_path, _base().replace("[run]", "[run]\nspeed = 1"))
    proc = subprocess.run([sys.executable, "-m", "vcs_cli", "simulate", str(p),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "[run] speed: unknown key" in proc.stderr
    assert not (tmp_path / "out" / "result.json").exists()


def test_cli_missing_scenario_file_names_it(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "vcs_cli", "simulate",
                           str(tmp_path / "absent.toml")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "absent.toml" in proc.stderr and "Traceback" not in proc.stderr


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)


def test_a_sensor_dt_in_the_scenario_is_refused_naming_the_run_time_step(tmp_path):
    # the testbed samples the sensor on its own step: a [sensor] dt, whether or not a
    # whole multiple of [run] time_step_s, would be overridden without a word
    base = _base()
    text = (base.replace("[sensor]", "[sensor]\ndt = 0.0015") if "[sensor]" in base
            else base + "\n[sensor]\ndt = 0.0015\n")
    p = _write(tmp_path, text)
    with pytest.raises(ValueError, match=r"\[sensor\] dt: set by the testbed.*time_step_s"):
        load_scenario(p)
