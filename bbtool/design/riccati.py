"""Riccati differential equations along the nominal: the common machinery of the
time-varying LQR and the Kalman-Bucy filter (:mod:`bbtool.design.lqr`).

Both designs solve, for the LTV system (A(t), b(t), c) of eq. (8) (n = 4 states), or the
LQR for the system augmented with the integral of r - r* (:mod:`bbtool.design.integral`, n = 5),
one equation of the form

    dP/ds = F P + P F^T + Q - P g g^T P / s_w,                          (R)

with the *filter* form F = A, g = c^T, s_w = V, Q = W forward in time t, and the
*control* form F = A^T, g = b, s_w = R, Q = Q backward in time (with s = -t, (R) is
-dP/dt = A^T P + P A - P b R^-1 b^T P + Q).  The two are dual: one function,
:func:`riccati_rate`, states both; the integrator uses its packed form
:class:`PackedRate` (affine in the table entries of eq. (8), tested equal to it).

Where the nominal is at rest (for the paper's maneuver, outside [t_i, t_f]), A and b are
constant and the stabilizing solution P_bar of the algebraic Riccati equation (ARE) of
the rest point is an equilibrium of (R).  The integration starts at the end of the moving
window where the reference is at rest, periodic or ends (t_f for the control form, t_i for
the filter form), from

* the ARE solution of the rest point there (or, for a reference that ends there, of its
  linearization frozen at the end: the stationary design the gains join);
* for a reference periodic after t_f (the control form), the *periodic* solution of (R)
  over one period, the limit of an infinite horizon: (R) is integrated over that period
  again and again until its end value repeats to :data:`PERIODIC` (the error bound is
  stated in :func:`integrate_riccati`),

across the maneuver, and on: into the next rest interval until P is back at that rest
point's ARE solution (relative distance below :data:`SETTLED`), or period after period of
a periodic reference until P repeats (the filter form), or to the end of a reference that
ends.  The solution is therefore defined on the whole time axis: constant before its
first table time and constant or periodic after its last.  For t_end >= t_f this is
exactly the LQR with P(t_end) = P_bar(t_end), for a periodic reference the LQR of an
infinite horizon (to 1e-9), and for t_i >= 0 the filter with P(0) = P_bar(0); the horizon
does not matter.

The integration is on the n (n + 1) / 2 unique entries of the symmetric P (10 for the
4-state system of eq. (8), 15 with the integral state of :mod:`bbtool.design.integral`; symmetry
exact by construction) with LSODA (``scipy.integrate.solve_ivp``: Adams, switching to BDF when
the problem turns stiff, e.g. for very small R or V) at rtol 1e-10, with the exact
Jacobian of (R), in legs: the periods of a periodic start, across the maneuver, then the
tail with a terminal event where P has settled (or the periods of a periodic finish).
Every accepted step is checked for positive definiteness and
boundedness; the result is served by verified :class:`bbtool.base.schedule.Schedule` tables
(with an edge between consecutive legs), which reproduce the integrated solution to
:data:`TABLE_RTOL` of each entry's magnitude.  No python-control here: the boundary values
are the stable invariant subspaces of the Hamiltonian matrices, refined by Newton steps
(:func:`stabilizing_are`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from types import SimpleNamespace

import numpy as np
from scipy.integrate import solve_ivp

from ..base.errors import RiccatiError
from ..base.schedule import Schedule

__all__ = [
    "SETTLED",
    "PERIODIC",
    "packing",
    "pack",
    "unpack",
    "riccati_rate",
    "riccati_jacobian",
    "lyapunov_operator",
    "PackedRate",
    "stabilizing_are",
    "Interval",
    "RiccatiSolution",
    "integrate_riccati",
    "riccati_table",
]

#: Relative distance ||P - P_bar|| / ||P_bar|| below which a tail counts as settled.
SETTLED = 1e-9

#: Relative tolerance of the integration and of the table (the table reproduces the
#: integrated solution to this fraction of each entry's range).
RTOL = 1e-10

#: Relative tolerance of the tables against the integrated solution (its dense output is
#: piecewise polynomial, accurate to a little less than the steps).
TABLE_RTOL = 1e-8

#: Pieces per segment a table starts with (doubled until it verifies): 8 suffice for the
#: default weights on the paper's maneuver (largest errors 2e-9 and 6e-9, below TABLE_RTOL).
TABLE_PIECES = 8

#: The integrator: LSODA (Adams/BDF with automatic stiffness detection, a compiled core).
METHOD = "LSODA"

#: ||P|| beyond this multiple of the boundary value counts as a blow-up.
BLOW_UP = 1e8

#: Relative change ||P(t + T) - P(t)|| / ||P|| over one period T below which a periodic
#: Riccati solution counts as found (:func:`integrate_riccati`).
PERIODIC = 1e-9

@lru_cache(maxsize=None)
def packing(n: int) -> SimpleNamespace:
    """The index tables of the n (n + 1) / 2 packed entries of a symmetric n x n matrix.

    ``upper`` (the row and column indices of the upper triangle, row by row), ``flat``
    (their positions in the flattened matrix), ``unpack`` (n x n: the packed index of each
    entry), ``duplication`` (n^2 x m: vec of the matrix from the packed entries, vec
    column-major) and ``elimination`` (m x n^2: back), with m = n (n + 1) / 2 (10 for the
    4-state system of eq. (8), 15 with integral action).

    Parameters
    ----------
    n : int
        The matrix size.

    Returns
    -------
    types.SimpleNamespace
        The tables ``upper``, ``flat``, ``unpack``, ``duplication``, ``elimination``.
    """
    upper = np.triu_indices(n)
    m = upper[0].size
    duplication = np.zeros((n * n, m))
    elimination = np.zeros((m, n * n))
    for k, (i, j) in enumerate(zip(*upper, strict=True)):
        duplication[n * j + i, k] = duplication[n * i + j, k] = 1.0
        elimination[k, n * j + i] = 1.0
    unpack_index = np.zeros((n, n), dtype=int)
    unpack_index[upper] = np.arange(m)
    unpack_index[upper[1], upper[0]] = np.arange(m)
    return SimpleNamespace(
        n=n, m=m, upper=upper, flat=n * upper[0] + upper[1], unpack=unpack_index,
        duplication=duplication, elimination=elimination, eye=np.eye(n),
    )


def _order_of_packed(m: int) -> int:
    """n with n (n + 1) / 2 = m (ParameterError-free: a bad size is a programming error)."""
    n = int(round((math.sqrt(8 * m + 1) - 1) / 2))
    if n * (n + 1) // 2 != m:
        raise ValueError(f"{m} is not the number of packed entries of a symmetric matrix")
    return n


def pack(P: np.ndarray) -> np.ndarray:
    """The n (n + 1) / 2 unique entries (upper triangle, row by row) of symmetric P (..., n, n).

    Parameters
    ----------
    P : ndarray, shape (..., n, n)
        Symmetric matrices.

    Returns
    -------
    ndarray, shape (..., n (n + 1) / 2)
        Their packed entries.
    """
    P = np.asarray(P)
    n = P.shape[-1]
    return P.reshape(*P.shape[:-2], n * n)[..., packing(n).flat]


def unpack(p: np.ndarray) -> np.ndarray:
    """The symmetric matrices (..., n, n) of packed entries p (..., n (n + 1) / 2).

    Parameters
    ----------
    p : ndarray, shape (..., n (n + 1) / 2)
        Packed entries.

    Returns
    -------
    ndarray, shape (..., n, n)
        The symmetric matrices.
    """
    p = np.asarray(p, dtype=float)
    return p[..., packing(_order_of_packed(p.shape[-1])).unpack]


def riccati_rate(P, F, g, s_w: float, Q):
    """Right-hand side of (R): F P + P F^T + Q - P g g^T P / s_w.

    Parameters
    ----------
    P, F, Q : ndarray (n, n)
        P symmetric; Q the weight (LQR) or process-noise intensity (filter).
    g : ndarray (n,)
        b(t) (control form) or c^T (filter form).
    s_w : float
        R [1/(N m)^2 in the cost] or V [m^2 s] (the scalar weight of u or y).

    Returns
    -------
    ndarray (n, n)
        The rate, symmetric (dP/dt, or -dP/dt in the control form).
    """
    Pg = P @ g
    FP = F @ P
    return FP + FP.T + Q - np.outer(Pg, Pg) / s_w


def lyapunov_operator(F) -> np.ndarray:
    """The (m, m) matrix of D -> F D + D F^T on packed symmetric D (linear in F), with
    m = n (n + 1) / 2 for F of shape (n, n).

    Parameters
    ----------
    F : ndarray (n, n)
        The system matrix.

    Returns
    -------
    ndarray (m, m)
        The operator on packed matrices.
    """
    k = packing(np.shape(F)[-1])
    return k.elimination @ (np.kron(k.eye, F) + np.kron(F, k.eye)) @ k.duplication


def riccati_jacobian(P, F, g, s_w: float) -> np.ndarray:
    """Jacobian (m, m) of the packed (R) with respect to the packed P.

    The derivative of (R) in the direction D is F_cl D + D F_cl^T with
    F_cl = F - P g g^T / s_w.

    Parameters
    ----------
    P, F : ndarray (n, n)
        The solution and the system matrix.
    g : ndarray (n,)
        b(t) or c^T.
    s_w : float
        R or V of (R).

    Returns
    -------
    ndarray (m, m)
        The Jacobian on packed matrices.
    """
    return lyapunov_operator(F - np.outer(P @ g, g) / s_w)


class PackedRate:
    """(R) on the n (n + 1) / 2 packed entries of P, for coefficients read from a table.

    Along the nominal of eq. (8) F(t) = F0 + sum_k e_k(t) F_k is affine in the table
    entries e = (a21, a23, a24, a41, a42, a43, a44, b4), and g(t) = gamma(t) u_m is a
    multiple of a unit vector (b4(t) u_4 for the LQR, c^T = u_1 for the filter).  So
    the packed (R) is

        dp/ds = (L_0 + sum_k e_k L_k) p + pack(Q) - gamma^2 / s_w * w_i w_j,

    with L_k = :func:`lyapunov_operator` (F_k) precomputed and w = P u_m (the column m
    of P): a handful of array operations per call instead of 4x4 matrix products.  It
    equals ``pack(riccati_rate(...))`` (tested); ``sign`` = -1 gives -(R) for the
    backward (control) form integrated in t.

    Parameters
    ----------
    entries : callable
        ``t -> e`` (8,) at a scalar t (a :class:`bbtool.base.schedule.Schedule`).
    F0 : ndarray (n, n)
        The constant part of F.
    F_entries : ndarray (8, 4, 4)
        F_k: the derivative of F with respect to entry k.
    column : int
        m, the index of the unit vector g is a multiple of.
    gamma_entry : int or None
        The index k of gamma = e_k, or None for gamma = 1.
    s_w : float
        R or V of (R).
    Q : ndarray (n, n)
    sign : float
        +1 or -1.
    """

    def __init__(self, entries, F0, F_entries, column: int, gamma_entry, s_w, Q, sign):
        self.entries, self.sign = entries, float(sign)
        self.gamma_entry, self.s_w = gamma_entry, float(s_w)
        self._L0 = sign * lyapunov_operator(np.asarray(F0, dtype=float))
        k = packing(np.shape(F0)[-1])
        self._size = k.m  # packed entries: 10 for n = 4
        self._Lk = sign * np.stack([lyapunov_operator(F) for F in F_entries])  # (8, 10, 10)
        self._Lk_flat = self._Lk.reshape(len(F_entries), k.m * k.m)
        self._q = sign * pack(np.asarray(Q, dtype=float))
        self._w = k.unpack[:, column]  # packed indices of column m of P
        self._wi, self._wj = self._w[k.upper[0]], self._w[k.upper[1]]
        self._rows = np.arange(k.m)

    def _factor(self, e) -> float:
        gamma = 1.0 if self.gamma_entry is None else e[self.gamma_entry]
        return self.sign * gamma * gamma / self.s_w

    def linear(self, e) -> np.ndarray:
        """sign (L_0 + sum_k e_k L_k): the (10, 10) linear part at table entries e
        ((15, 15) with integral action).

        Parameters
        ----------
        e : ndarray (8,)
            The table entries at a time.

        Returns
        -------
        ndarray (m, m)
            The linear part.
        """
        return self._L0 + (e @ self._Lk_flat).reshape(self._size, self._size)

    def __call__(self, t, p) -> np.ndarray:
        e = self.entries(t)
        return self.linear(e) @ p + self._q - self._factor(e) * (p[self._wi] * p[self._wj])

    def jacobian(self, t, p) -> np.ndarray:
        """d(rate)/dp (10, 10): the linear part minus that of the quadratic term.

        Parameters
        ----------
        t : float
            Time [s].
        p : ndarray (m,)
            Packed P.

        Returns
        -------
        ndarray (m, m)
            The Jacobian.
        """
        e = self.entries(t)
        quadratic = np.zeros((self._size, self._size))
        np.add.at(quadratic, (self._rows, self._wi), p[self._wj])
        np.add.at(quadratic, (self._rows, self._wj), p[self._wi])
        return self.linear(e) - self._factor(e) * quadratic


def stabilizing_are(F, g, s_w: float, Q, what: str, weight: str = "Q") -> np.ndarray:
    """The stabilizing solution P_bar of 0 = F P + P F^T + Q - P g g^T P / s_w.

    Raises :class:`~bbtool.base.errors.RiccatiError` (naming ``what`` and the ``weight``)
    when it does not exist: a mode of F^T on or right of the imaginary axis that ``weight``
    does not see (PBH test on (Q^(1/2), F^T)), or no stabilizing solution for another reason.

    Parameters
    ----------
    F, Q : ndarray (n, n)
        The (frozen) system matrix and the weight.
    g : ndarray (n,)
        b or c^T.
    s_w : float
        R or V of (R).
    what : str
        The design, for error messages.
    weight : str
        The weight's name, for error messages.

    Returns
    -------
    ndarray (n, n)
        P_bar, symmetric positive semidefinite.
    """
    F = np.asarray(F, dtype=float)
    g = np.asarray(g, dtype=float).reshape(F.shape[0], 1)
    _check_detectable(F.T, Q, what, weight)
    try:
        with np.errstate(all="ignore"):
            P = _stable_subspace_solution(F, g.ravel(), s_w, np.asarray(Q, dtype=float))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise RiccatiError(
            f"{what}: the algebraic Riccati equation has no stabilizing solution ({exc}); "
            f"choose other weights"
        ) from None
    P = 0.5 * (P + P.T)
    closed = F.T - g @ (g.T @ P) / s_w
    if not np.isfinite(P).all() or np.linalg.eigvals(closed).real.max() >= 0.0:
        raise RiccatiError(
            f"{what}: the algebraic Riccati equation has no stabilizing solution; choose "
            f"other weights"
        )
    return P


def _stable_subspace_solution(F, g, s_w: float, Q, newton_steps: int = 2) -> np.ndarray:
    """P_bar = U_2 U_1^-1 from the stable invariant subspace [U_1; U_2] of the Hamiltonian
    [[F^T, -g g^T / s_w], [-Q, -F]], refined by Newton (Kleinman) steps on (R).

    The eigenvectors of the 2n x 2n Hamiltonian come from ``numpy.linalg.eig``; each Newton
    step solves the packed Lyapunov equation of the Jacobian of (R) (10x10 for n = 4), so the
    result satisfies the algebraic equation to rounding.  (Plain numpy: scipy's
    ``solve_continuous_are`` costs up to tens of milliseconds on a loaded machine, when
    its multithreaded triangular solve has to wake its threads.)
    """
    H = np.block([[F.T, -np.outer(g, g) / s_w], [-Q, -F]])
    eigenvalues, vectors = np.linalg.eig(H)
    n = F.shape[0]
    stable = eigenvalues.real < 0.0
    if int(stable.sum()) != n:
        raise np.linalg.LinAlgError(
            "the Hamiltonian matrix has eigenvalues on the imaginary axis"
        )
    U = vectors[:, stable]
    P = np.linalg.solve(U[:n].T, U[n:].T).T.real
    P = 0.5 * (P + P.T)
    for _ in range(newton_steps):
        step = np.linalg.solve(
            riccati_jacobian(P, F, g, s_w), -pack(riccati_rate(P, F, g, s_w, Q))
        )
        P = P + unpack(step)
    return P


def _check_detectable(a: np.ndarray, Q: np.ndarray, what: str, weight: str) -> None:
    """PBH: every mode of ``a`` with Re >= 0 must show in Q^(1/2) (rank [a - l I; Q^(1/2)] = n)."""
    root = np.sqrt(np.clip(np.diag(Q), 0.0, None))
    scale = max(float(np.abs(a).max()), float(root.max()), 1e-300)
    for lam in np.linalg.eigvals(a):
        if lam.real < -1e-9 * scale:
            continue
        pencil = np.vstack([a - lam * np.eye(a.shape[0]), np.diag(root)])
        if np.linalg.svd(pencil, compute_uv=False)[-1] <= 1e-9 * scale:
            raise RiccatiError(
                f"{what}: the weight {weight} leaves the mode with eigenvalue {lam:.4g} of the "
                f"linearization at rest invisible (not detectable), so no stabilizing "
                f"Riccati solution exists; give the states that mode moves a positive weight"
            )


@dataclass(frozen=True)
class Interval:
    """[t_i, t_f] of a :class:`~bbtool.base.schedule.Schedule` [s], with ``breakpoints``
    inside where the tabulated function is not smooth: constant before t_i, and after t_f
    constant or, with a ``period`` [s], periodic (tabulated one period further, to t_f + period).

    Attributes
    ----------
    t_i, t_f : float
        The table's ends [s].
    breakpoints : tuple of float
        Times [s] inside where the function is not smooth.
    period : float, optional
        The period [s] after t_f; None: constant after t_f.
    """

    t_i: float
    t_f: float
    breakpoints: tuple = ()
    period: float | None = None

    @property
    def rest_after(self) -> bool:
        """Whether the table is constant after t_f (no ``period``)."""
        return self.period is None


def riccati_table(f, edges, *, rtol: float, period: float | None = None) -> Schedule:
    """Tabulate ``f`` between the sorted ``edges`` [s] of a :class:`RiccatiSolution`.

    One :class:`~bbtool.base.schedule.Schedule` with a segment between consecutive edges:
    the ends of the maneuver (there the nominal's high derivatives switch on, and one
    polynomial per piece across them would not converge) and the ends of the periods
    integrated.  ``f`` is vectorized.  Constant before the first edge; after the last
    constant, or periodic with ``period`` (the last segment is then that period).

    Parameters
    ----------
    f : callable
        ``f(t)`` of an array of times (N,) [s], shape (N, ...).
    edges : sequence of float
        The segments' ends [s], sorted.
    rtol : float
        Relative tolerance of the table against ``f``.
    period : float, optional
        Period [s] after the last edge.

    Returns
    -------
    Schedule
        The verified table.
    """
    edges = tuple(float(e) for e in edges)
    t_f = edges[-1] - (period or 0.0)
    window = Interval(edges[0], t_f, edges[1:-1], period)
    return Schedule.build(f, window, rtol=rtol, pieces=TABLE_PIECES)


@dataclass
class RiccatiSolution:
    """A solution P(t) of (R) on the whole time axis: the integration and its table.

    Attributes
    ----------
    t_start, t_cross, t_settled : float
        Start of the integration (a rest point, the end of a reference that ends there,
        or the start of its periodic part), the other end of the maneuver, and where the
        integration stopped: the tail settled on the other rest point's ARE solution, the
        reference ends, or the periodic solution repeated [s].
    t_steps, p_steps : ndarray
        Accepted step times [s] and packed P there, as integrated.
    boundary, settled : ndarray (n, n)
        P where the integration starts (an ARE solution, or the periodic solution there)
        and where it stops.
    nfev, njev : int
        Right-hand-side and Jacobian evaluations of the integration.
    legs : tuple of (a, b, OdeSolution)
        The dense outputs of the legs, on [a, b] (a < b): across the maneuver, the tail, and
        the periods integrated for a periodic reference.
    period : float or None
        P(t) is periodic with this period [s] after the last edge (None: constant there).
    periodic_gap : float
        The relative change ||P(t + T) - P(t)|| / ||P|| over the last period integrated
        (0 without a period): the jump of the periodic table where it starts over.
    """

    t_start: float
    t_cross: float
    t_settled: float
    t_steps: np.ndarray
    p_steps: np.ndarray
    boundary: np.ndarray
    settled: np.ndarray
    nfev: int
    njev: int
    legs: tuple
    period: float | None = None
    periodic_gap: float = 0.0

    @property
    def edges(self) -> tuple:
        """The sorted ends of the legs [s]: the segments of the table."""
        return tuple(sorted({float(x) for a, b, _ in self.legs for x in (a, b)}))

    def dense(self, t) -> np.ndarray:
        """The packed P (N, 10) (or (N, 15) with integral action) at times t (N,) from the
        integrator's dense output (constant before the first edge, and after the last one
        constant or periodic).

        Parameters
        ----------
        t : array_like, shape (N,)
            Times [s].

        Returns
        -------
        ndarray, shape (N, m)
            Packed P at ``t``.
        """
        edges = self.edges
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.period is not None:
            start = edges[-1] - self.period
            t = np.where(t > edges[-1], start + np.mod(t - start, self.period), t)
        t = np.clip(t, edges[0], edges[-1])
        out = np.empty((t.size, self.p_steps.shape[1]))
        for a, b, leg in self.legs:
            where = (t >= a) & (t <= b)
            if where.any():
                out[where] = leg(t[where]).T
        return out

    @cached_property
    def schedule(self) -> Schedule:
        """The verified table of the packed entries of P(t) (built on first use)."""
        return riccati_table(self.dense, self.edges, rtol=TABLE_RTOL, period=self.period)

    def __call__(self, t) -> np.ndarray:
        """P(t) from :attr:`schedule`: (n, n) for a scalar t, (N, n, n) for N times."""
        if np.ndim(t) == 0:
            return unpack(self.schedule.values(np.array([float(t)]))[0])
        return unpack(self.schedule.values(t))


#: How (R) is continued beyond the ends of the maneuver (``start`` and ``finish`` of
#: :func:`integrate_riccati`).
STARTS = ("rest", "periodic")
#: How (R) is continued beyond the end of the maneuver (see :data:`STARTS`).
FINISHES = ("rest", "end", "periodic")


def integrate_riccati(
    coefficients,
    s_w: float,
    Q: np.ndarray,
    t_start: float,
    t_cross: float,
    t_rest: float | None = None,
    *,
    direction: float,
    what: str,
    weight: str = "Q",
    tail_limit: float = 200.0,
    start: str = "rest",
    finish: str = "rest",
    period: float | None = None,
) -> RiccatiSolution:
    """Integrate (R) from its condition at ``t_start`` across the maneuver and on.

    The condition where the integration starts (``start``):

    * ``"rest"`` -- P(t_start) = the stabilizing ARE solution of the linearization frozen
      at t_start: exact at a rest point (an equilibrium of (R)), and for a reference that
      ends at t_start (samples) the stationary design of its last linearization.
    * ``"periodic"`` -- the coefficients are periodic with ``period`` T on the side of
      t_start away from the maneuver (the control form: for t >= t_start), and P is the
      periodic solution there, the limit of the horizon going to infinity.  It is found by
      integrating (R) over that one period again and again, each time from the value the
      last one ended with (from the frozen ARE solution first), until the end value
      repeats: relative change d_k <= :data:`PERIODIC` over a period.  Near the periodic
      solution this map is a contraction with the factor rho = d_k / d_(k-1) (the closed
      loop is exponentially stable), so the distance of the result to the periodic
      solution is at most d_k rho / (1 - rho); at least two periods are integrated and
      rho < 1/2 is required, so it is below d_k <= 1e-9.

    Then across the maneuver to ``t_cross`` (where the nominal's high derivatives switch
    off, a natural restart), and beyond it (``finish``):

    * ``"rest"`` -- the tail with constant coefficients until P is within :data:`SETTLED`
      of the ARE solution of the rest at ``t_rest`` (a terminal event); constant after.
    * ``"end"`` -- nothing: the reference ends at ``t_cross``; constant after.
    * ``"periodic"`` -- the coefficients are periodic with ``period`` after t_cross:
      period after period until the change over one is below :data:`PERIODIC` (with the
      contraction check above); periodic after, with the last period's values.

    Parameters
    ----------
    coefficients : callable
        ``t -> (F, g)`` at a scalar time: (n, n) and (n,) arrays (n = 4, or 5 with
        integral action), with the attributes ``entries``, ``F0``, ``F_entries``,
        ``column`` and ``gamma_entry`` of :class:`PackedRate` (see
        ``bbtool.design.lqr._coefficients``).
    s_w : float
        The scalar weight of (R) (R or V).
    Q : ndarray (n, n)
        Symmetric positive semidefinite weight.
    t_start, t_cross : float
        Where the integration starts and the other end of the maneuver [s].
    t_rest : float
        Any time in the rest interval after ``t_cross`` (its ARE solution is the target of
        ``finish="rest"``).
    direction : {+1, -1}
        +1: dP/dt is (R) (filter form); -1: -dP/dt is (R) (control form).
    what, weight : str
        Name the design and its weight Q in error messages.
    tail_limit : float
        Longest tail (or run of periods) beyond ``t_cross`` [s] before giving up.
    start, finish : str
        See above (:data:`STARTS`, :data:`FINISHES`).
    period : float, optional
        T [s] of a ``"periodic"`` start or finish.

    Returns
    -------
    RiccatiSolution
        P(t) on the whole time axis.

    Raises
    ------
    RiccatiError
        No stabilizing ARE solution (undetectable weights), loss of definiteness, a blow-up,
        or a tail or periodic solution that does not settle within ``tail_limit``.
    """
    if start not in STARTS or finish not in FINISHES:
        raise ValueError(f"start must be one of {STARTS}, finish one of {FINISHES}")
    if "periodic" in (start, finish) and not (period and period > 0.0):
        raise ValueError("a periodic start or finish needs a period > 0")
    sign = float(direction)
    F0, g0 = coefficients(t_start)
    boundary = stabilizing_are(F0, g0, s_w, Q, f"{what} at t = {t_start:g} s", weight)
    scale = float(np.abs(boundary).max())
    rate = PackedRate(
        coefficients.entries, coefficients.F0, coefficients.F_entries, coefficients.column,
        coefficients.gamma_entry, s_w, Q, sign,
    )
    upper = packing(boundary.shape[0]).upper
    twice = np.where(upper[0] == upper[1], 1.0, 2.0)  # off-diagonal entries count twice

    def distance(p, q):  # ||P - Q||_F / ||Q||_F on packed entries
        d = p - q
        return math.sqrt((twice @ (d * d)) / (twice @ (q * q)))

    def leg(t0, t1, p0, events=None):
        with np.errstate(all="ignore"):
            sol = solve_ivp(
                rate, (t0, t1), p0, method=METHOD, jac=rate.jacobian, rtol=RTOL,
                atol=RTOL * scale, dense_output=True, events=events,
            )
        _check_steps(sol.t, sol.y.T, scale, what)
        if sol.status == -1:
            raise RiccatiError(
                f"{what}: the Riccati differential equation could not be integrated beyond "
                f"t = {sol.t[-1]:.6g} s ({sol.message}); choose other weights"
            )
        return sol

    kept = SimpleNamespace(legs=[], t=[], p=[], nfev=0, njev=0)

    def keep(sol):
        first = 1 if kept.t else 0  # the first step of a leg repeats the last one's end
        kept.legs.append((min(sol.t[0], sol.t[-1]), max(sol.t[0], sol.t[-1]), sol.sol))
        kept.t.append(sol.t[first:])
        kept.p.append(sol.y.T[first:])
        kept.nfev, kept.njev = kept.nfev + sol.nfev, kept.njev + sol.njev
        return sol.y[:, -1]

    def repeat(periods, p, keep_all):
        """Integrate the periods (t0, t1) given by ``periods(k)`` until P repeats."""
        gaps = []
        for k in range(max(2, int(tail_limit / period))):
            sol = leg(*periods(k), p)
            end = sol.y[:, -1]
            gaps.append(distance(end, p))
            if keep_all:
                keep(sol)
            p = end
            if k >= 1 and gaps[-1] <= PERIODIC and gaps[-1] < 0.5 * gaps[-2]:
                return sol, p, gaps[-1]
        raise RiccatiError(
            f"{what}: the Riccati solution does not become periodic within "
            f"{len(gaps)} periods of {period:g} s (last change {gaps[-1]:.3g} over a "
            f"period); choose larger weights on the states"
        )

    p = pack(boundary)
    gap = 0.0
    if start == "periodic":
        far = t_start - sign * period
        sol, p, gap = repeat(lambda k: (far, t_start), p, keep_all=False)
        keep(sol)
        boundary = unpack(p)
    p = keep(leg(t_start, t_cross, p))
    t_settled, settled = t_cross, unpack(p)
    if finish == "rest":
        F1, g1 = coefficients(t_rest)
        settled = stabilizing_are(F1, g1, s_w, Q, f"{what} at t = {t_rest:g} s", weight)
        target = pack(settled)

        def at_rest(t, p):  # zero when P is within SETTLED of the final rest point's ARE
            return distance(p, target) - SETTLED

        at_rest.terminal = True
        at_rest.direction = -1.0
        if at_rest(t_cross, p) > 0.0:  # else already settled (a maneuver that barely moves)
            tail = leg(t_cross, t_cross + sign * tail_limit, p, at_rest)
            if tail.status != 1:
                raise RiccatiError(
                    f"{what}: the Riccati solution did not settle to the algebraic Riccati "
                    f"solution of the rest point within {tail_limit:g} s after the maneuver "
                    f"(the weights make the design too slow); choose larger weights on the "
                    f"states"
                )
            keep(tail)
            t_settled = float(tail.t_events[0][0])
    elif finish == "periodic":
        def periods(k):
            return t_cross + sign * k * period, t_cross + sign * (k + 1) * period

        sol, p, gap = repeat(periods, p, keep_all=True)
        t_settled, settled = float(sol.t[-1]), unpack(p)
    return RiccatiSolution(
        t_start, t_cross, t_settled, np.concatenate(kept.t), np.concatenate(kept.p),
        boundary, settled, kept.nfev, kept.njev, tuple(kept.legs),
        period if "periodic" in (start, finish) else None, gap,
    )


def _check_steps(t, p, scale: float, what: str) -> None:
    """Positive definiteness and boundedness of P at every accepted step (name the time)."""
    P = unpack(p)
    finite = np.isfinite(p).all(axis=1)
    big = np.abs(p).max(axis=1) > BLOW_UP * scale
    if not finite.all() or big.any():
        k = int(np.argmax(~finite | big))
        raise RiccatiError(
            f"{what}: the Riccati solution blows up at t = {t[k]:.6g} s (|P| exceeds "
            f"{BLOW_UP:g} times its boundary value); choose other weights"
        )
    eig = np.linalg.eigvalsh(P)
    lowest = eig[:, 0] / np.maximum(eig[:, -1], np.finfo(float).tiny)
    bad = lowest <= 1e-13
    if bad.any():
        k = int(np.argmax(bad))
        raise RiccatiError(
            f"{what}: the Riccati solution loses positive definiteness at t = {t[k]:.6g} s "
            f"(smallest eigenvalue {eig[k, 0]:.3g}); give every state a positive weight"
        )
