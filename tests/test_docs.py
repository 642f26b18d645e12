"""The documentation site builds with warnings as errors, and says what it should.

``sphinx -W`` runs once per test session (the fixture ``docs_build`` of ``conftest.py``),
in a subprocess, on a copy of ``docs/`` and ``examples/`` in a temporary directory.  The
build executes every example and the notebook (about a minute and a half on one core).
The assertions read the HTML.
"""

import argparse
import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: one worker builds the site once for all the tests (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group("docs")


@pytest.fixture(scope="session")
def site(docs_build):
    return docs_build[0]


def text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def visible(html: str) -> str:
    """The text of a page without its tags, scripts and styles."""
    html = re.sub(r"<(script|style)\b.*?</\1>", "", html, flags=re.S)
    return re.sub(r"<[^>]+>", "", html)


def images(html: str) -> list[str]:
    return re.findall(r'<img[^>]*\ssrc="([^"]+)"', html)


def api_generator():
    """``docs/_ext/bbtool_api.py``, the generator of the API pages."""
    spec = importlib.util.spec_from_file_location("bbtool_api", ROOT / "docs" / "_ext" /
                                                  "bbtool_api.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_api_has_one_page_per_module_with_its_table(site):
    modules = api_generator().all_modules()
    assert "bbtool.loops.diagram" in modules and "bbtool.sim.batch" in modules
    for name in modules:
        page = site / "api" / f"{name}.html"
        assert page.exists(), name
    index = visible(text(site / "api" / "index.html"))
    for layer in ("Foundations", "The paper", "Designs", "Simulation engines", "Studies"):
        assert layer in index, layer
    # each module with the first sentence of its docstring
    assert re.search(r"bbtool\.design\.observer\s+--?\s+Time-varying Luenberger observer", index)
    sweep = text(site / "api" / "bbtool.studies.sweep.html")
    assert 'class="autosummary' in sweep  # the table of contents of the module
    link = r'<a class="reference internal" href="#bbtool\.studies\.sweep\.run_sweep"'
    assert re.search(link, sweep)
    for name in ("bbtool.paper.exact.exact_angle", "bbtool.loops.diagram.simulate",
                 "bbtool.paper.planning.NominalTrajectory",
                 "bbtool.plots.closed_loop.plot_tracking",
                 "bbtool.paper.silverman.controllability_report",
                 "bbtool.plots.planning.figure_2"):
        module = name.rsplit(".", 1)[0]
        assert f'id="{name}"' in text(site / "api" / f"{module}.html"), name


def test_api_documents_every_name_once(site):
    ids: dict[str, str] = {}
    for page in sorted((site / "api").glob("*.html")):
        for name in re.findall(r'<dt class="sig sig-object py" id="([^"]+)"', text(page)):
            assert name not in ids, f"{name} documented in {ids.get(name)} and {page.name}"
            ids[name] = page.name
    assert len(ids) > 300
    # the package page lists what it re-exports, linking to where it is documented
    package = text(site / "api" / "bbtool.html")
    assert 'href="bbtool.loops.diagram.html#bbtool.loops.diagram.simulate"' in package
    assert "id=\"bbtool.simulate\"" not in package


def test_api_pages_render_numpydoc_and_no_literal_options(site):
    for page in sorted((site / "api").glob("*.html")):
        shown = visible(text(page))
        for option in ("no-members:", ":members:", ":show-inheritance:", ".. auto",
                       ":undoc-members:"):
            assert option not in shown, (page.name, option)
    diagram = text(site / "api" / "bbtool.loops.diagram.html")
    assert "Parameters" in diagram and "Returns" in diagram
    assert "|theta|" in visible(diagram)  # |theta| is an absolute value, not a substitution


def test_api_links_to_python_control_numpy_and_matplotlib(site):
    pages = "".join(text(p) for p in (site / "api").glob("*.html"))
    for target in ("https://python-control.readthedocs.io/en/0.10.2/generated/control.",
                   "https://matplotlib.org/stable/api/_as_gen/matplotlib.figure.Figure.html",
                   "https://numpy.org/doc/stable/reference/generated/numpy.ndarray.html"):
        assert f'href="{target}' in pages, target


@pytest.mark.parametrize(
    ("page", "targets"),
    [
        ("model", ["bbtool.paper.model.state_derivative", "bbtool.paper.model.plant_system"]),
        ("planning", ["bbtool.paper.references.psi_polynomial",
                      "bbtool.paper.exact.exact_angle",
                      "bbtool.paper.planning.approximate_angle",
                      "bbtool.paper.planning.nominal_torque"]),
        ("linearization", ["bbtool.paper.ltv.BallBeamLTV",
                           "bbtool.paper.silverman.controllability_matrix"]),
        ("feedback", ["bbtool.design.feedback.paper_state_gains",
                      "bbtool.design.feedback.StateFeedback"]),
        ("observer", ["bbtool.design.observer.paper_observer_gains",
                      "bbtool.design.observer.ObserverGains"]),
    ],
)
def test_each_paper_section_links_its_equations_to_functions(site, page, targets):
    html = text(site / "paper" / f"{page}.html")
    assert re.search(r"eq\. \(\d\)", html)
    for target in targets:
        module = target.rsplit(".", 1)[0]
        assert f'href="../api/{module}.html#{target}"' in html, target


def test_every_gallery_page_has_a_figure_and_a_real_thumbnail(site):
    examples = sorted(p.stem for p in (ROOT / "examples").glob("*.py"))
    gallery = text(site / "auto_examples" / "index.html")
    for name in examples:
        page = text(site / "auto_examples" / f"{name}.html")
        figures = [src for src in images(page) if f"sphx_glr_{name}_" in src]
        assert figures, f"the gallery page of {name} shows no figure"
        for src in figures:
            assert (site / "auto_examples" / src).resolve().stat().st_size > 10_000, src
        thumbnail = site / "_images" / f"sphx_glr_{name}_thumb.png"
        assert f"sphx_glr_{name}_thumb.png" in gallery and thumbnail.exists(), name
    # thumbnails are the examples' figures, not sphinx-gallery's placeholder
    assert "no_image" not in gallery
    executed = text(site / "auto_examples" / "block_diagram.html")
    assert "saturating controller: max |tau - tau*|" in executed  # its printed output


def test_notebook_page_is_executed_with_math_and_images(site):
    page = text(site / "notebooks" / "explore.html")
    # the $...$ of the markdown cells are math, not literal dollars
    assert page.count('class="math notranslate nohighlight"') >= 10
    assert "$t_f - t_i$" not in visible(page)
    assert "mathjax" in page.lower()
    sections = re.split(r'<section id="', page)[1:]
    named = {s.split('"', 1)[0]: s for s in sections}
    assert {"maneuver-duration", "pole-locations", "designs-compared", "explore"} <= set(named)
    # every section shows what its code cells computed (the build executed the notebook)
    assert re.search(r"t_f-t_i .*conv\s+2\.2 ", visible(named["maneuver-duration"]), re.S)
    assert images(named["pole-locations"]), "the studies' figure"
    assert re.search(r"paper\s+True", visible(named["designs-compared"]))
    assert images(named["designs-compared"]), "the design comparison's figure"
    assert images(named["explore"]), "the explorer's static fallback"
    assert len(images(page)) >= 4
    for src in images(page):
        assert (site / "notebooks" / src).resolve().exists(), src


def test_no_page_contains_a_path_of_the_build_machine(docs_build):
    site, work = docs_build
    machine = [str(work), str(ROOT), str(Path.home()), str(Path(sys.executable).parent)]
    for page in site.rglob("*.html"):
        html = text(page)
        for path in machine:
            assert path not in html, (page.relative_to(site), path)
        assert not re.search(r"(?<![\w.])/(?:tmp|home|root|work)/\w", visible(html)), page


def test_no_page_loads_a_script_from_another_host(site):
    """MathJax (and every other script) is served by the site itself: it reads offline."""
    pages = list(site.rglob("*.html"))
    assert len(pages) > 20
    for page in pages:
        html = text(page)
        for tag in re.findall(r"<script\b[^>]*>", html):
            assert not re.search(r'src="(?:https?:)?//', tag), (page.relative_to(site), tag)
    notebook = text(site / "notebooks" / "explore.html")
    loaded = re.findall(r'<script[^>]*src="([^"]*mathjax[^"]*)"', notebook, flags=re.I)
    assert loaded, "the notebook page loads MathJax"
    for src in loaded:
        assert (site / "notebooks" / src.split("?")[0]).resolve().is_file(), src


def test_cli_page_lists_every_subcommand_and_option(site):
    from bbtool.cli.main import SUBCOMMANDS, build_parser, command_name

    page = text(site / "cli.html")
    names = [command_name(add) for add in SUBCOMMANDS]
    assert len(names) >= 9
    for name in names:
        assert f'<section id="bbtool-{name}"' in page, name
    simulate = page.split('<section id="bbtool-simulate"', 1)[1].split(
        '<section id="bbtool-reproduce"', 1)[0]
    parser = build_parser("simulate")
    sub = next(a for a in parser._actions if a.dest == "command").choices["simulate"]
    for action in sub._actions:
        if action.help == argparse.SUPPRESS:  # hidden options are not documented
            continue
        for option in action.option_strings:
            if option.startswith("--") and option != "--help":
                assert option in visible(simulate), option


def test_guides_are_collected_by_glob(site):
    guides = text(site / "guides.html")
    for guide in sorted((ROOT / "docs" / "guides").iterdir()):
        if guide.suffix in (".md", ".rst"):
            assert f'href="guides/{guide.stem}.html"' in guides, guide.name
