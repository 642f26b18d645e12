"""What a closed loop is built from: the design of one loop of section 4, as data.

A :class:`LoopDesign` names the pieces of a closed loop -- the nominal, the control law
(state feedback k(t) of sec. 4.1, with or without integral action), the observer H(t) of
sec. 4.2, and the rig's terms (:class:`bbtool.loops.rig.Rig`: sensor noise, actuator
limit, disturbance, plant mismatch) -- so that every simulator reads the same
description of the loop it runs: the python-control loops of :mod:`bbtool.loops` carry
it (:class:`bbtool.paper.systems.ClosedLoop`), and the batch right-hand sides of
:mod:`bbtool.sim` evaluate it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..base.parameters import PlantParameters

__all__ = ["CONTROLLERS", "LoopDesign", "beam_length_of"]

#: The control laws: state feedback (sec. 4.1) or output feedback through the observer.
CONTROLLERS = ("state", "output")


@dataclass(frozen=True)
class LoopDesign:
    """The design of one closed loop.

    Parameters
    ----------
    nominal : NominalTrajectory
        The planned maneuver (x*(t), tau*(t) of eq. (5)-(7)) and the design plant.
    rig : Rig or None
        How the simulated loop differs from the design model
        (:class:`bbtool.loops.rig.Rig`); None: the ideal loop (no inputs, no actuator
        limit, the design plant).
    controller : {"state", "output"}
        State feedback (sec. 4.1) or output feedback from the observer's estimate (4.2).
    feedback : StateFeedback
        The gains k(t).
    observer : ObserverGains, optional
        The observer gains H(t) (output feedback only).
    integral : IntegralFeedback, optional
        Gains (k(t), k_I(t)) with integral action; replaces ``feedback`` in the law.
    """

    nominal: Any
    rig: Any
    controller: str
    feedback: Any
    observer: Any = None
    integral: Any = None


def beam_length_of(loop, beam_length: float | None = None) -> float:
    """The beam half-length [m] of a run: ``beam_length`` if given, else the loop's own
    (``beam_length`` of a :class:`bbtool.paper.systems.ClosedLoop` or its fused system),
    else the default plant's."""
    if beam_length is None:
        beam_length = getattr(loop, "beam_length", None)
    return PlantParameters().beam_length if beam_length is None else beam_length
