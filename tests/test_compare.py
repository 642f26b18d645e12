"""``bbtool compare`` and :func:`bbtool.studies.compare.compare_designs`.

Figures of merit are checked against runs made here with :func:`bbtool.run_scenario`
and integrals summed by hand; the fraction converged against single-run simulations of
every grid point (on a small grid patched in for speed).
"""

from __future__ import annotations

import csv
import io
import json
import os

import numpy as np
import pytest

import bbtool.studies.compare
import bbtool.studies.sweep
from bbtool.base.convergence import TRACKING_TOLERANCE
from bbtool.base.errors import ParameterError
from bbtool.base.parameters import PlantParameters
from bbtool.cli import main
from bbtool.design.lqr import LQRWeights
from bbtool.loops.diagram import initial_state, simulate
from bbtool.loops.rig import Rig
from bbtool.studies.compare import COLUMNS, MISMATCH_SEED, MISMATCH_SPREADS, compare_designs
from bbtool.studies.scenarios import Scenario, run_scenario

SMALL_GRIDS = {
    "state": ((-0.15, 0.15, 3), (-0.6, 0.6, 2)),
    "output": ((-0.1, 0.1, 2), (0.0, 0.0, 1)),
}


def by_hand_trapezoid(y, t):
    return sum(0.5 * (y[i] + y[i + 1]) * (t[i + 1] - t[i]) for i in range(len(t) - 1))


@pytest.fixture(scope="module")
def state_comparison():
    return compare_designs(Scenario(controller="state", samples=401), sweep=False,
                           mismatch=False)


def test_rows_are_the_figures_of_merit_of_separate_runs(state_comparison):
    assert [row["design"] for row in state_comparison.rows] == ["paper", "ltv", "lqr"]
    for row in state_comparison.rows:
        assert list(row) == list(COLUMNS)
        resp = run_scenario(Scenario(controller="state", samples=401, design=row["design"]))
        t, o = resp.time, resp.outputs
        e_r, d_tau = o["r"] - o["r_ref"], o["tau"] - o["tau_ref"]
        assert row["r_error_final"] == pytest.approx(e_r[-1], abs=1e-12)
        assert row["ise_r"] == pytest.approx(by_hand_trapezoid(e_r**2, t), rel=1e-9)
        assert row["ise_torque"] == pytest.approx(by_hand_trapezoid(d_tau**2, t), rel=1e-9)
        assert row["peak_torque_correction"] == pytest.approx(np.abs(d_tau).max(), rel=1e-12)
        # the settling-window criterion, by hand on the samples of the last second
        window = t >= t[-1] - 1.0
        within = all(
            np.max(np.abs(o[x][window] - o[ref][window])) <= TRACKING_TOLERANCE[x]
            for x, ref in (("r", "r_ref"), ("r_dot", "r_ref_dot"), ("theta", "theta_ref"),
                           ("theta_dot", "theta_ref_dot"))
        )
        assert row["converged"] == within
        assert row["peak_gain_h"] is None and row["fraction_converged"] is None
        assert row["fraction_converged_mismatch"] is None


def test_the_lqr_tracks_the_paper_maneuver_better_with_less_effort(state_comparison):
    paper, ltv, lqr = state_comparison.rows
    assert lqr["ise_r"] < paper["ise_r"] < ltv["ise_r"]
    assert lqr["ise_torque"] < paper["ise_torque"]
    assert abs(lqr["r_error_final"]) < 1e-6


def test_fraction_converged_counts_single_runs(monkeypatch):
    monkeypatch.setattr(bbtool.studies.sweep, "DEFAULT_GRIDS", SMALL_GRIDS)
    scenario = Scenario(controller="state", samples=201)
    result = compare_designs(scenario, ("paper", "lqr"), mismatch=False)
    r_grid, theta_grid = SMALL_GRIDS["state"]
    for row in result.rows:
        sc = result.scenarios[row["design"]]
        nominal = sc.nominal()
        loop = sc.loop(nominal)
        x_star = np.asarray(nominal.state(0.0))
        converged = []
        for dtheta in np.linspace(*theta_grid):
            for dr in np.linspace(*r_grid):
                x0 = x_star + np.array([dr, 0.0, dtheta, 0.0])
                window = np.linspace(sc.t_end - 1.0, sc.t_end, 201)  # the settling window
                resp = simulate(loop, np.concatenate([[0.0], window]),
                                initial_state(loop, nominal, x0))
                o = resp.outputs
                converged.append(not resp.diverged and all(
                    np.max(np.abs(o[x][1:] - o[ref][1:])) <= TRACKING_TOLERANCE[x]
                    for x, ref in (("r", "r_ref"), ("r_dot", "r_ref_dot"),
                                   ("theta", "theta_ref"), ("theta_dot", "theta_ref_dot"))
                ))
        assert row["fraction_converged"] == pytest.approx(np.mean(converged))


def test_lqr_weights_reach_the_lqr_row_only():
    heavy = LQRWeights(q=(1e3, 10.0, 10.0, 1.0))
    plain = compare_designs(Scenario(samples=201), ("lqr",), sweep=False, mismatch=False)
    weighted = compare_designs(Scenario(samples=201), ("lqr", "paper"), lqr_weights=heavy,
                               sweep=False, mismatch=False)
    assert weighted.scenarios["lqr"].lqr_weights == heavy
    assert weighted.scenarios["paper"].lqr_weights is None
    assert weighted.rows[0]["peak_gain_k"] > plain.rows[0]["peak_gain_k"]
    with pytest.raises(ParameterError, match="designs must be distinct names among paper"):
        compare_designs(Scenario(), ("paper", "best"))


def test_horizons_the_studies_cannot_afford_are_refused_before_anything_runs():
    with pytest.raises(ParameterError, match=r"t_end: the mismatch study integrates 100 runs "
                       r"with 10 ms steps to t_end, which must be at most 100 s; got 500 s "
                       r"\(or skip it with mismatch=False\)"):
        compare_designs(Scenario(t_end=500.0), sweep=False)
    with pytest.raises(ParameterError, match=r"t_end: the sweeps integrate every run to t_end, "
                       r"which must be at most 10000 s; got 20000 s"):
        compare_designs(Scenario(t_end=2e4), mismatch=False)


def drawn_plant(i: int) -> PlantParameters:
    """Run i's actual plant, drawn here as documented: u = default_rng([seed, i, 1]) on
    (m, R, J, JB, g), m, J, JB within +-10 % and R within +-5 % of the paper's values."""
    u = np.random.default_rng([MISMATCH_SEED, i, 1]).uniform(-1.0, 1.0, 5)
    return PlantParameters(m=0.11 * (1 + 0.1 * u[0]), R=0.015 * (1 + 0.05 * u[1]),
                           J=1e-2 * (1 + 0.1 * u[2]), J_B=1e-5 * (1 + 0.1 * u[3]))


def test_the_mismatch_column_counts_single_runs_on_the_drawn_plants(monkeypatch):
    monkeypatch.setattr(bbtool.studies.compare, "MISMATCH_RUNS", 4)
    assert MISMATCH_SPREADS == ("m=10%", "J=10%", "JB=10%", "R=5%")
    result = compare_designs(Scenario(controller="state"), ("paper", "lqr"), sweep=False)
    for row in result.rows:
        columns = result.mismatch[row["design"]]
        converged = []
        for i in range(4):
            plant = drawn_plant(i)
            assert columns["m"][i] == pytest.approx(plant.m, rel=1e-14)
            assert columns["R"][i] == pytest.approx(plant.R, rel=1e-14)
            # the adaptive single-run path: control.input_output_response on the rig loop
            resp = run_scenario(Scenario(controller="state", design=row["design"],
                                         rig=Rig(actual=plant)))
            o = resp.outputs
            window = resp.time >= resp.time[-1] - 1.0
            converged.append(not resp.diverged and all(
                np.max(np.abs(o[x][window] - o[ref][window])) <= TRACKING_TOLERANCE[x]
                for x, ref in (("r", "r_ref"), ("r_dot", "r_ref_dot"),
                               ("theta", "theta_ref"), ("theta_dot", "theta_ref_dot"))
            ))
            if not resp.diverged:  # RK4 with 10 ms steps against rtol 1e-8
                assert columns["r_error"][i] == pytest.approx(
                    o["r"][-1] - o["r_ref"][-1], abs=1e-7)
        assert list(columns["converged"]) == converged
        assert row["fraction_converged_mismatch"] == pytest.approx(np.mean(converged))
    # the LQR copes with the mismatch better than the paper's design
    paper, lqr = result.rows
    assert lqr["fraction_converged_mismatch"] > paper["fraction_converged_mismatch"]


def run_cli(capsys, *args):
    """``bbtool compare *args`` in-process: (exit status, standard output, standard error)."""
    code = main(["compare", *args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_output_feedback_csv_json_and_plot(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, "--controller", "output", "--no-sweep", "--no-mismatch",
                           "--samples", "401", "--out", "c.csv", "--plot", "c.png")
    assert code == 0 and err == "", err
    rows = list(csv.DictReader(io.StringIO((tmp_path / "c.csv").read_text())))
    assert [r["design"] for r in rows] == ["paper", "ltv", "lqr"]
    assert list(rows[0]) == list(COLUMNS)
    assert all(r["fraction_converged"] == "" for r in rows)
    assert all(r["fraction_converged_mismatch"] == "" for r in rows)
    assert all(float(r["peak_gain_h"]) > 0 for r in rows)
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, out, _ = run_cli(capsys, "--controller", "output", "--no-sweep", "--no-mismatch",
                           "--samples", "401", "--json", "--designs", "lqr", "paper")
    data = json.loads(out)
    assert [d["design"] for d in data] == ["lqr", "paper"]
    by_design = {r["design"]: r for r in rows}
    for d in data:  # the same runs: the CSV holds the same numbers (repr round trip)
        assert d["ise_r"] == float(by_design[d["design"]]["ise_r"])
        assert d["converged"] == (by_design[d["design"]]["converged"] == "1")


def test_cli_fills_the_mismatch_column(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    # one study: the table on standard output, the figures in the CSV (repr round trip)
    code, text, err = run_cli(capsys, "--no-sweep", "--designs", "lqr", "--samples", "201",
                              "--out", "m.csv")
    assert code == 0 and err == "", err
    (row,) = csv.DictReader(io.StringIO((tmp_path / "m.csv").read_text()))
    fraction = float(row["fraction_converged_mismatch"])
    # a fraction of the 100 plants of the study, and some of them converge (the LQR row)
    assert 0.0 < fraction <= 1.0
    assert 100 * fraction == pytest.approx(round(100 * fraction), abs=1e-9)
    assert "mismatch conv." in text and "100 plants with m=10% J=10% JB=10% R=5%" in text


def test_the_studies_run_on_any_executor_with_checkpoints_and_the_same_rows(monkeypatch,
                                                                           tmp_path):
    from concurrent.futures import ProcessPoolExecutor

    from bbtool.studies.distributed import CheckpointError, ChunkStatus, RunOptions

    monkeypatch.setattr(bbtool.studies.sweep, "DEFAULT_GRIDS", SMALL_GRIDS)
    monkeypatch.setattr(bbtool.studies.compare, "MISMATCH_RUNS", 6)
    scenario = Scenario(controller="state", samples=201, t_end=6.0)
    plain = compare_designs(scenario, ("paper",))
    seen = []
    directory = tmp_path / "ck"
    with ProcessPoolExecutor(max_workers=2) as pool:
        options = RunOptions(chunk_size=2, executor=pool, checkpoint=directory,
                             on_chunk=seen.append)
        pooled = compare_designs(scenario, ("paper",), options=options)
    assert pooled.rows == plain.rows
    assert sorted(os.listdir(directory)) == ["mismatch-paper", "sweep-paper"]
    assert all(isinstance(s, ChunkStatus) for s in seen)
    assert {s.runs_total for s in seen} == {6} and len(seen) == 2 * (1 + 3)
    with pytest.raises(CheckpointError, match="already holds a checkpoint; pass resume=True"):
        compare_designs(scenario, ("paper",), options=RunOptions(checkpoint=directory))
    resumed = compare_designs(
        scenario, ("paper",), options=RunOptions(checkpoint=directory, resume=True))
    assert resumed.rows == plain.rows
