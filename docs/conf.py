"""Sphinx configuration of the vcs-fmu documentation site (``make docs``)."""

from __future__ import annotations

import sys
from importlib import metadata
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE / "_ext"))

project = "vcs-fmu"
author = "the vcs-fmu authors"
copyright = "the vcs-fmu authors"
try:                    # the version of the installed package (make venv: this checkout)
    release = metadata.version("vcs-fmu")
except metadata.PackageNotFoundError:
    release = "unknown"
version = ".".join(release.split(".")[:2])

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinxarg.ext",
    "sphinx_copybutton",
    "vcs_docs",
    "vcs_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]

myst_enable_extensions = ["colon_fence", "deflist", "dollarmath", "amsmath"]
myst_heading_anchors = 3

# Equations: MathJax from the package jupyter-server-mathjax when installed (the docs
# extra), copied into the site, so a page read offline renders them too; else from the
# web (Sphinx's default).
try:
    import jupyter_server_mathjax

    MATHJAX_DIR = Path(jupyter_server_mathjax.__file__).parent / "static"
    mathjax_path = "mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full"
    # MathJax 2 reads the math Sphinx marks (class "math"), nothing else of the page
    mathjax2_config = {"tex2jax": {"inlineMath": [["\\(", "\\)"]],
                                   "displayMath": [["\\[", "\\]"]],
                                   "processEscapes": False, "processClass": "math",
                                   "ignoreClass": "tex2jax_ignore"}}
    myst_update_mathjax = False         # MyST's settings are MathJax 3's
except ImportError:
    MATHJAX_DIR = None


def _copy_mathjax(app, exception) -> None:
    """MathJax 2 into ``_static/mathjax`` (its scripts, fonts and extensions: no
    translations, no SVG output)."""
    import shutil

    if exception is None and MATHJAX_DIR is not None and app.builder.format == "html":
        target = Path(app.outdir) / "_static" / "mathjax"
        if not (target / "MathJax.js").exists():
            shutil.copytree(MATHJAX_DIR, target, dirs_exist_ok=True,
                            ignore=shutil.ignore_patterns("localization", "SVG", "*.txt"))


def setup(app):
    app.connect("build-finished", _copy_mathjax)


# Options and code as typed: no curly quotes, no en dash for "--" (a pasted
# ``--params`` must work).
smartquotes = False

# The API reference: one page per module, written by the vcs_docs extension. Members
# with a docstring only (an attribute without one says nothing a reader can use).
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "signature"     # return types in the signature; numpydoc says the rest
autodoc_typehints_format = "short"
autodoc_preserve_defaults = True    # defaults as written (a name, not this machine's path)
autosummary_generate = False        # summary tables only; the pages are vcs_docs's
python_use_unqualified_type_names = True
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# Links to other projects' documentation: only from inventories on this machine (the
# build has no network). Debian's python3-doc ships Python's; none ships Drake's or
# numpy's.
intersphinx_mapping = {}
for _inv in sorted(Path("/usr/share/doc").glob("python3.*/html/objects.inv")):
    intersphinx_mapping["python"] = ("https://docs.python.org/3", str(_inv))
intersphinx_timeout = 1

# The examples gallery (docs/_ext/vcs_gallery.py): these scripts of examples/ run when
# the site is built, two at a time; their pages show what they print and draw.
vcs_gallery_examples = [
    "sensor_python",
    "replay_log",
    "fmu_fmpy",
    "ur5_diagram",
    "panda_diagram",
    "first_simulation",
    "small_campaign",
]
vcs_gallery_jobs = 2
#: The figures a page shows of a script that draws many (names or glob patterns).
vcs_gallery_figures = {"replay_log": ["joint2.png"],
                       "first_simulation": ["joint1.png", "contact_force.png"]}

# Code blocks: a copy button that leaves out prompts and the output of a session.
copybutton_exclude = ".linenos, .gp, .go"

html_theme = "furo"
html_title = f"vcs-fmu {release}"
html_static_path = ["_static"]
html_css_files = ["vcs.css"]
