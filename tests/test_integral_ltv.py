"""Exact LTV pole placement with integral action (IntegralFeedback(design="ltv")).

The reference is independent of bbtool's Taylor propagation and of its Silverman-Meadows
code: r*(t) of eq. (5) as a sympy polynomial, theta_a* of eq. (6) and tau* of eq. (7)
lambdified for complex t, the Jacobians of eq. (2) by sympy, and the Taylor coefficients
of A_a(t), b_a(t) around a time from Cauchy's integral formula (an FFT on a circle in the
complex t-plane: everything is analytic inside the maneuver).  With truncated power
series the test builds the Silverman-Meadows matrix of (A_a, b_a), its inverse, the rows
q_k of the controller canonical transformation T(t) and T'(t), and checks that
T (A_a - b_a k_a^T) T^{-1} + T' T^{-1} is the companion matrix of
(lambda + 2)^4 (lambda - P) at sample times, then that the transition matrix of the
closed loop, by DOP853, is T(t1)^{-1} exp(F (t1 - t0)) T(t0).
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import bbtool as bb
from bbtool.base.errors import GainBoundError, SingularDesignError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.design.integral import AugmentedLTV, IntegralFeedback
from bbtool.paper.ltv import input_vector, state_matrix
from bbtool.paper.planning import NominalTrajectory
from bbtool.paper.silverman import uniform_rank

from .conftest import T_SYM, paper_r_polynomial

PLANT = PlantParameters()
#: A 5.5 s maneuver: on the paper's 3.5 s one the 5-state LTV gains jump at t_i by
#: three orders of magnitude (the formula needs r*^(12), which eq. (5) switches on there).
MANEUVER = Maneuver(t_f=7.5)
NOMINAL = NominalTrajectory(PLANT, MANEUVER)
POLES = (-2.0, -2.0, -2.0, -2.0)
P_INTEGRAL = -3.0
ORDER = 12  # Taylor coefficients kept: q_4' needs A_a to order 8 and b_a to order 9


@pytest.fixture(scope="module")
def design():
    return IntegralFeedback(NOMINAL, POLES, P_INTEGRAL, design="ltv")


def _plant_functions():
    """A(z), b(z) of eq. (8) for complex z in (t_i, t_f): sympy Jacobians of eq. (2)
    along r* (eq. (5)), theta_a* (eq. (6)) and tau* (eq. (7)), as numpy functions."""
    m, g, J, JB = PLANT.m, PLANT.g, PLANT.J, PLANT.J_B
    M = m + JB / PLANT.R**2
    r = paper_r_polynomial(MANEUVER)
    theta = -sp.asin((M / m) / g * sp.diff(r, T_SYM, 2))
    rd, thd, thdd = sp.diff(r, T_SYM), sp.diff(theta, T_SYM), sp.diff(theta, T_SYM, 2)
    tau = m * g * r * sp.cos(theta) + 2 * m * r * rd * thd + (m * r**2 + J + JB) * thdd
    x0, x1, x2, x3, u = sp.symbols("x0:4 u")
    f = sp.Matrix([
        x1,
        (m * x0 * x3**2 - m * g * sp.sin(x2)) / M,
        x3,
        (u - 2 * m * x0 * x1 * x3 - m * g * x0 * sp.cos(x2)) / (m * x0**2 + J + JB),
    ])
    jac = sp.lambdify((x0, x1, x2, x3, u), f.jacobian([x0, x1, x2, x3, u]), "numpy")
    along = sp.lambdify(T_SYM, [r, rd, theta, thd, tau], "numpy")

    def pair(z):
        full = np.array(jac(*along(z)), dtype=complex)
        A = np.zeros((5, 5), dtype=complex)
        A[:4, :4] = full[:, :4]
        A[4, 0] = 1.0  # z' = r - r*
        b = np.zeros(5, dtype=complex)
        b[:4] = full[:, 4]
        return A, b

    return pair


PAIR = _plant_functions()


def taylor_coefficients(t0, radius=0.4, points=64):
    """Taylor coefficients of A_a, b_a at t0 (shape (ORDER+1, 5, 5), (ORDER+1, 5)) by
    the trapezoidal rule for Cauchy's formula on |z - t0| = radius."""
    z = t0 + radius * np.exp(2j * np.pi * np.arange(points) / points)
    values = [PAIR(zj) for zj in z]
    A = np.fft.fft(np.stack([v[0] for v in values]), axis=0) / points
    b = np.fft.fft(np.stack([v[1] for v in values]), axis=0) / points
    scale = radius ** -np.arange(ORDER + 1)
    return (A[: ORDER + 1].real * scale[:, None, None], b[: ORDER + 1].real * scale[:, None])


def product(X, Y):
    """Truncated product of matrix/vector power series (leading axis: the coefficients)."""
    return np.stack([sum(np.matmul(X[i], Y[k - i]) for i in range(k + 1))
                     for k in range(len(X))])


def derivative(X):
    """d/dt of a power series (the last coefficient is lost: fill with zero)."""
    k = np.arange(1, len(X)).reshape(-1, *([1] * (X.ndim - 1)))
    return np.concatenate([X[1:] * k, np.zeros_like(X[:1])])


def inverse(X):
    """The power series of X(t)^-1."""
    W = [np.linalg.inv(X[0])]
    for k in range(1, len(X)):
        W.append(-W[0] @ sum(X[i] @ W[k - i] for i in range(1, k + 1)))
    return np.stack(W)


def canonical_transformation(t0):
    """(T(t0), T'(t0)) with rows q_0 = e_5^T C^-1, q_{k+1} = q_k A_a + q_k'."""
    A, b = taylor_coefficients(t0)
    columns = [b[..., None]]  # p_0 = b, p_{k+1} = A p_k - p_k'
    for _ in range(4):
        columns.append(product(A, columns[-1]) - derivative(columns[-1]))
    C = np.concatenate(columns, axis=-1)
    rows = [inverse(C)[:, 4:5, :]]
    for _ in range(4):
        rows.append(product(rows[-1], A) + derivative(rows[-1]))
    T = np.concatenate(rows, axis=-2)
    return T[0], T[1]


def companion(poles):
    coefficients = np.poly(poles).real  # lambda^5 + c_1 lambda^4 + ... + c_5
    F = np.eye(5, k=1)
    F[4, :] = -coefficients[:0:-1]
    return F


@pytest.mark.parametrize("t0", [2.8, 4.0, 5.25, 6.6])
def test_the_closed_loop_is_the_companion_matrix_in_canonical_coordinates(design, t0):
    A, b = (x[0] for x in taylor_coefficients(t0))
    T, T_dot = canonical_transformation(t0)
    k = design.gains(t0)
    F = (T @ (A - np.outer(b, k)) + T_dot) @ np.linalg.inv(T)
    expected = companion([*POLES, P_INTEGRAL])
    np.testing.assert_allclose(F, expected, atol=1e-8 * np.abs(expected).max())
    # the frozen-time design places the same polynomial only frozen-time
    k_paper = IntegralFeedback(NOMINAL, POLES, P_INTEGRAL).gains(t0)
    F_paper = (T @ (A - np.outer(b, k_paper)) + T_dot) @ np.linalg.inv(T)
    assert np.abs(F_paper - expected).max() > 1e-3 * np.abs(expected).max()


def test_the_transition_matrix_is_that_of_the_companion_matrix(design):
    """Phi_cl(t1, t0) of x' = (A_a - b_a k_a^T) x by DOP853 (A_a, b_a from bbtool's
    eq. (8) augmented by hand, k_a from the verified table) equals
    T(t1)^-1 exp(F (t1 - t0)) T(t0)."""
    def rhs(t, y):
        A = np.zeros((5, 5))
        A[:4, :4] = state_matrix(NOMINAL, t)
        A[4, 0] = 1.0
        b = np.zeros(5)
        b[:4] = input_vector(NOMINAL, t)
        return ((A - np.outer(b, design.schedule(t))) @ y.reshape(5, 5)).ravel()

    t0, t1 = 3.0, 5.0
    phi = solve_ivp(rhs, (t0, t1), np.eye(5).ravel(), method="DOP853", rtol=1e-11,
                    atol=1e-12).y[:, -1].reshape(5, 5)
    T0, T1 = canonical_transformation(t0)[0], canonical_transformation(t1)[0]
    expected = np.linalg.solve(T1, expm(companion([*POLES, P_INTEGRAL]) * (t1 - t0)) @ T0)
    np.testing.assert_allclose(phi, expected, rtol=1e-5, atol=1e-7 * np.abs(expected).max())


def test_the_gains_at_rest_are_the_frozen_ones(design):
    frozen = IntegralFeedback(NOMINAL, POLES, P_INTEGRAL, design="paper")
    t = np.array([0.0, 1.5, 8.0, 12.0])
    np.testing.assert_allclose(design.gains(t), frozen.gains(t), rtol=1e-9)
    table = design.schedule.values(np.linspace(0, 10, 101))
    np.testing.assert_allclose(table, design.gains(np.linspace(0, 10, 101)), rtol=0,
                               atol=1e-9 * np.abs(table).max())


def test_uniform_controllability_of_the_augmented_pair_is_required():
    """A maneuver whose augmented pair loses Silverman-Meadows rank is refused, with
    the verdict of uniform_rank; the paper's maneuver is regular but its gains jump at
    t_i far above the gain bound."""
    lost = NominalTrajectory(PLANT, Maneuver(smoothness=12))
    verdict = uniform_rank(AugmentedLTV(lost), *lost.analysis_window(), "controllability")
    assert not verdict.uniform
    with pytest.raises(SingularDesignError, match=r"augmented pair \(A_a, b_a\) vanishes at "
                       rf"t = {verdict.singular_times[0]:.6g} s"):
        IntegralFeedback(lost, POLES, P_INTEGRAL, design="ltv")
    assert uniform_rank(AugmentedLTV(NOMINAL), *NOMINAL.analysis_window()).uniform
    with pytest.raises(GainBoundError, match=r"LTV state-feedback design with integral "
                       r"action .* k_I reaches .* at t = 2 s"):
        IntegralFeedback(NominalTrajectory(), POLES, P_INTEGRAL, design="ltv")


def hand_written_loop(feedback, plant, x0, t):
    """Eq. (2) with ``plant`` (the real rig), tau = tau* - k^T (x - x*) - k_I z and
    z' = r - r*, by DOP853 with the design's gain table (no IO systems, no fused loop)."""
    nominal = feedback.nominal
    m, g, M = plant.m, plant.g, plant.m + plant.J_B / plant.R**2

    def rhs(s, y):
        r, rd, th, thd, z = y
        ref = nominal.outputs(s)
        k = feedback.schedule(s)
        tau = ref[4] - k[:4] @ (y[:4] - np.asarray(ref[:4])) - k[4] * z
        rdd = (m * r * thd**2 - m * g * np.sin(th)) / M
        thdd = (tau - 2 * m * r * rd * thd - m * g * r * np.cos(th)) / (
            m * r**2 + plant.J + plant.J_B)
        return [rd, rdd, thd, thdd, r - ref[0]]

    return solve_ivp(rhs, (t[0], t[-1]), [*x0, 0.0], t_eval=t, method="DOP853",
                     rtol=1e-10, atol=1e-12)


def test_the_simulated_loop_is_the_hand_written_one(design):
    """bbtool's loop (scenario, rig with mismatch) against the hand-written DOP853 loop."""
    actual = PlantParameters(m=0.105)
    scenario = bb.Scenario(maneuver=MANEUVER, t_end=9.0, samples=91, design="ltv",
                           integral_pole=P_INTEGRAL, rig=bb.Rig(actual=actual))
    resp = bb.run_scenario(scenario)
    ref = hand_written_loop(design, actual, scenario.plant_x0, resp.time)
    np.testing.assert_allclose(resp.outputs["r"], ref.y[0], atol=2e-6)
    np.testing.assert_allclose(resp.outputs["theta"], ref.y[2], atol=2e-6)
