"""Region-of-attraction studies: a grid of initial deviations, one closed-loop run each.

Every run starts the plant at x(0) = x*(0) + (dr, 0, dtheta, 0), a deviation from the
nominal initial state, and runs the closed loop of a :class:`bbtool.studies.scenarios.Scenario`
(state or output feedback) to t_end with the batch simulator :mod:`bbtool.sim.batch`.
For output feedback the observer starts on the nominal, x_hat(0) = x*(0), as in the
default scenario of Figures 5-6, unless a fixed initial estimation error
(e_r, e_theta) is given: then x_hat(0) = x(0) + (e_r, 0, e_theta, 0).

A run is classified by the criteria of single runs (:func:`bbtool.studies.scenarios.run_summary`):

* ``diverged`` (:mod:`bbtool.sim.divergence`): the ball left the beam (|r| reached the
  plant's beam half-length), |theta| reached pi/2, or the state became non-finite;
* ``converged`` (:func:`bbtool.base.convergence.window_ratios`): it did not diverge and all
  four tracking errors stayed within their tolerances (5 mm, 1 cm/s, 0.01 rad,
  0.02 rad/s) over the final settling window [t_end - 1 s, t_end], sampled every 5 ms
  and bounded between the samples on every step of the batch integrator;
* otherwise ``not converged``.

:func:`run_sweep` returns a :class:`SweepResult` (table, JSON summary) and
:func:`bbtool.plots.studies.figure_sweep` draws it as a heat map.
"""

from __future__ import annotations

import functools
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..base.convergence import (
    OUTCOMES,
    SETTLING_SPACING,
    SETTLING_WINDOW,
    TRACKING_TOLERANCE,
    batch_window_ratios,
    converged,
    settling_times,
)
from ..base.errors import ParameterError
from ..base.validate import instance_of, number_array, real_number
from .scenarios import Scenario

if TYPE_CHECKING:
    from .distributed import RunOptions

__all__ = [
    "OUTCOMES",
    "DEFAULT_GRIDS",
    "grid_axis",
    "SweepResult",
    "run_sweep",
    "sweep_task",
    "initial_conditions",
    "classify_runs",
    "SweepTask",
    "sweep_chunk",
    "ProgressBar",
]

#: Default (r0, theta0) grids of deviations [m], [rad] per controller: (min, max, n).
#: With the paper's maneuver (r*(0) = 0.8 m) and the default 1 m beam they keep the ball
#: on the beam at the start (r(0) from 0 to 0.95 m, and from 0.6 to 0.96 m).
DEFAULT_GRIDS = {
    "state": ((-0.8, 0.15, 20), (-1.2, 1.2, 41)),
    "output": ((-0.2, 0.16, 19), (-0.2, 0.2, 21)),
}



#: Most runs of one sweep (a 500 x 500 grid); at about a millisecond of computing per run
#: that is several minutes already.
MAX_RUNS = 250_000

#: Memory a run needs until its CSV row is written [bytes], a generous estimate: initial
#: states, results and the formatted CSV row of about 10 numbers.
BYTES_PER_RUN = 2048


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux MemAvailable), or None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_sweep_size(n_r0: int, n_theta0: int) -> None:
    """ParameterError, before anything is allocated, for a grid too large to run.

    The product of the axis sizes must be at most :data:`MAX_RUNS`, and the memory it
    needs (:data:`BYTES_PER_RUN` a run) must fit in the memory available.
    """
    runs = int(n_r0) * int(n_theta0)
    if runs > MAX_RUNS:
        raise ParameterError(
            f"a grid of {n_r0} x {n_theta0} = {runs} runs is too large: at most {MAX_RUNS} "
            "runs (e.g. 500 x 500) in one sweep"
        )
    need, free = runs * BYTES_PER_RUN, available_memory()
    if free is not None and need > free:
        raise ParameterError(
            f"a grid of {runs} runs needs about {need / 2**20:.0f} MiB of memory, more than the "
            f"{free / 2**20:.0f} MiB available; use a coarser grid"
        )

#: Longest horizon a sweep integrates to [s]: an explicit integrator needs steps of the
#: order of the closed loop's time constant even at rest, so a horizon of 1e6 s is
#: hours per batch; the runs of a sweep settle seconds after t_f.
MAX_T_END = 1.0e4


def grid_axis(lo: float, hi: float, n: int, name: str) -> np.ndarray:
    """``n`` equally spaced values on [lo, hi] (``n`` = 1 gives ``lo``, which must equal ``hi``).

    Parameters
    ----------
    lo, hi : float
        The axis' ends.
    n : int
        Number of values (>= 1).
    name : str
        The axis' name, for error messages.

    Returns
    -------
    ndarray, shape (n,)
        The values.
    """
    lo = real_number(lo, f"{name}: MIN", parameter=name)
    hi = real_number(hi, f"{name}: MAX", parameter=name)
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 1 <= n <= MAX_RUNS:
        raise ParameterError(f"{name}: N must be an integer from 1 to {MAX_RUNS}, got {n!r}")
    if hi < lo:
        raise ParameterError(f"{name}: MAX must not be below MIN, got MIN {lo:g} and MAX {hi:g}")
    if n == 1 and hi != lo:
        raise ParameterError(f"{name}: N = 1 needs MIN = MAX, got {lo:g} and {hi:g}")
    return np.linspace(lo, hi, int(n))


@dataclass
class SweepResult:
    """The runs of a sweep, one per grid point; grids are (n_theta0, n_r0) arrays.

    Attributes
    ----------
    scenario : Scenario
        The experiment (controller, plant, maneuver, poles, t_end); its own x0 is unused.
    r0, theta0 : ndarray
        The grid axes: deviations of r(0) [m] and theta(0) [rad] from x*(0).
    estimation_error : tuple or None
        (e_r [m], e_theta [rad]) for output feedback; None: the observer starts on x*(0).
    x0, xhat0 : ndarray, shape (B, 4)
        Initial plant states and observer estimates (xhat0 None for state feedback); run
        k has r0[k % n_r0], theta0[k // n_r0].
    t_end : float
        Classification time [s].
    outcome : ndarray of int, shape (B,)
        :data:`bbtool.base.convergence.OUTCOMES` codes.
    diverged_at : ndarray, shape (B,)
        Divergence time [s] (NaN when the run did not diverge).
    t_stop : ndarray, shape (B,)
        t_end, or the divergence time.
    r_error, theta_error : ndarray, shape (B,)
        r - r* [m] and theta - theta* [rad] at t_stop.
    window_ratio : ndarray, shape (B, 4)
        Largest |x - x*| over the settling window divided by its tolerance, for r, r_dot,
        theta, theta_dot (:func:`bbtool.base.convergence.window_ratios`; inf if diverged).
    nominal_x0 : ndarray, shape (4,)
        x*(0), the nominal initial state the deviations are taken from.
    r_limit : float or None
        The beam half-length [m] used as a divergence criterion.
    elapsed : float
        Wall-clock seconds of the simulations.
    """

    scenario: Scenario
    r0: np.ndarray
    theta0: np.ndarray
    estimation_error: tuple | None
    x0: np.ndarray
    xhat0: np.ndarray | None
    t_end: float
    outcome: np.ndarray
    diverged_at: np.ndarray
    t_stop: np.ndarray
    r_error: np.ndarray
    theta_error: np.ndarray
    window_ratio: np.ndarray | None = None
    nominal_x0: np.ndarray | None = None
    r_limit: float | None = None
    elapsed: float = 0.0

    def __repr__(self) -> str:
        counts = ", ".join(
            f"{name} {int(np.sum(self.outcome == code))}" for code, name in OUTCOMES.items()
        )
        return (
            f"SweepResult({self.scenario.controller} feedback, {self.theta0.size} x "
            f"{self.r0.size} grid (theta0 x r0), at t = {self.t_end:g} s: {counts})"
        )

    @property
    def shape(self) -> tuple[int, int]:
        """The grid's shape (n_theta0, n_r0)."""
        return (self.theta0.size, self.r0.size)

    @property
    def converged(self) -> np.ndarray:
        """Per run: converged (``outcome == 2``)."""
        return self.outcome == 2

    @property
    def diverged(self) -> np.ndarray:
        """Per run: diverged (``outcome == 0``)."""
        return self.outcome == 0

    def grid(self, values) -> np.ndarray:
        """Per-run values as a (n_theta0, n_r0) grid.

        Parameters
        ----------
        values : array_like, shape (n_theta0 * n_r0,)
            One value per run, in run order.

        Returns
        -------
        ndarray, shape (n_theta0, n_r0)
            The values on the grid (rows theta0, columns r0).
        """
        return np.asarray(values).reshape(self.shape)

    @property
    def normalized_error(self) -> np.ndarray:
        """Largest tracking error over the settling window relative to its tolerance, over
        the four state entries: <= 1 for a converged run (inf for a diverged one)."""
        if self.window_ratio is not None:
            return np.max(self.window_ratio, axis=-1)
        tol_r, tol_theta = TRACKING_TOLERANCE["r"], TRACKING_TOLERANCE["theta"]
        return np.maximum(np.abs(self.r_error) / tol_r, np.abs(self.theta_error) / tol_theta)

    def table(self) -> dict[str, np.ndarray]:
        """One column per quantity, one row per run; ``t`` is the time of the row's errors.

        Returns
        -------
        dict of str to ndarray
            The columns, in SI units.
        """
        r_dev = np.tile(self.r0, self.theta0.size)
        theta_dev = np.repeat(self.theta0, self.r0.size)
        columns = {
            "t": self.t_stop,
            "r0_deviation": r_dev,
            "theta0_deviation": theta_dev,
            "r0": self.x0[:, 0],
            "theta0": self.x0[:, 2],
        }
        if self.xhat0 is not None:
            columns["r_hat0"] = self.xhat0[:, 0]
            columns["theta_hat0"] = self.xhat0[:, 2]
        columns.update(converged=self.converged, diverged=self.diverged, r_error=self.r_error,
                       theta_error=self.theta_error)
        if self.window_ratio is not None:
            columns["window_error_ratio"] = self.normalized_error
        return columns

    def _axis_reach(self, name: str) -> dict[str, float | None]:
        """Along the grid line through the point nearest the nominal (the other deviation
        nearest 0): the most negative and most positive deviations reached from there
        through converged runs only (None when that point itself does not converge)."""
        conv = self.grid(self.converged)
        if name == "r0":
            values, line = self.r0, conv[int(np.argmin(np.abs(self.theta0))), :]
        else:
            values, line = self.theta0, conv[:, int(np.argmin(np.abs(self.r0)))]
        centre = int(np.argmin(np.abs(values)))
        if not line[centre]:
            return {"min": None, "max": None}
        lo = hi = centre
        while lo > 0 and line[lo - 1]:
            lo -= 1
        while hi + 1 < values.size and line[hi + 1]:
            hi += 1
        return {"min": float(values[lo]), "max": float(values[hi])}

    def summary(self) -> dict:
        """The ``bbtool sweep --json`` document.

        Returns
        -------
        dict
            The controller, the grid, the criterion and the counts of the outcomes
        (JSON-serializable).
        """
        conv = self.converged
        sc = self.scenario

        def largest(values):
            return float(np.max(np.abs(values[conv]))) if conv.any() else None

        def axis(values):
            return {"min": float(values[0]), "max": float(values[-1]), "n": int(values.size)}

        return {
            "controller": sc.controller,
            "grid": {"r0": axis(self.r0), "theta0": axis(self.theta0)},
            "estimation_error": (
                None if self.estimation_error is None else list(self.estimation_error)
            ),
            "observer_start": (
                None
                if sc.controller == "state"
                else ("nominal" if self.estimation_error is None else "x0 + estimation_error")
            ),
            "t_end": self.t_end,
            "criterion": {
                "r_tolerance": TRACKING_TOLERANCE["r"],
                "theta_tolerance": TRACKING_TOLERANCE["theta"],
                "tolerance": dict(TRACKING_TOLERANCE),
                "settling_window": SETTLING_WINDOW,
                "settling_spacing": SETTLING_SPACING,
                "theta_limit": math.pi / 2,
                "beam_length": self.r_limit,
                "r_limit": self.r_limit,
            },
            "runs": int(self.outcome.size),
            "converged": int(conv.sum()),
            "not_converged": int(np.sum(self.outcome == 1)),
            "diverged": int(self.diverged.sum()),
            "fraction_converged": float(conv.mean()),
            "largest_converged_deviation": {
                "r0": largest(np.tile(self.r0, self.theta0.size)),
                "theta0": largest(np.repeat(self.theta0, self.r0.size)),
            },
            "converged_reach_on_axis": {
                "r0": self._axis_reach("r0"),
                "theta0": self._axis_reach("theta0"),
            },
        }


class ProgressBar:
    """A one-line progress bar on a stream (stderr), shown only once a run is slow.

    Nothing is printed during the first ``delay`` seconds, so quick runs stay quiet;
    updates are at most every 0.25 s.  ``enabled=None`` (default) shows the bar only
    when the stream is a terminal: a bar redrawn with carriage returns is noise in a log
    or a pipe, and scripts reading stderr see nothing but errors.

    Parameters
    ----------
    label : str
        Printed before the bar.
    stream : file-like, optional
        Where the bar is drawn (default ``sys.stderr``).
    delay : float
        Seconds of silence before the bar first shows [s].
    width : int
        The bar's width in characters.
    enabled : bool, optional
        Draw the bar (None: only on a terminal).
    """

    def __init__(
        self,
        label: str,
        stream=None,
        delay: float = 2.0,
        width: int = 30,
        enabled: bool | None = None,
    ) -> None:
        self.label, self.stream, self.delay, self.width = label, stream or sys.stderr, delay, width
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.start = time.monotonic()
        self.last = -math.inf
        self.shown = False

    def __call__(self, fraction: float) -> None:
        now = time.monotonic()
        if not self.enabled or now - self.start < self.delay or now - self.last < 0.25:
            return
        self.last, self.shown = now, True
        fraction = min(max(fraction, 0.0), 1.0)
        done = int(round(self.width * fraction))
        bar = "#" * done + "." * (self.width - done)
        self.stream.write(
            f"\r{self.label} [{bar}] {100 * fraction:5.1f}%  {now - self.start:6.1f} s"
        )
        self.stream.flush()

    def close(self) -> None:
        """Finish the bar at 100 % and end its line (if it was shown)."""
        if self.shown:
            self.last = -math.inf
            self.delay = 0.0
            self(1.0)
            self.stream.write("\n")
            self.stream.flush()


def initial_conditions(scenario: Scenario, nominal, r0, theta0, estimation_error, runs=None):
    """x(0) (and x_hat(0)) of the grid runs ``runs`` (default all): run k starts at
    x*(0) + (r0[k % n_r0], 0, theta0[k // n_r0], 0).

    Parameters
    ----------
    scenario : Scenario
        The loop (state or output feedback).
    nominal : NominalTrajectory
        Its nominal.
    r0, theta0 : array_like
        The grid axes [m], [rad].
    estimation_error : array_like of 4 float or None
        x_hat(0) - x(0) (output feedback).
    runs : array_like of int, optional
        The runs (default all).

    Returns
    -------
    ndarray, shape (len(runs), nstates)
        The loop's initial states.
    """
    x_star = np.asarray(nominal.state(0.0), dtype=float)
    k = np.arange(r0.size * theta0.size) if runs is None else np.asarray(runs)
    dr = r0[k % r0.size]
    dtheta = theta0[k // r0.size]
    x0 = np.tile(x_star, (dr.size, 1))
    x0[:, 0] += dr
    x0[:, 2] += dtheta
    if scenario.controller == "state":
        return x0, None
    if estimation_error is None:
        return x0, np.tile(x_star, (dr.size, 1))
    xhat0 = x0.copy()
    xhat0[:, 0] += estimation_error[0]
    xhat0[:, 2] += estimation_error[1]
    return x0, xhat0


@dataclass(frozen=True)
class SweepTask:
    """Everything a sweep's runs depend on (picklable): the argument of :func:`sweep_chunk`.

    ``r0``, ``theta0`` are the grid axes [m], [rad] as tuples; run k has r0[k % n_r0],
    theta0[k // n_r0].

    Attributes
    ----------
    scenario : Scenario
        The loop and its design.
    r0 : tuple of float
        Offsets of the initial ball position from r*(0) [m].
    theta0 : tuple of float
        Offsets of the initial beam angle from theta*(0) [rad].
    estimation_error : tuple of 4 float, optional
        x_hat(0) - x(0) of output feedback (m, m/s, rad, rad/s).
    r_limit : float, optional
        Half-length of the beam [m] (default the plant's).
    """

    scenario: Scenario
    r0: tuple
    theta0: tuple
    estimation_error: tuple | None = None
    r_limit: float | None = None

    @property
    def runs(self) -> int:
        """Number of runs, n_r0 n_theta0."""
        return len(self.r0) * len(self.theta0)

    def study(self):
        """This sweep as a :class:`bbtool.studies.distributed.Study` of :func:`sweep_chunk`.

        Returns
        -------
        Study
            The study, for :func:`bbtool.studies.distributed.run_study`.
        """
        from .distributed import Study, describe

        return Study("sweep", self.runs, sweep_chunk, self, describe(self))


@functools.lru_cache(maxsize=4)
def _scenario_loop(scenario: Scenario):
    """The nominal and closed loop of a scenario, built once per process."""
    nominal = scenario.nominal()
    return nominal, scenario.loop(nominal)


def sweep_chunk(task: SweepTask, start: int, stop: int) -> dict[str, np.ndarray]:
    """The chunk function of a sweep: classify runs ``start`` to ``stop - 1`` (one batch).

    Each run's row depends on its own initial state only (bbtool.sim.batch integrates every
    member with its own step size), so any chunking gives the same bits.

    Parameters
    ----------
    task : SweepTask
        The sweep.
    start, stop : int
        The runs ``start`` to ``stop - 1``.

    Returns
    -------
    dict of str to ndarray
        The rows of those runs (:func:`classify_runs`).
    """
    from ..sim.batch import batch_initial_states

    nominal, loop = _scenario_loop(task.scenario)
    r0, theta0 = np.asarray(task.r0, dtype=float), np.asarray(task.theta0, dtype=float)
    x0, xhat0 = initial_conditions(
        task.scenario, nominal, r0, theta0, task.estimation_error, np.arange(start, stop)
    )
    X0 = batch_initial_states(loop, nominal, x0, xhat0)
    return classify_runs(loop, X0, classification_times(task.scenario.t_end), None, task.r_limit)


def run_sweep(
    scenario: Scenario,
    r0: Sequence[float],
    theta0: Sequence[float],
    *,
    estimation_error: tuple[float, float] | None = None,
    r_limit: float | None = None,
    options: RunOptions | None = None,
) -> SweepResult:
    """Simulate the scenario's closed loop from every grid point of initial deviations.

    Parameters
    ----------
    scenario : Scenario
        Controller, plant, maneuver, poles, design and t_end (``x0``/``xhat0`` unused).
    r0, theta0 : sequence of float
        Deviations of r(0) [m] and theta(0) [rad] from the nominal x*(0) (see
        :func:`grid_axis`); the runs are their Cartesian product.
    estimation_error : (float, float), optional
        Output feedback only: x_hat(0) - x(0) in r [m] and theta [rad] for every run.
        Default: the observer starts on the nominal, x_hat(0) = x*(0).
    r_limit : float, optional
        Beam half-length [m] (a run with |r| reaching it has diverged, as in
        :func:`bbtool.loops.diagram.simulate`); default the scenario plant's ``beam_length``.
    options : bbtool.studies.distributed.RunOptions, optional
        Chunks (default :data:`bbtool.studies.distributed.DEFAULT_CHUNK_SIZE` runs, one
        batch each), executor, checkpoint, resume and progress; the rows do not depend on
        them.

    Returns
    -------
    SweepResult
        One run per grid point (r0 outer, theta0 inner): ``outcome`` (0 diverged, 1 not
        converged, 2 converged), ``diverged_at`` [s], the final errors, ``table()`` (the
        CSV columns of ``bbtool sweep``) and ``summary()`` (what ``bbtool sweep --json``
        prints: the counts, ``fraction_converged``, the largest converged deviation).

    Raises
    ------
    ParameterError
        Bad grid, an estimation error for state feedback, or a grid point with
        |theta(0)| >= pi/2; a design that cannot be made (before any run).
    bbtool.studies.distributed.ChunkError, CheckpointError, ClusterError
        A chunk that raised (with its run indices), an unusable checkpoint, no cluster.

    Examples
    --------
    >>> from bbtool.studies.scenarios import Scenario
    >>> from bbtool.studies.sweep import run_sweep
    >>> result = run_sweep(Scenario(), r0=[-0.1, 0.0, 0.1], theta0=[-0.1, 0.1])
    >>> summary = result.summary()
    >>> summary["runs"], summary["converged"] + summary["not_converged"] + summary["diverged"]
    (6, 6)
    """
    from .distributed import _options, run_study

    options = _options(options)
    task = sweep_task(scenario, r0, theta0, estimation_error, r_limit)
    nominal, _ = _scenario_loop(scenario)  # the design is made (or refused) before any chunk
    r0, theta0 = np.asarray(task.r0, dtype=float), np.asarray(task.theta0, dtype=float)
    x0, xhat0 = initial_conditions(scenario, nominal, r0, theta0, task.estimation_error)
    begin = time.perf_counter()
    columns = run_study(task.study(), options)
    return SweepResult(
        scenario=scenario,
        r0=r0,
        theta0=theta0,
        estimation_error=task.estimation_error,
        x0=x0,
        xhat0=xhat0,
        t_end=float(scenario.t_end),
        nominal_x0=np.asarray(nominal.state(0.0), dtype=float),
        r_limit=task.r_limit,
        elapsed=time.perf_counter() - begin,
        **columns,
    )


def sweep_task(scenario: Scenario, r0, theta0, estimation_error=None, r_limit=None) -> SweepTask:
    """The checked :class:`SweepTask` of :func:`run_sweep`'s arguments (ParameterError for
    a bad grid, estimation error or horizon).

    Parameters
    ----------
    scenario : Scenario
        The loop and its design.
    r0, theta0 : array_like
        The grid axes [m], [rad].
    estimation_error : array_like of 4 float, optional
        x_hat(0) - x(0) of output feedback.
    r_limit : float, optional
        Half-length of the beam [m].

    Returns
    -------
    SweepTask
        The checked task.
    """
    instance_of(scenario, "scenario", Scenario, "a bbtool Scenario")
    extras = [what for what, present in (
        ("integral action", scenario.integral_action),
        ("the rig's firmware", scenario.firmware),
        ("a rig (mismatch, saturation, noise or disturbance)",
         scenario.rig is not None and not scenario.rig.ideal),
    ) if present]  # fmt: skip
    if extras:
        raise ParameterError(
            f"scenario: a sweep runs the ideal loop of section 4 (state or output feedback) "
            f"from a grid of initial states; this one has {' and '.join(extras)}: study it "
            f"with run_montecarlo or compare_designs, or sweep Scenario(rig=None)",
            parameter="scenario",
        )
    if not scenario.t_end <= MAX_T_END:
        raise ParameterError(
            f"t_end: a sweep integrates every run to t_end, which must be at most "
            f"{MAX_T_END:g} s; got {scenario.t_end:g} s"
        )
    r0 = number_array(r0, "r0: the grid", parameter="r0")
    theta0 = number_array(theta0, "theta0: the grid", parameter="theta0")
    check_sweep_size(r0.size, theta0.size)
    if estimation_error is not None:
        estimation_error = _estimation_error(scenario, estimation_error)
    _check_angles(scenario, theta0, estimation_error)
    if r_limit is None:
        r_limit = scenario.plant.beam_length
    return SweepTask(
        scenario, tuple(r0.tolist()), tuple(theta0.tolist()), estimation_error, r_limit
    )


def _estimation_error(scenario: Scenario, estimation_error) -> tuple[float, float]:
    if scenario.controller != "output":
        raise ParameterError(
            "an initial estimation error needs the output-feedback controller "
            "(controller output)", parameter="controller"
        )
    what = "estimation_error (e_r [m], e_theta [rad])"
    values = number_array(estimation_error, what, parameter="estimation_error")
    if values.size != 2:
        raise ParameterError(f"estimation_error must be two finite numbers (e_r [m], e_theta "
                             f"[rad]), got {estimation_error!r}", parameter="estimation_error")
    return tuple(values.tolist())


def _check_angles(scenario: Scenario, theta0: np.ndarray, estimation_error) -> None:
    """Every grid point (and its observer's estimate) must start with |theta(0)| < pi/2."""
    x_star = np.asarray(scenario.nominal().state(0.0), dtype=float)
    angles = {"theta0": x_star[2] + theta0}
    if estimation_error is not None:
        angles["theta0 + e_theta (the observer's initial estimate)"] = (
            x_star[2] + theta0 + estimation_error[1]
        )
    for name, values in angles.items():
        if np.any(np.abs(values) >= math.pi / 2):
            raise ParameterError(
                f"{name}: the grid must keep |theta(0)| below pi/2 rad (theta*(0) = "
                f"{x_star[2]:g} rad); got deviations from {theta0.min():g} to {theta0.max():g}"
            )


def classification_times(t_end: float) -> np.ndarray:
    """The sample times [s] of a batch run that is classified: 0 and the settling window
    of the convergence criterion (:func:`bbtool.base.convergence.settling_times`)."""
    t_end = float(t_end)
    return np.unique(np.concatenate([[0.0], settling_times(0.0, t_end)]))


def classify_runs(loop, X0, timepts, progress, r_limit=None) -> dict[str, np.ndarray]:
    """Simulate a batch from the initial states ``X0`` (B, nstates) and classify each run
    by the criterion of :func:`bbtool.studies.scenarios.run_summary`: outcome 0 diverged, 1 not
    converged, 2 converged; the divergence and stop times [s], the final errors in r [m]
    and theta [rad] and the settling-window ratios (B, 4).

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop.
    X0 : ndarray, shape (B, nstates)
        Initial states.
    timepts : ndarray
        Evaluation times [s].
    progress : callable or None
        ``progress(fraction)``, called as the batch advances.
    r_limit : float, optional
        Half-length of the beam [m] (default the loop's).

    Returns
    -------
    dict of str to ndarray
        One entry per quantity, one row per run.
    """
    from ..sim.batch import simulate_batch

    res = simulate_batch(loop, timepts, X0, progress=progress, beam_length=r_limit)
    er = res.final_output("r") - res.final_output("r_ref")
    eth = res.final_output("theta") - res.final_output("theta_ref")
    ratios = batch_window_ratios(res)  # (B, 4)
    return {
        "outcome": np.where(res.diverged, 0, np.where(converged(ratios, res.diverged), 2, 1)),
        "diverged_at": res.diverged_at,
        "t_stop": res.final_time,
        "r_error": er,
        "theta_error": eth,
        "window_ratio": ratios,
    }
