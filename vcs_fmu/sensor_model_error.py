"""The model-error estimators of the collision sensor: step 4 of :mod:`vcs_fmu.sensor`.

Indri et al. (2017), Section 3.1, eqs. (7) to (11): the part of the residue
R = I_f - I_DM,f that the internal dynamic model cannot explain, estimated on
line per joint and per motion state, so that the threshold of eq. (4) is
m_err + Coll_bias.

- Steady, eqs. (7), (8): :func:`model_error_steady`.
- Moving, or the first unsteady sample, eqs. (9) to (11):
  :func:`model_error_unsteady`, on the ring buffers of :func:`unsteady_estimate`.
- Unsafe (reversing, reversing_dm, impulse): :func:`model_error_unsafe`, the
  m_err of the samples before the unsafe episode grown with I_DM's change
  since it began; the unsafe sample enters eqs. (9) to (11) after the test
  (step 10 of :mod:`vcs_fmu.sensor`).

Each function advances the estimator state of one joint (a
:class:`vcs_fmu.sensor_state._Joint`) in place, with the floating-point
operations of the C core's ``vcs_sensor.c`` in the same order.
"""

from __future__ import annotations

import math

from vcs_fmu.params import SensorParams
from vcs_fmu.sensor_state import STEADY, JointState, _Joint

__all__ = [
    "model_error_steady",
    "model_error_unsafe",
    "model_error_unsteady",
    "unsteady_estimate",
]


def model_error_steady(j: _Joint, prev: JointState | None, r_abs: float, learn: bool,
                       ts_samples: int) -> float:
    """Step 4, steady: ERR_ss of eq. (7), held for T_s by eq. (8). Without
    ``learn`` the estimate holds, and the next sample that learns starts eq. (7)
    afresh, as the first sample of a sensor does (abs(R(t_ss)) its own)."""
    if not learn:
        j.ss_restart = True
        return j.m_ss
    if prev != STEADY or j.ss_restart:
        # entering the steady state at t_ss
        j.ss_rt = j.r_prev if j.init and not j.ss_restart else r_abs
        j.ss_restart = False
        j.ss_max = r_abs
        j.ss_sum = 0.0
        j.ss_n = 0
    if r_abs > j.ss_max:
        j.ss_max = r_abs
    j.ss_sum += j.ss_max
    j.ss_n += 1
    err_ss = (j.ss_rt + j.ss_sum) / (j.ss_n + 1)             # eq. (7)
    if (j.ss_n - 1) % ts_samples == 0:
        j.m_ss = err_ss                                         # eq. (8)
    return j.m_ss



def model_error_unsteady(p: SensorParams, j: _Joint, r_abs: float, entering: bool,
                         flagged: bool) -> float:
    """Step 4, a moving sample or the first unsteady one: m_err of eq. (9) with
    this sample. The estimator keeps the sample unless ``flagged`` (the envelope
    flagged it, or the sample teaches nothing: supervision scale not 1)."""
    if entering:
        j.us_max = 0.0               # err_us restarts with the unsteady interval
    err_us = r_abs if r_abs > j.us_max else j.us_max
    est_err = unsteady_estimate(p, j, r_abs, keep=not flagged)
    m_err = p.delta * est_err + (1.0 - p.delta) * err_us          # eq. (9)
    if not flagged:
        j.m_us = m_err
    return m_err



def unsteady_estimate(p: SensorParams, j: _Joint, r_abs: float, keep: bool) -> float:
    """Eqs. (10), (11) with this sample's err_us in the ring buffers: est_err.
    With ``keep`` the sample stays in err_us and the buffers."""
    buf_len = p.us_buffer_len
    err_us = r_abs if r_abs > j.us_max else j.us_max
    pos = j.buf_pos
    sum_err = j.sum_err
    sum_dev = j.sum_dev
    count = j.buf_n
    if count == buf_len:
        sum_err -= j.buf_err[pos]
        sum_dev -= j.buf_dev[pos]
    else:
        count += 1
    sum_err += err_us
    big_err = sum_err / count                                   # eq. (11)
    d = big_err - err_us
    d2 = d * d
    sum_dev += d2
    if keep:
        j.us_max = err_us
        j.buf_err[pos] = err_us
        j.buf_dev[pos] = d2
        j.sum_err = sum_err
        j.sum_dev = sum_dev
        j.buf_n = count
        j.buf_pos = pos + 1 if pos + 1 < buf_len else 0
    mean_dev = sum_dev / count
    if mean_dev < 0.0:
        mean_dev = 0.0               # running-sum round-off
    return big_err + 3.0 * math.sqrt(mean_dev)                  # eq. (10)


def model_error_unsafe(p: SensorParams, j: _Joint, entering: bool) -> float:
    """Step 4, an unsafe sample: the m_err of the samples before the unsafe episode
    (``entering``: this sample begins it), grown by ``unsafe_model_ratio`` times the
    change of the filtered I_DM since the episode began (a model error scales the
    current the model predicts)."""
    if entering:
        j.u_ym0 = j.ym
    return j.m_us + p.unsafe_model_ratio * abs(j.ym - j.u_ym0)
