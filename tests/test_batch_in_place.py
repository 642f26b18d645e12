"""The in-place right-hand side of the ideal loops (bbtool.sim.inplace.batch_rhs) on the batch
grid path: against the loop's own blocks, against eq. (2) written out, and its fallback."""

import math

import control as ct
import numpy as np
import pytest

from bbtool.base.parameters import PlantParameters
from bbtool.design.feedback import StateFeedback
from bbtool.design.observer import ObserverGains
from bbtool.loops.diagram import closed_loop, output_feedback_loop, simulate, state_feedback_loop
from bbtool.paper.model import state_derivative
from bbtool.paper.planning import NominalTrajectory
from bbtool.paper.systems import ClosedLoop
from bbtool.sim import batch as batch_module
from bbtool.sim.batch import batch_initial_states, simulate_batch
from bbtool.sim.fused import fused
from bbtool.sim.inplace import batch_rhs

TIMES = np.linspace(0.0, 8.0, 81)


@pytest.fixture(scope="module")
def design():
    nominal = NominalTrajectory(PlantParameters(beam_length=5.0))
    return nominal, StateFeedback(nominal), ObserverGains(nominal)


def _loop(design, which):
    nominal, feedback, observer = design
    if which == "state":
        return state_feedback_loop(nominal, feedback=feedback)
    return output_feedback_loop(nominal, feedback=feedback, observer=observer)


def _states(nominal, n, count, seed):
    """Random states around x*(t) (plant) and small estimation offsets (observer)."""
    rng = np.random.default_rng(seed)
    Y = rng.normal(0.0, 0.05, (n, count))
    Y[:4] += np.asarray(nominal.state(3.0))[:, None]
    Y[2] = rng.uniform(-1.2, 1.2, count)  # large angles too: the tangent's sin and cos
    return Y


@pytest.mark.parametrize("which", ["state", "output"])
def test_in_place_rhs_is_the_loops_blocks(design, which):
    loop = _loop(design, which)
    plan, params = fused(loop).plan, dict(loop.params)
    Y = _states(design[0], plan.nstates, 50, seed=1)
    rhs = batch_rhs(plan, params)
    assert rhs is not None
    for t in (0.0, 1.7, 2.9, 4.4, 5.5, 7.9):
        expected = plan.rhs(t, Y, np.zeros(0), params)
        for width in (50, 7, 1):  # the grid path's refined groups are narrower
            out = np.full((plan.nstates, width), np.nan)
            rhs(t, Y[:, :width], out)
            scale = 1.0 + np.abs(expected[:, :width]).max(axis=1, keepdims=True)
            assert np.all(np.abs(out - expected[:, :width]) <= 1e-12 * scale)


def test_in_place_rhs_is_eq_2_with_the_state_feedback_law(design):
    """Written out on plain floats: tau = tau* - k(t)^T (x - x*(t)), x' of eq. (2) with
    math.sin and math.cos, the gains from their closed forms (not the tables)."""
    nominal, feedback, _ = design
    loop = _loop(design, "state")
    plan, params = fused(loop).plan, dict(loop.params)
    Y = _states(nominal, 4, 12, seed=2)
    rhs = batch_rhs(plan, params)
    for t in (1.0, 3.3, 5.0):
        out = np.empty_like(Y)
        rhs(t, Y, out)
        x_ref = np.asarray(nominal.state(t), dtype=float)
        tau_ref = float(nominal.torque(t))
        k = np.asarray(feedback.gains(t), dtype=float)
        for j in range(Y.shape[1]):
            x = Y[:, j].tolist()
            tau = tau_ref - sum(float(k[i]) * (x[i] - float(x_ref[i])) for i in range(4))
            expected = state_derivative(x, tau, nominal.plant)
            np.testing.assert_allclose(out[:, j], expected, rtol=1e-8, atol=1e-9)
    assert math.isclose(out[0, 0], Y[1, 0]) and math.isclose(out[2, 3], Y[3, 3])


def test_loops_with_a_block_without_kernel_fall_back_to_the_blocks(design):
    nominal, feedback, _ = design
    loop = _loop(design, "state")
    bare = closed_loop(list(loop.syslist), loop.output_labels)  # same blocks, no design
    assert batch_rhs(fused(bare).plan, dict(bare.params)) is not None  # the blocks suffice
    controller = next(b for b in loop.syslist if b.name == "controller")
    plain = ct.nlsys(None, controller.outfcn, inputs=controller.input_labels,
                     outputs=["tau"], name="controller")  # fmt: skip
    blocks = [plain if b is controller else b for b in loop.syslist]
    other = ClosedLoop(closed_loop(blocks, loop.output_labels), beam_length=loop.beam_length)
    assert batch_rhs(fused(other).plan, dict(other.params)) is None
    plan = fused(loop).plan
    per_member = {**loop.params, "m": np.full(5, 0.11)}  # a batch of plants: not on this path
    assert batch_rhs(plan, per_member) is None
    assert batch_rhs(plan, dict(loop.params)) is not None

    x = np.tile(nominal.state(0.0), (6, 1))
    x[:, 0] += np.linspace(-0.1, 0.1, 6)
    x[:, 2] += np.linspace(0.2, -0.2, 6)
    X0 = batch_initial_states(loop, nominal, x)
    fallback = simulate_batch(other, TIMES, X0)
    for i in (0, 5):  # the blocks' own right-hand side: single runs to the tolerance
        single = simulate(loop, TIMES, X0[i])
        assert np.max(np.abs(fallback.states[i] - single.states)) <= 1e-6
    fast = simulate_batch(loop, TIMES, X0)
    assert np.max(np.abs(fast.states - fallback.states)) <= 1e-7


@pytest.mark.parametrize("which", ["state", "output"])
def test_the_grid_path_uses_the_in_place_rhs_and_agrees_with_the_blocks(design, which, monkeypatch):
    """The same batch with the blocks' right-hand side (batch_rhs refused): the same
    steps and the same states to the integration tolerance."""
    nominal = design[0]
    loop = _loop(design, which)
    x = np.tile(nominal.state(0.0), (8, 1))
    x[:, 0] += np.linspace(-0.05, 0.05, 8)
    x[:, 2] += np.linspace(0.05, -0.05, 8)
    X0 = batch_initial_states(loop, nominal, x)
    calls = []
    real = batch_module.batch_rhs

    def spy(*args):
        calls.append(real(*args))
        return calls[-1]

    monkeypatch.setattr(batch_module, "batch_rhs", spy)
    fast = simulate_batch(loop, TIMES, X0)
    assert calls and calls[-1] is not None
    monkeypatch.setattr(batch_module, "batch_rhs", lambda *args: None)
    blocks = simulate_batch(loop, TIMES, X0)
    assert np.array_equal(fast.nsteps, blocks.nsteps)
    assert np.max(np.abs(fast.states - blocks.states)) <= 1e-8
    assert fast.nfev == blocks.nfev


def test_plant_parameters_given_to_the_batch_reach_the_in_place_rhs(design):
    """params={"m": ...}: the in-place right-hand side uses that plant, as the blocks do."""
    nominal = design[0]
    loop = _loop(design, "state")
    plan = fused(loop).plan
    params = {**loop.params, "m": 0.13, "J": 0.012}
    Y = _states(nominal, 4, 9, seed=4)
    rhs = batch_rhs(plan, params)
    assert rhs is not None
    out = np.empty_like(Y)
    rhs(2.5, Y, out)
    expected = plan.rhs(2.5, Y, np.zeros(0), params)
    assert np.max(np.abs(out - expected)) <= 1e-12 * (1.0 + np.abs(expected).max())
    default = plan.rhs(2.5, Y, np.zeros(0), dict(loop.params))
    assert np.max(np.abs(out - default)) > 1e-3  # the plant did change


@pytest.mark.parametrize("steps", ["grid", "member"])
def test_every_sample_is_a_state_or_nan_after_the_divergence(design, steps):
    """The samples are allocated unfilled: each is written, or blanked after the member's
    divergence -- also for members stopped at the start and after the batch compacts."""
    nominal = design[0]
    loop = _loop(design, "state")
    rng = np.random.default_rng(8)
    x = np.tile(nominal.state(0.0), (40, 1))
    x[:, 0] += rng.uniform(-0.1, 0.1, 40)
    x[:, 2] += rng.uniform(-0.2, 0.2, 40)
    x[:20, 0] += 0.5  # like (0.5, -0.8): these diverge, and the grid batch compacts
    x[:20, 2] += rng.uniform(-0.9, -0.7, 20)
    x[0, 0] = 5.5  # beyond the 5 m beam from the start
    X0 = batch_initial_states(loop, nominal, x)
    res = simulate_batch(loop, TIMES, X0, steps=steps)
    assert res.diverged[0] and res.diverged_at[0] == 0.0
    assert 0.2 < res.diverged.mean() < 0.9
    for i in range(40):
        states = res.states[i]
        kept = TIMES <= res.final_time[i]
        assert np.isfinite(states[:, kept]).all()
        assert np.isnan(states[:, ~kept]).all()
