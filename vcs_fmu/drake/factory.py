"""The sensor system of a name: ``"python"``, ``"c"`` or ``"fmu"``.

``vcs simulate --sensor``, the evaluation's in-loop runs and
:func:`vcs_fmu.drake.add_collision_sensor` pick one of them:
``"python"`` (the reference, :class:`~vcs_fmu.drake.VirtualCollisionSensorSystem`),
``"c"`` (the C core through ctypes, :class:`~vcs_fmu.drake.CoreCollisionSensorSystem`) or
``"fmu"`` (the FMU through fmpy, :class:`~vcs_fmu.drake.FmuSensorSystem`).
"""

from __future__ import annotations

from vcs_fmu.params import SensorParams

__all__ = ["SENSOR_KINDS", "make_sensor_system"]

#: The names :func:`make_sensor_system` accepts: the implementation in the loop.
SENSOR_KINDS = ("python", "c", "fmu")


def make_sensor_system(kind: str, params: SensorParams):
    """The sensor of name ``kind`` as a Drake ``LeafSystem`` (``None`` for ``"none"``).

    Parameters
    ----------
    kind : {"python", "c", "fmu", "none"}
    params : SensorParams

    Returns
    -------
    CollisionSensorSystem or FmuSensorSystem or None
        Ports and accessors the same for all three.

    Raises
    ------
    ValueError
        An unknown name.
    """
    if kind == "python":
        from vcs_fmu.drake.systems import VirtualCollisionSensorSystem

        return VirtualCollisionSensorSystem(params)
    if kind == "c":
        from vcs_fmu.drake.systems import CoreCollisionSensorSystem

        return CoreCollisionSensorSystem(params)
    if kind == "fmu":
        from vcs_fmu.drake.fmu_sensor import FmuSensorSystem

        return FmuSensorSystem(params)
    if kind == "none":
        return None
    raise ValueError(f"--sensor: unknown sensor {kind!r} ({', '.join(SENSOR_KINDS)})")
