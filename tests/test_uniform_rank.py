"""Tests of the uniform rank verdict (bbtool.paper.silverman.uniform_rank) and its users.

Textbook systems with determinants known in closed form (zeros where the hand computation
in each docstring puts them), and the ball and beam, where an independent 40-digit
evaluation of the Silverman-Meadows matrices (sympy Jacobian of eq. (2), chain-rule
derivatives, mpmath) confirms the sign changes that bbtool locates.
"""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest

from bbtool.base.errors import ParameterError, SingularDesignError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.cli import main
from bbtool.design.feedback import StateFeedback
from bbtool.design.observer import ObserverGains
from bbtool.paper.ltv import BallBeamLTV
from bbtool.paper.planning import NominalTrajectory
from bbtool.paper.silverman import SympyLTV, uniform_rank, uniform_ranks

sympy = pytest.importorskip("sympy", reason="needs the 'test' extra")
mpmath = pytest.importorskip("mpmath", reason="needs the 'test' extra")

T = sympy.symbols("t", real=True)


def ramp_model(beta, c=None):
    """A = 0, b = (1, beta(t)): p_1 = -b' = (0, -beta'), so det Q_c = -beta'(t).
    With c = (1, beta): o_1 = c' = (0, beta'), det Q_o = beta'(t)."""
    return SympyLTV(A=[[0, 0], [0, 0]], b=[1, beta], c=[1, beta] if c is None else c, t=T)


# -- textbook systems -------------------------------------------------------------------------
def test_simple_zeros_are_all_located():
    """beta = -cos t: det Q_c = -sin t vanishes at pi, 2 pi, 3 pi on [0.5, 10]."""
    model = ramp_model(-sympy.cos(T))
    for kind in ("controllability", "observability"):
        verdict = uniform_rank(model, 0.5, 10.0, kind)
        assert not verdict.uniform and verdict.margin == 0.0
        np.testing.assert_allclose(verdict.singular_times, np.pi * np.arange(1, 4), atol=1e-6)


def test_a_double_zero_is_a_rank_loss():
    """beta = (t - 1.3)^3 / 3: det Q_c = -(t - 1.3)^2 touches zero without changing sign."""
    model = ramp_model((T - sympy.Rational(13, 10)) ** 3 / 3)
    verdict = uniform_rank(model, 0.0, 3.0)
    assert not verdict.uniform
    np.testing.assert_allclose(verdict.singular_times, [1.3], atol=1e-6)


def test_two_zeros_closer_than_any_sample_spacing():
    """beta' = (t - a)(t - a - 1e-4): two zeros 0.1 ms apart, between scan points."""
    a = sympy.Rational(123456, 100000)
    beta = sympy.integrate((T - a) * (T - a - sympy.Rational(1, 10000)), T)
    verdict = uniform_rank(ramp_model(beta), 0.0, 5.0)
    np.testing.assert_allclose(verdict.singular_times, [1.23456, 1.23466], atol=1e-6)


def test_uniform_system_and_unit_invariant_margin():
    """beta = t: det Q_c = -1, full rank everywhere.  Changing the unit of x_2 by 1000
    (x_2 -> 1000 x_2, b_2 -> 1000 b_2, c_2 -> c_2 / 1000) leaves the margin unchanged;
    the exact margin of Q_c = [[1, 0], [t, -1]] after equilibration is not needed, only
    its invariance and its bounds."""
    base = uniform_rank(ramp_model(T), 0.0, 2.0)
    scaled = uniform_rank(
        SympyLTV(A=[[0, 0], [0, 0]], b=[1, 1000 * T], c=[1, T / 1000], t=T), 0.0, 2.0
    )
    assert base.uniform and base.singular_times == ()
    assert 0.0 < base.margin <= 1.0
    assert scaled.margin == pytest.approx(base.margin, rel=1e-9)


def test_identically_singular_is_one_rank_loss():
    """Rotating frame: A = [[0, -1], [1, 0]], b = (cos t, sin t): p_1 = A b - b' = 0 at
    every t (the uncontrollable z' = (u, 0) in rotating coordinates)."""
    model = SympyLTV(A=[[0, -1], [1, 0]], b=[sympy.cos(T), sympy.sin(T)], t=T)
    verdict = uniform_rank(model, 0.0, 3.0)
    assert not verdict.uniform and verdict.singular_times[0] == pytest.approx(0.0, abs=1e-9)


class JumpingRamp:
    """A = 0, b = (1, beta) with beta = t for t < 1 and 2 - t after: det Q_c = -beta'
    jumps from -1 to +1 at t = 1 without passing through zero (a breakpoint)."""

    n = 2

    def A_derivatives(self, t, order):
        return np.zeros((order + 1, *np.shape(t), 2, 2))

    def b_derivatives(self, t, order):
        t = np.asarray(t, dtype=float)
        out = np.zeros((order + 1, *t.shape, 2))
        out[0, ..., 0] = 1.0
        out[0, ..., 1] = np.where(t < 1.0, t, 2.0 - t)
        if order >= 1:
            out[1, ..., 1] = np.where(t < 1.0, 1.0, -1.0)
        return out


def test_a_jump_at_a_breakpoint_is_not_a_rank_loss():
    assert uniform_rank(JumpingRamp(), 0.0, 2.0, breakpoints=(1.0,)).uniform
    # across the jump, as if continuous, the sign change would be taken for a zero
    assert uniform_rank(JumpingRamp(), 0.0, 2.0, breakpoints=()).singular_times == (
        pytest.approx(1.0, abs=1e-6),
    )


def test_bad_arguments_are_reported():
    model = ramp_model(T)
    with pytest.raises(ParameterError, match="kind must be one of controllability"):
        uniform_rank(model, 0.0, 1.0, "reachability")
    with pytest.raises(ParameterError, match="start < stop"):
        uniform_rank(model, 1.0, 1.0)
    with pytest.raises(ParameterError, match="xtol must be a positive number"):
        uniform_rank(model, 0.0, 1.0, xtol=0.0)


# -- the ball and beam: an independent 40-digit check ---------------------------------------
@functools.lru_cache(maxsize=None)
def independent_matrices():
    """C(t), O(t) of eq. (8) for the paper plant as mpmath functions of the derivatives
    (r, r', ..., theta, theta', ...), from a sympy Jacobian of the plant eq. (2) and the
    total time derivative by the chain rule (no bbtool code involved)."""
    K = 8
    rs, ths = sympy.symbols(f"r0:{K + 1}"), sympy.symbols(f"th0:{K + 1}")

    def D(e):
        return sum(sympy.diff(e, rs[k]) * rs[k + 1] + sympy.diff(e, ths[k]) * ths[k + 1]
                   for k in range(K))

    m, R = sympy.Rational(11, 100), sympy.Rational(15, 1000)
    JB, J, g = sympy.Rational(1, 100000), sympy.Rational(1, 100), sympy.Rational(981, 100)
    M = m + JB / R**2
    tau = m * g * rs[0] * sympy.cos(ths[0]) + 2 * m * rs[0] * rs[1] * ths[1] \
        + (m * rs[0] ** 2 + J + JB) * ths[2]
    x1, x2, x3, x4, u = sympy.symbols("x1 x2 x3 x4 u")
    f = sympy.Matrix([x2, (m * x1 * x4**2 - m * g * sympy.sin(x3)) / M, x4,
                      (u - 2 * m * x1 * x2 * x4 - m * g * x1 * sympy.cos(x3))
                      / (m * x1**2 + J + JB)])
    on_nominal = {x1: rs[0], x2: rs[1], x3: ths[0], x4: ths[1], u: tau}
    A = f.jacobian([x1, x2, x3, x4]).subs(on_nominal)
    cols = [f.diff(u).subs(on_nominal)]
    rows = [sympy.Matrix([[1, 0, 0, 0]])]
    for _ in range(3):
        cols.append(A * cols[-1] - cols[-1].applyfunc(D))
        rows.append(rows[-1] * A + rows[-1].applyfunc(D))
    args = [*rs, *ths]
    C = sympy.lambdify(args, sympy.Matrix.hstack(*cols), "mpmath")
    O = sympy.lambdify(args, sympy.Matrix.vstack(*rows), "mpmath")
    return C, O, K, M / (m * g)


@functools.lru_cache(maxsize=None)
def reference_polynomial(t_f: float, K: int):
    """r*(x) of eq. (5) for r 0.8 -> 0.3 on [2, t_f], expanded, with its derivatives 0..K
    (exact rationals) and r*'' as an mpmath function; once per t_f for all the times."""
    x = sympy.symbols("x")
    s = (x - 2) / (sympy.Rational(str(t_f)) - 2)
    psi = s**5 * (252 - 1050 * s + 1800 * s**2 - 1575 * s**3 + 700 * s**4 - 126 * s**5)
    r = sympy.expand(sympy.Rational(8, 10) - sympy.Rational(5, 10) * psi)
    derivatives = [sympy.diff(r, x, k) for k in range(K + 1)]
    return x, derivatives, sympy.lambdify(x, derivatives[2], "mpmath")


def independent_dets(t_f: float, t: float) -> tuple:
    """(det C(t), det O(t)) at 40 digits for r 0.8 -> 0.3 on [2, t_f] (eq. (5), (6))."""
    C, O, K, ratio = independent_matrices()
    x, r_derivatives, r_dd = reference_polynomial(t_f, K)
    with mpmath.workdps(40):
        at = mpmath.mpf(repr(t))
        r_d = [d.subs(x, sympy.Rational(repr(t))) for d in r_derivatives]
        theta = mpmath.taylor(lambda s: -mpmath.asin(mpmath.mpf(ratio) * r_dd(s)), at, K)
        th_d = [c * mpmath.factorial(k) for k, c in enumerate(theta)]
        values = [mpmath.mpf(sympy.Float(v, 45)) for v in r_d] + th_d
        return (mpmath.det(mpmath.matrix(C(*values))), mpmath.det(mpmath.matrix(O(*values))))


def verdicts(t_f: float):
    nominal = NominalTrajectory(PlantParameters(), Maneuver(t_f=t_f))
    model = BallBeamLTV(nominal)
    return [uniform_rank(model, 0.0, 8.0, kind) for kind in ("controllability", "observability")]


def test_one_second_maneuver_loses_rank_where_an_independent_check_says():
    """t_f - t_i = 1 s: two zeros of det C and six of det O (the outside audit's count);
    at 1e-6 s on either side of each located time, the 40-digit determinant has
    opposite signs."""
    ctrb, obsv = verdicts(3.0)
    assert len(ctrb.singular_times) == 2 and len(obsv.singular_times) == 6
    for which, verdict in ((0, ctrb), (1, obsv)):
        for at in verdict.singular_times:
            before, after = (independent_dets(3.0, at + d)[which] for d in (-1e-6, 1e-6))
            assert before * after < 0, (which, at)


def test_t_f_3_5_is_controllable_but_not_observable():
    """The issue's example: obsv_det changes sign near 2.03 s and 2.17 s."""
    ctrb, obsv = verdicts(3.5)
    assert ctrb.uniform and ctrb.margin > 1e-3
    np.testing.assert_allclose(obsv.singular_times, [2.03, 2.17], atol=5e-3)
    for at in obsv.singular_times:
        before, after = (independent_dets(3.5, at + d)[1] for d in (-1e-6, 1e-6))
        assert before * after < 0


def test_margin_depends_on_no_horizon_beyond_t_f():
    nominal = NominalTrajectory()
    model = BallBeamLTV(nominal)
    margins = [uniform_rank(model, 0.0, t_end).margin for t_end in (8.0, 40.0)]
    assert margins[0] > 1e-3 and margins[0] == pytest.approx(margins[1], rel=1e-9)


# -- one verdict for rank, the designs and the API ------------------------------------------
def rank_json(capsys, *argv) -> dict:
    assert main(["rank", "--json", *argv]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("samples", ["2", "1000"])
def test_rank_verdict_does_not_depend_on_samples(capsys, samples):
    out = rank_json(capsys, "--t-f", "3.5", "--samples", samples)
    assert out["controllable"] is True and out["observable"] is False
    assert out["ctrb_singular_times"] == [] and len(out["obsv_singular_times"]) == 2
    assert out["obsv_rank_min"] == 3


def test_rank_and_ltv_designs_agree(capsys):
    """t_f = 3.5: rank says not observable, so the LTV observer is refused at the same
    first time; the LTV state feedback (controllable) is regular (its gains are large: the
    gain bound is lifted, it is not what this test is about)."""
    out = rank_json(capsys, "--t-f", "3.5")
    nominal = NominalTrajectory(PlantParameters(), Maneuver(t_f=3.5))
    StateFeedback(nominal, design="ltv", max_gain=math.inf)
    with pytest.raises(SingularDesignError, match="observability matrix vanishes at t = ") as e:
        ObserverGains(nominal, design="ltv", max_gain=math.inf)
    at = float(str(e.value).split("vanishes at t = ")[1].split(" s")[0])
    assert at == pytest.approx(out["obsv_singular_times"][0], abs=1e-5)


# -- both verdicts at once (the atlas) --------------------------------------------------------
@pytest.mark.parametrize("t_f", [3.0, 3.5, 5.5])
def test_uniform_ranks_gives_the_verdicts_of_uniform_rank(t_f):
    """The joint scan (shared derivative stacks, the scans in lockstep) changes no
    verdict: the same located times, margins and worst times as two separate scans;
    for t_f = 3 s still the audited 2 + 6 rank losses."""
    model = BallBeamLTV(NominalTrajectory(PlantParameters(), Maneuver(t_f=t_f)))
    joint = uniform_ranks(model, 0.0, t_f + 2.5)
    for kind in ("controllability", "observability"):
        alone = uniform_rank(model, 0.0, t_f + 2.5, kind)
        got = joint[kind]
        assert got.kind == kind and got.uniform == alone.uniform
        np.testing.assert_allclose(got.singular_times, alone.singular_times, rtol=0, atol=1e-12)
        assert got.margin == pytest.approx(alone.margin, rel=1e-12, abs=1e-300)
        assert got.pieces == alone.pieces
    if t_f == 3.0:
        assert [len(joint[k].singular_times) for k in joint] == [2, 6]


def test_uniform_ranks_of_a_model_without_joint_derivatives():
    """A sympy model (no ``derivatives``): each scan on its own, the textbook zeros."""
    verdicts = uniform_ranks(ramp_model(-sympy.cos(T)), 0.5, 10.0)
    for verdict in verdicts.values():
        np.testing.assert_allclose(verdict.singular_times, np.pi * np.arange(1, 4), atol=1e-6)
    with pytest.raises(ParameterError, match="start < stop"):
        uniform_ranks(ramp_model(T), 2.0, 1.0)


def test_the_magnitude_bound_shortcut_keeps_the_rank_rule():
    """sigma_max of the magnitude reference is computed only where sigma_min <= rtol times
    its Frobenius bound: the flags equal the full rule of rank_report on matrices made
    singular to rounding, nearly singular, and regular."""
    from bbtool.paper.silverman import _SignedSigma, default_rtol, rank_report

    rng = np.random.default_rng(7)
    Q = rng.normal(size=(60, 4, 4))
    Q[:20, :, 3] = Q[:20, :, :3] @ rng.normal(size=3)  # singular up to rounding
    Q[20:40, :, 3] = Q[20:40, :, :3] @ rng.normal(size=3) + 1e-9 * rng.normal(size=4)
    mu = np.abs(Q) * rng.uniform(1.0, 1e3, size=Q.shape)  # magnitudes >= |Q|
    sigma = _SignedSigma(None, "controllability")
    sigma.row_scale, sigma.col_scale = np.ones(4), np.ones(4)
    sv = np.linalg.svd(Q, compute_uv=False)
    expected = rank_report(Q, scaling="none", reference=mu).rank < 4
    np.testing.assert_array_equal(sigma._numerically_singular(sv, mu), expected)
    assert expected[:20].all() and not expected[40:].any()
    assert default_rtol(4) < 1e-9
