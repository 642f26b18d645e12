"""Integral action: the feedback of section 4.1 augmented with the integral of r - r*.

A wrong model leaves a steady tracking error: with m = 0.105 kg on the rig instead of
the design's 0.11 kg the gravity compensation tau* = m g r* is wrong and the ball settles
at 0.14 m instead of 0.3 m.  Adding the state z' = r_measured - r*(t) to the linearized
system of eq. (8),

    d/dt (dx, z) = A_a(t) (dx, z) + b_a(t) (tau - tau*),
    A_a = [[A(t), 0], [e_1^T, 0]],   b_a = [b(t); 0],

(:class:`AugmentedLTV`, n = 5) and designing the five gains k_a = (k1..k4, k_I) for it
gives

    tau = tau*(t) - k(t)^T (x - x*(t)) - k_I(t) z,

which removes constant errors of that kind: at rest, z' = 0 forces r = r*.  The three
designs of :data:`bbtool.design.weights.DESIGNS`, each the 4-state one with n = 5:

``"paper"`` -- frozen-time Ackermann (:func:`bbtool.design.feedback.frozen_ackermann_gains`, the
    route of the paper's closed forms in section 4.1): det(lambda I - A_a(t) + b_a(t)
    k_a(t)^T) = prod (lambda - p_i) over p_1..p_4 and the integral pole P at every t.
``"ltv"`` -- exact LTV pole placement (:func:`bbtool.design.feedback.ltv_state_gains` on the
    Silverman-Meadows matrix of (A_a, b_a)): the closed loop is Lyapunov-equivalent to the
    companion matrix of the same polynomial.  Needs (A_a, b_a) uniformly controllable on
    the whole horizon (:func:`bbtool.design.gain_schedule.require_uniform_rank`).
``"lqr"`` -- the time-varying LQR of the augmented system
    (:func:`bbtool.design.lqr.integral_lqr_design`) with the weight Q_I of z next to Q and R
    (:class:`bbtool.design.weights.LQRWeights` ``qi``); it places no poles, so P has no role.

The gains are tabulated like k(t) (:class:`bbtool.base.schedule.Schedule`, columns
k1, k2, k3, k4, k_I), the table every simulation path reads.
"""

from __future__ import annotations

import numpy as np

from ..base.errors import ParameterError
from ..base.poles import PAPER_POLES, characteristic_coefficients
from ..base.schedule import Schedule
from ..base.validate import choice, instance_of, real_number
from ..paper.ltv import BallBeamLTV, padded_stacks
from ..paper.planning import NominalTrajectory
from .feedback import DESIGNS, frozen_ackermann_gains, ltv_state_gains
from .gain_bound import DEFAULT_MAX_GAIN, validate_max_gain
from .gain_schedule import GainSchedule, require_uniform_rank

__all__ = [
    "INTEGRAL_STATE",
    "INTEGRAL_GAIN_NAMES",
    "DEFAULT_INTEGRAL_POLE",
    "AugmentedLTV",
    "IntegralFeedback",
    "augmented_pair",
    "augmented_stacks",
    "check_integral_design",
]

#: Name of the integrator's state, the integral of r_measured - r* [m s].
INTEGRAL_STATE = "r_error_integral"

#: The five gains of the augmented design, in the order of the schedule's columns.
INTEGRAL_GAIN_NAMES = ("k1", "k2", "k3", "k4", "k_I")

#: The integral pole P [1/s] of the pole-placement designs when none is given.
DEFAULT_INTEGRAL_POLE = -2.0


def check_integral_design(design: str, integral_pole=None, lqr_integral: bool = False) -> None:
    """Say (ParameterError) when integral action is asked for in a way ``design`` cannot use.

    The pole-placement designs ``paper`` and ``ltv`` take the fifth pole P
    (``integral_pole``, ``--integral P``); the ``lqr`` design places no poles and weights
    the integral state instead (``lqr_integral``: :class:`bbtool.design.weights.LQRWeights` with
    ``qi``, ``--lqr-qi Q_I``), so a pole given to it is refused rather than ignored.

    Parameters
    ----------
    design : {"paper", "ltv", "lqr"}
        The gain design.
    integral_pole : float, optional
        The fifth pole P [1/s] asked for.
    lqr_integral : bool
        Whether the LQR weights ask for integral action (``qi`` given).

    Raises
    ------
    ParameterError
        An unknown design, a pole given to ``lqr``, or LQR integral weights given to another
        design.
    """
    choice(design, "design", DESIGNS)
    if design == "lqr" and integral_pole is not None:
        raise ParameterError(
            "integral_pole places a fifth pole, but the lqr design places no poles: for "
            "integral action with design 'lqr' give the weight of the integral state instead, "
            "lqr_qi [1/(m^2 s^2)]", parameter=("integral_pole", "lqr_qi"),
        )
    if design != "lqr" and lqr_integral:
        raise ParameterError(
            f"lqr_qi, the weight Q_I of the integral state, is for design 'lqr'; with "
            f"design {design!r} integral action takes its pole, integral_pole",
            parameter=("lqr_qi", "integral_pole"),
        )


def augmented_stacks(A_d: np.ndarray, b_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Derivative stacks of (A_a, b_a) from those of (A, b) of eq. (8).

    ``A_d`` (K+1, ..., 4, 4) and ``b_d`` (K+1, ..., 4) -> (K+1, ..., 5, 5) and
    (K+1, ..., 5): A_a = [[A, 0], [e_1^T, 0]] (the 1 is constant: it appears in the
    value only, not in the derivatives), b_a = [b; 0].

    Parameters
    ----------
    A_d : ndarray, shape (K+1, ..., 4, 4)
        Derivatives of A(t), order 0 to K.
    b_d : ndarray, shape (K+1, ..., 4)
        Derivatives of b(t).

    Returns
    -------
    tuple of (ndarray, ndarray)
        The stacks of A_a and b_a.
    """
    A_a, b_a = padded_stacks(A_d, b_d, 5)
    A_a[0, ..., 4, 0] = 1.0
    return A_a, b_a


class AugmentedLTV(BallBeamLTV):
    """The augmented LTV system (A_a(t), b_a(t), c_a) along a nominal, n = 5.

    Implements the ``LTVModel`` protocol of :mod:`bbtool.paper.silverman` like
    :class:`bbtool.paper.ltv.BallBeamLTV`, whose exact derivatives (and breakpoints) it extends,
    so the Silverman-Meadows machinery, :func:`bbtool.paper.silverman.uniform_rank` and the LTV
    Ackermann formula apply unchanged; c_a = e_1^T (the measured ball position).

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal along which eq. (2) is linearized.
    """

    n = 5

    def __repr__(self) -> str:
        return f"AugmentedLTV(nominal=<{self.nominal.description}>)"

    def derivatives(self, t, order: int) -> tuple[np.ndarray, np.ndarray]:
        """(A_a stack, b_a stack) to ``order``, from one Taylor propagation of eq. (8).

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int
            Highest derivative.

        Returns
        -------
        tuple of (ndarray, ndarray)
            Shapes (order+1, ..., 5, 5) and (order+1, ..., 5).
        """
        return augmented_stacks(*super().derivatives(t, order))


def augmented_pair(model, t) -> tuple[np.ndarray, np.ndarray]:
    """(A_a(t), b_a(t)) of the system augmented with z' = r - r*: shapes (..., 5, 5), (..., 5).

    ``model`` is an :class:`AugmentedLTV` or the :class:`bbtool.paper.ltv.BallBeamLTV` it extends.

    Parameters
    ----------
    model : AugmentedLTV or BallBeamLTV
        The linearization along the nominal.
    t : float or ndarray
        Times [s].

    Returns
    -------
    tuple of (ndarray, ndarray)
        A_a(t) and b_a(t).
    """
    if not isinstance(model, AugmentedLTV):
        model = AugmentedLTV(model.nominal)
    A, b = model.derivatives(t, 0)
    return A[0], b[0]


def _integral_pole(integral_pole) -> float:
    """P as a float < 0 [1/s] (None: :data:`DEFAULT_INTEGRAL_POLE`); ParameterError otherwise."""
    if integral_pole is None:
        return DEFAULT_INTEGRAL_POLE
    pole = real_number(integral_pole, "the integral pole [1/s]", parameter="integral_pole")
    if not pole < 0.0:
        raise ParameterError(
            f"the integral pole must be a negative real number [1/s], got {integral_pole!r}"
        )
    return pole


class IntegralFeedback(GainSchedule):
    """The gains k_a(t) = (k1..k4, k_I) of the augmented design along a nominal.

    Parameters
    ----------
    nominal : NominalTrajectory
    poles : 4 numbers
        The poles of the design without integral action (default all at -2; unused by
        ``design="lqr"``).
    integral_pole : float, optional
        The fifth closed-loop pole P [1/s] (real, negative; default
        :data:`DEFAULT_INTEGRAL_POLE`) of the designs ``paper`` and ``ltv``; must be
        None for ``lqr``.
    design : {"paper", "ltv", "lqr"}
        Frozen-time placement, exact LTV placement or the LQR of the 5-state system
        (module docstring).
    weights : bbtool.design.weights.LQRWeights, optional
        Q, R and Q_I of ``design="lqr"`` (Q_I default :data:`bbtool.design.weights.DEFAULT_LQR_QI`).
    max_gain : float, optional
        The bound of :mod:`bbtool.design.gain_bound` on every gain's peak relative to its value
        at rest (default 100).

    Raises
    ------
    ParameterError
        A bad pole or design, or a pole given to ``lqr``.
    SingularDesignError
        ``ltv``: the Silverman-Meadows matrix of (A_a, b_a) loses rank on the horizon.
    RiccatiError, GainBoundError
        As for :class:`bbtool.design.feedback.StateFeedback`.


    Examples
    --------
    At rest the frozen-time placement is exact: the characteristic polynomial of
    A_a - b_a k_a^T is that of the poles, here all five at -2, (s + 2)^5:

    >>> import bbtool as bb
    >>> nominal = bb.NominalTrajectory()
    >>> k = IntegralFeedback(nominal, integral_pole=-2.0).gains(0.0)
    >>> A, b = augmented_pair(AugmentedLTV(nominal), 0.0)
    >>> np.poly(A - np.outer(b, k)).round(6).tolist()
    [1.0, 10.0, 40.0, 80.0, 80.0, 32.0]
    """

    design_label = "state-feedback design with integral action"
    gain_names = INTEGRAL_GAIN_NAMES
    _ltv_gains = staticmethod(ltv_state_gains)

    def __init__(
        self,
        nominal: NominalTrajectory,
        poles=PAPER_POLES,
        integral_pole=None,
        design: str = "paper",
        weights=None,
        max_gain=None,
    ):
        check_integral_design(design, integral_pole if design == "lqr" else None)
        instance_of(nominal, "nominal", NominalTrajectory, "a bbtool NominalTrajectory")
        self._check_weights(design, weights)
        self.nominal, self.design = nominal, design
        self.max_gain = validate_max_gain(DEFAULT_MAX_GAIN if max_gain is None else max_gain)
        self.model = AugmentedLTV(nominal)
        if design == "lqr":
            from .lqr import integral_lqr_design

            self.integral_pole, self.poles, self.coefficients = None, None, None
            self.riccati = integral_lqr_design(nominal, weights)
            self.weights = self.riccati.weights
            self.schedule = self.riccati.schedule
        else:
            pole = _integral_pole(integral_pole)
            self.poles = (*tuple(complex(p) for p in poles), complex(pole))
            self.integral_pole = pole
            self.coefficients = characteristic_coefficients(self.poles, 5, "poles with integral")
            if design == "ltv":
                require_uniform_rank(
                    self.model,
                    "controllability",
                    "det of the Silverman-Meadows controllability matrix of the augmented "
                    "pair (A_a, b_a)",
                    "LTV state-feedback design with integral action",
                )
            self.schedule = Schedule.build(self.gains, nominal.reference)
        self.check_gain_bound(self.max_gain)

    def __repr__(self) -> str:
        pole = "" if self.integral_pole is None else f"integral_pole={self.integral_pole:g}, "
        return (
            f"IntegralFeedback({pole}design={self.design!r}, "
            f"nominal=<{self.nominal.description}>)"
        )

    @property
    def smoother_helps(self) -> bool:
        """Whether a smoother psi can lower the gains' peaks: not for the 5-state LTV
        placement, which needs more derivatives of r* than a smoother psi makes continuous
        at t_i before the augmented pair loses its uniform controllability."""
        return self.design != "ltv"

    def _frozen_gains(self, t: np.ndarray) -> np.ndarray:
        """Frozen-time Ackermann on (A_a, b_a) at the times ``t`` (N,), shape (N, 5)."""
        return frozen_ackermann_gains(*augmented_pair(self.model, t), self.coefficients)
