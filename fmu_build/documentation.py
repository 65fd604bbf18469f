"""The FMU's ``documentation/index.html``, generated from the variables it is built with.

Every input and output comes from :mod:`vcs_fmu.signals` (through the same
:func:`fmu_build.variables.build_variables` list the model description is written
from), every parameter from :class:`vcs_fmu.SensorParams` (units, descriptions, the
start values of this build), so the page cannot omit a variable the FMU has. It also
states the sample-period rule and gives a minimal fmpy call and a minimal
``fmusim``-style command line for this FMU's FMI version and joints.
"""

from __future__ import annotations

import dataclasses
import html

from fmu_build.variables import ENUMERATIONS, Variable
from vcs_fmu.signals import FMU_OUTPUTS, INPUTS

__all__ = [
    "SAMPLE_PERIOD_RULE",
    "documentation_html",
]

#: What ``doStep`` does with a step, in the words of the page and the guide.
SAMPLE_PERIOD_RULE = (
    "The sensor samples every dt (the parameter dt; FMI 3 declares it as "
    "fixedInternalStepSize), at start + k dt. doStep(t, h) accepts any step h > 0 from the "
    "time the FMU reached (t must be that time; setFMUState returns to a saved one, and a "
    "step never passes the experiment's stop time) and runs every sample whose time lies in "
    "[t, t + h), within 1e-6 dt, with the inputs set before the call held. A step that is a "
    "whole multiple of dt on the sample grid runs h / dt samples; a shorter or off-grid step "
    "runs the samples it covers, maybe none, and the clock carries the rest of the sample "
    "period to the next step. The outputs after a step are those of its last sample "
    "(sample-and-hold, no direct feedthrough); before the first sample those of a reset "
    "sensor (coll_bias = coll_bias0, threshold = alpha coll_bias0, the rest 0). With "
    "communication points every dt, output row k + 1 is sample k of the Python reference.")


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _start(v: Variable) -> str:
    if not v.start:
        return ""
    values = [_fmt(s) for s in v.start]
    if len(set(values)) == 1:
        return values[0] + (f" (each of {len(values)})" if len(values) > 1 else "")
    return ", ".join(values)


def _rows(variables: list[Variable], fmi_version: str, n_joints: int) -> dict[str, tuple]:
    """One row per signal or parameter, by name (FMI 2 scalars grouped)."""
    rows = {}
    for v in variables:
        if v.base in rows:
            continue
        group = [w for w in variables if w.base == v.base]
        starts = tuple(s for w in group for s in w.start)
        if v.per_joint:
            name = (f"{v.base}[1] ... {v.base}[{n_joints}]" if fmi_version == "2" and
                    n_joints > 1 else f"{v.base}[1]" if fmi_version == "2" else
                    f"{v.base} (array of {n_joints})")
        else:
            name = v.base
        desc = v.description.removesuffix(" (joint 1)")
        kind = v.declared_type or v.type
        rows[v.base] = (name, kind, v.unit, _start(dataclasses.replace(v, start=starts)), desc)
    return rows


def _table(rows: list[tuple], header: tuple[str, ...]) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in header)
    body = "\n".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in row) + "</tr>"
                     for row in rows)
    return f"<table>\n<tr>{head}</tr>\n{body}\n</table>"


#: The arrays the examples fill the per-joint inputs from (the others get their defaults).
_EXAMPLE_ARRAYS = {"measured_current": "measured", "model_current": "model"}


def _column_type(kind: str) -> str:
    return "bool" if kind == "bool" else "float"


def _default(sig) -> str:
    return repr(bool(sig.default)) if sig.kind == "bool" else repr(float(sig.default))


def _fmpy_example(file_name: str, fmi_version: str, n_joints: int, dt: float) -> str:
    """A minimal fmpy call: one column per input (from :data:`vcs_fmu.signals.INPUTS`)."""
    columns, fill = ['("time", float)'], []
    for sig in INPUTS:
        typ = _column_type(sig.kind)
        source = _EXAMPLE_ARRAYS.get(sig.name)
        if sig.per_joint and fmi_version == "2":
            columns.append(f'*[(f"{sig.name}[{{j}}]", {typ}) for j in range(1, {n_joints + 1})]')
            value = f"{source}[:, j]" if source else _default(sig)
            fill.append(f"for j in range({n_joints}):\n"
                        f'    signals[f"{sig.name}[{{j + 1}}]"] = {value}')
        elif sig.per_joint:
            columns.append(f'("{sig.name}", {typ}, ({n_joints},))')
            fill.append(f'signals["{sig.name}"] = {source or _default(sig)}')
        else:
            columns.append(f'("{sig.name}", {typ})')
            fill.append(f'signals["{sig.name}"] = {_default(sig)}')
    collision = "collision[1]" if fmi_version == "2" else "collision"
    names = ",\n         ".join(columns)
    body = "\n".join(fill)
    return (
        "import numpy as np\n"
        "from fmpy import simulate_fmu\n\n"
        f"# measured, model: currents in A, shape (T, {n_joints}), one row every dt = {dt!r} s\n"
        f"names = [{names}]\n"
        "signals = np.zeros(len(measured), dtype=names)\n"
        f'signals["time"] = np.arange(len(measured)) * {dt!r}\n'
        f"{body}\n"
        f'result = simulate_fmu("{file_name}", input=signals,\n'
        f"                      output_interval={dt!r}, stop_time=len(measured) * {dt!r},\n"
        f'                      output=["collision_any", "{collision}", "adapt_state"])\n'
        "# output_interval = dt: a communication point every sample (fmpy takes no\n"
        "# step_size for co-simulation; without output_interval it picks its own)")


def _fmusim_example(file_name: str, fmi_version: str, n_joints: int, dt: float) -> str:
    """A minimal fmusim command line and the header of its input file."""
    if fmi_version == "2":
        header = ["time"]
        for sig in INPUTS:
            header += ([f"{sig.name}[{j}]" for j in range(1, n_joints + 1)] if sig.per_joint
                       else [sig.name])
        csv = f"# inputs.csv: a header row, then one row per sample\n{','.join(header)}\n"
    else:
        csv = ("# inputs.csv: a time column, then one column per input variable, named as in\n"
               f"# the model description ({', '.join(s.name for s in INPUTS)})\n")
    return (f"{csv}fmusim --interface-type cs --output-interval {dt!r} --stop-time 10 \\\n"
            f"       --input-file inputs.csv --output-file result.csv {file_name}")


def documentation_html(variables: list[Variable], n_joints: int, fmi_version: str, dt: float,
                       description: str, integer_enum_copies: bool = False,
                       file_name: str = "VirtualCollisionSensor.fmu") -> str:
    """The FMU's ``documentation/index.html``.

    Parameters
    ----------
    variables : list of Variable
        The FMU's variables (:func:`fmu_build.variables.build_variables`).
    n_joints, fmi_version : the FMU's joints and FMI version ("2" or "3").
    dt : float
        The sample period the FMU is built with (its ``dt`` start value), in s.
    description : str
        The model description's description.
    integer_enum_copies : bool
        The FMU has Integer copies of its enumeration outputs.
    file_name : str
        The file name the examples use.
    """
    inputs = {s.name for s in INPUTS}
    outputs = {s.name for s in FMU_OUTPUTS}
    header = ("variable", "type", "unit", "start", "description")
    by_name = _rows(variables, fmi_version, n_joints)
    missing = sorted((inputs | outputs | {"n_joints"}) - set(by_name))
    if missing:
        raise ValueError(f"variables: no FMU variable for {', '.join(missing)}")
    input_rows = [by_name[s.name] for s in INPUTS]
    output_rows = [r for name, r in by_name.items()
                   if name in outputs or (integer_enum_copies and name.endswith("_code"))]
    params = [v for v in variables if v.causality == "parameter"]
    param_rows = [by_name[name] for name in dict.fromkeys(v.base for v in params)]
    constant = by_name["n_joints"]
    enums = "\n".join(
        f"<h3>{_e(name)}</h3>\n" + _table([(item, value, desc) for item, value, desc in items],
                                          ("item", "value", "description"))
        for name, items in ENUMERATIONS.items())
    naming = ("FMI 2 has scalars: a per-joint signal or parameter is name[1] ... name[n]."
              if fmi_version == "2" else
              f"FMI 3 has arrays: a per-joint signal or parameter is one array of {n_joints}.")
    copies = ("<p>joint_state_code and adapt_state_code are Integer copies of the "
              "enumeration outputs, for importers that drop enumerations.</p>"
              if integer_enum_copies else "")
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>VirtualCollisionSensor</title>
<style>body{{font-family:sans-serif;max-width:60em}}td,th{{border:1px solid #ccc;
padding:2px 6px;vertical-align:top}}table{{border-collapse:collapse}}
pre{{background:#f4f4f4;padding:6px}}</style></head>
<body>
<h1>Virtual collision sensor (FMI {fmi_version}.0 co-simulation, {n_joints} joints)</h1>
<p>{_e(description)}</p>
<p>{_e(naming)} n_joints is a constant ({n_joints}): the FMU's arrays are sized for it
when it is instantiated, from resources/vcs_variables.txt, which must be the table the model
description was built with.</p>
<h2>Sample period and communication steps</h2>
<p>{_e(SAMPLE_PERIOD_RULE)}</p>
<h2>Inputs</h2>
{_table(input_rows, header)}
<h2>Outputs</h2>
{_table(output_rows, header)}
{copies}
<h3>Constant</h3>
{_table([constant], header)}
<h2>Enumerations</h2>
{enums}
<h2>Parameters</h2>
<p>Every field of vcs_fmu.SensorParams but n_joints, variability fixed: set them before the
end of initialization; invalid values fail exitInitializationMode with a message naming the
parameter. The start values are those of this build.</p>
{_table(param_rows, header)}
<h2>fmpy</h2>
<pre>{_e(_fmpy_example(file_name, fmi_version, n_joints, dt))}</pre>
<h2>fmusim</h2>
<pre>{_e(_fmusim_example(file_name, fmi_version, n_joints, dt))}</pre>
</body></html>
"""
