"""Time-varying state feedback, section 4.1.

u_delta = -k(t)^T x_delta, tau = tau*(t) - k(t)^T (x - x*(t)).

Three designs of k(t):

``"paper"`` -- the frozen-time design of the paper: k(t) makes the *instantaneous*
    characteristic polynomial det(lambda I - A(t) + b(t) k(t)^T) equal to the constant
    Hurwitz polynomial p(lambda) = lambda^4 + gamma_4 lambda^3 + gamma_3 lambda^2 +
    gamma_2 lambda + gamma_1 at every t (:func:`paper_state_gains`, closed forms).

``"ltv"`` -- exact LTV pole placement (:func:`ltv_state_gains`): the LTV Ackermann
    formula built on the Silverman-Meadows controllability matrix, for which the closed
    loop is Lyapunov-equivalent to the companion matrix of p(lambda) (not only frozen-time).

``"lqr"`` -- the time-varying LQR of :mod:`bbtool.design.lqr` (no poles: weights Q, R).
"""

from __future__ import annotations

import numpy as np

from ..base.poles import PAPER_POLES
from ..paper.planning import NominalTrajectory
from ..paper.silverman import controllability_columns, frozen_kalman_matrix, observability_rows

# DESIGNS, GainSchedule and require_uniform_rank live in the base module of both gain
# designs; they stay importable from here.
from .gain_schedule import DESIGNS as DESIGNS
from .gain_schedule import GainSchedule, inverse_derivatives
from .gain_schedule import require_uniform_rank as require_uniform_rank

__all__ = [
    "state_design_denominator",
    "paper_state_gains",
    "frozen_ackermann_gains",
    "controller_canonical_rows",
    "ltv_state_gains",
    "StateFeedback",
]


def state_design_denominator(e: dict):
    """(a23^2 - a21 a24^2) b4: the denominator of k1..k3 in section 4.1.

    It is, up to sign, the determinant of the frozen Kalman matrix [b, A b, A^2 b, A^3 b]
    divided by b4^3; where it vanishes the frozen pair (A(t), b(t)) loses controllability.

    Parameters
    ----------
    e : dict
        The entries ``a21 ... a44, b4`` of eq. (8) (numbers, arrays or Taylor series).

    Returns
    -------
    float, ndarray or Taylor
        The denominator, of the type of the entries.
    """
    return (e["a23"] * e["a23"] - e["a21"] * e["a24"] * e["a24"]) * e["b4"]


def paper_state_gains(e: dict, gamma) -> list:
    """k1..k4 of section 4.1 from the entries of eq. (8) and gamma_1..gamma_4.

    ``e`` maps ``a21 ... a44, b4`` to numbers, arrays or Taylor series; ``gamma[i]`` is the
    coefficient of lambda^i of p(lambda) (``gamma[0]`` = gamma_1).

    The printed k3 is misprinted: its denominator reads (a23^2 - a21 a24^2 a23) b4 and the
    first bracket lacks a factor a23.  The form implemented (and verified against
    det(lambda I - A + b k^T) = p(lambda) in the tests) is

        k3 = [a23 (a21 (a23 - a24 gamma_4) - a24 gamma_2 + (a43 + gamma_3) a23)
              + a24^2 (gamma_1 - a43 a21)] / ((a23^2 - a21 a24^2) b4).

    k1, k2 and k4 are as printed.

    Parameters
    ----------
    e : dict
        The entries ``a21 ... a44, b4`` of eq. (8) (numbers, arrays or Taylor series).
    gamma : sequence
        gamma_1..gamma_4, the coefficients of p(lambda)
        (:func:`bbtool.base.poles.characteristic_coefficients`).

    Returns
    -------
    list
        k1..k4, of the type of the entries (units: :data:`bbtool.design.gain_bound.GAIN_UNITS`).
    """
    g1, g2, g3, g4 = gamma
    a21, a23, a24 = e["a21"], e["a23"], e["a24"]
    a41, a42, a43, a44, b4 = e["a41"], e["a42"], e["a43"], e["a44"], e["b4"]
    den = state_design_denominator(e)
    k1 = (
        a21 * a21 * (a23 - a24 * g4)
        + a23 * (a21 * g3 + g1 + a41 * a23)
        - a21 * a24 * (a41 * a24 + g2)
    ) / den
    k2 = (a23 * (a21 * g4 + a23 * a42 + g2) - a21 * a24 * (a21 + a42 * a24 + g3) - a24 * g1) / den
    k3 = (
        a23 * (a21 * (a23 - a24 * g4) - a24 * g2 + (a43 + g3) * a23) + a24 * a24 * (g1 - a43 * a21)
    ) / den
    k4 = (a44 + g4) / b4
    return [k1, k2, k3, k4]


def frozen_ackermann_gains(A: np.ndarray, b: np.ndarray, gamma) -> np.ndarray:
    """Frozen-time Ackermann: k^T = e_n^T [b, A b, ..., A^{n-1} b]^{-1} p(A) at each time.

    ``A`` of shape (..., n, n), ``b`` of shape (..., n); returns k of shape (..., n).
    An independent route to the same k(t) as :func:`paper_state_gains`.

    Parameters
    ----------
    A : ndarray
        State matrices, shape (..., n, n).
    b : ndarray
        Input vectors, shape (..., n).
    gamma : sequence
        gamma_1..gamma_n, the coefficients of p(lambda).

    Returns
    -------
    ndarray
        k, shape (..., n).
    """
    kalman = frozen_kalman_matrix(A, b)
    A = np.asarray(A, dtype=float)
    n = A.shape[-1]
    p_of_A = np.linalg.matrix_power(A, n)
    power = np.broadcast_to(np.eye(n), A.shape)
    for i in range(n):
        p_of_A = p_of_A + gamma[i] * power
        power = power @ A
    last_row = np.linalg.inv(kalman)[..., n - 1, :]
    return np.einsum("...i,...ij->...j", last_row, p_of_A)


def controller_canonical_rows(model, t) -> np.ndarray:
    """Rows q_0, ..., q_n of the LTV controller canonical transformation, shape (N, n+1, n).

    q_0 = e_n^T C(t)^{-1} with C the Silverman-Meadows controllability matrix, and
    q_{k+1} = q_k A + q_k' (any n: 4 for eq. (8), 5 for the system augmented with the
    integral of r - r*, :class:`bbtool.design.integral.AugmentedLTV`).  T(t) = [q_0; ...;
    q_{n-1}] takes x' = A x + b u to controller canonical form z_k' = z_{k+1} (k < n-1),
    z_{n-1}' = q_n x + u.  Needs A to order 2n-2 and b to order 2n-1 (all derivatives
    exact).

    Parameters
    ----------
    model : LTVModel
        The system (A(t), b(t)) with exact derivatives.
    t : ndarray
        Times [s], shape (N,).

    Returns
    -------
    ndarray
        The rows, shape (N, n+1, n).
    """
    n = model.n
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if hasattr(model, "derivatives"):  # A and b from one evaluation (BallBeamLTV, AugmentedLTV)
        A_d, b_d = model.derivatives(t, 2 * n - 1)
        A_d = A_d[: 2 * n - 1]
    else:
        A_d, b_d = model.A_derivatives(t, 2 * n - 2), model.b_derivatives(t, 2 * n - 1)
    C_d = controllability_columns(A_d, b_d, count=n, derivatives=n)
    q0_d = inverse_derivatives(C_d)[:, :, n - 1, :]
    return observability_rows(A_d[: n + 1], q0_d, count=n + 1)[0]


def ltv_state_gains(model, t, gamma) -> np.ndarray:
    """Exact LTV pole placement (Ackermann's formula for LTV systems), shape (N, n).

    With the rows q_k of :func:`controller_canonical_rows`, q_k b = 0 for k < n-1 and
    q_{n-1} b = 1, so z = T x with T = [q_0; ...; q_{n-1}] is a Lyapunov transformation to
    controller canonical form.  The gain

        k^T = q_n + sum_{i=0}^{n-1} gamma_i q_i

    makes T (A - b k^T) T^{-1} + T' T^{-1} the companion matrix of p(lambda): the closed
    loop is, for all t and not only frozen-time, equivalent to a constant system with
    characteristic polynomial p(lambda).

    Parameters
    ----------
    model : LTVModel
        The system (A(t), b(t)) with exact derivatives.
    t : ndarray
        Times [s], shape (N,).
    gamma : sequence
        gamma_1..gamma_n, the coefficients of p(lambda).

    Returns
    -------
    ndarray
        k(t), shape (N, n).
    """
    rows = controller_canonical_rows(model, t)
    n = model.n
    return rows[:, n, :] + sum(gamma[i] * rows[:, i, :] for i in range(n))


class StateFeedback(GainSchedule):
    """The gain schedule k(t) of section 4.1 along a nominal, validated once.

    Parameters
    ----------
    nominal : NominalTrajectory
    poles : sequence of 4 numbers
        Desired closed-loop poles (default: all at -2, as in the paper).
    design : {"paper", "ltv", "lqr"}
        Frozen-time closed forms of the paper, exact LTV pole placement, or the
        time-varying LQR (:func:`bbtool.design.lqr.lqr_design`; ``poles`` unused).
    weights : bbtool.design.lqr.LQRWeights, optional
        Q and R of the LQR (``design="lqr"`` only; default :class:`~bbtool.design.lqr.LQRWeights`).
    max_gain : float, optional
        Largest allowed peak of a gain along the nominal relative to its value at rest
        (:mod:`bbtool.design.gain_bound`; default 100, ``inf`` disables the check).

    Raises
    ------
    PoleError
        Invalid poles.
    SingularDesignError
        The design divides by a quantity that vanishes along the nominal; the message
        names the time and the quantity.
    GainBoundError
        A gain peaks above ``max_gain`` times its value at rest.
    RiccatiError
        LQR: undetectable weights, or a Riccati solution that loses definiteness or
        blows up (the message names the time).

    Notes
    -----
    ``gains(t)`` evaluates the exact formulas (vectorized); ``gamma`` holds gamma_1..gamma_4.
    ``schedule`` is a verified piecewise-polynomial table of the same k(t) (error below
    1e-11 of each gain's range, checked on construction) used by the simulation blocks.

    Examples
    --------
    The gains place the frozen-time closed-loop poles: A(t) - b(t) k(t)^T has the
    characteristic polynomial (lambda + 2)^4 at every t.

    >>> import numpy as np
    >>> from bbtool.paper.ltv import input_vector, state_matrix
    >>> from bbtool.base.parameters import Maneuver, PlantParameters
    >>> from bbtool.paper.planning import NominalTrajectory
    >>> nominal = NominalTrajectory(PlantParameters(), Maneuver())
    >>> k = StateFeedback(nominal, poles=(-2, -2, -2, -2))
    >>> k
    StateFeedback(poles=(-2, -2, -2, -2), design='paper', nominal=<r* 0.8 -> 0.3 m on [2, 5.5] s>)
    >>> A, b = state_matrix(nominal, 3.0), input_vector(nominal, 3.0)
    >>> np.round(np.poly(A - np.outer(b, k.gains(3.0))), 8).tolist()
    [1.0, 8.0, 24.0, 32.0, 16.0]
    """

    pole_label = "controller poles"
    design_label = "state-feedback design"
    paper_denominator_label = (
        "(a23^2 - a21 a24^2) b4, the denominator of the paper's state-feedback gains"
    )
    ltv_determinant_label = "det of the Silverman-Meadows controllability matrix"
    sm_kind = "controllability"
    gain_names = ("k1", "k2", "k3", "k4")
    _paper_gains = staticmethod(paper_state_gains)
    _paper_denominator = staticmethod(state_design_denominator)
    riccati_design = "lqr_design"
    _ltv_gains = staticmethod(ltv_state_gains)

    def __init__(
        self,
        nominal: NominalTrajectory,
        poles=PAPER_POLES,
        design: str = "paper",
        max_gain: float | None = None,
        weights=None,
    ) -> None:
        super().__init__(nominal, poles, design, max_gain, weights)

    @property
    def gamma(self) -> np.ndarray:
        """gamma_1..gamma_4 of p(lambda) (``gamma[i]`` the coefficient of lambda^i)."""
        return self.coefficients
