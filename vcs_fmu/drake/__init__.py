"""The virtual collision sensor's Drake face: everything a user wires into a diagram.

- the sensor systems, one set of ports (:mod:`vcs_fmu.signals`):
  :class:`VirtualCollisionSensorSystem` (the Python reference),
  :class:`CoreCollisionSensorSystem` (the C core) and :class:`FmuSensorSystem`
  (the FMU), all :func:`make_sensor_system` by name;
- :class:`FmuSystem`: any FMI 2.0 / 3.0 co-simulation FMU as a Drake system;
- the helpers of a user's diagram: :func:`add_collision_sensor` (model currents by
  an internal model's inverse dynamics, measured currents from the plant's
  actuation, the adaptation request, the sensor, wired), :func:`connect_sensor`
  (the sensor on currents a diagram already has) and :func:`add_contact_monitor`
  (the ground truth of a verification test).
"""

from vcs_fmu.drake.contact import ContactMonitor
from vcs_fmu.drake.diagram import (
    AdaptRequestSource,
    CollisionSensor,
    MeasuredCurrentSystem,
    ModelCurrentSystem,
    add_collision_sensor,
    add_contact_monitor,
    connect_sensor,
    internal_model_context,
    torque_per_ampere,
)
from vcs_fmu.drake.factory import make_sensor_system
from vcs_fmu.drake.fmu_sensor import FmuSensorSystem
from vcs_fmu.drake.fmu_system import FmuSystem
from vcs_fmu.drake.systems import (
    CollisionSensorSystem,
    CoreCollisionSensorSystem,
    VirtualCollisionSensorSystem,
    add_port_accessors,
    unpack_signals,
)

__all__ = [
    "AdaptRequestSource",
    "CollisionSensor",
    "CollisionSensorSystem",
    "ContactMonitor",
    "CoreCollisionSensorSystem",
    "FmuSensorSystem",
    "FmuSystem",
    "MeasuredCurrentSystem",
    "ModelCurrentSystem",
    "VirtualCollisionSensorSystem",
    "add_collision_sensor",
    "add_contact_monitor",
    "add_port_accessors",
    "connect_sensor",
    "internal_model_context",
    "make_sensor_system",
    "torque_per_ampere",
    "unpack_signals",
]
