"""Scenario files: the TOML a user copies and edits, read and validated strictly.

A scenario names the arm, its drives, the errors of the controller's internal
model, the controller, the cyclic program, the obstacles, the sensor
parameters, the reaction to a detected collision and how long to run. Every
key is checked by a pydantic model of its section: an unknown key, a wrong
type or a value out of its physical range raises ``ValueError`` naming the
file, the section and the key, and every such problem of a file is in the one
message (one line each); a missing arm file raises ``FileNotFoundError``
naming it.

Sections (all optional except ``[program]``), one model each; a key's default
is the default of its field, written nowhere else::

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

The whole file is :class:`ScenarioFile`; :func:`scenario_json_schema` is its
JSON Schema (shipped as ``drake_plant/schemas/scenario.schema.json``), which
editors use to complete and check keys while a file is written.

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

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    WithJsonSchema,
    field_validator,
    model_validator,
)

from drake_plant.packages import ArmFileError, package_folders, resolve_uri
from drake_plant.scenario_files import (
    ALTERNATIVES,
    MERGED_BY_NAME,
    RawScenario,
    ScenarioError,
    entry_name,
    load_raw,
    merge,
)
from drake_plant.scenario_keys import KIND_SCHEMAS, key_kind
from drake_plant.scenario_keys import cross_check as _cross
from drake_plant.scenario_keys import fail as _fail
from drake_plant.scenario_keys import key as _key
from drake_plant.scenario_keys import shown as _shown

__all__ = [
    "ALTERNATIVES", "MERGED_BY_NAME", "MODELS_DIR", "SECTIONS", "Arm", "Controller", "Drives",
    "ModelError", "Move", "Obstacle", "Program", "RawScenario", "Reaction", "Run", "Scenario",
    "ScenarioError", "ScenarioFile", "ScenarioInfo", "Support", "key_kind", "load_raw",
    "load_scenario", "merge", "per_joint", "resolve_arm_file", "scenario_from_raw",
    "scenario_json_schema", "without_nulls",
]

#: The arm model files shipped with the plant (looked up last by ``[arm] file``).
MODELS_DIR = Path(__file__).resolve().parent / "plant" / "models"

class _Section(BaseModel):
    """A section's keys as attributes; ``update`` sets several (like ``dict.update``)."""

    # a field's docstring is its description: the key tables and the JSON Schema show it
    model_config = ConfigDict(extra="forbid", validate_default=False,
                              use_attribute_docstrings=True)

    def update(self, values: dict[str, Any] | None = None, /, **more: Any) -> None:
        """Set keys by name (no validation: for programmatic variations)."""
        names = set(type(self).model_fields)
        for key, value in {**(values or {}), **more}.items():
            if key not in names:
                raise AttributeError(f"{type(self).__name__} has no key {key!r}")
            setattr(self, key, value)


class ScenarioInfo(_Section):
    """``[scenario]``: the name (default: the file's stem) and a description."""

    name: _key("str") = None
    """Name of the run, in result.json and the summary (default: the file's name)."""
    description: _key("str") = ""
    """One line saying what the scenario does."""


class Arm(_Section):
    """``[arm]``: the model file, where its base is welded, the TCP and the payload link."""

    file: _key("str", description="URDF/SDFormat file: a path, a package:// URI or a "
                                  "file of drake_plant/plant/models") = "ns12_like.urdf"
    base_xyz_m: _key("vec3") = [0.0, 0.0, 0.0]
    """Position of the arm's base in the world, m."""
    tcp_link: _key("str") = None
    """Link whose frame carries the tool centre point of linear moves (default: the last link)."""
    tcp_offset_m: _key("vec3") = [0.0, 0.0, 0.0]
    """Tool centre point in the frame of tcp_link, m."""
    payload_link: _key("str") = None
    """Link that is the payload: its mass is what [model_error] payload_declared_kg declares."""
    cartesian_task: _key("str") = None
    """What linear moves control: 'pose' (position and orientation) or 'position' (default: pose
    for 6 or more joints)."""
    packages: _key("table", description="package name -> folder (absolute, relative to "
                                        "the file, or dist:DISTRIBUTION/PATH)") = None
    joints: _key("names") = None
    """The arm's joints, when the file holds others (default: the revolute chain of the file)."""
    locked_joints: _key("names") = None
    """Movable joints held fixed (a gripper's fingers, a torso lift)."""
    locked_positions_deg: _key("vec") = None
    """Positions of locked_joints, deg or m (default 0)."""


class Drives(_Section):
    """``[drives]``: per-joint drive data (None: from the arm file) and shared properties."""

    torque_constant_nm_a: _key("vec", lo="gt", upper=2000.0) = None
    """Torque constant per joint, joint side, N m/A (default: the arm file's)."""
    current_limit_a: _key("vec", lo="gt", upper=500.0) = None
    """Current limit of each drive, A (default: the arm file's)."""
    coulomb_nm: _key("vec", lo="ge", upper=5000.0) = None
    """Coulomb friction per joint, N m (default: the arm file's)."""
    viscous_nm_s: _key("vec", lo="ge", upper=5000.0) = None
    """Viscous friction per joint, N m s/rad (default: the arm file's)."""
    max_accel_deg_s2: _key("vec", lo="gt", upper=1e5) = None
    """Largest acceleration of joint moves at accel = 1, deg/s^2 (default: the arm file's)."""
    gear_ratio: _key("vec", lo="gt", upper=1e4) = None
    """Gear ratio N per joint (default: the arm file's drake:gear_ratio)."""
    rotor_inertia_kg_m2: _key("vec", lo="ge", upper=1.0) = None
    """Rotor inertia per joint, kg m^2 (reflected as N^2 I_r; default: the arm file's)."""
    gear_stiffness_nm_rad: _key("vec", lo="ge", upper=1e9) = None
    """Stiffness of an elastic joint's gear, N m/rad (default: rigid joints)."""
    gear_damping_nm_s_rad: _key("vec", lo="ge", upper=1e6) = None
    """Damping of an elastic joint's gear, N m s/rad."""
    encoder_counts_per_rev: _key("vec", lo="ge", upper=2.0 ** 32) = 1048576.0
    """Encoder resolution, counts per revolution of the joint (0: exact positions)."""
    velocity_filter_hz: _key("float", lo="gt", upper=1e5) = 200.0
    """Cut-off of the filter that makes joint velocities from the encoders, Hz."""
    current_loop_bandwidth_hz: _key("float", lo="gt", upper=5000.0) = 300.0
    """Bandwidth of the drives' current loop (a first-order lag), Hz."""
    noise_rms_a: _key("vec", lo="ge", upper=1.0) = 0.02
    """Current-sensor noise per joint, A rms."""
    quantization_a: _key("vec", lo="ge", upper=1.0) = 0.005
    """Current-sensor resolution per joint, A."""
    friction_smoothing_rad_s: _key("float", lo="gt", upper=1.0) = 0.05
    """Speed below which Coulomb friction is smoothed (tanh), rad/s."""
    warmup_factor_start: _key("float", lo="gt", upper=5.0) = 1.2
    """Friction at the start of the run relative to warm friction (1.2: 20 % higher, cold)."""
    warmup_tau_s: _key("float", lo="gt") = 1200.0
    """Time constant of the friction's warm-up, s."""
    drift_per_hour: _key("float") = 0.0
    """Slow change of the friction, fraction per hour."""
    seed: _key("int") = 1
    """Seed of the current-sensor noise."""


class ModelError(_Section):
    """``[model_error]``: the internal model's errors as fractions (0.05 = 5 % too high)."""

    mass_frac: _key("vec", fraction=True) = [0.05, -0.04, 0.06, -0.03, 0.08, -0.05, 0.04]
    """Error of each link's mass in the internal model, fraction (0.05: 5 % too high)."""
    inertia_frac: _key("vec", fraction=True) = [0.10, -0.12, 0.15, -0.10, 0.12, -0.15, 0.10]
    """Error of each link's rotational inertia in the internal model, fraction."""
    coulomb_frac: _key("vec", fraction=True) = -0.10
    """Error of the Coulomb friction in the internal model, fraction."""
    viscous_frac: _key("vec", fraction=True) = 0.15
    """Error of the viscous friction in the internal model, fraction."""
    rotor_inertia_frac: _key("vec", fraction=True) = 0.05
    """Error of the rotor inertia in the internal model, fraction."""
    torque_constant_frac: _key("vec", fraction=True) = 0.02
    """Error of the torque constant the controller divides by, fraction."""
    payload_declared_kg: _key("float", lo="ge", upper=1000.0) = None
    """Payload mass the controller is told, kg (default: the true one)."""


class Controller(_Section):
    """``[controller]``: PID design targets, or explicit gains, and anti-windup."""

    bandwidth_hz: _key("float", lo="gt", upper=100.0) = 8.0
    """Closed-loop bandwidth the PID is designed for, Hz."""
    damping: _key("float", lo="gt", upper=5.0) = 0.9
    """Damping ratio the PID is designed for."""
    integral_ratio: _key("float", lo="ge", upper=2.0) = 0.2
    """Integral gain as a fraction of the design: Ki = integral_ratio w_n Kp."""
    kp_a_rad: _key("vec", lo="ge") = None
    """Proportional gain per joint, A/rad (instead of the design)."""
    ki_a_rad_s: _key("vec", lo="ge") = None
    """Integral gain per joint, A/(rad s) (instead of the design)."""
    kd_a_s_rad: _key("vec", lo="ge") = None
    """Derivative gain per joint, A s/rad (instead of the design)."""
    anti_windup: _key("bool") = True
    """Stop integrating while the drive's current is at its limit."""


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

    kind: _key("str", choices=("joint", "linear", "dwell"))
    """Joint (to_deg), linear (to_m or by_m, a straight line of the tool centre point) or dwell
    (time_s)."""
    name: _key("str") = None
    """Name of the move, in plots and messages."""
    to_deg: _key("vec") = None
    """Joint move: the joint positions it ends at, deg."""
    to_m: _key("vec3") = None
    """Linear move: the tool centre point it ends at, in the world, m."""
    by_m: _key("vec3") = None
    """Linear move: the displacement of the tool centre point, m."""
    speed: _key("float") = 0.5
    """Joint move: speed as a fraction of each joint's largest speed."""
    accel: _key("float") = 0.5
    """Joint move: acceleration as a fraction of each joint's largest acceleration."""
    speed_m_s: _key("float", lo="gt", upper=3.0) = 0.5
    """Linear move: speed of the tool centre point, m/s."""
    accel_m_s2: _key("float", lo="gt", upper=30.0) = 2.0
    """Linear move: acceleration of the tool centre point, m/s^2."""
    dwell_s: _key("float", lo="ge", upper=3600.0) = 0.0
    """A wait after the move, s."""
    time_s: _key("float", lo="ge", upper=3600.0) = None
    """Dwell: how long, s."""
    supervision_scale: _key("float", lo="ge", upper=100.0) = 1.0
    """The sensor's supervision during the move: 1 normal, above 1 less sensitive, 0 muted
    (gripping, pressing)."""

    @model_validator(mode="after")
    def _consistent(self) -> "Move":
        _cross([
            *([("to_deg", "a joint move needs its target in deg")]
              if self.kind == "joint" and self.to_deg is None else []),
            *([("to_m", "a linear move needs exactly one of to_m, by_m")]
              if self.kind == "linear" and (self.to_m is None) == (self.by_m is None) else []),
            *([("time_s", "a dwell needs its time in s")]
              if self.kind == "dwell" and self.time_s is None else []),
            *([("speed", f"joint-move speed and accel are fractions of the joint limits in "
                         f"(0, 1], got {self.speed!r}, {self.accel!r}")]
              if not 0 < self.speed <= 1 or not 0 < self.accel <= 1 else []),
        ])
        return self


class Program(_Section):
    """``[program]``: the home position (start and end of each cycle) and the moves."""

    home_deg: _key("vec")
    """Joint positions the program starts and ends each cycle at, deg."""
    moves: list[Move]
    """The moves of one cycle, in order."""

    @field_validator("moves", mode="before")
    @classmethod
    def _some_moves(cls, value: Any) -> Any:
        if isinstance(value, list) and not value:
            _fail("needs at least one move")
        if not isinstance(value, list):
            _fail(f"must be a list of moves [[program.moves]], got {_shown(value)}")
        return value


class Support(_Section):
    """A fixed table under a free obstacle (its top carries the obstacle)."""

    size_m: _key("vec3", lo="gt", upper=10.0)
    """The table's three edge lengths, m (its top carries the obstacle)."""
    material: _key("str") = "wood"
    """The table's material."""


class Obstacle(_Section):
    """An obstacle: a fixed or free body of a material, placed at a time."""

    name: _key("str")
    """Name of the obstacle, in result.json and factor keys (obstacles.NAME.key)."""
    position_m: _key("vec3")
    """Centre of the obstacle in the world, m."""
    material: _key("str")
    """A material of the material table (stiffness, dissipation, friction)."""
    shape: _key("str", choices=("box", "cylinder", "sphere")) = "box"
    """Box, sphere or cylinder."""
    size_m: _key("vec3", lo="gt", upper=10.0) = None
    """Box: its three edge lengths, m."""
    radius_m: _key("float", lo="gt", upper=10.0) = None
    """Sphere or cylinder: its radius, m."""
    length_m: _key("float", lo="gt", upper=10.0) = None
    """Cylinder: its length, m."""
    rpy_deg: _key("vec3") = [0.0, 0.0, 0.0]
    """Orientation: roll, pitch, yaw, deg."""
    mass_kg: _key("float", lo="gt", upper=10000.0) = None
    """Mass of a free obstacle, kg (none: fixed)."""
    fixed: _key("bool") = None
    """Welded to the world (default: fixed when it has no mass)."""
    contact: _key("str", choices=("hydroelastic", "point")) = "hydroelastic"
    """Contact model: hydroelastic (compliant, from the material) or point."""
    support: Support | None = None
    """A fixed table under a free obstacle."""
    place_cycle: _key("int", count_from_1=True) = None
    """The cycle it is placed in, counted from 1 (default: from the start)."""
    place_time_s: _key("float", lo="ge") = 0.0
    """When it is placed, s after the start of place_cycle (or of the run)."""

    @model_validator(mode="after")
    def _consistent(self) -> "Obstacle":
        s = self.shape
        _cross([
            *([("size_m", "a box needs size_m = [x, y, z] in m")]
              if s == "box" and self.size_m is None else []),
            *([("radius_m", f"a {s} needs radius_m")]
              if s in ("cylinder", "sphere") and self.radius_m is None else []),
            *([("length_m", "a cylinder needs length_m")]
              if s == "cylinder" and self.length_m is None else []),
            *([("mass_kg", "a fixed obstacle (fixed = true) has no mass; remove mass_kg, or "
                           "set fixed = false for a free body")]
              if self.fixed and self.mass_kg is not None else []),
            *([("mass_kg", "a free obstacle (fixed = false) needs its mass")]
              if self.fixed is False and self.mass_kg is None else []),
        ])
        if self.fixed is None:
            self.fixed = self.mass_kg is None
        return self

    @property
    def is_free(self) -> bool:
        """True for a free body with mass (it can be pushed), False if fixed."""
        return not self.fixed


class Reaction(_Section):
    """``[reaction]``: what the controller does on a detected collision."""

    mode: _key("str", choices=("none", "stop", "retract")) = "stop"
    """What the controller does on a detected collision: none, stop, or retract."""
    stop_time_s: _key("float", lo="gt", upper=10.0) = 0.05
    """Time to stop the arm after a detection, s."""
    retract_time_s: _key("float", lo="gt", upper=10.0) = 0.3
    """Retract: time to move back along the path, s."""
    brakes: _key("bool") = True
    """Close the holding brakes once stopped (a category 1 stop)."""
    brake_delay_s: _key("float", lo="gt", upper=10.0) = 0.2
    """Time from the stop to the brakes holding, s."""


class Run(_Section):
    """``[run]``: how long (default 5 cycles), the adaptation request, the operator's
    acknowledge (``acknowledge_s``: times at which the sensor's ``acknowledge`` input is
    raised for 0.1 s), ground truth, solver."""

    cycles: _key("float", lo="gt", upper=1e5) = None
    """How many program cycles to run (or duration_s; default 5)."""
    duration_s: _key("float", lo="gt", upper=1e6) = None
    """How long to run, s (instead of cycles)."""
    adapt_request_s: _key("float", lo="ge") = None
    """Time of the sensor's adaptation request, s (or adapt_request_cycle; none: never)."""
    adapt_request_cycle: _key("int", count_from_1=True) = None
    """The cycle at whose start the adaptation is requested, from 1."""
    acknowledge_s: _key("vec", lo="ge") = None
    """Times at which the operator says the last flagged stop was no collision (a rising
    edge of the sensor's acknowledge input at each), s."""
    contact_threshold_n: _key("float", lo="gt") = 1.0
    """Contact force above which the ground truth counts a contact, N."""
    detection_window_s: _key("float", lo="gt") = 0.5
    """How long after a collision's onset a flag counts as its detection, s."""
    contact_gap_s: _key("float", lo="gt") = 1.0
    """A gap in contact shorter than this joins two contacts into one collision, s."""
    min_collision_force_n: _key("float", lo="ge") = 20.0
    """Peak force a contact needs to be scored as a collision, N."""
    time_step_s: _key("float", lo="gt", upper=0.01) = 0.001
    """Time step of the plant and the sensor's dt, s."""
    contact_approximation: _key("str", choices=("lagged", "sap", "similar", "tamsi")) = "lagged"
    """Drake's discrete contact approximation: lagged, sap, similar or tamsi."""
    sleep_resting_obstacles: _key("bool") = True
    """Put obstacles that rest still to sleep (faster; woken by a contact)."""

    @model_validator(mode="after")
    def _default_length(self) -> "Run":
        if self.cycles is None and self.duration_s is None:
            self.cycles = 5.0
        return self


#: The sections that are one table, by name.
SECTIONS: dict[str, type] = {
    "scenario": ScenarioInfo, "arm": Arm, "drives": Drives, "model_error": ModelError,
    "controller": Controller, "program": Program, "reaction": Reaction, "run": Run,
}


def _sensor_schema() -> dict:
    """``[sensor]``: the fields of :class:`vcs_fmu.SensorParams` (n_joints, dt left out)."""
    import dataclasses

    from vcs_fmu.params import SensorParams

    props = {}
    for f in dataclasses.fields(SensorParams):
        if f.name in ("n_joints", "dt"):
            continue
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        if isinstance(default, bool):
            props[f.name] = {"type": "boolean"}
        elif isinstance(default, int):
            props[f.name] = {"type": "integer"}
        elif isinstance(default, float):
            props[f.name] = KIND_SCHEMAS["vec"]
        elif isinstance(default, str):
            props[f.name] = {"type": "string"}
        else:
            props[f.name] = {}
        if isinstance(default, (bool, int, float, str)):
            props[f.name] = {**props[f.name], "default": default}
    return {"type": "object", "properties": props, "additionalProperties": False,
            "description": "Fields of vcs_fmu.SensorParams (n_joints and dt are set by the "
                           "testbed)."}


class ScenarioFile(BaseModel):
    """A whole scenario file after ``extends`` is merged: its sections."""

    model_config = ConfigDict(extra="forbid", title="vcs scenario file",
                              json_schema_extra={"description": (
                                  "A scenario of the vcs-fmu testbed (TOML). "
                                  "Docs: reference/scenario-keys.")})

    extends: str | None = Field(None, description="a scenario file this one completes "
                                                  "(relative to this file)")
    schema_uri: str | None = Field(None, alias="$schema", description="the JSON Schema an "
                                   "editor checks the file against")
    scenario: ScenarioInfo = Field(default_factory=ScenarioInfo)
    arm: Arm = Field(default_factory=Arm)
    drives: Drives = Field(default_factory=Drives)
    model_error: ModelError = Field(default_factory=ModelError)
    controller: Controller = Field(default_factory=Controller)
    program: Program
    obstacles: list[Obstacle] = Field(default_factory=list)
    sensor: Annotated[dict[str, Any], WithJsonSchema(_sensor_schema())] = Field(
        default_factory=dict)
    reaction: Reaction = Field(default_factory=Reaction)
    run: Run = Field(default_factory=Run)

    @field_validator("sensor", mode="before")
    @classmethod
    def _sensor_keys(cls, value: Any) -> Any:
        if not isinstance(value, dict):
            _fail("must be a table")
        for key in ("n_joints", "dt"):
            if key in value:
                _fail("set by the testbed (arm joints, [run] time_step_s); remove it", key)
        return value


def without_nulls(node: Any) -> Any:
    """A schema without ``null`` (TOML has none): no default None, no null alternative."""
    if isinstance(node, list):
        return [without_nulls(v) for v in node]
    if not isinstance(node, dict):
        return node
    out = {k: without_nulls(v) for k, v in node.items()
           if not (k == "default" and v is None)}
    alts = out.get("anyOf")
    if isinstance(alts, list) and {"type": "null"} in alts:
        rest = [a for a in alts if a != {"type": "null"}]
        out.pop("anyOf")
        out.update(rest[0] if len(rest) == 1 else {"anyOf": rest})
    return out


def scenario_json_schema() -> dict:
    """The JSON Schema of a scenario file (draft 2020-12), from :class:`ScenarioFile`."""
    schema = without_nulls(ScenarioFile.model_json_schema(by_alias=True))
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": "https://vcs-fmu.example.org/schemas/scenario.schema.json", **schema}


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


# -- typing and validating ------------------------------------------------------------------
def _label(raw: RawScenario, loc: tuple) -> tuple[str, tuple, type | None, tuple]:
    """Where a problem of pydantic location ``loc`` is: the label a message shows, the
    address of its table in the merged TOML, the table's model and the rest of ``loc``."""
    section = loc[0]
    data = raw.data
    if section == "obstacles" and len(loc) > 1 and isinstance(loc[1], int):
        entries = data.get("obstacles")
        entry = entries[loc[1]] if isinstance(entries, list) and loc[1] < len(entries) else {}
        name = entry_name(entry)
        label = f"[[obstacles]] {name!r}" if name is not None else f"[[obstacles]] #{loc[1] + 1}"
        address, cls, rest = ("obstacles", name), Obstacle, loc[2:]
        if rest and rest[0] == "support":
            label, address, cls, rest = label + " support", address + ("support",), Support, \
                rest[1:]
        return label, address, cls, rest
    if loc[:2] == ("program", "moves") and len(loc) > 2 and isinstance(loc[2], int):
        return f"[[program.moves]] #{loc[2] + 1}", ("program", "moves"), Move, loc[3:]
    if section in SECTIONS:
        return f"[{section}]", (section,), SECTIONS[section], loc[1:]
    return f"[{section}]", (section,), None, loc[1:]


def _problem(raw: RawScenario, err: dict) -> str:
    """One line of a validation error: "FILE: [SECTION] KEY: what is wrong"."""
    loc, kind, ctx = tuple(err["loc"]), err["type"], err.get("ctx") or {}
    value = err.get("input")
    section = loc[0] if loc else None
    known = [k for k in ScenarioFile.model_fields if k not in ("extends", "schema_uri")]
    if len(loc) == 1 and section not in known:
        return (f"{raw.file_of(section)}: [{section}]: unknown section "
                f"(known: {', '.join(sorted(known))})")
    if len(loc) == 1 and kind == "missing":
        return f"{raw.path}: [{section}]: required section missing"
    if loc == ("obstacles",) and kind == "list_type":
        return f"{raw.file_of('obstacles')}: obstacles: must be an array of tables [[obstacles]]"
    label, address, cls, rest = _label(raw, loc)
    key = rest[0] if rest and isinstance(rest[0], str) else ctx.get("key")
    if kind == "extra_forbidden":
        text = f"unknown key (known: {', '.join(sorted(cls.model_fields))})" if cls else \
            "unknown key"
    elif kind == "missing":
        text = "required key missing"
    elif kind == "scenario":
        text = ctx["text"]
    elif kind in ("model_type", "model_attributes_type", "dict_type"):
        text = f"must be a table, got {_shown(value)}"
    elif kind == "list_type":
        text = f"must be a list, got {_shown(value)}"
    else:
        text = f"{err['msg']}, got {_shown(value)}"
    at = raw.file_of(*address, *([key] if key is not None else []))
    return f"{at}: {label}{'' if key is None else ' ' + str(key)}: {text}"


def problems_message(path: Path, problems: list[str]) -> str:
    """One problem as its line; several as a first line that counts them, one line each."""
    if len(problems) == 1:
        return problems[0]
    return f"{path}: {len(problems)} problems:\n" + "\n".join("  " + p for p in problems)


def scenario_from_raw(raw: RawScenario) -> Scenario:
    """Type and validate a merged scenario (from :func:`load_raw`, possibly changed).

    Every problem pydantic finds in the file's keys is in the one error: one line each,
    naming the file that set the key, the section and the key.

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
    try:
        model = ScenarioFile.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(problems_message(
            path, [_problem(raw, e) for e in exc.errors(include_url=False)])) from None

    problems = []
    names: set[str] = set()
    for ob in model.obstacles:
        label = f"{raw.file_of('obstacles', ob.name, 'name')}: [[obstacles]] {ob.name!r}"
        if ob.name in names:
            problems.append(f"{label} name: used twice")
        names.add(ob.name)
        problems += _placed_before_the_end(raw, model.run, ob)
    if problems:
        raise ScenarioError(problems_message(path, problems))

    arm = model.arm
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
        path=path, name=model.scenario.name or path.stem,
        description=model.scenario.description, arm=arm, drives=model.drives,
        model_error=model.model_error, controller=model.controller, program=model.program,
        obstacles=model.obstacles, sensor=dict(model.sensor), reaction=model.reaction,
        run=model.run, given={k: set(v) for k, v in data.items() if isinstance(v, dict)})


def _placed_before_the_end(raw: RawScenario, run: Run, ob: Obstacle) -> list[str]:
    """Refuse an obstacle placed when the run is over (it would never appear).

    Decided here when ``[run]`` counts cycles (place_cycle) or gives a duration
    (place_time_s without place_cycle); the other combinations need the cycle period,
    and :func:`drake_plant.testbed.check_placements` checks them.
    """
    def where(key: str) -> str:
        return f"{raw.file_of('obstacles', ob.name, key)}: [[obstacles]] {ob.name!r}"

    cycles, duration = run.cycles, run.duration_s
    if ob.place_cycle is not None and cycles is not None and ob.place_cycle - 1 >= cycles:
        return [f"{where('place_cycle')} place_cycle: {ob.place_cycle} comes after the end "
                f"of the run ([run] cycles = {cycles:g}); the obstacle would never be placed"]
    if ob.place_cycle is None and duration is not None and ob.place_time_s >= duration:
        return [f"{where('place_time_s')} place_time_s: {ob.place_time_s:g} s is not before "
                f"the end of the run ([run] duration_s = {duration:g}); the obstacle would "
                f"never be placed"]
    return []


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
