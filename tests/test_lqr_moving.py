"""The LQR and Kalman-Bucy designs on references that keep moving (bbtool.design.lqr).

* harmonic (periodic after its blend-in): the LQR's P(t) is the periodic Riccati solution
  after t_f -- periodic, and equal to an independent integration from a far horizon with
  the ARE at rest as the far condition (DOP853 on all 16 entries, the exact A(t), b(t) of
  eq. (8) by Taylor arithmetic); the filter becomes periodic after a transient and equals
  an independent forward integration; both solve their Riccati equations;
* samples that do not rest at their ends: the gains join the stationary designs of the
  linearizations frozen at the ends (control.lqr, control.lqe);
* tracking along the exact nominal (the CLI, the numbers of the exact-tracking guide).
"""

from __future__ import annotations

import json
import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bbtool.base.errors import ParameterError
from bbtool.base.parameters import PlantParameters
from bbtool.cli import main
from bbtool.design.lqr import (
    DEFAULT_KALMAN_V,
    DEFAULT_KALMAN_W,
    DEFAULT_LQR_Q,
    DEFAULT_LQR_R,
    integral_lqr_design,
    kalman_design,
    kalman_residual,
    lqr_design,
    lqr_residual,
)
from bbtool.paper.exact_nominal import exact_nominal
from bbtool.paper.ltv import OUTPUT_ROW, input_vector, state_matrix
from bbtool.paper.planning import NominalTrajectory
from bbtool.paper.references import Harmonic, SampledReference

PLANT = PlantParameters()
Q, R = np.diag(DEFAULT_LQR_Q), DEFAULT_LQR_R
W, V = np.diag(DEFAULT_KALMAN_W), DEFAULT_KALMAN_V


@pytest.fixture(scope="module")
def harmonic():
    return exact_nominal(PLANT, Harmonic())


@pytest.fixture(scope="module")
def lqr(harmonic):
    return lqr_design(harmonic)


@pytest.fixture(scope="module")
def kalman(harmonic):
    return kalman_design(harmonic)


def _full_riccati(nominal, t_from, P_from, times, form):
    """P at ``times`` by DOP853 on the 16 entries of P with the exact A(t), b(t)."""

    def rhs(t, p):
        P, A, b = p.reshape(4, 4), state_matrix(nominal, t), input_vector(nominal, t)
        if form == "lqr":
            Pb = P @ b
            return -(A.T @ P + P @ A - np.outer(Pb, Pb) / R + Q).ravel()
        Pc = P[:, 0]
        return (A @ P + P @ A.T - np.outer(Pc, Pc) / V + W).ravel()

    sol = solve_ivp(rhs, (t_from, times[-1]), np.ravel(P_from), method="DOP853", rtol=1e-11,
                    atol=1e-11, t_eval=times)
    return sol.y.T.reshape(-1, 4, 4)


def test_the_lqr_is_periodic_after_the_blend_in(harmonic, lqr):
    T = harmonic.reference.period
    t = np.linspace(harmonic.reference.t_f, harmonic.reference.t_f + T, 97)
    for shift in (T, 2 * T, 7 * T):
        np.testing.assert_allclose(lqr.gains(t + shift), lqr.gains(t), rtol=0,
                                   atol=2e-9 * np.abs(lqr.gains(t)).max())
    assert lqr.riccati.periodic_gap <= 1e-9
    # ... and not constant: the periodic solution follows the moving linearization
    assert np.ptp(lqr.gains(t), axis=0).max() > 0.1


# the independent integrations run along the approximate nominal: its A(t), b(t) by
# Taylor arithmetic cost far less than the exact one's, and the terminal conditions are
# the same
@pytest.fixture(scope="module")
def approximate():
    return NominalTrajectory(PLANT, Harmonic())


def test_the_periodic_lqr_is_the_limit_of_a_long_horizon(approximate):
    """From the ARE at rest of r_init as the far condition 5 periods after t_f, backward:
    the gains on [0, t_f + T] agree with the periodic terminal condition's to 1e-7."""
    lqr = lqr_design(approximate)
    T = approximate.reference.period
    far = approximate.reference.t_f + 5 * T
    A, b = state_matrix(approximate, 0.0), input_vector(approximate, 0.0)
    _, P_far, _ = ct.lqr(A, b.reshape(4, 1), Q, R)
    times = np.linspace(approximate.reference.t_f + T, 0.0, 23)
    P = _full_riccati(approximate, far, P_far, times, "lqr")
    k = np.einsum("nij,nj->ni", P, input_vector(approximate, times)) / R
    np.testing.assert_allclose(lqr.gains(times), k, rtol=0, atol=1e-7 * np.abs(k).max())


def test_the_filter_becomes_periodic_and_is_the_forward_integration(approximate):
    kalman = kalman_design(approximate)
    A = state_matrix(approximate, 0.0)
    _, P0, _ = ct.lqe(A, np.eye(4), OUTPUT_ROW.reshape(1, 4), W, V)
    times = np.linspace(approximate.reference.t_i, 16.0, 31)
    P = _full_riccati(approximate, approximate.reference.t_i, P0, times, "filter")
    h = P[:, :, 0] / V
    np.testing.assert_allclose(kalman.gains(times), h, rtol=0, atol=1e-7 * np.abs(h).max())
    assert kalman.riccati.period == pytest.approx(math.pi)
    assert kalman.riccati.periodic_gap <= 1e-9


def test_the_filter_along_the_exact_nominal_is_periodic_after_a_transient(harmonic, kalman):
    T = harmonic.reference.period
    t = np.linspace(kalman.riccati.t_settled - T, kalman.riccati.t_settled, 61)
    np.testing.assert_allclose(kalman.gains(t + 4 * T), kalman.gains(t), rtol=0,
                               atol=2e-9 * np.abs(kalman.gains(t)).max())
    assert kalman.riccati.periodic_gap <= 1e-9


@pytest.mark.parametrize("which, residual", [("lqr", lqr_residual), ("kalman", kalman_residual)])
def test_the_tables_solve_their_riccati_equations_over_a_long_horizon(which, residual, request):
    design = request.getfixturevalue(which)
    t = np.linspace(-2.0, 30.0, 1601)
    assert residual(design, t).max() < 1e-6


def _samples_not_at_rest():
    t = np.linspace(0.0, 8.0, 801)
    noise = 1e-6 * np.random.default_rng(3).standard_normal(t.size)
    return SampledReference(t, 0.5 + 0.1 * np.sin(0.8 * t) + noise)


def test_samples_that_keep_moving_join_the_frozen_designs_at_their_ends():
    reference = _samples_not_at_rest()
    nominal = NominalTrajectory(PLANT, reference)
    lqr, kalman = lqr_design(nominal), kalman_design(nominal)
    A, b = state_matrix(nominal, 8.0), input_vector(nominal, 8.0)
    K, _, _ = ct.lqr(A, b.reshape(4, 1), Q, R)
    np.testing.assert_allclose(lqr.gains(8.0), K.ravel(), rtol=1e-8)
    A = state_matrix(nominal, 0.0)
    L, _, _ = ct.lqe(A, np.eye(4), OUTPUT_ROW.reshape(1, 4), W, V)
    np.testing.assert_allclose(kalman.gains(0.0), L.ravel(), rtol=1e-8)
    t = np.linspace(0.0, 8.0, 401)
    assert lqr_residual(lqr, t).max() < 1e-6 and kalman_residual(kalman, t).max() < 1e-6


def _simulate(capsys, *argv):
    code = main(["simulate", "--design", "lqr", "--json", "--samples", "401", *argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)["convergence"]


@pytest.mark.parametrize("controller", ["state", "output"])
def test_the_harmonic_reference_tracked_with_the_lqr_along_the_exact_nominal(capsys,
                                                                           controller):
    """Issue's numbers: from the nominal start max |r - r*| over the settling window
    <= 0.1 mm (the approximate nominal leaves mm), and from the default deviation the
    run converges by bbtool's criterion at t_end 8 s."""
    common = ("--reference", "harmonic", "--controller", controller)
    start = _simulate(capsys, *common, "--exact", "--dx0", "0", "0", "0", "0")
    assert start["converged"] and start["window"] == [7.0, 8.0]
    assert start["max_abs_error"]["r"] <= 1e-4
    approximate = _simulate(capsys, *common, "--dx0", "0", "0", "0", "0")
    assert approximate["max_abs_error"]["r"] > 1e-3
    assert _simulate(capsys, *common, "--exact")["converged"]


def test_integral_action_on_the_harmonic_reference_is_periodic_too(harmonic):
    design = integral_lqr_design(harmonic)
    T = harmonic.reference.period
    t = np.linspace(harmonic.reference.t_f, harmonic.reference.t_f + T, 41)
    np.testing.assert_allclose(design.gains(t + 2 * T), design.gains(t), rtol=0,
                               atol=2e-9 * np.abs(design.gains(t)).max())
    assert lqr_residual(design, np.linspace(-1.0, 20.0, 401)).max() < 1e-6


class _MovingSinceEver(Harmonic):
    rest_before = False  # and defined on the whole time axis: no end to start from


def test_a_reference_without_an_end_to_start_from_is_refused():
    nominal = NominalTrajectory(PLANT, _MovingSinceEver())
    with pytest.raises(ParameterError, match="at rest or ending before t_i"):
        lqr_design(nominal)
