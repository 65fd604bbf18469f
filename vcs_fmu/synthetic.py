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


# -- an industrial work cell, for long soaks ----------------------------------------

@dataclasses.dataclass
class WorkCellTrace(SyntheticTrace):
    """A :class:`SyntheticTrace` of :func:`work_cell_currents`, with its program.

    Attributes
    ----------
    cycle_starts_s : (C,) start of each cycle (after its random wait), s.
    move_starts_s : (C, M) start of move m of cycle c, s.
    """

    cycle_starts_s: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    move_starts_s: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0)))


def _smooth_move(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised point-to-point move over n samples: s, ds/du, d2s/du2 for u in [0, 1).

    A trapezoidal velocity with raised-cosine (jerk-limited) ramps of 30 % of
    the move each: the profile of an industrial controller's joint move.
    """
    u = np.arange(n) / n
    ramp = 0.3
    v = np.ones(n)
    up = u < ramp
    dn = u > 1 - ramp
    v[up] = 0.5 * (1 - np.cos(np.pi * u[up] / ramp))
    v[dn] = 0.5 * (1 - np.cos(np.pi * (1 - u[dn]) / ramp))
    v /= v.mean()                          # integral over u in [0, 1) is 1
    s = np.concatenate(([0.0], np.cumsum(v[:-1]))) / n
    a = np.gradient(v, 1.0 / n)
    return s, v, a


def work_cell_currents(duration_s: float = 3600.0, n_joints: int = 6, dt: float = 0.001,
                       noise_rms_a: float = 0.05, quantum_a: float = 0.005,
                       lag_s: float = 0.002, seed: int = 7) -> WorkCellTrace:
    """An hour (by default) of a pick-and-place cell: cyclic, with random waits.

    Each cycle waits a random time for its part (0.2 to 3 s, the conveyor),
    then runs six joint moves (approach, down, up, transfer, down, up-and-back)
    with dwells (0.15 to 0.4 s, gripper open/close) between them; the transfer
    goes one way and the return the other, so every joint reverses. The model
    current is a rigid one-link model per joint: inertia, viscous and Coulomb
    friction, gravity. The measured current comes from a robot that differs
    from the model: inertia +8 %, gravity +4 %, Coulomb friction +15 % and a
    viscous friction that warms up (starts 30 % high, decays with a 15-minute
    time constant), through a current loop with a first-order lag, with white
    sensor noise and quantisation. Nothing here is tuned to the sensor: the
    numbers are those of a 12 kg class arm's drives (currents of a few A).

    Parameters
    ----------
    duration_s, n_joints, dt
        Length and size of the trace.
    noise_rms_a : float
        Current-sensor noise, A rms (default 0.05).
    quantum_a : float
        Current-sensor resolution, A (default 0.005).
    lag_s : float
        Time constant of the current loop, s.
    seed : int
        Seed of the poses, the per-joint dynamics, the waits and the noise.

    Returns
    -------
    WorkCellTrace
    """
    rng = np.random.default_rng(seed)
    T = int(round(duration_s / dt))
    n_moves = 6
    # six poses per joint, rad, around a home pose; move m goes pose m -> pose m+1
    home = rng.uniform(-0.5, 0.5, n_joints)
    poses = home + rng.uniform(-0.5, 0.5, (n_moves, n_joints))
    durations = rng.uniform(0.8, 1.6, n_moves)          # s per move
    inertia = rng.uniform(0.15, 0.6, n_joints)          # A per rad/s^2
    viscous = rng.uniform(0.5, 1.5, n_joints)           # A per rad/s
    coulomb = rng.uniform(0.2, 0.5, n_joints)           # A
    gravity = rng.uniform(0.0, 4.0, n_joints) * (np.arange(n_joints) % 3 != 0)
    q = np.empty((T, n_joints))
    qd = np.empty((T, n_joints))
    qdd = np.empty((T, n_joints))
    cycle_starts = []
    move_starts = []
    k = 0
    pose = poses[-1].copy()

    def hold(k0, n_s, p):
        k1 = min(T, k0 + n_s)
        q[k0:k1] = p
        qd[k0:k1] = 0.0
        qdd[k0:k1] = 0.0
        return k1

    while k < T:
        k = hold(k, int(rng.uniform(0.2, 3.0) / dt), pose)
        if k >= T:
            break
        cycle_starts.append(k * dt)
        starts = []
        for m in range(n_moves):
            starts.append(k * dt)
            target = poses[m]
            n_s = int(round(durations[m] / dt))
            s, v, a = _smooth_move(n_s)
            d = target - pose
            k1 = min(T, k + n_s)
            m_n = k1 - k
            tm = durations[m]
            q[k:k1] = pose + s[:m_n, None] * d
            qd[k:k1] = (v[:m_n, None] / tm) * d
            qdd[k:k1] = (a[:m_n, None] / tm ** 2) * d
            k = k1
            pose = target.copy()
            if k >= T:
                break
            k = hold(k, int(rng.uniform(0.15, 0.4) / dt), pose)
            if k >= T:
                break
        move_starts.append(starts + [np.nan] * (n_moves - len(starts)))
    t = np.arange(T) * dt
    eps = 0.02                                           # rad/s, Coulomb smoothing
    model = (inertia * qdd + viscous * qd + coulomb * np.tanh(qd / eps)
             + gravity * np.cos(q))
    warm = 1.0 + 0.3 * np.exp(-t / 900.0)[:, None]
    true = (1.08 * inertia * qdd + warm * viscous * qd + 1.15 * coulomb * np.tanh(qd / eps)
            + 1.04 * gravity * np.cos(q))
    a_lag = np.exp(-dt / lag_s)
    lagged = signal.lfilter([1 - a_lag], [1, -a_lag], true, axis=0,
                            zi=np.outer([a_lag], true[0]))[0]
    measured = lagged + noise_rms_a * rng.standard_normal((T, n_joints))
    if quantum_a > 0:
        measured = np.round(measured / quantum_a) * quantum_a
    period = float(np.mean(np.diff(cycle_starts))) if len(cycle_starts) > 1 else duration_s
    return WorkCellTrace(t, measured, model, period, cycle_starts_s=np.array(cycle_starts),
                         move_starts_s=np.array(move_starts, dtype=float))
