"""Shared pieces of the ``bbtool`` command line: the parser, argparse types, the common
plant/maneuver options, option helpers and the helpers every handler uses.

Each subcommand lives in a module of its own in this package (``plan``, ``rank``, ...)
with two functions: ``add_parser(subparsers, parents)``, which adds its parser (passing
``parents=parents`` so it gets the common options and ``--config``) and sets
``handler=run``, and ``run(args) -> int``, which does the work and returns the exit
status.  :data:`bbtool.cli.main.SUBCOMMANDS` lists them in help order.

A handler checks its options, calls the function of :mod:`bbtool.experiments` (or of the
subcommand's own module) that computes everything, and hands the result to
:func:`write_outputs` (:func:`write_experiment` for an experiments result), which writes
``--plot``, ``--out`` and ``--json`` (or the text summary) all together or not at all.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NoReturn

import numpy as np

from ..config import OPTION_KEYS, Setup, default_values, resolve_parameters
from ..convergence import CRITERION_TEXT, UNITS
from ..errors import BBToolError
from ..experiments import (  # noqa: F401  (the handlers' helpers, defined with the experiments)
    ensure_finite,
    sample_times,
    simulation_columns,
    stage_figure,
)
from ..io import OutputSet, check_writable, save_figure, to_json, write_stdout

PROG = "bbtool"

#: Default number of output samples on [0, t_end] (0.01 s apart for t_end = 8 s).
DEFAULT_SAMPLES = 801

# argparse (3.11) takes "-1e-3", "-2+1j" or "-inf" for option names, so "--r-init -1e-3"
# would fail with "expected one argument".  No bbtool option starts with "-<digit>", so
# anything that looks like a number is a value.
_NEGATIVE_NUMBER = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


_STATE_ARITY = re.compile(
    r"^(argument --x0|argument --xhat0|argument --dx0|argument --dxhat0): expected 4 arguments$"
)


class UsageError(BBToolError):
    """The command line is malformed (reported by argparse or by bbtool itself)."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that raises UsageError instead of printing usage and exiting.

    Option prefixes are not accepted (``allow_abbrev=False``): scripts must keep working
    when new options are added.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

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
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


#: Upper limit of ``--samples`` (a table of 10^6 rows already takes about 1.5 GB to build).
MAX_SAMPLES = 1_000_000


def sample_count(text: str) -> int:
    """argparse type: an integer >= 2 (and at most :data:`MAX_SAMPLES`)."""
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 2, got {text!r}") from None
    if value < 2:
        raise argparse.ArgumentTypeError(f"must be an integer >= 2, got {text!r}")
    if value > MAX_SAMPLES:
        raise argparse.ArgumentTypeError(
            f"must be an integer from 2 to {MAX_SAMPLES}, got {text!r}"
        )
    return value


def gain_ratio(text: str) -> float:
    """argparse type of ``--max-gain``: a number > 1, or ``inf`` (no bound)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number > 1 (or inf), got {text!r}"
        ) from None
    if math.isnan(value) or value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a number > 1 (or inf), got {text!r}")
    return value


# -- common options --------------------------------------------------------------------------
#: (flag, dest = config key, metavar, help) of the options every subcommand takes; the
#: dests are exactly bbtool.config.OPTION_KEYS.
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
        "half-length L of the beam [m]: a ball reaching |r| = L has left the beam, a "
        "divergence",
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
        "plant and maneuver", "defaults are the paper's values (section 3.1) and t_end = 8 s"
    )
    for flag, dest, metavar, text in _COMMON_OPTIONS:
        group.add_argument(
            flag,
            dest=dest,
            type=finite_float,
            default=None,
            metavar=metavar,
            help=f"{text} (default {defaults[dest]:g})",
        )
    group.add_argument(
        "--config",
        metavar="FILE.toml",
        default=None,
        help="read these values from the tables [plant] and [maneuver] of a TOML file "
        "(keys named like the options, '_' for '-'); options given here win",
    )
    return parent


def add_samples_option(parser: argparse.ArgumentParser, default: int = DEFAULT_SAMPLES) -> None:
    """``--samples N``: number of output samples on [0, t_end]."""
    parser.add_argument(
        "--samples",
        type=sample_count,
        default=default,
        metavar="N",
        help=f"number of samples on [0, t_end] (integer >= 2; default {default})",
    )


def add_out_option(
    parser: argparse.ArgumentParser, metavar: str = "F.csv", help: str = "write the table as CSV"
) -> None:
    """``--out PATH`` (dest ``out``)."""
    parser.add_argument("--out", metavar=metavar, default=None, help=help)


def add_json_option(parser: argparse.ArgumentParser, help: str = "print a JSON summary") -> None:
    """``--json`` flag (dest ``json``): print a JSON object on stdout."""
    parser.add_argument("--json", action="store_true", help=f"{help} on stdout")


def add_plot_option(parser: argparse.ArgumentParser, help: str = "save a figure") -> None:
    """``--plot F.png`` (dest ``plot``)."""
    parser.add_argument(
        "--plot", metavar="F.png", default=None, help=f"{help} (format from the extension)"
    )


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
    """The :class:`bbtool.io.OutputSet` of a handler; every output path is checked now.

    Besides :func:`check_outputs`, an output naming the ``--config`` file is refused.
    """
    check_outputs(*paths)
    outputs = OutputSet(inputs={"--config": getattr(args, "config", None)})
    outputs.check(*paths)
    return outputs


def stage_json(outputs: OutputSet, obj: Any) -> None:
    """Stage ``obj`` as strict JSON for standard output (printed when ``outputs`` commits)."""
    outputs.stdout(to_json(obj))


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
    then), and ``--json`` prints ``summary``; with
    neither ``--json`` nor ``--out``, ``text()`` is printed instead.  Nothing is written
    unless every output could be staged (:class:`bbtool.io.OutputSet`).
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
            stage_json(outputs, summary)
        elif args.out is None:
            outputs.stdout(text())


def write_experiment(
    args: argparse.Namespace,
    outputs: OutputSet,
    experiment: Any,
    text: Callable[[], str],
    extra: Callable[[OutputSet], None] | None = None,
) -> None:
    """:func:`write_outputs` of a :mod:`bbtool.experiments` result: ``--plot`` its
    figure, ``--out`` its table, ``--json`` its summary (else ``text()``)."""
    write_outputs(
        args, outputs, figure=experiment.figure, table=experiment.table,
        summary=experiment.summary, text=text, extra=extra,
    )


def print_json(obj: Any) -> None:
    """Print ``obj`` as strict JSON on stdout (numpy values converted)."""
    write_stdout(to_json(obj))


def use_agg_backend() -> None:
    """Select matplotlib's non-interactive Agg backend unless pyplot is already in use."""
    if "matplotlib.pyplot" not in sys.modules:
        import matplotlib

        matplotlib.use("Agg")


def save_figure_and_close(path: str | os.PathLike, fig: Any) -> None:
    """Save ``fig`` atomically (:func:`bbtool.io.save_figure`) and release it."""
    try:
        save_figure(path, fig)
    finally:
        pyplot = sys.modules.get("matplotlib.pyplot")
        if pyplot is not None:
            pyplot.close(fig)


def _import_from(module: str, name: str, needed_for: str) -> Any:
    """``from bbtool.<module> import <name>``, as a clear error if the module is absent."""
    import importlib

    full = f"bbtool.{module}"
    try:
        loaded = importlib.import_module(full)
    except ModuleNotFoundError as exc:
        if exc.name != full:
            raise
        raise BBToolError(f"{needed_for} needs {full}, which is not available") from None
    try:
        return getattr(loaded, name)
    except AttributeError:
        raise BBToolError(f"{needed_for} needs {full}.{name}, which is not available") from None


def study_figure(name: str, result: Any) -> Any:
    """The figure ``bbtool.plots.studies.<name>(result)`` (imported only when drawn)."""
    return _import_from("plots.studies", name, "--plot")(result)


# -- poles and designs (shared by gains, simulate, sweep) ------------------------------------
def add_controller_option(parser: argparse.ArgumentParser, *, required: bool = False) -> None:
    """``--controller state|output``: the loop of section 4.1 or 4.2 (default state)."""
    parser.add_argument(
        "--controller",
        choices=("state", "output"),
        required=required,
        default=None if required else "state",
        help="state feedback (section 4.1, Figure 4) or output feedback with the observer "
        "(section 4.2, Figures 5-6)" + ("" if required else "; default state"),
    )


def add_design_options(parser: argparse.ArgumentParser, observer: bool = True) -> None:
    """``--poles P P P P``, ``--observer-poles P P P P``, ``--design paper|ltv|lqr`` and
    the weights of ``--design lqr`` (:func:`add_weight_options`)."""
    from ..poles import DEFAULT_OBSERVER_POLES, PAPER_POLES

    parser.add_argument(
        "--poles",
        nargs="+",
        metavar="P",
        default=None,
        help="4 closed-loop poles, real (-2) or complex in conjugate pairs (-2+1j -2-1j) "
        f"(default {' '.join(f'{p:g}' for p in PAPER_POLES)}, the paper's)",
    )
    if observer:
        parser.add_argument(
            "--observer-poles",
            nargs="+",
            metavar="P",
            default=None,
            help="4 observer poles (default "
            f"{' '.join(f'{p:g}' for p in DEFAULT_OBSERVER_POLES)})",
        )
    parser.add_argument(
        "--design",
        choices=DESIGN_CHOICES,
        default="paper",
        help="gain design: the paper's frozen-time closed forms, exact LTV pole "
        "placement, or the time-varying LQR and Kalman-Bucy filter (weights --lqr-q, "
        "--lqr-r, --kalman-w, --kalman-v instead of poles) (default paper)",
    )
    add_max_gain_option(parser)
    add_weight_options(parser, observer)


def add_max_gain_option(parser: argparse.ArgumentParser) -> None:
    """``--max-gain RATIO``: the bound of :mod:`bbtool.gain_bound` on every design."""
    from ..gain_bound import DEFAULT_MAX_GAIN

    parser.add_argument(
        "--max-gain",
        type=gain_ratio,
        default=DEFAULT_MAX_GAIN,
        metavar="RATIO",
        help="refuse a design whose gain peaks along the nominal above RATIO times its "
        "value at rest (a unit-free ratio; any design; inf: no bound).  Default "
        f"{DEFAULT_MAX_GAIN:g}: the paper's design of the paper's maneuver peaks at 1.4, "
        "the LTV design of r 0.3 -> 0.7 m in 2 s at 1130",
    )


#: The gain designs of --design (bbtool.feedback.DESIGNS, spelled out for a light start-up).
DESIGN_CHOICES = ("paper", "ltv", "lqr")

#: Default weights of --design lqr (bbtool.lqr's defaults, spelled out: a test checks them).
LQR_DEFAULTS = {"lqr_q": (100.0, 10.0, 10.0, 1.0), "lqr_r": 10.0}
#: The suggested weight of the integral state (bbtool.lqr.DEFAULT_LQR_QI, spelled out).
LQR_QI_DEFAULT = 1000.0
KALMAN_DEFAULTS = {"kalman_w": (1.0, 1.0, 10.0, 10.0), "kalman_v": 3e-3}


def add_weight_options(parser: argparse.ArgumentParser, observer: bool = True) -> None:
    """``--lqr-q Q1..Q4 --lqr-r R`` (and ``--kalman-w W1..W4 --kalman-v V``) of --design lqr."""

    def shown(values) -> str:
        return " ".join(f"{v:g}" for v in np.atleast_1d(values))

    group = parser.add_argument_group(
        "weights of --design lqr", "diagonal weights in the units of (r, r_dot, theta, "
        "theta_dot) = (m, m/s, rad, rad/s); entries >= 0, R and V > 0"
    )
    group.add_argument(
        "--lqr-q", nargs=4, type=finite_float, metavar=("Q1", "Q2", "Q3", "Q4"), default=None,
        help=f"diagonal of the LQR state weight Q (default {shown(LQR_DEFAULTS['lqr_q'])})",
    )
    group.add_argument(
        "--lqr-r", type=finite_float, metavar="R", default=None,
        help=f"LQR weight of tau - tau* [1/(N m)^2] (default {shown(LQR_DEFAULTS['lqr_r'])})",
    )
    if observer:
        group.add_argument(
            "--kalman-w", nargs=4, type=finite_float, metavar=("W1", "W2", "W3", "W4"),
            default=None,
            help="diagonal of the Kalman-Bucy process-noise intensity W (default "
            f"{shown(KALMAN_DEFAULTS['kalman_w'])})",
        )
        group.add_argument(
            "--kalman-v", type=finite_float, metavar="V", default=None,
            help="Kalman-Bucy measurement-noise intensity of r [m^2 s] (default "
            f"{shown(KALMAN_DEFAULTS['kalman_v'])})",
        )


def add_lqr_integral_option(parser: argparse.ArgumentParser) -> None:
    """``--lqr-qi Q_I``: integral action for --design lqr, with the weight of the integral
    state (bbtool.integral, bbtool.lqr.integral_lqr_design)."""
    parser.add_argument(
        "--lqr-qi", type=finite_float, metavar="Q_I", default=None,
        help="--design lqr with integral action: the LQR of the 5-state system augmented "
        "with z' = r - r*, Q_I > 0 the weight of z [1/(m^2 s^2)] in the cost (the LQR "
        f"places no poles, so it takes no --integral P; {LQR_QI_DEFAULT:g} is the "
        "documented default of the API, bbtool.lqr.DEFAULT_LQR_QI); default none",
    )


def design_weights(args: argparse.Namespace):
    """(LQRWeights, KalmanWeights) of ``--design lqr``, or (None, None) for the others.

    The weights apply to --design lqr only, and poles do not apply to it: either mix is
    a UsageError rather than an option silently ignored.  The Kalman weights need an
    observer (--controller output where there is a --controller).
    """
    given = {
        flag: getattr(args, dest, None)
        for flag, dest in (
            ("--lqr-q", "lqr_q"), ("--lqr-r", "lqr_r"), ("--kalman-w", "kalman_w"),
            ("--kalman-v", "kalman_v"),
        )
    }
    design = getattr(args, "design", "paper")
    qi = getattr(args, "lqr_qi", None)
    if design != "lqr":
        if qi is not None:
            raise UsageError(
                f"--lqr-qi weights the integral state of --design lqr; with --design {design} "
                "integral action takes its pole instead: --integral P"
            )
        for flag, value in given.items():
            if value is not None:
                raise UsageError(f"{flag} applies to --design lqr only (got --design {design})")
        return None, None
    for flag, dest in (("--poles", "poles"), ("--observer-poles", "observer_poles")):
        if getattr(args, dest, None) is not None:
            raise UsageError(
                f"{flag} does not apply to --design lqr (it places no poles: set its "
                "weights --lqr-q, --lqr-r, --kalman-w, --kalman-v instead)"
            )
    if getattr(args, "controller", "output") == "state":
        for flag in ("--kalman-w", "--kalman-v"):
            if given[flag] is not None:
                raise UsageError(f"{flag} applies to --controller output only")
    from ..lqr import KalmanWeights, LQRWeights

    def value(flag, defaults, key):
        return given[flag] if given[flag] is not None else defaults[key]

    lqr = LQRWeights(
        value("--lqr-q", LQR_DEFAULTS, "lqr_q"), value("--lqr-r", LQR_DEFAULTS, "lqr_r"), qi
    )
    kalman = KalmanWeights(
        value("--kalman-w", KALMAN_DEFAULTS, "kalman_w"),
        value("--kalman-v", KALMAN_DEFAULTS, "kalman_v"),
    )
    return lqr, kalman


def resolve_poles(values: Sequence[str] | None, default: Sequence[complex], what: str):
    """Poles from the command line (validated later by the designs), or the default."""
    from ..poles import characteristic_coefficients, parse_pole

    if values is None:
        return tuple(default)
    try:
        poles = tuple(parse_pole(v) for v in values)
    except BBToolError as exc:  # say which option: --poles or --observer-poles
        raise type(exc)(f"{what}: {exc}") from None
    characteristic_coefficients(poles, 4, what)  # PoleError with a clear message
    return tuple(p.real if p.imag == 0 else p for p in poles)


# -- simulate --------------------------------------------------------------------------------
#: Exit status of a run that was carried out but did not converge within the tolerance.
EXIT_NOT_CONVERGED = 1

#: Exit status of a run that diverged (as for bad input: "bbtool: error: ..." on stderr).
EXIT_DIVERGED = 2

_EXIT_STATUS_TEXT = (
    "Criteria: " + CRITERION_TEXT + ".  "
    "exit status: 0 if the run converged; 1 if it ran but did not converge; 2 if it "
    "diverged (the outputs are still written, up to the time it diverged), or for bad "
    "input (nothing is written); one line on stderr says which; 3 for an internal error; "
    "130 on Ctrl-C and 143 on SIGTERM (nothing is written)."
)

#: The exit statuses of a subcommand without closed loops (the ``epilog`` of its parser).
EXIT_STATUS_TEXT = (
    "exit status: 0 on success; 2 for bad input or an output that cannot be written (one "
    "line on stderr, nothing is written); 3 for an internal error; 130 on Ctrl-C and 143 "
    "on SIGTERM (nothing is written)."
)


def add_state_option(parser, flag: str, help: str, metavar=("R", "RD", "TH", "THD")) -> None:
    """A 4-number state option (``--x0 R RD TH THD``): finite floats in SI units."""
    parser.add_argument(
        flag,
        nargs=4,
        type=finite_float,
        metavar=metavar,
        default=None,
        help=f"{help}: r [m], r_dot [m/s], theta [rad], theta_dot [rad/s]",
    )


def add_initial_state_options(
    parser: argparse.ArgumentParser, which: str, absolute_help: str, deviation_help: str
) -> None:
    """``--x0`` / ``--dx0`` (``which`` = "x0") or ``--xhat0`` / ``--dxhat0`` ("xhat0"): an
    absolute state or a deviation from the nominal x*(0), mutually exclusive."""
    group = parser.add_mutually_exclusive_group()
    add_state_option(group, f"--{which}", absolute_help)
    add_state_option(
        group, f"--d{which}", deviation_help, metavar=("DR", "DRD", "DTH", "DTHD")
    )


#: The default initial states of bbtool.scenarios (DEFAULT_X0, DEFAULT_OUTPUT_X0), as the
#: help text shows them; spelled out here so that building the parser imports nothing heavy
#: (a test checks that they agree).
def scenario_from_args(args: argparse.Namespace, setup: Setup, controller: str):
    """The :class:`bbtool.scenarios.Scenario` of the options (poles, design, x0, ...)."""
    from ..poles import DEFAULT_OBSERVER_POLES, PAPER_POLES
    from ..scenarios import Scenario

    poles = resolve_poles(args.poles, PAPER_POLES, "controller poles")
    observer_poles = resolve_poles(
        getattr(args, "observer_poles", None), DEFAULT_OBSERVER_POLES, "observer poles"
    )
    def given(name):
        value = getattr(args, name, None)
        return None if value is None else tuple(value)

    lqr_weights, kalman_weights = design_weights(args)
    return Scenario(
        controller=controller,
        plant=setup.plant,
        maneuver=setup.maneuver,
        reference=resolve_reference(args, setup),
        t_end=setup.t_end,
        samples=getattr(args, "samples", None) or DEFAULT_SAMPLES,
        poles=poles,
        observer_poles=observer_poles,
        design=args.design,
        max_gain=getattr(args, "max_gain", None),
        x0=given("x0"),
        xhat0=given("xhat0"),
        dx0=given("dx0"),
        dxhat0=given("dxhat0"),
        lqr_weights=lqr_weights,
        kalman_weights=kalman_weights if controller == "output" else None,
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
#: The ``--reference`` choices (bbtool.references.REFERENCE_NAMES, spelled out so that
#: building the parser imports nothing heavy; a test checks that they agree).
REFERENCE_CHOICES = ("rest", "waypoints", "harmonic", "samples", "min-time")

#: ``--objective`` choices of ``--reference min-time`` (bbtool.min_time.OBJECTIVES).
OBJECTIVE_CHOICES = ("min-time", "min-peak-angle", "min-effort")

#: Defaults of ``--amplitude`` [m] and ``--period`` [s] of the harmonic reference.
DEFAULT_AMPLITUDE, DEFAULT_PERIOD = 0.1, math.pi


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = finite_float(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def smoothness_value(text: str) -> int:
    """argparse type: an integer >= 1 (the member of the psi family of eq. (5))."""
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if not 1 <= value <= 50:
        raise argparse.ArgumentTypeError(f"must be an integer from 1 to 50, got {text!r}")
    return value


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
    ``--r-dot-max``, ``--objective``.
    """
    group = parser.add_argument_group(
        "reference",
        "the ball reference r*(t) that is planned (default: the paper's rest-to-rest "
        "move of eq. (5) from --r-init to --r-final during [--t-i, --t-f])",
    )
    group.add_argument(
        "--reference",
        type=reference_name,
        choices=REFERENCE_CHOICES,
        default=None,
        help="rest: eq. (5); waypoints: eq. (5) moves through --waypoints; harmonic: "
        "r_init + A sin(2 pi (t - t_i)/P), blended in during [t_i, t_f]; samples: a "
        "smoothing spline through --reference-file; min-time: the shortest rest-to-rest "
        "move within --theta-max, --theta-dot-max, --tau-max, --r-dot-max (t_f = t_i + "
        "duration), or with --objective the best move of duration --t-f - --t-i "
        "(default rest; also the [reference] table of --config)",
    )
    group.add_argument(
        "--smoothness",
        type=smoothness_value,
        default=None,
        metavar="N",
        help="psi of degree 2N+1 with derivatives 1..N vanishing at both ends, instead of "
        "eq. (5) (rest, waypoints, harmonic)",
    )
    group.add_argument(
        "--waypoints",
        nargs="+",
        type=finite_float,
        default=None,
        metavar="T R",
        help="waypoints T1 R1 T2 R2 ... [s m], times increasing: rest at R1 until T1, "
        "then eq. (5) moves to R2 at T2, ...; '--waypoints 2 0.8 5.5 0.3' is the paper's",
    )
    group.add_argument(
        "--amplitude",
        type=finite_float,
        default=None,
        metavar="M",
        help=f"harmonic amplitude A [m] (default {DEFAULT_AMPLITUDE:g})",
    )
    group.add_argument(
        "--period",
        type=positive_float,
        default=None,
        metavar="S",
        help=f"harmonic period P [s] (default pi = {DEFAULT_PERIOD:.4g})",
    )
    group.add_argument(
        "--reference-file",
        default=None,
        metavar="F.csv",
        help="samples of r*(t): a CSV file with a header row and columns t [s], r [m] "
        "covering [0, t_end]",
    )
    group.add_argument(
        "--theta-max",
        type=positive_float,
        default=None,
        metavar="RAD",
        help="min-time: limit on |theta*| [rad] (below pi/2)",
    )
    group.add_argument(
        "--theta-dot-max",
        type=positive_float,
        default=None,
        metavar="RAD_S",
        help="min-time: limit on |theta*'| [rad/s]",
    )
    group.add_argument(
        "--r-dot-max",
        type=positive_float,
        default=None,
        metavar="M_S",
        help="min-time: limit on the ball's speed |r*'| [m/s]",
    )
    group.add_argument(
        "--objective",
        choices=OBJECTIVE_CHOICES,
        default=None,
        help="min-time: min-time (default; the duration is planned, --t-f refused), "
        "min-peak-angle (least max |theta*|) or min-effort (least integral of (tau* - m g "
        "r*)^2) over the duration --t-f - --t-i, within the limits",
    )
    add_tau_max_option(parser, group)


def add_tau_max_option(parser: argparse.ArgumentParser, group=None) -> None:
    """``--tau-max N_M``: the one actuator limit on |tau| [N m] (dest ``tau_max``).

    A simulated actuator saturates there (``simulate``, ``montecarlo``) and the min-time
    reference keeps the planned torque within it, |tau*(t)| <= tau_max.  Added once per
    parser, by whichever option group asks first.
    """
    if "--tau-max" in parser._option_string_actions:
        return
    (group or parser).add_argument(
        "--tau-max",
        dest="tau_max",
        type=positive_float,
        default=None,
        metavar="N_M",
        help="actuator limit on |tau| [N m]: a simulated actuator saturates there, and "
        "--reference min-time keeps the planned torque within it, |tau*(t)| <= tau_max",
    )


#: Options of each reference (besides the plant and maneuver options).
_REFERENCE_OPTIONS = {
    "rest": ("smoothness",),
    "waypoints": ("smoothness", "waypoints"),
    "harmonic": ("smoothness", "amplitude", "period"),
    "samples": ("reference_file",),
    "min-time": ("theta_max", "theta_dot_max", "tau_max", "r_dot_max", "objective"),
}


def resolve_reference(args: argparse.Namespace, setup: Setup):
    """The ball reference of the options (:mod:`bbtool.references`), built and validated.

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
    from ..config import reference_values
    from ..references import Harmonic, SampledReference, Waypoints

    in_file = reference_values(getattr(args, "config", None))  # options win over the file
    name = getattr(args, "reference", None) or in_file.get("reference") or "rest"
    given = {}
    for key in ("smoothness", "waypoints", "amplitude", "period", "reference_file",
                "theta_max", "theta_dot_max", "r_dot_max", "objective"):
        value = getattr(args, key, None)
        if value is not None and key not in _REFERENCE_OPTIONS[name]:
            users = [n for n, keys in _REFERENCE_OPTIONS.items() if key in keys]
            raise UsageError(
                f"--{key.replace('_', '-')} applies to --reference {' or '.join(users)}, "
                f"not to --reference {name}"
            )
        # the file's entries for other references are left unused
        from_file = in_file.get(key) if key in _REFERENCE_OPTIONS[name] else None
        given[key] = from_file if value is None else value
    mv = setup.maneuver
    if given["smoothness"] is not None:
        mv = mv.replace(smoothness=given["smoothness"])
    if name == "rest":
        from ..planning import RestToRest

        return RestToRest(mv)
    if name == "waypoints":
        values = given["waypoints"]
        if values is None or len(values) < 4 or len(values) % 2:
            count = "none" if values is None else len(values)
            raise UsageError(
                "--reference waypoints needs --waypoints T1 R1 T2 R2 ... (pairs of a time "
                f"[s] and a position [m], at least two pairs), got {count} numbers"
            )
        return Waypoints(list(zip(values[::2], values[1::2], strict=True)), mv.smoothness)
    if name == "harmonic":
        amplitude = DEFAULT_AMPLITUDE if given["amplitude"] is None else given["amplitude"]
        period = DEFAULT_PERIOD if given["period"] is None else given["period"]
        return Harmonic(mv.r_init, amplitude, period, mv.t_i, mv.t_f, mv.smoothness)
    if name == "samples":
        if given["reference_file"] is None:
            raise UsageError("--reference samples needs --reference-file F.csv (columns t, r)")
        reference = SampledReference.from_csv(given["reference_file"])
        if reference.t_i > 0.0 or reference.t_f < setup.t_end:
            raise UsageError(
                f"{reference.source} covers [{reference.t_i:g}, {reference.t_f:g}] s, but "
                f"the horizon is [0, {setup.t_end:g}] s; give samples over the whole "
                "horizon or a shorter --t-end"
            )
        return reference
    # min-time
    from ..min_time import Limits, plan_move

    objective = given["objective"] or "min-time"
    t_f_given = getattr(args, "t_f", None) is not None
    if objective == "min-time" and t_f_given:
        raise UsageError(
            "--t-f does not apply to --reference min-time with the min-time objective (it "
            "plans the duration); drop --t-f, or give --objective min-peak-angle or "
            "min-effort for a move of duration --t-f - --t-i"
        )
    limits = Limits(given["theta_max"], given["theta_dot_max"], getattr(args, "tau_max", None),
                    given["r_dot_max"])
    duration = None if objective == "min-time" else mv.duration
    return plan_move(setup.plant, mv.r_init, mv.r_final, mv.t_i, limits, objective, duration)


# -- chunked runs on a cluster (sweep, montecarlo) ------------------------------------------
def integer_at_least(lower: int):
    """An argparse type: an integer >= ``lower`` (decimal digits only)."""

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            value = None
        if value is None or value < lower:
            raise argparse.ArgumentTypeError(f"must be an integer >= {lower}, got {text!r}")
        return value

    parse.__name__ = f"integer >= {lower}"
    return parse


#: argparse type: an integer >= 1 (workers, chunk sizes).
positive_int = integer_at_least(1)


def run_on_backend(args: argparse.Namespace, label: str, run: Callable, *positional):
    """``run(*positional, workers=..., scheduler=..., checkpoint=..., resume=...,
    on_chunk=progress)`` with the options of :func:`add_backend_options`, a progress line
    on a terminal and SIGTERM treated like Ctrl-C (sweep, montecarlo)."""
    from ..distributed import ChunkProgress, terminate_as_interrupt

    if args.resume and args.checkpoint is None:
        raise UsageError("--resume needs --checkpoint DIR (the checkpoint to continue)")
    progress = ChunkProgress(f"{PROG} {label}")
    try:
        with terminate_as_interrupt():
            return run(
                *positional,
                workers=args.workers,
                scheduler=args.scheduler,
                checkpoint=args.checkpoint,
                resume=args.resume,
                on_chunk=progress,
            )
    finally:
        progress.close()


def add_backend_options(parser: argparse.ArgumentParser, chunk_size: int | None = None) -> None:
    """--workers, --scheduler, --chunk-size, --checkpoint, --resume (bbtool.distributed);
    ``chunk_size`` is the default of --chunk-size (None: DEFAULT_CHUNK_SIZE)."""
    from ..distributed import DEFAULT_CHUNK_SIZE

    chunk_size = DEFAULT_CHUNK_SIZE if chunk_size is None else chunk_size
    group = parser.add_argument_group(
        "running the runs in chunks (bbtool.distributed; same results whichever way)"
    )
    where = group.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=positive_int,
        metavar="N",
        help="run the chunks on a dask LocalCluster of N worker processes on this machine "
        "(needs bbtool[distributed]); default: serially in this process",
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the chunks on the running dask scheduler at ADDRESS (tcp://HOST:PORT; "
        "needs bbtool[distributed])",
    )
    group.add_argument(
        "--chunk-size",
        type=positive_int,
        metavar="N",
        default=chunk_size,
        help=f"runs per chunk, one batch integration and one task (default "
        f"{chunk_size})",
    )
    group.add_argument(
        "--checkpoint",
        metavar="DIR",
        help="write every finished chunk to DIR (new or empty; with a manifest of the "
        "configuration)",
    )
    group.add_argument(
        "--resume",
        action="store_true",
        help="continue the checkpoint in --checkpoint DIR: skip its finished chunks (refused "
        "for a checkpoint of another configuration)",
    )
