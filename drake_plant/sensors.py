"""The sensor modes the testbed compares, and the sensor it runs unless told.

The implementations in the loop (``"python"``, ``"c"``, ``"fmu"``) are the sensor
package's (:func:`vcs_fmu.drake.make_sensor_system`); here are the *modes* the
evaluation replays on every recording and campaigns name (:data:`SENSOR_MODES`), and
the choice of ``vcs simulate`` without ``--sensor`` (:func:`default_sensor_kind`).
"""

from __future__ import annotations

from vcs_fmu.drake.factory import SENSOR_KINDS
from vcs_fmu.interface import SENSOR_IMPLEMENTATIONS
from vcs_fmu.params import BASIC_SENSOR, PAPER_SENSOR

__all__ = ["BASIC_SENSOR", "ENVELOPE_SENSOR", "PAPER_SENSOR", "REPLAY_KINDS", "SENSOR_KINDS",
           "SENSOR_MODES", "default_sensor_kind", "replay_kind"]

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

#: The implementations a recording is replayed through: the reference and the C core (the
#: FMU's code, without fmpy's per-sample calls: the same numbers).
REPLAY_KINDS = SENSOR_IMPLEMENTATIONS


def replay_kind(kind: str) -> str:
    """The replay implementation that stands for sensor ``kind``: the reference for
    ``"python"``, the C core for ``"c"`` and ``"fmu"`` (what the FMU ships)."""
    if kind not in SENSOR_KINDS:
        raise ValueError(f"--sensor: unknown sensor {kind!r} ({', '.join(SENSOR_KINDS)})")
    return "python" if kind == "python" else "c"


def default_sensor_kind() -> str:
    """The sensor ``vcs simulate`` runs unless told: ``"c"``, the C core (the fast path in
    the loop, what the FMU ships; the back-to-back tests hold it equal to the reference).

    Raises
    ------
    vcs_fmu.native.NativeLibraryError
        The C core library of the package is missing or stale (one line, naming
        ``--sensor python`` as the way to run the reference).
    """
    from vcs_fmu.native import library_path

    library_path("vcs_core")
    return "c"
