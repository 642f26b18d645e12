"""The interconnected closed loops against hand-written closed loops, and divergence."""

import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bbtool.base.errors import ParameterError
from bbtool.design.feedback import StateFeedback
from bbtool.design.observer import ObserverGains
from bbtool.loops.blocks import state_feedback_block
from bbtool.loops.diagram import (
    OUTPUT_LOOP_OUTPUTS,
    STATE_LOOP_OUTPUTS,
    closed_loop,
    initial_state,
    output_feedback_loop,
    simulate,
    state_feedback_loop,
)
from bbtool.paper.ltv import linearization_entries
from bbtool.paper.model import plant_system, state_derivative
from bbtool.paper.planning import planner_system

TIMES = np.linspace(0.0, 8.0, 161)


def hand_written_state_loop(nominal, feedback, x0):
    """tau = tau* - k^T (x - x*), integrated directly (no blocks, no interconnect).

    The gains come from their verified table (checked against the exact formulas in
    test_gains); the nominal from the exact formulas.
    """

    def rhs(t, x):
        ref = np.array(nominal.outputs(t))
        tau = ref[4] - feedback.schedule(t) @ (x - ref[:4])
        return state_derivative(tuple(x), tau, nominal.plant)

    sol = solve_ivp(rhs, (0, 8), x0, t_eval=TIMES, rtol=1e-11, atol=1e-13, method="DOP853")
    return sol.y


def hand_written_output_loop(nominal, feedback, observer, x0, xhat_delta0):
    def rhs(t, z):
        x, xh = z[:4], z[4:]
        ref = np.array(nominal.outputs(t))
        u_delta = -feedback.schedule(t) @ xh
        e = linearization_entries(nominal, t)
        A = np.array(
            [
                [0, 1, 0, 0],
                [e["a21"], 0, e["a23"], e["a24"]],
                [0, 0, 0, 1],
                [e["a41"], e["a42"], e["a43"], e["a44"]],
            ]
        )
        b = np.array([0, 0, 0, e["b4"]])
        innovation = (x[0] - ref[0]) - xh[0]
        dxh = A @ xh + b * u_delta + observer.schedule(t) * innovation
        dx = state_derivative(tuple(x), ref[4] + u_delta, nominal.plant)
        return np.concatenate([dx, dxh])

    z0 = np.concatenate([x0, xhat_delta0])
    sol = solve_ivp(rhs, (0, 8), z0, t_eval=TIMES, rtol=1e-11, atol=1e-13, method="DOP853")
    return sol.y


@pytest.mark.parametrize("design", ["paper", "ltv"])
def test_state_feedback_loop_matches_hand_written_loop(paper_nominal, design):
    feedback = StateFeedback(paper_nominal, design=design)
    loop = state_feedback_loop(paper_nominal, feedback=feedback)
    assert loop.output_labels == list(STATE_LOOP_OUTPUTS)
    x0 = np.array([0.9, 0.0, 0.1, 0.0])
    resp = simulate(loop, TIMES, initial_state(loop, paper_nominal, x0), rtol=1e-11, atol=1e-13)
    expected = hand_written_state_loop(paper_nominal, feedback, x0)
    for i, name in enumerate(("r", "r_dot", "theta", "theta_dot")):
        np.testing.assert_allclose(resp.outputs[name], expected[i], rtol=0, atol=1e-7)
    assert not resp.diverged and resp.diverged_at is None


def test_output_feedback_loop_matches_hand_written_loop(paper_nominal):
    feedback = StateFeedback(paper_nominal)
    observer = ObserverGains(paper_nominal)
    loop = output_feedback_loop(paper_nominal, feedback=feedback, observer=observer)
    assert loop.output_labels == list(OUTPUT_LOOP_OUTPUTS)
    x0, xhat0 = np.array([0.85, 0.0, 0.05, 0.0]), np.array([0.8, 0.01, 0.0, 0.02])
    z0 = initial_state(loop, paper_nominal, x0, xhat0)
    np.testing.assert_allclose(z0[4:], xhat0 - paper_nominal.state(0.0))
    resp = simulate(loop, TIMES, z0, rtol=1e-11, atol=1e-13)
    expected = hand_written_output_loop(paper_nominal, feedback, observer, x0, z0[4:])
    for i, name in enumerate(("r", "r_dot", "theta", "theta_dot")):
        np.testing.assert_allclose(resp.outputs[name], expected[i], rtol=0, atol=1e-7)
    x_ref = np.array(
        [resp.outputs[k] for k in ("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot")]
    )
    x_hat = np.array(
        [resp.outputs[k] for k in ("r_hat", "r_dot_hat", "theta_hat", "theta_dot_hat")]
    )
    np.testing.assert_allclose(x_hat - x_ref, expected[4:], rtol=0, atol=1e-7)


def test_output_feedback_estimation_error_converges(paper_nominal):
    loop = output_feedback_loop(paper_nominal)
    resp = simulate(loop, TIMES, initial_state(loop, paper_nominal, [0.85, 0, 0.05, 0]))
    err = np.abs(resp.outputs["r_hat"] - resp.outputs["r"])
    assert err[0] == pytest.approx(0.05)
    assert err[-1] < 1e-5
    assert abs(resp.outputs["r"][-1] - 0.3) < 5e-3


def test_a_user_block_replaces_the_controller(paper_nominal):
    """Swap the controller for a hand-made one with the same signal names."""
    feedback = StateFeedback(paper_nominal)

    def my_law(t, x, u, params):  # the same law, written by a user
        k = feedback.gains(t)
        return [u[8] - k @ (np.asarray(u[:4]) - np.asarray(u[4:8]))]

    names = ["r", "r_dot", "theta", "theta_dot", "r_ref", "r_ref_dot", "theta_ref"]
    mine = ct.nlsys(
        None, my_law, inputs=[*names, "theta_ref_dot", "tau_ref"], outputs=["tau"], name="mine"
    )
    ours = state_feedback_loop(paper_nominal, feedback=feedback)
    theirs = closed_loop(
        [plant_system(paper_nominal.plant), planner_system(paper_nominal), mine], ["r", "tau"]
    )
    x0 = initial_state(ours, paper_nominal, [0.9, 0, 0.1, 0])
    a, b = simulate(ours, TIMES, x0), simulate(theirs, TIMES, x0)
    np.testing.assert_allclose(a.outputs["r"], b.outputs["r"], atol=1e-6)
    np.testing.assert_allclose(a.outputs["tau"], b.outputs["tau"], atol=1e-5)
    assert state_feedback_block(feedback).input_labels == mine.input_labels


def test_diverging_run_stops_at_the_divergence_time(paper_nominal):
    loop = state_feedback_loop(paper_nominal, poles=(-0.2, -0.2, -0.2, -0.2))
    x0 = initial_state(loop, paper_nominal, [0.8, 0.0, 1.2, 3.0])
    resp = simulate(loop, TIMES, x0)
    assert resp.diverged and 0 < resp.diverged_at < 8
    assert "|theta| reached 1.571 rad" in resp.divergence
    assert resp.time[-1] <= resp.diverged_at
    assert np.all(np.abs(resp.outputs["theta"]) < math.pi / 2)
    # the reported time is where |theta| = pi/2 (checked by integrating up to it)
    x_end = resp.states[:, -1]
    slow = StateFeedback(paper_nominal, poles=(-0.2,) * 4)

    def rhs(t, x):
        ref = np.array(paper_nominal.outputs(t))
        k = slow.schedule(t)
        return state_derivative(tuple(x), ref[4] - k @ (x - ref[:4]), paper_nominal.plant)

    sol = solve_ivp(rhs, (resp.time[-1], resp.diverged_at), x_end, rtol=1e-10, atol=1e-12)
    assert abs(sol.y[2, -1]) == pytest.approx(math.pi / 2, abs=1e-4)


def test_the_ball_must_start_on_the_beam(paper_nominal):
    loop = state_feedback_loop(paper_nominal)
    assert loop.beam_length == paper_nominal.plant.beam_length == 1.0
    x0 = initial_state(loop, paper_nominal, [0.9, 0, 0.1, 0])
    assert not simulate(loop, TIMES, x0).diverged
    for options in ({"beam_length": 0.5}, {"r_limit": 0.5}):  # r_limit: the older name
        with pytest.raises(ParameterError, match=r"beam-end limit 0\.5 m"):
            simulate(loop, TIMES, x0, **options)
    with pytest.raises(ParameterError, match="must start on the beam"):
        initial_state(loop, paper_nominal, [1.0, 0, 0.1, 0])


@pytest.mark.parametrize(
    "x0, message",
    [
        ([0.9, 0, 0.1], "x0 must have 4 entries"),
        ([0.9, 0, float("nan"), 0], "x0 must be finite"),
        ([0.9, 0, 1.6, 0], r"\|theta\| must be below pi/2"),
    ],
)
def test_bad_initial_states_are_refused(paper_nominal, x0, message):
    loop = state_feedback_loop(paper_nominal)
    with pytest.raises(ParameterError, match=message):
        initial_state(loop, paper_nominal, x0)


def test_bad_xhat0_is_refused(paper_nominal):
    loop = output_feedback_loop(paper_nominal)
    with pytest.raises(ParameterError, match="xhat0 must have 4 entries"):
        initial_state(loop, paper_nominal, None, [1, 2])


@pytest.mark.parametrize("controller", ["state", "output"])
@pytest.mark.parametrize("integral", [False, True])
def test_each_loop_is_wired_from_its_description(paper_nominal, controller, integral):
    """The ideal loop and the quiet rig built from one description: every block input is
    driven, the states are the plant's, the observer's and the integrator's, and the two
    loops have the same dynamics at the same state (the rig's sensor and actuator add
    nothing without noise, limit or disturbance)."""
    from bbtool.design.integral import IntegralFeedback
    from bbtool.design.loop import LoopDesign, wiring
    from bbtool.loops.diagram import loop_system
    from bbtool.loops.rig import Rig

    gains = StateFeedback(paper_nominal)
    observer = ObserverGains(paper_nominal) if controller == "output" else None
    law = IntegralFeedback(paper_nominal) if integral else None
    ideal, quiet = (
        loop_system(LoopDesign(paper_nominal, rig, controller, gains, observer, law))
        for rig in (None, Rig())
    )
    assert ideal.ninputs == 0 and quiet.input_labels == ["r_noise", "tau_dist"]
    for loop in (ideal, quiet):
        driven = np.any(loop.connect_map != 0, axis=1) | np.any(loop.input_map != 0, axis=1)
        assert driven.all(), [loop.syslist, driven]
        assert loop.output_labels == list(wiring(loop.design).outputs)
        assert loop.nstates == 4 + 4 * (controller == "output") + integral
    assert quiet.output_labels[-2:] == ["r_measured", "tau_applied"]
    x = np.linspace(0.1, 0.3, ideal.nstates)
    for t in (0.5, 3.0):
        np.testing.assert_array_equal(ideal.dynamics(t, x, []), quiet.dynamics(t, x, [0, 0]))
