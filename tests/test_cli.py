"""The command line (bbtool.cli) and its atomic output files (bbtool.files.io).

Most tests run ``main([...])`` in-process with capsys; one runs the installed command in a
subprocess.  CSV contents are checked against closed forms computed here from the
paper's eq. (5)-(7), not against bbtool's own planner.
"""

import csv
import errno
import json
import math
import os
import shutil
import stat
import subprocess
import sys
import types
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import bbtool.files.io as bbio  # noqa: E402
from bbtool.base.errors import BBToolError, InfeasibleManeuverError, OutputError  # noqa: E402
from bbtool.cli import build_parser, main  # noqa: E402

PLAN_COLUMNS = [
    "t",
    "r_ref",
    "r_ref_dot",
    "r_ref_ddot",
    "theta_ref",
    "theta_ref_dot",
    "theta_ref_ddot",
    "tau_ref",
    "centripetal_force",
]
PLAN_JSON_KEYS = {"theta_ref_max_abs", "tau_ref_min", "tau_ref_max", "centripetal_force_max"}
#: What plan --exact adds for any reference: the exact nominal of eq. (2).
EXACT_NOMINAL_COLUMNS = ["theta_exact_nominal", "theta_dot_exact_nominal", "tau_exact_nominal"]
EXACT_NOMINAL_KEYS = {"exact_nominal_theta_max_abs_diff", "exact_nominal_tau_min",
                      "exact_nominal_tau_max", "exact_nominal_residual_max"}
COMMON_FLAGS = [
    "--m",
    "--R",
    "--J",
    "--JB",
    "--g",
    "--beam-length",
    "--r-init",
    "--r-final",
    "--t-i",
    "--t-f",
    "--t-end",
    "--config",
]

# Paper values, section 3.1.
M, RADIUS, J, JB, G = 0.11, 0.015, 1e-2, 1e-5, 9.81
R_INIT, R_FINAL, T_I, T_F = 0.8, 0.3, 2.0, 5.5
GAMMAS = (252, 1050, 1800, 1575, 700, 126)


# -- helpers ---------------------------------------------------------------------------------
def run(capsys, *argv):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def read_csv(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    header = rows[0]
    data = np.array([[float(x) for x in row] for row in rows[1:]])
    return header, {name: data[:, i] for i, name in enumerate(header)}


def listing(directory):
    return sorted(os.listdir(directory))


def assert_one_line_error(code, out, err, *fragments):
    assert code == 2
    assert out == ""
    assert err.startswith("bbtool: error: "), err
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert "Traceback" not in err and "usage:" not in err
    for fragment in fragments:
        assert fragment in err, err


def closed_form(t, r_init=R_INIT, r_final=R_FINAL, t_i=T_I, t_f=T_F):
    """r*, r*', r*'', r*''', r*'''' of eq. (5) from psi(s) = s^5 sum (-1)^j gamma_j s^j."""
    psi = np.zeros(11)  # ascending powers of s
    for j, gamma in enumerate(GAMMAS):
        psi[5 + j] = (-1) ** j * gamma
    T = t_f - t_i
    s = np.clip((np.asarray(t) - t_i) / T, 0.0, 1.0)
    inside = (np.asarray(t) >= t_i) & (np.asarray(t) <= t_f)
    out, coeffs = [], psi[::-1]  # np.polyval wants descending powers
    for k in range(5):
        value = (r_final - r_init) * np.polyval(coeffs, s) / T**k
        out.append(r_init + value if k == 0 else np.where(inside, value, 0.0))
        coeffs = np.polyder(coeffs)
    return out


# -- plan: contents --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper_plan(tmp_path_factory):
    """`bbtool plan --out F.csv --json` with the defaults: (header, columns, json summary)."""
    path = tmp_path_factory.mktemp("plan") / "plan.csv"
    code = main(["plan", "--out", str(path), "--json"])
    assert code == 0
    return path


def test_plan_csv_header_and_grid(paper_plan):
    header, table = read_csv(paper_plan)
    assert header == PLAN_COLUMNS
    assert len(table["t"]) == 801
    # Full precision: the grid round-trips bit for bit.
    assert np.array_equal(table["t"], np.linspace(0.0, 8.0, 801))
    text = paper_plan.read_text()
    assert text.endswith("\n") and "\r" not in text


def test_plan_r_ref_matches_closed_form(paper_plan):
    _, table = read_csv(paper_plan)
    r, r1, r2, _, _ = closed_form(table["t"])
    # the reference expands psi about s = 0 and carries ~5e-14 of rounding near t_f
    np.testing.assert_allclose(table["r_ref"], r, rtol=0, atol=1e-13)
    np.testing.assert_allclose(table["r_ref_dot"], r1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(table["r_ref_ddot"], r2, rtol=0, atol=1e-11)
    before, after = table["t"] < T_I, table["t"] > T_F
    assert np.all(table["r_ref"][before] == R_INIT)
    assert np.all(table["r_ref"][after] == R_FINAL)
    assert np.all(table["r_ref_dot"][before | after] == 0.0)


def test_plan_angle_and_torque_match_eq_6_and_7(paper_plan):
    _, table = read_csv(paper_plan)
    r, r1, r2, r3, r4 = closed_form(table["t"])
    k = (1.0 + JB / (M * RADIUS**2)) / G
    u, u1, u2 = k * r2, k * r3, k * r4
    theta = -np.arcsin(u)  # eq. (6)
    theta1 = -u1 / np.sqrt(1 - u**2)
    theta2 = -(u2 * (1 - u**2) + u * u1**2) / (1 - u**2) ** 1.5
    np.testing.assert_allclose(table["theta_ref"], theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(table["theta_ref_dot"], theta1, rtol=0, atol=1e-11)
    np.testing.assert_allclose(table["theta_ref_ddot"], theta2, rtol=0, atol=1e-10)
    tau = M * G * r * np.cos(theta) + 2 * M * r * r1 * theta1 + (M * r**2 + J + JB) * theta2
    np.testing.assert_allclose(table["tau_ref"], tau, rtol=0, atol=1e-11)  # eq. (7)
    np.testing.assert_allclose(table["centripetal_force"], M * np.abs(r) * theta1**2, atol=1e-14)
    # Sanity figures of the reading notes.
    assert np.max(np.abs(table["theta_ref"])) == pytest.approx(0.0646, abs=5e-4)
    assert 0.320 < table["tau_ref"].min() < 0.322 and 0.891 < table["tau_ref"].max() < 0.893


def test_plan_json_equals_csv_columns(tmp_path, capsys):
    out = tmp_path / "p.csv"
    code, stdout, err = run(capsys, "plan", "--out", out, "--json", "--samples", 301)
    assert code == 0 and err == ""
    summary = json.loads(stdout)  # stdout holds nothing but the JSON object
    assert set(summary) == PLAN_JSON_KEYS
    _, table = read_csv(out)
    assert len(table["t"]) == 301
    # extrema of the trajectory: at least as far out as every sample, and barely farther
    tiny = 1e-15
    assert np.max(np.abs(table["theta_ref"])) <= summary["theta_ref_max_abs"] + tiny
    assert summary["tau_ref_min"] <= np.min(table["tau_ref"]) + tiny
    assert summary["tau_ref_max"] >= np.max(table["tau_ref"]) - tiny
    assert summary["centripetal_force_max"] >= np.max(table["centripetal_force"]) - tiny
    assert summary["theta_ref_max_abs"] == pytest.approx(np.max(np.abs(table["theta_ref"])), 1e-3)
    assert all(type(v) is float for v in summary.values())


def test_plan_json_only_writes_no_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, stdout, err = run(capsys, "plan", "--json", "--r-final", 0.5)
    assert code == 0 and err == ""
    summary = json.loads(stdout)
    k = (1.0 + JB / (M * RADIUS**2)) / G
    t = np.linspace(0, 8, 800001)  # 10 us apart: the extremum of the trajectory
    theta = -np.arcsin(k * closed_form(t, r_final=0.5)[2])
    assert summary["theta_ref_max_abs"] == pytest.approx(np.max(np.abs(theta)), rel=1e-9)
    assert listing(tmp_path) == []


def test_plan_without_outputs_prints_a_summary(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, stdout, err = run(capsys, "plan")
    assert code == 0 and err == ""
    assert "max |theta_ref|" in stdout and "0.0646" in stdout
    assert "801 samples on [0, 8] s" in stdout
    with pytest.raises(json.JSONDecodeError):
        json.loads(stdout)
    assert listing(tmp_path) == []


def test_plan_out_prints_the_summary_and_quiet_silences_it(tmp_path, capsys):
    # --out writes the table and still prints the summary; --quiet alone silences it
    code, plain, err = run(capsys, "plan")
    assert code == 0 and err == ""
    code, stdout, err = run(capsys, "plan", "--out", tmp_path / "a.csv")
    assert (code, stdout, err) == (0, plain, "")
    assert (tmp_path / "a.csv").exists()
    code, stdout, err = run(capsys, "plan", "--out", tmp_path / "b.csv", "--quiet")
    assert (code, stdout, err) == (0, "", "")
    assert (tmp_path / "b.csv").exists()


def test_samples_and_t_end(tmp_path, capsys):
    out = tmp_path / "a.csv"
    assert run(capsys, "plan", "--samples", 5, "--t-end", 10, "--out", out)[0] == 0
    _, table = read_csv(out)
    assert table["t"].tolist() == [0.0, 2.5, 5.0, 7.5, 10.0]
    assert run(capsys, "plan", "--samples", 2, "--out", out)[0] == 0
    assert read_csv(out)[1]["t"].tolist() == [0.0, 8.0]


def test_output_is_deterministic(tmp_path, capsys):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert run(capsys, "plan", "--out", a)[0] == 0
    assert run(capsys, "plan", "--out", b)[0] == 0
    assert a.read_bytes() == b.read_bytes()


def test_negative_numbers_are_option_values(tmp_path, capsys):
    out = tmp_path / "a.csv"
    code, _, err = run(
        capsys, "plan", "--r-init", "-1e-3", "--r-final", "-0.5", "--samples", 3, "--out", out
    )
    assert code == 0, err
    _, table = read_csv(out)
    assert table["r_ref"][0] == -1e-3 and table["r_ref"][-1] == -0.5
    assert run(capsys, "plan", "--t-i=-1", "--t-f", "3", "--out", out)[0] == 0
    assert read_csv(out)[1]["r_ref"][0] == pytest.approx(closed_form(0.0, t_i=-1, t_f=3)[0])


# -- plan --exact and --plot, against stand-ins and the real modules -----------------------
@pytest.fixture
def fake_exact(monkeypatch):
    calls = []

    def exact_angle(plant, maneuver, t):
        calls.append((plant, maneuver, np.array(t)))
        return 0.01 * np.sin(np.asarray(t))

    module = types.ModuleType("bbtool.paper.exact")
    module.exact_angle = exact_angle
    monkeypatch.setitem(sys.modules, "bbtool.paper.exact", module)
    return calls


def test_exact_column_and_json_key(tmp_path, capsys, fake_exact):
    out = tmp_path / "a.csv"
    code, stdout, err = run(
        capsys, "plan", "--exact", "--out", out, "--json", "--m", 0.2, "--samples", 41
    )
    assert code == 0, err
    header, table = read_csv(out)
    assert header == PLAN_COLUMNS + ["theta_exact"] + EXACT_NOMINAL_COLUMNS
    np.testing.assert_array_equal(table["theta_exact"], 0.01 * np.sin(table["t"]))
    summary = json.loads(stdout)
    assert set(summary) == PLAN_JSON_KEYS | {"theta_exact_max_abs_diff"} | EXACT_NOMINAL_KEYS
    ((plant, maneuver, t),) = fake_exact  # eq. (4) solved once: samples and window grid
    assert plant.m == 0.2 and maneuver.r_init == R_INIT
    assert np.all(np.isin(np.linspace(0, 8, 41), t))
    assert t.min() == 0 and t.max() == 8 and np.count_nonzero((t >= T_I) & (t <= T_F)) > 4000
    on_samples = np.max(np.abs(table["theta_exact"] - table["theta_ref"]))
    assert on_samples <= summary["theta_exact_max_abs_diff"] <= on_samples + 1e-12 + 0.01


def test_exact_infeasible_is_a_one_line_error(capsys, monkeypatch):
    def exact_angle(plant, maneuver, t):
        raise InfeasibleManeuverError("r* reaches 0 at t = 3 s")

    module = types.ModuleType("bbtool.paper.exact")
    module.exact_angle = exact_angle
    monkeypatch.setitem(sys.modules, "bbtool.paper.exact", module)
    assert_one_line_error(*run(capsys, "plan", "--exact"), "r* reaches 0")


def test_exact_nan_is_refused_not_written(tmp_path, capsys, monkeypatch):
    module = types.ModuleType("bbtool.paper.exact")
    module.exact_angle = lambda plant, maneuver, t: np.where(np.asarray(t) > 4, np.nan, 0.0)
    monkeypatch.setitem(sys.modules, "bbtool.paper.exact", module)
    out = tmp_path / "a.csv"
    assert_one_line_error(
        *run(capsys, "plan", "--exact", "--out", out), "theta_exact", "not finite"
    )
    assert listing(tmp_path) == []


@pytest.fixture
def fake_figures(monkeypatch):
    calls = []

    def figure_3(table, maneuver=None):
        calls.append((table, maneuver))
        fig = Figure()
        fig.add_subplot().plot(table["t"], table["theta_exact"])
        return fig

    module = types.ModuleType("bbtool.plots.planning")
    module.figure_3 = figure_3
    monkeypatch.setitem(sys.modules, "bbtool.plots.planning", module)
    return calls


def test_plot_saves_figure_3(tmp_path, capsys, fake_figures):
    png = tmp_path / "fig3.png"
    code, stdout, err = run(
        capsys, "plan", "--plot", png, "--t-end", 9, "--samples", 19, "--json"
    )
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ((table, maneuver),) = fake_figures
    assert maneuver.t_f == T_F
    # the figure gets the same samples as the CSV would, plus the exact angle of eq. (4)
    np.testing.assert_array_equal(table["t"], np.linspace(0.0, 9.0, 19))
    assert table["theta_exact"].shape == (19,) and np.all(table["theta_exact"][:5] == 0.0)
    assert listing(tmp_path) == ["fig3.png"]


def test_plot_format_follows_the_extension(tmp_path, capsys, fake_figures):
    assert run(capsys, "plan", "--plot", tmp_path / "f.pdf", "--json")[0] == 0
    assert (tmp_path / "f.pdf").read_bytes()[:5] == b"%PDF-"
    assert_one_line_error(
        *run(capsys, "plan", "--plot", tmp_path / "f.xyz"),
        "unsupported figure format '.xyz'",
        "png",
    )


def test_failing_figure_save_keeps_existing_files(tmp_path, capsys, monkeypatch):
    """A savefig that dies half way: old files byte-identical, no temporary files left."""

    class BrokenFigure(Figure):
        def savefig(self, fname, **kwargs):
            fname.write(b"\x89PNG half a picture")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    module = types.ModuleType("bbtool.plots.planning")
    module.figure_3 = lambda table, maneuver=None: BrokenFigure()
    monkeypatch.setitem(sys.modules, "bbtool.plots.planning", module)
    png, out = tmp_path / "fig.png", tmp_path / "plan.csv"
    png.write_bytes(b"old picture")
    out.write_bytes(b"old,table\n")
    code, stdout, err = run(capsys, "plan", "--plot", png, "--out", out)
    assert_one_line_error(code, stdout, err, f"cannot write '{png}'", "no space left on device")
    assert png.read_bytes() == b"old picture"
    assert out.read_bytes() == b"old,table\n"  # nothing is written once an output failed
    assert listing(tmp_path) == ["fig.png", "plan.csv"]


def test_interrupt_while_saving_keeps_existing_file(tmp_path, capsys, monkeypatch):
    class InterruptedFigure(Figure):
        def savefig(self, fname, **kwargs):
            fname.write(b"partial")
            raise KeyboardInterrupt

    module = types.ModuleType("bbtool.plots.planning")
    module.figure_3 = lambda table, maneuver=None: InterruptedFigure()
    monkeypatch.setitem(sys.modules, "bbtool.plots.planning", module)
    png = tmp_path / "fig.png"
    png.write_bytes(b"old picture")
    code, _, err = run(capsys, "plan", "--plot", png)
    assert code == 130 and "Traceback" not in err
    assert png.read_bytes() == b"old picture"
    assert listing(tmp_path) == ["fig.png"]


def test_keyboard_interrupt_exits_130(capsys, monkeypatch):
    import bbtool.paper.planning

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(bbtool.paper.planning, "NominalTrajectory", interrupted)
    assert run(capsys, "plan")[0] == 130


def test_real_exact_planner(tmp_path, capsys):
    out = tmp_path / "a.csv"
    code, stdout, err = run(capsys, "plan", "--exact", "--out", out, "--json")
    assert code == 0, err
    _, table = read_csv(out)
    summary = json.loads(stdout)
    diff = np.abs(table["theta_exact"] - table["theta_ref"])
    assert summary["theta_exact_max_abs_diff"] >= np.max(diff)
    # Figure 3: for this slow maneuver the approximation (6) is "rather good".
    assert summary["theta_exact_max_abs_diff"] < 0.1 * summary["theta_ref_max_abs"]
    assert np.all(table["theta_exact"][table["t"] < T_I] == 0.0)


def test_real_exact_planner_refuses_the_origin(capsys):
    assert_one_line_error(*run(capsys, "plan", "--exact", "--r-final", "-0.3"))


def test_real_figure_3(tmp_path, capsys):
    png = tmp_path / "fig3.png"
    code, _, err = run(capsys, "plan", "--plot", png, "--json")
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert listing(tmp_path) == ["fig3.png"]


# -- errors ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["plan", "--samples", "1"], ["argument --samples: must be an integer >= 2, got '1'"]),
        (["plan", "--samples", "0"], ["must be an integer >= 2"]),
        (["plan", "--samples", "2.5"], ["argument --samples: must be an integer >= 2, got '2.5'"]),
        (["plan", "--samples", "many"], ["must be an integer >= 2"]),
        (["plan", "--t-f", "1"], ["t_f must be greater than t_i = 2 s, got t_f = 1 s"]),
        (["plan", "--t-f", "2"], ["t_f must be greater than t_i"]),
        (["plan", "--m", "0"], ["m must be a positive finite number, got 0.0"]),
        (["plan", "--m", "-1"], ["m must be a positive finite number"]),
        (["plan", "--JB", "-1e-5"], ["--JB must be a positive finite number"]),
        (["plan", "--g", "0"], ["g must be a positive finite number"]),
        (["plan", "--t-end", "nan"], ["argument --t-end: must be a finite number, got 'nan'"]),
        (["plan", "--r-init", "inf"], ["argument --r-init: must be a finite number, got 'inf'"]),
        (["plan", "--R", "-inf"], ["argument --R: must be a finite number, got '-inf'"]),
        (["plan", "--m", "NaN"], ["argument --m: must be a finite number"]),
        (["plan", "--m", "heavy"], ["argument --m: expected a number, got 'heavy'"]),
        (["plan", "--m"], ["argument --m: expected one argument"]),
        (["plan", "--t-end", "1"], ["t_end must be after t_i = 2 s", "got t_end = 1 s"]),
        (["plan", "--t-end", "2"], ["t_end must be after t_i"]),
        (["plan", "--t-i", "0", "--t-f", "0.5"], ["maneuver infeasible"]),
        (["plan", "--bogus"], ["unrecognized arguments: --bogus"]),
        (["plan", "--samp", "5"], ["unrecognized arguments: --samp 5"]),  # no abbreviations
        ([], ["no command given; choose one of plan"]),
        (["frobnicate"], ["invalid choice: 'frobnicate'"]),
        (["--m", "0.2", "plan"], ["--m goes after the command, e.g. 'bbtool plan --m ...'"]),
    ],
)
def test_errors_are_one_line(capsys, argv, fragments):
    assert_one_line_error(*run(capsys, *argv), *fragments)


def test_output_path_errors(tmp_path, capsys):
    missing = tmp_path / "no" / "such" / "dir.csv"
    assert_one_line_error(
        *run(capsys, "plan", "--out", missing), f"cannot write '{missing}'", "does not exist"
    )
    assert_one_line_error(
        *run(capsys, "plan", "--out", tmp_path), f"cannot write '{tmp_path}': it is a directory"
    )
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert_one_line_error(*run(capsys, "plan", "--out", afile / "x.csv"), "is not a directory")
    assert_one_line_error(
        *run(capsys, "plan", "--plot", tmp_path / "nodir" / "f.png"), "does not exist"
    )
    assert listing(tmp_path) == ["afile"]


def test_output_paths_are_checked_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "a.csv"
    out.write_bytes(b"old")
    assert_one_line_error(
        *run(capsys, "plan", "--out", out, "--plot", tmp_path / "x" / "f.png"), "does not exist"
    )
    assert out.read_bytes() == b"old"


def test_help_exits_0(capsys):
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "plan" in out
    code, out, _ = run(capsys, "plan", "--help")
    assert code == 0
    for flag in COMMON_FLAGS + ["--exact", "--samples", "--out", "--json", "--plot"]:
        assert flag in out
    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.startswith("bbtool ")


def test_common_flags_are_the_config_keys():
    from bbtool.files.config import OPTION_KEYS

    flags = [flag[2:].replace("-", "_") for flag in COMMON_FLAGS if flag != "--config"]
    assert flags == list(OPTION_KEYS)


def test_every_subcommand_takes_the_common_options():
    parser = build_parser()
    (subparsers,) = [a for a in parser._actions if a.dest == "command"]
    assert "plan" in subparsers.choices
    for name, sub in subparsers.choices.items():
        flags = {flag for action in sub._actions for flag in action.option_strings}
        missing = set(COMMON_FLAGS) - flags
        assert not missing, f"bbtool {name} lacks {sorted(missing)}"


def test_console_script_error_in_a_subprocess(tmp_path):
    """The real entry points: status 2, exactly one stderr line, no traceback.

    ``python -m bbtool`` runs this source tree; the ``bbtool`` console script, when it is
    installed, runs the installed package.
    """
    repo = str(Path(__file__).resolve().parent.parent)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([repo, os.environ.get("PYTHONPATH", "")]))
    commands = [[sys.executable, "-m", "bbtool"]]
    script = shutil.which("bbtool", path=os.path.dirname(sys.executable)) or shutil.which("bbtool")
    if script:
        commands.append([script])
    cases = [
        (["plan", "--samples", "1"], "argument --samples: must be an integer >= 2, got '1'"),
        (["plan", "--t-f", "1"], "Maneuver.t_f must be greater than t_i = 2 s, got t_f = 1 s"),
    ]
    for command in commands:
        for argv, message in cases:
            proc = subprocess.run(
                command + argv, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120
            )
            assert proc.returncode == 2, (command, proc.stderr)
            assert proc.stdout == ""
            assert proc.stderr == f"bbtool: error: {message}\n"
            assert "Traceback" not in proc.stderr


# -- bbtool.files.io -------------------------------------------------------------------------------
def test_csv_puts_t_first_and_keeps_integers(tmp_path):
    path = tmp_path / "t.csv"
    bbio.write_csv(path, {"rank": np.array([4, 3]), "t": [0.0, 0.5], "ok": np.array([True, False])})
    assert path.read_text() == "t,rank,ok\n0.0,4,1\n0.5,3,0\n"


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=30))
def test_csv_round_trips_every_float(values):
    text = bbio.format_csv({"t": np.arange(len(values), dtype=float), "x": np.array(values)})
    lines = text.splitlines()
    assert lines[0] == "t,x" and len(lines) == len(values) + 1
    back = [float(line.split(",")[1]) for line in lines[1:]]
    for a, b in zip(values, back, strict=True):
        assert (math.isnan(a) and math.isnan(b)) or (
            a == b and math.copysign(1, a) == math.copysign(1, b)
        )


def test_csv_rejects_malformed_tables(tmp_path):
    with pytest.raises(ValueError, match="needs a 't' column"):
        bbio.write_csv(tmp_path / "a.csv", {"x": [1.0]})
    with pytest.raises(ValueError, match="has 1 rows"):
        bbio.write_csv(tmp_path / "a.csv", {"t": [0.0, 1.0], "x": [1.0]})
    with pytest.raises(ValueError, match="one-dimensional"):
        bbio.write_csv(tmp_path / "a.csv", {"t": [[0.0]]})
    with pytest.raises(ValueError, match="invalid CSV column name"):
        bbio.write_csv(tmp_path / "a.csv", {"t": [0.0], "a,b": [1.0]})
    assert listing(tmp_path) == []


def test_failure_after_writing_keeps_old_file(tmp_path, monkeypatch):
    """Disk full at the final flush: the old file stays byte-identical, no temp file left."""
    path = tmp_path / "a.csv"
    path.write_bytes(b"precious\n")

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(bbio.os, "fsync", full)
    with pytest.raises(OutputError, match=r"cannot write '.*a\.csv': no space left on device"):
        bbio.write_csv(path, {"t": np.linspace(0, 1, 1000)})
    with pytest.raises(OutputError, match="no space left"):
        bbio.write_json(path, {"a": 1})
    assert path.read_bytes() == b"precious\n"
    assert listing(tmp_path) == ["a.csv"]


def test_failing_replace_keeps_old_file(tmp_path, monkeypatch):
    path = tmp_path / "a.json"
    path.write_bytes(b"{}")

    def refuse(src, dst):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))

    monkeypatch.setattr(bbio.os, "replace", refuse)
    with pytest.raises(OutputError, match="permission denied"):
        bbio.write_json(path, {"a": 1})
    assert path.read_bytes() == b"{}"
    assert listing(tmp_path) == ["a.json"]


def test_unwritable_directory(tmp_path, monkeypatch):
    def denied(*args, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))

    monkeypatch.setattr(bbio.os, "open", denied)  # works even when the tests run as root
    with pytest.raises(OutputError, match=r"cannot write '.*x\.csv': permission denied"):
        bbio.write_csv(tmp_path / "x.csv", {"t": [0.0]})


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="needs POSIX permissions that bind the user (not root)")
def test_unwritable_directory_for_real(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        assert_one_line_error(*run(capsys, "plan", "--out", locked / "a.csv"), "permission denied")
    finally:
        locked.chmod(0o755)


@pytest.mark.skipif(os.name != "posix", reason="needs POSIX file modes")
def test_permissions_new_and_replaced_files(tmp_path):
    umask = os.umask(0o022)
    try:
        fresh = tmp_path / "fresh.csv"
        bbio.write_csv(fresh, {"t": [0.0]})
        assert stat.S_IMODE(fresh.stat().st_mode) == 0o644  # like open(), not mkstemp's 0600
        fresh.chmod(0o640)
        bbio.write_csv(fresh, {"t": [1.0]})
        assert stat.S_IMODE(fresh.stat().st_mode) == 0o640
        assert fresh.read_text() == "t\n1.0\n"
    finally:
        os.umask(umask)


@pytest.mark.skipif(not hasattr(os, "symlink"), reason="needs os.symlink on this platform")
def test_writing_through_a_symlink_is_refused(tmp_path):
    """A link is never written through (nor its target replaced); the message names both."""
    target = tmp_path / "real.csv"
    target.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    with pytest.raises(OutputError, match=r"'.*link\.csv': it is a symbolic link to '.*real\.csv'"):
        bbio.write_csv(link, {"t": [2.0]})
    assert link.is_symlink() and target.read_text() == "old\n"
    dangling = tmp_path / "dangling.csv"
    dangling.symlink_to(tmp_path / "missing" / "x.csv")
    with pytest.raises(OutputError, match=r"in directory '.*missing', which does not exist"):
        bbio.write_csv(dangling, {"t": [2.0]})
    assert not (tmp_path / "missing").exists()
    # a link to a special file (like /dev/stdout -> /proc/self/fd/1) is written through
    null = tmp_path / "null"
    null.symlink_to(os.devnull)
    bbio.write_csv(null, {"t": [2.0]})
    assert sorted(listing(tmp_path)) == ["dangling.csv", "link.csv", "null", "real.csv"]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo on this platform")
def test_special_files_are_written_through_not_replaced(tmp_path):
    """A named pipe (like /dev/stdout or /dev/null) is written to, not replaced by a file."""
    import threading

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    received = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_bytes()))
    reader.start()
    bbio.write_csv(fifo, {"t": [0.0, 0.5]})
    reader.join(timeout=10)
    assert received == [b"t\n0.0\n0.5\n"]
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    assert listing(tmp_path) == ["pipe"]


def test_json_converts_numpy_and_refuses_nan(tmp_path):
    path = tmp_path / "s.json"
    obj = {
        "a": np.float64(0.5),
        "b": np.int64(3),
        "c": np.bool_(True),
        "d": np.array([1.0, 2.0]),
        "e": (np.float32(0.25), None, "x"),
    }
    bbio.write_json(path, obj)
    assert json.loads(path.read_text()) == {
        "a": 0.5,
        "b": 3,
        "c": True,
        "d": [1.0, 2.0],
        "e": [0.25, None, "x"],
    }
    with pytest.raises(OutputError, match=r"'x'\[1\].*nan is not a finite number"):
        bbio.write_json(path, {"x": np.array([0.0, np.nan])})
    with pytest.raises(TypeError, match="cannot encode"):
        bbio.to_json({"z": 1j})
    assert json.loads(path.read_text())["b"] == 3  # the failed writes changed nothing
    assert listing(tmp_path) == ["s.json"]


def test_output_error_is_a_bbtool_value_error():
    assert issubclass(OutputError, BBToolError) and issubclass(OutputError, ValueError)
    with pytest.raises(OutputError, match="empty"):
        bbio.write_csv("", {"t": [0.0]})
    with pytest.raises(OutputError, match="path separator"):
        bbio.write_csv("somewhere" + os.sep, {"t": [0.0]})


def test_save_figure_png_and_failure(tmp_path):
    fig = Figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    path = tmp_path / "f.png"
    bbio.save_figure(path, fig)
    first = path.read_bytes()
    assert first[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(OutputError, match="unsupported figure format"):
        bbio.save_figure(tmp_path / "f.doc", fig)

    class Exploding(Figure):
        def savefig(self, fname, **kwargs):
            fname.write(b"junk")
            raise RuntimeError("renderer crashed")

    with pytest.raises(RuntimeError, match="renderer crashed"):
        bbio.save_figure(path, Exploding())
    assert path.read_bytes() == first
    assert listing(tmp_path) == ["f.png"]
