"""The documentation site: it builds without a warning, and its generated pages cover the code.

The site is built once (``sphinx-build -W``, as ``make docs``, the examples gallery run)
into a temporary folder; the tests read its ``objects.inv`` (every documented Python object)
and its HTML as a reader gets it: examples that ran, figures, rendered markup, no path of the
machine that built it.
"""

from __future__ import annotations

import dataclasses
import doctest
import html
import importlib
import inspect
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS / "_ext"))

try:        # the site's extension: which modules make the API reference, the key tables
    import vcs_docs
except ImportError:             # no docutils: the site tests skip
    vcs_docs = None


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site built as ``make docs`` builds it (a whole Sphinx build: about 40 s cold)."""
    for name in ("sphinx", "myst_parser", "numpydoc", "sphinxarg", "furo"):
        pytest.importorskip(name)
    out = tmp_path_factory.mktemp("site")
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b",
                          "html", "-d", str(out / "doctrees"), str(DOCS), str(out / "html")],
                         cwd=ROOT, capture_output=True, text=True)
    return run, out / "html"


def _text(page: Path) -> str:
    """A built page as plain text (tags removed, entities decoded, spaces collapsed)."""
    raw = re.sub(r"<[^>]+>", " ", page.read_text())
    return " ".join(html.unescape(raw).split())


def _section(page: Path, ident: str) -> str:
    """The HTML of the section ``ident`` of a built page, up to the next section."""
    raw = page.read_text()
    start = raw.index(f'id="{ident}"')
    end = raw.find("<section", start + 1)
    return raw[start:end if end > 0 else len(raw)]


@pytest.mark.slow
def test_the_site_builds_with_warnings_as_errors(site):
    run, out = site
    assert run.returncode == 0, run.stderr[-4000:]
    assert run.stderr.strip() == ""
    for page in ("index", "reference/cli", "reference/scenario-keys", "reference/schemas",
                 "tutorials/first-simulation", "design/paper-readings", "evaluation"):
        assert (out / f"{page}.html").is_file(), page


@pytest.mark.slow
def test_every_public_name_is_in_the_api_reference(site):
    from sphinx.util.inventory import InventoryFile

    run, out = site
    assert run.returncode == 0, run.stderr[-4000:]
    with open(out / "objects.inv", "rb") as f:
        inventory = InventoryFile.load(f, "", lambda base, uri: uri)
    documented = {name for kind, entries in inventory.items() if kind.startswith("py:")
                  for name in entries}
    missing = []
    count = 0
    for module_name in vcs_docs.api_modules():
        module = importlib.import_module(module_name)
        if module_name not in documented:
            missing.append(module_name)
        for name in getattr(module, "__all__", []):
            count += 1
            obj = getattr(module, name)
            here = f"{module_name}.{name}"
            foreign = vcs_docs.external_origin(module, name)
            if foreign:                # another library's class: named on the module's page
                if foreign not in _text(out / "api" / f"{module_name}.html"):
                    missing.append(here)
                continue
            where = (f"{obj.__module__}.{obj.__qualname__}"
                     if inspect.isclass(obj) or inspect.isfunction(obj) else here)
            if here not in documented and where not in documented:
                missing.append(here)
    assert count > 300                 # the walk reached the three packages
    assert missing == []


@pytest.mark.slow
def test_every_public_class_documents_its_public_methods(site):
    from sphinx.util.inventory import InventoryFile

    _, out = site
    with open(out / "objects.inv", "rb") as f:
        inventory = InventoryFile.load(f, "", lambda base, uri: uri)
    documented = {name for kind, entries in inventory.items() if kind.startswith("py:")
                  for name in entries}
    from vcs_fmu import VirtualCollisionSensor
    from vcs_fmu.params import SensorParams

    for cls in (VirtualCollisionSensor, SensorParams):
        for name in vars(cls):
            if not name.startswith("_") and callable(getattr(cls, name)):
                assert f"{cls.__module__}.{cls.__qualname__}.{name}" in documented, name


@pytest.mark.slow
def test_every_scenario_key_is_in_the_generated_key_reference(site):
    from vcs_fmu.params import SensorParams

    _, out = site
    page = out / "reference" / "scenario-keys.html"
    tables = vcs_docs.scenario_sections()
    assert len(tables) >= 11
    for table_name, cls in tables:
        text = _section(page, "scenario-" + vcs_docs.nodes.make_id(table_name))
        for name, field in cls.model_fields.items():
            assert f'<span class="pre">{name}</span>' in text, (table_name, name)
            meaning = vcs_docs.key_description(field)       # each key says what it means
            assert meaning and html.escape(meaning, quote=False) in " ".join(text.split()), \
                (table_name, name)
    sensor = _text(page).split("[sensor]", 1)[1]
    meanings = vcs_docs.sensor_meanings()
    for f in dataclasses.fields(SensorParams):
        if f.name not in ("n_joints", "dt"):
            assert f" {f.name} " in sensor, f.name
            assert meanings[f.name] and meanings[f.name][:40] in sensor, f.name


@pytest.mark.slow
def test_every_campaign_key_is_in_the_generated_key_reference(site):
    from drake_plant.evaluation import campaign_file

    _, out = site
    page = out / "reference" / "campaign-keys.html"
    tables = vcs_docs.campaign_tables()
    keys = {k for _, ks, _ in tables for k in ks}
    assert keys >= campaign_file._CAMPAIGN_KEYS | campaign_file._FACTOR_KEYS \
        | campaign_file._OBSERVER_KEYS
    for table_name, ks, _ in tables:
        text = _section(page, "campaign-" + vcs_docs.nodes.make_id(table_name))
        for k in ks:
            assert f'<span class="pre">{k}</span>' in text, (table_name, k)
            assert campaign_file.KEY_MEANINGS[k] in html.unescape(text), k  # its meaning


@pytest.mark.slow
def test_the_cli_reference_lists_every_sub_command_and_option(site):
    from vcs_cli import build_parser as _build_parser

    _, out = site
    text = _text(out / "reference" / "cli.html")
    parser = _build_parser()
    sub = next(a for a in parser._actions if a.choices and isinstance(a.choices, dict))
    for name, p in sub.choices.items():
        assert f"vcs{name}[-h]" in text.replace(" ", ""), name     # its usage line
        for action in p._actions:
            for opt in action.option_strings:
                if opt not in ("-h", "--help"):       # sphinx-argparse leaves help out
                    assert opt in text, (name, opt)


def test_the_readme_fits_one_screen_and_its_links_exist():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 120
    for cmd in ("make demo", "make test", "make docs"):
        assert cmd in readme
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme)
    local = [link for link in links if "://" not in link]
    assert len(local) >= 5
    for link in local:
        assert (ROOT / link).exists(), link


#: Reference roles and reST literals that a page must never show as text.
UNRENDERED = re.compile(r":(?:meth|class|func|mod|attr|data|obj|exc|doc|ref):`|``")


def _conf():
    """The gallery's configuration of docs/conf.py (without running Sphinx)."""
    namespace: dict = {"__file__": str(ROOT / "docs" / "conf.py")}
    exec(compile((ROOT / "docs" / "conf.py").read_text(), "conf.py", "exec"), namespace)
    return namespace


def _visible_text(raw: str) -> str:
    """A page's text as a reader sees it, code blocks and scripts left out."""
    raw = re.sub(r"<(script|style)\b.*?</\1>", " ", raw, flags=re.S)
    raw = re.sub(r"<pre\b.*?</pre>", " ", raw, flags=re.S)
    raw = re.sub(r"<code\b.*?</code>", " ", raw, flags=re.S)
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", raw)).split())


def _article(raw: str) -> str:
    """The page's own content (the theme's navigation left out)."""
    return raw.split("<article", 1)[1].split("</article>", 1)[0]


def _pages(out: Path) -> list[Path]:
    """Every page of the site but the highlighted sources (``_modules``, code)."""
    return [p for p in out.rglob("*.html") if "_modules" not in p.parts]


@pytest.mark.slow
def test_every_gallery_example_ran_and_its_page_shows_its_output_and_figures(site):
    run, out = site
    assert run.returncode == 0, run.stderr[-4000:]
    conf = _conf()
    names = conf["vcs_gallery_examples"]
    assert {"sensor_python", "replay_log", "fmu_fmpy", "ur5_diagram", "panda_diagram",
            "small_campaign"} <= set(names)
    for name in names:
        record = json.loads((out / "_gallery" / name / "run.json").read_text())
        assert record["returncode"] == 0, (name, record["stderr"])
        assert record["figures"], name
        page = (out / "examples" / f"{name}.html").read_text()
        assert 'class="highlight-text notranslate vcs-example-output' in page \
            or "vcs-example-output" in page, name
        printed = record["stdout"].strip().splitlines()
        assert printed and html.escape(printed[0]) in page, name     # what it printed
        images = re.findall(r'<img [^>]*src="([^"]+)"', page)
        assert images, name
        for src in images:                                            # each figure is there
            assert (out / "examples" / src).resolve().is_file(), (name, src)
    gallery = (out / "examples" / "index.html").read_text()
    for name in names:
        assert f'href="{name}.html"' in gallery, name


@pytest.mark.slow
def test_the_front_page_shows_install_quick_starts_and_the_sensor_s_picture(site):
    _, out = site
    page = (out / "index.html").read_text()
    text = _text(out / "index.html")
    for words in ("make venv", "pip install", "pip wheel", "Python 3.11",
                  "Quick start: Python", "Quick start: a Drake diagram", "Quick start: the FMU"):
        assert words in text, words
    assert "add_collision_sensor" in text                      # the UR5 glue, included
    image = re.search(r'<img [^>]*src="(_images/[^"]+)"', page)
    assert image and (out / image.group(1)).is_file()
    assert "toctree-l1" not in _article(page)                  # no contents tree in the body
    assert 'href="getting-started.html"' in page


@pytest.mark.slow
def test_no_page_holds_a_path_of_the_machine_that_built_it(site):
    _, out = site
    folders = {str(ROOT), str(out.parent), str(out), tempfile.gettempdir() + "/",
               sys.prefix}
    found = []
    for page in _pages(out) + list(out.rglob("*.txt")):
        text = page.read_text(errors="replace")
        for folder in folders:
            if folder in text:
                found.append((str(page.relative_to(out)), folder))
    assert found == []
    committed = [p for p in (ROOT / "docs").rglob("*")
                 if p.is_file() and p.suffix in (".md", ".json", ".rst", ".py", ".toml")
                 and "api" not in p.relative_to(ROOT / "docs").parts[:1]
                 and "examples" not in p.relative_to(ROOT / "docs").parts[:1]]
    assert any(p.name == "summary.json" for p in committed)
    for p in committed:                       # committed outputs: no developer's folder
        text = p.read_text(errors="replace")
        assert not re.search(r"(?<![\w.])/(?:work|tmp|home|root|Users)/\S", text), p


@pytest.mark.slow
def test_no_page_shows_a_rest_role_or_literal_unrendered(site):
    _, out = site
    bad = []
    for page in _pages(out):
        text = _visible_text(page.read_text())
        for m in UNRENDERED.finditer(text):
            bad.append((str(page.relative_to(out)), text[max(0, m.start() - 60):m.end() + 40]))
    assert bad == []
    for page in _pages(out):                  # numpydoc's misparse: text as empty terms
        assert "</strong></dt><dd></dd>" not in page.read_text(), page


@pytest.mark.slow
def test_the_sensor_guide_s_equations_are_rendered_by_mathjax(site):
    _, out = site
    page = (out / "guide" / "sensor.html").read_text()
    assert "mathjax" in page.lower()                          # the script is loaded
    display = re.findall(r'<div class="math[^"]*">\s*\\\[(.*?)\\\]', page, flags=re.S)
    inline = re.findall(r'<span class="math[^"]*">\\\((.*?)\\\)</span>', page)
    assert any("S_{coll" in d and "\\alpha" in d for d in display), display
    assert any("I_{DM" in i for i in inline)
    assert "S_coll = alpha" not in _visible_text(page)        # no equation left as text


@pytest.mark.slow
def test_the_api_pages_have_summary_tables_return_types_and_no_undocumented_lists(site):
    _, out = site
    index = _article((out / "api" / "index.html").read_text())
    assert "The user-facing API" in index and "Internals" in index
    user = index.split('id="internals"', 1)[0]
    assert "vcs_fmu.drake" in user and "vcs_fmu.lowpass" not in user
    params = (out / "api" / "vcs_fmu.params.html").read_text()
    assert 'class="autosummary' in params or "autosummary" in params
    assert params.count('id="vcs_fmu.params.SensorParams.filter_cutoff_hz"') == 0  # once: in
    assert params.count("filter_cutoff_hz") >= 1                                 # Parameters
    ccore = _visible_text((out / "api" / "vcs_fmu.ccore.html").read_text())
    assert "→" in ccore                                       # a return type in a signature
    for module in ("vcs_fmu.ccore", "vcs_fmu.drake.diagram", "fmu_build.build",
                   "drake_plant.simulate", "drake_plant.evaluation.campaign"):
        assert "Examples" in (out / "api" / f"{module}.html").read_text(), module


@pytest.mark.slow
def test_the_cli_reference_shows_examples_plain_options_and_no_address_link(site):
    _, out = site
    page = (out / "reference" / "cli.html").read_text()
    assert "\u2013params" not in page and "--params" in html.unescape(page)
    assert 'href="tcp:' not in page
    assert page.count("examples:") >= 5                     # one per sub-command
    assert "Default:" not in page                            # the help says each default once


@pytest.mark.slow
def test_the_site_shows_its_version_and_a_changelog(site):
    from importlib import metadata

    _, out = site
    version = metadata.version("vcs-fmu")
    assert version in (out / "index.html").read_text()
    assert (out / "changelog.html").is_file()
    schemas = (out / "reference" / "schemas.html").read_text()
    assert "<details" in schemas                              # the JSON Schemas folded


def _api_doctests():
    finder = doctest.DocTestFinder()
    tests = []
    for name in vcs_docs.api_modules():
        for test in finder.find(importlib.import_module(name)):
            if test.examples:
                tests.append(test)
    return tests


@pytest.mark.slow
@pytest.mark.skipif(vcs_docs is None, reason="docutils is not installed")
def test_the_examples_of_the_api_reference_run(monkeypatch):
    monkeypatch.chdir(ROOT)               # examples name the checkout's scenario files
    tests = _api_doctests()
    names = {t.name for t in tests}
    for needed in ("vcs_fmu.params.SensorParams", "vcs_fmu.ccore.CSensor",
                   "vcs_fmu.interface.make_sensor", "vcs_fmu.drake.diagram.connect_sensor",
                   "vcs_fmu.drake.fmu_sensor.FmuSensorSystem",
                   "vcs_fmu.fmu_instance.FmuCoSimulation", "fmu_build.build.build_fmu",
                   "drake_plant.simulate.simulate_scenario",
                   "drake_plant.evaluation.campaign.run_campaign"):
        assert needed in names, needed
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE | doctest.IGNORE_EXCEPTION_DETAIL
    failed = []
    for test in tests:
        runner = doctest.DocTestRunner(optionflags=flags, verbose=False)
        report = []
        runner.run(test, out=report.append)
        if runner.failures:
            failed.append((test.name, "".join(report)[-2000:]))
    assert failed == []
