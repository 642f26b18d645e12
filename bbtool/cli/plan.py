"""``bbtool plan``: the nominal trajectory of section 3, eq. (5)-(7) (+ eq. (4))."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from typing import Any

from ..files.config import Setup
from .common import (
    EXIT_STATUS_TEXT,
    add_outputs,
    resolve_reference,
    resolve_setup,
    start_outputs,
    write_experiment,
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
    parser.add_argument(
        "--exact",
        action="store_true",
        help="also plan the exact nominal of eq. (2) for any reference (columns "
        "theta_exact_nominal, theta_dot_exact_nominal, tau_exact_nominal) and, for the "
        "rest-to-rest move, theta_exact of eq. (4) as printed",
    )
    add_outputs(
        parser,
        "theta_ref_max_abs, tau_ref_min, tau_ref_max, centripetal_force_max (extrema "
        "over the whole horizon [0, t_end], whatever --samples is) (+ "
        "theta_exact_max_abs_diff, over the whole horizon; + duration, paper_duration [s] for "
        "--reference min-time, with limits: the achieved maxima on the checked samples, the "
        "active limits, objective and solver figures; + fit_error [m] for --reference "
        "samples)",
        "save Figure 3 (approximate vs exact angle); for --reference "
        "min-time: r*, theta*, theta*', tau* beside eq. (5) under the same "
        "limits, limits as bands, active arcs marked",
    )
    parser.set_defaults(handler=run)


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
    if "exact_nominal_theta_max_abs_diff" in summary:
        lines += [
            f"  exact nominal of eq. (2): max |theta* - theta_ref| "
            f"{summary['exact_nominal_theta_max_abs_diff']:.6g} rad, tau* "
            f"{summary['exact_nominal_tau_min']:.6g} .. {summary['exact_nominal_tau_max']:.6g}"
            f" N m, residual <= {summary['exact_nominal_residual_max']:.2g} N",
        ]
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from ..studies.tables import plan_table

    setup = resolve_setup(args)
    outputs = start_outputs(args, args.out, args.plot)
    reference = resolve_reference(args, setup)
    plan = plan_table(
        setup.plant, reference, t_end=setup.t_end, samples=args.samples, exact=args.exact
    )
    write_experiment(
        args, outputs, plan, lambda: _plan_text(setup, args.samples, plan.summary, reference)
    )
    return 0
