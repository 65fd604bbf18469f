"""The sensor FMU in a Drake diagram: what ``vcs simulate --sensor fmu`` runs.

:func:`FmuSensorSystem` builds (once, into a cache folder outside the
repository) the sensor FMU for ``params.n_joints`` joints and wraps it into
a :class:`vcs_fmu.fmu_system.FmuSystem` with the ports of
:class:`vcs_fmu.drake.VirtualCollisionSensorSystem`, stepped every
``params.dt``. The FMU version is FMI 2.0 unless ``VCS_FMI_VERSION=3`` is
set in the environment or ``fmi_version`` is given.
"""

from __future__ import annotations

import os
from pathlib import Path

from vcs_fmu.fmu_system import make_sensor_fmu_system
from vcs_fmu.params import SensorParams


def FmuSensorSystem(params: SensorParams | None = None, fmi_version: str | None = None,  # noqa: N802
                    fmu_path: str | Path | None = None):
    """The sensor FMU as a Drake system (ports as the Python sensor system).

    Parameters
    ----------
    params : SensorParams, optional
        Start values of the FMU's parameters (default ``SensorParams()``).
    fmi_version : {"2", "3"}, optional
        Default ``$VCS_FMI_VERSION`` or "2".
    fmu_path : path, optional
        Use this FMU instead of building one.
    """
    version = str(fmi_version or os.environ.get("VCS_FMI_VERSION", "2"))
    if version not in ("2", "3"):
        raise ValueError(f"fmi_version: must be 2 or 3, got {version!r}")
    return make_sensor_fmu_system(params, fmu_path=fmu_path, fmi_version=version)
