"""Gain designs of section 4.1 and 4.2 against their defining properties."""

import control as ct
import numpy as np
import pytest
from scipy.linalg import expm

from bbtool.base.errors import PoleError, SingularDesignError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.base.poles import characteristic_coefficients
from bbtool.design.feedback import (
    StateFeedback,
    controller_canonical_rows,
    frozen_ackermann_gains,
    ltv_state_gains,
    paper_state_gains,
    state_design_denominator,
)
from bbtool.design.observer import (
    ObserverGains,
    ltv_observer_gains,
    observer_canonical_columns,
    observer_design_denominator,
)
from bbtool.paper.ltv import (
    OUTPUT_ROW,
    BallBeamLTV,
    input_vector,
    linearization_entries,
    state_matrix,
)
from bbtool.paper.planning import NominalTrajectory

TIMES = np.concatenate([[0.0, 1.0], np.linspace(2.0, 5.5, 71), [6.0, 8.0]])
POLE_SETS = [(-2, -2, -2, -2), (-1 + 2j, -1 - 2j, -3, -4.5), (-0.5, -6, -2 + 0.1j, -2 - 0.1j)]


def char_poly(M):
    return np.real(np.poly(M))


@pytest.mark.parametrize("poles", POLE_SETS)
def test_paper_state_gains_give_the_target_polynomial(paper_nominal, poles):
    gamma = characteristic_coefficients(poles)
    target = np.concatenate([[1.0], gamma[::-1]])
    k = StateFeedback(paper_nominal, poles).gains(TIMES)
    A, b = state_matrix(paper_nominal, TIMES), input_vector(paper_nominal, TIMES)
    for i in range(len(TIMES)):
        closed = A[i] - np.outer(b[i], k[i])
        np.testing.assert_allclose(char_poly(closed), target, rtol=1e-9, atol=1e-9)


def test_the_printed_k3_is_misprinted(paper_nominal):
    """The printed k3 does not place the poles; the corrected one does."""
    t = np.array([3.0, 4.0])
    e = linearization_entries(paper_nominal, t)
    g1, g2, g3, g4 = characteristic_coefficients((-2, -2, -2, -2))
    a21, a23, a24, a43, b4 = e["a21"], e["a23"], e["a24"], e["a43"], e["b4"]
    printed_k3 = (
        (a21 * (a23 - a24 * g4) - a24 * g2 + (a43 + g3) * a23) + a24**2 * (g1 - a43 * a21)
    ) / ((a23**2 - a21 * a24**2 * a23) * b4)
    k = np.stack(paper_state_gains(e, (g1, g2, g3, g4)), axis=-1)
    assert np.all(np.abs(printed_k3 - k[:, 2]) > 0.1 * np.abs(k[:, 2]))
    A, b = state_matrix(paper_nominal, t), input_vector(paper_nominal, t)
    wrong = k.copy()
    wrong[:, 2] = printed_k3
    target = [1, 8, 24, 32, 16]
    for i in range(2):
        assert not np.allclose(char_poly(A[i] - np.outer(b[i], wrong[i])), target, rtol=1e-3)


def test_closed_forms_agree_with_ackermann_and_place(paper_nominal):
    poles = (-1.5, -2.5, -3.0, -4.0)
    gamma = characteristic_coefficients(poles)
    A, b = state_matrix(paper_nominal, TIMES), input_vector(paper_nominal, TIMES)
    k = StateFeedback(paper_nominal, poles).gains(TIMES)
    np.testing.assert_allclose(frozen_ackermann_gains(A, b, gamma), k, rtol=1e-9, atol=1e-12)
    for i in (0, 20, 45, 70):
        k_place = ct.place(A[i], b[i][:, None], poles)[0]
        np.testing.assert_allclose(k_place, k[i], rtol=1e-7)


@pytest.mark.parametrize("poles", POLE_SETS)
def test_paper_observer_gains_give_the_target_polynomial(paper_nominal, poles):
    beta = characteristic_coefficients(poles)
    target = np.concatenate([[1.0], beta[::-1]])
    H = ObserverGains(paper_nominal, poles).gains(TIMES)
    A = state_matrix(paper_nominal, TIMES)
    for i in range(len(TIMES)):
        closed = A[i] - np.outer(H[i], OUTPUT_ROW)
        np.testing.assert_allclose(char_poly(closed), target, rtol=1e-9, atol=1e-8)
    # duality: python-control's place on (A^T, c^T)
    distinct = (-3.0, -4.0, -5.0, -6.0)
    H2 = ObserverGains(paper_nominal, distinct).gains(TIMES)
    for i in (0, 30, 60):
        L = ct.place(A[i].T, OUTPUT_ROW[:, None], distinct)[0]
        np.testing.assert_allclose(L, H2[i], rtol=1e-7)


def companion_controller(gamma):
    n = len(gamma)
    F = np.eye(n, k=1)
    F[-1, :] = -np.asarray(gamma)
    return F


def companion_observer(beta):
    n = len(beta)
    G = np.eye(n, k=1)
    G[:, 0] = -np.asarray(beta)[::-1]
    return G


def transition_matrix(closed_loop, t0, t1, steps=1000):
    """Phi(t1, t0) of x' = M(t) x by classical RK4 on ``steps`` steps; ``closed_loop`` maps
    the (2 steps + 1,) stage times to M there, (2 steps + 1, n, n), in one call.  On the
    cases here it is within 3e-11 (relative) of DOP853 at rtol 1e-11."""
    h = (t1 - t0) / steps
    M = closed_loop(np.linspace(t0, t1, 2 * steps + 1))
    phi = np.eye(M.shape[-1])
    for k in range(steps):
        start, middle, end = M[2 * k], M[2 * k + 1], M[2 * k + 2]
        k1 = start @ phi
        k2 = middle @ (phi + h / 2 * k1)
        k3 = middle @ (phi + h / 2 * k2)
        k4 = end @ (phi + h * k3)
        phi = phi + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return phi


def outer(u, v):
    """u_n v_n^T for every time n, (N, 4) x (N, 4) -> (N, 4, 4)."""
    return np.einsum("ni,nj->nij", u, np.broadcast_to(v, np.shape(u)))


@pytest.mark.parametrize("poles", [(-2, -2, -2, -2), (-1 + 1j, -1 - 1j, -2, -3)])
def test_ltv_state_design_is_lyapunov_equivalent_to_the_companion_form(paper_nominal, poles):
    """Phi_cl(t1, t0) = T(t1)^{-1} exp(F (t1 - t0)) T(t0): constant dynamics in z = T x."""
    model = BallBeamLTV(paper_nominal)
    gamma = characteristic_coefficients(poles)

    def closed(t):
        A = state_matrix(paper_nominal, t)
        return A - outer(input_vector(paper_nominal, t), ltv_state_gains(model, t, gamma))

    t0, t1 = 2.6, 4.1
    phi = transition_matrix(closed, t0, t1)
    T0, T1 = (controller_canonical_rows(model, t)[0, :4] for t in (t0, t1))
    expected = np.linalg.solve(T1, expm(companion_controller(gamma) * (t1 - t0)) @ T0)
    np.testing.assert_allclose(phi, expected, rtol=1e-6, atol=1e-8 * np.abs(expected).max())
    # ... which the frozen-time design does not achieve
    k_paper = StateFeedback(paper_nominal, poles).gains

    def closed_paper(t):
        A = state_matrix(paper_nominal, t)
        return A - outer(input_vector(paper_nominal, t), k_paper(t))

    phi_paper = transition_matrix(closed_paper, t0, t1)
    assert np.abs(phi_paper - expected).max() > 1e-3 * np.abs(expected).max()


def test_ltv_canonical_rows_meet_q_b_conditions(paper_nominal):
    model = BallBeamLTV(paper_nominal)
    t = np.linspace(2.1, 5.4, 7)
    rows = controller_canonical_rows(model, t)
    qb = np.einsum("nkj,nj->nk", rows[:, :4], input_vector(paper_nominal, t))
    np.testing.assert_allclose(qb, np.tile([0, 0, 0, 1.0], (7, 1)), atol=1e-9)
    cols = observer_canonical_columns(model, t)
    np.testing.assert_allclose(cols[:, 0, :4], np.tile([0, 0, 0, 1.0], (7, 1)), atol=1e-9)


@pytest.mark.parametrize("poles", [(-5, -5, -5, -5), (-3 + 1j, -3 - 1j, -4, -6)])
def test_ltv_observer_design_gives_constant_error_dynamics(paper_nominal, poles):
    model = BallBeamLTV(paper_nominal)
    beta = characteristic_coefficients(poles)

    def closed(t):
        H = ltv_observer_gains(model, t, beta)
        return state_matrix(paper_nominal, t) - outer(H, OUTPUT_ROW)

    t0, t1 = 2.4, 3.9
    phi = transition_matrix(closed, t0, t1)
    S0, S1 = (observer_canonical_columns(model, t)[0, :, 3::-1] for t in (t0, t1))
    expected = S1 @ expm(companion_observer(beta) * (t1 - t0)) @ np.linalg.inv(S0)
    np.testing.assert_allclose(phi, expected, rtol=1e-6, atol=1e-8 * np.abs(expected).max())


def test_ltv_designs_reduce_to_frozen_ones_outside_the_maneuver(paper_nominal):
    t = np.array([0.5, 1.5, 6.0, 7.5])
    for poles in POLE_SETS:
        np.testing.assert_allclose(
            StateFeedback(paper_nominal, poles, "ltv").gains(t),
            StateFeedback(paper_nominal, poles, "paper").gains(t),
            rtol=1e-9,
        )
        np.testing.assert_allclose(
            ObserverGains(paper_nominal, poles, "ltv").gains(t),
            ObserverGains(paper_nominal, poles, "paper").gains(t),
            rtol=1e-9,
        )


def test_schedules_reproduce_the_exact_gains(paper_nominal):
    t = np.linspace(0, 8, 2001)
    for gains in (StateFeedback(paper_nominal), ObserverGains(paper_nominal, design="ltv")):
        exact = gains.gains(t)
        table = gains.schedule.values(t)
        np.testing.assert_allclose(table, exact, rtol=0, atol=1e-11 * np.abs(exact).max())
        for ti in (0.3, 2.0, 3.337, 5.5, 7.0):
            np.testing.assert_allclose(gains.schedule(ti), gains.gains(ti), atol=1e-11 * 200)


def test_aggressive_maneuver_is_refused_with_the_time_and_the_quantity():
    nominal = NominalTrajectory(PlantParameters(), Maneuver(t_f=3.2))
    with pytest.raises(
        SingularDesignError, match=r"\(a23\^2 - a21 a24\^2\) b4.*vanishes at t = "
    ) as e:
        StateFeedback(nominal)
    at = float(str(e.value).split("vanishes at t = ")[1].split(" s")[0])
    entries = linearization_entries(nominal, np.array([at - 1e-3, at + 1e-3]))
    assert np.prod(np.sign(state_design_denominator(entries))) < 0  # a genuine zero crossing
    with pytest.raises(SingularDesignError, match=r"a23\^2 \+ a24 \(a23 a44 - a24 a43\)"):
        ObserverGains(nominal)
    entries = linearization_entries(nominal, np.linspace(2, 3.2, 2001))
    assert observer_design_denominator(entries).min() < 0


def test_ltv_design_refuses_a_maneuver_that_loses_sm_controllability():
    nominal = NominalTrajectory(PlantParameters(), Maneuver(t_f=4.0))
    StateFeedback(nominal)  # the frozen pairs are controllable throughout
    with pytest.raises(SingularDesignError, match="Silverman-Meadows controllability"):
        StateFeedback(nominal, design="ltv")


@pytest.mark.parametrize(
    "poles, message",
    [
        ((-2, -2, -2), "exactly 4 poles are needed, got 3"),
        ((-2, -2, -2, 0.0), "pole 0 is not strictly in the left half-plane"),
        ((-2, -2, -2, 1.5), "pole 1.5 is not strictly in the left half-plane"),
        ((-2, -2, -1 + 1j, -3), r"complex pole -1\+1j needs its conjugate -1-1j"),
        ((-2, -2, -2, float("nan")), "not finite"),
    ],
)
def test_invalid_poles_are_refused(paper_nominal, poles, message):
    with pytest.raises(PoleError, match=message):
        StateFeedback(paper_nominal, poles)
    with pytest.raises(PoleError, match=message):
        ObserverGains(paper_nominal, poles)


def test_complex_poles_from_strings():
    np.testing.assert_allclose(
        characteristic_coefficients(["-1+2j", "-1-2j", "-3", "-4"]),
        np.real(np.poly([-1 + 2j, -1 - 2j, -3, -4]))[::-1][:-1],
    )
    with pytest.raises(PoleError, match="cannot read pole 'x'"):
        characteristic_coefficients(["x", "-1", "-2", "-3"])
