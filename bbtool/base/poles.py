"""Desired closed-loop poles and the coefficients of their characteristic polynomial.

Section 4.1 writes the target polynomial as p(lambda) = lambda^4 + gamma_4 lambda^3 +
gamma_3 lambda^2 + gamma_2 lambda + gamma_1, section 4.2 the observer's as q(lambda) with
beta_1..beta_4.  Here both are held as ``coefficients[i]`` = the coefficient of lambda^i,
i = 0..n-1, so ``coefficients[0]`` is gamma_1 (or beta_1) and ``coefficients[3]`` gamma_4.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from .errors import PoleError

__all__ = [
    "PAPER_POLES",
    "DEFAULT_OBSERVER_POLES",
    "refuse_poles_of_lqr",
    "MAX_SIMULATED_POLE",
    "MAX_HORIZON_TIMES_POLE",
    "characteristic_coefficients",
    "check_simulation_horizon",
    "check_simulation_poles",
    "parse_pole",
    "format_pole",
]

#: Section 4.1: "The constant closed loop poles were all set to be located at -2".
PAPER_POLES = (-2.0, -2.0, -2.0, -2.0)

#: The paper does not give the observer poles; these are bbtool's documented default.
DEFAULT_OBSERVER_POLES = (-5.0, -5.0, -5.0, -5.0)


def refuse_poles_of_lqr(design, poles, observer_poles=DEFAULT_OBSERVER_POLES) -> None:
    """The LQR design places no poles: poles other than the defaults given with
    ``design="lqr"`` cannot take effect, a :class:`~bbtool.base.errors.PoleError` rather than
    ignored.

    Parameters
    ----------
    design : str
        The design's name (``"paper"``, ``"ltv"``, ``"lqr"``).
    poles : sequence of complex
        The controller poles given [1/s].
    observer_poles : sequence of complex, optional
        The observer poles given [1/s].
    """
    if design != "lqr":
        return
    for name, given, default in (
        ("poles", poles, PAPER_POLES), ("observer_poles", observer_poles, DEFAULT_OBSERVER_POLES)
    ):
        try:
            same = tuple(complex(p) for p in given) == tuple(complex(p) for p in default)
        except TypeError:
            same = False
        if not same:
            raise PoleError(
                f"{name} do not apply to design 'lqr' (it places no poles: give its weights, "
                f"bbtool.design.lqr.LQRWeights and KalmanWeights, instead), got {given!r}"
            )


#: Largest pole magnitude [1/s] of a simulated closed loop.  The explicit solvers (RK45 in
#: bbtool.loops.diagram and bbtool.sim.batch) take steps of about 3/|p| once the loop is that fast,
#: so the work grows in proportion to the fastest pole: measured on the default maneuver
#: (8 s), poles at -1e3 add about 1 s of computing to a run, -1e4 about 10 s, and -1e6
#: would take more than a quarter of an hour.
MAX_SIMULATED_POLE = 1e4


def check_simulation_poles(poles: Iterable, what: str = "poles") -> None:
    """PoleError if a pole is too fast for the explicit solvers (|p| > MAX_SIMULATED_POLE).

    Parameters
    ----------
    poles : iterable of complex
        Closed-loop poles [1/s].
    what : str, optional
        What they are, for the error message.
    """
    for p in poles:
        if abs(complex(p)) > MAX_SIMULATED_POLE:
            raise PoleError(
                f"{what}: pole {format_pole(p)} is too fast to simulate: the closed loop "
                f"becomes too stiff for the explicit solver (the run time grows with |p|); "
                f"use poles of magnitude up to {MAX_SIMULATED_POLE:g} 1/s"
            )


#: Largest product of the simulated horizon t_end [s] and the fastest pole [1/s] (at least
#: 1 1/s): the explicit solvers need of the order of t_end |p| steps, so this bounds the
#: work of a run to about that of the fastest pole over the default 8 s horizon.
MAX_HORIZON_TIMES_POLE = 1e5


def check_simulation_horizon(poles: Iterable, t_end: float) -> None:
    """PoleError if the horizon [0, t_end] [s] is too long for the fastest of ``poles``.

    Parameters
    ----------
    poles : iterable of complex
        Closed-loop poles [1/s].
    t_end : float
        End of the simulated horizon [s].
    """
    fastest = max([abs(complex(p)) for p in poles] + [1.0])
    if t_end * fastest > MAX_HORIZON_TIMES_POLE:
        raise PoleError(
            f"t_end = {t_end:g} s is too long to simulate with poles up to {fastest:g} 1/s: "
            f"the explicit solver needs about t_end |p| steps; keep t_end times the fastest "
            f"pole (at least 1 1/s) at most {MAX_HORIZON_TIMES_POLE:g}, here t_end <= "
            f"{MAX_HORIZON_TIMES_POLE / fastest:g} s"
        )


def parse_pole(text: str) -> complex:
    """A pole from a string such as ``-2``, ``-2.5`` or ``-2+1j`` (Python's complex syntax).

    Parameters
    ----------
    text : str
        The pole as written on the command line [1/s].

    Returns
    -------
    complex
        The pole.

    Examples
    --------
    >>> parse_pole("-2"), parse_pole("-1 + 2j")
    ((-2+0j), (-1+2j))
    """
    try:
        return complex(text.replace(" ", ""))
    except ValueError:
        raise PoleError(
            f"cannot read pole {text!r}: write a real number (-2) or a complex one (-2+1j)"
        ) from None


def characteristic_coefficients(poles: Iterable, n: int = 4, what: str = "poles") -> np.ndarray:
    """Coefficients c_0..c_{n-1} of prod(lambda - p_i) = lambda^n + c_{n-1} lambda^{n-1} + ... + c_0

    The poles must be ``n`` finite numbers strictly in the open left half-plane, with
    complex ones in conjugate pairs (so that the coefficients are real).

    Parameters
    ----------
    poles : iterable of complex or str
        The ``n`` desired poles [1/s] (strings are read by :func:`parse_pole`).
    n : int, optional
        The order of the polynomial (4 for the ball and beam).
    what : str, optional
        What the poles are, for the error message.

    Returns
    -------
    ndarray
        The real coefficients (c_0, ..., c_{n-1}), shape (n,), c_k in [1/s^(n-k)].

    Raises
    ------
    PoleError
        Wrong number of poles, non-finite or not strictly stable poles, or a complex
        pole without its conjugate.

    Examples
    --------
    The paper's poles, all at -2: (lambda + 2)^4 = lambda^4 + 8 lambda^3 + 24 lambda^2 +
    32 lambda + 16.

    >>> characteristic_coefficients([-2, -2, -2, -2]).tolist()
    [16.0, 32.0, 24.0, 8.0]
    >>> characteristic_coefficients(["-1+1j", "-1-1j"], n=2).tolist()
    [2.0, 2.0]
    """
    try:
        entries = None if isinstance(poles, str | bytes) else list(poles)
        if entries is None or any(isinstance(p, bool | np.bool_) for p in entries):
            raise TypeError  # booleans are no numbers (nor is a string of poles)
        values = [complex(p) if not isinstance(p, str) else parse_pole(p) for p in entries]
    except TypeError:
        raise PoleError(f"{what} must be numbers, got {poles!r}") from None
    except PoleError as exc:
        raise PoleError(f"{what}: {exc}") from None
    if len(values) != n:
        raise PoleError(f"{what}: exactly {n} poles are needed, got {len(values)}")
    for p in values:
        if not (math.isfinite(p.real) and math.isfinite(p.imag)):
            raise PoleError(
                f"{what}: pole {format_pole(p)} is not finite (poles must be finite numbers "
                f"with real part < 0)"
            )
        if p.real >= 0.0:
            raise PoleError(
                f"{what}: pole {format_pole(p)} is not strictly in the left half-plane "
                f"(real part < 0)"
            )
    unmatched = list(values)
    while unmatched:
        p = unmatched.pop()
        if abs(p.imag) <= 1e-12 * max(1.0, abs(p)):
            continue
        partner = min(unmatched, key=lambda q: abs(q - p.conjugate()), default=None)
        if partner is None or abs(partner - p.conjugate()) > 1e-9 * max(1.0, abs(p)):
            raise PoleError(
                f"{what}: complex pole {format_pole(p)} needs its conjugate "
                f"{format_pole(p.conjugate())}"
            )
        unmatched.remove(partner)
    with np.errstate(over="ignore", invalid="ignore"):
        coefficients = np.real(np.poly(values))[::-1][:-1]
    if not np.isfinite(coefficients).all():
        raise PoleError(
            f"{what}: the poles are too large, the coefficients of their characteristic "
            f"polynomial overflow (the product of the {n} pole magnitudes must stay below "
            f"about 1e308)"
        )
    return np.ascontiguousarray(coefficients, dtype=float)


def format_pole(p) -> str:
    """A pole as the command line writes it: ``-2`` or ``-2+1j``.

    Parameters
    ----------
    p : complex
        A pole [1/s].

    Returns
    -------
    str
        The shortest text :func:`parse_pole` reads back as ``p``.

    Examples
    --------
    >>> format_pole(-2.0), format_pole(complex(-2, 1)), format_pole(-2.5 - 0.5j)
    ('-2', '-2+1j', '-2.5-0.5j')
    """
    p = complex(p)
    return f"{p.real:g}" if p.imag == 0 else f"{p.real:g}{p.imag:+g}j"
