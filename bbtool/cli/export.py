"""``bbtool export``: the sampled-data controller of ``simulate --sample-time`` as C99 or JSON."""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from typing import Any

from .common import (
    EXIT_STATUS_TEXT,
    UsageError,
    add_controller_option,
    add_design_options,
    add_initial_states,
    add_json_option,
    add_reference_options,
    add_samples_option,
    resolve_setup,
)
from .rig_options import add_loop_options, loop_scenario, refuse_observer_options


def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "export",
        parents=parents,
        help="write the sampled-data controller as C99 source (or JSON tables) for a rig",
        description="Write the sampled-data controller of 'bbtool simulate --sample-time "
        "TS' (the nominal, the gains, the observer and the integral state at period TS, "
        "saturation included) as a C99 pair bbtool_controller.h / bbtool_controller.c "
        "into the directory --out (created if missing), or with --format json as "
        "bbtool_controller.json.  The C code needs no dynamic memory, no header beyond "
        "<stddef.h> (and <math.h> with --tau-resolution) and has no mutable global; "
        "bb_step(c, y) takes the state (r, r_dot, theta, theta_dot) for --controller state, "
        "the measured outputs in the order of --measure for output (r, or r theta), and "
        "returns the torque command of the sample (--delay, --disturbance-observer and "
        "--tau-resolution as in simulate; the encoder's --angle-resolution is the "
        "sensor's).  Prints the table bytes, the piecewise-polynomial alternative and "
        "the operations of one step.",
        epilog=EXIT_STATUS_TEXT,
    )
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="directory of the exported files (created if missing; required)")
    parser.add_argument("--format", choices=("c", "json"), default="c",
                        help="C99 source or JSON tables (default c)")
    parser.add_argument("--form", choices=("auto", "table", "polynomial"), default="auto",
                        help="how the code holds the nominal and the gains: tables at TS (the "
                        "values of simulate --sample-time), piecewise polynomials of t (a "
                        "size independent of TS; the nominal within 1e-11 of its range), "
                        "or auto: the polynomials if they take fewer bytes and their torque "
                        "stays within 1e-12 (relative) of the tables' over the maneuver "
                        "(default auto)")
    parser.add_argument("--float32", action="store_true",
                        help="single precision (float) instead of double; reports the "
                        "largest torque difference against double over the maneuver and "
                        "its effect on the closed loop")
    add_controller_option(parser)
    add_initial_states(parser)  # the closed-loop run behind the figures and the JSON check
    add_design_options(parser)
    add_loop_options(parser)
    for action in parser._actions:  # the same option as simulate's, required here
        if action.dest == "sample_time":
            action.help = ("period [s] of the exported controller (required).  As in "
                           "simulate --sample-time; 0 < period < t_end")
    add_samples_option(parser)
    add_json_option(parser, "print the reported figures as JSON")
    add_reference_options(parser)
    parser.set_defaults(handler=run)


def _output_directory(path: str) -> tuple[str, bool]:
    """The directory of --out and whether it must be created; refuse a file."""
    from ..files.export import ExportError

    if os.path.lexists(path) and not os.path.isdir(path):
        raise ExportError(
            f"--out: '{path}' exists and is not a directory; give a directory for the "
            f"exported files (it is created if missing)"
        )
    if os.path.isdir(path):
        return path, False
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise ExportError(f"--out: cannot create '{path}': directory '{parent}' does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ExportError(f"--out: cannot create '{path}': '{parent}' is not writable")
    return path, True


def _metres(value) -> str:
    return "diverged" if value is None else f"{value:.3g} m"


def _text(summary: dict, files: Sequence[str], fmt: str) -> str:
    single = summary["precision"] == "float32"
    kind = "C99" if fmt == "c" else "JSON"
    lines = [
        f"exported {summary['description']}",
        f"  wrote                {', '.join(files)} ({kind}, "
        f"{'float' if single else 'double'})",
        f"  samples              {summary['samples']} at Ts = {summary['sample_time_s']:g} s,"
        " then the final rest point",
        f"  y                    {' '.join(summary['measured'])}",
        f"  tables at Ts         {summary['table_bytes']} bytes ({summary['table_rows']} "
        f"moving rows + initial + rest, {summary['table_columns']} columns): the values of "
        "simulate --sample-time" + (" <- written" if summary["form"] == "table" else ""),
        (f"  as polynomials       {summary['polynomial_bytes']} bytes: torque off by up to "
         f"{summary['polynomial_max_abs_tau_difference']:.3g} N m "
         f"({summary['polynomial_relative_tau_difference']:.2g} of max |tau|), r by "
         f"{summary['polynomial_max_abs_r_difference']:.3g} m over the maneuver"
         + (" <- written" if summary["form"] == "polynomial" else ""))
        if summary["polynomial_bytes"] is not None else
        "  as polynomials       none: the firmware observer's gains exist at the ticks only",
        f"  one bb_step          {summary['flops_per_step']} floating-point operations, "
        f"{summary['comparisons_per_step']} comparisons (worst case)",
    ]
    if summary["closed_loop_diverged"]:
        lines.append("  note                 the closed loop of these options diverged (the "
                     "figures cover the run up to then; see simulate --sample-time)")
    if single:
        effect = summary["float32"]
        lines += [
            f"  float32 vs double    torque off by up to "
            f"{effect['max_abs_tau_difference']:.3g} N m, r by up to "
            f"{effect['max_abs_r_difference']:.3g} m over the maneuver",
            f"  final r - r*         {_metres(effect['final_r_error_single'])} in float32, "
            f"{_metres(effect['final_r_error_double'])} in double",
        ]
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from ..files.export import (
        ExportError,
        choose_form,
        controller_export,
        export_files,
        export_summary,
        polynomial_alternative,
    )
    from ..files.io import OutputSet, to_json

    refuse_observer_options(args)
    if args.out is None:
        raise UsageError("--out DIR is required: the directory of the exported files")
    if args.sample_time is None:
        raise UsageError("--sample-time TS is required: the period of the exported controller")
    directory, create = _output_directory(args.out)
    setup = resolve_setup(args)
    scenario = loop_scenario(args, setup)
    export = controller_export(scenario, args.sample_time)
    measured = polynomial_alternative(scenario, export)
    export = choose_form(scenario, export, args.form, measured)
    files = export_files(scenario, export, fmt=args.format, single=args.float32)
    summary = export_summary(scenario, export, measured, single=args.float32)
    paths = [os.path.join(directory, name) for name in files]
    summary["files"] = paths
    if create:
        try:
            os.mkdir(directory)
        except OSError as exc:
            raise ExportError(f"--out: cannot create '{directory}': {exc.strerror}") from None
    try:
        outputs = OutputSet(inputs={"--config": getattr(args, "config", None)})
        outputs.check(*paths)
        with outputs:
            for path, text in zip(paths, files.values(), strict=True):
                outputs.text(path, text)
            if args.json:
                outputs.stdout(to_json(summary))
            else:
                outputs.stdout(_text(summary, paths, args.format))
    except BaseException:
        if create:
            try:
                os.rmdir(directory)
            except OSError:
                pass
        raise
    return 0
