"""The Euler-Lagrange model of section 2 against independent derivations."""

import math

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from bbtool.base.parameters import PlantParameters
from bbtool.paper.model import (
    coriolis_matrix,
    inertia_matrix,
    inertia_matrix_rate,
    plant_system,
    state_derivative,
    total_energy,
)

PLANT = PlantParameters()


def lagrangian_model():
    """Eq. (2) derived from the Lagrangian eq. (1) by sympy, as functions of (x, tau)."""
    t = sp.symbols("t")
    m, R, J, JB, g, tau = sp.symbols("m R J J_B g tau", positive=True)
    r, th = sp.Function("r")(t), sp.Function("theta")(t)
    T = sp.Rational(1, 2) * (
        (J + JB + m * r**2) * th.diff(t) ** 2 + (m + JB / R**2) * r.diff(t) ** 2
    )
    V = m * g * r * sp.sin(th)
    L = T - V
    eq_r = sp.diff(L.diff(r.diff(t)), t) - L.diff(r)
    eq_th = sp.diff(L.diff(th.diff(t)), t) - L.diff(th) - tau
    rdd, thdd = sp.symbols("rdd thdd")
    x = sp.symbols("x0:4")
    subs = {r.diff(t, 2): rdd, th.diff(t, 2): thdd}
    subs2 = {r.diff(t): x[1], th.diff(t): x[3]}
    eqs = [e.subs(subs).subs(subs2).subs({r: x[0], th: x[2]}) for e in (eq_r, eq_th)]
    sol = sp.solve(eqs, [rdd, thdd], dict=True)[0]
    params = (m, R, J, JB, g)
    return sp.lambdify((x, tau, params), [x[1], sol[rdd], x[3], sol[thdd]], "math")


def test_state_equations_match_lagrangian_derivation():
    f = lagrangian_model()
    rng = np.random.default_rng(1)
    for _ in range(20):
        plant = PlantParameters(*rng.uniform(0.05, 2.0, 5))
        x = rng.uniform([-1, -2, -1.2, -3], [1, 2, 1.2, 3])
        tau = rng.uniform(-1, 1)
        expected = f(x, tau, (plant.m, plant.R, plant.J, plant.J_B, plant.g))
        got = state_derivative(tuple(x), tau, plant)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_property_1_skew_symmetry():
    rng = np.random.default_rng(2)
    for _ in range(50):
        q, qd = rng.normal(size=2), rng.normal(size=2)
        N = inertia_matrix_rate(q, qd, PLANT) - 2 * coriolis_matrix(q, qd, PLANT)
        np.testing.assert_allclose(N, -N.T, atol=1e-15)
        assert abs(qd @ N @ qd) < 1e-14


def test_inertia_matrix_rate_is_the_derivative_of_D():
    q, qd, h = np.array([0.4, 0.1]), np.array([0.7, -0.3]), 1e-6
    fd = (inertia_matrix(q + h * qd, PLANT) - inertia_matrix(q - h * qd, PLANT)) / (2 * h)
    np.testing.assert_allclose(inertia_matrix_rate(q, qd, PLANT), fd, rtol=1e-8, atol=1e-12)


def test_property_2_energy_balance_under_time_varying_torque():
    """H(t) - H(0) equals the work of the torque, the integral of theta_dot tau."""

    def torque(t):
        return PLANT.m * PLANT.g * 0.5 + 0.02 * math.sin(3.0 * t) + 0.01 * t

    def rhs(t, z):
        tau = torque(t)
        dx = state_derivative(tuple(z[:4]), tau, PLANT)
        return [*dx, z[3] * tau]

    x0 = [0.5, 0.1, 0.05, -0.2]
    sol = solve_ivp(rhs, (0, 1.5), [*x0, 0.0], rtol=1e-12, atol=1e-14, dense_output=True)
    t = np.linspace(0, 1.5, 31)
    z = sol.sol(t)
    dH = total_energy(z[:4], PLANT) - total_energy(np.array(x0), PLANT)
    work = z[4]
    assert np.abs(work).max() > 1e-2  # the test is not vacuous
    np.testing.assert_allclose(dH, work, rtol=1e-8, atol=1e-8 * np.abs(work).max())


def test_energy_is_conserved_at_zero_torque_but_not_for_a_wrong_model():
    def rhs(t, z, tau_scale):
        dx = list(state_derivative(tuple(z), 0.0, PLANT))
        dx[3] *= tau_scale
        return dx

    x0 = np.array([0.3, 0.0, 0.1, 0.5])
    for scale, conserved in ((1.0, True), (1.01, False)):
        sol = solve_ivp(rhs, (0, 1.0), x0, args=(scale,), rtol=1e-12, atol=1e-14)
        drift = abs(total_energy(sol.y[:, -1], PLANT) - total_energy(x0, PLANT))
        assert (drift < 1e-10) == conserved


def test_plant_system_signals_and_params():
    sys = plant_system(PLANT)
    assert sys.input_labels == ["tau"]
    assert sys.state_labels == ["r", "r_dot", "theta", "theta_dot"]
    x, u = np.array([0.4, 0.2, 0.05, -0.1]), np.array([0.3])
    np.testing.assert_allclose(sys._rhs(0.0, x, u), state_derivative(tuple(x), 0.3, PLANT))
    heavy = PLANT.replace(m=0.3)
    np.testing.assert_allclose(
        sys.updfcn(0.0, x, u, {**sys.params, "m": 0.3}), state_derivative(tuple(x), 0.3, heavy)
    )


def test_invalid_plant_parameters_are_refused():
    from bbtool.base.errors import ParameterError

    bad = [("m", 0.0), ("R", -1.0), ("J", float("nan")), ("g", float("inf")), ("J_B", "x")]
    for field, value in bad:
        with pytest.raises(ParameterError, match=rf"PlantParameters\.{field} must be a positive"):
            PlantParameters(**{field: value})
