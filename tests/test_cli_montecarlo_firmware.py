"""``bbtool montecarlo`` of the rig's firmware with a noisy beam angle: the study's inputs
carry the angle's noise (it failed in its chunk when they did not), and that noise acts."""

import csv
import io

from bbtool.cli import main

FIRMWARE = ["montecarlo", "--runs", "2", "--controller", "output", "--sample-time", "0.02",
            "--measure", "r", "theta", "--t-end", "4", "--samples", "41", "--quiet"]


def rows(tmp_path, capsys, angle_noise: str) -> list[dict]:
    out = tmp_path / f"runs-{angle_noise}.csv"
    code = main([*FIRMWARE, "--angle-noise-std", angle_noise, "--out", str(out)])
    err = capsys.readouterr().err
    assert code in (0, 1) and err == ""  # 2 would be bad input or a failing chunk
    return list(csv.DictReader(io.StringIO(out.read_text())))


def test_a_noisy_angle_is_simulated_and_acts(tmp_path, capsys):
    quiet, noisy = rows(tmp_path, capsys, "0"), rows(tmp_path, capsys, "0.01")
    assert len(quiet) == len(noisy) == 2
    final = [key for key in quiet[0] if "final" in key or "error" in key]
    assert final and any(quiet[0][k] != noisy[0][k] for k in final)
