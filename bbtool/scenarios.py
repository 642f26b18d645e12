"""The closed-loop scenarios of Figures 4-6, and the figures of merit of a run.

The paper gives neither its initial conditions nor its observer poles ("significant
initial deviations", "reasonable initial estimation errors").  bbtool's documented
defaults, every one of which can be changed:

* Figure 4 (state feedback, poles all at -2): the ball starts 0.1 m beyond its nominal
  r_init and the beam tilted by 0.1 rad, x(0) = (0.9, 0, 0.1, 0).
* Figures 5 and 6 (output feedback, controller poles -2, observer poles -5): the ball
  starts at x(0) = (0.85, 0, 0.05, 0) while the observer starts on the nominal,
  x_hat(0) = x*(0) = (0.8, 0, 0, 0): initial deviations and initial estimation errors
  of 0.05 m and 0.05 rad.  (With 0.1 m and 0.1 rad of estimation error the output
  feedback converges only for some observer pole choices, e.g. -8 but not -6 or -7:
  its region of attraction is markedly smaller than that of the state feedback.)

A run has *converged* when it did not diverge and, at the final time, the tracking
error is within :data:`CONVERGENCE_TOLERANCE`: |r - r*| <= 5 mm and |theta - theta*| <=
0.01 rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .errors import ParameterError
from .parameters import Maneuver, PlantParameters
from .poles import (
    DEFAULT_OBSERVER_POLES,
    PAPER_POLES,
    characteristic_coefficients,
    check_simulation_horizon,
    check_simulation_poles,
)
from .validate import STATE_UNITS, choice, real_number, state_vector

if TYPE_CHECKING:  # the numerical modules are imported on use (a light CLI start-up)
    from .planning import NominalTrajectory

__all__ = [
    "CONTROLLERS",
    "DEFAULT_X0",
    "DEFAULT_OUTPUT_X0",
    "CONVERGENCE_TOLERANCE",
    "Scenario",
    "run_scenario",
    "run_summary",
]

CONTROLLERS = ("state", "output")



def _iterable(value) -> bool:
    try:
        iter(value)
    except TypeError:
        return False
    return not isinstance(value, str | bytes)

#: Plant initial state of Figure 4 (state feedback) [m, m/s, rad, rad/s].
DEFAULT_X0 = (0.9, 0.0, 0.1, 0.0)

#: Plant initial state of Figures 5-6 (output feedback); the estimate starts at x*(0).
DEFAULT_OUTPUT_X0 = (0.85, 0.0, 0.05, 0.0)

#: (|r - r*| [m], |theta - theta*| [rad]) at t_end below which a run has converged.
CONVERGENCE_TOLERANCE = (5e-3, 1e-2)


@dataclass(frozen=True)
class Scenario:
    """A complete closed-loop experiment: plant, maneuver, controller, initial conditions.

    ``x0=None`` means the controller's default (:data:`DEFAULT_X0` or
    :data:`DEFAULT_OUTPUT_X0`); ``xhat0=None`` means the nominal initial state x*(0).
    """

    controller: str = "state"
    plant: PlantParameters = field(default_factory=PlantParameters)
    maneuver: Maneuver = field(default_factory=Maneuver)
    t_end: float = 8.0
    samples: int = 801
    poles: tuple = PAPER_POLES
    observer_poles: tuple = DEFAULT_OBSERVER_POLES
    design: str = "paper"
    x0: tuple | None = None
    xhat0: tuple | None = None

    def __post_init__(self) -> None:
        choice(self.controller, "controller", CONTROLLERS)
        for name, kind in (("plant", PlantParameters), ("maneuver", Maneuver)):
            if not isinstance(getattr(self, name), kind):
                raise ParameterError(
                    f"{name} must be a bbtool {kind.__name__}, got {getattr(self, name)!r}"
                )
        if not (isinstance(self.samples, int) and not isinstance(self.samples, bool)) or (
            self.samples < 2
        ):
            raise ParameterError(f"samples must be an integer >= 2, got {self.samples!r}")
        try:
            t_end = real_number(self.t_end, "t_end")
        except ParameterError:
            t_end = math.nan
        if not t_end > self.maneuver.t_i:
            raise ParameterError(
                f"t_end must be a finite time after t_i = {self.maneuver.t_i:g} s, "
                f"got {self.t_end!r}"
            )
        object.__setattr__(self, "t_end", t_end)
        for name, label in (("poles", "controller poles"), ("observer_poles", "observer poles")):
            poles = tuple(getattr(self, name)) if _iterable(getattr(self, name)) else None
            if poles is None:
                raise ParameterError(f"{name} must be 4 numbers, got {getattr(self, name)!r}")
            characteristic_coefficients(poles, 4, label)  # PoleError for bad poles
            check_simulation_poles(poles, label)
        simulated = tuple(self.poles) + (
            tuple(self.observer_poles) if self.controller == "output" else ()
        )
        check_simulation_horizon(tuple(simulated), t_end)
        for name in ("x0", "xhat0"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(
                    self,
                    name,
                    tuple(state_vector(value, name, 4, STATE_UNITS).tolist()),
                )

    @property
    def plant_x0(self) -> tuple:
        if self.x0 is not None:
            return tuple(self.x0)
        return DEFAULT_X0 if self.controller == "state" else DEFAULT_OUTPUT_X0

    @property
    def timepts(self) -> np.ndarray:
        return np.linspace(0.0, self.t_end, self.samples)

    def nominal(self) -> NominalTrajectory:
        from .planning import NominalTrajectory

        return NominalTrajectory(self.plant, self.maneuver)

    def loop(self, nominal: NominalTrajectory | None = None):
        """The interconnected closed loop of this scenario."""
        from .diagram import output_feedback_loop, state_feedback_loop
        from .feedback import StateFeedback
        from .observer import ObserverGains

        nominal = nominal or self.nominal()
        feedback = StateFeedback(nominal, self.poles, self.design)
        if self.controller == "state":
            return state_feedback_loop(nominal, feedback=feedback)
        observer = ObserverGains(nominal, self.observer_poles, self.design)
        return output_feedback_loop(nominal, feedback=feedback, observer=observer)


def run_scenario(scenario: Scenario, **simulate_options):
    """Build and simulate a scenario; returns the ``TimeResponseData`` of :func:`simulate`."""
    from .diagram import initial_state, simulate

    nominal = scenario.nominal()
    loop = scenario.loop(nominal)
    x0 = initial_state(loop, nominal, scenario.plant_x0, scenario.xhat0)
    return simulate(loop, scenario.timepts, x0, **simulate_options)


def run_summary(resp) -> dict:
    """Figures of merit of a run (the keys of ``bbtool simulate --json``)."""
    out = resp.outputs
    names = ("r", "r_dot", "theta", "theta_dot")
    refs = ("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot")
    x_final = [float(out[k][-1]) for k in names]
    error_final = [float(out[k][-1] - out[r][-1]) for k, r in zip(names, refs, strict=True)]
    within = abs(error_final[0]) <= CONVERGENCE_TOLERANCE[0] and (
        abs(error_final[2]) <= CONVERGENCE_TOLERANCE[1]
    )
    summary = {
        "x_final": x_final,
        "tracking_error_final": error_final,
        "max_abs_theta": float(np.max(np.abs(out["theta"]))),
        "max_abs_tau": float(np.max(np.abs(out["tau"]))),
        "converged": bool(not resp.diverged and within),
    }
    if "r_hat" in resp.output_labels:
        hats = ("r_hat", "r_dot_hat", "theta_hat", "theta_dot_hat")
        summary["estimation_error_final"] = [
            float(out[h][-1] - out[k][-1]) for h, k in zip(hats, names, strict=True)
        ]
    if resp.diverged:
        summary["diverged_at"] = resp.diverged_at
    return summary
