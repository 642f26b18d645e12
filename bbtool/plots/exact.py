"""Approximate vs exact nominal of a reference, and the tracking error along each.

:func:`figure_exact_tracking` draws, for one reference,

* top: theta_a* of eq. (6) and theta* of the exact nominal (:mod:`bbtool.paper.exact_nominal`);
* second: tau* of eq. (7) and tau* of the second row of eq. (2) along theta*;
* third: their differences theta* - theta_a* [rad] and tau* - tau_a* [N m];
* bottom: |r - r*| [m] (log scale) of the closed-loop runs it is given, typically the
  state-feedback loop started on its nominal once along each nominal (same design, same
  poles).

The figure draws; it runs nothing.  The caller runs the loops, e.g. with
:class:`bbtool.studies.scenarios.Scenario` (``exact=False`` and ``exact=True``)::

    runs = {
        f"along the {kind} nominal": run_scenario(
            Scenario("state", reference=reference, dx0=(0.0,) * 4, exact=exact))
        for kind, exact in (("approximate", False), ("exact", True))
    }
    fig = figure_exact_tracking(NominalTrajectory(plant, reference),
                                exact_nominal(plant, reference), runs)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .closed_loop import _require
from .style import styled

__all__ = ["figure_exact_tracking"]

#: Floor of the log-scale error panel [m]: an error of exactly zero is drawn there.
ERROR_FLOOR = 1e-16


def _tracking_error(resp: Any, label: str) -> tuple[np.ndarray, np.ndarray]:
    """(t [s], |r - r*| [m]) of one run, with the missing outputs named."""
    from ..base.validate import time_response

    resp = time_response(resp, f"the run {label!r}")
    _require(resp, ("r", "r_ref"), f"the run {label!r} needs the outputs {{}}")
    error = np.abs(np.asarray(resp.outputs["r"]) - np.asarray(resp.outputs["r_ref"]))
    return np.asarray(resp.time), np.maximum(error, ERROR_FLOOR)


@styled
def figure_exact_tracking(
    approximate: Any,
    exact: Any,
    runs: Mapping[str, Any] | None = None,
    *,
    t_end: float = 8.0,
    samples: int = 801,
    title: str = "",
) -> Any:
    """The figure of the module docstring; returns the matplotlib Figure.

    Parameters
    ----------
    approximate : NominalTrajectory
        The nominal of eq. (6)-(7) (:class:`bbtool.paper.planning.NominalTrajectory`).
    exact : NominalTrajectory
        The exact nominal of the same plant and reference
        (:func:`bbtool.paper.exact_nominal.exact_nominal`).
    runs : mapping of str to TimeResponseData, optional
        Closed-loop runs with outputs ``r`` and ``r_ref``, by legend label; their
        tracking errors fill the bottom panel (empty without runs).
    t_end : float
        Horizon of the nominal curves [s].
    samples : int
        Samples of each nominal curve.
    title : str
        A second title line (e.g. the loops' design).

    Raises
    ------
    ParameterError
        If a run is not a ``TimeResponseData`` or lacks ``r`` or ``r_ref``.

    Returns
    -------
    Figure
        The figure.
    """
    from matplotlib.figure import Figure

    errors = {label: _tracking_error(resp, label) for label, resp in (runs or {}).items()}
    t = np.linspace(0.0, t_end, samples)
    _, (theta_a, *_), (tau_a, *_) = approximate.derivatives(t, 0)
    _, (theta_e, *_), (tau_e, *_) = exact.derivatives(t, 0)

    fig = Figure(figsize=(8.0, 10.5))
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(t, theta_a, label="approximate θ_a* (eq. (6))")
    axes[0].plot(t, theta_e, "--", label="exact θ* (eq. (2))")
    axes[0].set_ylabel("beam angle [rad]")
    axes[1].plot(t, tau_a, label="τ* of eq. (7) along θ_a*")
    axes[1].plot(t, tau_e, "--", label="τ* of eq. (2) along θ*")
    axes[1].set_ylabel("torque [N m]")
    axes[2].plot(t, theta_e - theta_a, color="C2", label="θ* − θ_a* [rad]")
    axes[2].set_ylabel("θ* − θ_a* [rad]")
    twin = axes[2].twinx()
    twin.plot(t, tau_e - tau_a, color="C3", label="τ* (2) − τ* (7) [N m]")
    twin.set_ylabel("τ* difference [N m]")
    twin.legend(loc="lower right", fontsize="small")
    for label, (time, error) in errors.items():
        axes[3].semilogy(time, error, label=label)
    axes[3].set_ylabel("|r - r*| [m]")
    axes[3].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize="small")
    heading = approximate.reference.describe()
    fig.suptitle(f"{heading}\n{title}" if title else heading)
    fig.tight_layout()
    return fig
