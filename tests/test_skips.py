"""No silent skips: a test is skipped only for a missing optional third-party extra, named.

A broken import of bbtool's own code must fail, never show as a skip.  So every
``pytest.importorskip`` in the tests names a third-party module and gives the reason
"needs the '<extra>' extra" with an extra of ``pyproject.toml``; no test imports a bbtool
module under ``try: ... except ImportError``; and every other skip says what it needs.
"""

import ast
import re
import tomllib
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
EXTRAS = set(tomllib.loads((TESTS.parent / "pyproject.toml").read_text())
             ["project"]["optional-dependencies"])
NEEDS_EXTRA = re.compile(r"needs the '([\w-]+)' extra")


def _calls(tree, name: str):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and ast.unparse(node.func) == name:
            yield node


def _keyword(call: ast.Call, name: str):
    return next((k.value for k in call.keywords if k.arg == name), None)


def _sources():
    return sorted(TESTS.glob("test_*.py")) + [TESTS / "conftest.py"]


def importorskip_problems(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    problems = []
    for call in _calls(tree, "pytest.importorskip"):
        where = f"{path.name}:{call.lineno}"
        module = call.args[0] if call.args else None
        if isinstance(module, ast.Constant) and str(module.value).split(".")[0] == "bbtool":
            problems.append(f"{where}: skips on bbtool's own module {module.value!r}")
        reason = _keyword(call, "reason")
        text = reason.value if isinstance(reason, ast.Constant) else ""
        found = NEEDS_EXTRA.search(str(text))
        if found is None or found.group(1) not in EXTRAS:
            problems.append(f"{where}: the reason names no extra of pyproject.toml ({text!r})")
    return problems


def guarded_bbtool_imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    problems = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Try):
            continue
        caught = {ast.unparse(h.type) for h in node.handlers if h.type is not None}
        if not caught & {"ImportError", "ModuleNotFoundError"}:
            continue
        for stmt in node.body:
            for inner in ast.walk(stmt):
                names = []
                if isinstance(inner, ast.Import):
                    names = [a.name for a in inner.names]
                elif isinstance(inner, ast.ImportFrom) and not inner.level:
                    names = [inner.module or ""]
                if any(n.split(".")[0] == "bbtool" for n in names):
                    problems.append(f"{path.name}:{inner.lineno}: a bbtool import under "
                                    "'except ImportError'")
    return problems


def unexplained_skips(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    problems = []
    for call in _calls(tree, "pytest.mark.skipif"):
        if _keyword(call, "reason") is None:
            problems.append(f"{path.name}:{call.lineno}: skipif without a reason")
    for call in _calls(tree, "pytest.skip"):
        if not call.args and _keyword(call, "reason") is None:
            problems.append(f"{path.name}:{call.lineno}: skip without a reason")
    return problems


@pytest.mark.parametrize("check", [importorskip_problems, guarded_bbtool_imports,
                                   unexplained_skips])
def test_no_silent_skips(check):
    problems = [p for path in _sources() for p in check(path)]
    assert problems == [], "\n".join(problems)


def test_the_checks_see_a_silent_skip(tmp_path):
    bad = tmp_path / "test_bad.py"
    bad.write_text(
        "import pytest\n"
        "pytest.importorskip('bbtool.sim.steppers')\n"
        "pytest.importorskip('sympy', reason=\"needs the 'nonesuch' extra\")\n"
        "try:\n    from bbtool.plots import planning\nexcept ImportError:\n    planning = None\n"
        "@pytest.mark.skipif(True)\ndef test_x():\n    pytest.skip()\n"
    )
    assert len(importorskip_problems(bad)) == 3  # bbtool's module, no reason; unknown extra
    assert len(guarded_bbtool_imports(bad)) == 1
    assert len(unexplained_skips(bad)) == 2
