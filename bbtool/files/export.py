"""Export the sampled-data controller of :mod:`bbtool.loops.sampled` as C99 source or JSON tables.

``bbtool simulate --sample-time Ts`` runs the controller of section 4.1 (state feedback)
or 4.2 (output feedback through the time-varying observer) in discrete time: at every
tick t_k = k Ts it reads the measurement y_k, evaluates the law at t_k, saturates the
command and holds it (zero-order hold), and steps the observer and the integral of
r - r* by forward Euler (:class:`bbtool.loops.sampled.SampledLaw`).  This module writes that
same controller for a rig:

* :func:`controller_export` builds the :class:`ControllerExport`: one row of numbers per
  tick (the nominal r*, r*', theta*, theta*', tau* of eq. (5)-(7) that the law reads, the
  gains k1..k4 of section 4.1 (+ k_I of integral action), the observer gains h1..h4 of
  section 4.2 and the entries a21..a44, b4 of A(t), b(t) of eq. (8)), evaluated by the
  very functions the Python sampled controller calls at that tick, and the *rest row*
  (the same quantities at the final rest point) that holds the final position after the
  last sample.  The rows before the reference starts to move are equal to the first row
  and those at the end equal to the rest row: only the moving part is stored.
* :func:`step_program` writes one tick of the law as a short list of assignments, in the
  order of the operations of :meth:`bbtool.loops.sampled.SampledLaw.tick`; :func:`c_source`
  renders it as C99 (no dynamic memory, no header beyond ``<stddef.h>``, no mutable
  global) by filling in the C templates ``bbtool/files/c/*.c.in`` and ``*.h.in``, and
  :class:`ReferenceController` interprets it in numpy, in double precision
  (bit for bit the Python sampled controller) or in single precision (bit for bit the
  ``--float32`` C code on an IEEE-754 target that does not fuse multiply-adds).
* :func:`export_json` gives the same tables and constants for other languages, with the
  measurements and commands of one closed-loop run to check a port against.
* The rig's firmware loop (``scenario.firmware``: ``measure`` r theta, the disturbance
  observer, a delay of N samples, the actuator's resolution;
  :meth:`bbtool.loops.sampled.SampledLaw.step`) is exported by the same functions: y
  holds the measured outputs in the order of ``measure`` (or the state), the context a
  delay line of N slots, the observer a fifth state d_hat fed forward, and ``bb_step``
  rounds the command to the actuator's resolution.  The angle encoder's resolution and
  noise are the sensor's: they are in y before ``bb_step`` reads it, not in the code.

Two forms hold the rows.  Tables at Ts are the numbers themselves (bit for bit the
Python sampled controller's), their size grows as 1/Ts.  Piecewise polynomials of t
(:class:`PolynomialTable`) are the gains' own verified tables
(:class:`bbtool.base.schedule.Schedule`: the same numbers up to the rounding of Horner's
rule) and the nominal's verified table (within 1e-11 of each signal's range of the exact
formulas the Python controller evaluates); their size does not depend on Ts.
:func:`polynomial_alternative` measures both on the scenario's closed loop and
:func:`choose_form` takes the polynomials when they are smaller and their torque stays
within :data:`POLYNOMIAL_TOLERANCE` of the tables'.

Units are SI throughout: t and Ts [s], r [m], theta [rad], tau [N m].
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..base.errors import BBToolError

__all__ = [
    "ExportError",
    "STATE_SIGNALS",
    "NOMINAL_COLUMNS",
    "C_HEADER",
    "C_SOURCE",
    "JSON_FILE",
    "ControllerExport",
    "controller_export",
    "tick_times",
    "check_sample_time_holds",
    "frozen_loops",
    "ENTRY_COLUMNS",
    "step_program",
    "step_flops",
    "c_source",
    "export_json",
    "ReferenceController",
    "closed_loop",
    "float32_effect",
    "polynomial_alternative",
    "choose_form",
    "PolynomialTable",
    "POLYNOMIAL_TOLERANCE",
    "export_files",
    "export_summary",
]

#: The plant state, in the order of y for ``--controller state``.
STATE_SIGNALS = ("r", "r_dot", "theta", "theta_dot")

#: The nominal quantities of eq. (5)-(7), in the order of NominalTrajectory.outputs.
NOMINAL_COLUMNS = ("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot", "tau_ref")

#: The nominal column of each state signal.
REFERENCE_OF = dict(zip(STATE_SIGNALS, NOMINAL_COLUMNS[:4], strict=True))

#: The entries of A(t) and b(t), eq. (8) (bbtool.paper.ltv.ENTRY_NAMES).
ENTRY_COLUMNS = ("a21", "a23", "a24", "a41", "a42", "a43", "a44", "b4")

#: The C header (the API).
C_HEADER = "bbtool_controller.h"
#: The C source (tables and law).
C_SOURCE = "bbtool_controller.c"
#: The JSON export (``--format json``).
JSON_FILE = "bbtool_controller.json"

#: Format tag and version of the JSON export.
JSON_FORMAT = "bbtool-controller"
JSON_VERSION = 1


class ExportError(BBToolError):
    """A controller that cannot be exported: a sample time the design cannot hold, a
    design without a sampled form, an output path that cannot take the files.

    Parameters
    ----------
    *args : object
        The message.
    parameter : str, optional
        The API parameter at fault (:attr:`bbtool.base.errors.BBToolError.parameter`).
    """


# -- the tables ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ControllerExport:
    """The tables and constants of a sampled-data controller at period Ts.

    Tick k (t_k = k Ts, k = 0 .. ``ticks`` - 1 on the horizon [0, t_end)) reads
    ``row(k)``: ``initial_row`` for k < ``first``, ``table[k - first]`` while it lasts,
    then ``rest_row`` (the final rest point, also after the last sample).

    Attributes
    ----------
    controller : {"state", "output"}
    sample_time : float
        Ts [s].
    ticks : int
        The samples of the maneuver's horizon.
    measured : tuple of str
        What y holds, in order: the state (r, r_dot, theta, theta_dot) for state feedback,
        the measured outputs for output feedback (("r",), or ("r", "theta") in the
        firmware loop).
    delay : int
        Samples of delay (0: none).
    integral : bool
        Integral action on r - r* (z_{k+1} = z_k + Ts (r_k - r*_k)).
    tau_max : float or None
        Saturation |tau| <= tau_max [N m]; None: none.
    columns : tuple of str
        Names of a row's entries.
    first : int
    initial_row, rest_row : ndarray (m,)
    table : ndarray (rows, m)
    initial_estimate : ndarray (4,) or (0,)
        x_hat_delta_0, the observer's initial estimate minus x*(0) (output feedback; the
        estimate starts on the nominal unless the scenario says otherwise).
    description : str
        The design in a few words (for the file's comment).
    form : {"table", "polynomial"}
        How the code computes a sample's row: read the tables at Ts, or evaluate the
        piecewise polynomials ``polynomials`` (:class:`PolynomialTable`) at t_k = k Ts
        (the rest row after the last sample in both forms).
    firmware : bool
        The rig's firmware loop (:meth:`bbtool.loops.sampled.SampledLaw.step`): the observer of
        :mod:`bbtool.design.rig_observer` (its H(t_k) a table at the ticks, so no polynomial
        form), a delay line of ``delay`` samples, the actuator's quantization.
    observed : tuple of str
        The outputs the firmware's observer reads, in the order (r, theta) (empty: no
        observer); columns h<i>_<name>, i = 1 .. observer_states.
    disturbance : bool
        The extended-state disturbance observer: a fifth estimate d_hat [N m], fed forward.
    tau_resolution : float
        The actuator's resolution [N m] the command is rounded to (0: none).
    """

    controller: str
    sample_time: float
    ticks: int
    measured: tuple
    delay: int
    integral: bool
    tau_max: float | None
    columns: tuple
    first: int
    initial_row: np.ndarray = field(repr=False)
    table: np.ndarray = field(repr=False)
    rest_row: np.ndarray = field(repr=False)
    initial_estimate: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    description: str = ""
    form: str = "table"
    polynomials: tuple = field(repr=False, default=())
    firmware: bool = False
    observed: tuple = ()
    disturbance: bool = False
    tau_resolution: float = 0.0

    @property
    def output(self) -> bool:
        """Whether the export is an output-feedback controller (with an observer)."""
        return self.controller == "output"

    @property
    def observer_states(self) -> int:
        """The number of observer states (0: no observer; 5 with the disturbance estimate)."""
        return (5 if self.disturbance else 4) if self.observer_outputs else 0

    @property
    def delay_width(self) -> int:
        """Entries of one slot of the delay line: the measured deviations the law reads
        (the state's four for state feedback, the measured outputs' for output feedback)
        and the observer's predicted outputs C x_hat_delta."""
        signals = len(STATE_SIGNALS) if not self.output else len(self.measured)
        return signals + len(self.observer_outputs)

    @property
    def observer_outputs(self) -> tuple:
        """The outputs the observer reads (empty: no observer)."""
        if self.firmware:
            return self.observed
        return self.measured if self.output else ()

    def row(self, k: int) -> np.ndarray:
        """The row that tick k reads (rest row after the table).

        Parameters
        ----------
        k : int
            The tick (t_k = k Ts).

        Returns
        -------
        ndarray
            The row, shape (m,), entries named by ``columns``.
        """
        if k < self.first:
            return self.initial_row
        if k < self.first + self.table.shape[0]:
            return self.table[k - self.first]
        return self.rest_row

    def table_bytes(self, real_size: int = 8) -> int:
        """Bytes of the constant tables (initial, moving and rest rows).

        Parameters
        ----------
        real_size : int, optional
            Bytes per real number (8: double, 4: float).

        Returns
        -------
        int
            The bytes.
        """
        return (self.table.shape[0] + 2) * len(self.columns) * real_size

    def polynomial_bytes(self, real_size: int = 8) -> int:
        """Bytes of the polynomial form: coefficients, edges, scales, constants, rest row
        (real numbers), piece counts and column indices (4-byte integers).

        Parameters
        ----------
        real_size : int, optional
            Bytes per real number (8: double, 4: float).

        Returns
        -------
        int
            The bytes.
        """
        reals = len(self.columns) + sum(p.real_count for p in self.polynomials)
        integers = sum(2 * p.pieces.size + len(p.columns) for p in self.polynomials)
        return reals * real_size + integers * 4

    def bytes(self, real_size: int = 8) -> int:
        """Bytes of the constants of this export's form.

        Parameters
        ----------
        real_size : int, optional
            Bytes per real number (8: double, 4: float).

        Returns
        -------
        int
            The bytes.
        """
        if self.form == "polynomial":
            return self.polynomial_bytes(real_size)
        return self.table_bytes(real_size)

    def index(self, name: str) -> int:
        """The position of the entry ``name`` in a row.

        Parameters
        ----------
        name : str
            An entry of ``columns``.

        Returns
        -------
        int
            Its index.
        """
        return self.columns.index(name)


@dataclass(frozen=True, eq=False)
class PolynomialTable:
    """Some columns of the rows as a piecewise polynomial of t (a
    :class:`bbtool.base.schedule.Schedule`): between ``edges[s]`` and ``edges[s + 1]``,
    ``pieces[s]`` pieces; at t in segment s, x = (t - edges[s]) scales[s], piece j =
    trunc(x) clamped to [0, pieces[s] - 1], u = x - j, and the column c is
    sum_d coefficients[first[s] + j, d, c] u^d (Horner's rule); ``before`` below
    edges[0], ``after`` above edges[-1] (constants of the rest points).

    Attributes
    ----------
    columns : tuple of str
        The names of the columns, as in the rows.
    edges : ndarray
        The segment edges [s].
    scales : ndarray
        Pieces per second of each segment [1/s].
    pieces : ndarray
        The number of pieces of each segment.
    coefficients : ndarray
        Shape (pieces, degree + 1, columns), in powers of u.
    before, after : ndarray or None
        The columns before the first and after the last edge.
    """

    columns: tuple
    edges: np.ndarray
    scales: np.ndarray
    pieces: np.ndarray
    coefficients: np.ndarray
    before: np.ndarray | None
    after: np.ndarray

    @classmethod
    def of(cls, schedule, indices, columns) -> PolynomialTable:
        """The columns ``indices`` of a Schedule, named ``columns`` in the rows.

        Parameters
        ----------
        schedule : Schedule
            The table of the gains or the nominal.
        indices : sequence of int
            The components of the schedule kept.
        columns : sequence of str
            Their names in the rows.

        Returns
        -------
        PolynomialTable
            The columns as piecewise polynomials.
        """
        if schedule.period is not None or schedule.after is None:
            raise ExportError("a schedule that does not come to rest has no polynomial form")
        indices = list(indices)
        return cls(
            columns=tuple(columns),
            edges=schedule.edges.copy(),
            scales=np.asarray(schedule._scales, dtype=float).copy(),
            pieces=np.asarray(schedule._segment_pieces, dtype=int).copy(),
            coefficients=schedule.coefficients[:, :, indices].copy(),
            before=None if schedule.before is None else schedule.before[indices].copy(),
            after=schedule.after[indices].copy(),
        )

    @property
    def first(self) -> np.ndarray:
        """The index of the first piece of each segment in ``coefficients``."""
        return np.concatenate([[0], np.cumsum(self.pieces)[:-1]]).astype(int)

    @property
    def degree(self) -> int:
        """The polynomials' degree."""
        return self.coefficients.shape[1] - 1

    @property
    def real_count(self) -> int:
        """How many real numbers the table stores."""
        m = len(self.columns)
        return int(self.coefficients.size + self.edges.size + self.scales.size
                   + m * (1 if self.before is None else 2))

    def evaluate(self, t, cast) -> list:
        """The columns at t, every operation in the precision of ``cast`` (float or
        numpy.float32), in the order of the C code.

        Parameters
        ----------
        t : float
            A time [s].
        cast : type
            ``float`` or ``numpy.float32``.

        Returns
        -------
        list
            The columns' values at t.
        """
        edges = [cast(e) for e in self.edges]
        if self.before is not None and t < edges[0]:
            return [cast(v) for v in self.before]
        if t > edges[-1]:
            return [cast(v) for v in self.after]
        segment = 0
        while segment < len(self.pieces) - 1 and edges[segment + 1] <= t:
            segment += 1
        x = (t - edges[segment]) * cast(self.scales[segment])
        j = min(max(int(x), 0), int(self.pieces[segment]) - 1)
        u = x - cast(j)
        piece = self._cast_coefficients(cast)[int(self.first[segment]) + j]
        value = piece[self.degree]
        for d in range(self.degree - 1, -1, -1):
            value = value * u + piece[d]
        return value.tolist() if cast is float else list(value)

    def _cast_coefficients(self, cast):
        cache = self.__dict__.setdefault("_cache", {})
        if cast not in cache:
            cache[cast] = self.coefficients.astype(np.float64 if cast is float else cast)
        return cache[cast]


def tick_times(sample_time: float, t_end: float) -> np.ndarray:
    """The ticks t_k [s] of :func:`bbtool.loops.sampled.simulate_sampled` on [0, t_end):
    t_0 = 0, t_{k+1} = min((k + 1) Ts, t_end), while t_k < t_end - 1e-12.

    Parameters
    ----------
    sample_time : float
        Ts [s].
    t_end : float
        End of the horizon [s].

    Returns
    -------
    ndarray
        The ticks [s].
    """
    times, t, k = [], 0.0, 0
    while t < t_end - 1e-12:
        times.append(t)
        t = min((k + 1) * sample_time, t_end)
        k += 1
    return np.array(times)


def _check_measured(law, measured) -> tuple:
    """y of the controller: the state for state feedback, the measured outputs for output
    feedback (the paper's observer of section 4.2 measures r only)."""
    y_order = STATE_SIGNALS if not law.output else law.measure
    if measured is None or tuple(measured) == y_order:
        return y_order
    got = " ".join(measured) or "nothing"
    if law.extended:
        raise ExportError(f"y of this controller is {' '.join(y_order)} (measure), got {got}",
                          parameter="measure")
    if not law.output:
        raise ExportError(f"state feedback measures the whole state "
                          f"{' '.join(STATE_SIGNALS)}, got {got}")
    raise ExportError(f"the observer of section 4.2 measures r only, got {got} (for the angle "
                      "too, export a scenario with measure r theta)", parameter="measure")


def _columns(law, observed, n_observer: int) -> tuple:
    """The columns of a row: the nominal the law reads, the gains k1..k4 (k_I), H(t_k) (one
    column per observer state and observed output, :func:`_h_column`) and A(t), b(t)."""
    nominal = NOMINAL_COLUMNS
    if law.output:
        nominal = tuple(REFERENCE_OF[name] for name in law.measure) + ("tau_ref",)
    names = ["k1", "k2", "k3", "k4"] + (["k_I"] if law.integral else [])
    for name in observed:
        names += [_h_column(law.extended, observed, i, name) for i in range(1, n_observer + 1)]
    return nominal + tuple(names) + (ENTRY_COLUMNS if observed else ())


def _h_column(firmware: bool, observed, i: int, name: str) -> str:
    """The column of the observer gain h_i on the output ``name`` of ``observed``: h<i>
    in the paper's loop on one output, else h<i>_<name>."""
    return f"h{i}_{name}" if firmware or len(observed) > 1 else f"h{i}"


def _row(law, t: float, nominal_indices, H) -> list:
    """The numbers the sampled law reads at t (H: the observer gains there, or None)."""
    nominal = law.nominal.outputs(t)
    row = [float(nominal[i]) for i in nominal_indices]
    row += law.gains(t).tolist()
    if H is not None:
        row += np.asarray(H, dtype=float).T.ravel().tolist()  # column by column
        row += law.entries(t).tolist()
    return row


def _moving_rows(rows: np.ndarray, rest: np.ndarray, later: np.ndarray) -> tuple[int, int]:
    """The rows [first, last) of the table that differ from the first row and from the rest
    row ``rest`` (the law's row after the maneuver, which must equal ``later``, the row 100 s
    after it: the rest-point gains hold the final position for ever)."""
    if not np.array_equal(rest, later):
        raise ExportError(
            "this design has no sampled form to export: its nominal or gains keep changing "
            "after the maneuver, so there are no rest-point gains to hold the final position"
        )
    same_as_first = np.all(rows == rows[0], axis=1)
    first = int(np.argmin(same_as_first)) if not same_as_first.all() else rows.shape[0]
    same_as_rest = np.all(rows == rest, axis=1)
    last = rows.shape[0]
    while last > first and same_as_rest[last - 1]:
        last -= 1
    return first, last


def controller_export(
    scenario, sample_time, *, measured: Sequence[str] | None = None, delay: int | None = None,
    check_holds: bool = True,
) -> ControllerExport:
    """The tables of the sampled-data controller of a scenario at period Ts.

    A scenario of the rig's firmware (``scenario.firmware``: two outputs, the disturbance
    observer, delay or quantization) gives the export of
    :meth:`bbtool.loops.sampled.SampledLaw.step`: y = the state (state feedback) or the
    measured outputs in the order of ``scenario.measure``, the delay line, the observer of
    :mod:`bbtool.design.rig_observer` (its gains at the ticks, the very table the Python
    loop reads), the disturbance estimate and the actuator's quantization.  The encoder's
    quantization and the angle noise belong to the sensor: they are in y already.

    Parameters
    ----------
    scenario : bbtool.studies.scenarios.Scenario
        Plant, reference, controller, design, integral action and rig (its ``tau_max``
        is the controller's saturation; the rest of the rig is the plant's business).
    sample_time : float
        Ts [s], 0 < Ts < t_end.
    measured : sequence of str, optional
        The order of y: the state for state feedback; the measured outputs for output
        feedback (default: ``scenario.measure``, ("r",) or ("r", "theta")).
    delay : int, optional
        Samples of delay of the loop; must be the rig's (``scenario.rig.delay``, default).
    check_holds : bool
        Refuse a Ts the design cannot hold (:func:`check_sample_time_holds`; for the
        firmware loop with its delay line and disturbance state, without the rounding).

    Returns
    -------
    ControllerExport
        The tables and constants.

    Raises
    ------
    ExportError
        A reference that does not come to rest (no rest point to hold after the last
        sample), a Ts the design cannot hold, an unknown measurement or a delay.
    ParameterError
        A Ts that is not a positive number below the horizon (check_sample_time).
    """
    from ..loops.rig import Rig
    from ..loops.sampled import SampledLaw, check_sample_time, sampled_initial_state
    from ..paper.ltv import linearization_schedule

    ts = check_sample_time(sample_time, scenario.t_end)
    rig = scenario.rig or Rig()
    if delay is not None and (isinstance(delay, bool) or not isinstance(delay, int)
                              or delay != rig.delay):
        raise ExportError(
            f"delay must be the rig's delay of {rig.delay} samples, got {delay!r}",
            parameter="delay",
        )
    reference = scenario.window if scenario.reference is not None else None
    if reference is not None and not getattr(reference, "rest_after", True):
        raise ExportError(
            "this reference has no sampled form to export: it does not come to rest after "
            "t_f, so there is no rest point for the controller to hold after the last sample "
            "(use a reference at rest after t_f: rest, waypoints, samples or min-time)"
        )
    law = SampledLaw(scenario)
    firmware = law.extended
    y_order = _check_measured(law, measured)
    n_observer = law.n_observer if firmware else (4 if law.output else 0)
    observed = law.measure if n_observer else ()
    columns = _columns(law, observed, n_observer)
    nominal_indices = [NOMINAL_COLUMNS.index(c) for c in columns if c in NOMINAL_COLUMNS]
    times = tick_times(ts, scenario.t_end)
    t_rest = max(float(scenario.t_end), float(scenario.window.t_f)) + 1.0
    H, h_rest, h_later = _observer_gains(scenario, law, ts, times, t_rest, observed)
    rows = np.array([_row(law, float(t), nominal_indices, h)
                     for t, h in zip(times, H, strict=True)])
    rest = np.array(_row(law, t_rest, nominal_indices, h_rest))
    later = np.array(_row(law, t_rest + 100.0, nominal_indices, h_later))
    first, last = _moving_rows(rows, rest, later)
    export = ControllerExport(
        controller=scenario.controller, sample_time=ts, ticks=int(times.size),
        measured=y_order, delay=rig.delay, integral=law.integral,
        tau_max=None if rig.tau_max is None else float(rig.tau_max), columns=columns,
        first=first, initial_row=rows[0].copy(), table=rows[first:last].copy(), rest_row=rest,
        initial_estimate=np.asarray(
            sampled_initial_state(scenario, law)[4:4 + n_observer], dtype=float),
        description=_describe(scenario, ts),
        # the gains' and nominal's schedules; the firmware's H(t_k) is a table at the ticks
        polynomials=() if firmware and observed else _polynomials(law, nominal_indices,
                                                                   columns),
        firmware=firmware, observed=observed if firmware else (),
        disturbance=law.disturbance,
        tau_resolution=float(law.tau_resolution) if firmware else 0.0,
    )
    if check_holds:
        entries = law.entries if observed else linearization_schedule(law.nominal)
        at = [0.0, *times[first:last].tolist(), t_rest]
        check_sample_time_holds(export, np.array([entries(float(t)) for t in at]))
    return export


def _observer_gains(scenario, law, ts: float, times, t_rest: float, observed) -> tuple:
    """H at the ticks, at the final rest point and 100 s after it (None without an
    observer): the paper's observer by its schedule; the firmware's by its table at the
    ticks and, at rest, the frozen-time placement (designs paper, ltv) or the stationary
    Kalman-Bucy filter (lqr: H = P C_o^T V^{-1}, P of the algebraic Riccati equation with
    A_o at rest)."""
    if not observed:
        return [None] * times.size, None, None
    if not law.extended:
        return ([law.observer_gains(float(t)) for t in times], law.observer_gains(t_rest),
                law.observer_gains(t_rest + 100.0))
    table = law.observer_table(ts, scenario.t_end)
    from ..design.rig_observer import observer_pair, output_matrix, rig_observer_gains

    if scenario.design != "lqr":
        h_rest = rig_observer_gains(scenario, law.nominal, np.array([t_rest]))[0]
        return table, h_rest, h_rest
    from scipy.linalg import solve_continuous_are

    from ..design.lqr import KalmanWeights

    weights = scenario.kalman_weights or KalmanWeights()
    w = tuple(weights.w) + ((weights.disturbance_intensity,) if law.disturbance else ())
    v = np.asarray(weights.channels(len(law.measure)), dtype=float)
    A = observer_pair(law.entries(t_rest), law.disturbance)[0][0]
    C = output_matrix(law.measure, law.n_observer)
    try:
        P = solve_continuous_are(A.T, C.T, np.diag(w), np.diag(v))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ExportError(f"the observer has no stationary Kalman-Bucy filter at the final "
                          f"rest point ({exc}); choose other kalman_w, kalman_v",
                          parameter=("kalman_w", "kalman_v")) from None
    h_rest = P @ C.T @ np.diag(1.0 / v)
    return table, h_rest, h_rest


def _polynomials(law, nominal_indices, columns) -> tuple:
    """The schedules behind the rows (the nominal's verified table, the gains, the observer
    gains and the entries of A, b) as :class:`PolynomialTable` of the export's columns."""
    n_nominal = len(nominal_indices)
    parts = [(law.nominal.schedule, nominal_indices, columns[:n_nominal])]
    start = n_nominal
    schedules = [law.gains] + ([law.observer_gains, law.entries] if law.output else [])
    for schedule in schedules:
        m = schedule.size
        parts.append((schedule, range(m), columns[start:start + m]))
        start += m
    return tuple(PolynomialTable.of(*part) for part in parts)


def _describe(scenario, ts: float) -> str:
    kind = {"state": "state feedback (section 4.1)", "output": "output feedback (section 4.2)"}
    text = f"{kind[scenario.controller]}, {scenario.design} design"
    if scenario.integral_action:
        text += ", integral action"
    if scenario.firmware:
        rig = scenario.rig
        text += f", measuring {' '.join(scenario.measure)}"
        if scenario.disturbance_observer:
            text += ", disturbance observer"
        if rig is not None and rig.delay:
            text += f", a delay of {rig.delay} sample{'s' if rig.delay != 1 else ''}"
    return f"{text}, {scenario.nominal().description}, Ts = {ts:g} s"


# -- can the design hold this sample time? -------------------------------------------------
def frozen_loops(export: ControllerExport, rows: np.ndarray, entries: np.ndarray) -> np.ndarray:
    """The frozen-time discrete closed loops of rows of an export, shape (n_rows, n, n).

    Each is the linearization of eq. (8) at the row's nominal (``entries``: a21 .. b4,
    shape (n_rows, 8)) sampled with a zero-order hold (exact, by the matrix exponential),
    closed by the exported law itself: :func:`step_program` evaluated on linear forms of
    the state (the deviations y - y* of the measurements, the observer's estimate minus
    the nominal (5 with d_hat), the integral z, the delay line's slots), the nominal's
    columns of the row at zero, without rounding and saturation (and without the first
    sample's filling of the delay line, an initial state).  States (x_delta,
    [x_hat_delta], [z], [the delay line's slots, oldest first]).

    Parameters
    ----------
    export : ControllerExport
        The export.
    rows : ndarray
        The rows, shape (n_rows, m).
    entries : ndarray
        a21 .. b4 at each row's time, shape (n_rows, 8).

    Returns
    -------
    ndarray
        The closed-loop transition matrices.
    """
    statements, updates = step_program(export)
    updates = dict(updates)  # the controller's states: the estimate, z, the delay line
    names = sorted(updates, key=lambda t: ("xd", "z", "dl").index("z" if t == "z" else t[:2]))
    n = 4 + len(names)
    basis = np.eye(n)[None]  # (1, n, n): the linear forms of the states
    local = {name: basis[:, 4 + i] for i, name in enumerate(names)}
    y = [basis[:, STATE_SIGNALS.index(name)] for name in export.measured]
    row = {name: 0.0 if name in NOMINAL_COLUMNS else rows[:, [i]]
           for i, name in enumerate(export.columns)}
    for target, expr in statements:
        if target not in ("fill", "quantize", "clamp"):
            local[target] = _value(expr, row, y, local, export.sample_time)
    phi, gamma = _zoh(entries, export.sample_time)
    M = np.zeros((rows.shape[0], n, n))
    M[:, :4, :4] = phi
    M[:, :4, :] += gamma[:, :, None] * local["tau"][:, None, :]
    for i, name in enumerate(names):
        M[:, 4 + i, :] = _value(updates[name], row, y, local, export.sample_time)
    return M


def _value(expr, row: dict, y, local: dict, ts):
    """The value of an expression of :func:`step_program`: ``row`` the row's entries by
    name, ``y`` the measurements, ``local`` the variables, ``ts`` the sample time (numbers
    or arrays)."""
    kind = expr[0]
    if kind == "row":
        return row[expr[1]]
    if kind == "y":
        return y[expr[1]]
    if kind == "var":
        return local[expr[1]]
    if kind == "const":
        return ts
    a, b = _value(expr[1], row, y, local, ts), _value(expr[2], row, y, local, ts)
    return a + b if kind == "+" else a - b if kind == "-" else a * b


#: (row, column) in A of eq. (8) of the entries a21 .. a44.
_A_POSITIONS = {"a21": (1, 0), "a23": (1, 2), "a24": (1, 3), "a41": (3, 0), "a42": (3, 1),
                "a43": (3, 2), "a44": (3, 3)}


def _zoh(entries: np.ndarray, ts: float) -> tuple:
    """The zero-order-hold samples (Phi, Gamma) at Ts of A(t), b(t) of eq. (8) with the
    entries (n_rows, 8), by the matrix exponential."""
    from scipy.linalg import expm

    count = entries.shape[0]
    block = np.zeros((count, 5, 5))
    block[:, 0, 1] = block[:, 2, 3] = ts
    for name, (i, j) in _A_POSITIONS.items():
        block[:, i, j] = entries[:, ENTRY_COLUMNS.index(name)] * ts
    block[:, 3, 4] = entries[:, ENTRY_COLUMNS.index("b4")] * ts
    zoh = expm(block)
    return zoh[:, :4, :4], zoh[:, :4, 4]


def check_sample_time_holds(export: ControllerExport, entries: np.ndarray) -> float:
    """Refuse (ExportError) a Ts at which the frozen-time discrete loop is unstable.

    At every distinct row (the initial rest point, each sample of the moving table, the
    final rest point) the loop of :func:`frozen_loops` must have all its eigenvalues
    inside the unit circle.  ``entries`` holds a21 .. b4 of A(t), b(t) of those rows,
    shape (rows + 2, 8).  Returns the largest spectral radius.

    Parameters
    ----------
    export : ControllerExport
        The export.
    entries : ndarray
        a21 .. b4 at each distinct row, shape (rows + 2, 8).

    Returns
    -------
    float
        The largest spectral radius (< 1).
    """
    rows = np.vstack([export.initial_row[None], export.table, export.rest_row[None]])
    M = frozen_loops(export, rows, entries)
    radius = np.full(rows.shape[0], math.inf)
    finite = np.all(np.isfinite(M), axis=(1, 2))
    if finite.any():
        radius[finite] = np.max(np.abs(np.linalg.eigvals(M[finite])), axis=1)
    worst_at = int(np.argmax(radius))
    worst = float(radius[worst_at])
    if worst >= 1.0:
        if worst_at == 0:
            where = "at the initial rest point"
        elif worst_at == rows.shape[0] - 1:
            where = "at the final rest point"
        else:
            where = f"at t = {(export.first + worst_at - 1) * export.sample_time:.6g} s"
        raise ExportError(
            f"sample time {export.sample_time:g} s is too long for this design: the sampled "
            f"loop (zero-order hold, forward-Euler observer and integral"
            f"{', delay' if export.delay else ''}) has a frozen-time "
            f"eigenvalue of modulus {worst:.4g} {where} (all must stay inside the unit "
            f"circle); choose a shorter sample_time", parameter="sample_time"
        )
    return worst


# -- one tick as a program -----------------------------------------------------------------
# An expression is a leaf ("row", column), ("y", i), ("var", name), ("const", name) or a
# binary operation (op, left, right) with op in "+-*"; a statement is (target, expression)
# where the target is a local "name" or a state "xd0".."xd3", "z" (assigned at the end, in
# the order given, from the values before the tick), or ("clamp", name).

def _sum(terms):
    expr = terms[0]
    for term in terms[1:]:
        expr = ("+", expr, term)
    return expr


def _mul(a, b):
    return ("*", a, b)


def step_program(export: ControllerExport) -> tuple[list, list]:
    """One tick of the law as (statements, state updates), in the order of the operations
    of :meth:`bbtool.loops.sampled.SampledLaw.tick` (the paper's loop) or
    :meth:`~bbtool.loops.sampled.SampledLaw.step` (the firmware's).

    The firmware's program has, besides: ``("fill", entries)`` fills every slot of the
    delay line with this sample's entries (expressions) at the first call (before the
    first measurement reaches the law it sees that measurement), ``("quantize", "tau")``
    rounds the command to the actuator's resolution (ties to even).  The delay line's
    slots are the states ``dl<slot>_<entry>`` (oldest first); the law reads slot 0 and
    the line shifts by one at each sample.

    Parameters
    ----------
    export : ControllerExport
        The export.

    Returns
    -------
    statements : list of (name, expression), ("clamp"|"quantize", name), ("fill", entries)
        Locals: the command ``tau`` (saturated), then the observer's rates.
    updates : list of (state, expression)
        The next discrete states (``z``, ``xd0``.., ``dl<slot>_<entry>``), from this tick's
        values.
    """
    from ..design.rig_observer import MEASURED_SIGNALS

    col = {name: ("row", name) for name in export.columns}
    paper = not export.firmware  # the paper's loop names and orders its steps its own way
    observed = export.observer_outputs
    signals = STATE_SIGNALS if not export.output else export.measured
    prefix = "v" if not paper else "y_error" if export.output else "e"
    statements: list = []
    updates: list = []
    current = []  # this sample's entries, in the order of a delay slot
    for i, name in enumerate(signals):
        statements.append((f"{prefix}{i}", ("-", ("y", i), col[REFERENCE_OF[name]])))
        current.append(("var", f"{prefix}{i}"))
    current += [("var", f"xd{MEASURED_SIGNALS[name]}") for name in observed]
    width, n = len(current), export.delay
    if n:
        statements.append(("fill", current))
        delayed = [("var", f"dl0_{j}") for j in range(width)]
    else:
        delayed = current
    deviation = {name: delayed[i] for i, name in enumerate(signals)}
    innovations = [(f"innovation{j}", ("-", deviation[name], delayed[len(signals) + j]))
                   for j, name in enumerate(observed)]
    if paper:
        statements += innovations
    if export.output:
        errors = [("var", f"xd{j}") for j in range(4)]
    else:
        errors = [deviation[name] for name in STATE_SIGNALS]
    terms = [_mul(col[f"k{i + 1}"], errors[i]) for i in range(4)]
    if export.integral:
        terms.append(_mul(col["k_I"], ("var", "z")))
    if export.disturbance:
        terms.append(("var", "xd4"))  # the estimated disturbance, fed forward
    statements.append(("correction", _sum(terms)))
    statements.append(("tau", ("-", col["tau_ref"], ("var", "correction"))))
    if export.tau_resolution > 0.0:
        statements.append(("quantize", "tau"))
    if export.tau_max is not None:
        statements.append(("clamp", "tau"))
    # forward Euler on r_{k-N} - r*(t_{k-N})
    integral = [("z", ("+", ("var", "z"), _mul(("const", "TS"), deviation["r"])))]
    if paper and export.integral:
        updates += integral
    if observed:
        if not paper:
            statements += innovations
        du = ("-", ("var", "tau"), col["tau_ref"])
        statements.append(("du", ("+", du, ("var", "xd4")) if export.disturbance else du))

        def gain_terms(i):
            return [_mul(col[_h_column(export.firmware, observed, i, name)], ("var", nu))
                    for name, (nu, _) in zip(observed, innovations, strict=True)]

        xd = [("var", f"xd{j}") for j in range(export.observer_states)]
        model = [[xd[1]], [], [xd[3]], [], []]  # A x_hat_delta + b du of eq. (8); d' = 0
        for name, (i, j) in _A_POSITIONS.items():
            model[i].append(_mul(col[name], xd[j]))
        model[3].append(_mul(col["b4"], ("var", "du")))
        rates = [terms + gain_terms(i + 1)
                 for i, terms in enumerate(model[:export.observer_states])]
        for j, terms in enumerate(rates):
            statements.append((f"rate{j}", _sum(terms)))
        for j in range(len(rates)):
            updates.append((f"xd{j}", ("+", xd[j], _mul(("const", "TS"), ("var", f"rate{j}")))))
    if not paper and export.integral:
        updates += integral
    for slot in range(n):
        for j in range(width):
            source = ("var", f"dl{slot + 1}_{j}") if slot + 1 < n else current[j]
            updates.append((f"dl{slot}_{j}", source))
    return statements, updates


def _count(expr) -> int:
    if expr[0] in "+-*":
        return 1 + _count(expr[1]) + _count(expr[2])
    return 0


def step_flops(export: ControllerExport) -> tuple[int, int]:
    """(floating-point operations, floating-point comparisons) of one ``bb_step`` in the
    worst case: the law, the saturation and, in the polynomial form, the evaluation of
    the row (t = k Ts; per table x, u and Horner's rule on each column; the comparisons
    with its edges).

    Parameters
    ----------
    export : ControllerExport
        The export.

    Returns
    -------
    flops, comparisons : int
        The counts.
    """
    statements, updates = step_program(export)
    flops = sum(_count(e) for target, e in statements + updates
                if target not in ("clamp", "fill", "quantize"))
    comparisons = 2 if export.tau_max is not None else 0
    if any(target == "quantize" for target, _ in statements):
        flops += 3  # a division, a rounding to an integer, a product
    if export.form == "polynomial":
        flops += 1
        for table in export.polynomials:
            flops += 3 + 2 * table.degree * len(table.columns)
            comparisons += (1 if table.before is not None else 0) + table.edges.size - 1
    return flops, comparisons


# -- C -----------------------------------------------------------------------------------
def _literal(value: float, single: bool) -> str:
    if not math.isfinite(float(value)):
        raise ExportError(f"a table entry is not finite ({value!r}); nothing to export")
    if single:
        text = f"{float(np.float32(value)):.9g}"
    else:
        text = repr(float(value))
    if not any(c in text for c in ".eE"):
        text += ".0"
    return text + ("f" if single else "")


def _render(expr, leaf) -> str:
    """An expression of :func:`step_program` as text: its leaves named by ``leaf(kind,
    value)``, a sum or difference in parentheses as a right operand or as a factor."""
    if expr[0] not in ("+", "-", "*"):
        return leaf(*expr)
    left, right = _render(expr[1], leaf), _render(expr[2], leaf)
    if expr[2][0] in ("+", "-"):
        right = f"({right})"
    if expr[0] == "*" and expr[1][0] in ("+", "-"):
        left = f"({left})"
    return f"{left} {expr[0]} {right}"


def _c_name(kind: str, value) -> str:
    """A leaf of the step program in C: a row entry, y, a constant or the context's state."""
    if kind == "row":
        return f"row[BB_{value.upper()}]"
    if kind == "y":
        return f"y[{value}]"
    if kind == "const":
        return f"BB_{value}"
    if value.startswith("xd"):
        return f"s->xd[{value[2:]}]"
    if value.startswith("dl"):  # a slot of the delay line
        slot, entry = value[2:].split("_")
        return f"s->line[{slot}][{entry}]"
    return "s->z" if value == "z" else value


def _template(name: str) -> str:
    """The text of the C template ``bbtool/files/c/<name>.in`` (package data)."""
    from importlib.resources import files

    return files(__package__).joinpath("c", f"{name}.in").read_text(encoding="utf-8")


def _fill(name: str, **values) -> list:
    """The lines of the C template ``name`` filled in: a list of lines replaces a line that
    holds only its ``${key}`` (an empty list removes the line), any other value goes into
    the text as ``string.Template`` puts it."""
    from string import Template

    lines = []
    for line in _template(name).splitlines():
        block = values.get(line[2:-1]) if line.startswith("${") and line.endswith("}") else None
        lines += block if isinstance(block, list) else [Template(line).substitute(values)]
    return lines


def c_source(export: ControllerExport, *, single: bool = False) -> tuple[str, str]:
    """The C99 pair (header, source) of an export; ``single``: float instead of double.

    The texts are the templates ``bbtool/files/c/controller.h.in`` and ``controller.c.in``
    filled in with the export's constants, its rows (``row_table.c.in`` or, in the
    polynomial form, ``row_polynomial.c.in`` and ``polynomial.c.in``) and the statements
    of :func:`step_program`.

    Parameters
    ----------
    export : ControllerExport
        The export.
    single : bool, optional
        Single precision.

    Returns
    -------
    header, source : str
        The texts of ``bb_controller.h`` and ``bb_controller.c``.
    """
    def real(value):
        return _literal(value, single)

    polynomial = export.form == "polynomial"
    flops, comparisons = step_flops(export)
    words = 1 + export.observer_states + (1 if export.integral else 0)
    words += export.delay * export.delay_width + (1 if export.firmware else 0)
    statements, updates = step_program(export)
    quantizes = any(target == "quantize" for target, _ in statements)
    header = _fill(
        "controller.h", header=C_HEADER, description=export.description,
        precision="single (float)" if single else "double",
        form="piecewise polynomials of t" if polynomial else "tables at Ts",
        sample_time=_literal(export.sample_time, False), samples=export.ticks,
        y_names=", ".join(export.measured), measurements=len(export.measured),
        firmware=_firmware_header(export), context_doubles=words + 1,
        real="float" if single else "double",
    )
    defines = ([f"#define BB_TAU_RESOLUTION {real(export.tau_resolution)}"] if quantizes
               else []) + ([f"#define BB_TAU_MAX {real(export.tau_max)}"]
                           if export.tau_max is not None else [])
    defines.append(f"#define BB_COLUMNS {len(export.columns)}")
    if not polynomial:
        defines += [f"#define BB_FIRST {export.first}UL  /* samples that read bb_initial */",
                    f"#define BB_ROWS {max(export.table.shape[0], 1)}UL  /* then one row of "
                    "bb_table each */"]
    fields, init = [], []
    if export.observer_states:
        fields.append(f"    bb_real xd[{export.observer_states}];  /* observer estimate minus "
                      "the nominal" + (", then d_hat [N m]" if export.disturbance else "")
                      + " */")
        init += [f"    s->xd[{j}] = {real(v)};" for j, v in enumerate(export.initial_estimate)]
    if export.integral:
        fields.append("    bb_real z;  /* integral of r - r* [m s] */")
        init.append(f"    s->z = {real(0.0)};")
    if export.delay:
        fields.append(f"    bb_real line[{export.delay}][{export.delay_width}];  /* delay line, "
                      "oldest first: y - y*, then C xd, of the last samples */")
        init += [f"    s->line[{i}][{j}] = {real(0.0)};"
                 for i in range(export.delay) for j in range(export.delay_width)]
    if export.firmware:
        fields.append("    int primed;  /* the delay line holds measurements */")
        init.append("    s->primed = 0;")
    source = _fill(
        "controller.c", source=C_SOURCE, header=C_HEADER,
        includes=["#include <math.h>"] if quantizes else [], ts=real(export.sample_time),
        defines=defines, fields=fields, init=init, rest=_row_text(export.rest_row, single),
        enum=[f"    BB_{name.upper()} = {i}," for i, name in enumerate(export.columns)],
        row_lookup=_row_lookup(export, single), flops=flops, comparisons=comparisons,
        row=(["    bb_real buffer[BB_COLUMNS];", "    const bb_real *row = bb_row(s->k, buffer);"]
             if polynomial else ["    const bb_real *row = bb_row(s->k);"]),
        law=_law_lines(export, statements, updates, single),
        last="BB_SAMPLES" if polynomial else "BB_FIRST + BB_ROWS",
    )
    return "\n".join(header) + "\n", "\n".join(source) + "\n"


def _law_lines(export: ControllerExport, statements, updates, single: bool) -> list:
    """The C statements of one step (:func:`step_program`), the next states computed from
    this sample's values before any is stored."""
    lines = []
    for target, expr in statements:
        if target == "fill":
            lines += ["    if (!s->primed) {  /* the first sample: the law sees it N times */",
                      "        int slot;",
                      f"        for (slot = 0; slot < {export.delay}; slot++) {{"]
            lines += [f"            s->line[slot][{j}] = {_render(entry, _c_name)};"
                      for j, entry in enumerate(expr)]
            lines += ["        }", "        s->primed = 1;", "    }"]
        elif target == "quantize":
            rint = "rintf" if single else "rint"
            lines.append(f"    {expr} = BB_TAU_RESOLUTION * {rint}({expr} / BB_TAU_RESOLUTION);"
                         "  /* ties to even */")
        elif target == "clamp":
            lines += [f"    if ({expr} > BB_TAU_MAX) {{", f"        {expr} = BB_TAU_MAX;",
                      f"    }} else if ({expr} < -BB_TAU_MAX) {{", f"        {expr} = -BB_TAU_MAX;",
                      "    }"]
        else:
            lines.append(f"    bb_real {target} = {_render(expr, _c_name)};")
    lines += [f"    bb_real next_{target} = {_render(expr, _c_name)};" for target, expr in updates]
    return lines + [f"    {_c_name('var', target)} = next_{target};"
                    for target, _ in updates]


def _firmware_header(export: ControllerExport) -> list:
    """The header's lines on the firmware loop: the delay, the actuator's quantization
    and what the sensor code must do before bb_step."""
    if not export.firmware:
        return []
    lines = [f"/* Delay: the command of sample k is computed from the y of sample k - "
             f"{export.delay} (held at the first). */", f"#define BB_DELAY {export.delay}"]
    if export.tau_resolution > 0.0:
        lines += ["/* bb_step rounds the command to the actuator's resolution (ties to even) "
                  "before", " * the saturation, as the observer assumes. */"]
    return lines + ["/* y holds the sensor's values as read: the encoder's quantization of "
                    "theta is the", " * sensor's, not applied here. */"]


def _row_lookup(export: ControllerExport, single: bool) -> list:
    """The constants of the rows and ``bb_row``: tables at Ts or piecewise polynomials."""
    if export.form == "polynomial":
        blocks = []
        for number, table in enumerate(export.polynomials):
            blocks += _polynomial_c(table, number, single) + [""]
        calls = [f"    bb_polynomial{n}(t, buffer);" for n in range(len(export.polynomials))]
        return _fill("row_polynomial.c", polynomials=blocks, calls=calls)
    table = export.table if export.table.shape[0] else export.rest_row[None]
    return _fill("row_table.c", initial=_row_text(export.initial_row, single),
                 table=[f"    {{{_row_text(r, single)}}}," for r in table],
                 in_table="k - BB_FIRST < BB_ROWS" if export.table.shape[0] else "0")


def _polynomial_c(table: PolynomialTable, number: int, single: bool) -> list:
    """A C function ``bb_polynomial<number>(t, row)`` filling the table's columns."""
    def reals(values):
        return ", ".join(_literal(v, single) for v in values)

    def integers(values):
        return ", ".join(str(int(v)) for v in values)

    n, before = number, table.before is not None
    return _fill(
        "polynomial.c", n=n, names=", ".join(table.columns), m=len(table.columns),
        pieces=table.coefficients.shape[0], degree=table.degree, order=table.degree + 1,
        below=table.degree - 1, coefficients=[
            "    {" + ", ".join("{" + reals(d) + "}" for d in piece) + "},"
            for piece in table.coefficients],
        edge_count=table.edges.size, last_edge=table.edges.size - 1, edges=reals(table.edges),
        segments=table.pieces.size, last_segment=table.pieces.size - 1,
        scales=reals(table.scales), piece_counts=integers(table.pieces),
        first=integers(table.first), after=reals(table.after),
        indices=", ".join(f"BB_{c.upper()}" for c in table.columns),
        before_table=[f"static const bb_real bb_before{n}[{len(table.columns)}] = "
                      f"{{{reals(table.before)}}};"] if before else [],
        before_test=[f"    if (t < bb_edges{n}[0]) {{", f"        constant = bb_before{n};",
                     "    } else"] if before else [],
    )


def _row_text(row, single: bool) -> str:
    return ", ".join(_literal(v, single) for v in row)


# -- the Python reference of the exported code ------------------------------------------------
class ReferenceController:
    """The exported controller interpreted in numpy: :func:`step_program` on the tables.

    ``dtype`` float64 gives the Python sampled controller bit for bit; float32 gives the
    ``--float32`` C code (every operation rounded to single precision, as C does on an
    IEEE-754 target without fused multiply-adds).  :meth:`step` is ``bb_step``.

    Parameters
    ----------
    export : ControllerExport
        The export.
    dtype : type, optional
        ``numpy.float64`` or ``numpy.float32``.
    """

    def __init__(self, export: ControllerExport, dtype=np.float64) -> None:
        self.export = export
        self.dtype = np.dtype(dtype).type
        self.single = self.dtype is np.float32
        self._cast = cast = self.dtype if self.single else float
        self._ts = cast(export.sample_time)
        self._limit = None if export.tau_max is None else cast(export.tau_max)
        self._resolution = cast(export.tau_resolution)
        self._last = (export.ticks if export.form == "polynomial"
                      else export.first + export.table.shape[0])  # bb_step counts k up to it
        self.statements, self.updates = step_program(export)
        self.reset()

    def reset(self) -> None:
        """``bb_init``."""
        e, cast = self.export, self._cast
        self.k = 0
        self.state = {f"xd{j}": cast(v) for j, v in enumerate(e.initial_estimate)}
        if e.integral:
            self.state["z"] = cast(0.0)
        self.state.update({f"dl{i}_{j}": cast(0.0) for i in range(e.delay)
                           for j in range(e.delay_width)})
        self.primed = False  # the delay line holds measurements

    def _row(self):
        e = self.export
        if e.form == "polynomial" and self.k < e.ticks:
            t = self._cast(self.k) * self._ts
            row = {}
            for table in e.polynomials:
                row.update(zip(table.columns, table.evaluate(t, self._cast), strict=True))
            return [row[name] for name in e.columns]
        return [self._cast(v) for v in e.row(self.k)]

    def step(self, y) -> float:
        """``bb_step``: the saturated command [N m] for the measurements y.

        Parameters
        ----------
        y : sequence of float
            The measurements, in the order of ``export.measured`` (SI units).

        Returns
        -------
        float
            The command tau [N m].
        """
        row = dict(zip(self.export.columns, self._row(), strict=True))
        y = [self._cast(v) for v in y]
        local = dict(self.state)

        def value(expr):
            return _value(expr, row, y, local, self._ts)

        for target, expr in self.statements:
            if target == "fill":
                if not self.primed:
                    entries = [value(entry) for entry in expr]
                    for i in range(self.export.delay):
                        for j, v in enumerate(entries):
                            local[f"dl{i}_{j}"] = v
                    self.primed = True
            elif target == "quantize":
                local[expr] = self._resolution * self.dtype(np.round(local[expr]
                                                                    / self._resolution))
            elif target == "clamp":
                tau = local[expr]
                if tau > self._limit:
                    local[expr] = self._limit
                elif tau < -self._limit:
                    local[expr] = -self._limit
            else:
                local[target] = value(expr)
        self.state.update({target: value(expr) for target, expr in self.updates})
        if self.k < self._last:
            self.k += 1
        return float(local["tau"])


# -- the closed loop on bbtool's plant ------------------------------------------------------
def measurement(export: ControllerExport, x, noise: float, angle_noise: float = 0.0,
                angle_resolution: float = 0.0) -> list:
    """y of a sample: the plant state x (r + noise; theta + angle noise, rounded to the
    encoder's ``angle_resolution`` [rad] as the rig's sensor does) in the order of
    ``export.measured``."""
    from ..design.rig_observer import quantize

    theta = float(quantize(float(x[2]) + angle_noise, angle_resolution))
    values = {"r": float(x[0]) + noise, "r_dot": float(x[1]), "theta": theta,
              "theta_dot": float(x[3])}
    return [values[name] for name in export.measured]


def closed_loop(scenario, export: ControllerExport, controller, *, extra_samples: int = 0):
    """Run ``controller`` (``reset()``, ``step(y)``) on the plant of a scenario's rig, as
    :func:`bbtool.loops.sampled.simulate_sampled` runs the Python sampled controller: RK4 on
    1 ms substeps under the held command plus the rig's disturbance, r measured with the
    rig's noise.

    Returns a dict: ``t`` the samples [s], ``y`` the measurements, ``tau`` the commands
    [N m], ``x`` the plant state at the samples (shape (samples, 4)), ``x_end`` the state
    at t_end, ``diverged`` (bool).  ``extra_samples`` more samples after t_end (every Ts)
    exercise the rest row.

    Parameters
    ----------
    scenario : Scenario
        The scenario; its rig gives the plant, the noise and the disturbance.
    export : ControllerExport
        The export run.
    controller : object
        With ``reset()`` and ``step(y)`` (e.g. :class:`ReferenceController`).
    extra_samples : int, optional
        Samples after t_end.

    Returns
    -------
    dict
        The run's arrays (SI units).
    """
    from ..loops.rig import Rig
    from ..loops.sampled import held_torque_step, sampled_criterion, sampled_inputs, substep_count

    rig = scenario.rig or Rig()
    plant = rig.plant(scenario.plant)
    criterion = sampled_criterion(scenario)
    input_times, U = sampled_inputs(rig, scenario.t_end, 0)  # r noise, tau_dist[, theta noise]
    ts, t_end = export.sample_time, float(scenario.t_end)
    times = tick_times(ts, t_end).tolist()
    times += [t_end + j * ts for j in range(extra_samples + 1)]  # + the horizon's end
    x = np.array(scenario.plant_x0, dtype=float)
    substeps = substep_count(ts)
    controller.reset()
    out = {"t": [], "y": [], "tau": [], "x": []}
    diverged, x_end = False, None
    for k in range(len(times) - 1):
        t, t_next = times[k], times[k + 1]
        noise = _joined(input_times, U[0], t)
        angle_noise = _joined(input_times, U[2], t) if U.shape[0] > 2 else 0.0
        y = measurement(export, x, noise, angle_noise, rig.angle_resolution)
        tau = float(controller.step(y))
        out["t"].append(t)
        out["y"].append(y)
        out["tau"].append(tau)
        out["x"].append(x.copy())
        h = (t_next - t) / substeps
        for j in range(substeps):
            d = _joined(input_times, U[1], t + j * h + 0.5 * h)
            x = held_torque_step(x, tau + d, h, plant)
            if not criterion.inside(x):
                diverged = True
                break
        if diverged:
            break
        if k == export.ticks - 1:
            x_end = x.copy()
    result = {key: np.array(value) for key, value in out.items()}
    result["x_end"], result["diverged"] = x_end, diverged
    return result


def _joined(grid: np.ndarray, values: np.ndarray, t: float) -> float:
    """An input at t joined linearly between its samples in the operations of
    :func:`bbtool.loops.sampled.simulate_sampled_batch` (lo + w (hi - lo); lo, hi or their mean
    at w = 0, 1, 1/2), so that a run with the actuator's or the encoder's rounding takes
    the same rounding steps as ``simulate --sample-time``."""
    cell = min(max(int(np.searchsorted(grid, t, side="right")) - 1, 0), grid.size - 2)
    lo, hi = float(values[cell]), float(values[cell + 1])
    w = float((t - grid[cell]) / (grid[cell + 1] - grid[cell]))
    if w in (0.0, 1.0):
        return lo if w == 0.0 else hi
    return (lo + hi) * 0.5 if w == 0.5 else (hi - lo) * w + lo


def float32_effect(scenario, export: ControllerExport) -> dict:
    """What single precision changes on the closed loop of the scenario: the largest
    torque difference [N m] between the float32 and double controllers over the
    maneuver, the largest |r32 - r64| [m] and the final tracking error of each [m] (None
    for a run that diverged).

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    export : ControllerExport
        The export.

    Returns
    -------
    dict
        The differences (SI units).
    """
    runs = {}
    for name, dtype in (("double", np.float64), ("single", np.float32)):
        runs[name] = closed_loop(scenario, export, ReferenceController(export, dtype))
    tau, r = _differences(runs["single"], runs["double"])
    r_final = float(scenario.nominal().outputs(float(scenario.t_end))[0])
    return {
        "max_abs_tau_difference": tau,
        "max_abs_r_difference": r,
        "final_r_error_double": _final_error(runs["double"], r_final),
        "final_r_error_single": _final_error(runs["single"], r_final),
        "diverged_single": bool(runs["single"]["diverged"]),
    }


def _differences(run, other) -> tuple[float, float]:
    """The largest |tau - tau_other| [N m] and |r - r_other| [m] of two closed-loop runs
    (:func:`closed_loop`) over the samples both have."""
    n = min(run["tau"].size, other["tau"].size)
    return (float(np.max(np.abs(run["tau"][:n] - other["tau"][:n]))),
            float(np.max(np.abs(run["x"][:n, 0] - other["x"][:n, 0]))))


def _final_error(run, r_final: float) -> float | None:
    """r(t_end) - r* [m], None for a run that diverged."""
    if run["x_end"] is None:
        return None
    return float(run["x_end"][0] - r_final)


#: The largest torque difference, relative to max |tau|, that the polynomial form may
#: have from the tables (the exact law) over the closed loop for ``form="auto"``.
POLYNOMIAL_TOLERANCE = 1e-12

FORMS = ("auto", "table", "polynomial")


def polynomial_alternative(scenario, export: ControllerExport) -> dict:
    """The two forms measured on the scenario's closed loop (:func:`closed_loop`).

    The tables hold the values of the Python sampled controller; the polynomial form
    evaluates the gains' own piecewise polynomials (the same numbers up to rounding) and
    the nominal's verified table (:attr:`bbtool.paper.planning.NominalTrajectory.schedule`, within
    1e-11 of each signal's range of the exact formulas the controller evaluates).  Returns
    ``table_bytes``, ``polynomial_bytes`` (double precision), ``max_abs_tau_difference``
    [N m], ``relative_tau_difference`` (to max |tau|) and ``max_abs_r_difference`` [m] of
    the polynomial form's run from the tables' run, and whether that run ``diverged``.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    export : ControllerExport
        The export in table form.

    Returns
    -------
    dict
        The measurements (SI units).
    """
    table = dataclasses.replace(export, form="table")
    exact = closed_loop(scenario, table, ReferenceController(table))
    if not export.polynomials:  # the firmware's observer gains exist at the ticks only
        return {"table_bytes": table.table_bytes(), "polynomial_bytes": None,
                "max_abs_tau_difference": None, "relative_tau_difference": None,
                "max_abs_r_difference": None, "diverged": bool(exact["diverged"])}
    poly = dataclasses.replace(export, form="polynomial")
    approximate = closed_loop(scenario, poly, ReferenceController(poly))
    difference, r_difference = _differences(approximate, exact)
    return {
        "table_bytes": table.table_bytes(),
        "polynomial_bytes": poly.polynomial_bytes(),
        "max_abs_tau_difference": difference,
        "relative_tau_difference": difference / max(float(np.max(np.abs(exact["tau"]))), 1e-300),
        "max_abs_r_difference": r_difference,
        "diverged": bool(exact["diverged"]),
    }


def choose_form(scenario, export: ControllerExport, form: str = "auto",
                measured: dict | None = None) -> ControllerExport:
    """The export in ``form``; "auto" takes the piecewise polynomials when they take fewer
    bytes and their torque stays within :data:`POLYNOMIAL_TOLERANCE` (relative) of the
    tables' over the scenario's closed loop (``measured``: :func:`polynomial_alternative`),
    else the tables at Ts.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    export : ControllerExport
        The export in table form.
    form : {"auto", "table", "polynomial"}, optional
        The form asked for.
    measured : dict, optional
        :func:`polynomial_alternative` of the export, if already computed.

    Returns
    -------
    ControllerExport
        The export in the chosen form.
    """
    if form not in FORMS:
        raise ExportError(f"form must be one of {', '.join(FORMS)}, got {form!r}")
    if not export.polynomials:
        if form == "polynomial":
            raise ExportError(
                "this controller has no polynomial form: the observer gains of the rig's "
                "firmware exist at the ticks only; use form 'table' (or 'auto')",
                parameter="form",
            )
        form = "table"
    if form == "auto":
        measured = measured or polynomial_alternative(scenario, export)
        smaller = measured["polynomial_bytes"] < measured["table_bytes"]
        accurate = measured["relative_tau_difference"] <= POLYNOMIAL_TOLERANCE
        form = "polynomial" if smaller and accurate else "table"
    return dataclasses.replace(export, form=form)


# -- JSON --------------------------------------------------------------------------------
def export_json(scenario, export: ControllerExport, *, single: bool = False,
                check_samples: int = 20) -> dict:
    """The JSON export: the tables, the constants, the step's equations in words and the
    measurements and commands of the scenario's closed loop (``check``: run ``bb_init``,
    then ``bb_step`` on each ``y`` and compare with ``tau``; ``check_samples`` more
    samples after the last one exercise the rest row).

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    export : ControllerExport
        The export.
    single : bool, optional
        Single precision.
    check_samples : int, optional
        Samples after the last one in the check.

    Returns
    -------
    dict
        The JSON document.
    """
    dtype = np.float32 if single else np.float64

    def values(array):
        return [float(dtype(v)) for v in np.ravel(array)]

    run = closed_loop(scenario, export, ReferenceController(export, dtype),
                      extra_samples=check_samples)
    flops, comparisons = step_flops(export)
    return {
        "format": JSON_FORMAT,
        "version": JSON_VERSION,
        "description": export.description,
        "precision": "float32" if single else "float64",
        "controller": export.controller,
        "sample_time_s": export.sample_time,
        "samples": export.ticks,
        "measured": list(export.measured),
        "delay_samples": export.delay,
        "tau_resolution_Nm": export.tau_resolution,
        "disturbance_observer": export.disturbance,
        "observed": list(export.observed),
        "integral": export.integral,
        "tau_max_Nm": export.tau_max,
        "columns": list(export.columns),
        "first": export.first,
        "initial_row": values(export.initial_row),
        "initial_estimate": values(export.initial_estimate),
        "table": [values(r) for r in export.table],
        "rest_row": values(export.rest_row),
        "form": export.form,
        "row_rule": _row_rule(export),
        "step": _step_text(export),
        "flops_per_step": flops,
        "comparisons_per_step": comparisons,
        "check": {"y": [values(v) for v in run["y"]], "tau": values(run["tau"])},
        **({"polynomials": [_polynomial_json(p, values) for p in export.polynomials]}
           if export.form == "polynomial" else {}),
    }


def _row_rule(export: ControllerExport) -> str:
    if export.form == "polynomial":
        return ("sample k < samples reads, at t = k * sample_time_s, the columns of each "
                "entry of polynomials (see its rule); sample k >= samples reads rest_row")
    return ("sample k reads initial_row for k < first, table[k - first] while it lasts, "
            "then rest_row (also after the last sample)")


def _polynomial_json(table: PolynomialTable, values) -> dict:
    return {
        "columns": list(table.columns),
        "rule": "before if t < edges[0] (when given), after if t > edges[-1]; else the "
        "segment s (the last with edges[s] <= t), x = (t - edges[s]) * scales[s], "
        "j = trunc(x) clamped to [0, pieces[s] - 1], u = x - j, and column c = "
        "sum_d coefficients[first[s] + j][d][c] u^d by Horner's rule",
        "edges": values(table.edges),
        "scales": values(table.scales),
        "pieces": [int(v) for v in table.pieces],
        "first": [int(v) for v in table.first],
        "degree": table.degree,
        "coefficients": [[values(d) for d in piece] for piece in table.coefficients],
        "before": None if table.before is None else values(table.before),
        "after": values(table.after),
    }


def _step_text(export: ControllerExport) -> list:
    """The step program in words (C syntax on named columns), for a port."""
    statements, updates = step_program(export)

    def name(kind, value):
        return f"y[{value}]" if kind == "y" else "sample_time_s" if kind == "const" else value

    lines = []
    for target, expr in statements:
        if target == "fill":
            lines.append("at the first sample only: every slot of the delay line = "
                         "this sample's (v..., C xd...)")
        elif target == "quantize":
            lines.append(f"{expr} = tau_resolution_Nm * round_half_even({expr} / "
                         "tau_resolution_Nm)")
        elif target == "clamp":
            lines.append(f"{expr} = min(max({expr}, -tau_max_Nm), tau_max_Nm)")
        else:
            lines.append(f"{target} = {_render(expr, name)}")
    lines += [f"next {target} = {_render(expr, name)}" for target, expr in updates]
    lines.append("return tau")
    n = export.observer_states
    state = ([f"xd0..xd{n - 1}: the observer's estimate minus the nominal"
              + (" (xd4: d_hat [N m])" if export.disturbance else "") + ", from initial_estimate"]
             if n else []) + (
        ["z: the integral of r - r* [m s], from 0"] if export.integral else []) + (
        [f"dl<slot>_<entry>: the delay line, {export.delay} slots of {export.delay_width} "
         "entries (oldest first)"] if export.delay else [])
    return state + ["row: the columns of this sample's row"] + lines


# -- what the command writes -------------------------------------------------------------
def export_files(scenario, export: ControllerExport, *, fmt: str = "c",
                 single: bool = False) -> dict:
    """The files of ``bbtool export``: {file name: text} for ``fmt`` "c" (the header and
    the source) or "json".

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    export : ControllerExport
        The export.
    fmt : {"c", "json"}, optional
        The format.
    single : bool, optional
        Single precision.

    Returns
    -------
    dict of str to str
        Text by file name.
    """
    if fmt == "c":
        header, source = c_source(export, single=single)
        return {C_HEADER: header, C_SOURCE: source}
    if fmt == "json":
        from .io import to_json

        return {JSON_FILE: to_json(export_json(scenario, export, single=single))}
    raise ExportError(f"format must be c or json, got {fmt!r}")


def export_summary(scenario, export: ControllerExport, measured: dict, *,
                   single: bool = False) -> dict:
    """The figures ``bbtool export`` prints: the form, the bytes of both forms and how
    far the polynomials' torque is from the tables' (``measured``:
    :func:`polynomial_alternative`), the worst-case operations of one step and, with
    ``single``, :func:`float32_effect`.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    export : ControllerExport
        The export.
    measured : dict
        :func:`polynomial_alternative` of the export.
    single : bool, optional
        Single precision.

    Returns
    -------
    dict
        The figures (SI units).
    """
    flops, comparisons = step_flops(export)
    real = 4 if single else 8
    summary = {
        "description": export.description,
        "precision": "float32" if single else "float64",
        "form": export.form,
        "sample_time_s": export.sample_time,
        "samples": export.ticks,
        "measured": list(export.measured),
        "table_rows": int(export.table.shape[0]),
        "table_columns": len(export.columns),
        "table_bytes": export.table_bytes(real),
        "polynomial_bytes": export.polynomial_bytes(real) if export.polynomials else None,
        "polynomial_max_abs_tau_difference": measured["max_abs_tau_difference"],
        "polynomial_relative_tau_difference": measured["relative_tau_difference"],
        "polynomial_max_abs_r_difference": measured["max_abs_r_difference"],
        "flops_per_step": flops,
        "comparisons_per_step": comparisons,
        "closed_loop_diverged": measured["diverged"],
    }
    if single:
        summary["float32"] = float32_effect(scenario, export)
    return summary
