"""Designs side by side: the paper's frozen-time placement, exact LTV placement, the LQR.

:func:`compare_designs` runs one scenario (plant, maneuver, controller, initial state)
with every design and reports, per design, figures of merit of the run:

* ``converged`` (the criterion of :func:`bbtool.scenarios.run_summary`) and the final
  tracking errors ``r_error_final`` [m], ``theta_error_final`` [rad];
* ``ise_r`` = integral (r - r*)^2 dt [m^2 s] and ``ise_theta`` [rad^2 s];
* ``peak_torque_correction`` = max |tau - tau*| [N m] and ``ise_torque`` =
  integral (tau - tau*)^2 dt [N^2 m^2 s] (the control effort beyond the nominal);
* ``peak_gain_k`` = max over t and i of |k_i(t)| (and ``peak_gain_h`` for output
  feedback), the size of the gains on [0, t_end];
* ``fraction_converged``: the fraction of the default region-of-attraction grid of
  :mod:`bbtool.sweep` (batch-integrated) from which the loop converges.

Integrals are trapezoidal on the scenario's output grid, over [0, t_end] (up to the
divergence time for a run that diverged).  The fraction converged under parameter
mismatch is not here yet (it needs the mismatched-plant machinery).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, replace

import numpy as np
from scipy.integrate import trapezoid

from .errors import ParameterError
from .scenarios import Scenario, run_summary

__all__ = ["DESIGN_NAMES", "COLUMNS", "DesignComparison", "compare_designs"]

#: The designs compared by default, in table order.
DESIGN_NAMES = ("paper", "ltv", "lqr")

#: Columns of the comparison table (``bbtool compare --out``), ``design`` first.
COLUMNS = (
    "design",
    "converged",
    "r_error_final",
    "theta_error_final",
    "ise_r",
    "ise_theta",
    "peak_torque_correction",
    "ise_torque",
    "peak_gain_k",
    "peak_gain_h",
    "fraction_converged",
)


@dataclass
class DesignComparison:
    """The result of :func:`compare_designs`.

    Attributes
    ----------
    scenarios : dict
        Design name -> the :class:`Scenario` run.
    responses : dict
        Design name -> its ``TimeResponseData`` (:func:`bbtool.diagram.simulate`).
    sweeps : dict
        Design name -> its :class:`bbtool.sweep.SweepResult` (empty without sweeps).
    rows : list of dict
        One row per design, keys :data:`COLUMNS` (``peak_gain_h`` None for state
        feedback, ``fraction_converged`` None without sweeps).
    """

    scenarios: dict
    responses: dict
    sweeps: dict
    rows: list

    def table(self) -> dict[str, list]:
        """The rows as columns (:data:`COLUMNS`)."""
        return {name: [row[name] for row in self.rows] for name in COLUMNS}

    def csv_text(self) -> str:
        """The table as CSV: one header row, one row per design (empty cell for None)."""
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(COLUMNS)
        for row in self.rows:
            writer.writerow([_csv_cell(row[name]) for name in COLUMNS])
        return out.getvalue()


def _csv_cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def compare_designs(
    scenario: Scenario,
    designs=DESIGN_NAMES,
    *,
    lqr_weights=None,
    kalman_weights=None,
    sweep: bool = True,
) -> DesignComparison:
    """Run ``scenario`` with each design; figures of merit in :attr:`DesignComparison.rows`.

    Parameters
    ----------
    scenario : Scenario
        Everything but the design (its ``design`` and weights are replaced).
    designs : sequence of str
        Names among :data:`DESIGN_NAMES` (default all three).
    lqr_weights, kalman_weights : LQRWeights, KalmanWeights, optional
        Weights of the ``lqr`` design (default: :mod:`bbtool.lqr`'s).
    sweep : bool
        Also compute ``fraction_converged`` on the default sweep grid of the controller.
    """
    from .sweep import DEFAULT_GRIDS, grid_axis, run_sweep

    designs = tuple(designs)
    unknown = [d for d in designs if d not in DESIGN_NAMES]
    if not designs or unknown or len(set(designs)) != len(designs):
        raise ParameterError(
            f"designs must be distinct names among {', '.join(DESIGN_NAMES)}, got {designs!r}"
        )
    nominal = scenario.nominal()
    r_grid, theta_grid = DEFAULT_GRIDS[scenario.controller]
    out = DesignComparison({}, {}, {}, [])
    for design in designs:
        lqr = design == "lqr"
        sc = replace(
            scenario,
            design=design,
            lqr_weights=lqr_weights if lqr else None,
            kalman_weights=kalman_weights if lqr and scenario.controller == "output" else None,
        )
        feedback, observer = sc.gain_schedules(nominal)
        resp = _run(sc, nominal, feedback, observer)
        row = {"design": design, **_figures_of_merit(resp)}
        t = sc.timepts
        row["peak_gain_k"] = float(np.abs(feedback.schedule.values(t)).max())
        row["peak_gain_h"] = (
            None if observer is None else float(np.abs(observer.schedule.values(t)).max())
        )
        row["fraction_converged"] = None
        if sweep:
            result = run_sweep(
                sc, grid_axis(*r_grid, "r0"), grid_axis(*theta_grid, "theta0")
            )
            out.sweeps[design] = result
            row["fraction_converged"] = float(result.converged.mean())
        out.scenarios[design], out.responses[design] = sc, resp
        out.rows.append({name: row[name] for name in COLUMNS})
    return out


def _run(scenario: Scenario, nominal, feedback, observer):
    from .diagram import initial_state, simulate

    loop = scenario.loop(nominal, feedback=feedback, observer=observer)
    x0 = initial_state(loop, nominal, scenario.plant_x0, scenario.xhat0)
    return simulate(loop, scenario.timepts, x0)


def _figures_of_merit(resp) -> dict:
    """Final errors, integrals of squared errors and of the torque correction."""
    out = resp.outputs
    t = np.asarray(resp.time, dtype=float)
    e_r = np.asarray(out["r"] - out["r_ref"], dtype=float)
    e_theta = np.asarray(out["theta"] - out["theta_ref"], dtype=float)
    d_tau = np.asarray(out["tau"] - out["tau_ref"], dtype=float)
    summary = run_summary(resp)
    return {
        "converged": bool(summary["converged"]),
        "r_error_final": float(e_r[-1]),
        "theta_error_final": float(e_theta[-1]),
        "ise_r": float(trapezoid(e_r**2, t)),
        "ise_theta": float(trapezoid(e_theta**2, t)),
        "peak_torque_correction": float(np.abs(d_tau).max()),
        "ise_torque": float(trapezoid(d_tau**2, t)),
    }
