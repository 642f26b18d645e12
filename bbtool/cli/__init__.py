"""The ``bbtool`` command line (see DESIGN.md, "Command line contract").

Structure
---------
* Every subcommand is a module of this package (``plan``, ``rank``, ``gains``,
  ``simulate``, ``reproduce``, ``sweep``) with two functions: ``add_parser(subparsers,
  parents)``, which adds its parser (passing ``parents=parents`` so it gets the common
  plant/maneuver options and ``--config``) and sets ``handler=run``, and ``run(args) ->
  int``, which does the work and returns the exit status.  Name the module in
  :data:`bbtool.cli.main.SUBCOMMANDS` (it is imported when its parser is built; running
  one subcommand builds and imports that one alone); :func:`build_parser` does the rest.
* :mod:`bbtool.cli.common` holds the parser class, the argparse types, the common options
  and the helpers shared by the handlers.
* Shared helpers for handlers: :func:`resolve_setup` (defaults < ``--config`` < options
  -> ``Setup(plant, maneuver, t_end)``), :func:`sample_times`, :func:`check_outputs`,
  :func:`print_json`, :func:`save_figure_and_close`, :func:`ensure_finite`, and
  :func:`bbtool.files.io.write_csv` / :func:`bbtool.files.io.write_json`.  Option helpers:
  :func:`add_samples_option`, :func:`add_out_option`, :func:`add_json_option`,
  :func:`add_plot_option`; argparse types :func:`finite_float`, :func:`sample_count`.
* Handlers import the numerical modules lazily, so ``bbtool --help`` stays fast and a
  module that is not there yet only breaks the subcommands that need it.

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
    DEFAULT_SAMPLES,
    EXIT_DIVERGED,
    EXIT_NOT_CONVERGED,
    MAX_SAMPLES,
    PROG,
    UsageError,
    add_json_option,
    add_out_option,
    add_plot_option,
    add_samples_option,
    add_state_option,
    check_outputs,
    convergence_message,
    ensure_finite,
    finite_float,
    print_json,
    resolve_setup,
    sample_count,
    sample_times,
    save_figure_and_close,
    scenario_from_args,
    simulation_columns,
    use_agg_backend,
)
from .main import SUBCOMMANDS, build_parser, main

#: The names of the subcommand modules and experiments, imported only when asked for:
#: running one subcommand then compiles and imports its own module alone.
_LAZY = {
    "gains_table": ("studies.tables", "gain_columns"),
    "rank_table": ("studies.tables", "rank_columns"),
    "rank_summary": ("studies.tables", "rank_summary"),
    "rank_verdicts": ("studies.tables", "rank_verdicts"),
    "REPRODUCE_FILES": ("cli.reproduce", "REPRODUCE_FILES"),
}

__getattr__ = lazy_getattr(__name__, globals(), _LAZY)

__all__ = [
    "main",
    "build_parser",
    "UsageError",
    "SUBCOMMANDS",
    "PROG",
    "DEFAULT_SAMPLES",
    "MAX_SAMPLES",
    "finite_float",
    "sample_count",
    "add_samples_option",
    "add_out_option",
    "add_json_option",
    "add_plot_option",
    "resolve_setup",
    "sample_times",
    "check_outputs",
    "ensure_finite",
    "print_json",
    "save_figure_and_close",
    "use_agg_backend",
    "add_state_option",
    "simulation_columns",
    "scenario_from_args",
    "convergence_message",
    "EXIT_NOT_CONVERGED",
    "EXIT_DIVERGED",
    "REPRODUCE_FILES",
    "rank_table",
    "rank_verdicts",
    "rank_summary",
    "gains_table",
]
