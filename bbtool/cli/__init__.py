"""The ``bbtool`` command line (see DESIGN.md, "Command line contract").

Structure
---------
* Every subcommand is a module of this package (``plan``, ``rank``, ``gains``,
  ``simulate``, ``reproduce``, ``sweep``, ...) with two functions: ``add_parser(subparsers,
  parents)``, which adds its parser (passing ``parents=parents`` so it gets the common
  plant/maneuver options and ``--config``) and sets ``handler=run``, and ``run(args) ->
  int``, which translates the options, calls the library and writes its outputs.  Name the
  module in :data:`bbtool.cli.main.SUBCOMMANDS` (it is imported when its parser is built;
  running one subcommand builds and imports that one alone); :func:`build_parser` does the
  rest.
* :mod:`bbtool.cli.common` holds the parser class, the argparse types, the options shared
  by the subcommands and the helpers of the handlers; :mod:`bbtool.cli.rig_options` the
  options of a closed loop on a real rig.
* Handlers import the numerical modules lazily, so ``bbtool --help`` stays fast.

Exit status 1 means "ran, but the closed loop did not converge" and a diverged closed
loop is an error like bad input, status 2 with a ``bbtool: error:`` line (``simulate``,
``reproduce``; see :data:`EXIT_NOT_CONVERGED`, :data:`EXIT_DIVERGED`).

Errors
------
Any :class:`bbtool.base.errors.BBToolError`, and every usage error argparse finds, is
printed as the single line ``bbtool: error: <message>`` on stderr with exit status 2;
Ctrl-C exits with status 130.  Anything else is a bug: it is reported on one line as an
internal error, with exit status 3.
"""

from ..base.lazy import lazy_getattr
from .common import (
    EXIT_DIVERGED,
    EXIT_NOT_CONVERGED,
    MAX_SAMPLES,
    PROG,
    UsageError,
    convergence_message,
)
from .main import SUBCOMMANDS, build_parser, main

#: What ``bbtool reproduce`` writes (defined with the experiments, imported on first use).
__getattr__ = lazy_getattr(__name__, globals(), {"REPRODUCE_FILES": "studies.tables"})

__all__ = [
    "main",
    "build_parser",
    "UsageError",
    "SUBCOMMANDS",
    "PROG",
    "MAX_SAMPLES",
    "EXIT_NOT_CONVERGED",
    "EXIT_DIVERGED",
    "convergence_message",
    "REPRODUCE_FILES",
]
