"""Time-varying Luenberger observer, section 4.2.

x_hat_delta' = A(t) x_hat_delta + b(t) u_delta + H(t) (y_delta - c x_hat_delta),
y_delta = r - r*(t), c = [1, 0, 0, 0].

Three designs of H(t), as for the state feedback:

``"paper"`` -- frozen-time closed forms h1..h4 (with m3, m4) making
    det(lambda I - A(t) + H(t) c) = q(lambda) = lambda^4 + beta_4 lambda^3 + ... + beta_1
    at every t (:func:`paper_observer_gains`; printed correctly in the paper).

``"ltv"`` -- exact LTV placement (:func:`ltv_observer_gains`), the dual of the LTV
    Ackermann formula, built on the Silverman-Meadows observability matrix.

``"lqr"`` -- the time-varying Kalman-Bucy filter of :mod:`bbtool.design.lqr` (weights W, V).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from ..base.poles import DEFAULT_OBSERVER_POLES
from ..paper.planning import NominalTrajectory
from ..paper.silverman import controllability_columns, observability_rows
from .gain_schedule import GainSchedule, inverse_derivatives

__all__ = [
    "observer_design_denominator",
    "paper_observer_gains",
    "observer_canonical_columns",
    "ltv_observer_gains",
    "ObserverGains",
]


def observer_design_denominator(e: dict):
    """a23^2 + a24 (a23 a44 - a24 a43): the denominator of h3, h4 in section 4.2.

    It equals the determinant of the frozen observability matrix [c; c A; c A^2; c A^3].

    Parameters
    ----------
    e : dict
        The entries ``a21 ... a44, b4`` of eq. (8) (numbers, arrays or Taylor series).

    Returns
    -------
    float, ndarray or Taylor
        The denominator, of the type of the entries.
    """
    return e["a23"] * e["a23"] + e["a24"] * (e["a23"] * e["a44"] - e["a24"] * e["a43"])


def paper_observer_gains(e: dict, beta) -> list:
    """h1..h4 of section 4.2 (with m3, m4) from the entries of eq. (8) and beta_1..beta_4.

    ``beta[i]`` is the coefficient of lambda^i of q(lambda) (``beta[0]`` = beta_1).
    The printed forms are correct (verified against det(lambda I - A + H c) = q(lambda)).

    Parameters
    ----------
    e : dict
        The entries ``a21 ... a44, b4`` of eq. (8) (numbers, arrays or Taylor series).
    beta : sequence
        beta_1..beta_4, the coefficients of q(lambda).

    Returns
    -------
    list
        h1..h4, of the type of the entries.
    """
    b1, b2, b3, b4 = beta
    a21, a23, a24 = e["a21"], e["a23"], e["a24"]
    a41, a42, a43, a44 = e["a41"], e["a42"], e["a43"], e["a44"]
    h1 = b4 + a44
    h2 = h1 * a44 + b3 + a43 + a42 * a24 + a21
    m3 = b2 + a42 * a23 - a21 * a44 + a41 * a24 + h1 * (a43 + a42 * a24) + a44 * h2
    m4 = b1 - a21 * a43 + a41 * a23 + h1 * a42 * a23 + a43 * h2
    cross = a23 * a44 - a24 * a43
    den = observer_design_denominator(e)
    h3 = (m3 * a23 - a24 * m4) / den
    h4 = (m4 * a23 + m3 * cross) / den
    return [h1, h2, h3, h4]


def observer_canonical_columns(model, t) -> np.ndarray:
    """Columns v_0, ..., v_n of the LTV observer canonical transformation, (N, n, n+1).

    v_0 = O(t)^{-1} e_n with O the Silverman-Meadows observability matrix, and
    v_{k+1} = (A - d/dt) v_k.  e = S w with S = [v_{n-1}, ..., v_0] takes the estimation
    error to observer canonical form.  Needs A to order 2n-2 and c to order 2n-1.

    Parameters
    ----------
    model : LTVModel
        The system (A(t), c(t)) with exact derivatives.
    t : ndarray
        Times [s], shape (N,).

    Returns
    -------
    ndarray
        The columns, shape (N, n, n+1).
    """
    n = model.n
    t = np.atleast_1d(np.asarray(t, dtype=float))
    A_d = model.A_derivatives(t, 2 * n - 2)
    c_d = model.c_derivatives(t, 2 * n - 1)
    O_d = observability_rows(A_d, c_d, count=n, derivatives=n)
    v0_d = inverse_derivatives(O_d)[:, :, :, n - 1]
    return controllability_columns(A_d[: n + 1], v0_d, count=n + 1)[0]


def ltv_observer_gains(model, t, beta) -> np.ndarray:
    """Exact LTV observer placement (dual LTV Ackermann), shape (N, n).

    With the columns v_k of :func:`observer_canonical_columns`, c v_k = 0 for k < n-1 and
    c v_{n-1} = 1.  The gain

        H = v_n + sum_{i=0}^{n-1} beta_i v_i

    makes the estimation error, in the coordinates w = S^{-1} e, a constant system
    w' = G w with G the (left) companion matrix of q(lambda): G[i, 0] = -beta_{n-1-i},
    G[i, i+1] = 1.

    Parameters
    ----------
    model : LTVModel
        The system (A(t), c(t)) with exact derivatives.
    t : ndarray
        Times [s], shape (N,).
    beta : sequence
        beta_1..beta_n, the coefficients of q(lambda).

    Returns
    -------
    ndarray
        H(t), shape (N, n).
    """
    columns = observer_canonical_columns(model, t)
    n = model.n
    return columns[:, :, n] + sum(beta[i] * columns[:, :, i] for i in range(n))


class ObserverGains(GainSchedule):
    """The observer gain schedule H(t) of section 4.2 along a nominal, validated once.

    Parameters
    ----------
    nominal : NominalTrajectory
    poles : sequence of 4 numbers
        Desired observer poles (the paper gives none; default all at -5).
    design : {"paper", "ltv", "lqr"}
        ``"lqr"``: the Kalman-Bucy filter (:func:`bbtool.design.lqr.kalman_design`; ``poles``
        unused).
    max_gain : float, optional
        As for :class:`bbtool.design.feedback.StateFeedback`.
    weights : bbtool.design.lqr.KalmanWeights, optional
        W and V of the filter (``design="lqr"`` only; default
        :class:`~bbtool.design.lqr.KalmanWeights`).

    Raises
    ------
    PoleError, SingularDesignError, GainBoundError, RiccatiError

    Notes
    -----
    ``beta`` holds beta_1..beta_4; ``schedule`` is the verified table of H(t).

    Examples
    --------
    The paper's observer places the frozen-time poles of A(t) - H(t) c at -5 (the default):
    det(lambda I - A + H c) = (lambda + 5)^4 = lambda^4 + 20 lambda^3 + 150 lambda^2 +
    500 lambda + 625 during the maneuver, and h1 = 20, h2 = 150 at rest:

    >>> import numpy as np
    >>> from bbtool.paper.ltv import state_matrix
    >>> from bbtool.paper.planning import NominalTrajectory
    >>> nominal = NominalTrajectory()
    >>> H = ObserverGains(nominal)
    >>> H
    ObserverGains(poles=(-5, -5, -5, -5), design='paper', nominal=<r* 0.8 -> 0.3 m on [2, 5.5] s>)
    >>> c = np.array([1.0, 0.0, 0.0, 0.0])
    >>> np.round(np.poly(state_matrix(nominal, 3.0) - np.outer(H.gains(3.0), c)), 6).tolist()
    [1.0, 20.0, 150.0, 500.0, 625.0]
    >>> np.round(H.gains(0.0)[:2], 9).tolist()
    [20.0, 150.0]
    """

    pole_label = "observer poles"
    design_label = "observer design"
    paper_denominator_label = (
        "a23^2 + a24 (a23 a44 - a24 a43), the denominator of the paper's observer gains"
    )
    ltv_determinant_label = "det of the Silverman-Meadows observability matrix"
    sm_kind = "observability"
    gain_names = ("h1", "h2", "h3", "h4")
    _paper_gains = staticmethod(paper_observer_gains)
    _paper_denominator = staticmethod(observer_design_denominator)
    riccati_design = "kalman_design"
    _ltv_gains = staticmethod(ltv_observer_gains)

    def __init__(
        self,
        nominal: NominalTrajectory,
        poles=DEFAULT_OBSERVER_POLES,
        design: str = "paper",
        max_gain: float | None = None,
        weights=None,
    ) -> None:
        super().__init__(nominal, poles, design, max_gain, weights)

    @cached_property
    def linearization(self):
        """Verified table of the entries a21 ... a44, b4 of eq. (8) along the nominal: the
        model the observer integrates (:func:`bbtool.paper.ltv.linearization_schedule`)."""
        from ..paper.ltv import linearization_schedule

        return linearization_schedule(self.nominal)

    @property
    def beta(self) -> np.ndarray:
        """beta_1..beta_4 of q(lambda) (``beta[i]`` the coefficient of lambda^i)."""
        return self.coefficients
