"""``bbtool simulate``: the closed loop of section 4.1 or 4.2."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Mapping, Sequence
from typing import Any

from ..io import write_csv
from .common import (
    _EXIT_STATUS_TEXT,
    EXIT_DIVERGED,
    EXIT_NOT_CONVERGED,
    UsageError,
    add_design_options,
    add_json_option,
    add_out_option,
    add_plot_option,
    add_samples_option,
    add_state_option,
    check_outputs,
    convergence_message,
    ensure_finite,
    print_json,
    resolve_setup,
    save_figure_and_close,
    scenario_from_args,
    simulation_columns,
    use_agg_backend,
)

SIMULATE_HELP_DEFAULTS = {"state": (0.9, 0.0, 0.1, 0.0), "output": (0.85, 0.0, 0.05, 0.0)}


def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "simulate",
        parents=parents,
        help="closed loop of section 4.1 (state feedback) or 4.2 (output feedback)",
        description="Simulate the closed loop of section 4.1 (--controller state: tau = "
        "tau* - k^T (x - x*)) or 4.2 (--controller output: the same law on the estimate "
        "of a time-varying Luenberger observer that measures r) on [0, t_end].  CSV "
        "columns: t, r, r_dot, theta, theta_dot, tau, r_ref, r_ref_dot, theta_ref, "
        "theta_ref_dot, tau_ref (+ r_hat, r_dot_hat, theta_hat, theta_dot_hat for output "
        "feedback).",
        epilog=_EXIT_STATUS_TEXT,
    )
    parser.add_argument(
        "--controller",
        choices=("state", "output"),
        required=True,
        help="state feedback (section 4.1, Figure 4) or output feedback (section 4.2, "
        "Figures 5-6)",
    )
    x0_state = " ".join(f"{v:g}" for v in SIMULATE_HELP_DEFAULTS["state"])
    x0_output = " ".join(f"{v:g}" for v in SIMULATE_HELP_DEFAULTS["output"])
    add_state_option(
        parser,
        "--x0",
        f"plant initial state (default {x0_state} for state, {x0_output} for output "
        "feedback)",
    )
    add_state_option(
        parser,
        "--xhat0",
        "observer's initial estimate, output feedback only (default x*(0), the nominal "
        "initial state)",
    )
    add_design_options(parser)
    add_samples_option(parser)
    add_out_option(parser)
    add_plot_option(parser, "save Figure 4 (state) or Figure 5 (output feedback)")
    parser.add_argument(
        "--animate",
        metavar="F.gif",
        default=None,
        help="save an animated GIF of the ball on the beam, nominal as a ghost",
    )
    add_json_option(
        parser,
        "print x_final, tracking_error_final, max_abs_theta, max_abs_tau, converged "
        "(+ estimation_error_final; + diverged_at when it diverged)",
    )
    parser.set_defaults(handler=run)


def _check_gif_path(path: str | None) -> None:
    if path is not None and os.path.splitext(os.fspath(path))[1].lower() != ".gif":
        raise UsageError(f"--animate: an animation must be a .gif file, got '{path}'")


def _simulate_text(scenario, summary: Mapping[str, Any]) -> str:
    from ..loop_figures import format_pole

    def vector(values):
        return "  ".join(f"{v:.6g}" for v in values)

    kind = "state feedback (section 4.1)" if scenario.controller == "state" else (
        "output feedback (section 4.2)"
    )
    if scenario.design == "lqr":
        from ..lqr import KalmanWeights, LQRWeights

        q = scenario.lqr_weights or LQRWeights()
        w = scenario.kalman_weights or KalmanWeights()
        setting = f"Q {vector(q.q)}, R {q.r:g}" + (
            f", W {vector(w.w)}, V {w.v:g}" if scenario.controller == "output" else ""
        )
    else:
        setting = f"poles {' '.join(format_pole(p) for p in scenario.poles)}" + (
            f", observer poles {' '.join(format_pole(p) for p in scenario.observer_poles)}"
            if scenario.controller == "output"
            else ""
        )
    lines = [
        f"{kind}, {scenario.design} design, {setting}"
        + f"; {scenario.samples} samples on [0, {scenario.t_end:g}] s",
        f"  x(0)                     {vector(scenario.plant_x0)}",
        f"  x final                  {vector(summary['x_final'])}",
        f"  tracking error final     {vector(summary['tracking_error_final'])}",
    ]
    if "estimation_error_final" in summary:
        lines.append(f"  estimation error final   {vector(summary['estimation_error_final'])}")
    lines += [
        f"  max |theta|              {summary['max_abs_theta']:.6g} rad",
        f"  max |tau|                {summary['max_abs_tau']:.6g} N m",
        f"  converged                {str(summary['converged']).lower()}",
    ]
    if "diverged_at" in summary:
        lines.append(f"  diverged at              {summary['diverged_at']:.6g} s")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from ..scenarios import run_scenario, run_summary

    if args.controller == "state":
        for flag, value in (("--xhat0", args.xhat0), ("--observer-poles", args.observer_poles)):
            if value is not None:
                raise UsageError(f"{flag} applies to --controller output only")
    setup = resolve_setup(args)
    _check_gif_path(args.animate)
    check_outputs(args.out, args.plot, args.animate)
    scenario = scenario_from_args(args, setup, args.controller)
    resp = run_scenario(scenario)
    columns = simulation_columns(resp)
    ensure_finite(columns, "simulate")
    summary = run_summary(resp)

    # The figures first: they are the outputs most likely to fail, and nothing is written yet.
    if args.plot is not None:
        use_agg_backend()
        from ..loop_figures import figure_4, figure_5

        draw = figure_4 if scenario.controller == "state" else figure_5
        save_figure_and_close(args.plot, draw(resp, scenario=scenario))
    if args.animate is not None:
        use_agg_backend()
        from ..animation import animate

        animate(resp, None, args.animate)
    if args.out is not None:
        write_csv(args.out, columns)
    if args.json:
        print_json(summary)
    elif args.out is None:
        sys.stdout.write(_simulate_text(scenario, summary))
    message = convergence_message(resp, summary)
    if message is not None:
        sys.stdout.flush()
        sys.stderr.write(message + "\n")
        sys.stderr.flush()
        return EXIT_DIVERGED if resp.diverged else EXIT_NOT_CONVERGED
    return 0

