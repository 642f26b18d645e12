"""The exact nominal of any reference: theta*(t) with (r*, theta*) a true solution of eq. (2).

The approximate planning eq. (6)-(7) neglects the centripetal term m r* theta'^2, so its
nominal is not a trajectory of the plant.  Here the beam angle is planned *exactly* for
any ball reference r*(t) of :mod:`bbtool.paper.references` that provides exact derivatives
(rest, waypoints, harmonic, samples, min-time, or your own).  Angles [rad], times [s].

The problem
-----------
With r*(t) given, the first equation of (2),

    (m + J_B/R^2) r*'' - m r* theta'^2 + m g sin(theta) = 0,                       (2a)

is a first-order implicit differential equation for theta.  Write k = 1 + J_B/(m R^2)
and sin(theta_a*) = -k r*''/g (theta_a* the approximate angle of eq. (6)); for r* > 0,

    sin(theta) = sin(theta_a*) + (r*/g) theta'^2,   i.e.  theta' = sigma sqrt(F),
    F = g (sin(theta) - sin(theta_a*)) / r*  >= 0,                                  (eq. (3))

with a sign sigma = +-1 of our choice.  So theta* >= theta_a* always (the centripetal
term only pushes the ball outwards, the beam must lean further), and theta*' can change
sign only where theta* = theta_a*.  Then the second equation of (2) gives the torque,

    tau* = (m r*^2 + J + J_B) theta*'' + 2 m r* r*' theta*' + m g r* cos(theta*).   (2b)

Which solution
--------------
The exact nominal is the solution that continues theta_a* (it tends to theta_a* as the
centripetal term vanishes): sign(theta*') = sign(theta_a*') everywhere.  On each
*monotone piece* of theta_a* (between consecutive extrema t_k, roots of r*''') that
fixes sigma, and

* where theta_a* increases (sigma = +1) eq. (3) repels forward in time and attracts
  backward: it is solved backward from the piece's upper end;
* where theta_a* decreases (sigma = -1) it attracts forward: solved forward from the
  piece's upper end.

The boundary condition sits at the upper end of every piece (where theta_a* is largest):
theta*(t_k) = theta_a*(t_k) at a maximum or a rest (in general the slow manifold
arcsin(sin theta_a* + r* theta_a*'^2/g) at t_k, which is theta_a* where theta_a*' = 0, and
at an end of samples that keep moving gives theta*' = theta_a*' there, so that tau* stays
bounded).  At a maximum of theta_a* it is forced (a solution above
theta_a* there runs away: theta' keeps its sign while theta - theta_a* grows); at a
minimum nothing is imposed, all solutions of both neighbouring pieces merge there onto
theta_a* (the contraction rate g cos(theta)/(2 r* |theta'|) is unbounded as theta' -> 0).
So the conditions fit each reference without further choices:

* rest-like references (rest, waypoints, min-time, your own at rest outside [t_i, t_f]):
  theta* = 0 outside [t_i, t_f] and the pieces join it at rest at both ends;
* a harmonic reference (periodic after its blend-in): the solution is periodic from the
  first maximum t_p of theta_a* at or after t_f on, theta*(t + P) = theta*(t), which is
  the periodic steady state (the pieces after t_p depend on r* after t_p only);
* samples (defined on [t_1, t_n] only): an end that is the upper end of its piece gets
  the slow manifold's value (theta* = theta_a* if it rests there), the other end is
  where the stable solution arrives.

Existence limits (the errors raised)
------------------------------------
* |k r*''/g| < 1 (eq. (6) defined) -- checked by :class:`~bbtool.paper.planning.NominalTrajectory`;
* r* must not reach 0 (eq. (3) divides by it; for r* < 0 the mirror image
  theta*(r*) = -theta*(-r*) is used, eq. (2) being symmetric under (r, theta) -> -(r, theta));
* at every minimum t_m of theta_a* (for r* > 0), the exact solution passes through
  theta_a* as theta - theta_a* = beta^2 (t - t_m)^2 with 2 beta^2 - sqrt(c) beta + a = 0,
  a = theta_a*''(t_m), c = g cos(theta_a*)/r*: a real beta exists only if
  **theta_a*''(t_m) <= g cos(theta_a*(t_m)) / (8 r*(t_m))**.  A reference that turns
  the beam around faster has no exact nominal (theta*' cannot reverse in time);
* sin(theta*) = sin(theta_a*) + r* theta*'^2/g must stay below 1 (the beam not vertical).

Method and error bound
----------------------
Each monotone piece is cut into sub-intervals of at most :data:`SUBINTERVAL` seconds,
solved one after the other away from the piece's upper end; on each, eq. (2a) is
collocated at Chebyshev points (degree 24 to 64, the sub-interval bisected where that
does not resolve the solution) and solved by Newton's method from the slow manifold
arcsin(sin(theta_a*) + r* theta_a*'^2/g) (or from a coarse LSODA march of eq. (3) in
its stable direction), with the boundary condition at the sub-interval's upstream end.
Stretches where m r* theta_a*'^2 stays below 1e-4 of the bound (a reference at rest,
rounding ripples of a spline) keep theta* = theta_a*.  theta* is a piecewise polynomial;
theta*, theta*' and theta*'' are the polynomials', the higher derivatives come from the
Taylor expansion of eq. (2a) about each time (``ExactNominal._ode_series``).
Every sub-interval, and then the whole window on at least 20 001 points, is checked
*densely*: the residual of (2a), computed from the polynomial theta* and its derivative
(not from the collocation equations), is at most :data:`RESIDUAL_BOUND` (1e-9 N);
otherwise :class:`~bbtool.base.errors.SimulationError` says where it fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numpy.polynomial import Chebyshev
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ..base.errors import InfeasibleManeuverError, ParameterError, SimulationError
from ..base.parameters import Maneuver, PlantParameters
from ..base.taylor import Taylor
from ..base.validate import count, finite_times
from .planning import NominalTrajectory, nominal_torque
from .references import Reference

__all__ = [
    "RESIDUAL_BOUND",
    "SUBINTERVAL",
    "ExactNominal",
    "Piece",
    "eq2_residuals",
    "exact_nominal",
]

#: Bound [N] on |(m + J_B/R^2) r*'' - m r* theta*'^2 + m g sin(theta*)| checked densely.
RESIDUAL_BOUND = 1e-9
#: Longest sub-interval [s] of one Chebyshev polynomial.
SUBINTERVAL = 0.25
#: Chebyshev degrees tried on a sub-interval.
_DEGREES = (24, 32, 48, 64)
#: Samples of the grid on which the extrema of theta_a* (roots of r*''') are searched, per s.
_ROOT_GRID_PER_SECOND = 500
#: Dense residual check points per sub-interval.
_CHECKS_PER_SUBINTERVAL = 24


@dataclass(frozen=True)
class Piece:
    """theta* on [a, b] [s] as a Chebyshev polynomial (``poly``), for the mirrored r* > 0.

    ``sigma`` is the sign of theta*' (that of theta_a*'; 0 where theta* = theta_a* is kept),
    ``degree`` the polynomial degree.

    Attributes
    ----------
    a, b : float
        The piece's interval [s].
    poly : numpy.polynomial.Chebyshev
        theta* [rad] on [a, b].
    sigma : float
        The sign of theta*' on the piece (-1, 0 or 1).
    degree : int
        The degree of ``poly``.
    """

    a: float
    b: float
    poly: Chebyshev
    sigma: float
    degree: int


class _MirroredReference:
    """r*(t) times ``sign`` (so that it is positive), with its derivatives."""

    def __init__(self, reference: Reference, sign: float) -> None:
        self.reference, self.sign = reference, sign

    def derivatives(self, t: np.ndarray, order: int) -> list[np.ndarray]:
        return [self.sign * np.asarray(d, dtype=float) + 0.0 * t
                for d in self.reference.derivatives(t, order)]


class _ExactWindow(Reference):
    """The reference r*(t) itself, seen through the window of its exact nominal.

    Same r*(t) and attributes, but ``breakpoints`` at the joints of theta*'s pieces and,
    for a periodic reference, ``t_f`` at t_p (theta* is periodic from there on).
    """

    #: Relative accuracy of the tables along theta* (bbtool.base.schedule): the derivatives of
    #: high order that the LTV designs use carry ~1e-10 of rounding noise here.
    table_rtol = 1e-9

    def __init__(self, reference: Reference, t_f: float, joints: tuple[float, ...]) -> None:
        self.source = reference
        self.name = reference.name
        self.t_i, self.t_f = reference.t_i, t_f
        self.rest_before, self.rest_after = reference.rest_before, reference.rest_after
        self.period, self.domain = reference.period, reference.domain
        own = tuple(float(b) for b in getattr(reference, "breakpoints", ()))
        self.breakpoints = tuple(sorted(set(own) | set(joints)))

    def derivatives(self, t, order: int) -> list:
        return self.source.derivatives(t, order)

    @property
    def max_abs_acceleration(self) -> tuple[float, float]:
        return self.source.max_abs_acceleration

    @property
    def reaches_origin(self) -> bool:
        return self.source.reaches_origin

    def infeasibility_hint(self, plant, argument: float) -> str:
        return self.source.infeasibility_hint(plant, argument)

    def describe(self) -> str:
        return self.source.describe()

    def __getattr__(self, name: str):  # maneuver, amplitude, samples, ... of the reference
        if name == "source":
            raise AttributeError(name)
        return getattr(self.source, name)


def _chebyshev_matrix(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev points x_j = cos(pi j/n) (from +1 to -1) and the differentiation matrix."""
    x = np.cos(np.pi * np.arange(n + 1) / n)
    c = np.ones(n + 1)
    c[0] = c[-1] = 2.0
    c *= (-1.0) ** np.arange(n + 1)
    dx = x[:, None] - x[None, :] + np.eye(n + 1)
    d = np.outer(c, 1.0 / c) / dx
    d -= np.diag(d.sum(axis=1))
    return x, d


class ExactNominal(NominalTrajectory):
    """The exact nominal of section 3 for any reference: eq. (2) holds along (r*, theta*, tau*).

    A drop-in :class:`~bbtool.paper.planning.NominalTrajectory`: :meth:`series` (and so the
    linearization eq. (8), the Silverman-Meadows checks, every gain design, observer
    and simulation) uses theta* of eq. (3) solved as described in the module docstring
    instead of theta_a* of eq. (6), and tau* of eq. (2b) instead of eq. (7).

    Parameters
    ----------
    plant : PlantParameters
    maneuver : Maneuver or Reference
        Any ball reference with exact derivatives (see :mod:`bbtool.paper.references`).

    Raises
    ------
    InfeasibleManeuverError
        Where no exact nominal exists (see the module docstring): eq. (6) undefined, r*
        reaching 0, theta_a* turning around too fast at a minimum, or the beam vertical.
    SimulationError
        If the collocation does not meet :data:`RESIDUAL_BOUND` (says where).
    """

    exact = True

    def __init__(
        self,
        plant: PlantParameters = PlantParameters(),
        maneuver: Maneuver | Reference = Maneuver(),
    ) -> None:
        super().__init__(plant, maneuver)
        ref = self.reference
        if ref.reaches_origin:
            raise InfeasibleManeuverError(
                "eq. (2) along r*(t) divides by r* (the centripetal term m r* theta'^2), "
                "and this reference makes r*(t) reach 0, the singular origin; keep r* "
                "non-zero and of one sign for the exact nominal"
            )
        start = float(ref.t_i) if ref.rest_before else float(ref.domain[0])
        start = start if math.isfinite(start) else float(ref.t_i)
        self.sign = 1.0 if float(ref.derivatives(np.array([start]), 0)[0][0]) > 0 else -1.0
        self._ball = _MirroredReference(ref, self.sign)
        self.pieces = self._solve()
        self._starts = np.array([p.a for p in self.pieces])
        self.max_residual = self._check_residual()
        # tables of the nominal and of the gains (bbtool.base.schedule) follow theta*: edges at
        # the joints of its pieces, periodic from t_p on
        self.source_reference = ref
        joints = tuple(p.a for p in self.pieces[1:]) + (float(ref.t_f),)
        t_f = ref.t_f if self.periodic_from is None else self.periodic_from
        self.reference = self.ball = _ExactWindow(ref, float(t_f), joints)

    # -- the time window and its extrema -------------------------------------------------
    @cached_property
    def periodic_from(self) -> float | None:
        """t_p [s]: theta* is periodic with the reference's period from here on (or None)."""
        ref = self.reference
        period = getattr(ref, "period", None)
        if ref.rest_after or not period:
            return None
        P = float(period)
        extrema = self._extrema(float(ref.t_f), float(ref.t_f) + 1.5 * P)
        upper = [t for t, kind in extrema if kind == "max"]
        return upper[0] if upper else float(ref.t_f)

    @cached_property
    def window(self) -> tuple[float, float]:
        """[a, b] [s] on which theta* is computed; outside it is at rest or periodic."""
        ref = self.reference
        lo = float(ref.t_i) if ref.rest_before else float(ref.domain[0])
        if ref.rest_after:
            hi = float(ref.t_f)
        elif getattr(ref, "period", None):
            hi = self.periodic_from + float(ref.period)
        else:
            hi = float(ref.domain[1])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ParameterError(
                f"the exact nominal needs a reference at rest before t_i (or defined from a "
                f"first time on) and at rest, periodic or ending after t_f; "
                f"'{ref.name}' is none of these"
            )
        return lo, hi

    def _sin_approximate(self, t: np.ndarray):
        """(sin theta_a*, its first and second derivatives) for the mirrored r* > 0."""
        k, g = self.plant.inertia_ratio, self.plant.g
        d = self._ball.derivatives(t, 4)
        return -k * d[2] / g, -k * d[3] / g, -k * d[4] / g

    def _slope_at(self, t: float) -> float:
        """-sign(r*) r*^(3)(t) at a float time: its roots are the extrema of theta_a*."""
        return -self._ball.sign * float(self._ball.reference.derivatives(float(t), 3)[3])

    def _extrema(self, a: float, b: float) -> list[tuple[float, str]]:
        """Extrema (t [s], 'max' or 'min') of theta_a* inside (a, b): sign changes of r*'''."""
        n = max(int(_ROOT_GRID_PER_SECOND * (b - a)), 200)
        t = np.linspace(a, b, n + 1)
        s, slope, _ = self._sin_approximate(t)
        scale = float(np.abs(slope).max())
        if scale == 0.0:
            return []
        sign = np.where(np.abs(slope) <= 1e-13 * scale, 0.0, np.sign(slope))
        self._grid = (t, self._centripetal(t))  # for _is_quiet
        found, last, last_t, last_j = [], 0.0, a, 0
        for j in range(1, n + 1):
            if sign[j] == 0.0:
                continue
            if last != 0.0 and sign[j] != last:
                lo, hi = last_t, t[j]
                f = self._slope_at
                ripple = max(abs(slope[last_j]), abs(slope[j])) <= 1e-6 * scale
                if not ripple and f(lo) * f(hi) < 0:
                    root = brentq(f, lo, hi, xtol=1e-14, rtol=1e-15)
                else:
                    root = 0.5 * (lo + hi)
                found.append((root, "max" if last > 0 else "min"))
            last, last_t, last_j = sign[j], t[j], j
        return found

    # -- solving --------------------------------------------------------------------------
    def _solve(self) -> tuple[Piece, ...]:
        a, b = self.window
        inner = sorted({float(x) for x in getattr(self.reference, "breakpoints", ()) if a < x < b})
        extrema = self._extrema(a, b)
        cuts = sorted({a, b} | {t for t, _ in extrema} | set(inner))
        spans = [(lo, hi) for lo, hi in zip(cuts[:-1], cuts[1:], strict=True) if hi > lo]
        # quiet pieces (theta_a* all but constant: rounding ripples of a reference at rest)
        # are merged; there theta* = theta_a* misses eq. (2) by m r* theta_a*'^2 only
        quiet = [self._is_quiet(lo, hi) for lo, hi in spans]
        merged: list[tuple[float, float, bool]] = []
        for (lo, hi), calm in zip(spans, quiet, strict=True):
            if merged and calm and merged[-1][2]:
                merged[-1] = (merged[-1][0], hi, True)
            else:
                merged.append((lo, hi, calm))
        kept = {lo for lo, _, _ in merged} | {hi for _, hi, _ in merged}
        self.extrema = tuple((t, kind) for t, kind in extrema if t in kept)
        for t_m, kind in self.extrema:
            if kind == "min":
                self._check_turnaround(t_m)
        pieces: list[Piece] = []
        for lo, hi, calm in merged:
            solve = self._follow_approximate if calm else self._solve_monotone
            pieces.extend(solve(lo, hi))
        pieces.sort(key=lambda p: p.a)
        return tuple(pieces)

    def _is_quiet(self, lo: float, hi: float) -> bool:
        """Whether m r* theta_a*'^2 stays below 1e-4 of the bound on [lo, hi]."""
        grid_t, force = self._grid
        inside = (grid_t >= lo) & (grid_t <= hi)
        if np.count_nonzero(inside) >= 16:
            return bool(np.max(force[inside]) <= 1e-4 * RESIDUAL_BOUND)
        return bool(np.max(self._centripetal(np.linspace(lo, hi, 17))) <= 1e-4 * RESIDUAL_BOUND)

    def _centripetal(self, t: np.ndarray) -> np.ndarray:
        """m r* theta_a*'^2 [N] at the times ``t``: what theta* = theta_a* misses eq. (2) by."""
        s, slope, _ = self._sin_approximate(t)
        rate = slope / np.sqrt(np.maximum(1.0 - s * s, 1e-300))  # theta_a*' [rad/s]
        return self.plant.m * self._ball.derivatives(t, 0)[0] * rate**2

    def _follow_approximate(self, lo: float, hi: float) -> list[Piece]:
        """theta* = theta_a* (interpolated) on a quiet stretch [lo, hi]."""
        count_ = max(1, math.ceil((hi - lo) / SUBINTERVAL - 1e-9))
        edges = np.linspace(lo, hi, count_ + 1)
        pieces = []
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            x, _ = _chebyshev_matrix(32)
            t = a + 0.5 * (x + 1.0) * (b - a)
            poly = _interpolant(x, np.arcsin(self._sin_approximate(t)[0]), a, b)
            pieces.append(Piece(a, b, poly, 0.0, 32))
        return pieces

    def _check_turnaround(self, t_m: float) -> None:
        """Refuse a minimum of theta_a* sharper than g cos(theta_a*)/(8 r*) (no exact theta*)."""
        t = np.array([t_m])
        s, s1, s2 = (float(v[0]) for v in self._sin_approximate(t))
        cos_a = math.sqrt(max(1.0 - s * s, 0.0))
        # theta_a'' = (s'' + theta_a'^2 s) / cos = s''/cos at theta_a' = 0
        curvature = s2 / cos_a
        r = float(self._ball.derivatives(t, 0)[0][0])
        limit = self.plant.g * cos_a / (8.0 * r)
        if curvature > limit:
            raise InfeasibleManeuverError(
                f"no exact nominal: at t = {t_m:.4g} s the approximate angle theta_a* turns "
                f"around with |theta_a*''| = {curvature:.4g} rad/s^2, above the "
                f"g cos(theta_a*)/(8 |r*|) = {limit:.4g} rad/s^2 for which theta*' can change "
                "sign while the ball follows r*; the reference is too fast for the beam "
                "(move more slowly or less far)"
            )

    def _solve_monotone(self, lo: float, hi: float) -> list[Piece]:
        mid = np.array([0.5 * (lo + hi)])
        s_lo, s_hi = (float(self._sin_approximate(np.array([x]))[0][0]) for x in (lo, hi))
        slope = float(self._sin_approximate(mid)[1][0])
        if s_hi > s_lo or (s_hi == s_lo and slope > 0):
            sigma = 1.0
        elif s_hi < s_lo or slope < 0:
            sigma = -1.0
        else:  # theta_a* constant (at rest, or constant acceleration): theta* = theta_a*
            theta = math.asin(s_lo)
            return [Piece(lo, hi, Chebyshev([theta], domain=[lo, hi]), 0.0, 0)]
        count_ = max(1, math.ceil((hi - lo) / SUBINTERVAL - 1e-9))
        edges = np.linspace(lo, hi, count_ + 1)
        spans = list(zip(edges[:-1], edges[1:], strict=True))
        if sigma > 0:  # backward from the upper end hi
            spans.reverse()
        upstream = self._upper_end_value(hi if sigma > 0 else lo)
        marched = []

        def march(t):  # computed only where the slow manifold is not a good enough guess
            if not marched:
                marched.append(self._march(lo, hi, sigma, upstream))
            return marched[0](t)

        pieces: list[Piece] = []
        for a, b in spans:
            upstream = self._solve_span(a, b, sigma, upstream, march, pieces, 0)
        return pieces

    def _upper_end_value(self, t: float) -> float:
        """theta*(t_k) at the upper end t_k of a monotone piece: the slow manifold there.

        That is theta_a*(t_k) where theta_a*' = 0 (an extremum, a rest); at an end of a
        reference that does not rest there (samples) it is the value with theta*' =
        theta_a*' (F = theta_a*'^2 in eq. (3)): theta* = theta_a* would give theta*' = 0
        there against theta_a*' != 0, a boundary layer with theta*'' ~ (t - t_k)^(-1/2)
        and an unbounded tau*.  Downstream (the stable direction) any value is allowed.
        """
        return float(self._manifold(np.array([float(t)]))[0])

    def _solve_span(self, a, b, sigma, upstream, march, pieces, depth) -> float:
        """Collocate [a, b] (bisected where unresolved); returns theta at its downstream end."""
        for guess in (self._manifold, march):
            try:
                piece = self._collocate(a, b, sigma, upstream, guess, final=depth >= 30)
            except SimulationError:
                continue
            pieces.append(piece)
            return float(piece.poly(a if sigma > 0 else b))
        if depth >= 30:
            raise SimulationError(
                f"the exact nominal could not be resolved near t = {a:.6g} s to the bound "
                f"{RESIDUAL_BOUND:g} N on eq. (2); the reference may be too fast or too rough "
                "for the beam there"
            )
        mid = 0.5 * (a + b)
        halves = [(mid, b), (a, mid)] if sigma > 0 else [(a, mid), (mid, b)]
        for lo, hi in halves:
            upstream = self._solve_span(lo, hi, sigma, upstream, march, pieces, depth + 1)
        return upstream

    def _manifold(self, t: np.ndarray) -> np.ndarray:
        """The slow manifold arcsin(sin theta_a* + r* theta_a*'^2/g): the first guess."""
        k, g = self.plant.inertia_ratio, self.plant.g
        r = self._ball.derivatives(t, 3)
        s_a, ds_a = -k * r[2] / g, -k * r[3] / g
        with np.errstate(invalid="ignore", divide="ignore"):
            cos_a = np.sqrt(np.maximum(1.0 - s_a * s_a, 1e-300))
            return np.arcsin(np.clip(s_a + r[0] * (ds_a / cos_a) ** 2 / g, -1.0, 1.0))

    def _march(self, lo: float, hi: float, sigma: float, start: float):
        """theta' = sigma sqrt(F) integrated in its stable direction over [lo, hi] (LSODA,
        dense output): the starting guess of the collocation."""
        g, k = self.plant.g, self.plant.inertia_ratio
        ball = self._ball

        def rhs(t, y):
            r = ball.derivatives(np.array([t]), 2)
            f = (g * math.sin(y[0]) + k * float(r[2][0])) / float(r[0][0])
            return [sigma * math.sqrt(max(f, 0.0))]

        span = (hi, lo) if sigma > 0 else (lo, hi)
        sol = solve_ivp(rhs, span, [start], method="LSODA", rtol=1e-6, atol=1e-9,
                        dense_output=True)
        if sol.status != 0:
            raise SimulationError(
                f"the exact nominal: the integration of eq. (3) over [{lo:.6g}, {hi:.6g}] s "
                f"failed ({sol.message})"
            )
        return lambda t: sol.sol(t)[0]

    def _collocate(
        self, a: float, b: float, sigma: float, boundary: float, guess, final: bool = False
    ) -> Piece:
        """Newton on eq. (2a) at Chebyshev points of [a, b], theta fixed at the upstream end."""
        g = self.plant.g
        k = self.plant.inertia_ratio
        last_error = math.inf
        for n in _DEGREES:
            x, d = _chebyshev_matrix(n)
            t = a + 0.5 * (x + 1.0) * (b - a)
            d = d * (2.0 / (b - a))
            r = self._ball.derivatives(t, 2)
            fixed = 0 if sigma > 0 else n  # x_0 = +1 is b, x_n = -1 is a
            theta = np.asarray(guess(t), dtype=float)
            theta = theta + (boundary - theta[fixed])  # a guess that meets the condition
            theta[fixed] = boundary
            converged = False
            for _ in range(60):
                rate = d @ theta
                residual = k * r[2] - r[0] * rate**2 + g * np.sin(theta)
                jac = np.diag(g * np.cos(theta)) - 2.0 * (r[0] * rate)[:, None] * d
                residual[fixed] = theta[fixed] - boundary
                jac[fixed] = 0.0
                jac[fixed, fixed] = 1.0
                try:
                    step = np.linalg.solve(jac, residual)
                except np.linalg.LinAlgError:
                    break
                theta = theta - step
                if np.max(np.abs(theta)) >= 0.5 * math.pi or not np.all(np.isfinite(theta)):
                    break
                if np.max(np.abs(step)) <= 1e-15 * max(1.0, float(np.max(np.abs(theta)))):
                    converged = True
                    break
            if not converged or np.any(sigma * (d @ theta) < -1e-9):
                continue  # no convergence, or the other branch sign(theta') = -sigma
            poly = _interpolant(x, theta, a, b)
            error = self._piece_residual(poly, a, b)
            tail = float(np.max(np.abs(poly.coef[-4:])))
            if error <= 0.1 * RESIDUAL_BOUND and tail <= 1e-14:
                return Piece(a, b, poly, sigma, n)
            last_error = min(last_error, error)
            if error <= RESIDUAL_BOUND and final:
                return Piece(a, b, poly, sigma, n)
        raise SimulationError(
            f"the exact nominal could not be resolved on [{a:.6g}, {b:.6g}] s: the residual "
            f"of eq. (2) stays at {last_error:.3g} N (bound {RESIDUAL_BOUND:g} N); the "
            "reference may be too fast or too rough for the beam there"
        )

    def _piece_residual(self, poly: Chebyshev, a: float, b: float) -> float:
        t = np.linspace(a, b, 2 * _CHECKS_PER_SUBINTERVAL + 1)  # ends, nodes' gaps
        theta, rate = poly(t), poly.deriv(1)(t)
        r = self._ball.derivatives(t, 2)
        res = _force_residual(self.plant, r[0], r[2], theta, rate)
        bad = np.abs(np.sin(theta)) >= 1.0
        if np.any(bad):
            raise InfeasibleManeuverError(
                f"no exact nominal: the beam would reach vertical near t = {t[bad][0]:.4g} s "
                "(sin(theta*) = sin(theta_a*) + r* theta*'^2/g reaches 1); slow the reference down"
            )
        return float(np.max(np.abs(res)))

    def _check_residual(self) -> float:
        a, b = self.window
        t = np.linspace(a, b, max(20001, 40 * len(self.pieces) + 1))
        theta, rate = self.angle_derivatives(t, 1)  # the polynomial theta* and its derivative
        r = self.reference.derivatives(t, 2)  # the reference's own (the window forwards)
        residual = _force_residual(self.plant, r[0], r[2], theta, rate)
        worst = float(np.max(np.abs(residual)))
        if not worst <= RESIDUAL_BOUND:
            at = float(t[np.argmax(np.abs(residual))])
            raise SimulationError(
                f"the exact nominal misses eq. (2) by {worst:.3g} N at t = {at:.6g} s "
                f"(bound {RESIDUAL_BOUND:g} N)"
            )
        return worst

    # -- evaluation -------------------------------------------------------------------------
    def _fold(self, t: np.ndarray) -> np.ndarray:
        """Times mapped into the computed window (periodic continuation after t_p)."""
        if self.periodic_from is None:
            return t
        tp, P = self.periodic_from, float(self.reference.period)
        late = t > tp + P
        return np.where(late, tp + np.mod(t - tp, P), t)

    def angle_derivatives(self, t, order: int) -> list[np.ndarray]:
        """[theta*, theta*', ..., theta*^(order)] [rad, rad/s, ...] at the array ``t`` [s].

        theta* and theta*' are read from the piecewise polynomial; the higher derivatives
        from eq. (2a) itself (``_ode_series``), since differentiating a polynomial
        many times amplifies its rounding; on quiet stretches and at rest they are those
        of theta_a* (eq. (6), exact Taylor series).

        Parameters
        ----------
        t : ndarray
            Times [s].
        order : int
            The highest derivative wanted.

        Returns
        -------
        list of ndarray
            ``order + 1`` arrays of the shape of ``t``.
        """
        t = np.asarray(t, dtype=float)
        key = (t.tobytes(), t.shape, order)
        cache = self.__dict__.setdefault("_angle_cache", {})
        if key in cache:  # the linearization asks twice (A and b) at the same times
            return [v.copy() for v in cache[key]]
        result = self._angle_derivatives(t, order)
        if len(cache) >= 8:
            cache.pop(next(iter(cache)))
        cache[key] = result
        return [v.copy() for v in result]

    def _angle_derivatives(self, t: np.ndarray, order: int) -> list[np.ndarray]:
        shape = t.shape
        tt = self._fold(t.ravel())
        a, b = self.window
        inside = (tt >= a) & (tt <= b)
        index = np.searchsorted(self._starts, tt, side="right") - 1
        index = np.clip(index, 0, len(self.pieces) - 1)
        sigma = np.array([p.sigma for p in self.pieces])[index]
        solved = inside & (sigma != 0.0)
        out = [np.zeros_like(tt) for _ in range(order + 1)]
        if np.any(~solved):  # theta* = theta_a*: at rest outside the window, quiet stretches
            from .planning import approximate_angle

            r = Taylor.from_derivatives(self._ball.derivatives(tt[~solved], order + 2))
            for q, value in enumerate(approximate_angle(self.plant, r).derivative_values()):
                out[q][~solved] = value
        low = [np.zeros(int(np.count_nonzero(solved))) for _ in range(min(order, 2) + 1)]
        positions = np.flatnonzero(solved)
        for j in np.unique(index[solved]):
            here = index[positions] == j
            poly = self.pieces[j].poly
            for q in range(len(low)):
                low[q][here] = (poly if q == 0 else poly.deriv(q))(tt[positions[here]])
        for q in range(len(low)):
            out[q][solved] = low[q]
        if order >= 3 and positions.size:
            high = self._ode_series(tt[solved], low, order)
            for q in range(3, order + 1):
                out[q][solved] = high[q]
        return [self.sign * v.reshape(shape) + 0.0 for v in out]

    def _ode_series(self, t: np.ndarray, low: list[np.ndarray], order: int) -> list[np.ndarray]:
        """Derivatives 0..order of theta* at ``t`` from the Taylor expansion of eq. (2a).

        The coefficients c_3..c_K (K = order + 2) of theta*(t + s) = sum c_j s^j solve the
        series identity k r*'' - r* theta'^2 + g sin(theta) = 0 at orders 2..K - 1, with
        c_0, c_1, c_2 the polynomial's: Newton's method on that (lower-Hessenberg) system,
        in least squares with a weak pull of c_K towards its start, which decides it where
        theta*' = 0 leaves the top coefficient free; c_K and c_(K-1) are discarded.
        Coefficients are scaled by the time scale h^j.
        """
        k, g = self.plant.inertia_ratio, self.plant.g
        K = order + 2
        h = 0.5
        n_t = t.size
        r = Taylor.from_derivatives(self._ball.derivatives(t, K + 1))
        r_ddot = r.derivative().derivative()  # order K - 1
        r = r.truncate(K - 1)
        c = np.zeros((K + 1, n_t))
        for q, value in enumerate(low):
            c[q] = value / math.factorial(q)
        start_top = c[K].copy()
        scale = h ** np.arange(K + 1)
        rows, cols = np.meshgrid(np.arange(K), np.arange(1, K + 1), indexing="ij")
        first_index = np.where((rows - cols + 1 >= 0) & (rows - cols + 1 < K), rows - cols + 1, K)
        second_index = np.where(rows - cols >= 0, rows - cols, K)
        columns = cols.astype(float)
        weights = scale[rows] / scale[cols]
        for _ in range(5):
            theta = Taylor(list(c))
            rate = theta.derivative()  # order K - 1
            sin_t, cos_t = theta.truncate(K - 1).sin_cos()
            residual = r_ddot * k - r * rate * rate + sin_t * g  # coefficients 0..K-1
            lift = r * rate * (-2.0)  # d residual / d c_j = lift * j s^(j-1) + g cos s^j
            # jac[n, j - 1] = j lift_(n-j+1) + g cos_(n-j), zero where an index is outside
            padded_lift = np.concatenate([np.stack(lift.c), np.zeros((1, n_t))])
            padded_cos = np.concatenate([np.stack(cos_t.c) * g, np.zeros((1, n_t))])
            jac = np.zeros((n_t, K + 1, K))
            jac[:, :K, :] = (
                padded_lift[first_index] * columns[:, :, None] + padded_cos[second_index]
            ).transpose(2, 0, 1) * weights
            jac[:, K, K - 1] = 1e-6
            rhs = np.concatenate(
                [np.stack(residual.c, axis=-1) * scale[:K],
                 (1e-6 * (c[K] - start_top) * scale[K])[:, None]], axis=1
            )
            # c_0, c_1, c_2 stay those of the polynomial (accurate; and at a turning point
            # c_2 picks the root of the quadratic G_2 = 0 that is theta*'s): unknowns
            # c_3..c_K from the rows G_2..G_(K-1) and the pull on c_K
            jac, rhs = jac[:, 2:, 2:], rhs[:, 2:]
            transposed = jac.transpose(0, 2, 1)
            step = np.linalg.solve(transposed @ jac, transposed @ rhs[..., None])[..., 0]
            c[3:] -= (step / scale[3:]).T
            size = max(1.0, float(np.max(np.abs(c[3:].T * scale[3:]))))
            if np.max(np.abs(step)) <= 1e-14 * size:
                break
        return [c[q] * math.factorial(q) for q in range(order + 1)]

    def series(self, t, order: int = 0) -> tuple[Taylor, Taylor, Taylor]:
        """Taylor series (r*, theta*, tau*) at ``t``, each of the given order (eq. (2b)).

        Parameters
        ----------
        t : float
            The expansion time [s].
        order : int, optional
            The order of each series.

        Returns
        -------
        r, theta, tau : Taylor
            The series of r* [m], theta* [rad] and tau* [N m].
        """
        t = finite_times(t)
        order = count(order, "order (the highest derivative)")
        scalar = isinstance(t, float | int)
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        r = self.ball.taylor(tt, order + 2)
        theta = Taylor.from_derivatives(self.angle_derivatives(tt, order + 2))
        tau = nominal_torque(self.plant, r, theta)
        r, theta = r.truncate(order), theta.truncate(order)
        if scalar:
            r, theta, tau = (Taylor([float(c[0]) for c in s.c]) for s in (r, theta, tau))
        return r, theta, tau

    def __repr__(self) -> str:
        return f"ExactNominal(plant={self.plant!r}, reference={self.reference.describe()!r})"


def _interpolant(x: np.ndarray, values: np.ndarray, a: float, b: float) -> Chebyshev:
    """The Chebyshev series through ``values`` at the points x_j = cos(pi j/n) of [a, b]."""
    n = x.size - 1
    # discrete cosine transform of type I
    j = np.arange(n + 1)
    weights = np.ones(n + 1)
    weights[0] = weights[-1] = 0.5
    basis = np.cos(np.pi * np.outer(j, j) / n)
    coef = (2.0 / n) * basis @ (weights * values)
    coef[0] *= 0.5
    coef[-1] *= 0.5
    return Chebyshev(coef, domain=[a, b])


def _force_residual(plant, r, r_ddot, theta, theta_dot):
    """(m + J_B/R^2) r'' - m r theta'^2 + m g sin(theta) [N]: the first row of eq. (2)."""
    return (plant.translational_inertia * r_ddot - plant.m * r * theta_dot**2
            + plant.m * plant.g * np.sin(theta))


def eq2_residuals(nominal, t) -> tuple[np.ndarray, np.ndarray]:
    """Residuals of the two rows of eq. (2) along a nominal at the times ``t`` [s].

    Returns ((m + J_B/R^2) r*'' - m r* theta*'^2 + m g sin theta* [N],
    (m r*^2 + J + J_B) theta*'' + 2 m r* r*' theta*' + m g r* cos theta* - tau* [N m]),
    from the nominal's own derivatives (works for the approximate nominal too: its first
    residual is minus the neglected centripetal force).

    Parameters
    ----------
    nominal : NominalTrajectory or ExactNominal
        The nominal motion (r*, theta*, tau*).
    t : array_like
        Times [s].

    Returns
    -------
    force : ndarray
        The residual of the first row of eq. (2) [N].
    torque : ndarray
        The residual of the second row [N m].
    """
    p = nominal.plant
    (r, r1, r2), (th, th1, th2), (tau, *_) = nominal.derivatives(np.asarray(t, dtype=float), 2)
    first = _force_residual(p, r, r2, th, th1)
    second = (p.m * r * r + p.J + p.J_B) * th2 + 2 * p.m * r * r1 * th1 + p.m * p.g * r * np.cos(
        th
    ) - tau
    return first, second


@lru_cache(maxsize=32)
def exact_nominal(plant: PlantParameters, reference) -> ExactNominal:
    """:class:`ExactNominal` of ``plant`` and ``reference``, built once per pair (cached).

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    reference : Reference or Maneuver
        The ball's reference r*(t) (a rest-to-rest move, see the module docstring).

    Returns
    -------
    ExactNominal
        The exact nominal of eq. (2b) along ``reference``.
    """
    return ExactNominal(plant, reference)
