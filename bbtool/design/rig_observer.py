"""Observers for a real rig: the measured outputs and the extended-state disturbance observer.

The paper's observer (section 4.2) reads the ball position alone, y = r, c = [1, 0, 0, 0].
A rig usually also has an encoder on the beam.  This module designs the observer gains of
the sampled-data loop (:mod:`bbtool.loops.sampled`) for

* the **measured outputs** ``measure = ("r",)`` (the paper) or ``("r", "theta")``:
  y_delta = C x_delta with C the rows e_1^T (and e_3^T) of the identity;
* the **extended-state (disturbance) observer**: a constant torque disturbance (or any
  model error that acts like one) d, tau_applied = tau + d, is one more state with d' = 0,

      [x_delta; d]' = A_o(t) [x_delta; d] + b_o(t) u_delta,
      A_o = [[A(t), b(t)], [0, 0]] (5 x 5),   b_o = [b(t); 0],   C_o = [C, 0],

  of eq. (8); its estimate d_hat is fed forward, tau = tau* - k^T x_hat_delta - d_hat, which
  cancels the disturbance in the steady state (observer-based integral action).

Three designs of the gain H(t) (n x p, n = 4 or 5 states, p = 1 or 2 outputs), as for the
paper's observer (``design``):

``"paper"`` -- frozen-time placement: det(lambda I - A_o(t) + H(t) C_o) = q(lambda) at
    every t, q the polynomial of the observer poles (with ``disturbance_pole`` as the fifth
    one).  With two outputs the angle's column is fixed first: H_theta = (0, 0, l3, l4)
    (0 for d), l3 = -(p3 + p4), l4 = p3 p4 from the last two observer poles (the encoder
    corrects theta_hat and theta_dot_hat directly); then the r column places all n poles
    on the pair (A_o - H_theta e_3^T, e_1^T) by Ackermann's formula
    H_r = q(A') O'^{-1} e_n, O' its observability matrix.
``"ltv"`` -- the same split, the r column by exact LTV placement
    (:func:`bbtool.design.observer.ltv_observer_gains` on :class:`ObserverLTV`): the
    estimation error is, in the observer canonical coordinates, the constant companion
    system of q.
``"lqr"`` -- the Kalman-Bucy filter H = P C_o^T V^{-1} with
    dP/dt = A_o P + P A_o^T + W - P C_o^T V^{-1} C_o P, P(t) = P_bar for t <= t_i (the
    stationary filter of the rest before the maneuver), W = diag(w1..w4[, w_d]),
    V = diag(v_r[, v_theta]); integrated by LSODA at rtol 1e-9 on the whole horizon.

Without the angle and without the disturbance state these are the observers of
:mod:`bbtool.design.observer` (the sampled loop then keeps using those).  The augmented pair's
observability along the nominal is checked by the Silverman-Meadows test
(:func:`check_observer_observability`).
"""

from __future__ import annotations

import numpy as np

from ..base.errors import ParameterError, SingularDesignError
from ..paper.ltv import BallBeamLTV, padded_stacks, unit_stack
from ..paper.silverman import frozen_observability_matrix
from .feedback import frozen_ackermann_gains
from .weights import (
    DEFAULT_DISTURBANCE_POLE,
    DEFAULT_KALMAN_V_THETA,
    DEFAULT_KALMAN_WD,
    KalmanWeights,
)

__all__ = [
    "MEASURED_SIGNALS",
    "DEFAULT_DISTURBANCE_POLE",
    "DEFAULT_KALMAN_WD",
    "DEFAULT_KALMAN_V_THETA",
    "check_measure",
    "output_matrix",
    "ObserverLTV",
    "observer_pair",
    "theta_column",
    "frozen_observer_gains",
    "kalman_observer_gains",
    "rig_observer_gains",
    "check_observer_observability",
    "quantize",
]

#: The signals a rig can measure, and their rows of the state (r, r_dot, theta, theta_dot).
MEASURED_SIGNALS = {"r": 0, "theta": 2}

# DEFAULT_DISTURBANCE_POLE, DEFAULT_KALMAN_WD (w_d [(N m)^2 / s]) and DEFAULT_KALMAN_V_THETA
# (v_theta [rad^2 s]) are defined with the other weights, in bbtool.design.weights.


def check_measure(measure) -> tuple:
    """The measured signals as a tuple: ``("r",)`` or ``("r", "theta")``; ParameterError
    otherwise (r must be measured: without it the ball's position is not observable).

    Parameters
    ----------
    measure : str or sequence of str
        ``"r"`` or ``("r", "theta")``.

    Returns
    -------
    tuple of str
        The measured signals.
    """
    if isinstance(measure, str):
        measure = (measure,)
    try:
        names = tuple(str(name) for name in measure)
    except TypeError:
        raise ParameterError(f"measure must be 'r' or ('r', 'theta'), got {measure!r}") from None
    if names not in (("r",), ("r", "theta")):
        raise ParameterError(
            f"measure must be r, or r theta (the ball position, and optionally the beam angle), "
            f"got {' '.join(names) or 'nothing'}"
        )
    return names


def output_matrix(measure, n: int = 4) -> np.ndarray:
    """C_o (p, n): the rows of the measured signals (zero in the disturbance column).

    Parameters
    ----------
    measure : tuple of str
        The measured signals.
    n : int
        The observer's order (4, or 5 with the disturbance).

    Returns
    -------
    ndarray, shape (p, n)
        C_o.
    """
    names = check_measure(measure)
    C = np.zeros((len(names), n))
    for i, name in enumerate(names):
        C[i, MEASURED_SIGNALS[name]] = 1.0
    return C


class ObserverLTV(BallBeamLTV):
    """The pair the r column of H is placed on: (A_o(t) - H_theta e_3^T, e_1^T).

    ``disturbance``: A_o = [[A, b], [0, 0]] (n = 5), else A (n = 4); ``theta_gain``: the
    constant column H_theta (n,) of the angle's innovation, or None.  Implements the
    ``LTVModel`` protocol of :mod:`bbtool.paper.silverman` (exact derivatives from
    :class:`bbtool.paper.ltv.BallBeamLTV`; H_theta is constant, so it enters the value only).

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal along which eq. (2) is linearized.
    disturbance : bool
        Whether the observer estimates a torque disturbance (n = 5).
    theta_gain : ndarray, shape (n,), optional
        H_theta [1/s, 1/s^2 per rad].
    """

    def __init__(self, nominal, disturbance: bool = False, theta_gain=None) -> None:
        super().__init__(nominal)
        self.disturbance = bool(disturbance)
        self.n = 5 if self.disturbance else 4
        self.theta_gain = None if theta_gain is None else np.asarray(theta_gain, dtype=float)

    def __repr__(self) -> str:
        return (f"ObserverLTV(nominal=<{self.nominal.description}>, "
                f"disturbance={self.disturbance})")

    def derivatives(self, t, order: int) -> tuple[np.ndarray, np.ndarray]:
        """(A_o stack, b_o stack) to ``order``, from those of eq. (8).

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int
            Highest derivative.

        Returns
        -------
        tuple of (ndarray, ndarray)
            Shapes (order+1, ..., n, n) and (order+1, ..., n).
        """
        A_d, b_d = super().derivatives(t, order)
        A_o, b_o = padded_stacks(A_d, b_d, self.n)
        if self.disturbance:
            A_o[..., :4, 4] = b_d  # the disturbance enters where the torque does
        if self.theta_gain is not None:
            A_o[0, ..., :, 2] -= self.theta_gain
        return A_o, b_o


def observer_pair(entries: np.ndarray, disturbance: bool) -> tuple[np.ndarray, np.ndarray]:
    """(A_o, b_o) at N times from the entries a21 ... a44, b4 of eq. (8), shape (N, 8):
    shapes (N, n, n) and (N, n).

    Parameters
    ----------
    entries : ndarray, shape (N, 8)
        a21, a23, a24, a41, a42, a43, a44, b4.
    disturbance : bool
        Whether A_o has the disturbance state (n = 5).

    Returns
    -------
    tuple of (ndarray, ndarray)
        A_o and b_o.
    """
    from ..paper.ltv import _A_POSITIONS, ENTRY_NAMES

    e = np.atleast_2d(entries)
    n = 5 if disturbance else 4
    A = np.zeros((e.shape[0], n, n))
    A[:, 0, 1] = A[:, 2, 3] = 1.0
    for k, name in enumerate(ENTRY_NAMES[:-1]):
        A[(slice(None), *_A_POSITIONS[name])] = e[:, k]
    b = np.zeros((e.shape[0], n))
    b[:, 3] = e[:, -1]
    if disturbance:
        A[:, 3, 4] = e[:, -1]
    return A, b


def theta_column(poles, n: int) -> np.ndarray:
    """H_theta of the placement designs: (0, 0, l3, l4[, 0]), l3 = -(p3 + p4), l4 = p3 p4
    from the last two of the 4 observer poles (a conjugate pair gives real l3, l4).

    Parameters
    ----------
    poles : sequence of 4 complex
        The observer's poles [1/s].
    n : int
        The observer's order (4 or 5).

    Returns
    -------
    ndarray, shape (n,)
        H_theta.
    """
    p3, p4 = complex(poles[2]), complex(poles[3])
    column = np.zeros(n)
    column[2] = -(p3 + p4).real
    column[3] = (p3 * p4).real
    return column


def _coefficients(poles) -> np.ndarray:
    """q(lambda) = prod (lambda - p): coefficients [1, ..., beta_0], highest power first."""
    return np.real(np.poly(np.asarray(poles, dtype=complex)))


def frozen_observer_gains(A: np.ndarray, poles, theta_gain=None) -> np.ndarray:
    """Frozen-time placement of the r column: H_r(t) with det(lambda I - A' + H_r e_1^T) =
    q(lambda), A' = A - H_theta e_3^T, by Ackermann's formula H_r = q(A') O'^{-1} e_n.

    ``A`` has shape (N, n, n) and ``poles`` n entries; returns (N, n).  Raises
    SingularDesignError where O' is singular (the pair is not observable from r).

    Parameters
    ----------
    A : ndarray, shape (N, n, n)
        A_o at N times.
    poles : sequence of n complex
        The observer's poles [1/s].
    theta_gain : ndarray, shape (n,), optional
        H_theta.

    Returns
    -------
    ndarray, shape (N, n)
        H_r at the N times.
    """
    A = np.array(A, dtype=float)
    N, n, _ = A.shape
    if theta_gain is not None:
        A[:, :, 2] -= theta_gain
    O = frozen_observability_matrix(A, np.broadcast_to(np.eye(n)[0], (N, n)))  # (N, n, n)
    det = np.linalg.det(O)
    if not np.all(np.abs(det) > 1e-12 * np.max(np.abs(O), axis=(1, 2)) ** n):
        bad = int(np.argmin(np.abs(det)))
        raise SingularDesignError(
            f"frozen-time observer design: the pair (A, e_1) is not observable from r at "
            f"sample {bad} (det of the observability matrix {det[bad]:.3g})"
        )
    # the dual of the state feedback's Ackermann formula: H_r = k of the pair (A'^T, e_1)
    beta = _coefficients(poles)[::-1][:-1]  # beta_0 .. beta_{n-1}
    return frozen_ackermann_gains(np.swapaxes(A, -1, -2), O[:, 0], beta)


def kalman_observer_gains(nominal, times, measure, disturbance: bool, w, v) -> np.ndarray:
    """The Kalman-Bucy gains H(t) = P C_o^T V^{-1} at ``times`` (module docstring), shape
    (N, n, p).  ``w``: the n process-noise intensities (W diagonal), ``v``: the p
    measurement-noise intensities (V diagonal).

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal.
    times : array_like, shape (N,)
        Times [s].
    measure : tuple of str
        The measured signals (:func:`check_measure`).
    disturbance : bool
        Whether the observer estimates a torque disturbance.
    w : sequence of float
        W's diagonal.
    v : sequence of float
        V's diagonal.

    Returns
    -------
    ndarray, shape (N, n, p)
        H(t).
    """
    from scipy.integrate import solve_ivp
    from scipy.linalg import solve_continuous_are

    from ..base.errors import RiccatiError
    from ..paper.ltv import linearization_schedule

    entries = linearization_schedule(nominal)
    n = 5 if disturbance else 4
    C = output_matrix(measure, n)
    W = np.diag(np.asarray(w, dtype=float))
    V = np.diag(np.asarray(v, dtype=float))
    V_inv = np.diag(1.0 / np.asarray(v, dtype=float))
    if W.shape != (n, n) or V.shape != (C.shape[0],) * 2:
        raise ParameterError(f"the filter needs {n} process and {C.shape[0]} measurement "
                             f"intensities, got {W.shape[0]} and {V.shape[0]}")
    reference = nominal.reference
    t_i, t_f = float(reference.t_i), float(reference.t_f)
    A0 = observer_pair(entries(0.0 if t_i > 0.0 else t_i), disturbance)[0][0]
    try:
        P0 = solve_continuous_are(A0.T, C.T, W, V)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise RiccatiError(
            f"Kalman-Bucy observer design: no stabilizing solution of the algebraic Riccati "
            f"equation at rest ({exc}); choose other weights"
        ) from None
    CtVC = C.T @ V_inv @ C

    def rate(t, p):
        A = observer_pair(entries(t), disturbance)[0][0]
        P = p.reshape(n, n)
        AP = A @ P
        dP = AP + AP.T + W - P @ CtVC @ P
        return (0.5 * (dP + dP.T)).ravel()

    times = np.asarray(times, dtype=float)
    t_stop = max(float(times.max()), t_f)
    P = np.broadcast_to(P0, (times.size, n, n)).copy()
    moving = times > t_i
    if np.any(moving):
        sol = solve_ivp(rate, (t_i, t_stop), P0.ravel(), method="LSODA", rtol=1e-9,
                        atol=1e-12 * float(np.abs(P0).max()), dense_output=True)
        if sol.status != 0 or not np.all(np.isfinite(sol.y)):
            raise RiccatiError(
                f"Kalman-Bucy observer design: the Riccati equation could not be integrated "
                f"({sol.message}); choose other weights"
            )
        P[moving] = sol.sol(times[moving]).T.reshape(-1, n, n)
    return np.einsum("nij,jk->nik", P @ C.T, V_inv)


def rig_observer_gains(scenario, nominal, times) -> np.ndarray:
    """H(t) (N, n, p) of a scenario's rig observer at ``times`` [s] (module docstring):
    n = 5 with ``scenario.disturbance_observer``, p the measured signals.

    Parameters
    ----------
    scenario : Scenario
        The observer's design.
    nominal : NominalTrajectory
        The scenario's nominal.
    times : array_like, shape (N,)
        Times [s].

    Returns
    -------
    ndarray, shape (N, n, p)
        H(t).
    """
    from ..base.poles import check_simulation_poles

    times = np.asarray(times, dtype=float)
    measure = check_measure(scenario.measure)
    disturbance = bool(scenario.disturbance_observer)
    n, p = (5 if disturbance else 4), len(measure)
    if scenario.design == "lqr":
        weights = scenario.kalman_weights or KalmanWeights()
        w = tuple(weights.w) + ((weights.disturbance_intensity,) if disturbance else ())
        v = weights.channels(p)
        return kalman_observer_gains(nominal, times, measure, disturbance, w, v)
    poles = tuple(scenario.observer_poles)
    if disturbance:
        poles = poles + (scenario.disturbance_pole,)
        check_simulation_poles(poles, "observer poles")
    theta = theta_column(scenario.observer_poles, n) if p == 2 else None
    if scenario.design == "paper":
        from ..paper.ltv import linearization_schedule

        A = observer_pair(linearization_schedule(nominal).values(times), disturbance)[0]
        H_r = frozen_observer_gains(A, poles, theta)
    else:
        from .observer import ltv_observer_gains

        model = ObserverLTV(nominal, disturbance, theta)
        beta = _coefficients(poles)[::-1][:-1]  # beta_0 .. beta_{n-1}
        H_r = ltv_observer_gains(model, times, beta)
        if not np.all(np.isfinite(H_r)):
            raise SingularDesignError(
                "LTV observer design: the Silverman-Meadows observability matrix of the "
                "observer's pair is singular on the horizon"
            )
    H = np.zeros((times.size, n, p))
    H[:, :, 0] = H_r
    if theta is not None:
        H[:, :, 1] = theta
    return H


def check_observer_observability(scenario, nominal) -> None:
    """Silverman-Meadows observability of the observer's pair along the nominal on
    [0, t_end]: the augmented pair (A_o, e_1^T) from r
    (:func:`bbtool.paper.silverman.uniform_rank`);
    where r alone loses rank, the stacked rows of both outputs must have rank n there.

    Raises SingularDesignError naming the located rank losses.

    Parameters
    ----------
    scenario : Scenario
        The observer's design (measured signals, disturbance) and horizon.
    nominal : NominalTrajectory
        The nominal of the scenario.
    """
    from ..paper.silverman import observability_rows, uniform_rank

    disturbance = bool(scenario.disturbance_observer)
    model = ObserverLTV(nominal, disturbance)
    verdict = uniform_rank(model, 0.0, float(scenario.t_end), "observability")
    if verdict.uniform:
        return
    losses = list(verdict.singular_times)
    if len(check_measure(scenario.measure)) == 2:
        n = model.n
        remaining = []
        for t in losses:  # the rows of the angle too: rank of the 2n x n stack
            rows = [observability_rows(model.A_derivatives(t, n - 1), c_d, count=n)[0]
                    for c_d in (model.c_derivatives(t, n - 1), unit_stack(t, n - 1, n, 2))]
            if np.linalg.matrix_rank(np.vstack(rows)) < n:
                remaining.append(t)
        losses = remaining
    if losses:
        shown = ", ".join(f"{t:.6g}" for t in losses[:5])
        what = "the extended-state observer's pair" if disturbance else "the observer's pair"
        raise SingularDesignError(
            f"{what} is not observable along the nominal (Silverman-Meadows rank loss at "
            f"t = {shown} s); measure theta too, or change the maneuver"
        )


def quantize(value, resolution: float):
    """``value`` rounded to the nearest multiple of ``resolution`` (ties to even, as
    ``numpy.round``); unchanged when ``resolution`` is 0.

    Parameters
    ----------
    value : float or ndarray
        The value, in any unit.
    resolution : float
        The step, in the same unit (>= 0).

    Returns
    -------
    float or ndarray
        The quantized value.
    """
    if resolution == 0.0:
        return value
    return resolution * np.round(np.asarray(value) / resolution)

