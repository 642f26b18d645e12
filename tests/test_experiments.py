"""The experiments layer (bbtool.studies.tables): the same numbers as the command line, and
the right numbers.

* the CLI's ``--json`` equals the experiment's ``summary`` and its ``--out`` CSV equals the
  experiment's ``table``, value for value (plan, rank, gains, simulate, reproduce);
* the tables against independent computations: r*(t) and theta_a*(t) from the polynomial
  of eq. (5) written out here, the Silverman-Meadows determinants and the closed-loop
  characteristic polynomials at rest from the linearization at rest derived by hand from
  eq. (2), and the state-feedback run before t_i against a hand-written solve_ivp loop;
* figures, files (all or nothing), errors and reprs.
"""

import csv
import io
import json
import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import bbtool as bb  # noqa: E402
from bbtool.base.errors import OutputError, ParameterError  # noqa: E402
from bbtool.cli import REPRODUCE_FILES, main  # noqa: E402
from bbtool.studies.scenarios import Scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

M, R, JB, J, G = 0.11, 0.015, 1e-5, 1e-2, 9.81  # the paper's plant (section 3.1), g = 9.81
R_INIT, R_FINAL, T_I, T_F = 0.8, 0.3, 2.0, 5.5
GAMMA = (252, 1050, 1800, 1575, 700, 126)  # eq. (5)


def same(a, b, where="summary"):
    """Exact equality of JSON-like documents (numpy values allowed on the right)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), where
        for key in a:
            same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list):
        b = list(np.asarray(b).tolist()) if isinstance(b, np.ndarray) else list(b)
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            same(x, y, f"{where}[{i}]")
    elif isinstance(a, bool):
        assert isinstance(b, bool | np.bool_) and bool(b) is a, where
    elif a is None or isinstance(a, str):
        assert a == b, where
    else:
        assert float(a) == float(b), (where, a, b)


def cli_outputs(capsys, tmp_path, argv):
    """(JSON document, CSV header, CSV values) of one run of ``bbtool ARGV --json --out``."""
    path = tmp_path / "out.csv"
    assert main(argv + ["--json", "--out", str(path)]) in (0, 1)
    document = json.loads(capsys.readouterr().out)
    rows = list(csv.reader(io.StringIO(path.read_text())))
    return document, rows[0], np.array(rows[1:], dtype=float)


def assert_table_is_csv(table, header, values):
    assert header == list(table)
    for i, name in enumerate(header):
        np.testing.assert_array_equal(values[:, i], np.asarray(table[name], dtype=float), name)


# -- the same numbers as the command line ----------------------------------------------------
CASES = [
    (["plan", "--samples", "41", "--exact"], lambda: bb.plan_table(samples=41, exact=True)),
    (["plan", "--samples", "21", "--r-final", "0.5"],
     lambda: bb.plan_table(reference=bb.Maneuver(r_final=0.5), samples=21)),
    (["rank", "--samples", "51"], lambda: bb.rank_table(samples=51)),
    (["gains", "--samples", "31", "--poles", "-3", "-3", "-2+1j", "-2-1j"],
     lambda: bb.gains_table(poles=(-3, -3, -2 + 1j, -2 - 1j), samples=31)),
    (["simulate", "--controller", "output", "--samples", "61"],
     lambda: bb.simulate_table(Scenario("output", samples=61))),
]


@pytest.fixture(scope="module")
def experiments():
    return [make() for _, make in CASES]


@pytest.mark.parametrize("case", range(len(CASES)), ids=[" ".join(c[0]) for c in CASES])
def test_cli_json_is_the_summary_and_its_csv_the_table(case, experiments, capsys, tmp_path):
    argv, experiment = CASES[case][0], experiments[case]
    document, header, values = cli_outputs(capsys, tmp_path, argv)
    same(document, experiment.summary)
    assert_table_is_csv(experiment.table, header, values)


def test_cli_reproduce_writes_the_reproduction(capsys, tmp_path, monkeypatch):
    assert main(["reproduce", "--samples", "21", "--out", str(tmp_path / "cli")]) == 0
    capsys.readouterr()
    figures = bb.reproduce(Scenario("state", samples=21))
    same(json.loads((tmp_path / "cli" / "summary.json").read_text()), figures.summary)
    for stem, table in figures.tables().items():
        rows = list(csv.reader(io.StringIO((tmp_path / "cli" / f"{stem}.csv").read_text())))
        assert_table_is_csv(table, rows[0], np.array(rows[1:], dtype=float))
    # and to_files writes the same set of files, CSV and JSON byte for byte (the figures,
    # drawn by the CLI above, are replaced by blank ones to keep the test fast)
    names = figures.figure_names
    monkeypatch.setattr(type(figures), "_drawers", lambda self: dict.fromkeys(names, Figure))
    written = figures.to_files(tmp_path / "api")
    assert [Path(p).name for p in written] == list(REPRODUCE_FILES)
    for name in REPRODUCE_FILES:
        if not name.endswith(".png"):
            assert (tmp_path / "api" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes()
    assert figures.converged == (True, True)


# -- the right numbers -----------------------------------------------------------------------
def psi(s):
    """eq. (5) written out: psi(s) = s^5 (g1 - g2 s + g3 s^2 - g4 s^3 + g5 s^4 - g6 s^5)."""
    coefficients = [0.0] * 5 + [g * (-1) ** i for i, g in enumerate(GAMMA)]
    return np.polynomial.Polynomial(coefficients)


def test_plan_table_is_eq_5_and_eq_6(experiments):
    plan = experiments[0]
    t = plan.table["t"]
    np.testing.assert_array_equal(t, np.linspace(0.0, 8.0, 41))
    s = np.clip((t - T_I) / (T_F - T_I), 0.0, 1.0)
    r = R_INIT + (R_FINAL - R_INIT) * psi(s)(s)
    r_ddot = (R_FINAL - R_INIT) * psi(s).deriv(2)(s) / (T_F - T_I) ** 2
    r_ddot[(t <= T_I) | (t >= T_F)] = 0.0
    theta = -np.arcsin((1 + JB / (M * R**2)) * r_ddot / G)
    np.testing.assert_allclose(plan.table["r_ref"], r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plan.table["theta_ref"], theta, rtol=0, atol=1e-12)
    rest = (t < T_I) | (t > T_F)  # at rest tau* = m g r* (NOTES.md)
    np.testing.assert_allclose(plan.table["tau_ref"][rest], M * G * r[rest], rtol=1e-12)
    # the summary: extrema over the whole horizon (NOTES.md: 0.0646 rad, [0.321, 0.892] N m)
    assert abs(plan.summary["theta_ref_max_abs"] - 0.0646) < 5e-4
    assert plan.summary["theta_ref_max_abs"] >= np.max(np.abs(theta))
    assert abs(plan.summary["tau_ref_min"] - 0.321) < 1e-3
    assert abs(plan.summary["tau_ref_max"] - 0.892) < 1e-3
    difference = np.max(np.abs(plan.table["theta_exact"] - plan.table["theta_ref"]))
    assert plan.summary["theta_exact_max_abs_diff"] >= difference > 0


def test_exact_difference_is_over_the_whole_horizon():
    """11 samples miss the largest |theta* - theta_a*|; the summary does not: it matches
    the maximum over 200,001 points of [t_i, t_f], with theta_a* from eq. (6) by hand."""
    from bbtool.paper.exact import exact_angle

    plan = bb.plan_table(samples=11, exact=True)
    on_samples = np.max(np.abs(plan.table["theta_exact"] - plan.table["theta_ref"]))
    t = np.linspace(T_I, T_F, 200_001)
    s = (t - T_I) / (T_F - T_I)
    r_ddot = (R_FINAL - R_INIT) * psi(s).deriv(2)(s) / (T_F - T_I) ** 2
    theta_ref = -np.arcsin((1 + JB / (M * R**2)) * r_ddot / G)
    fine = np.max(np.abs(exact_angle(bb.PlantParameters(), bb.Maneuver(), t) - theta_ref))
    assert on_samples < 0.9 * fine
    assert plan.summary["theta_exact_max_abs_diff"] == pytest.approx(fine, rel=1e-6)


def linearization_at_rest(r0):
    """A, b, c of eq. (8) at rest at r0 (theta = 0, tau = m g r0), derived by hand from
    r'' = (m r theta'^2 - m g sin theta) / (m + J_B/R^2),
    theta'' = (tau - 2 m r r' theta' - m g r cos theta) / (m r^2 + J + J_B)."""
    inertia = M * r0**2 + J + JB
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1, 2] = -M * G / (M + JB / R**2)
    A[3, 0] = -M * G / inertia
    b = np.array([0.0, 0.0, 0.0, 1.0 / inertia])
    c = np.array([1.0, 0.0, 0.0, 0.0])
    return A, b, c


def test_rank_table_at_rest_is_the_kalman_rank_test(experiments):
    ranks = experiments[2]
    A, b, c = linearization_at_rest(R_INIT)
    ctrb = np.column_stack([np.linalg.matrix_power(A, i) @ b for i in range(4)])
    obsv = np.vstack([c @ np.linalg.matrix_power(A, i) for i in range(4)])
    assert abs(ranks.table["ctrb_det"][0]) == pytest.approx(abs(np.linalg.det(ctrb)), rel=1e-9)
    assert abs(ranks.table["obsv_det"][0]) == pytest.approx(abs(np.linalg.det(obsv)), rel=1e-9)
    assert ranks.table["ctrb_rank"].min() == ranks.table["obsv_rank"].min() == 4
    assert ranks.summary["controllable"] is True and ranks.summary["observable"] is True


def test_gains_at_rest_place_the_poles():
    gains = bb.gains_table(samples=9, observer_poles=(-5, -4, -3, -6))
    A, b, c = linearization_at_rest(R_INIT)
    k = np.array([gains.table[f"k{i}"][0] for i in range(1, 5)])
    h = np.array([gains.table[f"h{i}"][0] for i in range(1, 5)])
    np.testing.assert_allclose(np.poly(A - np.outer(b, k)), np.poly([-2] * 4), rtol=1e-9)
    np.testing.assert_allclose(np.poly(A - np.outer(h, c)), np.poly([-5, -4, -3, -6]),
                               rtol=1e-9)
    for name, (lo, hi) in gains.summary["ranges"].items():  # whole-horizon ranges
        assert lo <= gains.table[name].min() and gains.table[name].max() <= hi


def test_state_feedback_before_t_i_is_a_hand_written_loop():
    run = bb.simulate_table(Scenario("state", samples=801))
    k = np.array([bb.gains_table(samples=2).table[f"k{i}"][0] for i in range(1, 5)])
    x_star = np.array([R_INIT, 0.0, 0.0, 0.0])

    def rhs(t, x):  # eq. (2) with tau = tau* - k^T (x - x*), the nominal at rest
        r, r_dot, theta, theta_dot = x
        tau = M * G * R_INIT - k @ (x - x_star)
        r_ddot = (M * r * theta_dot**2 - M * G * math.sin(theta)) / (M + JB / R**2)
        theta_ddot = (tau - 2 * M * r * r_dot * theta_dot - M * G * r * math.cos(theta)) / (
            M * r**2 + J + JB
        )
        return [r_dot, r_ddot, theta_dot, theta_ddot]

    t = run.table["t"][run.table["t"] <= 1.5]
    x0 = [R_INIT + 0.1, 0.0, 0.1, 0.0]  # the default deviation of bbtool.studies.scenarios
    hand = solve_ivp(rhs, (0.0, 1.5), x0, t_eval=t, rtol=1e-10, atol=1e-12)
    for i, name in enumerate(("r", "r_dot", "theta", "theta_dot")):
        np.testing.assert_allclose(run.table[name][: t.size], hand.y[i], rtol=0, atol=2e-6)
    # the summary is the table's last row, and the run converged to r_final
    same(run.summary["x_final"], [run.table[n][-1] for n in ("r", "r_dot", "theta", "theta_dot")])
    assert run.summary["tracking_error_final"][0] == run.table["r"][-1] - run.table["r_ref"][-1]
    assert run.converged and abs(run.table["r"][-1] - R_FINAL) < 1e-3


# -- figures, files, errors, reprs -----------------------------------------------------------
def test_figures_are_bare_figures_named_as_files(experiments, tmp_path):
    plan, _, ranks, gains, output = experiments
    for experiment, names in ((plan, ["figure3"]), (ranks, ["rank"]), (gains, ["gains"]),
                              (output, ["figure5", "figure6"])):
        figures = experiment.figures()
        assert list(figures) == names == list(experiment.figure_names)
        assert all(isinstance(f, Figure) and f.axes for f in figures.values())
    written = [Path(p).name for p in gains.to_files(tmp_path / "new" / "dir")]
    assert written == ["gains.png", "gains.csv", "summary.json"]
    same(json.loads((tmp_path / "new" / "dir" / "summary.json").read_text()), gains.summary)


def test_plan_figure_without_exact_solves_eq_4_on_the_same_samples(experiments):
    plan = bb.plan_table(samples=41)
    assert "theta_exact" not in plan.table and "theta_exact_max_abs_diff" not in plan.summary
    drawn = plan.figure().axes[0].lines  # theta_ref and theta_exact over the same t
    exact = experiments[0].table["theta_exact"]
    assert any(np.array_equal(line.get_ydata(), exact) for line in drawn)


def test_to_files_is_all_or_nothing(tmp_path):
    plan = bb.plan_table(samples=5)
    blocker = tmp_path / "afile"
    blocker.write_text("keep")
    with pytest.raises(OutputError, match="exists and is not a directory"):
        plan.to_files(blocker)
    with pytest.raises(OutputError, match="is not a directory"):
        plan.to_files(blocker / "sub")
    assert blocker.read_text() == "keep" and sorted(tmp_path.iterdir()) == [blocker]


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: bb.plan_table(samples=1), "samples must be an integer >= 2, got 1"),
        (lambda: bb.rank_table(t_end=math.nan), "t_end"),
        (lambda: bb.plan_table(samples=5).figure("figure2"),
         "no figure 'figure2'; this experiment draws 'figure3'"),
        (lambda: bb.simulate_table("state"), "scenario must be a bbtool Scenario"),
        (lambda: bb.reproduce(Scenario("output")),
         "reproduce needs a Scenario with controller 'state'"),
    ],
)
def test_bad_arguments_are_parameter_errors(call, message):
    with pytest.raises(ParameterError, match=re.escape(message)):
        call()


def test_reprs_say_what_was_computed(experiments):
    plan, _, ranks, gains, output = experiments
    assert repr(plan) == (
        "PlanTable(nominal=<r* 0.8 -> 0.3 m on [2, 5.5] s>, 41 samples on [0, 8] s, "
        f"exact=True, theta_ref_max_abs={plan.summary['theta_ref_max_abs']:.4g})"
    )
    assert "controllable=True, observable=True" in repr(ranks)
    assert repr(gains) == (
        "GainsTable(design='paper', nominal=<r* 0.8 -> 0.3 m on [2, 5.5] s>, 31 samples on "
        "[0, 8] s)"
    )
    assert repr(output) == (
        "SimulationTable(controller='output', design='paper', 61 samples on [0, 8] s, "
        "converged=True, diverged=False)"
    )


def test_newer_subcommands_are_reexported():
    from bbtool.studies import atlas, compare, montecarlo, sweep
    from bbtool.studies import tables as experiments

    assert experiments.run_sweep is sweep.run_sweep is bb.run_sweep
    assert experiments.run_atlas is atlas.run_atlas is bb.run_atlas
    assert experiments.compare_designs is compare.compare_designs
    assert experiments.run_montecarlo is montecarlo.run_montecarlo


def test_the_guides_experiments_tour_runs():
    guide = (ROOT / "docs" / "guides" / "experiments.md").read_text()
    section = guide.split("## The experiments layer", 1)[1].split("\n#", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "docs/guides/experiments.md", "exec"), namespace)
    assert namespace["plan"].summary["theta_ref_max_abs"] == pytest.approx(0.0646, abs=5e-4)
    assert namespace["ranks"].summary["controllable"] is True


def test_plan_rank_gains_do_not_import_python_control():
    import os
    import subprocess
    import sys

    child = (
        "import sys, bbtool as bb\n"
        "bb.plan_table(samples=5, exact=True); bb.rank_table(samples=5)\n"
        "bb.gains_table(samples=5, design='ltv').figure()\n"
        "print('control' in sys.modules, 'matplotlib.pyplot' in sys.modules)\n"
    )
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    done = subprocess.run([sys.executable, "-c", child], env=env, capture_output=True,
                          text=True, timeout=120, check=True)
    assert done.stdout.split() == ["False", "False"]
