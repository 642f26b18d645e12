"""What a closed loop is built from, and its equations, each written once.

A :class:`LoopDesign` names the pieces of a closed loop -- the nominal, the control law
(state feedback k(t) of sec. 4.1, with or without integral action), the observer H(t) of
sec. 4.2, and the rig's terms (:class:`bbtool.loops.rig.Rig`: sensor noise, actuator
limit, disturbance, plant mismatch) -- so that every simulator reads the same
description of the loop it runs: the python-control loops of :mod:`bbtool.loops` carry
it (:class:`bbtool.paper.systems.ClosedLoop`), and the batch right-hand sides of
:mod:`bbtool.sim` evaluate it.

The equations of the loop's blocks, beside the plant's eq. (2)
(:func:`bbtool.paper.model.state_derivative`) and the nominal (the planner's table), as
plain functions of the values the block reads at time t (gains, entries of A(t), b(t))
and of its inputs ``u`` in the block's order.  They are arithmetic only, so they take
floats (one run), rows of samples (the outputs of one run) or the traced rows of a batch
(:mod:`bbtool.sim.inplace`) alike; the blocks of :mod:`bbtool.loops` are these functions:

* :func:`feedback_torque` -- the control law of sec. 4.1, tau = tau* - k^T (x - x*);
* :func:`integral_rate` -- the integrator z' = r_m - r*, and :func:`feedback_torque` with
  ``z`` the law with integral action, tau = tau* - k^T (x - x*) - k_I z;
* :func:`observer_rate`, :func:`observer_estimate` -- the Luenberger observer of sec. 4.2;
* :func:`measured_position`, :func:`saturated_torque`, :func:`applied_torque` -- the rig's
  sensor (r + n), actuator limit (clip to +-tau_max) and disturbance (tau_sat + d).

Which signal joins which block is written once too: :func:`wiring` reads it off a
:class:`LoopDesign` (state or output feedback, ideal or on the rig), and
:func:`bbtool.loops.diagram.loop_system` builds the python-control loop from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.parameters import PlantParameters
from ..paper.model import STATE_NAMES
from ..paper.planning import NOMINAL_SIGNALS

__all__ = [
    "CONTROLLERS",
    "HAT_SIGNALS",
    "EXOGENOUS_INPUTS",
    "RIG_OUTPUTS",
    "LoopDesign",
    "Wiring",
    "wiring",
    "beam_length_of",
    "feedback_torque",
    "integral_rate",
    "observer_rate",
    "observer_estimate",
    "measured_position",
    "saturated_torque",
    "applied_torque",
]

#: The control laws: state feedback (sec. 4.1) or output feedback through the observer.
CONTROLLERS = ("state", "output")

#: The observer's estimate of the full state, x_hat = x*(t) + x_hat_delta (sec. 4.2).
HAT_SIGNALS = ("r_hat", "r_dot_hat", "theta_hat", "theta_dot_hat")

#: Named exogenous inputs of a rig loop: measurement noise on r [m], torque disturbance [N m].
EXOGENOUS_INPUTS = ("r_noise", "tau_dist")

#: Extra outputs of a rig loop: the measured position [m], the torque on the beam [N m].
RIG_OUTPUTS = ("r_measured", "tau_applied")


@dataclass(frozen=True)
class LoopDesign:
    """The design of one closed loop.

    Parameters
    ----------
    nominal : NominalTrajectory
        The planned maneuver (x*(t), tau*(t) of eq. (5)-(7)) and the design plant.
    rig : Rig or None
        How the simulated loop differs from the design model
        (:class:`bbtool.loops.rig.Rig`); None: the ideal loop (no inputs, no actuator
        limit, the design plant).
    controller : {"state", "output"}
        State feedback (sec. 4.1) or output feedback from the observer's estimate (4.2).
    feedback : StateFeedback
        The gains k(t).
    observer : ObserverGains, optional
        The observer gains H(t) (output feedback only).
    integral : IntegralFeedback, optional
        Gains (k(t), k_I(t)) with integral action; replaces ``feedback`` in the law.
    """

    nominal: Any
    rig: Any
    controller: str
    feedback: Any
    observer: Any = None
    integral: Any = None


@dataclass(frozen=True)
class Wiring:
    """The signals that join the blocks of a closed loop (``control.interconnect`` joins
    the blocks by these names).

    Parameters
    ----------
    inputs : tuple of str
        The loop's external inputs (the rig's :data:`EXOGENOUS_INPUTS`, or none).
    outputs : tuple of str
        The loop's outputs, in order.
    position : str
        The ball position [m] the observer and the integrator read: ``r``, or the
        sensor's ``r_measured`` on the rig.
    torque : str
        The plant's input [N m]: ``tau``, or the actuator's ``tau_applied`` on the rig.
    known_torque : str
        The torque [N m] the observer is told of: ``tau``, or ``tau_sat`` on the rig.
    fed_back : tuple of str
        The four signals the control law reads as x (m, m/s, rad, rad/s).
    unused : tuple of str
        Block outputs no block reads (``block.signal``).
    """

    inputs: tuple
    outputs: tuple
    position: str
    torque: str
    known_torque: str
    fed_back: tuple
    unused: tuple


def wiring(design: LoopDesign) -> Wiring:
    """The signals of the loop ``design`` describes.

    The blocks are the plant (eq. (2)), the planner (x*, tau*), on the rig the sensor
    (r + n) and the actuator (limit, disturbance), for output feedback the observer of
    sec. 4.2, and the control law; the ideal loop's law reads the plant's state (sec. 4.1)
    or the estimate, the rig's reads the measured r in place of r.

    Parameters
    ----------
    design : LoopDesign
        The loop.

    Returns
    -------
    Wiring
        Its signals.
    """
    rig = design.rig is not None
    observed = design.controller == "output"
    position = "r_measured" if rig else "r"
    outputs = (*STATE_NAMES, "tau", *NOMINAL_SIGNALS, *(HAT_SIGNALS if observed else ()),
               *(RIG_OUTPUTS if rig else ()))  # fmt: skip
    return Wiring(
        inputs=EXOGENOUS_INPUTS if rig else (),
        outputs=outputs,
        position=position,
        torque="tau_applied" if rig else "tau",
        known_torque="tau_sat" if rig else "tau",
        fed_back=HAT_SIGNALS if observed else (position, *STATE_NAMES[1:]),
        unused=("actuator.tau_sat",) if rig and not observed else (),
    )


def beam_length_of(loop, beam_length: float | None = None) -> float:
    """The beam half-length [m] of a run: ``beam_length`` if given, else the loop's own
    (``beam_length`` of a :class:`bbtool.paper.systems.ClosedLoop` or its fused system),
    else the default plant's.

    Parameters
    ----------
    loop : NonlinearIOSystem
        The loop simulated.
    beam_length : float, optional
        Half-length L of the beam [m].

    Returns
    -------
    float
        L [m].
    """
    if beam_length is None:
        beam_length = getattr(loop, "beam_length", None)
    return PlantParameters().beam_length if beam_length is None else beam_length


def feedback_torque(k, u, z=None):
    """tau = tau*(t) - k(t)^T (x - x*(t)) [- k_I(t) z] [N m], the law of sec. 4.1.

    ``k``: (k1, k2, k3, k4[, k_I]) at t; ``u``: the fed-back state x (r, r_dot, theta,
    theta_dot: the plant's, the measured or the estimate), then the nominal (r_ref,
    r_ref_dot, theta_ref, theta_ref_dot, tau_ref); ``z``: the integrator's state [m s]
    (integral action, :mod:`bbtool.design.integral`), or None.

    Parameters
    ----------
    k : sequence of float or of ndarray
        The gains at t.
    u : sequence of float or of ndarray
        The fed-back state, then the nominal, in SI units.
    z : float or ndarray, optional
        The integrator's state [m s].

    Returns
    -------
    float or ndarray
        tau [N m].
    """
    tau = (
        u[8]
        - k[0] * (u[0] - u[4])
        - k[1] * (u[1] - u[5])
        - k[2] * (u[2] - u[6])
        - k[3] * (u[3] - u[7])
    )
    return tau if z is None else tau - k[4] * z


def integral_rate(r_measured, r_ref):
    """z' = r_m - r*(t) [m]: the integral of the measured tracking error.

    Parameters
    ----------
    r_measured : float or ndarray
        The measured ball position [m].
    r_ref : float or ndarray
        r*(t) [m].

    Returns
    -------
    float or ndarray
        z' [m].
    """
    return r_measured - r_ref


def observer_rate(a, h, x, u):
    """x_hat_delta' of the observer of sec. 4.2 (eq. (8) with the output injection):

        x_hat_delta' = A(t) x_hat_delta + b(t) (tau - tau*) + H(t) (r - r* - x_hat_delta_1),

    ``a``: the entries (a21, a23, a24, a41, a42, a43, a44, b4) of A(t), b(t); ``h``: H(t);
    ``x``: x_hat_delta; ``u``: the measured r [m], the torque tau [N m] the controller
    applied, then the nominal (r_ref ... tau_ref).

    Parameters
    ----------
    a : sequence of float
        The entries of A(t), b(t) at t.
    h : sequence of 4 float
        H(t).
    x : sequence of 4 float
        x_hat_delta (m, m/s, rad, rad/s).
    u : sequence of float
        The measured r [m], the torque [N m], then the nominal.

    Returns
    -------
    tuple of 4 float
        x_hat_delta' (m/s, m/s^2, rad/s, rad/s^2).
    """
    a21, a23, a24, a41, a42, a43, a44, b4 = a
    h1, h2, h3, h4 = h
    x0, x1, x2, x3 = x
    innovation = u[0] - u[2] - x0
    u_delta = u[1] - u[6]
    return (
        x1 + h1 * innovation,
        a21 * x0 + a23 * x2 + a24 * x3 + h2 * innovation,
        x3 + h3 * innovation,
        a41 * x0 + a42 * x1 + a43 * x2 + a44 * x3 + b4 * u_delta + h4 * innovation,
    )


def observer_estimate(x, u):
    """x_hat = x*(t) + x_hat_delta: the observer's estimate of the full state (``u`` as for
    :func:`observer_rate`).

    Parameters
    ----------
    x : sequence of 4 float
        x_hat_delta (m, m/s, rad, rad/s).
    u : sequence of float
        As for :func:`observer_rate`.

    Returns
    -------
    tuple of 4 float
        x_hat (m, m/s, rad, rad/s).
    """
    return (u[2] + x[0], u[3] + x[1], u[4] + x[2], u[5] + x[3])


def measured_position(r, noise):
    """r_m = r + n [m]: the ball position the sensor reports.

    Parameters
    ----------
    r : float or ndarray
        The ball position [m].
    noise : float or ndarray
        The sensor's noise [m].

    Returns
    -------
    float or ndarray
        r_m [m].
    """
    return r + noise


def saturated_torque(tau, tau_max):
    """tau_sat = clip(tau, -tau_max, tau_max) [N m] (``tau_max`` None: no limit).

    Parameters
    ----------
    tau : float or ndarray
        The command [N m].
    tau_max : float or None
        The limit [N m].

    Returns
    -------
    float or ndarray
        tau_sat [N m].
    """
    return tau if tau_max is None else np.clip(tau, -tau_max, tau_max)


def applied_torque(tau_sat, disturbance):
    """tau_applied = tau_sat + d [N m]: the torque on the beam.

    Parameters
    ----------
    tau_sat : float or ndarray
        The saturated command [N m].
    disturbance : float or ndarray
        The torque disturbance d [N m].

    Returns
    -------
    float or ndarray
        tau_applied [N m].
    """
    return tau_sat + disturbance
