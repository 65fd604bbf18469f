"""Virtual collision sensor for industrial robots.

After Indri, Trapani and Lazzero, "Development of a Virtual Collision Sensor
for Industrial Robots", Sensors 2017, 17, 1148. The sensor sees only two
signals per joint: the measured motor current and the current predicted by
the controller's internal dynamic model.
"""

from vcs_fmu.interface import CollisionSensor, make_sensor
from vcs_fmu.params import SensorParams
from vcs_fmu.sensor import AdaptState, JointState, SensorTrace, VirtualCollisionSensor

__all__ = [
    "AdaptState",
    "CollisionSensor",
    "JointState",
    "SensorParams",
    "SensorTrace",
    "VirtualCollisionSensor",
    "make_sensor",
]
