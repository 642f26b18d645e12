"""The designs by name and the weights of the Riccati designs, with their defaults.

A light module (numpy and :mod:`bbtool.base` only): the command line builds its choices
and help texts from it without importing the designs themselves.

* :data:`DESIGNS` -- the gain designs, ``"paper"`` (the frozen-time closed forms of
  sections 4.1-4.2), ``"ltv"`` (exact LTV pole placement) and ``"lqr"`` (the time-varying
  LQR and Kalman-Bucy filter of :mod:`bbtool.design.lqr`);
* :class:`LQRWeights`, :class:`KalmanWeights` -- the weights of ``"lqr"``, diagonal, in
  the units of x = (r, r_dot, theta, theta_dot) = (m, m/s, rad, rad/s) and tau (N m),
  with the defaults :data:`DEFAULT_LQR_Q`, :data:`DEFAULT_LQR_R`, :data:`DEFAULT_LQR_QI`,
  :data:`DEFAULT_KALMAN_W`, :data:`DEFAULT_KALMAN_V`;
* :func:`design_weights` -- the weights of a design from its values by name (``lqr_q``,
  ``lqr_r``, ``lqr_qi``, ``kalman_w``, ``kalman_v``, ``kalman_wd``), refusing values that
  the design cannot use.

Errors name the argument as it is spelled here (``lqr_q``) and carry it as
``BBToolError.parameter``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.errors import ParameterError
from ..base.validate import real_number

__all__ = [
    "DESIGNS",
    "DEFAULT_LQR_Q",
    "DEFAULT_LQR_R",
    "DEFAULT_LQR_QI",
    "DEFAULT_KALMAN_W",
    "DEFAULT_KALMAN_V",
    "DEFAULT_KALMAN_V_THETA",
    "DEFAULT_KALMAN_WD",
    "DEFAULT_DISTURBANCE_POLE",
    "WEIGHT_PARAMETERS",
    "LQRWeights",
    "KalmanWeights",
    "design_weights",
]

#: The fifth observer pole, of the disturbance state (designs paper and ltv) [1/s].
DEFAULT_DISTURBANCE_POLE = -3.0

#: The gain designs: the paper's frozen-time closed forms, exact LTV placement, the LQR.
DESIGNS = ("paper", "ltv", "lqr")

#: Diagonal of Q: weights of r [1/m^2], r_dot [s^2/m^2], theta [1/rad^2], theta_dot [s^2/rad^2].
DEFAULT_LQR_Q = (100.0, 10.0, 10.0, 1.0)
#: R: weight of u_delta = tau - tau* [1/(N m)^2].
DEFAULT_LQR_R = 10.0
#: Q_I: weight of the integral z of r - r* [1/(m^2 s^2)] with integral action
#: (:func:`bbtool.design.lqr.integral_lqr_design`; see
#: :data:`bbtool.design.lqr.WEIGHT_RATIONALE`).
DEFAULT_LQR_QI = 1000.0
#: Diagonal of W: process-noise intensities of (r, r_dot, theta, theta_dot) equations.
DEFAULT_KALMAN_W = (1.0, 1.0, 10.0, 10.0)
#: V: measurement-noise intensity of r [m^2 s].
DEFAULT_KALMAN_V = 3e-3
#: Measurement-noise intensity of the angle, v_theta [rad^2 s], for the observer that reads
#: r and theta (:mod:`bbtool.design.rig_observer`).
DEFAULT_KALMAN_V_THETA = 3e-2
#: Intensity of the disturbance's random walk, w_d [(N m)^2 / s], of the extended-state
#: observer (:mod:`bbtool.design.rig_observer`).
DEFAULT_KALMAN_WD = 1.0

#: The weights' names, those of the LQR and those of the Kalman-Bucy filter.
WEIGHT_PARAMETERS = {"lqr": ("lqr_q", "lqr_r", "lqr_qi"),
                     "kalman": ("kalman_w", "kalman_v", "kalman_wd")}


def _diagonal(values, parameter: str, name: str) -> tuple:
    """4 finite numbers >= 0 (a diagonal weight), else a ParameterError naming ``parameter``."""
    expected = f"{parameter} ({name}) must be 4 numbers, one per state r, r_dot, theta, theta_dot"
    if values is None or isinstance(values, str | bytes) or np.ndim(values) != 1:
        raise ParameterError(f"{expected}; got {values!r}", parameter=parameter)
    if len(values) != 4:
        raise ParameterError(f"{expected}; got {len(values)}", parameter=parameter)
    values = tuple(real_number(v, f"{parameter} ({name}): every entry", parameter=parameter)
                   for v in values)
    for v in values:
        if v < 0.0:
            raise ParameterError(
                f"{parameter} ({name}): every entry must be a finite number >= 0, got {v!r}",
                parameter=parameter,
            )
    return values


def _positive(value, parameter: str, name: str) -> float:
    return real_number(value, f"{parameter} ({name})", positive=True, parameter=parameter)


@dataclass(frozen=True)
class LQRWeights:
    """Weights of the LQR cost integral (x_delta^T diag(q) x_delta + r u_delta^2) dt.

    Parameters
    ----------
    q : sequence of 4 float
        Diagonal of Q, entries >= 0 in the units of (r, r_dot, theta, theta_dot)^-2
        [1/m^2, s^2/m^2, 1/rad^2, s^2/rad^2].  A zero entry leaves a state unweighted
        (allowed when the rest points stay detectable).  Default :data:`DEFAULT_LQR_Q`.
    r : float
        R > 0, the weight of u_delta = tau - tau* [1/(N m)^2] (default
        :data:`DEFAULT_LQR_R`).
    qi : float, optional
        Q_I > 0 [1/(m^2 s^2)], the weight of the integral z of r - r*: asks for integral
        action (:func:`bbtool.design.lqr.integral_lqr_design`, cost integral
        (x_delta^T diag(q) x_delta + qi z^2 + r u_delta^2) dt); None (the default): none.

    Raises
    ------
    ParameterError
        A weight that is not a finite number in its range (naming ``lqr_q``, ``lqr_r`` or
        ``lqr_qi``).
    """

    q: tuple = DEFAULT_LQR_Q
    r: float = DEFAULT_LQR_R
    qi: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "q", _diagonal(self.q, "lqr_q", "LQR state weight Q"))
        object.__setattr__(self, "r", _positive(self.r, "lqr_r", "LQR input weight R"))
        if self.qi is not None:
            qi = _positive(self.qi, "lqr_qi", "LQR weight Q_I of the integral of r - r*")
            object.__setattr__(self, "qi", qi)

    @property
    def integral_diagonal(self) -> tuple:
        """diag(Q, Q_I) of the 5-state LQR with integral action (Q_I default
        :data:`DEFAULT_LQR_QI` when ``qi`` is None)."""
        return (*self.q, DEFAULT_LQR_QI if self.qi is None else self.qi)


@dataclass(frozen=True)
class KalmanWeights:
    """Noise intensities of the Kalman-Bucy filter: W = diag(w) (process), V = v (of r).

    Parameters
    ----------
    w : sequence of 4 float
        Entries >= 0, intensities of white noise entering the equations of
        (r, r_dot, theta, theta_dot) (default :data:`DEFAULT_KALMAN_W`).
    v : float or sequence of 2 float
        > 0 [m^2 s], the intensity of the noise on the measured ball position (or two, of
        r [m^2 s] and theta [rad^2 s], for the observer that reads both; default
        :data:`DEFAULT_KALMAN_V`).
    wd : float, optional
        Intensity w_d > 0 of the disturbance's random walk [(N m)^2 / s] of the
        extended-state observer (:mod:`bbtool.design.rig_observer`; None: its default,
        :data:`DEFAULT_KALMAN_WD`).

    Raises
    ------
    ParameterError
        A weight that is not a finite number in its range (naming ``kalman_w``,
        ``kalman_v`` or ``kalman_wd``).
    """

    w: tuple = DEFAULT_KALMAN_W
    v: float = DEFAULT_KALMAN_V
    wd: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "w", _diagonal(self.w, "kalman_w", "Kalman process noise W"))
        name = "Kalman measurement noise V"
        if np.ndim(self.v) == 0:
            v = _positive(self.v, "kalman_v", name)
        else:  # one intensity per measured signal (r [m^2 s], theta [rad^2 s])
            v = tuple(_positive(x, "kalman_v", name) for x in self.v)
            if len(v) not in (1, 2):
                raise ParameterError(
                    f"kalman_v takes one value per measured signal (r, or r theta), got "
                    f"{len(v)}", parameter="kalman_v"
                )
            v = v[0] if len(v) == 1 else v
        object.__setattr__(self, "v", v)
        if self.wd is not None:
            object.__setattr__(self, "wd", _positive(
                self.wd, "kalman_wd", "Kalman disturbance intensity w_d"))

    def channels(self, p: int) -> tuple:
        """V's diagonal for ``p`` measured signals: (v_r,) or (v_r, v_theta) (v_theta
        defaults to :data:`DEFAULT_KALMAN_V_THETA`).

        Parameters
        ----------
        p : {1, 2}
            Number of measured signals (r, or r and theta).

        Returns
        -------
        tuple of float
            The intensities [m^2 s, rad^2 s].
        """
        v = (self.v,) if np.ndim(self.v) == 0 else tuple(self.v)
        if p == 1:
            if len(v) != 1:
                raise ParameterError(
                    f"kalman_v: {len(v)} values for 1 measured signal (measure r)",
                    parameter="kalman_v",
                )
            return v
        return v if len(v) == 2 else (v[0], DEFAULT_KALMAN_V_THETA)

    @property
    def disturbance_intensity(self) -> float:
        """w_d, or its default :data:`DEFAULT_KALMAN_WD`."""
        return DEFAULT_KALMAN_WD if self.wd is None else self.wd


def design_weights(design: str = "paper", *, observer: bool = True, **values):
    """(LQRWeights, KalmanWeights) of ``design`` from weights by name, or (None, None).

    ``values`` are the weights given, by the names of :data:`WEIGHT_PARAMETERS` (None
    meaning not given): for ``design="lqr"`` the missing ones take their defaults; the
    other designs place poles and take no weights, so a weight given to them is a
    ParameterError rather than ignored, as is a Kalman weight without an ``observer``
    (state feedback).  ``lqr_qi`` asks for integral action.

    Parameters
    ----------
    design : {"paper", "ltv", "lqr"}
        The gain design (:data:`DESIGNS`).
    observer : bool
        Whether the loop has an observer (a Kalman weight is refused without one).
    **values
        ``lqr_q``, ``lqr_r``, ``lqr_qi``, ``kalman_w``, ``kalman_v``, ``kalman_wd`` (see
        :class:`LQRWeights`, :class:`KalmanWeights`); None: not given.

    Returns
    -------
    tuple
        ``(LQRWeights, KalmanWeights)`` for ``"lqr"``, else ``(None, None)``.

    Raises
    ------
    ParameterError
        An unknown weight name, a weight the design cannot use, or a bad value.

    Examples
    --------
    >>> lqr, kalman = design_weights("lqr", lqr_r=5.0)
    >>> lqr.q, lqr.r, kalman.v
    ((100.0, 10.0, 10.0, 1.0), 5.0, 0.003)
    >>> design_weights("paper")
    (None, None)
    """
    from ..base.validate import choice

    choice(design, "design", DESIGNS)
    known = WEIGHT_PARAMETERS["lqr"] + WEIGHT_PARAMETERS["kalman"]
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ParameterError(
            f"unknown weight {unknown[0]!r}; the weights are {', '.join(known)}",
            parameter=unknown[0],
        )
    given = {name: value for name, value in values.items() if value is not None}
    if design != "lqr":
        for name in known:
            if name in given:
                hint = (" (integral action with it takes its pole instead, integral_pole)"
                        if name == "lqr_qi" else "")
                raise ParameterError(
                    f"{name} weights the design 'lqr' and cannot apply to design "
                    f"{design!r}{hint}", parameter=name,
                )
        return None, None
    if not observer:
        for name in WEIGHT_PARAMETERS["kalman"]:
            if name in given:
                raise ParameterError(
                    f"{name} weights the Kalman-Bucy observer: it applies to output feedback "
                    "only", parameter=name,
                )
    lqr = LQRWeights(given.get("lqr_q", DEFAULT_LQR_Q), given.get("lqr_r", DEFAULT_LQR_R),
                     given.get("lqr_qi"))
    kalman = KalmanWeights(given.get("kalman_w", DEFAULT_KALMAN_W),
                           given.get("kalman_v", DEFAULT_KALMAN_V), given.get("kalman_wd"))
    return lqr, kalman
