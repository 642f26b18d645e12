"""Integral action (bbtool.integral): the augmented design and the mismatch it removes."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import bbtool as bb
from bbtool.errors import ParameterError
from bbtool.integral import IntegralFeedback, augmented_pair
from bbtool.ltv import input_vector, state_matrix
from bbtool.rig import Rig


@pytest.fixture(scope="module")
def design():
    nominal = bb.NominalTrajectory()
    return nominal, IntegralFeedback(nominal, poles=(-2, -2, -2, -2), integral_pole=-1.5)


def test_characteristic_polynomial_is_the_desired_one(design):
    """det(lambda I - A_a + b_a k_a^T) = (lambda + 2)^4 (lambda + 1.5), symbolically."""
    nominal, feedback = design
    lam = sp.symbols("lambda")
    expected = sp.Poly(sp.expand((lam + 2) ** 4 * (lam + sp.Rational(3, 2))), lam).all_coeffs()
    for t in (0.0, 2.5, 3.75, 5.0, 7.0):
        A = np.zeros((5, 5))
        A[:4, :4] = state_matrix(nominal, t)  # eq. (8), built independently of augmented_pair
        A[4, 0] = 1.0
        b = np.zeros(5)
        b[:4] = input_vector(nominal, t)
        k = feedback.gains(t)
        closed = sp.Matrix(A - np.outer(b, k)).applyfunc(sp.Rational)  # exact arithmetic
        coeffs = closed.charpoly(lam).all_coeffs()
        np.testing.assert_allclose(
            [float(c) for c in coeffs], [float(c) for c in expected], rtol=1e-8, atol=1e-8
        )
        A_a, b_a = augmented_pair(feedback.model, t)
        np.testing.assert_array_equal(A_a, A)
        np.testing.assert_array_equal(b_a, b)
    # the table the block reads agrees with the formulas
    t = np.linspace(0, 8, 57)
    np.testing.assert_allclose(feedback.schedule.values(t), feedback.gains(t), rtol=1e-9,
                               atol=1e-9 * np.abs(feedback.gains(t)).max())


@pytest.mark.parametrize("m", [0.105, 0.12])
def test_integral_action_removes_the_mismatch_error(m):
    """The issue's cases: without integral action the ball ends far from 0.3 m; with it,
    within the convergence tolerance."""
    rig = Rig(actual=bb.PlantParameters(m=m))
    without = bb.run_scenario(bb.Scenario(rig=rig, t_end=15.0))
    with_integral = bb.run_scenario(bb.Scenario(rig=rig, t_end=15.0, integral_pole=-3.0))
    assert abs(without.outputs["r"][-1] - 0.3) > 0.1
    assert not with_integral.diverged
    assert abs(with_integral.outputs["r"][-1] - 0.3) < 5e-3
    assert bb.run_summary(with_integral)["converged"]


def test_no_mismatch_means_no_integral_effect_at_the_end():
    """On the design plant the integrator settles: r -> r*, theta -> theta*."""
    resp = bb.run_scenario(bb.Scenario(t_end=15.0, integral_pole=-3.0))
    assert bb.run_summary(resp)["converged"]


@pytest.mark.parametrize("pole", [0.0, 1.0, float("nan"), "x"])
def test_bad_integral_pole(pole):
    with pytest.raises(ParameterError, match="integral pole"):
        IntegralFeedback(bb.NominalTrajectory(), integral_pole=pole)


@pytest.mark.parametrize("design, words", [("lqr", "no weight for the integral state"),
                                           ("ltv", "no LTV placement of the 5-state system")])
def test_integral_action_needs_the_paper_design(design, words):
    """--design lqr/ltv with --integral is refused, not silently answered with frozen-time
    gains: exit 2 and one line (simulate and montecarlo), ParameterError from the API."""
    from bbtool.cli import main

    with pytest.raises(ParameterError, match=words):
        bb.Scenario(design=design, integral_pole=-2.0)
    for command in (["simulate", "--controller", "state"], ["montecarlo", "--runs", "2"]):
        import contextlib
        import io

        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()) as out:
            code = main([*command, "--design", design, "--integral", "-2", "--json"])
        assert code == 2 and out.getvalue() == ""
        line = err.getvalue()
        assert line.startswith("bbtool: error: ") and line.count("\n") == 1 and words in line
