"""When a closed-loop run has converged: the full state tracks the nominal over a settling window.

A run that did not diverge (:mod:`bbtool.sim.divergence`) has *converged* when each of the
four tracking errors x - x*(t),

    r - r* [m],  r_dot - r*_dot [m/s],  theta - theta* [rad],  theta_dot - theta*_dot [rad/s],

stays within its tolerance (:data:`TRACKING_TOLERANCE`: 5 mm, 1 cm/s, 0.01 rad, 0.02 rad/s)
at every instant of the final settling window [t_end - W, t_end], W =
:data:`SETTLING_WINDOW` = 1 s (the whole run when it is shorter).  One instant is not
enough: a lightly damped loop passes through small position and angle errors while its
velocities are large, and drifts off again.  The errors are checked at the samples of
the window (for single runs at equally spaced times, :func:`settling_times`,
:data:`SETTLING_SPACING` = 5 ms apart, from the solver's dense output) and between them,
exactly, on every integration step (:mod:`bbtool.sim.window`: the ``peaks`` of
:func:`convergence_report`, the ``window_peaks`` read by :func:`batch_window_ratios`): the
dense output of :func:`bbtool.loops.diagram.simulate` and
:func:`bbtool.sim.batch.simulate_batch` (for the atlas's batch of maneuvers, each member
on its own window against its own nominal, :func:`bbtool.loops.maneuvers.simulate_maneuvers`),
the cubic Hermite interpolant of each step of the RK4 and sampled-data engines
(:mod:`bbtool.sim.fixed_step`, :mod:`bbtool.loops.sampled`), so that the verdict does not
depend on the sample spacing.  Beyond a tolerance the largest error is exact too (the JSON
reports and the Monte Carlo CSV say by how much a run failed, not a sample's value).

:func:`window_ratios` is the one test, for single runs
(:func:`bbtool.studies.scenarios.run_summary`) and for batches
(:func:`bbtool.studies.sweep.run_sweep`); :func:`convergence_report` words its
outcome for the JSON summaries: which quantity failed, by how much and when.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

__all__ = [
    "ERROR_QUANTITIES",
    "TRACKING_TOLERANCE",
    "CONVERGENCE_TOLERANCE",
    "OUTCOMES",
    "UNITS",
    "SETTLING_WINDOW",
    "SETTLING_SPACING",
    "CRITERION_TEXT",
    "settling_times",
    "tracking_errors",
    "window_ratios",
    "convergence_report",
]

#: The tracked state entries, and the loop outputs of their nominal values.
ERROR_QUANTITIES: dict[str, str] = {
    "r": "r_ref",
    "r_dot": "r_ref_dot",
    "theta": "theta_ref",
    "theta_dot": "theta_ref_dot",
}

#: Largest |x - x*| over the settling window of a converged run, per state entry
#: [m, m/s, rad, rad/s].
TRACKING_TOLERANCE: dict[str, float] = {
    "r": 5e-3,
    "r_dot": 1e-2,
    "theta": 1e-2,
    "theta_dot": 2e-2,
}

#: (|r - r*| [m], |theta - theta*| [rad]) tolerances of the criterion, the two that the
#: figures and summaries of a study state (the velocities' are in :data:`TRACKING_TOLERANCE`).
CONVERGENCE_TOLERANCE = (TRACKING_TOLERANCE["r"], TRACKING_TOLERANCE["theta"])

#: The outcome of a run under the criterion, by code (the ``outcome`` of a sweep's runs):
#: diverged, not diverged but not converged, converged.
OUTCOMES = {0: "diverged", 1: "not converged", 2: "converged"}

#: SI unit of each tracked quantity.
UNITS: dict[str, str] = {"r": "m", "r_dot": "m/s", "theta": "rad", "theta_dot": "rad/s"}

#: Length W of the final settling window [s].
SETTLING_WINDOW = 1.0

#: Largest spacing of the times at which the window is checked [s].
SETTLING_SPACING = 5e-3

#: The criterion in words (``--help`` texts and the README say the same).
CRITERION_TEXT = (
    "converged: not diverged, and over the final settling window [t_end - 1 s, t_end] "
    "(checked between samples, on every integration step) |r - r*| <= 5 mm, "
    "|r_dot - r*_dot| <= 1 cm/s, |theta - theta*| <= 0.01 rad and "
    "|theta_dot - theta*_dot| <= 0.02 rad/s; diverged: the ball left the "
    "beam (|r| >= --beam-length), |theta| reached pi/2, or the state became non-finite"
)


def settling_times(t0: float, t_end: float) -> np.ndarray:
    """The check times of the settling window: equally spaced on [max(t0, t_end - W), t_end]
    [s], at most :data:`SETTLING_SPACING` apart, both ends included.

    Parameters
    ----------
    t0 : float
        Start of the run [s]; the window does not begin before it.
    t_end : float
        End of the run [s], the end of the window.

    Returns
    -------
    ndarray
        The window's times [s], increasing, shape (M,) with M >= 2.
    """
    start = max(float(t0), float(t_end) - SETTLING_WINDOW)
    n = max(2, int(math.ceil((float(t_end) - start) / SETTLING_SPACING - 1e-9)) + 1)
    return np.linspace(start, float(t_end), n)


def tracking_errors(outputs: Mapping[str, np.ndarray]) -> np.ndarray:
    """x - x*(t) from loop outputs keyed by signal name: shape (4, ...) in the order of
    :data:`ERROR_QUANTITIES` (the trailing shape is that of the outputs).

    Parameters
    ----------
    outputs : mapping of str to ndarray
        Loop outputs by signal name: each state and its nominal (``r`` and ``r_ref``, ...).

    Returns
    -------
    ndarray
        The errors r - r*, r' - r*', theta - theta*, theta' - theta*' [m, m/s, rad, rad/s],
        shape (4, ...).
    """
    return np.stack(
        [np.asarray(outputs[x]) - np.asarray(outputs[ref]) for x, ref in ERROR_QUANTITIES.items()]
    )


def _tolerances() -> np.ndarray:
    return np.array([TRACKING_TOLERANCE[k] for k in ERROR_QUANTITIES])


def window_ratios(errors) -> np.ndarray:
    """max over the window of |error| / tolerance, per quantity: shape (..., 4).

    ``errors`` has shape (..., 4, M): the four tracking errors of :func:`tracking_errors`
    at the M times of :func:`settling_times` (leading axes: batch members).  A run has
    converged (if it did not diverge) when every ratio is <= 1; a non-finite error gives
    an infinite ratio.

    Parameters
    ----------
    errors : array_like
        Tracking errors over the window, shape (..., 4, M) [m, m/s, rad, rad/s].

    Returns
    -------
    ndarray
        The largest |error| / tolerance of each quantity, shape (..., 4) (dimensionless).
    """
    errors = np.asarray(errors, dtype=float)
    with np.errstate(invalid="ignore"):
        worst = np.max(np.abs(errors), axis=-1)
    worst = np.where(np.isfinite(worst), worst, np.inf)
    return worst / _tolerances()


def converged(ratios, diverged=False) -> np.ndarray | bool:
    """The verdict from :func:`window_ratios`: not diverged and every ratio <= 1."""
    within = np.all(np.asarray(ratios) <= 1.0, axis=-1)
    result = within & ~np.asarray(diverged, dtype=bool)
    return bool(result) if np.ndim(result) == 0 else result


def convergence_report(times, errors, diverged: bool = False, peaks: dict | None = None) -> dict:
    """The convergence verdict of one run, as JSON reports it.

    Parameters
    ----------
    times : array_like, shape (M,)
        The settling window's check times [s] (:func:`settling_times`).
    errors : array_like, shape (4, M)
        The tracking errors there (:func:`tracking_errors`).
    diverged : bool
        Whether the run diverged (then it has not converged, whatever the errors).
    peaks : dict, optional
        The errors between the samples: ``{"max_abs_error": {name: value}, "t": {name:
        time}}`` over the window, step by step (:func:`bbtool.sim.window.window_peaks`);
        where a peak exceeds the samples' largest error it is the run's.

    Returns
    -------
    dict
        ``converged``; ``window`` [t_start, t_end] [s]; ``max_abs_error`` and
        ``tolerance`` per quantity; ``failed``: the quantities beyond tolerance, each with
        its largest |error|, the ratio to its tolerance and the time [s] of that error.
    """
    times = np.asarray(times, dtype=float)
    errors = np.asarray(errors, dtype=float)
    ratios = window_ratios(errors)
    if peaks is not None:
        between = np.array([peaks["max_abs_error"][k] for k in ERROR_QUANTITIES])
        ratios = np.maximum(ratios, window_ratios(between[:, None]))
    report = {
        "converged": converged(ratios, diverged),
        "window": [float(times[0]), float(times[-1])],
        "max_abs_error": {},
        "tolerance": dict(TRACKING_TOLERANCE),
        "failed": [],
    }
    for k, name in enumerate(ERROR_QUANTITIES):
        magnitude = np.abs(errors[k])
        finite = np.isfinite(magnitude)
        index = int(np.argmax(np.where(finite, magnitude, np.inf)))
        value = float(magnitude[index]) if finite.all() else math.inf
        when = float(times[index])
        if peaks is not None and not peaks["max_abs_error"][name] <= value:
            value, when = float(peaks["max_abs_error"][name]), float(peaks["t"][name])
        report["max_abs_error"][name] = value
        if ratios[k] > 1.0:
            report["failed"].append(
                {
                    "quantity": name,
                    "max_abs_error": value,
                    "tolerance": TRACKING_TOLERANCE[name],
                    "ratio": float(ratios[k]),
                    "t": when,
                }
            )
    return report


def batch_window_ratios(res) -> np.ndarray:
    """:func:`window_ratios` of every member of a batch result (shape (B, 4); inf for the
    members that diverged), on the result's samples inside the settling window.

    ``res`` is a result of :func:`bbtool.sim.batch.simulate_batch` or
    :func:`bbtool.sim.fixed_step.simulate_on_grid`: ``time`` (T,), ``output(name)`` (B, T),
    ``diverged`` (B,), and, where the engine bounds the errors between samples,
    ``window_peaks`` (B, 4) (:class:`bbtool.sim.window.WindowPeaks`).  Sweeps and Monte
    Carlo studies classify with it, so batch runs and single runs
    (:func:`convergence_report`) share one criterion.
    """
    time = np.asarray(res.time, dtype=float)
    window = time >= settling_times(time[0], time[-1])[0]
    signals = (*ERROR_QUANTITIES, *ERROR_QUANTITIES.values())
    errors = tracking_errors({k: res.output(k)[:, window] for k in signals})
    ratios = window_ratios(np.moveaxis(errors, 0, 1))
    peaks = getattr(res, "window_peaks", None)  # between the samples, step by step
    if peaks is not None:
        ratios = np.maximum(ratios, window_ratios(np.asarray(peaks)[:, :, None]))
    ratios[np.asarray(res.diverged, dtype=bool)] = np.inf
    return ratios
