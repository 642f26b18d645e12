"""Divergence (a beam), convergence over a settling window, whole-horizon extrema and
initial states relative to the nominal, checked against independent computations."""

import json
import math

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import sympy as sp  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from bbtool.base.convergence import (  # noqa: E402
    SETTLING_SPACING,
    SETTLING_WINDOW,
    TRACKING_TOLERANCE,
    convergence_report,
    settling_times,
    window_ratios,
)
from bbtool.base.errors import ParameterError  # noqa: E402
from bbtool.base.extrema import planning_extrema, sampled_peak, signal_range  # noqa: E402
from bbtool.base.parameters import Maneuver, PlantParameters  # noqa: E402
from bbtool.cli import main  # noqa: E402
from bbtool.design.feedback import StateFeedback  # noqa: E402
from bbtool.design.observer import ObserverGains  # noqa: E402
from bbtool.paper.model import state_derivative  # noqa: E402
from bbtool.paper.planning import NominalTrajectory  # noqa: E402
from bbtool.sim.divergence import DivergenceCriterion  # noqa: E402
from bbtool.studies.scenarios import Scenario, run_scenario, run_summary  # noqa: E402
from bbtool.studies.tables import design_schedules, gain_ranges  # noqa: E402

#: The lightly damped loop of the issue: converged "at t_end = 8.83 s" by position and angle.
SLOW_POLES = (-0.02 + 3j, -0.02 - 3j, -0.02 + 2j, -0.02 - 2j)
#: The LTV design of the issue that throws the ball off the beam.
# the issue's LTV run: its gains peak at 1130 times their value at rest, so the gain bound
# (bbtool.design.gain_bound) refuses it unless lifted; here it is the divergence that is tested
FAST_LTV = dict(
    design="ltv", maneuver=Maneuver(r_init=0.3, r_final=0.7, t_f=4.0), max_gain=math.inf
)


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _by_hand(scenario, t_span, x_start, t_eval=None, events=None):
    """The state-feedback loop integrated without bbtool's loop: eq. (1)-(2) with
    tau = tau* - k^T (x - x*) (section 4.1)."""
    nominal = scenario.nominal()
    reference = nominal.schedule
    gains = StateFeedback(nominal, scenario.poles, scenario.design, scenario.max_gain)

    def rhs(t, x):
        ref = reference(t)  # verified tables of x*(t), tau*(t) and k(t), to 1e-11
        k = gains.schedule(t)
        return state_derivative(tuple(x), ref[4] - k @ (x - ref[:4]), nominal.plant)

    return solve_ivp(rhs, t_span, x_start, rtol=1e-9, atol=1e-11, t_eval=t_eval, events=events)


# -- divergence -------------------------------------------------------------------------
def test_divergence_criterion_margin_and_causes():
    c = DivergenceCriterion(beam_length=0.7)
    x = np.array([[0.5, -0.7, 0.1, 0.2], [0, 0, 0, 0], [0.2, 0.0, -1.6, 1.5], [0, 0, 0, 0]])
    np.testing.assert_allclose(c.margin(x), [0.2, 0.0, math.pi / 2 - 1.6, math.pi / 2 - 1.5])
    assert list(c.inside(x)) == [True, False, False, True]
    assert "left the beam" in c.cause(x[:, 1]) and "0.7 m" in c.cause(x[:, 1])
    assert "|theta| reached 1.571 rad" in c.cause(x[:, 2])
    assert c.cause([np.nan, 0, 0, 0]) == "the state became non-finite"
    for bad in (0.0, -1.0, math.inf, math.nan, "long"):
        with pytest.raises(ParameterError, match="beam_length"):
            DivergenceCriterion(beam_length=bad)
    with pytest.raises(ParameterError, match="beam_length"):
        PlantParameters(beam_length=0.0)


def test_ball_off_the_beam_is_a_divergence_at_the_right_time():
    scenario = Scenario(controller="state", samples=401, **FAST_LTV)  # Figure 4 deviation
    resp = run_scenario(scenario)
    assert resp.diverged and "left the beam" in resp.divergence
    assert np.all(np.abs(resp.outputs["r"]) < 1.0)
    # integrated by hand from the last sample, the ball reaches |r| = 1 m at diverged_at
    sol = _by_hand(scenario, (resp.time[-1], resp.diverged_at), resp.states[:4, -1])
    assert abs(sol.y[0, -1]) == pytest.approx(1.0, abs=1e-6)
    summary = run_summary(resp)
    assert summary["converged"] is False and summary["diverged_at"] == resp.diverged_at
    # on a 3 m beam the same run leaves later (or not at all)
    longer = run_scenario(
        Scenario(**{**scenario.__dict__, "plant": PlantParameters(beam_length=3.0)})
    )
    assert not longer.diverged or longer.diverged_at > resp.diverged_at


def test_the_issue_ltv_run_diverges_with_an_honest_hint(capsys):
    code, out, err = run(
        capsys, "simulate", "--controller", "state", "--design", "ltv", "--r-init", 0.3,
        "--r-final", 0.7, "--t-f", 4, "--dx0", 0, 0, 0, 0, "--samples", 201, "--json",
        "--max-gain", "inf",
    )  # fmt: skip
    assert code == 2 and err.count("\n") == 1
    assert err.startswith("bbtool: error: simulation diverged at t = ")
    assert "smaller initial deviations" not in err and "started on the nominal" in err
    assert "--design paper" in err
    assert "diverged_at" in json.loads(out)
    # with an initial deviation, smaller deviations are worth a try
    code, out, err = run(
        capsys, "simulate", "--controller", "state", "--poles", -0.2, -0.2, -0.2, -0.2,
        "--dx0", 0, 0, 1.2, 3.0, "--samples", 201,
    )  # fmt: skip
    assert code == 2 and "smaller initial deviations" in err


def test_beam_length_option_and_config(capsys, tmp_path):
    code, out, err = run(capsys, "simulate", "--controller", "state", "--beam-length", 0.85)
    assert code == 2 and err.count("\n") == 1
    assert "must start on the beam" in err and "0.85 m" in err
    for bad in ("0", "-1", "nan", "x"):
        code, out, err = run(capsys, "plan", "--beam-length", bad)
        assert code == 2 and err.startswith("bbtool: error: ") and err.count("\n") == 1, err
    config = tmp_path / "beam.toml"
    config.write_text("[plant]\nbeam_length = 0.85\n")
    code, out, err = run(capsys, "simulate", "--controller", "state", "--config", config)
    assert code == 2 and "0.85 m" in err


# -- convergence ----------------------------------------------------------------------------
def test_settling_grid_and_ratios():
    t = settling_times(0.0, 8.0)
    assert t[0] == 8.0 - SETTLING_WINDOW and t[-1] == 8.0
    assert np.max(np.diff(t)) <= SETTLING_SPACING * (1 + 1e-12)
    assert settling_times(0.0, 0.5)[0] == 0.0  # a run shorter than the window: all of it
    tol = np.array([TRACKING_TOLERANCE[k] for k in ("r", "r_dot", "theta", "theta_dot")])
    errors = np.outer(tol, np.sin(np.linspace(0, 3, 50)))  # peaks at exactly the tolerance
    np.testing.assert_allclose(window_ratios(errors), np.max(np.sin(np.linspace(0, 3, 50))))
    errors[1, 10] = -3 * tol[1]
    report = convergence_report(np.linspace(7, 8, 50), errors)
    assert report["converged"] is False
    (failed,) = report["failed"]
    assert failed["quantity"] == "r_dot" and failed["ratio"] == pytest.approx(3.0)
    assert failed["t"] == pytest.approx(np.linspace(7, 8, 50)[10])


def test_slow_poles_of_the_issue_are_not_converged():
    scenario = Scenario(controller="state", poles=SLOW_POLES, t_end=8.83)
    resp = run_scenario(scenario)
    summary = run_summary(resp)
    error = summary["tracking_error_final"]
    # the old one-instant test would pass: position and angle are small at t_end ...
    assert abs(error[0]) <= 5e-3 and abs(error[2]) <= 1e-2
    # ... but the run has not settled
    assert summary["converged"] is False
    failed = {f["quantity"]: f for f in summary["convergence"]["failed"]}
    assert {"r_dot", "theta_dot"} <= set(failed)
    # the window's largest errors, against the loop integrated by hand on a 1 ms grid
    window = np.linspace(8.83 - SETTLING_WINDOW, 8.83, 1001)
    sol = _by_hand(scenario, (0.0, 8.83), list(scenario.plant_x0), t_eval=window)
    nominal = scenario.nominal().state(window)
    largest = np.max(np.abs(sol.y - nominal), axis=1)
    got = summary["convergence"]["max_abs_error"]
    np.testing.assert_allclose(
        [got[k] for k in ("r", "r_dot", "theta", "theta_dot")], largest, rtol=2e-3
    )


def test_convergence_does_not_depend_on_the_samples():
    dense = run_summary(run_scenario(Scenario(controller="output")))
    sparse = run_summary(run_scenario(Scenario(controller="output", samples=3)))
    assert dense["converged"] is sparse["converged"] is True
    for key in ("r", "r_dot", "theta", "theta_dot"):
        assert sparse["convergence"]["max_abs_error"][key] == pytest.approx(
            dense["convergence"]["max_abs_error"][key], rel=1e-6, abs=1e-12
        )
    for key in ("max_abs_theta", "max_abs_tau"):
        assert sparse[key] == pytest.approx(dense[key], rel=1e-5)


# -- whole-horizon extrema --------------------------------------------------------------------
def test_sampled_peak_finds_the_peak_between_samples():
    t = np.linspace(0.0, 1.0, 21)  # 0.05 s apart
    y = np.cos(5.0 * (t - 0.437))
    value, when = sampled_peak(t, y)
    assert value == pytest.approx(1.0, abs=2e-4) and when == pytest.approx(0.437, abs=5e-3)
    assert value > np.max(np.abs(y))


def test_planning_extrema_against_sympy():
    plant, maneuver = PlantParameters(), Maneuver()
    s = sp.symbols("s")
    gammas = (252, 1050, 1800, 1575, 700, 126)  # eq. (5)
    psi = s**5 * sum((-1) ** i * g * s**i for i, g in enumerate(gammas))
    T = maneuver.t_f - maneuver.t_i
    r_ddot = (maneuver.r_final - maneuver.r_init) * sp.diff(psi, s, 2) / T**2
    roots = [z.evalf(30) for z in sp.Poly(sp.diff(psi, s, 3), s).real_roots()]
    peak = max(abs(float(r_ddot.subs(s, z))) for z in roots if 0 < z < 1)
    theta_max = math.asin(plant.inertia_ratio * peak / plant.g)  # eq. (6)
    nominal = NominalTrajectory(plant, maneuver)
    for t_end in (8.0, 1e6):
        got = planning_extrema(nominal, t_end)
        assert got["theta_ref_max_abs"] == pytest.approx(theta_max, rel=1e-12)
    # tau* and the centripetal force: a brute-force grid of 200001 points
    t = np.linspace(maneuver.t_i, maneuver.t_f, 200001)
    table = nominal.table(t)
    assert got["tau_ref_max"] == pytest.approx(table["tau_ref"].max(), abs=1e-10)
    assert got["tau_ref_min"] == pytest.approx(table["tau_ref"].min(), abs=1e-10)
    assert got["centripetal_force_max"] == pytest.approx(
        table["centripetal_force"].max(), rel=1e-8
    )


def test_plan_summary_does_not_depend_on_the_samples(capsys):
    code, out, _ = run(capsys, "plan", "--t-end", "1e6", "--samples", 11, "--json")
    assert code == 0
    summary = json.loads(out)
    assert summary["theta_ref_max_abs"] == pytest.approx(0.0646, abs=5e-5)  # NOTES.md
    assert 0.320 < summary["tau_ref_min"] < 0.322 and 0.891 < summary["tau_ref_max"] < 0.893


def test_gain_ranges_over_the_horizon():
    nominal = NominalTrajectory()
    schedules = design_schedules(nominal, (-2,) * 4, (-5,) * 4, "paper")
    ranges = gain_ranges(schedules, nominal, 8.0)
    t = np.linspace(0.0, 8.0, 100001)
    dense = np.hstack(
        [StateFeedback(nominal).gains(t), ObserverGains(nominal, (-5,) * 4).gains(t)]
    )
    for i, name in enumerate(["k1", "k2", "k3", "k4", "h1", "h2", "h3", "h4"]):
        lo, hi = ranges[name]
        scale = 1e-9 * max(1.0, abs(lo), abs(hi))
        assert lo <= dense[:, i].min() + scale and hi >= dense[:, i].max() - scale
        assert lo == pytest.approx(dense[:, i].min(), rel=1e-7, abs=1e-9)
        assert hi == pytest.approx(dense[:, i].max(), rel=1e-7, abs=1e-9)


def test_signal_range_outside_the_window_is_the_constant():
    # a signal that moves only on (2, 3): a bump, constant 1 before and 5 after
    def f(t):
        t = np.asarray(t, dtype=float)
        moving = 1.0 + 4 * (t - 2) + np.sin(np.pi * (t - 2))
        return np.where(t < 2, 1.0, np.where(t > 3, 5.0, moving))

    got = signal_range(f, 10.0, (2.0, 3.0))
    assert got["min"][0] == 1.0 and got["max"][0] == pytest.approx(5.0)
    bump = signal_range(lambda t: np.sin(np.pi * (np.asarray(t) - 2)) * 3, 2.5, (2.0, 3.0))
    assert bump["max"][0] == pytest.approx(3.0, abs=1e-12)  # the peak at t = 2.5, the end


# -- initial states relative to the nominal ---------------------------------------------------
def test_dx0_is_a_deviation_from_each_maneuver_s_nominal(capsys, tmp_path):
    path = tmp_path / "s.csv"
    code, _, err = run(
        capsys, "simulate", "--controller", "output", "--r-init", 0.4, "--r-final", 0.6,
        "--dx0", 0.02, 0, -0.01, 0, "--dxhat0", 0.01, 0, 0, 0, "--samples", 11, "--out", path,
    )  # fmt: skip
    assert code == 0, err
    header = path.read_text().splitlines()[0].split(",")
    first = dict(zip(header, map(float, path.read_text().splitlines()[1].split(",")), strict=True))
    assert first["r"] == pytest.approx(0.42) and first["theta"] == pytest.approx(-0.01)
    assert first["r_hat"] == pytest.approx(0.41) and first["theta_hat"] == 0.0
    # the default deviation follows the maneuver: 0.1 m and 0.1 rad from x*(0)
    scenario = Scenario(maneuver=Maneuver(r_init=0.3, r_final=0.7))
    assert scenario.plant_x0 == pytest.approx((0.4, 0.0, 0.1, 0.0))
    assert Scenario(controller="output").plant_x0 == pytest.approx((0.85, 0.0, 0.05, 0.0))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--x0", 0.9, 0, 0, 0, "--dx0", 0, 0, 0, 0], "--dx0: not allowed with argument --x0"),
        (["--dx0", 0, 0, 0], "argument --dx0: expected 4 numbers"),
        (["--dx0", 0, 0, "nan", 0], "argument --dx0: must be a finite number"),
        (["--dxhat0", 0, 0, 0, 0], "--dxhat0 applies to --controller output only"),
        (["--dx0", 0.5, 0, 0, 0], "must start on the beam"),
        (["--dx0", 0, 0, 1.6, 0], "|theta| must be below pi/2"),
    ],
)
def test_bad_deviations(capsys, argv, message):
    code, out, err = run(capsys, "simulate", "--controller", "state", *argv)
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert err.startswith("bbtool: error: ") and message in err, err


def test_scenario_refuses_both_forms():
    with pytest.raises(ParameterError, match="either x0"):
        Scenario(x0=(0.9, 0, 0, 0), dx0=(0, 0, 0, 0))
    with pytest.raises(ParameterError, match="either xhat0"):
        Scenario(controller="output", xhat0=(0.9, 0, 0, 0), dxhat0=(0, 0, 0, 0))
    assert Scenario(dx0=(0, 0, 0, 0)).starts_on_nominal
    assert not Scenario().starts_on_nominal
    assert not Scenario(controller="output", dx0=(0,) * 4, dxhat0=(0.1, 0, 0, 0)).starts_on_nominal


# -- "converged" holds between samples ----------------------------------------------------------
#: A test loop whose ball position swings about the nominal with period 50 ms and amplitude
#: 6 mm (above the 5 mm tolerance), zero at every multiple of 50 ms: r = A sin(omega t).
SWING_PERIOD, SWING_AMPLITUDE = 0.05, 6e-3


def _swinging_loop():
    """r'' = -omega^2 r (r(0) = 0, r_dot(0) = A omega, so r = A sin(omega t)); the nominal
    r* = 0 with r*_dot(t) = A omega cos(omega t) (the run's own velocity, as a function of t
    alone), and theta, its nominal and their rates zero: only |r - r*| can exceed its
    tolerance, and only between samples 50 ms apart."""
    import control as ct

    omega = 2 * math.pi / SWING_PERIOD

    def updfcn(t, x, u, params):
        return np.array([x[1], -omega**2 * x[0], 0.0 * x[2], 0.0 * x[3]])

    def outfcn(t, x, u, params):
        zero = 0.0 * x[0]
        r_ref_dot = zero + SWING_AMPLITUDE * omega * np.cos(omega * np.asarray(t))
        return np.array([x[0], x[1], x[2], x[3], zero, zero, r_ref_dot, zero, zero, zero])

    loop = ct.nlsys(updfcn, outfcn, inputs=0, states=["r", "r_dot", "theta", "theta_dot"],
                    outputs=["r", "r_dot", "theta", "theta_dot", "tau", "r_ref", "r_ref_dot",
                             "theta_ref", "theta_ref_dot", "tau_ref"], name="swing")
    return loop, [0.0, SWING_AMPLITUDE * omega, 0.0, 0.0]


@pytest.mark.parametrize("spacing", [5e-3, 50e-3])
def test_an_error_beyond_tolerance_only_between_samples_is_not_converged(monkeypatch, spacing):
    import bbtool.base.convergence as convergence
    import bbtool.loops.diagram as diagram

    # the run's internal samples (summary grid and settling grid) every `spacing` seconds
    monkeypatch.setattr(convergence, "SETTLING_SPACING", spacing)
    monkeypatch.setattr(diagram, "SUMMARY_SPACING", spacing)
    loop, x0 = _swinging_loop()
    resp = diagram.simulate(loop, np.linspace(0.0, 8.0, 161), x0)
    window = resp.fine.time >= 7.0
    sampled = np.abs(resp.fine.outputs["r"][window]).max()
    if spacing == 50e-3:  # the samples alone see (almost) nothing of the swing
        assert sampled < 1e-6
    summary = run_summary(resp)
    assert summary["converged"] is False
    failed = {f["quantity"]: f for f in summary["convergence"]["failed"]}
    assert set(failed) == {"r"}
    # the largest error is the swing's amplitude, at a crest: a quarter period past a zero
    # (above the samples' 0.95 A at 5 ms; the integration error of 140 periods is ~1e-5 A)
    assert failed["r"]["max_abs_error"] == pytest.approx(SWING_AMPLITUDE, rel=1e-4)
    phase = (failed["r"]["t"] / SWING_PERIOD) % 0.5
    assert phase == pytest.approx(0.25, abs=1e-3)


@pytest.mark.parametrize("spacing", [5e-3, 50e-3])
def test_a_batch_member_beyond_tolerance_only_between_samples_is_not_converged(spacing):
    import control as ct

    from bbtool.base.convergence import batch_window_ratios, converged
    from bbtool.sim.batch import simulate_batch

    block, x0 = _swinging_loop()
    loop = ct.interconnect([block], inplist=[], outlist=list(block.output_labels),
                           outputs=list(block.output_labels), name="swing")
    timepts = np.concatenate([[0.0], np.arange(7.0, 8.0 + spacing / 2, spacing)])
    res = simulate_batch(loop, timepts, [x0])
    sampled_only = simulate_batch(loop, timepts, [x0], between_samples=False)
    assert np.array_equal(res.states, sampled_only.states)  # (the same run)
    if spacing == 50e-3:  # on the samples alone the swing is (almost) invisible
        assert bool(converged(batch_window_ratios(sampled_only), sampled_only.diverged)[0])
    ratios = batch_window_ratios(res)[0]
    assert ratios[0] > 1.0 and (ratios[1:] <= 1.0).all()
    assert bool(converged(batch_window_ratios(res), res.diverged)[0]) is False
    assert res.window_peaks[0, 0] == pytest.approx(SWING_AMPLITUDE, rel=1e-4)  # (exact)


def test_window_peaks_of_a_known_polynomial_step():
    """One step whose error e(t) = 1e-2 (1 - ((t - 7.3) / 0.1)^2) (a parabola peaking at
    7.3 s between the step's nodes) gives exactly that peak, and no step: None."""
    from bbtool.sim.window import NODES, window_peaks

    labels = ["r", "r_dot", "theta", "theta_dot", "r_ref", "r_ref_dot", "theta_ref",
              "theta_ref_dot"]

    def dense(times):
        r = 1e-2 * (1.0 - ((np.asarray(times) - 7.3) / 0.1) ** 2)
        return np.vstack([r, 0 * r, 0 * r, 0 * r])

    def outputs_at(times, states):
        zero = np.zeros_like(times)
        return np.vstack([*states, zero, zero, zero, zero])

    for t_old, t in ((7.22, 7.37), (7.3 - 0.04 * 0.5, 7.37)):
        peaks = window_peaks([(t_old, t, dense)], 7.0, outputs_at, labels)
        assert peaks["max_abs_error"]["r"] == pytest.approx(1e-2, rel=1e-12)
        assert peaks["t"]["r"] == pytest.approx(7.3, abs=1e-9)
        assert peaks["max_abs_error"]["theta"] == 0.0
    # a step that ends before the window starts is not in it
    assert window_peaks([(6.0, 6.9, dense)], 7.0, outputs_at, labels) is None
    assert NODES >= 5  # (the RK45 dense output, a quartic, is reproduced)


def _swinging_batch_loop():
    import control as ct

    block, x0 = _swinging_loop()
    loop = ct.interconnect([block], inplist=[], outlist=list(block.output_labels),
                           outputs=list(block.output_labels), name="swing")
    return loop, x0


@pytest.mark.parametrize("spacing", [5e-3, 50e-3])
def test_an_rk4_member_beyond_tolerance_only_between_samples_is_not_converged(spacing):
    """The fixed-step RK4 batch (the Monte Carlo's engine, 1 ms steps) bounds the error on
    every step's cubic Hermite interpolant: the verdict is the same at 5 and 50 ms."""
    from bbtool.base.convergence import batch_window_ratios, converged
    from bbtool.sim.fixed_step import simulate_on_grid

    loop, x0 = _swinging_batch_loop()
    timepts = np.arange(0.0, 8.0 + spacing / 2, spacing)
    grid = np.linspace(0.0, 8.0, 8001)
    res = simulate_on_grid(loop, timepts, [x0], grid, np.zeros((grid.size, 0)))
    in_window = res.time >= 7.0
    sampled = np.abs(res.output("r")[0, in_window]).max()
    if spacing == 50e-3:  # the samples alone see (almost) nothing of the swing
        assert sampled < 1e-4
    ratios = batch_window_ratios(res)[0]
    assert ratios[0] > 1.0 and (ratios[1:] <= 1.0).all()
    assert bool(converged(batch_window_ratios(res), res.diverged)[0]) is False
    # beyond the tolerance, the window's largest error is the swing's amplitude (the RK4
    # steps and their Hermite interpolants within 1e-3 of it), at a crest
    peak, when = res.window_peaks[0, 0], res.window_peak_times[0, 0]
    assert peak == pytest.approx(SWING_AMPLITUDE, rel=1e-3)
    assert (when / SWING_PERIOD) % 0.5 == pytest.approx(0.25, abs=1e-2)
    # the single run of the member carries the same peaks for its report
    resp = res.response(0)
    assert resp.window_peaks["max_abs_error"]["r"] == res.window_peaks[0, 0]


def test_hermite_step_peak_against_a_dense_evaluation():
    """One step whose ends sit on the nominal (error 0) but whose slopes make the cubic
    Hermite interpolant bulge: the peak is the bulge, h v sqrt(3) / 18, at
    s = (3 - sqrt(3)) / 6, against 10^6 points of the interpolant."""
    from bbtool.sim.window import WindowPeaks

    h, v = 0.01, 12.0
    peaks = WindowPeaks(1, 0.0, lambda times: np.zeros((4, np.size(times))))
    zero = np.zeros((4, 1))
    slope = np.array([[v], [0.0], [0.0], [0.0]])
    peaks.hermite_step(np.arange(1), np.ones(1, dtype=bool), 3.0, h, (zero, slope, zero, slope))
    s = np.linspace(0.0, 1.0, 1_000_001)
    dense = np.abs(h * v * (s - 3 * s**2 + 2 * s**3)).max()
    assert peaks.peak[0, 0] == pytest.approx(dense, rel=1e-9)
    assert peaks.peak[0, 0] == pytest.approx(h * v * math.sqrt(3) / 18, rel=1e-12)
    assert peaks.when[0, 0] == pytest.approx(3.0 + h * (3 - math.sqrt(3)) / 6, abs=1e-12)
    assert (peaks.peak[0, 1:] == 0.0).all()
