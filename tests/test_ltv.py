"""Linearization along the nominal, eq. (8), and the Silverman-Meadows ranks of the paper."""

import control as ct
import numpy as np
import pytest

from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.paper.ltv import BallBeamLTV, input_vector, linearization_entries, state_matrix
from bbtool.paper.model import plant_system, state_derivative
from bbtool.paper.planning import NominalTrajectory
from bbtool.paper.silverman import (
    controllability_matrix,
    controllability_report,
    frozen_kalman_matrix,
    observability_matrix,
    observability_report,
)

from .conftest import reference_linearization

PLANT, MANEUVER = PlantParameters(), Maneuver()
TIMES = [0.5, 2.0, 2.4, 3.1, 3.75, 4.6, 5.5, 7.0]


def central_jacobian(x, tau, h=1e-6):
    A = np.zeros((4, 4))
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = h
        A[:, j] = (
            np.array(state_derivative(tuple(x + dx), tau, PLANT))
            - np.array(state_derivative(tuple(x - dx), tau, PLANT))
        ) / (2 * h)
    b = (
        np.array(state_derivative(tuple(x), tau + h, PLANT))
        - np.array(state_derivative(tuple(x), tau - h, PLANT))
    ) / (2 * h)
    return A, b


@pytest.mark.parametrize("t", TIMES)
def test_jacobians_match_numerical_linearization(paper_nominal, t):
    x, tau = paper_nominal.state(t), paper_nominal.torque(t)
    A, b = state_matrix(paper_nominal, t), input_vector(paper_nominal, t)
    A_fd, b_fd = central_jacobian(x, tau)
    np.testing.assert_allclose(A, A_fd, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(b, b_fd, rtol=1e-7, atol=1e-9)
    # python-control's own (one-sided) numerical linearization of the plant IO system
    lin = ct.linearize(plant_system(PLANT), x, [tau])
    np.testing.assert_allclose(A, lin.A, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(b, lin.B[:, 0], rtol=1e-6)


def test_structure_of_eq_8(paper_nominal):
    A = state_matrix(paper_nominal, np.linspace(0, 8, 50))
    np.testing.assert_array_equal(A[:, 0], [[0, 1, 0, 0]] * 50)
    np.testing.assert_array_equal(A[:, 2], [[0, 0, 0, 1]] * 50)
    np.testing.assert_array_equal(A[:, 1, 1], 0.0)
    b = input_vector(paper_nominal, np.linspace(0, 8, 50))
    np.testing.assert_array_equal(b[:, :3], 0.0)


@pytest.mark.parametrize("t", [2.3, 3.4, 4.9])
def test_derivatives_of_A_and_b_are_exact(t):
    """A(t), b(t) and three derivatives against sympy's chain rule on eq. (2), (5)-(7)."""
    A_ref, b_ref = reference_linearization(PLANT, MANEUVER, t, 3)
    A_d, b_d = BallBeamLTV(NominalTrajectory(PLANT, MANEUVER)).derivatives(t, 3)
    for k in range(4):
        scale = np.abs(A_ref[k]).max()
        np.testing.assert_allclose(A_d[k], A_ref[k], rtol=1e-8, atol=1e-10 * scale)
        b_scale = np.abs(b_ref[k]).max()
        np.testing.assert_allclose(b_d[k], b_ref[k], rtol=1e-9, atol=1e-10 * b_scale)


def test_outside_the_maneuver_the_linearization_is_the_equilibrium_one(paper_nominal):
    p = PLANT
    M, D2 = p.translational_inertia, p.m * 0.8**2 + p.J + p.J_B
    e = linearization_entries(paper_nominal, np.array([0.0, 1.5]))
    np.testing.assert_allclose(e["a23"], -p.m * p.g / M)
    np.testing.assert_allclose(e["a41"], -p.m * p.g / D2)
    np.testing.assert_allclose(e["b4"], 1 / D2)
    for name in ("a21", "a24", "a42", "a43", "a44"):
        np.testing.assert_array_equal(e[name], 0.0)


def test_paper_maneuver_is_uniformly_controllable_and_observable(paper_nominal):
    model = BallBeamLTV(paper_nominal)
    t = np.linspace(0, 8, 801)
    ctrb = controllability_report(model, t).report
    obsv = observability_report(model, t).report
    assert ctrb.min_rank == 4 and obsv.min_rank == 4
    assert ctrb.max_cond < 1e3 and obsv.max_cond < 1e3
    assert np.all(ctrb.det < 0) or np.all(ctrb.det > 0)  # never crosses zero
    assert np.all(obsv.det > 0)


def test_outside_the_maneuver_sm_matrices_are_the_frozen_kalman_matrices(paper_nominal):
    """For constant A, b: (A - d/dt)^k b = A^k b and the two tests coincide."""
    model = BallBeamLTV(paper_nominal)
    t = np.array([0.0, 1.0, 1.9, 6.0, 8.0])
    A_d, b_d = model.derivatives(t, 3)
    C = controllability_matrix(A_d, b_d)
    np.testing.assert_allclose(C, ct_ctrb_stack(A_d[0], b_d[0]), rtol=1e-12, atol=1e-15)
    O = observability_matrix(A_d, model.c_derivatives(t, 3))
    np.testing.assert_allclose(O, [ct.obsv(A, [[1, 0, 0, 0]]) for A in A_d[0]], rtol=1e-12)


def ct_ctrb_stack(A, b):
    return np.array([ct.ctrb(Ai, bi[:, None]) for Ai, bi in zip(A, b, strict=True)])


def test_a_faster_maneuver_loses_silverman_meadows_controllability():
    """With t_f - t_i = 2 s the frozen pairs stay controllable but det C(t) changes sign."""
    model = BallBeamLTV(NominalTrajectory(PLANT, MANEUVER.replace(t_f=4.0)))
    t = np.linspace(2.0, 4.0, 2001)
    A_d, b_d = model.derivatives(t, 3)
    det_sm = np.linalg.det(controllability_matrix(A_d, b_d))
    det_frozen = np.linalg.det(frozen_kalman_matrix(A_d[0], b_d[0]))
    assert np.all(np.sign(det_frozen) == np.sign(det_frozen[0]))
    assert np.any(np.sign(det_sm) != np.sign(det_sm[0]))
