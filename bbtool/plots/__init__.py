"""Figures, drawn from data: every function takes tables or responses and returns a
matplotlib ``Figure`` (no pyplot, no computation of the quantities it draws).

* :mod:`bbtool.plots.planning` -- Figures 2-3 of the paper, from the plan table.
* :mod:`bbtool.plots.closed_loop` -- Figures 4-6, tracking, rank and gains figures.
* :mod:`bbtool.plots.studies` -- the study figures: region of attraction, maneuver atlas,
  design comparison, Monte Carlo band plot.
* :mod:`bbtool.plots.animation` -- the ball-and-beam animation.
* :mod:`bbtool.plots.style` -- the fixed style of every saved figure.
"""
