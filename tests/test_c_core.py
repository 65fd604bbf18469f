"""The C core through its ctypes binding: design, parameters, state, stepping."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal
from support.fmu_traces import synthetic_trace

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import (
    CSensor,
    design_lowpass,
    find_c_compiler,
    load_core,
    param_names,
    param_table,
)
from vcs_fmu.params import PER_JOINT_FIELDS

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")


@pytest.mark.parametrize("order", range(1, 9))
def test_lowpass_design_is_bit_identical_to_scipy(order):
    for dt in (0.001, 0.0005, 0.004):
        fs = 1.0 / dt
        for fc in (0.5, 10.0, 15.0, 20.0, 0.1 * fs, 0.3 * fs, 0.499 * fs):
            ref = signal.butter(order, fc, fs=fs, output="sos")[:, [0, 1, 2, 4, 5]]
            np.testing.assert_array_equal(design_lowpass(order, fc, dt), ref)


def _core_with_hypot(tmp_path):
    """The C core's low-pass design with c_abs calling hypot (GLIBC_2.35)."""
    import subprocess

    from vcs_fmu.ccore import C_FLAGS, CSRC

    src = (CSRC / "vcs_lowpass.c").read_text()
    now = "return sqrt(a.re * a.re + a.im * a.im);"
    assert src.count(now) == 1
    (tmp_path / "vcs_lowpass.c").write_text(src.replace(now, "return hypot(a.re, a.im);"))
    lib = tmp_path / "libvcs_core_hypot.so"
    subprocess.run([*find_c_compiler().split(), *C_FLAGS["core"], "-I", str(CSRC),
                    str(tmp_path / "vcs_lowpass.c"), "-o", str(lib), "-lm"], check=True)
    return lib


def test_lowpass_design_without_hypot_is_bit_identical_to_the_hypot_one(tmp_path):
    # c_abs only ranks poles and zeros: sqrt(re^2 + im^2) must pick the same pairs as
    # hypot on every order and cutoff, so the coefficients are equal to the last bit
    import ctypes

    with_hypot = ctypes.CDLL(str(_core_with_hypot(tmp_path)))
    with_hypot.vcs_design_lowpass.argtypes = [ctypes.c_int32, ctypes.c_double,
                                              ctypes.c_double, ctypes.c_void_p]
    for order in range(1, 9):
        for dt in (0.001, 0.00025):
            fs = 1.0 / dt
            for fc in np.geomspace(1e-3 * fs, 0.4999 * fs, 200):
                ref = np.zeros((4, 5))
                n = with_hypot.vcs_design_lowpass(order, fc, dt, ref.ctypes.data)
                np.testing.assert_array_equal(design_lowpass(order, fc, dt), ref[:n])


def test_parameter_table_lists_every_sensor_param_in_order():
    assert param_names() == [f.name for f in dataclasses.fields(SensorParams)]


def test_c_defaults_equal_the_sensor_params_defaults():
    import ctypes

    from vcs_fmu.ccore import _Capacities

    lib = load_core()
    defaults = SensorParams(n_joints=2)
    caps = _Capacities(n_joints=2, max_buffer_len=200, envelope_capacity=0)
    h = lib.vcs_sensor_new(ctypes.byref(caps))
    try:
        for i, name in enumerate(param_names()):
            info = lib.vcs_param_info(i).contents
            values = getattr(defaults, name)
            values = values if isinstance(values, tuple) else (values,)
            for j, expected in enumerate(values):
                value = ctypes.c_double() if info.type == 0 else ctypes.c_int32()
                get = lib.vcs_param_get_real if info.type == 0 else lib.vcs_param_get_int
                assert get(h, i, j, ctypes.byref(value)) == 0, name
                assert value.value == expected, name
    finally:
        lib.vcs_sensor_free(h)


def test_c_parameter_table_has_the_sensor_params_types_joints_and_defaults():
    # one table in C: a field added to SensorParams, or a default changed on one side
    # only, fails here (and the FMU variables are built from SensorParams)
    defaults = SensorParams()
    fields = {f.name: f for f in dataclasses.fields(SensorParams)}
    table = param_table()
    assert [row["name"] for row in table] == list(fields)
    for row in table:
        name = row["name"]
        assert row["type"] == {"int": "int", "bool": "bool"}.get(fields[name].type, "real"), name
        assert row["per_joint"] == (name in PER_JOINT_FIELDS), name
        value = getattr(defaults, name)
        expected = value[0] if row["per_joint"] else value
        if row["per_joint"]:
            assert set(value) == {expected}, name      # one default for every joint
        assert type(row["default"]) is type(expected) and row["default"] == expected, name


# Every rule of SensorParams._validate, broken once: the C core must name the same field.
BAD = [
    ("dt", -0.001), ("filter_cutoff_hz", 500.0), ("filter_order", 0), ("filter_order", 9),
    ("steady_rate_limit", 0.0), ("steady_accel_limit", -1.0), ("noise_floor", 0.0),
    ("coll_bias0", 0.0), ("coll_bias_min", -0.01), ("noise_tau_s", 0.0001), ("noise_k", 0.0),
    ("impulse_k", 2.0), ("ts_steady_s", 0.0001), ("delta", 1.01), ("us_buffer_len", 0),
    ("alpha", 0.99), ("tau_a_s", 0.0), ("learning_time_s", -1.0), ("learning_cycles", -1),
    ("cycle_period_s", -1.0), ("steady_entry_ratio", 0.0), ("steady_entry_ratio", 1.5),
    ("unsafe_min_dwell_s", -0.001), ("learning_growth_tol", -0.1), ("learning_stable_s", -1.0),
    ("noise_bias_k", -1.0),
    ("cycle_envelope", 2), ("envelope_bin_s", 0.0001),
    ("envelope_bins", 0), ("envelope_quiet_s", 0.0), ("envelope_match_tol", 0.0),
    ("envelope_margin", -0.1), ("envelope_tau_s", 0.0),
]


@pytest.mark.parametrize(("field", "value"), BAD)
def test_invalid_parameter_is_rejected_naming_the_field_as_python_does(field, value):
    good = SensorParams(n_joints=2)
    with pytest.raises(ValueError, match=f"^{field}"):
        good.replace(**{field: value})
    # bypass the Python validation to reach the C checks
    bad = dataclasses.replace(good)
    object.__setattr__(bad, field, (value,) * 2 if isinstance(getattr(good, field), tuple)
                       else value)
    with pytest.raises(ValueError, match=f"^{field}"):
        CSensor(bad)


def test_learning_cycles_need_a_cycle_period_in_c_too():
    bad = dataclasses.replace(SensorParams(n_joints=1))
    object.__setattr__(bad, "learning_cycles", 3)
    with pytest.raises(ValueError, match="^cycle_period_s"):
        CSensor(bad)


def test_batch_run_equals_step_by_step():
    tr = synthetic_trace(n_joints=3, duration_s=2.0, collision_time_s=1.5,
                         adapt_request_time_s=0.2)
    p = SensorParams(n_joints=3, learning_time_s=0.5)
    batch = CSensor(p).run(tr.measured_current, tr.model_current, tr.adapt_request)
    one = CSensor(p)
    rows = [one.step(tr.measured_current[k], tr.model_current[k], tr.adapt_request[k])
            for k in range(tr.n_samples)]
    np.testing.assert_array_equal(batch.residue, np.array([r.residue for r in rows]))
    np.testing.assert_array_equal(batch.collision, np.array([r.collision for r in rows]))
    np.testing.assert_array_equal(batch.adapt_state, np.array([r.adapt_state for r in rows]))


def test_state_round_trip_continues_identically():
    tr = synthetic_trace(n_joints=2, duration_s=3.0, collision_time_s=2.5)
    p = SensorParams(n_joints=2, us_buffer_len=50)
    a = CSensor(p)
    a.run(tr.measured_current[:1000], tr.model_current[:1000])
    saved = a.get_state()
    first = a.run(tr.measured_current[1000:], tr.model_current[1000:])
    b = CSensor(p)
    b.set_state(saved)
    second = b.run(tr.measured_current[1000:], tr.model_current[1000:])
    np.testing.assert_array_equal(first.threshold, second.threshold)
    np.testing.assert_array_equal(first.collision, second.collision)
    with pytest.raises(ValueError):
        CSensor(SensorParams(n_joints=3)).set_state(saved)
    with pytest.raises(ValueError):
        b.set_state(saved[:-3])


def test_two_instances_in_one_process_are_independent():
    tr = synthetic_trace(n_joints=2, duration_s=2.0, collision_time_s=1.2)
    quiet = synthetic_trace(n_joints=2, duration_s=2.0, seed=5)
    p = SensorParams(n_joints=2)
    alone = CSensor(p).run(tr.measured_current, tr.model_current)
    a, b = CSensor(p), CSensor(p)
    for k in range(0, tr.n_samples, 100):   # interleaved
        a.run(tr.measured_current[k:k + 100], tr.model_current[k:k + 100])
        b.run(quiet.measured_current[k:k + 100], quiet.model_current[k:k + 100])
    a2 = CSensor(p)
    again = a2.run(tr.measured_current, tr.model_current)
    np.testing.assert_array_equal(alone.residue, again.residue)
    assert a.sample_count == b.sample_count == tr.n_samples


def test_reset_returns_to_the_initial_state():
    tr = synthetic_trace(n_joints=2, duration_s=1.0, adapt_request_time_s=0.1)
    p = SensorParams(n_joints=2, learning_time_s=0.3)
    s = CSensor(p)
    first = s.run(tr.measured_current, tr.model_current, tr.adapt_request)
    assert s.set_time is not None
    s.reset()
    assert s.set_time is None and s.sample_count == 0
    second = s.run(tr.measured_current, tr.model_current, tr.adapt_request)
    np.testing.assert_array_equal(first.coll_bias, second.coll_bias)


def test_nan_input_sets_input_fault_and_collision_like_python():
    tr = synthetic_trace(n_joints=2, duration_s=0.5, nan_samples=(0, 100, 101, 300))
    tr.model_current[200, 1] = np.inf
    p = SensorParams(n_joints=2)
    c = CSensor(p).run(tr.measured_current, tr.model_current)
    py = VirtualCollisionSensor(p).run(tr.measured_current, tr.model_current)
    assert c.input_fault[[0, 100, 101, 300], 0].all() and c.input_fault[200, 1]
    assert c.collision[[0, 100, 101, 300], 0].all()
    assert not c.input_fault[[50, 102], 0].any()
    np.testing.assert_array_equal(c.input_fault, py.input_fault)
    np.testing.assert_array_equal(c.threshold, py.threshold)


def test_packed_outputs_are_the_last_sample_in_the_signals_layout():
    tr = synthetic_trace(n_joints=3, duration_s=7.0, collision_time_s=5.0)
    p = SensorParams(n_joints=3)
    c = CSensor(p)
    packed = np.zeros(11 * 3 + 4)
    ref = VirtualCollisionSensor(p)
    seen_collision = False
    for k in range(tr.measured_current.shape[0]):
        out = ref.step(tr.measured_current[k], tr.model_current[k])
        c._lib.vcs_sensor_step(c._h, np.ascontiguousarray(tr.measured_current[k]).ctypes.data,
                               np.ascontiguousarray(tr.model_current[k]).ctypes.data, 0, 1.0)
        assert c._lib.vcs_sensor_outputs_packed(c._h, packed.ctypes.data) == 0
        if k % 97:
            continue
        expect = np.concatenate([out.residue, out.model_error, out.coll_bias, out.threshold,
                                 out.threshold_ident, out.collision, out.joint_state,
                                 out.input_fault, out.envelope_collision, out.envelope_tested,
                                 out.cannot_see,
                                 [out.collision_any, out.adapt_state, out.envelope_standby,
                                  out.envelope_armed]])
        np.testing.assert_array_equal(packed, expect.astype(float))
        seen_collision |= bool(out.collision_any)
    assert seen_collision          # the flags are compared set, not only clear
    assert c._lib.vcs_sensor_outputs_packed(None, packed.ctypes.data) == -1
