"""Timing of ``bbtool atlas`` and of its parts, against the 60 s target of a 20 x 20 grid.

Run from the repository root::

    python benchmarks/bench_atlas.py                # parts, and a 4 x 4 grid
    python benchmarks/bench_atlas.py --grid 20      # the full 20 x 20 target (minutes)

Each part is timed ``--repeats`` times after one untimed warm-up (imports, caches) on the
paper's maneuver (r 0.8 -> 0.3 m, t_f - t_i = 3.5 s); the table shows the median, the
min-max and the ratio to the baseline measured in the same run: one closed loop of
Figure 4 (``bbtool.run_scenario``, the fused single-run path).  The grid row is one run
of :func:`bbtool.atlas.run_atlas` over r_final in [0.1, 1.0] m and durations in
[0.5, 5] s (N x N), with its projection to 400 maneuvers at the same mix.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from run import timed  # noqa: E402  (benchmarks/run.py: one warm-up, then the repeats)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--grid", type=int, default=4, help="N of the N x N grid (default 4)")
    args = parser.parse_args(argv)

    import bbtool as bb
    from bbtool.atlas import _converges, _designs, evaluate_maneuver, run_atlas
    from bbtool.ltv import BallBeamLTV
    from bbtool.poles import DEFAULT_OBSERVER_POLES, PAPER_POLES
    from bbtool.silverman import uniform_rank

    plant, mv = bb.PlantParameters(), bb.Maneuver()
    nominal = bb.NominalTrajectory(plant, mv)
    model = BallBeamLTV(nominal)
    t_end = mv.t_f + 2.5
    cases = {
        "baseline: one Figure 4 closed loop (run_scenario)":
            lambda: bb.run_scenario(bb.Scenario()),
        "nominal (planning, eq. (5)-(7))": lambda: bb.NominalTrajectory(plant, mv),
        "uniform_rank, controllability": lambda: uniform_rank(model, 0.0, t_end),
        "uniform_rank, observability":
            lambda: uniform_rank(model, 0.0, t_end, "observability"),
        "designs (paper k(t), schedule)":
            lambda: _designs(nominal, "state", "paper", PAPER_POLES, DEFAULT_OBSERVER_POLES),
        "convergence (run_sweep, 1 run)":
            lambda: _converges(plant, mv, t_end, "state", "paper", PAPER_POLES,
                               DEFAULT_OBSERVER_POLES),
        "one feasible maneuver, all criteria": lambda: evaluate_maneuver(plant, mv),
        "one infeasible maneuver (0.3 s)":
            lambda: evaluate_maneuver(plant, mv.replace(t_f=mv.t_i + 0.3)),
    }
    rows = []
    for name, fn in cases.items():
        times = timed(fn, args.repeats)
        rows.append((name, statistics.median(times), min(times), max(times)))
    base = rows[0][1]
    n = args.grid
    start = time.perf_counter()
    result = run_atlas(plant, mv, np.linspace(0.1, 1.0, n), np.linspace(0.5, 5.0, n))
    grid_time = time.perf_counter() - start
    print(f"{'case':52s} {'median':>9s} {'min-max':>17s} {'ratio':>7s}")
    for name, median, lo, hi in rows:
        print(f"{name:52s} {median * 1e3:7.0f}ms {lo * 1e3:7.0f}-{hi * 1e3:<7.0f}ms "
              f"{median / base:6.2f}x")
    feasible = int(result.verdicts["feasible"].sum())
    print(f"atlas {n} x {n} ({feasible} feasible), one run: {grid_time:.1f} s; "
          f"projected 20 x 20: {grid_time * 400 / n**2:.0f} s (target 60 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
