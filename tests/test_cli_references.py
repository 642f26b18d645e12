"""The reference options of every planning subcommand (--reference and friends)."""

from __future__ import annotations

import csv
import json
import math

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bbtool.cli import build_parser, main  # noqa: E402

PLANNING = ("plan", "rank", "gains", "simulate", "reproduce", "sweep")
REFERENCE_FLAGS = {"--reference", "--smoothness", "--waypoints", "--amplitude", "--period",
                   "--reference-file", "--theta-max", "--theta-dot-max", "--tau-max"}
RHO = 1.0 + 1e-5 / (0.11 * 0.015**2)


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def read_csv(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    return {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}


def write_samples(path, t, r):
    path.write_text("t,r\n" + "".join(f"{a:.17g},{b:.17g}\n" for a, b in zip(t, r, strict=True)))
    return path


def test_every_planning_subcommand_takes_the_reference_options():
    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
    for name in PLANNING:
        flags = {f for a in sub.choices[name]._actions for f in a.option_strings}
        assert REFERENCE_FLAGS <= flags, name
        (tau,) = [a for a in sub.choices[name]._actions if "--tau-max" in a.option_strings]
        assert tau.dest == "tau_max"


def test_paper_waypoints_give_the_paper_plan(tmp_path, capsys):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert run(capsys, "plan", "--out", a)[0] == 0
    assert run(capsys, "plan", "--reference", "waypoints", "--waypoints", 2, 0.8, 5.5, 0.3,
               "--out", b)[0] == 0
    assert a.read_bytes() == b.read_bytes()


def test_harmonic_plan_is_the_sinusoid_after_t_f(tmp_path, capsys):
    out = tmp_path / "h.csv"
    code, _, err = run(capsys, "plan", "--reference", "harmonic", "--r-init", 0.5,
                       "--amplitude", 0.08, "--period", 2.5, "--t-end", 20, "--samples", 2001,
                       "--out", out)
    assert code == 0, err
    table = read_csv(out)
    after = table["t"] >= 5.5
    t = table["t"][after]
    omega = 2 * math.pi / 2.5
    np.testing.assert_allclose(table["r_ref"][after], 0.5 + 0.08 * np.sin(omega * (t - 2)),
                               atol=1e-14)
    expected_theta = -np.arcsin(-RHO * 0.08 * omega**2 * np.sin(omega * (t - 2)) / 9.81)
    np.testing.assert_allclose(table["theta_ref"][after], expected_theta, atol=1e-13)
    before = table["t"] < 2.0
    np.testing.assert_array_equal(table["r_ref"][before], 0.5)


def test_min_time_plan_reports_its_duration_and_limits(tmp_path, capsys):
    out = tmp_path / "o.csv"
    code, stdout, err = run(capsys, "plan", "--reference", "min-time", "--theta-max", 0.1,
                            "--tau-max", 1.0, "--json", "--out", out, "--samples", 4001)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["duration"] < 0.9 * summary["paper_duration"]
    assert summary["theta_ref_max_abs"] <= 0.1 * (1 + 1e-9)
    assert summary["tau_ref_max"] <= 1.0 * (1 + 1e-9)
    assert summary["limits_met"] and set(summary["active_limits"]) <= {"theta", "tau"}
    assert summary["solver"]["pieces"] >= 16 and summary["continuity"] == 4
    table = read_csv(out)
    moving = table["t"][np.abs(table["r_ref_dot"]) > 1e-9]
    assert moving.min() >= 2.0 and moving.max() <= 2.0 + summary["duration"]
    assert moving.max() > 2.0 + summary["duration"] - 0.01


def test_samples_plan_reports_the_fit_error(tmp_path, capsys):
    t = np.linspace(0.0, 8.0, 401)
    path = write_samples(tmp_path / "ref.csv", t, 0.5 + 0.1 * np.sin(t))
    out = tmp_path / "s.csv"
    code, stdout, err = run(capsys, "plan", "--reference", "samples", "--reference-file", path,
                            "--json", "--out", out)
    assert code == 0, err
    assert json.loads(stdout)["fit_error"] < 1e-6
    table = read_csv(out)
    np.testing.assert_allclose(table["r_ref"], 0.5 + 0.1 * np.sin(table["t"]), atol=1e-6)
    np.testing.assert_allclose(table["r_ref_ddot"], -0.1 * np.sin(table["t"]), atol=1e-3)


def test_rank_and_gains_along_a_harmonic(capsys):
    code, stdout, err = run(capsys, "rank", "--reference", "harmonic", "--r-init", 0.5,
                            "--t-end", 12, "--json")
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["controllable"] and summary["observable"]
    code, stdout, err = run(capsys, "gains", "--reference", "waypoints", "--waypoints",
                            1, 0.8, 4, 0.3, 7, 0.6, "--json")
    assert code == 0, err


@pytest.mark.parametrize(
    "argv, text",
    [
        (["--reference", "waypoints"], "needs --waypoints"),
        (["--reference", "waypoints", "--waypoints", 1, 0.8, 2], "pairs"),
        (["--reference", "waypoints", "--waypoints", 3, 0.8, 2, 0.3], "increase strictly"),
        (["--reference", "harmonic", "--amplitude", 1, "--period", 1], "amplitude must be below"),
        (["--reference", "samples"], "needs --reference-file"),
        (["--reference", "samples", "--reference-file", "missing.csv"], "cannot read"),
        (["--reference", "samples", "--reference-file", "rough.csv"], "too rough"),
        (["--reference", "samples", "--reference-file", "short.csv"], "covers [0, 5] s"),
        (["--reference", "optimal"], "'optimal' is now 'min-time'"),
        (["--reference", "min-time", "--theta-max", 0.1], "infimum 1.6933 s"),
        (["--reference", "min-time", "--theta-max", 2], "theta_max must be an angle"),
        (["--reference", "min-time", "--theta-max", 0.1, "--tau-max", 0.5], "no move satisfies"),
        (["--reference", "min-time", "--theta-max", 0.1, "--tau-max", 1.1, "--t-f", 4],
         "--t-f does not apply"),
        (["--objective", "min-effort"], "--objective applies to --reference min-time"),
        (["--amplitude", 0.1], "--amplitude applies to --reference harmonic"),
        (["--reference", "harmonic", "--theta-max", 0.1], "applies to --reference min-time"),
        (["--smoothness", 0], "integer from 1"),
        (["--period", 0], "positive"),
        (["--reference", "bogus"], "invalid choice"),
        (["--reference", "harmonic", "--exact", "--r-init", 0.5, "--amplitude", 0.01,
          "--period", 0.785], "no exact nominal"),
        (["--reference", "harmonic", "--exact", "--amplitude", 1, "--r-init", 0.5,
          "--beam-length", 5], "reach 0"),  # on a beam long enough for the swing
    ],
)
def test_bad_reference_options(tmp_path, capsys, monkeypatch, argv, text):
    monkeypatch.chdir(tmp_path)
    t = np.linspace(0.0, 10.0, 201)
    write_samples(tmp_path / "rough.csv", t, 0.5 + 0.05 * (np.arange(t.size) % 2))
    write_samples(tmp_path / "short.csv", t / 2, 0.5 + 0.01 * np.sin(t))
    out = tmp_path / "out.csv"
    code, stdout, err = run(capsys, "plan", *argv, "--out", out)
    assert code == 2 and stdout == ""
    assert err.count("\n") == 1 and err.startswith("bbtool: error: ") and text in err, err
    assert not out.exists()


def test_simulate_tracks_a_harmonic(capsys):
    code, stdout, err = run(capsys, "simulate", "--controller", "state", "--reference",
                            "harmonic", "--r-init", 0.5, "--x0", 0.52, 0, 0.01, 0,
                            "--t-end", 10, "--samples", 201, "--json")
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["converged"]


def test_reference_table_of_the_config_file(tmp_path, capsys):
    config = tmp_path / "c.toml"
    config.write_text('[reference]\nreference = "waypoints"\nwaypoints = [1, 0.8, 4, 0.3]\n')
    a, b, c = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    assert run(capsys, "plan", "--config", config, "--out", a)[0] == 0
    assert run(capsys, "plan", "--reference", "waypoints", "--waypoints", 1, 0.8, 4, 0.3,
               "--out", b)[0] == 0
    assert a.read_bytes() == b.read_bytes()
    # the command line wins over the file
    assert run(capsys, "plan", "--config", config, "--reference", "rest", "--out", c)[0] == 0
    assert run(capsys, "plan", "--out", b)[0] == 0 and c.read_bytes() == b.read_bytes()
    assert run(capsys, "plan", "--config", config, "--waypoints", 1, 0.8, 5, 0.3,
               "--out", c)[0] == 0
    assert read_csv(c)["r_ref"][-1] == 0.3 and not np.array_equal(read_csv(c)["r_ref"],
                                                                  read_csv(a)["r_ref"])
    config.write_text('[reference]\nsmoothness = "high"\n')
    code, _, err = run(capsys, "plan", "--config", config)
    assert code == 2 and "smoothness must be an integer >= 1" in err


@pytest.mark.parametrize("study", ["sweep", "atlas", "montecarlo", "compare"])
def test_every_study_takes_the_reference_options(capsys, study):
    argv = [study, "--controller", "state"]
    code, _, err = run(capsys, *argv, "--reference", "optimal")
    assert code == 2 and "'optimal' is now 'min-time'" in err
    code, _, err = run(capsys, *argv, "--reference", "samples")
    if study == "atlas":  # the atlas varies a rest-to-rest move: other references refused
        assert code == 2 and "--reference rest (with --smoothness) only" in err
    else:
        assert code == 2 and "needs --reference-file" in err
    code, _, err = run(capsys, *argv, "--smoothness", 2)
    assert code == 2 and "class C^4" in err and "only C^2" in err


def test_the_studies_follow_the_users_reference(tmp_path, capsys):
    config = tmp_path / "c.toml"
    config.write_text('[reference]\nreference = "harmonic"\n')
    # a harmonic too fast for eq. (6) is refused with the harmonic's own hint: the study
    # used the harmonic reference
    for argv in (["compare", "--reference", "harmonic"],
                 ["montecarlo", "--design", "lqr", "--config", config]):
        code, _, err = run(capsys, *argv, "--controller", "state", "--r-init", 0.5,
                           "--amplitude", 0.2, "--period", 0.5)
        assert code == 2 and "for a period of 0.5 s the amplitude must be below" in err
