"""Benchmark of the exact nominal of eq. (2) per reference (bbtool.paper.exact_nominal).

For each built-in reference (rest, waypoints, harmonic, samples, a min-effort move under limits)
it times the construction of the exact nominal (finding the extrema of theta_a*, the
collocation of every piece, the dense eq. (2) check) plus its table on a 1001-point grid
over [0, 8] s.  The baseline, measured in the same run on the same grid, is the
approximate planning of eq. (6)-(7): ``NominalTrajectory(plant, reference).table(t)``.
The target is 0.5 s per reference.  The references are built once, outside the timing
(the min-time move's own optimization is not part of the planning of theta*).

Along each nominal it also times the LQR and Kalman-Bucy designs (``design="lqr"``,
:mod:`bbtool.design.lqr`: the table of eq. (8)'s entries, both Riccati integrations and
their gain tables; for the harmonic reference with the periodic terminal condition),
against the same designs along the approximate nominal.

Run ``python benchmarks/bench_exact_references.py [repeats]``; ``run(repeats)`` returns
the numbers as a dict.
"""

from __future__ import annotations

import statistics
import sys

import numpy as np
from bench_exact import GRID, _times  # the same grid and timer

from bbtool.base.parameters import Maneuver, PlantParameters
from bbtool.design import lqr
from bbtool.paper.exact_nominal import ExactNominal
from bbtool.paper.min_time import Limits, plan_move
from bbtool.paper.planning import NominalTrajectory, RestToRest
from bbtool.paper.references import Harmonic, SampledReference, Waypoints

TARGET_S = 0.5


def references(plant: PlantParameters) -> dict:
    """The README's references (samples: 401 samples of the paper's move on [0, 8] s)."""
    t = np.linspace(0.0, 8.0, 401)
    return {
        "rest": RestToRest(Maneuver()),
        "waypoints": Waypoints([(1.0, 0.8), (4.0, 0.3), (7.0, 0.6)]),
        "harmonic": Harmonic(),
        "samples": SampledReference(t, RestToRest(Maneuver())(t)),
        # a planned move under limits (the shortest one has no exact nominal)
        "min-effort": plan_move(plant, 0.8, 0.3, 2.0, Limits(0.1, 0.35, 1.1),
                                objective="min-effort", duration=3.0),
    }



def _designs(nominal) -> None:
    """The LQR and the Kalman-Bucy filter along ``nominal``, linearization included."""
    lqr._nominal_entries.cache_clear()
    lqr._approximate_entries.cache_clear()
    lqr.lqr_design(nominal)
    lqr.kalman_design(nominal)


def run(repeats: int = 5) -> dict:
    """Median times [s] of the exact and approximate planning per reference, and ratios."""
    plant = PlantParameters()
    rows = {}
    for name, reference in references(plant).items():
        exact = _times(lambda r=reference: ExactNominal(plant, r).table(GRID), repeats)
        base = _times(lambda r=reference: NominalTrajectory(plant, r).table(GRID), repeats)
        nominal = ExactNominal(plant, reference)
        designs = _times(lambda n=nominal: _designs(n), repeats)
        approximate = NominalTrajectory(plant, reference)
        designs_base = _times(lambda n=approximate: _designs(n), repeats)
        rows[name] = {
            "lqr_kalman_exact_median_s": statistics.median(designs),
            "lqr_kalman_approximate_median_s": statistics.median(designs_base),
            "exact_median_s": statistics.median(exact),
            "exact_max_s": max(exact),
            "approximate_median_s": statistics.median(base),
            "ratio": statistics.median(exact) / statistics.median(base),
            "pieces": len(nominal.pieces),
            "max_residual_N": nominal.max_residual,
        }
    return {"repeats": repeats, "grid": GRID.size, "target_s": TARGET_S, "references": rows}


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    result = run(repeats)
    print(f"exact nominal of eq. (2) vs approximate eq. (6)-(7), table on {result['grid']} "
          f"points of [0, 8] s, median of {repeats} (target {TARGET_S:g} s)")
    for name, row in result["references"].items():
        verdict = "ok" if row["exact_median_s"] <= TARGET_S else "ABOVE TARGET"
        print(f"  {name:10s} exact {row['exact_median_s']:.3f} s (max {row['exact_max_s']:.3f})"
              f"  approximate {row['approximate_median_s']:.4f} s  ratio {row['ratio']:6.1f}"
              f"  pieces {row['pieces']:3d}  eq. (2) residual {row['max_residual_N']:.1e} N"
              f"  {verdict}")
        print(f"  {'':10s} lqr + kalman along it {row['lqr_kalman_exact_median_s']:.3f} s"
              f"  along the approximate {row['lqr_kalman_approximate_median_s']:.3f} s")


if __name__ == "__main__":
    main()
