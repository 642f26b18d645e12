"""``bbtool gains``: k(t) of section 4.1 and H(t) of section 4.2 along the nominal."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from .common import (
    EXIT_STATUS_TEXT,
    add_design_options,
    add_outputs,
    design_weights,
    resolve_poles,
    resolve_reference,
    resolve_setup,
    start_outputs,
    write_experiment,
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
    add_outputs(
        parser,
        "the range [min, max] of every gain over the whole horizon [0, t_end], "
        "whatever --samples is",
        "save the figure of the gains",
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..studies.tables import gains_table

    setup = resolve_setup(args)
    outputs = start_outputs(args, args.out, args.plot)
    poles, observer_poles = resolve_poles(args)
    lqr_weights, kalman_weights = design_weights(args)
    reference = resolve_reference(args, setup)
    gains = gains_table(
        setup.plant, reference, poles=poles, observer_poles=observer_poles,
        design=args.design, max_gain=args.max_gain, lqr_weights=lqr_weights,
        kalman_weights=kalman_weights, t_end=setup.t_end, samples=args.samples,
        exact=args.exact,
    )
    write_experiment(
        args, outputs, gains, lambda: _gains_text(setup, args.samples, gains.summary)
    )
    return 0


def _gains_text(setup, samples: int, summary) -> str:
    lines = [f"gains ({summary['design']} design), {samples} samples on [0, {setup.t_end:g}] s"]
    lines += [
        f"  {name}  {lo:12.6g} .. {hi:12.6g}" for name, (lo, hi) in summary["ranges"].items()
    ]
    return "\n".join(lines) + "\n"
