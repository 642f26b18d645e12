"""The gain bound (bbtool.design.gain_bound): peaks along the nominal relative to the gains at
rest, checked against independent routes (frozen-time Ackermann for the paper's closed
forms, python-control's place at the end equilibria for the gains at rest)."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from bbtool.base.errors import GainBoundError, ParameterError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.base.poles import PAPER_POLES, characteristic_coefficients
from bbtool.cli import main
from bbtool.design.feedback import StateFeedback, frozen_ackermann_gains
from bbtool.design.gain_bound import DEFAULT_MAX_GAIN, gain_peaks
from bbtool.design.observer import ObserverGains
from bbtool.paper.ltv import input_vector, state_matrix
from bbtool.paper.planning import NominalTrajectory

ISSUE_MANEUVER = Maneuver(r_init=0.3, r_final=0.7, t_f=4.0)


def test_paper_design_passes_with_a_wide_margin(paper_nominal):
    """Peak |k_j(t)| / |k_j at rest| from the frozen-time Ackermann formula (an independent
    route to the paper's closed forms), with the gains at rest from python-control at
    the two end equilibria (place_acker): below 2, fifty times under the default bound."""
    mv = paper_nominal.maneuver
    t = np.linspace(mv.t_i, mv.t_f, 20001)
    gamma = characteristic_coefficients(PAPER_POLES, 4, "poles")
    k = frozen_ackermann_gains(state_matrix(paper_nominal, t), input_vector(paper_nominal, t),
                               gamma)
    at_rest = np.maximum(*[
        np.abs(np.ravel(ct.place_acker(state_matrix(paper_nominal, s),
                                       input_vector(paper_nominal, s)[:, None], PAPER_POLES)))
        for s in (mv.t_i - 1.0, mv.t_f + 1.0)
    ])
    ratio = (np.abs(k).max(axis=0) / at_rest).max()
    assert 1.0 < ratio < DEFAULT_MAX_GAIN / 50
    design = StateFeedback(paper_nominal)
    peaks = gain_peaks(design.schedule, design.gain_names)
    assert max(p.ratio for p in peaks) == pytest.approx(ratio, rel=1e-3)
    ObserverGains(paper_nominal)  # the observer passes too


def test_issue_ltv_design_is_refused_naming_gain_value_and_time():
    nominal = NominalTrajectory(PlantParameters(), ISSUE_MANEUVER)
    with pytest.raises(GainBoundError) as info:
        StateFeedback(nominal, design="ltv")
    message = str(info.value)
    assert "k1 reaches " in message and "N m/m at t = " in message
    assert "a longer maneuver" in message and "the paper's design" in message
    value = float(message.split("k1 reaches ")[1].split(" ")[0])
    at = float(message.split("at t = ")[1].split(" s")[0])
    unbounded = StateFeedback(nominal, design="ltv", max_gain=math.inf)
    assert unbounded.gains(at)[0] == pytest.approx(value, rel=1e-5)
    assert abs(value) > 1000  # the issue: k1 in [-1371, 844] on the samples
    # the same design passes when the user allows it
    assert StateFeedback(nominal, design="ltv", max_gain=2000.0).design == "ltv"


def test_the_bound_applies_to_the_paper_design_too(paper_nominal):
    """Any design's schedule is checked: a bound below the paper design's own peak ratio
    refuses it, and then does not suggest the paper's design."""
    with pytest.raises(GainBoundError, match="paper's state-feedback design gives gains") as e:
        StateFeedback(paper_nominal, max_gain=1.01)
    assert "--design paper" not in str(e.value)


@pytest.mark.parametrize("bad", [1.0, 0.5, -3.0, float("nan"), "x", None])
def test_bad_bounds_are_reported(paper_nominal, bad):
    if bad is None:  # None means the default bound
        assert StateFeedback(paper_nominal, max_gain=None).max_gain == DEFAULT_MAX_GAIN
        return
    with pytest.raises(ParameterError, match="max_gain must be a number > 1"):
        StateFeedback(paper_nominal, max_gain=bad)


def one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    return captured.err


@pytest.mark.parametrize("value", ["1", "0.5", "nan", "big"])
def test_cli_refuses_bad_max_gain(capsys, value):
    err = one_line_error(capsys, ["gains", "--max-gain", value])
    assert err.startswith("bbtool: error: argument --max-gain: ")


def test_cli_gains_refused_then_allowed(capsys, tmp_path):
    argv = ["gains", "--r-init", "0.3", "--r-final", "0.7", "--t-f", "4", "--design", "ltv",
            "--out", str(tmp_path / "g.csv")]
    err = one_line_error(capsys, argv)
    assert "k1 reaches" in err and "max_gain = 100" in err
    assert not (tmp_path / "g.csv").exists()
    assert main([*argv, "--max-gain", "inf"]) == 0
    assert (tmp_path / "g.csv").exists()


class FakeResponse:
    """The parts of a diverged TimeResponseData that convergence_message reads."""

    diverged, divergence = True, "diverged at t = 3.2 s: |theta| reached 1.571 rad"


@pytest.mark.parametrize(("dx0", "suggested"), [((0.0, 0.0, 0.0, 0.0), False),
                                                ((0.05, 0.0, 0.0, 0.0), True)])
def test_smaller_deviations_are_suggested_only_to_runs_that_start_off_nominal(dx0, suggested):
    from bbtool.cli import convergence_message
    from bbtool.studies.scenarios import Scenario

    scenario = Scenario(controller="state", dx0=dx0)
    message = convergence_message(FakeResponse(), {"converged": False}, scenario)
    assert message.startswith("bbtool: error: simulation diverged at t = 3.2 s")
    assert ("smaller initial deviations" in message) is suggested
