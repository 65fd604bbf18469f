"""ctypes binding of the drives' per-step arithmetic in C (``csrc/vcs_drives.c``).

:class:`drake_plant.plant.drives.ArmDrivesAndController` does, at every control
period, some forty small numpy operations per joint block (encoders, velocity
filter, PID with anti-windup, saturation, current loop, noise, quantisation,
friction). Each numpy call on six numbers costs about a microsecond of Python;
the same arithmetic in C costs well under one. :class:`DrivesKernel` binds the C
functions once to the system's constants, tables and fixed buffers (addresses
taken once: ``ndarray.ctypes.data`` costs about a microsecond per use), so a
step is a copy of the inputs into the buffers and one or two ctypes calls.

The numpy code stays the reference (``backend="numpy"``); the C code does the
same operations in the same order, and the results are equal to the last bit
(``tests/test_drives_c.py``). One exception is kept in numpy: ``np.tanh`` of
the friction, whose SIMD implementation differs from the C library's ``tanh``
in the last bit on this kind of machine (AVX-512), so the caller computes it
with numpy into :attr:`DrivesKernel.tanh_v`.

The library is built with the package, with the flags of the sensor's C core
(:data:`vcs_fmu.native.C_FLAGS`, ``core``: no FMA contraction, no fast-math), and
loaded from it (:mod:`vcs_fmu.native`); a missing or stale one is a
:class:`~vcs_fmu.native.NativeLibraryError`. :func:`compile_drives` compiles a
copy into a cache folder (tests of the build itself).
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from drake_plant.plant.native_library import DRIVES
from vcs_fmu.native import compile_cached, library_path, load_library

__all__ = ["CSRC", "DrivesKernel", "compile_drives", "load_drives"]

#: Folder of the C sources.
CSRC = DRIVES.src_dir

#: ``mode`` of ``vcs_drives_update`` (vcs_drives.h).
NORMAL, ENCODERS, REGULATE, OFF = 0, 1, 2, 3

_P = ctypes.POINTER(ctypes.c_double)
_U8 = ctypes.POINTER(ctypes.c_uint8)


class _Drives(ctypes.Structure):
    """Mirror of ``VcsDrives`` (vcs_drives.h); its size is checked against the C one."""

    _fields_ = [
        ("n", ctypes.c_int32), ("quantise", ctypes.c_int32), ("has_adapt", ctypes.c_int32),
        ("pad_", ctypes.c_int32),
        ("n_samples", ctypes.c_int64), ("noise_rows", ctypes.c_int64),
        ("dt_s", ctypes.c_double), ("vel_lag", ctypes.c_double),
        ("current_lag", ctypes.c_double), ("adapt_request_s", ctypes.c_double),
        ("warmup_start", ctypes.c_double), ("warmup_tau_s", ctypes.c_double),
        ("drift_per_hour", ctypes.c_double),
        ("kp", _P), ("ki", _P), ("kd", _P), ("aw_gain", _P), ("i_max", _P),
        ("enc_on", _U8), ("enc_inv", _P), ("enc_step_rad", _P),
        ("quant", _P), ("inv_quant", _P),
        ("k_i", _P), ("coulomb_nm", _P), ("viscous_nm_s", _P),
        ("elastic", _U8),
        ("ref_q", _P), ("ref_qd", _P), ("i_dm_table", _P), ("noise", _P),
        ("x", _P), ("theta", _P), ("omega", _P),
        ("q_ref", _P), ("qd_ref", _P), ("i_dm", _P), ("reaction", _P),
        ("out", _P), ("v", _P), ("tanh_v", _P), ("tau", _P),
    ]


def compile_drives(out_dir: str | Path | None = None, cc: str | None = None) -> Path:
    """Compile ``vcs_drives.c`` into a shared library (cached) and return its path.

    Raises
    ------
    vcs_fmu.native.NativeLibraryError
        No C compiler (one line), or the compilation failed.
    """
    return compile_cached(DRIVES, cc, out_dir=out_dir)


_LIBS: dict[str, ctypes.CDLL] = {}


def load_drives(path: str | Path | None = None) -> ctypes.CDLL:
    """Load the drives' library (default: the package's) and declare its functions.

    Raises
    ------
    NativeLibraryError
        The package's library is missing, stale or does not load.
    """
    path = str(path if path is not None else library_path("vcs_drives"))
    if path in _LIBS:
        return _LIBS[path]
    lib = load_library("vcs_drives", path)
    lib.vcs_drives_struct_size.restype = ctypes.c_int64
    lib.vcs_drives_struct_size.argtypes = []
    lib.vcs_drives_update.restype = ctypes.c_int
    lib.vcs_drives_update.argtypes = [ctypes.c_void_p, ctypes.c_int]
    lib.vcs_drives_torque.restype = None
    lib.vcs_drives_torque.argtypes = [ctypes.c_void_p]
    if lib.vcs_drives_struct_size() != ctypes.sizeof(_Drives):
        raise RuntimeError(f"{path}: VcsDrives is {lib.vcs_drives_struct_size()} bytes, "
                           f"its mirror in cdrives.py {ctypes.sizeof(_Drives)}")
    _LIBS[path] = lib
    return lib


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


class DrivesKernel:
    """The C functions bound to one drives system's constants, tables and buffers.

    Parameters
    ----------
    n : int
        Joints.
    dt_s, vel_lag, current_lag : float
        Control period (s) and the poles of the velocity filter and current loop.
    adapt_request_s : float or None
        Time from which ``adapt_request`` is 1 (None: never).
    warmup : tuple of float
        ``(w_0, tau_w in s, drift per hour)`` of the friction's warm-up factor.
    per_joint : dict of arrays
        ``kp, ki, kd, aw_gain, i_max, enc_on, enc_inv, enc_step_rad, quant,
        inv_quant, k_i, coulomb_nm, viscous_nm_s, elastic`` (length n each;
        ``enc_on`` and ``elastic`` boolean).
    quantise : bool
        Quantise the measured current.
    ref_q, ref_qd, i_dm_table : ndarray, shape (N, n)
        The cycle's reference and I_DM tables.
    noise : ndarray, shape (rows, n)
        The current sensor's noise, one row per step.
    state_size : int
        Size of the drives' discrete state (10 n + 6).
    lib : path, optional
        Library to use (default: the package's).

    Attributes
    ----------
    x, theta, omega, q_ref, qd_ref, i_dm, reaction, out, v, tanh_v, tau : ndarray
        The buffers the C functions read and write, to be filled in place.
    """

    def __init__(self, n: int, dt_s: float, vel_lag: float, current_lag: float,
                 adapt_request_s: float | None, warmup: tuple[float, float, float],
                 per_joint: dict, quantise: bool, ref_q: np.ndarray, ref_qd: np.ndarray,
                 i_dm_table: np.ndarray, noise: np.ndarray, state_size: int,
                 lib: str | Path | None = None) -> None:
        self._lib = load_drives(lib)
        keep = {}
        s = _Drives()
        s.n, s.quantise = n, int(bool(quantise))
        s.has_adapt = int(adapt_request_s is not None)
        s.adapt_request_s = 0.0 if adapt_request_s is None else float(adapt_request_s)
        s.dt_s, s.vel_lag, s.current_lag = float(dt_s), float(vel_lag), float(current_lag)
        s.warmup_start, s.warmup_tau_s, s.drift_per_hour = (float(w) for w in warmup)

        def bind(field: str, a: np.ndarray, shape: tuple) -> np.ndarray:
            if a.shape != shape:
                raise ValueError(f"DrivesKernel {field}: shape {a.shape}, expected {shape}")
            keep[field] = a
            ptype = _U8 if a.dtype == np.uint8 else _P
            setattr(s, field, a.ctypes.data_as(ptype))
            return a

        for field in ("kp", "ki", "kd", "aw_gain", "i_max", "enc_inv", "enc_step_rad", "quant",
                      "inv_quant", "k_i", "coulomb_nm", "viscous_nm_s"):
            bind(field, _f64(np.broadcast_to(per_joint[field], (n,))), (n,))
        for field in ("enc_on", "elastic"):
            bind(field, np.ascontiguousarray(np.broadcast_to(per_joint[field], (n,)),
                                             dtype=np.uint8), (n,))
        ref_q, ref_qd, i_dm_table = _f64(ref_q), _f64(ref_qd), _f64(i_dm_table)
        s.n_samples = ref_q.shape[0]
        for field, table in (("ref_q", ref_q), ("ref_qd", ref_qd), ("i_dm_table", i_dm_table)):
            bind(field, table, (s.n_samples, n))
        noise = _f64(noise)
        s.noise_rows = noise.shape[0]
        bind("noise", noise, (s.noise_rows, n))
        self.x = bind("x", np.zeros(state_size), (state_size,))
        self.out = bind("out", np.zeros(state_size), (state_size,))
        self.qv = np.zeros(2 * n)       # arm state [q, v]: theta, omega of a rigid arm
        self.theta, self.omega = self.qv[:n], self.qv[n:]
        bind("theta", self.theta, (n,))
        bind("omega", self.omega, (n,))
        for field in ("q_ref", "qd_ref", "i_dm", "v", "tanh_v", "tau"):
            setattr(self, field, bind(field, np.zeros(n), (n,)))
        self.reaction = bind("reaction", np.zeros(5), (5,))
        self._arrays = keep             # the C struct points into these: keep them alive
        self._struct = s
        # A ctypes object for the struct's address: converted faster per call than an int.
        self._address = ctypes.c_void_p(ctypes.addressof(s))
        self._update = self._lib.vcs_drives_update
        self._torque = self._lib.vcs_drives_torque

    def bind_motor_buffers(self, theta: np.ndarray, omega: np.ndarray) -> None:
        """Read the motor positions and velocities from ``theta`` and ``omega``
        (elastic joints: the rotors' state, filled in by the caller) instead of the
        arm state buffer :attr:`qv`."""
        for field, a in (("theta", theta), ("omega", omega)):
            if a.dtype != np.float64 or a.shape != (self._struct.n,) or not a.flags.c_contiguous:
                raise ValueError(f"DrivesKernel {field}: expected a C-contiguous float64 "
                                 f"array of {self._struct.n}")
            self._arrays[field] = a
            setattr(self._struct, field, a.ctypes.data_as(_P))
        self.theta, self.omega = theta, omega

    def update(self, mode: int) -> None:
        """``vcs_drives_update`` on the bound buffers (``NORMAL``, ``ENCODERS``, ``REGULATE``,
        ``OFF``)."""
        if self._update(self._address, mode) != 0:
            raise ValueError(f"vcs_drives_update: unknown mode {mode}")

    def torque(self) -> None:
        """``vcs_drives_torque`` on the bound buffers: :attr:`tau` from :attr:`x`,
        :attr:`v` and :attr:`tanh_v`."""
        self._torque(self._address)
