"""bbtool.explore, the callback of the notebook's sliders.

The scenario it builds is checked against the paper's numbers (x*(0) = (0.8, 0, 0, 0), the
maneuver [2, 2 + duration] s), the run against the response it returns, the figure against
the data, and refused settings against their messages.
"""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import bbtool as bb  # noqa: E402
from bbtool.base.errors import InfeasibleManeuverError, ParameterError, PoleError  # noqa: E402
from bbtool.studies.explorer import EXPLORE_SETTLING_TIME  # noqa: E402


@pytest.fixture(scope="module")
def run():
    return bb.explore(pole=-3.0, r_deviation=-0.05, theta_deviation=0.02, duration=3.0,
                      design="ltv", samples=81)


def test_the_scenario_is_the_one_asked_for(run):
    s = run.scenario
    assert s.poles == (-3.0,) * 4 and s.design == "ltv" and s.controller == "state"
    assert (s.maneuver.t_i, s.maneuver.t_f) == (2.0, 5.0)
    assert (s.maneuver.r_init, s.maneuver.r_final) == (0.8, 0.3)
    assert s.t_end == 5.0 + EXPLORE_SETTLING_TIME
    # the ball rests at r*(0) = 0.8 m on a level beam before t_i: x(0) = x*(0) + deviation
    np.testing.assert_allclose(s.x0, (0.75, 0.0, 0.02, 0.0), atol=1e-12)


def test_the_run_starts_deviated_and_tracks_the_nominal(run):
    out = run.response.outputs
    assert run.response.time[-1] == pytest.approx(7.5)
    assert out["r"][0] == pytest.approx(0.75) and out["theta"][0] == pytest.approx(0.02)
    assert abs(out["r"][-1] - 0.3) < 5e-3 and abs(out["theta"][-1]) < 1e-2
    assert run.summary["converged"] is True
    # whole-horizon peak (bbtool.base.extrema): at least the sampled one, and close to it
    sampled_peak = np.max(np.abs(out["tau"]))
    assert sampled_peak - 1e-12 <= run.summary["max_abs_tau"] <= 1.1 * sampled_peak


def test_the_figure_draws_the_run(run):
    r_axes = run.figure.axes[0]
    drawn = {line.get_label(): line.get_ydata() for line in r_axes.get_lines()}
    np.testing.assert_array_equal(drawn["closed loop $r$"], run.response.outputs["r"])
    assert len(run.figure.axes) == 5  # r, theta, tau, and the two tracking errors
    assert "converged True" in repr(run) and "poles (-3.0, -3.0, -3.0, -3.0)" in repr(run)


def test_output_feedback_uses_the_observer_poles():
    run = bb.explore(controller="output", r_deviation=0.02, theta_deviation=0.0,
                     observer_pole=-6.0, samples=81)
    assert run.scenario.observer_poles == (-6.0,) * 4
    assert "r_hat" in run.response.output_labels
    assert abs(run.response.outputs["r"][-1] - 0.3) < 5e-3


@pytest.mark.parametrize(
    ("kwargs", "error", "fragment"),
    [
        ({"duration": 0.5}, InfeasibleManeuverError, "t_f - t_i must exceed 0.8896 s"),
        ({"pole": 1.0}, PoleError, "not strictly in the left half-plane"),
        ({"r_deviation": float("nan")}, ParameterError, "r_deviation must be a finite number"),
        ({"duration": "long"}, ParameterError, "duration must be a finite number, got 'long'"),
        ({"design": "pid"}, ParameterError, "design must be one of paper, ltv, lqr"),
    ],
)
def test_refused_settings_say_why(kwargs, error, fragment):
    with pytest.raises(error, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        bb.explore(samples=21, **kwargs)
