"""The optimal rest-to-rest planner (control.flatsys) against limits and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from bbtool.errors import InfeasibleManeuverError, ParameterError
from bbtool.optimal import (
    Limits,
    _flat_forward,
    _flat_reverse,
    optimal_rest_to_rest,
    shortest_paper_duration,
)
from bbtool.parameters import PlantParameters
from bbtool.planning import NominalTrajectory, approximate_angle, nominal_torque
from bbtool.taylor import Taylor

PLANT = PlantParameters()
RHO = 1.0 + PLANT.J_B / (PLANT.m * PLANT.R**2)


def paper_psi_peak_acceleration() -> float:
    s = sp.Symbol("s")
    gammas = (252, 1050, 1800, 1575, 700, 126)
    psi2 = sp.diff(s**5 * sum((-1) ** j * g * s**j for j, g in enumerate(gammas)), s, 2)
    roots = [z for z in sp.solve(sp.diff(psi2, s), s) if z.is_real and 0 <= z <= 1]
    return max(abs(float(psi2.subs(s, z))) for z in roots + [0, 1])


def hand_nominal(move, t):
    """theta, theta', tau of eq. (6)-(7) by hand from the move's polynomial psi."""
    T, d = move.duration, move.move.distance
    s = np.clip((t - move.t_i) / T, 0.0, 1.0)
    r = [move.move.r_init + d * move.psi(s)] + [
        d * move.psi.deriv(k)(s) / T**k for k in range(1, 5)
    ]
    u = RHO * r[2] / PLANT.g
    theta = -np.arcsin(u)
    theta_dot = -RHO * r[3] / (PLANT.g * np.sqrt(1 - u**2))
    theta_ddot = (np.sin(theta) * theta_dot**2 - RHO * r[4] / PLANT.g) / np.cos(theta)
    m = PLANT.m
    tau = (m * PLANT.g * r[0] * np.cos(theta) + 2 * m * r[0] * r[1] * theta_dot
           + (m * r[0] ** 2 + PLANT.J + PLANT.J_B) * theta_ddot)
    return theta, theta_dot, tau


@pytest.fixture(scope="module")
def planned():
    limits = Limits(theta_max=0.1, theta_dot_max=0.35, tau_max=1.1)
    return limits, optimal_rest_to_rest(PLANT, 0.8, 0.3, 2.0, limits)


def test_flat_maps_agree_with_eq_6_and_7():
    flag = [0.6, -0.2, 0.4, -1.3, 2.1]
    x, u = _flat_reverse(PLANT, [np.array(flag)])
    series = Taylor.from_derivatives(flag)
    theta = approximate_angle(PLANT, series)
    tau = nominal_torque(PLANT, series, theta)
    np.testing.assert_allclose(x, [0.6, -0.2, *theta.derivative_values()[:2]], rtol=1e-13)
    assert u[0] == pytest.approx(tau.value, rel=1e-13)
    np.testing.assert_allclose(_flat_forward(PLANT, x, u)[0], flag, rtol=1e-12, atol=1e-14)


def test_paper_duration_closed_form_for_the_angle_limit():
    expected = math.sqrt(RHO * 0.5 * paper_psi_peak_acceleration() / (PLANT.g * math.sin(0.1)))
    assert shortest_paper_duration(PLANT, 0.8, 0.3, Limits(0.1)) == pytest.approx(expected)


def test_optimal_move_inside_its_limits_at_every_instant(planned):
    limits, move = planned
    t = np.linspace(move.t_i, move.t_f, 20001)
    theta, theta_dot, tau = hand_nominal(move, t)
    assert np.max(np.abs(theta)) <= limits.theta_max
    assert np.max(np.abs(theta_dot)) <= limits.theta_dot_max
    assert np.max(np.abs(tau)) <= limits.tau_max
    # rest to rest: at r_init before, at r_final after, derivatives 1..4 zero at both ends
    for edge, r in ((move.t_i, 0.8), (move.t_f, 0.3)):
        values = move.derivatives(edge, 4)
        assert values[0] == pytest.approx(r, abs=1e-9)
        np.testing.assert_allclose(values[1:], 0.0, atol=1e-8)


def test_optimal_is_clearly_shorter_than_eq_5(planned):
    limits, move = planned
    assert move.duration < 0.9 * move.paper_duration
    # ... and no faster than the bang-bang bound on |r''| <= g sin(theta_max) / rho
    a_max = PLANT.g * math.sin(limits.theta_max) / RHO
    assert move.duration > 2 * math.sqrt(0.5 / a_max)
    # eq. (5) itself at the optimal duration breaks a limit
    from bbtool.optimal import within_limits
    from bbtool.parameters import Maneuver
    from bbtool.planning import RestToRest

    quick = RestToRest(Maneuver(0.8, 0.3, 2.0, 2.0 + move.duration))
    assert not within_limits(PLANT, quick, limits)[0]


def test_optimal_move_feeds_the_pipeline(planned):
    from bbtool.scenarios import Scenario, run_scenario, run_summary

    _, move = planned
    nominal = NominalTrajectory(PLANT, move)
    assert nominal.maneuver is None  # eq. (4) is for eq. (5)'s polynomial
    # t_end 8 s: the settling window [7, 8] s of the convergence criterion comes 3 s
    # after the move ends
    summary = run_summary(run_scenario(Scenario("state", reference=move, t_end=8.0,
                                                samples=401, x0=(0.82, 0, 0.02, 0))))
    assert summary["converged"]


def test_limits_that_no_move_satisfies():
    with pytest.raises(InfeasibleManeuverError, match="m g |r| = 0.8633 N m"):
        optimal_rest_to_rest(PLANT, 0.8, 0.3, 2.0, Limits(0.1, tau_max=0.8))
    with pytest.raises(ParameterError, match="must differ"):
        optimal_rest_to_rest(PLANT, 0.5, 0.5, 2.0, Limits(0.1))
    for bad in (0.0, math.pi / 2, math.nan):
        with pytest.raises(ParameterError):
            Limits(bad)
    with pytest.raises(ParameterError, match="positive"):
        Limits(0.1, theta_dot_max=-1.0)
