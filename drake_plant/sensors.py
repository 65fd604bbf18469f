"""The sensor systems the testbed can put in the loop, chosen by name.

``vcs simulate --sensor`` and the evaluation's in-loop runs pick one of (``vcs simulate``
without ``--sensor``: :func:`default_sensor_kind`, the C core):
``"python"`` (the reference, :class:`vcs_fmu.drake.VirtualCollisionSensorSystem`),
``"c"`` (the C core through ctypes, :class:`vcs_fmu.drake.CoreCollisionSensorSystem`),
``"fmu"`` (the FMU through fmpy, :class:`fmu_build.drake_system.FmuSensorSystem`)
or ``"none"``. Each is imported when asked for, so a run of one does not load
the others' dependencies.
"""

from __future__ import annotations

from vcs_fmu.params import BASIC_SENSOR, PAPER_SENSOR

__all__ = ["BASIC_SENSOR", "ENVELOPE_SENSOR", "PAPER_SENSOR", "REPLAY_KINDS", "SENSOR_KINDS",
           "SENSOR_MODES", "default_sensor_kind", "make_sensor_system", "replay_kind"]

#: What makes the sensor the *envelope* one: the adaptive sensor's parameters and
#: adaptation request with the cycle envelope on (the default sensor).
ENVELOPE_SENSOR = {"cycle_envelope": True}

#: The sensor detectors the evaluation replays on every recording, and the campaigns
#: register by the same names: name -> (adaptation requested, ``SensorParams`` changes).
#: "basic" and "paper" are the paper's sensors exactly as published (Remark 4's basic
#: one, and the adaptive one: the preset "paper"); "adaptive" is the default sensor
#: with an adaptation request (the cycle envelope on), "envelope" the same named for
#: what it adds.
SENSOR_MODES: dict[str, tuple[bool, dict]] = {
    "basic": (False, BASIC_SENSOR),
    "paper": (True, PAPER_SENSOR),
    "adaptive": (True, {}),
    "envelope": (True, ENVELOPE_SENSOR),
}

#: The names :func:`make_sensor_system` accepts besides ``"none"``: the implementation
#: in the loop.
SENSOR_KINDS = ("python", "c", "fmu")

#: The implementations a recording is replayed through: the reference and the C core (the
#: FMU's code, without fmpy's per-sample calls: the same numbers).
REPLAY_KINDS = ("c", "python")


def replay_kind(kind: str) -> str:
    """The replay implementation that stands for sensor ``kind``: the reference for
    ``"python"``, the C core for ``"c"`` and ``"fmu"`` (what the FMU ships)."""
    if kind not in SENSOR_KINDS:
        raise ValueError(f"--sensor: unknown sensor {kind!r} ({', '.join(SENSOR_KINDS)})")
    return "python" if kind == "python" else "c"


def default_sensor_kind() -> tuple[str, str | None]:
    """The sensor ``vcs simulate`` runs unless told: ``"c"``, the C core (the fast path in
    the loop, what the FMU ships; the back-to-back tests hold it equal to the reference).
    Returns the kind and a note (always None).

    Raises
    ------
    vcs_fmu.native.NativeLibraryError
        The C core library of the package is missing or stale (one line, naming
        ``--sensor python`` as the way to run the reference).
    """
    from vcs_fmu.native import library_path

    library_path("vcs_core")
    return "c", None


def make_sensor_system(kind: str, params):
    """The sensor of name ``kind`` as a Drake System (``None`` for ``"none"``).

    Parameters
    ----------
    kind : {"python", "c", "fmu", "none"}
    params : vcs_fmu.SensorParams

    Raises
    ------
    ValueError
        An unknown name.
    """
    if kind == "python":
        from vcs_fmu.drake import VirtualCollisionSensorSystem

        return VirtualCollisionSensorSystem(params)
    if kind == "c":
        from vcs_fmu.drake import CoreCollisionSensorSystem

        return CoreCollisionSensorSystem(params)
    if kind == "fmu":
        from fmu_build.drake_system import FmuSensorSystem

        return FmuSensorSystem(params)
    if kind == "none":
        return None
    raise ValueError(f"--sensor: unknown sensor {kind!r} ({', '.join(SENSOR_KINDS)})")
