"""The sensor system of a name (vcs_fmu.drake.make_sensor_system)."""

from __future__ import annotations

import pytest

from vcs_fmu.drake import make_sensor_system
from vcs_fmu.params import SensorParams


def _params() -> SensorParams:
    return SensorParams(n_joints=2, dt=0.001)


@pytest.mark.parametrize("kind, cls", [("python", "VirtualCollisionSensorSystem"),
                                       ("c", "CoreCollisionSensorSystem")])
def test_each_name_gives_its_sensor_system_with_the_testbed_ports(kind, cls):
    system = make_sensor_system(kind, _params())
    assert type(system).__name__ == cls
    for port in ("measured_current", "model_current", "adapt_request"):
        assert system.GetInputPort(port).size() in (1, 2)
    assert system.GetOutputPort("collision_any").size() == 1


def test_none_means_no_sensor():
    assert make_sensor_system("none", _params()) is None


def test_unknown_name_is_refused_naming_it_and_the_choices():
    with pytest.raises(ValueError, match=r"unknown sensor 'matlab' \(python, c, fmu\)"):
        make_sensor_system("matlab", _params())


@pytest.mark.parametrize("kind, cls", [("python", "VirtualCollisionSensor"), ("c", "CSensor")])
def test_both_implementations_satisfy_the_one_sensor_interface(kind, cls):
    from vcs_fmu import CollisionSensor, make_sensor
    from vcs_fmu.envelope import EnvelopeMode
    from vcs_fmu.sensor_state import AdaptState

    sensor = make_sensor(kind, _params())
    assert type(sensor).__name__ == cls
    assert isinstance(sensor, CollisionSensor)
    sensor.step([0.1, 0.2], [0.1, 0.2], adapt_request=True)
    assert type(sensor.adapt_state) is AdaptState and sensor.adapt_state == AdaptState.INIT
    assert type(sensor.envelope_mode) is EnvelopeMode
    snapshot = sensor.get_state()
    sensor.step([5.0, 5.0], [0.0, 0.0])
    sensor.set_state(snapshot)
    assert sensor.adapt_state == AdaptState.INIT


def test_an_unknown_implementation_is_refused_naming_the_choices():
    from vcs_fmu import make_sensor

    with pytest.raises(ValueError, match=r"one of c, python, got 'fmu'"):
        make_sensor("fmu", _params())
