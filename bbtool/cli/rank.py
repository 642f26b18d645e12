"""``bbtool rank``: Silverman-Meadows controllability and observability along the nominal."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from .common import (
    EXIT_STATUS_TEXT,
    add_outputs,
    resolve_reference,
    resolve_setup,
    start_outputs,
    write_experiment,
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
    add_outputs(
        parser,
        "controllable, observable, ctrb_singular_times, obsv_singular_times [s], "
        "ctrb_rank_min, obsv_rank_min, ctrb_margin, obsv_margin (min sigma_min / max "
        "sigma_max over the horizon, unit-, sample- and horizon-independent), and the "
        "sampled minima of |det| and maxima of the condition numbers",
        "save the figure of the scaled smallest singular values, rank losses marked",
        samples=1000,
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..studies.tables import rank_table

    setup = resolve_setup(args)
    outputs = start_outputs(args, args.out, args.plot)
    reference = resolve_reference(args, setup)
    ranks = rank_table(
        setup.plant, reference, t_end=setup.t_end, samples=args.samples, exact=args.exact
    )
    write_experiment(
        args, outputs, ranks, lambda: _rank_text(setup, args.samples, ranks.summary)
    )
    return 0


def _rank_text(setup, samples: int, summary) -> str:
    return (
        "Silverman-Meadows along the nominal, "
        f"{samples} samples on [0, {setup.t_end:g}] s\n"
        f"  controllable {summary['controllable']}  (margin "
        f"{summary['ctrb_margin']:.4g}, {_losses(summary['ctrb_singular_times'])})\n"
        f"  observable   {summary['observable']}  (margin "
        f"{summary['obsv_margin']:.4g}, {_losses(summary['obsv_singular_times'])})\n"
    )


def _losses(times) -> str:
    if not times:
        return "no rank loss"
    return "rank losses at t = " + ", ".join(f"{x:.6g}" for x in times) + " s"
