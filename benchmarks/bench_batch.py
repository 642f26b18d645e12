"""Batch benchmark: the common verified step grid against single runs and per-member steps.

Run from the repository root::

    python benchmarks/bench_batch.py                        # 1,000 and 10,000 runs
    python benchmarks/bench_batch.py --runs 1000 --repeats 1
    python benchmarks/bench_batch.py --controller output

Cases, all timed in the same process (median over the repeats, after untimed warm-ups):

* ``single``: :func:`bbtool.loops.diagram.simulate` of one run of the scenario's closed loop
  (the fused loop through ``control.input_output_response``), median over
  ``--singles`` members -- the baseline: what a run costs without batching;
* ``grid``: :func:`bbtool.sim.batch.simulate_batch` of ``--runs`` initial states
  (default ``steps="grid"``: a common verified step grid);
* ``member``: the same batch with ``steps="member"`` (each member's own step control,
  the schedules evaluated at one time per member), ``--member-repeats`` times;
* ``blocks`` (with ``--blocks``): the grid path evaluating the loop's own blocks (the
  fused plan) instead of the in-place right-hand side of :mod:`bbtool.sim.inplace`,
  timed alternately with ``grid`` -- the ratio of the two is what the in-place
  right-hand side saves, measured under the same load;
* ``one grid`` (with ``--one-grid``): every member on the grid of the default pilots
  (:data:`bbtool.sim.grid.PILOT_DEVIATIONS`, passed as ``pilots=``), as before members
  near x*(t0) got the inner box's grid, timed alternately with ``grid``.

The runs start at x*(0) + (dr, 0, dtheta, 0) with dr, dtheta uniform in +-``--spread``
(inside the 1 m beam), 801 samples to t = 8 s (the scenario's).  Printed: median time,
time per run, the ratios, how many members failed a grid step, and the peak memory
traced by ``tracemalloc`` during one batch (per run, next to the 25.6 kB of the kept
states of a run), and whether the grid meets the target of 0.1 ms per run.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

#: The batch path's goal: 10,000 state-feedback runs at this wall time per run [ms].
TARGET_MS_PER_RUN = 0.1

CPU: dict[int, list[float]] = {}  # CPU seconds of each timed call, by id of its list


def timed(fn, repeats: int) -> list[float]:
    """Wall-clock seconds of ``repeats`` calls (their CPU seconds go to ``CPU[id(list)]``:
    on a shared machine the CPU time is what carries over)."""
    out, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        out.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    CPU[id(out)] = cpu
    return out


def alternately(cases: dict, repeats: int) -> dict[str, list[float]]:
    """:func:`timed` of each case, ``repeats`` rounds of one call of each in turn."""
    out = {name: [] for name in cases}
    cpu = {name: [] for name in cases}
    for _ in range(repeats):
        for name, fn in cases.items():
            one = timed(fn, 1)
            out[name] += one
            cpu[name] += CPU.pop(id(one))
    for name, times in out.items():
        CPU[id(times)] = cpu[name]
    return out


def cpu_median(times: list[float]) -> float:
    return statistics.median(CPU[id(times)])


def print_variant(what: str, this: str, times: list[float], runs: int, g: float, gc: float):
    """One alternately timed variant of the grid, against the grid's median ``g`` (wall)
    and ``gc`` (CPU) [s]."""
    v, vc = statistics.median(times), cpu_median(times)
    print(
        f"  {what}: median {v:.3f} s, {1e3 * v / runs:.4f} ms per run "
        f"(CPU {1e3 * vc / runs:.4f} ms); {this} is {v / g:.2f}x faster (CPU {vc / gc:.2f}x)"
    )


def peak_memory(fn) -> int:
    """Peak bytes traced while ``fn`` runs (numpy reports its buffers to tracemalloc)."""
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@contextlib.contextmanager
def blocks_only():
    """The batch's grid path with the loop's own blocks (no in-place right-hand side)."""
    from bbtool.sim import batch

    chosen = batch.batch_rhs
    batch.batch_rhs = lambda *args: None
    try:
        yield
    finally:
        batch.batch_rhs = chosen


def on_blocks(fn):
    def run():
        with blocks_only():
            fn()

    return run


def default_pilot_states(loop, nominal, T) -> np.ndarray:
    """The default pilots' states (:data:`bbtool.sim.grid.PILOT_DEVIATIONS` about x*(t0))."""
    from bbtool.sim.grid import PILOT_DEVIATIONS

    P = np.zeros((len(PILOT_DEVIATIONS), loop.nstates))
    P[:, :4] = nominal.state(float(T[0]))
    P[:, [0, 2]] += np.asarray(PILOT_DEVIATIONS)
    return P


def initial_states(loop, nominal, runs: int, spread: tuple[float, float], seed: int):
    from bbtool.sim.batch import batch_initial_states

    rng = np.random.default_rng(seed)
    x = np.tile(nominal.state(0.0), (runs, 1))
    x[:, 0] += rng.uniform(-spread[0], spread[0], runs)
    x[:, 2] += rng.uniform(-spread[1], spread[1], runs)
    return batch_initial_states(loop, nominal, x)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, nargs="+", default=[1000, 10_000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--member-repeats", type=int, default=1)
    parser.add_argument("--singles", type=int, default=7)
    parser.add_argument("--controller", choices=("state", "output"), default="state")
    parser.add_argument("--spread", type=float, nargs=2, default=None, metavar=("DR", "DTHETA"))
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--blocks", action="store_true",
                        help="also time the grid path on the loop's blocks, alternately")
    parser.add_argument("--one-grid", action="store_true",
                        help="also time every member on the default pilots' grid, alternately")
    args = parser.parse_args(argv)
    spread = tuple(args.spread or ((0.1, 0.1) if args.controller == "state" else (0.05, 0.05)))

    from bbtool.loops.diagram import simulate
    from bbtool.sim.batch import simulate_batch
    from bbtool.studies.scenarios import Scenario

    sc = Scenario(controller=args.controller)
    nominal = sc.nominal()
    loop = sc.loop(nominal)
    T = sc.timepts
    X0 = initial_states(loop, nominal, max(args.runs), spread, args.seed)

    simulate(loop, T, X0[0])  # warm-ups: imports, tables, the fused loop, the step grid
    simulate_batch(loop, T, X0[:8])
    simulate_batch(loop, T, X0[:8], steps="member")
    singles = [timed(lambda i=i: simulate(loop, T, X0[i]), 1) for i in range(args.singles)]
    single = statistics.median(t[0] for t in singles)
    single_cpu = statistics.median(CPU[id(t)][0] for t in singles)
    print(
        f"{args.controller}-feedback loop, {T.size} samples to t = {T[-1]:g} s, "
        f"r0 +-{spread[0]:g} m, theta0 +-{spread[1]:g} rad around x*(0); load average "
        f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs"
    )
    print(
        f"single   1 run   : median {1e3 * single:8.2f} ms over {args.singles} runs "
        f"(CPU {1e3 * single_cpu:.2f} ms)"
    )
    for runs in args.runs:
        X = X0[:runs]
        cases = {"grid": lambda X=X: simulate_batch(loop, T, X)}
        if args.blocks:
            cases["blocks"] = on_blocks(cases["grid"])
        if args.one_grid:
            P = default_pilot_states(loop, nominal, T)
            cases["one grid"] = lambda X=X, P=P: simulate_batch(loop, T, X, pilots=P)
        times = alternately(cases, args.repeats)
        grid = times["grid"]
        member = timed(lambda X=X: simulate_batch(loop, T, X, steps="member"), args.member_repeats)
        res = simulate_batch(loop, T, X)
        worst = max(
            float(np.nanmax(np.abs(simulate(loop, T, X[i]).states - res.states[i])))
            for i in range(3)
        )
        peak = {
            mode: peak_memory(lambda X=X, mode=mode: simulate_batch(loop, T, X, steps=mode))
            for mode in ("grid", "member")
        }
        g, m = statistics.median(grid), statistics.median(member)
        gc, mc = cpu_median(grid), cpu_median(member)
        print(
            f"grid   {runs:6d} runs: median {g:8.3f} s (min {min(grid):.3f}, max {max(grid):.3f})"
            f", {1e3 * g / runs:.4f} ms per run = single / {single * runs / g:.0f}"
        )
        print(
            f"member {runs:6d} runs: median {m:8.3f} s over {len(member)}, "
            f"{1e3 * m / runs:.4f} ms per run; grid is {m / g:.2f}x faster"
        )
        print(
            f"  CPU per run: grid {1e3 * gc / runs:.4f} ms, member {1e3 * mc / runs:.4f} ms "
            f"({mc / gc:.2f}x), single {1e3 * single_cpu:.2f} ms "
            f"(single / {single_cpu * runs / gc:.0f})"
        )
        grids = ", ".join(
            f"{np.count_nonzero(res.grid_index == k)} runs on {steps.size - 1} steps"
            for k, steps in enumerate(res.grids)
        )
        print(
            f"  grids: {grids}; {int(res.left_grid.sum())} members "
            f"({100 * res.left_grid.mean():.1f} %) failed a grid step, "
            f"{int(res.diverged.sum())} diverged; max |batch - single| over 3 runs {worst:.1e}"
        )
        variants = {"blocks": ("grid on the loop's blocks", "in place"),
                    "one grid": ("every member on the default pilots' grid",
                                 "the inner box's grid")}  # fmt: skip
        for name, (what, this) in variants.items():
            if name in times:
                print_variant(what, this, times[name], runs, g, gc)
        kept = res.states.nbytes / runs
        print(
            f"  peak traced memory per run: grid {peak['grid'] / runs / 1e3:.1f} kB, "
            f"member {peak['member'] / runs / 1e3:.1f} kB (kept states {kept / 1e3:.1f} kB)"
        )
        verdict = "met" if 1e3 * g / runs <= TARGET_MS_PER_RUN else "not met"
        print(f"  target {TARGET_MS_PER_RUN:g} ms per run on the grid: {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
