"""One fixed matplotlib style for every figure bbtool draws, and the colours of categories.

:func:`~bbtool.files.io.figure_style` (defined with the writers in :mod:`bbtool.files.io`,
which save every figure in it) sets matplotlib's own defaults, whatever the caller's
``matplotlibrc`` says, for the duration of a ``with`` block; :func:`styled` wraps a figure
function in it.  Everything else is the figure functions' own choice.
:func:`~bbtool.files.io.figure_formats` lists the file formats that can really be saved
here.

matplotlib reads a ``matplotlibrc`` from the working directory, ``MATPLOTLIBRC`` and the
user's configuration directory; any of them would change bbtool's figure size, resolution,
fonts and colours, hence the fixed style.  ``pgf`` needs a TeX installation (``xelatex``
by default), which many machines lack, so :func:`~bbtool.files.io.figure_formats` leaves it
out there.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

from ..files.io import figure_formats, figure_style

__all__ = ["figure_style", "styled", "figure_formats", "OKABE_ITO", "NEUTRAL_GREY"]

#: The colour-blind-safe palette of Okabe and Ito ("Color Universal Design", 2008), by name:
#: the colours of categories (outcomes, atlas regions) in bbtool's figures.
OKABE_ITO = {
    "orange": "#E69F00",
    "sky blue": "#56B4E9",
    "bluish green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish purple": "#CC79A7",
    "black": "#000000",
}
#: A light grey for "nothing to show" (infeasible maneuvers), apart from every colour above.
NEUTRAL_GREY = "#DDDDDD"

F = TypeVar("F", bound=Callable[..., Any])


def styled(function: F) -> F:
    """Decorator: run a figure function inside :func:`~bbtool.files.io.figure_style`.

    Parameters
    ----------
    function : callable
        A function that draws a figure.

    Returns
    -------
    callable
        The function, wrapped.
    """

    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with figure_style():
            return function(*args, **kwargs)

    return wrapper  # type: ignore[return-value]

