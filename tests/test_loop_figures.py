"""Figures 4-6, the rank and gains figures, and the GIF animation (bbtool.plots.closed_loop,
bbtool.plots.animation).

The drawn line data are compared with the response data they must show; the estimation
errors of Figure 6 are recomputed here from the response outputs.
"""

import io
import os
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.animation as manimation  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from PIL import Image  # noqa: E402

from bbtool.base.errors import OutputError, ParameterError  # noqa: E402
from bbtool.base.parameters import Maneuver  # noqa: E402
from bbtool.base.poles import DEFAULT_OBSERVER_POLES, PAPER_POLES  # noqa: E402
from bbtool.paper.references import Harmonic  # noqa: E402
from bbtool.plots.animation import animate, frame_times  # noqa: E402
from bbtool.plots.closed_loop import (  # noqa: E402
    figure_4,
    figure_5,
    figure_6,
    figure_gains,
    figure_rank,
    format_pole,
    maneuver_times,
    plot_tracking,
)
from bbtool.studies.scenarios import Scenario, run_scenario  # noqa: E402
from bbtool.studies.tables import gain_columns, rank_columns  # noqa: E402

SAMPLES = 201
STATES = ("r", "r_dot", "theta", "theta_dot")
HATS = ("r_hat", "r_dot_hat", "theta_hat", "theta_dot_hat")


@pytest.fixture(scope="module")
def state_run():
    scenario = Scenario(samples=SAMPLES)
    return scenario, run_scenario(scenario)


@pytest.fixture(scope="module")
def output_run():
    scenario = Scenario(controller="output", samples=SAMPLES)
    return scenario, run_scenario(scenario)


@pytest.fixture(scope="module")
def diverged_run():
    scenario = Scenario(samples=SAMPLES, poles=(-0.2,) * 4, x0=(0.8, 0.0, 1.2, 3.0))
    resp = run_scenario(scenario)
    assert resp.diverged
    return scenario, resp


def line_by_label(ax, fragment):
    matches = [line for line in ax.get_lines() if fragment in line.get_label()]
    assert len(matches) == 1, [line.get_label() for line in ax.get_lines()]
    return matches[0]


def vertical_lines(ax):
    """x positions of the vertical lines (axvline) of an axis."""
    out = []
    for line in ax.get_lines():
        x = np.asarray(line.get_xdata(), dtype=float)
        if x.size == 2 and x[0] == x[1] and line.get_transform() is not ax.transData:
            out.append((float(x[0]), line))
    return out


def render(fig):
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    data = buffer.getvalue()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return Image.open(io.BytesIO(data))


# -- Figures 4 and 5 -------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["state", "output"])
def test_loop_figure_lines_are_the_response(which, state_run, output_run):
    scenario, resp = state_run if which == "state" else output_run
    fig = (figure_4 if which == "state" else figure_5)(resp, scenario=scenario)
    assert isinstance(fig, Figure)
    axes = fig.get_axes()
    assert len(axes) == 3
    for ax, (name, ref) in zip(
        axes, [("r", "r_ref"), ("theta", "theta_ref"), ("tau", "tau_ref")], strict=True
    ):
        actual = line_by_label(ax, "closed loop")
        nominal = line_by_label(ax, "nominal")
        np.testing.assert_array_equal(actual.get_xdata(), resp.time)
        np.testing.assert_array_equal(actual.get_ydata(), resp.outputs[name])
        np.testing.assert_array_equal(nominal.get_ydata(), resp.outputs[ref])
        assert nominal.get_linestyle() == "--"
        assert ax.get_legend() is not None
        assert "[" in ax.get_ylabel() and "]" in ax.get_ylabel()  # a unit
    assert "[s]" in axes[-1].get_xlabel()
    title = fig._suptitle.get_text()
    if which == "state":
        assert "Figure 4" in title and "feedback controller based on approximate" in title
        assert all("estimate" not in line.get_label() for ax in axes for line in ax.get_lines())
    else:
        assert "Figure 5" in title and "output feedback controller" in title
        np.testing.assert_array_equal(
            line_by_label(axes[0], "estimate").get_ydata(), resp.outputs["r_hat"]
        )
        np.testing.assert_array_equal(
            line_by_label(axes[1], "estimate").get_ydata(), resp.outputs["theta_hat"]
        )
    assert "eq." in title or "section" in title
    assert "diverged" not in title
    render(fig)


def test_loop_figure_marks_t_i_and_t_f(state_run):
    scenario, resp = state_run
    for ax in figure_4(resp, scenario=scenario).get_axes():
        xs = sorted(x for x, line in vertical_lines(ax))
        assert xs == [scenario.maneuver.t_i, scenario.maneuver.t_f]
        assert all(line.get_linestyle() == "--" for _, line in vertical_lines(ax))


def test_maneuver_times_without_the_maneuver(state_run):
    scenario, resp = state_run
    dt = resp.time[1] - resp.time[0]
    t_i, t_f = maneuver_times(resp)
    assert abs(t_i - scenario.maneuver.t_i) <= dt and abs(t_f - scenario.maneuver.t_f) <= dt
    # and a figure built without scenario or maneuver draws them there
    xs = sorted(x for x, _ in vertical_lines(figure_4(resp).get_axes()[0]))
    assert xs == [t_i, t_f]


def test_plot_tracking_of_a_reference_draws_it_and_its_window():
    """One tracking figure for any reference: lines, errors, t_i/t_f and title from it."""
    reference = Harmonic(r_init=0.5, amplitude=0.05, period=2.0, t_i=1.0, t_f=2.5)
    scenario = Scenario(maneuver=Maneuver(r_init=0.5), reference=reference, t_end=4.0,
                        samples=81, x0=(0.52, 0.0, 0.02, 0.0))
    resp = run_scenario(scenario)
    fig = plot_tracking(resp, scenario=scenario)
    r_ax, theta_ax, tau_ax, r_error_ax, theta_error_ax = fig.get_axes()
    out = resp.outputs
    for ax, name in ((r_ax, "r"), (theta_ax, "theta"), (tau_ax, "tau")):
        np.testing.assert_array_equal(line_by_label(ax, "closed loop").get_ydata(), out[name])
        np.testing.assert_array_equal(line_by_label(ax, "nominal").get_ydata(),
                                      out[f"{name}_ref"])
    # the reference in closed form: at rest before t_i, the pure sinusoid after t_f
    t, drawn = resp.time, line_by_label(r_ax, "nominal").get_ydata()
    np.testing.assert_allclose(drawn[t <= 1.0], 0.5, atol=1e-9)
    late = t >= 2.5
    np.testing.assert_allclose(drawn[late], 0.5 + 0.05 * np.sin(np.pi * (t[late] - 1.0)),
                               atol=1e-9)
    np.testing.assert_allclose(line_by_label(r_error_ax, "r - r").get_ydata(),
                               np.subtract(out["r"], out["r_ref"]))
    np.testing.assert_allclose(line_by_label(theta_error_ax, "theta").get_ydata(),
                               np.subtract(out["theta"], out["theta_ref"]))
    for ax in fig.get_axes():
        assert sorted(x for x, _ in vertical_lines(ax)) == [1.0, 2.5]
    title = fig._suptitle.get_text()
    assert title.startswith("Closed loop against its nominal")
    assert title.endswith("tracking " + reference.describe())
    assert plot_tracking(resp, scenario=scenario, title="mine")._suptitle.get_text() == "mine"


def test_diverged_run_is_drawn_up_to_the_divergence(diverged_run):
    scenario, resp = diverged_run
    fig = figure_4(resp, scenario=scenario)
    title = fig._suptitle.get_text()
    assert f"diverged at t = {resp.diverged_at:.4g} s" in title
    for ax in fig.get_axes():
        actual = line_by_label(ax, "closed loop")
        x = np.asarray(actual.get_xdata())
        assert x[-1] <= resp.diverged_at
        assert np.isfinite(np.asarray(actual.get_ydata(), dtype=float)).all()
        assert resp.diverged_at in [x for x, _ in vertical_lines(ax)]  # the red line
        lo, hi = ax.get_xlim()
        assert lo == 0.0 and resp.diverged_at < hi < 1.1 * resp.diverged_at
    render(fig)


def test_non_finite_samples_are_gaps_not_spikes(state_run):
    scenario, resp = state_run
    fig = figure_4(resp, scenario=scenario)
    assert np.isfinite(np.asarray(line_by_label(fig.get_axes()[0], "closed").get_ydata())).all()
    from bbtool.plots.closed_loop import _finite

    values = _finite([1.0, np.inf, np.nan, -np.inf, 2.0])
    assert values[0] == 1.0 and values[-1] == 2.0 and np.isnan(values[1:4]).all()


# -- Figure 6 --------------------------------------------------------------------------------
def test_figure_6_shows_the_four_estimation_errors(output_run):
    scenario, resp = output_run
    fig = figure_6(resp, scenario=scenario)
    axes = fig.get_axes()
    assert len(axes) == 4
    curves = []
    assert "Figure 6" in fig._suptitle.get_text()
    assert "Estimator generated state tracking errors" in fig._suptitle.get_text()
    for ax, state, hat, unit in zip(
        axes, STATES, HATS, ("[m]", "[m/s]", "[rad]", "[rad/s]"), strict=True
    ):
        (curve,) = [line for line in ax.get_lines() if len(line.get_xdata()) == resp.time.size]
        expected = np.asarray(resp.outputs[hat]) - np.asarray(resp.outputs[state])
        np.testing.assert_array_equal(curve.get_ydata(), expected)
        assert ax.get_ylabel().endswith(unit)
        curves.append(np.asarray(curve.get_ydata()))
    # the errors start at x_hat(0) - x(0) = x*(0) - x(0) = (-0.05, 0, -0.05, 0) and decay
    np.testing.assert_allclose([c[0] for c in curves], [-0.05, 0.0, -0.05, 0.0], atol=1e-12)
    assert all(abs(c[-1]) < 1e-3 * max(np.max(np.abs(c)), 1e-300) for c in curves)
    render(fig)


def test_figure_6_refuses_a_state_feedback_run(state_run):
    with pytest.raises(ParameterError, match="output-feedback run"):
        figure_6(state_run[1])


# -- rank and gains figures ------------------------------------------------------------------
def test_figure_rank_draws_the_reports(paper_nominal):
    """Without verdicts: C and O on their own axes, s(t) of each report (computed here)."""
    t = np.linspace(0.0, 8.0, 300)
    _, ctrb, obsv = rank_columns(paper_nominal, t)
    fig = figure_rank(t, ctrb, obsv, maneuver=paper_nominal.maneuver)
    top, bottom = fig.get_axes()
    assert top.get_yscale() == "linear" and bottom.get_yscale() == "linear"
    for ax, report in ((top, ctrb), (bottom, obsv)):
        expected = np.sign(report.det) * report.sigma_min / np.max(report.sigma_max)
        np.testing.assert_allclose(line_by_label(ax, "s(t)").get_ydata(), expected,
                                   rtol=1e-15)
        assert "report's scaling" in line_by_label(ax, "s(t)").get_label()
    assert "Silverman" in fig._suptitle.get_text() and "eq. (8)" in fig._suptitle.get_text()
    render(fig)
    # one report alone: one axes, with its zero line and its curve
    alone = figure_rank(t, ctrb, None).get_axes()
    assert len(alone) == 1 and len(alone[0].get_lines()) == 2


def test_figure_gains_draws_every_gain(paper_nominal):
    t = np.linspace(0.0, 8.0, 161)
    columns = gain_columns(paper_nominal, t, PAPER_POLES, DEFAULT_OBSERVER_POLES, "ltv")
    fig = figure_gains(columns, design="ltv")
    axes = fig.get_axes()
    assert len(axes) == 8
    by_label = {ax.get_ylabel().split()[0]: ax for ax in axes}
    assert sorted(by_label) == [f"h{i}" for i in range(1, 5)] + [f"k{i}" for i in range(1, 5)]
    for name, ax in by_label.items():
        (line,) = ax.get_lines()
        np.testing.assert_array_equal(line.get_xdata(), t)
        np.testing.assert_array_equal(line.get_ydata(), columns[name])
    assert "ltv design" in fig._suptitle.get_text()
    render(fig)
    only_k = {k: v for k, v in columns.items() if not k.startswith("h")}
    assert len(figure_gains(only_k).get_axes()) == 4


def test_format_pole():
    assert format_pole(-2.0) == "-2"
    assert format_pole(complex(-2, 1)) == "-2+1j"
    assert format_pole(complex(-2.5, -0.5)) == "-2.5-0.5j"
    assert complex(format_pole(complex(-2.5, -0.5))) == complex(-2.5, -0.5)


def test_figures_do_not_use_pyplot():
    code = (
        "import sys, bbtool.plots.closed_loop, bbtool.plots.animation\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n"
        "print('ok')"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr


# -- animation -------------------------------------------------------------------------------
def test_gif_is_a_valid_multi_frame_image(tmp_path, state_run):
    scenario, resp = state_run
    path = tmp_path / "run.gif"
    assert animate(resp, scenario.nominal(), path, fps=4, dpi=50) == str(path)
    expected = frame_times(resp.time[0], resp.time[-1], 4)
    assert expected.size == 33
    with Image.open(path) as image:
        assert image.format == "GIF"
        assert image.n_frames == expected.size
        assert image.size == (240, 140)  # 4.8 x 2.8 inches at 50 dpi
        image.seek(0)
        first = np.asarray(image.convert("RGB"))
        image.seek(image.n_frames - 1)
        last = np.asarray(image.convert("RGB"))
    assert not np.array_equal(first, last)  # the ball moved
    assert os.listdir(tmp_path) == ["run.gif"]


def test_gif_of_a_diverged_run_without_nominal(tmp_path, diverged_run):
    _, resp = diverged_run
    path = tmp_path / "d.gif"
    animate(resp, None, path, fps=50, dpi=40)
    with Image.open(path) as image:
        assert image.n_frames == frame_times(resp.time[0], resp.time[-1], 50).size


def test_failing_gif_write_leaves_nothing_behind(tmp_path, state_run, monkeypatch):
    _, resp = state_run

    def broken_finish(self):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(manimation.PillowWriter, "finish", broken_finish)
    with pytest.raises(OutputError, match="no space left"):
        animate(resp, None, tmp_path / "new.gif", fps=2, dpi=30)
    assert os.listdir(tmp_path) == []
    old = tmp_path / "old.gif"
    old.write_bytes(b"previous")
    with pytest.raises(OutputError):
        animate(resp, None, old, fps=2, dpi=30)
    assert os.listdir(tmp_path) == ["old.gif"] and old.read_bytes() == b"previous"


def test_interrupted_gif_write_leaves_nothing_behind(tmp_path, state_run, monkeypatch):
    _, resp = state_run

    def interrupted(self, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(manimation.PillowWriter, "grab_frame", interrupted)
    with pytest.raises(KeyboardInterrupt):
        animate(resp, None, tmp_path / "x.gif", fps=2, dpi=30)
    assert os.listdir(tmp_path) == []


def test_animation_refuses_bad_paths_and_fps(tmp_path, state_run):
    _, resp = state_run
    with pytest.raises(OutputError, match=".gif"):
        animate(resp, None, tmp_path / "x.png")
    with pytest.raises(OutputError, match="does not exist"):
        animate(resp, None, tmp_path / "missing" / "x.gif")
    for fps in (0, -1, 100, "fast"):
        with pytest.raises(ParameterError, match="fps"):
            animate(resp, None, tmp_path / "x.gif", fps=fps)
    assert os.listdir(tmp_path) == []
