"""Any FMI 2.0 or 3.0 co-simulation FMU as a Drake system, through fmpy.

:class:`FmuCoSimulation` is one instance of an FMU with vector access by
variable name (FMI 2 scalars ``x[1]`` ... ``x[n]`` and FMI 3 arrays ``x``
look the same). :class:`FmuSystem` wraps it into a Drake ``LeafSystem``
with one vector input port per chosen input and one vector output port per
chosen output, stepped every ``period``. Nothing here knows the sensor:
:class:`fmu_build.drake_system.FmuSensorSystem` is the sensor FMU on top of it.
"""

from __future__ import annotations

import itertools
import logging
import shutil
import weakref
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

__all__ = ["FmuCoSimulation", "FmuSystem"]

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


_KIND = {"Real": "real", "Float64": "real", "Boolean": "bool", "Integer": "int",
         "Int32": "int", "Enumeration": "enum"}


class _Batch:
    """Several variables read or written with one FMI call per type, arrays made once.

    For a host's inner loop: :meth:`get_into` fills a float vector with the
    variables in their order (Booleans as 0.0 / 1.0), :meth:`set_from` takes
    one (Booleans true above 0.5), each with one ``fmi2GetReal`` /
    ``fmi3GetFloat64`` ... per FMI type instead of one per variable.
    """

    def __init__(self, sim: FmuCoSimulation, variables: Sequence[_Var]) -> None:
        import ctypes

        self._groups = []
        f = sim.fmu
        fmi3 = sim.fmi3
        at = 0
        by_kind: dict[str, tuple[list[int], list[int], int]] = {}
        for v in variables:
            kind = _KIND.get(v.type)
            if kind is None:
                raise TypeError(f"{v.name}: type {v.type} not supported")
            vrs, where, count = by_kind.setdefault(kind, ([], [], 0))
            vrs.extend(v.vrs)
            where.extend(range(at, at + v.size))
            by_kind[kind] = (vrs, where, count + v.size)
            at += v.size
        self.size = at
        ctype = {"real": ctypes.c_double,
                 "bool": ctypes.c_bool if fmi3 else ctypes.c_int,
                 "int": ctypes.c_int32 if fmi3 else ctypes.c_int,
                 "enum": ctypes.c_int64 if fmi3 else ctypes.c_int}
        names = {"real": "Float64" if fmi3 else "Real", "bool": "Boolean",
                 "int": "Int32" if fmi3 else "Integer", "enum": "Int64" if fmi3 else "Integer"}
        for kind, (vrs, where, count) in by_kind.items():
            vr_arr = (ctypes.c_uint32 * len(vrs))(*vrs)
            values = (ctype[kind] * count)()
            view = np.ctypeslib.as_array(values)
            prefix = "fmi3" if fmi3 else "fmi2"
            getter = getattr(f, f"{prefix}Get{names[kind]}")
            setter = getattr(f, f"{prefix}Set{names[kind]}")
            args = (f.component, vr_arr, len(vrs), values) + ((count,) if fmi3 else ())
            self._groups.append((kind, np.array(where), view, getter, setter, args))

    def get_into(self, out: np.ndarray) -> np.ndarray:
        for _kind, where, view, getter, _setter, args in self._groups:
            getter(*args)
            out[where] = view
        return out

    def set_from(self, u: np.ndarray) -> None:
        for kind, where, view, _getter, setter, args in self._groups:
            vals = u[where]
            view[:] = vals > 0.5 if kind == "bool" else vals
            setter(*args)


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

    Notes
    -----
    Every message of the FMU is also kept in :attr:`messages` as
    ``(status, category, message)`` tuples.
    """

    def __init__(self, filename: str | Path, instance_name: str = "instance",
                 start_values: Mapping[str, Any] | None = None,
                 log: Callable[[int, str, str], None] | None = None, logging_on: bool = False,
                 unzipdir: str | Path | None = None, start_time: float = 0.0,
                 initialize: bool = True) -> None:
        from fmpy import extract, read_model_description

        self.filename = str(filename)
        self.model_description = md = read_model_description(self.filename)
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
        kwargs = dict(guid=md.guid, unzipDirectory=self.unzipdir,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)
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
            from fmpy.fmi2 import calloc as _calloc
            from fmpy.fmi2 import free as _free

            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(self._log2)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(_free)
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
        self._initialized = False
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

    def get(self, name: str) -> np.ndarray:
        """Values of a variable, as a 1-D array (float, int or bool)."""
        v = self.variable(name)
        f = self.fmu
        t = v.type
        if t in ("Real", "Float64"):
            vals = f.getReal(v.vrs) if not self.fmi3 else f.getFloat64(v.vrs, v.size)
            return np.array(vals, dtype=float)
        if t == "Boolean":
            vals = f.getBoolean(v.vrs) if not self.fmi3 else f.getBoolean(v.vrs, v.size)
            return np.array(vals, dtype=bool)
        if t in ("Integer", "Int32"):
            vals = f.getInteger(v.vrs) if not self.fmi3 else f.getInt32(v.vrs, v.size)
            return np.array(vals, dtype=np.int64)
        if t == "Enumeration":
            vals = f.getInteger(v.vrs) if not self.fmi3 else f.getInt64(v.vrs, v.size)
            return np.array(vals, dtype=np.int64)
        raise TypeError(f"{name}: type {t} not supported")

    def set(self, name: str, value) -> None:
        """Set a variable from a scalar or a sequence of its size."""
        v = self.variable(name)
        vals = np.atleast_1d(np.asarray(value)).ravel()
        if vals.size == 1 and v.size > 1:
            vals = np.repeat(vals, v.size)
        if vals.size != v.size:
            raise ValueError(f"{name}: expected {v.size} values, got {vals.size}")
        f = self.fmu
        t = v.type
        if t in ("Real", "Float64"):
            data = [float(x) for x in vals]
            f.setReal(v.vrs, data) if not self.fmi3 else f.setFloat64(v.vrs, data)
        elif t == "Boolean":
            data = [bool(x) for x in vals]
            f.setBoolean(v.vrs, data)
        elif t in ("Integer", "Int32"):
            data = [int(x) for x in vals]
            f.setInteger(v.vrs, data) if not self.fmi3 else f.setInt32(v.vrs, data)
        elif t == "Enumeration":
            data = [int(x) for x in vals]
            f.setInteger(v.vrs, data) if not self.fmi3 else f.setInt64(v.vrs, data)
        else:
            raise TypeError(f"{name}: type {t} not supported")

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

    def do_step(self, h: float, t: float | None = None) -> None:
        """One communication step of size ``h`` from ``t`` (default: the current time)."""
        t = self.time if t is None else t
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        self.time = t + h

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


# ---------------------------------------------------------------------------------
# Drake
# ---------------------------------------------------------------------------------


class _FmuSnapshot:
    """One FMU state of :class:`FmuSystem`: its time and, once taken, its serialisation.

    Shared by every copy of the abstract-state value that holds this state
    (:class:`_FmuStateValue`); ``values`` tracks those copies weakly, so the
    system can tell whether anything besides the context it advances still
    holds the state it is about to leave.
    """

    __slots__ = ("blob", "time", "values", "__weakref__")

    def __init__(self, blob: bytes | None, time: float) -> None:
        self.blob = blob
        self.time = time
        self.values: weakref.WeakSet = weakref.WeakSet()


class _FmuStateValue:
    """Abstract state of :class:`FmuSystem`: a handle on an :class:`_FmuSnapshot`.

    pydrake keeps a Python object in a ``Value[object]`` and copies it with
    ``copy.deepcopy`` whenever Drake copies the value: when a context is
    cloned, and also twice in every unrestricted update (the context's state
    into the update's scratch state and back). A copy is therefore cheap: a
    new handle on the same snapshot, registered in its ``values``. The FMU
    state is serialised only when the engine is about to leave a state that
    some other copy still holds (a cloned context), see
    :meth:`FmuSystem._keep_live_state`.
    """

    __slots__ = ("snapshot", "__weakref__")

    def __init__(self, snapshot: _FmuSnapshot) -> None:
        self.snapshot = snapshot
        snapshot.values.add(self)

    def __deepcopy__(self, memo) -> _FmuStateValue:
        return _FmuStateValue(self.snapshot)

    def __copy__(self) -> _FmuStateValue:
        return _FmuStateValue(self.snapshot)


class FmuSystem(LeafSystem):
    """A co-simulation FMU (FMI 2.0 or 3.0) stepped every ``period``, through fmpy.

    .. pydrake_system::

        name: FmuSystem
        input_ports:
        - <one per name in inputs>
        output_ports:
        - <one per name in outputs>

    Each port is a vector: a scalar variable has size 1, an FMI 3 array or
    a family of FMI 2 scalars ``x[1]`` ... ``x[n]`` has size n. Boolean
    inputs count as true above 0.5; Boolean and enumeration outputs are
    given as 0.0 / 1.0 and integer codes.

    A periodic unrestricted update at t = k ``period`` (k = 0, 1, ...)
    sets the inputs, calls ``doStep(t, period)`` and stores the outputs.
    The FMU's state lives in the context (a handle on the FMU state, as
    abstract state; the outputs, as discrete state): a context can be
    cloned, reset and simulated twice with the same result. The FMU
    instance is only the engine: when the state to advance is not the one
    it holds, the FMU state is restored from the context first. The state
    is serialised (``fmi2GetFMUstate`` and ``fmi2SerializeFMUstate``) only
    when it is needed later: before the engine leaves a state that a copy
    of the context (``Clone``, a stored ``State``) still holds. A plain
    simulation never serialises after the start.

    Parameters
    ----------
    filename : path
        The ``.fmu`` file.
    inputs, outputs : sequence of str
        Variable names, each made a port of that name.
    period : float
        Communication step, in s (for the sensor FMU a whole multiple of dt).
    start_values : mapping, optional
        Parameters and other start values, by variable name.
    packed_output : str, optional
        If given, one more output port of this name carrying every output
        variable concatenated in the order of ``outputs`` (one logger then
        records them all).
    input_defaults : mapping, optional
        Input name -> value used while its port is not connected (those inputs
        are optional; every other input port must be connected).
    """

    def __init__(self, filename: str | Path, inputs: Sequence[str], outputs: Sequence[str],
                 period: float, start_values: Mapping[str, Any] | None = None,
                 packed_output: str | None = None,
                 input_defaults: Mapping[str, Any] | None = None) -> None:
        super().__init__()
        if not period > 0:
            raise ValueError(f"period: must be positive, got {period!r}")
        self.period = float(period)
        self._fmu = FmuCoSimulation(filename, instance_name="drake",
                                    start_values=start_values)
        self._in = [self._fmu.variable(n) for n in inputs]
        self._out = [self._fmu.variable(n) for n in outputs]
        for v in self._in:
            if v.causality != "input":
                raise ValueError(f"{v.name}: not an input of the FMU")
        sizes = [v.size for v in self._out]
        self._slices = []
        at = 0
        for s in sizes:
            self._slices.append(slice(at, at + s))
            at += s
        self._in_batch = self._fmu.batch([v.name for v in self._in])
        self._out_batch = self._fmu.batch([v.name for v in self._out])
        self._u = np.zeros(self._in_batch.size)
        self._y = np.zeros(self._out_batch.size)
        initial_out = self._read_outputs()
        self._live = _FmuSnapshot(self._fmu.get_state(), 0.0)   # the engine's state
        self._model_value = _FmuStateValue(self._live)   # kept: the default of new contexts
        self._fmu_state = self.DeclareAbstractState(AbstractValue.Make(self._model_value))
        self._out_state = self.DeclareDiscreteState(BasicVector(initial_out))
        #: Serialisations taken in updates (for tests and benchmarks).
        self.snapshots_taken = 0
        self._in_ports = [self.DeclareVectorInputPort(v.name, v.size) for v in self._in]
        defaults = dict(input_defaults or {})
        unknown = sorted(set(defaults) - {v.name for v in self._in})
        if unknown:
            raise ValueError(f"input_defaults: {unknown[0]} is not one of the inputs")
        self._in_defaults = [None if v.name not in defaults
                             else np.broadcast_to(np.asarray(defaults[v.name], dtype=float),
                                                  (v.size,)).copy() for v in self._in]
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=self.period, offset_sec=0.0, update=self._update)
        ticket = {self.discrete_state_ticket(self._out_state)}
        for v, sl in zip(self._out, self._slices, strict=True):
            self.DeclareVectorOutputPort(v.name, v.size, self._make_calc(sl),
                                         prerequisites_of_calc=ticket)
        if packed_output is not None:
            self.DeclareVectorOutputPort(packed_output, at, self._make_calc(slice(0, at)),
                                         prerequisites_of_calc=ticket)

    @property
    def fmu(self) -> FmuCoSimulation:
        """The engine instance (its state is the context's only after an update)."""
        return self._fmu

    def _read_outputs(self) -> np.ndarray:
        return self._out_batch.get_into(self._y)

    def _keep_live_state(self, exclude=()) -> None:
        """Serialise the engine's state before leaving it, if anything else holds it.

        ``exclude`` are the values that hold it only to be replaced by this
        update (the context's and the update's scratch copy).
        """
        live = self._live
        if live.blob is not None:
            return
        skip = {id(v) for v in exclude}
        if any(id(v) not in skip for v in list(live.values)):
            live.blob = self._fmu.get_state()
            self.snapshots_taken += 1

    def _update(self, context, state) -> None:
        held = context.get_abstract_state(self._fmu_state).get_value()
        snap = held.snapshot
        if snap is not self._live:
            self._keep_live_state()
            if snap.blob is None:
                raise RuntimeError("FmuSystem: the FMU state of this context was not kept "
                                   "(it was advanced by the engine and no copy was left)")
            self._fmu.set_state(snap.blob, time=snap.time)
            self._live = snap
        else:
            scratch = state.get_abstract_state(self._fmu_state).get_value()
            self._keep_live_state(exclude=(held, scratch))
        at = 0
        for v, port, default in zip(self._in, self._in_ports, self._in_defaults, strict=True):
            if default is not None and not port.HasValue(context):
                self._u[at:at + v.size] = default
            else:
                self._u[at:at + v.size] = port.Eval(context)
            at += v.size
        self._in_batch.set_from(self._u)
        t = context.get_time()
        self._fmu.do_step(self.period, t=t)
        self._live = _FmuSnapshot(None, t + self.period)
        state.get_mutable_abstract_state(self._fmu_state).set_value(
            _FmuStateValue(self._live))
        state.get_mutable_discrete_state(self._out_state).SetFromVector(
            self._read_outputs())

    def _make_calc(self, sl: slice):
        def calc(context, output) -> None:
            output.SetFromVector(context.get_discrete_state(self._out_state).value()[sl])
        return calc
