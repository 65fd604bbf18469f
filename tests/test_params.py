"""SensorParams: every validation rule names its field; TOML and dict I/O."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vcs_fmu.params import PER_JOINT_FIELDS, SensorParams

# (field, bad value) -> the ValueError must start with the field's name
INVALID = [
    ("n_joints", 0),
    ("n_joints", -2),
    ("n_joints", True),
    ("n_joints", 2.0),
    ("n_joints", "6"),
    ("dt", 0.0),
    ("dt", -0.001),
    ("dt", "fast"),
    ("dt", True),
    ("filter_cutoff_hz", 0.0),
    ("filter_cutoff_hz", -5.0),
    ("filter_cutoff_hz", 500.0),          # = Nyquist at dt = 1 ms
    ("filter_cutoff_hz", 800.0),
    ("filter_order", 0),
    ("filter_order", 9),
    ("filter_order", 2.5),
    ("filter_order", True),
    ("steady_rate_limit", 0.0),
    ("steady_rate_limit", -1.0),
    ("steady_accel_limit", 0.0),
    ("noise_floor", 0.0),
    ("noise_floor", -0.5),
    ("coll_bias0", 0.0),
    ("coll_bias0", -1.0),
    ("coll_bias0", [1.0, 1.0, 1.0, 1.0, 0.0, 1.0]),
    ("coll_bias_min", -0.01),
    ("noise_tau_s", 0.0005),              # below dt
    ("noise_k", 0.0),
    ("impulse_k", 3.0),                   # must be above noise_k = 3
    ("impulse_k", 2.0),
    ("ts_steady_s", 0.0005),              # below dt
    ("delta", -0.01),
    ("delta", 1.01),
    ("us_buffer_len", 0),
    ("us_buffer_len", 1_000_001),
    ("us_buffer_len", 10.5),
    ("alpha", 0.99),
    ("alpha", 0.9),
    ("tau_a_s", 0.0),
    ("tau_a_s", -300.0),
    ("learning_time_s", -1.0),
    ("learning_cycles", -1),
    ("learning_cycles", 1.5),
    ("cycle_period_s", -2.0),
    ("steady_entry_ratio", 0.0),          # (0, 1]: hysteresis of the steady entry
    ("steady_entry_ratio", 1.5),
    ("unsafe_min_dwell_s", -0.001),
    ("learning_growth_tol", -0.1),
    ("learning_stable_s", -1.0),
    ("noise_bias_k", -1.0),
    ("cycle_envelope", 1),
    ("cycle_envelope", "yes"),
    ("envelope_bin_s", 0.0005),           # below dt
    ("envelope_bins", 0),
    ("envelope_bins", 1_000_001),
    ("envelope_quiet_s", 0.0),
    ("envelope_match_tol", 0.0),
    ("envelope_match_tol", [0.05, 0.05, 0.05, -0.05, 0.05, 0.05]),
    ("envelope_margin", 0.0),
    ("envelope_tau_s", 0.0005),           # below dt
]


@pytest.mark.parametrize(("field", "value"), INVALID,
                         ids=[f"{f}={v!r}" for f, v in INVALID])
def test_invalid_value_raises_value_error_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        SensorParams(**{field: value})


ALL_FIELDS = [f.name for f in dataclasses.fields(SensorParams)]


@pytest.mark.parametrize("field", ALL_FIELDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_non_finite_value_of_any_field_raises_naming_it(field, bad):
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        SensorParams(**{field: bad})


@pytest.mark.parametrize("field", PER_JOINT_FIELDS)
def test_nan_inside_a_per_joint_sequence_names_field_and_joint(field):
    values = [0.5, math.nan, 0.5]
    with pytest.raises(ValueError, match=rf"^{field}\[2\]"):
        SensorParams(n_joints=3, **{field: values})


@pytest.mark.parametrize("field", PER_JOINT_FIELDS)
@pytest.mark.parametrize("length", [2, 4])
def test_per_joint_sequence_of_wrong_length_raises_naming_field(field, length):
    with pytest.raises(ValueError, match=rf"^{field}: needs 3 values"):
        SensorParams(n_joints=3, **{field: [0.5] * length})


@pytest.mark.parametrize("field", PER_JOINT_FIELDS)
def test_per_joint_string_is_rejected_not_iterated(field):
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        SensorParams(n_joints=3, **{field: "0.5"})


def test_learning_cycles_without_cycle_period_raises_naming_cycle_period():
    with pytest.raises(ValueError, match=r"^cycle_period_s\b.*learning_cycles"):
        SensorParams(learning_cycles=3)


@pytest.mark.parametrize("field", PER_JOINT_FIELDS)
def test_per_joint_scalar_is_broadcast_to_every_joint(field):
    p = SensorParams(n_joints=4, **{field: 0.25})
    assert getattr(p, field) == (0.25, 0.25, 0.25, 0.25)


@pytest.mark.parametrize("field", PER_JOINT_FIELDS)
@pytest.mark.parametrize("kind", [list, tuple, np.array])
def test_per_joint_sequence_is_stored_as_a_tuple_of_floats(field, kind):
    p = SensorParams(n_joints=3, **{field: kind([0.25, 0.5, 2])})
    value = getattr(p, field)
    assert value == (0.25, 0.5, 2.0)
    assert isinstance(value, tuple)
    assert all(type(v) is float for v in value)


def test_boundary_values_are_accepted():
    for delta in (0.0, 1.0):
        assert SensorParams(delta=delta).delta == delta
    assert SensorParams(coll_bias_min=0.0).coll_bias_min == (0.0,) * 6
    assert SensorParams(filter_order=8).filter_order == 8
    assert SensorParams(us_buffer_len=1).us_buffer_len == 1
    assert SensorParams(filter_cutoff_hz=499.0).filter_cutoff_hz == 499.0
    assert SensorParams(noise_tau_s=0.001, ts_steady_s=0.001).ts_steady_samples == 1


def test_integral_float_for_an_integer_field_becomes_an_int():
    p = SensorParams(us_buffer_len=50.0, learning_cycles=3.0, cycle_period_s=2.0)
    assert p.us_buffer_len == 50 and type(p.us_buffer_len) is int
    assert p.learning_cycles == 3 and type(p.learning_cycles) is int


def test_none_for_a_float_field_is_rejected_naming_it():
    with pytest.raises(ValueError, match=r"^alpha\b"):
        SensorParams(alpha=None)


def test_defaults_are_the_paper_values():
    p = SensorParams()
    assert p.ts_steady_s == 0.2                  # T_s of eq. (8)
    assert p.delta == 0.5                        # delta of eq. (9)
    assert 1.0 < p.alpha <= 1.2                  # "slightly greater than one", eq. (17)
    assert 10.0 <= p.filter_cutoff_hz <= 20.0    # the 10-20 Hz low-pass, Section 3.2
    assert p.n_joints == 6 and len(p.coll_bias0) == 6


def test_params_are_frozen():
    p = SensorParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.delta = 0.3


def test_replace_validates_again():
    p = SensorParams()
    assert p.replace(delta=0.25).delta == 0.25
    with pytest.raises(ValueError, match=r"^delta\b"):
        p.replace(delta=2.0)


# -- derived quantities -------------------------------------------------------
def test_learning_samples_from_learning_time_when_no_cycles():
    p = SensorParams(dt=0.002, learning_time_s=1.5)
    assert p.learning_duration_s == 1.5
    assert p.learning_samples == 750


def test_learning_samples_from_cycles_times_period_overrides_learning_time():
    p = SensorParams(dt=0.001, learning_time_s=99.0, learning_cycles=3, cycle_period_s=2.0)
    assert p.learning_duration_s == 6.0
    assert p.learning_samples == 6000


def test_ts_steady_samples_rounds_and_is_at_least_one():
    assert SensorParams(dt=0.001, ts_steady_s=0.2).ts_steady_samples == 200
    assert SensorParams(dt=0.003, ts_steady_s=0.01).ts_steady_samples == 3


# -- dict and TOML I/O --------------------------------------------------------
def test_from_dict_rejects_an_unknown_key_naming_it():
    with pytest.raises(ValueError, match=r"^colbias0: unknown sensor parameter"):
        SensorParams.from_dict({"dt": 0.001, "colbias0": 1.0})


def test_from_dict_overrides_win_over_the_dict():
    p = SensorParams.from_dict({"delta": 0.2, "alpha": 1.3}, delta=0.7)
    assert (p.delta, p.alpha) == (0.7, 1.3)


def test_dict_round_trip_gives_equal_params():
    p = SensorParams(n_joints=3, coll_bias0=[0.5, 0.6, 0.7], learning_cycles=3,
                     cycle_period_s=2.0, delta=0.3)
    d = p.to_dict()
    assert d["coll_bias0"] == [0.5, 0.6, 0.7]
    assert set(d) == set(ALL_FIELDS)
    assert SensorParams.from_dict(d) == p


def test_toml_round_trip_gives_equal_params(tmp_path):
    p = SensorParams(n_joints=2, dt=0.002, filter_cutoff_hz=12.5, coll_bias0=[0.8, 1.2],
                     coll_bias_min=[0.0, 0.1], learning_cycles=2, cycle_period_s=1.5,
                     us_buffer_len=77, tau_a_s=120.0)
    path = tmp_path / "sensor.toml"
    p.to_toml(path)
    assert "[sensor]" in path.read_text()
    q = SensorParams.from_toml(path)
    assert q == p
    assert type(q.us_buffer_len) is int


def test_toml_with_top_level_keys_and_overrides(tmp_path):
    path = tmp_path / "flat.toml"
    path.write_text("n_joints = 2\ndelta = 0.25\ncoll_bias0 = [0.5, 0.75]\n")
    p = SensorParams.from_toml(path, alpha=1.05)
    assert p.n_joints == 2 and p.delta == 0.25 and p.alpha == 1.05
    assert p.coll_bias0 == (0.5, 0.75)


def test_toml_unknown_key_raises_naming_it(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[sensor]\nn_joints = 2\ntau_a = 3.0\n")
    with pytest.raises(ValueError, match=r"^\S*bad\.toml: tau_a: unknown"):
        SensorParams.from_toml(path)


def test_toml_invalid_value_raises_naming_the_field(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[sensor]\nn_joints = 2\ncoll_bias0 = [1.0, 1.0, 1.0]\n")
    with pytest.raises(ValueError, match=r"^\S*bad\.toml: coll_bias0\b"):
        SensorParams.from_toml(path)


def test_toml_path_that_is_a_directory_says_so(tmp_path):
    with pytest.raises(ValueError, match=r"is a directory, expected a parameter file"):
        SensorParams.from_toml(tmp_path)


def test_toml_missing_file_and_syntax_error_raise_value_error_naming_the_file(tmp_path):
    missing = tmp_path / "none.toml"
    with pytest.raises(ValueError, match="none.toml: parameter file not found"):
        SensorParams.from_toml(missing)
    broken = tmp_path / "broken.toml"
    broken.write_text("[sensor\ndelta = \n")
    with pytest.raises(ValueError, match="broken.toml: not valid TOML"):
        SensorParams.from_toml(broken)


def test_numpy_scalars_are_accepted_and_stored_as_python_numbers():
    params = SensorParams(n_joints=np.int64(2), us_buffer_len=np.int64(5),
                          coll_bias0=np.array(2.0))
    assert params.n_joints == 2 and type(params.n_joints) is int
    assert params.us_buffer_len == 5 and type(params.us_buffer_len) is int
    assert params.coll_bias0 == (2.0, 2.0)


@pytest.mark.parametrize(("fields", "shown"), [
    ({"filter_order": np.float64(2.5)}, "filter_order: must be an integer, got 2.5"),
    ({"alpha": np.float64(np.nan)}, "alpha: must be finite, got nan"),
    ({"coll_bias0": np.array([1.0, np.nan])}, "coll_bias0[2]: must be finite, got nan"),
    ({"alpha": np.array([1.198, 2.0])}, "alpha: must be a number, got [1.198, 2.0]"),
    ({"n_joints": np.float64(1.198)}, "n_joints: must be a positive integer, got 1.198"),
])
def test_messages_show_numpy_values_as_plain_numbers(fields, shown):
    with pytest.raises(ValueError) as err:
        SensorParams(**{"n_joints": 2, **fields})
    assert str(err.value) == shown
    assert "np." not in str(err.value)


def test_replace_with_another_joint_count_keeps_uniform_per_joint_values():
    params = SensorParams(coll_bias0=0.7).replace(n_joints=3)
    assert params.coll_bias0 == (0.7, 0.7, 0.7)
    with pytest.raises(ValueError, match="coll_bias0"):
        SensorParams(coll_bias0=[1, 2, 3, 4, 5, 6]).replace(n_joints=2)
