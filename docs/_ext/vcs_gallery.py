"""The examples gallery: the scripts of ``examples/`` run when the site is built.

Every script named in ``vcs_gallery_examples`` (conf.py) runs once per build, in its own
folder of the build (``<html>/_gallery/<name>/``, the script's working directory), as a
user runs it: ``python examples/<name>.py`` with Matplotlib's non-interactive backend. The
scripts run side by side (``vcs_gallery_jobs`` at a time) while Sphinx reads the other
pages. A script that fails, or writes no figure, fails the build.

- ``examples/<name>`` pages are written at the build's start (``examples/index.rst`` is
  the gallery: one card per script, its first figure as the picture);
- ``{example-run} NAME``: the script's docstring, what it printed, every figure it wrote
  (PNG, in the order of their names; ``vcs_gallery_figures`` chooses some) and its source;
- ``{example-figure} NAME FILE``: one figure of a script, with the rest of the
  directive's content as its caption, anywhere on the site.

A run is kept in the build folder with a fingerprint of the script and of the project's
sources; the next build reuses it while neither changed (nothing is cached elsewhere).
What a script prints is shown with the run folder and the checkout written as ``.``: no
page holds a path of the machine that built it.
"""

from __future__ import annotations

import concurrent.futures
import fnmatch
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import Directive, directives
from docutils.statemachine import StringList

#: What a script's run depends on besides its own text (relative to the checkout).
SOURCES = ("vcs_fmu", "fmu_build", "drake_plant", "vcs_cli", "scenarios")
SOURCE_SUFFIXES = (".py", ".c", ".h", ".toml", ".urdf", ".sdf", ".json")
#: A script's run longer than this fails the build, s.
TIMEOUT_S = 600
#: The folder of the generated example pages, inside the source folder.
PAGES = "examples"

_RUNS: dict[str, concurrent.futures.Future] = {}
_POOL: concurrent.futures.ThreadPoolExecutor | None = None


def _root(app) -> Path:
    return Path(app.srcdir).resolve().parent


def _title(script: Path) -> str:
    """The first line of a script's docstring."""
    import ast

    doc = ast.get_docstring(ast.parse(script.read_text())) or script.stem
    return doc.strip().splitlines()[0].rstrip(".")


def _docstring(script: Path) -> str:
    import ast

    doc = ast.get_docstring(ast.parse(script.read_text())) or ""
    return "\n".join(doc.strip().splitlines()[1:]).strip()


def _fingerprint(root: Path, script: Path) -> str:
    h = hashlib.sha256(script.read_bytes())
    for top in SOURCES:
        for path in sorted((root / top).rglob("*")):
            if path.suffix in SOURCE_SUFFIXES and "_native" not in path.parts \
                    and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(root)).encode())
                h.update(path.read_bytes())
    return h.hexdigest()


def _run(root: Path, script: Path, folder: Path) -> dict:
    """Run ``script`` in ``folder`` (emptied first); what it printed and its figures."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(root), env.get("PYTHONPATH")]))
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, str(script)], cwd=folder, env=env,
                              capture_output=True, text=True, timeout=TIMEOUT_S)
        rc, out, err = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as e:
        rc, out, err = -1, e.stdout or "", f"timed out after {TIMEOUT_S} s"
    wall = time.perf_counter() - t0
    for absolute in (str(folder), str(folder.resolve()), str(root)):
        out = out.replace(absolute + os.sep, "").replace(absolute, ".")
    figures = sorted(str(p.relative_to(folder)) for p in folder.rglob("*.png"))
    record = {"returncode": rc, "stdout": out, "stderr": err[-4000:], "figures": figures,
              "wall_s": round(wall, 1)}
    (folder / "run.json").write_text(json.dumps(record, indent=1))
    return record


def start_runs(app) -> None:
    """Start every example's run (builder-inited); reuse a run whose sources did not change."""
    global _POOL
    root = _root(app)
    names = app.config.vcs_gallery_examples
    write_pages(app, names)
    gallery = Path(app.outdir) / "_gallery"
    gallery.mkdir(parents=True, exist_ok=True)
    _POOL = concurrent.futures.ThreadPoolExecutor(max_workers=app.config.vcs_gallery_jobs)
    app.env.vcs_gallery_rerun = set()
    for name in names:
        script = root / "examples" / f"{name}.py"
        folder = gallery / name
        stamp = _fingerprint(root, script)
        kept = folder / "run.json"
        if kept.exists() and (folder / "fingerprint").exists() \
                and (folder / "fingerprint").read_text() == stamp:
            record = json.loads(kept.read_text())
            if record["returncode"] == 0:
                done = concurrent.futures.Future()
                done.set_result(record)
                _RUNS[name] = done
                continue
        app.env.vcs_gallery_rerun.add(name)

        def job(script=script, folder=folder, stamp=stamp):
            record = _run(root, script, folder)
            (folder / "fingerprint").write_text(stamp if record["returncode"] == 0 else "")
            return record
        _RUNS[name] = _POOL.submit(job)


def _record(name: str) -> dict:
    if name not in _RUNS:
        raise KeyError(f"{name!r} is not an example of the gallery (vcs_gallery_examples)")
    return _RUNS[name].result()


def outdated(app, env, added, changed, removed):
    """Pages that show an example run again in this build."""
    users = getattr(env, "vcs_gallery_users", {})
    rerun = getattr(env, "vcs_gallery_rerun", set())
    return sorted({doc for name in rerun for doc in users.get(name, ())})


def _note_user(env, name: str) -> None:
    if not hasattr(env, "vcs_gallery_users"):
        env.vcs_gallery_users = {}
    env.vcs_gallery_users.setdefault(name, set()).add(env.docname)


def _purge(app, env, docname):
    for users in getattr(env, "vcs_gallery_users", {}).values():
        users.discard(docname)


def _merge(app, env, docnames, other):
    for name, users in getattr(other, "vcs_gallery_users", {}).items():
        _note_user_all(env, name, users)


def _note_user_all(env, name, users):
    if not hasattr(env, "vcs_gallery_users"):
        env.vcs_gallery_users = {}
    env.vcs_gallery_users.setdefault(name, set()).update(users)


def _image(directive: Directive, name: str, figure: str, alt: str) -> nodes.image:
    """An image node of a run's figure, its path relative to the page's folder."""
    env = directive.state.document.settings.env
    path = Path(env.app.outdir) / "_gallery" / name / figure
    here = Path(env.doc2path(env.docname)).parent
    return nodes.image(uri=os.path.relpath(path, here), alt=alt,
                       classes=["vcs-example-figure"])


def _failure(directive: Directive, name: str, record: dict):
    msg = (f"example {name} failed (exit status {record['returncode']}):\n"
           f"{record['stderr']}")
    return [directive.state.document.reporter.error(msg, line=directive.lineno)]


class ExampleRun(Directive):
    """A script of the gallery: docstring, source, printed output, figures."""

    required_arguments = 1

    def run(self):
        name = self.arguments[0]
        env = self.state.document.settings.env
        _note_user(env, name)
        root = _root(env.app)
        script = root / "examples" / f"{name}.py"
        env.note_dependency(str(script))
        record = _record(name)
        if record["returncode"] != 0:
            return _failure(self, name, record)
        if not record["figures"]:
            return [self.state.document.reporter.error(
                f"example {name} wrote no figure", line=self.lineno)]
        out: list[nodes.Node] = []
        doc = _docstring(script)
        if doc:
            holder = nodes.container(classes=["vcs-example-doc"])
            self.state.nested_parse(StringList(doc.splitlines(), str(script)), 0, holder)
            out += holder.children
        out.append(nodes.rubric(text="What it prints"))
        text = record["stdout"].rstrip() or "(nothing)"
        out.append(nodes.literal_block(text, text, language="text",
                                       classes=["vcs-example-output"]))
        out.append(nodes.rubric(text="What it draws"))
        wanted = env.app.config.vcs_gallery_figures.get(name)
        for figure in record["figures"]:
            if wanted and not any(fnmatch.fnmatch(Path(figure).name, w) for w in wanted):
                continue
            fig = nodes.figure(classes=["vcs-example"])
            fig += _image(self, name, figure, alt=f"{name}: {figure}")
            fig += nodes.caption(text=Path(figure).name)
            out.append(fig)
        source = script.read_text()
        out.append(nodes.rubric(text="The script"))
        out.append(nodes.paragraph(text=f"examples/{name}.py (run it from the checkout: "
                                        f"python examples/{name}.py):"))
        out.append(nodes.literal_block(source, source, language="python",
                                       classes=["vcs-example-source"]))
        return out


class ExampleFigure(Directive):
    """One figure of a gallery script: ``{example-figure} NAME FILE``, content: caption."""

    required_arguments = 2
    has_content = True
    option_spec = {"alt": directives.unchanged, "width": directives.unchanged}

    def run(self):
        name, figure = self.arguments
        env = self.state.document.settings.env
        _note_user(env, name)
        env.note_dependency(str(_root(env.app) / "examples" / f"{name}.py"))
        record = _record(name)
        if record["returncode"] != 0:
            return _failure(self, name, record)
        figure = next((f for f in record["figures"] if f == figure
                       or f.endswith("/" + figure)), figure)
        if figure not in record["figures"]:
            return [self.state.document.reporter.error(
                f"example {name} wrote no {figure} (it wrote {record['figures']})",
                line=self.lineno)]
        fig = nodes.figure(classes=["vcs-example"])
        image = _image(self, name, figure, alt=self.options.get("alt", figure))
        if "width" in self.options:
            image["width"] = self.options["width"]
        fig += image
        if self.content:
            holder = nodes.container()
            self.state.nested_parse(self.content, self.content_offset, holder)
            caption = nodes.caption("", "", *holder[0].children) \
                if isinstance(holder[0], nodes.paragraph) else nodes.caption(text=figure)
            fig += caption
            fig += holder.children[1:]
        return [fig]


def write_pages(app, names) -> None:
    """``examples/<name>.rst`` per script and the gallery ``examples/index.rst``."""
    root = _root(app)
    out = Path(app.srcdir) / PAGES
    out.mkdir(exist_ok=True)
    wanted = {}
    cards = []
    for name in names:
        script = root / "examples" / f"{name}.py"
        title = _title(script)
        wanted[f"{name}.rst"] = "\n".join(
            [title, "=" * len(title), "", f".. example-run:: {name}", ""])
        cards.append(name)
    index = ["Examples", "========", "",
             "Scripts of the checkout's ``examples/`` folder. Each ran when this site was",
             "built: its page shows the script, what it printed and what it drew. Run one",
             "from the checkout with ``python examples/NAME.py``; it writes its figures to",
             "``out/examples/NAME/``.", "",
             ".. toctree::", "   :maxdepth: 1", ""]
    index += [f"   {name}" for name in cards]
    wanted["index.rst"] = "\n".join(index) + "\n"
    for fname, text in wanted.items():       # rewrite only what changed
        path = out / fname
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
    for stale in out.glob("*.rst"):
        if stale.name not in wanted:
            stale.unlink()


def _shutdown(app, exception) -> None:
    if _POOL is not None:
        _POOL.shutdown(wait=True)


def setup(app):
    app.add_config_value("vcs_gallery_examples", [], "env")
    app.add_config_value("vcs_gallery_jobs", 2, "env")
    app.add_config_value("vcs_gallery_figures", {}, "env")
    app.connect("builder-inited", start_runs)
    app.connect("env-get-outdated", outdated)
    app.connect("env-purge-doc", _purge)
    app.connect("env-merge-info", _merge)
    app.connect("build-finished", _shutdown)
    app.add_directive("example-run", ExampleRun)
    app.add_directive("example-figure", ExampleFigure)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
