"""Scenario files: the TOML a user copies and edits, read and validated strictly.

A scenario names the arm, its drives, the errors of the controller's internal
model, the controller, the cyclic program, the obstacles, the sensor
parameters, the reaction to a detected collision and how long to run. Every
key is checked: an unknown key, a wrong type or a value out of its physical
range raises ``ValueError`` naming the file, the section and the key; a
missing arm file raises ``FileNotFoundError`` naming it.

Sections (all optional except ``[program]``)::

    [scenario]     name, description
    [arm]          file, base_xyz_m, tcp_link, tcp_offset_m, payload_link,
                   cartesian_task
    [drives]       per-joint drive data (override or complete the arm file) and
                   shared drive properties: current loop, sensor noise, warm-up
    [model_error]  errors of the internal dynamic model of eq. (2)
    [controller]   PID design targets or explicit gains
    [program]      home_deg and [[program.moves]]
    [[obstacles]]  shape, size, pose, material, mass or fixed, support, placement
    [sensor]       fields of vcs_fmu.SensorParams (n_joints and dt are filled in)
    [reaction]     mode = "none" | "stop" | "retract"
    [run]          cycles or duration_s, adapt request, ground-truth settings
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: The arm model files shipped with the plant (looked up last by ``[arm] file``).
MODELS_DIR = Path(__file__).resolve().parent / "plant" / "models"

# Key specs: name -> (kind, default). Kinds: "float", "int", "bool", "str",
# "vec" (scalar or list of floats), "vec3" (exactly three floats), "list",
# "table". A default of REQUIRED marks a required key.
REQUIRED = object()

_SECTIONS: dict[str, dict[str, tuple[str, Any]]] = {
    "scenario": {
        "name": ("str", None),
        "description": ("str", ""),
    },
    "arm": {
        "file": ("str", "ns12_like.urdf"),
        "base_xyz_m": ("vec3", [0.0, 0.0, 0.0]),
        "tcp_link": ("str", None),
        "tcp_offset_m": ("vec3", [0.0, 0.0, 0.0]),
        "payload_link": ("str", None),
        "cartesian_task": ("str", None),
        "link_names": ("list", None),
    },
    "drives": {
        "torque_constant_nm_a": ("vec", None),
        "current_limit_a": ("vec", None),
        "coulomb_nm": ("vec", None),
        "viscous_nm_s": ("vec", None),
        "max_accel_deg_s2": ("vec", None),
        "current_loop_bandwidth_hz": ("float", 300.0),
        "noise_rms_a": ("vec", 0.02),
        "quantization_a": ("vec", 0.005),
        "friction_smoothing_rad_s": ("float", 0.05),
        "warmup_factor_start": ("float", 1.2),
        "warmup_tau_s": ("float", 1200.0),
        "drift_per_hour": ("float", 0.0),
        "seed": ("int", 1),
    },
    "model_error": {
        "mass_frac": ("vec", [0.05, -0.04, 0.06, -0.03, 0.08, -0.05, 0.04]),
        "inertia_frac": ("vec", [0.10, -0.12, 0.15, -0.10, 0.12, -0.15, 0.10]),
        "coulomb_frac": ("vec", -0.10),
        "viscous_frac": ("vec", 0.15),
        "rotor_inertia_frac": ("vec", 0.05),
        "torque_constant_frac": ("vec", 0.02),
        "payload_declared_kg": ("float", None),
    },
    "controller": {
        "bandwidth_hz": ("float", 8.0),
        "damping": ("float", 0.9),
        "integral_ratio": ("float", 0.2),
        "kp_a_rad": ("vec", None),
        "ki_a_rad_s": ("vec", None),
        "kd_a_s_rad": ("vec", None),
        "anti_windup": ("bool", True),
    },
    "program": {
        "home_deg": ("vec", REQUIRED),
        "moves": ("list", REQUIRED),
    },
    "reaction": {
        "mode": ("str", "stop"),
        "stop_time_s": ("float", 0.05),
        "retract_time_s": ("float", 0.3),
    },
    "run": {
        "cycles": ("float", None),
        "duration_s": ("float", None),
        "adapt_request_s": ("float", None),
        "adapt_request_cycle": ("int", None),
        "contact_threshold_n": ("float", 1.0),
        "detection_window_s": ("float", 0.5),
        "contact_gap_s": ("float", 1.0),
        "min_collision_force_n": ("float", 20.0),
        "time_step_s": ("float", 0.001),
        "contact_approximation": ("str", "lagged"),
        "sleep_resting_obstacles": ("bool", True),
    },
}

_MOVE_KEYS: dict[str, tuple[str, Any]] = {
    "kind": ("str", REQUIRED),
    "name": ("str", None),
    "to_deg": ("vec", None),
    "to_m": ("vec3", None),
    "by_m": ("vec3", None),
    "speed": ("float", 0.5),
    "accel": ("float", 0.5),
    "speed_m_s": ("float", 0.5),
    "accel_m_s2": ("float", 2.0),
    "dwell_s": ("float", 0.0),
    "time_s": ("float", None),
}

_OBSTACLE_KEYS: dict[str, tuple[str, Any]] = {
    "name": ("str", REQUIRED),
    "shape": ("str", "box"),
    "size_m": ("vec3", None),
    "radius_m": ("float", None),
    "length_m": ("float", None),
    "position_m": ("vec3", REQUIRED),
    "rpy_deg": ("vec3", [0.0, 0.0, 0.0]),
    "material": ("str", REQUIRED),
    "mass_kg": ("float", None),
    "fixed": ("bool", None),
    "contact": ("str", "hydroelastic"),
    "support": ("table", None),
    "place_cycle": ("int", None),
    "place_time_s": ("float", 0.0),
}

_SUPPORT_KEYS: dict[str, tuple[str, Any]] = {
    "size_m": ("vec3", REQUIRED),
    "material": ("str", "wood"),
}


class ScenarioError(ValueError):
    """A scenario file is invalid; the message names the file and the key."""


@dataclass
class Move:
    """One move of the cyclic program (see ``[[program.moves]]``)."""

    kind: str
    name: str | None = None
    to_deg: list[float] | None = None
    to_m: list[float] | None = None
    by_m: list[float] | None = None
    speed: float = 0.5
    accel: float = 0.5
    speed_m_s: float = 0.5
    accel_m_s2: float = 2.0
    dwell_s: float = 0.0
    time_s: float | None = None


@dataclass
class Support:
    """A fixed table under a free obstacle (its top carries the obstacle)."""

    size_m: list[float]
    material: str = "wood"


@dataclass
class Obstacle:
    """An obstacle: a fixed or free body of a material, placed at a time."""

    name: str
    position_m: list[float]
    material: str
    shape: str = "box"
    size_m: list[float] | None = None
    radius_m: float | None = None
    length_m: float | None = None
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    mass_kg: float | None = None
    fixed: bool | None = None
    contact: str = "hydroelastic"
    support: Support | None = None
    place_cycle: int | None = None
    place_time_s: float = 0.0

    @property
    def is_free(self) -> bool:
        """True for a free body with mass (it can be pushed), False if fixed."""
        return not self.fixed


@dataclass
class Scenario:
    """A validated scenario. ``sections`` keeps each section as a plain dict."""

    path: Path
    name: str
    description: str
    arm: dict[str, Any]
    drives: dict[str, Any]
    model_error: dict[str, Any]
    controller: dict[str, Any]
    program: dict[str, Any]
    moves: list[Move]
    obstacles: list[Obstacle]
    sensor: dict[str, Any]
    reaction: dict[str, Any]
    run: dict[str, Any]
    given: dict[str, set] = field(default_factory=dict)

    @property
    def arm_path(self) -> Path:
        """The arm model file, resolved (see :func:`resolve_arm_file`)."""
        return resolve_arm_file(self.arm["file"], self.path)


def resolve_arm_file(name: str, scenario_path: Path) -> Path:
    """Find an arm file: as given, next to the scenario, or in drake_plant/plant/models."""
    candidates = [Path(name), scenario_path.parent / name, MODELS_DIR / name]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    raise FileNotFoundError(
        f"{scenario_path}: [arm] file: arm model file {name!r} not found "
        f"(looked in {scenario_path.parent} and {MODELS_DIR})")


def _convert(where: str, key: str, kind: str, value: Any) -> Any:
    def bad(what: str) -> ScenarioError:
        return ScenarioError(f"{where} {key}: {what}, got {value!r}")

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


def _read_table(where: str, data: Any, spec: dict[str, tuple[str, Any]]) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise ScenarioError(f"{where}: must be a table, got {data!r}")
    unknown = sorted(set(data) - set(spec))
    if unknown:
        raise ScenarioError(f"{where} {unknown[0]}: unknown key (known: {', '.join(sorted(spec))})")
    out: dict[str, Any] = {}
    for key, (kind, default) in spec.items():
        if key in data:
            out[key] = _convert(where, key, kind, data[key])
        elif default is REQUIRED:
            raise ScenarioError(f"{where} {key}: required key missing")
        else:
            out[key] = list(default) if isinstance(default, list) else default
    return out


def _positive(where: str, table: dict[str, Any], keys: tuple[str, ...], upper: float | None = None,
              allow_zero: bool = False) -> None:
    for key in keys:
        v = table.get(key)
        if v is None:
            continue
        values = v if isinstance(v, list) else [v]
        for x in values:
            if x < 0 or (x == 0 and not allow_zero):
                raise ScenarioError(f"{where} {key}: must be {'>= 0' if allow_zero else '> 0'}"
                                    f", got {v!r}")
            if upper is not None and x > upper:
                raise ScenarioError(f"{where} {key}: {x!r} is implausibly large (limit {upper:g}; "
                                    f"check the unit in the key name)")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file.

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
        The scenario file or the arm file it names does not exist.
    ValueError
        (:class:`ScenarioError`) An unknown key, a wrong type, a value out of
        range; the message names the file and the key.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: scenario file not found")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    known = set(_SECTIONS) | {"obstacles", "sensor"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ScenarioError(f"{path}: [{unknown[0]}]: unknown section "
                            f"(known: {', '.join(sorted(known))})")
    if "program" not in data:
        raise ScenarioError(f"{path}: [program]: required section missing")
    sec = {name: _read_table(f"{path}: [{name}]", data.get(name, {}), spec)
           for name, spec in _SECTIONS.items()}

    d = sec["drives"]
    w = f"{path}: [drives]"
    _positive(w, d, ("torque_constant_nm_a",), upper=2000.0)
    _positive(w, d, ("current_limit_a",), upper=500.0)
    _positive(w, d, ("coulomb_nm", "viscous_nm_s"), upper=5000.0, allow_zero=True)
    _positive(w, d, ("max_accel_deg_s2",), upper=1e5)
    _positive(w, d, ("current_loop_bandwidth_hz",), upper=5000.0)
    _positive(w, d, ("noise_rms_a", "quantization_a"), upper=1.0, allow_zero=True)
    _positive(w, d, ("friction_smoothing_rad_s",), upper=1.0)
    _positive(w, d, ("warmup_factor_start",), upper=5.0)
    _positive(w, d, ("warmup_tau_s",))

    me = sec["model_error"]
    for key in ("mass_frac", "inertia_frac", "coulomb_frac", "viscous_frac",
                "rotor_inertia_frac", "torque_constant_frac"):
        vals = me[key] if isinstance(me[key], list) else [me[key]]
        if any(v <= -1.0 or v > 2.0 for v in vals):
            raise ScenarioError(f"{path}: [model_error] {key}: fractions must be in (-1, 2] "
                                f"(0.05 means 5 %), got {me[key]!r}")
    _positive(f"{path}: [model_error]", me, ("payload_declared_kg",), upper=1000.0,
              allow_zero=True)

    c = sec["controller"]
    _positive(f"{path}: [controller]", c, ("bandwidth_hz",), upper=100.0)
    _positive(f"{path}: [controller]", c, ("damping",), upper=5.0)
    _positive(f"{path}: [controller]", c, ("integral_ratio",), upper=2.0, allow_zero=True)
    _positive(f"{path}: [controller]", c, ("kp_a_rad", "ki_a_rad_s", "kd_a_s_rad"),
              allow_zero=True)

    r = sec["reaction"]
    if r["mode"] not in ("none", "stop", "retract"):
        raise ScenarioError(f"{path}: [reaction] mode: must be 'none', 'stop' or 'retract', "
                            f"got {r['mode']!r}")
    _positive(f"{path}: [reaction]", r, ("stop_time_s", "retract_time_s"), upper=10.0)

    run = sec["run"]
    w = f"{path}: [run]"
    if run["cycles"] is None and run["duration_s"] is None:
        run["cycles"] = 5.0
    _positive(w, run, ("cycles",), upper=1e5)
    _positive(w, run, ("duration_s",), upper=1e6)
    _positive(w, run, ("adapt_request_s",), allow_zero=True)
    _positive(w, run, ("contact_threshold_n", "detection_window_s", "contact_gap_s"))
    _positive(w, run, ("min_collision_force_n",), allow_zero=True)
    if run["time_step_s"] != 0.001:
        _positive(w, run, ("time_step_s",), upper=0.01)
    if run["contact_approximation"] not in ("lagged", "sap", "tamsi", "similar"):
        raise ScenarioError(f"{w} contact_approximation: must be lagged, sap, similar or tamsi, "
                            f"got {run['contact_approximation']!r}")
    if run["adapt_request_cycle"] is not None and run["adapt_request_cycle"] < 1:
        raise ScenarioError(f"{w} adapt_request_cycle: cycles count from 1, "
                            f"got {run['adapt_request_cycle']!r}")

    prog = sec["program"]
    moves = []
    if not prog["moves"]:
        raise ScenarioError(f"{path}: [program] moves: needs at least one move")
    for i, m in enumerate(prog["moves"]):
        where = f"{path}: [[program.moves]] #{i + 1}"
        mv = Move(**_read_table(where, m, _MOVE_KEYS))
        if mv.kind not in ("joint", "linear", "dwell"):
            raise ScenarioError(f"{where} kind: must be 'joint', 'linear' or 'dwell', "
                                f"got {mv.kind!r}")
        if mv.kind == "joint" and mv.to_deg is None:
            raise ScenarioError(f"{where} to_deg: a joint move needs its target in deg")
        if mv.kind == "linear" and (mv.to_m is None) == (mv.by_m is None):
            raise ScenarioError(f"{where} to_m: a linear move needs exactly one of to_m, by_m")
        if mv.kind == "dwell" and mv.time_s is None:
            raise ScenarioError(f"{where} time_s: a dwell needs its time in s")
        if not 0 < mv.speed <= 1 or not 0 < mv.accel <= 1:
            raise ScenarioError(f"{where} speed: joint-move speed and accel are fractions of "
                                f"the joint limits in (0, 1], got {mv.speed!r}, {mv.accel!r}")
        _positive(where, vars(mv), ("speed_m_s",), upper=3.0)
        _positive(where, vars(mv), ("accel_m_s2",), upper=30.0)
        _positive(where, vars(mv), ("dwell_s", "time_s"), upper=3600.0, allow_zero=True)
        moves.append(mv)

    obstacles = []
    raw_obs = data.get("obstacles", [])
    if not isinstance(raw_obs, list):
        raise ScenarioError(f"{path}: obstacles: must be an array of tables [[obstacles]]")
    names = set()
    for i, o in enumerate(raw_obs):
        where = f"{path}: [[obstacles]] #{i + 1}"
        t = _read_table(where, o, _OBSTACLE_KEYS)
        where = f"{path}: [[obstacles]] {t['name']!r}"
        if t["name"] in names:
            raise ScenarioError(f"{where} name: used twice")
        names.add(t["name"])
        if t["support"] is not None:
            t["support"] = Support(**_read_table(f"{where} support", t["support"], _SUPPORT_KEYS))
        ob = Obstacle(**t)
        if ob.shape not in ("box", "cylinder", "sphere"):
            raise ScenarioError(f"{where} shape: must be box, cylinder or sphere, got {ob.shape!r}")
        if ob.shape == "box" and ob.size_m is None:
            raise ScenarioError(f"{where} size_m: a box needs size_m = [x, y, z] in m")
        if ob.shape in ("cylinder", "sphere") and ob.radius_m is None:
            raise ScenarioError(f"{where} radius_m: a {ob.shape} needs radius_m")
        if ob.shape == "cylinder" and ob.length_m is None:
            raise ScenarioError(f"{where} length_m: a cylinder needs length_m")
        _positive(where, vars(ob), ("size_m",), upper=10.0)
        _positive(where, vars(ob), ("radius_m", "length_m"), upper=10.0)
        _positive(where, vars(ob), ("mass_kg",), upper=10000.0)
        if ob.fixed is None:
            ob.fixed = ob.mass_kg is None
        if not ob.fixed and ob.mass_kg is None:
            raise ScenarioError(f"{where} mass_kg: a free obstacle (fixed = false) needs its mass")
        if ob.contact not in ("hydroelastic", "point"):
            raise ScenarioError(f"{where} contact: must be 'hydroelastic' or 'point', "
                                f"got {ob.contact!r}")
        if ob.place_cycle is not None and ob.place_cycle < 1:
            raise ScenarioError(f"{where} place_cycle: cycles count from 1, got {ob.place_cycle}")
        _positive(where, vars(ob), ("place_time_s",), allow_zero=True)
        obstacles.append(ob)

    sensor = data.get("sensor", {})
    if not isinstance(sensor, dict):
        raise ScenarioError(f"{path}: [sensor]: must be a table")
    for key in ("n_joints", "dt"):
        if key in sensor:
            raise ScenarioError(f"{path}: [sensor] {key}: set by the testbed "
                                f"(arm joints, [run] time_step_s); remove it")

    meta = sec["scenario"]
    resolve_arm_file(sec["arm"]["file"], path)
    return Scenario(
        path=path, name=meta["name"] or path.stem, description=meta["description"],
        arm=sec["arm"], drives=sec["drives"], model_error=sec["model_error"],
        controller=sec["controller"], program=prog, moves=moves, obstacles=obstacles,
        sensor=dict(sensor), reaction=r, run=run,
        given={k: set(v) for k, v in data.items() if isinstance(v, dict)})


def per_joint(where: str, value: Any, n: int) -> list[float]:
    """Expand a scalar or check a list of per-joint values, naming ``where``."""
    if isinstance(value, list):
        if len(value) != n:
            raise ScenarioError(f"{where}: needs {n} values (one per joint), got {len(value)}")
        return [float(v) for v in value]
    return [float(value)] * n
