"""Synthetic current traces for the C core, FMU and back-to-back tests.

Not a robot simulation (that is the Drake testbed): just currents with the
features the sensor reacts to, reproducible from a seed. The model current
I_DM follows a cyclic program of jerk-limited moves (steady, acceleration,
constant speed, deceleration); the measured current is I_DM with a model
error (gain and offset), a lagging current loop, sensor noise and
quantisation, and an optional collision: a current ramp on some joints.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class Trace:
    """Inputs of the sensor, time first: currents (T, n) in A, request and acknowledge (T,)."""

    dt: float
    measured_current: np.ndarray
    model_current: np.ndarray
    adapt_request: np.ndarray
    collision_sample: int | None = None
    acknowledge: np.ndarray | None = None

    @property
    def n_samples(self) -> int:
        return self.measured_current.shape[0]


def _smooth_step(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10 - 15 * x + 6 * x * x)


def synthetic_trace(n_joints: int = 6, duration_s: float = 4.0, dt: float = 0.001,
                    seed: int = 0, cycle_s: float = 2.0, collision_time_s: float | None = None,
                    collision_joints: tuple[int, ...] = (1, 2), collision_rate_a_s: float = 60.0,
                    noise_a: float = 0.01, adapt_request_time_s: float | None = None,
                    nan_samples: tuple[int, ...] = (), collision_peak_a: float | None = None,
                    acknowledge_at_s: tuple[float, ...] = ()) -> Trace:
    """A reproducible trace (see the module docstring).

    Parameters
    ----------
    collision_time_s : float, optional
        Onset of the collision; its current grows at ``collision_rate_a_s`` A/s
        on the 0-based ``collision_joints``.
    adapt_request_time_s : float, optional
        ``adapt_request`` is True from this time on.
    nan_samples : tuple of int
        Samples whose measured current of joint 0 is NaN (input faults).
    collision_peak_a : float, optional
        The collision's current stops growing (and holds) at this value.
    acknowledge_at_s : tuple of float
        The acknowledge input is high for 0.1 s from each of these times.
    """
    rng = np.random.default_rng(seed)
    T = int(round(duration_s / dt))
    t = np.arange(T) * dt
    phase = (t % cycle_s) / cycle_s
    gravity = rng.uniform(-3.0, 3.0, n_joints)
    amp = rng.uniform(2.0, 6.0, n_joints)
    # a move in the first and the third quarter of the cycle, back and forth
    pos = _smooth_step((phase - 0.05) / 0.35) - _smooth_step((phase - 0.55) / 0.35)
    vel = np.gradient(pos, dt)
    acc = np.gradient(vel, dt)
    model = gravity + np.outer(pos, rng.uniform(-1.0, 1.0, n_joints)) \
        + np.outer(acc, amp * 0.02) + np.outer(vel, amp * 0.2)
    # measured: model error, lagging loop, noise, quantisation
    gain = 1.0 + rng.uniform(-0.08, 0.08, n_joints)
    offset = rng.uniform(-0.15, 0.15, n_joints)
    target = model * gain + offset + np.outer(np.sign(vel) * (np.abs(vel) > 1e-3), 0.2 * amp / 6)
    meas = np.empty_like(target)
    tau = 0.004
    a = dt / (tau + dt)
    state = target[0].copy()
    for k in range(T):
        state += a * (target[k] - state)
        meas[k] = state
    meas += rng.normal(0.0, noise_a, meas.shape)
    meas = np.round(meas / 0.002) * 0.002
    col_k = None
    if collision_time_s is not None:
        col_k = int(round(collision_time_s / dt))
        ramp = np.clip(t - collision_time_s, 0.0, None) * collision_rate_a_s
        if collision_peak_a is not None:
            ramp = np.minimum(ramp, collision_peak_a)
        for j in [j for j in collision_joints if j < n_joints]:
            meas[:, j] += ramp * (1 if j % 2 == 0 else -1)
    req = np.zeros(T, dtype=bool)
    if adapt_request_time_s is not None:
        req[t >= adapt_request_time_s] = True
    for k in nan_samples:
        meas[k, 0] = np.nan
    ack = None
    if acknowledge_at_s:
        ack = np.zeros(T, dtype=bool)
        for a_s in acknowledge_at_s:
            ack[(t >= a_s) & (t < a_s + 0.1)] = True
    return Trace(dt=dt, measured_current=meas, model_current=model, adapt_request=req,
                 collision_sample=col_k, acknowledge=ack)


def program_trace(n_joints: int = 6, cycles: int = 7, adapt_request_time_s: float = 0.1,
                  collision_after_s: float | None = None, nan_samples: tuple[int, ...] = (),
                  bump_from_cycle: int | None = None,
                  dwell_offset_after_s: float | None = None,
                  acknowledge_at_s: tuple[float, ...] = (), **program) -> Trace:
    """A cyclic program with dwells and random waits
    (``vcs_fmu.testing.synthetic.program_currents``), short moves by default; optionally a
    held collision (2.5 A reached in 80 ms on joints 1 and 2, 0-based) from the middle of
    the first move that starts after ``collision_after_s``, NaN samples on joint 0, a 1 A
    bump of 60 ms on joint 1 in the middle of the second move of every cycle from
    ``bump_from_cycle`` on (a false alarm that recurs), +0.3 A on joint 0 from the middle
    of the first dwell after ``dwell_offset_after_s`` (an offset that appears while the arm
    is still), and the acknowledge input high for 0.1 s from each of ``acknowledge_at_s``."""
    from vcs_fmu.testing.synthetic import add_offset, inject_collision, program_currents

    kw = dict(moves=3, move_s=(0.25, 0.4), dwell_s=0.12, wait_s=(0.0, 0.3), seed=2)
    kw.update(program)
    tr = program_currents(n_joints=n_joints, cycles=cycles, **kw)
    per_cycle = kw["moves"]
    if bump_from_cycle is not None:
        for c in range(bump_from_cycle, cycles):
            start, end = tr.moves[c * per_cycle + 1]
            onset = 0.5 * (start + end)
            bumped = inject_collision(tr, onset, joints=(1,), rise_a_per_s=1.0 / 0.02,
                                      peak_a=1.0, duration_s=0.04)
            tr = dataclasses.replace(tr, measured_current=bumped.measured_current)
    if dwell_offset_after_s is not None:
        end = next(m[1] for m in tr.moves if m[1] > dwell_offset_after_s)
        tr = add_offset(tr, end + 0.5 * kw["dwell_s"], joints=(0,), offset_a=0.3)
    col_k = None
    if collision_after_s is not None:
        start, end = next(m for m in tr.moves if m[0] > collision_after_s)
        onset = 0.5 * (start + end)
        tr = inject_collision(tr, onset, joints=(1, 2), rise_a_per_s=2.5 / 0.08, peak_a=2.5)
        col_k = int(round(onset / 0.001))
    meas = tr.measured_current.copy()
    for k in nan_samples:
        meas[k, 0] = np.nan
    req = tr.time >= adapt_request_time_s
    ack = None
    if acknowledge_at_s:
        ack = np.zeros(tr.time.shape, dtype=bool)
        for t in acknowledge_at_s:
            ack[(tr.time >= t) & (tr.time < t + 0.1)] = True
    return Trace(dt=0.001, measured_current=meas, model_current=tr.model_current,
                 adapt_request=req, collision_sample=col_k, acknowledge=ack)


_BUILT: dict[tuple[str, int], object] = {}


def built_fmu(tmp_path_factory, fmi_version: str, n_joints: int = 6):
    """Path of the sensor FMU, built once per test session into a temporary folder."""
    from fmu_build.build import build_fmu

    key = (fmi_version, n_joints)
    if key not in _BUILT:
        folder = tmp_path_factory.mktemp(f"fmu{fmi_version}_{n_joints}")
        _BUILT[key] = build_fmu(folder / "VirtualCollisionSensor.fmu", n_joints=n_joints,
                                fmi_version=fmi_version)
    return _BUILT[key]


def run_fmu_per_sample(fmu, trace: Trace) -> dict[str, np.ndarray]:
    """Step an initialised FmuCoSimulation one sample at a time; outputs (T, n) per signal."""
    names = ("residue", "model_error", "coll_bias", "threshold", "threshold_ident",
             "collision", "joint_state", "input_fault", "collision_any", "adapt_state",
             "envelope_collision", "envelope_tested", "envelope_standby", "envelope_armed")
    out = {k: [] for k in names}
    for k in range(trace.n_samples):
        fmu.set("measured_current", trace.measured_current[k])
        fmu.set("model_current", trace.model_current[k])
        fmu.set("adapt_request", bool(trace.adapt_request[k]))
        if trace.acknowledge is not None:
            fmu.set("acknowledge", bool(trace.acknowledge[k]))
        fmu.do_step(trace.dt)
        for name in names:
            out[name].append(fmu.get(name))
    return {k: np.array(v) if k not in ("collision_any", "adapt_state", "envelope_standby",
                                        "envelope_armed")
            else np.array(v)[:, 0] for k, v in out.items()}
