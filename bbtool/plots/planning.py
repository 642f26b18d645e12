"""Figures 2 and 3 of the paper, drawn from the planning table, each a matplotlib Figure.

The figures take data, never compute it: their input is the table of ``bbtool plan
--exact`` (:meth:`bbtool.paper.planning.NominalTrajectory.table` plus the column
``theta_exact`` of :func:`bbtool.paper.exact.exact_angle`), so that a figure and its CSV are
the same numbers.  Figures are built with the object API (:class:`matplotlib.figure.Figure`,
no pyplot state), so they work headless; save them with ``fig.savefig("name.png")``.

* :func:`figure_2` -- "Off line trajectory planning": theta* of eq. (4) and r* of eq. (5).
* :func:`figure_3` -- "Approximate off-line trajectory planning and centripetal force
  magnitude": theta_a* of eq. (6) against theta* of eq. (4), and m r* (theta_a*')^2.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from ..base.errors import ParameterError
from ..base.parameters import Maneuver
from .style import styled

__all__ = ["figure_2", "figure_3", "FIGURE_2_COLUMNS", "FIGURE_3_COLUMNS"]

#: Columns of the planning table that Figure 2 draws (those of ``figure2.csv``).
FIGURE_2_COLUMNS = ("t", "r_ref", "theta_exact")
#: Columns of the planning table that Figure 3 draws (those of ``figure3.csv``).
FIGURE_3_COLUMNS = ("t", "theta_ref", "theta_exact", "centripetal_force")

_EXACT_STYLE = {"color": "C0", "linewidth": 1.8}
_APPROXIMATE_STYLE = {"color": "C1", "linewidth": 1.4, "linestyle": "--"}


def _columns(table: Mapping, names: tuple[str, ...], figure: str) -> list[np.ndarray]:
    """The named columns of ``table`` as 1-d float arrays on an increasing time axis."""
    missing = [name for name in names if name not in table]
    if missing:
        raise ParameterError(
            f"{figure} needs a planning table with the columns {', '.join(names)} (as from "
            f"'bbtool plan --exact'); it lacks {', '.join(missing)}"
        )
    columns = [np.asarray(table[name], dtype=float) for name in names]
    t = columns[0]
    if t.ndim != 1 or t.size < 2 or not np.all(np.diff(t) > 0):
        raise ParameterError(f"{figure}: the column t must hold at least 2 increasing times [s]")
    for name, values in zip(names, columns, strict=True):
        if values.shape != t.shape:
            raise ParameterError(
                f"{figure}: column {name} has shape {values.shape}, t has {t.shape}"
            )
    return columns


def _mark_maneuver(ax, maneuver: Maneuver | None) -> None:
    """Dotted verticals at t_i and t_f."""
    if maneuver is not None:
        for t in (maneuver.t_i, maneuver.t_f):
            ax.axvline(t, color="0.6", linestyle=":", linewidth=1.0)


@styled
def figure_2(table: Mapping, maneuver: Maneuver | None = None) -> Figure:
    """Figure 2 of the paper, "Off line trajectory planning".

    Top: the ball's nominal position r*(t) of eq. (5) [m].  Bottom: the beam angle
    theta*(t) [rad] planned exactly with eq. (4).

    Parameters
    ----------
    table : mapping of str to array
        The planning table, with at least the columns of :data:`FIGURE_2_COLUMNS`:
        ``t`` [s], ``r_ref`` [m] and ``theta_exact`` [rad].
    maneuver : Maneuver, optional
        When given, dotted vertical lines mark its t_i and t_f.

    Returns
    -------
    Figure
        The figure (two axes).

    Raises
    ------
    ParameterError
        A column is missing or does not match ``t``.

    Examples
    --------
    >>> import numpy as np, bbtool as bb
    >>> from bbtool.paper.exact import exact_angle
    >>> nominal = bb.NominalTrajectory(bb.PlantParameters(), bb.Maneuver())
    >>> table = nominal.table(np.linspace(0, 8, 81))
    >>> table["theta_exact"] = exact_angle(nominal.plant, nominal.maneuver, table["t"])
    >>> fig = figure_2(table, nominal.maneuver)
    >>> [ax.get_ylabel() for ax in fig.axes]
    ['ball position r* [m]', 'beam angle θ* [rad]']
    """
    t, r, theta = _columns(table, FIGURE_2_COLUMNS, "Figure 2")

    fig = Figure(figsize=(7.0, 5.5), layout="constrained")
    ax_r, ax_theta = fig.subplots(2, 1, sharex=True)
    ax_r.plot(t, r, label="r*(t), eq. (5)", **_EXACT_STYLE)
    ax_r.set_ylabel("ball position r* [m]")
    ax_theta.plot(t, theta, label="θ*(t), exact, eq. (4)", **_EXACT_STYLE)
    ax_theta.axhline(0.0, color="0.8", linewidth=0.8)
    ax_theta.set_ylabel("beam angle θ* [rad]")
    ax_theta.set_xlabel("time t [s]")
    for ax in (ax_r, ax_theta):
        _mark_maneuver(ax, maneuver)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
    ax_theta.set_xlim(t[0], t[-1])
    fig.suptitle("Figure 2: off-line trajectory planning, θ* from eq. (4) for r* of eq. (5)")
    return fig


@styled
def figure_3(table: Mapping, maneuver: Maneuver | None = None) -> Figure:
    """Figure 3 of the paper, "Approximate off-line trajectory planning and centripetal
    force magnitude".

    Top: theta_a*(t) of eq. (6) overlaid on the exact theta*(t) of eq. (4) [rad].
    Middle: their difference theta* - theta_a* [mrad] (the curves above nearly coincide).
    Bottom: the centripetal force magnitude m r* (theta_a*')^2 [N] that eq. (6) neglects
    (:func:`bbtool.paper.planning.centripetal_force`).

    Parameters
    ----------
    table : mapping of str to array
        The planning table, with at least the columns of :data:`FIGURE_3_COLUMNS`:
        ``t`` [s], ``theta_ref`` and ``theta_exact`` [rad], ``centripetal_force`` [N].
    maneuver : Maneuver, optional
        As for :func:`figure_2`, which also raises the same errors.

    Returns
    -------
    Figure
        The figure (three axes).
    """
    t, theta_a, theta, force = _columns(table, FIGURE_3_COLUMNS, "Figure 3")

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
        _mark_maneuver(ax, maneuver)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
    ax_force.set_xlim(t[0], t[-1])
    fig.suptitle(
        "Figure 3: approximate planning θ_a* (eq. (6)) vs exact θ* (eq. (4)),\n"
        "and the centripetal force magnitude"
    )
    return fig
