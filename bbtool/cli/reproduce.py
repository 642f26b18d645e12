"""``bbtool reproduce``: Figures 2-6 of the paper, their data and summary.json."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..io import write_csv, write_json
from .common import (
    EXIT_DIVERGED,
    EXIT_NOT_CONVERGED,
    _import_from,
    add_design_options,
    add_samples_option,
    convergence_message,
    ensure_finite,
    resolve_setup,
    sample_times,
    save_figure_and_close,
    scenario_from_args,
    simulation_columns,
    use_agg_backend,
)
from .gains import gains_table
from .plan import _plan_summary
from .rank import rank_summary, rank_table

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
        "these names are replaced; each file is written atomically.",
        epilog="exit status: 0 if both closed loops converged; 1 if one of them diverged or "
        "did not converge (one line on stderr each; all files are still written); 2 for bad "
        "input; 3 for an internal error.",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        default="figures",
        help="output directory, created if missing (default 'figures')",
    )
    add_design_options(parser)
    add_samples_option(parser)
    parser.set_defaults(handler=run)


def _pole_json(p) -> float | str:
    z = complex(p)
    if z.imag == 0:
        return float(z.real)
    from ..loop_figures import format_pole

    return format_pole(z)


def _prepare_directory(path: str) -> None:
    """Create ``path`` (and parents) unless it is a directory; OutputError if impossible."""
    from ..errors import OutputError

    if os.path.isdir(path):
        if not os.access(path, os.W_OK | os.X_OK):
            raise OutputError(f"cannot write to '{path}': permission denied")
        return
    if os.path.exists(path):
        raise OutputError(f"cannot write to '{path}': it exists and is not a directory")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        reason = exc.strerror.lower() if exc.strerror else str(exc)
        raise OutputError(f"cannot create directory '{path}': {reason}") from None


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
    plant, maneuver = state.plant, state.maneuver
    maneuver_doc = {
        "r_init": maneuver.r_init,
        "r_final": maneuver.r_final,
        "t_i": maneuver.t_i,
        "t_f": maneuver.t_f,
    }
    if maneuver.smoothness is not None:
        maneuver_doc["smoothness"] = maneuver.smoothness
    xhat0 = output.xhat0 if output.xhat0 is not None else nominal.state(0.0)
    return {
        "scenario": {
            "plant": {"m": plant.m, "R": plant.R, "J": plant.J, "J_B": plant.J_B, "g": plant.g},
            "maneuver": maneuver_doc,
            "t_end": state.t_end,
            "samples": state.samples,
            "poles": [_pole_json(p) for p in state.poles],
            "observer_poles": [_pole_json(p) for p in output.observer_poles],
            "design": state.design,
            **_weights_json(state, output),
            "state_feedback": {"x0": list(state.plant_x0)},
            "output_feedback": {"x0": list(output.plant_x0), "xhat0": list(xhat0)},
        },
        "planning": dict(planning),
        "state_feedback": dict(state_summary),
        "output_feedback": dict(output_summary),
        "silverman_meadows": dict(sm_summary),
        "files": dict(REPRODUCE_FILES),
    }


def run(args: argparse.Namespace) -> int:
    from ..scenarios import run_scenario, run_summary

    setup = resolve_setup(args)
    directory = os.fspath(args.out)
    _check_directory(directory)
    state = scenario_from_args(args, setup, "state")
    output = scenario_from_args(args, setup, "output")
    use_agg_backend()  # before bbtool.figures can import pyplot
    figure_2 = _import_from("figures", "figure_2", "reproduce")
    figure_3 = _import_from("figures", "figure_3", "reproduce")
    exact_angle = _import_from("exact", "exact_angle", "reproduce")
    from ..loop_figures import (
        estimation_errors,
        figure_4,
        figure_5,
        figure_6,
        figure_gains,
        figure_rank,
    )

    # Everything is computed before anything is written.
    nominal = state.nominal()
    t = sample_times(setup.t_end, args.samples)
    table = nominal.table(t)
    table["theta_exact"] = np.asarray(
        exact_angle(setup.plant, setup.maneuver, t), dtype=float
    ).reshape(t.shape)
    resp4, resp5 = run_scenario(state), run_scenario(output)
    rank_columns, ctrb, obsv = rank_table(nominal, t)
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
            nominal, t, state.poles, output.observer_poles, state.design,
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
        _plan_summary(table),
        *summaries,
        rank_summary(ctrb, obsv),
    )

    _prepare_directory(directory)
    figures = {
        "figure2.png": lambda: figure_2(nominal, t_end=setup.t_end),
        "figure3.png": lambda: figure_3(nominal, t_end=setup.t_end),
        "figure4.png": lambda: figure_4(resp4, scenario=state),
        "figure5.png": lambda: figure_5(resp5, scenario=output),
        "figure6.png": lambda: figure_6(resp5, scenario=output),
        "rank.png": lambda: figure_rank(t, ctrb, obsv, maneuver=setup.maneuver),
        "gains.png": lambda: figure_gains(
            tables["gains.csv"], design=state.design, maneuver=setup.maneuver
        ),
    }
    for name in REPRODUCE_FILES:
        path = os.path.join(directory, name)
        if name in figures:
            save_figure_and_close(path, figures[name]())
        elif name in tables:
            write_csv(path, tables[name])
    write_json(os.path.join(directory, "summary.json"), summary)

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
    sys.stdout.write("\n".join(lines) + "\n")
    status = 0
    for label, resp, s in (("Figure 4", resp4, summaries[0]), ("Figure 5", resp5, summaries[1])):
        message = convergence_message(resp, s)
        if message is not None:
            sys.stdout.flush()
            sys.stderr.write(message.replace("simulation", f"{label} simulation", 1) + "\n")
            status = max(status, EXIT_DIVERGED if resp.diverged else EXIT_NOT_CONVERGED)
    sys.stderr.flush()
    return status

