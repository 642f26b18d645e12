"""Foundations every layer uses: errors, argument checks, the plant's parameters and the
maneuver (sec. 3.1), truncated Taylor series, verified tables of time-varying signals,
pole placement arithmetic, whole-horizon extrema, and the convergence and verdict rules.

Nothing here knows about the paper's stages: a module of :mod:`bbtool.base` imports only
numpy, scipy and other modules of this layer.

* :mod:`~bbtool.base.errors` -- the :class:`~bbtool.base.errors.BBToolError` family (all
  ``ValueError`` subclasses);
* :mod:`~bbtool.base.validate` -- the shared checks of public arguments;
* :mod:`~bbtool.base.parameters` -- :class:`~bbtool.base.parameters.PlantParameters`,
  :class:`~bbtool.base.parameters.Maneuver`;
* :mod:`~bbtool.base.taylor`, :mod:`~bbtool.base.schedule`, :mod:`~bbtool.base.extrema` --
  exact derivatives, piecewise-polynomial tables, extrema over a horizon;
* :mod:`~bbtool.base.poles` -- desired poles and characteristic coefficients;
* :mod:`~bbtool.base.convergence`, :mod:`~bbtool.base.verdicts` -- when a run has
  converged (and the outcome codes of a study), and why it did not;
* :mod:`~bbtool.base.mismatch` -- the fixed set of mismatched plants on which a design's
  robustness is counted;
* :mod:`~bbtool.base.lazy` -- names imported on first use.

The criteria live here, below everything that applies them: a single run
(:mod:`bbtool.loops`), a batch (:mod:`bbtool.sim`), a study (:mod:`bbtool.studies`) and
its figure (:mod:`bbtool.plots`) read the same tolerances.

>>> from bbtool.base.convergence import OUTCOMES, TRACKING_TOLERANCE, window_ratios
>>> TRACKING_TOLERANCE["r"], OUTCOMES[2]
(0.005, 'converged')
>>> window_ratios([[0.004, -0.005], [0.0, 0.0], [0.02, 0.0], [0.0, 0.0]]).tolist()
[1.0, 0.0, 2.0, 0.0]
"""
