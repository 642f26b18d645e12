"""The settling window's exact maxima, many at once, and the two cheap certificates that
spare them (bbtool.sim.window): against the one-polynomial maximum and a dense grid."""

import numpy as np
import pytest

from bbtool.sim.window import NODES, _chord_bound, _largest, _largest_of_many, _monotone


def polynomials(seed: int, count: int) -> np.ndarray:
    """Random polynomials of NODES coefficients over many scales (steps short and long),
    with the degenerate ones numpy.roots trims: zero, constant, zero leading coefficient."""
    rng = np.random.default_rng(seed)
    scale = rng.choice([1e-9, 1e-3, 1.0, 3.0], size=count)
    c = rng.standard_normal((NODES, count)) * scale ** np.arange(NODES)[:, None]
    c[:, :3] = 0.0
    c[0, 3] = 1.0
    c[NODES - 1, 4:8] = 0.0
    c[1, 8] = 0.0
    return c


@pytest.mark.parametrize("seed", [0, 1])
def test_many_maxima_are_the_single_maxima_bit_for_bit(seed):
    c = polynomials(seed, 600)
    rng = np.random.default_rng(seed + 10)
    lo, hi = rng.uniform(0.0, 0.5, 600), rng.uniform(0.5, 1.0, 600)
    lo[:100], hi[:100] = 0.0, 1.0
    value, where = _largest_of_many(c, lo, hi)
    single = [_largest(c[:, k], lo[k], hi[k]) for k in range(600)]
    np.testing.assert_array_equal(value, [v for v, _ in single])
    np.testing.assert_array_equal(where, [x for _, x in single])


@pytest.mark.parametrize("seed", [2, 3])
def test_the_certificates_hold_on_a_dense_grid(seed):
    """The chord bound is at least max |p| on [0, 1]; a polynomial certified monotone is
    monotone there (its values on 20,001 points are sorted one way)."""
    c = polynomials(seed, 400)
    s = np.linspace(0.0, 1.0, 20001)
    values = np.polynomial.polynomial.polyval(s, c)  # (400, 20001)
    assert (np.abs(values).max(axis=1) <= _chord_bound(c)).all()
    monotone = _monotone(c)
    assert monotone.any() and (~monotone).any()
    steps = np.diff(values[monotone], axis=1)
    assert ((steps >= 0).all(axis=1) | (steps <= 0).all(axis=1)).all()
