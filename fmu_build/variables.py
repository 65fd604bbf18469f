"""The FMU's variables, derived from :class:`vcs_fmu.SensorParams` and :mod:`vcs_fmu.signals`.

One list of :class:`Variable` is the single source of truth: the model
description (``modelDescription.xml``) and the C variable table
(``vcs_variables.h``) are both written from it, so value references, names
and types cannot drift apart.

FMI 2.0 has scalars only: per-joint signals and parameters become
``name[1]`` ... ``name[n]`` (structured naming). FMI 3.0 has arrays: one
variable per signal or per-joint parameter, with a dimension of n.
"""

from __future__ import annotations

import dataclasses
import re

from vcs_fmu.params import PER_JOINT_FIELDS, SensorParams
from vcs_fmu.signals import FMU_OUTPUTS, INPUTS

__all__ = [
    "ENUMERATIONS",
    "ENUM_COPY_SUFFIX",
    "FMI_TYPES",
    "PARAM_UNITS",
    "UNIT_DEFINITIONS",
    "Variable",
    "build_variables",
    "check_units_cover_params",
    "param_descriptions",
]

#: Unit of every parameter ("" for dimensionless or integer).
PARAM_UNITS = {
    "n_joints": "",
    "dt": "s",
    "filter_cutoff_hz": "Hz",
    "filter_order": "",
    "steady_rate_limit": "A/s",
    "steady_accel_limit": "A/s2",
    "noise_tau_s": "s",
    "noise_k": "1",
    "impulse_k": "1",
    "noise_floor": "A/s",
    "steady_entry_ratio": "1",
    "unsafe_min_dwell_s": "s",
    "ts_steady_s": "s",
    "delta": "1",
    "us_buffer_len": "",
    "alpha": "1",
    "coll_bias0": "A",
    "coll_bias_min": "A",
    "noise_bias_k": "1",
    "tau_a_s": "s",
    "learning_time_s": "s",
    "learning_cycles": "",
    "cycle_period_s": "s",
    "learning_growth_tol": "1",
    "learning_stable_s": "s",
    "learning_max_s": "s",
    "recurrence_cycles": "",
    "recurrence_match": "1",
    "unsafe_model_ratio": "1",
    "startup_hold_s": "s",
    "steady_rebase_s": "s",
    "stat_start_samples": "",
    "cycle_envelope": "",
    "envelope_bin_s": "s",
    "envelope_bins": "",
    "envelope_quiet_s": "s",
    "envelope_match_tol": "A",
    "envelope_margin": "1",
    "envelope_tau_s": "s",
}

#: Units known to the model description: name -> SI base-unit exponents.
UNIT_DEFINITIONS = {
    "A": {"A": 1},
    "s": {"s": 1},
    "Hz": {"s": -1},
    "A/s": {"A": 1, "s": -1},
    "A/s2": {"A": 1, "s": -2},
    "1": {},
}

#: Enumeration types: name -> ((item, value, description), ...).
ENUMERATIONS = {
    "JointState": (
        ("steady", 0, "I_DM almost constant (Section 3.2)"),
        ("moving", 1, "both currents vary together: the safe state, no collision test"),
        ("reversing", 2, "the measured current changed its trend"),
        ("reversing_dm", 3, "the model current changed its trend"),
        ("impulse", 4, "an impulse of the measured current absent from I_DM"),
    ),
    "AdaptState": (
        ("idle", 0, "no learning in progress"),
        ("init", 1, "Init service: Coll_Ident reset"),
        ("learning", 2, "learning the sensitivity"),
        ("adapt", 3, "Set and Adapt services applied"),
    ),
}

#: Name suffix of the Integer copy of an enumeration output (``joint_state_code``).
ENUM_COPY_SUFFIX = "_code"

#: FMI (2.0) type of a signal, by :attr:`vcs_fmu.signals.Signal.kind`.
FMI_TYPES = {"float": "Real", "bool": "Boolean", "enum": "Enumeration"}


@dataclasses.dataclass(frozen=True)
class Variable:
    """One FMU variable (an FMI 2 scalar or an FMI 3 scalar or array).

    Attributes
    ----------
    name : full name (``residue[2]`` in FMI 2, ``residue`` in FMI 3).
    base : the signal or parameter name (``residue``).
    vr : value reference.
    type : "Real", "Integer", "Boolean" or "Enumeration" (FMI 2 names).
    causality, variability, initial : as in FMI (initial may be None).
    first_joint : 0-based joint of the first element (0 for scalars).
    count : number of elements (1, or n for an FMI 3 per-joint array).
    per_joint : the signal or parameter has one value per joint.
    start : start value(s) as a tuple (empty: no start value).
    unit, declared_type, description : as in FMI.
    """

    name: str
    base: str
    vr: int
    type: str
    causality: str
    variability: str
    initial: str | None
    first_joint: int
    count: int
    per_joint: bool
    start: tuple
    unit: str
    declared_type: str | None
    description: str


def param_descriptions() -> dict[str, str]:
    """Description of every SensorParams field, from its numpy-style docstring."""
    doc = SensorParams.__doc__ or ""
    out: dict[str, str] = {}
    lines = doc.splitlines()
    current = None
    buf: list[str] = []
    in_params = False
    for line in lines:
        stripped = line.strip()
        if stripped == "Parameters":
            in_params = True
            continue
        if not in_params or set(stripped) == {"-"}:
            continue
        m = re.match(r"^    (\w+) : ", line)
        if m:
            if current:
                out[current] = " ".join(buf)
            current = m.group(1)
            buf = []
        elif current and stripped:
            buf.append(stripped)
    if current:
        out[current] = " ".join(buf)
    return out


def _param_type(name: str) -> str:
    for f in dataclasses.fields(SensorParams):
        if f.name == name:
            return {"int": "Integer", "bool": "Boolean"}.get(f.type, "Real")
    raise KeyError(name)


def build_variables(n_joints: int, fmi_version: str,
                    defaults: SensorParams | None = None,
                    integer_enum_copies: bool = False) -> list[Variable]:
    """Every variable of an FMU for ``n_joints`` joints and FMI ``"2"`` or ``"3"``.

    Parameters
    ----------
    n_joints : int
        Joints the FMU is built for.
    fmi_version : {"2", "3"}
    defaults : SensorParams, optional
        Start values of the parameters (default ``SensorParams(n_joints)``).
    integer_enum_copies : bool
        Also declare an Integer (FMI 3: Int32) output ``<name>_code`` beside each
        enumeration output (``joint_state_code``, ``adapt_state_code``) carrying the same
        code, for importers that drop enumeration variables (libcosim, ecos).

    Notes
    -----
    ``n_joints`` is not a parameter: the FMU's arrays are sized for it when it is built,
    so it is a constant output (``causality="output" variability="constant"``) that
    tools read and cannot set. Every other ``SensorParams`` field is a parameter.
    """
    if fmi_version not in ("2", "3"):
        raise ValueError(f"fmi_version: must be '2' or '3', got {fmi_version!r}")
    p = defaults if defaults is not None else SensorParams(n_joints=n_joints)
    if p.n_joints != n_joints:
        raise ValueError("defaults: n_joints differs from the FMU's")
    arrays = fmi_version == "3"
    n = n_joints
    out: list[Variable] = []

    def add(base, typ, per_joint, causality, variability, initial, starts, unit, declared,
            desc):
        if per_joint and not arrays:
            for j in range(n):
                out.append(Variable(
                    name=f"{base}[{j + 1}]", base=base, vr=len(out), type=typ,
                    causality=causality, variability=variability, initial=initial,
                    first_joint=j, count=1, per_joint=True,
                    start=(starts[j],) if starts else (), unit=unit,
                    declared_type=declared, description=f"{desc} (joint {j + 1})"))
        else:
            count = n if per_joint else 1
            out.append(Variable(
                name=base, base=base, vr=len(out), type=typ, causality=causality,
                variability=variability, initial=initial, first_joint=0, count=count,
                per_joint=per_joint, start=tuple(starts) if starts else (), unit=unit,
                declared_type=declared, description=desc))

    add("time", "Real", False, "independent", "continuous", None, (), "s", None,
        "simulation time")
    for sig in INPUTS:
        typ = FMI_TYPES[sig.kind]
        zero = bool(sig.default) if typ == "Boolean" else float(sig.default)
        # the currents are continuous-time signals the FMU samples at the communication
        # points (fmpy 0.3.32 cannot feed array inputs declared discrete); a scalar input
        # is a mode held between changes (supervision_scale: 1, 0 or a scale per move):
        # discrete (fmpy 0.3.32 cannot feed FMI 3 arrays and a scalar of one type as
        # continuous inputs together)
        variability = "continuous" if typ == "Real" and sig.per_joint else "discrete"
        add(sig.name, typ, sig.per_joint, "input", variability, None,
            [zero] * sig.size(n), sig.unit, sig.enum, sig.description)
    for sig in FMU_OUTPUTS:
        add(sig.name, FMI_TYPES[sig.kind], sig.per_joint, "output", "discrete", "calculated",
            (), sig.unit, sig.enum, sig.description)
    if integer_enum_copies:
        for sig in FMU_OUTPUTS:
            if sig.kind == "enum":
                add(f"{sig.name}{ENUM_COPY_SUFFIX}", "Integer", sig.per_joint, "output",
                    "discrete", "calculated", (), "", None,
                    f"{sig.description}: the integer code of {sig.name} ({sig.enum} items)")
    descriptions = param_descriptions()
    for f in dataclasses.fields(SensorParams):
        name = f.name
        value = getattr(p, name)
        pj = name in PER_JOINT_FIELDS
        typ = _param_type(name)
        starts = list(value) if pj else [value] * 1
        desc = descriptions.get(name, name)
        if name == "n_joints":
            desc += (f" A constant: this FMU is built for {n} joints (vcs build-fmu "
                     f"--joints).")
            add(name, typ, False, "output", "constant", "exact", [n], "", None, desc)
            continue
        add(name, typ, pj, "parameter", "fixed", "exact", starts, PARAM_UNITS[name], None,
            desc)
    return out


def check_units_cover_params() -> None:
    """Raise if a SensorParams field has no unit entry (a new field was added)."""
    names = [f.name for f in dataclasses.fields(SensorParams)]
    missing = [n for n in names if n not in PARAM_UNITS]
    if missing:
        raise KeyError(f"{missing[0]}: SensorParams field without a unit in "
                       "fmu_build.variables.PARAM_UNITS")
