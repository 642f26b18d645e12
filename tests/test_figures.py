"""Figures 2 and 3 of the paper (bbtool.plots.planning): they draw the table they are given.

The table comes from the planners here (eq. (4)-(7)); its drawn content is checked against
the planners and the centripetal force against its closed form m r* (theta_a*')^2.
"""

import io

import numpy as np
import pytest
from matplotlib.figure import Figure

from bbtool.base.errors import ParameterError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.paper.exact import exact_angle
from bbtool.paper.planning import NominalTrajectory
from bbtool.plots.planning import figure_2, figure_3

NOMINAL = NominalTrajectory(PlantParameters(), Maneuver())


def planning_table(t_end=8.0, samples=401):
    t = np.linspace(0.0, t_end, samples)
    table = NOMINAL.table(t)
    table["theta_exact"] = exact_angle(NOMINAL.plant, NOMINAL.maneuver, t)
    return table


def line(ax, fragment):
    (match,) = [ln for ln in ax.get_lines() if fragment in ln.get_label()]
    return match.get_xdata(), match.get_ydata()


def png_size(fig):
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=50)
    data = buffer.getvalue()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


@pytest.fixture(scope="module")
def fig2():
    return figure_2(planning_table(), NOMINAL.maneuver)


@pytest.fixture(scope="module")
def fig3():
    return figure_3(planning_table(), NOMINAL.maneuver)


def test_figure_2_plots_r_and_the_exact_angle(fig2):
    assert isinstance(fig2, Figure)
    ax_r, ax_theta = fig2.axes
    t, r = line(ax_r, "eq. (5)")
    np.testing.assert_allclose(t, np.linspace(0.0, 8.0, 401))
    np.testing.assert_allclose(r, NOMINAL.table(t)["r_ref"], rtol=0, atol=1e-15)
    assert r[0] == 0.8 and r[-1] == pytest.approx(0.3)
    t, theta = line(ax_theta, "eq. (4)")
    np.testing.assert_allclose(theta, exact_angle(NOMINAL.plant, NOMINAL.maneuver, t), atol=1e-12)
    assert np.max(np.abs(theta)) == pytest.approx(0.0646, abs=2e-4)
    assert "[m]" in ax_r.get_ylabel() and "[rad]" in ax_theta.get_ylabel()
    assert ax_theta.get_xlabel() == "time t [s]"
    assert "eq. (4)" in fig2.get_suptitle() and "Figure 2" in fig2.get_suptitle()
    assert ax_r.get_legend() is not None and ax_theta.get_legend() is not None


def test_figure_3_overlays_approximate_and_exact_and_shows_the_centripetal_force(fig3):
    ax_theta, ax_diff, ax_force = fig3.axes
    t, theta_a = line(ax_theta, "eq. (6)")
    _, theta = line(ax_theta, "eq. (4)")
    r, theta_a_ref, _ = NOMINAL.derivatives(t, 1)
    np.testing.assert_allclose(theta_a, theta_a_ref[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(theta, exact_angle(NOMINAL.plant, NOMINAL.maneuver, t), atol=1e-12)
    _, diff_mrad = line(ax_diff, "θ* − θ_a*")
    np.testing.assert_allclose(diff_mrad, 1e3 * (theta - theta_a), atol=1e-12)
    assert "[mrad]" in ax_diff.get_ylabel()
    _, force = line(ax_force, "m r*")
    m = NOMINAL.plant.m
    np.testing.assert_allclose(force, m * r[0] * theta_a_ref[1] ** 2, rtol=1e-12, atol=0)
    # "small centripetal force": at most ~0.15 % of the ball's weight
    assert 1e-3 < force.max() < 2e-3 < 0.01 * m * NOMINAL.plant.g
    assert "[N]" in ax_force.get_ylabel() and "[rad]" in ax_theta.get_ylabel()
    title = fig3.get_suptitle()
    assert "eq. (6)" in title and "eq. (4)" in title and "centripetal" in title


def test_figures_render_headless_to_png(fig2, fig3):
    assert png_size(fig2) == (350, 275)
    assert png_size(fig3) == (350, 350)


def test_the_figures_draw_exactly_the_table_they_are_given():
    table = planning_table(t_end=6.0, samples=13)
    table["theta_exact"] = table["theta_exact"] + 1e-3  # not what eq. (4) gives
    fig2, fig3 = figure_2(table), figure_3(table)
    t, theta = line(fig2.axes[1], "eq. (4)")
    np.testing.assert_array_equal(t, np.linspace(0.0, 6.0, 13))
    np.testing.assert_array_equal(theta, table["theta_exact"])
    np.testing.assert_array_equal(line(fig3.axes[0], "eq. (4)")[1], table["theta_exact"])
    np.testing.assert_array_equal(line(fig3.axes[2], "m r*")[1], table["centripetal_force"])
    # without a maneuver there are no t_i, t_f lines; with one, both are marked
    assert all(len(ax.get_lines()) <= 2 for ax in fig2.axes)
    marks = {ln.get_xdata()[0] for ln in figure_2(table, NOMINAL.maneuver).axes[0].get_lines()
             if ln.get_linestyle() == ":"}
    assert marks == {NOMINAL.maneuver.t_i, NOMINAL.maneuver.t_f}


def test_a_table_without_the_needed_columns_is_refused():
    table = NOMINAL.table(np.linspace(0.0, 8.0, 11))  # no theta_exact: not 'plan --exact'
    with pytest.raises(ParameterError, match="Figure 2 needs .* it lacks theta_exact$"):
        figure_2(table)
    with pytest.raises(ParameterError, match="columns t, theta_ref, theta_exact, centripetal"):
        figure_3(table)
    bad = {**planning_table(samples=11), "t": np.zeros(11)}
    with pytest.raises(ParameterError, match="at least 2 increasing times"):
        figure_3(bad)
    short = {**planning_table(samples=11), "theta_exact": np.zeros(10)}
    with pytest.raises(ParameterError, match=r"column theta_exact has shape \(10,\)"):
        figure_2(short)
