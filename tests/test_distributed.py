"""The chunked backend (bbtool.studies.distributed) in the base install: no dask needed here."""

import io
import json
import os

import numpy as np
import pytest

import bbtool
from bbtool.base.errors import BBToolError
from bbtool.cli import main
from bbtool.studies.distributed import (
    Checkpoint,
    CheckpointError,
    ChunkError,
    ChunkProgress,
    ChunkStatus,
    DaskExecutor,
    RunOptions,
    Study,
    chunk_ranges,
    config_hash,
    describe,
    iter_study,
    run_study,
)
from bbtool.studies.scenarios import Scenario
from bbtool.studies.sweep import SweepTask, run_sweep


def draws(argument, start, stop):
    """A Monte-Carlo-like chunk function: per-run randomness from (seed, run index)."""
    seed = argument["seed"]
    k = np.arange(start, stop)
    value = np.array([np.random.default_rng([seed, int(i)]).normal() for i in k])
    return {"run": k, "value": value, "positive": value > 0}


def failing_at(argument, start, stop):
    if start <= argument["bad"] < stop:
        raise FloatingPointError("overflow in run")
    return draws(argument, start, stop)


def study(runs=23, seed=5, function=draws, **extra):
    argument = {"seed": seed, **extra}
    return Study("draws", runs, function, argument, {"seed": seed, **extra})


def expected_values(runs, seed):
    return np.array([np.random.default_rng([seed, k]).normal() for k in range(runs)])


def test_chunk_ranges_cover_the_gaps_between_finished_chunks():
    assert chunk_ranges(10, 4) == [(0, 4), (4, 8), (8, 10)]
    assert chunk_ranges(10, 3, done=[(3, 5), (8, 10)]) == [(0, 3), (5, 8)]
    assert chunk_ranges(10, 100, done=[(0, 10)]) == []
    assert chunk_ranges(1, 1) == [(0, 1)]


@pytest.mark.parametrize("chunk_size", [1, 4, 7, 23, 1000])
def test_rows_are_the_same_for_every_chunk_size(chunk_size):
    columns = run_study(study(), RunOptions(chunk_size=chunk_size))
    assert np.array_equal(columns["run"], np.arange(23))
    assert np.array_equal(columns["value"], expected_values(23, 5))
    assert columns["positive"].dtype == bool


def test_iter_study_yields_chunks_in_index_order_with_progress():
    seen = []
    chunks = list(iter_study(study(), RunOptions(chunk_size=5, on_chunk=seen.append)))
    assert [(a, b) for a, b, _ in chunks] == [(0, 5), (5, 10), (10, 15), (15, 20), (20, 23)]
    assert [s.chunks_done for s in seen] == [0, 1, 2, 3, 4, 5]
    assert seen[-1].runs_done == 23 and seen[-1].chunks_total == 5


def test_a_chunk_that_raises_is_reported_with_its_run_indices():
    with pytest.raises(ChunkError, match=r"runs 10\.\.14 failed: FloatingPointError: overflow"):
        run_study(study(function=failing_at, bad=12), RunOptions(chunk_size=5))


def test_checkpoint_resume_gives_the_same_bits(tmp_path):
    directory = tmp_path / "ck"
    whole = run_study(study(), RunOptions(chunk_size=4))
    # stop after three chunks, as a killed run would
    partial = iter_study(study(), RunOptions(chunk_size=4, checkpoint=directory))
    for _ in range(3):
        next(partial)
    partial.close()
    files = sorted(os.listdir(directory))
    assert files[0] == "manifest.json" and len(files) == 4
    manifest = json.loads((directory / "manifest.json").read_text())
    assert manifest["config"] == {"seed": 5} and manifest["runs"] == 23
    assert manifest["config_hash"] == config_hash(
        {"study": "draws", "runs": 23, "config": {"seed": 5}, "bbtool": bbtool.__version__}
    )
    statuses = []
    resumed = run_study(
        study(), RunOptions(chunk_size=6, checkpoint=directory, resume=True,
                            on_chunk=statuses.append)
    )
    for name in whole:
        assert np.array_equal(resumed[name], whole[name])
    assert statuses[0].runs_resumed == 12 and statuses[-1].runs_done == 23
    # a second resume computes nothing and reads everything back
    again = run_study(study(), RunOptions(checkpoint=directory, resume=True))
    assert np.array_equal(again["value"], whole["value"])


def test_checkpoints_refuse_what_they_cannot_continue(tmp_path):
    directory = tmp_path / "ck"
    run_study(study(), RunOptions(checkpoint=directory))
    with pytest.raises(CheckpointError, match="another configuration .differs in seed"):
        run_study(study(seed=6), RunOptions(checkpoint=directory, resume=True))
    with pytest.raises(CheckpointError, match="already holds a checkpoint; pass resume=True"):
        run_study(study(), RunOptions(checkpoint=directory))
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(CheckpointError, match="is a file, not a directory"):
        run_study(study(), RunOptions(checkpoint=afile))
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(CheckpointError, match="not empty and holds no bbtool checkpoint"):
        run_study(study(), RunOptions(checkpoint=other))
    with pytest.raises(CheckpointError, match="resume needs a checkpoint directory"):
        run_study(study(), RunOptions(resume=True))
    assert Checkpoint(tmp_path / "new", study(), resume=False).exists is False
    assert not (tmp_path / "new").exists()  # nothing is written before the study starts


def test_bad_cluster_requests_are_refused_before_anything_starts():
    with pytest.raises(BBToolError, match="integer from 1 to 64"):
        DaskExecutor(workers=0)
    with pytest.raises(BBToolError, match="either a number of workers or a scheduler"):
        DaskExecutor(workers=2, scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(BBToolError, match="HOST:PORT"):
        DaskExecutor(scheduler="localhost")
    with pytest.raises(BBToolError, match="chunk size must be an integer >= 1"):
        run_study(study(), RunOptions(chunk_size=0))


def test_describe_is_exact_json():
    described = describe(Scenario(controller="output", poles=(-2 + 1j, -2 - 1j, -3, -3)))
    assert described["poles"] == [[-2.0, 1.0], [-2.0, -1.0], -3, -3]
    assert described["plant"]["m"] == 0.11
    assert json.loads(json.dumps(described)) == described
    assert describe(0.1 + 0.2) == 0.30000000000000004


def test_progress_line_and_closing_throughput_only_on_a_terminal():
    shown = io.StringIO()
    progress = ChunkProgress("bbtool sweep", stream=shown, enabled=True)
    progress(ChunkStatus(2, 4, 200, 400, 0, 2.0))
    progress(ChunkStatus(4, 4, 400, 400, 0, 4.0))
    progress.close()
    text = shown.getvalue()
    assert "chunk 2/4, 200/400 runs, 100 runs/s, ETA 2 s" in text
    assert text.endswith("bbtool sweep: 400 runs in 4.0 s, 100.0 runs/s\n")
    quiet = io.StringIO()  # not a terminal
    progress = ChunkProgress("bbtool sweep", stream=quiet)
    progress(ChunkStatus(4, 4, 400, 400, 100, 3.0))
    progress.close()
    assert quiet.getvalue() == ""


# -- the sweep on the backend ----------------------------------------------------------------
SMALL = Scenario(controller="state", t_end=6.0)
R0, THETA0 = [-0.3, 0.0, 0.45], [-0.9, 0.2]


def test_sweep_rows_do_not_depend_on_the_chunking():
    whole = run_sweep(SMALL, R0, THETA0, options=RunOptions(chunk_size=6))
    assert set(whole.outcome.tolist()) >= {0, 2}  # diverged and converged runs both
    for size in (1, 4):
        other = run_sweep(SMALL, R0, THETA0, options=RunOptions(chunk_size=size))
        for name in ("outcome", "diverged_at", "t_stop", "r_error", "theta_error"):
            assert np.array_equal(getattr(other, name), getattr(whole, name), equal_nan=True)
    task = SweepTask(SMALL, tuple(R0), tuple(THETA0))
    assert task.study().runs == 6 and task.study().config["theta0"] == THETA0


def _sweep_cli(tmp_path, *extra):
    argv = ["sweep", "--t-end", "6", "--r0", "-0.3", "0.45", "3", "--theta0", "-0.9", "0.2", "2"]
    return main(argv + list(extra))


def test_cli_checkpoint_and_resume_write_identical_outputs(tmp_path, capsys):
    plain, ck = tmp_path / "plain.csv", tmp_path / "ck.csv"
    assert _sweep_cli(tmp_path, "--out", str(plain), "--json") == 0
    plain_json = capsys.readouterr().out
    directory = tmp_path / "ck"
    args = ["--chunk-size", "4", "--checkpoint", str(directory), "--json"]
    assert _sweep_cli(tmp_path, "--out", str(ck), *args) == 0
    first = capsys.readouterr()
    assert first.out == plain_json and first.err == ""
    assert ck.read_bytes() == plain.read_bytes()
    os.remove(directory / "runs-000000000004-000000000006.npz")  # as if killed before it
    assert _sweep_cli(tmp_path, "--out", str(ck), *args, "--resume") == 0
    assert capsys.readouterr().out == plain_json
    assert ck.read_bytes() == plain.read_bytes()


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--workers", "0"], "argument --workers: must be an integer >= 1, got '0'"),
        (["--chunk-size", "0"], "argument --chunk-size: must be an integer >= 1"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not allowed with argument"),
        (["--scheduler", "nowhere"], "scheduler address must be HOST:PORT"),
        (["--resume"], "--resume needs --checkpoint DIR"),
        (["--checkpoint", "afile"], "checkpoint afile is a file, not a directory"),
        (["--checkpoint", "ck"], "ck already holds a checkpoint; pass --resume"),
        (["--checkpoint", "ck", "--t-end", "7", "--resume"], "another configuration"),
    ],
)
def test_cli_backend_errors_exit_2_with_one_line_and_write_nothing(
    tmp_path, monkeypatch, capsys, extra, message
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("a file\n")
    (tmp_path / "ck").mkdir()
    (tmp_path / "ck" / "manifest.json").write_text(
        json.dumps(
            {
                "format": "bbtool-checkpoint-1",
                "study": "sweep",
                "config": {},
                "bbtool_version": bbtool.__version__,
            }
        )
    )
    before = sorted(p.name for p in tmp_path.rglob("*"))
    code = main(["sweep", "--r0", "0", "0", "1", "--theta0", "0", "0", "1", "--out", "o.csv"]
                + extra)  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("bbtool: error: ") and message in err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_a_checkpoint_of_another_bbtool_version_is_refused(tmp_path, monkeypatch):
    """Another version may integrate differently: its chunks must not be mixed in."""
    directory = tmp_path / "ck"
    run_study(study(), RunOptions(checkpoint=directory))
    manifest = json.loads((directory / "manifest.json").read_text())
    assert manifest["bbtool_version"] == bbtool.__version__
    monkeypatch.setattr(bbtool, "__version__", "0.0.1")
    assert study().hash != json.loads((directory / "manifest.json").read_text())["config_hash"]
    with pytest.raises(CheckpointError, match=r"written by bbtool .*, this is bbtool 0\.0\.1"):
        run_study(study(), RunOptions(checkpoint=directory, resume=True))
