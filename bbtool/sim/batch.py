"""Batch simulation: many closed loops from different initial states, integrated at once.

The nominal trajectory and the gains depend on t alone, so a batch of closed loops that
differ only in their initial state can share one time axis: every right-hand-side
evaluation computes the schedules once and the rest on arrays of shape (nstates, B).
No equation is restated here: the right-hand side is the loop's own blocks, evaluated in
one pass by :class:`bbtool.sim.fused.EvaluationPlan` on a batch of states (the plant's
:func:`bbtool.model.state_derivative`, the controller and the observer broadcast over
the batch; this is checked against one-at-a-time evaluation before integrating).

The integrator is the Dormand-Prince 5(4) pair of ``scipy.integrate.RK45`` (its
coefficients, error estimate, step-size controller and dense output) applied to every
member on its own: each member has its own time, step size, error norm (the RMS norm of
its scaled error, as scipy computes it for a single run) and accept/reject decision.
The members advance in lockstep of *attempts* -- one right-hand-side evaluation per
stage for the whole batch, each member at its own time -- so the blocks must accept a
time per member (t of shape (B,)); bbtool's blocks do, and for blocks that take a
scalar t only, the batch is evaluated once per distinct time.  All the integrator's
arithmetic is element by element (no matrix products, whose summation order a BLAS may
choose by the batch size), so a member's result is a function of its own initial state
only: bit for bit the same alone or in any batch, whatever its size or composition.
Results agree with single runs of :func:`bbtool.diagram.simulate` to the integration
tolerance.

A member diverges by the criterion of :mod:`bbtool.sim.divergence` (the ball leaves the beam,
|r| >= the loop's beam half-length; |theta| reaches ``theta_limit``, default pi/2; its
state becomes non-finite), or when the step size it needs collapses.
It is then removed from the batch (the others go on unaffected), its divergence time is
located on the step's dense output as :func:`bbtool.diagram.simulate` locates it, and
its samples after that time are NaN.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import control as ct
import numpy as np
from scipy.integrate import RK45
from scipy.optimize import brentq

from ..errors import ParameterError
from .divergence import (
    NON_FINITE,
    STEP_COLLAPSE,
    THETA_LIMIT,
    DivergenceCriterion,
    divergence_sentence,
)
from .fused import EvaluationPlan, fused

__all__ = ["BatchResponse", "simulate_batch", "batch_initial_states"]

# Dormand-Prince 5(4) as scipy.integrate.RK45 has it (same tableau, error estimate and
# dense output), and the constants of scipy's step-size controller.
_C, _A, _B, _E, _P = (np.asarray(getattr(RK45, k), dtype=float) for k in "CABEP")
_STAGES = RK45.n_stages
_ERROR_EXPONENT = -1.0 / (RK45.error_estimator_order + 1)
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_EPS = np.finfo(float).eps


@dataclass
class BatchResponse:
    """The runs of :func:`simulate_batch`.

    Attributes
    ----------
    time : ndarray, shape (N,)
        Evaluation times [s].
    states : ndarray, shape (B, nstates, N)
        Each member's states at ``time``; NaN after a member diverged.
    outputs : ndarray, shape (B, noutputs, N)
        The loop's outputs likewise (computed from ``states`` on first access: for large
        batches they are the bulk of the memory and of the post-processing).
    state_labels, output_labels : list of str
    diverged : ndarray of bool, shape (B,)
    diverged_at : ndarray, shape (B,)
        Divergence time [s], NaN for members that did not diverge.
    divergence : list of (str or None)
        The sentence :func:`bbtool.diagram.simulate` would give, or None.
    final_time : ndarray, shape (B,)
        Where each run ended: the last evaluation time, or the divergence time [s].
    final_states, final_outputs : ndarray, shape (B, nstates) and (B, noutputs)
        States and outputs at ``final_time`` (for a diverged member: at the divergence).
    nsteps, nrejected : ndarray of int, shape (B,)
        Each member's accepted and rejected steps (those its own run would take).
    nfev : int
        Right-hand-side evaluations, each for the whole remaining batch.
    attempts : int
        Rounds of step attempts (members advance in lockstep of attempts).
    """

    time: np.ndarray
    states: np.ndarray
    state_labels: list
    output_labels: list
    diverged: np.ndarray
    diverged_at: np.ndarray
    divergence: list
    final_time: np.ndarray
    final_states: np.ndarray
    final_outputs: np.ndarray
    nsteps: np.ndarray | None = None
    nrejected: np.ndarray | None = None
    nfev: int = 0
    attempts: int = 0
    sysname: str = field(default="batch")
    _evaluate_outputs: Callable | None = field(default=None, repr=False, compare=False)
    _outputs: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def outputs(self) -> np.ndarray:
        if self._outputs is None:
            self._outputs = self._evaluate_outputs(self.time, self.states)
        return self._outputs

    def __len__(self) -> int:
        return self.states.shape[0]

    def output(self, name: str) -> np.ndarray:
        """One output for every member, shape (B, N)."""
        return self.outputs[:, self.output_labels.index(name), :]

    def final_output(self, name: str) -> np.ndarray:
        """One output at each member's ``final_time``, shape (B,)."""
        return self.final_outputs[:, self.output_labels.index(name)]

    def response(self, i: int) -> ct.TimeResponseData:
        """Member ``i`` as :func:`bbtool.diagram.simulate` returns a single run.

        A diverged member is cut at its divergence time (samples up to it are kept), and
        carries ``diverged``, ``diverged_at`` and ``divergence`` like a single run.
        """
        keep = self.time <= self.final_time[i] if self.diverged[i] else slice(None)
        resp = ct.TimeResponseData(
            self.time[keep],
            self.outputs[i][:, keep],
            self.states[i][:, keep],
            np.zeros((0, np.size(self.time[keep]))),
            output_labels=list(self.output_labels),
            state_labels=list(self.state_labels),
            sysname=self.sysname,
            issiso=False,
            title=f"Batch member {i} of {self.sysname}",
        )
        resp.diverged = bool(self.diverged[i])
        resp.diverged_at = float(self.diverged_at[i]) if self.diverged[i] else None
        resp.divergence = self.divergence[i]
        return resp


def batch_initial_states(loop, nominal, x0, xhat0=None, t0: float = 0.0) -> np.ndarray:
    """Initial states of a batch, shape (B, nstates): :func:`bbtool.diagram.initial_state` row-wise.

    ``x0`` of shape (B, 4): plant initial states; ``xhat0`` of shape (B, 4) or None: the
    observer's initial estimates (default x*(t0)), used when the loop has an observer.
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
        "bbtool.diagram.state_feedback_loop) or its bbtool.sim.fused.fuse, got "
        f"{type(loop).__name__}"
    )


def _check_broadcasting(plan: EvaluationPlan, t0: float, X: np.ndarray, params: dict) -> None:
    """The batch evaluation must give, column by column, what single evaluations give."""
    u = np.zeros(plan.ninputs)
    columns = X[:, [0, -1]] if X.shape[1] > 1 else np.repeat(X, 2, axis=1)
    advice = (
        "the loop's blocks do not broadcast over a batch of states (their functions must "
        "work elementwise on arrays of shape (n, B)); simulate the runs one at a time with "
        "bbtool.diagram.simulate"
    )
    for evaluate in (plan.rhs, plan.output):
        single = np.stack([evaluate(t0, c.copy(), u, params) for c in columns.T], axis=1)
        try:
            batch = np.asarray(evaluate(t0, columns, u, params), dtype=float)
        except Exception as exc:  # noqa: BLE001 - any failure means: not vectorizable
            raise ParameterError(f"{advice} ({type(exc).__name__}: {exc})") from None
        if not _agree(batch, single):
            raise ParameterError(advice)


def _agree(batch: np.ndarray, single: np.ndarray) -> bool:
    return batch.shape == single.shape and bool(
        np.allclose(batch, single, rtol=1e-12, atol=1e-12 * (1.0 + np.abs(single).max()))
    )


def _takes_member_times(plan: EvaluationPlan, t0: float, t1: float, X: np.ndarray, params):
    """Whether the blocks accept one time per member (t of shape (B,)) and give, column by
    column, what scalar times give (bbtool's blocks do; a user's block may not)."""
    u = np.zeros(plan.ninputs)
    columns = np.repeat(X[:, :1], 2, axis=1)
    times = np.array([t0, t1])
    for evaluate in (plan.rhs, plan.output):
        single = np.stack([evaluate(float(s), columns[:, 0].copy(), u, params) for s in times], 1)
        try:
            with np.errstate(all="ignore"):
                batch = np.asarray(evaluate(times, columns, u, params), dtype=float)
        except Exception:  # noqa: BLE001 - any failure means: evaluate time by time
            return False
        if not _agree(batch, single):
            return False
    return True


def _at_member_times(evaluate, u, params, vectorized: bool):
    """``evaluate(t, Y)`` with one time per column of Y: in one call when the blocks take
    a time per member, else once per distinct time (correct for any block, slower)."""
    if vectorized:
        return lambda t, Y: evaluate(t, Y, u, params)

    def by_time(t, Y):
        out = None
        for value in np.unique(t):
            cols = np.flatnonzero(t == value)
            part = np.asarray(evaluate(float(value), Y[:, cols], u, params), dtype=float)
            if out is None:
                out = np.empty((part.shape[0], Y.shape[1]))
            out[:, cols] = part
        return out

    return by_time


# Everything below works member by member: sums of a fixed number of terms in a fixed
# order, element by element, never a matrix product (whose summation order the BLAS may
# choose by the batch size).  So a member's trajectory is the same bits whichever batch
# it is integrated in.
def _combine(weights: np.ndarray, K: np.ndarray) -> np.ndarray:
    """sum_s weights[s] K[s] (zero weights skipped), term by term."""
    out = None
    for w, k in zip(weights.tolist(), K, strict=True):
        if w != 0.0:
            out = w * k if out is None else out + w * k
    return np.zeros(K.shape[1:]) if out is None else out


def _rms(values: np.ndarray) -> np.ndarray:
    """Per-member RMS norm (over axis 0, row by row), inf where not finite."""
    with np.errstate(over="ignore", invalid="ignore"):
        total = values[0] * values[0]
        for row in values[1:]:
            total = total + row * row
        e = np.sqrt(total / values.shape[0])
    e[~np.isfinite(e)] = np.inf
    return e


def _dense(t, t_old, h, y_old, Q) -> np.ndarray:
    """scipy's RK45 dense output y(t_old + x h), x = (t - t_old)/h, member by member.

    ``t, t_old, h`` of shape (M,), ``y_old`` (n, M), ``Q`` (4, n, M); returns (n, M).
    """
    x = (t - t_old) / h
    power = x
    acc = Q[0] * power
    for q in Q[1:]:
        power = power * x
        acc = acc + q * power
    return y_old + h * acc


def _dense_coefficients(K: np.ndarray) -> np.ndarray:
    """Q[k] = sum_s P[s, k] K[s] of scipy's RK45 dense output: (4, n, B)."""
    return np.stack([_combine(_P[:, k], K) for k in range(_P.shape[1])])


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
) -> BatchResponse:
    """Simulate a closed loop from many initial states at once.

    Every member has its own step size, error test and accept/reject decision (scipy's
    RK45 controller applied to it alone); the members advance in lockstep of attempts,
    each from its own time.  A member's result is therefore a function of its own
    initial state only -- bit for bit the same alone or in any batch.

    Parameters
    ----------
    loop : InterconnectedSystem or fused system
        A loop of :mod:`bbtool.diagram` (or its :func:`bbtool.sim.fused.fuse`), without
        external inputs, whose first four states are the plant's (r, r_dot, theta,
        theta_dot) -- as for :func:`bbtool.diagram.simulate`.
    timepts : array_like
        Evaluation times [s], increasing; integration runs from the first to the last.
    initial_states : array_like, shape (B, nstates)
        One initial state per member (see :func:`batch_initial_states`).
    rtol, atol : float
        Tolerances of the error test, applied to each member as scipy applies them.
    theta_limit, beam_length, r_limit : float
        Divergence criteria [rad], [m], as in :func:`bbtool.diagram.simulate` (the beam
        half-length defaults to the loop's; ``r_limit`` is its older name).
    params : dict, optional
        Parameter values for the blocks, as ``control.input_output_response`` takes them.
    max_step : float
        Largest step [s].
    progress : callable, optional
        Called after each round of steps with the fraction of the time span done by the
        slowest member.

    Returns
    -------
    BatchResponse
    """
    from ..diagram import beam_length_of

    criterion = DivergenceCriterion(
        beam_length_of(loop, r_limit if beam_length is None else beam_length), theta_limit
    )
    plan, defaults = _plan_of(loop)
    if plan.ninputs:
        raise ParameterError(
            f"simulate_batch simulates closed loops without external inputs; this loop has "
            f"{plan.ninputs}"
        )
    T = np.asarray(timepts, dtype=float)
    if T.ndim != 1 or T.size < 2 or not np.all(np.diff(T) > 0):
        raise ParameterError("timepts must be at least 2 increasing times")
    if not np.isfinite(T).all():
        raise ParameterError("timepts must be finite")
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
    if not (rtol > 0 and atol > 0):
        raise ParameterError(f"rtol and atol must be positive, got {rtol!r}, {atol!r}")
    if not max_step > 0:
        raise ParameterError(f"max_step must be positive, got {max_step!r}")
    current = {**defaults, **(params or {})}
    u = np.zeros(0)
    nb = X0.shape[0]
    t0, t_end = float(T[0]), float(T[-1])

    _check_broadcasting(plan, t0, X0.T.copy(), current)
    vectorized = _takes_member_times(plan, t0, 0.5 * (t0 + t_end), X0.T, current)
    fun = _at_member_times(plan.rhs, u, current, vectorized)
    output = _at_member_times(plan.output, u, current, vectorized)

    nt = T.size
    states = np.full((nb, n, nt), np.nan)
    diverged = np.zeros(nb, dtype=bool)
    diverged_at = np.full(nb, np.nan)
    divergence: list[str | None] = [None] * nb
    final_time = np.full(nb, T[-1])
    final_states = np.full((nb, n), np.nan)
    nsteps = np.zeros(nb, dtype=int)
    nrejected = np.zeros(nb, dtype=int)

    margin, cause = criterion.margin, criterion.cause

    def stop_member(j, when, what, y):
        diverged[j], diverged_at[j], final_time[j] = True, when, when
        divergence[j] = divergence_sentence(when, what)
        final_states[j] = y

    Y = X0.T.copy()
    # Members that start beyond a limit diverge at once, as the single-run event does.
    start_bad = ~(margin(Y) > 0)
    for j in np.flatnonzero(start_bad):
        stop_member(j, t0, cause(Y[:, j]), Y[:, j])
        states[j, :, 0] = Y[:, j]
    active = np.flatnonzero(~start_bad)
    Y = Y[:, active]
    states[active, :, 0] = Y.T
    nfev = attempts = 0

    # Per-member integrator state: time, step size, derivative, whether the current step
    # was already rejected once, and the next sample to fill.
    t = np.full(active.size, t0)
    next_sample = np.ones(active.size, dtype=int)
    rejected = np.zeros(active.size, dtype=bool)
    fresh = np.ones(active.size, dtype=bool)
    F = fun(t, Y) if active.size else Y
    nfev += 1
    h_abs = _initial_step(fun, t, Y, F, t_end, max_step, rtol, atol) if active.size else t
    nfev += 1
    K = np.empty((_STAGES + 1, n, active.size))

    def keep_only(keep):
        nonlocal active, t, next_sample, rejected, fresh, Y, F, h_abs, K
        active, t, next_sample = active[keep], t[keep], next_sample[keep]
        rejected, fresh, h_abs = rejected[keep], fresh[keep], h_abs[keep]
        Y, F = Y[:, keep], F[:, keep]
        K = np.empty((_STAGES + 1, n, active.size))

    while active.size:
        # scipy's RK45._step_impl, for every member at once.
        min_step = 10.0 * np.abs(np.nextafter(t, math.inf) - t)
        h_abs = np.where(fresh, np.minimum(np.maximum(h_abs, min_step), max_step), h_abs)
        collapsed = h_abs < min_step
        if collapsed.any():
            # The step size a member needs fell below the spacing of floating-point
            # times: it cannot be integrated on and leaves the batch.
            for i in np.flatnonzero(collapsed):
                nonfinite = not np.isfinite(Y[:, i]).all() or not np.isfinite(F[:, i]).all()
                what = NON_FINITE if nonfinite else STEP_COLLAPSE
                stop_member(active[i], float(t[i]), what, Y[:, i])
            keep_only(~collapsed)
            if not active.size:
                break
            min_step = min_step[~collapsed]
        attempts += 1
        t_new = np.minimum(t + h_abs, t_end)
        h = t_new - t
        K[0] = F
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            for s in range(1, _STAGES):
                dy = _combine(_A[s, :s], K[:s]) * h
                K[s] = fun(t + _C[s] * h, Y + dy)
            Y_new = Y + h * _combine(_B, K[:_STAGES])
            F_new = fun(t_new, Y_new)
            K[_STAGES] = F_new
            nfev += _STAGES
            scale = atol + np.maximum(np.abs(Y), np.abs(Y_new)) * rtol
            e = _rms(_combine(_E, K) * h / scale)
            accepted = e < 1.0
            grow = np.where(
                e == 0, _MAX_FACTOR, np.minimum(_MAX_FACTOR, _SAFETY * e**_ERROR_EXPONENT)
            )
            grow = np.where(rejected, np.minimum(1.0, grow), grow)
            shrink = np.maximum(_MIN_FACTOR, _SAFETY * e**_ERROR_EXPONENT)
        h_abs = h * np.where(accepted, grow, shrink)
        nrejected[active[~accepted]] += 1
        rejected = ~accepted
        fresh = accepted.copy()
        acc = np.flatnonzero(accepted)
        if not acc.size:
            continue
        nsteps[active[acc]] += 1
        Q = _dense_coefficients(K[:, :, acc])
        t_old, h_acc, y_old = t[acc], h[acc], Y[:, acc]

        # Members that crossed a limit during this step: locate the crossing on the
        # dense output (as solve_ivp locates the terminal event of a single run).
        last = t_new[acc].copy()
        crossed = np.flatnonzero(~(margin(Y_new[:, acc]) > 0))
        for c in crossed:
            member = (t_old[c : c + 1], h_acc[c : c + 1], y_old[:, c : c + 1], Q[:, :, c : c + 1])

            def g(s, member=member):
                return float(margin(_dense(np.array([s]), *member))[0])

            last[c] = (
                brentq(g, t_old[c], t_new[acc[c]], xtol=4 * _EPS, rtol=4 * _EPS)
                if g(t_old[c]) > 0
                else t_old[c]
            )

        # Samples in (t, t_new] (up to the crossing for a member that crossed), all
        # members' at once: one (member, sample) pair per sample to fill.
        first = next_sample[acc]
        stop = np.searchsorted(T, last, side="right")
        counts = np.maximum(stop - first, 0)
        if counts.any():
            pair = np.repeat(np.arange(acc.size), counts)
            offset = np.arange(pair.size) - np.repeat(np.cumsum(counts) - counts, counts)
            k = first[pair] + offset
            values = _dense(T[k], t_old[pair], h_acc[pair], y_old[:, pair], Q[:, :, pair])
            states[active[acc[pair]], :, k] = values.T
        next_sample[acc] = np.maximum(first, stop)

        done = np.zeros(active.size, dtype=bool)
        for c in crossed:
            i = acc[c]
            one = np.array([last[c]])
            y = _dense(one, t_old[c : c + 1], h_acc[c : c + 1], y_old[:, c : c + 1],
                       Q[:, :, c : c + 1])[:, 0]  # fmt: skip
            stop_member(active[i], float(last[c]), cause(Y_new[:, i]), y)
            done[i] = True
        t = np.where(accepted, t_new, t)
        Y = np.where(accepted, Y_new, Y)
        F = np.where(accepted, F_new, F)
        finished = accepted & (t >= t_end) & ~done
        final_states[active[finished]] = Y[:, finished].T
        done |= finished
        if done.any():
            keep_only(~done)
        if progress is not None:
            progress(((t.min() if t.size else t_end) - t0) / (t_end - t0))

    final_outputs = np.full((nb, plan.loop.noutputs), np.nan)
    with np.errstate(invalid="ignore"):
        final_outputs[:] = output(final_time, final_states.T).T
    return BatchResponse(
        time=T,
        states=states,
        state_labels=list(plan.loop.state_labels),
        output_labels=list(plan.loop.output_labels),
        diverged=diverged,
        diverged_at=diverged_at,
        divergence=divergence,
        final_time=final_time,
        final_states=final_states,
        final_outputs=final_outputs,
        nsteps=nsteps,
        nrejected=nrejected,
        nfev=nfev,
        attempts=attempts,
        sysname=plan.loop.name,
        _evaluate_outputs=lambda time, states: _outputs(output, time, states),
    )


def _outputs(output, T, states) -> np.ndarray:
    """The loop's outputs at every sample, for every member: (B, noutputs, N)."""
    nb, _, nt = states.shape
    out = None
    with np.errstate(invalid="ignore"):
        for k in range(nt):
            alive = np.flatnonzero(np.isfinite(states[:, 0, k]))
            if alive.size:
                values = output(np.full(alive.size, T[k]), states[alive, :, k].T).T
                if out is None:
                    out = np.full((nb, values.shape[1], nt), np.nan)
                out[alive, :, k] = values
    return out


def _initial_step(fun, t0, Y, F, t_bound, max_step, rtol, atol) -> np.ndarray:
    """scipy's select_initial_step, for each member (times ``t0`` of shape (B,))."""
    span = t_bound - t0
    scale = atol + np.abs(Y) * rtol
    d0, d1 = _rms(Y / scale), _rms(F / scale)
    h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / np.maximum(d1, 1e-300))
    h0 = np.minimum(h0, span)
    F1 = fun(t0 + h0, Y + h0 * F)
    d2 = _rms((F1 - F) / scale) / h0
    dmax = np.maximum(d1, d2)
    h1 = np.where(
        (d1 <= 1e-15) & (d2 <= 1e-15),
        np.maximum(1e-6, h0 * 1e-3),
        (0.01 / np.maximum(dmax, 1e-300)) ** (1.0 / (RK45.error_estimator_order + 1)),
    )
    return np.minimum(np.minimum(np.minimum(100 * h0, h1), span), max_step)
