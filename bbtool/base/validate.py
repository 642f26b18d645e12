"""Argument checks shared by the public functions of bbtool.

Each helper converts one argument to the type the numerical code needs, or raises a
:class:`bbtool.base.errors.BBToolError` subclass (a ``ValueError``) that names the argument,
says what is expected and shows what was given.  Python integers too large for a double
(``10**400``), strings, ``None`` and NaN are all refused here rather than surfacing later
as an ``OverflowError``, an ``AttributeError`` or a silent NaN.
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection
from typing import Any

import numpy as np

from .errors import BBToolError, ParameterError

__all__ = [
    "STATE_UNITS", "real_number", "parse_float", "parse_int", "instance_of", "time_response",
    "finite_times", "state_vector", "number_array", "choice", "count",
]

#: The entries of the ball-and-beam state x = (r, r_dot, theta, theta_dot), with units.
STATE_UNITS = "r [m], r_dot [m/s], theta [rad], theta_dot [rad/s]"


#: A number as bbtool reads it from text (command line, reference files): ASCII digits, an
#: optional sign, point and exponent, or inf/nan -- no '_' separators (Python's float()
#: reads "-2_0" as -20), no padding, no non-ASCII digits.
_NUMBER_TEXT = re.compile(
    r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|inf|infinity|nan)", re.IGNORECASE | re.ASCII
)
_INTEGER_TEXT = re.compile(r"[+-]?\d+", re.ASCII)


def parse_float(text: str) -> float:
    """A number written in ``text`` (strictly, see ``_NUMBER_TEXT``); ValueError if not.

    ``float`` alone accepts ``"1_000"``, ``" 0.11 "`` and Unicode digits; bbtool refuses
    them, so that a typing slip is an error rather than another number.

    Parameters
    ----------
    text : str
        The number as written (command line, reference file).

    Returns
    -------
    float
        The number.
    """
    if not isinstance(text, str) or not _NUMBER_TEXT.fullmatch(text):
        raise ValueError(f"not a number: {text!r}")
    return float(text)


def parse_int(text: str) -> int:
    """A decimal integer written in ``text`` (ASCII digits, optional sign); ValueError if not.

    Parameters
    ----------
    text : str
        The integer as written.

    Returns
    -------
    int
        The integer.
    """
    if not isinstance(text, str) or not _INTEGER_TEXT.fullmatch(text):
        raise ValueError(f"not an integer: {text!r}")
    return int(text, 10)


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:40]}... ({type(value).__name__})"


def real_number(
    value: Any,
    what: str,
    *,
    positive: bool = False,
    error: type[BBToolError] = ParameterError,
    parameter: str | None = None,
) -> float:
    """``value`` as a finite float (> 0 if ``positive``), else ``error`` naming ``what``
    (and carrying ``parameter``, the argument's name, see :class:`~bbtool.base.errors.BBToolError`).

    Strings are refused (``'8'`` is a typing slip in an API call, not a number), as are
    booleans, ``None``, NaN, infinities and integers beyond the range of a double; Python
    and numpy integers and floats are accepted alike.

    Parameters
    ----------
    value : object
        The argument given.
    what : str
        Its name, for the error message.
    positive : bool, optional
        Also require ``value > 0``.
    error : type, optional
        The :class:`~bbtool.base.errors.BBToolError` subclass raised.
    parameter : str, optional
        The argument's name as the API spells it, carried by the error.

    Returns
    -------
    float
        ``value`` as a finite float.
    """
    expected = "a positive finite number" if positive else "a finite number"

    def refused(text: str) -> BBToolError:
        return error(f"{what} must be {expected}{text}", parameter=parameter)

    if isinstance(value, str | bytes | bool | np.bool_) or value is None:
        raise refused(f", got {_shown(value)}")
    if isinstance(value, complex | np.complexfloating):  # float() would drop the imaginary part
        raise refused(f" (real), got the complex {_shown(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise refused(
            "; the integer given is too large for double precision (above about 1.8e308)"
        ) from None
    except (TypeError, ValueError):
        raise refused(f", got {_shown(value)}") from None
    if not math.isfinite(number) or (positive and number <= 0.0):
        raise refused(f", got {_shown(value)}")
    return number


def _float_array(value: Any, expected: str) -> np.ndarray:
    """``value`` as a float array; None, strings and non-numbers raise ``expected, got ...``."""
    if value is None or isinstance(value, str | bytes):
        raise ParameterError(f"{expected}, got {value!r}")
    try:
        raw = np.asarray(value)
        if raw.dtype.kind == "c":  # float() would drop the imaginary parts
            raise ParameterError(f"{expected} (real), got complex values {_shown(value)}")
        if raw.dtype.kind in "bUS" or _has_text(raw, value):  # booleans and text are no numbers
            raise ParameterError(f"{expected}, got {_shown(value)}")
        return np.asarray(raw, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        if isinstance(exc, ParameterError):
            raise
        raise ParameterError(f"{expected}, got {_shown(value)}") from None


def _has_text(array: np.ndarray, value: Any) -> bool:
    """Whether ``value`` (converted to ``array``) holds strings, bytes or booleans: in an
    object array, or as entries of (nested) lists and tuples, which numpy would otherwise
    turn into numbers (``[True, 0, 0, 0]`` becomes ``[1., 0., 0., 0.]``)."""
    if array.dtype.kind == "O":
        return any(isinstance(v, str | bytes | bool | np.bool_) for v in array.ravel().tolist())
    return _nested_bool(value)


def _nested_bool(value: Any) -> bool:
    """Whether a (nested) list or tuple holds a bool or a numpy bool among its entries."""
    if not isinstance(value, list | tuple):
        return False
    return any(
        isinstance(v, bool | np.bool_) or (isinstance(v, np.ndarray) and v.dtype.kind == "b")
        or _nested_bool(v)
        for v in value
    )


def finite_times(t: Any, what: str = "t") -> np.ndarray | float:
    """Times [s] as a float or float array, refusing None, strings and NaN/inf entries.

    Parameters
    ----------
    t : float or array_like
        The times given [s].
    what : str, optional
        Their name, for the error message.

    Returns
    -------
    float or ndarray
        The times as float(s).
    """
    if type(t) is float and math.isfinite(t):  # the common scalar case, cheaply
        return t
    array = _float_array(t, f"{what} must be a time in seconds or an array of times")
    if not np.isfinite(array).all():
        raise ParameterError(f"{what} must be finite times in seconds, got {_shown(t)}")
    return float(array) if array.ndim == 0 else array


def state_vector(value: Any, what: str, size: int, names: str) -> np.ndarray:
    """Exactly ``size`` finite numbers as a 1-D float array (no broadcasting, no flattening).

    ``names`` lists the entries with their units, e.g. ``"r [m], r_dot [m/s], ..."``.

    Parameters
    ----------
    value : array_like
        The vector given.
    what : str
        Its name, for the error message.
    size : int
        The number of entries required.
    names : str
        The entries with their units, for the error message.

    Returns
    -------
    ndarray
        The vector, shape (size,), float.
    """
    array = _float_array(value, f"{what} must be {size} numbers ({names})")
    if array.ndim > 1 or array.size != size:
        got = f"an array of shape {array.shape}" if array.ndim > 1 else str(array.size)
        raise ParameterError(f"{what} must have {size} entries ({names}), got {got}")
    array = array.reshape(size)
    if not np.isfinite(array).all():
        raise ParameterError(f"{what} must be finite, got {array.tolist()}")
    return array


def number_array(value: Any, what: str, parameter: str | None = None) -> np.ndarray:
    """A non-empty 1-D float array of finite numbers (a grid), by the rule of
    :func:`real_number`: strings and booleans, also inside lists, are refused (numpy's
    ``asarray(dtype=float)`` would read ``"0.1"`` and ``True`` as numbers).

    Parameters
    ----------
    value : array_like
        The numbers given.
    what : str
        Their name, for the error message.
    parameter : str, optional
        The API parameter the error carries (the command line names its option).

    Returns
    -------
    ndarray
        ``value`` as a 1-D float array.
    """
    try:
        array = np.atleast_1d(_float_array(value, f"{what} must be a list of finite numbers"))
    except ParameterError as exc:
        raise ParameterError(str(exc), parameter=parameter) from None
    if array.ndim != 1 or array.size == 0 or not np.isfinite(array).all():
        raise ParameterError(f"{what} must be a non-empty list of finite numbers, got "
                             f"{_shown(value)}", parameter=parameter)
    return array


def choice(value: Any, what: str, valid: Collection[str], parameter: str | None = None) -> str:
    """``value`` if it is one of the strings ``valid``, else a ParameterError listing them
    (carrying ``parameter``).

    Parameters
    ----------
    value : object
        The argument given.
    what : str
        Its name, for the error message.
    valid : collection of str
        The accepted values.
    parameter : str, optional
        The API parameter the error carries.

    Returns
    -------
    str
        ``value``.
    """
    if not isinstance(value, str) or value not in valid:
        names = [repr(v) for v in valid]
        listed = " or ".join(names) if len(names) <= 2 else f"one of {', '.join(names)}"
        raise ParameterError(f"{what} must be {listed}, got {_shown(value)}", parameter=parameter)
    return value


def count(value: Any, what: str, minimum: int = 0) -> int:
    """``value`` as an int >= ``minimum`` (bools, floats and strings are refused).

    Parameters
    ----------
    value : object
        The argument given.
    what : str
        Its name, for the error message.
    minimum : int, optional
        The smallest accepted value.

    Returns
    -------
    int
        ``value`` as an int.
    """
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ParameterError(f"{what} must be an integer >= {minimum}, got {_shown(value)}")
    return int(value)


def instance_of(value: Any, what: str, kinds: type | tuple[type, ...], expected: str) -> Any:
    """``value`` if it is an instance of ``kinds``, else a ParameterError naming ``what``
    and the ``expected`` kind (``"a bbtool Scenario"``) and showing the type given.

    Parameters
    ----------
    value : object
        The argument given.
    what : str
        Its name, for the error message.
    kinds : type or tuple of type
        The accepted types.
    expected : str
        The accepted kind in words, for the error message.

    Returns
    -------
    object
        ``value``.
    """
    if not isinstance(value, kinds):
        raise ParameterError(f"{what} must be {expected}, got {type(value).__name__} "
                             f"({_shown(value)})")
    return value


def time_response(value: Any, what: str = "resp") -> Any:
    """``value`` if it is a ``control.TimeResponseData`` with named outputs (a run of
    :func:`bbtool.simulate`), else a ParameterError.

    Parameters
    ----------
    value : object
        The argument given.
    what : str, optional
        Its name, for the error message.

    Returns
    -------
    TimeResponseData
        ``value``.
    """
    import control as ct

    return instance_of(
        value, what, ct.TimeResponseData,
        "a control.TimeResponseData, a run of bbtool.simulate or bbtool.run_scenario",
    )
