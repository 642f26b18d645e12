"""The figures of the paper, one function per figure, each returning a matplotlib Figure.

Figures are built with the object API (:class:`matplotlib.figure.Figure`, no pyplot
state), so they work headless; save them with ``fig.savefig("name.png")``.

* :func:`figure_2` -- "Off line trajectory planning": theta* of eq. (4) and r* of eq. (5).
* :func:`figure_3` -- "Approximate off-line trajectory planning and centripetal force
  magnitude": theta_a* of eq. (6) against theta* of eq. (4), and m r* (theta_a*')^2.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure

from .errors import ParameterError
from .exact import solve_exact_angle
from .planning import NominalTrajectory
from .references import rest_to_rest_maneuver
from .style import styled

__all__ = ["figure_2", "figure_3"]

_EXACT_STYLE = {"color": "C0", "linewidth": 1.8}
_APPROXIMATE_STYLE = {"color": "C1", "linewidth": 1.4, "linestyle": "--"}


def _time_grid(t_end: float, samples: int) -> np.ndarray:
    if not (isinstance(t_end, float | int) and math.isfinite(t_end) and t_end > 0.0):
        raise ParameterError(f"t_end must be a positive finite time in seconds, got {t_end!r}")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 2:
        raise ParameterError(f"samples must be an integer >= 2, got {samples!r}")
    return np.linspace(0.0, float(t_end), samples)


def _mark_maneuver(ax, nominal: NominalTrajectory) -> None:
    """Dotted verticals at t_i and t_f."""
    for t in (nominal.reference.t_i, nominal.reference.t_f):
        ax.axvline(t, color="0.6", linestyle=":", linewidth=1.0)


@styled
def figure_2(nominal: NominalTrajectory, t_end: float = 8.0, samples: int = 801) -> Figure:
    """Figure 2 of the paper, "Off line trajectory planning".

    Top: the ball's nominal position r*(t) of eq. (5) [m].  Bottom: the beam angle
    theta*(t) [rad] planned exactly with eq. (4) (:func:`bbtool.exact.solve_exact_angle`).

    Parameters
    ----------
    nominal : NominalTrajectory
        Supplies the plant and the maneuver.
    t_end : float
        The time axis runs from 0 to ``t_end`` [s].
    samples : int
        Number of evenly spaced plotted times.
    """
    t = _time_grid(t_end, samples)
    r = nominal.reference(t)
    theta = solve_exact_angle(nominal.plant, rest_to_rest_maneuver(nominal), t).theta

    fig = Figure(figsize=(7.0, 5.5), layout="constrained")
    ax_r, ax_theta = fig.subplots(2, 1, sharex=True)
    ax_r.plot(t, r, label="r*(t), eq. (5)", **_EXACT_STYLE)
    ax_r.set_ylabel("ball position r* [m]")
    ax_theta.plot(t, theta, label="θ*(t), exact, eq. (4)", **_EXACT_STYLE)
    ax_theta.axhline(0.0, color="0.8", linewidth=0.8)
    ax_theta.set_ylabel("beam angle θ* [rad]")
    ax_theta.set_xlabel("time t [s]")
    for ax in (ax_r, ax_theta):
        _mark_maneuver(ax, nominal)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
    ax_theta.set_xlim(t[0], t[-1])
    fig.suptitle("Figure 2: off-line trajectory planning, θ* from eq. (4) for r* of eq. (5)")
    return fig


@styled
def figure_3(nominal: NominalTrajectory, t_end: float = 8.0, samples: int = 801) -> Figure:
    """Figure 3 of the paper, "Approximate off-line trajectory planning and centripetal
    force magnitude".

    Top: theta_a*(t) of eq. (6) overlaid on the exact theta*(t) of eq. (4) [rad].
    Middle: their difference theta* - theta_a* [mrad] (the curves above nearly coincide).
    Bottom: the centripetal force magnitude m r* (theta_a*')^2 [N] that eq. (6) neglects
    (:func:`bbtool.planning.centripetal_force`).

    Parameters
    ----------
    nominal : NominalTrajectory
        Supplies the plant, the maneuver and theta_a*.
    t_end : float
        The time axis runs from 0 to ``t_end`` [s].
    samples : int
        Number of evenly spaced plotted times.
    """
    t = _time_grid(t_end, samples)
    table = nominal.table(t)
    theta_a = table["theta_ref"]
    theta = solve_exact_angle(nominal.plant, rest_to_rest_maneuver(nominal), t).theta
    force = table["centripetal_force"]

    fig = Figure(figsize=(7.0, 7.0), layout="constrained")
    ax_theta, ax_diff, ax_force = fig.subplots(3, 1, sharex=True)
    ax_theta.plot(t, theta, label="θ*(t), exact, eq. (4)", **_EXACT_STYLE)
    ax_theta.plot(t, theta_a, label="θ_a*(t), approximate, eq. (6)", **_APPROXIMATE_STYLE)
    ax_theta.set_ylabel("beam angle [rad]")
    ax_diff.plot(t, 1e3 * (theta - theta_a), color="C2", label="θ* − θ_a*")
    ax_diff.axhline(0.0, color="0.8", linewidth=0.8)
    ax_diff.set_ylabel("θ* − θ_a* [mrad]")
    ax_force.plot(t, force, color="C3", label="m r* (θ_a*')², neglected in eq. (6)")
    ax_force.set_ylabel("centripetal force [N]")
    ax_force.set_xlabel("time t [s]")
    for ax in (ax_theta, ax_diff, ax_force):
        _mark_maneuver(ax, nominal)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
    ax_force.set_xlim(t[0], t[-1])
    fig.suptitle(
        "Figure 3: approximate planning θ_a* (eq. (6)) vs exact θ* (eq. (4)),\n"
        "and the centripetal force magnitude"
    )
    return fig
