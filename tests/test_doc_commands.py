"""The commands printed in README.md and the documentation pages do what the pages say.

A command line of a ``bash`` code block (Markdown fence or reST ``code-block``) that
starts with ``bbtool`` and carries a comment ``# exit N`` is run, and must exit with
status N.  Every number written after ``# exit N`` and in the comment lines that follow
the command (``# bbtool: error: ... 3.169 s ...``) must be printed by the command, to the
precision it is written with: a figure the command no longer gives fails the test.
Commands without an ``# exit`` comment are shown, not checked (keep the checked ones
cheap: they run in CI).  The commands run in-process through :func:`bbtool.cli.main` (the
``bbtool`` script is ``sys.exit(main())``; ``tests/test_cli.py`` runs the real entry points).
"""

import re
import shlex
from pathlib import Path

import pytest

from bbtool.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
         *sorted((ROOT / "docs").glob("*.rst")), *sorted((ROOT / "docs" / "guides").glob("*"))]
PAGES = [p for p in PAGES if p.suffix in (".md", ".rst")]

EXIT = re.compile(r"#\s*exit\s+(\d+)\b:?(.*)$")
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e-?\d+)?(?![\w.])")


def bash_blocks(text: str, suffix: str) -> list[list[str]]:
    """The lines of every bash code block of a Markdown or reST page."""
    if suffix == ".md":
        return [block.splitlines() for block in
                re.findall(r"^\s*```(?:bash|console|sh)\n(.*?)^\s*```", text, re.M | re.S)]
    blocks, lines = [], text.splitlines()
    for i, line in enumerate(lines):
        if re.match(r"\s*\.\. (code-block|code|sourcecode)::\s*(bash|console|sh)\s*$", line):
            body = []
            for following in lines[i + 1:]:
                if following.strip() and not following.startswith((" ", "\t")):
                    break
                body.append(following)
            blocks.append(body)
    return blocks


def stated_commands(path: Path) -> list[tuple[str, int, list[str]]]:
    """``(command, exit status, numbers stated)`` of the checked commands of a page."""
    found = []
    for block in bash_blocks(path.read_text(encoding="utf-8"), path.suffix):
        for i, raw in enumerate(block):
            line = raw.strip().removeprefix("$ ")
            if not line.startswith("bbtool "):
                continue
            command, _, comment = line.partition("#")
            match = EXIT.search("#" + comment) if comment else None
            if match is None:
                continue
            stated = [match.group(2)]
            for following in block[i + 1:]:
                if not following.strip().startswith("#"):
                    break
                stated.append(following.strip()[1:])
            numbers = [n for text in stated for n in NUMBER.findall(text)]
            found.append((command.strip(), int(match.group(1)), numbers))
    return found


CASES = [(path, *case) for path in PAGES for case in stated_commands(path)]


def printed(number: str, output: str) -> bool:
    """Whether ``output`` prints ``number`` to the precision it is written with."""
    value = float(number)
    decimals = len(number.split(".")[1].split("e")[0]) if "." in number else 0
    tolerance = 0.5 * 10.0 ** -decimals * (1 + 1e-9)
    if "e" in number:
        tolerance = abs(value) * 1e-9
    return any(abs(float(n) - value) <= tolerance
               or abs(abs(float(n)) - abs(value)) <= tolerance  # "k1 reaches -1384.7": sign kept
               for n in NUMBER.findall(output))


def test_the_parser_reads_commands_statuses_and_figures(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("```bash\nbbtool rank --json   # exit 0: margin 0.0243\n"
                    "# and 2.027 s\nbbtool plan\n```\n\n```python\nbbtool x  # exit 3\n```\n")
    assert stated_commands(page) == [("bbtool rank --json", 0, ["0.0243", "2.027"])]
    rst = tmp_path / "page.rst"
    rst.write_text(".. code-block:: bash\n\n   bbtool gains   # exit 2: k1 -1384.7\n\nText\n")
    assert stated_commands(rst) == [("bbtool gains", 2, ["-1384.7"])]
    assert printed("2.027", "at 2.027279355 s") and not printed("2.02", "at 2.027 s")
    assert printed("0.3091", '"x_final": [0.3090742993]') and not printed("1130", "1131.2")


def test_the_pages_state_commands():
    assert len(CASES) >= 8, [case[1] for case in CASES]
    assert {path.name for path, *_ in CASES} >= {"README.md", "closed_loops.md",
                                                 "rig_montecarlo.md"}


@pytest.mark.parametrize(
    ("path", "command", "status", "numbers"), CASES,
    ids=[f"{path.name}:{command[7:40]}" for path, command, *_ in CASES],
)
def test_stated_exit_status_and_figures(path, command, status, numbers, tmp_path, capsys,
                                        monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = main(shlex.split(command)[1:])
    captured = capsys.readouterr()
    output = captured.out + captured.err
    where = f"{path.relative_to(ROOT)}: {command}"
    assert code == status, f"{where}: exit {code}\n{output[-2000:]}"
    missing = [n for n in numbers if not printed(n, output)]
    assert not missing, f"{where}: does not print {missing}\n{output[-3000:]}"
