"""``bbtool gains``: k(t) of section 4.1 and H(t) of section 4.2 along the nominal."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import numpy as np

from .common import (
    EXIT_STATUS_TEXT,
    add_design_options,
    add_json_option,
    add_out_option,
    add_plot_option,
    add_reference_options,
    add_samples_option,
    design_weights,
    ensure_finite,
    resolve_poles,
    resolve_reference,
    resolve_setup,
    sample_times,
    stage_figure,
    stage_json,
    start_outputs,
    use_agg_backend,
)


# -- gains -----------------------------------------------------------------------------------
def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "gains",
        parents=parents,
        help="state-feedback gains k(t) and observer gains H(t) along the nominal",
        description="The time-varying gains of section 4.1 (k1..k4) and 4.2 (h1..h4) on "
        "[0, t_end].  CSV columns: t, k1, k2, k3, k4, h1, h2, h3, h4.",
        epilog=EXIT_STATUS_TEXT,
    )
    add_design_options(parser)
    add_samples_option(parser)
    add_out_option(parser)
    add_json_option(
        parser,
        "print the range [min, max] of every gain over the whole horizon [0, t_end], "
        "whatever --samples is",
    )
    add_plot_option(parser, "save the figure of the gains")
    add_reference_options(parser)
    parser.set_defaults(handler=run)


def design_schedules(
    nominal,
    poles,
    observer_poles,
    design: str,
    max_gain: float | None = None,
    lqr_weights=None,
    kalman_weights=None,
):
    """(StateFeedback, ObserverGains) of a design (GainBoundError above ``max_gain``, see
    :mod:`bbtool.gain_bound`; weights: ``design="lqr"`` only, None for defaults)."""
    from ..feedback import StateFeedback
    from ..observer import ObserverGains

    return (
        StateFeedback(nominal, poles, design, max_gain, lqr_weights),
        ObserverGains(nominal, observer_poles, design, max_gain, kalman_weights),
    )


def gains_table(
    nominal,
    t,
    poles,
    observer_poles,
    design: str,
    max_gain: float | None = None,
    lqr_weights=None,
    kalman_weights=None,
    *,
    schedules=None,
) -> dict[str, np.ndarray]:
    """CSV columns of ``bbtool gains``: k1..k4, h1..h4 at ``t`` (``schedules``: the
    :func:`design_schedules` of these arguments, when already built)."""
    feedback, observer = schedules or design_schedules(
        nominal, poles, observer_poles, design, max_gain, lqr_weights, kalman_weights
    )
    k, h = feedback.gains(t), observer.gains(t)
    columns = {"t": t}
    columns.update({f"k{i + 1}": k[:, i] for i in range(4)})
    columns.update({f"h{i + 1}": h[:, i] for i in range(4)})
    return columns


def gain_ranges(schedules, nominal, t_end: float) -> dict:
    """[min, max] of every gain over the whole horizon [0, t_end], from the gains themselves
    (:func:`bbtool.extrema.signal_range`: they move only where the nominal moves)."""
    from ..extrema import signal_range

    window = nominal.moving_window(0.0, t_end)
    ranges = {}
    for letter, gains in zip("kh", schedules, strict=True):
        for i in range(4):
            extremes = signal_range(
                lambda t, g=gains, i=i: g.gains(np.asarray(t, dtype=float))[:, i], t_end, window
            )
            ranges[f"{letter}{i + 1}"] = [extremes["min"][0], extremes["max"][0]]
    return ranges


def run(args: argparse.Namespace) -> int:
    from ..planning import NominalTrajectory
    from ..poles import DEFAULT_OBSERVER_POLES, PAPER_POLES

    setup = resolve_setup(args)
    outputs = start_outputs(args, args.out, args.plot)
    poles = resolve_poles(args.poles, PAPER_POLES, "controller poles")
    observer_poles = resolve_poles(args.observer_poles, DEFAULT_OBSERVER_POLES, "observer poles")
    lqr_weights, kalman_weights = design_weights(args)
    reference = resolve_reference(args, setup)
    nominal = NominalTrajectory(setup.plant, reference)
    t = sample_times(setup.t_end, args.samples)
    schedules = design_schedules(
        nominal, poles, observer_poles, args.design, args.max_gain, lqr_weights,
        kalman_weights,
    )
    columns = gains_table(nominal, t, poles, observer_poles, args.design, schedules=schedules)
    ensure_finite(columns, "gains")
    ranges = gain_ranges(schedules, nominal, setup.t_end)
    with outputs:  # all outputs or none
        if args.plot is not None:
            use_agg_backend()
            from ..plots.closed_loop import figure_gains

            stage_figure(
                outputs,
                args.plot,
                figure_gains(columns, design=args.design, maneuver=reference),
            )
        if args.out is not None:
            outputs.csv(args.out, columns)
        if args.json:
            stage_json(outputs, {"design": args.design, "ranges": ranges})
        elif args.out is None:
            lines = [
                f"gains ({args.design} design), {args.samples} samples on [0, {setup.t_end:g}] s"
            ]
            lines += [f"  {name}  {lo:12.6g} .. {hi:12.6g}" for name, (lo, hi) in ranges.items()]
            outputs.stdout("\n".join(lines) + "\n")
    return 0
