"""Simulation engines behind :func:`bbtool.loops.diagram.simulate` and the batch studies.

* :mod:`bbtool.sim.fused` -- the fused evaluator: a ``control.interconnect`` loop
  evaluated in one pass, as one ``control.nlsys``.
* :mod:`bbtool.sim.batch` -- many closed loops integrated at once (Dormand-Prince 5(4)):
  :mod:`bbtool.sim.dopri` (the step, error norm, dense output), :mod:`bbtool.sim.grid`
  (the common verified step grid), :mod:`bbtool.sim.members` (each member's own steps).
* :mod:`bbtool.sim.fixed_step` -- classical RK4 on the grid of sampled inputs (noise,
  sampled-data control).
* :mod:`bbtool.sim.result` -- :class:`~bbtool.sim.result.BatchResponse`, the result of
  every batch engine (member ``i`` as a single run: ``response(i)``).
* :mod:`bbtool.sim.divergence` -- the one divergence criterion every engine applies.
"""
