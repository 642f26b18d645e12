"""The one result type of bbtool's batch simulators: :class:`bbtool.sim.result.BatchResponse`.

Every batch engine returns it -- the adaptive Dormand-Prince batch
(:func:`bbtool.sim.batch.simulate_batch`), the fixed-step RK4 of the rig
(:func:`bbtool.sim.fixed_step.simulate_on_grid`) and the sampled-data loop
(:func:`bbtool.loops.sampled.simulate_sampled_batch`).  Member ``i`` as a single run is
:meth:`BatchResponse.response`, a :class:`bbtool.sim.response.LoopResponse` (a
``control.TimeResponseData``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np

from .response import LoopResponse, loop_response

__all__ = ["BatchResponse"]


@dataclass
class BatchResponse:
    """The runs of a batch simulator, one member per run.

    Attributes
    ----------
    time : ndarray, shape (N,)
        Evaluation times [s].
    output_labels : list of str
        The names of the outputs' rows (``output_names`` is the same, as a tuple).
    diverged : ndarray of bool, shape (B,)
    diverged_at : ndarray, shape (B,)
        Divergence time [s], NaN for members that did not diverge.
    divergence : list of (str or None)
        The sentence :func:`bbtool.loops.diagram.simulate` would give, or None.
    final_time : ndarray, shape (B,)
        Where each run ended: the last evaluation time, or the divergence time [s].
    final_states, final_outputs : ndarray, shape (B, nstates) and (B, noutputs)
        States and outputs at ``final_time`` (for a diverged member: at the divergence).
    outputs : ndarray, shape (B, noutputs, N), or None
        The outputs at ``time`` (NaN after a member diverged).  The Dormand-Prince batch
        computes them from ``states`` on first access (for large batches they are the bulk
        of the memory and of the post-processing); the fixed-step engines record them as
        they go (None when the caller's ``record`` kept them).
    states : ndarray, shape (B, nstates, N), or None
        Each member's states at ``time`` (NaN after a divergence), where the engine keeps
        them (the Dormand-Prince batch); a view of an array stored sample by sample.
    state_labels : list of str
    nsteps, nrejected : ndarray of int, shape (B,), or None
        Each member's accepted and rejected steps (grid steps and its own; a grid step
        whose error test it failed counts as rejected).
    nfev : int
        Right-hand-side evaluations, each for all members on the grid or on their own.
    attempts : int
        Rounds of steps: grid steps, the finer steps of members that failed one, and
        rounds of members' own attempts.
    sysname : str
    reference : Reference or None
        The ball reference the members track, or None.
    grid : ndarray or None
        The step grid [s] of the members that started outside the inner box
        (:data:`bbtool.sim.grid.INNER_BOX`; with given ``pilots``: the one grid), the
        last of ``grids`` (``steps="grid"``), else None.
    grids : tuple of ndarray
        Every step grid the members ran on: with the default pilots, the inner box's and
        the default pilots' (those that some member used), in that order.
    grid_index : ndarray of int, shape (B,), or None
        Which of ``grids`` each member ran on (-1: none, its own steps throughout, or it
        started beyond a limit).
    left_grid : ndarray of bool, shape (B,), or None
        The members that failed at least one grid step (and crossed it in finer steps).
    window_peaks : ndarray, shape (B, 4), or None
        max |x - x*(t)| over the settling window, between samples included, of r, r_dot,
        theta, theta_dot [m, m/s, rad, rad/s] (:mod:`bbtool.base.convergence`), where the
        engine bounds it on every step (else the verdict reads the samples).
    window_peak_times : ndarray, shape (B, 4), or None
        The times [s] of those errors (NaN where no step needed the exact maximum).
    """

    time: np.ndarray
    output_labels: list
    diverged: np.ndarray
    diverged_at: np.ndarray
    divergence: list
    final_time: np.ndarray
    final_states: np.ndarray
    final_outputs: np.ndarray
    states: np.ndarray | None = None
    state_labels: list = field(default_factory=list)
    nsteps: np.ndarray | None = None
    nrejected: np.ndarray | None = None
    nfev: int = 0
    attempts: int = 0
    sysname: str = field(default="batch")
    reference: Any = field(default=None)
    grid: np.ndarray | None = None
    left_grid: np.ndarray | None = None
    grids: tuple = ()
    grid_index: np.ndarray | None = None
    window_peaks: np.ndarray | None = None
    window_peak_times: np.ndarray | None = None
    _evaluate_outputs: Callable | None = field(default=None, repr=False, compare=False)
    _outputs: np.ndarray | None = field(default=None, repr=False, compare=False)

    @classmethod
    def unfinished(cls, time: np.ndarray, output_labels, nb: int, nstates: int) -> BatchResponse:
        """A batch before its integration: no member diverged, final time the last sample,
        final states and outputs NaN, no outputs; the integrators fill it in.

        Parameters
        ----------
        time : ndarray, shape (N,)
            Evaluation times [s].
        output_labels : list of str
            Names of the loop's outputs.
        nb : int
            Number of members B.
        nstates : int
            Number of the loop's states.

        Returns
        -------
        BatchResponse
            The batch, to be filled in.
        """
        return cls(
            time=time,
            output_labels=list(output_labels),
            diverged=np.zeros(nb, dtype=bool),
            diverged_at=np.full(nb, np.nan),
            divergence=[None] * nb,
            final_time=np.full(nb, float(time[-1])),
            final_states=np.full((nb, nstates), np.nan),
            final_outputs=np.full((nb, len(output_labels)), np.nan),
        )

    @property
    def outputs(self) -> np.ndarray | None:
        """The outputs at ``time``, shape (B, noutputs, N), or None (see the class)."""
        if self._outputs is None and self._evaluate_outputs is not None:
            self._outputs = self._evaluate_outputs()
        return self._outputs

    @outputs.setter
    def outputs(self, values: np.ndarray | None) -> None:
        self._outputs = values

    @property
    def output_names(self) -> tuple:
        """``output_labels`` as a tuple."""
        return tuple(self.output_labels)

    def __len__(self) -> int:
        return self.diverged.shape[0]

    def output(self, name: str) -> np.ndarray:
        """One output for every member, shape (B, N).

        Parameters
        ----------
        name : str
            One of ``output_labels``.

        Returns
        -------
        ndarray, shape (B, N)
            The output in its own units (NaN after a member diverged).
        """
        return self.outputs[:, self.output_labels.index(name), :]

    def final_output(self, name: str) -> np.ndarray:
        """One output at each member's ``final_time``, shape (B,).

        Parameters
        ----------
        name : str
            One of ``output_labels``.

        Returns
        -------
        ndarray, shape (B,)
            The output at ``final_time``, in its own units.
        """
        return self.final_outputs[:, self.output_labels.index(name)]

    def window_report(self, i: int) -> dict | None:
        """Member ``i``'s ``window_peaks`` as a single run carries them
        (:func:`bbtool.sim.window.window_peaks`), or None.

        Parameters
        ----------
        i : int
            The member.

        Returns
        -------
        dict or None
            See :func:`bbtool.sim.window.peaks_report`.
        """
        if self.window_peaks is None or self.window_peak_times is None:
            return None
        from .window import peaks_report

        return peaks_report(self.window_peaks[i], self.window_peak_times[i])

    def response(self, i: int, **attributes: Any) -> LoopResponse:
        """Member ``i`` as :func:`bbtool.loops.diagram.simulate` returns a single run.

        A diverged member is cut at its divergence time (samples up to it are kept), and
        carries ``diverged``, ``diverged_at`` and ``divergence`` like a single run; the
        other ``attributes`` (``title``, ``sample_time``, ...) go to
        :func:`bbtool.sim.response.loop_response`.

        Parameters
        ----------
        i : int
            Index of the member.
        **attributes
            Further attributes of the response (:func:`bbtool.sim.response.loop_response`).

        Returns
        -------
        LoopResponse
            The member's run.
        """
        keep = self.time <= self.final_time[i] if self.diverged[i] else slice(None)
        time = self.time[keep]
        states = None if self.states is None else self.states[i][:, keep]
        resp = ct.TimeResponseData(
            time,
            self.outputs[i][:, keep],
            states,
            np.zeros((0, np.size(time))) if states is not None else None,
            output_labels=list(self.output_labels),
            state_labels=list(self.state_labels) if states is not None else None,
            sysname=self.sysname,
            issiso=False,
            title=attributes.pop("title", f"Batch member {i} of {self.sysname}"),
        )
        return loop_response(
            resp,
            diverged=bool(self.diverged[i]),
            diverged_at=float(self.diverged_at[i]) if self.diverged[i] else None,
            divergence=self.divergence[i],
            reference=attributes.pop("reference", self.reference),
            window_peaks=attributes.pop("window_peaks", self.window_report(i)),
            **attributes,
        )
