"""The rig's firmware in the sampled loop: two measured outputs, the extended-state
disturbance observer, delay and quantization (bbtool.design.rig_observer, bbtool.loops.sampled), and
the verdicts of a Monte Carlo study recomputed from its CSV (bbtool.base.verdicts)."""

from __future__ import annotations

import csv
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import expm

import bbtool as bb
from bbtool.base.errors import ParameterError
from bbtool.base.parameters import PlantParameters
from bbtool.design.lqr import KalmanWeights
from bbtool.design.observer import observer_canonical_columns
from bbtool.design.rig_observer import (
    ObserverLTV,
    kalman_observer_gains,
    output_matrix,
    rig_observer_gains,
)
from bbtool.loops.rig import Rig
from bbtool.loops.sampled import SampledLaw, simulate_sampled

from .test_gains import transition_matrix
from .test_sampled import held_torque_interval

NOMINAL = bb.Scenario().nominal()
P = NOMINAL.plant
TWO = ("r", "theta")


def rest_matrices(r: float, disturbance: bool):
    """A (and the disturbance column) of eq. (8) at rest at r, typed out from the model."""
    M = P.m + P.J_B / P.R**2
    D2 = P.m * r**2 + P.J + P.J_B
    A = np.zeros((5, 5) if disturbance else (4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1, 2] = -P.m * P.g / M
    A[3, 0] = -P.m * P.g / D2  # (tau* = m g r at rest: the D2^2 term vanishes)
    if disturbance:
        A[3, 4] = 1.0 / D2
    return A


# -- Kalman-Bucy with two outputs ----------------------------------------------------------
@pytest.mark.parametrize("disturbance", [False, True])
def test_two_output_kalman_at_rest_is_control_lqe(disturbance):
    import control as ct

    n = 5 if disturbance else 4
    w = (1.0, 1.0, 10.0, 10.0) + ((0.5,) if disturbance else ())
    v = (0.1, 0.03)
    C = np.zeros((2, n))
    C[0, 0] = C[1, 2] = 1.0
    H = kalman_observer_gains(NOMINAL, np.array([0.0, 1.0, 40.0]), TWO, disturbance, w, v)
    for k, r in ((0, 0.8), (1, 0.8), (2, 0.3)):  # before the maneuver, and long after it
        L, _, _ = ct.lqe(rest_matrices(r, disturbance), np.eye(n), C, np.diag(w), np.diag(v))
        np.testing.assert_allclose(H[k], L, rtol=1e-6, atol=1e-9)


def test_one_output_kalman_equals_the_paper_observers_filter():
    """The rig's filter with c = e_1^T is the filter of bbtool.design.lqr (another integrator)."""
    weights = KalmanWeights()
    times = np.linspace(0.0, 8.0, 33)
    H = kalman_observer_gains(NOMINAL, times, ("r",), False, weights.w, (weights.v,))
    reference = bb.ObserverGains(NOMINAL, design="lqr", weights=weights).gains(times)
    np.testing.assert_allclose(H[:, :, 0], reference, rtol=1e-5, atol=1e-6 * np.abs(H).max())


# -- pole placement with two outputs ---------------------------------------------------------
POLES = (-5.0, -5.0, -6.0, -7.0)


def characteristic(M):
    return np.real(np.poly(np.linalg.eigvals(M)))


@pytest.mark.parametrize("disturbance", [False, True])
@pytest.mark.parametrize("design", ["paper", "ltv"])
def test_two_output_placement_at_frozen_times(design, disturbance):
    """det(lambda I - A_o + H C_o) = q(lambda): at every time for the frozen-time design,
    at rest (where the LTV design is the frozen one) for the LTV design."""
    scenario = bb.Scenario(controller="output", design=design, measure=TWO,
                           observer_poles=POLES, disturbance_observer=disturbance,
                           disturbance_pole=-4.0)
    n = 5 if disturbance else 4
    poles = POLES + ((-4.0,) if disturbance else ())
    times = np.array([0.5, 2.3, 3.0, 4.1, 5.2]) if design == "paper" else np.array([0.5, 1.9])
    H = rig_observer_gains(scenario, NOMINAL, times)
    model = ObserverLTV(NOMINAL, disturbance)
    C = output_matrix(TWO, n)
    for k, t in enumerate(times):
        A = model.A_derivatives(float(t), 0)[0]
        np.testing.assert_allclose(characteristic(A - H[k] @ C), np.real(np.poly(poles)),
                                   rtol=1e-8, atol=1e-8)
    theta = np.zeros(n)
    theta[2], theta[3] = 13.0, 42.0  # -(p3 + p4), p3 p4 of the poles -6, -7
    np.testing.assert_array_equal(H[:, :, 1], np.broadcast_to(theta, H[:, :, 1].shape))


def test_two_output_ltv_placement_makes_the_error_the_companion_system():
    """Along the maneuver the LTV design's estimation error e' = (A_o - H C_o) e is
    e(t) = S(t) exp(G (t - t0)) S(t0)^-1 e(t0), G the companion matrix of q."""
    scenario = bb.Scenario(controller="output", design="ltv", measure=TWO, observer_poles=POLES,
                           disturbance_observer=True, disturbance_pole=-4.0)
    poles = POLES + (-4.0,)
    n = 5
    model = ObserverLTV(NOMINAL, True, np.array([0.0, 0.0, 13.0, 42.0, 0.0]))
    C = output_matrix(TWO, n)
    full = ObserverLTV(NOMINAL, True)

    t0, t1 = 2.2, 2.9  # inside the maneuver [2, 5.5] s
    e0 = np.array([0.01, -0.02, 0.01, 0.03, 0.05])
    # RK4 on 700 steps with A_o - H C_o tabulated at every stage time in one call: within
    # 2e-11 of DOP853 at rtol 1e-12 (one call of the gains for one time costs more than the
    # whole table)
    def closed(times):
        return (full.A_derivatives(times, 0)[0]
                - rig_observer_gains(scenario, NOMINAL, times) @ C)

    e = transition_matrix(closed, t0, t1, steps=700) @ e0
    beta = np.real(np.poly(poles))[::-1]  # beta_0 .. beta_4, 1
    G = np.zeros((n, n))
    G[:, 0] = -beta[n - 1::-1]
    G[np.arange(n - 1), np.arange(1, n)] = 1.0

    def S(t):
        v = observer_canonical_columns(model, np.array([t]))[0]
        return v[:, n - 1::-1]

    predicted = S(t1) @ expm(G * (t1 - t0)) @ np.linalg.solve(S(t0), e0)
    np.testing.assert_allclose(e, predicted, rtol=1e-6, atol=1e-9)


# -- the extended-state observer -------------------------------------------------------------
@pytest.mark.parametrize("design, measure, ts", [
    ("paper", ("r",), 0.002), ("paper", TWO, 0.002), ("lqr", ("r",), 0.01), ("lqr", TWO, 0.01),
])
def test_disturbance_estimate_converges_to_a_constant_torque(design, measure, ts):
    """(The placement designs' forward-Euler observers need Ts well below 10 ms.)"""
    dist = 0.005  # N m on the beam from t = 0 (1.5 % of tau* at rest)
    t_end = 14.0 if design == "lqr" else 10.0
    scenario = bb.Scenario(controller="output", design=design, measure=measure,
                           disturbance_observer=True, t_end=t_end, samples=141,
                           rig=Rig(tau_dist=dist))
    resp = simulate_sampled(scenario, ts)
    assert not resp.diverged
    d_hat = resp.outputs["d_hat"]
    assert abs(d_hat[-1] - dist) < 1e-2 * dist
    d_window = d_hat[resp.time >= t_end - 2.0]
    assert np.ptp(d_window) < 5e-2 * dist  # settled, not passing through
    if design == "lqr":  # the feedforward cancels it: no steady offset
        assert abs(resp.outputs["r"][-1] - resp.outputs["r_ref"][-1]) < 1e-4
        plain = simulate_sampled(bb.Scenario(
            controller="output", design=design, measure=measure, t_end=t_end, samples=141,
            rig=Rig(tau_dist=dist)), ts)
        offset = abs(plain.outputs["r"][-1] - plain.outputs["r_ref"][-1])
        assert plain.diverged or offset > 1e-3


# -- delay and quantization against a loop written out here -------------------------------
plant_interval = held_torque_interval  # eq. (2) over one held interval, RK4 by hand


def quantized(value, step):
    return step * np.round(value / step) if step else value


def hand_loop(scenario, ts, delay, tau_step, angle_step, tau_max=None):
    """The firmware loop of SampledLaw's docstring, step by step over plain floats."""
    law = SampledLaw(scenario)  # only for its gain tables k(t), H(t_k) and A(t)
    nominal, plant = scenario.nominal(), scenario.rig.plant(scenario.plant)
    ticks = int(round(scenario.t_end / ts))
    x = np.array(scenario.plant_x0)
    observing = law.observing
    n = law.n_observer
    xd = np.concatenate([np.array(scenario.observer_xhat0) - nominal.state(0.0),
                         np.zeros(n - 4)]) if observing else None
    rows = [0, 2][: len(scenario.measure)]
    H_table = law.observer_table(ts, scenario.t_end) if observing else None
    history = []  # (measured deviation (4), C x_hat_delta) of every tick
    limit = math.inf if tau_max is None else tau_max
    states = [x]
    for k in range(ticks):
        t = k * ts
        ref = nominal.outputs(t)
        measured = np.array([x[0] - ref[0], x[1] - ref[1],
                             quantized(x[2], angle_step) - ref[2], x[3] - ref[3]])
        history.append((measured, xd[rows].copy() if observing else None))
        old, old_estimate = history[max(k - delay, 0)]
        k_gain = law.gains(t)
        error = xd[:4] if scenario.controller == "output" else old
        command = ref[4] - float(k_gain @ error) - (xd[4] if scenario.disturbance_observer
                                                    else 0.0)
        tau = float(np.clip(quantized(command, tau_step), -limit, limit))
        if observing:
            e = law.entries(t)
            A = np.zeros((n, n))
            A[0, 1] = A[2, 3] = 1.0
            A[1, [0, 2, 3]] = e[[0, 1, 2]]
            A[3, :4] = e[[3, 4, 5, 6]]
            b = np.zeros(n)
            b[3] = e[7]
            if n == 5:
                A[3, 4] = e[7]
            xd = xd + ts * (A @ xd + b * (tau - ref[4]) + H_table[k] @ (old[rows] - old_estimate))
        x = plant_interval(x, tau, plant, ts, 10)
        states.append(x)
    return np.array(states)


ACTUAL = PlantParameters(m=0.113, J=0.0098, J_B=1.02e-5, R=0.0148)


@pytest.mark.parametrize("controller, design, measure, disturbance, delay", [
    ("state", "paper", ("r",), False, 2),
    ("output", "paper", TWO, True, 1),
    ("output", "lqr", TWO, False, 3),
    ("state", "lqr", TWO, True, 1),
])
def test_delay_and_quantization_against_a_hand_written_loop(controller, design, measure,
                                                            disturbance, delay):
    ts, t_end = 0.01, 4.0
    rig = Rig(actual=ACTUAL, delay=delay, tau_resolution=0.005,
              angle_resolution=2 * np.pi / 4096, tau_max=1.2)
    scenario = bb.Scenario(controller=controller, design=design, measure=measure,
                           disturbance_observer=disturbance, t_end=t_end, samples=401, rig=rig)
    resp = simulate_sampled(scenario, ts)
    assert not resp.diverged
    expected = hand_loop(scenario, ts, delay, 0.005, 2 * np.pi / 4096, 1.2)
    for i, name in enumerate(("r", "r_dot", "theta", "theta_dot")):
        np.testing.assert_allclose(resp.outputs[name], expected[:, i], rtol=0, atol=1e-9)


def test_measure_r_without_firmware_is_the_paper_loop():
    """Measure r, no disturbance observer, no delay: SampledLaw's original tick."""
    scenario = bb.Scenario(controller="output", t_end=6.0, samples=61, measure=("r",))
    assert not SampledLaw(scenario).extended


# -- errors ------------------------------------------------------------------------------------
def test_bad_firmware_settings_are_refused():
    with pytest.raises(ParameterError, match="measure must be r, or r theta"):
        bb.Scenario(controller="output", measure=("theta",))
    with pytest.raises(ParameterError, match="output feedback or to the disturbance observer"):
        bb.Scenario(controller="state", measure=TWO)
    with pytest.raises(ParameterError, match="delay must be an integer"):
        Rig(delay=-1)
    with pytest.raises(ParameterError, match="angle_resolution"):
        Rig(angle_resolution=-0.1)
    with pytest.raises(ParameterError, match="pole must be negative"):
        bb.Scenario(controller="output", disturbance_observer=True, disturbance_pole=1.0)
    with pytest.raises(ParameterError, match="give a sample time"):
        bb.Scenario(controller="output", disturbance_observer=True).loop()
    with pytest.raises(ParameterError, match="one value per measured signal"):
        KalmanWeights(v=(1.0, 2.0, 3.0))


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "bbtool", *args], capture_output=True,
                          text=True)


def test_cli_firmware_options_need_a_sample_time():
    proc = run_cli("simulate", "--controller", "output", "--delay", "1")
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--sample-time" in proc.stderr


# -- verdicts from the CSV ---------------------------------------------------------------------
TOLERANCE = {"r": 5e-3, "r_dot": 1e-2, "theta": 1e-2, "theta_dot": 2e-2}


def test_csv_window_columns_recompute_every_verdict(tmp_path, capsys):
    from bbtool.cli import main

    out = tmp_path / "runs.csv"
    status = main([
        "montecarlo", "--controller", "output", "--design", "lqr", "--measure", "r", "theta",
        "--disturbance-observer", "--runs", "24", "--seed", "3", "--vary", "m=12%", "J=10%",
        "--noise-std", "1e-3", "--angle-resolution", "0.0015339808", "--sample-time", "0.01",
        "--delay", "1", "--t-end", "7", "--samples", "351", "--out", str(out), "--json",
    ])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 24
    causes = set()
    for row in rows:
        diverged = row["diverged"] == "1"
        ratios = [float(row[f"ratio_{q}"]) for q in TOLERANCE]
        assert (row["converged"] == "1") == (not diverged and max(ratios) <= 1.0)
        for q in TOLERANCE:
            if not diverged:
                assert math.isclose(float(row[f"window_{q}"]), float(row[f"ratio_{q}"])
                                    * TOLERANCE[q], rel_tol=1e-12)
        cause = int(row["cause"])
        causes.add(cause)
        if row["converged"] == "1":
            assert cause == 0
        elif diverged:
            assert cause >= 3
        else:
            first, second = float(row["ratio_first_half"]), float(row["ratio_second_half"])
            # the halves read the samples; the window's ratios also the errors between them
            # (bbtool.sim.window), never below the samples'
            assert max(first, second) <= max(ratios) * (1 + 1e-12)
            assert cause == (1 if second < 0.8 * first else 2)
    import json

    summary = json.loads(captured.out)
    counts = summary["causes"]
    assert sum(counts.values()) == 24
    assert counts["converged"] == sum(row["converged"] == "1" for row in rows)
    assert len(causes) >= 2  # the study mixes verdicts


def test_most_failures_still_settling_are_said_so_with_a_horizon():
    """State feedback with integral action at the default horizon: the runs that fail are
    still settling (the issue's 41 % study), and the horizon estimate lets them settle."""
    from bbtool.studies.montecarlo import MonteCarlo, parse_spread, run_montecarlo

    scenario = bb.Scenario(integral_pole=-3.0, rig=Rig(noise_std=1e-3))
    study = MonteCarlo(scenario, runs=24, spreads=(parse_spread("m=10%"),), seed=1)
    summary = run_montecarlo(study).summary()
    causes = summary["causes"]
    failed = 24 - causes["converged"]
    assert failed and causes["still_settling"] * 2 > failed
    horizon = summary["settling_horizon_s"]
    assert "still settling" in summary["settling_note"] and 8.0 < horizon < 16.0
    longer = MonteCarlo(bb.Scenario(integral_pole=-3.0, rig=Rig(noise_std=1e-3),
                                    t_end=math.ceil(horizon)),
                        runs=24, spreads=(parse_spread("m=10%"),), seed=1)
    # an estimate (exponential envelopes, a noise floor): most of them settle by then
    settled = run_montecarlo(longer).summary()["converged"] - causes["converged"]
    assert settled >= 0.75 * causes["still_settling"]


def test_compare_with_the_rig_firmware(monkeypatch):
    import bbtool.studies.compare
    from bbtool.studies.compare import COLUMNS, compare_designs

    monkeypatch.setattr(bbtool.studies.compare, "MISMATCH_RUNS", 8)
    scenario = bb.Scenario(controller="output", measure=TWO, disturbance_observer=True,
                           t_end=12.0, samples=121,
                           rig=Rig(noise_std=1e-3, delay=1, angle_resolution=0.0015339808))
    result = compare_designs(scenario, ("lqr",), sweep=True, sample_time=0.01,
                             kalman_weights=KalmanWeights(v=(0.1, 0.03)))
    rows = {row["design"]: row for row in result.rows}
    assert list(rows["lqr"]) == list(COLUMNS)
    for row in rows.values():
        assert row["fraction_converged"] is None  # no sweep of the ideal loop on a rig
        others = row["mismatch_still_settling"] + row["mismatch_steady_offset"] + row[
            "mismatch_diverged"]
        assert others == round(8 * (1 - row["fraction_converged_mismatch"]))
        resp = result.responses[row["design"]]
        assert row["diverged"] == resp.diverged
        assert not (row["converged"] and row["diverged"])
    assert rows["lqr"]["converged"] and rows["lqr"]["fraction_converged_mismatch"] == 1.0
    assert "d_hat" in result.responses["lqr"].output_labels


def test_angle_noise_is_its_own_stream_read_at_the_ticks():
    """Half-way through interval k the held measurements are those of tick k: the state
    at t_k (the sample at t_k) plus the noise samples at t_k (every 1 ms, Ts = 10 ms)."""
    from bbtool.loops.rig import ANGLE_NOISE_STREAM, noise_samples

    rig = Rig(noise_std=1e-3, angle_noise_std=2e-3, seed=4)
    scenario = bb.Scenario(controller="output", design="lqr", measure=TWO, t_end=3.0,
                           samples=601, rig=rig)
    out = simulate_sampled(scenario, 0.01).outputs
    angle = noise_samples(4, 0, 3001, 2e-3, (ANGLE_NOISE_STREAM,))[:-1:10]
    position = noise_samples(4, 0, 3001, 1e-3)[:-1:10]
    assert not np.allclose(angle / 2e-3, position / 1e-3)  # another stream
    np.testing.assert_allclose(out["theta_measured"][1::2] - out["theta"][:-1:2], angle,
                               atol=1e-12)
    np.testing.assert_allclose(out["r_measured"][1::2] - out["r"][:-1:2], position, atol=1e-12)


def test_augmented_pair_is_observable_along_the_paper_maneuver_and_losses_are_named(
        monkeypatch):
    from bbtool.base.errors import SingularDesignError
    from bbtool.design.rig_observer import check_observer_observability
    from bbtool.paper import silverman

    verdict = silverman.uniform_rank(ObserverLTV(NOMINAL, True), 0.0, 8.0, "observability")
    assert verdict.uniform and verdict.margin > 0.0
    scenario = bb.Scenario(controller="output", disturbance_observer=True)
    check_observer_observability(scenario, NOMINAL)  # no error

    lost = silverman.UniformRankVerdict("observability", False, (3.25,), 0.0, 3.25, ())
    monkeypatch.setattr(silverman, "uniform_rank", lambda *args, **kwargs: lost)
    with pytest.raises(SingularDesignError, match=r"rank loss at t = 3\.25 s"):
        check_observer_observability(scenario, NOMINAL)
    # with the angle measured too, the stacked rows keep the rank there
    check_observer_observability(bb.Scenario(controller="output", measure=TWO,
                                             disturbance_observer=True), NOMINAL)
