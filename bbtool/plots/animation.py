"""An animated GIF of a closed-loop run: the ball rolling on the tilting beam.

:func:`animate` draws, frame by frame, the beam pivoting about the origin at the angle
theta(t) with the ball at distance r(t) from the pivot (positive theta lifts the
positive-r end, so gravity rolls the ball towards the pivot, as in eq. (2)), and the
nominal r*(t), theta_a*(t) of eq. (5)-(6) as a grey "ghost" under it.  The geometry is true
to scale except the ball, which is drawn larger than its radius R so that it stays visible.

The file is written atomically: the GIF is built under a temporary name in the target's
directory and moved into place with :func:`os.replace` once complete; on any failure the
temporary file is removed and an existing file of the same name is left unchanged.
"""

from __future__ import annotations

import os

import numpy as np

from ..base.errors import OutputError, ParameterError
from ..base.validate import real_number
from ..files.io import OutputSet, check_writable, is_special_file
from .closed_loop import _require
from .style import styled

__all__ = ["animate", "DEFAULT_FPS", "frame_times"]

#: Frames per second of the GIF (played in real time: one second of simulation per second).
DEFAULT_FPS = 20


def frame_times(t_start: float, t_stop: float, fps: float) -> np.ndarray:
    """The frame times [s]: ``fps`` per second of simulated time, both ends included.

    Parameters
    ----------
    t_start, t_stop : float
        The animated span [s].
    fps : float
        Frames per second of simulated time [1/s].

    Returns
    -------
    ndarray
        The times [s], increasing.
    """
    span = float(t_stop) - float(t_start)
    count = max(2, int(round(span * fps)) + 1)
    return np.linspace(float(t_start), float(t_stop), count)


def _check_path(path) -> str:
    shown = os.fspath(path)
    if isinstance(shown, bytes):
        shown = os.fsdecode(shown)
    check_writable(shown)
    if is_special_file(shown):  # /dev/null, a named pipe (or a link to one): written through
        return shown
    if os.path.splitext(shown)[1].lower() != ".gif":
        raise OutputError(f"cannot write '{shown}': an animation must be a .gif file")
    return shown


@styled
def animate(
    resp,
    nominal,
    path,
    *,
    fps: float = DEFAULT_FPS,
    dpi: int = 90,
    beam_length: float | None = None,
    outputs: OutputSet | None = None,
) -> str:
    """Save the run ``resp`` as an animated GIF of the ball on the beam.

    Parameters
    ----------
    resp : TimeResponseData
        A run of :func:`bbtool.loops.diagram.simulate` (outputs ``r``, ``theta`` and, for the
        ghost, ``r_ref``, ``theta_ref``; a diverged run is animated up to its end).
    nominal : NominalTrajectory, optional
        Draws the ghost from the exact nominal instead of the ``r_ref``/``theta_ref``
        outputs of ``resp``; its plant's ball radius is stated in the caption.
    path : path-like
        Destination ``.gif`` file; its directory must exist.
    fps : float
        Frames per second of simulated (and played) time, in (0, 50]; the run is
        interpolated at these frame times.
    dpi : int
        Resolution of the (4.8 x 2.8 inch) frames.
    beam_length : float, optional
        Half-length of the drawn beam [m] (default: a little beyond the largest |r|).
    outputs : bbtool.files.io.OutputSet, optional
        Stage the GIF in this set (moved into place when the set commits) instead of
        writing it now.

    Returns
    -------
    str
        ``path``.

    Raises
    ------
    OutputError
        If ``path`` is not a writable ``.gif`` path or writing fails (nothing is left
        behind then).
    ParameterError
        For a bad ``fps`` or a response without the signals needed.
    """
    import matplotlib.animation as manimation
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    shown = _check_path(path)
    fps = real_number(fps, "fps", positive=True, parameter="fps")
    if fps > 50.0:
        raise ParameterError(f"fps must be at most 50 (frames per second), got {fps:g}")
    _require(resp, ("r", "theta"), "an animation needs the outputs {}")
    labels = list(resp.output_labels)

    t = np.asarray(resp.time, dtype=float)
    frames = frame_times(t[0], t[-1], fps)
    r = np.interp(frames, t, resp.outputs["r"])
    theta = np.interp(frames, t, resp.outputs["theta"])
    if nominal is not None:
        state = nominal.state(frames)
        r_ref, theta_ref = state[0], state[2]
    elif "r_ref" in labels and "theta_ref" in labels:
        r_ref = np.interp(frames, t, resp.outputs["r_ref"])
        theta_ref = np.interp(frames, t, resp.outputs["theta_ref"])
    else:
        r_ref = theta_ref = None
    if not (np.isfinite(r).all() and np.isfinite(theta).all()):
        raise ParameterError("the response holds non-finite r or theta; nothing to animate")

    half = beam_length or 1.15 * max(float(np.max(np.abs(r))), 0.1)
    if r_ref is not None and beam_length is None:
        half = max(half, 1.15 * float(np.max(np.abs(r_ref))))
    ball = 0.035 * half  # drawn radius [m]

    fig = Figure(figsize=(4.8, 2.8), dpi=dpi)
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.80))
    ax.set_aspect("equal")
    ax.set_xlim(-1.05 * half, 1.05 * half)
    ax.set_ylim(-0.45 * half, 0.45 * half)
    ax.axis("off")
    ax.plot([0], [0], marker="^", color="0.2", markersize=9, zorder=5)  # the pivot

    def beam_and_ball(zorder: int, beam_color: str, label: str, **disc):
        (line,) = ax.plot([], [], color=beam_color, linewidth=3, zorder=zorder, label=label)
        return line, ax.add_patch(Circle((0, 0), ball, zorder=zorder + 1, **disc))

    ghost_beam, ghost_ball = beam_and_ball(1, "0.7", "nominal", facecolor="none",
                                           edgecolor="0.55", linewidth=1.2, linestyle="--")
    beam, ball_patch = beam_and_ball(3, "tab:blue", "closed loop", color="tab:red")
    ghost_ball.set_visible(r_ref is not None)
    ghost_beam.set_visible(r_ref is not None)
    ax.legend(loc="lower left", fontsize=7, frameon=False)
    title = fig.suptitle("", fontsize=8)
    diverged = bool(getattr(resp, "diverged", False))
    caption = "ball and beam, true scale (ball enlarged)"
    if diverged:
        caption = f"{resp.divergence}" if resp.divergence else "diverged"

    def place(line, circle, radius, angle):
        c, s = np.cos(angle), np.sin(angle)
        line.set_data([-half * c, half * c], [-half * s, half * s])
        # the ball rests on top of the beam: offset by its radius along the normal
        circle.center = (radius * c - ball * s, radius * s + ball * c)

    def draw(i: int) -> None:
        if r_ref is not None:
            place(ghost_beam, ghost_ball, r_ref[i], theta_ref[i])
        place(beam, ball_patch, r[i], theta[i])
        title.set_text(
            f"t = {frames[i]:5.2f} s   r = {r[i]:.3f} m   θ = {theta[i]:+.3f} rad\n{caption}"
        )

    staged = outputs if outputs is not None else OutputSet()
    tmp = staged.path(shown, suffix=".gif")  # PillowWriter takes the format from the name
    try:
        # The writer is driven directly rather than through Animation.save, whose
        # context manager would call finish() after an error and mask it.
        writer = manimation.PillowWriter(fps=fps)
        writer.setup(fig, tmp, dpi=dpi)
        for i in range(len(frames)):
            draw(i)
            writer.grab_frame()
        writer.finish()
    except BaseException as exc:
        if outputs is None:
            staged.discard()
        if isinstance(exc, OSError):
            reason = exc.strerror.lower() if exc.strerror else str(exc)
            raise OutputError(f"cannot write '{shown}': {reason}") from exc
        raise
    if outputs is None:
        staged.commit()
    return shown
