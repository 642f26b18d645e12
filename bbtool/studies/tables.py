"""The experiments layer: every operation of the ``bbtool`` command line as a function.

Each function computes what one subcommand computes and returns a small frozen dataclass
holding the numbers: the CSV table (``table``), the JSON document of ``--json``
(``summary``), and what was needed on the way (nominal, responses, reports).  Its
:meth:`~Experiment.figures` draws the figures (``dict`` name -> matplotlib ``Figure``, from
:mod:`bbtool.plots`; bare Figures, no pyplot) and :meth:`~Experiment.to_files` writes the
tables as ``NAME.csv``, the figures as ``NAME.png`` and the summary as ``summary.json``
into a directory, all or nothing (:class:`bbtool.files.io.OutputSet`).  The command line is a
thin shell around these: it checks the options, calls the function, writes the outputs
and prints the summary, so ``bbtool plan --json`` prints ``plan_table(...).summary`` and
``bbtool plan --out F.csv`` writes ``plan_table(...).table``.

======================  =====================  ========================
function                subcommand             result
======================  =====================  ========================
:func:`plan_table`      ``bbtool plan``        :class:`PlanTable`
:func:`rank_table`      ``bbtool rank``        :class:`RankTable`
:func:`gains_table`     ``bbtool gains``       :class:`GainsTable`
:func:`simulate_table`  ``bbtool simulate``    :class:`SimulationTable`
:func:`reproduce`       ``bbtool reproduce``   :class:`Reproduction`
``run_sweep``           ``bbtool sweep``       :mod:`bbtool.studies.sweep`
``run_atlas``           ``bbtool atlas``       :mod:`bbtool.studies.atlas`
``compare_designs``     ``bbtool compare``     :mod:`bbtool.studies.compare`
``run_montecarlo``      ``bbtool montecarlo``  :mod:`bbtool.studies.montecarlo`
======================  =====================  ========================

The last four are defined in their own modules and re-exported here (loaded on first
use).  Only :func:`simulate_table` and :func:`reproduce` import python-control (they build
IO systems); ``plan``, ``rank`` and ``gains`` do not.

Times are in seconds, positions in m, angles in rad, torques in N m.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..base.errors import BBToolError, OutputError, ParameterError
from ..base.lazy import lazy_getattr
from ..base.parameters import DEFAULT_SAMPLES, DEFAULT_T_END, Maneuver, PlantParameters
from ..base.poles import DEFAULT_OBSERVER_POLES, PAPER_POLES
from ..base.validate import count, real_number
from ..files.io import OutputSet

if TYPE_CHECKING:  # re-exported on first use (module __getattr__): a light import
    from .atlas import run_atlas
    from .compare import compare_designs
    from .montecarlo import run_montecarlo
    from .sweep import run_sweep

__all__ = [
    "Experiment",
    "PlanTable",
    "RankTable",
    "GainsTable",
    "SimulationTable",
    "Reproduction",
    "plan_table",
    "rank_table",
    "gains_table",
    "simulate_table",
    "reproduce",
    "run_sweep",
    "run_atlas",
    "compare_designs",
    "run_montecarlo",
    "REPRODUCE_FILES",
    "sample_times",
    "ensure_finite",
    "plan_summary",
    "reference_summary",
    "rank_columns",
    "rank_verdicts",
    "rank_summary",
    "design_schedules",
    "gain_columns",
    "gain_ranges",
    "simulation_columns",
    "reproduce_summary",
    "exact_angle_over_horizon",
    "check_directory",
    "stage_figure",
]

#: The API functions of the newer subcommands, defined in their own modules: name -> module.
_REEXPORTS = {
    "run_sweep": "studies.sweep",
    "run_atlas": "studies.atlas",
    "compare_designs": "studies.compare",
    "run_montecarlo": "studies.montecarlo",
}


__getattr__ = lazy_getattr(__name__, globals(), _REEXPORTS)


# -- shared pieces ---------------------------------------------------------------------------
def sample_times(t_end: float, samples: int) -> np.ndarray:
    """The output grid: ``samples`` equally spaced times on [0, t_end] [s], both ends included.

    Parameters
    ----------
    t_end : float
        End of the horizon [s].
    samples : int
        Number of times (>= 2).

    Returns
    -------
    ndarray
        The times [s].
    """
    return np.linspace(0.0, float(t_end), int(samples))


def _grid(t_end: Any, samples: Any) -> np.ndarray:
    """:func:`sample_times` of validated arguments (ParameterError otherwise)."""
    t_end = real_number(t_end, "t_end")
    if not t_end > 0.0:
        raise ParameterError(f"t_end must be a positive time [s], got {t_end!r}")
    return sample_times(t_end, count(samples, "samples", 2))


def ensure_finite(columns: Mapping[str, Any], what: str) -> None:
    """Raise BBToolError if a column holds NaN or infinity (never write a silent NaN).

    Parameters
    ----------
    columns : mapping of str to array_like
        The table's columns.
    what : str
        The table's name, for the message.
    """
    t = np.asarray(columns.get("t", []))
    for name, values in columns.items():
        values = np.asarray(values, dtype=float)
        bad = ~np.isfinite(values)
        if bad.any():
            index = int(np.argmax(bad))
            when = f" at t = {t[index]:g} s" if t.shape == values.shape else ""
            raise BBToolError(
                f"{what}: {name} is not finite ({float(values[index])}){when}; the parameters "
                f"are outside the range that double precision can represent"
            )


def _nominal(plant, reference, exact: bool = False):
    """NominalTrajectory(plant, reference), the paper's values for None; with ``exact``
    the exact nominal of eq. (2) (:class:`bbtool.paper.exact_nominal.ExactNominal`)."""
    plant = PlantParameters() if plant is None else plant
    reference = Maneuver() if reference is None else reference
    if exact:
        from ..paper.exact_nominal import exact_nominal

        return exact_nominal(plant, reference)
    from ..paper.planning import NominalTrajectory

    return NominalTrajectory(plant, reference)


def exact_nominal_columns(nominal, t: np.ndarray, t_end: float):
    """Columns and summary keys of the exact nominal of eq. (2) for ``plan --exact``.

    Columns ``theta_exact_nominal`` [rad], ``theta_dot_exact_nominal`` [rad/s],
    ``tau_exact_nominal`` [N m] (:class:`bbtool.paper.exact_nominal.ExactNominal`, any
    reference); keys ``exact_nominal_theta_max_abs_diff`` (max |theta* - theta_a*|
    [rad]), ``exact_nominal_tau_min``, ``exact_nominal_tau_max`` [N m] and
    ``exact_nominal_residual_max`` (the largest residual of eq. (2) [N], checked densely)
    over the whole horizon [0, t_end].
    """
    from ..paper.exact_nominal import eq2_residuals, exact_nominal

    exact = exact_nominal(nominal.plant, nominal.reference)
    _, (theta, theta_dot, _), (tau, *_) = exact.derivatives(t, 2)
    dense = np.linspace(0.0, float(t_end), max(20001, t.size))
    _, (theta_d, *_), (tau_d, *_) = exact.derivatives(dense, 0)
    approximate = nominal.derivatives(dense, 0)[1][0]
    first, _ = eq2_residuals(exact, dense)
    columns = {
        "theta_exact_nominal": theta,
        "theta_dot_exact_nominal": theta_dot,
        "tau_exact_nominal": tau,
    }
    summary = {
        "exact_nominal_theta_max_abs_diff": float(np.max(np.abs(theta_d - approximate))),
        "exact_nominal_tau_min": float(min(np.min(tau_d), np.min(tau))),
        "exact_nominal_tau_max": float(max(np.max(tau_d), np.max(tau))),
        "exact_nominal_residual_max": float(np.max(np.abs(first))),
    }
    return columns, summary


def stage_figure(outputs: OutputSet, path: str | os.PathLike, fig: Any) -> None:
    """Stage ``fig`` in ``outputs`` (saved in bbtool's fixed style) and release it.

    Parameters
    ----------
    outputs : OutputSet
        Where the file is staged.
    path : str or os.PathLike
        The output file; its extension gives the format.
    fig : Figure
        The figure.
    """
    try:
        outputs.figure(path, fig)
    finally:
        pyplot = sys.modules.get("matplotlib.pyplot")
        if pyplot is not None:
            pyplot.close(fig)


def check_directory(path: str) -> None:
    """Fail early (OutputError) if ``path`` cannot become a writable directory; creates
    nothing.

    Parameters
    ----------
    path : str
        The output directory.
    """
    if os.path.exists(path) and not os.path.isdir(path):
        raise OutputError(f"cannot write to '{path}': it exists and is not a directory")
    probe = os.path.abspath(path)
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise OutputError(f"cannot create directory '{path}': '{probe}' is not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write to '{path}': permission denied ('{probe}')")


def _prepare_directory(path: str) -> list[str]:
    """Create ``path`` (and parents) unless it is a directory; OutputError if impossible
    (:func:`check_directory`).

    Returns the directories created, innermost first (for :func:`_remove_directories`).
    """
    check_directory(path)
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


def _span(t: np.ndarray) -> str:
    return f"{t.size} samples on [0, {t[-1]:g}] s"


class Experiment:
    """What every experiment result offers: tables, figures, a summary, files.

    Subclasses are frozen dataclasses with the fields ``table`` (the CSV columns of the
    subcommand, ``t`` first) and ``summary`` (its JSON document); they name their CSV
    table (:attr:`name`) and draw their figures in ``_drawers``.
    """

    #: Stem of the table's file name in :meth:`Experiment.to_files`.
    name: ClassVar[str] = "table"
    #: The figure that ``--plot`` of the subcommand saves.
    plot_name: ClassVar[str] = ""

    def _drawers(self) -> dict[str, Callable[[], Any]]:
        """name -> function drawing that figure (a matplotlib Figure)."""
        raise NotImplementedError

    def tables(self) -> dict[str, Mapping[str, np.ndarray]]:
        """name -> CSV columns (``t`` first) of every table of the experiment.

        Returns
        -------
        dict
            The tables, by name.
        """
        return {self.name: self.table}

    @property
    def figure_names(self) -> tuple[str, ...]:
        """The names of the figures :meth:`figure` draws."""
        return tuple(self._drawers())

    def figure(self, name: str | None = None):
        """Draw one figure (default: the one ``--plot`` saves); a matplotlib ``Figure``.

        Parameters
        ----------
        name : str, optional
            One of :attr:`~bbtool.studies.tables.Experiment.figure_names`.

        Returns
        -------
        Figure
            The figure.
        """
        drawers = self._drawers()
        name = self.plot_name if name is None else name
        if name not in drawers:
            raise ParameterError(
                f"no figure {name!r}; this experiment draws {', '.join(map(repr, drawers))}"
            )
        return drawers[name]()

    def figures(self) -> dict:
        """Every figure of the experiment: ``dict`` name -> matplotlib ``Figure``.

        Returns
        -------
        dict of str to Figure
            The figures, by name.
        """
        return {name: draw() for name, draw in self._drawers().items()}

    def file_names(self) -> tuple[str, ...]:
        """The files :meth:`Experiment.to_files` writes, in order; ``summary.json`` last.

        Returns
        -------
        tuple of str
            The file names.
        """
        tables, figures = self.tables(), self.figure_names
        names = []
        for stem in dict.fromkeys((*figures, *tables)):
            names += [f"{stem}.png"] * (stem in figures) + [f"{stem}.csv"] * (stem in tables)
        return (*names, "summary.json")

    def stage(self, outputs: OutputSet, directory: str | os.PathLike) -> list[str]:
        """Stage every file of :meth:`file_names` in ``directory`` into ``outputs``.

        The figures are drawn one at a time; ``summary.json`` is the set's completion
        marker (see :class:`bbtool.files.io.OutputSet`).  Returns the paths staged.

        Parameters
        ----------
        outputs : OutputSet
            Where the files are staged.
        directory : str or os.PathLike
            The output directory.

        Returns
        -------
        list of str
            The staged paths.
        """
        tables, drawers, paths = self.tables(), self._drawers(), []
        for name in self.file_names():
            path = os.path.join(os.fspath(directory), name)
            stem = name.rsplit(".", 1)[0]
            if name == "summary.json":
                outputs.json(path, self.summary, marker=True)
            elif name.endswith(".png"):
                stage_figure(outputs, path, drawers[stem]())
            else:
                outputs.csv(path, tables[stem])
            paths.append(path)
        return paths

    def to_files(self, directory: str | os.PathLike, *, outputs: OutputSet | None = None):
        """Write the tables (CSV), figures (PNG) and summary (JSON) into ``directory``.

        The directory is created if missing.  Every file is staged first and all are moved
        into place together (an existing ``summary.json`` is removed first and written
        last), so a failure leaves the directory as it was.  ``outputs``: the
        :class:`bbtool.files.io.OutputSet` to stage into (it may already hold other outputs);
        it is committed here.  Returns the list of paths written.

        Parameters
        ----------
        directory : str or os.PathLike
            The output directory.
        outputs : OutputSet, optional
            A set to stage into (default: a new one).

        Returns
        -------
        list of str
            The paths written.
        """
        if not isinstance(directory, str | os.PathLike):
            raise OutputError(
                f"directory must be a path (str or os.PathLike), got {type(directory).__name__}"
            )
        directory = os.fspath(directory)
        created = _prepare_directory(directory)
        outputs = OutputSet() if outputs is None else outputs
        try:
            with outputs:
                paths = self.stage(outputs, directory)
        except BaseException:
            _remove_directories(created)
            raise
        return paths


@dataclass(frozen=True, repr=False)
class _AlongNominal(Experiment):
    """An experiment on the samples of a nominal over [0, t_end] (plan, rank, gains)."""

    nominal: Any
    t_end: float
    table: dict = field(compare=False)
    summary: dict = field(compare=False)


# -- plan: eq. (5)-(7) and eq. (4) -----------------------------------------------------------
def plan_summary(table: Mapping[str, np.ndarray], nominal=None, t_end=None) -> dict[str, float]:
    """The extrema of ``bbtool plan --json``: over the whole horizon [0, t_end] from the
    trajectory (:func:`bbtool.base.extrema.planning_extrema`) when ``nominal`` is given, else of
    the table's samples.

    Parameters
    ----------
    table : mapping of str to ndarray
        The planning table (:meth:`bbtool.paper.planning.NominalTrajectory.table`).
    nominal : NominalTrajectory, optional
        The nominal, for the extrema over the whole horizon.
    t_end : float, optional
        End of the horizon [s] (with ``nominal``).

    Returns
    -------
    dict of str to float
        The extrema (SI units).
    """
    if nominal is not None:
        from ..base.extrema import planning_extrema

        summary = planning_extrema(nominal, float(t_end))
    else:
        summary = {
            "theta_ref_max_abs": float(np.max(np.abs(table["theta_ref"]))),
            "tau_ref_min": float(np.min(table["tau_ref"])),
            "tau_ref_max": float(np.max(table["tau_ref"])),
            "centripetal_force_max": float(np.max(table["centripetal_force"])),
        }
    return summary


def reference_summary(reference) -> dict[str, float]:
    """The reference-specific keys of ``plan --json``: ``duration``, ``paper_duration``
    [s] of a min-time move (with ``objective``, ``limits``, ``maxima``, ``active_limits``,
    ``continuity`` and ``solver``, see :func:`bbtool.paper.min_time.move_summary`), ``fit_error``
    [m] of a sampled reference.

    Parameters
    ----------
    reference : Reference
        The planned reference.

    Returns
    -------
    dict
        The keys (SI units; empty for a reference with none).
    """
    summary = {}
    if getattr(reference, "name", None) == "min-time":
        from ..paper.min_time import move_summary

        summary.update(move_summary(reference))
    if getattr(reference, "name", None) == "samples":
        summary["fit_error"] = float(reference.fit_error)
    return summary


def exact_angle_over_horizon(nominal, t: np.ndarray, t_end: float | None):
    """theta*(t) of eq. (4) [rad] at the samples ``t``, and max |theta* - theta_a*| [rad]
    over the whole horizon [0, t_end] (``None`` when ``t_end`` is ``None``).

    theta_a* (eq. (6)) is 0 outside the maneuver [t_i, t_f], and so is theta* before t_i;
    after t_f, |theta*| decreases to 0 (:mod:`bbtool.paper.exact`, release).  The largest
    difference therefore lies in [t_i, t_f] (t_f included): eq. (4) is solved once, at
    the samples and on :data:`bbtool.base.extrema.WINDOW_POINTS` points of that window, and the
    largest grid value is refined by :func:`bbtool.base.extrema.sampled_peak`.

    Parameters
    ----------
    nominal : NominalTrajectory
        A rest-to-rest nominal.
    t : ndarray
        The samples [s].
    t_end : float or None
        End of the horizon [s].

    Returns
    -------
    theta : ndarray
        theta*(t) [rad] at the samples.
    difference : float or None
        max |theta* - theta_a*| [rad] over [0, t_end].
    """
    from ..paper.exact import exact_angle
    from ..paper.references import rest_to_rest_maneuver

    maneuver = rest_to_rest_maneuver(nominal)  # refuses other references
    t = np.asarray(t, dtype=float)
    times = t.ravel()
    if t_end is not None:
        from ..base.extrema import WINDOW_POINTS

        lo, hi = max(maneuver.t_i, 0.0), min(maneuver.t_f, float(t_end))
        window = np.linspace(lo, hi, WINDOW_POINTS) if lo < hi else np.empty(0)
        times = np.union1d(times, window)
    theta = np.asarray(exact_angle(nominal.plant, maneuver, times), dtype=float)
    column = theta[np.searchsorted(times, t.ravel())].reshape(t.shape)
    if t_end is None:
        return column, None
    from ..base.extrema import sampled_peak

    difference = theta - nominal.table(times)["theta_ref"]
    return column, sampled_peak(times, difference)[0]


@dataclass(frozen=True, repr=False)
class PlanTable(_AlongNominal):
    """The nominal trajectory of ``bbtool plan`` (:func:`~bbtool.studies.tables.plan_table`).

    Attributes
    ----------
    nominal : NominalTrajectory
    t_end : float
        End of the horizon [0, t_end] [s].
    table : dict of str to ndarray
        The CSV columns ``t, r_ref, r_ref_dot, r_ref_ddot, theta_ref, theta_ref_dot,
        theta_ref_ddot, tau_ref, centripetal_force`` (+ ``theta_exact``).
    summary : dict
        What ``bbtool plan --json`` prints.
    """

    name: ClassVar[str] = "plan"

    @property
    def plot_name(self) -> str:
        """The figure ``--plot`` saves: Figure 3, or for a min-time move ``min_time``."""
        return self.figure_names[0]

    @property
    def exact(self) -> bool:
        """Whether the table holds ``theta_exact`` of eq. (4)."""
        return "theta_exact" in self.table

    def _drawers(self):
        if getattr(self.nominal.reference, "name", None) == "min-time":
            return {"min_time": self._min_time_figure}
        return {"figure3": self._figure_3}

    def _min_time_figure(self):
        """The planned move beside eq. (5) at its shortest duration under the same limits."""
        from ..base.parameters import Maneuver
        from ..paper.planning import NominalTrajectory
        from ..plots.min_time import figure_min_time

        move, plant = self.nominal.reference, self.nominal.plant
        paper = NominalTrajectory(plant, Maneuver(move.move.r_init, move.move.r_final,
                                                  move.t_i, move.t_i + move.paper_duration))
        tables = []
        for nominal, duration in ((self.nominal, move.duration), (paper, move.paper_duration)):
            t = np.linspace(move.t_i, move.t_i + duration, 4001)
            table = nominal.table(t)
            table["t"] = t - move.t_i
            tables.append(table)
        labels = (f"{move.objective} ({move.duration:.4g} s)",
                  f"eq. (5) ({move.paper_duration:.4g} s)")
        return figure_min_time(tables[0], tables[1], move.limits.given(), labels)

    def _figure_3(self):
        from ..paper.references import rest_to_rest_maneuver
        from ..plots.planning import figure_3

        maneuver, table = rest_to_rest_maneuver(self.nominal), self.table
        if not self.exact:  # Figure 3 draws theta_exact: eq. (4) as plan --exact solves it
            theta_exact, _ = exact_angle_over_horizon(self.nominal, table["t"], self.t_end)
            table = {**table, "theta_exact": theta_exact}
            ensure_finite(table, "plan")
        return figure_3(table, maneuver=maneuver)

    def __repr__(self) -> str:
        return (
            f"PlanTable(nominal=<{self.nominal.description}>, {_span(self.table['t'])}, "
            f"exact={self.exact}, theta_ref_max_abs={self.summary['theta_ref_max_abs']:.4g})"
        )


def plan_table(
    plant: PlantParameters | None = None,
    reference=None,
    *,
    t_end: float = DEFAULT_T_END,
    samples: int = DEFAULT_SAMPLES,
    exact: bool = False,
) -> PlanTable:
    """The nominal trajectory of section 3, eq. (5)-(7), sampled on [0, t_end]: ``bbtool plan``.

    Parameters
    ----------
    plant : PlantParameters, optional
        The paper's values by default.
    reference : Maneuver or Reference, optional
        The ball reference r*(t) (:mod:`bbtool.paper.references`); default the paper's maneuver.
    t_end : float
        End of the horizon [s].
    samples : int
        Number of equally spaced samples on [0, t_end], both ends included.
    exact : bool
        Also plan the exact nominal of eq. (2) for any reference (columns
        ``theta_exact_nominal``, ``theta_dot_exact_nominal``, ``tau_exact_nominal`` and the
        keys of ``exact_nominal_columns``) and, for the rest-to-rest move of eq. (5),
        eq. (4) as printed: column ``theta_exact`` [rad] and the summary key
        ``theta_exact_max_abs_diff``.

    Returns
    -------
    PlanTable
        ``table`` (the CSV of ``bbtool plan``), ``summary`` (its ``--json``: extrema over
        the whole horizon, whatever ``samples`` is), ``figure("figure3")``.

    Examples
    --------
    >>> plan = plan_table(samples=81, exact=True)
    >>> plan
    PlanTable(nominal=<r* 0.8 -> 0.3 m on [2, 5.5] s>, 81 samples on [0, 8] s, exact=True,
              theta_ref_max_abs=0.06464)
    >>> list(plan.table)[:3], round(plan.summary["tau_ref_max"], 3)
    (['t', 'r_ref', 'r_ref_dot'], 0.892)
    """
    nominal = _nominal(plant, reference)
    t = _grid(t_end, samples)
    table = nominal.table(t)
    summary = plan_summary(table, nominal, t_end)
    if exact:
        if nominal.maneuver is not None:  # eq. (4) as printed: the rest-to-rest move only
            table["theta_exact"], summary["theta_exact_max_abs_diff"] = (
                exact_angle_over_horizon(nominal, t, t_end)
            )
        columns, keys = exact_nominal_columns(nominal, t, t_end)
        table.update(columns)
        summary.update(keys)
    ensure_finite(table, "plan")
    summary.update(reference_summary(nominal.reference))
    return PlanTable(nominal, float(t_end), table, summary)


# -- rank: the Silverman-Meadows tests of section 4 --------------------------------------
def rank_columns(nominal, t: np.ndarray) -> tuple[dict[str, np.ndarray], Any, Any]:
    """(CSV columns of ``bbtool rank``, controllability report, observability report) of the
    Silverman-Meadows matrices of eq. (8) along a nominal, at the times ``t`` [s].

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal along which eq. (2) is linearized (eq. (8)).
    t : ndarray
        Times [s].

    Returns
    -------
    columns : dict of str to ndarray
        The CSV columns.
    ctrb, obsv : SilvermanMeadowsResult
        The controllability and observability reports.
    """
    from ..paper.ltv import BallBeamLTV, linearization_entries
    from ..paper.references import require_continuity
    from ..paper.silverman import controllability_report, observability_report

    require_continuity(nominal.reference, "the Silverman-Meadows rank test of eq. (8)")

    # extreme parameters can overflow A(t), b(t): say so in their terms, not the matrices'
    ensure_finite({"t": t, **linearization_entries(nominal, t)}, "rank: the linearization eq. (8)")
    model = BallBeamLTV(nominal)
    ctrb = controllability_report(model, t).report
    obsv = observability_report(model, t).report
    # Overflow inside the matrices shows as infinite determinants (and wrong ranks); a
    # condition number may be infinite only where the matrix is singular.
    ensure_finite(
        {"t": t, "ctrb_det": ctrb.det, "obsv_det": obsv.det},
        "rank: the Silverman-Meadows matrices",
    )
    columns = {
        "t": t,
        "ctrb_rank": ctrb.rank,
        "obsv_rank": obsv.rank,
        "ctrb_det": ctrb.det,
        "obsv_det": obsv.det,
        "ctrb_cond": ctrb.cond,
        "obsv_cond": obsv.cond,
    }
    return columns, ctrb, obsv


def rank_verdicts(nominal, t_end: float):
    """(controllability, observability) :class:`~bbtool.paper.silverman.UniformRankVerdict` on
    [0, t_end]: the verdicts of ``bbtool rank``, independent of any output grid.

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal along which eq. (2) is linearized (eq. (8)).
    t_end : float
        End of the horizon [s].

    Returns
    -------
    ctrb, obsv : UniformRankVerdict
        The verdicts.
    """
    from ..paper.ltv import BallBeamLTV
    from ..paper.silverman import uniform_rank

    model = BallBeamLTV(nominal)
    return tuple(
        uniform_rank(model, 0.0, t_end, kind) for kind in ("controllability", "observability")
    )


def verdict_curves(nominal, verdicts, t) -> tuple[np.ndarray, np.ndarray]:
    """The functions s(t) the (controllability, observability) verdicts scanned, at ``t``
    [s] (:func:`bbtool.paper.silverman.verdict_curve`): what ``rank.png`` draws."""
    from ..paper.ltv import BallBeamLTV
    from ..paper.silverman import verdict_curve

    model = BallBeamLTV(nominal)
    return tuple(verdict_curve(model, verdict, t) for verdict in verdicts)


def rank_summary(ctrb, obsv, ctrb_verdict, obsv_verdict) -> dict[str, Any]:
    """The JSON of ``bbtool rank``: verdicts from :func:`rank_verdicts`, the rest sampled.

    ``*_rank_min`` is the smallest sampled rank, and at most n - 1 when a rank loss was
    located between the samples.

    Parameters
    ----------
    ctrb, obsv : SilvermanMeadowsResult
        The sampled controllability and observability reports (:func:`rank_columns`).
    ctrb_verdict, obsv_verdict : UniformRankVerdict
        The verdicts (:func:`rank_verdicts`).

    Returns
    -------
    dict
        The JSON document.
    """
    def rank_min(report, verdict):
        return min(report.min_rank, report.n - (0 if verdict.uniform else 1))

    return {
        "controllable": ctrb_verdict.uniform,
        "observable": obsv_verdict.uniform,
        "ctrb_singular_times": list(ctrb_verdict.singular_times),
        "obsv_singular_times": list(obsv_verdict.singular_times),
        "ctrb_rank_min": rank_min(ctrb, ctrb_verdict),
        "obsv_rank_min": rank_min(obsv, obsv_verdict),
        "ctrb_det_min_abs": float(np.min(np.abs(ctrb.det))),
        "obsv_det_min_abs": float(np.min(np.abs(obsv.det))),
        "ctrb_cond_max": ctrb.max_cond,
        "obsv_cond_max": obsv.max_cond,
        "ctrb_margin": ctrb_verdict.margin,
        "obsv_margin": obsv_verdict.margin,
    }


@dataclass(frozen=True, repr=False)
class RankTable(_AlongNominal):
    """The Silverman-Meadows tests of ``bbtool rank`` (:func:`~bbtool.studies.tables.rank_table`).

    Attributes
    ----------
    nominal : NominalTrajectory
    t_end : float
        End of the horizon [s].
    table : dict of str to ndarray
        The CSV columns ``t, ctrb_rank, obsv_rank, ctrb_det, obsv_det, ctrb_cond, obsv_cond``.
    reports : tuple
        The sampled controllability and observability reports
        (:func:`bbtool.paper.silverman.controllability_report`).
    verdicts : tuple
        The (controllability, observability) verdicts on [0, t_end], whatever the samples.
    summary : dict
        What ``bbtool rank --json`` prints.
    """

    name: ClassVar[str] = "rank"
    plot_name: ClassVar[str] = "rank"

    reports: tuple = field(compare=False)
    verdicts: tuple = field(compare=False)

    def _drawers(self):
        return {"rank": self._figure_rank}

    def _figure_rank(self):
        from ..plots.closed_loop import figure_rank

        return figure_rank(
            self.table["t"], *self.reports, maneuver=self.nominal.reference,
            verdicts=self.verdicts, curves=verdict_curves(self.nominal, self.verdicts,
                                                          self.table["t"]),
        )

    def __repr__(self) -> str:
        s = self.summary
        return (
            f"RankTable(nominal=<{self.nominal.description}>, {_span(self.table['t'])}, "
            f"controllable={s['controllable']}, observable={s['observable']})"
        )


def rank_table(
    plant: PlantParameters | None = None,
    reference=None,
    *,
    t_end: float = DEFAULT_T_END,
    samples: int = 1000,
    exact: bool = False,
) -> RankTable:
    """Silverman-Meadows controllability and observability along the nominal: ``bbtool rank``.

    The matrices [b, (A - d/dt) b, ...] and [c; c A + c'; ...] of the linearization eq. (8)
    at ``samples`` times on [0, t_end] [s] (the table), and the verdicts over the whole
    horizon (located rank losses make them false, whatever ``samples`` is).

    Parameters
    ----------
    plant, reference, t_end, samples
        As in :func:`plan_table` (default 1000 samples).
    exact : bool
        Along the exact nominal of eq. (2) (:mod:`bbtool.paper.exact_nominal`) instead of the
        approximate one of eq. (6)-(7).

    Returns
    -------
    RankTable

    Examples
    --------
    >>> ranks = rank_table(samples=101)
    >>> ranks
    RankTable(nominal=<r* 0.8 -> 0.3 m on [2, 5.5] s>, 101 samples on [0, 8] s,
              controllable=True, observable=True)
    >>> int(ranks.table["ctrb_rank"].min()), ranks.summary["ctrb_singular_times"]
    (4, [])
    """
    nominal = _nominal(plant, reference, exact)
    t = _grid(t_end, samples)
    columns, ctrb, obsv = rank_columns(nominal, t)
    verdicts = rank_verdicts(nominal, float(t_end))
    summary = rank_summary(ctrb, obsv, *verdicts)
    return RankTable(
        nominal, float(t_end), columns, summary, reports=(ctrb, obsv), verdicts=verdicts
    )


# -- gains: k(t) of section 4.1, H(t) of section 4.2 ---------------------------------------
def design_schedules(
    nominal,
    poles,
    observer_poles,
    design: str,
    max_gain: float | None = None,
    lqr_weights=None,
    kalman_weights=None,
):
    """(StateFeedback, ObserverGains) of a design (GainBoundError above ``max_gain``, see
    :mod:`bbtool.design.gain_bound`; weights: ``design="lqr"`` only, None for defaults).

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal the gains follow.
    poles, observer_poles : sequence of complex
        Controller and observer poles [1/s].
    design : {"paper", "ltv", "lqr"}
        The design.
    max_gain : float, optional
        The gain bound.
    lqr_weights : LQRWeights, optional
        The TVLQR weights.
    kalman_weights : KalmanWeights, optional
        The Kalman-Bucy weights.

    Returns
    -------
    feedback : StateFeedback
        k(t).
    observer : ObserverGains
        H(t).
    """
    from ..design.feedback import StateFeedback
    from ..design.observer import ObserverGains

    return (
        StateFeedback(nominal, poles, design, max_gain, lqr_weights),
        ObserverGains(nominal, observer_poles, design, max_gain, kalman_weights),
    )


def gain_columns(nominal, t, *design, schedules=None) -> dict[str, np.ndarray]:
    """CSV columns of ``bbtool gains``: k1..k4, h1..h4 at ``t``.

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal the gains follow.
    t : ndarray
        Times [s].
    *design
        The arguments of :func:`design_schedules` after ``nominal``: poles,
        observer_poles, design, max_gain, lqr_weights, kalman_weights.
    schedules : tuple, optional
        :func:`design_schedules` of these arguments, when already built.

    Returns
    -------
    dict of str to ndarray
        The columns (SI units, :data:`bbtool.design.gain_bound.GAIN_UNITS`).
    """
    feedback, observer = schedules or design_schedules(nominal, *design)
    k, h = feedback.gains(t), observer.gains(t)
    columns = {"t": t}
    columns.update({f"k{i + 1}": k[:, i] for i in range(4)})
    columns.update({f"h{i + 1}": h[:, i] for i in range(4)})
    return columns


def gain_ranges(schedules, nominal, t_end: float) -> dict:
    """[min, max] of every gain over the whole horizon [0, t_end], from the gains themselves
    (:func:`bbtool.base.extrema.signal_range`: they move only where the nominal moves).

    Parameters
    ----------
    schedules : tuple
        (StateFeedback, ObserverGains), :func:`design_schedules`.
    nominal : NominalTrajectory
        The nominal the gains follow.
    t_end : float
        End of the horizon [s].

    Returns
    -------
    dict
        [min, max] by gain name.
    """
    from ..base.extrema import signal_range

    window = nominal.moving_window(0.0, t_end)
    ranges = {}
    for letter, gains in zip("kh", schedules, strict=True):
        for i in range(4):
            extremes = signal_range(
                lambda t, g=gains, i=i: g.gains(np.asarray(t, dtype=float))[:, i], t_end, window
            )
            ranges[f"{letter}{i + 1}"] = [extremes["min"][0], extremes["max"][0]]
    return ranges


@dataclass(frozen=True, repr=False)
class GainsTable(_AlongNominal):
    """The gains of ``bbtool gains`` (:func:`~bbtool.studies.tables.gains_table`).

    Attributes
    ----------
    nominal : NominalTrajectory
    t_end : float
        End of the horizon [s].
    schedules : tuple
        The :class:`~bbtool.design.feedback.StateFeedback` and
        :class:`~bbtool.design.observer.ObserverGains` of the design.
    table : dict of str to ndarray
        The CSV columns ``t, k1, k2, k3, k4, h1, h2, h3, h4``.
    summary : dict
        What ``bbtool gains --json`` prints: ``design`` and ``ranges`` (name -> [min, max]
        over the whole horizon, whatever the samples).
    """

    name: ClassVar[str] = "gains"
    plot_name: ClassVar[str] = "gains"

    schedules: tuple = field(compare=False)

    @property
    def design(self) -> str:
        """The gain design: ``paper``, ``ltv`` or ``lqr``."""
        return self.summary["design"]

    def _drawers(self):
        return {"gains": self._figure_gains}

    def _figure_gains(self):
        from ..plots.closed_loop import figure_gains

        return figure_gains(self.table, design=self.design, maneuver=self.nominal.reference)

    def __repr__(self) -> str:
        return (
            f"GainsTable(design={self.design!r}, nominal=<{self.nominal.description}>, "
            f"{_span(self.table['t'])})"
        )


def gains_table(
    plant: PlantParameters | None = None,
    reference=None,
    *,
    poles: Sequence[complex] = PAPER_POLES,
    observer_poles: Sequence[complex] = DEFAULT_OBSERVER_POLES,
    design: str = "paper",
    max_gain: float | None = None,
    lqr_weights=None,
    kalman_weights=None,
    t_end: float = DEFAULT_T_END,
    samples: int = DEFAULT_SAMPLES,
    exact: bool = False,
) -> GainsTable:
    """The time-varying gains k(t) (section 4.1) and H(t) (section 4.2): ``bbtool gains``.

    Parameters
    ----------
    plant, reference, t_end, samples
        As in :func:`plan_table`.
    poles, observer_poles : sequence of complex
        Closed-loop and observer poles [1/s] (not for ``design="lqr"``).
    design : {"paper", "ltv", "lqr"}
        The paper's frozen-time closed forms, exact LTV pole placement, or TVLQR and
        Kalman-Bucy.
    max_gain : float, optional
        Refuse a design whose gains peak above this ratio of their values at rest
        (:mod:`bbtool.design.gain_bound`; None: the default bound).
    lqr_weights : LQRWeights, optional
        The TVLQR weights (``design="lqr"``; None: the defaults).
    kalman_weights : KalmanWeights, optional
        The Kalman-Bucy weights (``design="lqr"``; None: the defaults).
    exact : bool
        Along the exact nominal of eq. (2) (:mod:`bbtool.paper.exact_nominal`).

    Returns
    -------
    GainsTable

    Examples
    --------
    >>> gains = gains_table(samples=81)
    >>> gains
    GainsTable(design='paper', nominal=<r* 0.8 -> 0.3 m on [2, 5.5] s>, 81 samples on [0, 8] s)
    >>> list(gains.table) == ["t", "k1", "k2", "k3", "k4", "h1", "h2", "h3", "h4"]
    True
    """
    from ..base.poles import refuse_poles_of_lqr

    refuse_poles_of_lqr(design, poles, observer_poles)
    nominal = _nominal(plant, reference, exact)
    t = _grid(t_end, samples)
    schedules = design_schedules(
        nominal, poles, observer_poles, design, max_gain, lqr_weights, kalman_weights
    )
    columns = gain_columns(nominal, t, schedules=schedules)
    ensure_finite(columns, "gains")
    ranges = gain_ranges(schedules, nominal, float(t_end))
    summary = {"design": design, "ranges": ranges}
    return GainsTable(nominal, float(t_end), columns, summary, schedules=schedules)


# -- simulate: the closed loops of sections 4.1 and 4.2 -----------------------------------
def simulation_columns(resp) -> dict[str, np.ndarray]:
    """CSV columns of ``bbtool simulate``: ``t`` and every output of the loop, in order.

    Parameters
    ----------
    resp : TimeResponseData
        A closed-loop run.

    Returns
    -------
    dict of str to ndarray
        The columns (SI units).
    """
    columns = {"t": np.asarray(resp.time, dtype=float)}
    columns.update({name: np.asarray(resp.outputs[name]) for name in resp.output_labels})
    return columns


@dataclass(frozen=True, repr=False)
class SimulationTable(Experiment):
    """One closed loop of ``bbtool simulate`` (:func:`~bbtool.studies.tables.simulate_table`).

    Attributes
    ----------
    scenario : Scenario
    response : control.TimeResponseData
        The run (``diverged``, ``diverged_at``, ``divergence`` as in
        :func:`bbtool.loops.diagram.simulate`).
    table : dict of str to ndarray
        The CSV columns ``t, r, r_dot, theta, theta_dot, tau, r_ref, ...`` (every output of
        the loop).
    summary : dict
        What ``bbtool simulate --json`` prints (:func:`bbtool.studies.scenarios.run_summary`, +
        ``sample_time``, + ``rig`` and ``saturated_fraction`` for a real rig).
    """

    name: ClassVar[str] = "simulate"

    scenario: Any
    response: Any = field(compare=False)
    table: dict = field(compare=False)
    summary: dict = field(compare=False)

    @property
    def plot_name(self) -> str:
        """The figure ``--plot`` saves: Figure 4 (state) or Figure 5 (output feedback)."""
        return self.figure_names[0]

    @property
    def converged(self) -> bool:
        """Whether the run converged (the settling-window criterion of
        :mod:`bbtool.base.convergence`)."""
        return bool(self.summary["converged"])

    def _drawers(self):
        from functools import partial

        from ..plots.closed_loop import figure_4, figure_5, figure_6

        draw = {"figure4": figure_4, "figure5": figure_5, "figure6": figure_6}
        names = ("figure4",) if self.scenario.controller == "state" else ("figure5", "figure6")
        return {
            name: partial(draw[name], self.response, scenario=self.scenario) for name in names
        }

    def __repr__(self) -> str:
        s = self.scenario
        return (
            f"SimulationTable(controller={s.controller!r}, design={s.design!r}, "
            f"{_span(self.table['t'])}, converged={self.converged}, "
            f"diverged={bool(self.response.diverged)})"
        )


def simulate_table(scenario=None, *, sample_time: float | None = None) -> SimulationTable:
    """Simulate one closed loop of section 4.1 or 4.2: ``bbtool simulate``.

    Parameters
    ----------
    scenario : Scenario, optional
        Plant, reference, controller, design, initial states, rig, integral action
        (:class:`bbtool.studies.scenarios.Scenario`); default the state-feedback loop of Figure 4.
    sample_time : float, optional
        A sampled-data controller (and observer) at this period [s]
        (:func:`bbtool.loops.sampled.simulate_sampled`); None: continuous.

    Returns
    -------
    SimulationTable
        ``response``, ``table`` (the CSV), ``summary`` (the ``--json``), ``figures()``
        (Figure 4, or Figures 5 and 6).

    Examples
    --------
    >>> from bbtool.studies.scenarios import Scenario
    >>> run = simulate_table(Scenario("state", samples=81))
    >>> run
    SimulationTable(controller='state', design='paper', 81 samples on [0, 8] s, converged=True,
                    diverged=False)
    >>> bool(abs(run.table["r"][-1] - 0.3) < 1e-3), run.figure_names
    (True, ('figure4',))
    """
    from .scenarios import Scenario, run_scenario, run_summary

    scenario = Scenario() if scenario is None else scenario
    if not isinstance(scenario, Scenario):
        raise ParameterError(f"scenario must be a bbtool Scenario, got {scenario!r}")
    if sample_time is None:
        resp = run_scenario(scenario)
    else:
        from ..loops.sampled import simulate_sampled

        resp = simulate_sampled(scenario, sample_time)
    columns = simulation_columns(resp)
    ensure_finite(columns, "simulate")
    summary = run_summary(resp)
    if sample_time is not None:
        summary["sample_time"] = sample_time
    rig = scenario.rig
    if rig is not None and not rig.ideal:  # what was simulated, how often tau saturated
        from ..loops.rig import saturated_fraction

        summary["rig"] = rig.summary(scenario.plant)
        summary["saturated_fraction"] = saturated_fraction(resp.outputs["tau"], rig.tau_max)
    return SimulationTable(scenario, resp, columns, summary)


# -- reproduce: Figures 2-6 -------------------------------------------------------------------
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


def _pole_json(p) -> float | str:
    z = complex(p)
    if z.imag == 0:
        return float(z.real)
    from ..plots.closed_loop import format_pole

    return format_pole(z)


def _weights_json(state, output) -> dict:
    """The weights of design 'lqr' for summary.json (nothing for the other designs)."""
    if state.design != "lqr":
        return {}
    from ..design.lqr import KalmanWeights, LQRWeights

    lqr, kalman = state.lqr_weights or LQRWeights(), output.kalman_weights or KalmanWeights()
    return {
        "lqr_weights": {"q": list(lqr.q), "r": lqr.r},
        "kalman_weights": {"w": list(kalman.w), "v": kalman.v},
    }


def reproduce_summary(scenarios, nominal, planning, state_summary, output_summary, sm_summary):
    """The document ``summary.json`` of ``bbtool reproduce``.

    Parameters
    ----------
    scenarios : tuple of Scenario
        The state-feedback and output-feedback scenarios.
    nominal : NominalTrajectory
        Their nominal.
    planning : dict
        :func:`plan_summary` (and the exact angle's largest difference).
    state_summary, output_summary : dict
        :func:`bbtool.studies.scenarios.run_summary` of the two runs.
    sm_summary : dict
        :func:`rank_summary`.

    Returns
    -------
    dict
        The JSON document.
    """
    from dataclasses import asdict

    state, output = scenarios
    maneuver = asdict(nominal.maneuver or state.maneuver)
    xhat0 = output.observer_xhat0
    return {
        "scenario": {
            "plant": asdict(state.plant),
            "maneuver": {k: v for k, v in maneuver.items() if v is not None},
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


@dataclass(frozen=True, repr=False)
class Reproduction(Experiment):
    """Figures 2-6 of the paper, their data and ``summary.json``:
    :func:`~bbtool.studies.tables.reproduce`.

    Attributes
    ----------
    scenarios : tuple
        The state-feedback (Figure 4) and output-feedback (Figures 5-6) scenarios.
    nominal : NominalTrajectory
    responses : tuple
        The two runs (``control.TimeResponseData``).
    reports, verdicts : tuple
        The Silverman-Meadows reports and verdicts of :class:`RankTable`.
    data : dict
        File stem (``figure2`` .. ``figure6``, ``rank``, ``gains``) -> CSV columns.
    summary : dict
        The document ``summary.json``.
    """

    scenarios: tuple
    nominal: Any = field(compare=False)
    responses: tuple = field(compare=False)
    reports: tuple = field(compare=False)
    verdicts: tuple = field(compare=False)
    data: dict = field(compare=False)
    summary: dict = field(compare=False)

    def tables(self):
        return dict(self.data)

    def file_names(self) -> tuple[str, ...]:
        return tuple(REPRODUCE_FILES)

    @property
    def converged(self) -> tuple[bool, bool]:
        """Whether the state- and the output-feedback runs converged."""
        return tuple(bool(s["converged"]) for s in self.summaries)

    @property
    def summaries(self) -> tuple[dict, dict]:
        """The ``bbtool simulate --json`` summaries of the two runs."""
        return self.summary["state_feedback"], self.summary["output_feedback"]

    def _drawers(self):
        from ..plots.closed_loop import figure_4, figure_5, figure_6, figure_gains, figure_rank
        from ..plots.planning import figure_2, figure_3

        state, output = self.scenarios
        resp4, resp5 = self.responses
        maneuver = self.nominal.maneuver
        return {
            "figure2": lambda: figure_2(self.data["figure2"], maneuver=state.maneuver),
            "figure3": lambda: figure_3(self.data["figure3"], maneuver=state.maneuver),
            "figure4": lambda: figure_4(resp4, scenario=state),
            "figure5": lambda: figure_5(resp5, scenario=output),
            "figure6": lambda: figure_6(resp5, scenario=output),
            "rank": lambda: figure_rank(
                self.data["rank"]["t"], *self.reports, maneuver=maneuver,
                verdicts=self.verdicts,
                curves=verdict_curves(self.nominal, self.verdicts, self.data["rank"]["t"]),
            ),
            "gains": lambda: figure_gains(
                self.data["gains"], design=state.design, maneuver=maneuver
            ),
        }

    def __repr__(self) -> str:
        state, _ = self.scenarios
        return (
            f"Reproduction(design={state.design!r}, nominal=<{self.nominal.description}>, "
            f"{_span(self.data['rank']['t'])}, converged={self.converged})"
        )


def reproduce(state=None, output=None) -> Reproduction:
    """Figures 2-6 of the paper, their data and summary: ``bbtool reproduce``.

    Parameters
    ----------
    state : Scenario, optional
        The state-feedback loop of Figure 4 (controller ``"state"``); its plant, maneuver,
        reference, horizon, samples and design are those of every figure.  Default: the
        paper's (:class:`bbtool.studies.scenarios.Scenario`).
    output : Scenario, optional
        The output-feedback loop of Figures 5-6 (controller ``"output"``); default the
        same plant and maneuver as ``state`` with its defaults.

    Returns
    -------
    Reproduction
        ``data`` (the CSV of each figure), ``responses``, ``reports``, ``summary`` (the
        ``summary.json``), ``figures()`` and ``to_files(directory)`` (the files of
        :data:`REPRODUCE_FILES`).

    Examples
    --------
    >>> from bbtool.studies.scenarios import Scenario
    >>> figures = reproduce(Scenario("state", samples=81))
    >>> figures
    Reproduction(design='paper', nominal=<r* 0.8 -> 0.3 m on [2, 5.5] s>, 81 samples on [0, 8] s,
                 converged=(True, True))
    >>> figures.figure_names
    ('figure2', 'figure3', 'figure4', 'figure5', 'figure6', 'rank', 'gains')
    """
    from ..base.validate import instance_of
    from .scenarios import Scenario

    for name, given in (("state", state), ("output", output)):
        if given is not None:
            instance_of(given, name, Scenario, "a bbtool Scenario (or None for the paper's)")
    from dataclasses import replace

    from ..paper.references import rest_to_rest_maneuver
    from ..plots.closed_loop import estimation_errors
    from .scenarios import Scenario, run_scenario, run_summary

    state = Scenario("state") if state is None else state
    if output is None:
        output = replace(state, controller="output", x0=None, dx0=None, kalman_weights=None)
    for scenario, controller in ((state, "state"), (output, "output")):
        if not isinstance(scenario, Scenario) or scenario.controller != controller:
            raise ParameterError(
                f"reproduce needs a Scenario with controller {controller!r} for its "
                f"{controller}-feedback figures, got {scenario!r}"
            )
    # Everything is computed before anything is written.
    nominal = state.nominal()
    rest_to_rest_maneuver(nominal)  # Figures 2-3 need eq. (4)
    t = sample_times(state.t_end, state.samples)
    table = nominal.table(t)
    table["theta_exact"], exact_difference = exact_angle_over_horizon(nominal, t, state.t_end)
    resp4, resp5 = run_scenario(state), run_scenario(output)
    rank_data, ctrb, obsv = rank_columns(nominal, t)
    verdicts = rank_verdicts(nominal, state.t_end)
    data = {
        "figure2": {k: table[k] for k in ("t", "r_ref", "theta_exact")},
        "figure3": {k: table[k] for k in ("t", "theta_ref", "theta_exact", "centripetal_force")},
        "figure4": simulation_columns(resp4),
        "figure5": simulation_columns(resp5),
        "figure6": {"t": np.asarray(resp5.time, dtype=float), **estimation_errors(resp5)},
        "rank": rank_data,
        "gains": gain_columns(
            nominal, t, state.poles, output.observer_poles, state.design, state.max_gain,
            state.lqr_weights, output.kalman_weights,
        ),
    }
    for name, columns in data.items():
        if name != "rank":  # condition numbers may legitimately be infinite
            ensure_finite(columns, f"reproduce {name}.csv")
    summary = reproduce_summary(
        (state, output),
        nominal,
        {**plan_summary(table, nominal, state.t_end), "theta_exact_max_abs_diff": exact_difference},
        run_summary(resp4),
        run_summary(resp5),
        rank_summary(ctrb, obsv, *verdicts),
    )
    return Reproduction(
        (state, output), nominal, (resp4, resp5), (ctrb, obsv), verdicts, data, summary
    )
