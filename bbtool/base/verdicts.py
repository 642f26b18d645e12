"""Why a run did not converge: the cause of each verdict of a study, and the horizon that
would let the runs still settling settle.

The convergence criterion (:mod:`bbtool.base.convergence`) asks every tracking error to stay
within its tolerance over the final settling window [t_end - W, t_end].  Of a run that
did not converge this module says which of four things happened (:data:`CAUSES`):

* ``diverged``, with the limit reached (the beam's end, the angle limit pi/2, or a
  non-finite state; :mod:`bbtool.sim.divergence`);
* ``still_settling``: the errors are above tolerance but decaying, the largest error ratio
  (|error| / tolerance, over the four quantities) of the window's second half is below
  :data:`DECAYING` times that of its first half;
* ``steady_offset``: the window's errors are flat (not decaying that fast) and above
  tolerance;
* ``converged``.

From the decay of the still-settling runs' error envelopes over the window (rate lambda,
:func:`decay_rates`), a run whose window starts at the error ratio E would have its
window within tolerance from the horizon t_end + ln(E) / lambda (:func:`settling_horizon`;
exponential decay of the envelope assumed).
"""

from __future__ import annotations

import numpy as np

__all__ = ["CAUSES", "CAUSE_CODES", "DECAYING", "half_window_ratios", "decay_rates",
           "classify", "cause_counts", "settling_horizon"]

#: The causes of a verdict, and their codes in a study's CSV column ``cause``.
CAUSES = (
    "converged", "still_settling", "steady_offset", "diverged_beam_end",
    "diverged_angle_limit", "diverged_non_finite",
)
#: The code of each cause, by name: its position in :data:`CAUSES`.
CAUSE_CODES = {name: code for code, name in enumerate(CAUSES)}

#: A run is still settling when its error ratio's maximum over the second half of the
#: window is below this fraction of that over the first half.
DECAYING = 0.8


def half_window_ratios(time, errors, tolerances) -> tuple[np.ndarray, np.ndarray]:
    """The largest |error| / tolerance over the four quantities in the first and in the
    second half of the settling window, shapes (B,).

    ``time`` (M,) the window's samples [s], ``errors`` (B, 4, M) the tracking errors there,
    ``tolerances`` (4,).  Non-finite errors give inf.

    Parameters
    ----------
    time : ndarray
        The window's samples [s], shape (M,).
    errors : ndarray
        The tracking errors there, shape (B, 4, M) [m, m/s, rad, rad/s].
    tolerances : ndarray
        The tolerance of each quantity, shape (4,), in the same units.

    Returns
    -------
    first, second : ndarray
        The ratios over the first and the second half of the window, shapes (B,).
    """
    time = np.asarray(time, dtype=float)
    errors = np.asarray(errors, dtype=float)
    ratio = np.abs(errors) / np.asarray(tolerances, dtype=float)[None, :, None]
    ratio = np.where(np.isfinite(ratio), ratio, np.inf)
    middle = 0.5 * (time[0] + time[-1])
    first, second = time <= middle, time >= middle
    with np.errstate(invalid="ignore"):
        return ratio[:, :, first].max(axis=(1, 2)), ratio[:, :, second].max(axis=(1, 2))


def decay_rates(time, errors, tolerances) -> np.ndarray:
    """Decay rate [1/s] of each run's error envelope over the settling window, shape (B,).

    The envelope is E(t) = max over s >= t in the window of the largest |error| / tolerance
    (a suffix maximum, so an oscillating error is judged by its peaks); the rate is minus
    the least-squares slope of ln E(t).  NaN where the errors are not finite.

    Parameters
    ----------
    time : ndarray
        The window's samples [s], shape (M,).
    errors : ndarray
        The tracking errors there, shape (B, 4, M) [m, m/s, rad, rad/s].
    tolerances : ndarray
        The tolerance of each quantity, shape (4,), in the same units.

    Returns
    -------
    ndarray
        The decay rates [1/s], shape (B,).
    """
    time = np.asarray(time, dtype=float)
    ratio = np.abs(np.asarray(errors, dtype=float)) / np.asarray(
        tolerances, dtype=float)[None, :, None]
    worst = ratio.max(axis=1)  # (B, M)
    envelope = np.ascontiguousarray(np.maximum.accumulate(worst[:, ::-1], axis=1)[:, ::-1])
    with np.errstate(divide="ignore", invalid="ignore"):
        log_e = np.log(envelope)
        centred = time - time.mean()
        # row by row (no matrix product), so a run's rate does not depend on its batch
        deviation = log_e - np.mean(log_e, axis=1, keepdims=True)
        slope = np.sum(deviation * centred, axis=1) / np.sum(centred * centred)
    return np.where(np.isfinite(slope), -slope, np.nan)


def _divergence_code(sentence) -> int:
    if sentence is None:
        return CAUSE_CODES["diverged_non_finite"]
    if "beam" in sentence:
        return CAUSE_CODES["diverged_beam_end"]
    if "theta" in sentence:
        return CAUSE_CODES["diverged_angle_limit"]
    return CAUSE_CODES["diverged_non_finite"]


def classify(converged, diverged, divergence, first, second) -> np.ndarray:
    """The cause code (:data:`CAUSE_CODES`) of every run, shape (B,).

    ``converged``, ``diverged`` (B,) booleans; ``divergence`` the divergence sentences
    (None where none); ``first``, ``second`` the :func:`half_window_ratios`.

    Parameters
    ----------
    converged, diverged : ndarray of bool
        Each run's convergence and divergence, shapes (B,).
    divergence : sequence of str or None
        Each run's divergence sentence, None where it did not diverge.
    first, second : ndarray
        The error ratios over the two halves of the window (:func:`half_window_ratios`).

    Returns
    -------
    ndarray of int
        The cause codes, shape (B,).
    """
    converged = np.asarray(converged, dtype=bool)
    diverged = np.asarray(diverged, dtype=bool)
    with np.errstate(invalid="ignore"):
        settling = np.asarray(second) < DECAYING * np.asarray(first)
    codes = np.where(settling, CAUSE_CODES["still_settling"], CAUSE_CODES["steady_offset"])
    codes = np.where(converged, CAUSE_CODES["converged"], codes)
    for i in np.flatnonzero(diverged):
        codes[i] = _divergence_code(divergence[i])
    return codes.astype(int)


def cause_counts(codes) -> dict[str, int]:
    """How many runs had each cause, every cause named (zero counts included).

    Parameters
    ----------
    codes : array_like of int
        The cause codes of the runs (:func:`classify`).

    Returns
    -------
    dict of str to int
        The number of runs of each cause, by cause name.
    """
    codes = np.asarray(codes, dtype=int)
    return {name: int(np.sum(codes == code)) for code, name in enumerate(CAUSES)}


def settling_horizon(t_end: float, codes, peak, rate, quantile: float = 95.0):
    """The horizon [s] by which ``quantile`` % of the still-settling runs would have settled,
    or None when there is no such run.

    A run whose window starts with the error ratio ``peak`` (the window's largest) and whose
    envelope decays at ``rate`` [1/s] (:func:`decay_rates`) is within tolerance over a
    window starting ln(peak) / rate later: the horizon t_end + ln(peak) / rate.

    Parameters
    ----------
    t_end : float
        End of the runs [s].
    codes : array_like of int
        The runs' cause codes (:func:`classify`).
    peak : array_like
        Each run's largest error ratio over the window (dimensionless).
    rate : array_like
        Each run's decay rate [1/s] (:func:`decay_rates`).
    quantile : float, optional
        The percentage of still-settling runs to cover.

    Returns
    -------
    float or None
        The horizon [s].
    """
    codes = np.asarray(codes, dtype=int)
    settling = (codes == CAUSE_CODES["still_settling"]) & (np.asarray(rate) > 0.0)
    if not np.any(settling):
        return None
    peak = np.asarray(peak, dtype=float)[settling]
    horizons = float(t_end) + np.log(np.maximum(peak, 1.0)) / np.asarray(rate)[settling]
    return float(np.percentile(horizons, quantile))
