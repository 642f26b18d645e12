"""When a closed-loop run has diverged: the ball left the beam, the beam stood vertical, or
the state stopped being a number.

The model of eq. (1)-(2) describes a ball rolling on a beam of half-length L (the beam
extends from -L to L about the pivot, ``PlantParameters.beam_length``,
default :data:`DEFAULT_BEAM_LENGTH` = 1 m).  A run has *diverged* at the first time t at
which

* |r(t)| >= L: the ball has left the beam (eq. (1)-(2) no longer apply), or
* |theta(t)| >= pi/2: the beam is vertical and the model meaningless, or
* the state is not finite (or the integrator's step size collapses).

:class:`DivergenceCriterion` holds the two limits and is the one place where the criterion
and its messages live: the single runs of :func:`bbtool.loops.diagram.simulate` (a terminal
``solve_ivp`` event, :class:`DivergenceEvent`) and the batch runs of
:func:`bbtool.sim.batch.simulate_batch` (a root search on the dense output of each step) both
evaluate :meth:`DivergenceCriterion.margin` and word the outcome with
:meth:`DivergenceCriterion.cause` and :func:`divergence_sentence`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..base.errors import ParameterError
from ..base.parameters import PlantParameters
from ..design.loop import beam_length_of

__all__ = [
    "DEFAULT_BEAM_LENGTH",
    "THETA_LIMIT",
    "NON_FINITE",
    "STEP_COLLAPSE",
    "DivergenceCriterion",
    "DivergenceEvent",
    "criterion_of",
    "divergence_sentence",
    "polynomial_exits",
    "first_exit",
    "first_exit_of_rows",
    "polynomial_peak",
]

#: Default half-length of the beam [m], the default plant's
#: (:attr:`bbtool.base.parameters.PlantParameters.beam_length`): it holds every scenario of
#: the paper (whose printed L = 0.5 m contradicts its own r_init = 0.8 m).
DEFAULT_BEAM_LENGTH: float = PlantParameters.beam_length

#: Largest beam angle [rad] before a run counts as diverged (the beam is vertical).
THETA_LIMIT = math.pi / 2

#: Cause of a divergence whose state became NaN or infinite.
NON_FINITE = "the state became non-finite"

#: Cause of a batch member whose step size collapsed (see :mod:`bbtool.sim.batch`).
STEP_COLLAPSE = "the step size collapsed below the spacing of floating-point times"


def divergence_sentence(t: float, cause: str) -> str:
    """``"diverged at t = <time> s: <cause>"``, the sentence of ``resp.divergence``.

    Parameters
    ----------
    t : float
        Divergence time [s].
    cause : str
        The limit reached, as :meth:`DivergenceCriterion.cause` phrases it.

    Returns
    -------
    str
        The sentence, the time to four decimals.
    """
    return f"diverged at t = {t:.4g} s: {cause}"


@dataclass(frozen=True)
class DivergenceCriterion:
    """The limits of a meaningful run.

    Parameters
    ----------
    beam_length : float
        Half-length L of the beam [m] (> 0): |r| >= L is a ball off the beam.
    theta_limit : float
        |theta| >= theta_limit [rad] is a divergence (0 < theta_limit <= pi/2; default pi/2).
    """

    beam_length: float = DEFAULT_BEAM_LENGTH
    theta_limit: float = THETA_LIMIT

    def __post_init__(self) -> None:
        for name, upper in (("beam_length", math.inf), ("theta_limit", THETA_LIMIT)):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ParameterError(f"{name} must be a positive number, got {value!r}") from None
            if not (0.0 < value <= upper) or math.isnan(value) or math.isinf(value):
                bound = "finite" if upper == math.inf else f"at most {upper:.4g}"
                raise ParameterError(
                    f"{name} must be a positive {bound} number, got {getattr(self, name)!r}"
                )
            object.__setattr__(self, name, value)

    def margin(self, x):
        """Distance to the nearest limit, min(L - |r|, theta_limit - |theta|) [m or rad].

        ``x`` holds (r, r_dot, theta, theta_dot, ...) along axis 0 (one state, or one
        column per batch member).  Positive inside, 0 on a limit, negative beyond; a
        non-finite r or theta gives NaN (test with ``not margin > 0``).  Continuous in
        the state, so a root finder can locate the crossing.

        Parameters
        ----------
        x : array_like
            States along axis 0: r [m] first, theta [rad] third.

        Returns
        -------
        float or ndarray
            The margin [m or rad], one per column of ``x``.
        """
        x = np.asarray(x, dtype=float)
        with np.errstate(invalid="ignore"):
            return np.minimum(self.beam_length - np.abs(x[0]), self.theta_limit - np.abs(x[2]))

    def margin_into(self, x: np.ndarray, out: np.ndarray, tmp: np.ndarray) -> np.ndarray:
        """:meth:`margin` of a batch of states ``x`` (n, M), written into ``out`` (M,)
        (``tmp`` (M,) is scratch): the same values, without allocating.

        Parameters
        ----------
        x : ndarray, shape (n, M)
            States, r [m] in row 0 and theta [rad] in row 2.
        out, tmp : ndarray, shape (M,)
            The result and scratch space.

        Returns
        -------
        ndarray
            ``out``.
        """
        with np.errstate(invalid="ignore"):
            np.abs(x[0], out=out)
            np.subtract(self.beam_length, out, out=out)
            np.abs(x[2], out=tmp)
            np.subtract(self.theta_limit, tmp, out=tmp)
            return np.minimum(out, tmp, out=out)

    def inside(self, x) -> bool | np.ndarray:
        """True where ``x`` is a meaningful state: finite and strictly within both limits.

        Parameters
        ----------
        x : array_like
            States along axis 0: r [m] first, theta [rad] third.

        Returns
        -------
        bool or ndarray of bool
            One per column of ``x``.
        """
        x = np.asarray(x, dtype=float)
        finite = np.all(np.isfinite(x), axis=0)
        with np.errstate(invalid="ignore"):
            return finite & (self.margin(x) > 0)

    def cause(self, x) -> str:
        """Why the state ``x`` (shape (n,)) is not :meth:`inside`, as a phrase (for a state
        on a limit, within rounding: the limit it is nearer to).

        Parameters
        ----------
        x : array_like, shape (n,)
            A state outside, r [m] first, theta [rad] third.

        Returns
        -------
        str
            E.g. ``"|r| reached the beam-end limit 1 m (the ball left the beam)"``.
        """
        x = np.asarray(x, dtype=float)
        if not np.all(np.isfinite(x)):
            return NON_FINITE
        to_end = 1.0 - abs(x[0]) / self.beam_length  # (relative: on a limit, the nearer)
        to_limit = 1.0 - abs(x[2]) / self.theta_limit
        if to_end <= 0 or (to_limit > 0 and to_end <= to_limit):
            return f"|r| reached the beam-end limit {self.beam_length:g} m (the ball left the beam)"
        return f"|theta| reached {self.theta_limit:.4g} rad"

    def as_dict(self) -> dict[str, float]:
        """The criterion as JSON reports it.

        Returns
        -------
        dict
            ``beam_length`` [m] and ``theta_limit`` [rad].
        """
        return {"beam_length": self.beam_length, "theta_limit": self.theta_limit}


def criterion_of(loop, beam_length: float | None = None,
                 theta_limit: float = THETA_LIMIT) -> DivergenceCriterion:  # fmt: skip
    """The criterion of a run of ``loop``: the beam half-length ``beam_length`` [m] if
    given, else the one the loop carries (``loop.beam_length``, the plant's of the loops of
    :mod:`bbtool.loops`), else :data:`DEFAULT_BEAM_LENGTH`; ``theta_limit`` [rad].

    Parameters
    ----------
    loop : InterconnectedSystem
        The loop simulated.
    beam_length : float, optional
        Half-length L of the beam [m].
    theta_limit : float
        Limit of |theta| [rad].

    Returns
    -------
    DivergenceCriterion
        The limits of the run.
    """
    return DivergenceCriterion(beam_length_of(loop, beam_length), theta_limit)


class DivergenceEvent:
    """Terminal ``solve_ivp`` event of :func:`bbtool.loops.diagram.simulate`: the criterion's
    margin on the loop's state (r and theta are its first and third entries; every entry
    must be finite).

    After the run, ``time`` is the divergence time [s] (None if it did not diverge)
    and ``reason()`` the sentence of ``resp.divergence``.

    Parameters
    ----------
    criterion : DivergenceCriterion
        The limits watched.
    """

    terminal = True
    direction = 0

    def __init__(self, criterion: DivergenceCriterion) -> None:
        self.criterion = criterion
        self.time: float | None = None
        self.cause = ""
        self.exit_time: float | None = None
        #: The loop's state at ``time`` (the dense output there, or the state at the
        #: earliest time the event found outside), None before a divergence.
        self.state: np.ndarray | None = None
        #: The steps of ``watched_solver`` that reach into the settling window
        #: (:func:`bbtool.base.convergence.settling_times`): ``(t_old, t, dense_output)``.
        self.window_steps: list = []

    def exit_at(self, t: float, cause: str, state=None) -> None:
        """The solver's dense output reached a limit first at ``t`` [s] (``cause``; the loop
        ``state`` there), perhaps inside a step whose ends are both inside
        (``watched_solver``): from now on the event is ``t - time``, whose root the
        solver locates.

        Parameters
        ----------
        t : float
            Time of the first exit [s].
        cause : str
            The limit reached (:meth:`DivergenceCriterion.cause`).
        state : array_like, optional
            The loop's state at ``t``.
        """
        if self.exit_time is None:
            self.exit_time, self.time, self.cause = float(t), float(t), cause
            self.state = None if state is None else np.array(state, dtype=float)

    def __call__(self, t, x) -> float:
        if self.exit_time is not None:
            return self.exit_time - float(t)
        if isinstance(x, np.ndarray) and x.ndim == 1:  # the solver's state: plain floats
            values = x.tolist()  # (the criterion's margin and inside, without small arrays)
            if all(map(math.isfinite, values)):
                margin = min(
                    self.criterion.beam_length - abs(values[0]),
                    self.criterion.theta_limit - abs(values[2]),
                )
                if margin > 0:
                    return margin
        state = np.asarray(x, dtype=float)
        if self.criterion.inside(state):
            return float(self.criterion.margin(state))
        # the earliest time at which the event fires is the divergence time (the solver
        # only evaluates beyond the crossing during its last step and root search)
        if self.time is None or t < self.time:
            self.time, self.cause = float(t), self.criterion.cause(state)
            self.state = np.array(state, dtype=float)
        return -1.0

    def reason(self) -> str | None:
        """The sentence of ``resp.divergence``.

        Returns
        -------
        str or None
            :func:`divergence_sentence` of the divergence, or None before one.
        """
        if self.time is None:
            return None
        return divergence_sentence(self.time, self.cause)


def polynomial_exits(coefficients: np.ndarray, limit: float) -> np.ndarray:
    """Which polynomials reach |p| >= ``limit`` somewhere on [0, 1].

    ``coefficients`` (d + 1, M): p(x) = sum_k coefficients[k] x^k, one polynomial per
    column (a row of a step's dense output in the step's fraction x); ``limit`` a float
    or one per column.  True where
    max |p(x)| over 0 <= x <= 1 is at least ``limit``: the maximum is taken at the ends and
    at the real roots of p' in (0, 1), so a trajectory that leaves the band and comes
    back within one step is found as well as one that ends outside it.  Columns whose
    bound |c_0| + sum |c_k| stays below ``limit`` are decided without roots.

    Parameters
    ----------
    coefficients : ndarray, shape (d + 1, M)
        Coefficients, lowest degree first, one polynomial per column.
    limit : float or ndarray, shape (M,)
        The band's half-width, in the polynomials' units.

    Returns
    -------
    ndarray of bool, shape (M,)
        True for the polynomials that reach the limit on [0, 1].
    """
    c = np.asarray(coefficients, dtype=float)
    limits = np.broadcast_to(np.asarray(limit, dtype=float), c.shape[1:])
    with np.errstate(invalid="ignore", over="ignore"):
        bound = np.abs(c).sum(axis=0)
        out = ~(bound < limits)  # (NaN: not a number, outside)
        for j in np.flatnonzero(out & np.isfinite(bound)):
            out[j] = polynomial_peak(c[:, j]) >= limits[j]
    return out


def first_exit(coefficients: np.ndarray, limit: float) -> float:
    """The first x in [0, 1] at which |p(x)| reaches ``limit`` for one polynomial
    (``coefficients`` (d + 1,), as :func:`polynomial_exits`), or NaN if none: the first
    critical point or end where |p| >= limit, bracketed by the one before it (|p| is
    monotone in between).

    Parameters
    ----------
    coefficients : ndarray, shape (d + 1,)
        Coefficients, lowest degree first.
    limit : float
        The band's half-width, in the polynomial's units.

    Returns
    -------
    float
        The fraction x in [0, 1], or NaN.
    """
    c = np.asarray(coefficients, dtype=float)
    points = _critical_points(c)
    values = np.abs(np.polynomial.polynomial.polyval(points, c))
    beyond = np.flatnonzero(values >= limit)
    if not beyond.size:
        return math.nan
    k = int(beyond[0])
    if k == 0:
        return 0.0
    from scipy.optimize import brentq

    def g(x: float) -> float:
        return limit - abs(float(np.polynomial.polynomial.polyval(x, c)))

    return brentq(g, float(points[k - 1]), float(points[k]), xtol=4 * _EPS, rtol=4 * _EPS)


def first_exit_of_rows(coefficients: np.ndarray, limits) -> tuple[float, int]:
    """The first fraction x in [0, 1] at which any column of ``coefficients`` (d + 1, K)
    (one polynomial per column, as :func:`polynomial_exits`; for a step: rows r and theta)
    reaches its limit in ``limits`` (K,), and that column: (NaN, -1) if none does, or if
    the coefficients are not numbers.

    Parameters
    ----------
    coefficients : ndarray, shape (d + 1, K)
        Coefficients, lowest degree first, one polynomial per column.
    limits : array_like, shape (K,)
        Each column's band half-width, in its units.

    Returns
    -------
    tuple of (float, int)
        The fraction x in [0, 1] and the column, or (NaN, -1).
    """
    c = np.asarray(coefficients, dtype=float)
    best, which = math.nan, -1
    if not np.isfinite(c).all():
        return best, which
    for j, limit in enumerate(limits):
        if np.abs(c[:, j]).sum() < limit:  # (cannot reach it: no roots needed)
            continue
        x = first_exit(c[:, j], limit)
        if not math.isnan(x) and (which < 0 or x < best):
            best, which = x, j
    return best, which


_EPS = float(np.finfo(float).eps)


def _critical_points(c: np.ndarray) -> np.ndarray:
    """0, the real roots of p' in (0, 1) in increasing order, and 1 (for a double root
    computed as a complex pair, its real part: an extra point is harmless)."""
    derivative = [k * float(c[k]) for k in range(1, len(c))]
    while derivative and derivative[-1] == 0.0:
        derivative.pop()
    if len(derivative) <= 1:
        roots = []
    elif len(derivative) == 2:
        roots = [-derivative[0] / derivative[1]]
    elif len(derivative) == 3:  # a quadratic: its real roots, or its vertex
        a0, a1, a2 = derivative
        vertex = -a1 / (2.0 * a2)
        discriminant = a1 * a1 - 4.0 * a2 * a0
        if discriminant > 0.0:
            half = math.sqrt(discriminant) / (2.0 * abs(a2))
            roots = [vertex - half, vertex + half, vertex]
        else:
            roots = [vertex]
    elif len(derivative) == 4:  # a cubic: one root at most between the roots of p''
        roots = _cubic_roots_in_unit_interval(derivative)
    else:
        found = np.roots(derivative[::-1])
        scale = max(1.0, float(np.abs(found).max()))
        roots = found[np.abs(found.imag) <= 1e-6 * scale].real.tolist()
    inner = sorted(x for x in roots if 0.0 < x < 1.0)
    return np.array([0.0, *inner, 1.0])


def _cubic_roots_in_unit_interval(d: list) -> list:
    """The real roots in (0, 1) of d[0] + d[1] x + d[2] x^2 + d[3] x^3: between
    consecutive roots of its derivative the cubic is monotone, so each piece of (0, 1) holds
    at most one root, found by bracketing (plus the split points: harmless extras)."""
    from scipy.optimize import brentq

    a, b, c = d[1], 2.0 * d[2], 3.0 * d[3]  # the derivative a + b x + c x^2
    splits = [-b / (2.0 * c)]
    discriminant = b * b - 4.0 * a * c
    if discriminant > 0.0:
        half = math.sqrt(discriminant) / (2.0 * abs(c))
        splits += [splits[0] - half, splits[0] + half]
    points = [0.0, *sorted(x for x in splits if 0.0 < x < 1.0), 1.0]

    def cubic(x: float) -> float:
        return d[0] + x * (d[1] + x * (d[2] + x * d[3]))

    roots = points[1:-1]
    values = [cubic(x) for x in points]
    ends = list(zip(points, values, strict=True))
    for (x0, v0), (x1, v1) in zip(ends[:-1], ends[1:], strict=True):
        if v0 == 0.0:
            roots.append(x0)
        elif v0 * v1 < 0.0:
            roots.append(brentq(cubic, x0, x1, xtol=4 * _EPS, rtol=4 * _EPS))
    return roots


def polynomial_peak(c: np.ndarray) -> float:
    """max |p(x)| over [0, 1] of one polynomial (coefficients (d + 1,), as
    :func:`polynomial_exits`).

    Parameters
    ----------
    c : ndarray, shape (d + 1,)
        Coefficients, lowest degree first.

    Returns
    -------
    float
        The peak of |p| on [0, 1], in the polynomial's units.
    """
    return float(np.abs(np.polynomial.polynomial.polyval(_critical_points(c), c)).max())


#: Degree up to which ``watched_solver`` recovers the dense output of one step of
#: the solvers other than RK45, RK23 and Radau (DOP853: 7, BDF: at most 5, LSODA: at
#: most 12) from as many Chebyshev points plus one.
_FIT_DEGREE = 12


def watched_solver(method: str, event: DivergenceEvent):
    """The ``scipy.integrate`` solver ``method`` (its name), checking every step's dense
    output for an exit from the limits of ``event``'s criterion.

    ``solve_ivp`` evaluates an event at the ends of the steps only, so a run that leaves
    the beam and comes back within one step would pass.  After each step this solver
    finds the first time its dense output reaches |r| = L or |theta| = theta_limit
    (:func:`polynomial_exits`, :func:`first_exit`; the polynomial in the step's fraction
    is read off RK45's, RK23's and Radau's coefficients, or fitted exactly through
    :data:`_FIT_DEGREE` + 1 points for the others) and tells ``event``
    (:meth:`DivergenceEvent.exit_at`), which then ends the run there.  The steps that
    reach into the settling window are kept in ``event.window_steps`` (for the verdict
    between samples, :func:`bbtool.sim.window.window_peaks`).
    """
    import scipy.integrate

    from ..base.convergence import settling_times

    base = getattr(scipy.integrate, method)
    criterion = event.criterion
    limits = np.array([criterion.beam_length, criterion.theta_limit])

    class Watched(base):
        _cached = None

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self._window_start = settling_times(self.t, self.t_bound)[0]

        def dense_output(self):
            key = (self.t_old, self.t)
            if self._cached is None or self._cached[0] != key:
                self._cached = (key, super().dense_output())
            return self._cached[1]

        def step(self):
            message = super().step()
            if self.status != "failed" and event.exit_time is None and self.t_old != self.t:
                self._check_step()
                if self.t > self._window_start and event.exit_time is None:
                    event.window_steps.append((self.t_old, self.t, self.dense_output()))
            return message

        def _check_step(self) -> None:
            c = _step_polynomials(self.dense_output(), self.t_old, self.t)
            r_bound, theta_bound = (sum(map(abs, column)) for column in c.T.tolist())
            if r_bound < limits[0] and theta_bound < limits[1]:  # (the usual step: cheap)
                return
            x, j = first_exit_of_rows(c, limits)
            if j < 0:  # (none; a state beyond numbers is the event's own test)
                return
            on_limit = np.zeros(4)
            on_limit[2 * j] = limits[j]  # (r = L, or theta = theta_limit: the cause's phrase)
            t_exit = self.t_old + x * (self.t - self.t_old)
            event.exit_at(t_exit, criterion.cause(on_limit), self.dense_output()(t_exit))

    Watched.__name__ = Watched.__qualname__ = f"Watched{base.__name__}"
    return Watched


def _step_polynomials(dense, t_old: float, t: float) -> np.ndarray:
    """Rows r and theta of one step's dense output as polynomials in the step's fraction
    x = (t' - t_old) / (t - t_old): coefficients (d + 1, 2)."""
    h = t - t_old
    kind = type(dense).__name__
    if kind in ("RkDenseOutput", "RadauDenseOutput"):
        # y = y_old + s sum_k Q_k x^(k+1), s = h (RK) or 1 (Radau)
        rows = dense.Q[0:3:2]
        c = np.empty((rows.shape[1] + 1, 2))
        c[0] = dense.y_old[0:3:2]
        np.multiply(rows.T, h if kind == "RkDenseOutput" else 1.0, out=c[1:])
        return c
    nodes = 0.5 - 0.5 * np.cos(np.pi * np.arange(_FIT_DEGREE + 1) / _FIT_DEGREE)
    values = np.asarray(dense(t_old + nodes * h))[[0, 2]]
    return np.polynomial.polynomial.polyfit(nodes, values.T, _FIT_DEGREE)
