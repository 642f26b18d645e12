"""Closed loops of many different maneuvers, integrated as one batch.

:func:`bbtool.sim.batch.simulate_batch` integrates many members of *one* loop: they share
the nominal and the gains and differ in their initial state.  The maneuver atlas needs
the opposite: one run per maneuver, each with its own nominal x*(t), tau*(t), gains k(t)
(and H(t), A(t), b(t) for the observer).  Simulated one at a time, each run pays the
integrator's per-step overhead alone; here they share it.

How.  :func:`maneuver_loop` builds the loop of :mod:`bbtool.loops.diagram` (the same blocks,
the same equations) from *stacked* tables (:class:`StackedSchedule`): the verified tables
of every maneuver, evaluated column by column with the table of that column's maneuver.
Which maneuver a batch column belongs to travels with the column itself, as one extra
state with zero derivative (:data:`INDEX_SCALE` times the maneuver index: so small that
it adds nothing to the integrator's error norms, and exactly constant under any
Runge-Kutta step).  The loop's own outputs are unchanged.

Tolerances.  The integrator's error norm is the RMS over the states; the extra state
contributes zero error, so :func:`simulate_maneuvers` scales ``rtol`` and ``atol`` by
sqrt(n / (n + 1)) to make the norm the loop's own (to rounding): every member takes the
steps its own run would take, and the results agree with one-at-a-time runs to the
integration tolerance (bit for bit where no accept/reject decision is within rounding of
its threshold).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..base.errors import ParameterError

__all__ = ["INDEX_SCALE", "StackedSchedule", "ManeuverRun", "maneuver_loop", "simulate_maneuvers"]

#: The index state of member j is ``INDEX_SCALE * maneuver(j)``: exact (a power of two),
#: and negligible against any ``atol`` in the integrator's error norms.
INDEX_SCALE = 2.0**-1000


class _Members:
    """The maneuver index of each column of the batch being evaluated (set per call)."""

    __slots__ = ("index",)

    def __init__(self) -> None:
        self.index = np.zeros(0, dtype=np.intp)


class StackedSchedule:
    """Many verified tables (:class:`bbtool.base.schedule.Schedule`) evaluated as one.

    Column j of an evaluation at times ``t`` (shape (B,)) is table ``members.index[j]`` at
    ``t[j]``.  Rest-to-rest tables of one smooth piece each ([t_i, t_f], constant before
    and after: the maneuvers of :class:`bbtool.base.parameters.Maneuver`) of the same degree
    are evaluated all at once, with exactly the operations of
    :meth:`~bbtool.base.schedule.Schedule.columns` (same bits); other tables (the joined
    tables of the LQR design) one by one.

    Parameters
    ----------
    schedules : sequence of Schedule
        One verified table per maneuver (at least one).
    members : object
        Holds ``index``, the maneuver index of each column of the batch being evaluated; the
        loop sets it before each evaluation.
    """

    def __init__(self, schedules: Sequence, members: _Members) -> None:
        if not schedules:
            raise ParameterError("StackedSchedule needs at least one table")
        self.members = members
        self._last = None
        self.tables = list(schedules)
        self.stacked = all(_one_piece(s) for s in schedules) and len(
            {s.coefficients.shape[1:] for s in schedules}) == 1
        if not self.stacked:  # e.g. the joined tables of the LQR design: table by table
            return
        self.size = schedules[0].size
        self.t_i = np.array([s.t_i for s in schedules])
        self.t_f = np.array([s.t_f for s in schedules])
        self.pieces = np.array([s.pieces for s in schedules])
        # as Schedule computes its piece scale: pieces / (t_f - t_i)
        self.scale = np.array([(s.pieces / np.diff(s.edges))[0] for s in schedules])
        self.first_row = np.concatenate([[0], np.cumsum(self.pieces)[:-1]])
        self.before = np.stack([s.before for s in schedules], axis=1)  # (m, Q)
        self.after = np.stack([s.after for s in schedules], axis=1)
        coefficients = np.concatenate([s.coefficients for s in schedules])  # (P, D+1, m)
        self.by_power = np.ascontiguousarray(coefficients.transpose(1, 2, 0))  # (D+1, m, P)

    def __call__(self, t) -> np.ndarray:
        """Values, shape (m, B): column j from the table of maneuver ``members.index[j]``.

        The last evaluation is remembered (read-only): the loop's outputs and its
        right-hand side ask for the same times one after the other.
        """
        q = self.members.index
        t = np.broadcast_to(np.asarray(t, dtype=float), q.shape)
        last = self._last
        if last is not None and np.array_equal(last[0], t) and np.array_equal(last[1], q):
            return last[2]
        out = self._evaluate(t, q)
        out.setflags(write=False)
        self._last = (t.copy(), q.copy(), out)
        return out

    def _evaluate(self, t: np.ndarray, q: np.ndarray) -> np.ndarray:
        if not self.stacked:
            return self._table_by_table(t, q)
        x = (t - self.t_i[q]) * self.scale[q]
        j = np.clip(np.floor(x).astype(int), 0, self.pieces[q] - 1)
        rows, s = self.first_row[q] + j, x - j
        coefficients = self.by_power[:, :, rows]  # (D+1, m, B): one gather for all powers
        out = coefficients[-1].copy()
        for c in coefficients[-2::-1]:  # Horner's rule, as Schedule.columns
            out *= s
            out += c
        early, late = t < self.t_i[q], t > self.t_f[q]
        out[:, early] = self.before[:, q[early]]
        out[:, late] = self.after[:, q[late]]
        return out


    def _table_by_table(self, t: np.ndarray, q: np.ndarray) -> np.ndarray:
        out = None
        for k in np.unique(q):
            cols = np.flatnonzero(q == k)
            table = self.tables[k]
            part = table.columns(t[cols]) if hasattr(table, "columns") else table.values(t[cols]).T
            if out is None:
                out = np.empty((part.shape[0], t.size))
            out[:, cols] = part
        return out


def _one_piece(s) -> bool:
    """A rest-to-rest :class:`Schedule` of one piece [t_i, t_f], constant outside."""
    return (getattr(s, "coefficients", None) is not None and s.edges.size == 2
            and s.before is not None and s.after is not None and s.period is None)


@dataclass(frozen=True)
class ManeuverRun:
    """One member of :func:`simulate_maneuvers`: a maneuver's designed loop and start.

    Attributes
    ----------
    nominal : NominalTrajectory
    feedback : StateFeedback
        The gain schedule k(t) of section 4.1.
    observer : ObserverGains or None
        H(t) of section 4.2 for output feedback (None: state feedback).
    x0 : array_like, shape (4,)
        The plant's initial state [m, m/s, rad, rad/s].
    xhat0 : array_like, shape (4,), optional
        The observer's initial estimate (default x*(0)).
    """

    nominal: object
    feedback: object
    observer: object = None
    x0: tuple = ()
    xhat0: tuple | None = None


class _Stand:
    """What a block factory of :mod:`bbtool.loops.blocks` reads of a nominal or a gain design."""

    def __init__(self, **tables) -> None:
        self.__dict__.update(tables)


def maneuver_loop(runs: Sequence[ManeuverRun], plant, *, name: str = "maneuver_batch"):
    """The closed loop of every run's maneuver as one system for
    :func:`~bbtool.sim.batch.simulate_batch`.

    The loop of :func:`bbtool.loops.diagram.state_feedback_loop` (or ``output_feedback_loop``
    when the runs have observers), built from :class:`StackedSchedule` tables, and one
    more state, ``maneuver``, carrying each column's maneuver index (see the module
    docstring).  All runs share the ``plant`` (the actual plant,
    :class:`~bbtool.base.parameters.PlantParameters`).

    Returns
    -------
    tuple
        ``(loop, member_outputs)``: the loop (a :class:`bbtool.paper.systems.ClosedLoop`
        whose beam is the plant's), and ``member_outputs(t, X)``, the loop's outputs of
        batch columns ``X`` (states with the maneuver index).

    Parameters
    ----------
    runs : sequence of ManeuverRun
        One run per maneuver: its nominal, gains and (optionally) observer.
    plant : PlantParameters
        The actual plant every run drives.
    name : str
        The loop's name.
    """
    import control as ct

    from ..paper.systems import ClosedLoop
    from ..sim.fused import EvaluationPlan
    from .diagram import output_feedback_loop, state_feedback_loop

    if not runs:
        raise ParameterError("maneuver_loop needs at least one run")
    output = runs[0].observer is not None
    if any((r.observer is not None) != output for r in runs):
        raise ParameterError("the runs of one batch must all have an observer, or none")
    members = _Members()

    def stack(tables):
        return StackedSchedule(list(tables), members)

    nominal = _Stand(schedule=stack(r.nominal.schedule for r in runs), plant=plant)
    feedback = _Stand(schedule=stack(r.feedback.schedule for r in runs))
    if output:
        observer = _Stand(schedule=stack(r.observer.schedule for r in runs),
                          linearization=stack(r.observer.linearization for r in runs),
                          nominal=nominal)
        inner = output_feedback_loop(nominal, plant=plant, feedback=feedback, observer=observer)
    else:
        inner = state_feedback_loop(nominal, plant=plant, feedback=feedback)
    plan = EvaluationPlan(inner)
    n = inner.nstates
    count = len(runs)
    u0 = np.zeros(0)

    def columns(t, x):
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        X = x[:, None] if single else x
        with np.errstate(invalid="ignore"):
            index = np.rint(X[n] / INDEX_SCALE)
        if not (np.isfinite(index).all() and (index >= 0).all() and (index < count).all()):
            raise ParameterError(
                f"the maneuver state of a batch column must be INDEX_SCALE times an index "
                f"0 .. {count - 1}"
            )
        members.index = index.astype(np.intp)
        times = np.broadcast_to(np.asarray(t, dtype=float), index.shape).copy()
        return single, times, X[:n]

    def updfcn(t, x, u, params):
        single, times, X = columns(t, x)
        xdot = plan.rhs(times, X, u0, params)
        out = np.concatenate([xdot, np.zeros((1, X.shape[1]))])
        return out[:, 0] if single else out

    def outfcn(t, x, u, params):
        single, times, X = columns(t, x)
        y = plan.output(times, X, u0, params)
        return y[:, 0] if single else y

    def loop_outputs(t, x):
        return outfcn(t, x, u0, inner.params)

    block = ct.nlsys(updfcn, outfcn, inputs=0, states=[*inner.state_labels, "maneuver"],
                     outputs=list(inner.output_labels), params=dict(inner.params), name=name)
    loop = ct.interconnect([block], inplist=[], outlist=list(inner.output_labels),
                           outputs=list(inner.output_labels), name=name)
    return ClosedLoop(loop, beam_length=plant.beam_length), loop_outputs


def simulate_maneuvers(runs: Sequence[ManeuverRun], plant, timepts, *, rtol: float = 1e-8,
                       atol: float = 1e-10, beam_length: float | None = None, t_ends=None):
    """Simulate every run's closed loop in one batch (:func:`~bbtool.sim.batch.simulate_batch`).

    With ``t_ends``, each member's tracking errors are bounded between the samples over its
    own settling window [max(t0, t_end - W), t_end] (:func:`bbtool.base.convergence.settling_times`)
    against its own nominal, on every step (:class:`bbtool.sim.window.WindowPeaks`): the
    result's ``window_peaks`` (B, 4), from which the verdict of a run to its own t_end
    follows whatever the samples (:func:`bbtool.base.convergence.window_ratios`).

    Parameters
    ----------
    runs : sequence of ManeuverRun
        One member per run, each with its own maneuver, gains and initial state.
    plant : PlantParameters
        The plant of every run.
    timepts : array_like
        Evaluation times [s] shared by all members.
    rtol, atol : float
        The tolerances a single run of the loop would use (see the module docstring).
    beam_length : float, optional
        Beam half-length [m] (default the plant's).
    t_ends : array_like, shape (B,), optional
        Each run's end [s], not after the last of ``timepts`` (default: no bound between
        the samples).

    Returns
    -------
    BatchResponse
        Of :func:`bbtool.sim.batch.simulate_batch`: member j is ``runs[j]``, its states end
        with its maneuver index state (and, with ``t_ends``, ``window_peaks``: the largest
        tracking errors over its own settling window).
    """
    from ..sim.batch import batch_initial_states, simulate_batch

    loop, member_outputs = maneuver_loop(runs, plant)
    n = loop.nstates - 1
    rows = []
    for k, run in enumerate(runs):
        xhat0 = None if run.observer is None else [run.xhat0 if run.xhat0 is not None
                                                   else run.nominal.state(0.0)]
        x = batch_initial_states(_Width(n), run.nominal, [run.x0], xhat0)
        rows.append(np.append(x[0], k * INDEX_SCALE))
    shrink = math.sqrt(n / (n + 1))
    # Each member its own steps: the members are different maneuvers, so no grid of a few
    # pilot states fits them all (on the common grid most members refine most steps,
    # 2.7 times slower); with the tolerances scaled for the index state, each member's
    # step decisions are those of its maneuver's single run.
    window = False if t_ends is None else _member_windows(loop, member_outputs, timepts, t_ends,
                                                          len(runs))  # fmt: skip
    return simulate_batch(loop, timepts, np.array(rows), rtol=rtol * shrink,
                          atol=atol * shrink, steps="member", between_samples=window,
                          beam_length=plant.beam_length if beam_length is None else beam_length)


def _member_windows(loop, member_outputs, timepts, t_ends, count: int):
    """The running maxima (:class:`bbtool.sim.window.WindowPeaks`) of the tracking errors
    of each member over its own settling window, to its t_end [s], against its own nominal
    (the loop's outputs r_ref, ... at the member's maneuver index)."""
    from ..base.convergence import ERROR_QUANTITIES, SETTLING_WINDOW
    from ..base.validate import number_array
    from ..sim.window import WindowPeaks

    n = loop.nstates - 1
    t0 = float(np.asarray(timepts, dtype=float)[0])
    t_ends = number_array(t_ends, "t_ends", parameter="t_ends")
    if t_ends.size != count:
        raise ParameterError(f"t_ends: one end per run ({count}), got {t_ends.size}",
                             parameter="t_ends")
    rows = [list(loop.output_labels).index(name) for name in ERROR_QUANTITIES.values()]

    def nominal(times, members):
        states = np.zeros((n + 1, times.size))
        states[n] = members * INDEX_SCALE
        return member_outputs(times, states)[rows]

    # the start as settling_times computes it: max(t0, t_end - W)
    return WindowPeaks(t_ends.size, np.maximum(t0, t_ends - SETTLING_WINDOW), nominal,
                       end=t_ends, by_member=True)


class _Width:
    """The state count :func:`batch_initial_states` reads from a loop."""

    def __init__(self, nstates: int) -> None:
        self.nstates = nstates
