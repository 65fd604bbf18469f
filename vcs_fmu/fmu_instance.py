"""One instance of any FMI 2.0 or 3.0 co-simulation FMU, through fmpy.

:class:`FmuCoSimulation` gives vector access by variable name (FMI 2 scalars
``x[1]`` ... ``x[n]`` and FMI 3 arrays ``x`` look the same) and batches of
variables read or written with one FMI call per type. Nothing here knows Drake
or the sensor: :class:`vcs_fmu.drake.FmuSystem` is the Drake system on top of it,
:class:`vcs_fmu.drake.FmuSensorSystem` the sensor FMU on top of that.
"""

from __future__ import annotations

import ctypes
import dataclasses
import itertools
import logging
import shutil
import weakref
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FmuCoSimulation"]

_log = logging.getLogger("vcs_fmu.fmu")

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


class _Var:
    """Value references of a named (possibly vector) variable, and its type."""

    __slots__ = ("name", "vrs", "size", "type", "causality", "variability")

    def __init__(self, name, vrs, size, typ, causality, variability):
        self.name = name
        self.vrs = vrs
        self.size = size
        self.type = typ
        self.causality = causality
        self.variability = variability


@dataclasses.dataclass(frozen=True)
class _FmiType:
    """One FMI value type: the stem of its functions' names and its C type, in FMI 2 and in
    FMI 3, and the numpy type a value is returned as."""

    fmi2: tuple[str, type]
    fmi3: tuple[str, type]
    dtype: type

    def stem(self, fmi3: bool) -> str:
        return (self.fmi3 if fmi3 else self.fmi2)[0]

    def ctype(self, fmi3: bool) -> type:
        return (self.fmi3 if fmi3 else self.fmi2)[1]


_REAL = _FmiType(("Real", ctypes.c_double), ("Float64", ctypes.c_double), float)
_BOOL = _FmiType(("Boolean", ctypes.c_int), ("Boolean", ctypes.c_bool), bool)
_INT = _FmiType(("Integer", ctypes.c_int), ("Int32", ctypes.c_int32), np.int64)
_ENUM = _FmiType(("Integer", ctypes.c_int), ("Int64", ctypes.c_int64), np.int64)
#: The one table of FMI types: the model description's type name -> its FMI type.
_FMI_TYPES = {"Real": _REAL, "Float64": _REAL, "Boolean": _BOOL, "Integer": _INT,
              "Int32": _INT, "Enumeration": _ENUM}


def _fmi_type(v: _Var) -> _FmiType:
    t = _FMI_TYPES.get(v.type)
    if t is None:
        raise TypeError(f"{v.name}: type {v.type} not supported")
    return t


def _check(status: int, name: str) -> None:
    """Raise fmpy's ``FMICallException`` for a status above Warning, as fmpy does."""
    if status > 1:
        from fmpy.fmi1 import FMICallException

        raise FMICallException(function=name, status=status)


class _RawFmi:
    """The FMI functions of an FMU's library, the standard's raw level, for a host's inner
    loop: the library loaded by its path (the one fmpy loaded: one shared object, which
    stays loaded as long as this handle lives) and each function given its C signature.
    The caller checks the status each returns (:func:`_check`). With fmpy's call logger
    on (``fmiCallLogger``), fmpy's own method, which logs every call and raises on a
    failed one, stands in for it."""

    def __init__(self, library_path: str, fmu, fmi3: bool) -> None:
        self._lib = ctypes.CDLL(library_path)
        self._fmu = fmu
        self.fmi3 = fmi3
        self.prefix = "fmi3" if fmi3 else "fmi2"

    def function(self, name: str, argtypes: list):
        if getattr(self._fmu, "fmiCallLogger", None) is not None:
            return getattr(self._fmu, name)
        f = getattr(self._lib, name)
        f.argtypes = argtypes
        f.restype = ctypes.c_int
        return f

    def get_set(self, t: _FmiType):
        """``fmi2Get<T>`` / ``fmi2Set<T>`` (or FMI 3's), and their names."""
        vrs = ctypes.POINTER(ctypes.c_uint32 if self.fmi3 else ctypes.c_uint)
        values = ctypes.POINTER(t.ctype(self.fmi3))
        args = [ctypes.c_void_p, vrs, ctypes.c_size_t, values]
        if self.fmi3:
            args.append(ctypes.c_size_t)
        names = (f"{self.prefix}Get{t.stem(self.fmi3)}", f"{self.prefix}Set{t.stem(self.fmi3)}")
        return self.function(names[0], args), self.function(names[1], args), names

    def do_step(self):
        """``fmi2DoStep`` / ``fmi3DoStep`` and its name."""
        name = f"{self.prefix}DoStep"
        d = ctypes.c_double
        if self.fmi3:
            b = ctypes.POINTER(ctypes.c_bool)
            args = [ctypes.c_void_p, d, d, ctypes.c_bool, b, b, b, ctypes.POINTER(d)]
        else:
            args = [ctypes.c_void_p, d, d, ctypes.c_int]
        return self.function(name, args), name


def _c_memory():
    """The C library's ``calloc`` and ``free`` (the FMI 2 memory callbacks), with their
    signatures."""
    import ctypes.util
    import sys

    libc = ctypes.CDLL("msvcrt" if sys.platform == "win32" else ctypes.util.find_library("c"))
    calloc, free = libc.calloc, libc.free
    calloc.argtypes, calloc.restype = [ctypes.c_size_t, ctypes.c_size_t], ctypes.c_void_p
    free.argtypes, free.restype = [ctypes.c_void_p], None
    return calloc, free


class _Batch:
    """Several variables read or written with one FMI call per type, arrays made once.

    For a host's inner loop: :meth:`get_into` fills a float vector with the
    variables in their order (Booleans as 0.0 / 1.0), :meth:`set_from` takes
    one (Booleans true above 0.5), each with one ``fmi2GetReal`` /
    ``fmi3GetFloat64`` ... per FMI type instead of one per variable.
    """

    def __init__(self, sim: FmuCoSimulation, variables: Sequence[_Var]) -> None:
        self._groups = []
        fmi3 = sim.fmi3
        at = 0
        by_type: dict[_FmiType, tuple[list[int], list[int]]] = {}
        for v in variables:
            vrs, where = by_type.setdefault(_fmi_type(v), ([], []))
            vrs.extend(v.vrs)
            where.extend(range(at, at + v.size))
            at += v.size
        self.size = at
        for t, (vrs, where) in by_type.items():
            count = len(where)
            vr_arr = ((ctypes.c_uint32 if fmi3 else ctypes.c_uint) * len(vrs))(*vrs)
            values = (t.ctype(fmi3) * count)()
            view = np.ctypeslib.as_array(values)
            args = (sim.fmu.component, vr_arr, len(vrs), values) + ((count,) if fmi3 else ())
            getter, setter, (get_name, set_name) = sim.raw.get_set(t)
            self._groups.append((t is _BOOL, np.array(where), view, args,
                                 getter, get_name, setter, set_name))

    def get_into(self, out: np.ndarray) -> np.ndarray:
        for _bool, where, view, args, getter, get_name, _s, _n in self._groups:
            status = getter(*args)
            if status:
                _check(status, get_name)
            out[where] = view
        return out

    def set_from(self, u: np.ndarray) -> None:
        for is_bool, where, view, args, _g, _n, setter, set_name in self._groups:
            vals = u[where]
            view[:] = vals > 0.5 if is_bool else vals
            status = setter(*args)
            if status:
                _check(status, set_name)


class FmuCoSimulation:
    """One co-simulation instance of an FMI 2.0 or 3.0 FMU, through fmpy.

    Parameters
    ----------
    filename : path
        The ``.fmu`` file.
    instance_name : str
        Instance name passed to the FMU.
    start_values : mapping, optional
        Variable name -> value (a scalar, or a sequence for a vector
        variable), set after instantiation, before initialization.
    log : callable, optional
        ``log(status, category, message)`` for every message of the FMU
        (default: the ``vcs_fmu.fmu`` Python logger).
    logging_on : bool
        Debug logging of the FMU (its event categories).
    unzipdir : path, optional
        Already extracted FMU (default: extracted into a temporary folder,
        removed by :meth:`free`).
    start_time : float
    initialize : bool
        Enter and exit initialization mode at once (default); otherwise call
        :meth:`initialize` after setting more start values.
    model_description : fmpy ModelDescription, optional
        ``fmpy.read_model_description(filename)``, when the caller has it
        already (several instances of one FMU); default: read from the file.

    Notes
    -----
    Every message of the FMU is also kept in :attr:`messages` as
    ``(status, category, message)`` tuples.
    """

    def __init__(self, filename: str | Path, instance_name: str = "instance",
                 start_values: Mapping[str, Any] | None = None,
                 log: Callable[[int, str, str], None] | None = None, logging_on: bool = False,
                 unzipdir: str | Path | None = None, start_time: float = 0.0,
                 initialize: bool = True, model_description: Any = None) -> None:
        from fmpy import extract, read_model_description

        self.filename = str(filename)
        self.model_description = md = (model_description if model_description is not None
                                       else read_model_description(self.filename))
        if md.coSimulation is None:
            raise ValueError(f"{filename}: not a co-simulation FMU")
        self.fmi3 = md.fmiVersion.startswith("3")
        self._own_dir = unzipdir is None
        self.unzipdir = str(unzipdir) if unzipdir is not None else extract(self.filename)
        if self._own_dir:   # removed with the object even if free() is never called
            weakref.finalize(self, shutil.rmtree, self.unzipdir, True)
        self.messages: list[tuple[int, str, str]] = []
        self._user_log = log
        self._vars = {v.name: v for v in md.modelVariables}
        self._cache: dict[str, _Var] = {}
        self.time = start_time
        import fmpy

        identifier = md.coSimulation.modelIdentifier
        library = str(Path(self.unzipdir, "binaries",
                           fmpy.platform_tuple if self.fmi3 else fmpy.platform,
                           identifier + fmpy.sharedLibraryExtension))
        kwargs = dict(guid=md.guid, unzipDirectory=self.unzipdir, modelIdentifier=identifier,
                      instanceName=instance_name, libraryPath=library)
        if self.fmi3:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(**kwargs)
            self.fmu.instantiate(loggingOn=logging_on, logMessage=self._log3)
        else:
            from fmpy.fmi2 import (
                FMU2Slave,
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
            )

            calloc, free = _c_memory()
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(self._log2)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            try:    # a native proxy formats the variadic message before Python sees it
                from ctypes import byref

                from fmpy.logging import addLoggerProxy

                addLoggerProxy(byref(cb))
            except Exception:  # noqa: BLE001 - without it, messages arrive unformatted
                pass
            self._callbacks = cb        # keep alive as long as the instance
            self.fmu = FMU2Slave(**kwargs)
            self.fmu.instantiate(callbacks=cb, loggingOn=logging_on)
            self.fmu.setupExperiment(startTime=start_time)
        self._start_time = start_time
        self._run = [start_time, None, 0]       # (t0, h, k): a run of steps of one size
        self._initialized = False
        #: The library's own FMI functions, for the inner loop (:class:`_RawFmi`).
        self.raw = _RawFmi(library, self.fmu, self.fmi3)
        # doStep as one ctypes call (noSetFMUStatePriorToCurrentPoint true, as fmpy's);
        # FMI 3's results go to fixed room, unread.
        self._do_step, self._do_step_name = self.raw.do_step()
        if self.fmi3:
            b, d = ctypes.c_bool, ctypes.c_double
            self._do_step_tail = (True, ctypes.pointer(b()), ctypes.pointer(b()),
                                  ctypes.pointer(b()), ctypes.pointer(d()))
        else:
            self._do_step_tail = (1,)
        if start_values:
            for name, value in start_values.items():
                self.set(name, value)
        if initialize:
            self.initialize()

    # -- logging ---------------------------------------------------------------
    def _record(self, status: int, category: bytes | None, message: bytes | None) -> None:
        cat = category.decode(errors="replace") if category else ""
        msg = message.decode(errors="replace") if message else ""
        self.messages.append((int(status), cat, msg))
        if self._user_log is not None:
            self._user_log(int(status), cat, msg)
        else:
            level = logging.ERROR if status >= 3 else (
                logging.WARNING if status == 1 else logging.DEBUG)
            _log.log(level, "%s [%s] %s", _STATUS.get(int(status), status), cat, msg)

    def _log2(self, env, instance_name, status, category, message):
        self._record(status, category, message)

    def _log3(self, env, status, category, message):
        self._record(status, category, message)

    # -- variables ---------------------------------------------------------------
    def variable(self, name: str) -> _Var:
        """Resolve ``name``: a scalar, an FMI 3 array, or FMI 2 scalars ``name[1..n]``."""
        if name in self._cache:
            return self._cache[name]
        if name in self._vars:
            v = self._vars[name]
            size = int(np.prod(v.shape)) if v.shape else 1
            var = _Var(name, [v.valueReference], size, v.type, v.causality, v.variability)
        else:
            elems = []
            for i in itertools.count(1):
                v = self._vars.get(f"{name}[{i}]")
                if v is None:
                    break
                elems.append(v)
            if not elems:
                raise KeyError(f"{name}: no such variable in {self.filename}")
            v = elems[0]
            var = _Var(name, [e.valueReference for e in elems], len(elems), v.type,
                       v.causality, v.variability)
        self._cache[name] = var
        return var

    def batch(self, names: Sequence[str]) -> _Batch:
        """Variables read and written together, one FMI call per type (see ``_Batch``)."""
        return _Batch(self, [self.variable(n) for n in names])

    def _one(self, name: str) -> tuple[_Var, _Batch]:
        return self.variable(name), self.batch([name])

    def get(self, name: str) -> np.ndarray:
        """Values of a variable, as a 1-D array (float, int or bool)."""
        v, batch = self._one(name)
        values = batch.get_into(np.empty(v.size))
        return values.astype(_fmi_type(v).dtype)

    def set(self, name: str, value) -> None:
        """Set a variable from a scalar or a sequence of its size (a Boolean is true when
        the value is)."""
        v, batch = self._one(name)
        vals = np.atleast_1d(np.asarray(value)).ravel()
        if vals.size == 1 and v.size > 1:
            vals = np.repeat(vals, v.size)
        if vals.size != v.size:
            raise ValueError(f"{name}: expected {v.size} values, got {vals.size}")
        if _fmi_type(v) is _BOOL:
            vals = vals.astype(bool)
        batch.set_from(vals.astype(float))

    # -- life cycle --------------------------------------------------------------
    def initialize(self) -> None:
        """Enter and exit initialization mode (after the start values are set)."""
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=self._start_time)
        else:
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self._initialized = True
        self.time = self._start_time
        self._run = [self.time, None, 0]

    def do_step(self, h: float, t: float | None = None) -> None:
        """One communication step of size ``h`` from ``t`` (default: the current time).

        Steps of one size in a row reach ``t0 + k h`` (``t0`` where they began), as fmpy
        and libcosim count time, never a sum of steps: summed, 1 ms steps drift by
        a quarter of a microsecond in an hour, enough for an FMU to place a sample in
        the wrong step.
        """
        t = self.time if t is None else t
        status = self._do_step(self.fmu.component, t, h, *self._do_step_tail)
        if status:
            _check(status, self._do_step_name)
        if t == self.time and h == self._run[1]:
            self._run[2] += 1                   # one more step of the same size
        else:
            self._run = [t, h, 1]
        self.time = self._run[0] + self._run[2] * h

    def get_state(self) -> bytes:
        """The serialised FMU state."""
        f = self.fmu
        st = f.getFMUState()
        try:
            return bytes(f.serializeFMUState(st) if self.fmi3 else f.serializeFMUstate(st))
        finally:
            f.freeFMUState(st)

    def set_state(self, blob: bytes, time: float | None = None) -> None:
        """Restore a state from :meth:`get_state`."""
        f = self.fmu
        st = f.deserializeFMUState(blob) if self.fmi3 else f.deSerializeFMUstate(blob)
        try:
            f.setFMUState(st)
        finally:
            f.freeFMUState(st)
        if time is not None:
            self.time = time
            self._run = [time, None, 0]

    def reset(self, start_values: Mapping[str, Any] | None = None,
              initialize: bool = True) -> None:
        """FMI reset, new start values, and initialization again."""
        self.fmu.reset()
        if not self.fmi3:
            self.fmu.setupExperiment(startTime=self._start_time)
        for name, value in (start_values or {}).items():
            self.set(name, value)
        self._initialized = False
        if initialize:
            self.initialize()

    def free(self) -> None:
        """Terminate (when initialized), free the instance and the extracted files."""
        f = getattr(self, "fmu", None)
        if f is None:
            return
        try:
            if self._initialized:
                f.terminate()
        except Exception:  # noqa: BLE001 - freeing must not fail
            pass
        f.freeInstance()
        self.fmu = None
        if self._own_dir:
            shutil.rmtree(self.unzipdir, ignore_errors=True)

    def __enter__(self) -> FmuCoSimulation:
        return self

    def __exit__(self, *exc) -> None:
        self.free()
