"""Figures, drawn from data: the paper's Figures 2-6 and the figures of the studies.

The workflow is compute, draw, save, in three layers.  The numbers come from below
(:mod:`bbtool.paper` tables, :mod:`bbtool.loops` runs, :mod:`bbtool.studies` results); a
function of this package takes them and returns a bare matplotlib ``Figure`` (no pyplot,
nothing recomputed, no loop run); :func:`bbtool.files.io.save_figure` writes it
atomically.  Every function draws in one fixed style (:mod:`bbtool.plots.style`), so a
user's ``matplotlibrc`` changes nothing.

* :mod:`bbtool.plots.planning` -- Figures 2 and 3 (sec. 3): r* of eq. (5), the exact
  angle of eq. (4), the approximate angle of eq. (6) and the centripetal force it
  neglects, from the planning table (:meth:`bbtool.paper.planning.NominalTrajectory.table`);
* :mod:`bbtool.plots.exact` -- the approximate against the exact nominal, and the
  tracking error along each;
* :mod:`bbtool.plots.min_time` -- a min-time move beside eq. (5) under the same limits
  (:mod:`bbtool.paper.min_time`);
* :mod:`bbtool.plots.closed_loop` -- Figure 4 (state feedback, sec. 4.1), Figures 5 and
  6 (output feedback and the estimation errors, sec. 4.2), any run against its nominal
  (:func:`~bbtool.plots.closed_loop.plot_tracking`), the Silverman-Meadows rank margins
  and the gains (sec. 4);
* :mod:`bbtool.plots.studies` -- the region of attraction, the maneuver atlas, the
  design comparison and the Monte Carlo band;
* :mod:`bbtool.plots.animation` -- a run as an animated GIF of the ball on the beam
  (written through :class:`bbtool.files.io.OutputSet`);
* :mod:`bbtool.plots.style` -- the fixed style and the colour-blind-safe palette.

Figure 3 from the planning table of ``bbtool plan --exact`` (computed in
:mod:`bbtool.studies.tables`, drawn here):

>>> import bbtool as bb
>>> from bbtool.plots.planning import figure_3
>>> plan = bb.plan_table(bb.PlantParameters(), bb.Maneuver(), samples=81, exact=True)
>>> fig = figure_3(plan.table, bb.Maneuver())
>>> type(fig).__name__, [ax.get_ylabel() for ax in fig.axes]
('Figure', ['beam angle [rad]', 'θ* − θ_a* [mrad]', 'centripetal force [N]'])
"""
