"""The run options of the studies are exported from ``bbtool`` without slowing its import,
and the defaults the command line shows are the library's own."""

import inspect
import subprocess
import sys

import bbtool
from bbtool.cli import build_parser
from bbtool.studies import distributed, tables
from bbtool.studies.scenarios import Scenario


def test_run_options_and_executors_are_exported_from_bbtool():
    assert bbtool.RunOptions is distributed.RunOptions
    assert bbtool.SerialExecutor is distributed.SerialExecutor
    assert bbtool.DaskExecutor is distributed.DaskExecutor
    assert {"RunOptions", "SerialExecutor", "DaskExecutor"} <= set(bbtool.__all__)


def test_importing_bbtool_loads_no_study_module():
    code = ("import sys, bbtool; print(sorted(m for m in sys.modules "
            "if m.startswith('bbtool.studies') or m in ('numpy', 'control')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_the_sample_count_and_horizon_defaults_agree_everywhere():
    scenario = Scenario()
    for command in ("plan", "gains", "simulate", "montecarlo", "compare", "export"):
        args = build_parser(command).parse_args([command])
        assert args.samples == scenario.samples, command
    for function in (tables.plan_table, tables.gains_table):
        parameters = inspect.signature(function).parameters
        assert parameters["samples"].default == scenario.samples
        assert parameters["t_end"].default == scenario.t_end
    assert scenario.t_end == 8.0 and (scenario.timepts[1] - scenario.timepts[0]) == 0.01


def test_the_chunk_size_defaults_are_the_studies_own():
    from bbtool.studies.montecarlo import CHUNK_SIZE

    default = {c: build_parser(c).parse_args([c]).chunk_size
               for c in ("sweep", "atlas", "montecarlo", "compare")}
    assert default == {"sweep": distributed.DEFAULT_CHUNK_SIZE,
                       "atlas": distributed.DEFAULT_CHUNK_SIZE, "montecarlo": CHUNK_SIZE,
                       "compare": None}
