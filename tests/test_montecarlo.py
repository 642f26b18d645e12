"""Monte Carlo studies (bbtool.studies.montecarlo) and ``bbtool montecarlo``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import binomtest

import bbtool as bb
from bbtool.base.errors import ParameterError
from bbtool.cli import main
from bbtool.loops.rig import Rig
from bbtool.studies.montecarlo import (
    MonteCarlo,
    parse_spread,
    run_montecarlo,
    run_range,
    wilson_interval,
)

# short, coarse runs: the study's logic, not the integrator, is under test here
SCENARIO = bb.Scenario(t_end=6.0, samples=61, rig=Rig(noise_std=5e-4, noise_dt=0.01))
SPREADS = tuple(parse_spread(s) for s in ("m=3%", "J=10%", "JB=0.000001", "R=5%"))


def study(**changes):
    values = {"scenario": SCENARIO, "runs": 12, "spreads": SPREADS, "seed": 5, "chunk_size": 5}
    values.update(changes)
    return MonteCarlo(**values)


@pytest.fixture(scope="module")
def result():
    return run_montecarlo(study())


def test_rows_do_not_depend_on_chunking(result):
    part = run_range(study(chunk_size=3), 4, 10)
    for key, column in part.items():
        np.testing.assert_array_equal(column, result.columns[key][4:10], err_msg=key)


def test_parameters_are_uniform_within_the_spreads():
    s = study(runs=4000)
    plants = s.plants(np.arange(4000))
    m = plants["m"] / 0.11 - 1
    assert m.min() >= -0.03 and m.max() <= 0.03 and m.max() - m.min() > 0.0595
    assert abs(np.mean(m)) < 0.03 * 0.05  # the mean of U(-a, a) is 0 (+- 3 sigma/sqrt n)
    jb = plants["J_B"] - 1e-5
    assert np.all(np.abs(jb) <= 1e-6) and np.ptp(jb) > 1.9e-6
    np.testing.assert_array_equal(plants["g"], 9.81)
    # run i's draw is that of (seed, i): the same in any subset
    np.testing.assert_array_equal(s.plants(np.array([17, 3]))["m"], plants["m"][[17, 3]])


def test_a_run_is_the_single_run_on_its_plant(result):
    """Run 7 re-simulated on its own with the same plant and noise gives the same r(t)."""
    from bbtool.loops.rig import exogenous_inputs, rig_loop
    from bbtool.sim.fixed_step import simulate_on_grid

    c = result.columns
    actual = bb.PlantParameters(**{k: float(c[k][7]) for k in ("m", "R", "J", "J_B", "g")})
    nominal = SCENARIO.nominal()
    rig = Rig(actual=actual, noise_std=5e-4, noise_dt=0.01, seed=5)
    loop = rig_loop(nominal, rig, "state", bb.StateFeedback(nominal))
    x0 = bb.initial_state(loop, nominal, SCENARIO.plant_x0)
    times, U = exogenous_inputs(rig, SCENARIO.t_end, index=7)
    single = simulate_on_grid(loop, SCENARIO.timepts, x0[None], times, U.T, output_names=("r",))
    np.testing.assert_allclose(single.outputs[0, 0], c["r_trace"][7], rtol=0, atol=1e-12)


def test_a_run_with_lqr_integral_action_uses_that_design():
    """--design lqr --lqr-qi: run 2 re-simulated alone, with the LQR design's own five gains
    (bbtool.design.integral.integral_lqr_design, not the frozen-time gains of the paper's design),
    on its plant and noise, gives the same r(t)."""
    from bbtool.design.integral import IntegralFeedback
    from bbtool.design.lqr import LQRWeights
    from bbtool.loops.rig import exogenous_inputs, rig_loop
    from bbtool.sim.fixed_step import simulate_on_grid

    scenario = bb.Scenario(design="lqr", lqr_weights=LQRWeights(qi=1000.0), samples=81,
                           rig=Rig(noise_std=5e-4, noise_dt=0.01))
    s = MonteCarlo(scenario, runs=3, spreads=(parse_spread("m=10%"),), seed=2)
    c = run_range(s, 0, 3)
    nominal = scenario.nominal()
    actual = bb.PlantParameters(m=float(c["m"][2]))
    rig = Rig(actual=actual, noise_std=5e-4, noise_dt=0.01, seed=2)
    integral = IntegralFeedback(nominal, design="lqr", weights=scenario.lqr_weights)
    loop = rig_loop(nominal, rig, "state", bb.StateFeedback(nominal, design="lqr"),
                    integral=integral)
    x0 = np.append(bb.initial_state(loop, nominal, scenario.plant_x0)[:4], 0.0)
    times, U = exogenous_inputs(rig, scenario.t_end, index=2)
    single = simulate_on_grid(loop, scenario.timepts, x0[None], times, U.T, output_names=("r",))
    np.testing.assert_allclose(single.outputs[0, 0], c["r_trace"][2], rtol=0, atol=1e-12)


def test_summary_counts_and_wilson_interval(result):
    summary = result.summary()
    c = result.columns
    assert summary["runs"] == 12
    assert summary["converged"] == int(np.sum(c["converged"]))
    k = summary["converged"]
    assert summary["success_fraction"] == k / 12
    ci = binomtest(k, 12).proportion_ci(confidence_level=0.95, method="wilson")
    assert summary["success_ci95"] == pytest.approx([ci.low, ci.high], abs=1e-12)
    errors = np.abs(c["r_error"][~c["diverged"]])  # the runs that reached t_end
    assert summary["final_error_percentiles"]["p50"] == pytest.approx(np.median(errors))
    assert summary["diverged"] + summary["did_not_converge"] + k == 12
    worst = summary["worst_run"]
    assert c["run"][np.argmax(np.abs(c["r_error"]) / 5e-3)] == worst["run"] or c["diverged"].any()
    json.dumps(summary, allow_nan=False)


def test_wilson_interval_closed_form():
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(1.959963984540054**2 / (10 + 1.959963984540054**2))
    low, high = wilson_interval(10, 10)
    assert high == 1.0 and low == pytest.approx(10 / (10 + 1.959963984540054**2))


@pytest.mark.parametrize(
    "text, message",
    [
        ("m=100%", "positive"),
        ("m=0.2", "positive"),
        ("mass=10%", "valid keys are m, R, J, JB, g"),
        ("m", "KEY=SPREAD"),
        ("m=ten", "number or a percentage"),
        ("m=-5%", ">= 0"),
        ("m=nan", ">= 0"),
    ],
)
def test_bad_spreads(text, message):
    with pytest.raises(ParameterError, match=message):
        study(spreads=(parse_spread(text),))


def _cli(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--vary", "m=120%"], "positive"),
        (["--vary", "L=10%"], "unknown parameter 'L'"),
        (["--noise-std", "-1e-3"], "--noise-std must be a finite number >= 0 [m]"),
        (["--noise-std", "nan"], "--noise-std"),
        (["--tau-max", "0"], "argument --tau-max: must be a positive number"),
        (["--runs", "0"], "--runs"),
        (["--seed", "-1"], "--seed"),
        (["--noise-dt", "1e-12"], "--noise-dt = 1e-12 s, the integration step"),
        (["--noise-std", "0", "--noise-dt", "1e-12"], "the integration step"),
        (["--actual-m", "-0.1"], "actual plant"),
        (["--xhat0", "0.8", "0", "0", "0"], "--controller output only"),
        (["--sample-time", "0"], "sample time must be positive"),
        (["--sample-time", "8"], "smaller than the horizon t_end = 8 s"),
        (["--sample-time", "nan"], "--sample-time"),
    ],
)
def test_cli_errors_are_one_line(argv, message, capsys, tmp_path):
    out_file = tmp_path / "mc.csv"
    code, out, err = _cli(["montecarlo", "--runs", "2", *argv, "--out", str(out_file)], capsys)
    assert code == 2 and out == ""
    assert err.startswith("bbtool: error: ") and err.count("\n") == 1 and message in err, err
    assert not out_file.exists()


def test_cli_json_csv_and_seed(capsys, tmp_path):
    argv = ["montecarlo", "--runs", "4", "--t-end", "6", "--samples", "31", "--vary", "m=2%",
            "--noise-std", "1e-3", "--noise-dt", "0.02", "--seed", "3", "--json"]
    first = tmp_path / "a.csv"
    code, out, err = _cli([*argv, "--out", str(first)], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert set(summary) >= {"success_fraction", "success_ci95", "final_error_percentiles",
                            "peak_tau_percentiles", "worst_run"}
    assert 0.0 <= summary["success_ci95"][0] <= summary["success_fraction"]
    rows = first.read_text().splitlines()
    assert rows[0].split(",")[:3] == ["t", "run", "m"] and len(rows) == 5
    second = tmp_path / "b.csv"
    assert _cli([*argv, "--out", str(second)], capsys)[0] == 0
    assert first.read_bytes() == second.read_bytes()
    third = tmp_path / "c.csv"
    assert _cli([*argv[:-2], "4", "--json", "--out", str(third)], capsys)[0] == 0
    assert first.read_bytes() != third.read_bytes()
    assert math.isfinite(summary["peak_tau_percentiles"]["max"])


@pytest.mark.parametrize("sample_time", [None, 0.02])
def test_rows_with_divergences_do_not_depend_on_chunking(sample_time):
    """Runs that diverge at different times leave the batch (compacted later) without
    touching the others: the rows are the same bits in one chunk of 16 or in chunks of 3,
    with a continuous or a sampled-data controller."""
    harsh = bb.Scenario(t_end=6.0, samples=61, rig=Rig(noise_std=1e-3, noise_dt=0.01, tau_max=0.95))
    spreads = tuple(parse_spread(s) for s in ("m=15%", "J=10%"))

    def rows(chunk):
        study = MonteCarlo(harsh, runs=16, spreads=spreads, seed=2, chunk_size=chunk,
                           sample_time=sample_time)
        return run_range(study, 0, 16)

    whole = rows(16)
    assert 5 <= whole["diverged"].sum() <= 13  # a mixed batch, compacted after the 5th
    assert np.unique(whole["diverged_at"][whole["diverged"]]).size > 2
    part = rows(3)
    for key, column in part.items():
        np.testing.assert_array_equal(column, whole[key], err_msg=key)


def test_cli_chunk_size_default_is_the_library_one():
    from bbtool.cli import build_parser
    from bbtool.studies.montecarlo import CHUNK_SIZE

    assert build_parser("montecarlo").parse_args(["montecarlo"]).chunk_size == CHUNK_SIZE


def test_r_band_is_the_percentile_of_the_runs_that_have_not_diverged():
    from bbtool.studies.montecarlo import MonteCarloResult

    traces = np.array([[0.1, 0.2, 0.3], [0.3, np.nan, np.nan], [0.5, 0.4, np.nan]])
    result = MonteCarloResult(study=None, columns={"r_trace": traces},
                              time=np.arange(3.0), r_ref=np.zeros(3))
    low, median, high = result.r_band((0, 50, 100))
    np.testing.assert_allclose(median[:2], [0.3, 0.3], rtol=1e-15)  # of (0.1, 0.3, 0.5), (0.2, 0.4)
    np.testing.assert_array_equal(low, [0.1, 0.2, 0.3])  # the last: one run left
    np.testing.assert_array_equal(high, [0.5, 0.4, 0.3])
    every = MonteCarloResult(study=None, columns={"r_trace": np.full((2, 2), np.nan)},
                             time=np.arange(2.0), r_ref=np.zeros(2))
    assert np.isnan(every.r_band()).all()


# -- sampled-data control (bbtool.loops.sampled) --------------------------------------------------
SAMPLED = bb.Scenario(
    t_end=6.0, samples=61,
    rig=Rig(noise_std=1e-3, noise_dt=0.01, tau_max=1.0, tau_dist=0.02, tau_dist_time=3.0),
)


SAMPLED_CASES = {
    # state feedback, Ts a multiple of noise_dt, runs that diverge and runs that do not
    "state": (SAMPLED, ("m=12%", "J=10%", "R=5%"), 0.02, 8),
    # output feedback (observer by forward Euler), Ts not a multiple of noise_dt
    "output": (bb.Scenario(controller="output", t_end=6.0, samples=61,
                           rig=Rig(noise_std=2e-4, noise_dt=0.01, tau_max=1.5)),
               ("J=10%",), 0.015, 4),
    # integral action (z by forward Euler) on mismatched plants
    "integral": (bb.Scenario(t_end=6.0, samples=61, integral_pole=-3.0,
                             rig=Rig(noise_std=5e-4, noise_dt=0.004)),
                 ("m=8%",), 0.014, 4),
    # the rig's firmware: the angle measured with its own noise stream, delay one sample
    "angle noise": (bb.Scenario(controller="output", t_end=6.0, samples=61,
                                measure=("r", "theta"),
                                rig=Rig(noise_std=2e-4, noise_dt=0.01, angle_noise_std=1e-3,
                                        delay=1)),
                    ("J=10%",), 0.01, 4),
}


@pytest.mark.parametrize("case", SAMPLED_CASES)
def test_each_sampled_run_is_the_single_sampled_run_on_its_plant(case):
    """Every run of a batch against bbtool.loops.sampled on its own plant and its own noise
    (run index i), bit for bit: a single run is a batch of one, and every operation on a
    batch is element by element; a diverged run diverges at the same step end."""
    from dataclasses import replace

    from bbtool.loops.sampled import simulate_sampled

    scenario, spreads, ts, runs = SAMPLED_CASES[case]
    study = MonteCarlo(scenario, runs=runs, spreads=tuple(map(parse_spread, spreads)), seed=4,
                       sample_time=ts)
    c = run_range(study, 0, runs)
    if case == "state":
        assert 1 <= c["diverged"].sum() <= 7  # both outcomes are compared
    else:
        assert not c["diverged"].any()
    for i in range(runs):
        actual = bb.PlantParameters(**{k: float(c[k][i]) for k in ("m", "R", "J", "J_B", "g")})
        rig = replace(scenario.rig, actual=actual, seed=4)
        single = simulate_sampled(replace(scenario, rig=rig), ts, index=i)
        assert bool(c["diverged"][i]) == single.diverged
        n = single.time.size
        if single.diverged:
            assert c["diverged_at"][i] == single.diverged_at
            n = int(np.sum(scenario.timepts < single.diverged_at))  # the batch's samples
        else:
            assert c["theta_error"][i] == (
                single.outputs["theta"][-1] - single.outputs["theta_ref"][-1])
        np.testing.assert_array_equal(c["r_trace"][i][:n], single.outputs["r"][:n])
        assert np.isnan(c["r_trace"][i][single.time.size:]).all()


def test_sampled_study_tends_to_the_continuous_one_as_the_period_shrinks():
    """Zero-order hold and forward Euler are first order in Ts: from Ts = 20 ms to 5 ms the
    largest deviation from the continuous runs shrinks about 4 times (at least 3), to
    within 1 cm."""
    scenario = bb.Scenario(t_end=6.0, samples=61, rig=Rig(tau_dist=0.01, tau_dist_time=1.0))
    spreads = (parse_spread("J=20%"), parse_spread("R=5%"))

    def traces(sample_time):
        study = MonteCarlo(scenario, runs=3, spreads=spreads, seed=9, sample_time=sample_time)
        return run_range(study, 0, 3)["r_trace"]

    continuous = traces(None)
    errors = [np.max(np.abs(traces(ts) - continuous)) for ts in (0.02, 0.005)]
    assert errors[1] < errors[0] / 3 and errors[1] < 1e-2, errors


@pytest.mark.parametrize("ts, message", [
    (0.0, "positive and smaller than the horizon"),
    (6.0, "smaller than the horizon t_end = 6 s"),
    (-0.01, "positive"),
])
def test_bad_sample_times_of_a_study(ts, message):
    with pytest.raises(ParameterError, match=message):
        MonteCarlo(SAMPLED, runs=2, sample_time=ts)


def test_cli_sample_time_in_the_json(capsys):
    argv = ["montecarlo", "--runs", "2", "--t-end", "6", "--samples", "31", "--noise-dt",
            "0.02", "--json"]
    code, out, err = _cli([*argv, "--sample-time", "0.02"], capsys)
    assert code == 0, err
    assert json.loads(out)["sample_time_s"] == 0.02
    code, out, err = _cli(argv, capsys)
    assert code == 0 and json.loads(out)["sample_time_s"] is None


@pytest.mark.parametrize("sample_time", [None, 0.02])
def test_verdicts_do_not_depend_on_the_sample_spacing(sample_time):
    """The same runs sampled every 50 ms and every 5 ms: the errors between the samples are
    bounded on every integration step, so each run's verdict is the same."""
    verdicts = {}
    for samples in (161, 1601):
        scenario = bb.Scenario(samples=samples, rig=Rig(noise_std=1e-4, noise_dt=0.005))
        result = run_montecarlo(MonteCarlo(scenario, runs=8, spreads=(parse_spread("m=0.3%"),),
                                           seed=5, sample_time=sample_time))  # fmt: skip
        verdicts[samples] = np.asarray(result.columns["converged"], dtype=bool)
        ratios = np.stack([result.columns[f"ratio_{q}"] for q in ("r", "r_dot", "theta",
                                                                  "theta_dot")], axis=1)
        finite = ~np.asarray(result.columns["diverged"], dtype=bool)
        # the verdict is the window's ratios (between the samples included) <= 1
        assert np.array_equal(verdicts[samples][finite], (ratios[finite] <= 1.0).all(axis=1))
    assert np.array_equal(verdicts[161], verdicts[1601])
    if sample_time is None:  # (runs on both sides of the tolerance)
        assert 0 < verdicts[161].sum() < verdicts[161].size


def test_the_settling_horizon_starts_from_the_window_ratio_between_samples():
    """A run still settling whose samples stay within tolerance in both halves of the
    window (0.9, then 0.6 of it) but whose theta error reaches 1.5 times the tolerance
    between them: its horizon is t_end + ln(1.5) / rate, not t_end."""
    from bbtool.base.verdicts import CAUSE_CODES
    from bbtool.studies.montecarlo import MonteCarloResult

    columns = {"run": np.array([0]), "cause": np.array([CAUSE_CODES["still_settling"]]),
               "ratio_first_half": np.array([0.9]), "ratio_second_half": np.array([0.6]),
               "decay_rate": np.array([2.0]), "ratio_r": np.array([0.9]),
               "ratio_r_dot": np.array([0.2]), "ratio_theta": np.array([1.5]),
               "ratio_theta_dot": np.array([0.1])}
    result = MonteCarloResult(study(runs=1), columns, np.zeros(2), np.zeros(2))
    verdicts = result.verdicts()
    assert verdicts["settling_horizon_s"] == pytest.approx(6.0 + math.log(1.5) / 2.0,
                                                           rel=1e-12)
