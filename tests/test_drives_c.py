"""The drives' C arithmetic (drake_plant/plant/csrc/vcs_drives.c) equals the numpy reference
to the last bit: the same state sequence and joint torques, step by step, on every branch
(encoders on and off, quantisation on and off, saturation, stop, retract, hold, elastic
joints), and the same closed-loop run."""

from __future__ import annotations

import dataclasses
import types
from pathlib import Path

import numpy as np
import pytest

from drake_plant.plant import cdrives
from drake_plant.plant.drives import ArmDrivesAndController
from drake_plant.scenario import load_scenario
from drake_plant.testbed import build_testbed, run_testbed
from vcs_fmu.ccore import find_c_compiler

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")

SCEN = Path(__file__).resolve().parent.parent / "scenarios"


@pytest.fixture(scope="module")
def parts():
    """The pieces of the test arm's drives system (one build, shared)."""
    sc = load_scenario(SCEN / "test_arm.toml")
    sc.obstacles = []
    sc.run.cycles = 1.0
    tb = build_testbed(sc, drives_backend="numpy")
    return sc, tb


def _drives(tb, backend, settings=None, reaction=None, rotors=None, drives=None,
            adapt_request_s=0.05, n_steps=400, gains=None):
    ds = tb.drives_system
    return ArmDrivesAndController(
        tb.reference, tb.i_dm_table, tb.model, drives or ds.drives, settings or ds.settings,
        gains or tb.designs, reaction or tb.scenario.reaction, adapt_request_s, n_steps,
        rotors=rotors, backend=backend)


def _bits(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def _run_open_loop(system, arm_states, collision, motor_states=None, brake_at=None):
    """Step ``system``'s update by hand on the given inputs; the states and torques
    (``brake_at``: the step before which the brakes engage)."""
    context = system.CreateDefaultContext()
    system.set_initial_state(context, arm_states[0][: system.n])
    arm_port = system.GetInputPort("arm_state")
    coll_port = system.GetInputPort("collision_any")
    update = system._update_c if system.backend == "c" else system._update
    values = system.AllocateDiscreteVariables()
    states, torques = [], []
    for k, qv in enumerate(arm_states):
        if k == brake_at:
            system.engage_brakes(context)
        arm_port.FixValue(context, qv)
        coll_port.FixValue(context, [collision[k]])
        if motor_states is not None:
            system.GetInputPort("motor_state").FixValue(context, motor_states[k])
        torques.append(system.GetOutputPort("joint_torque").Eval(context).copy())
        update(context, values)
        for g in range(values.num_groups()):
            context.SetDiscreteState(g, values.get_vector(g).get_value())
        states.append(np.concatenate([values.get_vector(g).get_value()
                                      for g in range(values.num_groups())]))
    return np.array(states), np.array(torques)


def _inputs(tb, steps, offset_rad, seed=3):
    """Arm states near the reference, off by ``offset_rad`` (drives the PID into saturation
    when large), with velocity noise, and a collision flag from step steps // 4 on."""
    rng = np.random.default_rng(seed)
    n = tb.n_joints
    q = tb.reference.q[:steps] + offset_rad * np.sin(np.arange(steps) / 17.0)[:, None]
    q = q + 1e-4 * rng.standard_normal(q.shape)
    v = tb.reference.qd[:steps] + 0.05 * rng.standard_normal((steps, n))
    collision = np.zeros(steps)
    collision[steps // 4:] = 1.0
    return np.hstack([q, v]), collision


def _assert_same(tb, kwargs, steps=300, offset_rad=1e-3, elastic=None, brake_at=None):
    arm, coll = _inputs(tb, steps, offset_rad)
    motor = None
    if elastic is not None:
        rng = np.random.default_rng(5)
        m = elastic.joint_index.size
        motor = np.hstack([arm[:, elastic.joint_index] + 1e-3 * rng.standard_normal((steps, m)),
                           arm[:, tb.n_joints + elastic.joint_index]])
    ref = _run_open_loop(_drives(tb, "numpy", rotors=elastic, **kwargs), arm, coll, motor,
                         brake_at)
    fast = _run_open_loop(_drives(tb, "c", rotors=elastic, **kwargs), arm, coll, motor,
                          brake_at)
    for name, a, b in (("state", ref[0], fast[0]), ("joint_torque", ref[1], fast[1])):
        differ = np.argwhere(_bits(a) != _bits(b))
        assert differ.size == 0, f"{name}: first difference at (step, element) {differ[0]}"
    return ref


def test_c_drives_equal_numpy_bit_for_bit_through_a_stop_and_hold(parts):
    _sc, tb = parts
    states, _ = _assert_same(tb, {}, steps=300)
    n = tb.n_joints
    hold = states[:, 10 * n + 5]            # _HOLD: the run reached the hold branch
    assert hold[-1] == 1.0 and hold[0] == 0.0


def test_c_drives_equal_numpy_bit_for_bit_through_a_stop_hold_and_brakes(parts):
    _sc, tb = parts
    states, torques = _assert_same(tb, {}, steps=300, brake_at=200)
    n = tb.n_joints
    hold = states[:, 10 * n + 5]
    assert hold[150] == 1.0 and np.all(hold[200:] == 2.0)     # held, then braked
    # braked: no command, no I_DM, no integral; the reference follows the encoders
    assert np.all(states[200:, 4 * n:5 * n] == 0.0)           # _I_CMD
    assert np.all(states[200:, 3 * n:4 * n] == 0.0)           # _I_DM
    assert np.all(states[200:, 1 * n:2 * n] == 0.0)           # _INTEG
    np.testing.assert_array_equal(states[200:, 5 * n:6 * n], states[200:, 8 * n:9 * n])
    # the motor current decays through the current loop: 1 % left after 10 steps
    i0 = np.abs(states[199, 0:n]).max()
    assert i0 > 0.1 and np.abs(states[210, 0:n]).max() < 0.01 * i0


def test_c_drives_equal_numpy_bit_for_bit_through_a_retract(parts):
    sc, tb = parts
    reaction = dataclasses.replace(sc.reaction, mode="retract", stop_time_s=0.04,
                                   retract_time_s=0.05)
    states, _ = _assert_same(tb, dict(reaction=reaction), steps=300)
    rate = states[:, 10 * tb.n_joints + 1]
    assert rate.min() == -0.5 and rate[-1] == 0.0      # ran backwards, then held


def test_c_drives_equal_numpy_bit_for_bit_in_saturation_without_encoders_or_quantiser(parts):
    sc, tb = parts
    n = tb.n_joints
    settings = dataclasses.replace(tb.drives_system.settings, quantization_a=np.zeros(n),
                                   encoder_counts_per_rev=np.zeros(n), velocity_filter_hz=0.0)
    no_reaction = dataclasses.replace(sc.reaction, mode="none")
    states, _ = _assert_same(tb, dict(settings=settings, reaction=no_reaction,
                                      adapt_request_s=None), offset_rad=0.2)
    i_cmd = states[:, 4 * n:5 * n]
    assert np.any(np.abs(i_cmd) == tb.drives_system.i_max)    # the limit was reached


def test_c_drives_equal_numpy_bit_for_bit_with_elastic_joints(parts):
    _sc, tb = parts
    d = tb.drives_system.drives
    drives = dataclasses.replace(d, gear_stiffness_nm_rad=np.where(
        np.arange(tb.n_joints) % 2 == 0, 2.0e4, 0.0))
    joints = np.flatnonzero(drives.gear_stiffness_nm_rad > 0)
    rotors = types.SimpleNamespace(joint_index=joints, state_joint_index=joints[::-1].copy())
    states, torques = _assert_same(tb, dict(drives=drives), elastic=rotors)
    assert np.all(torques[:, joints] == 0.0)      # an elastic joint's torque goes to its rotor


def test_c_drives_give_the_same_closed_loop_run_as_numpy():
    sc = load_scenario(SCEN / "test_arm.toml")
    sc.obstacles = []
    sc.run.cycles = 0.3
    runs = {b: run_testbed(build_testbed(sc, drives_backend=b)) for b in ("numpy", "c")}
    assert runs["c"].signals.keys() == runs["numpy"].signals.keys()
    for name, a in runs["numpy"].signals.items():
        b = runs["c"].signals[name]
        assert np.array_equal(np.asarray(a), np.asarray(b)), name
    assert len(runs["c"].signals["time"]) > 1000


def test_the_drives_backend_is_checked():
    with pytest.raises(ValueError, match="backend"):
        ArmDrivesAndController(None, None, None, None, None, [], None, None, 1, backend="cuda")


def test_no_c_compiler_is_a_one_line_error(monkeypatch, tmp_path):
    from vcs_fmu import native

    monkeypatch.setattr(native, "find_c_compiler", lambda: None)
    with pytest.raises(RuntimeError, match="needs a C compiler") as info:
        cdrives.compile_drives(out_dir=tmp_path)
    assert "\n" not in str(info.value)


def test_np_round_is_the_c_library_nearbyint_on_ties_and_large_values():
    """The encoders and the quantiser rely on it (np.round: half to even)."""
    kernel = cdrives.DrivesKernel(
        1, 1e-3, 0.0, 0.0, None, (1.0, 1.0, 0.0),
        dict(kp=0.0, ki=0.0, kd=0.0, aw_gain=0.0, i_max=1e9, enc_on=True, enc_inv=1.0,
             enc_step_rad=1.0, quant=1.0, inv_quant=1.0, k_i=1.0, coulomb_nm=0.0,
             viscous_nm_s=0.0, elastic=False),
        False, np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), 16)
    values = np.concatenate([np.arange(-6, 6) + 0.5, [2.0 ** 52 + 1, -(2.0 ** 53), 1e-300,
                                                      0.49999999999999994, -2.5, 3.5]])
    for value in values:
        kernel.theta[0] = value
        kernel.update(cdrives.ENCODERS)
        assert kernel.out[8] == np.round(value), value    # _Q_ENC block, step 1
