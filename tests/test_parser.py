"""The parser of every subcommand keeps the common options intact.

A subcommand that redefines a common option (atlas: --r-final is a grid there) must not
change that option in the other subcommands (argparse's conflict resolution edits the
actions of a shared parent parser).
"""

import argparse

import pytest

from bbtool.cli import build_parser
from bbtool.cli.common import _COMMON_OPTIONS


def _subparsers():
    parser = build_parser()
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return action.choices


@pytest.mark.parametrize("name", sorted(set(_subparsers()) - {"atlas"}))
def test_common_options_are_options_in_every_subcommand(name):
    parser = _subparsers()[name]
    optionals = {s for a in parser._actions for s in a.option_strings}
    for flag, *_ in _COMMON_OPTIONS:
        assert flag in optionals, (name, flag)
    args = parser.parse_args(["--r-final", "0.5"])
    assert args.r_final == 0.5
    with pytest.raises(Exception, match="unrecognized arguments: --samp 5"):
        parser.parse_args(["--samp", "5"])


def test_atlas_reads_r_final_as_a_grid():
    args = _subparsers()["atlas"].parse_args(["--r-final", "0.1", "0.9", "5"])
    assert list(args.r_final_grid) == ["0.1", "0.9", "5"]
