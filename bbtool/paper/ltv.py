"""Linearization along the nominal trajectory, section 4, eq. (8).

The incremental state x_delta = x - x*(t) and input u_delta = tau - tau*(t) obey, to
first order, x_delta' = A(t) x_delta + b(t) u_delta with::

    A = [[0,   1,   0,   0  ],        b = (0, 0, 0, b4)
         [a21, 0,   a23, a24],
         [0,   0,   0,   1  ],
         [a41, a42, a43, a44]],

the Jacobians of eq. (2) at (r*, r*', theta_a*, theta_a*', tau*).  With
M = m + J_B/R^2 and D2 = m r*^2 + J + J_B::

    a21 = m (theta')^2 / M           a23 = -m g cos(theta) / M     a24 = 2 m r theta' / M
    a41 = -(2 m r' theta' + m g cos(theta)) / D2
          - 2 m r (tau - 2 m r r' theta' - m g r cos(theta)) / D2^2
    a42 = -2 m r theta' / D2         a43 = m g r sin(theta) / D2   a44 = -2 m r r' / D2
    b4  = 1 / D2

Each entry is computed once, by :func:`linearization_series`, as a Taylor series in t
(exact derivatives to any order, vectorized over times).  :class:`BallBeamLTV` exposes
them as derivative stacks for the Silverman-Meadows machinery of :mod:`bbtool.paper.silverman`.
"""

from __future__ import annotations

import numpy as np

from ..base.schedule import Schedule
from ..base.taylor import Taylor
from .planning import NominalTrajectory

__all__ = [
    "ENTRY_NAMES",
    "linearization_series",
    "linearization_entries",
    "linearization_schedule",
    "state_matrix",
    "input_vector",
    "BallBeamLTV",
    "OUTPUT_ROW",
    "padded_stacks",
    "unit_stack",
]

#: The non-trivial entries of A(t) and b(t) in eq. (8).
ENTRY_NAMES = ("a21", "a23", "a24", "a41", "a42", "a43", "a44", "b4")

#: y_delta = c x_delta with c = [1, 0, 0, 0]: the ball position is measured (section 4.2).
OUTPUT_ROW = np.array([1.0, 0.0, 0.0, 0.0])

# positions of the entries in the 4x4 matrix A (row, column), and of b4 in b
_A_POSITIONS = {
    "a21": (1, 0),
    "a23": (1, 2),
    "a24": (1, 3),
    "a41": (3, 0),
    "a42": (3, 1),
    "a43": (3, 2),
    "a44": (3, 3),
}


def linearization_series(nominal: NominalTrajectory, t, order: int = 0) -> dict[str, Taylor]:
    """Taylor series of a21 ... a44, b4 of eq. (8) at ``t`` (float or array), to ``order``.

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal along which eq. (2) is linearized.
    t : float or ndarray
        Times [s].
    order : int, optional
        The order of each series.

    Returns
    -------
    dict of str to Taylor
        One series per entry name (:data:`ENTRY_NAMES`), SI units.
    """
    p = nominal.plant
    m, g = p.m, p.g
    r_full, theta_full, tau = nominal.series(t, order + 1)
    r, r_dot = r_full.truncate(order), r_full.derivative()
    theta, theta_dot = theta_full.truncate(order), theta_full.derivative()
    tau = tau.truncate(order)
    sin_t, cos_t = theta.sin_cos()
    d2 = r * r * m + (p.J + p.J_B)
    inv_d2 = 1.0 / d2
    M = p.translational_inertia
    r_theta_dot = r * theta_dot
    residual = tau - r_theta_dot * r_dot * (2.0 * m) - r * cos_t * (m * g)
    return {
        "a21": theta_dot * theta_dot * (m / M),
        "a23": cos_t * (-m * g / M),
        "a24": r_theta_dot * (2.0 * m / M),
        "a41": -(r_dot * theta_dot * (2.0 * m) + cos_t * (m * g)) * inv_d2
        - r * residual * inv_d2 * inv_d2 * (2.0 * m),
        "a42": r_theta_dot * inv_d2 * (-2.0 * m),
        "a43": r * sin_t * inv_d2 * (m * g),
        "a44": r * r_dot * inv_d2 * (-2.0 * m),
        "b4": inv_d2,
    }


def linearization_entries(nominal: NominalTrajectory, t) -> dict[str, np.ndarray]:
    """Values of a21 ... a44, b4 of eq. (8) at ``t`` (no derivatives).

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal along which eq. (2) is linearized.
    t : float or ndarray
        Times [s].

    Returns
    -------
    dict of str to ndarray
        One array (the shape of ``t``) per entry name (:data:`ENTRY_NAMES`), SI units.
    """
    return {k: v.value for k, v in linearization_series(nominal, t, 0).items()}


def linearization_schedule(nominal: NominalTrajectory) -> Schedule:
    """A verified table of the entries a21 ... a44, b4 of eq. (8) (in :data:`ENTRY_NAMES` order).

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal along which eq. (2) is linearized.

    Returns
    -------
    Schedule
        The table; its values at t are the entries of eq. (8).
    """

    def entries(t):
        e = linearization_entries(nominal, t)
        return np.stack([e[k] for k in ENTRY_NAMES], axis=-1)

    return Schedule.build(entries, nominal.reference)


def _assemble(series: dict[str, Taylor], order: int, shape: tuple) -> tuple[np.ndarray, np.ndarray]:
    A = np.zeros((order + 1, *shape, 4, 4))
    b = np.zeros((order + 1, *shape, 4))
    A[0, ..., 0, 1] = 1.0
    A[0, ..., 2, 3] = 1.0
    for name, (i, j) in _A_POSITIONS.items():
        for k, value in enumerate(series[name].derivative_values()):
            A[k, ..., i, j] = value
    for k, value in enumerate(series["b4"].derivative_values()):
        b[k, ..., 3] = value
    return A, b


def padded_stacks(A_d: np.ndarray, b_d: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Derivative stacks of (A, b) of eq. (8) zero-padded to n >= 4 states.

    Parameters
    ----------
    A_d : ndarray
        The stack [A, A', ..., A^(K)] of eq. (8), shape (K+1, ..., 4, 4).
    b_d : ndarray
        The stack [b, b', ..., b^(K)], shape (K+1, ..., 4).
    n : int
        The state dimension of the extended system.

    Returns
    -------
    tuple of (ndarray, ndarray)
        Shapes (K+1, ..., n, n) and (K+1, ..., n), A and b in the leading block.
    """
    A = np.zeros((*A_d.shape[:-2], n, n))
    A[..., :4, :4] = A_d
    b = np.zeros((*b_d.shape[:-1], n))
    b[..., :4] = b_d
    return A, b


def unit_stack(t, order: int, n: int, index: int) -> np.ndarray:
    """The derivative stack [e_index^T, 0, ..., 0] of a constant unit row of length n.

    Parameters
    ----------
    t : float or ndarray
        Times [s] (only their shape is used).
    order : int
        The highest derivative wanted.
    n : int
        The length of the row.
    index : int
        The position of its 1.

    Returns
    -------
    ndarray
        Shape (order+1, N, n) (no N axis for a float t).
    """
    c = np.zeros((order + 1, *np.shape(t), n))
    c[0, ..., index] = 1.0
    return c


def state_matrix(nominal: NominalTrajectory, t) -> np.ndarray:
    """A(t) of eq. (8): shape (4, 4) for a scalar t, (N, 4, 4) for N times.

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal along which eq. (2) is linearized.
    t : float or ndarray
        Times [s].

    Returns
    -------
    ndarray
        A(t), shape (4, 4) or (N, 4, 4), SI units.
    """
    return BallBeamLTV(nominal).A_derivatives(t, 0)[0]


def input_vector(nominal: NominalTrajectory, t) -> np.ndarray:
    """b(t) of eq. (8): shape (4,) for a scalar t, (N, 4) for N times.

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal along which eq. (2) is linearized.
    t : float or ndarray
        Times [s].

    Returns
    -------
    ndarray
        b(t), shape (4,) or (N, 4); its only nonzero entry is b4 [1/(kg m^2)].
    """
    return BallBeamLTV(nominal).b_derivatives(t, 0)[0]


class BallBeamLTV:
    """The LTV system (A(t), b(t), c) of eq. (8) along a nominal, with exact derivatives.

    Implements the ``LTVModel`` protocol of :mod:`bbtool.paper.silverman`: ``n = 4`` and
    ``A_derivatives(t, order)`` -> (order+1, N, 4, 4), ``b_derivatives(t, order)`` ->
    (order+1, N, 4), ``c_derivatives(t, order)`` -> (order+1, N, 4), the stacks
    [X(t), X'(t), ..., X^(order)(t)] (without the N axis for a scalar t).

    Parameters
    ----------
    nominal : NominalTrajectory
        The nominal along which eq. (2) is linearized.
    """

    n = 4

    def __init__(self, nominal: NominalTrajectory) -> None:
        self.nominal = nominal

    def __repr__(self) -> str:
        return f"BallBeamLTV(nominal=<{self.nominal.description}>)"

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times [s] where A(t), b(t) and their derivatives may jump: t_i, t_f and the
        reference's inner breakpoints (for eq. (5), r* is C^4 at t_i and C^5 at t_f); they
        are continuous, up to the ends, on each piece between."""
        reference = self.nominal.reference
        inner = [float(t) for t in getattr(reference, "breakpoints", ())]
        return tuple(sorted({float(reference.t_i), float(reference.t_f), *inner}))

    def derivatives(self, t, order: int) -> tuple[np.ndarray, np.ndarray]:
        """(A stack, b stack) to ``order``, from one Taylor propagation.

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int
            The highest derivative wanted.

        Returns
        -------
        A : ndarray
            [A(t), ..., A^(order)(t)], shape (order+1, N, 4, 4) (no N axis for a float t).
        b : ndarray
            [b(t), ..., b^(order)(t)], shape (order+1, N, 4).
        """
        shape = np.shape(t)
        t = t if shape else float(t)
        return _assemble(linearization_series(self.nominal, t, order), order, shape)

    def A_derivatives(self, t, order: int) -> np.ndarray:
        """The stack [A(t), A'(t), ..., A^(order)(t)] of eq. (8).

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int
            The highest derivative wanted.

        Returns
        -------
        ndarray
            Shape (order+1, N, 4, 4) (no N axis for a float t).
        """
        return self.derivatives(t, order)[0]

    def b_derivatives(self, t, order: int) -> np.ndarray:
        """The stack [b(t), b'(t), ..., b^(order)(t)] of eq. (8).

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int
            The highest derivative wanted.

        Returns
        -------
        ndarray
            Shape (order+1, N, 4) (no N axis for a float t).
        """
        return self.derivatives(t, order)[1]

    def c_derivatives(self, t, order: int) -> np.ndarray:
        """The stack [c, 0, ..., 0] of the constant output row c = e_1^T of eq. (8) (length n).

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int
            The highest derivative wanted.

        Returns
        -------
        ndarray
            Shape (order+1, N, n) (no N axis for a float t).
        """
        return unit_stack(t, order, self.n, 0)
