"""Validated, immutable parameters of the plant and of the rest-to-rest maneuver.

Defaults are the values of section 3.1 of the paper (g is not printed there; the
standard 9.81 m/s^2 is used).  Every field is checked on construction; an invalid
value raises :class:`bbtool.base.errors.ParameterError` naming the field and its valid range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

from .errors import ParameterError
from .validate import count, real_number

__all__ = [
    "PlantParameters", "Maneuver", "PAPER_PLANT", "PAPER_MANEUVER", "DEFAULT_T_END",
    "DEFAULT_SAMPLES",
]


def _positive_finite(owner: str, name: str, value: Any) -> float:
    return real_number(value, f"{owner}.{name}", positive=True, parameter=name)


def _finite(owner: str, name: str, value: Any) -> float:
    return real_number(value, f"{owner}.{name}", parameter=name)


@dataclass(frozen=True)
class PlantParameters:
    """Physical parameters of the ball and beam, eq. (1)-(2).

    Parameters
    ----------
    m : float
        Mass of the ball [kg] (> 0).
    R : float
        Radius of the ball [m] (> 0).
    J : float
        Moment of inertia of the beam about its pivot [kg m^2] (> 0).
    J_B : float
        Moment of inertia of the ball about its centre [kg m^2] (> 0).
    g : float
        Gravitational acceleration [m/s^2] (> 0).
    beam_length : float
        Half-length L of the beam [m] (> 0; default 1 m): the ball is on the beam while
        |r| < L.  L enters no equation of the paper; it is where the model stops holding,
        so a run whose ball reaches |r| = L has diverged (:mod:`bbtool.sim.divergence`).  The
        paper prints L = 0.5 m but starts its ball at r_init = 0.8 m; 1 m holds every
        scenario of the paper.  It is a field of the plant, not of a simulation, because
        it is a property of the physical beam: it travels with the plant through
        configuration files (``beam_length`` in ``[plant]``), scenarios and loops.
    """

    m: float = 0.11
    R: float = 0.015
    J: float = 1e-2
    J_B: float = 1e-5
    g: float = 9.81
    beam_length: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(
                self, f.name, _positive_finite("PlantParameters", f.name, getattr(self, f.name))
            )
        # Each field may be fine on its own while a combination the equations use is not
        # representable (R = 1e-300 makes R^2 underflow to 0): refuse that too.
        try:
            derived = {
                "1 + J_B/(m R^2)": self.inertia_ratio,
                "m + J_B/R^2": self.translational_inertia,
                "m g": self.m * self.g,
                "J + J_B": self.J + self.J_B,
            }
        except (ZeroDivisionError, OverflowError):  # R^2 underflows to 0 or overflows
            derived = {"1 + J_B/(m R^2)": math.inf}
        for label, value in derived.items():
            if not math.isfinite(value):
                raise ParameterError(
                    f"PlantParameters: {label} is not a finite number in double precision "
                    f"for m = {self.m:g} kg, "
                    f"R = {self.R:g} m, J = {self.J:g} kg m^2, J_B = {self.J_B:g} kg m^2, "
                    f"g = {self.g:g} m/s^2; choose values of physically sensible magnitude"
                )

    @property
    def translational_inertia(self) -> float:
        """m + J_B/R^2 [kg], the (1,1) entry of D(q) in eq. (2)."""
        return self.m + self.J_B / self.R**2

    @property
    def inertia_ratio(self) -> float:
        """1 + J_B/(m R^2) [-], the factor of eq. (6)."""
        return 1.0 + self.J_B / (self.m * self.R**2)

    def replace(self, **changes: float) -> PlantParameters:
        """A copy with some fields changed (validated again).

        Parameters
        ----------
        **changes : float
            New values of fields, by name (``m=0.12`` [kg], ...).

        Returns
        -------
        PlantParameters
            The copy.
        """
        return replace(self, **changes)


@dataclass(frozen=True)
class Maneuver:
    """The rest-to-rest transfer of section 3: from (r_init, 0) at t_i to (r_final, 0) at t_f.

    Parameters
    ----------
    r_init : float
        Initial ball position [m] (finite).
    r_final : float
        Final ball position [m] (finite).  The paper excludes maneuvers through the
        singular origin r = 0; the planners that divide by r* refuse them.
    t_i : float
        Start of the maneuver [s] (finite).
    t_f : float
        End of the maneuver [s] (finite, > t_i).
    smoothness : int or None
        Which spline psi interpolates the maneuver.  ``None`` (default) is eq. (5)
        exactly; an integer n >= 1 is the symmetric polynomial of degree 2n + 1 whose
        derivatives 1..n vanish at both ends (see :func:`bbtool.paper.references.psi_polynomial`).
    """

    r_init: float = 0.8
    r_final: float = 0.3
    t_i: float = 2.0
    t_f: float = 5.5
    smoothness: int | None = None

    def __post_init__(self) -> None:
        for name in ("r_init", "r_final", "t_i", "t_f"):
            object.__setattr__(self, name, _finite("Maneuver", name, getattr(self, name)))
        if self.t_f <= self.t_i:
            raise ParameterError(
                f"Maneuver.t_f must be greater than t_i = {self.t_i:g} s, got t_f = {self.t_f:g} s"
            )
        if not math.isfinite(self.t_f - self.t_i):
            raise ParameterError(
                f"Maneuver: the duration t_f - t_i must be a finite number of seconds, got "
                f"t_i = {self.t_i:g} s and t_f = {self.t_f:g} s"
            )
        s = self.smoothness
        if s is not None:
            try:
                s = count(s, "Maneuver.smoothness", 1)
            except ParameterError:
                raise ParameterError(
                    f"Maneuver.smoothness must be None (eq. (5)) or an integer >= 1, got {s!r}",
                    parameter="smoothness",
                ) from None
            object.__setattr__(self, "smoothness", s)

    @property
    def duration(self) -> float:
        """t_f - t_i [s]."""
        return self.t_f - self.t_i

    @property
    def reaches_origin(self) -> bool:
        """True when r*(t) = 0 somewhere (psi is monotone, so iff 0 lies in [r_init, r_final])."""
        return min(self.r_init, self.r_final) <= 0.0 <= max(self.r_init, self.r_final)

    @property
    def distance(self) -> float:
        """r_final - r_init [m] (signed)."""
        return self.r_final - self.r_init

    def replace(self, **changes: Any) -> Maneuver:
        """A copy with some fields changed (validated again).

        Parameters
        ----------
        **changes : float
            New values of fields, by name (``t_f=6.0`` [s], ...).

        Returns
        -------
        Maneuver
            The copy.
        """
        return replace(self, **changes)


#: Default end of the output horizon [0, t_end] [s] (the paper's figures span 0..8 s).
DEFAULT_T_END = 8.0

#: Default number of output samples on [0, t_end] (0.01 s apart for t_end = 8 s).
DEFAULT_SAMPLES = 801

PAPER_PLANT = PlantParameters()
PAPER_MANEUVER = Maneuver()
