"""The copy-on-write holder of the Python sensor system's state, and the C system's
generation: a context never sees another's changes, the usual step copies nothing."""

from __future__ import annotations

import copy

from vcs_fmu.params import SensorParams
from vcs_fmu.sensor import VirtualCollisionSensor
from vcs_fmu.shared_state import SharedState as _SharedState


def _holder():
    return _SharedState(VirtualCollisionSensor(SensorParams(n_joints=2)).get_state())


def test_a_lone_holder_changes_its_state_in_place():
    h = _holder()
    state = h.state
    assert h.mutable() is state


def test_a_dropped_copy_no_longer_counts():
    h = _holder()
    state = h.state
    c = copy.deepcopy(h)
    assert c.state is state
    del c                                   # Drake dropped its scratch copy
    assert h.mutable() is state


def test_a_shared_state_is_copied_before_it_changes():
    h = _holder()
    clone = copy.deepcopy(h)                # a cloned context
    scratch = copy.deepcopy(h)              # Drake's scratch copy for the update of h
    mine = scratch.mutable(replaced=h)
    assert mine is not clone.state and clone.state is h.state
    # the clone is now alone with its state (the scratch copy took its own): no copy
    del h
    assert clone.mutable() is clone.state


def test_the_scratch_copy_of_the_only_context_updates_in_place():
    h = _holder()
    scratch = copy.deepcopy(h)
    assert scratch.mutable(replaced=h) is h.state


def test_freeing_a_holder_runs_no_code():
    # An interrupt (Ctrl-C) raised inside __del__ would be swallowed by Python.
    assert not hasattr(_SharedState, "__del__")


def _count_state_copies(monkeypatch) -> list:
    """Record every copy of a SensorState from now on."""
    from vcs_fmu.sensor import SensorState

    copies = []
    original = SensorState.copy

    def counted(self):
        copies.append(self)
        return original(self)

    monkeypatch.setattr(SensorState, "copy", counted)
    return copies


def test_a_simulated_sensor_system_copies_no_sensor_state_per_step(monkeypatch):
    """The loop of one context: Drake copies the holder twice a step, never the
    sensor state (but once, on leaving the system's model value); a clone of the
    context makes the next step copy it, once."""
    from pydrake.systems.analysis import Simulator

    from vcs_fmu.drake import VirtualCollisionSensorSystem

    params = SensorParams(n_joints=2)
    system = VirtualCollisionSensorSystem(params)
    sim = Simulator(system)
    context = sim.get_mutable_context()
    system.get_measured_current_input_port().FixValue(context, [1.0, 2.0])
    system.get_model_current_input_port().FixValue(context, [1.0, 1.5])
    system.get_adapt_request_input_port().FixValue(context, [0.0])
    copies = _count_state_copies(monkeypatch)
    sim.AdvanceTo(0.5 * params.dt)      # the update at t = 0
    # the context shared its state with the system's model value: its first
    # update took its own copy, and no later one copies
    assert len(copies) == 1
    copies.clear()
    sim.AdvanceTo(200.5 * params.dt)
    assert copies == []
    assert system.get_sensor_state(context).k == 201      # samples at 0, dt, ..., 200 dt
    kept = context.Clone()                               # shares the state until a step
    sim.AdvanceTo(210.5 * params.dt)
    assert len(copies) == 1
    assert system.get_sensor_state(kept).k == 201        # the clone saw none of it
    assert system.get_sensor_state(context).k == 211
