"""The sensor FMU in a Drake diagram: what ``vcs simulate --sensor fmu`` runs.

:class:`FmuSensorSystem` is a :class:`vcs_fmu.fmu_system.FmuSystem` on the
sensor FMU for ``params.n_joints`` joints (built once into a cache folder
outside the repository, :func:`fmu_build.build.sensor_fmu_path`, unless a
path is given), with the ports of
:class:`vcs_fmu.drake.VirtualCollisionSensorSystem` in the same order
(:mod:`vcs_fmu.signals`), stepped every ``params.dt``. The FMU version is
FMI 2.0 unless ``VCS_FMI_VERSION=3`` is set in the environment or
``fmi_version`` is given.
"""

from __future__ import annotations

import os
from pathlib import Path

from fmu_build.build import sensor_fmu_path
from fmu_build.variables import sensor_start_values
from vcs_fmu.drake import add_port_accessors
from vcs_fmu.fmu_system import FmuSystem
from vcs_fmu.params import SensorParams
from vcs_fmu.signals import INPUTS, PACKED_OUTPUTS, names

__all__ = ["SENSOR_INPUTS", "SENSOR_OUTPUTS", "FmuSensorSystem"]

#: Inputs of the sensor FMU made ports, named as those of the Python system.
SENSOR_INPUTS = names(INPUTS)
#: Outputs of the sensor FMU made ports, in the order of the Python system's
#: ports and of its packed ``signals`` port.
SENSOR_OUTPUTS = names(PACKED_OUTPUTS)
#: Inputs that may stay unconnected, with the value they then take.
OPTIONAL_INPUTS = {s.name: s.default for s in INPUTS
                   if s.name in ("adapt_request", "supervision_scale", "acknowledge")}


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
    """

    def __init__(self, params: SensorParams | None = None, fmi_version: str | None = None,
                 fmu_path: str | Path | None = None) -> None:
        version = str(fmi_version or os.environ.get("VCS_FMI_VERSION", "2"))
        if version not in ("2", "3"):
            raise ValueError(f"fmi_version: must be 2 or 3, got {version!r}")
        params = params if params is not None else SensorParams()
        path = fmu_path if fmu_path is not None else sensor_fmu_path(params.n_joints, version)
        super().__init__(path, SENSOR_INPUTS, SENSOR_OUTPUTS, period=params.dt,
                         start_values=sensor_start_values(params), packed_output="signals",
                         input_defaults=OPTIONAL_INPUTS)
        self.params = params
        self.set_name("VirtualCollisionSensorFmu")
