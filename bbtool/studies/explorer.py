"""One closed loop from a handful of knobs: the callback of the notebook's explorer.

:func:`explore` turns the quantities a user wants to vary -- the pole location, the
initial deviation from the nominal, the maneuver duration, the design and the controller
-- into a :class:`bbtool.studies.scenarios.Scenario`, simulates it and draws it with
:func:`bbtool.plot_tracking`.  It is a plain function, so the notebook's ``ipywidgets``
sliders call it and the tests call it the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..base.parameters import Maneuver, PlantParameters
from ..base.validate import real_number
from .scenarios import Scenario

__all__ = ["Exploration", "explore", "EXPLORE_SETTLING_TIME"]

#: Time [s] simulated after the end t_f of the maneuver (8 s in all for the paper's).
EXPLORE_SETTLING_TIME = 2.5


@dataclass(frozen=True)
class Exploration:
    """What :func:`~bbtool.studies.explorer.explore` computed.

    Attributes
    ----------
    scenario : Scenario
        The experiment that was run.
    response : TimeResponseData
        Its simulation (:func:`bbtool.simulate`).
    summary : dict
        :func:`bbtool.run_summary` of the response (final errors, peaks, convergence).
    figure : matplotlib.figure.Figure
        :func:`bbtool.plot_tracking` of the response.
    """

    scenario: Scenario
    response: Any
    summary: dict
    figure: Any

    def __repr__(self) -> str:
        s, error = self.summary, self.summary["tracking_error_final"]
        return (
            f"Exploration({self.scenario.controller} feedback, poles {self.scenario.poles}, "
            f"design {self.scenario.design!r}: final |r - r*| {abs(error[0]):.3g} m, "
            f"max |tau| {s['max_abs_tau']:.4g} N m, converged {s['converged']})"
        )


def explore(
    pole: float = -2.0,
    r_deviation: float = 0.1,
    theta_deviation: float = 0.1,
    duration: float = 3.5,
    design: str = "paper",
    controller: str = "state",
    observer_pole: float = -5.0,
    plant: PlantParameters = PlantParameters(),
    samples: int = 401,
) -> Exploration:
    """Simulate the paper's loop with all poles at ``pole`` from a deviated initial state.

    The maneuver is the paper's (r* from 0.8 m to 0.3 m, starting at t_i = 2 s) with
    t_f = t_i + ``duration``; the run lasts until t_f + :data:`EXPLORE_SETTLING_TIME`.

    Parameters
    ----------
    pole : float
        All four controller poles [1/s] (< 0).
    r_deviation, theta_deviation : float
        Initial deviation of the plant from the nominal x*(0): r(0) - r*(0) [m] and
        theta(0) - theta*(0) [rad]; the velocities start on the nominal.
    duration : float
        t_f - t_i [s] (> 0; short maneuvers are infeasible or make a design singular).
    design : {"paper", "ltv", "lqr"}
        The gain design (section 4.1, and 4.2 for the observer; ``"lqr"`` with the default
        weights of :mod:`bbtool.design.lqr`).
    controller : {"state", "output"}
        State feedback (section 4.1), or output feedback with the observer (section 4.2),
        whose estimate starts on the nominal.
    observer_pole : float
        All four observer poles [1/s] (output feedback only).
    plant : PlantParameters
    samples : int
        Number of output times.

    Returns
    -------
    Exploration

    Raises
    ------
    BBToolError
        Invalid values, an infeasible maneuver or a singular design; the message says
        which and what would be valid.

    Examples
    --------
    >>> result = explore(pole=-3.0, r_deviation=0.05, theta_deviation=0.0, samples=81)
    >>> result.scenario.poles, round(result.scenario.x0[0], 12), result.summary["converged"]
    ((-3.0, -3.0, -3.0, -3.0), 0.85, True)
    """
    r_deviation, theta_deviation, duration = (
        real_number(value, name, parameter=name)
        for name, value in (("r_deviation", r_deviation), ("theta_deviation", theta_deviation),
                            ("duration", duration))
    )
    from ..paper.planning import NominalTrajectory
    from ..plots.closed_loop import plot_tracking
    from .scenarios import run_scenario, run_summary

    paper = Maneuver()
    maneuver = paper.replace(t_f=paper.t_i + duration)
    nominal = NominalTrajectory(plant, maneuver)
    start = nominal.state(0.0)
    x0 = (start[0] + r_deviation, start[1], start[2] + theta_deviation, start[3])
    scenario = Scenario(
        controller=controller,
        plant=plant,
        maneuver=maneuver,
        t_end=maneuver.t_f + EXPLORE_SETTLING_TIME,
        samples=samples,
        poles=(pole,) * 4,
        observer_poles=(observer_pole,) * 4,
        design=design,
        x0=tuple(float(v) for v in x0),
    )
    response = run_scenario(scenario)
    return Exploration(scenario, response, run_summary(response), plot_tracking(response))
