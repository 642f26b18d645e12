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

import copy
import math
from collections.abc import Sequence

import control as ct
import numpy as np

from ..base.errors import ParameterError, SimulationError
from ..base.parameters import PlantParameters
from ..base.poles import DEFAULT_OBSERVER_POLES, PAPER_POLES
from ..base.validate import (
    STATE_UNITS,
    choice,
    instance_of,
    number_array,
    real_number,
    state_vector,
)
from ..design.feedback import StateFeedback
from ..design.loop import LoopDesign, beam_length_of, wiring
from ..design.observer import ObserverGains
from ..paper.planning import NominalTrajectory
from ..paper.systems import ClosedLoop
from ..sim.divergence import (
    THETA_LIMIT,
    DivergenceEvent,
    criterion_of,
    watched_solver,
)
from ..sim.fused import fast_system, joined_inputs, simulate_fused
from ..sim.response import LoopResponse, loop_response, reference_of
from .blocks import (
    HAT_SIGNALS,
    NOMINAL_SIGNALS,
    STATE_NAMES,
    actuator_block,
    observer_block,
    planner_system,
    plant_system,
    sensor_block,
    state_feedback_block,
)

__all__ = [
    "STATE_LOOP_OUTPUTS",
    "OUTPUT_LOOP_OUTPUTS",
    "closed_loop",
    "loop_system",
    "state_feedback_loop",
    "output_feedback_loop",
    "initial_state",
    "simulate",
]

#: Outputs of the state-feedback loop, in order (the columns of ``bbtool simulate``).
STATE_LOOP_OUTPUTS = (*STATE_NAMES, "tau", *NOMINAL_SIGNALS)

#: Outputs of the output-feedback loop: those of the state loop and the estimate.
OUTPUT_LOOP_OUTPUTS = (*STATE_LOOP_OUTPUTS, *HAT_SIGNALS)


def closed_loop(
    blocks: Sequence,
    outputs: Sequence[str],
    name: str = "closed_loop",
    *,
    inputs: Sequence[str] = (),
    unused: Sequence[str] = (),
):
    """Join IO systems by signal name into a closed loop.

    Parameters
    ----------
    blocks : sequence of NonlinearIOSystem
        Any ``control`` IO systems whose input and output names match (e.g. bbtool's
        plant, planner, controller and observer of :mod:`bbtool.loops.blocks`, or replacements
        of them); every input must be some block's output.
    outputs : sequence of str
        The signals the loop outputs, in order (e.g. ``r``, ``r_dot``, ``theta``, ...).
    name : str
        The name of the interconnected system.
    inputs : sequence of str
        The loop's external inputs (signals no block outputs; default none).
    unused : sequence of str
        Block outputs (``block.signal``) that no block reads.

    Returns
    -------
    InterconnectedSystem
        ``control.interconnect(blocks, inplist=inputs, outlist=outputs)``: the states of
        the blocks in their order.

    Examples
    --------
    >>> import bbtool as bb
    >>> from bbtool.loops.blocks import planner_system, plant_system, state_feedback_block
    >>> nominal = bb.NominalTrajectory()
    >>> blocks = [plant_system(nominal.plant), planner_system(nominal),
    ...           state_feedback_block(bb.StateFeedback(nominal))]
    >>> loop = bb.closed_loop(blocks, ["r", "theta", "tau"], name="by_hand")
    >>> loop.nstates, loop.ninputs, loop.output_labels
    (4, 0, ['r', 'theta', 'tau'])
    """
    try:
        blocks = list(blocks)
    except TypeError:
        blocks = None
    if not blocks or not all(isinstance(b, ct.InputOutputSystem) for b in blocks):
        raise ParameterError("blocks must be a non-empty sequence of control IO systems")
    if (
        isinstance(outputs, str)
        or not isinstance(outputs, Sequence)
        or not all(isinstance(o, str) for o in outputs)
    ):
        raise ParameterError(f"outputs must be a sequence of signal names, got {outputs!r}")
    return ct.interconnect(
        blocks, inplist=list(inputs), inputs=list(inputs), outlist=list(outputs),
        outputs=list(outputs), ignore_outputs=list(unused), name=name,
    )  # fmt: skip


def loop_system(design: LoopDesign, *, plant: PlantParameters | None = None,
                name: str = "closed_loop") -> ClosedLoop:
    """The closed loop ``design`` describes, its blocks joined by signal name.

    The blocks of :mod:`bbtool.loops.blocks` -- plant, planner, on the rig the sensor and
    the actuator, for output feedback the observer, and the control law (with integral
    action if ``design.integral``) -- joined by :func:`closed_loop` along the signals of
    :func:`bbtool.design.loop.wiring`.

    Parameters
    ----------
    design : LoopDesign
        The loop.
    plant : PlantParameters, optional
        The simulated plant (default: the rig's, else the design's).
    name : str
        The loop's name.

    Returns
    -------
    ClosedLoop
        The loop, with ``design`` and the plant's ``beam_length`` [m].
    """
    nominal, rig, signals = design.nominal, design.rig, wiring(design)
    plant = plant or (nominal.plant if rig is None else rig.plant(nominal.plant))
    blocks = [plant_system(plant), planner_system(nominal)]
    blocks[0].set_inputs([signals.torque])
    if rig is not None:
        blocks += [sensor_block(), actuator_block(rig.tau_max)]
    if design.controller == "output":
        blocks.append(observer_block(design.observer, measured=signals.position,
                                     torque=signals.known_torque))  # fmt: skip
    blocks.append(state_feedback_block(design.integral or design.feedback,
                                       measured=signals.fed_back, position=signals.position))
    loop = closed_loop(blocks, signals.outputs, name, inputs=signals.inputs,
                       unused=signals.unused)  # fmt: skip
    return ClosedLoop(loop, design=design, beam_length=plant.beam_length)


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
    poles : sequence of 4 float
        Closed-loop poles [1/s], passed to :class:`~bbtool.design.feedback.StateFeedback`
        unless ``feedback`` is given (default: all at -2, as in the paper).
    design : {"paper", "ltv", "lqr"}
        The gain design, passed to :class:`~bbtool.design.feedback.StateFeedback` unless
        ``feedback`` is given.
    feedback : StateFeedback, optional
        The gains k(t) to use (then ``poles`` and ``design`` are not used).

    Returns
    -------
    ClosedLoop
        Plant, planner and controller joined by signal name (:func:`closed_loop`), a
        :class:`bbtool.paper.systems.ClosedLoop`: 4 states (r, r_dot, theta, theta_dot),
        no inputs, the outputs r, r_dot, theta, theta_dot, tau and the nominal r_ref ...
        tau_ref; ``loop.design`` is its :class:`bbtool.design.loop.LoopDesign`,
        ``loop.beam_length`` [m] the plant's.

    Examples
    --------
    >>> import numpy as np
    >>> import bbtool as bb
    >>> nominal = bb.NominalTrajectory()
    >>> loop = bb.state_feedback_loop(nominal)
    >>> loop.nstates, loop.output_labels[:5]
    (4, ['r', 'r_dot', 'theta', 'theta_dot', 'tau'])
    >>> resp = bb.simulate(loop, np.linspace(0, 8, 801), [0.9, 0, 0.1, 0])   # Figure 4
    >>> resp.diverged, round(float(resp.outputs["r"][-1]), 3)
    (False, 0.3)
    """
    nominal = nominal or NominalTrajectory()
    feedback = feedback or StateFeedback(nominal, poles, design)
    design = LoopDesign(nominal, None, "state", feedback)
    return loop_system(design, plant=plant, name="state_feedback_loop")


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
    """The closed loop of section 4.2: observer from r, tau = tau* - k^T x_hat_delta.

    Parameters
    ----------
    nominal : NominalTrajectory, optional
        The planned maneuver (default: the paper's plant and maneuver).
    plant : PlantParameters, optional
        The *actual* plant, if it differs from the one the nominal was planned for;
        default ``nominal.plant``.  The observer runs on the design model.
    poles, observer_poles : sequence of 4 float
        Controller and observer poles [1/s] (defaults -2 and -5), used unless
        ``feedback`` / ``observer`` are given.
    design : {"paper", "ltv", "lqr"}
        The design of both gains, unless they are given.
    feedback : StateFeedback, optional
        The controller gains k(t).
    observer : ObserverGains, optional
        The observer gains H(t).

    Returns
    -------
    ClosedLoop
        Plant, planner, observer (measuring r and tau) and controller (fed with the
        estimate), a :class:`bbtool.paper.systems.ClosedLoop`: 8 states, the plant's then
        the observer's incremental estimate, no inputs; the outputs of
        :func:`state_feedback_loop` and r_hat ... theta_dot_hat.

    Examples
    --------
    >>> import numpy as np
    >>> import bbtool as bb
    >>> nominal = bb.NominalTrajectory()
    >>> loop = bb.output_feedback_loop(nominal)
    >>> loop.nstates, loop.output_labels[-4:]
    (8, ['r_hat', 'r_dot_hat', 'theta_hat', 'theta_dot_hat'])
    >>> x0 = bb.initial_state(loop, nominal, x0=[0.85, 0, 0.05, 0])   # Figure 5
    >>> resp = bb.simulate(loop, np.linspace(0, 8, 401), x0)
    >>> resp.diverged, abs(float(resp.outputs["r"][-1]) - 0.3) < 5e-3
    (False, True)
    """
    nominal = nominal or NominalTrajectory()
    feedback = feedback or StateFeedback(nominal, poles, design)
    observer = observer or ObserverGains(nominal, observer_poles, design)
    design = LoopDesign(nominal, None, "output", feedback, observer)
    return loop_system(design, plant=plant, name="output_feedback_loop")


#: Largest magnitude of an initial state entry [SI units]: far beyond any beam, and small
#: enough that the products in eq. (2) (m r theta_dot^2, ...) stay finite.
MAX_STATE_MAGNITUDE = 1e6

#: The solve_ivp methods :func:`simulate` accepts.
SOLVER_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")


def _check_magnitude(x: np.ndarray, name: str, labels: Sequence[str]) -> None:
    big = np.abs(x) > MAX_STATE_MAGNITUDE
    if big.any():
        i = int(np.argmax(big))
        raise ParameterError(
            f"{name}: {labels[i]} = {x[i]:g} is beyond what the model can represent; "
            f"initial state entries must be at most {MAX_STATE_MAGNITUDE:g} in magnitude "
            "(SI units)"
        )


def _state_vector(value, name: str, default) -> np.ndarray:
    if value is None:
        return np.asarray(default, dtype=float)
    x = state_vector(value, name, 4, STATE_UNITS)
    _check_magnitude(x, name, STATE_NAMES)
    return x


def initial_state(loop, nominal: NominalTrajectory, x0=None, xhat0=None, t0: float = 0.0):
    """The initial state vector of a loop built by this module (:func:`loop_system`).

    Parameters
    ----------
    loop : InterconnectedSystem
        A loop of :func:`state_feedback_loop`, :func:`output_feedback_loop` or
        :func:`bbtool.loops.rig.rig_loop` (whose integrator, if any, starts at z = 0).
    nominal : NominalTrajectory
        The nominal the loop was built on.
    x0 : sequence of 4 float, optional
        The plant's initial state (r [m], r_dot [m/s], theta [rad], theta_dot [rad/s]);
        default the nominal state x*(t0).
    xhat0 : sequence of 4 float, optional
        The observer's initial estimate of the full state (default x*(t0), a zero
        incremental estimate), used only when the loop has an observer.
    t0 : float
        The initial time [s].

    Returns
    -------
    ndarray
        The loop's initial state: x0, then (for output feedback) the observer's
        incremental estimate xhat0 - x*(t0), then zeros (the integrator's z [m s]).

    Examples
    --------
    >>> import bbtool as bb
    >>> nominal = bb.NominalTrajectory()
    >>> loop = bb.output_feedback_loop(nominal)
    >>> bb.initial_state(loop, nominal, x0=[0.85, 0, 0.05, 0]).tolist()
    [0.85, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
    """
    instance_of(nominal, "nominal", NominalTrajectory, "a bbtool NominalTrajectory")
    if not isinstance(getattr(loop, "nstates", None), int):
        raise ParameterError(
            f"loop must be a closed loop of bbtool (an IO system), got {type(loop).__name__}"
        )
    nominal_x0 = nominal.state(float(t0))
    x = _state_vector(x0, "x0", nominal_x0)
    if math.isclose(abs(x[2]), math.pi / 2) or abs(x[2]) > math.pi / 2:
        raise ParameterError(f"x0: |theta| must be below pi/2 rad, got {x[2]:g}")
    beam = beam_length_of(loop)
    if abs(x[0]) >= beam:
        raise ParameterError(
            f"x0: the ball must start on the beam, |r| below the beam half-length "
            f"{beam:g} m (beam_length), got r = {x[0]:g} m", parameter="beam_length",
        )
    design = getattr(loop, "design", None)
    parts = [x]
    if (loop.nstates > 4) if design is None else design.controller == "output":
        parts.append(_state_vector(xhat0, "xhat0", nominal_x0) - nominal_x0)
    parts.append(np.zeros(max(0, loop.nstates - 4 * len(parts))))
    return np.concatenate(parts)


def simulate(
    loop,
    timepts,
    initial_state,
    *,
    method: str = "RK45",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    theta_limit: float = THETA_LIMIT,
    beam_length: float | None = None,
    r_limit: float | None = None,
    params: dict | None = None,
    fast: bool = True,
    inputs=None,
    input_times=None,
) -> LoopResponse:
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
    beam_length : float, optional
        Half-length L of the beam [m]: a run whose ball reaches |r| = L has left the
        beam and diverged (:mod:`bbtool.sim.divergence`).  Default: the loop's plant's
        (``loop.beam_length`` of a :class:`bbtool.paper.systems.ClosedLoop`), else 1 m.
    r_limit : float, optional
        Older name of ``beam_length`` (used when ``beam_length`` is not given).
    params : dict, optional
        Parameters of the loop's systems, as ``control.input_output_response`` takes them.
    fast : bool
        Simulate :func:`bbtool.sim.fused.fuse` of an interconnected loop, the same blocks
        evaluated in one pass per right-hand side (about 3 times faster), unless they
        cannot be ordered (:func:`bbtool.sim.fused.fast_system`); ``False`` simulates the
        interconnection itself.
    inputs : array_like, optional
        Values of the loop's external inputs (e.g. ``r_noise`` and ``tau_dist`` of a
        :func:`bbtool.loops.rig.rig_loop`), shape (ninputs, len(input_times)), linearly
        interpolated in between as ``control.input_output_response`` does; default 0.
    input_times : array_like, optional
        The times [s] of the columns of ``inputs`` (default ``timepts``); they must span
        ``timepts``.

    Returns
    -------
    LoopResponse
        A ``TimeResponseData`` at ``timepts`` (:class:`bbtool.sim.response.LoopResponse`)
        with ``diverged`` (bool), ``diverged_at`` (time [s] or None), ``divergence`` (a
        sentence, or None), ``reference`` (the r*(t) tracked) and ``fine``, the same
        run at ``summary_times`` (for summaries that must not depend on
        ``timepts``).  A diverged run is cut at the divergence time; its data up to then
        are valid.
        ``resp.plot()`` (python-control's ``time_response_plot``) draws every output
        on its own axes, on a figure sized to them (``plot_inputs`` is False);
        ``resp.plot_tracking()`` (:func:`bbtool.plot_tracking`) draws r, theta, tau over
        their nominals and the tracking errors; ``resp.to_pandas()`` is a ``DataFrame``
        with a ``time`` column and one column per output and state (pandas needed).

    Examples
    --------
    >>> import numpy as np
    >>> import bbtool as bb
    >>> nominal = bb.NominalTrajectory()
    >>> loop = bb.state_feedback_loop(nominal)
    >>> resp = bb.simulate(loop, np.linspace(0, 8, 801), [0.9, 0, 0.1, 0])
    >>> resp.outputs["r"].shape, resp.diverged, resp.diverged_at
    ((801,), False, None)

    A beam that starts tilted 1.2 rad the wrong way throws the ball off the 1 m beam:

    >>> far = bb.simulate(loop, np.linspace(0, 8, 801), [0.2, 0, -1.2, 0])
    >>> far.diverged, round(far.diverged_at, 3)
    (True, 0.518)
    >>> far.divergence
    'diverged at t = 0.5178 s: |r| reached the beam-end limit 1 m (the ball left the beam)'
    """
    method = choice(method, "method", SOLVER_METHODS)
    rtol = real_number(rtol, "rtol", positive=True)
    atol = real_number(atol, "atol", positive=True)
    labels = list(getattr(loop, "state_labels", None) or [])
    size = getattr(loop, "nstates", None)
    if not isinstance(size, int):
        raise ParameterError(f"loop must be a control IO system with states, got {loop!r}")
    initial_state = state_vector(
        initial_state, "initial_state", size, f"{', '.join(labels)}; see initial_state()"
    )
    _check_magnitude(initial_state, "initial_state", labels or [str(i) for i in range(size)])
    timepts = number_array(timepts, "timepts", parameter="timepts")
    if timepts.size < 2 or not np.all(np.diff(timepts) > 0):
        raise ParameterError("timepts must be at least 2 increasing times", parameter="timepts")
    criterion = criterion_of(loop, r_limit if beam_length is None else beam_length, theta_limit)
    start = np.asarray(initial_state, dtype=float).ravel()
    if start.size >= 4 and not criterion.inside(start):
        raise ParameterError(
            f"initial_state is not a meaningful start: {criterion.cause(start)} "
            f"(|r| must be below the beam half-length {criterion.beam_length:g} m and "
            f"|theta| below {criterion.theta_limit:.4g} rad)"
        )
    detector = DivergenceEvent(criterion)
    reference = reference_of(loop)
    input_times, inputs = _external_inputs(loop, timepts, inputs, input_times)
    if fast:  # the fused system, its outputs evaluated at all samples at once
        loop = fast_system(loop)
    internal = summary_times(timepts)
    try:
        fine = simulate_fused(
            loop,
            internal if np.isscalar(inputs) else input_times,
            inputs,
            initial_state,
            params=params or {},
            evaluation_times=internal,
            solve_ivp_method=watched_solver(method, detector),
            solve_ivp_kwargs={"rtol": rtol, "atol": atol, "events": [detector]},
        )
    except RuntimeError as error:  # solver failure or a NaN-caused "algebraic loop"
        raise SimulationError(f"simulation failed: {error}") from None
    requested = np.searchsorted(internal, timepts)
    status = {
        "diverged": detector.time is not None,
        "diverged_at": detector.time,
        "divergence": detector.reason(),
        "reference": reference,
        "diverged_outputs": _outputs_at_divergence(loop, detector, params, fine),
        "window_peaks": _window_peaks(loop, detector, params, fine,
                                      _inputs_function(loop, input_times, inputs)),
    }
    fine = loop_response(fine, **status)
    return loop_response(_subset(fine, requested[requested < fine.t.size]), fine=fine, **status)


def _inputs_function(loop, input_times, inputs):
    """``inputs_at(times)``: the loop's inputs joined linearly between their samples, as
    ``input_output_response`` applies them (zero without inputs), shape (ninputs, K)."""
    if np.isscalar(inputs):
        return lambda times: np.full((loop.ninputs, np.size(times)), float(inputs))
    return lambda times: joined_inputs(input_times, inputs, times)


def _window_peaks(loop, detector, params, fine, inputs_at) -> dict | None:
    """The tracking errors between the samples of the settling window, step by step
    (:func:`bbtool.sim.window.window_peaks`); None for a diverged run or one without the
    nominal among its outputs."""
    from ..base.convergence import ERROR_QUANTITIES, settling_times
    from ..sim.window import outputs_function, window_peaks

    outputs_at = outputs_function(loop, params, inputs_at)
    if detector.time is not None or outputs_at is None or not fine.t.size:
        return None
    if not {*ERROR_QUANTITIES, *ERROR_QUANTITIES.values()} <= set(fine.output_labels):
        return None
    start = settling_times(fine.t[0], fine.t[-1])[0]
    return window_peaks(detector.window_steps, start, outputs_at, fine.output_labels)


def _outputs_at_divergence(loop, detector, params, fine) -> dict[str, float] | None:
    """The loop's outputs at the divergence time (its state there, where the criterion was
    crossed), by name; None without a divergence, or for a loop with inputs or whose
    output function cannot be evaluated alone."""
    if detector.time is None or detector.state is None or loop.ninputs:
        return None
    try:
        values = np.asarray(
            loop.output(detector.time, detector.state, np.zeros(0), params=params or {}),
            dtype=float,
        )
    except Exception:  # noqa: BLE001 - a loop of the user's; the samples still say enough
        return None
    labels = list(fine.output_labels)
    if values.shape != (len(labels),):
        return None
    return dict(zip(labels, values.tolist(), strict=True))


#: Spacing [s] of the internal grid on which :func:`simulate` also evaluates a run, for
#: whole-horizon summaries (:func:`bbtool.studies.scenarios.run_summary`), and its largest size.
SUMMARY_SPACING, SUMMARY_POINTS = 0.01, 20001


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



def summary_times(timepts) -> np.ndarray:
    """The times at which :func:`simulate` evaluates a run: the requested ones, a grid of
    the horizon at most :data:`SUMMARY_SPACING` apart (up to :data:`SUMMARY_POINTS`
    points), and the fine grid of the settling window
    (:func:`bbtool.base.convergence.settling_times`).  The solver's steps do not depend on
    them: the extra times are read off its dense output."""
    from ..base.convergence import settling_times

    t0, t_end = float(timepts[0]), float(timepts[-1])
    n = min(SUMMARY_POINTS, int(math.ceil((t_end - t0) / SUMMARY_SPACING)) + 1)
    grids = (timepts, np.linspace(t0, t_end, max(n, 2)), settling_times(t0, t_end))
    return np.unique(np.concatenate(grids))


def _subset(resp: ct.TimeResponseData, index: np.ndarray) -> ct.TimeResponseData:
    """The response at the samples ``index`` only."""
    part = copy.copy(resp)
    part.t = resp.t[index]
    part.y, part.x, part.u = (a[..., index] for a in (resp.y, resp.x, resp.u))
    return part
