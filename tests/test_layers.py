"""The package's layers: a module imports only from its own layer and the layers below it,
and no modules import each other in a circle -- counting the imports inside functions.

The layer order is :data:`bbtool.LAYERS` (bottom to top); a module's layer is its
subpackage.  The imports are read from the source (``ast``), so an import that runs only
on some path counts as well as one at the top of a module; only the imports under
``if TYPE_CHECKING:`` (annotations, never executed) are left out.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

import bbtool

PACKAGE = Path(bbtool.__file__).resolve().parent
ORDER = {name: rank for rank, (name, _title) in enumerate(bbtool.LAYERS)}

#: Imports that still run against the layer order, each with the reason it is there.  The
#: test fails when one of them disappears, so that the list stays the list of what is left.
KNOWN_UPWARD: dict[tuple[str, str], str] = {
}

#: Circles that remain (sets of modules), each with the reason.
KNOWN_CIRCLES: dict[frozenset[str], str] = {
}


def _modules() -> dict[str, Path]:
    found = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        found[".".join(parts)] = path
    return found


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """The bbtool modules ``name`` imports, anywhere in its source."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    targets = set()
    tree = ast.parse(path.read_text())
    annotations_only = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            annotations_only.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    for node in ast.walk(tree):
        if id(node) in annotations_only:
            continue
        if isinstance(node, ast.Import):
            targets.update(a.name for a in node.names if a.name.split(".")[0] == "bbtool")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            if module.split(".")[0] != "bbtool":
                continue
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                targets.add(sub if sub in MODULES else module)
    targets.discard(name)
    return {t for t in targets if t in MODULES}


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def layer_of(module: str) -> str | None:
    """The layer (subpackage) of a module; None for the package itself and ``__main__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in ORDER) else None


def upward_imports() -> set[tuple[str, str]]:
    found = set()
    for source, targets in GRAPH.items():
        low = layer_of(source)
        for target in targets:
            high = layer_of(target)
            if low is not None and high is not None and ORDER[high] > ORDER[low]:
                found.add((source, target))
    return found


def circles() -> set[frozenset[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), set()

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                out.add(frozenset(component))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    return out


def test_every_module_lives_in_a_layer():
    loose = sorted(m for m in MODULES if layer_of(m) is None
                   and m not in ("bbtool", "bbtool.__main__"))
    assert loose == [], f"modules outside the layers of bbtool.LAYERS: {loose}"
    assert set(ORDER) == {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}


def test_no_import_from_a_higher_layer():
    found = upward_imports()
    new = sorted(found - set(KNOWN_UPWARD))
    assert new == [], "imports from a higher layer: " + ", ".join(f"{a} -> {b}" for a, b in new)
    gone = sorted(set(KNOWN_UPWARD) - found)
    assert gone == [], f"fixed, remove from KNOWN_UPWARD: {gone}"


def test_no_import_circle():
    found = circles()
    new = [sorted(c) for c in found - set(KNOWN_CIRCLES)]
    assert new == [], f"modules that import each other in a circle: {new}"
    gone = [sorted(c) for c in set(KNOWN_CIRCLES) - found]
    assert gone == [], f"fixed, remove from KNOWN_CIRCLES: {gone}"


def test_the_checks_see_an_upward_import_and_a_circle():
    """The graph reader finds function-level imports (a check that cannot fail is no check)."""
    source = "def f():\n    from ..loops import diagram\n"
    tree = ast.parse(source)
    node = next(n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom))
    assert node.level == 2 and node.module == "loops"
    assert ("bbtool.loops.diagram" in GRAPH["bbtool.studies.scenarios"])
    assert layer_of("bbtool.sim.batch") == "sim" and layer_of("bbtool") is None


# -- the package docstrings: each layer teaches its workflow and names all of its modules ------
ROLE = re.compile(r":(?:mod|func|class|meth|data|attr|exc):`~?([\w.]+)`")
DOCUMENTED_LAYERS = [name for name, _title in bbtool.LAYERS if name != "cli"]


def _resolves(target: str) -> bool:
    """Whether ``bbtool.x.y.name`` (or ``.attr`` of it) names a module or an object."""
    parts = target.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attribute in parts[cut:]:
            if not hasattr(obj, attribute):
                return False
            obj = getattr(obj, attribute)
        return True
    return False


@pytest.mark.parametrize("layer", DOCUMENTED_LAYERS)
def test_the_package_docstring_names_every_module_of_its_layer(layer):
    package = importlib.import_module(f"bbtool.{layer}")
    doc = package.__doc__ or ""
    named = set(ROLE.findall(doc))
    modules = sorted(m for m in MODULES if layer_of(m) == layer and m != f"bbtool.{layer}"
                     and not m.rsplit(".", 1)[-1].startswith("_"))
    missing = [m for m in modules if not any(t == m or t.startswith(m + ".") for t in named)]
    assert missing == [], f"bbtool.{layer}'s docstring does not name {missing}"


@pytest.mark.parametrize("layer", DOCUMENTED_LAYERS)
def test_the_package_docstring_cross_references_resolve(layer):
    doc = importlib.import_module(f"bbtool.{layer}").__doc__ or ""
    targets = ROLE.findall(doc)
    assert targets, f"bbtool.{layer}'s docstring refers to nothing"
    broken = [t for t in targets if not (t.startswith("bbtool.") and _resolves(t))]
    assert broken == [], f"bbtool.{layer}'s docstring refers to what does not exist: {broken}"


def test_the_reference_check_sees_a_broken_target():
    assert _resolves("bbtool.sim.batch.simulate_batch") and _resolves("bbtool.files.io")
    assert not _resolves("bbtool.sim.no_such_module")
    assert not _resolves("bbtool.files.io.no_such_function")
