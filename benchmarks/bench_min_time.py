"""Benchmark of the min-time planner (bbtool.paper.min_time) against planning eq. (5).

    python benchmarks/bench_min_time.py [--repeats N]

Prints, for each move, the median wall-clock time over N runs (after one untimed warm-up),
the min-max, and the ratio to a baseline measured in the same run:

* ``baseline eq. (5)``: :func:`bbtool.paper.min_time.paper_duration` -- the shortest eq. (5)
  move under the same limits (closed form, checked on the dense samples), the planning
  that eq. (5) needs;
* ``min-time``: :func:`bbtool.paper.min_time.min_time_move` (the paper's move 0.8 -> 0.3 m
  with |theta| <= 0.1 rad, |theta'| <= 0.35 rad/s, |tau| <= 1.1 N m: target <= 2 s), with
  the duration found, the optimum 2.062 s of the planning model (multiple shooting with 400
  intervals) and the solver's figures (pieces, SLSQP iterations, time stretch);
* ``min-effort``: :func:`bbtool.paper.min_time.fixed_duration_move` over 2.6 s.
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

from run import timed  # noqa: E402  (benchmarks/run.py: warm-up, then the repeats)

from bbtool.base.parameters import PlantParameters  # noqa: E402
from bbtool.paper.min_time import (  # noqa: E402
    Limits,
    fixed_duration_move,
    min_time_move,
    paper_duration,
)

PLANT = PlantParameters()
THREE = Limits(theta_max=0.1, theta_dot_max=0.35, tau_max=1.1)


def _line(name: str, times: list[float], base: float, extra: str = "") -> None:
    median = statistics.median(times)
    print(f"{name:34s} {median:8.3f} s  [{min(times):.3f} .. {max(times):.3f}]  "
          f"{median / base:7.1f}x  {extra}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    cases = [("0.8 -> 0.3 m, three limits", 0.8, 0.3, THREE),
             ("0.3 -> 0.8 m, three limits", 0.3, 0.8, THREE),
             ("0.5 -> 0.4 m, three limits", 0.5, 0.4, THREE),
             ("0.8 -> 0.3 m, theta and tau 0.87", 0.8, 0.3, Limits(0.1, tau_max=0.87))]
    for label, r0, rf, limits in cases:
        base = statistics.median(timed(lambda r0=r0, rf=rf, lim=limits: paper_duration(
            PLANT, r0, rf, lim),
                                       args.repeats))
        _line(f"baseline eq. (5) {label}", [base], base)
        moves = []
        times = timed(lambda r0=r0, rf=rf, lim=limits, out=moves: out.append(
            min_time_move(PLANT, r0, rf, 2.0, lim)), args.repeats)
        move = moves[-1]
        report = move.report
        optimum = " (optimum 2.062 s)" if (r0, rf, limits) == (0.8, 0.3, THREE) else ""
        _line(f"min-time {label}", times, base,
              f"duration {move.duration:.5g} s{optimum}, eq. (5) {move.paper_duration:.5g} s, "
              f"{report.pieces} pieces, {report.iterations} SLSQP iterations, "
              f"stretch {report.stretch:.5f}")
    times = timed(lambda: fixed_duration_move(PLANT, 0.8, 0.3, 2.0, 2.6, THREE, "min-effort"),
                  args.repeats)
    _line("min-effort 0.8 -> 0.3 m over 2.6 s", times, base)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
