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


def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "rank",
        parents=parents,
        help="Silverman-Meadows controllability and observability along the nominal",
        description="Silverman-Meadows matrices [b, (A - d/dt) b, ...] and [c; c A + c'; ...] of "
        "the linearization eq. (8) along the nominal, on [0, t_end].  CSV columns: t, "
        "ctrb_rank, obsv_rank, ctrb_det, obsv_det, ctrb_cond, obsv_cond (condition numbers "
        "after a unit-invariant scaling).  The verdicts controllable / observable do not "
        "come from these samples: the horizon is scanned adaptively (one-sidedly at t_i and "
        "t_f, where the matrices jump), every sign change or dip of the signed smallest "
        "singular value is bracketed and every rank loss located to 1e-6 s; one located "
        "rank loss makes the verdict false, whatever --samples is.",
        epilog=EXIT_STATUS_TEXT,
    )
    add_samples_option(parser, default=1000)
    add_out_option(parser)
    add_json_option(
        parser,
        "print controllable, observable, ctrb_singular_times, obsv_singular_times [s], "
        "ctrb_rank_min, obsv_rank_min, ctrb_margin, obsv_margin (min sigma_min / max "
        "sigma_max over the horizon, unit-, sample- and horizon-independent), and the "
        "sampled minima of |det| and maxima of the condition numbers",
    )
    add_plot_option(
        parser, "save the figure of the scaled smallest singular values, rank losses marked"
    )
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


def rank_verdicts(nominal, t_end: float):
    """(controllability, observability) :class:`~bbtool.silverman.UniformRankVerdict` on
    [0, t_end]: the verdicts of ``bbtool rank``, independent of any output grid."""
    from ..ltv import BallBeamLTV
    from ..silverman import uniform_rank

    model = BallBeamLTV(nominal)
    return tuple(
        uniform_rank(model, 0.0, t_end, kind) for kind in ("controllability", "observability")
    )


def rank_summary(ctrb, obsv, ctrb_verdict, obsv_verdict) -> dict[str, Any]:
    """The JSON of ``bbtool rank``: verdicts from :func:`rank_verdicts`, the rest sampled.

    ``*_rank_min`` is the smallest sampled rank, and at most n - 1 when a rank loss was
    located between the samples.
    """
    def rank_min(report, verdict):
        return min(report.min_rank, report.n - (0 if verdict.uniform else 1))

    return {
        "controllable": ctrb_verdict.uniform,
        "observable": obsv_verdict.uniform,
        "ctrb_singular_times": list(ctrb_verdict.singular_times),
        "obsv_singular_times": list(obsv_verdict.singular_times),
        "ctrb_rank_min": rank_min(ctrb, ctrb_verdict),
        "obsv_rank_min": rank_min(obsv, obsv_verdict),
        "ctrb_det_min_abs": float(np.min(np.abs(ctrb.det))),
        "obsv_det_min_abs": float(np.min(np.abs(obsv.det))),
        "ctrb_cond_max": ctrb.max_cond,
        "obsv_cond_max": obsv.max_cond,
        "ctrb_margin": ctrb_verdict.margin,
        "obsv_margin": obsv_verdict.margin,
    }


def run(args: argparse.Namespace) -> int:
    from ..planning import NominalTrajectory

    setup = resolve_setup(args)
    outputs = start_outputs(args, args.out, args.plot)
    reference = resolve_reference(args, setup)
    nominal = NominalTrajectory(setup.plant, reference)
    t = sample_times(setup.t_end, args.samples)
    columns, ctrb, obsv = rank_table(nominal, t)
    verdicts = rank_verdicts(nominal, setup.t_end)
    summary = rank_summary(ctrb, obsv, *verdicts)
    with outputs:  # all outputs or none
        if args.plot is not None:
            use_agg_backend()
            from ..plots.closed_loop import figure_rank

            stage_figure(
                outputs,
                args.plot,
                figure_rank(t, ctrb, obsv, maneuver=reference, verdicts=verdicts),
            )
        if args.out is not None:
            outputs.csv(args.out, columns)
        if args.json:
            stage_json(outputs, summary)
        elif args.out is None:
            outputs.stdout(
                "Silverman-Meadows along the nominal, "
                f"{args.samples} samples on [0, {setup.t_end:g}] s\n"
                f"  controllable {summary['controllable']}  (margin "
                f"{summary['ctrb_margin']:.4g}, {_losses(summary['ctrb_singular_times'])})\n"
                f"  observable   {summary['observable']}  (margin "
                f"{summary['obsv_margin']:.4g}, {_losses(summary['obsv_singular_times'])})\n"
            )
    return 0


def _losses(times) -> str:
    if not times:
        return "no rank loss"
    return "rank losses at t = " + ", ".join(f"{x:.6g}" for x in times) + " s"
