"""Silverman-Meadows controllability and observability of linear time-varying systems.

For ``x' = A(t) x + b(t) u``, ``y = c(t) x`` (single input, single output, state
dimension n) Silverman and Meadows [SM67]_ replace Kalman's ``[b, Ab, ..., A^{n-1} b]`` by
the columns and rows

    p_0 = b,  p_{k+1} = A p_k - p_k'         i.e.  p_k = (A - d/dt)^k b,
    o_0 = c,  o_{k+1} = o_k A + o_k'         (c and o_k are row vectors),

and test the rank of ``Q_c(t) = [p_0, ..., p_{n-1}]`` and ``Q_o(t) = [o_0; ...; o_{n-1}]``.
These are the matrices written in section 4.1 of the ball-and-beam paper,
``C = [b, (A - d/dt) b, ..., (A - d/dt)^3 b]``, and section 4.2,
``O = [c^T, (A - d/dt)^T c^T, ..., ((A - d/dt)^T)^3 c^T]^T`` (see
:func:`observability_rows` for how that transpose must be read).

Nothing here is specific to the ball and beam: the inputs are *derivative stacks*,

* ``A_d``: shape ``(K+1, N, n, n)`` holding ``[A(t), A'(t), ..., A^(K)(t)]`` at N times,
* ``b_d``, ``c_d``: shape ``(K+1, N, n)``,

or the same without the N axis for a single time (results then have no N axis either).
Column k needs ``b`` up to ``b^(k)`` and ``A`` up to ``A^(k-1)``; every returned
derivative of a column costs one more level of each.

Functions
---------
* :func:`controllability_columns`, :func:`controllability_matrix` -- ``p_k`` and
  ``Q_c``, with exact time derivatives of the columns (Leibniz rule), as needed by the
  time-varying Ackermann formula.
* :func:`observability_rows`, :func:`observability_matrix` -- ``o_k`` and ``Q_o``.
* :func:`frozen_kalman_matrix`, :func:`frozen_observability_matrix` -- the constant-matrix
  Kalman matrices of the frozen pairs ``(A(t), b(t))``, for contrast (neither necessary
  nor sufficient for time-varying controllability).
* :func:`rank_report` -> :class:`RankReport` -- rank, determinant, condition number and
  smallest singular value along a grid, after a unit-invariant (Curtis-Reid) scaling.
* :func:`uniform_rank` -> :class:`UniformRankVerdict` -- **the** verdict on uniform
  controllability / observability over a horizon: adaptive scan, every rank loss located
  to 1e-7 s, and a margin that depends on no grid, unit or horizon.
* :class:`SympyLTV` / :func:`ltv_from_sympy` -- derivative stacks of sympy matrices in t.
* :func:`controllability_report`, :func:`observability_report` -- both steps at once for any
  :class:`LTVModel`.

References
----------
.. [SM67] L. M. Silverman and H. E. Meadows, "Controllability and observability in
   time-variable linear systems", SIAM J. Control 5 (1967) 64-73.
.. [SA68] L. M. Silverman and B. D. O. Anderson, "Controllability, observability and
   stability of linear systems", SIAM J. Control 6 (1968) 121-130.
.. [CR72] A. R. Curtis and J. K. Reid, "On the automatic scaling of matrices for Gaussian
   elimination", J. Inst. Maths Applics 10 (1972) 118-124.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..base.errors import ParameterError
from ..base.validate import count

__all__ = [
    "controllability_columns",
    "controllability_matrix",
    "observability_rows",
    "observability_matrix",
    "frozen_kalman_matrix",
    "frozen_observability_matrix",
    "default_rtol",
    "RankReport",
    "rank_report",
    "LTVModel",
    "SympyLTV",
    "ltv_from_sympy",
    "SilvermanMeadowsResult",
    "controllability_report",
    "observability_report",
    "SCALINGS",
    "continuous_pieces",
    "UniformRankVerdict",
    "uniform_rank",
    "uniform_ranks",
    "verdict_curve",
]

#: Accepted values of the ``scaling`` argument of :func:`rank_report`.
SCALINGS = ("grid", "pointwise", "none")

#: Safety factor on ``n * eps`` in the default rank tolerance (see :func:`default_rtol`).
RTOL_SAFETY = 100.0


# -- input checking ------------------------------------------------------------------------
def _real_array(value, name: str) -> np.ndarray:
    if np.iscomplexobj(value):
        raise ParameterError(f"{name} must be a real array, got a complex array")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(
            f"{name} must be a real numeric array, got {type(value).__name__}"
        ) from None


def _check_stacks(A_d, v_d, v_name: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``A_d`` of shape (K+1, [N,] n, n) and ``v_d`` of shape (L+1, [N,] n)."""
    A_d = _real_array(A_d, "A_d")
    v_d = _real_array(v_d, f"{v_name}_d")
    if A_d.ndim not in (3, 4) or A_d.shape[-1] != A_d.shape[-2] or 0 in A_d.shape:
        raise ParameterError(
            "A_d must have shape (K+1, N, n, n) or, for a single time, (K+1, n, n): the "
            f"stack [A, A', ..., A^(K)] of a square matrix (K+1, N, n >= 1), got shape "
            f"{A_d.shape}"
        )
    n = A_d.shape[-1]
    batched = A_d.ndim == 4
    expected = "(L+1, N, n)" if batched else "(L+1, n)"
    batch = A_d.shape[1:-2]
    if v_d.ndim != A_d.ndim - 1 or v_d.shape[1:-1] != batch or v_d.shape[-1] != n:
        shape_text = f"(L+1, {batch[0]}, {n})" if batched else f"(L+1, {n})"
        raise ParameterError(
            f"{v_name}_d must have shape {expected} = {shape_text} to match A_d of shape "
            f"{A_d.shape} (the stack [{v_name}, {v_name}', ..., {v_name}^(L)] at the same "
            f"times), got shape {v_d.shape}"
        )
    if v_d.shape[0] == 0:
        raise ParameterError(
            f"{v_name}_d must hold at least {v_name} itself, got shape {v_d.shape}"
        )
    return A_d, v_d


def _needed_levels(A_d, v_d, v_name: str, count: int, derivatives: int, what: str) -> None:
    v_order = count - 1 + derivatives
    A_order = count - 2 + derivatives
    if v_d.shape[0] < v_order + 1:
        raise ParameterError(
            f"{what} with count={count}, derivatives={derivatives} needs {v_name} and its "
            f"derivatives up to {v_name}^({v_order}) (count - 1 + derivatives), i.e. "
            f"{v_name}_d.shape[0] >= {v_order + 1}; got {v_name}_d.shape[0] = {v_d.shape[0]}"
        )
    if A_d.shape[0] < A_order + 1:
        raise ParameterError(
            f"{what} with count={count}, derivatives={derivatives} needs A and its "
            f"derivatives up to A^({A_order}) (count - 2 + derivatives), i.e. "
            f"A_d.shape[0] >= {A_order + 1}; got A_d.shape[0] = {A_d.shape[0]}"
        )


# -- the recurrences -----------------------------------------------------------------------
def _matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", M, v)


def _propagate(
    A_d: np.ndarray, v_d: np.ndarray, count: int, derivatives: int, sign: float, magnitude: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """Columns ``w_{k+1} = A w_k + sign * w_k'`` with derivatives, as (D+1, ..., n, count).

    With ``magnitude`` also returns the entrywise bounds ``mu_k^(j) >= |w_k^(j)|`` obtained by
    running the same Leibniz recurrence on ``|A^(i)|`` and ``|v^(j)|`` with all signs ``+``.
    The rounding error of ``w_k^(j)`` is a modest multiple of ``eps * mu_k^(j)``, whatever
    cancellation happened, so ``mu`` says at which size a computed entry is mere noise.
    """
    top = count - 1 + derivatives
    W = [v_d[j] for j in range(top + 1)]
    absA = np.abs(A_d) if magnitude else None
    MU = [np.abs(v_d[j]) for j in range(top + 1)] if magnitude else None
    shape = (derivatives + 1,) + v_d.shape[1:] + (count,)
    out = np.empty(shape)
    out_mu = np.empty(shape) if magnitude else None
    for k in range(count):
        for j in range(derivatives + 1):
            out[j, ..., k] = W[j]
            if magnitude:
                out_mu[j, ..., k] = MU[j]
        if k == count - 1:
            break
        levels = len(W) - 1
        W_next = []
        MU_next = []
        for j in range(levels):
            acc = sign * W[j + 1]
            acc_mu = MU[j + 1].copy() if magnitude else None
            for i in range(j + 1):
                binom = math.comb(j, i)
                acc = acc + binom * _matvec(A_d[i], W[j - i])
                if magnitude:
                    acc_mu = acc_mu + binom * _matvec(absA[i], MU[j - i])
            W_next.append(acc)
            MU_next.append(acc_mu)
        W, MU = W_next, MU_next
    return out, out_mu


def _stack(A_d, v_d, kind: str, number, derivatives, magnitude):
    """Columns ``p_k`` (controllability) or rows ``o_k`` (observability), checked, with the
    magnitude bounds of :func:`_propagate` when ``magnitude``."""
    v_name, what = ("b", "controllability_columns") if kind == "controllability" else (
        "c", "observability_rows")
    A_d, v_d = _check_stacks(A_d, v_d, v_name)
    number = A_d.shape[-1] if number is None else count(number, "count", 1)
    derivatives = count(derivatives, "derivatives")
    _needed_levels(A_d, v_d, v_name, number, derivatives, what)
    if kind == "controllability":
        return _propagate(A_d, v_d, number, derivatives, -1.0, magnitude)
    # o_{k+1}^T = A^T o_k^T + (o_k^T)': the column recurrence on A^T with sign +.
    cols, mu = _propagate(np.swapaxes(A_d, -1, -2), v_d, number, derivatives, 1.0, magnitude)
    return np.swapaxes(cols, -1, -2), (None if mu is None else np.swapaxes(mu, -1, -2))


def controllability_columns(A_d, b_d, count: int | None = None, derivatives: int = 0) -> np.ndarray:
    """Silverman-Meadows columns ``p_k = (A - d/dt)^k b`` and their time derivatives.

    ``p_0 = b`` and ``p_{k+1} = A p_k - p_k'`` [SM67]_; the derivatives follow from the
    Leibniz rule

        p_{k+1}^(j) = sum_{i=0}^{j} C(j, i) A^(i) p_k^(j-i) - p_k^(j+1),

    so everything is computed from the supplied derivative stacks, exactly (no finite
    differences).  Along solutions of ``x' = A x + b u`` with transition matrix Phi, the
    columns are the derivatives ``d^k/dt^k [Phi(t0, t) b(t)] = (-1)^k Phi(t0, t) p_k(t)``
    of the input-to-state kernel, which is why their span decides controllability.

    Parameters
    ----------
    A_d : array_like, shape (K+1, N, n, n) or (K+1, n, n)
        ``[A, A', ..., A^(K)]`` at N times (or at one time).
    b_d : array_like, shape (L+1, N, n) or (L+1, n)
        ``[b, b', ..., b^(L)]`` at the same times.
    count : int, optional
        Number of columns ``p_0 .. p_{count-1}``; default n.
    derivatives : int, optional
        Highest derivative of the columns to return (default 0: the columns only).

    Returns
    -------
    ndarray, shape (derivatives+1, N, n, count) or (derivatives+1, n, count)
        ``out[j, ..., :, k] = p_k^(j)``; ``out[0]`` is ``[p_0, ..., p_{count-1}]``.

    Raises
    ------
    ParameterError
        Malformed stacks, or too few derivative levels: ``b`` is needed up to
        ``b^(count - 1 + derivatives)`` and ``A`` up to ``A^(count - 2 + derivatives)``.
        Extra levels are ignored.
    """
    return _stack(A_d, b_d, "controllability", count, derivatives, magnitude=False)[0]


def controllability_matrix(A_d, b_d) -> np.ndarray:
    """The Silverman-Meadows controllability matrix ``Q_c = [p_0, ..., p_{n-1}]``.

    This is the matrix ``C = [b, (A - d/dt) b, ..., (A - d/dt)^{n-1} b]`` of section 4.1 of
    the paper.  For constant ``A, b`` it is Kalman's ``[b, A b, ..., A^{n-1} b]``.

    Parameters
    ----------
    A_d : array_like, shape (K+1, N, n, n) or (K+1, n, n), K >= n-2
    b_d : array_like, shape (L+1, N, n) or (L+1, n), L >= n-1

    Returns
    -------
    ndarray, shape (N, n, n) or (n, n)
    """
    return controllability_columns(A_d, b_d)[0]


def observability_rows(A_d, c_d, count: int | None = None, derivatives: int = 0) -> np.ndarray:
    """Silverman-Meadows observability rows ``o_k`` and their time derivatives.

    ``o_0 = c`` and ``o_{k+1} = o_k A + o_k'``, so that along every solution of
    ``x' = A(t) x`` with output ``y = c(t) x``

        y^(k)(t) = o_k(t) x(t)      (k = 0, 1, ...),

    since ``d/dt (o_k x) = o_k' x + o_k A x``.  The rows therefore say which combinations of
    the state the output and its derivatives reveal, and ``Q_o = [o_0; ...; o_{n-1}]`` of
    full rank means observability [SM67]_.

    Section 4.2 of the paper writes the transposed rows as ``((A - d/dt)^T)^k c^T``.  The
    transpose has to be read as the *formal adjoint* of the operator ``A - d/dt``, which is
    ``A^T + d/dt`` (integrate by parts: the adjoint of ``-d/dt`` is ``+d/dt``), acting on
    ``c^T``: ``(A^T + d/dt) o_k^T = (o_k A + o_k')^T``.  Reading it literally as
    ``A^T - d/dt`` gives ``o_k A - o_k'``, the rows of the time-reversed system, which are
    wrong for ``x' = A x`` as soon as ``c`` or ``A`` varies (the rank can differ: see the
    rotating-frame example in the tests).  The derivatives use the Leibniz rule

        o_{k+1}^(j) = sum_{i=0}^{j} C(j, i) o_k^(j-i) A^(i) + o_k^(j+1).

    Parameters
    ----------
    A_d : array_like, shape (K+1, N, n, n) or (K+1, n, n)
    c_d : array_like, shape (L+1, N, n) or (L+1, n)
        ``[c, c', ..., c^(L)]``, c read as a row vector.
    count : int, optional
        Number of rows ``o_0 .. o_{count-1}``; default n.
    derivatives : int, optional
        Highest derivative of the rows to return (default 0).

    Returns
    -------
    ndarray, shape (derivatives+1, N, count, n) or (derivatives+1, count, n)
        ``out[j, ..., k, :] = o_k^(j)``.

    Raises
    ------
    ParameterError
        Malformed stacks, or too few levels: ``c`` is needed up to
        ``c^(count - 1 + derivatives)`` and ``A`` up to ``A^(count - 2 + derivatives)``.
    """
    return _stack(A_d, c_d, "observability", count, derivatives, magnitude=False)[0]


def observability_matrix(A_d, c_d) -> np.ndarray:
    """The Silverman-Meadows observability matrix ``Q_o = [o_0; ...; o_{n-1}]`` (section 4.2).

    Rows ``o_{k+1} = o_k A + o_k'`` (see :func:`observability_rows`); for constant
    ``A, c`` it is Kalman's ``[c; c A; ...; c A^{n-1}]``.

    Parameters
    ----------
    A_d : array_like
        The stack [A, A', ..., A^(n-2)], shape (n-1, N, n, n) or (n-1, n, n).
    c_d : array_like
        The stack [c, c', ..., c^(n-1)], shape (n, N, n) or (n, n).

    Returns
    -------
    ndarray, shape (N, n, n) or (n, n)
    """
    return observability_rows(A_d, c_d)[0]


def _frozen_pair(A, v, v_name: str) -> tuple[np.ndarray, np.ndarray]:
    A = _real_array(A, "A")
    v = _real_array(v, v_name)
    if A.ndim not in (2, 3) or A.shape[-1] != A.shape[-2] or 0 in A.shape:
        raise ParameterError(
            f"A must have shape (N, n, n) or (n, n) with n >= 1 (values, not a derivative "
            f"stack), got shape {A.shape}"
        )
    if v.shape != A.shape[:-1]:
        raise ParameterError(
            f"{v_name} must have shape {A.shape[:-1]} to match A of shape {A.shape}, got "
            f"shape {v.shape}"
        )
    return A, v


def frozen_kalman_matrix(A, b) -> np.ndarray:
    """Kalman's ``[b, A b, ..., A^{n-1} b]`` of the frozen pair (A(t), b(t)) at each time.

    Treats each time as if A and b were constant (what ``control.ctrb`` would give time by
    time).  For a time-varying system this rank is neither necessary nor sufficient for
    controllability; compare :func:`controllability_matrix`.

    Parameters
    ----------
    A : array_like, shape (N, n, n) or (n, n)
        Values of A (e.g. ``A_d[0]``), not a derivative stack.
    b : array_like, shape (N, n) or (n,)

    Returns
    -------
    ndarray, shape (N, n, n) or (n, n)
    """
    A, b = _frozen_pair(A, b, "b")
    n = A.shape[-1]
    out = np.empty(A.shape)
    column = b
    for k in range(n):
        out[..., :, k] = column
        column = _matvec(A, column)
    return out


def frozen_observability_matrix(A, c) -> np.ndarray:
    """Kalman's ``[c; c A; ...; c A^{n-1}]`` of the frozen pair (A(t), c(t)) at each time.

    Parameters
    ----------
    A : array_like, shape (N, n, n) or (n, n)
    c : array_like, shape (N, n) or (n,)

    Returns
    -------
    ndarray, shape (N, n, n) or (n, n)
    """
    A, c = _frozen_pair(A, c, "c")
    return np.swapaxes(frozen_kalman_matrix(np.swapaxes(A, -1, -2), c), -1, -2)


# -- numerical rank along a grid -----------------------------------------------------------
def default_rtol(n: int) -> float:
    """Default relative rank tolerance ``RTOL_SAFETY * n * eps`` (= 100 n eps).

    ``n * eps`` is the tolerance of ``numpy.linalg.matrix_rank`` for an n x n matrix; the
    factor 100 allows for the rounding of the recurrences that build the Silverman-Meadows
    matrices (each column is n levels of sums of products, often with cancellation).

    Parameters
    ----------
    n : int
        The matrix size.

    Returns
    -------
    float
        The relative tolerance.
    """
    return RTOL_SAFETY * n * float(np.finfo(float).eps)


def _curtis_reid(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row and column factors r, c > 0 minimizing sum over S_ij > 0 of log(r_i S_ij c_j)^2.

    Least-squares (geometric) scaling of Curtis and Reid [CR72]_.  The scaled entries
    ``r_i S_ij c_j`` are unique even where (r, c) is not (the minimum-norm solution is
    taken), hence equivariant: scaling S by positive diagonals beforehand leaves the scaled
    matrix unchanged (exactly in exact arithmetic, to rounding in floating point).
    """
    n_rows, n_cols = S.shape
    rows, cols = np.nonzero(S > 0.0)
    if rows.size == 0:
        return np.ones(n_rows), np.ones(n_cols)
    E = np.zeros((rows.size, n_rows + n_cols))
    E[np.arange(rows.size), rows] = 1.0
    E[np.arange(rows.size), n_rows + cols] = 1.0
    x = np.linalg.lstsq(E, -np.log(S[rows, cols]), rcond=None)[0]
    return np.exp(x[:n_rows]), np.exp(x[n_rows:])


def _rms_over_grid(R: np.ndarray) -> np.ndarray:
    """Entrywise root mean square over the leading (time) axis, without overflow."""
    peak = R.max(axis=0)
    safe = np.where(peak > 0.0, peak, 1.0)
    return peak * np.sqrt(np.mean((R / safe) ** 2, axis=0))


def _read_only(a) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class RankReport:
    """Numerical rank of a stack of n x n matrices ``M(t_1), ..., M(t_N)``.

    All singular values refer to the *scaled* matrices ``diag(row_scale) M diag(col_scale)``
    (see :func:`rank_report`); ``det`` is the determinant of the unscaled M.  Arrays have
    the shape of the time axis (0-d for a single matrix).

    Attributes
    ----------
    rank : int array
        Number of scaled singular values above ``rank_tol``.
    det : float array
        ``det M(t)`` of the unscaled matrix (its zeros and sign are scale-independent).
    cond : float array
        ``sigma_max / sigma_min`` of the scaled matrix, ``inf`` where ``sigma_min == 0``.
    sigma_min, sigma_max : float arrays
        Extreme singular values of the scaled matrix.
    rank_tol : float array
        Absolute threshold used at each time: ``rtol * max(sigma_max, ||scaled reference||)``.
    row_scale, col_scale : arrays
        The diagonal scalings: shape (n,) for ``scaling='grid'`` / ``'none'`` (and for a
        single matrix), (N, n) for ``'pointwise'`` on a stack.
    rtol : float
        The relative tolerance.
    scaling : str
        ``'grid'``, ``'pointwise'`` or ``'none'``.
    """

    rank: np.ndarray
    det: np.ndarray
    cond: np.ndarray
    sigma_min: np.ndarray
    sigma_max: np.ndarray
    rank_tol: np.ndarray
    row_scale: np.ndarray
    col_scale: np.ndarray
    rtol: float
    scaling: str

    def __repr__(self) -> str:
        return (
            f"RankReport(n={self.n}, samples={np.size(self.rank)}, min_rank={self.min_rank}, "
            f"margin={self.margin:.4g}, max_cond={self.max_cond:.4g}, "
            f"scaling={self.scaling!r}, rtol={self.rtol:g})"
        )

    @property
    def n(self) -> int:
        """The matrix size n."""
        return int(self.row_scale.shape[-1])

    @property
    def full_rank(self) -> np.ndarray:
        """Boolean array: ``rank == n`` at each time."""
        return self.rank == self.n

    @property
    def min_rank(self) -> int:
        """Smallest rank over the grid."""
        return int(np.min(self.rank))

    @property
    def max_cond(self) -> float:
        """Largest scaled condition number over the grid (``inf`` if singular somewhere)."""
        return float(np.max(self.cond))

    @property
    def margin(self) -> float:
        """Dimensionless distance from singularity over the whole grid.

        ``min_t sigma_min(t) / max_t sigma_max(t)`` for ``scaling='grid'`` or ``'none'``
        (one fixed scaling, so singular values at different times are comparable), and
        ``min_t sigma_min(t) / sigma_max(t) = 1 / max_cond`` for ``'pointwise'``.
        """
        if self.scaling == "pointwise":
            ratio = np.divide(
                self.sigma_min,
                self.sigma_max,
                out=np.zeros_like(self.sigma_min),
                where=self.sigma_max > 0.0,
            )
            return float(np.min(ratio))
        top = float(np.max(self.sigma_max))
        return float(np.min(self.sigma_min)) / top if top > 0.0 else 0.0

    @property
    def worst_index(self):
        """Index (into the time axis) of the smallest scaled ``sigma_min``."""
        return np.unravel_index(np.argmin(self.sigma_min), self.sigma_min.shape)

    def uniformly_full_rank(self, threshold: float = 0.0) -> bool:
        """Grid diagnostic: full rank at every grid time **and** :attr:`margin` > ``threshold``.

        A finite grid cannot prove uniformity: the matrix can lose rank between samples
        (near an isolated zero the nearest sample's ``sigma_min`` only scales with the grid
        spacing, so no threshold on it can see the zero).  The verdict bbtool gives
        (``bbtool rank``, the LTV designs) is :func:`uniform_rank`, which scans the horizon
        adaptively and locates every rank loss; use this method to test a given grid only.
        ``threshold`` (default 0) is the caller's choice of how close to singular is too
        close.

        Parameters
        ----------
        threshold : float, optional
            The smallest accepted :attr:`margin`.

        Returns
        -------
        bool
            True when every grid time has full rank and the margin exceeds ``threshold``.

        Raises
        ------
        ParameterError
            If ``threshold`` is not a number in [0, 1).
        """
        try:
            value = float(threshold)
        except (TypeError, ValueError):
            raise ParameterError(
                f"threshold must be a number in [0, 1), got {threshold!r}"
            ) from None
        if not 0.0 <= value < 1.0:
            raise ParameterError(f"threshold must be a number in [0, 1), got {threshold!r}")
        return bool(np.all(self.full_rank)) and self.margin > value


def rank_report(
    M,
    *,
    rtol: float | None = None,
    scaling: Literal["grid", "pointwise", "none"] = "grid",
    reference=None,
) -> RankReport:
    """Numerical rank, determinant, conditioning of a stack of square matrices on a grid.

    **Why scale.**  The entries of a Silverman-Meadows matrix carry different units: row i
    of ``Q_c`` has the unit of state i (per unit input), column k an extra ``1/s^k``.
    Changing units, ``x = T z`` with constant diagonal T, or the time unit, multiplies
    ``Q_c`` by constant diagonal matrices on the left and right (``Q_o`` likewise, the roles
    of rows and columns exchanged).  Rank is unaffected, but raw singular values, condition
    numbers and any tolerance on them are not.  Scaling only the columns (or only the rows)
    removes just one of the two; so a two-sided equilibration is used:

    * ``scaling='grid'`` (default): **one** pair of constant diagonals for the whole grid,
      the least-squares (Curtis-Reid [CR72]_) scaling of the entrywise RMS over time of
      ``|M|`` (or of ``reference``).  It makes typical entries of size 1 and its result is
      exactly invariant under constant diagonal (unit) changes of rows and columns: the
      report is the same in any units.  Because the scaling is constant, singular values at
      different times stay comparable, so a matrix that degenerates in time (e.g.
      ``diag(1, t)`` as t -> 0) shows a vanishing ``sigma_min``.
    * ``scaling='pointwise'``: the same scaling computed at each time separately.  Also
      unit-invariant, but (i) it can hide non-uniformity (``diag(1, t)`` is the identity
      after pointwise scaling for every t != 0), and (ii) it is discontinuous where an entry
      passes through zero: geometric scaling weighs every nonzero entry equally, however
      small, so the condition number can spike as a coefficient leaves zero (on the ball
      and beam at the start of a rest-to-rest maneuver, where theta*' leaves 0).  A
      diagnostic, not the default.
    * ``scaling='none'``: the raw matrices (unit-dependent).

    **Rank rule.**  At each time, ``rank`` = number of scaled singular values
    ``> rank_tol = rtol * max(sigma_max, ||R~||_2)``, where ``R~`` is the scaled
    ``reference`` (omitted when no reference is given), and ``rtol`` defaults to
    :func:`default_rtol` = ``100 * n * eps``.

    **Uniformity.**  Silverman and Meadows [SM67]_ test ``rank Q_c(t) = n``: rank n at some
    t of an interval suffices for controllability on it (A, b of class C^{n-2}, C^{n-1}),
    and for analytic coefficients is also necessary.  The paper's (section 4.1) *uniform*
    controllability means more: rank n at every t of the interval **and** bounded away from
    singularity, ``inf_t sigma_min(Q_c(t)) > 0`` with ``sup_t ||Q_c(t)|| < inf`` in fixed
    units -- equivalently, bounded entries and a bounded condition number (cf. [SA68]_ for
    its relation to uniform complete controllability).  This is what makes the gains of the
    time-varying pole placement, which divide by ``det Q_c(t)``, bounded.  On a finite grid
    it can only be assessed, not proved: :attr:`RankReport.margin`
    (``min sigma_min / max sigma_max`` under the grid scaling) and
    :attr:`RankReport.max_cond` quantify it on the grid.  The verdict over a whole
    horizon, with every rank loss located, is :func:`uniform_rank`.

    Parameters
    ----------
    M : array_like, shape (N, n, n) or (n, n)
        The matrices (e.g. :func:`controllability_matrix`).
    rtol : float, optional
        Relative rank tolerance in [0, 1); default ``100 * n * eps``.
    scaling : {'grid', 'pointwise', 'none'}
    reference : array_like, same shape as M, optional
        Nonnegative entrywise magnitudes ``>= |M|`` of the terms that formed M (e.g. the
        bounds propagated by :func:`controllability_report`).  They replace ``|M|`` in the
        scaling and enter the rank threshold, so that an entry or column that is zero up to
        rounding after cancellation is not blown up to size 1 by the equilibration.

    Returns
    -------
    RankReport

    Raises
    ------
    ParameterError
        Non-square or empty matrices, non-finite entries, bad ``rtol``, ``scaling`` or
        ``reference``.
    """
    M = _real_array(M, "M")
    if M.ndim not in (2, 3) or M.shape[-1] != M.shape[-2] or 0 in M.shape:
        raise ParameterError(
            "M must be a stack of square matrices, shape (N, n, n), or one matrix, shape "
            f"(n, n), with N, n >= 1, got shape {M.shape}"
        )
    single = M.ndim == 2
    stack = M[None] if single else M
    bad = ~np.isfinite(stack).all(axis=(-1, -2))
    if bad.any():
        where = "" if single else f" at time index {int(np.argmax(bad))}"
        raise ParameterError(f"M must have finite entries, found inf or nan{where}")
    n = M.shape[-1]
    if rtol is None:
        rtol = default_rtol(n)
    else:
        try:
            rtol = float(rtol)
        except (TypeError, ValueError):
            raise ParameterError(f"rtol must be a number in [0, 1), got {rtol!r}") from None
        if not 0.0 <= rtol < 1.0:
            raise ParameterError(f"rtol must be a number in [0, 1), got {rtol!r}")
    if scaling not in SCALINGS:
        raise ParameterError(f"scaling must be one of {', '.join(SCALINGS)}, got {scaling!r}")
    if reference is None:
        R = np.abs(stack)
    else:
        R = _real_array(reference, "reference")
        if R.shape != M.shape:
            raise ParameterError(
                f"reference must have the shape of M, {M.shape}, got shape {R.shape}"
            )
        R = R[None] if single else R
        if not np.isfinite(R).all() or (R < 0.0).any():
            raise ParameterError("reference must hold finite nonnegative magnitudes")

    if scaling == "none":
        row_scale, col_scale = np.ones(n), np.ones(n)
        r_b, c_b = row_scale, col_scale
    elif scaling == "grid":
        row_scale, col_scale = _curtis_reid(_rms_over_grid(R))
        r_b, c_b = row_scale, col_scale
    else:
        factors = [_curtis_reid(R_t) for R_t in R]
        r_b = np.array([f[0] for f in factors])
        c_b = np.array([f[1] for f in factors])
        row_scale, col_scale = (r_b[0], c_b[0]) if single else (r_b, c_b)
    scaled = stack * r_b[..., :, None] * c_b[..., None, :]
    sv = np.linalg.svd(scaled, compute_uv=False)
    sigma_max, sigma_min = sv[:, 0], sv[:, -1]
    level = sigma_max
    if reference is not None:
        R_scaled = R * r_b[..., :, None] * c_b[..., None, :]
        level = np.maximum(level, np.linalg.svd(R_scaled, compute_uv=False)[:, 0])
    rank_tol = rtol * level
    rank = np.sum(sv > rank_tol[:, None], axis=-1)
    cond = np.divide(
        sigma_max, sigma_min, out=np.full_like(sigma_max, np.inf), where=sigma_min > 0.0
    )
    det = np.linalg.det(stack)

    def per_time(a):
        return _read_only(a[0] if single else a)

    return RankReport(
        rank=per_time(rank),
        det=per_time(det),
        cond=per_time(cond),
        sigma_min=per_time(sigma_min),
        sigma_max=per_time(sigma_max),
        rank_tol=per_time(rank_tol),
        row_scale=_read_only(row_scale),
        col_scale=_read_only(col_scale),
        rtol=float(rtol),
        scaling=scaling,
    )


# -- models --------------------------------------------------------------------------------
@runtime_checkable
class LTVModel(Protocol):
    """Anything that provides derivative stacks of A(t), b(t), c(t).

    ``A_derivatives(t, order)`` returns shape (order+1, N, n, n) for a 1-d array of N times
    and (order+1, n, n) for a scalar time; ``b_derivatives`` and ``c_derivatives`` return
    (order+1, N, n) / (order+1, n).

    Attributes
    ----------
    n : int
        The state dimension.
    """

    n: int

    def A_derivatives(self, t, order: int) -> np.ndarray:
        """The stack [A(t), A'(t), ..., A^(order)(t)].

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int
            The highest derivative wanted.

        Returns
        -------
        ndarray
            Shape (order+1, N, n, n), or (order+1, n, n) for a float t.
        """

    def b_derivatives(self, t, order: int) -> np.ndarray:
        """The stack [b(t), b'(t), ..., b^(order)(t)].

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int
            The highest derivative wanted.

        Returns
        -------
        ndarray
            Shape (order+1, N, n), or (order+1, n) for a float t.
        """

    def c_derivatives(self, t, order: int) -> np.ndarray:
        """The stack [c(t), c'(t), ..., c^(order)(t)].

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int
            The highest derivative wanted.

        Returns
        -------
        ndarray
            Shape (order+1, N, n), or (order+1, n) for a float t.
        """


class SympyLTV:
    """Derivative stacks of a linear time-varying system given by sympy expressions in t.

    Differentiates symbolically (cached per order) and evaluates with ``sympy.lambdify``
    over a numpy array of times; constant entries are broadcast to the time axis.  sympy is
    imported only here (it is a test extra, not a dependency of bbtool).

    Parameters
    ----------
    A : sympy Matrix (n x n) or nested sequence of expressions
    b : sympy Matrix (n x 1 or 1 x n) or sequence of n expressions
    c : sympy Matrix (1 x n or n x 1) or sequence of n expressions, optional
        Without c, :meth:`c_derivatives` raises.
    t : sympy Symbol
        The time variable; it must be the only free symbol.
    """

    def __init__(self, A, b, c=None, t=None) -> None:
        import sympy

        if not isinstance(t, sympy.Symbol):
            raise ParameterError(f"t must be a sympy Symbol (the time variable), got {t!r}")
        self.t = t
        A = sympy.Matrix(A)
        if A.rows != A.cols or A.rows == 0:
            raise ParameterError(f"A must be a square n x n matrix with n >= 1, got {A.shape}")
        self.n = int(A.rows)
        self._A = A
        self._b = self._vector(b, "b")
        self._c = None if c is None else self._vector(c, "c")
        for name, expr in (("A", self._A), ("b", self._b), ("c", self._c)):
            if expr is None:
                continue
            extra = expr.free_symbols - {t}
            if extra:
                names = ", ".join(sorted(str(s) for s in extra))
                raise ParameterError(
                    f"{name} may depend on the time symbol {t} only; substitute numbers for "
                    f"the other symbols ({names}) first"
                )
        self._cache: dict[tuple[str, int], object] = {}

    def _vector(self, v, name: str):
        import sympy

        V = sympy.Matrix(v)
        if V.shape not in ((self.n, 1), (1, self.n)):
            raise ParameterError(
                f"{name} must be a vector of length n = {self.n} (n x 1, 1 x n or a list), "
                f"got shape {V.shape}"
            )
        return V.reshape(self.n, 1)

    def _function(self, name: str, expr, order: int):
        import sympy

        key = (name, order)
        if key not in self._cache:
            derivative = expr if order == 0 else expr.diff(self.t, order)
            entries = list(derivative)
            self._cache[key] = sympy.lambdify(self.t, entries, modules="numpy")
        return self._cache[key]

    def _stack(self, name: str, expr, t, order: int, shape: tuple[int, ...]) -> np.ndarray:
        order = count(order, "order")
        times = _real_array(t, "t")
        if times.ndim > 1:
            raise ParameterError(
                f"t must be a scalar or a 1-d array of times, got shape {times.shape}"
            )
        out = np.empty((order + 1,) + times.shape + shape)
        for j in range(order + 1):
            values = self._function(name, expr, j)(times)
            flat = [np.broadcast_to(np.asarray(v, dtype=float), times.shape) for v in values]
            out[j] = np.stack(flat, axis=-1).reshape(times.shape + shape)
        return out

    def A_derivatives(self, t, order: int) -> np.ndarray:
        """``[A, A', ..., A^(order)]`` at t: shape (order+1, N, n, n), or (order+1, n, n).

        Parameters
        ----------
        t : float or ndarray
            Times.
        order : int
            The highest derivative wanted.

        Returns
        -------
        ndarray
            Shape (order+1, N, n, n), or (order+1, n, n) for a float t.
        """
        return self._stack("A", self._A, t, order, (self.n, self.n))

    def b_derivatives(self, t, order: int) -> np.ndarray:
        """``[b, ..., b^(order)]`` at t: shape (order+1, N, n), or (order+1, n).

        Parameters
        ----------
        t : float or ndarray
            Times.
        order : int
            The highest derivative wanted.

        Returns
        -------
        ndarray
            Shape (order+1, N, n), or (order+1, n) for a float t.
        """
        return self._stack("b", self._b, t, order, (self.n,))

    def c_derivatives(self, t, order: int) -> np.ndarray:
        """``[c, ..., c^(order)]`` at t: shape (order+1, N, n), or (order+1, n).

        Parameters
        ----------
        t : float or ndarray
            Times.
        order : int
            The highest derivative wanted.

        Returns
        -------
        ndarray
            Shape (order+1, N, n), or (order+1, n) for a float t.
        """
        if self._c is None:
            raise ParameterError("this SympyLTV was built without an output row c; pass c=...")
        return self._stack("c", self._c, t, order, (self.n,))


def ltv_from_sympy(A, b, c, t) -> SympyLTV:
    """Shorthand for ``SympyLTV(A, b, c, t)`` (``c`` may be None).

    Parameters
    ----------
    A : sympy Matrix or nested sequence
        A(t), n x n.
    b : sympy Matrix or sequence
        b(t), n entries.
    c : sympy Matrix or sequence or None
        c(t), n entries.
    t : sympy Symbol
        The time variable.

    Returns
    -------
    SympyLTV
        The model.
    """
    return SympyLTV(A, b, c, t)


class SilvermanMeadowsResult(NamedTuple):
    """A Silverman-Meadows matrix on a grid and its :class:`RankReport`.

    Attributes
    ----------
    matrix : ndarray
        The matrix at each time, shape (N, n, n) (or (n, n)).
    report : RankReport
        Its numerical rank.
    """

    matrix: np.ndarray
    report: RankReport

    def __repr__(self) -> str:
        shape = "x".join(str(k) for k in np.shape(self.matrix))
        return f"SilvermanMeadowsResult(matrix=<{shape} array>, report={self.report!r})"


def _model_n(model) -> int:
    n = getattr(model, "n", None)
    return count(n, "model.n", 1)


def controllability_report(
    model: LTVModel,
    t,
    *,
    rtol: float | None = None,
    scaling: Literal["grid", "pointwise", "none"] = "grid",
) -> SilvermanMeadowsResult:
    """``Q_c`` of a model on the times t, and its :func:`rank_report`.

    Asks the model for ``A`` up to ``A^(n-2)`` and ``b`` up to ``b^(n-1)``.  The entrywise
    magnitudes of the terms that built each column (the recurrence run on ``|A^(i)|``,
    ``|b^(j)|``) are passed to :func:`rank_report` as ``reference``, so columns that vanish
    by cancellation are recognized as zero rather than equilibrated up to size one.

    Parameters
    ----------
    model : LTVModel
        The system (A(t), b(t), c(t)) of eq. (8) or any other.
    t : float or array_like
        Times [s].
    rtol : float, optional
        Relative rank tolerance (default :func:`default_rtol`).
    scaling : {"grid", "pointwise", "none"}, optional
        How the matrices are equilibrated before their singular values are taken (see
        :func:`rank_report`).

    Returns
    -------
    SilvermanMeadowsResult
        ``(matrix, report)``; matrix of shape (N, n, n) (or (n, n) for a scalar t).

    Examples
    --------
    The ball and beam along the paper's nominal is controllable at every sampled time:

    >>> import numpy as np
    >>> from bbtool.paper.ltv import BallBeamLTV
    >>> from bbtool.base.parameters import Maneuver, PlantParameters
    >>> from bbtool.paper.planning import NominalTrajectory
    >>> model = BallBeamLTV(NominalTrajectory(PlantParameters(), Maneuver()))
    >>> result = controllability_report(model, np.linspace(0, 8, 101))
    >>> result.matrix.shape, result.report.min_rank, bool(result.report.full_rank.all())
    ((101, 4, 4), 4, True)
    """
    return _sm_report(model, "controllability", t, rtol, scaling)


def observability_report(
    model: LTVModel,
    t,
    *,
    rtol: float | None = None,
    scaling: Literal["grid", "pointwise", "none"] = "grid",
) -> SilvermanMeadowsResult:
    """``Q_o`` of a model on the times t, and its :func:`rank_report`.

    Asks the model for ``A`` up to ``A^(n-2)`` and ``c`` up to ``c^(n-1)``; see
    :func:`controllability_report` for the magnitude reference.

    Parameters
    ----------
    model : LTVModel
        The linear time-varying system (e.g. :class:`bbtool.paper.ltv.BallBeamLTV`).
    t : array_like
        The times [s] at which the matrix is formed and ranked.
    rtol : float, optional
        Relative tolerance of the numerical rank (default: see :func:`rank_report`).
    scaling : {"grid", "pointwise", "none"}
        The row and column scaling before the rank is taken (as in
        :func:`controllability_report`).

    Returns
    -------
    SilvermanMeadowsResult
        ``matrix`` (the matrices Q_o(t)) and ``report`` (ranks, determinants and
        condition numbers at the times ``t``).

    Examples
    --------
    >>> import numpy as np
    >>> import bbtool as bb
    >>> from bbtool.paper.silverman import observability_report
    >>> model = bb.BallBeamLTV(bb.NominalTrajectory())
    >>> observability_report(model, np.linspace(0, 8, 101)).report.min_rank
    4
    """
    return _sm_report(model, "observability", t, rtol, scaling)


def _sm_report(model, kind: str, t, rtol, scaling) -> SilvermanMeadowsResult:
    matrix, mu = _sm_matrix(model, kind, t)
    return SilvermanMeadowsResult(matrix, rank_report(matrix, rtol=rtol, scaling=scaling,
                                                      reference=mu))


# -- uniform rank over a horizon ------------------------------------------------------------
#: Initial Chebyshev points per continuous piece of the scan of :func:`uniform_rank`, and
#: points approaching each end geometrically (fixed: the verdict depends on no output grid).
SCAN_POINTS = 65
END_POINTS = 13

#: An interval of the scan is resolved when the value at its midpoint is within this
#: fraction of the smallest |s| of its ends and midpoint of the linear interpolation.
RESOLUTION = 0.05

#: Sub-points per interval and round when brackets and dips are zoomed in on.
ZOOM_POINTS = 32

#: Default accuracy [time unit of the model, s for the ball and beam] of located rank losses.
SINGULAR_TIME_XTOL = 1e-7

#: A local minimum of the scaled ``sigma_min / sigma_ref`` at or below this is a rank loss
#: even without a sign change of the determinant (a zero of even multiplicity): double
#: precision cannot tell such a matrix from a singular one (about ``sqrt(eps)``, the
#: accuracy of a double root's value located to ``SINGULAR_TIME_XTOL``).
TOUCH_RTOL = 1e-8

SILVERMAN_MEADOWS_KINDS = ("controllability", "observability")


def continuous_pieces(start: float, stop: float, breakpoints=()) -> tuple[tuple[float, float], ...]:
    """Split ``[start, stop]`` at the ``breakpoints`` strictly inside it.

    A model's coefficients may jump at its breakpoints (the ball and beam's nominal r* is
    only C^4 at t_i and C^5 at t_f, so the Silverman-Meadows matrices, which need up to
    r*^(7), jump there); on each piece they are continuous up to its ends.

    Parameters
    ----------
    start, stop : float
        The interval [s].
    breakpoints : sequence of float, optional
        Times where the coefficients may jump [s].

    Returns
    -------
    tuple of (float, float)
        The pieces, in order, covering [start, stop].
    """
    inner = sorted({float(b) for b in breakpoints if start < float(b) < stop})
    edges = [float(start), *inner, float(stop)]
    return tuple((a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a)


def _scan_grid(a: float, b: float) -> np.ndarray:
    """Initial times inside ``[a, b]``: Chebyshev points, and geometric approach to the ends.

    The ends themselves are replaced by ``a + 1e-12 (b - a)`` and ``b - 1e-12 (b - a)``:
    a piece is evaluated one-sidedly, from its inside, never across a breakpoint.
    """
    s = 0.5 * (1.0 - np.cos(np.pi * np.arange(SCAN_POINTS) / (SCAN_POINTS - 1)))
    approach = np.logspace(-12.0, -2.0, END_POINTS)
    s = np.unique(np.concatenate([s[1:-1], approach, 1.0 - approach]))
    return a + (b - a) * s


def _sm_matrix(model, kind: str, t):
    """(Q(t), entrywise magnitude bounds) of the Silverman-Meadows matrix of ``kind``."""
    n = _model_n(model)
    if kind == "observability":
        A_d, v_d = model.A_derivatives(t, max(n - 2, 0)), model.c_derivatives(t, n - 1)
    elif hasattr(model, "derivatives"):  # A and b from one evaluation (BallBeamLTV)
        A_d, v_d = model.derivatives(t, n - 1)
    else:
        A_d, v_d = model.A_derivatives(t, max(n - 2, 0)), model.b_derivatives(t, n - 1)
    matrix, mu = _stack(A_d, v_d, kind, None, 0, magnitude=True)
    return matrix[0], mu[0]


class _SignedSigma:
    """``s(t) = sign(det Q(t)) sigma_min(D_r Q(t) D_c) / sigma_ref``: continuous on a piece.

    ``sigma_min`` is continuous; where it is positive, det Q has a constant sign, and at a
    simple zero of det Q both vanish: the product is a continuous function whose zeros are
    exactly the rank losses, with the scaled distance to singularity as its size.  Samples
    where the matrix is numerically singular (the rank rule of :func:`rank_report`, with
    the magnitude reference) are exact zeros.
    """

    def __init__(self, model, kind: str) -> None:
        self.model, self.kind = model, kind
        self.row_scale = self.col_scale = None
        self.sigma_ref = 1.0

    def calibrate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fix the scaling from the samples ``t``; return ``(Q, s)`` there."""
        Q, mu = self._matrix(t)
        self.row_scale, self.col_scale = _curtis_reid(_rms_over_grid(mu))
        self.sigma_ref = 1.0
        sv = self._singular_values(Q)
        self.sigma_ref = float(sv[:, 0].max()) or 1.0
        return Q, self(t, (Q, mu))

    def _matrix(self, t):
        Q, mu = _sm_matrix(self.model, self.kind, t)
        bad = ~np.isfinite(Q).all(axis=(-1, -2))
        if bad.any():
            raise ParameterError(
                f"the Silverman-Meadows {self.kind} matrix is not finite at "
                f"t = {float(t[np.argmax(bad)]):.6g}"
            )
        return Q, mu

    def _singular_values(self, M):
        scaled = M * self.row_scale[:, None] * self.col_scale[None, :]
        return np.linalg.svd(scaled, compute_uv=False) / self.sigma_ref

    def __call__(self, t, evaluated=None) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        Q, mu = self._matrix(t) if evaluated is None else evaluated
        sv = self._singular_values(Q)
        s = np.sign(np.linalg.det(Q)) * sv[:, -1]
        s[self._numerically_singular(sv, mu)] = 0.0
        return s

    def _numerically_singular(self, sv: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """The rank rule of :func:`rank_report` with the magnitude reference:
        ``sigma_min <= rtol * max(sigma_max, sigma_max(scaled mu))``.

        ``sigma_max(scaled mu)`` is computed only where the rule can hold with its upper
        bound, the Frobenius norm, in its place (rarely: near a rank loss); elsewhere the
        rule is false either way.
        """
        rtol = default_rtol(sv.shape[-1])
        scaled = mu * self.row_scale[:, None] * self.col_scale[None, :]
        # (1 + 1e-10): a margin for the rounding of both norms (equal for a rank-one mu)
        bound = np.sqrt(np.einsum("nij,nij->n", scaled, scaled)) * (1.0 + 1e-10) / self.sigma_ref
        maybe = sv[:, -1] <= rtol * np.maximum(sv[:, 0], bound)
        out = np.zeros(sv.shape[0], dtype=bool)
        if maybe.any():
            level = np.maximum(sv[maybe, 0], self._singular_values(mu[maybe])[:, 0])
            out[maybe] = sv[maybe, -1] <= rtol * level
        return out


def _resolve(f, t, v, piece, xtol: float):
    """Adaptive refinement: bisect, round by round, every interval not yet resolved.

    ``piece`` numbers the continuous piece of each sample; intervals between pieces are
    never refined.  An interval is resolved when its midpoint value is within
    :data:`RESOLUTION` of the smallest ``|s|`` of its ends and midpoint from the linear
    interpolation, or when it is narrower than ``xtol``: where ``s`` is small, it is
    followed closely.  All pieces are refined together (one evaluation per round).
    """
    todo = piece[:-1] == piece[1:]
    while todo.any():
        i = np.nonzero(todo)[0]
        mid = 0.5 * (t[i] + t[i + 1])
        yield mid
        vm = f(mid)
        local = np.minimum(np.minimum(np.abs(v[i]), np.abs(v[i + 1])), np.abs(vm))
        off = np.abs(vm - 0.5 * (v[i] + v[i + 1])) > RESOLUTION * local
        split = off & (t[i + 1] - t[i] > 2.0 * xtol)
        order = np.argsort(np.concatenate([t, mid]), kind="stable")
        t = np.concatenate([t, mid])[order]
        v = np.concatenate([v, vm])[order]
        piece = np.concatenate([piece, piece[i]])[order]
        flags = np.zeros(todo.size, dtype=bool)
        flags[i] = split
        todo = np.repeat(flags, np.where(todo, 2, 1))
    return t, v, piece


def _zoom(f, intervals: list, xtol: float, touch: float) -> tuple[list, float, float | None]:
    """Locate zeros in brackets and dips, all intervals at once, round by round.

    ``intervals`` holds ``(lo, hi, kind)``: ``'bracket'`` (s changes sign between the
    ends) or ``'dip'`` (a local minimum of |s| between them, same sign at both ends).
    Each round evaluates :data:`ZOOM_POINTS` sub-points of every interval: a bracket
    shrinks to a sub-interval with a sign change; a dip to the neighbourhood of its
    smallest ``sign * s``, or splits into brackets where ``s`` takes the other sign (a
    pair of zeros between samples).  A dip that ends within ``touch`` of zero is a zero
    of even multiplicity.  Returns (zeros, smallest |s| seen in dips, where).
    """
    zeros: list[float] = []
    smallest, worst = math.inf, None
    u = np.linspace(0.0, 1.0, ZOOM_POINTS + 2)
    while intervals:
        lo = np.array([iv[0] for iv in intervals])
        hi = np.array([iv[1] for iv in intervals])
        T = lo[:, None] + (hi - lo)[:, None] * u[None, :]
        times = T.ravel()
        yield times
        V = f(times).reshape(T.shape)
        nxt = []
        for (_, _, kind), tt, vv in zip(intervals, T, V, strict=True):
            if kind == "dip" and vv[0] != 0.0:
                sign = np.sign(vv[0])
                if (sign * vv > 0.0).all():
                    j = int(np.argmin(sign * vv))
                    if abs(vv[j]) < smallest:
                        smallest, worst = abs(float(vv[j])), float(tt[j])
                    j = min(max(j, 1), len(tt) - 2)
                    if tt[j + 1] - tt[j - 1] <= 2.0 * xtol:
                        if abs(vv[j]) <= touch:
                            zeros.append(float(tt[j]))
                    else:
                        nxt.append((tt[j - 1], tt[j + 1], "dip"))
                    continue
            zeros.extend(float(x) for x in tt[1:-1][vv[1:-1] == 0.0])
            for k in np.nonzero(vv[:-1] * vv[1:] < 0.0)[0]:
                if tt[k + 1] - tt[k] <= 2.0 * xtol:
                    zeros.append(0.5 * float(tt[k] + tt[k + 1]))
                else:
                    nxt.append((tt[k], tt[k + 1], "bracket"))
        intervals = nxt
    return zeros, smallest, worst


@dataclass(frozen=True, eq=False)
class UniformRankVerdict:
    """Whether a Silverman-Meadows matrix has full rank at every time of a horizon.

    Attributes
    ----------
    kind : str
        ``'controllability'`` (Q_c) or ``'observability'`` (Q_o).
    uniform : bool
        True when no rank loss was located: the system is uniformly controllable
        (observable) on the horizon.
    singular_times : tuple of float
        The located rank losses, ascending, each to ``xtol`` (empty when ``uniform``).
    margin : float
        ``min_t sigma_min(t) / max_t sigma_max(t)`` of the scaled matrix over the horizon
        (0 when a rank loss was found): the distance from singularity relative to the
        matrix's size, in [0, 1].  One pair of constant diagonal (Curtis-Reid) scalings
        is used for the whole horizon, computed from a fixed number of points per
        continuous piece: the margin is the same in any units of state, input and time,
        for any output grid, and for any horizon that contains the same pieces (for the
        ball and beam: any t_end > t_f).
    worst_time : float
        Where the smallest ``sigma_min`` was found.
    pieces : tuple of (float, float)
        The continuous pieces that were scanned.
    """

    kind: str
    uniform: bool
    singular_times: tuple
    margin: float
    worst_time: float
    pieces: tuple


def uniform_rank(
    model: LTVModel,
    start: float,
    stop: float,
    kind: Literal["controllability", "observability"] = "controllability",
    *,
    breakpoints=None,
    xtol: float = SINGULAR_TIME_XTOL,
) -> UniformRankVerdict:
    """Decide uniform full rank of ``Q_c`` or ``Q_o`` on ``[start, stop]``, and locate losses.

    This is the one place where bbtool decides Silverman-Meadows controllability and
    observability: ``bbtool rank``, the LTV designs' singularity check
    (:func:`bbtool.design.feedback.ltv_state_gains` and
    :func:`bbtool.design.observer.ltv_observer_gains`
    divide by ``det Q_c``, ``det Q_o``) and the atlas all call it.

    Method.  The horizon is split at the model's ``breakpoints`` (default:
    ``model.breakpoints`` if it has them) into pieces on which the matrix is continuous;
    each piece is evaluated from its inside only (one-sidedly at its ends, where the
    matrix may jump).  On each piece the continuous signed distance to singularity
    ``s(t) = sign(det Q) sigma_min / sigma_ref`` (after one unit-invariant scaling for the
    whole horizon) is scanned at :data:`SCAN_POINTS` Chebyshev-distributed times, denser
    towards the ends (and geometrically close to them, where the high derivatives of the
    coefficients switch on).  Every sign change is bracketed and located by Brent's method
    to ``xtol``; every dip (local minimum of ``|s|``) is refined by bounded minimization,
    which finds a pair of zeros between two samples (then located as well) or a zero of
    even multiplicity (a minimum within :data:`TOUCH_RTOL` of zero).  Nothing depends on an
    output grid.

    Parameters
    ----------
    model : LTVModel
    start, stop : float
        The horizon [s].
    kind : {'controllability', 'observability'}
    breakpoints : sequence of float, optional
        Times where the coefficients may jump.
    xtol : float, optional
        Accuracy of the located times (default 1e-7 s).

    Returns
    -------
    UniformRankVerdict

    Raises
    ------
    ParameterError
        Bad horizon, kind or xtol, or a matrix that is not finite.

    Examples
    --------
    The ball and beam linearized along the paper's nominal (eq. (8)) is uniformly
    controllable and observable on [0, 8] s; the horizon is split at t_i = 2 s and
    t_f = 5.5 s, where r*'''''' jumps:

    >>> import bbtool as bb
    >>> from bbtool.paper.silverman import uniform_rank
    >>> model = bb.BallBeamLTV(bb.NominalTrajectory())
    >>> verdict = uniform_rank(model, 0.0, 8.0)
    >>> verdict.uniform, verdict.singular_times, verdict.pieces
    (True, (), ((0.0, 2.0), (2.0, 5.5), (5.5, 8.0)))
    >>> uniform_rank(model, 0.0, 8.0, "observability").uniform
    True

    A rank loss is located: with A = 0 and b(t) = (1, t^2), Q_c = [b, -b'] has
    det Q_c = -2 t, singular at t = 0 only:

    >>> import sympy
    >>> from bbtool.paper.silverman import ltv_from_sympy
    >>> s = sympy.Symbol("t")
    >>> loss = uniform_rank(ltv_from_sympy(sympy.zeros(2, 2), [1, s**2], None, s), -1.0, 1.0)
    >>> loss.uniform, len(loss.singular_times), abs(loss.singular_times[0]) < 1e-7
    (False, 1, True)
    """
    start, stop, xtol = _scan_arguments(kind, start, stop, xtol)
    if breakpoints is None:
        breakpoints = getattr(model, "breakpoints", ())
    steps = _uniform_rank_steps(model, start, stop, kind, breakpoints, xtol)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def _scan_arguments(kind, start, stop, xtol) -> tuple[float, float, float]:
    """The checked arguments of :func:`uniform_rank` (ParameterError if bad)."""
    if kind not in SILVERMAN_MEADOWS_KINDS:
        raise ParameterError(
            f"kind must be one of {', '.join(SILVERMAN_MEADOWS_KINDS)}, got {kind!r}"
        )
    try:
        start, stop, xtol = float(start), float(stop), float(xtol)
    except (TypeError, ValueError):
        raise ParameterError(
            f"start, stop and xtol must be numbers, got {start!r}, {stop!r}, {xtol!r}"
        ) from None
    if not (math.isfinite(start) and math.isfinite(stop) and start < stop):
        raise ParameterError(
            f"the horizon [start, stop] must be finite with start < stop, got [{start}, {stop}]"
        )
    if not (math.isfinite(xtol) and xtol > 0.0):
        raise ParameterError(f"xtol must be a positive number, got {xtol!r}")
    return start, stop, xtol


def _uniform_rank_steps(model, start: float, stop: float, kind: str, breakpoints, xtol: float):
    """The scan of :func:`uniform_rank` (checked arguments) as a generator: it yields the
    times it is about to evaluate (so that a driver can evaluate the model for several
    scans at once, see :func:`uniform_ranks`) and returns the verdict."""
    pieces = continuous_pieces(start, stop, breakpoints)
    grids = [_scan_grid(a, b) for a, b in pieces]
    piece = np.concatenate([np.full(g.size, k) for k, g in enumerate(grids)])
    f = _SignedSigma(model, kind)
    t = np.concatenate(grids)
    yield t
    _, v = f.calibrate(t)
    t, v, piece = yield from _resolve(f, t, v, piece, xtol)
    same = piece[:-1] == piece[1:]
    singular = v == 0.0  # each run of numerically singular samples counts once
    first = singular & ~np.concatenate([[False], singular[:-1] & same])
    zeros = [float(x) for x in t[first]]
    a = np.abs(v)
    smallest, worst = float(a.min()), float(t[np.argmin(a)])
    intervals = [(t[i], t[i + 1], "bracket") for i in np.nonzero(same & (v[:-1] * v[1:] < 0.0))[0]]
    dips = (a[1:-1] <= a[:-2]) & (a[1:-1] <= a[2:]) & ((a[1:-1] < a[:-2]) | (a[1:-1] < a[2:]))
    dips &= (v[:-2] * v[1:-1] > 0.0) & (v[1:-1] * v[2:] > 0.0) & same[:-1] & same[1:]
    intervals += [(t[i - 1], t[i + 1], "dip") for i in np.nonzero(dips)[0] + 1]
    found, dip_smallest, dip_worst = yield from _zoom(f, intervals, xtol, TOUCH_RTOL)
    zeros.extend(found)
    if dip_smallest < smallest:
        smallest, worst = dip_smallest, dip_worst
    times = _merge(sorted(zeros), xtol)
    if times:
        smallest, worst = 0.0, times[0]
    return UniformRankVerdict(kind, not times, tuple(times), float(smallest), worst, pieces)


def verdict_curve(model: LTVModel, verdict: UniformRankVerdict, t) -> np.ndarray:
    """The function a verdict of :func:`uniform_rank` scanned, at the times ``t`` [s].

    ``s(t) = sign(det Q(t)) sigma_min(D_r Q(t) D_c) / sigma_ref`` with the verdict's own
    constant scaling (calibrated on the same scan grid of its ``pieces``): unit-free, zero
    exactly at the rank losses (numerically singular samples are exact zeros), and
    ``verdict.margin`` is the smallest ``|s|`` the scan found.  For drawing the verdict
    (:func:`bbtool.plots.closed_loop.figure_rank`).

    Parameters
    ----------
    model : LTVModel
        The model the verdict is of (e.g. :class:`bbtool.paper.ltv.BallBeamLTV`).
    verdict : UniformRankVerdict
        Its ``kind`` and ``pieces`` fix the matrix and the scaling.
    t : array_like
        Times [s] inside the verdict's horizon.

    Returns
    -------
    ndarray
        The signed distance to singularity s(t), the shape of ``t`` (dimensionless).
    """
    f = _SignedSigma(model, verdict.kind)
    f.calibrate(np.concatenate([_scan_grid(a, b) for a, b in verdict.pieces]))
    return f(np.atleast_1d(np.asarray(t, dtype=float)))


def _merge(times: list[float], xtol: float) -> list[float]:
    """Drop located times within ``10 xtol`` of the previous one (the same zero twice)."""
    out: list[float] = []
    for x in times:
        if not out or x - out[-1] > 10.0 * xtol:
            out.append(float(x))
    return out


class _SharedDerivatives:
    """A model whose derivative stacks are computed once per array of times.

    The two scans of :func:`uniform_ranks` start from the same times (the initial grid and
    its first midpoints); a model that gives A and b from one evaluation
    (``derivatives(t, order)``, like :class:`bbtool.paper.ltv.BallBeamLTV`) is asked once, at
    the order both Silverman-Meadows matrices need, and the stacks are truncated per
    request (a Taylor coefficient does not depend on the truncation order, so the values
    are the model's own).
    """

    def __init__(self, model, order: int) -> None:
        self.model, self.order = model, order
        self.n = model.n
        if hasattr(model, "breakpoints"):
            self.breakpoints = model.breakpoints
        self._cache: dict = {}

    def prefetch(self, times: list) -> None:
        """Evaluate the model once for all arrays in ``times`` not cached yet."""
        todo = {t.tobytes(): t for t in times if t.tobytes() not in self._cache}
        if len(todo) < 2:
            return  # one array: evaluated on request, as is
        joint = np.concatenate(list(todo.values()))
        A_d, b_d = self.model.derivatives(joint, self.order)
        edges = np.cumsum([0] + [t.size for t in todo.values()])
        for key, a, b in zip(todo, edges[:-1], edges[1:], strict=True):
            self._cache[key] = (A_d[:, a:b], b_d[:, a:b])

    def derivatives(self, t, order: int):
        if order > self.order or np.ndim(t) != 1:
            return self.model.derivatives(t, order)
        t = np.asarray(t, dtype=float)
        key = t.tobytes()
        stacks = self._cache.get(key)
        if stacks is None:
            stacks = self._cache[key] = self.model.derivatives(t, self.order)
        return stacks[0][: order + 1], stacks[1][: order + 1]

    def A_derivatives(self, t, order: int) -> np.ndarray:
        return self.derivatives(t, order)[0]

    def b_derivatives(self, t, order: int) -> np.ndarray:
        return self.derivatives(t, order)[1]

    def c_derivatives(self, t, order: int) -> np.ndarray:
        return self.model.c_derivatives(t, order)


def uniform_ranks(model: LTVModel, start: float, stop: float, *, breakpoints=None,
                  xtol: float = SINGULAR_TIME_XTOL) -> dict[str, UniformRankVerdict]:
    """Both verdicts of :func:`uniform_rank`, ``{'controllability': ..., 'observability': ...}``.

    The same verdicts as two calls of :func:`uniform_rank`; a model with a joint
    ``derivatives(t, order)`` is evaluated once for the times both scans visit.

    Parameters
    ----------
    model : LTVModel
        The system.
    start, stop : float
        The horizon [s].
    breakpoints : sequence of float, optional
        Times where the coefficients may jump [s].
    xtol : float, optional
        Accuracy of the located times [s].

    Returns
    -------
    dict of str to UniformRankVerdict
        The two verdicts, by kind.
    """
    if not hasattr(model, "derivatives"):
        return {kind: uniform_rank(model, start, stop, kind, breakpoints=breakpoints, xtol=xtol)
                for kind in SILVERMAN_MEADOWS_KINDS}
    start, stop, xtol = _scan_arguments(SILVERMAN_MEADOWS_KINDS[0], start, stop, xtol)
    shared = _SharedDerivatives(model, _model_n(model) - 1)
    if breakpoints is None:
        breakpoints = getattr(model, "breakpoints", ())
    scans = {kind: _uniform_rank_steps(shared, start, stop, kind, breakpoints, xtol)
             for kind in SILVERMAN_MEADOWS_KINDS}
    pending = {kind: next(scan) for kind, scan in scans.items()}
    verdicts = {}
    while pending:  # the scans in lockstep: one model evaluation per round of both
        shared.prefetch(list(pending.values()))
        for kind in list(pending):
            try:
                pending[kind] = next(scans[kind])
            except StopIteration as done:
                verdicts[kind] = done.value
                del pending[kind]
    return {kind: verdicts[kind] for kind in SILVERMAN_MEADOWS_KINDS}
