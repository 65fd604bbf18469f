"""The campaign file: its schema, factor keys and the case table.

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

How the cases run, and where their results go: :mod:`drake_plant.evaluation.campaign`.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drake_plant.evaluation.detectors import DETECTORS
from drake_plant.scenario import (
    SECTIONS,
    Move,
    Obstacle,
    RawScenario,
    Scenario,
    ScenarioError,
    Support,
    load_raw,
    scenario_from_raw,
)
from drake_plant.sensors import REPLAY_KINDS

__all__ = ["Campaign", "CampaignError", "Factor", "load_campaign"]

_CAMPAIGN_KEYS = {"name", "scenario", "sensors", "method", "samples", "seed", "replay",
                  "case_timeout_s"}
_FACTOR_KEYS = {"key", "values", "range"}
_OBSERVER_KEYS = {"gain_1_s", "margin", "threshold_nm"}
_METHODS = ("grid", "random", "sobol")


class CampaignError(ValueError):
    """A campaign file is invalid; the message names the file, the section and the key."""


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
    #: Wall time a case may take (s) before it becomes an error row; None: no limit.
    case_timeout_s: float | None = None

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


def is_finite_number(v: Any) -> bool:
    """True for an int or float (not a bool) that is finite: a numeric factor value."""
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
        if not isinstance(rng, list) or len(rng) != 2 or not all(map(is_finite_number, rng)) \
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
    replay = c.get("replay", "c")
    if replay not in REPLAY_KINDS:
        raise CampaignError(f"{w} replay: must be 'c' (the C core the FMU ships) or 'python' "
                            f"(the reference), got {replay!r}")
    name = c.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise CampaignError(f"{w} name: must be a string, got {name!r}")
    timeout = c.get("case_timeout_s")
    if timeout is not None and not (is_finite_number(timeout) and math.isfinite(timeout)
                                    and timeout > 0):
        raise CampaignError(f"{w} case_timeout_s: must be a positive number of seconds, "
                            f"got {timeout!r}")

    observer = data.get("observer", {})
    if not isinstance(observer, dict):
        raise CampaignError(f"{path}: [observer]: must be a table")
    _refuse_unknown_keys(f"{path}: [observer]", observer, _OBSERVER_KEYS)
    for key in ("gain_1_s", "margin"):
        if key in observer and not (is_finite_number(observer[key]) and observer[key] > 0):
            raise CampaignError(f"{path}: [observer] {key}: must be a positive number, "
                                f"got {observer[key]!r}")
    if "threshold_nm" in observer:
        t = observer["threshold_nm"]
        vals = t if isinstance(t, list) else [t]
        if not vals or not all(is_finite_number(v) and v > 0 for v in vals):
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
                    cases=_design(method, factors, samples, seed),
                    case_timeout_s=None if timeout is None else float(timeout))
