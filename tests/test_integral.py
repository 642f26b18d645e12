"""Integral action (bbtool.design.integral): the augmented design and the mismatch it removes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import sympy as sp

import bbtool as bb
from bbtool.base.errors import ParameterError
from bbtool.design.integral import IntegralFeedback, augmented_pair
from bbtool.loops.rig import Rig
from bbtool.paper.ltv import input_vector, state_matrix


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


def _cli(argv):
    """(exit code, stdout, stderr) of ``bbtool ARGV`` in this process."""
    import contextlib
    import io

    from bbtool.cli import main

    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize(
    "argv, words",
    [
        (["simulate", "--controller", "state", "--design", "lqr", "--integral", "-2"],
         "--integral places a fifth pole, but the lqr design places no poles: for integral "
         "action with design 'lqr' give the weight of the integral state instead, --lqr-qi"),
        (["simulate", "--controller", "state", "--design", "paper", "--lqr-qi", "100"],
         "--lqr-qi weights the integral state of --design lqr; with --design paper"),
        (["simulate", "--controller", "state", "--design", "lqr", "--lqr-qi", "0"],
         r"--lqr-qi \(LQR weight Q_I of the integral of r - r\*\) must be a positive finite"),
        (["simulate", "--controller", "state", "--design", "ltv", "--integral", "-2"],
         "k_I reaches"),  # the paper's maneuver: the LTV gains jump at t_i (gain bound)
        (["montecarlo", "--runs", "2", "--design", "ltv", "--integral", "-2"],
         "k_I reaches"),  # the same gain bound as simulate's
        (["montecarlo", "--runs", "2", "--design", "lqr", "--integral", "-2"],
         "the lqr design places no poles"),
    ],
)
def test_misused_integral_options_say_what_is_valid(argv, words):
    """Exit 2, one line on stderr, nothing on stdout; the same from the API."""
    import re

    code, out, err = _cli([*argv, "--json"])
    assert code == 2 and out == ""
    assert err.startswith("bbtool: error: ") and err.count("\n") == 1
    assert re.search(words, err), err


def test_the_api_refuses_a_pole_for_the_lqr_design_and_a_weight_for_the_others():
    from bbtool.design.lqr import LQRWeights

    with pytest.raises(ParameterError, match="the lqr design places no poles"):
        bb.Scenario(design="lqr", integral_pole=-2.0)
    with pytest.raises(ParameterError, match="LQR and Kalman weights need design 'lqr'"):
        bb.Scenario(design="ltv", lqr_weights=LQRWeights(qi=10.0))
    assert bb.Scenario(design="lqr", lqr_weights=LQRWeights(qi=10.0)).integral_action
    assert not bb.Scenario(design="lqr").integral_action


def _final_error(argv):
    """(exit code, |r(t_end) - 0.3|, converged) of a simulate run on the CLI."""
    import json

    code, out, _ = _cli(["simulate", "--controller", "state", *argv, "--json"])
    summary = json.loads(out)
    return code, abs(summary["x_final"][0] - 0.3), summary["converged"]


@pytest.mark.parametrize(
    "design_options, integral_options",
    [
        (["--design", "lqr", "--t-end", "15"], ["--lqr-qi", "1000"]),
        (["--design", "ltv", "--t-f", "7.5", "--t-end", "20"], ["--integral", "-3"]),
    ],
)
def test_the_ltv_and_lqr_designs_with_integral_action_remove_the_mismatch(
    design_options, integral_options
):
    """m = 0.12 kg on the rig (+9 %): without integral action the design does not converge
    (the ltv design loses the ball, the lqr one settles 9 mm off); with it, the run
    converges by the settling-window criterion (exit 0)."""
    argv = [*design_options, "--actual-m", "0.12", "--samples", "201"]
    code, error, converged = _final_error(argv)
    assert code != 0 and not converged and error > 5e-3
    code, error, converged = _final_error([*argv, *integral_options])
    assert code == 0 and converged and error < 5e-3


@pytest.mark.parametrize("design", ["ltv", "lqr"])
def test_the_five_gain_schedules_plug_into_the_rig_right_hand_side(design):
    """The batch's in-place right-hand side reads the schedule of any design with integral
    action like that of the paper's: it equals the loop's own blocks."""
    from bbtool.design.lqr import LQRWeights
    from bbtool.loops.rig import rig_loop
    from bbtool.sim.fused import fused
    from bbtool.sim.inplace import in_place_rhs

    nominal = bb.NominalTrajectory(bb.PlantParameters(), bb.Maneuver(t_f=7.5))
    scenario = bb.Scenario(
        maneuver=nominal.maneuver, design=design, t_end=12.0,
        integral_pole=-3.0 if design == "ltv" else None,
        lqr_weights=LQRWeights(qi=1000.0) if design == "lqr" else None,
    )
    feedback, _ = scenario.gain_schedules(nominal)
    integral = scenario.integral_feedback(nominal)
    assert integral.design == design
    for t in (0.5, 3.1, 6.0):  # the table the blocks read: (k1..k4, k_I) at a time
        np.testing.assert_allclose(integral.schedule(t), integral.gains(t), rtol=1e-8,
                                   atol=1e-9 * np.abs(integral.gains(t)).max())
    loop = rig_loop(nominal, Rig(actual=bb.PlantParameters(m=0.12)), "state", feedback, None,
                    integral)
    plan = fused(loop).plan
    rng = np.random.default_rng(8)
    nb = 5
    params = {**loop.params, "m": rng.uniform(0.1, 0.12, nb)}
    Y = rng.normal(0.0, 0.05, (plan.nstates, nb))
    Y[0] += 0.6
    kernel = in_place_rhs(plan, params, nb)
    for t in (0.5, 3.1, 4.9, 7.0, 9.0):
        u = rng.normal(0.0, 0.01, (2, nb))
        np.testing.assert_allclose(kernel(t, Y, u, np.empty_like(Y)), plan.rhs(t, Y, u, params),
                                   rtol=1e-13, atol=1e-13)


def test_the_ltv_schedule_with_integral_action_plugs_into_the_sampled_controller(monkeypatch):
    """bbtool.loops.sampled reads (k1..k4, k_I) from the schedule it is given: with the ltv
    design's schedule (handed in where it builds its IntegralFeedback today) a 2 ms
    sampled controller follows the continuous loop of the same design."""
    import bbtool.design.integral
    from bbtool.loops.sampled import simulate_sampled

    scenario = bb.Scenario(
        maneuver=bb.Maneuver(t_f=7.5), t_end=12.0, samples=121, design="ltv",
        integral_pole=-3.0, rig=Rig(actual=bb.PlantParameters(m=0.105)),
    )
    built = scenario.integral_feedback()
    assert built.design == "ltv"
    continuous = bb.run_scenario(scenario)
    paper = bb.run_scenario(dataclasses.replace(scenario, design="paper"))
    monkeypatch.setattr(bbtool.design.integral, "IntegralFeedback", lambda *a, **k: built)
    sampled = simulate_sampled(scenario, 2e-3)
    assert not sampled.diverged
    np.testing.assert_allclose(sampled.outputs["r"], continuous.outputs["r"], atol=2e-3)
    # ... and not the frozen-time design's response, which differs by more
    assert np.abs(paper.outputs["r"] - continuous.outputs["r"]).max() > 1e-2
