"""``bbtool sweep``: region of attraction over a grid of initial deviations."""

from __future__ import annotations

import argparse
import functools
from collections.abc import Sequence
from typing import Any

import numpy as np

from .common import (
    CRITERIA_EPILOG,
    EXIT_STATUS_TEXT,
    UsageError,
    add_backend_options,
    add_controller_option,
    add_design_options,
    add_outputs,
    finite_float,
    resolve_setup,
    run_on_backend,
    scenario_from_args,
    start_outputs,
    study_figure,
    write_outputs,
)


# -- sweep -----------------------------------------------------------------------------------
def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    from ..studies.distributed import DEFAULT_CHUNK_SIZE
    from ..studies.sweep import DEFAULT_GRIDS

    def grid_help(axis: int, unit: str, what: str) -> str:
        state, output = DEFAULT_GRIDS["state"][axis], DEFAULT_GRIDS["output"][axis]
        return (
            f"grid of {what} - {what.replace('(0)', '*(0)')} [{unit}] (default "
            f"{' '.join(f'{v:g}' for v in state)}; output {' '.join(f'{v:g}' for v in output)})."
            "  N values from MIN to MAX of the deviation from the nominal x*(0); the second "
            "default is that of output feedback"
        )

    parser = subparsers.add_parser(
        "sweep",
        parents=parents,
        help="region of attraction over a grid of initial deviations",
        description="Region of attraction: the closed loop from a grid of initial states.  "
        "The closed loop of section 4.1 (state) or 4.2 (output feedback) is simulated "
        "from every point of a grid of initial deviations x(0) = x*(0) + (dr, 0, dtheta, 0), "
        "all runs at once (bbtool.sim.batch), and each is classified as 'bbtool simulate' "
        "does (the criteria below; otherwise not converged).  A grid point off the beam "
        "diverges at t = 0.  For "
        "output feedback the observer starts on the nominal x*(0) unless --estimation-error "
        "is given.  CSV (one row per run): t (t_end, or the divergence time), r0_deviation, "
        "theta0_deviation, r0, theta0 (+ r_hat0, theta_hat0), converged, diverged, r_error, "
        "theta_error (at t), window_error_ratio (largest error over the settling window / "
        "its tolerance, inf if diverged).",
        epilog=CRITERIA_EPILOG + "  " + EXIT_STATUS_TEXT,
    )
    add_controller_option(parser)
    for axis, (flag, unit, what) in enumerate((("--r0", "m", "r(0)"),
                                               ("--theta0", "rad", "theta(0)"))):
        parser.add_argument(flag, nargs=3, metavar=("MIN", "MAX", "N"),
                            help=grid_help(axis, unit, what))
    parser.add_argument(
        "--estimation-error", nargs=2, type=finite_float, metavar=("E_R", "E_THETA"),
        help="observers start at x(0) + (E_R, 0, E_THETA, 0) [m, rad].  Output feedback "
        "only: every observer starts there instead of on the nominal x*(0)",
    )
    add_design_options(parser)
    add_outputs(
        parser,
        "grid, runs, fraction_converged, largest_converged_deviation (and the counts, "
        "the criterion, converged_reach_on_axis)",
        "save the heat maps of outcomes and final errors",
        out="write one row per run as CSV",
        samples=None,
    )
    add_backend_options(parser, DEFAULT_CHUNK_SIZE)
    parser.set_defaults(handler=run)


def _sweep_grid(values: Sequence[str] | None, default, flag: str) -> np.ndarray:
    from ..studies.sweep import grid_axis

    if values is None:
        return grid_axis(*default, flag)
    lo_text, hi_text, n_text = values
    try:
        lo, hi = finite_float(lo_text), finite_float(hi_text)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"argument {flag}: MIN and MAX {exc}") from None
    from ..studies.sweep import MAX_RUNS

    try:
        n = int(n_text, 10)
    except ValueError:
        raise UsageError(
            f"argument {flag}: N must be an integer from 1 to {MAX_RUNS}, got {n_text!r}"
        ) from None
    return grid_axis(lo, hi, n, flag)


def run(args: argparse.Namespace) -> int:
    from ..studies.sweep import DEFAULT_GRIDS, check_sweep_size, run_sweep

    setup = resolve_setup(args)
    outputs = start_outputs(args, args.out, args.plot)
    if args.estimation_error is not None and args.controller != "output":
        raise UsageError("--estimation-error needs --controller output")
    scenario = scenario_from_args(args, setup, args.controller)
    r_default, theta_default = DEFAULT_GRIDS[args.controller]
    r0 = _sweep_grid(args.r0, r_default, "--r0")
    theta0 = _sweep_grid(args.theta0, theta_default, "--theta0")
    check_sweep_size(r0.size, theta0.size)
    result = run_on_backend(args, "sweep", functools.partial(
        run_sweep, estimation_error=args.estimation_error), scenario, r0, theta0)
    summary = result.summary()

    def text() -> str:
        reach = summary["largest_converged_deviation"]
        shown = {k: "none" if v is None else f"{v:g}" for k, v in reach.items()}
        return (
            f"sweep ({args.controller} feedback): {summary['runs']} runs, "
            f"{r0.size} x {theta0.size} grid, classified at t = {setup.t_end:g} s\n"
            f"  converged      {summary['converged']:6d}  "
            f"({100 * summary['fraction_converged']:.1f}%)\n"
            f"  not converged  {summary['not_converged']:6d}\n"
            f"  diverged       {summary['diverged']:6d}\n"
            f"  largest converged |deviation|: r0 {shown['r0']} m, "
            f"theta0 {shown['theta0']} rad\n"
        )

    write_outputs(args, outputs, figure=lambda: study_figure("figure_sweep", result),
                  table=result.table, summary=summary, text=text)
    return 0
