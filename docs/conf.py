"""Sphinx configuration of the bbtool documentation site.

Build from the repository root with ``python -m sphinx -W -b html docs docs/_build/html``
(``pip install '.[docs]'`` first).  The API reference is autodoc + numpydoc, the gallery is
sphinx-gallery over ``examples/`` (only the fast scripts are executed), and the notebook
``examples/explore.ipynb`` is rendered by myst-nb with its stored outputs (not re-executed).
"""

from __future__ import annotations

import os
import re
import shutil
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

import bbtool  # noqa: E402

project = "bbtool"
author = "the bbtool developers"
copyright = "bbtool developers"
release = version = bbtool.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "myst_nb",
]

source_suffix = {".rst": "restructuredtext", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py",
                    "auto_examples/*.zip", "**.ipynb_checkpoints"]
master_doc = "index"
html_theme = "alabaster"
html_static_path: list[str] = []

# -- API reference ----------------------------------------------------------------------------
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "none"  # the numpydoc "Parameters" sections say the types
numpydoc_show_class_members = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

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


def setup(app) -> None:
    app.connect("autodoc-process-docstring", escape_absolute_values)


# -- gallery: examples/*.py; only the scripts that run in seconds are executed -----------------
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"block_diagram\.py$",
    "ignore_pattern": r"__init__\.py",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
}

# -- the notebook, rendered with its stored outputs -------------------------------------------
nb_execution_mode = "off"
_NOTEBOOKS = HERE / "notebooks"
_NOTEBOOKS.mkdir(exist_ok=True)
shutil.copyfile(ROOT / "examples" / "explore.ipynb", _NOTEBOOKS / "explore.ipynb")
# the module-level References of bbtool.silverman list works its functions cite
suppress_warnings = ["mystnb.unknown_mime_type", "ref.citation"]

os.environ.setdefault("BBTOOL_EXAMPLES_OUT", str(HERE / "_build" / "examples_out"))
