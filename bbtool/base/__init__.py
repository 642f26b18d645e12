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
  converged, and how verdicts are worded;
* :mod:`~bbtool.base.lazy` -- names imported on first use.
"""
