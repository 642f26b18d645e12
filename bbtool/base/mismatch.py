"""The mismatch criterion of a design: on how many of a fixed set of actual plants it converges.

A design is made for the nominal plant; ``fraction_converged_mismatch`` (a column of
:func:`bbtool.studies.compare.compare_designs`) is the fraction of :data:`MISMATCH_RUNS`
actual plants on which the same scenario converges (:mod:`bbtool.base.convergence`).  The
plants are drawn uniformly around the design plant within :data:`MISMATCH_SPREADS` (run
i's from ``numpy.random.default_rng([MISMATCH_SEED, i, 1])``), without noise, saturation
or disturbance, and integrated by RK4 with steps of :data:`MISMATCH_STEP`.  Fixing all of
them here makes the criterion one number per design, the same in every table and figure.
"""

from __future__ import annotations

__all__ = [
    "MISMATCH_RUNS",
    "MISMATCH_SEED",
    "MISMATCH_SPREADS",
    "MISMATCH_STEP",
    "MISMATCH_MAX_T_END",
]

#: Actual plants of the mismatch study (one Monte Carlo run each).
MISMATCH_RUNS = 100

#: Seed of the mismatch study: run i's plant is drawn from default_rng([seed, i, 1]).
MISMATCH_SEED = 0

#: Spreads of the mismatch study (``bbtool montecarlo --vary`` syntax), uniform around the
#: design plant: m, J, J_B within +-10 %, the ball radius R within +-5 %.
MISMATCH_SPREADS = ("m=10%", "J=10%", "JB=10%", "R=5%")

#: RK4 step of the mismatch study [s] (the spacing of the rig's input samples; no noise on them).
MISMATCH_STEP = 0.01

#: Longest t_end of the mismatch study [s] (10,000 RK4 steps; a run settles seconds
#: after t_f).
MISMATCH_MAX_T_END = 100.0
