"""The controller and observer of section 4 as python-control IO systems.

Every block is a ``control.NonlinearIOSystem`` with named signals, so that
``control.interconnect`` joins them by name:

========================  =====================================  ==========================
block                     inputs                                 outputs
========================  =====================================  ==========================
plant (model)             tau                                    r, r_dot, theta, theta_dot
planner (planning)        --                                     r_ref, r_ref_dot, theta_ref,
                                                                 theta_ref_dot, tau_ref
state feedback (4.1)      r, r_dot, theta, theta_dot + nominal   tau
observer (4.2)            r, tau + nominal                       r_hat, r_dot_hat, theta_hat,
                                                                 theta_dot_hat
========================  =====================================  ==========================

The output feedback of section 4.2, tau = tau* - k^T x_hat_delta, is the state-feedback
block fed with the observer's estimate: ``state_feedback_block(k, measured=HAT_SIGNALS)``.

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
    "linearization_schedule",
]

#: The observer's estimate of the full state, x_hat = x*(t) + x_hat_delta.
HAT_SIGNALS = ("r_hat", "r_dot_hat", "theta_hat", "theta_dot_hat")

#: The observer's states: the incremental estimate x_hat_delta of section 4.2.
OBSERVER_STATES = ("r_delta_hat", "r_dot_delta_hat", "theta_delta_hat", "theta_dot_delta_hat")


def state_feedback_block(
    feedback: StateFeedback, *, measured=STATE_NAMES, name: str = "controller"
) -> KernelSystem:
    """The time-varying state feedback of section 4.1 as a static IO system.

    tau = tau*(t) - k(t)^T (x - x*(t)), with x read from the signals ``measured`` (the
    plant state by default, or the observer's :data:`HAT_SIGNALS` for output feedback)
    and x*, tau* from the planner's :data:`NOMINAL_SIGNALS`.  Output ``tau`` [N m].
    """
    gains = feedback.schedule

    def torque(t, x, u):
        """tau = tau* - k^T (x - x*) from floats, or from rows of one run's samples."""
        k1, k2, k3, k4 = gains.at(t)
        r, r_dot, theta, theta_dot, r_ref, r_ref_dot, theta_ref, theta_ref_dot, tau_ref = u
        return (
            tau_ref
            - k1 * (r - r_ref)
            - k2 * (r_dot - r_ref_dot)
            - k3 * (theta - theta_ref)
            - k4 * (theta_dot - theta_ref_dot),
        )

    def outfcn(t, x, u, params):
        if u.ndim > 1:  # a batch of inputs, one column per member (t scalar or (B,))
            k1, k2, k3, k4 = np.reshape(gains(t), (4, -1))
            d = u[0:4] - u[4:8]
            # element by element: each member's torque depends on its own column only
            return (u[8] - (k1 * d[0] + k2 * d[1] + k3 * d[2] + k4 * d[3]))[None]
        return np.array(torque(t, x, u.tolist()))  # plain floats: faster than numpy scalars

    return KernelSystem(
        None, outfcn, kernel=lambda params: (torque, None), feedthrough=True,
        inputs=[*measured, *NOMINAL_SIGNALS], outputs=["tau"], name=name,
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

        x_hat_delta' = A(t) x_hat_delta + b(t) (tau - tau*) + H(t) (r - r* - x_hat_delta_1).

    Outputs the estimate of the full state, x_hat = x*(t) + x_hat_delta
    (:data:`HAT_SIGNALS`).  The initial state is the initial estimation offset
    x_hat(0) - x*(0) (zero for an estimate that starts on the nominal).  ``measured`` and
    ``torque`` name the input signals of r and tau (e.g. a noisy ``r_measured`` and a
    saturated ``tau_sat``, see :mod:`bbtool.loops.rig`).
    """
    gains = observer.schedule
    entries = observer.linearization

    def rate(a, h, x, innovation, u_delta):
        """x_hat_delta' from A(t), b(t) entries ``a``, gains ``h`` and the estimate ``x``."""
        a21, a23, a24, a41, a42, a43, a44, b4 = a
        h1, h2, h3, h4 = h
        x0, x1, x2, x3 = x
        return (
            x1 + h1 * innovation,
            a21 * x0 + a23 * x2 + a24 * x3 + h2 * innovation,
            x3 + h3 * innovation,
            a41 * x0 + a42 * x1 + a43 * x2 + a44 * x3 + b4 * u_delta + h4 * innovation,
        )

    def update(t, x, u):
        """The observer's right-hand side on plain floats (the kernel)."""
        r, tau, r_ref, _, _, _, tau_ref = u
        return rate(entries.at(t), gains.at(t), x, r - r_ref - x[0], tau - tau_ref)

    def updfcn(t, x, u, params):
        if x.ndim == 1 and not np.ndim(t):
            return np.array(update(t, x.tolist(), u.tolist()))
        # a batch: one time per member (rows of shape (B,)) and/or one column per member
        a, h = (entries(t), gains(t)) if np.ndim(t) else (entries.at(t), gains.at(t))
        if x.ndim > 1:
            return np.array(rate(a, h, x, u[0] - u[2] - x[0], u[1] - u[6]))
        return np.array(rate(a, h, x.tolist(), u[0] - u[2] - x[0], u[1] - u[6]))

    def estimate(t, x, u):
        """x_hat = x* + x_hat_delta, from floats, numpy arrays or rows of samples."""
        return (u[2] + x[0], u[3] + x[1], u[4] + x[2], u[5] + x[3])

    def outfcn(t, x, u, params):
        return np.array(estimate(t, x, u))

    return KernelSystem(
        updfcn,
        outfcn,
        kernel=lambda params: (estimate, update),
        feedthrough=True,  # the estimate x* + x_hat_delta reads the nominal
        inputs=[measured, torque, *NOMINAL_SIGNALS],
        states=list(OBSERVER_STATES),
        outputs=list(HAT_SIGNALS),
        name=name,
    )
