"""One command line: the same option is spelled, shown and explained alike in every
subcommand, every ``--help`` fits on one screen, and the printed summary does not depend
on whether ``--out`` is given.

The parsers are inspected through argparse's actions (what sphinx-argparse also reads to
write the CLI reference); the behaviour is checked by running ``main`` in-process.
"""

import argparse
import json
import re

import pytest

from bbtool.base.convergence import CRITERION_TEXT
from bbtool.cli import build_parser, main

#: A piece of the convergence criterion that only its statement contains.
CRITERION_MARK = "|r - r*| <= 5 mm"

#: Options whose text says what *this* subcommand writes or prints (the same spelling,
#: different contents), atlas's --r-final, which is a grid of final positions there, and
#: plan's --exact, which adds the exact columns to the plan rather than planning along it,
#: and export's --sample-time, required there.
PER_COMMAND = {"--out", "--json", "--plot", "-h"}
REDEFINED = {("atlas", "--r-final"), ("plan", "--exact"), ("export", "--sample-time"),
             ("compare", "--chunk-size")}  # each study's own chunks by default

#: The closed-loop subcommands, whose help states the convergence criterion (once).
CLOSED_LOOP = {"simulate", "reproduce", "sweep", "atlas", "montecarlo", "compare"}

#: The one metavar of each unit (help texts state a value's unit in brackets).
UNIT_METAVARS = {
    "[kg]": "KG",
    "[m]": "M",
    "[s]": "S",
    "[kg m^2]": "KG_M2",
    "[m/s^2]": "M_S2",
    "[N m]": "N_M",
    "[rad]": "RAD",
    "[rad/s]": "RAD_S",
}
#: Options whose metavar names the quantity rather than its unit: a pole, like --poles P.
NAMED_METAVARS = {"--integral"}


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    (action,) = [
        a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)
    ]
    return dict(action.choices)


SUBPARSERS = _subparsers()


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {flag: action for action in parser._actions for flag in action.option_strings}


def _spelling(action: argparse.Action) -> tuple:
    return (
        action.dest, action.metavar, action.help, action.nargs, action.choices, action.type,
        action.required, type(action).__name__,
    )


def test_the_same_option_is_the_same_in_every_subcommand():
    seen: dict[str, tuple[str, tuple]] = {}
    for name, parser in SUBPARSERS.items():
        for flag, action in _options(parser).items():
            if flag in PER_COMMAND or (name, flag) in REDEFINED:
                continue
            spelling = _spelling(action)
            first = seen.setdefault(flag, (name, spelling))
            assert spelling == first[1], f"{flag}: {name} differs from {first[0]}"
    # the check covered the options shared by several subcommands
    assert {"--controller", "--x0", "--dx0", "--poles", "--design", "--tau-max"} <= set(seen)


def test_the_per_command_options_share_their_spelling():
    """--out, --json and --plot say different things, with the same flag and metavar."""
    for flag, metavars in (("--json", {None}), ("--plot", {"F.png"}), ("--out", {"F.csv"})):
        for name, parser in SUBPARSERS.items():
            action = _options(parser).get(flag)
            if action is None or (name, flag) in {("reproduce", "--out"), ("export", "--out")}:
                # a directory
                continue
            assert action.metavar in metavars, (name, flag, action.metavar)
            assert action.help and action.help[0].islower(), (name, flag)


@pytest.mark.parametrize("name", sorted(SUBPARSERS))
def test_controller_defaults_to_state_and_is_never_required(name):
    action = _options(SUBPARSERS[name]).get("--controller")
    if action is None:
        assert name in {"plan", "rank", "gains", "reproduce"}, name
        return
    assert not action.required and action.default == "state"
    assert set(action.choices) == {"state", "output"}


@pytest.mark.parametrize("name", sorted(SUBPARSERS))
def test_absolute_and_deviation_initial_states_come_together(name):
    options = _options(SUBPARSERS[name])
    for absolute in ("--x0", "--xhat0"):
        deviation = absolute.replace("--", "--d")
        assert (absolute in options) == (deviation in options), (name, absolute)
        if absolute in options:
            groups = [g for g in SUBPARSERS[name]._mutually_exclusive_groups
                      if options[absolute] in g._group_actions]
            assert len(groups) == 1 and options[deviation] in groups[0]._group_actions
    if name in {"simulate", "montecarlo", "compare"}:
        assert "--x0" in options and "--dx0" in options


@pytest.mark.parametrize("name", sorted(SUBPARSERS))
def test_every_summary_can_be_silenced(name):
    options = _options(SUBPARSERS[name])
    assert "--quiet" in options, name
    if "--json" in options:  # one or the other: JSON, or no summary at all
        with pytest.raises(Exception, match="not allowed with argument"):
            SUBPARSERS[name].parse_args(["--json", "--quiet"])


def test_one_metavar_per_unit():
    for name, parser in SUBPARSERS.items():
        for flag, action in _options(parser).items():
            if flag in NAMED_METAVARS or action.nargs not in (None,) or action.help is None:
                continue
            head = action.help.split(".  ")[0]
            units = [unit for unit in UNIT_METAVARS if unit in head]
            if len(units) == 1:
                assert action.metavar == UNIT_METAVARS[units[0]], (name, flag, action.metavar)
            if action.metavar in UNIT_METAVARS.values():
                assert units == [
                    u for u, m in UNIT_METAVARS.items() if m == action.metavar
                ], (name, flag, head)


@pytest.mark.parametrize("name", sorted(SUBPARSERS))
def test_help_fits_on_a_screen_and_states_the_criterion_once(name, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    text = SUBPARSERS[name].format_help()
    lines = text.splitlines()
    assert len(lines) <= 80, f"{name} --help has {len(lines)} lines"
    assert max(len(line) for line in lines) <= 80
    # the criterion's tolerance on r, in the one statement of CRITERION_TEXT
    assert CRITERION_TEXT.count(CRITERION_MARK) == 1
    stated = " ".join(text.split()).count(CRITERION_MARK)
    assert stated == (1 if name in CLOSED_LOOP else 0), (name, stated)
    # the full texts (the docs' CLI page) state it once too
    parser = SUBPARSERS[name]
    full = " ".join(
        filter(None, [parser.description, parser.epilog]
               + [a.help for a in parser._actions]
               + [g.description for g in parser._action_groups])
    )
    assert full.count(CRITERION_MARK) == stated


def test_help_keeps_the_first_sentence_and_the_docs_keep_the_rest(monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    parser = SUBPARSERS["simulate"]
    action = _options(parser)["--dx0"]
    first, rest = action.help.split(".  ", 1)
    shown = " ".join(parser.format_help().split())
    assert " ".join(first.split()) in shown and rest not in shown
    assert "so that every maneuver starts as far from its own nominal" in rest


# -- behaviour -------------------------------------------------------------------------------
def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize(
    "argv", [["gains", "--samples", "5"], ["rank", "--samples", "20"]], ids=["gains", "rank"]
)
def test_out_prints_the_same_summary_and_quiet_prints_none(argv, tmp_path, capsys):
    code, plain, err = _run(capsys, *argv)
    assert code == 0 and err == "" and plain.strip()
    code, with_out, err = _run(capsys, *argv, "--out", tmp_path / "t.csv")
    assert (code, with_out, err) == (0, plain, "")
    code, quiet, err = _run(capsys, *argv, "--out", tmp_path / "q.csv", "--quiet")
    assert (code, quiet, err) == (0, "", "")
    assert (tmp_path / "t.csv").read_text() == (tmp_path / "q.csv").read_text()


def test_json_and_quiet_together_is_a_usage_error(capsys):
    code, out, err = _run(capsys, "plan", "--json", "--quiet")
    assert code == 2 and out == ""
    assert err.startswith("bbtool: error: argument --quiet: not allowed with argument --json")
    assert err.count("\n") == 1


def test_simulate_runs_state_feedback_by_default(capsys):
    code, default, err = _run(capsys, "simulate", "--samples", "41", "--json")
    assert code == 0 and err == ""
    code, state, _ = _run(capsys, "simulate", "--controller", "state", "--samples", "41",
                          "--json")
    assert json.loads(default) == json.loads(state)
    assert "estimation_error_final" not in json.loads(default)


def test_montecarlo_dx0_is_x0_from_the_nominal_initial_state(capsys):
    """At rest at t = 0 the nominal is x*(0) = (r_init, 0, 0, 0): theta* = 0 holds a ball
    at rest (eq. (6) with r*'' = 0), so --dx0 D is --x0 (0.8, 0, 0, 0) + D."""
    common = ["montecarlo", "--runs", "2", "--vary", "m=5%", "--samples", "41", "--json"]
    code, by_deviation, err = _run(capsys, *common, "--dx0", "0.02", "0", "0.03", "0")
    assert code == 0, err
    code, absolute, err = _run(capsys, *common, "--x0", "0.82", "0", "0.03", "0")
    assert code == 0, err
    a, b = json.loads(by_deviation), json.loads(absolute)
    a.pop("elapsed_s", None), b.pop("elapsed_s", None)
    # the same runs from x(0) equal to rounding (0.8 + 0.02 is not the double 0.82)
    assert a.keys() == b.keys()
    assert (a["converged"], a["diverged"], a["runs"]) == (b["converged"], b["diverged"], 2)
    for key in ("final_error_percentiles", "peak_tau_percentiles"):
        assert a[key] == pytest.approx(b[key], rel=1e-9, abs=1e-12)
    code, out, err = _run(capsys, *common, "--dxhat0", "0", "0", "0", "0")
    assert code == 2 and out == "" and "--dxhat0 applies to --controller output only" in err


def test_compare_takes_dx0_and_refuses_it_with_x0(capsys):
    code, out, err = _run(capsys, "compare", "--x0", "0.9", "0", "0", "0", "--dx0", "0.1", "0",
                          "0", "0")
    assert code == 2 and out == ""
    assert re.search(r"argument --dx0: not allowed with argument --x0", err), err


@pytest.mark.parametrize("name", sorted(SUBPARSERS))
def test_help_names_every_option_and_help_all_gives_every_text(name, monkeypatch):
    """A group that --help lists by name alone loses no option; --help-all has every text."""
    monkeypatch.setenv("COLUMNS", "80")
    parser = SUBPARSERS[name]
    short, full = parser.format_help(), parser.format_full_help()
    for action in parser._actions:
        if action.help in (None, argparse.SUPPRESS):
            continue
        flag = max(action.option_strings, key=len) if action.option_strings else action.dest
        assert flag in short, (name, flag)
        # argparse wraps the help (also after a hyphen): compare without the white space
        expanded = action.help % {"default": action.default, "prog": parser.prog}
        assert "".join(expanded.split()) in "".join(full.split()), (name, flag)
    assert max(len(line) for line in short.splitlines()) <= 80
