"""``bbtool atlas``: which maneuvers from r_init the method can do (bbtool.studies.atlas)."""

from __future__ import annotations

import argparse
import functools
from collections.abc import Sequence
from typing import Any

from .common import (
    CRITERIA_EPILOG,
    EXIT_STATUS_TEXT,
    UsageError,
    add_backend_options,
    add_controller_option,
    add_design_options,
    add_outputs,
    resolve_poles,
    resolve_reference,
    resolve_setup,
    run_on_backend,
    start_outputs,
    study_figure,
    write_outputs,
)


def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    from ..studies.atlas import DEFAULT_DURATION, DEFAULT_R_FINAL
    from ..studies.distributed import DEFAULT_CHUNK_SIZE

    def grid(values) -> str:
        return " ".join(f"{v:g}" for v in values)

    # --r-final is a grid here: "resolve" replaces the common option (in the parent of
    # this subcommand alone, see bbtool.cli.main.build_parser)
    parser = subparsers.add_parser(
        "atlas",
        parents=parents,
        conflict_handler="resolve",  # --r-final is a grid here
        epilog=CRITERIA_EPILOG + "  " + EXIT_STATUS_TEXT,
        help="map of the maneuvers from r_init that the method can do",
        description="Which maneuvers r_init -> r_final in a duration t_f - t_i the method "
        "can do.  For each maneuver of the grid (from t_i) it decides, in order: feasible "
        "(the arcsin of eq. (6) is defined), design_regular (the gain design divides by "
        "nothing that vanishes), "
        "controllable and observable (uniform Silverman-Meadows rank on [0, t_f + settle], "
        "the verdict of 'bbtool rank'), gains_bounded (--max-gain), converged (the closed "
        "loop from the default deviation of the paper's scenarios, x*(0) + (0.1 m, 0, "
        "0.1 rad, 0) for state and x*(0) + (0.05 m, 0, 0.05 rad, 0) for output feedback, "
        "classified like 'bbtool sweep').  A criterion that cannot be decided because an "
        "earlier one failed is false; the closed loop is simulated only for a regular "
        "design with bounded gains.  Each maneuver is followed for t_end - t_f after its "
        "t_f (default 8 - 5.5 = 2.5 s).  The closed loops of a chunk of maneuvers are "
        "integrated together in one batch; --workers 2 runs the chunks on both cores.  CSV "
        "columns: r_final, duration, feasible, design_regular, controllable, observable, "
        "gains_bounded, converged.",
    )
    parser.add_argument(
        "--r-final", dest="r_final_grid", nargs=3, metavar=("MIN", "MAX", "N"),
        help=f"grid of final positions [m] (default {grid(DEFAULT_R_FINAL)})",
    )
    parser.add_argument(
        "--duration", nargs=3, metavar=("MIN", "MAX", "N"),
        help=f"grid of durations t_f - t_i [s] (default {grid(DEFAULT_DURATION)})",
    )
    add_controller_option(parser)
    add_design_options(parser)
    add_outputs(
        parser,
        "the grid, the count of maneuvers passing each criterion, passes_all and, per "
        "r_final, the shortest duration that passes everything",
        "save the region map (the paper's maneuver marked)",
        out="write one row per maneuver as CSV",
        samples=None,
    )
    add_backend_options(parser, DEFAULT_CHUNK_SIZE)
    parser.set_defaults(handler=run)


def _grid(values: Sequence[str] | None, default, flag: str):
    """A grid option MIN MAX N, parsed like ``bbtool sweep``'s, N at most 200."""
    from .sweep import _sweep_grid

    if values is not None and values[2].strip().isdigit() and int(values[2]) > 200:
        raise UsageError(f"argument {flag}: N must be an integer from 1 to 200, got {values[2]}")
    return _sweep_grid(values, default, flag)


def _atlas_maneuver(args: argparse.Namespace, setup):
    """The maneuver whose r_final and duration the atlas varies: the rest-to-rest move of
    the reference options (eq. (5), or the member --smoothness of its family)."""
    from ..files.config import reference_values
    from ..paper.references import require_continuity

    name = args.reference or reference_values(args.config).get("reference") or "rest"
    if name != "rest":
        raise UsageError(
            f"the atlas maps rest-to-rest moves of eq. (5) over a grid of r_final and "
            f"durations: --reference rest (with --smoothness) only, not {name!r}; run "
            "simulate or sweep on that reference"
        )
    reference = resolve_reference(args, setup)
    require_continuity(reference, "the atlas (its designs)")
    return reference.move


def run(args: argparse.Namespace) -> int:
    from ..studies.atlas import DEFAULT_DURATION, DEFAULT_R_FINAL, run_atlas

    setup = resolve_setup(args)
    outputs = start_outputs(args, args.out, args.plot)
    r_final = _grid(args.r_final_grid, DEFAULT_R_FINAL, "--r-final")
    duration = _grid(args.duration, DEFAULT_DURATION, "--duration")
    if duration.min() <= 0.0:
        raise UsageError(f"argument --duration: durations must be positive, got {duration.min():g}")
    settle = setup.t_end - setup.maneuver.t_f
    if settle <= 0.0:
        raise UsageError(
            f"--t-end ({setup.t_end:g} s) must come after --t-f ({setup.maneuver.t_f:g} s): "
            "their difference is the time each maneuver is followed after its t_f"
        )
    poles, observer_poles = resolve_poles(args)
    maneuver = _atlas_maneuver(args, setup)
    result = run_on_backend(args, "atlas", functools.partial(
        run_atlas, controller=args.controller, design=args.design, poles=poles,
        observer_poles=observer_poles, max_gain=args.max_gain, settle=settle,
    ), setup.plant, maneuver, r_final, duration)
    summary = result.summary()

    def text() -> str:
        lines = [f"atlas ({args.controller} feedback, {args.design} design): "
                 f"{summary['maneuvers']} maneuvers from r_init = "
                 f"{setup.maneuver.r_init:g} m"]
        lines += [f"  {name:15s} {count:5d}" for name, count in summary["counts"].items()]
        lines.append(f"  {'passes all':15s} {summary['passes_all']:5d}")
        return "\n".join(lines) + "\n"

    write_outputs(
        args, outputs, figure=lambda: study_figure("figure_atlas", result), table=result.csv_text,
        summary=summary, text=text,
    )
    return 0
