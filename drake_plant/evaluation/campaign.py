"""``vcs campaign``: many variants of a scenario on Dask, scored for several detectors.

A campaign file (TOML, see ``scenarios/campaigns/``) names a base scenario,
the factors that vary (a scenario key each), how the cases are drawn (a full
grid, random, or a scrambled Sobol sequence from :mod:`scipy.stats.qmc`), the
detectors to score and a seed::

    [campaign]
    name = "box-spread"
    scenario = "../default.toml"     # relative to this file
    sensors = ["adaptive", "basic", "observer"]
    method = "sobol"                 # grid | random | sobol
    samples = 64                     # random and sobol only
    seed = 1

    [[factors]]
    key = "obstacles.cardboard_box.mass_kg"     # section.key
    range = [5.0, 25.0]                         # random / sobol

    [[factors]]
    key = "obstacles.cardboard_box.position_m[1]"   # [k]: element k of a vector
    values = [-0.05, 0.0, 0.05]                     # grid (random / sobol: a choice)

    [observer]                       # the momentum observer's settings (optional)
    gain_1_s = 50.0
    margin = 1.1

A factor's key addresses the merged TOML of the scenario
(:func:`drake_plant.scenario.load_raw`): ``section.key``; entries of an
array of tables by their ``name`` (``obstacles.<name>.key``,
``program.moves.<name>.key``); ``[k]`` for element k (0-based) of a vector.
Each value is applied to the raw dict and the result typed and validated by
:func:`drake_plant.scenario.scenario_from_raw`, so a case is exactly the
scenario file one would write by hand. A range of two integers draws
integers (seeds).

Each case is a pure function of the campaign file, its index and the seed
(:func:`run_case`): the testbed records it once with no sensor in the loop
and the reaction off, then every detector replays the recording
(:data:`DETECTORS`). The results go to ``DIR/cases.parquet`` (one row per
case and detector, columns in :data:`ROW_COLUMNS` plus one per factor) and
``DIR/cases/<case>/result.json``, written by this process as cases finish;
``--resume`` runs only the cases with no rows. ``DIR/report.md`` is
:mod:`drake_plant.evaluation.campaign_report`.

Detectors
---------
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

import copy
import dataclasses
import hashlib
import json
import math
import os
import sys
import time as wall
import tomllib
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drake_plant.evaluation.campaign_report import rerun_command
from drake_plant.evaluation.engine import Engine, log
from drake_plant.scenario import (
    SECTIONS,
    Move,
    Obstacle,
    RawScenario,
    Scenario,
    ScenarioError,
    Support,
    load_raw,
    resolve_arm_file,
    scenario_from_raw,
)
from drake_plant.sensors import SENSOR_MODES

__all__ = ["DETECTORS", "ROW_COLUMNS", "Campaign", "CampaignError", "Detector", "Factor",
           "cli_campaign", "load_campaign", "register_detector", "run_campaign", "run_case",
           "sensor_detector"]

#: The columns of ``cases.parquet`` before the factor columns (DESIGN.md, "Campaigns").
ROW_COLUMNS = ("case", "sensor", "status", "error", "n_collisions", "detected",
               "detection_delay", "force_at_detection", "false_alarms", "simulated_s", "wall_s")

_CAMPAIGN_KEYS = {"name", "scenario", "sensors", "method", "samples", "seed", "replay"}
_FACTOR_KEYS = {"key", "values", "range"}
_OBSERVER_KEYS = {"gain_1_s", "margin", "threshold_nm"}
_METHODS = ("grid", "random", "sobol")


class CampaignError(ValueError):
    """A campaign file is invalid; the message names the file, the section and the key."""


# -- detectors ---------------------------------------------------------------------------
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
    score: Callable[[Scenario, Any, Campaign], dict]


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

    def score(sc: Scenario, rec, campaign: Campaign) -> dict:
        from drake_plant.evaluation.tasks import envelope_standby, force_at, make_sensor
        from vcs_fmu.results import score_detections

        params = rec.params.replace(**param_changes) if param_changes else rec.params
        sensor = make_sensor(params, campaign.replay)
        trace = sensor.run(rec.measured_current, rec.model_current,
                           rec.adapt_request if adaptive else None)
        cols, fas = score_detections(rec.time, trace.collision, rec.events,
                                     window_s=rec.window_s)
        for c in cols:
            c["force_at_detection_n"] = force_at(rec, c)
        return {"sensor": f"{name} ({campaign.replay}, replayed)", "collisions": cols,
                "false_alarms": fas, "sensor_params": params.to_dict(),
                "adaptation": {"requested": adaptive, "set_time": sensor.set_time,
                               "coll_bias": trace.coll_bias[-1].tolist()
                               if len(trace.time) else None},
                "envelope_standby": envelope_standby(params, trace.envelope_standby, rec.dt,
                                                     float(rec.time[0]) if len(rec.time)
                                                     else 0.0)}

    return Detector(name, description or f"virtual sensor, adaptive={adaptive}, "
                    f"changes {param_changes}", score)


def placement_time(sc: Scenario, period_s: float) -> float | None:
    """When the first obstacle enters the scene, s (None: no obstacle)."""
    times = [((ob.place_cycle - 1) * period_s if ob.place_cycle else 0.0) + ob.place_time_s
             for ob in sc.obstacles]
    return min(times) if times else None


def _score_observer(sc: Scenario, rec, campaign: Campaign) -> dict:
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
    "envelope": "the adaptive sensor with the cycle envelope (cycle_envelope=True, issue 14)",
}
for _name, (_adaptive, _changes) in SENSOR_MODES.items():
    register_detector(sensor_detector(_name, adaptive=_adaptive,
                                      description=_SENSOR_DESCRIPTIONS.get(_name, ""),
                                      **_changes))
register_detector(Detector(
    "observer", "generalised-momentum observer, constant thresholds", _score_observer))


# -- the campaign file -----------------------------------------------------------------------
@dataclass(frozen=True)
class Factor:
    """One varied key: its address in the raw scenario and its values or range."""

    key: str
    address: tuple[str, ...]
    index: int | None
    values: tuple | None
    range: tuple[float, float] | None

    @property
    def integer(self) -> bool:
        """A range of two integers draws integers."""
        return self.range is not None and all(isinstance(v, int) for v in self.range)


@dataclass(frozen=True)
class Campaign:
    """A validated campaign: the base scenario (merged, untyped), factors and the case table."""

    path: Path
    name: str
    scenario_path: Path
    base: RawScenario = field(repr=False, compare=False)
    sensors: tuple[str, ...]
    method: str
    samples: int | None
    seed: int
    factors: tuple[Factor, ...]
    observer: dict = field(compare=False)
    replay: str
    cases: tuple[tuple, ...] = field(repr=False)

    @property
    def n_cases(self) -> int:
        """Number of cases."""
        return len(self.cases)

    def case_values(self, k: int) -> dict[str, Any]:
        """The factor values of case ``k`` by key."""
        return {f.key: v for f, v in zip(self.factors, self.cases[k], strict=True)}

    def case_raw(self, k: int) -> RawScenario:
        """The merged raw scenario of case ``k`` (base with the factor values)."""
        data = copy.deepcopy(self.base.data)
        for f, v in zip(self.factors, self.cases[k], strict=True):
            _apply(data, f, v)
        return RawScenario(self.base.path, data, self.base.origin)

    def case_scenario(self, k: int) -> Scenario:
        """The typed scenario of case ``k``; its name carries the case."""
        sc = scenario_from_raw(self.case_raw(k))
        sc.name = f"{sc.name}-case{k}"
        return sc

    def fingerprint(self) -> str:
        """A hash of everything that decides the rows (base scenario, cases, detectors)."""
        blob = json.dumps({"base": self.base.data, "cases": self.cases, "sensors": self.sensors,
                           "keys": [f.key for f in self.factors], "observer": self.observer,
                           "replay": self.replay}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _schema_of(cls: type) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls)}


def _sensor_fields() -> dict[str, Any]:
    from vcs_fmu.params import SensorParams

    return {f.name: f for f in dataclasses.fields(SensorParams) if f.name not in ("n_joints", "dt")}


def _parse_key(where: str, key: Any, base: RawScenario) -> tuple[tuple[str, ...], int | None]:
    """Check a factor key against the scenario's sections and the base; (address, index)."""
    if not isinstance(key, str) or not key:
        raise CampaignError(f"{where} key: must be a string like 'drives.seed', got {key!r}")
    index = None
    text = key
    if text.endswith("]"):
        head, _, k = text[:-1].rpartition("[")
        if not head or not k.isdigit():
            raise CampaignError(f"{where} key: {key!r}: [k] must be a 0-based element number")
        text, index = head, int(k)
    tokens = text.split(".")
    if len(tokens) < 2 or any(not t for t in tokens):
        raise CampaignError(f"{where} key: {key!r}: must be section.key "
                            f"(entries of [[obstacles]] and [[program.moves]] by name)")
    section = tokens[0]
    known = sorted(set(SECTIONS) | {"obstacles", "sensor"})
    node: Any = base.data
    if section == "obstacles":
        schema, rest = _schema_of(Obstacle), tokens[1:]
        node = _entry(where, key, base.data.get("obstacles", []), rest[0], "obstacles")
        rest = rest[1:]
    elif section == "sensor":
        schema, rest, node = _sensor_fields(), tokens[1:], base.data.get("sensor", {})
    elif section in SECTIONS:
        schema, rest, node = _schema_of(SECTIONS[section]), tokens[1:], \
            base.data.get(section, {})
    else:
        raise CampaignError(f"{where} key: {key!r}: unknown section {section!r} "
                            f"(known: {', '.join(known)})")
    label = section
    while True:
        if not rest:
            raise CampaignError(f"{where} key: {key!r}: names a table, not a key")
        name = rest[0]
        if name not in schema:
            raise CampaignError(f"{where} key: {key!r}: [{label}] has no key {name!r} "
                                f"(known: {', '.join(sorted(schema))})")
        if label == "program" and name == "moves":
            if len(rest) < 3:
                raise CampaignError(f"{where} key: {key!r}: a move is addressed "
                                    f"program.moves.<name>.<key>")
            node = _entry(where, key, node.get("moves", []) if isinstance(node, dict)
                          else [], rest[1], "program.moves")
            schema, label, rest = _schema_of(Move), f"program.moves {rest[1]!r}", rest[2:]
            continue
        if section == "obstacles" and name == "support" and len(rest) > 1:
            node = node.get("support", {}) if isinstance(node, dict) else {}
            schema, rest, label = _schema_of(Support), rest[1:], "obstacles support"
            continue
        if len(rest) > 1:
            raise CampaignError(f"{where} key: {key!r}: {name!r} is a key, not a table")
        break
    if index is not None:
        current = node.get(name) if isinstance(node, dict) else None
        if current is None:
            f = schema[name]
            current = f.default_factory() if f.default_factory is not dataclasses.MISSING \
                else f.default
        if not isinstance(current, (list, tuple)):
            raise CampaignError(f"{where} key: {key!r}: [{label}] {name} is one value "
                                f"({current!r}), not a vector; set the whole vector in the "
                                f"scenario to vary element {index}")
        if index >= len(current):
            raise CampaignError(f"{where} key: {key!r}: element {index} of a vector of "
                                f"{len(current)}")
    return tuple(tokens), index


def _entry(where: str, key: str, entries: Any, name: str, table: str) -> dict:
    if isinstance(entries, list):
        for e in entries:
            if isinstance(e, dict) and e.get("name") == name:
                return e
    names = [e.get("name") for e in entries if isinstance(e, dict)] \
        if isinstance(entries, list) else []
    raise CampaignError(f"{where} key: {key!r}: the scenario has no [[{table}]] named "
                        f"{name!r} (names: {', '.join(map(repr, names)) or 'none'})")


def _apply(data: dict, f: Factor, value: Any) -> None:
    """Set ``f`` to ``value`` in a raw scenario dict (in place)."""
    node: Any = data
    tokens = list(f.address)
    i = 0
    while i < len(tokens) - 1:
        t = tokens[i]
        if isinstance(node, dict) and isinstance(node.get(t), list) and t in ("obstacles",
                                                                               "moves"):
            node = next(e for e in node[t] if isinstance(e, dict) and e.get("name") ==
                        tokens[i + 1])
            i += 2
            continue
        node = node.setdefault(t, {})
        i += 1
    last = tokens[-1]
    if f.index is None:
        node[last] = value
        return
    current = node.get(last)
    if current is None:
        current = _default_vector(f)
    vec = list(current)
    vec[f.index] = value
    node[last] = vec


def _default_vector(f: Factor) -> list:
    section = f.address[0]
    schema = (_sensor_fields() if section == "sensor" else
              _schema_of(Obstacle) if section == "obstacles" else
              _schema_of(Move) if "moves" in f.address else
              _schema_of(Support) if "support" in f.address else _schema_of(SECTIONS[section]))
    fd = schema[f.address[-1]]
    return list(fd.default_factory() if fd.default_factory is not dataclasses.MISSING
                else fd.default)


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _refuse_unknown_keys(where: str, table: dict, known) -> None:
    """One-line error naming the first key of ``table`` not in ``known``."""
    bad = sorted(set(table) - set(known))
    if bad:
        raise CampaignError(f"{where} {bad[0]}: unknown key (known: {', '.join(sorted(known))})")


def _read_factor(path: Path, i: int, item: Any, method: str, base: RawScenario) -> Factor:
    where = f"{path}: [[factors]] #{i + 1}"
    if not isinstance(item, dict):
        raise CampaignError(f"{where}: must be a table")
    _refuse_unknown_keys(where, item, _FACTOR_KEYS)
    if "key" not in item:
        raise CampaignError(f"{where} key: required key missing")
    address, index = _parse_key(where, item["key"], base)
    where = f"{path}: [[factors]] {item['key']!r}"
    values = item.get("values")
    rng = item.get("range")
    if (values is None) == (rng is None):
        raise CampaignError(f"{where} values: give exactly one of values, range")
    if values is not None:
        if not isinstance(values, list) or not values:
            raise CampaignError(f"{where} values: must be a non-empty list, got {values!r}")
        values = tuple(values)
    if rng is not None:
        if method == "grid":
            raise CampaignError(f"{where} range: a grid takes values (range is for random "
                                f"and sobol)")
        if not isinstance(rng, list) or len(rng) != 2 or not all(map(_number, rng)) \
                or not rng[0] < rng[1]:
            raise CampaignError(f"{where} range: must be [low, high] with low < high, "
                                f"got {rng!r}")
        rng = tuple(rng)
    return Factor(item["key"], address, index, values, rng)


def _design(method: str, factors: tuple[Factor, ...], samples: int | None,
            seed: int) -> tuple[tuple, ...]:
    """The factor values of every case (a pure function of the arguments)."""
    if not factors:
        return ((),) * (samples or 1)
    if method == "grid":
        import itertools

        return tuple(itertools.product(*(f.values for f in factors)))
    if method == "random":
        u = np.random.default_rng(seed).random((samples, len(factors)))
    else:
        from scipy.stats import qmc

        with warnings.catch_warnings():           # n not a power of 2: balance warning
            warnings.simplefilter("ignore", UserWarning)
            u = qmc.Sobol(d=len(factors), scramble=True, seed=seed).random(samples)
    cases = []
    for row in u:
        case = []
        for f, x in zip(factors, row, strict=True):
            if f.values is not None:
                case.append(f.values[min(int(x * len(f.values)), len(f.values) - 1)])
            elif f.integer:
                lo, hi = f.range
                case.append(int(min(lo + math.floor(x * (hi - lo + 1)), hi)))
            else:
                lo, hi = f.range
                case.append(float(lo + x * (hi - lo)))
        cases.append(tuple(case))
    return tuple(cases)


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file.

    Every factor value (for a range: both ends) is applied to the base
    scenario and validated as a scenario, so a bad value stops the campaign
    before it starts.

    Raises
    ------
    FileNotFoundError
        The campaign file or its scenario does not exist.
    ValueError
        (:class:`CampaignError`) Anything else wrong; the one-line message
        names the campaign file, the section and the key.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: campaign file not found")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{path}: not valid TOML: {exc}") from None
    known = {"campaign", "factors", "observer"}
    bad = sorted(set(data) - known)
    if bad:
        raise CampaignError(f"{path}: [{bad[0]}]: unknown section (known: "
                            f"{', '.join(sorted(known))})")
    c = data.get("campaign")
    if not isinstance(c, dict):
        raise CampaignError(f"{path}: [campaign]: required section missing")
    _refuse_unknown_keys(f"{path}: [campaign]", c, _CAMPAIGN_KEYS)
    w = f"{path}: [campaign]"
    if not isinstance(c.get("scenario"), str):
        raise CampaignError(f"{w} scenario: required, the base scenario file (relative to "
                            f"this file)")
    scenario_path = Path(os.path.normpath(path.parent / c["scenario"]))
    if not scenario_path.is_file():
        raise CampaignError(f"{w} scenario: {str(scenario_path)!r} not found")
    sensors = c.get("sensors", ["adaptive", "basic"])
    if not isinstance(sensors, list) or not sensors or not all(isinstance(s, str)
                                                               for s in sensors):
        raise CampaignError(f"{w} sensors: must be a non-empty list of names, got {sensors!r}")
    for s in sensors:
        if s not in DETECTORS:
            raise CampaignError(f"{w} sensors: unknown sensor {s!r} (known: "
                                f"{', '.join(sorted(DETECTORS))})")
    if len(set(sensors)) != len(sensors):
        raise CampaignError(f"{w} sensors: a name given twice in {sensors!r}")
    method = c.get("method", "grid")
    if method not in _METHODS:
        raise CampaignError(f"{w} method: must be grid, random or sobol, got {method!r}")
    samples = c.get("samples")
    if method == "grid":
        if samples is not None:
            raise CampaignError(f"{w} samples: a grid runs every combination (samples is for "
                                f"random and sobol)")
    elif isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise CampaignError(f"{w} samples: {method} needs samples, a positive integer, "
                            f"got {samples!r}")
    seed = c.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise CampaignError(f"{w} seed: must be a non-negative integer, got {seed!r}")
    replay = c.get("replay", "fmu")
    if replay not in ("python", "fmu"):
        raise CampaignError(f"{w} replay: must be 'python' (the reference) or 'fmu' (the C "
                            f"core the FMU ships), got {replay!r}")
    name = c.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise CampaignError(f"{w} name: must be a string, got {name!r}")

    observer = data.get("observer", {})
    if not isinstance(observer, dict):
        raise CampaignError(f"{path}: [observer]: must be a table")
    _refuse_unknown_keys(f"{path}: [observer]", observer, _OBSERVER_KEYS)
    for key in ("gain_1_s", "margin"):
        if key in observer and not (_number(observer[key]) and observer[key] > 0):
            raise CampaignError(f"{path}: [observer] {key}: must be a positive number, "
                                f"got {observer[key]!r}")
    if "threshold_nm" in observer:
        t = observer["threshold_nm"]
        vals = t if isinstance(t, list) else [t]
        if not vals or not all(_number(v) and v > 0 for v in vals):
            raise CampaignError(f"{path}: [observer] threshold_nm: positive numbers (Nm), "
                                f"one or one per joint, got {t!r}")

    try:
        base = load_raw(scenario_path)
        scenario_from_raw(base)
    except (ScenarioError, FileNotFoundError) as exc:
        raise CampaignError(f"{w} scenario: {exc}") from None

    items = data.get("factors", [])
    if not isinstance(items, list):
        raise CampaignError(f"{path}: factors: must be an array of tables [[factors]]")
    factors = tuple(_read_factor(path, i, item, method, base) for i, item in enumerate(items))
    keys = [f.key for f in factors]
    for k in keys:
        if keys.count(k) > 1:
            raise CampaignError(f"{path}: [[factors]] {k!r} key: given twice")
    if method == "grid" and not factors:
        raise CampaignError(f"{path}: [[factors]]: a grid needs at least one factor")

    for f in factors:
        for v in (f.values if f.values is not None else f.range):
            data_v = copy.deepcopy(base.data)
            _apply(data_v, f, v)
            try:
                scenario_from_raw(RawScenario(base.path, data_v, base.origin))
            except (ScenarioError, FileNotFoundError) as exc:
                raise CampaignError(f"{path}: [[factors]] {f.key!r} value {v!r}: "
                                    f"{exc}") from None

    return Campaign(path=path.resolve(), name=name, scenario_path=scenario_path.resolve(),
                    base=base, sensors=tuple(sensors), method=method, samples=samples,
                    seed=seed, factors=factors, observer=dict(observer), replay=replay,
                    cases=_design(method, factors, samples, seed))


# -- one case ------------------------------------------------------------------------------
def _row(campaign: Campaign, k: int, sensor: str, **values: Any) -> dict[str, Any]:
    row = {c: None for c in ROW_COLUMNS}
    row.update(case=k, sensor=sensor)
    row.update(values)
    row.update(campaign.case_values(k))
    return row


def _outcome_row(campaign, k, sensor, out, rec, wall_s) -> dict[str, Any]:
    cols = out["collisions"]
    delays = [c["detection_delay"] for c in cols if c["detected"]]
    forces = [c["force_at_detection_n"] for c in cols
              if c.get("force_at_detection_n") is not None]
    return _row(campaign, k, sensor, status="ok", n_collisions=len(cols),
                detected=all(c["detected"] for c in cols) if cols else None,
                detection_delay=max(delays) if delays else None,
                force_at_detection=max(forces) if forces else None,
                false_alarms=len(out["false_alarms"]), simulated_s=rec.duration_s,
                wall_s=wall_s)


def _error(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".strip()
    return " ".join(text.split())[:2000]


def run_case(campaign: Campaign, k: int) -> dict[str, Any]:
    """Record case ``k`` once and score every detector on it (a pure function of its arguments).

    Returns
    -------
    dict
        ``case``, ``rows`` (one per detector, :data:`ROW_COLUMNS` and the
        factor columns) and ``result`` (what ``cases/<case>/result.json``
        holds). An exception becomes rows with ``status = "error"``.
    """
    from drake_plant.evaluation.runs import record

    t0 = wall.perf_counter()
    values = campaign.case_values(k)
    result: dict[str, Any] = {"campaign": campaign.name, "case": k, "factors": values,
                              "seed": campaign.seed, "sensors": {}}
    try:
        sc = campaign.case_scenario(k)
        rec = record(sc)
    except Exception as exc:                 # noqa: BLE001 (an error row, not a lost campaign)
        msg = _error(exc)
        result.update(status="error", error=msg)
        rows = [_row(campaign, k, s, status="error", error=msg,
                     wall_s=wall.perf_counter() - t0) for s in campaign.sensors]
        return {"case": k, "rows": rows, "result": result}
    result.update(status="ok", error=None, scenario=sc.name, dt=rec.dt,
                  duration=rec.duration_s, events=rec.events, record_wall_s=rec.wall_s)
    outs = {}
    for s in campaign.sensors:
        try:
            outs[s] = DETECTORS[s].score(sc, rec, campaign)
        except Exception as exc:             # noqa: BLE001
            outs[s] = exc
    wall_s = wall.perf_counter() - t0
    rows = []
    for s, out in outs.items():
        if isinstance(out, BaseException):
            rows.append(_row(campaign, k, s, status="error", error=_error(out),
                             simulated_s=rec.duration_s, wall_s=wall_s))
            result["sensors"][s] = {"status": "error", "error": _error(out)}
        else:
            rows.append(_outcome_row(campaign, k, s, out, rec, wall_s))
            result["sensors"][s] = {"status": "ok", **out}
    result["wall_s"] = wall_s
    return {"case": k, "rows": rows, "result": result}


# -- the results on disk -------------------------------------------------------------------
def _arrow_schema(campaign: Campaign):
    import pyarrow as pa

    fields = [("case", pa.int64()), ("sensor", pa.string()), ("status", pa.string()),
              ("error", pa.string()), ("n_collisions", pa.int64()), ("detected", pa.bool_()),
              ("detection_delay", pa.float64()), ("force_at_detection", pa.float64()),
              ("false_alarms", pa.int64()), ("simulated_s", pa.float64()),
              ("wall_s", pa.float64())]
    for i, f in enumerate(campaign.factors):
        vals = [c[i] for c in campaign.cases]
        if all(isinstance(v, bool) for v in vals):
            t = pa.bool_()
        elif all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            t = pa.int64()
        elif all(_number(v) for v in vals):
            t = pa.float64()
        else:
            t = pa.string()
        fields.append((f.key, t))
    return pa.schema(fields)


class ResultStore:
    """``DIR/cases.parquet``, its part files and ``DIR/cases/<case>/``: what has finished.

    Each finished case is written at once as ``DIR/parts/<case>.parquet`` (a
    new file, renamed into place) and its ``result.json``; :meth:`consolidate`
    folds the parts into ``cases.parquet`` (rewritten, renamed into place),
    keeping one row per (case, sensor): the last written. An interrupt loses
    at most the case being written.
    """

    def __init__(self, out: Path, campaign: Campaign, resume: bool = False,
                 single: bool = False):
        self.out = Path(out)
        self.campaign = campaign
        self.schema = _arrow_schema(campaign)
        self.parts = self.out / "parts"
        meta_file = self.out / "campaign.json"
        meta = {"name": campaign.name, "file": str(campaign.path),
                "scenario": str(campaign.scenario_path), "fingerprint": campaign.fingerprint(),
                "n_cases": campaign.n_cases, "sensors": list(campaign.sensors),
                "method": campaign.method, "seed": campaign.seed,
                "factors": [{"key": f.key, "values": f.values, "range": f.range}
                            for f in campaign.factors]}
        old = json.loads(meta_file.read_text()) if meta_file.is_file() else None
        has_rows = (self.out / "cases.parquet").is_file() or any(self.parts.glob("*.parquet"))
        if old is not None and old.get("fingerprint") != meta["fingerprint"] and has_rows:
            raise ValueError(f"{self.out}: holds the results of another campaign "
                             f"({old.get('file')}, fingerprint {old.get('fingerprint')}); "
                             f"use another --out")
        if has_rows and not resume and not single:
            raise ValueError(f"{self.out}: already holds results of this campaign; "
                             f"--resume runs the missing cases, or use another --out")
        self.parts.mkdir(parents=True, exist_ok=True)
        (self.out / "cases").mkdir(exist_ok=True)
        _write_text(meta_file, json.dumps(meta, indent=1, default=list) + "\n")

    def read_rows(self) -> list[dict[str, Any]]:
        """Every row on disk (cases.parquet and the parts), one per (case, sensor)."""
        import pyarrow.parquet as pq

        rows: dict[tuple[int, str], dict] = {}
        files = []
        if (self.out / "cases.parquet").is_file():
            files.append(self.out / "cases.parquet")
        files += sorted(self.parts.glob("*.parquet"), key=lambda p: p.stat().st_mtime_ns)
        for f in files:
            try:
                table = pq.read_table(f)
            except Exception:                # a part cut short by a hard kill: run again
                continue
            for r in table.to_pylist():
                rows[(r["case"], r["sensor"])] = r
        order = {s: i for i, s in enumerate(self.campaign.sensors)}
        return [rows[k] for k in sorted(rows, key=lambda k: (k[0], order.get(k[1], 99), k[1]))]

    def done_cases(self) -> set[int]:
        """Cases with a row for every detector of the campaign."""
        have: dict[int, set] = {}
        for r in self.read_rows():
            have.setdefault(r["case"], set()).add(r["sensor"])
        need = set(self.campaign.sensors)
        return {k for k, s in have.items() if need <= s}

    def add(self, case: dict[str, Any]) -> None:
        """Write one finished case: its part file and its result.json."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        k = case["case"]
        table = pa.Table.from_pylist(case["rows"], schema=self.schema)
        tmp = self.parts / f".{k}.parquet.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.parts / f"{k}.parquet")
        folder = self.out / "cases" / str(k)
        folder.mkdir(parents=True, exist_ok=True)
        result = dict(case["result"])
        result["rerun"] = rerun_command(self.campaign, k, self.out)
        _write_text(folder / "result.json", json.dumps(result, indent=1, default=_json) + "\n")

    def write_scenario(self, k: int) -> Path:
        """``cases/<k>/scenario.toml``: case k as a scenario file ``vcs simulate`` runs."""
        import tomli_w

        raw = self.campaign.case_raw(k)
        data = copy.deepcopy(raw.data)
        arm = data.setdefault("arm", {})
        arm["file"] = str(resolve_arm_file(arm.get("file", "ns12_like.urdf"), raw.path))
        data.setdefault("scenario", {})["name"] = f"{self.campaign.name}-case{k}"
        folder = self.out / "cases" / str(k)
        folder.mkdir(parents=True, exist_ok=True)
        head = (f"# Case {k} of campaign {self.campaign.name} ({self.campaign.path}),\n"
                f"# {self.campaign.scenario_path} with "
                f"{json.dumps(self.campaign.case_values(k), default=str)}\n")
        path = folder / "scenario.toml"
        _write_text(path, head + tomli_w.dumps(data))
        return path

    def consolidate(self) -> int:
        """Fold the part files into ``cases.parquet``; returns its number of rows."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        parts = list(self.parts.glob("*.parquet"))
        if not parts and (self.out / "cases.parquet").is_file():
            return pq.read_metadata(self.out / "cases.parquet").num_rows
        rows = self.read_rows()
        table = pa.Table.from_pylist(rows, schema=self.schema)
        tmp = self.out / ".cases.parquet.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.out / "cases.parquet")
        for p in parts:
            p.unlink(missing_ok=True)
        return len(rows)


def _json(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, (set, tuple)):
        return list(x)
    return str(x)


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# -- the whole campaign ----------------------------------------------------------------------
class Progress:
    """Cases done, running, failed, elapsed and estimated time left, on stderr."""

    def __init__(self, total: int, already: int, engine: Engine, quiet: bool = False,
                 every_s: float = 2.0):
        self.total = total
        self.already = already
        self.done = 0
        self.failed = 0
        self.engine = engine
        self.quiet = quiet
        self.every_s = every_s
        self.t0 = wall.perf_counter()
        self.last = -1e9

    def line(self) -> str:
        el = wall.perf_counter() - self.t0
        left = self.total - self.already - self.done
        eta = f"{el / self.done * left / 60:.1f} min" if self.done else "?"
        return (f"[{el:7.1f} s] {self.already + self.done}/{self.total} cases done, "
                f"{self.engine.running()} running, {self.failed} failed, "
                f"elapsed {el / 60:.1f} min, ETA {eta}")

    def update(self, failed: bool, force: bool = False) -> None:
        self.done += 1
        self.failed += int(failed)
        now = wall.perf_counter()
        if not self.quiet and (force or now - self.last >= self.every_s
                               or self.done + self.already == self.total):
            self.last = now
            log(self.line())


def _case_task(campaign: Campaign, k: int) -> dict[str, Any]:
    return run_case(campaign, k)


def run_campaign(campaign: Campaign | str | Path, out: str | Path, workers: int | None = None,
                 scheduler: str | None = None, resume: bool = False, serial: bool = False,
                 cases: Iterable[int] | None = None, quiet: bool = False,
                 on_case: Callable[[dict, Engine], None] | None = None,
                 report: bool = True) -> dict[str, Any]:
    """Run a campaign (or the missing cases of one) and write its results and report.

    Parameters
    ----------
    campaign : Campaign or path
    out : path
        ``DIR``: ``cases.parquet``, ``cases/<case>/``, ``report.md``.
    workers, scheduler, serial
        Where the cases run (:class:`~drake_plant.evaluation.engine.Engine`).
    resume : bool
        Run only the cases ``DIR`` has no rows for.
    cases : iterable of int, optional
        Run only these cases (``--case K``).
    on_case : callable, optional
        ``on_case(case_result, engine)`` after each case is written (tests).
    report : bool
        Write ``report.md`` at the end.

    Returns
    -------
    dict
        ``ran`` (cases run now), ``skipped`` (already done), ``failed``,
        ``rows`` (all rows on disk), ``wall_s``.
    """
    if not isinstance(campaign, Campaign):
        campaign = load_campaign(campaign)
    out = Path(out)
    todo = list(range(campaign.n_cases)) if cases is None else list(cases)
    for k in todo:
        if not 0 <= k < campaign.n_cases:
            raise ValueError(f"--case: {k} is not a case of {campaign.path} "
                             f"(0 to {campaign.n_cases - 1})")
    store = ResultStore(out, campaign, resume=resume, single=cases is not None)
    done = store.done_cases() if resume else set()
    todo = [k for k in todo if k not in done]
    t0 = wall.perf_counter()
    failed = 0
    with Engine(workers=workers, scheduler=scheduler, serial=serial or not todo) as engine:
        if not quiet:
            log(f"vcs campaign {campaign.name}: {campaign.n_cases} cases x "
                f"{len(campaign.sensors)} sensors ({', '.join(campaign.sensors)}), "
                f"{len(done)} already done, {len(todo)} to run {engine.describe()}")
            if engine.dashboard_link:
                log(f"  Dask dashboard: {engine.dashboard_link}")
        progress = Progress(len(todo) + len(done), len(done), engine, quiet)
        for k in todo:
            engine.submit(f"case-{k}", _case_task, campaign, k, priority=-k)
        last_flush = wall.perf_counter()
        try:
            for key, res in engine.completed():
                k = int(key.split("-")[1])
                if isinstance(res, BaseException):   # the worker died too often, or cancel
                    msg = _error(res)
                    res = {"case": k, "result": {"campaign": campaign.name, "case": k,
                                                 "status": "error", "error": msg,
                                                 "factors": campaign.case_values(k)},
                           "rows": [_row(campaign, k, s, status="error", error=msg)
                                    for s in campaign.sensors]}
                bad = any(r["status"] != "ok" for r in res["rows"])
                failed += int(bad)
                store.add(res)
                store.write_scenario(k)
                if on_case is not None:
                    on_case(res, engine)
                progress.update(bad)
                if wall.perf_counter() - last_flush > 10.0:
                    store.consolidate()
                    last_flush = wall.perf_counter()
        finally:
            store.consolidate()
    rows = store.read_rows()
    summary = {"ran": len(todo), "skipped": len(done), "failed": failed, "rows": rows,
               "wall_s": wall.perf_counter() - t0, "out": out}
    if report and cases is None:
        from drake_plant.evaluation import campaign_report

        summary["report"] = campaign_report.write_report(campaign, rows, out,
                                                         wall_s=summary["wall_s"])
    return summary


def cli_campaign(args) -> int:
    """Entry of ``vcs campaign CAMPAIGN.toml [--out DIR] [--scheduler ADDRESS] [--workers N]
    [--resume] [--case K]``."""
    campaign = load_campaign(args.campaign)
    out = Path(args.out) if args.out else Path("out") / campaign.name
    case = getattr(args, "case", None)
    if case is not None:
        res = run_campaign(campaign, out, serial=True, cases=[case], quiet=True)
        for r in res["rows"]:
            if r["case"] == case:
                print(_row_line(r))
        print(f"  {out / 'cases' / str(case) / 'result.json'}; as a scenario: "
              f"vcs simulate {out / 'cases' / str(case) / 'scenario.toml'}")
        return 0
    try:
        res = run_campaign(campaign, out, workers=args.workers, scheduler=args.scheduler,
                           resume=args.resume)
    except KeyboardInterrupt:
        print(f"vcs campaign: interrupted; the finished cases are kept in {out / 'cases.parquet'}"
              f" (vcs campaign {args.campaign} --out {out} --resume runs the rest)",
              file=sys.stderr)
        return 130
    from drake_plant.evaluation import campaign_report

    for line in campaign_report.summary_lines(res["report"]):
        print(line)
    print(f"  ran {res['ran']} cases ({res['skipped']} already done, {res['failed']} failed) "
          f"in {res['wall_s'] / 60:.1f} min; report: {out / 'report.md'}")
    return 0


def _row_line(r: dict) -> str:
    if r["status"] != "ok":
        return f"case {r['case']} {r['sensor']}: error: {r['error']}"
    d = r["detection_delay"]
    return (f"case {r['case']} {r['sensor']}: {r['n_collisions']} collisions, "
            f"detected {r['detected']}, delay {'-' if d is None else f'{d * 1e3:.0f} ms'}, "
            f"{r['false_alarms']} false alarms")
