"""The maneuver atlas: which rest-to-rest maneuvers the paper's method can do.

For a grid of maneuvers from a common r_init and t_i -- final positions r_final [m] and
durations T = t_f - t_i [s] -- :func:`run_atlas` answers, in order, for each maneuver:

1. ``feasible``: the approximate planning of eq. (6) is defined, |(1 + J_B/(m R^2))
   r*''/g| < 1, and the reference stays on the beam, |r*| < L (the plant's
   ``beam_length``; :class:`bbtool.paper.planning.NominalTrajectory`);
2. ``design_regular``: the gain design (state feedback, and the observer for
   ``controller='output'``) divides by nothing that vanishes along the nominal
   (:class:`bbtool.design.feedback.StateFeedback`, :class:`bbtool.design.observer.ObserverGains`);
3. ``controllable``, ``observable``: the linearization eq. (8) is uniformly controllable
   and observable on [0, t_end] (:func:`bbtool.paper.silverman.uniform_rank`, the verdict of
   ``bbtool rank``);
4. ``gains_bounded``: no gain peaks above ``max_gain`` times its value at rest
   (:mod:`bbtool.design.gain_bound`);
5. ``converged``: the closed loop, started at the default deviation of the paper's
   scenarios from the maneuver's own nominal, x(0) = x*(0) + (0.1 m, 0, 0.1 rad, 0) for
   state feedback (Figure 4) and (0.05 m, 0, 0.05 rad, 0) with the observer on the
   nominal for output feedback (Figures 5-6), is classified converged by the
   region-of-attraction machinery (:func:`bbtool.studies.sweep.run_sweep`, batch-integrated).

A column that cannot be evaluated because an earlier one failed is false: an infeasible
maneuver has no linearization, and the closed loop is simulated only for a regular design
with bounded gains.  Each maneuver is followed to ``t_f + settle`` (default 2.5 s, the
paper's 8 s - 5.5 s).

Speed.  The grid runs in chunks on the backend of :mod:`bbtool.studies.distributed` (serially, or
on dask workers): :func:`atlas_chunk` decides criteria 1-4 maneuver by maneuver (both rank
verdicts from one lockstep scan, :func:`bbtool.paper.silverman.uniform_ranks`) and then
integrates the closed loops of all the chunk's maneuvers that get that far in one batch
(:func:`converged_runs`, :mod:`bbtool.loops.maneuvers`), each classified on its own
settling window and up to its own t_end.

:class:`AtlasResult` gives the CSV table, the JSON summary (counts and, per r_final, the
shortest duration that passes everything) and :func:`bbtool.plots.studies.figure_atlas`
the region map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..base.errors import BBToolError, InfeasibleManeuverError, ParameterError, SingularDesignError
from ..base.parameters import Maneuver, PlantParameters
from ..base.poles import DEFAULT_OBSERVER_POLES, PAPER_POLES
from ..base.validate import choice, number_array, real_number
from ..design.gain_bound import DEFAULT_MAX_GAIN, gain_peaks, validate_max_gain
from .scenarios import CONTROLLERS, DEFAULT_OUTPUT_X0, DEFAULT_X0

if TYPE_CHECKING:
    from .distributed import RunOptions

__all__ = [
    "ATLAS_COLUMNS",
    "CRITERIA",
    "DEFAULT_R_FINAL",
    "DEFAULT_DURATION",
    "DEFAULT_SETTLE",
    "AtlasResult",
    "AtlasTask",
    "atlas_chunk",
    "converged_runs",
    "run_atlas",
]

#: The criteria of a maneuver, in the order they are decided.
CRITERIA = ("feasible", "design_regular", "controllable", "observable", "gains_bounded",
            "converged")

#: CSV columns of ``bbtool atlas``.
ATLAS_COLUMNS = ("r_final", "duration") + CRITERIA

#: Default grid (MIN, MAX, N) of the final positions [m].
DEFAULT_R_FINAL = (0.1, 1.0, 10)
#: Default grid (MIN, MAX, N) of the durations t_f - t_i [s].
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
    n_duration).

    Attributes
    ----------
    r_final : ndarray
        The grid's final positions [m].
    duration : ndarray
        The grid's durations t_f - t_i [s].
    verdicts : dict of str to ndarray of bool
        One array (n_r_final, n_duration) per criterion of :data:`CRITERIA`.
    controller : {"state", "output"}
        The controller of the closed loops.
    design : {"paper", "ltv", "lqr"}
        The gain design.
    max_gain : float
        The gain bound (:mod:`bbtool.design.gain_bound`).
    maneuver : Maneuver
        The maneuver the grid varies (its r_init, t_i and smoothness).
    elapsed : float
        Wall time of the atlas [s].
    """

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
        """CSV columns: one row per grid point, r_final outer, duration inner.

        Returns
        -------
        dict of str to ndarray
            The columns :data:`ATLAS_COLUMNS`.
        """
        rf, du = np.meshgrid(self.r_final, self.duration, indexing="ij")
        columns = {"r_final": rf.ravel(), "duration": du.ravel()}
        columns.update({c: self.verdicts[c].ravel() for c in CRITERIA})
        return columns

    def csv_text(self) -> str:
        """The CSV of ``bbtool atlas``: header row, numbers with ``repr``, booleans as
        ``true``/``false``.

        Returns
        -------
        str
            The CSV (columns :data:`ATLAS_COLUMNS`).
        """
        columns = self.table()
        lines = [",".join(columns)]
        for row in zip(*columns.values(), strict=True):
            lines.append(",".join(
                ("true" if v else "false") if isinstance(v, np.bool_ | bool) else repr(float(v))
                for v in row
            ))
        return "\n".join(lines) + "\n"

    def shortest_passing_duration(self) -> list[dict]:
        """Per r_final, the shortest duration of the grid that passes everything (or None).

        Returns
        -------
        list of dict
            ``{"r_final": [m], "shortest_duration": [s] or None}`` per final position.
        """
        out = []
        for i, rf in enumerate(self.r_final):
            ok = np.nonzero(self.passes[i])[0]
            out.append({
                "r_final": float(rf),
                "shortest_duration": float(self.duration[ok[0]]) if ok.size else None,
            })
        return out

    def summary(self) -> dict:
        """The JSON of ``bbtool atlas``.

        Returns
        -------
        dict
            The grid, the design and the counts per criterion (JSON-serializable).
        """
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
    from ..design.feedback import StateFeedback
    from ..design.observer import ObserverGains

    schedules = [StateFeedback(nominal, poles, design, max_gain=math.inf)]
    if controller == "output":
        schedules.append(ObserverGains(nominal, observer_poles, design, max_gain=math.inf))
    return schedules


def _check_design(controller: str, design: str, poles, observer_poles) -> None:
    """The design's name and poles, checked before any maneuver is evaluated."""
    from ..base.poles import characteristic_coefficients
    from ..design.gain_schedule import DESIGNS

    if design not in DESIGNS:
        raise ParameterError(f"design must be one of {', '.join(DESIGNS)}, got {design!r}")
    characteristic_coefficients(poles, what="controller poles")
    if controller == "output":
        characteristic_coefficients(observer_poles, what="observer poles")


def _initial_state(nominal, controller) -> np.ndarray:
    """x(0) = x*(0) + the default deviation of the paper's scenarios (Fig. 4, Figs. 5-6)."""
    dr, dtheta = DEFAULT_DEVIATIONS[controller]
    return np.asarray(nominal.state(0.0), dtype=float) + np.array([dr, 0.0, dtheta, 0.0])


def _static_criteria(task: AtlasTask, maneuver: Maneuver):
    """Criteria 1-4 of one maneuver, and the run of its closed loop if it is to be simulated.

    Returns ``(verdicts, run)``: ``run`` is a :class:`bbtool.loops.maneuvers.ManeuverRun`
    for a regular design with bounded gains, else None (``converged`` stays false).
    """
    from ..loops.maneuvers import ManeuverRun
    from ..paper.ltv import BallBeamLTV
    from ..paper.planning import NominalTrajectory
    from ..paper.silverman import uniform_ranks

    out = dict.fromkeys(CRITERIA, False)
    try:
        nominal = NominalTrajectory(task.plant, maneuver)
    except InfeasibleManeuverError:
        return out, None
    out["feasible"] = True
    verdicts = uniform_ranks(BallBeamLTV(nominal), 0.0, maneuver.t_f + task.settle)
    out["controllable"] = verdicts["controllability"].uniform
    out["observable"] = verdicts["observability"].uniform
    try:
        schedules = _designs(nominal, task.controller, task.design, task.poles,
                             task.observer_poles)
    except SingularDesignError:
        return out, None
    out["design_regular"] = True
    out["gains_bounded"] = all(
        max(p.ratio for p in gain_peaks(s.schedule, s.gain_names)) <= task.max_gain
        for s in schedules
    )
    if not out["gains_bounded"]:
        return out, None
    x0 = _initial_state(nominal, task.controller)
    observer = schedules[1] if task.controller == "output" else None
    return out, ManeuverRun(nominal, schedules[0], observer, tuple(x0.tolist()))


def _ends_and_stop(t_ends, t_stop) -> tuple[np.ndarray, float]:
    """The checked ``t_ends`` [s] (numbers by the rule of
    :func:`bbtool.base.validate.number_array`) and ``t_stop`` [s] (default their latest; not
    before it)."""
    t_ends = number_array(t_ends, "t_ends", parameter="t_ends")
    if t_stop is None:
        return t_ends, float(t_ends.max())
    t_stop = real_number(t_stop, "t_stop [s]", parameter="t_stop")
    if not t_stop >= t_ends.max():
        raise ParameterError(f"t_stop [s] must not come before the latest t_end "
                             f"({t_ends.max():g} s), got {t_stop:g}", parameter="t_stop")
    return t_ends, t_stop


def converged_runs(plant, runs, t_ends, t_stop=None) -> np.ndarray:
    """Whether each run's closed loop converges on [0, its t_end], in one batch.

    The runs are integrated together (:func:`~bbtool.loops.maneuvers.simulate_maneuvers`)
    to ``t_stop`` (default the latest t_end) and each is classified as a run to its own
    t_end would be (:func:`bbtool.studies.sweep.run_sweep`): not diverged by its t_end, and
    within tolerance over its own settling window against its own nominal, bounded between
    the samples on every step (the batch's ``window_peaks``,
    :func:`bbtool.base.convergence.window_ratios`), so the verdict does not depend on any
    sample spacing.  Every member takes its own steps to the common ``t_stop``, so its
    verdict does not depend on the other members of its batch.

    Parameters
    ----------
    plant : PlantParameters
        The plant of every run.
    runs : sequence of ManeuverRun
        One closed loop per maneuver (:class:`bbtool.loops.maneuvers.ManeuverRun`).
    t_ends : array_like
        Each run's end [s].
    t_stop : float, optional
        The end of the integration [s], not before the latest t_end.

    Returns
    -------
    ndarray of bool
        One verdict per run.
    """
    from ..base.convergence import converged, window_ratios
    from ..loops.maneuvers import simulate_maneuvers

    if not runs and np.size(t_ends) == 0:
        return np.zeros(0, dtype=bool)
    t_ends, t_stop = _ends_and_stop(t_ends, t_stop)
    if not runs:
        return np.zeros(0, dtype=bool)
    res = simulate_maneuvers(runs, plant, [0.0, t_stop], t_ends=t_ends)
    diverged = res.diverged & (res.diverged_at <= t_ends)
    return converged(window_ratios(res.window_peaks[:, :, None]), diverged)


@dataclass(frozen=True)
class AtlasTask:
    """Everything the atlas's rows depend on (picklable): the argument of :func:`atlas_chunk`.

    Row k is the maneuver ``r_final[k // len(duration)]`` in ``duration[k % len(duration)]``.

    Attributes
    ----------
    plant : PlantParameters
        The plant.
    maneuver : Maneuver
        The maneuver the grid varies.
    r_final : tuple of float
        Final positions [m].
    duration : tuple of float
        Durations t_f - t_i [s].
    controller : {"state", "output"}
        The controller.
    design : {"paper", "ltv", "lqr"}
        The gain design.
    poles, observer_poles : tuple of complex
        Closed-loop and observer poles [1/s].
    max_gain : float
        The gain bound.
    settle : float
        Time simulated after t_f [s].
    """

    plant: PlantParameters
    maneuver: Maneuver
    r_final: tuple
    duration: tuple
    controller: str = "state"
    design: str = "paper"
    poles: tuple = PAPER_POLES
    observer_poles: tuple = DEFAULT_OBSERVER_POLES
    max_gain: float = DEFAULT_MAX_GAIN
    settle: float = DEFAULT_SETTLE

    @property
    def runs(self) -> int:
        """Number of rows, n_r_final n_duration."""
        return len(self.r_final) * len(self.duration)

    def maneuver_at(self, k: int) -> Maneuver:
        """The maneuver of row k (ParameterError if the grid point is not one).

        Parameters
        ----------
        k : int
            The row.

        Returns
        -------
        Maneuver
            Its maneuver.
        """
        rf, T = self.r_final[k // len(self.duration)], self.duration[k % len(self.duration)]
        try:
            return self.maneuver.replace(r_final=float(rf), t_f=self.maneuver.t_i + float(T))
        except BBToolError as exc:
            raise ParameterError(f"r_final {rf:g} m, duration {T:g} s: {exc}") from None

    def study(self):
        """The atlas as a :class:`bbtool.studies.distributed.Study` of :func:`atlas_chunk`.

        Returns
        -------
        Study
            The study, for :func:`bbtool.studies.distributed.run_study`.
        """
        from .distributed import Study, describe

        return Study("atlas", self.runs, atlas_chunk, self, describe(self), ATLAS_CHUNK_SIZE)


def atlas_chunk(task: AtlasTask, start: int, stop: int) -> dict[str, np.ndarray]:
    """The chunk function of the atlas: the criteria of rows ``start`` to ``stop - 1``.

    Criteria 1-4 maneuver by maneuver, then one batch (:func:`converged_runs`) for the
    closed loops of all maneuvers of the chunk that get that far, integrated to the end of
    the grid's longest maneuver: a row does not depend on the chunk.

    Parameters
    ----------
    task : AtlasTask
        The atlas.
    start, stop : int
        The rows ``start`` to ``stop - 1``.

    Returns
    -------
    dict of str to ndarray
        One bool column per criterion.
    """
    rows = {c: np.zeros(stop - start, dtype=bool) for c in CRITERIA}
    runs, members, t_ends = [], [], []
    for k in range(start, stop):
        mv = task.maneuver_at(k)
        verdicts, run = _static_criteria(task, mv)
        for c in CRITERIA:
            rows[c][k - start] = verdicts[c]
        if run is not None:
            runs.append(run)
            members.append(k - start)
            t_ends.append(mv.t_f + task.settle)
    t_stop = max(task.maneuver.t_i + float(T) + task.settle for T in task.duration)
    rows["converged"][members] = converged_runs(task.plant, runs, t_ends, t_stop)
    return rows


#: Maneuvers per chunk of :func:`run_atlas` (a task of the backend; their closed loops are
#: integrated in one batch, :func:`converged_runs`).
ATLAS_CHUNK_SIZE = 256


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
    options: RunOptions | None = None,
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
        As for :class:`bbtool.design.feedback.StateFeedback` and
        :class:`bbtool.design.observer.ObserverGains`.
    max_gain : float
        The gain bound (:mod:`bbtool.design.gain_bound`).
    settle : float
        Time simulated after t_f [s] (t_end = t_f + settle).
    options : bbtool.studies.distributed.RunOptions, optional
        Chunks (default :data:`ATLAS_CHUNK_SIZE` maneuvers), executor, checkpoint, resume
        and progress; the verdicts do not depend on them (``RunOptions(executor=
        DaskExecutor(workers=2))`` uses both cores of a two-core machine).

    Returns
    -------
    AtlasResult

    Raises
    ------
    ParameterError
        Bad grids, controller, bound or settle time; a grid point that is not a maneuver
        (r_final = r_init, or r_final <= 0).


    Examples
    --------
    A move of 0.3 m (the paper's r_init = 0.8 m to 0.5 m) in 0.3 s is not feasible, in
    3.5 s it passes every criterion:

    >>> result = run_atlas(r_final=[0.5], duration=[0.3, 3.5])
    >>> result.verdicts["feasible"].tolist(), result.passes.tolist()
    ([[False, True]], [[False, True]])

    The planner refuses the short move as well (the arcsin argument of eq. (6) exceeds 1):

    >>> from bbtool.paper.planning import NominalTrajectory
    >>> NominalTrajectory(maneuver=Maneuver(r_final=0.5, t_f=2.3))
    Traceback (most recent call last):
    ...
    bbtool.base.errors.InfeasibleManeuverError: maneuver infeasible: ...
    """
    import time

    from .distributed import _options, run_study

    options = _options(options)
    choice(controller, "controller", CONTROLLERS)
    max_gain = validate_max_gain(max_gain)
    _check_design(controller, design, poles, observer_poles)
    settle = real_number(settle, "settle [s]", positive=True, parameter="settle")
    if not abs(maneuver.r_init) < plant.beam_length:  # as simulate, plan, montecarlo do
        raise InfeasibleManeuverError(
            f"every maneuver of the atlas starts off the beam: r_init = {maneuver.r_init:g} m, "
            f"but the ball is on the beam only while |r| is below its half-length L = "
            f"{plant.beam_length:g} m (beam_length)", parameter="beam_length",
        )
    r_final, duration = (
        number_array(np.linspace(*default) if values is None else values, f"{name}: the grid",
                     parameter=name)
        for name, values, default in (("r_final", r_final, DEFAULT_R_FINAL),
                                      ("duration", duration, DEFAULT_DURATION))
    )
    if np.any(duration <= 0.0):
        raise ParameterError(f"duration: durations must be positive [s], got {duration.min():g}")
    task = AtlasTask(plant, maneuver, tuple(r_final.tolist()), tuple(duration.tolist()),
                     controller, design, tuple(poles), tuple(observer_poles), max_gain,
                     float(settle))
    for k in range(task.runs):
        task.maneuver_at(k)  # every grid point must be a maneuver: say so before any work
    begin = time.perf_counter()

    columns = run_study(task.study(), options)
    shape = (r_final.size, duration.size)
    verdicts = {c: np.asarray(columns[c], dtype=bool).reshape(shape) for c in CRITERIA}
    return AtlasResult(r_final, duration, verdicts, controller, design, max_gain, maneuver,
                       time.perf_counter() - begin)
