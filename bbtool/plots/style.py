"""One fixed matplotlib style for every figure bbtool draws and saves.

matplotlib reads a ``matplotlibrc`` from the working directory, ``MATPLOTLIBRC`` and the
user's configuration directory; any of them would change bbtool's figure size, resolution,
fonts and colours.  :func:`figure_style` sets matplotlib's own defaults (those of
``matplotlib.rcdefaults()``, the backend and other session settings left alone) for the
duration of a ``with`` block; :func:`styled` wraps a figure function in it.  Everything
else is the figure functions' own choice.

:func:`figure_formats` lists the file formats that can really be saved here: ``pgf``
needs a TeX installation (``xelatex`` by default), which many machines lack.
"""

from __future__ import annotations

import functools
import logging
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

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

#: rcParams that describe the session rather than the figure (matplotlib's style blacklist).
_SESSION_KEYS = frozenset(
    {
        "backend",
        "backend_fallback",
        "date.epoch",
        "docstring.hardcopy",
        "figure.max_open_warning",
        "figure.raise_window",
        "interactive",
        "savefig.directory",
        "timezone",
        "tk.window_focus",
        "toolbar",
        "webagg.address",
        "webagg.open_in_browser",
        "webagg.port",
        "webagg.port_retries",
    }
)

#: Loggers whose warnings about a successful save are noise on stderr (PostScript cannot
#: do transparency; the shading is drawn opaque, which is what the figures want).
_QUIET_LOGGERS = ("matplotlib.backends.backend_ps",)

F = TypeVar("F", bound=Callable[..., Any])


@contextmanager
def figure_style() -> Iterator[None]:
    """matplotlib's default style (whatever the caller's matplotlibrc says) in a block."""
    import matplotlib

    defaults = {
        key: value
        for key, value in matplotlib.rcParamsDefault.items()
        if key not in _SESSION_KEYS
    }
    loggers = [logging.getLogger(name) for name in _QUIET_LOGGERS]
    levels = [logger.level for logger in loggers]
    try:
        for logger in loggers:
            logger.setLevel(logging.ERROR)
        with matplotlib.rc_context(defaults):
            yield
    finally:
        for logger, level in zip(loggers, levels, strict=True):
            logger.setLevel(level)


def styled(function: F) -> F:
    """Decorator: run a figure function inside :func:`figure_style`.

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


def figure_formats(fig: Any) -> dict[str, str]:
    """{extension: description} of the formats ``fig`` can be saved in on this machine.

    Parameters
    ----------
    fig : Figure
        A figure.

    Returns
    -------
    dict of str to str
        Description by file extension (``"png"``, ``"pdf"``, ...).
    """
    import matplotlib

    supported = dict(fig.canvas.get_supported_filetypes())
    if "pgf" in supported and shutil.which(str(matplotlib.rcParams["pgf.texsystem"])) is None:
        del supported["pgf"]
    return supported
