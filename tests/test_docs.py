"""The documentation site builds with warnings as errors, and says what it should.

``sphinx-build -W`` runs in a subprocess on a copy of ``docs/`` and ``examples/`` in a
temporary directory (the gallery and the notebook copy are generated into the source
tree, which must stay clean).  The assertions read the HTML: the API reference documents
the public functions, the paper pages link equations to them, the gallery and the
notebook are there.
"""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ("_build", "auto_examples", "notebooks", "sg_execution_times.rst")

pytest.importorskip("sphinx")
pytest.importorskip("numpydoc")
pytest.importorskip("sphinx_gallery")
pytest.importorskip("myst_nb")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    work = tmp_path_factory.mktemp("docs")
    shutil.copytree(ROOT / "docs", work / "docs", ignore=shutil.ignore_patterns(*GENERATED))
    shutil.copytree(ROOT / "examples", work / "examples")
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    html = work / "html"
    done = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         str(work / "docs"), str(html)],
        env=env, capture_output=True, text=True, timeout=300,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return html


def text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def test_api_reference_documents_the_public_functions(site):
    api = text(site / "api.html")
    for name in ("bbtool.exact.exact_angle", "bbtool.diagram.simulate",
                 "bbtool.planning.NominalTrajectory", "bbtool.plots.closed_loop.plot_tracking",
                 "bbtool.silverman.controllability_report", "bbtool.plots.planning.figure_2"):
        assert f'id="{name}"' in api, name
    # numpydoc rendered the sections, and |theta| is an absolute value, not a substitution
    assert "Parameters" in api and "Returns" in api
    assert "|theta|" in re.sub(r"<[^>]+>", "", api)


@pytest.mark.parametrize(
    ("page", "targets"),
    [
        ("model", ["bbtool.model.state_derivative", "bbtool.model.plant_system"]),
        ("planning", ["bbtool.planning.psi_polynomial", "bbtool.exact.exact_angle",
                      "bbtool.planning.approximate_angle", "bbtool.planning.nominal_torque"]),
        ("linearization", ["bbtool.ltv.BallBeamLTV", "bbtool.silverman.controllability_matrix"]),
        ("feedback", ["bbtool.feedback.paper_state_gains", "bbtool.feedback.StateFeedback"]),
        ("observer", ["bbtool.observer.paper_observer_gains", "bbtool.observer.ObserverGains"]),
    ],
)
def test_each_paper_section_links_its_equations_to_functions(site, page, targets):
    html = text(site / "paper" / f"{page}.html")
    assert re.search(r"eq\. \(\d\)", html)
    for target in targets:
        assert f'href="../api.html#{target}"' in html, target


def test_gallery_and_notebook_are_rendered(site):
    gallery = text(site / "auto_examples" / "index.html")
    assert "block_diagram" in gallery and "rank_checks" in gallery
    executed = text(site / "auto_examples" / "block_diagram.html")
    assert "saturating controller: max |tau - tau*|" in executed  # its printed output
    assert (site / "notebooks" / "explore.html").exists()
