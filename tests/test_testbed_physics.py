"""The testbed's physics: model errors make the residue, contact makes collisions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from drake_plant.plant.control_design import design_joint
from drake_plant.plant.drives import DriveSettings
from drake_plant.plant.materials import geometry_friction, load_materials
from drake_plant.plant.trajectory import smooth_profile
from drake_plant.scenario import load_scenario
from drake_plant.testbed import build_testbed, run_testbed

SCEN = Path(__file__).resolve().parent.parent / "scenarios"


def _scenario(name="tb_nr.toml", obstacles=False, cycles=1.0, **sections):
    sc = load_scenario(SCEN / name)
    if not obstacles:
        sc.obstacles = []
    sc.run.cycles = cycles
    for section, values in sections.items():
        getattr(sc, section).update(values)
    return sc


PERFECT_MODEL = dict(mass_frac=0.0, inertia_frac=0.0, coulomb_frac=0.0, viscous_frac=0.0,
                     rotor_inertia_frac=0.0, torque_constant_frac=0.0,
                     payload_declared_kg=12.0)
QUIET_DRIVES = dict(noise_rms_a=0.0, quantization_a=0.0, warmup_factor_start=1.0)


@pytest.fixture(scope="module")
def nominal_run():
    tb = build_testbed(_scenario())
    return tb, run_testbed(tb)


def test_smooth_profile_respects_speed_and_acceleration():
    dt = 1e-3
    s = smooth_profile(0.5, 0.4, 2.0, dt)
    v = np.gradient(s, dt)
    a = np.gradient(v, dt)
    assert s[-1] == pytest.approx(0.5)
    assert np.max(v) <= 0.4 * 1.001
    assert np.max(np.abs(a)) <= 2.0 * 1.01
    assert np.all(np.diff(s) >= -1e-12)


def test_short_move_peaks_below_the_speed_limit():
    s = smooth_profile(0.01, 1.0, 2.0, 1e-3)
    assert np.max(np.gradient(s, 1e-3)) == pytest.approx(math.sqrt(0.01 * 2.0 / 2), rel=0.02)


def test_pid_design_gives_the_stated_margins():
    d = design_joint(inertia=94.5, viscous=30.0, torque_constant=60.0, current_bw_hz=300.0,
                     dt=1e-3, bandwidth_hz=8.0, damping=0.9, integral_ratio=0.2)
    assert 50.0 < d.phase_margin_deg < 75.0
    assert 10.0 < d.crossover_hz < 20.0
    assert d.bandwidth_hz > 8.0
    # A slower current loop costs phase margin.
    slow = design_joint(94.5, 30.0, 60.0, 30.0, 1e-3)
    assert slow.phase_margin_deg < d.phase_margin_deg - 10


def test_warmup_factor_starts_high_and_decays_to_one():
    s = DriveSettings(300.0, np.zeros(1), np.zeros(1), 0.05, 1.3, 60.0, 0.0, 1)
    assert s.warmup_factor(0.0) == pytest.approx(1.3)
    assert s.warmup_factor(600.0) == pytest.approx(1.0, abs=1e-4)
    drift = DriveSettings(300.0, np.zeros(1), np.zeros(1), 0.05, 1.0, 60.0, 0.1, 1)
    assert drift.warmup_factor(3600.0) == pytest.approx(1.1)


def test_material_table_has_the_five_materials_with_sources():
    table = load_materials()
    for name in ("paper_cardboard", "polystyrene", "foam_rubber", "wood", "steel"):
        m = table[name]
        assert m.hydroelastic_modulus_pa > 0 and m.hunt_crossley_dissipation_s_m >= 0
        assert len(m.source) > 40
    moduli = [table[k].hydroelastic_modulus_pa
              for k in ("steel", "wood", "polystyrene", "foam_rubber")]
    assert moduli == sorted(moduli, reverse=True)


def test_geometry_friction_combines_to_the_table_value():
    mu_arm, mu_pair = 0.57, 0.35
    mu_g = geometry_friction(mu_pair, mu_arm)
    assert 2 * mu_g * mu_arm / (mu_g + mu_arm) == pytest.approx(mu_pair)


def test_reference_repeats_exactly_every_cycle(nominal_run):
    tb, res = nominal_run
    N = tb.reference.n_samples
    ref = res.signals["reference_position"]
    assert ref.shape[0] > N
    k = np.arange(1, ref.shape[0] - N)
    np.testing.assert_array_equal(ref[k], tb.reference.q[(k - 1) % N])


def test_arm_tracks_the_reference_closely(nominal_run):
    _tb, res = nominal_run
    err = res.signals["reference_position"][1:] - res.signals["position"][1:]
    assert np.max(np.abs(err)) < math.radians(0.5)


def test_measured_current_is_quantised_and_noisy(nominal_run):
    tb, res = nominal_run
    meas = res.signals["measured_current"][10:]
    q = 0.005
    np.testing.assert_allclose(meas / q, np.round(meas / q), atol=1e-6)
    noise = meas - res.signals["motor_current"][10:]
    assert np.std(noise[:, 1]) == pytest.approx(0.02, rel=0.2)


def test_residue_comes_from_the_model_errors(nominal_run):
    _tb, res = nominal_run
    wrong = np.abs(res.signals["measured_current"] - res.signals["model_current"])
    tb = build_testbed(_scenario(model_error=PERFECT_MODEL, drives=QUIET_DRIVES))
    perfect = run_testbed(tb)
    exact = np.abs(perfect.signals["measured_current"] - perfect.signals["model_current"])
    # With the true model, the residue is only the PID's small tracking effort.
    assert np.max(exact[200:]) < 0.1
    assert np.max(wrong[200:, 1:3]) > 3 * np.max(exact[200:, 1:3])


def test_internal_model_payload_error_shows_in_gravity_current():
    sc = _scenario(model_error=dict(payload_declared_kg=0.0))
    tb = build_testbed(sc)
    true_sc = _scenario(model_error=dict(payload_declared_kg=12.0))
    tb_true = build_testbed(true_sc)
    # Axis 2 carries the payload's weight at about 1 m: 12 kg x 9.81 x ~1 m / 60 Nm/A ~ 2 A.
    diff = np.abs(tb_true.i_dm_table[0, 1] - tb.i_dm_table[0, 1])
    assert 1.0 < diff < 4.0


def test_contact_loads_the_joints_through_the_physics():
    sc = _scenario(obstacles=True, cycles=1.0, reaction=dict(mode="none"))
    sc.obstacles[0].place_cycle = 1
    tb = build_testbed(sc)
    res = run_testbed(tb)
    force = res.signals["contact_force"][:, 0]
    assert np.max(force) > 100.0
    assert res.events and res.events[0].obstacle == "cardboard_box"
    residue = res.signals["measured_current"] - res.signals["model_current"]
    before = np.max(np.abs(residue[force < 1.0][200:, 1:3]))
    during = np.max(np.abs(residue[force > 50.0][:, 1:3]))
    assert during > 2 * before
    # Hydroelastic contact: the arm is rigid-hydroelastic, the box compliant.
    inspector = tb.scene_graph.model_inspector()
    gid = tb.plant.GetCollisionGeometriesForBody(tb.placed[0].body)[0]
    props = inspector.GetProximityProperties(gid)
    from drake_plant.plant.materials import get_material

    modulus = get_material(sc.obstacles[0].material).hydroelastic_modulus_pa
    assert props.GetProperty("hydroelastic", "hydroelastic_modulus") == pytest.approx(modulus)


def test_free_box_is_pushed_along_its_table():
    sc = _scenario("lr_nr.toml", obstacles=True, cycles=1.0, reaction=dict(mode="none"))
    sc.obstacles[0].place_cycle = 1
    tb = build_testbed(sc)
    res = run_testbed(tb)
    assert np.max(res.signals["contact_force"]) > 50.0
    # The box ends displaced in +y, the direction of the move.
    final = res.extra["final_obstacle_position_m"]["cardboard_box"]
    assert final[1] > tb.placed[0].X_place.translation()[1] + 0.02


SDF_ARM = """<?xml version="1.0"?>
<sdf version="1.9" xmlns:drake="http://drake.mit.edu">
  <model name="two_link">
    <link name="base">
      <inertial><mass>20</mass><inertia><ixx>1</ixx><iyy>1</iyy><izz>1</izz></inertia></inertial>
    </link>
    <link name="upper">
      <pose>0 0 0.5 0 0 0</pose>
      <inertial><pose>0.25 0 0 0 0 0</pose><mass>8</mass>
        <inertia><ixx>0.02</ixx><iyy>0.2</iyy><izz>0.2</izz></inertia></inertial>
      <collision name="c"><pose>0.25 0 0 0 0 0</pose><geometry><box><size>0.5 0.1 0.1</size>
        </box></geometry></collision>
    </link>
    <link name="lower">
      <pose>0.5 0 0.5 0 0 0</pose>
      <inertial><pose>0.2 0 0 0 0 0</pose><mass>4</mass>
        <inertia><ixx>0.01</ixx><iyy>0.06</iyy><izz>0.06</izz></inertia></inertial>
      <collision name="c"><pose>0.2 0 0 0 0 0</pose><geometry><box><size>0.4 0.08 0.08</size>
        </box></geometry></collision>
    </link>
    <joint name="shoulder" type="revolute">
      <parent>base</parent><child>upper</child>
      <axis><xyz>0 1 0</xyz><limit><lower>-2</lower><upper>2</upper><effort>300</effort>
        <velocity>2.5</velocity></limit></axis>
      <drake:gear_ratio>100</drake:gear_ratio><drake:rotor_inertia>5e-5</drake:rotor_inertia>
    </joint>
    <joint name="elbow" type="revolute">
      <parent>upper</parent><child>lower</child>
      <axis><xyz>0 1 0</xyz><limit><lower>-2.5</lower><upper>2.5</upper><effort>150</effort>
        <velocity>3.0</velocity></limit></axis>
      <drake:gear_ratio>80</drake:gear_ratio><drake:rotor_inertia>3e-5</drake:rotor_inertia>
    </joint>
  </model>
</sdf>
"""


def test_an_sdformat_arm_of_two_joints_runs_with_drives_from_the_scenario(tmp_path):
    (tmp_path / "two_link.sdf").write_text(SDF_ARM)
    (tmp_path / "s.toml").write_text("""
[arm]
file = "two_link.sdf"
tcp_link = "lower"
tcp_offset_m = [0.4, 0.0, 0.0]
cartesian_task = "position"
[drives]
torque_constant_nm_a = [15.0, 8.0]
current_limit_a = [20.0, 15.0]
coulomb_nm = [5.0, 3.0]
viscous_nm_s = [4.0, 2.0]
max_accel_deg_s2 = [200.0, 300.0]
[program]
home_deg = [0, 30]
[[program.moves]]
kind = "joint"
to_deg = [40, -30]
speed = 0.5
accel = 0.5
dwell_s = 0.2
[run]
cycles = 1
""")
    sc = load_scenario(tmp_path / "s.toml")
    tb = build_testbed(sc)
    assert tb.n_joints == 2 and tb.joint_names == ["shoulder", "elbow"]
    res = run_testbed(tb)
    err = res.signals["reference_position"][1:] - res.signals["position"][1:]
    assert np.max(np.abs(err)) < math.radians(0.5)
    # Gravity on the shoulder: about (8 x 0.25 + 4 x 0.7) 9.81 / 15 ~ 3 A at 0 deg.
    assert 1.0 < np.max(np.abs(res.signals["model_current"][:, 0])) < 6.0


def test_current_saturation_with_anti_windup_bounds_the_integrator():
    integral = {}
    for aw in (True, False):
        # Axis 2 limited to 6 A: it cannot hold the arm at the bottom of the move.
        sc = _scenario(drives=dict(current_limit_a=[25.0, 6.0, 25.0, 15.0, 15.0, 15.0]),
                       controller=dict(anti_windup=aw))
        tb = build_testbed(sc, check_drives=False)     # saturation is what is studied
        res = run_testbed(tb)
        cmd = res.signals["command_current"]
        assert np.max(np.abs(cmd[:, 1])) == pytest.approx(6.0)
        assert np.max(np.abs(res.signals["motor_current"][:, 1])) <= 6.0 + 1e-9
        integral[aw] = abs(res.extra["drives_final_state"]["integral_rad_s"][1])
    assert integral[False] > 5 * integral[True]
