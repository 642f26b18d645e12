"""Configuration files and the resolution of plant, maneuver and horizon parameters.

A configuration file is TOML with two optional tables whose keys are named like the
command-line options, with ``_`` for ``-``::

    [plant]             # PlantParameters
    m = 0.11            # --m   ball mass [kg]
    R = 0.015           # --R   ball radius [m]
    J = 1e-2            # --J   beam moment of inertia [kg m^2]
    JB = 1e-5           # --JB  ball moment of inertia [kg m^2] (field J_B)
    g = 9.81            # --g   gravitational acceleration [m/s^2]
    beam_length = 1.0   # --beam-length  half-length L of the beam [m]; |r| >= L diverges

    [maneuver]          # Maneuver, plus the horizon of the outputs
    r_init = 0.8        # --r-init   [m]
    r_final = 0.3       # --r-final  [m]
    t_i = 2.0           # --t-i      [s]
    t_f = 5.5           # --t-f      [s]
    t_end = 8.0         # --t-end    [s], outputs are sampled on [0, t_end]

An optional table ``[reference]`` chooses the ball reference (see
:mod:`bbtool.paper.references`; keys named like the reference options)::

    [reference]
    reference = "waypoints"          # --reference rest|waypoints|harmonic|samples|min-time
    waypoints = [1, 0.8, 4, 0.3]     # --waypoints T1 R1 T2 R2 ... [s, m]
    smoothness = 3                   # --smoothness; also amplitude, period [m, s],
                                     # reference_file, theta_max [rad], theta_dot_max [rad/s]

Values are resolved with the precedence ``command line > file > defaults`` (the
defaults are the paper's values of section 3.1 and ``t_end = 8 s``) by
:func:`resolve_parameters`.  Every problem with a file raises
:class:`bbtool.base.errors.ConfigError` with a one-line message naming the file.
"""

from __future__ import annotations

import difflib
import os
import sys
from collections.abc import Mapping
from dataclasses import fields
from typing import Any, NamedTuple

from ..base.errors import ConfigError, ParameterError
from ..base.parameters import DEFAULT_T_END, Maneuver, PlantParameters
from ..base.validate import real_number

__all__ = [
    "DEFAULT_T_END",
    "PLANT_KEYS",
    "MANEUVER_KEYS",
    "OPTION_KEYS",
    "TABLES",
    "REFERENCE_KEYS",
    "reference_values",
    "Setup",
    "load_config",
    "resolve_actual_plant",
    "default_values",
    "resolve_parameters",
]


#: Keys of [plant] (= dest names of the CLI options) -> PlantParameters field names.
PLANT_KEYS: dict[str, str] = {
    "m": "m",
    "R": "R",
    "J": "J",
    "JB": "J_B",
    "g": "g",
    "beam_length": "beam_length",
}

#: Keys of [maneuver] -> Maneuver field names (``t_end`` is not a Maneuver field).
MANEUVER_KEYS: dict[str, str] = {
    "r_init": "r_init",
    "r_final": "r_final",
    "t_i": "t_i",
    "t_f": "t_f",
    "t_end": "t_end",
}

#: Keys of [reference] -> what their values must be (the dests of the reference options).
REFERENCE_KEYS: dict[str, str] = {
    "reference": "name",
    "smoothness": "integer",
    "waypoints": "numbers",
    "amplitude": "number",
    "period": "number",
    "reference_file": "string",
    "theta_max": "number",
    "theta_dot_max": "number",
    "r_dot_max": "number",
    "objective": "objective",
}

#: The tables a configuration file may contain, and their keys.
TABLES: dict[str, tuple[str, ...]] = {
    "plant": tuple(PLANT_KEYS),
    "maneuver": tuple(MANEUVER_KEYS),
    "reference": tuple(REFERENCE_KEYS),
    "actual": tuple(PLANT_KEYS),  # the simulated plant (bbtool.loops.rig), keys as in [plant]
}

#: Prefix of the values of [actual] in the mapping load_config returns (``actual_m``, ...).
ACTUAL_PREFIX = "actual_"

#: All keys, in CLI order: the names a flat value mapping uses.
OPTION_KEYS: tuple[str, ...] = tuple(PLANT_KEYS) + tuple(MANEUVER_KEYS)


class Setup(NamedTuple):
    """The resolved parameters of one run: ``plant, maneuver, t_end = setup``.

    Attributes
    ----------
    plant : PlantParameters
        The plant (SI units).
    maneuver : Maneuver
        The maneuver.
    t_end : float
        End of the simulated horizon [s].
    """

    plant: PlantParameters
    maneuver: Maneuver
    t_end: float


def _tables_text() -> str:
    return ", ".join(f"[{name}]" for name in TABLES)


def _suggest(word: str, candidates) -> str:
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    if not close and word.lower() in {c.lower(): c for c in candidates}:
        close = [{c.lower(): c for c in candidates}[word.lower()]]
    if not close and word.replace("-", "_") in candidates:
        close = [word.replace("-", "_")]
    return f" (did you mean '{close[0]}'?)" if close else ""


def _number(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        kind = {str: "a string", bool: "a boolean", list: "an array", dict: "a table"}.get(
            type(value), f"a {type(value).__name__}"
        )
        shown = str(value).lower() if isinstance(value, bool) else repr(value)
        raise ConfigError(f"{where}: {key} must be a number, got {kind} ({shown})")
    return real_number(value, f"{where}: {key}", error=ConfigError)


#: Largest configuration file read [bytes]; a real one is a few hundred bytes.
MAX_CONFIG_BYTES = 1 << 20


def _read_document(shown: str) -> dict:
    """The TOML document of a file of at most MAX_CONFIG_BYTES (OSError passes through)."""
    with open(shown, "rb") as handle:
        data = handle.read(MAX_CONFIG_BYTES + 1)
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(
            f"config file '{shown}' is larger than {MAX_CONFIG_BYTES // 1024} KiB; a "
            "configuration holds only the tables [plant] and [maneuver]"
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file '{shown}' is not UTF-8 text: {exc.reason}") from None
    if text.startswith("\ufeff"):
        raise ConfigError(
            f"config file '{shown}' starts with a byte-order mark (BOM), which TOML does not "
            "allow; save it as UTF-8 without BOM"
        )
    import tomllib  # here: only --config needs the TOML parser (about 10 ms to import)

    try:
        return tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError; also a 5000-digit integer ("Exceeds the limit")
        detail = " ".join(str(exc).split())
        if "integer string conversion" in detail:
            detail = f"an integer has more than {sys.get_int_max_str_digits()} digits"
        raise ConfigError(f"config file '{shown}' is not valid TOML: {detail}") from None


def load_config(path: os.PathLike | str) -> dict[str, float]:
    """Read a configuration file; return its values keyed like the CLI options.

    Parameters
    ----------
    path : path-like
        A TOML file with optional tables ``[plant]`` and ``[maneuver]`` (see the module
        docstring for the keys and their units).

    Returns
    -------
    dict
        ``{key: value}`` for the keys present, with keys from :data:`OPTION_KEYS`
        (e.g. ``{"m": 0.2, "t_end": 10.0}``); values are floats.

    Raises
    ------
    ConfigError
        The file is missing or unreadable, is not valid TOML, has an unknown table or
        key, or a value that is not a finite number.
    """
    try:
        shown = os.fspath(path)
    except TypeError:
        raise ConfigError(
            f"config file must be a path (str or os.PathLike), got {path!r}"
        ) from None
    if isinstance(shown, bytes):
        shown = os.fsdecode(shown)
    try:
        document = _read_document(shown)
    except FileNotFoundError:
        raise ConfigError(f"config file '{shown}' does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config file '{shown}' is a directory, not a TOML file") from None
    except OSError as exc:
        reason = exc.strerror.lower() if exc.strerror else str(exc)
        raise ConfigError(f"cannot read config file '{shown}': {reason}") from None

    values: dict[str, float] = {}
    for table, content in document.items():
        if table not in TABLES:
            home = [name for name, keys in TABLES.items() if table in keys]
            if home:
                raise ConfigError(
                    f"config file '{shown}': key '{table}' must be inside the [{home[0]}] table"
                )
            if not isinstance(content, dict):
                raise ConfigError(
                    f"config file '{shown}': unknown top-level key '{table}'; "
                    f"a config file holds only the tables {_tables_text()}"
                )
            raise ConfigError(
                f"config file '{shown}': unknown table [{table}]{_suggest(table, TABLES)}; "
                f"valid tables are {_tables_text()}"
            )
        if not isinstance(content, dict):
            raise ConfigError(
                f"config file '{shown}': '{table}' must be a table ([{table}]), got {content!r}"
            )
        valid = TABLES[table]
        for key, value in content.items():
            if key not in valid:
                others = [name for name, keys in TABLES.items() if key in keys and name != table]
                hint = f" (it belongs in [{others[0]}])" if others else _suggest(key, valid)
                raise ConfigError(
                    f"config file '{shown}': unknown key '{key}' in [{table}]{hint}; "
                    f"valid keys are {', '.join(valid)}"
                )
            where = f"config file '{shown}', [{table}]"
            if table == "reference":
                values[key] = _reference_value(where, key, value)
            else:
                name = ACTUAL_PREFIX + key if table == "actual" else key
                values[name] = _number(where, key, value)
    return values


def _reference_value(where: str, key: str, value: Any):
    """A value of the [reference] table, checked for its kind (the planners check ranges)."""
    from ..paper.references import REFERENCE_NAMES

    kind = REFERENCE_KEYS[key]
    if kind == "name":
        if value == "optimal":
            raise ConfigError(
                f"{where}: reference 'optimal' is now 'min-time' (the shortest move under "
                "the limits; also min-peak-angle and min-effort objectives)"
            )
        if value not in REFERENCE_NAMES:
            raise ConfigError(
                f"{where}: reference must be one of {', '.join(REFERENCE_NAMES)}, got {value!r}"
            )
        return value
    if kind == "objective":
        from ..paper.min_time import OBJECTIVES

        if value not in OBJECTIVES:
            raise ConfigError(
                f"{where}: objective must be one of {', '.join(OBJECTIVES)}, got {value!r}"
            )
        return value
    if kind == "string":
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{where}: {key} must be a file name (a string), got {value!r}")
        return value
    if kind == "integer":
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"{where}: {key} must be an integer >= 1, got {value!r}")
        return value
    if kind == "numbers":
        if not isinstance(value, list):
            raise ConfigError(f"{where}: {key} must be an array of numbers [T1, R1, ...]")
        return [_number(where, key, v) for v in value]
    return _number(where, key, value)


def reference_values(config: os.PathLike | str | None) -> dict[str, Any]:
    """The [reference] entries of a configuration file (empty without a file).

    Parameters
    ----------
    config : str or os.PathLike or None
        The configuration file (TOML).

    Returns
    -------
    dict
        The entries, by key.
    """
    if config is None:
        return {}
    return {k: v for k, v in load_config(config).items() if k in REFERENCE_KEYS}


def default_values() -> dict[str, float]:
    """The defaults of every key: the paper's values (section 3.1) and t_end = 8 s.

    Returns
    -------
    dict of str to float
        The default of each key (SI units).
    """
    plant, maneuver = PlantParameters(), Maneuver()
    values = {key: getattr(plant, name) for key, name in PLANT_KEYS.items()}
    values.update({key: getattr(maneuver, key) for key in MANEUVER_KEYS if key != "t_end"})
    values["t_end"] = DEFAULT_T_END
    return values


def resolve_parameters(
    config: os.PathLike | str | Mapping[str, float] | None = None,
    overrides: Mapping[str, float | None] | None = None,
) -> Setup:
    """Merge defaults, a configuration file and explicit values into validated parameters.

    Precedence: ``overrides`` (the command line) > ``config`` > :func:`default_values`.

    Parameters
    ----------
    config : path-like, mapping or None
        A configuration file to read with :func:`load_config`, or values already read.
    overrides : mapping or None
        Values keyed like :data:`OPTION_KEYS`; entries that are ``None`` (an option not
        given) are ignored.

    Returns
    -------
    Setup
        ``(plant, maneuver, t_end)``.

    Raises
    ------
    ConfigError
        From :func:`load_config`.
    ParameterError
        An invalid plant or maneuver value (from the dataclasses), or ``t_end`` not a
        finite number after both 0 and t_i.
    """
    values = default_values()
    from_file: set[str] = set()
    if config is not None:
        loaded = config if isinstance(config, Mapping) else load_config(config)
        values.update(loaded)
        from_file = set(loaded)
    for key, value in (overrides or {}).items():
        if key not in values:
            raise TypeError(f"unknown parameter {key!r}; valid names are {', '.join(OPTION_KEYS)}")
        if value is not None:
            values[key] = value
            from_file.discard(key)

    try:
        plant = PlantParameters(**{name: values[key] for key, name in PLANT_KEYS.items()})
        maneuver_fields = {f.name for f in fields(Maneuver)}
        maneuver = Maneuver(
            **{name: values[key] for key, name in MANEUVER_KEYS.items() if name in maneuver_fields}
        )
    except ParameterError as exc:
        # a value of the file is named as the file names it, not by a command-line option
        field_keys = {name: key for key, name in {**PLANT_KEYS, **MANEUVER_KEYS}.items()}
        if field_keys.get(exc.parameter) in from_file:
            exc.parameter = None
        raise
    t_end = real_number(values["t_end"], "t_end",
                        parameter=None if "t_end" in from_file else "t_end")
    if t_end <= maneuver.t_i:
        raise ParameterError(
            f"t_end must be after t_i = {maneuver.t_i:g} s (the output horizon [0, t_end] has "
            f"to contain the start of the maneuver), got t_end = {t_end:g} s"
        )
    if t_end <= 0.0:
        raise ParameterError(
            f"t_end must be positive (outputs are sampled on [0, t_end]), got t_end = {t_end:g} s"
        )
    return Setup(plant, maneuver, t_end)


def resolve_actual_plant(
    design: PlantParameters,
    config: os.PathLike | str | Mapping[str, float] | None = None,
    overrides: Mapping[str, float | None] | None = None,
) -> PlantParameters | None:
    """The simulated plant of ``[actual]`` and the ``--actual-*`` options, or None.

    Each value defaults to the design plant's (``design``); ``overrides`` are keyed like
    :data:`PLANT_KEYS` (``m, R, J, JB, g``) and win over the file.  None when neither
    gives any value: the simulated plant is the design plant.

    Parameters
    ----------
    design : PlantParameters
        The plant the controller is designed for.
    config : str or os.PathLike or mapping, optional
        A configuration file, or its ``[actual]`` table.
    overrides : mapping, optional
        Values of the ``--actual-*`` options (None: not given).

    Returns
    -------
    PlantParameters or None
        The simulated plant.
    """
    values = {}
    if config is not None:
        document = config if isinstance(config, Mapping) else load_config(config)
        values = {
            key[len(ACTUAL_PREFIX) :]: value
            for key, value in document.items()
            if key.startswith(ACTUAL_PREFIX)
        }
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    if not values:
        return None
    unknown = set(values) - set(PLANT_KEYS)
    if unknown:
        raise TypeError(f"unknown plant keys {sorted(unknown)}; valid are {', '.join(PLANT_KEYS)}")
    try:
        return design.replace(**{PLANT_KEYS[k]: v for k, v in values.items()})
    except ParameterError as exc:
        raise ParameterError(f"actual plant: {exc}") from None
