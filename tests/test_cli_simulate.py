"""``bbtool simulate`` and ``bbtool reproduce`` (the command-line contract of DESIGN.md).

CSV files written by the command are compared with independent ``run_scenario`` runs of
the same options; JSON summaries with the CSV they accompany.  ``reproduce`` runs once
per module.  Where bbtool.plots.planning / bbtool.paper.exact (Figures 2-3, eq. (4)) are not
available, stand-ins are installed for the reproduce tests, which then check everything else.
"""

import csv
import json
import math
import os
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

import bbtool.plots.closed_loop as loop_figures  # noqa: E402
from bbtool.cli import REPRODUCE_FILES, main  # noqa: E402
from bbtool.paper.planning import NominalTrajectory  # noqa: E402
from bbtool.plots.animation import frame_times  # noqa: E402
from bbtool.studies.scenarios import (  # noqa: E402
    CONVERGENCE_TOLERANCE,
    DEFAULT_DX0,
    DEFAULT_OUTPUT_DX0,
    DEFAULT_OUTPUT_X0,
    DEFAULT_X0,
    Scenario,
    run_scenario,
)

STATE_COLUMNS = [
    "t",
    "r",
    "r_dot",
    "theta",
    "theta_dot",
    "tau",
    "r_ref",
    "r_ref_dot",
    "theta_ref",
    "theta_ref_dot",
    "tau_ref",
]
OUTPUT_COLUMNS = STATE_COLUMNS + ["r_hat", "r_dot_hat", "theta_hat", "theta_dot_hat"]
STATES = ("r", "r_dot", "theta", "theta_dot")
REFS = ("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot")
HATS = ("r_hat", "r_dot_hat", "theta_hat", "theta_dot_hat")
JSON_KEYS = {
    "x_final",
    "tracking_error_final",
    "max_abs_theta",
    "max_abs_tau",
    "converged",
    "convergence",
}
DIVERGING = ["--poles", -0.2, -0.2, -0.2, -0.2, "--x0", 0.8, 0, 1.2, 3.0]


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def read_csv(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    data = np.array([[float(x) for x in row] for row in rows[1:]])
    return rows[0], {name: data[:, i] for i, name in enumerate(rows[0])}


def assert_one_line_error(code, out, err, *fragments):
    assert code == 2
    assert out == ""
    assert err.startswith("bbtool: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in err, err


def assert_matches_response(columns, resp):
    np.testing.assert_allclose(columns["t"], resp.time, rtol=0, atol=1e-15)
    for name in resp.output_labels:
        np.testing.assert_allclose(columns[name], resp.outputs[name], rtol=1e-12, atol=1e-14)


def assert_json_matches_csv(summary, columns):
    last = {name: values[-1] for name, values in columns.items()}
    np.testing.assert_allclose(summary["x_final"], [last[k] for k in STATES], rtol=1e-12)
    np.testing.assert_allclose(
        summary["tracking_error_final"],
        [last[k] - last[r] for k, r in zip(STATES, REFS, strict=True)],
        rtol=1e-9,
        atol=1e-15,
    )
    # peaks over the whole run: at least the largest sample, and close to it
    for key, name in (("max_abs_theta", "theta"), ("max_abs_tau", "tau")):
        sampled = np.max(np.abs(columns[name]))
        assert sampled * (1 - 1e-12) <= summary[key] <= sampled * 1.1
    if "r_hat" in columns:
        np.testing.assert_allclose(
            summary["estimation_error_final"],
            [last[h] - last[k] for h, k in zip(HATS, STATES, strict=True)],
            rtol=1e-9,
            atol=1e-15,
        )


# -- simulate: contents ----------------------------------------------------------------------
def test_state_feedback_csv_and_json(tmp_path, capsys):
    path = tmp_path / "state.csv"
    code, out, err = run(
        capsys, "simulate", "--controller", "state", "--samples", 101, "--out", path, "--json"
    )
    assert code == 0 and err == ""
    header, columns = read_csv(path)
    assert header == STATE_COLUMNS
    resp = run_scenario(Scenario(samples=101))
    assert resp.outputs["r"][0] == DEFAULT_X0[0]
    assert_matches_response(columns, resp)
    summary = json.loads(out)
    assert set(summary) == JSON_KEYS
    assert summary["converged"] is True
    assert_json_matches_csv(summary, columns)
    error = summary["tracking_error_final"]
    assert abs(error[0]) <= CONVERGENCE_TOLERANCE[0] and abs(error[2]) <= CONVERGENCE_TOLERANCE[1]


def test_output_feedback_with_every_option(tmp_path, capsys):
    path = tmp_path / "output.csv"
    options = dict(
        x0=(0.82, 0.0, 0.02, 0.0),
        xhat0=(0.8, 0.01, 0.0, 0.0),
        poles=(-2 + 1j, -2 - 1j, -3.0, -3.0),
        observer_poles=(-6.0, -6.0, -7.0, -7.0),
        design="ltv",
    )
    code, out, err = run(
        capsys,
        "simulate",
        "--controller",
        "output",
        "--samples",
        121,
        "--t-end",
        9,
        "--x0",
        *options["x0"],
        "--xhat0",
        *options["xhat0"],
        "--poles",
        "-2+1j",
        "-2-1j",
        -3,
        -3,
        "--observer-poles",
        -6,
        -6,
        -7,
        -7,
        "--design",
        "ltv",
        "--out",
        path,
        "--json",
    )
    assert code == 0, err
    header, columns = read_csv(path)
    assert header == OUTPUT_COLUMNS
    assert columns["t"][-1] == 9.0 and len(columns["t"]) == 121
    resp = run_scenario(Scenario(controller="output", samples=121, t_end=9.0, **options))
    assert_matches_response(columns, resp)
    # the estimate starts where --xhat0 says, the plant where --x0 says
    np.testing.assert_allclose([columns[h][0] for h in HATS], options["xhat0"], atol=1e-15)
    np.testing.assert_allclose([columns[k][0] for k in STATES], options["x0"], atol=1e-15)
    summary = json.loads(out)
    assert set(summary) == JSON_KEYS | {"estimation_error_final"}
    assert_json_matches_csv(summary, columns)


def test_output_feedback_defaults_are_the_documented_scenario(tmp_path, capsys):
    path = tmp_path / "o.csv"
    assert run(capsys, "simulate", "--controller", "output", "--samples", 11, "--out", path)[0] == 0
    _, columns = read_csv(path)
    x_star0 = NominalTrajectory().state(0.0)
    np.testing.assert_allclose([columns[k][0] for k in STATES], DEFAULT_OUTPUT_X0, atol=0)
    np.testing.assert_allclose([columns[h][0] for h in HATS], x_star0, atol=1e-15)


def test_text_summary_without_outputs(capsys):
    code, out, err = run(capsys, "simulate", "--controller", "state", "--samples", 51)
    assert code == 0 and err == ""
    assert "state feedback (section 4.1)" in out and "converged                true" in out


def test_help_defaults_are_the_scenario_defaults(capsys):
    code, out, _ = run(capsys, "simulate", "--help")
    assert code == 0
    text = " ".join(out.split())
    assert "exit status" in text and "1 if it ran but did not converge; 2 if it diverged" in text
    assert "0.1 0 0.1 0" in text and "0.05 0 0.05 0" in text
    assert "over the final settling window [t_end - 1 s, t_end]" in text


# -- simulate: runs that do not converge -----------------------------------------------------
def test_diverging_run_exits_2_with_one_stderr_line(tmp_path, capsys):
    path = tmp_path / "d.csv"
    code, out, err = run(
        capsys,
        "simulate",
        "--controller",
        "state",
        *DIVERGING,
        "--samples",
        801,
        "--out",
        path,
        "--json",
    )
    assert code == 2  # a diverged loop is an error, but its outputs are written
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("bbtool: error: simulation diverged at t = ") and " s: " in err
    summary = json.loads(out)
    assert summary["converged"] is False
    assert set(summary) == JSON_KEYS | {"diverged_at"}
    header, columns = read_csv(path)
    assert header == STATE_COLUMNS
    # the run stops at the divergence time: the CSV holds the samples up to it
    t = columns["t"]
    assert t[-1] <= summary["diverged_at"] < t[-1] + 0.01
    assert f"{summary['diverged_at']:.4g}" in err
    assert 0.05 < summary["diverged_at"] < 1.0
    # the summary is taken at the divergence time, where the state reached a limit (the
    # samples stop before it): |theta| = pi/2 or |r| = L there, within 1e-9
    x = summary["x_final"]
    assert max(abs(x[0]) / 1.0, abs(x[2]) / (math.pi / 2)) == pytest.approx(1.0, abs=1e-9)
    last = [columns[k][-1] for k in STATES]
    np.testing.assert_allclose(x, last, atol=0.05)  # 0.01 s after the last sample
    for key, name in (("max_abs_theta", "theta"), ("max_abs_tau", "tau")):
        assert summary[key] >= np.max(np.abs(columns[name]))
    assert summary["max_abs_theta"] >= abs(x[2])
    assert np.max(np.abs(columns["theta"])) < math.pi / 2


def test_run_that_does_not_converge_in_time_exits_1(capsys):
    code, out, err = run(
        capsys, "simulate", "--controller", "state", "--t-end", 3, "--samples", 61, "--json"
    )
    assert code == 1
    summary = json.loads(out)
    assert summary["converged"] is False and "diverged_at" not in summary
    assert err.startswith("bbtool: simulation did not converge: over the settling window [2, 3] s")
    assert err.count("\n") == 1
    failed = summary["convergence"]["failed"]
    assert failed and all(f["max_abs_error"] > f["tolerance"] for f in failed)
    for f in failed:
        assert f"max |{f['quantity']} - {f['quantity']}*| = {f['max_abs_error']:.4g}" in err


def test_diverging_run_in_a_subprocess(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bbtool",
            "simulate",
            "--controller",
            "state",
            *map(str, DIVERGING),
            "--samples",
            "101",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("bbtool: error: simulation diverged at t = ")
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "diverged at" in proc.stdout


# -- simulate: bad input ---------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv, fragments",
    [
        (["--x0", 0.8, 0, 0.1], ["--x0", "expected 4 numbers, r [m], r_dot [m/s]"]),
        (["--x0", 0.8, 0, "nan", 0], ["--x0", "finite", "nan"]),
        (["--x0", 0.8, "inf", 0, 0], ["--x0", "finite"]),
        (["--x0", 0.8, 0, 0.1, "x"], ["--x0", "expected a number"]),
        (["--x0", 0.8, 0, 1.6, 0], ["x0", "pi/2"]),
        (["--xhat0", 0.8, 0, 0, 0], ["--xhat0", "--controller output"]),
        (["--observer-poles", -5, -5, -5, -5], ["--observer-poles", "--controller output"]),
        (["--poles", -2, -2, 1, -2], ["pole", "left half-plane"]),
        (["--poles", -2, -2], ["4 poles"]),
        (["--animate", "movie.mp4"], ["--animate", ".gif"]),
        (["--samples", 1], ["--samples"]),
    ],
)
def test_bad_input_is_a_one_line_error_and_writes_nothing(tmp_path, capsys, argv, fragments):
    out = tmp_path / "x.csv"
    code, stdout, err = run(capsys, "simulate", "--controller", "state", *argv, "--out", out)
    assert_one_line_error(code, stdout, err, *fragments)
    assert os.listdir(tmp_path) == []


def test_controller_is_state_or_output(capsys):
    # --controller defaults to state (tests/test_cli_consistency.py); other values are refused
    assert_one_line_error(*run(capsys, "simulate", "--controller", "both"), "invalid choice")


def test_unwritable_outputs_are_refused_before_simulating(tmp_path, capsys):
    code, out, err = run(
        capsys, "simulate", "--controller", "state", "--plot", tmp_path / "no" / "f.png"
    )
    assert_one_line_error(code, out, err, "does not exist")


# -- simulate: figure and animation ----------------------------------------------------------
@pytest.mark.parametrize("controller, figure", [("state", "figure_4"), ("output", "figure_5")])
def test_plot_is_figure_4_or_5_of_the_run(tmp_path, capsys, monkeypatch, controller, figure):
    calls = []
    original = getattr(loop_figures, figure)

    def spy(resp, **kwargs):
        calls.append(resp)
        return original(resp, **kwargs)

    monkeypatch.setattr(loop_figures, figure, spy)
    png, data = tmp_path / "f.png", tmp_path / "f.csv"
    code, _, err = run(
        capsys,
        "simulate",
        "--controller",
        controller,
        "--samples",
        81,
        "--plot",
        png,
        "--out",
        data,
    )
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (resp,) = calls
    assert_matches_response(read_csv(data)[1], resp)


def test_animate_writes_a_gif(tmp_path, capsys):
    gif = tmp_path / "run.gif"
    code, _, err = run(
        capsys,
        "simulate",
        "--controller",
        "state",
        "--r-final",
        0.7,
        "--t-i",
        0.3,
        "--t-f",
        1.3,
        "--t-end",
        1.5,
        "--samples",
        31,
        "--x0",
        0.8,
        0,
        0.02,
        0,
        "--animate",
        gif,
        "--json",
    )
    assert code in (0, 1), err
    with Image.open(gif) as image:
        assert image.format == "GIF"
        assert image.n_frames == frame_times(0.0, 1.5, 20).size == 31
    assert os.listdir(tmp_path) == ["run.gif"]


# -- reproduce -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    directory = tmp_path_factory.mktemp("repro") / "figures"  # created by reproduce
    import io
    from contextlib import redirect_stderr, redirect_stdout

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main(["reproduce", "--out", str(directory)])
    return directory, code, out.getvalue(), err.getvalue()


def test_reproduce_writes_every_file(reproduced):
    directory, code, out, err = reproduced
    assert code == 0 and err == ""
    assert sorted(os.listdir(directory)) == sorted(REPRODUCE_FILES)
    for name in REPRODUCE_FILES:
        data = (directory / name).read_bytes()
        if name.endswith(".png"):
            assert data[:8] == b"\x89PNG\r\n\x1a\n", name
    assert f"wrote {len(REPRODUCE_FILES)} files" in out


def test_reproduce_csv_columns(reproduced):
    directory = reproduced[0]
    expected = {
        "figure2.csv": ["t", "r_ref", "theta_exact"],
        "figure3.csv": ["t", "theta_ref", "theta_exact", "centripetal_force"],
        "figure4.csv": STATE_COLUMNS,
        "figure5.csv": OUTPUT_COLUMNS,
        "figure6.csv": ["t", "r_error", "r_dot_error", "theta_error", "theta_dot_error"],
        "rank.csv": [
            "t",
            "ctrb_rank",
            "obsv_rank",
            "ctrb_det",
            "obsv_det",
            "ctrb_cond",
            "obsv_cond",
        ],
        "gains.csv": ["t"] + [f"k{i}" for i in range(1, 5)] + [f"h{i}" for i in range(1, 5)],
    }
    for name, header in expected.items():
        got, columns = read_csv(directory / name)
        assert got == header, name
        np.testing.assert_allclose(columns["t"], np.linspace(0, 8, 801), atol=1e-15)


def test_reproduce_figures_4_and_5_are_the_simulate_csvs(reproduced, tmp_path, capsys):
    directory = reproduced[0]
    for controller, name in (("state", "figure4.csv"), ("output", "figure5.csv")):
        path = tmp_path / f"{controller}.csv"
        assert run(capsys, "simulate", "--controller", controller, "--out", path)[0] == 0
        assert path.read_bytes() == (directory / name).read_bytes()


def test_reproduce_figure_6_is_the_estimation_error(reproduced):
    directory = reproduced[0]
    _, fig5 = read_csv(directory / "figure5.csv")
    _, fig6 = read_csv(directory / "figure6.csv")
    for state, hat in zip(STATES, HATS, strict=True):
        np.testing.assert_allclose(fig6[f"{state}_error"], fig5[hat] - fig5[state], atol=1e-15)


def test_reproduce_planning_csvs(reproduced):
    directory = reproduced[0]
    _, fig2 = read_csv(directory / "figure2.csv")
    _, fig3 = read_csv(directory / "figure3.csv")
    nominal = NominalTrajectory()
    table = nominal.table(fig2["t"])
    np.testing.assert_allclose(fig2["r_ref"], table["r_ref"], rtol=1e-14)
    np.testing.assert_allclose(fig3["theta_ref"], table["theta_ref"], rtol=1e-14, atol=1e-17)
    np.testing.assert_allclose(fig3["centripetal_force"], table["centripetal_force"], rtol=1e-13)
    np.testing.assert_array_equal(fig2["theta_exact"], fig3["theta_exact"])
    # eq. (4) stays close to eq. (6) for this slow maneuver (Figure 3)
    assert np.max(np.abs(fig3["theta_exact"] - fig3["theta_ref"])) < 0.01


def test_reproduce_summary(reproduced):
    directory = reproduced[0]
    summary = json.loads((directory / "summary.json").read_text())
    assert set(summary) == {
        "scenario",
        "planning",
        "state_feedback",
        "output_feedback",
        "silverman_meadows",
        "files",
    }
    scenario = summary["scenario"]
    assert scenario["plant"] == {
        "m": 0.11, "R": 0.015, "J": 0.01, "J_B": 1e-05, "g": 9.81, "beam_length": 1.0
    }  # fmt: skip
    assert scenario["maneuver"] == {"r_init": 0.8, "r_final": 0.3, "t_i": 2.0, "t_f": 5.5}
    assert scenario["t_end"] == 8.0 and scenario["design"] == "paper"
    assert scenario["poles"] == [-2.0] * 4 and scenario["observer_poles"] == [-5.0] * 4
    assert scenario["state_feedback"]["x0"] == pytest.approx(list(DEFAULT_X0), abs=1e-15)
    assert scenario["output_feedback"]["x0"] == pytest.approx(list(DEFAULT_OUTPUT_X0), abs=1e-15)
    assert scenario["state_feedback"]["dx0"] == list(DEFAULT_DX0)
    assert scenario["output_feedback"]["dx0"] == list(DEFAULT_OUTPUT_DX0)
    assert scenario["output_feedback"]["dxhat0"] == [0.0] * 4
    assert scenario["output_feedback"]["xhat0"] == [0.8, 0.0, 0.0, 0.0]
    assert summary["files"] == REPRODUCE_FILES

    _, fig4 = read_csv(directory / "figure4.csv")
    _, fig5 = read_csv(directory / "figure5.csv")
    assert set(summary["state_feedback"]) == JSON_KEYS
    assert set(summary["output_feedback"]) == JSON_KEYS | {"estimation_error_final"}
    assert_json_matches_csv(summary["state_feedback"], fig4)
    assert_json_matches_csv(summary["output_feedback"], fig5)
    assert summary["state_feedback"]["converged"] and summary["output_feedback"]["converged"]

    _, fig3 = read_csv(directory / "figure3.csv")
    planning = summary["planning"]
    from bbtool.studies.tables import plan_table

    plan = plan_table(samples=11, exact=True)  # over the whole horizon, as in plan
    assert planning["theta_exact_max_abs_diff"] == pytest.approx(
        plan.summary["theta_exact_max_abs_diff"], rel=1e-12
    )
    assert planning["theta_exact_max_abs_diff"] >= np.max(
        np.abs(fig3["theta_exact"] - fig3["theta_ref"])
    )
    assert planning["theta_ref_max_abs"] == pytest.approx(0.0646, abs=5e-4)  # NOTES.md

    _, rank = read_csv(directory / "rank.csv")
    sm = summary["silverman_meadows"]
    assert sm["controllable"] is True and sm["observable"] is True
    assert sm["ctrb_rank_min"] == rank["ctrb_rank"].min() == 4
    assert sm["obsv_rank_min"] == rank["obsv_rank"].min() == 4
    assert sm["ctrb_det_min_abs"] == pytest.approx(np.min(np.abs(rank["ctrb_det"])), rel=1e-12)
    assert sm["obsv_det_min_abs"] == pytest.approx(np.min(np.abs(rank["obsv_det"])), rel=1e-12)


def test_reproduce_into_a_file_is_refused(tmp_path, capsys):
    target = tmp_path / "figures"
    target.write_text("keep")
    assert_one_line_error(*run(capsys, "reproduce", "--out", target), "not a directory")
    assert target.read_text() == "keep"


def test_reproduce_exits_1_when_a_loop_does_not_converge(tmp_path, capsys):
    target = tmp_path / "short"
    code, out, err = run(capsys, "reproduce", "--out", target, "--t-end", 3, "--samples", 31)
    assert code == 1
    lines = err.splitlines()
    assert len(lines) == 2 and "Traceback" not in err
    assert lines[0].startswith("bbtool: Figure 4 simulation did not converge")
    assert lines[1].startswith("bbtool: Figure 5 simulation did not converge")
    assert sorted(os.listdir(target)) == sorted(REPRODUCE_FILES)  # written all the same
    summary = json.loads((target / "summary.json").read_text())
    assert summary["state_feedback"]["converged"] is False


# -- the analysis figures of rank and gains --------------------------------------------------
@pytest.mark.parametrize("command, figure", [("rank", "figure_rank"), ("gains", "figure_gains")])
def test_rank_and_gains_plots_use_loop_figures(tmp_path, capsys, monkeypatch, command, figure):
    calls = []
    original = getattr(loop_figures, figure)

    def spy(*args, **kwargs):
        calls.append(kwargs)
        return original(*args, **kwargs)

    monkeypatch.setattr(loop_figures, figure, spy)
    png = tmp_path / "f.png"
    code, _, err = run(capsys, command, "--samples", 41, "--t-f", 6, "--plot", png, "--json")
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (kwargs,) = calls
    assert kwargs["maneuver"].t_f == 6.0
