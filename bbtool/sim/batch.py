"""Batch simulation: many closed loops from different initial states, integrated at once.

The nominal trajectory and the gains depend on t alone, so a batch of closed loops that
differ only in their initial state can share one time axis: every right-hand-side
evaluation computes the schedules once and the rest on arrays of shape (nstates, B).
No equation is restated here: the right-hand side is the loop's own blocks, evaluated in
one pass by :class:`bbtool.sim.fused.EvaluationPlan` on a batch of states (the plant's
:func:`bbtool.paper.model.state_derivative`, the controller and the observer broadcast over
the batch; nothing is checked at run time: a block that fails on arrays raises a
``ParameterError`` stating :data:`bbtool.sim.members.BROADCAST_RULE`).  On the
common step grid, the ideal loops of :mod:`bbtool.loops.diagram` (state and output feedback)
are evaluated in place instead (:func:`bbtool.sim.inplace.batch_rhs`: code generated from
the blocks' kernels, preallocated buffers, the stage derivatives written into the
integrator's workspace); a loop with a block without kernel is evaluated by its blocks.

The integrator is the Dormand-Prince 5(4) pair of ``scipy.integrate.RK45``
(:mod:`bbtool.sim.dopri`: its coefficients, error estimate, step-size controller and
dense output).  Two ways to choose the steps (``steps=``):

* ``"grid"`` (default): the members advance together on a common, verified step grid
  (:mod:`bbtool.sim.grid`): the steps scipy's controller accepts for a few fixed *pilot*
  states, so every stage evaluates the schedules once at a scalar time.  Each member
  checks its own error on every grid step with scipy's test; the members that fail a
  step cross it in halves (halved again where they fail) at common times, and go on with
  the grid at its end.
* ``"member"``: every member has its own step control from the start
  (:mod:`bbtool.sim.members`: its own time, step size, error norm and accept/reject
  decision, as scipy's RK45 takes them for a single run).

Either way all arithmetic is element by element (no matrix products, whose summation
order a BLAS may choose by the batch size), and the grid depends on the loop, the time
span, the tolerances and the pilots only, so a member's result is a function of its own
initial state only: bit for bit the same alone or in any batch, whatever its size or
composition.  Results agree with single runs of :func:`bbtool.loops.diagram.simulate` to the
integration tolerance.

A member diverges by the criterion of :mod:`bbtool.sim.divergence` (the ball leaves the
beam, |r| >= the loop's beam half-length; |theta| reaches ``theta_limit``, default pi/2;
its state becomes non-finite), or when the step size it needs collapses.  It then stops
(the others go on unaffected), its divergence time is located on the step's dense output
as :func:`bbtool.loops.diagram.simulate` locates it, and its samples after that time are NaN.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import control as ct
import numpy as np

from ..base.convergence import ERROR_QUANTITIES, settling_times
from ..base.errors import ParameterError
from . import dopri
from .divergence import THETA_LIMIT, DivergenceCriterion, criterion_of
from .fused import EvaluationPlan, fused
from .grid import cached_grid, on_grid, pilot_classes
from .inplace import batch_rhs
from .members import Members, Progress, Runs, batch_function, own_steps
from .response import reference_of
from .result import BatchResponse
from .window import WindowPeaks

__all__ = ["BatchResponse", "STEP_MODES", "simulate_batch", "batch_initial_states", "step_grid"]

#: The ways :func:`simulate_batch` chooses its steps.
STEP_MODES = ("grid", "member")


def batch_initial_states(loop, nominal, x0, xhat0=None, t0: float = 0.0) -> np.ndarray:
    """Initial states of a batch, shape (B, nstates):
    :func:`bbtool.loops.diagram.initial_state` row-wise (``xhat0`` is used when the loop
    has an observer).

    Parameters
    ----------
    loop : InterconnectedSystem
        The closed loop (a plant's four states first, then an observer's if it has one).
    nominal : NominalTrajectory
        The nominal x*(t) the observer's initial offset is taken from.
    x0 : array_like, shape (B, 4)
        Plant initial states (r [m], r_dot [m/s], theta [rad], theta_dot [rad/s]).
    xhat0 : array_like, shape (B, 4), optional
        The observer's initial estimates, same units (default x*(t0)).
    t0 : float
        Initial time [s].

    Returns
    -------
    ndarray, shape (B, nstates)
        One loop state per row.
    """
    nominal_x0 = np.asarray(nominal.state(float(t0)), dtype=float)
    x = _rows(x0, "x0")
    if np.any(np.abs(x[:, 2]) >= math.pi / 2):
        bad = int(np.argmax(np.abs(x[:, 2]) >= math.pi / 2))
        raise ParameterError(f"x0[{bad}]: |theta| must be below pi/2 rad, got {x[bad, 2]:g}")
    if loop.nstates <= 4:
        return x
    xhat = np.broadcast_to(nominal_x0, x.shape) if xhat0 is None else _rows(xhat0, "xhat0")
    if xhat.shape != x.shape:
        raise ParameterError(f"xhat0 must have the shape of x0 {x.shape}, got {xhat.shape}")
    return np.concatenate([x, xhat - nominal_x0], axis=1)


def _rows(value, name: str) -> np.ndarray:
    try:
        x = np.array(value, dtype=float, ndmin=2)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be an array of shape (B, 4)") from None
    if x.ndim != 2 or x.shape[1] != 4:
        raise ParameterError(
            f"{name} must have shape (B, 4) (r, r_dot, theta, theta_dot), got {x.shape}"
        )
    if not np.isfinite(x).all():
        raise ParameterError(f"{name} must be finite")
    return x


def _plan_of(loop) -> tuple[EvaluationPlan, dict]:
    plan = getattr(loop, "plan", None)
    if isinstance(plan, EvaluationPlan):
        return plan, dict(loop.params)
    if isinstance(loop, ct.InterconnectedSystem):
        system = fused(loop)
        return system.plan, dict(system.params)
    raise ParameterError(
        "simulate_batch needs a loop built with control.interconnect (e.g. "
        "bbtool.loops.diagram.state_feedback_loop) or its bbtool.sim.fused.fuse, got "
        f"{type(loop).__name__}"
    )


def simulate_batch(
    loop,
    timepts,
    initial_states,
    *,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    theta_limit: float = THETA_LIMIT,
    beam_length: float | None = None,
    r_limit: float | None = None,
    params: dict | None = None,
    max_step: float = math.inf,
    progress: Callable[[float], None] | None = None,
    steps: str = "grid",
    pilots=None,
    between_samples: bool | WindowPeaks | None = None,
) -> BatchResponse:
    """Simulate a closed loop from many initial states at once.

    A member's result is a function of its own initial state only -- bit for bit the
    same alone or in any batch (see the module's description of ``steps``).

    Parameters
    ----------
    loop : InterconnectedSystem or fused system
        A loop of :mod:`bbtool.loops.diagram` (or its :func:`bbtool.sim.fused.fuse`), without
        external inputs, whose first four states are the plant's (r, r_dot, theta,
        theta_dot) -- as for :func:`bbtool.loops.diagram.simulate`.
    timepts : array_like
        Evaluation times [s], increasing; integration runs from the first to the last.
    initial_states : array_like, shape (B, nstates)
        One initial state per member (see :func:`batch_initial_states`).
    rtol, atol : float
        Tolerances of the error test, applied to each member as scipy applies them.
    theta_limit, beam_length, r_limit : float
        Divergence criteria [rad], [m], as in :func:`bbtool.loops.diagram.simulate` (the beam
        half-length defaults to the loop's; ``r_limit`` is its older name).
    params : dict, optional
        Parameter values for the blocks, as ``control.input_output_response`` takes them.
    max_step : float
        Largest step [s].
    progress : callable, optional
        Called after each round of steps with the fraction of the work done: the mean
        over members of the fraction of the time span they have integrated.
    steps : {"grid", "member"}
        ``"grid"``: a common verified step grid (:func:`step_grid`), members leaving it
        only where their own error test fails; ``"member"``: each member's own step
        control throughout (slower: the schedules are evaluated at B times per stage).
    pilots : array_like, shape (P, nstates), optional
        The states whose common step control makes the grid, for all members.  By
        default each member gets the grid of its class (:func:`bbtool.sim.grid.pilot_classes`):
        members that start in :data:`bbtool.sim.grid.INNER_BOX` about x*(t0) that of
        x*(t0) and the box's corners, the others that of
        :func:`bbtool.sim.grid.default_pilots` (x*(t0) and a few fixed deviations).  A
        study may pass the corners of its grid of initial states; they must not be
        chosen from the batch's members if results are to be independent of batching.
    between_samples : bool or WindowPeaks, optional
        Bound the tracking errors over the settling window of ``timepts`` between the
        samples too, on every step (:class:`bbtool.sim.window.WindowPeaks`; the result's
        ``window_peaks``), for a loop whose outputs include the nominal (r_ref, r_ref_dot,
        theta_ref, theta_ref_dot, depending on t alone).  Default: with ``steps="grid"``
        (about 2 % of its time), not with ``steps="member"`` (where the nominal at each
        member's own times costs about a quarter more).  A ``WindowPeaks`` of the batch's
        members bounds them over the windows, and from the nominals, it holds (each
        member's own: :func:`bbtool.loops.maneuvers.simulate_maneuvers`).

    Returns
    -------
    BatchResponse


    Examples
    --------
    Each member is the run :func:`bbtool.loops.diagram.simulate` gives from its initial
    state, to the integration tolerance:

    >>> import numpy as np
    >>> import bbtool as bb
    >>> nominal = bb.NominalTrajectory()
    >>> loop = bb.state_feedback_loop(nominal)
    >>> times = np.linspace(0, 8, 81)
    >>> X0 = batch_initial_states(loop, nominal, [[0.9, 0, 0.1, 0], [0.7, 0, -0.1, 0]])
    >>> batch = simulate_batch(loop, times, X0)
    >>> single = bb.simulate(loop, times, X0[1])
    >>> batch.diverged.tolist()
    [False, False]
    >>> bool(np.abs(batch.output("r")[1] - single.outputs["r"]).max() < 1e-6)
    True
    """
    criterion = _criterion(loop, beam_length, r_limit, theta_limit)
    plan, defaults = _plan_of(loop)
    T, X0 = _checked_times(timepts), _checked_states(plan, initial_states)
    _check_options(rtol, atol, max_step, steps)
    current = {**defaults, **(params or {})}
    t0, t_end = float(T[0]), float(T[-1])
    P = None if pilots is None else _checked_pilots(plan, pilots)
    runs, report = Runs(X0, T, criterion), Progress(progress, X0.shape[0], t0, t_end)
    active = runs.start()
    report.done(X0.shape[0] - active.size)
    runner = _Runner(plan, current, X0, runs, report, (t0, t_end), (rtol, atol, max_step))
    if isinstance(between_samples, WindowPeaks):
        runs.window = between_samples
    elif steps == "grid" if between_samples is None else between_samples:
        runs.window = _window_peaks(plan, runner.outputs, T, X0.shape[0])
    grids, grid_index = [], np.full(X0.shape[0], -1)
    if steps == "grid" and active.size:
        classes = (
            pilot_classes(plan, t0, current, criterion, X0, active) if P is None
            else [(active, P)]
        )  # fmt: skip
        for members, class_pilots in classes:
            grid = cached_grid(plan, current, class_pilots, t0, t_end, rtol, atol, max_step,
                               criterion)  # fmt: skip
            if grid.size > 1:  # (else each member on its own)
                grid_index[members] = len(grids)
            grids.append(grid)
            runner.run(members, grid)
    elif active.size:
        runner.run(active, None)
    runs.blank_after_divergence()
    return _response(plan, current, runs, runner, grids, grid_index)


class _Runner:
    """Runs groups of members of one batch: on a step grid, then on their own where the
    grid does not take them to the end."""

    def __init__(self, plan, params, X0, runs: Runs, progress: Progress, span, tolerances):
        self.plan, self.params, self.X0, self.runs, self.progress = plan, params, X0, runs, progress
        self.span, self.tolerances = span, tolerances
        self.rhs = _Counted(None)  # at scalar times, in place (on a grid)
        self.by_member = _Counted(batch_function(plan.rhs, params))  # one time per member
        self.outputs = batch_function(plan.output, params)
        self.attempts = 0

    @property
    def nfev(self) -> int:
        return self.rhs.calls + self.by_member.calls

    def run(self, members: np.ndarray, grid: np.ndarray | None) -> None:
        """The members (increasing positions) on ``grid`` (None: each on its own)."""
        (t0, t_end), (rtol, atol, max_step) = self.span, self.tolerances
        runs, Y = self.runs, np.ascontiguousarray(self.X0[members].T)
        if grid is not None and grid.size > 1:
            if self.rhs.evaluate is None:
                self.rhs.evaluate = _scalar_time_rhs(self.plan, self.params)
            going, substeps = on_grid(self.rhs, grid, runs, members, Y, (rtol, atol),
                                      self.progress)  # fmt: skip
            self.attempts += substeps + grid.size - 1
        else:  # each member on its own (also where no pilot could make a grid)
            going = Members.starting(self.by_member, members, t0, Y, t_end, max_step, rtol,
                                     atol)  # fmt: skip
            runs.left_grid[members] = grid is not None
        if going.size:
            arrived, rounds = own_steps(self.by_member, going, runs, t_end, rtol, atol,
                                        max_step, self.progress)  # fmt: skip
            runs.final_states[arrived.index] = arrived.Y.T
            self.attempts += rounds


def step_grid(
    loop,
    timepts,
    pilots=None,
    *,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_step: float = math.inf,
    params: dict | None = None,
    beam_length: float | None = None,
    theta_limit: float = THETA_LIMIT,
) -> np.ndarray:
    """The common step grid [s] that :func:`simulate_batch` uses (``steps="grid"``).

    The steps scipy's RK45 step control accepts for the ``pilots`` (P, nstates)
    integrated together, from the first to the last of ``timepts``: a function of the
    loop, its parameters, the time span, the tolerances and the pilots only.  Computed
    once and cached per loop.  The default pilots (:func:`bbtool.sim.grid.default_pilots`)
    give the grid of the members that start outside :data:`bbtool.sim.grid.INNER_BOX`;
    ``BatchResponse.grids`` lists every grid a batch ran on.

    Parameters
    ----------
    loop : InterconnectedSystem
        The closed loop, as for :func:`simulate_batch`.
    timepts : array_like
        Evaluation times [s]; the grid spans the first to the last.
    pilots : array_like, shape (P, nstates), optional
        The pilot initial states (default :func:`bbtool.sim.grid.default_pilots`).
    rtol, atol : float
        The step control's tolerances.
    max_step : float
        Largest step [s].
    params : dict, optional
        The loop's parameters.
    beam_length : float, optional
        Half-length L of the beam [m]: a pilot with |r| >= L has diverged (default the loop's).
    theta_limit : float
        A pilot with |theta| >= theta_limit [rad] has diverged.

    Returns
    -------
    ndarray
        The grid's times [s], increasing, from the first to the last of ``timepts``.
    """
    criterion = _criterion(loop, beam_length, None, theta_limit)
    plan, defaults = _plan_of(loop)
    _check_closed(plan)
    T = _checked_times(timepts)
    _check_options(rtol, atol, max_step, "grid")
    current = {**defaults, **(params or {})}
    P = None if pilots is None else _checked_pilots(plan, pilots)
    return cached_grid(plan, current, P, float(T[0]), float(T[-1]), rtol, atol, max_step,
                       criterion)  # fmt: skip


def _scalar_time_rhs(plan: EvaluationPlan, params: dict):
    """The loop's dx/dt at a scalar time for a batch of states, written in place
    (``f(t, Y, out)``): the in-place right-hand side of an ideal loop
    (:func:`bbtool.sim.inplace.batch_rhs`, generated from the loop's blocks), else the
    plan."""
    kernel = batch_rhs(plan, params)
    return kernel if kernel is not None else dopri.writing(batch_function(plan.rhs, params))


class _Counted:
    """A right-hand side (``f(t, Y, out)`` or ``f(t, Y)``) that counts its calls."""

    def __init__(self, evaluate) -> None:
        self.evaluate, self.calls = evaluate, 0

    def __call__(self, *args):
        self.calls += 1
        return self.evaluate(*args)


def _criterion(loop, beam_length, r_limit, theta_limit) -> DivergenceCriterion:
    return criterion_of(loop, r_limit if beam_length is None else beam_length, theta_limit)


def _window_peaks(plan: EvaluationPlan, outputs, T: np.ndarray, nb: int):
    """The running maxima of the tracking errors over the settling window of ``T``, or None
    for a loop without the nominal among its outputs."""
    labels = list(plan.loop.output_labels)
    if not all(name in labels for name in (*ERROR_QUANTITIES, *ERROR_QUANTITIES.values())):
        return None
    rows = [labels.index(name) for name in ERROR_QUANTITIES.values()]

    def nominal(times: np.ndarray) -> np.ndarray:
        return outputs(times, np.zeros((plan.nstates, times.size)))[rows]

    return WindowPeaks(nb, settling_times(T[0], T[-1])[0], nominal)


def _checked_times(timepts) -> np.ndarray:
    T = np.asarray(timepts, dtype=float)
    if T.ndim != 1 or T.size < 2 or not np.all(np.diff(T) > 0):
        raise ParameterError("timepts must be at least 2 increasing times")
    if not np.isfinite(T).all():
        raise ParameterError("timepts must be finite")
    return T


def _check_closed(plan: EvaluationPlan) -> None:
    if plan.ninputs:
        raise ParameterError(
            f"simulate_batch simulates closed loops without external inputs; this loop has "
            f"{plan.ninputs}"
        )


def _checked_states(plan: EvaluationPlan, initial_states) -> np.ndarray:
    _check_closed(plan)
    X0 = np.array(initial_states, dtype=float, ndmin=2)
    n = plan.nstates
    if X0.ndim != 2 or X0.shape[1] != n:
        raise ParameterError(f"initial_states must have shape (B, {n}), got {X0.shape}")
    if X0.shape[0] == 0:
        raise ParameterError("initial_states must hold at least one state")
    if not np.isfinite(X0).all():
        raise ParameterError("initial_states must be finite")
    if n < 4:
        raise ParameterError(
            f"simulate_batch needs a loop whose first four states are the plant's (r, r_dot, "
            f"theta, theta_dot); this one has {n} states"
        )
    return X0


def _checked_pilots(plan: EvaluationPlan, pilots) -> np.ndarray:
    try:
        P = np.array(pilots, dtype=float, ndmin=2)
    except (TypeError, ValueError):
        raise ParameterError(f"pilots must be an array of shape (P, {plan.nstates})") from None
    if P.ndim != 2 or P.shape[1] != plan.nstates or P.shape[0] == 0:
        raise ParameterError(
            f"pilots must be an array of shape (P, {plan.nstates}) with P >= 1, got {P.shape}"
        )
    if not np.isfinite(P).all():
        raise ParameterError("pilots must be finite")
    return P


def _check_options(rtol, atol, max_step, steps) -> None:
    if not (rtol > 0 and atol > 0):
        raise ParameterError(f"rtol and atol must be positive, got {rtol!r}, {atol!r}")
    if not max_step > 0:
        raise ParameterError(f"max_step must be positive, got {max_step!r}")
    if steps not in STEP_MODES:
        raise ParameterError(f"steps must be one of {', '.join(STEP_MODES)}, got {steps!r}")


def _response(plan, params, runs: Runs, runner, grids, grid_index) -> BatchResponse:
    def at_sample(t, Y):
        return runner.outputs(float(t), Y)

    return BatchResponse(
        time=runs.time,
        states=runs.states(),
        state_labels=list(plan.loop.state_labels),
        output_labels=list(plan.loop.output_labels),
        diverged=runs.diverged,
        diverged_at=runs.diverged_at,
        divergence=runs.divergence,
        final_time=runs.final_time,
        final_states=runs.final_states,
        final_outputs=_final_outputs(at_sample, runner.outputs, runs),
        nsteps=runs.nsteps,
        nrejected=runs.nrejected,
        nfev=runner.nfev,
        attempts=runner.attempts,
        sysname=plan.loop.name,
        reference=reference_of(plan.loop),
        grid=grids[-1] if grids else None,
        left_grid=runs.left_grid,
        grids=tuple(grids),
        grid_index=grid_index,
        window_peaks=None if runs.window is None else runs.window.peak,
        window_peak_times=None if runs.window is None else runs.window.when,
        _evaluate_outputs=lambda: _outputs(at_sample, runs.time, runs.samples),
    )


def _final_outputs(at_sample, outputs, runs: Runs) -> np.ndarray:
    """Outputs at each member's final time: at the last sample time for those that got
    there (one evaluation), at their own times for the others."""
    t_end = runs.time[-1]
    arrived = runs.final_time == t_end
    values = [None, None]
    with np.errstate(invalid="ignore"):
        if arrived.any():
            values[0] = at_sample(t_end, runs.final_states[arrived].T).T
        if not arrived.all():
            others = runs.final_time[~arrived], runs.final_states[~arrived].T
            values[1] = outputs(*others).T
    width = next(v.shape[1] for v in values if v is not None)
    out = np.full((runs.final_time.size, width), np.nan)
    for where, v in zip((arrived, ~arrived), values, strict=True):
        if v is not None:
            out[where] = v
    return out


def _outputs(at_sample, T, samples) -> np.ndarray:
    """The loop's outputs at every sample, for every member: (B, noutputs, N), a view of
    an array stored sample by sample (each sample evaluated once, at its scalar time)."""
    nt, _, nb = samples.shape
    out = None
    with np.errstate(invalid="ignore"):
        for k in range(nt):
            alive = np.flatnonzero(np.isfinite(samples[k, 0]))
            if alive.size:
                values = at_sample(T[k], samples[k][:, alive])
                if out is None:
                    out = np.full((nt, values.shape[0], nb), np.nan)
                out[k][:, alive] = values
    return out.transpose(2, 1, 0)
