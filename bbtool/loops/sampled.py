"""Sampled-data control: the controller and observer in discrete time, the plant continuous.

python-control cannot sample a nonlinear system (``ct.sample_system`` takes no
``nlsys``) nor interconnect blocks with different time bases, so the loop is simulated
here sample interval by sample interval.  At every tick t_k = k Ts:

* the sensor reads r_k = r(t_k) + n(t_k) (the rig's noise, :mod:`bbtool.loops.rig`);
* state feedback: tau_k = tau*(t_k) - k(t_k)^T (x_k - x*(t_k)), with x_k the plant state
  and r_k in place of r; output feedback: the same law on the estimate
  x_hat_k = x*(t_k) + x_hat_delta_k;
* the torque is saturated (``tau_max``) and held constant on [t_k, t_k + Ts) (zero-order
  hold), plus the disturbance;
* with integral action (``scenario.integral_action``, :mod:`bbtool.design.integral`) the law is
  tau_k = tau*(t_k) - k(t_k)^T (x_k - x*(t_k)) - k_I(t_k) z_k with the gains of the
  5-state design, and the integral of r_k - r*(t_k) is discretized like the observer,
  by forward Euler: z_{k+1} = z_k + Ts (r_k - r*(t_k)), z_0 = 0;
* the observer of section 4.2 is discretized by the forward Euler method,

      x_hat_delta_{k+1} = x_hat_delta_k + Ts [A(t_k) x_hat_delta_k + b(t_k) (tau_k - tau*(t_k))
                                             + H(t_k) (r_k - r*(t_k) - x_hat_delta_{1,k})],

  consistent with the continuous observer as Ts -> 0 (it needs Ts well below the
  observer's time constant to stay stable).

A real rig's firmware (:class:`SampledLaw`, "the firmware loop"): the beam angle measured
too (``scenario.measure``), the extended-state disturbance observer
(``scenario.disturbance_observer``, :mod:`bbtool.design.rig_observer`), a measurement delay of
N samples, encoder and actuator quantization and angle noise (:class:`bbtool.loops.rig.Rig`).

The plant (eq. (1)-(2), the rig's actual parameters) is integrated by classical RK4 on
``ceil(Ts / 1 ms)`` equal steps per interval (:func:`substep_count`), the held torque plus
the disturbance at each step's midpoint (the disturbance is sampled on the rig's input grid,
:mod:`bbtool.loops.rig`); outputs at the requested times are taken on each step's cubic
Hermite interpolant (the slopes of eq. (2) at its ends under the step's torque), the held
signals of the tick the time falls in ([t_k, t_k + Ts)).  A run diverges at the end of the
first step at which the criterion of :mod:`bbtool.sim.divergence` fails (|r| reaches the
beam half-length, |theta| reaches pi/2, or the state is non-finite).

:class:`SampledLaw` is the discrete controller, observer and integrator of one tick;
:class:`HeldTorqueStepper` steps a batch of such loops, one stepper of the fixed-step
driver :func:`bbtool.sim.stepper.run_fixed_steps`.  One run (:func:`simulate_sampled`) is
a batch of one of :func:`simulate_sampled_batch` (each member with its own plant and noise:
the Monte Carlo studies of :mod:`bbtool.studies.montecarlo` with ``sample_time``), the
same bits as inside any batch.  The noise enters
the loop only at the ticks, so the batch steps on the sample intervals' substeps, not on
the noise grid: any Ts is accepted, the noise at a tick is the rig's noise joined linearly
between its samples (its own sample when Ts is a multiple of ``noise_dt``).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from ..base.errors import ParameterError
from ..paper.model import PlantArrays, state_derivative

__all__ = [
    "MAX_SUBSTEP",
    "check_sample_time",
    "substep_count",
    "SampledLaw",
    "HeldTorqueStepper",
    "held_torque_step",
    "sampled_initial_state",
    "sampled_criterion",
    "simulate_sampled",
    "simulate_sampled_batch",
]

#: Longest RK4 step of the plant between two ticks [s].
MAX_SUBSTEP = 1e-3


def check_sample_time(sample_time, t_end: float) -> float:
    """Ts [s] must be positive, finite and smaller than the horizon t_end.

    Parameters
    ----------
    sample_time : float
        Ts [s].
    t_end : float
        The horizon [s].

    Returns
    -------
    float
        Ts [s].

    Raises
    ------
    ParameterError
        If Ts is not a number, not in (0, t_end), or gives more than 10^6 samples.
    """
    from ..base.validate import real_number

    ts = real_number(sample_time, "sample time [s]", parameter="sample_time")
    if not 0.0 < ts < t_end:
        raise ParameterError(
            f"sample time must be positive and smaller than the horizon t_end = {t_end:g} s, "
            f"got {sample_time!r}"
        )
    if t_end / ts > 1e6:
        raise ParameterError(
            f"sample time {ts:g} s gives more than 10^6 samples on [0, {t_end:g}] s; "
            f"choose Ts >= {t_end / 1e6:g} s"
        )
    return ts


def substep_count(ts: float, max_substep: float = MAX_SUBSTEP) -> int:
    """RK4 steps of the plant per sample interval: ceil(Ts / max_substep), at least one.

    Parameters
    ----------
    ts : float
        Ts [s].
    max_substep : float
        Longest step [s].

    Returns
    -------
    int
        The number of steps.
    """
    return max(1, int(math.ceil(ts / max_substep - 1e-9)))


class SampledLaw:
    """The discrete-time blocks of a sampled-data loop at one tick t_k (module docstring):
    the state feedback of section 4.1 (or the observer-based one of section 4.2) evaluated
    at t_k and held, the observer's eq. of section 4.2 and the integral of r - r* stepped by
    forward Euler.  The equations are those of the continuous loop's blocks
    (:mod:`bbtool.design.loop`: :func:`~bbtool.design.loop.feedback_torque`,
    :func:`~bbtool.design.loop.observer_rate`, :func:`~bbtool.design.loop.integral_rate`,
    the sensor and the actuator limit), evaluated at the tick.

    Built from a scenario's design (nominal, gains k(t) or the 5-state gains of integral
    action, observer gains H(t) and the entries of A(t), b(t)) and the rig's torque limit.
    :meth:`tick` works on one run (rows of floats) and on a batch (rows of arrays of shape
    (B,)) alike, element by element.

    **The firmware loop** (:attr:`extended`: ``scenario.measure == ("r", "theta")``,
    ``scenario.disturbance_observer``, or a rig with ``delay``, ``tau_resolution``,
    ``angle_resolution`` or ``angle_noise_std``; :meth:`step`).  This is the controller a
    code generator must reproduce.  At tick k, t_k = k Ts, in this order:

    1. *Sample.*  r_k = r(t_k) + n_r(t_k) [m] and
       theta_k = q(theta(t_k) + n_theta(t_k), angle_resolution) [rad], q(v, s) = s round(v / s)
       (``numpy.round``: ties to even; q(v, 0) = v).  The measured deviation is
       v_k = (r_k - r*(t_k), r_dot(t_k) - r_dot*(t_k), theta_k - theta*(t_k),
       theta_dot(t_k) - theta_dot*(t_k)) (state feedback reads the velocities exactly),
       and, with an observer, the predicted outputs c_k = C x_hat_delta_k: the rows of the
       measured signals in the order (r, theta), y_delta = (v_1) or (v_1, v_3).
    2. *Delay.*  The law uses the pair (v, c) of tick k - N (N = ``delay``); a FIFO of the
       last N pairs, filled with the pair of tick 0 at tick 0 (before the first
       measurement arrives the law sees that measurement).  N = 0: the pair of tick k.
    3. *Command.*  u_k = tau*(t_k) - k(t_k)^T e - k_I(t_k) z_k - d_hat_k, with e =
       x_hat_delta_k (output feedback) or v_{k-N} (state feedback); k_I z with integral
       action, d_hat (the fifth observer state) with the disturbance observer.
    4. *Actuator.*  tau_k = clip(q(u_k, tau_resolution), -tau_max, tau_max) [N m], held on
       [t_k, t_k + Ts) (plus the rig's torque disturbance).
    5. *Update* (forward Euler), with the innovation nu = y_delta_{k-N} - c_{k-N}:
       x_hat_delta_{k+1} = x_hat_delta_k + Ts [A_o(t_k) x_hat_delta_k + b_o(t_k)
       (tau_k - tau*(t_k)) + H(t_k) nu] (A_o, b_o, H of :mod:`bbtool.design.rig_observer`; the
       model's torque is tau_k + d_hat_k), z_{k+1} = z_k + Ts v_{1,k-N}.

    The discrete states are stored after the plant's, in the order x_hat_delta (4, or 5
    with d_hat), z, then the FIFO (oldest first, each entry v (4) then c (p)).  With N = 0,
    no quantization and one output this is :meth:`tick` (the same numbers).

    Parameters
    ----------
    scenario : Scenario
        The design and the rig (:class:`bbtool.studies.scenarios.Scenario`).
    nominal : NominalTrajectory, optional
        The scenario's nominal, if already planned.
    """

    def __init__(self, scenario, nominal=None) -> None:
        from .rig import Rig

        self.nominal = scenario.nominal() if nominal is None else nominal
        rig = scenario.rig or Rig()
        self.scenario = scenario
        self.measure = tuple(scenario.measure)
        self.disturbance = bool(scenario.disturbance_observer)
        #: The firmware and observer of a real rig (:meth:`step`) rather than the paper's
        #: loop (:meth:`tick`): two outputs, a disturbance observer, delay or quantization.
        self.extended = scenario.firmware
        self.integral = scenario.integral_action
        self.output = scenario.controller == "output"
        if self.extended:  # the observer is that of bbtool.design.rig_observer
            from ..design.feedback import StateFeedback

            feedback = StateFeedback(
                self.nominal, scenario.poles, scenario.design, scenario.max_gain,
                scenario.lqr_weights,
            )
        else:
            feedback, observer = scenario.gain_schedules(self.nominal)
        if self.integral:  # the 5-state gains of the scenario's design
            self.gains = scenario.integral_feedback(self.nominal).schedule
        else:
            self.gains = feedback.schedule
        if self.output and not self.extended:
            from .blocks import linearization_schedule

            self.observer_gains = observer.schedule
            self.entries = linearization_schedule(self.nominal)
        self.limit = math.inf if rig.tau_max is None else float(rig.tau_max)
        if self.extended:
            self._extend(rig)

    def _extend(self, rig) -> None:
        from ..design.rig_observer import MEASURED_SIGNALS, check_observer_observability
        from ..paper.ltv import linearization_schedule

        self.delay = rig.delay
        self.angle_noise_std = rig.angle_noise_std
        self.angle_resolution = rig.angle_resolution
        self.tau_resolution = rig.tau_resolution
        self.observing = self.output or self.disturbance
        self.n_observer = (5 if self.disturbance else 4) if self.observing else 0
        self.measured_rows = [MEASURED_SIGNALS[name] for name in self.measure]
        self.width = 4 + (len(self.measure) if self.observing else 0)
        if self.observing:
            self.entries = linearization_schedule(self.nominal)
            if self.disturbance:
                check_observer_observability(self.scenario, self.nominal)
        self._tables: dict = {}

    @property
    def nstates(self) -> int:
        """Plant (4), observer's x_hat_delta (4, output feedback; 5 with the disturbance
        estimate d_hat), integral z (1), and the delay buffer (``delay`` x ``width``)."""
        if not self.extended:
            return 4 + (4 if self.output else 0) + (1 if self.integral else 0)
        return 4 + self.n_observer + (1 if self.integral else 0) + self.delay * self.width

    def observer_table(self, ts: float, t_end: float) -> np.ndarray:
        """H(t_k) at the ticks t_k = k Ts < t_end, shape (K, n, p)
        (:func:`bbtool.design.rig_observer.rig_observer_gains`; computed once per Ts).

        Parameters
        ----------
        ts : float
            Ts [s].
        t_end : float
            The horizon [s].

        Returns
        -------
        ndarray, shape (K, n, p)
            The gains at the ticks.
        """
        key = (float(ts), float(t_end))
        if key not in self._tables:
            from ..design.rig_observer import rig_observer_gains

            count = int(math.ceil(t_end / ts - 1e-9))
            ticks = np.arange(count) * ts
            self._tables[key] = rig_observer_gains(self.scenario, self.nominal, ticks)
        return self._tables[key]

    def step(self, k: int, t: float, ts: float, X, noise, angle_noise, H=None):
        """One tick of the rig's firmware (class docstring), on X of shape (nstates, B).

        Returns (tau_command, tau_sat, discrete, measured): the command and the saturated,
        quantized torque held on [t_k, t_k + Ts), the discrete states at t_k + Ts (the rows
        X[4:] of the next tick) and the measured (r_k, theta_k).

        Parameters
        ----------
        k : int
            The tick's index.
        t : float
            t_k [s].
        ts : float
            Ts [s].
        X : ndarray, shape (nstates, B)
            Plant and discrete states at t_k.
        noise : float or ndarray, shape (B,)
            Noise on the measured r at t_k [m].
        angle_noise : float or ndarray, shape (B,)
            Noise on the measured theta at t_k [rad].
        H : ndarray, shape (n, p), optional
            The observer gains H(t_k), row k of :meth:`observer_table` (with an observer).

        Returns
        -------
        tuple
            ``(tau_command, tau_sat, discrete, measured)`` as above.
        """
        from ..design.loop import feedback_torque
        from ..design.rig_observer import quantize

        r_ref, r_ref_dot, theta_ref, theta_ref_dot, tau_ref = self.nominal.outputs(t)
        gains = self.gains(t).tolist()
        r_measured = X[0] + noise
        theta_measured = quantize(X[2] + angle_noise, self.angle_resolution)
        current = [r_measured - r_ref, X[1] - r_ref_dot, theta_measured - theta_ref,
                   X[3] - theta_ref_dot]
        o, n_o = 4, self.n_observer
        xd = X[o:o + n_o]
        if self.observing:
            current += [xd[row] for row in self.measured_rows]
        z_row = o + n_o
        buffer_start = z_row + (1 if self.integral else 0)
        buffer_next = None
        if self.delay:
            buffer = X[buffer_start:].reshape(self.delay, self.width, -1)
            if k == 0:  # before the first measurement reaches the law: that measurement
                buffer = np.broadcast_to(np.array(current), buffer.shape)
            delayed = list(buffer[0])
            buffer_next = np.concatenate([buffer[1:], np.array(current)[None]])
        else:
            delayed = current
        error = xd[:4] if self.output else delayed[:4]
        # the law of sec. 4.1 on the deviation e (the nominal's part already taken out)
        tau_command = feedback_torque(gains, (*error, 0.0, 0.0, 0.0, 0.0, tau_ref),
                                      X[z_row] if self.integral else None)
        if self.disturbance:
            tau_command = tau_command - xd[4]  # the estimated disturbance, fed forward
        tau_sat = np.clip(quantize(tau_command, self.tau_resolution), -self.limit, self.limit)
        rows = []
        if self.observing:
            a21, a23, a24, a41, a42, a43, a44, b4 = self.entries(t).tolist()
            innovation = [delayed[row] - delayed[4 + j]
                          for j, row in enumerate(self.measured_rows)]
            du = tau_sat - tau_ref
            if self.disturbance:
                du = du + xd[4]
            rates = [
                xd[1],
                a21 * xd[0] + a23 * xd[2] + a24 * xd[3],
                xd[3],
                a41 * xd[0] + a42 * xd[1] + a43 * xd[2] + a44 * xd[3] + b4 * du,
            ] + ([0.0 * xd[4]] if self.disturbance else [])
            for i in range(n_o):
                for j, nu in enumerate(innovation):
                    rates[i] = rates[i] + H[i, j] * nu
            rows += [xd[i] + ts * rates[i] for i in range(n_o)]
        if self.integral:
            rows.append(X[z_row] + ts * delayed[0])  # forward Euler on r_k-N - r*(t_k-N)
        width = np.shape(X)[1]
        discrete = np.array(rows).reshape(len(rows), width) if rows else np.empty((0, width))
        if buffer_next is not None:
            discrete = np.concatenate([discrete, buffer_next.reshape(-1, discrete.shape[1])])
        return tau_command, tau_sat, discrete, (r_measured, theta_measured)

    def tick(self, t: float, ts: float, x, xd, z, noise):
        """The command at t_k [s] and the discrete states at t_k + Ts.

        Parameters
        ----------
        t, ts : float
            The tick t_k and the period Ts [s].
        x : sequence of 4 rows
            The plant state (r, r_dot, theta, theta_dot) at t_k [SI units].
        xd : sequence of 4 rows or None
            The observer's x_hat_delta_k (output feedback), else None.
        z : row or None
            The integral z_k [m s] (integral action), else None.
        noise : row
            The measurement noise n(t_k) [m].

        Returns
        -------
        tau_command, tau_sat, xd_next, z_next
            The command tau_k [N m], saturated (held on [t_k, t_k + Ts)), and
            x_hat_delta_{k+1}, z_{k+1} (None where there is none).
        """
        from ..design.loop import (
            feedback_torque,
            integral_rate,
            measured_position,
            observer_estimate,
            observer_rate,
            saturated_torque,
        )

        nominal = tuple(self.nominal.outputs(t))  # r_ref, r_ref_dot, theta_ref, ..., tau_ref
        r_measured = measured_position(x[0], noise)
        if self.output:
            fed = observer_estimate(xd, (r_measured, None, *nominal))
        else:
            fed = (r_measured, x[1], x[2], x[3])
        tau_command = feedback_torque(self.gains(t).tolist(), (*fed, *nominal), z)
        tau_sat = saturated_torque(tau_command, self.limit)
        z_next = z + ts * integral_rate(r_measured, nominal[0]) if self.integral else None
        xd_next = None
        if self.output:  # forward Euler on the observer of sec. 4.2
            rates = observer_rate(self.entries(t).tolist(), self.observer_gains(t).tolist(), xd,
                                  (r_measured, tau_sat, *nominal))  # fmt: skip
            xd_next = [row + ts * rate for row, rate in zip(xd, rates, strict=True)]
        return tau_command, tau_sat, xd_next, z_next


def held_torque_step(x: np.ndarray, tau_applied, h: float, plant) -> np.ndarray:
    """One classical RK4 step of the plant, eq. (2), under a constant torque [N m].

    ``x`` is a state of shape (4,) (plain floats are used inside) or a batch of shape
    (4, B) with ``plant`` a :class:`bbtool.paper.model.PlantArrays` and ``tau_applied`` (B,).

    Parameters
    ----------
    x : ndarray, shape (4,) or (4, B)
        The plant's state (r [m], r_dot [m/s], theta [rad], theta_dot [rad/s]).
    tau_applied : float or ndarray, shape (B,)
        The torque [N m].
    h : float
        Step size [s].
    plant : PlantParameters or PlantArrays
        The plant.

    Returns
    -------
    ndarray
        The state after the step, shaped like ``x``.
    """

    from ..sim.stepper import rk4_step

    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        def f(state, out):
            out[:] = state_derivative(state.tolist(), tau_applied, plant)
    else:
        def f(state, out):
            out[...] = state_derivative(state, tau_applied, plant)

    f0 = np.empty_like(x)
    f(x, f0)
    return rk4_step(f, f, h, x, f0, [np.empty_like(x) for _ in range(4)], np.empty_like(x))


def sampled_initial_state(scenario, law: SampledLaw) -> np.ndarray:
    """Plant state, observer's x_hat_delta (output feedback) and z = 0 (integral action) at
    t = 0, as :func:`bbtool.loops.diagram.initial_state` gives them for the continuous loop.

    Parameters
    ----------
    scenario : Scenario
        Its initial state and estimate.
    law : SampledLaw
        The discrete blocks.

    Returns
    -------
    ndarray, shape (law.nstates,)
        The loop's state at t = 0.
    """
    from .diagram import initial_state

    # x, x_hat_delta (and d_hat = 0), z = 0, an empty delay buffer
    observer = law.observing if law.extended else law.output
    base = initial_state(SimpleNamespace(nstates=8 if observer else 4), law.nominal,
                         scenario.plant_x0, scenario.observer_xhat0)
    return np.concatenate([base, np.zeros(law.nstates - base.size)])


def sampled_criterion(scenario):
    """The divergence criterion of a scenario's run: the simulated plant's beam half-length.

    Parameters
    ----------
    scenario : Scenario
        The scenario.

    Returns
    -------
    DivergenceCriterion
        The limits of its runs.
    """
    from ..sim.divergence import DivergenceCriterion
    from .rig import Rig

    return DivergenceCriterion((scenario.rig or Rig()).plant(scenario.plant).beam_length)


def simulate_sampled(
    scenario, sample_time: float, *, max_substep: float = MAX_SUBSTEP, index: int = 0
):
    """Simulate a scenario with a sampled-data controller (and observer) at period Ts.

    ``index`` is the run whose noise is used (:func:`bbtool.loops.rig.noise_samples`; a single
    ``bbtool simulate`` is run 0, a Monte Carlo study's run i is run i).

    Returns a ``control.TimeResponseData`` with the outputs of the continuous loop
    (``r, r_dot, theta, theta_dot, tau, r_ref, ...``, + ``r_hat, ...`` for output
    feedback) and ``diverged``, ``diverged_at``, ``divergence`` like
    :func:`bbtool.loops.diagram.simulate`.  ``tau`` is the held, saturated command.

    Parameters
    ----------
    scenario : Scenario
        The design, rig, initial state and horizon.
    sample_time : float
        Ts [s].
    max_substep : float
        Longest RK4 step of the plant between two ticks [s].
    index : int
        The run whose noise is used.

    Returns
    -------
    TimeResponseData
        As above.


    Examples
    --------
    The sampled-data loop approaches the continuous one to first order in Ts: halving Ts
    halves the largest difference in r(t) (RK4 steps of 5 ms for the plant suffice here):

    >>> import numpy as np
    >>> from bbtool.studies.scenarios import Scenario, run_scenario
    >>> scenario = Scenario()
    >>> r = run_scenario(scenario).outputs["r"]
    >>> gaps = [np.abs(simulate_sampled(scenario, ts, max_substep=0.005).outputs["r"] - r).max()
    ...         for ts in (0.02, 0.01)]
    >>> round(float(gaps[1] / gaps[0]), 2), bool(gaps[1] < 0.02)
    (0.5, True)
    """
    from .diagram import OUTPUT_LOOP_OUTPUTS, STATE_LOOP_OUTPUTS
    from .rig import Rig

    _check_scenario(scenario)
    ts = check_sample_time(sample_time, scenario.t_end)
    law = SampledLaw(scenario)
    rig = scenario.rig or Rig()
    times, U = sampled_inputs(rig, scenario.t_end, index)
    labels = list(OUTPUT_LOOP_OUTPUTS if law.output else STATE_LOOP_OUTPUTS)
    if law.extended:
        labels += ["tau_applied", "r_measured", "theta_measured"]
        if law.disturbance:
            labels.append("d_hat")
    names = ["tau_sat" if name == "tau" else name for name in labels]
    x0 = sampled_initial_state(scenario, law)
    res = simulate_sampled_batch(
        law, ts, scenario.timepts, x0[None], _plant_dict(rig, scenario), times,
        U.T[:, :, None], criterion=sampled_criterion(scenario),
        output_names=[*names, "tau_peak"], max_substep=max_substep,
    )
    # tau is held: its peak is the largest command applied, not a curve through samples
    held_peaks = {"tau": float(res.final_outputs[0, -1])}
    res.outputs, res.final_outputs = res.outputs[:, :-1], res.final_outputs[:, :-1]
    res.output_labels = labels
    res.sysname = f"sampled_{scenario.controller}_feedback"
    return res.response(
        0, title=None, sample_time=ts, reference=getattr(law.nominal, "reference", None),
        held_peaks=None if law.extended else held_peaks,
        window_peaks=None if res.diverged[0] else res.window_report(0),
    )


#: What :func:`simulate_sampled` reads of its scenario
#: (a :class:`bbtool.studies.scenarios.Scenario`).
_SCENARIO_FIELDS = ("nominal", "rig", "plant", "controller", "t_end", "timepts", "plant_x0",
                    "observer_xhat0", "measure", "firmware", "integral_action")


def _check_scenario(scenario) -> None:
    """A ParameterError unless ``scenario`` has the fields of a bbtool Scenario."""
    if not all(hasattr(scenario, name) for name in _SCENARIO_FIELDS):
        from ..base.validate import instance_of

        instance_of(scenario, "scenario", (), "a bbtool Scenario")


def sampled_inputs(rig, t_end: float, index: int = 0):
    """The input grid and the array U of run ``index`` for the sampled loop: the rows
    (r_noise [m], tau_dist [N m]) of :func:`bbtool.loops.rig.exogenous_inputs`, and theta_noise
    [rad] (from ``default_rng([seed, index, 2])``) when the rig has angle noise."""
    from .rig import ANGLE_NOISE_STREAM, exogenous_inputs, noise_samples

    times, U = exogenous_inputs(rig, t_end, index)
    if rig.angle_noise_std > 0.0:
        angle = noise_samples(rig.seed, index, times.size, rig.angle_noise_std,
                              (ANGLE_NOISE_STREAM,))
        U = np.vstack([U, angle[None]])
    return times, U


def _plant_dict(rig, scenario) -> dict:
    plant = rig.plant(scenario.plant)
    return {key: getattr(plant, key) for key in ("m", "R", "J", "J_B", "g")}


#: Outputs :func:`simulate_sampled_batch` can sample: the plant's state, the nominal, the
#: held command before and after saturation, the torque on the beam, the observer's estimate,
#: the largest |tau_sat| [N m] of the ticks so far.
SAMPLED_OUTPUTS = (
    "r", "r_dot", "theta", "theta_dot", "r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot",
    "tau_ref", "tau", "tau_sat", "tau_applied", "r_hat", "r_dot_hat", "theta_hat",
    "theta_dot_hat", "r_measured", "theta_measured", "d_hat", "tau_peak",
)

_STATE = ("r", "r_dot", "theta", "theta_dot")
_REFERENCE = ("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot", "tau_ref")
_HATS = ("r_hat", "r_dot_hat", "theta_hat", "theta_dot_hat")

#: Outputs of the firmware loop only (:attr:`SampledLaw.extended`): the measured ball
#: position [m] and beam angle [rad] at the last tick, and the disturbance estimate [N m].
_EXTENDED = ("r_measured", "theta_measured", "d_hat")


def simulate_sampled_batch(
    law: SampledLaw,
    sample_time: float,
    timepts,
    initial_states,
    plants: dict,
    input_times,
    inputs,
    *,
    criterion=None,
    output_names=SAMPLED_OUTPUTS[:12],
    record=None,
    max_substep: float = MAX_SUBSTEP,
):
    """A batch of sampled-data loops at period Ts, each member its own plant and inputs.

    The semantics of :func:`simulate_sampled` (module docstring), member by member: at
    each tick t_k = k Ts the discrete blocks (:meth:`SampledLaw.tick`) read r(t_k) plus
    the member's noise at t_k (joined linearly between its samples); between ticks the
    plant is integrated by RK4 on :func:`substep_count` equal steps under the held
    torque plus the disturbance at each step's midpoint.  Every operation is element by
    element, so a member's result does not depend on the rest of its batch.

    Parameters
    ----------
    law : SampledLaw
    sample_time : float
        Ts [s] (:func:`check_sample_time` against the horizon ``timepts[-1]``).
    timepts : array_like, shape (N,)
        Sample times [s], increasing from 0; the last is the horizon.
    initial_states : array_like, shape (B, law.nstates)
        Plant state, observer's x_hat_delta, integral (:func:`sampled_initial_state`).
    plants : dict
        The members' plants: ``m, R, J, J_B, g`` [SI units], floats or arrays (B,).
    input_times, inputs
        The input grid [s] and the inputs (r_noise [m], tau_dist [N m]) as in
        :func:`bbtool.sim.fixed_step.simulate_on_grid`: an array (M, 2, B) or a stream.
    criterion : bbtool.sim.divergence.DivergenceCriterion, optional
        Checked at the end of every step (default: a 1 m beam, pi/2).
    output_names : sequence of str
        Outputs to sample, from :data:`SAMPLED_OUTPUTS` (``tau`` the held command,
        ``tau_applied`` the saturated command plus the disturbance of the step).
    record : object, optional
        Receives the samples (:class:`bbtool.sim.fixed_step.OutputRecord` by default).
    max_substep : float
        Longest RK4 step of the plant between two ticks [s] (:func:`substep_count`).

    Returns
    -------
    bbtool.sim.result.BatchResponse
        A member that diverged has NaN samples from its divergence time on (the end of
        the step at which the criterion failed).
    """
    from ..base.convergence import settling_times
    from ..base.validate import number_array
    from ..sim.divergence import DivergenceCriterion
    from ..sim.result import BatchResponse
    from ..sim.stepper import InputRows, OutputRecord, run_fixed_steps
    from ..sim.window import WindowPeaks

    T = number_array(timepts, "timepts", parameter="timepts")
    if T.ndim != 1 or T.size < 2 or T[0] != 0.0 or not np.all(np.diff(T) > 0):
        raise ParameterError("timepts must be at least 2 increasing times from 0")
    t_end = float(T[-1])
    ts = check_sample_time(sample_time, t_end)
    grid = number_array(input_times, "input_times", parameter="input_times")
    if grid.ndim != 1 or grid.size < 2 or grid[0] > 0.0 or grid[-1] < t_end:
        raise ParameterError("input_times must be at least 2 times spanning timepts")
    X = np.array(initial_states, dtype=float, ndmin=2).T.copy()  # (nstates, B)
    n, nb = X.shape
    if n != law.nstates:
        raise ParameterError(f"initial_states must have shape (B, {law.nstates}), got {X.T.shape}")
    names = tuple(output_names)
    unknown = [name for name in names if name not in SAMPLED_OUTPUTS]
    if unknown or (not law.output and set(names) & set(_HATS)):
        raise ParameterError(f"unknown outputs {unknown or names}; valid: {SAMPLED_OUTPUTS}")
    if law.extended:
        if "d_hat" in names and not law.disturbance:
            raise ParameterError("output d_hat needs the disturbance observer")
    elif set(names) & set(_EXTENDED):
        raise ParameterError(f"outputs {sorted(set(names) & set(_EXTENDED))} need the rig's "
                             "firmware loop (a measured angle, delay or disturbance observer)")
    angle_noise = law.extended and law.angle_noise_std > 0.0
    full_record = record is None
    if full_record:
        record = OutputRecord(nb, len(names), T.size)
    plant = PlantArrays(**{k: np.broadcast_to(np.asarray(plants[k], dtype=float), (nb,)).copy()
                           for k in _PLANT_KEYS})
    substeps = substep_count(ts, max_substep)
    starts, ends, sizes = _substeps(ts, t_end, substeps)
    stepper = HeldTorqueStepper(law, ts, t_end, substeps, X, plant,
                                InputRows(inputs, grid.size, 3 if angle_noise else 2, nb), grid,
                                names, law.nominal.output_array(T).T)  # fmt: skip
    res = BatchResponse.unfinished(T, names, nb, n)
    window = WindowPeaks(nb, settling_times(0.0, t_end)[0],
                         lambda times: law.nominal.output_array(times).T[:4])  # fmt: skip
    run_fixed_steps(stepper, res, starts, ends, criterion or DivergenceCriterion(), record, window,
                    sizes)
    res.outputs = record.outputs if full_record else None
    return res


_PLANT_KEYS = ("m", "R", "J", "J_B", "g")


def _substeps(ts: float, t_end: float, substeps: int) -> tuple[np.ndarray, ...]:
    """The starts, ends and sizes [s] of the plant's steps: ``substeps`` equal steps per
    sample interval [k Ts, (k + 1) Ts] (the last one ending at t_end).  A step ends where the
    next one starts (a tick at t_k exactly), within rounding of its start plus its size."""
    starts, sizes = [], []
    t, k = 0.0, 0
    while t < t_end - 1e-12:
        t_next = min((k + 1) * ts, t_end)
        h = (t_next - t) / substeps
        for j in range(substeps):
            starts.append(t + j * h)
            sizes.append(h)
        t, k = t_next, k + 1
    return np.array(starts), np.array([*starts[1:], t_end]), np.array(sizes)


class HeldTorqueStepper:
    """A batch of sampled-data loops (the :class:`bbtool.sim.stepper.Stepper` of
    :func:`simulate_sampled_batch`): at the first step of each sample interval the discrete
    blocks (:class:`SampledLaw`) read the plant and set the held torque and the discrete
    states of the next tick, then the plant (eq. (2)) takes one classical RK4 step per
    substep under the held torque plus the disturbance at the substep's midpoint.  The
    dense output is the plant state's cubic Hermite interpolant on each substep (its
    slopes under that substep's torque); a member leaves at the end of the first substep
    whose end fails the criterion.

    Parameters
    ----------
    law : SampledLaw
        The discrete blocks.
    ts : float
        Ts [s].
    t_end : float
        The horizon [s].
    substeps : int
        Plant steps per sample interval.
    X : ndarray, shape (law.nstates, B)
        The loop's states at t = 0.
    plant : PlantArrays
        The members' plants.
    inputs : InputRows
        The inputs (r_noise [m], tau_dist [N m][, theta_noise [rad]]).
    grid : ndarray, shape (M,)
        The input grid [s].
    names : tuple of str
        The outputs sampled (:data:`SAMPLED_OUTPUTS`).
    reference : ndarray, shape (5, N)
        The nominal at the sample times.
    """

    exact_exit = False
    carry = False

    def __init__(self, law, ts, t_end, substeps, X, plant, inputs, grid, names,
                 reference) -> None:
        self.law, self.ts, self.substeps, self.X, self.plant = law, ts, substeps, X, plant
        self.inputs, self.names, self.reference = inputs, names, reference
        self.grid, self.cell = grid.tolist(), 0
        self.H_table = (law.observer_table(ts, t_end) if law.extended and law.observing
                        else None)  # fmt: skip
        self.y0 = self.y1 = X[:4]
        self._f1 = None
        self.work = None
        self.tau_peak = np.zeros(X.shape[1])
        self._tick(0, 0.0)
        self.held["tau_applied"] = self.held["tau_sat"]

    def _input_at(self, t: float, row: int) -> np.ndarray:
        """Input ``row`` of the batch at t [s] (never decreasing from call to call), joined
        linearly between its samples."""
        from ..sim.stepper import interpolate_inputs

        grid, cell = self.grid, self.cell
        while cell < len(grid) - 2 and grid[cell + 1] <= t:  # the last sample at or before t
            cell += 1
        self.cell = cell
        lo, hi = self.inputs.pair(cell)
        weight = float((t - grid[cell]) / (grid[cell + 1] - grid[cell]))
        return interpolate_inputs(lo[row], hi[row], weight, np.empty(lo.shape[1]))

    def _tick(self, k: int, t: float) -> None:
        """The discrete blocks at the tick t_k = ``t`` [s]: the held signals and the
        discrete states of the next tick."""
        law, X = self.law, self.X
        held = {}
        if law.extended:
            angle = self._input_at(t, 2) if law.angle_noise_std > 0.0 else 0.0
            H = None if self.H_table is None else self.H_table[k]
            tau_command, tau_sat, self._next, measured = law.step(
                k, t, self.ts, X, self._input_at(t, 0), angle, H)
            held = {"r_measured": measured[0], "theta_measured": measured[1]}
            if law.disturbance:
                held["d_hat"] = X[8]
        else:
            tau_command, tau_sat, xd_next, z_next = law.tick(
                t, self.ts, X[:4], X[4:8] if law.output else None,
                X[-1] if law.integral else None, self._input_at(t, 0))
            rows = [*(xd_next or ()), *([z_next] if law.integral else [])]
            self._next = np.array(rows).reshape(len(rows), X.shape[1])
        if law.output:  # the estimate x_hat_delta_k, held on the interval
            held.update({f"delta_{name}": X[4 + i] for i, name in enumerate(_HATS)})
        self.tau_peak = np.maximum(self.tau_peak, np.abs(tau_sat))
        self.held = {**held, "tau": tau_command, "tau_sat": tau_sat, "tau_peak": self.tau_peak}

    def step(self, j: int, t: float, h: float, t_new: float) -> None:
        """One plant step from ``t`` to ``t_new`` [s], after the tick if it starts one.

        Parameters
        ----------
        j : int
            The step's index.
        t, h, t_new : float
            Its start, size and end [s].
        """
        from ..sim.stepper import rk4_step

        if j and j % self.substeps == 0:  # a tick: the discrete states are those of t_k
            self.X[4:] = self._next
            self._tick(j // self.substeps, t)
        x = self.X[:4]
        if self.work is None or self.work[0].shape != x.shape:
            self.work = [np.empty_like(x) for _ in range(5)]
        tau, plant = self.held["tau_sat"] + self._input_at(t + 0.5 * h, 1), self.plant

        def f(state, out):
            out[...] = state_derivative(state, tau, plant)

        self.held["tau_applied"], self._f = tau, f
        self.y0 = x.copy()
        self.f0, self._f1 = self.work[4], None
        f(x, self.f0)
        rk4_step(f, f, h, self.y0, self.f0, self.work[:4], x)
        self.y1 = x

    def slopes(self) -> tuple[np.ndarray, np.ndarray]:
        """The plant's derivatives at the last step's ends under its torque.

        Returns
        -------
        tuple of ndarray
            ``(f0, f1)``, each (4, M).
        """
        if self._f1 is None:
            self._f1 = np.empty_like(self.y1)
            self._f(self.y1, self._f1)
        return self.f0, self._f1

    def outputs(self, t: float, y: np.ndarray, columns, sample) -> np.ndarray:
        """The sampled outputs at ``t`` [s]: the plant states ``y`` of ``columns`` (None:
        all), the held command and estimate, the nominal.

        Parameters
        ----------
        t : float
            The time [s].
        y : ndarray, shape (4, K)
            The plant's states.
        columns : ndarray of int or None
            Their columns.
        sample : int or None
            The index of ``t`` among the sample times (the nominal is then looked up).

        Returns
        -------
        ndarray, shape (noutputs, K)
            The outputs.
        """
        reference = self.law.nominal.outputs(t) if sample is None else self.reference[:, sample]
        out = np.empty((len(self.names), y.shape[1]))
        for row, name in enumerate(self.names):
            if name in _STATE:
                out[row] = y[_STATE.index(name)]
            elif name in _REFERENCE:
                out[row] = reference[_REFERENCE.index(name)]
            else:
                value = (reference[_HATS.index(name)] + self.held[f"delta_{name}"]
                         if name in _HATS else self.held[name])  # fmt: skip
                out[row] = value[columns] if columns is not None and np.ndim(value) else value
        return out

    def state(self, columns: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The loop's states of ``columns``: the plant's ``y``, the discrete states of the
        current tick.

        Parameters
        ----------
        columns : ndarray of int
            The columns.
        y : ndarray, shape (4, K)
            Their plant states.

        Returns
        -------
        ndarray, shape (nstates, K)
            The states.
        """
        return np.concatenate([y, self.X[4:, columns]])

    def select(self, keep: np.ndarray) -> None:
        """Keep the columns where ``keep`` holds.

        Parameters
        ----------
        keep : ndarray of bool, shape (M,)
            The columns kept.
        """
        self.inputs.select(keep)
        self.X = self.X[:, keep]
        self.plant = PlantArrays(**{k: getattr(self.plant, k)[keep] for k in _PLANT_KEYS})
        self.y1 = self.X[:4]
        if self._f1 is not None:
            self._f1 = self._f1[:, keep]
        self.held = {k: v[keep] if np.ndim(v) else v for k, v in self.held.items()}
        self.tau_peak = self.held["tau_peak"]
        self._next = self._next[:, keep]
