"""Any FMI 2.0 or 3.0 co-simulation FMU as a Drake system.

:class:`FmuSystem` wraps an FMU instance (:class:`vcs_fmu.fmu_instance.FmuCoSimulation`)
into a Drake ``LeafSystem`` with one vector input port per chosen input and one vector
output port per chosen output, stepped every ``period``. Nothing here knows the sensor:
:class:`vcs_fmu.drake.FmuSensorSystem` is the sensor FMU on top of it.
"""

from __future__ import annotations

import shutil
import weakref
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from vcs_fmu.fmu_instance import FmuCoSimulation
from vcs_fmu.shared_state import SharedState, advanced_state

__all__ = ["FmuSystem"]


class _FmuRecipe:
    """What an FMU instance of :class:`FmuSystem` is made from: the FMU (its model
    description read and its files extracted once, removed when the recipe and every
    engine made from it are gone), the start values, and the variables a step sets
    and reads. ``copies`` counts the engines made as copies of another's state."""

    def __init__(self, filename: str | Path, start_values: Mapping[str, Any] | None,
                 inputs: Sequence[str], outputs: Sequence[str]) -> None:
        from fmpy import extract, read_model_description

        self.filename = str(filename)
        self.model_description = read_model_description(self.filename)
        self.unzipdir = extract(self.filename)
        weakref.finalize(self, shutil.rmtree, self.unzipdir, True)
        self.start_values = dict(start_values or {})
        self.inputs = tuple(inputs)
        self.outputs = tuple(outputs)
        self.copies = 0

    def instantiate(self) -> FmuCoSimulation:
        """A new instance, its start values set, initialized."""
        return FmuCoSimulation(self.filename, instance_name="drake",
                               start_values=self.start_values, unzipdir=self.unzipdir,
                               model_description=self.model_description)


class _FmuEngine:
    """An FMU instance as the state of a context of :class:`FmuSystem`.

    Held by a :class:`vcs_fmu.shared_state.SharedState` (copy-on-write): the
    update advances it in place, and :meth:`copy` is what the holder calls when a
    cloned or rolled-back context is about to change an instance another context
    still holds, never in the loop of one context. The instance is freed
    (``fmi2Terminate`` / ``fmi2FreeInstance``) by a ``weakref.finalize`` when the
    engine's last holder is gone (not at interpreter exit: the process's end frees
    it).
    """

    __slots__ = ("sim", "recipe", "inputs", "outputs", "__weakref__")

    def __init__(self, sim: FmuCoSimulation, recipe: _FmuRecipe) -> None:
        self.sim = sim
        self.recipe = recipe                    # keeps the extracted files
        self.inputs = sim.batch(recipe.inputs)
        self.outputs = sim.batch(recipe.outputs)
        weakref.finalize(self, sim.free).atexit = False

    def copy(self) -> _FmuEngine:
        """A new instance of the same FMU, instantiated and initialized as the first,
        then given this one's state (get, serialise, deserialise and set FMU state)."""
        twin = _FmuEngine(self.recipe.instantiate(), self.recipe)
        twin.sim.set_state(self.sim.get_state(), time=self.sim.time)
        self.recipe.copies += 1
        return twin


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
    The FMU's state lives in the context: an FMU instance (abstract state,
    copy-on-write as in :class:`vcs_fmu.drake.CoreCollisionSensorSystem`)
    and the outputs (discrete state). Drake's copies of the abstract value
    share the instance, and an update advances it in place unless another
    context (a clone, a stored ``State``) still holds it; then the update
    first makes its own instance of the same FMU, instantiated and
    initialized as the first, and gives it the state (``fmi2GetFMUstate``,
    ``fmi2SerializeFMUstate`` and back). A context made by
    ``CreateDefaultContext`` shares the system's default instance, so its
    first update makes one such copy; after that, the loop of one context
    never copies or serialises the FMU state. Contexts can be cloned,
    reset and simulated twice, or side by side, with the same result. The
    system itself holds only the buffers a step reads and writes.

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
        self._recipe = _FmuRecipe(filename, start_values, inputs, outputs)
        sim = self._recipe.instantiate()
        try:
            self._in = [sim.variable(n) for n in inputs]
            self._out = [sim.variable(n) for n in outputs]
            for v in self._in:
                if v.causality != "input":
                    raise ValueError(f"{v.name}: not an input of the FMU")
        except Exception:
            sim.free()
            raise
        sizes = [v.size for v in self._out]
        self._slices = []
        at = 0
        for s in sizes:
            self._slices.append(slice(at, at + s))
            at += s
        # The default context's instance (new contexts share it until their first update).
        self._default_engine = engine = _FmuEngine(sim, self._recipe)
        # Buffers every step reads and writes: the inputs set, the outputs got.
        self._u = np.zeros(engine.inputs.size)
        self._y = np.zeros(engine.outputs.size)
        initial_out = engine.outputs.get_into(self._y).copy()
        self._fmu_state = self.DeclareAbstractState(AbstractValue.Make(SharedState(engine)))
        self._out_state = self.DeclareDiscreteState(BasicVector(initial_out))
        self._out_group = int(self._out_state)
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
        if packed_output is not None:   # the whole output state: Drake copies it, no Python
            self.DeclareStateOutputPort(packed_output, self._out_state)

    @property
    def fmu(self) -> FmuCoSimulation:
        """The FMU instance of the system's default context: the initialized state every
        context made by ``CreateDefaultContext`` starts from (read only; a context's own
        instance is :meth:`get_fmu`)."""
        return self._default_engine.sim

    def get_fmu(self, context) -> FmuCoSimulation:
        """The FMU instance holding the state of ``context`` (read only: ``get``, ``time``,
        ``get_state``); a clone shares it with its original until either is updated."""
        return context.get_abstract_state(self._fmu_state).get_value().state.sim

    @property
    def snapshots_taken(self) -> int:
        """FMU instances made as copies of another's state (each one FMU state got,
        serialised, deserialised and set), for tests and benchmarks."""
        return self._recipe.copies

    def _update(self, context, state) -> None:
        at = 0
        for v, port, default in zip(self._in, self._in_ports, self._in_defaults, strict=True):
            if default is not None and not port.HasValue(context):
                self._u[at:at + v.size] = default
            else:
                self._u[at:at + v.size] = port.Eval(context)
            at += v.size
        engine = advanced_state(context, state, self._fmu_state)
        engine.inputs.set_from(self._u)
        # from the time the FMU reached (a strict FMU refuses any other point): one period
        # per update, whatever time the context started at
        engine.sim.do_step(self.period)
        state.get_mutable_discrete_state().set_value(
            self._out_group, engine.outputs.get_into(self._y))

    def _make_calc(self, sl: slice):
        def calc(context, output) -> None:
            output.SetFromVector(context.get_discrete_state(self._out_state).value()[sl])
        return calc
