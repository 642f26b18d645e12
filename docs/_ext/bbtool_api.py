"""The API reference of the bbtool documentation, one page per module, written at build.

Every module of :mod:`bbtool` (found by walking the package, so a new module gets its page
without editing the docs; the command line :mod:`bbtool.cli` has its own page, generated
from the argparse parsers) gets ``api/<module>.rst``: the module docstring, an autosummary
table of its public names, then each of them once.  A name a module re-exports from
another module (``bbtool.simulate`` is :func:`bbtool.loops.diagram.simulate`) is listed in a
table that links to the module that defines it and is not documented again, so no object
is documented twice.  ``api/index.rst`` lists the modules by layer.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from pathlib import Path


def layers() -> tuple[tuple[str, tuple[str, ...]], ...]:
    """The package's layers, bottom to top (:data:`bbtool.LAYERS`): (title, modules)."""
    import bbtool

    modules = all_modules()
    out = [("The package", ("bbtool",))]
    for package, title in bbtool.LAYERS:
        prefix = f"bbtool.{package}"
        out.append((title, tuple(m for m in modules if m == prefix or m.startswith(prefix + "."))))
    return tuple(out)


#: Not in the API reference: the command line (its page is generated from the parsers).
EXCLUDED_PREFIXES = ("bbtool.cli", "bbtool.__main__")


def all_modules() -> list[str]:
    """Every importable module of bbtool outside :data:`EXCLUDED_PREFIXES`, sorted."""
    import bbtool

    names = ["bbtool"]
    for info in pkgutil.walk_packages(bbtool.__path__, "bbtool."):
        if info.name.startswith(EXCLUDED_PREFIXES) or info.name.rsplit(".", 1)[-1][0] == "_":
            continue
        names.append(info.name)
    return sorted(names)


def _public_names(module) -> list[str]:
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n in vars(module) if not n.startswith("_")]
    return list(names)


def _documented_data(modname: str) -> set[str]:
    """Module-level names with a ``#:`` doc comment (what ``automodule :members:`` shows)."""
    from sphinx.pycode import ModuleAnalyzer

    try:
        docs = ModuleAnalyzer.for_module(modname).find_attr_docs()
    except Exception:  # a module without source
        return set()
    return {name for (scope, name) in docs if scope == ""}


def classify(modname: str) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """``(own, reexported)`` of a module: ``(name, directive)`` of the names it defines,
    in source order, and ``(name, qualified name of the definition)`` of the names it only
    re-exports.  Its names are those of ``__all__`` and its constants with a ``#:`` doc
    comment."""
    module = importlib.import_module(modname)
    data_docs = _documented_data(modname)
    own: list[tuple[str, str]] = []
    reexported: list[tuple[str, str]] = []
    names = _public_names(module)
    # a constant with a doc comment is documented (and can be referred to) even when the
    # module's __all__ leaves it out
    names += sorted(n for n in data_docs if n not in names and not n.startswith("_"))
    for name in names:
        try:
            obj = getattr(module, name)
        except AttributeError:
            continue
        if inspect.ismodule(obj):
            continue
        routine = inspect.isroutine(obj) or hasattr(obj, "__wrapped__")  # lru_cache'd too
        if inspect.isclass(obj) or (callable(obj) and routine):
            home = getattr(obj, "__module__", modname)
            if home != modname:
                if home.startswith("bbtool"):
                    reexported.append((name, f"{home}.{getattr(obj, '__qualname__', name)}"))
                continue
            if inspect.isclass(obj):
                directive = "autoexception" if issubclass(obj, BaseException) else "autoclass"
            else:
                directive = "autofunction"
            own.append((name, directive))
        elif name in data_docs:
            own.append((name, "autodata"))
    order = {name: i for i, name in enumerate(vars(module))}
    if getattr(module, "__file__", None):
        try:
            source = inspect.getsource(module)
        except OSError:
            source = ""
        order = {name: source.find(f"\n{kw}{name}") for name, _ in own
                 for kw in ("def ", "class ", "") if source.find(f"\n{kw}{name}") >= 0}
    own.sort(key=lambda item: order.get(item[0], 1 << 30))
    return own, reexported


def module_page(modname: str) -> str:
    """The reST of ``api/<modname>.rst``."""
    own, reexported = classify(modname)
    title = f"``{modname}``"
    lines = [f".. _api-{modname}:", "", title, "=" * len(title), "",
             f".. automodule:: {modname}", "", f".. currentmodule:: {modname}", ""]
    if own:
        lines += [".. rubric:: Contents", "", ".. autosummary::", ""]
        lines += [f"   {name}" for name, _ in own]
        lines.append("")
    if reexported:  # full names, outside the module (autosummary wants no module prefix)
        lines += [".. currentmodule:: None", "",
                  ".. rubric:: Re-exported here, documented where they are defined", "",
                  ".. autosummary::", ""]
        lines += [f"   ~{target}" for _, target in reexported]
        lines += ["", f".. currentmodule:: {modname}", ""]
    for name, directive in own:
        lines += [f".. {directive}:: {name}"]
        if directive in ("autoclass", "autoexception"):
            lines += ["   :members:", "   :show-inheritance:"]
        lines.append("")
    return "\n".join(lines)


def summary(modname: str) -> str:
    """The first sentence of a module's docstring (its line in the API index)."""
    doc = inspect.getdoc(importlib.import_module(modname)) or ""
    first = " ".join(doc.split("\n\n", 1)[0].split())
    sentence = re.split(r"(?<!\bsec)(?<!\beq)(?<!e\.g)(?<!i\.e)\.\s+(?=[A-Z])", first)[0]
    return sentence.rstrip(".") + "." if sentence else ""


def index_page(modules: list[str]) -> str:
    """The reST of ``api/index.rst``: a section per layer, each module with its summary."""
    lines = ["API reference", "=============", "",
             "One page per module, layer by layer from the bottom up (see",
             ":doc:`../architecture`); each page opens with a table of its public names.  The",
             "names most scripts need are also importable from ``bbtool`` itself",
             "(:doc:`bbtool`).  The command line has its own page, :doc:`../cli`.", ""]
    placed = set()
    groups = [(caption, [n for n in names if n in modules]) for caption, names in layers()]
    rest = [n for n in modules if n not in {m for _, names in groups for m in names}]
    if rest:
        groups.append(("Other modules", rest))
    for caption, present in groups:
        placed.update(present)
        lines += [caption, "-" * len(caption), "",
                  ".. toctree::", "   :hidden:", "   :maxdepth: 1", f"   :caption: {caption}", ""]
        lines += [f"   {n}" for n in present] + [""]
        for name in present:
            lines += [f"* :doc:`{name}` -- {summary(name)}"]
        lines.append("")
    return "\n".join(lines)


def write_api_pages(docs: Path) -> list[str]:
    """Write ``docs/api/*.rst`` (only files whose text changed, so rebuilds stay incremental)
    and return the module names."""
    target = docs / "api"
    target.mkdir(exist_ok=True)
    modules = all_modules()
    pages = {f"{m}.rst": module_page(m) for m in modules}
    pages["index.rst"] = index_page(modules)
    for stale in target.glob("*.rst"):
        if stale.name not in pages:
            stale.unlink()
    for name, text in pages.items():
        path = target / name
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
    return modules
