"""``bbtool compare`` runs its studies as sweep, atlas and montecarlo do: --workers,
--checkpoint, --resume (one RunOptions), and the same rows whichever way."""

import os

import pytest

from bbtool.cli import main

#: A small comparison: two designs, the sweeps only, a short horizon.
SMALL = ["compare", "--designs", "paper", "ltv", "--no-mismatch", "--samples", "41",
         "--t-end", "6", "--quiet"]


def run(capsys, *argv):
    code = main([*SMALL, *argv])
    return code, capsys.readouterr().err


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    path = tmp_path_factory.mktemp("serial") / "rows.csv"
    assert main([*SMALL, "--out", str(path)]) == 0
    return path.read_bytes()


def test_the_rows_are_those_of_the_serial_run_on_two_workers(serial, tmp_path, capsys):
    pytest.importorskip("distributed", reason="needs the 'distributed' extra")
    out = tmp_path / "rows.csv"
    code, err = run(capsys, "--workers", "2", "--out", str(out))
    assert (code, err) == (0, "")
    assert out.read_bytes() == serial


def test_a_resumed_checkpoint_gives_the_same_file(serial, tmp_path, capsys):
    checkpoint, first, again = tmp_path / "chunks", tmp_path / "a.csv", tmp_path / "b.csv"
    assert run(capsys, "--checkpoint", str(checkpoint), "--chunk-size", "100",
               "--out", str(first)) == (0, "")
    # one checkpoint per study of the comparison, each with its finished chunks
    assert sorted(os.listdir(checkpoint)) == ["sweep-ltv", "sweep-paper"]
    chunks = [n for n in os.listdir(checkpoint / "sweep-paper") if n.endswith(".npz")]
    assert len(chunks) > 1
    assert run(capsys, "--checkpoint", str(checkpoint), "--chunk-size", "100", "--resume",
               "--out", str(again)) == (0, "")
    assert first.read_bytes() == again.read_bytes() == serial


def test_a_checkpoint_of_another_comparison_is_refused(tmp_path, capsys):
    checkpoint = tmp_path / "chunks"
    assert run(capsys, "--checkpoint", str(checkpoint), "--designs", "paper")[0] == 0
    code, err = run(capsys, "--checkpoint", str(checkpoint), "--designs", "paper", "--resume",
                    "--r-final", "0.4")
    assert code == 2 and err.startswith("bbtool: error: ") and err.count("\n") == 1


def test_resume_needs_a_checkpoint(capsys):
    code, err = run(capsys, "--resume")
    assert (code, err) == (2, "bbtool: error: --resume needs --checkpoint DIR (the checkpoint "
                              "to continue)\n")


def test_an_output_inside_the_checkpoint_is_refused(tmp_path, capsys):
    checkpoint = tmp_path / "chunks"
    checkpoint.mkdir()
    code, err = run(capsys, "--checkpoint", str(checkpoint), "--out",
                    str(checkpoint / "rows.csv"))
    assert code == 2 and "inside the --checkpoint directory" in err and err.count("\n") == 1
    assert os.listdir(checkpoint) == []
