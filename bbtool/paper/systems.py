"""The python-control systems of bbtool, with what bbtool knows of them as declared fields.

bbtool sets no attribute on python-control's own classes; a block or a loop that carries
more than python-control knows is one of these subclasses:

* :class:`KernelSystem` -- a ``control.NonlinearIOSystem`` block (plant, planner,
  controller, observer) that also carries its equations on plain floats, its *kernel*
  (see :mod:`bbtool.sim.fused`);
* :class:`ClosedLoop` -- a ``control.InterconnectedSystem`` built by
  ``control.interconnect`` that also carries what it was built from (its design, see
  :class:`bbtool.design.loop.LoopDesign`) and the beam half-length of its plant [m].

Both are what python-control expects wherever a system of their base class goes
(``control.input_output_response``, ``control.interconnect``, ``copy``).  This module
imports ``control``: import it where IO systems are built.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import control as ct

__all__ = ["KernelSystem", "ClosedLoop"]

# A block's kernel: (its parameters, its tables) -> (output, update), or None.
Kernel = Callable[[dict, tuple], Any]


class KernelSystem(ct.NonlinearIOSystem):
    """A ``control.NonlinearIOSystem`` that also carries its equations on plain floats.

    Parameters
    ----------
    updfcn, outfcn
        As for ``control.nlsys``.
    kernel : callable
        ``kernel(params, tables)`` -> ``(output, update)`` or None: the block's equations
        as functions ``f(t, x, u)`` of the time and sequences of the block's states and
        inputs, bit for bit ``outfcn`` and ``updfcn`` (``output`` None: the outputs are the
        first states; ``update`` None: no states); None where the block has no kernel for
        those parameters.  They read the time-varying quantities only as
        ``tables[i].at(t)`` (a list of floats), so that a simulator may pass other tables
        (:mod:`bbtool.sim.inplace` records the lookups to evaluate a batch in place).
        Plain arithmetic (``+ - * /``, ``numpy.sin``, ``numpy.cos``, ``numpy.clip``) on
        the values, so that they broadcast.
    tables : tuple
        The tables the kernel reads (:class:`bbtool.base.schedule.Schedule`), in order.
    feedthrough : bool or sequence of str, optional
        Whether the outputs depend on the inputs directly, or on which inputs (names);
        None: unknown (then all, to be safe; see :mod:`bbtool.sim.fused`).
    **kwargs
        As for ``control.nlsys`` (``inputs``, ``outputs``, ``states``, ``params``, ``name``).
    """

    kernel: Kernel
    tables: tuple
    feedthrough: bool | tuple[str, ...] | None

    def __init__(self, updfcn, outfcn, *, kernel: Kernel, tables: tuple = (),
                 feedthrough: bool | Sequence[str] | None = None, **kwargs) -> None:
        super().__init__(updfcn, outfcn, **kwargs)
        self.kernel = kernel
        self.tables = tuple(tables)
        self.feedthrough = (
            feedthrough if feedthrough is None or isinstance(feedthrough, bool)
            else tuple(feedthrough)
        )


class ClosedLoop(ct.InterconnectedSystem):
    """A closed loop of bbtool: the interconnection ``control.interconnect`` built, and its
    design.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        What ``control.interconnect`` returned; the closed loop is that system (same
        blocks, signals, states and parameters).
    design : LoopDesign or None
        What the loop was built from (:class:`bbtool.design.loop.LoopDesign`), read by the
        batch simulators; None for a loop of other blocks.
    beam_length : float
        Half-length L of the plant's beam [m]: the divergence criterion's limit on |r|.
    """

    design: Any
    beam_length: float

    def __init__(self, loop: ct.InterconnectedSystem, *, design: Any = None,
                 beam_length: float) -> None:
        # python-control resolved the connections; the loop takes that resolved state over
        # instead of resolving them again
        vars(self).update(vars(loop))
        self.design = design
        self.beam_length = float(beam_length)
