"""Fuzzing the command line: random argument vectors never end in a traceback.

For every subcommand of ``bbtool`` a seeded generator builds a few hundred argument
vectors from the subcommand's own argparse actions (so options added later are fuzzed
too): valid values, values just outside their range, extreme numbers (1e308, 5e-324,
1e400), NaN and infinities, words where numbers belong, missing values, too many or too
few values, unknown and abbreviated options, bad and good config files and output
paths.  Each vector runs in-process through :func:`bbtool.cli.main` and must

* return an exit status (no exception escapes, not even SystemExit);
* exit 0, or 2 with exactly one line ``bbtool: error: <message>`` on stderr and nothing
  on stdout, or -- for ``simulate`` and ``reproduce`` only -- 1 with one line per closed
  loop that diverged or did not converge;
* leave no temporary file behind, never change a file when it fails, and replace a file
  only by a complete one when it succeeds.

The vectors are cheap by construction (small ``--samples``, small grids, short horizons,
slow maneuvers for the closed loops); valid runs of ``reproduce`` are rare because each
one draws seven figures; drawing and animating closed loops mostly gets a bad path.  The
exact planner of eq. (4) takes seconds per solution: ``plan`` runs it for real once, then
(like ``reproduce``) gets a stand-in that refuses what it refuses and returns the angle
of eq. (6).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import random
import sys
import types
import warnings

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bbtool.cli import build_parser, main  # noqa: E402
from bbtool.paper.planning import NominalTrajectory  # noqa: E402

#: The seed of the generator (one stream per subcommand) and the vectors per subcommand.
SEED = 20240613
VECTORS = {
    "plan": 250,
    "rank": 200,
    "gains": 220,
    "simulate": 200,
    "reproduce": 200,
    "sweep": 200,
    "atlas": 80,
    "montecarlo": 160,
    "compare": 120,
}
#: The subcommands fuzzed here (export is left out: each of its runs compiles nothing but
#: costs seconds of planning and checking).
SUBCOMMANDS = tuple(VECTORS)
#: Exit status 1 ("ran, but a closed loop did not converge"), and status 2 for a loop that
#: diverged (with its outputs written), are valid here.
MAY_NOT_CONVERGE = {"simulate", "reproduce"}

PLANT_RANGES = {
    "m": (0.05, 0.5),
    "R": (0.005, 0.05),
    "J": (1e-3, 0.1),
    "JB": (1e-6, 1e-4),
    "g": (5.0, 15.0),
    "beam_length": (1.0, 3.0),
}
EXTREME_NUMBERS = [
    "0",
    "-0",
    "-1",
    "-1e-3",
    "1e308",
    "-1e308",
    "1e-308",
    "5e-324",
    "1e400",
    "-1e400",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "+inf",
    "1e154",
    "1e-160",
]
WRONG_TYPES = [
    "abc",
    "",
    " ",
    "0x10",
    "1_000",
    "1e",
    ".",
    "-",
    "1,5",
    "0.1.2",
    "\u22121",  # a unicode minus sign
    "\u0663",  # an Arabic-Indic digit 3 (float() accepts it)
    "-2+1j",
    "None",
    "true",
    "[1]",
]
POLE_TOKENS = [
    "-2",
    "-1",
    "-3.5",
    "-0.5",
    "-6",
    "0",
    "1",
    "-0",
    "1e-300",
    "-1e-300",
    "-1e300",
    "-1e80",
    "nan",
    "-inf",
    "1e400",
    "j",
    "-2j",
    "-1+1j",
    "-1-1j",
    "-1+ 1j",
    "(-1+1j)",
    "1+1j",
    "x",
    "",
]
REPRODUCE_DEFECTS = [
    ["--bogus"],
    ["--samples", "1"],
    ["--m", "0"],
    ["--t-f", "0"],
    ["--samples"],
    ["--poles", "0", "-1", "-1", "-1"],
    ["--config", "unknown_key.toml"],
    ["--out", "afile"],
    ["--t-end", "nan"],
]
FLAG_NOISE = ["--bogus", "--samp", "-x", "--M", "--t_end", "--", "extra", "-h", "--help"]


# -- files the vectors may refer to ----------------------------------------------------------
CONFIGS = {
    "good.toml": "[plant]\nm = 0.12\n[maneuver]\nr_init = 0.7\nt_end = 7.5\n",
    "fast.toml": "[maneuver]\nt_i = 0.5\nt_f = 3.0\nt_end = 4.0\n",
    "malformed.toml": "[plant\nm = 0.1\n",
    "unknown_table.toml": "[beam]\nL = 0.5\n",
    "unknown_key.toml": "[plant]\nmass = 0.1\n",
    "wrong_type.toml": '[maneuver]\nt_f = "late"\n',
    "zero.toml": "[plant]\nR = 0.0\n",
    "nan.toml": "[plant]\ng = nan\n",
    "binary.toml": "\x00\x01\x02",
    "huge_int.toml": "[maneuver]\nt_f = 1" + "0" * 400 + "\n",  # beyond a double
    "digits.toml": "[plant]\nm = 1" + "0" * 5000 + "\n",  # beyond int() of a string
    "oversize.toml": "# " + "x" * (1 << 20) + "\n",  # above the 1 MiB cap
}
EXISTING = {"existing.csv": b"t,x\n0.0,1.0\n", "existing.png": b"old picture"}
#: Reference files of --reference samples: smooth samples over [0, 20] s, rough ones, junk.
REFERENCE_FILES = {
    "ref.csv": "t,r\n" + "".join(
        f"{0.05 * k!r},{0.5 + 0.05 * math.sin(0.05 * k)!r}\n" for k in range(401)
    ),
    "rough.csv": "t,r\n" + "".join(f"{0.05 * k!r},{0.5 + 0.1 * (k % 2)!r}\n" for k in range(401)),
    "junk.csv": "t,r\n0,abc\n",
}
#: Outputs that must never be written: links (to a file, to nothing), a read-only file,
#: the configuration file itself; and a name too long for the file system.
HOSTILE_OUTPUTS = ["link.csv", "dangling.csv", "readonly.csv", "good.toml", "y" * 256]
#: A legal name of 251 characters (with its extension), whose temporary name must fit too.
LONG_NAME = "x" * 247


def _setup_directory(directory) -> None:
    for name, text in CONFIGS.items():
        (directory / name).write_text(text, encoding="utf-8")
    for name, data in EXISTING.items():
        (directory / name).write_bytes(data)
    for name, text in REFERENCE_FILES.items():
        (directory / name).write_text(text, encoding="utf-8")
    (directory / "adir").mkdir()
    (directory / "adir.toml").mkdir()
    (directory / "afile").write_text("just a file\n")
    if hasattr(os, "symlink"):
        os.symlink("existing.csv", directory / "link.csv")
        os.symlink("nodir/x.csv", directory / "dangling.csv")
    (directory / "readonly.csv").write_bytes(b"t,x\n0.0,2.0\n")
    os.chmod(directory / "readonly.csv", 0o444)


def _snapshot(directory) -> dict[str, str]:
    out = {}
    for root, _, files in os.walk(directory):
        for name in files:
            path = os.path.join(root, name)
            if os.path.islink(path):  # never followed: a link must stay what it is
                out[os.path.relpath(path, directory)] = f"-> {os.readlink(path)}"
                continue
            with open(path, "rb") as handle:
                out[os.path.relpath(path, directory)] = hashlib.sha1(handle.read()).hexdigest()
    return out


def stand_in_for_the_exact_planner(monkeypatch, real_calls: int) -> None:
    """After ``real_calls`` real solutions of eq. (4) (seconds each), a cheap stand-in.

    The stand-in refuses what the real planner refuses up front (r* through 0, an
    infeasible arcsin) and returns the approximate angle of eq. (6): the command line
    around it is what the fuzzing exercises.
    """
    import bbtool.paper.exact as exact

    real = exact.solve_exact_angle
    budget = [real_calls]

    def solve(plant, maneuver, t, **kwargs):
        if budget[0] > 0:
            budget[0] -= 1
            return real(plant, maneuver, t, **kwargs)
        exact._check_maneuver(plant, maneuver)
        times = np.atleast_1d(np.asarray(t, dtype=float))
        state = NominalTrajectory(plant, maneuver).state(times)
        return types.SimpleNamespace(t=times, theta=state[2], theta_dot=state[3])

    monkeypatch.setattr(exact, "solve_exact_angle", solve)
    monkeypatch.setattr(exact, "exact_angle", lambda p, m, t, **kw: solve(p, m, t, **kw).theta)


# -- the generator ---------------------------------------------------------------------------
def _number(rng: random.Random, low: float, high: float) -> str:
    value = rng.uniform(low, high)
    return rng.choice([repr(value), f"{value:.3g}", f"{value:.2e}"])


def _bad_number(rng: random.Random) -> str:
    return rng.choice(EXTREME_NUMBERS + WRONG_TYPES)


def _maneuver_values(rng: random.Random, cheap: bool) -> dict[str, str]:
    """A mostly coherent maneuver: t_i < t_f < t_end, r_init and r_final of one sign."""
    sign = rng.choice([1.0, 1.0, 1.0, -1.0])
    r_init = rng.uniform(0.05, 1.0)
    if cheap:  # slow enough that even the LTV designs stay well-conditioned (not stiff)
        t_i, duration, settle = rng.uniform(0.0, 0.5), rng.uniform(2.5, 4.0), rng.uniform(0.5, 2)
        r_final = min(max(r_init + rng.uniform(-0.5, 0.5), 0.05), 1.0)
    else:
        t_i, duration, settle = rng.uniform(0.0, 3.0), rng.uniform(0.6, 6.0), rng.uniform(0, 4)
        r_final = rng.uniform(0.05, 1.0)
    t_f = t_i + duration
    t_end = t_f + settle
    return {
        "r_init": repr(sign * r_init),
        "r_final": repr(sign * r_final),
        "t_i": repr(t_i),
        "t_f": repr(t_f),
        "t_end": repr(t_end),
    }


def _path_value(rng: random.Random, action: argparse.Action, heavy: bool) -> str:
    metavar = str(action.metavar or "")
    if heavy and action.dest in ("plot", "animate") and rng.random() < 0.85:
        # drawing a loop (or animating it) costs a second or more: mostly bad paths
        return rng.choice(["nodir/f.png", "adir", "afile/f.gif", "", "f.xyz", "adir/"])
    if metavar == "DIR":
        return rng.choice(["outdir", "outdir/sub", "adir", "afile", "afile/sub", "", "adir/"])
    extension = os.path.splitext(metavar)[1] or ".csv"
    good = f"out{extension}"
    if rng.random() < 0.12:
        return rng.choice([*HOSTILE_OUTPUTS, f"{LONG_NAME}{extension}", "/dev/full"])
    return rng.choice(
        [
            good,
            good,
            good,
            f"existing{extension}",
            f"nodir/{good}",
            "adir",
            f"afile/{good}",
            "",
            "adir/",
            f"out{rng.choice(['.xyz', '.txt', '.gif', '.png', '.csv', ''])}",
        ]
    )


def _values(rng: random.Random, action: argparse.Action, context: dict) -> list[str] | None:
    """Values for one option, or None to leave the option out entirely."""
    dest = action.dest
    if action.nargs == 0:
        return []
    bad = rng.random() < context["bad"]
    if dest in PLANT_RANGES:
        if not bad:
            return [_number(rng, *PLANT_RANGES[dest])]
        return [_bad_number(rng)]
    if dest in context["maneuver"]:
        if not bad:
            return [context["maneuver"][dest]]
        return [_bad_number(rng)]
    if dest == "samples":
        if not bad:
            return [rng.choice(["2", "3", "5", "11", "17", "33"])]
        return [rng.choice(["1", "0", "-3", "2.5", "1e3", "many", "", "1000001", "99999999999"])]
    if dest in ("poles", "observer_poles"):
        if not bad or rng.random() < 0.3:  # valid: reals and conjugate pairs, moderate size
            poles: list[str] = []
            while len(poles) < 4:
                if len(poles) <= 2 and rng.random() < 0.3:
                    re_, im_ = -rng.uniform(0.5, 6.0), rng.uniform(0.1, 3.0)
                    poles += [f"{re_:.3g}+{im_:.3g}j", f"{re_:.3g}-{im_:.3g}j"]
                else:
                    poles.append(f"{-rng.uniform(0.5, 8.0):.3g}")
            return poles
        if rng.random() < 0.15:  # one pole too fast for the explicit solver
            return [rng.choice(["-1e6", "-2e4", "-1e300", "-3e4+1j"]), "-2", "-2", "-2"]
        return [rng.choice(POLE_TOKENS) for _ in range(rng.choice([0, 1, 3, 4, 4, 4, 5, 6]))]
    if dest in ("x0", "xhat0", "dx0", "dxhat0"):
        count = action.nargs if isinstance(action.nargs, int) else 4
        if not bad or rng.random() < 0.3:
            r = 0.0 if dest.startswith("d") else float(context["maneuver"].get("r_init", "0.8"))
            base = [r + rng.uniform(-0.05, 0.05), 0.0, rng.uniform(-0.05, 0.05), 0.0]
            return [repr(v) for v in base[:count]]
        values = [_number(rng, -1.0, 1.0) for _ in range(count)]
        values[rng.randrange(count)] = rng.choice(
            ["1.6", "-3.2", "1.5707963267948966", "1e200", "-1e7"]
            + EXTREME_NUMBERS
            + WRONG_TYPES
        )
        return values[: rng.choice([count, count, count - 1, count + 1, 0])]
    if dest in ("r0", "theta0"):  # sweep grids MIN MAX N
        if not bad:
            n = rng.choice([1, 2, 2, 3])
            low = -rng.uniform(0.0, 0.1)
            high = low if n == 1 else rng.uniform(0.0, 0.1)
            return [repr(low), repr(high), str(n)]
        values = [repr(-0.05), repr(0.05), "2"]
        values[rng.randrange(3)] = rng.choice(
            ["0", "-1", "2.5", "1000000", "1e9", "100000000"]
            + EXTREME_NUMBERS
            + WRONG_TYPES
        )
        return values[: rng.choice([3, 3, 3, 2, 4])]
    if dest in ("r_final_grid", "duration"):  # atlas grids MIN MAX N, kept cheap
        if not bad:
            if dest == "duration":  # mostly too short to be feasible: no simulation
                return rng.choice([["0.1", "0.3", "2"], ["0.2", "0.2", "1"], ["0.05", "0.4", "3"]])
            r = float(context["maneuver"].get("r_init", "0.8"))
            r_final = r - 0.5 if r > 0.55 else r + 0.5
            return [repr(r_final), repr(r_final), "1"]
        values = ["0.2", "0.4", "2"]
        values[rng.randrange(3)] = rng.choice(
            ["0", "-1", "2.5", "201", "1e9"] + EXTREME_NUMBERS + WRONG_TYPES
        )
        return values[: rng.choice([3, 3, 3, 2, 4])]
    if dest == "runs":  # montecarlo
        if not bad:
            return [rng.choice(["1", "2", "3"])]
        return [rng.choice(["0", "-1", "2.5", "abc", "", "1000001", "1e3"])]
    if dest == "vary":  # montecarlo spreads KEY=SPREAD
        if not bad:
            keys = rng.sample(["m", "R", "J", "JB", "g"], k=rng.randint(1, 3))
            return [f"{k}={rng.choice(['1%', '5%', '10%', '0'])}" for k in keys]
        return [rng.choice(["mass=1%", "m=200%", "m", "m=-1%", "", "m=1e400", "J=0.5", "m=x"])]
    if dest == "estimation_error":
        if not bad:
            return [repr(rng.uniform(-0.05, 0.05)), repr(rng.uniform(-0.05, 0.05))]
        return [_bad_number(rng), rng.choice(["0.01", ""])][: rng.choice([2, 2, 1])]
    if dest == "reference" and not bad:  # mostly the default: the others need more options
        names = ["rest", "rest", "rest", "waypoints", "harmonic", "samples", "min-time"]
        return [rng.choice(names)]

    if dest in FIRMWARE_VALUES:  # the sampled-data firmware (bbtool.design.rig_observer)
        good, wrong = FIRMWARE_VALUES[dest]
        return [rng.choice(good)] if not bad else [rng.choice(wrong)]
    if dest == "measure":
        if not bad:
            return rng.choice([["r"], ["r", "theta"], ["r", "theta"]])
        return rng.choice([["theta"], ["theta", "r"], ["r", "r"], [], ["angle"]])
    if dest == "workers":  # starting a cluster takes seconds: refused values only here
        return [rng.choice(["0", "-1", "abc", "1.5", "", "2x"])]
    if dest == "scheduler":  # malformed addresses; a reachable one is tested elsewhere
        return [rng.choice(["", "nowhere", "tcp://", "http://127.0.0.1:8786", "h:0", "h:99999"])]
    if dest == "chunk_size":
        if not bad:
            return [rng.choice(["1", "2", "5", "256"])]
        return [rng.choice(["0", "-3", "2.5", "abc", ""])]
    if dest == "checkpoint":
        return [rng.choice(["ck", "ck", "adir", "afile", "afile/sub", "", "nodir/ck"])]
    if action.choices:
        choices = [str(c) for c in action.choices]
        if not bad:
            return [rng.choice(choices)]
        return [rng.choice(["", "bogus", choices[0].upper(), choices[0][:2]])]
    if dest == "waypoints":  # T R pairs: mostly valid, slow moves
        if not bad:
            pairs = rng.choice([2, 2, 3])
            times = np.cumsum([rng.uniform(0.0, 1.0)] + [rng.uniform(2.5, 4.0)] * (pairs - 1))
            return [v for t in times for v in (repr(float(t)), repr(rng.uniform(0.2, 0.9)))]
        return [rng.choice(["1", "0.5", "abc", "nan", "-1"]) for _ in range(rng.choice([1, 3, 4]))]
    if dest in ("amplitude", "period", "theta_max", "theta_dot_max", "tau_max"):
        good = {"amplitude": (-0.1, 0.1), "period": (2.0, 6.0), "theta_max": (0.05, 0.3),
                "theta_dot_max": (0.2, 2.0), "tau_max": (1.2, 3.0)}[dest]
        return [_number(rng, *good)] if not bad else [_bad_number(rng)]
    if dest == "smoothness":
        return [rng.choice(["4", "5", "8"])] if not bad else [rng.choice(["0", "-1", "2.5", "x"])]
    if dest == "reference_file":
        if not bad:
            return ["ref.csv"]
        return [rng.choice(["rough.csv", "junk.csv", "missing.csv", "adir", ""])]
    if dest == "config":
        if not bad:
            return [rng.choice(["good.toml", "fast.toml"])]
        return [rng.choice(list(CONFIGS) + ["missing.toml", "adir.toml", "", "/dev/zero"])]
    if dest in ("out", "plot", "animate"):
        return [_path_value(rng, action, context["bad"] < 0.1)]
    # An option this generator has no model of (added after it was written).
    count = action.nargs if isinstance(action.nargs, int) else rng.choice([1, 1, 2, 3])
    return [
        rng.choice(["1", "-2", "0.5", "abc", "", "nan", "1e400", "m", "t_f", "0:1:5"])
        for _ in range(count)
    ]


#: Values of the firmware options: (valid, refused).
FIRMWARE_VALUES = {
    "delay": (["0", "1", "2"], ["-1", "1.5", "x", "", "1001"]),
    "angle_resolution": (["0", "0.0015339808", "0.01"], ["-0.1", "nan", "inf", "x"]),
    "angle_noise_std": (["0", "1e-3"], ["-1e-3", "nan", "x"]),
    "tau_resolution": (["0", "0.001", "0.01"], ["-0.1", "inf", "x"]),
    "disturbance_pole": (["-3", "-1.5", "-6"], ["0", "1", "nan", "-1e6", "x"]),
    "kalman_wd": (["1", "0.3"], ["0", "-1", "nan", "x"]),
}

#: Options of the sampled-data controller only: a valid vector with one of them needs
#: --sample-time (added by :func:`_cheap`).
FIRMWARE_FLAGS = ("--measure", "--disturbance-observer", "--disturbance-pole", "--kalman-wd",
                  "--delay", "--angle-resolution", "--angle-noise-std", "--tau-resolution")


def _usage_options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if a.option_strings and a.dest != "help"]


def _cheap(subcommand: str, argv: list[str], flags: set[str]) -> list[str]:
    """Keep a valid run cheap: few samples, small grids, unless the vector chose them."""
    if "--samples" in flags and "--samples" not in argv:
        argv += ["--samples", "9" if subcommand != "reproduce" else "5"]
    for flag in ("--r0", "--theta0"):
        if flag in flags and flag not in argv:
            argv += [flag, "-0.02", "0.02", "2"]
    if subcommand == "atlas":  # a default 10 x 10 atlas takes minutes
        if "--duration" not in argv:
            argv += ["--duration", "0.2", "0.3", "2"]
        if "--r-final" not in argv:
            argv += ["--r-final", "0.1", "0.2", "2"]
    if subcommand == "montecarlo":  # few runs, a coarse noise grid
        for flag, value in (("--runs", "2"), ("--noise-dt", "0.05")):
            if not any(a.split("=")[0] == flag for a in argv):
                argv += [flag, value]
    if "--sample-time" in flags and not any(a.split("=")[0] == "--sample-time" for a in argv) and (
        any(a.split("=")[0] in FIRMWARE_FLAGS for a in argv)
    ):
        argv += ["--sample-time", "0.05"]  # the firmware options are those of a sampled loop
    if subcommand == "compare" and "--no-sweep" not in argv:
        argv.append("--no-sweep")  # three sweeps of the default grids per run otherwise
    if subcommand == "compare" and "--no-mismatch" not in argv:
        argv.append("--no-mismatch")  # and three Monte Carlo studies of 100 runs
    return argv


def _config_as_output(argv: list[str]) -> list[str]:
    """An output named good.toml must be the --config file too (and so be refused)."""
    outputs = {
        value
        for flag, value in zip(argv, argv[1:], strict=False)
        if flag in ("--out", "--plot", "--animate")
    } | {a.split("=", 1)[1] for a in argv if a.startswith(("--out=", "--plot="))}
    if "good.toml" not in outputs:
        return argv
    kept, skip = [], False
    for token in argv:
        if skip:
            skip = False
            continue
        if token == "--config":
            skip = True
            continue
        if not token.startswith("--config="):
            kept.append(token)
    return [*kept, "--config", "good.toml"]


def generate(subcommand: str, parser: argparse.ArgumentParser, rng: random.Random) -> list[str]:
    actions = _usage_options(parser)
    heavy = subcommand in ("simulate", "reproduce", "sweep", "montecarlo", "compare")
    context = {"maneuver": _maneuver_values(rng, cheap=heavy), "bad": 0.06 if heavy else 0.2}
    argv = [subcommand]
    required = [a for a in actions if a.required]
    optional = [a for a in actions if not a.required]
    chosen = required + rng.sample(optional, k=rng.randint(0, min(len(optional), 7)))
    # Heavy subcommands: also pin the maneuver so that valid runs stay short.
    if heavy:
        pinned = [a for a in optional if a.dest in context["maneuver"] and a not in chosen]
        chosen += pinned
    rng.shuffle(chosen)
    for action in chosen:
        values = _values(rng, action, context)
        if values is None:
            continue
        flag = rng.choice(action.option_strings)
        if len(values) == 1 and rng.random() < 0.1:
            argv.append(f"{flag}={values[0]}")
        else:
            argv += [flag, *values]
    if rng.random() < 0.12:
        argv.insert(rng.randint(1, len(argv)), rng.choice(FLAG_NOISE))
    if rng.random() < 0.06 and len(argv) > 2:
        del argv[-1]  # a value goes missing
    if heavy or rng.random() < 0.95:
        argv = _cheap(subcommand, argv, {f for a in actions for f in a.option_strings})
    argv = _config_as_output(argv)
    if subcommand == "reproduce" and rng.random() < 0.96:
        # reproduce draws seven figures per valid run: nearly always add a defect
        argv += rng.choice(REPRODUCE_DEFECTS)
    return argv


# -- the checks ------------------------------------------------------------------------------
def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def _run(argv: list[str], capsys) -> tuple[object, str, str]:
    """(status or what escaped, stdout, stderr); warnings count as stderr lines.

    Run from a shell, ``bbtool`` prints a warning (numpy's RuntimeWarning, ...) on stderr,
    next to its one-line message; pytest would capture it separately.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = main(argv)
        except SystemExit as exc:  # main must return its status, never exit
            code = f"SystemExit({exc.code!r}) escaped"
        except BaseException as exc:  # noqa: BLE001 - every escaping exception is a failure
            code = f"{type(exc).__name__} escaped: {exc}"
    captured = capsys.readouterr()
    err = captured.err + "".join(
        f"{w.filename}:{w.lineno}: {w.category.__name__}: {w.message}\n" for w in caught
    )
    return code, captured.out, err


def _complete(data: bytes) -> bool:
    """Whether a file's bytes are a whole CSV, PNG, GIF, PDF, SVG or JSON document."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return data.endswith(b"IEND\xaeB`\x82")
    if data.startswith(b"GIF8"):
        return data.endswith(b";")
    if data.startswith(b"%PDF"):
        return data.rstrip().endswith(b"%%EOF")
    if data.lstrip().startswith(b"<?xml"):
        return data.rstrip().endswith(b"</svg>")
    if data.startswith(b"PK\x03\x04"):  # a checkpoint chunk (.npz): ends with its directory
        return data[-22:-18] == b"PK\x05\x06"
    if data.startswith((b"{", b"[")):
        try:
            json.loads(data)
        except ValueError:
            return False
        return True
    # bbtool atlas: one row per maneuver, compare: one per design (no t column)
    header = (b"t,", b"r_final,", b"design,")
    return data.startswith(header) and data.endswith(b"\n") and data.count(b"\n") >= 2


def _problems(subcommand, code, out, err, before, after) -> list[str]:
    problems = []
    lines = err.splitlines()
    if not isinstance(code, int):
        return [str(code)]
    temporary = [name for name in after if name.endswith(".tmp")]
    if temporary:
        problems.append(f"temporary files left behind: {temporary}")
    if "Traceback" in err:
        problems.append("a traceback on stderr")
    diverged = code == 2 and subcommand in MAY_NOT_CONVERGE and "simulation diverged at" in err
    if diverged:
        # a closed loop that diverged is an error (status 2) whose outputs are still
        # written, up to the divergence time; one 'bbtool: error:' line per loop
        # (reproduce: the other loop may have run but not converged, a line of its own)
        if not lines or not all(
            line.startswith("bbtool: error: ") or "simulation did not converge" in line
            for line in lines
        ):
            problems.append("a diverged loop needs a 'bbtool: error:' line per loop")
        if len(lines) > 2:
            problems.append(f"a diverged run printed {len(lines)} stderr lines")
    elif code == 2:
        if len(lines) != 1 or not err.endswith("\n"):
            problems.append(f"status 2 needs exactly one stderr line, got {len(lines)}")
        elif not lines[0].startswith("bbtool: error: "):
            problems.append("the error line does not start with 'bbtool: error: '")
        elif len(lines[0]) < len("bbtool: error: ") + 12:
            problems.append("the error message is too short to say what was wrong")
        if "np.float64(" in err or "internal error" in err:
            problems.append("the message shows internals")
        if out:
            problems.append("status 2 printed on stdout")
        changed = {n for n in before if before[n] != after.get(n)}
        created = set(after) - set(before)
        if changed or created:
            problems.append(f"a failing run changed files: {sorted(changed | created)}")
    elif code == 1 and subcommand in MAY_NOT_CONVERGE:
        if not lines or not all(
            line.startswith("bbtool: ") and "error" not in line for line in lines
        ):
            problems.append("status 1 needs a 'did not converge/diverged' line per loop")
        if len(lines) > 2:
            problems.append(f"status 1 printed {len(lines)} stderr lines")
    elif code == 0:
        if err:
            problems.append("status 0 wrote on stderr")
    else:
        problems.append(f"exit status {code} is not allowed")
    if code in (0, 1) or diverged:
        for name in after:
            if before.get(name) == after[name]:
                continue
            with open(name, "rb") as handle:
                if not _complete(handle.read()):
                    problems.append(f"{name} was replaced by an incomplete file")
    return problems


@pytest.mark.parametrize("subcommand", SUBCOMMANDS)
def test_random_argument_vectors(subcommand, tmp_path, monkeypatch, capsys):
    parsers = _subparsers()
    assert subcommand in parsers, f"bbtool {subcommand} is not a subcommand"
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    stand_in_for_the_exact_planner(monkeypatch, real_calls=1 if subcommand == "plan" else 0)
    _setup_directory(tmp_path)
    rng = random.Random(f"{SEED}-{subcommand}")
    failures, statuses = [], {}
    for _ in range(VECTORS[subcommand]):
        argv = generate(subcommand, parsers[subcommand], rng)
        before = _snapshot(tmp_path)
        code, out, err = _run(argv, capsys)
        after = _snapshot(tmp_path)
        statuses[code] = statuses.get(code, 0) + 1
        for problem in _problems(subcommand, code, out, err, before, after):
            failures.append(f"bbtool {' '.join(map(repr, argv[0:]))}: {problem}\n    {err!r}")
    assert not failures, f"{len(failures)} failures:\n" + "\n".join(failures[:15])
    # The generator is not vacuous: it reaches success and failure alike.
    assert statuses.get(0, 0) + statuses.get(1, 0) >= (1 if subcommand == "reproduce" else 10)
    assert statuses.get(2, 0) >= VECTORS[subcommand] // 4, statuses


def test_top_level_vectors(capsys):
    """Without a subcommand, or with junk in its place."""
    rng = random.Random(SEED)
    tokens = ["", "plan", "--version", "--help", "-h", "--m", "0.2", "--config", "x", "PLAN",
              "pla", "--", "-", "\x00", "rank", "--bogus"]
    for _ in range(60):
        argv = [rng.choice(tokens) for _ in range(rng.randint(0, 3))]
        if argv[:1] in (["plan"], ["rank"]):
            argv.append("--samples=3")
        code, out, err = _run(argv, capsys)
        assert code in (0, 2), (argv, code, err)
        if code == 2:
            assert err.startswith("bbtool: error: ") and err.count("\n") == 1, (argv, err)
            assert out == ""


def test_the_generator_covers_every_option():
    """Every option of every subcommand shows up in the vectors."""
    for name, parser in _subparsers().items():
        if name not in VECTORS:
            continue
        rng = random.Random(f"{SEED}-{name}")
        seen = set()
        for _ in range(VECTORS[name]):
            seen.update(a.split("=")[0] for a in generate(name, parser, rng))
        flags = {f for a in _usage_options(parser) for f in a.option_strings}
        assert flags <= seen, f"bbtool {name}: never fuzzed {sorted(flags - seen)}"


if __name__ == "__main__":  # pragma: no cover - print some vectors
    rng = random.Random(SEED)
    for name, parser in _subparsers().items():
        for _ in range(5):
            print(generate(name, parser, rng), file=sys.stdout)
