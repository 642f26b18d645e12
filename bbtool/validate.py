"""Argument checks shared by the public functions of bbtool.

Each helper converts one argument to the type the numerical code needs, or raises a
:class:`bbtool.errors.BBToolError` subclass (a ``ValueError``) that names the argument,
says what is expected and shows what was given.  Python integers too large for a double
(``10**400``), strings, ``None`` and NaN are all refused here rather than surfacing later
as an ``OverflowError``, an ``AttributeError`` or a silent NaN.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import Any

import numpy as np

from .errors import BBToolError, ParameterError

__all__ = ["STATE_UNITS", "real_number", "finite_times", "state_vector", "choice", "count"]

#: The entries of the ball-and-beam state x = (r, r_dot, theta, theta_dot), with units.
STATE_UNITS = "r [m], r_dot [m/s], theta [rad], theta_dot [rad/s]"


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:40]}... ({type(value).__name__})"


def real_number(
    value: Any,
    what: str,
    *,
    positive: bool = False,
    error: type[BBToolError] = ParameterError,
) -> float:
    """``value`` as a finite float (> 0 if ``positive``), else ``error`` naming ``what``.

    Strings are refused (``'8'`` is a typing slip in an API call, not a number), as are
    booleans, ``None``, NaN, infinities and integers beyond the range of a double.
    """
    expected = "a positive finite number" if positive else "a finite number"
    if isinstance(value, str | bytes | bool | np.bool_) or value is None:
        raise error(f"{what} must be {expected}, got {_shown(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise error(
            f"{what} must be {expected}; the integer given is too large for double precision "
            "(above about 1.8e308)"
        ) from None
    except (TypeError, ValueError):
        raise error(f"{what} must be {expected}, got {_shown(value)}") from None
    if not math.isfinite(number) or (positive and number <= 0.0):
        raise error(f"{what} must be {expected}, got {_shown(value)}")
    return number


def _float_array(value: Any, expected: str) -> np.ndarray:
    """``value`` as a float array; None, strings and non-numbers raise ``expected, got ...``."""
    if value is None or isinstance(value, str | bytes):
        raise ParameterError(f"{expected}, got {value!r}")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{expected}, got {_shown(value)}") from None


def finite_times(t: Any, what: str = "t") -> np.ndarray | float:
    """Times [s] as a float or float array, refusing None, strings and NaN/inf entries."""
    if type(t) is float and math.isfinite(t):  # the common scalar case, cheaply
        return t
    array = _float_array(t, f"{what} must be a time in seconds or an array of times")
    if not np.isfinite(array).all():
        raise ParameterError(f"{what} must be finite times in seconds, got {_shown(t)}")
    return float(array) if array.ndim == 0 else array


def state_vector(value: Any, what: str, size: int, names: str) -> np.ndarray:
    """Exactly ``size`` finite numbers as a 1-D float array (no broadcasting, no flattening).

    ``names`` lists the entries with their units, e.g. ``"r [m], r_dot [m/s], ..."``.
    """
    array = _float_array(value, f"{what} must be {size} numbers ({names})")
    if array.ndim > 1 or array.size != size:
        got = f"an array of shape {array.shape}" if array.ndim > 1 else str(array.size)
        raise ParameterError(f"{what} must have {size} entries ({names}), got {got}")
    array = array.reshape(size)
    if not np.isfinite(array).all():
        raise ParameterError(f"{what} must be finite, got {array.tolist()}")
    return array


def choice(value: Any, what: str, valid: Collection[str]) -> str:
    """``value`` if it is one of the strings ``valid``, else a ParameterError listing them."""
    if not isinstance(value, str) or value not in valid:
        names = [repr(v) for v in valid]
        listed = " or ".join(names) if len(names) <= 2 else f"one of {', '.join(names)}"
        raise ParameterError(f"{what} must be {listed}, got {_shown(value)}")
    return value


def count(value: Any, what: str, minimum: int = 0) -> int:
    """``value`` as an int >= ``minimum`` (bools, floats and strings are refused)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ParameterError(f"{what} must be an integer >= {minimum}, got {_shown(value)}")
    return int(value)
