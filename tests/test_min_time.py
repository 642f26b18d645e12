"""The min-time planner against an independent multiple-shooting solution, closed forms
and the limits on dense samples; the fixed-duration objectives; eq. (5) under limits."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

from bbtool.base.errors import InfeasibleManeuverError, ParameterError
from bbtool.base.parameters import PlantParameters
from bbtool.paper.min_time import (
    Limits,
    NoMinimumError,
    _one_blas_thread,
    fixed_duration_move,
    min_time_move,
    paper_duration,
    plan_move,
)

PLANT = PlantParameters()
M, J, JB, G = PLANT.m, PLANT.J, PLANT.J_B, PLANT.g
RHO = 1.0 + JB / (M * PLANT.R**2)
THREE = Limits(theta_max=0.1, theta_dot_max=0.35, tau_max=1.1)


# -- an independent formulation: multiple shooting on the ODE -----------------------------
def _rhs(x, tau):
    """eq. (2) without the centripetal term, forward: (r, r', theta, theta')' for tau."""
    r, rd, th, thd = x
    return np.array([rd, -G * np.sin(th) / RHO, thd,
                     (tau - 2 * M * r * rd * thd - M * G * r * np.cos(th)) / (M * r * r + J + JB)])


def _shoot(x, tau, h, substeps):
    """RK4 over every interval at once: nodes (4, N) -> states after each substep (S, 4, N)."""
    dt, out = h / substeps, []
    for _ in range(substeps):
        k1 = _rhs(x, tau)
        k2 = _rhs(x + 0.5 * dt * k1, tau)
        k3 = _rhs(x + 0.5 * dt * k2, tau)
        k4 = _rhs(x + dt * k3, tau)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x)
    return np.array(out)


def multiple_shooting(r0, rf, limits, T0, N=30, substeps=4):
    """Shortest duration with tau piecewise constant on N intervals (|tau| <= tau_max), the
    states at the nodes as variables, defects by RK4, |theta|, |theta'| limits at every
    substep; SLSQP from a quintic rest-to-rest start of duration T0."""
    nx = 4 * (N + 1)
    t = np.linspace(0.0, 1.0, N + 1)
    s5 = 10 * t**3 - 15 * t**4 + 6 * t**5
    nodes0 = np.stack([r0 + (rf - r0) * s5, (rf - r0) * 30 * t**2 * (1 - t) ** 2 / T0,
                       0 * t, 0 * t])
    z0 = np.concatenate([nodes0.T.ravel(), M * G * nodes0[0, :-1], [1.0]])

    def unpack(z):
        return z[:nx].reshape(N + 1, 4).T, z[nx:nx + N], z[-1] * T0

    def sensitivities(z):
        x, tau, T = unpack(z)
        base = _shoot(x[:, :-1], tau, T / N, substeps)
        d = []
        for k in range(4):  # perturbing one state at every node: the intervals are separate
            xx = x[:, :-1].copy()
            xx[k] += 1e-7
            d.append((_shoot(xx, tau, T / N, substeps) - base) / 1e-7)
        d.append((_shoot(x[:, :-1], tau + 1e-7, T / N, substeps) - base) / 1e-7)
        d.append((_shoot(x[:, :-1], tau, (T + 1e-7 * T0) / N, substeps) - base) / 1e-7)
        return base, d

    def equalities(z):
        x, tau, T = unpack(z)
        end = _shoot(x[:, :-1], tau, T / N, substeps)[-1]
        return np.concatenate([(x[:, 1:] - end).ravel(), x[:, 0] - [r0, 0, 0, 0],
                               x[:, -1] - [rf, 0, 0, 0]])

    def eq_jac(z):
        _, d = sensitivities(z)
        rows = np.zeros((4 * N + 8, z.size))
        i = np.arange(N)
        for k in range(4):
            rows[k * N + i, 4 * (i + 1) + k] = 1.0
            for v in range(4):
                rows[k * N + i, 4 * i + v] -= d[v][-1, k]
            rows[k * N + i, nx + i] = -d[4][-1, k]
            rows[k * N + i, -1] = -d[5][-1, k]
            rows[4 * N + k, k] = 1.0
            rows[4 * N + 4 + k, 4 * N + k] = 1.0
        return rows

    chosen = [(2, limits.theta_max)]
    if limits.theta_dot_max is not None:
        chosen.append((3, limits.theta_dot_max))

    def inequalities(z):
        x, tau, T = unpack(z)
        states = _shoot(x[:, :-1], tau, T / N, substeps)
        return np.concatenate([np.concatenate([lim - states[:, k].ravel(),
                                               lim + states[:, k].ravel()])
                               for k, lim in chosen])

    def ineq_jac(z):
        _, d = sensitivities(z)
        blocks, i = [], np.arange(N)
        for k, _ in chosen:
            jac = np.zeros((substeps * N, z.size))
            for s in range(substeps):
                for v in range(4):
                    jac[s * N + i, 4 * i + v] = d[v][s, k]
                jac[s * N + i, nx + i] = d[4][s, k]
                jac[s * N + i, -1] = d[5][s, k]
            blocks += [-jac, jac]
        return np.vstack(blocks)

    bounds = [(None, None)] * nx + [(-limits.tau_max, limits.tau_max)] * N + [(0.2, 5.0)]
    grad = np.zeros(z0.size)
    grad[-1] = 1.0
    with warnings.catch_warnings(), _one_blas_thread():
        warnings.simplefilter("ignore")
        result = minimize(lambda z: (z[-1], grad), z0, jac=True, method="SLSQP",
                          bounds=bounds, options={"maxiter": 300, "ftol": 1e-12},
                          constraints=[{"type": "eq", "fun": equalities, "jac": eq_jac},
                                       {"type": "ineq", "fun": inequalities, "jac": ineq_jac}])
    assert result.success, result.message
    return result.x[-1] * T0


def hand_signals(move, t):
    """theta*, theta*', tau* by hand from the move's r*, ..., r*'''' (eq. (6)-(7))."""
    r = move.derivatives(t, 4)
    u = RHO * r[2] / G
    theta = -np.arcsin(u)
    theta_dot = -RHO * r[3] / (G * np.sqrt(1 - u**2))
    theta_ddot = (np.sin(theta) * theta_dot**2 - RHO * r[4] / G) / np.cos(theta)
    tau = (M * G * r[0] * np.cos(theta) + 2 * M * r[0] * r[1] * theta_dot
           + (M * r[0] ** 2 + J + JB) * theta_ddot)
    return theta, theta_dot, tau, r


MOVES = {"outward": (0.3, 0.8), "inward": (0.8, 0.3), "short": (0.5, 0.4)}


@pytest.fixture(scope="module")
def planned():
    return {name: min_time_move(PLANT, r0, rf, 2.0, THREE) for name, (r0, rf) in MOVES.items()}


@pytest.mark.parametrize("name", list(MOVES))
def test_min_time_within_one_percent_of_multiple_shooting(planned, name):
    move = planned[name]
    r0, rf = MOVES[name]
    shooting = multiple_shooting(r0, rf, THREE, move.paper_duration)
    # multiple shooting with 30 intervals is feasible, so it bounds the optimum from above;
    # with 400 intervals it gives 2.062 s for 0.8 -> 0.3 m, 2 % below its 30-interval value
    assert move.duration <= shooting
    assert move.duration >= 0.97 * shooting
    if name == "inward":
        assert move.duration <= 1.01 * 2.062


@pytest.mark.parametrize("name", list(MOVES))
def test_limits_hold_on_dense_samples_and_the_move_rests(planned, name):
    move = planned[name]
    t = np.linspace(move.t_i, move.t_f, 20001)
    theta, theta_dot, tau, r = hand_signals(move, t)
    assert np.max(np.abs(theta)) <= 0.1 * (1 + 1e-6)
    assert np.max(np.abs(theta_dot)) <= 0.35 * (1 + 1e-6)
    assert np.max(np.abs(tau)) <= 1.1 * (1 + 1e-6)
    # at least one limit is reached (a shortest move leaves no slack everywhere)
    ratios = [np.max(np.abs(theta)) / 0.1, np.max(np.abs(theta_dot)) / 0.35,
              np.max(np.abs(tau)) / 1.1]
    assert max(ratios) > 1 - 1e-3
    r0, rf = MOVES[name]
    for edge, value in ((move.t_i, r0), (move.t_f, rf)):
        d = move.derivatives(edge, 4)
        assert d[0] == pytest.approx(value, abs=1e-12)
        np.testing.assert_allclose(d[1:], 0.0, atol=1e-9 * max(1.0, abs(d[4])))


def test_the_torque_drives_the_model_along_the_plan(planned):
    """Replaying tau*(t) in the ODE (eq. (2) without the centripetal term) from rest."""
    move = planned["inward"]
    sol = solve_ivp(lambda t, x: _rhs(x, hand_signals(move, np.array([t]))[2][0]),
                    (move.t_i, move.t_f), [0.8, 0.0, 0.0, 0.0], method="DOP853",
                    rtol=1e-11, atol=1e-12, dense_output=True)
    t = np.linspace(move.t_i, move.t_f, 201)
    _, _, _, r = hand_signals(move, t)
    np.testing.assert_allclose(sol.sol(t)[0], r[0], atol=1e-5)
    np.testing.assert_allclose(sol.y[:, -1], [0.3, 0, 0, 0], atol=1e-4)


def test_continuity_class_c4_at_every_knot(planned):
    move = planned["inward"]
    knots = np.unique(move.phi.t)[1:-1] * move.duration + move.t_i
    eps = 1e-9 * move.duration
    left = np.array(move.derivatives(knots - eps, 5))
    right = np.array(move.derivatives(knots + eps, 5))
    scale = np.max(np.abs(np.array(move.derivatives(np.linspace(move.t_i, move.t_f, 999), 5))),
                   axis=1)
    jumps = np.max(np.abs(right - left), axis=1) / scale
    assert move.continuity == 4
    assert np.all(jumps[:5] < 1e-5)  # r*, ..., r*'''' continuous
    assert jumps[5] > 1e-3  # r*^(5) jumps: the class is C^4, not more


def paper_peak_psi2() -> float:
    s = sp.Symbol("s")
    gammas = (252, 1050, 1800, 1575, 700, 126)
    psi2 = sp.diff(s**5 * sum((-1) ** j * g * s**j for j, g in enumerate(gammas)), s, 2)
    roots = [z for z in sp.solve(sp.diff(psi2, s), s) if z.is_real and 0 <= z <= 1]
    return max(abs(float(psi2.subs(s, z))) for z in roots + [0, 1])


def test_paper_duration_is_the_closed_form_when_it_meets_every_limit():
    closed = math.sqrt(RHO * 0.5 * paper_peak_psi2() / (G * math.sin(0.1)))
    assert closed == pytest.approx(2.8154, abs=1e-4)
    assert paper_duration(PLANT, 0.8, 0.3, THREE) == pytest.approx(closed, rel=1e-12)


def test_paper_duration_bisects_a_torque_limit_to_1e_6():
    from bbtool.base.parameters import Maneuver
    from bbtool.paper.planning import RestToRest

    limits = Limits(theta_max=0.1, tau_max=0.87)
    duration = paper_duration(PLANT, 0.8, 0.3, limits)

    def peak_tau(D):
        move = RestToRest(Maneuver(0.8, 0.3, 0.0, D))
        t = np.linspace(0.0, D, 40001)
        return np.max(np.abs(hand_signals(move, t)[2]))

    assert peak_tau(duration) <= 0.87 * (1 + 1e-9)
    assert peak_tau(duration * (1 - 3e-6)) > 0.87
    assert peak_tau(5.13) == pytest.approx(0.8694, abs=1e-4)  # the move the planner refused


def test_no_refusal_where_eq_5_meets_the_limits():
    limits = Limits(theta_max=0.1, tau_max=0.87)
    move = min_time_move(PLANT, 0.8, 0.3, 2.0, limits)
    assert move.duration <= move.paper_duration
    t = np.linspace(move.t_i, move.t_f, 20001)
    assert np.max(np.abs(hand_signals(move, t)[2])) <= 0.87 * (1 + 1e-6)


def test_theta_only_has_no_minimum_and_names_the_infimum():
    a_max = G * math.sin(0.1) / RHO
    infimum = 2 * math.sqrt(0.5 / a_max)
    assert f"{infimum:.5g}" == "1.6933"
    with pytest.raises(NoMinimumError, match="infimum 1.6933 s") as info:
        min_time_move(PLANT, 0.8, 0.3, 2.0, Limits(theta_max=0.1))
    assert "\n" not in str(info.value)
    v = 0.3  # with a speed limit the ball coasts: d/v + v/a_max
    with pytest.raises(NoMinimumError, match=f"infimum {0.5 / v + v / a_max:.5g} s"):
        min_time_move(PLANT, 0.8, 0.3, 2.0, Limits(theta_max=0.1, r_dot_max=v))


def _effort(move, samples=20001):
    t = np.linspace(move.t_i, move.t_f, samples)
    _, _, tau, r = hand_signals(move, t)
    excess = (tau - M * G * r[0]) ** 2
    return float(np.sum((excess[1:] + excess[:-1]) * np.diff(t)) / 2)


def test_fixed_duration_objectives():
    from bbtool.base.parameters import Maneuver
    from bbtool.paper.planning import RestToRest

    limits = Limits(theta_max=0.15, theta_dot_max=0.5, tau_max=1.1)
    D = 2.6
    effort = fixed_duration_move(PLANT, 0.6, 0.2, 1.0, D, limits, "min-effort")
    # loose rate and torque limits: the move of least peak angle nears the bang-bang bound
    peak = fixed_duration_move(PLANT, 0.6, 0.2, 1.0, D, Limits(0.15, 20.0, 20.0),
                               "min-peak-angle")
    paper = RestToRest(Maneuver(0.6, 0.2, 1.0, 1.0 + D))
    t = np.linspace(1.0, 1.0 + D, 20001)
    for move in (peak, effort):
        assert move.duration == pytest.approx(D, rel=1e-12)
    theta, theta_dot, tau, _ = hand_signals(effort, t)
    assert np.max(np.abs(theta)) <= 0.15 * (1 + 1e-6)
    assert np.max(np.abs(theta_dot)) <= 0.5 * (1 + 1e-6)
    assert np.max(np.abs(tau)) <= 1.1 * (1 + 1e-6)
    peaks = {name: np.max(np.abs(hand_signals(m, t)[0]))
             for name, m in (("peak", peak), ("effort", effort), ("paper", paper))}
    # |r''| must reach 4 d / D^2 somewhere (a bang-bang acceleration is the least peak); a
    # C^4 move ramps r*'' at the ends and across zero, where the bound jumps
    lower = math.asin(RHO * 4 * 0.4 / D**2 / G)
    assert lower <= peaks["peak"] <= 1.15 * lower
    # the effort and eq. (5) moves meet the loose limits too: their peaks are no smaller
    assert peaks["peak"] < peaks["effort"] and peaks["peak"] < peaks["paper"]
    assert _effort(effort) < 0.99 * _effort(paper)
    assert _effort(effort) < _effort(peak)


def test_fixed_duration_too_short_names_the_shortest():
    with pytest.raises(InfeasibleManeuverError, match=r"shortest duration that meets them is 2\.0"):
        fixed_duration_move(PLANT, 0.8, 0.3, 2.0, 1.9, THREE, "min-effort")


def test_plan_move_refuses_a_duration_with_min_time_and_bad_input():
    with pytest.raises(ParameterError, match="chooses the duration itself"):
        plan_move(PLANT, 0.8, 0.3, 2.0, THREE, "min-time", 3.0)
    with pytest.raises(ParameterError, match="needs the duration"):
        plan_move(PLANT, 0.8, 0.3, 2.0, THREE, "min-effort")
    with pytest.raises(ParameterError, match="objective must be one of"):
        plan_move(PLANT, 0.8, 0.3, 2.0, THREE, "fastest")
    with pytest.raises(InfeasibleManeuverError, match="m g |r| = 0.8633 N m"):
        min_time_move(PLANT, 0.8, 0.3, 2.0, Limits(0.1, tau_max=0.8))
    with pytest.raises(ParameterError, match="must differ"):
        min_time_move(PLANT, 0.5, 0.5, 2.0, THREE)
    for bad in (0.0, math.pi / 2, math.nan):
        with pytest.raises(ParameterError):
            Limits(bad)
    with pytest.raises(ParameterError, match="positive"):
        Limits(0.1, theta_dot_max=-1.0)


# -- smoothness: what each analysis needs, and the refusals --------------------------------
@pytest.mark.parametrize("smoothness", [1, 2, 3])
def test_designs_and_rank_refuse_a_reference_below_c4(smoothness):
    from bbtool.base.parameters import Maneuver
    from bbtool.base.poles import DEFAULT_OBSERVER_POLES, PAPER_POLES
    from bbtool.design.feedback import StateFeedback
    from bbtool.design.observer import ObserverGains
    from bbtool.paper.planning import NominalTrajectory
    from bbtool.studies.tables import rank_table

    nominal = NominalTrajectory(PLANT, Maneuver(smoothness=smoothness))
    assert nominal.reference.continuity == smoothness
    for design in ("paper", "ltv", "lqr"):
        with pytest.raises(ParameterError, match=f"needs a reference r\\* of class C\\^4.*only "
                                                 f"C\\^{smoothness}"):
            StateFeedback(nominal, PAPER_POLES, design)
        with pytest.raises(ParameterError, match="class C\\^4"):
            ObserverGains(nominal, DEFAULT_OBSERVER_POLES, design)
    with pytest.raises(ParameterError, match="Silverman-Meadows rank test .* C\\^4"):
        rank_table(PLANT, Maneuver(smoothness=smoothness), t_end=8.0, samples=11)


def test_c4_references_feed_the_designs(planned):
    from bbtool.base.parameters import Maneuver
    from bbtool.base.poles import PAPER_POLES
    from bbtool.design.feedback import StateFeedback
    from bbtool.paper.planning import NominalTrajectory
    from bbtool.studies.scenarios import Scenario, run_scenario, run_summary

    # eq. (5) is C^4 at t_i (psi^(1..4)(0) = 0, psi^(5)(0) != 0); so is the min-time move
    paper = NominalTrajectory(PLANT, Maneuver())
    assert paper.reference.continuity == 4
    StateFeedback(NominalTrajectory(PLANT, Maneuver(smoothness=4)), PAPER_POLES, "ltv")
    move = planned["inward"]
    summary = run_summary(run_scenario(Scenario("state", reference=move, t_end=8.0,
                                                samples=401, x0=(0.82, 0, 0.02, 0))))
    assert summary["converged"]


def test_plan_plot_draws_the_min_time_move_beside_eq_5(planned):
    from bbtool.studies.tables import plan_table

    move = planned["inward"]
    fig = plan_table(PLANT, move, t_end=6.0, samples=101).figure()
    axes = fig.get_axes()
    assert len(axes) == 4
    theta_axis = axes[1]
    lines = {line.get_label(): line for line in theta_axis.get_lines()}
    t = np.asarray(lines[next(k for k in lines if k.startswith("min-time"))].get_xdata())
    assert t[-1] == pytest.approx(move.duration, rel=1e-9)
    paper = lines[next(k for k in lines if k.startswith("eq. (5)"))]
    assert np.asarray(paper.get_xdata())[-1] == pytest.approx(move.paper_duration, rel=1e-9)
    active = np.asarray(lines["active limit"].get_ydata(), dtype=float)
    assert np.nanmax(np.abs(active)) == pytest.approx(0.1, rel=1e-3)  # on the limit
    assert theta_axis.get_ylim()[1] > 0.1  # the band beyond the limit is shown
