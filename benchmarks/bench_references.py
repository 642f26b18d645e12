"""Building ball references and their nominals (the min-time planner: bench_min_time.py).

Run from the repository root::

    python benchmarks/bench_references.py [--repeats N]

For each built-in reference: the median wall-clock time of building the reference and
its :class:`bbtool.paper.planning.NominalTrajectory` (with the feasibility check of eq. (6)
over the whole reference), and of that plus the verified table of the planner block
(``nominal.schedule``), with the ratio to the paper's rest-to-rest move measured in the
same run (target: well under 0.1 s).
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

import bbtool as bb  # noqa: E402
from bbtool.paper.planning import RestToRest  # noqa: E402
from bbtool.paper.references import Harmonic, SampledReference, Waypoints  # noqa: E402

PLANT = bb.PlantParameters()
_T = np.linspace(0.0, 10.0, 501)
_R = 0.5 + 0.15 * np.tanh(_T - 5.0) + 2e-5 * np.random.default_rng(1).standard_normal(_T.size)

BUILDERS = {
    "rest (paper)": lambda: RestToRest(bb.Maneuver()),
    "waypoints (4)": lambda: Waypoints([(1.0, 0.8), (3.5, 0.3), (6.0, 0.6), (8.5, 0.4)]),
    "harmonic": lambda: Harmonic(0.5, 0.1, math.pi, 2.0, 5.5),
    "samples (501)": lambda: SampledReference(_T, _R),
}


#: Median CPU seconds of the last :func:`median_time` (the machine is shared: wall-clock
#: times grow with its load, CPU time much less).
LAST_CPU = [0.0]


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up: imports and caches
    times, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    LAST_CPU[0] = statistics.median(cpu)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    import os

    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    rows = []
    for name, build in BUILDERS.items():
        nominal = median_time(lambda b=build: bb.NominalTrajectory(PLANT, b()), args.repeats)
        print(f"  {name}: nominal CPU {1e3 * LAST_CPU[0]:.2f} ms")
        table = median_time(
            lambda b=build: bb.NominalTrajectory(PLANT, b()).schedule, args.repeats
        )
        rows.append((name, nominal, table))
    base_nominal, base_table = rows[0][1], rows[0][2]
    print(f"{'reference':16s} {'nominal':>10s} {'ratio':>7s} {'+ table':>10s} {'ratio':>7s}")
    for name, nominal, table in rows:
        print(
            f"{name:16s} {1e3 * nominal:8.2f} ms {nominal / base_nominal:6.2f}x "
            f"{1e3 * table:8.2f} ms {table / base_table:6.2f}x"
        )



if __name__ == "__main__":
    main()
