"""Closed loops driven by sampled exogenous inputs, integrated step by step on the input grid.

An input given by samples every ``dt`` seconds and joined linearly (measurement noise,
see :mod:`bbtool.rig`) puts a kink into the right-hand side at every sample: an
adaptive solver with tight tolerances then shortens its steps around each of them (a
single noisy run of Figure 4 takes half a minute through ``input_output_response`` at
rtol 1e-8).  Between two samples the right-hand side is smooth, so this module
integrates with the classical fourth-order Runge-Kutta method on the input grid
itself: one step per input interval, the kinks on the step boundaries.  With
dt = 1 ms and the closed-loop time constants of bbtool's loops (0.1 s and slower) the
local error is of the order (dt/0.1 s)^5 / 120 ~ 1e-12 (the tests compare it with
``solve_ivp`` at rtol 1e-10).

Like :func:`bbtool.sim.batch.simulate_batch` it integrates a batch of members at once,
each with its own inputs and, optionally, its own plant parameters (arrays in
``member_params``), and applies the same divergence criteria: a member whose |theta|
reaches ``theta_limit``, whose ball leaves the beam, or whose state becomes
non-finite, leaves the batch at the crossing, located on the step's cubic Hermite
interpolant.  Outputs are sampled at ``timepts`` on that interpolant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..errors import ParameterError
from .divergence import THETA_LIMIT, DivergenceCriterion, divergence_sentence

__all__ = ["GridResponse", "simulate_on_grid"]


@dataclass
class GridResponse:
    """Result of :func:`simulate_on_grid`.

    Attributes
    ----------
    time : ndarray, shape (N,)
        Sample times [s].
    outputs : ndarray, shape (B, len(output_names), N)
        The requested outputs at the sample times (NaN after a member diverged).
    output_names : tuple of str
    diverged : ndarray of bool, shape (B,)
    diverged_at : ndarray, shape (B,)
        Divergence time [s], NaN if the member did not diverge.
    divergence : list of (str or None)
        A sentence like that of :func:`bbtool.diagram.simulate`.
    final_time : ndarray, shape (B,)
        The last sample time, or the divergence time [s].
    final_states : ndarray, shape (B, nstates)
    final_outputs : ndarray, shape (B, len(output_names))
        The requested outputs at ``final_time``.
    nsteps : int
    """

    time: np.ndarray
    outputs: np.ndarray
    output_names: tuple
    diverged: np.ndarray
    diverged_at: np.ndarray
    divergence: list
    final_time: np.ndarray
    final_states: np.ndarray
    final_outputs: np.ndarray
    nsteps: int = 0

    def output(self, name: str) -> np.ndarray:
        """One output for every member, shape (B, N)."""
        return self.outputs[:, self.output_names.index(name), :]

    def final_output(self, name: str) -> np.ndarray:
        """One output at each member's final time, shape (B,)."""
        return self.final_outputs[:, self.output_names.index(name)]


def _hermite(s: np.ndarray | float, h: float, y0, f0, y1, f1):
    """Cubic Hermite interpolant on one step at the fraction s in [0, 1]."""
    s2 = s * s
    s3 = s2 * s
    return (
        (2 * s3 - 3 * s2 + 1) * y0
        + (s3 - 2 * s2 + s) * h * f0
        + (-2 * s3 + 3 * s2) * y1
        + (s3 - s2) * h * f1
    )


def simulate_on_grid(
    loop,
    timepts,
    initial_states,
    input_times,
    inputs,
    *,
    member_params: dict | None = None,
    output_names=None,
    theta_limit: float = THETA_LIMIT,
    beam_length: float | None = None,
    r_limit: float | None = None,
) -> GridResponse:
    """Integrate a batch of closed loops with RK4, one step per input interval.

    Parameters
    ----------
    loop : InterconnectedSystem
        A loop with external inputs (e.g. :func:`bbtool.rig.rig_loop`) whose first four
        states are the plant's; evaluated by its :func:`bbtool.sim.fused.fuse` plan.
    timepts : array_like, shape (N,)
        Sample times [s], increasing, within the input grid.
    initial_states : array_like, shape (B, nstates)
    input_times : array_like, shape (M,)
        The input grid [s] (equally spaced or not), spanning ``timepts``; the steps.
    inputs : array_like, shape (M, ninputs, B) or (M, ninputs)
        Each member's input samples, time first (or one set for all members), linear
        in between.
    member_params : dict, optional
        Block parameters; a value that is an array of shape (B,) is per member.
    output_names : sequence of str, optional
        The outputs to sample (default all of the loop's).
    theta_limit, beam_length, r_limit : float
        The divergence criterion (:mod:`bbtool.sim.divergence`), as in
        :func:`bbtool.diagram.simulate`: beam half-length default the loop's plant's.
    """
    from ..diagram import beam_length_of
    from .fused import fused

    plan = fused(loop).plan
    T = np.asarray(timepts, dtype=float)
    grid = np.asarray(input_times, dtype=float)
    X0 = np.array(initial_states, dtype=float, ndmin=2)
    nb, n = X0.shape
    if n != plan.nstates:
        raise ParameterError(f"initial_states must have shape (B, {plan.nstates}), got {X0.shape}")
    if T.ndim != 1 or T.size < 2 or not np.all(np.diff(T) > 0):
        raise ParameterError("timepts must be at least 2 increasing times")
    if grid.ndim != 1 or grid.size < 2 or not np.all(np.diff(grid) > 0):
        raise ParameterError("input_times must be at least 2 increasing times")
    if grid[0] > T[0] or grid[-1] < T[-1]:
        raise ParameterError("input_times must span timepts")
    U = np.asarray(inputs, dtype=float)
    if U.ndim == 2:
        U = np.broadcast_to(U[:, :, None], (*U.shape, nb))
    if U.shape != (grid.size, plan.ninputs, nb):
        raise ParameterError(
            f"inputs must have shape ({grid.size}, {plan.ninputs}, {nb}), got {U.shape}"
        )
    labels = list(plan.loop.output_labels)
    names = tuple(labels if output_names is None else output_names)
    rows = [labels.index(name) for name in names]
    params = {**plan.loop.params, **(member_params or {})}
    per_member = {k for k, v in params.items() if isinstance(v, np.ndarray)}

    # the steps: the input grid cut to [T[0], T[-1]]
    inner = grid[(grid > T[0]) & (grid < T[-1])]
    steps = np.concatenate([[T[0]], inner, [T[-1]]])

    outputs = np.full((nb, len(names), T.size), np.nan)
    diverged = np.zeros(nb, dtype=bool)
    diverged_at = np.full(nb, np.nan)
    divergence: list[str | None] = [None] * nb
    final_time = np.full(nb, T[-1])
    final_states = np.full((nb, n), np.nan)

    active = np.arange(nb)
    local = params
    seen_size = -1

    def current_params():
        nonlocal local, seen_size
        if active.size != seen_size:  # members only ever leave: the size identifies the set
            local = {**params, **{k: params[k][active] for k in per_member}}
            seen_size = active.size
        return local

    last_u: list = [None, -1, None]  # t, active.size, u

    def u_at(t: float) -> np.ndarray:
        if last_u[0] == t and last_u[1] == active.size:
            return last_u[2]
        k = min(max(int(np.searchsorted(grid, t, side="right")) - 1, 0), grid.size - 2)
        w = (t - grid[k]) / (grid[k + 1] - grid[k])
        lo, hi = U[k], U[k + 1]
        if active.size < nb:
            lo, hi = lo[:, active], hi[:, active]
        u = lo + w * (hi - lo) if w else lo.copy()
        last_u[:] = [t, active.size, u]
        return u

    def f(t: float, Y: np.ndarray) -> np.ndarray:
        return plan.rhs(t, Y, u_at(t), current_params())

    def out(t: float, Y: np.ndarray) -> np.ndarray:
        return plan.output(t, Y, u_at(t), current_params())[rows]

    criterion = DivergenceCriterion(
        beam_length_of(loop, r_limit if beam_length is None else beam_length), theta_limit
    )

    def margin(Y: np.ndarray) -> np.ndarray:
        return np.where(np.isfinite(Y).all(axis=0), criterion.margin(Y), -np.inf)

    cause = criterion.cause

    Y = X0.T.copy()
    bad = ~(margin(Y) > 0)
    for j in np.flatnonzero(bad):
        diverged[j], diverged_at[j], final_time[j] = True, T[0], T[0]
        divergence[j] = divergence_sentence(T[0], cause(Y[:, j]))
        final_states[j] = Y[:, j]
    active, Y = active[~bad], Y[:, ~bad]
    if active.size:
        outputs[active, :, 0] = out(T[0], Y).T
    F = f(T[0], Y) if active.size else Y
    next_sample = 1
    with np.errstate(all="ignore"):
        for t, t_new in zip(steps[:-1], steps[1:], strict=True):
            if not active.size:
                break
            h = t_new - t
            k2 = f(t + 0.5 * h, Y + 0.5 * h * F)
            k3 = f(t + 0.5 * h, Y + 0.5 * h * k2)
            k4 = f(t_new, Y + h * k3)
            Y_new = Y + (h / 6.0) * (F + 2.0 * (k2 + k3) + k4)
            F_new = f(t_new, Y_new)
            crossing = {}
            for i in np.flatnonzero(~(margin(Y_new) > 0)):

                ends = (t, h, Y[:, i], F[:, i], Y_new[:, i], F_new[:, i])

                def g(s, ends=ends):
                    t0, h0, y0, f0, y1, f1 = ends
                    y = _hermite((s - t0) / h0, h0, y0, f0, y1, f1)
                    return float(margin(y[:, None])[0])

                ok = math.isfinite(g(t_new))
                crossing[i] = brentq(g, t, t_new, xtol=1e-12) if ok and g(t) > 0 else t_new
            stop = int(np.searchsorted(T, t_new, side="right"))
            for k in range(next_sample, stop):
                s = (T[k] - t) / h
                values = out(T[k], _hermite(s, h, Y, F, Y_new, F_new))
                for i, root in crossing.items():
                    if T[k] > root:
                        values[:, i] = np.nan
                outputs[active, :, k] = values.T
            next_sample = max(next_sample, stop)
            if crossing:
                for i, root in crossing.items():
                    j = active[i]
                    y = _hermite((root - t) / h, h, Y[:, i], F[:, i], Y_new[:, i], F_new[:, i])
                    diverged[j], diverged_at[j], final_time[j] = True, root, root
                    divergence[j] = divergence_sentence(root, cause(Y_new[:, i]))
                    final_states[j] = y
                keep = np.ones(active.size, dtype=bool)
                keep[list(crossing)] = False
                active, Y_new, F_new = active[keep], Y_new[:, keep], F_new[:, keep]
            Y, F = Y_new, F_new
    final_states[active] = Y.T
    final_outputs = np.full((nb, len(names)), np.nan)
    with np.errstate(all="ignore"):
        for ft in np.unique(final_time):
            members = np.flatnonzero(final_time == ft)
            active, seen_size, last_u[0] = members, -1, None
            final_outputs[members] = out(float(ft), final_states[members].T).T
    return GridResponse(
        time=T,
        outputs=outputs,
        output_names=names,
        diverged=diverged,
        diverged_at=diverged_at,
        divergence=divergence,
        final_time=final_time,
        final_states=final_states,
        final_outputs=final_outputs,
        nsteps=steps.size - 1,
    )
