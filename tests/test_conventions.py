"""python-control conventions: resp.plot(), plot_tracking, to_pandas, informative reprs.

What is drawn is read back from the axes (lines, labels, data) and compared with the
response's own arrays and with differences computed here.
"""

import matplotlib

matplotlib.use("Agg")

import control as ct  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import bbtool as bb  # noqa: E402
from bbtool.base.errors import ParameterError  # noqa: E402
from bbtool.paper.silverman import controllability_report  # noqa: E402

T = np.linspace(0.0, 8.0, 81)


@pytest.fixture(scope="module")
def nominal():
    return bb.NominalTrajectory(bb.PlantParameters(), bb.Maneuver())


@pytest.fixture(scope="module")
def state_resp(nominal):
    loop = bb.state_feedback_loop(nominal, feedback=bb.StateFeedback(nominal))
    return bb.simulate(loop, T, bb.initial_state(loop, nominal, x0=[0.9, 0, 0.1, 0]))


@pytest.fixture(scope="module")
def output_resp(nominal):
    loop = bb.output_feedback_loop(
        nominal, feedback=bb.StateFeedback(nominal), observer=bb.ObserverGains(nominal)
    )
    return bb.simulate(loop, T, bb.initial_state(loop, nominal, x0=[0.85, 0, 0.05, 0]))


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.mark.parametrize("which", ["state_resp", "output_resp"])
def test_bare_resp_plot_draws_every_output(which, request):
    resp = request.getfixturevalue(which)
    for draw in (resp.plot, ct.time_response_plot):
        plt.close("all")
        plot = draw() if draw == resp.plot else draw(resp)
        axes = plot.axes.ravel()
        assert len(axes) == len(resp.output_labels)  # one axes per output, no input panel
        for ax, name in zip(axes, resp.output_labels, strict=True):
            assert ax.get_ylabel() == name
            (line,) = ax.get_lines()
            np.testing.assert_array_equal(line.get_xdata(), T)
            np.testing.assert_array_equal(line.get_ydata(), resp.outputs[name])


def _lines(ax):
    """The labelled lines of an axes (legend entries), by label."""
    return {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}


def test_plot_tracking_overlays_each_signal_on_its_nominal(output_resp):
    fig = bb.plot_tracking(output_resp)
    assert len(fig.axes) == 5  # r, theta, tau, and the two errors: one unit per axes
    r_ax, theta_ax, tau_ax, r_error_ax, theta_error_ax = fig.axes
    for ax, name, ref in ((r_ax, "r", "r_ref"), (theta_ax, "theta", "theta_ref"),
                          (tau_ax, "tau", "tau_ref")):
        drawn = {label.split()[0]: line.get_ydata() for label, line in _lines(ax).items()}
        np.testing.assert_array_equal(drawn["closed"], output_resp.outputs[name])
        np.testing.assert_array_equal(drawn["nominal"], output_resp.outputs[ref])
    # the observer's estimates are there for r and theta, not for tau
    assert {k.split()[0] for k in _lines(r_ax)} == {"nominal", "closed", "estimate"}
    np.testing.assert_array_equal(
        [ln for k, ln in _lines(theta_ax).items() if k.startswith("estimate")][0].get_ydata(),
        output_resp.outputs["theta_hat"],
    )
    assert {k.split()[0] for k in _lines(tau_ax)} == {"nominal", "closed"}
    errors = [line.get_ydata() for ax in (r_error_ax, theta_error_ax)
              for line in _lines(ax).values()]
    assert len(errors) == 2
    r, r_ref = output_resp.outputs["r"], output_resp.outputs["r_ref"]
    th, th_ref = output_resp.outputs["theta"], output_resp.outputs["theta_ref"]
    np.testing.assert_allclose(errors[0], [a - b for a, b in zip(r, r_ref, strict=True)])
    np.testing.assert_allclose(errors[1], [a - b for a, b in zip(th, th_ref, strict=True)])
    assert [ax.get_ylabel() for ax in fig.axes] == [
        "ball position $r$ [m]", r"beam angle $\theta$ [rad]", r"torque $\tau$ [N m]",
        "error $r - r^*$ [m]", r"error $\theta - \theta_a^*$ [rad]",
    ]
    assert fig.axes[-1].get_xlabel() == "time t [s]"
    assert "output_feedback_loop" in fig._suptitle.get_text()


def test_plot_tracking_without_estimates(state_resp, output_resp):
    for fig in (bb.plot_tracking(state_resp), bb.plot_tracking(output_resp, estimates=False)):
        assert not any(k.startswith("estimate") for ax in fig.axes for k in _lines(ax))


def test_plot_tracking_refuses_a_response_without_the_nominal():
    resp = ct.TimeResponseData(
        T, np.zeros((2, T.size)), output_labels=["r", "theta"], issiso=False
    )
    with pytest.raises(ParameterError, match="this one lacks r_ref, theta_ref, tau, tau_ref$"):
        bb.plot_tracking(resp)


def test_to_pandas_has_time_outputs_and_states(state_resp):
    frame = state_resp.to_pandas()
    assert list(frame.columns[:11]) == ["time", *state_resp.output_labels]
    np.testing.assert_array_equal(frame["time"], T)
    np.testing.assert_array_equal(frame["tau_ref"], state_resp.outputs["tau_ref"])


def test_reprs_say_what_the_object_is(nominal):
    text = repr(nominal)
    assert text.startswith("NominalTrajectory(plant=PlantParameters(m=0.11, ")
    assert "Maneuver(r_init=0.8, r_final=0.3, t_i=2.0, t_f=5.5" in text
    namespace = {"NominalTrajectory": bb.NominalTrajectory,
                 "PlantParameters": bb.PlantParameters, "Maneuver": bb.Maneuver}
    again = eval(text, namespace)
    assert (again.plant, again.maneuver) == (nominal.plant, nominal.maneuver)
    k = bb.StateFeedback(nominal, poles=[-2, -3, "-1+1j", "-1-1j"])
    assert repr(k) == (
        "StateFeedback(poles=(-2, -3, -1+1j, -1-1j), design='paper', "
        "nominal=<r* 0.8 -> 0.3 m on [2, 5.5] s>)"
    )
    assert repr(bb.ObserverGains(nominal, design="ltv")).startswith(
        "ObserverGains(poles=(-5, -5, -5, -5), design='ltv', "
    )
    assert repr(bb.BallBeamLTV(nominal)) == "BallBeamLTV(nominal=<r* 0.8 -> 0.3 m on [2, 5.5] s>)"
    assert repr(bb.Scenario()).startswith("Scenario(controller='state', plant=PlantParameters(")


def test_rank_report_repr_summarizes_instead_of_dumping_arrays(nominal):
    result = controllability_report(bb.BallBeamLTV(nominal), np.linspace(0, 8, 50))
    report = result.report
    sigma_ratio = report.sigma_min.min() / report.sigma_max.max()
    assert repr(report) == (
        f"RankReport(n=4, samples=50, min_rank=4, margin={sigma_ratio:.4g}, "
        f"max_cond={np.max(report.sigma_max / report.sigma_min):.4g}, scaling='grid', "
        f"rtol={report.rtol:g})"
    )
    assert repr(result) == f"SilvermanMeadowsResult(matrix=<50x4x4 array>, report={report!r})"


def test_exact_angle_repr_summarizes_the_solution():
    from bbtool.paper.exact import solve_exact_angle

    t = np.linspace(0.0, 8.0, 81)
    result = solve_exact_angle(bb.PlantParameters(), bb.Maneuver(), t)
    text = repr(result)
    assert text.startswith("ExactAngle(81 times on [0, 8] s, max |theta*| ")
    assert f"{np.max(np.abs(result.theta)):.4g} rad" in text
    assert f"settle_time 5.5 s, nfev {result.nfev}, segments manifold, lsoda" in text
    assert "array" not in text


def test_sweep_result_repr_counts_the_outcomes():
    from bbtool.studies.sweep import SweepResult

    outcome = np.array([2, 2, 2, 1, 0, 0])  # 2 x 3 grid: 3 converged, 1 not, 2 diverged
    nan = np.full(6, np.nan)
    result = SweepResult(
        bb.Scenario(controller="output"), np.linspace(-0.1, 0.1, 3), np.array([-0.1, 0.1]),
        None, np.zeros((6, 4)), None, 8.0, outcome, nan, nan, nan, nan,
    )
    assert repr(result) == (
        "SweepResult(output feedback, 2 x 3 grid (theta0 x r0), at t = 8 s: "
        "diverged 2, not converged 1, converged 3)"
    )
