"""``bbtool simulate``: the closed loop of section 4.1 or 4.2."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Mapping, Sequence
from typing import Any

from .common import (
    _EXIT_STATUS_TEXT,
    EXIT_DIVERGED,
    EXIT_NOT_CONVERGED,
    UsageError,
    add_controller_option,
    add_design_options,
    add_initial_states,
    add_json_option,
    add_plot_option,
    add_reference_options,
    add_samples_option,
    convergence_message,
    resolve_setup,
    start_outputs,
    use_agg_backend,
    write_experiment,
)
from .rig_options import add_loop_options, loop_scenario, refuse_observer_options


def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "simulate",
        parents=parents,
        help="closed loop of section 4.1 (state feedback) or 4.2 (output feedback)",
        description="Simulate the closed loop of section 4.1 or 4.2 on [0, t_end].  "
        "--controller state: tau = tau* - k^T (x - x*); --controller output: the same law "
        "on the estimate of a time-varying Luenberger observer that measures r.  CSV "
        "columns: t, r, r_dot, theta, theta_dot, tau, r_ref, r_ref_dot, theta_ref, "
        "theta_ref_dot, tau_ref (+ r_hat, r_dot_hat, theta_hat, theta_dot_hat for output "
        "feedback).",
        epilog=_EXIT_STATUS_TEXT,
    )
    add_controller_option(parser)
    add_initial_states(parser)
    add_design_options(parser)
    add_loop_options(parser)
    add_samples_option(parser)
    parser.add_argument("--out", metavar="F.csv", help="write the table as CSV")
    add_plot_option(parser, "save Figure 4 (state) or Figure 5 (output feedback)")
    parser.add_argument(
        "--animate",
        metavar="F.gif",
        default=None,
        help="save an animated GIF of the ball on the beam.  The nominal is drawn as a ghost",
    )
    add_json_option(
        parser,
        "x_final, tracking_error_final, max_abs_theta, max_abs_tau (over the whole "
        "run, not only the samples), converged, convergence (the settling window, the "
        "largest errors in it and the quantities that failed) (+ estimation_error_final; + "
        "diverged_at when it diverged)",
    )
    add_reference_options(parser)
    parser.set_defaults(handler=run)


def _check_gif_path(path: str | None) -> None:
    from ..files.io import is_special_file

    if path is None or is_special_file(path):  # /dev/null, a pipe: written through
        return
    if os.path.splitext(os.fspath(path))[1].lower() != ".gif":
        raise UsageError(f"--animate: an animation must be a .gif file, got '{path}'")


def _simulate_text(scenario, summary: Mapping[str, Any]) -> str:
    from ..plots.closed_loop import format_pole

    def vector(values):
        return "  ".join(f"{v:.6g}" for v in values)

    kind = "state feedback (section 4.1)" if scenario.controller == "state" else (
        "output feedback (section 4.2)"
    )
    if scenario.design == "lqr":
        from ..design.lqr import KalmanWeights, LQRWeights

        q = scenario.lqr_weights or LQRWeights()
        w = scenario.kalman_weights or KalmanWeights()
        setting = f"Q {vector(q.q)}, R {q.r:g}" + (
            f", Q_I {q.qi:g}" if q.qi is not None else ""  # integral action
        ) + (f", W {vector(w.w)}, V {vector(w.v if isinstance(w.v, tuple) else (w.v,))}"
             if scenario.controller == "output" else "")
    else:
        setting = f"poles {' '.join(format_pole(p) for p in scenario.poles)}" + (
            f", observer poles {' '.join(format_pole(p) for p in scenario.observer_poles)}"
            if scenario.controller == "output"
            else ""
        )
        if scenario.integral_pole is not None:
            setting += f", integral pole {scenario.integral_pole:g}"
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
    from ..studies.tables import simulate_table

    refuse_observer_options(args)
    setup = resolve_setup(args)
    _check_gif_path(args.animate)
    outputs = start_outputs(args, args.out, args.plot, args.animate)
    scenario = loop_scenario(args, setup)
    scenario.require_sampled(args.sample_time)
    run = simulate_table(scenario, sample_time=args.sample_time)
    write_experiment(
        args,
        outputs,
        run,
        lambda: _simulate_text(scenario, run.summary),
        extra=None if args.animate is None else lambda staged: _animate(run, args, staged),
    )
    message = convergence_message(run.response, run.summary, scenario)
    if message is not None:
        sys.stderr.write(message + "\n")
        sys.stderr.flush()
        return EXIT_DIVERGED if run.response.diverged else EXIT_NOT_CONVERGED
    return 0


def _animate(run, args: argparse.Namespace, outputs) -> None:
    """Stage the GIF of ``--animate`` (the ball on the beam, nominal as a ghost)."""
    use_agg_backend()
    from ..plots.animation import animate

    animate(run.response, None, args.animate, outputs=outputs)
