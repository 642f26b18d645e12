"""bbtool.studies.distributed on a real dask LocalCluster (2 worker processes, 127.0.0.1).

Skipped when dask.distributed is not installed (the base install does not need it).
"""

import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("distributed", reason="needs the 'distributed' extra")

#: one worker starts the one cluster for all the tests (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group("dask")

from bbtool.cli import main  # noqa: E402
from bbtool.studies.distributed import DaskExecutor, RunOptions, Study, run_study  # noqa: E402
from bbtool.studies.scenarios import Scenario  # noqa: E402
from bbtool.studies.sweep import run_sweep  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GRID = ["--t-end", "6", "--r0", "-0.3", "0.45", "6", "--theta0", "-0.9", "0.2", "6"]


def slow_draws(argument, start, stop):
    """Per-run randomness from (seed, index); logs each execution; slow enough to kill."""
    with open(argument["log"], "a") as log:
        log.write(f"{start} {os.getpid()}\n")
    time.sleep(argument["sleep"])
    k = np.arange(start, stop)
    return {"run": k, "value": np.array([np.random.default_rng([7, int(i)]).normal() for i in k])}


def draws_study(tmp_path, runs=30, sleep=0.0):
    argument = {"log": str(tmp_path / "executions.log"), "sleep": sleep}
    return Study("draws", runs, slow_draws, argument, {"seed": 7})


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address="127.0.0.1:0", silence_logs=40,
    ) as local, Client(local) as client:  # fmt: skip
        yield local, client


def _env():
    return {**os.environ, "PYTHONPATH": ROOT, "MPLBACKEND": "Agg"}


def test_scheduler_address_gives_the_serial_rows(cluster, tmp_path):
    local, _ = cluster
    serial = run_study(draws_study(tmp_path), RunOptions(chunk_size=30))
    executor = DaskExecutor(scheduler=local.scheduler_address)
    on_cluster = run_study(draws_study(tmp_path), RunOptions(chunk_size=4, executor=executor))
    for name in serial:
        assert np.array_equal(on_cluster[name], serial[name])
    sc = Scenario(controller="state", t_end=6.0)
    one = run_sweep(sc, [-0.3, 0.0, 0.45], [-0.9, 0.2], options=RunOptions(chunk_size=6))
    executor = DaskExecutor(scheduler=local.scheduler_address)
    on_scheduler = RunOptions(chunk_size=1, executor=executor)
    two = run_sweep(sc, [-0.3, 0.0, 0.45], [-0.9, 0.2], options=on_scheduler)
    for name in ("outcome", "diverged_at", "t_stop", "r_error", "theta_error"):
        assert np.array_equal(getattr(one, name), getattr(two, name), equal_nan=True)


def test_cli_outputs_are_byte_identical_serial_scheduler_workers_and_after_a_kill(
    cluster, tmp_path, capsys
):
    local, _ = cluster
    serial_csv, scheduler_csv = tmp_path / "serial.csv", tmp_path / "scheduler.csv"
    assert main(["sweep", *GRID, "--out", str(serial_csv), "--json"]) == 0
    serial_json = capsys.readouterr().out
    args = ["sweep", *GRID, "--out", str(scheduler_csv), "--json", "--chunk-size", "5"]
    assert main(args + ["--scheduler", local.scheduler_address]) == 0
    assert capsys.readouterr().out == serial_json
    assert scheduler_csv.read_bytes() == serial_csv.read_bytes()

    # on the 2-worker cluster with a checkpoint, terminated (SIGTERM) once some chunks are
    # written ...
    directory, out = tmp_path / "ck", tmp_path / "resumed.csv"
    command = [sys.executable, "-m", "bbtool", "sweep", *GRID, "--out", str(out), "--json",
               "--chunk-size", "2", "--checkpoint", str(directory)]  # fmt: skip
    process = subprocess.Popen(
        command + ["--scheduler", local.scheduler_address], env=_env(), cwd=tmp_path,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and process.poll() is None:
        if directory.is_dir() and any(n.endswith(".npz") for n in os.listdir(directory)):
            break
        time.sleep(0.02)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 143, err
    written = [n for n in os.listdir(directory) if n.endswith(".npz")]
    assert 1 <= len(written) < 18 and not out.exists()
    # ... and resumed with --workers 1: the same bytes as the serial run
    assert main(command[3:] + ["--resume", "--workers", "1"]) == 0
    resumed = capsys.readouterr()
    assert resumed.out == serial_json and resumed.err == ""
    assert out.read_bytes() == serial_csv.read_bytes()


def test_unreachable_scheduler_is_a_quick_one_line_error(tmp_path, capsys):
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    begin = time.monotonic()
    code = main(["sweep", *GRID, "--out", str(tmp_path / "o.csv"),
                 "--scheduler", f"127.0.0.1:{port}"])  # fmt: skip
    elapsed = time.monotonic() - begin
    err = capsys.readouterr().err
    assert code == 2 and elapsed < 15
    assert err.count("\n") == 1
    assert f"cannot reach the dask scheduler at tcp://127.0.0.1:{port}" in err
    assert not (tmp_path / "o.csv").exists()


def test_a_killed_worker_costs_only_its_chunks(cluster, tmp_path):
    local, client = cluster
    study = draws_study(tmp_path, runs=24, sleep=0.25)
    serial = run_study(draws_study(tmp_path, runs=24), RunOptions(chunk_size=24))
    (tmp_path / "executions.log").unlink()
    pids = client.run(os.getpid)
    victim = sorted(pids.values())[0]
    killed = []

    def kill_one_worker(status):
        if status.chunks_done >= 1 and not killed:
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    columns = run_study(study, RunOptions(
        chunk_size=2, executor=DaskExecutor(scheduler=local.scheduler_address),
        on_chunk=kill_one_worker,
    ))  # fmt: skip
    assert killed
    for name in serial:
        assert np.array_equal(columns[name], serial[name])
    executions = (tmp_path / "executions.log").read_text().split("\n")[:-1]
    starts = [int(line.split()[0]) for line in executions]
    assert sorted(set(starts)) == list(range(0, 24, 2))
    assert len(starts) - 12 <= 6  # only the chunks the dead worker held are run again


@pytest.mark.parametrize("sample_time", [None, 0.02])
def test_montecarlo_rows_are_the_same_on_the_cluster_and_after_a_resume(
    cluster, tmp_path, sample_time
):
    """A Monte Carlo study (noise, mismatch; continuous or sampled-data control) on the
    scheduler, in other chunks, and resumed from a partial checkpoint gives the serial rows
    bit for bit."""
    from bbtool.loops.rig import Rig
    from bbtool.studies.montecarlo import MonteCarlo, parse_spread, run_montecarlo

    local, _ = cluster
    scenario = Scenario(samples=81, t_end=4.0, rig=Rig(noise_std=1e-4, noise_dt=0.01))
    spreads = (parse_spread("m=5%"), parse_spread("J=5%"))

    def study(chunk):
        return MonteCarlo(scenario, runs=6, spreads=spreads, seed=11, chunk_size=chunk,
                          sample_time=sample_time)

    serial = run_montecarlo(study(6)).columns
    on_cluster = run_montecarlo(
        study(2), RunOptions(executor=DaskExecutor(scheduler=local.scheduler_address))).columns
    checkpoint = tmp_path / "ck"
    with pytest.raises(RuntimeError):  # stop after the first chunk of a checkpointed run
        run_montecarlo(study(4), RunOptions(checkpoint=str(checkpoint), on_chunk=_stop_after_one()))
    resumed = run_montecarlo(study(3), RunOptions(checkpoint=str(checkpoint), resume=True)).columns
    for other in (on_cluster, resumed):
        assert set(other) == set(serial)
        for name in serial:
            np.testing.assert_array_equal(other[name], serial[name], err_msg=name)


def _stop_after_one():
    def stop(status):
        raise RuntimeError("interrupted")

    return stop
