"""The time-varying LQR and Kalman-Bucy filter (design "lqr") against their definitions.

* at rest the gains are those of control.lqr and control.lqe;
* P(t) is symmetric positive definite and solves its Riccati differential equation
  (residual of the table's own derivative);
* an independent integration -- DOP853 on the full matrix P, with the exact A(t), b(t)
  of eq. (8) and python-control's boundary values -- gives the same k(t) and H(t) at
  several times;
* along solutions of the linearized closed loop the cost-to-go x^T P x decreases, by
  exactly the running cost (the LQR's optimality identity);
* bad weights fail with a message that says what is valid.
"""

from __future__ import annotations

from dataclasses import replace

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

from bbtool.base.errors import ParameterError, RiccatiError
from bbtool.design.feedback import StateFeedback
from bbtool.design.lqr import (
    DEFAULT_KALMAN_V,
    DEFAULT_KALMAN_W,
    DEFAULT_LQR_Q,
    DEFAULT_LQR_R,
    KalmanWeights,
    LQRWeights,
    _coefficients,
    kalman_design,
    kalman_residual,
    lqr_design,
    lqr_residual,
)
from bbtool.design.observer import ObserverGains
from bbtool.design.riccati import (
    PackedRate,
    _check_steps,
    pack,
    riccati_jacobian,
    riccati_rate,
    stabilizing_are,
    unpack,
)
from bbtool.paper.ltv import OUTPUT_ROW, input_vector, state_matrix
from bbtool.paper.planning import NominalTrajectory
from bbtool.studies.scenarios import Scenario

NOMINAL = NominalTrajectory()
MANEUVER = NOMINAL.maneuver
TIMES = np.array([0.0, 2.3, 3.0, 3.75, 4.4, 5.2, 6.5])


@pytest.fixture(scope="module")
def lqr():
    return lqr_design(NOMINAL)


@pytest.fixture(scope="module")
def kalman():
    return kalman_design(NOMINAL)


def rest(t):
    return state_matrix(NOMINAL, t), input_vector(NOMINAL, t)


# -- at rest: control.lqr and control.lqe ----------------------------------------------------
def test_after_the_maneuver_the_lqr_gain_is_control_lqr(lqr):
    A, b = rest(MANEUVER.t_f + 1.0)
    K, _, _ = ct.lqr(A, b.reshape(4, 1), np.diag(DEFAULT_LQR_Q), DEFAULT_LQR_R)
    for t in (MANEUVER.t_f, MANEUVER.t_f + 0.5, 100.0):
        np.testing.assert_allclose(lqr.gains(t), K.ravel(), rtol=1e-8)


def test_long_before_the_maneuver_the_lqr_gain_is_that_of_the_initial_rest(lqr):
    A, b = rest(0.0)
    K, _, _ = ct.lqr(A, b.reshape(4, 1), np.diag(DEFAULT_LQR_Q), DEFAULT_LQR_R)
    np.testing.assert_allclose(lqr.gains(-50.0), K.ravel(), rtol=1e-7)
    # ... while on [0, t_i] it already anticipates the maneuver
    assert np.abs(lqr.gains(MANEUVER.t_i) - K.ravel()).max() > 1e-3


def test_a_maneuver_that_stays_put_has_the_gains_of_control_lqr_and_lqe_throughout():
    """r_final = r_init: the nominal rests, P(t) is the ARE solution all along (nothing
    is left to settle after the maneuver)."""
    nominal = NominalTrajectory(NOMINAL.plant, replace(MANEUVER, r_final=MANEUVER.r_init))
    A, b = state_matrix(nominal, 0.0), input_vector(nominal, 0.0)
    K, _, _ = ct.lqr(A, b.reshape(4, 1), np.diag(DEFAULT_LQR_Q), DEFAULT_LQR_R)
    L, _, _ = ct.lqe(A, np.eye(4), OUTPUT_ROW.reshape(1, 4), np.diag(DEFAULT_KALMAN_W),
                     DEFAULT_KALMAN_V)
    lqr, kalman = lqr_design(nominal), kalman_design(nominal)
    for t in (-1.0, 2.0, 3.75, 5.5, 9.0):
        np.testing.assert_allclose(lqr.schedule(t), K.ravel(), rtol=1e-8)
        np.testing.assert_allclose(kalman.schedule(t), L.ravel(), rtol=1e-8)


def test_before_the_maneuver_the_filter_gain_is_control_lqe(kalman):
    A, _ = rest(0.0)
    L, _, _ = ct.lqe(A, np.eye(4), OUTPUT_ROW.reshape(1, 4), np.diag(DEFAULT_KALMAN_W),
                     DEFAULT_KALMAN_V)
    for t in (-3.0, 0.0, MANEUVER.t_i):
        np.testing.assert_allclose(kalman.gains(t), L.ravel(), rtol=1e-8)
    A, _ = rest(MANEUVER.t_f + 1.0)
    L, _, _ = ct.lqe(A, np.eye(4), OUTPUT_ROW.reshape(1, 4), np.diag(DEFAULT_KALMAN_W),
                     DEFAULT_KALMAN_V)
    np.testing.assert_allclose(kalman.gains(100.0), L.ravel(), rtol=1e-7)


# -- P(t): symmetric positive definite, Riccati residual ---------------------------------------
@pytest.mark.parametrize("which", ["lqr", "kalman"])
def test_the_riccati_solution_is_symmetric_positive_definite(which, request):
    design = request.getfixturevalue(which)
    t = np.linspace(-5.0, 12.0, 700)
    P = design.riccati(t)
    assert np.array_equal(P, np.swapaxes(P, 1, 2))
    eig = np.linalg.eigvalsh(P)
    assert (eig[:, 0] > 1e-8 * eig[:, -1]).all()


def test_the_tables_solve_the_riccati_differential_equations(lqr, kalman):
    t = np.linspace(-3.0, 10.0, 521)
    assert lqr_residual(lqr, t).max() < 1e-6
    assert kalman_residual(kalman, t).max() < 1e-6


def test_the_served_gain_table_is_the_gain_formula(lqr, kalman):
    t = np.linspace(-1.0, 9.0, 333)
    for design in (lqr, kalman):
        exact = design.gains(t)
        table = design.schedule.values(t)
        scale = np.abs(exact).max(axis=0)
        assert (np.abs(table - exact) / scale).max() < 1e-8
        np.testing.assert_allclose(design.schedule(3.3), design.schedule.values([3.3])[0],
                                   rtol=1e-13)


def test_jacobian_of_the_packed_riccati_equation():
    rng = np.random.default_rng(5)
    M = rng.normal(size=(4, 4))
    P, F, g, Q = M @ M.T + np.eye(4), rng.normal(size=(4, 4)), rng.normal(size=4), np.eye(4)
    p, h = pack(P), 1e-6
    numeric = np.stack([
        (pack(riccati_rate(unpack(p + h * e), F, g, 0.7, Q))
         - pack(riccati_rate(unpack(p - h * e), F, g, 0.7, Q))) / (2 * h)
        for e in np.eye(10)
    ], axis=1)
    np.testing.assert_allclose(riccati_jacobian(P, F, g, 0.7), numeric, atol=1e-7)


@pytest.mark.parametrize("form, sign", [("lqr", -1.0), ("filter", 1.0)])
def test_the_packed_rate_is_the_matrix_riccati_equation(form, sign):
    """PackedRate (the integrator's right-hand side) against (R) written with the exact
    A(t), b(t) of eq. (8), and its Jacobian against riccati_jacobian."""
    rng = np.random.default_rng(7)
    coefficients = _coefficients(NOMINAL, form)
    Q, s_w = np.diag([1.0, 2.0, 3.0, 4.0]), 0.7
    rate = PackedRate(coefficients.entries, coefficients.F0, coefficients.F_entries,
                      coefficients.column, coefficients.gamma_entry, s_w, Q, sign)
    for t in (0.5, 2.4, 3.75, 5.1, 7.0):
        A, b = state_matrix(NOMINAL, t), input_vector(NOMINAL, t)
        F, g = (A.T, b) if form == "lqr" else (A, OUTPUT_ROW)
        M = rng.normal(size=(4, 4))
        P = M @ M.T + np.eye(4)
        expected = sign * (F @ P + P @ F.T + Q - np.outer(P @ g, P @ g) / s_w)
        np.testing.assert_allclose(unpack(rate(t, pack(P))), expected, rtol=1e-10,
                                   atol=1e-10 * np.abs(expected).max())
        np.testing.assert_allclose(rate.jacobian(t, pack(P)),
                                   sign * riccati_jacobian(P, F, g, s_w), atol=1e-9)


def test_the_stabilizing_are_solution_is_scipys():
    A, b = rest(0.0)
    Q, R = np.diag(DEFAULT_LQR_Q), DEFAULT_LQR_R
    P = stabilizing_are(A.T, b, R, Q, "LQR design")
    np.testing.assert_allclose(P, solve_continuous_are(A, b.reshape(4, 1), Q, [[R]]),
                               rtol=1e-12)


def test_the_gain_table_takes_one_time_per_batch_member(lqr):
    t = np.array([-3.0, 0.4, 2.0, 3.1, 4.9, 5.5, 9.0])
    columns = lqr.schedule(t)
    assert columns.shape == (4, t.size)
    for j, s in enumerate(t):  # (the scalar path sums in another order: rounding only)
        np.testing.assert_allclose(columns[:, j], lqr.schedule(float(s)), rtol=1e-13)
    # each member's column depends on its own time only (batch independence)
    np.testing.assert_array_equal(lqr.schedule(t[::-1])[:, ::-1], columns)


# -- an independent integration ------------------------------------------------------------
def reference_P(t_from, P_from, t_to, form, weight, s_w):
    """P(t_to) by DOP853 on all 16 entries of P, with the exact A(t), b(t) of eq. (8)
    (Taylor arithmetic, not the tables) at every step and python-control's boundary value.
    """

    def rhs(t, p):
        P, A, b = p.reshape(4, 4), state_matrix(NOMINAL, t), input_vector(NOMINAL, t)
        if form == "lqr":  # -P' = A^T P + P A - P b b^T P / R + Q
            Pb = P @ b
            return -(A.T @ P + P @ A - np.outer(Pb, Pb) / s_w + weight).ravel()
        Pc = P[:, 0]  # P' = A P + P A^T - P c^T c P / V + W
        return (A @ P + P @ A.T - np.outer(Pc, Pc) / s_w + weight).ravel()

    sol = solve_ivp(rhs, (t_from, t_to), np.ravel(P_from), method="DOP853", rtol=1e-12,
                    atol=1e-12)
    return sol.y[:, -1].reshape(4, 4)


@pytest.mark.parametrize("t", [4.9, 3.75, 2.6, 1.0])
def test_lqr_gain_by_a_separate_integration(lqr, t):
    A, b = rest(MANEUVER.t_f)
    _, P_end, _ = ct.lqr(A, b.reshape(4, 1), np.diag(DEFAULT_LQR_Q), DEFAULT_LQR_R)
    P = reference_P(MANEUVER.t_f, P_end, t, "lqr", np.diag(DEFAULT_LQR_Q), DEFAULT_LQR_R)
    k = input_vector(NOMINAL, t) @ P / DEFAULT_LQR_R
    np.testing.assert_allclose(lqr.gains(t), k, rtol=1e-7)


@pytest.mark.parametrize("t", [2.6, 3.75, 5.0, 7.0])
def test_kalman_gain_by_a_separate_integration(kalman, t):
    A, _ = rest(0.0)
    _, P0, _ = ct.lqe(A, np.eye(4), OUTPUT_ROW.reshape(1, 4), np.diag(DEFAULT_KALMAN_W),
                      DEFAULT_KALMAN_V)
    P = reference_P(0.0, P0, t, "kalman", np.diag(DEFAULT_KALMAN_W), DEFAULT_KALMAN_V)
    np.testing.assert_allclose(kalman.gains(t), P[:, 0] / DEFAULT_KALMAN_V, rtol=1e-7)


# -- the cost-to-go ----------------------------------------------------------------------------
@pytest.mark.parametrize("x0", [(0.05, 0.0, 0.02, 0.0), (-0.1, 0.2, 0.0, -0.3)])
def test_cost_to_go_decreases_by_the_running_cost(lqr, x0):
    """V = x^T P x along x' = (A - b k^T) x: V(t0) - V(t1) = int (x^T Q x + R u^2) dt."""
    Q, R = np.diag(DEFAULT_LQR_Q), DEFAULT_LQR_R

    def rhs(t, z):
        x = z[:4]
        A, b = state_matrix(NOMINAL, t), input_vector(NOMINAL, t)
        u = -lqr.gains(t) @ x
        return np.concatenate([A @ x + b * u, [x @ Q @ x + R * u * u]])

    t = np.linspace(1.0, 6.0, 101)
    sol = solve_ivp(rhs, (t[0], t[-1]), [*x0, 0.0], t_eval=t, method="DOP853",
                    rtol=1e-11, atol=1e-13)
    x, cost = sol.y[:4].T, sol.y[4]
    V = np.einsum("ni,nij,nj->n", x, lqr.riccati(t), x)
    assert (np.diff(V) < 0).all()
    np.testing.assert_allclose(V[0] - V, cost, rtol=1e-6, atol=1e-9 * V[0])


# -- the design dispatch ------------------------------------------------------------------------
def test_state_feedback_and_observer_gains_serve_the_designs(lqr, kalman):
    k = StateFeedback(NOMINAL, design="lqr")
    h = ObserverGains(NOMINAL, design="lqr")
    np.testing.assert_allclose(k.gains(TIMES), lqr.gains(TIMES), rtol=1e-12)
    np.testing.assert_allclose(h.gains(TIMES), kalman.gains(TIMES), rtol=1e-12)
    assert k.weights == LQRWeights() and h.weights == KalmanWeights()
    heavier = StateFeedback(NOMINAL, design="lqr", weights=LQRWeights(q=(1e3, 10, 10, 1)))
    assert abs(heavier.gains(0.0)[0]) > abs(k.gains(0.0)[0])  # a heavier r weight: larger k1


def test_weights_need_the_lqr_design():
    with pytest.raises(ParameterError, match="weights are for design 'lqr' only"):
        StateFeedback(NOMINAL, design="paper", weights=LQRWeights())
    with pytest.raises(ParameterError, match="need design 'lqr'"):
        Scenario(design="ltv", kalman_weights=KalmanWeights())
    with pytest.raises(ParameterError, match="weights must be a LQRWeights"):
        lqr_design(NOMINAL, KalmanWeights())


# -- bad weights --------------------------------------------------------------------------------
@pytest.mark.parametrize("q, r, fragment", [
    ((1, 1, 1), 1.0, "must be 4 numbers"),
    ((1, -1, 1, 1), 1.0, "every entry must be a finite number >= 0, got -1.0"),
    ((1, np.nan, 1, 1), 1.0, "every entry must be a finite number, got nan"),
    ((1, 1, 1, 1), 0.0, "lqr_r (LQR input weight R) must be a positive finite number, got 0.0"),
    ((1, 1, 1, 1), np.inf, "must be a positive finite number, got inf"),
    ((1, 1, 1, 1), "x", "lqr_r (LQR input weight R) must be a positive finite number, got 'x'"),
    ((True, 1, 1, 1), 1.0, "lqr_q (LQR state weight Q): every entry must be a finite number"),
    (("1", 1, 1, 1), 1.0, "lqr_q (LQR state weight Q): every entry must be a finite number"),
])
def test_bad_lqr_weights(q, r, fragment):
    with pytest.raises(ParameterError) as info:
        LQRWeights(q, r)
    assert fragment in str(info.value)


def test_bad_kalman_weights():
    with pytest.raises(ParameterError, match=r"^kalman_v \(Kalman measurement noise V\)"):
        KalmanWeights(v=-1.0)
    with pytest.raises(ParameterError, match=r"^kalman_w \(Kalman process noise W\)"):
        KalmanWeights(w=(0, 0, -1, 0))


def test_weights_that_leave_the_rest_point_undetectable():
    # at rest A has eigenvalues +-(a23 a41)^(1/4) and +-i (a23 a41)^(1/4): with Q = 0
    # (or W = 0) the Riccati equation has no stabilizing solution
    with pytest.raises(RiccatiError, match=r"LQR design at t = 5\.5 s: the weight Q \(lqr_q\)"
                       r" leaves the mode with eigenvalue .*\(not detectable\)"):
        lqr_design(NOMINAL, LQRWeights(q=(0, 0, 0, 0)))
    with pytest.raises(RiccatiError, match=r"Kalman-Bucy observer design at t = 2 s: the weight"
                       r" W \(kalman_w\)"):
        kalman_design(NOMINAL, KalmanWeights(w=(0, 0, 0, 0)))
    # one weighted state is enough when it sees every mode (r'' = a23 theta, theta'' ~ a41 r)
    lqr_design(NOMINAL, LQRWeights(q=(0, 1, 0, 0)))


def test_loss_of_definiteness_and_blow_up_name_the_time():
    t = np.array([0.0, 0.5, 1.25, 2.0])
    good = pack(np.eye(4))
    steps = np.tile(good, (4, 1))
    steps[2] = pack(np.diag([1.0, 1.0, -1e-3, 1.0]))
    with pytest.raises(RiccatiError, match=r"loses positive definiteness at t = 1\.25 s"):
        _check_steps(t, steps, 1.0, "LQR design")
    steps = np.tile(good, (4, 1))
    steps[1] = pack(1e9 * np.eye(4))
    with pytest.raises(RiccatiError, match=r"blows up at t = 0\.5 s"):
        _check_steps(t, steps, 1.0, "LQR design")
    steps[1, 0] = np.nan
    with pytest.raises(RiccatiError, match=r"blows up at t = 0\.5 s"):
        _check_steps(t, steps, 1.0, "LQR design")


