"""Gain margins of the joint loops: what the two numbers mean, checked on the closed loop."""

from __future__ import annotations

import json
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


def _controller(**kw):
    from types import SimpleNamespace

    base = dict(bandwidth_hz=8.0, damping=0.9, integral_ratio=0.2, kp_a_rad=None,
                ki_a_rad_s=None, kd_a_s_rad=None)
    return SimpleNamespace(**{**base, **kw})


def test_designs_are_stored_once_and_read_back_to_the_bit(tmp_path, monkeypatch):
    """The first design of an arm is computed and stored in $VCS_CACHE/designs; the same
    inputs again give equal designs without designing (design_joint is not called); a
    changed input (one joint's inertia, a controller setting) is designed anew."""
    from drake_plant.plant import control_design as cd

    monkeypatch.setenv("VCS_CACHE", str(tmp_path))
    args = ([94.5, 40.0, 1.7], [30.0, 20.0, 2.0], [60.0, 45.0, 3.0], 300.0, 1e-3)
    first = cd.design_all(*args, _controller(), 3, "test:")
    assert len(list((tmp_path / "designs").glob("*.json"))) == 1
    calls = []
    real = cd.design_joint
    monkeypatch.setattr(cd, "design_joint", lambda *a: calls.append(a) or real(*a))
    assert cd.design_all(*args, _controller(), 3, "test:") == first
    assert calls == []
    other = cd.design_all([94.5, 40.0, 1.7000001], *args[1:], _controller(), 3, "test:")
    assert len(calls) == 3 and other[2] != first[2] and other[:2] == first[:2]
    calls.clear()
    faster = cd.design_all(*args, _controller(bandwidth_hz=9.0), 3, "test:")
    assert len(calls) == 3 and faster[0].kp_a_rad > first[0].kp_a_rad
    assert len(list((tmp_path / "designs").glob("*.json"))) == 3


def test_an_unreadable_stored_design_is_designed_anew(tmp_path, monkeypatch):
    from drake_plant.plant import control_design as cd

    monkeypatch.setenv("VCS_CACHE", str(tmp_path))
    args = ([94.5], [30.0], [60.0], 300.0, 1e-3, _controller(), 1, "test:")
    first = cd.design_all(*args)
    (stored,) = (tmp_path / "designs").glob("*.json")
    stored.write_text("{not json")
    assert cd.design_all(*args) == first
    assert json.loads(stored.read_text())[0]["kp_a_rad"] == first[0].kp_a_rad
