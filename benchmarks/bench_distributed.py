"""Throughput of the chunked study backend (bbtool.studies.distributed) on one machine.

Run from the repository root::

    python benchmarks/bench_distributed.py                 # 512 runs, 3 repeats
    python benchmarks/bench_distributed.py --runs 2048 --repeats 5 --json

It sweeps a grid of initial deviations of the state-feedback loop (t_end = 8 s; the
runs of ``bbtool sweep``) and prints, as medians over ``--repeats``:

* runs/s serially (the baseline, measured in the same run), on a ``LocalCluster`` of 1
  and of 2 worker processes (cluster start-up excluded; reported on its own), and
  their ratio to the serial rate;
* the per-chunk overhead: of the serial path (one chunk of 1 run against the batch's
  cost per run), and of a dask task (a trivial chunk function, round trip per chunk);
* that the results of every configuration are identical (bit for bit).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time

import numpy as np


def trivial_chunk(argument, start, stop):
    """A chunk function that costs nothing: what is left is the dispatch overhead."""
    return {"run": np.arange(start, stop)}


def _grid(runs: int):
    side = max(2, int(math.isqrt(runs)))
    return np.linspace(-0.3, 0.3, side), np.linspace(-0.3, 0.3, max(1, runs // side))


def _timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        begin = time.perf_counter()
        fn()
        out.append(time.perf_counter() - begin)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=512)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--chunk-size", type=int, default=None)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    from bbtool.studies.distributed import (
        DEFAULT_CHUNK_SIZE,
        DaskExecutor,
        RunOptions,
        Study,
        run_study,
    )
    from bbtool.studies.scenarios import Scenario
    from bbtool.studies.sweep import SweepTask, sweep_chunk

    chunk = args.chunk_size or DEFAULT_CHUNK_SIZE
    scenario = Scenario(controller="state")
    r0, theta0 = _grid(args.runs)
    task = SweepTask(scenario, tuple(r0.tolist()), tuple(theta0.tolist()))
    study = task.study()
    runs = study.runs
    sweep_chunk(task, 0, 2)  # warm-up: imports, the loop's tables
    rows, results = {}, {}

    def serial():
        results["serial"] = run_study(study, RunOptions(chunk_size=chunk))

    rows["serial"] = _timed(serial, args.repeats)

    # serial per-chunk overhead: a chunk of one run, against the batch's cost per run
    one = statistics.median(_timed(lambda: sweep_chunk(task, 0, 1), max(3, args.repeats)))
    per_run = statistics.median(rows["serial"]) / runs
    overhead = {"serial chunk overhead [s]": max(0.0, one - per_run)}

    startup = {}
    for workers in (1, 2):
        begin = time.perf_counter()
        with DaskExecutor(workers=workers) as executor:  # re-entrant: one cluster for all
            startup[workers] = time.perf_counter() - begin
            run_study(study, RunOptions(chunk_size=chunk, executor=executor))  # warm-up

            def on_cluster(executor=executor, workers=workers):
                results[workers] = run_study(
                    study, RunOptions(chunk_size=chunk, executor=executor)
                )

            rows[f"{workers} worker{'s' if workers > 1 else ''}"] = _timed(
                on_cluster, args.repeats
            )
            if workers == 2:
                trivial = Study("trivial", 2000, trivial_chunk, None, {})
                def dispatch(e=executor, s=trivial):
                    run_study(s, RunOptions(chunk_size=10, executor=e))

                times = _timed(dispatch, args.repeats)
                overhead["dask task overhead [s]"] = statistics.median(times) / 200 * workers

    same = all(
        np.array_equal(results[k][c], results["serial"][c], equal_nan=True)
        for k in (1, 2)
        for c in results["serial"]
    )
    base = runs / statistics.median(rows["serial"])
    report = {
        "runs": runs,
        "chunk_size": chunk,
        "rows": {
            name: {
                "median_s": statistics.median(t),
                "runs_per_s": runs / statistics.median(t),
                "ratio_to_serial": (runs / statistics.median(t)) / base,
            }
            for name, t in rows.items()
        },
        "cluster_startup_s": {str(k): v for k, v in startup.items()},
        "overhead": overhead,
        "identical_results": same,
    }
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"bbtool.studies.distributed: {runs} state-feedback sweep runs (t_end 8 s), "
          f"chunks of {chunk}, "
          f"{args.repeats} repeats, median")  # fmt: skip
    print(f"{'case':<12} {'median':>10} {'runs/s':>10} {'ratio':>7}")
    for name, row in report["rows"].items():
        print(f"{name:<12} {row['median_s']:9.2f}s {row['runs_per_s']:10.1f} "
              f"{row['ratio_to_serial']:6.2f}x")  # fmt: skip
    for k, v in startup.items():
        print(f"LocalCluster start-up, {k} worker(s): {v:.1f} s")
    for name, v in overhead.items():
        print(f"{name}: {1e3 * v:.1f} ms")
    print(f"identical results serial / 1 / 2 workers: {same}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
