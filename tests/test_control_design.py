"""Gain margins of the joint loops: what the two numbers mean, checked on the closed loop."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from drake_plant.plant.control_design import design_joint, gain_margins_db, joint_loop

#: An NS12-class axis (J, b, K_I) and the drive defaults: 300 Hz current loop, 1 ms period.
AXIS = dict(inertia=94.5, viscous=30.0, torque_constant=60.0, current_bw_hz=300.0, dt=1e-3)


def _closed_loop_stable(L, k: float) -> bool:
    return bool(np.all(control.feedback(k * L, 1).poles().real < 0))


def _default_loop():
    d = design_joint(**AXIS)
    L = joint_loop(AXIS["inertia"], AXIS["viscous"], AXIS["torque_constant"],
                   AXIS["current_bw_hz"], AXIS["dt"], d.kp_a_rad, d.ki_a_rad_s, d.kd_a_s_rad)
    return d, L


def test_design_reports_the_upper_gain_margin_positive_and_the_reduction_margin_negative():
    d, L = _default_loop()
    assert (d.gain_margin_db, d.gain_reduction_margin_db) == gain_margins_db(L)
    assert 10.0 < d.gain_margin_db < 30.0            # about +20 dB
    assert -30.0 < d.gain_reduction_margin_db < -10.0   # about -19 dB: conditionally stable
    assert _closed_loop_stable(L, 1.0)


@pytest.mark.parametrize("which", ["gain_margin_db", "gain_reduction_margin_db"])
def test_each_gain_margin_is_where_the_closed_loop_turns_unstable(which):
    d, L = _default_loop()
    k = 10 ** (getattr(d, which) / 20)               # the gain factor at the margin
    inside, outside = (0.98, 1.02) if k > 1 else (1.02, 0.98)
    assert _closed_loop_stable(L, k * inside)
    assert not _closed_loop_stable(L, k * outside)


def test_a_loop_without_a_low_phase_crossover_has_no_reduction_margin():
    s = control.tf("s")
    L = 10.0 / (s * (0.1 * s + 1) * (0.01 * s + 1))   # type 1: phase never below -90 at low w
    upper, lower = gain_margins_db(L)
    assert lower == -math.inf
    # K / (s (t1 s + 1)(t2 s + 1)): phase -180 deg at 1/sqrt(t1 t2), gm = (t1 + t2) / (K t1 t2)
    assert upper == pytest.approx(20 * math.log10((0.1 + 0.01) / (10.0 * 0.1 * 0.01)), abs=0.01)
