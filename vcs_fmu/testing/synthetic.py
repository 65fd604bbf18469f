"""Synthetic current traces for tests, demos and benchmarks.

A synthetic run is a :class:`SyntheticProgram`: a joint motion (moves, dwells
and waits, sampled every ``dt``), a one-link model per joint that turns the
motion into I_DM (inertia, viscous and Coulomb friction, gravity), the real
robot that differs from that model (gains on its terms, a friction that
drifts, an offset), and the current sensor (a lagging current loop, noise,
quantisation). The model error therefore grows with |dI_DM/dt| as on a real
arm (Section 3.1 of the paper). A collision is a current rise on chosen joints
(:func:`inject_collision`).

The generators are presets of that one program:

- :func:`cyclic_currents`: each joint out and back once per cycle;
- :func:`program_currents`: a tour of poses through several joints, dwells,
  random waits between cycles, optionally a changed program and a friction
  warm-up;
- :func:`work_cell_currents`: an hour of a pick-and-place cell.

None of this is physics of a particular robot: the Drake testbed
(``drake_plant``) is for that.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import signal

__all__ = [
    "Drift",
    "JointMotion",
    "OneLinkJoints",
    "RealRobot",
    "SyntheticProgram",
    "SyntheticTrace",
    "WorkCellTrace",
    "add_offset",
    "cyclic_currents",
    "inject_collision",
    "program_currents",
    "work_cell_currents",
]


# -- the traces -----------------------------------------------------------------------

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


def inject_collision(trace: SyntheticTrace, onset_s: float, joints=(1,),
                     rise_a_per_s: float = 60.0, peak_a: float = 4.0,
                     duration_s: float | None = None) -> SyntheticTrace:
    """Add a collision: from ``onset_s`` the measured current of ``joints``
    rises at ``rise_a_per_s`` up to ``peak_a`` (a compliant obstacle being
    pushed), the model current unchanged; with ``duration_s`` it is cleared
    then, falling at the same rate (the obstacle removed). Returns a new trace."""
    meas = trace.measured_current.copy()
    dt_rel = np.clip(trace.time - onset_s, 0.0, None)
    bump = np.minimum(rise_a_per_s * dt_rel, peak_a)
    if duration_s is not None:
        after = np.clip(trace.time - onset_s - duration_s, 0.0, None)
        bump = bump - np.minimum(rise_a_per_s * after, peak_a)
        bump = np.maximum(bump, 0.0)
    for j in joints:
        meas[:, j] += bump
    return dataclasses.replace(trace, measured_current=meas, collision_onset_s=onset_s,
                               collision_joints=tuple(joints))


def add_offset(trace: SyntheticTrace, from_s: float, joints=(1,),
               offset_a: float = 0.3) -> SyntheticTrace:
    """Add a constant offset of ``offset_a`` to the measured current of ``joints`` from
    ``from_s`` on (a dress pack or a tool changed, which the model does not know).
    Returns a new trace."""
    meas = trace.measured_current.copy()
    for j in joints:
        meas[trace.time >= from_s, j] += offset_a
    return dataclasses.replace(trace, measured_current=meas)


# -- the program: motion, model, real robot, current sensor ---------------------------

@dataclasses.dataclass
class JointMotion:
    """Joint reference of a synthetic run: position, velocity, acceleration per sample.

    Attributes
    ----------
    dt : sampling period, s.
    time : (T,) s.
    q, qd, qdd : (T, n) rad, rad/s, rad/s^2.
    """

    dt: float
    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


@dataclasses.dataclass(frozen=True)
class OneLinkJoints:
    """The controller's one-link model of each joint (eq. 2 for a single link).

    I_DM = inertia qdd + viscous qd + coulomb tanh(qd / coulomb_smoothing_rad_s)
    + gravity cos(q); the coefficients are (n,) arrays in A per rad/s^2, A per
    rad/s, A and A.
    """

    inertia: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray
    gravity: np.ndarray
    coulomb_smoothing_rad_s: float = 0.01


@dataclasses.dataclass(frozen=True)
class Drift:
    """A relative change of a friction term over time t (s).

    Warming up (default): 1 + change (1 - exp(-t / tau_s)), from 1 towards
    1 + change; ``settling=True``: 1 + change exp(-t / tau_s), from 1 + change
    back to 1.
    """

    change: float
    tau_s: float
    settling: bool = False

    def factor(self, time: np.ndarray) -> np.ndarray:
        """(T, 1) factor at the times ``time`` (T,)."""
        e = np.exp(-time / self.tau_s)
        return 1.0 + self.change * (e if self.settling else (1.0 - e))[:, None]


@dataclasses.dataclass(frozen=True)
class RealRobot:
    """How the real robot differs from the model: the true current is

    inertia_gain inertia qdd
    + F(t) (V(t) viscous qd + coulomb_gain coulomb tanh(qd / smoothing))
    + gravity_gain gravity cos(q) + offset_a,

    with F the ``friction_drift`` factor of the whole friction and V the
    ``viscous_drift`` factor of the viscous term (1 when None).
    """

    inertia_gain: float = 1.0
    gravity_gain: float = 1.0
    coulomb_gain: float = 1.0
    offset_a: float = 0.0
    friction_drift: Drift | None = None
    viscous_drift: Drift | None = None


@dataclasses.dataclass
class SyntheticProgram:
    """A synthetic run: the motion, the model, the real robot and the current sensor.

    Attributes
    ----------
    motion : JointMotion
    joints : OneLinkJoints
        The model the controller uses for I_DM.
    robot : RealRobot
        The robot the measured current comes from.
    lag_s : float
        Time constant of the current loop (first-order lag), s.
    noise_rms_a : float
        Current-sensor noise, A rms.
    quantum_a : float
        Current-sensor resolution, A (0: none).
    """

    motion: JointMotion
    joints: OneLinkJoints
    robot: RealRobot = RealRobot()
    lag_s: float = 0.003
    noise_rms_a: float = 0.02
    quantum_a: float = 0.0

    def _coulomb_shape(self) -> np.ndarray:
        return np.tanh(self.motion.qd / self.joints.coulomb_smoothing_rad_s)

    def model_current(self) -> np.ndarray:
        """I_DM (T, n), A: the one-link model on the reference."""
        m, j = self.motion, self.joints
        return (j.inertia * m.qdd + j.viscous * m.qd + j.coulomb * self._coulomb_shape()
                + j.gravity * np.cos(m.q))

    def true_current(self) -> np.ndarray:
        """The current the real robot draws (T, n), A, before the current loop."""
        m, j, r = self.motion, self.joints, self.robot
        viscous = j.viscous if r.viscous_drift is None else (
            r.viscous_drift.factor(m.time) * j.viscous)
        inertial = r.inertia_gain * j.inertia * m.qdd
        coulomb = r.coulomb_gain * j.coulomb * self._coulomb_shape()
        if r.friction_drift is None:
            moving = inertial + viscous * m.qd + coulomb
        else:       # the friction as a whole drifts: summed first, then scaled
            moving = inertial + r.friction_drift.factor(m.time) * (viscous * m.qd + coulomb)
        true = moving + r.gravity_gain * j.gravity * np.cos(m.q)
        return true + r.offset_a if r.offset_a else true

    def measured_current(self, rng: np.random.Generator) -> np.ndarray:
        """The true current through the lagging loop, with noise drawn from ``rng``
        and quantised (T, n), A."""
        true = self.true_current()
        # the current loop lags: first order, discretised exactly (zero-order hold)
        a = np.exp(-self.motion.dt / self.lag_s)
        lagged = signal.lfilter([1 - a], [1, -a], true, axis=0, zi=np.outer([a], true[0]))[0]
        measured = lagged + self.noise_rms_a * rng.standard_normal(true.shape)
        if self.quantum_a > 0:
            measured = np.round(measured / self.quantum_a) * self.quantum_a
        return measured


# -- motion: moves and holds ----------------------------------------------------------

def _ramped_velocity(n: int, ramp: int) -> np.ndarray:
    """Velocity shape of one move of n samples (unscaled): a raised-cosine
    acceleration ramp of ``ramp`` samples, a cruise at 1, a ramp down."""
    v = np.ones(n)
    up = 0.5 * (1 - np.cos(np.pi * np.arange(ramp) / ramp))
    v[:ramp] = up
    v[n - ramp:] = up[::-1]
    return v


def _quarter_ramp_move(n: int, dt: float):
    """Normalised position, velocity, acceleration of one move of n samples, from 0 to 1:
    ramp, cruise, ramp (25 %, 50 %, 25 % of the move)."""
    v = _ramped_velocity(n, max(1, n // 4))
    v /= v.sum() * dt
    s = np.concatenate(([0.0], np.cumsum(v[:-1]) * dt))
    a = np.gradient(v, dt)
    return s, v, a


def _jerk_limited_move(n: int, duration_s: float):
    """Normalised position, velocity, acceleration of one move of n samples lasting
    ``duration_s``, from 0 to 1: a trapezoidal velocity with raised-cosine
    (jerk-limited) ramps of 30 % of the move each, the profile of an industrial
    controller's joint move."""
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
    return s, v / duration_s, a / duration_s ** 2


def _continuous_quarter_ramp(u: np.ndarray, duration_s: float):
    """The move of :func:`_quarter_ramp_move` in continuous time: normalised position,
    velocity and acceleration at the times ``u`` (s) from the move's start, a move of
    ``duration_s`` from 0 to 1 (before its start 0, after its end 1, at rest)."""
    ramp = 0.25 * duration_s
    norm = duration_s - ramp                  # the integral of the unscaled velocity
    w = np.clip(u, 0.0, duration_s)
    s = (0.5 * ramp + (w - ramp)) / norm
    v = np.full_like(w, 1.0 / norm)
    a = np.zeros_like(w)
    for side, x, sign in ((w < ramp, w, 1.0), (w > duration_s - ramp, duration_s - w, -1.0)):
        xs = x[side]
        sin = np.sin(np.pi * xs / ramp)
        part = 0.5 * (xs - ramp / np.pi * sin) / norm
        s[side] = part if sign > 0 else 1.0 - part
        v[side] = 0.5 * (1 - np.cos(np.pi * xs / ramp)) / norm
        a[side] = sign * 0.5 * np.pi / ramp * sin / norm
    rest = (u <= 0.0) | (u >= duration_s)
    v[rest] = 0.0
    a[rest] = 0.0
    return s, v, a


def _continuous_motion(pieces, n_joints: int, dt: float, samples: int,
                       start_time_s: float) -> JointMotion:
    """Sample at every ``dt`` a motion given in continuous time: ``pieces`` lists the
    moves (start_s, duration_s, q0, q1) in order; between them the robot rests."""
    t = np.arange(samples) * dt
    starts = np.array([p[0] for p in pieces])
    idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, None)
    q0 = np.array([p[2] for p in pieces])[idx]
    d = np.array([p[3] for p in pieces])[idx] - q0
    s = np.empty(samples)
    v = np.empty(samples)
    a = np.empty(samples)
    for m, (t0, dur, _, _) in enumerate(pieces):
        sel = idx == m
        s[sel], v[sel], a[sel] = _continuous_quarter_ramp(t[sel] - t0, dur)
    return JointMotion(dt, start_time_s + t, q0 + s[:, None] * d, v[:, None] * d,
                       a[:, None] * d)


class _Path:
    """A joint motion built segment by segment: moves between poses and holds."""

    def __init__(self, n_joints: int) -> None:
        self.n = n_joints
        self.parts: tuple[list, list, list] = ([], [], [])
        self.samples = 0

    def move(self, q0: np.ndarray, q1: np.ndarray, shape) -> None:
        """From ``q0`` to ``q1`` along ``shape`` (normalised s, v, a of the move)."""
        s, v, a = shape
        d = q1 - q0
        for part, x in zip(self.parts, (q0 + np.outer(s, d), np.outer(v, d), np.outer(a, d)),
                           strict=True):
            part.append(x)
        self.samples += len(s)

    def hold(self, pose: np.ndarray, samples: int) -> None:
        """At rest at ``pose``."""
        self.parts[0].append(np.tile(pose, (samples, 1)))
        self.parts[1].append(np.zeros((samples, self.n)))
        self.parts[2].append(np.zeros((samples, self.n)))
        self.samples += samples

    def motion(self, dt: float, start_time_s: float = 0.0,
               samples: int | None = None) -> JointMotion:
        """The motion so far (its first ``samples`` samples when given)."""
        q, qd, qdd = (np.concatenate(p)[:samples] for p in self.parts)
        return JointMotion(dt, start_time_s + np.arange(q.shape[0]) * dt, q, qd, qdd)


# -- presets --------------------------------------------------------------------------

def _out_and_back(n: int, dt: float, q0: float, q1: float):
    """Position, velocity, acceleration over one cycle of n samples.

    Two moves per cycle, q0 -> q1 and back, each 40 % of the cycle: a smooth
    (raised-cosine) acceleration ramp, a constant-velocity cruise, a ramp down
    (25 %, 50 %, 25 % of the move), then a dwell of 10 % of the cycle.
    """
    half = n // 2
    m = int(0.4 * n)
    v = _ramped_velocity(m, m // 4)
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
    """A cyclic collision-free trace: every joint out and back once per cycle.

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
    q, qd, qdd = (np.empty((T, n_joints)) for _ in range(3))
    coef = np.empty((3, n_joints))
    for i in range(n_joints):
        q0 = rng.uniform(-1.0, 0.0)
        q1 = q0 + rng.uniform(0.5, 1.5)
        coef[:, i] = (rng.uniform(0.2, 1.0),      # inertia, A per rad/s^2
                      rng.uniform(0.5, 2.0),      # viscous, A per rad/s
                      rng.uniform(0.0, 6.0))      # gravity, A
        for out, v in zip((q, qd, qdd), _out_and_back(n_cycle, dt, q0, q1), strict=True):
            out[:, i] = np.tile(v, cycles)
    program = SyntheticProgram(
        JointMotion(dt, np.arange(T) * dt, q, qd, qdd),
        OneLinkJoints(inertia=coef[0], viscous=coef[1], coulomb=np.zeros(n_joints),
                      gravity=coef[2]),
        RealRobot(inertia_gain=1 + gain_error, gravity_gain=1 + gain_error, offset_a=0.05),
        lag_s=lag_s, noise_rms_a=noise_rms_a)
    model = program.model_current()
    return SyntheticTrace(program.motion.time, program.measured_current(rng), model, period_s)


def program_currents(n_joints: int = 6, cycles: int = 10, dt: float = 0.001,
                     moves: int = 4, move_s: tuple[float, float] = (0.5, 1.2),
                     dwell_s: float = 0.3, wait_s: tuple[float, float] = (0.0, 0.0),
                     noise_rms_a: float = 0.03, lag_s: float = 0.003,
                     gain_error: float = 0.05, friction_drift: float = 0.0,
                     drift_tau_s: float = 1200.0, seed: int = 0,
                     program_seed: int | None = None,
                     changed_program_seed: int | None = None,
                     change_after_cycles: int | None = None,
                     alternate: bool = False, home_distance: float = 1.0,
                     override: float = 1.0, override_after_cycles: int | None = None,
                     continuous_time: bool = False,
                     start_time_s: float = 0.0, lead_s: float = 0.0) -> SyntheticTrace:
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
    alternate : bool
        With ``changed_program_seed``: the cycles alternate between the two
        programs (two part variants), both tours from the same pose.
    home_distance : float
        The first move of the first cycle starts from a home pose this many
        times as far from its target as the program's own start (1: none; a
        first cycle that differs, in the same time, so faster).
    override, override_after_cycles : optional
        From cycle ``override_after_cycles`` on, the moves run at ``override``
        times their speed (the operator's speed override; 0.5: twice as long).
    lead_s : float
        The robot stands this long at its start pose before the first move, s
        (a cell switched on, waiting for its first part).
    continuous_time : bool
        The program runs on the controller's clock, not the sensor's: move
        durations, dwells and waits are not rounded to samples, so every
        cycle is sampled at another phase of the program.

    Returns
    -------
    SyntheticTrace
        ``cycle_period_s`` is the cycle without its wait; ``moves`` lists
        every move's (start, end) time.
    """
    rng = np.random.default_rng(seed)
    prog_rng = np.random.default_rng(seed if program_seed is None else program_seed)
    joints = OneLinkJoints(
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
        durations_s = [r.uniform(*move_s) for _ in range(moves)]
        return poses, [int(round(d / dt)) for d in durations_s], durations_s

    programs = [make_program(prog_rng)]
    if changed_program_seed is not None:
        programs.append(make_program(np.random.default_rng(changed_program_seed),
                                     home=programs[0][0][0]))
    n_dwell = int(round(dwell_s / dt))
    path = _Path(n_joints)
    spans = []
    pieces = []                 # continuous_time: (start_s, duration_s, q0, q1) per move
    t_s = 0.0
    if lead_s > 0.0:
        q_start = programs[0][0][0]
        if home_distance != 1.0:
            q_next = programs[0][0][1 % moves]
            q_start = q_next - home_distance * (q_next - q_start)
        if continuous_time:
            t_s = lead_s
        else:
            path.hold(q_start, int(round(lead_s / dt)))
    for c in range(cycles):
        if alternate and changed_program_seed is not None:
            which = c % 2
        else:
            which = 1 if (change_after_cycles is not None and c >= change_after_cycles) else 0
        poses, durations, durations_s = programs[which]
        speed = override if (override_after_cycles is not None
                             and c >= override_after_cycles) else 1.0
        for k in range(moves):
            q0, q1 = poses[k], poses[(k + 1) % moves]
            if c == 0 and k == 0 and home_distance != 1.0:
                q0 = q1 - home_distance * (q1 - q0)
            wait = rng.uniform(*wait_s) if k == moves - 1 else 0.0
            if continuous_time:
                dur = durations_s[k] / speed
                spans.append((start_time_s + t_s, start_time_s + t_s + dur))
                pieces.append((t_s, dur, q0, q1))
                t_s += dur + dwell_s + max(0.0, wait)
                continue
            n_move = durations[k] if speed == 1.0 else int(round(durations_s[k] / speed / dt))
            t = path.samples
            spans.append((start_time_s + t * dt, start_time_s + (t + n_move) * dt))
            path.move(q0, q1, _quarter_ramp_move(n_move, dt))
            n_rest = n_dwell
            if k == moves - 1:
                n_rest += max(0, int(round(wait / dt)))
            path.hold(q1, n_rest)
    drift = Drift(friction_drift, drift_tau_s)
    motion = (_continuous_motion(pieces, n_joints, dt, int(round(t_s / dt)), start_time_s)
              if continuous_time else path.motion(dt, start_time_s))
    program = SyntheticProgram(
        motion, joints,
        RealRobot(inertia_gain=1 + gain_error, gravity_gain=1 + gain_error, offset_a=0.05,
                  friction_drift=drift),
        lag_s=lag_s, noise_rms_a=noise_rms_a)
    model = program.model_current()
    poses, durations, durations_s = programs[0]
    period = (sum(durations) + moves * n_dwell) * dt
    return SyntheticTrace(program.motion.time, program.measured_current(rng), model, period,
                          moves=tuple(spans))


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
    # six poses per joint, rad, around a home pose; move m goes pose m-1 -> pose m
    home = rng.uniform(-0.5, 0.5, n_joints)
    poses = home + rng.uniform(-0.5, 0.5, (n_moves, n_joints))
    durations = rng.uniform(0.8, 1.6, n_moves)          # s per move
    joints = OneLinkJoints(
        inertia=rng.uniform(0.15, 0.6, n_joints),        # A per rad/s^2
        viscous=rng.uniform(0.5, 1.5, n_joints),         # A per rad/s
        coulomb=rng.uniform(0.2, 0.5, n_joints),         # A
        gravity=rng.uniform(0.0, 4.0, n_joints) * (np.arange(n_joints) % 3 != 0),
        coulomb_smoothing_rad_s=0.02)
    path = _Path(n_joints)
    cycle_starts = []
    move_starts = []
    pose = poses[-1]
    while path.samples < T:
        path.hold(pose, int(rng.uniform(0.2, 3.0) / dt))        # waiting for the part
        if path.samples >= T:
            break
        cycle_starts.append(path.samples * dt)
        starts = []
        for m in range(n_moves):
            starts.append(path.samples * dt)
            n_s = int(round(durations[m] / dt))
            path.move(pose, poses[m], _jerk_limited_move(n_s, durations[m]))
            pose = poses[m]
            if path.samples >= T:
                break
            path.hold(pose, int(rng.uniform(0.15, 0.4) / dt))     # gripper
            if path.samples >= T:
                break
        move_starts.append(starts + [np.nan] * (n_moves - len(starts)))
    program = SyntheticProgram(
        path.motion(dt, samples=T), joints,
        RealRobot(inertia_gain=1.08, gravity_gain=1.04, coulomb_gain=1.15,
                  viscous_drift=Drift(0.3, 900.0, settling=True)),
        lag_s=lag_s, noise_rms_a=noise_rms_a, quantum_a=quantum_a)
    model = program.model_current()
    period = float(np.mean(np.diff(cycle_starts))) if len(cycle_starts) > 1 else duration_s
    return WorkCellTrace(program.motion.time, program.measured_current(rng), model, period,
                         cycle_starts_s=np.array(cycle_starts),
                         move_starts_s=np.array(move_starts, dtype=float))
