"""Benchmark of the exact angle planning of eq. (4), :func:`bbtool.paper.exact.exact_angle`.

Times ``exact_angle`` for the paper's maneuver (section 3.1 defaults) on a 1001-point grid
over [0, 8] s, default tolerances, several repeats.  The baseline, measured in the same
run on the same grid, is the approximate planner of eq. (6):
``NominalTrajectory(plant, maneuver).table(t)`` (exact Taylor-mode derivatives, vectorized),
so the ratio says how much dearer the exact planning is than the approximate one.

Run ``python benchmarks/bench_exact.py``; ``run(repeats)`` returns the numbers as a dict
for a combined benchmark runner.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.paper.exact import DEFAULT_ATOL, DEFAULT_RTOL, exact_angle, solve_exact_angle
from bbtool.paper.planning import NominalTrajectory

GRID = np.linspace(0.0, 8.0, 1001)


def _times(fn, repeats: int) -> list[float]:
    fn()  # warm-up: imports, caches
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


def run(repeats: int = 7) -> dict:
    """Time exact_angle and the baseline; all times in seconds."""
    plant, maneuver = PlantParameters(), Maneuver()
    exact = _times(lambda: exact_angle(plant, maneuver, GRID), repeats)
    baseline = _times(lambda: NominalTrajectory(plant, maneuver).table(GRID), repeats)
    result = solve_exact_angle(plant, maneuver, GRID)
    median, base_median = statistics.median(exact), statistics.median(baseline)
    return {
        "name": "exact_angle (eq. (4)), paper maneuver, 1001 points on [0, 8] s",
        "repeats": repeats,
        "rtol": DEFAULT_RTOL,
        "atol": DEFAULT_ATOL,
        "median_s": median,
        "min_s": min(exact),
        "max_s": max(exact),
        "baseline": "NominalTrajectory(plant, maneuver).table(t), eq. (6), same grid",
        "baseline_median_s": base_median,
        "ratio_to_baseline": median / base_median,
        "nfev": result.nfev,
        "segments": [kind for kind, _, _ in result.segments],
    }


def main() -> None:
    r = run()
    print(r["name"])
    print(f"  tolerances rtol={r['rtol']:g}, atol={r['atol']:g} rad; {r['repeats']} repeats")
    print(
        f"  exact_angle: median {1e3 * r['median_s']:.1f} ms "
        f"(min {1e3 * r['min_s']:.1f} - max {1e3 * r['max_s']:.1f} ms), "
        f"{r['nfev']} RHS evaluations, segments {', '.join(r['segments'])}"
    )
    print(f"  baseline, {r['baseline']}: median {1e3 * r['baseline_median_s']:.2f} ms")
    print(f"  ratio exact / baseline: {r['ratio_to_baseline']:.1f}")


if __name__ == "__main__":
    main()
