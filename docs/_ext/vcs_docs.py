"""Pages of the vcs-fmu site that are made from the code, so they cannot drift from it.

- The API reference: one page per module of ``vcs_fmu``, ``fmu_build`` and
  ``drake_plant`` (``api/<module>.rst``, written when the build starts), each
  documenting the names in the module's ``__all__``.
- ``{scenario-keys}``: a table per scenario section, from the dataclasses of
  :mod:`drake_plant.scenario` (key, kind, type, default).
- ``{campaign-keys}``: the keys of a campaign file, from
  :mod:`drake_plant.evaluation.campaign_file`.
- ``{sensor-keys}``: the ``[sensor]`` keys, from :class:`vcs_fmu.SensorParams`.
- ``{json-schema} PATH``: a JSON Schema of the package as a table of its
  properties, followed by the schema itself.

It also reads the docstrings as they are written: ``.. pydrake_system::`` blocks
(Drake's convention, without Drake's own Sphinx extension) become a block diagram,
and ``|x|`` (an absolute value) is text, not a reStructuredText substitution.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import json
import pkgutil
import re
import typing
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import Directive, directives

#: The packages whose modules make the API reference.
API_PACKAGES = ("vcs_fmu", "fmu_build", "drake_plant", "vcs_cli")
#: Folder (inside the documentation's source folder) of the generated API pages.
API_DIR = "api"


# -- the API reference ----------------------------------------------------------------------
def api_modules() -> list[str]:
    """Every module and subpackage of :data:`API_PACKAGES`, packages first, by name."""
    names = []
    for pkg in API_PACKAGES:
        mod = importlib.import_module(pkg)
        names.append(pkg)
        names += [m.name for m in pkgutil.walk_packages(mod.__path__, pkg + ".")
                  if not m.name.endswith(".__main__")]     # runs the command on import
    return names


def _first_line(module: str) -> str:
    doc = importlib.import_module(module).__doc__ or ""
    return doc.strip().splitlines()[0].rstrip(".") if doc.strip() else ""


def defined_here(module, name: str) -> bool:
    """Whether ``module.name`` is defined in ``module`` (not a class or function imported)."""
    obj = getattr(module, name)
    if inspect.isclass(obj) or inspect.isfunction(obj) or inspect.ismodule(obj):
        return getattr(obj, "__module__", getattr(obj, "__name__", "")) == module.__name__
    return True


def external_origin(module, name: str) -> str | None:
    """``package.module.Name`` of a class or function ``module`` exports from another library."""
    obj = getattr(module, name)
    if not (inspect.isclass(obj) or inspect.isfunction(obj)):
        return None
    origin = getattr(obj, "__module__", "") or ""
    if origin.split(".")[0] in API_PACKAGES:
        return None
    return f"{origin}.{obj.__qualname__}"


def _module_page(module: str) -> str:
    mod = importlib.import_module(module)
    title = f"``{module}``"
    lines = [title, "=" * len(title), "", f".. automodule:: {module}"]
    exported = list(getattr(mod, "__all__", []))
    own = [n for n in exported if defined_here(mod, n)]
    foreign = [f"``{external_origin(mod, n)}``" for n in exported if external_origin(mod, n)]
    if foreign:
        lines[3:3] = [f"Also exports, from other libraries: {', '.join(foreign)}.", ""]
    lines += ["   :no-members:", ""]
    for n in own:                           # one by one, in __all__ order (data included,
        obj = getattr(mod, n)               # which autodoc skips when it has no docstring)
        kind = ("autoexception" if inspect.isclass(obj) and issubclass(obj, BaseException)
                else "autoclass" if inspect.isclass(obj)
                else "autofunction" if callable(obj) else "autodata")
        lines += [f".. {kind}:: {module}.{n}", ""]
    if hasattr(mod, "__path__"):            # a package: the modules and the re-exports
        again = [n for n in exported if n not in own]
        if again:
            lines += ["Names it exports, documented where they are defined:", ""]
            for n in (n for n in again if not external_origin(mod, n)):
                target = f"{getattr(mod, n).__module__}.{getattr(mod, n).__qualname__}"
                lines.append(f"- :py:obj:`{module}.{n} <{target}>`")
            lines.append("")
        children = [m for m in api_modules()
                    if m.startswith(module + ".") and "." not in m[len(module) + 1:]]
        lines += [".. toctree::", "   :maxdepth: 1", ""]
        lines += [f"   {m}" for m in children]
    return "\n".join(lines) + "\n"


def write_api_pages(app) -> None:
    """Write ``api/<module>.rst`` for every module and ``api/index.rst`` (build start)."""
    out = Path(app.srcdir) / API_DIR
    out.mkdir(exist_ok=True)
    wanted = {}
    for module in api_modules():
        wanted[f"{module}.rst"] = _module_page(module)
    index = ["API reference", "=============", "",
             "Every public name (a module's ``__all__``) of the three packages: the sensor",
             "(``vcs_fmu``), the FMU builder (``fmu_build``) and the Drake testbed",
             "(``drake_plant``). The docstrings follow numpydoc; units are in the names or",
             "the text.", "", ".. toctree::", "   :maxdepth: 2", ""]
    index += [f"   {pkg}" for pkg in API_PACKAGES]
    wanted["index.rst"] = "\n".join(index) + "\n"
    for name, text in wanted.items():       # rewrite only what changed (incremental builds)
        path = out / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
    for stale in out.glob("*.rst"):
        if stale.name not in wanted:
            stale.unlink()


# -- key tables -----------------------------------------------------------------------------
def _type_text(tp) -> str:
    if isinstance(tp, str):
        return tp
    text = typing.formatannotation(tp) if hasattr(typing, "formatannotation") else None
    return text or getattr(tp, "__name__", str(tp)).replace("typing.", "")


def _default_text(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        return "(none)" if f.default is None else repr(f.default)
    if f.default_factory is not dataclasses.MISSING:
        return repr(f.default_factory())
    return "required"


def _table(header: list[str], rows: list[list[str]], widths: list[int] | None = None):
    table = nodes.table(classes=["vcs-keys"])
    group = nodes.tgroup(cols=len(header))
    table += group
    for w in widths or [1] * len(header):
        group += nodes.colspec(colwidth=w)
    head = nodes.thead()
    group += head
    head += _row(header)
    body = nodes.tbody()
    group += body
    for r in rows:
        body += _row(r)
    return table


def _row(cells: list[str]):
    row = nodes.row()
    for i, text in enumerate(cells):
        entry = nodes.entry()
        para = nodes.paragraph()
        para += nodes.literal(text=text) if i == 0 else nodes.Text(text)
        entry += para
        row += entry
    return row


def _section(title: str, ident: str, intro: str, table) -> nodes.section:
    sec = nodes.section(ids=[ident], names=[nodes.fully_normalize_name(title)])
    sec += nodes.title(text=title)
    if intro:
        sec += nodes.paragraph(text=intro)
    sec += table
    return sec


def _doc_summary(cls) -> str:
    return (cls.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ").replace("``", "")


def scenario_sections() -> list[tuple[str, type]]:
    """(table name as written in a file, dataclass) of every scenario table."""
    from drake_plant import scenario as sc

    tables = [(f"[{name}]", cls) for name, cls in sc.SECTIONS.items()]
    where = [n for n, _ in tables].index("[program]") + 1
    tables.insert(where, ("[[program.moves]]", sc.Move))
    tables.insert(where + 1, ("[[obstacles]]", sc.Obstacle))
    tables.insert(where + 2, ("[[obstacles]] support = {...}", sc.Support))
    return tables


def _field_rows(cls) -> list[list[str]]:
    hints = typing.get_type_hints(cls)
    return [[f.name, f.metadata.get("kind", ""), _type_text(hints.get(f.name, f.type)),
             _default_text(f)] for f in dataclasses.fields(cls)]


class ScenarioKeys(Directive):
    """Every key of a scenario file, one table per section, from the dataclasses."""

    def run(self):
        out = []
        for table_name, cls in scenario_sections():
            ident = "scenario-" + nodes.make_id(table_name)
            out.append(_section(table_name, ident, _doc_summary(cls),
                                _table(["key", "kind", "type", "default"], _field_rows(cls),
                                       [3, 1, 4, 3])))
        return out


class SensorKeys(Directive):
    """The ``[sensor]`` keys: the fields of SensorParams with their defaults."""

    def run(self):
        from vcs_fmu.params import SensorParams

        rows = [[f.name, _default_text(f)] for f in dataclasses.fields(SensorParams)
                if f.name not in ("n_joints", "dt")]
        return [_table(["key", "default"], rows, [1, 1])]


#: A campaign-file key held under another field name once loaded.
_CAMPAIGN_FIELD = {"scenario": "scenario_path"}
#: What each table of a campaign file is.
_CAMPAIGN_INTRO = {
    "[campaign]": "The campaign: its base scenario, the detectors it scores and how cases are "
                  "drawn.",
    "[[factors]]": "One entry per varied scenario key: values (a grid, or a choice) or a range "
                   "(random and sobol).",
    "[observer]": "Settings of the generalized-momentum observer baseline (optional; "
                  "drake_plant.evaluation.detectors).",
}


def campaign_tables() -> list[tuple[str, list[str], type | None]]:
    """(table name, its keys, the dataclass that holds them) of a campaign file."""
    from drake_plant.evaluation import campaign_file as cf

    return [("[campaign]", sorted(cf._CAMPAIGN_KEYS), cf.Campaign),
            ("[[factors]]", sorted(cf._FACTOR_KEYS), cf.Factor),
            ("[observer]", sorted(cf._OBSERVER_KEYS), None)]


class CampaignKeys(Directive):
    """The keys of a campaign file, with the type the loaded campaign holds them as."""

    def run(self):
        out = []
        for table_name, keys, cls in campaign_tables():
            hints = typing.get_type_hints(cls) if cls else {}
            rows = []
            for k in keys:
                held = _CAMPAIGN_FIELD.get(k, k)
                if held in hints:
                    rows.append([k, _type_text(hints[held]) + (
                        f" (field {held})" if held != k else "")])
                else:
                    rows.append([k, "dict entry: a number, or one per joint"])
            out.append(_section(table_name, "campaign-" + nodes.make_id(table_name),
                                _CAMPAIGN_INTRO[table_name],
                                _table(["key", "type when loaded"], rows, [1, 2])))
        return out


# -- JSON Schemas ---------------------------------------------------------------------------
def _schema_rows(schema: dict, prefix: str = "") -> list[list[str]]:
    rows = []
    required = set(schema.get("required", []))
    for name, prop in schema.get("properties", {}).items():
        kind = prop.get("type", "")
        kind = " or ".join(kind) if isinstance(kind, list) else kind
        if "enum" in prop:
            kind += " (" + ", ".join(json.dumps(v) for v in prop["enum"]) + ")"
        need = "required" if name in required else "optional"
        rows.append([prefix + name, kind, need, prop.get("description", "")])
        if prop.get("type") == "object" or "properties" in prop:
            rows += _schema_rows(prop, prefix + name + ".")
        items = prop.get("items")
        if isinstance(items, dict) and "properties" in items:
            rows += _schema_rows(items, prefix + name + "[].")
    return rows


class JsonSchema(Directive):
    """A JSON Schema file (path relative to the checkout) as a table, then in full."""

    required_arguments = 1
    option_spec = {"no-source": directives.flag}

    def run(self):
        root = Path(self.state.document.settings.env.srcdir).parent
        path = root / self.arguments[0]
        self.state.document.settings.env.note_dependency(str(path))
        schema = json.loads(path.read_text())
        out = []
        if schema.get("description"):
            out.append(nodes.paragraph(text=schema["description"]))
        out.append(_table(["field", "type", "", "meaning"], _schema_rows(schema),
                          [3, 2, 1, 6]))
        if "no-source" not in self.options:
            text = json.dumps(schema, indent=2)
            block = nodes.literal_block(text, text, language="json")
            out.append(nodes.paragraph(text=f"The schema ({self.arguments[0]}):"))
            out.append(block)
        return out


# -- docstrings as written ------------------------------------------------------------------
class PydrakeSystem(Directive):
    """Drake's ``.. pydrake_system::`` block (name, input_ports, output_ports) as a diagram."""

    has_content = True

    def run(self):
        name, ports, current = "", {"input_ports": [], "output_ports": []}, None
        for line in self.content:
            text = line.strip()
            if text.startswith("name:"):
                name = text[len("name:"):].strip()
            elif text.rstrip(":") in ports:
                current = text.rstrip(":")
            elif text.startswith("- ") and current:
                ports[current].append(text[2:].strip())
        ins, outs = ports["input_ports"], ports["output_ports"]
        left = max((len(p) for p in ins), default=0)
        width = max(len(name), 8) + 4
        rows = max(len(ins), len(outs), 1)
        lines = [" " * (left + 4) + "+" + "-" * width + "+"]
        for i in range(rows):
            a = ins[i] if i < len(ins) else ""
            b = outs[i] if i < len(outs) else ""
            label = name if i == (rows - 1) // 2 else ""
            lines.append(f"{a:>{left}} {'-->' if a else '   '}|{label:^{width}}|"
                         f"{'--> ' + b if b else ''}")
        lines.append(lines[0])
        text = "\n".join(lines)
        return [nodes.literal_block(text, text, classes=["pydrake-system"])]


#: ``|text|`` outside literals: an absolute value in the docstrings, not a substitution.
_ABS = re.compile(r"(?<![\\`|\w])\|(?=[^\s|])([^|`\n]*?[^\s|\\])\|(?![`|_\w])")


def escape_absolute_values(app, what, name, obj, options, lines) -> None:
    """Escape ``|x|`` in a docstring line (not in a table, a literal or a code block)."""
    in_code = False
    for i, line in enumerate(lines):
        stripped = line.strip()
        if stripped.endswith("::"):
            in_code = True
            continue
        if in_code and stripped and not line.startswith((" ", "\t")):
            in_code = False
        table_row = stripped.startswith("+-") or (
            stripped.startswith("| ") and stripped.endswith(" |"))
        if in_code or table_row or ">>>" in line:
            continue
        parts = re.split(r"(``.*?``|`[^`]*`)", line)
        lines[i] = "".join(p if p.startswith("`") else _ABS.sub(r"\\|\1\\|", p)
                           for p in parts)


def setup(app):
    app.connect("builder-inited", write_api_pages)
    app.connect("autodoc-process-docstring", escape_absolute_values)
    app.add_directive("pydrake_system", PydrakeSystem)
    app.add_directive("scenario-keys", ScenarioKeys)
    app.add_directive("sensor-keys", SensorKeys)
    app.add_directive("campaign-keys", CampaignKeys)
    app.add_directive("json-schema", JsonSchema)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
