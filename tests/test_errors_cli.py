"""Bad input through the command line: status 2 and ONE line that says what is valid.

Every case of the reliability issue, run in-process through :func:`bbtool.cli.main` for
every subcommand that takes the option (a subcommand that is missing fails).  Each
failing run must exit with status 2, print nothing on stdout, print exactly one line
``bbtool: error: <message>`` on stderr (no traceback, no usage text, no warning), and
leave the output directory as it was: no new file, no temporary file, every existing
file byte for byte.
"""

from __future__ import annotations

import argparse
import errno
import os
import re
import sys
import warnings

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import bbtool.files.io as bbio  # noqa: E402
from bbtool.base.errors import ParameterError, SingularDesignError  # noqa: E402
from bbtool.base.parameters import Maneuver, PlantParameters  # noqa: E402
from bbtool.cli import MAX_SAMPLES, REPRODUCE_FILES, build_parser, main  # noqa: E402
from bbtool.design.feedback import StateFeedback  # noqa: E402
from bbtool.paper.planning import NominalTrajectory, shortest_feasible_duration  # noqa: E402

from .test_fuzz_cli import stand_in_for_the_exact_planner  # noqa: E402

PREFIX = "bbtool: error: "


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


AVAILABLE = subcommands()
#: A cheap valid invocation of each subcommand; a test appends its one defect.
BASE = {
    "plan": ["plan", "--samples", "5"],
    "rank": ["rank", "--samples", "5"],
    "gains": ["gains", "--samples", "5"],
    "simulate": ["simulate", "--controller", "state", "--samples", "5"],
    "sweep": ["sweep", "--controller", "state", "--r0", "0", "0", "1", "--theta0", "0", "0", "1"],
    "reproduce": ["reproduce", "--out", "figs", "--samples", "5"],
    "compare": ["compare", "--no-sweep", "--t-end", "2.5"],
}
ALL = tuple(BASE)
DESIGNS = ("gains", "simulate", "sweep", "reproduce")  # subcommands with --poles
WITH_SAMPLES = ("plan", "rank", "gains", "simulate", "reproduce")
WITH_OUT_FILE = ("plan", "rank", "gains", "simulate", "sweep")


def argv_for(subcommand: str, *defect: str) -> list[str]:
    assert subcommand in AVAILABLE, f"bbtool {subcommand} is not a subcommand"
    return [*BASE[subcommand], *map(str, defect)]


def listing(directory) -> dict[str, bytes]:
    out = {}
    for root, _, files in os.walk(directory):
        for name in files:
            path = os.path.join(root, name)
            with open(path, "rb") as handle:
                out[os.path.relpath(path, directory)] = handle.read()
    return out


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """An output directory holding one precious file of every kind; the cwd of the run."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "old.csv").write_bytes(b"t,x\n0.0,1.0\n")
    (tmp_path / "old.png").write_bytes(b"\x89PNG old picture")
    (tmp_path / "afile").write_text("not a directory\n")
    (tmp_path / "adir").mkdir()
    return tmp_path


@pytest.fixture
def fails(capsys, workdir):
    """``fails(argv, *fragments)``: status 2, one clean line holding every fragment."""

    def check(argv, *fragments):
        before = listing(workdir)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            code = main([str(a) for a in argv])
        captured = capsys.readouterr()
        assert code == 2, (argv, code, captured.err)
        assert captured.out == "", captured.out
        assert not caught, [str(w.message) for w in caught]  # they would be on stderr
        err = captured.err
        assert err.startswith(PREFIX) and err.endswith("\n") and err.count("\n") == 1, err
        assert "Traceback" not in err and "usage:" not in err and "internal error" not in err
        message = err[len(PREFIX):-1]
        for fragment in fragments:
            assert fragment in message, (fragment, message)
        assert listing(workdir) == before, "a failing run changed the output directory"
        return message

    return check


def number_after(text: str, prefix: str) -> float:
    match = re.search(re.escape(prefix) + r"\s*([-+0-9.e]+)", text)
    assert match, f"{prefix!r} not in {text!r}"
    return float(match.group(1))


# -- plant parameters -----------------------------------------------------------------------
@pytest.mark.parametrize("subcommand", ALL)
@pytest.mark.parametrize("flag, field", [("--m", "m"), ("--R", "R"), ("--J", "J"),
                                         ("--JB", "J_B"), ("--g", "g"),
                                         ("--beam-length", "beam_length")])
def test_plant_parameter_zero_or_negative(fails, subcommand, flag, field):
    # the library names the field (PlantParameters.J_B), the command line the option
    for value in ("0", "-0.5"):
        fails(argv_for(subcommand, flag, value),
              f"{flag} must be a positive finite number, got {float(value)!r}")
    with pytest.raises(ParameterError, match=rf"^PlantParameters\.{field} must be a positive"):
        PlantParameters(**{field: 0.0})


@pytest.mark.parametrize("subcommand", ALL)
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e400"])
def test_plant_parameter_not_finite(fails, subcommand, value):
    for flag in ("--m", "--R", "--J", "--JB", "--g", "--beam-length"):
        fails(argv_for(subcommand, flag, value),
              f"argument {flag}: must be a finite number, got '{value}'")


@pytest.mark.parametrize("subcommand", ("plan", "gains", "simulate"))
def test_plant_parameter_not_a_number(fails, subcommand):
    fails(argv_for(subcommand, "--m", "heavy"), "argument --m: expected a number, got 'heavy'")
    fails(argv_for(subcommand, "--R", ""), "argument --R: expected a number, got ''")


@pytest.mark.parametrize("subcommand", ALL)
def test_plant_that_double_precision_cannot_hold(fails, subcommand):
    fails(argv_for(subcommand, "--R", "1e-300"), "1 + J_B/(m R^2) is not a finite number",
          "R = 1e-300 m", "choose values of physically sensible magnitude")


@pytest.mark.parametrize("subcommand", ("plan", "rank", "simulate"))
@pytest.mark.parametrize("line, fragment", [
    ("m = 0", "PlantParameters.m must be a positive finite number, got 0.0"),
    ("R = -0.01", "PlantParameters.R must be a positive finite number, got -0.01"),
    ("g = nan", "[plant]: g must be a finite number, got nan"),
    ("J = inf", "[plant]: J must be a finite number, got inf"),
])
def test_plant_parameter_from_the_config_file(fails, workdir, subcommand, line, fragment):
    (workdir / "c.toml").write_text(f"[plant]\n{line}\n")
    fails(argv_for(subcommand, "--config", "c.toml"), fragment)


# -- the maneuver and the horizon -----------------------------------------------------------
@pytest.mark.parametrize("subcommand", ALL)
def test_t_f_not_after_t_i(fails, subcommand):
    fails(argv_for(subcommand, "--t-f", "2"),
          "Maneuver.t_f must be greater than t_i = 2 s, got t_f = 2 s")
    fails(argv_for(subcommand, "--t-i", "3", "--t-f", "1.5"),
          "Maneuver.t_f must be greater than t_i = 3 s, got t_f = 1.5 s")


@pytest.mark.parametrize("subcommand", ALL)
def test_t_end_not_after_t_i(fails, subcommand):
    fails(argv_for(subcommand, "--t-end", "2"),
          "t_end must be after t_i = 2 s (the output horizon [0, t_end] has to contain the "
          "start of the maneuver), got t_end = 2 s")
    fails(argv_for(subcommand, "--t-end", "-1"), "t_end must be after t_i = 2 s",
          "got t_end = -1 s")
    fails(argv_for(subcommand, "--t-i", "-3", "--t-f", "-1", "--t-end", "0"),
          "t_end must be positive (outputs are sampled on [0, t_end]), got t_end = 0 s")
    fails(argv_for(subcommand, "--t-end", "nan"),
          "argument --t-end: must be a finite number, got 'nan'")


@pytest.mark.parametrize("subcommand", WITH_SAMPLES)
@pytest.mark.parametrize("value", ["1", "0", "-3"])
def test_samples_below_two(fails, subcommand, value):
    fails(argv_for(subcommand, "--samples", value),
          f"argument --samples: must be an integer >= 2, got '{value}'")


@pytest.mark.parametrize("subcommand", WITH_SAMPLES)
def test_samples_not_an_integer_or_absurdly_many(fails, subcommand):
    for value in ("2.5", "1e3", "many", ""):
        fails(argv_for(subcommand, "--samples", value),
              f"argument --samples: must be an integer >= 2, got '{value}'")
    # ten thousand million samples used to end in a MemoryError
    fails(argv_for(subcommand, "--samples", "10000000000"),
          f"argument --samples: must be an integer from 2 to {MAX_SAMPLES}, "
          "got '10000000000'")


@pytest.mark.parametrize("subcommand", ALL)
def test_infeasible_maneuver_gives_the_shortest_duration(fails, subcommand):
    message = fails(argv_for(subcommand, "--t-f", "2.5"),
                    "maneuver infeasible: the arcsin argument of eq. (6)",
                    "(it must stay below 1)",
                    "for a distance of 0.5 m t_f - t_i must exceed 0.8896 s (got 0.5 s)")
    assert number_after(message, "must exceed") == pytest.approx(
        shortest_feasible_duration(PlantParameters(), Maneuver()), rel=1e-4
    )
    # with another plant and distance the stated duration follows
    message = fails(argv_for(subcommand, "--g", "3", "--r-final", "-0.4", "--t-f", "3.2"),
                    "for a distance of 1.2 m t_f - t_i must exceed")
    plant, maneuver = PlantParameters(g=3.0), Maneuver(r_final=-0.4)
    assert number_after(message, "must exceed") == pytest.approx(
        shortest_feasible_duration(plant, maneuver), rel=6e-4  # printed with 4 digits
    )


@pytest.mark.parametrize("subcommand", ("plan", "reproduce"))
@pytest.mark.parametrize("r_init, r_final", [("0.8", "-0.3"), ("0.8", "0"), ("0", "0.3")])
def test_exact_planner_through_the_origin(fails, subcommand, r_init, r_final):
    extra = ["--exact"] if subcommand == "plan" else []
    fails(argv_for(subcommand, *extra, "--r-init", r_init, "--r-final", r_final),
          "eq. (4) divides by r*(t)",
          f"from r_init = {float(r_init):g} m to r_final = {float(r_final):g} m",
          "makes r*(t) reach 0",
          "choose r_init and r_final non-zero and of the same sign")


# -- poles ----------------------------------------------------------------------------------
POLE_CASES = [
    (["-2", "-2", "-2", "0"], "pole 0 is not strictly in the left half-plane (real part < 0)"),
    (["-2", "-2", "-2", "1.5"], "pole 1.5 is not strictly in the left half-plane"),
    (["-2", "-2", "2j", "-2j"], "pole 0+2j is not strictly in the left half-plane (real part"),
    (["-2", "-2", "-1+1j", "-3"], "complex pole -1+1j needs its conjugate -1-1j"),
    (["-2", "-2", "-1+1j", "-1+1j"], "complex pole -1+1j needs its conjugate -1-1j"),
    (["-2", "-2", "-2"], "exactly 4 poles are needed, got 3"),
    (["-2", "-2", "-2", "-2", "-2"], "exactly 4 poles are needed, got 5"),
    (["-2", "-2", "-2", "nan"], "pole nan is not finite"),
    (["-2", "-2", "-2", "x"], "cannot read pole 'x': write a real number (-2) or a complex"),
    (["-1e300", "-1e300", "-1e300", "-1e300"], "the poles are too large"),
]


@pytest.mark.parametrize("subcommand", DESIGNS)
@pytest.mark.parametrize("poles, fragment", POLE_CASES)
def test_bad_controller_poles(fails, subcommand, poles, fragment):
    fails(argv_for(subcommand, "--poles", *poles), f"controller poles: {fragment}")


@pytest.mark.parametrize("subcommand", DESIGNS)
@pytest.mark.parametrize("poles, fragment", POLE_CASES[::3])
def test_bad_observer_poles(fails, subcommand, poles, fragment):
    argv = argv_for(subcommand, "--observer-poles", *poles)
    if subcommand in ("simulate", "sweep"):
        argv[argv.index("state")] = "output"
    fails(argv, f"observer poles: {fragment}")


@pytest.mark.parametrize("subcommand", DESIGNS)
def test_poles_option_without_values(fails, subcommand):
    fails(argv_for(subcommand, "--poles"), "argument --poles: expected at least one argument")


@pytest.mark.parametrize("subcommand", DESIGNS)
@pytest.mark.parametrize("value", ["1", "0.99", "-5", "nan", "ten", ""])
def test_max_gain_must_exceed_one(fails, subcommand, value):
    fails(argv_for(subcommand, "--max-gain", value), "argument --max-gain: ")


@pytest.mark.parametrize("subcommand", DESIGNS)
def test_gains_above_the_bound_are_refused(fails, subcommand):
    """The paper's design peaks at 1.06 times its gains at rest (k2): a bound of 1.01
    refuses it, naming the gain, its value and time."""
    fails(argv_for(subcommand, "--max-gain", "1.01"),
          "the paper's state-feedback design gives gains too large to use: k2 reaches ",
          "times its value at rest",
          "above the bound max_gain = 1.01; try a longer maneuver (larger t_f - t_i), "
          "a smoother psi, other poles")


# -- singular designs -----------------------------------------------------------------------
def paper_singular_time() -> float:
    with pytest.raises(SingularDesignError) as info:
        StateFeedback(NominalTrajectory(PlantParameters(), Maneuver(t_f=3.2)))
    return number_after(str(info.value), "vanishes at t =")


@pytest.mark.parametrize("subcommand", DESIGNS)
def test_the_paper_design_is_singular_for_t_f_3_2(fails, subcommand):
    message = fails(
        argv_for(subcommand, "--t-f", "3.2"),
        "state-feedback design is singular: (a23^2 - a21 a24^2) b4, the denominator of the "
        "paper's state-feedback gains vanishes at t = ",
        "it must stay away from zero along the whole nominal (try a slower maneuver, i.e. a "
        "larger t_f - t_i, or a shorter distance)",
    )
    assert number_after(message, "vanishes at t =") == pytest.approx(paper_singular_time(),
                                                                     abs=1e-5)
    assert 2.0 < number_after(message, "vanishes at t =") < 3.2


@pytest.mark.parametrize("subcommand", DESIGNS)
def test_the_ltv_design_loses_silverman_meadows_controllability_for_t_f_4(fails, subcommand):
    argv = argv_for(subcommand, "--t-f", "4.0", "--design", "ltv")
    message = fails(argv, "LTV state-feedback design is singular: det of the "
                    "Silverman-Meadows controllability matrix vanishes at t = ",
                    "try a slower maneuver")
    assert 2.0 < number_after(message, "vanishes at t =") < 4.0


@pytest.mark.parametrize("subcommand", ("gains", "simulate"))
def test_singular_observer_designs(fails, subcommand):
    output = ["--controller", "output"] if subcommand == "simulate" else []
    base = [a for a in argv_for(subcommand) if a not in ("--controller", "state")]
    # the LTV state feedback of this maneuver peaks at 9e6 times its gains at rest: lift the
    # gain bound to reach the observer's singularity
    fails([*base, *output, "--t-f", "3.6", "--design", "ltv", "--max-gain", "inf"],
          "LTV observer design is singular: det of the Silverman-Meadows observability "
          "matrix vanishes at t = ")


# -- initial states -------------------------------------------------------------------------
@pytest.mark.parametrize("flag", ["--x0", "--xhat0", "--dx0", "--dxhat0"])
def test_initial_state_of_the_wrong_length_or_not_finite(fails, flag):
    base = argv_for("simulate")
    base[base.index("state")] = "output"
    arity = f"argument {flag}: expected 4 numbers, r [m], r_dot [m/s], theta [rad]"
    fails([*base, flag, "0.9", "0", "0.1"], arity)
    fails([*base, flag], arity)
    fails([*base, flag, "0.9", "0", "0.1", "0", "7"], "unrecognized arguments: 7")
    for bad in ("nan", "inf", "-inf"):
        fails([*base, flag, "0.9", "0", bad, "0"],
              f"argument {flag}: must be a finite number, got '{bad}'")
    fails([*base, flag, "0.9", "0", "tilted", "0"],
          f"argument {flag}: expected a number, got 'tilted'")


def test_initial_beam_angle_beyond_vertical(fails):
    fails([*argv_for("simulate"), "--x0", "0.9", "0", "1.6", "0"],
          "x0: |theta| must be below pi/2 rad, got 1.6")
    fails([*argv_for("simulate"), "--dx0", "0.1", "0", "1.6", "0"],
          "x0: |theta| must be below pi/2 rad, got 1.6")


def test_initial_ball_off_the_beam(fails):
    fails([*argv_for("simulate"), "--x0", "1.2", "0", "0", "0"],
          "x0: the ball must start on the beam, |r| below the beam half-length 1 m "
          "(--beam-length), got r = 1.2 m")
    fails([*argv_for("simulate"), "--r-init", "0.95"], "got r = 1.05 m")


def test_absolute_and_relative_initial_states_exclude_each_other(fails):
    base = argv_for("simulate")
    base[base.index("state")] = "output"
    fails([*base, "--x0", "0.9", "0", "0", "0", "--dx0", "0", "0", "0", "0"],
          "argument --dx0: not allowed with argument --x0")
    fails([*base, "--xhat0", "0.9", "0", "0", "0", "--dxhat0", "0", "0", "0", "0"],
          "argument --dxhat0: not allowed with argument --xhat0")


def test_observer_options_need_the_output_controller(fails):
    fails([*argv_for("simulate"), "--xhat0", "0.8", "0", "0", "0"],
          "--xhat0 applies to --controller output only")
    fails([*argv_for("simulate"), "--dxhat0", "0", "0", "0", "0"],
          "--dxhat0 applies to --controller output only")
    fails([*argv_for("simulate"), "--observer-poles", "-5", "-5", "-5", "-5"],
          "--observer-poles applies to --controller output only")


def test_simulate_controller_is_state_or_output(fails):
    argv = argv_for("simulate")
    fails([argv[0], "--controller", "full"],
          "argument --controller: invalid choice: 'full' (choose from 'state', 'output')")


# -- configuration files --------------------------------------------------------------------
CONFIG_CASES = [
    (None, "config file 'c.toml' does not exist"),
    ("[plant\nm = 0.2\n", "config file 'c.toml' is not valid TOML: "),
    ("[plant]\nm = = 1\n", "(at line 2"),
    ("[beam]\nL = 0.5\n", "unknown table [beam]; valid tables are [plant], [maneuver]"),
    ("[plant]\nmass = 0.2\n",
     "unknown key 'mass' in [plant]; valid keys are m, R, J, JB, g"),
    ("[maneuver]\nduration = 3\n",
     "unknown key 'duration' in [maneuver]; valid keys are r_init, r_final, t_i, t_f, t_end"),
    ("[plant]\nt_f = 3\n", "unknown key 't_f' in [plant] (it belongs in [maneuver])"),
    ('[maneuver]\nt_f = "late"\n', "[maneuver]: t_f must be a number, got a string ('late')"),
    ("[plant]\nm = true\n", "[plant]: m must be a number, got a boolean (true)"),
    ("m = 0.2\n", "key 'm' must be inside the [plant] table"),
]


@pytest.mark.parametrize("subcommand", ALL)
@pytest.mark.parametrize("text, fragment", CONFIG_CASES)
def test_bad_config_files(fails, workdir, subcommand, text, fragment):
    if text is not None:
        (workdir / "c.toml").write_text(text)
    fails(argv_for(subcommand, "--config", "c.toml"), fragment)


def test_config_that_is_a_directory_or_not_utf8(fails, workdir):
    fails(argv_for("plan", "--config", "adir"), "config file 'adir' is a directory")
    (workdir / "c.toml").write_bytes(b"\xff\xfe[plant]\n")
    fails(argv_for("plan", "--config", "c.toml"), "config file 'c.toml' is not UTF-8 text")


# -- output paths that cannot be written ----------------------------------------------------
@pytest.mark.parametrize("subcommand", WITH_OUT_FILE)
@pytest.mark.parametrize("option", ["--out", "--plot"])
def test_output_path_that_cannot_be_written(fails, subcommand, option):
    ext = ".csv" if option == "--out" else ".png"
    fails(argv_for(subcommand, option, f"nodir/f{ext}"),
          f"cannot write 'nodir/f{ext}': directory 'nodir' does not exist")
    fails(argv_for(subcommand, option, "adir"), "cannot write 'adir': it is a directory")
    fails(argv_for(subcommand, option, f"afile/f{ext}"),
          f"cannot write 'afile/f{ext}': 'afile' is not a directory")
    fails(argv_for(subcommand, option, ""), "cannot write '': the file name is empty")


@pytest.mark.parametrize("subcommand", WITH_OUT_FILE)
def test_two_outputs_naming_one_file(fails, subcommand):
    fails(argv_for(subcommand, "--out", "same.png", "--plot", "./same.png"),
          "two outputs name the same file './same.png'")


@pytest.mark.parametrize("subcommand", ("plan", "rank", "gains", "sweep"))
def test_unsupported_figure_format(fails, quick_exact_planner, subcommand):
    fails(argv_for(subcommand, "--plot", "f.xyz"), "unsupported figure format '.xyz'", "png")


def test_reproduce_output_directory_that_cannot_be_made(fails):
    fails(argv_for("reproduce", "--out", "afile"),
          "cannot write to 'afile': it exists and is not a directory")
    message = fails(argv_for("reproduce", "--out", "afile/sub"), "cannot create directory")
    assert "is not a directory" in message


def test_simulate_animation_must_be_a_gif(fails):
    fails([*argv_for("simulate"), "--animate", "a.mp4"],
          "--animate: an animation must be a .gif file, got 'a.mp4'")


# -- atomic output: a failure while writing destroys nothing --------------------------------
def no_space(*args):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.mark.parametrize("subcommand", WITH_OUT_FILE)
def test_a_full_disk_keeps_the_existing_csv(fails, monkeypatch, subcommand):
    monkeypatch.setattr(bbio.os, "fsync", no_space)
    fails(argv_for(subcommand, "--out", "old.csv"),
          "cannot write 'old.csv': no space left on device")


@pytest.fixture
def quick_exact_planner(monkeypatch):
    """The real figures over a stand-in of the exact planner.

    Figures 2 and 3 solve eq. (4) (seconds): a stand-in does it here; the figure functions
    are bbtool's own (an import error of them fails the test).
    """
    stand_in_for_the_exact_planner(monkeypatch, real_calls=0)


@pytest.mark.parametrize("subcommand", WITH_OUT_FILE)
def test_a_full_disk_keeps_the_existing_png_and_writes_no_csv(
    fails, workdir, monkeypatch, quick_exact_planner, subcommand
):
    """The figure is saved first; when it fails, the CSV is not written either."""
    monkeypatch.setattr(bbio.os, "fsync", no_space)
    fails(argv_for(subcommand, "--plot", "old.png", "--out", "new.csv"),
          "cannot write 'old.png': no space left on device")
    assert not (workdir / "new.csv").exists()


def _old_reproduce_directory(workdir):
    figs = workdir / "figs"
    figs.mkdir()
    (figs / "summary.json").write_bytes(b'{"old": true}\n')
    (figs / "figure2.csv").write_bytes(b"t,old\n0.0,1.0\n")
    return figs


def test_a_full_disk_during_reproduce_changes_nothing(capsys, workdir, monkeypatch):
    """Every file is staged before any is replaced: a failure while staging keeps them all."""
    stand_in_for_the_exact_planner(monkeypatch, real_calls=0)
    figs = _old_reproduce_directory(workdir)
    before = listing(figs)
    real_fsync, calls = os.fsync, []

    def fsync(fd):
        calls.append(fd)
        if len(calls) == 3:  # the third staged file finds the disk full
            no_space()
        real_fsync(fd)

    monkeypatch.setattr(bbio.os, "fsync", fsync)
    code = main(argv_for("reproduce"))
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "no space left on device" in err, err
    assert listing(figs) == before  # byte for byte, no temporary file


def test_reproduce_removes_a_stale_summary_first_and_writes_it_last(capsys, workdir, monkeypatch):
    """A failure while moving the files into place leaves no summary.json: not complete."""
    stand_in_for_the_exact_planner(monkeypatch, real_calls=0)
    figs = _old_reproduce_directory(workdir)
    real_replace, order = os.replace, []

    def replace(source, destination):
        order.append(os.path.basename(destination))
        if os.fspath(destination).endswith("summary.json"):
            no_space()
        real_replace(source, destination)

    monkeypatch.setattr(bbio.os, "replace", replace)
    code = main(argv_for("reproduce"))
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert "cannot write" in err and "summary.json" in err and "no space left" in err
    assert order[-1] == "summary.json" and len(order) == len(REPRODUCE_FILES)
    assert not (figs / "summary.json").exists()
    assert (figs / "figure2.csv").read_bytes().startswith(b"t,r_ref,theta_exact\n")
    assert not [n for n in os.listdir(figs) if n.endswith(".tmp")]


# -- extreme values and a closed pipe -------------------------------------------------------
@pytest.mark.parametrize("argv, fragment", [
    (["gains", "--g", "1e300"], "state-feedback design cannot be carried out: (a23^2 - a21 "
     "a24^2) b4, the denominator of the paper's state-feedback gains is not finite at t = 1 s"),
    (["rank", "--r-init", "1e200", "--r-final", "1e200", "--beam-length", "1e201"],
     "rank: the linearization eq. (8): "
     "a41 is not finite (nan) at t = 0 s; the parameters are outside the range that double "
     "precision can represent"),
    (["plan", "--r-init", "1e300", "--r-final", "1e300", "--beam-length", "1e301"],
     "plan: tau_ref is not finite"),
    (["plan", "--t-i", "-1e308", "--t-f", "1e308", "--t-end", "1"],
     "the duration t_f - t_i must be a finite number of seconds"),
])
def test_extreme_values_give_one_line_without_warnings(fails, argv, fragment):
    """Overflow inside numpy used to add RuntimeWarning lines to stderr (or a traceback)."""
    fails([*argv, "--samples", "3"], fragment)


@pytest.mark.parametrize("argv", [["plan", "--t-f", "1e300"], ["plan", "--t-i", "-1e300"]])
def test_extremely_slow_maneuvers_succeed(capsys, workdir, argv):
    """These used to end in an OverflowError (T**k in the planner)."""
    assert main([*argv, "--samples", "3", "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and '"theta_ref_max_abs": 0.0' in captured.out


def test_a_closed_stdout_is_not_an_internal_error(monkeypatch, capsys):
    """'bbtool plan | head -1': a reader that went away is not an error; the status is the
    run's own, 0 here, silently (it was once an internal error, status 3, and then status
    1, which for simulate means "did not converge")."""

    class ClosedPipe:
        def write(self, text):
            raise BrokenPipeError(errno.EPIPE, "Broken pipe")

        def flush(self):
            pass

    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    code = main(["plan", "--samples", "3"])
    monkeypatch.undo()
    assert code == 0
    assert capsys.readouterr().err == ""


# -- usage errors ---------------------------------------------------------------------------
@pytest.mark.parametrize("subcommand", ALL)
def test_unknown_and_abbreviated_options(fails, subcommand):
    fails(argv_for(subcommand, "--bogus"), "unrecognized arguments: --bogus")
    fails(argv_for(subcommand, "--conf", "c.toml"), "unrecognized arguments: --conf c.toml")
    fails(argv_for(subcommand, "stray"), "unrecognized arguments: stray")


def test_no_or_unknown_command(fails):
    message = fails([], "no command given; choose one of ")
    for name in AVAILABLE:
        assert name in message
    fails(["frobnicate"], "argument COMMAND: invalid choice: 'frobnicate'")
    fails(["--t-f", "3", "plan"], "--t-f goes after the command, e.g. 'bbtool plan --t-f ...'")


def test_successful_runs_leave_stderr_empty(capsys, workdir):
    """The counterpart: a valid run is silent on stderr and writes a complete file."""
    code = main(["gains", "--samples", "3", "--out", "old.csv", "--quiet"])
    captured = capsys.readouterr()
    assert code == 0 and captured.err == "" and captured.out == ""
    lines = (workdir / "old.csv").read_text().splitlines()
    assert lines[0].split(",")[0] == "t" and len(lines) == 4
    assert np.isfinite(np.array([line.split(",") for line in lines[1:]], dtype=float)).all()


# -- chunked runs: workers, scheduler, checkpoints (bbtool.studies.distributed) --------------
@pytest.mark.parametrize("defect, fragments", [
    (["--workers", "0"], ["--workers", "integer >= 1", "'0'"]),
    (["--workers", "two"], ["--workers", "integer >= 1"]),
    (["--chunk-size", "-1"], ["--chunk-size", "integer >= 1"]),
    (["--scheduler", "127.0.0.1"], ["scheduler address must be HOST:PORT", "tcp://127.0.0.1:8786"]),
    (["--resume"], ["--resume needs --checkpoint DIR"]),
    (["--checkpoint", "afile"], ["checkpoint afile is a file, not a directory"]),
    (["--checkpoint", "afile/sub"], ["cannot create checkpoint directory afile/sub"]),
])  # fmt: skip
@pytest.mark.parametrize("subcommand", ["sweep", "atlas"])
def test_sweep_backend_options(fails, subcommand, defect, fragments):
    base = ATLAS_BASE if subcommand == "atlas" else argv_for("sweep")
    fails([*base, *defect], *fragments)


#: A cheap atlas (one maneuver, infeasible: decided at once) for its backend options.
ATLAS_BASE = ["atlas", "--r-final", "0.3", "0.3", "1", "--duration", "0.3", "0.3", "1"]


# -- the weights of --design lqr ------------------------------------------------------------
@pytest.mark.parametrize("subcommand", DESIGNS)
def test_lqr_weights_need_the_lqr_design(fails, subcommand):
    fails(argv_for(subcommand, "--lqr-q", "1", "1", "1", "1"),
          "--lqr-q applies to --design lqr only (got --design paper)")
    fails(argv_for(subcommand, "--design", "ltv", "--lqr-r", "2"),
          "--lqr-r applies to --design lqr only (got --design ltv)")
    fails(argv_for(subcommand, "--design", "lqr", "--poles", "-3", "-3", "-3", "-3"),
          "--poles does not apply to --design lqr (it places no poles")


@pytest.mark.parametrize("subcommand", (*DESIGNS, "compare"))
@pytest.mark.parametrize("defect, fragment", [
    (["--lqr-r", "0"], "--lqr-r (LQR input weight R) must be a positive finite number, got 0.0"),
    (["--lqr-r", "-1"], "--lqr-r (LQR input weight R) must be a positive finite number, got -1.0"),
    (["--lqr-q", "1", "-1", "1", "1"],
     "--lqr-q (LQR state weight Q): every entry must be a finite number >= 0, got -1.0"),
    (["--lqr-q", "1", "nan", "1", "1"], "argument --lqr-q: must be a finite number, got 'nan'"),
    (["--lqr-q", "1", "1", "1"], "argument --lqr-q: expected 4 arguments"),
    (["--lqr-q", "0", "0", "0", "0"],
     "LQR design at t = 5.5 s: the weight Q (--lqr-q) leaves the mode with eigenvalue"),
])
def test_bad_lqr_weights(fails, subcommand, defect, fragment):
    design = [] if subcommand == "compare" else ["--design", "lqr"]
    fails(argv_for(subcommand, *design, *defect), fragment)


@pytest.mark.parametrize("subcommand", ("gains", "simulate", "compare"))
def test_bad_kalman_weights(fails, subcommand):
    base = argv_for(subcommand)
    if "state" in base:
        base[base.index("state")] = "output"
    elif subcommand == "compare":
        base += ["--controller", "output"]
    design = [] if subcommand == "compare" else ["--design", "lqr"]
    fails([*base, *design, "--kalman-v", "0"],
          "--kalman-v (Kalman measurement noise V) must be a positive finite number, got 0.0")
    fails([*base, *design, "--kalman-w", "0", "0", "0", "0"],
          "Kalman-Bucy observer design at t = 2 s: the weight W (--kalman-w) leaves the mode")
    fails([*base, *design, "--kalman-w", "1", "1", "1", "inf"],
          "argument --kalman-w: must be a finite number, got 'inf'")


def test_kalman_weights_need_an_observer(fails):
    fails([*argv_for("simulate"), "--design", "lqr", "--kalman-v", "1"],
          "--kalman-v applies to --controller output only")
    fails([*argv_for("compare"), "--kalman-w", "1", "1", "1", "1"],
          "--kalman-w applies to --controller output only")


def test_compare_designs_option(fails):
    fails([*argv_for("compare"), "--designs", "paper", "paper"],
          "--designs: each design once, got paper paper")
    fails([*argv_for("compare"), "--designs", "best"],
          "argument --designs: invalid choice: 'best'")


# -- integral action: --integral P (paper, ltv) and --lqr-qi Q_I (lqr) ------------------------
MONTECARLO_BASE = ["montecarlo", "--runs", "2", "--samples", "5"]


@pytest.mark.parametrize("base", [BASE["simulate"], MONTECARLO_BASE])
@pytest.mark.parametrize("defect, fragment", [
    (["--design", "lqr", "--integral", "-2"], "the lqr design places no poles"),
    (["--design", "lqr", "--lqr-qi", "0"],
     "--lqr-qi (LQR weight Q_I of the integral of r - r*) must be a positive finite number, "
     "got 0.0"),
    (["--design", "lqr", "--lqr-qi", "nan"], "argument --lqr-qi: must be a finite number"),
    (["--design", "paper", "--lqr-qi", "10"],
     "--lqr-qi weights the integral state of --design lqr; with --design paper integral "
     "action takes its pole instead: --integral P"),
    (["--integral", "0"], "the integral pole must be a negative real number [1/s], got 0.0"),
])  # fmt: skip
def test_bad_integral_action(fails, base, defect, fragment):
    fails([*base, *defect], fragment)


def test_simulate_ltv_integral_on_the_paper_maneuver_is_refused_by_the_gain_bound(fails):
    fails([*BASE["simulate"], "--design", "ltv", "--integral", "-3"],
          "the LTV state-feedback design with integral action gives gains too large to use: "
          "k_I reaches", "try a longer maneuver (larger t_f - t_i), other poles or the "
          "paper's design")  # no smoother psi: that loses the 5-state pair's rank
