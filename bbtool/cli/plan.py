"""``bbtool plan``: the nominal trajectory of section 3, eq. (5)-(7) (+ eq. (4))."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..config import Setup
from .common import (
    EXIT_STATUS_TEXT,
    _import_from,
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


# -- plan ------------------------------------------------------------------------------------
def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "plan",
        parents=parents,
        help="nominal trajectory, eq. (5)-(7)",
        description="Sample the nominal trajectory of section 3 (eq. (5)-(7)) on [0, t_end]; "
        "with --exact also the exact angle planning of eq. (4).  CSV columns: t, r_ref, "
        "r_ref_dot, r_ref_ddot, theta_ref, theta_ref_dot, theta_ref_ddot, tau_ref, "
        "centripetal_force (+ theta_exact).",
        epilog=EXIT_STATUS_TEXT,
    )
    parser.add_argument("--exact", action="store_true", help="also compute theta_exact of eq. (4)")
    add_samples_option(parser)
    add_out_option(parser)
    add_json_option(
        parser,
        "print theta_ref_max_abs, tau_ref_min, tau_ref_max, centripetal_force_max (extrema "
        "over the whole horizon [0, t_end], whatever --samples is) (+ "
        "theta_exact_max_abs_diff, over the samples; + duration, paper_duration [s] for "
        "--reference optimal; + fit_error [m] for --reference samples)",
    )
    add_plot_option(parser, "save Figure 3 (approximate vs exact angle)")
    add_reference_options(parser)
    parser.set_defaults(handler=run)


def _plan_summary(table: Mapping[str, np.ndarray], nominal=None, t_end=None) -> dict[str, float]:
    """The JSON summary of ``bbtool plan``: extrema over the whole horizon [0, t_end] from
    the trajectory (:func:`bbtool.extrema.planning_extrema`) when ``nominal`` is given,
    else of the table's samples; ``theta_exact_max_abs_diff`` over the samples."""
    if nominal is not None:
        from ..extrema import planning_extrema

        summary = planning_extrema(nominal, float(t_end))
    else:
        summary = {
            "theta_ref_max_abs": float(np.max(np.abs(table["theta_ref"]))),
            "tau_ref_min": float(np.min(table["tau_ref"])),
            "tau_ref_max": float(np.max(table["tau_ref"])),
            "centripetal_force_max": float(np.max(table["centripetal_force"])),
        }
    if "theta_exact" in table:
        difference = np.abs(table["theta_exact"] - table["theta_ref"])
        summary["theta_exact_max_abs_diff"] = float(np.max(difference))
    return summary


def _reference_summary(reference) -> dict[str, float]:
    """The reference-specific keys of ``plan --json``: optimal duration, samples fit error."""
    summary = {}
    if getattr(reference, "name", None) == "optimal":
        summary["duration"] = float(reference.duration)
        summary["paper_duration"] = float(reference.paper_duration)
    if getattr(reference, "name", None) == "samples":
        summary["fit_error"] = float(reference.fit_error)
    return summary


def _plan_text(
    setup: Setup, samples: int, summary: Mapping[str, float], reference=None
) -> str:
    mv = setup.maneuver
    if reference is None or getattr(reference, "name", "rest") == "rest":
        what = (
            f"r* from {mv.r_init:g} m to {mv.r_final:g} m during [{mv.t_i:g}, {mv.t_f:g}] s"
        )
    else:
        what = reference.describe()
    lines = [
        f"nominal trajectory, eq. (5)-(7): {what}; {samples} samples on [0, {setup.t_end:g}] s",
        f"  max |theta_ref|                {summary['theta_ref_max_abs']:.6g} rad",
        f"  tau_ref                        {summary['tau_ref_min']:.6g} .. "
        f"{summary['tau_ref_max']:.6g} N m",
        f"  max centripetal force          {summary['centripetal_force_max']:.6g} N",
    ]
    if "theta_exact_max_abs_diff" in summary:
        lines.append(
            f"  max |theta_exact - theta_ref|  {summary['theta_exact_max_abs_diff']:.6g} rad"
        )
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from ..planning import NominalTrajectory
    from ..references import rest_to_rest_maneuver

    setup = resolve_setup(args)
    outputs = start_outputs(args, args.out, args.plot)
    reference = resolve_reference(args, setup)
    nominal = NominalTrajectory(setup.plant, reference)
    t = sample_times(setup.t_end, args.samples)
    table = figure_table = nominal.table(t)
    if args.exact or args.plot is not None:  # eq. (4): Figure 3 draws theta_exact too
        maneuver = rest_to_rest_maneuver(nominal)  # refuses other references
        exact_angle = _import_from("exact", "exact_angle", "--exact" if args.exact else "--plot")
        theta_exact = np.asarray(exact_angle(setup.plant, maneuver, t), dtype=float).reshape(
            t.shape
        )
        figure_table = {**table, "theta_exact": theta_exact}
        if args.exact:
            table = figure_table
    ensure_finite(figure_table, "plan")
    summary = {**_plan_summary(table, nominal, setup.t_end), **_reference_summary(reference)}

    with outputs:  # all outputs or none
        if args.plot is not None:
            use_agg_backend()  # before bbtool.plots.planning can import pyplot
            figure_3 = _import_from("plots.planning", "figure_3", "--plot")
            stage_figure(outputs, args.plot, figure_3(figure_table, maneuver=maneuver))
        if args.out is not None:
            outputs.csv(args.out, table)
        if args.json:
            stage_json(outputs, summary)
        elif args.out is None:
            outputs.stdout(_plan_text(setup, args.samples, summary, reference))
    return 0
