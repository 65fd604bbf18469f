"""Each equation of the sensor against values computed here from its formula.

Eqs. (1), (3), (4), (7) to (13) and (17) of Indri et al. (2017), and the
pre-processing low-pass (Section 3.2). The expected residue is computed with
``scipy.signal.sosfilt`` on the sensor's design (``tests/support/reference.py``); the
equations on top of it are written out here, never taken from the sensor.
Eq. (14) (the adaptation law) is in ``test_sensitivity.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal
from support.reference import backward_derivatives, bump, expected_residue, lowpass, piecewise_ramp

from vcs_fmu.params import SensorParams
from vcs_fmu.sensor import JointState, VirtualCollisionSensor, design_lowpass

# A fast filter (40 Hz at 100 Hz) so that a handful of samples shows the equations.
FAST = dict(n_joints=1, dt=0.01, filter_cutoff_hz=40.0)


def run1(params, measured, model, adapt_request=None):
    """Run a one-joint sensor on 1-D current arrays."""
    sensor = VirtualCollisionSensor(params)
    trace = sensor.run(np.asarray(measured, float)[:, None], np.asarray(model, float)[:, None],
                       adapt_request)
    return sensor, trace


def steady_mask(params, model):
    """Row 1 of the motion FSM: |dI_DM/dt| and |d2I_DM/dt2| within the limits."""
    d_m, dd_m = backward_derivatives(lowpass(params, model), params.dt)
    return (np.abs(d_m) <= params.steady_rate_limit[0]) & (
        np.abs(dd_m) <= params.steady_accel_limit[0])


def reference_model_error(params, r_abs, steady):
    """Eqs. (7) to (11) written out from the specification, sample by sample.

    Steady: ERR_ss = (|R(t_ss)| + sum of running maxima) / (N + 1), sampled
    every T_s from the entry sample (eq. 8). Unsteady: running maximum err_us
    since the entry, last ``us_buffer_len`` err_us values (eq. 11) and squared
    deviations (eq. 10), m_err = delta est_err + (1 - delta) err_us (eq. 9).
    """
    length = params.us_buffer_len
    ts_n = params.ts_steady_samples
    delta = params.delta
    errs: list[float] = []
    devs: list[float] = []
    maxima: list[float] = []
    r_tss = held = us_max = 0.0
    out = np.empty(len(r_abs))
    for k, r in enumerate(r_abs):
        entering = k == 0 or steady[k - 1] != steady[k]
        if steady[k]:
            if entering:
                r_tss = r_abs[k - 1] if k > 0 else r
                maxima = []
            maxima.append(max(maxima[-1], r) if maxima else r)
            big_err_ss = (r_tss + sum(maxima)) / (len(maxima) + 1)
            if (len(maxima) - 1) % ts_n == 0:
                held = big_err_ss
            out[k] = held
        else:
            us_max = r if entering else max(us_max, r)
            errs = (errs + [us_max])[-length:]
            big_err_us = sum(errs) / len(errs)
            devs = (devs + [(big_err_us - us_max) ** 2])[-length:]
            est_err = big_err_us + 3.0 * math.sqrt(sum(devs) / len(devs))
            out[k] = delta * est_err + (1.0 - delta) * us_max
    return out


# -- pre-processing: the low-pass of Section 3.2 ------------------------------------
@pytest.mark.parametrize(("order", "cutoff_hz", "dt"),
                         [(2, 15.0, 0.001), (1, 10.0, 0.001), (3, 20.0, 0.0005), (4, 40.0, 0.01)])
def test_lowpass_is_minus_3db_at_the_cutoff_with_unit_dc_gain(order, cutoff_hz, dt):
    params = SensorParams(startup_hold_s=0.0,
                          n_joints=1, dt=dt, filter_cutoff_hz=cutoff_hz, filter_order=order)
    sos = design_lowpass(params)
    fs = 1.0 / dt
    _, h = signal.sosfreqz(sos, worN=[0.0, cutoff_hz, 0.45 * fs], fs=fs)
    assert abs(h[0]) == pytest.approx(1.0, abs=1e-12)
    assert abs(h[1]) == pytest.approx(1.0 / math.sqrt(2.0), abs=1e-9)
    assert abs(h[2]) < 1.0 / math.sqrt(2.0)
    assert sos.shape == ((order + 1) // 2, 6)


def test_sensor_attenuates_a_sine_at_the_cutoff_by_3db():
    params = SensorParams(startup_hold_s=0.0, n_joints=1, dt=0.001, filter_cutoff_hz=15.0)
    t = np.arange(2000) * params.dt
    measured = np.sin(2 * np.pi * 15.0 * t)
    _, trace = run1(params, measured, np.zeros_like(t))
    r = trace.residue[:, 0]
    np.testing.assert_allclose(r, lowpass(params, measured), rtol=0, atol=1e-12)
    amplitude = np.max(np.abs(r[1000:]))            # after the start transient
    assert amplitude == pytest.approx(1.0 / math.sqrt(2.0), rel=0.01)


def test_identical_currents_give_exactly_zero_residue():
    """Both currents go through the same filter: eq. (1) of equal inputs is 0."""
    params = SensorParams(startup_hold_s=0.0, n_joints=2)
    t = np.arange(3000) * params.dt
    current = np.column_stack([3 * np.sin(2 * np.pi * 1.3 * t) + 0.2 * np.sin(2 * np.pi * 40 * t),
                               np.where(t > 1.0, 5.0, -1.0)])
    trace = VirtualCollisionSensor(params).run(current, current)
    assert np.all(trace.residue == 0.0)
    assert not trace.collision_any.any()


def test_residue_is_filtered_measured_minus_filtered_model_eq1():
    params = SensorParams(startup_hold_s=0.0, n_joints=2)
    t = np.arange(3000) * params.dt
    model = np.column_stack([2 * np.sin(2 * np.pi * 0.7 * t), 1.0 + t])
    measured = model * 1.05 + np.column_stack([0.1 * np.sin(2 * np.pi * 30 * t),
                                               np.where(t > 1.5, 0.8, 0.0)])
    trace = VirtualCollisionSensor(params).run(measured, model)
    np.testing.assert_allclose(trace.residue, expected_residue(params, measured, model),
                               rtol=0, atol=1e-12)
    # a filter started at rest would read -model[0] on the first sample; steady start reads R
    np.testing.assert_allclose(trace.residue[0], measured[0] - model[0], atol=1e-12)


def test_filter_starts_at_steady_state_so_constant_inputs_pass_unchanged():
    params = SensorParams(startup_hold_s=0.0, n_joints=3)
    measured = np.tile([2.5, -1.0, 0.0], (50, 1))
    model = np.tile([2.0, -1.25, 3.0], (50, 1))
    trace = VirtualCollisionSensor(params).run(measured, model)
    np.testing.assert_allclose(trace.residue, measured - model, rtol=0, atol=1e-12)
    assert np.all(trace.joint_state == JointState.STEADY)



@pytest.mark.parametrize("order", [2, 5])
def test_both_currents_pass_the_same_filter_bit_for_bit_as_each_one_alone(order):
    """Step 1 filters I and I_DM in one pass over the sections: every output and
    every section state is, to the bit, that of the signal filtered on its own."""
    from vcs_fmu.lowpass import filter_step, filter_step_pair

    params = SensorParams(startup_hold_s=0.0, filter_order=order, filter_cutoff_hz=30.0)
    sos = [(float(s[0]), float(s[1]), float(s[2]), float(s[4]), float(s[5]))
           for s in design_lowpass(params)]
    rng = np.random.default_rng(order)
    a, b = rng.normal(size=(2, 400)) * [[1.0], [50.0]]
    za, zb = [0.0] * (2 * len(sos)), [0.0] * (2 * len(sos))
    alone_a, alone_b = za[:], zb[:]
    for x_a, x_b in zip(a.tolist(), b.tolist(), strict=True):
        y_a, y_b = filter_step_pair(sos, za, zb, x_a, x_b)
        assert y_a == filter_step(sos, alone_a, x_a)
        assert y_b == filter_step(sos, alone_b, x_b)
        assert za == alone_a and zb == alone_b
    assert any(v != 0.0 for v in za)

# -- steady state, eqs. (7) and (8) ------------------------------------------------
def test_eq7_steady_model_error_on_five_samples_written_out():
    params = SensorParams(startup_hold_s=0.0,
                          **FAST, ts_steady_s=0.01)          # T_s = dt: m_err = ERR_ss
    crafted = np.array([0.3, 0.5, 0.2, 0.6, 0.1])
    model = np.full(5, 2.0)                                  # I_DM constant: steady
    _, trace = run1(params, model + crafted, model)
    r0, r1, r2, r3, r4 = np.abs(expected_residue(params, model + crafted, model))
    # running maxima err_ss since the entry (the first sample), eq. (7)
    e0 = r0
    e1 = max(e0, r1)
    e2 = max(e1, r2)
    e3 = max(e2, r3)
    e4 = max(e3, r4)
    # |R(t_ss)|: no sample before the first one, the entry residue stands for it
    expected = [(r0 + e0) / 2,
                (r0 + e0 + e1) / 3,
                (r0 + e0 + e1 + e2) / 4,
                (r0 + e0 + e1 + e2 + e3) / 5,
                (r0 + e0 + e1 + e2 + e3 + e4) / 6]
    assert np.all(trace.joint_state[:, 0] == JointState.STEADY)
    assert e2 > r2                       # the crafted residue fell: the max is not |R|
    np.testing.assert_allclose(trace.model_error[:, 0], expected, rtol=1e-12)


def test_eq7_uses_the_residue_of_the_last_sample_before_the_steady_entry():
    params = SensorParams(startup_hold_s=0.0, **FAST, ts_steady_s=0.01, steady_entry_ratio=1.0)
    n = 40
    model = piecewise_ramp(n, params.dt, [(1, 50.0), (12, 0.0)], 2.0)
    crafted = 0.4 + 0.3 * np.sin(np.arange(n) * 0.9)
    measured = model + crafted
    _, trace = run1(params, measured, model)
    steady = steady_mask(params, model)
    k_ss = int(np.flatnonzero(steady[1:] & ~steady[:-1])[0]) + 1    # entry after the ramp
    assert np.array_equal(trace.joint_state[:, 0] == JointState.STEADY, steady)
    r = np.abs(expected_residue(params, measured, model))
    n_steady = int(np.argmin(steady[k_ss:])) or n - k_ss
    for m in range(n_steady):
        maxima = np.maximum.accumulate(r[k_ss:k_ss + m + 1])
        expected = (r[k_ss - 1] + maxima.sum()) / (m + 2)
        assert trace.model_error[k_ss + m, 0] == pytest.approx(expected, rel=1e-12)
    assert n_steady >= 10


def test_eq8_model_error_takes_err_ss_every_ts_and_holds_it_in_between():
    params = SensorParams(startup_hold_s=0.0, **FAST, ts_steady_s=0.05)          # T_s = 5 samples
    n = 23
    model = np.full(n, 1.0)
    measured = model + 0.1 + 0.02 * np.arange(n)              # a slowly rising residue
    _, trace = run1(params, measured, model)
    r = np.abs(expected_residue(params, measured, model))
    maxima = np.maximum.accumulate(r)
    err_ss = (r[0] + np.cumsum(maxima)) / (np.arange(n) + 2)
    sampled = err_ss[(np.arange(n) // 5) * 5]                 # taken at 0, 5, 10, ...
    np.testing.assert_allclose(trace.model_error[:, 0], sampled, rtol=1e-12)
    # held: constant within each T_s, and it did change between them
    assert len(np.unique(trace.model_error[:, 0])) == 5


# -- unsteady states, eqs. (9) to (11) ----------------------------------------------
# noise limits far above any derivative here: every unsteady sample is "moving", where
# the estimator takes the sample before the (skipped) test; the unsafe states are below
MOVING_ONLY = dict(noise_floor=1e4, steady_entry_ratio=1.0)


def test_eq9_to_eq11_unsteady_model_error_written_out_with_a_ring_buffer_of_three():
    delta = 0.3
    params = SensorParams(startup_hold_s=0.0, **FAST, **MOVING_ONLY, us_buffer_len=3, delta=delta)
    model = piecewise_ramp(7, params.dt, [(1, 50.0)], 2.0)    # unsteady from sample 1
    crafted = np.array([0.3, 0.3, 0.6, 0.2, 0.9, 0.4, 1.3])
    measured = model + crafted
    _, trace = run1(params, measured, model)
    assert trace.joint_state[0, 0] == JointState.STEADY
    assert np.all(trace.joint_state[1:, 0] != JointState.STEADY)
    r = np.abs(expected_residue(params, measured, model))
    # err_us: running maximum of |R| since the unsteady entry (sample 1)
    e1 = r[1]
    e2 = max(e1, r[2])
    e3 = max(e2, r[3])
    e4 = max(e3, r[4])
    e5 = max(e4, r[5])
    e6 = max(e5, r[6])
    # ERR_us: mean of the last three err_us (eq. 11)
    big1 = e1
    big2 = (e1 + e2) / 2
    big3 = (e1 + e2 + e3) / 3
    big4 = (e2 + e3 + e4) / 3
    big5 = (e3 + e4 + e5) / 3
    big6 = (e4 + e5 + e6) / 3
    # squared deviations, each with the ERR_us of its own sample (eq. 10)
    q1 = (big1 - e1) ** 2
    q2 = (big2 - e2) ** 2
    q3 = (big3 - e3) ** 2
    q4 = (big4 - e4) ** 2
    q5 = (big5 - e5) ** 2
    q6 = (big6 - e6) ** 2
    est = [big1 + 3 * math.sqrt(q1),
           big2 + 3 * math.sqrt((q1 + q2) / 2),
           big3 + 3 * math.sqrt((q1 + q2 + q3) / 3),
           big4 + 3 * math.sqrt((q2 + q3 + q4) / 3),
           big5 + 3 * math.sqrt((q3 + q4 + q5) / 3),
           big6 + 3 * math.sqrt((q4 + q5 + q6) / 3)]
    err = [e1, e2, e3, e4, e5, e6]
    expected = [delta * s + (1 - delta) * m for s, m in zip(est, err, strict=True)]
    assert e3 > r[3] and q4 > 0                  # the maximum and the buffer both matter
    np.testing.assert_allclose(trace.model_error[1:, 0], expected, rtol=1e-12)


@pytest.mark.parametrize("delta", [0.0, 1.0])
def test_eq9_delta_zero_gives_err_us_and_delta_one_gives_est_err(delta):
    params = SensorParams(startup_hold_s=0.0, **FAST, **MOVING_ONLY, us_buffer_len=4, delta=delta)
    n = 15
    model = piecewise_ramp(n, params.dt, [(1, 50.0)], 0.0)
    measured = model + 0.3 + 0.2 * np.sin(np.arange(n))
    _, trace = run1(params, measured, model)
    r = np.abs(expected_residue(params, measured, model))
    err_us = np.maximum.accumulate(r[1:])
    if delta == 0.0:
        np.testing.assert_allclose(trace.model_error[1:, 0], err_us, rtol=1e-12)
    else:
        expected = reference_model_error(params, r, steady_mask(params, model))
        np.testing.assert_allclose(trace.model_error[:, 0], expected, rtol=1e-12)
        assert np.any(np.abs(trace.model_error[1:, 0] - err_us) > 1e-3)


def test_eq7_to_eq11_over_alternating_steady_and_unsteady_intervals():
    """err_us restarts at each unsteady entry; the eq. (10)/(11) buffers persist."""
    params = SensorParams(startup_hold_s=0.0,
                          n_joints=1, dt=0.001, us_buffer_len=50, delta=0.5, ts_steady_s=0.02,
                          **MOVING_ONLY)
    n = 1600
    model = piecewise_ramp(n, params.dt, [(100, 20.0), (300, 0.0), (700, -15.0), (900, 0.0),
                                          (1300, 30.0), (1400, 0.0)], 1.0)
    measured = model + 0.2 + bump(n, 150, 120, 0.5) + bump(n, 720, 100, 0.15) + 0.03 * np.sin(
        np.arange(n) * 0.05)
    _, trace = run1(params, measured, model)
    steady = steady_mask(params, model)
    assert np.array_equal(trace.joint_state[:, 0] == JointState.STEADY, steady)
    assert np.count_nonzero(np.diff(steady.astype(int)) == -1) >= 3    # three unsteady intervals
    r = np.abs(expected_residue(params, measured, model))
    expected = reference_model_error(params, r, steady)
    # the sensor keeps running sums: on a flat buffer the mean squared deviation is a
    # round-off of ~1e-18 instead of 0, and its square root shows as ~1e-8 A
    np.testing.assert_allclose(trace.model_error[:, 0], expected, rtol=1e-9, atol=1e-7)
    # the second unsteady interval starts from its own |R|, not the first one's peak
    k2 = int(np.flatnonzero(~steady[1:] & steady[:-1])[1]) + 1
    assert trace.model_error[k2, 0] < 0.9 * np.max(trace.model_error[:k2, 0])


# -- thresholds and collision test, eqs. (3), (4), (12), (17) ------------------------
def collision_scenario(alpha=1.1, n=400, step_a=2.0):
    """Steady I_DM, residue 0.1 A held as m_err (long T_s), then a residue step."""
    params = SensorParams(startup_hold_s=0.0,
                          n_joints=1, alpha=alpha, ts_steady_s=100.0, coll_bias0=1.0)
    model = np.full(n, 3.0)
    measured = model + 0.1 + np.where(np.arange(n) >= 100, step_a, 0.0)
    return params, measured, model


@pytest.mark.parametrize("alpha", [1.05, 1.1, 1.5])
def test_eq3_eq4_eq17_collision_when_residue_exceeds_alpha_times_merr_plus_bias(alpha):
    params, measured, model = collision_scenario(alpha)
    _, trace = run1(params, measured, model)
    r = np.abs(expected_residue(params, measured, model))
    m_err = r[0]                                   # eq. (7) at the entry, held (T_s = 100 s)
    s_coll = alpha * (m_err + 1.0)                 # eqs. (4) and (17)
    np.testing.assert_allclose(trace.model_error[:, 0], m_err, rtol=1e-12)
    np.testing.assert_allclose(trace.threshold[:, 0], s_coll, rtol=1e-12)
    assert np.all(trace.joint_state[:, 0] == JointState.STEADY)
    expected = r > s_coll                          # eq. (3)
    assert expected.any() and not expected.all()
    np.testing.assert_array_equal(trace.collision[:, 0], expected)
    np.testing.assert_array_equal(trace.collision_any, expected)


def test_eq3_a_residue_rising_to_just_below_the_threshold_is_no_collision():
    params, measured, model = collision_scenario(alpha=1.1, step_a=0.98)   # peak 1.08 < 1.21
    _, trace = run1(params, measured, model)
    r = np.abs(expected_residue(params, measured, model))
    assert r.max() > 1.0 and r.max() < trace.threshold[0, 0]
    assert not trace.collision_any.any()


@pytest.mark.parametrize("margin", [-1e-7, 1e-7])
def test_eq3_residue_a_hair_above_threshold_is_a_collision_a_hair_below_is_not(margin):
    base, measured, model = collision_scenario(alpha=1.1, step_a=1.5)
    r = np.abs(expected_residue(base, measured, model))
    peak = int(np.argmax(r))
    # choose Coll_bias0 so that S_coll = alpha (m_err + Coll_bias0) = |R|max + margin
    coll_bias0 = (r[peak] + margin) / 1.1 - r[0]
    params = base.replace(coll_bias0=coll_bias0)
    _, trace = run1(params, measured, model)
    assert trace.threshold[peak, 0] == pytest.approx(r[peak] + margin, abs=1e-12)
    expected = np.zeros(len(r), dtype=bool)
    if margin < 0:
        expected[peak] = True                          # only the peak sample is above
    np.testing.assert_array_equal(trace.collision[:, 0], expected)


def test_threshold_output_is_alpha_times_model_error_plus_coll_bias_on_every_sample():
    params = SensorParams(startup_hold_s=0.0,
                          n_joints=2, alpha=1.3, learning_time_s=0.3, tau_a_s=0.2)
    t = np.arange(2500) * params.dt
    model = np.column_stack([2 * np.sin(2 * np.pi * t), np.cos(2 * np.pi * 0.5 * t)])
    measured = model * 1.1 + 0.05 + np.column_stack([bump(2500, 1500, 80, 0.3),
                                                     bump(2500, 600, 80, 0.2)])
    req = t > 0.1
    trace = VirtualCollisionSensor(params).run(measured, model, req)
    assert np.ptp(trace.coll_bias) > 0.1 and np.ptp(trace.model_error) > 0.1
    np.testing.assert_allclose(trace.threshold, 1.3 * (trace.model_error + trace.coll_bias),
                               rtol=1e-15)


def test_eq12_eq13_coll_ident_learns_the_peak_of_residue_minus_model_error():
    params = SensorParams(startup_hold_s=0.0, n_joints=1, ts_steady_s=100.0, coll_bias0=1.0)
    n = 300
    model = np.zeros(n)
    measured = 0.1 + bump(n, 50, 60, 0.4) + bump(n, 180, 60, 0.25)
    sensor, trace = run1(params, measured, model)
    r = np.abs(expected_residue(params, measured, model))
    m_err = r[0]
    # eq. (13) fires when |R| > S_Ident = m_err + Coll_Ident: Coll_Ident follows the peak
    coll_ident = np.maximum.accumulate(np.maximum(r - m_err, 0.0))
    s_ident_expected = m_err + np.concatenate(([0.0], coll_ident[:-1]))     # eq. (12)
    np.testing.assert_allclose(trace.threshold_ident[:, 0], s_ident_expected, rtol=1e-12,
                               atol=1e-15)
    assert sensor.coll_ident[0] == pytest.approx(r.max() - m_err, rel=1e-12)
    assert not trace.collision_any.any()
    # Remark 3: the sensitivity in the main test stays Coll_bias0 all along
    assert np.all(trace.coll_bias == 1.0)


def test_eq13_runs_in_parallel_with_the_main_test_so_a_flagged_sample_teaches_too():
    """Figures 9 and 12b: the bias estimation block and the collision check run in
    parallel, and eq. (13) fires whenever |R| > S_Ident, flagged or not (a noise
    peak over both thresholds must still teach the sensitivity)."""
    params, measured, model = collision_scenario(alpha=1.1, step_a=2.0)
    sensor, trace = run1(params, measured, model)
    r = np.abs(expected_residue(params, measured, model))
    m_err = r[0]
    assert trace.collision[:, 0].any()
    assert np.argmax(r) in np.flatnonzero(trace.collision[:, 0])   # the peak is flagged
    assert sensor.coll_ident[0] == pytest.approx(np.max(r) - m_err, rel=1e-12)
