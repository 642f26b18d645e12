"""bbtool: the ball and beam of Sira-Ramirez, on python-control.

The package is built in layers; each is a subpackage, and a layer imports only from the
layers below it (:data:`LAYERS`, bottom to top)::

    base     errors, validation, parameters, tables of signals, poles, criteria
    paper    the paper's mathematics: the model (sec. 2), references and planning (sec. 3,
             sec. 5), the linearization and the Silverman-Meadows ranks (sec. 4)
    design   gains: state feedback (4.1), observers (4.2), LQR / Kalman-Bucy, integral action
    sim      simulation engines: integrators, batches, divergence, the response type
    loops    the closed loops as python-control IO systems (plant, planner, feedback,
             observer joined by control.interconnect), the real rig, sampled-data control
    files    configuration files, staged outputs and the style every figure is saved in,
             the C export
    plots    figures, as matplotlib Figures (drawn in the style of files; the animation
             writes its GIF through the staged outputs)
    studies  scenarios, sweeps, the atlas, design comparison, Monte Carlo, the tables of
             the command line's operations
    cli      the ``bbtool`` command

The names most scripts need are importable from the package itself; they are loaded on
first use, so that ``bbtool --help`` does not pay for importing python-control.
"""

from .base.lazy import lazy_getattr

#: The layers of the package, bottom to top: (subpackage, title).  A module imports only
#: from its own layer and the layers below it (``tests/test_layers.py`` checks it).
LAYERS: tuple[tuple[str, str], ...] = (
    ("base", "Foundations: errors, validation, parameters, tables, criteria"),
    ("paper", "The paper: model, references, planning, linearization, ranks"),
    ("design", "Designs: state feedback, observers, LQR and Kalman-Bucy, integral action"),
    ("sim", "Simulation engines"),
    ("loops", "Closed loops as python-control systems"),
    # files below plots: the atomic writers know how a figure is saved (its style and the
    # formats this machine can write) but draw nothing; the figures draw, and the animation
    # stages its GIF with the writers, so plots import files and never the other way.
    ("files", "Files in and out: configuration, outputs, the figure style, the C export"),
    ("plots", "Figures"),
    ("studies", "Studies and the command line's operations as functions"),
    ("cli", "The command line"),
)

__version__ = "0.2.0"

#: public name -> module that defines it
_EXPORTS = {
    "BBToolError": "base.errors",
    "ConfigError": "base.errors",
    "InfeasibleManeuverError": "base.errors",
    "OutputError": "base.errors",
    "ParameterError": "base.errors",
    "PoleError": "base.errors",
    "SimulationError": "base.errors",
    "SingularDesignError": "base.errors",
    "PlantParameters": "base.parameters",
    "Maneuver": "base.parameters",
    "plant_system": "paper.model",
    "NominalTrajectory": "paper.planning",
    "planner_system": "paper.planning",
    "BallBeamLTV": "paper.ltv",
    "StateFeedback": "design.feedback",
    "ObserverGains": "design.observer",
    "LQRWeights": "design.lqr",
    "KalmanWeights": "design.lqr",
    "RiccatiError": "base.errors",
    "compare_designs": "studies.compare",
    "closed_loop": "loops.diagram",
    "initial_state": "loops.diagram",
    "output_feedback_loop": "loops.diagram",
    "simulate": "loops.diagram",
    "state_feedback_loop": "loops.diagram",
    "Scenario": "studies.scenarios",
    "run_scenario": "studies.scenarios",
    "run_summary": "studies.scenarios",
    "plot_tracking": "plots.closed_loop",
    "explore": "studies.explorer",
    "Exploration": "studies.explorer",
    "Rig": "loops.rig",
    "rig_loop": "loops.rig",
    "IntegralFeedback": "design.integral",
    "simulate_sampled": "loops.sampled",
    "MonteCarlo": "studies.montecarlo",
    "run_montecarlo": "studies.montecarlo",
    # the experiments layer: every CLI operation as a function (bbtool.studies.tables)
    "plan_table": "studies.tables",
    "rank_table": "studies.tables",
    "gains_table": "studies.tables",
    "simulate_table": "studies.tables",
    "reproduce": "studies.tables",
    "PlanTable": "studies.tables",
    "RankTable": "studies.tables",
    "GainsTable": "studies.tables",
    "SimulationTable": "studies.tables",
    "Reproduction": "studies.tables",
    "run_sweep": "studies.sweep",
    "run_atlas": "studies.atlas",
    # how a study's runs are executed (every study's ``options=``)
    "RunOptions": "studies.distributed",
    "SerialExecutor": "studies.distributed",
    "DaskExecutor": "studies.distributed",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_getattr(__name__, globals(), _EXPORTS)


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
