"""The noise statistics of the collision sensor's motion FSM (Section 3.2.1).

Step 3 of :mod:`vcs_fmu.sensor` tests the derivative error e = dI/dt - dI_DM/dt
against the noise limits mu +/- noise_k sigma; step 10 lets a steady or moving
sample that crossed no threshold teach mu and sigma (and, when steady, the
residue-noise variance under the floor of eq. 14's Coll_bias). Each function
works on one joint (a :class:`vcs_fmu.sensor_state._Joint`) in place, with the
floating-point operations of the C core in the same order.
"""

from __future__ import annotations

import math

from vcs_fmu.sensor_state import _Joint

__all__ = ["noise_sigma", "noise_statistics"]


def noise_sigma(j: _Joint, floor: float) -> float:
    """Step 3: sigma of the derivative error, never below ``floor`` (the joint's
    ``noise_floor``, Section 3.2.1)."""
    sigma = math.sqrt(j.var)
    return floor if sigma < floor else sigma


def noise_statistics(j: _Joint, dev: float, band: float, steady: bool, weight: float,
                     start_samples: int) -> None:
    """Step 10, a steady or moving sample: mu and sigma of Section 3.2.1 learn
    e - mu clipped to the noise limits (Remark 2: a plain mean and variance of
    the first ``start_samples``, then the exponential ``weight``, dt / noise_tau_s);
    a steady one also the residue noise of step 5."""
    dv = dev if dev <= band else band
    if dv < -band:
        dv = -band
    a_n = weight
    w = a_n
    if j.n_stat < start_samples:
        j.n_stat += 1
        if 1.0 / j.n_stat > a_n:
            w = 1.0 / j.n_stat
    j.mu += w * dv
    j.var += w * (dv * dv - j.var)
    if steady:
        w = a_n
        if j.n_ss < start_samples:
            j.n_ss += 1
            if 1.0 / j.n_ss > a_n:
                w = 1.0 / j.n_ss
        j.var_ss += w * (dv * dv - j.var_ss)
