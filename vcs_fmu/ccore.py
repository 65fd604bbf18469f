"""ctypes binding of the C core (``vcs_fmu/csrc``): the sensor's fast path.

The C core is what the FMU ships; this binding runs it without FMI, with the
interface of :class:`vcs_fmu.sensor.VirtualCollisionSensor`. It is the sensor
of ``vcs simulate`` (by default), ``vcs replay``, the campaigns and
:class:`vcs_fmu.drake.CoreCollisionSensorSystem`, and the back-to-back tests
compare it with the Python reference sample by sample. The shared library is
built with the package and loaded from it (:mod:`vcs_fmu.native`); a missing or
stale one is a :class:`~vcs_fmu.native.NativeLibraryError`. :func:`compile_core`
compiles variants (other flags, sanitizers) into a cache folder for tests.

Examples
--------
>>> from vcs_fmu import SensorParams
>>> from vcs_fmu.ccore import CSensor
>>> sensor = CSensor(SensorParams(n_joints=2))          # doctest: +SKIP
>>> trace = sensor.run(measured, model)                  # doctest: +SKIP
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from vcs_fmu.envelope import EnvelopeMode
from vcs_fmu.native import (
    C_FLAGS,
    CORE,
    CORE_HEADERS,
    CORE_SOURCES,
    NativeLibraryError,
    compile_cached,
    find_c_compiler,
    library_path,
    load_library,
)
from vcs_fmu.params import PER_JOINT_FIELDS, SensorParams
from vcs_fmu.sensor import (
    AdaptState,
    SensorSample,
    SensorTrace,
    check_run_inputs,
    set_record,
)
from vcs_fmu.signals import OUTPUTS, PER_JOINT_OUTPUTS, TRACE_DTYPES, packed_size

__all__ = [
    "BoundStepper",
    "CORE_HEADERS",
    "CORE_SOURCES",
    "CSRC",
    "C_FLAGS",
    "CSensor",
    "compile_core",
    "design_lowpass",
    "find_c_compiler",
    "load_core",
    "NativeLibraryError",
    "param_names",
    "param_table",
]

#: Folder of the C sources.
CSRC = Path(__file__).resolve().parent / "csrc"

_MAX_SECTIONS = 4


def compile_core(out_dir: str | Path | None = None, cc: str | None = None,
                 extra_flags: tuple[str, ...] = ()) -> Path:
    """Compile the C core (:data:`CORE_SOURCES`) with more flags (sanitizers, say) into a
    shared library cached by the hash of what it is made from, and return its path
    (:func:`vcs_fmu.native.compile_cached`).

    Parameters
    ----------
    out_dir : path, optional
        Where to put the library (default: a cache folder, :func:`vcs_fmu.native.cache_dir`).
    cc : str, optional
        C compiler command (default :func:`find_c_compiler`).
    extra_flags : tuple of str
        More compiler flags (for example sanitizers).

    Raises
    ------
    NativeLibraryError
        No C compiler, or the compilation failed.
    """
    return compile_cached(CORE, cc, extra_flags, out_dir)


class _ParamError(ctypes.Structure):
    _fields_ = [("field", ctypes.c_char_p), ("joint", ctypes.c_int), ("what", ctypes.c_char_p)]


class _JointOutput(ctypes.Structure):
    """``VcsJointOutput``: doubles for float outputs, int32 for flags and codes."""

    _fields_ = [(s.name, ctypes.c_double if s.kind == "float" else ctypes.c_int32)
                for s in PER_JOINT_OUTPUTS]


class _TraceBuffers(ctypes.Structure):
    """``VcsTraceBuffers``: one pointer per output, in the order of a trace."""

    _fields_ = [(s.name, ctypes.c_void_p) for s in OUTPUTS]


class _ParamInfo(ctypes.Structure):
    """``VcsParamInfo``: a row of the C core's parameter table."""

    _fields_ = [("name", ctypes.c_char_p), ("type", ctypes.c_int), ("per_joint", ctypes.c_int),
                ("default_value", ctypes.c_double)]


class _Capacities(ctypes.Structure):
    """``VcsCapacities``: what an instance is created for (NULL allocator: calloc)."""

    _fields_ = [("n_joints", ctypes.c_int32), ("max_buffer_len", ctypes.c_int32),
                ("envelope_capacity", ctypes.c_int32), ("alloc", ctypes.c_void_p),
                ("free", ctypes.c_void_p), ("mem_env", ctypes.c_void_p)]


#: ``VcsParamType`` codes of the parameter table.
PARAM_REAL, PARAM_INT, PARAM_BOOL = 0, 1, 2


#: Element types of the C trace buffers, by signal kind (flags are uint8 in C).
_BUFFER_DTYPES = {"float": np.float64, "bool": np.uint8, "enum": np.int8}

_LIBS: dict[str, ctypes.CDLL] = {}


def load_core(path: str | Path | None = None) -> ctypes.CDLL:
    """Load the C core (default: the package's, :func:`vcs_fmu.native.library_path`) and
    declare its functions.

    Raises
    ------
    NativeLibraryError
        The package's library is missing, stale or does not load.
    """
    path = str(path if path is not None else library_path("vcs_core"))
    if path in _LIBS:
        return _LIBS[path]
    lib = load_library("vcs_core", path)
    vp, i32, i64, d = ctypes.c_void_p, ctypes.c_int32, ctypes.c_int64, ctypes.c_double
    sig = {
        "vcs_sensor_new": (vp, [ctypes.POINTER(_Capacities)]),
        "vcs_sensor_memory_size": (ctypes.c_size_t, [ctypes.POINTER(_Capacities)]),
        "vcs_sensor_envelope_mode": (ctypes.c_int, [vp]),
        "vcs_sensor_envelope_standby": (ctypes.c_int, [vp]),
        "vcs_sensor_envelope_armed": (ctypes.c_int, [vp]),
        "vcs_sensor_free": (None, [vp]),
        "vcs_param_set_real": (ctypes.c_int, [vp, ctypes.c_int, i32, d]),
        "vcs_param_set_int": (ctypes.c_int, [vp, ctypes.c_int, i32, i32]),
        "vcs_param_get_real": (ctypes.c_int, [vp, ctypes.c_int, i32, ctypes.POINTER(d)]),
        "vcs_param_get_int": (ctypes.c_int, [vp, ctypes.c_int, i32, ctypes.POINTER(i32)]),
        "vcs_sensor_restore_defaults": (None, [vp]),
        "vcs_sensor_configure": (ctypes.c_int, [vp, ctypes.POINTER(_ParamError)]),
        "vcs_sensor_reset": (None, [vp]),
        "vcs_sensor_step": (ctypes.c_int, [vp, vp, vp, ctypes.c_int, d]),
        "vcs_sensor_run": (ctypes.c_int, [vp, i64, vp, vp, vp, vp, ctypes.c_int,
                                          ctypes.POINTER(_TraceBuffers)]),
        "vcs_sensor_output": (ctypes.POINTER(_JointOutput), [vp, i32]),
        "vcs_sensor_outputs_packed": (ctypes.c_int, [vp, vp]),
        "vcs_sensor_collision_any": (ctypes.c_int, [vp]),
        "vcs_sensor_adapt_state": (ctypes.c_int, [vp]),
        "vcs_sensor_sample_count": (i64, [vp]),
        "vcs_sensor_set_sample": (i64, [vp]),
        "vcs_sensor_learning_end_sample": (i64, [vp]),
        "vcs_sensor_growth_sample": (i64, [vp]),
        "vcs_sensor_set_by_limit": (ctypes.c_int, [vp]),
        "vcs_sensor_coll_ident": (d, [vp, i32]),
        "vcs_sensor_state_size": (ctypes.c_size_t, [vp]),
        "vcs_sensor_state_get": (ctypes.c_size_t, [vp, vp, ctypes.c_size_t]),
        "vcs_sensor_state_set": (ctypes.c_int, [vp, vp, ctypes.c_size_t]),
        "vcs_design_lowpass": (ctypes.c_int, [i32, d, d, vp]),
        "vcs_param_count": (ctypes.c_int, []),
        "vcs_param_info": (ctypes.POINTER(_ParamInfo), [ctypes.c_int]),
        "vcs_param_index": (ctypes.c_int, [ctypes.c_char_p]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args
    _LIBS[path] = lib
    return lib


def param_names(lib: ctypes.CDLL | None = None) -> list[str]:
    """Names of the parameters in the C core's table, in its order."""
    return [row["name"] for row in param_table(lib)]


def param_table(lib: ctypes.CDLL | None = None) -> list[dict]:
    """The C core's parameter table, in its order: per row ``name``, ``type`` ("real",
    "int" or "bool"), ``per_joint`` and ``default`` (a float, int or bool)."""
    lib = lib or load_core()
    rows = []
    for i in range(lib.vcs_param_count()):
        info = lib.vcs_param_info(i).contents
        kind = {PARAM_REAL: "real", PARAM_INT: "int", PARAM_BOOL: "bool"}[info.type]
        default = {"real": float, "int": int, "bool": bool}[kind](info.default_value)
        rows.append({"name": info.name.decode(), "type": kind,
                     "per_joint": bool(info.per_joint), "default": default})
    return rows


def design_lowpass(order: int, cutoff_hz: float, dt: float) -> np.ndarray:
    """The C core's Butterworth design: rows (b0, b1, b2, a1, a2)."""
    lib = load_core()
    buf = np.zeros((_MAX_SECTIONS, 5))
    n = lib.vcs_design_lowpass(order, cutoff_hz, dt, buf.ctypes.data)
    if n < 1:
        raise ValueError("filter_cutoff_hz: gives no valid low-pass filter")
    return buf[:n].copy()


#: Bit of the C core's adapt_request argument that carries the acknowledge input
#: (``VCS_ACKNOWLEDGE``; bit 0 is the adaptation request).
ACKNOWLEDGE = 2


def requests(adapt_request: bool, acknowledge: bool = False) -> int:
    """The C core's adapt_request argument: bit 0 the request, bit 1 acknowledge."""
    return (1 if adapt_request else 0) | (ACKNOWLEDGE if acknowledge else 0)


def _ptr(a: np.ndarray | None) -> int | None:
    return None if a is None else a.ctypes.data


class CSensor:
    """The C core with the interface of :class:`~vcs_fmu.sensor.VirtualCollisionSensor`
    (both satisfy :class:`vcs_fmu.interface.CollisionSensor`; the state snapshot of
    :meth:`get_state` is the core's serialisation, bytes).

    Parameters
    ----------
    params : SensorParams, optional
        Copied into the C instance's parameters (default ``SensorParams()``).
    buffer_capacity : int, optional
        Capacity of the unsteady-state buffers (default ``params.us_buffer_len``).
    envelope_capacity : int, optional
        Bins of the cycle envelope the instance can hold (default
        ``params.envelope_bins`` with ``cycle_envelope`` on, else 0).
    lib : path, optional
        Shared library to use (default: the package's).

    Raises
    ------
    ValueError
        The C core rejected a parameter (the message names it).

    Examples
    --------
    The C core gives the reference's flags, on the currents of a synthetic robot with a
    collision on joint 2 at 6.4 s:

    >>> import numpy as np
    >>> from vcs_fmu import SensorParams, VirtualCollisionSensor
    >>> from vcs_fmu.ccore import CSensor
    >>> from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision
    >>> trace = inject_collision(cyclic_currents(n_joints=2, cycles=4, seed=1), 6.4, joints=(1,))
    >>> params = SensorParams(n_joints=2, learning_cycles=2, cycle_period_s=2.0)
    >>> request = trace.time >= 0.5
    >>> c = CSensor(params).run(trace.measured_current, trace.model_current, request)
    >>> py = VirtualCollisionSensor(params).run(trace.measured_current, trace.model_current,
    ...                                         request)
    >>> bool(np.array_equal(c.collision, py.collision))
    True
    >>> float(trace.time[c.collision_any.argmax()])        # the first flag, s
    6.412
    """

    def __init__(self, params: SensorParams | None = None, buffer_capacity: int | None = None,
                 lib: str | Path | None = None, envelope_capacity: int | None = None) -> None:
        self.params = params if params is not None else SensorParams()
        self._lib = load_core(lib)
        n = self.params.n_joints
        cap = (buffer_capacity if buffer_capacity is not None
               else max(1, self.params.us_buffer_len))
        if envelope_capacity is None:
            envelope_capacity = self.params.envelope_bins if self.params.cycle_envelope else 0
        caps = _Capacities(n_joints=n, max_buffer_len=cap, envelope_capacity=envelope_capacity)
        self._h = self._lib.vcs_sensor_new(ctypes.byref(caps))
        if not self._h:
            raise MemoryError("vcs_sensor_new failed")
        for name, value in self.params.to_dict().items():
            self._set_param(name, value)
        err = _ParamError()
        if self._lib.vcs_sensor_configure(self._h, ctypes.byref(err)) != 0:
            field = err.field.decode()
            if err.joint:
                field += f"[{err.joint}]"
            raise ValueError(f"{field}: {err.what.decode()}")

    def _set_param(self, name: str, value) -> None:
        lib = self._lib
        idx = lib.vcs_param_index(name.encode())
        if idx < 0:
            raise ValueError(f"{name}: unknown to the C core")
        info = lib.vcs_param_info(idx).contents
        values = list(value) if name in PER_JOINT_FIELDS else [value]
        for j, v in enumerate(values):
            rc = (lib.vcs_param_set_real(self._h, idx, j, float(v)) if info.type == PARAM_REAL
                  else lib.vcs_param_set_int(self._h, idx, j, int(v)))
            if rc != 0:
                raise ValueError(f"{name}: the C core refused joint {j + 1}")

    def __del__(self) -> None:
        h = getattr(self, "_h", None)
        if h:
            self._lib.vcs_sensor_free(h)
            self._h = None

    # -- state -----------------------------------------------------------------
    def reset(self) -> None:
        """Return to the state after construction."""
        self._lib.vcs_sensor_reset(self._h)

    def get_state(self) -> bytes:
        """The serialised state (parameters included)."""
        size = self._lib.vcs_sensor_state_size(self._h)
        buf = ctypes.create_string_buffer(size)
        if self._lib.vcs_sensor_state_get(self._h, buf, size) != size:
            raise RuntimeError("vcs_sensor_state_get failed")
        return buf.raw

    def set_state(self, state: bytes) -> None:
        """Restore a state from :meth:`get_state`; ``ValueError`` if it does not fit."""
        buf = ctypes.create_string_buffer(state, len(state))
        if self._lib.vcs_sensor_state_set(self._h, buf, len(state)) != 0:
            raise ValueError("state: does not fit this sensor")

    @property
    def adapt_state(self) -> AdaptState:
        """Current state of the sensitivity FSM."""
        return AdaptState(self._lib.vcs_sensor_adapt_state(self._h))

    @property
    def coll_ident(self) -> np.ndarray:
        """Coll_Ident per joint (eq. 13), in A."""
        return np.array([self._lib.vcs_sensor_coll_ident(self._h, i)
                         for i in range(self.params.n_joints)])

    @property
    def set_time(self) -> float | None:
        """Time the Set service applied the learned sensitivity, in s (None before)."""
        k = self._lib.vcs_sensor_set_sample(self._h)
        return None if k < 0 else k * self.params.dt

    @property
    def envelope_mode(self) -> EnvelopeMode:
        """Mode of the cycle envelope (``vcs_fmu.envelope.OFF`` ... ``STANDBY``)."""
        return EnvelopeMode(self._lib.vcs_sensor_envelope_mode(self._h))

    @property
    def set_record(self) -> dict:
        """When the Set service applied and why, as
        :attr:`VirtualCollisionSensor.set_record`."""
        k = self._lib.vcs_sensor_set_sample(self._h)
        e = self._lib.vcs_sensor_learning_end_sample(self._h)
        return set_record(self.params, None if k < 0 else k, None if e < 0 else e,
                          self._lib.vcs_sensor_growth_sample(self._h),
                          bool(self._lib.vcs_sensor_set_by_limit(self._h)))

    @property
    def sample_count(self) -> int:
        """Samples processed since the last reset."""
        return self._lib.vcs_sensor_sample_count(self._h)

    # -- stepping ------------------------------------------------------------------
    def step(self, measured_current, model_current, adapt_request: bool = False,
             supervision_scale: float = 1.0, acknowledge: bool = False) -> SensorSample:
        """One sample, as :meth:`VirtualCollisionSensor.step`."""
        n = self.params.n_joints
        meas = np.ascontiguousarray(measured_current, dtype=float).reshape(-1)
        model = np.ascontiguousarray(model_current, dtype=float).reshape(-1)
        for name, a in (("measured_current", meas), ("model_current", model)):
            if a.shape[0] != n:
                raise ValueError(f"{name}: expected {n} values, got {a.shape[0]}")
        if self._lib.vcs_sensor_step(self._h, meas.ctypes.data, model.ctypes.data,
                                     requests(adapt_request, acknowledge),
                                     float(supervision_scale)) != 0:
            raise RuntimeError("vcs_sensor_step failed")
        outs = [self._lib.vcs_sensor_output(self._h, i).contents for i in range(n)]
        per_joint = {s.name: np.array([getattr(o, s.name) for o in outs],
                                      dtype=TRACE_DTYPES[s.kind]) for s in PER_JOINT_OUTPUTS}
        return SensorSample(**per_joint, collision_any=bool(per_joint["collision"].any()),
                            adapt_state=self.adapt_state,
                            envelope_standby=bool(self._lib.vcs_sensor_envelope_standby(self._h)),
                            envelope_armed=bool(self._lib.vcs_sensor_envelope_armed(self._h)))

    def step_packed(self, measured_current: np.ndarray, model_current: np.ndarray,
                    adapt_request: bool, out: np.ndarray, supervision_scale: float = 1.0,
                    acknowledge: bool = False) -> None:
        """One sample, every output written into ``out`` in the layout of ``signals``.

        For a host's inner loop (the Drake system): no checks; the currents are
        C-contiguous float64 arrays of n values, ``out`` one of 11 n + 4
        (:data:`vcs_fmu.signals.PACKED_OUTPUTS`).
        """
        lib = self._lib
        if lib.vcs_sensor_step(self._h, measured_current.ctypes.data,
                               model_current.ctypes.data,
                               requests(adapt_request, acknowledge),
                               float(supervision_scale)) != 0:
            raise RuntimeError("vcs_sensor_step failed")
        lib.vcs_sensor_outputs_packed(self._h, out.ctypes.data)

    def bound_stepper(self, measured_current: np.ndarray, model_current: np.ndarray,
                      out: np.ndarray) -> BoundStepper:
        """A stepper on fixed buffers, for a host's inner loop (the Drake system).

        Each call of the returned object's methods is one ctypes call on addresses
        taken once here (``ndarray.ctypes.data`` costs microseconds per use). The
        caller keeps the arrays alive and writes the inputs into them in place.

        Parameters
        ----------
        measured_current, model_current : ndarray of float64, shape (n,)
            Inputs of :meth:`BoundStepper.step`.
        out : ndarray of float64, shape (11 n + 4,)
            Outputs in the layout of ``signals`` (:data:`vcs_fmu.signals.PACKED_OUTPUTS`).
        """
        return BoundStepper(self, measured_current, model_current, out)

    @property
    def max_state_size(self) -> int:
        """The largest the serialised state (:meth:`get_state`) can be, in bytes: its size
        grows as the model-error buffers fill, up to ``us_buffer_len`` samples each, and
        with the cycle envelope on as its bins fill (up to ``envelope_bins``: 4 doubles
        per bin and joint, 3 int32 per bin)."""
        p = self.params
        now = int(self._lib.vcs_sensor_state_size(self._h))
        envelope = (4 * 8 * p.n_joints + 3 * 4) * p.envelope_bins if p.cycle_envelope else 0
        return now + 2 * p.n_joints * p.us_buffer_len * 8 + envelope

    @staticmethod
    def trace_buffers(T: int, n: int) -> dict[str, np.ndarray]:
        """Arrays for :meth:`run`'s ``out``: every output for T samples of n joints."""
        return {s.name: np.empty((T, n) if s.per_joint else T, dtype=_BUFFER_DTYPES[s.kind])
                for s in OUTPUTS}

    def run(self, measured_current, model_current, adapt_request=None,
            store: bool = True, out: dict[str, np.ndarray] | None = None,
            supervision_scale=None, acknowledge=None) -> SensorTrace | None:
        """Whole arrays through the batch entry point ``vcs_sensor_run``.

        Parameters
        ----------
        measured_current, model_current : array_like, shape (T, n)
            Currents in A.
        adapt_request : array_like of bool, shape (T,), optional
        store : bool
            False runs without storing any output (for benchmarks); returns None.
        out : dict, optional
            Arrays from :meth:`trace_buffers` with room for at least T samples,
            written instead of new ones (a host that runs block after block
            saves the page faults of fresh memory). The returned trace then
            holds views into them, overwritten by the next call with the same
            ``out``.
        supervision_scale : array_like of float, shape (T,), optional
            As :meth:`VirtualCollisionSensor.run` (default: 1).
        acknowledge : array_like of bool, shape (T,), optional
            As :meth:`VirtualCollisionSensor.run` (default: never).
        """
        n = self.params.n_joints
        meas, model, req, scale = check_run_inputs(n, measured_current, model_current,
                                                   adapt_request, supervision_scale)
        meas = np.ascontiguousarray(meas)
        model = np.ascontiguousarray(model)
        T = meas.shape[0]
        if req is not None:
            req = np.ascontiguousarray(req, dtype=np.uint8)
        if acknowledge is not None:
            ack = np.asarray(acknowledge).reshape(-1)
            if ack.shape[0] != T:
                raise ValueError(f"acknowledge: expected {T} samples, got {ack.shape[0]}")
            bits = np.where(ack.astype(bool), ACKNOWLEDGE, 0).astype(np.uint8)
            req = bits if req is None else (req | bits)
        if scale is not None:
            scale = np.ascontiguousarray(scale, dtype=np.float64)
        t0 = self.sample_count
        if not store:
            rc = self._lib.vcs_sensor_run(self._h, T, meas.ctypes.data, model.ctypes.data,
                                          _ptr(req), _ptr(scale), 0, None)
            if rc != 0:
                raise RuntimeError("vcs_sensor_run failed")
            return None
        if out is None:
            arrays = self.trace_buffers(T, n)
        else:
            arrays = {}
            for s in OUTPUTS:
                a = out[s.name]
                if (a.dtype != _BUFFER_DTYPES[s.kind] or a.shape[0] < T
                        or a.shape[1:] != ((n,) if s.per_joint else ())
                        or not a.flags.c_contiguous):
                    raise ValueError(f"out[{s.name!r}]: not a buffer of trace_buffers({T}, {n})")
                arrays[s.name] = a[:T]
        bufs = _TraceBuffers(*(_ptr(arrays[s.name]) for s in OUTPUTS))
        rc = self._lib.vcs_sensor_run(self._h, T, meas.ctypes.data, model.ctypes.data,
                                      _ptr(req), _ptr(scale), 0, ctypes.byref(bufs))
        if rc != 0:
            raise RuntimeError("vcs_sensor_run failed")
        # flags are 0 / 1 bytes: viewed as bool without a copy
        return SensorTrace(
            time=(t0 + np.arange(T)) * self.params.dt,
            **{s.name: arrays[s.name].view(TRACE_DTYPES[s.kind]) for s in OUTPUTS},
        )


class BoundStepper:
    """:meth:`CSensor.step_packed` on buffers fixed at creation
    (:meth:`CSensor.bound_stepper`)."""

    __slots__ = ("_sensor", "_arrays", "_step", "_packed", "_h", "_args", "_out")

    def __init__(self, sensor: CSensor, measured: np.ndarray, model: np.ndarray,
                 out: np.ndarray) -> None:
        n = sensor.params.n_joints
        for name, a, count in (("measured_current", measured, n), ("model_current", model, n),
                               ("out", out, packed_size(n))):
            if a.dtype != np.float64 or a.shape != (count,) or not a.flags.c_contiguous:
                raise ValueError(f"{name}: expected a C-contiguous float64 array of {count}")
        self._sensor = sensor               # keeps the handle alive
        self._arrays = (measured, model, out)
        lib = sensor._lib
        self._h = sensor._h
        self._step, self._packed = lib.vcs_sensor_step, lib.vcs_sensor_outputs_packed
        self._args = (measured.ctypes.data, model.ctypes.data)
        self._out = out.ctypes.data

    def step(self, adapt_request: bool, supervision_scale: float = 1.0,
             acknowledge: bool = False) -> None:
        """One sample from the bound inputs; every output written into ``out``."""
        if self._step(self._h, *self._args,
                      (1 if adapt_request else 0) | (ACKNOWLEDGE if acknowledge else 0),
                      supervision_scale) != 0:
            raise RuntimeError("vcs_sensor_step failed")
        self._packed(self._h, self._out)
