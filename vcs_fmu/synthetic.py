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
    "program_currents",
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
    moves : (start_s, end_s) of every move (:func:`program_currents` only).
    """

    time: np.ndarray
    measured_current: np.ndarray
    model_current: np.ndarray
    cycle_period_s: float
    collision_onset_s: float | None = None
    collision_joints: tuple[int, ...] = ()
    moves: tuple[tuple[float, float], ...] = ()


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


def _move_shape(n: int, dt: float):
    """Normalised position, velocity, acceleration of one move of n samples.

    A raised-cosine acceleration ramp, a constant-velocity cruise and a ramp
    down (25 %, 50 %, 25 % of the move), from 0 to 1.
    """
    ramp = max(1, n // 4)
    v = np.ones(n)
    up = 0.5 * (1 - np.cos(np.pi * np.arange(ramp) / ramp))
    v[:ramp] = up
    v[n - ramp:] = up[::-1]
    v /= v.sum() * dt
    s = np.concatenate(([0.0], np.cumsum(v[:-1]) * dt))
    a = np.gradient(v, dt)
    return s, v, a


def program_currents(n_joints: int = 6, cycles: int = 10, dt: float = 0.001,
                     moves: int = 4, move_s: tuple[float, float] = (0.5, 1.2),
                     dwell_s: float = 0.3, wait_s: tuple[float, float] = (0.0, 0.0),
                     noise_rms_a: float = 0.03, lag_s: float = 0.003,
                     gain_error: float = 0.05, friction_drift: float = 0.0,
                     drift_tau_s: float = 1200.0, seed: int = 0,
                     program_seed: int | None = None,
                     changed_program_seed: int | None = None,
                     change_after_cycles: int | None = None,
                     start_time_s: float = 0.0) -> SyntheticTrace:
    """A cyclic multi-joint program: moves, dwells, and random waits between cycles.

    Each cycle runs ``moves`` joint moves through a closed tour of poses; in
    each move every joint moves with probability 0.7 (the others hold), with
    a smooth velocity profile (ramp, cruise, ramp), followed by a dwell of
    ``dwell_s``. After the last dwell the robot waits a random time (uniform
    in ``wait_s``: it waits for parts), so the cycle length varies. I_DM is
    the one-link model of each joint (inertia, viscous and Coulomb friction,
    gravity) on the reference; the measured current is the true current
    (gain error on inertia and gravity, friction drifting by
    ``friction_drift`` (relative) with time constant ``drift_tau_s``, as a
    warm-up) through a lagging current loop, plus sensor noise.

    Parameters
    ----------
    n_joints, cycles, dt
        Size of the trace.
    moves : int
        Moves per cycle.
    move_s : (float, float)
        Range of the move durations, s (drawn once per move of the program).
    dwell_s : float
        Dwell after each move, s.
    wait_s : (float, float)
        Range of the random wait after each cycle, s (a draw below 0 is no
        wait).
    start_time_s : float
        Time of the first sample, s (for a long run made in pieces: the
        friction drift follows the absolute time).
    noise_rms_a : float
        Current-sensor noise, A rms.
    lag_s : float
        Time constant of the current loop, s.
    gain_error : float
        Relative error of the model's inertia and gravity.
    friction_drift : float
        Relative change of the true friction, reached exponentially.
    drift_tau_s : float
        Time constant of the friction drift, s.
    seed : int
        Seed of the noise and the waits.
    program_seed : int, optional
        Seed of the program and the joints (default ``seed``).
    changed_program_seed, change_after_cycles : optional
        After ``change_after_cycles`` cycles, run the program of
        ``changed_program_seed`` instead (same joints): a changed program.

    Returns
    -------
    SyntheticTrace
        ``cycle_period_s`` is the cycle without its wait; ``moves`` lists
        every move's (start, end) time.
    """
    rng = np.random.default_rng(seed)
    prog_rng = np.random.default_rng(seed if program_seed is None else program_seed)
    joint = dict(
        inertia=prog_rng.uniform(0.2, 1.0, n_joints),     # A per rad/s^2
        viscous=prog_rng.uniform(0.5, 2.0, n_joints),     # A per rad/s
        coulomb=prog_rng.uniform(0.1, 0.5, n_joints),     # A
        gravity=prog_rng.uniform(0.0, 6.0, n_joints),     # A
    )

    def make_program(r, home=None):
        poses = r.uniform(-1.0, 1.0, (moves, n_joints))
        if home is not None:
            poses[0] = home         # a new program starts where the robot is
        for k in range(1, moves):
            hold = r.uniform(size=n_joints) > 0.7
            poses[k, hold] = poses[k - 1, hold]
        durations = [int(round(r.uniform(*move_s) / dt)) for _ in range(moves)]
        return poses, durations

    programs = [make_program(prog_rng)]
    if changed_program_seed is not None:
        programs.append(make_program(np.random.default_rng(changed_program_seed),
                                     home=programs[0][0][0]))
    n_dwell = int(round(dwell_s / dt))
    q_parts, v_parts, a_parts, spans = [], [], [], []
    t = 0
    for c in range(cycles):
        poses, durations = programs[1 if (change_after_cycles is not None
                                          and c >= change_after_cycles) else 0]
        for k in range(moves):
            q0, q1 = poses[k], poses[(k + 1) % moves]
            sh, vh, ah = _move_shape(durations[k], dt)
            q_parts.append(q0 + np.outer(sh, q1 - q0))
            v_parts.append(np.outer(vh, q1 - q0))
            a_parts.append(np.outer(ah, q1 - q0))
            spans.append((start_time_s + t * dt, start_time_s + (t + durations[k]) * dt))
            t += durations[k]
            n_rest = n_dwell
            if k == moves - 1:
                n_rest += max(0, int(round(rng.uniform(*wait_s) / dt)))
            q_parts.append(np.tile(q1, (n_rest, 1)))
            v_parts.append(np.zeros((n_rest, n_joints)))
            a_parts.append(np.zeros((n_rest, n_joints)))
            t += n_rest
    q = np.concatenate(q_parts)
    qd = np.concatenate(v_parts)
    qdd = np.concatenate(a_parts)
    T = q.shape[0]
    time = start_time_s + np.arange(T) * dt
    friction = np.tanh(qd / 0.01)
    model = (joint["inertia"] * qdd + joint["viscous"] * qd + joint["coulomb"] * friction
             + joint["gravity"] * np.cos(q))
    drift = 1.0 + friction_drift * (1.0 - np.exp(-time / drift_tau_s))[:, None]
    true = ((1 + gain_error) * joint["inertia"] * qdd
            + drift * (joint["viscous"] * qd + joint["coulomb"] * friction)
            + (1 + gain_error) * joint["gravity"] * np.cos(q) + 0.05)
    a = np.exp(-dt / lag_s)
    lagged = signal.lfilter([1 - a], [1, -a], true, axis=0, zi=np.outer([a], true[0]))[0]
    measured = lagged + noise_rms_a * rng.standard_normal((T, n_joints))
    poses, durations = programs[0]
    period = (sum(durations) + moves * n_dwell) * dt
    return SyntheticTrace(time, measured, model, period, moves=tuple(spans))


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
