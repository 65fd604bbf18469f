"""The low-pass filter of the sensor's pre-processing (Sections 3.2 and 5, step 1).

Both currents of a joint go through the same Butterworth low-pass
(:func:`design_lowpass`), run as second-order sections in transposed direct
form II and started at steady state on the first sample. The C core runs the
same operations in the same order.
"""

from __future__ import annotations

import math

import numpy as np

from vcs_fmu.params import SensorParams

__all__ = ["design_lowpass", "filter_step", "filter_step_pair", "filter_steady_start",
           "residue_noise_ratio"]


def design_lowpass(params: SensorParams) -> np.ndarray:
    """Butterworth low-pass of Section 3.2 as second-order sections.

    Parameters
    ----------
    params : SensorParams
        Uses ``filter_order``, ``filter_cutoff_hz`` and ``dt``.

    Returns
    -------
    sos : ndarray, shape (n_sections, 6)
        Rows ``[b0, b1, b2, 1, a1, a2]`` of :func:`scipy.signal.butter` with
        ``fs = 1/dt`` (bilinear transform with frequency pre-warping, so the
        -3 dB point is exactly at the cut-off).
    """
    from scipy import signal  # here: scipy.signal takes a second to import

    return signal.butter(params.filter_order, params.filter_cutoff_hz,
                         btype="low", fs=1.0 / params.dt, output="sos")


def residue_noise_ratio(sos, params: SensorParams) -> float:
    """sigma_R / sigma_dR/dt of white noise through the low-pass, dimension s.

    From the filter's impulse response h over 20 / (f_c dt) samples:
    dt sqrt(sum h^2 / sum (h_k - h_(k-1))^2), the ratio of the residue's noise
    to the noise of its backward-difference derivative (1 / (2 pi f_c) for a
    second-order Butterworth well below Nyquist). ``sos`` rows are
    (b0, b1, b2, a1, a2).
    """
    n = int(math.ceil(20.0 / (params.filter_cutoff_hz * params.dt)))
    z = [0.0] * (2 * len(sos))
    prev = 0.0
    s0 = 0.0
    s1 = 0.0
    for k in range(n):
        y = filter_step(sos, z, 1.0 if k == 0 else 0.0)
        s0 += y * y
        d = y - prev
        s1 += d * d
        prev = y
    return params.dt * math.sqrt(s0 / s1)


def filter_steady_start(sos, z, x0: float) -> None:
    """Set transposed-DF-II section states to the steady state of input x0."""
    x = x0
    q = 0                                   # z[q], z[q + 1]: the section's two states
    for b0, b1, b2, a1, a2 in sos:
        y = x * ((b0 + b1 + b2) / (1.0 + a1 + a2))
        z1 = b2 * x - a2 * y
        z0 = b1 * x - a1 * y + z1
        z[q] = z0
        z[q + 1] = z1
        x = y
        q += 2


def filter_step(sos, z, x: float) -> float:
    """One sample through the cascade of sections (transposed direct form II)."""
    q = 0                                   # z[q], z[q + 1]: the section's two states
    for b0, b1, b2, a1, a2 in sos:
        y = b0 * x + z[q]
        z[q] = b1 * x - a1 * y + z[q + 1]
        z[q + 1] = b2 * x - a2 * y
        x = y
        q += 2
    return x


def filter_step_pair(sos, z_a, z_b, x_a: float, x_b: float) -> tuple[float, float]:
    """Two signals, one sample each, through the same cascade: ``filter_step`` of
    both (the same operations in the same order), in one pass over the sections."""
    q = 0                                   # z[q], z[q + 1]: the section's two states
    for b0, b1, b2, a1, a2 in sos:
        y = b0 * x_a + z_a[q]
        z_a[q] = b1 * x_a - a1 * y + z_a[q + 1]
        z_a[q + 1] = b2 * x_a - a2 * y
        x_a = y
        y = b0 * x_b + z_b[q]
        z_b[q] = b1 * x_b - a1 * y + z_b[q + 1]
        z_b[q + 1] = b2 * x_b - a2 * y
        x_b = y
        q += 2
    return x_a, x_b
