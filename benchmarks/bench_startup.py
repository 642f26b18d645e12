"""Start-up benchmark: ``bbtool plan --exact`` and ``bbtool rank`` as new processes.

Each case is a fresh ``python -m bbtool ...`` process (output to a throw-away CSV in a
temporary folder), so the time includes the interpreter, the imports and the work.  The
baseline, measured in the same run, is ``python -c "import numpy, scipy.integrate"``:
the least any bbtool command can cost, since every one of them needs numpy and most need
scipy.  The target for both commands is 0.8 s on the 2-core development machine, which
they meet only if they do not import python-control (about 2.4 s, mostly scipy.signal
and matplotlib.pyplot).  Wall-clock times depend on the machine's load; the CPU time
(user + system) of each process is printed too.

Python compiles every module it imports from source unless it finds its bytecode: an
installed bbtool has it (pip compiles it), a source tree has it after its first run,
except where ``PYTHONDONTWRITEBYTECODE`` is set, as on the development machine; there each
command also pays for compiling the bbtool modules it imports.  By default the
processes inherit the environment as it is (the header says which case it is);
``--bytecode`` gives them a bytecode cache of their own (``PYTHONPYCACHEPREFIX`` in the
temporary folder, written by the untimed first run), which is what an installed bbtool
sees.

Run ``python benchmarks/bench_startup.py [--repeats N] [--bytecode]`` from the repository
root (the ``bbtool`` of this source tree is used, installed or not); ``run(repeats)``
returns the numbers as a dict.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 0.8

CASES = {
    "baseline: python -c 'import numpy, scipy.integrate'": ["-c", "import numpy, scipy.integrate"],
    "bbtool plan --exact": ["-m", "bbtool", "plan", "--exact", "--out", "{tmp}/plan.csv"],
    "bbtool rank": ["-m", "bbtool", "rank", "--out", "{tmp}/rank.csv"],
}


def _environment(bytecode_cache: str | None = None) -> dict:
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    if bytecode_cache is not None:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = bytecode_cache
    return env


def _compiles_from_source(env: dict) -> bool:
    """Whether the processes find no bytecode of bbtool and compile it on every run."""
    return bool(env.get("PYTHONDONTWRITEBYTECODE"))


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _times(argv: list[str], repeats: int, env: dict) -> tuple[list[float], list[float]]:
    """Wall-clock and CPU (user + system) times [s] of ``repeats`` new processes."""
    wall, cpu = [], []
    for i in range(repeats + 1):  # the first run warms the file-system cache, untimed
        start, start_cpu = time.perf_counter(), _children_cpu()
        subprocess.run([sys.executable, *argv], env=env, check=True, stdout=subprocess.DEVNULL)
        if i:
            wall.append(time.perf_counter() - start)
            cpu.append(_children_cpu() - start_cpu)
    return wall, cpu


def run(repeats: int = 7, bytecode: bool = False) -> dict:
    """Wall-clock times [s] of each case of :data:`CASES` as a new process (``bytecode``:
    with a bytecode cache of their own, see the module docstring)."""
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = _environment(os.path.join(tmp, "pycache") if bytecode else None)
        for name, argv in CASES.items():
            times, cpu = _times([a.format(tmp=tmp) for a in argv], repeats, env)
            rows[name] = {"median_s": statistics.median(times), "min_s": min(times),
                          "max_s": max(times), "cpu_median_s": statistics.median(cpu)}
    baseline = next(iter(rows.values()))
    for row in rows.values():
        row["ratio_to_baseline"] = row["median_s"] / baseline["median_s"]
        row["cpu_ratio_to_baseline"] = row["cpu_median_s"] / baseline["cpu_median_s"]
    return {"repeats": repeats, "target_s": TARGET_S, "cases": rows,
            "compiled_from_source": _compiles_from_source(env)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per case (7)")
    parser.add_argument("--bytecode", action="store_true",
                        help="give the processes a bytecode cache, as an installed bbtool has")
    options = parser.parse_args()
    result = run(options.repeats, options.bytecode)
    print(f"start-up, new processes, {result['repeats']} repeats, medians "
          f"(target {result['target_s']} s for the bbtool commands)")
    print("  (bbtool compiled from source in every process: PYTHONDONTWRITEBYTECODE is set)"
          if result["compiled_from_source"] else "  (bbtool's bytecode cached, as installed)")
    print("  (wall clock; CPU time = user + system of the process, less sensitive to load)")
    for name, row in result["cases"].items():
        print(f"  {name:52s} {row['median_s']:6.3f} s  (min {row['min_s']:.3f} - max "
              f"{row['max_s']:.3f})  ratio {row['ratio_to_baseline']:.2f};  CPU "
              f"{row['cpu_median_s']:.3f} s, ratio {row['cpu_ratio_to_baseline']:.2f}")


if __name__ == "__main__":
    main()
