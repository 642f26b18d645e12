"""Monte Carlo studies: the closed loop on many rigs drawn at random around the actual plant.

Each run ``i`` of a study simulates the scenario's closed loop (state or output
feedback, any design) on a plant whose parameters are drawn uniformly within the
spreads given (``m=10%`` is m_actual (1 + U(-0.1, 0.1)); ``m=0.005`` is m_actual +
U(-0.005, 0.005) kg), with the rig's saturation, disturbance and measurement noise
(:mod:`bbtool.loops.rig`).  Everything random about run ``i`` derives from ``(seed, i)`` alone:
its parameters from ``numpy.random.default_rng([seed, i, 1])``, its noise from
``default_rng([seed, i])`` (:func:`bbtool.loops.rig.noise_samples`, so a study without spreads
has, in run 0, the noise of ``bbtool simulate --seed seed``).  The runs are integrated
in batches by :func:`bbtool.sim.fixed_step.simulate_on_grid` (RK4 on the noise grid, the same
step for every member, whatever batch it is in), or, with a ``sample_time``, by
:func:`bbtool.loops.sampled.simulate_sampled_batch` (the sampled-data controller of
``bbtool simulate --sample-time``: each run is the single
:func:`bbtool.loops.sampled.simulate_sampled` run on its plant and noise), so the rows of a
study do not depend on how it is cut into
chunks or spread over processes.

:func:`run_range` is the core: a pure, picklable function of (study, start, stop)
returning the rows of those runs and their r(t); :func:`run_montecarlo` runs chunks of
it and :class:`MonteCarloResult` summarizes (success fraction with its Wilson 95 %
interval, percentiles of the final tracking error of the runs that did not diverge and
of the peak torque, the worst run, the counts per cause of :mod:`bbtool.base.verdicts`).  A run
succeeds when it converged by the criterion of :func:`bbtool.studies.scenarios.run_summary`; the
per-run CSV carries the settling window's errors (:data:`WINDOW_COLUMNS`), from which every
verdict can be recomputed.  Only r(t) of every run is kept (for the band
plot): 8 bytes x samples per run; within a chunk the noise is drawn block by block and
the samples are reduced as they come (:class:`StudyRecord`), so memory grows linearly
with the runs, about 35 kB per run of a chunk.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ..base.convergence import CRITERION_TEXT, ERROR_QUANTITIES, batch_window_ratios, converged
from ..base.errors import ParameterError
from ..base.validate import count, instance_of, parse_float, real_number
from ..loops.rig import Rig
from .scenarios import CONVERGENCE_TOLERANCE, Scenario

if TYPE_CHECKING:
    from .distributed import RunOptions

__all__ = [
    "VARY_KEYS",
    "Spread",
    "parse_spread",
    "MonteCarlo",
    "run_range",
    "StudyRecord",
    "run_montecarlo",
    "MonteCarloResult",
    "wilson_interval",
]

#: ``--vary`` keys (named like the plant options) -> PlantParameters fields, with units.
VARY_KEYS = {"m": ("m", "kg"), "R": ("R", "m"), "J": ("J", "kg m^2"), "JB": ("J_B", "kg m^2"),
             "g": ("g", "m/s^2")}

#: Runs integrated together by one batch: the fixed-step batch costs a few dozen ufunc
#: calls per stage whatever its size, so thousands of members amortize that overhead
#: (benchmarks/bench_montecarlo.py; 10,000 runs in one chunk cost as much CPU time as in
#: two); memory is about 35 kB per member (r(t), the settling window, one block of
#: noise), 175 MB for a chunk.
CHUNK_SIZE = 5000

#: Outputs recorded during a run (r(t) is kept, the others reduced to per-run figures).
_RECORDED = (
    "r", "r_ref", "r_dot", "r_ref_dot", "theta", "theta_ref", "theta_dot", "theta_ref_dot",
    "tau", "tau_applied",
)


@dataclass(frozen=True)
class Spread:
    """A uniform spread of one plant parameter around the actual plant's value.

    ``key`` is a :data:`VARY_KEYS` key; ``amount`` a fraction of the value (``relative``)
    or an amount in the parameter's unit.

    Attributes
    ----------
    key : str
        The parameter (a :data:`VARY_KEYS` key).
    amount : float
        The half-width: a fraction (``relative``) or an amount in the parameter's SI unit.
    relative : bool
        Whether ``amount`` is a fraction of the value.
    """

    key: str
    amount: float
    relative: bool

    def __post_init__(self) -> None:
        if not isinstance(self.key, str) or self.key not in VARY_KEYS:
            raise ParameterError(
                f"spreads: unknown parameter {self.key!r}; valid keys are "
                f"{', '.join(VARY_KEYS)}", parameter="spreads",
            )
        try:
            amount = real_number(self.amount, f"spreads {self.key}: the spread")
        except ParameterError:
            amount = math.nan
        object.__setattr__(self, "amount", amount)
        if not isinstance(self.relative, bool | np.bool_):  # (bool("no") is True)
            raise ParameterError(f"spreads {self.key}: relative must be True or False, got "
                                 f"{self.relative!r}", parameter="spreads")
        object.__setattr__(self, "relative", bool(self.relative))
        if not amount >= 0.0:
            raise ParameterError(
                f"spreads {self.key}: the spread must be a finite number >= 0, got "
                f"{self.amount!r}", parameter="spreads",
            )

    @property
    def field(self) -> str:
        """The :class:`~bbtool.base.parameters.PlantParameters` field varied."""
        return VARY_KEYS[self.key][0]

    def half_width(self, value: float) -> float:
        """Half-width of the interval around ``value`` [the parameter's unit].

        Parameters
        ----------
        value : float
            The centre of the interval [the parameter's unit].

        Returns
        -------
        float
            The half-width.
        """
        return self.amount * value if self.relative else self.amount

    def check(self, value: float) -> None:
        """The interval must stay positive: ParameterError otherwise.

        Parameters
        ----------
        value : float
            The centre of the interval [the parameter's unit].

        Raises
        ------
        ParameterError
            If the interval reaches zero or below.
        """
        low = value - self.half_width(value)
        if not low > 0.0:
            unit = VARY_KEYS[self.key][1]
            raise ParameterError(
                f"spreads {self.text()} lets {self.key} reach {low:g} {unit} (from "
                f"{value:g} {unit}); a spread must keep it positive (below "
                + ("100%" if self.relative else f"{value:g}")
                + ")", parameter="spreads",
            )

    def text(self) -> str:
        """The spread as :func:`parse_spread` reads it.

        Returns
        -------
        str
            ``KEY=P%`` or ``KEY=A``.
        """
        if self.relative:
            return f"{self.key}={100 * self.amount:g}%"
        return f"{self.key}={self.amount:g}"


def parse_spread(text: str) -> Spread:
    """``KEY=P%`` (relative) or ``KEY=A`` (absolute, in the parameter's SI unit).

    Parameters
    ----------
    text : str
        E.g. ``"m=10%"`` or ``"R=0.001"``.

    Returns
    -------
    Spread
        The spread.

    Raises
    ------
    ParameterError
        An unknown key, or an amount that is not a number.

    Examples
    --------
    >>> parse_spread("m=10%")
    Spread(key='m', amount=0.1, relative=True)
    """
    key, sep, value = str(text).partition("=")
    key = key.strip()
    if not sep:
        raise ParameterError(
            f"spreads: expected KEY=SPREAD such as m=10% or m=0.005, got {text!r}",
            parameter="spreads",
        )
    if key not in VARY_KEYS:
        Spread(key, 0.0, True)  # the error naming the valid keys
    value = value.strip()
    relative = value.endswith("%")
    try:
        number = parse_float(value[:-1] if relative else value)
    except ValueError:
        raise ParameterError(
            f"spreads {key}: the spread must be a number or a percentage, got {value!r}",
            parameter="spreads",
        ) from None
    return Spread(key, number / 100.0 if relative else number, relative)


@dataclass(frozen=True)
class MonteCarlo:
    """A study: the scenario (design, rig), the number of runs, the spreads and the seed.

    ``scenario.rig`` is the base rig (its ``actual`` plant is the centre of the spreads,
    its ``seed`` is ignored: the study's ``seed`` is used).

    Attributes
    ----------
    scenario : Scenario
        The design, the base rig, the initial state and the horizon.
    runs : int
        Number of runs (>= 1).
    spreads : tuple of Spread
        The plant parameters varied (:func:`parse_spread`).
    seed : int
        Seed of the plants and the noise (>= 0).
    chunk_size : int
        Runs per chunk (:data:`CHUNK_SIZE`); the results do not depend on it.
    sample_time : float, optional
        Period Ts [s] of a sampled-data controller (:mod:`bbtool.loops.sampled`); None:
        continuous.


    Examples
    --------
    The plants of the runs lie in the spread about the design plant, and run i's plant
    depends on (seed, i) alone:

    >>> from bbtool.studies.scenarios import Scenario
    >>> study = MonteCarlo(Scenario(), runs=4, spreads=(parse_spread("m=10%"),), seed=1)
    >>> m = study.plants(np.arange(4))["m"]
    >>> bool(np.all(np.abs(m - 0.11) <= 0.011))
    True
    >>> bool(np.array_equal(study.plants(np.arange(2, 4))["m"], m[2:]))
    True
    """

    scenario: Scenario
    runs: int
    spreads: tuple = ()
    seed: int = 0
    chunk_size: int = CHUNK_SIZE
    sample_time: float | None = None

    def __post_init__(self) -> None:
        instance_of(self.scenario, "MonteCarlo.scenario", Scenario,
                    "a bbtool.studies.scenarios.Scenario")
        object.__setattr__(self, "runs", count(self.runs, "runs", 1))
        object.__setattr__(self, "seed", count(self.seed, "seed", 0))
        object.__setattr__(self, "chunk_size", count(self.chunk_size, "chunk_size", 1))
        if isinstance(self.spreads, str | Spread) or not isinstance(self.spreads, Iterable):
            raise ParameterError(
                "MonteCarlo.spreads must be a sequence of spreads ('m=10%' or Spread), got "
                f"{self.spreads!r}"
            )
        spreads = tuple(parse_spread(s) if isinstance(s, str) else s for s in self.spreads)
        for spread in spreads:
            if not isinstance(spread, Spread):
                raise ParameterError(
                    "each spread must be a text such as 'm=10%' or a Spread, got "
                    f"{type(spread).__name__} ({spread!r})"
                )
        object.__setattr__(self, "spreads", spreads)
        keys = [s.key for s in self.spreads]
        if len(set(keys)) != len(keys):
            raise ParameterError(f"spreads: each parameter at most once, got {' '.join(keys)}",
                                 parameter="spreads")
        from ..loops.rig import check_input_grid

        check_input_grid(self.scenario.t_end, self.rig.noise_dt)  # (before any chunk)
        centre = self.rig.plant(self.scenario.plant)
        for spread in self.spreads:
            spread.check(getattr(centre, spread.field))
        if self.sample_time is not None:
            from ..loops.sampled import check_sample_time

            object.__setattr__(
                self, "sample_time", check_sample_time(self.sample_time, self.scenario.t_end)
            )

    @property
    def rig(self) -> Rig:
        """The base rig with the study's ``seed``."""
        return replace(self.scenario.rig or Rig(), seed=self.seed)

    def study(self):
        """This study as a :class:`bbtool.studies.distributed.Study` of :func:`run_range`
        (chunks of ``chunk_size`` runs by default; its configuration leaves the chunking out,
        which changes nothing).

        Returns
        -------
        Study
            The study, for :func:`bbtool.studies.distributed.run_study`.
        """
        from .distributed import Study, describe

        config = describe(replace(self, chunk_size=1))
        return Study("montecarlo", self.runs, run_range, self, config, self.chunk_size)

    def plants(self, indices: np.ndarray) -> dict[str, np.ndarray]:
        """The plant parameters of runs ``indices``: {field: array} [SI units].

        Parameters
        ----------
        indices : ndarray of int
            Run indices.

        Returns
        -------
        dict of str to ndarray
            ``m, R, J, J_B, g``, one entry per run.
        """
        centre = self.rig.plant(self.scenario.plant)
        values = {f: np.full(indices.size, getattr(centre, f)) for f, _ in VARY_KEYS.values()}
        if not self.spreads:
            return values
        order = list(VARY_KEYS)
        u = np.array([
            np.random.default_rng([self.seed, int(index), 1]).uniform(-1.0, 1.0, len(order))
            for index in indices.tolist()
        ]).reshape(indices.size, len(order))
        for spread in self.spreads:
            base = getattr(centre, spread.field)
            values[spread.field] = base + u[:, order.index(spread.key)] * spread.half_width(base)
        return values


def run_range(study: MonteCarlo, start: int, stop: int) -> dict[str, np.ndarray]:
    """Runs ``start`` to ``stop - 1`` of a study: one entry per column, one row per run.

    Columns: ``run`` (index), the plant parameters ``m, R, J, J_B, g``, ``converged``,
    ``diverged``, ``diverged_at`` [s], ``t_stop`` [s], ``r_error``, ``theta_error``
    (at t_stop, [m], [rad]), ``peak_tau`` (max |tau_applied| [N m]),
    ``saturated_fraction`` (of the samples, NaN without a limit); and ``r_trace``, r(t) at
    the scenario's samples, shape (runs, samples), NaN after a divergence.

    The runs of a chunk are integrated together and streamed: the noise is drawn block by
    block as the integration needs it, and of the sampled outputs only r(t), the samples
    in the settling window and the running peak and saturation counts are kept
    (:class:`StudyRecord`).

    Parameters
    ----------
    study : MonteCarlo
        The study.
    start, stop : int
        The runs ``start`` to ``stop - 1``.

    Returns
    -------
    dict of str to ndarray
        The columns.
    """
    if not (0 <= start < stop <= study.runs):
        raise ParameterError(f"run range must satisfy 0 <= start < stop <= {study.runs}")
    scenario, rig = study.scenario, study.rig
    simulate = _simulator_of(study)
    columns: dict[str, list] = {}
    for lo in range(start, stop, study.chunk_size):
        indices = np.arange(lo, min(lo + study.chunk_size, stop))
        plants = study.plants(indices)
        times, inputs = _input_stream(rig, scenario.t_end, indices)
        record = StudyRecord(indices.size, _RECORDED, scenario.timepts, rig.tau_max)
        res = simulate(indices.size, plants, times, inputs, record)
        part = _reduce(res, record, indices, plants)
        for key, value in part.items():
            columns.setdefault(key, []).append(value)
    return {key: np.concatenate(values) for key, values in columns.items()}


def _simulator_of(study: MonteCarlo) -> Callable:
    """``simulate(B, plants, input_times, inputs, record)``: a batch of the study's runs,
    built once per process for the runs of every chunk (its design, loop and initial state
    depend neither on the number of runs nor on the chunk).

    Continuous control: the rig loop (:func:`bbtool.loops.rig.rig_loop`) by
    :func:`bbtool.sim.fixed_step.simulate_on_grid`, RK4 on the noise grid.  With a
    ``sample_time``: :func:`bbtool.loops.sampled.simulate_sampled_batch`, the discrete controller
    at the ticks and RK4 on at most 1 ms substeps of each sample interval (the noise is read
    at the ticks only, so any Ts is accepted, a multiple of ``noise_dt`` or not).
    """
    return _batch_simulator(replace(study, runs=1, chunk_size=1))


@functools.lru_cache(maxsize=4)
def _batch_simulator(study: MonteCarlo) -> Callable:
    scenario = replace(study.scenario, rig=study.rig)
    nominal = scenario.nominal()
    if study.sample_time is not None:
        from ..loops.sampled import (
            SampledLaw,
            sampled_criterion,
            sampled_initial_state,
            simulate_sampled_batch,
        )

        law = SampledLaw(scenario, nominal)
        x0 = sampled_initial_state(scenario, law)
        criterion = sampled_criterion(scenario)

        def sampled(nb, plants, times, inputs, record):
            return simulate_sampled_batch(
                law, study.sample_time, scenario.timepts, np.repeat(x0[None], nb, axis=0),
                plants, times, inputs, criterion=criterion, output_names=_RECORDED,
                record=record,
            )

        return sampled
    from ..loops.diagram import initial_state
    from ..loops.rig import rig_loop
    from ..sim.fixed_step import simulate_on_grid

    loop = rig_loop(nominal, study.rig, scenario.controller, *scenario.gain_schedules(nominal),
                    scenario.integral_feedback(nominal))
    x0 = initial_state(loop, nominal, scenario.plant_x0, scenario.observer_xhat0)

    def continuous(nb, plants, times, inputs, record):
        return simulate_on_grid(
            loop, scenario.timepts, np.repeat(x0[None], nb, axis=0), times, inputs,
            member_params=plants, output_names=_RECORDED, record=record,
        )

    return continuous


def _input_stream(rig: Rig, t_end: float, indices: np.ndarray):
    """The input grid and a stream of the inputs of runs ``indices``: ``rows(k0, k1)`` of
    shape (k1 - k0, rows, runs), rows r_noise [m] and tau_dist [N m] (the noise of
    :func:`bbtool.loops.rig.noise_samples`), and theta_noise [rad] (its own stream,
    :data:`bbtool.loops.rig.ANGLE_NOISE_STREAM`) when the rig's angle is noisy: the rows
    of :func:`bbtool.loops.sampled.sampled_inputs` of each run."""
    from ..loops.rig import ANGLE_NOISE_STREAM, NoiseStream, disturbance_samples, input_grid

    times = input_grid(t_end, rig.noise_dt)
    disturbance = disturbance_samples(rig, times)
    noises = {row: NoiseStream(rig.seed, indices, std, stream) for row, std, stream in
              ((0, rig.noise_std, ()), (2, rig.angle_noise_std, (ANGLE_NOISE_STREAM,))) if std > 0}
    nrows = 3 if rig.angle_noise_std > 0.0 else 2

    def rows(k0: int, k1: int) -> np.ndarray:
        block = np.zeros((k1 - k0, nrows, indices.size))
        for row, noise in noises.items():
            noise.fill(k0, k1, block[:, row, :])
        block[:, 1, :] = disturbance[k0:k1, None]
        return block

    return times, rows


class StudyRecord:
    """What a study keeps of a batch's samples (a record of
    :func:`bbtool.sim.fixed_step.simulate_on_grid`): r(t) at every sample, the tracking
    signals at the samples in the settling window (for the convergence criterion), the
    peak |tau_applied| and, with a torque limit, how many samples saturated.

    Parameters
    ----------
    nb : int
        Number of members B.
    names : sequence of str
        The sampled outputs' names (``r``, ``tau``, ``tau_applied`` and the tracking signals
        among them).
    timepts : ndarray, shape (N,)
        The sample times [s].
    tau_max : float or None
        The torque limit [N m].
    """

    def __init__(self, nb: int, names, timepts: np.ndarray, tau_max: float | None) -> None:
        from ..base.convergence import settling_times

        self.names = tuple(names)
        self.time = np.asarray(timepts, dtype=float)
        self.r = np.full((self.time.size, nb), np.nan)  # sample-major: one row per sample
        window = np.flatnonzero(self.time >= settling_times(self.time[0], self.time[-1])[0])
        self._window_row = {int(k): i for i, k in enumerate(window)}
        self.window_signals = (*ERROR_QUANTITIES, *ERROR_QUANTITIES.values())
        self._window_at = [self.names.index(name) for name in self.window_signals]
        self.window = np.full((window.size, len(self.window_signals), nb), np.nan)
        self.window_time = self.time[window]
        self._r, self._tau = self.names.index("r"), self.names.index("tau")
        self._tau_applied = self.names.index("tau_applied")
        self.peak_tau = np.full(nb, -np.inf)
        self.tau_max = tau_max
        self.saturated = np.zeros(nb)
        self.valid = np.zeros(nb)

    def sample(self, k: int, members: np.ndarray, values: np.ndarray) -> None:
        """Keep what the study needs of the outputs of ``members`` at sample ``k``.

        Parameters
        ----------
        k : int
            Sample index.
        members : ndarray of int
            Positions of the members in the batch.
        values : ndarray, shape (len(names), len(members))
            Their outputs, in SI units.
        """
        where = slice(None) if members.size == self.r.shape[1] else members
        self.r[k, where] = values[self._r]
        row = self._window_row.get(k)
        if row is not None:
            self.window[row][:, where] = values[self._window_at]
        with np.errstate(invalid="ignore"):
            magnitude = np.abs(values[self._tau_applied])
            finite = np.where(np.isfinite(magnitude), magnitude, -np.inf)
            self.peak_tau[where] = np.maximum(self.peak_tau[where], finite)
            if self.tau_max is not None:
                tau = values[self._tau]
                self.saturated[where] += np.abs(tau) > self.tau_max
                self.valid[where] += np.isfinite(tau)

    def output(self, name: str) -> np.ndarray:
        """A tracking signal at the samples in the settling window, shape (B, samples).

        Parameters
        ----------
        name : str
            A tracking signal.

        Returns
        -------
        ndarray, shape (B, samples)
            Its values, in its SI unit.
        """
        return self.window[:, self.window_signals.index(name), :].T


def _reduce(res, record: StudyRecord, indices: np.ndarray, plants: dict) -> dict[str, np.ndarray]:
    """Per-run figures of a batch: final errors, peak torque, saturation, r(t)."""
    from types import SimpleNamespace

    from ..base.convergence import TRACKING_TOLERANCE
    from ..base.verdicts import classify, decay_rates, half_window_ratios

    window = SimpleNamespace(time=record.window_time, output=record.output, diverged=res.diverged,
                             window_peaks=res.window_peaks)  # (between the samples)
    ratios = batch_window_ratios(window)  # the criterion of single runs and sweeps
    with np.errstate(invalid="ignore"):
        peak = np.fmax(record.peak_tau, np.abs(res.final_output("tau_applied")))
        saturated = (np.full(indices.size, np.nan) if record.tau_max is None
                     else record.saturated / np.maximum(record.valid, 1))
    errors = np.stack([record.output(x) - record.output(ref)
                       for x, ref in ERROR_QUANTITIES.items()], axis=1)
    tolerances = [TRACKING_TOLERANCE[k] for k in ERROR_QUANTITIES]
    first, second = half_window_ratios(record.window_time, errors, tolerances)
    ok = converged(ratios, res.diverged)
    window_columns = {}
    for q, name in enumerate(ERROR_QUANTITIES):  # the settling window's max |error|, ratio
        window_columns[f"window_{name}"] = ratios[:, q] * TRACKING_TOLERANCE[name]
        window_columns[f"ratio_{name}"] = ratios[:, q]
    window_columns.update(ratio_first_half=first, ratio_second_half=second,
                          decay_rate=decay_rates(record.window_time, errors, tolerances))
    window_columns = {k: np.where(res.diverged, np.nan, v) for k, v in window_columns.items()}
    window_columns["cause"] = classify(ok, res.diverged, res.divergence,
                                       window_columns["ratio_first_half"],
                                       window_columns["ratio_second_half"])
    return {
        "run": indices,
        **{k: np.asarray(v, dtype=float) for k, v in plants.items()},
        **window_columns,
        "converged": ok,
        "diverged": res.diverged.copy(),
        "diverged_at": res.diverged_at,
        "t_stop": res.final_time,
        "r_error": res.final_output("r") - res.final_output("r_ref"),
        "theta_error": res.final_output("theta") - res.final_output("theta_ref"),
        "peak_tau": peak,
        "saturated_fraction": saturated,
        "r_trace": np.ascontiguousarray(record.r.T),
    }


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for the default z).

    Parameters
    ----------
    successes : int
        Number of successes.
    n : int
        Number of trials.
    z : float
        The normal quantile of the confidence level.

    Returns
    -------
    tuple of (float, float)
        The interval's ends, 0 to 1.

    Examples
    --------
    With no failures in 10 trials the interval is [n / (n + z^2), 1]:

    >>> low, high = wilson_interval(10, 10)
    >>> round(low, 4), round(10 / (10 + 1.959963984540054**2), 4), high
    (0.7225, 0.7225, 1.0)
    """
    if n <= 0:
        raise ParameterError("the Wilson interval needs at least one run")
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


#: The CSV's settling-window columns: max |error| over the window of r [m], r_dot [m/s],
#: theta [rad], theta_dot [rad/s] and the ratios to the tolerances, between the samples
#: (:class:`bbtool.sim.window.WindowPeaks`: a run converged when it did not diverge and
#: every ratio is <= 1; beyond a tolerance, the value is the largest found up to the step
#: where the error first went beyond: at least the largest at the samples, a lower bound
#: of the window's maximum); then sample statistics that feed no verdict, the largest
#: ratio at the samples of each half of the window and the decay rate of the samples' error
#: envelope [1/s] (:func:`bbtool.base.verdicts.decay_rates`), which tell the runs that did
#: not converge still settling from a steady offset; and the cause code of
#: :data:`bbtool.base.verdicts.CAUSES` (NaN ratios for a diverged run).
WINDOW_COLUMNS = (
    "window_r", "window_r_dot", "window_theta", "window_theta_dot", "ratio_r",
    "ratio_r_dot", "ratio_theta", "ratio_theta_dot", "ratio_first_half",
    "ratio_second_half", "decay_rate", "cause",
)


@dataclass
class MonteCarloResult:
    """The rows of a study (:func:`run_range` columns) and its summary.

    Attributes
    ----------
    study : MonteCarlo
        The study.
    columns : dict of str to ndarray
        The rows of every run (:func:`run_range`).
    time : ndarray, shape (N,)
        The sample times [s].
    r_ref : ndarray, shape (N,)
        r*(t) at ``time`` [m].
    elapsed : float
        Wall time of the study [s].
    """

    study: MonteCarlo
    columns: dict
    time: np.ndarray
    r_ref: np.ndarray
    elapsed: float = 0.0

    def table(self) -> dict[str, np.ndarray]:
        """CSV columns, one row per run: ``t`` (t_end, or the divergence time), ``run``, the
        plant parameters, ``converged``, ``diverged``, the errors at ``t``, ``peak_tau``
        (+ ``saturated_fraction`` with a torque limit).

        The errors of a diverged run are those at its divergence time (the ball at the
        beam's end, the beam vertical), not final errors: the summary's
        ``final_error_percentiles`` and the histogram of
        :func:`~bbtool.plots.studies.figure_montecarlo` leave those runs out (see
        :meth:`final_errors`).

        Returns
        -------
        dict of str to ndarray
            The columns.
        """
        c = self.columns
        keys = ["run", *(f for f, _ in VARY_KEYS.values()), "converged", "diverged",
                "r_error", "theta_error", "peak_tau"]
        if self.study.rig.tau_max is not None:
            keys.append("saturated_fraction")
        return {"t": c["t_stop"], **{k: c[k] for k in (*keys, *WINDOW_COLUMNS)}}

    def r_band(self, percentiles=(5.0, 50.0, 95.0)) -> np.ndarray:
        """Percentiles of r(t) [m] over the runs at each of ``time``: shape
        (len(percentiles), N); runs that diverged count until they diverged, and a time
        after every run diverged is NaN.

        Parameters
        ----------
        percentiles : sequence of float
            Percentiles, 0 to 100.

        Returns
        -------
        ndarray, shape (len(percentiles), N)
            r(t) [m].
        """
        import warnings

        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # 'All-NaN slice'
            return np.nanpercentile(self.columns["r_trace"], percentiles, axis=0)

    def fraction_on_beam(self) -> np.ndarray:
        """The fraction of the runs that have not diverged by each of ``time``, shape (N,):
        the population :meth:`r_band` takes its percentiles over.

        Returns
        -------
        ndarray, shape (N,)
            Fractions, 0 to 1.
        """
        return np.mean(np.isfinite(self.columns["r_trace"]), axis=0)

    def final_errors(self) -> np.ndarray:
        """r - r* at t_end [m] of the runs that did not diverge (in run order).

        Returns
        -------
        ndarray
            The errors [m].
        """
        c = self.columns
        return c["r_error"][~np.asarray(c["diverged"], dtype=bool)]

    def outcome_counts(self) -> dict[str, int]:
        """How many runs ``converged``, ``did_not_converge`` (reached t_end outside the
        settling criterion) and ``diverged``.

        Returns
        -------
        dict of str to int
            The three counts.
        """
        converged_ = np.asarray(self.columns["converged"], dtype=bool)
        diverged = np.asarray(self.columns["diverged"], dtype=bool)
        return {
            "converged": int(np.sum(converged_)),
            "did_not_converge": int(np.sum(~converged_ & ~diverged)),
            "diverged": int(np.sum(diverged)),
        }

    def summary(self) -> dict:
        """The ``bbtool montecarlo --json`` document.

        ``final_error_percentiles`` are those of |r - r*| at t_end over the runs that did
        not diverge (None if every run diverged; ``did_not_converge`` of them may be
        outside the tolerance); ``peak_tau_percentiles`` over every run, up to its
        divergence time for a diverged one.

        Returns
        -------
        dict
            The document (JSON-serializable).
        """
        c, study = self.columns, self.study
        n = int(c["run"].size)
        ok = int(np.sum(c["converged"]))
        low, high = wilson_interval(ok, n)
        error = np.abs(self.final_errors())

        def percentiles(values):
            values = values[np.isfinite(values)]
            if not values.size:
                return None
            p = np.percentile(values, [5, 50, 95])
            return {"p5": float(p[0]), "p50": float(p[1]), "p95": float(p[2]),
                    "max": float(values.max())}

        worst = int(_worst_run(c))
        rig = study.rig
        return {
            "controller": study.scenario.controller,
            "design": study.scenario.design,
            "runs": n,
            "seed": study.seed,
            "sample_time_s": study.sample_time,
            "vary": [s.text() for s in study.spreads],
            "rig": rig.summary(study.scenario.plant),
            "success_fraction": ok / n,
            "success_ci95": [low, high],
            **self.outcome_counts(),
            "final_error_percentiles": percentiles(error),
            "peak_tau_percentiles": percentiles(c["peak_tau"]),
            "saturated_fraction_mean": (
                None if rig.tau_max is None else float(np.mean(c["saturated_fraction"]))
            ),
            "worst_run": {
                "run": int(c["run"][worst]),
                "plant": {f: float(c[f][worst]) for f, _ in VARY_KEYS.values()},
                "diverged": bool(c["diverged"][worst]),
                "r_error": float(c["r_error"][worst]),
                "theta_error": float(c["theta_error"][worst]),
                "t_stop": float(c["t_stop"][worst]),
            },
            **self.verdicts(),
            "criterion": CRITERION_TEXT,
        }

    def verdicts(self) -> dict:
        """``causes`` (counts per cause, :mod:`bbtool.base.verdicts`), and when most runs that
        did not converge are still settling, ``settling_note`` and ``settling_horizon_s``
        (the horizon by which 95 % of those would settle).

        Returns
        -------
        dict
            ``causes`` and, where it applies, ``settling_note`` and ``settling_horizon_s`` [s].
        """
        from ..base.verdicts import cause_counts, settling_horizon

        c = self.columns
        counts = cause_counts(c["cause"])
        failed = int(c["run"].size) - counts["converged"]
        out = {"causes": counts}
        if failed and counts["still_settling"] * 2 > failed:
            t_end = float(self.study.scenario.t_end)
            # the window's largest ratio, between the samples (the samples' halves may
            # both be within tolerance where the run failed only between them)
            peak = np.max([c[f"ratio_{name}"] for name in ERROR_QUANTITIES], axis=0)
            horizon = settling_horizon(t_end, c["cause"], peak, c["decay_rate"])
            out["settling_horizon_s"] = horizon
            out["settling_note"] = (
                f"{counts['still_settling']} of the {failed} runs that did not converge are "
                f"still settling at t_end = {t_end:g} s (errors decaying over the window); "
                f"t_end of about {horizon:.3g} s would let 95% of them settle"
            )
        return out


def _worst_run(c: dict) -> int:
    """The earliest divergence, else the largest normalized final error."""
    if np.any(c["diverged"]):
        at = np.where(c["diverged"], c["diverged_at"], np.inf)
        return int(np.argmin(at))
    tol_r, tol_theta = CONVERGENCE_TOLERANCE
    score = np.maximum(np.abs(c["r_error"]) / tol_r, np.abs(c["theta_error"]) / tol_theta)
    return int(np.argmax(score))


def run_montecarlo(study: MonteCarlo, options: RunOptions | None = None) -> MonteCarloResult:
    """All runs of a study, in chunks (see :func:`bbtool.studies.montecarlo.run_range`): the
    rows are the same bits however they are chunked and wherever they run.

    Parameters
    ----------
    study : MonteCarlo
        The scenario (design, rig), the number of runs, the spreads and the seed; its
        ``chunk_size`` is the default chunk.
    options : bbtool.studies.distributed.RunOptions, optional
        Chunks, executor, checkpoint, resume and progress.

    Returns
    -------
    MonteCarloResult
        ``table()`` (one row per run, the CSV of ``bbtool montecarlo``), ``summary()`` (its
        JSON: ``success_fraction``, ``success_ci95``, the counts, percentiles), and the
        band ``r_band`` and ``fraction_on_beam`` the figure draws.

    Raises
    ------
    ParameterError
        An infeasible reference or a design that cannot be made (before any run).
    bbtool.studies.distributed.ChunkError, CheckpointError, ClusterError


    Examples
    --------
    >>> from bbtool.loops.rig import Rig
    >>> from bbtool.studies.scenarios import Scenario
    >>> study = MonteCarlo(Scenario(samples=81, rig=Rig(noise_dt=0.005)), runs=8,
    ...                    spreads=(parse_spread("m=2%"),), seed=1)
    >>> summary = run_montecarlo(study).summary()
    >>> summary["converged"] + summary["did_not_converge"] + summary["diverged"]
    8

    The success interval is the Wilson interval of the converged runs:

    >>> summary["success_ci95"] == list(wilson_interval(summary["converged"], 8))
    True
    """
    instance_of(study, "study", MonteCarlo, "a bbtool MonteCarlo study")
    from .distributed import _options, run_study

    options = _options(options)
    begin = time.perf_counter()
    nominal = study.scenario.nominal()  # an infeasible reference: refused before any chunk
    _simulator_of(study)  # as a design that cannot be made
    columns = run_study(study.study(), options)
    T = study.scenario.timepts
    return MonteCarloResult(
        study=study,
        columns=columns,
        time=T,
        r_ref=np.asarray(nominal.derivatives(T, order=0)[0][0], dtype=float),
        elapsed=time.perf_counter() - begin,
    )
