"""A common, verified step grid: the fast path of :func:`bbtool.sim.batch.simulate_batch`.

The members of a batch share one sequence of times t_0 < t_1 < ... < t_K (the *step
grid*), so every stage of a step evaluates the loop's schedules (nominal, gains) once, at
a scalar time, and the blocks broadcast over the batch.  The grid is the sequence of
steps that scipy's RK45 step control accepts for a few *pilot* states integrated
together (:func:`common_steps`: the largest error norm of the pilots decides), so it is
a function of the loop, its parameters, the time span, the tolerances and the pilots
only -- never of the batch's members -- and a member's result does not depend on the
batch it is in.

Every member still checks its own embedded Dormand-Prince error on every grid step
with scipy's test (RMS norm of err / (atol + rtol max(|y|, |y_new|)) below 1,
:func:`bbtool.sim.dopri.error_norm`).  A member that fails it, or that crosses a
divergence limit during the step, *leaves the grid* at the start of that step and goes
on with its own step control (:func:`bbtool.sim.members.own_steps`) from its own state
and time: after a failed test with the step size scipy would retry with, after a
crossing with the same step (on its own it locates the crossing on the step's dense
output).  Either way its trajectory depends on its own initial state only.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from . import dopri
from .divergence import DivergenceCriterion
from .members import Members, Progress, Runs, own_steps

__all__ = ["PILOT_DEVIATIONS", "default_pilots", "common_steps", "on_grid", "cached_grid"]

#: Deviations (r - r*(t0) [m], theta - theta*(t0) [rad]) of the default pilots from the
#: nominal initial state x*(t0) (the other states of the loop zero): the nominal itself
#: and the corners of the deviations a study typically spreads over.
PILOT_DEVIATIONS = ((0.0, 0.0), (0.1, 0.3), (0.1, -0.3), (-0.1, 0.3), (-0.1, -0.3))

#: Nominal signals among a loop's outputs, in the order of the plant's states.
_NOMINAL_OUTPUTS = ("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot")

# A batch compacts its arrays when this fraction of their columns has left the grid.
_COMPACT_FRACTION = 0.125


def default_pilots(plan, t0: float, params: dict, criterion: DivergenceCriterion) -> np.ndarray:
    """Pilot states (P, nstates): x*(t0) plus :data:`PILOT_DEVIATIONS`, those on the beam.

    x*(t0) is read from the loop's outputs ``r_ref, r_ref_dot, theta_ref, theta_ref_dot``
    (bbtool's loops have them); a loop without them gets the zero state as its base.
    """
    n = plan.nstates
    base = np.zeros(n)
    labels = list(plan.loop.output_labels)
    if all(name in labels for name in _NOMINAL_OUTPUTS):
        y = np.asarray(plan.output(float(t0), np.zeros(n), np.zeros(plan.ninputs), params))
        base[:4] = y[[labels.index(name) for name in _NOMINAL_OUTPUTS]]
    pilots = np.tile(base, (len(PILOT_DEVIATIONS), 1))
    pilots[:, [0, 2]] += np.asarray(PILOT_DEVIATIONS)
    return pilots[criterion.margin(pilots.T) > 0]


def common_steps(rhs, t0: float, t_end: float, pilots: np.ndarray, rtol: float, atol: float,
                 max_step: float, criterion: DivergenceCriterion) -> np.ndarray:  # fmt: skip
    """The step grid: the times of the steps scipy's RK45 accepts for all ``pilots`` at once.

    One step size for the pilots (P, nstates), accepted when the largest of their error
    norms is below 1 and adapted to it by scipy's controller (initial step: the smallest
    of the pilots' own).  A pilot that crosses a divergence limit, or that alone forces
    the step size below the spacing of floating-point times, is dropped; the grid ends
    early (before ``t_end``) if no pilot is left.  Returns the times t_0 = ``t0`` < t_1 <
    ... [s].
    """
    Y = np.ascontiguousarray(pilots.T, dtype=float)
    ws = dopri.Workspace(Y.shape[0], Y.shape[1])
    F = rhs(t0, Y)
    h_abs = float(np.min(dopri.initial_step(rhs, t0, Y, F, t_end, max_step, rtol, atol)))
    times, t, h, rejected = [t0], t0, h_abs, False
    e = np.zeros(Y.shape[1])  # the pilots' error norms of the last attempt
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        while t < t_end and Y.shape[1]:
            min_step = 10.0 * abs(math.nextafter(t, math.inf) - t)
            if not rejected:
                h_abs = min(max(h_abs, min_step), max_step)
            elif h_abs < min_step:  # the pilots that failed collapse the step: drop them
                Y, F = _drop(e < 1.0, Y, F, ws)
                rejected, h_abs = False, h
                continue
            t_new = min(t + h_abs, t_end)
            h = t_new - t
            ws.K[0] = F
            Y_new = dopri.step(rhs, t, h, Y, ws)
            e = dopri.error_norm(h, Y, Y_new, rtol, atol, ws).copy()
            crossed = (e < 1.0) & ~(criterion.margin(Y_new) > 0)
            if crossed.any():  # a pilot that crossed a limit goes; the others retry
                Y, F = _drop(~crossed, Y, F, ws)
                continue
            worst = np.array([e.max()])
            h_abs = h * float(dopri.step_factor(worst, np.array([rejected]))[0])
            rejected = not worst[0] < 1.0
            if not rejected:
                t = t_new
                times.append(t)
                Y, ws.y_new = Y_new, Y
                F = ws.K[dopri.STAGES]
    return np.asarray(times)


def _drop(keep: np.ndarray, Y: np.ndarray, F: np.ndarray, ws: dopri.Workspace):
    """The pilots where ``keep`` holds (states, derivatives, workspace)."""
    ws.keep(keep)
    return np.ascontiguousarray(Y[:, keep]), F[:, keep]


_GRIDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def cached_grid(plan, params: dict, pilots, t0, t_end, rtol, atol, max_step,
                criterion: DivergenceCriterion) -> np.ndarray:  # fmt: skip
    """:func:`common_steps` of a loop's plan (pilots default: :func:`default_pilots`),
    computed once per plan, parameters, pilots, span, tolerances and criterion."""
    if pilots is None:
        pilots = default_pilots(plan, t0, params, criterion)
    try:
        key = (pilots.tobytes(), pilots.shape, t0, t_end, rtol, atol, max_step, criterion,
               tuple(sorted(params.items())))  # fmt: skip
        hash(key)
    except TypeError:  # parameters that are not hashable: no caching
        key = None
    grids = _GRIDS.setdefault(plan, {})
    if key is None or key not in grids:
        u = np.zeros(plan.ninputs)

        def rhs(t, Y):
            return plan.rhs(t, Y, u, params)

        grid = common_steps(rhs, t0, t_end, pilots, rtol, atol, max_step, criterion)
        grid.setflags(write=False)
        if key is None:
            return grid
        if len(grids) >= 16:
            grids.clear()
        grids[key] = grid
    return grids[key]


def on_grid(rhs, own_rhs, grid: np.ndarray, runs: Runs, index: np.ndarray, Y: np.ndarray,
            tolerances: tuple, progress: Progress) -> tuple[Members, int]:  # fmt: skip
    """Advance the members ``index`` (states ``Y`` (n, M) at ``grid[0]``) along the grid.

    A member that fails a grid step takes its own steps (``own_rhs``: one time per
    member) across that step and rejoins the grid at its end, unless it diverges there.
    Fills ``runs``; returns the members still going if the grid ends before the last
    sample time (else none), and the rounds of the members' own attempts.
    """
    rtol, atol, max_step = tolerances
    T = runs.time
    ws = dopri.Workspace(Y.shape[0], index.size)
    ws.K[0] = rhs(float(grid[0]), Y)
    first = np.searchsorted(T, grid, side="right")  # the first sample after each grid time
    direct = index.size == runs.samples.shape[2]  # write samples in place (no gather)
    alive = np.ones(index.size, dtype=bool)
    attempts, steps = 0, grid.size - 1
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        for j in range(steps):
            t, h = float(grid[j]), float(grid[j + 1] - grid[j])
            Y_new = dopri.step(rhs, t, h, Y, ws)
            e = dopri.error_norm(h, Y, Y_new, rtol, atol, ws)
            failed = alive & ~((e < 1.0) & (runs.criterion.margin(Y_new) > 0))
            _sample_step(runs, index if not direct else None, t, h, Y, ws, first[j], first[j + 1])
            if failed.any():
                alone = _leave(runs, index, failed, t, h, Y, ws.K[0], e, first[j])
                arrived, rounds = own_steps(own_rhs, alone, runs, float(grid[j + 1]), rtol,
                                            atol, max_step)  # fmt: skip
                attempts += rounds
                _rejoin(runs, index, alive, failed, arrived, Y_new, ws, j)
            Y, ws.y_new = Y_new, Y
            ws.K[0] = ws.K[dopri.STAGES]
            if (~alive).sum() > _COMPACT_FRACTION * alive.size:
                index, Y, direct = index[alive], np.ascontiguousarray(Y[:, alive]), False
                ws.keep(alive)
                alive = np.ones(index.size, dtype=bool)
            if progress.callback is not None:
                progress.report(alive.sum() * (grid[j + 1] - grid[0]))
    runs.nsteps[index[alive]] += steps
    _forget_samples(runs)
    if grid[-1] >= T[-1]:
        runs.final_states[index[alive]] = Y[:, alive].T
        progress.done(int(alive.sum()))
        return Members.concatenate([], Y.shape[0]), attempts
    e = np.zeros(index.size)  # the grid ended early: the rest go on on their own
    return _leave(runs, index, alive, float(grid[-1]), h, Y, ws.K[0], e, first[-1]), attempts


def _leave(runs: Runs, index, leaving, t, h, Y, F, e, next_sample) -> Members:
    """The members ``leaving`` the grid at the start of a step (time t, size h, error
    norms e), as members on their own: after a failed error test with scipy's reduced
    step, after a crossing with the same step."""
    i = np.flatnonzero(leaving)
    failed = e[i] >= 1.0
    runs.nrejected[index[i[failed]]] += 1
    runs.left_grid[index[i]] = True
    h_abs = np.where(failed, h * dopri.step_factor(e[i], np.zeros(i.size, dtype=bool)), h)
    return Members(index[i], np.full(i.size, t), Y[:, i], F[:, i], h_abs, failed, ~failed,
                   np.full(i.size, next_sample))  # fmt: skip


def _rejoin(runs: Runs, index, alive, failed, arrived: Members, Y_new, ws, j: int) -> None:
    """Members that crossed grid step ``j`` on their own take their places again (state
    and derivative at its end); the others diverged during it."""
    columns = np.searchsorted(index, arrived.index)  # index is increasing
    Y_new[:, columns] = arrived.Y
    ws.K[dopri.STAGES][:, columns] = arrived.F
    stopped = failed.copy()
    stopped[columns] = False
    runs.nsteps[index[stopped]] += j  # the grid steps they took before
    alive &= ~stopped
    runs.nsteps[index[columns]] -= 1  # the grid step they took on their own


def _sample_step(runs: Runs, index, t: float, h: float, Y, ws, k0: int, k1: int) -> None:
    """Samples k0 .. k1-1 (times in (t, t + h]) of a grid step, on its dense output, for
    all members at once; ``index`` None means all members of the batch, in order."""
    for k in range(k0, k1):
        out = ws.stage if index is not None else runs.samples[k]
        dopri.combine(dopri.dense_weights((runs.time[k] - t) / h, h), ws.K, out, ws.tmp)
        np.add(out, Y, out=out)
        if index is not None:
            runs.samples[k][:, index] = out


def _forget_samples(runs: Runs) -> None:
    """Blank the samples after each divergence (the grid wrote on for every column)."""
    stopped = np.flatnonzero(runs.diverged)
    after = np.searchsorted(runs.time, runs.final_time[stopped], side="right")
    for k in np.unique(after):
        runs.samples[k:, :, stopped[after == k]] = np.nan
