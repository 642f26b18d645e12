"""The LQR with integral action (bbtool.design.lqr.integral_lqr_design) against its definition.

The 5-state system augmented with z' = r - r* (A_a = [[A, 0], [e_1^T, 0]], b_a = [b; 0])
is built here by hand from eq. (8); the references are python-control's ``lqr`` of the
augmented pair at rest, scipy's ARE solution and a DOP853 integration of the full 5x5
matrix Riccati equation.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bbtool.base.errors import ParameterError, RiccatiError
from bbtool.design.integral import IntegralFeedback
from bbtool.design.lqr import (
    DEFAULT_LQR_Q,
    DEFAULT_LQR_QI,
    DEFAULT_LQR_R,
    LQRWeights,
    _coefficients,
    integral_lqr_design,
    lqr_residual,
)
from bbtool.design.riccati import PackedRate, pack, riccati_jacobian, unpack
from bbtool.paper.ltv import input_vector, state_matrix
from bbtool.paper.planning import NominalTrajectory

NOMINAL = NominalTrajectory()
MANEUVER = NOMINAL.maneuver
QI = 500.0
WEIGHTS = LQRWeights(qi=QI)
Q5 = np.diag([*DEFAULT_LQR_Q, QI])


@pytest.fixture(scope="module")
def design():
    return integral_lqr_design(NOMINAL, WEIGHTS)


def augmented(t):
    """(A_a(t), b_a(t)) by hand from eq. (8)."""
    A = np.zeros((5, 5))
    A[:4, :4] = state_matrix(NOMINAL, t)
    A[4, 0] = 1.0
    b = np.zeros(5)
    b[:4] = input_vector(NOMINAL, t)
    return A, b


def test_at_rest_the_gains_are_control_lqr_of_the_augmented_pair(design):
    for t_rest, times in ((MANEUVER.t_f + 1.0, (MANEUVER.t_f, 7.0, 100.0)), (0.0, (-50.0,))):
        A, b = augmented(t_rest)
        K, _, E = ct.lqr(A, b.reshape(5, 1), Q5, DEFAULT_LQR_R)
        assert (E.real < 0).all()
        for t in times:
            np.testing.assert_allclose(design.gains(t), K.ravel(), rtol=1e-7)
    # the integral gain is that of the weights: k_I^2 R = Q_I for the integrator's row
    assert design.gains(100.0)[4] ** 2 == pytest.approx(QI / DEFAULT_LQR_R, rel=1e-6)


@pytest.mark.parametrize("t", [4.9, 3.75, 2.6, 1.0])
def test_the_riccati_solution_by_a_separate_integration(design, t):
    """DOP853 on all 25 entries of the 5x5 equation, backward from python-control's ARE
    solution of the augmented pair at the final rest, with the exact A(t), b(t)."""
    A, b = augmented(MANEUVER.t_f)
    _, P_end, _ = ct.lqr(A, b.reshape(5, 1), Q5, DEFAULT_LQR_R)

    def rhs(s, p):
        P = p.reshape(5, 5)
        A, b = augmented(s)
        Pb = P @ b
        return -(A.T @ P + P @ A - np.outer(Pb, Pb) / DEFAULT_LQR_R + Q5).ravel()

    sol = solve_ivp(rhs, (MANEUVER.t_f, t), P_end.ravel(), method="DOP853", rtol=1e-12,
                    atol=1e-12)
    P = sol.y[:, -1].reshape(5, 5)
    np.testing.assert_allclose(design.riccati(t), P, rtol=1e-6, atol=1e-7 * np.abs(P).max())
    np.testing.assert_allclose(design.gains(t), augmented(t)[1] @ P / DEFAULT_LQR_R, rtol=1e-7)


def test_the_packed_rate_is_the_matrix_riccati_equation():
    """The 15-entry packed right-hand side against -(A_a^T P + P A_a - P b_a b_a^T P / R
    + Q) with the hand-built pair, and its Jacobian against finite differences."""
    rng = np.random.default_rng(3)
    c = _coefficients(NOMINAL, "lqr", integral=True)
    rate = PackedRate(c.entries, c.F0, c.F_entries, c.column, c.gamma_entry, DEFAULT_LQR_R,
                      Q5, -1.0)
    for t in (0.5, 2.4, 3.75, 5.1, 7.0):
        A, b = augmented(t)
        M = rng.normal(size=(5, 5))
        P = M @ M.T + np.eye(5)
        p = pack(P)
        assert p.shape == (15,)
        expected = -(A.T @ P + P @ A - np.outer(P @ b, P @ b) / DEFAULT_LQR_R + Q5)
        np.testing.assert_allclose(unpack(rate(t, p)), expected, rtol=1e-10,
                                   atol=1e-10 * np.abs(expected).max())
        h = 1e-6
        numeric = np.stack([(rate(t, p + h * e) - rate(t, p - h * e)) / (2 * h)
                            for e in np.eye(15)], axis=1)
        np.testing.assert_allclose(rate.jacobian(t, p), numeric, atol=1e-6)
        np.testing.assert_allclose(rate.jacobian(t, p),
                                   -riccati_jacobian(P, A.T, b, DEFAULT_LQR_R), atol=1e-9)


def test_pack_and_unpack_of_a_5x5_matrix():
    M = np.arange(25.0).reshape(5, 5)
    S = M + M.T
    p = pack(S)
    assert p.tolist() == [S[i, j] for i in range(5) for j in range(i, 5)]
    np.testing.assert_array_equal(unpack(p), S)


def test_the_table_solves_the_riccati_equation(design):
    assert lqr_residual(design, np.linspace(-3.0, 8.0, 23)).max() < 1e-6
    P = design.riccati(np.linspace(-3.0, 8.0, 23))
    assert (np.linalg.eigvalsh(P)[:, 0] > 0).all()


def test_integral_feedback_serves_the_lqr_design(design):
    feedback = IntegralFeedback(NOMINAL, design="lqr", weights=WEIGHTS)
    t = np.linspace(0.0, 8.0, 33)
    np.testing.assert_allclose(feedback.gains(t), design.gains(t), rtol=1e-12)
    np.testing.assert_allclose(feedback.schedule.values(t), design.gains(t), rtol=1e-7,
                               atol=1e-8 * np.abs(design.gains(t)).max())
    assert feedback.integral_pole is None and feedback.schedule.values(t).shape == (33, 5)
    # no weight Q_I given: the documented default
    default = IntegralFeedback(NOMINAL, design="lqr")
    assert default.weights.integral_diagonal[-1] == DEFAULT_LQR_QI
    assert default.gains(100.0)[4] ** 2 == pytest.approx(DEFAULT_LQR_QI / DEFAULT_LQR_R,
                                                         rel=1e-6)


@pytest.mark.parametrize("qi", [0.0, -1.0, float("nan"), float("inf"), "x"])
def test_bad_integral_weight(qi):
    with pytest.raises(ParameterError, match=r"^lqr_qi \(LQR weight Q_I of the integral") as info:
        LQRWeights(qi=qi)
    assert info.value.parameter == "lqr_qi"


def test_a_pole_given_to_the_lqr_design_is_refused():
    with pytest.raises(ParameterError, match="the lqr design places no poles.*lqr_qi"):
        IntegralFeedback(NOMINAL, integral_pole=-2.0, design="lqr")


def test_an_undetectable_weight_names_the_integral_weight():
    """Without weight on r and on z, the unstable ball mode is invisible at rest."""
    weights = LQRWeights(q=(0.0, 0.0, 1.0, 1.0), qi=1e-300)
    with pytest.raises(RiccatiError, match=r"integral action.*Q, Q_I \(lqr_q, lqr_qi\)"):
        integral_lqr_design(NOMINAL, weights)
