"""The Euler-Lagrange model of the ball and beam, section 2, eq. (1)-(2).

Generalized coordinates q = (r, theta): ball position along the beam [m] and beam
angle [rad].  State x = (r, r_dot, theta, theta_dot), input the torque tau [N m] applied
to the beam.  The model is

    D(q) q'' + C(q, q') q' + K(q) = (0, tau),

with (the C entry printed ``m r r theta_dot`` in eq. (2) is ``m r r_dot``)

    D = diag(m + J_B/R^2, m r^2 + J + J_B),
    C = [[0, -m r theta_dot], [m r theta_dot, m r r_dot]],
    K = (m g sin theta, m g r cos theta).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..base.parameters import PlantParameters

if TYPE_CHECKING:
    from .systems import KernelSystem

__all__ = [
    "STATE_NAMES",
    "inertia_matrix",
    "coriolis_matrix",
    "gravity_vector",
    "inertia_matrix_rate",
    "potential_energy",
    "total_energy",
    "state_derivative",
    "PlantArrays",
    "plant_system",
]

STATE_NAMES = ("r", "r_dot", "theta", "theta_dot")


def inertia_matrix(q, plant: PlantParameters = PlantParameters()) -> np.ndarray:
    """D(q) of eq. (2) [kg, kg m^2].

    Parameters
    ----------
    q : array_like
        The configuration (r [m], theta [rad]).
    plant : PlantParameters, optional
        The plant (SI units).

    Returns
    -------
    ndarray
        D(q), shape (2, 2).
    """
    r = q[0]
    return np.array(
        [[plant.translational_inertia, 0.0], [0.0, plant.m * r**2 + plant.J + plant.J_B]]
    )


def inertia_matrix_rate(q, q_dot, plant: PlantParameters = PlantParameters()) -> np.ndarray:
    """dD/dt along a motion: diag(0, 2 m r r_dot).

    Parameters
    ----------
    q : array_like
        The configuration (r [m], theta [rad]).
    q_dot : array_like
        Its rate (r' [m/s], theta' [rad/s]).
    plant : PlantParameters, optional
        The plant (SI units).

    Returns
    -------
    ndarray
        dD/dt, shape (2, 2) [kg/s, kg m^2/s].
    """
    return np.array([[0.0, 0.0], [0.0, 2.0 * plant.m * q[0] * q_dot[0]]])


def coriolis_matrix(q, q_dot, plant: PlantParameters = PlantParameters()) -> np.ndarray:
    """C(q, q') of eq. (2), with the misprinted (2,2) entry read as m r r_dot.

    Parameters
    ----------
    q : array_like
        The configuration (r [m], theta [rad]).
    q_dot : array_like
        Its rate (r' [m/s], theta' [rad/s]).
    plant : PlantParameters, optional
        The plant (SI units).

    Returns
    -------
    ndarray
        C(q, q'), shape (2, 2).
    """
    r = q[0]
    r_dot, theta_dot = q_dot
    m = plant.m
    return np.array([[0.0, -m * r * theta_dot], [m * r * theta_dot, m * r * r_dot]])


def gravity_vector(q, plant: PlantParameters = PlantParameters()) -> np.ndarray:
    """K(q) = dV/dq of eq. (2) [N, N m], with V(q) = m g r sin(theta).

    Parameters
    ----------
    q : array_like
        The configuration (r [m], theta [rad]).
    plant : PlantParameters, optional
        The plant (SI units).

    Returns
    -------
    ndarray
        K(q) = (m g sin theta [N], m g r cos theta [N m]).
    """
    r, theta = q
    mg = plant.m * plant.g
    return np.array([mg * math.sin(theta), mg * r * math.cos(theta)])


def potential_energy(q, plant: PlantParameters = PlantParameters()):
    """V(q) = m g r sin(theta) [J].

    Parameters
    ----------
    q : array_like
        The configuration (r [m], theta [rad]), shape (2,) or (2, N).
    plant : PlantParameters, optional
        The plant (SI units).

    Returns
    -------
    float or ndarray
        V(q) [J].
    """
    return plant.m * plant.g * q[0] * np.sin(q[1])


def total_energy(x, plant: PlantParameters = PlantParameters()):
    """H(q, q') = q'^T D(q) q' / 2 + V(q) [J] (Property 2).  ``x`` may be (4,) or (4, N).

    Parameters
    ----------
    x : array_like
        The state (r, r', theta, theta') [m, m/s, rad, rad/s].
    plant : PlantParameters, optional
        The plant (SI units).

    Returns
    -------
    float or ndarray
        H [J] (shape (N,) for states (4, N)).
    """
    r, r_dot, theta, theta_dot = x
    kinetic = 0.5 * (
        plant.translational_inertia * r_dot**2
        + (plant.m * r**2 + plant.J + plant.J_B) * theta_dot**2
    )
    return kinetic + potential_energy((r, theta), plant)


_PLAIN_NUMBERS = (float, int)


def state_derivative(x, tau, plant: PlantParameters = PlantParameters()) -> tuple[float, ...]:
    """Right-hand side of eq. (2) in state form, x' = f(x, tau).

    r''     = (m r theta_dot^2 - m g sin theta) / (m + J_B/R^2)
    theta'' = (tau - 2 m r r_dot theta_dot - m g r cos theta) / (m r^2 + J + J_B)

    Works on floats (fast path) and on numpy arrays of states (vectorized).

    Parameters
    ----------
    x : array_like
        The state (r, r', theta, theta') [m, m/s, rad, rad/s], shape (4,) or (4, ...).
    tau : float or array_like
        The torque on the beam [N m].
    plant : PlantParameters or PlantArrays, optional
        The plant (SI units).

    Returns
    -------
    tuple
        (r', r'', theta', theta'') [m/s, m/s^2, rad/s, rad/s^2].

    Examples
    --------
    At rest on a level beam, the torque m g r holds the ball and the beam still:

    >>> plant = PlantParameters()
    >>> state_derivative([0.8, 0.0, 0.0, 0.0], plant.m * plant.g * 0.8, plant)
    (0.0, 0.0, 0.0, 0.0)
    """
    r, r_dot, theta, theta_dot = x
    m, g = plant.m, plant.g
    if isinstance(theta, _PLAIN_NUMBERS):
        if not math.isfinite(theta):  # an overflowed state: NaN, which the solver's
            return r_dot, math.nan, theta_dot, math.nan  # divergence check reports
        sin_t, cos_t = math.sin(theta), math.cos(theta)
    else:
        sin_t, cos_t = np.sin(theta), np.cos(theta)
    r_ddot = (m * r * theta_dot * theta_dot - m * g * sin_t) / plant.translational_inertia
    theta_ddot = (tau - 2.0 * m * r * r_dot * theta_dot - m * g * r * cos_t) / (
        m * r * r + plant.J + plant.J_B
    )
    return r_dot, r_ddot, theta_dot, theta_ddot


def _plant_from_params(params: dict) -> PlantParameters:
    return PlantParameters(**{k: params[k] for k in ("m", "R", "J", "J_B", "g")})


class _PlantConstants:
    """What :func:`state_derivative` reads of a :class:`~bbtool.base.parameters.PlantParameters`,
    read once (its property ``translational_inertia`` is not recomputed at every evaluation)."""

    __slots__ = ("m", "g", "J", "J_B", "translational_inertia")

    def __init__(self, plant: PlantParameters) -> None:
        self.m, self.g, self.J, self.J_B = plant.m, plant.g, plant.J, plant.J_B
        self.translational_inertia = plant.translational_inertia


class PlantArrays:
    """Plant parameters that differ per member of a batch: arrays of shape (B,) [SI units].

    What :func:`state_derivative` reads of a :class:`~bbtool.base.parameters.PlantParameters` (m,
    g, J, J_B and the translational inertia m + J_B/R^2), for a batch of plants (Monte Carlo runs).
    The values are validated by whoever draws them (see :mod:`bbtool.studies.montecarlo`).

    Parameters
    ----------
    m : ndarray
        Ball mass [kg].
    R : ndarray
        Ball radius [m].
    J : ndarray
        Beam moment of inertia [kg m^2].
    J_B : ndarray
        Ball moment of inertia [kg m^2].
    g : ndarray
        Gravitational acceleration [m/s^2].
    """

    __slots__ = ("m", "R", "J", "J_B", "g", "translational_inertia")

    def __init__(self, m, R, J, J_B, g) -> None:
        self.m, self.R, self.J, self.J_B, self.g = m, R, J, J_B, g
        self.translational_inertia = m + J_B / (R * R)


def plant_system(
    plant: PlantParameters = PlantParameters(), name: str = "plant"
) -> KernelSystem:
    """The ball and beam as a ``control.NonlinearIOSystem``.

    States and outputs ``r, r_dot, theta, theta_dot`` (the full state is measured;
    observers pick ``r``), input ``tau``.  The physical parameters are the system's
    ``params`` (keys ``m, R, J, J_B, g``) with ``plant`` as defaults, so they can be
    changed per simulation the python-control way::

        ct.input_output_response(sys, T, U, X0, params={"m": 0.2})

    Parameters
    ----------
    plant : PlantParameters, optional
        The plant, the system's default ``params`` (SI units).
    name : str, optional
        The system's name in interconnections.

    Returns
    -------
    NonlinearIOSystem
        The plant of eq. (2).
    """
    from ..base.validate import instance_of

    instance_of(plant, "plant", PlantParameters, "a bbtool PlantParameters")
    defaults = {"m": plant.m, "R": plant.R, "J": plant.J, "J_B": plant.J_B, "g": plant.g}
    cache: dict = {}

    def parameters(params: dict) -> PlantParameters | PlantArrays:
        """The plant of ``params``: validated once per distinct set of values."""
        key = tuple(params[k] for k in ("m", "R", "J", "J_B", "g"))
        if isinstance(key[0], np.ndarray):  # one plant per member of a batch
            return PlantArrays(*key)
        p = cache.get(key)
        if p is None:
            p = cache.setdefault(key, _plant_from_params(params))
        return p

    def updfcn(t, x, u, params):
        p = parameters(params)
        if x.ndim > 1 or isinstance(p, PlantArrays):  # a batch, one column per member
            return np.array(state_derivative(x, u[0], p))
        return np.array(state_derivative(x.tolist(), float(u[0]), p))

    def kernel(params: dict, tables=()):
        """eq. (2) for the plant of ``params`` (one plant, or one per member of a batch)."""
        p = parameters(params)
        constants = p if isinstance(p, PlantArrays) else _PlantConstants(p)
        return None, lambda t, x, u: state_derivative(x, u[0], constants)

    from .systems import KernelSystem  # not at the top: plan/rank/gains never build IO systems

    return KernelSystem(
        updfcn,
        lambda t, x, u, params: x,
        kernel=kernel,  # outputs: the states; see bbtool.sim.fused
        feedthrough=False,
        inputs=["tau"],
        outputs=list(STATE_NAMES),
        states=list(STATE_NAMES),
        params=defaults,
        name=name,
    )
