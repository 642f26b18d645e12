"""Sampled-data control: the controller and observer in discrete time, the plant continuous.

python-control cannot sample a nonlinear system (``ct.sample_system`` takes no
``nlsys``) nor interconnect blocks with different time bases, so the loop is simulated
here sample interval by sample interval.  At every tick t_k = k Ts:

* the sensor reads r_k = r(t_k) + n(t_k) (the rig's noise, :mod:`bbtool.rig`);
* state feedback: tau_k = tau*(t_k) - k(t_k)^T (x_k - x*(t_k)), with x_k the plant state
  and r_k in place of r; output feedback: the same law on the estimate
  x_hat_k = x*(t_k) + x_hat_delta_k;
* the torque is saturated (``tau_max``) and held constant on [t_k, t_k + Ts) (zero-order
  hold), plus the disturbance;
* with integral action (``scenario.integral_pole``, :mod:`bbtool.integral`) the law is
  tau_k = tau*(t_k) - k(t_k)^T (x_k - x*(t_k)) - k_I(t_k) z_k with the gains of the
  5-state design, and the integral of r_k - r*(t_k) is discretized like the observer,
  by forward Euler: z_{k+1} = z_k + Ts (r_k - r*(t_k)), z_0 = 0;
* the observer of section 4.2 is discretized by the forward Euler method,

      x_hat_delta_{k+1} = x_hat_delta_k + Ts [A(t_k) x_hat_delta_k + b(t_k) (tau_k - tau*(t_k))
                                             + H(t_k) (r_k - r*(t_k) - x_hat_delta_{1,k})],

  consistent with the continuous observer as Ts -> 0 (it needs Ts well below the
  observer's time constant to stay stable).

The plant (eq. (1)-(2), the rig's actual parameters) is integrated by classical RK4 with
at least ``substeps`` steps per interval and no step longer than 1 ms; outputs at the
requested times are interpolated linearly between those steps.  A run diverges when
|theta| reaches pi/2 or the state becomes non-finite (checked at every step).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from .errors import ParameterError
from .model import state_derivative

__all__ = ["check_sample_time", "simulate_sampled"]


def check_sample_time(sample_time, t_end: float) -> float:
    """Ts [s] must be positive, finite and smaller than the horizon t_end."""
    try:
        ts = float(sample_time)
    except (TypeError, ValueError):
        raise ParameterError(f"sample time must be a number [s], got {sample_time!r}") from None
    if not (math.isfinite(ts) and 0.0 < ts < t_end):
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


def simulate_sampled(scenario, sample_time: float, *, max_substep: float = 1e-3):
    """Simulate a scenario with a sampled-data controller (and observer) at period Ts.

    Returns a ``control.TimeResponseData`` with the outputs of the continuous loop
    (``r, r_dot, theta, theta_dot, tau, r_ref, ...``, + ``r_hat, ...`` for output
    feedback) and ``diverged``, ``diverged_at``, ``divergence`` like
    :func:`bbtool.diagram.simulate`.  ``tau`` is the held, saturated command.
    """
    import control as ct

    from .blocks import linearization_schedule
    from .diagram import OUTPUT_LOOP_OUTPUTS, STATE_LOOP_OUTPUTS, initial_state
    from .rig import Rig, exogenous_inputs

    ts = check_sample_time(sample_time, scenario.t_end)
    rig = scenario.rig or Rig()
    nominal = scenario.nominal()
    feedback, observer = scenario.gain_schedules(nominal)
    gains = feedback.schedule
    integral = scenario.integral_pole is not None
    if integral:
        from .integral import IntegralFeedback

        gains = IntegralFeedback(nominal, scenario.poles, scenario.integral_pole).schedule
    z = 0.0  # the integral of r_measured - r* [m s]
    output = scenario.controller == "output"
    if output:
        H = observer.schedule
        entries = linearization_schedule(nominal)
    plant = rig.plant(scenario.plant)
    limit = math.inf if rig.tau_max is None else rig.tau_max
    input_times, U = exogenous_inputs(rig, scenario.t_end)
    x0 = initial_state(
        SimpleNamespace(nstates=8 if output else 4), nominal, scenario.plant_x0, scenario.xhat0
    )
    x, xd = x0[:4].copy(), (x0[4:].copy() if output else None)

    substeps = max(1, int(math.ceil(ts / max_substep - 1e-9)))
    times, states, taus, hats = [0.0], [x.copy()], [], []
    diverged_at, cause = None, ""
    t, k = 0.0, 0
    t_end = float(scenario.t_end)

    def f(state, tau_applied):
        return np.array(state_derivative(state.tolist(), tau_applied, plant))

    while t < t_end - 1e-12 and diverged_at is None:
        t_next = min((k + 1) * ts, t_end)
        r_ref, rd_ref, th_ref, thd_ref, tau_ref = nominal.outputs(t)
        x_ref = np.array([r_ref, rd_ref, th_ref, thd_ref])
        r_meas = x[0] + float(np.interp(t, input_times, U[0]))
        if output:
            estimate = x_ref + xd
        else:
            estimate = np.array([r_meas, x[1], x[2], x[3]])
        k_t = gains(t)
        correction = float(k_t[:4] @ (estimate - x_ref)) + (float(k_t[4]) * z if integral else 0.0)
        tau = min(max(tau_ref - correction, -limit), limit)
        if integral:
            z += ts * (r_meas - r_ref)  # forward Euler, like the observer
        hats.append((t, xd.copy() if output else None))
        if output:
            a21, a23, a24, a41, a42, a43, a44, b4 = entries(t).tolist()
            h = H(t)
            innovation = r_meas - r_ref - xd[0]
            du = tau - tau_ref
            xd = xd + ts * (
                np.array([
                    xd[1],
                    a21 * xd[0] + a23 * xd[2] + a24 * xd[3],
                    xd[3],
                    a41 * xd[0] + a42 * xd[1] + a43 * xd[2] + a44 * xd[3] + b4 * du,
                ])
                + h * innovation
            )
        h_step = (t_next - t) / substeps
        for j in range(substeps):
            s = t + j * h_step
            d = float(np.interp(s + 0.5 * h_step, input_times, U[1]))  # torque disturbance
            k1 = f(x, tau + d)
            k2 = f(x + 0.5 * h_step * k1, tau + d)
            k3 = f(x + 0.5 * h_step * k2, tau + d)
            k4 = f(x + h_step * k3, tau + d)
            x = x + (h_step / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            times.append(s + h_step)
            states.append(x.copy())
            taus.append(tau)
            if not np.isfinite(x).all():
                diverged_at, cause = s + h_step, "the state became non-finite"
                break
            if abs(x[2]) >= math.pi / 2:
                diverged_at, cause = s + h_step, "|theta| reached 1.571 rad"
                break
        t, k = t_next, k + 1

    times = np.array(times)
    states = np.array(states).T
    taus = np.array([taus[0], *taus]) if taus else np.zeros(1)
    T = scenario.timepts
    if diverged_at is not None:
        T = T[T <= diverged_at]
    columns = {name: np.interp(T, times, states[i]) for i, name in enumerate(
        ("r", "r_dot", "theta", "theta_dot"))}
    # the held command: the value of the interval each time falls in
    index = np.clip(np.searchsorted(times, T, side="right") - 1, 0, taus.size - 1)
    columns["tau"] = taus[np.minimum(index + 1, taus.size - 1)]
    ref = np.array([nominal.outputs(float(s)) for s in T]).T
    for i, name in enumerate(("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot", "tau_ref")):
        columns[name] = ref[i]
    labels = list(STATE_LOOP_OUTPUTS)
    if output:
        tick = np.array([h[0] for h in hats])
        deltas = np.array([h[1] for h in hats]).T
        held = np.clip(np.searchsorted(tick, T, side="right") - 1, 0, tick.size - 1)
        for i, name in enumerate(("r_hat", "r_dot_hat", "theta_hat", "theta_dot_hat")):
            columns[name] = ref[i] + deltas[i][held]
        labels = list(OUTPUT_LOOP_OUTPUTS)
    resp = ct.TimeResponseData(
        T, np.array([columns[n] for n in labels]), None, None,
        output_labels=labels, sysname=f"sampled_{scenario.controller}_feedback", issiso=False,
    )
    resp.diverged = diverged_at is not None
    resp.diverged_at = diverged_at
    resp.divergence = None if diverged_at is None else (
        f"diverged at t = {diverged_at:.4g} s: {cause}"
    )
    resp.sample_time = ts
    return resp
