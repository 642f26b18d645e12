"""Regression tests of the third reliability round: hostile inputs and wrong verdicts.

One section per class of hole: exceptions escaping validation, unbounded inputs and
waits, signals, outputs over inputs, reproducible results, verdicts (the beam, diverged
runs, held signals), documented features, standard output, arguments that cannot take
effect, and number parsing.  Through the command line a failure is one line
``bbtool: error: ...`` with status 2 that leaves the directory as it was; through the
API it is a :class:`bbtool.base.errors.BBToolError`.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import bbtool.paper.references as references  # noqa: E402
import bbtool.studies.distributed as distributed  # noqa: E402
import bbtool.studies.sweep as sweep_module  # noqa: E402
from bbtool.base.errors import (  # noqa: E402
    BBToolError,
    ConfigError,
    InfeasibleManeuverError,
    OutputError,
    ParameterError,
    PoleError,
)
from bbtool.base.parameters import Maneuver, PlantParameters  # noqa: E402
from bbtool.base.validate import parse_float, real_number, state_vector  # noqa: E402
from bbtool.cli import main  # noqa: E402
from bbtool.paper.planning import NominalTrajectory, RestToRest  # noqa: E402
from bbtool.paper.references import Harmonic, SampledReference, Waypoints  # noqa: E402
from bbtool.studies.distributed import (  # noqa: E402
    Checkpoint,
    CheckpointError,
    ClusterError,
    DaskExecutor,
    RunOptions,
    Study,
    run_study,
)
from bbtool.studies.scenarios import Scenario, run_scenario, run_summary  # noqa: E402

from .test_hostile import snapshot  # noqa: E402

PREFIX = "bbtool: error: "
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def env(**extra) -> dict[str, str]:
    """The environment of a ``python -m bbtool`` subprocess: this source tree first."""
    out = dict(os.environ, PYTHONPATH=ROOT, MPLBACKEND="Agg")
    out.update(extra)
    return out


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture
def refused(capsys, here):
    """``refused(argv, *fragments)``: status 2, one line with every fragment, nothing changed."""

    def check(argv, *fragments):
        before = snapshot(here)
        code = main([str(a) for a in argv])
        captured = capsys.readouterr()
        assert code == 2, (argv, code, captured.err)
        assert captured.out == ""
        err = captured.err
        assert err.startswith(PREFIX) and err.count("\n") == 1, err
        assert "internal error" not in err
        for fragment in fragments:
            assert fragment in err, (fragment, err)
        assert snapshot(here) == before
        return err

    return check


def paper_samples(path, n=200, bom=False, t_end=8.0):
    """The paper's move r* of eq. (5) sampled on [0, t_end] into a CSV file t, r."""
    t = np.linspace(0.0, t_end, n)
    r = RestToRest(Maneuver()).derivatives(t, 0)[0]
    text = "t,r\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, r, strict=True))
    path.write_bytes(("\ufeff" if bom else "").encode() + text.encode())
    return path


# -- 1. exceptions escaping validation -----------------------------------------------------
def test_a_reference_field_beyond_the_csv_limit_is_one_line(refused, here):
    (here / "big.csv").write_text("t,r\n0," + "1" * (csv.field_size_limit() + 10) + "\n")
    refused(["plan", "--reference", "samples", "--reference-file", "big.csv"],
            "reference file 'big.csv' is not a CSV table")


def test_a_harmonic_period_too_short_for_a_double_is_refused(refused):
    refused(["plan", "--reference", "harmonic", "--period", "1e-300"], "at least 0.001 s")
    with pytest.raises(ParameterError, match="at least 0.001 s"):
        Harmonic(period=1e-300)


def test_sixty_five_and_more_waypoints_are_evaluated_move_by_move():
    """np.choose takes at most 64 arrays: 70 waypoints once raised ValueError."""
    points = [(0.1 * k, 0.8 - 0.001 * k) for k in range(70)]
    reference = Waypoints(points)
    t = np.linspace(-1.0, 8.0, 901)
    got = reference.derivatives(t, 2)
    # independently: each move of eq. (5) on its own interval, rest outside
    expected = [np.empty_like(t) for _ in range(3)]
    for k in range(len(points) - 1):
        (t0, r0), (t1, r1) = points[k], points[k + 1]
        inside = (t >= t0) & (t < t1) if k else t < t1
        if k == len(points) - 2:
            inside |= t >= t1
        move = RestToRest(Maneuver(r0, r1, t0, t1)).derivatives(t[inside], 2)
        for j in range(3):
            expected[j][inside] = move[j]
    for j in range(3):
        np.testing.assert_allclose(got[j], expected[j], rtol=0, atol=1e-12)
    assert got[0][-1] == points[-1][1]


def test_sixty_five_waypoint_pairs_plan_through_the_command_line(capsys):
    pairs = [str(v) for k in range(66) for v in (0.1 * k, 0.8 - 0.0005 * k)]
    assert main(["plan", "--reference", "waypoints", "--waypoints", *pairs, "--samples", "5",
                 "--json"]) == 0
    assert "theta_ref_max_abs" in json.loads(capsys.readouterr().out)


def test_a_bogus_mplbackend_does_not_break_the_command_line(tmp_path):
    for extra in ([], ["--plot", "p.png"]):
        done = subprocess.run(
            [sys.executable, "-m", "bbtool", "plan", "--samples", "5", *extra], cwd=tmp_path,
            env=env(MPLBACKEND="no-such-backend"), capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert done.returncode == 0 and done.stderr == "", done.stderr
    assert (tmp_path / "p.png").read_bytes().startswith(b"\x89PNG")


def test_a_deleted_working_directory_is_one_line_for_local_workers(tmp_path):
    pytest.importorskip("distributed", reason="needs the 'distributed' extra")
    gone = tmp_path / "gone"
    gone.mkdir()
    script = (
        "import os, sys; os.chdir(sys.argv[1]); os.rmdir(sys.argv[1]);"
        "from bbtool.cli import main;"
        "sys.exit(main(['sweep', '--workers', '1', '--r0', '0', '0', '1', '--theta0', '0', '0',"
        " '1']))"
    )
    done = subprocess.run([sys.executable, "-c", script, str(gone)], env=env(),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "working directory no longer exists" in done.stderr


@pytest.mark.parametrize("address", ["tls://127.0.0.1:8786", "ucx://127.0.0.1:8786"])
def test_schedulers_other_than_tcp_are_refused(refused, address):
    refused(["sweep", "--scheduler", address], "only tcp:// schedulers are supported")


def _checkpoint(tmp_path, runs=6):
    from .test_distributed import draws

    study = Study("draws", runs, draws, {"seed": 3}, {"seed": 3})
    directory = tmp_path / "ck"
    run_study(study, RunOptions(chunk_size=2, checkpoint=directory))
    return study, directory


def _chunk(directory, start, stop):
    return directory / f"runs-{start:012d}-{stop:012d}.npz"


@pytest.mark.parametrize("damage, message", [
    ("truncate", "cannot read checkpoint chunk"),
    ("garbage", "cannot read checkpoint chunk"),
    ("rename", "holds runs [4, 6], not runs 2..3 as its name says"),
    ("foreign", "not written for this checkpoint's configuration"),
])
def test_damaged_checkpoint_chunks_are_refused_before_any_run(tmp_path, damage, message):
    from .test_distributed import draws

    study, directory = _checkpoint(tmp_path)
    target = _chunk(directory, 2, 4)
    if damage == "truncate":
        target.write_bytes(target.read_bytes()[:300])
    elif damage == "garbage":
        target.write_bytes(b"not a zip archive at all")
    elif damage == "rename":
        target.write_bytes(_chunk(directory, 4, 6).read_bytes())
    else:  # the same runs of another configuration
        other = Study("draws", 6, draws, {"seed": 4}, {"seed": 4})
        run_study(other, RunOptions(chunk_size=2, checkpoint=tmp_path / "other"))
        target.write_bytes(_chunk(tmp_path / "other", 2, 4).read_bytes())
    os.remove(_chunk(directory, 0, 2))  # a chunk to compute: none may run before the check
    calls = []

    def counting(argument, start, stop):
        calls.append(start)
        return draws(argument, start, stop)

    counted = Study("draws", 6, counting, {"seed": 3}, {"seed": 3})
    with pytest.raises(CheckpointError, match=message.replace("[", r"\[").replace("]", r"\]")):
        run_study(counted, RunOptions(chunk_size=2, checkpoint=directory, resume=True))
    assert calls == [] and study.hash == counted.hash


def test_wrong_types_in_the_api_are_bbtool_errors(tmp_path):
    from bbtool.plots.closed_loop import plot_tracking
    from bbtool.studies.montecarlo import MonteCarlo, run_montecarlo
    from bbtool.studies.tables import simulate_table

    run = simulate_table(Scenario(samples=5))
    for call in (
        lambda: run.to_files(None),
        lambda: run_scenario(None),
        lambda: run_summary("resp"),
        lambda: plot_tracking(None),
        lambda: MonteCarlo(Scenario(), 2, spreads=(3,)),
        lambda: MonteCarlo(Scenario(), 2, spreads="m=10%"),
        lambda: MonteCarlo(None, 2),
        lambda: run_montecarlo("study"),
        lambda: Checkpoint(tmp_path / "c", None, resume=False),
    ):
        with pytest.raises(BBToolError):
            call()


def test_monte_carlo_spreads_may_be_written_as_text():
    from bbtool.studies.montecarlo import MonteCarlo, Spread

    study = MonteCarlo(Scenario(), 2, spreads=("m=10%", Spread("J", 0.001, False)))
    assert study.spreads == (Spread("m", 0.1, True), Spread("J", 0.001, False))


# -- 2. unbounded inputs and waits ---------------------------------------------------------
def test_a_reference_file_that_never_ends_is_refused_quickly(refused):
    begin = time.monotonic()
    refused(["plan", "--reference", "samples", "--reference-file", "/dev/zero"],
            "is larger than 64 MiB")
    assert time.monotonic() - begin < 10.0


def test_reference_files_are_capped_in_bytes_and_rows(here, monkeypatch):
    path = paper_samples(here / "r.csv")
    monkeypatch.setattr(references, "MAX_REFERENCE_ROWS", 150)
    with pytest.raises(ParameterError, match="has 201 lines; at most 150 samples"):
        SampledReference.from_csv(path)
    monkeypatch.setattr(references, "MAX_REFERENCE_BYTES", 1000)
    with pytest.raises(ParameterError, match="larger than"):
        SampledReference.from_csv(path)


def test_the_number_of_local_workers_is_capped(refused):
    refused(["sweep", "--workers", "1000000"], "from 1 to 64")
    with pytest.raises(ClusterError, match="from 1 to 64"):
        DaskExecutor(workers=65)
    assert DaskExecutor(workers=np.int64(2)).requested == 2


def test_a_listener_that_is_no_dask_scheduler_is_refused_within_the_timeout():
    pytest.importorskip("distributed", reason="needs the 'distributed' extra")
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(4)
        accepted = []
        threading.Thread(target=lambda: accepted.append(server.accept()), daemon=True).start()
        address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
        begin = time.monotonic()
        with pytest.raises(ClusterError, match="sent no dask handshake within 1 s"):
            with DaskExecutor(scheduler=address, connect_timeout=1.0):
                pass
        assert time.monotonic() - begin < 3.0
        for connection, _ in accepted:
            connection.close()


def test_a_scheduler_without_workers_says_so(monkeypatch):
    pytest.importorskip("distributed", reason="needs the 'distributed' extra")
    monkeypatch.setattr(distributed, "WORKER_TIMEOUT", 0.5)
    scheduler = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
         "--port", "0", "--no-dashboard"],
        stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        address = None
        for line in scheduler.stderr:
            if "Scheduler at:" in line:
                address = line.split("Scheduler at:")[1].strip()
                break
        assert address is not None
        with pytest.raises(ClusterError, match="has no workers .* start one with 'dask worker"):
            with DaskExecutor(scheduler=address):
                pass
    finally:
        scheduler.terminate()
        scheduler.wait(timeout=30)


# -- 3. signals ----------------------------------------------------------------------------
@pytest.mark.parametrize("signum, status, err", [
    (signal.SIGTERM, 143, ""), (signal.SIGINT, 130, "bbtool: interrupted\n"),
])
def test_a_signal_during_a_study_gives_its_documented_status(capsys, here, monkeypatch,
                                                            signum, status, err):
    """The study layer once turned SIGTERM into a plain Ctrl-C (status 130)."""

    def signalled(task, start, stop):
        os.kill(os.getpid(), signum)
        time.sleep(5)  # the signal arrives before this ends
        raise AssertionError("not interrupted")

    monkeypatch.setattr(sweep_module, "sweep_chunk", signalled)
    code = main(["sweep", "--r0", "0", "0", "1", "--theta0", "0", "0", "1", "--out", "s.csv"])
    captured = capsys.readouterr()
    assert (code, captured.err, captured.out) == (status, err, "")
    assert os.listdir(here) == []


# -- 4. outputs over inputs ----------------------------------------------------------------
def test_no_output_replaces_the_reference_file(refused, here):
    paper_samples(here / "ref.csv")
    (here / "ref.toml").write_text(
        '[reference]\nreference = "samples"\nreference_file = "ref.csv"\n'
    )
    base = ["plan", "--reference", "samples", "--reference-file", "ref.csv"]
    refused([*base, "--out", "ref.csv"], "it is the --reference-file file this command reads")
    refused([*base, "--plot", "./ref.csv"], "--reference-file")
    refused(["plan", "--config", "ref.toml", "--out", "ref.csv"], "--reference-file")


def test_no_output_goes_into_the_checkpoint(capsys, refused, here):
    grid = ["--r0", "0", "0.01", "2", "--theta0", "0", "0", "1", "--chunk-size", "1"]
    assert main(["sweep", *grid, "--checkpoint", "ck"]) == 0
    capsys.readouterr()
    for target in ("ck/manifest.json", "ck/runs-000000000000-000000000001.npz", "ck/new.csv"):
        refused(["sweep", *grid, "--checkpoint", "ck", "--resume", "--out", target],
                "inside the --checkpoint directory")


# -- 5. reproducible outputs -----------------------------------------------------------------
def test_the_monte_carlo_summary_holds_no_wall_clock_time():
    from bbtool.studies.montecarlo import MonteCarlo, run_montecarlo

    study = MonteCarlo(Scenario(samples=81), 2, spreads=("m=5%",), seed=1)
    first, second = (json.dumps(run_montecarlo(study).summary()) for _ in range(2))
    assert first == second and "elapsed" not in first


# -- 6. verdicts -----------------------------------------------------------------------------
def test_a_move_to_the_end_of_the_beam_is_infeasible(refused):
    refused(["plan", "--r-final", "1.0"], "leaves the beam", "L = 1 m", "margin 0 m")
    refused(["simulate", "--controller", "state", "--r-final", "1.5"], "margin -0.5 m")
    refused(["plan", "--reference", "waypoints", "--waypoints", "2", "0.8", "5", "1.5"],
            "|r*| reaches 1.5 m at t = 5 s")
    nominal = NominalTrajectory(PlantParameters(), Maneuver(r_final=0.95))
    assert nominal.beam_margin == pytest.approx(0.05, abs=1e-15)


def test_a_harmonic_reference_is_judged_by_the_farthest_point_it_reaches():
    reference = Harmonic(r_init=0.5, amplitude=0.6, period=4.0, t_i=2.0, t_f=5.5)
    farthest, at = reference.max_abs_position
    assert farthest == pytest.approx(1.1)
    assert reference(at) == pytest.approx(1.1, abs=1e-12)  # the bound is reached there
    with pytest.raises(InfeasibleManeuverError, match="reaches 1.1 m"):
        NominalTrajectory(PlantParameters(), reference)
    NominalTrajectory(PlantParameters(beam_length=1.2), reference)


def test_the_atlas_marks_the_end_of_the_beam_infeasible_and_refuses_a_start_off_it():
    from bbtool.studies.atlas import run_atlas

    result = run_atlas(PlantParameters(), Maneuver(), r_final=[1.0], duration=[3.0])
    assert not result.verdicts["feasible"].any()
    with pytest.raises(InfeasibleManeuverError, match="starts off the beam"):
        run_atlas(PlantParameters(beam_length=0.5), Maneuver(), r_final=[0.3], duration=[3.0])


def test_a_start_off_the_beam_is_refused_by_every_subcommand(refused):
    for command in (["plan"], ["rank"], ["gains"], ["simulate", "--controller", "state"],
                    ["montecarlo", "--runs", "2"], ["atlas"], ["sweep"]):
        refused([*command, "--beam-length", "0.5"], "is below its half-length L = 0.5 m")


def test_a_diverged_run_is_summarized_at_its_divergence():
    scenario = Scenario(dx0=(-0.5, 0.0, 1.2, 0.0), samples=81)
    resp = run_scenario(scenario)
    assert resp.diverged
    summary = run_summary(resp)
    # it left the beam: at the divergence time |r| is the half-length L exactly
    assert abs(summary["x_final"][0]) == pytest.approx(scenario.plant.beam_length, abs=1e-9)
    assert resp.time[-1] < summary["diverged_at"]  # the last sample is before it
    assert abs(resp.outputs["r"][-1]) < abs(summary["x_final"][0])
    r_ref = resp.diverged_outputs["r_ref"]
    assert summary["tracking_error_final"][0] == pytest.approx(summary["x_final"][0] - r_ref)


def test_a_held_torque_peaks_at_its_largest_held_value():
    from bbtool.loops.sampled import simulate_sampled

    resp = simulate_sampled(Scenario(samples=801), 0.02)
    summary = run_summary(resp)
    held = np.abs(resp.outputs["tau"])
    # every 0.02 s hold spans two output samples 0.01 s apart: each held value is sampled
    assert summary["max_abs_tau"] == float(held.max())


# -- 7. documented features ----------------------------------------------------------------
def test_sweep_follows_a_sampled_reference(capsys, here):
    paper_samples(here / "ref.csv", n=400)
    grid = ["--r0", "-0.1", "0.1", "2", "--theta0", "0", "0", "1", "--json"]
    assert main(["sweep", *grid, "--reference", "samples", "--reference-file", "ref.csv"]) == 0
    sampled = json.loads(capsys.readouterr().out)
    assert main(["sweep", *grid]) == 0
    rest = json.loads(capsys.readouterr().out)
    # the spline through samples of eq. (5) is eq. (5) to 1e-3 m: the same verdicts
    assert sampled["fraction_converged"] == rest["fraction_converged"]


def test_animate_writes_through_a_pipe(capsys, here):
    """A named pipe (like /dev/null and links to them) is written straight through."""
    os.mkfifo(here / "pipe")
    received = []

    def read():
        with open(here / "pipe", "rb") as handle:
            received.append(handle.read())

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    short = ["--r-final", "0.6", "--t-i", "0.2", "--t-f", "2.2", "--t-end", "2.5",
             "--samples", "26"]
    code = main(["simulate", "--controller", "state", *short, "--animate", "pipe"])
    assert code in (0, 1), capsys.readouterr().err  # (1: ran, not converged; still written)
    reader.join(timeout=30)
    assert received and received[0].startswith(b"GIF89a")
    assert os.listdir(here) == ["pipe"]


@pytest.mark.parametrize("target", ["/dev/null", "null.gif", "null"])
def test_special_animation_targets_pass_the_early_check(here, target):
    from bbtool.cli.simulate import _check_gif_path
    from bbtool.plots.animation import _check_path

    for name in ("null.gif", "null"):
        os.symlink("/dev/null", here / name)
    _check_gif_path(target)
    assert _check_path(target) == target


def test_an_animation_target_is_refused_before_the_simulation(refused, here, monkeypatch):
    import bbtool.studies.scenarios

    def never(*args, **kwargs):
        raise AssertionError("simulated before the output was checked")

    monkeypatch.setattr(bbtool.studies.scenarios, "run_scenario", never)
    (here / "d.gif").mkdir()
    refused(["simulate", "--controller", "state", "--animate", "d.gif"], "is a directory")
    refused(["simulate", "--controller", "state", "--animate", "a.png"], ".gif")


# -- 8. standard output ----------------------------------------------------------------------
def test_a_reader_that_leaves_early_costs_no_figure_and_no_status(tmp_path):
    process = subprocess.Popen(
        [sys.executable, "-m", "bbtool", "simulate", "--controller", "state", "--samples",
         "81", "--out", "/dev/stdout", "--plot", "p.png"],
        cwd=tmp_path, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    first = process.stdout.readline()
    process.stdout.close()  # like "| head -1"
    err = process.stderr.read()
    assert process.wait(timeout=120) == 0, err
    assert first.startswith(b"t,r,") and err == b""
    assert (tmp_path / "p.png").read_bytes().startswith(b"\x89PNG")


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
@pytest.mark.parametrize("argv", [["--help"], ["plan", "--help"], ["--version"]])
def test_help_that_cannot_be_written_is_an_error(argv):
    with open("/dev/full", "w") as full:
        done = subprocess.run([sys.executable, "-m", "bbtool", *argv], env=env(), stdout=full,
                              stderr=subprocess.PIPE, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr == "bbtool: error: cannot write the help text: no space left on device\n"


# -- 9. arguments that cannot take effect ----------------------------------------------------
def test_complex_numbers_are_not_silently_made_real():
    with pytest.raises(ParameterError, match="complex"):
        real_number(np.complex128(1 + 2j), "t_end")
    with pytest.raises(ParameterError, match="complex"):
        state_vector(np.array([0.9, 0, 0.1j, 0]), "x0", 4, "r, r_dot, theta, theta_dot")
    with pytest.raises(ParameterError, match="complex"):
        Scenario(t_end=np.complex128(8 + 1j))
    assert real_number(np.float32(2.5), "t") == 2.5


def test_poles_do_not_apply_to_the_lqr_design(refused):
    from bbtool.studies.explorer import explore
    from bbtool.studies.tables import gains_table

    with pytest.raises(PoleError, match="do not apply to design 'lqr'"):
        Scenario(design="lqr", poles=(-3.0,) * 4)
    with pytest.raises(PoleError, match="observer_poles do not apply"):
        Scenario(design="lqr", controller="output", observer_poles=(-6.0,) * 4)
    with pytest.raises(PoleError, match="do not apply to design 'lqr'"):
        gains_table(design="lqr", poles=(-3.0,) * 4)
    with pytest.raises(PoleError, match="do not apply to design 'lqr'"):
        explore(pole=-3.0, design="lqr", samples=5)
    Scenario(design="lqr")  # the defaults are no poles given
    refused(["compare", "--designs", "paper", "--lqr-q", "1", "1", "1", "1"],
            "--lqr-q weights the lqr design, which --designs paper does not run")


# -- 10. numbers, types, hints ---------------------------------------------------------------
@pytest.mark.parametrize("text", ["1_000", " 0.3", "0.3 ", "\u0660.\u0663", "-2_0", "0x10"])
def test_numbers_on_the_command_line_are_plain_ascii(refused, text):
    refused(["plan", "--r-final", text], "argument --r-final: expected a number")


def test_integers_on_the_command_line_are_plain_ascii(refused):
    refused(["plan", "--samples", "1_000"], "argument --samples")
    refused(["sweep", "--chunk-size", "\u0661\u0660"], "argument --chunk-size")
    assert parse_float("-1.5e-3") == -1.5e-3 and parse_float("inf") == math.inf


def test_reference_cells_are_plain_numbers_and_errors_never_echo_the_file(refused, here):
    (here / "secret.csv").write_text("password=hunter2\n")
    err = refused(["plan", "--reference", "samples", "--reference-file", "secret.csv"],
                  "must have a header row naming columns 't' and 'r'")
    assert "hunter2" not in err and "password" not in err
    (here / "sep.csv").write_text("t,r\n0,0.8\n1_0,0.8\n")
    refused(["plan", "--reference", "samples", "--reference-file", "sep.csv"],
            "line 3: expected numbers in columns t and r")


def test_a_byte_order_mark_is_skipped_in_a_reference_and_named_in_a_config(refused, here):
    plain = SampledReference.from_csv(paper_samples(here / "plain.csv"))
    marked = SampledReference.from_csv(paper_samples(here / "bom.csv", bom=True))
    np.testing.assert_array_equal(plain.samples_r, marked.samples_r)
    (here / "bom.toml").write_bytes(b"\xef\xbb\xbf[plant]\nm = 0.11\n")
    refused(["plan", "--config", "bom.toml"], "byte-order mark (BOM)", "without BOM")
    with pytest.raises(ConfigError, match="BOM"):
        from bbtool.files.config import load_config

        load_config(here / "bom.toml")


def test_numpy_integers_are_accepted_and_bools_refused_alike():
    from bbtool.studies.montecarlo import MonteCarlo

    assert Scenario(samples=np.int64(81)).samples == 81
    study = MonteCarlo(Scenario(samples=81), np.int32(2), seed=np.int64(3))
    assert (study.runs, study.seed) == (2, 3) and type(study.runs) is int
    for call in (lambda: Scenario(samples=True), lambda: MonteCarlo(Scenario(), True),
                 lambda: Scenario(t_end="8"), lambda: Scenario(x0=np.array([True] * 4))):
        with pytest.raises(ParameterError):
            call()


def test_an_output_error_names_a_bad_directory_argument(tmp_path):
    from bbtool.studies.tables import plan_table

    with pytest.raises(OutputError, match="directory must be a path"):
        plan_table().to_files(3)


def test_a_diverged_run_still_writes_its_table_up_to_the_divergence(capsys, here):
    """The rule for exit 2 after a run (not bad input): the outputs are written."""
    code = main(["simulate", "--controller", "state", "--dx0", "-0.5", "0", "1.2", "0",
                 "--samples", "81", "--out", "d.csv"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("bbtool: error: simulation diverged") and err.count(
        "\n") == 1
    with open(here / "d.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert 0.0 < float(rows[-1]["t"]) < 8.0 and abs(float(rows[-1]["r"])) < 1.0


def test_reproduce_checks_its_files_before_computing(refused, here, monkeypatch):
    import bbtool.studies.tables

    def never(*args, **kwargs):
        raise AssertionError("computed before the outputs were checked")

    monkeypatch.setattr(bbtool.studies.tables, "reproduce", never)
    (here / "out").mkdir()
    (here / "out" / "summary.json").write_text("[plant]\nm = 0.11\n")
    refused(["reproduce", "--out", "out", "--config", "out/summary.json"],
            "it is the --config file this command reads")


def test_a_horizon_may_cut_a_move_and_the_plan_still_covers_all_of_it(capsys, here):
    """The rule for moves not finished at t_end (or started before 0): accepted, since a
    short horizon is a way to look at a move's start; feasibility and the beam are judged
    over the whole move, beyond t_end too."""
    assert main(["plan", "--t-f", "22", "--t-end", "8", "--samples", "5", "--out", "p.csv"]) == 0
    with open(here / "p.csv") as handle:
        r_end = float(list(csv.DictReader(handle))[-1]["r_ref"])
    assert 0.3 < r_end < 0.8  # still on the way at t_end
    capsys.readouterr()
    assert main(["plan", "--t-i", "-1", "--samples", "5", "--json"]) == 0
    capsys.readouterr()
    # ... but a move that leaves the beam after t_end is refused all the same
    assert main(["plan", "--r-final", "1.2", "--t-f", "22", "--t-end", "8"]) == 2
    assert "leaves the beam" in capsys.readouterr().err


# -- hazard: checks that run late ------------------------------------------------------------
#: Weights whose LQR design has no stabilizing Riccati solution (no state is weighted).
UNDETECTABLE = ["--design", "lqr", "--lqr-q", "0", "0", "0", "0"]


@pytest.fixture
def no_chunk_runs(monkeypatch):
    """Every study's chunk function replaced by one that fails the test if it runs."""
    import bbtool.studies.atlas as atlas_module
    import bbtool.studies.montecarlo as montecarlo_module

    def never(*args, **kwargs):
        raise AssertionError("a chunk ran before the inputs were checked")

    monkeypatch.setattr(sweep_module, "sweep_chunk", never)
    monkeypatch.setattr(atlas_module, "atlas_chunk", never)
    monkeypatch.setattr(montecarlo_module, "run_range", never)


@pytest.mark.parametrize("argv", [
    ["sweep", "--r0", "0", "0", "1", "--theta0", "0", "0", "1", *UNDETECTABLE],
    ["montecarlo", "--runs", "2", *UNDETECTABLE],
])
def test_a_design_that_cannot_be_made_is_its_own_error_not_a_chunks(refused, no_chunk_runs,
                                                                    argv):
    err = refused(argv + ["--out", "o.csv"], "LQR design", "(--lqr-q)", "not detectable")
    assert "chunk" not in err


def test_the_api_makes_each_study_s_design_before_any_chunk(no_chunk_runs):
    from bbtool.base.errors import RiccatiError
    from bbtool.design.lqr import LQRWeights
    from bbtool.studies.atlas import run_atlas
    from bbtool.studies.compare import compare_designs
    from bbtool.studies.montecarlo import MonteCarlo, run_montecarlo
    from bbtool.studies.sweep import run_sweep

    undetectable = Scenario(design="lqr", lqr_weights=LQRWeights(q=(0.0, 0.0, 0.0, 0.0)))
    with pytest.raises(RiccatiError, match="not detectable"):
        run_sweep(undetectable, [0.0], [0.0])
    with pytest.raises(RiccatiError, match="not detectable"):
        run_montecarlo(MonteCarlo(undetectable, runs=2))
    with pytest.raises(RiccatiError, match="not detectable"):
        compare_designs(Scenario(), ("lqr",), lqr_weights=undetectable.lqr_weights)
    with pytest.raises(PoleError, match="controller poles: pole 1 is not strictly"):
        run_atlas(r_final=[0.3], duration=[3.0], poles=(1.0, -2.0, -2.0, -2.0))
    with pytest.raises(PoleError, match="observer poles: exactly 4 poles"):
        run_atlas(r_final=[0.3], duration=[3.0], controller="output", observer_poles=(-2.0,))
    with pytest.raises(ParameterError, match="design must be one of paper, ltv, lqr"):
        run_atlas(r_final=[0.3], duration=[3.0], design="bogus")


@pytest.mark.parametrize("argv", [
    ["sweep", "--r0", "0", "0", "1", "--theta0", "0", "0", "1"],
    ["montecarlo", "--runs", "2"],
    ["atlas", "--r-final", "0.3", "0.3", "1", "--duration", "3", "3", "1"],
])
def test_output_targets_are_checked_before_any_chunk(refused, no_chunk_runs, here, argv):
    (here / "taken").mkdir()
    refused(argv + ["--out", "taken"], "taken")
    refused(argv + ["--plot", "missing/p.png"], "missing")


def test_bad_run_options_are_refused_before_anything_runs(no_chunk_runs, tmp_path):
    from bbtool.studies.sweep import run_sweep

    for options, message in [
        (dict(chunk_size=0), "chunk size must be an integer >= 1"),
        (dict(executor="dask"), "executor must be a concurrent.futures.Executor"),
        (dict(resume=True), "resume needs a checkpoint directory"),
        (dict(resume="yes", checkpoint=tmp_path), "resume must be True or False"),
        (dict(on_chunk=3), "on_chunk must be callable"),
    ]:
        with pytest.raises(BBToolError, match=message):
            RunOptions(**options)
    with pytest.raises(BBToolError, match="options must be a bbtool.studies.distributed.Run"):
        run_sweep(Scenario(), [0.0], [0.0], options={"chunk_size": 2})


# -- numbers by one rule in the study grids, the rig and the input grid ---------------------------


@pytest.mark.parametrize(
    "call, fragment",
    [
        (lambda: sweep_module.run_sweep(Scenario(), [True, 0.01], [0.0]), "r0: the grid"),
        (lambda: sweep_module.run_sweep(Scenario(), [0.0], ["0.1"]), "theta0: the grid"),
        (lambda: sweep_module.run_sweep(Scenario(controller="output"), [0.0], [0.0],
                                        estimation_error=("0.01", 0.0)), "estimation_error"),
        (lambda: sweep_module.run_sweep(Scenario(controller="output"), [0.0], [0.0],
                                        estimation_error=(True, 0.0)), "estimation_error"),
        (lambda: sweep_module.grid_axis("0", 1.0, 3, "r0"), "r0: MIN"),
        (lambda: sweep_module.grid_axis(0.0, True, 3, "r0"), "r0: MAX"),
    ],
)
def test_sweep_grids_follow_the_one_rule_for_numbers(call, fragment):
    with pytest.raises(ParameterError, match=fragment):
        call()


def test_atlas_grids_follow_the_one_rule_for_numbers():
    from bbtool.studies.atlas import run_atlas

    for kwargs, fragment in (({"r_final": ["0.5"]}, "r_final: the grid"),
                             ({"r_final": [True]}, "r_final: the grid"),
                             ({"duration": [True, 3.0]}, "duration: the grid"),
                             ({"settle": True}, "settle")):
        with pytest.raises(ParameterError, match=fragment) as e:
            run_atlas(**{"r_final": [0.5], "duration": [3.0], **kwargs})
        assert e.value.parameter in kwargs
    # numpy numbers are numbers
    with pytest.raises(ParameterError, match="durations must be positive"):
        run_atlas(r_final=np.array([0.5], dtype=np.float32), duration=[np.int64(0)])


@pytest.mark.parametrize("kwargs", [{"noise_std": "1e-3"}, {"noise_std": True},
                                    {"tau_max": True}, {"tau_dist": "0.1"}])
def test_rig_numbers_follow_the_one_rule(kwargs):
    from bbtool.loops.rig import Rig

    with pytest.raises(ParameterError, match=next(iter(kwargs))):
        Rig(**kwargs)


@pytest.mark.parametrize("noise", [["--noise-std", "1e-3"], []])
def test_a_too_fine_noise_grid_is_refused_before_any_chunk(refused, noise):
    """--noise-dt is the RK4 integration step (with or without noise): refused as such, by
    the study's own check, not from inside a chunk."""
    err = refused(["montecarlo", "--runs", "3", *noise, "--noise-dt", "1e-12", "--out",
                   "mc.json"], "--noise-dt = 1e-12 s, the integration step", "at least 8e-06 s")
    assert "chunk" not in err


def test_a_too_fine_noise_grid_is_refused_by_the_study():
    from bbtool.loops.rig import Rig
    from bbtool.studies.montecarlo import MonteCarlo

    with pytest.raises(ParameterError, match="the integration step") as e:
        MonteCarlo(Scenario(rig=Rig(noise_dt=1e-12)), runs=2)
    assert e.value.parameter == "noise_dt"


def test_atlas_batch_helpers_follow_the_one_rule_for_numbers():
    from bbtool.studies.atlas import converged_runs

    for kwargs, fragment in (({"t_ends": [True, 4.0]}, "t_ends"),
                             ({"t_ends": ["4.0"]}, "t_ends"),
                             ({"t_ends": [4.0], "t_stop": "5"}, "t_stop"),
                             ({"t_ends": [4.0], "t_stop": 3.0}, "t_stop")):
        with pytest.raises(ParameterError, match=fragment):
            converged_runs(PlantParameters(), [], **kwargs)
    got = converged_runs(PlantParameters(), [], np.array([4, 5], dtype=np.int64), np.float32(6.0))
    assert got.size == 0


def test_a_spread_is_relative_or_not_by_a_bool():
    from bbtool.studies.montecarlo import Spread

    assert Spread("m", 0.1, np.True_).relative is True
    for relative in ("no", 1, None):
        with pytest.raises(ParameterError, match="relative must be True or False"):
            Spread("m", 0.1, relative)


@pytest.mark.parametrize("pole", ["-3", True, math.inf])
def test_the_integral_pole_follows_the_number_rule(pole):
    """A string or a bool is no pole (float() would read "-3" and True as numbers)."""
    from bbtool.design.integral import IntegralFeedback
    from bbtool.paper.planning import NominalTrajectory

    with pytest.raises(ParameterError, match="the integral pole"):
        IntegralFeedback(NominalTrajectory(), integral_pole=pole)
