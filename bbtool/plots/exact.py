"""Approximate vs exact nominal of a reference, and the tracking error of both loops.

:func:`figure_exact_tracking` draws, for one reference (default: the harmonic one),

* top: theta_a* of eq. (6) and theta* of the exact nominal (:mod:`bbtool.paper.exact_nominal`);
* second: tau* of eq. (7) and tau* of the second row of eq. (2) along theta*;
* third: their differences theta* - theta_a* [rad] and tau* - tau_a* [N m];
* bottom: |r - r*| [m] (log scale) of the state-feedback loop started on its nominal,
  once along each nominal (same design, same poles).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .style import styled

__all__ = ["figure_exact_tracking"]


@styled
def figure_exact_tracking(
    plant=None, reference=None, *, design: str = "paper", t_end: float = 8.0,
    samples: int = 801,
) -> Any:
    """The figure of the module docstring; returns the matplotlib Figure.

    Parameters
    ----------
    plant : PlantParameters, optional
        The paper's values by default.
    reference : Reference, optional
        Default :class:`bbtool.paper.references.Harmonic` ``()``.
    design : str
        Gain design of both loops (``paper``, ``ltv`` or ``lqr``).
    t_end : float
        Horizon [s].
    samples : int
        Samples of each curve.

    Returns
    -------
    Figure
        The figure.
    """
    import matplotlib.pyplot as plt

    from ..base.parameters import PlantParameters
    from ..paper.exact_nominal import exact_nominal
    from ..paper.planning import NominalTrajectory
    from ..paper.references import Harmonic
    from ..studies.scenarios import Scenario, run_scenario

    plant = PlantParameters() if plant is None else plant
    reference = Harmonic() if reference is None else reference
    t = np.linspace(0.0, t_end, samples)
    approximate = NominalTrajectory(plant, reference)
    exact = exact_nominal(plant, reference)
    _, (theta_a, *_), (tau_a, *_) = approximate.derivatives(t, 0)
    _, (theta_e, *_), (tau_e, *_) = exact.derivatives(t, 0)

    fig, axes = plt.subplots(4, 1, figsize=(8.0, 10.5), sharex=True)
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
    for exact_flag, label in ((False, "along the approximate nominal"),
                              (True, "along the exact nominal")):
        scenario = Scenario("state", plant=plant, reference=reference, design=design,
                            dx0=(0.0, 0.0, 0.0, 0.0), t_end=t_end, samples=samples,
                            exact=exact_flag)
        resp = run_scenario(scenario)
        error = np.abs(np.asarray(resp.outputs["r"]) - np.asarray(resp.outputs["r_ref"]))
        axes[3].semilogy(resp.time, np.maximum(error, 1e-16), label=label)
    axes[3].set_ylabel("|r - r*| [m]")
    axes[3].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize="small")
    fig.suptitle(
        f"{reference.describe()}\nstate feedback ({design} design) started on its nominal"
    )
    fig.tight_layout()
    return fig
