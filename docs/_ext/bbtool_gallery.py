"""Sphinx-gallery hooks of the bbtool documentation.

bbtool draws its figures on bare :class:`matplotlib.figure.Figure` objects (no pyplot),
which sphinx-gallery's matplotlib scraper cannot see.  :func:`track_figures` records every
``Figure`` created while the examples run; :func:`figure_scraper` saves, after each code
block, the figures created since the last block that have axes (pyplot's figures are
``Figure`` objects too, so they are captured once, by the same scraper).

:func:`output_argv` gives every example its output directory as a path *relative* to the
example's own directory (sphinx-gallery runs an example in that directory), so that the
``wrote ...`` lines of the rendered pages name no directory of the build machine.
"""

from __future__ import annotations

import os

from matplotlib.figure import Figure

#: the figures created since the last scrape, in creation order (kept alive until then:
#: an example may draw a figure in a function and drop it)
_CREATED: list[Figure] = []
_ORIGINAL_INIT = Figure.__init__


def _recording_init(self, *args, **kwargs):
    _ORIGINAL_INIT(self, *args, **kwargs)
    _CREATED.append(self)


def track_figures() -> None:
    """Record every :class:`~matplotlib.figure.Figure` created from now on (idempotent)."""
    if Figure.__init__ is not _recording_init:
        Figure.__init__ = _recording_init


def reset_figures(gallery_conf, fname) -> None:
    """Forget the figures of the previous example (a ``reset_modules`` hook)."""
    track_figures()
    _CREATED.clear()
    import matplotlib.pyplot as plt

    plt.close("all")


def figure_scraper(block, block_vars, gallery_conf, **kwargs) -> str:
    """Save the figures created by a code block and return their reST (an image scraper)."""
    from sphinx_gallery.scrapers import figure_rst

    figures = list(_CREATED)
    _CREATED.clear()
    paths = []
    iterator = block_vars["image_path_iterator"]
    for figure in figures:
        if not figure.axes:
            continue
        path = next(iterator)
        figure.savefig(path, dpi=90)
        paths.append(path)
    import matplotlib.pyplot as plt

    plt.close("all")
    return figure_rst(paths, gallery_conf["src_dir"])


def output_argv(gallery_conf, script_vars) -> list[str]:
    """``sys.argv[1:]`` of an example: its output directory, relative to the example."""
    out = os.path.join(gallery_conf["src_dir"], "_build", "gallery_out")
    os.makedirs(out, exist_ok=True)
    return [os.path.relpath(out, os.path.dirname(script_vars["src_file"]))]
