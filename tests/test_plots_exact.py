"""The approximate-vs-exact nominal figure (bbtool.plots.exact): it draws what it is given.

The nominal curves are compared with the two nominals' own derivatives, the differences
panel with the curves above it, and the error panel with |r - r_ref| recomputed here from
hand-made runs (the figure runs no loop).
"""

import control as ct
import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bbtool.base.errors import ParameterError  # noqa: E402
from bbtool.base.parameters import PlantParameters  # noqa: E402
from bbtool.paper.exact_nominal import exact_nominal  # noqa: E402
from bbtool.paper.planning import NominalTrajectory  # noqa: E402
from bbtool.paper.references import Harmonic  # noqa: E402
from bbtool.plots.exact import figure_exact_tracking  # noqa: E402

SAMPLES = 41
T_END = 4.0


@pytest.fixture(scope="module")
def nominals():
    plant, reference = PlantParameters(), Harmonic()
    return NominalTrajectory(plant, reference), exact_nominal(plant, reference)


def _run(time, r, r_ref, labels=("r", "r_ref")):
    return ct.TimeResponseData(time, np.vstack([r, r_ref]), output_labels=list(labels),
                               issiso=False)


def _lines(ax):
    return [(line.get_label(), line.get_xdata(), line.get_ydata()) for line in ax.get_lines()]


def test_the_nominal_panels_show_both_nominals_and_their_difference(nominals):
    approximate, exact = nominals
    fig = figure_exact_tracking(approximate, exact, t_end=T_END, samples=SAMPLES)
    angles, torques, difference, errors = fig.axes[:4]
    t = np.linspace(0.0, T_END, SAMPLES)
    (_, (theta_a, *_), (tau_a, *_)) = approximate.derivatives(t, 0)
    (_, (theta_e, *_), (tau_e, *_)) = exact.derivatives(t, 0)
    (_, t0, y_approx), (_, _, y_exact) = _lines(angles)
    np.testing.assert_array_equal(t0, t)
    np.testing.assert_array_equal(y_approx, theta_a)
    np.testing.assert_array_equal(y_exact, theta_e)
    np.testing.assert_array_equal(_lines(torques)[0][2], tau_a)
    np.testing.assert_array_equal(_lines(torques)[1][2], tau_e)
    np.testing.assert_allclose(_lines(difference)[0][2], y_exact - y_approx, rtol=0, atol=0)
    # the exact nominal is not the approximate one (the centripetal term of eq. (2))
    assert np.max(np.abs(theta_e - theta_a)) > 0.0
    assert errors.get_lines() == [] and errors.get_legend() is None
    assert fig._suptitle.get_text() == approximate.reference.describe()


def test_the_error_panel_draws_the_given_runs(nominals):
    time = np.linspace(0.0, 2.0, 5)
    runs = {
        "first": _run(time, [0.1, 0.2, 0.3, 0.4, 0.5], [0.1, 0.25, 0.3, 0.3, 0.5]),
        "second": _run(time, [1.0, 1.0, 1.0, 1.0, 1.0], [0.0, 0.5, 1.0, 2.0, 1.0]),
    }
    fig = figure_exact_tracking(*nominals, runs, t_end=T_END, samples=SAMPLES,
                                title="state feedback")
    drawn = _lines(fig.axes[3])
    assert [label for label, _, _ in drawn] == ["first", "second"]
    np.testing.assert_array_equal(drawn[0][1], time)
    np.testing.assert_allclose(drawn[0][2], [1e-16, 0.05, 1e-16, 0.1, 1e-16], rtol=1e-12)
    np.testing.assert_array_equal(drawn[1][2], [1.0, 0.5, 1e-16, 1.0, 1e-16])
    assert fig.axes[3].get_yscale() == "log"
    assert fig._suptitle.get_text().endswith("\nstate feedback")


def test_a_run_without_the_reference_output_is_refused_by_name(nominals):
    time = np.linspace(0.0, 1.0, 3)
    bad = _run(time, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], labels=("r", "theta"))
    lacks = "the run 'mine' needs the outputs r, r_ref; this one lacks r_ref$"
    with pytest.raises(ParameterError, match=lacks):
        figure_exact_tracking(*nominals, {"mine": bad})
    with pytest.raises(ParameterError, match="the run 'list'"):
        figure_exact_tracking(*nominals, {"list": [0.0, 1.0]})
