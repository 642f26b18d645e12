"""The min-time move beside eq. (5) under the same limits, as a matplotlib Figure.

:func:`figure_min_time` draws r*, theta*, theta*' and tau* of a planned move
(:mod:`bbtool.paper.min_time`) and of the paper's eq. (5) at its own shortest duration under
the same limits, on a common time axis from t_i.  The limits are shaded bands (the
forbidden region beyond each limit) and the arcs where the planned move rides a limit
(within :data:`ACTIVE_FRACTION` of it) are drawn thick: the active arcs.  The function
takes the two planning tables (columns ``t, r_ref, theta_ref, theta_ref_dot, tau_ref``,
as :meth:`bbtool.paper.planning.NominalTrajectory.table` gives them) and the limits; it
computes nothing else.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from .style import styled

__all__ = ["figure_min_time", "ACTIVE_FRACTION", "MIN_TIME_COLUMNS"]

#: Columns of each planning table that the figure draws.
MIN_TIME_COLUMNS = ("t", "r_ref", "theta_ref", "theta_ref_dot", "tau_ref")

#: An arc is active where |signal| >= (1 - ACTIVE_FRACTION) limit.
ACTIVE_FRACTION = 2e-3

_PANELS = (
    ("r_ref", None, "r* [m]"),
    ("theta_ref", "theta", "theta* [rad]"),
    ("theta_ref_dot", "theta_dot", "theta*' [rad/s]"),
    ("tau_ref", "tau", "tau* [N m]"),
)


@styled
def figure_min_time(planned: Mapping, paper: Mapping, limits: Mapping[str, float],
                    labels: tuple[str, str] = ("min-time", "eq. (5)")) -> Figure:
    """r*, theta*, theta*', tau* of the planned move and of eq. (5) [SI units].

    Parameters
    ----------
    planned, paper : mapping of str to array
        Planning tables (:data:`MIN_TIME_COLUMNS`), times [s] from the common t_i.
    limits : mapping
        The limits that are set, by name (``theta`` [rad], ``theta_dot`` [rad/s], ``tau``
        [N m]; others are not drawn).
    labels : (str, str)
        Legend entries of the two moves.

    Returns
    -------
    Figure
        The figure (four axes, SI units).
    """
    fig = Figure(figsize=(8.0, 8.5))
    axes = fig.subplots(4, 1, sharex=True)
    t_max = max(float(np.max(planned["t"])), float(np.max(paper["t"])))
    for ax, (column, limit_name, ylabel) in zip(axes, _PANELS, strict=True):
        ax.plot(paper["t"], paper[column], color="0.45", linewidth=1.3, linestyle="--",
                label=labels[1])
        values = np.asarray(planned[column], dtype=float)
        ax.plot(planned["t"], values, color="C0", linewidth=1.6, label=labels[0])
        limit = limits.get(limit_name) if limit_name else None
        if limit is not None:
            low, high = ax.get_ylim()
            span = max(high, limit * 1.15), min(low, -limit * 1.15)
            ax.axhspan(limit, span[0], color="C3", alpha=0.12, linewidth=0)
            ax.axhspan(span[1], -limit, color="C3", alpha=0.12, linewidth=0)
            ax.axhline(limit, color="C3", linewidth=0.8)
            ax.axhline(-limit, color="C3", linewidth=0.8)
            ax.set_ylim(span[1], span[0])
            active = np.abs(values) >= (1.0 - ACTIVE_FRACTION) * limit
            if np.any(active):
                ax.plot(planned["t"], np.where(active, values, np.nan), color="C3",
                        linewidth=4.0, solid_capstyle="butt", label="active limit")
        ax.set_ylabel(ylabel)
        ax.set_xlim(0.0, t_max)
        ax.grid(True, alpha=0.3)
    legend = {}  # each label once, with its first handle
    for ax in axes:
        for handle, name in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(name, handle)
    axes[0].legend(list(legend.values()), list(legend), loc="best")
    axes[-1].set_xlabel("t - t_i [s]")
    axes[0].set_title("Shortest move under the limits (shaded: beyond a limit) and eq. (5)")
    return fig
