"""Rest-to-rest moves planned under limits: the true minimum time, and fixed-duration objectives.

The planning model is the approximate (flat) model of section 3.2, eq. (2) without the
centripetal term m r theta'^2:

    (m + J_B/R^2) r'' + m g sin(theta) = 0,
    (m r^2 + J + J_B) theta'' + 2 m r r' theta' + m g r cos(theta) = tau,

whose flat output is r: eq. (6) gives theta from r'', theta' from r''', and eq. (7) tau
from r''''.  A move r_init -> r_final [m] starting at t_i [s] and lasting D [s] is

    r*(t) = r_init + (r_final - r_init) phi((t - t_i) / D),

phi a clamped B-spline of degree :data:`SPLINE_DEGREE` on uniform knots of [0, 1] whose
first and last :data:`SPLINE_DEGREE` coefficients are 0 and 1: phi(0) = 0, phi(1) = 1
and phi', ..., phi^(k-1) vanish at both ends, so r* (at rest outside [t_i, t_f]) is
C^(k-1) on the whole time axis (:data:`MIN_TIME_CONTINUITY`).  The free coefficients
(and D) are the variables of a nonlinear program solved by SLSQP (scipy), with the
limits

    |theta*| <= theta_max,  |theta*'| <= theta_dot_max,  |tau*| <= tau_max,  |r*'| <= r_dot_max

imposed at :data:`POINTS_PER_PIECE` points of every polynomial piece (their Jacobians
exact, by complex-step differentiation of eq. (6)-(7) in r*, ..., r*'''').

* :func:`min_time_move` -- the shortest duration: the number of pieces is doubled from
  :data:`FIRST_PIECES` until D changes by less than :data:`DURATION_RTOL`; the move is
  then checked on :data:`CHECK_SAMPLES` samples of the nominal the controller tracks
  (:class:`bbtool.paper.planning.NominalTrajectory`, Taylor series, not the solver's formulas)
  and, where a limit is exceeded between the points, slowed down by the least time
  scaling that meets every limit on those samples.
* :func:`fixed_duration_move` -- a given duration D with the objective ``min-peak-angle``
  (minimize max |theta*|) or ``min-effort`` (minimize the integral of
  (tau* - m g r*)^2 over the move, m g r* being the torque that holds the ball at rest at
  r*); limits that no move of that duration meets raise an error naming the shortest
  feasible duration.
* :func:`paper_duration` -- the shortest duration of eq. (5) under the same limits: the
  closed form of the angle (and speed) limit when it meets the others, else a bisection
  to :data:`PAPER_DURATION_RTOL`.

With no limit on theta' or tau there is no shortest move: theta may then jump, and the
durations approach, without reaching, the bang-bang bound 2 sqrt(d / a_max) (with a speed
limit: d/v_max + v_max/a_max when the ball reaches v_max), a_max = g sin(theta_max) /
(1 + J_B/(m R^2)); :func:`min_time_move` raises :class:`NoMinimumError` saying so.

The result is a :class:`MinTimeMove`, a :class:`bbtool.paper.references.Reference` with exact
derivatives of every order (the spline's polynomial pieces).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ..base.errors import InfeasibleManeuverError, ParameterError
from ..base.parameters import Maneuver, PlantParameters, _finite
from .references import OBJECTIVES, Reference

__all__ = [
    "Limits",
    "NoMinimumError",
    "MinTimeMove",
    "SolverReport",
    "OBJECTIVES",
    "MIN_TIME_CONTINUITY",
    "min_time_move",
    "fixed_duration_move",
    "plan_move",
    "paper_duration",
    "bang_bang_bound",
    "limit_maxima",
    "flat_nominal",
    "active_limits",
    "move_summary",
]

#: Degree k of the B-spline phi: r* is C^(k-1) (:data:`MIN_TIME_CONTINUITY`).
SPLINE_DEGREE = 5

#: The continuity class of a min-time reference: r* in C^4 on the whole time axis, the
#: class of eq. (5) itself (theta*, theta*' and tau* continuous).
MIN_TIME_CONTINUITY = SPLINE_DEGREE - 1

#: Uniform polynomial pieces of the first solve.
FIRST_PIECES = 16

#: Refinement rounds at most; each splits in two the end pieces and the fraction
#: SPLIT_FRACTION of the pieces over which the fourth derivative of r* (tau*) changes most.
MAX_ROUNDS = 6

#: Refinement rounds at least (a round whose solve stalls would otherwise end it early).
MIN_ROUNDS = 4

#: Fraction of the pieces split in each refinement round.
SPLIT_FRACTION = 0.25

#: SLSQP iterations per solve.
SLSQP_MAXITER = 60

#: SLSQP's tolerance on the objective (the duration relative to its start value).
SLSQP_FTOL = 1e-11

#: The refinement stops when the duration changes by less than this fraction.
DURATION_RTOL = 1e-3

#: Points per polynomial piece at which the limits are imposed (ends included).
POINTS_PER_PIECE = 4

#: Samples of the moving window on which the planned move is checked (and slowed down).
CHECK_SAMPLES = 20001

#: A limit counts as met when the achieved maximum exceeds it by at most this fraction.
LIMIT_RTOL = 1e-9

#: Relative precision of the bisection of :func:`paper_duration`.
PAPER_DURATION_RTOL = 1e-6

#: Where no angle limit is given, eq. (6) is kept this far (in rad) from pi/2.
_ANGLE_CAP = 1.5


class NoMinimumError(InfeasibleManeuverError):
    """No shortest move exists for these limits (only an infimum, not attained).

    Parameters
    ----------
    *args : object
        The message.
    parameter : str, optional
        The API parameter at fault (:attr:`bbtool.base.errors.BBToolError.parameter`).
    """


@dataclass(frozen=True)
class Limits:
    """Limits of a planned move, each optional: |theta*| <= theta_max [rad] (in (0, pi/2)),
    |theta*'| <= theta_dot_max [rad/s], |tau*| <= tau_max [N m] (the actuator limit),
    |r*'| <= r_dot_max [m/s].

    Parameters
    ----------
    theta_max : float, optional
        Bound on |theta*| [rad], in (0, pi/2).
    theta_dot_max : float, optional
        Bound on |theta*'| [rad/s].
    tau_max : float, optional
        Bound on |tau*| [N m].
    r_dot_max : float, optional
        Bound on |r*'| [m/s].
    """

    theta_max: float | None = None
    theta_dot_max: float | None = None
    tau_max: float | None = None
    r_dot_max: float | None = None

    def __post_init__(self) -> None:
        if self.theta_max is not None:
            theta = _finite("Limits", "theta_max", self.theta_max)
            if not 0.0 < theta < math.pi / 2.0:
                raise ParameterError(
                    f"theta_max must be an angle in (0, pi/2) rad, got {self.theta_max!r}"
                )
            object.__setattr__(self, "theta_max", theta)
        for name in ("theta_dot_max", "tau_max", "r_dot_max"):
            value = getattr(self, name)
            if value is not None:
                number = _finite("Limits", name, value)
                if number <= 0.0:
                    raise ParameterError(f"{name} must be positive, got {value!r}")
                object.__setattr__(self, name, number)

    def given(self) -> dict[str, float]:
        """The limits that are set, by name (theta, theta_dot, tau, r_dot).

        Returns
        -------
        dict of str to float
            The set limits [rad, rad/s, N m, m/s].
        """
        pairs = (("theta", self.theta_max), ("theta_dot", self.theta_dot_max),
                 ("tau", self.tau_max), ("r_dot", self.r_dot_max))
        return {name: value for name, value in pairs if value is not None}


# -- eq. (6)-(7) on arrays ----------------------------------------------------------------
def flat_nominal(plant: PlantParameters, r, r1, r2, r3, r4):
    """(theta*, theta*', tau*) of eq. (6)-(7) from r*, ..., r*'''' (arrays, real or complex).

    theta = -arcsin(rho r''/g), theta' = -rho r'''/(g cos theta), theta'' = (sin(theta)
    theta'^2 - rho r''''/g)/cos(theta), tau = m g r cos(theta) + 2 m r r' theta' + (m r^2 +
    J + J_B) theta'', rho = 1 + J_B/(m R^2).  Analytic in its arguments, so complex-step
    derivatives of it are exact.

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    r, r1, r2, r3, r4 : array_like
        r* [m] and its first four derivatives [m/s, m/s^2, m/s^3, m/s^4].

    Returns
    -------
    theta : ndarray
        theta* [rad] (eq. (6)).
    theta_dot : ndarray
        theta*' [rad/s].
    tau : ndarray
        tau* [N m] (eq. (7)).
    """
    m, g, rho = plant.m, plant.g, plant.inertia_ratio
    u = rho * r2 / g
    cos = np.sqrt(1.0 - u * u)
    theta_dot = -rho * r3 / (g * cos)
    theta_ddot = (-u * theta_dot**2 - rho * r4 / g) / cos
    tau = m * g * r * cos + 2.0 * m * r * r1 * theta_dot + (m * r * r + plant.J + plant.J_B) * (
        theta_ddot
    )
    return -np.arcsin(u) if np.isrealobj(u) else -u, theta_dot, tau


def _acceleration_bound(plant: PlantParameters, limits: Limits) -> float:
    """a_max = g sin(theta_max) / rho [m/s^2], the largest |r''| the angle limit allows."""
    theta = _ANGLE_CAP if limits.theta_max is None else limits.theta_max
    return plant.g * math.sin(theta) / plant.inertia_ratio


def bang_bang_bound(plant: PlantParameters, distance: float, limits: Limits) -> float:
    """Infimum [s] of the durations with |r''| <= a_max (and |r'| <= r_dot_max).

    2 sqrt(d/a_max), or d/v + v/a_max when the ball reaches the speed limit v (d >= v^2/a).

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    distance : float
        The length of the move |r_final - r_init| [m].
    limits : Limits
        The limits; theta_max sets a_max = g sin(theta_max) / rho.

    Returns
    -------
    float
        The infimum [s].
    """
    a = _acceleration_bound(plant, limits)
    d = abs(distance)
    v = limits.r_dot_max
    if v is None or d <= v * v / a:
        return 2.0 * math.sqrt(d / a)
    return d / v + v / a


# -- the planned move as a reference ------------------------------------------------------
@dataclass(frozen=True)
class SolverReport:
    """How a move was planned: the solver's figures, for ``plan --json``.

    Attributes
    ----------
    solver : str
        The solver and the parametrization of r*.
    objective : str
        ``min-time``, ``min-peak-angle`` or ``min-effort``.
    pieces : int
        The number of spline pieces of r*.
    iterations : int
        The solver's iterations, over all its solves.
    solves : int
        How many programs were solved.
    converged : bool
        Whether the last solve succeeded.
    message : str
        The solver's last message.
    seconds : float
        Wall time of the planning [s].
    durations : tuple of float
        The duration [s] after each round of a minimum-time plan.
    stretch : float
        The planned duration over the solver's (> 1 when the move was slowed to meet the
        limits at every checked sample).
    fallback : bool
        Whether the move is eq. (5)'s because the solver failed.
    """

    solver: str
    objective: str
    pieces: int
    iterations: int
    solves: int
    converged: bool
    message: str
    seconds: float
    durations: tuple = ()
    stretch: float = 1.0
    fallback: bool = False

    def as_dict(self) -> dict:
        """The figures by their ``plan --json`` key.

        Returns
        -------
        dict
            The fields, ``stretch`` as ``time_stretch``.
        """
        renamed = {"stretch": "time_stretch", "fallback": "fallback_to_eq5"}
        return {renamed.get(key, key): list(value) if key == "durations" else value
                for key, value in vars(self).items()}


class MinTimeMove(Reference):
    """A rest-to-rest reference r*(t) = r_init + d phi((t - t_i)/D), phi a planned spline.

    Parameters
    ----------
    move : Maneuver
        End points [m] and window [t_i, t_f] [s] (D = t_f - t_i).
    phi : scipy.interpolate.BSpline
        phi on [0, 1], phi(0) = 0, phi(1) = 1, derivatives 1..continuity zero at both ends.
    limits : Limits
        The limits it was planned for.
    objective : str
        One of :data:`~bbtool.paper.references.OBJECTIVES`.
    paper_duration : float or None
        The shortest duration of eq. (5) under the same limits [s].
    report : SolverReport or None
        The solver's figures.

    Attributes
    ----------
    continuity : int
        r* is C^continuity on the whole time axis (the spline's degree minus one).
    maxima : dict
        Achieved max |theta*|, |theta*'|, |tau*|, |r*'| on the checked samples.
    """

    name = "min-time"

    def __init__(self, move: Maneuver, phi, limits: Limits, objective: str = "min-time",
                 paper_duration: float | None = None, report: SolverReport | None = None):
        self.move = move
        self.maneuver = None  # not eq. (5)'s polynomial: eq. (4) is not solved for it
        self.t_i, self.t_f = move.t_i, move.t_f
        self.duration = move.duration
        self.phi = phi
        self._phis = [phi]
        self.continuity = int(phi.k) - 1
        self.limits = limits
        self.objective = objective
        self.paper_duration = paper_duration
        self.report = report
        self.maxima: dict[str, float] = {}

    def _phi(self, k: int):
        while len(self._phis) <= k:
            last = self._phis[-1]
            self._phis.append(last.derivative() if last.k > 0 else _zero_like(last))
        return self._phis[k]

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
        mv = self.move
        scalar = isinstance(t, float | int)
        tt = np.asarray(t, dtype=float)
        inside = (tt >= mv.t_i) & (tt <= mv.t_f)
        s = np.clip((tt - mv.t_i) / self.duration, 0.0, 1.0)
        out = [mv.r_init + mv.distance * self._phi(0)(s)]
        out[0] = np.where(tt > mv.t_f, mv.r_final, np.where(tt < mv.t_i, mv.r_init, out[0]))
        for k in range(1, order + 1):
            value = mv.distance * self._phi(k)(s) / self.duration**k
            out.append(np.where(inside, value, 0.0) + 0.0)
        return [float(v) for v in out] if scalar else out

    @property
    def reaches_origin(self) -> bool:
        """True when r*(t) = 0 somewhere on
        :attr:`~bbtool.paper.references.Reference.table_interval` (where eq. (4) is singular)."""
        return self.move.reaches_origin or super().reaches_origin

    def infeasibility_hint(self, plant, argument: float) -> str:
        """What would make eq. (6) feasible: tighter limits.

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
        return "the limits must be tighter (a smaller theta_max)"

    def describe(self) -> str:
        """One line saying what this move is: its ends, times and objective (for the text output).

        Returns
        -------
        str
            The line.
        """
        mv = self.move
        paper = (
            "" if self.paper_duration is None
            else f"; eq. (5) needs {self.paper_duration:.5g} s under the same limits"
        )
        what = "shortest" if self.objective == "min-time" else self.objective
        return (
            f"{what} rest-to-rest move {mv.r_init:g} m -> {mv.r_final:g} m during "
            f"[{mv.t_i:g}, {mv.t_f:g}] s ({self.duration:.5g} s{paper})"
        )


def _zero_like(spline):
    from scipy.interpolate import BSpline

    return BSpline(spline.t, np.zeros_like(spline.c), spline.k, extrapolate=False)


# -- checking a move against its limits ---------------------------------------------------
def limit_maxima(plant: PlantParameters, reference, samples: int = CHECK_SAMPLES) -> dict:
    """Max |theta*|, |theta*'|, |tau*| and |r*'| of a reference's nominal over its window.

    Computed on ``samples`` times of [t_i, t_f] from the nominal the controller tracks
    (:class:`bbtool.paper.planning.NominalTrajectory`, exact derivatives), the largest sample
    of each refined by a bounded scalar search between its neighbours.

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    reference : Reference
        The planned r*(t).
    samples : int, optional
        Number of sample times on [t_i, t_f].

    Returns
    -------
    dict of str to float
        The maxima by limit name: ``theta`` [rad], ``theta_dot`` [rad/s], ``tau`` [N m],
        ``r_dot`` [m/s].
    """
    from ..base.extrema import _refine
    from .planning import NominalTrajectory

    nominal = NominalTrajectory(plant, reference)
    t = np.linspace(reference.t_i, reference.t_f, samples)

    def signals(times):
        r, theta, tau = nominal.derivatives(times, 1)
        return {"theta": theta[0], "theta_dot": theta[1], "tau": tau[0], "r_dot": r[1]}

    values = signals(t)
    maxima = {}
    for name, v in values.items():
        k = int(np.argmax(np.abs(v)))
        peak, _ = _refine(lambda x, n=name: np.abs(signals(x)[n]), t, np.abs(v), k, 1.0)
        maxima[name] = float(peak)
    return maxima


def _worst_ratio(maxima: dict, limits: Limits) -> float:
    ratios = [maxima[name] / value for name, value in limits.given().items()]
    return max(ratios) if ratios else 0.0


# -- eq. (5) under the limits -------------------------------------------------------------
def _check_possible(plant: PlantParameters, r_init: float, r_final: float, limits: Limits):
    if r_final == r_init:
        raise ParameterError(
            f"a planned move moves the ball: r_final must differ from r_init = {r_init:g} m"
        )
    if limits.tau_max is not None:
        resting = plant.m * plant.g * max(abs(r_init), abs(r_final))
        if limits.tau_max <= resting:
            raise InfeasibleManeuverError(
                f"no move satisfies tau_max = {limits.tau_max:g} N m: holding the ball at rest "
                f"at {max(abs(r_init), abs(r_final)):g} m already takes m g |r| = "
                f"{resting:.4g} N m; tau_max must exceed that"
            )


def paper_duration(plant: PlantParameters, r_init: float, r_final: float, limits: Limits,
                   smoothness: int | None = None) -> float:
    """The shortest duration t_f - t_i [s] of eq. (5) that meets ``limits``.

    The closed form of the angle and speed limits, D = max(sqrt(rho d max|psi''| /
    (g sin theta_max)), d max|psi'| / r_dot_max), when eq. (5) over D meets the other
    limits too; otherwise the bisection between D and a duration that meets them, to
    :data:`PAPER_DURATION_RTOL` relative, on :data:`CHECK_SAMPLES` samples (the result is
    confirmed by :func:`limit_maxima`).  A limit counts as met to :data:`LIMIT_RTOL`.

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    r_init, r_final : float
        Start and end of the move [m].
    limits : Limits
        The limits to meet.
    smoothness : int, optional
        The member of the psi family (None: eq. (5) itself).

    Returns
    -------
    float
        The duration [s].
    """
    from .planning import RestToRest, psi_polynomial

    _check_possible(plant, r_init, r_final, limits)
    d = abs(r_final - r_init)
    unit = RestToRest(Maneuver(r_init, r_final, 0.0, 1.0, smoothness))
    psi = psi_polynomial(smoothness)
    angle = math.sqrt(unit.max_abs_acceleration[0] / _acceleration_bound(plant, limits))
    candidates = [angle]
    if limits.r_dot_max is not None:
        # psi' peaks where psi'' vanishes inside (0, 1)
        roots = [z.real for z in psi.deriv(2).roots() if abs(z.imag) < 1e-9 and 0 < z.real < 1]
        peak = max(abs(float(psi.deriv()(z))) for z in roots)
        candidates.append(d * peak / limits.r_dot_max)
    low = max(candidates)
    s = np.linspace(0.0, 1.0, CHECK_SAMPLES)
    check = _DenseCheck(plant, r_init, r_final, None, limits,
                        values=[psi(s)] + [psi.deriv(j)(s) for j in range(1, 5)])

    def confirmed(duration: float) -> bool:
        try:
            move = RestToRest(Maneuver(r_init, r_final, 0.0, duration, smoothness))
            return _worst_ratio(limit_maxima(plant, move), limits) <= 1.0 + LIMIT_RTOL
        except InfeasibleManeuverError:
            return False

    if check.worst(low) <= 1.0 + LIMIT_RTOL and confirmed(low):
        return low
    high = 1.5 * low
    while check.worst(high) > 1.0:
        low, high = high, 1.5 * high
        if high > 1e4 * max(low, 1.0):
            raise InfeasibleManeuverError(
                f"no duration of eq. (5) up to {high:.4g} s meets the limits"
            )
    high = check.bisect(low, high, PAPER_DURATION_RTOL)
    while not confirmed(high):  # a peak between the samples: a little longer
        high *= 1.0 + PAPER_DURATION_RTOL
    return high


# -- the nonlinear program ----------------------------------------------------------------
class _Program:
    """Constraints of the limits at the points of every piece, for SLSQP.

    Variables: the free coefficients c of phi (the first and last k are fixed at 0 and 1),
    and for the min-time objective the duration D as the last variable.
    """

    def __init__(self, plant, r_init, r_final, limits, breakpoints, points=POINTS_PER_PIECE,
                 extra=()):
        from scipy.interpolate import BSpline

        k = SPLINE_DEGREE
        self.plant, self.limits, self.k = plant, limits, k
        self.r_init, self.d = r_init, r_final - r_init
        interior = np.asarray(breakpoints, dtype=float)  # 0 = s_0 < s_1 < ... < s_N = 1
        self.breakpoints, self.pieces = interior, interior.size - 1
        self.knots = np.concatenate([np.zeros(k), interior, np.ones(k)])
        self.size = self.pieces + k  # coefficients
        self.free = self.size - 2 * k
        if self.free < 1:
            raise ParameterError(f"a planned move needs more than {k} pieces, got {self.pieces}")
        lows, highs = interior[:-1], interior[1:]
        fractions = np.linspace(0.0, 1.0, points)
        s = (lows[:, None] + (highs - lows)[:, None] * fractions[None, :]).ravel()
        s = np.unique(np.concatenate([s, np.asarray(extra, dtype=float)]))
        self.s = s
        identity = BSpline(self.knots, np.eye(self.size), k)
        self.basis, self.offset = self._design(identity, s)
        # Gauss-Legendre points of every piece, for the effort integral
        nodes, weights = np.polynomial.legendre.leggauss(k + 3)
        widths = highs - lows
        gs = (lows[:, None] + 0.5 * widths[:, None] * (nodes[None, :] + 1.0)).ravel()
        self.gauss_w = (0.5 * widths[:, None] * weights[None, :]).ravel()
        self.gauss_basis, self.gauss_offset = self._design(identity, gs)
        self.a_max = _acceleration_bound(plant, limits)

    def _design(self, identity, s):
        """d^j B_i(s) of the free coefficients, and of the fixed ones (summed), j = 0..4."""
        k, basis, offset = self.k, [], []
        for j in range(5):
            full = identity.derivative(j)(s) if j else identity(s)
            basis.append(np.ascontiguousarray(full[:, k:self.size - k]))
            offset.append(full[:, self.size - k:].sum(axis=1))
        return basis, offset

    def spline(self, c):
        from scipy.interpolate import BSpline

        full = np.concatenate([np.zeros(self.k), c, np.ones(self.k)])
        return BSpline(self.knots, full, self.k)

    def fit(self, phi):
        """Free coefficients whose spline is the least-squares fit of ``phi`` (a callable),
        on k + 2 points of every piece (exact for a spline on a subset of the knots)."""
        from scipy.interpolate import BSpline

        lows, highs = self.breakpoints[:-1], self.breakpoints[1:]
        fractions = (np.arange(self.k + 2) + 0.5) / (self.k + 2)
        s = (lows[:, None] + (highs - lows)[:, None] * fractions[None, :]).ravel()
        full = BSpline(self.knots, np.eye(self.size), self.k)(s)
        rhs = phi(s) - full[:, self.size - self.k:].sum(axis=1)
        return np.linalg.lstsq(full[:, self.k:self.size - self.k], rhs, rcond=None)[0]

    def flag(self, c, duration, gauss=False):
        """r*, r*', ..., r*'''' at the points (or the Gauss points)."""
        basis = self.gauss_basis if gauss else self.basis
        offset = self.gauss_offset if gauss else self.offset
        out = []
        for j in range(5):
            value = self.d * (basis[j] @ c + offset[j]) / duration**j
            out.append(value + (self.r_init if j == 0 else 0.0))
        return out

    def _signals(self, flag):
        """The constrained signals over their limits, at the points: a list of arrays."""
        lim = self.limits
        out = [flag[2] / self.a_max]
        theta_dot, tau = None, None
        if lim.theta_dot_max is not None or lim.tau_max is not None:
            _, theta_dot, tau = flat_nominal(self.plant, *flag)
        if lim.theta_dot_max is not None:
            out.append(theta_dot / lim.theta_dot_max)
        if lim.tau_max is not None:
            out.append(tau / lim.tau_max)
        if lim.r_dot_max is not None:
            out.append(flag[1] / lim.r_dot_max)
        return out

    def constraints(self, c, duration):
        """1 - |signal|/limit >= 0, both signs, at every point."""
        signals = np.concatenate(self._signals(self.flag(c, duration)))
        return np.concatenate([1.0 - signals, 1.0 + signals])

    def jacobian(self, c, duration, with_duration: bool):
        """d constraints / d (c[, D]): complex steps in r*, ..., r*'''' at every point."""
        flag = self.flag(c, duration)
        base = self._signals(flag)
        h = 1e-30
        partial = []  # partial[j]: d signals / d r^(j), stacked over the signals
        for j in range(5):
            stepped = list(flag)
            stepped[j] = flag[j] + 1j * h * np.maximum(1.0, np.abs(flag[j]))
            scale = h * np.maximum(1.0, np.abs(flag[j]))
            partial.append(np.concatenate(
                [np.imag(v) / scale for v in self._signals(stepped)]
            ))
        blocks, start = [], 0
        for v in base:
            stop = start + v.size
            block = np.zeros((v.size, self.free + (1 if with_duration else 0)))
            for j in range(5):
                p = partial[j][start:stop]
                if not np.any(p):
                    continue
                block[:, :self.free] += (p * (self.d / duration**j))[:, None] * self.basis[j]
                if with_duration and j:
                    block[:, -1] -= p * j * flag[j] / duration
            blocks.append(block)
            start = stop
        rows = np.vstack(blocks)
        return np.concatenate([-rows, rows])

    def effort(self, c, duration):
        """The integral of (tau* - m g r*)^2 over the move [N^2 m^2 s], and its gradient."""
        flag = self.flag(c, duration, gauss=True)
        _, _, tau = flat_nominal(self.plant, *flag)
        excess = tau - self.plant.m * self.plant.g * flag[0]
        value = duration * float(np.sum(self.gauss_w * excess**2))
        grad = np.zeros(self.free)
        h = 1e-30
        for j in range(5):
            stepped = list(flag)
            stepped[j] = flag[j] + 1j * h
            _, _, tau_c = flat_nominal(self.plant, *stepped)
            d_excess = np.imag(tau_c - self.plant.m * self.plant.g * stepped[0]) / h
            dr = self.d * self.gauss_basis[j] / duration**j
            grad += duration * (2.0 * self.gauss_w * excess * d_excess) @ dr
        return value, grad


class _one_blas_thread:
    """Run the BLAS of numpy and scipy on one thread (SLSQP's small dense solves are many
    times slower when OpenBLAS spreads them over busy cores).  threadpoolctl when it is
    installed; else OpenBLAS's own setter, found among the loaded libraries (Linux)."""

    def __enter__(self):
        self._restore = []
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:
            threadpool_limits = None
        if threadpool_limits is not None:
            self._limits = threadpool_limits(1, user_api="blas")
            return self
        self._limits = None
        for _lib, setter, getter in _openblas_controls():
            try:
                self._restore.append((setter, int(getter())))
                setter(1)
            except (OSError, AttributeError):  # pragma: no cover - exotic builds
                continue
        return self

    def __exit__(self, *exc):
        if self._limits is not None:
            self._limits.restore_original_limits()
        for setter, count in self._restore:
            setter(count)
        return False


def _openblas_controls():
    import ctypes

    found = []
    try:
        with open("/proc/self/maps", encoding="utf-8") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line.lower()}
    except OSError:
        return found
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for suffix in ("", "64_"):
            for prefix in ("openblas", "scipy_openblas"):
                setter = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                getter = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                if setter is not None and getter is not None:
                    found.append((lib, setter, getter))
    return found


def _slsqp(fun, x0, constraints, bounds=None, maxiter=SLSQP_MAXITER):
    from scipy.optimize import minimize

    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore")
        return minimize(fun, x0, jac=True, method="SLSQP", constraints=constraints,
                        bounds=bounds, options={"maxiter": maxiter, "ftol": SLSQP_FTOL})


def _last_variable(x):
    """The objective x[-1] (a duration, or a bound on the peak) and its gradient."""
    grad = np.zeros_like(x)
    grad[-1] = 1.0
    return x[-1], grad


def _solve_min_time(program: _Program, c0, duration0):
    """SLSQP on (c, D): minimize D under the limits; (c, D, iterations, result, worst).

    The coefficients are scaled by their largest effect on a constraint, the duration by
    its initial value.  SLSQP sees one side of each constraint (the nearer one at the
    start) and is called again with the violated ones added.
    """
    scale = duration0
    columns = np.max(np.abs(program.jacobian(c0, duration0, False)), axis=0)
    unit = 1.0 / np.where(columns > 0.0, columns, 1.0)

    x = np.concatenate([c0 / unit, [1.0]])
    bounds = [(None, None)] * program.free + [(1e-3, None)]
    values = program.constraints(c0, duration0)
    # one side of each constraint: the one nearer its limit at the start (a point whose
    # signal changes sign is far from both limits); the other side is added if violated
    half = values.size // 2
    nearer = values[:half] <= values[half:]
    selected = np.concatenate([nearer, ~nearer])
    iterations, result = 0, None
    for _round in range(4):
        rows = np.flatnonzero(selected)

        def cons(x, rows=rows):
            return program.constraints(x[:-1] * unit, x[-1] * scale)[rows]

        def jac(x, rows=rows):
            full = program.jacobian(x[:-1] * unit, x[-1] * scale, True)[rows]
            full[:, :-1] *= unit
            full[:, -1] *= scale
            return full

        result = _slsqp(_last_variable, x, [{"type": "ineq", "fun": cons, "jac": jac}],
                        bounds)
        iterations += int(result.nit)
        with np.errstate(invalid="ignore"):
            values = program.constraints(result.x[:-1] * unit, result.x[-1] * scale)
        if not np.all(np.isfinite(values)) or np.min(values) >= -1e-9:
            break
        selected |= values < 0.0
        x = result.x
    x = result.x
    worst = float(np.min(values)) if np.all(np.isfinite(values)) else -math.inf
    return x[:-1] * unit, float(x[-1] * scale), iterations, result, worst


def _refined(breakpoints: np.ndarray, phi) -> np.ndarray:
    """The breakpoints with the end pieces and the SPLIT_FRACTION of the pieces over which
    phi'''' changes most split in two."""
    fourth = phi.derivative(4)
    lows, highs = breakpoints[:-1], breakpoints[1:]
    inset = 1e-9 * (highs - lows)
    change = np.abs(fourth(highs - inset) - fourth(lows + inset))
    count = max(1, int(SPLIT_FRACTION * change.size))
    split = set(np.argsort(change)[-count:].tolist()) | {0, change.size - 1}
    middles = [0.5 * (lows[i] + highs[i]) for i in split]
    return np.sort(np.concatenate([breakpoints, middles]))


class _DenseCheck:
    """The limits of a shape phi on CHECK_SAMPLES points, for any duration (fast, for the
    time scaling; the final check is :func:`limit_maxima` on the nominal itself)."""

    def __init__(self, plant, r_init, r_final, phi, limits, values=None):
        s = np.linspace(0.0, 1.0, CHECK_SAMPLES)
        self.plant, self.limits, self.r_init, self.d = plant, limits, r_init, r_final - r_init
        if values is None:
            values = [phi(s)] + [phi.derivative(j)(s) for j in range(1, 5)]
        self.values = values

    def ratios(self, duration: float) -> dict:
        """|signal| / limit at the samples, for each limit that is set."""
        flag = [self.d * v / duration**j for j, v in enumerate(self.values)]
        flag[0] = flag[0] + self.r_init
        with np.errstate(invalid="ignore"):
            theta, theta_dot, tau = flat_nominal(self.plant, *flag)
        signals = {"theta": theta, "theta_dot": theta_dot, "tau": tau, "r_dot": flag[1]}
        return {name: np.abs(signals[name]) / value
                for name, value in self.limits.given().items()}

    def worst(self, duration: float) -> float:
        ratios = self.ratios(duration)
        worst = max((float(np.max(v)) for v in ratios.values()), default=0.0)
        return worst if math.isfinite(worst) else math.inf

    def bisect(self, low: float, high: float, rtol: float) -> float:
        """The least duration in [low, high] meeting the limits (high does), to ``rtol``."""
        while high - low > rtol * high:
            middle = 0.5 * (low + high)
            if self.worst(middle) <= 1.0:
                high = middle
            else:
                low = middle
        return high

    def peaks(self, duration: float, above: float = 0.98) -> np.ndarray:
        """Normalized times s of the local maxima of |signal|/limit above ``above``."""
        s = np.linspace(0.0, 1.0, CHECK_SAMPLES)
        found = []
        for v in self.ratios(duration).values():
            v = np.where(np.isfinite(v), v, 2.0)
            local = (v[1:-1] >= v[:-2]) & (v[1:-1] >= v[2:]) & (v[1:-1] > above)
            found.append(s[1:-1][local])
        return np.concatenate(found) if found else np.empty(0)


def _dense_maxima(plant, r_init, r_final, t_i, phi, duration, limits):
    move = MinTimeMove(Maneuver(r_init, r_final, t_i, t_i + duration), phi, limits)
    try:
        return limit_maxima(plant, move)
    except InfeasibleManeuverError:
        return None


def _stretch(plant, r_init, r_final, t_i, phi, duration, limits):
    """The least duration >= ``duration`` at which the move ``phi`` meets every limit, and
    the maxima there: a bisection on the time scale (to 1e-9) on the dense samples, then
    the check of :func:`limit_maxima` on the nominal (longer by the excess if it fails)."""
    check = _DenseCheck(plant, r_init, r_final, phi, limits)
    high = duration
    if check.worst(high) > 1.0:
        low = high
        high = 1.001 * low
        while check.worst(high) > 1.0:
            low, high = high, high * 1.05
            if high > 100.0 * duration:
                return None, None
        high = check.bisect(low, high, 1e-9)
    for _attempt in range(20):
        maxima = _dense_maxima(plant, r_init, r_final, t_i, phi, high, limits)
        worst = math.inf if maxima is None else _worst_ratio(maxima, limits)
        if worst <= 1.0 + LIMIT_RTOL:
            return high, maxima
        high *= 1.0 + max(min(worst - 1.0, 0.01), 1e-10)
    return None, None


def _no_minimum_message(plant, distance, limits) -> str:
    infimum = bang_bang_bound(plant, distance, limits)
    given = ", ".join(f"|{name}|" for name in limits.given()) or "none"
    how = ("2 sqrt(d/a_max)" if limits.r_dot_max is None
           else "bang-bang acceleration with a coast at r_dot_max")
    return (
        f"no shortest move exists with only the limits {given}: the durations approach the "
        f"infimum {infimum:.5g} s ({how}, a_max = g sin(theta_max)/(1 + J_B/(m R^2))) "
        f"without reaching it, as theta' and tau grow without bound; give a rate "
        f"(theta_dot_max) or torque (tau_max) limit too"
    )


def _move_arguments(r_init, r_final, t_i, limits):
    r_init = _finite("min-time", "r_init", r_init)
    r_final = _finite("min-time", "r_final", r_final)
    t_i = _finite("min-time", "t_i", t_i)
    if not isinstance(limits, Limits):
        raise ParameterError(f"limits must be a bbtool.paper.min_time.Limits, got {limits!r}")
    return r_init, r_final, t_i


def _solver_name() -> str:
    return (f"scipy SLSQP, B-spline of r* of degree {SPLINE_DEGREE}, limits at "
            f"{POINTS_PER_PIECE} points per piece")


def min_time_move(plant: PlantParameters, r_init: float, r_final: float, t_i: float,
                  limits: Limits) -> MinTimeMove:
    """The shortest rest-to-rest move r_init -> r_final [m] from t_i [s] within ``limits``.

    See the module docstring.  ``.duration`` is the duration [s], ``.paper_duration``
    that of eq. (5) under the same limits, ``.maxima`` the achieved maxima on the checked
    samples and ``.report`` the solver's figures.  If the solver fails, the move returned
    is eq. (5)'s (fitted by the spline) at its own shortest duration: a move is refused
    only when none meets the limits.

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    r_init, r_final : float
        Start and end of the move [m].
    t_i : float
        Start time [s].
    limits : Limits
        The limits to meet; at least one of theta_dot_max and tau_max.

    Returns
    -------
    MinTimeMove
        The move, a reference of class C^4 at rest outside [t_i, t_f].

    Raises
    ------
    NoMinimumError
        With neither a theta' nor a tau limit (the infimum is named).
    InfeasibleManeuverError
        If no move satisfies the limits (tau_max at or below m g |r| at rest).
    ParameterError
        If r_final equals r_init or an argument is out of range.

    Examples
    --------
    With the beam's rate limited to 0.5 rad/s the paper's move 0.8 m -> 0.3 m takes about
    1.69 s, against 2.39 s for eq. (5) slowed down until it meets the same limit:

    >>> from bbtool.base.parameters import PlantParameters
    >>> from bbtool.paper.min_time import Limits, min_time_move
    >>> move = min_time_move(PlantParameters(), 0.8, 0.3, 2.0, Limits(theta_dot_max=0.5))
    >>> round(move.duration, 2), round(move.paper_duration, 2)
    (1.69, 2.39)
    >>> move.maxima["theta_dot"] <= 0.5 * (1 + 1e-6), float(move(2.0)), round(float(move(4.0)), 12)
    (True, 0.8, 0.3)
    """
    start = time.perf_counter()
    r_init, r_final, t_i = _move_arguments(r_init, r_final, t_i, limits)
    _check_possible(plant, r_init, r_final, limits)
    if limits.theta_dot_max is None and limits.tau_max is None:
        raise NoMinimumError(_no_minimum_message(plant, r_final - r_init, limits))
    from .planning import psi_polynomial

    paper = paper_duration(plant, r_init, r_final, limits)
    psi = psi_polynomial()
    breakpoints = np.linspace(0.0, 1.0, FIRST_PIECES + 1)
    program = _Program(plant, r_init, r_final, limits, breakpoints)
    c, duration = program.fit(psi), paper
    durations, iterations, solves, last, best = [], 0, 0, None, None
    with _one_blas_thread():
        for _round in range(MAX_ROUNDS):
            c_new, d_new, nit, result, worst = _solve_min_time(program, c, duration)
            iterations += nit
            solves += 1
            if worst >= -1e-6 and math.isfinite(d_new) and 0.0 < d_new <= paper * 1.0001:
                c, duration, last = c_new, d_new, result
                best = (program, c, duration)
                durations.append(duration)
                if (len(durations) >= MIN_ROUNDS
                        and abs(durations[-2] - durations[-1]) < DURATION_RTOL * duration):
                    break
            elif best is not None:
                break  # keep the last good solve
            if _round + 1 < MAX_ROUNDS:
                # the next program also imposes the limits where this move peaks
                phi = program.spline(c)
                peaks = _DenseCheck(plant, r_init, r_final, phi, limits).peaks(duration)
                finer = _Program(plant, r_init, r_final, limits,
                                 _refined(program.breakpoints, phi), extra=peaks)
                c = finer.fit(phi)
                program = finer
    fallback = best is None
    if fallback:  # the solver failed: eq. (5) itself, fitted by the spline, meets the limits
        program = _Program(plant, r_init, r_final, limits, breakpoints)
        phi, duration = program.spline(program.fit(psi)), paper
    else:
        program, c, duration = best
        phi = program.spline(c)
    planned, maxima = _stretch(plant, r_init, r_final, t_i, phi, duration, limits)
    if planned is None:  # pragma: no cover - eq. (5) fitted meets the limits when slowed
        raise InfeasibleManeuverError(
            "the planner found no move within the limits; eq. (5) meets them over "
            f"{paper:.5g} s"
        )
    report = SolverReport(
        solver=_solver_name(),
        objective="min-time",
        pieces=program.pieces,
        iterations=iterations,
        solves=solves,
        converged=not fallback and last is not None and bool(last.success),
        message=str(last.message) if last is not None else "no solve met the limits",
        seconds=time.perf_counter() - start,
        durations=tuple(durations),
        stretch=planned / duration,
        fallback=fallback,
    )
    move = MinTimeMove(Maneuver(r_init, r_final, t_i, t_i + planned), phi, limits,
                       "min-time", paper, report)
    move.maxima = maxima
    return move


def fixed_duration_move(plant: PlantParameters, r_init: float, r_final: float, t_i: float,
                        duration: float, limits: Limits, objective: str) -> MinTimeMove:
    """The rest-to-rest move of the given ``duration`` [s] that minimizes ``objective``.

    ``min-peak-angle``: the least max |theta*| [rad]; ``min-effort``: the least integral
    of (tau* - m g r*)^2 [N^2 m^2 s].  The limits hold at every checked sample.

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    r_init, r_final : float
        Start and end of the move [m].
    t_i : float
        Start time [s].
    duration : float
        t_f - t_i [s].
    limits : Limits
        The limits to meet.
    objective : {"min-peak-angle", "min-effort"}
        What the move minimizes.

    Returns
    -------
    MinTimeMove
        The move.

    Raises
    ------
    InfeasibleManeuverError
        If no move of that duration meets the limits; the message names the shortest
        duration that does (:func:`min_time_move`).

    Examples
    --------
    Over the paper's 3.5 s, the move that minimizes the peak beam angle tilts the beam by
    less than half as much as eq. (5) does (0.0646 rad):

    >>> import numpy as np
    >>> from bbtool.base.parameters import Maneuver, PlantParameters
    >>> from bbtool.paper.min_time import Limits, fixed_duration_move
    >>> from bbtool.paper.planning import NominalTrajectory
    >>> plant = PlantParameters()
    >>> move = fixed_duration_move(plant, 0.8, 0.3, 2.0, 3.5, Limits(), "min-peak-angle")
    >>> paper = NominalTrajectory(plant, Maneuver())
    >>> paper_peak = np.abs(paper.state(np.linspace(2.0, 5.5, 3501))[2]).max()
    >>> round(float(paper_peak), 4), bool(move.maxima["theta"] < paper_peak / 2), move.duration
    (0.0646, True, 3.5)
    """
    start = time.perf_counter()
    r_init, r_final, t_i = _move_arguments(r_init, r_final, t_i, limits)
    if objective not in OBJECTIVES[1:]:
        raise ParameterError(
            f"a fixed-duration objective is one of {', '.join(OBJECTIVES[1:])}, got "
            f"{objective!r}"
        )
    duration = _finite("min-time", "duration", duration)
    if duration <= 0.0:
        raise ParameterError(f"the duration must be positive [s], got {duration:g}")
    _check_possible(plant, r_init, r_final, limits)
    from .planning import psi_polynomial

    program = _Program(plant, r_init, r_final, limits, np.linspace(0.0, 1.0, FIRST_PIECES + 1))
    c0 = program.fit(psi_polynomial())
    mv = Maneuver(r_init, r_final, t_i, t_i + duration)
    best, solves, iterations = None, 0, 0
    for _round in range(MIN_ROUNDS):
        margin, result, maxima = 0.0, None, None
        for _attempt in range(4):
            if objective == "min-peak-angle":
                x0 = np.concatenate([c0, [1.0]])
                scale = float(np.max(np.abs(program.flag(c0, duration)[2]))) or 1.0
                fun = _last_variable

                def cons(x, m=margin, sc=scale, program=program):
                    acc = program.flag(x[:-1], duration)[2] / sc
                    peak = np.concatenate([x[-1] - acc, x[-1] + acc])
                    return np.concatenate([peak, program.constraints(x[:-1], duration) - m])

                def jac(x, sc=scale, program=program):
                    dacc = program.d * program.basis[2] / duration**2 / sc
                    ones = np.ones((dacc.shape[0], 1))
                    peak = np.vstack([np.hstack([-dacc, ones]), np.hstack([dacc, ones])])
                    limits_rows = program.jacobian(x[:-1], duration, False)
                    limits_rows = np.hstack([limits_rows, np.zeros((limits_rows.shape[0], 1))])
                    return np.vstack([peak, limits_rows])

            else:
                x0 = c0.copy()
                reference_effort = max(program.effort(c0, duration)[0], 1e-12)

                def fun(x, e=reference_effort, program=program):
                    value, grad = program.effort(x, duration)
                    return value / e, grad / e

                def cons(x, m=margin, program=program):
                    return program.constraints(x, duration) - m

                def jac(x, program=program):
                    return program.jacobian(x, duration, False)

            with _one_blas_thread():
                result = _slsqp(fun, x0, [{"type": "ineq", "fun": cons, "jac": jac}],
                                maxiter=4 * SLSQP_MAXITER)
            c = result.x[:-1] if objective == "min-peak-angle" else result.x
            phi = program.spline(c)
            move = MinTimeMove(mv, phi, limits, objective)
            try:
                maxima = limit_maxima(plant, move)
            except InfeasibleManeuverError:
                maxima = None
            worst = math.inf if maxima is None else _worst_ratio(maxima, limits)
            if result.success and worst <= 1.0 + LIMIT_RTOL:
                break
            if not result.success and np.min(cons(result.x)) < -1e-6:
                break  # the limits cannot be met at all: no point in tightening
            margin = margin + 1.5 * max(worst - 1.0, 1e-7) if math.isfinite(worst) else margin
        else:
            worst = math.inf
        solves += _attempt + 1
        iterations += int(result.nit)
        if maxima is None or not result.success or worst > 1.0 + LIMIT_RTOL:
            break
        best = (program, phi, maxima, result)
        if _round + 1 < MIN_ROUNDS:  # finer where tau* changes fast, and at the ends
            finer = _Program(plant, r_init, r_final, limits, _refined(program.breakpoints, phi))
            c0, program = finer.fit(phi), finer
    if best is not None:
        program, phi, maxima, result = best
        worst = _worst_ratio(maxima, limits)
    if maxima is None or not result.success or worst > 1.0 + LIMIT_RTOL:
        try:
            shortest = min_time_move(plant, r_init, r_final, t_i, limits).duration
            hint = f"the shortest duration that meets them is {shortest:.5g} s"
        except InfeasibleManeuverError as exc:
            hint = str(exc)
        raise InfeasibleManeuverError(
            f"no move of {duration:g} s from {r_init:g} m to {r_final:g} m meets the limits "
            f"({', '.join(f'|{n}| <= {v:g}' for n, v in limits.given().items())}); {hint}"
        )
    report = SolverReport(
        solver=f"scipy SLSQP (B-spline of r*, degree {SPLINE_DEGREE}, limits at "
        f"{POINTS_PER_PIECE} points per piece)",
        objective=objective,
        pieces=program.pieces,
        iterations=iterations,
        solves=solves,
        converged=bool(result.success),
        message=str(result.message),
        seconds=time.perf_counter() - start,
    )
    move = MinTimeMove(mv, phi, limits, objective,
                       paper_duration(plant, r_init, r_final, limits), report)
    move.maxima = maxima
    return move


def plan_move(plant: PlantParameters, r_init: float, r_final: float, t_i: float,
              limits: Limits, objective: str = "min-time",
              duration: float | None = None) -> MinTimeMove:
    """:func:`min_time_move` (``duration`` must then be None) or :func:`fixed_duration_move`.

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    r_init, r_final : float
        Start and end of the move [m].
    t_i : float
        Start time [s].
    limits : Limits
        The limits to meet.
    objective : {"min-time", "min-peak-angle", "min-effort"}, optional
        What the move minimizes.
    duration : float, optional
        t_f - t_i [s], for the objectives other than ``min-time``.

    Returns
    -------
    MinTimeMove
        The move.
    """
    if objective not in OBJECTIVES:
        raise ParameterError(f"objective must be one of {', '.join(OBJECTIVES)}, got "
                             f"{objective!r}")
    if objective == "min-time":
        if duration is not None:
            raise ParameterError(
                "the min-time objective chooses the duration itself: give no duration "
                "(t_f) with it, or choose min-peak-angle or min-effort"
            )
        return min_time_move(plant, r_init, r_final, t_i, limits)
    if duration is None:
        raise ParameterError(f"the {objective} objective needs the duration (t_f - t_i) [s]")
    return fixed_duration_move(plant, r_init, r_final, t_i, duration, limits, objective)


#: A limit is reported active when the achieved maximum is within this fraction of it.
ACTIVE_RTOL = 1e-3


def active_limits(move: MinTimeMove, rtol: float = ACTIVE_RTOL) -> list[str]:
    """The limits the move reaches (achieved maximum >= (1 - rtol) limit), by name.

    Parameters
    ----------
    move : MinTimeMove
        A planned move.
    rtol : float, optional
        How close to a limit its maximum must come.

    Returns
    -------
    list of str
        Names among ``theta``, ``theta_dot``, ``tau``, ``r_dot``.
    """
    return [name for name, value in move.limits.given().items()
            if move.maxima.get(name, 0.0) >= (1.0 - rtol) * value]


def move_summary(move: MinTimeMove) -> dict:
    """The ``plan --json`` keys of a planned move: duration and eq. (5)'s [s], objective,
    the limits and the achieved maxima (theta [rad], theta_dot [rad/s], tau [N m], r_dot
    [m/s]) on the checked samples, the active limits, r*'s continuity class and the
    solver's figures.

    Parameters
    ----------
    move : MinTimeMove
        A planned move.

    Returns
    -------
    dict
        The keys, SI units.
    """
    return {
        "duration": float(move.duration),
        "paper_duration": None if move.paper_duration is None else float(move.paper_duration),
        "objective": move.objective,
        "limits": move.limits.given(),
        "maxima": dict(move.maxima),
        "active_limits": active_limits(move),
        "limits_met": all(move.maxima.get(n, 0.0) <= v * (1.0 + LIMIT_RTOL)
                          for n, v in move.limits.given().items()),
        "check_samples": CHECK_SAMPLES,
        "continuity": move.continuity,
        "solver": None if move.report is None else move.report.as_dict(),
    }
