"""Invariants under random admissible inputs (hypothesis).

Random plants (ball mass, radius, beam and ball inertia, gravity) and random rest-to-rest
maneuvers inside the feasible region: the duration is drawn as a multiple ("slack") of
:func:`bbtool.paper.references.shortest_feasible_duration`, r_init and r_final have one sign.
For each such case:

* r*(t) meets its boundary conditions and is continuous with its derivatives (C^4 at
  t_i, C^5 at t_f for eq. (5)); theta* and tau* start and end at the equilibrium;
* the frozen-time characteristic polynomials of A - b k^T and A - H c equal their
  targets at random times (paper design);
* the exact LTV designs have their defining property: the transition matrix of the
  closed loop is T(t1)^-1 expm(F (t1 - t0)) T(t0) with F the companion matrix;
* the open-loop energy balance H(t) - H(0) = integral of theta_dot tau dt holds;
* the state feedback brings small initial deviations to the final equilibrium;
* the same inputs give byte-identical output files.

Cases where a design is legitimately singular (:class:`SingularDesignError`: a
denominator or a Silverman-Meadows determinant vanishes along the nominal) are assumed
away with ``assume``; so are, for the LTV property, cases whose transformation T(t) is
so ill-conditioned (smallest |det| below 1e-3 of the largest along the maneuver) that
no integration tolerance can check it.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from bbtool.base.errors import SingularDesignError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.base.schedule import Schedule
from bbtool.cli import build_parser, main
from bbtool.design.feedback import StateFeedback, controller_canonical_rows
from bbtool.design.observer import ObserverGains, observer_canonical_columns
from bbtool.paper.ltv import OUTPUT_ROW, BallBeamLTV, input_vector, state_matrix
from bbtool.paper.model import state_derivative, total_energy
from bbtool.paper.planning import NominalTrajectory, shortest_feasible_duration
from bbtool.paper.silverman import controllability_matrix, observability_matrix
from bbtool.studies.scenarios import Scenario, run_scenario

SETTINGS = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much]
)


# -- strategies ----------------------------------------------------------------------------
@st.composite
def plants(draw):
    m = draw(st.floats(0.03, 0.6))
    R = draw(st.floats(0.008, 0.04))
    return PlantParameters(
        m=m,
        R=R,
        J=draw(st.floats(2e-3, 5e-2)),
        J_B=0.4 * m * R**2 * draw(st.floats(0.5, 1.5)),  # about a solid sphere
        g=draw(st.floats(5.0, 15.0)),
        beam_length=3.0,  # longer than every maneuver of cases() (|r| <= 1.8 m) needs
    )


@st.composite
def cases(draw, slack=(1.5, 4.0), smoothness=False):
    """(plant, maneuver): a feasible rest-to-rest maneuver on one side of r = 0."""
    plant = draw(plants())
    sign = draw(st.sampled_from([1.0, -1.0]))
    start = draw(st.floats(0.05, 1.0))
    step = draw(st.floats(0.01, 0.8)) * draw(st.sampled_from([1.0, -1.0]))
    if not 0.05 <= start + step <= 1.8:
        step = -step
    assume(0.05 <= start + step <= 1.8)
    r_init, r_final = sign * start, sign * (start + step)
    t_i = draw(st.floats(0.0, 3.0))
    n = draw(st.one_of(st.none(), st.integers(2, 6))) if smoothness else None
    unit = Maneuver(r_init=r_init, r_final=r_final, t_i=0.0, t_f=1.0, smoothness=n)
    duration = shortest_feasible_duration(plant, unit) * draw(st.floats(*slack))
    maneuver = unit.replace(t_i=t_i, t_f=t_i + duration)
    return plant, maneuver


@st.composite
def pole_sets(draw, low=-8.0, high=-0.5):
    """4 poles strictly in the LHP: reals and conjugate pairs."""
    poles: list[complex] = []
    while len(poles) < 4:
        if len(poles) <= 2 and draw(st.booleans()):
            re_, im_ = draw(st.floats(low, high)), draw(st.floats(0.1, 4.0))
            poles += [complex(re_, im_), complex(re_, -im_)]
        else:
            poles.append(draw(st.floats(low, high)))
    return tuple(draw(st.permutations(poles)))


def design(kind, nominal, poles, name):
    """The design, or assume() it away when it is legitimately singular (the gain bound is
    lifted: large gains still have their defining property)."""
    try:
        return kind(nominal, poles, name, math.inf)
    except SingularDesignError:
        assume(False)


# -- the nominal trajectory ----------------------------------------------------------------
@SETTINGS
@given(case=cases(smoothness=True))
def test_r_star_meets_its_boundary_conditions_and_is_smooth(case):
    plant, mv = case
    nominal = NominalTrajectory(plant, mv)
    ball, T, dr = nominal.ball, mv.duration, mv.distance
    n = mv.smoothness
    continuous_at_start = 4 if n is None else n  # eq. (5): psi^(1..4)(0) = 0
    continuous_at_end = 5 if n is None else n  # eq. (5): psi^(1..5)(1) = 0
    order = continuous_at_end + 1
    start, end = ball.derivatives(mv.t_i, order), ball.derivatives(mv.t_f, order)
    assert start[0] == mv.r_init
    assert end[0] == pytest.approx(mv.r_final, abs=4e-16 * max(1.0, abs(mv.r_final)))
    s = np.linspace(0.0, 1.0, 2001)
    scale = [abs(dr) / T**k * np.abs(ball.psi.deriv(k)(s) if k else ball.psi(s)).max()
             for k in range(order + 1)]
    for k in range(1, continuous_at_start + 1):
        assert abs(start[k]) <= 1e-12 * scale[k], (k, start[k])
    for k in range(1, continuous_at_end + 1):
        assert abs(end[k]) <= 1e-9 * scale[k], (k, end[k])
    # the first derivative that does not vanish really jumps: the conditions are sharp
    assert abs(start[continuous_at_start + 1]) > 1e-3 * scale[continuous_at_start + 1]
    # continuity across t_i and t_f: one-sided values agree, up to the first derivative
    # that jumps times the step (r^(k)(t_i + eps) ~ r^(k+1)(t_i+) eps)
    eps = 1e-10 * T
    for at, inside, smooth in ((mv.t_i, mv.t_i + eps, continuous_at_start),
                               (mv.t_f, mv.t_f - eps, continuous_at_end)):
        outside = at - eps if at == mv.t_i else at + eps
        a, b = ball.derivatives(outside, smooth), ball.derivatives(inside, smooth)
        for k in range(smooth + 1):
            assert abs(a[k] - b[k]) <= 1e-6 * scale[k] + 1e-15, (at, k, a[k], b[k])
    # monotone between the ends: psi maps [0, 1] onto [0, 1] (up to the rounding noise of
    # psi's monomial coefficients, which cancel near s = 1)
    t = np.linspace(mv.t_i, mv.t_f, 201)
    r = ball(t)
    assert np.all(np.diff(r) * np.sign(dr) >= -1e-12 * abs(dr))
    # theta* and tau* start and end at the equilibrium theta = 0, tau = m g r (at t_i and
    # t_f themselves only if r* is C^4 there: tau* involves the 4th derivative of r*)
    ends = [(mv.t_i - 0.5, mv.r_init), (mv.t_f + 0.5, mv.r_final)]
    if continuous_at_start >= 4:
        ends += [(mv.t_i, mv.r_init), (mv.t_f, mv.r_final)]
    for when, r_end in ends:
        _, theta, tau = nominal.derivatives(float(when), 2)
        assert abs(theta[0]) <= 1e-12 and abs(theta[1]) <= 1e-9
        assert tau[0] == pytest.approx(plant.m * plant.g * r_end, rel=1e-9)
    # ... and theta* = -arcsin(c r*'') is continuous with as many derivatives as r*'' at t_i
    order = min(continuous_at_start - 2, 2)
    (_, th_a, _), (_, th_b, _) = (nominal.derivatives(x, order) for x in (mv.t_i - eps,
                                                                           mv.t_i + eps))
    theta_scale = plant.inertia_ratio / plant.g * np.array(scale[2:3 + order])
    assert np.all(np.abs(np.subtract(th_a, th_b)) <= 1e-5 * theta_scale + 1e-15)


# -- frozen-time pole placement (paper design) ---------------------------------------------
def check_characteristic_polynomial(M, coefficients):
    """det(lambda I - M) = lambda^4 + c_3 lambda^3 + ... + c_0, to rounding of M's size."""
    target = np.concatenate([[1.0], coefficients[::-1]])
    got = np.real(np.poly(M))
    size = max(1.0, np.abs(M).max(), np.abs(coefficients).max() ** 0.25)
    tolerance = 1e-9 * size ** np.arange(5)
    assert np.all(np.abs(got - target) <= tolerance), (got, target)


@SETTINGS
@given(case=cases(), poles=pole_sets(), observer_poles=pole_sets(-12.0, -1.0),
       u=st.lists(st.floats(-0.2, 1.2), min_size=3, max_size=3))
def test_frozen_time_polynomials_equal_their_targets(case, poles, observer_poles, u):
    plant, mv = case
    nominal = NominalTrajectory(plant, mv)
    feedback = design(StateFeedback, nominal, poles, "paper")
    observer = design(ObserverGains, nominal, observer_poles, "paper")
    t = mv.t_i + mv.duration * np.asarray(u)
    A, b = state_matrix(nominal, t), input_vector(nominal, t)
    k, H = feedback.gains(t), observer.gains(t)
    for i in range(len(t)):
        check_characteristic_polynomial(A[i] - np.outer(b[i], k[i]), feedback.gamma)
        check_characteristic_polynomial(A[i] - np.outer(H[i], OUTPUT_ROW), observer.beta)


# -- exact LTV pole placement --------------------------------------------------------------
def tabulated_A_b(nominal):
    """A(t), b(t) as a verified table (1e-11), so that integrating them is fast."""
    def values(t):
        return np.concatenate(
            [state_matrix(nominal, t).reshape(-1, 16), input_vector(nominal, t)], axis=1
        )

    table = Schedule.build(values, nominal.maneuver)
    return lambda t: (table(t)[:16].reshape(4, 4), table(t)[16:])


def transition_matrix(closed_loop, t0, t1):
    def rhs(t, y):
        return (closed_loop(t) @ y.reshape(4, 4)).ravel()

    sol = solve_ivp(rhs, (t0, t1), np.eye(4).ravel(), method="DOP853", rtol=1e-11, atol=1e-12)
    assert sol.success
    return sol.y[:, -1].reshape(4, 4)


def well_conditioned(det_values) -> bool:
    det_values = np.abs(det_values)
    return det_values.min() > 1e-3 * det_values.max()


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(case=cases(slack=(2.0, 6.0)), poles=pole_sets(-4.0, -0.5),
       u=st.tuples(st.floats(0.0, 0.5), st.floats(0.1, 0.5)))
def test_ltv_state_design_has_its_defining_property(case, poles, u):
    plant, mv = case
    nominal = NominalTrajectory(plant, mv)
    feedback = design(StateFeedback, nominal, poles, "ltv")
    model = BallBeamLTV(nominal)
    grid = np.linspace(mv.t_i, mv.t_f, 401)
    A_d, b_d = model.derivatives(grid, 3)
    assume(well_conditioned(np.linalg.det(controllability_matrix(A_d, b_d))))
    A_b = tabulated_A_b(nominal)

    def closed(t):
        A, b = A_b(t)
        return A - np.outer(b, feedback.schedule(t))

    t0 = mv.t_i + u[0] * mv.duration
    t1 = t0 + u[1] * mv.duration
    phi = transition_matrix(closed, t0, t1)
    F = np.eye(4, k=1)
    F[-1, :] = -feedback.gamma
    T0, T1 = (controller_canonical_rows(model, t)[0, :4] for t in (t0, t1))
    expected = np.linalg.solve(T1, expm(F * (t1 - t0)) @ T0)
    np.testing.assert_allclose(phi, expected, rtol=1e-5, atol=1e-7 * np.abs(expected).max())


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(case=cases(slack=(2.0, 6.0)), poles=pole_sets(-8.0, -1.0),
       u=st.tuples(st.floats(0.0, 0.5), st.floats(0.1, 0.5)))
def test_ltv_observer_design_has_its_defining_property(case, poles, u):
    plant, mv = case
    nominal = NominalTrajectory(plant, mv)
    observer = design(ObserverGains, nominal, poles, "ltv")
    model = BallBeamLTV(nominal)
    grid = np.linspace(mv.t_i, mv.t_f, 401)
    O = observability_matrix(model.A_derivatives(grid, 2), model.c_derivatives(grid, 3))
    assume(well_conditioned(np.linalg.det(O)))
    A_b = tabulated_A_b(nominal)

    def closed(t):
        return A_b(t)[0] - np.outer(observer.schedule(t), OUTPUT_ROW)

    t0 = mv.t_i + u[0] * mv.duration
    t1 = t0 + u[1] * mv.duration
    phi = transition_matrix(closed, t0, t1)
    G = np.eye(4, k=1)
    G[:, 0] = -observer.beta[::-1]
    S0, S1 = (observer_canonical_columns(model, t)[0, :, 3::-1] for t in (t0, t1))
    expected = S1 @ expm(G * (t1 - t0)) @ np.linalg.inv(S0)
    np.testing.assert_allclose(phi, expected, rtol=1e-5, atol=1e-7 * np.abs(expected).max())


@settings(max_examples=20, deadline=None)
@given(case=cases(slack=(1.2, 6.0)), name=st.sampled_from(["paper", "ltv"]))
def test_accepted_designs_do_not_vanish_between_the_check_points(case, name):
    """The singularity checks (check_nonsingular for the paper's design, uniform_rank for
    the LTV design) miss no zero that an 80001-point grid sees.  The gain bound is lifted:
    it is not what this test is about."""
    plant, mv = case
    nominal = NominalTrajectory(plant, mv)
    try:
        StateFeedback(nominal, design=name, max_gain=math.inf)
    except SingularDesignError:
        assume(False)
    t = np.linspace(mv.t_i, mv.t_f, 80001)
    if name == "paper":
        from bbtool.design.feedback import state_design_denominator
        from bbtool.paper.ltv import linearization_entries

        values = state_design_denominator(linearization_entries(nominal, t))
    else:
        A_d, b_d = BallBeamLTV(nominal).derivatives(t, 3)
        values = np.linalg.det(controllability_matrix(A_d, b_d))
    assert np.all(np.sign(values) == np.sign(values[0]))


# -- the plant: energy balance -------------------------------------------------------------
@SETTINGS
@given(case=cases(), deviation=st.tuples(st.floats(-0.02, 0.02), st.floats(-0.1, 0.1),
                                         st.floats(-0.02, 0.02), st.floats(-0.1, 0.1)),
       wiggle=st.tuples(st.floats(0.0, 0.05), st.floats(0.5, 8.0)))
def test_open_loop_energy_balance(case, deviation, wiggle):
    """H(t) - H(0) = integral_0^t theta_dot tau dt, driven by tau*(t) plus a sinusoid."""
    plant, mv = case
    nominal = NominalTrajectory(plant, mv)
    table = nominal.schedule
    amplitude, frequency = wiggle

    def torque(t):
        return table(t)[4] * (1.0 + amplitude * math.sin(frequency * t))

    def rhs(t, z):
        tau = torque(t)
        return [*state_derivative((z[0], z[1], z[2], z[3]), tau, plant), z[3] * tau]

    def falls(t, z):  # stop before the beam reaches the vertical
        return 1.2 - abs(z[2])

    falls.terminal = True
    x0 = nominal.state(0.0) + np.asarray(deviation)
    horizon = mv.t_f + 1.0
    sol = solve_ivp(rhs, (0.0, horizon), [*x0, 0.0], method="DOP853", rtol=1e-11,
                    atol=1e-13, dense_output=True, events=falls)
    assert sol.success
    t = np.linspace(0.0, sol.t[-1], 41)
    z = sol.sol(t)
    energy = total_energy(z[:4], plant) - total_energy(x0, plant)
    work = z[4]
    scale = max(np.abs(work).max(), np.abs(total_energy(z[:4], plant)).max(), 1e-12)
    assert np.abs(work).max() > 0.0
    np.testing.assert_allclose(energy, work, rtol=0, atol=1e-8 * scale)


# -- the closed loop: convergence ----------------------------------------------------------
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(case=cases(slack=(2.0, 5.0)),
       deviation=st.tuples(st.floats(-0.02, 0.02), st.floats(-0.02, 0.02),
                           st.floats(-0.02, 0.02), st.floats(-0.05, 0.05)),
       poles=st.sampled_from([(-2.0,) * 4, (-1.5, -2.0, -2.5, -3.0), (-2 + 1j, -2 - 1j, -3, -3)]))
def test_state_feedback_converges_from_small_deviations(case, deviation, poles):
    """The paper's design (section 4.1) reaches the final equilibrium (r_final, 0, 0, 0).

    Only the frozen-time design of the paper: the exact LTV design, though its linear
    closed loop is exactly the target one, has gains that can reach 1e5..1e7 right after
    t_i (it differentiates r* up to order 9, which eq. (5) makes huge for short maneuvers)
    and then does not converge for the nonlinear plant; see the report of the issue.
    """
    plant, mv = case
    nominal = NominalTrajectory(plant, mv)
    design(StateFeedback, nominal, poles, "paper")
    x0 = nominal.state(0.0) + np.asarray(deviation)
    scenario = Scenario(controller="state", plant=plant, maneuver=mv, t_end=mv.t_f + 12.0,
                        samples=121, poles=poles, x0=tuple(x0))
    resp = run_scenario(scenario)
    assert not resp.diverged, resp.divergence
    out = resp.outputs
    error = np.array([out[k] - out[ref] for k, ref in (("r", "r_ref"), ("r_dot", "r_ref_dot"),
                                                       ("theta", "theta_ref"),
                                                       ("theta_dot", "theta_ref_dot"))])
    assert out["r_ref"][-1] == pytest.approx(mv.r_final) and out["theta_ref"][-1] == 0.0
    size = np.linalg.norm(error, axis=0)
    assert size[-1] <= 1e-4 * size.max() + 1e-9, (size[-1], size.max())
    assert abs(out["r"][-1] - mv.r_final) < 1e-4 and abs(out["theta"][-1]) < 1e-4
    # the last 4 s: the error keeps shrinking, down to the integration tolerance
    late = resp.time >= resp.time[-1] - 4.0
    assert size[late][-1] <= 0.1 * size[late][0] + 1e-9


# -- determinism ---------------------------------------------------------------------------
def available(subcommand: str) -> bool:
    parser = build_parser()
    (action,) = [a for a in parser._actions if hasattr(a, "choices") and a.dest == "command"]
    return subcommand in action.choices


def options(plant: PlantParameters, mv: Maneuver) -> list[str]:
    values = {"--m": plant.m, "--R": plant.R, "--J": plant.J, "--JB": plant.J_B,
              "--g": plant.g, "--beam-length": plant.beam_length,
              "--r-init": mv.r_init, "--r-final": mv.r_final,
              "--t-i": mv.t_i, "--t-f": mv.t_f, "--t-end": mv.t_f + 1.0}
    return [item for flag, value in values.items() for item in (flag, repr(value))]


COMMANDS = {
    "plan": ["plan", "--samples", "41"],
    "rank": ["rank", "--samples", "41"],
    "gains": ["gains", "--samples", "41", "--design", "ltv", "--max-gain", "inf"],
    "simulate": ["simulate", "--controller", "output", "--samples", "21"],
    "sweep": ["sweep", "--controller", "state", "--r0", "-0.02", "0.02", "2",
              "--theta0", "-0.02", "0.02", "2"],
}


# What makes two runs differ (memory left uninitialised, iteration in hash order, a cache
# that changes the second run, a clock or an unseeded generator) does not depend on the
# plant or the maneuver: three cases per subcommand (each runs it twice; an ltv gains run
# costs 1-2 s) are as likely to show it as six.
@settings(max_examples=3, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=cases(slack=(2.0, 5.0)))
@pytest.mark.parametrize("subcommand", sorted(COMMANDS))
def test_the_same_inputs_give_byte_identical_files(tmp_path, capsys, subcommand, case):
    assert available(subcommand), f"bbtool {subcommand} is not a subcommand"
    plant, mv = case
    argv = [*COMMANDS[subcommand], *options(plant, mv)]
    if subcommand == "simulate":  # start near the nominal so that the run converges
        x0 = NominalTrajectory(plant, mv).state(0.0) + np.array([0.01, 0.0, 0.01, 0.0])
        argv += ["--x0", *map(repr, x0.tolist())]
    files = []
    for attempt in range(2):
        path = tmp_path / f"{subcommand}-{attempt}.csv"
        code = main([*argv, "--out", str(path)])
        err = capsys.readouterr().err
        if code == 2 and "design is singular" in err:  # legitimately singular
            assume(False)
        if code == 2 and "simulation diverged" in err:  # a maneuver too hard for the loop
            assume(False)
        assert code in (0, 1), err
        files.append(path.read_bytes())
        os.remove(path)
    assert files[0] == files[1]
    assert files[0].startswith(b"t,") and files[0].count(b"\n") >= 3
