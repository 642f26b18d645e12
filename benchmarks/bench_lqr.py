"""Benchmark of the Riccati designs and of ``bbtool compare``.

    python benchmarks/bench_lqr.py [--repeats N] [--compare-repeats M]

Prints, for each case, the median wall-clock time over N runs (after one untimed warm-up),
the min-max, and the ratio to a baseline measured in the same run:

* ``baseline ARE``: one ``scipy.linalg.solve_continuous_are`` of the 4x4 linearization at
  rest (the boundary value of the LQR; the synthesis solves two of them);
* ``baseline solve_ivp``: a plain ``solve_ivp`` (LSODA, rtol 1e-10) of the same Riccati
  equation on its 10 unique entries over the same interval, with the same A(t) table and
  no checks, events, Jacobian or tables: what the integration alone costs.
* ``TVLQR synthesis``: :func:`bbtool.design.lqr.lqr_design` along the paper's nominal (target:
  50 ms), ``Kalman-Bucy synthesis``: :func:`bbtool.design.lqr.kalman_design`;
* ``bbtool compare``: the command in a new process on the paper's maneuver (state
  feedback, with the sweeps and the mismatch study; target 15 s).

``--phases`` also prints where one in-process ``compare_designs`` spends its time, per
design and phase (gains and loop, the single run, the sweep, the mismatch study).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent
for _path in (str(ROOT), str(HERE)):
    if _path not in sys.path:
        sys.path.insert(0, _path)

import numpy as np  # noqa: E402
from run import timed  # noqa: E402  (benchmarks/run.py: warm-up, then the repeats)
from scipy.integrate import solve_ivp  # noqa: E402
from scipy.linalg import solve_continuous_are  # noqa: E402

from bbtool.design.lqr import (  # noqa: E402
    DEFAULT_LQR_Q,
    DEFAULT_LQR_R,
    _coefficients,
    kalman_design,
    lqr_design,
)
from bbtool.design.riccati import pack, riccati_rate, unpack  # noqa: E402
from bbtool.paper.planning import NominalTrajectory  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--compare-repeats", type=int, default=1)
    parser.add_argument("--phases", action="store_true",
                        help="print the phases of one in-process compare_designs")
    args = parser.parse_args(argv)
    nominal = NominalTrajectory()
    design = lqr_design(nominal)
    coefficients = _coefficients(nominal, "lqr")
    Q, R = np.diag(DEFAULT_LQR_Q), DEFAULT_LQR_R
    F, g = coefficients(nominal.maneuver.t_f)
    span = (nominal.maneuver.t_f, design.riccati.t_settled)

    def are():
        solve_continuous_are(F.T, g.reshape(4, 1), Q, np.array([[R]]))

    def plain():
        def rate(t, p):
            Ft, gt = coefficients(t)
            return -pack(riccati_rate(unpack(p), Ft, gt, R, Q))

        solve_ivp(rate, span, pack(design.riccati.boundary), method="LSODA", rtol=1e-10,
                  atol=1e-10 * float(np.abs(design.riccati.boundary).max()))

    cases = {
        "baseline ARE": timed(are, args.repeats),
        "baseline solve_ivp": timed(plain, args.repeats),
        "TVLQR synthesis": timed(lambda: lqr_design(nominal), args.repeats),
        "Kalman-Bucy synthesis": timed(lambda: kalman_design(nominal), args.repeats),
    }
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    command = [sys.executable, "-m", "bbtool", "compare"]
    if args.compare_repeats > 0:  # 0: skip the (long) compare case
        cases["bbtool compare (new process)"] = timed(
            lambda: subprocess.run(command, check=True, capture_output=True, env=env),
            args.compare_repeats,
            warmup=False,
        )
    are_median = statistics.median(cases["baseline ARE"])
    ivp_median = statistics.median(cases["baseline solve_ivp"])
    print(f"{'case':32s} {'median':>10s} {'min-max':>21s} {'/ARE':>8s} {'/solve_ivp':>10s}")
    for name, times in cases.items():
        med = statistics.median(times)
        print(f"{name:32s} {1e3 * med:8.1f}ms {1e3 * min(times):9.1f}-{1e3 * max(times):7.1f}ms "
              f"{med / are_median:8.1f} {med / ivp_median:10.2f}")
    if args.phases:
        print_phases()
    return 0


def print_phases() -> None:
    """Seconds per design and phase of one ``compare_designs`` (state feedback)."""
    import time

    from bbtool.studies.compare import compare_designs
    from bbtool.studies.scenarios import Scenario

    begin = time.perf_counter()
    comparison = compare_designs(Scenario())
    total = time.perf_counter() - begin
    phases = list(next(iter(comparison.timings.values())))
    print(f"\n{'compare_designs phase':22s}" + "".join(f"{p:>10s}" for p in phases))
    for design, laps in comparison.timings.items():
        print(f"{design:22s}" + "".join(f"{laps[p]:9.2f}s" for p in phases))
    print(f"{'total (in process)':22s}{total:9.2f}s")


if __name__ == "__main__":
    raise SystemExit(main())
