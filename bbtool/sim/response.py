"""The closed-loop runs bbtool returns: python-control's ``TimeResponseData`` and what a
run of a ball-and-beam loop adds to it.

:class:`LoopResponse` is a :class:`control.TimeResponseData` (every python-control use of
a response works on it) with the attributes of a closed-loop run declared, documented and
defaulted: whether and when it diverged (the ball left the beam or the beam reached
vertical, :mod:`bbtool.sim.divergence`), the same run on the fine summary grid, the sample
time of a sampled-data controller, and the reference r*(t) it tracked.  Its
:meth:`~LoopResponse.plot` is python-control's ``time_response_plot`` on a figure sized to
the number of axes; :meth:`~LoopResponse.plot_tracking` is bbtool's own layout
(:func:`bbtool.plots.closed_loop.plot_tracking`).

Import this module where python-control is already needed (it imports ``control``).
"""

from __future__ import annotations

from typing import Any

import control as ct

__all__ = ["LoopResponse", "loop_response", "AXIS_HEIGHT", "FIGURE_WIDTH"]

#: Height [in] of one row of axes, and width [in] of one column, of :meth:`LoopResponse.plot`
#: (python-control draws every signal on an axes of its own; 640 x 480 pixels for 14 of
#: them leaves each a strip a few pixels high).
AXIS_HEIGHT = 1.35
#: Width [in] of one column of axes of :meth:`LoopResponse.plot` (see :data:`AXIS_HEIGHT`).
FIGURE_WIDTH = 7.5


class LoopResponse(ct.TimeResponseData):
    """A closed-loop run: a :class:`control.TimeResponseData` and what bbtool knows of it.

    Built by :func:`bbtool.simulate` and the other simulators of bbtool (through
    :func:`loop_response`), never by hand.

    Attributes
    ----------
    diverged : bool
        Whether the run diverged (the ball reached |r| = L, the beam |theta| = pi/2, or
        the state became non-finite); the data end at the divergence.
    diverged_at : float or None
        The divergence time [s], or None.
    divergence : str or None
        The sentence that says how it diverged, or None.
    fine : LoopResponse or None
        The same run on the fine grid of ``bbtool.loops.diagram.summary_times`` (for
        summaries that do not depend on the evaluation times), when the simulator has it.
    sample_time : float or None
        The period [s] of a sampled-data controller (:mod:`bbtool.loops.sampled`), None for a
        continuous one.
    reference : Reference or None
        The ball reference r*(t) of the nominal the loop tracks
        (:mod:`bbtool.paper.references`); its ``t_i``, ``t_f`` [s] are where it moves.
    diverged_outputs : dict or None
        A diverged run's outputs at the divergence time (the state where it crossed the
        limit), by name; None for a run that did not diverge or whose loop cannot say.
    held_peaks : dict or None
        The peaks of held (zero-order-hold) signals, by name: the largest held value,
        not a curve through samples (``tau`` of a sampled-data run); None otherwise.
    window_peaks : dict or None
        max |x - x*(t)| of r, r_dot, theta, theta_dot over the settling window between
        the samples too, step by step (:func:`bbtool.sim.window.window_peaks`), where the
        simulator has its steps; None otherwise.
    """

    diverged: bool = False
    diverged_at: float | None = None
    divergence: str | None = None
    fine: LoopResponse | None = None
    sample_time: float | None = None
    reference: Any = None
    diverged_outputs: dict[str, float] | None = None
    held_peaks: dict[str, float] | None = None
    window_peaks: dict | None = None

    def plot(self, *args: Any, **kwargs: Any):
        """python-control's ``time_response_plot`` of this run, sized to its axes.

        All arguments go to :func:`control.time_response_plot`.  Without ``ax`` the
        figure it draws on is resized to :data:`FIGURE_WIDTH` per column and
        :data:`AXIS_HEIGHT` per row of axes [in] (at least matplotlib's default size),
        so that every signal stays readable.  The inputs are not drawn (the loops have
        none) unless ``plot_inputs`` says so.  For r, theta and tau over their nominals
        and the tracking errors, see :meth:`plot_tracking`.

        Returns
        -------
        control.ControlPlot
            As ``TimeResponseData.plot``.

        Parameters
        ----------
        *args, **kwargs
            Passed to :func:`control.time_response_plot`.
        """
        cplt = super().plot(*args, **kwargs)
        if kwargs.get("ax") is None:
            import matplotlib

            rows, columns = cplt.axes.shape
            default_width, default_height = matplotlib.rcParams["figure.figsize"]
            fig = cplt.figure
            fig.set_size_inches(
                max(default_width, FIGURE_WIDTH * columns),
                max(default_height, AXIS_HEIGHT * rows),
            )
            # python-control's tight layout was computed for the old size
            fig.set_layout_engine("constrained")
        return cplt

    def plot_tracking(self, **kwargs: Any):
        """:func:`bbtool.plot_tracking` of this run (a ``Figure``).

        The figure is the plots layer's (:mod:`bbtool.plots.closed_loop`), reached through
        the package's public name, loaded on first use: the simulation layer does not
        import the layers above it.

        Parameters
        ----------
        **kwargs
            Passed to :func:`bbtool.plots.closed_loop.plot_tracking`.

        Returns
        -------
        Figure
            The tracking figure.
        """
        from .. import plot_tracking

        return plot_tracking(self, **kwargs)


def loop_response(
    resp: ct.TimeResponseData,
    *,
    diverged: bool = False,
    diverged_at: float | None = None,
    divergence: str | None = None,
    fine: LoopResponse | None = None,
    sample_time: float | None = None,
    reference: Any = None,
    diverged_outputs: dict[str, float] | None = None,
    held_peaks: dict[str, float] | None = None,
    window_peaks: dict | None = None,
) -> LoopResponse:
    """``resp`` as a :class:`LoopResponse` with these attributes (``resp`` is not changed).

    Parameters
    ----------
    resp : control.TimeResponseData
        A response of python-control (``input_output_response``) or built from arrays.
    diverged, diverged_at, divergence, fine, sample_time, reference, diverged_outputs, \
held_peaks, window_peaks
        See :class:`LoopResponse`; ``diverged_at`` and ``sample_time`` in seconds.

    Returns
    -------
    LoopResponse
        A copy of ``resp`` with the given attributes.
    """
    run = LoopResponse.__new__(LoopResponse)
    run.__dict__.update(vars(resp))
    run.plot_inputs = False  # a loop's inputs (noise, disturbance) are not what it shows
    run.diverged = bool(diverged)
    run.diverged_at = None if diverged_at is None else float(diverged_at)
    run.divergence = divergence
    run.fine = fine
    run.sample_time = sample_time
    run.reference = reference
    run.diverged_outputs = diverged_outputs
    run.held_peaks = held_peaks
    run.window_peaks = window_peaks
    return run


def reference_of(loop: Any) -> Any:
    """The ball reference a loop of bbtool tracks (from its design), or None."""
    design = getattr(loop, "design", None)
    nominal = getattr(design, "nominal", None)
    return getattr(nominal, "reference", None)
