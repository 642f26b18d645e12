"""Exact off-line planning of the beam angle, section 3.1: eq. (3) and (4).

The first equation of the model (2) along the nominal ball motion r*(t) of eq. (5) is
the *implicit* differential equation (3),

    m r*(t) theta*'(t)^2 = m g sin(theta*(t)) + (J_B/R^2 + m) r*''(t),

and the paper plans theta* with its *explicit* form (4),

    theta*' = -sign(F) sqrt(|F|),
    F(theta, t) = (m g sin(theta) + (J_B/R^2 + m) r*''(t)) / (m r*(t)),

from theta*(t) = 0 for t <= t_i.  Angles in [rad], times in [s], rates in [rad/s].

Properties of eq. (4) used here
-------------------------------
Write k = 1 + J_B/(m R^2) (so F = (g sin(theta) + k r*'') / r*) and let
theta_a*(t) = -arcsin(k r*''/g) be the approximate angle of eq. (6).

* F = (g / r*) (sin(theta) - sin(theta_a*)): F = 0 exactly on theta = theta_a*, and
  eq. (4) is the same as  sin(theta*) = sin(theta_a*) - (r*/g) theta*' |theta*'|.
  Where theta*' <= 0 that is eq. (3); where theta*' > 0, eq. (4) solves
  m r* theta*'^2 = -(m g sin(theta*) + (J_B/R^2 + m) r*''), i.e. eq. (3) only in absolute
  value (eq. (3) itself has no real solution there, since F < 0).
* For r* > 0 and |theta| < pi/2 the right-hand side f(theta, t) is *decreasing* in theta
  (one-sided Lipschitz constant <= 0).  Forward solutions are unique and never move
  apart, so (i) a stepper's global error is at most the sum of its local errors, and
  (ii) for any absolutely continuous approximation theta_s,
  |theta*(t) - theta_s(t)| <= |theta*(t0) - theta_s(t0)| + int_t0^t |theta_s' - f(theta_s)|.
* f is continuous but not Lipschitz at F = 0, and stiff near it:
  df/dtheta = -g cos(theta) / (2 r* |theta*'|).  theta* hugs the slow manifold
  theta_a* - (r*/g) theta_a*' |theta_a*'| / cos(theta_a*) + ..., crossing F = 0 only at
  isolated times, near the extrema of theta_a*, where theta*' changes sign.  Near t_i
  and t_f, where theta_a*' -> 0 for eq. (5), the stiffness grows without bound: an
  explicit adaptive solver chatters across F = 0 with ~1e-7 s steps and an implicit one
  fights an infinite Jacobian.  That is why naive integration takes minutes.
* For t >= t_f, r*'' = 0 and theta' = -sign(theta) sqrt(g |sin(theta)| / r_final): theta
  reaches 0 in finite time and then stays at 0 exactly (the unique forward solution
  from that non-Lipschitz equilibrium, since f is decreasing).

Method
------
1. t <= t_i: theta* = 0.
2. Windows at t_i and t_f: the slow manifold to high order, from the fixed-point
   iteration theta_{j+1} = arcsin(sin(theta_a*) - (r*/g) theta_j' |theta_j'|),
   theta_0 = theta_a*, J = 8 times, on exact truncated Taylor series
   (:mod:`bbtool.base.taylor`; no finite differences).  Its residual
   theta_J' - f(theta_J) = theta_J' - theta_{J-1}' is known exactly, so (ii) bounds its
   error; each window is as long as that bound stays <= ``atol``.  The window at t_i
   must also start from theta = 0, which it does when r*'' and its derivative vanish at
   t_i, as for eq. (5).  For slow maneuvers the two windows meet: no time stepping.
3. In between: scipy's LSODA (stiffness-switching Adams/BDF) on eq. (4), plain-float
   scalar right-hand side, analytic Jacobian (capped where it is infinite), tolerances
   ``rtol`` and ``atol``.  It runs on until the solution sits on the slow manifold
   (hand-over mismatch <= 100 (atol + rtol |theta|)); then the window series takes over.
   r*'' is evaluated about s = 0 or s = 1, whichever is nearer, which avoids the
   cancellation of the power basis near t_f.
4. t > t_f: u = sqrt(|theta|) obeys the Lipschitz ODE
   u' = -(sqrt(g/r_final)/2) sqrt(sin(u^2)/u^2), which reaches u = 0 transversally
   (in closed form when |theta(t_f)| < 1e-6); from then on theta* = 0 exactly.

Why it is converged: by (i) and (ii) the error is at most the window bounds plus the
stepper's accumulated local errors, which scale with the tolerances.  The tests check
that refining rtol/atol from 1e-8 to 1e-12 changes theta* by far less than 1e-7 rad, and
that an independent fixed-step RK4 integration of eq. (4) converges to this solution.
The paper's maneuver takes ~2000 right-hand-side evaluations, a few tens of ms.

Maneuvers with r* < 0
---------------------
F changes sign with r*, so for r* < 0 eq. (4) *as printed* is increasing in theta: the
manifold F = 0 repels, the forward solution from theta = 0 is not unique, and numerically
the beam runs away past vertical.  The model (2) is symmetric under
(r, theta) -> (-r, -theta), so this module returns the mirror image
theta*(t; r*) = -theta*(t; -r*): eq. (4) with sign(F) read as the sign of its numerator
m g sin(theta) + (J_B/R^2 + m) r*''.  For r* > 0 the two readings coincide.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Polynomial
from scipy.integrate import solve_ivp

from ..base.errors import InfeasibleManeuverError, ParameterError, SimulationError
from ..base.parameters import Maneuver, PlantParameters
from ..base.taylor import Taylor
from .planning import NominalTrajectory, psi_polynomial

__all__ = [
    "DEFAULT_RTOL",
    "DEFAULT_ATOL",
    "ExactAngle",
    "solve_exact_angle",
    "exact_angle",
    "exact_angle_rate",
]

#: Default relative tolerance of the time stepper.
DEFAULT_RTOL = 1e-10
#: Default absolute tolerance [rad]; also the error budget of each slow-manifold window.
DEFAULT_ATOL = 1e-12

#: Order J of the slow-manifold iteration used near t_i and t_f.
_MANIFOLD_ITERATIONS = 8
#: Normalized lengths (t - t_i)/(t_f - t_i) tried for the slow-manifold windows.
_WINDOW_GRID = np.geomspace(1e-9, 1.0, 361)
#: Largest |d(theta')/d(theta)| [1/s] handed to LSODA (it is infinite on F = 0).
_JACOBIAN_CAP = 1e12
#: Below this |theta(t_f)| [rad] the release after t_f is integrated in closed form.
_SMALL_RELEASE = 1e-6


@dataclass(frozen=True)
class ExactAngle:
    """The exact nominal beam angle of eq. (4) at the requested times.

    Attributes
    ----------
    t : numpy.ndarray
        The requested times [s].
    theta : numpy.ndarray
        theta*(t) [rad].
    theta_dot : numpy.ndarray
        theta*'(t) [rad/s], the right-hand side of eq. (4) evaluated at theta*(t).
    settle_time : float
        Time [s] from which theta* = 0 exactly for good (>= t_f).
    nfev : int
        Right-hand-side evaluations made by the ODE solvers.
    segments : tuple of (str, float, float)
        How each part of [t_i, settle_time] was computed: ``"manifold"`` (slow-manifold
        series), ``"lsoda"`` (time stepping of eq. (4)), ``"release"`` (t > t_f).
    manifold_error_bound : float
        Bound [rad] on |theta* - computed| over the manifold windows (from the exactly
        known residual of the series, plus the mismatch with the stepper at the hand-over).
    """

    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    settle_time: float
    nfev: int
    segments: tuple[tuple[str, float, float], ...]
    manifold_error_bound: float

    def __repr__(self) -> str:
        peak = float(np.max(np.abs(self.theta))) if self.theta.size else 0.0
        kinds = ", ".join(kind for kind, _, _ in self.segments) or "none"
        return (
            f"ExactAngle({self.t.size} times on [{self.t[0]:g}, {self.t[-1]:g}] s, "
            f"max |theta*| {peak:.4g} rad, settle_time {self.settle_time:g} s, "
            f"nfev {self.nfev}, segments {kinds})"
        )


# -- validation ------------------------------------------------------------------------
def _check_times(t) -> np.ndarray:
    try:
        times = np.asarray(t, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"t must be an array of times in seconds, got {t!r}") from None
    if times.ndim == 0:
        times = times.reshape(1)
    if times.ndim != 1 or times.size == 0:
        raise ParameterError(
            f"t must be a non-empty 1-D array of times in seconds, got shape {times.shape}"
        )
    if not np.all(np.isfinite(times)):
        raise ParameterError("t must contain finite times only (found NaN or infinity)")
    if np.any(np.diff(times) < 0.0):
        raise ParameterError("t must be sorted in non-decreasing order")
    return times


def _check_maneuver(plant: PlantParameters, maneuver: Maneuver) -> None:
    if not isinstance(maneuver, Maneuver):
        raise InfeasibleManeuverError(
            "the exact angle planning of eq. (4) needs the Maneuver of eq. (5), got "
            f"{type(maneuver).__name__}"
        )
    if maneuver.reaches_origin:
        raise InfeasibleManeuverError(
            f"eq. (4) divides by r*(t), and the maneuver from r_init = {maneuver.r_init:g} m "
            f"to r_final = {maneuver.r_final:g} m makes r*(t) reach 0 (the singular origin, "
            "which the paper excludes: 0 must not lie in [r_init, r_final]); choose r_init "
            "and r_final non-zero and of the same sign"
        )
    NominalTrajectory(plant, maneuver)  # raises if the arcsin of eq. (6) is undefined


# -- r*(t), evaluated without cancellation -------------------------------------------------
class _Spline:
    """Derivatives of r*(t) of eq. (5) with full accuracy on the whole of [t_i, t_f].

    Evaluated about s = 0, the large coefficients of psi'' (up to ~8e4 for eq. (5)) cancel
    near s = 1: there r*'' would come out as ~1e-13 m/s^2 instead of O((1 - s)^4), noise
    that the square root of eq. (4) turns into ~1e-6 rad/s in theta*'.  As in
    :class:`bbtool.paper.references.RestToRest`, psi is expanded about s = 0 for s <= 1/2
    and about s = 1 for s > 1/2 (psi(1 - x) has integer coefficients, computed exactly);
    here the coefficients carry the factor (r_final - r_init)/T^k, and r* and r*'' have a
    plain-float path for the scalar right-hand side of eq. (4).
    """

    def __init__(self, maneuver: Maneuver, order: int) -> None:
        self.maneuver = maneuver
        psi = psi_polynomial(maneuver.smoothness)
        about_one = psi(Polynomial([1.0, -1.0]))  # psi(1 - x) as a polynomial in x
        self.left, self.right = [], []
        for k in range(order + 1):
            scale = maneuver.distance
            for _ in range(k):  # distance / T**k without overflow for extreme durations
                scale = scale / maneuver.duration
            self.left.append(psi.deriv(k) * scale if k else psi)
            self.right.append(about_one.deriv(k) * ((-1) ** k * scale) if k else about_one)
        self.left_coef = [tuple(float(c) for c in p.coef) for p in self.left]
        self.right_coef = [tuple(float(c) for c in p.coef) for p in self.right]

    def derivatives(self, t: np.ndarray, order: int) -> list[np.ndarray]:
        """[r*, r*', ..., r*^(order)] at the array ``t`` [s] ([m], [m/s], ...)."""
        mv = self.maneuver
        s = np.clip((t - mv.t_i) / mv.duration, 0.0, 1.0)
        inside = (t >= mv.t_i) & (t <= mv.t_f)
        left = s <= 0.5
        out = []
        for k in range(order + 1):
            value = np.where(left, self.left[k](s), self.right[k](1.0 - s))
            out.append(mv.r_init + mv.distance * value if k == 0 else np.where(inside, value, 0.0))
        return out

    def position_and_acceleration(self, t: float) -> tuple[float, float]:
        """(r*, r*'') at a float ``t`` inside [t_i, t_f], on plain floats."""
        mv = self.maneuver
        s = (t - mv.t_i) / mv.duration
        if s <= 0.5:
            c0, c2, x = self.left_coef[0], self.left_coef[2], s
        else:
            c0, c2, x = self.right_coef[0], self.right_coef[2], 1.0 - s
        p0 = p2 = 0.0
        for c in reversed(c0):
            p0 = p0 * x + c
        for c in reversed(c2):
            p2 = p2 * x + c
        return mv.r_init + mv.distance * p0, p2


# -- the right-hand side of eq. (4) ---------------------------------------------------------
def _rate(plant: PlantParameters, spline: _Spline, t: np.ndarray, theta: np.ndarray):
    r, _, r_ddot = spline.derivatives(t, 2)
    numerator = plant.g * np.sin(theta) + plant.inertia_ratio * r_ddot
    return -np.sign(numerator) * np.sqrt(np.abs(numerator / r))


def exact_angle_rate(plant: PlantParameters, maneuver: Maneuver, t, theta):
    """theta*' of eq. (4) [rad/s] at times ``t`` [s] and angles ``theta`` [rad] (arrays).

    -sign(F) sqrt(|F|) with F = (m g sin(theta) + (J_B/R^2 + m) r*''(t)) / (m r*(t)); for
    r* < 0 the sign is that of the numerator (see the module docstring).

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    maneuver : Maneuver
        The rest-to-rest maneuver of eq. (5).
    t : ndarray
        Times [s].
    theta : ndarray
        Beam angles [rad] at those times.

    Returns
    -------
    ndarray
        theta*' [rad/s], the shape of ``t``.
    """
    if maneuver.reaches_origin:
        _check_maneuver(plant, maneuver)  # raises: eq. (4) divides by r*
    t = np.asarray(t, dtype=float)
    return _rate(plant, _Spline(maneuver, 2), t, np.asarray(theta, dtype=float))


# -- slow manifold near the stiff ends -------------------------------------------------------
def _slow_manifold(plant: PlantParameters, spline: _Spline, t: np.ndarray):
    """theta_J(t), its residual theta_J' - f(theta_J), and whether theta_j' keeps one sign.

    The fixed-point iteration of the module docstring, J = _MANIFOLD_ITERATIONS times,
    on exact Taylor series of order J + 1 (r* to order J + 3), vectorized over ``t``.
    f(theta_J) = theta_{J-1}' by construction, so the residual is exact up to rounding
    (evaluating f itself would add the square-root amplified rounding of F ~ 0).
    """
    with np.errstate(invalid="ignore"):  # |arcsin argument| > 1: NaN, rejected by callers
        return _iterate_manifold(plant, spline, t)


def _iterate_manifold(plant: PlantParameters, spline: _Spline, t: np.ndarray):
    r = Taylor.from_derivatives(spline.derivatives(t, _MANIFOLD_ITERATIONS + 3))
    sin_a = r.derivative().derivative() * (-plant.inertia_ratio / plant.g)
    lag = r * (1.0 / plant.g)
    theta = sin_a.arcsin()  # theta_a* of eq. (6)
    sign = np.sign(theta.derivative().c[0])
    same_sign = sign != 0.0
    for _ in range(_MANIFOLD_ITERATIONS):
        rate = theta.derivative()
        same_sign &= np.sign(rate.c[0]) == sign
        n = rate.order
        theta = (sin_a.truncate(n) - lag.truncate(n) * rate * rate * sign).arcsin()
    residual = theta.derivative().c[0] - rate.c[0]
    return theta.c[0], residual, same_sign


def _window(plant: PlantParameters, spline: _Spline, at_start: bool, budget: float):
    """(length [s], error bound [rad]) of the slow-manifold window at t_i or at t_f.

    The longest window, on a geometric grid, over which theta_j' keeps its sign and the
    bound |theta(t0) - theta_J(t0)| + int |residual| (trapezoidal rule) stays <= budget;
    at t_i, theta(t_i) = 0.  At t_f the hand-over error from the stepper is added later.
    """
    mv = spline.maneuver
    tau = mv.duration * _WINDOW_GRID
    t = mv.t_i + tau if at_start else mv.t_f - tau
    _, residual, same_sign = _slow_manifold(plant, spline, t)
    a = np.abs(residual)
    steps = 0.5 * (a[1:] + a[:-1]) * np.diff(tau)
    bound = a[0] * tau[0] + np.concatenate(([0.0], np.cumsum(steps)))
    if at_start:
        bound = bound + abs(float(_slow_manifold(plant, spline, np.array([mv.t_i]))[0][0]))
    usable = np.logical_and.accumulate(same_sign & (bound <= budget))
    if not usable[0]:
        return 0.0, 0.0
    j = int(np.nonzero(usable)[0][-1])
    return float(tau[j]), float(bound[j])


# -- the solver ---------------------------------------------------------------------------
class _Rhs:
    """Right-hand side of eq. (4) for r* > 0 on plain floats, counting its evaluations."""

    def __init__(self, plant: PlantParameters, spline: _Spline) -> None:
        self.g, self.k, self.spline = plant.g, plant.inertia_ratio, spline
        self.calls = 0

    def __call__(self, t: float, y) -> tuple[float]:
        self.calls += 1
        r, r_ddot = self.spline.position_and_acceleration(t)
        F = (self.g * math.sin(y[0]) + self.k * r_ddot) / r
        return (-math.copysign(math.sqrt(abs(F)), F),)

    def jacobian(self, t: float, y) -> list[list[float]]:
        """d(theta')/d(theta) = -g cos(theta) / (2 r* sqrt(|F|)), capped at -_JACOBIAN_CAP.

        LSODA's own finite-difference Jacobian is useless where F changes sign and stalls
        its Newton iteration there at tight tolerances; the analytic one keeps it moving.
        """
        r, r_ddot = self.spline.position_and_acceleration(t)
        root = math.sqrt(abs((self.g * math.sin(y[0]) + self.k * r_ddot) / r))
        slope = self.g * math.cos(y[0]) / r
        return [[-slope / (2.0 * max(root, slope / (2.0 * _JACOBIAN_CAP)))]]


def _release(theta_f: float, t_f: float, k: float, rtol: float, atol: float):
    """theta(t) for t >= t_f where theta' = -sign(theta) sqrt(k |sin(theta)|).

    Returns (evaluate(t) for t_f <= t < settle, settle_time, nfev).
    """
    u_f = math.sqrt(abs(theta_f))
    sign = math.copysign(1.0, theta_f)
    half_root_k = 0.5 * math.sqrt(k)
    if u_f == 0.0:
        return (lambda t: np.zeros_like(t)), t_f, 0
    if abs(theta_f) < _SMALL_RELEASE:  # sin(u^2)/u^2 = 1 to 1e-13: u' = -sqrt(k)/2
        settle = t_f + u_f / half_root_k
        return (lambda t: sign * (u_f - half_root_k * (t - t_f)) ** 2), settle, 0

    def u_rate(t, y):
        s = y[0] * y[0]
        ratio = math.sin(s) / s if s > 1e-4 else 1.0 - s * s / 6.0
        return (-half_root_k * math.sqrt(max(ratio, 0.0)),)

    def hits_zero(t, y):
        return y[0]

    hits_zero.terminal = True
    hits_zero.direction = -1.0
    horizon = t_f + 4.0 * u_f / half_root_k + 1.0
    sol = solve_ivp(
        u_rate,
        (t_f, horizon),
        [u_f],
        method="DOP853",
        rtol=rtol,
        atol=atol * 1e-3,
        events=hits_zero,
        dense_output=True,
    )
    settle = float(sol.t_events[0][0]) if sol.status == 1 else float(sol.t[-1])
    return (lambda t: sign * np.maximum(sol.sol(t)[0], 0.0) ** 2), settle, int(sol.nfev)


def _integrate(plant, spline, t_s, t_e, theta_s, rtol, atol):
    """LSODA on eq. (4) over [t_s, t_e]: (dense solution, theta(t_e), RHS evaluations)."""

    def vertical(t, y):  # cos(theta) > 0 keeps the right-hand side decreasing in theta
        return math.cos(y[0]) - 1e-3

    vertical.terminal = True
    rhs = _Rhs(plant, spline)
    with warnings.catch_warnings():  # a failure is reported below, as an exception
        warnings.simplefilter("ignore")
        sol = solve_ivp(
            rhs,
            (t_s, t_e),
            [theta_s],
            method="LSODA",
            rtol=rtol,
            atol=atol,
            jac=rhs.jacobian,
            events=vertical,
            dense_output=True,
        )
    if sol.status == 1:
        raise InfeasibleManeuverError(
            f"eq. (4) drives the beam angle to +-pi/2 (a vertical beam) at t = {sol.t[-1]:.4g} s, "
            "where the planning breaks down; slow the maneuver down "
            f"(t_f - t_i = {spline.maneuver.duration:g} s now)"
        )
    if sol.status != 0:
        raise SimulationError(
            f"the integration of eq. (4) failed at t = {sol.t[-1]:.4g} s ({sol.message}); "
            "check that the plant and maneuver magnitudes are physically sensible"
        )
    return sol.sol, float(sol.y[0, -1]), rhs.calls


def solve_exact_angle(
    plant: PlantParameters,
    maneuver: Maneuver,
    t,
    *,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
) -> ExactAngle:
    """Solve eq. (4) for theta*(t), with theta* = 0 for t <= t_i (see the module docstring).

    Parameters
    ----------
    plant : PlantParameters
    maneuver : Maneuver
        r_init and r_final must be non-zero and of the same sign (eq. (4) divides by r*),
        and the maneuver must be feasible for eq. (6).
    t : array_like
        Sorted, finite output times [s]; any range (before t_i and after t_f too).
    rtol : float
        Relative tolerance of the time stepper (0 < rtol < 1).
    atol : float
        Absolute tolerance [rad] of the stepper and error budget of each slow-manifold
        window (> 0).

    Returns
    -------
    ExactAngle
        theta* [rad] and theta*' [rad/s] at ``t``, with solver diagnostics.

    Raises
    ------
    InfeasibleManeuverError
        If r*(t) reaches 0, if eq. (6) is infeasible, or if the beam would pass vertical.
    ParameterError
        If ``t`` or the tolerances are invalid.
    """
    times = _check_times(t)
    for name, value in (("rtol", rtol), ("atol", atol)):
        if not (isinstance(value, float | int) and math.isfinite(value) and 0.0 < value < 1.0):
            raise ParameterError(f"{name} must be a number in (0, 1), got {value!r}")
    _check_maneuver(plant, maneuver)

    mirror = -1.0 if maneuver.r_init < 0.0 else 1.0
    mv = (
        maneuver
        if mirror > 0
        else maneuver.replace(r_init=-maneuver.r_init, r_final=-maneuver.r_final)
    )
    if mv.distance == 0.0:  # r* constant: the equilibrium theta* = 0 throughout
        return ExactAngle(times, np.zeros_like(times), np.zeros_like(times), mv.t_i, 0, (), 0.0)

    spline = _Spline(mv, _MANIFOLD_ITERATIONS + 3)
    t_i, t_f = mv.t_i, mv.t_f
    tau_start, bound_start = _window(plant, spline, True, atol)
    tau_end, bound_end = _window(plant, spline, False, atol)
    t_s = t_i + tau_start

    def manifold(tt):  # in chunks, to bound the memory of the vectorized series
        parts = [
            _slow_manifold(plant, spline, tt[j : j + 4096])[0] for j in range(0, tt.size, 4096)
        ]
        return np.concatenate(parts)

    # Step eq. (4) from the end of the first window until the slow-manifold series of the
    # last window takes over: at t_f - tau_end, or later if the solution is not yet on the
    # manifold there (e.g. psi'' jumps at t_i, so theta* must first catch up with it).
    theta_now = float(manifold(np.array([t_s]))[0]) if tau_start else 0.0
    t_now, t_next, calls, chunks = t_s, max(t_f - tau_end, t_s), 0, []
    while True:
        if t_next > t_now:
            solution, theta_now, n = _integrate(plant, spline, t_now, t_next, theta_now, rtol, atol)
            chunks.append((t_now, t_next, solution))
            t_now, calls = t_next, calls + n
        if t_now >= t_f:
            mismatch = 0.0
            break
        mismatch = abs(theta_now - float(manifold(np.array([t_now]))[0]))
        if mismatch <= 100.0 * (atol + rtol * abs(theta_now)):
            break
        remaining = t_f - t_now
        t_next = t_now + 0.5 * remaining if remaining > 1e-3 * mv.duration else t_f
    t_e, theta_f = t_now, theta_now
    segments = [("manifold", t_i, t_s)] if t_s > t_i else []
    if chunks:
        segments.append(("lsoda", t_s, t_e))
        error_bound = bound_start
    else:  # the two windows meet
        error_bound = bound_start + bound_end
    if t_f > t_e:
        theta_f = float(manifold(np.array([t_f]))[0])
        error_bound = max(error_bound, mismatch + bound_end)
        segments.append(("manifold", t_e, t_f))
    release, settle, release_calls = _release(theta_f, t_f, plant.g / mv.r_final, rtol, atol)
    if settle > t_f:
        segments.append(("release", t_f, settle))

    theta = np.zeros_like(times)
    first = (times > t_i) & (times <= t_s)
    last = (times >= t_e) & (times <= t_f) & ~first
    pieces = [(first, manifold)]
    pieces += [((times > a) & (times <= b) & ~last, lambda tt, f=f: f(tt)[0]) for a, b, f in chunks]
    pieces += [
        (last, manifold if t_f > t_e else (lambda tt: np.full_like(tt, theta_f))),
        ((times > t_f) & (times < settle), release),
    ]
    for mask, evaluate in pieces:
        if np.any(mask):
            theta[mask] = evaluate(times[mask])
    theta_dot = _rate(plant, spline, times, theta)
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(theta_dot))):
        raise SimulationError(
            "the exact angle planning of eq. (4) produced non-finite values for this plant "
            "and maneuver; check that their magnitudes are physically sensible"
        )
    return ExactAngle(
        t=times,
        theta=mirror * theta,
        theta_dot=mirror * theta_dot,
        settle_time=float(settle),
        nfev=calls + release_calls,
        segments=tuple(segments),
        manifold_error_bound=error_bound,
    )


def exact_angle(
    plant: PlantParameters,
    maneuver: Maneuver,
    t,
    *,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
) -> np.ndarray:
    """theta*(t) of eq. (4) [rad] at the sorted times ``t`` [s]; see :func:`solve_exact_angle`.

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    maneuver : Maneuver
        The rest-to-rest maneuver of eq. (5).
    t : array_like
        Sorted times [s].
    rtol, atol : float, optional
        Tolerances of the ODE solver of eq. (4) (relative, and absolute [rad]).

    Returns
    -------
    ndarray
        theta*(t) [rad], the shape of ``t``.

    Examples
    --------
    The paper's maneuver: the beam stays level before t_i = 2 s and after t_f = 5.5 s and
    tilts by at most about 0.065 rad in between.

    >>> import numpy as np
    >>> from bbtool.base.parameters import Maneuver, PlantParameters
    >>> theta = exact_angle(PlantParameters(), Maneuver(), np.linspace(0, 8, 161))
    >>> float(theta[0]), float(np.round(np.abs(theta).max(), 3)), bool(abs(theta[-1]) < 1e-6)
    (0.0, 0.065, True)
    """
    return solve_exact_angle(plant, maneuver, t, rtol=rtol, atol=atol).theta
