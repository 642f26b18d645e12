"""``bbtool montecarlo``: the closed loop on many randomly drawn rigs (studies.montecarlo)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from .common import (
    CRITERIA_EPILOG,
    EXIT_STATUS_TEXT,
    add_backend_options,
    add_controller_option,
    add_design_options,
    add_initial_states,
    add_outputs,
    add_shared_option,
    integer_at_least,
    resolve_setup,
    run_on_backend,
    start_outputs,
    study_figure,
    write_outputs,
)
from .rig_options import add_loop_options, loop_scenario, refuse_observer_options

#: Upper limit of --runs (memory: r(t) of every run is kept for the band plot).
MAX_RUNS = 1_000_000




def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    from ..studies.montecarlo import CHUNK_SIZE

    parser = subparsers.add_parser(
        "montecarlo",
        parents=parents,
        help="the closed loop on many rigs drawn at random (success fraction, band plot)",
        description="Simulate the closed loop --runs times on plants drawn at random.  "
        "The plants are drawn uniformly within the --vary spreads around the actual plant, "
        "with the rig's noise, disturbance and saturation; run i's draws depend on (--seed, "
        "i) only.  A run succeeds when it converges, by the criterion of 'bbtool simulate'.  "
        "CSV: one row per run.",
        epilog=CRITERIA_EPILOG + "  " + EXIT_STATUS_TEXT,
    )
    add_controller_option(parser)
    parser.add_argument("--runs", type=integer_at_least(1, MAX_RUNS, range_below=True),
                        default=100, metavar="N", help="number of runs (default 100)")
    parser.add_argument(
        "--vary", nargs="+", default=(), metavar="KEY=SPREAD",
        help="uniform spreads, e.g. m=10%% J=0.002 (default none).  Spreads of the actual "
        "plant: KEY one of m, R, J, JB, g; SPREAD a percentage (m=10%%) or an amount in SI "
        "units (m=0.005)",
    )
    add_initial_states(parser)
    add_design_options(parser)
    add_shared_option(parser, "--exact")
    add_loop_options(parser)
    add_outputs(
        parser,
        "success_fraction, success_ci95 (Wilson), percentiles of the final error and "
        "of the peak torque, the worst run",
        "save the band of r(t) and a histogram of errors",
        out="write one row per run as CSV.  Its parameters and outcome",
    )
    add_backend_options(parser, chunk_size=CHUNK_SIZE)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..studies.montecarlo import MonteCarlo, parse_spread, run_montecarlo

    refuse_observer_options(args)
    setup = resolve_setup(args)
    outputs = start_outputs(args, args.out, args.plot)
    scenario = loop_scenario(args, setup, keep_ideal_rig=True)
    scenario.require_sampled(args.sample_time)
    study = MonteCarlo(scenario, runs=args.runs, seed=args.seed, chunk_size=args.chunk_size,
                       spreads=tuple(parse_spread(text) for text in args.vary),
                       sample_time=args.sample_time)
    result = run_on_backend(args, "montecarlo", run_montecarlo, study)
    summary = result.summary()

    def text() -> str:
        low, high = summary["success_ci95"]
        errors = summary["final_error_percentiles"] or {}
        return (
            f"montecarlo ({args.controller} feedback, {args.design} design"
            + ("" if args.sample_time is None else f", sampled at {args.sample_time:g} s")
            + "): "
            f"{summary['runs']} runs, vary {' '.join(summary['vary']) or 'nothing'}\n"
            f"  converged        {summary['converged']:6d}  "
            f"({100 * summary['success_fraction']:.1f}%, "
            f"95% CI {100 * low:.1f}-{100 * high:.1f}%)\n"
            f"  did not converge {summary['did_not_converge']:6d}\n"
            f"  diverged         {summary['diverged']:6d}\n"
            + _causes_text(summary)
            + (
                f"  final |r - r*| of the runs that did not diverge: median "
                f"{errors['p50']:.4g} m, 95th percentile {errors['p95']:.4g} m\n"
                if errors else "  final |r - r*|: every run diverged\n"
            )
        )

    write_outputs(args, outputs, figure=lambda: study_figure("figure_montecarlo", result),
                  table=result.table, summary=summary, text=text)
    return 0


def _causes_text(summary) -> str:
    """The counts per cause (bbtool.base.verdicts) and the settling note, as text lines."""
    causes = summary.get("causes")
    if not causes:
        return ""
    shown = ", ".join(f"{name.replace('_', ' ')} {count}" for name, count in causes.items()
                      if count and name != "converged")
    lines = f"  causes: {shown}\n" if shown else ""
    if "settling_note" in summary:
        lines += f"  {summary['settling_note']}\n"
    return lines
