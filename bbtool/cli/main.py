"""The ``bbtool`` entry point: the parser of every subcommand and :func:`main`."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from ..errors import BBToolError
from . import compare, gains, plan, rank, reproduce, simulate, sweep
from .common import _COMMON_OPTIONS, PROG, UsageError, _common_parser, _Parser

# -- registry and entry point ---------------------------------------------------------------
#: Functions ``(subparsers, parents) -> None`` adding one subcommand each, in help order.
SUBCOMMANDS: tuple[Callable[[Any, Sequence[argparse.ArgumentParser]], None], ...] = (
    plan.add_parser,
    rank.add_parser,
    gains.add_parser,
    simulate.add_parser,
    reproduce.add_parser,
    sweep.add_parser,
    compare.add_parser,
)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("bbtool")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    """The ``bbtool`` argument parser with every subcommand of :data:`SUBCOMMANDS`."""
    parser = _Parser(
        prog=PROG,
        description="Ball-and-beam trajectory planning and time-varying control "
        "(H. Sira-Ramirez).  Run 'bbtool COMMAND --help' for a command's options.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    parents = [_common_parser()]
    for add_parser in SUBCOMMANDS:
        add_parser(subparsers, parents)
    return parser


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _commands(parser: argparse.ArgumentParser) -> Iterable[str]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices


def _refuse_leading_common_option(argv: Sequence[str]) -> None:
    # "bbtool --m 0.2 plan" would otherwise read "0.2" as the command name.
    if argv:
        flag = argv[0].split("=", 1)[0]
        if flag in {option[0] for option in _COMMON_OPTIONS} | {"--config"}:
            raise UsageError(f"{flag} goes after the command, e.g. '{PROG} plan {flag} ...'")


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``bbtool`` with ``argv`` (default ``sys.argv[1:]``); return the exit status.

    0 on success; 1 when ``simulate`` or ``reproduce`` ran but a closed loop did not
    converge (:data:`EXIT_NOT_CONVERGED`); 2 after a one-line ``bbtool: error: ...`` on
    stderr for bad input (any :class:`bbtool.errors.BBToolError` or usage error) and for a
    closed loop that diverged (:data:`EXIT_DIVERGED`); 3 for an internal error; 130 on
    Ctrl-C.
    """
    try:
        parser = build_parser()
        argv = list(sys.argv[1:] if argv is None else argv)
        _refuse_leading_common_option(argv)
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help and --version
            return exc.code if isinstance(exc.code, int) else 0
        if args.command is None:
            raise UsageError(
                f"no command given; choose one of {', '.join(_commands(parser))} "
                f"(see '{PROG} --help')"
            )
        # Floating-point trouble from extreme inputs surfaces as a one-line error (the
        # validations, ensure_finite, the JSON encoder); numpy's RuntimeWarnings would only
        # add lines of noise to stderr.
        with np.errstate(all="ignore"):
            return int(args.handler(args))
    except BBToolError as exc:
        sys.stderr.write(f"{PROG}: error: {_one_line(exc)}\n")
        sys.stderr.flush()
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # before Exception, of which it is a subclass
        # The reader of stdout went away (e.g. "| head"); silence the flush at exit.
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return 1
    except Exception as exc:  # a bug: still one line, never a bare traceback
        sys.stderr.write(
            f"{PROG}: internal error (please report it): {type(exc).__name__}: {_one_line(exc)}\n"
        )
        sys.stderr.flush()
        return 3
