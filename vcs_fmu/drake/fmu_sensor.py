"""The sensor FMU in a Drake diagram: what ``vcs simulate --sensor fmu`` runs.

:class:`FmuSensorSystem` is a :class:`vcs_fmu.drake.FmuSystem` on the
sensor FMU for ``params.n_joints`` joints (built once into a cache folder
outside the repository by the FMU builder the package installs, unless a
path is given), with the ports of
:class:`vcs_fmu.drake.VirtualCollisionSensorSystem` in the same order
(:mod:`vcs_fmu.signals`), stepped every ``params.dt``. The FMU version is
FMI 2.0 unless ``VCS_FMI_VERSION=3`` is set in the environment or
``fmi_version`` is given.

The builder is found by its entry point (group ``vcs_fmu.sensor_fmu``, name
``build``: a callable ``build(n_joints, fmi_version) -> path``), which the
``vcs-fmu`` distribution declares for :func:`fmu_build.build.sensor_fmu_path`; the
sensor package itself knows nothing of how an FMU is packed.
"""

from __future__ import annotations

import os
from importlib.metadata import entry_points
from pathlib import Path

from vcs_fmu.drake.fmu_system import FmuSystem
from vcs_fmu.drake.systems import add_port_accessors
from vcs_fmu.params import SensorParams
from vcs_fmu.signals import INPUTS, PACKED_OUTPUTS, names, sensor_start_values

__all__ = ["SENSOR_INPUTS", "SENSOR_OUTPUTS", "FmuSensorSystem", "sensor_fmu"]

#: The entry-point group of the sensor FMU's builder.
FMU_BUILDER_GROUP = "vcs_fmu.sensor_fmu"

#: Inputs of the sensor FMU made ports, named as those of the Python system.
SENSOR_INPUTS = names(INPUTS)
#: Outputs of the sensor FMU made ports, in the order of the Python system's
#: ports and of its packed ``signals`` port.
SENSOR_OUTPUTS = names(PACKED_OUTPUTS)
#: Inputs that may stay unconnected, with the value they then take.
OPTIONAL_INPUTS = {s.name: s.default for s in INPUTS
                   if s.name in ("adapt_request", "supervision_scale", "acknowledge")}


def sensor_fmu(n_joints: int, fmi_version: str = "2") -> Path:
    """The sensor FMU for ``n_joints`` joints, from the installed FMU builder.

    Raises
    ------
    RuntimeError
        No builder is installed (a copy of the sensor package without ``fmu_build``):
        pass ``fmu_path``, an FMU built by ``vcs build-fmu``.
    """
    found = entry_points(group=FMU_BUILDER_GROUP, name="build")
    if not found:
        raise RuntimeError("FmuSensorSystem: no sensor FMU builder is installed (entry point "
                           f"{FMU_BUILDER_GROUP}:build); pass fmu_path, an FMU built by "
                           "`vcs build-fmu`")
    return Path(next(iter(found)).load()(n_joints, fmi_version))


@add_port_accessors
class FmuSensorSystem(FmuSystem):
    """The sensor FMU as a Drake system (ports as the Python sensor system).

    Input ports measured_current, model_current, adapt_request (optional: no
    request), supervision_scale (optional: 1) and acknowledge (optional: never); output
    ports those of
    :class:`vcs_fmu.drake.CollisionSensorSystem`, ``signals`` included, with
    the same ``get_*_port`` accessors; stepped every ``params.dt``; every
    parameter, the learning ones included, from ``params``.

    Parameters
    ----------
    params : SensorParams, optional
        Start values of the FMU's parameters (default ``SensorParams()``).
    fmi_version : {"2", "3"}, optional
        FMI version of the FMU built when ``fmu_path`` is not given
        (default ``$VCS_FMI_VERSION`` or "2").
    fmu_path : path, optional
        A sensor FMU built by ``vcs build-fmu`` for ``params.n_joints``
        joints, used instead of building one.

    Examples
    --------
    >>> from vcs_fmu import SensorParams
    >>> from vcs_fmu.drake import FmuSensorSystem
    >>> sensor = FmuSensorSystem(SensorParams(n_joints=2))     # builds (once) a 2-joint FMU
    >>> sensor.get_collision_output_port().size()
    2
    """

    def __init__(self, params: SensorParams | None = None, fmi_version: str | None = None,
                 fmu_path: str | Path | None = None) -> None:
        version = str(fmi_version or os.environ.get("VCS_FMI_VERSION", "2"))
        if version not in ("2", "3"):
            raise ValueError(f"fmi_version: must be 2 or 3, got {version!r}")
        params = params if params is not None else SensorParams()
        path = fmu_path if fmu_path is not None else sensor_fmu(params.n_joints, version)
        super().__init__(path, SENSOR_INPUTS, SENSOR_OUTPUTS, period=params.dt,
                         start_values=sensor_start_values(params), packed_output="signals",
                         input_defaults=OPTIONAL_INPUTS)
        self.params = params
        self.set_name("VirtualCollisionSensorFmu")
