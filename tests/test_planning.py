"""Off-line planning, section 3: eq. (5), (6), (7), checked against sympy."""

import math

import control as ct
import numpy as np
import pytest
import sympy as sp

from bbtool.base.errors import InfeasibleManeuverError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.base.taylor import Taylor
from bbtool.paper.planning import (
    NOMINAL_SIGNALS,
    NominalTrajectory,
    RestToRest,
    planner_system,
    psi_polynomial,
    shortest_feasible_duration,
)

from .conftest import T_SYM, paper_r_polynomial, reference_nominal

PLANT = PlantParameters()
MANEUVER = Maneuver()
s_sym = sp.symbols("s", real=True)
t_sym = T_SYM


def paper_psi_sympy():
    g = [252, 1050, 1800, 1575, 700, 126]
    return s_sym**5 * sum((-1) ** j * g[j] * s_sym**j for j in range(6))


def test_paper_psi_is_eq_5_and_meets_its_boundary_conditions():
    psi = psi_polynomial()
    expected = [float(c) for c in sp.Poly(paper_psi_sympy(), s_sym).all_coeffs()[::-1]]
    np.testing.assert_allclose(psi.coef, expected)
    assert psi(0.0) == 0.0 and psi(1.0) == pytest.approx(1.0, abs=1e-12)
    for k in range(1, 5):
        assert psi.deriv(k)(0.0) == 0.0
        assert abs(psi.deriv(k)(1.0)) < 1e-9
    assert psi.deriv(5)(0.0) != 0.0  # eq. (5) is C^4 at s = 0, no more


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6, 8])
def test_psi_family_against_its_definition(n):
    """psi_n: degree 2n+1, psi(0)=0, psi(1)=1, derivatives 1..n zero at both ends."""
    psi = psi_polynomial(n)
    assert psi.degree() == 2 * n + 1
    # independent construction: integral of s^n (1-s)^n, normalized
    integral = sp.Poly(s_sym**n * (1 - s_sym) ** n, s_sym).integrate()
    expected = [float(c / integral.eval(1)) for c in integral.all_coeffs()[::-1]]
    np.testing.assert_allclose(psi.coef, expected, atol=1e-9)
    s = np.linspace(0, 1, 11)
    np.testing.assert_allclose(psi(1 - s), 1 - psi(s), atol=1e-9)


def test_rest_to_rest_boundary_values_and_continuity():
    ball = RestToRest(MANEUVER)
    mv = MANEUVER
    psi = psi_polynomial()
    grid = np.linspace(0, 1, 10001)
    for eps in (1e-5, 1e-7):
        for edge in (mv.t_i, mv.t_f):
            left = ball.derivatives(edge - eps, 4)
            right = ball.derivatives(edge + eps, 4)
            at = ball.derivatives(edge, 4)
            for k in range(5):
                # a continuous r^(k) moves by at most eps * max|r^(k+1)| within eps of the edge
                bound = (
                    abs(mv.distance) * np.abs(psi.deriv(k + 1)(grid)).max() / mv.duration ** (k + 1)
                )
                assert abs(left[k] - at[k]) <= 1.01 * eps * bound + 1e-15
                assert abs(right[k] - at[k]) <= 1.01 * eps * bound + 1e-15
    # the paper's psi is C^4, not C^5: the fifth derivative jumps at t_i
    assert abs(ball.derivatives(mv.t_i, 5)[5]) > 1.0
    assert ball(mv.t_i) == mv.r_init and ball(mv.t_f) == pytest.approx(mv.r_final, abs=1e-12)
    assert ball(0.0) == mv.r_init and ball(7.9) == mv.r_final
    assert all(d == 0.0 for d in ball.derivatives(7.0, 6)[1:])
    assert all(d == 0.0 for d in ball.derivatives(1.0, 6)[1:])


def test_rest_to_rest_derivatives_are_exact():
    r = paper_r_polynomial(MANEUVER)
    ball = RestToRest(MANEUVER)
    times = np.array([2.1, 3.0, 3.75, 4.4, 5.45])
    got = ball.derivatives(times, 8)
    for k in range(9):
        expected = [float(sp.diff(r, t_sym, k).subs(t_sym, sp.Rational(str(t)))) for t in times]
        np.testing.assert_allclose(got[k], expected, rtol=1e-10, atol=1e-12 * 10**k)


def test_scalar_and_array_paths_agree():
    ball = RestToRest(MANEUVER)
    times = np.array([0.5, 2.0, 3.1, 5.5, 6.0])
    array = ball.derivatives(times, 6)
    for i, t in enumerate(times):
        scalar = ball.derivatives(float(t), 6)
        np.testing.assert_allclose([a[i] for a in array], scalar, rtol=1e-14, atol=1e-14)
        assert all(type(v) is float for v in scalar)


@pytest.mark.parametrize("t", [2.2, 2.9, 3.6, 4.8, 5.3])
def test_angle_and_torque_against_sympy(t):
    """theta_a* of eq. (6) with 5 derivatives and tau* of eq. (7) with 3, against sympy."""
    nominal = NominalTrajectory(PLANT, MANEUVER)
    got = nominal.derivatives(t, 5)
    expected = reference_nominal(PLANT, MANEUVER, t, 5)
    for name, g, e, orders in zip(("r", "theta", "tau"), got, expected, (6, 6, 4), strict=True):
        for k in range(orders):
            assert g[k] == pytest.approx(e[k], rel=1e-9, abs=1e-12), (name, k)


def test_outside_the_maneuver_the_nominal_is_the_equilibrium():
    nominal = NominalTrajectory(PLANT, MANEUVER)
    times = np.array([0.0, 1.0, 1.999, 5.501, 7.0, 8.0])
    table = nominal.table(times)
    np.testing.assert_array_equal(table["theta_ref"], 0.0)
    np.testing.assert_array_equal(table["theta_ref_dot"], 0.0)
    np.testing.assert_allclose(table["tau_ref"], PLANT.m * PLANT.g * table["r_ref"], rtol=1e-15)
    np.testing.assert_array_equal(table["centripetal_force"], 0.0)


def test_paper_sanity_figures():
    nominal = NominalTrajectory(PLANT, MANEUVER)
    table = nominal.table(np.linspace(0, 8, 20001))
    assert np.abs(table["theta_ref"]).max() == pytest.approx(0.0646, abs=5e-5)
    # NOTES.md: tau* stays within about [0.321, 0.892] N m
    assert table["tau_ref"].min() == pytest.approx(0.321, abs=5e-4)
    assert table["tau_ref"].max() == pytest.approx(0.892, abs=5e-4)


def test_shortest_feasible_duration_is_sharp():
    t_min = shortest_feasible_duration(PLANT, MANEUVER)
    assert t_min == pytest.approx(0.89, abs=0.01)  # NOTES: "about 0.9 s"
    NominalTrajectory(PLANT, MANEUVER.replace(t_f=MANEUVER.t_i + t_min * 1.001))
    with pytest.raises(InfeasibleManeuverError, match=rf"must exceed {t_min:.4g} s"):
        NominalTrajectory(PLANT, MANEUVER.replace(t_f=MANEUVER.t_i + t_min * 0.999))
    # scaling: twice the distance needs sqrt(2) times the duration
    far = MANEUVER.replace(r_final=MANEUVER.r_init - 1.0)
    assert shortest_feasible_duration(PLANT, far) == pytest.approx(t_min * math.sqrt(2))


def test_planner_system_outputs_the_nominal():
    nominal = NominalTrajectory(PLANT, MANEUVER)
    sys = planner_system(nominal)
    assert sys.ninputs == 0 and sys.nstates == 0
    assert sys.output_labels == ["r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot", "tau_ref"]
    times = np.linspace(0, 8, 41)
    resp = ct.input_output_response(sys, times, 0, evaluation_times=times)
    table = nominal.table(times)
    for name in ("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot", "tau_ref"):
        scale = np.abs(table[name]).max()
        np.testing.assert_allclose(resp.outputs[name], table[name], rtol=0, atol=1e-11 * scale)
    exact = ct.input_output_response(planner_system(nominal, tabulated=False), times, 0)
    expected = np.array([table[k] for k in NOMINAL_SIGNALS])
    np.testing.assert_allclose(exact.outputs, expected, rtol=1e-14, atol=1e-16)


@pytest.mark.parametrize("order", [3, 7])
def test_taylor_series_of_elementary_functions(order):
    """sin, cos, sqrt, arcsin, quotient against sympy's series of the same functions."""
    x = sp.symbols("x")
    base = sp.Rational(3, 10) + x / 2 - x**2 / 7 + x**3 / 3
    other = 2 + x - x**2
    u = Taylor([float(c) for c in sp.Poly(base, x).all_coeffs()[::-1]] + [0.0] * (order - 3))
    v = Taylor([float(c) for c in sp.Poly(other, x).all_coeffs()[::-1]] + [0.0] * (order - 2))
    cases = [
        (u.sin(), sp.sin(base)),
        (u.cos(), sp.cos(base)),
        (u.sqrt(), sp.sqrt(base)),
        (u.arcsin(), sp.asin(base)),
        (u / v, base / other),
        (u * v - 3.0, base * other - 3),
        (1.0 / v, 1 / other),
    ]
    for series, expr in cases:
        expected = sp.series(expr, x, 0, order + 1).removeO()
        coeffs = [float(expected.coeff(x, k)) for k in range(order + 1)]
        np.testing.assert_allclose(series.c, coeffs, rtol=1e-12, atol=1e-14)
