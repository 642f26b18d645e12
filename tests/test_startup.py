"""Fast start-up: the analysis commands never import python-control.

``import control`` costs seconds (it imports scipy.signal and matplotlib.pyplot); only the
commands that build IO systems (``simulate``, ``reproduce``, ``sweep``) may pay for it.
Each command runs in-process through :func:`bbtool.cli.main`, in a fresh interpreter so
that the test suite's own imports do not interfere, which then reports the modules
loaded.  The same child checks that the command really did its work (its CSV exists).
Each command's child runs once for all the tests that read it.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: one worker runs each command's child once for all the tests (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group("startup")

CHILD = """
import contextlib, io, json, sys
from bbtool.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    status = main(sys.argv[1:])
print(json.dumps({"status": status,
                  "modules": sorted(m for m in sys.modules if m.split(".")[0] in
                                    ("control", "matplotlib", "scipy", "bbtool", "tomllib",
                                     "multiprocessing"))}))
"""

COMMANDS = [
    ["plan", "--exact"],
    ["plan", "--exact", "--plot", "{tmp}/plan.png"],
    ["rank"],
    ["rank", "--plot", "{tmp}/rank.png"],
    ["gains", "--design", "ltv"],
    ["gains", "--plot", "{tmp}/gains.png"],
]
#: The commands the other tests run: one that builds IO systems, one with a config file.
SIMULATE = ["simulate", "--controller", "state", "--samples", "41"]
CONFIG = ["plan", "--config", "{tmp}/c.toml"]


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


@pytest.fixture(scope="module")
def children(tmp_path_factory):
    """``children(argv)``: the set of modules loaded by that command's child, run once (in its
    own fresh interpreter and directory) for all the tests that read it."""
    loaded = {}

    def modules(argv):
        if tuple(argv) not in loaded:
            directory = tmp_path_factory.mktemp("child")
            if argv == CONFIG:
                (directory / "c.toml").write_text("[maneuver]\nr_final = 0.4\n",
                                                  encoding="utf-8")
            loaded[tuple(argv)] = _loaded_modules(argv, directory)
        return loaded[tuple(argv)]

    return modules


@pytest.mark.parametrize("argv", COMMANDS, ids=" ".join)
def test_analysis_commands_do_not_import_python_control(argv, children):
    modules = children(argv)
    assert "control" not in modules
    assert "matplotlib.pyplot" not in modules  # figures are bare Figures, saved with Agg


def test_rank_needs_no_scipy(children):
    # scipy.optimize alone costs about 0.4 s; it is only needed to locate a sign change of
    # a design's denominator, which the paper's maneuver does not have.
    assert not {m for m in children(["rank"]) if m.startswith("scipy")}


def test_the_child_would_see_python_control(children):
    # The check above can fail: simulate builds IO systems and so imports control.
    assert "control" in children(SIMULATE)


def test_a_command_builds_and_imports_its_own_subcommand_only(children):
    # the parser of the other subcommands, and the modules behind their defaults (the
    # sweep grids, the chunk size of bbtool.studies.distributed, the rig, the atlas grids), are
    # neither built nor imported; nor is the TOML parser without --config
    modules = children(["plan", "--exact"])
    assert {m for m in modules if m.startswith("bbtool.cli.")} == {
        "bbtool.cli.common", "bbtool.cli.main", "bbtool.cli.plan"}
    skipped = {"bbtool.studies.sweep", "bbtool.studies.atlas", "bbtool.studies.distributed",
               "bbtool.loops.rig",
               "bbtool.studies.scenarios", "tomllib", "multiprocessing"}
    assert not modules & skipped


def test_the_toml_parser_is_imported_for_a_config_file(children):
    # the check above can fail: --config needs tomllib
    assert "tomllib" in children(CONFIG)


def test_one_subcommand_parser_or_all_of_them():
    from bbtool.cli import SUBCOMMANDS, build_parser
    from bbtool.cli.main import command_name

    def commands(parser):
        (action,) = [a for a in parser._actions if a.dest == "command"]
        return list(action.choices)

    names = [command_name(add) for add in SUBCOMMANDS]
    assert names == ["plan", "rank", "gains", "simulate", "reproduce", "sweep", "atlas",
                     "montecarlo", "compare", "export"]
    assert commands(build_parser()) == names
    assert commands(build_parser("rank")) == ["rank"]
    # the parser of one subcommand parses its arguments as the whole parser does
    argv = ["rank", "--samples", "11", "--t-f", "4"]
    assert vars(build_parser("rank").parse_args(argv)) == vars(build_parser().parse_args(argv))
