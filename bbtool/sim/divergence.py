"""When a closed-loop run has diverged: the ball left the beam, the beam stood vertical, or
the state stopped being a number.

The model of eq. (1)-(2) describes a ball rolling on a beam of half-length L (the beam
extends from -L to L about the pivot, :attr:`bbtool.parameters.PlantParameters.beam_length`,
default :data:`DEFAULT_BEAM_LENGTH` = 1 m).  A run has *diverged* at the first time t at
which

* |r(t)| >= L: the ball has left the beam (eq. (1)-(2) no longer apply), or
* |theta(t)| >= pi/2: the beam is vertical and the model meaningless, or
* the state is not finite (or the integrator's step size collapses).

:class:`DivergenceCriterion` holds the two limits and is the one place where the criterion
and its messages live: the single runs of :func:`bbtool.diagram.simulate` (a terminal
``solve_ivp`` event, :class:`DivergenceEvent`) and the batch runs of
:func:`bbtool.sim.batch.simulate_batch` (a root search on the dense output of each step) both
evaluate :meth:`DivergenceCriterion.margin` and word the outcome with
:meth:`DivergenceCriterion.cause` and :func:`divergence_sentence`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = [
    "DEFAULT_BEAM_LENGTH",
    "THETA_LIMIT",
    "NON_FINITE",
    "STEP_COLLAPSE",
    "DivergenceCriterion",
    "DivergenceEvent",
    "divergence_sentence",
]

#: Default half-length of the beam [m]: it holds every scenario of the paper (whose
#: printed L = 0.5 m contradicts its own r_init = 0.8 m).
DEFAULT_BEAM_LENGTH = 1.0

#: Largest beam angle [rad] before a run counts as diverged (the beam is vertical).
THETA_LIMIT = math.pi / 2

#: Cause of a divergence whose state became NaN or infinite.
NON_FINITE = "the state became non-finite"

#: Cause of a batch member whose step size collapsed (see :mod:`bbtool.sim.batch`).
STEP_COLLAPSE = "the step size collapsed below the spacing of floating-point times"


def divergence_sentence(t: float, cause: str) -> str:
    """``"diverged at t = ... s: <cause>"``, the sentence of ``resp.divergence``."""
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
        """
        x = np.asarray(x, dtype=float)
        with np.errstate(invalid="ignore"):
            return np.minimum(self.beam_length - np.abs(x[0]), self.theta_limit - np.abs(x[2]))

    def margin_into(self, x: np.ndarray, out: np.ndarray, tmp: np.ndarray) -> np.ndarray:
        """:meth:`margin` of a batch of states ``x`` (n, M), written into ``out`` (M,)
        (``tmp`` (M,) is scratch): the same values, without allocating."""
        with np.errstate(invalid="ignore"):
            np.abs(x[0], out=out)
            np.subtract(self.beam_length, out, out=out)
            np.abs(x[2], out=tmp)
            np.subtract(self.theta_limit, tmp, out=tmp)
            return np.minimum(out, tmp, out=out)

    def inside(self, x) -> bool | np.ndarray:
        """True where ``x`` is a meaningful state: finite and strictly within both limits."""
        x = np.asarray(x, dtype=float)
        finite = np.all(np.isfinite(x), axis=0)
        with np.errstate(invalid="ignore"):
            return finite & (self.margin(x) > 0)

    def cause(self, x) -> str:
        """Why the state ``x`` (shape (n,)) is not :meth:`inside`, as a phrase."""
        x = np.asarray(x, dtype=float)
        if not np.all(np.isfinite(x)):
            return NON_FINITE
        if abs(x[0]) >= self.beam_length:
            return f"|r| reached the beam-end limit {self.beam_length:g} m (the ball left the beam)"
        return f"|theta| reached {self.theta_limit:.4g} rad"

    def as_dict(self) -> dict[str, float]:
        """The criterion as JSON reports it."""
        return {"beam_length": self.beam_length, "theta_limit": self.theta_limit}


class DivergenceEvent:
    """Terminal ``solve_ivp`` event of :func:`bbtool.diagram.simulate`: the criterion's
    margin on the loop's state (r and theta are its first and third entries; every entry
    must be finite).

    After the run, :attr:`time` is the divergence time [s] (None if it did not diverge)
    and :meth:`reason` the sentence of ``resp.divergence``.
    """

    terminal = True
    direction = 0

    def __init__(self, criterion: DivergenceCriterion) -> None:
        self.criterion = criterion
        self.time: float | None = None
        self.cause = ""

    def __call__(self, t, x) -> float:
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
        return -1.0

    def reason(self) -> str | None:
        if self.time is None:
            return None
        return divergence_sentence(self.time, self.cause)
