"""Shared helpers of the sensor tests: the expected values, computed independently.

Nothing here calls the sensor. The filter output is that of
:func:`scipy.signal.sosfilt` on the sensor's own design
(:func:`vcs_fmu.sensor.design_lowpass`, whose frequency response is tested in
``test_sensor_equations.py``) started at steady state, and the derivatives are
the backward differences of the specification (step 1 of the module docstring
of ``vcs_fmu/sensor.py``).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from vcs_fmu.params import SensorParams
from vcs_fmu.sensor import design_lowpass


def lowpass(params: SensorParams, x) -> np.ndarray:
    """The sensor's low-pass applied to ``x`` (T,) or (T, n), started at steady state."""
    sos = design_lowpass(params)
    x = np.asarray(x, dtype=float)
    zi = signal.sosfilt_zi(sos)                      # (sections, 2), unit step
    if x.ndim == 1:
        return signal.sosfilt(sos, x, zi=zi * x[0])[0]
    zi_n = zi[:, :, None] * x[0][None, None, :]      # (sections, 2, n)
    return signal.sosfilt(sos, x, axis=0, zi=zi_n)[0]


def backward_derivatives(y, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """dy/dt and d2y/dt2 by backward differences, both 0 on the first sample."""
    y = np.asarray(y, dtype=float)
    d = np.diff(y, axis=0, prepend=y[:1]) / dt
    dd = np.diff(d, axis=0, prepend=np.zeros_like(d[:1])) / dt
    return d, dd


def expected_residue(params: SensorParams, measured, model) -> np.ndarray:
    """R of eq. (1): both currents through the same low-pass, then subtracted."""
    return lowpass(params, measured) - lowpass(params, model)


def bump(n_samples: int, start: int, width: int, height: float) -> np.ndarray:
    """A raised-cosine pulse of ``height`` over ``width`` samples from ``start``."""
    x = np.zeros(n_samples)
    k = np.arange(width)
    x[start:start + width] = height * 0.5 * (1.0 - np.cos(2.0 * np.pi * k / width))
    return x


def piecewise_ramp(n_samples: int, dt: float, slopes, start_value: float = 0.0) -> np.ndarray:
    """A continuous piecewise-linear signal.

    ``slopes`` is a list of ``(first_sample, slope_a_per_s)``; each slope holds
    until the next entry (slope 0 before the first).
    """
    rate = np.zeros(n_samples)
    for k0, slope in slopes:
        rate[k0:] = slope
    return start_value + np.concatenate(([0.0], np.cumsum(rate[1:]) * dt))


#: State of each row of the transition table (JointState values).
ROW_STATE = {1: 0, 2: 4, 3: 1, 4: 1, 5: 2, 6: 3}


def reference_motion_rows(params: SensorParams, measured, model, joint: int = 0,
                          steady_scale: float = 1.0) -> np.ndarray:
    """The row of the motion-FSM table that decides each sample, frozen statistics.

    For tests whose ``noise_tau_s`` is so long that mu stays 0 and sigma stays
    at ``noise_floor``: the limits are then the constants noise_k * floor and
    impulse_k * floor, and the rows of the table are evaluated in their order
    on the derivatives of the filtered currents.
    """
    d_i, _ = backward_derivatives(lowpass(params, measured), params.dt)
    d_m, dd_m = backward_derivatives(lowpass(params, model), params.dt)
    sigma = params.noise_floor[joint]
    band = params.noise_k * sigma
    impulse = params.impulse_k * sigma
    rate_lim = steady_scale * params.steady_rate_limit[joint]
    accel_lim = steady_scale * params.steady_accel_limit[joint]
    trend_i = trend_m = 0
    i_changed_last = False
    rows = np.empty(len(d_i), dtype=int)
    for k, (a, b, c) in enumerate(zip(d_i, d_m, dd_m, strict=True)):
        s_i = int(np.sign(a)) if abs(a) > band else 0
        s_m = int(np.sign(b)) if abs(b) > band else 0
        if s_m != 0 and s_m != trend_m:
            trend_m, i_changed_last = s_m, False
        if s_i != 0 and s_i != trend_i:
            trend_i, i_changed_last = s_i, True
        e = a - b
        if abs(b) <= rate_lim and abs(c) <= accel_lim:
            rows[k] = 1                         # steady
        elif abs(e) > impulse:
            rows[k] = 2                         # impulse
        elif abs(e) <= band:
            rows[k] = 3                         # moving, small error
        elif s_i != 0 and s_i == s_m:
            rows[k] = 4                         # moving, same sign
        elif i_changed_last:
            rows[k] = 5                         # reversing
        else:
            rows[k] = 6                         # reversing_dm
    return rows


def reference_motion_states(params: SensorParams, measured, model, joint: int = 0) -> np.ndarray:
    """The states of the motion-FSM graph, frozen statistics (as :func:`reference_motion_rows`).

    The rows of the table decide the state, but: the steady state is left only
    for moving (Section 3.2), and entered only when |dI_DM/dt| and |d2I_DM/dt2|
    are within ``steady_entry_ratio`` times their limits (hysteresis); and an
    unsafe state (reversing, reversing_dm, impulse) returns to moving only
    after ``unsafe_min_dwell_s`` in the unsafe states.
    """
    ratio = params.steady_entry_ratio
    rows = reference_motion_rows(params, measured, model, joint, steady_scale=ratio)
    d_m, dd_m = backward_derivatives(lowpass(params, model), params.dt)
    rate_lim = params.steady_rate_limit[joint]
    accel_lim = params.steady_accel_limit[joint]
    dwell = int(round(params.unsafe_min_dwell_s / params.dt))
    states = np.empty(len(rows), dtype=int)
    unsafe_n = 0
    for k, row in enumerate(rows):
        prev = states[k - 1] if k else -1
        if prev == 0:
            left = abs(d_m[k]) > rate_lim or abs(dd_m[k]) > accel_lim
            state = 1 if left else 0
        else:
            state = ROW_STATE[row]
            if state == 1 and prev >= 2 and unsafe_n < dwell:
                state = prev
        if state >= 2:
            unsafe_n = unsafe_n + 1 if prev >= 2 else 1
        states[k] = state
    return states
