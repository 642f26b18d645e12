"""Ball references r*(t): what the off-line planning of section 3 needs, and its built-ins.

The planning of eq. (6)-(7) needs nothing but a smooth ball position r*(t) with exact
derivatives; the paper closes (section 5) with "more difficult maneuvers including
trajectory tracking problems".  A :class:`Reference` supplies

* ``derivatives(t, order)`` -- [r*(t), r*'(t), ..., r*^(order)(t)] [m, m/s, m/s^2, ...]
  at a float or an array of times [s], exact to rounding, for any order;
* ``t_i``, ``t_f`` -- the window [s] in which it moves, with ``rest_before`` (r* is
  constant for t < t_i), ``rest_after`` (constant for t > t_f) and ``period`` (if not at
  rest after t_f: r* is periodic there with this period [s]); ``domain`` is the
  interval where it is defined at all;
* ``max_abs_acceleration`` -- (max |r*''| [m/s^2], time [s]) over the whole time axis,
  which :class:`bbtool.paper.planning.NominalTrajectory` checks against eq. (6).

Built-ins (the ``--reference`` choices of the command line):

* ``rest`` -- :class:`RestToRest`, the paper's eq. (5) (spline :func:`psi_polynomial`);
* ``waypoints`` -- :class:`Waypoints`, rest-to-rest moves of eq. (5) chained;
* ``harmonic`` -- :class:`Harmonic`, a sinusoid entered through the envelope psi;
* ``samples`` -- :class:`SampledReference`, a smoothing spline through measured samples;
* ``min-time`` -- :func:`bbtool.paper.min_time.plan_move`, the shortest rest-to-rest move under
  limits on theta, theta', tau and r' (or one of a given duration with the least peak
  angle or torque effort).

Write your own by subclassing :class:`Reference` and implementing
:meth:`Reference.derivatives`.
"""

from __future__ import annotations

import bisect
import csv
import math
import os
from collections.abc import Sequence
from functools import cached_property, lru_cache

import numpy as np
from numpy.polynomial import Polynomial

from ..base.errors import InfeasibleManeuverError, ParameterError
from ..base.parameters import Maneuver, PlantParameters, _finite
from ..base.taylor import Taylor
from ..base.validate import parse_float

__all__ = [
    "Reference",
    "as_reference",
    "PAPER_PSI_GAMMAS",
    "psi_polynomial",
    "RestToRest",
    "shortest_feasible_duration",
    "rest_to_rest_maneuver",
    "Waypoints",
    "Harmonic",
    "SampledReference",
    "REFERENCE_NAMES",
    "OBJECTIVES",
    "DEFAULT_AMPLITUDE",
    "DEFAULT_PERIOD",
    "TRACKING_CONTINUITY",
    "require_continuity",
]

#: The built-in references, by their command-line name.
#: (``optimal`` was the name of ``min-time`` and is refused with a pointer to it.)
REFERENCE_NAMES = ("rest", "waypoints", "harmonic", "samples", "min-time")

#: The objectives of the min-time reference (:func:`bbtool.paper.min_time.plan_move`): the
#: shortest move within the limits, or over a given duration the least peak |theta*| or
#: the least torque effort.
OBJECTIVES = ("min-time", "min-peak-angle", "min-effort")

#: Defaults of the harmonic reference: amplitude A [m] and period P [s].
DEFAULT_AMPLITUDE, DEFAULT_PERIOD = 0.1, math.pi

#: The continuity class every analysis and design of a nominal needs: r* in C^4, so that
#: theta* (from r*''), theta*' (from r*''') and tau* (from r*'''', eq. (7)) -- the state
#: x*(t) a controller tracks, its feed-forward torque and the entries of A(t), b(t) of
#: eq. (8) -- are continuous.  Higher derivatives, which the Silverman-Meadows recursion
#: and the exact LTV designs also evaluate, are taken on each polynomial piece (see the
#: guide docs/guides/min_time_planning.rst).
TRACKING_CONTINUITY = 4

#: Equally spaced samples over which a general reference's peak acceleration is searched.
_PEAK_SEARCH_SAMPLES = 4001


class Reference:
    """A ball reference r*(t) [m] with exact derivatives of any order (see the module doc).

    Subclasses set ``t_i``, ``t_f`` (and ``rest_before``, ``rest_after``, ``period``,
    ``domain`` where the defaults, at rest outside [t_i, t_f] and defined everywhere, do
    not hold) and implement :meth:`derivatives`.

    Attributes
    ----------
    continuity : int or None
        r* is C^continuity on the whole time axis (None: not stated, not checked).
    """

    name = "reference"
    # r* is C^continuity on the whole time axis (None: not stated, not checked)
    continuity: int | None = None
    t_i: float
    t_f: float
    rest_before: bool = True
    rest_after: bool = True
    period: float | None = None
    domain: tuple[float, float] = (-math.inf, math.inf)

    def derivatives(self, t, order: int) -> list:
        """[r*(t), r*'(t), ..., r*^(order)(t)] [m, m/s, ...]; ``t`` a float or an array [s].

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int
            The highest derivative wanted.

        Returns
        -------
        list
            ``order + 1`` values (or arrays of the shape of ``t``).
        """
        raise NotImplementedError

    def taylor(self, t, order: int) -> Taylor:
        """Taylor series of r*(t + s) to the given order.

        Parameters
        ----------
        t : float
            The expansion time [s].
        order : int
            The order of the series.

        Returns
        -------
        Taylor
            The series, coefficients r*^(k)(t) / k! [m/s^k].
        """
        return Taylor.from_derivatives(self.derivatives(t, order))

    def __call__(self, t):
        return self.derivatives(t, 0)[0]

    @property
    def table_interval(self) -> tuple[float, float]:
        """[a, b] [s] outside which r* is at rest, periodic (one period after t_f) or undefined."""
        return self.t_i, self.t_f + (self.period or 0.0)

    @cached_property
    def max_abs_acceleration(self) -> tuple[float, float]:
        """(max |r*''| [m/s^2], time of the maximum [s]) over the whole time axis.

        Searched over fine samples of
        :attr:`~bbtool.paper.references.Reference.table_interval` and refined by a bounded
        scalar search around the best sample (a reference at rest has r*'' = 0 outside).
        """
        a, b = self.table_interval
        return _peak(lambda t: self.derivatives(t, 2)[2], a, b)

    @cached_property
    def max_abs_position(self) -> tuple[float, float]:
        """(max |r*| [m], time of the maximum [s]) over the whole time axis: what must stay
        on the beam, below its half-length L (:class:`bbtool.paper.planning.NominalTrajectory`).

        Searched like :attr:`max_abs_acceleration`; the built-ins know theirs exactly (or
        by a bound that is reached).
        """
        a, b = self.table_interval
        return _peak(lambda t: self.derivatives(t, 0)[0], a, b)

    @property
    def reaches_origin(self) -> bool:
        """True when r*(t) = 0 somewhere on
        :attr:`~bbtool.paper.references.Reference.table_interval` (a search over samples)."""
        a, b = self.table_interval
        r = np.asarray(self.derivatives(np.linspace(a, b, _PEAK_SEARCH_SAMPLES), 0)[0])
        return bool(r.min() <= 0.0 <= r.max())

    def infeasibility_hint(self, plant, argument: float) -> str:
        """What would make eq. (6) feasible, given the peak ``argument`` (>= 1) of its arcsin.

        Parameters
        ----------
        plant : PlantParameters
            The plant (SI units).
        argument : float
            The peak (>= 1) of the arcsin of eq. (6).

        Returns
        -------
        str
            The hint, for an error message.
        """
        return (
            f"the reference must move more slowly or less far (its accelerations scaled by "
            f"less than {1.0 / argument:.4g} would do)"
        )

    def describe(self) -> str:
        """One line saying what this reference is (for the command line's text output).

        Returns
        -------
        str
            The line.
        """
        return f"{self.name} reference, moving during [{self.t_i:g}, {self.t_f:g}] s"


def require_continuity(reference, analysis: str, order: int = TRACKING_CONTINUITY) -> None:
    """Refuse a reference that is not of class C^order: a ParameterError naming the order.

    ``analysis`` names what needs it (e.g. "the paper state-feedback design").  A
    reference whose ``continuity`` is None (a subclass that does not say) is accepted.

    Parameters
    ----------
    reference : Reference
        The reference checked.
    analysis : str
        What needs the continuity, for the error message.
    order : int, optional
        The continuity class required.
    """
    continuity = getattr(reference, "continuity", None)
    if continuity is None or continuity >= order:
        return
    broken = {
        1: "theta* = -arcsin(rho r*''/g) jumps",
        2: "theta*' (from r*''') jumps",
        3: "tau* of eq. (7) (from r*'''') jumps",
    }.get(continuity, "a derivative it needs jumps")
    raise ParameterError(
        f"{analysis} needs a reference r* of class C^{order} (theta*, theta*' and tau* "
        f"continuous), but this {getattr(reference, 'name', 'given')} reference is only "
        f"C^{continuity}: {broken}; use a smoothness of at least {order} (smoothness "
        f"{order}) or eq. (5) itself", parameter="smoothness",
    )


def rest_to_rest_maneuver(nominal) -> Maneuver:
    """The Maneuver of eq. (5) a nominal follows; InfeasibleManeuverError for other references.

    eq. (4) is solved here for the rest-to-rest polynomial of eq. (5) (or its psi family)
    only: reference ``rest``, or ``waypoints`` with two waypoints.

    Parameters
    ----------
    nominal : NominalTrajectory
        A nominal.

    Returns
    -------
    Maneuver
        Its maneuver (ends [m], times [s], smoothness).

    Examples
    --------
    >>> import bbtool as bb
    >>> from bbtool.paper.references import rest_to_rest_maneuver
    >>> rest_to_rest_maneuver(bb.NominalTrajectory()) == bb.Maneuver()
    True
    """
    if nominal.maneuver is None:
        raise InfeasibleManeuverError(
            "the exact angle planning of eq. (4) is carried out for the rest-to-rest "
            "maneuver of eq. (5) only (reference rest, or two waypoints), not for the "
            f"'{nominal.reference.name}' reference", parameter=("reference", "waypoints"),
        )
    return nominal.maneuver


def _peak(fun, a: float, b: float) -> tuple[float, float]:
    """(max |fun| on [a, b], where): a search over samples, then a bounded search about the
    best one."""
    from scipy.optimize import minimize_scalar

    t = np.linspace(a, b, _PEAK_SEARCH_SAMPLES)
    values = np.abs(np.asarray(fun(t), dtype=float))
    if not np.all(np.isfinite(values)):
        at = float(t[np.argmin(np.isfinite(values))])
        raise ParameterError(f"the reference's r*'' is not finite at t = {at:.6g} s")
    k = int(np.argmax(values))
    best, at = float(values[k]), float(t[k])
    lo, hi = t[max(k - 1, 0)], t[min(k + 1, t.size - 1)]
    if hi > lo:
        found = minimize_scalar(
            lambda s: -abs(float(fun(np.array([s]))[0])),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-12 * max(1.0, abs(hi))},
        )
        if -found.fun > best:
            best, at = float(-found.fun), float(found.x)
    return best, at


def as_reference(reference) -> Reference:
    """A :class:`Reference` from a Reference or a :class:`~bbtool.base.parameters.Maneuver`.

    Parameters
    ----------
    reference : Reference or Maneuver
        A reference, or a maneuver (the rest-to-rest move of eq. (5)).

    Returns
    -------
    Reference
        ``reference`` itself, or the move of the maneuver.
    """

    if isinstance(reference, Reference):
        return reference
    if isinstance(reference, Maneuver):
        return RestToRest(reference)
    raise ParameterError(
        "maneuver must be a bbtool Maneuver or a bbtool.paper.references.Reference (rest, "
        f"waypoints, harmonic, samples, min-time or your own subclass), got {reference!r}"
    )


# -- rest to rest, eq. (5) ----------------------------------------------------------------
#: gamma_1..gamma_6 of eq. (5) (unrelated to the gamma_i of section 4.1).
PAPER_PSI_GAMMAS = (252.0, 1050.0, 1800.0, 1575.0, 700.0, 126.0)


@lru_cache(maxsize=None)
def psi_polynomial(smoothness: int | None = None) -> Polynomial:
    """The spline psi(s) of eq. (5) as a polynomial in normalized time s = (t - t_i)/(t_f - t_i).

    ``smoothness=None`` gives eq. (5) exactly,

        psi(s) = s^5 (252 - 1050 s + 1800 s^2 - 1575 s^3 + 700 s^4 - 126 s^5),

    a degree-10 polynomial with psi(0) = 0, psi(1) = 1, derivatives 1..4 vanishing at
    s = 0 and 1..5 vanishing at s = 1.  An integer n >= 1 gives the symmetric member of
    the family, of degree 2n + 1, with derivatives 1..n vanishing at both ends:

        psi_n(s) = s^(n+1) sum_{j=0}^{n} (-1)^j C(n+j, j) C(2n+1, n-j) s^j.

    Parameters
    ----------
    smoothness : int, optional
        n >= 1 for the member psi_n of the family; None for eq. (5).

    Examples
    --------
    >>> psi = psi_polynomial()
    >>> psi.degree(), float(psi(0.0)), float(psi(0.5)), float(psi(1.0))
    (10, 0.0, 0.623046875, 1.0)
    >>> psi_polynomial(smoothness=1).coef.tolist()  # 3 s^2 - 2 s^3
    [0.0, 0.0, 3.0, -2.0]
    """
    if smoothness is None:
        coefficients = [0.0] * 5 + [(-1) ** j * g for j, g in enumerate(PAPER_PSI_GAMMAS)]
    else:
        n = int(smoothness)
        coefficients = [0.0] * (n + 1) + [
            float((-1) ** j * math.comb(n + j, j) * math.comb(2 * n + 1, n - j))
            for j in range(n + 1)
        ]
    return Polynomial(coefficients)


def _over_power(x, T: float, k: int):
    """x / T**k, also when T**k overflows or underflows (extreme durations T [s]).

    ``T**k`` on floats raises OverflowError for T above about 1e154 (k = 2); dividing k
    times by T then gives the correctly rounded-to-zero (or infinite) result instead.
    """
    try:
        power = T**k
    except OverflowError:
        power = math.inf
    if 0.0 < power < math.inf:
        return x / power
    for _ in range(k):
        x = x / T
    return x


def _horner(coefficients: tuple[float, ...], s: float) -> float:
    acc = 0.0
    for c in reversed(coefficients):
        acc = acc * s + c
    return acc


class RestToRest(Reference):
    """The ball's nominal position r*(t) of section 3 (eq. (5)): the ``rest`` reference.

    r*(t) = r_init for t < t_i, r_init + (r_final - r_init) psi((t - t_i)/(t_f - t_i)) on
    [t_i, t_f], and r_final for t > t_f [m].  At t = t_i and t = t_f the expansion of the
    polynomial piece is used (r* is C^4 there for eq. (5); higher derivatives jump).

    Parameters
    ----------
    maneuver : Maneuver
        End points, window and (``smoothness``) the member of the psi family of eq. (5).
    psi : Polynomial, optional
        Another psi in s (psi(0) = 0, psi(1) = 1), e.g. the optimized one of
        :class:`bbtool.paper.min_time.MinTimeMove`; then ``maneuver`` attribute is set by the
        subclass (eq. (4) is solved for eq. (5)'s family only).
    """

    name = "rest"

    def __init__(self, maneuver: Maneuver = Maneuver(), psi: Polynomial | None = None) -> None:
        # ``move`` is the window and the end points; ``maneuver`` (the same object) says
        # that psi is eq. (5)'s family, which eq. (4) relies on (None for another psi)
        self.move = self.maneuver = maneuver
        self.t_i, self.t_f = maneuver.t_i, maneuver.t_f
        # eq. (5): psi^(1..4)(0) = 0 (C^4 at t_i); the family member n: C^n at both ends
        if psi is None:
            self.continuity = 4 if maneuver.smoothness is None else int(maneuver.smoothness)
        self.psi = psi_polynomial(maneuver.smoothness) if psi is None else psi
        # psi is evaluated about s = 0 on the first half of the window and, as
        # psi(1 + u) - 1, about s = 1 on the second: the large coefficients of eq. (5)
        # would otherwise cancel near t_f (r*'' off by ~1e-13 m/s^2 instead of ~1e-18).
        about_one = self.psi(Polynomial([1.0, 1.0])) - 1.0
        self._derivative_polys = [self.psi]
        self._end_polys = [about_one]
        self._scalar_coeffs: list[tuple[float, ...]] = [tuple(map(float, self.psi.coef))]
        self._end_coeffs: list[tuple[float, ...]] = [tuple(map(float, about_one.coef))]

    @cached_property
    def max_abs_position(self) -> tuple[float, float]:
        """Exact for eq. (5)'s family, whose psi is monotone: the farther end point (at t_i
        or t_f); searched for another psi."""
        if self.psi is not psi_polynomial(self.move.smoothness):
            return super().max_abs_position
        mv = self.move
        if abs(mv.r_final) >= abs(mv.r_init):
            return abs(mv.r_final), mv.t_f
        return abs(mv.r_init), mv.t_i

    def _psi_derivative(self, k: int) -> Polynomial:
        while len(self._derivative_polys) <= k:
            self._derivative_polys.append(self._derivative_polys[-1].deriv())
            self._end_polys.append(self._end_polys[-1].deriv())
            self._scalar_coeffs.append(tuple(map(float, self._derivative_polys[-1].coef)))
            self._end_coeffs.append(tuple(map(float, self._end_polys[-1].coef)))
        return self._derivative_polys[k]

    def _psi_values(self, s, k: int):
        """psi^(k)(s) (for k = 0: psi(s) - 1 where s > 1/2), exact about the nearer end."""
        if isinstance(s, float):
            if s <= 0.5:
                return _horner(self._scalar_coeffs[k], s)
            return _horner(self._end_coeffs[k], s - 1.0)
        return np.where(s <= 0.5, self._derivative_polys[k](s), self._end_polys[k](s - 1.0))

    def derivatives(self, t, order: int) -> list:
        """[r*(t), r*'(t), ..., r*^(order)(t)] in [m], [m/s], ...; ``t`` a float or an array [s].

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int
            The highest derivative wanted.

        Returns
        -------
        list
            ``order + 1`` values (or arrays of the shape of ``t``).
        """
        mv = self.move
        T, dr = mv.duration, mv.distance
        self._psi_derivative(order)
        if isinstance(t, float | int):
            inside = mv.t_i <= t <= mv.t_f
            s = min(max((float(t) - mv.t_i) / T, 0.0), 1.0)
            if t > mv.t_f:
                value = mv.r_final
            elif s <= 0.5:
                value = mv.r_init + dr * self._psi_values(s, 0)
            else:
                value = mv.r_final + dr * self._psi_values(s, 0)
            out = [value]
            for k in range(1, order + 1):
                rate = _over_power(dr * self._psi_values(s, k), T, k) + 0.0  # no -0.0
                out.append(rate if inside else 0.0)
            return out
        t = np.asarray(t, dtype=float)
        inside = (t >= mv.t_i) & (t <= mv.t_f)
        s = np.clip((t - mv.t_i) / T, 0.0, 1.0)
        start = np.where(s <= 0.5, mv.r_init, mv.r_final)
        out = [np.where(t > mv.t_f, mv.r_final, start + dr * self._psi_values(s, 0))]
        for k in range(1, order + 1):
            rate = _over_power(dr * self._psi_values(s, k), T, k) + 0.0  # no -0.0
            out.append(np.where(inside, rate, 0.0))
        return out

    @property
    def reaches_origin(self) -> bool:
        """True when the move passes through r = 0 (where eq. (4) is singular)."""
        return self.move.reaches_origin

    def infeasibility_hint(self, plant: PlantParameters, argument: float) -> str:
        mv = self.move
        shortest = shortest_feasible_duration(plant, mv)
        return (
            f"for a distance of {abs(mv.distance):g} m t_f - t_i must exceed "
            f"{shortest:.4g} s (got {mv.duration:g} s)"
        )

    @cached_property
    def max_abs_acceleration(self) -> tuple[float, float]:
        """(max |r*''| [m/s^2], time of the maximum [s]) over the whole time axis, exactly.

        The extrema of psi'' are at the real roots of psi''' in [0, 1] or at the ends.
        """
        mv = self.move
        psi2, psi3 = self._psi_derivative(2), self._psi_derivative(3)
        candidates = [0.0, 1.0] + [
            z.real for z in psi3.roots() if abs(z.imag) < 1e-9 and 0.0 <= z.real <= 1.0
        ]
        s_star = max(candidates, key=lambda s: abs(psi2(s)))
        value = _over_power(abs(mv.distance * float(psi2(s_star))), mv.duration, 2)
        return float(value), float(mv.t_i + s_star * mv.duration)


def shortest_feasible_duration(plant: PlantParameters, maneuver: Maneuver) -> float:
    """Infimum of t_f - t_i [s] for which eq. (6) is defined: |(1 + J_B/(m R^2)) r*''/g| < 1.

    r*'' scales as (r_final - r_init)/(t_f - t_i)^2, so the bound is
    sqrt((1 + J_B/(m R^2)) |r_final - r_init| max|psi''| / g).

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    maneuver : Maneuver
        The maneuver; its duration is not used, only its ends.

    Returns
    -------
    float
        The infimum [s].
    """
    unit = RestToRest(maneuver.replace(t_i=0.0, t_f=1.0))
    return math.sqrt(plant.inertia_ratio * unit.max_abs_acceleration[0] / plant.g)



# -- waypoints -----------------------------------------------------------------------------
class Waypoints(Reference):
    """Rest at R_1 until T_1, then eq. (5) from R_k to R_(k+1) during [T_k, T_(k+1)] for each k.

    After the last waypoint the ball rests at R_n.  Each move is the paper's rest-to-rest
    spline psi (of the given ``smoothness``), so ``Waypoints([(2, 0.8), (5.5, 0.3)])`` is
    exactly the paper's maneuver.  At a waypoint the move that starts there is used.

    Parameters
    ----------
    points : sequence of (T [s], R [m])
        At least two waypoints with strictly increasing times.
    smoothness : int or None
        The psi of every move (see :func:`psi_polynomial`).

    Examples
    --------
    Two waypoints are the paper's maneuver: rest at 0.8 m, eq. (5) during [2, 5.5] s, rest
    at 0.3 m.  Half-way, r* = 0.8 - 0.5 psi(1/2) with psi(1/2) = 19.9375 / 32 from eq. (5):

    >>> from bbtool.paper.references import Waypoints
    >>> ref = Waypoints([(2, 0.8), (5.5, 0.3)])
    >>> float(ref(0.0)), float(ref(3.75)), 0.8 - 0.5 * 19.9375 / 32, float(ref(8.0))
    (0.8, 0.48847656250000004, 0.48847656250000004, 0.3)
    >>> ref.describe()
    'waypoints 0.8 m at 2 s, 0.3 m at 5.5 s'
    """

    name = "waypoints"

    def __init__(self, points: Sequence[Sequence[float]], smoothness: int | None = None) -> None:

        try:
            pairs = [(t, r) for t, r in points]
        except (TypeError, ValueError):
            raise ParameterError(
                "waypoints must be pairs (T [s], R [m]) of numbers, e.g. [(2, 0.8), (5.5, 0.3)]",
                parameter="waypoints",
            ) from None
        if len(pairs) < 2:
            raise ParameterError(
                f"waypoints need at least two (T, R) pairs (a start and an end), got {len(pairs)}",
                parameter="waypoints",
            )
        try:  # numbers by the one rule of real_number: no strings, no booleans
            pairs = [(_finite("Waypoints", f"T{k}", t), _finite("Waypoints", f"R{k}", r))
                     for k, (t, r) in enumerate(pairs, start=1)]
        except ParameterError as exc:
            raise ParameterError(f"waypoints must be pairs (T [s], R [m]) of numbers: {exc}",
                                 parameter="waypoints") from None
        for k in range(1, len(pairs)):
            if not pairs[k][0] > pairs[k - 1][0]:
                raise ParameterError(
                    f"waypoint times must increase strictly: T{k + 1} = {pairs[k][0]:g} s is not "
                    f"after T{k} = {pairs[k - 1][0]:g} s"
                )
        self.points = tuple(pairs)
        self.smoothness = smoothness
        self.segments = tuple(
            RestToRest(Maneuver(r0, r1, t0, t1, smoothness))
            for (t0, r0), (t1, r1) in zip(pairs[:-1], pairs[1:], strict=True)
        )
        self._starts = [seg.t_i for seg in self.segments]
        self.continuity = self.segments[0].continuity
        self.t_i, self.t_f = pairs[0][0], pairs[-1][0]
        self.breakpoints = tuple(t for t, _ in pairs)

    @property
    def maneuver(self):
        """The single rest-to-rest maneuver of two waypoints (eq. (4) can plan it), else None."""
        return self.segments[0].maneuver if len(self.segments) == 1 else None

    def _segment(self, t: float) -> int:
        return min(max(bisect.bisect_right(self._starts, t) - 1, 0), len(self.segments) - 1)

    def derivatives(self, t, order: int) -> list:
        if isinstance(t, float | int):
            return self.segments[self._segment(float(t))].derivatives(float(t), order)
        t = np.asarray(t, dtype=float)
        index = np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0, None)
        index = np.minimum(index, len(self.segments) - 1)
        # each move evaluated where it applies (np.choose takes at most 64 moves)
        out = [np.empty(t.shape) for _ in range(order + 1)]
        for j, seg in enumerate(self.segments):
            where = index == j
            if np.any(where):
                part = seg.derivatives(t[where], order)
                for k in range(order + 1):
                    out[k][where] = part[k]
        return out

    @cached_property
    def max_abs_acceleration(self) -> tuple[float, float]:
        """Exact: the largest of the moves' peaks (eq. (5) on each)."""
        return max((seg.max_abs_acceleration for seg in self.segments), key=lambda p: p[0])

    @cached_property
    def max_abs_position(self) -> tuple[float, float]:
        """Exact: the farthest waypoint (each move of eq. (5) is monotone)."""
        return max((seg.max_abs_position for seg in self.segments), key=lambda p: p[0])

    @property
    def reaches_origin(self) -> bool:
        """True when one of the moves passes through r = 0 (where eq. (4) is singular)."""
        return any(seg.reaches_origin for seg in self.segments)

    def infeasibility_hint(self, plant, argument: float) -> str:

        worst = max(
            range(len(self.segments)), key=lambda k: self.segments[k].max_abs_acceleration[0]
        )
        mv = self.segments[worst].maneuver
        shortest = shortest_feasible_duration(plant, mv)
        return (
            f"the move from waypoint {worst + 1} ({mv.r_init:g} m at {mv.t_i:g} s) to "
            f"waypoint {worst + 2} ({mv.r_final:g} m at {mv.t_f:g} s) needs more than "
            f"{shortest:.4g} s"
        )

    def describe(self) -> str:
        text = ", ".join(f"{r:g} m at {t:g} s" for t, r in self.points)
        return f"waypoints {text}"


# -- harmonic ------------------------------------------------------------------------------
#: Shortest harmonic period [s]: omega^k of the derivatives stays finite, and a ball on a
#: real beam cannot follow anything faster (|r*''| = A omega^2 meets eq. (6) only for
#: A below a micrometre at this period).
HARMONIC_MIN_PERIOD = 1e-3


class Harmonic(Reference):
    """r*(t) = r_init + A psi(s) sin(2 pi (t - t_i)/P), s = (t - t_i)/(t_f - t_i) clipped to [0, 1].

    At rest at r_init until t_i; blended into the sinusoid during [t_i, t_f] with the
    paper's psi of eq. (5) (or the member ``smoothness`` of its family) as envelope; the
    sinusoid r_init + A sin(2 pi (t - t_i)/P) exactly for t >= t_f (periodic there).
    With eq. (5), r* is C^5 at t_i and t_f.  Derivatives by the Leibniz rule, exactly.

    Parameters
    ----------
    r_init : float
        Rest position and mean of the sinusoid [m].
    amplitude : float
        A [m] (finite; a negative A starts downwards).
    period : float
        P [s] (> 0).
    t_i, t_f : float
        The blending window [s] (t_f > t_i).
    smoothness : int or None
        The envelope psi (see :func:`psi_polynomial`).

    Examples
    --------
    After t_f the reference is the sinusoid itself; with the default period pi s,
    r*(6) = 0.5 + 0.1 sin(2 (6 - 2)):

    >>> import math
    >>> from bbtool.paper.references import Harmonic
    >>> ref = Harmonic()
    >>> round(float(ref(6.0)), 12) == round(0.5 + 0.1 * math.sin(8.0), 12)
    True
    >>> float(ref(1.0)), ref.rest_after, ref.period == math.pi
    (0.5, False, True)
    """

    name = "harmonic"
    rest_after = False

    def __init__(
        self,
        r_init: float = 0.5,
        amplitude: float = DEFAULT_AMPLITUDE,
        period: float = DEFAULT_PERIOD,
        t_i: float = 2.0,
        t_f: float = 5.5,
        smoothness: int | None = None,
    ) -> None:

        self.r_init = _finite("Harmonic", "r_init", r_init)
        self.amplitude = _finite("Harmonic", "amplitude", amplitude)
        period = _finite("Harmonic", "period", period)
        if not period >= HARMONIC_MIN_PERIOD:
            raise ParameterError(
                f"Harmonic.period must be a positive time of at least {HARMONIC_MIN_PERIOD:g} "
                f"s, got {period:g} s (the derivatives of a shorter period overflow, and no ball "
                "follows it)", parameter="period",
            )
        self.period = period
        self.omega = 2.0 * math.pi / period
        # psi and its derivatives in t, at rest outside the window: a unit move 0 -> 1
        self.envelope = RestToRest(Maneuver(0.0, 1.0, t_i, t_f, smoothness))
        self.smoothness = smoothness
        # eq. (5)'s envelope is C^4 at t_i and C^5 at t_f; times sin (0 at t_i) the move is
        # C^5; a member n of the family gives C^n (at t_f)
        self.continuity = 5 if smoothness is None else int(smoothness)
        self.t_i, self.t_f = self.envelope.t_i, self.envelope.t_f

    def _sine_derivative(self, tau, k: int):
        """d^k/dt^k sin(omega tau) = omega^k sin(omega tau + k pi/2), exact signs for k mod 4."""
        phase = self.omega * tau
        base = (np.sin, np.cos, lambda x: -np.sin(x), lambda x: -np.cos(x))[k % 4](phase)
        return self.omega**k * base

    def derivatives(self, t, order: int) -> list:
        scalar = isinstance(t, float | int)
        t = float(t) if scalar else np.asarray(t, dtype=float)
        psi = self.envelope.derivatives(t, order)
        tau = t - self.t_i
        sines = [self._sine_derivative(tau, k) for k in range(order + 1)]
        out = []
        for n in range(order + 1):
            total = sum(math.comb(n, j) * psi[j] * sines[n - j] for j in range(n + 1))
            value = self.amplitude * total + (self.r_init if n == 0 else 0.0)
            out.append(float(value) if scalar else value + 0.0 * t)
        return out

    @cached_property
    def max_abs_acceleration(self) -> tuple[float, float]:
        """The larger of the blending window's peak (searched) and A omega^2 after t_f."""
        during = _peak(lambda t: self.derivatives(t, 2)[2], self.t_i, self.t_f)
        # after t_f, |r*''| = |A| omega^2 |sin|: first reached where |sin| = 1
        phase = self.omega * (self.t_f - self.t_i)
        to_peak = ((math.pi / 2.0 - phase) % math.pi) / self.omega
        after = (abs(self.amplitude) * self.omega**2, self.t_f + to_peak)
        return max(during, after, key=lambda p: p[0])

    @cached_property
    def max_abs_position(self) -> tuple[float, float]:
        """|r_init| + |A|, reached after t_f where |sin| = 1 with the sign of r_init (the
        envelope psi stays within [0, 1], so nothing before t_f goes farther)."""
        # first t >= t_f with A sin(omega (t - t_i)) = +|A| sign(r_init)
        outward = (self.amplitude >= 0.0) == (self.r_init >= 0.0)
        target = math.pi / 2.0 if outward else -math.pi / 2.0
        phase = self.omega * (self.t_f - self.t_i)
        to_peak = ((target - phase) % (2.0 * math.pi)) / self.omega
        return abs(self.r_init) + abs(self.amplitude), self.t_f + to_peak

    @property
    def reaches_origin(self) -> bool:
        """True when the range r_init -/+ |A| contains r = 0 (where eq. (4) is singular)."""
        return self.r_init - abs(self.amplitude) <= 0.0 <= self.r_init + abs(self.amplitude)

    def infeasibility_hint(self, plant, argument: float) -> str:
        largest = abs(self.amplitude) / argument
        return (
            f"for a period of {self.period:g} s the amplitude must be below {largest:.4g} m "
            f"(got {abs(self.amplitude):g} m), or the period longer"
        )

    def describe(self) -> str:
        return (
            f"harmonic r* = {self.r_init:g} + {self.amplitude:g} sin(2 pi (t - {self.t_i:g})/"
            f"{self.period:g}) m, blended in during [{self.t_i:g}, {self.t_f:g}] s"
        )


# -- sampled -------------------------------------------------------------------------------
#: Spline degree of :class:`SampledReference`: derivatives 0..DEGREE-1 are continuous,
#: enough for the LTV designs (which differentiate r* up to about 10 times).
SAMPLES_DEGREE = 11

#: Largest reference file read [bytes] (a million samples of a few dozen bytes each).
MAX_REFERENCE_BYTES = 64 << 20

#: Most samples read from a reference file (a 1 ms sampling of 1000 s).
MAX_REFERENCE_ROWS = 1_000_000

#: Default bound on the fit error max |r_spline(t_k) - r_k| [m].
SAMPLES_MAX_FIT_ERROR = 1e-3


class SampledReference(Reference):
    """A smoothing spline of degree ``degree`` through samples (t_k, r_k) [s, m].

    The spline (``scipy.interpolate.make_splrep``) is the smoothest one of its degree
    whose residual sum of squares is at most n sigma^2, sigma the noise level estimated
    from the sixth differences of the samples (median |Delta^6 r| / (0.6745 sqrt(924)),
    the estimate for normal noise, to which a smooth signal adds little); its fit error
    ``fit_error`` = max_k |r*(t_k) - r_k| [m] must not exceed ``max_fit_error``, else the
    samples are too rough for the derivatives the designs need and a
    :class:`~bbtool.base.errors.ParameterError` says so.  The reference is defined on [t_1, t_n]
    only (``domain``): a simulation horizon must lie inside it.

    Parameters
    ----------
    t, r : array_like
        Sample times [s] (strictly increasing, at least ``degree + 2`` of them) and ball
        positions [m].
    degree : int
        Spline degree (default :data:`SAMPLES_DEGREE`; derivatives up to degree - 1 are
        continuous).
    max_fit_error : float
        Largest accepted fit error [m] (default :data:`SAMPLES_MAX_FIT_ERROR`).
    source : str
        Where the samples come from, named in error messages (a file name).

    Examples
    --------
    Samples of r(t) = 0.5 + 0.1 sin(t) without noise give the sinusoid back, derivatives
    included (r*'(4) = 0.1 cos(4)):

    >>> import math
    >>> import numpy as np
    >>> from bbtool.paper.references import SampledReference
    >>> t = np.linspace(0.0, 8.0, 161)
    >>> ref = SampledReference(t, 0.5 + 0.1 * np.sin(t))
    >>> r, r_dot = ref.derivatives(4.0, 1)
    >>> abs(float(r) - (0.5 + 0.1 * math.sin(4.0))) < 1e-9
    True
    >>> abs(float(r_dot) - 0.1 * math.cos(4.0)) < 1e-9
    True
    >>> ref.domain, ref.fit_error < 1e-9
    ((0.0, 8.0), True)
    """

    name = "samples"
    rest_before = False
    rest_after = False
    #: Attributes computed from the samples and options (a study's configuration, which
    #: :func:`bbtool.studies.distributed.describe` writes, leaves them out).
    derived_attributes = ("spline",)

    def __init__(
        self,
        t,
        r,
        *,
        degree: int = SAMPLES_DEGREE,
        max_fit_error: float = SAMPLES_MAX_FIT_ERROR,
        source: str = "samples",
    ) -> None:
        from scipy.interpolate import make_splrep

        t = np.asarray(t, dtype=float).ravel()
        r = np.asarray(r, dtype=float).ravel()
        if t.size != r.size:
            raise ParameterError(f"{source}: {t.size} times but {r.size} positions")
        if t.size < degree + 2:
            raise ParameterError(
                f"{source}: a spline of degree {degree} needs at least {degree + 2} samples, "
                f"got {t.size}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
            raise ParameterError(f"{source}: every time and position must be a finite number")
        steps = np.diff(t)
        if np.any(steps <= 0.0):
            k = int(np.argmax(steps <= 0.0))
            raise ParameterError(
                f"{source}: sample times must increase strictly, but t = {t[k + 1]:g} s follows "
                f"t = {t[k]:g} s"
            )
        self.max_fit_error = _finite("SampledReference", "max_fit_error", max_fit_error)
        if self.max_fit_error <= 0.0:
            raise ParameterError(f"max_fit_error must be positive [m], got {max_fit_error:g}")
        self.source, self.degree = source, int(degree)
        self.samples_t, self.samples_r = t, r
        noise = float(np.median(np.abs(np.diff(r, 6)))) / (0.6745 * math.sqrt(924.0))
        smoothing = t.size * noise**2
        self.spline = make_splrep(t, r, k=self.degree, s=smoothing)
        self._splines = [self.spline]
        self.fit_error = float(np.max(np.abs(self.spline(t) - r)))
        if not self.fit_error <= self.max_fit_error:
            raise ParameterError(
                f"{source}: the samples are too rough for a spline of degree {self.degree} "
                f"(needed for the derivatives of the design): fit error {self.fit_error:.3g} m "
                f"exceeds {self.max_fit_error:g} m; give smoother or denser samples"
            )
        self.t_i, self.t_f = float(t[0]), float(t[-1])
        self.domain = (self.t_i, self.t_f)
        self.continuity = self.degree - 1

    @classmethod
    def from_csv(cls, path: str | os.PathLike, **options) -> SampledReference:
        """Read samples from a CSV file with a header row naming the columns ``t`` and ``r``.

        The file is UTF-8 text (a leading byte-order mark, as spreadsheets write it, is
        skipped) of at most :data:`MAX_REFERENCE_BYTES` bytes and
        :data:`MAX_REFERENCE_ROWS` rows; a file that never ends (``/dev/zero``) is refused
        once past that size.  Cells hold numbers written plainly
        (:func:`bbtool.base.validate.parse_float`; spaces around a cell are allowed, ``1_000`` and
        non-ASCII digits are not).  Errors name the file and the line, never its contents (it may
        be any file).

        Parameters
        ----------
        path : str or os.PathLike
            The CSV file.
        **options
            The keyword arguments of :class:`SampledReference` (``degree``, ``max_fit_error``).

        Returns
        -------
        SampledReference
            The reference, its ``source`` the file name.
        """
        name = os.fspath(path)
        try:
            with open(name, "rb") as handle:
                data = handle.read(MAX_REFERENCE_BYTES + 1)
        except OSError as exc:
            reason = exc.strerror or type(exc).__name__
            raise ParameterError(f"cannot read the reference file '{name}': {reason}") from None
        if len(data) > MAX_REFERENCE_BYTES:
            raise ParameterError(
                f"reference file '{name}' is larger than {MAX_REFERENCE_BYTES >> 20} MiB; a "
                f"reference holds at most {MAX_REFERENCE_ROWS} samples t, r"
            )
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise ParameterError(
                f"reference file '{name}' is not UTF-8 text (byte {exc.start}); expected a CSV "
                "file with columns t, r"
            ) from None
        lines = text.splitlines()
        if len(lines) > MAX_REFERENCE_ROWS + 1:
            raise ParameterError(
                f"reference file '{name}' has {len(lines)} lines; at most {MAX_REFERENCE_ROWS} "
                "samples (and a header row) are read"
            )
        try:
            rows = list(csv.reader(lines))
        except csv.Error:
            raise ParameterError(
                f"reference file '{name}' is not a CSV table of columns t, r (a field is "
                "malformed or longer than the csv module reads)"
            ) from None
        if not rows:
            raise ParameterError(f"reference file '{name}' is empty; expected columns t, r")
        header = [h.strip() for h in rows[0]]
        if "t" not in header or "r" not in header:
            raise ParameterError(
                f"reference file '{name}' must have a header row naming columns 't' and 'r' "
                f"(its first line has {len(header)} field(s), not those two)"
            )
        it, ir = header.index("t"), header.index("r")
        t, r = [], []
        for line, row in enumerate(rows[1:], start=2):
            if not any(cell.strip() for cell in row):
                continue
            try:
                t.append(parse_float(row[it].strip()))
                r.append(parse_float(row[ir].strip()))
            except (IndexError, ValueError):
                raise ParameterError(
                    f"reference file '{name}', line {line}: expected numbers in columns t and r"
                ) from None
        return cls(t, r, source=f"reference file '{name}'", **options)

    def _spline(self, k: int):
        while len(self._splines) <= k:
            self._splines.append(self._splines[-1].derivative())
        return self._splines[k]

    def derivatives(self, t, order: int) -> list:
        scalar = isinstance(t, float | int)
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        slack = 1e-9 * max(1.0, self.t_f - self.t_i)
        outside = (tt < self.t_i - slack) | (tt > self.t_f + slack)
        if outside.any():
            raise ParameterError(
                f"{self.source} covers [{self.t_i:g}, {self.t_f:g}] s only; r* was asked for at "
                f"t = {float(tt[np.argmax(outside)]):g} s (give samples over the whole horizon)"
            )
        out = [self._spline(k)(tt) if k < self.degree + 1 else np.zeros_like(tt)
               for k in range(order + 1)]
        return [float(v[0]) for v in out] if scalar else [v.reshape(np.shape(t)) for v in out]

    def describe(self) -> str:
        return (
            f"{self.source}: {self.samples_t.size} samples on [{self.t_i:g}, {self.t_f:g}] s, "
            f"spline of degree {self.degree}, fit error {self.fit_error:.3g} m"
        )
