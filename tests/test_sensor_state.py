"""The sensor state: copies are complete and independent (Drake contexts, FMU rollback)."""

from __future__ import annotations

import copy

import numpy as np

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.sensor_state import _Joint
from vcs_fmu.testing.synthetic import cyclic_currents


def _run_some(sensor, trace, a, b):
    return sensor.run(trace.measured_current[a:b], trace.model_current[a:b],
                      trace.time[a:b] >= 0.5)


def test_joint_copy_copies_every_slot_and_detaches_the_lists():
    sensor = VirtualCollisionSensor(SensorParams(n_joints=1))
    trace = cyclic_currents(n_joints=1, cycles=1, seed=4)
    _run_some(sensor, trace, 0, 1500)
    joint = sensor._state.joints[0]
    twin = copy.deepcopy(joint)
    for name in _Joint.__slots__:
        assert getattr(twin, name) == getattr(joint, name), name
        if isinstance(getattr(joint, name), list):
            assert getattr(twin, name) is not getattr(joint, name), name


def test_restored_state_replays_identically_and_copies_do_not_interfere():
    params = SensorParams(learning_time_s=1.0)
    trace = cyclic_currents(cycles=3, seed=5)
    sensor = VirtualCollisionSensor(params)
    _run_some(sensor, trace, 0, 2000)
    snapshot = sensor.get_state()
    first = _run_some(sensor, trace, 2000, 6000)
    sensor.set_state(snapshot)
    second = _run_some(sensor, trace, 2000, 6000)
    for name in ("residue", "threshold", "coll_bias", "model_error"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    np.testing.assert_array_equal(first.adapt_state, second.adapt_state)
    # the snapshot itself was not changed by either run
    sensor.set_state(snapshot)
    third = _run_some(sensor, trace, 2000, 6000)
    np.testing.assert_array_equal(first.threshold, third.threshold)
