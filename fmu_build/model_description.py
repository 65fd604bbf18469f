"""Write ``modelDescription.xml``, ``buildDescription.xml`` and ``vcs_variables.txt``.

The model description and the variable table the binary reads at instantiation
(``resources/vcs_variables.txt``) come from the same list of
:class:`fmu_build.variables.Variable`, so they agree on every value reference by
construction; the binary is the same for every number of joints.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
import xml.etree.ElementTree as ET
from importlib import metadata

from fmu_build.native_binary import FMU_IDENTIFIER, FMU_MODEL_SOURCES
from fmu_build.variables import ENUMERATIONS, UNIT_DEFINITIONS, Variable
from vcs_fmu.native import CORE_SOURCES

__all__ = [
    "C_SOURCES",
    "DESCRIPTION",
    "GENERATION_TOOL",
    "LOG_CATEGORIES",
    "MODEL_IDENTIFIER",
    "MODEL_NAME",
    "build_description_fmi3",
    "instantiation_token",
    "model_description_fmi2",
    "model_description_fmi3",
    "table_digest",
    "variables_table",
    "variables_table_body",
]

MODEL_NAME = "VirtualCollisionSensor"
MODEL_IDENTIFIER = FMU_IDENTIFIER
DESCRIPTION = ("Virtual collision sensor for industrial robots (Indri, Trapani, Lazzero, "
               "Sensors 2017, 17, 1148): detects collisions from the measured motor currents "
               "and the currents of the controller's internal dynamic model.")


def _package_version() -> str:
    try:
        return metadata.version("vcs-fmu")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


#: ``generationTool`` of the model description: the package and its version.
GENERATION_TOOL = f"vcs-fmu {_package_version()} (fmu_build)"

#: Log categories (FMI LogCategories) the C model uses.
LOG_CATEGORIES = (
    ("logEvents", "collision onsets and phases of the sensitivity adaptation"),
    ("logStatusWarning", "warnings, e.g. NaN or infinite input currents (always on)"),
    ("logStatusError", "errors: invalid parameters, calls out of order (always on)"),
    ("logCalls", "initialization calls"),
)

#: C sources of an FMU, in the order they are listed.
#: Every C source of the FMU: the core (``vcs_fmu/csrc``), the model and the FMI wrappers.
C_SOURCES = (*CORE_SOURCES, *FMU_MODEL_SOURCES)


def table_digest(body: str) -> int:
    """FNV-1a (64 bits) of the variable table after its token line (its UTF-8 bytes).

    The binary computes the same at instantiation (``vcs_variables_file.c``) and compares
    its low 48 bits with the token's last group: a table changed after the build (one
    joint more, a start value) no longer matches the model description and is refused.
    """
    h = 0xCBF29CE484222325
    for byte in body.encode():
        h = ((h ^ byte) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def instantiation_token(fmi_version: str, variables: list[Variable], sources: bytes,
                        table_body: str) -> str:
    """A GUID-shaped token from everything that defines the binary's interface; its last
    group is the low 48 bits of :func:`table_digest` of the variable table's body."""
    h = hashlib.sha256()
    h.update(fmi_version.encode())
    for v in variables:
        h.update(repr(dataclasses.astuple(v)).encode())
    h.update(sources)
    d = h.hexdigest()
    tail = table_digest(table_body) & 0xFFFFFFFFFFFF
    return "{" + f"{d[0:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{tail:012x}" + "}"


def _fmt(value, typ: str) -> str:
    if typ == "Boolean":
        return "true" if value else "false"
    if typ in ("Integer", "Enumeration"):
        return str(int(value))
    return repr(float(value))


def _fmi3_type(v: Variable) -> str:
    return {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean",
            "Enumeration": "Enumeration"}[v.type]


def _xml_to_string(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def _units(parent: ET.Element, variables: list[Variable]) -> None:
    used = sorted({v.unit for v in variables if v.unit})
    if not used:
        return
    ud = ET.SubElement(parent, "UnitDefinitions")
    for name in used:
        u = ET.SubElement(ud, "Unit", name=name)
        ET.SubElement(u, "BaseUnit", {k: str(e) for k, e in UNIT_DEFINITIONS[name].items()})


def _log_categories(parent: ET.Element) -> None:
    lc = ET.SubElement(parent, "LogCategories")
    for name, desc in LOG_CATEGORIES:
        ET.SubElement(lc, "Category", name=name, description=desc)


def _default_experiment(parent: ET.Element, dt: float) -> None:
    ET.SubElement(parent, "DefaultExperiment", startTime="0.0", stopTime="10.0",
                  stepSize=repr(float(dt)))


def model_description_fmi2(variables: list[Variable], token: str, dt: float) -> bytes:
    """``modelDescription.xml`` for FMI 2.0 co-simulation."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": MODEL_NAME, "guid": token,
        "description": DESCRIPTION, "generationTool": GENERATION_TOOL,
        "generationDateAndTime": _now(), "variableNamingConvention": "structured",
        "numberOfEventIndicators": "0",
    })
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": MODEL_IDENTIFIER,
        # any step > 0: doStep runs the samples of the dt clock the step covers
        "canHandleVariableCommunicationStepSize": "true",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
    })
    sf = ET.SubElement(cs, "SourceFiles")
    for name in C_SOURCES:
        ET.SubElement(sf, "File", name=name)
    _units(root, variables)
    td = ET.SubElement(root, "TypeDefinitions")
    for name, items in ENUMERATIONS.items():
        st = ET.SubElement(td, "SimpleType", name=name)
        en = ET.SubElement(st, "Enumeration")
        for item, value, desc in items:
            ET.SubElement(en, "Item", name=item, value=str(value), description=desc)
    _log_categories(root)
    _default_experiment(root, dt)
    mv = ET.SubElement(root, "ModelVariables")
    index = {}
    for i, v in enumerate(variables, start=1):
        index[v.vr] = i
        attrs = {"name": v.name, "valueReference": str(v.vr), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.initial:
            attrs["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        tattrs = {}
        if v.declared_type:
            tattrs["declaredType"] = v.declared_type
        if v.unit and v.type == "Real":
            tattrs["unit"] = v.unit
        if v.start:
            tattrs["start"] = _fmt(v.start[0], v.type)
        ET.SubElement(sv, v.type, tattrs)
    ms = ET.SubElement(root, "ModelStructure")
    outputs = [v for v in variables if v.causality == "output"]
    oe = ET.SubElement(ms, "Outputs")
    for v in outputs:
        # sample-and-hold: no output depends directly on an input
        ET.SubElement(oe, "Unknown", index=str(index[v.vr]), dependencies="")
    ie = ET.SubElement(ms, "InitialUnknowns")
    params = " ".join(str(index[v.vr]) for v in _initial_knowns(variables))
    for v in _initial_unknowns(variables):
        ET.SubElement(ie, "Unknown", index=str(index[v.vr]), dependencies=params)
    return _xml_to_string(root)


def _initial_unknowns(variables: list[Variable]) -> list[Variable]:
    """Outputs computed in initialization (the constant ``n_joints`` is known before)."""
    return [v for v in variables if v.causality == "output" and v.initial == "calculated"]


def _initial_knowns(variables: list[Variable]) -> list[Variable]:
    """What an output's initial value depends on: the parameters, never an input.

    In initialization mode the outputs are those of a reset sensor, which follow the
    parameters (``threshold = alpha coll_bias0``, ``coll_bias = coll_bias0``); declared
    for every output (a superset is allowed), since no output has direct feedthrough.
    """
    return [v for v in variables if v.causality == "parameter"]


def model_description_fmi3(variables: list[Variable], token: str, dt: float) -> bytes:
    """``modelDescription.xml`` for FMI 3.0 co-simulation."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": MODEL_NAME, "instantiationToken": token,
        "description": DESCRIPTION, "generationTool": GENERATION_TOOL,
        "generationDateAndTime": _now(), "variableNamingConvention": "structured",
    })
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": MODEL_IDENTIFIER,
        # any step > 0: doStep runs the samples of the dt clock the step covers
        "canHandleVariableCommunicationStepSize": "true",
        "fixedInternalStepSize": repr(float(dt)),
        "canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
        "hasEventMode": "false", "providesIntermediateUpdate": "false",
    })
    _units(root, variables)
    td = ET.SubElement(root, "TypeDefinitions")
    for name, items in ENUMERATIONS.items():
        et = ET.SubElement(td, "EnumerationType", name=name)
        for item, value, desc in items:
            ET.SubElement(et, "Item", name=item, value=str(value), description=desc)
    _log_categories(root)
    _default_experiment(root, dt)
    mv = ET.SubElement(root, "ModelVariables")
    for v in variables:
        attrs = {"name": v.name, "valueReference": str(v.vr), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.declared_type:
            attrs["declaredType"] = v.declared_type
        if v.initial:
            attrs["initial"] = v.initial
        if v.unit and v.type == "Real":
            attrs["unit"] = v.unit
        if v.start:
            attrs["start"] = " ".join(_fmt(s, v.type) for s in v.start)
        el = ET.SubElement(mv, _fmi3_type(v), attrs)
        if v.per_joint:
            ET.SubElement(el, "Dimension", start=str(v.count))
    ms = ET.SubElement(root, "ModelStructure")
    outputs = [v for v in variables if v.causality == "output"]
    for v in outputs:
        ET.SubElement(ms, "Output", valueReference=str(v.vr), dependencies="")
    params = " ".join(str(v.vr) for v in _initial_knowns(variables))
    for v in _initial_unknowns(variables):
        ET.SubElement(ms, "InitialUnknown", valueReference=str(v.vr), dependencies=params)
    return _xml_to_string(root)


def build_description_fmi3() -> bytes:
    """``sources/buildDescription.xml`` (FMI 3), read by ``fmpy compile``."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=MODEL_IDENTIFIER)
    sfs = ET.SubElement(bc, "SourceFileSet", language="C99")
    for name in C_SOURCES:
        ET.SubElement(sfs, "SourceFile", name=name)
    return _xml_to_string(root)


def variables_table_body(variables: list[Variable], n_joints: int, buffer_capacity: int,
                         envelope_capacity: int = 0) -> str:
    """The variable table after its token line (see :func:`variables_table`)."""
    starts: list[float] = []
    rows = []
    for v in variables:
        if v.start and v.causality in ("input", "parameter"):
            first = len(starts)
            starts.extend(float(s) for s in v.start)
        else:
            first = -1
        rows.append(f"{v.vr} {v.base} {v.first_joint} {v.count} {first}")
    lines = [f"n_joints {n_joints}",
             f"buffer_capacity {buffer_capacity}", f"envelope_capacity {envelope_capacity}",
             f"variables {len(variables)}", *rows, f"starts {len(starts)}",
             *(repr(s) for s in starts), ""]
    return "\n".join(lines)


def variables_table(token: str, body: str) -> str:
    """``resources/vcs_variables.txt``: what the binary reads at instantiation (format in
    ``fmu_build/csrc/vcs_variables_file.c``): the token, then the body of
    :func:`variables_table_body`: the joints, the capacities, one row per value reference
    and the start values of the inputs and parameters."""
    return f"vcs-fmu-variables 1\ntoken {token}\n{body}"


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
