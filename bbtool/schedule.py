"""Verified tables of time-varying signals, and the singularity check of gain designs.

Every time-varying quantity of the controller (the nominal x*(t), tau*(t), the gains
k(t) and H(t)) is constant outside [t_i, t_f] and analytic inside.  A simulation
evaluates them thousands of times at scalar t; evaluating the exact formulas there is
needlessly slow.  :class:`Schedule` tabulates such a function once as a piecewise
polynomial (Chebyshev interpolation on each piece, stored in local monomial form) and
*verifies* the table against the exact formula between the interpolation nodes: the
relative error is below ``rtol`` (default 1e-11 of each component's range, about ten
times the rounding noise of the exact formulas) or the construction refines until it is.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache

import numpy as np
from numpy.polynomial import chebyshev
from scipy.optimize import brentq

from .errors import SingularDesignError
from .parameters import Maneuver

__all__ = ["Schedule", "check_nonsingular"]


class Schedule:
    """A vector function of time, constant outside [t_i, t_f], tabulated piecewise.

    Use :meth:`build`; call the result with a float t to get a (m,) array, or use
    :meth:`values` on an array of times.
    """

    def __init__(self, t_i, t_f, before, after, coefficients, max_error) -> None:
        self.t_i, self.t_f = float(t_i), float(t_f)
        self.before = np.asarray(before, dtype=float)
        self.after = np.asarray(after, dtype=float)
        self.coefficients = np.ascontiguousarray(coefficients, dtype=float)  # (P, D+1, m)
        self.pieces, degree_plus_one, self.size = self.coefficients.shape
        self._powers = np.arange(degree_plus_one, dtype=float)
        self._scale = self.pieces / (self.t_f - self.t_i)
        self.max_error = max_error
        self.before.setflags(write=False)
        self.after.setflags(write=False)
        self._last_t, self._last_value = None, None

    @classmethod
    def build(
        cls,
        f: Callable[[np.ndarray], np.ndarray],
        maneuver: Maneuver,
        *,
        degree: int = 12,
        pieces: int = 16,
        rtol: float = 1e-11,
        max_pieces: int = 4096,
    ) -> Schedule:
        """Tabulate ``f`` (vectorized: times (N,) -> values (N, m)) over [t_i, t_f]."""
        t_i, t_f = maneuver.t_i, maneuver.t_f
        span = t_f - t_i
        before = np.asarray(f(np.array([t_i - 1.0])))[0]
        after = np.asarray(f(np.array([t_f + 1.0])))[0]
        nodes = np.cos(np.pi * (np.arange(degree + 1) + 0.5) / (degree + 1))  # in (-1, 1)
        checks = np.cos(np.pi * np.arange(degree + 2) / (degree + 1))  # between the nodes
        conversion = _chebyshev_to_unit_monomials(degree)
        while True:
            h = span / pieces
            left = t_i + h * np.arange(pieces)
            t_nodes = (left[:, None] + 0.5 * h * (nodes[None, :] + 1.0)).ravel()
            values = np.asarray(f(t_nodes)).reshape(pieces, degree + 1, -1)
            cheb = np.stack([chebyshev.chebfit(nodes, values[p], degree) for p in range(pieces)])
            local = np.einsum("dk,pkm->pdm", conversion, cheb)
            t_check = (left[:, None] + 0.5 * h * (checks[None, :] + 1.0)).ravel()
            exact = np.asarray(f(t_check)).reshape(pieces, degree + 2, -1)
            s = 0.5 * (checks + 1.0)
            approx = np.einsum("kd,pdm->pkm", s[:, None] ** np.arange(degree + 1), local)
            scale = np.maximum(np.abs(exact).max(axis=(0, 1)), np.abs(before))
            scale = np.maximum(np.maximum(scale, np.abs(after)), 1e-300)
            error = float((np.abs(approx - exact) / scale).max())
            if error <= rtol or pieces >= max_pieces:
                return cls(t_i, t_f, before, after, local, error)
            pieces *= 2

    def __call__(self, t: float) -> np.ndarray:
        """Values at a scalar time [same units as the tabulated function] (read-only array).

        The last evaluation is remembered: an interconnected system asks every block for
        its outputs several times at the same t.
        """
        if t == self._last_t:
            return self._last_value
        value = self._evaluate(t)
        self._last_t, self._last_value = t, value
        return value

    def _evaluate(self, t: float) -> np.ndarray:
        if t < self.t_i:
            return self.before
        if t > self.t_f:
            return self.after
        x = (t - self.t_i) * self._scale
        j = min(int(x), self.pieces - 1)
        value = ((x - j) ** self._powers) @ self.coefficients[j]
        value.setflags(write=False)
        return value

    def values(self, t) -> np.ndarray:
        """Values at an array of times, shape (N, m)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        x = (t - self.t_i) * self._scale
        j = np.clip(np.floor(x).astype(int), 0, self.pieces - 1)
        out = np.einsum("nd,ndm->nm", (x - j)[:, None] ** self._powers, self.coefficients[j])
        out[t < self.t_i] = self.before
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
    """Raise :class:`SingularDesignError` if ``quantity(t)`` vanishes along the nominal.

    ``quantity`` maps an array of times to values.  It is evaluated on a fine grid over
    [t_i, t_f] and outside it; a sign change is located by root finding, and a value
    below 1e-9 of the largest magnitude counts as vanishing too (a ratio that constant
    changes of units do not affect, since they multiply a determinant by a constant).
    """
    mv = nominal.maneuver
    # Right after t_i and right before t_f the high derivatives of r* switch on: there a
    # quantity built from them can dip through zero and back within less than one step of
    # the uniform grid (seen for the LTV design of short maneuvers), so the grid also
    # approaches both ends geometrically, down to 1e-10 of the duration.
    approach = mv.duration * np.logspace(-10.0, -1.0, 361)
    t = np.concatenate([
        [mv.t_i - 1.0],
        np.unique(np.concatenate([
            np.linspace(mv.t_i, mv.t_f, samples), mv.t_i + approach, mv.t_f - approach,
        ])),
    ])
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
    flips = np.nonzero(np.sign(v[1:-1]) * np.sign(v[2:]) < 0)[0] + 1
    if flips.size:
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
