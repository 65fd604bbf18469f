"""Every run checks itself (drake_plant.validity): each failure mode of a run that would
look normal and be wrong is named, on logs made to have it, and a sound run is valid."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from drake_plant.validity import (
    SATURATION_LIMIT_S,
    TRACKING_LIMIT_RAD,
    check_testbed_run,
    learning_check,
    validity_record,
)

DT = 0.001
N = 2
T = 2000                      # 2 s
NAMES = ["j1", "j2"]


class _Plant:
    def __init__(self, limits):
        self.limits = limits

    def GetJointActuatorIndices(self, instance):          # noqa: N802 (Drake's name)
        return list(range(len(self.limits)))

    def get_joint_actuator(self, a):
        return SimpleNamespace(effort_limit=lambda: self.limits[a])


def _testbed(effort=(1000.0, 1000.0), i_max=(10.0, 10.0)):
    drives = SimpleNamespace(torque_constant_nm_a=np.array([10.0, 5.0]),
                             current_limit_a=np.array(i_max, float),
                             coulomb_nm=np.zeros(N), viscous_nm_s=np.zeros(N),
                             gear_stiffness_nm_rad=np.zeros(N))
    settings = SimpleNamespace(warmup_factor=lambda t: 1.0, friction_smoothing_rad_s=0.05)
    return SimpleNamespace(
        dt=DT, joint_names=NAMES, n_joints=N, duration_s=T * DT, arm_instance=0,
        drives_system=SimpleNamespace(drives=drives, settings=settings),
        scenario=SimpleNamespace(run=SimpleNamespace(contact_threshold_n=1.0)),
        plant=_Plant(list(effort)), reference=SimpleNamespace(period_s=0.5))


def _signals():
    time = np.arange(T) * DT
    q = np.stack([np.sin(time), np.cos(time)], axis=1)
    return time, {"position": q.copy(), "reference_position": q.copy(),
                  "velocity": np.zeros((T, N)), "command_current": np.full((T, N), 2.0),
                  "motor_current": np.full((T, N), 2.0), "path_rate": np.ones(T),
                  "contact_force": np.zeros((T, 1))}


def _by_name(checks):
    return {c["name"]: c for c in checks}


def test_a_sound_run_is_valid_and_says_what_it_checked():
    time, sig = _signals()
    checks = check_testbed_run(_testbed(), time, sig, [], {"box": None})
    record = validity_record(checks)
    assert record["valid"], record
    assert record["verdict"].startswith("valid")
    assert {c["name"] for c in checks} == {"tracking", "effort", "current_limit", "cycles",
                                          "obstacles"}


def test_an_arm_that_does_not_follow_its_program_is_invalid_naming_joint_and_time():
    time, sig = _signals()
    sig["position"][1200:, 1] -= 2 * TRACKING_LIMIT_RAD          # j2 sags from 1.2 s
    c = _by_name(check_testbed_run(_testbed(), time, sig, [], {}))["tracking"]
    assert c["status"] == "failed" and c["joint"] == "j2"
    assert c["time_s"] >= 1.2 and "j2" in c["text"] and "deg off its reference" in c["text"]


def test_tracking_during_a_contact_is_not_held_against_the_run():
    time, sig = _signals()
    sig["position"][1200:1300, 0] += 0.2
    sig["contact_force"][1150:1350, 0] = 50.0
    c = _by_name(check_testbed_run(_testbed(), time, sig, [], {}))["tracking"]
    assert c["status"] == "ok"


def test_a_torque_clamped_by_an_effort_limit_is_invalid_naming_joint_and_duration():
    time, sig = _signals()
    sig["motor_current"][500:800, 0] = 9.0                       # 90 N m against 50 N m
    record = validity_record(check_testbed_run(_testbed(effort=(50.0, 1000.0)), time, sig, [],
                                            {}))
    c = _by_name(record["checks"])["effort"]
    assert not record["valid"] and c["status"] == "failed"
    assert c["joints"][0]["joint"] == "j1"
    assert c["joints"][0]["duration_s"] == pytest.approx(0.3)
    assert record["verdict"].startswith("INVALID: torque clamped by the effort limit")


def test_a_drive_at_its_current_limit_in_normal_running_is_invalid():
    time, sig = _signals()
    sig["command_current"][300:330, 1] = -10.0                   # 30 ms at -I_max
    c = _by_name(check_testbed_run(_testbed(), time, sig, [], {}))["current_limit"]
    assert c["status"] == "failed" and "j2" in c["text"]
    assert c["joints"][0]["duration_s"] == pytest.approx(0.030)
    # a few samples at an acceleration peak, or a limit reached in contact, are not
    time, sig = _signals()
    k = int(SATURATION_LIMIT_S / DT) - 1
    sig["command_current"][300:300 + k, 1] = 10.0
    sig["command_current"][1500:1600, 0] = 10.0
    sig["contact_force"][1450:1700, 0] = 80.0
    assert _by_name(check_testbed_run(_testbed(), time, sig, [], {}))["current_limit"][
        "status"] == "ok"


def test_an_obstacle_the_program_passes_through_but_never_touched_is_invalid():
    time, sig = _signals()
    c = _by_name(check_testbed_run(_testbed(), time, sig, [], {"box": 1.2}))["obstacles"]
    assert c["status"] == "failed" and "box never touched" in c["text"]
    met = [{"onset_time": 1.21, "obstacle": "box"}]
    assert _by_name(check_testbed_run(_testbed(), time, sig, met, {"box": 1.2}))["obstacles"][
        "status"] == "ok"


def test_a_stop_before_the_planned_contact_is_said_and_names_the_false_alarm():
    time, sig = _signals()
    sig["path_rate"][590:] = np.linspace(1.0, 0.0, T - 590).clip(0.0)
    checks = _by_name(check_testbed_run(_testbed(), time, sig, [], {"box": 1.5},
                                     detections=[], false_alarms=[{"time": 0.589,
                                                                   "axes": [2]}]))
    assert checks["cycles"]["status"] == "note"
    assert "false alarm at 0.589 s" in checks["cycles"]["text"]
    assert checks["obstacles"]["status"] == "note"
    assert "before its planned contact at 1.500 s" in checks["obstacles"]["text"]
    assert validity_record(list(checks.values()))["valid"]     # a finding, not a failure


def test_a_sensitivity_far_above_the_currents_seen_is_invalid():
    rng = np.random.default_rng(1)
    measured = rng.normal(0.0, 0.3, (5000, 2))                  # a few tenths of an A
    ok = learning_check(True, 3.0, [0.05, 0.08], measured, [0.025, 0.025], NAMES)
    assert ok["status"] == "ok"
    wrong = learning_check(True, 3.0, [0.05, 60.0], measured, [0.025, 0.025], NAMES)
    assert wrong["status"] == "failed" and "cannot see on j2" in wrong["text"]
    assert "unit" in wrong["text"]
    # a joint that barely moves is judged against its sensor's noise, not against zero
    still = learning_check(True, 3.0, [0.05, 0.1], np.full((100, 2), 1e-4), [0.025, 0.025],
                           NAMES)
    assert still["status"] == "ok"
    assert learning_check(True, None, None, measured, [0.0, 0.0], NAMES)["status"] == "note"
    assert math.isfinite(max(ok["ratio"]))


def test_a_sensitivity_learned_on_a_model_current_of_another_unit_is_invalid():
    rng = np.random.default_rng(2)
    model = rng.normal(0.0, 0.5, (5000, 2))                     # A
    measured = 20.0 * model                                     # N m: k_t = 20 N m/A
    c = learning_check(True, 3.0, [0.4, 6.0], measured, [0.025, 0.025], NAMES,
                       model_current=model)
    assert c["status"] == "failed" and "cannot see on j2" in c["text"]


def test_a_sensitivity_learned_after_the_program_stopped_is_said_not_judged():
    measured = np.full((100, 2), 0.3)
    c = learning_check(True, 36.1, [0.05, 60.0], measured, [0.025, 0.025], NAMES,
                       program_stop_s=28.0)
    assert c["status"] == "note" and "after the program stopped at 28.000 s" in c["text"]


def test_measured_and_model_currents_of_another_scale_are_invalid():
    from drake_plant.validity import scale_check

    rng = np.random.default_rng(3)
    model = rng.normal(0.0, 1.0, (4000, 2))
    noise = [0.02, 0.02]
    right = model * np.array([1.1, 0.9]) + rng.normal(0.0, 0.02, model.shape)
    assert scale_check(right, model, noise, NAMES)["status"] == "ok"
    wrong = right * np.array([1.0, 12.0])                       # j2 in N m
    c = scale_check(wrong, model, noise, NAMES)
    assert c["status"] == "failed" and "another scale on j2" in c["text"]
    # a joint standing still (model current under the noise) is not judged
    still = np.column_stack([right[:, 0], rng.normal(0.0, 0.02, 4000)])
    quiet = np.column_stack([model[:, 0], np.zeros(4000)])
    assert scale_check(still, quiet, noise, NAMES)["status"] == "ok"


def test_vcs_simulate_strict_exits_non_zero_on_an_invalid_run_and_says_why(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    scenario = tmp_path / "slow.toml"          # a regulator too slow to follow the program
    scenario.write_text(f'extends = "{root / "scenarios" / "quick_box.toml"}"\n'
                        "[controller]\nbandwidth_hz = 0.5\n")
    run = subprocess.run([sys.executable, "-m", "vcs_cli", "simulate", str(scenario), "--out",
                          str(tmp_path / "out"), "--quiet", "--strict"],
                         capture_output=True, text=True, cwd=root)
    assert run.returncode == 3, run.stderr
    first = run.stdout.splitlines()[0]
    assert first.startswith("validity: INVALID: the arm did not follow the program")
    assert "the run is invalid (--strict)" in run.stderr
    validity = json.loads((tmp_path / "out" / "result.json").read_text())["validity"]
    assert validity["valid"] is False
    assert {c["name"]: c["status"] for c in validity["checks"]}["tracking"] == "failed"


def test_invalid_campaign_cases_are_counted_apart_never_in_the_statistics():
    from drake_plant.evaluation.campaign_report import detection_stats, false_alarm_stats

    def row(detected, valid, fa=0):
        return {"status": "ok", "n_collisions": 1, "detected": detected, "valid": valid,
                "false_alarms": fa, "simulated_s": 3600.0}

    rows = [row(True, True), row(True, True), row(False, False, fa=7)]
    assert detection_stats(rows)["n"] == 2 and detection_stats(rows)["p"] == 1.0
    assert false_alarm_stats(rows)["k"] == 0 and false_alarm_stats(rows)["hours"] == 2.0
