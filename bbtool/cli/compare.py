"""``bbtool compare``: the designs paper, ltv and lqr on the same scenario, as a table."""

from __future__ import annotations

import argparse
import functools
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from ..studies.compare import MISMATCH_RUNS, MISMATCH_SEED, MISMATCH_SPREADS, MISMATCH_STEP
from .common import (
    CRITERIA_EPILOG,
    EXIT_STATUS_TEXT,
    UsageError,
    add_backend_options,
    add_controller_option,
    add_initial_states,
    add_outputs,
    add_pole_options,
    add_shared_option,
    add_weight_options,
    resolve_poles,
    resolve_setup,
    run_on_backend,
    start_outputs,
    study_figure,
    write_outputs,
)
from .rig_options import add_loop_options, loop_scenario, refuse_observer_options


def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "compare",
        parents=parents,
        help="the designs paper, ltv and lqr on the same scenario, side by side",
        description="The designs paper, ltv and lqr on one scenario, as a table.  "
        "The closed loop of section 4.1 (state) or 4.2 (output feedback) is run "
        "with each design -- the paper's frozen-time pole placement and exact LTV placement "
        "(controller poles -2, observer poles -5) and the time-varying LQR / Kalman-Bucy "
        "filter (--lqr-q, --lqr-r, --kalman-w, --kalman-v) -- from the same initial state, "
        "and tabulated: converged, final tracking errors, integrals of the squared errors "
        "and of (tau - tau*)^2, peak |tau - tau*|, peak gains, the fraction of the "
        "default 'bbtool sweep' grid that converges (batch-integrated), and the fraction "
        f"converged under parameter mismatch: a fixed Monte Carlo study of {MISMATCH_RUNS} "
        f"actual plants (seed {MISMATCH_SEED}; 'bbtool montecarlo --vary "
        f"{' '.join(MISMATCH_SPREADS)}': m, J, JB uniform within +-10 % and R within "
        "+-5 % of the design plant; no noise; RK4 with "
        f"{1e3 * MISMATCH_STEP:g} ms steps), each run from the same x0 with the gains "
        "designed for the nominal plant.  CSV: one row per "
        "design, columns design, converged, diverged, r_error_final, theta_error_final, "
        "ise_r, ise_theta, peak_torque_correction, ise_torque, peak_gain_k, peak_gain_h, "
        "fraction_converged, fraction_converged_mismatch, and the mismatch runs that did "
        "not converge by cause: mismatch_still_settling, mismatch_steady_offset, "
        "mismatch_diverged.  The options of 'bbtool simulate' apply to every design (the "
        "poles to paper and ltv); on a rig, with --integral or --sample-time the mismatch "
        "study keeps them and the sweep is skipped.",
        epilog=CRITERIA_EPILOG + "  " + EXIT_STATUS_TEXT,
    )
    add_controller_option(parser)
    parser.add_argument("--designs", nargs="+", choices=("paper", "ltv", "lqr"), metavar="DESIGN",
                        help="among paper, ltv, lqr (default all three).  The designs to compare")
    add_initial_states(parser, observer=False)
    add_pole_options(parser)
    parser.add_argument(
        "--no-sweep", action="store_true",
        help="skip the region-of-attraction sweeps.  fraction_converged is left empty",
    )
    parser.add_argument(
        "--no-mismatch", action="store_true",
        help="skip the parameter-mismatch Monte Carlo study.  fraction_converged_mismatch "
        "is left empty",
    )
    add_weight_options(parser)
    add_loop_options(parser)
    add_shared_option(parser, "--exact")
    add_outputs(
        parser,
        "the rows of the table as a JSON list",
        "save the responses and the regions of attraction",
        out="write the table as CSV.  One row per design",
    )
    add_backend_options(parser, None)
    parser.set_defaults(handler=run, design="lqr")


def run(args: argparse.Namespace) -> int:
    from ..studies.compare import DESIGN_NAMES, compare_designs

    designs = tuple(args.designs or DESIGN_NAMES)
    if len(set(designs)) != len(designs):
        raise UsageError(f"--designs: each design once, got {' '.join(designs)}")
    if "lqr" not in designs:
        for flag in ("--lqr-q", "--lqr-r", "--kalman-w", "--kalman-v"):
            if getattr(args, flag[2:].replace("-", "_"), None) is not None:
                raise UsageError(
                    f"{flag} weights the lqr design, which --designs {' '.join(designs)} "
                    "does not run; add lqr to --designs or drop the weights"
                )
    refuse_observer_options(args)
    poles, observer_poles = resolve_poles(args)
    args.poles = args.observer_poles = None  # (the weights of the lqr design are read next)
    setup = resolve_setup(args)
    outputs = start_outputs(args, args.out, args.plot)
    base = replace(loop_scenario(args, setup), poles=poles, observer_poles=observer_poles)
    comparison = run_on_backend(
        args, "compare",
        functools.partial(
            compare_designs, designs=designs,
            lqr_weights=base.lqr_weights if "lqr" in designs else None,
            kalman_weights=base.kalman_weights if "lqr" in designs else None,
            sweep=not args.no_sweep, mismatch=not args.no_mismatch, sample_time=args.sample_time,
        ),
        replace(base, design="paper", lqr_weights=None, kalman_weights=None),
    )
    write_outputs(
        args, outputs, figure=lambda: study_figure("figure_compare", comparison),
        table=comparison.csv_text, summary=comparison.rows, text=lambda: _text(comparison),
    )
    return 0


def _text(comparison) -> str:
    def cell(value) -> str:
        if value is None:
            return "-"
        if isinstance(value, bool):
            return "yes" if value else "no"
        if isinstance(value, float):
            return f"{value:.4g}"
        return str(value)

    rows = comparison.rows
    header = [
        ("design", "design"), ("converged", "converged"), ("diverged", "diverged"),
        ("r_error_final", "r err [m]"), ("theta_error_final", "th err [rad]"),
        ("ise_r", "ISE r"), ("ise_theta", "ISE th"), ("peak_torque_correction", "max|dtau|"),
        ("ise_torque", "ISE dtau"), ("peak_gain_k", "max|k|"), ("peak_gain_h", "max|h|"),
        ("fraction_converged", "swept conv."), ("fraction_converged_mismatch", "mismatch conv."),
        ("mismatch_still_settling", "settling"), ("mismatch_steady_offset", "offset"),
        ("mismatch_diverged", "diverged"),
    ]
    table = [[label for _, label in header]]
    table += [[cell(row[key]) for key, _ in header] for row in rows]
    widths = [max(len(line[i]) for line in table) for i in range(len(header))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)) for line in table]
    lines.append(
        "(swept conv.: fraction of the default sweep grid that converges; mismatch conv.: "
        f"fraction of {MISMATCH_RUNS} plants with {' '.join(MISMATCH_SPREADS)} that converge; "
        "of the others: still settling at t_end, steady offset, diverged)"
    )
    return "\n".join(lines) + "\n"
