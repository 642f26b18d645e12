"""Tests of the general LTV Silverman-Meadows machinery (bbtool.paper.silverman).

Every expected value is derived by hand in the test's docstring or computed independently
(python-control for constant systems, sympy for the derivative propagation).
"""

from __future__ import annotations

import dataclasses
import functools

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbtool.base.errors import ParameterError
from bbtool.paper.silverman import (
    LTVModel,
    SympyLTV,
    controllability_columns,
    controllability_matrix,
    controllability_report,
    default_rtol,
    frozen_kalman_matrix,
    frozen_observability_matrix,
    ltv_from_sympy,
    observability_matrix,
    observability_report,
    observability_rows,
    rank_report,
)

sympy = pytest.importorskip("sympy", reason="needs the 'test' extra")

J = np.array([[0.0, -1.0], [1.0, 0.0]])  # generator of rotations: P(t) = exp(J t)


def constant_stack(M, levels: int, N: int | None = None) -> np.ndarray:
    """Derivative stack [M, 0, ..., 0] of a constant matrix or vector."""
    M = np.asarray(M, dtype=float)
    shape = M.shape if N is None else (N,) + M.shape
    out = np.zeros((levels,) + shape)
    out[0] = M
    return out


def rotating_b_stack(t: np.ndarray) -> np.ndarray:
    """[(cos t, sin t), (-sin t, cos t)]: b = P(t) e_1 and b'."""
    b = np.stack([np.cos(t), np.sin(t)], axis=-1)
    return np.stack([b, b @ J.T])


class RotatingFrame:
    """z' = e_1 u, y = z_1 written in x = P(t) z, P the rotation by angle t (hand-written
    LTVModel, no sympy): A = P' P^{-1} = J, b = P e_1 = (cos t, sin t), c = e_1^T P^T."""

    n = 2

    def A_derivatives(self, t, order):
        t = np.asarray(t, dtype=float)
        return constant_stack(J, order + 1, None if t.ndim == 0 else t.size)

    def b_derivatives(self, t, order):
        t = np.asarray(t, dtype=float)
        levels = [
            np.stack([np.cos(t + j * np.pi / 2), np.sin(t + j * np.pi / 2)], axis=-1)
            for j in range(order + 1)
        ]
        return np.stack(levels)

    c_derivatives = b_derivatives


# -- the two classical counterexamples --------------------------------------------------------
def test_controllable_although_every_frozen_pair_is_not():
    """A = 0, b = (1, t): [b, A b] = [b, 0] has rank 1 at every t, but p_1 = A b - b' =
    -(0, 1), so Q_c = [[1, 0], [t, -1]] with det Q_c = -1 at every t."""
    t = np.linspace(-2.0, 2.0, 9)
    A_d = np.zeros((1, t.size, 2, 2))
    b_d = np.zeros((2, t.size, 2))
    b_d[0, :, 0], b_d[0, :, 1], b_d[1, :, 1] = 1.0, t, 1.0

    frozen = frozen_kalman_matrix(A_d[0], b_d[0])
    np.testing.assert_array_equal(frozen[:, :, 1], 0.0)
    frozen_report = rank_report(frozen)
    np.testing.assert_array_equal(frozen_report.rank, 1)
    np.testing.assert_array_equal(frozen_report.det, 0.0)
    assert not frozen_report.uniformly_full_rank(1e-6)

    Q = controllability_matrix(A_d, b_d)
    assert Q.shape == (t.size, 2, 2)
    np.testing.assert_array_equal(Q[:, :, 0], b_d[0])
    np.testing.assert_array_equal(Q[:, :, 1], np.broadcast_to([0.0, -1.0], (t.size, 2)))
    report = rank_report(Q)
    np.testing.assert_array_equal(report.det, -1.0)
    np.testing.assert_array_equal(report.rank, 2)
    assert report.min_rank == 2 and report.full_rank.all()
    assert report.uniformly_full_rank(1e-3)


def test_frozen_controllable_everywhere_yet_not_controllable():
    """z' = e_1 u in x = P(t) z (P = rotation by t): A = P' P^{-1} = J, b = (cos t, sin t).
    Frozen: [b, J b] is the rotation P(t), det 1.  Silverman-Meadows: p_1 = J b - b' = 0
    (z_2 is never reached), rank 1."""
    t = np.linspace(0.0, 2.0 * np.pi, 13)
    P = np.stack(
        [np.stack([np.cos(t), -np.sin(t)], -1), np.stack([np.sin(t), np.cos(t)], -1)], axis=-2
    )
    P_dot = np.stack(
        [np.stack([-np.sin(t), -np.cos(t)], -1), np.stack([np.cos(t), -np.sin(t)], -1)], axis=-2
    )
    np.testing.assert_allclose(P_dot, J @ P, atol=1e-15)  # the example: P' = J P

    A_d = constant_stack(J, 1, t.size)
    b_d = rotating_b_stack(t)
    frozen = rank_report(frozen_kalman_matrix(A_d[0], b_d[0]))
    np.testing.assert_allclose(frozen.det, 1.0, rtol=1e-15)
    np.testing.assert_allclose(frozen.cond, 1.0, rtol=1e-12)
    assert frozen.uniformly_full_rank(0.5)

    Q = controllability_matrix(A_d, b_d)
    np.testing.assert_array_equal(Q[:, :, 1], 0.0)
    report = rank_report(Q)
    np.testing.assert_array_equal(report.rank, 1)
    np.testing.assert_array_equal(report.det, 0.0)
    assert not report.full_rank.any()
    assert not report.uniformly_full_rank(0.0)


def test_dual_rotating_frame_is_unobservable_and_the_adjoint_reading_matters():
    """z' = 0, y = z_1 in x = P(t) z: A = J, c = e_1^T P(t)^T = (cos t, sin t).
    Frozen [c; c J] = [[cos, sin], [sin, -cos]], det -1.  Silverman-Meadows
    o_1 = c J + c' = (sin, -cos) + (-sin, cos) = 0: rank 1 (z_2 is invisible).  Reading
    section 4.2's (A - d/dt)^T literally as A^T - d/dt would give o_1 = c J - c' =
    2 (sin, -cos) and a full rank, wrongly."""
    t = np.linspace(0.0, 2.0 * np.pi, 13)
    A_d = constant_stack(J, 1, t.size)
    c_d = rotating_b_stack(t)
    frozen = rank_report(frozen_observability_matrix(A_d[0], c_d[0]))
    np.testing.assert_allclose(frozen.det, -1.0, rtol=1e-15)
    assert frozen.full_rank.all()

    O = observability_matrix(A_d, c_d)
    np.testing.assert_array_equal(O[:, 0, :], c_d[0])
    np.testing.assert_array_equal(O[:, 1, :], 0.0)
    report = rank_report(O)
    np.testing.assert_array_equal(report.rank, 1)
    assert not report.uniformly_full_rank(0.0)

    literal = np.swapaxes(controllability_matrix(np.swapaxes(A_d, -1, -2), c_d), -1, -2)
    np.testing.assert_allclose(literal[:, 1, :], 2.0 * c_d[0] @ J, atol=1e-15)
    assert rank_report(literal).full_rank.all()


def test_observability_sign_for_a_time_varying_output():
    """A = 0, c = (1, t): o_1 = c' = (0, 1), det Q_o = +1 (the literal A^T - d/dt reading
    would give det -1)."""
    t = np.linspace(-1.0, 3.0, 5)
    c_d = np.zeros((2, t.size, 2))
    c_d[0, :, 0], c_d[0, :, 1], c_d[1, :, 1] = 1.0, t, 1.0
    O = observability_matrix(np.zeros((1, t.size, 2, 2)), c_d)
    np.testing.assert_array_equal(O[:, 1, :], np.broadcast_to([0.0, 1.0], (t.size, 2)))
    np.testing.assert_array_equal(rank_report(O).det, 1.0)


# -- meaning of the rows and columns along solutions ------------------------------------------
def _shear_stacks(t):
    """A(t) = [[0, t], [0, 0]] with A' = [[0, 1], [0, 0]]."""
    A_d = np.zeros((2, t.size, 2, 2))
    A_d[0, :, 0, 1], A_d[1, :, 0, 1] = t, 1.0
    return A_d


def test_output_derivatives_are_rows_times_state():
    """x' = [[0, t], [0, 0]] x solves to x_1 = x_1(0) + t^2/2 x_2(0), x_2 = x_2(0).  With
    y = x_1 + t x_2 = x_1(0) + (t^2/2 + t) x_2(0): y' = (t + 1) x_2(0), y'' = x_2(0).
    By hand o_0 = (1, t), o_1 = o_0 A + o_0' = (0, t + 1), o_2 = (0, 1), and
    y^(k) = o_k x."""
    t = np.linspace(-1.0, 2.0, 7)
    A_d = _shear_stacks(t)
    c_d = np.zeros((3, t.size, 2))
    c_d[0, :, 0], c_d[0, :, 1], c_d[1, :, 1] = 1.0, t, 1.0
    rows = observability_rows(A_d, c_d, count=3)
    assert rows.shape == (1, t.size, 3, 2)
    expected = np.zeros((t.size, 3, 2))
    expected[:, 0, 0], expected[:, 0, 1], expected[:, 1, 1], expected[:, 2, 1] = 1, t, t + 1, 1
    np.testing.assert_array_equal(rows[0], expected)

    x0 = np.array([0.7, -1.3])
    x = np.stack([x0[0] + t**2 / 2 * x0[1], np.full_like(t, x0[1])], axis=-1)
    y_derivatives = np.stack(
        [x0[0] + (t**2 / 2 + t) * x0[1], (t + 1) * x0[1], np.full_like(t, x0[1])], axis=-1
    )
    np.testing.assert_allclose(np.einsum("nkj,nj->nk", rows[0], x), y_derivatives, rtol=1e-14)


def test_columns_are_derivatives_of_the_input_kernel():
    """Same A, b = (0, 1).  Transition matrix Phi(t, s) = [[1, (t^2 - s^2)/2], [0, 1]], so
    Phi(t0, t) b(t) = ((t0^2 - t^2)/2, 1) with derivatives (-t, 0) and (-1, 0).  By hand
    p_1 = A b - b' = (t, 0), p_2 = A p_1 - p_1' = (-1, 0), and indeed
    d^k/dt^k [Phi(t0, t) b] = (-1)^k Phi(t0, t) p_k.  det Q_c = -t vanishes at t = 0."""
    t = np.linspace(-1.0, 1.0, 9)  # contains t = 0
    t0 = 0.4
    A_d = _shear_stacks(t)
    b_d = constant_stack([0.0, 1.0], 3, t.size)
    p = controllability_columns(A_d, b_d, count=3)[0]
    Phi = np.zeros((t.size, 2, 2))
    Phi[:, 0, 0], Phi[:, 1, 1], Phi[:, 0, 1] = 1.0, 1.0, (t0**2 - t**2) / 2
    kernel_derivatives = [
        np.stack([(t0**2 - t**2) / 2, np.ones_like(t)], -1),
        np.stack([-t, np.zeros_like(t)], -1),
        np.stack([-np.ones_like(t), np.zeros_like(t)], -1),
    ]
    for k in range(3):
        np.testing.assert_allclose(
            (-1) ** k * np.einsum("nij,nj->ni", Phi, p[:, :, k]),
            kernel_derivatives[k],
            rtol=1e-14,
            atol=1e-15,
        )

    report = rank_report(controllability_matrix(A_d, b_d))
    np.testing.assert_allclose(report.det, -t, atol=1e-15)
    np.testing.assert_array_equal(report.rank, np.where(t == 0.0, 1, 2))
    assert report.min_rank == 1 and not report.uniformly_full_rank(1e-9)
    away = rank_report(controllability_matrix(A_d[:, t >= 0.5], b_d[:, t >= 0.5]))
    assert away.uniformly_full_rank(0.1)


# -- constant systems reduce to Kalman --------------------------------------------------------
def test_time_invariant_system_reduces_to_kalman_matrices():
    """For constant A, b, c every derivative vanishes: p_k = A^k b, o_k = c A^k."""
    rng = np.random.default_rng(1967)
    n, N = 4, 3
    A, b, c = rng.normal(size=(n, n)), rng.normal(size=n), rng.normal(size=n)
    Q_c = controllability_matrix(constant_stack(A, n - 1, N), constant_stack(b, n, N))
    Q_o = observability_matrix(constant_stack(A, n - 1, N), constant_stack(c, n, N))
    np.testing.assert_allclose(Q_c, np.broadcast_to(ct.ctrb(A, b), (N, n, n)), rtol=1e-13)
    np.testing.assert_allclose(Q_o, np.broadcast_to(ct.obsv(A, c), (N, n, n)), rtol=1e-13)
    # single time (no N axis) and the frozen matrices
    single = controllability_matrix(constant_stack(A, n - 1), constant_stack(b, n))
    assert single.shape == (n, n)
    np.testing.assert_allclose(single, ct.ctrb(A, b), rtol=1e-13)
    np.testing.assert_allclose(frozen_kalman_matrix(A, b), ct.ctrb(A, b), rtol=1e-13)
    np.testing.assert_allclose(frozen_observability_matrix(A, c), ct.obsv(A, c), rtol=1e-13)
    assert rank_report(single).full_rank and rank_report(single).rank.shape == ()


# -- derivative propagation against sympy -----------------------------------------------------
T = sympy.Symbol("t")
A_SYM = sympy.Matrix(
    [
        [sympy.sin(T), T**2, 1],
        [0, sympy.cos(2 * T), T**3 - T],
        [sympy.exp(T / 3), 2, T * sympy.sin(T)],
    ]
)
B_SYM = sympy.Matrix([T**2 + 1, sympy.sin(T), sympy.cos(T) ** 2])
C_SYM = sympy.Matrix([[sympy.cos(T), T, 1 - T**2]])
TIMES = np.array([0.0, 0.3, 0.9, 1.5])


def _symbolic_reference(vectors, times, derivatives):
    """out[j, :, :, k] = j-th derivative of the column vectors[k], shape (D+1, N, n, count)."""
    out = np.empty((derivatives + 1, times.size, vectors[0].shape[0], len(vectors)))
    for j in range(derivatives + 1):
        for k, v in enumerate(vectors):
            f = sympy.lambdify(T, list(v.diff(T, j) if j else v), modules="numpy")
            out[j, ..., k] = np.stack(
                [np.broadcast_to(np.asarray(e, dtype=float), times.shape) for e in f(times)], -1
            ).reshape(times.shape + (v.shape[0],))
    return out


def test_column_derivatives_match_sympy():
    """(A - d/dt)^k b and its first two derivatives, differentiated symbolically."""
    columns = [B_SYM]
    for _ in range(2):
        columns.append(A_SYM * columns[-1] - columns[-1].diff(T))
    expected = _symbolic_reference(columns, TIMES, 2)

    model = SympyLTV(A_SYM, B_SYM, C_SYM, T)
    got = controllability_columns(
        model.A_derivatives(TIMES, 3), model.b_derivatives(TIMES, 4), derivatives=2
    )
    assert got.shape == (3, TIMES.size, 3, 3)
    scale = np.abs(expected).max()
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 * scale)
    # extra derivative levels are ignored
    more = controllability_columns(
        model.A_derivatives(TIMES, 5), model.b_derivatives(TIMES, 6), derivatives=2
    )
    np.testing.assert_array_equal(more, got)


def test_row_derivatives_match_sympy():
    """o_{k+1} = o_k A + o_k' and its first two derivatives, differentiated symbolically."""
    rows = [C_SYM.T]
    for _ in range(2):
        rows.append((rows[-1].T * A_SYM + rows[-1].T.diff(T)).T)
    expected = np.swapaxes(_symbolic_reference(rows, TIMES, 2), -1, -2)

    model = ltv_from_sympy(A_SYM, B_SYM, C_SYM, T)
    got = observability_rows(
        model.A_derivatives(TIMES, 3), model.c_derivatives(TIMES, 4), derivatives=2
    )
    assert got.shape == (3, TIMES.size, 3, 3)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test_single_time_input_matches_the_batched_result():
    model = SympyLTV(A_SYM, B_SYM, C_SYM, T)
    batched = controllability_columns(
        model.A_derivatives(TIMES, 2), model.b_derivatives(TIMES, 3), derivatives=1
    )
    single = controllability_columns(
        model.A_derivatives(0.9, 2), model.b_derivatives(0.9, 3), derivatives=1
    )
    assert single.shape == (2, 3, 3)
    np.testing.assert_allclose(single, batched[:, 2], rtol=1e-15)


# -- SympyLTV and the model-level reports -----------------------------------------------------
def test_sympy_model_broadcasts_constant_entries():
    model = SympyLTV(sympy.Matrix([[0, 1], [-2, T]]), [0, 3], sympy.zeros(1, 2), T)
    t = np.linspace(0.0, 1.0, 4)
    A_d = model.A_derivatives(t, 2)
    assert A_d.shape == (3, 4, 2, 2)
    np.testing.assert_array_equal(A_d[0, :, 1, 0], -2.0)
    np.testing.assert_array_equal(A_d[0, :, 1, 1], t)
    np.testing.assert_array_equal(A_d[1, :, 1, 1], 1.0)
    np.testing.assert_array_equal(A_d[2], 0.0)
    np.testing.assert_array_equal(
        model.b_derivatives(t, 1), np.stack([np.tile([0.0, 3.0], (4, 1)), np.zeros((4, 2))])
    )
    np.testing.assert_array_equal(model.c_derivatives(t, 0), 0.0)
    assert model.A_derivatives(0.5, 1).shape == (2, 2, 2)
    assert model.b_derivatives(0.5, 1).shape == (2, 2)
    assert isinstance(model, LTVModel)


def test_reports_work_for_any_ltv_model():
    """The hand-written RotatingFrame (no sympy) is neither controllable nor observable."""
    model = RotatingFrame()
    assert isinstance(model, LTVModel)
    t = np.linspace(0.0, 3.0, 7)
    Q_c, rep_c = controllability_report(model, t)
    Q_o, rep_o = observability_report(model, t)
    assert Q_c.shape == Q_o.shape == (7, 2, 2)
    np.testing.assert_allclose(Q_c[:, :, 1], 0.0, atol=1e-15)
    np.testing.assert_array_equal(rep_c.rank, 1)
    np.testing.assert_array_equal(rep_o.rank, 1)
    single = controllability_report(model, 0.5)
    assert single.matrix.shape == (2, 2) and single.report.rank == 1


def test_cancellation_noise_is_not_equilibrated_into_a_full_rank():
    """The rotating frame in skewed, badly scaled coordinates x = S Q P(t) z: p_1 is zero
    analytically but rounding noise numerically.  The propagated term magnitudes keep the
    equilibration from inflating it, so the rank stays 1."""
    S = sympy.diag(sympy.Float(1e-3), sympy.Float(1e4))
    Q = sympy.Matrix([[0.6, -0.8], [0.8, 0.6]])
    P = sympy.Matrix([[sympy.cos(T), -sympy.sin(T)], [sympy.sin(T), sympy.cos(T)]])
    A = S * Q * sympy.Matrix(J.tolist()) * Q.T * S.inv()
    b = S * Q * P[:, 0]
    c = P[:, 0].T * Q.T * S.inv()
    model = SympyLTV(A, b, c, T)
    t = np.linspace(0.1, 6.0, 25)
    Q_c, rep_c = controllability_report(model, t)
    assert np.abs(Q_c[:, :, 1]).max() < 1e-9 * np.abs(Q_c[:, :, 0]).max()
    np.testing.assert_array_equal(rep_c.rank, 1)
    np.testing.assert_array_equal(observability_report(model, t).report.rank, 1)


# -- rank_report -------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _well_conditioned_stack():
    model = SympyLTV(A_SYM, B_SYM, C_SYM, T)
    return controllability_report(model, np.linspace(0.2, 1.4, 7))


def test_rank_report_is_invariant_under_units():
    """x = T_s z turns Q_c into T_s^{-1} Q_c (state units scale the rows); a new time unit
    scales column k by alpha^k.  Neither may change rank, cond, sigma or the verdict.
    Without scaling the condition number does change (the test can fail)."""
    Q_x, rep_x = _well_conditioned_stack()
    T_s = np.diag([1e-3, -1.0, 1e4])  # includes a sign flip
    alpha = 1e-3
    D_t = np.diag(alpha ** np.arange(3))

    # the state transform is applied to the system and the columns recomputed
    T_sym = sympy.Matrix(T_s.tolist())
    transformed = SympyLTV(T_sym.inv() * A_SYM * T_sym, T_sym.inv() * B_SYM, None, T)
    Q_z, rep_z = controllability_report(transformed, np.linspace(0.2, 1.4, 7))
    np.testing.assert_allclose(Q_z, np.linalg.inv(T_s) @ Q_x, rtol=1e-12)

    np.testing.assert_array_equal(rep_z.rank, rep_x.rank)
    np.testing.assert_allclose(rep_z.cond, rep_x.cond, rtol=1e-9)
    np.testing.assert_allclose(rep_z.sigma_min, rep_x.sigma_min, rtol=1e-9)
    assert rep_z.margin == pytest.approx(rep_x.margin, rel=1e-9)

    # the plain (reference-free) report of the matrix, with the time unit changed as well
    base, rescaled = rank_report(Q_x), rank_report(Q_z @ D_t)
    np.testing.assert_array_equal(rescaled.rank, base.rank)
    np.testing.assert_allclose(rescaled.cond, base.cond, rtol=1e-9)
    np.testing.assert_allclose(rescaled.sigma_min, base.sigma_min, rtol=1e-9)
    assert rescaled.margin == pytest.approx(base.margin, rel=1e-9)
    for threshold in (1e-4, base.margin / 2, base.margin * 2):
        assert rescaled.uniformly_full_rank(threshold) == base.uniformly_full_rank(threshold)
    assert base.uniformly_full_rank(base.margin / 2) and not base.uniformly_full_rank(
        base.margin * 2
    )
    # pointwise scaling is unit-invariant as well
    np.testing.assert_allclose(
        rank_report(Q_z @ D_t, scaling="pointwise").cond,
        rank_report(Q_x, scaling="pointwise").cond,
        rtol=1e-9,
    )
    # raw singular values are not
    raw_x = rank_report(Q_x, scaling="none")
    raw_z = rank_report(Q_z @ D_t, scaling="none")
    assert raw_z.max_cond > 1e3 * raw_x.max_cond


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.integers(-8, 8), min_size=3, max_size=3),
    st.lists(st.integers(-8, 8), min_size=3, max_size=3),
    st.lists(st.sampled_from([-1.0, 1.0]), min_size=3, max_size=3),
)
def test_grid_scaling_removes_any_diagonal_scaling(row_exp, col_exp, signs):
    Q, _ = _well_conditioned_stack()
    base = rank_report(Q)
    D_r = np.diag(np.array(signs) * 10.0 ** np.array(row_exp, dtype=float))
    D_c = np.diag(10.0 ** np.array(col_exp, dtype=float))
    scaled = rank_report(D_r @ Q @ D_c)
    np.testing.assert_array_equal(scaled.rank, base.rank)
    np.testing.assert_allclose(scaled.cond, base.cond, rtol=1e-9)
    np.testing.assert_allclose(scaled.sigma_max, base.sigma_max, rtol=1e-9)


def test_rank_detection_of_a_deficient_stack():
    """M(t) = U_t diag(1, 0.5, s_t) V_t^T: s_t = 0 -> rank 2; 1e-10 is above the default
    tolerance 100 * 3 * eps ~ 6.7e-14 (rank 3); 1e-15 is below it (rank 2)."""
    rng = np.random.default_rng(7)
    third = [0.0, 0.0, 0.0, 1e-10, 1e-15, 0.0]
    M = []
    for s in third:
        U, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        V, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        M.append(U @ np.diag([1.0, 0.5, s]) @ V.T)
    M = np.array(M)
    for scaling in ("grid", "pointwise", "none"):
        report = rank_report(M, scaling=scaling)
        np.testing.assert_array_equal(report.rank, [2, 2, 2, 3, 2, 2])
        assert report.min_rank == 2
        np.testing.assert_array_equal(report.full_rank, [False, False, False, True, False, False])
        assert not report.uniformly_full_rank(0.0)
    raw = rank_report(M, scaling="none")
    np.testing.assert_allclose(raw.sigma_max, 1.0, rtol=1e-13)
    assert raw.sigma_min[3] == pytest.approx(1e-10, rel=1e-4)
    assert raw.cond[3] == pytest.approx(1e10, rel=1e-4)
    assert default_rtol(3) == pytest.approx(300 * np.finfo(float).eps)
    # a looser tolerance demotes the 1e-10 singular value too
    np.testing.assert_array_equal(rank_report(M, rtol=1e-8).rank, 2)


def test_grid_scaling_keeps_non_uniformity_that_pointwise_scaling_hides():
    """M(t) = diag(1, t): full rank for t > 0 but not uniformly as t -> 0.  Pointwise
    equilibration makes every M(t) the identity; one scaling for the grid does not."""
    t = np.logspace(-8, 0, 9)
    M = np.zeros((t.size, 2, 2))
    M[:, 0, 0], M[:, 1, 1] = 1.0, t
    pointwise = rank_report(M, scaling="pointwise")
    np.testing.assert_allclose(pointwise.cond, 1.0, rtol=1e-12)
    assert pointwise.uniformly_full_rank(0.5)
    grid = rank_report(M)
    assert grid.full_rank.all()
    # by hand: the grid scaling maps diag(1, rms(t)) to I, so M~ = diag(1, t / rms(t)) and
    # margin = (1e-8 / rms) / max(1, 1 / rms) = 1e-8 since rms(t) < 1
    assert grid.margin == pytest.approx(1e-8, rel=1e-12)
    assert grid.margin < 1e-7 and not grid.uniformly_full_rank(1e-6)
    assert grid.worst_index == (0,)


def test_reference_magnitudes_stop_noise_from_being_equilibrated():
    """Column 2 is rounding noise (1e-17) left by a cancellation of O(1) terms.  Without a
    reference, equilibration scales it up to size 1 and the rank looks full; with the
    term magnitudes as reference the rank is 1."""
    t = np.linspace(0.0, 1.0, 5)
    rng = np.random.default_rng(3)
    M = np.zeros((t.size, 2, 2))
    M[:, :, 0] = np.stack([np.cos(t), np.sin(t)], -1)
    M[:, :, 1] = 1e-17 * rng.normal(size=(t.size, 2))
    reference = np.abs(M)
    reference[:, :, 1] = 1.0
    np.testing.assert_array_equal(rank_report(M).rank, 2)
    informed = rank_report(M, reference=reference)
    np.testing.assert_array_equal(informed.rank, 1)
    assert np.all(informed.rank_tol >= informed.rtol * informed.sigma_max)
    # a matrix that is nothing but cancellation noise has numerical rank 0, although its
    # own singular values are all "large" relative to its own sigma_max
    noise = 1e-17 * rng.normal(size=(t.size, 2, 2))
    np.testing.assert_array_equal(rank_report(noise).rank, 2)
    np.testing.assert_array_equal(rank_report(noise, reference=np.ones_like(noise)).rank, 0)


def test_rank_report_is_frozen_and_read_only():
    report = rank_report(np.eye(2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        report.rank = 1
    with pytest.raises(ValueError):
        report.sigma_min[...] = 0.0
    assert report.rank == 2 and report.det == 1.0 and report.cond == 1.0


# -- error messages ----------------------------------------------------------------------------
def test_bad_shapes_are_reported():
    ok_A, ok_b = np.zeros((2, 5, 3, 3)), np.zeros((3, 5, 3))
    with pytest.raises(
        ParameterError, match=r"A_d must have shape \(K\+1, N, n, n\).*\(2, 5, 3, 2\)"
    ):
        controllability_matrix(np.zeros((2, 5, 3, 2)), ok_b)
    with pytest.raises(
        ParameterError, match=r"b_d must have shape \(L\+1, N, n\) = \(L\+1, 5, 3\)"
    ):
        controllability_matrix(ok_A, np.zeros((3, 5, 2)))
    with pytest.raises(ParameterError, match=r"b_d must have shape .* got shape \(3, 4, 3\)"):
        controllability_matrix(ok_A, np.zeros((3, 4, 3)))
    with pytest.raises(ParameterError, match=r"c_d must have shape \(L\+1, n\) = \(L\+1, 3\)"):
        observability_matrix(ok_A[:, 0], ok_b)
    with pytest.raises(ParameterError, match="must be a real array"):
        controllability_matrix(ok_A + 1j, ok_b)
    with pytest.raises(ParameterError, match=r"b must have shape \(3,\)"):
        frozen_kalman_matrix(np.eye(3), np.ones(2))
    with pytest.raises(ParameterError, match=r"M must be a stack of square matrices.*\(4, 2, 3\)"):
        rank_report(np.zeros((4, 2, 3)))


def test_too_few_derivatives_are_reported():
    A_d, b_d = np.zeros((3, 5, 4, 4)), np.zeros((2, 5, 4))
    with pytest.raises(
        ParameterError,
        match=r"count=4, derivatives=0 needs b and its derivatives up to b\^\(3\) .*"
        r"b_d.shape\[0\] >= 4; got b_d.shape\[0\] = 2",
    ):
        controllability_matrix(A_d, b_d)
    with pytest.raises(
        ParameterError,
        match=r"count=4, derivatives=2 needs A and its derivatives up to A\^\(4\) .*"
        r"A_d.shape\[0\] >= 5; got A_d.shape\[0\] = 3",
    ):
        controllability_columns(A_d, np.zeros((6, 5, 4)), derivatives=2)
    with pytest.raises(ParameterError, match=r"observability_rows .* up to c\^\(3\)"):
        observability_matrix(A_d, b_d)
    # exactly enough is fine: b up to b^(3), A up to A^(2)
    assert controllability_matrix(A_d, np.zeros((4, 5, 4))).shape == (5, 4, 4)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"count": 0}, "count must be an integer >= 1, got 0"),
        ({"count": 2.5}, "count must be an integer >= 1, got 2.5"),
        ({"derivatives": -1}, "derivatives must be an integer >= 0, got -1"),
        ({"derivatives": True}, "derivatives must be an integer >= 0, got True"),
    ],
)
def test_bad_counts_are_reported(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        controllability_columns(np.zeros((9, 2, 2)), np.zeros((9, 2)), **kwargs)


def test_bad_rank_report_arguments_are_reported():
    M = np.tile(np.eye(2), (4, 1, 1))
    bad = M.copy()
    bad[2, 0, 0] = np.nan
    with pytest.raises(ParameterError, match="M must have finite entries, .* at time index 2"):
        rank_report(bad)
    with pytest.raises(ParameterError, match=r"rtol must be a number in \[0, 1\), got 1.0"):
        rank_report(M, rtol=1.0)
    with pytest.raises(ParameterError, match="scaling must be one of grid, pointwise, none"):
        rank_report(M, scaling="columns")
    with pytest.raises(ParameterError, match=r"reference must have the shape of M, \(4, 2, 2\)"):
        rank_report(M, reference=np.ones((2, 2)))
    with pytest.raises(ParameterError, match="finite nonnegative"):
        rank_report(M, reference=-np.ones((4, 2, 2)))
    with pytest.raises(ParameterError, match=r"threshold must be a number in \[0, 1\)"):
        rank_report(M).uniformly_full_rank(2.0)
    assert issubclass(ParameterError, ValueError)


def test_bad_sympy_models_are_reported():
    a = sympy.Symbol("a")
    with pytest.raises(ParameterError, match=r"substitute numbers for the other symbols \(a\)"):
        SympyLTV(sympy.Matrix([[0, a], [0, T]]), [0, 1], None, T)
    with pytest.raises(ParameterError, match="vector of length n = 2"):
        SympyLTV(sympy.eye(2), [0, 1, 2], None, T)
    with pytest.raises(ParameterError, match="t must be a sympy Symbol"):
        SympyLTV(sympy.eye(2), [0, 1], None, "t")
    with pytest.raises(ParameterError, match="without an output row c"):
        SympyLTV(sympy.eye(2), [0, 1], None, T).c_derivatives(0.0, 1)
    with pytest.raises(ParameterError, match="scalar or a 1-d array"):
        SympyLTV(sympy.eye(2), [0, 1], None, T).A_derivatives(np.zeros((2, 2)), 0)
