"""The blocks of section 4 and of the rig as python-control IO systems.

Every block is a ``control.NonlinearIOSystem`` with named signals, so that
``control.interconnect`` joins them by name (:func:`bbtool.design.loop.wiring` says which
names a loop uses; :func:`bbtool.loops.diagram.loop_system` joins them):

========================  =====================================  ==========================
block                     inputs                                 outputs
========================  =====================================  ==========================
plant (model)             tau                                    r, r_dot, theta, theta_dot
planner (planning)        --                                     r_ref, r_ref_dot, theta_ref,
                                                                 theta_ref_dot, tau_ref
state feedback (4.1)      r, r_dot, theta, theta_dot + nominal   tau
observer (4.2)            r, tau + nominal                       r_hat, r_dot_hat, theta_hat,
                                                                 theta_dot_hat
sensor (rig)              r, r_noise                             r_measured
actuator (rig)            tau, tau_dist                          tau_sat, tau_applied
========================  =====================================  ==========================

The output feedback of section 4.2, tau = tau* - k^T x_hat_delta, is the state-feedback
block fed with the observer's estimate: ``state_feedback_block(k, measured=HAT_SIGNALS)``;
with the gains of :class:`bbtool.design.integral.IntegralFeedback` it is the law with
integral action (one state more, z' = r_m - r*).

The blocks read the time-varying quantities (k(t), H(t), the entries of A(t), b(t))
from verified tables (:class:`bbtool.base.schedule.Schedule`): one small dot product per
call instead of re-running the exact formulas, which the tables reproduce to 1e-11 of
each signal's range.

Each block is a :class:`bbtool.paper.systems.KernelSystem`: it also carries its equations
as a *kernel* (``block.kernel``, see :mod:`bbtool.sim.fused`): functions of plain floats
that the block's own ``outfcn`` and ``updfcn`` call, and that the fused evaluator calls
directly, without small numpy arrays.
"""

from __future__ import annotations

import numpy as np

from ..design.feedback import StateFeedback
from ..design.integral import INTEGRAL_STATE, IntegralFeedback
from ..design.loop import (
    HAT_SIGNALS,
    applied_torque,
    feedback_torque,
    integral_rate,
    measured_position,
    observer_estimate,
    observer_rate,
    saturated_torque,
)
from ..design.observer import ObserverGains
from ..paper.ltv import linearization_schedule
from ..paper.model import STATE_NAMES, plant_system
from ..paper.planning import NOMINAL_SIGNALS, planner_system
from ..paper.systems import KernelSystem

__all__ = [
    "STATE_NAMES",
    "NOMINAL_SIGNALS",
    "HAT_SIGNALS",
    "OBSERVER_STATES",
    "plant_system",
    "planner_system",
    "state_feedback_block",
    "observer_block",
    "sensor_block",
    "actuator_block",
    "linearization_schedule",
]

#: The observer's states: the incremental estimate x_hat_delta of section 4.2.
OBSERVER_STATES = ("r_delta_hat", "r_dot_delta_hat", "theta_delta_hat", "theta_dot_delta_hat")


def state_feedback_block(
    feedback: StateFeedback | IntegralFeedback,
    *,
    measured=STATE_NAMES,
    position: str = "r_measured",
    name: str = "controller",
) -> KernelSystem:
    """The time-varying state feedback of section 4.1 as an IO system.

    tau = tau*(t) - k(t)^T (x - x*(t)) (:func:`bbtool.design.loop.feedback_torque`), with
    x read from the signals ``measured`` (the plant state by default, or the observer's
    :data:`HAT_SIGNALS` for output feedback) and x*, tau* from the planner's
    :data:`~bbtool.paper.planning.NOMINAL_SIGNALS`; a static system.  With integral action
    (``feedback`` an :class:`~bbtool.design.integral.IntegralFeedback`) it has the state
    z [m s], z' = r_m - r*(t) (:func:`~bbtool.design.loop.integral_rate`, r_m the signal
    ``position``, an input of its own unless ``measured`` holds it), and
    tau = tau* - k^T (x - x*) - k_I z.  Output ``tau`` [N m].

    Parameters
    ----------
    feedback : StateFeedback or IntegralFeedback
        The gain schedule k(t) of eq. (18) (any design of :mod:`bbtool.design.feedback`),
        or k_a(t) = (k, k_I) with integral action.
    measured : sequence of 4 str
        The input signals read as x (default the plant's states r, r_dot, theta, theta_dot
        [m, m/s, rad, rad/s]).
    position : str
        The measured ball position [m] the integrator reads (integral action only).
    name : str
        The system's name in an interconnection.

    Returns
    -------
    KernelSystem
        An IO system with inputs ``measured``, the nominal signals (and ``position``) and
        one output, ``tau`` [N m].
    """
    gains = feedback.schedule
    integral = isinstance(feedback, IntegralFeedback)
    measured = tuple(measured)
    extra = [position] if integral and position not in measured else []
    i = measured.index(position) if integral and not extra else 9  # r_m among the inputs

    def kernel(params, tables):
        (k,) = tables
        if not integral:
            return (lambda t, x, u: (feedback_torque(k.at(t), u),)), None
        return (
            lambda t, x, u: (feedback_torque(k.at(t), u, x[0]),),
            lambda t, x, u: (integral_rate(u[i], u[4]),),
        )

    torque = kernel(None, (gains,))[0]

    def outfcn(t, x, u, params):
        if u.ndim > 1:  # a batch of inputs, one column per member (t scalar or (B,))
            k = np.reshape(gains(t), (5 if integral else 4, -1))
            return feedback_torque(k, u, x[0] if integral else None)[None]
        return np.array(torque(t, x.tolist(), u.tolist()))  # plain floats: faster than numpy

    def updfcn(t, x, u, params):
        return integral_rate(u[i : i + 1], u[4:5])

    dynamics = {"states": [INTEGRAL_STATE]} if integral else {}
    return KernelSystem(
        updfcn if integral else None, outfcn, kernel=kernel, tables=(gains,), feedthrough=True,
        inputs=[*measured, *NOMINAL_SIGNALS, *extra], outputs=["tau"], name=name, **dynamics,
    )  # fmt: skip


def observer_block(
    observer: ObserverGains,
    *,
    measured: str = "r",
    torque: str = "tau",
    name: str = "observer",
) -> KernelSystem:
    """The time-varying Luenberger observer of section 4.2 as an IO system.

    States x_hat_delta (:data:`OBSERVER_STATES`), driven by the measured ball position
    ``r`` [m], the applied torque ``tau`` [N m] and the nominal:

        x_hat_delta' = A(t) x_hat_delta + b(t) (tau - tau*) + H(t) (r - r* - x_hat_delta_1)

    (:func:`bbtool.design.loop.observer_rate`).  Outputs the estimate of the full state,
    x_hat = x*(t) + x_hat_delta (:data:`HAT_SIGNALS`).  The initial state is the initial
    estimation offset x_hat(0) - x*(0) (zero for an estimate that starts on the nominal).
    ``measured`` and ``torque`` name the input signals of r and tau (e.g. a noisy
    ``r_measured`` and a saturated ``tau_sat``, see :mod:`bbtool.loops.rig`).

    Parameters
    ----------
    observer : ObserverGains
        The observer gains H(t) and the linearization A(t), b(t) they were designed on.
    measured : str
        Name of the input signal of the measured ball position [m].
    torque : str
        Name of the input signal of the applied torque [N m].
    name : str
        The system's name in an interconnection.

    Returns
    -------
    KernelSystem
        An IO system with the four states :data:`OBSERVER_STATES` and the four outputs
        :data:`HAT_SIGNALS` [m, m/s, rad, rad/s].
    """
    tables = (observer.linearization, observer.schedule)

    def kernel(params, tables):
        entries, gains = tables
        return (
            lambda t, x, u: observer_estimate(x, u),
            lambda t, x, u: observer_rate(entries.at(t), gains.at(t), x, u),
        )

    update = kernel(None, tables)[1]
    entries, gains = tables

    def updfcn(t, x, u, params):
        if x.ndim == 1 and not np.ndim(t):
            return np.array(update(t, x.tolist(), u.tolist()))
        # a batch: one time per member (rows of shape (B,)) and/or one column per member
        a, h = (entries(t), gains(t)) if np.ndim(t) else (entries.at(t), gains.at(t))
        return np.array(observer_rate(a, h, x if x.ndim > 1 else x.tolist(), u))

    def outfcn(t, x, u, params):
        return np.array(observer_estimate(x, u))

    return KernelSystem(
        updfcn,
        outfcn,
        kernel=kernel,
        tables=tables,
        feedthrough=NOMINAL_SIGNALS,  # the estimate x* + x_hat_delta reads the nominal
        inputs=[measured, torque, *NOMINAL_SIGNALS],
        states=list(OBSERVER_STATES),
        outputs=list(HAT_SIGNALS),
        name=name,
    )


def sensor_block(name: str = "sensor"):
    """The measured ball position r_measured = r + r_noise [m], a static IO system
    (:func:`bbtool.design.loop.measured_position`).

    Parameters
    ----------
    name : str
        The system's name.

    Returns
    -------
    KernelSystem
        Inputs ``r``, ``r_noise``; output ``r_measured``.
    """
    def measured(t, x, u):
        return (measured_position(u[0], u[1]),)

    def outfcn(t, x, u, params):
        return np.array(measured(t, x, u))

    return KernelSystem(
        None, outfcn, kernel=lambda params, tables: (measured, None), feedthrough=True,
        inputs=["r", "r_noise"], outputs=["r_measured"], name=name,
    )  # fmt: skip


def actuator_block(tau_max: float | None, name: str = "actuator"):
    """The actuator: tau_sat = clip(tau, -tau_max, tau_max), tau_applied = tau_sat + tau_dist
    (:func:`bbtool.design.loop.saturated_torque`, :func:`~bbtool.design.loop.applied_torque`).

    Inputs ``tau`` (the controller's command) and ``tau_dist`` [N m]; outputs ``tau_sat``
    (what the controller knows it applied) and ``tau_applied`` (the torque on the beam).

    Parameters
    ----------
    tau_max : float or None
        Limit on |tau| [N m]; None: no saturation.
    name : str
        The system's name.

    Returns
    -------
    KernelSystem
        The actuator.
    """
    limit = None if tau_max is None else float(tau_max)

    def torques(t, x, u):
        tau_sat = saturated_torque(u[0], limit)
        return (tau_sat, applied_torque(tau_sat, u[1]))

    def outfcn(t, x, u, params):
        return np.stack(torques(t, x, u))

    return KernelSystem(
        None, outfcn, kernel=lambda params, tables: (torques, None), feedthrough=True,
        inputs=["tau", "tau_dist"], outputs=["tau_sat", "tau_applied"], name=name,
    )  # fmt: skip
