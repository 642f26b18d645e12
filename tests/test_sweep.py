"""Region-of-attraction sweeps (bbtool.studies.sweep) against single runs, and ``bbtool sweep``."""

import csv
import io
import json
import math

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from bbtool.base.errors import ParameterError  # noqa: E402
from bbtool.base.parameters import PlantParameters  # noqa: E402
from bbtool.cli import main  # noqa: E402
from bbtool.files.io import save_figure  # noqa: E402
from bbtool.loops.rig import Rig  # noqa: E402
from bbtool.plots.studies import figure_sweep  # noqa: E402
from bbtool.studies.scenarios import Scenario, run_scenario, run_summary  # noqa: E402
from bbtool.studies.sweep import (  # noqa: E402
    ProgressBar,
    grid_axis,
    run_sweep,
)

STATE = Scenario(controller="state", samples=161)
# classified at 6 s, soon after the maneuver: some runs have not settled yet
STATE_6 = Scenario(controller="state", samples=161, t_end=6.0)
OUTPUT = Scenario(controller="output", samples=161)


@pytest.fixture(scope="module")
def state_sweep():
    # includes converged, not converged and diverged runs (see the default heat map)
    return run_sweep(STATE_6, [-0.4, 0.0, 0.15], [-1.0, -0.6, 0.1])


def _single(scenario, result, k):
    x0 = tuple(result.x0[k])
    xhat0 = None if result.xhat0 is None else tuple(result.xhat0[k])
    return run_scenario(Scenario(**{**scenario.__dict__, "x0": x0, "xhat0": xhat0}))


def test_state_sweep_classifies_like_single_runs(state_sweep):
    result = state_sweep
    assert result.shape == (3, 3)
    x_star = STATE.nominal().state(0.0)
    outcomes = set()
    for k in range(9):
        i, j = divmod(k, 3)
        assert result.x0[k, 0] == pytest.approx(x_star[0] + result.r0[j])
        assert result.x0[k, 2] == pytest.approx(x_star[2] + result.theta0[i])
        assert result.x0[k, 1] == 0.0 and result.x0[k, 3] == 0.0
        single = _single(STATE_6, result, k)
        summary = run_summary(single)
        assert bool(result.converged[k]) == summary["converged"]
        assert bool(result.diverged[k]) == bool(single.diverged)
        if single.diverged:
            assert result.diverged_at[k] == pytest.approx(single.diverged_at, abs=1e-5)
        else:
            assert result.r_error[k] == pytest.approx(summary["tracking_error_final"][0], abs=1e-6)
            assert result.theta_error[k] == pytest.approx(
                summary["tracking_error_final"][2], abs=1e-6
            )
        outcomes.add(int(result.outcome[k]))
    assert outcomes == {0, 1, 2}


def test_output_sweep_with_estimation_error(state_sweep):
    result = run_sweep(OUTPUT, [0.0, 0.05], [0.05], estimation_error=(0.02, -0.01))
    assert np.allclose(result.xhat0 - result.x0, [0.02, 0.0, -0.01, 0.0])
    for k in range(2):
        assert bool(result.converged[k]) == run_summary(_single(OUTPUT, result, k))["converged"]
    on_nominal = run_sweep(OUTPUT, [0.05], [0.05])
    assert np.allclose(on_nominal.xhat0, OUTPUT.nominal().state(0.0))
    assert on_nominal.summary()["observer_start"] == "nominal"


def test_the_beam_end_is_a_divergence():
    on_beam = run_sweep(STATE, [-0.4, 0.0, 0.6], [-0.6, 0.1])
    assert on_beam.summary()["criterion"]["beam_length"] == 1.0
    # the ball starts at r = 1.4 m in the last column: off the 1 m beam at once
    assert on_beam.diverged[2::3].all() and np.all(on_beam.t_stop[2::3] == 0.0)
    long_beam = Scenario(samples=161, plant=STATE.plant.replace(beam_length=2.0))
    longer = run_sweep(long_beam, [0.6], [-0.6, 0.1])
    assert longer.summary()["criterion"]["beam_length"] == 2.0
    assert not longer.diverged.all()
    # a ball that leaves the beam on the way: the divergence time is where |r| = L
    single = run_scenario(Scenario(**{**long_beam.__dict__, "x0": (1.4, 0.0, -0.6, 0.0)}))
    if single.diverged:
        assert "left the beam" in single.divergence


def test_summary_and_table(state_sweep):
    result = state_sweep
    summary = result.summary()
    table = result.table()
    converged = np.asarray(table["converged"])
    assert summary["runs"] == 9 == len(table["t"])
    assert summary["fraction_converged"] == pytest.approx(converged.mean())
    assert summary["converged"] + summary["not_converged"] + summary["diverged"] == 9
    assert summary["largest_converged_deviation"]["r0"] == pytest.approx(
        np.abs(table["r0_deviation"][converged]).max()
    )
    assert summary["largest_converged_deviation"]["theta0"] == pytest.approx(
        np.abs(table["theta0_deviation"][converged]).max()
    )
    assert summary["grid"] == {
        "r0": {"min": -0.4, "max": 0.15, "n": 3},
        "theta0": {"min": -1.0, "max": 0.1, "n": 3},
    }
    assert list(table)[0] == "t"
    diverged = np.asarray(table["diverged"])
    assert np.all(table["t"][~diverged] == STATE_6.t_end)
    assert np.all(table["t"][diverged] < STATE_6.t_end)
    json.dumps(summary, allow_nan=False)


def test_axis_reach_walks_out_from_the_nominal():
    result = run_sweep(STATE, [0.0], [-1.2, -0.9, -0.6, -0.3, 0.0, 0.3])
    conv = result.converged
    reach = result.summary()["converged_reach_on_axis"]["theta0"]
    # contiguous converged run from theta0 = 0 downwards
    k = 4
    while k > 0 and conv[k - 1]:
        k -= 1
    assert reach == {"min": result.theta0[k], "max": 0.3}
    assert not conv[0]


def test_figure_is_a_figure_and_saves(state_sweep, tmp_path):
    fig = figure_sweep(state_sweep)
    assert isinstance(fig, Figure)
    titles = [ax.get_title() for ax in fig.axes]
    assert any("converged" in t for t in titles)
    path = tmp_path / "roa.png"
    save_figure(path, fig)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_grid_axis_validation():
    assert np.allclose(grid_axis(-1, 1, 5, "r0"), [-1, -0.5, 0, 0.5, 1])
    assert np.allclose(grid_axis(0.2, 0.2, 1, "r0"), [0.2])
    for args, message in [
        ((1, 0, 3), "MAX must not be below MIN"),
        ((0, 1, 0), "an integer from 1 to 250000"),
        ((0, 1, 250_001), "an integer from 1 to 250000"),
        ((0, 1, 1), "N = 1 needs MIN = MAX"),
        ((0, math.inf, 3), "finite"),
    ]:
        with pytest.raises(ParameterError, match=message):
            grid_axis(*args, "r0")


def test_bad_sweeps_are_refused():
    with pytest.raises(ParameterError, match="pi/2"):
        run_sweep(STATE, [0.0], [1.6])
    with pytest.raises(ParameterError, match="output-feedback"):
        run_sweep(STATE, [0.0], [0.0], estimation_error=(0.1, 0.0))
    with pytest.raises(ParameterError, match="finite"):
        run_sweep(STATE, [np.nan], [0.0])


def test_a_process_pool_gives_the_same_bits(state_sweep):
    from concurrent.futures import ProcessPoolExecutor

    from bbtool.studies.distributed import RunOptions

    with ProcessPoolExecutor(max_workers=2) as pool:
        options = RunOptions(chunk_size=2, executor=pool)
        two = run_sweep(STATE_6, [-0.4, 0.0, 0.15], [-1.0, -0.6, 0.1], options=options)
    for name in ("outcome", "diverged_at", "t_stop", "r_error", "theta_error", "window_ratio"):
        assert np.array_equal(getattr(two, name), getattr(state_sweep, name), equal_nan=True)
    assert len(set(two.outcome.tolist())) > 1  # a grid that tells outcomes apart


def test_progress_bar_is_quiet_for_quick_runs_and_off_a_terminal():
    quiet, shown = io.StringIO(), io.StringIO()
    bar = ProgressBar("x", stream=quiet, delay=60.0, enabled=True)
    bar(0.5)
    bar.close()
    assert quiet.getvalue() == ""
    not_a_terminal = ProgressBar("x", stream=quiet, delay=0.0)
    not_a_terminal(0.5)
    not_a_terminal.close()
    assert quiet.getvalue() == ""
    bar = ProgressBar("sweep", stream=shown, delay=0.0, enabled=True)
    bar(0.5)
    bar.close()
    text = shown.getvalue()
    assert "sweep [" in text and "100.0%" in text and text.endswith("\n")


# -- command line ---------------------------------------------------------------------------
def run(capsys, *argv):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_state_sweep_json_csv_plot(capsys, tmp_path):
    out, plot = tmp_path / "s.csv", tmp_path / "s.png"
    code, stdout, stderr = run(
        capsys, "sweep", "--controller", "state", "--r0", "-0.4", "0.6", "3",
        "--theta0", "-1.0", "0.1", "2", "--json", "--out", out, "--plot", plot,
    )  # fmt: skip
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary["runs"] == 6 and summary["controller"] == "state"
    assert {"grid", "fraction_converged", "largest_converged_deviation"} <= set(summary)
    with open(out, newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 6
    assert list(rows[0])[:3] == ["t", "r0_deviation", "theta0_deviation"]
    assert [float(r["r0_deviation"]) for r in rows[:3]] == pytest.approx([-0.4, 0.1, 0.6])
    fraction = np.mean([int(r["converged"]) for r in rows])
    assert summary["fraction_converged"] == pytest.approx(fraction)
    assert plot.read_bytes()[:4] == b"\x89PNG"


def test_cli_output_sweep_text(capsys):
    code, stdout, stderr = run(
        capsys, "sweep", "--controller", "output", "--r0", "0", "0.05", "2",
        "--theta0", "0.05", "0.05", "1", "--estimation-error", "0.01", "0",
        "--observer-poles", "-6", "-6", "-6", "-6",
    )  # fmt: skip
    assert code == 0, stderr
    assert "sweep (output feedback): 2 runs" in stdout


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--r0", "1", "0", "3"], "MAX must not be below MIN"),
        (["--r0", "0", "1", "x"], "N must be an integer"),
        (["--r0", "0", "nan", "3"], "finite"),
        (["--estimation-error", "0.1", "0"], "needs --controller output"),
        (["--theta0", "0", "2", "3"], "pi/2"),
        (["--poles", "1", "-2", "-2", "-2"], "left half-plane"),
        (["--controller", "both"], "invalid choice"),
    ],
)
def test_cli_bad_input_is_one_line_and_status_2(capsys, argv, message):
    code, stdout, stderr = run(capsys, "sweep", *argv)
    assert code == 2
    assert stderr.count("\n") == 1 and stderr.startswith("bbtool: error: ")
    assert message in stderr


def test_a_horizon_beyond_the_limit_is_refused_at_once(capsys):
    from bbtool.studies.sweep import MAX_T_END

    with pytest.raises(ParameterError, match="at most 10000 s; got 2"):
        run_sweep(Scenario(controller="state", t_end=2e4), [0.0], [0.0])
    assert MAX_T_END == 1e4
    assert main(["sweep", "--t-end", "2e4", "--r0", "0", "0", "1", "--theta0", "0", "0", "1"]) == 2
    assert "t_end: a sweep integrates every run to t_end" in capsys.readouterr().err


@pytest.mark.parametrize("extra", [
    {"integral_pole": -3.0},
    {"rig": Rig(tau_max=1.0)},
    {"rig": Rig(noise_std=1e-3)},
    {"rig": Rig(actual=PlantParameters(m=0.06))},
])
def test_a_sweep_refuses_a_loop_with_external_inputs_before_any_run(extra):
    """A sweep simulates the ideal loop (simulate_batch: no external inputs); a rig or
    integral action is refused with the API's parameter named, not in a failing chunk."""
    scenario = Scenario(samples=41, **extra)
    with pytest.raises(ParameterError, match="ideal loop of section 4") as info:
        run_sweep(scenario, [0.8, 0.9], [0.0, 0.1])
    assert info.value.parameter == "scenario"


def test_an_ideal_rig_sweeps_as_no_rig():
    """Rig() (nothing to simulate) is the ideal loop: the same rows as rig=None."""
    plain = run_sweep(Scenario(samples=41), [0.8, 0.9], [0.0, 0.1])
    rigged = run_sweep(Scenario(samples=41, rig=Rig()), [0.8, 0.9], [0.0, 0.1])
    np.testing.assert_array_equal(plain.r_error, rigged.r_error)
    np.testing.assert_array_equal(plain.theta_error, rigged.theta_error)
