"""bbtool: the ball and beam of Sira-Ramirez, on python-control.

One module per stage of the paper, data flowing one way::

    parameters -> model (sec. 2) -> planning, exact (sec. 3) -> ltv, silverman (sec. 4)
        -> feedback (4.1), observer (4.2) -> blocks -> diagram -> scenarios
        -> experiments (every CLI operation as a function) -> cli

The names most scripts need are importable from the package itself; they are loaded on
first use, so that ``bbtool --help`` does not pay for importing python-control.
"""

from .lazy import lazy_getattr

__version__ = "0.2.0"

#: public name -> module that defines it
_EXPORTS = {
    "BBToolError": "errors",
    "ConfigError": "errors",
    "InfeasibleManeuverError": "errors",
    "OutputError": "errors",
    "ParameterError": "errors",
    "PoleError": "errors",
    "SimulationError": "errors",
    "SingularDesignError": "errors",
    "PlantParameters": "parameters",
    "Maneuver": "parameters",
    "plant_system": "model",
    "NominalTrajectory": "planning",
    "planner_system": "planning",
    "BallBeamLTV": "ltv",
    "StateFeedback": "feedback",
    "ObserverGains": "observer",
    "LQRWeights": "lqr",
    "KalmanWeights": "lqr",
    "RiccatiError": "errors",
    "compare_designs": "compare",
    "closed_loop": "diagram",
    "initial_state": "diagram",
    "output_feedback_loop": "diagram",
    "simulate": "diagram",
    "state_feedback_loop": "diagram",
    "Scenario": "scenarios",
    "run_scenario": "scenarios",
    "run_summary": "scenarios",
    "plot_tracking": "plots.closed_loop",
    "explore": "explorer",
    "Exploration": "explorer",
    "Rig": "rig",
    "rig_loop": "rig",
    "IntegralFeedback": "integral",
    "simulate_sampled": "sampled",
    "MonteCarlo": "montecarlo",
    "run_montecarlo": "montecarlo",
    # the experiments layer: every CLI operation as a function (bbtool.experiments)
    "plan_table": "experiments",
    "rank_table": "experiments",
    "gains_table": "experiments",
    "simulate_table": "experiments",
    "reproduce": "experiments",
    "PlanTable": "experiments",
    "RankTable": "experiments",
    "GainsTable": "experiments",
    "SimulationTable": "experiments",
    "Reproduction": "experiments",
    "run_sweep": "experiments",
    "run_atlas": "experiments",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_getattr(__name__, globals(), _EXPORTS)


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
