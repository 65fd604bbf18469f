"""Issue 11: motor-side encoders, elastic joints, arm files as vendors write them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drake_plant.scenario import load_scenario
from drake_plant.testbed import build_testbed, run_testbed

pytestmark = pytest.mark.filterwarnings("ignore")

# One vertical-axis joint (no gravity torque): link inertia 1 kg m^2 about z;
# rotor 1e-4 kg m^2 through 100:1, so the motor side is N^2 J_r = 1 kg m^2.
ONE_JOINT = """<?xml version="1.0"?>
<robot name="one" xmlns:drake="http://drake.mit.edu">
  <link name="base"><inertial><mass value="10"/>
    <inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="arm"><inertial><origin xyz="0 0 0"/><mass value="5"/>
    <inertia ixx="0.5" iyy="1.0" izz="1.0" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tool0"/>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.5"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="3" effort="500"/></joint>
  <joint name="tool_mount" type="fixed"><parent link="arm"/><child link="tool0"/>
    <origin xyz="0.5 0 0"/></joint>
  <transmission name="yaw_tr">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="yaw">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="yaw_motor"><mechanicalReduction>100</mechanicalReduction></actuator>
  </transmission>
</robot>
"""

K_NM_RAD = 1.0e4
C_NM_S_RAD = 7.0


def _one_joint_scenario(tmp_path, extra_drives: str = "") -> object:
    (tmp_path / "one.urdf").write_text(ONE_JOINT)
    (tmp_path / "s.toml").write_text(f"""
[arm]
file = "one.urdf"
tcp_link = "tool0"
cartesian_task = "position"
[drives]
torque_constant_nm_a = 10.0
current_limit_a = 20.0
coulomb_nm = 0.0
viscous_nm_s = 0.0
max_accel_deg_s2 = 200.0
rotor_inertia_kg_m2 = 1e-4
noise_rms_a = 0.0
quantization_a = 0.0
warmup_factor_start = 1.0
{extra_drives}
[model_error]
mass_frac = 0.0
inertia_frac = 0.0
rotor_inertia_frac = 0.0
torque_constant_frac = 0.0
[controller]
kp_a_rad = 0.0
ki_a_rad_s = 0.0
kd_a_s_rad = 0.0
[program]
home_deg = [0]
[[program.moves]]
kind = "dwell"
time_s = 1.0
[reaction]
mode = "none"
[run]
duration_s = 0.6
""")
    return load_scenario(tmp_path / "s.toml")


def test_mechanical_reduction_of_a_ros_transmission_is_the_gear_ratio(tmp_path):
    sc = _one_joint_scenario(tmp_path)
    tb = build_testbed(sc, None)
    act = tb.plant.get_joint_actuator(tb.plant.GetJointActuatorIndices(tb.arm_instance)[0])
    assert act.default_gear_ratio() == 100.0
    assert act.default_rotor_inertia() == pytest.approx(1e-4)


def _free_oscillation(tmp_path):
    """Relative angle, relative speed, time and the analytic w_n, zeta, J's."""
    from pydrake.systems.analysis import Simulator

    sc = _one_joint_scenario(tmp_path, f"gear_stiffness_nm_rad = {K_NM_RAD}\n"
                                       f"gear_damping_nm_s_rad = {C_NM_S_RAD}\n"
                                       "encoder_counts_per_rev = 0")
    tb = build_testbed(sc, None)
    # The reflected rotor inertia is on the motor side, not in the link's M(q).
    act = tb.plant.get_joint_actuator(tb.plant.GetJointActuatorIndices(tb.arm_instance)[0])
    assert act.default_rotor_inertia() == 0.0
    sim = Simulator(tb.diagram)
    ctx = sim.get_mutable_context()
    dsys = tb.drives_system
    pc = tb.plant.GetMyMutableContextFromRoot(ctx)
    delta = 0.01                                    # motor wound 10 mrad ahead of the link
    tb.plant.SetPositions(pc, tb.plant.GetModelInstanceByName("rotors"), [delta])
    sim.Initialize()
    sim.AdvanceTo(0.5)
    log = tb.loggers["drives_log"].FindLog(ctx)
    sig = dsys.split_log(log.data().T)
    q = tb.loggers["arm_state"].FindLog(ctx).data().T
    t = log.sample_times()
    rel = sig["motor_position"][:, 0] - q[: len(t), 0]
    rel_v = sig["motor_velocity"][:, 0] - q[: len(t), 1]
    return t, rel, rel_v, sig["motor_position"][:, 0], q[: len(t), 0]


def test_elastic_joints_on_tamsi_are_a_one_line_error(tmp_path):
    from drake_plant.scenario import ScenarioError

    sc = _one_joint_scenario(tmp_path, f"gear_stiffness_nm_rad = {K_NM_RAD}")
    sc.run.contact_approximation = "tamsi"
    with pytest.raises(ScenarioError, match=r"s\.toml: \[run\] contact_approximation") as err:
        build_testbed(sc, None)
    assert "\n" not in str(err.value)


def test_a_bad_mechanical_reduction_is_a_one_line_error(tmp_path):
    from drake_plant.scenario import ScenarioError

    sc = _one_joint_scenario(tmp_path)
    (tmp_path / "one.urdf").write_text(ONE_JOINT.replace(
        "<mechanicalReduction>100<", "<mechanicalReduction>hundred<"))
    with pytest.raises(ScenarioError, match="mechanicalReduction is not a number") as err:
        build_testbed(sc, None)
    assert "\n" not in str(err.value)


def _backward_euler(w_n: float, zeta: float, dt: float) -> tuple[float, float]:
    """Frequency (rad/s) and energy decay rate (1/s) of the oscillator
    x'' + 2 zeta w_n x' + w_n^2 x = 0 stepped as Drake's SAP steps it
    (v+ from the forces at x+ = x + dt v+): the analytic answer of the 1 ms step."""
    d = 1 + 2 * zeta * w_n * dt + (w_n * dt) ** 2
    a = np.array([[1 - (w_n * dt) ** 2 / d, dt / d], [-(w_n ** 2) * dt / d, 1 / d]])
    lam = np.linalg.eigvals(a)[0]
    return abs(np.angle(lam)) / dt, -2 * math.log(abs(lam)) / dt


def test_free_oscillation_of_one_elastic_joint_has_the_analytic_frequency_and_decay(tmp_path):
    t, rel, rel_v, theta, q = _free_oscillation(tmp_path)
    dt = float(t[1] - t[0])
    j_m, j_l = 1.0, 1.0
    j_eff = j_m * j_l / (j_m + j_l)
    w_n = math.sqrt(K_NM_RAD / j_eff)
    zeta = C_NM_S_RAD / (2 * math.sqrt(K_NM_RAD * j_eff))
    _, decay_step = _backward_euler(w_n, zeta, dt)
    # frequency from the zero crossings of the relative angle: the continuous answer
    # w_n sqrt(1 - zeta^2), to 2 % (measured: 142.5 rad/s against 141.2)
    s = np.sign(rel)
    period = 2 * np.mean(np.diff(t[1:][s[1:] != s[:-1]]))
    assert 2 * math.pi / period == pytest.approx(w_n * math.sqrt(1 - zeta ** 2), rel=0.02)
    # decay: the relative energy 1/2 k rel^2 + 1/2 J_eff rel'^2, averaged over a period,
    # falls as exp(-rate t): the damper's 2 zeta w_n plus the implicit step's own
    # damping (the stepped answer, to 5 %); never slower than the damper alone
    energy = 0.5 * K_NM_RAD * rel ** 2 + 0.5 * j_eff * rel_v ** 2
    per = int(round(period / dt))
    k1, k2 = int(round(0.1 / dt)), int(round(0.3 / dt))
    rate = math.log(energy[k1:k1 + per].mean() / energy[k2:k2 + per].mean()) / (t[k2] - t[k1])
    assert rate == pytest.approx(decay_step, rel=0.05)
    assert rate > 2 * zeta * w_n
    # the joint's centre of inertia (at rest) stays put: no spurious drag or push
    centre = (j_m * theta + j_l * q) / (j_m + j_l)
    assert abs(centre[-1] - j_m * 0.01 / (j_m + j_l)) < 1e-3 * 0.01


def test_the_controller_sees_encoder_positions_in_count_steps(tmp_path):
    sc = load_scenario("scenarios/default.toml")
    sc.run.cycles = 0.15
    sc.obstacles = []   # the box comes in cycle 4
    counts = 4096.0
    sc.drives.encoder_counts_per_rev = counts
    tb = build_testbed(sc, None)
    res = run_testbed(tb)
    sig = res.signals
    step = 2 * math.pi / (counts * tb.model.plant.get_joint_actuator(
        tb.model.plant.GetJointActuatorIndices(tb.arm_instance)[0]).default_gear_ratio())
    steps = np.diff(sig["encoder_position"][:, 0]) / step
    assert np.any(np.abs(steps) >= 1)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    # the plant's exact position lies between counts, within half a count of the reading
    err = sig["position"][:, 0] - sig["encoder_position"][:, 0]
    assert np.max(np.abs(err)) <= 0.5 * step + 1e-12
    assert np.max(np.abs(err)) > 0.1 * step
    # the regulator acts on the reading: its hold reference, like its error, is quantised
    ref = sig["reference_position"][:, 0]
    assert not np.allclose(ref, sig["position"][:, 0])


def test_a_vendor_style_arm_with_massless_frames_and_meshes_runs(tmp_path):
    obj = "\n".join(["v -0.05 -0.05 0", "v 0.05 -0.05 0", "v 0.05 0.05 0", "v -0.05 0.05 0",
                     "v 0 0 0.1", "f 1 3 2", "f 1 4 3", "f 1 2 5", "f 2 3 5", "f 3 4 5",
                     "f 4 1 5"]) + "\n"
    (tmp_path / "cap.obj").write_text(obj)
    urdf = ONE_JOINT.replace('<link name="tool0"/>', """<link name="tool0"/>
  <link name="flange"/>
  <link name="base_link_inertia"/>""").replace(
        '<inertia ixx="0.5" iyy="1.0" izz="1.0" ixy="0" ixz="0" iyz="0"/></inertial></link>',
        '<inertia ixx="0.5" iyy="1.0" izz="1.0" ixy="0" ixz="0" iyz="0"/></inertial>'
        '<visual><geometry><mesh filename="cap.obj"/></geometry></visual>'
        '<collision><geometry><mesh filename="cap.obj"/></geometry></collision></link>'
    ).replace('<joint name="tool_mount"', """<joint name="f_inertia" type="fixed">
    <parent link="base"/><child link="base_link_inertia"/></joint>
  <joint name="f_flange" type="fixed"><parent link="arm"/><child link="flange"/></joint>
  <joint name="tool_mount\"""")
    sc = _one_joint_scenario(tmp_path)
    (tmp_path / "one.urdf").write_text(urdf)
    sc.model_error.mass_frac = 0.05
    sc.model_error.inertia_frac = 0.1
    tb = build_testbed(sc, None)
    res = run_testbed(tb)
    assert np.all(np.isfinite(res.signals["measured_current"]))


def _impact(stiffness_scale: float) -> tuple[float, bool]:
    """Impact peak (largest force of the first 30 ms of contact, N) of the vertical
    stack test hit in its first cycle, and whether the basic sensor detected it."""
    from drake_plant.simulate import simulate_scenario

    sc = load_scenario("scenarios/elastic.toml")
    stack = load_scenario("scenarios/mat_paper_cardboard.toml")
    sc.program, sc.obstacles = stack.program, stack.obstacles
    sc.arm = stack.arm
    sc.obstacles[0].place_cycle = None
    sc.obstacles[0].place_time_s = 0.0
    sc.run.cycles = None
    sc.run.duration_s = 2.0
    sc.run.adapt_request_s = None
    sc.sensor = {}
    sc.reaction.mode = "none"
    sc.drives.gear_stiffness_nm_rad = [stiffness_scale * k for k in sc.drives.gear_stiffness_nm_rad]
    result, res, tb = simulate_scenario(sc, sensor="python", out_dir=None, plots=False,
                                        write_trace=False)
    t = res.signals["time"]
    f = res.signals["contact_force"][:, 0]
    onset = res.events[0].onset_time
    window = (t >= onset) & (t <= onset + 0.03)
    return float(f[window].max()), bool(result["collisions"][0]["detected"])


@pytest.mark.slow
def test_a_softer_gearbox_gives_a_lower_impact_peak_on_the_same_hit_both_detected():
    stiff_peak, stiff_detected = _impact(1.0)
    soft_peak, soft_detected = _impact(0.1)
    assert stiff_detected and soft_detected
    assert soft_peak < stiff_peak


@pytest.mark.slow
def test_the_vendor_style_arm_runs_the_default_program_detects_the_box_without_false_alarm():
    from drake_plant.simulate import simulate_scenario

    sc = load_scenario("scenarios/vendor_arm.toml")
    assert sc.sensor.get("learning_cycles") == 3 and len(sc.sensor) == 1   # default parameters
    result, res, tb = simulate_scenario(sc, sensor="python", out_dir=None, plots=False,
                                        write_trace=False)
    names = [tb.plant.get_body(b).name() for b in tb.plant.GetBodyIndices(tb.arm_instance)]
    assert {"base_link_inertia", "flange", "tool0"} <= set(names)
    assert [c["detected"] for c in result["collisions"]] == [True]
    assert result["false_alarms"] == []
