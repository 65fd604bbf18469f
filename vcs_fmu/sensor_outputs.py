"""What a collision sensor returns, and the checks of what it is given.

Shared by the Python reference (:mod:`vcs_fmu.sensor`) and the C core's binding
(:mod:`vcs_fmu.ccore`): a sample (:class:`SensorSample`), a trace
(:class:`SensorTrace`), the record of the Set service (:func:`set_record`) and
the checks of the inputs of a step or a run. Their fields are the signals of
:mod:`vcs_fmu.signals`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from vcs_fmu.params import SensorParams
from vcs_fmu.signals import PER_JOINT_OUTPUTS, TRACE_DTYPES

__all__ = ["SensorSample", "SensorTrace", "as_vector", "check_run_inputs", "per_joint_arrays",
           "set_record"]


@dataclasses.dataclass
class SensorSample:
    """Outputs of one sample (arrays of length n, ``adapt_state`` a scalar).

    Attributes
    ----------
    residue : R_i of eq. (1), filtered, in A.
    model_error : m_err,i of eqs. (8)/(9), in A.
    coll_bias : Coll_bias,i of eq. (14), in A.
    threshold : S_coll,i = alpha (m_err,i + Coll_bias,i), eqs. (4), (17), in A.
    threshold_ident : S_Ident,i = m_err,i + Coll_Ident,i, eq. (12), in A.
    collision : Collision_i of eq. (3) (or an input fault), bool.
    collision_any : any joint in collision.
    joint_state : :class:`JointState` per joint (int).
    adapt_state : :class:`AdaptState` (int).
    input_fault : NaN or Inf seen on joint i in this sample.
    envelope_collision : the cycle envelope's test fired on joint i (always
        false with ``cycle_envelope`` off); ``collision`` includes it.
    envelope_tested : the cycle envelope's test ran on joint i (armed, a learned
        band at this point of the program, the joint not left to the paper's test).
    envelope_standby : the cycle envelope stands down: the program no longer
        matches the learned one (or did not repeat during learning), until it
        has re-learned the program.
    envelope_armed : the cycle envelope is armed.
    cannot_see : the sensor cannot see on joint i: measured and model currents
        of another scale, or a learned sensitivity large against the currents
        (``SensorParams.blind_*``).
    """

    residue: np.ndarray
    model_error: np.ndarray
    coll_bias: np.ndarray
    threshold: np.ndarray
    threshold_ident: np.ndarray
    collision: np.ndarray
    collision_any: bool
    joint_state: np.ndarray
    adapt_state: int
    input_fault: np.ndarray
    envelope_collision: np.ndarray
    envelope_tested: np.ndarray
    envelope_standby: bool
    envelope_armed: bool
    cannot_see: np.ndarray


@dataclasses.dataclass
class SensorTrace:
    """Outputs of :meth:`VirtualCollisionSensor.run`, time first.

    Float signals have shape (T, n) in A; ``collision`` and ``input_fault``
    are bool (T, n); ``joint_state`` int (T, n); ``collision_any`` bool (T,);
    ``adapt_state`` int (T,); ``time`` in s, (T,), sample k at k dt;
    ``envelope_collision`` and ``envelope_tested`` bool (T, n), ``envelope_standby``
    and ``envelope_armed`` bool (T,) (the cycle envelope, see :class:`SensorSample`);
    ``cannot_see`` bool (T, n).
    """

    time: np.ndarray
    residue: np.ndarray
    model_error: np.ndarray
    coll_bias: np.ndarray
    threshold: np.ndarray
    threshold_ident: np.ndarray
    collision: np.ndarray
    collision_any: np.ndarray
    joint_state: np.ndarray
    adapt_state: np.ndarray
    input_fault: np.ndarray
    envelope_collision: np.ndarray
    envelope_tested: np.ndarray
    envelope_standby: np.ndarray
    envelope_armed: np.ndarray
    cannot_see: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        """Every signal by name (``time`` first)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def first_detection(self) -> tuple[int | None, list[int]]:
        """Index of the first sample with ``collision_any`` and its joints (1-based)."""
        hits = np.flatnonzero(self.collision_any)
        if hits.size == 0:
            return None, []
        k = int(hits[0])
        return k, [int(j) + 1 for j in np.flatnonzero(self.collision[k])]


def set_record(params: SensorParams, set_k: int | None, learn_end_k: int | None,
               growth_k: int, by_limit: bool = False) -> dict:
    """``adaptation`` entries of result.json that say when Set applied and why.

    Parameters
    ----------
    params : SensorParams
    set_k, learn_end_k : int or None
        Samples of the Set service and of the end of the learning time.
    growth_k : int
        Sample of the last growth of any joint's Coll_Ident since Init.
    by_limit : bool
        The upper bound ``learning_max_s`` ended learning, not a reliable estimate.

    Returns
    -------
    dict with ``set_time``, ``learning_end_time``, ``last_growth_time`` (s),
    ``set_by`` ("stable estimate", "learning_max_s" or None before Set) and
    ``set_reason`` (a sentence).
    """
    dt = params.dt
    window = params.learning_stable_samples * dt
    out = {"set_time": None if set_k is None else set_k * dt,
           "learning_end_time": None if learn_end_k is None else learn_end_k * dt,
           "last_growth_time": growth_k * dt, "set_by": None, "set_reason": None}
    if set_k is not None and by_limit:
        out["set_by"] = "learning_max_s"
        out["set_reason"] = (
            f"learning time {params.learning_duration_s:g} s passed at "
            f"{out['learning_end_time']:.3f} s; Coll_Ident still grew by more than "
            f"{100 * params.learning_growth_tol:g} % within {window:g} s (last growth at "
            f"{out['last_growth_time']:.3f} s): learning ended at its upper bound "
            f"learning_max_s, {params.learning_max_samples * dt:g} s")
    elif set_k is not None:
        out["set_by"] = "stable estimate"
        waited = (set_k - (learn_end_k if learn_end_k is not None else set_k)) * dt
        out["set_reason"] = (
            f"learning time {params.learning_duration_s:g} s passed at "
            f"{out['learning_end_time']:.3f} s; no Coll_Ident grew by more than "
            f"{100 * params.learning_growth_tol:g} % for {window:g} s (last growth at "
            f"{out['last_growth_time']:.3f} s)"
            + (f": waited {waited:.3f} s for a reliable estimate" if waited > 0 else ""))
    elif learn_end_k is not None:
        out["set_reason"] = (f"learning time passed at {out['learning_end_time']:.3f} s; "
                             f"waiting for no Coll_Ident growth over {window:g} s "
                             f"(last growth at {out['last_growth_time']:.3f} s)")
    return out


def check_run_inputs(n: int, measured_current, model_current, adapt_request=None,
                     supervision_scale=None):
    """Check the arrays of a whole run; return them as float (T, n), (T, n), the request
    (T,) or None and the supervision scale as float (T,) or None.

    Raises ``ValueError`` naming the argument whose shape is wrong.
    """
    meas = np.asarray(measured_current, dtype=float)
    model = np.asarray(model_current, dtype=float)
    for name, arr in (("measured_current", meas), ("model_current", model)):
        if arr.ndim != 2 or arr.shape[1] != n:
            raise ValueError(f"{name}: expected shape (T, {n}), got {arr.shape}")
    if meas.shape != model.shape:
        raise ValueError(f"model_current: shape {model.shape} differs from "
                         f"measured_current {meas.shape}")
    req = None
    if adapt_request is not None:
        req = np.asarray(adapt_request).reshape(-1)
        if req.shape[0] != meas.shape[0]:
            raise ValueError(f"adapt_request: expected {meas.shape[0]} samples, "
                             f"got {req.shape[0]}")
    scale = None
    if supervision_scale is not None:
        scale = np.asarray(supervision_scale, dtype=float).reshape(-1)
        if scale.shape[0] != meas.shape[0]:
            raise ValueError(f"supervision_scale: expected {meas.shape[0]} samples, "
                             f"got {scale.shape[0]}")
    return meas, model, req, scale


def per_joint_arrays(columns) -> dict[str, np.ndarray]:
    """The per-joint outputs (lists in the order of ``PER_JOINT_OUTPUTS``) as arrays by name."""
    return {s.name: np.array(c, dtype=TRACE_DTYPES[s.kind])
            for s, c in zip(PER_JOINT_OUTPUTS, columns, strict=True)}


def as_vector(name: str, value, n: int) -> list[float]:
    """``value`` as a list of n floats; ``ValueError`` naming ``name`` otherwise."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1:
        raise ValueError(f"{name}: expected shape ({n},), got {arr.shape}")
    arr = arr.reshape(-1)
    if arr.shape[0] != n:
        raise ValueError(f"{name}: expected {n} values, got {arr.shape[0]}")
    return arr.tolist()
