"""The batch simulator (bbtool.sim.batch) against single runs and against closed-form solutions."""

import math

import control as ct
import numpy as np
import pytest

from bbtool.base.errors import ParameterError, SimulationError
from bbtool.design.feedback import StateFeedback
from bbtool.loops.diagram import initial_state, output_feedback_loop, simulate, state_feedback_loop
from bbtool.sim.batch import batch_initial_states, simulate_batch
from bbtool.studies.scenarios import run_summary

TIMES = np.linspace(0.0, 8.0, 161)


@pytest.fixture(scope="module")
def setup():
    from bbtool.base.parameters import PlantParameters
    from bbtool.paper.planning import NominalTrajectory

    # a 5 m beam: the balls of these tests stay on it, only |theta| = pi/2 is reached
    nominal = NominalTrajectory(PlantParameters(beam_length=5.0))
    feedback = StateFeedback(nominal)
    return (
        nominal,
        state_feedback_loop(nominal, feedback=feedback),
        output_feedback_loop(nominal, feedback=feedback),
    )


def _spread(nominal, deviations):
    x = np.tile(nominal.state(0.0), (len(deviations), 1))
    x[:, [0, 2]] += np.asarray(deviations, dtype=float)
    return x


def test_state_feedback_batch_agrees_with_single_runs(setup):
    nominal, loop, _ = setup
    rng = np.random.default_rng(7)
    dev = np.column_stack([rng.uniform(-0.3, 0.3, 60), rng.uniform(-0.3, 0.3, 60)])
    dev[:3] = [(0.1, 0.1), (-0.2, 0.25), (0.3, -0.3)]
    X0 = batch_initial_states(loop, nominal, _spread(nominal, dev))
    res = simulate_batch(loop, TIMES, X0)
    assert res.states.shape == (60, 4, TIMES.size)
    assert not res.diverged.any()
    for i in range(3):
        single = simulate(loop, TIMES, X0[i])
        assert np.max(np.abs(res.states[i] - single.states)) <= 1e-6
        assert np.max(np.abs(res.outputs[i] - single.outputs)) <= 1e-6
        assert res.output_labels == list(single.output_labels)


def test_output_feedback_batch_agrees_with_single_runs(setup):
    nominal, _, loop = setup
    dev = [(0.05, 0.05), (-0.03, 0.02), (0.02, -0.04), (0.0, 0.0)]
    xhat = np.tile(nominal.state(0.0), (4, 1))
    xhat[1] += [0.02, 0.0, -0.01, 0.0]
    X0 = batch_initial_states(loop, nominal, _spread(nominal, dev), xhat)
    for i in range(4):
        expected = initial_state(loop, nominal, _spread(nominal, dev)[i], xhat[i])
        assert np.array_equal(X0[i], expected)
    res = simulate_batch(loop, TIMES, X0)
    for i in (0, 1):
        single = simulate(loop, TIMES, X0[i])
        assert np.max(np.abs(res.states[i] - single.states)) <= 1e-6


def test_a_batch_of_one_with_its_own_steps_is_scipys_rk45(setup):
    """Same tableau, error test, step control and dense output as solve_ivp's RK45."""
    nominal, loop, _ = setup
    x0 = initial_state(loop, nominal, (0.9, 0.0, 0.1, 0.0))
    single = simulate(loop, TIMES, x0)
    res = simulate_batch(loop, TIMES, x0[None, :], steps="member")
    assert np.max(np.abs(res.states[0] - single.states)) <= 1e-9


def test_diverging_members_are_flagged_and_spare_the_others(setup):
    nominal, loop, _ = setup
    dev = [(0.1, 0.1), (0.5, -0.8), (-0.1, 0.2), (0.6, -0.85)]
    X0 = batch_initial_states(loop, nominal, _spread(nominal, dev))
    res = simulate_batch(loop, TIMES, X0)
    assert list(res.diverged) == [False, True, False, True]
    for i in range(4):
        single = simulate(loop, TIMES, X0[i])
        assert bool(single.diverged) == bool(res.diverged[i])
        n = single.states.shape[1]
        assert np.max(np.abs(res.states[i][:, :n] - single.states)) <= 1e-5
        if single.diverged:
            assert res.diverged_at[i] == pytest.approx(single.diverged_at, abs=1e-5)
            assert np.isnan(res.states[i][:, n:]).all()
            assert res.divergence[i].startswith(f"diverged at t = {res.diverged_at[i]:.4g} s")
            # on a limit: the beam vertical, or the ball at the end of the 5 m beam
            on_limit = min(
                abs(abs(res.final_states[i, 2]) - math.pi / 2), abs(abs(res.final_states[i, 0]) - 5)
            )
            assert on_limit <= 1e-9, res.divergence[i]
            assert res.final_time[i] == res.diverged_at[i]
        else:
            assert np.isnan(res.diverged_at[i]) and res.divergence[i] is None
        member = res.response(i)
        assert member.diverged == single.diverged
        assert run_summary(member)["converged"] == run_summary(single)["converged"]
        assert member.time.size == single.time.size


def _synthetic_loop():
    """r' = r^2 (blows up at t = 1/r0), r_dot' = -r_dot, theta' = 1, theta_dot' = 0."""
    block = ct.nlsys(
        lambda t, x, u, p: np.array([x[0] * x[0], -x[1], np.ones_like(x[2]), 0.0 * x[3]]),
        None, inputs=0, states=["r", "r_dot", "theta", "theta_dot"], name="toy",
    )  # fmt: skip
    names = ["r", "r_dot", "theta", "theta_dot"]
    return ct.interconnect([block], inplist=[], outlist=names, outputs=names)


def test_closed_form_solutions_and_divergence_times():
    loop = _synthetic_loop()
    T = np.linspace(0.0, 2.0, 41)
    X0 = np.array(
        [
            [0.1, 1.0, 0.0, 0.0],  # fine: r = 0.1 / (1 - 0.1 t), theta = t < pi/2 until 1.571
            [0.2, 2.0, -1.0, 0.0],  # fine: theta = t - 1
            [0.3, 1.0, 0.5, 0.0],  # |theta| reaches pi/2 at t = pi/2 - 0.5
            [1.0, 1.0, -1.0, 0.0],  # r blows up at t = 1 before theta reaches pi/2
        ]
    )
    res = simulate_batch(loop, T, X0, beam_length=1e12)  # r blows up before it leaves
    assert list(res.diverged) == [True, False, True, True]
    assert res.diverged_at[0] == pytest.approx(math.pi / 2, abs=1e-10)
    assert res.diverged_at[2] == pytest.approx(math.pi / 2 - 0.5, abs=1e-10)
    assert res.diverged_at[3] == pytest.approx(1.0, abs=1e-6)
    assert any(w in res.divergence[3] for w in ("non-finite", "step size", "left the beam"))
    # on a 100 m beam the ball of the last member, r = 1 / (1 - t), leaves it at t = 0.99
    beam = simulate_batch(loop, T, X0, beam_length=100.0)
    assert beam.diverged_at[3] == pytest.approx(0.99, abs=1e-7)  # the integration error
    assert "left the beam" in beam.divergence[3] and "100 m" in beam.divergence[3]
    assert beam.final_states[3, 0] == pytest.approx(100.0, rel=1e-9)
    exact_r = 0.2 / (1.0 - 0.2 * T)
    assert np.allclose(res.states[1, 0], exact_r, rtol=1e-7)
    assert np.allclose(res.states[1, 1], 2.0 * np.exp(-T), rtol=1e-7, atol=1e-10)
    assert np.allclose(res.states[1, 2], T - 1.0, atol=1e-10)
    ok = T <= math.pi / 2 - 0.5
    assert np.allclose(res.states[2, 0, ok], 0.3 / (1.0 - 0.3 * T[ok]), rtol=1e-7)
    assert np.isnan(res.states[2, :, ~ok]).all()


def test_blocks_that_do_not_broadcast_are_refused():
    names = ["r", "r_dot", "theta", "theta_dot"]
    scalar_only = ct.nlsys(
        lambda t, x, u, p: np.array([-float(v) for v in x]), None, inputs=0, states=names
    )
    loop = ct.interconnect([scalar_only], inplist=[], outlist=names, outputs=names)
    for steps in ("grid", "member"):  # at the first evaluation on a batch, with its cause
        with pytest.raises(ParameterError, match=r"must broadcast over a batch.*\(TypeError: "):
            simulate_batch(loop, [0.0, 1.0], [[0.1, 0, 0, 0], [0.2, 0, 0, 0]], steps=steps)
    one_state = ct.nlsys(lambda t, x, u, p: -x, None, inputs=0, states=["a"], name="s")
    loop = ct.interconnect([one_state], inplist=[], outlist=["a"], outputs=["a"])
    with pytest.raises(ParameterError, match="first four states"):
        simulate_batch(loop, [0.0, 1.0], [[1.0], [2.0]])


@pytest.mark.parametrize(
    "states, message",
    [
        ([[0.8, 0.0, 0.0]], "shape"),
        ([[0.8, 0.0, np.nan, 0.0]], "finite"),
        (np.zeros((0, 4)), "at least one"),
    ],
)
def test_bad_initial_states_are_refused(setup, states, message):
    _, loop, _ = setup
    with pytest.raises(ParameterError, match=message):
        simulate_batch(loop, TIMES, states)


def test_bad_batch_inputs_are_refused(setup):
    nominal, loop, _ = setup
    with pytest.raises(ParameterError, match="pi/2"):
        batch_initial_states(loop, nominal, [[0.8, 0.0, 1.6, 0.0]])
    with pytest.raises(ParameterError, match="increasing"):
        simulate_batch(loop, [1.0, 0.0], [[0.8, 0.0, 0.0, 0.0]])
    with pytest.raises(ParameterError, match="interconnect"):
        simulate_batch(ct.nlsys(lambda t, x, u, p: -x, None, states=1, inputs=0), [0, 1], [[1]])


@pytest.mark.parametrize("steps", ["grid", "member"])
@pytest.mark.parametrize("which", ["state", "output"])
def test_a_members_result_does_not_depend_on_its_batch(setup, which, steps):
    """Common grid or own step control: bit for bit the same alone and in any batch."""
    nominal, state_loop, output_loop = setup
    loop = state_loop if which == "state" else output_loop
    rng = np.random.default_rng(11)
    dev = np.column_stack([rng.uniform(-0.3, 0.3, 24), rng.uniform(-0.3, 0.3, 24)])
    dev[5] = (0.6, -0.85)  # diverges
    if which == "output":
        dev *= 0.2
        dev[5] = (0.2, -0.2)
    X0 = batch_initial_states(loop, nominal, _spread(nominal, dev))
    T = np.linspace(0.0, 8.0, 41)
    whole = simulate_batch(loop, T, X0, steps=steps)
    if which == "state":
        assert whole.diverged[5] and not whole.diverged[0]
    # alone: the diverging member and a converging one; then one shuffled batch of half the
    # size holding the diverging member between two others, members in reverse order and a
    # member twice (each call costs as much as the whole batch: the steps, not the members)
    for members in ([5], [0], [23, 20, 17, 14, 11, 8, 3, 5, 0, 7, 7, 2]):
        part = simulate_batch(loop, T, X0[members], steps=steps)
        for a, i in enumerate(members):
            assert np.array_equal(part.states[a], whole.states[i], equal_nan=True)
            assert np.array_equal(part.final_states[a], whole.final_states[i])
            assert np.array_equal(part.final_outputs[a], whole.final_outputs[i])
            assert np.array_equal(part.diverged_at[a], whole.diverged_at[i], equal_nan=True)
            assert part.nsteps[a] == whole.nsteps[i] and part.nrejected[a] == whole.nrejected[i]


def test_each_member_takes_the_steps_of_its_own_scipy_run(setup):
    """The step count of a member is that of solve_ivp's RK45 on its own (same controller)."""
    from scipy.integrate import solve_ivp

    from bbtool.sim.fused import fused

    nominal, loop, _ = setup
    system = fused(loop)
    X0 = batch_initial_states(loop, nominal, _spread(nominal, [(0.1, 0.1), (-0.2, 0.25)]))
    res = simulate_batch(loop, TIMES, X0, steps="member")
    for i in range(2):
        sol = solve_ivp(
            lambda t, x: system.plan.rhs(t, x, np.zeros(0), system.params),
            (0.0, 8.0), X0[i], method="RK45", rtol=1e-8, atol=1e-10,
        )  # fmt: skip
        assert abs(int(res.nsteps[i]) - (sol.t.size - 1)) <= 2
        assert np.max(np.abs(res.final_states[i] - sol.y[:, -1])) <= 1e-8


def test_schedule_columns_agree_with_scalar_times_and_ignore_the_other_columns(setup):
    nominal = setup[0]
    table = StateFeedback(nominal).schedule
    t = np.array([0.0, 1.99, 2.0, 2.3, 3.7, 5.5, 5.6, 8.0, 4.123456789])
    columns = table.columns(t)
    assert columns.shape == (4, t.size)
    for i, ti in enumerate(t):
        scalar = table(float(ti))
        assert np.allclose(columns[:, i], scalar, rtol=1e-13, atol=1e-13 * np.abs(scalar).max())
        assert np.array_equal(table.columns(t[i : i + 1])[:, 0], columns[:, i])
    assert np.array_equal(columns[:, 0], table.before)
    assert np.array_equal(columns[:, 7], table.after)
    assert np.array_equal(table(t), columns)


# -- the common step grid ------------------------------------------------------------


def test_the_grid_of_one_pilot_is_scipys_step_sequence(setup):
    """Common step control over one pilot is scipy's RK45 step control of that run."""
    from scipy.integrate import solve_ivp

    from bbtool.sim.batch import step_grid
    from bbtool.sim.fused import fused

    nominal, loop, _ = setup
    x0 = initial_state(loop, nominal, (0.9, 0.0, 0.1, 0.0))
    grid = step_grid(loop, [0.0, 8.0], pilots=x0[None])
    system = fused(loop)
    def scipy_steps(scale=1.0):
        return solve_ivp(
            lambda t, x: scale * system.plan.rhs(t, x, np.zeros(0), system.params),
            (0.0, 8.0), x0, method="RK45", rtol=1e-8, atol=1e-10,
        ).t  # fmt: skip

    steps = scipy_steps()
    assert abs(grid.size - steps.size) <= 2
    assert grid[0] == 0.0 and grid[-1] == 8.0
    assert grid[1] == pytest.approx(steps[1], rel=1e-12)  # scipy's initial step
    # The error estimate is a difference of nearly equal sums, so the step times move with
    # the rounding of the right-hand side: scipy's own sequence, with the right-hand side
    # scaled by 1 + 2 ulp, moves by about 1e-7 relative.  bbtool's stage sums round
    # differently from scipy's np.dot; its grid must stay within that sensitivity.
    n = 40
    sensitivity = np.max(np.abs(scipy_steps(1.0 + 4.5e-16)[1:n] / steps[1:n] - 1.0))
    assert np.max(np.abs(grid[1:n] / steps[1:n] - 1.0)) <= 10.0 * sensitivity + 1e-12
    # the grid depends on the pilots, never on the batch
    X0 = batch_initial_states(loop, nominal, _spread(nominal, [(0.3, -0.5), (0.0, 0.0)]))
    res = simulate_batch(loop, TIMES, X0, pilots=x0[None])
    assert np.array_equal(res.grid, grid)
    assert np.array_equal(simulate_batch(loop, TIMES, X0[:1], pilots=x0[None]).grid, grid)


def test_grid_runs_agree_with_single_runs_also_where_they_fail_grid_steps(setup):
    """Members far from the pilots fail grid steps (crossed in finer steps): still accurate."""
    nominal, loop, _ = setup
    dev = [(0.0, 0.0), (0.05, 0.05), (0.45, -0.7), (-0.5, 0.9), (0.6, -0.85), (0.2, 0.6)]
    X0 = batch_initial_states(loop, nominal, _spread(nominal, dev))
    res = simulate_batch(loop, TIMES, X0)
    assert res.grid is not None and res.attempts > res.grid.size - 1
    assert list(res.left_grid) == [False, False, False, True, False, True]
    assert list(res.diverged) == [False, False, True, False, True, False]  # on grid steps
    for i in range(len(dev)):
        single = simulate(loop, TIMES, X0[i])
        n = single.states.shape[1]
        assert bool(single.diverged) == bool(res.diverged[i])
        assert np.max(np.abs(res.states[i][:, :n] - single.states)) <= 1e-6
        if single.diverged:
            assert res.diverged_at[i] == pytest.approx(single.diverged_at, abs=1e-6)
            assert np.isnan(res.states[i][:, n:]).all()
    member = simulate_batch(loop, TIMES, X0, steps="member")
    assert np.nanmax(np.abs(member.states - res.states)) <= 1e-6
    assert np.array_equal(member.diverged, res.diverged)


def test_a_coarse_grid_is_refined_where_members_need_it(setup):
    """With the nominal as the only pilot every deviating member fails grid steps; its
    finer steps keep it within the tolerance of its own scipy run."""
    nominal, loop, _ = setup
    dev = [(0.2, 0.3), (-0.3, -0.4)]
    X0 = batch_initial_states(loop, nominal, _spread(nominal, dev))
    coarse = simulate_batch(loop, TIMES, X0, pilots=nominal.state(0.0)[None])
    assert coarse.left_grid.all() and coarse.nrejected.min() > 0
    for i in range(2):
        single = simulate(loop, TIMES, X0[i])
        assert np.max(np.abs(coarse.states[i] - single.states)) <= 1e-6


@pytest.mark.parametrize("which", ["state", "output"])
def test_a_member_is_bit_identical_alone_in_a_thousand_and_shuffled(setup, which):
    nominal, state_loop, output_loop = setup
    loop = state_loop if which == "state" else output_loop
    rng = np.random.default_rng(5)
    runs, scale = (1000, (0.3, 0.6)) if which == "state" else (300, (0.05, 0.08))
    dev = rng.uniform(-1.0, 1.0, (runs, 2)) * scale
    dev[:3] = [(0.0, 0.0), (0.5, -0.8), (0.3, 0.5)] if which == "state" else [
        (0.0, 0.0), (0.2, -0.2), (0.1, 0.12)]  # fmt: skip
    X0 = batch_initial_states(loop, nominal, _spread(nominal, dev))
    T = np.linspace(0.0, 8.0, 41)
    whole = simulate_batch(loop, T, X0)
    if which == "state":
        assert whole.diverged[1] and whole.left_grid[2] and not whole.diverged[2]
    order = rng.permutation(runs)
    shuffled = simulate_batch(loop, T, X0[order])
    where = np.argsort(order)  # member i of the batch is member where[i] of the shuffled one
    for name in ("states", "final_states", "final_outputs", "diverged_at", "nsteps", "nrejected"):
        assert np.array_equal(getattr(shuffled, name)[where], getattr(whole, name), equal_nan=True)
    for i in range(3):
        alone = simulate_batch(loop, T, X0[i : i + 1])
        assert np.array_equal(alone.states[0], whole.states[i], equal_nan=True)
        assert np.array_equal(alone.final_outputs[0], whole.final_outputs[i])
        assert alone.nsteps[0] == whole.nsteps[i] and alone.nrejected[0] == whole.nrejected[i]


def test_bad_grid_options_are_refused(setup):
    _, loop, _ = setup
    x = [[0.8, 0.0, 0.0, 0.0]]
    with pytest.raises(ParameterError, match="steps must be one of grid, member"):
        simulate_batch(loop, TIMES, x, steps="fixed")
    with pytest.raises(ParameterError, match=r"pilots must be an array of shape \(P, 4\)"):
        simulate_batch(loop, TIMES, x, pilots=[[0.8, 0.0]])
    with pytest.raises(ParameterError, match="pilots must be finite"):
        simulate_batch(loop, TIMES, x, pilots=[[0.8, 0.0, np.inf, 0.0]])


def test_without_a_pilot_on_the_beam_every_member_steps_on_its_own(setup):
    nominal, loop, _ = setup
    X0 = batch_initial_states(loop, nominal, _spread(nominal, [(0.1, 0.1), (-0.2, 0.25)]))
    off_beam = [[6.0, 0.0, 0.0, 0.0]]  # beyond the 5 m beam: cannot lead a grid
    res = simulate_batch(loop, TIMES, X0, pilots=off_beam)
    assert list(res.grid) == [0.0] and res.left_grid.all()
    assert (res.grid_index == -1).all()  # no member ran on a grid
    own = simulate_batch(loop, TIMES, X0, steps="member")
    assert np.array_equal(res.states, own.states) and np.array_equal(res.nsteps, own.nsteps)


@pytest.mark.parametrize("steps", ["grid", "member"])
def test_progress_is_the_mean_fraction_of_the_span_done(setup, steps):
    nominal, loop, _ = setup
    dev = [(0.1, 0.1), (0.6, -0.85), (-0.5, 0.9)]  # one diverges, one refines grid steps
    X0 = batch_initial_states(loop, nominal, _spread(nominal, dev))
    seen = []
    res = simulate_batch(loop, np.linspace(0.0, 8.0, 41), X0, steps=steps, progress=seen.append)
    assert res.diverged[1] and not res.diverged[2]
    assert seen and np.all(np.diff(seen) >= 0) and seen[-1] == pytest.approx(1.0)
    assert 0.0 <= seen[0] < 0.1


def test_blocks_that_take_scalar_times_only_run_on_the_grid():
    """On the grid every evaluation is at one time for all members (here a block that
    refuses arrays of times, as a table joined at a time does): r' = -t r, r = r0 e^(-t^2/2)."""
    names = ["r", "r_dot", "theta", "theta_dot"]

    def updfcn(t, x, u, p):
        if np.ndim(t):
            raise ValueError("one time at a time")
        return np.array([-t * x[0], 0.0 * x[1], 0.0 * x[2], 0.0 * x[3]])

    block = ct.nlsys(updfcn, None, inputs=0, states=names, name="scalar_time")
    loop = ct.interconnect([block], inplist=[], outlist=names, outputs=names)
    T = np.linspace(0.0, 3.0, 31)
    X0 = np.array([[0.5, 0.0, 0.0, 0.0], [-0.2, 0.0, 0.0, 0.0]])
    res = simulate_batch(loop, T, X0, pilots=X0[:1])
    assert np.allclose(res.states[:, 0], X0[:, :1] * np.exp(-0.5 * T**2), rtol=1e-7, atol=1e-10)


@pytest.mark.parametrize("which", [1, 2])
def test_bbtools_loops_broadcast_over_states_and_member_times(setup, which):
    """What the batch relies on without checking it at run time: the blocks of bbtool's
    loops give, column by column, what single evaluations at scalar times give."""
    from bbtool.sim.fused import fused

    nominal, loop = setup[0], setup[which]
    system = fused(loop)
    plan, params, u = system.plan, dict(system.params), np.zeros(0)
    rng = np.random.default_rng(3)
    X = np.tile(initial_state(loop, nominal, nominal.state(0.0)), (5, 1)).T
    X += rng.uniform(-0.2, 0.2, X.shape)
    times = np.array([0.0, 1.3, 2.0, 4.7, 8.0])
    for evaluate in (plan.rhs, plan.output):
        single = np.stack([evaluate(float(t), X[:, j].copy(), u, params)
                           for j, t in enumerate(times)], axis=1)  # fmt: skip
        np.testing.assert_allclose(evaluate(times, X, u, params), single, rtol=1e-12, atol=1e-12)
        at_once = evaluate(2.3, X, u, params)
        for j in range(X.shape[1]):
            np.testing.assert_allclose(at_once[:, j], evaluate(2.3, X[:, j].copy(), u, params),
                                       rtol=1e-12, atol=1e-12)  # fmt: skip


def test_blocks_that_take_scalar_times_only_cannot_step_on_their_own():
    """Own step control evaluates one time per member: a block that refuses them gets the
    rule; an error of bbtool's own raised by a block passes unchanged."""
    names = ["r", "r_dot", "theta", "theta_dot"]

    def updfcn(t, x, u, p):
        if np.ndim(t):
            raise ValueError("one time at a time")
        if x[1].max() > 0.0:
            raise SimulationError("r_dot became positive")
        return np.array([-t * x[0], 0.0 * x[1], 0.0 * x[2], 0.0 * x[3]])

    block = ct.nlsys(updfcn, None, inputs=0, states=names, name="scalar_time")
    loop = ct.interconnect([block], inplist=[], outlist=names, outputs=names)
    X0 = np.array([[0.5, 0.0, 0.0, 0.0], [-0.2, 0.0, 0.0, 0.0]])
    with pytest.raises(ParameterError, match=r"times of shape \(B,\).*one time at a time"):
        simulate_batch(loop, [0.0, 1.0], X0, steps="member")
    with pytest.raises(SimulationError, match="r_dot became positive") as caught:
        simulate_batch(loop, [0.0, 1.0], X0 + [0.0, 1.0, 0.0, 0.0], pilots=X0[:1])
    assert type(caught.value) is SimulationError


def test_members_near_the_nominal_run_on_the_inner_boxs_grid(setup):
    """The class of a member is its own initial deviation: inside the inner box the
    grid of x*(t0) and the box's corners (fewer steps), outside the default pilots'."""
    from bbtool.sim.grid import INNER_BOX

    nominal, loop, _ = setup
    inner, outer = (0.5 * INNER_BOX[0], 0.5 * INNER_BOX[1]), (0.05, 0.25)
    X0 = batch_initial_states(loop, nominal, _spread(nominal, [inner, outer, inner]))
    res = simulate_batch(loop, TIMES, X0)
    assert len(res.grids) == 2 and list(res.grid_index) == [0, 1, 0]
    assert res.grids[0].size < res.grids[1].size and res.grid is res.grids[1]
    alone = simulate_batch(loop, TIMES, X0[:1])
    assert len(alone.grids) == 1 and np.array_equal(alone.grids[0], res.grids[0])
    assert np.array_equal(alone.states[0], res.states[0], equal_nan=True)
