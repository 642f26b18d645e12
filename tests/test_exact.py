"""Exact angle planning of eq. (3)-(4), bbtool.paper.exact.

The references here share no code with bbtool.paper.exact: r*(t) is rebuilt from the printed
gammas of eq. (5), the right-hand side of eq. (4) from the plant's fields, and the
reference solution is a fixed-step RK4 integration of eq. (4) from t_i.
"""

import math

import numpy as np
import pytest
from numpy.polynomial import Polynomial
from scipy.integrate import cumulative_trapezoid, quad

from bbtool.base.errors import InfeasibleManeuverError, ParameterError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.paper.exact import exact_angle, exact_angle_rate, solve_exact_angle
from bbtool.paper.planning import NominalTrajectory

PLANT = PlantParameters()
PAPER = Maneuver()
GAMMAS = (252.0, 1050.0, 1800.0, 1575.0, 700.0, 126.0)
GRID = np.linspace(0.0, 8.0, 1601)
#: psi of eq. (5) as printed, s^5 (g1 - g2 s + ... - g6 s^5), and the textbook cubic and
#: quintic rest-to-rest splines (Maneuver.smoothness = 1, 2).
PSI = {
    None: Polynomial([0.0] * 5 + [(-1) ** j * g for j, g in enumerate(GAMMAS)]),
    1: Polynomial([0.0, 0.0, 3.0, -2.0]),
    2: Polynomial([0.0, 0.0, 0.0, 10.0, -15.0, 6.0]),
}


def reference_r(mv: Maneuver, t):
    """(r*, r*'') of eq. (5) on the whole time axis."""
    psi = PSI[mv.smoothness]
    t = np.asarray(t, dtype=float)
    s = np.clip((t - mv.t_i) / mv.duration, 0.0, 1.0)
    inside = (t >= mv.t_i) & (t <= mv.t_f)
    r = mv.r_init + mv.distance * psi(s)
    r_ddot = np.where(inside, mv.distance * psi.deriv(2)(s) / mv.duration**2, 0.0)
    return r, r_ddot


def reference_F(plant: PlantParameters, mv: Maneuver, t, theta):
    """F of eq. (4): (m g sin(theta) + (J_B/R^2 + m) r*'') / (m r*)."""
    r, r_ddot = reference_r(mv, t)
    m = plant.m
    return (m * plant.g * np.sin(theta) + (plant.J_B / plant.R**2 + m) * r_ddot) / (m * r)


def rk4_reference(plant: PlantParameters, mv: Maneuver, h: float, t_end: float):
    """Fixed-step classical RK4 on eq. (4) from theta(t_i) = 0, on the grid t_i + k h."""
    n = int(round((t_end - mv.t_i) / h))
    t_half = mv.t_i + 0.5 * h * np.arange(2 * n + 1)
    r, r_ddot = reference_r(mv, t_half)
    m = plant.m
    a = ((plant.J_B / plant.R**2 + m) * r_ddot / (m * r)).tolist()
    b = (plant.g / r).tolist()

    def f(j, theta):
        F = b[j] * math.sin(theta) + a[j]
        return -math.copysign(math.sqrt(abs(F)), F)

    theta, out = 0.0, [0.0]
    for k in range(n):
        j = 2 * k
        k1 = f(j, theta)
        k2 = f(j + 1, theta + 0.5 * h * k1)
        k3 = f(j + 1, theta + 0.5 * h * k2)
        k4 = f(j + 2, theta + h * k3)
        theta += h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
        out.append(theta)
    return t_half[::2], np.array(out)


@pytest.fixture(scope="module")
def paper():
    return solve_exact_angle(PLANT, PAPER, GRID)


# -- (a) convergence -------------------------------------------------------------------------
def test_refining_the_tolerances_changes_theta_by_far_less_than_1e_7(paper):
    loose = exact_angle(PLANT, PAPER, GRID, rtol=1e-8, atol=1e-10)
    tight = exact_angle(PLANT, PAPER, GRID, rtol=1e-12, atol=1e-14)
    d_loose = np.max(np.abs(loose - tight))
    d_default = np.max(np.abs(paper.theta - tight))
    # measured: 8e-10 and 2e-11 rad
    assert d_loose < 1e-8
    assert d_default < 1e-9
    assert d_default < d_loose


@pytest.mark.parametrize(
    "maneuver",
    [PAPER, PAPER.replace(t_f=9.0), PAPER.replace(r_init=0.3, r_final=0.8)],
    ids=["paper", "slow-T7", "outward"],
)
def test_independent_rk4_reference_converges_to_the_solution(maneuver):
    errors = []
    for h in (2e-4, 1e-4):
        t, reference = rk4_reference(PLANT, maneuver, h, maneuver.t_f + 1.0)
        errors.append(np.max(np.abs(exact_angle(PLANT, maneuver, t) - reference)))
    # measured: 1.4e-7 and 3.4e-8 rad (RK4 is second order on this non-smooth RHS)
    assert errors[1] < 1e-6
    assert errors[1] < errors[0] / 3.0  # the reference converges to our solution


def test_smoothness_2_has_no_start_window_and_still_matches_rk4():
    # psi'' of the quintic vanishes at t_i but psi''' does not: theta* leaves the manifold
    mv = PAPER.replace(smoothness=2)
    result = solve_exact_angle(PLANT, mv, np.array([3.0]))
    assert result.segments[0][0] == "lsoda"
    t, reference = rk4_reference(PLANT, mv, 1e-4, mv.t_f - 0.01)
    assert np.max(np.abs(exact_angle(PLANT, mv, t) - reference)) < 1e-6


def test_diagnostics(paper):
    kinds = [kind for kind, _, _ in paper.segments]
    assert kinds == ["manifold", "lsoda", "manifold"]
    assert paper.manifold_error_bound < 1e-10
    assert 0 < paper.nfev < 10_000
    assert paper.settle_time == pytest.approx(PAPER.t_f, abs=1e-6)


def test_deterministic(paper):
    again = solve_exact_angle(PLANT, PAPER, GRID)
    np.testing.assert_array_equal(again.theta, paper.theta)
    np.testing.assert_array_equal(again.theta_dot, paper.theta_dot)


def test_continuous_across_segment_boundaries():
    boundaries = [b for _, a, b in solve_exact_angle(PLANT, PAPER, GRID).segments]
    for tb in boundaries:
        t = np.array([tb - 1e-7, tb, tb + 1e-7])
        theta = exact_angle(PLANT, PAPER, t)
        assert np.max(np.abs(np.diff(theta))) < 1e-8


def test_fast_enough():
    import time

    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        exact_angle(PLANT, PAPER, np.linspace(0.0, 8.0, 1001))
        best = min(best, time.perf_counter() - start)
    assert best < 0.5  # measured ~0.025 s


# -- (b) eq. (3)/(4) pointwise ---------------------------------------------------------------
def test_theta_dot_satisfies_eq_4_at_theta(paper):
    F = reference_F(PLANT, PAPER, GRID, paper.theta)
    # eq. (4) squared, theta' |theta'| = -F: free of the square root's amplification of
    # rounding at F ~ 0; and the sign rule itself where it is not decided by rounding
    np.testing.assert_allclose(paper.theta_dot * np.abs(paper.theta_dot), -F, rtol=0, atol=1e-10)
    clear = np.abs(F) > 1e-8
    assert np.all(np.sign(paper.theta_dot[clear]) == -np.sign(F[clear]))
    np.testing.assert_allclose(
        exact_angle_rate(PLANT, PAPER, GRID, paper.theta), paper.theta_dot, rtol=0, atol=1e-12
    )


def test_eq_3_holds_where_theta_decreases_and_in_absolute_value_elsewhere(paper):
    r, r_ddot = reference_r(PAPER, GRID)
    m = PLANT.m
    lhs = m * r * paper.theta_dot**2
    rhs = m * PLANT.g * np.sin(paper.theta) + (PLANT.J_B / PLANT.R**2 + m) * r_ddot
    falling, rising = paper.theta_dot < -1e-3, paper.theta_dot > 1e-3
    assert falling.sum() > 100 and rising.sum() > 100
    # [N]; lhs peaks at 1.6e-3 N
    np.testing.assert_allclose(lhs[falling], rhs[falling], rtol=1e-8, atol=1e-13)
    np.testing.assert_allclose(lhs[rising], -rhs[rising], rtol=1e-8, atol=1e-13)  # |eq. (3)|


def test_theta_dot_is_the_derivative_of_theta():
    t = np.linspace(PAPER.t_i, PAPER.t_f + 0.5, 40001)
    result = solve_exact_angle(PLANT, PAPER, t)
    integral = cumulative_trapezoid(result.theta_dot, t, initial=0.0)
    assert np.max(np.abs(result.theta - integral)) < 1e-8  # measured 1.1e-9


# -- (c) rest before t_i, and after t_f ------------------------------------------------------
def test_zero_before_t_i_and_after_t_f(paper):
    before = GRID <= PAPER.t_i
    assert np.all(paper.theta[before] == 0.0) and np.all(paper.theta_dot[before] == 0.0)
    after = GRID >= PAPER.t_f + 1e-3
    assert np.all(paper.theta[after] == 0.0) and np.all(paper.theta_dot[after] == 0.0)
    # tends to 0: |theta*| decreases monotonically over the last 0.5 s, like (t_f - t)^4
    near_end = (GRID > PAPER.t_f - 0.5) & (GRID <= PAPER.t_f)
    assert np.all(np.diff(np.abs(paper.theta[near_end])) < 0.0)
    ends = exact_angle(PLANT, PAPER, [PAPER.t_f - 0.1, PAPER.t_f - 0.01, PAPER.t_f])
    assert 1e-6 < abs(ends[0]) < 1e-4 and abs(ends[1]) < 1e-8 and abs(ends[2]) < 1e-12


def test_release_after_t_f_reaches_zero_in_finite_time_and_stays():
    # the cubic psi: r*'' jumps to 0 at t_f with the beam still tilted
    mv = PAPER.replace(smoothness=1)
    theta_f = exact_angle(PLANT, mv, [mv.t_f])[0]
    t = np.linspace(mv.t_f, mv.t_f + 0.2, 2001)[1:]
    result = solve_exact_angle(PLANT, mv, t)
    assert theta_f < -0.01
    k = PLANT.g / mv.r_final
    # time to 0 of theta' = -sign(theta) sqrt(k |sin(theta)|), by quadrature in u = sqrt(|theta|)
    u_f = math.sqrt(-theta_f)
    to_zero = 2.0 / math.sqrt(k) * quad(lambda u: u / math.sqrt(math.sin(u * u)), 0.0, u_f)[0]
    assert result.settle_time - mv.t_f == pytest.approx(to_zero, rel=1e-8)
    moving = t < result.settle_time
    assert np.all(np.diff(result.theta[moving]) > 0.0) and np.all(result.theta[moving] < 0.0)
    assert np.all(result.theta[~moving] == 0.0)
    F = reference_F(PLANT, mv, t[moving], result.theta[moving])
    np.testing.assert_allclose(result.theta_dot[moving], np.sqrt(-F), rtol=1e-9)


# -- (d) exact vs approximate ------------------------------------------------------------------
def test_exact_and_approximate_angles_agree_closely_for_the_paper_maneuver(paper):
    table = NominalTrajectory(PLANT, PAPER).table(GRID)
    theta_a = table["theta_ref"]
    difference = np.max(np.abs(paper.theta - theta_a))
    peak = np.max(np.abs(theta_a))
    assert peak == pytest.approx(0.0646, abs=1e-4)
    # measured: 1.50e-3 rad, 2.3 % of the peak angle
    assert 1.0e-3 < difference < 2.0e-3
    assert difference / peak < 0.03
    # to leading order the lag is the neglected centripetal force over the weight
    lag = np.max(table["centripetal_force"]) / (PLANT.m * PLANT.g)
    assert difference == pytest.approx(lag, rel=0.1)


def test_difference_shrinks_like_T_to_the_minus_6_when_slowing_down():
    differences = []
    for T in (3.5, 7.0, 14.0):
        mv = PAPER.replace(t_f=PAPER.t_i + T)
        t = np.linspace(mv.t_i, mv.t_f, 2001)
        theta_a = NominalTrajectory(PLANT, mv).table(t)["theta_ref"]
        differences.append(np.max(np.abs(exact_angle(PLANT, mv, t) - theta_a)))
    exponents = [math.log2(differences[i] / differences[i + 1]) for i in range(2)]
    # theta_a* ~ T^-2, the centripetal lag (r/g) theta_a*'^2 ~ T^-6; measured 6.00, 6.00
    for p in exponents:
        assert 5.8 < p < 6.2


# -- mirror image for r* < 0 -------------------------------------------------------------------
def test_negative_positions_give_the_mirror_image(paper):
    mirrored = solve_exact_angle(PLANT, PAPER.replace(r_init=-0.8, r_final=-0.3), GRID)
    np.testing.assert_array_equal(mirrored.theta, -paper.theta)
    np.testing.assert_array_equal(mirrored.theta_dot, -paper.theta_dot)


def test_constant_position_is_the_equilibrium():
    result = solve_exact_angle(PLANT, PAPER.replace(r_final=0.8), GRID)
    assert np.all(result.theta == 0.0) and np.all(result.theta_dot == 0.0)


# -- (e) refusals ----------------------------------------------------------------------------------
@pytest.mark.parametrize("r_init, r_final", [(0.8, -0.3), (-0.2, 0.5), (0.8, 0.0), (0.0, 0.3)])
def test_refuses_a_maneuver_through_the_origin(r_init, r_final):
    with pytest.raises(InfeasibleManeuverError) as info:
        exact_angle(PLANT, PAPER.replace(r_init=r_init, r_final=r_final), GRID)
    message = str(info.value)
    assert "eq. (4) divides by r*" in message
    assert "origin" in message and "excludes" in message
    assert "non-zero" in message and "same sign" in message
    assert isinstance(info.value, ValueError)


def test_refuses_a_maneuver_too_fast_for_eq_6():
    with pytest.raises(InfeasibleManeuverError, match="t_f - t_i must exceed"):
        exact_angle(PLANT, PAPER.replace(t_f=PAPER.t_i + 0.5), GRID)


@pytest.mark.parametrize(
    "t, fragment",
    [
        ([], "non-empty"),
        ([[0.0, 1.0], [2.0, 3.0]], "1-D"),
        ([0.0, np.nan, 1.0], "finite"),
        ([0.0, np.inf], "finite"),
        ([0.0, 2.0, 1.0], "sorted"),
        (["a", "b"], "times in seconds"),
    ],
)
def test_refuses_bad_times(t, fragment):
    with pytest.raises(ParameterError, match=fragment):
        exact_angle(PLANT, PAPER, t)


@pytest.mark.parametrize("name, value", [("rtol", 0.0), ("atol", -1e-9), ("rtol", math.nan)])
def test_refuses_bad_tolerances(name, value):
    with pytest.raises(ParameterError, match=name):
        exact_angle(PLANT, PAPER, GRID, **{name: value})


def test_accepts_a_scalar_time_and_unsorted_duplicates_are_fine():
    assert exact_angle(PLANT, PAPER, 3.0).shape == (1,)
    theta = exact_angle(PLANT, PAPER, [3.0, 3.0, 4.0])
    assert theta[0] == theta[1] != 0.0
