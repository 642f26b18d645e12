"""Designs side by side: the paper's frozen-time placement, exact LTV placement, the LQR.

:func:`compare_designs` runs one scenario (plant, maneuver, controller, initial state)
with every design and reports, per design, figures of merit of the run:

* ``converged`` (the criterion of :func:`bbtool.studies.scenarios.run_summary`) and the final
  tracking errors ``r_error_final`` [m], ``theta_error_final`` [rad];
* ``ise_r`` = integral (r - r*)^2 dt [m^2 s] and ``ise_theta`` [rad^2 s];
* ``peak_torque_correction`` = max |tau - tau*| [N m] and ``ise_torque`` =
  integral (tau - tau*)^2 dt [N^2 m^2 s] (the control effort beyond the nominal);
* ``peak_gain_k`` = max over t and i of |k_i(t)| (and ``peak_gain_h`` for output
  feedback), the size of the gains on [0, t_end];
* ``fraction_converged``: the fraction of the default region-of-attraction grid of
  :mod:`bbtool.studies.sweep` (:func:`bbtool.studies.sweep.run_sweep`) from which the loop
  converges;
* ``fraction_converged_mismatch``: the fraction of the actual plants of the mismatch
  criterion (:mod:`bbtool.base.mismatch`: 100 plants, m, J and J_B within +-10 %, R within
  +-5 % of the design plant, a fixed seed) on which the scenario (same initial state, same
  design, made for the nominal plant) converges -- a fixed Monte Carlo study of
  :mod:`bbtool.studies.montecarlo`, no noise, saturation or disturbance, integrated in one
  batch by RK4.

Integrals are trapezoidal on the scenario's output grid, over [0, t_end] (up to the
divergence time for a run that diverged).  The sweeps and the mismatch studies run as
every study does (:class:`bbtool.studies.distributed.RunOptions`: serially by default, on
any executor, with checkpoints).
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from ..base.errors import ParameterError
from ..base.mismatch import (
    MISMATCH_MAX_T_END,
    MISMATCH_RUNS,
    MISMATCH_SEED,
    MISMATCH_SPREADS,
    MISMATCH_STEP,
)
from ..base.poles import DEFAULT_OBSERVER_POLES, PAPER_POLES

if TYPE_CHECKING:  # (imported lazily: the command-line parser reads this module's constants)
    from .distributed import RunOptions
    from .scenarios import Scenario

__all__ = [
    "DESIGN_NAMES",
    "COLUMNS",
    "MISMATCH_RUNS",
    "MISMATCH_SEED",
    "MISMATCH_SPREADS",
    "MISMATCH_STEP",
    "MISMATCH_MAX_T_END",
    "DesignComparison",
    "compare_designs",
    "mismatch_study",
]

#: The designs compared by default, in table order.
DESIGN_NAMES = ("paper", "ltv", "lqr")

#: Columns of the comparison table (``bbtool compare --out``), ``design`` first.
COLUMNS = (
    "design",
    "converged",
    "diverged",
    "r_error_final",
    "theta_error_final",
    "ise_r",
    "ise_theta",
    "peak_torque_correction",
    "ise_torque",
    "peak_gain_k",
    "peak_gain_h",
    "fraction_converged",
    "fraction_converged_mismatch",
    "mismatch_still_settling",
    "mismatch_steady_offset",
    "mismatch_diverged",
)

@dataclass
class DesignComparison:
    """The result of :func:`compare_designs`.

    Attributes
    ----------
    scenarios : dict
        Design name -> the :class:`~bbtool.studies.scenarios.Scenario` run.
    responses : dict
        Design name -> its ``TimeResponseData`` (:func:`bbtool.loops.diagram.simulate`).
    sweeps : dict
        Design name -> its :class:`bbtool.studies.sweep.SweepResult` (empty without sweeps).
    rows : list of dict
        One row per design, keys :data:`COLUMNS` (``peak_gain_h`` None for state
        feedback, ``fraction_converged`` None without sweeps,
        ``fraction_converged_mismatch`` None without the mismatch study).
    mismatch : dict
        Design name -> the columns of its mismatch study
        (:func:`bbtool.studies.montecarlo.run_range`; empty without it).
    timings : dict
        Design name -> wall-clock seconds of each phase (``gains``, ``run``, ``sweep``,
        ``mismatch``).
    """

    scenarios: dict
    responses: dict
    sweeps: dict
    rows: list
    mismatch: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    def table(self) -> dict[str, list]:
        """The rows as columns (:data:`COLUMNS`).

        Returns
        -------
        dict of str to list
            One list per column, one entry per design.
        """
        return {name: [row[name] for row in self.rows] for name in COLUMNS}

    def csv_text(self) -> str:
        """The table as CSV: one header row, one row per design (empty cell for None).

        Returns
        -------
        str
            The CSV.
        """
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
    mismatch: bool = True,
    sample_time: float | None = None,
    options: RunOptions | None = None,
) -> DesignComparison:
    """Run ``scenario`` with each design; figures of merit in ``DesignComparison.rows``.

    A scenario on a rig (``scenario.rig``), with integral action or with a sample time runs
    as ``bbtool simulate`` runs it; its mismatch study keeps the rig (noise, saturation,
    firmware) and the integral action, and the region-of-attraction sweep (of the ideal
    continuous loop) is skipped (``fraction_converged`` None).

    Parameters
    ----------
    scenario : Scenario
        Everything but the design (its ``design`` and weights are replaced).
    designs : sequence of str
        Names among :data:`DESIGN_NAMES` (default all three).
    lqr_weights, kalman_weights : LQRWeights, KalmanWeights, optional
        Weights of the ``lqr`` design (default: :mod:`bbtool.design.lqr`'s).
    sweep : bool
        Also compute ``fraction_converged`` on the default sweep grid of the controller.
    mismatch : bool
        Also compute ``fraction_converged_mismatch`` (:func:`mismatch_study`) and the
        counts per cause of the runs that did not converge (:mod:`bbtool.base.verdicts`:
        ``mismatch_still_settling``, ``mismatch_steady_offset``, ``mismatch_diverged``).
    sample_time : float, optional
        Run the sampled-data controller at this period [s] (:mod:`bbtool.loops.sampled`), the
        single runs and the mismatch study alike.
    options : bbtool.studies.distributed.RunOptions, optional
        How the sweeps and mismatch studies run (executor, chunks, progress); with a
        checkpoint, each study has its subdirectory ``sweep-DESIGN``, ``mismatch-DESIGN``.

    Returns
    -------
    DesignComparison
        ``rows``: one dict per design (the columns of ``bbtool compare --out``:
        ``converged``, ``ise_r`` [m^2 s], ``peak_torque_correction`` [N m], ``ise_torque``,
        the peak gains, ``fraction_converged`` and ``fraction_converged_mismatch``, None
        where skipped), ``responses`` (each design's run) and ``sweeps``, what
        :func:`bbtool.plots.studies.figure_compare` draws.


    Examples
    --------
    >>> import numpy as np
    >>> from bbtool.studies.scenarios import Scenario
    >>> result = compare_designs(Scenario(), designs=("paper", "ltv"), sweep=False,
    ...                          mismatch=False)
    >>> [(row["design"], row["converged"]) for row in result.rows]
    [('paper', True), ('ltv', False)]

    Each row is the run :func:`bbtool.studies.scenarios.run_scenario` gives with that
    design (the ``ltv`` loop is still settling at t_end = 8 s):

    >>> from bbtool.studies.scenarios import run_scenario, run_summary
    >>> run_summary(run_scenario(Scenario(design="ltv")))["converged"]
    False

    ``ise_r`` is the integral of (r - r*)^2 over the run [m^2 s]:

    >>> run = result.responses["paper"]
    >>> error = run.outputs["r"] - run.outputs["r_ref"]
    >>> bool(np.isclose(result.rows[0]["ise_r"], np.trapezoid(error**2, run.time)))
    True
    """
    from ..base.validate import instance_of
    from .distributed import _options
    from .scenarios import Scenario

    instance_of(scenario, "scenario", Scenario, "a bbtool Scenario")
    options = _options(options)
    designs = tuple(designs)
    if "lqr" not in designs and (lqr_weights is not None or kalman_weights is not None):
        raise ParameterError(
            f"lqr_weights and kalman_weights weight the lqr design, which designs={designs!r} "
            "does not run"
        )
    unknown = [d for d in designs if d not in DESIGN_NAMES]
    if not designs or unknown or len(set(designs)) != len(designs):
        raise ParameterError(
            f"designs must be distinct names among {', '.join(DESIGN_NAMES)}, got {designs!r}"
        )
    if sweep:
        from .sweep import MAX_T_END

        if not scenario.t_end <= MAX_T_END:
            raise ParameterError(
                f"t_end: the sweeps integrate every run to t_end, which must be at most "
                f"{MAX_T_END:g} s; got {scenario.t_end:g} s (or skip them with sweep=False)",
                parameter=("t_end", "sweep=False"),
            )
    if mismatch and not scenario.t_end <= MISMATCH_MAX_T_END:
        raise ParameterError(
            f"t_end: the mismatch study integrates {MISMATCH_RUNS} runs with "
            f"{1e3 * MISMATCH_STEP:g} ms steps to t_end, which must be at most "
            f"{MISMATCH_MAX_T_END:g} s; got {scenario.t_end:g} s (or skip it with "
            f"mismatch=False)", parameter=("t_end", "mismatch=False"),
        )
    nominal = scenario.nominal()
    rigged = sample_time is not None or scenario.integral_action or scenario.firmware or (
        scenario.rig is not None and not scenario.rig.ideal
    )
    scenario.require_sampled(sample_time)
    built = {}  # every design first: bad weights fail before anything is simulated
    for design in designs:
        clock = _Clock()
        sc = _design_scenario(scenario, design, lqr_weights, kalman_weights)
        if sample_time is not None:
            from ..loops.sampled import SampledLaw, check_sample_time

            law = SampledLaw(sc, nominal)
            ts = check_sample_time(sample_time, sc.t_end)
            feedback, loop = law.gains, None
            if law.extended and law.observing:
                observer = np.abs(law.observer_table(ts, sc.t_end)).max()
            elif law.output:
                observer = np.abs(law.observer_gains.values(sc.timepts)).max()
            else:
                observer = None
        else:
            feedback, observer = sc.gain_schedules(nominal)
            loop = sc.loop(nominal, feedback=feedback, observer=observer)
            if sc.integral_action:
                feedback = sc.integral_feedback(nominal)
            feedback = feedback.schedule
            observer = None if observer is None else np.abs(
                observer.schedule.values(sc.timepts)).max()
        clock.lap("gains")
        built[design] = sc, feedback, observer, loop, clock
    out = DesignComparison({}, {}, {}, [])
    for design, (sc, feedback, observer, loop, clock) in built.items():
        clock.restart()
        if sample_time is not None:
            from ..loops.sampled import simulate_sampled

            resp = simulate_sampled(sc, sample_time)
        elif rigged:
            from .scenarios import run_scenario

            resp = run_scenario(sc)
        else:
            resp = _run(sc, nominal, loop)
        clock.lap("run")
        row = {**dict.fromkeys(COLUMNS), "design": design, **_figures_of_merit(resp)}
        row["peak_gain_k"] = float(np.abs(feedback.values(sc.timepts)[:, :4]).max())
        row["peak_gain_h"] = None if observer is None else float(observer)
        if sweep and not rigged:
            result = _default_sweep(sc, options.part(f"sweep-{design}"))
            out.sweeps[design] = result
            row["fraction_converged"] = float(result.converged.mean())
            clock.lap("sweep")
        if mismatch:
            from ..base.verdicts import cause_counts
            from .distributed import run_study

            study = mismatch_study(sc, sample_time, keep_rig=rigged)
            columns = run_study(study.study(), options.part(f"mismatch-{design}"))
            out.mismatch[design] = columns
            row["fraction_converged_mismatch"] = float(np.mean(columns["converged"]))
            counts = cause_counts(columns["cause"])
            row["mismatch_still_settling"] = counts["still_settling"]
            row["mismatch_steady_offset"] = counts["steady_offset"]
            row["mismatch_diverged"] = int(np.sum(columns["diverged"]))
            clock.lap("mismatch")
        out.scenarios[design], out.responses[design] = sc, resp
        out.rows.append(row)
        out.timings[design] = clock.laps
    return out


def _design_scenario(scenario: Scenario, design: str, lqr_weights, kalman_weights):
    """``scenario`` with ``design``; the weights only for the lqr design (the Kalman
    weights only with an observer)."""
    lqr = design == "lqr"
    poles = {"poles": PAPER_POLES, "observer_poles": DEFAULT_OBSERVER_POLES} if lqr else {}
    return replace(
        scenario,
        design=design,
        **poles,  # the LQR places none
        lqr_weights=lqr_weights if lqr else None,
        kalman_weights=kalman_weights if lqr and scenario.controller == "output" else None,
    )


class _Clock:
    """Wall-clock seconds of consecutive phases."""

    def __init__(self) -> None:
        self.laps: dict[str, float] = {}
        self._last = time.perf_counter()

    def restart(self) -> None:
        self._last = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = now - self._last
        self._last = now


def mismatch_study(scenario: Scenario, sample_time: float | None = None,
                   keep_rig: bool = False):
    """The fixed Monte Carlo study of ``fraction_converged_mismatch`` for ``scenario``.

    The runs of the scenario (its design, initial state and t_end) on the actual plants
    of :mod:`bbtool.base.mismatch` (count, spreads around the design plant, seed),
    without noise, saturation or disturbance; the rig's input grid, hence the RK4 step,
    is its ``MISMATCH_STEP``.  One chunk: one batch.
    With ``keep_rig`` the scenario's rig (centred on the design plant), integral action
    and ``sample_time`` are kept.

    Parameters
    ----------
    scenario : Scenario
        The design, initial state and horizon.
    sample_time : float, optional
        Ts [s] of a sampled-data controller (with ``keep_rig``).
    keep_rig : bool
        Keep the scenario's rig, integral action and ``sample_time``.

    Returns
    -------
    MonteCarlo
        The study (:class:`bbtool.studies.montecarlo.MonteCarlo`).
    """
    from ..loops.rig import Rig
    from .montecarlo import MonteCarlo, parse_spread

    if keep_rig:
        scenario = replace(scenario, rig=replace(scenario.rig or Rig(), actual=None))
    else:
        scenario = replace(scenario, rig=Rig(noise_dt=MISMATCH_STEP), integral_pole=None)
        sample_time = None
    return MonteCarlo(
        scenario, runs=MISMATCH_RUNS,
        spreads=tuple(parse_spread(text) for text in MISMATCH_SPREADS),
        seed=MISMATCH_SEED, chunk_size=MISMATCH_RUNS, sample_time=sample_time,
    )


def _default_sweep(scenario: Scenario, options: RunOptions):
    """:func:`bbtool.studies.sweep.run_sweep` on the default grid of the controller
    (:data:`bbtool.studies.sweep.DEFAULT_GRIDS`)."""
    from .sweep import DEFAULT_GRIDS, grid_axis, run_sweep

    r_grid, theta_grid = DEFAULT_GRIDS[scenario.controller]
    r0, theta0 = grid_axis(*r_grid, "r0"), grid_axis(*theta_grid, "theta0")
    return run_sweep(scenario, r0, theta0, options=options)


def _run(scenario: Scenario, nominal, loop):
    from ..loops.diagram import initial_state, simulate

    x0 = initial_state(loop, nominal, scenario.plant_x0, scenario.observer_xhat0)
    return simulate(loop, scenario.timepts, x0)


def _figures_of_merit(resp) -> dict:
    """Final errors, integrals of squared errors and of the torque correction."""
    from scipy.integrate import trapezoid

    from .scenarios import run_summary

    out = resp.outputs
    t = np.asarray(resp.time, dtype=float)
    e_r = np.asarray(out["r"] - out["r_ref"], dtype=float)
    e_theta = np.asarray(out["theta"] - out["theta_ref"], dtype=float)
    d_tau = np.asarray(out["tau"] - out["tau_ref"], dtype=float)
    summary = run_summary(resp)
    return {
        "converged": bool(summary["converged"]),
        "diverged": bool(resp.diverged),
        "r_error_final": float(e_r[-1]),
        "theta_error_final": float(e_theta[-1]),
        "ise_r": float(trapezoid(e_r**2, t)),
        "ise_theta": float(trapezoid(e_theta**2, t)),
        "peak_torque_correction": float(np.abs(d_tau).max()),
        "ise_torque": float(trapezoid(d_tau**2, t)),
    }
