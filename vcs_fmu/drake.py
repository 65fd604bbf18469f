"""The virtual collision sensor as a Drake system.

Drop :class:`VirtualCollisionSensorSystem` into a ``DiagramBuilder`` next to a
``MultibodyPlant``: connect the measured motor currents and the currents of
the controller's internal dynamic model, read ``collision_any``.
"""

from __future__ import annotations

import copy

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from vcs_fmu.params import SensorParams
from vcs_fmu.sensor import SensorState, VirtualCollisionSensor

#: Order of the per-joint blocks in the ``signals`` output port (that of
#: ``SensorState.last``).
SIGNAL_LAYOUT = ("residue", "model_error", "coll_bias", "threshold", "threshold_ident",
                 "collision", "joint_state", "input_fault")


def unpack_signals(data: np.ndarray, n_joints: int) -> dict[str, np.ndarray]:
    """Split logged ``signals`` (T, 8 n + 2) into arrays by output name.

    Per-joint signals come back as (T, n), ``collision_any`` and
    ``adapt_state`` as (T,); flags stay 0.0 / 1.0 floats, as on the ports.
    """
    data = np.asarray(data)
    n = n_joints
    if data.ndim != 2 or data.shape[1] != 8 * n + 2:
        raise ValueError(f"signals: expected shape (T, {8 * n + 2}), got {data.shape}")
    out = {name: data[:, k * n:(k + 1) * n] for k, name in enumerate(SIGNAL_LAYOUT)}
    out["collision_any"] = data[:, 8 * n]
    out["adapt_state"] = data[:, 8 * n + 1]
    return out


def _initial_packed(params: SensorParams) -> np.ndarray:
    """Outputs before the first update, in the layout of ``signals``: Coll_bias0,
    its threshold alpha Coll_bias0, zeros elsewhere (as the FMU's start values)."""
    n = params.n_joints
    cb = np.asarray(params.coll_bias0, dtype=float)
    packed = np.concatenate([np.zeros(2 * n), cb, params.alpha * cb, np.zeros(4 * n + 2)])
    packed.flags.writeable = False
    return packed


def _pack(last, adapt_state: int) -> list[float]:
    """``SensorState.last`` and the sensitivity state in the layout of ``signals``."""
    return [*last[0], *last[1], *last[2], *last[3], *last[4], *last[5], *last[6], *last[7],
            1.0 if any(last[5]) else 0.0, float(adapt_state)]


class _SharedState:
    """Copy-on-write holder of a :class:`SensorState` in a Drake context.

    Drake copies abstract state (``copy.deepcopy``) into a scratch state
    before each unrestricted update and back into the context after it. A
    copy of this holder shares the sensor state, and the holders of one
    sensor state count themselves (``owners``). The update changes the state
    in place when its only other holder is the context being updated (which
    Drake overwrites with the result right after): the usual case, no copy.
    With any other holder (a cloned context, a state kept for a roll-back)
    it copies first, so no context ever sees another's changes.
    """

    __slots__ = ("state", "owners")

    def __init__(self, state: SensorState, owners: list[int] | None = None) -> None:
        self.state = state
        self.owners = owners if owners is not None else [0]
        self.owners[0] += 1

    def __deepcopy__(self, memo) -> _SharedState:
        return _SharedState(self.state, self.owners)

    def __del__(self) -> None:
        self.owners[0] -= 1

    def mutable(self, replaced: _SharedState | None = None) -> SensorState:
        """The sensor state, private to this holder (and ``replaced``, the holder
        this one's result will overwrite) from now on."""
        shared_with_replaced = (replaced is not None and replaced.state is self.state
                                and self.owners[0] == 2)
        if self.owners[0] > 1 and not shared_with_replaced:
            self.owners[0] -= 1
            self.state = self.state.__deepcopy__(None)
            self.owners = [1]
        return self.state


class VirtualCollisionSensorSystem(LeafSystem):
    """The virtual collision sensor of Indri et al. (2017) as a Drake ``LeafSystem``.

    .. pydrake_system::

        name: VirtualCollisionSensorSystem
        input_ports:
        - measured_current
        - model_current
        - adapt_request
        output_ports:
        - residue
        - model_error
        - coll_bias
        - threshold
        - threshold_ident
        - collision
        - collision_any
        - joint_state
        - adapt_state
        - input_fault
        - signals

    Every input and every per-joint output has size n (``params.n_joints``);
    ``adapt_request``, ``collision_any`` and ``adapt_state`` have size 1.
    Currents are in A. ``adapt_request`` counts as requested above 0.5; its
    rising edge starts Init, Learning, Set and Adapt (Section 4). Boolean
    outputs are 0.0 / 1.0; ``joint_state`` and ``adapt_state`` carry the
    integer codes of :class:`vcs_fmu.JointState` and :class:`vcs_fmu.AdaptState`.
    ``signals`` packs every other output in one vector of size 8 n + 2 (the
    per-joint outputs in the order of :data:`SIGNAL_LAYOUT`, then
    ``collision_any`` and ``adapt_state``): one logger on it records a whole
    run at a fraction of the cost of ten; :func:`unpack_signals` splits it.

    The whole sensor state lives in the context (one abstract state holding a
    :class:`vcs_fmu.sensor.SensorState`), updated by a periodic unrestricted
    update every ``params.dt`` starting at t = 0: a context can be cloned,
    reset and simulated twice with the same result. Outputs are those of the
    latest update (a sample-and-hold, no direct feedthrough), so the system
    can sit in a feedback loop with the controller it supervises.

    Parameters
    ----------
    params : SensorParams, optional
        Sensor parameters (default ``SensorParams()``).
    """

    def __init__(self, params: SensorParams | None = None) -> None:
        super().__init__()
        self.params = params if params is not None else SensorParams()
        n = self.params.n_joints
        # The algorithm; its own state is replaced by the context's at each update.
        self._engine = VirtualCollisionSensor(self.params)
        initial = _SharedState(self._engine.get_state())
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))
        self._measured = self.DeclareVectorInputPort("measured_current", n)
        self._model = self.DeclareVectorInputPort("model_current", n)
        self._request = self.DeclareVectorInputPort("adapt_request", 1)
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=self.params.dt, offset_sec=0.0, update=self._update)
        _declare_outputs(self, self.params)

    # -- ports by name, in Drake's style -----------------------------------------
    def get_measured_current_input_port(self):
        return self._measured

    def get_model_current_input_port(self):
        return self._model

    def get_adapt_request_input_port(self):
        return self._request

    def get_collision_any_output_port(self):
        return self.GetOutputPort("collision_any")

    # -- state ----------------------------------------------------------------
    def get_sensor_state(self, context) -> SensorState:
        """The sensor state held in ``context`` (read only)."""
        return context.get_abstract_state(self._state_index).get_value().state

    def _update(self, context, state) -> None:
        measured = self._measured.Eval(context)
        model = self._model.Eval(context)
        request = self._request.Eval(context)[0] > 0.5
        # `state` holds a copy of the context's holder: unshare, then advance.
        value = state.get_mutable_abstract_state(self._state_index)
        holder = value.get_mutable_value()
        held = context.get_abstract_state(self._state_index).get_value()
        if holder is held:
            holder = copy.deepcopy(holder)      # never change the context's own
            value.set_value(holder)
        self._engine._state = holder.mutable(replaced=held)
        last = self._engine._update(measured.tolist(), model.tolist(), request)
        _store_outputs(state, np.array(_pack(last, holder.state.adapt_state)))


def _declare_outputs(system: LeafSystem, params: SensorParams) -> None:
    """The outputs of both sensor systems: two discrete state groups written by the
    update, ``signals`` (every output, :data:`SIGNAL_LAYOUT`) and ``collision_any``,
    both Drake state ports (evaluated at every step without a Python call); the
    other ports are slices of ``signals``."""
    n = params.n_joints
    packed = _initial_packed(params)
    signals = system.DeclareDiscreteState(packed)
    any_index = system.DeclareDiscreteState(packed[8 * n:8 * n + 1])
    if (int(signals), int(any_index)) != (0, 1):     # what _store_outputs writes
        raise RuntimeError("sensor systems: the output state must be groups 0 and 1")
    ticket = {system.discrete_state_ticket(signals)}
    slices = [(name, slice(k * n, (k + 1) * n)) for k, name in enumerate(SIGNAL_LAYOUT)]
    for name, sl in slices[:6]:
        _slice_port(system, name, signals, sl, ticket)
    system.DeclareStateOutputPort("collision_any", any_index)
    for name, sl in slices[6:] + [("adapt_state", slice(8 * n + 1, 8 * n + 2))]:
        _slice_port(system, name, signals, sl, ticket)
    system.DeclareStateOutputPort("signals", signals)


def _slice_port(system: LeafSystem, name: str, group, sl: slice, ticket: set) -> None:
    def calc(context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(group).get_value()[sl])
    system.DeclareVectorOutputPort(name, sl.stop - sl.start, calc, prerequisites_of_calc=ticket)


def _store_outputs(state, packed: np.ndarray) -> None:
    """Write the outputs of one sample (``signals`` layout) into the output state."""
    discrete = state.get_mutable_discrete_state()
    discrete.get_mutable_vector(0).SetFromVector(packed)
    discrete.get_mutable_vector(1).SetFromVector(packed[-2:-1])


class _CoreState:
    """Immutable abstract state of :class:`CoreCollisionSensorSystem`: ``blob`` is
    the C core's serialised state. Never changed after creation, so a copy is the
    object itself: Drake's two state copies per update cost nothing."""

    __slots__ = ("blob",)

    def __init__(self, blob: bytes) -> None:
        self.blob = blob

    def __deepcopy__(self, memo) -> _CoreState:
        return self


class CoreCollisionSensorSystem(LeafSystem):
    """The sensor's C core (the code the FMU ships) as a Drake ``LeafSystem``.

    .. pydrake_system::

        name: CoreCollisionSensorSystem
        input_ports:
        - measured_current
        - model_current
        - adapt_request
        output_ports:
        - residue
        - model_error
        - coll_bias
        - threshold
        - threshold_ident
        - collision
        - collision_any
        - joint_state
        - adapt_state
        - input_fault
        - signals

    Ports, timing and outputs are those of :class:`VirtualCollisionSensorSystem`
    and the results are the same to the last bit (the back-to-back tests hold
    the C core to the Python reference); it runs the C implementation through
    ctypes, without FMI, for speed in long simulations. The C core's serialised
    state lives in the context as an immutable abstract value: contexts can be
    cloned and simulated twice with the same result. Needs a C compiler on
    first use (the core is compiled into a cache folder).

    Parameters
    ----------
    params : SensorParams, optional
        Sensor parameters (default ``SensorParams()``).
    """

    def __init__(self, params: SensorParams | None = None) -> None:
        super().__init__()
        from vcs_fmu.ccore import CSensor

        self.params = params if params is not None else SensorParams()
        n = self.params.n_joints
        self._core = CSensor(self.params)
        self._measured = self.DeclareVectorInputPort("measured_current", n)
        self._model = self.DeclareVectorInputPort("model_current", n)
        self._request = self.DeclareVectorInputPort("adapt_request", 1)
        self._packed = np.zeros(8 * n + 2)          # written by the C core in place
        self._initial = _CoreState(self._core.get_state())
        self._live = self._initial
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(self._initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=self.params.dt, offset_sec=0.0, update=self._update)
        _declare_outputs(self, self.params)

    def _update(self, context, state) -> None:
        held = context.get_abstract_state(self._state_index).get_value()
        core = self._core
        if held is not self._live:          # another context, or a rolled-back one
            core.set_state(held.blob)
        measured = np.ascontiguousarray(self._measured.Eval(context), dtype=float)
        model = np.ascontiguousarray(self._model.Eval(context), dtype=float)
        request = int(self._request.Eval(context)[0] > 0.5)
        lib = core._lib
        if lib.vcs_sensor_step(core._h, measured.ctypes.data, model.ctypes.data, request) != 0:
            raise RuntimeError("vcs_sensor_step failed")
        lib.vcs_sensor_outputs_packed(core._h, self._packed.ctypes.data)
        self._live = _CoreState(core.get_state())
        state.get_mutable_abstract_state(self._state_index).set_value(self._live)
        _store_outputs(state, self._packed)

