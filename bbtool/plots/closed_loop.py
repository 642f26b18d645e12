"""Figures of the closed loops (Figures 4-6 of the paper) and of the analysis commands.

Every function returns a :class:`matplotlib.figure.Figure` built with the object API
(no pyplot, no global state), so it works headless; save it with
:func:`bbtool.files.io.save_figure` or ``fig.savefig``.

* :func:`figure_4` -- Figure 4, "Closed loop performance of feedback controller based on
  approximate linearization": r, theta, tau of the state-feedback loop (section 4.1)
  against the nominal r*, theta_a*, tau* of eq. (5)-(7).
* :func:`figure_5` -- Figure 5, the same for the output-feedback loop (section 4.2), with
  the observer's estimates r_hat, theta_hat dotted.
* :func:`figure_6` -- Figure 6, "Estimator generated state tracking errors": the four
  estimation errors x_hat - x.
* :func:`figure_rank` -- the Silverman-Meadows tests of section 4 along the nominal
  (scaled smallest singular value and |det| of both matrices); ``bbtool rank --plot``.
* :func:`figure_gains` -- k1..k4 (section 4.1) and h1..h4 (section 4.2) over t;
  ``bbtool gains --plot``.
* :func:`plot_tracking` -- any closed loop's r, theta, tau over r*, theta_a*, tau*, and
  the tracking errors r - r*, theta - theta_a*, for any reference (``bbtool.plot_tracking``).

A diverged run (``resp.diverged``, see :func:`bbtool.loops.diagram.simulate`) is drawn only up
to the time it diverged, with that time marked by a red line and stated in the title.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from ..base.poles import format_pole
from .style import styled

__all__ = [
    "figure_4",
    "figure_5",
    "figure_6",
    "figure_rank",
    "rank_margin_curve",
    "rank_verdict_text",
    "figure_gains",
    "plot_tracking",
    "maneuver_times",
    "estimation_errors",
    "format_pole",
]

_ACTUAL = "tab:blue"
_NOMINAL = "black"
_ESTIMATE = "tab:orange"
_DIVERGED = "tab:red"

# (signal, nominal signal, axis label) of the three panels of Figures 4 and 5
_LOOP_PANELS = (
    ("r", "r_ref", "ball position $r$ [m]"),
    ("theta", "theta_ref", r"beam angle $\theta$ [rad]"),
    ("tau", "tau_ref", r"torque $\tau$ [N m]"),
)

_SYMBOLS = {"r": "$r$", "theta": r"$\theta$", "tau": r"$\tau$"}
_HAT_SYMBOLS = {"r": r"$\hat{r}$", "theta": r"$\hat{\theta}$"}
_NOMINAL_SYMBOLS = {"r": "$r^*$", "theta": r"$\theta_a^*$", "tau": r"$\tau^*$"}
_HATS = {"r": "r_hat", "r_dot": "r_dot_hat", "theta": "theta_hat", "theta_dot": "theta_dot_hat"}


# -- helpers ---------------------------------------------------------------------------------
def _finite(values) -> np.ndarray:
    """Float copy with non-finite entries as NaN (drawn as gaps, never as spikes)."""
    values = np.array(values, dtype=float, copy=True)
    values[~np.isfinite(values)] = np.nan
    return values


def maneuver_times(resp, maneuver=None) -> tuple[float, float] | None:
    """(t_i, t_f) [s] of the maneuver a response follows.

    From ``maneuver`` (a :class:`bbtool.base.parameters.Maneuver` or a reference of
    :mod:`bbtool.paper.references`) when given, else from the reference the run tracked
    (``resp.reference`` of a :class:`bbtool.sim.response.LoopResponse`): exact either way.
    Only for a response that carries neither are they read off the nominal velocity
    ``r_ref_dot``, which vanishes outside [t_i, t_f] (to within about one sample: r*' is
    tiny near t_i and t_f).  None if the run ended before the maneuver began.

    Parameters
    ----------
    resp : TimeResponseData
        A closed-loop run.
    maneuver : Maneuver or Reference, optional
        What the run followed, when the response does not say.

    Returns
    -------
    tuple of float or None
        (t_i, t_f) [s].
    """
    if maneuver is None:
        maneuver = getattr(resp, "reference", None)
    if maneuver is not None:
        return float(maneuver.t_i), float(maneuver.t_f)
    t = np.asarray(resp.time, dtype=float)
    speed = np.abs(np.asarray(resp.outputs["r_ref_dot"], dtype=float))
    # exactly zero outside [t_i, t_f]; the planner's verified table leaves ~1e-12 of the peak
    moving = np.flatnonzero(speed > 1e-9 * np.max(speed, initial=0.0))
    if moving.size == 0:
        return None
    first, last = moving[0], moving[-1]
    t_i = t[first - 1] if first > 0 else t[first]
    t_f = t[last + 1] if last + 1 < t.size else t[last]
    return float(t_i), float(t_f)


def _mark_time(ax, at: float, text, text_color, align: str, **line) -> None:
    """A vertical line at ``at`` [s], and ``text`` (when not empty) at the top beside it."""
    ax.axvline(at, **line)
    if text:
        ax.annotate(text, xy=(at, 1.0), xycoords=("data", "axes fraction"),
                    xytext=(3 if align == "left" else -3, -3), textcoords="offset points",
                    ha=align, va="top", fontsize=8, color=text_color)


def _mark_maneuver(ax, times, label: bool) -> None:
    if times is None:
        return
    lo, hi = ax.get_xlim()
    for value, name in zip(times, ("$t_i$", "$t_f$"), strict=True):
        if lo <= value <= hi:
            _mark_time(ax, value, label and f"{name} = {value:g} s", "0.3", "left",
                       color="0.45", linestyle="--", linewidth=0.9, zorder=0)


def _mark_divergence(ax, resp, label: bool = False) -> None:
    if getattr(resp, "diverged", False) and resp.diverged_at is not None:
        _mark_time(ax, resp.diverged_at, label and "diverged", _DIVERGED, "right",
                   color=_DIVERGED, linewidth=1.5)


def _scenario_note(scenario) -> str:
    """One line describing a Scenario (poles, initial states), for the figure footer."""
    if scenario is None:
        return ""

    def fmt(values):
        return "(" + ", ".join(f"{v:g}" for v in values) + ")"

    def poles(values):
        text = [format_pole(p) for p in values]
        return f"all at {text[0]}" if len(set(text)) == 1 else ", ".join(text)

    lqr = scenario.design == "lqr"
    if lqr:  # no poles: the weights (None: bbtool.design.lqr's defaults)
        from ..design.lqr import KalmanWeights, LQRWeights

        q = scenario.lqr_weights or LQRWeights()
        parts = [f"LQR Q = diag{fmt(q.q)}, R = {q.r:g}", "design 'lqr'"]
    else:
        parts = [f"controller poles {poles(scenario.poles)}", f"design '{scenario.design}'"]
    parts.append(f"$x(0)$ = {fmt(scenario.plant_x0)}")
    if scenario.controller == "output" and lqr:
        w = scenario.kalman_weights or KalmanWeights()
        v = f"diag{fmt(w.v)}" if isinstance(w.v, tuple) else f"{w.v:g}"
        parts.insert(1, f"Kalman W = diag{fmt(w.w)}, V = {v}")
    elif scenario.controller == "output":
        parts.insert(1, f"observer poles {poles(scenario.observer_poles)}")
    if scenario.controller == "output":
        at_nominal = scenario.xhat0 is None and scenario.dxhat0 is None
        parts.append(r"$\hat{x}(0) = x^*(0)$" if at_nominal
                     else r"$\hat{x}(0)$ = " + fmt(scenario.observer_xhat0))
    rig = _rig_note(scenario)
    return "; ".join(parts) + (f"\n{rig}" if rig else "")


def _rig_note(scenario) -> str:
    """A second footer line for a run on a real rig (bbtool.loops.rig) or with integral action."""
    rig = getattr(scenario, "rig", None)
    parts = []
    if rig is not None and not rig.ideal:
        if rig.actual is not None:
            changed = [
                f"{k} = {getattr(rig.actual, k):g}"
                for k in ("m", "R", "J", "J_B", "g")
                if getattr(rig.actual, k) != getattr(scenario.plant, k)
            ]
            parts.append("actual plant " + (", ".join(changed) or "= design"))
        if rig.tau_max is not None:
            parts.append(rf"$|\tau| \leq$ {rig.tau_max:g} N m")
        if rig.noise_std > 0:
            noise = f"noise on r {rig.noise_std:g} m every {rig.noise_dt:g} s"
            parts.append(f"{noise} (seed {rig.seed})")
        if rig.tau_dist != 0:
            parts.append(f"torque disturbance {rig.tau_dist:g} N m from {rig.tau_dist_time:g} s")
        if rig.firmware:
            firmware = [f"delay {rig.delay} samples"] if rig.delay else []
            if rig.angle_resolution:
                firmware.append(f"encoder {rig.angle_resolution:.3g} rad")
            if rig.angle_noise_std:
                firmware.append(f"angle noise {rig.angle_noise_std:g} rad")
            if rig.tau_resolution:
                firmware.append(f"torque resolution {rig.tau_resolution:g} N m")
            parts.append(", ".join(firmware))
    pole = getattr(scenario, "integral_pole", None)
    if pole is not None:
        parts.append(f"integral action, pole {pole:g}")
    qi = getattr(getattr(scenario, "lqr_weights", None), "qi", None)
    if qi is not None:  # the lqr design with integral action (lqr.integral_lqr_design)
        parts.append(f"integral action, LQR weight Q_I {qi:g}")
    return "; ".join(parts)


def _finish(fig: Figure, title: str, note: str = "", resp=None) -> Figure:
    """Title (with the divergence of ``resp``, in red), footer ``note`` and layout."""
    diverged = bool(getattr(resp, "diverged", False))
    if diverged:
        reason = resp.divergence or f"diverged at t = {resp.diverged_at:.4g} s"
        reason = reason.replace("|theta|", r"$|\theta|$")
        title = f"{title}\n{reason}\n(red line; data shown up to then)"
    fig.suptitle(title, fontsize=10.5, color=_DIVERGED if diverged else "black")
    if note:
        fig.text(0.5, 0.005, note, ha="center", va="bottom", fontsize=7.5, color="0.3")
    fig.set_layout_engine("constrained")
    if note:
        bottom = 0.025 * (1 + note.count("\n"))  # room for every line of the note
        fig.get_layout_engine().set(rect=(0, bottom, 1, 1 - bottom))
    return fig


def _time_axis(ax, t, resp=None) -> None:
    if t.size:
        end = float(t[-1])
        if resp is not None and getattr(resp, "diverged", False) and resp.diverged_at:
            # a little room after the divergence time, so that the red line shows
            end = max(end, float(resp.diverged_at)) + 0.03 * (end - float(t[0]))
        if end > float(t[0]):
            ax.set_xlim(float(t[0]), end)


# -- Figures 4 to 6 -------------------------------------------------------------------------
def _require(resp, names, needs: str) -> None:
    """Raise ParameterError when ``resp`` lacks an output of ``names`` (``{}`` in ``needs``)."""
    missing = [name for name in names if name not in resp.output_labels]
    if missing:
        from ..base.errors import ParameterError

        raise ParameterError(f"{needs.format(', '.join(names))}; this one lacks "
                             f"{', '.join(missing)}")


#: (signal, nominal, colour, axis label) of the tracking-error panels, one unit per axis.
_ERROR_AXES = (
    ("r", "r_ref", _ACTUAL, r"error $r - r^*$ [m]"),
    ("theta", "theta_ref", "tab:green", r"error $\theta - \theta_a^*$ [rad]"),
)


def _stack(resp, scenario, maneuver, rows: int, figsize):
    """(figure, its ``rows`` axes sharing t, t [s], (t_i, t_f) or None) of a run."""
    if maneuver is None and scenario is not None:
        maneuver = getattr(scenario, "window", scenario.maneuver)
    fig = Figure(figsize=figsize)
    axes = fig.subplots(rows, 1, sharex=True)
    return fig, axes, np.asarray(resp.time, dtype=float), maneuver_times(resp, maneuver)


def _dress(ax, t, resp, times, first: bool, legend: bool = True) -> None:
    """Grid, time axis, t_i/t_f and divergence marks (labelled on the ``first`` axes), legend."""
    ax.grid(True, alpha=0.3)
    _time_axis(ax, t, resp)
    _mark_maneuver(ax, times, label=first)
    _mark_divergence(ax, resp, label=first)
    if legend:
        ax.legend(loc="best", fontsize=8)


def _loop_figure(
    resp, base_title: str, estimates: bool, scenario, maneuver, errors: bool = False
) -> Figure:
    _require(resp, [name for panel in _LOOP_PANELS for name in panel[:2]],
             "a tracking plot needs a closed-loop response with the outputs {} "
             "(e.g. from bbtool.simulate)")
    out = resp.outputs
    panels = len(_LOOP_PANELS) + (len(_ERROR_AXES) if errors else 0)
    fig, axes, t, times = _stack(resp, scenario, maneuver, panels, (8.0, 10.0 if errors else 7.0))
    for ax, (name, ref, color, label) in zip(axes[len(_LOOP_PANELS):], _ERROR_AXES,
                                             strict=errors):
        ax.axhline(0.0, color="0.6", linewidth=0.8)
        symbol = label.split(" ", 1)[1].rsplit(" ", 1)[0]
        ax.plot(t, _finite(np.asarray(out[name]) - out[ref]), color=color, linewidth=1.4,
                label=symbol)
        ax.set_ylabel(label)
        _dress(ax, t, resp, times, first=False)
    for i, (ax, (name, ref, label)) in enumerate(zip(axes, _LOOP_PANELS, strict=False)):
        lines = [(ref, _NOMINAL, "--", 1.2, f"nominal {_NOMINAL_SYMBOLS[name]}"),
                 (name, _ACTUAL, "-", 1.6, f"closed loop {_SYMBOLS[name]}")]
        if estimates and name in _HAT_SYMBOLS and _HATS[name] in resp.output_labels:
            lines.append((_HATS[name], _ESTIMATE, ":", 1.6, f"estimate {_HAT_SYMBOLS[name]}"))
        for signal, color, style, width, legend in lines:
            ax.plot(t, _finite(out[signal]), color=color, linestyle=style, linewidth=width,
                    label=legend)
        ax.set_ylabel(label)
        _dress(ax, t, resp, times, first=i == 0)
    axes[-1].set_xlabel("time t [s]")
    return _finish(fig, base_title, _scenario_note(scenario), resp)


@styled
def figure_4(resp, *, scenario=None, maneuver=None) -> Figure:
    """Figure 4: the state-feedback loop of section 4.1 against its nominal.

    Three stacked axes: the ball position r, the beam angle theta and the torque tau of
    the closed loop (solid) with the nominal r*, theta_a*, tau* of eq. (5)-(7) (dashed);
    dashed vertical lines at t_i and t_f.

    Parameters
    ----------
    resp : TimeResponseData
        A run of :func:`bbtool.loops.diagram.simulate` on a loop with the outputs of
        :data:`bbtool.loops.diagram.STATE_LOOP_OUTPUTS` (e.g. :func:`bbtool.run_scenario`).
    scenario : Scenario, optional
        Its poles and initial state are stated under the axes; its maneuver gives t_i, t_f.
    maneuver : Maneuver, optional
        t_i and t_f [s] for the vertical lines (default: the scenario's, else read off the
        nominal velocity in ``resp``).

    Returns
    -------
    Figure
        The figure (three axes, SI units).
    """
    return _loop_figure(
        resp,
        "Figure 4. Closed loop performance of feedback controller based on approximate "
        "linearization\n"
        r"state feedback $\tau = \tau^*(t) - k^T(t)\,(x - x^*(t))$ (section 4.1), "
        "nominal of eq. (5)-(7)",
        estimates=False,
        scenario=scenario,
        maneuver=maneuver,
    )


@styled
def figure_5(resp, *, scenario=None, maneuver=None, estimates: bool = True) -> Figure:
    """Figure 5: the output-feedback loop of section 4.2 against its nominal.

    As :func:`figure_4`; with ``estimates=True`` the observer's estimates r_hat and
    theta_hat are drawn dotted.  ``resp`` must have the outputs of
    :data:`bbtool.loops.diagram.OUTPUT_LOOP_OUTPUTS` for the estimates.

    Parameters
    ----------
    resp : TimeResponseData
        A run of an output-feedback loop (e.g. :func:`bbtool.run_scenario` with
        ``controller="output"``).
    scenario : Scenario, optional
        Its poles and initial states are stated under the axes; its maneuver gives t_i, t_f.
    maneuver : Maneuver, optional
        t_i and t_f when there is no scenario (else read from the run).
    estimates : bool, optional
        Draw the observer's estimates.

    Returns
    -------
    Figure
        The figure (three axes, SI units).
    """
    measured = "only $r$ measured"
    if scenario is not None and tuple(getattr(scenario, "measure", ("r",))) != ("r",):
        measured = r"$r$ and $\theta$ measured"
    if scenario is not None and getattr(scenario, "disturbance_observer", False):
        measured += r", $\hat{d}$ fed forward"
    return _loop_figure(
        resp,
        "Figure 5. Closed loop performance of output feedback controller based on "
        "approximate linearization\n"
        r"$\tau = \tau^*(t) - k^T(t)\,\hat{x}_\delta$ with the Luenberger observer "
        f"of section 4.2 ({measured})",
        estimates=estimates,
        scenario=scenario,
        maneuver=maneuver,
    )


def plot_tracking(
    resp, *, scenario=None, maneuver=None, estimates: bool = True, title: str | None = None
) -> Figure:
    """A closed loop against its nominal: r, theta, tau over r*, theta_a*, tau*, and the errors.

    Five stacked axes sharing the time axis [s]: the ball position r [m], the beam angle
    theta [rad] and the torque tau [N m] of the closed loop (solid) over the nominal of
    eq. (5)-(7) (dashed), the observer's estimates dotted when the response has them,
    and the tracking errors r - r* [m] and theta - theta_a* [rad], each on its own axes
    (one unit per axis); t_i, t_f dashed, taken from the reference (not from the
    samples).  The bbtool counterpart of ``resp.plot()``, which draws each output on its
    own axes (``resp.plot_tracking()`` is this function).

    Parameters
    ----------
    resp : TimeResponseData
        A run of :func:`bbtool.simulate` on a loop of :func:`bbtool.state_feedback_loop`
        or :func:`bbtool.output_feedback_loop` (outputs ``r, theta, tau`` and
        ``r_ref, theta_ref, tau_ref``).
    scenario : Scenario, optional
        Its poles and initial state are stated under the axes; its maneuver or reference
        gives t_i, t_f.
    maneuver : Maneuver or Reference, optional
        What moves during [t_i, t_f] [s], for the vertical lines (default: the scenario's
        reference or maneuver, else the reference the run tracked, ``resp.reference``,
        else read off the nominal velocity in ``resp``).  A reference
        (:mod:`bbtool.paper.references`) also says what it is in the title.
    estimates : bool
        Draw ``r_hat`` and ``theta_hat`` when the response has them (default True).
    title : str, optional
        Instead of "Closed loop against its nominal" and the reference's description.

    Returns
    -------
    matplotlib.figure.Figure
        A bare figure (no pyplot); in Jupyter it shows as the cell's value.

    Raises
    ------
    ParameterError
        If ``resp`` lacks one of the six signals.

    Examples
    --------
    >>> import numpy as np, bbtool as bb
    >>> nominal = bb.NominalTrajectory(bb.PlantParameters(), bb.Maneuver())
    >>> loop = bb.state_feedback_loop(nominal, feedback=bb.StateFeedback(nominal))
    >>> x0 = bb.initial_state(loop, nominal, x0=[0.9, 0, 0.1, 0])
    >>> fig = bb.plot_tracking(bb.simulate(loop, np.linspace(0, 8, 81), x0))
    >>> [ax.get_ylabel().split(" [")[-1] for ax in fig.axes]
    ['m]', 'rad]', 'N m]', 'm]', 'rad]']
    """
    from ..base.validate import time_response

    time_response(resp)
    if maneuver is None and scenario is not None:
        maneuver = getattr(scenario, "window", scenario.maneuver)
    if maneuver is None:
        maneuver = getattr(resp, "reference", None)
    if title is None:
        title = "Closed loop against its nominal"
        if getattr(resp, "sysname", None):
            title += f": {resp.sysname}"
        describe = getattr(maneuver, "describe", None)
        if describe is not None:
            title += f"\ntracking {describe()}"
    return _loop_figure(resp, title, estimates, scenario, maneuver, errors=True)


# -- Figure 6 --------------------------------------------------------------------------------
#: (state, axis label) of the four panels of Figure 6.
_ERROR_PANELS = (
    ("r", r"$\hat{r} - r$ [m]"),
    ("r_dot", r"$\hat{\dot{r}} - \dot{r}$ [m/s]"),
    ("theta", r"$\hat{\theta} - \theta$ [rad]"),
    ("theta_dot", r"$\hat{\dot{\theta}} - \dot{\theta}$ [rad/s]"),
)


def estimation_errors(resp) -> dict[str, np.ndarray]:
    """The estimation errors x_hat - x of an output-feedback run, keyed like the CSV of Figure 6.

    Keys ``r_error, r_dot_error, theta_error, theta_dot_error`` (SI units).

    Parameters
    ----------
    resp : TimeResponseData
        A run of an output-feedback loop.

    Returns
    -------
    dict of str to ndarray
        The errors [m, m/s, rad, rad/s], one array per key.
    """
    _require(resp, _HATS.values(), "Figure 6 needs an output-feedback run (outputs {})")
    out = resp.outputs
    return {f"{k}_error": np.asarray(out[h]) - np.asarray(out[k]) for k, h in _HATS.items()}


@styled
def figure_6(resp, *, scenario=None, maneuver=None) -> Figure:
    """Figure 6: the estimator-generated state tracking errors x_hat - x (section 4.2).

    Four stacked axes, one per state (r, r_dot, theta, theta_dot), each with its zero line
    and dashed vertical lines at t_i and t_f.  ``resp`` is an output-feedback run.

    Parameters
    ----------
    resp : TimeResponseData
        A run of an output-feedback loop.
    scenario : Scenario, optional
        Its poles and initial states are stated under the axes; its maneuver gives t_i, t_f.
    maneuver : Maneuver, optional
        t_i and t_f when there is no scenario (else read from the run).

    Returns
    -------
    Figure
        The figure (four axes, SI units).
    """
    errors = estimation_errors(resp)
    fig, axes, t, times = _stack(resp, scenario, maneuver, 4, (8.0, 7.5))
    for i, (ax, (name, label)) in enumerate(zip(axes, _ERROR_PANELS, strict=True)):
        ax.axhline(0.0, color="0.6", linewidth=0.8)
        ax.plot(t, _finite(errors[f"{name}_error"]), color=_ESTIMATE, linewidth=1.5)
        ax.set_ylabel(label)
        _dress(ax, t, resp, times, first=i == 0, legend=False)
    axes[-1].set_xlabel("time t [s]")
    title = (
        "Figure 6. Estimator generated state tracking errors\n"
        r"$\hat{x} - x$ of the time-varying Luenberger observer, section 4.2"
    )
    return _finish(fig, title, _scenario_note(scenario), resp)


# -- analysis figures ------------------------------------------------------------------------
def rank_margin_curve(report, t) -> np.ndarray:
    """s(t) = sign(det M(t)) sigma_min(t) / max_t sigma_max(t) of a sampled rank report.

    The sampled counterpart of the quantity :func:`bbtool.paper.silverman.uniform_rank` scans:
    unit-free, in [-1, 1], zero exactly where M(t) loses rank (its sign changes there,
    for a simple zero of det M).  NaN where the report is not finite.

    Parameters
    ----------
    report : RankReport
        The sampled rank report (:func:`bbtool.paper.silverman.rank_report`).
    t : ndarray
        Its sample times [s].

    Returns
    -------
    ndarray
        s(t), the shape of ``t`` (dimensionless).
    """
    shape = np.shape(t)
    sigma = _finite(np.broadcast_to(report.sigma_min, shape))
    scale = np.nanmax(_finite(np.broadcast_to(report.sigma_max, shape)), initial=0.0)
    sign = np.sign(_finite(np.broadcast_to(report.det, shape)))
    sign = np.where(sign == 0, 1.0, sign)
    return sign * sigma / scale if scale > 0 else np.full(shape, np.nan)


def rank_verdict_text(verdict, label: str) -> str:
    """"controllable (margin 0.0243)" or "not observable: rank lost at t = 2.027, 2.17 s".

    Parameters
    ----------
    verdict : UniformRankVerdict
        The verdict of :func:`bbtool.paper.silverman.uniform_rank`.
    label : str
        The property's name (``"controllable"``, ``"observable"``).

    Returns
    -------
    str
        The verdict in words, with its margin or the rank-loss times [s].
    """
    if verdict.uniform:
        return f"{label} (margin {verdict.margin:.3g})"
    times = ", ".join(f"{x:.4g}" for x in verdict.singular_times)
    return f"not {label}: rank lost at t = {times} s"


#: (matrix, label in the verdict, colour) of the two axes of :func:`figure_rank`.
_RANK_AXES = (("C", "controllable", "tab:blue"), ("O", "observable", "tab:green"))


@styled
def figure_rank(
    t, ctrb_report, obsv_report, *, maneuver=None, verdicts=None, curves=None
) -> Figure:
    """The Silverman-Meadows tests of section 4 along the nominal, C and O on their own axes.

    Top: the controllability matrix C = [b, (A - d/dt) b, ..., (A - d/dt)^3 b] of the
    linearization eq. (8); bottom: the observability matrix O.  Each axes draws, at the
    samples, the signed scaled smallest singular value s(t) (unit-free, zero where the
    rank is lost) on a linear axis around zero: the function the verdict scanned
    (``curves``, :func:`bbtool.paper.silverman.verdict_curve`), whose smallest |s| is the
    verdict's margin, else sign(det) sigma_min / max sigma_max of the report
    (:func:`rank_margin_curve`).  The rank losses located by
    :func:`bbtool.paper.silverman.uniform_rank` (``verdicts``) are dashed lines with a marker on
    the zero line, where they are.  The title states each verdict with its margin or its
    rank-loss times [s], as the legend does.

    Parameters
    ----------
    t : array
        The times [s] of the reports.
    ctrb_report, obsv_report : RankReport
        As returned by :func:`bbtool.studies.tables.rank_table` (either may be None to omit it).
    maneuver : Maneuver or Reference, optional
        Draw t_i and t_f.
    verdicts : (UniformRankVerdict, UniformRankVerdict), optional
        The controllability and observability verdicts of
        :func:`bbtool.paper.silverman.uniform_rank`.
    curves : (array, array), optional
        s(t) of C and of O at ``t`` as the verdicts define it
        (``bbtool.studies.tables.verdict_curves``).

    Returns
    -------
    Figure
        The figure (two axes).
    """
    t = np.asarray(t, dtype=float)
    times = None if maneuver is None else (float(maneuver.t_i), float(maneuver.t_f))
    shown = [
        (report, spec, None if verdicts is None else verdicts[k],
         None if curves is None else _finite(curves[k]))
        for k, (report, spec) in enumerate(zip((ctrb_report, obsv_report), _RANK_AXES,
                                               strict=True))
        if report is not None
    ]
    fig = Figure(figsize=(7.5, 3.0 + 2.4 * len(shown)))
    axes = np.atleast_1d(fig.subplots(max(len(shown), 1), 1, sharex=True, squeeze=False)[:, 0])
    words = []
    for ax, (report, (name, label, color), verdict, s) in zip(axes, shown, strict=False):
        what = "the verdict's scaling" if s is not None else "the report's scaling"
        if s is None:
            s = rank_margin_curve(report, t)
        ax.axhline(0.0, color="0.5", linewidth=0.9)
        ax.plot(t, s, color=color, linewidth=1.5,
                label=rf"s(t) = sign(det {name}) $\sigma_{{min}}$ / $\sigma_{{ref}}$ ({what})")
        if verdict is not None:
            words.append(rank_verdict_text(verdict, label))
            if verdict.uniform:  # where the scan found the smallest |s|: the margin
                near = s[np.argmin(np.abs(t - verdict.worst_time))]
                ax.plot([verdict.worst_time], [np.copysign(verdict.margin, near)], marker="v",
                        color="k", markersize=6, ls="",
                        label=f"margin {verdict.margin:.3g} (smallest |s|) at t = "
                        f"{verdict.worst_time:.4g} s")
            for k, at in enumerate(verdict.singular_times):
                ax.axvline(at, color=_DIVERGED, linestyle="--", linewidth=1.1, zorder=1)
                ax.plot([at], [0.0], marker="o", color=_DIVERGED, markersize=5, ls="",
                        label=(f"rank loss located ({len(verdict.singular_times)}: t = "
                               + ", ".join(f"{x:.4g}" for x in verdict.singular_times)
                               + " s)") if k == 0 else None)
        finite = s[np.isfinite(s)]
        top = max(float(np.max(np.abs(finite), initial=0.0)), 1e-12)
        ax.set_ylim(min(-0.08 * top, 1.08 * float(np.min(finite, initial=0.0))), 1.08 * top)
        ax.set_ylabel(f"s(t) of {name}  [unit-free]")
        ax.set_title(
            f"{'controllability' if name == 'C' else 'observability'} matrix {name}(t)",
            fontsize=9.5, loc="left",
        )
        _dress(ax, t, None, times, first=ax is axes[0])
    axes[-1].set_xlabel("time t [s]")
    verdict_text = (
        "full rank at every t <=> uniformly controllable / observable"
        if not words else f"verdict on [0, {t[-1]:g}] s: " + "\n".join(words)
    )
    return _finish(
        fig,
        "Silverman–Meadows rank tests along the nominal (section 4, linearization eq. (8))\n"
        + verdict_text,
    )


_GAIN_UNITS = {
    "k1": "k1 [N m/m]",
    "k2": "k2 [N m s/m]",
    "k3": "k3 [N m/rad]",
    "k4": "k4 [N m s/rad]",
    "h1": "h1 [1/s]",
    "h2": "h2 [1/s$^2$]",
    "h3": "h3 [rad/(m s)]",
    "h4": "h4 [rad/(m s$^2$)]",
}

#: Title and colour of the columns of :func:`figure_gains`, by gain family.
_GAIN_FAMILIES = {
    "k": ("state feedback k(t), section 4.1", "tab:blue"),
    "h": ("observer H(t), section 4.2", "tab:green"),
}


@styled
def figure_gains(
    columns: Mapping[str, Sequence[float]], design: str = "paper", *, maneuver=None
) -> Figure:
    """The time-varying gains: k1..k4 of section 4.1 (left) and h1..h4 of section 4.2 (right).

    ``columns`` is the table of :func:`bbtool.studies.tables.gains_table` (``t``, ``k1``..``k4``,
    ``h1``..``h4``; either family may be absent).  Each gain has its own axis.

    Parameters
    ----------
    columns : mapping of str to sequence of float
        The gains table (``t`` [s], gains in SI units).
    design : str, optional
        The design's name, for the title.
    maneuver : Maneuver, optional
        When given, dashed vertical lines mark its t_i and t_f.

    Returns
    -------
    Figure
        The figure, one axis per gain.
    """
    t = np.asarray(columns["t"], dtype=float)
    families = [f for f in ("k", "h") if any(f"{f}{i}" in columns for i in range(1, 5))]
    times = None if maneuver is None else (float(maneuver.t_i), float(maneuver.t_f))
    fig = Figure(figsize=(8.0 if len(families) > 1 else 5.0, 7.0))
    axes = np.asarray(fig.subplots(4, max(len(families), 1), sharex=True, squeeze=False))
    for j, family in enumerate(families):
        head, color = _GAIN_FAMILIES[family]
        axes[0, j].set_title(head, fontsize=10)
        for i in range(4):
            ax, name = axes[i, j], f"{family}{i + 1}"
            if name in columns:
                ax.plot(t, _finite(columns[name]), color=color, linewidth=1.4)
            ax.set_ylabel(_GAIN_UNITS[name], fontsize=9)
            ax.ticklabel_format(axis="y", useOffset=False)
            _dress(ax, t, None, times, first=False, legend=False)
        axes[-1, j].set_xlabel("time t [s]")
    return _finish(
        fig,
        f"Time-varying gains along the nominal ({design} design)\n"
        + (
            r"$k = R^{-1} b^T P_c(t)$, $H = P_f(t)\, c^T V^{-1}$ (Riccati equations)"
            if design == "lqr"
            else r"$\det(\lambda I - A + b\,k^T) = p(\lambda)$, "
            r"$\det(\lambda I - A + H c) = q(\lambda)$"
        ),
    )
