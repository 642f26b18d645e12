"""The study figures of bbtool.plots.studies draw the results they are given.

The drawn data are compared with the result objects (percentiles and differences
recomputed here with numpy) and with the nominal in closed form (r* at rest outside
[t_i, t_f]).
"""

import io

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from bbtool.loops.rig import Rig  # noqa: E402
from bbtool.plots.studies import figure_compare, figure_montecarlo  # noqa: E402
from bbtool.studies.compare import compare_designs  # noqa: E402
from bbtool.studies.montecarlo import MonteCarlo, parse_spread, run_montecarlo  # noqa: E402
from bbtool.studies.scenarios import Scenario  # noqa: E402


def lines(ax):
    return {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}


def renders(fig):
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=40)
    return buffer.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def montecarlo_result():
    # a spread of the beam's inertia: the runs differ, and all of them converge
    study = MonteCarlo(Scenario(), runs=6, spreads=(parse_spread("J=20%"),), seed=3)
    return run_montecarlo(study)


def test_figure_montecarlo_draws_the_band_the_median_and_the_errors(montecarlo_result):
    result = montecarlo_result
    fig = figure_montecarlo(result)
    assert isinstance(fig, Figure)
    band, hist = fig.axes
    traces = result.columns["r_trace"]
    drawn = lines(band)
    assert np.isfinite(traces).all()  # no run diverged: every trace is complete
    np.testing.assert_allclose(drawn["median r"].get_ydata(), np.median(traces, axis=0))
    # r* (nominal) in closed form: 0.8 m before t_i = 2 s, 0.3 m after t_f = 5.5 s
    t, r_ref = np.asarray(drawn["r* (nominal)"].get_xdata()), drawn["r* (nominal)"].get_ydata()
    np.testing.assert_allclose(r_ref[t <= 2.0], 0.8, atol=1e-12)
    np.testing.assert_allclose(r_ref[t >= 5.5], 0.3, atol=1e-12)
    # the shaded band spans the 5th to the 95th percentile of the runs at each time
    (shade,) = [c for c in band.collections if isinstance(c, PolyCollection)]
    y = shade.get_paths()[0].vertices[:, 1]
    low, high = np.percentile(traces, [5, 95], axis=0)
    assert y.min() == pytest.approx(low.min()) and y.max() == pytest.approx(high.max())
    # one histogram count per run, over the final errors in mm (converged, then the others)
    converged_bars, others = hist.containers
    assert sum(p.get_height() for p in converged_bars) == 6
    assert sum(p.get_height() for p in others) == 0
    lefts = [p.get_x() for p in converged_bars]
    assert min(lefts) == pytest.approx(1e3 * result.columns["r_error"].min())
    converged = 100 * np.mean(result.columns["converged"])
    assert band.get_title().startswith(f"6 runs (J=20%): {converged:.1f} % converged")
    assert renders(fig)


def test_the_histogram_leaves_the_diverged_runs_out_and_counts_them():
    """A harsh study (saturation, noise, +-15 % mass): some runs diverge, with the ball at
    the beam's end; the histogram holds the final errors of the others only, bin by bin
    those of numpy's histogram of them, stacked converged / not converged, and the panel
    and the JSON percentiles say the same."""
    harsh = Scenario(t_end=6.0, samples=61, rig=Rig(noise_std=1e-3, noise_dt=0.01, tau_max=0.95))
    study = MonteCarlo(harsh, runs=16, spreads=(parse_spread("m=15%"), parse_spread("J=10%")),
                       seed=2)
    result = run_montecarlo(study)
    c = result.columns
    diverged = np.asarray(c["diverged"], dtype=bool)
    assert 0 < diverged.sum() < 16
    kept = 1e3 * c["r_error"][~diverged]
    good = np.asarray(c["converged"], dtype=bool)[~diverged]
    _, hist, _ = figure_montecarlo(result).axes  # band, histogram, share still on the beam
    first, second = hist.containers
    totals = np.array([a.get_height() + b.get_height() for a, b in zip(first, second, strict=True)])
    expected, edges = np.histogram(kept, bins=40)
    np.testing.assert_array_equal(totals, expected)
    np.testing.assert_allclose([p.get_x() for p in first], edges[:-1])
    assert sum(p.get_height() for p in first) == good.sum()
    assert sum(p.get_height() for p in second) == (~good).sum()
    title = hist.get_title()
    assert f"of the {(~diverged).sum()} runs that did not diverge" in title
    assert f"({diverged.sum()} diverged, not drawn)" in title
    summary = result.summary()
    assert summary["diverged"] == diverged.sum()
    assert summary["did_not_converge"] == (~good).sum()
    p = np.percentile(np.abs(kept) / 1e3, [5, 50, 95])
    got = summary["final_error_percentiles"]
    np.testing.assert_allclose([got["p5"], got["p50"], got["p95"]], p, rtol=1e-12)


def test_figure_montecarlo_shows_the_band_population_when_runs_diverge():
    """Heavier balls (m up to +14 %) diverge: the band is over the runs still on the beam,
    and a right axis shows that share at every sample, counted here from the traces."""
    study = MonteCarlo(Scenario(t_end=6.0, samples=61), runs=8,
                       spreads=(parse_spread("m=14%"),), seed=4)
    result = run_montecarlo(study)
    diverged = np.asarray(result.columns["diverged"], dtype=bool)
    assert 1 <= diverged.sum() <= 7
    fig = figure_montecarlo(result)
    band, hist, share = fig.axes
    traces = result.columns["r_trace"]
    (alive,) = share.get_lines()
    expected = 100 * np.isfinite(traces).sum(axis=0) / traces.shape[0]
    np.testing.assert_allclose(alive.get_ydata(), expected, rtol=0, atol=1e-12)
    assert expected[0] == 100 and expected[-1] == 100 * (1 - diverged.mean())
    (shade,) = [c for c in band.collections if isinstance(c, PolyCollection)]
    assert shade.get_label() == "5-95 % of the runs not diverged yet"
    median = lines(band)["median r"].get_ydata()
    np.testing.assert_allclose(median[-1], np.median(traces[~diverged, -1]), rtol=1e-15)
    assert renders(fig)


@pytest.fixture(scope="module")
def comparison():
    return compare_designs(Scenario(controller="state", samples=201), ("paper", "ltv"),
                           sweep=False)


def test_figure_compare_overlays_each_design_on_the_nominal(comparison):
    fig = figure_compare(comparison)
    ax_r, ax_theta, ax_tau = fig.axes
    assert len(fig.axes) == 3  # no sweeps, no region-of-attraction row
    for design in ("paper", "ltv"):
        out = comparison.responses[design].outputs
        np.testing.assert_array_equal(lines(ax_r)[design].get_ydata(), out["r"])
        np.testing.assert_array_equal(lines(ax_theta)[design].get_ydata(), out["theta"])
        np.testing.assert_allclose(lines(ax_tau)[design].get_ydata(),
                                   np.subtract(out["tau"], out["tau_ref"]))
    nominal = lines(ax_r)["nominal"]
    t = np.asarray(nominal.get_xdata())
    np.testing.assert_allclose(nominal.get_ydata()[t <= 2.0], 0.8, atol=1e-12)
    title = fig._suptitle.get_text()
    assert "Designs paper, ltv compared, state feedback" in title
    assert "ideal plant (no mismatch, no noise)" in title.splitlines()[0]
    fractions = {row["design"]: row["fraction_converged_mismatch"] for row in comparison.rows}
    assert all(0.0 <= f <= 1.0 for f in fractions.values())
    assert title.splitlines()[1] == (
        "converged on 100 mismatched plants (m=10% J=10% JB=10% R=5%, no noise): "
        f"paper {100 * fractions['paper']:.0f} %, ltv {100 * fractions['ltv']:.0f} %"
    )
    assert renders(fig)
