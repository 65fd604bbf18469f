"""Scenario files: the TOML a user copies and edits, read and validated strictly.

A scenario names the arm, its drives, the errors of the controller's internal
model, the controller, the cyclic program, the obstacles, the sensor
parameters, the reaction to a detected collision and how long to run. Every
key is checked: an unknown key, a wrong type or a value out of its physical
range raises ``ValueError`` naming the file, the section and the key; a
missing arm file raises ``FileNotFoundError`` naming it.

Sections (all optional except ``[program]``), one dataclass each; a key's
default is the default of its field, written nowhere else::

    [scenario]     name, description                          (ScenarioInfo)
    [arm]          file, base_xyz_m, tcp_link, tcp_offset_m,  (Arm)
                   payload_link, cartesian_task
    [drives]       per-joint drive data (override or complete (Drives)
                   the arm file) and shared drive properties
    [model_error]  errors of the internal dynamic model of eq. (2)  (ModelError)
    [controller]   PID design targets or explicit gains       (Controller)
    [program]      home_deg and [[program.moves]]             (Program, Move)
    [[obstacles]]  shape, size, pose, material, mass or fixed (Obstacle, Support)
    [sensor]       fields of vcs_fmu.SensorParams (n_joints and dt are filled in)
    [reaction]     mode = "none" | "stop" | "retract",        (Reaction)
                   timings, holding brakes after the stop
    [run]          cycles or duration_s, adapt request,       (Run)
                   ground-truth settings

``extends = "other.toml"`` (a path relative to the file) makes a scenario the
other one with this file's keys on top (:func:`merge`): tables merge key by
key, ``[[obstacles]]`` entries merge by their ``name`` (new names are
appended, ``obstacles = []`` removes them all), setting ``[run] cycles``
drops an inherited ``duration_s`` and the other way round (likewise
``adapt_request_s`` and ``adapt_request_cycle``), every other value, arrays
included (``[[program.moves]]``), is replaced whole.

Loading is two steps, so a caller can change the merged TOML before it is
typed: :func:`load_raw` (the merged dict and where each key came
from) and :func:`scenario_from_raw` (typed and validated);
:func:`load_scenario` does both.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import tomllib
from dataclasses import MISSING, dataclass, field
from pathlib import Path
from typing import Any

from drake_plant.packages import ArmFileError, package_folders, resolve_uri

__all__ = [
    "ALTERNATIVES", "MERGED_BY_NAME", "MODELS_DIR", "SECTIONS", "Arm", "Controller", "Drives",
    "ModelError", "Move", "Obstacle", "Program", "RawScenario", "Reaction", "Run", "Scenario",
    "ScenarioError", "ScenarioInfo", "Support", "load_raw", "load_scenario", "merge",
    "per_joint", "resolve_arm_file", "scenario_from_raw",
]

#: The arm model files shipped with the plant (looked up last by ``[arm] file``).
MODELS_DIR = Path(__file__).resolve().parent / "plant" / "models"

#: Arrays of tables merged entry by entry (matched by ``name``) under ``extends``.
MERGED_BY_NAME = ("obstacles",)
#: Keys that are alternatives, per table: under ``extends`` a file that sets one of a
#: group drops the others set by the file it extends.
ALTERNATIVES: dict[tuple, tuple[tuple[str, ...], ...]] = {
    ("run",): (("cycles", "duration_s"), ("adapt_request_s", "adapt_request_cycle")),
}


class ScenarioError(ValueError):
    """A scenario file is invalid; the message names the file and the key."""


def _key(kind: str, default: Any = MISSING) -> Any:
    """A scenario key: its kind and its default (none: the key is required).

    Kinds: "float", "int", "bool", "str", "vec" (a number or a list of
    numbers), "vec3" (exactly three numbers), "list", "table".
    """
    meta = {"kind": kind}
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=meta)
    return field(default=default, metadata=meta)


class _Section:
    """A section's keys as attributes; ``update`` sets several (like ``dict.update``)."""

    def update(self, values: dict[str, Any] | None = None, /, **more: Any) -> None:
        """Set keys by name (no validation: for programmatic variations)."""
        names = {f.name for f in dataclasses.fields(self)}
        for key, value in {**(values or {}), **more}.items():
            if key not in names:
                raise AttributeError(f"{type(self).__name__} has no key {key!r}")
            setattr(self, key, value)


@dataclass
class ScenarioInfo(_Section):
    """``[scenario]``: the name (default: the file's stem) and a description."""

    name: str | None = _key("str", None)
    description: str = _key("str", "")


@dataclass
class Arm(_Section):
    """``[arm]``: the model file, where its base is welded, the TCP and the payload link."""

    file: str = _key("str", "ns12_like.urdf")
    base_xyz_m: list[float] = _key("vec3", [0.0, 0.0, 0.0])
    tcp_link: str | None = _key("str", None)
    tcp_offset_m: list[float] = _key("vec3", [0.0, 0.0, 0.0])
    payload_link: str | None = _key("str", None)
    cartesian_task: str | None = _key("str", None)
    packages: dict[str, str] | None = _key("table", None)
    joints: list[str] | None = _key("list", None)
    locked_joints: list[str] | None = _key("list", None)
    locked_positions_deg: float | list[float] | None = _key("vec", None)


@dataclass
class Drives(_Section):
    """``[drives]``: per-joint drive data (None: from the arm file) and shared properties."""

    torque_constant_nm_a: float | list[float] | None = _key("vec", None)
    current_limit_a: float | list[float] | None = _key("vec", None)
    coulomb_nm: float | list[float] | None = _key("vec", None)
    viscous_nm_s: float | list[float] | None = _key("vec", None)
    max_accel_deg_s2: float | list[float] | None = _key("vec", None)
    gear_ratio: float | list[float] | None = _key("vec", None)
    rotor_inertia_kg_m2: float | list[float] | None = _key("vec", None)
    gear_stiffness_nm_rad: float | list[float] | None = _key("vec", None)
    gear_damping_nm_s_rad: float | list[float] | None = _key("vec", None)
    encoder_counts_per_rev: float | list[float] = _key("vec", 1048576.0)
    velocity_filter_hz: float = _key("float", 200.0)
    current_loop_bandwidth_hz: float = _key("float", 300.0)
    noise_rms_a: float | list[float] = _key("vec", 0.02)
    quantization_a: float | list[float] = _key("vec", 0.005)
    friction_smoothing_rad_s: float = _key("float", 0.05)
    warmup_factor_start: float = _key("float", 1.2)
    warmup_tau_s: float = _key("float", 1200.0)
    drift_per_hour: float = _key("float", 0.0)
    seed: int = _key("int", 1)


@dataclass
class ModelError(_Section):
    """``[model_error]``: the internal model's errors as fractions (0.05 = 5 % too high)."""

    mass_frac: float | list[float] = _key("vec", [0.05, -0.04, 0.06, -0.03, 0.08, -0.05, 0.04])
    inertia_frac: float | list[float] = _key("vec",
                                             [0.10, -0.12, 0.15, -0.10, 0.12, -0.15, 0.10])
    coulomb_frac: float | list[float] = _key("vec", -0.10)
    viscous_frac: float | list[float] = _key("vec", 0.15)
    rotor_inertia_frac: float | list[float] = _key("vec", 0.05)
    torque_constant_frac: float | list[float] = _key("vec", 0.02)
    payload_declared_kg: float | None = _key("float", None)


@dataclass
class Controller(_Section):
    """``[controller]``: PID design targets, or explicit gains, and anti-windup."""

    bandwidth_hz: float = _key("float", 8.0)
    damping: float = _key("float", 0.9)
    integral_ratio: float = _key("float", 0.2)
    kp_a_rad: float | list[float] | None = _key("vec", None)
    ki_a_rad_s: float | list[float] | None = _key("vec", None)
    kd_a_s_rad: float | list[float] | None = _key("vec", None)
    anti_windup: bool = _key("bool", True)


@dataclass
class Move(_Section):
    """One move of the cyclic program (see ``[[program.moves]]``).

    ``supervision_scale`` (default 1) is the collision sensor's supervision
    scale while this move and its ``dwell_s`` run, for a contact the program
    means (gripping, pressing, a tool change): 1 normal supervision, above 1
    less sensitive (both tests' thresholds times the scale), 0 muted; while it
    is not 1 the sensor learns nothing. The testbed's drives output it with
    the reference (``supervision_scale`` port), wired into the sensor's input
    of that name.
    """

    kind: str = _key("str")
    name: str | None = _key("str", None)
    to_deg: float | list[float] | None = _key("vec", None)
    to_m: list[float] | None = _key("vec3", None)
    by_m: list[float] | None = _key("vec3", None)
    speed: float = _key("float", 0.5)
    accel: float = _key("float", 0.5)
    speed_m_s: float = _key("float", 0.5)
    accel_m_s2: float = _key("float", 2.0)
    dwell_s: float = _key("float", 0.0)
    time_s: float | None = _key("float", None)
    supervision_scale: float = _key("float", 1.0)


@dataclass
class Program(_Section):
    """``[program]``: the home position (start and end of each cycle) and the moves."""

    home_deg: float | list[float] = _key("vec")
    moves: list[Move] = _key("list")


@dataclass
class Support(_Section):
    """A fixed table under a free obstacle (its top carries the obstacle)."""

    size_m: list[float] = _key("vec3")
    material: str = _key("str", "wood")


@dataclass
class Obstacle(_Section):
    """An obstacle: a fixed or free body of a material, placed at a time."""

    name: str = _key("str")
    position_m: list[float] = _key("vec3")
    material: str = _key("str")
    shape: str = _key("str", "box")
    size_m: list[float] | None = _key("vec3", None)
    radius_m: float | None = _key("float", None)
    length_m: float | None = _key("float", None)
    rpy_deg: list[float] = _key("vec3", [0.0, 0.0, 0.0])
    mass_kg: float | None = _key("float", None)
    fixed: bool | None = _key("bool", None)
    contact: str = _key("str", "hydroelastic")
    support: Support | None = _key("table", None)
    place_cycle: int | None = _key("int", None)
    place_time_s: float = _key("float", 0.0)

    @property
    def is_free(self) -> bool:
        """True for a free body with mass (it can be pushed), False if fixed."""
        return not self.fixed


@dataclass
class Reaction(_Section):
    """``[reaction]``: what the controller does on a detected collision."""

    mode: str = _key("str", "stop")
    stop_time_s: float = _key("float", 0.05)
    retract_time_s: float = _key("float", 0.3)
    brakes: bool = _key("bool", True)
    brake_delay_s: float = _key("float", 0.2)


@dataclass
class Run(_Section):
    """``[run]``: how long (default 5 cycles), the adaptation request, the operator's
    acknowledge (``acknowledge_s``: times at which the sensor's ``acknowledge`` input is
    raised for 0.1 s), ground truth, solver."""

    cycles: float | None = _key("float", None)
    duration_s: float | None = _key("float", None)
    adapt_request_s: float | None = _key("float", None)
    adapt_request_cycle: int | None = _key("int", None)
    acknowledge_s: float | list[float] | None = _key("vec", None)
    contact_threshold_n: float = _key("float", 1.0)
    detection_window_s: float = _key("float", 0.5)
    contact_gap_s: float = _key("float", 1.0)
    min_collision_force_n: float = _key("float", 20.0)
    time_step_s: float = _key("float", 0.001)
    contact_approximation: str = _key("str", "lagged")
    sleep_resting_obstacles: bool = _key("bool", True)


#: The sections that are one table, by name.
SECTIONS: dict[str, type] = {
    "scenario": ScenarioInfo, "arm": Arm, "drives": Drives, "model_error": ModelError,
    "controller": Controller, "program": Program, "reaction": Reaction, "run": Run,
}


@dataclass
class Scenario:
    """A validated scenario: one typed object per section (``sc.run.time_step_s``).

    ``given`` names, per section, the keys the file (or a file it extends) set.
    """

    path: Path
    name: str
    description: str
    arm: Arm
    drives: Drives
    model_error: ModelError
    controller: Controller
    program: Program
    obstacles: list[Obstacle]
    sensor: dict[str, Any]
    reaction: Reaction
    run: Run
    given: dict[str, set] = field(default_factory=dict)

    @property
    def moves(self) -> list[Move]:
        """The program's moves."""
        return self.program.moves

    @property
    def arm_path(self) -> Path:
        """The arm model file, resolved (see :func:`resolve_arm_file`)."""
        return resolve_arm_file(self.arm.file, self.path, self.arm_packages)

    @property
    def arm_packages(self) -> dict[str, Path]:
        """``[arm] packages`` as package name -> folder (:mod:`drake_plant.packages`)."""
        try:
            return package_folders(self.arm.packages, self.path,
                                   f"{self.path}: [arm] packages")
        except ArmFileError as exc:
            raise ScenarioError(str(exc)) from None


def resolve_arm_file(name: str, scenario_path: Path,
                     packages: dict[str, Path] | None = None) -> Path:
    """Find an arm file: a ``package://`` URI (through ``packages``), as given, next to the
    scenario, or in drake_plant/plant/models."""
    if name.startswith("package://"):
        try:
            path = resolve_uri(name, scenario_path.parent, packages or {},
                               f"{scenario_path}: [arm] file")
        except ArmFileError as exc:
            raise ScenarioError(str(exc)) from None
        if not path.is_file():
            raise FileNotFoundError(f"{scenario_path}: [arm] file: {name!r} is {path}, "
                                    f"which does not exist")
        return path.resolve()
    candidates = [Path(name), scenario_path.parent / name, MODELS_DIR / name]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    raise FileNotFoundError(
        f"{scenario_path}: [arm] file: arm model file {name!r} not found "
        f"(looked in {scenario_path.parent} and {MODELS_DIR})")


# -- reading the files: extends and merge -------------------------------------------------
@dataclass
class RawScenario:
    """The merged TOML of a scenario before typing, and where each key came from.

    ``origin`` maps a key's address (``("drives", "seed")``,
    ``("obstacles", "cardboard_box", "mass_kg")``) to the file that set it;
    an error about a key names that file.
    """

    path: Path
    data: dict[str, Any]
    origin: dict[tuple, Path] = field(default_factory=dict)

    def file_of(self, *address: Any) -> Path:
        """The file that set ``address`` or the nearest table above it (else :attr:`path`)."""
        for k in range(len(address), 0, -1):
            if address[:k] in self.origin:
                return self.origin[address[:k]]
        return self.path


def _read_toml(path: Path) -> dict[str, Any]:
    if path.is_dir():
        raise ScenarioError(f"{path}: is a directory, expected a scenario file (TOML)")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: scenario file not found")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None


def _named(entry: Any) -> str | None:
    """The ``name`` of an array-of-tables entry merged by name (None: not one)."""
    name = entry.get("name") if isinstance(entry, dict) else None
    return name if isinstance(name, str) else None


def _origins(data: dict[str, Any], path: Path, address: tuple = ()) -> dict[tuple, Path]:
    """Every key address of one file's TOML, all set by ``path``."""
    out = {}
    for key, value in data.items():
        here = address + (key,)
        out[here] = path
        if isinstance(value, dict):
            out.update(_origins(value, path, here))
        elif not address and key in MERGED_BY_NAME and isinstance(value, list):
            for entry in value:
                if _named(entry) is not None:
                    out.update(_origins(entry, path, here + (_named(entry),)))
    return out


def merge(base: dict[str, Any], over: dict[str, Any], _at: tuple = ()) -> dict[str, Any]:
    """``base`` with ``over`` on top (``extends``): a new dict, neither argument changed.

    - Tables merge key by key, recursively.
    - The arrays of tables in :data:`MERGED_BY_NAME` (``[[obstacles]]``)
      merge entry by entry, matched by ``name``; new names are appended in
      their order; an empty array (``obstacles = []``) removes them all.
    - Keys that are alternatives (:data:`ALTERNATIVES`: ``[run] cycles`` or
      ``duration_s``, ``adapt_request_s`` or ``adapt_request_cycle``): setting
      one drops the others ``base`` set.
    - Every other value, arrays included (``[[program.moves]]``), is replaced.
    """
    out = copy.deepcopy(base)
    for group in ALTERNATIVES.get(_at, ()):
        if any(key in over for key in group):
            for key in group:
                out.pop(key, None)
    for key, value in over.items():
        old = out.get(key)
        if isinstance(old, dict) and isinstance(value, dict):
            out[key] = merge(old, value, _at + (key,))
        elif not _at and key in MERGED_BY_NAME and isinstance(old, list) \
                and isinstance(value, list) and value:
            by_name = {_named(e): i for i, e in enumerate(old) if _named(e) is not None}
            for entry in value:
                i = by_name.get(_named(entry))
                if i is None:
                    out[key].append(copy.deepcopy(entry))
                else:
                    out[key][i] = merge(old[i], entry, (key, _named(entry)))
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_raw(path: str | Path, _chain: tuple[Path, ...] = ()) -> RawScenario:
    """Read a scenario file and the files it ``extends``, merged (not yet typed).

    Raises
    ------
    FileNotFoundError
        The file or a file it extends does not exist.
    ValueError
        (:class:`ScenarioError`) Not valid TOML (naming the file); ``extends``
        not a string, or a cycle of ``extends``.
    """
    path = Path(path)
    data = _read_toml(path)
    origin = _origins(data, path)
    parent = data.pop("extends", None)
    origin.pop(("extends",), None)
    if parent is None:
        return RawScenario(path, data, origin)
    if not isinstance(parent, str):
        raise ScenarioError(f"{path}: extends: must be a file name (a string), got {parent!r}")
    target = Path(os.path.normpath(path.parent / parent))
    chain = _chain + (path.resolve(),)
    if target.resolve() in chain:
        names = " -> ".join(str(p) for p in chain + (target.resolve(),))
        raise ScenarioError(f"{path}: extends: a cycle of extends ({names})")
    if target.is_dir():
        raise ScenarioError(f"{path}: extends: {str(target)!r} is a directory, expected a "
                            f"scenario file")
    if not target.is_file():
        raise FileNotFoundError(f"{path}: extends: scenario file {str(target)!r} not found")
    base = load_raw(target, chain)
    return RawScenario(path, merge(base.data, data), {**base.origin, **origin})


# -- typing and validating ------------------------------------------------------------------
def _convert(where: str, key: str, kind: str, value: Any) -> Any:
    def bad(what: str) -> ScenarioError:
        return ScenarioError(f"{where} {key}: {what}, got {_shown(value)}")

    def num(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad("must be a number")
        if not math.isfinite(v):
            raise bad("must be finite")
        return float(v)

    if kind == "float":
        return num(value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("must be an integer")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise bad("must be true or false")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise bad("must be a string")
        return value
    if kind == "vec":
        if isinstance(value, list):
            if not value:
                raise bad("must not be empty")
            return [num(v) for v in value]
        return num(value)
    if kind == "vec3":
        if not isinstance(value, list) or len(value) != 3:
            raise bad("must be a list of three numbers")
        return [num(v) for v in value]
    if kind == "list":
        if not isinstance(value, list):
            raise bad("must be a list")
        return value
    if kind == "table":
        if not isinstance(value, dict):
            raise bad("must be a table")
        return value
    raise AssertionError(kind)


def _shown(value: Any) -> str:
    """``repr`` for a message, numpy scalars and arrays as plain numbers."""
    if hasattr(value, "item") and getattr(value, "ndim", None) == 0:
        value = value.item()
    elif hasattr(value, "tolist"):
        value = value.tolist()
    return repr(value)


def _where(raw: RawScenario, address: tuple, label: str):
    """The error prefix of a table's keys: ``where(key)`` is "FILE: LABEL", FILE the one
    that set the key (``where(None)``: the table)."""
    def where(key: str | None) -> str:
        return f"{raw.file_of(*address, *([key] if key is not None else []))}: {label}"
    return where


def _read_table(where, data: Any, cls: type) -> dict[str, Any]:
    """The keys of ``cls`` from a TOML table, converted; ``where(key)`` prefixes errors."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if not isinstance(data, dict):
        raise ScenarioError(f"{where(None)}: must be a table, got {data!r}")
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ScenarioError(f"{where(unknown[0])} {unknown[0]}: unknown key "
                            f"(known: {', '.join(sorted(fields))})")
    out: dict[str, Any] = {}
    for key, f in fields.items():
        if key in data:
            out[key] = _convert(where(key), key, f.metadata["kind"], data[key])
        elif f.default is MISSING and f.default_factory is MISSING:
            raise ScenarioError(f"{where(None)} {key}: required key missing")
    return out


def _positive(where, obj: Any, keys: tuple[str, ...], upper: float | None = None,
              allow_zero: bool = False) -> None:
    for key in keys:
        v = getattr(obj, key)
        if v is None:
            continue
        values = v if isinstance(v, list) else [v]
        for x in values:
            if x < 0 or (x == 0 and not allow_zero):
                raise ScenarioError(f"{where(key)} {key}: must be {'>= 0' if allow_zero else '> 0'}"
                                    f", got {v!r}")
            if upper is not None and x > upper:
                raise ScenarioError(f"{where(key)} {key}: {x!r} is implausibly large (limit "
                                    f"{upper:g}; check the unit in the key name)")


def _one_of(where, obj: Any, key: str, allowed: tuple[str, ...], say: str) -> None:
    value = getattr(obj, key)
    if value not in allowed:
        raise ScenarioError(f"{where(key)} {key}: must be {say}, got {value!r}")


def scenario_from_raw(raw: RawScenario) -> Scenario:
    """Type and validate a merged scenario (from :func:`load_raw`, possibly changed).

    Raises
    ------
    FileNotFoundError
        The arm file does not exist.
    ValueError
        (:class:`ScenarioError`) An unknown section or key, a wrong type, a
        value out of range; the message names the file that set the key, the
        section and the key.
    """
    data, path = raw.data, raw.path

    known = set(SECTIONS) | {"obstacles", "sensor"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ScenarioError(f"{raw.file_of(unknown[0])}: [{unknown[0]}]: unknown section "
                            f"(known: {', '.join(sorted(known))})")
    if "program" not in data:
        raise ScenarioError(f"{path}: [program]: required section missing")
    where = {name: _where(raw, (name,), f"[{name}]") for name in SECTIONS}
    sec = {name: _read_table(where[name], data.get(name, {}), cls)
           for name, cls in SECTIONS.items() if name != "program"}
    sec = {name: SECTIONS[name](**values) for name, values in sec.items()}

    d, w = sec["drives"], where["drives"]
    _positive(w, d, ("torque_constant_nm_a",), upper=2000.0)
    _positive(w, d, ("current_limit_a",), upper=500.0)
    _positive(w, d, ("coulomb_nm", "viscous_nm_s"), upper=5000.0, allow_zero=True)
    _positive(w, d, ("max_accel_deg_s2",), upper=1e5)
    _positive(w, d, ("gear_ratio",), upper=1e4)
    _positive(w, d, ("rotor_inertia_kg_m2",), upper=1.0, allow_zero=True)
    _positive(w, d, ("gear_stiffness_nm_rad",), upper=1e9, allow_zero=True)
    _positive(w, d, ("gear_damping_nm_s_rad",), upper=1e6, allow_zero=True)
    _positive(w, d, ("encoder_counts_per_rev",), upper=2.0 ** 32, allow_zero=True)
    _positive(w, d, ("velocity_filter_hz",), upper=1e5)
    _positive(w, d, ("current_loop_bandwidth_hz",), upper=5000.0)
    _positive(w, d, ("noise_rms_a", "quantization_a"), upper=1.0, allow_zero=True)
    _positive(w, d, ("friction_smoothing_rad_s",), upper=1.0)
    _positive(w, d, ("warmup_factor_start",), upper=5.0)
    _positive(w, d, ("warmup_tau_s",))

    me, w = sec["model_error"], where["model_error"]
    for key in ("mass_frac", "inertia_frac", "coulomb_frac", "viscous_frac",
                "rotor_inertia_frac", "torque_constant_frac"):
        value = getattr(me, key)
        vals = value if isinstance(value, list) else [value]
        if any(v <= -1.0 or v > 2.0 for v in vals):
            raise ScenarioError(f"{w(key)} {key}: fractions must be in (-1, 2] "
                                f"(0.05 means 5 %), got {value!r}")
    _positive(w, me, ("payload_declared_kg",), upper=1000.0, allow_zero=True)

    c, w = sec["controller"], where["controller"]
    _positive(w, c, ("bandwidth_hz",), upper=100.0)
    _positive(w, c, ("damping",), upper=5.0)
    _positive(w, c, ("integral_ratio",), upper=2.0, allow_zero=True)
    _positive(w, c, ("kp_a_rad", "ki_a_rad_s", "kd_a_s_rad"), allow_zero=True)

    r, w = sec["reaction"], where["reaction"]
    _one_of(w, r, "mode", ("none", "stop", "retract"), "'none', 'stop' or 'retract'")
    _positive(w, r, ("stop_time_s", "retract_time_s", "brake_delay_s"), upper=10.0)

    run, w = sec["run"], where["run"]
    if run.cycles is None and run.duration_s is None:
        run.cycles = 5.0
    _positive(w, run, ("cycles",), upper=1e5)
    _positive(w, run, ("duration_s",), upper=1e6)
    _positive(w, run, ("adapt_request_s", "acknowledge_s"), allow_zero=True)
    _positive(w, run, ("contact_threshold_n", "detection_window_s", "contact_gap_s"))
    _positive(w, run, ("min_collision_force_n",), allow_zero=True)
    if run.time_step_s != 0.001:
        _positive(w, run, ("time_step_s",), upper=0.01)
    _one_of(w, run, "contact_approximation", ("lagged", "sap", "tamsi", "similar"),
            "lagged, sap, similar or tamsi")
    if run.adapt_request_cycle is not None and run.adapt_request_cycle < 1:
        raise ScenarioError(f"{w('adapt_request_cycle')} adapt_request_cycle: cycles count "
                            f"from 1, got {run.adapt_request_cycle!r}")

    prog = _read_table(where["program"], data["program"], Program)
    moves = []
    if not prog["moves"]:
        raise ScenarioError(f"{where['program']('moves')} moves: needs at least one move")
    for i, m in enumerate(prog["moves"]):
        w = _where(raw, ("program", "moves"), f"[[program.moves]] #{i + 1}")
        mv = Move(**_read_table(w, m, Move))
        _one_of(w, mv, "kind", ("joint", "linear", "dwell"), "'joint', 'linear' or 'dwell'")
        if mv.kind == "joint" and mv.to_deg is None:
            raise ScenarioError(f"{w('to_deg')} to_deg: a joint move needs its target in deg")
        if mv.kind == "linear" and (mv.to_m is None) == (mv.by_m is None):
            raise ScenarioError(f"{w('to_m')} to_m: a linear move needs exactly one of to_m, "
                                f"by_m")
        if mv.kind == "dwell" and mv.time_s is None:
            raise ScenarioError(f"{w('time_s')} time_s: a dwell needs its time in s")
        if not 0 < mv.speed <= 1 or not 0 < mv.accel <= 1:
            raise ScenarioError(f"{w('speed')} speed: joint-move speed and accel are fractions "
                                f"of the joint limits in (0, 1], got {mv.speed!r}, "
                                f"{mv.accel!r}")
        _positive(w, mv, ("speed_m_s",), upper=3.0)
        _positive(w, mv, ("accel_m_s2",), upper=30.0)
        _positive(w, mv, ("dwell_s", "time_s"), upper=3600.0, allow_zero=True)
        _positive(w, mv, ("supervision_scale",), upper=100.0, allow_zero=True)
        moves.append(mv)
    program = Program(home_deg=prog["home_deg"], moves=moves)

    obstacles = _read_obstacles(raw)

    sensor = data.get("sensor", {})
    if not isinstance(sensor, dict):
        raise ScenarioError(f"{raw.file_of('sensor')}: [sensor]: must be a table")
    for key in ("n_joints", "dt"):
        if key in sensor:
            raise ScenarioError(f"{raw.file_of('sensor', key)}: [sensor] {key}: set by the "
                                f"testbed (arm joints, [run] time_step_s); remove it")

    meta = sec["scenario"]
    arm = sec["arm"]
    if arm.packages is not None:
        # folders relative to the file that named them, made absolute once
        where = raw.file_of("arm", "packages")
        try:
            folders = package_folders(arm.packages, where, f"{where}: [arm] packages")
        except ArmFileError as exc:
            raise ScenarioError(str(exc)) from None
        arm.packages = {name: str(folder) for name, folder in folders.items()}
    resolve_arm_file(arm.file, path, package_folders(arm.packages))
    return Scenario(
        path=path, name=meta.name or path.stem, description=meta.description,
        arm=sec["arm"], drives=sec["drives"], model_error=sec["model_error"],
        controller=sec["controller"], program=program, obstacles=obstacles,
        sensor=dict(sensor), reaction=sec["reaction"], run=sec["run"],
        given={k: set(v) for k, v in data.items() if isinstance(v, dict)})


def _read_obstacles(raw: RawScenario) -> list[Obstacle]:
    raw_obs = raw.data.get("obstacles", [])
    if not isinstance(raw_obs, list):
        raise ScenarioError(f"{raw.file_of('obstacles')}: obstacles: must be an array of "
                            f"tables [[obstacles]]")
    obstacles = []
    names = set()
    for i, o in enumerate(raw_obs):
        here = ("obstacles", _named(o))
        t = _read_table(_where(raw, here, f"[[obstacles]] #{i + 1}"), o, Obstacle)
        w = _where(raw, here, f"[[obstacles]] {t['name']!r}")
        if t["name"] in names:
            raise ScenarioError(f"{w('name')} name: used twice")
        names.add(t["name"])
        if t.get("support") is not None:
            ws = _where(raw, here + ("support",), f"[[obstacles]] {t['name']!r} support")
            t["support"] = Support(**_read_table(ws, t["support"], Support))
        ob = Obstacle(**t)
        _one_of(w, ob, "shape", ("box", "cylinder", "sphere"), "box, cylinder or sphere")
        if ob.shape == "box" and ob.size_m is None:
            raise ScenarioError(f"{w('size_m')} size_m: a box needs size_m = [x, y, z] in m")
        if ob.shape in ("cylinder", "sphere") and ob.radius_m is None:
            raise ScenarioError(f"{w('radius_m')} radius_m: a {ob.shape} needs radius_m")
        if ob.shape == "cylinder" and ob.length_m is None:
            raise ScenarioError(f"{w('length_m')} length_m: a cylinder needs length_m")
        _positive(w, ob, ("size_m",), upper=10.0)
        _positive(w, ob, ("radius_m", "length_m"), upper=10.0)
        _positive(w, ob, ("mass_kg",), upper=10000.0)
        if ob.fixed and ob.mass_kg is not None:
            raise ScenarioError(f"{w('mass_kg')} mass_kg: a fixed obstacle (fixed = true) has "
                                f"no mass; remove mass_kg, or set fixed = false for a free body")
        if ob.fixed is None:
            ob.fixed = ob.mass_kg is None
        if not ob.fixed and ob.mass_kg is None:
            raise ScenarioError(f"{w('mass_kg')} mass_kg: a free obstacle (fixed = false) needs "
                                f"its mass")
        _one_of(w, ob, "contact", ("hydroelastic", "point"), "'hydroelastic' or 'point'")
        if ob.place_cycle is not None and ob.place_cycle < 1:
            raise ScenarioError(f"{w('place_cycle')} place_cycle: cycles count from 1, "
                                f"got {ob.place_cycle}")
        _positive(w, ob, ("place_time_s",), allow_zero=True)
        _check_placed_before_the_end(raw, w, ob)
        obstacles.append(ob)
    return obstacles


def _check_placed_before_the_end(raw: RawScenario, where, ob: Obstacle) -> None:
    """Refuse an obstacle placed when the run is over (it would never appear).

    Decided here when ``[run]`` counts cycles (place_cycle) or gives a duration
    (place_time_s without place_cycle); the other combinations need the cycle period,
    and :func:`drake_plant.testbed.check_placements` checks them.
    """
    run = raw.data.get("run", {})
    cycles, duration = run.get("cycles"), run.get("duration_s")
    if cycles is None and duration is None:
        cycles = 5.0
    if ob.place_cycle is not None and isinstance(cycles, (int, float)) \
            and ob.place_cycle - 1 >= cycles:
        raise ScenarioError(f"{where('place_cycle')} place_cycle: {ob.place_cycle} comes after "
                            f"the end of the run ([run] cycles = {cycles:g}); the obstacle "
                            f"would never be placed")
    if ob.place_cycle is None and isinstance(duration, (int, float)) \
            and ob.place_time_s >= duration:
        raise ScenarioError(f"{where('place_time_s')} place_time_s: {ob.place_time_s:g} s is "
                            f"not before the end of the run ([run] duration_s = "
                            f"{duration:g}); the obstacle would never be placed")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (and the files it ``extends``).

    Parameters
    ----------
    path : str or Path
        The TOML file.

    Returns
    -------
    Scenario

    Raises
    ------
    FileNotFoundError
        The scenario file, a file it extends or the arm file it names does
        not exist.
    ValueError
        (:class:`ScenarioError`) An unknown key, a wrong type, a value out of
        range, a cycle of ``extends``; the message names the file and the key.
    """
    return scenario_from_raw(load_raw(path))


def per_joint(where: str, value: Any, n: int) -> list[float]:
    """Expand a scalar or check a list of per-joint values, naming ``where``."""
    if isinstance(value, list):
        if len(value) != n:
            raise ScenarioError(f"{where}: needs {n} values (one per joint), got {len(value)}")
        return [float(v) for v in value]
    return [float(value)] * n
