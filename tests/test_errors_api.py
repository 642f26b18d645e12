"""Bad input through the Python API: every case is a ValueError that says what is valid.

Each test names the case of the reliability issue it covers.  Messages are checked for
their content -- what was wrong (the value, the time, the quantity) and what would be
valid (the range, the shortest feasible duration, the valid keys) -- not only for the
exception type.  Every error is a :class:`bbtool.base.errors.BBToolError`, hence a
:class:`ValueError`.
"""

from __future__ import annotations

import errno
import json
import math
import os
import re

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import assume, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import bbtool.files.io as bbio  # noqa: E402
from bbtool.base.errors import (  # noqa: E402
    BBToolError,
    ConfigError,
    InfeasibleManeuverError,
    OutputError,
    ParameterError,
    PoleError,
    SingularDesignError,
)
from bbtool.base.parameters import Maneuver, PlantParameters  # noqa: E402
from bbtool.base.poles import characteristic_coefficients  # noqa: E402
from bbtool.design.feedback import StateFeedback, state_design_denominator  # noqa: E402
from bbtool.design.observer import ObserverGains, observer_design_denominator  # noqa: E402
from bbtool.files.config import TABLES, load_config, resolve_parameters  # noqa: E402
from bbtool.loops.diagram import (  # noqa: E402
    initial_state,
    output_feedback_loop,
    simulate,
    state_feedback_loop,
)
from bbtool.paper.ltv import BallBeamLTV, linearization_entries  # noqa: E402
from bbtool.paper.planning import NominalTrajectory, shortest_feasible_duration  # noqa: E402
from bbtool.paper.silverman import controllability_matrix, observability_matrix  # noqa: E402
from bbtool.studies.scenarios import Scenario  # noqa: E402

PLANT = PlantParameters()
FIELDS = ("m", "R", "J", "J_B", "g")


def raises(kind, *fragments):
    """pytest.raises(kind) that also checks the message holds every fragment (literally)."""
    return pytest.raises(kind, match="(?s)" + "".join(f"(?=.*{re.escape(f)})" for f in fragments))


def number_after(text: str, prefix: str) -> float:
    match = re.search(re.escape(prefix) + r"\s*([-+0-9.e]+)", text)
    assert match, f"{prefix!r} not in {text!r}"
    return float(match.group(1))


def test_every_error_class_is_a_value_error():
    for kind in (ParameterError, InfeasibleManeuverError, SingularDesignError, PoleError,
                 ConfigError, OutputError):
        assert issubclass(kind, BBToolError) and issubclass(kind, ValueError)


# -- plant parameters: zero, negative, NaN, infinite ----------------------------------------
@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize(
    "bad", [0.0, -0.0, -1.0, -1e-300, math.nan, math.inf, -math.inf, "heavy", None, [0.1]]
)
def test_plant_parameter_must_be_positive_and_finite(field, bad):
    with pytest.raises(ParameterError) as info:
        PlantParameters(**{field: bad})
    assert str(info.value) == (
        f"PlantParameters.{field} must be a positive finite number, got {bad!r}"
    )
    with pytest.raises(ParameterError, match=rf"^PlantParameters\.{field} must be a positive"):
        PLANT.replace(**{field: bad})


@pytest.mark.parametrize(
    "changes, combination",
    [
        ({"R": 1e-300}, "1 + J_B/(m R^2)"),  # R^2 underflows to 0
        ({"R": 1e200}, "1 + J_B/(m R^2)"),  # R^2 overflows
        ({"m": 1e-300, "R": 1e-10}, "1 + J_B/(m R^2)"),
        ({"m": 1e200, "g": 1e200}, "m g"),
        ({"J": 1.7e308, "J_B": 1.7e308, "R": 1e100}, "J + J_B"),
    ],
)
def test_plant_combinations_that_double_precision_cannot_hold(changes, combination):
    """Each field valid on its own, their combination not: refused, not a ZeroDivisionError."""
    with raises(ParameterError, f"PlantParameters: {combination} is not a finite number",
                "physically sensible magnitude") as info:
        PlantParameters(**changes)
    for name, value in changes.items():
        assert f"{name} = {value:g}" in str(info.value)


def test_small_but_sensible_plants_are_accepted():
    tiny = PlantParameters(m=1e-3, R=1e-3, J=1e-6, J_B=4e-10, g=1.62)
    assert math.isfinite(tiny.inertia_ratio) and tiny.inertia_ratio > 1.0


# -- maneuver: t_f <= t_i, non-finite values, extreme durations -----------------------------
@pytest.mark.parametrize("t_i, t_f", [(2.0, 2.0), (2.0, 1.0), (-1.0, -3.0), (0.0, -1e-9)])
def test_t_f_must_be_after_t_i(t_i, t_f):
    with pytest.raises(ParameterError) as info:
        Maneuver(t_i=t_i, t_f=t_f)
    assert str(info.value) == (
        f"Maneuver.t_f must be greater than t_i = {t_i:g} s, got t_f = {t_f:g} s"
    )


@pytest.mark.parametrize("field", ["r_init", "r_final", "t_i", "t_f"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "soon"])
def test_maneuver_values_must_be_finite(field, bad):
    with pytest.raises(ParameterError) as info:
        Maneuver(**{field: bad})
    assert str(info.value) == f"Maneuver.{field} must be a finite number, got {bad!r}"


def test_maneuver_duration_must_be_finite():
    with raises(ParameterError, "t_f - t_i must be a finite number of seconds",
                "t_i = -1e+308 s", "t_f = 1e+308 s"):
        Maneuver(t_i=-1e308, t_f=1e308)


@pytest.mark.parametrize("bad", [0, -2, True, 1.5, "3"])
def test_smoothness_must_be_a_positive_integer(bad):
    with raises(ParameterError, "smoothness must be None (eq. (5)) or an integer >= 1",
                repr(bad)):
        Maneuver(smoothness=bad)


@pytest.mark.parametrize("t_i, t_f", [(2.0, 1e300), (-1e300, 5.5), (-1e200, 1e200)])
def test_extremely_slow_maneuvers_are_computed_not_overflowed(t_i, t_f):
    """T**k overflowed (OverflowError) for T above ~1e154 s; now r*'' is simply ~0."""
    nominal = NominalTrajectory(PLANT, Maneuver(t_i=t_i, t_f=t_f))
    table = nominal.table(np.linspace(0.0, 8.0, 5))
    for name, column in table.items():
        assert np.all(np.isfinite(column)), name
    assert np.all(np.abs(table["theta_ref"]) < 1e-100)


def test_an_instantaneous_rest_to_rest_of_zero_distance_is_the_equilibrium():
    """r_init = r_final with t_f - t_i = 1e-300 s: T^2 underflows to 0, yet no 0/0."""
    nominal = NominalTrajectory(PLANT, Maneuver(r_init=0.4, r_final=0.4, t_i=0.0, t_f=1e-300))
    table = nominal.table(np.array([0.0, 1.0, 2.0]))
    assert np.all(table["r_ref"] == 0.4) and np.all(table["theta_ref"] == 0.0)
    np.testing.assert_allclose(table["tau_ref"], PLANT.m * PLANT.g * 0.4, rtol=1e-15)


# -- t_end not after t_i, samples < 2 -------------------------------------------------------
@pytest.mark.parametrize("t_i, t_f, t_end", [(3.0, 4.0, 2.5), (3.0, 4.0, 3.0), (0.5, 1.5, -1.0)])
def test_t_end_must_be_after_t_i(t_i, t_f, t_end):
    with pytest.raises(ParameterError) as info:
        resolve_parameters(overrides={"t_i": t_i, "t_f": t_f, "t_end": t_end})
    assert str(info.value) == (
        f"t_end must be after t_i = {t_i:g} s (the output horizon [0, t_end] has to contain "
        f"the start of the maneuver), got t_end = {t_end:g} s"
    )


@pytest.mark.parametrize("t_end", [2.0, 1.0, math.nan, math.inf])
def test_scenario_t_end_must_be_a_finite_time_after_t_i(t_end):
    with raises(ParameterError, "t_end must be a finite time after t_i = 2 s", repr(t_end)):
        Scenario(t_end=t_end)


@pytest.mark.parametrize("samples", [1, 0, -5, 2.0, "10", None, True])
def test_scenario_needs_at_least_two_samples(samples):
    with raises(ParameterError, "samples must be an integer >= 2", f"got {samples!r}"):
        Scenario(samples=samples)


@pytest.mark.parametrize(
    "timepts, message",
    [
        ([0.0], "timepts must be at least 2 increasing times"),
        ([], "timepts must be a non-empty list of finite numbers"),
        ([0.0, 1.0, 1.0], "timepts must be at least 2 increasing times"),
        ([1.0, 0.0], "timepts must be at least 2 increasing times"),
        ([0.0, 1.0, math.inf], "timepts must be a non-empty list of finite numbers"),
        # strings and booleans are no times (numpy would read "1" and True as 1.0)
        (["0", "1"], "timepts must be a list of finite numbers"),
        ([0.0, True], "timepts must be a list of finite numbers"),
    ],
)
def test_simulate_needs_two_increasing_finite_times(paper_nominal, timepts, message):
    loop = state_feedback_loop(paper_nominal)
    with raises(ParameterError, message):
        simulate(loop, timepts, initial_state(loop, paper_nominal))


# -- infeasible maneuvers: the arcsin argument reaches +-1 ----------------------------------
def test_infeasible_maneuver_names_the_shortest_feasible_duration():
    with pytest.raises(InfeasibleManeuverError) as info:
        NominalTrajectory(PLANT, Maneuver(t_f=2.5))
    message = str(info.value)
    assert message.startswith(
        "maneuver infeasible: the arcsin argument of eq. (6), (1 + J_B/(m R^2)) r*''/g, reaches "
    )
    assert "(it must stay below 1)" in message
    assert "for a distance of 0.5 m t_f - t_i must exceed 0.8896 s (got 0.5 s)" in message
    # the time of the peak lies inside the maneuver, and the peak is the real one
    at = number_after(message, "at t =")
    assert 2.0 < at < 2.5
    argument = number_after(message, "r*''/g, reaches")
    ball = NominalTrajectory(PLANT, Maneuver(t_f=5.5)).ball  # same psi, scaled below
    peak = ball.max_abs_acceleration[0] * (3.5 / 0.5) ** 2 * PLANT.inertia_ratio / PLANT.g
    assert argument == pytest.approx(peak, rel=1e-3)


plants = st.builds(
    PlantParameters,
    m=st.floats(0.02, 1.0),
    R=st.floats(0.005, 0.05),
    J=st.floats(1e-3, 0.1),
    J_B=st.floats(1e-7, 1e-4),
    g=st.floats(1.0, 25.0),
)


@settings(max_examples=40, deadline=None)
@given(
    plant=plants,
    r_init=st.floats(0.05, 1.5),
    distance=st.floats(-1.0, 1.0).filter(lambda d: abs(d) > 1e-3),
    t_i=st.floats(-5.0, 5.0),
    factor=st.floats(0.2, 2.0),
)
def test_the_stated_shortest_duration_is_the_feasibility_boundary(
    plant, r_init, distance, t_i, factor
):
    """Below the stated duration: refused, with that duration; above it: accepted."""
    plant = plant.replace(beam_length=3.0)  # every generated move stays on the beam
    mv = Maneuver(r_init=r_init, r_final=r_init + distance, t_i=t_i, t_f=t_i + 1.0)
    shortest = shortest_feasible_duration(plant, mv)
    assume(abs(factor - 1.0) > 1e-6)
    mv = mv.replace(t_f=t_i + factor * shortest)
    assume(mv.duration > 0.0)
    if factor < 1.0:
        with pytest.raises(InfeasibleManeuverError) as info:
            NominalTrajectory(plant, mv)
        stated = number_after(str(info.value), "t_f - t_i must exceed")
        assert stated == pytest.approx(shortest, rel=6e-4)
        assert f"for a distance of {abs(distance):g} m" in str(info.value)
    else:
        nominal = NominalTrajectory(plant, mv)
        assert nominal.peak_arcsin_argument < 1.0
        assert np.all(np.isfinite(nominal.state(np.linspace(mv.t_i, mv.t_f, 33))))


# -- the exact planner on a maneuver through r = 0 ------------------------------------------
@pytest.mark.parametrize("r_init, r_final", [(0.8, -0.3), (0.8, 0.0), (0.0, 0.3), (-0.4, 0.4)])
def test_exact_planner_refuses_a_maneuver_through_the_origin(r_init, r_final):
    import bbtool.paper.exact as exact
    mv = Maneuver(r_init=r_init, r_final=r_final)
    assert mv.reaches_origin
    with raises(
        InfeasibleManeuverError,
        "eq. (4) divides by r*(t)",
        f"from r_init = {r_init:g} m to r_final = {r_final:g} m",
        "reach 0",
        "choose r_init and r_final non-zero and of the same sign",
    ):
        exact.exact_angle(PLANT, mv, np.linspace(0.0, 8.0, 5))
    # the approximate planner of eq. (6) does not divide by r*: it plans such a maneuver
    assert np.all(np.isfinite(NominalTrajectory(PLANT, mv).torque(np.linspace(0, 8, 9))))


# -- poles ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "poles, message",
    [
        ((), "exactly 4 poles are needed, got 0"),
        ((-2, -2, -2), "exactly 4 poles are needed, got 3"),
        ((-1, -2, -3, -4, -5), "exactly 4 poles are needed, got 5"),
        ((-2, -2, -2, 0.0), "pole 0 is not strictly in the left half-plane (real part < 0)"),
        ((-2, -2, -2, 1e-300), "pole 1e-300 is not strictly in the left half-plane"),
        ((-2, -2, 1j, -1j), "is not strictly in the left half-plane (real part < 0)"),
        ((-2, -2, 1 + 1j, 1 - 1j), "pole 1+1j is not strictly in the left half-plane"),
        ((-2, -2, -1 + 1j, -1 + 1j), "complex pole -1+1j needs its conjugate -1-1j"),
        ((-2, -2, -1 + 1j, -1 - 2j), "needs its conjugate"),
        ((-2, -2, -3, -1 + 1j), "complex pole -1+1j needs its conjugate -1-1j"),
        ((-2, -2, -2, math.nan), "pole nan is not finite (poles must be finite numbers with"),
        ((-2, -2, -2, -math.inf), "pole -inf is not finite"),
        ((-1e300,) * 4, "the poles are too large, the coefficients of their characteristic"),
        ((-2, -2, -2, None), "must be numbers"),
        (("x", "-1", "-2", "-3"), "cannot read pole 'x': write a real number (-2) or a complex"),
    ],
)
def test_invalid_poles(paper_nominal, poles, message):
    with raises(PoleError, message):
        characteristic_coefficients(poles)
    with raises(PoleError, "controller poles", message):
        StateFeedback(paper_nominal, poles)
    with raises(PoleError, "observer poles", message):
        ObserverGains(paper_nominal, poles)


finite_stable = st.floats(-50.0, -0.01)


@st.composite
def pole_sets(draw):
    """4 poles: reals and conjugate pairs, in random order."""
    poles = []
    while len(poles) < 4:
        if len(poles) <= 2 and draw(st.booleans()):
            re_, im_ = draw(finite_stable), draw(st.floats(0.01, 20.0))
            poles += [complex(re_, im_), complex(re_, -im_)]
        else:
            poles.append(draw(finite_stable))
    return draw(st.permutations(poles))


@settings(max_examples=60, deadline=None)
@given(poles=pole_sets(), index=st.integers(0, 3), real=st.floats(0.0, 10.0))
def test_one_unstable_pole_is_named(poles, index, real):
    np.testing.assert_allclose(
        characteristic_coefficients(poles), np.real(np.poly(poles))[::-1][:-1], rtol=1e-12
    )
    bad = list(poles)
    bad[index] = complex(real, bad[index].imag) if isinstance(bad[index], complex) else real
    with pytest.raises(PoleError, match="is not strictly in the left half-plane") as info:
        characteristic_coefficients(bad)
    assert f"{real:g}" in str(info.value)


# -- singular designs: the time and the vanishing quantity are named ------------------------
def singular_time(error: SingularDesignError) -> float:
    return number_after(str(error), "vanishes at t =")


@pytest.mark.parametrize(
    "kind, design, t_f, quantity",
    [
        (StateFeedback, "paper", 3.2, "(a23^2 - a21 a24^2) b4, the denominator of the paper's"),
        (ObserverGains, "paper", 3.2, "a23^2 + a24 (a23 a44 - a24 a43), the denominator of"),
        (StateFeedback, "ltv", 4.0, "det of the Silverman-Meadows controllability matrix"),
        (ObserverGains, "ltv", 3.6, "det of the Silverman-Meadows observability matrix"),
    ],
)
def test_singular_design_names_time_and_quantity(kind, design, t_f, quantity):
    nominal = NominalTrajectory(PLANT, Maneuver(t_f=t_f))
    with raises(SingularDesignError, " design is singular: ", quantity,
                "it must stay away from zero along the whole nominal",
                "try a slower maneuver, i.e. a larger t_f - t_i") as info:
        kind(nominal, design=design)
    at = singular_time(info.value)
    assert 2.0 < at < t_f
    # the quantity really changes sign there: evaluate it independently just around t
    t = np.array([at - 2e-4, at + 2e-4])
    if design == "paper":
        entries = linearization_entries(nominal, t)
        denominator = (state_design_denominator if kind is StateFeedback
                       else observer_design_denominator)
        values = denominator(entries)
    else:
        model = BallBeamLTV(nominal)
        if kind is StateFeedback:
            A_d, b_d = model.derivatives(t, 3)
            values = np.linalg.det(controllability_matrix(A_d, b_d))
        else:
            values = np.linalg.det(observability_matrix(model.A_derivatives(t, 2),
                                                        model.c_derivatives(t, 3)))
    assert values[0] * values[1] < 0
    # ... and the advice works: the paper's slower maneuver is fine
    kind(NominalTrajectory(PLANT, Maneuver(t_f=5.5)), design=design)


def test_a_singularity_right_after_t_i_is_found():
    """The SM determinant of this short maneuver dips below 0 between 1.3e-5 s and 6e-5 s
    after t_i, inside the first step of a uniform 4001-point grid (regression: once missed,
    the design was accepted and its gains reached 1e7)."""
    plant = PlantParameters(m=0.5, R=0.03125, J=0.03125, J_B=0.0001953125, g=5.0,
                            beam_length=2.0)
    nominal = NominalTrajectory(plant, Maneuver(r_init=1.0, r_final=1.01, t_i=0.0,
                                                t_f=0.2639430831654492))
    with raises(SingularDesignError, "det of the Silverman-Meadows controllability matrix") as e:
        StateFeedback(nominal, design="ltv")
    assert 1.3e-5 < singular_time(e.value) < 6e-5


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_a_design_that_overflows_is_refused_with_the_reason():
    nominal = NominalTrajectory(PlantParameters(g=1e300), Maneuver())
    with raises(SingularDesignError, "state-feedback design cannot be carried out",
                "is not finite at t = 1 s", "within double precision"):
        StateFeedback(nominal)


# -- initial states -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "x0, message",
    [
        ([], "x0 must have 4 entries (r [m], r_dot [m/s], theta [rad], theta_dot [rad/s]), got 0"),
        ([0.9, 0.0, 0.1], "x0 must have 4 entries (r [m], r_dot [m/s], theta [rad]"),
        ([0.9, 0.0, 0.1, 0.0, 0.0], "got 5"),
        (0.9, "got 1"),
        ([0.9, 0.0, math.nan, 0.0], "x0 must be finite, got [0.9, 0.0, nan, 0.0]"),
        ([0.9, math.inf, 0.0, 0.0], "x0 must be finite"),
        ([0.9, "fast", 0.0, 0.0], "x0 must be 4 numbers (r [m], r_dot [m/s], theta [rad]"),
        ([0.9, None, 0.0, 0.0], "x0 must be finite, got [0.9, nan, 0.0, 0.0]"),
        ([0.9, 0.0, 1.6, 0.0], "x0: |theta| must be below pi/2 rad, got 1.6"),
        ([0.9, 0.0, -math.pi / 2, 0.0], "x0: |theta| must be below pi/2 rad, got -1.5708"),
    ],
)
def test_bad_plant_initial_state(paper_nominal, x0, message):
    loop = state_feedback_loop(paper_nominal)
    with raises(ParameterError, message):
        initial_state(loop, paper_nominal, x0)


@pytest.mark.parametrize(
    "xhat0, message",
    [
        ([0.8, 0.0], "xhat0 must have 4 entries (r [m], r_dot [m/s], theta [rad], theta_dot"),
        ([0.8, 0.0, 0.0, 0.0, 1.0], "got 5"),
        ([0.8, 0.0, -math.inf, 0.0], "xhat0 must be finite, got [0.8, 0.0, -inf, 0.0]"),
        (["a", "b", "c", "d"], "xhat0 must be 4 numbers"),
    ],
)
def test_bad_observer_initial_state(paper_nominal, xhat0, message):
    loop = output_feedback_loop(paper_nominal)
    with raises(ParameterError, message):
        initial_state(loop, paper_nominal, [0.85, 0, 0.05, 0], xhat0)


def test_scenarios_check_their_initial_states():
    from bbtool.studies.scenarios import run_scenario

    with raises(ParameterError, "x0 must have 4 entries"):
        run_scenario(Scenario(x0=(0.9, 0.0), samples=5))
    with raises(ParameterError, "xhat0 must be finite"):
        run_scenario(Scenario(controller="output", xhat0=(0.8, 0.0, math.nan, 0.0), samples=5))
    with raises(ParameterError, "controller must be 'state' or 'output', got 'full'"):
        Scenario(controller="full")


# -- configuration files --------------------------------------------------------------------
def write(tmp_path, text: str | bytes, name: str = "bb.toml"):
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def test_config_missing_directory_binary(tmp_path):
    with raises(ConfigError, f"config file '{tmp_path / 'none.toml'}' does not exist"):
        load_config(tmp_path / "none.toml")
    with raises(ConfigError, "is a directory, not a TOML file"):
        load_config(tmp_path)
    with raises(ConfigError, "is not UTF-8 text"):
        load_config(write(tmp_path, b"\xff\xfe[plant]\n"))
    with raises(ConfigError, "is not valid TOML", "line 2"):
        load_config(write(tmp_path, "[plant]\nm = = 1\n"))
    with raises(ConfigError, "is not valid TOML"):
        load_config(write(tmp_path, "[plant]\n[plant]\n"))  # a table defined twice


identifiers = st.from_regex(r"[A-Za-z][A-Za-z0-9_]{0,12}", fullmatch=True)


@settings(max_examples=40, deadline=None)
@given(table=st.sampled_from(sorted(TABLES)), key=identifiers)
def test_unknown_keys_are_named_with_the_valid_ones(tmp_path_factory, table, key):
    assume(all(key not in keys for keys in TABLES.values()))
    path = write(tmp_path_factory.mktemp("c"), f"[{table}]\n{key} = 1.0\n")
    with raises(ConfigError, f"unknown key '{key}' in [{table}]",
                f"valid keys are {', '.join(TABLES[table])}"):
        load_config(path)


@settings(max_examples=25, deadline=None)
@given(table=identifiers)
def test_unknown_tables_are_named_with_the_valid_ones(tmp_path_factory, table):
    assume(table not in TABLES and all(table not in keys for keys in TABLES.values()))
    path = write(tmp_path_factory.mktemp("c"), f"[{table}]\nx = 1\n")
    with raises(ConfigError, f"unknown table [{table}]", "valid tables are [plant], [maneuver]"):
        load_config(path)


@pytest.mark.parametrize(
    "value, kind",
    [('"0.2"', "a string ('0.2')"), ("false", "a boolean (false)"), ("[1, 2]", "an array"),
     ("{ a = 1 }", "a table"), ("1979-05-27T07:32:00Z", "a datetime"), ("07:32:00", "a time")],
)
def test_config_values_of_the_wrong_type(tmp_path, value, kind):
    path = write(tmp_path, f"[maneuver]\nt_f = {value}\n")
    with raises(ConfigError, f"config file '{path}', [maneuver]: t_f must be a number, got {kind}"):
        load_config(path)


# -- output files: atomic, never half-written, never destroying an existing file -------------
def csv_writer(path):
    bbio.write_csv(path, {"t": np.array([0.0, 1.0]), "x": np.array([1.0, 2.0])})


def json_writer(path):
    bbio.write_json(path, {"a": [1.0, 2.0], "b": np.float64(3.0)})


def png_writer(path):
    fig = Figure()
    fig.add_subplot().plot([0, 1], [0, 1])
    bbio.save_figure(path, fig)


WRITERS = {"csv": csv_writer, "json": json_writer, "png": png_writer}


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_paths_that_cannot_be_written(tmp_path, kind):
    writer = WRITERS[kind]
    (tmp_path / "afile").write_text("x")
    cases = {
        tmp_path / "no" / f"f.{kind}": "directory '{}' does not exist".format(tmp_path / "no"),
        tmp_path: "it is a directory",
        tmp_path / "afile" / f"f.{kind}": "is not a directory",
        "": "the file name is empty",
        f"{tmp_path}{os.sep}": "the name ends in a path separator",
    }
    for path, reason in cases.items():
        with raises(OutputError, "cannot write", reason):
            writer(path)
    assert sorted(os.listdir(tmp_path)) == ["afile"]


@pytest.mark.parametrize("kind", sorted(WRITERS))
@pytest.mark.parametrize("failure", ["fsync", "replace", "interrupt"])
def test_a_failing_write_keeps_the_old_file_and_leaves_no_temporary(
    tmp_path, monkeypatch, kind, failure
):
    target = tmp_path / f"out.{kind}"
    target.write_bytes(b"precious old content")
    if failure == "interrupt":
        def broken(*args):
            raise KeyboardInterrupt
        monkeypatch.setattr(bbio.os, "fsync", broken)
        with pytest.raises(KeyboardInterrupt):
            WRITERS[kind](target)
    else:
        def broken(*args):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        monkeypatch.setattr(bbio.os, failure, broken)
        with raises(OutputError, f"cannot write '{target}': no space left on device"):
            WRITERS[kind](target)
    assert target.read_bytes() == b"precious old content"
    assert os.listdir(tmp_path) == [target.name]
    monkeypatch.undo()
    WRITERS[kind](target)  # and once the trouble is gone, a complete file replaces it
    data = target.read_bytes()
    complete = {
        "csv": lambda: data == b"t,x\n0.0,1.0\n1.0,2.0\n",
        "json": lambda: json.loads(data) == {"a": [1.0, 2.0], "b": 3.0},
        "png": lambda: data.startswith(b"\x89PNG") and data.endswith(b"IEND\xaeB`\x82"),
    }
    assert complete[kind]()
    assert os.listdir(tmp_path) == [target.name]


def test_json_with_nan_is_refused_before_any_file_is_touched(tmp_path):
    target = tmp_path / "summary.json"
    target.write_text('{"old": true}\n')
    with raises(OutputError, "cannot encode 'x'[1] as JSON: nan is not a finite number"):
        bbio.write_json(target, {"x": [1.0, math.nan]})
    assert target.read_text() == '{"old": true}\n'
    assert os.listdir(tmp_path) == ["summary.json"]


def test_unsupported_figure_format_keeps_the_old_file(tmp_path):
    target = tmp_path / "f.xyz"
    target.write_bytes(b"old")
    with raises(OutputError, "unsupported figure format '.xyz'", "png", "pdf", "svg"):
        png_writer(target)
    assert target.read_bytes() == b"old" and os.listdir(tmp_path) == ["f.xyz"]


def test_a_drawing_that_fails_half_way_leaves_nothing(tmp_path):
    class Broken(Figure):
        def savefig(self, fname, **kwargs):
            fname.write(b"\x89PNG half")
            raise ValueError("cannot draw that")

    target = tmp_path / "f.png"
    with pytest.raises(ValueError, match="cannot draw that"):
        bbio.save_figure(target, Broken())
    assert os.listdir(tmp_path) == []
