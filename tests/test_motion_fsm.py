"""The per-joint motion FSM (Sections 3.2, 3.2.1): one test per row of the table.

The rows of the transition table in the docstring of ``vcs_fmu/sensor.py`` are
tested on crafted current patterns whose filtered derivatives are computed
here (``tests/support/reference.py``). The noise statistics are frozen
(``noise_tau_s`` = 1e9 s) so that mu = 0 and sigma = ``noise_floor`` = 0.5 A/s:
the noise limits are +/- 1.5 A/s and the impulse limits +/- 6 A/s. Each edge
is reached from several previous states, and on every sample of every
pattern the sensor's state must be that of the table.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.reference import (
    ROW_STATE,
    backward_derivatives,
    expected_residue,
    lowpass,
    piecewise_ramp,
    reference_motion_rows,
    reference_motion_states,
)

from vcs_fmu.params import SensorParams
from vcs_fmu.sensor import JointState, VirtualCollisionSensor
from vcs_fmu.sensor_state import STAT_START_SAMPLES

N = 800
DT = 0.001
FROZEN = dict(n_joints=1, dt=DT, noise_tau_s=1e9, noise_floor=0.5)

STEADY, MOVING, REVERSING, REVERSING_DM, IMPULSE = (
    JointState.STEADY, JointState.MOVING, JointState.REVERSING, JointState.REVERSING_DM,
    JointState.IMPULSE)


def ramp(slopes, start_value=0.0, n=N):
    return piecewise_ramp(n, DT, slopes, start_value)


def step_at(k, height, n=N):
    return np.where(np.arange(n) >= k, height, 0.0)


def joint_states(params, measured, model):
    trace = VirtualCollisionSensor(params).run(measured[:, None], model[:, None])
    return trace.joint_state[:, 0].astype(int)


# Each pattern: (target row, previous state, measured, model, parameter overrides).
# "lead"/"lag": the measured ramp starts 10 ms before/after the model's, so that
# the current that changed trend last is known.
PATTERNS = {
    # row 1: |dI_DM/dt| and |d2I_DM/dt2| small -> steady, whatever I does
    "steady_from_moving": (1, MOVING, ramp([(90, 2.0), (390, 0.0)]) + 0.3,
                           ramp([(100, 2.0), (400, 0.0)]), {}),
    "steady_from_reversing": (1, REVERSING, ramp([(110, 2.0)]) + 0.3,
                              ramp([(100, 2.0), (400, 0.0)]), {}),
    "steady_from_reversing_dm": (1, REVERSING_DM, ramp([(90, 2.0)]) + 0.3,
                                 ramp([(100, 2.0), (400, 0.0)]), {}),
    "steady_from_impulse": (1, IMPULSE, ramp([(100, 2.0), (400, 0.0)]) + step_at(420, 1.0),
                            ramp([(100, 2.0), (400, 0.0)]), {}),
    # row 2: |e - mu| above the impulse limits
    "impulse_from_steady": (2, STEADY, ramp([(100, 20.0)]) + step_at(100, 2.0),
                            ramp([(100, 20.0)]), {}),
    "impulse_from_moving": (2, MOVING, ramp([(90, 2.0)]) + step_at(300, 1.0),
                            ramp([(100, 2.0)]), {}),
    "impulse_from_reversing": (2, REVERSING, ramp([(110, 2.0), (300, -2.0)]) + step_at(450, -1.0),
                               ramp([(100, 2.0)]), {}),
    # row 3: |e - mu| within the noise limits (Figure 8a)
    "moving_small_error_from_steady": (3, STEADY, ramp([(90, 2.0)]), ramp([(100, 2.0)]), {}),
    # impulse limits a hair above the noise limits: the decaying error leaves both at once
    "moving_small_error_from_impulse": (3, IMPULSE, ramp([(90, 2.0)]) + step_at(300, 1.0),
                                        ramp([(100, 2.0)]), {"impulse_k": 3.0001}),
    "moving_small_error_from_reversing": (3, REVERSING, ramp([(110, 2.0), (300, -2.0), (450, 2.0)]),
                                          ramp([(100, 2.0)]), {}),
    "moving_small_error_from_reversing_dm": (3, REVERSING_DM, ramp([(90, 2.0)]),
                                             ramp([(100, 2.0), (300, -2.0), (450, 2.0)]), {}),
    # row 4: both derivatives outside the limits with the same sign (Figure 8b)
    "moving_same_sign_from_steady": (4, STEADY, step_at(300, 2.5), step_at(300, 1.0), {}),
    "moving_same_sign_from_impulse": (4, IMPULSE, ramp([(100, 4.0)]) + step_at(400, 1.0),
                                      ramp([(100, 2.0)]), {}),
    "moving_same_sign_from_reversing": (4, REVERSING, ramp([(110, 1.6), (300, -4.0)]),
                                        ramp([(100, 1.6), (500, -1.8)]), {"impulse_k": 20.0}),
    # row 5: otherwise, and the measured current changed trend last (Figure 8d)
    "reversing_from_moving": (5, MOVING, ramp([(110, 2.0), (300, -2.0)]), ramp([(100, 2.0)]), {}),
    "reversing_from_steady": (5, STEADY, ramp([(100, -2.0)]), ramp([(300, 2.0)]), {}),
    "reversing_from_impulse": (5, IMPULSE, ramp([(110, 2.0)]) + step_at(300, -1.0),
                               ramp([(100, 2.0)]), {}),
    # row 6: otherwise, and I_DM changed trend last (or neither yet)
    "reversing_dm_from_moving": (6, MOVING, ramp([(90, 2.0)]), ramp([(100, 2.0), (300, -2.0)]), {}),
    "reversing_dm_from_reversing": (6, REVERSING, ramp([(110, 2.0)]),
                                    ramp([(100, 2.0), (300, -2.0)]), {}),
    # (reversing_dm straight from steady before any trend is no edge any more: steady
    # is left for moving, Section 3.2)
}


def check_edge(name):
    row, previous, measured, model, overrides = PATTERNS[name]
    params = SensorParams(startup_hold_s=0.0, **FROZEN, **overrides)
    rows = reference_motion_rows(params, measured, model)
    expected = reference_motion_states(params, measured, model)
    states = joint_states(params, measured, model)
    np.testing.assert_array_equal(states, expected)
    if previous == STEADY and row != 1:
        # Section 3.2: the steady state is left for the moving state, and the row
        # decides from there
        exits = [k for k in range(1, N) if states[k - 1] == STEADY and states[k] != STEADY]
        assert exits and all(states[k] == MOVING for k in exits)
        previous = MOVING
    edges = [k for k in range(1, N) if states[k - 1] == previous and rows[k] == row
             and states[k] == ROW_STATE[row]]
    assert edges, f"pattern {name} never takes row {row} from {previous.name}"


def names_of_row(row):
    return [n for n, v in PATTERNS.items() if v[0] == row]


@pytest.mark.parametrize("name", names_of_row(1))
def test_row1_steady_when_model_current_derivatives_are_small(name):
    check_edge(name)


@pytest.mark.parametrize("name", names_of_row(2))
def test_row2_impulse_when_derivative_error_exceeds_impulse_limits(name):
    check_edge(name)


@pytest.mark.parametrize("name", names_of_row(3))
def test_row3_moving_when_derivative_error_is_within_noise_limits(name):
    check_edge(name)


@pytest.mark.parametrize("name", names_of_row(4))
def test_row4_moving_when_both_derivatives_are_outside_limits_with_same_sign(name):
    check_edge(name)


@pytest.mark.parametrize("name", names_of_row(5))
def test_row5_reversing_when_measured_current_changed_trend_last(name):
    check_edge(name)


@pytest.mark.parametrize("name", names_of_row(6))
def test_row6_reversing_dm_when_model_current_changed_trend_last(name):
    check_edge(name)


def test_first_sample_is_steady():
    params = SensorParams(startup_hold_s=0.0, **FROZEN)
    states = joint_states(params, ramp([(0, 50.0)]) + 3.0, ramp([(0, -50.0)]))
    assert states[0] == STEADY
    assert states[5] != STEADY


def test_steady_ignores_the_measured_current():
    """Row 1 looks at I_DM only: steps, noise and ramps of I do not leave steady."""
    params = SensorParams(startup_hold_s=0.0, **FROZEN)
    rng = np.random.default_rng(3)
    measured = step_at(200, 3.0) - ramp([(400, 20.0)]) + 0.2 * rng.standard_normal(N)
    states = joint_states(params, measured, np.full(N, 1.5))
    assert np.all(states == STEADY)


def test_steady_rate_limit_is_per_joint():
    params = SensorParams(startup_hold_s=0.0,
                          n_joints=2, noise_tau_s=1e9, steady_rate_limit=[0.5, 2.0],
                          steady_entry_ratio=1.0)
    model = ramp([(50, 1.0)], n=600)                       # 1 A/s, gentle: d2/dt2 < 50 A/s^2
    trace = VirtualCollisionSensor(params).run(np.column_stack([model, model]),
                                               np.column_stack([model, model]))
    late = trace.joint_state[300:]
    assert np.all(late[:, 0] != STEADY)                    # 1 A/s above the 0.5 A/s limit
    assert np.all(late[:, 1] == STEADY)                    # and below 2 A/s
    d_m, dd_m = backward_derivatives(lowpass(params, model), DT)
    assert np.max(np.abs(dd_m)) < 50.0 and d_m[300:].min() > 0.99


def test_steady_accel_limit_leaves_steady_on_a_fast_small_oscillation():
    params = SensorParams(startup_hold_s=0.0, **FROZEN)
    t = np.arange(N) * DT
    slow = 0.004 * np.sin(2 * np.pi * 10.0 * t)            # d2/dt2 ~ 15 A/s^2 < 50
    # filtered: d2/dt2 ~ 85 A/s^2 > 50, then dying out from 0.4 s (below 25 A/s^2)
    envelope = np.where(t < 0.4, 1.0, np.exp(-(t - 0.4) / 0.05))
    fast = 0.0135 * envelope * np.sin(2 * np.pi * 15.0 * t)
    assert np.all(joint_states(params, slow, slow) == STEADY)
    d_m, dd_m = backward_derivatives(lowpass(params, fast), DT)
    states = joint_states(params, fast, fast)
    assert (states != STEADY).any() and np.all(np.abs(d_m) < 1.0)
    exits = np.flatnonzero((states[:-1] == STEADY) & (states[1:] != STEADY)) + 1
    entries = np.flatnonzero((states[:-1] != STEADY) & (states[1:] == STEADY)) + 1
    assert exits.size and entries.size
    assert np.all(np.abs(dd_m[exits]) > 50.0)              # left past the limit
    assert np.all(np.abs(dd_m[entries]) <= 0.5 * 50.0)     # entered within the hysteresis


# -- the noise statistics ---------------------------------------------------------
@pytest.mark.parametrize("reversal", [REVERSING, REVERSING_DM], ids=lambda s: s.name.lower())
def test_noise_statistics_learn_on_steady_and_moving_only(reversal):
    """mu and var of e follow the EWMA on steady/moving samples and hold otherwise.

    Each sample enters clipped to the noise limits (+/- noise_k sigma, sigma
    floored), and none whose residue is over the threshold."""
    tau = 0.05
    params = SensorParams(startup_hold_s=0.0, n_joints=1, dt=DT, noise_tau_s=tau, noise_floor=0.5)
    rng = np.random.default_rng(7)
    noise = 0.002 * rng.standard_normal(N)
    reversing = [(100, 2.0), (300, -2.0), (400, 2.0), (600, 0.0)]
    if reversal == REVERSING:                    # the measured current reverses
        model = ramp([(100, 2.0), (600, 0.0)])
        measured = ramp([(10 + k, v) for k, v in reversing]) + step_at(500, 1.0) + noise
    else:                                        # I_DM reverses, the measured current not
        model = ramp(reversing)
        measured = ramp([(90, 2.0), (600, 0.0)]) + step_at(500, 1.0) + noise
    e = (backward_derivatives(lowpass(params, measured), DT)[0]
         - backward_derivatives(lowpass(params, model), DT)[0])
    a_n = DT / tau
    sensor = VirtualCollisionSensor(params)
    mu = var = 0.0                       # the EWMA written out here
    held = (0.0, 0.0)                    # the sensor's values after the previous sample
    seen = {int(s): 0 for s in JointState}
    clipped = n_stat = 0
    for k in range(N):
        out = sensor.step([measured[k]], [model[k]])
        state = int(out.joint_state[0])
        joint = sensor.get_state().joints[0]
        now = (joint.mu, joint.var)
        seen[state] += 1
        if state in (STEADY, MOVING) and abs(out.residue[0]) <= out.threshold[0]:
            band = params.noise_k * max(math.sqrt(var), params.noise_floor[0])
            dev = e[k] - mu
            clipped += abs(dev) > band
            dev = min(max(dev, -band), band)
            n_stat += 1
            w = max(a_n, 1.0 / n_stat) if n_stat <= STAT_START_SAMPLES else a_n
            mu, var = mu + w * dev, var + w * (dev * dev - var)
            assert joint.mu == pytest.approx(mu, abs=1e-9)
            assert joint.var == pytest.approx(var, rel=1e-6, abs=1e-9)
        else:
            assert now == held, f"sample {k} ({JointState(state).name}) changed the statistics"
        held = now
    assert seen[reversal] > 50 and seen[IMPULSE] > 10 and seen[MOVING] > 100
    assert var > 0.0 and clipped > 0


# -- collision test: skipped in moving, run in every other state -------------------
def residue_then_motion(variant, n=2400):
    """Zero residue while moving for 1.2 s (the eq. 10/11 buffers fill with zeros),
    a 5 A residue while steady, then a motion that enters ``variant``.

    With delta = 1 and a long buffer, m_err right after the steady phase is far
    below the 5 A residue: |R| > S_coll for a while in whatever state follows.
    """
    moving_first = [(100, 2.0), (1300, 0.0)]
    if variant == "moving_late":     # a residue rising with the motion (Figure 8b)
        offset = piecewise_ramp(n, DT, [(2000, 5.0)])
    else:
        offset = step_at(1500, 5.0, n)
    if variant in ("moving", "moving_late"):
        model = piecewise_ramp(n, DT, moving_first + [(2000, 2.0)])
        measured = model + offset
    elif variant == "impulse":
        model = piecewise_ramp(n, DT, moving_first + [(2000, 20.0)])
        measured = model + offset + step_at(2000, 2.0, n)
    elif variant == "reversing":
        model = piecewise_ramp(n, DT, moving_first + [(2000, 2.0)])
        measured = piecewise_ramp(n, DT, moving_first + [(1950, -2.0)]) + offset
    else:
        model = piecewise_ramp(n, DT, moving_first + [(2000, -2.0)])
        measured = piecewise_ramp(n, DT, moving_first + [(1950, 2.0)]) + offset
    params = SensorParams(startup_hold_s=0.0,
                          n_joints=1, dt=DT, delta=1.0, us_buffer_len=1000, coll_bias0=0.1,
                          noise_tau_s=1e9, noise_floor=0.5)
    trace = VirtualCollisionSensor(params).run(measured[:, None], model[:, None])
    return params, measured, model, trace


def test_collision_test_is_skipped_in_moving_even_with_a_huge_residue():
    params, measured, model, trace = residue_then_motion("moving")
    state = trace.joint_state[:, 0]
    r = np.abs(expected_residue(params, measured, model))
    above = r > trace.threshold[:, 0]
    in_moving = state == MOVING
    assert np.count_nonzero(above[2000:] & in_moving[2000:]) >= 20   # 5 A over a ~1.6 A threshold
    assert r[2010] > 4.9 and trace.threshold[2010, 0] < 2.0
    assert not trace.collision[in_moving, 0].any()


@pytest.mark.parametrize("state", [STEADY, IMPULSE, REVERSING, REVERSING_DM],
                         ids=lambda s: s.name.lower())
def test_collision_test_runs_in_every_state_but_moving(state):
    variant = {STEADY: "moving", IMPULSE: "impulse", REVERSING: "reversing",
               REVERSING_DM: "reversing_dm"}[state]
    params, measured, model, trace = residue_then_motion(variant)
    states = trace.joint_state[:, 0]
    r = np.abs(expected_residue(params, measured, model))
    above = r > trace.threshold[:, 0]
    np.testing.assert_array_equal(states, reference_motion_states(params, measured, model))
    here = states == state
    assert np.count_nonzero(here & above) >= 10
    np.testing.assert_array_equal(trace.collision[here, 0], above[here])
    # everywhere: eq. (3) outside moving, false in moving
    np.testing.assert_array_equal(trace.collision[:, 0], above & (states != MOVING))


def test_moving_samples_do_not_teach_coll_ident():
    """The bias block runs where the collision test runs: not in moving."""
    params, measured, model, trace = residue_then_motion("moving_late")
    states = trace.joint_state[:, 0]
    r = np.abs(trace.residue[:, 0])
    # the residue rises 5 A while moving, far over S_Ident before the rise: a tested
    # state would learn it (eq. 13)
    assert r[2050:].max() > trace.threshold_ident[2049, 0] + 1.5
    assert np.all(states[2050:] == MOVING)
    before = VirtualCollisionSensor(params)
    before.run(measured[:2050, None], model[:2050, None])
    whole = VirtualCollisionSensor(params)
    whole.run(measured[:, None], model[:, None])
    assert whole.coll_ident[0] == before.coll_ident[0]
