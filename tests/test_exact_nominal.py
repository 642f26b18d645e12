"""The exact nominal of eq. (2) for every reference (bbtool.paper.exact_nominal).

The checks are computed here from the model equations, not from the module's own
residual function: eq. (2) from the nominal's theta*, theta*' and the reference's r*'',
theta*' against a finite difference of theta*, tau* against the second row with a
finite-difference theta*''.
"""

import math

import numpy as np
import pytest

from bbtool.base.errors import BBToolError, InfeasibleManeuverError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.base.poles import PAPER_POLES
from bbtool.design.feedback import StateFeedback
from bbtool.paper.exact import solve_exact_angle
from bbtool.paper.exact_nominal import ExactNominal, exact_nominal
from bbtool.paper.min_time import Limits, min_time_move, plan_move
from bbtool.paper.planning import NominalTrajectory, RestToRest
from bbtool.paper.references import Harmonic, SampledReference, Waypoints
from bbtool.studies.scenarios import Scenario, run_scenario, run_summary

PLANT = PlantParameters()
M_TRANS = PLANT.m + PLANT.J_B / PLANT.R**2  # m + J_B/R^2 [kg]


def _sampled_rest_move():
    t = np.linspace(0.0, 8.0, 401)
    return SampledReference(t, RestToRest(Maneuver())(t))


def _sampled_moving():
    # samples that neither start nor end at rest (a little noise: the smoothing spline
    # estimates its level from the samples)
    t = np.linspace(0.0, 8.0, 801)
    noise = 1e-7 * np.random.default_rng(11).standard_normal(t.size)
    return SampledReference(t, 0.5 + 0.1 * np.sin(0.8 * t) + noise)


REFERENCES = {
    "rest": lambda: Maneuver(),
    "waypoints": lambda: Waypoints([(2.0, 0.8), (4.0, 0.5), (6.0, 0.3)]),
    "harmonic": lambda: Harmonic(),
    "samples": _sampled_rest_move,
    "samples_moving": _sampled_moving,
    # a move of the min-time planner; its shortest move has no exact nominal (see below)
    "planned": lambda: plan_move(
        PLANT, 0.8, 0.3, 2.0, Limits(theta_max=0.1, theta_dot_max=0.35, tau_max=1.1),
        objective="min-effort", duration=3.0,
    ),
}


@pytest.fixture(scope="module", params=sorted(REFERENCES))
def case(request):
    reference = REFERENCES[request.param]()
    return request.param, reference, exact_nominal(PLANT, reference)


def _dense_times(nominal, count=6001):
    a, b = nominal.window
    rng = np.random.default_rng(7)
    return np.sort(np.concatenate([np.linspace(a, b, count), rng.uniform(a, b, 2000)]))


def test_eq2_holds_densely_for_every_reference(case):
    name, reference, nominal = case
    t = _dense_times(nominal)
    (r, r_dot, r_ddot), (theta, theta_dot, theta_ddot), (tau, *_) = nominal.derivatives(t, 2)
    first = M_TRANS * r_ddot - PLANT.m * r * theta_dot**2 + PLANT.m * PLANT.g * np.sin(theta)
    assert np.max(np.abs(first)) <= 1e-9, name
    # the first row of eq. (2) is far from holding along the approximate nominal
    approx = NominalTrajectory(PLANT, reference).derivatives(t, 1)[1]
    neglected = M_TRANS * r_ddot - PLANT.m * r * approx[1] ** 2 + PLANT.m * PLANT.g * np.sin(
        approx[0]
    )
    assert np.max(np.abs(neglected)) > 1e-5


def _horizon(nominal):
    """Dense times [s] over a simulation horizon: from 0 (or the first sample) to 20 s (or
    the last), through the rest or the periodic continuation outside the window."""
    lo, hi = nominal.reference.domain
    lo, hi = max(lo, 0.0), min(hi, 20.0)
    return np.linspace(lo, hi, 40001)


def test_the_nominal_tables_satisfy_eq2_densely_over_the_horizon(case):
    """The verified table the simulations read (x*, tau*), not the exact formulas: the
    first row of eq. (2) with r*'' from the reference itself."""
    name, reference, nominal = case
    t = _horizon(nominal)
    r, r_dot, theta, theta_dot, tau = nominal.schedule.values(t).T
    r_ddot = nominal.reference.derivatives(t, 2)[2]  # r* itself (theta-free)
    first = M_TRANS * r_ddot - PLANT.m * r * theta_dot**2 + PLANT.m * PLANT.g * np.sin(theta)
    assert np.max(np.abs(first)) <= 1e-9, name
    np.testing.assert_allclose(r, nominal.reference.derivatives(t, 0)[0], rtol=0, atol=1e-9)


def test_rate_and_torque_are_consistent_with_theta(case):
    name, _, nominal = case
    t = np.linspace(*nominal.window, 401)[1:-1]
    h = 1e-5
    theta = [nominal.derivatives(t + d, 0)[1][0] for d in (-h, 0.0, h)]
    (r, r_dot, _), (th, th_dot, th_ddot), (tau, *_) = nominal.derivatives(t, 2)
    fd_rate = (theta[2] - theta[0]) / (2 * h)
    assert np.max(np.abs(fd_rate - th_dot)) <= 1e-8, name
    fd_second = (theta[2] - 2 * theta[1] + theta[0]) / h**2
    assert np.max(np.abs(fd_second - th_ddot)) <= 2e-4 * max(1.0, np.max(np.abs(th_ddot)))
    # tau* from the second row of eq. (2), with theta*'' by finite differences
    d2 = PLANT.m * r**2 + PLANT.J + PLANT.J_B
    expected = d2 * fd_second + 2 * PLANT.m * r * r_dot * th_dot + PLANT.m * PLANT.g * r * np.cos(
        th
    )
    assert np.max(np.abs(tau - expected)) <= 1e-5, name


def test_branch_continues_the_approximate_angle(case):
    # theta* >= theta_a* (the centripetal term only pushes outward) and theta*' has the
    # sign of theta_a*' (the solution that tends to theta_a* as the term vanishes)
    name, reference, nominal = case
    t = _dense_times(nominal, 4001)
    approx = NominalTrajectory(PLANT, reference).derivatives(t, 1)[1]
    exact = nominal.derivatives(t, 1)[1]
    assert np.min(exact[0] - approx[0]) >= -1e-12, name
    assert np.min(exact[1] * approx[1]) >= -1e-12, name
    assert 0.0 < np.max(np.abs(exact[0] - approx[0])) < 0.2 * np.max(np.abs(approx[0]))


def test_the_torque_stays_bounded_up_to_the_ends(case):
    # theta* = theta_a* at an end of samples that keep moving would give theta*' = 0
    # against theta_a*' != 0 there: theta*'' ~ t^(-1/2) and an unbounded tau* (-870 N m)
    name, _, nominal = case
    a, b = nominal.window
    inner = np.linspace(a + 0.05, b - 0.05, 4001)
    ends = np.concatenate([a + np.geomspace(1e-9, 0.05, 40), b - np.geomspace(1e-9, 0.05, 40)])
    tau_inner = nominal.derivatives(inner, 2)[2][0]
    tau_ends = nominal.derivatives(ends, 2)[2][0]
    # (the spline's own end effects move tau* by ~20 % there; eq. (6)-(7) by ~100 %)
    assert np.max(np.abs(tau_ends)) <= 2.0 * np.max(np.abs(tau_inner)), name


def test_rest_like_references_rest_at_both_ends():
    for name in ("rest", "waypoints", "planned"):
        reference = REFERENCES[name]()
        nominal = exact_nominal(PLANT, reference)
        a, b = nominal.window
        t = np.array([a - 1.0, a, b, b + 1.0])
        (r, *_), (theta, theta_dot, _), (tau, *_) = nominal.derivatives(t, 2)
        np.testing.assert_allclose(theta, 0.0, atol=1e-10, err_msg=name)
        np.testing.assert_allclose(theta_dot, 0.0, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(tau, PLANT.m * PLANT.g * r, rtol=1e-7, err_msg=name)


def test_harmonic_periodic_steady_state_over_a_long_horizon():
    nominal = exact_nominal(PLANT, Harmonic())
    P = math.pi
    t = np.linspace(nominal.periodic_from, nominal.periodic_from + P, 1001)
    later = t + 3 * P  # evaluated through the periodic continuation
    assert np.allclose(nominal.derivatives(later, 1)[1][0], nominal.derivatives(t, 1)[1][0])
    # ... which is a solution of eq. (2) too (r* is periodic there)
    (r, _, r_ddot), (theta, theta_dot, _), _ = nominal.derivatives(later, 2)
    first = M_TRANS * r_ddot - PLANT.m * r * theta_dot**2 + PLANT.m * PLANT.g * np.sin(theta)
    assert np.max(np.abs(first)) <= 1e-9
    # and the steady state is continuous where the continuation starts over
    edge = nominal.periodic_from + P
    before, after = (nominal.derivatives(np.array([edge + d]), 1)[1] for d in (-1e-9, 1e-9))
    assert abs(before[0][0] - after[0][0]) < 1e-10 and abs(before[1][0] - after[1][0]) < 1e-7


def test_reduces_to_eq4_where_eq4_solves_eq2():
    # Today's eq. (4), integrated forward from theta = 0, solves eq. (2) only where
    # theta_a* falls (F >= 0): there, after its transient, it is the same solution.  Where
    # theta_a* rises eq. (4) solves eq. (3) in absolute value only (eq. (2) misses by mN).
    maneuver = Maneuver()
    nominal = exact_nominal(PLANT, maneuver)
    t = np.linspace(0.0, 8.0, 8001)
    old = solve_exact_angle(PLANT, maneuver, t)
    ((t_max, kind_max), (t_min, kind_min)) = nominal.extrema
    assert (kind_max, kind_min) == ("max", "min")
    (r, _, r_ddot), (theta, _, _), _ = nominal.derivatives(t, 2)
    residual_old = (M_TRANS * r_ddot - PLANT.m * r * old.theta_dot**2
                    + PLANT.m * PLANT.g * np.sin(old.theta))
    falling = (t > t_max + 0.3) & (t < t_min)
    assert np.max(np.abs(residual_old[falling])) <= 1e-9
    assert np.max(np.abs(theta[falling] - old.theta[falling])) <= 1e-9
    rising = (t > maneuver.t_i + 0.2) & (t < t_max - 0.2)
    assert np.max(np.abs(residual_old[rising])) > 1e-4
    at_rest = t < maneuver.t_i
    assert np.all(theta[at_rest] == 0.0) and np.all(old.theta[at_rest] == 0.0)


def test_mirror_image_for_negative_positions():
    t = np.linspace(0.0, 12.0, 1201)
    up = exact_nominal(PLANT, Harmonic(0.5, 0.1)).derivatives(t, 1)[1]
    down = exact_nominal(PLANT, Harmonic(-0.5, -0.1)).derivatives(t, 1)[1]
    np.testing.assert_allclose(down[0], -up[0], atol=1e-13)
    np.testing.assert_allclose(down[1], -up[1], atol=1e-11)


def test_refuses_a_turnaround_too_fast_for_the_beam():
    # theta_a* ~ (k A w^2/g) sin: its minimum has curvature k A w^4/g, above
    # g cos(theta_a*)/(8 r*) for w = 8 rad/s, A = 1 cm (eq. (6) itself is feasible)
    k = PLANT.inertia_ratio
    amplitude, omega = 0.01, 8.0
    reference = Harmonic(0.5, amplitude, 2 * math.pi / omega)
    NominalTrajectory(PLANT, reference)  # the approximate nominal exists
    assert k * amplitude * omega**4 / PLANT.g > PLANT.g / (8 * (0.5 - amplitude))
    with pytest.raises(InfeasibleManeuverError, match=r"theta_a\*''.*g cos\(theta_a\*\)/\(8"):
        ExactNominal(PLANT, reference)
    # half the frequency is fine
    ExactNominal(PLANT, Harmonic(0.5, amplitude, 4 * math.pi / omega))


def test_refuses_references_through_the_origin_and_infeasible_ones():
    with pytest.raises(InfeasibleManeuverError, match="reach 0"):
        ExactNominal(PLANT, Harmonic(0.05, 0.1, 2 * math.pi))
    with pytest.raises(InfeasibleManeuverError, match="arcsin"):
        ExactNominal(PLANT, Maneuver(t_f=2.5))
    assert issubclass(InfeasibleManeuverError, BBToolError)


def test_harmonic_ltv_gain_table_meets_its_accuracy_check():
    # the LTV gains use ~10 derivatives of r*, which jump at t_f (the envelope is C^5
    # there); the table's check must not compare a segment with the other side's limit
    approximate = StateFeedback(NominalTrajectory(PLANT, Harmonic()), PAPER_POLES, "ltv")
    assert approximate.schedule.max_error <= 1e-11


def _settling_error(resp):
    t = np.asarray(resp.time)
    error = np.abs(np.asarray(resp.outputs["r"]) - np.asarray(resp.outputs["r_ref"]))
    return float(np.max(error[t >= t[-1] - 1.0]))


@pytest.mark.parametrize(
    "name, design",
    [("harmonic", "paper"), ("harmonic", "lqr"), ("waypoints", "lqr"), ("samples", "paper"),
     ("samples", "lqr"), ("samples_moving", "lqr"), ("samples_moving", "paper")],
)
def test_tracking_from_the_nominal_start_and_from_the_default_deviation(name, design):
    reference = REFERENCES[name]()
    start = Scenario("state", reference=reference, design=design, dx0=(0.0, 0.0, 0.0, 0.0),
                     exact=True, samples=201)
    assert _settling_error(run_scenario(start)) <= 1e-4  # 0.1 mm
    default = Scenario("state", reference=reference, design=design, exact=True, samples=201)
    assert run_summary(run_scenario(default))["converged"]


def test_approximate_nominal_leaves_a_harmonic_tracking_error():
    # the reason for the exact nominal: from the same perfect start, eq. (6)-(7) leaves mm
    start = Scenario("state", reference=Harmonic(), dx0=(0.0, 0.0, 0.0, 0.0), samples=201)
    assert _settling_error(run_scenario(start)) > 1e-3


def test_cli_plans_and_checks_ranks_along_the_exact_nominal(tmp_path, capsys):
    import json

    from bbtool.cli import main

    out = tmp_path / "plan.csv"
    code = main(["plan", "--reference", "harmonic", "--r-init", "0.5", "--exact", "--json",
                 "--samples", "81", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads(captured.out)
    assert summary["exact_nominal_residual_max"] <= 1e-9
    assert "theta_exact_max_abs_diff" not in summary  # eq. (4) as printed: rest-to-rest only
    header = out.read_text().splitlines()[0].split(",")
    assert header[-3:] == ["theta_exact_nominal", "theta_dot_exact_nominal",
                           "tau_exact_nominal"]
    code = main(["rank", "--reference", "harmonic", "--r-init", "0.5", "--exact", "--json",
                 "--samples", "101"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads(captured.out)
    assert summary["controllable"] and summary["observable"]


def test_the_shortest_move_under_limits_is_too_fast_for_an_exact_nominal():
    """The min-time move of the planning model turns theta_a* around faster than
    g cos(theta_a*) / (8 |r*|) at its arc ends, where no exact theta* follows r*."""
    move = min_time_move(PLANT, 0.8, 0.3, 2.0,
                         Limits(theta_max=0.1, theta_dot_max=0.35, tau_max=1.1))
    with pytest.raises(InfeasibleManeuverError,
                       match=r"\|theta_a\*''\| = .* above the g cos\(theta_a\*\)/\(8 \|r\*\|\)"
                             r".*too fast for the beam"):
        ExactNominal(PLANT, move)


def test_the_cli_refuses_the_shortest_move_in_one_line_naming_the_quantity(capsys):
    from bbtool.cli import main

    code = main(["plan", "--reference", "min-time", "--theta-max", "0.1", "--theta-dot-max",
                 "0.35", "--tau-max", "1.1", "--exact"])
    _, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1
    assert "no exact nominal" in err and "g cos(theta_a*)/(8 |r*|)" in err
