"""Block diagrams of section 4: the closed loops, joined with ``control.interconnect``.

:func:`state_feedback_loop` (section 4.1, Figure 4)::

    planner ──x*,tau*──> controller ──tau──> plant ──x──┐
                             ^───────────────────────────┘

:func:`output_feedback_loop` (section 4.2, Figures 5 and 6)::

    planner ──x*,tau*──> observer ──x_hat──> controller ──tau──> plant ──r──┐
                            ^  ^──────────────tau────────────┘               │
                            └────────────────────────────────────────────────┘

Both return the ``InterconnectedSystem`` with named outputs (:data:`STATE_LOOP_OUTPUTS`,
:data:`OUTPUT_LOOP_OUTPUTS`), so ``resp.outputs['r']`` and ``resp.plot()`` work.  Any
block can be replaced by one with the same signal names (see :func:`closed_loop`).
:func:`simulate` runs ``control.input_output_response`` with explicit evaluation times
and tolerances, and stops a diverging run at the time it diverges.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import control as ct
import numpy as np

from .blocks import (
    HAT_SIGNALS,
    NOMINAL_SIGNALS,
    STATE_NAMES,
    observer_block,
    planner_system,
    plant_system,
    state_feedback_block,
)
from .errors import ParameterError, SimulationError
from .feedback import StateFeedback
from .observer import ObserverGains
from .parameters import PlantParameters
from .planning import NominalTrajectory
from .poles import DEFAULT_OBSERVER_POLES, PAPER_POLES

__all__ = [
    "STATE_LOOP_OUTPUTS",
    "OUTPUT_LOOP_OUTPUTS",
    "closed_loop",
    "state_feedback_loop",
    "output_feedback_loop",
    "initial_state",
    "simulate",
]

#: Outputs of the state-feedback loop, in order (the columns of ``bbtool simulate``).
STATE_LOOP_OUTPUTS = (*STATE_NAMES, "tau", *NOMINAL_SIGNALS)

#: Outputs of the output-feedback loop: those of the state loop and the estimate.
OUTPUT_LOOP_OUTPUTS = (*STATE_LOOP_OUTPUTS, *HAT_SIGNALS)


def closed_loop(blocks: Sequence, outputs: Sequence[str], name: str = "closed_loop"):
    """Join IO systems by signal name into a closed loop without external inputs.

    ``blocks`` are any ``control`` IO systems whose input and output names match
    (e.g. bbtool's plant, planner, controller and observer, or replacements of them).
    """
    return ct.interconnect(
        list(blocks), inplist=[], outlist=list(outputs), outputs=list(outputs), name=name
    )


def state_feedback_loop(
    nominal: NominalTrajectory | None = None,
    *,
    plant: PlantParameters | None = None,
    poles=PAPER_POLES,
    design: str = "paper",
    feedback: StateFeedback | None = None,
):
    """The closed loop of section 4.1: tau = tau*(t) - k(t)^T (x - x*(t)).

    Parameters
    ----------
    nominal : NominalTrajectory, optional
        The planned maneuver (default: the paper's plant and maneuver).
    plant : PlantParameters, optional
        The *actual* plant, if it differs from the one the nominal was planned for
        (robustness studies); default ``nominal.plant``.
    poles, design
        Passed to :class:`StateFeedback` unless ``feedback`` is given.
    """
    nominal = nominal or NominalTrajectory()
    feedback = feedback or StateFeedback(nominal, poles, design)
    blocks = [
        plant_system(plant or nominal.plant),
        planner_system(nominal),
        state_feedback_block(feedback),
    ]
    return closed_loop(blocks, STATE_LOOP_OUTPUTS, name="state_feedback_loop")


def output_feedback_loop(
    nominal: NominalTrajectory | None = None,
    *,
    plant: PlantParameters | None = None,
    poles=PAPER_POLES,
    observer_poles=DEFAULT_OBSERVER_POLES,
    design: str = "paper",
    feedback: StateFeedback | None = None,
    observer: ObserverGains | None = None,
):
    """The closed loop of section 4.2: observer from r, tau = tau* - k^T x_hat_delta."""
    nominal = nominal or NominalTrajectory()
    feedback = feedback or StateFeedback(nominal, poles, design)
    observer = observer or ObserverGains(nominal, observer_poles, design)
    blocks = [
        plant_system(plant or nominal.plant),
        planner_system(nominal),
        observer_block(observer),
        state_feedback_block(feedback, measured=HAT_SIGNALS),
    ]
    return closed_loop(blocks, OUTPUT_LOOP_OUTPUTS, name="output_feedback_loop")


def _state_vector(value, name: str, default) -> np.ndarray:
    if value is None:
        return np.asarray(default, dtype=float)
    try:
        x = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be 4 numbers (r, r_dot, theta, theta_dot)") from None
    if x.shape != (4,):
        raise ParameterError(
            f"{name} must have 4 entries (r [m], r_dot [m/s], theta [rad], theta_dot [rad/s]), "
            f"got {x.size}"
        )
    if not np.isfinite(x).all():
        raise ParameterError(f"{name} must be finite, got {x.tolist()}")
    return x


def initial_state(loop, nominal: NominalTrajectory, x0=None, xhat0=None, t0: float = 0.0):
    """The initial state vector of a loop built by this module.

    ``x0`` is the plant's initial state (default: the nominal state x*(t0)); ``xhat0`` the
    observer's initial estimate of the full state (default x*(t0), a zero incremental
    estimate), used only when the loop has an observer.
    """
    nominal_x0 = nominal.state(float(t0))
    x = _state_vector(x0, "x0", nominal_x0)
    if math.isclose(abs(x[2]), math.pi / 2) or abs(x[2]) > math.pi / 2:
        raise ParameterError(f"x0: |theta| must be below pi/2 rad, got {x[2]:g}")
    parts = [x]
    if loop.nstates > 4:
        parts.append(_state_vector(xhat0, "xhat0", nominal_x0) - nominal_x0)
    return np.concatenate(parts)


def simulate(
    loop,
    timepts,
    initial_state,
    *,
    method: str = "RK45",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    theta_limit: float = math.pi / 2,
    r_limit: float | None = None,
    params: dict | None = None,
    fast: bool = True,
    inputs=None,
    input_times=None,
) -> ct.TimeResponseData:
    """Simulate a closed loop with ``control.input_output_response``.

    Parameters
    ----------
    loop : InterconnectedSystem
        A loop whose first four states are the plant's (r, r_dot, theta, theta_dot).
    timepts : array_like
        Evaluation times [s], increasing; the simulation runs from the first to the last.
    initial_state : array_like
        See :func:`initial_state`.
    method, rtol, atol
        ``scipy.integrate.solve_ivp`` settings.
    theta_limit : float
        A run whose beam angle reaches |theta| = theta_limit [rad] has diverged
        (default pi/2: the beam is vertical and the model meaningless).
    r_limit : float, optional
        Opt-in beam-end limit [m]: a run with |r| reaching it has diverged (the paper's
        L = 0.5 m is not enforced by default, its own maneuver starts at 0.8 m).
    fast : bool
        Simulate :func:`bbtool.fast.fuse` of an interconnected loop, the same system
        evaluated in one pass per right-hand side (about 2.5 times faster), when it
        agrees with the loop at the initial point; ``False`` simulates the
        interconnection itself.
    inputs : array_like, optional
        Values of the loop's external inputs (e.g. ``r_noise`` and ``tau_dist`` of a
        :func:`bbtool.rig.rig_loop`), shape (ninputs, len(input_times)), linearly
        interpolated in between as ``control.input_output_response`` does; default 0.
    input_times : array_like, optional
        The times [s] of the columns of ``inputs`` (default ``timepts``); they must span
        ``timepts``.

    Returns
    -------
    TimeResponseData
        With three extra attributes: ``diverged`` (bool), ``diverged_at`` (time [s] or
        None) and ``divergence`` (a sentence, or None).  A diverged run is cut at the
        divergence time; its data up to then are valid.
    """
    timepts = np.asarray(timepts, dtype=float)
    if timepts.ndim != 1 or timepts.size < 2 or not np.all(np.diff(timepts) > 0):
        raise ParameterError("timepts must be at least 2 increasing times")
    if not np.isfinite(timepts).all():
        raise ParameterError("timepts must be finite")
    input_times, inputs = _external_inputs(loop, timepts, inputs, input_times)
    detector = _DivergenceDetector(theta_limit, r_limit)
    if fast:
        from .fast import fast_system

        loop = fast_system(loop, timepts[0], initial_state, params)
    try:
        resp = ct.input_output_response(
            loop,
            input_times,
            inputs,
            initial_state,
            params=params or {},
            evaluation_times=timepts,
            solve_ivp_method=method,
            solve_ivp_kwargs={"rtol": rtol, "atol": atol, "events": [detector]},
        )
    except RuntimeError as error:  # solver failure or a NaN-caused "algebraic loop"
        raise SimulationError(f"simulation failed: {error}") from None
    resp.diverged = detector.time is not None
    resp.diverged_at = detector.time
    resp.divergence = detector.reason()
    return resp


def _external_inputs(loop, timepts: np.ndarray, inputs, input_times):
    """(T, U) for ``input_output_response``: the checked input array, or 0 on ``timepts``."""
    if inputs is None:
        if input_times is not None:
            raise ParameterError("input_times needs inputs")
        return timepts, 0
    times = timepts if input_times is None else np.asarray(input_times, dtype=float)
    if times.ndim != 1 or times.size < 2 or not np.all(np.diff(times) > 0):
        raise ParameterError("input_times must be at least 2 increasing times")
    if times[0] > timepts[0] or times[-1] < timepts[-1]:
        raise ParameterError(
            f"input_times must span the simulation [{timepts[0]:g}, {timepts[-1]:g}] s, "
            f"got [{times[0]:g}, {times[-1]:g}] s"
        )
    U = np.asarray(inputs, dtype=float)
    if U.ndim == 1:
        U = U[None, :]
    if U.shape != (loop.ninputs, times.size):
        raise ParameterError(
            f"inputs must have shape (ninputs, len(input_times)) = ({loop.ninputs}, "
            f"{times.size}) for the inputs {', '.join(loop.input_labels) or '(none)'}, "
            f"got {U.shape}"
        )
    if not np.isfinite(U).all():
        raise ParameterError("inputs must be finite")
    return times, U


class _DivergenceDetector:
    """Terminal solve_ivp event: |theta| reaches its limit, |r| its limit, or a non-finite state."""

    terminal = True
    direction = 0

    def __init__(self, theta_limit: float, r_limit: float | None) -> None:
        self.theta_limit = theta_limit
        self.r_limit = r_limit
        self.time: float | None = None
        self.cause = ""

    def __call__(self, t, x) -> float:
        if not np.all(np.isfinite(x)):
            return self._hit(t, "the state became non-finite")
        margin = self.theta_limit - abs(x[2])
        if self.r_limit is not None:
            margin = min(margin, self.r_limit - abs(x[0]))
        if margin <= 0.0:
            if self.r_limit is not None and abs(x[0]) >= self.r_limit:
                return self._hit(t, f"|r| reached the beam-end limit {self.r_limit:g} m")
            return self._hit(t, f"|theta| reached {self.theta_limit:.4g} rad")
        return margin

    def _hit(self, t, cause: str) -> float:
        # the earliest time at which the event fires is the divergence time (the solver
        # only evaluates beyond the crossing during its last step and root search)
        if self.time is None or t < self.time:
            self.time, self.cause = float(t), cause
        return -1.0

    def reason(self) -> str | None:
        if self.time is None:
            return None
        return f"diverged at t = {self.time:.4g} s: {self.cause}"
