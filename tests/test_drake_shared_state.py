"""The copy-on-write holder of the Python sensor system's state, and the C system's
generation: a context never sees another's changes, the usual step copies nothing."""

from __future__ import annotations

import copy

from vcs_fmu.drake import _SharedState
from vcs_fmu.params import SensorParams
from vcs_fmu.sensor import VirtualCollisionSensor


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
