"""The library speaks its own vocabulary: errors name the API's parameters, the command
line names its options, references and designs are built from a name and values, and
numbers follow one rule in every entry point."""

import ast
import math
import re
from pathlib import Path

import numpy as np
import pytest

from bbtool.base.errors import BBToolError, ParameterError, PoleError
from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.base.validate import number_array, real_number, state_vector
from bbtool.cli import main
from bbtool.cli.common import error_message, option_flag
from bbtool.design.gain_bound import validate_max_gain
from bbtool.design.weights import (
    DEFAULT_KALMAN_V,
    DEFAULT_LQR_Q,
    DESIGNS,
    KalmanWeights,
    LQRWeights,
    design_weights,
)
from bbtool.paper.planning import RestToRest
from bbtool.paper.references import OBJECTIVES, REFERENCE_NAMES, Harmonic, Waypoints
from bbtool.paper.specs import REFERENCE_PARAMETERS, reference_from_spec
from bbtool.studies.scenarios import Scenario, scenario_from_spec

PACKAGE = Path(__file__).resolve().parents[1] / "bbtool"
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z-]*")
#: Other programs' command lines, quoted whole in a message.
QUOTED_COMMANDS = re.compile(r"'(bbtool|dask) [^']*'")


def _raised_strings(tree: ast.AST):
    """The string constants inside every ``raise`` statement of a module."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Raise) and node.exc is not None:
            for inner in ast.walk(node.exc):
                if isinstance(inner, ast.Constant) and isinstance(inner.value, str):
                    yield node.lineno, inner.value


def test_no_library_error_names_a_command_line_option():
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if "cli" in path.relative_to(PACKAGE).parts:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        found += [f"{path.relative_to(PACKAGE)}:{line}: {text!r}"
                  for line, text in _raised_strings(tree)
                  if FLAG.search(QUOTED_COMMANDS.sub("", text))]
    assert found == []


def test_the_check_above_can_fail():
    tree = ast.parse('raise ValueError("--lqr-q must be 4 numbers")')
    assert [text for _, text in _raised_strings(tree) if FLAG.search(text)]
    tree = ast.parse('raise ValueError("the r_dot-max of -0.5 m")')
    assert not [text for _, text in _raised_strings(tree) if FLAG.search(text)]


# -- errors carry the parameter; the command line names the option ---------------------------
@pytest.fixture
def refused(capsys):
    def check(argv, fragment):
        code = main([str(a) for a in argv])
        out, err = capsys.readouterr()
        assert code == 2 and out == "" and err.count("\n") == 1, err
        assert fragment in err, err
        return err

    return check


@pytest.mark.parametrize("call, parameter, start", [
    (lambda: Harmonic(period=1e-300), "period", "Harmonic.period must be a positive time"),
    (lambda: LQRWeights(q=(1, -1, 1, 1)), "lqr_q", "lqr_q (LQR state weight Q): every entry"),
    (lambda: LQRWeights(r=0.0), "lqr_r", "lqr_r (LQR input weight R) must be a positive"),
    (lambda: KalmanWeights(v=-1.0), "kalman_v", "kalman_v (Kalman measurement noise V)"),
    (lambda: PlantParameters(J_B=0.0), "J_B", "PlantParameters.J_B must be a positive"),
    (lambda: reference_from_spec("rest", amplitude=0.1), "amplitude",
     "amplitude applies to reference 'harmonic', not to reference 'rest'"),
    (lambda: design_weights("ltv", lqr_r=3.0), "lqr_r",
     "lqr_r weights the design 'lqr' and cannot apply to design 'ltv'"),
])  # fmt: skip
def test_api_errors_name_the_parameter(call, parameter, start):
    with pytest.raises(ParameterError) as info:
        call()
    assert info.value.parameter == parameter
    assert str(info.value).startswith(start), str(info.value)
    assert "--" not in str(info.value)


@pytest.mark.parametrize("argv, fragment", [
    (["plan", "--reference", "harmonic", "--period", "1e-300"],
     "bbtool: error: --period must be a positive time of at least 0.001 s, got 1e-300 s"),
    (["gains", "--design", "lqr", "--lqr-r", "0"],
     "bbtool: error: --lqr-r (LQR input weight R) must be a positive finite number, got 0.0"),
    (["plan", "--JB", "0"], "bbtool: error: --JB must be a positive finite number, got 0.0"),
    (["simulate", "--design", "lqr", "--integral", "-2"],
     "bbtool: error: --integral places a fifth pole, but the lqr design places no poles: for "
     "integral action with design 'lqr' give the weight of the integral state instead, "
     "--lqr-qi [1/(m^2 s^2)]"),
])  # fmt: skip
def test_the_command_line_names_its_options(refused, argv, fragment):
    refused(argv, fragment)


def test_a_value_from_the_config_file_keeps_its_name(refused, tmp_path):
    config = tmp_path / "c.toml"
    config.write_text("[plant]\nJB = 0.0\n", encoding="utf-8")
    err = refused(["plan", "--config", config], "PlantParameters.J_B must be a positive")
    assert "--JB" not in err


def test_error_message_rewrites_only_the_parameters_it_carries():
    exc = ParameterError("PlantParameters.m must be positive, got m = 0", parameter="m")
    assert error_message(exc) == "--m must be positive, got m = 0"
    assert error_message(exc, {"--R"}) == str(exc)  # a command without --m
    assert error_message(ParameterError("m must be positive")) == "m must be positive"
    both = BBToolError("t_end too long (or skip them with sweep=False)",
                       parameter=("t_end", "sweep=False"))
    assert error_message(both) == "--t-end too long (or skip them with --no-sweep)"
    assert (option_flag("lqr_q"), option_flag("integral_pole")) == ("--lqr-q", "--integral")


def test_a_study_chunk_keeps_the_parameter_of_its_failure():
    from bbtool.studies.distributed import ChunkError, run_chunk

    def failing(argument, start, stop):
        raise ParameterError("lqr_q (LQR state weight Q) is bad", parameter="lqr_q")

    with pytest.raises(ChunkError) as info:
        run_chunk(failing, None, 0, 2)
    assert info.value.parameter == "lqr_q"
    assert "--lqr-q (LQR state weight Q) is bad" in error_message(info.value)


# -- references and designs from a spec ------------------------------------------------------
def test_every_reference_name_has_its_values():
    assert set(REFERENCE_PARAMETERS) == set(REFERENCE_NAMES)
    assert OBJECTIVES[0] == "min-time"


def test_a_harmonic_from_its_spec_is_the_harmonic():
    maneuver = Maneuver(0.5, 0.5, 1.0, 3.0)
    spec = reference_from_spec("harmonic", maneuver, amplitude=0.05, period=2.0)
    direct = Harmonic(0.5, 0.05, 2.0, 1.0, 3.0)
    t = np.linspace(0.0, 8.0, 97)
    np.testing.assert_array_equal(spec.derivatives(t, 4), direct.derivatives(t, 4))
    # the defaults: A = 0.1 m, P = pi s; r*(t) at a quarter period after t_f
    default = reference_from_spec("harmonic", maneuver)
    assert default.derivatives(3.0 + 0.25 * math.pi - 0.0, 0)[0] == pytest.approx(
        0.5 + 0.1 * math.sin(2 * math.pi * (2.0 + 0.25 * math.pi) / math.pi), abs=1e-12)


def test_rest_and_waypoints_from_their_specs():
    rest = reference_from_spec("rest", Maneuver(), smoothness=3)
    assert isinstance(rest, RestToRest) and rest.maneuver.smoothness == 3
    moves = reference_from_spec("waypoints", waypoints=[(2.0, 0.8), (5.5, 0.3)])
    t = np.linspace(0.0, 8.0, 41)
    np.testing.assert_allclose(moves.derivatives(t, 2), RestToRest(Maneuver()).derivatives(t, 2),
                               rtol=0, atol=1e-12)


def test_a_sampled_reference_must_cover_the_horizon(tmp_path):
    path = tmp_path / "r.csv"
    path.write_text("t,r\n" + "".join(f"{t / 4},0.5\n" for t in range(21)), encoding="utf-8")
    assert reference_from_spec("samples", reference_file=path, t_end=5.0).t_f == 5.0
    with pytest.raises(ParameterError, match=r"covers \[0, 5\] s.*shorter t_end") as info:
        reference_from_spec("samples", reference_file=path, t_end=8.0)
    assert info.value.parameter == "t_end"


@pytest.mark.parametrize("name, values, fragment", [
    ("spiral", {}, "reference must be one of"),
    ("waypoints", {}, "reference 'waypoints' needs waypoints"),
    ("samples", {}, "reference 'samples' needs reference_file"),
    ("min-time", {"objective": "fastest"}, "objective must be one of"),
    ("harmonic", {"tau_max": 1.0}, "tau_max applies to reference 'min-time'"),
    ("rest", {"colour": 1}, "colour is no value of any reference"),
])  # fmt: skip
def test_bad_reference_specs(name, values, fragment):
    with pytest.raises(ParameterError, match=re.escape(fragment)):
        reference_from_spec(name, **values)


def test_design_weights_from_a_spec():
    assert design_weights("paper") == (None, None) and DESIGNS == ("paper", "ltv", "lqr")
    lqr, kalman = design_weights("lqr", lqr_r=5.0, kalman_w=None)
    assert lqr == LQRWeights(DEFAULT_LQR_Q, 5.0) and kalman.v == DEFAULT_KALMAN_V
    with pytest.raises(ParameterError, match="kalman_w weights the Kalman-Bucy observer"):
        design_weights("lqr", observer=False, kalman_w=(1, 1, 1, 1))
    with pytest.raises(ParameterError, match="unknown weight 'lqr_s'"):
        design_weights("lqr", lqr_s=1.0)
    with pytest.raises(ParameterError, match="integral_pole"):
        design_weights("paper", lqr_qi=10.0)


def test_a_scenario_from_a_spec():
    sc = scenario_from_spec("output", reference={"name": "harmonic", "period": 4.0},
                            design="lqr", weights={"kalman_v": 0.01}, samples=81, poles=None)
    assert sc.reference.period == 4.0 and sc.kalman_weights.v == 0.01
    assert sc.poles == Scenario().poles  # None: the default
    with pytest.raises(ParameterError, match="lqr_q weights the design 'lqr'"):
        scenario_from_spec("state", weights={"lqr_q": (1, 1, 1, 1)})


# -- one rule for numbers ---------------------------------------------------------------------
@pytest.mark.parametrize("call", [
    lambda: state_vector([0.9, 0, True, 0], "x0", 4, "r, r_dot, theta, theta_dot"),
    lambda: state_vector(((0.9, 0), (np.bool_(True), 0)), "x0", 4, "..."),
    lambda: Scenario(x0=[0.9, 0.0, True, 0.0]),
    lambda: Scenario(dx0=(0.1, False, 0.1, 0.0)),
    lambda: Scenario(max_gain="100"),
    lambda: Scenario(integral_pole=True),
    lambda: LQRWeights(q=(True, 1, 1, 1)),
    lambda: LQRWeights(r="10"),
    lambda: KalmanWeights(v=(True,)),
    lambda: Waypoints([(2, True), (5.5, 0.3)]),
    lambda: Waypoints([(2, "0.8"), (5.5, 0.3)]),
    lambda: Maneuver(smoothness=True),
    lambda: validate_max_gain("100"),
    lambda: validate_max_gain(True),
])  # fmt: skip
def test_strings_and_bools_are_no_numbers(call):
    with pytest.raises(BBToolError):
        call()


def test_bools_among_poles_are_no_poles():
    with pytest.raises(PoleError, match="must be numbers"):
        Scenario(poles=(-2.0, -2.0, -2.0, True))


def test_numpy_numbers_are_numbers():
    assert Maneuver(smoothness=np.int64(3)).smoothness == 3
    assert type(Maneuver(smoothness=np.int64(3)).smoothness) is int
    assert LQRWeights(q=np.array([1, 2, 3, 4]), r=np.int32(5)).r == 5.0
    assert validate_max_gain(np.int64(50)) == 50.0
    assert Scenario(max_gain=np.float32(50.0), t_end=np.int64(8)).t_end == 8.0
    assert real_number(np.uint8(3), "x") == 3.0


def test_explore_takes_numpy_numbers_and_refuses_bools():
    from bbtool.studies.explorer import explore

    with pytest.raises(ParameterError, match="r_deviation must be a finite number, got True"):
        explore(r_deviation=True, samples=5)


def test_a_grid_is_numbers_by_the_same_rule():
    np.testing.assert_array_equal(number_array([0.1, np.int64(2)], "r0"), [0.1, 2.0])
    np.testing.assert_array_equal(number_array(0.5, "r0"), [0.5])
    for bad in ([0.1, True], ["0.1"], [], [0.1, math.nan], [[0.1]], None):
        with pytest.raises(ParameterError, match="r0 must be a") as info:
            number_array(bad, "r0", parameter="r0")
        assert info.value.parameter == "r0"
