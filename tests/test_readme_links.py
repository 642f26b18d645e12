"""Every image and relative link of README.md and of the Markdown pages of the docs points
to a file of the repository.

Paths are relative to the page that holds them; they must exist and, in a git checkout,
must not be ignored by ``.gitignore`` (the README's figures were once ignored by a
``figures/`` pattern and so never committed).  URLs (``scheme://``, ``mailto:``) and
in-page anchors (``#...``) are not paths.  Pages of the docs may also link pages that the
build generates (the gallery, the notebook copy).
"""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PAGES = [ROOT / "README.md", ROOT / "benchmarks" / "README.md",
         *sorted((ROOT / "docs").rglob("*.md"))]
PAGES = [p for p in PAGES if "_build" not in p.parts and "auto_examples" not in p.parts]
#: pages the documentation build writes (linked from the docs' sources)
GENERATED = ("docs/auto_examples/", "docs/notebooks/")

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


def repository_paths() -> list[tuple[str, str]]:
    """``(page, path relative to the repository root)`` of every link of every page."""
    found = []
    for page in PAGES:
        for target in readme_paths(page.read_text(encoding="utf-8")):
            path = (page.parent / target).resolve().relative_to(ROOT).as_posix()
            found.append((page.relative_to(ROOT).as_posix(), path))
    return found


LINKS = repository_paths()


def test_the_link_parser_finds_images_links_and_skips_urls():
    text = ("![Fig](docs/a.png) see [the code](bbtool/x.py#L3), [site](https://x.org/a.png),"
            " [top](#figures), [mail](mailto:a@b.c)")
    assert readme_paths(text) == ["docs/a.png", "bbtool/x.py"]


def test_readme_shows_a_figure_and_the_guides_show_the_figures():
    assert sum(p.endswith(".png") for p in readme_paths(README)) >= 1
    guides = [path for page, path in LINKS if page.startswith("docs/guides/")]
    assert sum(p.endswith(".png") for p in guides) >= 9


@pytest.mark.parametrize(("page", "path"), sorted(set(LINKS)))
def test_linked_path_exists(page, path):
    if path.startswith(GENERATED):
        return
    assert (ROOT / path).exists(), f"{page} links to {path}, which is not in the repository"


@pytest.mark.skipif(
    shutil.which("git") is None or not (ROOT / ".git").exists(), reason="not a git checkout"
)
def test_linked_paths_are_not_git_ignored():
    paths = sorted({path for _, path in LINKS if not path.startswith(GENERATED)})
    done = subprocess.run(
        ["git", "check-ignore", "--no-index", *paths], cwd=ROOT, capture_output=True, text=True
    )
    assert done.returncode in (0, 1), done.stderr  # 1: none of them is ignored
    assert done.stdout.split() == []
