"""Optimal designs along the nominal: the time-varying LQR and the Kalman-Bucy filter.

The third design of k(t) and H(t) (``design="lqr"`` of :class:`bbtool.StateFeedback`
and :class:`bbtool.ObserverGains`), for the LTV system (A(t), b(t), c) of eq. (8):

* **LQR** -- k(t) = R^-1 b(t)^T P(t) with

      -dP/dt = A^T P + P A - P b R^-1 b^T P + Q,      P(t) = P_bar(t_f) for t >= t_f,

  P_bar the stabilizing solution of the algebraic Riccati equation (ARE) of the
  linearization at rest after the maneuver (for any t_end >= t_f this is the LQR with
  P(t_end) = P_bar(t_end): the horizon does not matter).  It minimizes
  integral (x_delta^T Q x_delta + R u_delta^2) dt for the linearized plant.
* **Kalman-Bucy filter** -- H(t) = P(t) c^T V^-1 with

      dP/dt = A P + P A^T + W - P c^T V^-1 c P,        P(t) = P_bar(t_i) for t <= t_i,

  the stationary filter of the rest before the maneuver (for t_i >= 0 the filter with
  P(0) = P_bar(0)).  W is the process-noise intensity, V that of the measurement of r.

References that keep moving (``_ends``):

* *periodic after t_f* (harmonic; t_f of the exact nominal is t_p, where theta* turns
  periodic): the LQR's terminal condition is the periodic solution P_per(t) = P_per(t + T)
  of the Riccati equation for t >= t_f, the LQR of an infinite horizon, found by
  integrating backward over one period T until the value repeats to 1e-9 (the bound on
  its error is stated in :func:`bbtool.design.riccati.integrate_riccati`).  The filter
  runs forward from the rest before t_i period after period until P repeats to 1e-9 and is
  periodic from there on.
* *ending at t_1 and t_n* (samples that do not rest there): P = the ARE solution of the
  linearization frozen at t_n for the LQR, at t_1 for the filter (the stationary design
  of the end, which the horizon-free gains join), and the gains are constant beyond.

Default weights (diagonal; units of (r, r_dot, theta, theta_dot) = (m, m/s, rad, rad/s)),
defined with the weights' classes in the light :mod:`bbtool.design.weights`:
see :data:`~bbtool.design.weights.DEFAULT_LQR_Q`, :data:`~bbtool.design.weights.DEFAULT_LQR_R`,
:data:`~bbtool.design.weights.DEFAULT_KALMAN_W`, :data:`~bbtool.design.weights.DEFAULT_KALMAN_V`
and :data:`WEIGHT_RATIONALE`.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..base.errors import ParameterError, RiccatiError
from ..base.schedule import Schedule
from ..paper.ltv import _A_POSITIONS, ENTRY_NAMES, OUTPUT_ROW, linearization_schedule
from ..paper.planning import NominalTrajectory
from .riccati import (
    TABLE_RTOL,
    RiccatiSolution,
    integrate_riccati,
    riccati_rate,
    riccati_table,
    unpack,
)
from .weights import (
    DEFAULT_KALMAN_V,
    DEFAULT_KALMAN_V_THETA,
    DEFAULT_KALMAN_W,
    DEFAULT_KALMAN_WD,
    DEFAULT_LQR_Q,
    DEFAULT_LQR_QI,
    DEFAULT_LQR_R,
    KalmanWeights,
    LQRWeights,
)

__all__ = [
    "DEFAULT_LQR_Q",
    "DEFAULT_LQR_R",
    "DEFAULT_LQR_QI",
    "DEFAULT_KALMAN_W",
    "DEFAULT_KALMAN_V",
    "DEFAULT_KALMAN_V_THETA",
    "DEFAULT_KALMAN_WD",
    "WEIGHT_RATIONALE",
    "LQRWeights",
    "KalmanWeights",
    "RiccatiGains",
    "lqr_design",
    "integral_lqr_design",
    "kalman_design",
    "lqr_residual",
    "kalman_residual",
]

#: Why the defaults are what they are.
WEIGHT_RATIONALE = """\
LQR: Q = diag(100, 10, 10, 1), R = 10 (Bryson-like: 0.1 m of ball error costs what
0.3 rad of beam angle or 1 N m of extra torque costs).  At the initial rest (r = 0.8 m)
the closed-loop poles are -2.19 +- 3.74j, -3.16, -4.89 (at r = 0.3 m: -3.19 +- 3.58j,
-3.24, -15.7): a little faster than the paper's -2, with gains |k| <= 6, and the
Figure 4 scenario converging with a smaller tracking error than the paper's design.
Kalman-Bucy: W = diag(1, 1, 10, 10), V = 0.003.  The angle states are not measured and
the linearization error (the neglected centripetal force, the nonlinear terms) enters
the beam's equation, hence the larger intensity on theta, theta_dot.  At the initial
rest the observer poles are -18.3, -3.24 +- 3.40j, -1.03, with gains of the size of those of the
paper's observer with poles at -5 (|h| <= 192 against 150); the Figure 5 scenario
converges to within 1e-5.  Weaker filters (V = 0.01 converges only just; V >= 0.1, or
noise on one equation only, diverge from the Figure 5 start).
"""


def _weights(weights, kind):
    if weights is None:
        return kind()
    if not isinstance(weights, kind):
        raise ParameterError(f"weights must be a {kind.__name__}, got {type(weights).__name__}")
    return weights


@lru_cache(maxsize=16)
def _approximate_entries(plant, maneuver):
    """The verified table of eq. (8)'s entries along the approximate nominal eq. (6)-(7),
    shared by the designs of one maneuver or reference."""
    return linearization_schedule(NominalTrajectory(plant, maneuver))


@lru_cache(maxsize=16)
def _nominal_entries(nominal):
    """The same along any other nominal (the exact one of eq. (2)), shared by its designs."""
    return linearization_schedule(nominal)


def _entries_table(nominal):
    """The verified table of eq. (8)'s entries along ``nominal`` itself."""
    if getattr(nominal, "exact", False):
        return _nominal_entries(nominal)
    return _approximate_entries(nominal.plant, nominal.maneuver or nominal.reference)


def _coefficients(nominal: NominalTrajectory, form: str, integral: bool = False):
    """``t -> (F, g)`` of (R) at a scalar t: (A^T, b) for the LQR, (A, c^T) for the filter.

    The function's ``entries`` attribute is the table of a21 ... b4 it reads; ``F0``,
    ``F_entries``, ``column`` and ``gamma_entry`` describe F and g as affine in those
    entries, for :class:`bbtool.design.riccati.PackedRate`: F = F0 + sum_k e_k F_k and
    g = b4 u_4 (LQR) or u_1 (filter).  With ``integral`` (LQR only) the pair is the
    augmented (A_a, b_a) of :mod:`bbtool.design.integral`: A_a = [[A, 0], [e_1^T, 0]] (5 x 5),
    b_a = [b; 0]; the entries of eq. (8) sit where they sit in A.
    """
    entries = _entries_table(nominal)
    n = 5 if integral else 4
    A0 = np.zeros((n, n))
    A0[0, 1] = A0[2, 3] = 1.0
    if integral:
        A0[4, 0] = 1.0  # z' = r - r*
    unit = np.zeros((len(ENTRY_NAMES), n, n))  # dA / d(entry k); b4 is not in A
    for k, name in enumerate(ENTRY_NAMES[:-1]):
        unit[(k, *_A_POSITIONS[name])] = 1.0
    if form == "filter":
        F0, F_entries, column, gamma_entry = A0, unit, 0, None
    else:
        F0, F_entries = A0.T, unit.transpose(0, 2, 1)
        column, gamma_entry = 3, ENTRY_NAMES.index("b4")
    direction = np.eye(n)[column]

    def coefficients(t):
        e = entries(t)
        gamma = 1.0 if gamma_entry is None else e[gamma_entry]
        return F0 + np.tensordot(e, F_entries, axes=1), gamma * direction

    coefficients.entries, coefficients.F0, coefficients.F_entries = entries, F0, F_entries
    coefficients.column, coefficients.gamma_entry = column, gamma_entry
    return coefficients


class RiccatiGains:
    """k(t) or H(t) of a Riccati design: the solution P(t) and the verified gain table.

    Attributes
    ----------
    weights : LQRWeights or KalmanWeights
    riccati : RiccatiSolution
        P(t) on the whole time axis (its table and the integration's steps).
    schedule : Schedule
        The gains (n entries: 4, or 5 with integral action), verified against
        P(t) g(t) / s_w.
    Q : ndarray (n, n)
        The state weight (LQR) or process-noise intensity (filter) of (R).
    """

    def __init__(
        self, nominal, weights, form: str, riccati: RiccatiSolution, s_w: float, coefficients,
        Q=None,
    ):
        self.nominal, self.weights, self.form = nominal, weights, form
        self.riccati, self.s_w = riccati, s_w
        self.n = riccati.boundary.shape[0]
        self.Q = np.diag(weights.q if form == "lqr" else weights.w) if Q is None else Q
        self._coefficients = coefficients
        r = riccati
        self.schedule = riccati_table(self.gains, r.edges, rtol=TABLE_RTOL, period=r.period)

    def g(self, t) -> np.ndarray:
        """b(t) (LQR) or c^T (filter) at an array of times, shape (N, n).

        Parameters
        ----------
        t : ndarray, shape (N,)
            Times [s].

        Returns
        -------
        ndarray, shape (N, n)
            g(t).
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.form == "filter":
            return np.tile(OUTPUT_ROW, (t.size, 1))
        g = np.zeros((t.size, self.n))
        g[:, 3] = self._coefficients.entries.values(t)[:, ENTRY_NAMES.index("b4")]
        return g

    def gains(self, t) -> np.ndarray:
        """P(t) g(t) / s_w, P from the integrator's dense output: shape (n,) for a scalar t,
        (N, n) for an array of times.

        Parameters
        ----------
        t : float or ndarray, shape (N,)
            Times [s].

        Returns
        -------
        ndarray
            The gains k(t) [SI units of tau per state] (LQR) or H(t) (filter).
        """
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        k = np.einsum("nij,nj->ni", unpack(self.riccati.dense(tt)), self.g(tt)) / self.s_w
        return k[0] if scalar else k


def lqr_design(nominal: NominalTrajectory, weights: LQRWeights | None = None) -> RiccatiGains:
    """The time-varying LQR along the nominal (see the module docstring).

    Parameters
    ----------
    nominal : NominalTrajectory
        The planned maneuver along which eq. (8) is linearized.
    weights : LQRWeights, optional
        Q (diagonal, units of (r, r_dot, theta, theta_dot)^-2) and R; default
        ``LQRWeights()``, the documented defaults.

    Returns
    -------
    RiccatiGains
        ``gains(t)``, the gains k(t) = R^-1 b(t)^T P(t) at the times t [s] (one row of 4
        per time), ``schedule`` (their verified table) and ``riccati`` (P(t)).

    Raises
    ------
    RiccatiError
        No stabilizing ARE solution at rest (undetectable weights), or the Riccati
        solution loses definiteness or blows up (the message names the time).

    Examples
    --------
    >>> import numpy as np
    >>> import bbtool as bb
    >>> from bbtool.design.lqr import lqr_design
    >>> gains = lqr_design(bb.NominalTrajectory())
    >>> np.round(gains.gains(np.array([8.0])), 2)     # at rest at r = 0.3 m
    array([[-4.42, -2.17,  3.88,  0.5 ]])
    """
    weights = _weights(weights, LQRWeights)
    return _riccati_gains(nominal, weights, "lqr", weights.r, weights.q)


def integral_lqr_design(
    nominal: NominalTrajectory, weights: LQRWeights | None = None
) -> RiccatiGains:
    """The time-varying LQR of the system augmented with z' = r - r* (n = 5).

    For the pair (A_a(t), b_a(t)) of :func:`bbtool.design.integral.augmented_pair` and the
    weights diag(Q, Q_I) (:attr:`~bbtool.design.weights.LQRWeights.integral_diagonal`) and R,

        -dP/dt = A_a^T P + P A_a - P b_a R^-1 b_a^T P + diag(Q, Q_I),

    on the 15 packed entries of P, from the ARE solution of the augmented pair at rest
    after the maneuver (as :func:`lqr_design`); the gains are
    (k1, k2, k3, k4, k_I) = R^-1 b_a^T P, tau = tau* - k^T (x - x*) - k_I z.

    Parameters
    ----------
    nominal : NominalTrajectory
        The planned maneuver x*(t), tau*(t).
    weights : LQRWeights, optional
        Q, R and Q_I (default :class:`~bbtool.design.weights.LQRWeights`, Q_I
        :data:`~bbtool.design.weights.DEFAULT_LQR_QI`).

    Returns
    -------
    RiccatiGains
        The 5-state gains (k1, k2, k3, k4, k_I).

    Raises
    ------
    RiccatiError
        As :func:`lqr_design`.
    """
    weights = _weights(weights, LQRWeights)
    return _riccati_gains(
        nominal, weights, "lqr", weights.r, weights.integral_diagonal, integral=True
    )


def _ends(nominal: NominalTrajectory, direction: float) -> dict:
    """Where and how (R) starts and finishes for the reference of ``nominal``.

    The integration starts at the end of the moving window where the reference is at
    rest, periodic or ends -- after it for the LQR (``direction`` -1), before it for the
    filter (+1) -- and finishes at the other end: the keyword arguments ``t_start``,
    ``t_cross``, ``t_rest``, ``start``, ``finish`` and ``period`` of
    :func:`bbtool.design.riccati.integrate_riccati`.
    """
    ref = nominal.reference
    period = None if ref.rest_after else getattr(ref, "period", None)
    domain = getattr(ref, "domain", (-math.inf, math.inf))
    early = float(ref.t_i) if ref.rest_before else float(domain[0])
    late = float(ref.t_f) if (ref.rest_after or period) else float(domain[1])
    if not (math.isfinite(early) and math.isfinite(late)):
        raise ParameterError(
            f"the lqr design needs a reference at rest or ending before t_i and at rest, "
            f"periodic or ending after t_f; '{ref.name}' is none of these (use design "
            f"'paper' or 'ltv' for it)", parameter="design",
        )
    if direction < 0:  # the LQR: backward from the late end
        start = "periodic" if period else "rest"
        finish = "rest" if ref.rest_before else "end"
        return dict(t_start=late, t_cross=early, t_rest=early - 1.0, start=start,
                    finish=finish, period=period)
    finish = "rest" if ref.rest_after else ("periodic" if period else "end")
    return dict(t_start=early, t_cross=late, t_rest=late + 1.0, start="rest", finish=finish,
                period=period)


def kalman_design(
    nominal: NominalTrajectory, weights: KalmanWeights | None = None
) -> RiccatiGains:
    """The time-varying Kalman-Bucy filter gain along the nominal (module docstring).

    Parameters
    ----------
    nominal : NominalTrajectory
        The planned maneuver along which eq. (8) is linearized.
    weights : KalmanWeights, optional
        W (diagonal process-noise intensity) and V (noise intensity of the measured r);
        default ``KalmanWeights()``.

    Returns
    -------
    RiccatiGains
        ``gains(t)``, the observer gains H(t) = P(t) c^T V^-1 at the times t [s], and
        their table.

    Raises
    ------
    RiccatiError
        As :func:`lqr_design`.

    Examples
    --------
    >>> import numpy as np
    >>> import bbtool as bb
    >>> from bbtool.design.lqr import kalman_design
    >>> gains = kalman_design(bb.NominalTrajectory())
    >>> gains.gains(np.array([0.0])).shape
    (1, 4)
    """
    weights = _weights(weights, KalmanWeights)
    if np.ndim(weights.v) != 0:
        raise ParameterError(
            "kalman_v: two values (r and theta) need the two-output observer, measure r theta",
            parameter="kalman_v",
        )
    return _riccati_gains(nominal, weights, "filter", weights.v, weights.w)


#: form -> (direction of (R) in t, design name, name of its weight Q in messages, and the
#: weights' parameter names)
_FORMS = {
    "lqr": (-1.0, "LQR design", "Q (lqr_q)", ("lqr_q",)),
    "filter": (1.0, "Kalman-Bucy observer design", "W (kalman_w)", ("kalman_w",)),
}


def _riccati_gains(
    nominal, weights, form: str, s_w: float, diagonal, integral: bool = False
) -> RiccatiGains:
    """Integrate (R) from the rest point where it starts: t_f backward (LQR), t_i forward
    (``integral``: the LQR of the augmented 5-state system)."""
    direction, what, weight, parameters = _FORMS[form]
    if integral:
        what, weight = "LQR design with integral action", "Q, Q_I (lqr_q, lqr_qi)"
        parameters = ("lqr_q", "lqr_qi")
    ends = _ends(nominal, direction)
    coefficients = _coefficients(nominal, form, integral)
    Q = np.diag(diagonal)
    try:
        riccati = integrate_riccati(
            coefficients, s_w, Q, direction=direction, what=what, weight=weight, **ends
        )
    except RiccatiError as exc:  # the weights at fault, for the command line's names
        exc.parameter = exc.parameter or parameters
        raise
    return RiccatiGains(nominal, weights, form, riccati, s_w, coefficients, Q)


def _residual(design: RiccatiGains, t, sign: float, Q: np.ndarray) -> np.ndarray:
    """sign dP/dt - (R) along the table, relative to max |Q| + max |P| at each time."""
    tt = np.atleast_1d(np.asarray(t, dtype=float))
    table = design.riccati.schedule
    dP = _table_derivative(table, tt)
    out = np.empty(tt.size)
    for n, s in enumerate(tt):
        F, g = design._coefficients(float(s))
        P = design.riccati(float(s))
        rhs = riccati_rate(P, F, g, design.s_w, Q)
        out[n] = np.abs(sign * dP[n] - rhs).max() / (np.abs(Q).max() + np.abs(P).max())
    return out


def _table_derivative(table: Schedule, t: np.ndarray) -> np.ndarray:
    """d/dt of the packed P of a :class:`Schedule` at times t, as (N, 4, 4): the
    derivatives of its local polynomials (zero where it is constant outside the table;
    after a periodic table those of its last period)."""
    outside = (t < table.t_i) | ((t > table.t_f) & (table.period is None))
    if table.period is not None:
        t = table._wrap(t)
    k = np.searchsorted(table._inner_edges, t, side="right")
    x = (t - table.edges[k]) * table._scales[k]
    j = np.clip(np.floor(x).astype(int), 0, table._segment_pieces[k] - 1)
    powers = table._powers[1:]
    local = (x - j)[:, None] ** (powers - 1.0) * powers
    rows = table._offsets[k] + j
    d = np.einsum("nd,ndm->nm", local, table.coefficients[rows, 1:]) * table._scales[k][:, None]
    d[outside] = 0.0
    return unpack(d)


def lqr_residual(design: RiccatiGains, t) -> np.ndarray:
    """Relative residual of -dP/dt = A^T P + P A - P b R^-1 b^T P + Q along the table
    (of the augmented pair and diag(Q, Q_I) for :func:`integral_lqr_design`).

    Parameters
    ----------
    design : RiccatiGains
        An LQR design.
    t : array_like
        Times [s].

    Returns
    -------
    ndarray
        max |residual| / (max |Q| + max |P|) at each time (dimensionless), shape (N,).
    """
    return _residual(design, t, -1.0, design.Q)


def kalman_residual(design: RiccatiGains, t) -> np.ndarray:
    """Relative residual of dP/dt = A P + P A^T + W - P c^T V^-1 c P along the table.

    Parameters
    ----------
    design : RiccatiGains
        A Kalman-Bucy design.
    t : array_like
        Times [s].

    Returns
    -------
    ndarray
        max |residual| / (max |Q| + max |P|) at each time (dimensionless), shape (N,).
    """
    return _residual(design, t, 1.0, design.Q)
