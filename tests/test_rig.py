"""The rig: actual plant, saturation, measurement noise and torque disturbance (bbtool.loops.rig).

The reference is a hand-written closed loop (plant equations typed out here, gains
from the exact formulas of StateFeedback.gains, noise interpolated with numpy.interp)
integrated by solve_ivp at tight tolerances.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import bbtool as bb
from bbtool.base.errors import ParameterError
from bbtool.design.feedback import StateFeedback
from bbtool.loops.rig import (
    EXOGENOUS_INPUTS,
    Rig,
    exogenous_inputs,
    input_grid,
    noise_samples,
    rig_loop,
    saturated_fraction,
)
from bbtool.sim.fixed_step import simulate_on_grid

T = np.linspace(0.0, 6.0, 301)
X0 = np.array([0.9, 0.0, 0.1, 0.0])


@pytest.fixture(scope="module")
def design():
    nominal = bb.NominalTrajectory()
    return nominal, StateFeedback(nominal)


def reference_run(nominal, feedback, actual, rig, input_times, U, samples):
    """tau = clip(tau* - k(t) (x_meas - x*), tau_max) + d on the actual plant, by hand,
    sampled at the times ``samples`` [s]."""
    m, R, J, JB, g = actual.m, actual.R, actual.J, actual.J_B, actual.g
    limit = math.inf if rig.tau_max is None else rig.tau_max

    def rhs(t, x):
        r, rd, th, thd = x
        noise = np.interp(t, input_times, U[0])
        dist = np.interp(t, input_times, U[1])
        r_ref, rd_ref, th_ref, thd_ref, tau_ref = nominal.outputs(t)
        k1, k2, k3, k4 = feedback.schedule(t).tolist()  # k(t), verified in test_gains
        feedback_torque = (
            k1 * (r + noise - r_ref) + k2 * (rd - rd_ref) + k3 * (th - th_ref)
            + k4 * (thd - thd_ref)
        )
        tau = min(max(tau_ref - feedback_torque, -limit), limit) + dist
        r_dd = (m * r * thd**2 - m * g * math.sin(th)) / (m + JB / R**2)
        th_dd = (tau - 2 * m * r * rd * thd - m * g * r * math.cos(th)) / (m * r**2 + J + JB)
        return [rd, r_dd, thd, th_dd]

    sol = solve_ivp(
        rhs, (0.0, samples[-1]), X0, t_eval=samples, rtol=1e-10, atol=1e-12, max_step=rig.noise_dt
    )
    return sol.y


# Every 5 ms knot of the interpolated noise is a kink that the adaptive integrators (the
# reference's and bb.simulate's) cross in rejected steps, so a noisy run costs far more per
# second than a smooth one.  Its comparison runs over the first 3 s: the saturation acts
# before 1 s and the largest deviation from the reference is reached before 2.5 s, so the
# maxima checked below are those of the full 6 s run.
HORIZONS = {"noise+mismatch+saturation": 3.0}

RIGS = {
    "mismatch+saturation+disturbance": Rig(
        actual=bb.PlantParameters(m=0.105, J=1.1e-2),
        tau_max=0.88,
        tau_dist=0.02,
        tau_dist_time=3.0,
        noise_dt=0.005,
    ),
    "noise+mismatch+saturation": Rig(
        actual=bb.PlantParameters(m=0.108),
        tau_max=0.9,
        noise_std=2e-3,
        noise_dt=0.005,
        seed=7,
    ),
}


@pytest.mark.parametrize("name", list(RIGS))
def test_rig_loop_matches_a_hand_written_loop(design, name):
    nominal, feedback = design
    rig = RIGS[name]
    samples = T[T <= HORIZONS.get(name, T[-1])]
    loop = rig_loop(nominal, rig, "state", feedback)
    assert list(loop.input_labels) == list(EXOGENOUS_INPUTS)
    times, U = exogenous_inputs(rig, samples[-1])
    expected = reference_run(nominal, feedback, rig.actual, rig, times, U, samples)
    resp = bb.simulate(loop, samples, X0, inputs=U, input_times=times)
    assert not resp.diverged
    assert np.max(np.abs(expected[0])) < 2.0  # bounded: a meaningful comparison
    assert np.max(np.abs(resp.states[:4] - expected)) < 1e-5
    grid = simulate_on_grid(loop, samples, X0[None], times, U.T, output_names=("r", "theta"))
    # RK4 with 5 ms steps: a saturation kink inside a step costs it some accuracy
    assert np.max(np.abs(grid.outputs[0, 0] - expected[0])) < 3e-5
    assert np.max(np.abs(grid.outputs[0, 1] - expected[2])) < 3e-5
    # the saturation really acted in these cases: the command exceeded the limit
    assert saturated_fraction(resp.outputs["tau"], rig.tau_max) > 0
    assert np.max(np.abs(resp.outputs["tau_applied"] - U[1].max())) <= rig.tau_max + 1e-12


def test_rig_without_mismatch_noise_or_disturbance_is_the_ideal_loop(design):
    nominal, feedback = design
    ideal = bb.simulate(bb.state_feedback_loop(nominal, feedback=feedback), T, X0)
    rig = Rig(tau_max=1e6)  # a limit that never acts: the rig loop, with zero inputs
    times, U = exogenous_inputs(rig, T[-1])
    assert not U.any()
    resp = bb.simulate(rig_loop(nominal, rig, "state", feedback), T, X0, inputs=U,
                       input_times=times)
    np.testing.assert_array_equal(resp.states, ideal.states)
    np.testing.assert_array_equal(resp.outputs["tau_applied"], ideal.outputs["tau"])


def test_mismatch_of_the_issue_leaves_a_steady_error(design):
    """m = 0.105 kg instead of 0.11: tau* is wrong and the ball settles far from 0.3 m."""
    rig = Rig(actual=bb.PlantParameters(m=0.105))
    resp = bb.run_scenario(bb.Scenario(rig=rig))
    assert not resp.diverged
    assert abs(resp.outputs["r"][-1] - 0.3) > 0.1
    assert not bb.run_summary(resp)["converged"]


def test_noise_depends_on_seed_and_run_index_only():
    a = noise_samples(3, 5, 100, 1e-3)
    np.testing.assert_array_equal(a, noise_samples(3, 5, 100, 1e-3))
    assert not np.array_equal(a, noise_samples(4, 5, 100, 1e-3))
    assert not np.array_equal(a, noise_samples(3, 6, 100, 1e-3))
    # a longer draw starts with the same samples: the grid length does not reseed
    np.testing.assert_array_equal(noise_samples(3, 5, 200, 1e-3)[:100], a)
    assert abs(np.std(noise_samples(1, 0, 100_000, 2e-3)) - 2e-3) < 5e-5


def test_numpy_numbers_are_rig_values():
    rig = Rig(noise_std=np.float32(1e-3), tau_max=np.int64(2), noise_dt=np.float64(2e-3))
    assert (rig.noise_std, rig.tau_max, rig.noise_dt) == (float(np.float32(1e-3)), 2.0, 2e-3)
    assert all(type(v) is float for v in (rig.noise_std, rig.tau_max, rig.noise_dt))


def test_a_grid_too_fine_is_refused_as_the_integration_step():
    with pytest.raises(ParameterError, match=r"noise_dt = 1e-12 s, the integration step") as e:
        input_grid(8.0, 1e-12)
    assert e.value.parameter == "noise_dt"
    assert input_grid(8.0, 1e-5).size == 800_001


def test_input_grid_spans_the_horizon():
    grid = input_grid(8.0, 3e-3)
    assert grid[0] == 0.0 and grid[-1] >= 8.0 and grid[-2] < 8.0
    np.testing.assert_allclose(np.diff(grid), 3e-3)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"noise_std": -1e-3}, "noise_std"),
        ({"noise_std": math.nan}, "noise_std"),
        ({"noise_dt": 0.0}, "noise_dt"),
        ({"tau_max": 0.0}, "tau_max"),
        ({"tau_max": -1.0}, "tau_max"),
        ({"seed": -1}, "seed"),
        ({"tau_dist": math.inf}, "tau_dist"),
        ({"tau_dist_time": -1.0}, "tau_dist_time"),
        # one rule for numbers (bbtool.base.validate.real_number): no strings, no booleans
        ({"noise_std": "1e-3"}, "noise_std .* got '1e-3'"),
        ({"noise_std": True}, "noise_std .* got True"),
        ({"tau_max": True}, "tau_max .* got True"),
        ({"noise_dt": np.bool_(True)}, "noise_dt"),
        ({"tau_dist": "1"}, "tau_dist"),
        ({"angle_noise_std": 1j}, "angle_noise_std"),
    ],
)
def test_bad_rig_values_are_refused(kwargs, words):
    with pytest.raises(ParameterError, match=words):
        Rig(**kwargs)


def test_simulate_refuses_inputs_of_the_wrong_shape(design):
    nominal, feedback = design
    loop = rig_loop(nominal, Rig(tau_max=1.0), "state", feedback)
    with pytest.raises(ParameterError, match="shape"):
        bb.simulate(loop, T, X0, inputs=np.zeros((3, T.size)))
    with pytest.raises(ParameterError, match="span"):
        bb.simulate(loop, T, X0, inputs=np.zeros((2, 2)), input_times=[0.0, 1.0])


def test_divergence_is_detected_with_inputs(design):
    """A huge disturbance tips the beam: both paths stop at the same time."""
    nominal, feedback = design
    rig = Rig(tau_dist=-20.0, tau_dist_time=1.0, noise_dt=0.01)
    loop = rig_loop(nominal, rig, "state", feedback)
    times, U = exogenous_inputs(rig, T[-1])
    resp = bb.simulate(loop, T, X0, inputs=U, input_times=times)
    grid = simulate_on_grid(loop, T, X0[None], times, U.T)
    assert resp.diverged and grid.diverged[0]
    assert resp.diverged_at == pytest.approx(grid.diverged_at[0], abs=1e-4)
    assert 1.0 < resp.diverged_at < 3.0


@pytest.mark.parametrize("controller", ["state", "output"])
@pytest.mark.parametrize("integral_pole", [None, -2.0])
@pytest.mark.parametrize("tau_max", [None, 0.9])
def test_in_place_right_hand_side_is_the_blocks(design, controller, integral_pole, tau_max):
    """The in-place right-hand side (the fast path of the batch) against the loop's own
    blocks evaluated by numpy, per-member plants."""
    from bbtool.design.integral import IntegralFeedback
    from bbtool.sim.fixed_step import _KernelRHS, _right_hand_side
    from bbtool.sim.fused import fused
    from bbtool.sim.inplace import in_place_rhs

    nominal, feedback = design
    observer = bb.ObserverGains(nominal) if controller == "output" else None
    integral = None if integral_pole is None else IntegralFeedback(nominal, integral_pole=-2.0)
    loop = rig_loop(nominal, Rig(tau_max=tau_max), controller, feedback, observer, integral)
    plan = fused(loop).plan
    rng = np.random.default_rng(3)
    nb = 7
    params = {**loop.params, "m": rng.uniform(0.1, 0.12, nb), "R": rng.uniform(0.014, 0.016, nb)}
    Y = rng.normal(0.0, 0.05, (plan.nstates, nb))
    Y[0] += 0.6
    kernel = in_place_rhs(plan, params, nb)
    for t in (0.5, 3.1, 4.9, 7.0):
        u = rng.normal(0.0, 0.01, (2, nb))
        expected = plan.rhs(t, Y, u, params)
        got = kernel(t, Y, u, np.empty_like(Y))
        np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-13)
    assert isinstance(_right_hand_side(plan, loop, params, 0.0, Y), _KernelRHS)


def test_streamed_inputs_are_the_array_inputs(design):
    """Inputs given block by block (NoiseStream) give the same bits as the whole array."""
    from bbtool.loops.rig import NoiseStream

    nominal, feedback = design
    rig = Rig(actual=bb.PlantParameters(m=0.108), noise_std=2e-3, noise_dt=0.005, seed=4)
    loop = rig_loop(nominal, rig, "state", feedback)
    times = input_grid(T[-1], rig.noise_dt)
    indices = np.array([3, 0, 11])
    U = np.zeros((times.size, 2, 3))
    for b, index in enumerate(indices):
        U[:, 0, b] = noise_samples(rig.seed, index, times.size, rig.noise_std)
    stream = NoiseStream(rig.seed, indices, rig.noise_std)

    def rows(k0, k1):
        block = np.zeros((k1 - k0, 2, 3))
        block[:, 0, :] = stream.rows(k0, k1)
        return block

    X0s = np.repeat(X0[None], 3, axis=0)
    whole = simulate_on_grid(loop, T, X0s, times, U)
    streamed = simulate_on_grid(loop, T, X0s, times, rows)
    np.testing.assert_array_equal(streamed.outputs, whole.outputs)
    np.testing.assert_array_equal(streamed.final_outputs, whole.final_outputs)
    with pytest.raises(ParameterError, match="in order"):
        stream.rows(0, 5)


def test_streamed_inputs_are_asked_for_in_small_consecutive_blocks(design):
    """The batch never asks for (and so never holds) more than one block of input rows."""
    nominal, feedback = design
    rig = Rig(noise_std=1e-3, noise_dt=0.002)
    loop = rig_loop(nominal, rig, "state", feedback)
    times = input_grid(T[-1], rig.noise_dt)
    asked = []

    def rows(k0, k1):
        asked.append((k0, k1))
        return np.zeros((k1 - k0, 2, 2))

    simulate_on_grid(loop, T, np.repeat(X0[None], 2, axis=0), times, rows)
    starts, stops = np.array(asked).T
    assert starts[0] == 0 and stops[-1] == times.size
    np.testing.assert_array_equal(starts[1:], stops[:-1])  # consecutive, each row once
    assert np.max(stops - starts) <= 256 < times.size


def test_the_cheap_divergence_test_never_misses_a_column():
    """bbtool.sim.stepper.StepBound flags every column outside the criterion: on the
    limits exactly, just beyond, with a non-finite state; and none well inside."""
    from bbtool.sim.divergence import DivergenceCriterion
    from bbtool.sim.stepper import StepBound

    criterion = DivergenceCriterion(beam_length=0.7, theta_limit=1.2)
    Y = np.zeros((5, 8))
    Y[0] = [0.1, 0.7, -0.7, np.nextafter(0.7, 1), 0.1, 0.1, 0.1, 0.1]
    Y[2] = [0.1, 0.0, 0.0, 0.0, 1.2, -np.nextafter(1.2, 2), 0.1, 0.1]
    Y[4, 6], Y[3, 7] = np.nan, np.inf
    start = np.zeros((5, 8))
    with np.errstate(invalid="ignore"):  # as inside run_fixed_steps
        flagged = StepBound(criterion, start).suspects(Y, 1e-3, np.ones(8, dtype=bool), True)
    exact = np.flatnonzero(~criterion.inside(Y))
    np.testing.assert_array_equal(exact, [1, 2, 3, 4, 5, 6, 7])
    assert set(exact) <= set(flagged.tolist()) and 0 not in flagged
    dead = np.ones(8, dtype=bool)
    dead[1] = False  # a column that left the batch is never a suspect
    with np.errstate(invalid="ignore"):
        assert 1 not in StepBound(criterion, start).suspects(Y, 1e-3, dead, False)


def test_the_cheap_test_flags_a_step_whose_interpolant_may_leave():
    """Both ends inside, but the cubic Hermite interpolant of a fast step can reach the
    beam end: the bound max(|y0|, |y1|) + (8/27) h max|v| must flag it, and the exact
    interpolant (sampled densely here) must stay within that bound."""
    from bbtool.sim.divergence import DivergenceCriterion
    from bbtool.sim.stepper import StepBound, hermite

    criterion = DivergenceCriterion(beam_length=1.0)
    y0 = np.array([[0.99], [3.0], [0.0], [0.0]])  # r = 0.99 m, r_dot = 3 m/s
    y1 = np.array([[0.99], [-3.0], [0.0], [0.0]])
    h = 0.02
    s = np.linspace(0.0, 1.0, 10001)
    f0, f1 = np.array([3.0, 0.0, 0.0, 0.0]), np.array([-3.0, 0.0, 0.0, 0.0])  # r' = r_dot
    peak = max(abs(hermite(x, h, y0[:, 0], f0, y1[:, 0], f1)[0]) for x in s)
    assert peak > 1.0  # it leaves the beam within the step
    assert peak <= 0.99 + 8 / 27 * h * 3.0
    alive = np.ones(1, dtype=bool)
    assert StepBound(criterion, y0).suspects(y1, h, alive, True).tolist() == [0]
    assert StepBound(criterion, y0).suspects(y1, 0.0, alive, True).tolist() == []


def test_the_root_search_margin_is_the_hermite_margin_bit_for_bit():
    from bbtool.sim.divergence import DivergenceCriterion
    from bbtool.sim.stepper import _StepMargin, hermite

    rng = np.random.default_rng(3)
    criterion = DivergenceCriterion()
    y0, f0, y1, f1 = rng.normal(0, 0.5, (4, 6))
    g = _StepMargin(criterion, 1.25, 1e-3, y0, f0, y1, f1)
    for t in 1.25 + 1e-3 * rng.uniform(0, 1, 50):
        y = hermite((t - 1.25) / 1e-3, 1e-3, y0, f0, y1, f1)
        assert g(t) == float(criterion.margin(y))
    f1[4] = np.inf  # a derivative beyond the step's end: no margin there
    g = _StepMargin(criterion, 1.25, 1e-3, y0, f0, y1, f1)
    assert g(1.25 + 1e-3) == -np.inf == float(margin_or_inf(criterion, y0, f0, y1, f1))


def margin_or_inf(criterion, y0, f0, y1, f1):
    from bbtool.sim.stepper import hermite

    with np.errstate(invalid="ignore"):
        y = hermite((1.25 + 1e-3 - 1.25) / 1e-3, 1e-3, y0, f0, y1, f1)
    return criterion.margin(y) if np.isfinite(y).all() else -np.inf
