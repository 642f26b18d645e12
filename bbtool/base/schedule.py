"""Verified tables of time-varying signals, and the singularity check of gain designs.

Every time-varying quantity of the controller (the nominal x*(t), tau*(t), the gains
k(t) and H(t)) follows the ball reference (:mod:`bbtool.paper.references`): constant where the
reference rests (for the paper's maneuver, outside [t_i, t_f]), periodic where it is
periodic, and smooth in between.  A simulation
evaluates them thousands of times at scalar t; evaluating the exact formulas there is
needlessly slow.  :class:`Schedule` tabulates such a function once as a piecewise
polynomial (Chebyshev interpolation on each piece, stored in local monomial form) and
*verifies* the table against the exact formula between the interpolation nodes: the
relative error is below ``rtol`` (default 1e-11 of each component's range, about ten
times the rounding noise of the exact formulas) or the construction refines until it is.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from functools import lru_cache

import numpy as np
from numpy.polynomial import chebyshev

from .errors import SingularDesignError
from .parameters import Maneuver

__all__ = ["Schedule", "check_nonsingular", "tabulation_window"]


def tabulation_window(window) -> tuple[tuple[float, ...], bool, bool, float | None]:
    """(edges, rest_before, rest_after, period) of a Maneuver or a reference [s].

    A :class:`~bbtool.base.parameters.Maneuver` rests outside [t_i, t_f]: edges (t_i, t_f).
    A reference of :mod:`bbtool.paper.references` moves during [t_i, t_f], with ``breakpoints``
    where its higher derivatives jump (e.g. the waypoint times); it rests before t_i if
    ``rest_before``, after t_f if ``rest_after``, and is otherwise periodic after t_f with
    ``period`` (one more edge at t_f + period, and the breakpoints before it), or defined
    on [t_i, t_f] only.  The table
    is smooth between consecutive edges.

    Parameters
    ----------
    window : Maneuver or reference
        A :class:`~bbtool.base.parameters.Maneuver` or a reference of
        :mod:`bbtool.paper.references`.

    Returns
    -------
    edges : tuple of float
        The times [s] between which the table is smooth.
    rest_before, rest_after : bool
        Whether the reference rests before the first and after the last edge.
    period : float or None
        The period [s] after t_f of a periodic reference, else None.
    """
    rest_before = bool(getattr(window, "rest_before", True))
    rest_after = bool(getattr(window, "rest_after", True))
    period = None if rest_after else getattr(window, "period", None)
    t_i, t_f = float(window.t_i), float(window.t_f)
    inner = [float(b) for b in getattr(window, "breakpoints", ()) if t_i < b < t_f]
    edges = [t_i, *sorted(set(inner)), t_f]
    if period:
        later = [float(b) for b in getattr(window, "breakpoints", ())
                 if t_f < b < t_f + float(period)]
        edges += [*sorted(set(later)), t_f + float(period)]
    return tuple(edges), rest_before, rest_after, (float(period) if period else None)


class Schedule:
    """A vector function of time, tabulated piecewise between edges, following its reference.

    Between consecutive edges (for the paper's maneuver: t_i and t_f) the table has
    uniform pieces.  Outside the table it is constant where the reference rests
    (``before``/``after``), periodic after the last edge (``period``), or, where the
    reference is undefined, continued by the end piece.  Use :meth:`build`; call the
    result with a float t to get a (m,) array, or use :meth:`values` on an array of times.

    Parameters
    ----------
    edges : tuple of float
        Times [s] between which the table is smooth (see :func:`tabulation_window`).
    pieces : tuple of int
        Number of uniform pieces between each pair of consecutive edges.
    before, after : ndarray or None
        The constant values, shape (m,), before the first and after the last edge where the
        reference rests, else None.
    coefficients : ndarray
        The polynomial coefficients of every piece, one row per piece.
    max_error : float
        The tabulation's largest error between interpolation nodes, relative to the range
        of each component.
    period : float, optional
        The period [s] after the last edge of a periodic reference.
    """

    def __init__(
        self, edges, pieces, before, after, coefficients, max_error, *, period=None
    ) -> None:
        self.edges = np.asarray(edges, dtype=float)
        self.t_i, self.t_f = float(self.edges[0]), float(self.edges[-1])
        self.before = None if before is None else np.asarray(before, dtype=float)
        self.after = None if after is None else np.asarray(after, dtype=float)
        self.period = None if period is None else float(period)
        self.coefficients = np.ascontiguousarray(coefficients, dtype=float)  # (P, D+1, m)
        self.pieces, degree_plus_one, self.size = self.coefficients.shape
        self._segment_pieces = np.asarray(pieces, dtype=int)
        self._offsets = np.concatenate([[0], np.cumsum(self._segment_pieces)[:-1]])
        self._first_piece = self._offsets.tolist()  # of each segment, for a float t
        self._pieces = list(self.coefficients)  # (D+1, m) views: cheaper to pick than slices
        self._scales = self._segment_pieces / np.diff(self.edges)
        self._inner_edges = [float(e) for e in self.edges[1:-1]]
        self._powers = np.arange(degree_plus_one, dtype=float)
        self._scale = float(self._scales[0])
        self.max_error = max_error
        for constant in (self.before, self.after):
            if constant is not None:
                constant.setflags(write=False)
        self._last_t, self._last_value = None, None
        self._at_t, self._at_list = None, None

    def _wrap(self, t):
        """Map times after the table's end into its last period (periodic references)."""
        start = self.t_f - self.period
        return np.where(t > self.t_f, start + np.mod(t - start, self.period), t)

    @classmethod
    def build(
        cls,
        f: Callable[[np.ndarray], np.ndarray],
        maneuver: Maneuver,
        *,
        degree: int = 12,
        pieces: int = 16,
        rtol: float | None = None,
        max_pieces: int = 4096,
    ) -> Schedule:
        """Tabulate ``f`` (vectorized: times (N,) -> values (N, m)) over its reference.

        ``maneuver`` is a :class:`~bbtool.base.parameters.Maneuver` or a reference of
        :mod:`bbtool.paper.references` (see :func:`tabulation_window`).  Each interval between
        edges gets ``pieces`` pieces, doubled until the error between the interpolation
        nodes is below ``rtol`` of each component's range (or ``max_pieces`` is reached).

        Parameters
        ----------
        f : callable
            The function, vectorized: times (N,) [s] -> values (N, m).
        maneuver : Maneuver or reference
            What ``f`` follows (see :func:`tabulation_window`).
        degree : int, optional
            Polynomial degree of each piece.
        pieces : int, optional
            Initial number of pieces per interval between edges.
        rtol : float, optional
            Accepted error, relative to each component's range (None: the default of the
            module).
        max_pieces : int, optional
            Upper bound on the pieces per interval.

        Returns
        -------
        Schedule
            The table.
        """
        if rtol is None:  # a reference may say how accurate its signals are (table_rtol)
            rtol = float(getattr(maneuver, "table_rtol", 1e-11))
        edges, rest_before, rest_after, period = tabulation_window(maneuver)
        before = np.asarray(f(np.array([edges[0] - 1.0])))[0] if rest_before else None
        after = np.asarray(f(np.array([edges[-1] + 1.0])))[0] if rest_after else None
        nodes = np.cos(np.pi * (np.arange(degree + 1) + 0.5) / (degree + 1))  # in (-1, 1)
        checks = np.cos(np.pi * np.arange(degree + 2) / (degree + 1))  # between the nodes
        # ... and just inside the ends: at an edge the signal may jump (the harmonic
        # reference's envelope is C^5 at t_f only, so the LTV gains, which need ~10
        # derivatives of r*, jump there), and the reference evaluates an edge from one
        # side only; checking a segment against the other side's limit never converges
        checks[0], checks[-1] = 1.0 - 1e-9, -1.0 + 1e-9
        conversion = _chebyshev_to_unit_monomials(degree)
        powers = (0.5 * (checks + 1.0))[:, None] ** np.arange(degree + 1)
        survey = np.asarray(f(np.linspace(edges[0], edges[-1], 64 * len(edges) + 1)))
        scale = np.abs(survey).max(axis=0)
        for constant in (before, after):
            if constant is not None:
                scale = np.maximum(scale, np.abs(constant))
        scale = np.maximum(scale, 1e-300)

        def segment(a: float, b: float, count: int):
            h = (b - a) / count
            left = a + h * np.arange(count)
            t_nodes = (left[:, None] + 0.5 * h * (nodes[None, :] + 1.0)).ravel()
            values = np.asarray(f(t_nodes)).reshape(count, degree + 1, -1)
            cheb = np.stack([chebyshev.chebfit(nodes, values[p], degree) for p in range(count)])
            local = np.einsum("dk,pkm->pdm", conversion, cheb)
            t_check = (left[:, None] + 0.5 * h * (checks[None, :] + 1.0)).ravel()
            exact = np.asarray(f(t_check)).reshape(count, degree + 2, -1)
            approx = np.einsum("kd,pdm->pkm", powers, local)
            return local, float((np.abs(approx - exact) / np.maximum(scale, np.abs(exact).max(
                axis=(0, 1)))).max())

        tables, counts, worst = [], [], 0.0
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            count = pieces
            while True:
                local, error = segment(a, b, count)
                if error <= rtol or count >= max_pieces:
                    break
                count *= 2
            tables.append(local)
            counts.append(count)
            worst = max(worst, error)
        return cls(edges, counts, before, after, np.concatenate(tables), worst, period=period)

    def __call__(self, t: float) -> np.ndarray:
        """Values at a scalar time [same units as the tabulated function] (read-only array).

        The last evaluation is remembered: an interconnected system asks every block for
        its outputs several times at the same t.  An array of times (one per member of a
        batch, shape (B,)) gives shape (m, B), see :meth:`columns`.
        """
        if isinstance(t, np.ndarray) and t.ndim:
            return self.columns(t)
        if t == self._last_t:
            return self._last_value
        value = self._evaluate(t)
        value.setflags(write=False)  # shared by the callers at the same t
        self._last_t, self._last_value = t, value
        return value

    def _evaluate(self, t: float) -> np.ndarray:
        """The table at a float time: the piece's local polynomial, one dot product."""
        if t < self.t_i and self.before is not None:
            return self.before
        if t > self.t_f:
            if self.after is not None:
                return self.after
            if self.period is not None:
                t = float(self._wrap(t))
        if self._inner_edges:
            k = bisect.bisect_right(self._inner_edges, t)
            x = (t - self.edges[k]) * self._scales[k]
            j = min(max(int(x), 0), self._segment_pieces[k] - 1)
            return np.power(x - j, self._powers) @ self._pieces[self._first_piece[k] + j]
        x = (t - self.t_i) * self._scale
        j = int(x)  # the piece, clamped to the table (cheaper than min/max)
        if j < 0:
            j = 0
        elif j >= self.pieces:
            j = self.pieces - 1
        return np.power(x - j, self._powers) @ self._pieces[j]

    def at(self, t):
        """The values at ``t`` as a sequence of ``m`` entries, bit for bit as ``self(t)``.

        A float ``t`` gives a list of floats (for arithmetic on plain floats, much faster than
        on numpy scalars); an array of times of shape (N,) gives an (m, N) array whose column
        n is exactly ``self(t[n])`` (the same power and dot product per time, unlike the
        Horner evaluation of :meth:`columns`): the samples of one run evaluated at once give
        the values the run saw.

        Parameters
        ----------
        t : float or ndarray
            A time or times of shape (N,) [s].

        Returns
        -------
        list of float or ndarray
            The ``m`` values at a float ``t``, or an (m, N) array.
        """
        if isinstance(t, np.ndarray) and t.ndim:
            return self._exact_columns(t)
        if t == self._at_t:
            return self._at_list
        values = self._evaluate(t).tolist()
        self._at_t, self._at_list = t, values
        return values

    def _exact_columns(self, t: np.ndarray) -> np.ndarray:
        """:meth:`_evaluate` at every time of ``t`` (N,) at once: shape (m, N)."""
        t = np.asarray(t, dtype=float)
        wrapped = self._wrap(t) if self.period is not None else t
        if self._inner_edges:
            k = np.searchsorted(self._inner_edges, wrapped, side="right")
            x = (wrapped - self.edges[k]) * self._scales[k]
            last = self._segment_pieces[k] - 1
        else:
            k, x, last = 0, (wrapped - self.t_i) * self._scale, self.pieces - 1
        j = np.clip(np.trunc(x), 0, last).astype(int)  # int() of _evaluate truncates too
        rows = self._offsets[k] + j
        # one (1, D+1) @ (D+1, m) product per time: numpy makes the call of _evaluate each
        powers = (x - j)[:, None] ** self._powers
        out = np.matmul(powers[:, None, :], self.coefficients[rows])[:, 0, :]
        if self.before is not None:
            out[t < self.t_i] = self.before
        if self.after is not None:
            out[t > self.t_f] = self.after
        return out.T

    def columns(self, t: np.ndarray) -> np.ndarray:
        """Values at times ``t`` of shape (B,), as columns: shape (m, B).

        Every segment and the rest, periodic or extrapolated continuation outside the
        table as in :meth:`values`, evaluated by Horner's rule element by element (no
        contraction whose summation order could depend on B), so each column depends on
        its own time only.

        Parameters
        ----------
        t : ndarray
            Times [s], shape (B,).

        Returns
        -------
        ndarray
            The values, shape (m, B).
        """
        t = np.asarray(t, dtype=float)
        wrapped = self._wrap(t) if self.period is not None else t
        k = np.searchsorted(self._inner_edges, wrapped, side="right")
        x = (wrapped - self.edges[k]) * self._scales[k]
        j = np.clip(np.floor(x).astype(int), 0, self._segment_pieces[k] - 1)
        rows, s = self._offsets[k] + j, x - j
        by_power = self._by_power()
        out = np.take(by_power[-1], rows, axis=1)
        for c in by_power[-2::-1]:
            out *= s
            out += np.take(c, rows, axis=1)
        if self.before is not None:
            out[:, t < self.t_i] = self.before[:, None]
        if self.after is not None:
            out[:, t > self.t_f] = self.after[:, None]
        return out

    def _by_power(self) -> np.ndarray:
        """The coefficients as (D+1, m, P): one contiguous (m, P) table per power."""
        if getattr(self, "_power_tables", None) is None:
            self._power_tables = np.ascontiguousarray(self.coefficients.transpose(1, 2, 0))
        return self._power_tables

    def values(self, t) -> np.ndarray:
        """Values at an array of times, shape (N, m).

        Parameters
        ----------
        t : array_like
            Times [s], shape (N,).

        Returns
        -------
        ndarray
            The values, shape (N, m).
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        wrapped = self._wrap(t) if self.period is not None else t
        k = np.searchsorted(self._inner_edges, wrapped, side="right")
        x = (wrapped - self.edges[k]) * self._scales[k]
        j = np.clip(np.floor(x).astype(int), 0, self._segment_pieces[k] - 1)
        rows = self._offsets[k] + j
        out = np.einsum(
            "nd,ndm->nm", (x - j)[:, None] ** self._powers, self.coefficients[rows]
        )
        if self.before is not None:
            out[t < self.t_i] = self.before
        if self.after is not None:
            out[t > self.t_f] = self.after
        return out


@lru_cache(maxsize=None)
def _chebyshev_to_unit_monomials(degree: int) -> np.ndarray:
    """Matrix taking Chebyshev coefficients in x in [-1, 1] to monomials in s = (x + 1)/2.

    Cached (read-only): every table of the same degree uses the same matrix.
    """
    out = np.zeros((degree + 1, degree + 1))
    for n in range(degree + 1):
        in_x = chebyshev.cheb2poly(np.eye(degree + 1)[n])
        for k, a in enumerate(in_x):
            # x^k = (2 s - 1)^k = sum_j C(k, j) 2^j s^j (-1)^(k-j)
            for j in range(k + 1):
                out[j, n] += a * math.comb(k, j) * 2.0**j * (-1.0) ** (k - j)
    out.setflags(write=False)
    return out


def check_nonsingular(nominal, quantity: Callable, label: str, what: str, samples: int = 4001):
    """Raise :class:`~bbtool.base.errors.SingularDesignError` if ``quantity(t)`` vanishes along the
    nominal.

    ``quantity`` maps an array of times to values.  It is evaluated at fine sample times over
    the whole reference (see below); a sign change is located by root finding, and a value
    below 1e-9 of the largest magnitude counts as vanishing too (a ratio that constant
    changes of units do not affect, since they multiply a determinant by a constant).

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal along which ``quantity`` is checked.
    quantity : callable
        Times (N,) [s] -> values (N,), e.g. a determinant of eq. (16).
    label : str
        The quantity's name, for the error message.
    what : str
        The design it belongs to, for the error message.
    samples : int, optional
        Number of points of the scan grid.

    Raises
    ------
    SingularDesignError
        The quantity vanishes or changes sign along the nominal.
    """
    edges, rest_before, _, _ = tabulation_window(nominal.reference)
    t_i, b = edges[0], edges[-1]
    t_f = float(nominal.reference.t_f)
    # Right after t_i and right before t_f the high derivatives of r* switch on: there a
    # quantity built from them can dip through zero and back within less than one step of
    # the uniform samples (seen for the LTV design of short maneuvers), so the samples also
    # approaches both ends (and every inner edge) geometrically, down to 1e-10 of the
    # duration.  The samples cover the whole reference: at rest before t_i (one sample
    # stands for all), the moving window, and one period after t_f if it is periodic.
    approach = (t_f - t_i) * np.logspace(-10.0, -1.0, 361)
    near = np.concatenate([np.concatenate([e - approach, e + approach]) for e in edges])
    inside = [np.linspace(t_i, b, samples), near[(near >= t_i) & (near <= b)]]
    t = np.unique(np.concatenate(inside))
    if rest_before:
        t = np.concatenate([[t_i - 1.0], t])
    v = np.asarray(quantity(t), dtype=float)
    finite = np.isfinite(v)
    if not finite.all():
        at = t[np.argmin(finite)]
        raise SingularDesignError(
            f"{what} cannot be carried out: {label} is not finite at t = {at:.6g} s (the plant "
            f"and maneuver parameters must keep it within double precision)"
        )
    scale = np.abs(v).max()
    small = np.abs(v) <= 1e-9 * scale
    first = 1 if rest_before else 0  # the sample before t_i stands for all of t < t_i
    flips = np.nonzero(np.sign(v[first:-1]) * np.sign(v[first + 1 :]) < 0)[0] + first
    if flips.size:
        from scipy.optimize import brentq  # lazily: scipy.optimize costs 0.4 s to import

        a, b = t[flips[0]], t[flips[0] + 1]
        at = brentq(lambda s: float(quantity(np.array([s]))[0]), a, b, xtol=1e-12)
    elif small.any():
        at = t[np.argmax(small)]
    else:
        return
    raise SingularDesignError(
        f"{what} is singular: {label} vanishes at t = {at:.6g} s; it must stay away from "
        f"zero along the whole nominal (try a slower maneuver, i.e. a larger t_f - t_i, "
        f"or a shorter distance)"
    )
