"""Off-line trajectory planning, section 3: eq. (5), (6) and (7).

* :func:`psi_polynomial` -- the interpolating spline psi of eq. (5), and its family.
* :class:`RestToRest` -- the ball's rest-to-rest nominal r*(t) on the whole time axis.
* :func:`approximate_angle` -- theta_a*(t) of eq. (6) (centripetal term neglected).
* :func:`nominal_torque` -- tau*(t) of eq. (7).
* :func:`centripetal_force` -- the neglected term m r* (theta_a*')^2.
* :class:`NominalTrajectory` -- all of them together for one plant and maneuver, with
  exact derivatives of any order, and :func:`planner_system`, the planner as a
  zero-input ``control`` IO system.

The exact angle planning of eq. (4) lives in :mod:`bbtool.paper.exact`.
All derivatives are exact (polynomial arithmetic and Taylor-mode differentiation,
:mod:`bbtool.base.taylor`); no finite differences are used anywhere.
"""

from __future__ import annotations

import math
from functools import cached_property, lru_cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.polynomial import Polynomial

from ..base.errors import InfeasibleManeuverError, ParameterError
from ..base.parameters import Maneuver, PlantParameters
from ..base.schedule import Schedule
from ..base.taylor import Taylor
from ..base.validate import count, finite_times, instance_of
from .references import Reference, as_reference

if TYPE_CHECKING:
    import control as ct

__all__ = [
    "PAPER_PSI_GAMMAS",
    "psi_polynomial",
    "RestToRest",
    "approximate_angle",
    "nominal_torque",
    "centripetal_force",
    "shortest_feasible_duration",
    "NominalTrajectory",
    "planner_system",
    "NOMINAL_SIGNALS",
]

#: gamma_1..gamma_6 of eq. (5) (unrelated to the gamma_i of section 4.1).
PAPER_PSI_GAMMAS = (252.0, 1050.0, 1800.0, 1575.0, 700.0, 126.0)

#: Output signals of the planner block: the nominal state x*(t) and torque tau*(t).
NOMINAL_SIGNALS = ("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot", "tau_ref")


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


def approximate_angle(plant: PlantParameters, r: Taylor) -> Taylor:
    """theta_a*(t) of eq. (6) [rad]: -arcsin((1 + J_B/(m R^2)) r*''(t) / g).

    Takes the Taylor series of r* of order K + 2 and returns that of theta_a* of order K.

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    r : Taylor
        The series of r* [m], of order K + 2.

    Returns
    -------
    Taylor
        The series of theta_a* [rad], of order K.
    """
    # 0.0 - x rather than -x: the equilibrium angle is +0.0, not -0.0
    return 0.0 - (r.derivative().derivative() * (plant.inertia_ratio / plant.g)).arcsin()


def nominal_torque(plant: PlantParameters, r: Taylor, theta: Taylor) -> Taylor:
    """tau*(t) of eq. (7) [N m].

    tau* = m g r* cos(theta_a*) + 2 m r* r*' theta_a*' + (m r*^2 + J + J_B) theta_a*''.

    Takes series of r* and theta_a* of order K + 2; returns the series of tau* of order K.

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    r : Taylor
        The series of r* [m], of order K + 2.
    theta : Taylor
        The series of theta_a* [rad], of order K + 2.

    Returns
    -------
    Taylor
        The series of tau* [N m], of order K.
    """
    m = plant.m
    order = theta.order - 2
    r_k, theta_k = r.truncate(order), theta.truncate(order)
    theta_dot = theta.derivative()
    gravity = theta_k.cos() * r_k * (m * plant.g)
    coriolis = r_k * r.derivative().truncate(order) * theta_dot.truncate(order) * (2.0 * m)
    inertia = (r_k * r_k * m + (plant.J + plant.J_B)) * theta_dot.derivative()
    return gravity + coriolis + inertia


def centripetal_force(plant: PlantParameters, r, theta_dot):
    """Magnitude m r (theta')^2 [N] of the centripetal term neglected by eq. (6).

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    r : float or ndarray
        Ball position [m].
    theta_dot : float or ndarray
        Beam angular velocity [rad/s].

    Returns
    -------
    float or ndarray
        m |r| theta'^2 [N].
    """
    return plant.m * np.abs(r) * theta_dot**2


class NominalTrajectory:
    """The approximate (flat) nominal of section 3.2: r*(t), theta_a*(t), tau*(t).

    Construction checks feasibility over the whole reference (not only its moving
    window): if |(1 + J_B/(m R^2)) r*''/g| reaches 1 the arcsin of eq. (6) is undefined
    and :class:`~bbtool.base.errors.InfeasibleManeuverError` is raised, naming the time where it
    happens and what would be feasible (for a rest-to-rest maneuver, the shortest feasible
    duration).

    Parameters
    ----------
    plant : PlantParameters
    maneuver : Maneuver or Reference
        A :class:`~bbtool.base.parameters.Maneuver` (the paper's rest-to-rest move of eq. (5))
        or any ball reference r*(t) of :mod:`bbtool.paper.references` (waypoints, harmonic,
        samples, min-time, or your own :class:`~bbtool.paper.references.Reference`).

    Attributes
    ----------
    reference : Reference
        The ball reference r*(t) (a :class:`RestToRest` for a ``Maneuver``).
    ball : Reference
        The same object (the older name).
    maneuver : Maneuver or None
        The rest-to-rest maneuver when the reference is one (eq. (4) needs it), else None.

    Examples
    --------
    >>> import numpy as np
    >>> from bbtool.base.parameters import Maneuver, PlantParameters
    >>> nominal = NominalTrajectory(PlantParameters(), Maneuver())
    >>> nominal.description
    'r* 0.8 -> 0.3 m on [2, 5.5] s'
    >>> (r, r_dot, r_ddot), (theta, theta_dot, _), (tau, *_) = nominal.derivatives(1.0, 2)
    >>> float(r), float(theta), round(float(tau), 6)  # at rest: tau* = m g r*
    (0.8, 0.0, 0.86328)
    >>> NominalTrajectory(PlantParameters(), Maneuver(t_f=2.5))
    Traceback (most recent call last):
    ...
    bbtool.base.errors.InfeasibleManeuverError: maneuver infeasible: ...
    """

    def __init__(
        self,
        plant: PlantParameters = PlantParameters(),
        maneuver: Maneuver | Reference = Maneuver(),
    ) -> None:
        if not isinstance(plant, PlantParameters):
            raise ParameterError(f"plant must be a bbtool PlantParameters, got {plant!r}")
        self.plant = plant
        self.reference = self.ball = as_reference(maneuver)  # ParameterError if neither
        self.maneuver = getattr(self.reference, "maneuver", None)
        peak, t_peak = self.reference.max_abs_acceleration
        argument = plant.inertia_ratio * peak / plant.g
        if not argument < 1.0:
            what = "maneuver" if isinstance(self.reference, RestToRest) else "reference"
            raise InfeasibleManeuverError(
                f"{what} infeasible: the arcsin argument of eq. (6), "
                f"(1 + J_B/(m R^2)) r*''/g, reaches {argument:.4g} at t = {t_peak:.4g} s "
                f"(it must stay below 1); "
                f"{self.reference.infeasibility_hint(plant, argument)}"
            )
        self.peak_arcsin_argument = argument
        farthest, t_far = self.reference.max_abs_position
        #: L - max |r*| [m]: how far the reference stays from the beam's ends (> 0).
        self.beam_margin = plant.beam_length - farthest
        if not self.beam_margin > 0.0:
            what = "maneuver" if isinstance(self.reference, RestToRest) else "reference"
            raise InfeasibleManeuverError(
                f"{what} infeasible: it leaves the beam, |r*| reaches {farthest:.4g} m at "
                f"t = {t_far:.4g} s, but the ball is on the beam only while |r| is below its "
                f"half-length L = {plant.beam_length:g} m (--beam-length; margin "
                f"{self.beam_margin:.4g} m)"
            )

    def __repr__(self) -> str:
        what = self.maneuver if self.maneuver is not None else self.reference
        return f"NominalTrajectory(plant={self.plant!r}, maneuver={what!r})"

    @property
    def description(self) -> str:
        """The reference in a few words, e.g. ``r* 0.8 -> 0.3 m on [2, 5.5] s``."""
        mv = self.maneuver
        if mv is None:
            return self.reference.describe()
        return f"r* {mv.r_init:g} -> {mv.r_final:g} m on [{mv.t_i:g}, {mv.t_f:g}] s"

    def moving_window(self, t0: float = 0.0, t_end: float = math.inf) -> tuple[float, float]:
        """The part of [t0, t_end] [s] where the nominal may change: [t_i, t_f] for a
        reference at rest outside it, extended to t0 (t_end) where it does not rest.

        Parameters
        ----------
        t0 : float, optional
            Start of the horizon [s].
        t_end : float, optional
            End of the horizon [s].

        Returns
        -------
        tuple of float
            The window (start, stop) [s].
        """
        ref = self.reference
        lo = float(ref.t_i) if ref.rest_before else float(t0)
        hi = float(ref.t_f) if ref.rest_after else float(t_end)
        return max(lo, float(t0)), min(hi, float(t_end))

    def analysis_window(self, margin: float = 1.0) -> tuple[float, float]:
        """A finite interval [s] outside which the nominal repeats what happens inside it:
        [t_i - margin, t_f + margin] for a reference at rest outside [t_i, t_f], one more
        period after t_f for a periodic one, and the reference's domain where it has one.

        Parameters
        ----------
        margin : float, optional
            Rest kept on each side of [t_i, t_f] [s].

        Returns
        -------
        tuple of float
            The interval (start, stop) [s].
        """
        ref = self.reference
        lo, hi = float(ref.t_i) - margin, float(ref.t_f) + margin
        if not ref.rest_after and getattr(ref, "period", None):
            hi += float(ref.period)
        domain = getattr(ref, "domain", (-math.inf, math.inf))
        return max(lo, float(domain[0])), min(hi, float(domain[1]))

    # -- Taylor series -------------------------------------------------------------
    def series(self, t, order: int = 0) -> tuple[Taylor, Taylor, Taylor]:
        """Taylor series (r*, theta_a*, tau*) at ``t``, each of the given order.

        Parameters
        ----------
        t : float
            The expansion time [s].
        order : int, optional
            The order of each series.

        Returns
        -------
        r, theta, tau : Taylor
            The series of r* [m], theta_a* [rad] and tau* [N m].
        """
        t = finite_times(t)
        order = count(order, "order (the highest derivative)")
        r = self.ball.taylor(t, order + 4)
        theta = approximate_angle(self.plant, r)
        tau = nominal_torque(self.plant, r, theta)
        return r.truncate(order), theta.truncate(order), tau

    def derivatives(self, t, order: int = 0) -> tuple[list, list, list]:
        """Derivatives 0..order of (r*, theta_a*, tau*) at ``t`` (float or array) [SI].

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int, optional
            The highest derivative wanted.

        Returns
        -------
        r, theta, tau : list
            ``order + 1`` derivatives each, of r* [m, m/s, ...], theta_a* [rad, rad/s, ...] and
            tau* [N m, N m/s, ...].
        """
        return tuple(s.derivative_values() for s in self.series(t, order))

    # -- plain values ----------------------------------------------------------------
    def state(self, t):
        """Nominal state x*(t) = (r*, r*', theta_a*, theta_a*') as an array of shape (4, ...).

        Parameters
        ----------
        t : float or ndarray
            Times [s].

        Returns
        -------
        ndarray
            x*(t) [m, m/s, rad, rad/s].
        """
        r, theta, _ = self.derivatives(t, 1)
        return np.array([r[0], r[1], theta[0], theta[1]])

    def torque(self, t):
        """Nominal torque tau*(t) of eq. (7) [N m].

        Parameters
        ----------
        t : float or ndarray
            Times [s].

        Returns
        -------
        float or ndarray
            tau*(t) [N m].
        """
        return self.series(t, 0)[2].value

    def outputs(self, t: float) -> tuple[float, float, float, float, float]:
        """(r_ref, r_ref_dot, theta_ref, theta_ref_dot, tau_ref) at a scalar time, on floats.

        Parameters
        ----------
        t : float
            A time [s].

        Returns
        -------
        tuple of float
            The five outputs [m, m/s, rad, rad/s, N m].
        """
        r, theta, tau = self.derivatives(float(t), 1)
        return r[0], r[1], theta[0], theta[1], tau[0]

    def output_array(self, t) -> np.ndarray:
        """The planner's outputs (:data:`NOMINAL_SIGNALS`) at an array of times, shape (N, 5).

        Parameters
        ----------
        t : ndarray
            Times [s], shape (N,).

        Returns
        -------
        ndarray
            The outputs [m, m/s, rad, rad/s, N m], shape (N, 5).
        """
        r, theta, tau = self.derivatives(np.atleast_1d(np.asarray(t, dtype=float)), 1)
        return np.stack([r[0], r[1], theta[0], theta[1], tau[0]], axis=-1)

    @cached_property
    def schedule(self) -> Schedule:
        """Verified table of :meth:`output_array` (error below 1e-11 of each signal's range)."""
        return Schedule.build(self.output_array, self.reference)

    def table(self, t) -> dict[str, np.ndarray]:
        """The planning table of ``bbtool plan``: one array per column, ``t`` first.

        Parameters
        ----------
        t : ndarray
            Times [s].

        Returns
        -------
        dict of str to ndarray
            The columns (``t`` [s], then the nominal signals, SI units).
        """
        t = np.asarray(t, dtype=float)
        r, theta, tau = self.derivatives(t, 2)
        return {
            "t": t,
            "r_ref": r[0],
            "r_ref_dot": r[1],
            "r_ref_ddot": r[2],
            "theta_ref": theta[0],
            "theta_ref_dot": theta[1],
            "theta_ref_ddot": theta[2],
            "tau_ref": tau[0],
            "centripetal_force": centripetal_force(self.plant, r[0], theta[1]),
        }


def planner_system(
    nominal: NominalTrajectory, name: str = "planner", tabulated: bool = True
) -> ct.NonlinearIOSystem:
    """The planner as a zero-input, zero-state IO system whose outputs depend on t alone.

    Outputs ``r_ref, r_ref_dot, theta_ref, theta_ref_dot, tau_ref``: the nominal state
    x*(t) and torque tau*(t) of eq. (5)-(7).  With ``tabulated=True`` (default) they are
    read from the verified table :attr:`NominalTrajectory.schedule`; with ``False`` the
    exact formulas are evaluated at every call (slower, same values to 1e-11).

    Parameters
    ----------
    nominal : NominalTrajectory
        The planned motion.
    name : str, optional
        The system's name in interconnections.
    tabulated : bool, optional
        Read the outputs from the verified table (else evaluate the formulas).

    Returns
    -------
    NonlinearIOSystem
        The planner.
    """
    if not hasattr(nominal, "schedule" if tabulated else "outputs"):  # duck-typed stacks too
        instance_of(nominal, "nominal", NominalTrajectory, "a bbtool NominalTrajectory")
    if tabulated:
        table = nominal.schedule

        def outfcn(t, x, u, params):
            return table(t)

    else:

        def outfcn(t, x, u, params):
            return np.array(nominal.outputs(t))

    import control as ct  # here, not at the top: plan/rank/gains never build IO systems

    system = ct.nlsys(None, outfcn, inputs=0, outputs=list(NOMINAL_SIGNALS), name=name)
    if tabulated:  # the table on plain floats, for bbtool.sim.fused (see bbtool.loops.blocks)
        system.kernel = lambda params: (lambda t, x, u: table.at(t), None)
    return system
