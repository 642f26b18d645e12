"""Every image and relative link of README.md points to a file of the repository.

Paths must exist and, in a git checkout, must not be ignored by ``.gitignore`` (the
README's figures were once ignored by a ``figures/`` pattern and so never committed).
URLs (``scheme://``, ``mailto:``) and in-page anchors (``#...``) are not paths.
"""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()

#: ``[text](target)`` and ``![alt](target)``, target up to whitespace or ``)``
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def readme_paths(text: str) -> list[str]:
    """Relative paths of the Markdown links and images in ``text``, anchors dropped."""
    paths = []
    for target in LINK.findall(text):
        if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) or target.startswith("#"):
            continue
        paths.append(target.split("#", 1)[0])
    return paths


def test_the_link_parser_finds_images_links_and_skips_urls():
    text = ("![Fig](docs/a.png) see [the code](bbtool/x.py#L3), [site](https://x.org/a.png),"
            " [top](#figures), [mail](mailto:a@b.c)")
    assert readme_paths(text) == ["docs/a.png", "bbtool/x.py"]


def test_readme_shows_its_figures():
    assert sum(p.endswith(".png") for p in readme_paths(README)) >= 9


@pytest.mark.parametrize("path", sorted(set(readme_paths(README))))
def test_readme_path_exists(path):
    assert (ROOT / path).exists(), f"README.md links to {path}, which is not in the repository"


@pytest.mark.skipif(
    shutil.which("git") is None or not (ROOT / ".git").exists(), reason="not a git checkout"
)
def test_readme_paths_are_not_git_ignored():
    paths = sorted(set(readme_paths(README)))
    done = subprocess.run(
        ["git", "check-ignore", "--no-index", *paths], cwd=ROOT, capture_output=True, text=True
    )
    assert done.returncode in (0, 1), done.stderr  # 1: none of them is ignored
    assert done.stdout.split() == []
