"""Fast start-up: the analysis commands never import python-control.

``import control`` costs seconds (it imports scipy.signal and matplotlib.pyplot); only the
commands that build IO systems (``simulate``, ``reproduce``, ``sweep``) may pay for it.
Each command runs in-process through :func:`bbtool.cli.main`, in a fresh interpreter so
that the test suite's own imports do not interfere, which then reports the modules
loaded.  The same child checks that the command really did its work (its CSV exists).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import contextlib, io, json, sys
from bbtool.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    status = main(sys.argv[1:])
print(json.dumps({"status": status,
                  "modules": sorted(m for m in sys.modules if m.split(".")[0] in
                                    ("control", "matplotlib", "scipy"))}))
"""

COMMANDS = [
    ["plan", "--exact"],
    ["plan", "--exact", "--plot", "{tmp}/plan.png"],
    ["rank"],
    ["rank", "--plot", "{tmp}/rank.png"],
    ["gains", "--design", "ltv"],
    ["gains", "--plot", "{tmp}/gains.png"],
]


def _loaded_modules(argv, tmp_path):
    argv = [a.format(tmp=tmp_path) for a in argv] + ["--out", str(tmp_path / "out.csv")]
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    done = subprocess.run(
        [sys.executable, "-c", CHILD, *argv], env=env, capture_output=True, text=True,
        timeout=120, check=True,
    )
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["status"] == 0, done.stderr
    assert (tmp_path / "out.csv").stat().st_size > 0
    return set(report["modules"])


@pytest.mark.parametrize("argv", COMMANDS, ids=" ".join)
def test_analysis_commands_do_not_import_python_control(argv, tmp_path):
    modules = _loaded_modules(argv, tmp_path)
    assert "control" not in modules
    assert "matplotlib.pyplot" not in modules  # figures are bare Figures, saved with Agg


def test_rank_needs_no_scipy(tmp_path):
    # scipy.optimize alone costs about 0.4 s; it is only needed to locate a sign change of
    # a design's denominator, which the paper's maneuver does not have.
    assert not {m for m in _loaded_modules(["rank"], tmp_path) if m.startswith("scipy")}


def test_the_child_would_see_python_control(tmp_path):
    # The check above can fail: simulate builds IO systems and so imports control.
    assert "control" in _loaded_modules(["simulate", "--controller", "state",
                                         "--samples", "41"], tmp_path)
