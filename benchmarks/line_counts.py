"""Lines of bbtool per layer at git revisions, for before/after comparisons of its size.

Run from the repository root::

    python benchmarks/line_counts.py 3eb9fff HEAD

For each revision: the ``.py`` files under ``bbtool/`` grouped by layer (the subpackage,
in the order of ``bbtool.LAYERS``; ``(top)`` for ``bbtool/__init__.py`` and
``__main__.py``), their number, all their lines, and their code lines (not blank, not
only a comment, not in a docstring).  A module of a revision from before the layer
subpackages (e.g. ``bbtool/feedback.py``) is counted in the layer git's rename detection
finds it moved to by ``--to`` (default HEAD), else in the layer of the module of the same
file name there; a module that did neither stays in ``(flat)``.
"""

from __future__ import annotations

import argparse
import ast
import io
import subprocess
import sys
import tokenize

LAYERS = ("base", "paper", "design", "sim", "loops", "plots", "files", "studies", "cli")


def git(*args: str) -> str:
    return subprocess.run(["git", *args], capture_output=True, text=True, check=True).stdout


def code_lines(source: str) -> int:
    """Lines holding a token other than a comment or a docstring."""
    docstrings: set[int] = set()
    for node in ast.walk(ast.parse(source)):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
            value = body[0].value
            if isinstance(value, ast.Constant) and isinstance(value.value, str):
                docstrings.update(range(value.lineno, value.end_lineno + 1))
    lines: set[int] = set()
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT,
            tokenize.DEDENT, tokenize.ENDMARKER}  # fmt: skip
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type not in skip:
            lines.update(range(token.start[0], token.end[0] + 1))
    return len(lines - docstrings)


def layer_of(path: str, renames: dict[str, str]) -> str:
    parts = renames.get(path, path).split("/")
    if len(parts) > 2:
        return parts[1]
    return "(top)" if parts[1] in ("__init__.py", "__main__.py") else "(flat)"


def count(rev: str, to: str) -> dict[str, list[int]]:
    renames = {}
    for line in git("diff", "-M", "--name-status", rev, to, "--", "bbtool").splitlines():
        fields = line.split("\t")
        if fields[0].startswith("R"):
            renames[fields[1]] = fields[2]
    moved = {}  # a flat module rewritten beyond rename detection: by its file name
    for path in git("ls-tree", "-r", "--name-only", to, "bbtool").split():
        if path.count("/") == 2:
            moved.setdefault(path.rsplit("/", 1)[1], path)
    table: dict[str, list[int]] = {}
    for path in git("ls-tree", "-r", "--name-only", rev, "bbtool").split():
        if path.endswith(".py"):
            source = git("show", f"{rev}:{path}")
            if path.count("/") == 1 and path not in renames and "__" not in path:
                renames[path] = moved.get(path.split("/")[1], path)
            row = table.setdefault(layer_of(path, renames), [0, 0, 0])
            row[0] += 1
            row[1] += source.count("\n")
            row[2] += code_lines(source)
    return table


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("revisions", nargs="+")
    parser.add_argument("--to", default="HEAD", help="the layout the modules are mapped to")
    args = parser.parse_args(argv)
    tables = {rev: count(rev, args.to) for rev in args.revisions}
    names = [n for n in ("(top)", *LAYERS, "(flat)") if any(n in t for t in tables.values())]
    print(f"{'layer':8s}" + "".join(f" | {rev[:12]:>12s} files, lines, code" for rev in tables))
    for name in [*names, "total"]:
        cells = []
        for table in tables.values():
            row = ([sum(r[i] for r in table.values()) for i in range(3)] if name == "total"
                   else table.get(name, [0, 0, 0]))  # fmt: skip
            cells.append(f" | {row[0]:5d} {row[1]:6d} {row[2]:6d}{'':15s}")
        print(f"{name:8s}" + "".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
