"""Pages of the vcs-fmu site that are made from the code, so they cannot drift from it.

- The API reference: one page per module of ``vcs_fmu``, ``fmu_build`` and
  ``drake_plant`` (``api/<module>.rst``, written when the build starts), each
  documenting the names in the module's ``__all__``.
- ``{scenario-keys}``: a table per scenario section, from the pydantic models of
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
import os
import pkgutil
import re
import sys
import tempfile
import typing
from pathlib import Path, PurePath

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


#: The modules a user calls (the rest is the packages' inside: the "internals" of the
#: API index), in the order the index lists them.
USER_MODULES = (
    "vcs_fmu", "vcs_fmu.params", "vcs_fmu.sensor", "vcs_fmu.ccore", "vcs_fmu.interface",
    "vcs_fmu.drake", "vcs_fmu.fmu_instance", "vcs_fmu.replay", "vcs_fmu.logs",
    "vcs_fmu.signals", "vcs_fmu.results", "vcs_fmu.testing.synthetic",
    "fmu_build.build",
    "drake_plant.simulate", "drake_plant.scenario", "drake_plant.testbed",
    "drake_plant.evaluation.campaign", "drake_plant.evaluation.campaign_file",
    "drake_plant.evaluation.evaluate",
    "vcs_cli",
)


#: Folders of the machine that builds the site: no page may show them.
_MACHINE_FOLDERS = tuple(sorted({str(Path(__file__).resolve().parents[2]), sys.prefix,
                                 sys.base_prefix, tempfile.gettempdir()}, key=len,
                                reverse=True))


def portable_path(path) -> str | None:
    """``path`` as a reader's machine would have it: inside the package (relative to the
    checkout), inside the environment (``<site-packages>/...``); None if neither."""
    text = str(path)
    checkout = str(Path(__file__).resolve().parents[2])
    if text.startswith(checkout + os.sep):
        return text[len(checkout) + 1:]
    if "site-packages" + os.sep in text:
        return "<site-packages>/" + text.split("site-packages" + os.sep, 1)[1]
    return None


def shows_machine_path(obj) -> bool:
    """Whether the ``repr`` of ``obj`` (a default value, a constant) names a folder of the
    building machine."""
    text = repr(obj)
    return any(folder in text for folder in _MACHINE_FOLDERS)


def describe_data(app, what, name, obj, options, lines) -> None:
    """A constant without a doc comment: not its type's docstring; a path: where it is."""
    if what not in ("data", "attribute"):
        return
    type_doc = (inspect.getdoc(type(obj)) or "").strip()
    text = [line.strip() for line in lines if line.strip()]
    if type_doc and text and text[0] == type_doc.splitlines()[0].strip():
        lines[:] = []
    if isinstance(obj, PurePath):
        shown = portable_path(obj)
        if shown:
            lines += ["", f"The path ``{shown}``."]


def _kind(obj) -> str:
    if inspect.isclass(obj):
        return "autoexception" if issubclass(obj, BaseException) else "autoclass"
    return "autofunction" if callable(obj) else "autodata"


def _summary_table(module: str, names: list[str], caption: str) -> list[str]:
    """An autosummary table (name, first line of its docstring) of ``names``."""
    if not names:
        return []
    lines = [caption, "-" * len(caption), "", ".. autosummary::", "   :nosignatures:", ""]
    lines += [f"   {n}" for n in names]
    return lines + [""]


def _module_table(modules: list[str]) -> list[str]:
    """A two-column table: a module (linked) and the first line of its docstring."""
    lines = [".. list-table::", "   :widths: 2 5", ""]
    for m in modules:
        lines += [f"   * - :mod:`{m}`", f"     - {_first_line(m) or ' '}"]
    return lines + [""]


def _module_page(module: str) -> str:
    """The page of one module: its docstring, summary tables, then every name."""
    mod = importlib.import_module(module)
    title = f"``{module}``"
    lines = [title, "=" * len(title), "", f".. automodule:: {module}", "   :no-members:", ""]
    exported = list(getattr(mod, "__all__", []))
    own = [n for n in exported if defined_here(mod, n)]
    foreign = [f"``{external_origin(mod, n)}``" for n in exported if external_origin(mod, n)]
    if foreign:
        lines += [f"Also exports, from other libraries: {', '.join(foreign)}.", ""]
    if module not in USER_MODULES:
        lines += [".. note::", "   An internal module: its names serve the project's own "
                  "modules and may change", "   between versions. The user-facing API is "
                  "listed in :doc:`index`.", ""]
    objs = {n: getattr(mod, n) for n in own}
    classes = [n for n in own if inspect.isclass(objs[n])
               and not issubclass(objs[n], BaseException)]
    functions = [n for n in own if not inspect.isclass(objs[n]) and callable(objs[n])]
    errors = [n for n in own if inspect.isclass(objs[n]) and issubclass(objs[n], BaseException)]
    data = [n for n in own if n not in classes + functions + errors]
    lines += _summary_table(module, classes, "Classes")
    lines += _summary_table(module, functions, "Functions")
    lines += _summary_table(module, errors, "Exceptions")
    lines += _summary_table(module, data, "Constants")
    if hasattr(mod, "__path__"):            # a package: the re-exports and the modules
        again = [n for n in exported if n not in own and not external_origin(mod, n)]
        if again:
            lines += ["Names it exports", "----------------", "",
                      "Documented where they are defined:", "",
                      ".. list-table::", "   :widths: 2 5", ""]
            for n in again:
                obj = getattr(mod, n)
                target = f"{obj.__module__}.{obj.__qualname__}"
                doc = (inspect.getdoc(obj) or "").strip().split("\n")[0]
                lines += [f"   * - :py:obj:`{module}.{n} <{target}>`",
                          f"     - {doc or ' '}"]
            lines.append("")
        children = [m for m in api_modules()
                    if m.startswith(module + ".") and "." not in m[len(module) + 1:]]
        if children:
            lines += ["Modules", "-------", ""] + _module_table(children)
    if own:
        lines += ["Reference", "---------", ""]
        for n in own:                       # one by one, in __all__ order (data included,
            lines += [f".. {_kind(objs[n])}:: {module}.{n}"]       # which autodoc skips
            if _kind(objs[n]) == "autodata" and shows_machine_path(objs[n]):
                lines.append("   :no-value:")
            lines.append("")
    return "\n".join(lines) + "\n"        # when it has no docstring)


def write_api_pages(app) -> None:
    """Write ``api/<module>.rst`` for every module and ``api/index.rst`` (build start)."""
    out = Path(app.srcdir) / API_DIR
    out.mkdir(exist_ok=True)
    wanted = {}
    modules = api_modules()
    for module in modules:
        wanted[f"{module}.rst"] = _module_page(module)
    index = ["API reference", "=============", "",
             "The Python API of the three packages: the sensor (``vcs_fmu``), the FMU",
             "builder (``fmu_build``) and the Drake testbed (``drake_plant``), and the",
             "command line's entry point (``vcs_cli``). Each module documents the names",
             "of its ``__all__``; docstrings follow numpydoc, units are in the names or",
             "the text. The examples of :doc:`../examples/index` call it as a user does.",
             "", "The user-facing API", "-------------------", ""]
    index += _module_table([m for m in USER_MODULES if m in modules])
    index += ["Internals", "---------", "",
              "The modules the user-facing ones are built from: documented for those",
              "who change the project; their names may change between versions.", ""]
    for pkg in API_PACKAGES:
        inside = [m for m in modules if (m == pkg or m.startswith(pkg + "."))
                  and m not in USER_MODULES]
        if inside:
            index += [f"``{pkg}``", "~" * (len(pkg) + 4), ""] + _module_table(inside)
    index += [".. toctree::", "   :hidden:", ""]
    index += [f"   {m}" for m in USER_MODULES if m in modules]
    index += [f"   {m}" for m in modules if m not in USER_MODULES]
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
    """(table name as written in a file, section model) of every scenario table."""
    from drake_plant import scenario as sc

    tables = [(f"[{name}]", cls) for name, cls in sc.SECTIONS.items()]
    where = [n for n, _ in tables].index("[program]") + 1
    tables.insert(where, ("[[program.moves]]", sc.Move))
    tables.insert(where + 1, ("[[obstacles]]", sc.Obstacle))
    tables.insert(where + 2, ("[[obstacles]] support = {...}", sc.Support))
    return tables


#: What a value of each kind of scenario key is.
_KIND_TYPE = {"float": "number", "int": "integer", "bool": "true or false", "str": "string",
              "vec": "number, or one per joint", "vec3": "three numbers",
              "names": "list of joint names", "list": "list", "table": "table"}


def _model_default_text(fi) -> str:
    if fi.is_required():
        return "required"
    value = fi.get_default(call_default_factory=True)
    return "(none)" if value is None else repr(value)


def key_description(fi) -> str:
    """What a scenario key means: its field's description (given to the key's JSON Schema)."""
    if fi.description:
        return " ".join(fi.description.split())
    for m in fi.metadata:
        schema = getattr(m, "json_schema", None)
        if isinstance(schema, dict) and schema.get("description"):
            return " ".join(schema["description"].split())
    return ""


def _field_rows(cls) -> list[list[str]]:
    """key, kind, type, default and meaning (the field's description) of every key of a
    section model."""
    from drake_plant.scenario import key_kind

    rows = []
    for name, fi in cls.model_fields.items():
        kind = key_kind(cls, name)
        if kind == "table" and name == "support":
            kind, text = "table", "table: [[obstacles]] support = {...}"
        elif name == "moves":
            kind, text = "list", "array of tables: [[program.moves]]"
        else:
            text = _KIND_TYPE[kind]
            enum = next((m.json_schema.get("enum") for m in fi.metadata
                         if hasattr(m, "json_schema") and isinstance(m.json_schema, dict)),
                        None)
            if enum:
                text = "one of " + ", ".join(repr(v) for v in enum)
        rows.append([name, kind, text, _model_default_text(fi), key_description(fi)])
    return rows


class ScenarioKeys(Directive):
    """Every key of a scenario file, one table per section, from the section models."""

    def run(self):
        out = []
        for table_name, cls in scenario_sections():
            ident = "scenario-" + nodes.make_id(table_name)
            out.append(_section(table_name, ident, _doc_summary(cls),
                                _table(["key", "kind", "type", "default", "meaning"],
                                       _field_rows(cls), [3, 1, 3, 2, 5])))
        return out


def sensor_meanings() -> dict[str, str]:
    """Each SensorParams field's description (its numpydoc Parameters entry), as text."""
    from numpydoc.docscrape import ClassDoc

    from vcs_fmu.params import SensorParams

    meanings = {}
    for param in ClassDoc(SensorParams, config={"show_class_members": False})["Parameters"]:
        text = " ".join(" ".join(param.desc).split()).replace("``", "").replace("`", "")
        for name in param.name.split(","):
            meanings[name.strip()] = text
    return meanings


class SensorKeys(Directive):
    """The ``[sensor]`` keys: the fields of SensorParams, their defaults and meanings."""

    def run(self):
        from vcs_fmu.params import SensorParams

        meanings = sensor_meanings()
        rows = [[f.name, _default_text(f), meanings.get(f.name, "")]
                for f in dataclasses.fields(SensorParams) if f.name not in ("n_joints", "dt")]
        return [_table(["key", "default", "meaning"], rows, [2, 1, 6])]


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
    """The keys of a campaign file: meaning and the type the loaded campaign holds them as."""

    def run(self):
        from drake_plant.evaluation.campaign_file import KEY_MEANINGS

        out = []
        for table_name, keys, cls in campaign_tables():
            hints = typing.get_type_hints(cls) if cls else {}
            rows = []
            for k in keys:
                held = _CAMPAIGN_FIELD.get(k, k)
                if held in hints:
                    kind = _type_text(hints[held]) + (f" (field {held})" if held != k else "")
                else:
                    kind = "a number, or one per joint"
                rows.append([k, KEY_MEANINGS.get(k, ""), kind])
            out.append(_section(table_name, "campaign-" + nodes.make_id(table_name),
                                _CAMPAIGN_INTRO[table_name],
                                _table(["key", "meaning", "type when loaded"], rows,
                                       [2, 5, 2])))
        return out


# -- JSON Schemas ---------------------------------------------------------------------------
def _schema_type(prop: dict, root: dict) -> str:
    """A property's type as a reader says it: its ``type``, or the types of its
    ``$ref`` / ``anyOf`` / ``oneOf``, with the allowed values of an ``enum``."""
    if "$ref" in prop and prop["$ref"].startswith("#/"):
        target = root
        for part in prop["$ref"][2:].split("/"):
            target = target.get(part, {})
        return _schema_type({**target, **{k: v for k, v in prop.items() if k != "$ref"}},
                            root)
    kind = prop.get("type", "")
    kind = " or ".join(kind) if isinstance(kind, list) else kind
    if not kind:
        alternatives = prop.get("anyOf") or prop.get("oneOf") or []
        kind = " or ".join(dict.fromkeys(filter(None, (_schema_type(a, root)
                                                       for a in alternatives))))
    if kind == "array" and isinstance(prop.get("items"), dict):
        inner = _schema_type(prop["items"], root)
        if inner and inner != "object":
            kind = f"array of {inner}"
    if "enum" in prop:
        kind += (" " if kind else "") + "(" + ", ".join(json.dumps(v) for v in prop["enum"]) + ")"
    if "const" in prop:
        kind += (" " if kind else "") + json.dumps(prop["const"])
    return kind or "any"


def _schema_rows(schema: dict, prefix: str = "", root: dict | None = None) -> list[list[str]]:
    root = schema if root is None else root
    rows = []
    required = set(schema.get("required", []))
    for name, prop in schema.get("properties", {}).items():
        need = "required" if name in required else "optional"
        rows.append([prefix + name, _schema_type(prop, root), need,
                     prop.get("description", "")])
        if prop.get("type") == "object" or "properties" in prop:
            rows += _schema_rows(prop, prefix + name + ".", root)
        items = prop.get("items")
        if isinstance(items, dict) and "properties" in items:
            rows += _schema_rows(items, prefix + name + "[].", root)
    return rows


class JsonSchema(Directive):
    """A JSON Schema file (path relative to the checkout) as a table, then in full, folded."""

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
        out.append(_table(["field", "type", "presence", "meaning"], _schema_rows(schema),
                          [3, 2, 1, 6]))
        if "no-source" not in self.options:
            text = json.dumps(schema, indent=2)
            block = nodes.literal_block(text, text, language="json")
            out.append(nodes.raw("", f'<details class="vcs-fold"><summary>The schema '
                                     f'({self.arguments[0]}, {len(text.splitlines())} '
                                     f'lines)</summary>', format="html"))
            out.append(block)
            out.append(nodes.raw("", "</details>", format="html"))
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


#: URL schemes that name a network address, not a page: shown as code, never as a link.
_NOT_LINKS = ("tcp://", "tls://", "ws://", "inproc://", "ucx://")


def unlink_addresses(app, doctree, docname) -> None:
    """A ``tcp://host:8786`` in the text (docutils makes it a link): code, not a dead link."""
    for ref in list(doctree.findall(nodes.reference)):
        if ref.get("refuri", "").startswith(_NOT_LINKS):
            ref.replace_self(nodes.literal(text=ref.astext()))


def setup(app):
    app.connect("builder-inited", write_api_pages)
    app.connect("autodoc-process-docstring", escape_absolute_values)
    app.connect("autodoc-process-docstring", describe_data)
    app.connect("doctree-resolved", unlink_addresses)
    app.add_directive("pydrake_system", PydrakeSystem)
    app.add_directive("scenario-keys", ScenarioKeys)
    app.add_directive("sensor-keys", SensorKeys)
    app.add_directive("campaign-keys", CampaignKeys)
    app.add_directive("json-schema", JsonSchema)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
