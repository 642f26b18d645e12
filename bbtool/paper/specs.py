"""References by name: a built-in ball reference r*(t) from its name and values.

A light module (it imports the references' modules only when one is built), so that the
command line takes its choices from here without importing the planning code.

* :data:`REFERENCE_PARAMETERS` -- the values each built-in of
  :data:`bbtool.paper.references.REFERENCE_NAMES` takes, besides the maneuver;
* :data:`~bbtool.paper.references.OBJECTIVES` -- the objectives of the ``min-time`` reference
  (:func:`bbtool.paper.min_time.plan_move`);
* :func:`reference_from_spec` -- the reference itself, e.g.
  ``reference_from_spec("harmonic", maneuver, amplitude=0.1, period=3.0)``.

A value that the named reference does not take is a ParameterError naming it (and
carrying it as ``BBToolError.parameter``), not ignored.
"""

from __future__ import annotations

from typing import Any

from ..base.errors import ParameterError
from ..base.parameters import Maneuver, PlantParameters
from ..base.validate import choice, instance_of, real_number
from .references import DEFAULT_AMPLITUDE, DEFAULT_PERIOD, OBJECTIVES, REFERENCE_NAMES

__all__ = ["REFERENCE_PARAMETERS", "OBJECTIVES", "reference_from_spec", "references_taking"]

#: The values of each built-in reference (the maneuver's r_init, r_final, t_i, t_f aside).
REFERENCE_PARAMETERS = {
    "rest": ("smoothness",),
    "waypoints": ("smoothness", "waypoints"),
    "harmonic": ("smoothness", "amplitude", "period"),
    "samples": ("reference_file",),
    "min-time": ("theta_max", "theta_dot_max", "tau_max", "r_dot_max", "objective"),
}


def references_taking(parameter: str) -> tuple[str, ...]:
    """The names of the built-in references that take ``parameter``.

    Parameters
    ----------
    parameter : str
        A reference's value, e.g. ``"period"`` (:data:`REFERENCE_PARAMETERS`).

    Returns
    -------
    tuple of str
        Names among :data:`bbtool.paper.references.REFERENCE_NAMES`.

    Examples
    --------
    >>> references_taking("period")
    ('harmonic',)
    """
    return tuple(n for n, keys in REFERENCE_PARAMETERS.items() if parameter in keys)


def reference_from_spec(
    name: str = "rest",
    maneuver: Maneuver | None = None,
    *,
    plant: PlantParameters | None = None,
    t_end: float | None = None,
    **values: Any,
):
    """The built-in reference ``name`` of ``maneuver`` with ``values`` (None: not given).

    Parameters
    ----------
    name : str
        One of :data:`bbtool.paper.references.REFERENCE_NAMES`.
    maneuver : Maneuver, optional
        r_init, r_final [m], t_i, t_f [s] and the smoothness of the envelope psi (default
        the paper's, section 3.1).  ``smoothness`` among ``values`` replaces the latter.
    plant : PlantParameters, optional
        The plant of the ``min-time`` planning (default the paper's).
    t_end : float, optional
        The horizon [s]; given, a ``samples`` reference must cover [0, t_end].
    **values
        The reference's values (:data:`REFERENCE_PARAMETERS`): ``waypoints`` (a sequence of
        (T [s], R [m]) pairs), ``amplitude`` [m] and ``period`` [s] (defaults
        :data:`bbtool.paper.references.DEFAULT_AMPLITUDE`, ``DEFAULT_PERIOD``),
        ``reference_file`` (CSV columns t [s], r [m]), ``theta_max`` [rad],
        ``theta_dot_max`` [rad/s], ``tau_max`` [N m], ``r_dot_max`` [m/s] and ``objective``
        (:data:`~bbtool.paper.references.OBJECTIVES`; other than ``min-time`` the move lasts
        t_f - t_i).

    Returns
    -------
    Reference
        The reference r*(t) [m] (a :class:`bbtool.paper.references.Reference`).

    Raises
    ------
    ParameterError
        An unknown name, a value the reference does not take, or a missing or bad value.

    Examples
    --------
    >>> ref = reference_from_spec("harmonic", amplitude=0.05, period=2.0)
    >>> ref.amplitude, ref.period, (ref.t_i, ref.t_f)     # the paper's window [2, 5.5] s
    (0.05, 2.0, (2.0, 5.5))
    >>> moves = reference_from_spec("waypoints", waypoints=[(2, 0.8), (5.5, 0.3)])
    >>> [round(float(moves.derivatives(t, 0)[0]), 12) for t in (0.0, 8.0)]
    [0.8, 0.3]
    >>> reference_from_spec("rest", period=2.0)
    Traceback (most recent call last):
    ...
    bbtool.base.errors.ParameterError: period applies to reference 'harmonic', not to ...
    """
    choice(name, "reference", REFERENCE_NAMES, parameter="reference")
    maneuver = Maneuver() if maneuver is None else instance_of(
        maneuver, "maneuver", Maneuver, "a bbtool Maneuver")
    given = {key: value for key, value in values.items() if value is not None}
    for key in given:
        if key not in REFERENCE_PARAMETERS[name]:
            users = references_taking(key)
            where = (f"applies to reference {' or '.join(map(repr, users))}" if users
                     else "is no value of any reference")
            raise ParameterError(f"{key} {where}, not to reference {name!r}", parameter=key)
    if "smoothness" in given:
        maneuver = maneuver.replace(smoothness=given["smoothness"])
    return _BUILDERS[name](maneuver, given, plant, t_end)


def _rest(maneuver, given, plant, t_end):
    from .planning import RestToRest

    return RestToRest(maneuver)


def _waypoints(maneuver, given, plant, t_end):
    from .references import Waypoints

    if "waypoints" not in given:
        raise ParameterError(
            "reference 'waypoints' needs waypoints, (T [s], R [m]) pairs, at least two",
            parameter="waypoints",
        )
    return Waypoints(given["waypoints"], maneuver.smoothness)


def _harmonic(maneuver, given, plant, t_end):
    from .references import Harmonic

    return Harmonic(maneuver.r_init, given.get("amplitude", DEFAULT_AMPLITUDE),
                    given.get("period", DEFAULT_PERIOD), maneuver.t_i, maneuver.t_f,
                    maneuver.smoothness)


def _samples(maneuver, given, plant, t_end):
    from .references import SampledReference

    if "reference_file" not in given:
        raise ParameterError(
            "reference 'samples' needs reference_file, a CSV file of columns t, r",
            parameter="reference_file",
        )
    reference = SampledReference.from_csv(given["reference_file"])
    if t_end is not None:
        t_end = real_number(t_end, "t_end", parameter="t_end")
        if reference.t_i > 0.0 or reference.t_f < t_end:
            raise ParameterError(
                f"{reference.source} covers [{reference.t_i:g}, {reference.t_f:g}] s, but "
                f"the horizon is [0, {t_end:g}] s; give samples over the whole horizon or a "
                "shorter t_end", parameter="t_end",
            )
    return reference


def _min_time(maneuver, given, plant, t_end):
    from .min_time import Limits, plan_move

    objective = given.get("objective", "min-time")
    choice(objective, "objective", OBJECTIVES, parameter="objective")
    limits = Limits(given.get("theta_max"), given.get("theta_dot_max"), given.get("tau_max"),
                    given.get("r_dot_max"))
    duration = None if objective == "min-time" else maneuver.duration
    return plan_move(plant or PlantParameters(), maneuver.r_init, maneuver.r_final,
                     maneuver.t_i, limits, objective, duration)


_BUILDERS = {"rest": _rest, "waypoints": _waypoints, "harmonic": _harmonic,
             "samples": _samples, "min-time": _min_time}
