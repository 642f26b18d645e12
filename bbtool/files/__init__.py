"""Files in and out: what a run reads before it starts and writes when it is done.

In: a TOML configuration (:mod:`~bbtool.files.config`) gives the plant and the maneuver
of sec. 3.1 and a ball reference (sec. 5), with the precedence command line > file >
defaults (the paper's values).

Out: every output of one command -- CSV tables, JSON summaries, figures, an animation --
is staged in an :class:`~bbtool.files.io.OutputSet` and moved into place together, or
not at all (:mod:`~bbtool.files.io`); a failure leaves no half-written file and keeps an
existing one byte for byte.  Figures are saved in one fixed matplotlib style
(:func:`~bbtool.files.io.figure_style`), the one they are drawn in (:mod:`bbtool.plots`
sits above this layer and uses it).

A controller for a rig's firmware (:mod:`~bbtool.files.export`): the sampled-data law of
sec. 4.1 / 4.2 (:mod:`bbtool.loops.sampled`) as C99 source or JSON tables -- per tick the
nominal of eq. (5)-(7), the gains and the entries of A(t), b(t) of eq. (8).  One step of
the law is written once, as a short program (:func:`~bbtool.files.export.step_program`):
the C templates of ``bbtool/files/c`` are filled in with it, a numpy interpreter runs it
bit for bit, and the frozen-time loops of the sample-time check are derived from it.

>>> import numpy as np
>>> from bbtool.files.io import format_csv, to_json
>>> print(format_csv({"t": np.array([0.0, 0.5]), "r": np.array([0.8, 0.75])}), end="")
t,r
0.0,0.8
0.5,0.75
>>> print(to_json({"converged": np.bool_(True)}), end="")
{
  "converged": true
}
"""
