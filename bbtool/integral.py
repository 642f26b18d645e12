"""Integral action: the feedback of section 4.1 augmented with the integral of r - r*.

A wrong model leaves a steady tracking error: with m = 0.105 kg on the rig instead of
the design's 0.11 kg the gravity compensation tau* = m g r* is wrong and the ball settles
at 0.14 m instead of 0.3 m.  Adding the state z' = r_measured - r*(t) to the linearized
system of eq. (8),

    d/dt (dx, z) = A_a(t) (dx, z) + b_a(t) (tau - tau*),
    A_a = [[A(t), 0], [e_1^T, 0]],   b_a = [b(t); 0],

and placing the five poles (p_1..p_4 of the design, and one more pole P) by frozen-time
Ackermann (:func:`bbtool.feedback.frozen_ackermann_gains`, the route of the paper's
closed forms in section 4.1 with n = 5) gives

    tau = tau*(t) - k(t)^T (x - x*(t)) - k_I(t) z,

which removes constant errors of that kind: at rest, z' = 0 forces r = r*.  The gains
are tabulated like k(t) (:class:`bbtool.schedule.Schedule`); the tests verify
det(lambda I - A_a(t) + b_a(t) k_a(t)^T) = prod (lambda - p_i) along the nominal.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ParameterError
from .feedback import frozen_ackermann_gains
from .ltv import BallBeamLTV
from .planning import NOMINAL_SIGNALS, NominalTrajectory
from .poles import PAPER_POLES, characteristic_coefficients
from .schedule import Schedule

__all__ = [
    "INTEGRAL_STATE",
    "IntegralFeedback",
    "augmented_pair",
    "check_integral_design",
    "integral_feedback_block",
]

#: Name of the integrator's state, the integral of r_measured - r* [m s].
INTEGRAL_STATE = "r_error_integral"


def check_integral_design(design: str) -> None:
    """Integral action exists for the paper's design only: ParameterError for the others.

    The five gains come from frozen-time placement of the augmented system, the
    paper's route of section 4.1; with ``design="ltv"`` that would silently replace the
    LTV placement of k1..k4 by frozen-time gains, and ``design="lqr"`` has no weight for
    the integral state (its Riccati equation is that of the 4-state system), so both are
    refused rather than answered with another design.
    """
    missing = {
        "lqr": "the LQR has no weight for the integral state (its Riccati equation is the "
        "4-state one)",
        "ltv": "there is no LTV placement of the 5-state system",
    }
    if design != "paper":
        raise ParameterError(
            f"integral action (--integral) is designed by frozen-time pole placement of the "
            f"5-state system, with design 'paper' only; for design {design!r} "
            f"{missing.get(design, 'it has no integral counterpart')}: use --design paper "
            f"with --integral"
        )


def augmented_pair(model: BallBeamLTV, t) -> tuple[np.ndarray, np.ndarray]:
    """(A_a(t), b_a(t)) of the system augmented with z' = r - r*: shapes (..., 5, 5), (..., 5)."""
    A, b = model.derivatives(t, 0)
    A, b = A[0], b[0]
    A_a = np.zeros((*A.shape[:-2], 5, 5))
    A_a[..., :4, :4] = A
    A_a[..., 4, 0] = 1.0
    b_a = np.zeros((*b.shape[:-1], 5))
    b_a[..., :4] = b
    return A_a, b_a


class IntegralFeedback:
    """The gains k_a(t) = (k1..k4, k_I) of the augmented design along a nominal.

    Parameters
    ----------
    nominal : NominalTrajectory
    poles : 4 numbers
        The poles of the design without integral action (default all at -2).
    integral_pole : float
        The fifth closed-loop pole P [1/s] (real, negative).
    """

    def __init__(self, nominal: NominalTrajectory, poles=PAPER_POLES, integral_pole=-2.0):
        try:
            pole = float(integral_pole)
        except (TypeError, ValueError):
            raise ParameterError(
                f"the integral pole must be a negative real number, got {integral_pole!r}"
            ) from None
        if not (math.isfinite(pole) and pole < 0.0):
            raise ParameterError(
                f"the integral pole must be a negative real number [1/s], got {integral_pole!r}"
            )
        self.nominal = nominal
        self.poles = (*tuple(complex(p) for p in poles), complex(pole))
        self.integral_pole = pole
        self.coefficients = characteristic_coefficients(self.poles, 5, "poles with integral")
        self.model = BallBeamLTV(nominal)
        self.schedule = Schedule.build(self.gains, nominal.reference)

    def gains(self, t) -> np.ndarray:
        """(k1, k2, k3, k4, k_I): shape (5,) for a scalar t, (N, 5) for N times."""
        A_a, b_a = augmented_pair(self.model, t)
        return frozen_ackermann_gains(A_a, b_a, self.coefficients)


def integral_feedback_block(feedback: IntegralFeedback, *, measured, name: str = "controller"):
    """The controller with integral action as an IO system with the state z [m s].

    Inputs: the state it feeds back (``measured``: the plant's, or the observer's
    estimate), the nominal :data:`NOMINAL_SIGNALS` and ``r_measured``; z' = r_measured
    - r*, output tau = tau* - k^T (x - x*) - k_I z [N m].
    """
    import control as ct

    gains = feedback.schedule
    measured = tuple(measured)
    extra = [] if "r_measured" in measured else ["r_measured"]
    i = measured.index("r_measured") if not extra else 9

    def updfcn(t, x, u, params):
        return u[i : i + 1] - u[4:5]

    def outfcn(t, x, u, params):
        k1, k2, k3, k4, k_i = gains(t).tolist()
        tau = (
            u[8]
            - k1 * (u[0] - u[4])
            - k2 * (u[1] - u[5])
            - k3 * (u[2] - u[6])
            - k4 * (u[3] - u[7])
            - k_i * x[0]
        )
        return np.asarray(tau, dtype=float).reshape(1, *np.shape(tau))

    return ct.nlsys(
        updfcn,
        outfcn,
        inputs=[*measured, *NOMINAL_SIGNALS, *extra],
        outputs=["tau"],
        states=[INTEGRAL_STATE],
        name=name,
    )
