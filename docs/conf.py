"""Sphinx configuration of the bbtool documentation site.

Build from the repository root with ``python -m sphinx -W -b html docs docs/_build/html``
(``pip install '.[docs]'`` first; it takes about two minutes on one core, most of it
executing the gallery's examples and the notebook).

* theme: pydata-sphinx-theme;
* API reference: one page per module, written at build by ``_ext/bbtool_api.py``
  (autosummary tables, autodoc, numpydoc), with intersphinx links to python, numpy,
  scipy, matplotlib and python-control through the inventories shipped in
  ``_inventories/`` (the build never needs the network);
* CLI reference: sphinx-argparse on ``bbtool.cli.main.build_parser``;
* gallery: sphinx-gallery executes every script of ``examples/`` and captures the bare
  matplotlib ``Figure`` objects bbtool draws (``_ext/bbtool_gallery.py``);
* math: MathJax 3 is served from the site itself (``sphinx-mathjax-offline``), so a page
  loads no script from another host;
* numpydoc validation: every documented object passes ``numpydoc_validation_checks``;
* notebook: ``examples/explore.ipynb`` is executed by myst-nb at every build (it is stored
  without outputs), with ``dollarmath`` for its ``$...$`` math.
"""

from __future__ import annotations

import importlib
import os
import re
import shutil
import sys
from pathlib import Path

import matplotlib
import sphinx.ext.autosummary as _autosummary

matplotlib.use("Agg")

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE / "_ext"))

import bbtool_api  # noqa: E402
import bbtool_gallery  # noqa: E402

import bbtool  # noqa: E402

project = "bbtool"
author = "the bbtool developers"
copyright = "bbtool developers"
release = version = bbtool.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # MathJax 3 from the package, copied into _static/mathjax
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "myst_nb",
    "sphinxarg.ext",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "_ext", "_inventories", "auto_examples/*.ipynb",
                    "auto_examples/*.py", "auto_examples/*.zip", "**.ipynb_checkpoints"]
master_doc = "index"
smartquotes = False  # "--controller" is an option, not an en dash and a word

# -- theme -------------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"bbtool {release}"
html_static_path: list[str] = []
html_theme_options = {
    "navigation_depth": 2,
    "show_toc_level": 2,
    "navbar_align": "left",
    "header_links_before_dropdown": 6,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": [],
}
html_sidebars = {"index": [], "install": [], "quickstart": []}
html_show_sourcelink = False

# -- MyST (the guides are Markdown, the notebook too) ------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3

# -- API reference -----------------------------------------------------------------------------
# an autosummary line is a docstring's first sentence; "eq. (5)" and "sec. 3" do not end it
_autosummary.WELL_KNOWN_ABBREVIATIONS += (" eq.", " eqs.", " Eq.", " sec.", "(eq.", "(sec.")
API_MODULES = bbtool_api.write_api_pages(HERE)
autosummary_generate = False
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"  # the numpydoc "Parameters" sections say the types
#: a method that overrides one without a docstring of its own is documented with its base
#: class (not again, under the parent's text, on every subclass)
autodoc_inherit_docstrings = False
numpydoc_show_class_members = False
numpydoc_xref_param_type = True  # the types of Parameters / Returns link ...
numpydoc_xref_ignore = "all"  # ... when they are one of these (or a builtin type)
numpydoc_xref_aliases = {
    "TimeResponseData": "control.TimeResponseData",
    "NonlinearIOSystem": "control.NonlinearIOSystem",
    "InterconnectedSystem": "control.InterconnectedSystem",
    "Figure": "matplotlib.figure.Figure",
    "Axes": "matplotlib.axes.Axes",
    "ndarray": "numpy.ndarray",
    "Generator": "numpy.random.Generator",
    "Path": "pathlib.Path",
    "PlantParameters": "bbtool.base.parameters.PlantParameters",
    "Maneuver": "bbtool.base.parameters.Maneuver",
    "NominalTrajectory": "bbtool.paper.planning.NominalTrajectory",
    "BallBeamLTV": "bbtool.paper.ltv.BallBeamLTV",
    "StateFeedback": "bbtool.design.feedback.StateFeedback",
    "ObserverGains": "bbtool.design.observer.ObserverGains",
    "Scenario": "bbtool.studies.scenarios.Scenario",
    "Rig": "bbtool.loops.rig.Rig",
    "LQRWeights": "bbtool.design.lqr.LQRWeights",
    "KalmanWeights": "bbtool.design.lqr.KalmanWeights",
}
#: the numpydoc checks every documented object passes: its docstring exists (GL08), each
#: parameter is documented (PR01) and only real ones (PR02), and a function that returns
#: something says what (RT01)
numpydoc_validation_checks = {"GL08", "PR01", "PR02", "RT01"}
#: not checked: the command line (its page comes from the parsers), and the exceptions
#: derived from BBToolError, whose constructor (message, ``parameter=``) is documented once,
#: on BBToolError
numpydoc_validation_exclude = {
    r"^bbtool\.cli\b",
    r"^bbtool\..*\.(?!BBToolError$)[A-Za-z]+Error$",
}
#: a record (a dataclass or named tuple the library returns) documents its fields as
#: Attributes, which are also its constructor's parameters
numpydoc_validation_overrides = {"PR01": [r"(?m)^\s*Attributes\n\s*-{3,}$"]}

# -- intersphinx, offline: the inventories written by _inventories/generate.py ------------
_INV = HERE / "_inventories"
intersphinx_mapping = {
    "python": ("https://docs.python.org/3", str(_INV / "python.inv")),
    "numpy": ("https://numpy.org/doc/stable", str(_INV / "numpy.inv")),
    "scipy": ("https://docs.scipy.org/doc/scipy", str(_INV / "scipy.inv")),
    "matplotlib": ("https://matplotlib.org/stable", str(_INV / "matplotlib.inv")),
    "control": ("https://python-control.readthedocs.io/en/0.10.2", str(_INV / "control.inv")),
}
intersphinx_timeout = 1
intersphinx_disabled_reftypes = ["std:doc"]

_LITERAL = re.compile(r"(``.*?``)")
_CITATION = re.compile(r"\[([A-Za-z0-9_.-]+)\]_")


def _escape_bars(line: str) -> str:
    """``|theta|`` in prose is an absolute value, not a reST substitution: escape the bars."""
    parts = _LITERAL.split(line)
    return "".join(p if p.startswith("``") else p.replace("|", "\\|") for p in parts)


def escape_absolute_values(app, what, name, obj, options, lines) -> None:
    """Docstrings write |x| for absolute values; escape them outside literals and code.

    Citations such as ``[SM67]_`` are defined once, in a module's References, and cited
    from its functions too; numpydoc renames citations per docstring, so a citation of
    a reference defined elsewhere is written as plain text ``[SM67]``.
    """
    defined = {m.group(1) for line in lines for m in re.finditer(r"^\s*\.\. \[([^\]]+)\]", line)}
    literal_indent, in_doctest = None, False
    for i, line in enumerate(lines):
        indent = len(line) - len(line.lstrip())
        if literal_indent is not None:
            if not line.strip() or indent > literal_indent:
                continue
            literal_indent = None
        in_doctest = line.lstrip().startswith(">>>") or (in_doctest and bool(line.strip()))
        if in_doctest:  # examples and their expected output run as they are
            continue
        if line.rstrip().endswith("::"):
            literal_indent = indent
        lines[i] = _CITATION.sub(
            lambda m: m.group(0) if m.group(1) in defined else f"[{m.group(1)}]",
            _escape_bars(lines[i]),
        )


def resolve_reexport(app, env, node, contnode):
    """Resolve ``bbtool.simulate`` (a name a package re-exports) to where it is documented.

    The API reference documents each object once, in the module that defines it; a
    reference through a re-exporting package is sent there.
    """
    target = node.get("reftarget", "")
    if node.get("refdomain") != "py" or not target.startswith("bbtool."):
        return None
    module_name, _, name = target.rpartition(".")
    try:
        obj = getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError, ValueError):
        return None
    home = f"{getattr(obj, '__module__', '')}.{getattr(obj, '__qualname__', '')}"
    if home == target or not home.startswith("bbtool."):
        return None
    return env.get_domain("py").resolve_xref(env, node["refdoc"], app.builder,
                                             node["reftype"], home, node, contnode)


def public_bases(app, name, obj, options, bases) -> None:
    """Show a class's public bases: a private base (``_AlongNominal``) by its own bases,
    and a base that a package re-exports (``control.timeresp.TimeResponseData``,
    ``concurrent.futures._base.Executor``) by the name it is documented under
    (``control.TimeResponseData``, ``concurrent.futures.Executor``)."""
    shown = []
    for base in bases:
        while base.__name__.startswith("_") and base.__bases__ != (object,):
            base = base.__bases__[0]
        shown.append(base)
    bases[:] = shown
    for i, base in enumerate(bases):
        parts = base.__module__.split(".")
        if parts[0] in ("builtins", "bbtool"):
            continue  # builtins and bbtool's own classes are documented where defined
        for k in range(1, len(parts)):  # the shortest package that re-exports it
            package = sys.modules.get(".".join(parts[:k]))
            if package is not None and getattr(package, base.__name__, None) is base:
                bases[i] = f":py:class:`{package.__name__}.{base.__name__}`"
                break


def setup(app) -> None:
    app.connect("autodoc-process-docstring", escape_absolute_values)
    app.connect("autodoc-process-bases", public_bases)
    app.connect("missing-reference", resolve_reexport)


# -- gallery: every script of examples/ is executed; bbtool's bare Figures are captured --------
bbtool_gallery.track_figures()
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"\.py$",  # execute them all (about a minute on one core)
    "ignore_pattern": r"__init__\.py",
    "image_scrapers": ("bbtool_gallery.figure_scraper",),
    "reset_modules": ("bbtool_gallery.reset_figures",),
    "reset_argv": "bbtool_gallery.output_argv",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "show_memory": False,
    "write_computation_times": False,
}

# -- the notebook, executed at every build ------------------------------------------------------
nb_execution_mode = "force"
#: BBTOOL_DOCS_FAST=1 skips executing the gallery and the notebook (for editing the prose
#: only; the published build and the tests execute both)
FAST = os.environ.get("BBTOOL_DOCS_FAST") == "1"
if FAST:
    nb_execution_mode = "off"
    sphinx_gallery_conf["filename_pattern"] = r"^$"
nb_execution_timeout = 300
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True
#: no widget scripts from a CDN: a static page has no kernel to move the explorer's sliders
#: (they work in Jupyter), and the page shows the explorer's static fallback figure instead
nb_ipywidgets_js: dict = {}
_NOTEBOOKS = HERE / "notebooks"
_NOTEBOOKS.mkdir(exist_ok=True)
shutil.copyfile(ROOT / "examples" / "explore.ipynb", _NOTEBOOKS / "explore.ipynb")
# the module-level References of bbtool.paper.silverman list works its functions cite
suppress_warnings = ["mystnb.unknown_mime_type", "ref.citation"]

os.environ.setdefault("BBTOOL_EXAMPLES_OUT", str(HERE / "_build" / "examples_out"))
