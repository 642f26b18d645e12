"""Batch members with their own step control: scipy's RK45 applied to each member alone.

:class:`Runs` collects what :func:`bbtool.sim.batch.simulate_batch` reports per member
(samples, divergence, final state, step counts).  :class:`Members` is the integrator
state of members that advance on their own (time, step size, derivative, rejection
flag, next sample), and :func:`own_steps` advances them: every member has its own time,
step size, error test and accept/reject decision (scipy's ``RK45._step_impl``); they
move in lockstep of *attempts* -- one right-hand-side evaluation per stage for all of
them, each at its own time, so the blocks get one time per member (t of shape (M,)).

A member diverges by the criterion of :mod:`bbtool.sim.divergence`: its crossing of a
limit is located on the dense output of the step that crossed it (as ``solve_ivp``
locates the terminal event of a single run), or its step size collapses below the
spacing of floating-point times.  This bookkeeping is the one of both ways through the
batch -- the members' own steps here and the common grid of :mod:`bbtool.sim.grid`:
:func:`dense_step` (a set of members' steps with their dense outputs),
:func:`reached_limits` (which of them reached a limit), :func:`finish_steps` (sample
them, locate the crossings, stop those members) and :meth:`Runs.stop_collapsed`.  Every
operation is element by element (:mod:`bbtool.sim.dopri`), so a member's result depends
on its own trajectory only.

The loop's blocks are evaluated on a batch of states as they are (:func:`batch_function`):
nothing is probed or compared at run time; a block that fails on arrays raises a
``ParameterError`` stating :data:`BROADCAST_RULE`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..base.errors import BBToolError, ParameterError
from . import dopri
from .divergence import (
    NON_FINITE,
    STEP_COLLAPSE,
    DivergenceCriterion,
    divergence_sentence,
    first_exit_of_rows,
    polynomial_exits,
)

__all__ = ["Runs", "Members", "Progress", "own_steps", "finish_steps", "reached_limits",
           "COMPACT_FRACTION", "FIXED_STEP_COMPACT_FRACTION", "compaction_due",
           "BROADCAST_RULE", "batch_function", "dense_step"]

_EPS = np.finfo(float).eps

#: The one compaction rule of the batch engines (:func:`compaction_due`): a batch drops
#: the columns of its members gone (diverged, or left for finer steps) when more than a
#: fraction of its columns are such -- for the adaptive batch this one, for the fixed-step
#: engines (whose compaction also re-selects the right-hand side's per-member parameters
#: and the input stream) :data:`FIXED_STEP_COMPACT_FRACTION`; both measured (a Monte Carlo
#: of 1,000 noisy runs took about 15 % more CPU at 1/8 than at 1/4, the grid batch of
#: 10,000 runs about 20 % or more at 1/4 than at 1/8).  Results do not depend on them
#: (every operation is column by column).
COMPACT_FRACTION = 0.125
#: The compaction fraction of the fixed-step engines (see :data:`COMPACT_FRACTION`).
FIXED_STEP_COMPACT_FRACTION = 0.25


def compaction_due(gone: int, width: int, fraction: float = COMPACT_FRACTION) -> bool:
    """Whether a batch of ``width`` columns, ``gone`` of them members gone, compacts now
    (more than ``fraction`` of the columns gone).

    Parameters
    ----------
    gone : int
        Columns of members gone.
    width : int
        Columns of the batch.
    fraction : float
        The threshold, 0 to 1 (:data:`COMPACT_FRACTION`).

    Returns
    -------
    bool
        True if ``gone > fraction * width``.
    """
    return gone > fraction * width


#: What a loop's blocks must do to run in a batch (the message of the error otherwise).
BROADCAST_RULE = (
    "the loop's blocks must broadcast over a batch: take states of shape (n, B) (and, where "
    "members step on their own, times of shape (B,)) and work on them elementwise, as "
    "bbtool's blocks do; simulate the runs one at a time with bbtool.loops.diagram.simulate"
)


def batch_function(evaluate, params: dict):
    """``f(t, Y)`` = ``evaluate(t, Y, u, params)`` without inputs, on a batch of states.

    ``evaluate`` is :meth:`bbtool.sim.fused.EvaluationPlan.rhs` or ``.output``; ``t`` a
    scalar time [s] or one per member, shape (M,); ``Y`` the states (n, M).  Nothing is
    checked beforehand: a block that fails on arrays (``TypeError``, ``ValueError``,
    ``IndexError``) raises a :class:`~bbtool.base.errors.ParameterError` stating
    :data:`BROADCAST_RULE`; bbtool's own errors pass unchanged.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(t, x, u, params)`` of a loop's plan.
    params : dict
        The loop's parameters.

    Returns
    -------
    callable
        ``f(t, Y)``, the values for every column of ``Y``.
    """
    u = np.zeros(0)

    def f(t, Y):
        try:
            return evaluate(t, Y, u, params)
        except BBToolError:
            raise
        except (TypeError, ValueError, IndexError) as exc:
            raise ParameterError(f"{BROADCAST_RULE} ({type(exc).__name__}: {exc})") from exc

    return f


class Runs:
    """The per-member results of a batch, filled in as the members advance.

    ``samples[k]`` (shape (n, B)) holds every member's state at ``time[k]`` (NaN after a
    divergence, once :meth:`blank_after_divergence` has run); :meth:`states` is the
    (B, n, N) view of the response.

    Parameters
    ----------
    X0 : ndarray, shape (B, n)
        The members' initial states.
    time : ndarray, shape (N,)
        The sample times [s].
    criterion : DivergenceCriterion
        The limits of a meaningful run.
    """

    def __init__(self, X0: np.ndarray, time: np.ndarray, criterion: DivergenceCriterion):
        nb, n = X0.shape
        self.time, self.criterion = time, criterion
        self.samples = np.empty((time.size, n, nb))  # each written once (or blanked)
        self.samples[0] = X0.T
        self.diverged = np.zeros(nb, dtype=bool)
        self.diverged_at = np.full(nb, np.nan)
        self.divergence: list[str | None] = [None] * nb
        self.final_time = np.full(nb, time[-1])
        self.final_states = np.full((nb, n), np.nan)
        self.nsteps = np.zeros(nb, dtype=int)
        self.nrejected = np.zeros(nb, dtype=int)
        self.left_grid = np.zeros(nb, dtype=bool)
        #: The tracking errors over the settling window, step by step
        #: (:class:`bbtool.sim.window.WindowPeaks`), or None.
        self.window = None

    def blank_after_divergence(self) -> None:
        """NaN in every sample after each diverged member's divergence time (which were
        computed on, or never written); call once all members are done."""
        stopped = np.flatnonzero(self.diverged)
        after = np.searchsorted(self.time, self.final_time[stopped], side="right")
        for k in np.unique(after):
            self.samples[k:, :, stopped[after == k]] = np.nan

    def states(self) -> np.ndarray:
        """All samples as (B, n, N) (a view of ``samples``).

        Returns
        -------
        ndarray, shape (B, n, N)
            A view of ``samples``.
        """
        return self.samples.transpose(2, 1, 0)

    def stop(self, j: int, when: float, what: str, y: np.ndarray) -> None:
        """Member ``j`` diverged at ``when`` [s] (cause ``what``) in the state ``y``.

        Parameters
        ----------
        j : int
            Position of the member in the batch.
        when : float
            Divergence time [s].
        what : str
            The cause (:meth:`bbtool.sim.divergence.DivergenceCriterion.cause`).
        y : ndarray, shape (n,)
            The state at ``when``.
        """
        self.diverged[j], self.diverged_at[j], self.final_time[j] = True, when, when
        self.divergence[j] = divergence_sentence(when, what)
        self.final_states[j] = y

    def stop_collapsed(self, index: np.ndarray, t, Y: np.ndarray, F: np.ndarray) -> None:
        """Members ``index`` (M,) whose step size collapsed at the times ``t`` [s] (scalar
        or (M,)), in the states ``Y`` with derivatives ``F`` (n, M): diverged there,
        :data:`~bbtool.sim.divergence.NON_FINITE` where ``Y`` or ``F`` is not finite, else
        :data:`~bbtool.sim.divergence.STEP_COLLAPSE`.

        Parameters
        ----------
        index : ndarray of int, shape (M,)
            Positions of the members in the batch.
        t : float or ndarray, shape (M,)
            Where their step size collapsed [s].
        Y, F : ndarray, shape (n, M)
            Their states and derivatives there.
        """
        times = np.broadcast_to(t, index.shape)
        for c, j in enumerate(index):
            finite = np.isfinite(Y[:, c]).all() and np.isfinite(F[:, c]).all()
            self.stop(j, float(times[c]), STEP_COLLAPSE if finite else NON_FINITE, Y[:, c])

    def start(self) -> np.ndarray:
        """Stop the members that start beyond a limit (as the single-run event does);
        the indices of the others.

        Returns
        -------
        ndarray of int
            The positions of the members that start inside the limits.
        """
        X0 = self.samples[0]
        bad = ~(self.criterion.margin(X0) > 0)
        for j in np.flatnonzero(bad):
            self.stop(j, float(self.time[0]), self.criterion.cause(X0[:, j]), X0[:, j])
        return np.flatnonzero(~bad)


@dataclass
class Members:
    """Integrator state of members on their own: batch positions ``index`` (M,), times
    ``t`` (M,) [s], states ``Y`` and derivatives ``F`` (n, M), next step sizes ``h_abs``
    (M,) [s], whether the last attempt was rejected, whether the step is a new one (its
    size still to be clamped), and the next sample to fill.

    Attributes
    ----------
    index : ndarray of int, shape (M,)
        Positions in the batch.
    t : ndarray, shape (M,)
        Times [s].
    Y, F : ndarray, shape (n, M)
        States and their derivatives.
    h_abs : ndarray, shape (M,)
        Next step sizes [s].
    rejected : ndarray of bool, shape (M,)
        Whether the last attempt was rejected.
    fresh : ndarray of bool, shape (M,)
        Whether the step is a new one.
    next_sample : ndarray of int, shape (M,)
        The next sample to fill.
    """

    index: np.ndarray
    t: np.ndarray
    Y: np.ndarray
    F: np.ndarray
    h_abs: np.ndarray
    rejected: np.ndarray
    fresh: np.ndarray
    next_sample: np.ndarray

    @property
    def size(self) -> int:
        """Number of members M."""
        return self.index.size

    def keep(self, mask: np.ndarray) -> Members:
        """The members where ``mask`` holds.

        Parameters
        ----------
        mask : ndarray of bool, shape (M,)
            The members kept.

        Returns
        -------
        Members
            A new record of those members.
        """
        return Members(*(v[..., mask] for v in self.__dict__.values()))

    @classmethod
    def concatenate(cls, parts: list[Members], n: int) -> Members:
        """The members of all ``parts``, in order.

        Parameters
        ----------
        parts : list of Members
            The records joined (may be empty).
        n : int
            Number of states (for an empty result).

        Returns
        -------
        Members
            One record.
        """
        if not parts:
            empty = np.zeros(0)
            return cls(empty.astype(int), empty, np.zeros((n, 0)), np.zeros((n, 0)), empty,
                       empty.astype(bool), empty.astype(bool), empty.astype(int))  # fmt: skip
        fields = zip(*(p.__dict__.values() for p in parts), strict=True)
        return cls(*(np.concatenate(v, axis=-1) for v in fields))

    @classmethod
    def starting(cls, fun, index, t0, Y, t_end, max_step, rtol, atol) -> Members:
        """Members at their initial states ``Y`` (n, M) at ``t0``, with scipy's initial step.

        Parameters
        ----------
        fun : callable
            ``fun(t, Y)`` returning dx/dt, shape (n, M).
        index : ndarray of int, shape (M,)
            Positions in the batch.
        t0 : float
            Initial time [s].
        Y : ndarray, shape (n, M)
            Initial states.
        t_end : float
            The end of the integration [s].
        max_step : float
            Largest step [s].
        rtol, atol : float
            The step control's tolerances.

        Returns
        -------
        Members
            The members, ready for :func:`own_steps`.
        """
        t = np.full(index.size, float(t0))
        F = fun(t, Y)
        h_abs = dopri.initial_step(fun, t, Y, F, t_end, max_step, rtol, atol)
        flags = np.zeros(index.size, dtype=bool)
        return cls(index, t, Y, F, h_abs, flags, ~flags, np.ones(index.size, dtype=int))


class Progress:
    """Reports the mean over members of the fraction of the time span done (0 to 1).

    Parameters
    ----------
    callback : callable or None
        ``callback(fraction)``, called with the fraction done (None: no reports).
    runs : int
        Number of members.
    t0, t_end : float
        The time span [s].
    """

    def __init__(self, callback: Callable[[float], None] | None, runs: int, t0, t_end):
        self.callback, self.runs, self.t0, self.span = callback, runs, t0, t_end - t0
        self.finished = 0.0  # time spans done by members that stopped or arrived

    def done(self, count: int) -> None:
        """``count`` more members arrived at the end or stopped (diverged).

        Parameters
        ----------
        count : int
            Members that finished.
        """
        self.finished += count * self.span

    def report(self, moving_total: float) -> None:
        """``moving_total``: the sum over moving members of their time since t0 [s].

        Parameters
        ----------
        moving_total : float
            Sum over the moving members of their time since t0 [s].
        """
        if self.callback is not None:
            self.callback(min(1.0, (self.finished + moving_total) / (self.runs * self.span)))


def own_steps(
    fun,
    members: Members,
    runs: Runs,
    t_bound: float,
    rtol: float,
    atol: float,
    max_step: float,
    progress: Progress | None = None,
) -> tuple[Members, int]:
    """Advance ``members`` with their own step control to ``t_bound`` [s] or their
    divergence, filling their samples (and, for those that diverge, ``runs``).

    Returns the members that arrived at ``t_bound`` (their states and derivatives there)
    and the rounds of attempts taken.

    Parameters
    ----------
    fun : callable
        ``fun(t, Y)`` returning dx/dt, shape (n, M), at times of shape (M,).
    members : Members
        The members advanced.
    runs : Runs
        The batch's record.
    t_bound : float
        The time to reach [s].
    rtol, atol : float
        The step control's tolerances.
    max_step : float
        Largest step [s].
    progress : Progress, optional
        The batch's progress reports.

    Returns
    -------
    tuple of (Members, int)
        The members at ``t_bound`` and the rounds of attempts.
    """
    attempts, arrived, n = 0, [], members.Y.shape[0]
    ws = dopri.Workspace(n, members.size)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        while members.size:
            members, ws = _drop_collapsed(members, runs, max_step, ws, progress)
            if not members.size:
                break
            attempts += 1
            stopped, finished = _attempt(fun, members, runs, t_bound, rtol, atol, ws)
            if finished.any():
                arrived.append(members.keep(finished))
            done = stopped | finished
            if done.any():
                members = members.keep(~done)
                ws.keep(~done)
            if progress is not None:
                progress.done(int(done.sum()))
                progress.report(float(np.sum(members.t - progress.t0)))
    return Members.concatenate(arrived, n), attempts


def _drop_collapsed(members: Members, runs: Runs, max_step: float, ws, progress):
    """Clamp new steps to [min_step, max_step]; members whose step size fell below the
    spacing of floating-point times cannot go on: they diverged."""
    t = members.t
    min_step = 10.0 * np.abs(np.nextafter(t, math.inf) - t)
    members.h_abs = np.where(
        members.fresh, np.minimum(np.maximum(members.h_abs, min_step), max_step), members.h_abs
    )
    collapsed = members.h_abs < min_step
    if not collapsed.any():
        return members, ws
    gone = members.keep(collapsed)
    runs.stop_collapsed(gone.index, gone.t, gone.Y, gone.F)
    if progress is not None:
        progress.done(int(collapsed.sum()))
    ws.keep(~collapsed)
    return members.keep(~collapsed), ws


def _attempt(fun, m: Members, runs: Runs, t_bound, rtol, atol, ws):
    """One attempted step of every member (scipy's RK45._step_impl); which members
    stopped (diverged) and which arrived at ``t_bound``."""
    t_new = np.minimum(m.t + m.h_abs, t_bound)
    h = t_new - m.t
    ws.K[0][...] = m.F
    Y_new = dopri.step(dopri.writing(fun), m.t, h, m.Y, ws)
    e = dopri.error_norm(h, m.Y, Y_new, rtol, atol, ws).copy()
    accepted = e < 1.0
    m.h_abs = h * dopri.step_factor(e, m.rejected)
    runs.nrejected[m.index[~accepted]] += 1
    m.rejected, m.fresh = ~accepted, accepted.copy()
    done = np.zeros(m.size, dtype=bool)
    acc = np.flatnonzero(accepted)
    if not acc.size:
        return done, done
    runs.nsteps[m.index[acc]] += 1
    step = dense_step(m.t, h, m.Y, ws.K, acc)
    m.next_sample[acc], crossed = finish_steps(
        runs, m.index[acc], m.next_sample[acc], step, Y_new[:, acc], t_new[acc]
    )
    if runs.window is not None:
        runs.window.own_steps(m.index[acc], *step)
    done[acc[crossed]] = True
    m.t = np.where(accepted, t_new, m.t)
    m.Y = np.where(accepted, Y_new, m.Y)
    m.F = np.where(accepted, ws.K[dopri.STAGES], m.F)
    return done, accepted & (m.t >= t_bound) & ~done


def _crossings(criterion: DivergenceCriterion, step, Y_new, t_new):
    """Where each accepted step ends -- its end, or the first time its member reached a
    limit, located on the step's dense output -- and which members reached one.

    Not only the ends count: a member whose dense output leaves the beam (or reaches the
    angle limit) and comes back within the step has diverged too
    (:func:`dense_output_exits`).
    """
    t_old, h = step[0], step[1]
    last = t_new.copy()
    crossed = np.flatnonzero(reached_limits(criterion, step, Y_new))
    for c in crossed:
        g = _margin_on_dense_output(criterion, step, c)
        if not g(t_old[c]) > 0:
            last[c] = t_old[c]
            continue
        first = _first_exit_fraction(criterion, step, c)
        if math.isnan(first):  # (no exit on the polynomial: a state beyond numbers)
            last[c] = brentq(g, t_old[c], t_new[c], xtol=4 * _EPS, rtol=4 * _EPS)
            continue
        end = min(t_old[c] + first * h[c], t_new[c])
        # the first exit brackets the root of the margin; where rounding leaves the margin
        # a few ulp above 0 there, the polynomial's root is the crossing
        last[c] = brentq(g, t_old[c], end, xtol=4 * _EPS, rtol=4 * _EPS) if g(end) <= 0 else end
    return last, crossed


def reached_limits(criterion: DivergenceCriterion, step, Y_new: np.ndarray) -> np.ndarray:
    """Which members' accepted steps ``step`` = (t_old, h, y_old, Q), ending in ``Y_new``
    (n, M), reached a divergence limit: at their end, or within them on their dense output
    (:func:`dense_output_exits`, for those that end inside).

    Parameters
    ----------
    criterion : DivergenceCriterion
        The limits.
    step : tuple
        ``(t_old, h, y_old, Q)`` of the steps [s, s, state, coefficients].
    Y_new : ndarray, shape (n, M)
        The states at the steps' ends.

    Returns
    -------
    ndarray of bool, shape (M,)
        True for the members that reached a limit.
    """
    reached = ~(criterion.margin(Y_new) > 0)
    ends_inside = np.flatnonzero(~reached)
    if ends_inside.size:
        within = tuple(np.asarray(v)[..., ends_inside] for v in step)
        reached[ends_inside] = dense_output_exits(criterion, within)
    return reached


def dense_step(t, h, Y: np.ndarray, K, columns: np.ndarray) -> tuple:
    """``(t_old, h, y_old, Q)`` of the ``columns`` (M,) of steps from the times ``t`` of
    size ``h`` [s] (floats: a step common to all columns; else one per column), from the
    states ``Y`` with stage derivatives ``K``: the steps :func:`finish_steps` and
    :func:`bbtool.sim.dopri.dense` take (Q: :func:`bbtool.sim.dopri.dense_coefficients`).

    Parameters
    ----------
    t, h : float or ndarray
        The steps' starts and sizes [s].
    Y : ndarray, shape (n, width)
        The states at the steps' starts.
    K : sequence of ndarray, shape (n, width)
        The stage derivatives.
    columns : ndarray of int, shape (M,)
        The columns taken.

    Returns
    -------
    tuple
        ``(t_old, h, y_old, Q)``, shapes (M,), (M,), (n, M), (4, n, M).
    """
    m = columns.size
    t_old, size = (np.full(m, t), np.full(m, h)) if np.ndim(t) == 0 else (t[columns], h[columns])
    return t_old, size, Y[:, columns], dopri.dense_coefficients([k[:, columns] for k in K])


def dense_output_coefficients(step, row: int) -> np.ndarray:
    """The monomial coefficients (5, M) in the step's fraction x of row ``row`` of the
    dense output of the steps ``step`` = (t_old, h, y_old, Q):
    y_old + h (Q_0 x + Q_1 x^2 + Q_2 x^3 + Q_3 x^4)."""
    _, h, y_old, Q = step
    return np.concatenate((y_old[row][None], h * Q[:, row]))


def dense_output_exits(criterion: DivergenceCriterion, step) -> np.ndarray:
    """Which members' dense output reaches |r| >= L or |theta| >= theta_limit anywhere
    in their step (the ends included), shape (M,)."""
    rows = ((0, criterion.beam_length), (2, criterion.theta_limit))
    out = np.zeros(np.shape(step[1]), dtype=bool)
    for row, limit in rows:
        out |= polynomial_exits(dense_output_coefficients(step, row), limit)
    return out


def _first_exit_fraction(criterion: DivergenceCriterion, step, c: int) -> float:
    """The first fraction x of member ``c``'s step at which a limit is reached (NaN:
    none on the dense output, e.g. a state that became non-finite)."""
    member = tuple(np.asarray(v)[..., c : c + 1] for v in step)
    rows = np.hstack([dense_output_coefficients(member, row) for row in (0, 2)])
    return first_exit_of_rows(rows, (criterion.beam_length, criterion.theta_limit))[0]


def _margin_on_dense_output(criterion: DivergenceCriterion, step, c: int):
    """The criterion's margin along member ``c``'s dense output, a function of t [s]:
    :meth:`DivergenceCriterion.margin` of :func:`bbtool.sim.dopri.dense`, evaluated on
    plain floats for r and theta only (the same operations in the same order; the root
    finder calls it a few dozen times per crossing)."""
    t_old, h, y_old, Q = step
    t0, hc = float(t_old[c]), float(h[c])
    (r0, qr), (theta0, qtheta) = ((float(y_old[i, c]), Q[:, i, c].tolist()) for i in (0, 2))
    beam_length, theta_limit = criterion.beam_length, criterion.theta_limit

    def g(s: float) -> float:
        to_end = beam_length - abs(dopri.dense(s, t0, hc, r0, qr))
        to_limit = theta_limit - abs(dopri.dense(s, t0, hc, theta0, qtheta))
        if math.isnan(to_end) or math.isnan(to_limit):
            return math.nan
        return min(to_end, to_limit)

    return g


def finish_steps(runs: Runs, index, next_sample, step, Y_new, t_new):
    """Accepted steps ``step`` = (t_old, h, y_old, Q) of the members ``index`` (one per
    member, dense output coefficients Q), ending at ``t_new`` in ``Y_new``: fill their
    samples, up to the crossing for members that crossed a divergence limit, and stop
    those.  Returns the next samples to fill and the positions of the members stopped.

    Parameters
    ----------
    runs : Runs
        The batch's record.
    index : ndarray of int, shape (M,)
        Positions of the members in the batch.
    next_sample : ndarray of int, shape (M,)
        Their next samples to fill.
    step : tuple
        ``(t_old, h, y_old, Q)`` of the steps [s, s, state, coefficients].
    Y_new : ndarray, shape (n, M)
        The states at the steps' ends.
    t_new : ndarray, shape (M,)
        The steps' ends [s].

    Returns
    -------
    tuple of (ndarray, ndarray)
        The next samples to fill and the positions (into ``index``) of the members stopped.
    """
    last, crossed = _crossings(runs.criterion, step, Y_new, t_new)
    next_sample = _sample_steps(runs, index, next_sample, step, last)
    for c in crossed:
        member = tuple(v[..., c : c + 1] for v in step)
        y = dopri.dense(np.array([last[c]]), *member)[:, 0]
        end = Y_new[:, c]  # (the state at the crossing says which limit, unless not finite)
        at = end if not np.isfinite(end).all() else y
        runs.stop(index[c], float(last[c]), runs.criterion.cause(at), y)
    return next_sample, crossed


def _sample_steps(runs: Runs, index, first, step, last: np.ndarray) -> np.ndarray:
    """The samples in (t_old, last] of each member's step, all at once: one (member,
    sample) pair per sample to fill, from ``first`` on; returns the next to fill."""
    T = runs.time
    stop = np.searchsorted(T, last, side="right")
    counts = np.maximum(stop - first, 0)
    if counts.any():
        pair = np.repeat(np.arange(index.size), counts)
        offset = np.arange(pair.size) - np.repeat(np.cumsum(counts) - counts, counts)
        k = first[pair] + offset
        t_old, h, y_old, Q = step
        values = dopri.dense(T[k], t_old[pair], h[pair], y_old[:, pair], Q[:, :, pair])
        runs.samples[k, :, index[pair]] = values.T
    return np.maximum(first, stop)
