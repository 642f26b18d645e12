"""``bbtool gains``: k(t) of section 4.1 and H(t) of section 4.2 along the nominal."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..io import write_csv
from .common import (
    add_design_options,
    add_json_option,
    add_out_option,
    add_plot_option,
    add_samples_option,
    check_outputs,
    design_weights,
    ensure_finite,
    print_json,
    resolve_poles,
    resolve_setup,
    sample_times,
    save_figure_and_close,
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
    )
    add_design_options(parser)
    add_samples_option(parser)
    add_out_option(parser)
    add_json_option(parser, "print the range [min, max] of every gain")
    add_plot_option(parser, "save the figure of the gains")
    parser.set_defaults(handler=run)


def gains_table(
    nominal, t, poles, observer_poles, design: str, lqr_weights=None, kalman_weights=None
) -> dict[str, np.ndarray]:
    """CSV columns of ``bbtool gains`` (weights: ``design="lqr"`` only, None for defaults)."""
    from ..feedback import StateFeedback
    from ..observer import ObserverGains

    k = StateFeedback(nominal, poles, design, lqr_weights).gains(t)
    h = ObserverGains(nominal, observer_poles, design, kalman_weights).gains(t)
    columns = {"t": t}
    columns.update({f"k{i + 1}": k[:, i] for i in range(4)})
    columns.update({f"h{i + 1}": h[:, i] for i in range(4)})
    return columns


def run(args: argparse.Namespace) -> int:
    from ..planning import NominalTrajectory
    from ..poles import DEFAULT_OBSERVER_POLES, PAPER_POLES

    setup = resolve_setup(args)
    check_outputs(args.out, args.plot)
    poles = resolve_poles(args.poles, PAPER_POLES, "controller poles")
    observer_poles = resolve_poles(args.observer_poles, DEFAULT_OBSERVER_POLES, "observer poles")
    lqr_weights, kalman_weights = design_weights(args)
    nominal = NominalTrajectory(setup.plant, setup.maneuver)
    t = sample_times(setup.t_end, args.samples)
    columns = gains_table(
        nominal, t, poles, observer_poles, args.design, lqr_weights, kalman_weights
    )
    ensure_finite(columns, "gains")
    ranges = {name: [float(np.min(v)), float(np.max(v))] for name, v in columns.items()}
    del ranges["t"]
    if args.plot is not None:
        use_agg_backend()
        from ..loop_figures import figure_gains

        save_figure_and_close(
            args.plot, figure_gains(columns, design=args.design, maneuver=setup.maneuver)
        )
    if args.out is not None:
        write_csv(args.out, columns)
    if args.json:
        print_json({"design": args.design, "ranges": ranges})
    elif args.out is None:
        lines = [f"gains ({args.design} design), {args.samples} samples on [0, {setup.t_end:g}] s"]
        lines += [f"  {name}  {lo:12.6g} .. {hi:12.6g}" for name, (lo, hi) in ranges.items()]
        sys.stdout.write("\n".join(lines) + "\n")
    return 0

