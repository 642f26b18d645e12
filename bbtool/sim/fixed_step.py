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
member stays in its column (ignored) until the batch compacts, and the inputs may be
streamed (a callable giving blocks of samples) and the samples handed to a ``record``
that keeps only what its caller needs.  The loop is one stepper (:class:`RigStepper`) of
the fixed-step driver :func:`bbtool.sim.stepper.run_fixed_steps`, which owns the samples,
the exits, the stops, the window and the compaction.
"""

from __future__ import annotations

import numpy as np

from ..base.errors import ParameterError
from ..base.validate import number_array
from .divergence import THETA_LIMIT, criterion_of
from .result import BatchResponse
from .stepper import InputRows, OutputRecord, interpolate_inputs, rk4_step, run_fixed_steps

__all__ = ["RigStepper", "simulate_on_grid"]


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
    labels = list(plan.loop.output_labels)
    names = tuple(labels if output_names is None else output_names)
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
    criterion = criterion_of(loop, r_limit if beam_length is None else beam_length, theta_limit)
    stepper = RigStepper(plan, loop, params, per_member, [labels.index(name) for name in names],
                         InputRows(inputs, grid.size, plan.ninputs, nb), grid, cells, X0.T.copy(),
                         float(T[0]))  # fmt: skip
    window = _window_peaks(plan, {k: v for k, v in params.items() if k not in per_member}, T, nb)
    run_fixed_steps(stepper, res, steps[:-1], steps[1:], criterion, record, window)
    res.outputs = record.outputs if full_record else None
    return res


class RigStepper:
    """A batch of a loop with sampled inputs, one classical RK4 step per input interval
    (the :class:`bbtool.sim.stepper.Stepper` of :func:`simulate_on_grid`): the inputs joined
    linearly between their samples, the right-hand side evaluated in place where the loop's
    blocks allow it; its dense output is every state's cubic Hermite interpolant.

    Parameters
    ----------
    plan : FusedPlan
        The loop's fused evaluation plan.
    loop : InterconnectedSystem
        The loop.
    params : dict
        Block parameters; those named in ``per_member`` are arrays (B,).
    per_member : set of str
        The parameters that differ from member to member.
    rows : list of int
        The rows of the loop's outputs sampled.
    inputs : InputRows
        The input samples.
    grid : ndarray, shape (M,)
        The input grid [s].
    cells : ndarray of int
        The grid interval of each step.
    Y : ndarray, shape (nstates, B)
        The states at ``t0``.
    t0 : float
        The first step's start [s].
    """

    exact_exit = True
    carry = True

    def __init__(self, plan, loop, params, per_member, rows, inputs, grid, cells, Y, t0) -> None:
        self.plan, self.loop, self.rows, self.inputs = plan, loop, rows, inputs
        self.grid, self.cells = grid, cells.tolist()
        self.per_member = per_member
        self.params = params
        self.y1, self.f1 = Y, None
        self.y0, self.f0 = Y, None
        self.cell = self.cells[0]
        self.lo, self.hi = inputs.pair(self.cell)
        self.t = t0
        self.f = None
        self.u_work = [np.empty(self.lo.shape) for _ in range(3)]

    def _weight(self, t: float) -> float:
        k = self.cell
        return float((t - self.grid[k]) / (self.grid[k + 1] - self.grid[k]))

    def _start(self) -> None:
        """The right-hand side and the work arrays for the columns kept at the first step."""
        Y = self.y1
        self.f = _right_hand_side(self.plan, self.loop, self.params, self.t, Y)
        self.work = [np.empty_like(Y) for _ in range(5)]
        self.f1 = np.empty_like(Y)
        if Y.shape[1]:
            u0 = interpolate_inputs(self.lo, self.hi, self._weight(self.t), self.u_work[2])
            self.f(self.t, Y, u0, self.f1)

    def step(self, j: int, t: float, h: float, t_new: float) -> None:
        """One RK4 step of every column from ``t`` to ``t_new`` [s].

        Parameters
        ----------
        j : int
            The step's index.
        t, h, t_new : float
            Its start, size and end [s].
        """
        if self.f is None:
            self._start()
        elif self.f0 is not None:  # the last step's start is free: its arrays become work
            self.work[1], self.work[4] = self.f0, self.y0
        self.y0, self.f0 = self.y1, self.f1
        self.cell = k = self.cells[j]
        self.lo, self.hi = self.inputs.pair(k)
        f, work = self.f, self.work
        u_mid = interpolate_inputs(self.lo, self.hi, self._weight(t + 0.5 * h), self.u_work[0])
        u_end = interpolate_inputs(self.lo, self.hi, self._weight(t_new), self.u_work[1])
        t_mid = t + 0.5 * h

        def f_mid(S, out):
            f(t_mid, S, u_mid, out)

        def f_end(S, out):
            f(t_new, S, u_end, out)

        self.y1 = rk4_step(f_mid, f_end, h, self.y0, self.f0, work[:4], work[4])
        self.f1 = work[1]  # free again: the derivative at the step's end
        f(t_new, self.y1, u_end, self.f1)

    def slopes(self) -> tuple[np.ndarray, np.ndarray]:
        """The derivatives at the last step's ends.

        Returns
        -------
        tuple of ndarray
            ``(f0, f1)``, each (nstates, M).
        """
        return self.f0, self.f1

    def outputs(self, t: float, y: np.ndarray, columns, sample) -> np.ndarray:
        """The sampled outputs at ``t`` [s] of the states ``y`` of ``columns`` (None: all).

        Parameters
        ----------
        t : float
            The time [s], in the current step.
        y : ndarray, shape (nstates, K)
            The states.
        columns : ndarray of int or None
            Their columns.
        sample : int or None
            Unused (the outputs are functions of the time).

        Returns
        -------
        ndarray, shape (noutputs, K)
            The outputs.
        """
        u = interpolate_inputs(self.lo, self.hi, self._weight(t), self.u_work[2])
        params = self.params
        if columns is not None:
            u = u[:, columns]
            params = {**params, **{k: params[k][columns] for k in self.per_member}}
        with np.errstate(all="ignore"):
            return self.plan.output(t, y, u, params)[self.rows]

    def state(self, columns: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The full states of ``columns``: ``y`` itself.

        Parameters
        ----------
        columns : ndarray of int
            The columns.
        y : ndarray, shape (nstates, K)
            Their states.

        Returns
        -------
        ndarray
            ``y``.
        """
        return y

    def select(self, keep: np.ndarray) -> None:
        """Keep the columns where ``keep`` holds.

        Parameters
        ----------
        keep : ndarray of bool, shape (M,)
            The columns kept.
        """
        self.inputs.select(keep)
        self.lo, self.hi = self.lo[:, keep], self.hi[:, keep]
        self.params = {**self.params, **{k: self.params[k][keep] for k in self.per_member}}
        self.y1 = self.y1[:, keep]
        self.u_work = [np.empty(self.lo.shape) for _ in range(3)]
        if self.f is None:  # before the first step
            self.y0 = self.y1
            return
        self.f1 = self.f1[:, keep]
        self.y0 = self.f0 = None
        self.f = self.f.select(keep, self.params)
        self.work = [np.empty_like(self.y1) for _ in range(5)]


def _window_peaks(plan, params: dict, T: np.ndarray, nb: int):
    """The running maxima of the tracking errors over the settling window of ``T``
    (:class:`bbtool.sim.window.WindowPeaks`); None for a loop without the nominal among
    its outputs."""
    from ..base.convergence import ERROR_QUANTITIES, settling_times
    from .window import WindowPeaks

    labels = list(plan.loop.output_labels)
    if not all(name in labels for name in (*ERROR_QUANTITIES, *ERROR_QUANTITIES.values())):
        return None
    rows = [labels.index(name) for name in ERROR_QUANTITIES.values()]

    def nominal(times: np.ndarray) -> np.ndarray:
        zeros = np.zeros((plan.nstates, times.size)), np.zeros((plan.ninputs, times.size))
        return plan.sample_outputs(times, *zeros, params)[rows]

    return WindowPeaks(nb, settling_times(T[0], T[-1])[0], nominal)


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
