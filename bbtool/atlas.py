"""The maneuver atlas: which rest-to-rest maneuvers the paper's method can do.

For a grid of maneuvers from a common r_init and t_i -- final positions r_final [m] and
durations T = t_f - t_i [s] -- :func:`run_atlas` answers, in order, for each maneuver:

1. ``feasible``: the approximate planning of eq. (6) is defined, |(1 + J_B/(m R^2))
   r*''/g| < 1 (:class:`bbtool.planning.NominalTrajectory`);
2. ``design_regular``: the gain design (state feedback, and the observer for
   ``controller='output'``) divides by nothing that vanishes along the nominal
   (:class:`bbtool.feedback.StateFeedback`, :class:`bbtool.observer.ObserverGains`);
3. ``controllable``, ``observable``: the linearization eq. (8) is uniformly controllable
   and observable on [0, t_end] (:func:`bbtool.silverman.uniform_rank`, the verdict of
   ``bbtool rank``);
4. ``gains_bounded``: no gain peaks above ``max_gain`` times its value at rest
   (:mod:`bbtool.gain_bound`);
5. ``converged``: the closed loop, started at the default deviation of the paper's
   scenarios from the maneuver's own nominal, x(0) = x*(0) + (0.1 m, 0, 0.1 rad, 0) for
   state feedback (Figure 4) and (0.05 m, 0, 0.05 rad, 0) with the observer on the
   nominal for output feedback (Figures 5-6), is classified converged by the
   region-of-attraction machinery (:func:`bbtool.sweep.run_sweep`, batch-integrated).

A column that cannot be evaluated because an earlier one failed is false: an infeasible
maneuver has no linearization, and the closed loop is simulated only for a regular design
with bounded gains.  Each maneuver is followed to ``t_f + settle`` (default 2.5 s, the
paper's 8 s - 5.5 s).

:class:`AtlasResult` gives the CSV table, the JSON summary (counts and, per r_final, the
shortest duration that passes everything) and :func:`bbtool.plots.studies.figure_atlas`
the region map.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .errors import BBToolError, InfeasibleManeuverError, ParameterError, SingularDesignError
from .gain_bound import DEFAULT_MAX_GAIN, gain_peaks, validate_max_gain
from .parameters import Maneuver, PlantParameters
from .poles import DEFAULT_OBSERVER_POLES, PAPER_POLES
from .scenarios import CONTROLLERS, DEFAULT_OUTPUT_X0, DEFAULT_X0

__all__ = [
    "ATLAS_COLUMNS",
    "CRITERIA",
    "DEFAULT_R_FINAL",
    "DEFAULT_DURATION",
    "DEFAULT_SETTLE",
    "AtlasResult",
    "run_atlas",
]

#: The criteria of a maneuver, in the order they are decided.
CRITERIA = ("feasible", "design_regular", "controllable", "observable", "gains_bounded",
            "converged")

#: CSV columns of ``bbtool atlas``.
ATLAS_COLUMNS = ("r_final", "duration") + CRITERIA

#: Default grids (MIN, MAX, N): final positions [m] and durations t_f - t_i [s].
DEFAULT_R_FINAL = (0.1, 1.0, 10)
DEFAULT_DURATION = (0.5, 5.0, 10)

#: Time [s] simulated after t_f (the paper's figures: t_end - t_f = 8 - 5.5 s).
DEFAULT_SETTLE = 2.5

#: Deviations x(0) - x*(0) of the paper's scenarios (r_init = 0.8 m): Figure 4, Figs. 5-6.
_PAPER_R_INIT = 0.8
DEFAULT_DEVIATIONS = {
    "state": (DEFAULT_X0[0] - _PAPER_R_INIT, DEFAULT_X0[2]),
    "output": (DEFAULT_OUTPUT_X0[0] - _PAPER_R_INIT, DEFAULT_OUTPUT_X0[2]),
}


@dataclass
class AtlasResult:
    """The verdicts of an atlas; every criterion is a bool array of shape (n_r_final,
    n_duration)."""

    r_final: np.ndarray
    duration: np.ndarray
    verdicts: dict[str, np.ndarray]
    controller: str
    design: str
    max_gain: float
    maneuver: Maneuver = field(default_factory=Maneuver)
    elapsed: float = 0.0

    @property
    def passes(self) -> np.ndarray:
        """All criteria true."""
        return np.logical_and.reduce([self.verdicts[c] for c in CRITERIA])

    @property
    def first_failure(self) -> np.ndarray:
        """Index into :data:`CRITERIA` of the first failed criterion, len(CRITERIA) if none
        (controllable and observable count as one region)."""
        out = np.full(self.passes.shape, len(CRITERIA))
        for k in reversed(range(len(CRITERIA))):
            out = np.where(~self.verdicts[CRITERIA[k]], k, out)
        return np.where(out == CRITERIA.index("observable"), CRITERIA.index("controllable"), out)

    def table(self) -> dict[str, np.ndarray]:
        """CSV columns: one row per grid point, r_final outer, duration inner."""
        rf, du = np.meshgrid(self.r_final, self.duration, indexing="ij")
        columns = {"r_final": rf.ravel(), "duration": du.ravel()}
        columns.update({c: self.verdicts[c].ravel() for c in CRITERIA})
        return columns

    def csv_text(self) -> str:
        """The CSV of ``bbtool atlas``: header row, numbers with ``repr``, booleans as
        ``true``/``false``."""
        columns = self.table()
        lines = [",".join(columns)]
        for row in zip(*columns.values(), strict=True):
            lines.append(",".join(
                ("true" if v else "false") if isinstance(v, np.bool_ | bool) else repr(float(v))
                for v in row
            ))
        return "\n".join(lines) + "\n"

    def shortest_passing_duration(self) -> list[dict]:
        """Per r_final, the shortest duration of the grid that passes everything (or None)."""
        out = []
        for i, rf in enumerate(self.r_final):
            ok = np.nonzero(self.passes[i])[0]
            out.append({
                "r_final": float(rf),
                "shortest_duration": float(self.duration[ok[0]]) if ok.size else None,
            })
        return out

    def summary(self) -> dict:
        """The JSON of ``bbtool atlas``."""
        return {
            "controller": self.controller,
            "design": self.design,
            "max_gain": None if math.isinf(self.max_gain) else self.max_gain,  # null: no bound
            "r_init": self.maneuver.r_init,
            "grid": {"r_final": [float(v) for v in self.r_final],
                     "duration": [float(v) for v in self.duration]},
            "maneuvers": int(self.passes.size),
            "counts": {c: int(np.sum(self.verdicts[c])) for c in CRITERIA},
            "passes_all": int(np.sum(self.passes)),
            "shortest_passing_duration": self.shortest_passing_duration(),
        }


def _designs(nominal, controller, design, poles, observer_poles):
    """The gain schedules of the controller (no gain bound: that is its own column)."""
    from .feedback import StateFeedback
    from .observer import ObserverGains

    schedules = [StateFeedback(nominal, poles, design, max_gain=math.inf)]
    if controller == "output":
        schedules.append(ObserverGains(nominal, observer_poles, design, max_gain=math.inf))
    return schedules


def _bounded(schedules, max_gain: float) -> bool:
    return all(
        max(p.ratio for p in gain_peaks(s.schedule, s.gain_names)) <= max_gain
        for s in schedules
    )


def _converges(plant, maneuver, t_end, controller, design, poles, observer_poles) -> bool:
    from .scenarios import Scenario
    from .sweep import run_sweep

    scenario = Scenario(controller=controller, plant=plant, maneuver=maneuver, t_end=t_end,
                        poles=poles, observer_poles=observer_poles, design=design,
                        max_gain=math.inf)
    dr, dtheta = DEFAULT_DEVIATIONS[controller]
    return bool(run_sweep(scenario, [dr], [dtheta]).converged[0])


def evaluate_maneuver(plant, maneuver, *, controller="state", design="paper",
                      poles=PAPER_POLES, observer_poles=DEFAULT_OBSERVER_POLES,
                      max_gain=DEFAULT_MAX_GAIN, settle=DEFAULT_SETTLE) -> dict[str, bool]:
    """The six criteria of one maneuver (see the module docstring)."""
    from .ltv import BallBeamLTV
    from .planning import NominalTrajectory
    from .silverman import uniform_rank

    out = dict.fromkeys(CRITERIA, False)
    try:
        nominal = NominalTrajectory(plant, maneuver)
    except InfeasibleManeuverError:
        return out
    out["feasible"] = True
    t_end = maneuver.t_f + settle
    model = BallBeamLTV(nominal)
    out["controllable"] = uniform_rank(model, 0.0, t_end, "controllability").uniform
    out["observable"] = uniform_rank(model, 0.0, t_end, "observability").uniform
    try:
        schedules = _designs(nominal, controller, design, poles, observer_poles)
    except SingularDesignError:
        return out
    out["design_regular"] = True
    out["gains_bounded"] = _bounded(schedules, max_gain)
    if out["gains_bounded"]:
        out["converged"] = _converges(plant, maneuver, t_end, controller, design, poles,
                                      observer_poles)
    return out


def _check_axis(values, name: str, positive: bool) -> np.ndarray:
    values = np.atleast_1d(np.asarray(values, dtype=float))
    if values.ndim != 1 or values.size == 0 or not np.isfinite(values).all():
        raise ParameterError(f"{name}: the grid must be a non-empty list of finite numbers")
    if positive and np.any(values <= 0.0):
        raise ParameterError(f"{name}: durations must be positive [s], got {values.min():g}")
    return values


def run_atlas(
    plant: PlantParameters = PlantParameters(),
    maneuver: Maneuver = Maneuver(),
    r_final=None,
    duration=None,
    *,
    controller: str = "state",
    design: str = "paper",
    poles=PAPER_POLES,
    observer_poles=DEFAULT_OBSERVER_POLES,
    max_gain: float = DEFAULT_MAX_GAIN,
    settle: float = DEFAULT_SETTLE,
    progress: Callable[[float], None] | None = None,
) -> AtlasResult:
    """Evaluate the criteria on a grid of maneuvers ``r_init -> r_final`` in ``duration``.

    Parameters
    ----------
    plant : PlantParameters
    maneuver : Maneuver
        Gives r_init [m], t_i [s] and psi; its r_final and t_f are replaced by the grid's.
    r_final : sequence of float, optional
        Final positions [m] (default :data:`DEFAULT_R_FINAL`).
    duration : sequence of float, optional
        t_f - t_i [s], positive (default :data:`DEFAULT_DURATION`).
    controller : {'state', 'output'}
    design, poles, observer_poles
        As for :class:`bbtool.feedback.StateFeedback` and
        :class:`bbtool.observer.ObserverGains`.
    max_gain : float
        The gain bound (:mod:`bbtool.gain_bound`).
    settle : float
        Time simulated after t_f [s] (t_end = t_f + settle).
    progress : callable, optional
        Called with the fraction done after each maneuver.

    Returns
    -------
    AtlasResult

    Raises
    ------
    ParameterError
        Bad grids, controller, bound or settle time; a grid point that is not a maneuver
        (r_final = r_init, or r_final <= 0).
    """
    import time

    if controller not in CONTROLLERS:
        raise ParameterError(f"controller must be 'state' or 'output', got {controller!r}")
    max_gain = validate_max_gain(max_gain)
    if not (math.isfinite(settle) and settle > 0.0):
        raise ParameterError(f"settle must be a positive time [s], got {settle!r}")
    if r_final is None:
        r_final = np.linspace(*DEFAULT_R_FINAL[:2], DEFAULT_R_FINAL[2])
    if duration is None:
        duration = np.linspace(*DEFAULT_DURATION[:2], DEFAULT_DURATION[2])
    r_final = _check_axis(r_final, "r_final", positive=False)
    duration = _check_axis(duration, "duration", positive=True)
    begin = time.perf_counter()
    verdicts = {c: np.zeros((r_final.size, duration.size), dtype=bool) for c in CRITERIA}
    total, done = r_final.size * duration.size, 0
    for i, rf in enumerate(r_final):
        for j, T in enumerate(duration):
            try:
                mv = maneuver.replace(r_final=float(rf), t_f=maneuver.t_i + float(T))
            except BBToolError as exc:
                raise ParameterError(f"r_final {rf:g} m, duration {T:g} s: {exc}") from None
            row = evaluate_maneuver(plant, mv, controller=controller, design=design,
                                    poles=poles, observer_poles=observer_poles,
                                    max_gain=max_gain, settle=settle)
            for c in CRITERIA:
                verdicts[c][i, j] = row[c]
            done += 1
            if progress is not None:
                progress(done / total)
    return AtlasResult(r_final, duration, verdicts, controller, design, max_gain, maneuver,
                       time.perf_counter() - begin)
