"""``bbtool reproduce``: Figures 2-6 of the paper, their data and summary.json."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any

from ..base.convergence import CRITERION_TEXT
from ..files.io import OutputSet
from ..studies.tables import REPRODUCE_FILES
from .common import (
    EXIT_DIVERGED,
    EXIT_NOT_CONVERGED,
    add_design_options,
    add_quiet_option,
    add_reference_options,
    add_samples_option,
    command_inputs,
    convergence_message,
    resolve_setup,
    scenario_from_args,
    use_agg_backend,
)


def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "reproduce",
        parents=parents,
        help="Figures 2-6 of the paper, their data as CSV, and summary.json",
        description="Reproduce Figures 2-6 of the paper in DIR: figure2.png ... figure6.png, "
        "the data behind each as figure2.csv ... figure6.csv, rank.png/.csv and "
        "gains.png/.csv, and summary.json (the scenario used and its key figures).  "
        "Figure 4 is 'bbtool simulate --controller state', Figures 5 and 6 'bbtool simulate "
        "--controller output', both with their default initial states.  Existing files of "
        "these names are replaced, all together once every one of them is complete: "
        "summary.json is removed first and written last, so a directory without it holds "
        "no complete set.",
        epilog="Criteria: " + CRITERION_TEXT + ".  "
        "exit status: 0 if both closed loops converged; 1 if one of them did not "
        "converge; 2 if one of them diverged (one line on stderr each, and all files are "
        "still written in both cases), or for bad input (nothing is written); 3 for an "
        "internal error; 130 on Ctrl-C and 143 on SIGTERM (nothing is written).",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        default="figures",
        help="output directory, created if missing (default 'figures')",
    )
    add_design_options(parser)
    add_samples_option(parser)
    add_quiet_option(parser)
    add_reference_options(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..studies.tables import check_directory, reproduce

    setup = resolve_setup(args)
    directory = os.fspath(args.out)
    check_directory(directory)
    outputs = OutputSet(inputs=command_inputs(args))
    if os.path.isdir(directory):  # every file it will replace, checked before computing
        outputs.check(*(os.path.join(directory, name) for name in REPRODUCE_FILES))
    state = scenario_from_args(args, setup, "state")
    output = scenario_from_args(args, setup, "output")
    use_agg_backend()  # before bbtool.plots can import pyplot
    figures = reproduce(state, output)  # everything is computed before anything is written
    if not args.quiet:
        outputs.stdout(_reproduce_text(figures, directory))
    figures.to_files(directory, outputs=outputs)

    status = 0
    for label, resp, s, scenario in zip(
        ("Figure 4", "Figure 5"), figures.responses, figures.summaries, figures.scenarios,
        strict=True,
    ):
        message = convergence_message(resp, s, scenario)
        if message is not None:
            sys.stderr.write(message.replace("simulation", f"{label} simulation", 1) + "\n")
            status = max(status, EXIT_DIVERGED if resp.diverged else EXIT_NOT_CONVERGED)
    sys.stderr.flush()
    return status


def _reproduce_text(figures, directory: str) -> str:
    planning = figures.summary["planning"]
    lines = [
        f"wrote {len(REPRODUCE_FILES)} files to {directory}/ "
        f"({', '.join(n for n in REPRODUCE_FILES if n.endswith('.png'))}, CSV data, "
        "summary.json)",
        f"  max |theta_exact - theta_ref|   {planning['theta_exact_max_abs_diff']:.4g} rad",
    ]
    for label, s in zip(("Figure 4 (state)", "Figure 5 (output)"), figures.summaries,
                        strict=True):
        error = s["tracking_error_final"]
        lines.append(
            f"  {label:18s} final |r - r*| {abs(error[0]):.3g} m, |theta - theta*| "
            f"{abs(error[2]):.3g} rad, max |tau| {s['max_abs_tau']:.4g} N m, "
            f"converged {str(s['converged']).lower()}"
        )
    return "\n".join(lines) + "\n"
