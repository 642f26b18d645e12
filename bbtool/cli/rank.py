"""``bbtool rank``: Silverman-Meadows controllability and observability along the nominal."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import numpy as np

from .common import (
    EXIT_STATUS_TEXT,
    add_json_option,
    add_out_option,
    add_plot_option,
    add_reference_options,
    add_samples_option,
    ensure_finite,
    resolve_reference,
    resolve_setup,
    sample_times,
    stage_figure,
    stage_json,
    start_outputs,
    use_agg_backend,
)

# -- rank ------------------------------------------------------------------------------------
#: A grid verdict "uniformly full rank" needs this margin (min sigma_min / max sigma_max).
RANK_MARGIN = 1e-6


def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "rank",
        parents=parents,
        help="Silverman-Meadows controllability and observability along the nominal",
        description="Silverman-Meadows matrices [b, (A - d/dt) b, ...] and [c; c A + c'; ...] of "
        "the linearization eq. (8) along the nominal, on [0, t_end].  CSV columns: t, "
        "ctrb_rank, obsv_rank, ctrb_det, obsv_det, ctrb_cond, obsv_cond (condition numbers "
        "after a unit-invariant scaling).",
        epilog=EXIT_STATUS_TEXT,
    )
    add_samples_option(parser, default=1000)
    add_out_option(parser)
    add_json_option(
        parser,
        "print controllable, observable, ctrb_rank_min, obsv_rank_min (and the minima of "
        "|det|, the maxima of the condition numbers)",
    )
    add_plot_option(parser, "save the figure of the scaled smallest singular values")
    add_reference_options(parser)
    parser.set_defaults(handler=run)


def rank_table(nominal, t: np.ndarray) -> tuple[dict[str, np.ndarray], Any, Any]:
    """(CSV columns, controllability report, observability report) along a nominal."""
    from ..ltv import BallBeamLTV, linearization_entries
    from ..silverman import controllability_report, observability_report

    # extreme parameters can overflow A(t), b(t): say so in their terms, not the matrices'
    ensure_finite({"t": t, **linearization_entries(nominal, t)}, "rank: the linearization eq. (8)")
    model = BallBeamLTV(nominal)
    ctrb = controllability_report(model, t).report
    obsv = observability_report(model, t).report
    # Overflow inside the matrices shows as infinite determinants (and wrong ranks); a
    # condition number may be infinite only where the matrix is singular.
    ensure_finite(
        {"t": t, "ctrb_det": ctrb.det, "obsv_det": obsv.det},
        "rank: the Silverman-Meadows matrices",
    )
    columns = {
        "t": t,
        "ctrb_rank": ctrb.rank,
        "obsv_rank": obsv.rank,
        "ctrb_det": ctrb.det,
        "obsv_det": obsv.det,
        "ctrb_cond": ctrb.cond,
        "obsv_cond": obsv.cond,
    }
    return columns, ctrb, obsv


def rank_summary(ctrb, obsv) -> dict[str, Any]:
    """The JSON of ``bbtool rank``."""
    return {
        "controllable": ctrb.uniformly_full_rank(RANK_MARGIN),
        "observable": obsv.uniformly_full_rank(RANK_MARGIN),
        "ctrb_rank_min": ctrb.min_rank,
        "obsv_rank_min": obsv.min_rank,
        "ctrb_det_min_abs": float(np.min(np.abs(ctrb.det))),
        "obsv_det_min_abs": float(np.min(np.abs(obsv.det))),
        "ctrb_cond_max": ctrb.max_cond,
        "obsv_cond_max": obsv.max_cond,
        "ctrb_margin": ctrb.margin,
        "obsv_margin": obsv.margin,
    }


def run(args: argparse.Namespace) -> int:
    from ..planning import NominalTrajectory

    setup = resolve_setup(args)
    outputs = start_outputs(args, args.out, args.plot)
    reference = resolve_reference(args, setup)
    nominal = NominalTrajectory(setup.plant, reference)
    t = sample_times(setup.t_end, args.samples)
    columns, ctrb, obsv = rank_table(nominal, t)
    summary = rank_summary(ctrb, obsv)
    with outputs:  # all outputs or none
        if args.plot is not None:
            use_agg_backend()
            from ..loop_figures import figure_rank

            stage_figure(outputs, args.plot, figure_rank(t, ctrb, obsv, maneuver=reference))
        if args.out is not None:
            outputs.csv(args.out, columns)
        if args.json:
            stage_json(outputs, summary)
        elif args.out is None:
            outputs.stdout(
                "Silverman-Meadows along the nominal, "
                f"{args.samples} samples on [0, {setup.t_end:g}] s\n"
                f"  controllable {summary['controllable']}  (min rank {ctrb.min_rank}, "
                f"max cond {ctrb.max_cond:.4g}, min |det| {summary['ctrb_det_min_abs']:.4g})\n"
                f"  observable   {summary['observable']}  (min rank {obsv.min_rank}, "
                f"max cond {obsv.max_cond:.4g}, min |det| {summary['obsv_det_min_abs']:.4g})\n"
            )
    return 0
