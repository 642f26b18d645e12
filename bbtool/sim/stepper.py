"""One driver for the fixed-step engines: a stepper takes the batch one step, the driver does
the rest.

A *stepper* (like scipy's ``OdeSolver``) owns the state of a batch of members and its
stepping: :meth:`Stepper.step` takes every column from t to t + h, after which the
stepper holds the step's ends ``y0``, ``y1`` (the rows the divergence criterion and the
window read, shape (n, M)) and gives their slopes ``f0``, ``f1`` on demand
(:meth:`Stepper.slopes`): the step's dense output is the cubic Hermite interpolant of
those ends (:func:`hermite`).  Two steppers run through :func:`run_fixed_steps`:

* the rig's closed loop, one classical RK4 step (:func:`rk4_step`) per input interval
  (:func:`bbtool.sim.fixed_step.simulate_on_grid`);
* the sampled-data loop, the plant's RK4 substeps under the held torque and the discrete
  update at the ticks (:func:`bbtool.loops.sampled.simulate_sampled_batch`).

The driver owns what they share: the outputs sampled at the sample times on the dense
output (:class:`OutputRecord`), the members' exits (the cheap test of :class:`StepBound`,
then the exact crossing on the interpolant, or the step's end for a stepper that stops at
step ends), a member's stop (its final time, state, outputs and divergence sentence), the
settling window's bounds between the samples
(:meth:`bbtool.sim.window.WindowPeaks.hermite_step`) and the compaction of the batch
(:func:`bbtool.sim.members.compaction_due`).  Every operation on the batch is element by
element, so a member's result does not depend on the rest of its batch.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from scipy.optimize import brentq

from ..base.errors import ParameterError
from .divergence import DivergenceCriterion, divergence_sentence, first_exit_of_rows
from .members import FIXED_STEP_COMPACT_FRACTION, compaction_due
from .result import BatchResponse

__all__ = [
    "Stepper",
    "OutputRecord",
    "InputRows",
    "StepBound",
    "hermite",
    "rk4_step",
    "interpolate_inputs",
    "run_fixed_steps",
]


def hermite(s, h: float, y0, f0, y1, f1):
    """The cubic Hermite interpolant of one step at the fraction s in [0, 1] of it.

    Parameters
    ----------
    s : float or ndarray
        The fraction of the step.
    h : float
        Step size [s].
    y0, f0, y1, f1 : ndarray
        The states at the step's ends and their time derivatives (per second).

    Returns
    -------
    ndarray
        The interpolated states, shaped like ``y0``.
    """
    s2 = s * s
    s3 = s2 * s
    return (
        (2 * s3 - 3 * s2 + 1) * y0
        + (s3 - 2 * s2 + s) * h * f0
        + (-2 * s3 + 3 * s2) * y1
        + (s3 - s2) * h * f1
    )


def rk4_step(f_mid, f_end, h: float, y, f0, work, out):
    """One classical Runge-Kutta step of order 4, in place:
    y + h/6 (k1 + 2 k2 + 2 k3 + k4), k1 = ``f0``.

    Parameters
    ----------
    f_mid, f_end : callable
        ``f(state, out)``: the derivative at the step's midpoint and at its end, written
        into ``out`` (the step's time and inputs are the caller's).
    h : float
        Step size [s].
    y, f0 : ndarray, shape (n, M)
        The states at the step's start and their derivative there.
    work : sequence of 4 ndarray, shape (n, M)
        Scratch; the second holds k2 afterwards (free for the caller).
    out : ndarray, shape (n, M)
        The states at the step's end.

    Returns
    -------
    ndarray
        ``out``.
    """
    S, K2, K3, K4 = work
    np.multiply(f0, 0.5 * h, out=S)
    S += y
    f_mid(S, K2)
    np.multiply(K2, 0.5 * h, out=S)
    S += y
    f_mid(S, K3)
    np.multiply(K3, h, out=S)
    S += y
    f_end(S, K4)
    np.add(K2, K3, out=S)
    S *= 2.0
    S += f0
    S += K4
    S *= h / 6.0
    return np.add(y, S, out=out)


class Stepper(Protocol):
    """What :func:`run_fixed_steps` asks of a stepper (columns: the members still in the batch).

    Attributes
    ----------
    exact_exit : bool
        Whether a member leaves at the crossing on the step's interpolant (else at the end
        of the step whose end fails the criterion).
    carry : bool
        Whether a step starts with the previous step's end and slope (the window's bound).
    y0, y1 : ndarray, shape (n, M)
        The last step's ends (before the first step, ``y1``: the states at the start).
    """

    exact_exit: bool
    carry: bool
    y0: np.ndarray
    y1: np.ndarray

    def step(self, j: int, t: float, h: float, t_new: float) -> None:
        """Take every column over step ``j``.

        Parameters
        ----------
        j : int
            The step's index.
        t, h, t_new : float
            Its start, size and end [s].
        """

    def slopes(self) -> tuple[np.ndarray, np.ndarray]:
        """The time derivatives of ``y0`` and ``y1`` on the last step.

        Returns
        -------
        tuple of ndarray
            ``(f0, f1)``, each (n, M).
        """

    def outputs(self, t: float, y: np.ndarray, columns, sample) -> np.ndarray:
        """The outputs at ``t`` of some columns in the states ``y``.

        Parameters
        ----------
        t : float
            The time [s], within the last step (or its start before the first).
        y : ndarray, shape (n, K)
            The states of the columns.
        columns : ndarray of int or None
            The columns (None: all).
        sample : int or None
            The index of ``t`` among the sample times, if it is one.

        Returns
        -------
        ndarray, shape (noutputs, K)
            The outputs.
        """

    def state(self, columns: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The full states of ``columns`` whose watched rows are ``y``.

        Parameters
        ----------
        columns : ndarray of int
            The columns.
        y : ndarray, shape (n, K)
            Their watched rows.

        Returns
        -------
        ndarray, shape (nstates, K)
            Their states.
        """

    def select(self, keep: np.ndarray) -> None:
        """Keep the columns where ``keep`` holds.

        Parameters
        ----------
        keep : ndarray of bool, shape (M,)
            The columns kept.
        """


class OutputRecord:
    """What :func:`run_fixed_steps` keeps of the sampled outputs: all of them (the default).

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

    def select(self, keep: np.ndarray) -> None:
        """From now on give only the columns where ``keep`` holds (of those given so far).

        Parameters
        ----------
        keep : ndarray of bool
            One per column given so far.
        """
        if self._rows is not None:
            self._rows = self._rows[:, :, keep]
            if self._last is not None:
                self._last = self._last[:, keep]
        self._columns = np.flatnonzero(keep) if self._columns is None else self._columns[keep]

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


def run_fixed_steps(
    stepper: Stepper,
    res: BatchResponse,
    starts: np.ndarray,
    ends: np.ndarray,
    criterion: DivergenceCriterion,
    record,
    window=None,
    sizes: np.ndarray | None = None,
) -> BatchResponse:
    """Run a batch through its steps: samples, exits, stops, window bounds, compaction.

    Step j goes from ``starts[j]`` to ``ends[j]``, of size ``sizes[j]``; a sample time
    falls in the step where starts[j] <= t < ends[j] (the last step also takes the samples
    at or after its end) and is taken on the step's cubic Hermite interpolant (its ends
    exactly at the step's ends).  A member that stops exactly at a sample time not yet
    taken has its final outputs there.

    Parameters
    ----------
    stepper : Stepper
        The batch at ``starts[0]``, its columns the members of ``res`` in order.
    res : BatchResponse
        The result to fill in (:meth:`BatchResponse.unfinished`).
    starts, ends : ndarray, shape (S,)
        The steps' starts and ends [s].
    criterion : DivergenceCriterion
        The limits of a meaningful state.
    record : object
        Receives the samples (:class:`OutputRecord`).
    window : WindowPeaks, optional
        The settling window's running maxima (:class:`bbtool.sim.window.WindowPeaks`).
    sizes : ndarray, shape (S,), optional
        The steps' sizes [s] (default ends - starts; steps given by their size end at
        start + size, within rounding of ``ends``).

    Returns
    -------
    BatchResponse
        ``res``, its stops, final states and outputs, ``nsteps`` and the window's peaks
        filled in (``outputs`` is the record's caller's to set).
    """
    T = res.time
    nb = len(res)
    active = np.arange(nb)
    t0 = float(starts[0])
    # a member whose initial state is not meaningful stops at once
    bad = ~criterion.inside(stepper.y1)
    if bad.any():
        columns = np.flatnonzero(bad)
        _stop(res, stepper, criterion, active, columns, t0, stepper.y1[:, columns],
              stepper.y1[:, columns])
        active = active[~bad]
        stepper.select(~bad)
    sizes = ends - starts if sizes is None else sizes
    first_window = ends.size
    if window is not None:  # the nominal on the steps that reach into the window
        first_window = int(np.searchsorted(ends, window.start, side="right"))
        table = window.nominal_table(starts[first_window:], sizes[first_window:])
    stops = np.searchsorted(T, ends, side="left")  # samples before each step's end
    stops[-1] = T.size
    alive = np.ones(active.size, dtype=bool)
    n_alive = active.size
    bound = StepBound(criterion, stepper.y1)
    next_sample = 0
    with np.errstate(all="ignore"):
        for j, (t, t_new, h, stop) in enumerate(zip(starts.tolist(), ends.tolist(),
                                                    sizes.tolist(), stops.tolist(), strict=True)):
            if not n_alive:
                break
            stepper.step(j, t, h, t_new)
            y0, y1 = stepper.y0, stepper.y1
            everyone = n_alive == alive.size
            crossing = {}
            reach = h if stepper.exact_exit else 0.0
            for i in bound.suspects(y1, reach, alive, everyone):
                if stepper.exact_exit:
                    root = _exit_time(criterion, t, h, t_new, y0[:, i], y1[:, i], stepper, i)
                    if root is not None:
                        crossing[i] = root
                elif not criterion.inside(y1[:, i]):
                    crossing[i] = t_new
            if j >= first_window:  # the errors between the samples, on the interpolant
                column = j - first_window
                f0, f1 = stepper.slopes()
                window.hermite_step(active, None if everyone else alive, t, h,
                                    (y0, f0, y1, f1), [a[..., column : column + 1] for a in table],
                                    carry=stepper.carry)
            for k in range(next_sample, stop):
                s = (T[k] - t) / h
                if s == 0.0:
                    y = y0
                elif (s == 1.0 or T[k] == t_new) and not crossing:  # the step's end itself
                    y = y1
                else:
                    f0, f1 = stepper.slopes()
                    y = hermite(s, h, y0, f0, y1, f1)
                values = stepper.outputs(float(T[k]), y, None, k)
                for i, root in crossing.items():
                    if T[k] > root:
                        values[:, i] = np.nan
                if everyone:
                    record.sample(k, active, values)
                else:
                    record.sample(k, active[alive], values[:, alive])
            next_sample = max(next_sample, stop)
            if not crossing:
                continue
            for i, root in sorted(crossing.items()):
                y = at = y1[:, i : i + 1]
                if stepper.exact_exit:  # on the interpolant (why: the end, if not finite)
                    f0, f1 = stepper.slopes()
                    y = hermite((root - t) / h, h, y0[:, i], f0[:, i], y1[:, i], f1[:, i])[:, None]
                    at = at if not np.isfinite(at).all() else y
                outputs = _stop(res, stepper, criterion, active, np.array([i]), root, y, at)
                if next_sample < T.size and T[next_sample] == root:  # a sample at the stop
                    record.sample(next_sample, active[[i]], outputs)
            alive[list(crossing)] = False
            n_alive -= len(crossing)
            if compaction_due(alive.size - n_alive, alive.size, FIXED_STEP_COMPACT_FRACTION):
                active = active[alive]
                stepper.select(alive)
                bound = StepBound(criterion, stepper.y1)
                alive = np.ones(active.size, dtype=bool)
    if n_alive:
        columns = np.flatnonzero(alive)
        y = stepper.y1[:, columns]
        res.final_states[active[columns]] = stepper.state(columns, y).T
        res.final_outputs[active[columns]] = stepper.outputs(float(T[-1]), y, columns,
                                                             T.size - 1).T
    res.nsteps = np.minimum(np.searchsorted(np.append(starts[0], ends), res.final_time),
                            ends.size)
    if window is not None:
        res.window_peaks, res.window_peak_times = window.peak, window.when
    return res


def _stop(res, stepper, criterion, active, columns, t, y, at) -> np.ndarray:
    """Members ``active[columns]`` stop at ``t`` [s] in the states ``y`` (watched rows, one
    column each; ``at``: the states that say why); their outputs there are returned."""
    outputs = stepper.outputs(t, y, columns, None)
    states = stepper.state(columns, y)
    for c, i in enumerate(columns.tolist()):
        j = active[i]
        res.diverged[j], res.diverged_at[j], res.final_time[j] = True, t, t
        res.divergence[j] = divergence_sentence(t, criterion.cause(at[:, c]))
        res.final_states[j] = states[:, c]
        res.final_outputs[j] = outputs[:, c]
    return outputs


def _exit_time(criterion, t, h, t_new, y0, y1, stepper, i) -> float | None:
    """The first time [s] the step's interpolant of column ``i`` reaches a limit, within or
    at its end; None if it stays inside."""
    f0, f1 = (f[:, i] for f in stepper.slopes())
    ends_inside = bool(criterion.inside(y1))
    x = _hermite_exit(criterion, h, y0, f0, y1, f1)
    if ends_inside and math.isnan(x):
        return None
    end = t_new if math.isnan(x) else min(t + x * h, t_new)
    g = _StepMargin(criterion, t, h, y0, f0, y1, f1)
    if not (math.isfinite(g(end)) and g(t) > 0):
        return end
    if g(end) <= 0:
        return brentq(g, t, end, xtol=1e-12)
    return end  # the polynomial's root, a few ulp inside by rounding


class StepBound:
    """Which live columns may have left the domain of the divergence criterion during a
    step: a cheap test that never misses one, whose suspects :func:`run_fixed_steps`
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
            Step size [s] (0: only the ends are tested).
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
    same order as :func:`hermite` and :meth:`DivergenceCriterion.margin`, -inf where a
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
