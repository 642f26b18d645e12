"""The parser sphinx-argparse documents: bbtool's own, with its help texts made reST-safe.

The help strings write absolute values as ``|x|`` and alternatives as ``a|b``; reST would
read ``|x|`` as a substitution, so every bar in a help text or description is escaped.
Nothing else changes: the page shows the options, defaults and help of
:func:`bbtool.cli.main.build_parser`.
"""

from __future__ import annotations

import argparse


def _escape(text):
    return text.replace("|", "\\|") if isinstance(text, str) else text


def _escape_parser(parser: argparse.ArgumentParser, seen: set[int]) -> None:
    if id(parser) in seen:
        return
    seen.add(id(parser))
    parser.description = _escape(parser.description)
    parser.epilog = _escape(parser.epilog)
    for group in parser._action_groups:
        group.description = _escape(group.description)
    for action in parser._actions:
        if action.help is not argparse.SUPPRESS:
            action.help = _escape(action.help)
        if isinstance(action, argparse._SubParsersAction):
            for choice in action._choices_actions:
                choice.help = _escape(choice.help)
            for sub in action.choices.values():
                _escape_parser(sub, seen)


def build_parser() -> argparse.ArgumentParser:
    """:func:`bbtool.cli.main.build_parser` with every subcommand, help texts escaped."""
    from bbtool.cli.main import build_parser as bbtool_parser

    parser = bbtool_parser()
    _escape_parser(parser, set())
    return parser
