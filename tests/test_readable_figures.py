"""Figures that read at a glance, checked on the figure objects.

``resp.plot()`` on bbtool's responses (a ``TimeResponseData`` subclass, nothing set on
python-control's own class) is sized to its axes; ``plot_tracking`` takes t_i, t_f from
the reference and puts one unit on each axes; ``rank.png`` draws the function its verdict
scanned, with the verdicts and their times in the title as in the legend; the heat maps
have colour legends; the category colours are the Okabe-Ito palette, told apart by
colour-blind viewers (CIELAB distances computed here, under simulated colour blindness);
the study titles state design, controller, noise and mismatch.
"""

import itertools
import re
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import control as ct  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import bbtool as bb  # noqa: E402
from bbtool.base.parameters import Maneuver  # noqa: E402
from bbtool.paper.silverman import verdict_curve  # noqa: E402
from bbtool.plots import studies  # noqa: E402
from bbtool.plots.closed_loop import plot_tracking  # noqa: E402
from bbtool.sim.response import LoopResponse  # noqa: E402
from bbtool.studies.atlas import CRITERIA, AtlasResult  # noqa: E402
from bbtool.studies.scenarios import Scenario  # noqa: E402
from bbtool.studies.sweep import run_sweep  # noqa: E402
from bbtool.studies.tables import rank_table  # noqa: E402

T = np.linspace(0.0, 8.0, 801)  # 0.01 s apart: r*' is below 1e-9 of its peak at 5.49 s


@pytest.fixture(scope="module")
def nominal():
    return bb.NominalTrajectory(bb.PlantParameters(), bb.Maneuver())


@pytest.fixture(scope="module")
def resp(nominal):
    loop = bb.state_feedback_loop(nominal, feedback=bb.StateFeedback(nominal))
    return bb.simulate(loop, T, bb.initial_state(loop, nominal, x0=[0.9, 0, 0.1, 0]))


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


# -- resp.plot() and plot_tracking -----------------------------------------------------------
def test_responses_are_a_subclass_and_python_controls_class_is_untouched(resp):
    assert isinstance(resp, ct.TimeResponseData) and type(resp) is LoopResponse
    assert type(resp.fine) is LoopResponse and resp.fine.fine is None
    for name in ("diverged", "diverged_at", "divergence", "fine", "reference"):
        assert not hasattr(ct.TimeResponseData(T, np.zeros((1, T.size)), issiso=False), name)
    assert resp.diverged is False and resp.reference.t_f == 5.5


def test_resp_plot_gives_every_output_a_readable_strip(resp):
    plot = resp.plot()
    fig = plot.figure
    rows = len(resp.output_labels)
    assert plot.axes.shape == (rows, 1)
    width, height = fig.get_size_inches()
    assert height >= 1.3 * rows and width >= 6.4  # 640 x 480 for 10 axes before
    fig.canvas.draw()
    heights = [ax.get_window_extent().height / fig.dpi for ax in plot.axes.ravel()]
    assert min(heights) >= 0.6, heights  # inches of plot per output
    for ax, name in zip(plot.axes.ravel(), resp.output_labels, strict=True):
        np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), resp.outputs[name])


def test_resp_plot_on_given_axes_leaves_the_figure_alone(resp):
    fig, axes = plt.subplots(len(resp.output_labels), 1, figsize=(3.0, 2.0), squeeze=False)
    resp.plot(ax=axes)
    assert tuple(fig.get_size_inches()) == (3.0, 2.0)


def _vertical_lines(ax):
    return sorted(
        float(line.get_xdata()[0]) for line in ax.get_lines()
        if len(line.get_xdata()) == 2 and line.get_xdata()[0] == line.get_xdata()[1]
    )


def test_plot_tracking_takes_t_i_and_t_f_from_the_reference(resp):
    # read off the samples, the last nonzero r*' is at 5.48 s: t_f would show as 5.49 s
    speed = np.abs(resp.outputs["r_ref_dot"])
    assert T[np.flatnonzero(speed > 1e-9 * speed.max())[-1] + 1] == pytest.approx(5.49)
    for fig in (plot_tracking(resp), resp.plot_tracking()):
        for ax in fig.axes:
            assert _vertical_lines(ax) == [2.0, 5.5]
        notes = [text.get_text() for text in fig.axes[0].texts]
        assert notes == ["$t_i$ = 2 s", "$t_f$ = 5.5 s"]
        assert fig.axes[-1].get_xticks().max() >= 5.5


UNIT = re.compile(r"\[([^\]]+)\]")


def test_plot_tracking_has_one_unit_per_axes(resp):
    fig = plot_tracking(resp)
    units = [UNIT.findall(ax.get_ylabel()) for ax in fig.axes]
    assert units == [["m"], ["rad"], ["N m"], ["m"], ["rad"]]
    for ax in fig.axes:  # no line on an axes says it is in another unit
        labels = [line.get_label() for line in ax.get_lines()]
        assert all(set(UNIT.findall(label)) <= set(UNIT.findall(ax.get_ylabel()))
                   for label in labels)


# -- rank.png --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fast_ranks():
    """r 0.8 -> 0.3 m in 1.5 s: controllable, observability lost twice (2.027, 2.170 s)."""
    return rank_table(reference=Maneuver(t_f=3.5), samples=400)


def _times(values) -> str:
    return ", ".join(f"{x:.4g}" for x in values)


def test_rank_figure_states_the_verdicts_of_the_report(fast_ranks):
    summary = fast_ranks.summary
    assert summary["controllable"] and not summary["observable"]
    assert len(summary["obsv_singular_times"]) == 2
    fig = fast_ranks.figure()
    ctrb_ax, obsv_ax = fig.axes
    assert "C(t)" in ctrb_ax.get_title(loc="left") and "O(t)" in obsv_ax.get_title(loc="left")
    title = fig._suptitle.get_text()
    lost = f"not observable: rank lost at t = {_times(summary['obsv_singular_times'])} s"
    kept = f"controllable (margin {summary['ctrb_margin']:.3g})"
    assert lost in title and kept in title and "not controllable" not in title
    # the legend says what the title says, and the losses are drawn where they are
    labels = {line.get_label(): line for line in obsv_ax.get_lines()}
    (loss,) = [line for label, line in labels.items() if label.startswith("rank loss")]
    assert _times(summary["obsv_singular_times"]) in loss.get_label()
    assert loss.get_label().startswith("rank loss located (2: ")
    np.testing.assert_array_equal(loss.get_xdata(), summary["obsv_singular_times"][:1])
    np.testing.assert_array_equal(loss.get_ydata(), [0.0])
    assert [x for x in _vertical_lines(obsv_ax) if 2.01 < x < 2.2] == pytest.approx(
        summary["obsv_singular_times"], abs=1e-12)
    ctrb_labels = [line.get_label() for line in ctrb_ax.get_lines()]
    assert not any(label.startswith("rank loss") for label in ctrb_labels)
    assert any(f"margin {summary['ctrb_margin']:.3g}" in label for label in ctrb_labels)


def test_rank_figure_uses_a_readable_linear_range(fast_ranks):
    fig = fast_ranks.figure()
    for ax in fig.axes:
        assert ax.get_yscale() == "linear"
        low, high = ax.get_ylim()
        curve = ax.get_lines()[1].get_ydata()  # after the zero line
        assert low < 0.0 < high and -1.2 <= low and high <= 1.2
        span = np.nanmax(curve) - min(np.nanmin(curve), 0.0)
        assert span >= 0.8 * (high - low)  # the data fill the axes: no decades of nothing


def test_the_drawn_curve_is_the_function_the_verdict_scanned(fast_ranks):
    t = fast_ranks.table["t"]
    ctrb, obsv = fast_ranks.verdicts
    model = bb.BallBeamLTV(fast_ranks.nominal)
    s_c = verdict_curve(model, ctrb, t)
    fig = fast_ranks.figure()
    np.testing.assert_array_equal(fig.axes[0].get_lines()[1].get_ydata(), s_c)
    # the margin is the smallest |s| the scan found: no sample of the curve is below it
    assert np.min(np.abs(s_c)) >= ctrb.margin * (1 - 1e-9)
    # ... and it found it where s is smallest: just after t_i, where the matrices jump
    (just_after,) = verdict_curve(model, ctrb, [ctrb.worst_time])
    assert abs(just_after) == pytest.approx(ctrb.margin, rel=1e-6)
    # s changes sign across each located rank loss of O
    for at in obsv.singular_times:
        before, after = verdict_curve(model, obsv, [at - 2e-3, at + 2e-3])
        assert before * after < 0.0, at


# -- heat maps, palette, titles ---------------------------------------------------------------
@pytest.fixture(scope="module")
def small_sweep():
    scenario = Scenario(samples=41)
    return run_sweep(scenario, np.linspace(-0.6, 0.1, 4), np.linspace(-0.6, 0.6, 5))


def _legend_labels(fig):
    return [text.get_text() for legend in fig.legends for text in legend.get_texts()]


def test_sweep_heat_maps_have_colour_legends_and_a_labelled_contour(small_sweep):
    fig = studies.figure_sweep(small_sweep)
    outcome_ax, error_ax, bar_ax = fig.axes
    assert "log10" in bar_ax.get_ylabel()  # the colorbar of the error map
    assert error_ax.collections[0].colorbar is not None
    labels = _legend_labels(fig)
    counts = {name: int(np.sum(small_sweep.outcome == code))
              for code, name in studies.OUTCOMES.items()}
    for name, count in counts.items():
        assert f"{name} ({count})" in labels
    contours = [c for c in error_ax.collections if hasattr(c, "allsegs")]
    drawn = bool(contours) and any(len(seg) for seg in contours[0].allsegs[0])
    assert drawn == any(label.startswith("error = tolerance") for label in labels)
    assert drawn  # this grid has both outcomes, so the boundary shows


def test_compare_regions_have_a_colour_legend(small_sweep, resp):
    rows = [{"design": d, "fraction_converged_mismatch": None} for d in ("paper", "ltv")]
    comparison = SimpleNamespace(
        rows=rows, responses={"paper": resp, "ltv": resp},
        sweeps={"paper": small_sweep, "ltv": small_sweep},
        scenarios={"paper": small_sweep.scenario, "ltv": small_sweep.scenario},
    )
    fig = studies.figure_compare(comparison)
    assert set(_legend_labels(fig)) == {"converged", "not converged", "diverged"}
    title = fig._suptitle.get_text()
    assert "paper, ltv" in title and "state feedback" in title and "no noise" in title


def _linear(channel):
    c = np.asarray(channel, dtype=float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


#: Machado, Oliveira and Fernandes (2009), severity 1, on linear RGB.
CVD = {
    "normal": np.eye(3),
    "protanopia": np.array([[0.152286, 1.052583, -0.204868], [0.114503, 0.786281, 0.099216],
                            [-0.003882, -0.048116, 1.051998]]),
    "deuteranopia": np.array([[0.367322, 0.860646, -0.227968], [0.280085, 0.672501, 0.047413],
                              [-0.011820, 0.042940, 0.968881]]),
}


def _lab(hex_color: str, vision: str) -> np.ndarray:
    rgb = np.clip(CVD[vision] @ _linear([int(hex_color[i:i + 2], 16) / 255 for i in (1, 3, 5)]),
                  0.0, 1.0)
    xyz = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722],
                    [0.0193, 0.1192, 0.9505]]) @ rgb / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


OKABE_ITO = {"#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00", "#CC79A7",
             "#000000"}


@pytest.mark.parametrize("palette", ["atlas", "outcomes"])
def test_category_colours_are_okabe_ito_and_distinct_to_colour_blind_eyes(palette):
    colors = ([c for label, c in studies._REGIONS if label is not None] if palette == "atlas"
              else list(studies._OUTCOME_COLORS))
    assert len(set(colors)) == len(colors)
    assert set(colors) - OKABE_ITO <= {"#DDDDDD"}  # one neutral grey: infeasible
    for vision in CVD:
        for a, b in itertools.combinations(colors, 2):
            distance = np.linalg.norm(_lab(a, vision) - _lab(b, vision))
            assert distance >= 20.0, (vision, a, b, distance)


def test_atlas_draws_its_regions_in_the_palette_with_a_legend():
    r_final, duration = np.array([0.3, 0.5]), np.array([1.0, 2.0, 3.5])
    shape = (r_final.size, duration.size)
    verdicts = {c: np.ones(shape, dtype=bool) for c in CRITERIA}
    verdicts["feasible"][0, 0] = False
    verdicts["converged"][1, 1] = False
    result = AtlasResult(r_final=r_final, duration=duration, verdicts=verdicts,
                         controller="state", design="paper", max_gain=100.0)
    fig = studies.figure_atlas(result)
    labels = _legend_labels(fig)
    assert "infeasible planning (1)" in labels and "does not converge (1)" in labels
    assert "passes everything (4)" in labels
    mesh = fig.axes[0].collections[0]
    rgba = np.asarray(mesh.to_rgba(mesh.get_array())).reshape(-1, 4)
    drawn = {matplotlib.colors.to_hex(c).upper() for c in rgba}
    assert drawn == {"#DDDDDD", "#F0E442", "#009E73"}
    title = fig.axes[0].get_title()
    assert "state feedback, paper design" in title and "no noise" in title


def test_sweep_title_states_design_controller_noise_and_mismatch(small_sweep):
    title = studies.figure_sweep(small_sweep)._suptitle.get_text()
    assert "state feedback" in title and "paper design" in title
    assert "ideal plant (no mismatch, no noise)" in title


def test_montecarlo_title_states_design_controller_noise_and_mismatch():
    from bbtool.loops.rig import Rig
    from bbtool.studies.montecarlo import MonteCarlo, parse_spread, run_montecarlo

    scenario = Scenario(controller="output", design="ltv", samples=41,
                        rig=Rig(noise_std=1e-3))
    study = MonteCarlo(scenario, runs=2, spreads=(parse_spread("m=5%"),), seed=7)
    fig = studies.figure_montecarlo(run_montecarlo(study))
    title = fig._suptitle.get_text()
    assert "output feedback, ltv design" in title and "seed 7" in title
    assert "plants drawn within m=5%" in title and "noise on r 0.001 m" in title
