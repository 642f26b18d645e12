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


def _stacked(t, panels, maneuver: Maneuver | None, height: float, title: str) -> Figure:
    """Axes stacked over t [s], one per panel: (y label, zero line?, curves (y, label, style)).

    Dotted verticals mark t_i and t_f of ``maneuver`` when given.
    """
    fig = Figure(figsize=(7.0, height), layout="constrained")
    axes = fig.subplots(len(panels), 1, sharex=True)
    for ax, (ylabel, zero, curves) in zip(axes, panels, strict=True):
        for values, label, style in curves:
            ax.plot(t, values, label=label, **style)
        if zero:
            ax.axhline(0.0, color="0.8", linewidth=0.8)
        ax.set_ylabel(ylabel)
        for at in () if maneuver is None else (maneuver.t_i, maneuver.t_f):
            ax.axvline(at, color="0.6", linestyle=":", linewidth=1.0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
    axes[-1].set_xlabel("time t [s]")
    axes[-1].set_xlim(t[0], t[-1])
    fig.suptitle(title)
    return fig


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
    return _stacked(t, [
        ("ball position r* [m]", False, [(r, "r*(t), eq. (5)", _EXACT_STYLE)]),
        ("beam angle θ* [rad]", True, [(theta, "θ*(t), exact, eq. (4)", _EXACT_STYLE)]),
    ], maneuver, 5.5, "Figure 2: off-line trajectory planning, θ* from eq. (4) for r* of eq. (5)")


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
    return _stacked(t, [
        ("beam angle [rad]", False, [(theta, "θ*(t), exact, eq. (4)", _EXACT_STYLE),
                                     (theta_a, "θ_a*(t), approximate, eq. (6)",
                                      _APPROXIMATE_STYLE)]),
        ("θ* − θ_a* [mrad]", True, [(1e3 * (theta - theta_a), "θ* − θ_a*", {"color": "C2"})]),
        ("centripetal force [N]", False,
         [(force, "m r* (θ_a*')², neglected in eq. (6)", {"color": "C3"})]),
    ], maneuver, 7.0, "Figure 3: approximate planning θ_a* (eq. (6)) vs exact θ* (eq. (4)),\n"
       "and the centripetal force magnitude")
