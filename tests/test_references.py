"""Ball references of bbtool.paper.references against their definitions (sympy, closed forms)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from bbtool.base.errors import BBToolError, InfeasibleManeuverError, ParameterError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.paper.planning import NominalTrajectory, RestToRest
from bbtool.paper.references import (
    Harmonic,
    Reference,
    SampledReference,
    Waypoints,
    as_reference,
)

PLANT = PlantParameters()
RHO = 1.0 + PLANT.J_B / (PLANT.m * PLANT.R**2)
T = sp.Symbol("t", real=True)
GAMMAS = (252, 1050, 1800, 1575, 700, 126)


def psi_of(s):
    """eq. (5) as printed: s^5 (g1 - g2 s + g3 s^2 - g4 s^3 + g5 s^4 - g6 s^5)."""
    return s**5 * sum((-1) ** j * g * s**j for j, g in enumerate(GAMMAS))


def move_expression(r0, r1, t0, t1):
    return r0 + (r1 - r0) * psi_of((T - t0) / sp.Rational(t1 - t0).limit_denominator(10**6))


def sympy_derivatives(expr, t, order):
    """[expr, expr', ...] at t, each derivative that of the one before (sympy's k-th
    derivative of a product by the general Leibniz rule is many times slower)."""
    derivatives = [expr]
    for _ in range(order):
        derivatives.append(sp.diff(derivatives[-1], T))
    return [float(d.subs(T, sp.Float(t, 30))) for d in derivatives]


# -- the protocol -----------------------------------------------------------------------------
def test_nominal_refuses_what_is_not_a_reference():
    with pytest.raises(ParameterError,
                       match="must be a bbtool Maneuver or a bbtool.paper.references"):
        NominalTrajectory(PLANT, object())
    assert isinstance(as_reference(Maneuver()), RestToRest)


def test_a_user_reference_needs_only_derivatives():
    class Ramp(Reference):
        """r* = 0.5 + 0.01 t^3 on [0, 2], at rest outside (not smooth: only for the protocol)."""

        t_i, t_f = 0.0, 2.0

        def derivatives(self, t, order):
            t = np.asarray(t, dtype=float)
            inside = (t >= 0) & (t <= 2)
            c = np.clip(t, 0, 2)
            out = [0.5 + 0.01 * c**3, 0.03 * c**2, 0.06 * c, 0.06 + 0 * c]
            out = [np.where(inside | (k == 0), v, 0.0) for k, v in enumerate(out)]
            return (out + [0 * c] * (order + 1))[: order + 1]

    nominal = NominalTrajectory(PLANT, Ramp())
    # max |r''| = 0.12 at t = 2, arcsin argument rho 0.12 / g
    assert nominal.peak_arcsin_argument == pytest.approx(RHO * 0.12 / PLANT.g, rel=1e-9)
    theta = nominal.state(np.array([1.0]))[2]
    assert theta[0] == pytest.approx(-math.asin(RHO * 0.06 / PLANT.g), rel=1e-12)


# -- rest and waypoints -------------------------------------------------------------------------
@pytest.mark.parametrize("t", [2.0, 2.7, 3.75, 4.9, 5.5])
def test_rest_and_waypoints_follow_eq_5(t):
    expected = sympy_derivatives(move_expression(0.8, 0.3, 2, 5.5), t, 6)
    for reference in (RestToRest(Maneuver()), Waypoints([(2.0, 0.8), (5.5, 0.3)])):
        got = reference.derivatives(t, 6)
        for k in range(5):  # at t_i, t_f the higher derivatives are one-sided
            assert got[k] == pytest.approx(expected[k], rel=1e-10, abs=1e-11 * 10**k)


def test_paper_waypoints_are_the_paper_maneuver():
    t = np.linspace(0.0, 8.0, 1601)
    paper = NominalTrajectory(PLANT, Maneuver())
    waypoints = NominalTrajectory(PLANT, Waypoints([(2.0, 0.8), (5.5, 0.3)]))
    np.testing.assert_array_equal(paper.output_array(t), waypoints.output_array(t))
    assert waypoints.maneuver == Maneuver()  # so eq. (4) applies to it too


def test_waypoint_sequence_against_sympy():
    points = [(1.0, 0.8), (3.0, 0.3), (5.0, 0.6), (6.5, 0.4)]
    reference = Waypoints(points)
    for (t0, r0), (t1, r1) in zip(points[:-1], points[1:], strict=True):
        expr = move_expression(r0, r1, t0, t1)
        for t in np.linspace(t0, t1, 5)[1:-1]:
            got = reference.derivatives(float(t), 6)
            expected = sympy_derivatives(expr, float(t), 6)
            np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)
    # at each waypoint: at R_k with derivatives 1..4 zero; at rest before and after
    for t, r in points:
        values = reference.derivatives(t, 4)
        assert values[0] == pytest.approx(r, abs=1e-15)
        np.testing.assert_allclose(values[1:], 0.0, atol=1e-12)
    vector = reference.derivatives(np.array([0.0, 9.0]), 2)
    np.testing.assert_array_equal(vector[0], [0.8, 0.4])
    np.testing.assert_array_equal(vector[2], [0.0, 0.0])


def test_waypoint_feasibility_names_the_move_and_its_duration():
    with pytest.raises(InfeasibleManeuverError) as info:
        NominalTrajectory(PLANT, Waypoints([(0.0, 0.8), (4.0, 0.3), (4.5, 0.8)]))
    message = str(info.value)
    # the shortest duration of eq. (5) for 0.5 m: sqrt(rho 0.5 max|psi''| / g)
    s = sp.Symbol("s")
    psi2 = sp.diff(psi_of(s), s, 2)
    peak = max(abs(float(psi2.subs(s, z))) for z in sp.solve(sp.diff(psi2, s), s)
               if z.is_real and 0 <= z <= 1)
    shortest = math.sqrt(RHO * 0.5 * peak / PLANT.g)
    assert "waypoint 2" in message and "waypoint 3" in message
    assert f"{shortest:.4g} s" in message


@pytest.mark.parametrize(
    "points, text",
    [
        ([(1.0, 0.8)], "at least two"),
        ([(1.0, 0.8), (1.0, 0.3)], "increase strictly"),
        ([(2.0, 0.8), (1.0, 0.3)], "increase strictly"),
        ([(1.0, 0.8), (2.0, math.nan)], "finite"),
        ([(1.0, 0.8), ("x", 0.3)], "pairs"),
    ],
)
def test_bad_waypoints(points, text):
    with pytest.raises(ParameterError, match=text):
        Waypoints(points)


# -- harmonic ---------------------------------------------------------------------------------
def harmonic_expression(r0, A, P, t0, t1):
    s = (T - t0) / sp.Float(t1 - t0, 30)
    return r0 + A * psi_of(s) * sp.sin(2 * sp.pi * (T - t0) / sp.Float(P, 30))


@pytest.mark.parametrize("t", [2.3, 3.1, 4.4, 5.2])
def test_harmonic_blend_against_sympy(t):
    reference = Harmonic(0.5, 0.1, 2.5, 2.0, 5.5)
    expected = sympy_derivatives(harmonic_expression(0.5, 0.1, 2.5, 2.0, 5.5), t, 8)
    np.testing.assert_allclose(reference.derivatives(t, 8), expected, rtol=1e-9, atol=1e-10)


def test_harmonic_is_the_sinusoid_after_t_f_and_at_rest_before_t_i():
    reference = Harmonic(0.5, 0.1, 2.5, 2.0, 5.5)
    t = np.linspace(5.5, 40.0, 701)
    omega = 2 * np.pi / 2.5
    got = reference.derivatives(t, 4)
    phase = omega * (t - 2.0)
    expected = [0.5 + 0.1 * np.sin(phase), 0.1 * omega * np.cos(phase),
                -0.1 * omega**2 * np.sin(phase), -0.1 * omega**3 * np.cos(phase),
                0.1 * omega**4 * np.sin(phase)]
    for k in range(5):
        np.testing.assert_allclose(got[k], expected[k], rtol=0, atol=1e-13 * omega**k)
    before = reference.derivatives(np.linspace(-3.0, 2.0, 50), 4)
    np.testing.assert_array_equal(before[0], 0.5)
    for k in range(1, 5):
        np.testing.assert_array_equal(before[k], 0.0)


def test_harmonic_is_c5_at_both_ends():
    reference = Harmonic(0.5, 0.1, 2.5, 2.0, 5.5)
    for edge in (2.0, 5.5):
        left = reference.derivatives(edge - 1e-7, 5)
        right = reference.derivatives(edge + 1e-7, 5)
        for k in range(6):
            assert left[k] == pytest.approx(right[k], abs=1e-4 * (1 + abs(right[k])))


def test_harmonic_infeasible_amplitude_says_the_largest():
    P = 1.5
    with pytest.raises(InfeasibleManeuverError) as info:
        NominalTrajectory(PLANT, Harmonic(0.5, 1.0, P, 2.0, 5.5))
    text = str(info.value)
    largest = float(text.split("amplitude must be below ")[1].split(" m")[0])
    # the peak |r''| per unit amplitude, evaluated independently on a fine grid
    t = np.linspace(2.0, 5.5 + P, 200001)
    tau = t - 2.0
    s = np.clip(tau / 3.5, 0, 1)
    omega = 2 * np.pi / P
    p0, p1, p2 = (sp.lambdify(sp.Symbol("s"), sp.diff(psi_of(sp.Symbol("s")), sp.Symbol("s"), k))
                  for k in range(3))
    psi, dpsi, ddpsi = p0(s), p1(s) / 3.5, p2(s) / 3.5**2
    r2 = ddpsi * np.sin(omega * tau) + 2 * dpsi * omega * np.cos(omega * tau) - psi * omega**2 * (
        np.sin(omega * tau))
    expected = PLANT.g / (RHO * np.max(np.abs(r2)))
    assert largest == pytest.approx(expected, rel=1e-3)
    NominalTrajectory(PLANT, Harmonic(0.5, 0.99 * expected, P, 2.0, 5.5))
    with pytest.raises(InfeasibleManeuverError):
        NominalTrajectory(PLANT, Harmonic(0.5, 1.01 * expected, P, 2.0, 5.5))


def test_feasibility_is_checked_after_t_f_too():
    # a slow blend, but the steady sinusoid needs |r''| = A omega^2 > g / rho
    P, A = 1.0, 0.2
    assert RHO * A * (2 * np.pi / P) ** 2 / PLANT.g > 1
    with pytest.raises(InfeasibleManeuverError, match=r"at t = (\d+\.?\d*) s") as info:
        NominalTrajectory(PLANT, Harmonic(0.5, A, P, 2.0, 30.0))
    at = float(str(info.value).split("at t = ")[1].split(" s")[0])
    assert at > 25.0  # where the envelope is (nearly) 1, not at the start


@pytest.mark.parametrize("kwargs, text", [({"period": 0.0}, "positive"),
                                          ({"amplitude": math.inf}, "finite"),
                                          ({"t_i": 3.0, "t_f": 3.0}, "t_f must be greater")])
def test_bad_harmonic(kwargs, text):
    with pytest.raises(ParameterError, match=text):
        Harmonic(**kwargs)


# -- schedules follow the reference -------------------------------------------------------------
@pytest.mark.parametrize(
    "reference",
    [Harmonic(0.5, 0.1, 2.5, 2.0, 5.5), Waypoints([(1.0, 0.8), (3.0, 0.3), (5.0, 0.6)])],
    ids=["harmonic", "waypoints"],
)
def test_schedule_follows_the_reference(reference):
    nominal = NominalTrajectory(PLANT, reference)
    t = np.concatenate([np.linspace(-1.0, 60.0, 3001), [1.0, 3.0, 5.0, 5.5, 8.0, 30.75]])
    exact = nominal.output_array(t)
    table = nominal.schedule
    scale = np.abs(exact).max(axis=0)
    assert np.max(np.abs(table.values(t) - exact) / scale) < 1e-10
    scalar = np.array([table(float(x)) for x in t])
    assert np.max(np.abs(scalar - exact) / scale) < 1e-10


# -- samples ----------------------------------------------------------------------------------
def sine_samples(n=400, noise=0.0, seed=0):
    t = np.linspace(0.0, 10.0, n)
    r = 0.5 + 0.1 * np.sin(2 * t)
    return t, r + noise * np.random.default_rng(seed).standard_normal(n)


def test_samples_spline_recovers_the_derivatives():
    t, r = sine_samples(noise=1e-5)
    reference = SampledReference(t, r)
    assert reference.fit_error < 1e-4
    grid = np.linspace(1.0, 9.0, 81)
    got = reference.derivatives(grid, 4)
    expected = [0.5 + 0.1 * np.sin(2 * grid), 0.2 * np.cos(2 * grid),
                -0.4 * np.sin(2 * grid), -0.8 * np.cos(2 * grid), 1.6 * np.sin(2 * grid)]
    for k, tolerance in enumerate([5e-5, 5e-4, 5e-3, 5e-2, 0.3]):
        np.testing.assert_allclose(got[k], expected[k], atol=tolerance)
    nominal = NominalTrajectory(PLANT, reference)
    assert nominal.peak_arcsin_argument == pytest.approx(RHO * 0.4 / PLANT.g, rel=0.05)


def test_samples_too_rough_and_outside_their_range():
    t, r = sine_samples(noise=0.02)
    with pytest.raises(ParameterError, match="too rough.*fit error"):
        SampledReference(t, r)
    reference = SampledReference(*sine_samples())
    with pytest.raises(ParameterError, match=r"covers \[0, 10\] s only"):
        reference.derivatives(np.array([10.5]), 2)


def test_samples_from_csv(tmp_path):
    t, r = sine_samples(n=200)
    path = tmp_path / "ref.csv"
    path.write_text("t,r\n" + "".join(f"{a:.17g},{b:.17g}\n" for a, b in zip(t, r, strict=True)))
    reference = SampledReference.from_csv(path)
    assert reference.derivatives(5.0, 0)[0] == pytest.approx(0.5 + 0.1 * np.sin(10.0), abs=1e-6)
    bad = tmp_path / "bad.csv"
    for text, message in [("time,pos\n0,1\n", "naming columns 't' and 'r'"),
                          ("t,r\n0,1\n1,x\n", "line 3"),
                          ("", "empty"),
                          ("t,r\n0,1\n0,2\n" + "".join(f"{k},1\n" for k in range(1, 20)),
                           "increase strictly")]:
        bad.write_text(text)
        with pytest.raises(BBToolError, match=message):
            SampledReference.from_csv(bad)
    with pytest.raises(ParameterError, match="cannot read"):
        SampledReference.from_csv(tmp_path / "missing.csv")


@pytest.mark.parametrize("make", [
    lambda: Waypoints([(1.0, 0.8), (3.5, 0.3), (6.0, 0.6), (8.5, 0.4)]),
    lambda: Harmonic(0.5, 0.1, math.pi, 2.0, 5.5),
])
def test_batch_columns_follow_every_segment_and_the_period(make):
    """The per-member evaluation of a table (batch runs) is the table itself: across the
    inner edges of waypoints and in the periodic continuation of a harmonic reference."""
    nominal = NominalTrajectory(PLANT, make())
    table = nominal.schedule
    t = np.concatenate([np.linspace(-1.0, 30.0, 2001), [1.0, 3.5, 5.5, 6.0, 8.5]])
    columns = table.columns(t)
    assert columns.shape == (table.size, t.size)
    np.testing.assert_allclose(columns, table.values(t).T, rtol=0, atol=1e-12)
    exact = np.vstack([nominal.state(t), nominal.torque(t)[None]])
    np.testing.assert_allclose(columns, exact, rtol=0, atol=1e-9)
