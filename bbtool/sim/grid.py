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
:func:`bbtool.sim.dopri.error_norm`).  A member that fails it crosses that step in two
halves, at times common to all members that failed it, each half halved again where a
member fails it (down to the spacing of floating-point times, where the member's step
size has collapsed), and goes on with the grid at the step's end: the members that
failed a step are a batch of their own on the grid of its two halves, taken by the same
code as the whole batch (``_GridBatch``).  A member whose accepted step crosses a
divergence limit stops there: the crossing is located on the step's dense output, as for
a single run (:func:`bbtool.sim.members.finish_steps`).  Either way its trajectory
depends on its own initial state and the grid only.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from . import dopri
from .divergence import DivergenceCriterion
from .members import (
    Members,
    Progress,
    Runs,
    batch_function,
    compaction_due,
    dense_output_exits,
    dense_step,
    finish_steps,
)

__all__ = [
    "PILOT_DEVIATIONS",
    "INNER_BOX",
    "INNER_PILOT_DEVIATIONS",
    "default_pilots",
    "nominal_start",
    "pilot_classes",
    "common_steps",
    "on_grid",
    "cached_grid",
]

#: Deviations (r - r*(t0) [m], theta - theta*(t0) [rad]) of the default pilots from the
#: nominal initial state x*(t0) (the loop's other states zero): the nominal itself and
#: the corners of two boxes of initial deviations.  Chosen by measurement (see the
#: README): with them about 5 % or fewer of the runs of r0 +- 0.1 m, theta0 +- 0.3 rad
#: (state feedback) or +- 0.05, +- 0.05 (output feedback) fail a grid step.
PILOT_DEVIATIONS = (
    (0.0, 0.0),
    (0.1, 0.3), (0.1, -0.3), (-0.1, 0.3), (-0.1, -0.3),
    (0.05, 0.1), (0.05, -0.1), (-0.05, 0.1), (-0.05, -0.1),
)  # fmt: skip

#: The inner box of initial deviations (|r - r*(t0)| [m], |theta - theta*(t0)| [rad]):
#: members that start in it run on the grid of :data:`INNER_PILOT_DEVIATIONS` (x*(t0)
#: and the box's corners), the others on that of :data:`PILOT_DEVIATIONS`.  Runs close
#: to the nominal need fewer steps: for r0 +- 0.1 m, theta0 +- 0.1 rad (state feedback)
#: the inner grid has about 290 steps where the default pilots' has 355, and the members
#: that fail one of its steps cross it in halves (see the README's measurements).
INNER_BOX = (0.1, 0.1)
#: The pilots (r - r*(t0) [m], theta - theta*(t0) [rad]) of the members that start in
#: :data:`INNER_BOX`: x*(t0) and the box's corners.
INNER_PILOT_DEVIATIONS = (
    (0.0, 0.0),
    (0.1, 0.1), (0.1, -0.1), (-0.1, 0.1), (-0.1, -0.1),
)  # fmt: skip

#: Nominal signals among a loop's outputs, in the order of the plant's states.
_NOMINAL_OUTPUTS = ("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot")

# The dense output of a step stays within h * _DENSE_REACH * max_s |K_s| of its start.
_DENSE_REACH = math.fsum(dopri.dense_weight_bounds())


def default_pilots(plan, t0: float, params: dict, criterion: DivergenceCriterion,
                   deviations=PILOT_DEVIATIONS) -> np.ndarray:  # fmt: skip
    """Pilot states (P, nstates): x*(t0) plus ``deviations`` (default
    :data:`PILOT_DEVIATIONS`), those on the beam.

    x*(t0) is read from the loop's outputs ``r_ref, r_ref_dot, theta_ref, theta_ref_dot``
    (bbtool's loops have them); a loop without them gets the zero state as its base.

    Parameters
    ----------
    plan : EvaluationPlan
        The loop's evaluation plan (:class:`bbtool.sim.fused.EvaluationPlan`).
    t0 : float
        Initial time [s].
    params : dict
        The loop's parameters.
    criterion : DivergenceCriterion
        The limits: a pilot beyond them is left out.
    deviations : sequence of (float, float)
        Deviations (r [m], theta [rad]) from x*(t0).

    Returns
    -------
    ndarray, shape (P, nstates)
        The pilots' initial states.
    """
    base = nominal_start(plan, t0, params)
    pilots = np.tile(base, (len(deviations), 1))
    pilots[:, [0, 2]] += np.asarray(deviations)
    return pilots[criterion.margin(pilots.T) > 0]


def nominal_start(plan, t0: float, params: dict) -> np.ndarray:
    """x*(t0) from the loop's outputs (the loop's other states zero; all zero for a loop
    without the outputs ``r_ref, r_ref_dot, theta_ref, theta_ref_dot``).

    Parameters
    ----------
    plan : EvaluationPlan
        The loop's evaluation plan.
    t0 : float
        Initial time [s].
    params : dict
        The loop's parameters.

    Returns
    -------
    ndarray, shape (nstates,)
        The loop state on the nominal at ``t0``.
    """
    n = plan.nstates
    base = np.zeros(n)
    labels = list(plan.loop.output_labels)
    if all(name in labels for name in _NOMINAL_OUTPUTS):
        y = np.asarray(plan.output(float(t0), np.zeros(n), np.zeros(plan.ninputs), params))
        base[:4] = y[[labels.index(name) for name in _NOMINAL_OUTPUTS]]
    return base


def pilot_classes(plan, t0: float, params: dict, criterion: DivergenceCriterion,
                  X0: np.ndarray, members: np.ndarray) -> list:  # fmt: skip
    """The default pilots of each member: ``[(members, pilots), ...]``, one entry per
    class that has members (increasing positions in ``X0`` (B, nstates)).

    A member whose initial state lies in :data:`INNER_BOX` about x*(t0) (in r and theta)
    gets the pilots of :data:`INNER_PILOT_DEVIATIONS`; the others those of
    :data:`PILOT_DEVIATIONS`.  The class is a function of the member's own initial state,
    so its result still does not depend on the batch.

    Parameters
    ----------
    plan : EvaluationPlan
        The loop's evaluation plan.
    t0 : float
        Initial time [s].
    params : dict
        The loop's parameters.
    criterion : DivergenceCriterion
        The limits of the pilots.
    X0 : ndarray, shape (B, nstates)
        The members' initial states.
    members : ndarray of int
        Positions in ``X0`` of the members to classify.

    Returns
    -------
    list of (ndarray, ndarray)
        ``(members, pilots)`` per class.
    """
    base = nominal_start(plan, t0, params)
    deviation = np.abs(X0[members][:, [0, 2]] - base[[0, 2]])
    inner = (deviation[:, 0] <= INNER_BOX[0]) & (deviation[:, 1] <= INNER_BOX[1])
    classes = []
    for where, deviations in ((inner, INNER_PILOT_DEVIATIONS), (~inner, PILOT_DEVIATIONS)):
        if where.any():
            pilots = default_pilots(plan, t0, params, criterion, deviations)
            classes.append((members[where], pilots))
    return classes


def common_steps(rhs, t0: float, t_end: float, pilots: np.ndarray, rtol: float, atol: float,
                 max_step: float, criterion: DivergenceCriterion) -> np.ndarray:  # fmt: skip
    """The step grid: the times of the steps scipy's RK45 accepts for all ``pilots`` at once.

    One step size for the pilots (P, nstates), accepted when the largest of their error
    norms is below 1 and adapted to it by scipy's controller (initial step: the smallest
    of the pilots' own).  A pilot that crosses a divergence limit, or that alone forces
    the step size below the spacing of floating-point times, is dropped; the grid ends
    early (before ``t_end``) if no pilot is left.  Returns the times t_0 = ``t0`` < t_1 <
    ... [s].

    Parameters
    ----------
    rhs : callable
        ``rhs(t, Y, out)`` writing dx/dt of a batch (:func:`bbtool.sim.dopri.step`).
    t0, t_end : float
        The span [s].
    pilots : ndarray, shape (P, nstates)
        The pilots' initial states.
    rtol, atol : float
        The step control's tolerances.
    max_step : float
        Largest step [s].
    criterion : DivergenceCriterion
        The limits that drop a pilot.

    Returns
    -------
    ndarray
        The grid's times [s].
    """
    Y = np.ascontiguousarray(pilots.T, dtype=float)
    if not Y.shape[1]:
        return np.array([t0])
    ws = dopri.Workspace(Y.shape[0], Y.shape[1])
    into = dopri.writing(rhs)
    F = rhs(t0, Y)
    h_abs = min(_initial_step(rhs, t0, Y[:, [i]], F[:, [i]], t_end, max_step, rtol, atol)
                for i in range(Y.shape[1]))  # fmt: skip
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
            ws.K[0][...] = F
            Y_new = dopri.step(into, t, h, Y, ws)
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
                F = ws.K[dopri.STAGES].copy()
    return np.asarray(times)


def _initial_step(rhs, t0, y, f, t_end, max_step, rtol, atol) -> float:
    """scipy's initial step of one pilot (y, f of shape (n, 1)), its blocks evaluated at a
    scalar time (blocks need not take one time per member)."""

    def at_scalar_time(t, Y):
        return rhs(float(np.ravel(t)[0]), Y)

    return float(dopri.initial_step(at_scalar_time, t0, y, f, t_end, max_step, rtol, atol)[0])


def _drop(keep: np.ndarray, Y: np.ndarray, F: np.ndarray, ws: dopri.Workspace):
    """The pilots where ``keep`` holds (states, derivatives, workspace)."""
    ws.keep(keep)
    return np.ascontiguousarray(Y[:, keep]), F[:, keep]


_GRIDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def cached_grid(plan, params: dict, pilots, t0, t_end, rtol, atol, max_step,
                criterion: DivergenceCriterion) -> np.ndarray:  # fmt: skip
    """:func:`common_steps` of a loop's plan (pilots default: :func:`default_pilots`),
    computed once per plan, parameters, pilots, span, tolerances and criterion.

    Parameters
    ----------
    plan : EvaluationPlan
        The loop's evaluation plan.
    params : dict
        The loop's parameters.
    pilots : ndarray, shape (P, nstates), or None
        The pilots (None: :func:`default_pilots`).
    t0, t_end : float
        The span [s].
    rtol, atol : float
        The step control's tolerances.
    max_step : float
        Largest step [s].
    criterion : DivergenceCriterion
        The limits that drop a pilot.

    Returns
    -------
    ndarray
        The grid's times [s].
    """
    if pilots is None:
        pilots = default_pilots(plan, t0, params, criterion)
    pilots = pilots[criterion.margin(pilots.T) > 0]  # pilots beyond a limit cannot lead
    try:
        key = (pilots.tobytes(), pilots.shape, t0, t_end, rtol, atol, max_step, criterion,
               tuple(sorted(params.items())))  # fmt: skip
        hash(key)
    except TypeError:  # parameters that are not hashable: no caching
        key = None
    grids = _GRIDS.setdefault(plan, {})
    if key is None or key not in grids:
        rhs = batch_function(plan.rhs, params)
        grid = common_steps(rhs, t0, t_end, pilots, rtol, atol, max_step, criterion)
        grid.setflags(write=False)
        if key is None:
            return grid
        if len(grids) >= 16:
            grids.clear()
        grids[key] = grid
    return grids[key]


def on_grid(rhs, grid: np.ndarray, runs: Runs, index: np.ndarray, Y: np.ndarray,
            tolerances: tuple, progress: Progress) -> tuple[Members, int]:  # fmt: skip
    """Advance the members ``index`` (states ``Y`` (n, M) at ``grid[0]``) along the grid.

    ``rhs(t, Y, out)`` writes the loop's dx/dt at the scalar time t (the protocol of
    :func:`bbtool.sim.dopri.step`).  A member that fails a grid step crosses it in
    halves (a batch of its own on those two steps, halved again where it fails), and
    goes on with the grid
    at the step's end: every step is taken at times common to a group of members, so the
    schedules are always evaluated at scalar times.  A member whose step crossed a
    divergence limit is stopped there (the crossing located on the step's dense output).
    Fills ``runs``; returns the members still going if the grid ends before the last
    sample time (else none), and the number of finer steps taken.

    Parameters
    ----------
    rhs : callable
        ``rhs(t, Y, out)`` writing dx/dt.
    grid : ndarray
        The grid's times [s].
    runs : Runs
        The batch's record (:class:`bbtool.sim.members.Runs`).
    index : ndarray of int, shape (M,)
        The members advanced.
    Y : ndarray, shape (n, M)
        Their states at ``grid[0]``.
    tolerances : tuple
        ``(rtol, atol)`` of the error test.
    progress : Progress
        The batch's progress reports.

    Returns
    -------
    tuple of (Members, int)
        The members still going and the number of finer steps.
    """
    batch = _GridBatch(rhs, runs, index, Y, tolerances, progress)
    rhs(float(grid[0]), batch.Y, batch.ws.K[0])
    first = np.searchsorted(runs.time, grid, side="right")  # first sample after each time
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        for j in range(grid.size - 1):
            batch.step(float(grid[j]), float(grid[j + 1]), first[j], first[j + 1])
            batch.advance()
            if progress.callback is not None:
                progress.report(batch.alive.sum() * (grid[j + 1] - grid[0]))
    return batch.finish(grid, first[-1], progress), batch.substeps


class _GridBatch:
    """The members on the grid: their batch positions (``index``, increasing), states
    ``Y`` at the current grid time, the stage workspace, which columns are still going
    (``alive``) and how many grid steps each took (``taken``)."""

    def __init__(self, rhs, runs: Runs, index, Y: np.ndarray, tolerances, progress: Progress):
        self.rhs, self.runs, self.index, self.Y, self.progress = rhs, runs, index, Y, progress
        self.rtol, self.atol = tolerances
        self.ws = dopri.Workspace(Y.shape[0], index.size)
        self.direct = index.size == runs.samples.shape[2]  # samples in place (no gather)
        self.alive = np.ones(index.size, dtype=bool)
        self.taken = np.zeros(index.size, dtype=int)
        self.h, self.substeps = 0.0, 0

    def step(self, t: float, t_next: float, k0: int, k1: int) -> None:
        """Grid step from t to t_next (samples k0 .. k1-1) for every member; refine it for
        the members that fail it, stop those that cross a divergence limit."""
        h = self.h = t_next - t
        ws, Y, runs = self.ws, self.Y, self.runs
        self.Y_new = dopri.step(self.rhs, t, h, Y, ws)
        e = dopri.error_norm(h, Y, self.Y_new, self.rtol, self.atol, ws)
        ok = e < 1.0
        inside = runs.criterion.margin_into(self.Y_new, ws.row, ws.stage[0]) > 0
        _sample_step(runs, None if self.direct else self.index, t, h, Y, ws.K, k0, k1, ws)
        self.taken += ok & self.alive  # (columns of members gone compute on, unread)
        grazing = self._exits_within(t, h, ok & inside)
        if runs.window is not None:
            going = self.alive & ok & inside
            going[grazing] = False
            runs.window.common_step(self.index, going, t, h, Y, ws.K, _DENSE_REACH)
        if grazing.size or not (ok & inside).all():
            crossed = np.flatnonzero(self.alive & ok & ~inside)
            if grazing.size:
                crossed = np.union1d(crossed, grazing)
            if crossed.size:
                m = crossed.size
                finish_steps(runs, self.index[crossed], np.full(m, k0),
                             dense_step(t, h, Y, ws.K, crossed), self.Y_new[:, crossed],
                             np.full(m, t + h))  # fmt: skip
                self.alive[crossed] = False
                self.progress.done(crossed.size)
            failed = np.flatnonzero(self.alive & ~ok)
            if failed.size:
                self._refine(t, t_next, failed)
            self._park_gone()

    def _exits_within(self, t: float, h: float, ended_inside: np.ndarray) -> np.ndarray:
        """Columns (alive, step accepted and ending inside the limits) whose dense output
        reaches |r| >= L or |theta| >= theta_limit within the step: found exactly on the
        step's polynomial (:func:`bbtool.sim.members.dense_output_exits`) for the
        columns the bound |y(x) - Y| <= h sum_s W_s |K_s| cannot clear.

        The bound uses the largest |K_s| of the batch, so which columns get the exact
        test depends on the batch; the test itself, and so the result, does not.
        """
        criterion, ws, Y = self.runs.criterion, self.ws, self.Y
        if not Y.shape[1]:
            return np.zeros(0, dtype=int)
        candidates = None
        for row, limit in ((0, criterion.beam_length), (2, criterion.theta_limit)):
            slab = ws.buffer[:, row]
            with np.errstate(invalid="ignore"):
                speed = max(float(np.fmax.reduce(slab, axis=None)),
                            -float(np.fmin.reduce(slab, axis=None)))  # fmt: skip
            reach = limit - h * _DENSE_REACH * speed * (1.0 + 1e-9) - 1e-12 * limit
            if not math.isfinite(reach):  # a column beyond numbers: test every column
                near = np.ones(Y.shape[1], dtype=bool)
            elif float(np.max(Y[row])) < reach and float(np.min(Y[row])) > -reach:
                continue
            else:
                near = np.abs(Y[row]) >= reach
            candidates = near if candidates is None else candidates | near
        if candidates is None:
            return np.zeros(0, dtype=int)
        columns = np.flatnonzero(candidates & ended_inside & self.alive)
        if not columns.size:
            return columns
        return columns[dense_output_exits(criterion, dense_step(t, h, Y, ws.K, columns))]

    def _park_gone(self) -> None:
        """The columns of members gone compute on unread: give them a copy of a member
        still going (its step end and derivative), so that they stay numbers and the
        batch's largest |K_s| stays the going members' (see :meth:`_exits_within`)."""
        alive = self.alive
        if alive.all() or not alive.any():
            return
        source = int(np.argmax(alive))
        gone = ~alive
        self.Y_new[:, gone] = self.Y_new[:, source : source + 1]
        self.ws.K[dopri.STAGES][:, gone] = self.ws.K[dopri.STAGES][:, source : source + 1]

    def _refine(self, t: float, t_next: float, failed: np.ndarray) -> None:
        """The columns ``failed`` cross the step in two halves, as a batch of their own on
        the grid (t, middle, t_next) (refined again where they fail); they take their
        places again at its end, or stop: their step size collapsed, or they diverged."""
        runs, index = self.runs, self.index[failed]
        runs.nrejected[index] += 1
        runs.left_grid[index] = True
        middle = 0.5 * (t + t_next)
        if middle - t < 10.0 * abs(math.nextafter(t, math.inf) - t):  # the step collapsed
            runs.stop_collapsed(index, t, self.Y[:, failed], self.ws.K[0][:, failed])
            self.alive[failed] = False
            self.progress.done(failed.size)
            return
        halves = _GridBatch(self.rhs, runs, index, self.Y[:, failed], (self.rtol, self.atol),
                            self.progress)  # fmt: skip
        halves.ws.K[0][...] = self.ws.K[0][:, failed]
        ends = (t, middle, t_next)
        first = np.searchsorted(runs.time, ends, side="right")
        for j in range(2):
            if halves.alive.any():
                halves.substeps += 1
                halves.step(ends[j], ends[j + 1], first[j], first[j + 1])
                halves.advance()
        self.substeps += halves.substeps
        runs.nsteps[halves.index] += halves.taken
        arrived = np.flatnonzero(halves.alive)
        columns = np.searchsorted(self.index, halves.index[arrived])
        self.Y_new[:, columns] = halves.Y[:, arrived]
        self.ws.K[dopri.STAGES][:, columns] = halves.ws.K[0][:, arrived]
        self.alive[np.setdiff1d(failed, columns, assume_unique=True)] = False

    def advance(self) -> None:
        """To the end of the step; drop the columns of members gone when they are many."""
        ws = self.ws
        self.Y, ws.y_new = self.Y_new, self.Y
        ws.advance()
        alive = self.alive
        if compaction_due(int((~alive).sum()), alive.size):
            self.runs.nsteps[self.index[~alive]] += self.taken[~alive]
            self.index, self.Y = self.index[alive], np.ascontiguousarray(self.Y[:, alive])
            self.taken, self.direct = self.taken[alive], False
            ws.keep(alive)
            self.alive = np.ones(self.index.size, dtype=bool)

    def finish(self, grid: np.ndarray, next_sample: int, progress: Progress) -> Members:
        """Members that reached the end of the grid: done if it is the last sample time,
        else going on on their own."""
        runs, alive, index = self.runs, self.alive, self.index
        runs.nsteps[index] += self.taken
        i = np.flatnonzero(alive)
        if grid[-1] >= runs.time[-1]:
            runs.final_states[index[i]] = self.Y[:, i].T
            progress.done(i.size)
            return Members.concatenate([], self.Y.shape[0])
        runs.left_grid[index[i]] = True  # the grid ended early: on their own from its end
        flags = np.zeros(i.size, dtype=bool)
        return Members(index[i], np.full(i.size, float(grid[-1])), self.Y[:, i],
                       self.ws.K[0][:, i], np.full(i.size, self.h), flags, ~flags,
                       np.full(i.size, next_sample))  # fmt: skip


def _sample_step(runs: Runs, index, t: float, h: float, Y, K, k0: int, k1: int, ws) -> None:
    """Samples k0 .. k1-1 (times in (t, t + h]) of a step common to the members
    ``index``, on its dense output (stage derivatives K); ``index`` None means all
    members of the batch, in order, written in place (``ws`` gives scratch arrays)."""
    if k1 <= k0 or (index is not None and not index.size):
        return
    out, tmp = (ws.stage, ws.tmp) if ws is not None else (np.empty(Y.shape), np.empty(Y.shape))
    for k in range(k0, k1):
        value = dopri.sample((runs.time[k] - t) / h, h, Y, K, out, tmp)
        if index is None:
            runs.samples[k] = value  # (formed in cached scratch, then copied: faster)
        else:
            runs.samples[k][:, index] = value
