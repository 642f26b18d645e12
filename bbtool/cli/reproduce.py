"""``bbtool reproduce``: Figures 2-6 of the paper, their data and summary.json."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..convergence import CRITERION_TEXT
from ..io import OutputSet
from .common import (
    EXIT_DIVERGED,
    EXIT_NOT_CONVERGED,
    _import_from,
    add_design_options,
    add_reference_options,
    add_samples_option,
    convergence_message,
    ensure_finite,
    resolve_setup,
    sample_times,
    scenario_from_args,
    simulation_columns,
    stage_figure,
    use_agg_backend,
)
from .gains import gains_table
from .plan import _plan_summary
from .rank import rank_summary, rank_table, rank_verdicts

# -- reproduce -------------------------------------------------------------------------------
#: What ``bbtool reproduce`` writes, in order: file name -> what it holds.
REPRODUCE_FILES: dict[str, str] = {
    "figure2.png": "Figure 2: off-line trajectory planning, r*(t) and the exact angle of eq. (4)",
    "figure2.csv": "data of Figure 2: t, r_ref, theta_exact",
    "figure3.png": "Figure 3: approximate planning eq. (6) vs exact eq. (4), centripetal force",
    "figure3.csv": "data of Figure 3: t, theta_ref, theta_exact, centripetal_force",
    "figure4.png": "Figure 4: state-feedback closed loop (section 4.1) vs nominal",
    "figure4.csv": "data of Figure 4: the CSV of 'bbtool simulate --controller state'",
    "figure5.png": "Figure 5: output-feedback closed loop (section 4.2) vs nominal",
    "figure5.csv": "data of Figure 5: the CSV of 'bbtool simulate --controller output'",
    "figure6.png": "Figure 6: estimation errors x_hat - x of the observer (section 4.2)",
    "figure6.csv": "data of Figure 6: t, r_error, r_dot_error, theta_error, theta_dot_error",
    "rank.png": "Silverman-Meadows rank tests along the nominal (section 4)",
    "rank.csv": "data of rank.png: the CSV of 'bbtool rank'",
    "gains.png": "gains k(t) (section 4.1) and H(t) (section 4.2)",
    "gains.csv": "data of gains.png: the CSV of 'bbtool gains'",
    "summary.json": "the scenario used and its key figures",
}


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
    add_reference_options(parser)
    parser.set_defaults(handler=run)


def _pole_json(p) -> float | str:
    z = complex(p)
    if z.imag == 0:
        return float(z.real)
    from ..plots.closed_loop import format_pole

    return format_pole(z)


def _prepare_directory(path: str) -> list[str]:
    """Create ``path`` (and parents) unless it is a directory; OutputError if impossible.

    Returns the directories created, innermost first (for :func:`_remove_directories`).
    """
    from ..errors import OutputError

    if os.path.isdir(path):
        if not os.access(path, os.W_OK | os.X_OK):
            raise OutputError(f"cannot write to '{path}': permission denied")
        return []
    if os.path.exists(path):
        raise OutputError(f"cannot write to '{path}': it exists and is not a directory")
    missing, probe = [], os.path.abspath(path)
    while not os.path.exists(probe):
        missing.append(probe)
        probe = os.path.dirname(probe)
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        reason = exc.strerror.lower() if exc.strerror else str(exc)
        raise OutputError(f"cannot create directory '{path}': {reason}") from None
    return missing


def _remove_directories(created: Sequence[str]) -> None:
    """Remove the (still empty) directories a failed run created."""
    for directory in created:
        try:
            os.rmdir(directory)
        except OSError:
            return


def _check_directory(path: str) -> None:
    """Fail early if ``path`` cannot become a writable directory (nothing is created)."""
    from ..errors import OutputError

    if os.path.exists(path) and not os.path.isdir(path):
        raise OutputError(f"cannot write to '{path}': it exists and is not a directory")
    probe = os.path.abspath(path)
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise OutputError(f"cannot create directory '{path}': '{probe}' is not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write to '{path}': permission denied ('{probe}')")


def _weights_json(state, output) -> dict:
    """The weights of --design lqr for summary.json (nothing for the other designs)."""
    if state.design != "lqr":
        return {}
    from ..lqr import KalmanWeights, LQRWeights

    lqr, kalman = state.lqr_weights or LQRWeights(), output.kalman_weights or KalmanWeights()
    return {
        "lqr_weights": {"q": list(lqr.q), "r": lqr.r},
        "kalman_weights": {"w": list(kalman.w), "v": kalman.v},
    }


def reproduce_summary(scenarios, nominal, planning, state_summary, output_summary, sm_summary):
    """The document ``summary.json`` of ``bbtool reproduce``."""
    state, output = scenarios
    plant, maneuver = state.plant, nominal.maneuver or state.maneuver
    maneuver_doc = {
        "r_init": maneuver.r_init,
        "r_final": maneuver.r_final,
        "t_i": maneuver.t_i,
        "t_f": maneuver.t_f,
    }
    if maneuver.smoothness is not None:
        maneuver_doc["smoothness"] = maneuver.smoothness
    xhat0 = output.observer_xhat0
    return {
        "scenario": {
            "plant": {
                "m": plant.m,
                "R": plant.R,
                "J": plant.J,
                "J_B": plant.J_B,
                "g": plant.g,
                "beam_length": plant.beam_length,
            },
            "maneuver": maneuver_doc,
            "t_end": state.t_end,
            "samples": state.samples,
            "poles": [_pole_json(p) for p in state.poles],
            "observer_poles": [_pole_json(p) for p in output.observer_poles],
            "design": state.design,
            **_weights_json(state, output),
            "state_feedback": {
                "x0": list(state.plant_x0),
                "dx0": list(state.initial_deviation),
            },
            "output_feedback": {
                "x0": list(output.plant_x0),
                "xhat0": list(xhat0),
                "dx0": list(output.initial_deviation),
                "dxhat0": list(output.estimate_deviation),
            },
        },
        "planning": dict(planning),
        "state_feedback": dict(state_summary),
        "output_feedback": dict(output_summary),
        "silverman_meadows": dict(sm_summary),
        "files": dict(REPRODUCE_FILES),
    }


def run(args: argparse.Namespace) -> int:
    from ..references import rest_to_rest_maneuver
    from ..scenarios import run_scenario, run_summary

    setup = resolve_setup(args)
    directory = os.fspath(args.out)
    _check_directory(directory)
    state = scenario_from_args(args, setup, "state")
    output = scenario_from_args(args, setup, "output")
    use_agg_backend()  # before bbtool.plots.planning can import pyplot
    figure_2 = _import_from("plots.planning", "figure_2", "reproduce")
    figure_3 = _import_from("plots.planning", "figure_3", "reproduce")
    exact_angle = _import_from("exact", "exact_angle", "reproduce")
    from ..plots.closed_loop import (
        estimation_errors,
        figure_4,
        figure_5,
        figure_6,
        figure_gains,
        figure_rank,
    )

    # Everything is computed before anything is written.
    nominal = state.nominal()
    maneuver = rest_to_rest_maneuver(nominal)  # Figures 2-3 need eq. (4)
    t = sample_times(setup.t_end, args.samples)
    table = nominal.table(t)
    table["theta_exact"] = np.asarray(
        exact_angle(setup.plant, maneuver, t), dtype=float
    ).reshape(t.shape)
    resp4, resp5 = run_scenario(state), run_scenario(output)
    rank_columns, ctrb, obsv = rank_table(nominal, t)
    verdicts = rank_verdicts(nominal, setup.t_end)
    tables = {
        "figure2.csv": {k: table[k] for k in ("t", "r_ref", "theta_exact")},
        "figure3.csv": {
            k: table[k] for k in ("t", "theta_ref", "theta_exact", "centripetal_force")
        },
        "figure4.csv": simulation_columns(resp4),
        "figure5.csv": simulation_columns(resp5),
        "figure6.csv": {"t": np.asarray(resp5.time, dtype=float), **estimation_errors(resp5)},
        "rank.csv": rank_columns,
        "gains.csv": gains_table(
            nominal, t, state.poles, output.observer_poles, state.design, state.max_gain,
            state.lqr_weights, output.kalman_weights,
        ),
    }
    for name, columns in tables.items():
        if name != "rank.csv":  # condition numbers may legitimately be infinite
            ensure_finite(columns, f"reproduce {name}")
    summaries = run_summary(resp4), run_summary(resp5)
    summary = reproduce_summary(
        (state, output),
        nominal,
        _plan_summary(table, nominal, setup.t_end),
        *summaries,
        rank_summary(ctrb, obsv, *verdicts),
    )

    figures = {
        "figure2.png": lambda: figure_2(tables["figure2.csv"], maneuver=setup.maneuver),
        "figure3.png": lambda: figure_3(tables["figure3.csv"], maneuver=setup.maneuver),
        "figure4.png": lambda: figure_4(resp4, scenario=state),
        "figure5.png": lambda: figure_5(resp5, scenario=output),
        "figure6.png": lambda: figure_6(resp5, scenario=output),
        "rank.png": lambda: figure_rank(t, ctrb, obsv, maneuver=maneuver, verdicts=verdicts),
        "gains.png": lambda: figure_gains(
            tables["gains.csv"], design=state.design, maneuver=maneuver
        ),
    }
    planning = summary["planning"]
    lines = [
        f"wrote {len(REPRODUCE_FILES)} files to {directory}/ "
        f"({', '.join(n for n in REPRODUCE_FILES if n.endswith('.png'))}, CSV data, "
        "summary.json)",
        f"  max |theta_exact - theta_ref|   {planning['theta_exact_max_abs_diff']:.4g} rad",
    ]
    for label, s in (("Figure 4 (state)", summaries[0]), ("Figure 5 (output)", summaries[1])):
        error = s["tracking_error_final"]
        lines.append(
            f"  {label:18s} final |r - r*| {abs(error[0]):.3g} m, |theta - theta*| "
            f"{abs(error[2]):.3g} rad, max |tau| {s['max_abs_tau']:.4g} N m, "
            f"converged {str(s['converged']).lower()}"
        )
    created = _prepare_directory(directory)
    outputs = OutputSet(inputs={"--config": args.config})
    try:
        # Every file is staged first; summary.json, the marker of a complete set, is
        # removed before the others are moved into place and written last.
        with outputs:
            for name in REPRODUCE_FILES:
                path = os.path.join(directory, name)
                if name in figures:
                    stage_figure(outputs, path, figures[name]())
                elif name in tables:
                    outputs.csv(path, tables[name])
            outputs.json(os.path.join(directory, "summary.json"), summary, marker=True)
            outputs.stdout("\n".join(lines) + "\n")
    except BaseException:
        _remove_directories(created)
        raise

    status = 0
    for label, resp, s, scenario in (
        ("Figure 4", resp4, summaries[0], state),
        ("Figure 5", resp5, summaries[1], output),
    ):
        message = convergence_message(resp, s, scenario)
        if message is not None:
            sys.stderr.write(message.replace("simulation", f"{label} simulation", 1) + "\n")
            status = max(status, EXIT_DIVERGED if resp.diverged else EXIT_NOT_CONVERGED)
    sys.stderr.flush()
    return status

