"""Timing of ``bbtool atlas`` and of its parts, against the 60 s target of a 20 x 20 grid.

Run from the repository root::

    python benchmarks/bench_atlas.py                    # parts, a 10 x 10 grid, projected
    python benchmarks/bench_atlas.py --grid 20          # the full 20 x 20 target
    python benchmarks/bench_atlas.py --grid 20 --workers 2 --chunk-size 200  # both cores

Each part is timed ``--repeats`` times after one untimed warm-up (imports, caches) on the
paper's maneuver (r 0.8 -> 0.3 m, t_f - t_i = 3.5 s); the table shows the median, the
min-max and the ratio to the baseline measured in the same run: one closed loop of
Figure 4 (``bbtool.run_scenario``, the fused single-run path).  The convergence column is
timed twice: one maneuver's closed loop alone, and per maneuver in one batch of 20.

The grid row is one run of :func:`bbtool.studies.atlas.run_atlas` over r_final in [0.1, 1.0] m and
durations in [0.5, 5] s (N x N; the default atlas axes), its wall-clock and CPU time
(this process; with ``--workers`` the work is in the worker processes), the baseline
ratio, and for N < 20 its projection to 400 maneuvers at the same mix (the time per
maneuver times 400: batches only get cheaper per maneuver when larger).  The last
line is the ratio of the (projected) 20 x 20 time to the 60 s target.  On a shared
machine the wall-clock time counts the other processes' load too: the CPU time and the
baseline ratio are the load-independent figures.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from run import timed  # noqa: E402  (benchmarks/run.py: one warm-up, then the repeats)

#: The target of the issue: a 20 x 20 atlas within a minute [s].
TARGET = 60.0


def _batch_of(plant, maneuver, count: int):
    """``count`` maneuvers of the default grid's mix, ready for the convergence batch."""
    from bbtool.studies.atlas import _static_criteria

    runs, t_ends = [], []
    for rf in np.linspace(0.1, 0.7, 5):
        for T in np.linspace(2.0, 5.0, count // 5):
            mv = maneuver.replace(r_final=float(rf), t_f=maneuver.t_i + float(T))
            _, run = _static_criteria(plant, mv, "state", "paper", (-2.0,) * 4, (-5.0,) * 4,
                                      100.0, 2.5)
            if run is not None:
                runs.append(run)
                t_ends.append(mv.t_f + 2.5)
    return runs, t_ends


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--grid", type=int, default=10, help="N of the N x N grid (default 10)")
    parser.add_argument("--workers", type=int, default=None,
                        help="run the grid on a dask LocalCluster of this many workers")
    parser.add_argument("--chunk-size", type=int, default=None,
                        help="maneuvers per chunk (default bbtool.studies.atlas.ATLAS_CHUNK_SIZE)")
    parser.add_argument("--grid-only", action="store_true", help="skip the table of parts")
    args = parser.parse_args(argv)

    import bbtool as bb
    from bbtool.base.poles import DEFAULT_OBSERVER_POLES, PAPER_POLES
    from bbtool.paper.ltv import BallBeamLTV
    from bbtool.paper.silverman import uniform_ranks
    from bbtool.studies.atlas import _designs, converged_runs, run_atlas

    plant, mv = bb.PlantParameters(), bb.Maneuver()
    nominal = bb.NominalTrajectory(plant, mv)
    model = BallBeamLTV(nominal)
    t_end = mv.t_f + 2.5
    batch, batch_ends = _batch_of(plant, mv, 20)
    cases = {
        "baseline: one Figure 4 closed loop (run_scenario)":
            lambda: bb.run_scenario(bb.Scenario()),
        "nominal (planning, eq. (5)-(7))": lambda: bb.NominalTrajectory(plant, mv),
        "uniform_ranks (controllability + observability)":
            lambda: uniform_ranks(model, 0.0, t_end),
        "designs (paper k(t), schedule)":
            lambda: _designs(nominal, "state", "paper", PAPER_POLES, DEFAULT_OBSERVER_POLES),
        "convergence, one maneuver alone":
            lambda: converged_runs(plant, batch[:1], batch_ends[:1]),
        f"convergence, per maneuver of a batch of {len(batch)}":
            lambda: converged_runs(plant, batch, batch_ends),
        "one feasible maneuver, all criteria (alone)":
            lambda: run_atlas(plant, mv, [mv.r_final], [mv.t_f - mv.t_i]),
        "one infeasible maneuver (0.3 s)": lambda: run_atlas(plant, mv, [mv.r_final], [0.3]),
    }
    per_member = {f"convergence, per maneuver of a batch of {len(batch)}": len(batch)}
    rows = []
    if args.grid_only:
        cases = dict(list(cases.items())[:1])
    for name, fn in cases.items():
        times = [t / per_member.get(name, 1) for t in timed(fn, args.repeats)]
        rows.append((name, statistics.median(times), min(times), max(times)))
    base = rows[0][1]
    print(f"{'case':52s} {'median':>9s} {'min-max':>17s} {'ratio':>7s}")
    for name, median, lo, hi in rows:
        print(f"{name:52s} {median * 1e3:7.0f}ms {lo * 1e3:7.0f}-{hi * 1e3:<7.0f}ms "
              f"{median / base:6.2f}x")

    n = args.grid
    wall, cpu = time.perf_counter(), time.process_time()
    from bbtool.studies.distributed import DaskExecutor, RunOptions

    executor = DaskExecutor(workers=args.workers) if args.workers else None
    options = RunOptions(chunk_size=args.chunk_size, executor=executor)
    result = run_atlas(plant, mv, np.linspace(0.1, 1.0, n), np.linspace(0.5, 5.0, n),
                       options=options)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    feasible = int(result.verdicts["feasible"].sum())
    where = f"{args.workers} workers" if args.workers else "serial"
    print(f"atlas {n} x {n} ({feasible} feasible, {int(result.passes.sum())} pass all, "
          f"{where}): wall {wall:.1f} s, CPU {cpu:.1f} s (this process), "
          f"{wall / base:.0f}x the baseline")
    scale = 400 / n**2
    if n < 20:
        print(f"projected 20 x 20 (x {scale:g}): wall {wall * scale:.0f} s, CPU "
              f"{cpu * scale:.0f} s")
    print(f"20 x 20 / target {TARGET:g} s: wall {wall * scale / TARGET:.2f}"
          + ("" if args.workers else f", CPU {cpu * scale / TARGET:.2f}"))
    return 0 if math.isfinite(wall) else 1


if __name__ == "__main__":
    sys.exit(main())
