"""Every example script and notebook runs headless and produces what it says.

The documentation build executes every script (sphinx-gallery, MPLBACKEND=Agg, with an
output directory as its argument, and an error fails the build): the tests read what each
printed from the gallery's generated page and the files it wrote from that directory, so
the scripts run once for the site and for their tests (the fixture ``docs_build`` of
``conftest.py``).  One script also runs in a subprocess, as a user runs it.  Notebooks run
with nbclient on the python3 kernel, with a probe cell appended.  The assertions are on
what they print and write.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))
NOTEBOOKS = sorted(EXAMPLES.glob("*.ipynb"))


#: the tests that read the documentation build run in its worker (pytest --dist loadgroup)
GALLERY = pytest.mark.xdist_group("docs")
PNG = b"\x89PNG\r\n\x1a\n"
#: a block of printed output on a page sphinx-gallery generates (reST, indented 4 spaces)
OUTPUT_BLOCK = re.compile(
    r"^\.\. rst-class:: sphx-glr-script-out\n\n \.\. code-block:: none\n\n((?:    .*\n|\n)*)",
    re.M,
)


@pytest.fixture(scope="module")
def gallery(docs_build):
    """``gallery(name)``: (what ``examples/<name>.py`` printed, the directory it wrote to)
    when the documentation build executed it."""
    work = docs_build[1]

    def run(name):
        page = (work / "docs" / "auto_examples" / f"{name}.rst").read_text(encoding="utf-8")
        blocks = OUTPUT_BLOCK.findall(page)
        assert blocks, f"the gallery page of {name} shows no output"
        printed = ["\n".join(line[4:] for line in block.rstrip("\n").splitlines()) + "\n"
                   for block in blocks]
        return "".join(printed), work / "docs" / "_build" / "gallery_out"

    return run


def run_script(path, out_dir):
    env = {**os.environ, "MPLBACKEND": "Agg", "BBTOOL_EXAMPLES_OUT": str(out_dir)}
    proc = subprocess.run(
        [sys.executable, str(path), str(out_dir)],
        capture_output=True,
        text=True,
        timeout=180,
        env=env,
        cwd=out_dir,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    return proc.stdout


def test_the_examples_are_there():
    names = {p.name for p in SCRIPTS} | {p.name for p in NOTEBOOKS}
    assert {"block_diagram.py", "rank_checks.py", "explore.ipynb"} <= names


@GALLERY
def test_block_diagram(gallery):
    out, written = gallery("block_diagram")
    # the loops built by hand are bbtool's loops
    for kind in ("state", "output"):
        match = re.search(rf"{kind} loop by hand .*max \|difference\| = (\S+)", out)
        assert match and float(match.group(1)) < 1e-9, out
    # the saturating controller respects its limit, and the weaker one loses the ball
    match = re.search(
        r"saturating controller: max \|tau - tau\*\| = (\S+) N m \(limit (\S+) N m", out
    )
    assert match and float(match.group(1)) <= float(match.group(2)) + 1e-12, out
    assert re.search(r"limit 0\.05 N m: diverged at t = \S+ s: \|r\| reached the beam-end", out)
    rows = dict(
        re.findall(
            r"^(paper \(eq\. \(5\) planner\)|saturated correction|degree-9 planner)"
            r"\s+\S+\s+\S+\s+(True|False)$",
            out,
            flags=re.M,
        )
    )
    assert rows == {
        "paper (eq. (5) planner)": "True",
        "saturated correction": "True",
        "degree-9 planner": "True",
    }, out
    assert (written / "block_diagram.png").read_bytes()[:8] == PNG


def test_rank_checks_run_as_a_user_runs_it(tmp_path):
    out = run_script(EXAMPLES / "rank_checks.py", tmp_path)
    assert "frozen-time test and Silverman-Meadows disagree as expected: True" in out
    assert re.search(
        r"rotating b\(t\).*frozen Kalman rank ctrb 2 .*Silverman-Meadows rank ctrb 1", out
    )
    assert re.search(
        r"A = 0, b\(t\) = \(1, t\).*frozen Kalman rank ctrb 1 .*"
        r"Silverman-Meadows rank ctrb 2",
        out,
    )
    assert "ball and beam uniformly controllable: True, observable: True" in out
    assert "control.ctrb rank of the frozen pair at t = 3 s: 4" in out
    assert (tmp_path / "rank_checks.png").read_bytes()[:8] == PNG


@GALLERY
def test_compare_designs(gallery):
    out, written = gallery("compare_designs")
    match = re.search(r"vs control\.lqr: max \|difference\| = (\S+)", out)
    assert match and float(match.group(1)) < 1e-8, out
    rows = dict(re.findall(r"^  (paper|ltv|lqr) +converged (True|False)\s+ISE r", out, re.M))
    # the LTV design ends 2.5 mm off but still moving: not settled over the last second
    assert rows == {"paper": "True", "ltv": "False", "lqr": "True"}, out
    fractions = {
        name: float(value)
        for name, value in re.findall(r"^  (paper|ltv|lqr) .*fraction converged (\S+)", out, re.M)
    }
    assert set(fractions) == {"paper", "ltv", "lqr"}
    assert all(0 <= f <= 1 for f in fractions.values())
    best = max(fractions, key=fractions.get)
    assert f"largest region of attraction (output feedback): {best}" in out
    assert (written / "compare_designs.png").read_bytes()[:8] == PNG


def test_every_script_has_a_test():
    tested = {"block_diagram.py", "rank_checks.py", "compare_designs.py", "robustness.py",
              "sampled_data.py", "tracking.py", "through_origin.py"}
    assert {p.name for p in SCRIPTS} <= tested, "add a test for the new example script"


#: Appended to explore.ipynb by the test (the notebook itself prints no harness output):
#: calls the explorer's callback as the sliders would and reports the studies as JSON.
EXPLORE_PROBE = """
import json as _json
_run = show_run(-3.0, 0.05, 0.0, 3.5, "paper", "state")
show_run(-2.0, 0.1, 0.1, 0.5, "paper", "state")  # too fast a maneuver: refused, printed
print("PROBE " + _json.dumps({
    "durations": {str(k): v for k, v in by_duration.items()},
    "poles": {str(k): v for k, v in by_pole.items()},
    "run": {"poles": list(_run.scenario.poles), "x0": list(_run.scenario.x0),
            "r0": float(_run.response.outputs["r"][0]),
            "r_final": float(_run.response.outputs["r"][-1]),
            "axes": len(_run.figure.axes)},
    "sliders": [w.description for w in explorer.kwargs_widgets],
    "compared": {r["design"]: r for r in comparison.rows},
}))
"""


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(notebook, tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat", reason="needs the 'test' extra")
    nbclient = pytest.importorskip("nbclient", reason="needs the 'test' extra")
    monkeypatch.setenv("BBTOOL_EXAMPLES_OUT", str(tmp_path))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(notebook, as_version=4)
    original = len(nb.cells)
    if notebook.name == "explore.ipynb":
        nb.cells.append(nbformat.v4.new_code_cell(EXPLORE_PROBE))
    client = nbclient.NotebookClient(
        nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    outputs = [
        output for cell in nb.cells[:original] if cell.cell_type == "code"
        for output in cell.get("outputs", [])
    ]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    if notebook.name == "explore.ipynb":
        probe = "".join(o.get("text", "") for o in nb.cells[-1].outputs)
        check_explore(probe, outputs, tmp_path)


def check_explore(probe, outputs, out_dir):
    (line,) = [x for x in probe.splitlines() if x.startswith("PROBE ")]
    summary = json.loads(line[len("PROBE ") :])
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "SUMMARY" not in text and "wrote" not in text  # no harness output, no files
    assert list(out_dir.iterdir()) == []
    # the figures are inline: the study's pyplot figure and the bare Figure of one run
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 2
    widget_views = [o for o in outputs if "application/vnd.jupyter.widget-view+json"
                    in o.get("data", {})]
    assert len(widget_views) == 1
    assert summary["sliders"] == ["poles [1/s]", "r(0) - r* [m]", "θ(0) - θ* [rad]",
                                  "t_f - t_i [s]", "design", "controller"]
    # the callback ran the run it was asked for: x(0) = x*(0) + (0.05, 0, 0, 0)
    run = summary["run"]
    # plot_tracking: r, theta, tau and the two tracking errors, each on its own axes
    assert run["poles"] == [-3.0] * 4 and run["axes"] == 5
    assert run["x0"] == pytest.approx([0.85, 0.0, 0.0, 0.0], abs=1e-12)
    assert run["r0"] == pytest.approx(0.85, abs=1e-12)
    assert run["r_final"] == pytest.approx(0.3, abs=5e-3)
    assert "not possible: maneuver infeasible" in probe
    # the designs compared: the table's rows, the LQR ahead under mismatch
    compared = summary["compared"]
    assert list(compared) == ["paper", "ltv", "lqr"]
    assert all(row["fraction_converged"] is None for row in compared.values())
    assert (compared["lqr"]["fraction_converged_mismatch"]
            > compared["paper"]["fraction_converged_mismatch"])
    durations = sorted(summary["durations"], key=float)  # slow maneuvers last
    rows = [summary["durations"][d] for d in durations]
    assert len(rows) >= 3 and all(row["converged"] for row in rows)
    # faster maneuvers: larger centripetal force, tracking error and exact-vs-approximate gap
    for key in ("centripetal_force_max", "peak_tracking_error"):
        values = [row[key] for row in rows]
        assert values == sorted(values, reverse=True), (key, values)
    gaps = [row["exact_gap"] for row in rows]
    if all(g is not None for g in gaps):
        assert gaps == sorted(gaps, reverse=True)
        # the gap is of the order of the neglected centripetal force (NOTES.md: eq. (6)
        # is good for slow maneuvers)
        assert gaps[-1] < 1e-3 < gaps[0]
    # faster poles: smaller tracking error from t_i on, larger peak torque
    poles = sorted(summary["poles"], key=float)  # most negative first
    rows = [summary["poles"][p] for p in poles]
    errors = [row["peak_tracking_error"] for row in rows]
    torques = [row["peak_torque"] for row in rows]
    assert errors == sorted(errors) and torques == sorted(torques, reverse=True)


@GALLERY
def test_tracking(gallery):
    out, written = gallery("tracking")
    assert len(re.findall(r"^  (?:state|output) feedback .*converged True", out, re.M)) == 2, out
    for name in ("harmonic", "waypoints"):
        assert (written / f"tracking_{name}.png").read_bytes()[:8] == PNG
    match = re.search(r"in (\S+) s \(max \|theta\*\| = (\S+) rad\); eq\. \(5\) needs (\S+) s", out)
    assert match, out
    duration, peak, paper = map(float, match.groups())
    assert peak <= 0.1 and duration < 0.85 * paper


@GALLERY
def test_through_origin(gallery):
    out, written = gallery("through_origin")
    assert "min rank ctrb 4, obsv 4" in out and "eq. (4) refuses it" in out
    assert "state feedback, default x(0): converged True" in out
    assert re.search(r"default \(t_end 8 s\), r_final -0.3 m: .*converged False", out)
    assert re.search(r"t_end 11 s, r_final -0.3 m: .*converged True", out)
    assert re.search(r"observer poles -8, r_final -0.3 m: .*converged True", out)
    assert re.search(r"to rest at r = 0 .*converged True", out)
    assert (written / "through_origin.png").read_bytes()[:8] == PNG


@GALLERY
def test_robustness(gallery):
    out, written = gallery("robustness")
    rows = re.findall(r"actual m = (\S+) kg, (without|integral)[^:]*: r\(15 s\) = (\S+) m, "
                      r"converged (True|False)", out)
    assert {(m, kind): converged for m, kind, _, converged in rows} == {
        ("0.105", "without"): "False",
        ("0.105", "integral"): "True",
        ("0.12", "without"): "False",
        ("0.12", "integral"): "True",
    }, out
    assert (written / "integral_action.png").read_bytes()[:8] == PNG


@GALLERY
def test_sampled_data(gallery):
    out, _ = gallery("sampled_data")
    # the state feedback settles (all four errors over the last second) when sampled
    # every 10 ms, not every 20 ms
    assert "largest converging sample time, state feedback: 0.01 s" in out, out
    assert "state feedback, Ts = 0.02 s: not converged" in out, out
    assert "largest converging sample time, output feedback:" in out, out


def test_notebooks_are_stored_without_outputs():
    """The documentation build executes the notebook; stored outputs would only go stale."""
    for notebook in NOTEBOOKS:
        cells = json.loads(notebook.read_text(encoding="utf-8"))["cells"]
        code = [cell for cell in cells if cell["cell_type"] == "code"]
        assert code and all(cell["outputs"] == [] for cell in code), notebook.name
        assert all(cell["execution_count"] is None for cell in code), notebook.name
