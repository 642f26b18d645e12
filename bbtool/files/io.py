"""Atomic file output: CSV tables, JSON documents and matplotlib figures.

Every writer builds the file under a temporary name in the destination's own directory
and moves it into place with :func:`os.replace` only once it is complete and flushed to
disk.  So whatever goes wrong (an exception while formatting or drawing, a full disk,
Ctrl-C), no half-written file is left behind and an existing file of the same name is
kept byte for byte.  A path that cannot be written raises :class:`~bbtool.base.errors.OutputError`
(a :class:`bbtool.base.errors.BBToolError`) naming the path and the reason.

* :func:`write_csv` -- one header row, ``t`` first, one column per named signal.
* :func:`write_json` / :func:`to_json` -- numpy scalars and arrays converted; strict JSON.
* :func:`save_figure` -- ``Figure.savefig`` (PNG unless the file name says otherwise), in
  the fixed style of :func:`figure_style`; :func:`figure_formats` -- the formats that can
  be saved on this machine.
* :func:`check_writable` -- validate an output path before a long computation.
* :class:`OutputSet` -- every output of one command staged, then committed together (or
  not at all); :func:`write_stdout` -- standard output, with errors as OutputError.

Output paths that are symbolic links (to a regular file or to nothing) and existing
read-only files are refused rather than written through or silently replaced.
"""

from __future__ import annotations

import io
import json
import math
import os
import secrets
import shutil
import stat
import sys
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from typing import IO, Any

import numpy as np

from ..base.errors import OutputError

__all__ = [
    "OutputSet",
    "write_csv",
    "write_json",
    "write_stdout",
    "write_text",
    "to_json",
    "save_figure",
    "check_writable",
    "is_special_file",
    "format_csv",
    "figure_style",
    "figure_formats",
]

_FORBIDDEN_IN_NAMES = (",", '"', "\n", "\r")


# -- paths -----------------------------------------------------------------------------------
#: Longest file name (one path component) most file systems take [bytes].
NAME_MAX = 255


def _display(path: str) -> str:
    return f"'{path}'"


def _reason(exc: OSError) -> str:
    return exc.strerror.lower() if exc.strerror else str(exc)


def _refuse_link(shown: str) -> None:
    """OutputError for an output path that is a symbolic link (to a file or to nothing)."""
    target = os.readlink(shown)
    resolved = os.path.realpath(shown)
    directory = os.path.dirname(resolved)
    where = (
        f"in directory {_display(directory)}"
        if os.path.isdir(directory)
        else f"in directory {_display(directory)}, which does not exist"
    )
    raise OutputError(
        f"cannot write {_display(shown)}: it is a symbolic link to {_display(target)} ({where}); "
        "bbtool does not write through symbolic links: remove the link or name the file itself"
    )


def _target(path: os.PathLike | str) -> tuple[str, str, bool]:
    """(name shown in messages, real path to write, whether it is a special file).

    An existing special file (``/dev/null``, ``/dev/stdout``, a named pipe) cannot be
    replaced and is written straight through instead, also when it is reached through a
    symbolic link.  A symbolic link to a regular file or to nothing is refused, as is an
    existing read-only file.  Raises OutputError for names that cannot be written.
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
    if os.path.islink(shown):
        _refuse_link(shown)
    if len(os.fsencode(os.path.basename(shown))) > NAME_MAX:
        raise OutputError(
            f"cannot write {_display(shown)}: the file name is longer than {NAME_MAX} bytes"
        )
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
    if mode is not None and (not mode & 0o222 or not os.access(real, os.W_OK)):
        raise OutputError(
            f"cannot write {_display(shown)}: the existing file is read-only; make it "
            "writable or remove it to have it replaced"
        )
    return shown, real, False


def is_special_file(path: os.PathLike | str) -> bool:
    """Whether ``path`` is an existing special file (``/dev/null``, a named pipe, a
    terminal; also through a symbolic link), which outputs write straight through.

    Parameters
    ----------
    path : str or os.PathLike
        A path.

    Returns
    -------
    bool
        True for a special file.
    """
    try:
        mode = os.stat(path).st_mode
    except (OSError, TypeError, ValueError):
        return False
    return not stat.S_ISREG(mode) and not stat.S_ISDIR(mode)


def check_writable(path: os.PathLike | str) -> None:
    """Raise OutputError now if ``path`` clearly cannot be written later.

    Checks that the directory exists, that ``path`` is not a directory, a symbolic link
    or a read-only file, and that the directory is writable.  Call it for every output
    option before a long computation; the writers still report any failure that only
    shows itself when writing.

    Parameters
    ----------
    path : str or os.PathLike
        The output path.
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


def _temporary_name(directory: str, base: str, suffix: str = "") -> str:
    """A hidden, random name next to ``base`` that fits in NAME_MAX bytes."""
    token = secrets.token_hex(4)
    room = NAME_MAX - len(f"..{token}.tmp{suffix}".encode())
    prefix = os.fsencode(base)[:room].decode("utf-8", errors="ignore")
    return os.path.join(directory, f".{prefix}.{token}.tmp{suffix}")


def _create_temporary(shown: str, directory: str, base: str, suffix: str = "") -> tuple[int, str]:
    for _ in range(100):
        tmp = _temporary_name(directory, base, suffix)
        try:
            # 0o666 and the process umask give the permissions a plain open() would.
            flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(f"cannot write {_display(shown)}: {_reason(exc)}") from exc
    raise OutputError(  # pragma: no cover - 100 collisions of a 32-bit random name
        f"cannot write {_display(shown)}: no free temporary file name"
    )


def _discard(path: str) -> None:
    with suppress(OSError):
        os.unlink(path)


# -- staged outputs ---------------------------------------------------------------------------
class _Staged:
    """One staged output: a complete temporary file, or the bytes for a special file."""

    def __init__(self, shown: str, real: str, tmp: str = "", data: bytes | None = None) -> None:
        self.shown, self.real, self.tmp, self.data = shown, real, tmp, data
        self.marker = False


class OutputSet:
    """All the outputs of one command, committed together or not at all.

    Each output is written completely to a temporary file in its destination's own
    directory (:meth:`csv`, :meth:`json`, :meth:`figure`, :meth:`path`); text for standard
    output is kept (:meth:`stdout`).  :meth:`commit` then writes special files
    (``/dev/null``, pipes) and standard output, and moves every temporary file over its
    destination with :func:`os.replace`.  Used as a context manager the set commits when
    the block ends normally and :meth:`discard`-s every temporary file on any exception
    (KeyboardInterrupt, the SIGTERM of ``bbtool``, a full disk), so a failing command
    leaves no new or changed file behind::

        outputs = OutputSet(inputs={"configuration": config_path})
        outputs.check(args.out, args.plot)      # before the long computation
        ...
        with outputs:
            outputs.figure(args.plot, fig)
            outputs.csv(args.out, table)
            outputs.stdout(text)

    A *marker* output (``json(..., marker=True)``, e.g. ``summary.json``) says that a set
    of files is complete: an existing one is removed before the other files are replaced,
    and the new one is moved into place last.

    Parameters
    ----------
    inputs : mapping of str to path-like, optional
        Files the command reads, by a label for the messages (``{"configuration": path}``;
        the command line labels them by their options); naming one as an output is an
        OutputError.  ``None`` values are ignored.
    input_directories : mapping of str to path-like, optional
        Directories the command reads (``{"checkpoint": path}``): naming the directory
        or any file inside it as an output is an OutputError.
    """

    def __init__(
        self,
        inputs: Mapping[str, Any] | None = None,
        input_directories: Mapping[str, Any] | None = None,
    ) -> None:
        self._inputs, self._input_directories = (
            {os.path.realpath(os.fspath(path)): label
             for label, path in (paths or {}).items() if path is not None}
            for paths in (inputs, input_directories)
        )
        self._staged: list[_Staged] = []
        self._stdout: list[str] = []

    # -- checks ---------------------------------------------------------------------------
    def _refuse_inputs_and_repeats(self, shown: str, real: str) -> None:
        if real in self._inputs:
            raise OutputError(
                f"cannot write {_display(shown)}: it is the {self._inputs[real]} file this "
                "command reads; name another output file"
            )
        for directory, label in self._input_directories.items():
            if real == directory or real.startswith(directory.rstrip(os.sep) + os.sep):
                raise OutputError(
                    f"cannot write {_display(shown)}: it is inside the {label} directory "
                    f"{_display(directory)} this command reads and writes; name a file "
                    "outside it"
                )
        if any(item.real == real for item in self._staged):
            raise OutputError(f"cannot write {_display(shown)} twice in one command")

    def check(self, *paths: os.PathLike | str | None) -> None:
        """Raise OutputError now for an output path that cannot be written later.

        ``None`` entries (options not given) are skipped; see :func:`check_writable`.

        Parameters
        ----------
        *paths : str or os.PathLike or None
            The output paths.
        """
        for path in paths:
            if path is None:
                continue
            check_writable(path)
            shown, real, _ = _target(path)
            self._refuse_inputs_and_repeats(shown, real)

    # -- staging --------------------------------------------------------------------------
    @contextmanager
    def _staging(self, path: os.PathLike | str, binary: bool) -> Iterator[IO]:
        shown, real, special = _target(path)
        self._refuse_inputs_and_repeats(shown, real)
        if special:
            buffer = io.BytesIO() if binary else io.StringIO(newline="")
            yield buffer
            data = buffer.getvalue()
            self._staged.append(
                _Staged(shown, real, data=data if binary else data.encode("utf-8"))
            )
            return
        directory, base = os.path.split(real)
        fd, tmp = _create_temporary(shown, directory, base)
        try:
            with _open_handle(fd, binary) as handle:
                yield handle
                handle.flush()
                os.fsync(handle.fileno())
            _keep_permissions(tmp, real)
        except BaseException as exc:
            _discard(tmp)
            if isinstance(exc, OSError):
                raise OutputError(f"cannot write {_display(shown)}: {_reason(exc)}") from exc
            raise
        self._staged.append(_Staged(shown, real, tmp=tmp))

    def text(self, path: os.PathLike | str, text: str) -> None:
        """Stage a UTF-8 text file.

        Parameters
        ----------
        path : str or os.PathLike
            The output file.
        text : str
            The text.
        """
        with self._staging(path, binary=False) as handle:
            handle.write(text)

    def csv(self, path: os.PathLike | str, columns: Mapping[str, Any]) -> None:
        """Stage the CSV table of :func:`write_csv`.

        Parameters
        ----------
        path : str or os.PathLike
            The output file.
        columns : mapping of str to array_like
            The columns, ``t`` first.
        """
        self.text(path, format_csv(columns))

    def json(self, path: os.PathLike | str, obj: Any, *, marker: bool = False) -> None:
        """Stage :func:`to_json` of ``obj``; ``marker=True`` makes it the completion marker.

        Parameters
        ----------
        path : str or os.PathLike
            The output file.
        obj : object
            What :func:`to_json` accepts.
        marker : bool, optional
            Write it last, after every other file (its presence says the set is complete).
        """
        self.text(path, to_json(obj))
        self._staged[-1].marker = marker

    def figure(self, path: os.PathLike | str, fig: Any, **savefig_kwargs: Any) -> None:
        """Stage ``fig.savefig`` in the format of the file extension (PNG without one).

        Parameters
        ----------
        path : str or os.PathLike
            The output file; its extension gives the format.
        fig : Figure
            The figure.
        **savefig_kwargs
            Passed to ``fig.savefig``.
        """
        fmt = _figure_format(_target(path)[0], fig)
        with self._staging(path, binary=True) as handle, figure_style():
            fig.savefig(handle, format=fmt, **savefig_kwargs)

    def path(self, path: os.PathLike | str, suffix: str = "") -> str:
        """Stage a file that the caller writes itself: returns the temporary name to use.

        ``suffix`` ends the temporary name (e.g. ``.gif`` for writers that choose the
        format from the name).  Writing the file completely is the caller's job.

        Parameters
        ----------
        path : str or os.PathLike
            The final output file.
        suffix : str, optional
            The end of the temporary name.

        Returns
        -------
        str
            The temporary name to write.
        """
        shown, real, special = _target(path)
        self._refuse_inputs_and_repeats(shown, real)
        if special:
            directory, base = tempfile.gettempdir(), "bbtool-output"
        else:
            directory, base = os.path.split(real)
        fd, tmp = _create_temporary(shown, directory, base, suffix)
        os.close(fd)
        if not special:
            _keep_permissions(tmp, real)
        self._staged.append(_Staged(shown, real, tmp=tmp, data=b"" if special else None))
        return tmp

    def stdout(self, text: str) -> None:
        """Keep ``text`` for standard output; it is printed by :meth:`commit`.

        Parameters
        ----------
        text : str
            The text.
        """
        self._stdout.append(text)

    # -- commit ---------------------------------------------------------------------------
    def commit(self) -> None:
        """Write special files and standard output, then move every staged file into place.

        A reader that goes away early (``--out /dev/stdout | head -1``) is not a failure:
        what it did not read is dropped, every other output is still written, and standard
        output is silenced for the rest of the run (``_reader_may_leave``).

        Raises OutputError (and discards what is left) if any of it fails.
        """
        try:
            for item in self._staged:
                if item.data is not None:
                    with _reader_may_leave():
                        _write_special(item)
            if self._stdout:
                with _reader_may_leave():
                    write_stdout("".join(self._stdout))
                self._stdout.clear()
            files = [item for item in self._staged if item.data is None]
            markers = [item for item in files if item.marker]
            for item in markers:
                with suppress(FileNotFoundError):
                    os.unlink(item.real)
            for item in [i for i in files if not i.marker] + markers:
                try:
                    os.replace(item.tmp, item.real)
                except OSError as exc:
                    raise OutputError(
                        f"cannot write {_display(item.shown)}: {_reason(exc)}"
                    ) from exc
                item.tmp = ""
        finally:
            self.discard()

    def discard(self) -> None:
        """Remove every temporary file not yet moved into place; forget the staged outputs."""
        for item in self._staged:
            if item.tmp:
                _discard(item.tmp)
        self._staged.clear()
        self._stdout.clear()

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, exc_type, exc, traceback) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


def _keep_permissions(tmp: str, real: str) -> None:
    with suppress(FileNotFoundError):
        # Keep the permissions of a file being replaced.
        os.chmod(tmp, stat.S_IMODE(os.stat(real).st_mode))


@contextmanager
def _reader_may_leave() -> Iterator[None]:
    """Within the block, a BrokenPipeError (the reader of a pipe or of standard output
    went away, e.g. ``| head``) ends the write quietly; standard output then points to
    the null device, so that no later write or the flush at exit fails."""
    try:
        yield
    except BrokenPipeError:
        silence_stdout()


def silence_stdout() -> None:
    """Point standard output at the null device (after its reader went away)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _write_special(item: _Staged) -> None:
    """Write a staged special file (a device or pipe) straight through."""
    data = item.data
    if item.tmp:  # staged with OutputSet.path: the caller wrote a temporary file
        with open(item.tmp, "rb") as handle:
            data = handle.read()
    try:
        with open(os.open(item.real, os.O_WRONLY | getattr(os, "O_BINARY", 0)), "wb") as h:
            h.write(data)
    except BrokenPipeError:
        raise  # the reader went away ("--out /dev/stdout | head"): not a path problem
    except OSError as exc:
        raise OutputError(f"cannot write {_display(item.shown)}: {_reason(exc)}") from exc


def write_stdout(text: str) -> None:
    """Write ``text`` to standard output and flush it.

    A closed standard output or one that cannot take the text (``> /dev/full``) raises
    OutputError ``cannot write standard output: ...``; a reader that went away
    (``| head``) raises BrokenPipeError as before.

    Parameters
    ----------
    text : str
        The text.
    """
    stream = sys.stdout
    if stream is None:
        raise OutputError("cannot write standard output: it is closed")
    try:
        stream.write(text)
        stream.flush()
    except BrokenPipeError:
        raise
    except (OSError, ValueError) as exc:  # ValueError: "I/O operation on closed file"
        reason = _reason(exc) if isinstance(exc, OSError) else "it is closed"
        raise OutputError(f"cannot write standard output: {reason}") from None


@contextmanager
def _atomic_open(path: os.PathLike | str, *, binary: bool) -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success move it over ``path``.

    A one-file :class:`OutputSet`: on any exception (including KeyboardInterrupt) the
    temporary file is removed and ``path`` is untouched.  OSErrors become OutputError
    naming ``path``.
    """
    with OutputSet() as outputs, outputs._staging(path, binary) as handle:
        yield handle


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
    """The CSV text of :func:`write_csv` (header row, ``t`` first, LF line ends).

    Parameters
    ----------
    columns : mapping of str to array_like
        The columns, ``t`` first, of equal length.

    Returns
    -------
    str
        The CSV text.
    """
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
    with OutputSet() as outputs:
        outputs.csv(path, columns)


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

    Parameters
    ----------
    obj : object
        Dicts, lists, strings, numbers, numpy scalars and arrays.

    Returns
    -------
    str
        The JSON text.
    """
    return json.dumps(_jsonable(obj, ""), indent=2, allow_nan=False) + "\n"


def write_json(path: os.PathLike | str, obj: Any) -> None:
    """Write :func:`to_json` of ``obj`` to ``path`` atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The output file.
    obj : object
        What :func:`to_json` accepts.
    """
    with OutputSet() as outputs:
        outputs.json(path, obj)


def write_text(path: os.PathLike | str, text: str) -> None:
    """Write ``text`` to ``path`` atomically (OutputError if it cannot be written).

    Parameters
    ----------
    path : str or os.PathLike
        The output file.
    text : str
        The text (UTF-8).
    """
    with OutputSet() as outputs:
        outputs.text(path, text)


# -- figures ---------------------------------------------------------------------------------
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


@contextmanager
def figure_style() -> Iterator[None]:
    """matplotlib's default style (whatever the caller's matplotlibrc says) in a block.

    matplotlib reads a ``matplotlibrc`` from the working directory, ``MATPLOTLIBRC`` and
    the user's configuration directory; any of them would change a figure's size,
    resolution, fonts and colours.  Inside the block matplotlib's own defaults hold (those
    of :func:`matplotlib.pyplot.rcdefaults`; the backend and other session settings are left
    alone).  Every figure is drawn (:func:`bbtool.plots.style.styled`) and saved
    (:meth:`OutputSet.figure`) in it.

    Returns
    -------
    contextlib.AbstractContextManager
        The block in which matplotlib's defaults hold.
    """
    import logging  # here: the commands that draw nothing do not import it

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


def figure_formats(fig: Any) -> dict[str, str]:
    """{extension: description} of the formats ``fig`` can be saved in on this machine.

    ``pgf`` needs a TeX installation (``xelatex`` by default), which many machines lack.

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


def _figure_format(shown: str, fig: Any) -> str:
    extension = os.path.splitext(shown)[1].lower().lstrip(".")
    if not extension:
        return "png"
    supported = figure_formats(fig)
    if extension not in supported:
        missing = " (it needs a TeX installation, not found here)" if extension == "pgf" else ""
        raise OutputError(
            f"cannot write {_display(shown)}: unsupported figure format '.{extension}'{missing} "
            f"(supported: {', '.join(sorted(supported))})"
        )
    return extension


def save_figure(path: os.PathLike | str, fig: Any, **savefig_kwargs: Any) -> None:
    """Save a matplotlib Figure atomically with ``fig.savefig``, in the fixed style.

    The format follows the file extension (``.png``, ``.pdf``, ``.svg``, ...); a name
    without an extension gets PNG.  Extra keyword arguments go to ``savefig``.

    Parameters
    ----------
    path : str or os.PathLike
        The output file; its extension gives the format.
    fig : Figure
        The figure.
    **savefig_kwargs
        Passed to ``fig.savefig``.
    """
    with OutputSet() as outputs:
        outputs.figure(path, fig, **savefig_kwargs)
