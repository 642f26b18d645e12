"""The numpydoc Examples sections of the public modules run as doctests.

Each module listed must have examples (so that a module losing them fails here), and every
example must give the output its docstring shows.
"""

import doctest
import importlib

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

#: modules whose public functions and classes carry Examples sections
MODULES = [
    "bbtool.paper",
    "bbtool.loops",
    "bbtool.base.poles",
    "bbtool.paper.model",
    "bbtool.paper.planning",
    "bbtool.paper.references",
    "bbtool.paper.min_time",
    "bbtool.paper.exact",
    "bbtool.design.feedback",
    "bbtool.design.observer",
    "bbtool.paper.silverman",
    "bbtool.plots.planning",
    "bbtool.plots.closed_loop",
    "bbtool.studies.explorer",
    "bbtool.studies.tables",
    "bbtool.base.lazy",
    "bbtool.loops.diagram",
    "bbtool.studies.scenarios",
    "bbtool.design.lqr",
    "bbtool.design.weights",
    "bbtool.paper.specs",
    "bbtool.studies.sweep",
    "bbtool.studies.atlas",
    "bbtool.studies.compare",
    "bbtool.studies.montecarlo",
    "bbtool.studies.distributed",
    "bbtool.sim.batch",
    "bbtool.loops.rig",
    "bbtool.loops.sampled",
    "bbtool.design.integral",
    # the package docstrings that show their layer's workflow
    "bbtool.base",
    "bbtool.paper",
    "bbtool.loops",
    "bbtool.sim",
    "bbtool.plots",
    "bbtool.files",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples_in_docstrings(name):
    module = importlib.import_module(name)
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    result = doctest.testmod(module, optionflags=flags, report=True, verbose=False)
    assert result.attempted > 0, f"{name} has no Examples to run"
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {name} failed"
