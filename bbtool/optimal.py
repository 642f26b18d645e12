"""The shortest rest-to-rest move under limits, planned with ``control.flatsys``.

The approximate model of section 3.2 (eq. (2) without the centripetal term m r theta'^2)

    (m + J_B/R^2) r'' + m g sin(theta) = 0,
    (m r^2 + J + J_B) theta'' + 2 m r r' theta' + m g r cos(theta) = tau

is differentially flat with flat output r: eq. (6) gives theta from r'', its
derivative theta' from r''', and eq. (7) tau from r''''.  :func:`flat_system` is that
:class:`control.flatsys.FlatSystem` (forward map x, u -> (r, r', r'', r''', r''''),
reverse map back).  :func:`optimal_rest_to_rest` finds the shortest duration D for which
``control.flatsys.point_to_point`` (a Bezier basis, the limits as trajectory
constraints at collocation points) yields a rest-to-rest move from r_init to r_final
that stays inside the limits

    |theta*(t)| <= theta_max,   |theta*'(t)| <= theta_dot_max,   |tau*(t)| <= tau_max

at every instant (checked on a fine grid with the exact derivatives), by bisection on
D between the bang-bang bound 2 sqrt(|r_final - r_init| / a_max), a_max = g
sin(theta_max)/(1 + J_B/(m R^2)), and the shortest feasible duration of the paper's eq.
(5) under the same limits (:func:`shortest_paper_duration`).

``tau_max`` is the one physical actuator limit on |tau| [N m] (the same quantity as the
saturation of the simulated actuator): the planned torque tau*(t) itself stays within
it.  At rest tau* = m g r, so tau_max must exceed m g max(|r_init|, |r_final|).

The result is an :class:`OptimalMove`: a rest-to-rest reference whose psi is the
optimized polynomial (C^4 at both ends, like eq. (5) at t_i).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial import Polynomial

from .errors import InfeasibleManeuverError, ParameterError
from .parameters import Maneuver, PlantParameters, _finite
from .planning import RestToRest, shortest_feasible_duration

__all__ = [
    "Limits",
    "flat_system",
    "OptimalMove",
    "optimal_rest_to_rest",
    "shortest_paper_duration",
    "within_limits",
]

#: Number of Bezier coefficients of the flat output (degree BEZIER_COEFFICIENTS - 1).
BEZIER_COEFFICIENTS = 14

#: Collocation points of the trajectory constraints (ends included).
COLLOCATION_POINTS = 31

#: The constraints are imposed tightened by this fraction, so that the limits also hold
#: between the collocation points (checked on :data:`CHECK_SAMPLES` samples).
CONSTRAINT_MARGIN = 0.02

#: Samples of the fine grid on which a planned move is checked against the limits.
CHECK_SAMPLES = 2001

#: Iterations of SLSQP per duration tried: a feasible duration converges in far fewer; an
#: infeasible one would otherwise spend most of the search time failing.
SLSQP_MAXITER = 30

#: Relative precision of the duration search.
DURATION_RTOL = 2e-3


@dataclass(frozen=True)
class Limits:
    """Limits of a planned move: |theta| <= theta_max [rad] and, if given,
    |theta'| <= theta_dot_max [rad/s] and |tau| <= tau_max [N m] (the actuator limit)."""

    theta_max: float
    theta_dot_max: float | None = None
    tau_max: float | None = None

    def __post_init__(self) -> None:
        theta = _finite("Limits", "theta_max", self.theta_max)
        if not 0.0 < theta < math.pi / 2.0:
            raise ParameterError(
                f"theta_max must be an angle in (0, pi/2) rad, got {self.theta_max!r}"
            )
        object.__setattr__(self, "theta_max", theta)
        for name in ("theta_dot_max", "tau_max"):
            value = getattr(self, name)
            if value is not None:
                number = _finite("Limits", name, value)
                if number <= 0.0:
                    raise ParameterError(f"{name} must be positive, got {value!r}")
                object.__setattr__(self, name, number)


# -- the flat system ----------------------------------------------------------------------
def _flat_forward(plant: PlantParameters, x, u) -> list[np.ndarray]:
    """(r, r', theta, theta'), tau -> the flag [(r, r', ..., r'''')] (approximate model)."""
    r, r_dot, theta, theta_dot = (float(v) for v in np.ravel(x)[:4])
    tau = float(np.ravel(u)[0])
    m, g, k = plant.m, plant.g, plant.g / plant.inertia_ratio
    theta_ddot = (tau - 2.0 * m * r * r_dot * theta_dot - m * g * r * math.cos(theta)) / (
        m * r * r + plant.J + plant.J_B
    )
    s, c = math.sin(theta), math.cos(theta)
    flag = [r, r_dot, -k * s, -k * c * theta_dot, -k * (c * theta_ddot - s * theta_dot**2)]
    return [np.array(flag)]


def _flat_reverse(plant: PlantParameters, zflag) -> tuple[np.ndarray, np.ndarray]:
    """[(r, ..., r'''')] -> (x, u): eq. (6) and its derivatives, and eq. (7), on floats.

    The same equations as :func:`bbtool.planning.approximate_angle` and
    :func:`bbtool.planning.nominal_torque` (Taylor series), in closed form for the
    collocation loop of ``point_to_point`` (a test checks that they agree).
    """
    r, r1, r2, r3, r4 = (float(v) for v in zflag[0][:5])
    m, g, rho = plant.m, plant.g, plant.inertia_ratio
    argument = min(max(rho * r2 / g, -1.0), 1.0)  # the optimizer may step outside eq. (6)
    theta = -math.asin(argument)
    c, s = math.cos(theta), math.sin(theta)
    theta_dot = -rho * r3 / (g * c)
    theta_ddot = (s * theta_dot**2 - rho * r4 / g) / c
    tau = (
        m * g * r * c
        + 2.0 * m * r * r1 * theta_dot
        + (m * r * r + plant.J + plant.J_B) * theta_ddot
    )
    return np.array([r, r1, theta, theta_dot]), np.array([tau])


def flat_system(plant: PlantParameters = PlantParameters()):
    """The approximate model as a ``control.flatsys.FlatSystem`` with flat output r.

    States ``r, r_dot, theta, theta_dot`` [m, m/s, rad, rad/s], input ``tau`` [N m].
    """
    import control.flatsys as fs

    return fs.FlatSystem(
        lambda x, u, params=None: _flat_forward(plant, x, u),
        lambda zflag, params=None: _flat_reverse(plant, zflag),
        inputs=["tau"],
        states=["r", "r_dot", "theta", "theta_dot"],
        name="approximate_ball_beam",
    )


# -- the planned move as a reference ------------------------------------------------------
class OptimalMove(RestToRest):
    """A rest-to-rest reference whose psi is an optimized polynomial (``optimal``).

    r*(t) = r_init + (r_final - r_init) psi((t - t_i)/(t_f - t_i)) as for eq. (5), with
    psi(0) = 0, psi(1) = 1 and psi', ..., psi'''' vanishing at both ends.  ``duration`` is
    t_f - t_i [s]; ``limits`` the :class:`Limits` it was planned for; ``paper_duration``
    the shortest feasible duration of eq. (5) under the same limits [s].
    """

    name = "optimal"

    def __init__(self, move: Maneuver, psi: Polynomial, limits: Limits, paper_duration: float):
        super().__init__(move, psi=psi)
        self.maneuver = None  # not the polynomial of eq. (5): eq. (4) does not apply
        self.limits = limits
        self.duration = move.duration
        self.paper_duration = paper_duration

    def infeasibility_hint(self, plant, argument: float) -> str:
        return "the limits must be tighter (a smaller theta_max)"

    def describe(self) -> str:
        mv = self.move
        return (
            f"optimal rest-to-rest move {mv.r_init:g} m -> {mv.r_final:g} m during "
            f"[{mv.t_i:g}, {mv.t_f:g}] s ({self.duration:.4g} s; eq. (5) needs "
            f"{self.paper_duration:.4g} s under the same limits)"
        )


def within_limits(plant: PlantParameters, reference, limits: Limits, samples=CHECK_SAMPLES):
    """(True if the nominal of ``reference`` respects ``limits``, worst ratio to a limit).

    Checked on ``samples`` times over the reference's moving window, with the exact
    derivatives of :class:`bbtool.planning.NominalTrajectory`; an infeasible eq. (6)
    counts as a violation.
    """
    from .planning import NominalTrajectory

    try:
        nominal = NominalTrajectory(plant, reference)
    except InfeasibleManeuverError:
        return False, math.inf
    t = np.linspace(reference.t_i, reference.t_f, samples)
    _, theta, tau = nominal.derivatives(t, 1)
    ratios = [np.max(np.abs(theta[0])) / limits.theta_max]
    if limits.theta_dot_max is not None:
        ratios.append(np.max(np.abs(theta[1])) / limits.theta_dot_max)
    if limits.tau_max is not None:
        ratios.append(np.max(np.abs(tau[0])) / limits.tau_max)
    worst = float(max(ratios))
    return worst <= 1.0, worst


def _check_limits_possible(plant: PlantParameters, r_init: float, r_final: float, limits):
    if r_final == r_init:
        raise ParameterError(
            f"the optimal reference moves the ball: r_final must differ from r_init = "
            f"{r_init:g} m"
        )
    if limits.tau_max is not None:
        resting = plant.m * plant.g * max(abs(r_init), abs(r_final))
        if limits.tau_max <= resting:
            raise InfeasibleManeuverError(
                f"no move satisfies tau_max = {limits.tau_max:g} N m: holding the ball at rest "
                f"at {max(abs(r_init), abs(r_final)):g} m already takes m g |r| = "
                f"{resting:.4g} N m; tau_max must exceed that"
            )


def _bisect_duration(feasible, low: float, high: float) -> float:
    """Smallest D in [low, high] with feasible(D) (feasible(high) is True), to DURATION_RTOL."""
    while high - low > DURATION_RTOL * high:
        middle = 0.5 * (low + high)
        if feasible(middle):
            high = middle
        else:
            low = middle
    return high


def shortest_paper_duration(
    plant: PlantParameters, r_init: float, r_final: float, limits: Limits, smoothness=None
) -> float:
    """Shortest t_f - t_i [s] for which eq. (5) respects ``limits`` (to DURATION_RTOL).

    With the angle limit alone it is the closed form sqrt((1 + J_B/(m R^2)) |r_final -
    r_init| max|psi''| / (g sin theta_max)); with the rate or torque limit a bisection.
    """
    _check_limits_possible(plant, r_init, r_final, limits)
    unit = Maneuver(r_init, r_final, 0.0, 1.0, smoothness)
    # |theta| <= theta_max <=> |r''| <= g sin(theta_max) / rho: eq. (6)'s bound scaled
    angle_only = shortest_feasible_duration(plant, unit) / math.sqrt(math.sin(limits.theta_max))
    if limits.theta_dot_max is None and limits.tau_max is None:
        return angle_only

    def feasible(duration: float) -> bool:
        move = RestToRest(unit.replace(t_f=duration))
        return within_limits(plant, move, limits)[0]

    high = angle_only * 1.01
    while not feasible(high):
        high *= 1.5
        if high > 1e4 * angle_only:
            raise InfeasibleManeuverError(
                f"no duration up to {high:.4g} s satisfies the limits with eq. (5)"
            )
    return _bisect_duration(feasible, angle_only, high)


@lru_cache(maxsize=None)
def _bernstein(n: int, i: int, k: int) -> Polynomial:
    """d^k/ds^k of the Bernstein polynomial C(n, i) s^i (1 - s)^(n - i), in s."""
    s, one_minus = Polynomial([0.0, 1.0]), Polynomial([1.0, -1.0])
    return (math.comb(n, i) * s**i * one_minus ** (n - i)).deriv(k)


def _bernstein_to_power(coefficients: np.ndarray) -> Polynomial:
    """sum_i c_i C(n, i) s^i (1 - s)^(n - i) as a polynomial in s."""
    n = coefficients.size - 1
    return sum((c * _bernstein(n, i, 0) for i, c in enumerate(coefficients)), Polynomial([0.0]))


def _bezier_basis(count: int, duration: float):
    """``control.flatsys.BezierFamily`` with its derivatives from exact cached polynomials.

    The same basis functions; python-control's own ``eval_deriv`` recomputes factorials
    at every call, which made it 95 % of the planning time.
    """
    import control.flatsys as fs

    class Bezier(fs.BezierFamily):
        def eval_deriv(self, i, k, t, var=None):
            if i >= self.N:
                raise ValueError("Basis function index too high")
            return _bernstein(self.N - 1, i, k)(t / self.T) / self.T**k

    return Bezier(count, duration)


def _plan(system, plant, r_init, r_final, duration, limits):
    """point_to_point over [0, duration]; the flat output's psi, or None if it failed."""
    import control.flatsys as fs
    from scipy.optimize import LinearConstraint

    x0, xf = [r_init, 0.0, 0.0, 0.0], [r_final, 0.0, 0.0, 0.0]
    u0, uf = [plant.m * plant.g * r_init], [plant.m * plant.g * r_final]
    shrink = 1.0 - CONSTRAINT_MARGIN
    rows, low, high = [[0.0, 0.0, 1.0, 0.0, 0.0]], [-limits.theta_max], [limits.theta_max]
    if limits.theta_dot_max is not None:
        rows.append([0.0, 0.0, 0.0, 1.0, 0.0])
        low.append(-limits.theta_dot_max)
        high.append(limits.theta_dot_max)
    if limits.tau_max is not None:
        rows.append([0.0, 0.0, 0.0, 0.0, 1.0])
        low.append(-limits.tau_max)
        high.append(limits.tau_max)
    constraints = [(LinearConstraint, np.array(rows), shrink * np.array(low),
                    shrink * np.array(high))]
    basis = _bezier_basis(BEZIER_COEFFICIENTS, duration)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trajectory = fs.point_to_point(
            system,
            np.linspace(0.0, duration, COLLOCATION_POINTS),
            initial_state=x0,
            initial_input=u0,
            final_state=xf,
            final_input=uf,
            basis=basis,
            trajectory_constraints=constraints,
            minimize_method="SLSQP",
            minimize_options={"maxiter": SLSQP_MAXITER},
        )
    if not getattr(trajectory, "success", False):
        return None
    position = _bernstein_to_power(np.asarray(trajectory.coeffs[0], dtype=float))
    return (position - r_init) / (r_final - r_init)


def optimal_rest_to_rest(
    plant: PlantParameters,
    r_init: float,
    r_final: float,
    t_i: float,
    limits: Limits,
) -> OptimalMove:
    """The shortest rest-to-rest move r_init -> r_final [m] from t_i [s] within ``limits``.

    See the module docstring.  The move starts at t_i and ends at t_f = t_i + duration
    (``.duration``, seconds); ``.paper_duration`` is the shortest feasible duration of
    eq. (5) under the same limits, for comparison.

    Raises
    ------
    InfeasibleManeuverError
        If no move satisfies the limits (tau_max at or below the resting torque m g |r|).
    ParameterError
        If r_final equals r_init or a limit is out of range.
    """
    r_init = _finite("optimal", "r_init", r_init)
    r_final = _finite("optimal", "r_final", r_final)
    t_i = _finite("optimal", "t_i", t_i)
    paper = shortest_paper_duration(plant, r_init, r_final, limits)
    system = flat_system(plant)
    a_max = plant.g * math.sin(limits.theta_max) / plant.inertia_ratio
    bang_bang = 2.0 * math.sqrt(abs(r_final - r_init) / a_max)
    found: dict[float, OptimalMove] = {}

    def feasible(duration: float) -> bool:
        psi = _plan(system, plant, r_init, r_final, duration, limits)
        if psi is None:
            return False
        move = OptimalMove(Maneuver(r_init, r_final, t_i, t_i + duration), psi, limits, paper)
        if not within_limits(plant, move, limits)[0]:
            return False
        found[duration] = move
        return True

    # eq. (5) itself (in the span of the basis) is feasible at its own shortest duration,
    # so the search starts below it; only if no shorter move is found is it checked
    best = _bisect_duration(feasible, bang_bang, paper)
    if best not in found:
        best = paper * 1.02  # the margin of the constraints may need a little more time
        if not feasible(best):
            raise InfeasibleManeuverError(
                f"the flat-system planner found no move within the limits (up to the "
                f"duration {best:.4g} s of eq. (5)); try looser limits"
            )
    return found[best]
