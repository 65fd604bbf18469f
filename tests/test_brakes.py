"""Holding brakes after a stop (``[reaction] brakes``, stop category 1): the arm's joints
locked and its drives off ``brake_delay_s`` after the reference stood still, at the same
step whatever the loop's chunks; the ground truth keeps the force of a contact that
Drake stops reporting once nothing in it can move; ``brakes = false`` keeps the servo
holding."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drake_plant.simulate import simulate_scenario

SCEN = Path(__file__).resolve().parent.parent / "scenarios"


def _run(path, **overrides):
    result, run, tb = simulate_scenario(path, sensor="c", plots=False, write_trace=False,
                                        overrides=overrides or None)
    return result, run, tb


@pytest.fixture(scope="module")
def default_run():
    return _run(SCEN / "default.toml")


def test_brakes_engage_after_the_stop_and_delay(default_run):
    result, run, tb = default_run
    brakes = result["testbed"]["brakes"]
    first = result["testbed"]["first_collision_any_time"]
    r = tb.scenario.reaction
    assert brakes is not None
    # the reaction starts at the update that sees collision_any (within a step of the
    # first logged flag)
    assert brakes["time_s"] == pytest.approx(first + r.stop_time_s + r.brake_delay_s,
                                             abs=1.5 * tb.dt)
    assert brakes["max_joint_speed_rad_s"] < 0.05         # the arm had come to rest


def test_braked_arm_is_locked_and_its_drives_are_off(default_run):
    result, run, tb = default_run
    sig = run.signals
    t = sig["time"]
    after = t >= result["testbed"]["brakes"]["time_s"] + tb.dt
    assert after.sum() > 1000
    assert np.all(sig["velocity"][after] == 0.0)
    assert np.all(sig["position"][after] == sig["position"][after][0])
    assert np.all(sig["model_current"][after] == 0.0)
    assert np.all(sig["command_current"][after] == 0.0)
    settled = t >= result["testbed"]["brakes"]["time_s"] + 0.01
    noise = np.max(tb.drives_system.settings.noise_rms_a)
    assert np.max(np.abs(sig["measured_current"][settled])) < 6 * noise + 0.02
    before = (t > result["testbed"]["brakes"]["time_s"] - 0.05) & ~after
    assert np.max(np.abs(sig["model_current"][before])) > 1.0     # it held the arm until then


def test_an_obstacle_asleep_against_the_braked_arm_keeps_its_force(default_run):
    result, run, tb = default_run
    t_brake = result["testbed"]["brakes"]["time_s"]
    sleeps = [e for e in result["testbed"]["obstacle_sleep_wake"]
              if e["change"] == "sleep" and e["time"] >= t_brake]
    assert sleeps, "the pressed carton never slept"
    t = run.signals["time"]
    force = run.signals["contact_force"][:, 0]
    asleep = t >= sleeps[0]["time"] + tb.dt
    assert force[asleep][0] > tb.scenario.run.contact_threshold_n
    assert np.all(force[asleep] == force[asleep][0])
    # still one contact, to the end of the run (not a contact that ended at the sleep)
    assert len(run.events) == 1
    assert run.events[0].end_time == pytest.approx(t[-1])


def test_brakes_off_keeps_the_servo_holding():
    result, run, tb = _run(SCEN / "default.toml", reaction={"brakes": False})
    assert result["testbed"]["brakes"] is None
    sig = run.signals
    last = sig["time"] > sig["time"][-1] - 1.0
    assert np.all(np.abs(sig["model_current"][last]).max(axis=0)[1:3] > 1.0)  # gravity held
    assert np.any(sig["velocity"][last] != 0.0)


@pytest.mark.slow
def test_brakes_engage_at_the_same_step_whatever_the_loop_chunks():
    from drake_plant.scenario import load_scenario
    from drake_plant.testbed import (
        build_testbed,
        cycle_reference,
        load_arm,
        run_testbed,
        sensor_params,
    )
    from vcs_fmu.drake import make_sensor_system

    sc = load_scenario(SCEN / "default.toml")
    sc.run.sleep_resting_obstacles = False      # the loop then steps in chunks only
    arm = load_arm(sc)
    ref = cycle_reference(sc, arm, sc.run.time_step_s)
    params = sensor_params(sc, arm.plant.num_velocities(), sc.run.time_step_s, ref.period_s)
    runs = []
    for chunk in (0.25, 0.037):
        tb = build_testbed(sc, make_sensor_system("c", params), arm=arm, reference=ref)
        runs.append(run_testbed(tb, chunk_s=chunk))
    a, b = runs
    assert a.extra["brakes"] is not None
    assert a.extra["brakes"] == b.extra["brakes"]
    for key in ("position", "measured_current", "model_current", "contact_force"):
        np.testing.assert_array_equal(a.signals[key], b.signals[key])


@pytest.mark.slow
def test_a_fixed_obstacle_pressed_by_the_braked_arm_keeps_its_force():
    # the steel column of post_steel.toml, with a stop instead of its retract
    result, run, tb = _run(SCEN / "post_steel.toml", reaction={"mode": "stop"})
    t_brake = result["testbed"]["brakes"]["time_s"]
    t = run.signals["time"]
    force = run.signals["contact_force"][:, 0]
    k = int(np.searchsorted(t, t_brake))
    assert force[k - 1] > 1.0, "the arm did not stop against the column"
    assert np.all(force[k:] == force[k])
    assert force[k] == pytest.approx(force[k - 1], rel=0.2)
