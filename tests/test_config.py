"""Configuration files (bbtool.files.config) and the precedence command line > file > defaults."""

import csv
import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbtool.base.errors import BBToolError, ConfigError, ParameterError
from bbtool.cli import main
from bbtool.files.config import (
    DEFAULT_T_END,
    OPTION_KEYS,
    Setup,
    default_values,
    load_config,
    resolve_parameters,
)

PAPER = {
    "m": 0.11,
    "R": 0.015,
    "J": 1e-2,
    "JB": 1e-5,
    "g": 9.81,
    "beam_length": 1.0,
    "r_init": 0.8,
    "r_final": 0.3,
    "t_i": 2.0,
    "t_f": 5.5,
    "t_end": 8.0,
}


def write(tmp_path: Path, text: str, name: str = "bb.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def read_csv(path: Path) -> dict[str, list[float]]:
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    header, body = rows[0], rows[1:]
    return {name: [float(row[i]) for row in body] for i, name in enumerate(header)}


# -- defaults --------------------------------------------------------------------------------
def test_defaults_are_the_paper_values():
    assert default_values() == PAPER
    assert DEFAULT_T_END == 8.0
    assert set(OPTION_KEYS) == set(PAPER)
    plant, maneuver, t_end = resolve_parameters()
    assert (plant.m, plant.R, plant.J, plant.J_B, plant.g) == (0.11, 0.015, 1e-2, 1e-5, 9.81)
    assert (maneuver.r_init, maneuver.r_final, maneuver.t_i, maneuver.t_f) == (0.8, 0.3, 2, 5.5)
    assert t_end == 8.0


# -- reading files ---------------------------------------------------------------------------
def test_full_file_is_read_with_option_names(tmp_path):
    path = write(
        tmp_path,
        """
        [plant]
        m = 0.2
        R = 0.02
        J = 0.03
        JB = 4e-5
        g = 9.8
        [maneuver]
        r_init = 0.7
        r_final = 0.25
        t_i = 1
        t_f = 6.5
        t_end = 12
        """,
    )
    values = load_config(path)
    assert values == {
        "m": 0.2,
        "R": 0.02,
        "J": 0.03,
        "JB": 4e-5,
        "g": 9.8,
        "r_init": 0.7,
        "r_final": 0.25,
        "t_i": 1.0,
        "t_f": 6.5,
        "t_end": 12.0,
    }
    assert all(type(v) is float for v in values.values())  # TOML integers become floats
    setup = resolve_parameters(path)
    assert isinstance(setup, Setup)
    assert setup.plant.J_B == 4e-5 and setup.plant.m == 0.2
    assert setup.maneuver.t_i == 1.0 and setup.maneuver.t_f == 6.5
    assert setup.t_end == 12.0


def test_empty_file_and_partial_tables(tmp_path):
    assert load_config(write(tmp_path, "")) == {}
    assert load_config(write(tmp_path, "[plant]\n[maneuver]\n")) == {}
    assert load_config(write(tmp_path, "# only a comment\n[maneuver]\nt_f = 6\n")) == {"t_f": 6.0}


def check_config_error(path: Path, *fragments: str) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, message
    assert isinstance(info.value, BBToolError) and isinstance(info.value, ValueError)
    return message


def test_missing_file(tmp_path):
    check_config_error(tmp_path / "nope.toml", "does not exist")


def test_directory_instead_of_file(tmp_path):
    check_config_error(tmp_path, "is a directory")


def test_malformed_toml_names_the_line(tmp_path):
    path = write(tmp_path, "[plant]\nm = 0.2\nR = = 3\n")
    check_config_error(path, "not valid TOML", "line 3")


def test_unclosed_table_header(tmp_path):
    check_config_error(write(tmp_path, "[plant\nm = 1\n"), "not valid TOML")


def test_unknown_table_lists_the_valid_ones(tmp_path):
    message = check_config_error(write(tmp_path, "[plnt]\nm = 1\n"), "unknown table [plnt]")
    assert "[plant], [maneuver]" in message
    assert "did you mean 'plant'" in message


def test_unknown_key_is_named_and_valid_keys_listed(tmp_path):
    message = check_config_error(
        write(tmp_path, "[plant]\nmass = 0.2\n"), "unknown key 'mass' in [plant]"
    )
    assert "valid keys are m, R, J, JB, g" in message


def test_unknown_key_in_maneuver(tmp_path):
    message = check_config_error(
        write(tmp_path, "[maneuver]\nr-init = 0.5\n"), "unknown key 'r-init' in [maneuver]"
    )
    assert "did you mean 'r_init'" in message
    assert "valid keys are r_init, r_final, t_i, t_f, t_end" in message


def test_field_name_J_B_is_not_the_option_name(tmp_path):
    check_config_error(write(tmp_path, "[plant]\nJ_B = 1e-5\n"), "'J_B'", "did you mean 'JB'")


def test_key_in_the_wrong_table(tmp_path):
    check_config_error(write(tmp_path, "[plant]\nt_end = 9\n"), "'t_end'", "belongs in [maneuver]")


def test_top_level_keys(tmp_path):
    check_config_error(write(tmp_path, "m = 0.2\n"), "'m' must be inside the [plant] table")
    check_config_error(write(tmp_path, "colour = 1\n"), "unknown top-level key 'colour'")
    check_config_error(write(tmp_path, "plant = 3\n"), "'plant' must be a table")


@pytest.mark.parametrize(
    ("line", "fragments"),
    [
        ('m = "0.2"', ("m must be a number", "string", "'0.2'")),
        ("m = true", ("m must be a number", "boolean", "true")),
        ("m = [0.1, 0.2]", ("m must be a number", "array")),
        ("m = 1979-05-27", ("m must be a number",)),
        ("m = {value = 1}", ("m must be a number", "table")),
        ("m = nan", ("m must be a finite number", "nan")),
        ("m = inf", ("m must be a finite number", "inf")),
        ("g = -inf", ("g must be a finite number",)),
    ],
)
def test_wrong_value_types(tmp_path, line, fragments):
    check_config_error(write(tmp_path, f"[plant]\n{line}\n"), "[plant]", *fragments)


def test_maneuver_value_type(tmp_path):
    check_config_error(write(tmp_path, "[maneuver]\nt_end = 'soon'\n"), "t_end must be a number")


def test_invalid_values_from_the_file_are_refused_by_the_dataclasses(tmp_path):
    with pytest.raises(ParameterError, match="m must be a positive finite number"):
        resolve_parameters(write(tmp_path, "[plant]\nm = -0.1\n"))
    with pytest.raises(ParameterError, match="t_f must be greater than t_i"):
        resolve_parameters(write(tmp_path, "[maneuver]\nt_f = 1.5\n"))


# -- t_end -----------------------------------------------------------------------------------
@pytest.mark.parametrize("t_end", [2.0, 1.0, -3.0])
def test_t_end_must_be_after_t_i(t_end):
    with pytest.raises(ParameterError, match=r"^t_end must be after t_i = 2 s") as info:
        resolve_parameters(overrides={"t_end": t_end})
    assert f"got t_end = {t_end:g} s" in str(info.value)


def test_t_end_must_be_positive_even_when_t_i_is_negative():
    with pytest.raises(ParameterError, match="t_end must be positive"):
        resolve_parameters(overrides={"t_i": -5.0, "t_f": -1.0, "t_end": 0.0})
    assert resolve_parameters(overrides={"t_i": -5.0, "t_f": -1.0, "t_end": 0.5}).t_end == 0.5


@pytest.mark.parametrize("bad", [math.nan, math.inf, "x"])
def test_t_end_must_be_finite(bad):
    with pytest.raises(ParameterError, match="t_end must be a finite number"):
        resolve_parameters(overrides={"t_end": bad})


def test_unknown_override_is_a_programming_error():
    with pytest.raises(TypeError, match="unknown parameter 'mass'"):
        resolve_parameters(overrides={"mass": 1.0})


# -- precedence ------------------------------------------------------------------------------
def test_precedence_cli_over_file_over_default(tmp_path):
    path = write(tmp_path, "[plant]\nm = 0.2\ng = 9.0\n[maneuver]\nr_init = 0.6\nt_end = 9\n")
    plant, maneuver, t_end = resolve_parameters(path, {"g": 10.0, "t_end": None, "r_final": 0.1})
    assert plant.m == 0.2  # file
    assert plant.g == 10.0  # command line beats file
    assert plant.R == 0.015  # default
    assert maneuver.r_init == 0.6  # file
    assert maneuver.r_final == 0.1  # command line beats default
    assert t_end == 9.0  # None means "not given": the file's value stays


def test_precedence_on_the_plan_output(tmp_path, capsys):
    """CLI beats file beats default, seen in the CSV that `bbtool plan` writes."""
    config = write(
        tmp_path,
        "[plant]\nm = 0.2\ng = 9.0\n[maneuver]\nr_init = 0.6\nr_final = 0.2\nt_end = 9\n",
    )
    out = tmp_path / "plan.csv"
    options = ["--config", str(config), "--samples", "10", "--out", str(out)]
    code = main(["plan", *options, "--g", "10", "--r-final", "0.4"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    table = read_csv(out)
    assert table["t"][-1] == 9.0  # t_end from the file (default 8)
    assert table["r_ref"][0] == 0.6  # r_init from the file (default 0.8)
    assert table["r_ref"][-1] == pytest.approx(0.4, abs=1e-15)  # r_final from the CLI
    # At rest before t_i the nominal is an equilibrium: tau* = m g r.  m from the file
    # (0.2, default 0.11) and g from the CLI (10, file 9.0).
    assert table["tau_ref"][0] == pytest.approx(0.2 * 10.0 * 0.6, rel=1e-14)

    # Now the command line overrides the file's t_end and m too.
    code = main(["plan", *options, "--t-end", "7", "--m", "0.3"])
    assert code == 0
    table = read_csv(out)
    assert table["t"][-1] == 7.0
    assert table["tau_ref"][0] == pytest.approx(0.3 * 9.0 * 0.6, rel=1e-14)
    assert table["r_ref"][-1] == pytest.approx(0.2, abs=1e-15)


def test_config_errors_through_the_cli(tmp_path, capsys):
    config = write(tmp_path, "[plant]\nmass = 1\n")
    assert main(["plan", "--config", str(config)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("bbtool: error: config file ")
    assert "unknown key 'mass' in [plant]" in captured.err
    assert captured.err.count("\n") == 1


# Three valid values per key such that every combination is a valid setup.
CHOICES = {
    "m": (0.11, 0.2, 0.3),
    "R": (0.015, 0.02, 0.025),
    "J": (1e-2, 2e-2, 3e-2),
    "JB": (1e-5, 2e-5, 3e-5),
    "g": (9.81, 9.0, 10.0),
    "beam_length": (1.0, 1.5, 2.0),
    "r_init": (0.8, 0.7, 0.6),
    "r_final": (0.3, 0.2, 0.1),
    "t_i": (2.0, 1.0, 1.5),
    "t_f": (5.5, 6.0, 7.0),
    "t_end": (8.0, 9.0, 10.0),
}


@settings(max_examples=60, deadline=None)
@given(
    in_file=st.sets(st.sampled_from(OPTION_KEYS)),
    on_cli=st.sets(st.sampled_from(OPTION_KEYS)),
)
def test_precedence_property(in_file, on_cli):
    file_values = {key: CHOICES[key][1] for key in in_file}
    cli_values = {key: (CHOICES[key][2] if key in on_cli else None) for key in OPTION_KEYS}
    plant_keys = ("m", "R", "J", "JB", "g", "beam_length")
    lines = ["[plant]"] + [f"{k} = {v!r}" for k, v in file_values.items() if k in plant_keys]
    lines += ["[maneuver]"] + [
        f"{k} = {v!r}" for k, v in file_values.items() if k not in plant_keys
    ]
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "c.toml"
        path.write_text("\n".join(lines) + "\n")
        plant, maneuver, t_end = resolve_parameters(path, cli_values)
    got = {
        "m": plant.m,
        "R": plant.R,
        "J": plant.J,
        "JB": plant.J_B,
        "g": plant.g,
        "beam_length": plant.beam_length,
        "r_init": maneuver.r_init,
        "r_final": maneuver.r_final,
        "t_i": maneuver.t_i,
        "t_f": maneuver.t_f,
        "t_end": t_end,
    }
    for key in OPTION_KEYS:
        source = 2 if key in on_cli else 1 if key in in_file else 0
        assert got[key] == CHOICES[key][source], key
