"""The documentation site: it builds without a warning, and its generated pages cover the code.

The site is built once (``sphinx-build -W``, as ``make docs``) into a temporary folder; the
tests read its ``objects.inv`` (every documented Python object) and its HTML.
"""

from __future__ import annotations

import dataclasses
import html
import importlib
import inspect
import re
import subprocess
import sys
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
        for f in dataclasses.fields(cls):
            assert f'<span class="pre">{f.name}</span>' in text, (table_name, f.name)
    sensor = _text(page).split("[sensor]", 1)[1]
    for f in dataclasses.fields(SensorParams):
        if f.name not in ("n_joints", "dt"):
            assert f" {f.name} " in sensor, f.name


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
