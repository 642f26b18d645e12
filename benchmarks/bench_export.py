"""Benchmark of one step of the exported C controller against the Python sampled controller.

    python benchmarks/bench_export.py [--repeats N] [--maneuvers M]

For each design the export (``bbtool export``) in both forms, tables at Ts and piecewise
polynomials, in double and in single precision, is compiled with ``cc -O2`` into a small
timing program that runs the whole maneuver (every sample, then 100 samples of the rest
row) ``--maneuvers`` times and prints its time per ``bb_step`` [ns]; the baseline,
measured in the same run, is the Python sampled controller's step
(:meth:`bbtool.loops.sampled.SampledLaw.tick` on plain floats, the step of ``bbtool simulate
--sample-time``) over the same samples.  Each is the median of ``--repeats`` runs, taken
round-robin so that the load of the shared cores affects all alike; ``ratio`` is the
Python step's time over the double-precision tables' ``bb_step``.  Needs a C compiler.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bbtool.design.lqr import KalmanWeights  # noqa: E402
from bbtool.files.export import C_HEADER, c_source, controller_export, tick_times  # noqa: E402
from bbtool.loops.rig import Rig  # noqa: E402
from bbtool.loops.sampled import SampledLaw, sampled_initial_state  # noqa: E402
from bbtool.studies.scenarios import Scenario  # noqa: E402

TS = 0.01

TIMER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "bbtool_controller.h"
int main(int argc, char **argv)
{
    long maneuvers = atol(argv[1]), m;
    unsigned long k, steps = BB_SAMPLES + 100;
    double ctx[BB_CONTEXT_DOUBLES];
    bb_real y[4] = {0.81, 0.01, 0.02, 0.0}, sum = 0;
    struct timespec a, b;
    (void)argc;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (m = 0; m < maneuvers; m++) {
        bb_init(ctx);
        for (k = 0; k < steps; k++) {
            y[0] += (bb_real)1e-9;  /* the input changes: nothing to hoist */
            sum += bb_step(ctx, y);
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    printf("%.3f %g\n", ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec))
           / ((double)maneuvers * steps), (double)sum);
    return 0;
}
"""

CASES = {
    "state, paper": Scenario("state"),
    "state, lqr": Scenario("state", design="lqr"),
    "output + integral": Scenario("output", integral_pole=-3.0),
    # the rig guide's goal firmware (r and theta, disturbance observer, delay 1) with the
    # actuator's rounding: tables only (its observer gains exist at the ticks)
    "firmware, lqr": Scenario(
        "output", design="lqr", measure=("r", "theta"), disturbance_observer=True,
        kalman_weights=KalmanWeights(v=(0.1, 0.03)), rig=Rig(delay=1, tau_resolution=1e-3),
    ),
}


def python_step_ns(scenario, law: SampledLaw, times) -> float:
    """ns per SampledLaw.tick over the samples (plain floats, as simulate_sampled); the
    firmware loop: SampledLaw.step on a batch of one (as simulate_sampled runs it)."""
    if law.extended:
        X = sampled_initial_state(scenario, law)[:, None]
        table = law.observer_table(TS, scenario.t_end) if law.observing else None
        start = time.perf_counter()
        for k, t in enumerate(times):
            law.step(k, t, TS, X, 0.0, 0.0, None if table is None else table[k])
        return (time.perf_counter() - start) / len(times) * 1e9
    x = list(scenario.plant_x0)
    xd = [0.0, 0.0, 0.0, 0.0] if law.output else None
    z = 0.0 if law.integral else None
    start = time.perf_counter()
    for t in times:
        law.tick(t, TS, x, xd, z, 0.0)
    return (time.perf_counter() - start) / len(times) * 1e9


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--maneuvers", type=int, default=2000)
    args = parser.parse_args(argv)
    cc = shutil.which("cc")
    if cc is None:
        print("no C compiler ('cc'): nothing to time")
        return 0
    variants = [(form, single) for form in ("table", "polynomial") for single in (False, True)]
    print(f"{'design':18s} " + " ".join(f"{f[:5] + (' f32' if s else ' f64'):>10s}"
                                        for f, s in variants)
          + f" {'Python tick':>12s} {'ratio':>6s}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, scenario in CASES.items():
            base = controller_export(scenario, TS)
            programs = {}
            for form, single in variants:
                if form == "polynomial" and not base.polynomials:
                    continue  # no polynomial form (the firmware's observer)
                export = dataclasses.replace(base, form=form)
                directory = Path(tmp) / f"{len(programs)}_{name.replace(' ', '_')}"
                directory.mkdir()
                header, source = c_source(export, single=single)
                (directory / C_HEADER).write_text(header)
                (directory / "bbtool_controller.c").write_text(source)
                (directory / "timer.c").write_text(TIMER)
                program = directory / "timer"
                subprocess.run([cc, "-std=c99", "-O2", "-o", str(program),
                                str(directory / "timer.c"),
                                str(directory / "bbtool_controller.c"), "-lm"], check=True)
                programs[form, single] = program
            law = SampledLaw(scenario)
            times = tick_times(TS, scenario.t_end).tolist()
            c_ns = {variant: [] for variant in programs}
            py_ns = []
            python_step_ns(scenario, law, times)  # warm-up (the tables' caches)
            for _ in range(args.repeats):
                for variant in programs:
                    run = subprocess.run([str(programs[variant]), str(args.maneuvers)],
                                         check=True, capture_output=True, text=True)
                    c_ns[variant].append(float(run.stdout.split()[0]))
                py_ns.append(python_step_ns(scenario, law, times))
            medians = [statistics.median(c_ns[variant]) if variant in programs else None
                       for variant in variants]
            py = statistics.median(py_ns)
            print(f"{name:18s} " + " ".join(f"{m:8.1f}ns" if m is not None else f"{'-':>10s}"
                                            for m in medians)
                  + f" {py / 1e3:10.1f}us {py / medians[0]:6.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
