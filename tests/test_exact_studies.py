"""``--exact`` on the studies: reproduce, sweep, compare and montecarlo run along the exact
nominal of eq. (2) (bbtool.paper.exact_nominal).

Each test checks a number only the exact nominal gives: the first row of eq. (2) holding
to 1e-9 N along the reference columns reproduce writes, or a harmonic reference tracked
from the nominal start to far below the 5.9 mm the approximate nominal eq. (6)-(7)
leaves at t_end 8 s (its centripetal term m r* theta*'^2 is neglected there).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.cli import main
from bbtool.paper.planning import NominalTrajectory, RestToRest

PLANT = PlantParameters()
M_TRANS = PLANT.m + PLANT.J_B / PLANT.R**2  # m + J_B/R^2 [kg]
HARMONIC_FROM_THE_NOMINAL = ("--reference", "harmonic", "--controller", "state",
                             "--samples", "201")


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


def _read_csv(path):
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return {k: np.array([float(row[k]) for row in rows]) for k in rows[0]}


def _first_row_of_eq2(table):
    """(m + J_B/R^2) r*'' - m r* theta*'^2 + m g sin(theta*) [N] along the CSV's reference
    columns, r*'' from the paper's maneuver eq. (5)."""
    t = table["t"]
    r, _, r_ddot = RestToRest(Maneuver()).derivatives(t, 2)
    np.testing.assert_allclose(table["r_ref"], r, rtol=0, atol=1e-12)
    return (M_TRANS * r_ddot - PLANT.m * r * table["theta_ref_dot"] ** 2
            + PLANT.m * PLANT.g * np.sin(table["theta_ref"]))


def test_reproduce_writes_the_exact_nominal(tmp_path, capsys):
    _run(capsys, "reproduce", "--exact", "--samples", 201, "--out", tmp_path, "--quiet")
    table = _read_csv(tmp_path / "figure4.csv")
    residual = _first_row_of_eq2(table)
    assert np.max(np.abs(residual)) <= 1e-9
    # the approximate nominal misses it by the centripetal term
    approximate = NominalTrajectory(PLANT, Maneuver()).derivatives(table["t"], 1)[1]
    table["theta_ref"], table["theta_ref_dot"] = approximate
    assert np.max(np.abs(_first_row_of_eq2(table))) > 1e-4


def test_sweep_from_the_nominal_start(tmp_path, capsys):
    grid = ("--r0", 0, 0, 1, "--theta0", 0, 0, 1)
    ratios = {}
    for exact in (False, True):
        out = tmp_path / f"sweep{exact}.csv"
        _run(capsys, "sweep", *HARMONIC_FROM_THE_NOMINAL[:4], *grid, "--quiet", "--out", out,
             *(["--exact"] if exact else []))
        ratios[exact] = _read_csv(out)["window_error_ratio"][0]
    assert ratios[False] > 1.0  # the approximate nominal does not converge from its own start
    assert ratios[True] <= 1e-5


def test_compare_from_the_nominal_start(capsys):
    rows = json.loads(_run(capsys, "compare", *HARMONIC_FROM_THE_NOMINAL, "--exact",
                           "--dx0", 0, 0, 0, 0, "--no-sweep", "--designs", "paper", "lqr",
                           "--json"))
    assert [row["design"] for row in rows] == ["paper", "lqr"]
    for row in rows:
        assert row["converged"] and abs(row["r_error_final"]) <= 1e-7, row["design"]
        assert row["peak_torque_correction"] <= 1e-6  # approximate: 9e-3 (paper), 3e-3 N m


def test_montecarlo_from_the_nominal_start(capsys):
    summary = json.loads(_run(capsys, "montecarlo", *HARMONIC_FROM_THE_NOMINAL, "--exact",
                              "--dx0", 0, 0, 0, 0, "--runs", 2, "--json"))
    assert summary["converged"] == 2
    assert summary["final_error_percentiles"]["max"] <= 1e-7  # approximate: 5.9e-3 m


@pytest.mark.parametrize("study", ["reproduce", "sweep", "compare", "montecarlo"])
def test_every_study_takes_exact(study, capsys):
    code = main([study, "--help"])
    out, _ = capsys.readouterr()
    assert code == 0 and "--exact" in out
