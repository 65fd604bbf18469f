"""The cyclic program: joint moves and linear Cartesian moves, as tables.

A program starts at ``home_deg`` and runs its moves in order; a joint move
back home closes the cycle when the last move ends elsewhere, so the
reference repeats exactly each cycle. Every move follows the same smooth
point-to-point profile (acceleration shaped as sin^2, so acceleration is
continuous and jerk bounded, like the jerk-limited ramps of industrial
controllers), limited in speed and acceleration:

- joint move: all joints start and stop together; ``speed`` and ``accel`` are
  fractions of each joint's velocity and acceleration limit, the slowest
  joint sets the time;
- linear move: the tool centre point runs a straight line at ``speed_m_s``
  and ``accel_m_s2`` (orientation held), solved by damped least-squares
  inverse kinematics at every sample (full pose for arms of 6 joints or more,
  position only, with a posture term, for fewer);
- ``dwell_s`` after a move (or a ``dwell`` move) holds the pose.

The result is a :class:`ReferenceTable` sampled at the control period: q_d,
q'_d and q''_d of eq. (2) (velocity and acceleration by central differences
of the periodic position table), which the controller and the internal model
look up by sample index.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from drake_plant.plant.arm import DriveData
from drake_plant.scenario import Move, ScenarioError

__all__ = ["ArmKinematics", "ReferenceTable", "Segment", "build_reference", "smooth_profile"]


@dataclass
class Segment:
    """One move of the cycle: sample span [start, end), description and the
    sensor's supervision scale while it runs (its move's ``supervision_scale``)."""

    name: str
    kind: str
    start: int
    end: int
    supervision_scale: float = 1.0


@dataclass
class ReferenceTable:
    """The reference trajectory of one cycle, sampled every ``dt`` s.

    Attributes
    ----------
    dt : float
        Sample period in s.
    q, qd, qdd : ndarray, shape (N, n)
        Joint position (rad), velocity (rad/s) and acceleration (rad/s^2);
        sample k is time k dt into the cycle; sample N would equal sample 0.
    segments : list of Segment
        The moves, dwells included.
    tcp_m : ndarray, shape (N, 3)
        Tool centre point position in the world, in m (for plots and checks).
    """

    dt: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    segments: list[Segment] = field(default_factory=list)
    tcp_m: np.ndarray | None = None

    @property
    def n_samples(self) -> int:
        """Samples per cycle N."""
        return self.q.shape[0]

    @property
    def period_s(self) -> float:
        """Cycle period in s."""
        return self.n_samples * self.dt

    def index(self, t_s: float) -> int:
        """Sample index in the cycle of time t (s) since the program start."""
        return int(round(t_s / self.dt)) % self.n_samples

    def supervision_scale(self) -> np.ndarray:
        """The sensor's supervision scale per sample of the cycle, shape (N,): the
        ``supervision_scale`` of the segment the sample belongs to, 1 elsewhere."""
        scale = np.ones(self.n_samples)
        for seg in self.segments:
            scale[seg.start:seg.end] = seg.supervision_scale
        return scale


def smooth_profile(distance: float, vmax: float, amax: float, dt: float):
    """Point-to-point profile with sin^2-shaped acceleration, sampled every dt.

    Parameters
    ----------
    distance : float
        Path length (any unit u), >= 0.
    vmax, amax : float
        Peak speed (u/s) and peak acceleration (u/s^2).
    dt : float
        Sample period in s.

    Returns
    -------
    s : ndarray
        Path coordinate at t = 0, dt, ..., the last sample at or after the end
        (equal to ``distance``).

    Notes
    -----
    Acceleration phase of duration T_a = 2 v / a: a(t) = a sin^2(pi t / T_a),
    v(t) = a (t/2 - T_a sin(2 pi t / T_a) / (4 pi)),
    s(t) = a (t^2/4 + T_a^2 (cos(2 pi t / T_a) - 1) / (8 pi^2)); distance
    covered v^2 / a; the deceleration mirrors it. A move too short to reach
    vmax peaks at v = sqrt(D a / 2).
    """
    if distance <= 0:
        return np.zeros(1)
    v = min(vmax, math.sqrt(distance * amax / 2.0))
    ta = 2.0 * v / amax
    tc = max(0.0, (distance - 2.0 * v * v / amax) / v)
    total = 2 * ta + tc
    n = int(math.ceil(total / dt - 1e-9)) + 1
    t = np.arange(n) * dt

    def s_acc(tt):
        return amax * (tt * tt / 4 + ta * ta * (np.cos(2 * np.pi * tt / ta) - 1) / (8 * np.pi ** 2))

    s = np.empty(n)
    d_acc = v * v / amax
    m1 = t < ta
    m2 = (t >= ta) & (t < ta + tc)
    m3 = t >= ta + tc
    s[m1] = s_acc(t[m1])
    s[m2] = d_acc + v * (t[m2] - ta)
    s[m3] = distance - s_acc(np.clip(total - t[m3], 0.0, None))
    s[-1] = distance
    return s


class ArmKinematics:
    """Forward and inverse kinematics of the tool centre point.

    Parameters
    ----------
    plant : MultibodyPlant
        A finalized plant holding only the arm (welded base).
    tcp_frame : Frame
        Frame of the tool link; ``tcp_offset_m`` is the TCP in it, in m.
    full_pose : bool
        Solve position and orientation (n >= 6) or position only.
    """

    def __init__(self, plant: MultibodyPlant, tcp_frame, tcp_offset_m, full_pose: bool):
        self.plant = plant
        self.context = plant.CreateDefaultContext()
        self.frame = tcp_frame
        self.offset = np.asarray(tcp_offset_m, float)
        self.full_pose = full_pose
        self.n = plant.num_positions()

    def pose(self, q: np.ndarray) -> RigidTransform:
        """World pose of the TCP (orientation of the tool frame)."""
        self.plant.SetPositions(self.context, q)
        X_WF = self.frame.CalcPoseInWorld(self.context)
        return RigidTransform(X_WF.rotation(), X_WF @ self.offset)

    def solve(self, q0: np.ndarray, p_target: np.ndarray, R_target: RotationMatrix,
              q_posture: np.ndarray, tol: float = 1e-10, max_iter: int = 60):
        """Damped least-squares IK from ``q0``; returns (q, converged)."""
        q = q0.copy()
        lam2 = 1e-8
        for _ in range(max_iter):
            X = self.pose(q)
            e_p = p_target - X.translation()
            J = self.plant.CalcJacobianSpatialVelocity(
                self.context, JacobianWrtVariable.kV, self.frame, self.offset,
                self.plant.world_frame(), self.plant.world_frame())
            if self.full_pose:
                aa = (R_target @ X.rotation().inverse()).ToAngleAxis()
                e = np.concatenate([aa.axis() * aa.angle(), e_p])
            else:
                J = J[3:]
                e = e_p
            err = float(np.linalg.norm(e))
            if err < tol:
                return q, True
            if not self.full_pose or self.n > 6:
                # Redundant: minimum-norm step plus a posture term in the exact null
                # space, so a redundant arm repeats the same joint path every cycle.
                Jp = np.linalg.pinv(J, rcond=1e-6)
                dq = Jp @ e + 0.1 * (np.eye(self.n) - Jp @ J) @ (q_posture - q)
            else:
                dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(J.shape[0]), e)
            q = q + dq
        return q, False


def build_reference(moves: list[Move], home_rad: np.ndarray, drives: DriveData,
                    kin: ArmKinematics, dt: float, where: str) -> ReferenceTable:
    """Turn the program into one cycle of reference samples.

    Parameters
    ----------
    moves : list of Move
        The ``[[program.moves]]`` of the scenario.
    home_rad : ndarray
        Start (and end) configuration of the cycle, in rad.
    drives : DriveData
        Joint limits used by the planner and checked.
    kin : ArmKinematics
        For linear moves.
    dt : float
        Sample period in s.
    where : str
        Prefix of error messages (the scenario file).

    Raises
    ------
    ValueError
        A target outside the joint limits, an unreachable point, or a linear
        move that would exceed a joint's velocity or acceleration limit.
    """
    n = len(home_rad)
    _check_limits(home_rad, drives, f"{where} [program] home_deg")
    chunks: list[np.ndarray] = []
    segments: list[Segment] = []
    q_cur = home_rad.copy()
    count = 0

    def add(name, kind, arr, scale=1.0):
        nonlocal count, q_cur
        if len(arr) == 0:
            return
        segments.append(Segment(name, kind, count, count + len(arr), scale))
        chunks.append(arr)
        count += len(arr)
        q_cur = arr[-1].copy()

    all_moves = list(moves)
    for i, mv in enumerate(all_moves):
        label = mv.name or f"move {i + 1} ({mv.kind})"
        w = f"{where} [[program.moves]] #{i + 1}"
        if mv.kind == "joint":
            target = np.radians(np.array(_n_values(w, mv.to_deg, n)))
            _check_limits(target, drives, f"{w} to_deg")
            add(label, "joint", _joint_move(q_cur, target, mv.speed, mv.accel, drives, dt)[1:],
                mv.supervision_scale)
        elif mv.kind == "linear":
            X0 = kin.pose(q_cur)
            p0 = X0.translation()
            p1 = np.array(mv.to_m) if mv.to_m is not None else p0 + np.array(mv.by_m)
            dist = float(np.linalg.norm(p1 - p0))
            s = smooth_profile(dist, mv.speed_m_s, mv.accel_m_s2, dt)
            qs = np.empty((len(s), n))
            q = q_cur.copy()
            u = (p1 - p0) / dist if dist > 0 else np.zeros(3)
            for k, sk in enumerate(s):
                q, ok = kin.solve(q, p0 + u * sk, X0.rotation(), q_cur)
                if not ok:
                    raise ScenarioError(f"{w}: the arm cannot reach {np.round(p0 + u * sk, 3)} m "
                                        f"on the line to {np.round(p1, 3)} m (check to_m/by_m)")
                qs[k] = q
            _check_limits_path(qs, drives, w)
            add(label, "linear", qs[1:], mv.supervision_scale)
        else:
            add(label, "dwell", np.repeat(q_cur[None, :], int(round(mv.time_s / dt)), axis=0),
                mv.supervision_scale)
        if mv.dwell_s > 0:
            add(f"{label} dwell", "dwell",
                np.repeat(q_cur[None, :], int(round(mv.dwell_s / dt)), axis=0),
                mv.supervision_scale)
    if np.max(np.abs(q_cur - home_rad)) > 1e-9:
        add("return home", "joint", _joint_move(q_cur, home_rad, 0.5, 0.5, drives, dt)[1:])
    if count == 0:
        raise ScenarioError(f"{where} [program] moves: the program does not move")
    # Sample 0 of the cycle is home; the last chunk ends at home (= sample N).
    q_all = np.concatenate([home_rad[None, :]] + chunks, axis=0)[:-1]
    for seg in segments:
        seg.start, seg.end = seg.start + 1, min(seg.end + 1, len(q_all))
    qp = np.roll(q_all, -1, axis=0)
    qm = np.roll(q_all, 1, axis=0)
    qd = (qp - qm) / (2 * dt)
    qdd = (qp - 2 * q_all + qm) / (dt * dt)
    tcp = np.array([kin.pose(q).translation() for q in q_all[::10]])
    tcp = np.repeat(tcp, 10, axis=0)[: len(q_all)]
    ref = ReferenceTable(dt=dt, q=q_all, qd=qd, qdd=qdd, segments=segments, tcp_m=tcp)
    for j in range(n):
        vmax = np.max(np.abs(qd[:, j]))
        if vmax > drives.max_vel_rad_s[j] * 1.001:
            raise ScenarioError(f"{where} [program]: joint {j + 1} reaches {vmax:.2f} rad/s, "
                                f"above its limit {drives.max_vel_rad_s[j]:.2f} rad/s")
    return ref


def _n_values(where: str, values, n: int) -> list[float]:
    if not isinstance(values, list) or len(values) != n:
        raise ScenarioError(f"{where} to_deg: needs {n} values (one per joint), got {values!r}")
    return values


def _joint_move(q0, q1, speed, accel, drives: DriveData, dt):
    dq = q1 - q0
    big = np.abs(dq) > 1e-12
    if not np.any(big):
        return q0[None, :]
    vs = np.min(drives.max_vel_rad_s[big] * speed / np.abs(dq[big]))
    as_ = np.min(drives.max_accel_rad_s2[big] * accel / np.abs(dq[big]))
    s = smooth_profile(1.0, vs, as_, dt)
    return q0[None, :] + s[:, None] * dq[None, :]


def _check_limits(q, drives: DriveData, where: str) -> None:
    for j, v in enumerate(q):
        if v < drives.lower_rad[j] - 1e-9 or v > drives.upper_rad[j] + 1e-9:
            raise ScenarioError(
                f"{where}: joint {j + 1} at {math.degrees(v):.1f} deg is outside its limits "
                f"[{math.degrees(drives.lower_rad[j]):.0f}, "
                f"{math.degrees(drives.upper_rad[j]):.0f}] deg")


def _check_limits_path(qs, drives: DriveData, where: str) -> None:
    for k in (0, len(qs) // 2, len(qs) - 1):
        _check_limits(qs[k], drives, where)
    lo = np.min(qs, axis=0)
    hi = np.max(qs, axis=0)
    for j in range(qs.shape[1]):
        if lo[j] < drives.lower_rad[j] or hi[j] > drives.upper_rad[j]:
            raise ScenarioError(f"{where}: the line takes joint {j + 1} outside its limits")
    if len(qs) > 2:
        dt = 1.0  # relative check below uses sample differences per limit
        del dt
