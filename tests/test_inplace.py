"""The in-place batch right-hand side generated from a loop's kernels (bbtool.sim.inplace):
any arithmetic the kernels do, the members' own plants kept through compaction, and the
loops it refuses."""

import math

import control as ct
import numpy as np
import pytest

import bbtool as bb
from bbtool.paper.systems import KernelSystem
from bbtool.sim.fused import fuse, fused
from bbtool.sim.inplace import batch_rhs, in_place_rhs


class _Table:
    """A table of two columns, (cos t, 2 + t), read the way a kernel reads a Schedule."""

    def __call__(self, t):
        return np.array([math.cos(t), 2.0 + t])

    def at(self, t):
        return self(t).tolist()


def _toy_loop(table):
    """A damped pendulum x'' = -a sin x - b x' / (1 + x^2) + u, u = -(x - c) * 0.5 - (-x'),
    with a, c from the table: negation, division of rows, sin and cos of a row."""

    def plant_kernel(params, tables):
        (tab,) = tables
        damping = params["b"]

        def rate(t, x, u):
            a, c = tab.at(t)
            return (x[1], -a * np.sin(x[0]) - damping * x[1] / (1.0 + x[0] * x[0])
                    + u[0] + np.cos(x[0]) * c)  # fmt: skip

        return None, rate

    def law(t, x, u):
        return ((u[0] - 1.0) * -0.5 - (-u[1]),)

    def plant_update(t, x, u, params):
        return np.array(plant_kernel(params, (table,))[1](t, x, u))

    plant = KernelSystem(plant_update, lambda t, x, u, p: x, kernel=plant_kernel,
                         tables=(table,), feedthrough=False, inputs=["u"], outputs=["x", "v"],
                         states=["x", "v"], params={"b": 0.3}, name="plant")  # fmt: skip
    controller = KernelSystem(None, lambda t, x, u, p: np.array(law(t, x, u)),
                              kernel=lambda params, tables: (law, None), feedthrough=True,
                              inputs=["x", "v"], outputs=["u"], name="controller")  # fmt: skip
    return ct.interconnect([plant, controller], inplist=[], outlist=["x"], outputs=["x"])


def test_any_arithmetic_of_the_kernels_is_the_blocks_numpy_evaluation():
    loop = _toy_loop(_Table())
    plan = fused(loop).plan
    rng = np.random.default_rng(5)
    Y = rng.normal(0.0, 1.0, (2, 9))
    for params in ({"b": 0.3}, {"b": rng.uniform(0.1, 0.5, 9)}):  # one plant, one per member
        rhs = in_place_rhs(plan, params, 9)
        for t in (0.0, 0.7, 2.2):
            expected = np.empty_like(Y)
            for j in range(9):  # member by member, the blocks on floats (python-control's)
                p = {"b": float(np.broadcast_to(params["b"], 9)[j])}
                expected[:, j] = loop.dynamics(t, Y[:, j], [], params=p)
            got = rhs(t, Y, np.zeros((0, 9)), np.full_like(Y, np.nan))
            np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-13)
    assert "sin" not in rhs.source and "tan(" in rhs.source  # sin and cos from one tangent


def test_the_members_plants_follow_the_compaction():
    nominal = bb.NominalTrajectory()
    loop = bb.state_feedback_loop(nominal)
    plan = fused(loop).plan
    masses = np.array([0.10, 0.11, 0.12, 0.13])
    params = {**loop.params, "m": masses}
    Y = np.repeat(np.asarray(nominal.state(1.0))[:, None], 4, axis=1)
    Y[0] += np.array([0.01, -0.02, 0.03, 0.0])
    rhs = in_place_rhs(plan, params, 4)
    keep = np.array([True, False, True, False])
    whole = rhs(1.0, Y, np.zeros((0, 4)), np.empty_like(Y))
    rhs.select(keep)
    part = rhs(1.0, Y[:, keep], np.zeros((0, 2)), np.empty((4, 2)))
    assert np.array_equal(part, whole[:, keep])  # element by element: the same bits
    alone = in_place_rhs(plan, {**loop.params, "m": 0.12}, 1)
    expected = alone(1.0, Y[:, 2:3], np.zeros((0, 1)), np.empty((4, 1)))
    np.testing.assert_allclose(part[:, 1:2], expected, rtol=1e-15, atol=1e-15)


def test_kernels_that_are_not_arithmetic_or_blocks_without_kernels_are_refused():
    def plant_kernel(params, tables):
        return None, lambda t, x, u: (x[1], -math.sin(x[0]) + u[0])  # math: floats only

    plant = KernelSystem(lambda t, x, u, p: np.array([x[1], -math.sin(x[0]) + u[0]]),
                         lambda t, x, u, p: x, kernel=plant_kernel, feedthrough=False,
                         inputs=["u"], outputs=["x", "v"], states=["x", "v"], name="plant")
    gain = ct.nlsys(None, lambda t, x, u, p: -u[0:1], inputs=["x"], outputs=["u"], name="k")
    loop = ct.interconnect([plant, gain], inplist=[], outlist=["x"], outputs=["x"],
                           check_unused=False)
    plan = fuse(loop).plan
    assert in_place_rhs(plan, {}, 3) is None  # the gain has no kernel
    kernel_gain = KernelSystem(None, gain.outfcn, kernel=lambda p, t: (
        lambda t, x, u: (-u[0],), None), inputs=["x"], outputs=["u"], name="k")
    loop = ct.interconnect([plant, kernel_gain], inplist=[], outlist=["x"], outputs=["x"],
                           check_unused=False)
    assert in_place_rhs(fuse(loop).plan, {}, 3) is None  # math.sin of a traced row
    assert batch_rhs(fuse(loop).plan, {}) is None


@pytest.mark.parametrize("which", ["state", "output"])
def test_the_generated_code_reads_each_table_once_per_call(which):
    nominal = bb.NominalTrajectory()
    loop = (bb.state_feedback_loop if which == "state" else bb.output_feedback_loop)(nominal)
    source = in_place_rhs(fused(loop).plan, dict(loop.params), 2).source
    tables = 2 if which == "state" else 4  # nominal, k(t) (and the entries of A(t), H(t))
    assert source.count(".at(t)") == tables
    assert "agree" not in source and "plan" not in source  # nothing but the equations
