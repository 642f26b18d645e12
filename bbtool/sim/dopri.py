"""The Dormand-Prince 5(4) pair of ``scipy.integrate.RK45``, on a batch of states.

The pieces of one explicit Runge-Kutta step as scipy's RK45 takes it -- the tableau
(``C``, ``A``, ``B``, the error weights ``E`` and the dense-output matrix ``P``), the
step, the embedded error estimate and its RMS norm, the step-size controller and the
initial step -- applied to arrays of shape (n, M): one column per member of a batch.
A step's time ``t`` and size ``h`` are scalars (all members on a common grid) or arrays
of shape (M,) (one per member).

The step writes every stage into a preallocated :class:`Workspace` (the right-hand side
writes its derivative in place, ``f(t, Y, out)``): for a step common to all members, no
array is allocated per step.

All arithmetic is element by element: sums of a fixed number of terms in a fixed order,
never a matrix product (a BLAS may choose its summation order, or its vector kernels,
by the batch size).  So each column of a result is a function of its own column of the
arguments only: a member gets the same bits alone or in any batch.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import RK45

__all__ = [
    "A",
    "B",
    "C",
    "E",
    "P",
    "STAGES",
    "Workspace",
    "combine",
    "increment",
    "terms",
    "writing",
    "step",
    "error_norm",
    "rms_norm",
    "step_factor",
    "dense_coefficients",
    "dense",
    "dense_weights",
    "sample",
    "dense_weight_bounds",
    "initial_step",
]

#: The tableau of scipy's RK45: nodes C (6,), coefficients A (6, 5), weights B (6,),
#: error weights E (7,) (the last for the FSAL stage) and dense-output matrix P (7, 4).
C, A, B, E, P = (np.asarray(getattr(RK45, k), dtype=float) for k in "CABEP")
#: Stages of one step (the derivative at the step's end is one more, FSAL).
STAGES = RK45.n_stages
_C, _A, _B, _E, _P = (v.tolist() for v in (C, A, B, E, P))
_ERROR_EXPONENT = -1.0 / (RK45.error_estimator_order + 1)
# The constants of scipy's step-size controller (scipy.integrate._ivp.rk).
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0


class Workspace:
    """Preallocated arrays of one width (n, M) for :func:`step` and :func:`error_norm`.

    ``K`` is the list of the STAGES + 1 stage derivatives (``K[0]`` the derivative at the
    step's start, ``K[STAGES]`` the one at its end), views of one (STAGES + 1, n, M)
    ``buffer`` (in some order) that the right-hand side writes in place (write a new
    start into ``K[0]``, do not rebind it: :meth:`advance` swaps it with ``K[STAGES]``,
    which the next step overwrites).  :meth:`advance` makes the end of a step the start
    of the next without copying.

    Parameters
    ----------
    n : int
        Number of states.
    width : int
        Number of members M.
    """

    __slots__ = ("K", "buffer", "stage", "y_new", "tmp", "scale", "row", "width")

    def __init__(self, n: int, width: int) -> None:
        self._allocate(n, width)

    def _allocate(self, n: int, width: int) -> None:
        self.width = width
        self.buffer = np.empty((STAGES + 1, n, width))  # the stage derivatives, K's rows
        self.K = list(self.buffer)
        self.stage, self.y_new, self.tmp, self.scale = np.empty((4, n, width))
        self.row = np.empty(width)

    def keep(self, columns: np.ndarray) -> None:
        """Keep only ``columns`` (indices or a mask) of every array.

        Parameters
        ----------
        columns : ndarray of int or bool
            The members kept, as indices or a mask of shape (M,).
        """
        kept = [k[:, columns] for k in self.K]
        self._allocate(kept[0].shape[0], kept[0].shape[1])
        for k, values in zip(self.K, kept, strict=True):
            k[...] = values

    def advance(self) -> None:
        """The derivative at the step's end becomes the next step's first (a swap)."""
        K = self.K
        K[0], K[STAGES] = K[STAGES], K[0]


def combine(weights, K, out: np.ndarray, tmp: np.ndarray) -> np.ndarray:
    """``out = sum_s weights[s] K[s]``, term by term in the order of s (zero weights skipped).

    ``weights`` are floats, or arrays of shape (M,) (one weight per member, none
    skipped); ``K`` a sequence of arrays shaped like ``out``; ``tmp`` a scratch array of
    that shape.

    Parameters
    ----------
    weights : sequence of float or of ndarray
        One weight per stage.
    K : sequence of ndarray
        The stage derivatives.
    out, tmp : ndarray
        The result and scratch space, shaped like ``K[0]``.

    Returns
    -------
    ndarray
        ``out``.
    """
    first = True
    for w, k in zip(weights, K, strict=False):
        if isinstance(w, float) and w == 0.0:
            continue
        if first:
            np.multiply(k, w, out=out)
            first = False
        else:
            np.multiply(k, w, out=tmp)
            np.add(out, tmp, out=out)
    if first:
        out.fill(0.0)
    return out


def writing(fun):
    """A right-hand side ``fun(t, Y)`` that returns dx/dt as one that writes it,
    ``f(t, Y, out)``: what :func:`step` calls.

    Parameters
    ----------
    fun : callable
        ``fun(t, Y)`` returning dx/dt, shape (n, M).

    Returns
    -------
    callable
        ``f(t, Y, out)``, writing dx/dt into ``out``.
    """

    def into(t, Y, out):
        out[...] = fun(t, Y)

    return into


def increment(Y: np.ndarray, h, weights, K, out: np.ndarray, tmp: np.ndarray) -> np.ndarray:
    """``out = h sum_s weights[s] K[s] + Y`` (``h`` scalar or (M,)).

    ``weights`` are floats, or a ``Chain`` of them (``tmp`` is then not used).

    Parameters
    ----------
    Y : ndarray, shape (n, M)
        The step's start.
    h : float or ndarray, shape (M,)
        Step size [s].
    weights : sequence of float, or Chain
        One weight per stage.
    K : sequence of ndarray
        The stage derivatives, shaped like ``Y``.
    out, tmp : ndarray
        The result and scratch space, shaped like ``Y``.

    Returns
    -------
    ndarray
        ``out``.
    """
    chain = weights if isinstance(weights, Chain) else Chain(weights)
    chain.sum(h, K, out)
    np.add(out, Y, out=out)
    return out


def terms(weights) -> tuple[list, list]:
    """The nonzero ``weights`` and the indices of their stages.

    Parameters
    ----------
    weights : sequence of float
        One weight per stage.

    Returns
    -------
    tuple of (list, list)
        The nonzero weights and their stage indices.
    """
    pairs = [(w, s) for s, w in enumerate(weights) if w != 0.0]
    return [w for w, _ in pairs], [s for _, s in pairs]


class Chain:
    """A fixed weighted sum of stages, ``scale sum_s w_s K[s]``, in nested form.

    With the nonzero weights w_0 .. w_p-1 (stages j_0 .. j_p-1) and the ratios
    q_i = w_i / w_i+1, the sum is ``scale w_p-1 (K[j_p-1] + q_p-2 (K[j_p-2] + ... +
    q_0 K[j_0]))``: every operation but the first is in place on the result (an in-place
    ufunc on two arrays costs about half of one that writes a third array), one
    multiplication and one addition per term as the plain sum has, and the same rounding
    bound (each operation rounds a partial sum once).  The ratios of the fixed weights of
    the tableau lie within a factor 50 of 1.
    """

    __slots__ = ("stages", "ratios", "last")

    def __init__(self, weights) -> None:
        nonzero, self.stages = terms(weights)
        # (0-d arrays: a ufunc takes them faster than Python floats)
        self.ratios = [np.asarray(a / b) for a, b in zip(nonzero[:-1], nonzero[1:], strict=True)]
        self.last = nonzero[-1]

    def sum(self, scale, K, out: np.ndarray) -> np.ndarray:
        """``out = scale sum_s w_s K[s]`` (``scale`` a float or an array of shape (M,))."""
        stages, ratios = self.stages, self.ratios
        if ratios:
            np.multiply(K[stages[0]], ratios[0], out=out)
            for j, q in zip(stages[1:-1], ratios[1:], strict=True):
                np.add(out, K[j], out=out)
                np.multiply(out, q, out=out)
            np.add(out, K[stages[-1]], out=out)
            np.multiply(out, scale * self.last, out=out)
        else:
            np.multiply(K[stages[0]], scale * self.last, out=out)
        return out


_A_CHAINS = [None] + [Chain(row[:s]) for s, row in enumerate(_A) if s]
_B_CHAIN, _E_CHAIN = Chain(_B), Chain(_E)


def step(fun, t, h, Y: np.ndarray, ws: Workspace) -> np.ndarray:
    """One Dormand-Prince step from (t, Y) of size h; ``ws.K[0]`` holds dx/dt at (t, Y).

    ``fun(t, Y, out)`` writes dx/dt into ``out`` (see :func:`writing`).  Fills
    ``ws.K[1:]`` (the last is the derivative at the new point) and returns the 5th-order
    solution y(t + h) (the array ``ws.y_new``):

        K_s = f(t + C_s h, Y + h sum_{j<s} A_sj K_j),  y_new = Y + h sum_s B_s K_s.

    Every stage is written into the workspace: no array is allocated (for scalar h).

    Parameters
    ----------
    fun : callable
        ``fun(t, Y, out)``, writing dx/dt.
    t : float or ndarray, shape (M,)
        The step's start [s].
    h : float or ndarray, shape (M,)
        Step size [s].
    Y : ndarray, shape (n, M)
        The states at ``t``.
    ws : Workspace
        The preallocated arrays, ``ws.K[0]`` dx/dt at (t, Y).

    Returns
    -------
    ndarray, shape (n, M)
        The 5th-order solution at t + h (``ws.y_new``).
    """
    K, z = ws.K, ws.stage
    for s in range(1, STAGES):
        fun(t + _C[s] * h, increment(Y, h, _A_CHAINS[s], K, z, ws.tmp), K[s])
    y_new = increment(Y, h, _B_CHAIN, K, ws.y_new, ws.tmp)
    fun(t + h, y_new, K[STAGES])
    return y_new


def error_norm(h, Y: np.ndarray, y_new: np.ndarray, rtol: float, atol: float,
               ws: Workspace) -> np.ndarray:  # fmt: skip
    """The RMS norm of each member's scaled error estimate, shape (M,) (inf if not finite).

    As scipy's RK45: err = h sum_s E_s K_s, scaled by atol + rtol max(|Y|, |y_new|); a
    step passes the error test where the norm is below 1.  Computed in the workspace
    (``ws.row`` holds the result) as (sum_s (h E_s / rtol) K_s) / (max(|Y|, |y_new|) +
    atol / rtol), the same ratio with one pass less.

    Parameters
    ----------
    h : float or ndarray, shape (M,)
        Step size [s].
    Y, y_new : ndarray, shape (n, M)
        The states at the step's start and end.
    rtol, atol : float
        The relative and absolute tolerances.
    ws : Workspace
        The workspace of the step (its stages ``K``).

    Returns
    -------
    ndarray, shape (M,)
        The error norms (``ws.row``).
    """
    err, scale, other = ws.tmp, ws.scale, ws.stage
    _E_CHAIN.sum(h / rtol, ws.K, err)
    np.abs(Y, out=scale)
    np.abs(y_new, out=other)
    np.maximum(scale, other, out=scale)
    np.add(scale, atol / rtol, out=scale)
    np.divide(err, scale, out=err)
    return rms_norm(err, ws.row, squares=err)


def rms_norm(values: np.ndarray, out: np.ndarray | None = None,
             squares: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """Per-member RMS norm over axis 0 (rows summed in order), inf where not finite.

    ``out`` (M,) receives the norms; ``squares``, shaped like ``values``, the squares (it
    may be ``values`` itself, then overwritten); both new arrays by default.

    Parameters
    ----------
    values : ndarray, shape (n, M)
        One column per member.
    out : ndarray, shape (M,), optional
        Receives the norms.
    squares : ndarray, shape (n, M), optional
        Receives the squares.

    Returns
    -------
    ndarray, shape (M,)
        The norms.
    """
    squares = np.square(values, out=squares)
    total = np.empty(values.shape[1:]) if out is None else out
    if len(squares) > 1:
        np.add(squares[0], squares[1], out=total)
    else:
        total[...] = squares[0]
    for row in squares[2:]:
        np.add(total, row, out=total)
    np.divide(total, values.shape[0], out=total)
    e = np.sqrt(total, out=total)
    e[~np.isfinite(e)] = np.inf
    return e


def step_factor(e: np.ndarray, rejected: np.ndarray) -> np.ndarray:
    """scipy's factor for the next step size after a step of error norm ``e``.

    Accepted (e < 1): grow by min(10, 0.9 e^(-1/5)) (at most 1 right after a rejection);
    rejected: shrink by max(0.2, 0.9 e^(-1/5)).

    Parameters
    ----------
    e : ndarray, shape (M,)
        Error norms of the steps just taken.
    rejected : ndarray of bool, shape (M,)
        The members whose previous step was rejected.

    Returns
    -------
    ndarray, shape (M,)
        The factors of the next step sizes.
    """
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        proposal = SAFETY * e**_ERROR_EXPONENT
    grow = np.where(e == 0, MAX_FACTOR, np.minimum(MAX_FACTOR, proposal))
    grow = np.where(rejected, np.minimum(1.0, grow), grow)
    shrink = np.maximum(MIN_FACTOR, proposal)
    return np.where(e < 1.0, grow, shrink)


def dense_coefficients(K) -> np.ndarray:
    """Q[k] = sum_s P[s, k] K[s] of scipy's RK45 dense output: shape (4, n, M).

    Parameters
    ----------
    K : sequence of ndarray, shape (n, M)
        The stage derivatives of a step.

    Returns
    -------
    ndarray, shape (4, n, M)
        The coefficients Q.
    """
    Q = np.empty((P.shape[1], *K[0].shape))
    tmp = np.empty(K[0].shape)
    for k in range(P.shape[1]):
        combine([row[k] for row in _P], K, Q[k], tmp)
    return Q


def dense(t, t_old, h, y_old: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """scipy's RK45 dense output y(t_old + x h), x = (t - t_old)/h, member by member.

    ``t, t_old, h`` of shape (M,), ``y_old`` (n, M), ``Q`` (4, n, M); returns (n, M).
    Also on plain floats: one member's entry ``y_old`` and its four coefficients ``Q``.

    Parameters
    ----------
    t : float or ndarray, shape (M,)
        Times [s] inside the steps.
    t_old : float or ndarray, shape (M,)
        The steps' starts [s].
    h : float or ndarray, shape (M,)
        Step sizes [s].
    y_old : ndarray, shape (n, M)
        The states at ``t_old``.
    Q : ndarray, shape (4, n, M)
        :func:`dense_coefficients` of the steps.

    Returns
    -------
    ndarray, shape (n, M)
        The states at ``t``.
    """
    x = (t - t_old) / h
    power = x
    acc = Q[0] * power
    for q in Q[1:]:
        power = power * x
        acc = acc + q * power
    return y_old + h * acc


def dense_weights(x: float, h: float) -> list[float]:
    """Weights w_s of the dense output y(t_old + x h) = y_old + sum_s w_s K_s, for a step
    common to all members: w_s = h sum_k P[s, k] x^(k+1) (the interpolant of
    :func:`dense`, summed in the other order).

    Parameters
    ----------
    x : float
        Fraction of the step, 0 <= x <= 1.
    h : float
        Step size [s].

    Returns
    -------
    list of float
        One weight per stage.
    """
    p1, p2, p3, p4 = (x ** (k + 1) for k in range(P.shape[1]))
    return [h * math.fsum((a * p1, b * p2, c * p3, d * p4)) for a, b, c, d in _P]


def dense_weight_bounds() -> list[float]:
    """W_s = max over 0 <= x <= 1 of |sum_k P[s, k] x^(k+1)|: the dense output of a step
    stays within |y(t_old + x h) - y_old| <= h sum_s W_s |K_s| (row by row).

    Returns
    -------
    list of float
        One bound W_s per stage.
    """
    from .divergence import polynomial_peak

    return [polynomial_peak(np.concatenate(([0.0], row))) for row in P]


def sample(x: float, h: float, Y: np.ndarray, K, out: np.ndarray, tmp: np.ndarray) -> np.ndarray:
    """The dense output y(t_old + x h) = Y + sum_s w_s K_s of a step common to all members
    (:func:`dense_weights`), into ``out`` (``tmp`` a scratch array shaped like ``Y``).

    The sum is taken in the nested form of ``Chain`` when no nonzero weight is
    below 1e-8 of the largest (the ratios then cannot overflow), else term by term.

    Parameters
    ----------
    x : float
        Fraction of the step, 0 <= x <= 1.
    h : float
        Step size [s].
    Y : ndarray, shape (n, M)
        The states at the step's start.
    K : sequence of ndarray
        The stage derivatives, shaped like ``Y``.
    out, tmp : ndarray
        The result and scratch space, shaped like ``Y``.

    Returns
    -------
    ndarray
        ``out``.
    """
    weights = dense_weights(x, h)
    sizes = [abs(w) for w in weights if w != 0.0]
    if sizes and min(sizes) > 1e-8 * max(sizes):
        Chain(weights).sum(1.0, K, out)
    else:
        combine(weights, K, out, tmp)
    return np.add(out, Y, out=out)


def initial_step(fun, t0, Y, F, t_bound, max_step, rtol, atol) -> np.ndarray:
    """scipy's select_initial_step, for each member (times ``t0`` scalar or of shape (M,)).

    Parameters
    ----------
    fun : callable
        ``fun(t, Y)`` returning dx/dt, shape (n, M).
    t0 : float or ndarray, shape (M,)
        Initial times [s].
    Y, F : ndarray, shape (n, M)
        The initial states and their derivatives.
    t_bound : float
        The end of the integration [s].
    max_step : float
        Largest step [s].
    rtol, atol : float
        The relative and absolute tolerances.

    Returns
    -------
    ndarray, shape (M,)
        The initial step sizes [s].
    """
    span = t_bound - t0
    scale = atol + np.abs(Y) * rtol
    d0, d1 = rms_norm(Y / scale), rms_norm(F / scale)
    h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / np.maximum(d1, 1e-300))
    h0 = np.minimum(h0, span)
    F1 = fun(t0 + h0, Y + h0 * F)
    d2 = rms_norm((F1 - F) / scale) / h0
    dmax = np.maximum(d1, d2)
    h1 = np.where(
        (d1 <= 1e-15) & (d2 <= 1e-15),
        np.maximum(1e-6, h0 * 1e-3),
        (0.01 / np.maximum(dmax, 1e-300)) ** (1.0 / (RK45.error_estimator_order + 1)),
    )
    return np.minimum(np.minimum(np.minimum(100 * h0, h1), span), max_step)
