"""The virtual collision sensor as a Drake system.

Drop :class:`VirtualCollisionSensorSystem` into a ``DiagramBuilder`` next to a
``MultibodyPlant``: connect the measured motor currents and the currents of
the controller's internal dynamic model, read ``collision_any``.
:class:`CoreCollisionSensorSystem` runs the C core behind the same ports; both
are :class:`CollisionSensorSystem`, which declares the ports (from
:mod:`vcs_fmu.signals`) and the sample clock.
"""

from __future__ import annotations

import itertools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from vcs_fmu.envelope import ARMED, STANDBY
from vcs_fmu.params import SensorParams
from vcs_fmu.sensor import SensorState, VirtualCollisionSensor
from vcs_fmu.shared_state import SharedState as _SharedState
from vcs_fmu.shared_state import advanced_state
from vcs_fmu.signals import (
    INPUTS,
    PACKED_OUTPUTS,
    PER_JOINT_OUTPUTS,
    SCALAR_OUTPUTS,
    names,
    packed_size,
    packed_slices,
    unpack_signals,
)

__all__ = [
    "CollisionSensorSystem",
    "add_port_accessors",
    "CoreCollisionSensorSystem",
    "VirtualCollisionSensorSystem",
    "unpack_signals",
]

#: Index of ``collision`` in ``SensorState.last`` (for ``collision_any``).
_COLLISION = names(PER_JOINT_OUTPUTS).index("collision")

#: Each scalar output of the Python system from the last sample and the sensor state.
_SCALAR_VALUES = {
    "collision_any": lambda last, state: 1.0 if any(last[_COLLISION]) else 0.0,
    "adapt_state": lambda last, state: float(state.adapt_state),
    "envelope_standby": lambda last, state: 1.0 if state.envelope.mode == STANDBY else 0.0,
    "envelope_armed": lambda last, state: 1.0 if state.envelope.mode == ARMED else 0.0,
}
#: ... in the order of the signal table.
_SCALARS = tuple(_SCALAR_VALUES[name] for name in names(SCALAR_OUTPUTS))


def _initial_packed(params: SensorParams) -> np.ndarray:
    """Outputs before the first update, in the layout of ``signals``: Coll_bias0,
    its threshold alpha Coll_bias0, zeros elsewhere (as the FMU's start values)."""
    where = packed_slices(params.n_joints)
    cb = np.asarray(params.coll_bias0, dtype=float)
    packed = np.zeros(packed_size(params.n_joints))
    packed[where["coll_bias"]] = cb
    packed[where["threshold"]] = params.alpha * cb
    packed.flags.writeable = False
    return packed


def _pack(last, state: SensorState, size: int) -> np.ndarray:
    """``SensorState.last`` (the per-joint outputs) and the scalar outputs of
    :data:`vcs_fmu.signals.SCALAR_OUTPUTS` in the layout of ``signals`` (``size`` values)."""
    return np.fromiter(itertools.chain(*last, (value(last, state) for value in _SCALARS)),
                       float, size)


def _pydrake_system_block(name: str) -> str:
    """The ``.. pydrake_system::`` block of a sensor system, from :mod:`vcs_fmu.signals`."""
    lines = ["    .. pydrake_system::", "", f"        name: {name}", "        input_ports:"]
    lines += [f"        - {s.name}" for s in INPUTS]
    lines += ["        output_ports:"]
    lines += [f"        - {port}" for port in (*names(PACKED_OUTPUTS), "signals")]
    return "\n".join(lines)


def _with_ports_block(cls: type) -> type:
    """Put the ports block after the first paragraph of the class docstring."""
    summary, _, rest = (cls.__doc__ or "").partition("\n\n")
    cls.__doc__ = f"{summary}\n\n{_pydrake_system_block(cls.__name__)}\n\n{rest}"
    return cls


class CollisionSensorSystem(LeafSystem):
    """Ports, sample clock and output state shared by the two sensor systems.

    Every input and every per-joint output has size n (``params.n_joints``);
    ``adapt_request``, ``supervision_scale``, ``collision_any`` and
    ``adapt_state`` have size 1 (:mod:`vcs_fmu.signals` defines them all).
    Currents are in A. ``adapt_request`` counts as requested above 0.5; its
    rising edge starts Init, Learning, Set and Adapt (Section 4).
    ``supervision_scale`` (1 normal, above 1 less sensitive, 0 muted; nothing
    is learned while it is not 1) is the program's own relaxation of the
    supervision for an intended contact. ``acknowledge`` (above 0.5 high) is the
    operator's word after a stop: its rising edge says the latest flagged episode
    was no collision and teaches it. All three are optional: unconnected,
    ``adapt_request`` and ``acknowledge`` are never raised and ``supervision_scale``
    is 1. Boolean outputs are 0.0 / 1.0;
    ``joint_state`` and ``adapt_state`` carry the integer codes of
    :class:`vcs_fmu.JointState` and :class:`vcs_fmu.AdaptState`. ``signals``
    packs every other output in one vector of size 11 n + 4 (in the order of
    the ports, :data:`vcs_fmu.signals.PACKED_OUTPUTS`): one logger on it
    records a whole run at a fraction of the cost of ten;
    :func:`unpack_signals` splits it. Every port has its accessor in Drake's
    style (``get_measured_current_input_port``, ``get_residue_output_port``,
    ..., ``get_signals_output_port``). The ``.. pydrake_system::`` block of
    this class and of each subclass is written from the same tables
    (``_with_ports_block``), so the documented ports are the declared ones.

    A periodic unrestricted update every ``params.dt`` starting at t = 0
    advances the sensor (:meth:`_advance`, given by the subclass) and writes
    the outputs into two discrete state groups: ``signals`` and
    ``collision_any``, both Drake state ports (evaluated at every step
    without a Python call); the other ports are slices of ``signals``.
    Outputs are those of the latest update (a sample-and-hold, no direct
    feedthrough), so the system can sit in a feedback loop with the
    controller it supervises.

    Parameters
    ----------
    params : SensorParams, optional
        Sensor parameters (default ``SensorParams()``).
    """

    # Every class of the family gets the same ports block in its docstring.
    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        _with_ports_block(cls)

    def __init__(self, params: SensorParams | None = None) -> None:
        super().__init__()
        self.params = params if params is not None else SensorParams()
        n = self.params.n_joints
        self._ports = {s.name: self.DeclareVectorInputPort(s.name, s.size(n)) for s in INPUTS}
        self._measured = self._ports["measured_current"]
        self._model = self._ports["model_current"]
        self._request = self._ports["adapt_request"]
        self._scale = self._ports["supervision_scale"]
        self._ack = self._ports["acknowledge"]
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=self.params.dt, offset_sec=0.0, update=self._update)
        self._declare_outputs()

    def _declare_outputs(self) -> None:
        n = self.params.n_joints
        packed = _initial_packed(self.params)
        where = packed_slices(n)
        self._any = where["collision_any"]
        self._any_index = self._any.start
        signals = self.DeclareDiscreteState(packed)
        any_index = self.DeclareDiscreteState(packed[self._any])
        if (int(signals), int(any_index)) != (0, 1):     # what _update writes
            raise RuntimeError("sensor systems: the output state must be groups 0 and 1")
        ticket = {self.discrete_state_ticket(signals)}
        for s in PACKED_OUTPUTS:
            if s.name == "collision_any":
                port = self.DeclareStateOutputPort(s.name, any_index)
            else:
                port = self._slice_port(s.name, signals, where[s.name], ticket)
            self._ports[s.name] = port
        self._ports["signals"] = self.DeclareStateOutputPort("signals", signals)

    def _slice_port(self, name: str, group, sl: slice, ticket: set):
        def calc(context, output: BasicVector) -> None:
            output.SetFromVector(context.get_discrete_state(group).get_value()[sl])
        return self.DeclareVectorOutputPort(name, sl.stop - sl.start, calc,
                                            prerequisites_of_calc=ticket)

    def _optional_inputs(self, context) -> tuple[bool, float, bool]:
        """``adapt_request`` (False unconnected), ``supervision_scale`` (1 unconnected) and
        ``acknowledge`` (False unconnected)."""
        request = self._request.HasValue(context) and bool(self._request.Eval(context)[0] > 0.5)
        scale = float(self._scale.Eval(context)[0]) if self._scale.HasValue(context) else 1.0
        ack = self._ack.HasValue(context) and bool(self._ack.Eval(context)[0] > 0.5)
        return request, scale, ack

    def _update(self, context, state) -> None:
        measured = self._measured.Eval(context)
        model = self._model.Eval(context)
        request, scale, ack = self._optional_inputs(context)
        packed = self._advance(context, state, measured, model, request, scale, ack)
        discrete = state.get_mutable_discrete_state()
        discrete.set_value(0, packed)
        discrete.set_value(1, packed[self._any])

    def _advance(self, context, state, measured: np.ndarray, model: np.ndarray,
                 request: bool, scale: float, ack: bool) -> np.ndarray:
        """One sample: advance the sensor state held in ``context`` into ``state``
        and return the outputs in the layout of ``signals``."""
        raise NotImplementedError


def _port_accessor(name: str, direction: str):
    """``get_<name>_<direction>_port``, Drake's accessor of a port by name."""
    if direction == "input":
        def get(self):
            return self.GetInputPort(name)
    else:
        def get(self):
            return self.GetOutputPort(name)
    get.__name__ = get.__qualname__ = f"get_{name}_{direction}_port"
    get.__doc__ = f"The ``{name}`` {direction} port."
    return get


def add_port_accessors(cls: type) -> type:
    """Give a sensor system class the ``get_<port>_<input|output>_port`` accessors of
    every port of :mod:`vcs_fmu.signals` (and ``get_signals_output_port``): the one set
    all three sensor systems (Python, C core, FMU) share."""
    for name, direction in ([(s.name, "input") for s in INPUTS]
                            + [(s.name, "output") for s in PACKED_OUTPUTS]
                            + [("signals", "output")]):
        setattr(cls, f"get_{name}_{direction}_port", _port_accessor(name, direction))
    return cls


# Accessors for every port, named in Drake's style, from the same tables as the ports.
add_port_accessors(CollisionSensorSystem)


_with_ports_block(CollisionSensorSystem)


class VirtualCollisionSensorSystem(CollisionSensorSystem):
    """The virtual collision sensor of Indri et al. (2017) as a Drake ``LeafSystem``.

    Ports, timing and outputs: :class:`CollisionSensorSystem`. This one runs
    the Python reference (:class:`vcs_fmu.sensor.VirtualCollisionSensor`). The
    whole sensor state lives in the context (one abstract state holding a
    :class:`vcs_fmu.sensor.SensorState`): a context can be cloned, reset and
    simulated twice with the same result.

    Parameters
    ----------
    params : SensorParams, optional
        Sensor parameters (default ``SensorParams()``).
    """

    def __init__(self, params: SensorParams | None = None) -> None:
        super().__init__(params)
        # The algorithm; it advances the context's state at each update.
        self._engine = VirtualCollisionSensor(self.params)
        self._packed_size = packed_size(self.params.n_joints)
        initial = _SharedState(self._engine.get_state())
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))

    def get_sensor_state(self, context) -> SensorState:
        """The sensor state held in ``context`` (read only)."""
        return context.get_abstract_state(self._state_index).get_value().state

    def _advance(self, context, state, measured, model, request, scale, ack) -> np.ndarray:
        sensor_state = advanced_state(context, state, self._state_index)
        last = self._engine.advance(sensor_state, measured.tolist(), model.tolist(), request,
                                    scale, ack)
        return _pack(last, sensor_state, self._packed_size)


class _CoreState:
    """A C core instance (:class:`vcs_fmu.ccore.CSensor`) as the sensor state of a context,
    with the buffers its steps read and write (the inputs of a step, the packed outputs):
    each context's own, their addresses bound once. ``copy`` makes an independent
    instance with the same state (the serialisation of ``get_state`` / ``set_state``):
    what :class:`_SharedState` calls when a cloned or rolled-back context is about to
    change a state another context still holds, never in the loop of one context."""

    __slots__ = ("core", "measured", "model", "packed", "packed_any", "stepper", "_any")

    def __init__(self, core, any_slice: slice) -> None:
        n = core.params.n_joints
        self.core = core
        self.measured = np.zeros(n)
        self.model = np.zeros(n)
        self.packed = np.zeros(packed_size(n))
        self._any = any_slice
        self.packed_any = self.packed[any_slice]        # a view: collision_any
        self.stepper = core.bound_stepper(self.measured, self.model, self.packed)

    def copy(self) -> _CoreState:
        from vcs_fmu.ccore import CSensor

        twin = CSensor(self.core.params)
        twin.set_state(self.core.get_state())
        return _CoreState(twin, self._any)


class CoreCollisionSensorSystem(CollisionSensorSystem):
    """The sensor's C core (the code the FMU ships) as a Drake ``LeafSystem``.

    Ports, timing and outputs: :class:`CollisionSensorSystem`, and the results
    are those of :class:`VirtualCollisionSensorSystem` to the last bit (the
    back-to-back tests hold the C core to the Python reference); it runs the C
    implementation through ctypes, without FMI, for speed in long
    simulations.

    The sensor state is a C core instance held by the context (one abstract
    state, copy-on-write as in :class:`VirtualCollisionSensorSystem`), with the
    buffers a step reads and writes: Drake's copies of the value share the
    instance, and an update advances it in place unless another context (a
    clone, a state kept for a roll-back) still holds it; then the update first
    makes its own instance with the same state. The loop of one context never
    copies or serialises the state, whatever its size (the cycle envelope's bins
    included); contexts can be cloned, reset and simulated twice, or side by
    side, with the same result. The system itself holds no mutable data.

    Parameters
    ----------
    params : SensorParams, optional
        Sensor parameters (default ``SensorParams()``).

    Examples
    --------
    >>> from pydrake.systems.analysis import Simulator
    >>> from vcs_fmu import SensorParams
    >>> from vcs_fmu.drake import CoreCollisionSensorSystem
    >>> sensor = CoreCollisionSensorSystem(SensorParams(n_joints=2))
    >>> context = sensor.CreateDefaultContext()
    >>> sensor.get_measured_current_input_port().FixValue(context, [1.0, 2.0])  # doctest: +ELLIPSIS
    <...>
    >>> sensor.get_model_current_input_port().FixValue(context, [1.0, 2.5])  # doctest: +ELLIPSIS
    <...>
    >>> simulator = Simulator(sensor, context)
    >>> _ = simulator.AdvanceTo(1.0)
    >>> sensor.get_residue_output_port().Eval(context).round(3)     # I - I_DM, filtered
    array([ 0. , -0.5])
    """

    def __init__(self, params: SensorParams | None = None) -> None:
        from vcs_fmu.ccore import CSensor

        super().__init__(params)
        initial = _SharedState(_CoreState(CSensor(self.params), self._any))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))

    def get_core(self, context):
        """The C core instance (:class:`vcs_fmu.ccore.CSensor`) holding the sensor state of
        ``context`` (read only: its accessors, ``get_state``)."""
        return context.get_abstract_state(self._state_index).get_value().state.core

    def _update(self, context, state) -> None:
        core = advanced_state(context, state, self._state_index)
        np.copyto(core.measured, self._measured.Eval(context))
        np.copyto(core.model, self._model.Eval(context))
        request, scale, ack = self._optional_inputs(context)
        core.stepper.step(request, scale, ack)
        # DiscreteValues.set_value: one call per group (half the cost of
        # get_mutable_vector(i).SetFromVector)
        discrete = state.get_mutable_discrete_state()
        discrete.set_value(0, core.packed)
        discrete.set_value(1, core.packed_any)
