"""Figures of the studies, drawn from their results: region of attraction, maneuver atlas,
design comparison and Monte Carlo.

Every function takes the result object of its study and returns a matplotlib ``Figure``
(no pyplot, no simulation):

* :func:`figure_sweep` -- a :class:`bbtool.studies.sweep.SweepResult` (``bbtool sweep --plot``);
* :func:`figure_atlas` -- a :class:`bbtool.studies.atlas.AtlasResult` (``bbtool atlas --plot``);
* :func:`figure_compare` -- a :class:`bbtool.studies.compare.DesignComparison`
  (``bbtool compare --plot``);
* :func:`figure_montecarlo` -- a :class:`bbtool.studies.montecarlo.MonteCarloResult`
  (``bbtool montecarlo --plot``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..base.convergence import CONVERGENCE_TOLERANCE, OUTCOMES, SETTLING_WINDOW
from ..base.mismatch import MISMATCH_RUNS, MISMATCH_SPREADS
from ..base.parameters import Maneuver
from ..base.poles import format_pole
from .closed_loop import _rig_note
from .style import NEUTRAL_GREY, OKABE_ITO, styled

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..studies.atlas import AtlasResult
    from ..studies.compare import DesignComparison
    from ..studies.montecarlo import MonteCarloResult
    from ..studies.sweep import SweepResult

__all__ = ["figure_sweep", "figure_atlas", "figure_compare", "figure_montecarlo"]

#: Colours of the outcomes diverged, not converged, converged (Okabe-Ito).
_OUTCOME_COLORS = (OKABE_ITO["vermillion"], OKABE_ITO["yellow"], OKABE_ITO["bluish green"])


def _patches(labelled) -> list:
    """Legend patches of (label, colour) pairs."""
    from matplotlib.patches import Patch

    return [Patch(color=color, label=label) for label, color in labelled]


def _outcome_handles(counts=None) -> list:
    """Legend patches of the three outcomes (converged first), with counts if given."""
    return _patches((OUTCOMES[code] + ("" if counts is None else f" ({counts[code]})"),
                     _OUTCOME_COLORS[code]) for code in (2, 1, 0))


def _outcome_map(ax, result: SweepResult) -> None:
    """The outcome of each run of a sweep over its grid of initial deviations."""
    _category_map(ax, result.r0, result.theta0, result.grid(result.outcome), _OUTCOME_COLORS)


def _category_map(ax, x, y, codes, colors) -> None:
    """The cells of the grid ``x``, ``y`` coloured by their category code 0, 1, ... ."""
    from matplotlib.colors import BoundaryNorm, ListedColormap

    cmap = ListedColormap(colors)
    norm = BoundaryNorm(np.arange(len(colors) + 1) - 0.5, cmap.N)
    ax.pcolormesh(_edges(x), _edges(y), codes, cmap=cmap, norm=norm)



def _conditions(scenario, spreads=()) -> str:
    """How the simulated plant differs from the design: the rig (actual plant, noise,
    saturation, disturbance), integral action and Monte Carlo spreads; or "ideal plant
    (no mismatch, no noise)".  For the titles of the study figures."""
    rig = _rig_note(scenario)
    vary = f"mismatch: plants drawn within {' '.join(spreads)}" if spreads else ""
    noise = getattr(getattr(scenario, "rig", None), "noise_std", 0.0) or 0.0
    parts = [p for p in (vary, rig) if p]
    if not parts:
        return "ideal plant (no mismatch, no noise)"
    if noise == 0.0:
        parts.append("no noise")
    return "; ".join(parts)


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges for pcolormesh around grid values (unit width for a single value)."""
    if values.size == 1:
        half = 0.5 * max(abs(values[0]), 1.0) * 0.1
        return np.array([values[0] - half, values[0] + half])
    mid = 0.5 * (values[1:] + values[:-1])
    return np.concatenate([[2 * values[0] - mid[0]], mid, [2 * values[-1] - mid[-1]]])


@styled
def figure_sweep(result: SweepResult, *, figsize=(11.0, 5.2)) -> Figure:
    """Heat maps of a sweep: the outcome of each run, and its final tracking error.

    Left: converged / not converged / diverged over the grid of initial deviations.
    Right: log10 of the largest tracking error over the settling window relative to its
    tolerance (r, r_dot, theta, theta_dot; 0 on the convergence boundary, drawn as a
    black contour); diverged runs in grey.
    The cross marks the nominal initial state (zero deviation), the star the default
    initial state of the paper's Figure 4 (state feedback) or Figures 5-6 (output
    feedback) when it lies on the plot.

    Parameters
    ----------
    result : SweepResult
        The sweep (:func:`bbtool.studies.sweep.run_sweep`).
    figsize : tuple of float, optional
        Figure size [inch].

    Returns
    -------
    Figure
        The figure (two heat maps with their colour legends).
    """
    sc = result.scenario
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    fig = Figure(figsize=figsize, layout="constrained")
    ax_outcome, ax_error = fig.subplots(1, 2, sharey=True)
    xe, ye = _edges(result.r0), _edges(result.theta0)
    _outcome_map(ax_outcome, result)
    counts = {code: int(np.sum(result.outcome == code)) for code in OUTCOMES}
    handles = _outcome_handles(counts)
    default = _default_deviation(result, xe, ye)
    handles.append(Line2D([], [], marker="+", color="k", ls="", mew=2, label="nominal x*(0)"))
    if default is not None:
        label = "default x(0) of " + ("Fig. 4" if sc.controller == "state" else "Figs. 5-6")
        handles.append(
            Line2D([], [], marker="*", color="w", mec="k", ls="", markersize=11, label=label)
        )
    contour = False
    ax_outcome.set_title(
        f"outcome at t = {result.t_end:g} s: {100 * result.converged.mean():.1f}% converged",
        fontsize=10,
    )

    error = np.log10(np.maximum(result.normalized_error, 1e-12))
    error = np.where(result.diverged, np.nan, error)
    error_map = np.ma.masked_invalid(result.grid(error))
    ax_error.set_facecolor("#9e9e9e")
    finite = error[np.isfinite(error)]
    vmax = max(1.0, float(np.ceil(finite.max()))) if finite.size else 1.0
    vmin = min(-1.0, float(np.floor(finite.min()))) if finite.size else -1.0
    mesh = ax_error.pcolormesh(xe, ye, error_map, cmap="viridis", vmin=vmin, vmax=vmax)
    if result.r0.size > 1 and result.theta0.size > 1 and finite.size:
        filled_map = result.grid(np.where(np.isfinite(error), error, vmax + 1.0))
        lines = ax_error.contour(result.r0, result.theta0, filled_map, levels=[0.0],
                                 colors="k")
        contour = bool(lines.allsegs and any(len(seg) for seg in lines.allsegs[0]))
    if contour:
        handles.append(Line2D([], [], color="k", label="error = tolerance (right; inside: "
                              "within the tolerance)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 3),
               fontsize=9)
    bar = fig.colorbar(mesh, ax=ax_error)
    bar.set_label("log10 (max window error / tolerance)  [< 0: within]")
    ax_error.set_title(
        f"tracking error over [{max(0.0, result.t_end - SETTLING_WINDOW):g}, "
        f"{result.t_end:g}] s (grey: diverged)",
        fontsize=10,
    )

    for ax in (ax_outcome, ax_error):
        ax.plot([0.0], [0.0], marker="+", color="k", markersize=12, mew=2)
        if default is not None:
            ax.plot([default[0]], [default[2]], marker="*", color="w", mec="k", markersize=13)
        ax.set_xlabel("initial ball deviation r(0) - r*(0) [m]")
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
    ax_outcome.set_ylabel("initial beam angle deviation theta(0) - theta*(0) [rad]")
    what = (
        "state feedback (section 4.1)"
        if sc.controller == "state"
        else ("output feedback with observer (section 4.2)")
    )
    lqr = sc.design == "lqr"  # no poles: the time-varying LQR and Kalman-Bucy filter
    poles = ", ".join(format_pole(p) for p in sc.poles)
    setting = f"{sc.design} design, " + ("time-varying LQR" if lqr else f"poles {poles}")
    extra = ""
    if sc.controller == "output":
        observer = ", ".join(format_pole(p) for p in sc.observer_poles)
        extra = "; Kalman-Bucy observer; " if lqr else f"; observer poles {observer}; "
        extra += (
            "observer starts on x*(0)"
            if result.estimation_error is None
            else f"estimation error e_r = {result.estimation_error[0]:g} m, "
            f"e_theta = {result.estimation_error[1]:g} rad"
        )
    mv = sc.maneuver
    fig.suptitle(
        f"Region of attraction, {what}: {setting}{extra}\n"
        f"maneuver r* {mv.r_init:g} -> {mv.r_final:g} m on [{mv.t_i:g}, {mv.t_f:g}] s; "
        f"{result.outcome.size} runs; {_conditions(sc)}",
        fontsize=10,
    )
    return fig


def _default_deviation(result: SweepResult, xe, ye):
    """Deviation of the scenario's default x(0) (Figure 4 or 5-6), if the plot shows it."""
    sc = result.scenario
    if result.nominal_x0 is None or sc.x0 is not None or result.estimation_error is not None:
        return None
    default = np.asarray(sc.plant_x0, dtype=float) - result.nominal_x0
    inside = xe[0] <= default[0] <= xe[-1] and ye[0] <= default[2] <= ye[-1]
    return default if inside else None


#: Region colours: first failed criterion (infeasible, singular design, rank loss, gains
#: too large, not converged) and "passes everything".
_REGIONS = (
    ("infeasible planning", NEUTRAL_GREY),
    ("singular design", OKABE_ITO["sky blue"]),
    ("rank loss (not uniformly ctrb./obsv.)", OKABE_ITO["vermillion"]),
    (None, None),  # observable: merged with controllable
    ("gains above bound", OKABE_ITO["blue"]),
    ("does not converge", OKABE_ITO["yellow"]),
    ("passes everything", OKABE_ITO["bluish green"]),
)


@styled
def figure_atlas(result: AtlasResult, *, paper=(0.3, 3.5), figsize=(7.5, 5.8)) -> Figure:
    """Region map of an atlas: each maneuver coloured by its first failed criterion.

    x: duration t_f - t_i [s], y: r_final [m]; the star marks the paper's maneuver
    (r 0.8 -> 0.3 m in 3.5 s) when it lies in the grid's range.

    Parameters
    ----------
    result : AtlasResult
        The atlas (:func:`bbtool.studies.atlas.run_atlas`).
    paper : tuple of float, optional
        (r_final [m], duration [s]) of the maneuver marked by the star.
    figsize : tuple of float, optional
        Figure size [inch].

    Returns
    -------
    Figure
        The region map.
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    fig = Figure(figsize=figsize, layout="constrained")
    ax = fig.subplots()
    codes = result.first_failure
    _category_map(ax, result.duration, result.r_final, codes, [c or "#ffffff" for _, c in _REGIONS])
    handles = _patches((f"{label} ({int(np.sum(codes == k))})", color)
                       for k, (label, color) in enumerate(_REGIONS) if label is not None)
    in_range = (result.duration.min() <= paper[1] <= result.duration.max()
                and result.r_final.min() <= paper[0] <= result.r_final.max())
    if in_range and result.maneuver.r_init == Maneuver().r_init:
        ax.plot([paper[1]], [paper[0]], marker="*", color="w", mec="k", markersize=16)
        handles.append(Line2D([], [], marker="*", color="w", mec="k", ls="", markersize=12,
                              label="paper's maneuver (0.8 -> 0.3 m, 3.5 s)"))
    ax.axhline(result.maneuver.r_init, color="k", linewidth=0.8, linestyle=":")
    ax.set_xlabel("duration t_f - t_i [s]")
    ax.set_ylabel("final position r_final [m]")
    ax.set_title(
        f"Maneuver atlas from r_init = {result.maneuver.r_init:g} m: {result.controller} "
        f"feedback, {result.design} design, max_gain {result.max_gain:g}\n"
        f"{int(result.passes.sum())} of {result.passes.size} maneuvers pass every criterion; "
        "ideal plant (no mismatch, no noise)",
        fontsize=10,
    )
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=8)
    return fig


_DESIGN_COLORS = {
    "paper": OKABE_ITO["blue"], "ltv": OKABE_ITO["orange"], "lqr": OKABE_ITO["reddish purple"]
}


@styled
def figure_compare(comparison: DesignComparison, *, figsize=None):
    """Responses overlaid (r, theta, tau - tau* against t), and the regions of attraction.

    Top row: r(t), theta(t) with the nominal dashed, and tau - tau*; one colour per
    design.  Bottom row (when the comparison has sweeps): each design's region of
    attraction on the default grid (green converged, amber not converged, red diverged).

    Parameters
    ----------
    comparison : DesignComparison
        The comparison (:func:`bbtool.studies.compare.compare_designs`).
    figsize : tuple of float, optional
        Figure size [inch] (None: scaled to the number of panels).

    Returns
    -------
    Figure
        The figure.
    """
    from matplotlib.figure import Figure

    designs = [row["design"] for row in comparison.rows]
    n = max(3, len(designs))
    with_sweeps = bool(comparison.sweeps)
    fig = Figure(figsize=figsize or (4.0 * n, 7.6 if with_sweeps else 3.8), layout="constrained")
    panels = fig.add_gridspec(2 if with_sweeps else 1, n)
    ax_r, ax_theta, ax_tau = (fig.add_subplot(panels[0, i]) for i in range(3))
    first = comparison.responses[designs[0]]
    t0 = np.asarray(first.time)
    ax_r.plot(t0, first.outputs["r_ref"], "k--", lw=1, label="nominal")
    ax_theta.plot(t0, first.outputs["theta_ref"], "k--", lw=1, label="nominal")
    for design in designs:
        resp = comparison.responses[design]
        t, o = np.asarray(resp.time), resp.outputs
        style = {"color": _DESIGN_COLORS.get(design), "lw": 1.4, "label": design}
        ax_r.plot(t, o["r"], **style)
        ax_theta.plot(t, o["theta"], **style)
        ax_tau.plot(t, o["tau"] - o["tau_ref"], **style)
    for ax, label in ((ax_r, "r [m]"), (ax_theta, "theta [rad]"), (ax_tau, "tau - tau* [N m]")):
        ax.set_xlabel("t [s]")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    ax_r.legend(fontsize=8)
    if with_sweeps:
        for i, design in enumerate(designs):
            result = comparison.sweeps[design]
            ax = fig.add_subplot(panels[1, i])
            _outcome_map(ax, result)
            ax.plot([0.0], [0.0], marker="+", color="k", markersize=10, mew=2)
            ax.set_title(
                f"{design}: {100 * result.converged.mean():.1f}% converged", fontsize=10
            )
            ax.set_xlabel("r(0) - r*(0) [m]")
            if i == 0:
                ax.set_ylabel("theta(0) - theta*(0) [rad]")
        fig.legend(handles=_outcome_handles(), loc="outside lower center", ncol=3, fontsize=9)
    sc = comparison.scenarios[designs[0]]
    mv = sc.maneuver
    kind = "state feedback" if sc.controller == "state" else "output feedback"
    fig.suptitle(
        f"Designs {', '.join(designs)} compared, {kind}, x(0) = "
        f"({', '.join(f'{v:g}' for v in sc.plant_x0)}); "
        f"r* {mv.r_init:g} -> {mv.r_final:g} m on [{mv.t_i:g}, {mv.t_f:g}] s; "
        f"responses: {_conditions(sc)}"
        + _mismatch_line(comparison.rows)
        + ("\nregions of attraction at t_end on the ideal plant (colours: legend below)"
           if with_sweeps else ""),
        fontsize=10,
    )
    return fig


def _mismatch_line(rows) -> str:
    """The suptitle line with each design's ``fraction_converged_mismatch`` (empty when the
    comparison ran without the mismatch study)."""
    fractions = [(row["design"], row.get("fraction_converged_mismatch")) for row in rows]
    if all(f is None for _, f in fractions):
        return ""
    shown = ", ".join(f"{d} {100 * f:.0f} %" for d, f in fractions if f is not None)
    return (
        f"\nconverged on {MISMATCH_RUNS} mismatched plants ({' '.join(MISMATCH_SPREADS)}, "
        f"no noise): {shown}"
    )


@styled
def figure_montecarlo(result: MonteCarloResult) -> Figure:
    """Band plot of r(t) (median, 5-95 %) around r*(t), and a histogram of final r errors.

    The percentiles at each time are those of the runs that have not diverged by then
    (:meth:`bbtool.studies.montecarlo.MonteCarloResult.r_band`); when some runs diverge, a dotted
    line on a right axis shows that population
    (:meth:`bbtool.studies.montecarlo.MonteCarloResult.fraction_on_beam`), so that a jump of the
    band where runs leave is read as what it is.

    The histogram holds the runs that did not diverge (their r - r* at t_end, stacked:
    converged, and did not converge), the final errors the JSON percentiles are taken
    from; the panel's title says how many runs diverged and are not drawn (a diverged run's
    error is that at its divergence time, see
    :meth:`bbtool.studies.montecarlo.MonteCarloResult.table`).

    Parameters
    ----------
    result : MonteCarloResult
        The Monte Carlo study (:func:`bbtool.studies.montecarlo.run_montecarlo`).

    Returns
    -------
    Figure
        The figure (band plot and histogram).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    band, hist = fig.subplots(1, 2, width_ratios=(3, 2))
    p5, p50, p95 = result.r_band((5, 50, 95))
    alive = 100 * result.fraction_on_beam()
    some_diverged = bool(np.any(alive < 100))
    who = "the runs not diverged yet" if some_diverged else "runs"
    band.fill_between(result.time, p5, p95, color="tab:blue", alpha=0.3, label=f"5-95 % of {who}")
    band.plot(result.time, p50, color="tab:blue", label="median r")
    band.plot(result.time, result.r_ref, "k--", lw=1, label="r* (nominal)")
    band.set_xlabel("t [s]")
    band.set_ylabel("r [m]")
    if some_diverged:  # the band's population shrinks: say by how much, on its own axis
        share = band.twinx()
        share.plot(result.time, alive, color="tab:red", lw=1, ls=":",
                   label="runs not diverged yet [%]")
        share.set_ylim(0, 105)
        share.set_ylabel("runs not diverged yet [%]", color="tab:red")
        share.tick_params(axis="y", colors="tab:red")
    summary = result.summary()
    band.set_title(
        f"{summary['runs']} runs ({', '.join(summary['vary']) or 'no spread'}): "
        f"{100 * summary['success_fraction']:.1f} % converged"
    )
    band.legend(loc="lower left", fontsize=8)
    _final_error_histogram(hist, result)
    study = result.study
    sc = study.scenario
    sampled = "" if study.sample_time is None else f", sampled at {study.sample_time:g} s"
    fig.suptitle(
        f"Monte Carlo: {sc.controller} feedback, {sc.design} design{sampled}; seed {study.seed}\n"
        f"{_conditions(sc, tuple(summary['vary']))}",
        fontsize=10,
    )
    return fig


def _final_error_histogram(ax, result: MonteCarloResult) -> None:
    """Final r - r* [mm] of the runs that did not diverge, converged and not, stacked."""
    from matplotlib.ticker import MaxNLocator

    c = result.columns
    kept = ~np.asarray(c["diverged"], dtype=bool)
    errors = 1e3 * result.final_errors()
    converged_ = np.asarray(c["converged"], dtype=bool)[kept]
    counts = result.outcome_counts()
    tol = 1e3 * CONVERGENCE_TOLERANCE[0]
    if errors.size:
        ax.hist(
            [errors[converged_], errors[~converged_]], bins=40, stacked=True,
            color=["tab:gray", "tab:orange"],
            label=[f"converged ({counts['converged']})",
                   f"did not converge ({counts['did_not_converge']})"],
        )
    ax.axvspan(-tol, tol, color="tab:green", alpha=0.2, label=f"|r - r*| <= {tol:g} mm")
    ax.set_xlabel("r - r* at t_end [mm]")
    ax.set_ylabel("runs")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # counts of runs
    ax.set_title(
        f"final tracking error of the {errors.size} runs that did not diverge\n"
        f"({counts['diverged']} diverged, not drawn)", fontsize=9,
    )
    ax.legend(loc="upper right", fontsize=8)
