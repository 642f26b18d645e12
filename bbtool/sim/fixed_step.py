"""Closed loops driven by sampled exogenous inputs, integrated step by step on the input grid.

An input given by samples every ``dt`` seconds and joined linearly (measurement noise,
see :mod:`bbtool.loops.rig`) puts a kink into the right-hand side at every sample: an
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

A step costs a few dozen numpy calls whatever the batch size, so large batches
(thousands of Monte Carlo runs) amortize that per-step overhead: the stages work in
buffers allocated once, a rig loop's right-hand side is evaluated in place
(:class:`bbtool.sim.inplace.InPlaceRHS`, generated from the blocks), a diverged
member stays in its column (ignored) until the batch compacts
(:func:`bbtool.sim.members.compaction_due`), and the
inputs may be streamed (a callable giving blocks of samples) and the samples handed to
a ``record`` that keeps only what its caller needs.  Every operation on the batch is
element by element, so a member's result does not depend on the rest of its batch.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from ..base.errors import ParameterError
from ..base.validate import number_array
from .divergence import (
    THETA_LIMIT,
    DivergenceCriterion,
    criterion_of,
    divergence_sentence,
    first_exit_of_rows,
)
from .members import FIXED_STEP_COMPACT_FRACTION, compaction_due
from .result import BatchResponse

__all__ = ["OutputRecord", "InputRows", "StepBound", "interpolate_inputs", "simulate_on_grid"]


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


class OutputRecord:
    """What :func:`simulate_on_grid` keeps of the sampled outputs: all of them (the default).

    A record receives every sample as it is computed, ``sample(k, members, values)`` with
    ``values`` of shape (len(output_names), len(members)) for the members ``members`` (indices
    into the batch) at ``timepts[k]``; pass another object with that method to keep less
    (e.g. running maxima) and stream the rest.

    Parameters
    ----------
    nb : int
        Number of members B.
    nout : int
        Number of outputs.
    nsamples : int
        Number of sample times.
    """

    def __init__(self, nb: int, nout: int, nsamples: int) -> None:
        self.outputs = np.full((nb, nout, nsamples), np.nan)

    def sample(self, k: int, members: np.ndarray, values: np.ndarray) -> None:
        """Keep the outputs of ``members`` at sample ``k``.

        Parameters
        ----------
        k : int
            Sample index.
        members : ndarray of int
            Positions of the members in the batch.
        values : ndarray, shape (noutputs, len(members))
            Their outputs, in the loop's output units.
        """
        self.outputs[members, :, k] = values.T


class InputRows:
    """The input samples in increasing order: an array (M, ninputs, B), or a stream.

    A stream is a callable ``rows(k0, k1)`` giving the samples k0 .. k1 - 1, shape
    (k1 - k0, ninputs, B); it is asked for consecutive blocks of at most ``block`` rows,
    so that only one block is held at a time.  :meth:`select` keeps only some members'
    columns, once per block rather than at every step.

    Parameters
    ----------
    inputs : ndarray or callable
        The samples (M, ninputs, B), or a stream ``rows(k0, k1)``.
    count : int
        Number of samples M.
    ninputs : int
        Number of inputs.
    nb : int
        Number of members B.
    block : int
        Rows asked of a stream at a time.
    """

    def __init__(self, inputs, count: int, ninputs: int, nb: int, block: int = 256) -> None:
        self.count, self.shape, self.block = count, (ninputs, nb), block
        self._columns = None  # the members kept (indices into the B columns), None: all
        self._last = None  # the last row of the previous block of a stream
        if callable(inputs):
            self._source, self._rows, self._start, self._end = inputs, None, 0, 0
            return
        U = np.asarray(inputs, dtype=float)
        if U.ndim == 2:
            U = np.broadcast_to(U[:, :, None], (*U.shape, nb))
        if U.shape != (count, ninputs, nb):
            raise ParameterError(
                f"inputs must have shape ({count}, {ninputs}, {nb}), got {U.shape}"
            )
        self._source, self._rows, self._start, self._end = None, U, 0, count

    def select(self, columns: np.ndarray) -> None:
        """From now on give only the columns ``columns`` (indices into the B members).

        Parameters
        ----------
        columns : ndarray of int
            The members kept.
        """
        if self._rows is not None:
            keep = columns if self._columns is None else np.searchsorted(self._columns, columns)
            self._rows = self._rows[:, :, keep]
            if self._last is not None:
                self._last = self._last[:, keep]
        self._columns = np.asarray(columns)

    def pair(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Samples k and k + 1, each of shape (ninputs, members); k never decreases.

        Parameters
        ----------
        k : int
            Sample index.

        Returns
        -------
        tuple of (ndarray, ndarray)
            Samples k and k + 1.
        """
        while k + 1 >= self._end:
            stop = min(self._end + self.block, self.count)
            fresh = np.asarray(self._source(self._end, stop), dtype=float)
            if fresh.shape != (stop - self._end, *self.shape):
                raise ParameterError(
                    f"the input stream gave shape {fresh.shape} for rows {self._end}..{stop - 1}, "
                    f"expected {(stop - self._end, *self.shape)}"
                )
            if self._columns is not None:
                fresh = fresh[:, :, self._columns]
            self._last = None if self._rows is None else self._rows[-1]
            self._rows, self._start, self._end = fresh, self._end, stop
        return self._row(k), self._row(k + 1)

    def _row(self, k: int) -> np.ndarray:
        if k == self._start - 1 and self._source is not None:
            return self._last  # the last row of the previous block
        return self._rows[k - self._start]


def interpolate_inputs(lo: np.ndarray, hi: np.ndarray, w: float, out: np.ndarray) -> np.ndarray:
    """lo + w (hi - lo): the input joined linearly between two samples (w in [0, 1]).

    Parameters
    ----------
    lo, hi : ndarray
        The samples before and after.
    w : float
        The weight of ``hi``, 0 to 1.
    out : ndarray
        The result, shaped like ``lo``.

    Returns
    -------
    ndarray
        ``out``.
    """
    if w == 0.0:
        return lo
    if w == 1.0:
        return hi
    if w == 0.5:
        np.add(lo, hi, out=out)
        out *= 0.5
        return out
    np.subtract(hi, lo, out=out)
    out *= w
    out += lo
    return out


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
    record=None,
) -> BatchResponse:
    """Integrate a batch of closed loops with RK4, one step per input interval.

    Parameters
    ----------
    loop : InterconnectedSystem
        A loop with external inputs (e.g. :func:`bbtool.loops.rig.rig_loop`) whose first four
        states are the plant's; evaluated by its :func:`bbtool.sim.fused.fuse` plan, or, for
        a loop whose blocks have kernels, by :class:`bbtool.sim.inplace.InPlaceRHS`.
    timepts : array_like, shape (N,)
        Sample times [s], increasing, within the input grid.
    initial_states : array_like, shape (B, nstates)
    input_times : array_like, shape (M,)
        The input grid [s] (equally spaced or not), spanning ``timepts``; the steps.
    inputs : array_like or callable
        Each member's input samples, time first, linear in between: shape
        (M, ninputs, B), or (M, ninputs) for one set for all members; or a callable
        ``rows(k0, k1)`` returning samples k0 .. k1 - 1 of shape (k1 - k0, ninputs, B),
        asked for consecutive blocks (the inputs are then never all in memory).
    member_params : dict, optional
        Block parameters; a value that is an array of shape (B,) is per member.
    output_names : sequence of str, optional
        The outputs to sample (default all of the loop's).
    theta_limit, beam_length, r_limit : float
        The divergence criterion (:mod:`bbtool.sim.divergence`), as in
        :func:`bbtool.loops.diagram.simulate`: beam half-length default the loop's plant's.
    record : object, optional
        Receives the samples (see :class:`OutputRecord`, the default, whose array is the
        result's ``outputs``); with another record ``outputs`` is None.

    Returns
    -------
    bbtool.sim.result.BatchResponse
        ``nsteps``: each member's steps up to its end (or divergence); no ``states``.
    """
    from .fused import fused

    plan = fused(loop).plan
    T = number_array(timepts, "timepts", parameter="timepts")
    grid = number_array(input_times, "input_times", parameter="input_times")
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
    rows_in = InputRows(inputs, grid.size, plan.ninputs, nb)
    labels = list(plan.loop.output_labels)
    names = tuple(labels if output_names is None else output_names)
    rows = [labels.index(name) for name in names]
    params = {**plan.loop.params, **(member_params or {})}
    per_member = {k for k, v in params.items() if isinstance(v, np.ndarray)}
    full_record = record is None
    if full_record:
        record = OutputRecord(nb, len(names), T.size)

    # the steps: the input grid cut to [T[0], T[-1]]; step j lies in grid interval cell[j]
    inner = grid[(grid > T[0]) & (grid < T[-1])]
    steps = np.concatenate([[T[0]], inner, [T[-1]]])
    cells = np.clip(np.searchsorted(grid, steps[:-1], side="right") - 1, 0, grid.size - 2)

    res = BatchResponse.unfinished(T, names, nb, n)
    res.sysname, res.state_labels = plan.loop.name, list(plan.loop.state_labels)
    diverged, diverged_at, divergence = res.diverged, res.diverged_at, res.divergence
    final_time, final_states, final_outputs = res.final_time, res.final_states, res.final_outputs

    def params_of(members: np.ndarray) -> dict:
        return {**params, **{k: params[k][members] for k in per_member}}

    def outputs_at(t: float, Y: np.ndarray, u: np.ndarray, local: dict) -> np.ndarray:
        with np.errstate(all="ignore"):
            return plan.output(t, Y, u, local)[rows]

    def weight(t: float, k: int) -> float:
        return float((t - grid[k]) / (grid[k + 1] - grid[k]))

    criterion = criterion_of(loop, r_limit if beam_length is None else beam_length, theta_limit)

    def margin(Y: np.ndarray) -> np.ndarray:
        return np.where(np.isfinite(Y).all(axis=0), criterion.margin(Y), -np.inf)

    cause = criterion.cause

    # Columns of the batch: member active[i]; a member that diverged stays in its column
    # (alive False, its values ignored) until the batch is compacted (compaction_due).
    active = np.arange(nb)
    Y = X0.T.copy()
    lo, hi = rows_in.pair(int(cells[0]))
    u0 = interpolate_inputs(lo, hi, weight(T[0], int(cells[0])), np.empty(lo.shape))
    bad = ~(margin(Y) > 0)
    if bad.any():
        for j in np.flatnonzero(bad):
            diverged[j], diverged_at[j], final_time[j] = True, T[0], T[0]
            divergence[j] = divergence_sentence(T[0], cause(Y[:, j]))
            final_states[j] = Y[:, j]
        final_outputs[bad] = outputs_at(T[0], Y[:, bad], u0[:, bad], params_of(active[bad])).T
        active, Y = active[~bad], Y[:, ~bad]
        rows_in.select(active)
    alive = np.ones(active.size, dtype=bool)
    n_alive = active.size
    local = params_of(active) if per_member else params
    f = _right_hand_side(plan, loop, local, T[0], Y)
    if active.size:
        record.sample(0, active, outputs_at(T[0], Y, u0[:, active], local))
    F = np.empty_like(Y)
    buffers = [np.empty_like(Y) for _ in range(5)]
    u_buffers = [np.empty((plan.ninputs, active.size)) for _ in range(3)]
    inside = StepBound(criterion, Y)
    window, nominal = _window_peaks(plan, {**plan.loop.params, **{
        k: v for k, v in params.items() if k not in per_member}}, T, nb, steps)
    first_in_window = steps.size - 1 - (0 if nominal is None else nominal[0].shape[2])
    if active.size:
        f(T[0], Y, u0[:, active] if active.size < nb else u0, F)
    next_sample = 1
    stops = np.searchsorted(T, steps[1:], side="right").tolist()  # samples up to each step
    with np.errstate(all="ignore"):
        for step, (t, t_new, k, stop) in enumerate(zip(
            steps[:-1].tolist(), steps[1:].tolist(), cells.tolist(), stops, strict=True
        )):
            if not n_alive:
                break
            h = t_new - t
            lo, hi = rows_in.pair(k)
            u_mid = interpolate_inputs(lo, hi, weight(t + 0.5 * h, k), u_buffers[0])
            u_end = interpolate_inputs(lo, hi, weight(t_new, k), u_buffers[1])
            S, K2, K3, K4, Y_new = buffers
            np.multiply(F, 0.5 * h, out=S)
            S += Y
            f(t + 0.5 * h, S, u_mid, K2)
            np.multiply(K2, 0.5 * h, out=S)
            S += Y
            f(t + 0.5 * h, S, u_mid, K3)
            np.multiply(K3, h, out=S)
            S += Y
            f(t_new, S, u_end, K4)
            np.add(K2, K3, out=S)
            S *= 2.0
            S += F
            S += K4
            S *= h / 6.0
            np.add(Y, S, out=Y_new)
            F_new = K2  # free again: the derivative at the step's end
            f(t_new, Y_new, u_end, F_new)
            crossing = {}
            for i in inside.suspects(Y_new, h, alive, n_alive == alive.size):
                # the first time the step's interpolant reaches a limit, within or at its end
                ends_inside = margin(Y_new[:, i : i + 1])[0] > 0
                x = _hermite_exit(criterion, h, Y[:, i], F[:, i], Y_new[:, i], F_new[:, i])
                if ends_inside and math.isnan(x):
                    continue
                end = t_new if math.isnan(x) else min(t + x * h, t_new)
                g = _StepMargin(criterion, t, h, Y[:, i], F[:, i], Y_new[:, i], F_new[:, i])
                if not (math.isfinite(g(end)) and g(t) > 0):
                    crossing[i] = end
                elif g(end) <= 0:
                    crossing[i] = brentq(g, t, end, xtol=1e-12)
                else:  # the polynomial's root, a few ulp inside by rounding
                    crossing[i] = end
            if step >= first_in_window:  # the errors between the samples, on the interpolant
                column = step - first_in_window
                window.hermite_step(active, None if n_alive == alive.size else alive, t, h,
                                    (Y, F, Y_new, F_new),
                                    [a[..., column : column + 1] for a in nominal])
            everyone = n_alive == alive.size
            for j in range(next_sample, stop):
                s = (T[j] - t) / h
                u_j = interpolate_inputs(lo, hi, weight(T[j], k), u_buffers[2])
                # at a step's end (s == 1, no crossing) the interpolant is the new state
                state = Y_new if s == 1.0 and not crossing else _hermite(s, h, Y, F, Y_new, F_new)
                values = outputs_at(T[j], state, u_j, local)
                for i, root in crossing.items():
                    if T[j] > root:
                        values[:, i] = np.nan
                if everyone:
                    record.sample(j, active, values)
                else:
                    record.sample(j, active[alive], values[:, alive])
            next_sample = max(next_sample, stop)
            # rotate the buffers: the new state and derivative become the current ones
            buffers[1], buffers[4], Y, F = F, Y, Y_new, F_new
            if not crossing:
                continue
            for i, root in crossing.items():
                j = active[i]
                y0, f0 = buffers[4][:, i], buffers[1][:, i]  # the state at the step's start
                y = _hermite((root - t) / h, h, y0, f0, Y[:, i], F[:, i])
                diverged[j], diverged_at[j], final_time[j] = True, root, root
                at = Y[:, i] if not np.isfinite(Y[:, i]).all() else y  # (which limit)
                divergence[j] = divergence_sentence(root, cause(at))
                final_states[j] = y
                u_root = interpolate_inputs(lo[:, i], hi[:, i], weight(root, k),
                                            np.empty(plan.ninputs))
                final_outputs[j] = outputs_at(
                    root, y[:, None], u_root[:, None], params_of(active[[i]])
                )[:, 0]
                alive[i] = False
                n_alive -= 1
            if compaction_due(alive.size - n_alive, alive.size, FIXED_STEP_COMPACT_FRACTION):
                keep = alive
                active, Y, F, u_end = active[keep], Y[:, keep], F[:, keep], u_end[:, keep]
                rows_in.select(active)
                local = params_of(active) if per_member else params
                f = f.select(keep, local)
                buffers = [np.empty_like(Y) for _ in range(5)]
                u_buffers = [np.empty((plan.ninputs, active.size)) for _ in range(3)]
                inside = StepBound(criterion, Y)
                alive = np.ones(active.size, dtype=bool)
    if n_alive:
        final_states[active[alive]] = Y[:, alive].T
        final_outputs[active[alive]] = outputs_at(
            float(T[-1]), Y[:, alive], u_end[:, alive], params_of(active[alive])
        ).T
    res.outputs = record.outputs if full_record else None
    res.nsteps = np.searchsorted(steps, res.final_time, side="left")
    if window is not None:
        res.window_peaks, res.window_peak_times = window.peak, window.when
    return res


def _window_peaks(plan, params: dict, T: np.ndarray, nb: int, steps: np.ndarray):
    """The running maxima of the tracking errors over the settling window of ``T``
    (:class:`bbtool.sim.window.WindowPeaks`) and the nominal's interpolants on the steps
    that reach into it; (None, None) for a loop without the nominal among its outputs."""
    from ..base.convergence import ERROR_QUANTITIES, settling_times
    from .window import WindowPeaks

    labels = list(plan.loop.output_labels)
    if not all(name in labels for name in (*ERROR_QUANTITIES, *ERROR_QUANTITIES.values())):
        return None, None
    rows = [labels.index(name) for name in ERROR_QUANTITIES.values()]

    def nominal(times: np.ndarray) -> np.ndarray:
        zeros = np.zeros((plan.nstates, times.size)), np.zeros((plan.ninputs, times.size))
        return plan.sample_outputs(times, *zeros, params)[rows]

    window = WindowPeaks(nb, settling_times(T[0], T[-1])[0], nominal)
    first = max(int(np.searchsorted(steps, window.start, side="right")) - 1, 0)
    table = window.nominal_table(steps[first:-1], np.diff(steps[first:]))
    return window, table


class StepBound:
    """Which live columns may have left the domain of the divergence criterion during a
    step: a cheap test that never misses one, whose suspects :func:`simulate_on_grid`
    checks exactly.

    On a step's cubic Hermite interpolant, |y(s)| <= max(|y_0|, |y_1|) + (4/27) h (|f_0| +
    |f_1|) row by row (the weights of y_0, y_1 are nonnegative and sum to 1, those of h f_0
    and h f_1 are at most 4/27 in size), and r' = r_dot, theta' = theta_dot.  So a column
    with max(m_0, m_1) + (8/27) h max(w_0, w_1) < L stays inside over the whole step, where
    m = max(|r|, c |theta|), w = max(|r_dot|, c |theta_dot|) at either end, c = L /
    theta_limit rounded up (and the column's sum of states finite).

    Parameters
    ----------
    criterion : DivergenceCriterion
        The limits.
    Y : ndarray, shape (n, B)
        The states at the first step's start.
    """

    def __init__(self, criterion: DivergenceCriterion, Y: np.ndarray) -> None:
        self.criterion = criterion
        self.beam_length = criterion.beam_length
        # |theta| >= theta_limit must give c |theta| >= L after rounding
        c = criterion.beam_length / criterion.theta_limit
        while c * criterion.theta_limit < criterion.beam_length:
            c = math.nextafter(c, math.inf)
        self.scale = c
        size = Y.shape[1]
        self._m, self._w, self._m_new, self._w_new = np.empty((4, size))
        self._b = np.empty(size)
        self._ok = np.empty(size, dtype=bool)
        self._ends(Y, self._m, self._w)

    def _ends(self, Y: np.ndarray, m: np.ndarray, w: np.ndarray) -> None:
        """m = max(|r|, c |theta|) and w = max(|r_dot|, c |theta_dot|) of the states Y."""
        b = self._b
        for out, (i, j) in ((m, (0, 2)), (w, (1, 3))):
            np.abs(Y[i], out=out)
            np.abs(Y[j], out=b)
            b *= self.scale
            np.maximum(out, b, out=out)

    def suspects(self, Y: np.ndarray, h: float, alive: np.ndarray, everyone: bool) -> np.ndarray:
        """The columns that may have left during the step of size ``h`` [s] that ends in
        the states ``Y`` (the step's start: the previous call's end).

        Parameters
        ----------
        Y : ndarray, shape (n, B)
            The states at the step's end.
        h : float
            Step size [s].
        alive : ndarray of bool, shape (B,)
            The columns still going.
        everyone : bool
            Test every column (else only those ``alive``).

        Returns
        -------
        ndarray of int
            The suspect columns.
        """
        m, w, b, ok = self._m_new, self._w_new, self._b, self._ok
        self._ends(Y, m, w)
        np.maximum(w, self._w, out=self._w)
        self._w *= _HERMITE_REACH * h
        np.maximum(m, self._m, out=self._m)
        self._m += self._w  # (the bound over the step; NaN where r .. theta_dot are not)
        if Y.shape[0] > 4:  # the other states
            np.sum(Y[4:], axis=0, out=b)
            b *= 0.0  # NaN where a state is not finite, else +-0
            self._m += b
        np.less(self._m, self.beam_length, out=ok)
        if not everyone:
            ok |= ~alive
        np.logical_not(ok, out=ok)
        self._m, self._w, self._m_new, self._w_new = m, w, self._m, self._w
        return np.flatnonzero(ok)


#: 2 x 4/27, rounded up: the reach of the cubic Hermite interpolant beyond its ends, in
#: units of h max(|f_0|, |f_1|) (see :class:`StepBound`).
_HERMITE_REACH = math.nextafter(8.0 / 27.0, math.inf) * (1.0 + 1e-12)


def _hermite_exit(criterion, h, y0, f0, y1, f1) -> float:
    """The first fraction s of a step at which one member's cubic Hermite interpolant
    reaches |r| = L or |theta| = theta_limit (NaN if it does not): exactly, on the
    polynomial in s of rows r and theta."""
    a, b, c, d = y0[[0, 2]], h * f0[[0, 2]], y1[[0, 2]], h * f1[[0, 2]]
    coefficients = np.array([a, b, -3 * a - 2 * b + 3 * c - d, 2 * a + b - 2 * c + d])
    # (not numbers: NaN, the crossing is then the step's end)
    return first_exit_of_rows(coefficients, (criterion.beam_length, criterion.theta_limit))[0]


class _StepMargin:
    """The criterion's margin on one member's cubic Hermite interpolant of a step, as a
    function of time (for the root search): on plain floats, the same operations in the
    same order as :func:`_hermite` and :meth:`DivergenceCriterion.margin`, -inf where a
    state is not finite."""

    def __init__(self, criterion, t0, h, y0, f0, y1, f1) -> None:
        self.limits = criterion.beam_length, criterion.theta_limit
        self.t0, self.h = t0, h
        self.columns = list(zip(y0.tolist(), f0.tolist(), y1.tolist(), f1.tolist(), strict=True))

    def __call__(self, t: float) -> float:
        h = self.h
        s = (t - self.t0) / h
        s2 = s * s
        s3 = s2 * s
        c0, c1 = 2 * s3 - 3 * s2 + 1, (s3 - 2 * s2 + s) * h
        c2, c3 = -2 * s3 + 3 * s2, (s3 - s2) * h
        y = [c0 * y0 + c1 * f0 + c2 * y1 + c3 * f1 for y0, f0, y1, f1 in self.columns]
        if not all(map(math.isfinite, y)):
            return -math.inf
        beam_length, theta_limit = self.limits
        return min(beam_length - abs(y[0]), theta_limit - abs(y[2]))


class _PlanRHS:
    """The right-hand side from the loop's fused plan: ``f(t, Y, u, out)``."""

    def __init__(self, plan, params: dict) -> None:
        self.plan, self.params = plan, params

    def __call__(self, t, Y, u, out):
        out[...] = self.plan.rhs(t, Y, u, self.params)
        return out

    def select(self, keep, params: dict):
        return _PlanRHS(self.plan, params)


class _KernelRHS:
    """:class:`bbtool.sim.inplace.InPlaceRHS` with the interface of :class:`_PlanRHS`."""

    def __init__(self, kernel) -> None:
        self.kernel = kernel

    def __call__(self, t, Y, u, out):
        return self.kernel(t, Y, u, out)

    def select(self, keep, params: dict):
        self.kernel.select(keep)
        return self


def _right_hand_side(plan, loop, params: dict, t0: float, Y: np.ndarray):
    """The in-place evaluation generated from the loop's blocks, else the plan."""
    from .inplace import in_place_rhs

    kernel = in_place_rhs(plan, params, Y.shape[1]) if Y.shape[1] else None
    return _PlanRHS(plan, params) if kernel is None else _KernelRHS(kernel)
