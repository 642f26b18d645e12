"""Exceptions of bbtool.

Every error that bad input can cause is a :class:`BBToolError`, a subclass of
:class:`ValueError`, whose message says what was wrong and what would be valid.
The command line prints the message on one line and exits with status 2.

An error about one argument names it as the API spells it (``period``, ``lqr_q``) and
carries that name as ``BBToolError.parameter``; the command line, whose options are
spelled otherwise (``--period``, ``--lqr-q``), puts its own name in the message.
"""

from __future__ import annotations

__all__ = [
    "BBToolError",
    "ParameterError",
    "InfeasibleManeuverError",
    "SingularDesignError",
    "GainBoundError",
    "PoleError",
    "ConfigError",
    "SimulationError",
    "OutputError",
    "RiccatiError",
]


class BBToolError(ValueError):
    """Base class of all bbtool input and feasibility errors.

    ``parameter`` (keyword only) is the name of the argument at fault, as the API spells
    it, when the message is about one argument, or a tuple of the names a message gives
    (each once); None otherwise.  Every subclass takes the same arguments.

    Parameters
    ----------
    *args : object
        The message (one sentence), as for ``ValueError``.
    parameter : str or tuple of str, optional
        The argument(s) at fault; kept as the attribute ``parameter``.
    """

    def __init__(self, *args: object, parameter: str | None = None) -> None:
        super().__init__(*args)
        self.parameter = parameter


class ParameterError(BBToolError):
    """A plant, maneuver or numerical parameter is out of its valid range."""


class InfeasibleManeuverError(BBToolError):
    """The requested maneuver cannot be planned (arcsin argument reaches +-1, r* reaches 0)."""


class SingularDesignError(BBToolError):
    """A gain or observer design divides by a quantity that vanishes along the nominal."""


class GainBoundError(BBToolError):
    """A gain design is regular but its gains along the nominal exceed the allowed bound."""


class PoleError(BBToolError):
    """Desired poles are not strictly stable, not closed under conjugation, or wrong in number."""


class ConfigError(BBToolError):
    """A configuration file is missing, malformed, or has unknown or mistyped entries."""


class SimulationError(BBToolError):
    """A simulation could not be carried out (bad initial state, solver failure)."""


class OutputError(BBToolError):
    """An output file cannot be written (missing directory, a directory, no permission, ...)."""


class RiccatiError(BBToolError):
    """A Riccati design (LQR, Kalman-Bucy) has no solution: undetectable weights, loss of
    definiteness or a blow-up of the Riccati solution (the message names the time)."""
