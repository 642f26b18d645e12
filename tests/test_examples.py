"""Every example script and notebook runs headless and produces what it says.

Scripts run in a subprocess (MPLBACKEND=Agg) with an output directory; notebooks run with
nbclient on the python3 kernel.  The assertions are on what they print and write.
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


def test_block_diagram(tmp_path):
    out = run_script(EXAMPLES / "block_diagram.py", tmp_path)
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
    png = tmp_path / "block_diagram.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rank_checks(tmp_path):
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
    assert (tmp_path / "rank_checks.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_every_script_has_a_test():
    tested = {"block_diagram.py", "rank_checks.py", "robustness.py", "sampled_data.py"}
    assert {p.name for p in SCRIPTS} <= tested, "add a test for the new example script"


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(notebook, tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("BBTOOL_EXAMPLES_OUT", str(tmp_path))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(notebook, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    text = "".join(
        output.get("text", "")
        for cell in nb.cells
        if cell.cell_type == "code"
        for output in cell.get("outputs", [])
        if output.get("output_type") == "stream"
    )
    errors = [
        output
        for cell in nb.cells
        if cell.cell_type == "code"
        for output in cell.get("outputs", [])
        if output.get("output_type") == "error"
    ]
    assert not errors
    if notebook.name == "explore.ipynb":
        check_explore(text, tmp_path)


def check_explore(text, out_dir):
    (line,) = [x for x in text.splitlines() if x.startswith("SUMMARY ")]
    summary = json.loads(line[len("SUMMARY ") :])
    assert Path(summary["figure"]) == out_dir / "explore.png"
    assert (out_dir / "explore.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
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
    assert summary["seconds"] < 60


def test_robustness(tmp_path):
    out = run_script(EXAMPLES / "robustness.py", tmp_path)
    rows = re.findall(r"actual m = (\S+) kg, (without|integral)[^:]*: r\(15 s\) = (\S+) m, "
                      r"converged (True|False)", out)
    assert {(m, kind): converged for m, kind, _, converged in rows} == {
        ("0.105", "without"): "False",
        ("0.105", "integral"): "True",
        ("0.12", "without"): "False",
        ("0.12", "integral"): "True",
    }, out
    assert (tmp_path / "integral_action.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sampled_data(tmp_path):
    out = run_script(EXAMPLES / "sampled_data.py", tmp_path)
    # the state feedback still converges when sampled every 50 ms, not every 100 ms
    assert "largest converging sample time, state feedback: 0.05 s" in out, out
    assert "state feedback, Ts = 0.1 s: not converged" in out, out
    assert "largest converging sample time, output feedback:" in out, out
