"""Batch simulation: many closed loops from different initial states, integrated at once.

The nominal trajectory and the gains depend on t alone, so a batch of closed loops that
differ only in their initial state can share one time axis: every right-hand-side
evaluation computes the schedules once and the rest on arrays of shape (nstates, B).
No equation is restated here: the right-hand side is the loop's own blocks, evaluated in
one pass by :class:`bbtool.fast.EvaluationPlan` on a batch of states (the plant's
:func:`bbtool.model.state_derivative`, the controller and the observer broadcast over
the batch; this is checked against one-at-a-time evaluation before integrating).

The integrator is the Dormand-Prince 5(4) pair of ``scipy.integrate.RK45`` (its
coefficients, error estimate, step-size controller and dense output), with one step
size for the whole batch, accepted only when *every* member's error norm -- the RMS
norm of that member's scaled error, as scipy computes it for a single run -- is below
one.  So each member meets the same local error test it would meet on its own, with
steps that are never longer than its own would be; results agree with single runs of
:func:`bbtool.diagram.simulate` to the integration tolerance.

A member diverges by the criterion of :mod:`bbtool.divergence` (the ball leaves the beam,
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

from .divergence import (
    NON_FINITE,
    STEP_COLLAPSE,
    THETA_LIMIT,
    DivergenceCriterion,
    divergence_sentence,
)
from .errors import ParameterError
from .fast import EvaluationPlan, fused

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
    nsteps, nrejected, nfev : int
        Accepted and rejected steps of the common step size; right-hand-side evaluations
        (each of them for the whole remaining batch).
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
    nsteps: int = 0
    nrejected: int = 0
    nfev: int = 0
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
        "bbtool.diagram.state_feedback_loop) or its bbtool.fast.fuse, got "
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
        if batch.shape != single.shape or not np.allclose(
            batch, single, rtol=1e-12, atol=1e-12 * (1.0 + np.abs(single).max())
        ):
            raise ParameterError(advice)


def _combine(weights: np.ndarray, K: np.ndarray) -> np.ndarray:
    """sum_s weights[s] K[s], by einsum's own loops rather than BLAS: on a loaded machine
    OpenBLAS's threads made np.tensordot of large batches some 40 times slower."""
    return np.einsum("s,snb->nb", weights, K)


def _rms(values: np.ndarray) -> np.ndarray:
    """Per-member RMS norm (over axis 0), inf where not finite."""
    with np.errstate(over="ignore", invalid="ignore"):
        e = np.sqrt(np.mean(values * values, axis=0))
    e[~np.isfinite(e)] = np.inf
    return e


class _Interpolant:
    """scipy's RK45 dense output on one step, for the whole batch: y(t_old + x h)."""

    def __init__(self, t_old: float, h: float, y_old: np.ndarray, K: np.ndarray) -> None:
        self.t_old, self.h, self.y_old = t_old, h, y_old
        self.Q = np.einsum("sk,snb->knb", _P, K)  # (4, n, B)

    def __call__(self, t: np.ndarray, members=slice(None)) -> np.ndarray:
        """States at times ``t`` (shape (M,)), shape (M, n, B')."""
        x = (np.asarray(t, dtype=float) - self.t_old) / self.h
        powers = np.cumprod(np.tile(x[:, None], (1, _P.shape[1])), axis=1)  # (M, 4)
        y = self.h * np.einsum("mk,knb->mnb", powers, self.Q[:, :, members])
        return y + self.y_old[None, :, members]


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

    Parameters
    ----------
    loop : InterconnectedSystem or fused system
        A loop of :mod:`bbtool.diagram` (or its :func:`bbtool.fast.fuse`), without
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
        Called after each accepted step with the fraction of the time span done.

    Returns
    -------
    BatchResponse
    """
    from .diagram import beam_length_of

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

    def fun(t, Y):
        return plan.rhs(t, Y, u, current)

    _check_broadcasting(plan, float(T[0]), X0.T.copy(), current)

    nt = T.size
    states = np.full((nb, n, nt), np.nan)
    diverged = np.zeros(nb, dtype=bool)
    diverged_at = np.full(nb, np.nan)
    divergence: list[str | None] = [None] * nb
    final_time = np.full(nb, T[-1])
    final_states = np.full((nb, n), np.nan)

    margin, cause = criterion.margin, criterion.cause

    active = np.arange(nb)
    t0, t_end = float(T[0]), float(T[-1])
    Y = X0.T.copy()
    # Members that start beyond a limit diverge at once, as the single-run event does.
    start_bad = ~(margin(Y) > 0)
    for j in np.flatnonzero(start_bad):
        diverged[j], diverged_at[j], final_time[j] = True, t0, t0
        divergence[j] = divergence_sentence(t0, cause(Y[:, j]))
        final_states[j] = Y[:, j]
        states[j, :, 0] = Y[:, j]
    keep = ~start_bad
    active, Y = active[keep], Y[:, keep]
    states[active, :, 0] = Y.T
    next_sample = 1
    nfev = nsteps = nrejected = 0

    F = fun(t0, Y) if active.size else Y
    nfev += 1
    h_abs = _initial_step(fun, t0, Y, F, t_end - t0, max_step, rtol, atol) if active.size else 0
    nfev += 1
    t = t0
    K = np.empty((_STAGES + 1, n, active.size))
    while active.size and t < t_end:
        min_step = 10.0 * abs(np.nextafter(t, math.inf) - t)
        h_abs = min(max(h_abs, min_step), max_step)
        h_first = h_abs
        rejected = False
        while True:
            t_new = min(t + h_abs, t_end)
            h = t_new - t
            K[0] = F
            for s in range(1, _STAGES):
                dy = _combine(_A[s, :s], K[:s]) * h
                K[s] = fun(t + _C[s] * h, Y + dy)
            Y_new = Y + h * _combine(_B, K[:_STAGES])
            F_new = fun(t_new, Y_new)
            K[_STAGES] = F_new
            nfev += _STAGES
            with np.errstate(invalid="ignore", over="ignore"):
                scale = atol + np.maximum(np.abs(Y), np.abs(Y_new)) * rtol
                e = _rms(_combine(_E, K) * h / scale)
            worst = float(e.max())
            if worst < 1.0:
                factor = (
                    _MAX_FACTOR
                    if worst == 0
                    else min(_MAX_FACTOR, _SAFETY * worst**_ERROR_EXPONENT)
                )
                if rejected:
                    factor = min(1.0, factor)
                break
            nrejected += 1
            rejected = True
            h_abs *= max(_MIN_FACTOR, _SAFETY * worst**_ERROR_EXPONENT)
            if h_abs < min_step:
                # The members that still fail the error test cannot be integrated on:
                # they leave the batch, the others go on with the step they accept.
                failing = e >= 1.0
                for i in np.flatnonzero(failing):
                    j = active[i]
                    nonfinite = not np.isfinite(Y_new[:, i]).all()
                    what = NON_FINITE if nonfinite else STEP_COLLAPSE
                    diverged[j], diverged_at[j], final_time[j] = True, t, t
                    divergence[j] = divergence_sentence(t, what)
                    final_states[j] = Y[:, i]
                keep = ~failing
                active, Y, F = active[keep], Y[:, keep], F[:, keep]
                K = np.empty((_STAGES + 1, n, active.size))
                h_abs, rejected = h_first, False
                if not active.size:
                    break
        if not active.size:
            break
        nsteps += 1
        dense = _Interpolant(t, h, Y, K)

        # Members that crossed a limit during this step: locate the crossing on the
        # dense output (as solve_ivp locates the terminal event of a single run).
        crossed = np.flatnonzero(~(margin(Y_new) > 0))
        crossing = {}
        for i in crossed:

            def g(s, i=i, dense=dense):
                return float(margin(dense(np.array([s]), [i])[0])[0])

            root = brentq(g, t, t_new, xtol=4 * _EPS, rtol=4 * _EPS) if g(t) > 0 else t
            crossing[i] = root

        # Samples in (t, t_new].
        stop = int(np.searchsorted(T, t_new, side="right"))
        if stop > next_sample:
            ts = T[next_sample:stop]
            values = dense(ts)  # (M, n, B)
            for i, root in crossing.items():
                values[ts > root, :, i] = np.nan
            states[active, :, next_sample:stop] = values.transpose(2, 1, 0)
            next_sample = stop

        if crossing:
            for i, root in crossing.items():
                j = active[i]
                y = dense(np.array([root]), [i])[0, :, 0]
                diverged[j], diverged_at[j], final_time[j] = True, root, root
                divergence[j] = divergence_sentence(root, cause(Y_new[:, i]))
                final_states[j] = y
            keep = np.ones(active.size, dtype=bool)
            keep[list(crossing)] = False
            active, Y_new, F_new = active[keep], Y_new[:, keep], F_new[:, keep]
            K = np.empty((_STAGES + 1, n, active.size))
        t, Y, F = t_new, Y_new, F_new
        h_abs *= factor
        if progress is not None:
            progress((t - t0) / (t_end - t0))
    final_states[active] = Y.T

    final_outputs = np.full((nb, plan.loop.noutputs), np.nan)
    with np.errstate(invalid="ignore"):
        for ft in np.unique(final_time):
            members = np.flatnonzero(final_time == ft)
            final_outputs[members] = plan.output(ft, final_states[members].T, u, current).T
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
        sysname=plan.loop.name,
        _evaluate_outputs=lambda time, states: _outputs(plan, u, current, time, states),
    )


def _outputs(plan, u, params, T, states) -> np.ndarray:
    """The loop's outputs at every sample, for every member: (B, noutputs, N)."""
    nb, _, nt = states.shape
    out = np.full((nb, plan.loop.noutputs, nt), np.nan)
    with np.errstate(invalid="ignore"):
        for k in range(nt):
            alive = np.flatnonzero(np.isfinite(states[:, 0, k]))
            if alive.size:
                out[alive, :, k] = plan.output(float(T[k]), states[alive, :, k].T, u, params).T
    return out


def _initial_step(fun, t0, Y, F, span, max_step, rtol, atol) -> float:
    """scipy's select_initial_step, with one step for the batch (the smallest member's)."""
    scale = atol + np.abs(Y) * rtol
    d0, d1 = _rms(Y / scale), _rms(F / scale)
    h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / np.maximum(d1, 1e-300))
    h0 = float(min(h0.min(), span))
    F1 = fun(t0 + h0, Y + h0 * F)
    d2 = _rms((F1 - F) / scale) / h0
    dmax = np.maximum(d1, d2)
    h1 = np.where(
        (d1 <= 1e-15) & (d2 <= 1e-15),
        max(1e-6, h0 * 1e-3),
        (0.01 / np.maximum(dmax, 1e-300)) ** (1.0 / (RK45.error_estimator_order + 1)),
    )
    return float(min(100 * h0, h1.min(), span, max_step))
