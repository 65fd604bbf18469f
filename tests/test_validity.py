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
