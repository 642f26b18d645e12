"""Off-line trajectory planning, section 3: the nominal of eq. (6) and (7) from a reference.

The nominal is built from any ball reference r*(t) of :mod:`bbtool.paper.references`; the
paper's rest-to-rest move of eq. (5) is one of them
(:class:`~bbtool.paper.references.RestToRest`, with the spline
:func:`~bbtool.paper.references.psi_polynomial` and the eq. (6) bound
:func:`~bbtool.paper.references.shortest_feasible_duration`; re-exported here).

* :func:`approximate_angle` -- theta_a*(t) of eq. (6) (centripetal term neglected).
* :func:`nominal_torque` -- tau*(t) of eq. (7).
* :func:`centripetal_force` -- the neglected term m r* (theta_a*')^2.
* :class:`NominalTrajectory` -- all of them together for one plant and reference (a
  :class:`~bbtool.base.parameters.Maneuver` means eq. (5)), with exact derivatives of any
  order, and :func:`planner_system`, the planner as a zero-input ``control`` IO system.

The exact angle planning of eq. (4) lives in :mod:`bbtool.paper.exact`.
All derivatives are exact (polynomial arithmetic and Taylor-mode differentiation,
:mod:`bbtool.base.taylor`); no finite differences are used anywhere.
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from ..base.errors import InfeasibleManeuverError, ParameterError
from ..base.parameters import Maneuver, PlantParameters
from ..base.schedule import Schedule
from ..base.taylor import Taylor
from ..base.validate import count, finite_times, instance_of
from .references import (
    PAPER_PSI_GAMMAS,
    Reference,
    RestToRest,
    as_reference,
    psi_polynomial,
    shortest_feasible_duration,
)

if TYPE_CHECKING:
    import control as ct

__all__ = [
    "PAPER_PSI_GAMMAS",
    "psi_polynomial",
    "RestToRest",
    "approximate_angle",
    "nominal_torque",
    "centripetal_force",
    "shortest_feasible_duration",
    "NominalTrajectory",
    "planner_system",
    "NOMINAL_SIGNALS",
]

#: Output signals of the planner block: the nominal state x*(t) and torque tau*(t).
NOMINAL_SIGNALS = ("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot", "tau_ref")


def approximate_angle(plant: PlantParameters, r: Taylor) -> Taylor:
    """theta_a*(t) of eq. (6) [rad]: -arcsin((1 + J_B/(m R^2)) r*''(t) / g).

    Takes the Taylor series of r* of order K + 2 and returns that of theta_a* of order K.

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    r : Taylor
        The series of r* [m], of order K + 2.

    Returns
    -------
    Taylor
        The series of theta_a* [rad], of order K.
    """
    # 0.0 - x rather than -x: the equilibrium angle is +0.0, not -0.0
    return 0.0 - (r.derivative().derivative() * (plant.inertia_ratio / plant.g)).arcsin()


def nominal_torque(plant: PlantParameters, r: Taylor, theta: Taylor) -> Taylor:
    """tau*(t) of eq. (7) [N m].

    tau* = m g r* cos(theta_a*) + 2 m r* r*' theta_a*' + (m r*^2 + J + J_B) theta_a*''.

    Takes series of r* and theta_a* of order K + 2; returns the series of tau* of order K.

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    r : Taylor
        The series of r* [m], of order K + 2.
    theta : Taylor
        The series of theta_a* [rad], of order K + 2.

    Returns
    -------
    Taylor
        The series of tau* [N m], of order K.
    """
    m = plant.m
    order = theta.order - 2
    r_k, theta_k = r.truncate(order), theta.truncate(order)
    theta_dot = theta.derivative()
    gravity = theta_k.cos() * r_k * (m * plant.g)
    coriolis = r_k * r.derivative().truncate(order) * theta_dot.truncate(order) * (2.0 * m)
    inertia = (r_k * r_k * m + (plant.J + plant.J_B)) * theta_dot.derivative()
    return gravity + coriolis + inertia


def centripetal_force(plant: PlantParameters, r, theta_dot):
    """Magnitude m r (theta')^2 [N] of the centripetal term neglected by eq. (6).

    Parameters
    ----------
    plant : PlantParameters
        The plant (SI units).
    r : float or ndarray
        Ball position [m].
    theta_dot : float or ndarray
        Beam angular velocity [rad/s].

    Returns
    -------
    float or ndarray
        m |r| theta'^2 [N].
    """
    return plant.m * np.abs(r) * theta_dot**2


class NominalTrajectory:
    """The approximate (flat) nominal of section 3.2: r*(t), theta_a*(t), tau*(t).

    Construction checks feasibility over the whole reference (not only its moving
    window): if |(1 + J_B/(m R^2)) r*''/g| reaches 1 the arcsin of eq. (6) is undefined
    and :class:`~bbtool.base.errors.InfeasibleManeuverError` is raised, naming the time where it
    happens and what would be feasible (for a rest-to-rest maneuver, the shortest feasible
    duration).

    Parameters
    ----------
    plant : PlantParameters
    maneuver : Maneuver or Reference
        A :class:`~bbtool.base.parameters.Maneuver` (the paper's rest-to-rest move of eq. (5))
        or any ball reference r*(t) of :mod:`bbtool.paper.references` (waypoints, harmonic,
        samples, min-time, or your own :class:`~bbtool.paper.references.Reference`).

    Attributes
    ----------
    reference : Reference
        The ball reference r*(t) (a :class:`~bbtool.paper.references.RestToRest` for a
        ``Maneuver``).
    ball : Reference
        The same object (the older name).
    maneuver : Maneuver or None
        The rest-to-rest maneuver when the reference is one (eq. (4) needs it), else None.

    Examples
    --------
    >>> import numpy as np
    >>> from bbtool.base.parameters import Maneuver, PlantParameters
    >>> nominal = NominalTrajectory(PlantParameters(), Maneuver())
    >>> nominal.description
    'r* 0.8 -> 0.3 m on [2, 5.5] s'
    >>> (r, r_dot, r_ddot), (theta, theta_dot, _), (tau, *_) = nominal.derivatives(1.0, 2)
    >>> float(r), float(theta), round(float(tau), 6)  # at rest: tau* = m g r*
    (0.8, 0.0, 0.86328)
    >>> NominalTrajectory(PlantParameters(), Maneuver(t_f=2.5))
    Traceback (most recent call last):
    ...
    bbtool.base.errors.InfeasibleManeuverError: maneuver infeasible: ...
    """

    def __init__(
        self,
        plant: PlantParameters = PlantParameters(),
        maneuver: Maneuver | Reference = Maneuver(),
    ) -> None:
        if not isinstance(plant, PlantParameters):
            raise ParameterError(f"plant must be a bbtool PlantParameters, got {plant!r}")
        self.plant = plant
        self.reference = self.ball = as_reference(maneuver)  # ParameterError if neither
        self.maneuver = getattr(self.reference, "maneuver", None)
        peak, t_peak = self.reference.max_abs_acceleration
        argument = plant.inertia_ratio * peak / plant.g
        if not argument < 1.0:
            what = "maneuver" if isinstance(self.reference, RestToRest) else "reference"
            raise InfeasibleManeuverError(
                f"{what} infeasible: the arcsin argument of eq. (6), "
                f"(1 + J_B/(m R^2)) r*''/g, reaches {argument:.4g} at t = {t_peak:.4g} s "
                f"(it must stay below 1); "
                f"{self.reference.infeasibility_hint(plant, argument)}"
            )
        self.peak_arcsin_argument = argument
        farthest, t_far = self.reference.max_abs_position
        #: L - max |r*| [m]: how far the reference stays from the beam's ends (> 0).
        self.beam_margin = plant.beam_length - farthest
        if not self.beam_margin > 0.0:
            what = "maneuver" if isinstance(self.reference, RestToRest) else "reference"
            raise InfeasibleManeuverError(
                f"{what} infeasible: it leaves the beam, |r*| reaches {farthest:.4g} m at "
                f"t = {t_far:.4g} s, but the ball is on the beam only while |r| is below its "
                f"half-length L = {plant.beam_length:g} m (beam_length; margin "
                f"{self.beam_margin:.4g} m)", parameter="beam_length",
            )

    def __repr__(self) -> str:
        what = self.maneuver if self.maneuver is not None else self.reference
        return f"NominalTrajectory(plant={self.plant!r}, maneuver={what!r})"

    @property
    def description(self) -> str:
        """The reference in a few words, e.g. ``r* 0.8 -> 0.3 m on [2, 5.5] s``."""
        mv = self.maneuver
        if mv is None:
            return self.reference.describe()
        return f"r* {mv.r_init:g} -> {mv.r_final:g} m on [{mv.t_i:g}, {mv.t_f:g}] s"

    def moving_window(self, t0: float = 0.0, t_end: float = math.inf) -> tuple[float, float]:
        """The part of [t0, t_end] [s] where the nominal may change: [t_i, t_f] for a
        reference at rest outside it, extended to t0 (t_end) where it does not rest.

        Parameters
        ----------
        t0 : float, optional
            Start of the horizon [s].
        t_end : float, optional
            End of the horizon [s].

        Returns
        -------
        tuple of float
            The window (start, stop) [s].
        """
        ref = self.reference
        lo = float(ref.t_i) if ref.rest_before else float(t0)
        hi = float(ref.t_f) if ref.rest_after else float(t_end)
        return max(lo, float(t0)), min(hi, float(t_end))

    def analysis_window(self, margin: float = 1.0) -> tuple[float, float]:
        """A finite interval [s] outside which the nominal repeats what happens inside it:
        [t_i - margin, t_f + margin] for a reference at rest outside [t_i, t_f], one more
        period after t_f for a periodic one, and the reference's domain where it has one.

        Parameters
        ----------
        margin : float, optional
            Rest kept on each side of [t_i, t_f] [s].

        Returns
        -------
        tuple of float
            The interval (start, stop) [s].
        """
        ref = self.reference
        lo, hi = float(ref.t_i) - margin, float(ref.t_f) + margin
        if not ref.rest_after and getattr(ref, "period", None):
            hi += float(ref.period)
        domain = getattr(ref, "domain", (-math.inf, math.inf))
        return max(lo, float(domain[0])), min(hi, float(domain[1]))

    # -- Taylor series -------------------------------------------------------------
    def series(self, t, order: int = 0) -> tuple[Taylor, Taylor, Taylor]:
        """Taylor series (r*, theta_a*, tau*) at ``t``, each of the given order.

        Parameters
        ----------
        t : float
            The expansion time [s].
        order : int, optional
            The order of each series.

        Returns
        -------
        r, theta, tau : Taylor
            The series of r* [m], theta_a* [rad] and tau* [N m].
        """
        t = finite_times(t)
        order = count(order, "order (the highest derivative)")
        r = self.ball.taylor(t, order + 4)
        theta = approximate_angle(self.plant, r)
        tau = nominal_torque(self.plant, r, theta)
        return r.truncate(order), theta.truncate(order), tau

    def derivatives(self, t, order: int = 0) -> tuple[list, list, list]:
        """Derivatives 0..order of (r*, theta_a*, tau*) at ``t`` (float or array) [SI].

        Parameters
        ----------
        t : float or ndarray
            Times [s].
        order : int, optional
            The highest derivative wanted.

        Returns
        -------
        r, theta, tau : list
            ``order + 1`` derivatives each, of r* [m, m/s, ...], theta_a* [rad, rad/s, ...] and
            tau* [N m, N m/s, ...].
        """
        return tuple(s.derivative_values() for s in self.series(t, order))

    # -- plain values ----------------------------------------------------------------
    def state(self, t):
        """Nominal state x*(t) = (r*, r*', theta_a*, theta_a*') as an array of shape (4, ...).

        Parameters
        ----------
        t : float or ndarray
            Times [s].

        Returns
        -------
        ndarray
            x*(t) [m, m/s, rad, rad/s].
        """
        r, theta, _ = self.derivatives(t, 1)
        return np.array([r[0], r[1], theta[0], theta[1]])

    def torque(self, t):
        """Nominal torque tau*(t) of eq. (7) [N m].

        Parameters
        ----------
        t : float or ndarray
            Times [s].

        Returns
        -------
        float or ndarray
            tau*(t) [N m].
        """
        return self.series(t, 0)[2].value

    def outputs(self, t: float) -> tuple[float, float, float, float, float]:
        """(r_ref, r_ref_dot, theta_ref, theta_ref_dot, tau_ref) at a scalar time, on floats.

        Parameters
        ----------
        t : float
            A time [s].

        Returns
        -------
        tuple of float
            The five outputs [m, m/s, rad, rad/s, N m].
        """
        r, theta, tau = self.derivatives(float(t), 1)
        return r[0], r[1], theta[0], theta[1], tau[0]

    def output_array(self, t) -> np.ndarray:
        """The planner's outputs (:data:`NOMINAL_SIGNALS`) at an array of times, shape (N, 5).

        Parameters
        ----------
        t : ndarray
            Times [s], shape (N,).

        Returns
        -------
        ndarray
            The outputs [m, m/s, rad, rad/s, N m], shape (N, 5).
        """
        r, theta, tau = self.derivatives(np.atleast_1d(np.asarray(t, dtype=float)), 1)
        return np.stack([r[0], r[1], theta[0], theta[1], tau[0]], axis=-1)

    @cached_property
    def schedule(self) -> Schedule:
        """Verified table of :meth:`output_array` (error below 1e-11 of each signal's range)."""
        return Schedule.build(self.output_array, self.reference)

    def table(self, t) -> dict[str, np.ndarray]:
        """The planning table of ``bbtool plan``: one array per column, ``t`` first.

        Parameters
        ----------
        t : ndarray
            Times [s].

        Returns
        -------
        dict of str to ndarray
            The columns (``t`` [s], then the nominal signals, SI units).
        """
        t = np.asarray(t, dtype=float)
        r, theta, tau = self.derivatives(t, 2)
        return {
            "t": t,
            "r_ref": r[0],
            "r_ref_dot": r[1],
            "r_ref_ddot": r[2],
            "theta_ref": theta[0],
            "theta_ref_dot": theta[1],
            "theta_ref_ddot": theta[2],
            "tau_ref": tau[0],
            "centripetal_force": centripetal_force(self.plant, r[0], theta[1]),
        }


def planner_system(
    nominal: NominalTrajectory, name: str = "planner", tabulated: bool = True
) -> ct.NonlinearIOSystem:
    """The planner as a zero-input, zero-state IO system whose outputs depend on t alone.

    Outputs ``r_ref, r_ref_dot, theta_ref, theta_ref_dot, tau_ref``: the nominal state
    x*(t) and torque tau*(t) of eq. (5)-(7).  With ``tabulated=True`` (default) they are
    read from the verified table :attr:`NominalTrajectory.schedule`; with ``False`` the
    exact formulas are evaluated at every call (slower, same values to 1e-11).

    Parameters
    ----------
    nominal : NominalTrajectory
        The planned motion.
    name : str, optional
        The system's name in interconnections.
    tabulated : bool, optional
        Read the outputs from the verified table (else evaluate the formulas).

    Returns
    -------
    NonlinearIOSystem
        The planner.
    """
    if not hasattr(nominal, "schedule" if tabulated else "outputs"):  # duck-typed stacks too
        instance_of(nominal, "nominal", NominalTrajectory, "a bbtool NominalTrajectory")
    if tabulated:
        table = nominal.schedule

        def outfcn(t, x, u, params):
            return table(t)

    else:

        def outfcn(t, x, u, params):
            return np.array(nominal.outputs(t))

    import control as ct  # here, not at the top: plan/rank/gains never build IO systems

    signals = {"inputs": 0, "outputs": list(NOMINAL_SIGNALS), "name": name}
    if not tabulated:
        return ct.nlsys(None, outfcn, **signals)
    from .systems import KernelSystem

    # the table on plain floats, for bbtool.sim.fused (see bbtool.loops.blocks)
    def kernel(params, tables):
        (nominal_table,) = tables
        return (lambda t, x, u: nominal_table.at(t)), None

    return KernelSystem(None, outfcn, kernel=kernel, tables=(table,), **signals)
