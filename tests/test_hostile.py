"""Regression tests of the second reliability round: the holes an outside attack found.

Each class of hole has its cases here: numbers too large for a double, outputs that
must be all-or-nothing (staging, SIGTERM, standard output), paths that must not be
written (symbolic links, read-only files, the configuration file), figures independent
of the caller's matplotlib configuration, runs that would take forever, and API
arguments of the wrong type or shape.  A failing command must exit 2 with one line
``bbtool: error: ...`` and leave the directory as it was.
"""

from __future__ import annotations

import argparse
import io as stdio
import math
import os
import re
import signal
import subprocess
import sys
import textwrap

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import bbtool  # noqa: E402
import bbtool.files.io as bbio  # noqa: E402
from bbtool.base.errors import (  # noqa: E402
    BBToolError,
    ConfigError,
    ParameterError,
    PoleError,
)
from bbtool.base.parameters import Maneuver, PlantParameters  # noqa: E402
from bbtool.base.poles import MAX_SIMULATED_POLE  # noqa: E402
from bbtool.cli import build_parser, main  # noqa: E402
from bbtool.cli.common import EXIT_DIVERGED, EXIT_NOT_CONVERGED  # noqa: E402
from bbtool.cli.main import EXIT_INTERRUPTED, EXIT_TERMINATED  # noqa: E402
from bbtool.design.feedback import StateFeedback  # noqa: E402
from bbtool.files.config import MAX_CONFIG_BYTES, load_config  # noqa: E402
from bbtool.paper.model import state_derivative  # noqa: E402
from bbtool.paper.planning import NominalTrajectory  # noqa: E402
from bbtool.plots.style import figure_formats  # noqa: E402
from bbtool.studies.scenarios import Scenario  # noqa: E402
from bbtool.studies.sweep import MAX_RUNS, check_sweep_size  # noqa: E402

from .test_fuzz_cli import stand_in_for_the_exact_planner  # noqa: E402

PREFIX = "bbtool: error: "
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def snapshot(directory) -> dict[str, bytes | str]:
    """Every entry (links as their target, not followed), file contents byte for byte."""
    out: dict[str, bytes | str] = {}
    for root, dirs, files in os.walk(directory):
        for name in dirs + files:
            path = os.path.join(root, name)
            key = os.path.relpath(path, directory)
            if os.path.islink(path):
                out[key] = f"-> {os.readlink(path)}"
            elif os.path.isfile(path):
                with open(path, "rb") as handle:
                    out[key] = handle.read()
            else:
                out[key] = "<dir>"
    return out


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "old.csv").write_bytes(b"t,x\n0.0,1.0\n")
    return tmp_path


@pytest.fixture
def refused(capsys, here):
    """``refused(argv, *fragments)``: status 2, one line with every fragment, nothing changed."""

    def check(argv, *fragments):
        before = snapshot(here)
        code = main([str(a) for a in argv])
        captured = capsys.readouterr()
        assert code == 2, (argv, code, captured.err)
        assert captured.out == ""
        err = captured.err
        assert err.startswith(PREFIX) and err.count("\n") == 1 and err.endswith("\n"), err
        assert "internal error" not in err
        for fragment in fragments:
            assert fragment in err, (fragment, err)
        assert snapshot(here) == before, "a failing run changed the directory"
        return err

    return check


def run_bbtool(args, cwd, **kwargs) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=ROOT, MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, "-m", "bbtool", *args], cwd=cwd, env=env, capture_output=True,
        timeout=120, **kwargs,
    )


# -- numbers too large for a double ---------------------------------------------------------
@pytest.mark.parametrize("digits, fragment", [
    (401, "too large for double precision"),
    (5001, "an integer has more than"),
])
def test_toml_integers_beyond_a_double(refused, here, digits, fragment):
    (here / "c.toml").write_text(f"[maneuver]\nt_f = 1{'0' * (digits - 1)}\n")
    with pytest.raises(ConfigError, match=fragment):
        load_config(here / "c.toml")
    refused(["plan", "--config", "c.toml"], "config file 'c.toml'", fragment)


@pytest.mark.parametrize("make", [
    lambda: PlantParameters(m=10**400),
    lambda: Maneuver(r_init=10**400),
    lambda: PlantParameters(g="9.81"),
    lambda: Maneuver(t_f=None),
])
def test_parameters_refuse_what_is_not_a_double(make):
    with pytest.raises(ParameterError, match="must be a (positive )?finite number"):
        make()


def test_config_files_are_capped(refused, here):
    (here / "huge.toml").write_bytes(b"# " + b"x" * MAX_CONFIG_BYTES + b"\n")
    refused(["plan", "--config", "huge.toml"], "is larger than 1024 KiB")
    if os.path.exists("/dev/zero"):  # an endless file: refused after 1 MiB, not read forever
        refused(["plan", "--config", "/dev/zero"], "'/dev/zero' is larger than 1024 KiB")


def test_initial_states_the_model_cannot_represent(refused):
    refused(["simulate", "--controller", "state", "--x0", "0.8", "1e200", "0", "0",
             "--samples", "5"], "x0: r_dot = 1e+200 is beyond what the model can represent",
            "at most 1e+06")
    refused(["simulate", "--controller", "output", "--xhat0", "0.8", "0", "0", "-1e7",
             "--samples", "5"], "xhat0: theta_dot = -1e+07")


def test_the_model_turns_an_overflowed_angle_into_nan_not_an_exception():
    """math.sin(inf) raises; the divergence check needs NaN instead."""
    derivative = state_derivative([0.8, 1e300, math.inf, 0.0], 0.0, PlantParameters())
    assert math.isnan(derivative[1]) and math.isnan(derivative[3])
    assert derivative[0] == 1e300


@pytest.mark.parametrize("argv, fragment", [
    (["rank", "--g", "1e300"], "rank: the Silverman-Meadows matrices: ctrb_det is not finite"),
    (["gains", "--g", "1e300"], "is not finite at t = 1 s"),
    (["plan", "--r-init", "1e300", "--r-final", "1e300", "--beam-length", "1e301"],
     "plan: tau_ref is not finite"),
])
def test_non_finite_results_are_refused_before_anything_is_written(refused, argv, fragment):
    """rank --g 1e300 wrote 'inf' determinants with status 0 (and ranks 0 and 2)."""
    for outputs in (["--out", "g.csv"], ["--json", "--out", "g.csv"], ["--plot", "g.png"]):
        refused([*argv, "--samples", "5", *outputs], fragment)


# -- staged outputs: all or nothing ----------------------------------------------------------
def test_a_failing_output_keeps_the_others_from_being_written(refused):
    """'plan --plot ok.png --out /dev/full' exited 2 but wrote ok.png."""
    if not os.path.exists("/dev/full"):
        pytest.skip("needs /dev/full (Linux)")
    refused(["plan", "--samples", "5", "--plot", "ok.png", "--out", "/dev/full"],
            "cannot write '/dev/full': no space left on device")


class FullStream(stdio.StringIO):
    def flush(self):
        raise OSError(28, "No space left on device")


@pytest.mark.parametrize("stream", [None, FullStream()], ids=["closed", "full"])
def test_standard_output_that_cannot_be_written(refused, monkeypatch, stream):
    monkeypatch.setattr(sys, "stdout", stream)
    refused(["plan", "--samples", "5", "--json", "--out", "new.csv"],
            "cannot write standard output: ")


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
def test_standard_output_errors_from_a_shell(tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT, MPLBACKEND="Agg")
    for redirect, reason in (("> /dev/full", "no space left on device"), (">&-", "it is closed")):
        proc = subprocess.run(
            f"{sys.executable} -m bbtool plan --json --samples 3 {redirect}", shell=True,
            cwd=tmp_path, env=env, stderr=subprocess.PIPE, timeout=120,
        )
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.decode() == f"{PREFIX}cannot write standard output: {reason}\n"
    assert os.listdir(tmp_path) == []


def test_sigterm_while_staging_cleans_up_and_exits_143(tmp_path):
    """A real SIGTERM from another process, after the first output is staged."""
    script = textwrap.dedent(
        """
        import sys, time
        import bbtool.files.io
        from bbtool.cli import main
        stage = bbtool.files.io.OutputSet.csv
        def slow(self, path, columns):
            stage(self, path, columns)
            print("staged", flush=True)
            time.sleep(60)
        bbtool.files.io.OutputSet.csv = slow
        sys.exit(main(["plan", "--samples", "5", "--out", "a.csv", "--json"]))
        """
    )
    env = dict(os.environ, PYTHONPATH=ROOT, MPLBACKEND="Agg")
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert proc.stdout.readline() == b"staged\n"
        assert [n for n in os.listdir(tmp_path) if n.endswith(".tmp")]  # really staged
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == EXIT_TERMINATED == 143, err
    assert out == b"" and err == b""
    assert os.listdir(tmp_path) == []  # no a.csv, no temporary file


@pytest.mark.parametrize("signum, status", [(signal.SIGTERM, EXIT_TERMINATED),
                                            (signal.SIGINT, EXIT_INTERRUPTED)])
def test_an_interrupted_reproduce_changes_nothing(capsys, here, monkeypatch, signum, status):
    """SIGTERM and Ctrl-C in the middle of staging: the old set stays, byte for byte."""
    stand_in_for_the_exact_planner(monkeypatch, real_calls=0)
    figs = here / "figs"
    figs.mkdir()
    (figs / "summary.json").write_text('{"old": true}\n')
    (figs / "figure2.csv").write_text("t,old\n")
    before = snapshot(here)
    stage, staged = bbio.OutputSet.csv, []

    def interrupted(self, path, columns):
        stage(self, path, columns)
        staged.append(path)
        if len(staged) == 2:
            os.kill(os.getpid(), signum)

    monkeypatch.setattr(bbio.OutputSet, "csv", interrupted)
    previous = signal.getsignal(signal.SIGTERM)
    assert main(["reproduce", "--out", "figs", "--samples", "5"]) == status
    assert signal.getsignal(signal.SIGTERM) == previous  # main put the handler back
    assert len(staged) == 2 and snapshot(here) == before
    assert capsys.readouterr().out == ""


def test_a_new_reproduce_directory_is_removed_when_the_run_fails(capsys, here, monkeypatch):
    stand_in_for_the_exact_planner(monkeypatch, real_calls=0)

    def full(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(bbio.os, "fsync", full)
    assert main(["reproduce", "--out", "new/figs", "--samples", "5"]) == 2
    assert "no space left on device" in capsys.readouterr().err
    assert not (here / "new").exists()


def test_temporary_names_fit_the_file_name_limit(capsys, here):
    """A legal 251-character name was refused: its temporary name had 265 characters."""
    name = "x" * 247 + ".csv"
    assert len(name) == 251
    assert main(["plan", "--samples", "3", "--out", name]) == 0
    assert (here / name).read_text().startswith("t,r_ref,")
    assert not [n for n in os.listdir(here) if n.endswith(".tmp")]
    fits = bbio._temporary_name(str(here), "é" * 200 + ".csv")
    assert len(os.fsencode(os.path.basename(fits))) <= bbio.NAME_MAX
    capsys.readouterr()


def test_a_name_longer_than_the_limit_is_one_clear_line(refused):
    refused(["plan", "--samples", "3", "--out", "y" * 256 + ".csv"], "longer than 255 bytes")


# -- paths that must not be written ----------------------------------------------------------
@pytest.mark.skipif(not hasattr(os, "symlink"), reason="needs os.symlink on this platform")
def test_symbolic_links_are_not_written_through(refused, here):
    (here / "victim.csv").write_text("precious\n")
    os.symlink("victim.csv", here / "link.csv")
    refused(["plan", "--samples", "3", "--out", "link.csv"],
            "'link.csv': it is a symbolic link to 'victim.csv'", "in directory '")
    os.symlink("gone/away.png", here / "dangling.png")
    refused(["plan", "--samples", "3", "--plot", "dangling.png"],
            "symbolic link to 'gone/away.png'", os.path.join(str(here), "gone") + "', which "
            "does not exist")


def test_read_only_outputs_and_the_config_file_are_not_replaced(refused, here):
    (here / "locked.csv").write_text("keep\n")
    os.chmod(here / "locked.csv", 0o444)
    try:
        refused(["plan", "--samples", "3", "--out", "locked.csv"],
                "'locked.csv': the existing file is read-only")
    finally:
        os.chmod(here / "locked.csv", 0o644)
    (here / "c.toml").write_text("[plant]\nm = 0.12\n")
    for spelling in ("c.toml", "./c.toml", str(here / "c.toml")):
        refused(["plan", "--samples", "3", "--config", "c.toml", "--out", spelling],
                "it is the --config file this command reads")


# -- figures ------------------------------------------------------------------------------
def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_figures_ignore_the_callers_matplotlib_configuration(capsys, here):
    """A matplotlibrc (here: its settings in rcParams) changed figure size and resolution."""
    assert main(["plan", "--samples", "20", "--plot", "default.png"]) == 0
    with matplotlib.rc_context({"figure.figsize": (2.0, 1.0), "figure.dpi": 30,
                                "savefig.dpi": 20, "font.size": 30, "lines.linewidth": 9}):
        assert main(["plan", "--samples", "20", "--plot", "custom.png"]) == 0
    default, custom = ((here / n).read_bytes() for n in ("default.png", "custom.png"))
    assert png_size(custom) == png_size(default)
    assert custom == default
    capsys.readouterr()


def test_a_matplotlibrc_in_the_working_directory(tmp_path):
    (tmp_path / "matplotlibrc").write_text("figure.figsize: 2, 1\nsavefig.dpi: 17\n")
    proc = run_bbtool(["plan", "--samples", "20", "--plot", "a.png"], tmp_path)
    assert proc.returncode == 0 and proc.stderr == b"", proc.stderr
    width, height = png_size((tmp_path / "a.png").read_bytes())
    assert width > 300 and height > 200  # not the 34 x 17 pixels the rc file asks for


@pytest.mark.parametrize("extension", ["eps", "ps", "pdf", "svg"])
def test_a_successful_plot_prints_nothing_on_stderr(capsys, here, extension):
    assert main(["plan", "--samples", "20", "--plot", f"x.{extension}"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert (here / f"x.{extension}").stat().st_size > 1000


def test_only_formats_that_save_here_are_offered(tmp_path):
    fig = Figure()
    fig.add_subplot().plot([0, 1], [0, 1], alpha=0.5)
    offered = figure_formats(fig)
    assert {"png", "pdf", "svg"} <= set(offered)
    for extension in offered:  # every one of them really saves
        bbio.save_figure(tmp_path / f"f.{extension}", fig)
        assert (tmp_path / f"f.{extension}").stat().st_size > 0
    tex = matplotlib.rcParams["pgf.texsystem"]
    assert ("pgf" in offered) == (__import__("shutil").which(tex) is not None)


def test_pgf_without_tex_is_a_clear_error(refused):
    if "pgf" in figure_formats(Figure()):
        pytest.skip("a TeX installation is present: pgf works here")
    refused(["plan", "--samples", "5", "--plot", "x.pgf"],
            "unsupported figure format '.pgf' (it needs a TeX installation", "png")


# -- long runs -----------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [
    ["simulate", "--controller", "state", "--samples", "5", "--poles", "-1e300", "-1", "-2",
     "-3"],
    ["simulate", "--controller", "state", "--samples", "5", "--poles", "-1e6", "-1", "-2", "-3"],
    ["simulate", "--controller", "output", "--samples", "5", "--observer-poles", "-2e4+1j",
     "-2e4-1j", "-5", "-5"],
    ["sweep", "--r0", "0", "0", "1", "--theta0", "0", "0", "1", "--poles", "-1e5", "-2", "-2",
     "-2"],
])
def test_poles_too_fast_for_the_explicit_solver(refused, argv):
    refused(argv, "too fast to simulate", "too stiff for the explicit solver",
            f"up to {MAX_SIMULATED_POLE:g} 1/s")


@pytest.mark.parametrize("argv", [
    ["simulate", "--controller", "state", "--samples", "5", "--t-end", "1e154"],
    ["sweep", "--r0", "0", "0", "1", "--theta0", "0", "0", "1", "--t-end", "1e154"],
    ["reproduce", "--out", "figs", "--samples", "5", "--t-end", "6e4"],
])
def test_horizons_too_long_for_the_explicit_solver(refused, argv):
    """'sweep --t-end 1e154' ran for ever (found by the fuzz generator)."""
    refused(argv, "too long to simulate with poles up to 2 1/s", "t_end <= 50000 s")


def test_the_horizon_bound_counts_the_fastest_simulated_pole():
    Scenario(t_end=10.0, poles=(-MAX_SIMULATED_POLE, -2.0, -2.0, -2.0))  # 1e5: accepted
    with pytest.raises(PoleError, match=r"t_end <= 10 s"):
        Scenario(t_end=10.5, poles=(-MAX_SIMULATED_POLE, -2.0, -2.0, -2.0))
    Scenario(t_end=1e4, observer_poles=(-20.0,) * 4)  # state feedback: no observer
    with pytest.raises(PoleError, match=r"poles up to 20 1/s"):
        Scenario(controller="output", t_end=1e4, observer_poles=(-20.0,) * 4)


def test_the_fastest_allowed_pole_is_accepted():
    Scenario(poles=(-MAX_SIMULATED_POLE, -2.0, -2.0, -2.0))  # no PoleError
    with pytest.raises(PoleError, match="too fast"):
        Scenario(poles=(-2.0, -2.0, -2.0, -MAX_SIMULATED_POLE * (1 + 1e-9)))


def test_sweep_grids_are_capped_before_allocating(refused, monkeypatch):
    refused(["sweep", "--r0", "-0.1", "0.1", "100000000", "--theta0", "-0.1", "0.1",
             "100000000"], f"--r0: N must be an integer from 1 to {MAX_RUNS}")
    refused(["sweep", "--r0", "-0.1", "0.1", "1000", "--theta0", "-0.1", "0.1", "1000"],
            "1000 x 1000 = 1000000 runs is too large")
    monkeypatch.setattr("bbtool.studies.sweep.available_memory", lambda: 10 * 2**20)
    with pytest.raises(ParameterError, match=r"needs about 20 MiB of memory, more than the 10"):
        check_sweep_size(100, 100)
    check_sweep_size(10, 10)  # 200 KiB fits


# -- API arguments ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def nominal():
    return NominalTrajectory()


@pytest.mark.parametrize("call, fragment", [
    (lambda nom: NominalTrajectory(None, None), "plant must be a bbtool PlantParameters"),
    (lambda nom: NominalTrajectory(PlantParameters(), "paper"), "maneuver must be a bbtool"),
    (lambda nom: StateFeedback(nom, -2), "controller poles must be a sequence of 4 numbers"),
    (lambda nom: StateFeedback(None), "nominal must be a bbtool NominalTrajectory"),
    (lambda nom: nom.derivatives(0.0, order=-1), "order (the highest derivative) must be an "
     "integer >= 0, got -1"),
    (lambda nom: nom.derivatives(0.0, order=1.5), "must be an integer >= 0, got 1.5"),
    (lambda nom: nom.state(None), "t must be a time in seconds"),
    (lambda nom: nom.state(math.nan), "t must be finite times in seconds, got nan"),
    (lambda nom: nom.table([0.0, math.inf]), "t must be finite times"),
    (lambda nom: nom.state("1.0"), "t must be a time in seconds"),
    (lambda nom: StateFeedback(nom).gains(math.nan), "t must be finite times"),
    (lambda nom: Scenario(t_end="8"), "t_end must be a finite time after t_i = 2 s, got '8'"),
    (lambda nom: Scenario(samples=5.0), "samples must be an integer >= 2"),
    (lambda nom: Scenario(poles=-2), "poles must be 4 numbers"),
    (lambda nom: Scenario(plant=None), "plant must be a bbtool PlantParameters"),
    (lambda nom: Scenario(x0=(0.9, 0.0, 0.1)), "x0 must have 4 entries"),
    (lambda nom: load_config(None), "config file must be a path"),
    (lambda nom: load_config(3), "config file must be a path"),
])
def test_public_functions_check_their_arguments(nominal, call, fragment):
    with pytest.raises(BBToolError) as info:
        call(nominal)
    assert isinstance(info.value, ValueError)
    assert fragment in str(info.value), str(info.value)


def test_nominal_values_are_unchanged_by_the_checks(nominal):
    """The checked paths give what they gave: floats, lists and arrays of times alike."""
    t = [0.0, 2.5, 3.0]
    as_array = nominal.state(np.array(t))
    assert np.array_equal(nominal.state(t), as_array)
    assert np.array_equal(np.array([nominal.state(v) for v in t]).T, as_array)
    assert nominal.state(1.0)[0] == 0.8 and nominal.state(np.int64(1))[0] == 0.8


@pytest.fixture(scope="module")
def loop(nominal):
    return bbtool.state_feedback_loop(nominal)


@pytest.mark.parametrize("x0, fragment", [
    ([0.8, 0.0, 0.0], "must have 4 entries"),
    (0.8, "must have 4 entries"),
    (np.full((2, 2), 0.1), "got an array of shape (2, 2)"),
    (None, "must be 4 numbers"),
    ([0.8, math.nan, 0.0, 0.0], "must be finite, got [0.8, nan, 0.0, 0.0]"),
    ([0.8, 0.0, 0.0, 1e7], "is beyond what the model can represent"),
])
def test_simulate_wants_exactly_the_loops_finite_states(loop, x0, fragment):
    """3 numbers ran as 4 with a zero, a scalar was broadcast, None gave 'algebraic loop'."""
    with pytest.raises(ParameterError) as info:
        bbtool.simulate(loop, np.linspace(0.0, 1.0, 3), x0)
    assert "initial_state" in str(info.value) and fragment in str(info.value)


@pytest.mark.parametrize("options, fragment", [
    ({"method": "bogus"}, "method must be one of 'RK45', 'RK23'"),
    ({"rtol": -1.0}, "rtol must be a positive finite number"),
    ({"atol": "small"}, "atol must be a positive finite number"),
])
def test_simulate_checks_its_solver_options(loop, options, fragment):
    with pytest.raises(ParameterError, match=re.escape(fragment)):
        bbtool.simulate(loop, np.linspace(0.0, 1.0, 3), [0.8, 0.0, 0.0, 0.0], **options)


# -- help texts ------------------------------------------------------------------------------
def _subparsers() -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in build_parser()._actions
                 if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def exit_statuses(help_text: str) -> dict[int, str]:
    """{status: what the help says it means} from the 'exit status:' paragraph."""
    paragraph = " ".join(help_text.split("exit status:", 1)[1].split())
    found: dict[int, str] = {}
    clause = r"\b(\d+) (?:if|for|on|when)\b(.*?)(?=;|\band \d+ (?:if|for|on|when)\b|$)"
    for number, meaning in re.findall(clause, paragraph):
        found.setdefault(int(number), "")
        found[int(number)] += meaning
    return found


@pytest.mark.parametrize("name", sorted(_subparsers()))
def test_help_texts_state_the_exit_statuses_the_code_uses(name):
    """'reproduce --help' said a diverged run exits 1; the code exits 2."""
    statuses = exit_statuses(_subparsers()[name].format_help())
    assert "bad input" in statuses.get(2, ""), statuses
    assert "internal error" in statuses.get(3, "")
    assert EXIT_INTERRUPTED == 130 and "Ctrl-C" in statuses.get(130, "")
    assert EXIT_TERMINATED == 143 and "SIGTERM" in statuses.get(143, "")
    for status, meaning in statuses.items():
        if "diverged" in meaning:
            assert status == EXIT_DIVERGED, (status, meaning)
        if "did not converge" in meaning:
            assert status == EXIT_NOT_CONVERGED, (status, meaning)
    assert set(statuses) <= {0, 1, 2, 3, 130, 143}
    if name in ("simulate", "reproduce"):
        assert "diverged" in statuses[EXIT_DIVERGED] and "converge" in statuses[1]
    else:
        assert 1 not in statuses
