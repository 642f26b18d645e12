"""The tracking errors of a run between its samples: their largest values over the settling
window, step by step.

The verdict "converged" (:mod:`bbtool.base.convergence`) bounds |x - x*(t)| over the whole
settling window [t_end - W, t_end], not only at the samples of the run.  A solver step is
a polynomial in the step's fraction s (its dense output); the nominal x*(t) is smooth (a
verified piecewise polynomial, :mod:`bbtool.base.schedule`).  On each step that reaches
into the window the error e(s) = x(s) - x*(s) of r, r_dot, theta and theta_dot is
interpolated through :data:`NODES` Chebyshev-Lobatto points of the step's part in the
window (a polynomial of degree ``NODES - 1``: the dense output's own, degree 4 for RK45, is
reproduced exactly; the nominal's interpolation error over a step of at most 0.05 s is
below 1e-9 of its size), and its maximum on the step is taken exactly at the end points
and the roots of its derivative (:func:`bbtool.sim.divergence.polynomial_peak`), as the
divergence test does for the limits.  So the verdict does not depend on the spacing of the
samples.  A step whose bound sum_k |c_k| of the interpolant stays within the tolerance
needs no roots.
"""

from __future__ import annotations

import math

import numpy as np

from ..base.convergence import ERROR_QUANTITIES, TRACKING_TOLERANCE
from .divergence import _critical_points
from .dopri import dense_coefficients as _dense_coefficients

__all__ = [
    "NODES",
    "step_nodes",
    "window_peaks",
    "outputs_function",
    "hermite_coefficients",
    "peaks_report",
    "WindowPeaks",
]

#: Interpolation points per step of the error's polynomial (its degree plus one).
NODES = 9

#: The points in [0, 1] (Chebyshev-Lobatto: both ends included).
_S = 0.5 - 0.5 * np.cos(np.pi * np.arange(NODES) / (NODES - 1))


def step_nodes(t_old: float, t: float, start: float) -> tuple[float, float, np.ndarray]:
    """The part [a, t] of a step [t_old, t] in the window from ``start`` [s], and its
    :data:`NODES` interpolation times (a = max(t_old, start)).

    Parameters
    ----------
    t_old, t : float
        The step's ends [s].
    start : float
        The window's start [s].

    Returns
    -------
    tuple of (float, float, ndarray)
        ``(a, t, nodes)``: the part's ends [s] and its interpolation times [s].
    """
    a = max(float(t_old), float(start))
    return a, float(t), a + _S * (float(t) - a)


def window_peaks(steps, start: float, outputs_at, output_labels) -> dict | None:
    """max |x - x*(t)| over the window from ``start`` [s], of each tracked quantity.

    Parameters
    ----------
    steps : sequence of (t_old, t, dense)
        The solver's steps that reach into the window; ``dense(times)`` gives the state
        (n, K) at times (K,) within the step.
    start : float
        The window's start [s] (:func:`bbtool.base.convergence.settling_times`).
    outputs_at : callable
        ``outputs_at(times (K,), states (n, K))``: the loop's outputs (noutputs, K).
    output_labels : sequence of str
        Their names (the loop's outputs must include r, r_dot, theta, theta_dot and their
        nominals r_ref, r_ref_dot, theta_ref, theta_ref_dot).

    Returns
    -------
    dict or None
        ``{"max_abs_error": {name: value}, "t": {name: time}}`` in the order of
        :data:`bbtool.base.convergence.ERROR_QUANTITIES` [SI units, s]: exact on every step
        whose interpolant may reach the tolerance; on the others (within tolerance) the
        largest value at the nodes.  None without steps in the window.
    """
    inside = [step for step in steps if step[1] > start]
    if not inside:
        return None
    parts = [step_nodes(t_old, t, start) for t_old, t, _ in inside]
    times = np.concatenate([nodes for _, _, nodes in parts])
    states = np.hstack([np.asarray(dense(nodes), dtype=float).reshape(-1, NODES)
                        for (_, _, nodes), (_, _, dense) in zip(parts, inside, strict=True)])
    labels = list(output_labels)
    y = np.asarray(outputs_at(times, states), dtype=float)
    errors = np.stack([y[labels.index(x)] - y[labels.index(ref)]
                       for x, ref in ERROR_QUANTITIES.items()])  # fmt: skip (4, K)
    count = len(parts)
    by_step = errors.reshape(4, count, NODES)
    # the interpolants of every step and quantity at once: coefficients (NODES, 4 * count)
    c = np.polynomial.polynomial.polyfit(_S, by_step.reshape(4 * count, NODES).T, NODES - 1)
    c = c.reshape(NODES, 4, count)
    tolerances = np.array([TRACKING_TOLERANCE[k] for k in ERROR_QUANTITIES])
    with np.errstate(invalid="ignore"):
        bound = np.abs(c).sum(axis=0)  # (4, count)
        node_peak = np.abs(by_step).max(axis=2)
        node_index = np.abs(by_step).argmax(axis=2)
    peak, where = node_peak.copy(), _S[node_index]
    q, j = np.nonzero(~(bound < tolerances[:, None]))
    if q.size:
        finite = np.isfinite(c[:, q, j]).all(axis=0)
        value, x = np.full(q.size, np.inf), np.zeros(q.size)
        ones = np.ones(int(finite.sum()))
        part = c[:, q[finite], j[finite]]
        value[finite], x[finite] = _largest_of_many(part, np.zeros_like(ones), ones)
        higher = value > peak[q, j]
        peak[q[higher], j[higher]], where[q[higher], j[higher]] = value[higher], x[higher]
    best = np.argmax(np.where(np.isfinite(peak), peak, np.inf), axis=1)
    ends = np.array([parts[j][:2] for j in best])  # (4, 2): the best steps' parts
    when = ends[:, 0] + where[np.arange(4), best] * (ends[:, 1] - ends[:, 0])
    return peaks_report(peak[np.arange(4), best], when)


def _largest(c: np.ndarray, lo: float = 0.0, hi: float = 1.0) -> tuple[float, float]:
    """max |p(x)| over [lo, hi] of a polynomial ``c`` (coefficients, lowest degree first),
    exactly: at the ends and the critical points between; and where it is taken."""
    points = _critical_points(c)
    points = np.concatenate(([lo], points[(points >= lo) & (points <= hi)], [hi]))
    values = np.abs(np.polynomial.polynomial.polyval(points, c))
    k = int(np.argmax(values))
    return float(values[k]), float(points[k])


#: max over [0, 1] of s - s^k, k = 0 .. NODES - 1 (0 for k < 2): the chord bound's weights.
_CHORD_WEIGHTS = np.array([0.0, 0.0, *((k - 1) * k ** (-k / (k - 1)) for k in range(2, NODES))])


def _chord_bound(c: np.ndarray) -> np.ndarray:
    """An upper bound of max |p(s)| over [0, 1] of polynomials ``c`` (NODES, ...) (monomial
    coefficients in s, lowest first), tight where they are nearly straight: p is its chord
    p(0) (1 - s) + p(1) s plus sum_{k >= 2} c_k (s^k - s), and 0 <= s - s^k <= the weight
    of k.  Enlarged by a few ulp for the rounding of the sums."""
    ends = np.maximum(np.abs(c[0]), np.abs(c.sum(axis=0)))
    bend = np.tensordot(_CHORD_WEIGHTS, np.abs(c), axes=1)
    bound = ends + bend
    return bound * (1.0 + 1e-12) + 1e-300


def _monotone(c: np.ndarray) -> np.ndarray:
    """Whether polynomials ``c`` (NODES, ...) are monotone on [0, 1], certified by
    |p'(s)| >= |c_1| - sum_{k >= 2} k |c_k| > 0 (with a margin for rounding)."""
    k = np.arange(2, c.shape[0]).reshape(-1, *([1] * (c.ndim - 1)))
    return np.abs(c[1]) > (k * np.abs(c[2:])).sum(axis=0) * (1.0 + 1e-12) + 1e-300


def _largest_of_many(c: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple:
    """:func:`_largest` of many polynomials at once, bit for bit: ``c`` (d + 1, K), ``lo``,
    ``hi`` (K,); returns the maxima and where they are taken, each (K,).

    The critical points are the eigenvalues of the same companion matrices ``numpy.roots``
    builds, computed as one stack; a polynomial whose derivative has a zero leading or
    constant coefficient (where ``numpy.roots`` trims) goes through :func:`_largest`."""
    degree = c.shape[0] - 1
    d = np.arange(1, degree + 1)[:, None] * c[1:]  # p' lowest degree first, (d, K)
    value, where = np.empty(c.shape[1]), np.empty(c.shape[1])
    plain = (d[-1] != 0.0) & (d[0] != 0.0) & np.isfinite(c).all(axis=0)
    for k in np.flatnonzero(~plain):
        value[k], where[k] = _largest(c[:, k], lo[k], hi[k])
    k = np.flatnonzero(plain)
    if not k.size:
        return value, where
    p = d[::-1, k].T  # highest degree first, (M, d)
    n = degree - 1
    A = np.zeros((k.size, n, n))
    A[:, 1:, :-1] = np.eye(n - 1)
    A[:, 0, :] = -p[:, 1:] / p[:, :1]
    found = np.linalg.eigvals(A)  # (M, n)
    scale = np.maximum(1.0, np.abs(found).max(axis=1, keepdims=True))
    roots = found.real
    inner = (np.abs(found.imag) <= 1e-6 * scale) & (roots > 0.0) & (roots < 1.0)
    roots = np.sort(np.where(inner, roots, np.inf), axis=1)
    l, h = lo[k][:, None], hi[k][:, None]
    points = np.concatenate([l, np.zeros_like(l), roots, np.ones_like(l), h], axis=1)
    keep = (points >= l) & (points <= h)
    keep[:, 0] = keep[:, -1] = True
    x = np.where(keep, points, 0.0)
    values = c[-1, k][:, None] + x * 0
    for i in range(2, degree + 2):  # Horner, as numpy.polynomial.polynomial.polyval
        values = c[-i, k][:, None] + values * x
    values = np.where(keep, np.abs(values), -np.inf)
    best = np.argmax(values, axis=1)
    rows = np.arange(k.size)
    value[k], where[k] = values[rows, best], x[rows, best]
    return value, where


def outputs_function(system, params: dict | None = None, inputs_at=None):
    """``outputs_at(times, states)`` of a system, for :func:`window_peaks`: all samples at
    once for a fused system (:meth:`bbtool.sim.fused.EvaluationPlan.sample_outputs`),
    else ``system.output`` sample by sample; for a system with inputs ``inputs_at(times)``
    gives them (ninputs, K) (None without it).

    Parameters
    ----------
    system : NonlinearIOSystem
        The loop.
    params : dict, optional
        Its parameters.
    inputs_at : callable, optional
        ``inputs_at(times (K,))``: the loop's inputs (ninputs, K), for a loop with inputs.

    Returns
    -------
    callable or None
        ``outputs_at(times (K,), states (n, K))`` returning the outputs (noutputs, K).
    """
    if system.ninputs and inputs_at is None:
        return None
    params = dict(params or {})

    def inputs(times):
        return inputs_at(times) if system.ninputs else np.zeros((0, times.size))

    plan = getattr(system, "plan", None)
    if plan is not None and hasattr(plan, "sample_outputs"):
        merged = {**system.params, **params}

        def at_once(times, states):
            return plan.sample_outputs(times, states, inputs(times), merged)

        return at_once

    def one_by_one(times, states):
        u = inputs(times)
        return np.stack([np.asarray(system.output(t, x, u[:, k], params=params), dtype=float)
                         for k, (t, x) in enumerate(zip(times.tolist(), states.T, strict=True))],
                        axis=1)  # fmt: skip

    return one_by_one


def peaks_report(peak, when) -> dict:
    """One run's row of :attr:`WindowPeaks.peak` and :attr:`WindowPeaks.when` (4,) as
    :func:`window_peaks` gives them: ``{"max_abs_error": {name: value}, "t": {name:
    time}}`` [SI units, s].

    Parameters
    ----------
    peak : array_like, shape (4,)
        The largest errors found (r [m], r_dot [m/s], theta [rad], theta_dot [rad/s]).
    when : array_like, shape (4,)
        Their times [s] (NaN where none was taken).

    Returns
    -------
    dict
        ``{"max_abs_error": {...}, "t": {...}}`` by quantity name.
    """
    return {"max_abs_error": dict(zip(ERROR_QUANTITIES, np.asarray(peak).tolist(), strict=True)),
            "t": dict(zip(ERROR_QUANTITIES, np.asarray(when).tolist(), strict=True))}


def hermite_coefficients(h, y0, f0, y1, f1) -> np.ndarray:
    """The cubic Hermite interpolant of a step of size ``h`` [s] (states ``y0``, ``y1`` and
    derivatives ``f0``, ``f1`` at its ends, (n, M)) in the form of a dense output,
    y(x) = y0 + h sum_k Q_k x^(k+1): ``Q`` (4, n, M), Q_3 = 0.

    Parameters
    ----------
    h : float or ndarray
        The step size [s].
    y0, f0 : ndarray, shape (n, M)
        The states and their derivatives at the step's start.
    y1, f1 : ndarray, shape (n, M)
        The states and their derivatives at its end.

    Returns
    -------
    ndarray, shape (4, n, M)
        The coefficients Q_k.
    """
    Q = np.zeros((4, *np.shape(y0)))
    with np.errstate(invalid="ignore", over="ignore"):
        slope = (y1 - y0) / h
        Q[0] = f0
        Q[1] = 3.0 * slope - 2.0 * f0 - f1
        Q[2] = f0 + f1 - 2.0 * slope
    return Q


#: 4/27 rounded up: the largest weight of an end's slope in a cubic Hermite interpolant.
_HERMITE_WEIGHT = (4.0 / 27.0) * (1.0 + 1e-12)


def _hermite_nominal(c: np.ndarray) -> tuple:
    """The nominal's interpolants ``c`` (NODES, 4, S) in a step's fraction, their values
    and slopes at the steps' ends, and a bound of |H_n - n| over each step, H_n the cubic
    Hermite interpolant of n from those ends (sum of the sizes of the difference's
    monomial coefficients): the parts of :meth:`WindowPeaks.hermite_step`'s bound that do
    not depend on the members."""
    at_end = c.sum(axis=0)
    slope_end = (np.arange(NODES)[:, None, None] * c).sum(axis=0)
    residual = np.abs(c[4:]).sum(axis=0)
    residual += np.abs(3.0 * (at_end - c[0]) - 2.0 * c[1] - slope_end - c[2])
    residual += np.abs(2.0 * (c[0] - at_end) + c[1] + slope_end - c[3])
    return c, at_end, slope_end, residual * (1.0 + 1e-12)


def _take(a: np.ndarray, columns) -> np.ndarray:
    """The ``columns`` of a nominal's array (last axis), or the array itself if it is one
    column for all members."""
    return a if a.shape[-1] == 1 else a[..., columns]


def _values_at(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The polynomials ``c`` (NODES, 4, M) at each column's ``x`` (M,): (4, M) (at x = 1,
    the sum of the coefficients)."""
    if (x >= 1.0).all():
        return c.sum(axis=0)
    out = c[-1].copy()
    for k in c[-2::-1]:  # Horner's rule
        out *= x
        out += k
    return np.where(x >= 1.0, c.sum(axis=0), out)


class WindowPeaks:
    """max |x - x*(t)| over the settling window of every member of a batch, step by step:
    the batch engines' counterpart of :func:`window_peaks`.

    Each accepted step that reaches into the window [``start``, t_end] gives, per member,
    its dense output y(x) = y_old + h sum_k Q_k x^(k+1) (rows r, r_dot, theta, theta_dot)
    and the nominal's interpolant through :data:`NODES` points of the step, so the error
    e(x) = y(x) - x*(x) is one polynomial per member and quantity.  A member whose bound
    |e(0)| + h sum_s W_s |K_s| + (the nominal's variation over the step) stays below both
    the tolerance and its largest error so far is cleared without more work; for the
    others the error is taken at the step's end and exactly at the critical points of e on
    the step's part in the window.

    The fixed-step engines (:func:`bbtool.sim.fixed_step.simulate_on_grid`, the sampled
    loop's plant steps) give their steps' cubic Hermite interpolants the same way
    (:meth:`hermite_step`, :func:`hermite_coefficients`).

    Each member may have a window of its own, [``start[i]``, ``end[i]``], and a nominal of
    its own (``by_member``): the members of one batch of different maneuvers
    (:func:`bbtool.loops.maneuvers.simulate_maneuvers`), each judged as its own run would be.

    :attr:`peak` (B, 4) [SI units] is, per member, the largest error found that way: the
    exact maximum over the window wherever it may exceed the tolerance (so the verdict
    between samples is exact, and a run beyond a tolerance reports by how much), a lower
    bound where it stays within; :attr:`when` (B, 4) [s] the time of that error (NaN while
    none was taken).

    Parameters
    ----------
    nb : int
        Number of members B.
    start : float or array_like, shape (B,)
        The window's start [s], of every member or of each.
    nominal : callable
        ``nominal(times (K,))``: x*(t), rows r, r_dot, theta, theta_dot, shape (4, K); with
        ``by_member``, ``nominal(times (K,), members (K,))``: each member's own.
    end : float or array_like, shape (B,), optional
        The window's end [s] (default: the end of the integration).
    by_member : bool, optional
        Whether each member has a nominal of its own (:meth:`common_step` and
        :meth:`own_steps`; the fixed-step :meth:`hermite_step` takes one nominal for all).
    """

    def __init__(self, nb: int, start, nominal, *, end=None, by_member: bool = False) -> None:
        #: ``nominal(times (K,))``: x*(t) rows r, r_dot, theta, theta_dot, shape (4, K).
        self.nominal, self.by_member = nominal, bool(by_member)
        #: Each member's window [s], shapes (B,).
        self.starts = np.broadcast_to(np.asarray(start, dtype=float), (nb,)).copy()
        self.ends = np.broadcast_to(np.asarray(math.inf if end is None else end, dtype=float),
                                    (nb,)).copy()  # fmt: skip
        #: The earliest start [s]: no step ending before it reaches a window.
        self.start = float(self.starts.min()) if nb else float(np.min(start))
        self.peak = np.zeros((nb, 4))
        self.when = np.full((nb, 4), np.nan)
        self._carry = None  # (the end of the last fixed step and its size [s])
        self._buffers = None
        self.tolerances = np.array([TRACKING_TOLERANCE[k] for k in ERROR_QUANTITIES])
        # max(tolerance, peak) of every member (4, B): a step whose bound stays below it
        # changes nothing
        self._limits = np.repeat(self.tolerances[:, None], nb, axis=1)

    def common_step(self, index, going, t: float, h: float, Y, K, reach: float) -> None:
        """A step (t, h) common to the columns of ``Y`` (n, M), the states at t, and of the
        stage derivatives ``K``: members ``index`` (M,), those where ``going`` (M,) holds
        accepted it; ``reach`` = sum_s W_s (:func:`bbtool.sim.dopri.dense_weight_bounds`).

        Parameters
        ----------
        index : ndarray of int, shape (M,)
            Positions of the columns in the batch.
        going : ndarray of bool, shape (M,)
            The columns that accepted the step.
        t : float
            The step's start [s].
        h : float
            Step size [s].
        Y : ndarray, shape (n, M)
            The states at ``t``.
        K : sequence of ndarray, shape (n, M)
            The stage derivatives.
        reach : float
            sum_s W_s of the dense output's weights.
        """
        if t + h <= self.start or not index.size:
            return
        going = going & self._in_window(index, t, h)
        nominal = self._nominal_coefficients(t + _S * h, index)  # (NODES, 4, 1 or M)
        with np.errstate(invalid="ignore", over="ignore"):
            speed = np.abs(K[0][:4])
            for k in K[1:]:
                np.maximum(speed, np.abs(k[:4]), out=speed)
            speed *= h * reach
            speed += np.abs(Y[:4] - nominal[0])
            speed += np.abs(nominal[1:]).sum(axis=0)  # (the bound of |e| over the step)
            open_ = going & ~(speed < self._limits[:, index]).all(axis=0)
        columns = np.flatnonzero(open_)
        if not columns.size:
            return
        Q = _dense_coefficients([k[:4, columns] for k in K])
        self._exact(index[columns], t, h, Y[:4, columns], Q, _take(nominal, columns),
                    speed[:, columns])  # fmt: skip

    def nominal_table(self, t_old, h) -> tuple:
        """The nominal (one for all members) on steps (``t_old``, ``h``: (S,) [s]) known in
        advance, for :meth:`hermite_step`: its interpolants (NODES, 4, S), and their values,
        slopes and Hermite residual bounds (4, S) (:func:`_hermite_nominal`).

        Parameters
        ----------
        t_old : array_like, shape (S,)
            The steps' starts [s].
        h : array_like, shape (S,)
            Their sizes [s].

        Returns
        -------
        tuple
            ``(coefficients, at_end, slope_end, residual)``.
        """
        t_old, h = np.asarray(t_old, dtype=float), np.asarray(h, dtype=float)
        return _hermite_nominal(self._nominal_coefficients(t_old + _S[:, None] * h, None))

    def hermite_step(self, index, alive, t: float, h: float, ends, nominal=None,
                     carry: bool = True) -> None:
        """A step (t, h) [s] of a fixed-step engine common to the columns of its ``ends``
        (y0, f0, y1, f1): the states (n, M) at t and t + h and their derivatives, whose
        cubic Hermite interpolant is the step's dense output; members ``index`` (M,), those
        where ``alive`` (M,) holds are still running (None: all).  ``nominal``: the step's column of
        :meth:`nominal_table` (each array's last axis of length 1), computed if not given.
        ``carry``: the step's start is the previous step's end, state and slope (False
        where the right-hand side changes there, a held torque).

        Parameters
        ----------
        index : ndarray of int, shape (M,)
            The members of the columns.
        alive : ndarray of bool, shape (M,), or None
            The members still running (None: all).
        t, h : float
            The step's start and size [s].
        ends : tuple of ndarray
            ``(y0, f0, y1, f1)``, each (n, M).
        nominal : tuple, optional
            The step's column of :meth:`nominal_table`.
        carry : bool, optional
            Whether the step starts where the previous one ended.
        """
        if t + h <= self.start or not index.size:
            return
        if nominal is None:
            nominal = _hermite_nominal(self._nominal_coefficients(t + _S * h, index))
        coefficients, at_end, slope_end, residual = nominal
        y0, f0, y1, f1 = (a[:4] for a in ends)
        # e(s) = H(s) + (H_n(s) - n(s)): H the Hermite cubic of the errors e and slopes d at
        # the ends, |H| <= max(|e_0|, |e_1|) + 4/27 (|d_0| + |d_1|) (the weights of e_0, e_1
        # are >= 0 and sum to 1, those of d_0, d_1 at most 4/27); H_n - n within ``residual``
        # (the slopes' terms are kept times 4/27, in buffers reused from step to step)
        buffers = self._buffers_of(y0.shape)
        e1, d1, bound = buffers["e"][1], buffers["d"][1], buffers["bound"]
        with np.errstate(invalid="ignore", over="ignore"):
            e0, d0 = self._start_of(t, y0, f0, h, coefficients, buffers, carry)
            np.subtract(y1, at_end, out=e1)
            np.abs(e1, out=e1)
            np.multiply(f1, h * _HERMITE_WEIGHT, out=d1)
            d1 -= slope_end * _HERMITE_WEIGHT
            np.abs(d1, out=d1)
            np.add(d0, d1, out=bound)
            np.maximum(e0, e1, out=buffers["ends"])
            bound += buffers["ends"]  # (the bound of |e| over the step, but the residual)
            inside = np.less(bound, self._limits[:, index] - residual,
                             out=buffers["inside"]).all(axis=0)  # fmt: skip
        self._carry = (t + h, h)
        buffers["e"].reverse()
        buffers["d"].reverse()
        if alive is not None:
            inside |= ~alive
        inside |= ~self._in_window(index, t, h)
        columns = np.flatnonzero(~inside)
        if columns.size:
            Q = hermite_coefficients(h, y0[:, columns], f0[:, columns], y1[:, columns],
                                     f1[:, columns])  # fmt: skip
            self._exact(index[columns], t, h, y0[:, columns], Q, _take(coefficients, columns),
                        bound[:, columns] + _take(residual, columns))  # fmt: skip

    def _buffers_of(self, shape) -> dict:
        """The work arrays of :meth:`hermite_step` for columns of ``shape`` (4, M)."""
        if self._buffers is None or self._buffers["bound"].shape != shape:
            self._buffers = {"e": [np.empty(shape), np.empty(shape)],
                             "d": [np.empty(shape), np.empty(shape)],
                             "bound": np.empty(shape), "ends": np.empty(shape),
                             "inside": np.empty(shape, dtype=bool)}  # fmt: skip
            self._carry = None
        return self._buffers

    def _start_of(self, t: float, y0, f0, h: float, nominal, buffers, carry: bool):
        """|e| and 4/27 |d|, d = h (f - n'), at a step's start: the previous step's end when
        it ended at t with the same columns (and ``carry``), else from the states ``y0`` and
        slopes ``f0``."""
        e, d = buffers["e"][0], buffers["d"][0]
        last = self._carry
        if carry and last is not None and abs(last[0] - t) <= 1e-12 * (1.0 + abs(t)):
            if h != last[1]:
                d *= h / last[1]
            return e, d
        np.subtract(y0, nominal[0], out=e)
        np.abs(e, out=e)
        np.multiply(f0, h * _HERMITE_WEIGHT, out=d)
        d -= nominal[1] * _HERMITE_WEIGHT
        np.abs(d, out=d)
        return e, d

    def own_steps(self, index, t_old, h, y_old, Q) -> None:
        """Steps of their own (``t_old``, ``h`` (M,) [s], ``y_old`` (n, M), dense
        coefficients ``Q`` (4, n, M)) of the members ``index``.

        Parameters
        ----------
        index : ndarray of int, shape (M,)
            Positions of the members in the batch.
        t_old, h : ndarray, shape (M,)
            The steps' starts and sizes [s].
        y_old : ndarray, shape (n, M)
            The states at ``t_old``.
        Q : ndarray, shape (4, n, M)
            The dense output's coefficients.
        """
        keep = np.flatnonzero(self._in_window(index, t_old, h))
        if not keep.size:
            return
        t_old, h, y_old, Q = t_old[keep], h[keep], y_old[:4, keep], Q[:, :4, keep]
        nominal = self._nominal_coefficients(t_old + _S[:, None] * h, index[keep])
        with np.errstate(invalid="ignore", over="ignore"):
            bound = (np.abs(y_old - nominal[0]) + h * np.abs(Q).sum(axis=0)
                     + np.abs(nominal[1:]).sum(axis=0))  # fmt: skip
            open_ = np.flatnonzero(~(bound < self._limits[:, index[keep]]).all(axis=0))
        if open_.size:
            self._exact(index[keep[open_]], t_old[open_], h[open_], y_old[:, open_],
                        Q[:, :, open_], nominal[:, :, open_], bound[:, open_])  # fmt: skip

    def _in_window(self, index, t_old, h) -> np.ndarray:
        """Which steps [t_old, t_old + h] of the members ``index`` reach into their windows."""
        return (t_old + h > self.starts[index]) & (t_old < self.ends[index])

    def _nominal_coefficients(self, times: np.ndarray, index) -> np.ndarray:
        """The nominal's interpolant through the nodes ``times`` (NODES,) of a common step
        or (NODES, M) of each member's, in the step's fraction: monomial coefficients
        (NODES, 4, 1) or (NODES, 4, M) (of each of the members ``index`` with a nominal by
        member)."""
        flat = np.asarray(times, dtype=float).reshape(NODES, -1)
        if self.by_member:
            flat = np.broadcast_to(flat, (NODES, len(index)))
            values = np.asarray(self.nominal(flat.ravel(), np.tile(index, NODES)), dtype=float)
        else:
            values = np.asarray(self.nominal(flat.ravel()), dtype=float)  # (4, NODES * M)
        by_node = values.reshape(4, NODES, -1).transpose(1, 0, 2)  # (NODES, 4, M)
        c = np.polynomial.polynomial.polyfit(_S, by_node.reshape(NODES, -1), NODES - 1)
        return c.reshape(NODES, 4, -1)

    def _exact(self, index, t, h, y_old, Q, nominal, bound) -> None:
        """The error polynomials of the members ``index`` on their steps (``t``, ``h``:
        floats or (M,) [s]): their values at the ends of the steps' parts in the windows, and
        their exact maxima on those parts where the ``bound`` (4, M) of the step reaches
        max(tolerance, the largest error found so far)."""
        c = -np.broadcast_to(nominal, (NODES, 4, index.size)).copy()  # (NODES, 4, M)
        c[0] += y_old
        c[1:5] += h * Q
        t_all = np.broadcast_to(t, index.shape)
        h_all = np.broadcast_to(h, index.shape)
        x_start = np.maximum(0.0, (self.starts[index] - t_all) / h_all)
        x_end = np.minimum(1.0, (self.ends[index] - t_all) / h_all)
        with np.errstate(invalid="ignore", over="ignore"):
            end = np.abs(_values_at(c, x_end)).T  # (M, 4)
            end[~np.isfinite(end)] = np.inf
        peak, when = self.peak[index], self.when[index]
        later = ~(end <= peak)
        when[later] = np.broadcast_to((t_all + x_end * h_all)[:, None], end.shape)[later]
        peak = np.where(later, end, peak)
        limit = np.maximum(self.tolerances, peak)
        with np.errstate(invalid="ignore", over="ignore"):
            tight = _chord_bound(c).T  # (M, 4)
            start = np.abs(_values_at(c, x_start)).T
            # a monotone error takes its largest |value| at the part's ends, both <= peak
            settled = _monotone(c).T & (start <= peak)
        open_ = np.isfinite(peak) & ~(bound.T < limit) & ~(tight < limit) & ~settled
        m, q = np.nonzero(open_)
        if m.size:
            value, x = _largest_of_many(c[:, q, m], x_start[m], x_end[m])
            higher = value > peak[m, q]
            m, q, value, x = m[higher], q[higher], value[higher], x[higher]
            peak[m, q], when[m, q] = value, t_all[m] + x * h_all[m]
        self.peak[index], self.when[index] = peak, when
        self._limits[:, index] = np.maximum(self.tolerances, peak).T
