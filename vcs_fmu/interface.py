"""One interface for the sensor's implementations, and the sensor of a name.

:class:`CollisionSensor` is what both implementations satisfy: the Python reference
(:class:`vcs_fmu.VirtualCollisionSensor`, the specification) and the C core
(:class:`vcs_fmu.ccore.CSensor`, what the FMU ships, equal to the last bit by the
back-to-back tests). Code that runs "a sensor" (``vcs replay``, the evaluation's
replays, benchmarks) takes either, made by :func:`make_sensor`.

The state snapshot is each implementation's own: ``get_state`` returns what the same
implementation's ``set_state`` restores (the reference an inspectable
:class:`vcs_fmu.sensor_state.SensorState`, the C core the serialisation the FMU's
FMU state carries, as bytes); everything else has the same names, types and units.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from vcs_fmu.envelope import EnvelopeMode
from vcs_fmu.params import SensorParams
from vcs_fmu.sensor_state import AdaptState

__all__ = ["SENSOR_IMPLEMENTATIONS", "CollisionSensor", "make_sensor"]

#: The names :func:`make_sensor` takes: ``"python"``, the reference; ``"c"``, the C core.
SENSOR_IMPLEMENTATIONS = ("c", "python")


@runtime_checkable
class CollisionSensor(Protocol):
    """The virtual collision sensor, whichever implementation runs it.

    Attributes
    ----------
    params : SensorParams
        The parameters it was made with.
    """

    params: SensorParams

    def reset(self) -> None:
        """Return to the state after construction."""

    def get_state(self) -> Any:
        """A snapshot of the whole state, for :meth:`set_state` of the same implementation."""

    def set_state(self, state: Any) -> None:
        """Restore a snapshot of :meth:`get_state`; ``ValueError`` if it does not fit."""

    @property
    def adapt_state(self) -> AdaptState:
        """State of the sensitivity FSM (Figure 10)."""

    @property
    def envelope_mode(self) -> EnvelopeMode:
        """Mode of the cycle envelope."""

    @property
    def coll_ident(self) -> np.ndarray:
        """Coll_Ident per joint (eq. 13), in A."""

    @property
    def set_time(self) -> float | None:
        """When the Set service applied the learned sensitivity, s (None before)."""

    @property
    def set_record(self) -> dict:
        """When the Set service applied and why."""

    def step(self, measured_current, model_current, adapt_request: bool = False,
             supervision_scale: float = 1.0):
        """One sample: the signals of :mod:`vcs_fmu.signals` (a ``SensorSample``)."""

    def run(self, measured_current, model_current, adapt_request=None,
            supervision_scale=None):
        """Whole arrays, time first: a ``SensorTrace``."""


def make_sensor(kind: str, params: SensorParams | None = None) -> CollisionSensor:
    """The sensor implementation of name ``kind`` with ``params``.

    Parameters
    ----------
    kind : {"c", "python"}
        The C core (fast; what the FMU ships) or the Python reference.
    params : SensorParams, optional
        Default ``SensorParams()``.

    Raises
    ------
    ValueError
        An unknown name.
    vcs_fmu.native.NativeLibraryError
        ``"c"`` and the package's C core is missing or stale.
    """
    if kind == "python":
        from vcs_fmu.sensor import VirtualCollisionSensor

        return VirtualCollisionSensor(params)
    if kind == "c":
        from vcs_fmu.ccore import CSensor

        return CSensor(params)
    raise ValueError(f"--sensor: must be one of {', '.join(SENSOR_IMPLEMENTATIONS)}, "
                     f"got {kind!r}")
