"""Truncated Taylor series: exact time derivatives of composite nominal signals.

The nominal trajectory of the paper is a polynomial r*(t) pushed through arcsin, sin,
cos, products and quotients (eq. (6)-(8)).  Every derivative that the linearization and
the Silverman-Meadows matrices need is obtained here by propagating the truncated Taylor
expansion f(t + s) = sum_k c_k s^k through those operations (Taylor-mode automatic
differentiation).  The recurrences are exact: the only error is floating-point rounding,
there is no truncation or finite-difference step.

Coefficients are held as a list; each entry is a Python float (fast scalar path, used
inside simulations) or a numpy array (vectorized over many times at once).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["Taylor"]


def _is_scalar(x) -> bool:
    return isinstance(x, float | int)


def _cauchy_term(a, b, k: int):
    """sum_{j=0}^{k} a_j b_{k-j}, added in the order j = 0, 1, ..., k (as ``sum`` adds,
    from 0: so an exact -0.0 sum is +0.0), without a generator's overhead."""
    acc = 0.0 + a[0] * b[k]
    for j in range(1, k + 1):
        acc = acc + a[j] * b[k - j]
    return acc


class Taylor:
    """Truncated Taylor series ``sum_{k=0}^{K} c[k] s^k`` of a signal around a time t.

    ``c[k] = f^(k)(t) / k!``.  Arithmetic with another series truncates to the lower
    order; arithmetic with a number or array treats it as a constant.

    Parameters
    ----------
    coefficients : sequence of float or ndarray
        c[0], ..., c[K], c[k] = f^(k)(t) / k! (arrays: one series per entry).
    """

    __slots__ = ("c",)
    __array_ufunc__ = None  # make ``ndarray + Taylor`` defer to Taylor.__radd__

    def __init__(self, coefficients: Sequence) -> None:
        self.c = list(coefficients)

    # -- construction and read-out -------------------------------------------------
    @classmethod
    def from_derivatives(cls, derivatives: Sequence) -> Taylor:
        """Series from the values f, f', f'', ... at t.

        Parameters
        ----------
        derivatives : sequence of float or ndarray
            f(t), f'(t), ..., f^(K)(t).

        Returns
        -------
        Taylor
            The series of order K.
        """
        return cls([d / math.factorial(k) for k, d in enumerate(derivatives)])

    @classmethod
    def constant(cls, value, order: int) -> Taylor:
        """A constant series: ``value`` then ``order`` zero coefficients.

        Parameters
        ----------
        value : float or ndarray
            The constant.
        order : int
            Order K of the series.

        Returns
        -------
        Taylor
            The series.
        """
        zero = 0.0 if _is_scalar(value) else np.zeros_like(value, dtype=float)
        return cls([value] + [zero] * order)

    @property
    def order(self) -> int:
        """The order K of the series (its number of coefficients less one)."""
        return len(self.c) - 1

    @property
    def value(self):
        """The value f(t), the coefficient c[0]."""
        return self.c[0]

    def derivative_values(self) -> list:
        """[f(t), f'(t), ..., f^(K)(t)].

        Returns
        -------
        list
            The K + 1 derivatives, f^(k)(t) = k! c[k].
        """
        return [ck * math.factorial(k) for k, ck in enumerate(self.c)]

    def derivative(self) -> Taylor:
        """Series of f' (one order lower).

        Returns
        -------
        Taylor
            The series of f', of order K - 1.
        """
        return Taylor([k * self.c[k] for k in range(1, len(self.c))])

    def integral(self, constant) -> Taylor:
        """Series of the antiderivative taking ``constant`` at t (one order higher).

        Parameters
        ----------
        constant : float or ndarray
            The antiderivative's value at t.

        Returns
        -------
        Taylor
            The series of the antiderivative, of order K + 1.
        """
        return Taylor([constant] + [ck / (k + 1) for k, ck in enumerate(self.c)])

    def truncate(self, order: int) -> Taylor:
        """The series kept up to order ``order``.

        Parameters
        ----------
        order : int
            The new order (at most K).

        Returns
        -------
        Taylor
            The truncated series.
        """
        return Taylor(self.c[: order + 1])

    # -- arithmetic ------------------------------------------------------------------
    def _pair(self, other):
        if isinstance(other, Taylor):
            n = min(len(self.c), len(other.c))
            return self.c[:n], other.c[:n]
        return self.c, None

    def __add__(self, other):
        a, b = self._pair(other)
        if b is None:
            return Taylor([a[0] + other] + a[1:])
        return Taylor([x + y for x, y in zip(a, b, strict=True)])

    __radd__ = __add__

    def __neg__(self):
        return Taylor([-x for x in self.c])

    def __sub__(self, other):
        a, b = self._pair(other)
        if b is None:
            return Taylor([a[0] - other] + a[1:])
        return Taylor([x - y for x, y in zip(a, b, strict=True)])

    def __rsub__(self, other):
        # other - x coefficient by coefficient (0.0 - 0.0 is +0.0, unlike -(0.0))
        return Taylor([other - self.c[0]] + [0.0 - x for x in self.c[1:]])

    def __mul__(self, other):
        a, b = self._pair(other)
        if b is None:
            return Taylor([x * other for x in a])
        return Taylor([_cauchy_term(a, b, k) for k in range(len(a))])

    __rmul__ = __mul__

    def __truediv__(self, other):
        if not isinstance(other, Taylor):
            return Taylor([x / other for x in self.c])
        a, b = self._pair(other)
        q: list = []
        for k in range(len(a)):
            acc = a[k]
            for j in range(1, k + 1):
                acc = acc - b[j] * q[k - j]
            q.append(acc / b[0])
        return Taylor(q)

    def __rtruediv__(self, other):
        return Taylor.constant(other, self.order) / self

    def square(self) -> Taylor:
        """The series of f^2 (the product of the series with itself).

        Returns
        -------
        Taylor
            The series of f^2, of order K.
        """
        return self * self

    # -- elementary functions --------------------------------------------------------
    def sin_cos(self) -> tuple[Taylor, Taylor]:
        """(sin f, cos f) by the coupled recurrences k s_k = sum j u_j c_{k-j}, ...

        Returns
        -------
        sin, cos : Taylor
            The series of sin f and cos f, of order K.
        """
        u = self.c
        if _is_scalar(u[0]):
            s, c = [math.sin(u[0])], [math.cos(u[0])]
        else:
            s, c = [np.sin(u[0])], [np.cos(u[0])]
        for k in range(1, len(u)):
            sk = sum(j * u[j] * c[k - j] for j in range(1, k + 1)) / k
            ck = -sum(j * u[j] * s[k - j] for j in range(1, k + 1)) / k
            s.append(sk)
            c.append(ck)
        return Taylor(s), Taylor(c)

    def sin(self) -> Taylor:
        """The series of sin f (see :meth:`sin_cos`).

        Returns
        -------
        Taylor
            The series of sin f, of order K.
        """
        return self.sin_cos()[0]

    def cos(self) -> Taylor:
        """The series of cos f (see :meth:`sin_cos`).

        Returns
        -------
        Taylor
            The series of cos f, of order K.
        """
        return self.sin_cos()[1]

    def sqrt(self) -> Taylor:
        """Square root (the value at t must be positive).

        Returns
        -------
        Taylor
            The series of sqrt(f), of order K.
        """
        a = self.c
        w0 = math.sqrt(a[0]) if _is_scalar(a[0]) else np.sqrt(a[0])
        w = [w0]
        for k in range(1, len(a)):
            acc = a[k]
            for j in range(1, k):
                acc = acc - w[j] * w[k - j]
            w.append(acc / (2.0 * w0))
        return Taylor(w)

    def arcsin(self) -> Taylor:
        """arcsin f, from (arcsin f)' = f' / sqrt(1 - f^2) (needs |f(t)| < 1).

        Returns
        -------
        Taylor
            The series of arcsin f, of order K.
        """
        u0 = self.c[0]
        y0 = math.asin(u0) if _is_scalar(u0) else np.arcsin(u0)
        if self.order == 0:
            return Taylor([y0])
        root = (1.0 - self.square()).sqrt().truncate(self.order - 1)
        return (self.derivative() / root).integral(y0)
