"""The fused fast path (bbtool.sim.fused) against python-control's interconnection and by hand."""

import math

import control as ct
import numpy as np
import pytest

from bbtool.design.feedback import StateFeedback
from bbtool.loops.diagram import (
    initial_state,
    output_feedback_loop,
    simulate,
    state_feedback_loop,
)
from bbtool.paper.model import state_derivative
from bbtool.paper.planning import NOMINAL_SIGNALS
from bbtool.sim.fused import AlgebraicLoopError, fast_system, fuse, fused

TIMES = np.linspace(0.0, 8.0, 201)


@pytest.fixture(scope="module")
def loops():
    from bbtool.paper.planning import NominalTrajectory

    nominal = NominalTrajectory()
    feedback = StateFeedback(nominal)
    return (
        nominal,
        feedback,
        state_feedback_loop(nominal, feedback=feedback),
        output_feedback_loop(nominal, feedback=feedback),
    )


def test_fused_system_has_the_loops_signals(loops):
    _, _, state_loop, output_loop = loops
    for loop in (state_loop, output_loop):
        system = fuse(loop)
        assert isinstance(system, ct.NonlinearIOSystem)
        assert not isinstance(system, ct.InterconnectedSystem)
        assert system.state_labels == loop.state_labels
        assert system.output_labels == loop.output_labels
        assert system.ninputs == 0
        assert system.params == loop.params
    order = fuse(output_loop).plan.order_names
    assert order.index("planner") < order.index("observer") < order.index("controller")


@pytest.mark.parametrize("which", ["state", "output"])
def test_fused_simulation_equals_the_interconnection_bit_for_bit(loops, which):
    """The fused path (block kernels, outputs at all samples at once) evaluates the same
    floating-point operations as python-control's interconnection: identical results."""
    nominal, _, state_loop, output_loop = loops
    loop = state_loop if which == "state" else output_loop
    x0 = initial_state(
        loop, nominal, *(((0.9, 0.0, 0.1, 0.0),) if which == "state"
                         else ((0.85, 0, 0.05, 0), (0.82, 0.0, 0.01, 0.0)))
    )  # fmt: skip
    ref = simulate(loop, TIMES, x0, fast=False)
    fast = simulate(fuse(loop), TIMES, x0, fast=False)  # python-control's sample loop
    default = simulate(loop, TIMES, x0)  # the default path is the fused one
    for resp in (fast, default):
        assert resp.output_labels == ref.output_labels
        for a, b in ((resp, ref), (resp.fine, ref.fine)):
            assert np.array_equal(a.t, b.t)
            assert np.array_equal(a.states, b.states)
            assert np.array_equal(a.outputs, b.outputs)


def test_fused_right_hand_side_against_the_control_law_by_hand(loops, rng):
    """tau = tau*(t) - k(t)^T (x - x*(t)) with the exact formulas (not the tables)."""
    nominal, feedback, state_loop, _ = loops
    system = fuse(state_loop)
    for _ in range(20):
        t = float(rng.uniform(0.0, 8.0))
        x = nominal.state(t) + rng.normal(0.0, [0.1, 0.1, 0.1, 0.1])
        ref = np.array(nominal.outputs(t))
        tau = ref[4] - feedback.gains(t) @ (x - ref[:4])
        expected = np.array(state_derivative(tuple(x), tau, nominal.plant))
        got = system.dynamics(t, x, [])
        assert np.allclose(got, expected, rtol=1e-9, atol=1e-9)
        out = system.output(t, x, [])
        assert np.allclose(out[4], tau, rtol=1e-9, atol=1e-10)
        assert np.allclose(out[5:], ref, rtol=1e-10, atol=1e-12)


def test_fused_right_hand_side_matches_the_fixed_point_passes(loops, rng):
    nominal, _, _, loop = loops
    system = fuse(loop)
    for _ in range(10):
        t = float(rng.uniform(0.0, 8.0))
        z = np.concatenate([nominal.state(t), np.zeros(4)]) + rng.normal(0.0, 0.05, 8)
        assert np.array_equal(system.dynamics(t, z, []), loop.dynamics(t, z, []))
        assert np.array_equal(system.output(t, z, []), loop.output(t, z, []))


def test_params_reach_the_blocks(loops):
    nominal, _, loop, _ = loops
    x0 = initial_state(loop, nominal, (0.9, 0.0, 0.1, 0.0))
    heavier = {"m": 0.13}
    # the heavier ball runs off the 1 m beam (and a 5 m one): this test is about params
    beam = {"beam_length": 1e6}
    ref = simulate(loop, TIMES, x0, params=heavier, fast=False, **beam)
    fast = simulate(loop, TIMES, x0, params=heavier, **beam)
    plain = simulate(loop, TIMES, x0, **beam)
    assert np.max(np.abs(fast.states - ref.states)) <= 1e-9
    assert np.max(np.abs(plain.states - ref.states)) > 1e-4  # the parameter mattered


def test_divergence_is_detected_the_same_way(loops):
    nominal, _, loop, _ = loops
    x0 = np.array([1.3, 0.0, -0.8, 0.0])  # on a 5 m beam
    ref = simulate(loop, TIMES, x0, fast=False, beam_length=5.0)
    fast = simulate(loop, TIMES, x0, beam_length=5.0)
    assert ref.diverged and fast.diverged
    assert fast.diverged_at == pytest.approx(ref.diverged_at, abs=1e-12)
    assert fast.states.shape == ref.states.shape


def _generic_loop():
    """Linear plant (ss), a chain of static nlsys blocks, a summing junction with a gain,
    an external reference and a dynamic block with direct feedthrough."""
    plant = ct.ss([[0, 1], [-2, -0.5]], [[0], [1]], [[1, 0]], [[0]], inputs="u", outputs="y",
                  states=["p", "v"], name="plant")  # fmt: skip
    error = ct.summing_junction(inputs=["ref", "-y"], output="e", name="sum")
    shape = ct.nlsys(None, lambda t, x, u, p: np.tanh(p["gain"] * u), inputs="e", outputs="s",
                     params={"gain": 2.0}, name="shape")  # fmt: skip
    # dynamic, with feedthrough: filter state z, output z + 0.5 s
    lead = ct.nlsys(lambda t, x, u, p: -3.0 * x + u, lambda t, x, u, p: x + 0.5 * u,
                    inputs="s", outputs="w", states="z", name="lead")  # fmt: skip
    gain = ct.nlsys(None, lambda t, x, u, p: np.array([1.5 * u[0] + 0.1 * math.sin(t)]),
                    inputs="w", outputs="u", name="gain")  # fmt: skip
    return ct.interconnect(
        [gain, plant, lead, error, shape], inplist=["ref"], inputs=["ref"],
        outlist=["y", "u", "e"], outputs=["y", "u", "e"],
    )  # fmt: skip


def test_a_generic_interconnection(rng):
    loop = _generic_loop()
    system = fuse(loop)
    order = system.plan.order_names
    assert order.index("sum") < order.index("shape") < order.index("lead") < order.index("gain")
    for _ in range(5):
        t, x, u = float(rng.uniform(0, 5)), rng.normal(0, 1, 3), rng.normal(0, 1, 1)
        assert np.allclose(system.dynamics(t, x, u), loop.dynamics(t, x, u), rtol=1e-14)
        assert np.allclose(system.output(t, x, u), loop.output(t, x, u), rtol=1e-14)
    T = np.linspace(0, 5, 101)
    U = np.sin(T)
    ref = ct.input_output_response(loop, T, U, [0.1, 0, 0], params={"gain": 3.0})
    fast = ct.input_output_response(system, T, U, [0.1, 0, 0], params={"gain": 3.0})
    assert np.max(np.abs(fast.outputs - ref.outputs)) <= 1e-9


def test_an_algebraic_loop_is_refused():
    a = ct.nlsys(None, lambda t, x, u, p: 0.5 * u, inputs="b", outputs="a", name="A")
    b = ct.nlsys(None, lambda t, x, u, p: 0.5 * u + 1, inputs="a", outputs="b", name="B")
    loop = ct.interconnect([a, b], inplist=[], outlist=["a"], outputs=["a"])
    with pytest.raises(AlgebraicLoopError, match="algebraic loop"):
        fuse(loop)


def test_a_dynamic_block_of_unknown_feedthrough_counts_as_feedthrough():
    """An output that depends on its input only beyond some range: no probe could see it, so
    a block with states that does not declare its feedthrough is evaluated after its
    inputs; a declared one (KernelSystem, or ``feedthrough=``) as declared."""
    source = ct.nlsys(None, lambda t, x, u, p: np.array([20.0]), inputs=0, outputs="c",
                      name="source")  # fmt: skip
    sneaky = ct.nlsys(lambda t, x, u, p: -x, lambda t, x, u, p: x + (u > 10) * u,
                      inputs="c", outputs="y", states="z", name="sneaky")  # fmt: skip
    sink = ct.nlsys(lambda t, x, u, p: u - x, None, inputs="y", outputs="q", states="q",
                    name="sink")  # fmt: skip
    loop = ct.interconnect(
        [sink, sneaky, source], inplist=[], outlist=["y", "q"], outputs=["y", "q"]
    )
    x0, u = np.array([0.0, 1.0]), np.zeros(0)
    expected = (loop.dynamics(0.0, x0, u), loop.output(0.0, x0, u))
    for system in (fuse(loop), fast_system(loop)):
        order = system.plan.order_names
        assert order.index("source") < order.index("sneaky")
        assert np.array_equal(system.dynamics(0.0, x0, u), expected[0])
        assert np.array_equal(system.output(0.0, x0, u), expected[1])
    assert expected[1][0] == 21.0  # y = z + c: sneaky passed the 20 on
    wrong = fuse(loop, feedthrough={"sneaky": False})  # a wrong declaration is believed
    assert not np.array_equal(wrong.output(0.0, x0, u), expected[1])
    two_way = ct.interconnect([  # a cycle only through blocks of unknown feedthrough
        ct.nlsys(lambda t, x, u, p: -x, lambda t, x, u, p: x + 0 * u, inputs="b", outputs="a",
                 states="p", name="P"),
        ct.nlsys(lambda t, x, u, p: -x, lambda t, x, u, p: x + 0 * u, inputs="a", outputs="b",
                 states="q", name="Q"),
    ], inplist=[], outlist=["a"], outputs=["a"])  # fmt: skip
    assert fast_system(two_way) is two_way  # simulate runs the loop itself


def test_fused_is_cached_per_loop(loops):
    _, _, loop, _ = loops
    assert fused(loop) is fused(loop)
    assert (
        fast_system(ct.nlsys(lambda t, x, u, p: -x, None, states=1, inputs=0)) is not None
    )


def test_feedthrough_override_is_validated(loops):
    _, _, loop, _ = loops
    with pytest.raises(ValueError, match="unknown blocks"):
        fuse(loop, feedthrough={"nonesuch": True})
    with pytest.raises(ValueError, match="no inputs"):
        fuse(loop, feedthrough={"plant": ["nonesuch"]})
    with pytest.raises(TypeError):
        fuse(ct.nlsys(lambda t, x, u, p: -x, None, states=1, inputs=0))


# -- the kernel path and the vectorized outputs: the same bits as before --------------------
def _without_kernels(loop):
    """The loop's blocks with their numpy functions only (no kernels)."""
    blocks = [
        ct.nlsys(b.updfcn, b.outfcn, inputs=b.input_labels, outputs=b.output_labels,
                 states=b.state_labels or 0, params=b.params, name=b.name)
        for b in loop.syslist
    ]  # fmt: skip
    return ct.interconnect(
        blocks, inplist=[], outlist=list(loop.output_labels), outputs=list(loop.output_labels)
    )


@pytest.mark.parametrize("which", [2, 3])
def test_kernels_give_the_blocks_values_bit_for_bit(loops, rng, which):
    nominal, loop = loops[0], loops[which]
    kernel_plan = fuse(loop).plan
    declared = {"plant": False}  # plain nlsys blocks say nothing of their feedthrough
    if which == 3:
        declared["observer"] = list(NOMINAL_SIGNALS)
    plain = fuse(_without_kernels(loop), feedthrough=declared)
    assert kernel_plan._kernel_ready and not plain.plan._kernel_ready
    params = dict(loop.params)
    for _ in range(30):
        t = float(rng.uniform(-1.0, 9.0))  # also at rest, before t_i and after t_f
        z = np.concatenate([nominal.state(t), np.zeros(loop.nstates - 4)])
        z = z + rng.normal(0.0, 0.05, loop.nstates)
        for loop_fn, plan_fn in (("dynamics", "rhs"), ("output", "output")):
            expected = getattr(loop, loop_fn)(t, z, [])  # python-control's passes
            assert np.array_equal(getattr(plain, loop_fn)(t, z, []), expected)
            got = getattr(kernel_plan, plan_fn)(t, z, np.zeros(0), params)
            assert np.array_equal(got, expected)


def test_vectorized_outputs_equal_python_controls_sample_loop(loops):
    from bbtool.sim.fused import simulate_fused

    nominal, _, _, loop = loops
    system = fuse(loop)
    x0 = initial_state(loop, nominal, (0.85, 0.0, 0.05, 0.0), (0.8, 0.0, 0.02, 0.0))
    T = np.linspace(0.0, 8.0, 161)
    options = dict(params={"m": 0.115}, evaluation_times=T, solve_ivp_method="RK45",
                   solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10})  # fmt: skip
    ours = simulate_fused(system, T, 0, x0, **options)
    theirs = ct.input_output_response(system, T, 0, x0, **options)
    for name in ("t", "x", "y", "u"):
        assert np.array_equal(getattr(ours, name), getattr(theirs, name)), name
    for name in ("output_labels", "state_labels", "input_labels", "sysname", "title",
                 "params", "success"):  # fmt: skip
        assert getattr(ours, name) == getattr(theirs, name), name
    # a system that is not fused goes to python-control unchanged
    plain = simulate_fused(loop, T, 0, x0, **options)
    assert np.max(np.abs(plain.outputs - ours.outputs)) <= 1e-9
    # the system's own parameters, changed after fusing, reach the states and the outputs
    short = dict(options, params=None, evaluation_times=T[:41])
    before = simulate_fused(system, T[:41], 0, x0, **short)
    system.params["J"] = 0.012
    ours, theirs = (f(system, T[:41], 0, x0, **short)
                    for f in (simulate_fused, ct.input_output_response))  # fmt: skip
    assert np.array_equal(ours.x, theirs.x) and np.array_equal(ours.y, theirs.y)
    assert np.abs(ours.x - before.x).max() > 1e-6  # the change mattered


def test_sample_outputs_without_kernels_loop_over_the_samples(rng):
    loop = _generic_loop()
    plan = fuse(loop).plan
    t = np.sort(rng.uniform(0.0, 5.0, 7))
    x, u = rng.normal(0.0, 1.0, (3, 7)), rng.normal(0.0, 1.0, (1, 7))
    y = plan.sample_outputs(t, x, u, dict(loop.params))
    for n in range(7):
        assert np.array_equal(y[:, n], loop.output(t[n], x[:, n], u[:, n]))


def test_a_kernel_that_misbehaves_falls_back_to_the_blocks_functions(loops, rng):
    nominal, _, loop, _ = loops
    system = fuse(loop)
    controller = next(b for b in loop.syslist if b.name == "controller")
    good = controller.kernel
    try:
        controller.kernel = lambda params, tables: (lambda t, x, u: (1.0, 2.0), None)  # 2 outputs
        bad = fuse(loop)
        t, x = 3.0, nominal.state(3.0) + rng.normal(0.0, 0.05, 4)
        assert np.array_equal(bad.dynamics(t, x, []), loop.dynamics(t, x, []))
        controller.kernel = lambda params, tables: None  # no kernel for these parameters
        assert np.array_equal(fuse(loop).output(t, x, []), loop.output(t, x, []))
    finally:
        controller.kernel = good
    assert system.plan._kernel_ready


def test_schedule_at_is_the_scalar_evaluation_bit_for_bit(loops, rng):
    from types import SimpleNamespace

    from bbtool.base.schedule import Schedule
    from bbtool.paper.ltv import linearization_schedule

    nominal, feedback, _, _ = loops
    # a table with inner edges, a rest before and a periodic continuation after t_f
    window = SimpleNamespace(t_i=1.0, t_f=3.0, breakpoints=(1.7, 2.2), rest_before=True,
                             rest_after=False, period=0.8)  # fmt: skip
    periodic = Schedule.build(
        lambda t: np.stack([np.sin(3.0 * t), t * np.cos(t), (t - 1.0) ** 3], axis=1), window
    )
    tables = (nominal.schedule, feedback.schedule, linearization_schedule(nominal), periodic)
    t = np.concatenate([rng.uniform(-1.0, 9.0, 400), [0.0, 1.0, 1.7, 2.2, 3.0, 3.8, 9.0]])
    for table in tables:
        columns = table.at(t)
        assert columns.shape == (table.size, t.size)
        for n, tn in enumerate(t.tolist()):
            assert np.array_equal(columns[:, n], table(tn))
            assert table.at(tn) == table(tn).tolist()
        assert np.allclose(columns, table.values(t).T, rtol=1e-12, atol=1e-14)


def test_divergence_event_margin_on_floats(rng):
    from bbtool.sim.divergence import DivergenceCriterion, DivergenceEvent

    criterion = DivergenceCriterion(beam_length=1.0)
    event = DivergenceEvent(criterion)
    for _ in range(50):
        x = rng.normal(0.0, [0.4, 1.0, 0.6, 1.0, 0.1, 0.1, 0.1, 0.1])
        if criterion.inside(x):
            assert event(1.0, x) == float(criterion.margin(x))
    assert event.time is None
    assert event(2.0, np.array([0.2, 0.0, 1.6, 0.0])) == -1.0  # |theta| > pi/2
    assert event(1.5, np.array([np.nan, 0.0, 0.0, 0.0])) == -1.0
    assert event.time == 1.5 and "non-finite" in event.reason()


def test_inputs_are_joined_as_python_control_joins_them():
    """A rig loop with noise and a disturbance as input arrays on their own grid: the fused
    run's states, inputs and outputs are python-control's, bit for bit (its interpolation
    of the inputs at every right-hand side, done without numpy)."""
    from bbtool.design.observer import ObserverGains
    from bbtool.loops.rig import Rig, exogenous_inputs, rig_loop
    from bbtool.paper.planning import NominalTrajectory
    from bbtool.sim.fused import simulate_fused

    nominal = NominalTrajectory()
    rig = Rig(noise_std=1e-3, noise_dt=0.02, tau_dist=0.05, tau_dist_time=2.0, seed=3)
    system = fuse(rig_loop(nominal, rig, "output", StateFeedback(nominal), ObserverGains(nominal)))
    times, U = exogenous_inputs(rig, 4.0)
    x0 = np.concatenate([[0.85, 0.0, 0.05, 0.0], np.zeros(4)])
    options = dict(evaluation_times=np.linspace(0.0, 4.0, 57), solve_ivp_method="RK45",
                   solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10})  # fmt: skip
    ours = simulate_fused(system, times, U, x0, **options)
    theirs = ct.input_output_response(system, times, U, x0, **options)
    for name in ("t", "x", "y", "u"):
        assert np.array_equal(getattr(ours, name), getattr(theirs, name)), name
    assert np.ptp(ours.u[0]) > 1e-3 and ours.u[1, -1] == 0.05  # the inputs did vary
