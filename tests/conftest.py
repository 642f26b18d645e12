"""Shared fixtures and independent symbolic references.

:func:`docs_build` builds the documentation site once per test session (in the pytest-xdist
group ``docs``): ``tests/test_docs.py`` reads its pages, ``tests/test_examples.py`` what the
gallery's examples printed and wrote while the build executed them.

The references apply the chain rule symbolically (sympy) to eq. (5)-(8) written with
placeholder functions R(t), U(t) = R''(t), Theta(t), Tau(t), and substitute the exact
derivatives of the polynomial r*(t) only at the end.  They share no code with bbtool's
Taylor-series propagation, and they are fast.
"""

import os
import shutil
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from hypothesis import settings

from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.paper.planning import NominalTrajectory

# Property tests draw the same examples on every run (so the suite's time and verdict do not
# depend on the run); HYPOTHESIS_PROFILE=explore draws fresh random examples instead.
settings.register_profile("derandomized", derandomize=True, database=None)
settings.register_profile("explore")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "derandomized"))

ROOT = Path(__file__).resolve().parents[1]
#: what a build generates in the documentation's source tree
DOCS_GENERATED = ("_build", "auto_examples", "notebooks", "sg_execution_times.rst", "api")

T_SYM = sp.symbols("t", real=True)
_R, _U, _TH, _TAU = (sp.Function(name)(T_SYM) for name in ("R", "U", "Theta", "Tau"))


def paper_r_polynomial(mv: Maneuver) -> sp.Expr:
    """r*(t) inside [t_i, t_f] from eq. (5), as a sympy polynomial in t."""
    t_i, t_f = sp.Rational(str(mv.t_i)), sp.Rational(str(mv.t_f))
    s = (T_SYM - t_i) / (t_f - t_i)
    gammas = [252, 1050, 1800, 1575, 700, 126]
    psi = s**5 * sum((-1) ** j * gammas[j] * s**j for j in range(6))
    r_init, r_final = sp.Rational(str(mv.r_init)), sp.Rational(str(mv.r_final))
    return sp.expand(r_init + (r_final - r_init) * psi)


@lru_cache(maxsize=None)
def _derivative_expr(expr, k):
    """d^k expr / dt^k as the derivative of the (k-1)-th, so each order is differentiated
    once for all the times and orders asked."""
    return sp.diff(_derivative_expr(expr, k - 1), T_SYM) if k else expr


def _derivative_values(expr, order, substitutions):
    """[expr, expr', ...] with the placeholder functions' derivatives replaced by numbers."""
    mapping = {}
    for fn, values in substitutions:
        for j, v in enumerate(values):
            mapping[sp.Derivative(fn, (T_SYM, j)) if j else fn] = sp.Float(v, 30)
    return [float(_derivative_expr(expr, k).xreplace(mapping)) for k in range(order + 1)]


def reference_nominal(plant: PlantParameters, mv: Maneuver, t0: float, order: int):
    """Derivatives 0..order of r*, theta_a* (eq. (6)) and tau* (eq. (7)) at a time inside."""
    r_poly = paper_r_polynomial(mv)
    t_exact = sp.Rational(str(t0))
    r = [float(sp.diff(r_poly, T_SYM, k).subs(T_SYM, t_exact)) for k in range(order + 5)]
    kappa = (1 + sp.Float(plant.J_B) / (plant.m * plant.R**2)) / plant.g
    theta = _derivative_values(-sp.asin(kappa * _U), order + 2, [(_U, r[2:])])
    m = plant.m
    tau_expr = (
        m * plant.g * _R * sp.cos(_TH)
        + 2 * m * _R * _R.diff(T_SYM) * _TH.diff(T_SYM)
        + (m * _R**2 + plant.J + plant.J_B) * _TH.diff(T_SYM, 2)
    )
    tau = _derivative_values(tau_expr, order, [(_TH, theta), (_R, r)])
    return r[: order + 1], theta[: order + 1], tau


def reference_linearization(plant: PlantParameters, mv: Maneuver, t0: float, order: int):
    """Derivatives 0..order of A(t), b(t) of eq. (8): Jacobians of eq. (2) by sympy."""
    x0, x1, x2, x3, u = sp.symbols("x0:4 u", real=True)
    m, g = plant.m, plant.g
    M = m + plant.J_B / plant.R**2
    f = sp.Matrix(
        [
            x1,
            (m * x0 * x3**2 - m * g * sp.sin(x2)) / M,
            x3,
            (u - 2 * m * x0 * x1 * x3 - m * g * x0 * sp.cos(x2))
            / (m * x0**2 + plant.J + plant.J_B),
        ]
    )
    at = {x0: _R, x1: _R.diff(T_SYM), x2: _TH, x3: _TH.diff(T_SYM), u: _TAU}
    jac_A = f.jacobian([x0, x1, x2, x3]).subs(at)
    jac_b = f.jacobian([u]).subs(at)
    r, theta, tau = reference_nominal(plant, mv, t0, order + 1)
    subs = [(_TAU, tau), (_TH, theta), (_R, r)]
    A = np.zeros((order + 1, 4, 4))
    b = np.zeros((order + 1, 4))
    for i in range(4):
        for j in range(4):
            A[:, i, j] = _derivative_values(jac_A[i, j], order, subs)
        b[:, i] = _derivative_values(jac_b[i, 0], order, subs)
    return A, b


@pytest.fixture(scope="session")
def paper_nominal():
    return NominalTrajectory(PlantParameters(), Maneuver())


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def docs_build(tmp_path_factory):
    """``(html directory, temporary source tree)`` of one build of the documentation site.

    ``sphinx -W`` runs in a subprocess on a copy of ``docs/`` and ``examples/`` (the API
    pages, the gallery and the notebook copy are generated into the source tree, which must
    stay clean); it executes every example and the notebook.  The tests that use it carry
    ``pytest.mark.xdist_group("docs")``, so that one worker builds the site once.
    """
    for module in ("sphinx", "numpydoc", "sphinx_gallery", "myst_nb", "sphinxarg",
                   "pydata_sphinx_theme"):
        pytest.importorskip(module, reason="needs the 'docs' extra")
    work = tmp_path_factory.mktemp("docs")
    shutil.copytree(ROOT / "docs", work / "docs",
                    ignore=shutil.ignore_patterns(*DOCS_GENERATED))
    shutil.copytree(ROOT / "examples", work / "examples")
    env = dict(os.environ, MPLBACKEND="Agg")
    env.pop("BBTOOL_DOCS_FAST", None)
    env.pop("BBTOOL_EXAMPLES_OUT", None)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    html = work / "html"
    done = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         str(work / "docs"), str(html)],
        env=env, capture_output=True, text=True, timeout=1800,  # a loaded machine
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return html, work
