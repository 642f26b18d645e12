"""The exported controller (bbtool.files.export, ``bbtool export``) against the Python sampled path.

The C code is compiled with the system compiler (``cc -std=c99 -O2 -Wall -Wextra -Werror
-pedantic``), loaded with ctypes and run in a closed loop on bbtool's plant, written here
(RK4 on 1 ms substeps under the held command, as bbtool.loops.sampled documents it); its
commands tau_k and the ball position r(t_k) must equal those of
:func:`bbtool.loops.sampled.simulate_sampled` (``bbtool simulate --sample-time``) to 1e-12.
Without a C compiler the compiling tests are skipped, saying so.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import json
import math
import re
import shutil
import subprocess

import numpy as np
import pytest
from scipy.linalg import expm

from bbtool.base.parameters import PlantParameters
from bbtool.cli.main import main
from bbtool.design.lqr import KalmanWeights, LQRWeights
from bbtool.files.export import (
    C_HEADER,
    C_SOURCE,
    ENTRY_COLUMNS,
    POLYNOMIAL_TOLERANCE,
    ExportError,
    ReferenceController,
    c_source,
    choose_form,
    controller_export,
    export_json,
    frozen_loops,
    polynomial_alternative,
    step_flops,
)
from bbtool.loops.rig import Rig, exogenous_inputs
from bbtool.loops.sampled import SampledLaw, held_torque_step, sampled_inputs, simulate_sampled
from bbtool.studies.scenarios import Scenario

CC = shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler ('cc') on this machine")
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]
TS = 0.01

#: The closed loops of the issue: the paper's maneuver, LQR, output feedback, integral
#: action (with saturation that engages, noise and a disturbance).
SCENARIOS = {
    "paper": Scenario("state"),
    "lqr": Scenario("state", design="lqr", lqr_weights=LQRWeights()),
    "output": Scenario("output"),
    "integral": Scenario("state", integral_pole=-3.0),
    "integral_saturated_rig": Scenario(
        "state", integral_pole=-3.0,
        rig=Rig(tau_max=0.95, noise_std=1e-4, tau_dist=0.01, tau_dist_time=3.0),
    ),
    "output_integral": Scenario("output", integral_pole=-3.0, rig=Rig(tau_dist=0.005)),
}


@pytest.fixture(scope="module")
def exports():
    cache = {}

    def get(name, form="table"):
        if name not in cache:
            cache[name] = controller_export(SCENARIOS[name], TS)
        return dataclasses.replace(cache[name], form=form)

    return get


class CompiledController:
    """The exported C pair as a shared object: ``reset()`` (bb_init), ``step(y)`` (bb_step)."""

    def __init__(self, export, directory, single=False, name="controller"):
        header, source = c_source(export, single=single)
        (directory / C_HEADER).write_text(header)
        (directory / f"{name}.c").write_text(source)
        library = directory / f"lib{name}.so"
        subprocess.run(
            [CC, *CFLAGS, "-shared", "-fPIC", "-o", str(library), str(directory / f"{name}.c")],
            check=True, capture_output=True, text=True,
        )
        self.lib = ctypes.CDLL(str(library))
        self.real = ctypes.c_float if single else ctypes.c_double
        self.lib.bb_step.restype = self.real
        self.lib.bb_controller_size.restype = ctypes.c_size_t
        self.n = len(export.measured)

    def reset(self):
        self.context = ctypes.create_string_buffer(self.lib.bb_controller_size())
        self.lib.bb_init(self.context)

    def step(self, y):
        return float(self.lib.bb_step(self.context, (self.real * self.n)(*y)))


def plant_loop(scenario, controller, ticks, ts=TS):
    """The sampled loop on bbtool's plant (written here): at t_k = k Ts the controller reads
    the state (r plus the rig's noise) or r alone, its command is held on [t_k, t_k+1)
    plus the rig's disturbance, RK4 on ceil(Ts / 1 ms) steps.  Returns (tau_k, r(t_k))."""
    rig = scenario.rig or Rig()
    plant = rig.plant(scenario.plant)
    grid, U = exogenous_inputs(rig, scenario.t_end)
    x = np.array(scenario.plant_x0)
    substeps = math.ceil(ts / 1e-3 - 1e-9)
    controller.reset()
    taus, rs = [], []
    for k in range(ticks):
        t = k * ts
        r_measured = x[0] + float(np.interp(t, grid, U[0]))
        y = [r_measured] if scenario.controller == "output" else [r_measured, *x[1:]]
        tau = float(controller.step(y))
        taus.append(tau)
        rs.append(x[0])
        h = ts / substeps
        for j in range(substeps):
            d = float(np.interp(t + (j + 0.5) * h, grid, U[1]))
            x = held_torque_step(x, tau + d, h, plant)
    return np.array(taus), np.array(rs)


@functools.lru_cache(maxsize=None)
def python_sampled(name, ticks):
    """tau_k and r(t_k) of simulate_sampled on SCENARIOS[name]: samples at the ticks and
    between them (the held command is read mid-interval)."""
    fine = dataclasses.replace(SCENARIOS[name], samples=2 * ticks + 1)
    resp = simulate_sampled(fine, TS)
    assert not resp.diverged
    return resp.outputs["tau"][1::2][:ticks], resp.outputs["r"][0::2][:ticks]


@needs_cc
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_compiled_controller_reproduces_simulate_sample_time(name, exports, tmp_path):
    scenario, export = SCENARIOS[name], exports(name)
    compiled = CompiledController(export, tmp_path)
    tau_c, r_c = plant_loop(scenario, compiled, export.ticks)
    tau_py, r_py = python_sampled(name, export.ticks)
    np.testing.assert_allclose(tau_c, tau_py, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r_c, r_py, rtol=1e-12, atol=1e-15)
    if name == "integral_saturated_rig":  # the saturation did engage
        assert np.sum(tau_c == 0.95) > 10 and np.all(tau_c <= 0.95)


@needs_cc
@pytest.mark.parametrize("name", ["paper", "lqr", "output_integral", "integral_saturated_rig"])
def test_polynomial_form_reproduces_simulate_sample_time(name, exports, tmp_path):
    """The piecewise polynomials (the gains' own, the nominal's verified table) give the
    commands of simulate --sample-time to 1e-12 relative too, in fewer bytes at Ts = 10 ms."""
    scenario, export = SCENARIOS[name], exports(name, "polynomial")
    compiled = CompiledController(export, tmp_path)
    tau_c, r_c = plant_loop(scenario, compiled, export.ticks)
    tau_py, r_py = python_sampled(name, export.ticks)
    np.testing.assert_allclose(tau_c, tau_py, rtol=1e-12)
    np.testing.assert_allclose(r_c, r_py, rtol=1e-12)
    assert export.polynomial_bytes() < export.table_bytes()
    single = CompiledController(export, tmp_path, single=True, name="single")
    tau_single, _ = plant_loop(scenario, single, export.ticks)
    tau_ref, _ = plant_loop(scenario, ReferenceController(export, np.float32), export.ticks)
    np.testing.assert_array_equal(tau_single, tau_ref)


def _literal_count(source, kind):
    """Numbers in the initializers of the file-scope ``static const <kind>`` arrays."""
    count = 0
    for block in re.findall(rf"static const {kind} \w+(?:\[\w+\])+ = (\{{.*?\}});", source,
                            re.S):
        count += len(re.findall(r"[-+]?(?:\d+\.?\d*(?:e[-+]?\d+)?f?|BB_\w+)", block))
    return count


def test_bytes_are_those_of_the_generated_arrays(exports):
    for name in ("paper", "output_integral"):
        for form in ("table", "polynomial"):
            export = exports(name, form)
            _, source = c_source(export)
            reals, integers = _literal_count(source, "bb_real"), _literal_count(source, "int")
            assert export.bytes() == 8 * reals + 4 * integers, (name, form)


def test_auto_takes_the_polynomials_when_smaller_and_within_tolerance(exports):
    scenario, export = SCENARIOS["paper"], exports("paper")
    measured = polynomial_alternative(scenario, export)
    assert 0.0 < measured["relative_tau_difference"] < POLYNOMIAL_TOLERANCE
    assert choose_form(scenario, export, "auto", measured).form == "polynomial"
    inaccurate = dict(measured, relative_tau_difference=2 * POLYNOMIAL_TOLERANCE)
    assert choose_form(scenario, export, "auto", inaccurate).form == "table"
    larger = dict(measured, polynomial_bytes=measured["table_bytes"])
    assert choose_form(scenario, export, "auto", larger).form == "table"
    long_ts = controller_export(scenario, 0.1)  # 36 moving samples: the tables are smaller
    assert choose_form(scenario, long_ts).form == "table"
    with pytest.raises(ExportError, match="form must be one of auto, table, polynomial"):
        choose_form(scenario, export, "spline")


@needs_cc
def test_float32_code_is_the_single_precision_reference(exports, tmp_path):
    """The float code does every operation in single precision: it equals the numpy float32
    interpretation of the same program, and differs from double by float32 rounding."""
    scenario, export = SCENARIOS["output_integral"], exports("output_integral")
    single = CompiledController(export, tmp_path, single=True)
    tau_c, r_c = plant_loop(scenario, single, export.ticks)
    tau_ref, r_ref = plant_loop(scenario, ReferenceController(export, np.float32), export.ticks)
    np.testing.assert_array_equal(tau_c, tau_ref)
    tau_double, _ = plant_loop(scenario, ReferenceController(export), export.ticks)
    difference = np.max(np.abs(tau_c - tau_double))
    assert 0.0 < difference < 1e-4  # a few float32 ulps of ~1 N m, amplified by the gains
    assert not re.search(r"\bdouble\s+\w", "".join(c_source(export, single=True)))


HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include "bbtool_controller.h"
#define M {m!r}
#define RB {R!r}
#define JJ {J!r}
#define JB {J_B!r}
#define G {g!r}
static void f(const double x[4], double tau, double dx[4])
{{
    dx[0] = x[1];
    dx[1] = (M * x[0] * x[3] * x[3] - M * G * sin(x[2])) / (M + JB / (RB * RB));
    dx[2] = x[3];
    dx[3] = (tau - 2.0 * M * x[0] * x[1] * x[3] - M * G * x[0] * cos(x[2]))
            / (M * x[0] * x[0] + JJ + JB);
}}
int main(void)
{{
    double ctx[BB_CONTEXT_DOUBLES], x[4] = {{0.9, 0.0, 0.1, 0.0}}, h = BB_SAMPLE_TIME / 10;
    unsigned long k;
    int i, j, n;
    bb_init(ctx);
    for (k = 0; k < BB_SAMPLES; k++) {{
        double tau = bb_step(ctx, x), k1[4], k2[4], k3[4], k4[4], s[4];
        printf("%.17g %.17g\n", x[0], tau);
        for (n = 0; n < 10; n++) {{
            f(x, tau, k1);
            for (i = 0; i < 4; i++) s[i] = x[i] + 0.5 * h * k1[i];
            f(s, tau, k2);
            for (i = 0; i < 4; i++) s[i] = x[i] + 0.5 * h * k2[i];
            f(s, tau, k3);
            for (i = 0; i < 4; i++) s[i] = x[i] + h * k3[i];
            f(s, tau, k4);
            for (j = 0; j < 4; j++) x[j] += h / 6.0 * (k1[j] + 2 * k2[j] + 2 * k3[j] + k4[j]);
        }}
    }}
    return 0;
}}
"""


@needs_cc
def test_a_forty_line_harness_reproduces_simulate_state_feedback(tmp_path, capsys):
    """The "done when": bbtool export --out ctrl --sample-time 0.01 and a C main() with the
    plant of eq. (2) reproduce bbtool simulate --controller state --sample-time 0.01."""
    ctrl = tmp_path / "ctrl"
    assert main(["export", "--out", str(ctrl), "--sample-time", "0.01"]) == 0
    capsys.readouterr()
    plant = PlantParameters()
    harness = HARNESS.format(m=plant.m, R=plant.R, J=plant.J, J_B=plant.J_B, g=plant.g)
    assert len(harness.strip().splitlines()) <= 45
    (ctrl / "main.c").write_text(harness)
    program = tmp_path / "harness"
    subprocess.run(
        [CC, *CFLAGS, "-I", str(ctrl), "-o", str(program), str(ctrl / "main.c"),
         str(ctrl / C_SOURCE), "-lm"], check=True, capture_output=True, text=True,
    )
    lines = subprocess.run([str(program)], check=True, capture_output=True, text=True).stdout
    r_c, tau_c = np.loadtxt(lines.splitlines()).T
    csv = tmp_path / "sim.csv"
    code = main(["simulate", "--controller", "state", "--sample-time", "0.01", "--samples",
                 "1601", "--out", str(csv)])
    assert code == 0
    table = np.genfromtxt(csv, delimiter=",", names=True)
    assert r_c.size == 800
    np.testing.assert_allclose(r_c, table["r"][0:1600:2], rtol=1e-12)
    np.testing.assert_allclose(tau_c, table["tau"][1::2], rtol=1e-12)


def _rest_gains(plant, r):
    """k of the paper's poles (all at -2) for the linearization at rest at r, by
    Ackermann's formula on the physics of eq. (2) (written here)."""
    m, g = plant.m, plant.g
    inertia = m * r * r + plant.J + plant.J_B
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1, 2] = -m * g / (m + plant.J_B / plant.R**2)
    A[3, 0] = -m * g / inertia
    b = np.array([0.0, 0.0, 0.0, 1.0 / inertia])
    ctrb = np.column_stack([np.linalg.matrix_power(A, i) @ b for i in range(4)])
    shifted = A + 2.0 * np.eye(4)
    p_of_a = np.linalg.matrix_power(shifted, 4)  # (lambda + 2)^4 at A
    return np.linalg.solve(ctrb.T, np.eye(4)[3]) @ p_of_a, A, b


def test_after_the_last_sample_the_rest_point_law_holds_the_final_position(exports):
    export = exports("paper")
    plant = PlantParameters()
    k_rest, _, _ = _rest_gains(plant, 0.3)
    controller = ReferenceController(export)
    controller.k = export.ticks + 1000  # long after the maneuver
    dx = np.array([0.01, -0.02, 0.003, 0.004])
    tau = controller.step([0.3 + dx[0], *dx[1:]])
    assert tau == pytest.approx(plant.m * plant.g * 0.3 - k_rest @ dx, rel=1e-10)
    assert controller.step([0.3, 0.0, 0.0, 0.0]) == pytest.approx(plant.m * plant.g * 0.3)


def test_a_sample_time_the_design_cannot_hold_is_refused_with_the_modulus(exports):
    """At Ts = 0.2 s the sampled rest-point loop of the paper's gains is unstable: the
    modulus in the message is the ZOH-sampled loop's (computed here)."""
    with pytest.raises(ExportError, match="too long for this design") as info:
        controller_export(Scenario("state"), 0.2)
    k_rest, A, b = _rest_gains(PlantParameters(), 0.3)
    zoh = expm(np.block([[A, b[:, None]], [np.zeros((1, 5))]]) * 0.2)
    loop = zoh[:4, :4] - np.outer(zoh[:4, 4], k_rest)
    modulus = np.max(np.abs(np.linalg.eigvals(loop)))
    assert modulus > 1.0
    assert f"modulus {modulus:.4g} at the final rest point" in str(info.value)
    assert controller_export(Scenario("state"), 0.1).sample_time == 0.1


def test_flops_are_those_of_the_law(exports):
    """State feedback: 4 errors, 4 products, 3 sums, tau* - correction = 12; integral
    action adds k_I z (2) and z + Ts e (2)."""
    assert step_flops(exports("paper")) == (12, 0)
    assert step_flops(exports("integral")) == (16, 0)
    assert step_flops(exports("integral_saturated_rig")) == (16, 2)
    # + t = k Ts, and per table x, u (3) and 12 multiply-adds per column; the edges
    poly = exports("paper", "polynomial")
    assert step_flops(poly) == (12 + 1 + 2 * 3 + 2 * 12 * 9, 2 * (1 + 1))


def test_the_source_needs_only_stddef_and_has_no_mutable_global(exports):
    for name, form in (("paper", "table"), ("output_integral", "polynomial"),
                       ("integral_saturated_rig", "table")):
        for single in (False, True):
            header, source = c_source(exports(name, form), single=single)
            text = header + source
            assert sorted(set(re.findall(r"#include\s+(\S+)", text))) == [
                '"bbtool_controller.h"', "<stddef.h>"]
            assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", text)
            for line in source.splitlines():  # every file-scope object is const
                if re.match(r"^(static\s+)?[a-z_ ]+\b\w+\s*(\[[^]]*\])+\s*=", line):
                    assert " const " in f" {line}", line
                if line.startswith("static "):  # a constant or a function
                    assert line.startswith("static const ") or "(" in line, line


@needs_cc
@pytest.mark.parametrize("form", ["table", "polynomial"])
def test_json_check_vectors_validate_a_port(exports, tmp_path, form):
    """A port (here the compiled C) fed the JSON's check measurements returns its check
    commands, including samples after the last one (the rest row)."""
    scenario, export = SCENARIOS["output_integral"], exports("output_integral", form)
    data = json.loads(json.dumps(export_json(scenario, export, check_samples=5)))
    assert data["format"] == "bbtool-controller" and data["measured"] == ["r"]
    assert len(data["check"]["tau"]) == export.ticks + 5
    assert data["columns"][:2] == ["r_ref", "tau_ref"]
    compiled = CompiledController(export, tmp_path)
    compiled.reset()
    commands = [compiled.step(y) for y in data["check"]["y"]]
    np.testing.assert_array_equal(commands, data["check"]["tau"])
    table = np.array(data["table"])
    assert table.shape == (export.table.shape[0], len(data["columns"]))
    np.testing.assert_array_equal(table, export.table)
    assert data["form"] == form and ("polynomials" in data) == (form == "polynomial")
    if form == "polynomial":  # the rule in the JSON, applied here to the gains at t = 3 s
        (gains,) = [p for p in data["polynomials"] if p["columns"][0] == "k1"]
        edges, coefficients = np.array(gains["edges"]), np.array(gains["coefficients"])
        s = int(np.searchsorted(edges, 3.0, side="right")) - 1
        x = (3.0 - edges[s]) * gains["scales"][s]
        j = min(max(int(x), 0), gains["pieces"][s] - 1)
        u = x - j
        k = sum(coefficients[gains["first"][s] + j][d] * u**d for d in range(gains["degree"] + 1))
        law = SampledLaw(scenario)
        np.testing.assert_allclose(k, law.gains(3.0), rtol=1e-13)


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["--sample-time", "0.3"], "too long for this design"),
        (["--sample-time", "9"], "smaller than the horizon"),
        (["--sample-time", "0.01", "--reference", "harmonic"], "no sampled form"),
        ([], "--sample-time TS is required"),
        (["--sample-time", "0.01", "--controller", "state", "--dxhat0", "0", "0", "0", "0"],
         "output only"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, argv, fragment):
    out = tmp_path / "ctrl"
    code, stdout, err = run_cli(capsys, "export", "--out", str(out), *argv)
    assert code == 2 and stdout == ""
    assert err.count("\n") == 1 and err.startswith("bbtool: error:") and fragment in err
    assert not out.exists()


def test_out_is_required(capsys):
    code, stdout, err = run_cli(capsys, "export", "--sample-time", "0.01")
    assert code == 2 and stdout == "" and err == (
        "bbtool: error: --out DIR is required: the directory of the exported files\n")


def test_an_out_path_that_is_a_file_is_refused_and_left_alone(tmp_path, capsys):
    path = tmp_path / "ctrl"
    path.write_text("keep me")
    code, stdout, err = run_cli(capsys, "export", "--out", str(path), "--sample-time", "0.01")
    assert code == 2 and stdout == "" and "is not a directory" in err
    assert err.count("\n") == 1
    assert path.read_text() == "keep me"


def test_cli_reports_bytes_flops_and_float32_effect(tmp_path, capsys):
    out = tmp_path / "ctrl"
    code, stdout, _ = run_cli(capsys, "export", "--out", str(out), "--sample-time", "0.02",
                              "--format", "json", "--float32", "--json", "--form", "table")
    assert code == 0
    summary = json.loads(stdout)
    data = json.loads((out / "bbtool_controller.json").read_text())
    assert data["precision"] == "float32"
    assert all(np.float32(v) == v for v in data["rest_row"])
    rows = summary["table_rows"] + 2
    assert summary["table_bytes"] == rows * summary["table_columns"] * 4
    assert summary["flops_per_step"] == 12
    effect = summary["float32"]
    assert 0.0 < effect["max_abs_tau_difference"] < 1e-3
    assert abs(effect["final_r_error_single"] - effect["final_r_error_double"]) < 1e-5


def entries_of(export):
    return [export.index(c) for c in ENTRY_COLUMNS]


def _two_outputs(export, h_theta_scale):
    """The output-feedback export as if the observer also measured theta (y = (r, theta)),
    with H_theta = h_theta_scale * H_r: the generator's measurement vector as a parameter."""
    old = list(export.columns)
    columns = (["r_ref", "theta_ref", "tau_ref"] + [c for c in old if c.startswith("k")]
               + [f"h{i}_r" for i in range(1, 5)] + [f"h{i}_theta" for i in range(1, 5)]
               + old[old.index("a21"):])

    def convert(row):
        value = dict(zip(old, row, strict=True))
        value["theta_ref"] = 0.0
        for i in range(1, 5):
            value[f"h{i}_r"] = value[f"h{i}"]
            value[f"h{i}_theta"] = h_theta_scale * value[f"h{i}"]
        return np.array([value[c] for c in columns])

    return dataclasses.replace(
        export, measured=("r", "theta"), columns=tuple(columns),
        initial_row=convert(export.initial_row), rest_row=convert(export.rest_row),
        table=np.array([convert(r) for r in export.table]).reshape(-1, len(columns)),
    )


@needs_cc
def test_the_measurement_vector_is_a_parameter_of_the_generator(exports, tmp_path):
    """Today output feedback measures r; the generated code takes y of any length and
    order.  With H_theta = 0 a (r, theta) controller gives the r-only commands bit for bit;
    with H_theta != 0 the compiled code is its own numpy interpretation, and theta moves it."""
    base = exports("output_integral")
    rng = np.random.default_rng(1)
    ys = [(0.8 + 0.01 * rng.standard_normal(), 0.02 * rng.standard_normal())
          for _ in range(base.ticks + 3)]
    single = ReferenceController(base)
    single.reset()
    expected = [single.step([r]) for r, _ in ys]
    for scale, directory in ((0.0, tmp_path / "zero"), (0.3, tmp_path / "some")):
        directory.mkdir()
        two = _two_outputs(base, scale)
        compiled = CompiledController(two, directory)
        compiled.reset()
        got = [compiled.step(y) for y in ys]
        reference = ReferenceController(two)
        reference.reset()
        assert got == [reference.step(list(y)) for y in ys]
        # the frozen-time loop of the stability check takes the measurement vector too
        entries = [two.index(c) for c in ENTRY_COLUMNS]
        loops = frozen_loops(two, two.table, two.table[:, entries])
        if scale == 0.0:
            assert got == expected
            np.testing.assert_array_equal(
                loops, frozen_loops(base, base.table, base.table[:, entries_of(base)]))
        else:
            assert np.max(np.abs(np.array(got) - expected)) > 1e-6
    with pytest.raises(ExportError, match="measures r only"):
        controller_export(SCENARIOS["output"], TS, measured=("r", "theta"))
    with pytest.raises(ExportError, match="the rig's delay of 0 samples"):
        controller_export(SCENARIOS["output"], TS, delay=2)


# -- the rig's firmware: two outputs, delay, disturbance observer, quantization -------------
#: The encoder of the rig guide: 4096 counts per turn [rad].
ENCODER = 2 * math.pi / 4096


def _goal(rig):
    """The goal configuration of the rig guide (--controller output --design lqr --measure r
    theta --disturbance-observer --kalman-v 0.1 0.03 --sample-time 0.01 --delay 1)."""
    return Scenario("output", design="lqr", lqr_weights=LQRWeights(), measure=("r", "theta"),
                    disturbance_observer=True, kalman_weights=KalmanWeights(v=(0.1, 0.03)),
                    rig=rig)


FIRMWARE = {
    "goal": _goal(Rig(delay=1)),
    # a heavier ball, a lighter beam, noise on r and theta, the encoder, a torque step, the
    # actuator's resolution and limit
    "goal_mismatched": _goal(Rig(
        actual=PlantParameters(m=0.121, J=0.009, R=0.0155), noise_std=1e-3,
        angle_noise_std=2e-3, angle_resolution=ENCODER, tau_dist=0.01, tau_dist_time=3.0,
        tau_resolution=1e-3, tau_max=1.2, delay=1, seed=3,
    )),
    "paper_delay2": Scenario("state", rig=Rig(delay=2)),
    "paper_output_integral_delay2": Scenario("output", integral_pole=-3.0,
                                             rig=Rig(delay=2, tau_dist=0.005)),
}


@pytest.fixture(scope="module")
def firmware_exports():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = controller_export(FIRMWARE[name], TS)
        return cache[name]

    return get


def joined(grid, values, t):
    """An input at t joined linearly between its samples, as bbtool.loops.sampled documents it:
    lo + w (hi - lo), w = (t - t_c) / (t_c+1 - t_c) (lo at w = 0, hi at w = 1, their mean
    at w = 1/2).  The actuator's rounding turns a last-bit difference of an input into a
    whole resolution step, so the harness forms the inputs in the same operations."""
    cell = min(max(int(np.searchsorted(grid, t, side="right")) - 1, 0), grid.size - 2)
    lo, hi = float(values[cell]), float(values[cell + 1])
    w = float((t - grid[cell]) / (grid[cell + 1] - grid[cell]))
    if w in (0.0, 1.0):
        return lo if w == 0.0 else hi
    return (lo + hi) * 0.5 if w == 0.5 else (hi - lo) * w + lo


def firmware_loop(scenario, controller, ticks, ts=TS):
    """The rig's sampled loop on bbtool's plant (written here): at t_k the sensor reads
    r + n_r and theta + n_theta rounded to the encoder's resolution (ties to even), y is
    (r, theta) in the order of --measure (output feedback) or the state with those
    (state feedback); the command is held on [t_k, t_k+1) plus the rig's disturbance at
    each step's midpoint, RK4 on 1 ms steps.  Returns (tau_k, r(t_k), y_k)."""
    rig = scenario.rig
    plant = rig.plant(scenario.plant)
    grid, U = sampled_inputs(rig, scenario.t_end)
    x = np.array(scenario.plant_x0)
    substeps = math.ceil(ts / 1e-3 - 1e-9)
    controller.reset()
    taus, rs, ys = [], [], []
    for k in range(ticks):
        t = k * ts
        r = x[0] + joined(grid, U[0], t)
        theta = x[2] + (joined(grid, U[2], t) if U.shape[0] > 2 else 0.0)
        if rig.angle_resolution:
            theta = rig.angle_resolution * np.round(theta / rig.angle_resolution)
        measured = {"r": r, "theta": float(theta)}
        if scenario.controller == "output":
            y = [measured[name] for name in scenario.measure]
        else:
            y = [r, x[1], float(theta), x[3]]
        tau = float(controller.step(y))
        taus.append(tau)
        rs.append(x[0])
        ys.append(y)
        h = ((k + 1) * ts - t) / substeps
        for j in range(substeps):
            d = joined(grid, U[1], t + j * h + 0.5 * h)
            x = held_torque_step(x, tau + d, h, plant)
    return np.array(taus), np.array(rs), ys


@functools.lru_cache(maxsize=None)
def firmware_sampled(name, ticks):
    """tau_k and r(t_k) of simulate_sampled (the firmware loop) on FIRMWARE[name]."""
    fine = dataclasses.replace(FIRMWARE[name], samples=2 * ticks + 1)
    resp = simulate_sampled(fine, TS)
    assert not resp.diverged
    return resp.outputs["tau"][1::2][:ticks], resp.outputs["r"][0::2][:ticks]


@needs_cc
@pytest.mark.parametrize("name", list(FIRMWARE))
def test_compiled_firmware_reproduces_simulate_sample_time(name, firmware_exports, tmp_path):
    """The exported firmware (y in the order of --measure, the delay line, the disturbance
    estimate fed forward, the actuator's rounding) gives the commands tau_k and r(t_k) of
    simulate --sample-time to 1e-12 relative, and the Python copy of bb_step is the C code
    bit for bit."""
    scenario, export = FIRMWARE[name], firmware_exports(name)
    compiled = CompiledController(export, tmp_path)
    tau_c, r_c, ys = firmware_loop(scenario, compiled, export.ticks)
    tau_py, r_py = firmware_sampled(name, export.ticks)
    np.testing.assert_allclose(tau_c, tau_py, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r_c, r_py, rtol=1e-12, atol=1e-15)
    reference = ReferenceController(export)
    reference.reset()
    assert [reference.step(y) for y in ys] == tau_c.tolist()
    rig = scenario.rig
    if rig.tau_resolution:  # every command a multiple of the actuator's resolution
        np.testing.assert_allclose(tau_c / rig.tau_resolution,
                                   np.round(tau_c / rig.tau_resolution), rtol=0, atol=1e-9)


@needs_cc
def test_the_delay_line_is_what_the_law_sees(firmware_exports, tmp_path):
    """With delay N the command of sample k depends on y of samples 0 .. k - N only: a
    change of y_k moves tau_{k+N} first (the same command before), and at the first N
    samples the law sees y_0.  Checked on the compiled code with N = 2."""
    export = firmware_exports("paper_delay2")
    compiled = CompiledController(export, tmp_path)
    rng = np.random.default_rng(7)
    ys = [[0.8 + 1e-3 * rng.standard_normal(), 1e-3 * rng.standard_normal(),
           1e-3 * rng.standard_normal(), 1e-3 * rng.standard_normal()] for _ in range(30)]

    def run(ys):
        compiled.reset()
        return [compiled.step(y) for y in ys]

    base = run(ys)
    changed = [list(y) for y in ys]
    changed[10][0] += 1e-3
    moved = run(changed)
    assert moved[:12] == base[:12] and moved[12] != base[12]
    # the first samples: the law reads y_0 until y_1 arrives at sample N + 1 = 3
    first = [list(ys[0])] + [list(y) for y in ys[1:]]
    first[1][0] += 1e-3
    first[2][0] += 1e-3
    assert run(first)[:3] == base[:3]
    # state feedback: tau_k = tau*(t_k) - k(t_k)^T (y_{k-2} - x*(t_{k-2})), by hand
    law = SampledLaw(FIRMWARE["paper_delay2"])
    for k in (0, 1, 2, 25):
        j = max(k - 2, 0)
        x_ref = np.array(law.nominal.outputs(j * TS)[:4])
        tau_ref = law.nominal.outputs(k * TS)[4]
        expected = tau_ref - law.gains(k * TS) @ (np.array(ys[j]) - x_ref)
        assert base[k] == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_the_encoder_is_the_sensor_s_and_the_actuator_the_controller_s(firmware_exports):
    """The angle encoder's resolution and noise happen before y reaches bb_step: they are
    not in the code (the same source with or without them); the actuator's resolution is."""
    base = controller_export(_goal(Rig(delay=1, tau_resolution=1e-3)), TS)
    sensor = controller_export(_goal(Rig(delay=1, tau_resolution=1e-3,
                                         angle_resolution=ENCODER, angle_noise_std=1e-3)), TS)
    assert c_source(base) == c_source(sensor)
    for single in (False, True):
        _, source = c_source(base, single=single)
        assert "#include <math.h>" in source
        assert re.search(r"tau = BB_TAU_RESOLUTION \* rintf?\(tau / BB_TAU_RESOLUTION\)",
                         source)
    _, plain = c_source(firmware_exports("goal"))
    assert "math.h" not in plain and "RESOLUTION" not in plain


def test_firmware_columns_hold_the_observer_of_the_rig(firmware_exports):
    """The rows hold H(t_k) of bbtool.design.rig_observer column by column (5 states, r then
    theta), and after the maneuver the stationary Kalman-Bucy filter of the final rest."""
    from scipy.linalg import solve_continuous_are

    scenario, export = FIRMWARE["goal"], firmware_exports("goal")
    assert export.measured == ("r", "theta") and export.delay == 1 and export.disturbance
    assert export.observer_states == 5 and export.delay_width == 4
    law = SampledLaw(scenario)
    H = law.observer_table(TS, scenario.t_end)
    k = export.first + 100
    row = export.row(k)
    for j, name in enumerate(("r", "theta")):
        for i in range(5):
            assert row[export.index(f"h{i + 1}_{name}")] == H[k, i, j]
    # the rest: A_o at the final rest point, W = diag(w, w_d), V = diag(0.1, 0.03)
    rest = export.rest_row
    a = {c: rest[export.index(c)] for c in ENTRY_COLUMNS}
    A = np.zeros((5, 5))
    A[0, 1] = A[2, 3] = 1.0
    A[1, 0], A[1, 2], A[1, 3] = a["a21"], a["a23"], a["a24"]
    A[3, :4] = a["a41"], a["a42"], a["a43"], a["a44"]
    A[3, 4] = a["b4"]
    C = np.zeros((2, 5))
    C[0, 0] = C[1, 2] = 1.0
    weights = KalmanWeights(v=(0.1, 0.03))
    W = np.diag([*weights.w, weights.disturbance_intensity])
    P = solve_continuous_are(A.T, C.T, W, np.diag([0.1, 0.03]))
    h_rest = P @ C.T / np.array([0.1, 0.03])
    got = np.array([[rest[export.index(f"h{i + 1}_{n}")] for n in ("r", "theta")]
                    for i in range(5)])
    np.testing.assert_allclose(got, h_rest, rtol=1e-9)
    # the held position after the maneuver: the estimation error decays there
    assert np.all(np.linalg.eigvals(A - h_rest @ C).real < 0)


@needs_cc
def test_firmware_float32_and_json_check_a_port(firmware_exports, tmp_path):
    """--float32 of the firmware is its single-precision Python copy bit for bit, and the
    JSON's check vectors (delay, two outputs) validate the compiled double code."""
    scenario, export = FIRMWARE["goal_mismatched"], firmware_exports("goal_mismatched")
    single = CompiledController(export, tmp_path, single=True, name="single")
    tau_single, _, ys = firmware_loop(scenario, single, 300)
    reference = ReferenceController(export, np.float32)
    reference.reset()
    assert [float(reference.step(y)) for y in ys] == tau_single.tolist()
    data = json.loads(json.dumps(export_json(scenario, export, check_samples=3)))
    assert data["measured"] == ["r", "theta"] and data["delay_samples"] == 1
    assert data["tau_resolution_Nm"] == 1e-3 and data["disturbance_observer"]
    # the check run is that of simulate --sample-time, rounding steps included
    tau_py, _ = firmware_sampled("goal_mismatched", export.ticks)
    np.testing.assert_array_equal(data["check"]["tau"][:export.ticks], tau_py)
    compiled = CompiledController(export, tmp_path)
    compiled.reset()
    assert [compiled.step(y) for y in data["check"]["y"]] == data["check"]["tau"]


def test_firmware_bad_input(firmware_exports):
    scenario = FIRMWARE["goal"]
    with pytest.raises(ExportError, match="no polynomial form"):
        choose_form(scenario, firmware_exports("goal"), "polynomial")
    assert choose_form(scenario, firmware_exports("goal"), "auto").form == "table"
    with pytest.raises(ExportError, match="y of this controller is r theta"):
        controller_export(scenario, TS, measured=("theta", "r"))
    with pytest.raises(ExportError, match="the rig's delay of 1 samples"):
        controller_export(scenario, TS, delay=0)


def test_cli_exports_the_goal_configuration(tmp_path, capsys):
    out = tmp_path / "ctrl"
    code, stdout, err = run_cli(
        capsys, "export", "--out", str(out), "--sample-time", "0.02", "--controller",
        "output", "--design", "lqr", "--measure", "r", "theta", "--disturbance-observer",
        "--kalman-v", "0.1", "0.03", "--delay", "1", "--t-end", "6")
    assert code == 0, err
    assert "y                    r theta" in stdout and "a delay of 1 sample," in stdout
    header = (out / C_HEADER).read_text()
    assert "#define BB_MEASUREMENTS 2" in header and "#define BB_DELAY 1" in header


@pytest.mark.parametrize("name", ["goal", "paper_delay2", "paper_output_integral_delay2"])
def test_firmware_frozen_loop_is_the_controller_on_the_frozen_plant(name, firmware_exports):
    """The frozen-time loop of the Ts check (delay line, disturbance state, two outputs)
    is the exported controller itself, run on the linearization of eq. (8) at one row
    sampled with a zero-order hold (written here): the same x_delta, sample by sample."""
    export = firmware_exports(name)
    row = export.row(export.first + 40)
    frozen = dataclasses.replace(export, first=0, initial_row=row, table=row[None],
                                 rest_row=row)
    if export.observer_states:
        a = {c: row[export.index(c)] for c in ENTRY_COLUMNS}
    else:  # state feedback: the entries of A, b at the row's time, from the law
        from bbtool.paper.ltv import linearization_schedule

        entries = linearization_schedule(SampledLaw(FIRMWARE[name]).nominal)
        a = dict(zip(ENTRY_COLUMNS, entries((export.first + 40) * TS), strict=True))
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1, 0], A[1, 2], A[1, 3] = a["a21"], a["a23"], a["a24"]
    A[3, :] = a["a41"], a["a42"], a["a43"], a["a44"]
    block = np.zeros((5, 5))
    block[:4, :4], block[3, 4] = A * TS, a["b4"] * TS
    zoh = expm(block)
    phi, gamma = zoh[:4, :4], zoh[:4, 4]
    reference = {"r": "r_ref", "theta": "theta_ref"}
    controller = ReferenceController(frozen)
    controller.reset()
    M = frozen_loops(frozen, row[None], np.array([[a[c] for c in ENTRY_COLUMNS]]))[0]
    x = np.array([0.02, -0.01, 0.005, 0.01])
    state = None
    for _ in range(12):
        if export.output:
            y = [x[STATE_SIGNALS_INDEX[n]] + row[export.index(reference[n])]
                 for n in export.measured]
        else:
            y = list(x + row[[export.index(c) for c in
                              ("r_ref", "r_ref_dot", "theta_ref", "theta_ref_dot")]])
        tau = controller.step(y)
        if state is None:  # the delay line starts full of the first sample
            n_line = export.delay * export.delay_width
            state = np.concatenate([x, frozen.initial_estimate,
                                    [0.0] * (1 if export.integral else 0), [0.0] * n_line])
            if n_line:
                slot = [controller.state[f"dl0_{j}"] for j in range(export.delay_width)]
                state[-n_line:] = np.tile(slot, export.delay)
        x = phi @ x + gamma * (tau - row[export.index("tau_ref")])
        state = M @ state
        np.testing.assert_allclose(state[:4], x, rtol=1e-9, atol=1e-14)


STATE_SIGNALS_INDEX = {"r": 0, "theta": 2}


def test_a_sample_time_the_firmware_cannot_hold_is_refused(firmware_exports):
    """The delay the firmware adds is in the frozen-time check: delay 2 with the paper's
    design holds Ts = 10 ms but not 0.1 s (that holds without the delay)."""
    assert controller_export(Scenario("state"), 0.1).sample_time == 0.1
    with pytest.raises(ExportError, match=r"too long for this design.*delay\).*modulus"):
        controller_export(FIRMWARE["paper_delay2"], 0.1)
