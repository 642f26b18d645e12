"""Shared pieces of the ``bbtool`` command line: the parser, argparse types, the common
plant/maneuver options, option helpers and the helpers every handler uses.

Each subcommand lives in a module of its own in this package (``plan``, ``rank``, ...)
with two functions: ``add_parser(subparsers, parents)``, which adds its parser (passing
``parents=parents`` so it gets the common options and ``--config``) and sets
``handler=run``, and ``run(args) -> int``, which does the work and returns the exit
status.  :data:`bbtool.cli.main.SUBCOMMANDS` lists them in help order.

A handler checks its options, calls the function of :mod:`bbtool.studies.tables` (or of the
subcommand's own module) that computes everything, and hands the result to
:func:`write_outputs` (:func:`write_experiment` for an experiments result), which writes
``--plot``, ``--out`` and ``--json`` (or the text summary, unless ``--quiet``) all together or not
at all.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import re
import sys
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any, NoReturn

import numpy as np

from ..base.convergence import CRITERION_TEXT, UNITS
from ..base.errors import BBToolError
from ..base.parameters import DEFAULT_SAMPLES
from ..base.validate import parse_float, parse_int
from ..design.weights import (
    DEFAULT_KALMAN_V,
    DEFAULT_KALMAN_W,
    DEFAULT_LQR_Q,
    DEFAULT_LQR_R,
    DESIGNS,
    WEIGHT_PARAMETERS,
)
from ..files.config import OPTION_KEYS, Setup, default_values, resolve_parameters
from ..files.io import OutputSet, check_writable, to_json
from ..paper.references import DEFAULT_AMPLITUDE, DEFAULT_PERIOD, OBJECTIVES, REFERENCE_NAMES
from ..paper.specs import REFERENCE_PARAMETERS, references_taking
from ..studies.tables import (  # noqa: F401  (the handlers' helpers, defined with the experiments)
    ensure_finite,
    sample_times,
    simulation_columns,
    stage_figure,
)

PROG = "bbtool"

# argparse (3.11) takes "-1e-3", "-2+1j" or "-inf" for option names, so "--r-init -1e-3"
# would fail with "expected one argument".  No bbtool option starts with "-<digit>", so
# anything that looks like a number is a value.
_NEGATIVE_NUMBER = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


_STATE_ARITY = re.compile(
    r"^(argument --x0|argument --xhat0|argument --dx0|argument --dxhat0): expected 4 arguments$"
)


class UsageError(BBToolError):
    """The command line is malformed (reported by argparse or by bbtool itself)."""


# -- the library's parameter names and the command line's options ----------------------------
#: The options named otherwise than ``--`` + the parameter with '-' for '_' (``lqr_q`` is
#: ``--lqr-q``, ``beam_length`` ``--beam-length``, ``m`` ``--m``), and the API's phrases
#: that are a flag on the command line.
PARAMETER_FLAGS = {
    "J_B": "--JB",
    "integral_pole": "--integral",
    "spreads": "--vary",
    "sweep=False": "--no-sweep",
    "mismatch=False": "--no-mismatch",
    "resume=True": "--resume",
}


def option_flag(parameter: str) -> str:
    """The command-line option of the API's ``parameter`` (``"lqr_q"`` -> ``"--lqr-q"``)."""
    return PARAMETER_FLAGS.get(parameter, "--" + parameter.replace("_", "-"))


def error_message(exc: BBToolError, options: Collection[str] | None = None) -> str:
    """The message of a library error as the command line says it: the parameters it
    names (:attr:`bbtool.base.errors.BBToolError.parameter`, written ``name`` or
    ``Owner.name``) become their options (``--name``), where the command has that option
    (``options``: its option strings; None: any).  A value from ``--config``, whose keys
    are named like the options, is named by its option too."""
    message = str(exc)
    names = getattr(exc, "parameter", None) or ()
    for name in (names,) if isinstance(names, str) else names:
        flag = option_flag(name)
        if options is not None and flag not in options:
            continue
        pattern = rf"(?<![\w.-])(?:[A-Z]\w*\.)?{re.escape(name)}(?![\w-])"
        message = re.sub(pattern, flag, message, count=1)
    return message


def first_sentence(text: str | None, stop: str = ".") -> str | None:
    """The first sentence of a help text: up to its first ``".  "`` (a full stop and two
    spaces, how bbtool's help texts end a sentence), or all of it; ended by ``stop``."""
    if not text:
        return text
    end = text.find(".  ")
    return text if end < 0 else text[:end] + stop


#: A subcommand with more options than this shows its usage as ``[OPTION ...]``.
_FULL_USAGE_OPTIONS = 12


class HelpFormatter(argparse.HelpFormatter):
    """``--help`` on one screen: every option's help cut to its first sentence.

    The help texts stay whole in the parsers: the CLI page of the documentation, generated
    from them, gives the details that a terminal's ``--help`` leaves out.
    """

    def __init__(self, prog: str, indent_increment: int = 2, max_help_position: int = 26,
                 width: int | None = None) -> None:
        super().__init__(prog, indent_increment, max_help_position, width)

    def _expand_help(self, action: argparse.Action) -> str:
        return first_sentence(super()._expand_help(action), stop="")


#: ``--help`` fits on a screen of this many lines.
HELP_LINES = 80
#: The option groups that ``--help`` lists by name alone when the whole text would not fit
#: (title prefixes, the first listed first): the plant's and the rig's parameters keep the
#: paper's values unless asked, the LQR weights and the firmware serve one design or loop.
COMPACT_GROUPS = ("plant and maneuver", "real rig", "weights of", "rig firmware", "reference")


def _option_usage(action: argparse.Action) -> str:
    """An option as it is written, e.g. ``--m KG`` or ``--waypoints T R ...``."""
    flag = max(action.option_strings, key=len)
    if action.nargs == 0:
        return flag
    metavar = action.metavar or action.dest.upper()
    if isinstance(metavar, tuple):
        return " ".join((flag, *metavar))
    if action.nargs in ("+", "*"):
        return f"{flag} {metavar} ..."
    return f"{flag} {metavar}"


def _names_block(names: Sequence[str], width: int) -> str:
    """``names`` two spaces apart in lines of at most ``width`` columns, indented by 2."""
    lines: list[str] = []
    for name in names:
        if lines and len(lines[-1]) + 2 + len(name) <= width:
            lines[-1] += "  " + name
        else:
            lines.append("  " + name)
    return "\n".join(lines) + "\n"


class _HelpAll(argparse.Action):
    """``--help-all``: the help with every option's text whole, then exit."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help=None):  # noqa: A002 - argparse's keyword
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        parser._print_message(parser.format_full_help(), sys.stdout)
        parser.exit()


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that raises UsageError instead of printing usage and exiting.

    Option prefixes are not accepted (``allow_abbrev=False``): scripts must keep working
    when new options are added.  ``--help`` shows the first sentence of the description
    and of each option's help (:class:`HelpFormatter`), the groups' titles (not their
    descriptions) and the epilog whole.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER
        if self.add_help:
            self.add_argument("--help-all", action=_HelpAll,
                              help="show the help with every option's text whole, and exit")

    def format_help(self) -> str:
        """argparse's help with the descriptions cut and a short usage line, on one screen.

        Where the whole text would run past :data:`HELP_LINES` lines, the option groups of
        :data:`COMPACT_GROUPS` (in that order, as many as needed) list their options'
        names alone; ``--help-all`` prints every text (:meth:`format_full_help`).
        """
        compact: list[str] = []
        text = self._help_text(compact)
        present = [g.title for g in self._action_groups if g.title and g._group_actions]
        for prefix in COMPACT_GROUPS:
            if text.count("\n") <= HELP_LINES:
                break
            compact += [title for title in present if title.startswith(prefix)]
            text = self._help_text(compact)
        return text

    def format_full_help(self) -> str:
        """Every option's help text whole (``--help-all``): argparse's own formatter."""
        formatter_class = self.formatter_class
        self.formatter_class = argparse.HelpFormatter
        try:
            return super().format_help()
        finally:
            self.formatter_class = formatter_class

    def _help_text(self, compact: Sequence[str]) -> str:
        formatter = self._get_formatter()
        usage = self.usage
        if usage is None and len(self._actions) > _FULL_USAGE_OPTIONS:
            usage = "%(prog)s [OPTION ...]"
        formatter.add_usage(usage, self._actions, self._mutually_exclusive_groups)
        formatter.add_text(first_sentence(self.description))
        for group in self._action_groups:
            formatter.start_section(group.title)
            if group.title in compact:  # the options' names, never broken across lines
                names = [_option_usage(a) for a in group._group_actions]
                formatter._add_item(_names_block, [names, formatter._width - 2])
            else:
                formatter.add_arguments(group._group_actions)
            formatter.end_section()
        if compact:
            formatter.add_text(f"(Groups listed by name alone: '{self.prog} --help-all' "
                               "gives every option's text.)")
        formatter.add_text(self.epilog)
        return formatter.format_help()

    def _print_message(self, message: str, file: Any = None) -> None:
        # argparse ignores a failed write (so "--help > /dev/full" would exit 0); a help or
        # version text that cannot be written is an error like any other output
        if not message:
            return
        file = file or sys.stderr
        try:
            file.write(message)
            file.flush()
        except BrokenPipeError:  # "--help | head": the reader has what it wanted
            return
        except (OSError, ValueError) as exc:
            reason = exc.strerror.lower() if getattr(exc, "strerror", None) else "it is closed"
            raise UsageError(f"cannot write the help text: {reason}") from None

    def error(self, message: str) -> NoReturn:
        message = " ".join(message.split())
        # the 4-number state options: say which four numbers are expected
        message = _STATE_ARITY.sub(
            r"\1: expected 4 numbers, r [m], r_dot [m/s], theta [rad], theta_dot [rad/s]",
            message,
        )
        raise UsageError(message)


# -- argparse types ------------------------------------------------------------------------
def finite_float(text: str) -> float:
    """argparse type: a finite real number (``nan`` and ``inf`` are refused)."""
    try:
        value = parse_float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


@functools.cache  # one function per range: an option is the same in every subcommand
def integer_at_least(
    lower: int, upper: int | None = None, *, range_below: bool = False
) -> Callable[[str], int]:
    """An argparse type: an integer >= ``lower`` (and at most ``upper``), decimal digits only.

    Parameters
    ----------
    lower : int
        The smallest value.
    upper : int, optional
        The largest value (default: no limit).
    range_below : bool
        Name the whole range, not only the lower limit, for a value below it.

    Returns
    -------
    callable
        The type: text -> int, ``argparse.ArgumentTypeError`` for other text.
    """

    def parse(text: str) -> int:
        try:
            value = parse_int(text)
        except ValueError:
            value = None
        if value is None or (value < lower and not range_below):
            raise argparse.ArgumentTypeError(f"must be an integer >= {lower}, got {text!r}")
        if value < lower or (upper is not None and value > upper):
            raise argparse.ArgumentTypeError(
                f"must be an integer from {lower} to {upper}, got {text!r}"
            )
        return value

    parse.__name__ = f"integer >= {lower}"
    return parse


#: Upper limit of ``--samples`` (a table of 10^6 rows already takes about 1.5 GB to build).
MAX_SAMPLES = 1_000_000

#: argparse type of ``--samples``: an integer from 2 to :data:`MAX_SAMPLES`.
sample_count = integer_at_least(2, MAX_SAMPLES)

#: argparse type: an integer >= 1 (chunk sizes).
positive_int = integer_at_least(1)


def gain_ratio(text: str) -> float:
    """argparse type of ``--max-gain``: a number > 1, or ``inf`` (no bound)."""
    try:
        value = parse_float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number > 1 (or inf), got {text!r}"
        ) from None
    if math.isnan(value) or value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a number > 1 (or inf), got {text!r}")
    return value


# -- common options --------------------------------------------------------------------------
#: (flag, dest = config key, metavar, help) of the options every subcommand takes; the
#: dests are exactly bbtool.files.config.OPTION_KEYS.
_COMMON_OPTIONS: tuple[tuple[str, str, str, str], ...] = (
    ("--m", "m", "KG", "ball mass m [kg]"),
    ("--R", "R", "M", "ball radius R [m]"),
    ("--J", "J", "KG_M2", "beam moment of inertia J [kg m^2]"),
    ("--JB", "JB", "KG_M2", "ball moment of inertia J_B [kg m^2]"),
    ("--g", "g", "M_S2", "gravitational acceleration g [m/s^2]"),
    (
        "--beam-length",
        "beam_length",
        "M",
        "half-length L of the beam [m]",
    ),
    ("--r-init", "r_init", "M", "initial ball position r_init [m]"),
    ("--r-final", "r_final", "M", "final ball position r_final [m]"),
    ("--t-i", "t_i", "S", "start of the maneuver t_i [s]"),
    ("--t-f", "t_f", "S", "end of the maneuver t_f [s]"),
    ("--t-end", "t_end", "S", "end of the output horizon [0, t_end] [s]"),
)


def _common_parser() -> argparse.ArgumentParser:
    """Parent parser of every subcommand: plant/maneuver options and --config."""
    parent = _Parser(add_help=False)
    defaults = default_values()
    group = parent.add_argument_group(
        "plant and maneuver (the paper's by default, section 3.1)",
        "defaults are the paper's values (section 3.1) and t_end = 8 s",
    )
    for flag, dest, metavar, text in _COMMON_OPTIONS:
        group.add_argument(flag, dest=dest, type=finite_float, metavar=metavar,
                           help=f"{text} (default {defaults[dest]:g})")
    group.add_argument(
        "--config", metavar="FILE.toml",
        help="TOML file of [plant] and [maneuver] (options win).  Its keys are "
        "named like the options, '_' for '-'; options given on the command line win over "
        "the file",
    )
    return parent


def add_samples_option(parser: argparse.ArgumentParser, default: int = DEFAULT_SAMPLES) -> None:
    """``--samples N``: number of output samples on [0, t_end].

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    default : int
        The default number of samples.
    """
    parser.add_argument(
        "--samples", type=sample_count, default=default, metavar="N",
        help="output samples on [0, t_end] (default %(default)s).  An integer "
        f">= 2 (at most {MAX_SAMPLES})",
    )


def add_json_option(parser: argparse.ArgumentParser, help: str) -> None:  # noqa: A002
    """``--json`` (dest ``json``): a JSON object on stdout instead of the text summary;
    mutually exclusive with ``--quiet`` (dest ``quiet``: no text summary).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    help : str
        What the JSON object has.
    """
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--json", action="store_true",
                       help=f"print a JSON summary on stdout.  It has {help}")
    add_quiet_option(group)


def add_quiet_option(parser: argparse.ArgumentParser) -> None:
    """``--quiet`` flag (dest ``quiet``): no text summary on stdout.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser (or a mutually exclusive group of it).
    """
    parser.add_argument(
        "--quiet", action="store_true",
        help="print no summary on stdout.  Without it the text summary is printed, whether "
        "or not --out writes a file",
    )


def add_plot_option(parser: argparse.ArgumentParser, help: str) -> None:  # noqa: A002
    """``--plot F.png`` (dest ``plot``).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    help : str
        What the figure shows.
    """
    parser.add_argument(
        "--plot", metavar="F.png",
        help=f"{help}.  The format follows the extension (.png, .pdf, .svg, ...)"
    )


def add_outputs(parser: argparse.ArgumentParser, json: str, plot: str, *,
                out: str = "write the table as CSV",
                samples: int | None = DEFAULT_SAMPLES) -> None:
    """The outputs of a subcommand that writes a table, and its reference: ``--samples``
    (unless ``samples`` is None), ``--out F.csv``, ``--json`` | ``--quiet``, ``--plot`` and
    :func:`add_reference_options`, in that order.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    json : str
        What the JSON summary has.
    plot : str
        What ``--plot`` saves.
    out : str
        The help of ``--out``.
    samples : int or None
        The default of ``--samples``; None: no ``--samples``.
    """
    if samples is not None:
        add_samples_option(parser, samples)
    parser.add_argument("--out", metavar="F.csv", help=out)
    add_json_option(parser, json)
    add_plot_option(parser, plot)
    add_reference_options(parser)


# -- helpers for handlers --------------------------------------------------------------------
def resolve_setup(args: argparse.Namespace) -> Setup:
    """``Setup(plant, maneuver, t_end)`` from defaults, ``--config`` and the options."""
    overrides = {key: getattr(args, key, None) for key in OPTION_KEYS}
    return resolve_parameters(getattr(args, "config", None), overrides)


def check_outputs(*paths: str | os.PathLike | None) -> None:
    """Fail early (OutputError) if an output path that was given cannot be written.

    Two outputs naming the same regular file would silently overwrite one another: that
    is a UsageError too (special files such as /dev/null may be shared).
    """
    seen: set[str] = set()
    for path in paths:
        if path is None:
            continue
        check_writable(path)
        if os.path.exists(path) and not os.path.isfile(path):
            continue
        real = os.path.realpath(os.fspath(path))
        if real in seen:
            raise UsageError(
                f"two outputs name the same file '{os.fspath(path)}'; give each output "
                "(--out, --plot, ...) a file of its own"
            )
        seen.add(real)


def start_outputs(args: argparse.Namespace, *paths: str | os.PathLike | None) -> OutputSet:
    """The :class:`bbtool.files.io.OutputSet` of a handler; every output path is checked now.

    Besides :func:`check_outputs`, an output naming a file the command reads is refused:
    the ``--config`` file, the ``--reference-file`` (also when the [reference] table of
    the configuration names it) and anything inside the ``--checkpoint`` directory.
    """
    check_outputs(*paths)
    checkpoint = getattr(args, "checkpoint", None)
    outputs = OutputSet(
        inputs=command_inputs(args), input_directories={"--checkpoint": checkpoint}
    )
    outputs.check(*paths)
    return outputs


def command_inputs(args: argparse.Namespace) -> dict[str, Any]:
    """The files a command reads, by the option that names them: ``--config`` and the
    reference file (given as ``--reference-file`` or in the configuration's [reference])."""
    from ..files.config import reference_values

    config = getattr(args, "config", None)
    reference_file = getattr(args, "reference_file", None)
    if reference_file is None and config is not None:
        reference_file = reference_values(config).get("reference_file")
    return {"--config": config, "--reference-file": reference_file}


def write_outputs(
    args: argparse.Namespace,
    outputs: OutputSet,
    *,
    figure: Callable[[], Any],
    table: Mapping[str, Any] | str | Callable[[], Mapping[str, Any] | str],
    summary: Any,
    text: Callable[[], str],
    extra: Callable[[OutputSet], None] | None = None,
) -> None:
    """The last step of a handler: its outputs, all of them or none.

    ``--plot`` saves ``figure()`` (drawn only then, with the Agg backend), ``extra``
    stages further files (``simulate --animate``), ``--out`` writes ``table`` (CSV
    columns, or CSV text already formatted, or a function returning either, called only
    then), and ``--json`` prints ``summary``; without ``--json``, ``text()`` is printed
    instead (whether or not ``--out`` is given), unless ``--quiet``.  Nothing is written
    unless every output could be staged (:class:`bbtool.files.io.OutputSet`).
    """
    with outputs:
        if getattr(args, "plot", None) is not None:
            use_agg_backend()  # before bbtool.plots can import pyplot
            stage_figure(outputs, args.plot, figure())
        if extra is not None:
            extra(outputs)
        if args.out is not None:
            table = table() if callable(table) else table
            if isinstance(table, str):
                outputs.text(args.out, table)
            else:
                outputs.csv(args.out, table)
        if args.json:
            outputs.stdout(to_json(summary))
        elif not getattr(args, "quiet", False):
            outputs.stdout(text())


def write_experiment(
    args: argparse.Namespace,
    outputs: OutputSet,
    experiment: Any,
    text: Callable[[], str],
    extra: Callable[[OutputSet], None] | None = None,
) -> None:
    """:func:`write_outputs` of a :mod:`bbtool.studies.tables` result: ``--plot`` its
    figure, ``--out`` its table, ``--json`` its summary (else ``text()``, unless
    ``--quiet``)."""
    write_outputs(
        args, outputs, figure=experiment.figure, table=experiment.table,
        summary=experiment.summary, text=text, extra=extra,
    )


def use_agg_backend() -> None:
    """Select matplotlib's non-interactive Agg backend unless pyplot is already in use."""
    if "matplotlib.pyplot" not in sys.modules:
        import matplotlib

        matplotlib.use("Agg")


def study_figure(name: str, result: Any) -> Any:
    """The figure ``bbtool.plots.studies.<name>(result)`` (imported only when drawn)."""
    from ..plots import studies

    return getattr(studies, name)(result)


# -- poles and designs (shared by gains, simulate, sweep) ------------------------------------
def add_controller_option(parser: argparse.ArgumentParser) -> None:
    """``--controller state|output``: the loop of section 4.1 or 4.2 (default state).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    """
    parser.add_argument(
        "--controller", choices=("state", "output"), default="state", metavar="NAME",
        help="state (default)|output: the loop of 4.1 or 4.2.  state: the "
        "state-feedback loop of section 4.1 (Figure 4); output: the same law on the estimate "
        "of the time-varying observer of section 4.2, which measures r (Figures 5-6)",
    )


def add_pole_options(parser: argparse.ArgumentParser) -> None:
    """``--poles P P P P`` and ``--observer-poles P P P P``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    """
    from ..base.poles import DEFAULT_OBSERVER_POLES, PAPER_POLES

    parser.add_argument(
        "--poles", nargs="+", metavar="P",
        help=f"4 controller poles (default {' '.join(f'{p:g}' for p in PAPER_POLES)}).  "
        "Real (-2) or complex in conjugate pairs (-2+1j -2-1j); the default is the paper's",
    )
    parser.add_argument(
        "--observer-poles", nargs="+", metavar="P",
        help=f"4 observer poles (default {' '.join(f'{p:g}' for p in DEFAULT_OBSERVER_POLES)})."
        "  Written like --poles",
    )


def add_design_options(parser: argparse.ArgumentParser) -> None:
    """``--poles``, ``--observer-poles``, ``--design paper|ltv|lqr``, ``--max-gain`` (the
    bound of :mod:`bbtool.design.gain_bound`) and the weights of ``--design lqr``
    (:func:`add_weight_options`).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    """
    from ..design.gain_bound import DEFAULT_MAX_GAIN

    add_pole_options(parser)
    parser.add_argument(
        "--design", choices=DESIGNS, default="paper", metavar="NAME",
        help="paper (default)|ltv|lqr: the gain design.  paper: the paper's frozen-time "
        "closed forms; ltv: exact LTV pole placement; lqr: the time-varying LQR and "
        "Kalman-Bucy filter (weights --lqr-q, --lqr-r, --kalman-w, --kalman-v instead of poles)",
    )
    parser.add_argument(
        "--max-gain", type=gain_ratio, default=DEFAULT_MAX_GAIN, metavar="RATIO",
        help="refuse gains above RATIO x at rest (default %(default)g).  "
        "A unit-free ratio, for any design, peaks along the nominal; inf: no bound.  The "
        "paper's design of the paper's maneuver peaks at 1.4, the LTV design of r 0.3 -> 0.7 "
        "m in 2 s at 1130",
    )
    add_weight_options(parser)


def add_weight_options(parser: argparse.ArgumentParser) -> None:
    """``--lqr-q Q1..Q4 --lqr-r R --kalman-w W1..W4 --kalman-v V`` of --design lqr.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    """

    def shown(values) -> str:
        return " ".join(f"{v:g}" for v in np.atleast_1d(values))

    group = parser.add_argument_group(
        "weights of --design lqr (units of r, r_dot, theta, theta_dot, tau)",
        "diagonal weights in the units of (r, r_dot, theta, theta_dot) = (m, m/s, rad, "
        "rad/s) and tau (N m); entries >= 0, R and V > 0",
    )
    group.add_argument(
        "--lqr-q", nargs=4, type=finite_float, metavar=("Q1", "Q2", "Q3", "Q4"),
        help=f"diagonal of Q (default {shown(DEFAULT_LQR_Q)}).  The LQR state weight",
    )
    group.add_argument(
        "--lqr-r", type=finite_float, metavar="R",
        help=f"weight of tau - tau* (default {shown(DEFAULT_LQR_R)}).  The LQR "
        "input weight, in 1/(N m)^2",
    )
    group.add_argument(
        "--kalman-w", nargs=4, type=finite_float, metavar=("W1", "W2", "W3", "W4"),
        help=f"diagonal of W (default {shown(DEFAULT_KALMAN_W)}).  The "
        "Kalman-Bucy process-noise intensity",
    )
    group.add_argument(
        "--kalman-v", type=finite_float, nargs="+", metavar="V",
        help=f"noise intensity V of r (default {shown(DEFAULT_KALMAN_V)}).  The "
        "Kalman-Bucy measurement-noise intensity of r, in m^2 s; with --measure r theta one "
        "value per signal, V_R V_THETA (m^2 s, rad^2 s; default V_THETA 0.03)",
    )


def design_weights(args: argparse.Namespace):
    """(LQRWeights, KalmanWeights) of ``--design lqr``, or (None, None) for the others
    (:func:`bbtool.design.weights.design_weights` of :func:`weight_values`)."""
    from ..design.weights import design_weights as weights_of

    observer = getattr(args, "controller", "output") != "state"
    return weights_of(getattr(args, "design", "paper"), observer=observer,
                      **weight_values(args))


def weight_values(args: argparse.Namespace) -> dict[str, Any]:
    """The weights of ``--design lqr`` given as options, by name (None: not given).

    The weights apply to --design lqr only, and poles do not apply to it: either mix is
    a UsageError rather than an option silently ignored.  The Kalman weights need an
    observer (--controller output where there is a --controller).
    """
    given = {name: getattr(args, name, None)
             for name in WEIGHT_PARAMETERS["lqr"] + WEIGHT_PARAMETERS["kalman"]}
    design = getattr(args, "design", "paper")
    if design != "lqr":
        if given["lqr_qi"] is not None:
            raise UsageError(
                f"--lqr-qi weights the integral state of --design lqr; with --design {design} "
                "integral action takes its pole instead: --integral P"
            )
        for name, value in given.items():
            if value is not None and name != "kalman_wd":
                raise UsageError(
                    f"{option_flag(name)} applies to --design lqr only (got --design {design})"
                )
    else:
        for flag, dest in (("--poles", "poles"), ("--observer-poles", "observer_poles")):
            if getattr(args, dest, None) is not None:
                raise UsageError(
                    f"{flag} does not apply to --design lqr (it places no poles: set its "
                    "weights --lqr-q, --lqr-r, --kalman-w, --kalman-v instead)"
                )
    observer = getattr(args, "controller", "output") != "state"
    if not observer:
        for name in ("kalman_w", "kalman_v"):
            if given[name] is not None:
                raise UsageError(f"{option_flag(name)} applies to --controller output only")
    if design != "lqr":
        return {}
    if not observer:  # --kalman-wd is the rig observer's option too
        return {name: given[name] for name in WEIGHT_PARAMETERS["lqr"]}
    return given


def resolve_poles(args: argparse.Namespace) -> tuple[tuple, tuple]:
    """(controller, observer) poles of ``--poles`` and ``--observer-poles`` (validated later
    by the designs), or the defaults.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.

    Returns
    -------
    poles, observer_poles : tuple of complex
        The poles [1/s]; real ones as floats.
    """
    from ..base.poles import (
        DEFAULT_OBSERVER_POLES,
        PAPER_POLES,
        characteristic_coefficients,
        parse_pole,
    )

    resolved = []
    for values, default, what in ((args.poles, PAPER_POLES, "controller poles"),
                                  (getattr(args, "observer_poles", None),
                                   DEFAULT_OBSERVER_POLES, "observer poles")):
        if values is None:
            resolved.append(tuple(default))
            continue
        try:
            poles = tuple(parse_pole(v) for v in values)
        except BBToolError as exc:  # say which option: --poles or --observer-poles
            raise type(exc)(f"{what}: {exc}") from None
        characteristic_coefficients(poles, 4, what)  # PoleError with a clear message
        resolved.append(tuple(p.real if p.imag == 0 else p for p in poles))
    return resolved[0], resolved[1]


# -- simulate --------------------------------------------------------------------------------
#: Exit status of a run that was carried out but did not converge within the tolerance.
EXIT_NOT_CONVERGED = 1

#: Exit status of a run that diverged (as for bad input: "bbtool: error: ..." on stderr).
EXIT_DIVERGED = 2

_EXIT_STATUS_TEXT = (
    "Criteria: " + CRITERION_TEXT + ".  "
    "exit status: 0 if the run converged; 1 if it ran but did not converge; 2 if it "
    "diverged (outputs written) or for bad input (nothing written); 3 for an internal "
    "error; 130 on Ctrl-C and 143 on SIGTERM."
)

#: The criteria of a subcommand classifying closed loops, stated once (its ``epilog``).
CRITERIA_EPILOG = "Criteria: " + CRITERION_TEXT + "."

#: The exit statuses of a subcommand without closed loops (the ``epilog`` of its parser).
EXIT_STATUS_TEXT = (
    "exit status: 0 on success; 2 for bad input or an output that cannot be written (one "
    "line on stderr, nothing written); 3 for an internal error; 130 on Ctrl-C and 143 on "
    "SIGTERM (nothing written)."
)


def add_initial_states(parser: argparse.ArgumentParser, observer: bool = True) -> None:
    """``--x0`` | ``--dx0`` and (``observer``) ``--xhat0`` | ``--dxhat0``: absolute states
    or deviations from the nominal x*(0), each pair mutually exclusive, with the same help
    in every subcommand that simulates closed loops from one initial state (the defaults
    of :mod:`bbtool.studies.scenarios`, a light module).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    observer : bool
        Also the observer's initial estimate.
    """
    from ..studies.scenarios import DEFAULT_DX0, DEFAULT_OUTPUT_DX0

    dx0_state = " ".join(f"{v:g}" for v in DEFAULT_DX0)
    dx0_output = " ".join(f"{v:g}" for v in DEFAULT_OUTPUT_DX0)
    states = [("x0", "plant initial state x(0) (default x*(0) + --dx0)",
               f"x(0) - x*(0) (default {dx0_state}; output {dx0_output}).  The plant's initial "
               "state as a deviation from the nominal initial state x*(0), so that every "
               "maneuver starts as far from its own nominal; not with --x0")]
    if observer:
        states.append(("xhat0", "observer's initial estimate (default x*(0)).  Output feedback "
                       "only; the default is the nominal initial state",
                       "x_hat(0) - x*(0) (default 0 0 0 0).  The observer's initial estimate "
                       "as a deviation from the nominal initial state; output feedback only; "
                       "not with --xhat0"))
    for which, absolute, deviation in states:
        group = parser.add_mutually_exclusive_group()
        for flag, text, metavar in ((f"--{which}", absolute, ("R", "RD", "TH", "THD")),
                                    (f"--d{which}", deviation, ("DR", "DRD", "DTH", "DTHD"))):
            group.add_argument(
                flag, nargs=4, type=finite_float, metavar=metavar,
                help=f"{text}.  Four numbers: r [m], r_dot [m/s], theta [rad], theta_dot "
                "[rad/s]",
            )


def scenario_from_args(args: argparse.Namespace, setup: Setup, controller: str):
    """The :class:`bbtool.studies.scenarios.Scenario` of the options (poles, design, x0, ...):
    :func:`bbtool.studies.scenarios.scenario_from_spec` of their values.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.
    setup : bbtool.files.config.Setup
        Plant, maneuver and horizon.
    controller : {"state", "output"}
        The loop of section 4.1 or 4.2.

    Returns
    -------
    Scenario
        The scenario (no rig, no integral action: :func:`bbtool.cli.rig_options.loop_scenario`).
    """
    from ..studies.scenarios import scenario_from_spec

    def given(name):
        value = getattr(args, name, None)
        return None if value is None else tuple(value)

    reference, weights = resolve_reference(args, setup), weight_values(args)
    poles, observer_poles = resolve_poles(args)
    return scenario_from_spec(
        controller,
        reference=reference,
        design=args.design,
        weights=weights,
        plant=setup.plant,
        maneuver=setup.maneuver,
        t_end=setup.t_end,
        samples=getattr(args, "samples", None) or DEFAULT_SAMPLES,
        poles=poles,
        observer_poles=observer_poles,
        max_gain=getattr(args, "max_gain", None),
        x0=given("x0"),
        xhat0=given("xhat0"),
        dx0=given("dx0"),
        dxhat0=given("dxhat0"),
        exact=bool(getattr(args, "exact", False)),
    )


def convergence_message(resp, summary: Mapping[str, Any], scenario=None) -> str | None:
    """The stderr line of a run that diverged or did not converge (None if it converged).

    The hint of a diverged run depends on how it started: smaller initial deviations can
    only help a run that did not start on the nominal (``scenario.starts_on_nominal``).
    """
    if summary["converged"]:
        return None
    if resp.diverged:
        if scenario is not None and scenario.starts_on_nominal:
            other = "" if scenario.design == "paper" else " or the paper's design (--design paper)"
            hint = (
                "it started on the nominal, so the design itself does not hold the ball on it: "
                f"try other poles, a longer maneuver{other}"
            )
        else:
            hint = "try smaller initial deviations, other poles or a slower maneuver"
        return f"{PROG}: error: simulation {resp.divergence or 'diverged'} ({hint})"
    convergence = summary["convergence"]
    t0, t1 = convergence["window"]
    failed = "; ".join(
        f"max |{f['quantity']} - {f['quantity']}*| = {f['max_abs_error']:.4g} "
        f"{UNITS[f['quantity']]} at t = {f['t']:.4g} s (tolerance {f['tolerance']:g})"
        for f in convergence["failed"]
    )
    return (
        f"{PROG}: simulation did not converge: over the settling window [{t0:g}, {t1:g}] s, "
        f"{failed}"
    )



# -- references (every subcommand that plans) -------------------------------------------------
def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = finite_float(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


#: argparse type of ``--smoothness``: the member N of the psi family of eq. (5), 1 to 50.
smoothness_value = integer_at_least(1, 50, range_below=True)


def reference_name(text: str) -> str:
    """argparse type of ``--reference``: the retired name ``optimal`` gets a pointer."""
    if text == "optimal":
        raise argparse.ArgumentTypeError(
            "'optimal' is now 'min-time' (--reference min-time: the shortest move under "
            "the limits; --objective min-peak-angle|min-effort for a given --t-f)"
        )
    return text


def add_reference_options(parser: argparse.ArgumentParser) -> None:
    """The ball reference r*(t) options shared by every subcommand that plans.

    ``--reference rest|waypoints|harmonic|samples|min-time`` (default ``rest``, the paper's
    eq. (5)), ``--smoothness``, ``--waypoints``, ``--amplitude``, ``--period``,
    ``--reference-file``, ``--theta-max``, ``--theta-dot-max``, ``--tau-max``,
    ``--r-dot-max``, ``--objective`` (and ``--exact``).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    """
    group = parser.add_argument_group(
        "reference r*(t) (default: eq. (5) from --r-init to --r-final)",
        "the ball reference r*(t) that is planned; by default the paper's rest-to-rest "
        "move of eq. (5) from --r-init to --r-final during [--t-i, --t-f].",
    )
    group.add_argument(
        "--reference", type=reference_name, choices=REFERENCE_NAMES, metavar="NAME",
        help="rest (default)|waypoints|harmonic|samples|min-time.  "
        "rest: eq. (5); waypoints: eq. (5) moves through --waypoints; harmonic: "
        "r_init + A sin(2 pi (t - t_i)/P), blended in during [t_i, t_f]; samples: a "
        "smoothing spline through --reference-file; min-time: the shortest rest-to-rest "
        "move within --theta-max, --theta-dot-max, --tau-max, --r-dot-max (t_f = t_i + "
        "duration), or with --objective the best move of duration --t-f - --t-i "
        "(also the [reference] table of --config)",
    )
    for flag, keywords in (
        ("--smoothness", dict(
            type=smoothness_value, metavar="N",
            help="psi of degree 2N+1 instead of eq. (5).  Its derivatives 1..N vanish at both "
            "ends (rest, waypoints, harmonic)")),
        ("--waypoints", dict(
            nargs="+", type=finite_float, metavar="T R",
            help="waypoints T1 R1 T2 R2 ... [s m], times increasing.  Rest at R1 until T1, "
            "then eq. (5) moves to R2 at T2, ...; '--waypoints 2 0.8 5.5 0.3' is the paper's")),
        ("--amplitude", dict(
            type=finite_float, metavar="M",
            help=f"harmonic amplitude A [m] (default {DEFAULT_AMPLITUDE:g})")),
        ("--period", dict(
            type=positive_float, metavar="S",
            help=f"harmonic period P [s] (default pi = {DEFAULT_PERIOD:.4g})")),
        ("--reference-file", dict(
            metavar="F.csv",
            help="samples of r*(t), CSV columns t [s], r [m].  A header row, and samples "
            "covering [0, t_end]")),
        ("--theta-max", dict(
            type=positive_float, metavar="RAD",
            help="min-time: limit on |theta*| [rad].  Below pi/2")),
        ("--theta-dot-max", dict(
            type=positive_float, metavar="RAD_S", help="min-time: limit on |theta*'| [rad/s]")),
        ("--r-dot-max", dict(
            type=positive_float, metavar="M_S",
            help="min-time: limit on the ball's speed |r*'| [m/s]")),
        ("--objective", dict(
            choices=OBJECTIVES, metavar="NAME",
            help="min-time (default)|min-peak-angle|min-effort.  For --reference min-time; "
            "min-time: the duration is planned (--t-f refused); min-peak-angle: least max "
            "|theta*|, min-effort: least integral of (tau* - m g r*)^2, over the duration "
            "--t-f - --t-i, within the limits")),
    ):
        group.add_argument(flag, **keywords)
    add_shared_option(parser, "--tau-max", group)
    add_shared_option(parser, "--exact", group)


def add_shared_option(parser: argparse.ArgumentParser, flag: str, group=None) -> None:
    """An option that several option groups of a subcommand take, added once, by whichever
    group asks first: ``--exact`` (along the exact nominal of eq. (2)) or ``--tau-max``
    (the one actuator limit on |tau| [N m]: a simulated actuator saturates there, and the
    min-time reference keeps the planned torque within it).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    flag : {"--exact", "--tau-max"}
        The option.
    group : argparse group, optional
        The group that lists it (default: the parser's options).
    """
    if flag in parser._option_string_actions:
        return
    if flag == "--exact":
        (group or parser).add_argument(
            "--exact", action="store_true",
            help="along the exact nominal of eq. (2).  Plan, linearize, design and simulate "
            "along it (theta* with the centripetal term, tau* from the second row; any "
            "reference) instead of the approximate one of eq. (6)-(7)",
        )
    else:
        (group or parser).add_argument(
            "--tau-max", type=positive_float, metavar="N_M",
            help="actuator limit on |tau| [N m] (default none).  A simulated actuator "
            "saturates there, and --reference min-time keeps the planned torque within it, "
            "|tau*(t)| <= tau_max",
        )


def resolve_reference(args: argparse.Namespace, setup: Setup):
    """The ball reference of the options (:mod:`bbtool.paper.references`), built and validated.

    Subcommands without the reference options get the paper's rest-to-rest move of
    ``setup.maneuver``.  An option that does not belong to the chosen reference is a
    UsageError (``--tau-max`` excepted: it is also the actuator limit of a simulation).
    """
    cached = vars(args).get("_resolved_reference")
    if cached is not None and cached[0] == setup:
        return cached[1]
    reference = _build_reference(args, setup)
    vars(args)["_resolved_reference"] = (setup, reference)
    return reference


def _build_reference(args: argparse.Namespace, setup: Setup):
    """:func:`bbtool.paper.specs.reference_from_spec` of the options (and of the [reference]
    table of ``--config``, which the options win over)."""
    from ..files.config import reference_values
    from ..paper.specs import reference_from_spec

    in_file = reference_values(getattr(args, "config", None))
    name = getattr(args, "reference", None) or in_file.get("reference") or "rest"
    keys = REFERENCE_PARAMETERS[name]
    values = {}
    for key in ("smoothness", "waypoints", "amplitude", "period", "reference_file",
                "theta_max", "theta_dot_max", "r_dot_max", "objective"):
        value = getattr(args, key, None)
        if value is not None and key not in keys:
            raise UsageError(
                f"{option_flag(key)} applies to --reference "
                f"{' or '.join(references_taking(key))}, not to --reference {name}"
            )
        # the file's entries for other references are left unused
        if key in keys:
            values[key] = in_file.get(key) if value is None else value
    if name == "waypoints":
        flat = values["waypoints"]
        if flat is None or len(flat) < 4 or len(flat) % 2:
            count = "none" if flat is None else len(flat)
            raise UsageError(
                "--reference waypoints needs --waypoints T1 R1 T2 R2 ... (pairs of a time "
                f"[s] and a position [m], at least two pairs), got {count} numbers"
            )
        values["waypoints"] = list(zip(flat[::2], flat[1::2], strict=True))
    if name == "samples" and values["reference_file"] is None:
        raise UsageError("--reference samples needs --reference-file F.csv (columns t, r)")
    if name == "min-time":
        t_f_given = getattr(args, "t_f", None) is not None
        if (values["objective"] or "min-time") == "min-time" and t_f_given:
            raise UsageError(
                "--t-f does not apply to --reference min-time with the min-time objective (it "
                "plans the duration); drop --t-f, or give --objective min-peak-angle or "
                "min-effort for a move of duration --t-f - --t-i"
            )
        values["tau_max"] = getattr(args, "tau_max", None)
    return reference_from_spec(name, setup.maneuver, plant=setup.plant, t_end=setup.t_end,
                               **values)


# -- chunked runs on a cluster (sweep, atlas, montecarlo, compare) ----------------------------
def run_on_backend(args: argparse.Namespace, label: str, run: Callable, *positional):
    """``run(*positional, options=RunOptions(...))`` with the options of
    :func:`add_backend_options`, a progress line on a terminal and SIGTERM treated like
    Ctrl-C (sweep, atlas, montecarlo, compare).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.
    label : str
        The subcommand, for the progress line.
    run : callable
        The study.
    *positional
        Its positional arguments.

    Returns
    -------
    object
        What ``run`` returns.
    """
    from ..studies.distributed import (
        ChunkProgress,
        DaskExecutor,
        RunOptions,
        terminate_as_interrupt,
    )

    if args.resume and args.checkpoint is None:
        raise UsageError("--resume needs --checkpoint DIR (the checkpoint to continue)")
    distributed = args.workers is not None or args.scheduler is not None
    progress = ChunkProgress(f"{PROG} {label}")
    options = RunOptions(
        chunk_size=args.chunk_size,
        executor=DaskExecutor(args.workers, args.scheduler) if distributed else None,
        checkpoint=args.checkpoint,
        resume=args.resume,
        on_chunk=progress,
    )
    try:
        with terminate_as_interrupt():
            result = run(*positional, options=options)
    except BaseException:
        progress.abandon()
        raise
    progress.close()
    return result


def add_backend_options(parser: argparse.ArgumentParser, chunk_size: int | None) -> None:
    """--workers, --scheduler, --chunk-size, --checkpoint, --resume: the
    :class:`bbtool.studies.distributed.RunOptions` of :func:`run_on_backend`.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    chunk_size : int or None
        The default of --chunk-size (None: each study's own).
    """
    from ..studies.distributed import MAX_WORKERS

    shown = "each study's own" if chunk_size is None else "%(default)s"
    group = parser.add_argument_group("running the runs in chunks (the same results whichever way)")
    where = group.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=integer_at_least(1, MAX_WORKERS), metavar="N",
        help=f"N local dask workers, 1 to {MAX_WORKERS} (default: serially here).  A dask "
        "LocalCluster of N worker processes on this machine (needs bbtool[distributed])",
    )
    where.add_argument(
        "--scheduler", metavar="ADDRESS",
        help="the dask scheduler at tcp://HOST:PORT.  Runs the chunks on that running "
        "scheduler (needs bbtool[distributed])",
    )
    group.add_argument(
        "--chunk-size", type=positive_int, metavar="N", default=chunk_size,
        help=f"runs per chunk (default {shown}).  One chunk is one batch integration and one "
        "task",
    )
    group.add_argument(
        "--checkpoint", metavar="DIR",
        help="write every finished chunk to DIR.  DIR is new or empty; a manifest of the "
        "configuration is written with the chunks",
    )
    group.add_argument(
        "--resume", action="store_true",
        help="continue the --checkpoint DIR, skipping its chunks.  Refused for a checkpoint "
        "of another configuration",
    )
