"""Synthetic current traces for tests, demos and benchmarks.

A cyclic point-to-point program per joint gives a smooth I_DM (inertia,
viscous friction and gravity of a one-link model); the "measured" current is
I_DM through a lagging current loop, plus a gain error, a small offset and
sensor noise, so its model error grows with |dI_DM/dt| as on a real arm
(Section 3.1 of the paper). A collision is a current rise on chosen joints.
None of this is physics of a particular robot: the Drake testbed
(``drake_plant``) is for that.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import signal

__all__ = [
    "SyntheticTrace",
    "cyclic_currents",
    "inject_collision",
]


@dataclasses.dataclass
class SyntheticTrace:
    """Currents of a synthetic run.

    Attributes
    ----------
    time : (T,) s.
    measured_current, model_current : (T, n) A.
    cycle_period_s : period of the cyclic program, s.
    collision_onset_s : onset of the injected collision, s (None without one).
    collision_joints : 0-based joints the collision acts on.
    """

    time: np.ndarray
    measured_current: np.ndarray
    model_current: np.ndarray
    cycle_period_s: float
    collision_onset_s: float | None = None
    collision_joints: tuple[int, ...] = ()


def _move_profile(n: int, dt: float, q0: float, q1: float):
    """Position, velocity, acceleration over one cycle of n samples.

    Two moves per cycle, q0 -> q1 and back, each 40 % of the cycle: a smooth
    (raised-cosine) acceleration ramp, a constant-velocity cruise, a ramp down
    (25 %, 50 %, 25 % of the move), then a dwell of 10 % of the cycle.
    """
    half = n // 2
    m = int(0.4 * n)
    ramp = m // 4
    v = np.ones(m)
    up = 0.5 * (1 - np.cos(np.pi * np.arange(ramp) / ramp))
    v[:ramp] = up
    v[m - ramp:] = up[::-1]
    v *= (q1 - q0) / (v.sum() * dt)
    qd = np.zeros(n)
    qd[:m] = v
    qd[half:half + m] = -v
    q = q0 + np.concatenate(([0.0], np.cumsum(qd[:-1]) * dt))
    qdd = np.gradient(qd, dt)
    return q, qd, qdd


def cyclic_currents(n_joints: int = 6, cycles: int = 10, dt: float = 0.001,
                    period_s: float = 2.0, noise_rms_a: float = 0.02,
                    lag_s: float = 0.003, gain_error: float = 0.05,
                    seed: int = 0) -> SyntheticTrace:
    """A cyclic collision-free trace.

    Parameters
    ----------
    n_joints, cycles, dt, period_s
        Size of the trace: ``cycles * period_s / dt`` samples.
    noise_rms_a : float
        Current-sensor noise, A rms.
    lag_s : float
        Time constant of the current loop (first-order lag), s.
    gain_error : float
        Relative error of the model's inertia and gravity terms.
    seed : int
        Seed of the noise and of the per-joint program.

    Returns
    -------
    SyntheticTrace
    """
    rng = np.random.default_rng(seed)
    n_cycle = int(round(period_s / dt))
    T = cycles * n_cycle
    t = np.arange(T) * dt
    model = np.empty((T, n_joints))
    true = np.empty((T, n_joints))
    for i in range(n_joints):
        q0 = rng.uniform(-1.0, 0.0)
        q1 = q0 + rng.uniform(0.5, 1.5)
        inertia = rng.uniform(0.2, 1.0)      # A per rad/s^2
        viscous = rng.uniform(0.5, 2.0)      # A per rad/s
        gravity = rng.uniform(0.0, 6.0)      # A
        q, qd, qdd = (np.tile(v, cycles) for v in _move_profile(n_cycle, dt, q0, q1))
        model[:, i] = inertia * qdd + viscous * qd + gravity * np.cos(q)
        true[:, i] = ((1 + gain_error) * inertia * qdd + viscous * qd
                      + (1 + gain_error) * gravity * np.cos(q) + 0.05)
    # the current loop lags: first order, discretised exactly (zero-order hold)
    a = np.exp(-dt / lag_s)
    lagged = signal.lfilter([1 - a], [1, -a], true, axis=0, zi=np.outer([a], true[0]))[0]
    measured = lagged + noise_rms_a * rng.standard_normal((T, n_joints))
    return SyntheticTrace(t, measured, model, period_s)


def inject_collision(trace: SyntheticTrace, onset_s: float, joints=(1,),
                     rise_a_per_s: float = 60.0, peak_a: float = 4.0) -> SyntheticTrace:
    """Add a collision: from ``onset_s`` the measured current of ``joints``
    rises at ``rise_a_per_s`` up to ``peak_a`` (a compliant obstacle being
    pushed), the model current unchanged. Returns a new trace."""
    meas = trace.measured_current.copy()
    dt_rel = np.clip(trace.time - onset_s, 0.0, None)
    bump = np.minimum(rise_a_per_s * dt_rel, peak_a)
    for j in joints:
        meas[:, j] += bump
    return dataclasses.replace(trace, measured_current=meas, collision_onset_s=onset_s,
                               collision_joints=tuple(joints))
