"""The base module of the gain designs (bbtool.design.gain_schedule), shared by k(t) and H(t)."""

import subprocess
import sys

import mpmath
import numpy as np
import pytest
import sympy as sp

from bbtool.base.errors import ParameterError
from bbtool.design import feedback, gain_schedule, observer
from bbtool.design.gain_schedule import DESIGNS, GainSchedule, inverse_derivatives

t = sp.symbols("t")
#: A 3x3 matrix of t, invertible near t = 0.4, with entries of several kinds.
M = sp.Matrix([
    [2 + t**2, sp.sin(t), 1],
    [t, 3 + sp.exp(t), t**3],
    [sp.cos(2 * t), 1 - t, 4 + t],
])


def _numerical_inverse_derivatives(t0, order):
    """d^j/dt^j M(t)^{-1} at t0, j = 0..order, by mpmath at 40 digits.

    Each entry of M^{-1} is evaluated by inverting M at nearby times (mpmath's matrix
    inverse) and differentiated by mpmath's high-precision finite differences: no use of the
    derivatives of M, nor of the Leibniz rule under test.  It agrees with sympy's derivatives
    of adj(M)/det(M) to about 1e-15 and costs a fraction of a second instead of a minute.
    """
    M_at = sp.lambdify(t, M, "mpmath")
    out = np.zeros((order + 1, 3, 3))
    with mpmath.workdps(40):
        for i in range(3):
            for j in range(3):
                entry = lambda s, i=i, j=j: (mpmath.matrix(M_at(s)) ** -1)[i, j]  # noqa: E731
                out[:, i, j] = [float(v) for v in mpmath.diffs(entry, mpmath.mpf(t0), order)]
    return out


@pytest.mark.parametrize("order", [0, 1, 4])
def test_inverse_derivatives_are_those_of_the_numerical_inverse(order):
    """d^j/dt^j M^{-1} from the derivatives of M, against differences of inverses of M(t)."""
    t0 = 0.4
    M_d = np.array([
        np.array(sp.diff(M, t, j).subs(t, t0).evalf(), dtype=float) for j in range(order + 1)
    ])
    expected = _numerical_inverse_derivatives(t0, order)
    got = inverse_derivatives(M_d)
    assert got.shape == M_d.shape
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-12)


def test_inverse_derivatives_broadcast_over_leading_axes():
    """A batch of times: (K+1, N, n, n) gives each time's derivatives of its own inverse."""
    times = (0.1, 0.4, 0.7)
    M_d = np.stack([
        np.array([np.array(sp.diff(M, t, j).subs(t, s).evalf(), dtype=float) for s in times])
        for j in range(3)
    ])
    batch = inverse_derivatives(M_d)
    for n in range(len(times)):
        np.testing.assert_allclose(batch[:, n], inverse_derivatives(M_d[:, n]), rtol=1e-14)


def test_both_gain_designs_share_the_base_module():
    assert issubclass(feedback.StateFeedback, GainSchedule)
    assert issubclass(observer.ObserverGains, GainSchedule)
    # the documented names of bbtool.design.feedback are the base module's, not copies
    assert feedback.GainSchedule is GainSchedule
    assert feedback.DESIGNS is DESIGNS == ("paper", "ltv", "lqr")
    assert feedback.require_uniform_rank is gain_schedule.require_uniform_rank


def test_the_observer_does_not_import_the_state_feedback():
    code = (
        "import sys, bbtool.design.observer; "
        "print('bbtool.design.feedback' in sys.modules, "
        "'bbtool.design.gain_schedule' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.split() == ["False", "True"]


def test_an_unknown_design_is_refused_with_the_valid_ones(paper_nominal):
    with pytest.raises(ParameterError, match="design must be one of paper, ltv, lqr, got 'pd'"):
        observer.ObserverGains(paper_nominal, design="pd")
