"""Detectors a campaign scores on each case's recording.

A detector is a name and a function ``score(scenario, recording, campaign)``
returning the collisions and false alarms it found (:class:`Detector`);
:func:`register_detector` adds one. The virtual-sensor variants are
:func:`sensor_detector` calls: ``"basic"`` is the paper's basic sensor (no
adaptation request, alpha = 1: Remark 4), ``"adaptive"`` the sensor with the
scenario's request and parameters, ``"envelope"`` the adaptive one with
``cycle_envelope=True`` (all three from :data:`drake_plant.sensors.SENSOR_MODES`,
the modes ``vcs evaluate`` replays too); a variant with other parameters (for
instance ``SensorParams(cycle_envelope=True)``) is one more line::

    register_detector(sensor_detector("envelope", adaptive=True, cycle_envelope=True))

``"observer"`` is the generalised-momentum observer
(:mod:`drake_plant.evaluation.momentum_observer`) with constant thresholds
``margin`` times its largest |r_i| before the first obstacle is placed (the
cycles the adaptive sensor learns on), or ``[observer] threshold_nm``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from drake_plant.scenario import Scenario
from drake_plant.sensors import SENSOR_MODES

__all__ = ["DETECTORS", "Detector", "placement_time", "register_detector", "sensor_detector"]


@dataclass(frozen=True)
class Detector:
    """A detector scored on each case's recording.

    ``score(scenario, recording, campaign)`` returns a dict with
    ``collisions`` (as :func:`vcs_fmu.results.score_detections`, each with
    ``force_at_detection_n``), ``false_alarms``, and whatever describes the
    run for ``result.json`` (``sensor_params``, ``adaptation``, ...).
    """

    name: str
    description: str
    score: Callable[[Scenario, Any, Any], dict]


#: Detectors by name; :func:`register_detector` adds one.
DETECTORS: dict[str, Detector] = {}


def register_detector(detector: Detector) -> Detector:
    """Make ``detector`` available to campaign files by its name."""
    DETECTORS[detector.name] = detector
    return detector


def sensor_detector(name: str, adaptive: bool, description: str = "",
                    **param_changes: Any) -> Detector:
    """The virtual collision sensor replayed with ``param_changes`` on the scenario's parameters.

    Parameters
    ----------
    name : str
        The name campaign files use.
    adaptive : bool
        Request adaptation as the scenario says (True) or never (False).
    param_changes
        :class:`vcs_fmu.SensorParams` fields changed (``alpha=1.0``, ``cycle_envelope=True``).
    """

    def score(sc: Scenario, rec, campaign: Any) -> dict:
        from drake_plant.evaluation.tasks import envelope_standby, force_at
        from vcs_fmu.interface import make_sensor
        from vcs_fmu.results import CoverageLog, score_detections

        params = rec.params.replace(**param_changes) if param_changes else rec.params
        sensor = make_sensor(campaign.replay, params)
        trace = sensor.run(rec.measured_current, rec.model_current,
                           rec.adapt_request if adaptive else None)
        cols, fas = score_detections(rec.time, trace.collision, rec.events,
                                     window_s=rec.window_s)
        for c in cols:
            c["force_at_detection_n"] = force_at(rec, c)
        coverage = CoverageLog(params.n_joints, params.startup_hold_s)
        coverage.add(trace.time, trace.joint_state, trace.input_fault, trace.envelope_tested,
                     trace.envelope_armed)
        return {"sensor": f"{name} ({campaign.replay}, replayed)", "collisions": cols,
                "false_alarms": fas, "sensor_params": params.to_dict(),
                "adaptation": {"requested": adaptive, "set_time": sensor.set_time,
                               "coll_bias": trace.coll_bias[-1].tolist()
                               if len(trace.time) else None},
                "envelope_standby": envelope_standby(params, trace.envelope_standby, rec.dt,
                                                     float(rec.time[0]) if len(rec.time)
                                                     else 0.0),
                "coverage": coverage.record()}

    return Detector(name, description or f"virtual sensor, adaptive={adaptive}, "
                    f"changes {param_changes}", score)


def placement_time(sc: Scenario, period_s: float) -> float | None:
    """When the first obstacle enters the scene, s (None: no obstacle)."""
    times = [((ob.place_cycle - 1) * period_s if ob.place_cycle else 0.0) + ob.place_time_s
             for ob in sc.obstacles]
    return min(times) if times else None


def _score_observer(sc: Scenario, rec, campaign: Any) -> dict:
    from drake_plant.evaluation.tasks import force_at, observer_residual
    from vcs_fmu.results import score_detections

    opts = campaign.observer
    gain = float(opts.get("gain_1_s", 50.0))
    margin = float(opts.get("margin", 1.1))
    r = observer_residual(sc, rec, gain)
    if "threshold_nm" in opts:
        thr = np.broadcast_to(np.asarray(opts["threshold_nm"], float), (r.shape[1],))
        how = "[observer] threshold_nm"
    else:
        t_cal = placement_time(sc, rec.period_s)
        if t_cal is None:
            t_cal = rec.duration_s
        k = int(round(t_cal / rec.dt))
        if k < int(round(rec.period_s / rec.dt)):
            raise ValueError("observer: an obstacle is placed within the first cycle, "
                             "so there is no collision-free stretch to set the thresholds "
                             "from; give [observer] threshold_nm")
        thr = margin * np.abs(r[:k]).max(axis=0)
        how = f"{margin:g} x max |r| over the first {t_cal:.3f} s (no obstacle placed)"
    cols, fas = score_detections(rec.time, np.abs(r) > thr, rec.events, window_s=rec.window_s)
    for c in cols:
        c["force_at_detection_n"] = force_at(rec, c)
    return {"sensor": "momentum observer (replayed)", "collisions": cols, "false_alarms": fas,
            "observer": {"gain_1_s": gain, "threshold_nm": thr.tolist(), "thresholds": how}}


_SENSOR_DESCRIPTIONS = {
    "basic": "the paper's basic sensor: no adaptation request, Coll_bias0, alpha = 1",
    "adaptive": "the adaptive sensor: the scenario's request and parameters",
    "envelope": "the adaptive sensor with the cycle envelope (cycle_envelope=True)",
}
for _name, (_adaptive, _changes) in SENSOR_MODES.items():
    register_detector(sensor_detector(_name, adaptive=_adaptive,
                                      description=_SENSOR_DESCRIPTIONS.get(_name, ""),
                                      **_changes))
register_detector(Detector(
    "observer", "generalised-momentum observer, constant thresholds", _score_observer))
