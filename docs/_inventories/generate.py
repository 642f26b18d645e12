"""Write the offline intersphinx inventories of the bbtool documentation.

The documentation build has no network, so ``conf.py`` points intersphinx at the files
of this directory.  They are not the projects' published ``objects.inv`` (those could not
be downloaded here): this script writes inventories in the same format (Sphinx inventory
version 2) by introspecting the installed packages, with the URLs laid out as each
project's documentation lays them out.  Only the objects bbtool's documentation can refer
to are listed (the public functions and classes of the modules below, and their methods
for a few classes), so a link to an object outside them stays plain text.

Run from the repository root after upgrading one of these packages::

    python docs/_inventories/generate.py
"""

from __future__ import annotations

import builtins
import importlib
import inspect
import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _public(module_name: str):
    module = importlib.import_module(module_name)
    names = getattr(module, "__all__", None) or [n for n in dir(module) if not n.startswith("_")]
    for name in names:
        obj = getattr(module, name, None)
        if inspect.isclass(obj):
            yield name, obj, "class"
        elif callable(obj) and not inspect.ismodule(obj):
            yield name, obj, "function"


def _members(cls):
    for name, obj in vars(cls).items():
        if not name.startswith("_") and callable(obj):
            yield name


def write(name: str, version: str, entries: list[tuple[str, str, str]]) -> None:
    """Write ``<name>.inv`` from ``(object name, domain:role, uri)`` entries."""
    seen, lines = set(), []
    for obj, role, uri in entries:
        if (obj, role) in seen:
            continue
        seen.add((obj, role))
        if uri.endswith("#" + obj):
            uri = uri[: -len(obj)] + "$"
        lines.append(f"{obj} {role} 1 {uri} -")
    header = (f"# Sphinx inventory version 2\n# Project: {name}\n# Version: {version}\n"
              "# The remainder of this file is compressed using zlib.\n")
    body = zlib.compress("\n".join(sorted(lines)).encode() + b"\n")
    (HERE / f"{name}.inv").write_bytes(header.encode() + body)


def python_inventory() -> None:
    entries = []
    for name in dir(builtins):
        obj = getattr(builtins, name)
        if inspect.isclass(obj) and issubclass(obj, BaseException):
            entries.append((name, "py:exception", f"library/exceptions.html#{name}"))
        elif inspect.isclass(obj):
            page = "stdtypes" if name in {"dict", "list", "str", "tuple", "set", "frozenset",
                                          "bytes", "range", "memoryview"} else "functions"
            entries.append((name, "py:class", f"library/{page}.html#{name}"))
        elif callable(obj):
            entries.append((name, "py:function", f"library/functions.html#{name}"))
    for module in ("dataclasses", "pathlib", "collections.abc", "typing", "os", "json",
                   "weakref", "concurrent.futures", "argparse", "tomllib"):
        entries.append((module, "py:module", f"library/{module}.html#module-{module}"))
        for name, _, kind in _public(module):
            entries.append((f"{module}.{name}", f"py:{kind}",
                            f"library/{module}.html#{module}.{name}"))
    for constant in ("None", "True", "False"):
        entries.append((constant, "py:data", f"library/constants.html#{constant}"))
    # what numpydoc's default type aliases refer to
    for term in ("iterable", "sequence", "generator", "mapping", "iterator"):
        entries.append((term, "std:term", f"glossary.html#term-{term}"))
    entries.append(("bltin-boolean-values", "std:label",
                    "library/stdtypes.html#bltin-boolean-values"))
    entries.append(("contextlib.contextmanager", "py:function",
                    "library/contextlib.html#contextlib.contextmanager"))
    entries.append(("collections.namedtuple", "py:function",
                    "library/collections.html#collections.namedtuple"))
    write("python", "3", entries)


def numpy_inventory() -> None:
    import numpy as np

    entries = [("numpy", "py:module", "reference/index.html#module-numpy")]
    for name, _obj, kind in _public("numpy"):
        entries.append((f"numpy.{name}", f"py:{kind}",
                        f"reference/generated/numpy.{name}.html#numpy.{name}"))
    for name in _members(np.ndarray):
        entries.append((f"numpy.ndarray.{name}", "py:method",
                        f"reference/generated/numpy.ndarray.{name}.html#numpy.ndarray.{name}"))
    for name, _, kind in _public("numpy.random"):
        entries.append((f"numpy.random.{name}", f"py:{kind}",
                        f"reference/random/generated/numpy.random.{name}.html"
                        f"#numpy.random.{name}"))
    entries.append(("numpy.random.Generator", "py:class",
                    "reference/random/generator.html#numpy.random.Generator"))
    entries.append(("numpy.random.default_rng", "py:function",
                    "reference/random/generator.html#numpy.random.default_rng"))
    entries.append(("numpy.typing.ArrayLike", "py:data",
                    "reference/typing.html#numpy.typing.ArrayLike"))
    entries.append(("array_like", "std:term", "glossary.html#term-array_like"))
    entries.append(("arrays.scalars", "std:label", "reference/arrays.scalars.html#arrays-scalars"))
    entries.append(("numpy.inf", "py:data", "reference/constants.html#numpy.inf"))
    entries.append(("numpy.nan", "py:data", "reference/constants.html#numpy.nan"))
    write("numpy", np.__version__, entries)


def scipy_inventory() -> None:
    import scipy

    entries = []
    for sub in ("integrate", "interpolate", "linalg", "optimize", "signal", "stats"):
        module = f"scipy.{sub}"
        entries.append((module, "py:module", f"reference/{sub}.html#module-{module}"))
        for name, _, kind in _public(module):
            entries.append((f"{module}.{name}", f"py:{kind}",
                            f"reference/generated/{module}.{name}.html#{module}.{name}"))
    write("scipy", scipy.__version__, entries)


def matplotlib_inventory() -> None:
    import matplotlib
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    entries = [("matplotlib.figure.Figure", "py:class",
                "api/_as_gen/matplotlib.figure.Figure.html#matplotlib.figure.Figure"),
               ("matplotlib.axes.Axes", "py:class",
                "api/_as_gen/matplotlib.axes.Axes.html#matplotlib.axes.Axes")]
    for name in _members(Figure):
        entries.append((f"matplotlib.figure.Figure.{name}", "py:method",
                        "api/_as_gen/matplotlib.figure.Figure.html"
                        f"#matplotlib.figure.Figure.{name}"))
    for name in _members(Axes):
        entries.append((f"matplotlib.axes.Axes.{name}", "py:method",
                        f"api/_as_gen/matplotlib.axes.Axes.{name}.html"
                        f"#matplotlib.axes.Axes.{name}"))
    for name, _, kind in _public("matplotlib.pyplot"):
        entries.append((f"matplotlib.pyplot.{name}", f"py:{kind}",
                        f"api/_as_gen/matplotlib.pyplot.{name}.html#matplotlib.pyplot.{name}"))
    entries.append(("matplotlib.animation.PillowWriter", "py:class",
                    "api/_as_gen/matplotlib.animation.PillowWriter.html"
                    "#matplotlib.animation.PillowWriter"))
    write("matplotlib", matplotlib.__version__, entries)


def control_inventory() -> None:
    import control

    entries = [("control", "py:module", "index.html#module-control")]
    for name, obj, kind in _public("control"):
        entries.append((f"control.{name}", f"py:{kind}",
                        f"generated/control.{name}.html#control.{name}"))
        if kind == "class":
            for member in _members(obj):
                entries.append((f"control.{name}.{member}", "py:method",
                                f"generated/control.{name}.html#control.{name}.{member}"))
    for name, _, kind in _public("control.flatsys"):
        entries.append((f"control.flatsys.{name}", f"py:{kind}",
                        f"generated/control.flatsys.{name}.html#control.flatsys.{name}"))
    write("control", control.__version__, entries)


if __name__ == "__main__":
    python_inventory()
    numpy_inventory()
    scipy_inventory()
    matplotlib_inventory()
    control_inventory()
    for path in sorted(HERE.glob("*.inv")):
        print(f"{path.name}: {path.stat().st_size} bytes")
