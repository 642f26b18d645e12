"""The ``bbtool`` entry point: the parser of every subcommand and :func:`main`."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from importlib import import_module
from typing import Any

import numpy as np

from ..base.errors import BBToolError
from .common import _COMMON_OPTIONS, PROG, UsageError, _common_parser, _Parser, error_message


# -- registry and entry point ---------------------------------------------------------------
def _add_parser_of(command: str) -> Callable[[Any, Sequence[argparse.ArgumentParser]], None]:
    """``add_parser`` of the module ``bbtool.cli.<command>``, imported when first called
    (running one subcommand compiles and imports that one's module only)."""

    def add_parser(subparsers: Any, parents: Sequence[argparse.ArgumentParser]) -> None:
        import_module(f"{__package__}.{command}").add_parser(subparsers, parents)

    add_parser.command = command
    add_parser.__qualname__ = f"{command}.add_parser"
    return add_parser


#: Functions ``(subparsers, parents) -> None`` adding one subcommand each, in help order.
SUBCOMMANDS: tuple[Callable[[Any, Sequence[argparse.ArgumentParser]], None], ...] = tuple(
    _add_parser_of(command)
    for command in (
        "plan", "rank", "gains", "simulate", "reproduce", "sweep", "atlas", "montecarlo",
        "compare", "export",
    )
)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("bbtool")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "unknown"


class _VersionAction(argparse._VersionAction):
    """``--version``, looking the version up only when asked (importlib.metadata is slow)."""

    def __call__(self, parser, namespace, values, option_string=None):
        self.version = f"%(prog)s {_version()}"
        super().__call__(parser, namespace, values, option_string)


def command_name(add_parser: Callable) -> str:
    """The subcommand an entry of :data:`SUBCOMMANDS` adds (``plan``): its ``command``, or
    the name of the module that defines it."""
    return getattr(add_parser, "command", None) or add_parser.__module__.rsplit(".", 1)[-1]


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``bbtool`` argument parser with every subcommand of :data:`SUBCOMMANDS`.

    With ``command`` (a subcommand's name) it has that subcommand alone: what :func:`main`
    needs to run it, without building (and importing the modules behind the defaults of)
    the others.
    """
    parser = _Parser(
        prog=PROG,
        description="Ball-and-beam trajectory planning and time-varying control "
        "(H. Sira-Ramirez).  Run 'bbtool COMMAND --help' for a command's options.",
    )
    parser.add_argument("--version", action=_VersionAction)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for add_parser in SUBCOMMANDS:
        if command is not None and command_name(add_parser) != command:
            continue
        # a parent of its own for every subcommand: a subcommand that redefines a common
        # option (conflict_handler="resolve", as atlas does with --r-final) edits the
        # parent's actions, which must not change the option in the other subcommands
        add_parser(subparsers, [_common_parser()])
    return parser


def _one_line(exc: BaseException, options=None) -> str:
    """The message of ``exc`` on one line; a bbtool error's parameters named by their
    options (:func:`bbtool.cli.common.error_message`, ``options`` the command's)."""
    text = error_message(exc, options) if isinstance(exc, BBToolError) else str(exc)
    text = " ".join(text.split())
    return text or type(exc).__name__


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The parser of every subcommand of ``parser``, by name."""
    (action,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def _refuse_leading_common_option(argv: Sequence[str]) -> None:
    # "bbtool --m 0.2 plan" would otherwise read "0.2" as the command name.
    if argv:
        flag = argv[0].split("=", 1)[0]
        if flag in {option[0] for option in _COMMON_OPTIONS} | {"--config"}:
            raise UsageError(f"{flag} goes after the command, e.g. '{PROG} plan {flag} ...'")


#: Exit status after Ctrl-C (128 + SIGINT) and after SIGTERM (128 + SIGTERM).
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


#: Exit status when the reader of standard output went away before the command could
#: finish writing it (128 + SIGPIPE).
EXIT_BROKEN_PIPE = 141


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that it unwinds like Ctrl-C."""


def _raise_terminated(signum: int, frame: Any) -> None:
    raise _Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``bbtool`` with ``argv`` (default ``sys.argv[1:]``); return the exit status.

    0 on success; 1 when ``simulate`` or ``reproduce`` ran but a closed loop did not
    converge (:data:`EXIT_NOT_CONVERGED`); 2 after a one-line ``bbtool: error: ...`` on
    stderr for bad input (any :class:`bbtool.base.errors.BBToolError` or usage error, also an
    output or standard output that cannot be written) and for a closed loop that diverged
    (:data:`EXIT_DIVERGED`); 3 for an internal error; 130 on Ctrl-C (with the one line
    ``bbtool: interrupted``) and 143 on SIGTERM, which are handled alike: the staged
    outputs are removed and nothing is written.  A reader of standard output that goes
    away while the outputs are written costs nothing else (the status is the run's own);
    elsewhere it gives 141 (128 + SIGPIPE), silently.
    """
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    backend = _agg_backend_environment()
    try:
        return _main(argv)
    except _Terminated:  # arrived outside _main's handlers (e.g. while they ran)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        _interrupted_line()
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        backend()


def _agg_backend_environment() -> Callable[[], None]:
    """Set ``MPLBACKEND=Agg`` for this run (and the dask workers it starts) unless
    matplotlib is already imported; return the function that restores the environment.

    The command line only writes figure files, never opens a window, so the user's
    ``MPLBACKEND`` (perhaps an interactive or a misspelt backend, which matplotlib
    refuses as soon as it is imported, even by a run that draws nothing) does not apply.
    """
    if "matplotlib" in sys.modules:
        return lambda: None
    saved = os.environ.get("MPLBACKEND")
    os.environ["MPLBACKEND"] = "Agg"

    def restore() -> None:
        if saved is None:
            os.environ.pop("MPLBACKEND", None)
        else:
            os.environ["MPLBACKEND"] = saved

    return restore


def _interrupted_line() -> None:
    """The one line of a run stopped by Ctrl-C (SIGTERM is silent, as for other tools)."""
    try:
        sys.stderr.write(f"{PROG}: interrupted\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass


def _main(argv: Sequence[str] | None) -> int:
    options: set[str] = set()  # the command's options, once it is known
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        _refuse_leading_common_option(argv)
        # "bbtool plan ...": the parser of plan alone (anything else: the whole parser)
        named = {command_name(add_parser) for add_parser in SUBCOMMANDS}
        parser = build_parser(argv[0] if argv and argv[0] in named else None)
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help and --version
            return exc.code if isinstance(exc.code, int) else 0
        commands = _subcommands(parser)
        if args.command in commands:
            options = set(commands[args.command]._option_string_actions)
        if args.command is None:
            raise UsageError(
                f"no command given; choose one of {', '.join(commands)} "
                f"(see '{PROG} --help')"
            )
        # Floating-point trouble from extreme inputs surfaces as a one-line error (the
        # validations, ensure_finite, the JSON encoder); numpy's RuntimeWarnings would only
        # add lines of noise to stderr.
        with np.errstate(all="ignore"):
            return int(args.handler(args))
    except BBToolError as exc:
        sys.stderr.write(f"{PROG}: error: {_one_line(exc, options)}\n")
        sys.stderr.flush()
        return 2
    except _Terminated:
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        _interrupted_line()
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # before Exception, of which it is a subclass
        # The reader of stdout went away (e.g. "| head") outside the outputs' commit, which
        # handles it itself: silence the flush at exit; 141 = 128 + SIGPIPE, as for a
        # command killed by it (never 1, which means "did not converge").
        from ..files.io import silence_stdout

        silence_stdout()
        return EXIT_BROKEN_PIPE
    except Exception as exc:  # a bug: still one line, never a bare traceback
        sys.stderr.write(
            f"{PROG}: internal error (please report it): {type(exc).__name__}: {_one_line(exc)}\n"
        )
        sys.stderr.flush()
        return 3
