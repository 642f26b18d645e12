"""Atomic file output: CSV tables, JSON documents and matplotlib figures.

Every writer builds the file under a temporary name in the destination's own directory
and moves it into place with :func:`os.replace` only once it is complete and flushed to
disk.  So whatever goes wrong (an exception while formatting or drawing, a full disk,
Ctrl-C), no half-written file is left behind and an existing file of the same name is
kept byte for byte.  A path that cannot be written raises :class:`OutputError` (a
:class:`bbtool.errors.BBToolError`) naming the path and the reason.

* :func:`write_csv` -- one header row, ``t`` first, one column per named signal.
* :func:`write_json` / :func:`to_json` -- numpy scalars and arrays converted; strict JSON.
* :func:`save_figure` -- ``Figure.savefig`` (PNG unless the file name says otherwise).
* :func:`check_writable` -- validate an output path before a long computation.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import stat
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from typing import IO, Any

import numpy as np

from .errors import OutputError

__all__ = ["write_csv", "write_json", "write_text", "to_json", "save_figure", "check_writable",
           "format_csv"]

_FORBIDDEN_IN_NAMES = (",", '"', "\n", "\r")


# -- paths -----------------------------------------------------------------------------------
def _display(path: str) -> str:
    return f"'{path}'"


def _reason(exc: OSError) -> str:
    return exc.strerror.lower() if exc.strerror else str(exc)


def _target(path: os.PathLike | str) -> tuple[str, str, bool]:
    """(name shown in messages, real path to write, whether it is a special file).

    Symbolic links are followed, so writing through a link replaces the file it points
    to (not the link).  An existing special file (``/dev/null``, ``/dev/stdout``, a named
    pipe) cannot be replaced and is written straight through instead.  Raises
    OutputError for names that cannot be written.
    """
    try:
        shown = os.fspath(path)
    except TypeError:
        raise OutputError(f"cannot write {path!r}: not a file name") from None
    if isinstance(shown, bytes):
        shown = os.fsdecode(shown)
    if shown == "":
        raise OutputError("cannot write '': the file name is empty")
    if shown.endswith(os.sep) or (os.altsep and shown.endswith(os.altsep)):
        raise OutputError(f"cannot write {_display(shown)}: the name ends in a path separator")
    try:
        mode = os.stat(shown).st_mode
    except OSError:
        mode = None
    if mode is not None and stat.S_ISDIR(mode):
        raise OutputError(f"cannot write {_display(shown)}: it is a directory")
    if mode is not None and not stat.S_ISREG(mode):
        return shown, shown, True
    real = os.path.realpath(shown)
    parent = os.path.dirname(real)
    shown_parent = os.path.dirname(shown) or "."
    if not os.path.exists(parent):
        raise OutputError(
            f"cannot write {_display(shown)}: directory {_display(shown_parent)} does not exist"
        )
    if not os.path.isdir(parent):
        raise OutputError(
            f"cannot write {_display(shown)}: {_display(shown_parent)} is not a directory"
        )
    return shown, real, False


def check_writable(path: os.PathLike | str) -> None:
    """Raise OutputError now if ``path`` clearly cannot be written later.

    Checks that the directory exists, that ``path`` is not a directory and that the
    directory is writable.  Call it for every output option before a long computation;
    the writers still report any failure that only shows itself when writing.
    """
    shown, real, special = _target(path)
    if special:
        if not os.access(real, os.W_OK):
            raise OutputError(f"cannot write {_display(shown)}: permission denied")
        return
    if not os.access(os.path.dirname(real), os.W_OK | os.X_OK):
        raise OutputError(
            f"cannot write {_display(shown)}: permission denied "
            f"(directory {_display(os.path.dirname(shown) or '.')} is not writable)"
        )


def _open_handle(fd: int, binary: bool) -> IO:
    if binary:
        return os.fdopen(fd, "wb")
    return os.fdopen(fd, "w", encoding="utf-8", newline="")


@contextmanager
def _atomic_open(path: os.PathLike | str, *, binary: bool) -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success move it over ``path``.

    On any exception (including KeyboardInterrupt) the temporary file is removed and
    ``path`` is untouched.  OSErrors become OutputError naming ``path``.
    """
    shown, real, special = _target(path)
    if special:
        try:
            with _open_handle(os.open(real, os.O_WRONLY | getattr(os, "O_BINARY", 0)), binary) as h:
                yield h
        except BrokenPipeError:
            raise  # the reader went away ("--out /dev/stdout | head"): not a path problem
        except OSError as exc:
            raise OutputError(f"cannot write {_display(shown)}: {_reason(exc)}") from exc
        return
    directory, base = os.path.split(real)
    fd, tmp = -1, ""
    for _ in range(100):
        tmp = os.path.join(directory, f".{base}.{secrets.token_hex(4)}.tmp")
        try:
            # 0o666 and the process umask give the permissions a plain open() would.
            fd = os.open(
                tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666
            )
            break
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(f"cannot write {_display(shown)}: {_reason(exc)}") from exc
    else:  # pragma: no cover - 100 collisions of a 32-bit random name
        raise OutputError(f"cannot write {_display(shown)}: no free temporary file name")
    try:
        with _open_handle(fd, binary) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        with suppress(FileNotFoundError):
            # Keep the permissions of a file being replaced.
            os.chmod(tmp, stat.S_IMODE(os.stat(real).st_mode))
        os.replace(tmp, real)
    except BaseException as exc:
        with suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {_display(shown)}: {_reason(exc)}") from exc
        raise


# -- CSV -------------------------------------------------------------------------------------
def _format_column(name: str, values: np.ndarray) -> list[str]:
    kind = values.dtype.kind
    if kind == "b":
        return ["1" if v else "0" for v in values.tolist()]
    if kind in "iu":
        return [str(v) for v in values.tolist()]
    if kind == "f":
        # repr of a Python float is the shortest string that round-trips exactly.
        return [repr(v) for v in values.astype(float).tolist()]
    raise TypeError(f"CSV column {name!r} has unsupported dtype {values.dtype} (need real numbers)")


def format_csv(columns: Mapping[str, Any]) -> str:
    """The CSV text of :func:`write_csv` (header row, ``t`` first, LF line ends)."""
    if "t" not in columns:
        raise ValueError(f"a CSV table needs a 't' column first; got columns {list(columns)}")
    names = ["t"] + [name for name in columns if name != "t"]
    arrays = []
    for name in names:
        if not isinstance(name, str) or not name or any(c in name for c in _FORBIDDEN_IN_NAMES):
            raise ValueError(f"invalid CSV column name {name!r}")
        array = np.asarray(columns[name])
        if array.ndim != 1:
            raise ValueError(
                f"CSV column {name!r} must be one-dimensional, got shape {array.shape}"
            )
        arrays.append(array)
    length = len(arrays[0])
    for name, array in zip(names, arrays, strict=True):
        if len(array) != length:
            raise ValueError(f"CSV column {name!r} has {len(array)} rows, 't' has {length}")
    formatted = [_format_column(name, array) for name, array in zip(names, arrays, strict=True)]
    lines = [",".join(names)]
    lines.extend(",".join(row) for row in zip(*formatted, strict=True))
    return "\n".join(lines) + "\n"


def write_csv(path: os.PathLike | str, columns: Mapping[str, Any]) -> None:
    """Write a table atomically: one header row, ``t`` first, then the other columns in order.

    Parameters
    ----------
    path : path-like
        Destination file.  Its directory must exist.
    columns : mapping of str to 1-D array
        Equal-length columns; must include ``t``.  Floats are written with ``repr``
        (shortest exact round trip, e.g. ``0.8``, ``1e-05``, ``nan``), integers and
        booleans as integers.

    Raises
    ------
    OutputError
        If the file cannot be written; an existing file is then left unchanged.
    """
    text = format_csv(columns)
    with _atomic_open(path, binary=False) as handle:
        handle.write(text)


# -- JSON ------------------------------------------------------------------------------------
def _jsonable(obj: Any, where: str) -> Any:
    if isinstance(obj, np.ndarray):
        return [_jsonable(v, f"{where}[{i}]") for i, v in enumerate(obj.tolist())]
    if isinstance(obj, np.generic):
        return _jsonable(obj.item(), where)
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        if not math.isfinite(obj):
            raise OutputError(
                f"cannot encode {where or 'the value'} as JSON: {obj!r} is not a finite number"
            )
        return float(obj)
    if isinstance(obj, Mapping):
        out = {}
        for key, value in obj.items():
            if isinstance(key, np.generic):
                key = key.item()
            if not isinstance(key, str):
                raise TypeError(
                    f"JSON object keys must be strings, got {key!r} in {where or 'root'}"
                )
            out[key] = _jsonable(value, f"{where}.{key}" if where else f"'{key}'")
        return out
    if isinstance(obj, list | tuple):
        return [_jsonable(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    raise TypeError(f"cannot encode {type(obj).__name__} {obj!r} as JSON ({where or 'root'})")


def to_json(obj: Any) -> str:
    """Strict JSON text of ``obj`` (2-space indent, trailing newline).

    numpy scalars and arrays become numbers and lists.  NaN and infinities, which JSON
    cannot represent, raise OutputError naming the offending entry.
    """
    return json.dumps(_jsonable(obj, ""), indent=2, allow_nan=False) + "\n"


def write_json(path: os.PathLike | str, obj: Any) -> None:
    """Write :func:`to_json` of ``obj`` to ``path`` atomically."""
    text = to_json(obj)
    with _atomic_open(path, binary=False) as handle:
        handle.write(text)


def write_text(path: os.PathLike | str, text: str) -> None:
    """Write ``text`` to ``path`` atomically (OutputError if it cannot be written)."""
    with _atomic_open(path, binary=False) as handle:
        handle.write(text)


# -- figures ---------------------------------------------------------------------------------
def _figure_format(shown: str, fig: Any) -> str:
    extension = os.path.splitext(shown)[1].lower().lstrip(".")
    if not extension:
        return "png"
    supported = fig.canvas.get_supported_filetypes()
    if extension not in supported:
        raise OutputError(
            f"cannot write {_display(shown)}: unsupported figure format '.{extension}' "
            f"(supported: {', '.join(sorted(supported))})"
        )
    return extension


def save_figure(path: os.PathLike | str, fig: Any, **savefig_kwargs: Any) -> None:
    """Save a matplotlib Figure atomically with ``fig.savefig``.

    The format follows the file extension (``.png``, ``.pdf``, ``.svg``, ...); a name
    without an extension gets PNG.  Extra keyword arguments go to ``savefig``.
    """
    shown = _target(path)[0]
    fmt = _figure_format(shown, fig)
    with _atomic_open(path, binary=True) as handle:
        fig.savefig(handle, format=fmt, **savefig_kwargs)
