"""Peak gains along the nominal, and the bound above which a design is refused.

A gain schedule k(t) (section 4.1) or H(t) (section 4.2) that is regular can still be
useless: near a maneuver where the frozen or the Silverman-Meadows matrices come close to
singular, the gains reach thousands and the closed loop, sampled or perturbed, fails even
from the nominal.  That is a finding about the design, so bbtool reports it as an error
instead of a silent number.

**The measure.**  Gains carry units (k1 in N m/m, h4 in rad/(m s^2), ...), so a bound on
their raw size would depend on the units.  bbtool compares each gain with itself at rest:

    ratio_j = max_t |g_j(t)| / max(|g_j(t < t_i)|, |g_j(t > t_f)|),

the peak over the maneuver of the j-th gain relative to its value at the two end
equilibria (where every design reduces to time-invariant pole placement).  The ratio is
dimensionless, the same in any units, and the same for any design: it is computed from
the schedule the design produces (:class:`bbtool.design.gain_schedule.GainSchedule`), whatever
formula made it.

**The default bound** :data:`DEFAULT_MAX_GAIN` = 100.  The paper's design of the paper's
maneuver (r 0.8 -> 0.3 m on [2, 5.5] s, poles -2, observer poles -5) peaks at ratios
1.06 (k2) and 1.40 (h4): a margin of about 70.  Its 1.3 s version (t_f = 3.3 s) peaks
at 10.5 and still passes.  The exact LTV design of the paper's maneuver peaks at 12.6
(k1, at t_i) and passes; the LTV design of r 0.3 -> 0.7 m in 2 s (k1 reaching
-1385 N m/m, 1130 times its value at rest; h4 -10700) is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..base.errors import GainBoundError, ParameterError

__all__ = ["DEFAULT_MAX_GAIN", "GAIN_UNITS", "GainPeak", "gain_peaks", "check_gain_bound",
           "validate_max_gain"]

#: Default largest allowed ratio of a gain's peak along the nominal to its value at rest.
DEFAULT_MAX_GAIN = 100.0

#: SI units of the gains (state x = (r, r_dot, theta, theta_dot), input tau, output r).
GAIN_UNITS = {
    "k1": "N m/m", "k2": "N m s/m", "k3": "N m/rad", "k4": "N m s/rad",
    "h1": "1/s", "h2": "1/s^2", "h3": "rad/(m s)", "h4": "rad/(m s^2)",
    "k_I": "N m/(m s)",  # integral action (bbtool.design.integral): z = integral of r - r* [m s]
}

#: Points of the grid on [t_i, t_f] on which the peaks are taken.
PEAK_POINTS = 4001


@dataclass(frozen=True)
class GainPeak:
    """The peak of one gain along the nominal.

    Attributes
    ----------
    name : str
        ``'k1'`` ... ``'h4'``.
    value : float
        The gain at its peak, signed [its unit, :data:`GAIN_UNITS`].
    time : float
        Where the peak is [s].
    at_rest : float
        ``max(|g(t < t_i)|, |g(t > t_f)|)``, the gain at the end equilibria [same unit].
    ratio : float
        ``|value| / at_rest`` (``inf`` if the gain is zero at rest but not at its peak).
    """

    name: str
    value: float
    time: float
    at_rest: float
    ratio: float


def validate_max_gain(value) -> float:
    """The bound as a float > 1 (``inf`` disables the check); ParameterError otherwise
    (strings and booleans are no numbers, as everywhere in bbtool).

    Parameters
    ----------
    value : float
        The bound given (a ratio, dimensionless).

    Returns
    -------
    float
        The bound.
    """
    if isinstance(value, str | bytes | bool | np.bool_) or np.iscomplexobj(value):
        bound = math.nan
    else:
        try:
            bound = float(value)
        except (TypeError, ValueError):
            bound = math.nan
    if math.isnan(bound) or bound <= 1.0:
        raise ParameterError(
            f"max_gain must be a number > 1 (a ratio to the gain at rest; inf disables the "
            f"check), got {value!r}", parameter="max_gain",
        )
    return bound


def _end_values(schedule) -> np.ndarray:
    """The gains before t_i and after t_f, shape (2, m): the equilibria at rest of a
    rest-to-rest reference (the gains may jump at t_i and t_f); where the table has no
    constant there (a reference that keeps moving, a design's joined tables), just outside
    the ends of the table."""
    ends = []
    for constant, t in ((getattr(schedule, "before", None), schedule.t_i),
                        (getattr(schedule, "after", None), schedule.t_f)):
        if constant is None:
            constant = schedule.values(np.array([t]))[0]
        ends.append(np.asarray(constant, dtype=float))
    return np.stack(ends)


def gain_peaks(schedule, names) -> tuple[GainPeak, ...]:
    """Peaks of the gains tabulated in a :class:`bbtool.base.schedule.Schedule` (or any table
    with ``t_i``, ``t_f`` and ``values``), by name.

    Parameters
    ----------
    schedule : Schedule
        The gains' table.
    names : sequence of str
        The gains' names, in the table's column order.

    Returns
    -------
    tuple of GainPeak
        One peak per gain.
    """
    t = np.linspace(schedule.t_i, schedule.t_f, PEAK_POINTS)
    values = schedule.values(t)
    at_rest = np.max(np.abs(_end_values(schedule)), axis=0)
    peaks = []
    for j, name in enumerate(names):
        i = int(np.argmax(np.abs(values[:, j])))
        value = float(values[i, j])
        ref = float(at_rest[j])
        if ref > 0.0:
            ratio = abs(value) / ref
        else:
            ratio = math.inf if value != 0.0 else 0.0
        peaks.append(GainPeak(name, value, float(t[i]), ref, ratio))
    return tuple(peaks)


def check_gain_bound(
    schedule, names, max_gain: float, what: str, design: str, *, smoother_helps: bool = True
) -> None:
    """Raise :class:`~bbtool.base.errors.GainBoundError` if a gain's peak ratio exceeds
    ``max_gain``.

    The message names the gain, its peak value and time, its value at rest, the ratio and
    the bound, and says what helps (a smoother psi only where ``smoother_helps``: the
    5-state LTV placement needs more derivatives of r* than a smoother psi can make
    continuous at t_i before the augmented pair loses its uniform controllability).

    Parameters
    ----------
    schedule : Schedule
        The gains' table.
    names : sequence of str
        The gains' names, in the table's column order.
    max_gain : float
        The bound on the ratio of each gain's peak to its value at rest.
    what : str
        The gain schedule's name, for the message.
    design : str
        The design's name, for the message.
    smoother_helps : bool, optional
        Whether the message suggests a smoother psi.
    """
    bound = validate_max_gain(max_gain)
    worst = max(gain_peaks(schedule, names), key=lambda p: p.ratio)
    if worst.ratio <= bound:
        return
    unit = GAIN_UNITS.get(worst.name, "")
    smoother = ", a smoother psi" if smoother_helps else ""
    advice = f"a longer maneuver (larger t_f - t_i){smoother}, other poles"
    advice += " or the paper's design (--design paper)" if design != "paper" else ""
    raise GainBoundError(
        f"{what} gives gains too large to use: {worst.name} reaches {worst.value:.6g} {unit} "
        f"at t = {worst.time:.6g} s, {worst.ratio:.4g} times its value at rest "
        f"({worst.at_rest:.6g} {unit}), above the bound max_gain = {bound:g}; try {advice}"
    )
