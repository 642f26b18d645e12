"""Sampled-data control (bbtool.loops.sampled): ZOH torque, discrete controller and observer."""

from __future__ import annotations

import math

import numpy as np
import pytest

import bbtool as bb
from bbtool.base.errors import ParameterError
from bbtool.design.feedback import StateFeedback
from bbtool.loops.sampled import check_sample_time, simulate_sampled

SCENARIO = bb.Scenario(t_end=6.0, samples=61)


def held_torque_interval(x, tau, plant, ts, n_fine):
    """The plant (eq. (2) typed out) over one interval Ts under a held torque, RK4 by hand."""
    m, g, J, JB, R = plant.m, plant.g, plant.J, plant.J_B, plant.R
    h = ts / n_fine

    def f(s):
        r, rd, th, thd = s
        return np.array([
            rd,
            (m * r * thd**2 - m * g * math.sin(th)) / (m + JB / R**2),
            thd,
            (tau - 2 * m * r * rd * thd - m * g * r * math.cos(th)) / (m * r**2 + J + JB),
        ])

    for _ in range(n_fine):
        a = f(x)
        b = f(x + 0.5 * h * a)
        c = f(x + 0.5 * h * b)
        d = f(x + h * c)
        x = x + h / 6 * (a + 2 * b + 2 * c + d)
    return x


def test_state_feedback_against_a_step_by_step_reference():
    """tau_k computed at t_k and held; the plant integrated finely by hand in between."""
    ts = 0.05
    resp = simulate_sampled(SCENARIO, ts)
    nominal = SCENARIO.nominal()
    k = StateFeedback(nominal)
    x = np.array(SCENARIO.plant_x0, dtype=float)
    n_fine = 200  # Euler-free: RK4 with 0.25 ms steps, independently of the 1 ms default
    trace = {0.0: x.copy()}
    for step in range(int(round(6.0 / ts))):
        t = step * ts
        x_ref = nominal.state(t)
        tau = float(nominal.torque(t)) - float(k.gains(t) @ (x - x_ref))
        x = held_torque_interval(x, tau, SCENARIO.plant, ts, n_fine)
        trace[round(t + ts, 10)] = x.copy()
    for t, expected in trace.items():
        i = int(round(t / 0.1))
        if abs(i * 0.1 - t) < 1e-9:
            assert resp.outputs["r"][i] == pytest.approx(expected[0], abs=1e-8)
            assert resp.outputs["theta"][i] == pytest.approx(expected[2], abs=1e-8)


@pytest.mark.parametrize("controller", ["state", "output"])
def test_small_sample_times_tend_to_the_continuous_loop(controller):
    scenario = bb.Scenario(controller=controller, t_end=6.0, samples=61)
    continuous = bb.run_scenario(scenario).outputs["r"]
    errors = [
        np.max(np.abs(simulate_sampled(scenario, ts).outputs["r"] - continuous))
        for ts in (0.02, 0.005)
    ]
    assert errors[1] < errors[0] / 2.5  # first order in Ts (ZOH, forward Euler)
    assert errors[1] < (0.01 if controller == "state" else 0.1)


@pytest.mark.parametrize("ts", [0.0, -0.1, 6.0, 7.0, math.nan, 1e-9])
def test_bad_sample_times(ts):
    with pytest.raises(ParameterError, match="sample time"):
        check_sample_time(ts, 6.0)


def test_too_slow_sampling_of_the_observer_diverges():
    resp = simulate_sampled(bb.Scenario(controller="output", t_end=6.0, samples=61), 0.1)
    assert resp.diverged and resp.diverged_at < 6.0
    assert "diverged at t =" in resp.divergence


def test_discrete_integral_action_against_a_step_by_step_reference():
    """Mismatched plant (m = 0.105 kg): tau_k = tau* - k_a(t_k) (x_k - x*, z_k), held;
    z_{k+1} = z_k + Ts (r_k - r*(t_k)); the plant by hand-written RK4 in between."""
    from bbtool.design.integral import IntegralFeedback
    from bbtool.loops.rig import Rig

    ts, t_end = 0.04, 4.0
    actual = bb.PlantParameters(m=0.105)
    scenario = bb.Scenario(t_end=t_end, samples=41, rig=Rig(actual=actual), integral_pole=-3.0)
    resp = simulate_sampled(scenario, ts)
    nominal = scenario.nominal()
    k_a = IntegralFeedback(nominal, integral_pole=-3.0)
    x, z = np.array(scenario.plant_x0, dtype=float), 0.0
    trace = {}
    for step in range(int(round(t_end / ts))):
        t = step * ts
        x_ref = nominal.state(t)
        gains = k_a.gains(t)  # the exact formulas, not the table the controller reads
        tau = float(nominal.torque(t)) - float(gains[:4] @ (x - x_ref)) - gains[4] * z
        z += ts * (x[0] - x_ref[0])
        x = held_torque_interval(x, tau, actual, ts, 100)
        trace[round(t + ts, 10)] = x.copy()
    checked = 0
    for t, expected in trace.items():
        i = int(round(t / 0.1))
        if abs(i * 0.1 - t) < 1e-9:
            assert resp.outputs["r"][i] == pytest.approx(expected[0], abs=1e-7)
            assert resp.outputs["theta"][i] == pytest.approx(expected[2], abs=1e-7)
            checked += 1
    assert checked >= 9


def test_discrete_integral_action_removes_the_mismatch_error():
    """The issue's mismatch, sampled at 20 ms: without integral action r ends far from 0.3 m,
    with it within the convergence tolerance; and as Ts -> 0 it tends to the continuous loop."""
    from bbtool.loops.rig import Rig

    rig = Rig(actual=bb.PlantParameters(m=0.105))
    base = bb.Scenario(t_end=15.0, samples=151, rig=rig)
    without = simulate_sampled(base, 0.02)
    scenario = bb.Scenario(t_end=15.0, samples=151, rig=rig, integral_pole=-3.0)
    with_integral = simulate_sampled(scenario, 0.02)
    assert abs(without.outputs["r"][-1] - 0.3) > 0.1
    assert not with_integral.diverged
    assert bb.run_summary(with_integral)["converged"]
    continuous = bb.run_scenario(scenario).outputs["r"]
    errors = [np.max(np.abs(simulate_sampled(scenario, ts).outputs["r"] - continuous))
              for ts in (0.02, 0.005)]
    assert errors[1] < errors[0] / 2.5


def test_sampled_integral_action_uses_the_scenarios_design():
    """The LQR with a weight of the integral state (--design lqr --lqr-qi): as Ts -> 0 the
    sampled loop tends to the continuous loop of the same design, not to the frozen-time
    design of the paper with integral action (which is a different controller)."""
    from bbtool.design.lqr import LQRWeights
    from bbtool.loops.rig import Rig

    rig = Rig(actual=bb.PlantParameters(m=0.12))
    lqr = bb.Scenario(t_end=10.0, samples=101, rig=rig, design="lqr",
                      lqr_weights=LQRWeights(qi=1000.0))
    paper = bb.Scenario(t_end=10.0, samples=101, rig=rig, integral_pole=-3.0)
    continuous = bb.run_scenario(lqr).outputs["r"]
    other = bb.run_scenario(paper).outputs["r"]
    sampled = simulate_sampled(lqr, 0.002).outputs["r"]
    to_own = np.max(np.abs(sampled - continuous))
    assert to_own < 0.1 * np.max(np.abs(other - continuous))
    assert to_own < 5e-3
    assert bb.simulate_table(lqr, sample_time=0.002).summary["sample_time"] == 0.002


def test_an_estimate_given_as_a_deviation_is_the_absolute_one_shifted():
    """--dxhat0 reaches the sampled-data observer (and the Monte Carlo's continuous and
    sampled runs) as x*(0) + dxhat0, exactly like the same estimate given absolutely."""
    from bbtool.studies.montecarlo import MonteCarlo, run_montecarlo

    base = bb.Scenario(controller="output", t_end=3.0, samples=31)
    d = (0.02, 0.0, -0.01, 0.0)
    absolute = tuple(a + b for a, b in zip(base.nominal_x0, d, strict=True))
    by_deviation = bb.Scenario(controller="output", t_end=3.0, samples=31, dxhat0=d)
    by_value = bb.Scenario(controller="output", t_end=3.0, samples=31, xhat0=absolute)

    runs = [simulate_sampled(s, 0.01).outputs["r_hat"] for s in (by_deviation, by_value, base)]
    assert runs[0][0] == pytest.approx(absolute[0], abs=1e-15)  # the estimate starts there
    assert np.array_equal(runs[0], runs[1])
    assert abs(runs[0][0] - runs[2][0]) == pytest.approx(0.02, abs=1e-12)
    for ts in (None, 0.01):
        tables = [run_montecarlo(MonteCarlo(scenario=s, runs=2, spreads=("m=5%",), seed=3,
                                            sample_time=ts)).table()
                  for s in (by_deviation, by_value, base)]
        def same(a, b):  # NaN: the window columns of a run that diverged
            return all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)

        assert same(tables[0], tables[1]) and not same(tables[0], tables[2]), ts


def test_the_figure_note_states_the_estimate_the_loop_starts_from():
    from bbtool.plots.closed_loop import _scenario_note

    base = bb.Scenario(controller="output")
    assert r"$\hat{x}(0) = x^*(0)$" in _scenario_note(base)
    shifted = bb.Scenario(controller="output", dxhat0=(0.02, 0.0, -0.01, 0.0))
    r_hat0 = base.nominal_x0[0] + 0.02
    note = _scenario_note(shifted)
    assert r"$\hat{x}(0) = x^*(0)$" not in note and f"{r_hat0:g}" in note
