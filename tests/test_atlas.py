"""The maneuver atlas (bbtool.studies.atlas, ``bbtool atlas``).

Expected verdicts come from independent facts: the feasibility bound of eq. (6) from
a hand-written psi'' of eq. (5), the audited rank losses of the 1 s maneuver (see
tests/test_uniform_rank.py), and the paper's own maneuver, whose closed loop of Figure 4
converges.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from matplotlib.figure import Figure

from bbtool.base.errors import ParameterError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.cli import main
from bbtool.plots.studies import figure_atlas
from bbtool.studies.atlas import CRITERIA, AtlasResult, run_atlas
from bbtool.studies.distributed import RunOptions

PLANT = PlantParameters()


def shortest_feasible_duration(distance: float) -> float:
    """|(1 + J_B/(m R^2)) r*''/g| < 1 with r*'' = distance psi''(s) / T^2: T above
    sqrt((1 + J_B/(m R^2)) |distance| max|psi''| / g), psi of eq. (5) typed by hand."""
    psi = np.polynomial.Polynomial([0, 0, 0, 0, 0, 252, -1050, 1800, -1575, 700, -126])
    s = np.linspace(0.0, 1.0, 200001)
    peak = np.abs(psi.deriv(2)(s)).max()
    ratio = 1.0 + PLANT.J_B / (PLANT.m * PLANT.R**2)
    return math.sqrt(ratio * abs(distance) * peak / PLANT.g)


def test_infeasible_below_the_closed_form_bound_and_nothing_else_is_decided():
    T = shortest_feasible_duration(0.5)
    result = run_atlas(PLANT, Maneuver(), [0.3], [0.98 * T, 1.02 * T])
    assert {c: result.verdicts[c][0, 0] for c in CRITERIA} == dict.fromkeys(CRITERIA, False)
    assert result.verdicts["feasible"][0, 1]


def test_one_second_maneuver_fails_the_rank_criteria():
    """Audited: det C has two zeros and det O six for t_f - t_i = 1 s (r 0.8 -> 0.3)."""
    out = {c: v[0, 0] for c, v in run_atlas(PLANT, Maneuver(), [0.3], [1.0]).verdicts.items()}
    assert out["feasible"] and not out["controllable"] and not out["observable"]
    assert not out["converged"]


def test_the_paper_maneuver_passes_everything_from_a_tiny_grid():
    result = run_atlas(PLANT, Maneuver(), [0.3], [3.5])
    assert all(bool(result.verdicts[c][0, 0]) for c in CRITERIA)
    assert result.summary()["shortest_passing_duration"] == [
        {"r_final": 0.3, "shortest_duration": 3.5}
    ]


def test_unbounded_gains_are_null_in_the_json(capsys):
    argv = ["atlas", "--r-final", "0.3", "0.3", "1", "--duration", "0.3", "0.3", "1",
            "--max-gain", "inf", "--json"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["max_gain"] is None


def test_bad_grids_are_reported():
    with pytest.raises(ParameterError, match="durations must be positive"):
        run_atlas(PLANT, Maneuver(), [0.3], [0.0, 1.0])
    with pytest.raises(ParameterError, match="controller must be 'state' or 'output'"):
        run_atlas(PLANT, Maneuver(), [0.3], [1.0], controller="both")
    with pytest.raises(ParameterError, match="max_gain must be a number > 1"):
        run_atlas(PLANT, Maneuver(), [0.3], [1.0], max_gain=0.5)
    with pytest.raises(ParameterError, match="r_final: the grid must be a non-empty list"):
        run_atlas(PLANT, Maneuver(), [], [1.0])


def test_cli_csv_json_and_map(tmp_path, capsys):
    """Durations 0.3 s (infeasible: below the closed-form bound) and 3.5 s (the paper's)."""
    assert shortest_feasible_duration(0.5) > 0.3
    csv, png = tmp_path / "atlas.csv", tmp_path / "atlas.png"
    argv = ["atlas", "--r-final", "0.3", "0.3", "1", "--duration", "0.3", "3.5", "2",
            "--out", str(csv), "--plot", str(png), "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["maneuvers"] == 2 and summary["passes_all"] == 1
    assert summary["counts"] == dict.fromkeys(CRITERIA, 1)
    assert summary["shortest_passing_duration"] == [{"r_final": 0.3, "shortest_duration": 3.5}]
    lines = csv.read_text().splitlines()
    assert lines == [
        "r_final,duration,feasible,design_regular,controllable,observable,gains_bounded,"
        "converged",
        "0.3,0.3,false,false,false,false,false,false",
        "0.3,3.5,true,true,true,true,true,true",
    ]
    assert png.read_bytes().startswith(b"\x89PNG")


def test_figure_marks_the_paper_maneuver():
    """A hand-made 2 x 3 result: regions by first failure, the star at (3.5 s, 0.3 m)."""
    verdicts = {c: np.ones((2, 3), dtype=bool) for c in CRITERIA}
    verdicts["feasible"][:, 0] = False
    verdicts["observable"][0, 1] = False
    result = AtlasResult(np.array([0.2, 0.4]), np.array([1.0, 3.0, 5.0]), verdicts,
                         "state", "paper", 100.0)
    np.testing.assert_array_equal(result.first_failure, [[0, 2, 6], [0, 6, 6]])
    fig = figure_atlas(result)
    assert isinstance(fig, Figure)
    stars = [line for line in fig.axes[0].lines if line.get_marker() == "*"]
    assert len(stars) == 1 and (stars[0].get_xdata()[0], stars[0].get_ydata()[0]) == (3.5, 0.3)


def one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert captured.err.startswith("bbtool: error: ")
    return captured.err


@pytest.mark.parametrize(("defect", "fragment"), [
    (["--duration", "0", "1", "2"], "argument --duration: durations must be positive"),
    (["--duration", "1", "0.5", "2"], "--duration: MAX must not be below MIN"),
    (["--duration", "1", "2", "x"], "argument --duration: N must be an integer from 1 to"),
    (["--duration", "1", "2", "500"], "N must be an integer from 1 to 200"),
    (["--r-final", "a", "1", "2"], "argument --r-final: MIN and MAX expected a number"),
    (["--r-final", "0.3", "0.4", "1"], "--r-final: N = 1 needs MIN = MAX"),
    (["--r-final", "0.3", "0.4"], "argument --r-final: expected 3 arguments"),
    (["--t-end", "4", "--t-f", "5"], "--t-end (4 s) must come after --t-f (5 s)"),
    (["--max-gain", "1"], "argument --max-gain: must be a number > 1"),
    (["--controller", "both"], "argument --controller: invalid choice"),
])
def test_cli_bad_input(capsys, tmp_path, defect, fragment):
    out = tmp_path / "a.csv"
    argv = ["atlas", "--r-final", "0.3", "0.3", "1", "--duration", "0.3", "0.3", "1",
            "--out", str(out), *defect]
    assert fragment in one_line_error(capsys, argv)
    assert not out.exists()


# -- the convergence column: all maneuvers' closed loops in one batch --------------------------
def maneuver_run(r_final, duration, controller="state"):
    from bbtool.design.feedback import StateFeedback
    from bbtool.design.observer import ObserverGains
    from bbtool.loops.maneuvers import ManeuverRun
    from bbtool.paper.planning import NominalTrajectory
    from bbtool.studies.atlas import _initial_state

    nominal = NominalTrajectory(PLANT, Maneuver(r_final=r_final, t_f=2.0 + duration))
    observer = ObserverGains(nominal, max_gain=math.inf) if controller == "output" else None
    x0 = tuple(_initial_state(nominal, controller).tolist())
    return ManeuverRun(nominal, StateFeedback(nominal, max_gain=math.inf), observer, x0)


def test_stacked_tables_are_each_maneuvers_own_table_bit_for_bit():
    from bbtool.loops.maneuvers import StackedSchedule, _Members

    runs = [maneuver_run(0.3, 3.5), maneuver_run(0.6, 1.7), maneuver_run(0.1, 4.4)]
    members = _Members()
    for table in ("nominal", "feedback"):
        schedules = [getattr(r, table).schedule for r in runs]
        stacked = StackedSchedule(schedules, members)
        t = np.concatenate([np.linspace(0.0, 8.0, 41), [2.0, 3.7, 5.5, 6.4]])
        members.index = np.arange(t.size) % len(runs)
        values = stacked(t)
        for q, schedule in enumerate(schedules):
            cols = members.index == q
            np.testing.assert_array_equal(values[:, cols], schedule.columns(t[cols]))


@pytest.mark.parametrize("controller", ["state", "output"])
def test_one_batch_of_maneuvers_classifies_each_as_its_own_sweep_run(controller):
    """Maneuvers of different durations (so different t_end) in one batch: each verdict is
    what bbtool.studies.sweep.run_sweep says for that maneuver alone, with its own loop and t_end:
    converged, not converged (state feedback of a 1.7 s maneuver 0.8 -> 0.1 m misses the
    window; output feedback diverges), and diverged (r_final = 0.99 m in 2 s, 1 cm from the end
    of the 1 m beam: the ball leaves it; r_final = 1 m itself is infeasible)."""
    from bbtool.studies.atlas import DEFAULT_DEVIATIONS, converged_runs
    from bbtool.studies.scenarios import Scenario
    from bbtool.studies.sweep import run_sweep

    grid = [(0.3, 3.5), (0.1, 1.7)]
    if controller == "state":
        grid += [(0.55, 5.0), (0.99, 2.0)]
    runs = [maneuver_run(rf, T, controller) for rf, T in grid]
    got = converged_runs(PLANT, runs, [2.0 + T + 2.5 for _, T in grid])
    expected, outcomes = [], []
    for rf, T in grid:
        mv = Maneuver(r_final=rf, t_f=2.0 + T)
        scenario = Scenario(controller=controller, plant=PLANT, maneuver=mv, t_end=mv.t_f + 2.5,
                            max_gain=math.inf)
        sweep = run_sweep(scenario, [DEFAULT_DEVIATIONS[controller][0]],
                          [DEFAULT_DEVIATIONS[controller][1]])
        expected.append(bool(sweep.converged[0]))
        outcomes.append(int(sweep.outcome[0]))
    assert got.tolist() == expected
    assert outcomes[0] == 2  # the paper's maneuver converges
    # state feedback misses the window of the 1.7 s maneuver, output feedback diverges
    assert outcomes[1] == (1 if controller == "state" else 0)
    if controller == "state":
        assert outcomes[-1] == 0  # leaves the beam


def test_batch_member_follows_its_own_single_run():
    """The states of a batch member equal those of its maneuver's own loop integrated
    alone (bbtool.sim.batch, rtol 1e-8, atol 1e-10) to the integration tolerance."""
    from bbtool.loops.diagram import state_feedback_loop
    from bbtool.loops.maneuvers import simulate_maneuvers
    from bbtool.sim.batch import batch_initial_states, simulate_batch

    runs = [maneuver_run(0.3, 3.5), maneuver_run(0.6, 2.0)]
    timepts = np.linspace(0.0, 8.0, 81)
    batch = simulate_maneuvers(runs, PLANT, timepts)
    for k, run in enumerate(runs):
        loop = state_feedback_loop(run.nominal, feedback=run.feedback)
        alone = simulate_batch(loop, timepts, batch_initial_states(loop, run.nominal, [run.x0]))
        np.testing.assert_allclose(batch.states[k, :4], alone.states[0], rtol=0, atol=1e-7)


def test_verdicts_do_not_depend_on_the_chunks():
    grid = ([0.3, 0.6], [1.2, 3.5, 5.0])
    whole = run_atlas(PLANT, Maneuver(), *grid)
    chunked = run_atlas(PLANT, Maneuver(), *grid, options=RunOptions(chunk_size=2))
    for c in CRITERIA:
        np.testing.assert_array_equal(whole.verdicts[c], chunked.verdicts[c])
    assert whole.verdicts["converged"].any() and not whole.verdicts["converged"].all()


def test_lqr_tables_are_evaluated_table_by_table_with_the_same_verdicts():
    """The LQR design's gains are joined tables (not one piece): the stacked evaluation
    falls back to each maneuver's own table, and the verdicts are run_sweep's."""
    from bbtool.design.feedback import StateFeedback
    from bbtool.loops.maneuvers import ManeuverRun, StackedSchedule, _Members
    from bbtool.paper.planning import NominalTrajectory
    from bbtool.studies.atlas import DEFAULT_DEVIATIONS, _initial_state, converged_runs
    from bbtool.studies.scenarios import Scenario
    from bbtool.studies.sweep import run_sweep

    grid = [(0.3, 3.5)]
    runs, expected = [], []
    for rf, T in grid:
        mv = Maneuver(r_final=rf, t_f=2.0 + T)
        nominal = NominalTrajectory(PLANT, mv)
        feedback = StateFeedback(nominal, design="lqr", max_gain=math.inf)
        runs.append(ManeuverRun(nominal, feedback, None,
                                tuple(_initial_state(nominal, "state").tolist())))
        scenario = Scenario(controller="state", plant=PLANT, maneuver=mv, t_end=mv.t_f + 2.5,
                            design="lqr", max_gain=math.inf)
        expected.append(bool(run_sweep(scenario, [DEFAULT_DEVIATIONS["state"][0]],
                                       [DEFAULT_DEVIATIONS["state"][1]]).converged[0]))
    assert not StackedSchedule([runs[0].feedback.schedule] * 2, _Members()).stacked
    # the maneuver twice in one batch: both columns evaluate its joined tables
    got = converged_runs(PLANT, runs * 2, [2.0 + T + 2.5 for _, T in grid] * 2)
    assert got.tolist() == expected * 2 and expected[0]


#: A lightly damped loop (poles -0.4 +- 14j, -2, -2.5 [1/s]) started 1 cm and 0.01 rad off
#: the nominal of the 3.5 s maneuver to 0.3 m, judged on [2, 3] s, during the maneuver:
#: its theta_dot error swings there at about 14 rad/s, with crests between samples.
LIGHT_POLES = (-0.4 + 14j, -0.4 - 14j, -2.0, -2.5)


def _light_run():
    from bbtool.design.feedback import StateFeedback
    from bbtool.loops.maneuvers import ManeuverRun
    from bbtool.paper.planning import NominalTrajectory

    nominal = NominalTrajectory(PLANT, Maneuver(r_final=0.3, t_f=5.5))
    feedback = StateFeedback(nominal, poles=LIGHT_POLES, max_gain=math.inf)
    x0 = nominal.state(0.0) + np.array([0.01, 0.0, 0.01, 0.0])
    return ManeuverRun(nominal, feedback, None, tuple(x0.tolist()))


def _dense_theta_dot_error(run, t_end):
    """|theta_dot - theta_dot*| on [t_end - 1, t_end] every 0.05 ms, from the loop's own
    single run (scipy's dense output, bbtool.loops.diagram.simulate), and its times."""
    from bbtool.loops.diagram import simulate, state_feedback_loop

    loop = state_feedback_loop(run.nominal, feedback=run.feedback)
    window = np.linspace(t_end - 1.0, t_end, 20001)
    resp = simulate(loop, np.concatenate([np.linspace(0.0, t_end - 1.0, 41)[:-1], window]),
                    run.x0)
    inside = resp.time >= t_end - 1.0
    error = np.abs(resp.outputs["theta_dot"] - resp.outputs["theta_ref_dot"])[inside]
    return resp.time[inside], error


def _only_theta_dot(monkeypatch, tolerance):
    """The criterion with theta_dot's tolerance alone binding (the others 1 in their units)."""
    from bbtool.base.convergence import TRACKING_TOLERANCE

    for name in ("r", "r_dot", "theta"):
        monkeypatch.setitem(TRACKING_TOLERANCE, name, 1.0)
    monkeypatch.setitem(TRACKING_TOLERANCE, "theta_dot", tolerance)


def test_a_maneuver_beyond_tolerance_only_between_samples_is_not_converged(monkeypatch):
    """The tolerance of theta_dot set between the largest error at 5 ms samples of the
    window and the largest between them (an independent dense run): the atlas says "not
    converged"; just above the dense maximum, "converged".  In the same batch, the same
    maneuver judged on [7, 8] s and another maneuver on [8.5, 9.5] s converge, each on its
    own window against its own nominal."""
    from bbtool.studies.atlas import converged_runs

    light = _light_run()
    _, error = _dense_theta_dot_error(light, 3.0)
    dense, sampled = error.max(), error[::100].max()  # (every 5 ms)
    assert dense - sampled > 1e-5  # the crest falls between the samples
    other = maneuver_run(0.55, 5.0)
    runs, t_ends = [light, light, other], [3.0, 8.0, 9.5]
    _only_theta_dot(monkeypatch, 0.5 * (dense + sampled))
    assert converged_runs(PLANT, runs, t_ends).tolist() == [False, True, True]
    _only_theta_dot(monkeypatch, dense * (1.0 + 1e-5))
    assert converged_runs(PLANT, runs, t_ends).tolist() == [True, True, True]


@pytest.mark.parametrize("spacing", [5e-3, 50e-3])
def test_maneuver_window_peaks_do_not_depend_on_the_samples(monkeypatch, spacing):
    """The members' bounds between samples are the same bits at 5 and 50 ms sampling of
    the window; at 50 ms the samples alone miss the excess.  The largest error beyond the
    tolerance is the dense run's largest, at its time."""
    from bbtool.base.convergence import batch_window_ratios, converged, window_ratios
    from bbtool.loops.maneuvers import simulate_maneuvers

    light = _light_run()
    times, error = _dense_theta_dot_error(light, 3.0)
    dense = error.max()
    tolerance = 0.98 * dense
    _only_theta_dot(monkeypatch, tolerance)
    runs, t_ends = [light, maneuver_run(0.55, 5.0)], np.array([3.0, 9.5])
    timepts = np.unique(np.concatenate([[0.0, 9.5], np.arange(2.0, 3.0 + spacing / 2, spacing)]))
    res = simulate_maneuvers(runs, PLANT, timepts, t_ends=t_ends)
    again = simulate_maneuvers(runs, PLANT, [0.0, 9.5], t_ends=t_ends)
    np.testing.assert_array_equal(res.window_peaks, again.window_peaks)
    assert converged(window_ratios(res.window_peaks[:, :, None]), res.diverged).tolist() == [
        False, True]
    peak, when = res.window_peaks[0, 3], res.window_peak_times[0, 3]
    assert peak == pytest.approx(dense, rel=1e-5)
    assert when == pytest.approx(times[np.argmax(error)], abs=1e-3)
    if spacing == 50e-3:  # the samples of the window alone see no excess
        from types import SimpleNamespace

        inside = (res.time >= 2.0) & (res.time <= 3.0)
        sampled = SimpleNamespace(time=res.time[inside], diverged=res.diverged[:1],
                                  output=lambda name: res.output(name)[:1, inside])
        assert bool(converged(batch_window_ratios(sampled), res.diverged[:1])[0])
