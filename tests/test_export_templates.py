"""The C templates of bbtool.files.export: shipped with the package, filled in completely."""

from __future__ import annotations

import dataclasses
import fnmatch
import tomllib
from importlib.resources import files
from pathlib import Path

import pytest

from bbtool.files.export import c_source, controller_export
from bbtool.loops.rig import Rig
from bbtool.studies.scenarios import Scenario

ROOT = Path(__file__).resolve().parents[1]


def test_every_template_is_package_data():
    """A template that the package data of pyproject.toml does not name would be missing
    from a wheel: every file of bbtool/files/c matches one of its patterns."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = config["tool"]["setuptools"]["package-data"]["bbtool.files"]
    names = sorted(p.name for p in (ROOT / "bbtool" / "files" / "c").iterdir())
    assert names, "no templates found"
    for name in names:
        assert any(fnmatch.fnmatch(f"c/{name}", pattern) for pattern in patterns), name
    shipped = {p.name for p in files("bbtool.files").joinpath("c").iterdir()}
    assert set(names) <= shipped


@pytest.mark.parametrize("scenario", [Scenario("state"), Scenario("state", rig=Rig(delay=2)),
                                      Scenario("output", integral_pole=-3.0)],
                         ids=["paper", "delay", "output_integral"])
def test_every_placeholder_is_filled(scenario):
    """No ``$`` of a template's placeholders is left in the C of either form or precision,
    and no line is left holding only whitespace where a block was empty."""
    export = controller_export(scenario, 0.01)
    forms = ["table"] + (["polynomial"] if export.polynomials else [])
    for form in forms:
        for single in (False, True):
            for text in c_source(dataclasses.replace(export, form=form), single=single):
                assert "$" not in text, (form, single)
                assert all(line == line.rstrip() for line in text.splitlines()), (form, single)
                assert text.endswith("\n") and not text.endswith("\n\n")
