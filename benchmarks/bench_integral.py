"""Benchmark of the designs with integral action against the same designs without it.

    python benchmarks/bench_integral.py [--repeats N]

Each pair is timed round-robin (one untimed warm-up each, :func:`run.interleaved`), so a
changing load on the shared cores affects both alike; the table shows the median, the
min-max and the ratio of the 5-state design (:class:`bbtool.design.integral.IntegralFeedback`)
to its 4-state baseline (:class:`bbtool.StateFeedback`) measured in the same run:

* ``paper``: frozen-time placement on the paper's maneuver;
* ``ltv``: exact LTV placement with its Silverman-Meadows verdict, on a 5.5 s maneuver
  (t_f = 7.5 s: on the paper's 3.5 s one the 5-state gains exceed the gain bound);
* ``lqr``: the Riccati equation (10 packed entries, or 15 with the integral state) on the
  paper's maneuver.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent
for _path in (str(ROOT), str(HERE)):
    if _path not in sys.path:
        sys.path.insert(0, _path)

from run import interleaved  # noqa: E402  (benchmarks/run.py: round-robin timing)

from bbtool.base.parameters import Maneuver, PlantParameters  # noqa: E402
from bbtool.design.feedback import StateFeedback  # noqa: E402
from bbtool.design.integral import IntegralFeedback  # noqa: E402
from bbtool.design.lqr import LQRWeights  # noqa: E402
from bbtool.paper.planning import NominalTrajectory  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    paper = NominalTrajectory()
    longer = NominalTrajectory(PlantParameters(), Maneuver(t_f=7.5))
    pairs = {
        "paper": (lambda: StateFeedback(paper),
                  lambda: IntegralFeedback(paper, integral_pole=-3.0)),
        "ltv": (lambda: StateFeedback(longer, design="ltv"),
                lambda: IntegralFeedback(longer, integral_pole=-3.0, design="ltv")),
        "lqr": (lambda: StateFeedback(paper, design="lqr"),
                lambda: IntegralFeedback(paper, design="lqr", weights=LQRWeights(qi=1000.0))),
    }
    print(f"{'design':8s} {'4-state median':>15s} {'5-state median':>15s} {'min-max (5)':>19s} "
          f"{'ratio':>6s}")
    for name, (four, five) in pairs.items():
        times = interleaved({"4": four, "5": five}, args.repeats)
        m4, m5 = statistics.median(times["4"]), statistics.median(times["5"])
        print(f"{name:8s} {1e3 * m4:13.1f}ms {1e3 * m5:13.1f}ms "
              f"{1e3 * min(times['5']):8.1f}-{1e3 * max(times['5']):7.1f}ms {m5 / m4:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
