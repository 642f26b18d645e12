"""Whole-horizon extrema of time signals, not of the samples that happen to be printed.

Summaries (``bbtool plan``, ``gains``, ``simulate``, ``reproduce``) report maxima and
minima over [0, t_end].  A planned signal (eq. (5)-(7)) or a gain moves only during the
maneuver [t_i, t_f]: before and after it the nominal is an equilibrium and the signal
constant.  :func:`signal_range` therefore evaluates the signal at the ends of the
horizon and of the maneuver and at :data:`WINDOW_POINTS` equally spaced times of the
maneuver window, then refines the best of these samples for each extremum with a
bounded Brent search between its neighbours (scipy's ``minimize_scalar``, ``xatol``
1e-12 s), so the result does not depend on any output sampling.

:func:`sampled_peak` is for signals known only at sample times (a simulated run at the
fine internal sample times of :func:`bbtool.loops.diagram.simulate`): the largest |y|
sample, refined by the vertex of the parabola through it and its two neighbours.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import minimize_scalar

__all__ = ["WINDOW_POINTS", "signal_range", "sampled_peak", "planning_extrema"]

#: Samples of the maneuver window before the Brent refinement.
WINDOW_POINTS = 4001


def _refine(f: Callable, t: np.ndarray, values: np.ndarray, k: int, sign: float):
    """Refine the extremum at sample index ``k`` (sign +1: maximum, -1: minimum)."""
    best_t, best = float(t[k]), float(values[k])
    if 0 < k < t.size - 1:
        result = minimize_scalar(
            lambda s: -sign * float(f(np.array([s]))[0]),
            bounds=(float(t[k - 1]), float(t[k + 1])),
            method="bounded",
            options={"xatol": 1e-12},
        )
        value = -sign * float(result.fun)
        if sign * value > sign * best:
            best_t, best = float(result.x), value
    return best, best_t


def signal_range(
    f: Callable[[np.ndarray], np.ndarray],
    t_end: float,
    moving: tuple[float, float],
    t0: float = 0.0,
) -> dict[str, tuple[float, float]]:
    """Minimum and maximum of a signal over [t0, t_end], with their times.

    Parameters
    ----------
    f : callable
        Vectorized signal: array of times [s] -> array of values (same shape).
    t_end, t0 : float
        The horizon [t0, t_end] [s].
    moving : (float, float)
        The window where the signal may change, (t_i, t_f) [s]; outside it the signal is
        constant (the equilibria before and after the maneuver).

    Returns
    -------
    dict
        ``{"min": (value, t), "max": (value, t)}``.
    """
    lo, hi = max(t0, moving[0]), min(t_end, moving[1])
    points = [np.array([t0, t_end])]
    if lo < hi:
        points.append(np.linspace(lo, hi, WINDOW_POINTS))
    elif t0 <= lo <= t_end:
        points.append(np.array([lo]))
    t = np.unique(np.concatenate(points))
    values = np.asarray(f(t), dtype=float)
    result = {}
    for key, sign in (("max", 1.0), ("min", -1.0)):
        k = int(np.argmax(sign * values))
        result[key] = _refine(f, t, values, k, sign)
    return result


def sampled_peak(t, y) -> tuple[float, float]:
    """max |y| over samples ``y`` at increasing times ``t``, and its time [s], refined by
    the parabola through the largest sample and its neighbours (a peak between samples).

    Parameters
    ----------
    t : array_like
        Sample times [s], increasing, shape (N,).
    y : array_like
        The samples, shape (N,), in any unit.

    Returns
    -------
    peak : float
        The refined max |y| (the unit of ``y``).
    time : float
        Its time [s].
    """
    t = np.asarray(t, dtype=float)
    a = np.abs(np.asarray(y, dtype=float))
    k = int(np.argmax(a))
    best, best_t = float(a[k]), float(t[k])
    if 0 < k < a.size - 1:
        (t1, t2, t3), (y1, y2, y3) = t[k - 1 : k + 2], a[k - 1 : k + 2]
        d1, d2 = (y2 - y1) / (t2 - t1), (y3 - y2) / (t3 - t2)
        curvature = (d2 - d1) / (t3 - t1)
        if curvature < 0:
            vertex = 0.5 * (t1 + t2) - d1 / (2 * curvature)
            if t1 <= vertex <= t3:
                value = y1 + d1 * (vertex - t1) + curvature * (vertex - t1) * (vertex - t2)
                if value > best:
                    best, best_t = float(value), float(vertex)
    return best, best_t


def planning_extrema(nominal, t_end: float) -> dict[str, float]:
    """The extrema of the planned signals over [0, t_end] (``bbtool plan --json``).

    ``theta_ref_max_abs`` [rad] is exact: theta_a* = -arcsin((1 + J_B/(m R^2)) r*''/g)
    (eq. (6)) is monotone in r*'', whose extrema are at the roots of psi'''
    (:attr:`bbtool.paper.references.RestToRest.max_abs_acceleration`), when that time lies in
    the horizon.  ``tau_ref_min``, ``tau_ref_max`` [N m] (eq. (7)) and
    ``centripetal_force_max`` [N] come from :func:`signal_range`.

    Parameters
    ----------
    nominal : NominalTrajectory
        The planned motion (eqs. (5)-(7)).
    t_end : float
        End of the horizon [s].

    Returns
    -------
    dict of str to float
        ``theta_ref_max_abs`` [rad], ``tau_ref_min``, ``tau_ref_max`` [N m] and
        ``centripetal_force_max`` [N].
    """
    window = nominal.moving_window(0.0, t_end)

    def column(name):
        return lambda t: nominal.table(np.asarray(t, dtype=float))[name]

    _, t_peak = nominal.ball.max_abs_acceleration
    theta = column("theta_ref")
    if 0.0 <= t_peak <= t_end:
        theta_max = float(np.max(np.abs(theta(np.array([t_peak])))))
    else:
        extremes = signal_range(theta, t_end, window)
        theta_max = max(abs(extremes["max"][0]), abs(extremes["min"][0]))
    tau = signal_range(column("tau_ref"), t_end, window)
    force = signal_range(column("centripetal_force"), t_end, window)
    return {
        "theta_ref_max_abs": theta_max,
        "tau_ref_min": tau["min"][0],
        "tau_ref_max": tau["max"][0],
        "centripetal_force_max": force["max"][0],
    }
