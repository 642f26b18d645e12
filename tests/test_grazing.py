"""A run that leaves the beam and comes back within one integration step has diverged.

The limits are checked on the whole dense output of every step, not only at its ends:
single runs (every ``solve_ivp`` method) and batch runs (grid, refined and own steps).
The loop is a harmonic oscillator in r and theta with a closed-form solution whose peak
grazes a limit by 2 micrometres (or microradians) for about 3 ms: between the
integrator's step ends and between the samples.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from bbtool.loops.diagram import simulate
from bbtool.sim.batch import simulate_batch
from bbtool.sim.divergence import first_exit, polynomial_exits, polynomial_peak

OMEGA, CENTRE, PEAK_TIME = 2.0, 0.5, 1.305  # r = CENTRE + A cos(OMEGA (t - PEAK_TIME))
THETA_LIMIT = 0.5
T = np.linspace(0.0, 3.0, 301)


def _oscillator():
    """r'' = -OMEGA^2 (r - CENTRE), theta'' = -OMEGA^2 theta."""

    def rhs(t, x, u, p):
        return np.array(
            [x[1], -OMEGA**2 * (x[0] - CENTRE), x[3], -(OMEGA**2) * x[2]], dtype=float
        )

    block = ct.nlsys(rhs, None, inputs=0, states=["r", "r_dot", "theta", "theta_dot"],
                     name="oscillator")  # fmt: skip
    names = ["r", "r_dot", "theta", "theta_dot"]
    return ct.interconnect([block], inplist=[], outlist=names, outputs=names)


def _start(r_amplitude: float, theta_amplitude: float) -> np.ndarray:
    phase = -OMEGA * PEAK_TIME
    return np.array([
        CENTRE + r_amplitude * math.cos(phase), -r_amplitude * OMEGA * math.sin(phase),
        theta_amplitude * math.cos(phase), -theta_amplitude * OMEGA * math.sin(phase),
    ])  # fmt: skip


def _first_crossing(level: float, amplitude: float) -> float:
    """The first t with offset + amplitude cos(OMEGA (t - PEAK_TIME)) = level."""
    return PEAK_TIME - math.acos(level / amplitude) / OMEGA


GRAZE = 2e-6
CASES = {
    # (initial state, diverged_at or None, phrase of the cause)
    "beam": (_start(0.5 + GRAZE, 0.1), _first_crossing(0.5, 0.5 + GRAZE), "left the beam"),
    "angle": (_start(0.3, THETA_LIMIT + GRAZE), _first_crossing(THETA_LIMIT, THETA_LIMIT + GRAZE),
              "|theta| reached 0.5 rad"),
    "inside": (_start(0.5 - GRAZE, THETA_LIMIT - GRAZE), None, None),
}  # fmt: skip


def _check(diverged, diverged_at, divergence, case, tolerance=2e-5):
    _, expected, phrase = CASES[case]
    if expected is None:
        assert not diverged and divergence is None
    else:
        assert diverged and phrase in divergence
        # the crossing is shallow (|r_dot| about 3 mm/s there): the time is as exact as
        # the integration error allows
        assert diverged_at == pytest.approx(expected, abs=tolerance)


def test_the_samples_and_the_step_ends_alone_would_miss_the_grazes():
    for case in ("beam", "angle"):
        x0, t_cross, _ = CASES[case]
        peak = {"beam": CENTRE + 0.5 + GRAZE, "angle": THETA_LIMIT + GRAZE}[case]
        window = 2 * (PEAK_TIME - t_cross)
        assert 0 < window < 4e-3  # a few ms: shorter than the steps and the samples
        assert peak > (1.0 if case == "beam" else THETA_LIMIT)
        assert np.min(np.abs(T - PEAK_TIME)) > window / 2  # no sample in the window


@pytest.mark.parametrize("method", ["RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA"])
@pytest.mark.parametrize("case", list(CASES))
def test_single_runs_see_a_graze_inside_a_step(method, case):
    x0 = CASES[case][0]
    resp = simulate(_oscillator(), T, x0, method=method, beam_length=1.0,
                    theta_limit=THETA_LIMIT, fast=False)  # fmt: skip
    tolerance = 1e-4 if method == "BDF" else 2e-5  # (BDF: low order, larger errors)
    _check(resp.diverged, resp.diverged_at, resp.divergence, case, tolerance)
    if resp.diverged:
        assert resp.time[-1] <= resp.diverged_at + 1e-9  # the run is cut there


@pytest.mark.parametrize("steps", ["grid", "member", "refined"])
def test_batch_runs_see_a_graze_inside_a_step(steps):
    loop = _oscillator()
    X0 = np.array([CASES[case][0] for case in CASES])
    options = {"steps": "member"} if steps == "member" else {}
    if steps == "refined":  # a pilot at rest makes a grid far too coarse for the members
        options["pilots"] = np.array([[CENTRE, 0.0, 0.0, 0.0]])
    res = simulate_batch(loop, T, X0, beam_length=1.0, theta_limit=THETA_LIMIT, **options)
    if steps == "refined":
        assert res.left_grid.all()
    for i, case in enumerate(CASES):
        _check(res.diverged[i], res.diverged_at[i], res.divergence[i], case)
        if res.diverged[i]:
            after = T > res.diverged_at[i]
            assert np.isnan(res.states[i][:, after]).all()
            assert np.all(np.abs(res.states[i][0, ~after]) < 1.0 + 1e-9)


def test_a_member_grazing_in_a_batch_is_the_same_alone():
    loop = _oscillator()
    X0 = np.array([CASES[case][0] for case in CASES] * 3)
    whole = simulate_batch(loop, T, X0, beam_length=1.0, theta_limit=THETA_LIMIT)
    alone = simulate_batch(loop, T, X0[:1], beam_length=1.0, theta_limit=THETA_LIMIT)
    assert np.array_equal(whole.diverged_at[0], alone.diverged_at[0])
    assert np.array_equal(whole.states[0], alone.states[0], equal_nan=True)


def _brute_peak(c, points=200_001):
    x = np.linspace(0.0, 1.0, points)
    return np.abs(np.polynomial.polynomial.polyval(x, c)), x


def test_polynomial_peaks_and_first_exits_agree_with_dense_evaluation():
    rng = np.random.default_rng(7)
    for _ in range(200):
        c = rng.normal(0.0, 1.0, rng.integers(2, 8))
        values, x = _brute_peak(c)
        peak = polynomial_peak(c)
        assert peak == pytest.approx(values.max(), rel=1e-9, abs=1e-12)
        assert peak >= values.max() - 1e-12  # never below a value the polynomial takes
        limit = 0.8 * values.max() + 0.2 * abs(c[0])  # between |p(0)| and the peak
        exits = polynomial_exits(c[:, None], limit)[0]
        assert exits == bool(values.max() >= limit)
        first = first_exit(c, limit)
        beyond = np.flatnonzero(values >= limit)
        if abs(c[0]) >= limit:
            assert first == 0.0
        elif beyond.size:
            assert first == pytest.approx(x[beyond[0]], abs=2e-5)
            assert abs(np.polynomial.polynomial.polyval(first, c)) == pytest.approx(limit)
        else:
            assert math.isnan(first)


def test_a_non_finite_polynomial_counts_as_an_exit():
    c = np.array([[0.1, 0.1], [np.nan, 0.2], [0.0, 0.1]])
    assert list(polynomial_exits(c, 1.0)) == [True, False]


def _oscillator_with_input():
    """The oscillator with an input that it ignores (fixed-step runs take inputs)."""

    def rhs(t, x, u, p):
        return np.array(
            [x[1], -OMEGA**2 * (x[0] - CENTRE) + 0.0 * u[0], x[3], -(OMEGA**2) * x[2]],
            dtype=float,
        )

    block = ct.nlsys(rhs, None, inputs=["u"], states=["r", "r_dot", "theta", "theta_dot"],
                     name="oscillator")  # fmt: skip
    names = ["r", "r_dot", "theta", "theta_dot"]
    return ct.interconnect([block], inplist=["u"], inputs=["u"], outlist=names, outputs=names)


def test_fixed_step_runs_see_a_graze_inside_a_step():
    """RK4 on a 10 ms grid: the cubic Hermite interpolant of the steps (on which the
    samples between steps are taken) is checked too, not only the step ends."""
    from bbtool.sim.fixed_step import simulate_on_grid

    loop = _oscillator_with_input()
    steps = np.linspace(0.0, 3.0, 301)
    X0 = np.array([CASES[case][0] for case in CASES])
    res = simulate_on_grid(loop, T, X0, steps, np.zeros((steps.size, 1)), beam_length=1.0,
                           theta_limit=THETA_LIMIT)  # fmt: skip
    for i, case in enumerate(CASES):
        _check(res.diverged[i], res.diverged_at[i], res.divergence[i], case)


def test_a_shallow_graze_is_located_whatever_the_rounding_at_its_root():
    """p(x) = (1 - a) + 4 a x (1 - x) peaks at 1 (x = 1/2) and ends where it started: on a
    beam just shorter than 1 the member crosses at the first root of p = L, which the
    margin's root search must reach even where rounding leaves the margin a few ulp above
    zero at the polynomial's root."""
    from bbtool.sim.divergence import DivergenceCriterion
    from bbtool.sim.members import _crossings

    rng = np.random.default_rng(1)
    h = np.array([0.05])
    for _ in range(300):
        L, a = 1.0 - rng.uniform(1e-9, 1e-6), rng.uniform(0.3, 0.5)
        y_old = np.array([[1.0 - a], [0.0], [0.0], [0.0]])
        Q = np.zeros((4, 4, 1))
        Q[0, 0, 0], Q[1, 0, 0] = 4 * a / h[0], -4 * a / h[0]  # h Q: 4a x - 4a x^2
        last, crossed = _crossings(DivergenceCriterion(beam_length=L), (np.zeros(1), h, y_old, Q),
                                   y_old, h.copy())  # fmt: skip
        x = 0.5 - math.sqrt((1.0 - L) / (4.0 * a))  # the first root of p = L
        assert crossed.tolist() == [0]
        assert last[0] == pytest.approx(x * h[0], abs=1e-9)
