"""Compare two source trees of bbtool on the same benchmarks, alternately, in one run.

Run from anywhere::

    python benchmarks/compare_commits.py --base /path/to/old/tree --head . --rounds 5
    python benchmarks/compare_commits.py --base B --head H --only batch startup --rounds 3

Every measurement is a new Python process whose ``PYTHONPATH`` is the tree measured (the
worker checks that every ``bbtool`` module it imported comes from that tree), with
``MPLBACKEND=Agg`` and, unless set already, ``OMP_NUM_THREADS=1``.  In each
round every case runs once on each tree, base first in even rounds and head first in odd
ones, so that a machine whose load changes during the run (the 2 cores are shared)
affects both alike.  Printed per case: the median over the rounds of the wall-clock and
CPU (``time.process_time`` of the worker, or the children's user + system time of a
command) time for each tree, the ratio head / base of the medians, the median of each
round's head / base CPU ratio (``paired``) and the ratio of the least CPU times
(``least``).  On this shared virtual machine even the CPU time of a process grows with
the load (by up to 2x), so read the three ratios together; ``opcodes`` does not depend on
the load at all.

Cases (``--only``):

* ``batch``: :func:`bbtool.sim.batch.simulate_batch` of 10,000 state-feedback runs of
  Figure 4's loop (r0 +-0.1 m, theta0 +-0.1 rad around x*(0), 801 samples), after one
  untimed run of the same batch; ms per run (target <= 0.1).
* ``mc``: ``run_montecarlo`` of 2,000 noisy runs (m, J, JB 10 %, R 5 %, 1 mm noise every
  1 ms) in a warm process, after an untimed 4-run study: ms per run.
* ``mc_cli``: ``bbtool montecarlo --runs 10000 --vary m=10% J=10% JB=10% R=5%
  --noise-std 1e-3 --seed 1 --out F.csv`` and the same with ``--runs 2000``, as new
  processes (target 10 s for 10,000 on an idle machine); the difference of the two is the
  cost of 8,000 runs, the rest of the 2,000-run study its fixed cost.
* ``simulate``: ``simulate(loop, T, x0)`` of Figure 4 (state feedback) and of Figures 5-6
  (output feedback), each beside the python-control floor (the hand-written right-hand
  side of ``run.py`` as one ``nlsys`` through ``control.input_output_response``) and beside
  the fused system alone (``sim.fused.input_output_response`` in the old tree,
  ``simulate_fused`` in the new one, with the floor's arguments); 7 interleaved repeats in
  the worker, medians, and fused / floor (target <= 1.15).
* ``rhs``: one right-hand side of the fused loop (``plan.states_only()``'s update function),
  state and output feedback, against run.py's hand-written one, in microseconds.
* ``opcodes``: the bytecodes and Python calls of one such right-hand side (the table's
  "wall" and "CPU" columns hold them), counted by ``sys.settrace``: a measure of work that
  the machine's load does not change.
* ``startup``: ``bbtool plan``, ``bbtool rank`` and ``bbtool gains`` as new processes, and
  ``python -c "import numpy, scipy.integrate"`` for scale.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
VARY = ["m=10%", "J=10%", "JB=10%", "R=5%"]
COMMANDS = {
    "import numpy, scipy.integrate": ["-c", "import numpy, scipy.integrate"],
    "bbtool plan": ["-m", "bbtool", "plan", "--out", "{tmp}/plan.csv"],
    "bbtool rank": ["-m", "bbtool", "rank", "--out", "{tmp}/rank.csv"],
    "bbtool gains": ["-m", "bbtool", "gains", "--out", "{tmp}/gains.csv"],
}
MC_COMMAND = ["-m", "bbtool", "montecarlo", "--vary", *VARY, "--noise-std", "1e-3",
              "--seed", "1", "--out", "{tmp}/runs.csv"]  # fmt: skip
MC_CLI = {
    "bbtool montecarlo --runs 10000": [*MC_COMMAND, "--runs", "10000"],
    "bbtool montecarlo --runs 2000": [*MC_COMMAND, "--runs", "2000"],
}
WORKER_CASES = ("batch", "mc", "simulate", "rhs", "opcodes")
CASES = (*WORKER_CASES, "mc_cli", "startup")


# -- the worker: runs inside the tree measured -------------------------------------------
def _check_tree(tree: Path) -> None:
    """Fail unless every imported bbtool module comes from ``tree``."""
    for name, module in list(sys.modules.items()):
        if name.split(".")[0] == "bbtool" and getattr(module, "__file__", None):
            if not Path(module.__file__).resolve().is_relative_to(tree):
                raise SystemExit(f"{name} imported from {module.__file__}, not from {tree}")


def _clock(fn) -> tuple[float, float]:
    start, start_cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - start, time.process_time() - start_cpu


def _batch(out: dict) -> None:
    import numpy as np

    from bbtool.sim.batch import batch_initial_states, simulate_batch
    from bbtool.studies.scenarios import Scenario

    runs = 10_000
    sc = Scenario(controller="state")
    nominal = sc.nominal()
    loop = sc.loop(nominal)
    T = sc.timepts
    rng = np.random.default_rng(2024)
    x = np.tile(nominal.state(0.0), (runs, 1))
    x[:, 0] += rng.uniform(-0.1, 0.1, runs)
    x[:, 2] += rng.uniform(-0.1, 0.1, runs)
    X0 = batch_initial_states(loop, nominal, x)
    simulate_batch(loop, T, X0)  # warm-up: tables, the step grid
    wall, cpu = _clock(lambda: simulate_batch(loop, T, X0))
    out["batch 10,000 state-feedback runs [ms/run]"] = (1e3 * wall / runs, 1e3 * cpu / runs)


def _mc(out: dict) -> None:
    from bbtool.loops.rig import Rig
    from bbtool.studies.montecarlo import MonteCarlo, parse_spread, run_montecarlo
    from bbtool.studies.scenarios import Scenario

    spreads = tuple(parse_spread(s) for s in VARY)
    scenario = Scenario(rig=Rig(noise_std=1e-3, noise_dt=1e-3))
    run_montecarlo(MonteCarlo(scenario, runs=4, spreads=spreads, seed=1))  # warm-up
    runs = 2000
    wall, cpu = _clock(
        lambda: run_montecarlo(MonteCarlo(scenario, runs=runs, spreads=spreads, seed=1))
    )
    out["montecarlo 2,000 noisy runs, warm [ms/run]"] = (1e3 * wall / runs, 1e3 * cpu / runs)


def _fused_response():
    """The tree's function that runs a fused system with vectorized outputs."""
    from bbtool.sim import fused

    return getattr(fused, "simulate_fused", None) or fused.input_output_response


def _loop_and_baseline(controller: str):
    import run as bench  # benchmarks/run.py: the hand-written right-hand sides

    from bbtool.design.feedback import StateFeedback
    from bbtool.design.observer import ObserverGains
    from bbtool.loops.blocks import linearization_schedule
    from bbtool.loops.diagram import initial_state
    from bbtool.studies.scenarios import Scenario

    sc = Scenario(controller=controller)
    nominal = sc.nominal()
    loop = sc.loop(nominal)
    T = sc.timepts
    x0 = initial_state(loop, nominal, sc.plant_x0, sc.xhat0)
    feedback = StateFeedback(nominal, sc.poles, sc.design)
    if controller == "state":
        rhs, _ = bench.state_baseline(nominal, feedback, T, x0)
    else:
        observer = ObserverGains(nominal, sc.observer_poles, sc.design)
        entries = linearization_schedule(nominal)
        rhs, _ = bench.output_baseline(nominal, feedback, observer, entries, T, x0)
    return loop, T, x0, rhs, bench


def _simulate(out: dict, repeats: int = 7) -> None:
    from bbtool.loops.diagram import simulate
    from bbtool.sim.fused import fused

    respond = _fused_response()
    for controller, label in (("state", "Fig. 4"), ("output", "Fig. 5-6")):
        loop, T, x0, rhs, bench = _loop_and_baseline(controller)
        floor = bench.floor_run(rhs, loop.nstates, T, x0)
        system = fused(loop)
        event = bench.divergence_event()

        def alone(system=system, T=T, x0=x0, event=event, bench=bench):
            respond(system, T, 0, x0, evaluation_times=T, solve_ivp_method="RK45",
                    solve_ivp_kwargs={"rtol": bench.RTOL, "atol": bench.ATOL,
                                      "events": [event]})  # fmt: skip

        cases = {
            "simulate": lambda loop=loop, T=T, x0=x0: simulate(loop, T, x0),
            "fused alone": alone,
            "floor": floor,
        }
        samples = {name: [] for name in cases}
        for fn in cases.values():
            fn()
        for _ in range(repeats):
            for name, fn in cases.items():
                samples[name].append(_clock(fn))
        med = {name: tuple(statistics.median(s[i] for s in v) for i in (0, 1))
               for name, v in samples.items()}  # fmt: skip
        for name in cases:
            out[f"{controller} {label}: {name} [ms]"] = tuple(1e3 * v for v in med[name])
        for name in ("simulate", "fused alone"):
            out[f"{controller}: {name} / floor"] = tuple(
                med[name][i] / med["floor"][i] for i in (0, 1)
            )


def _rhs(out: dict, loops: int = 20000) -> None:
    import numpy as np

    from bbtool.sim.fused import fused

    for controller in ("state", "output"):
        loop, T, x0, rhs, _ = _loop_and_baseline(controller)
        system = fused(loop).plan.states_only()
        params = dict(system.params)
        u = np.zeros(system.ninputs)
        x = np.asarray(x0, dtype=float)
        times = np.linspace(0.01, 7.99, loops).tolist()  # no cache hit on a repeated t
        cases = {
            "fused": lambda t, f=system.updfcn, x=x, u=u, p=params: f(t, x, u, p),
            "hand-written": lambda t, f=rhs, x=x: f(t, x),
        }
        for name, fn in cases.items():
            fn(times[0])

            def many(fn=fn, times=times):
                for t in times:
                    fn(t)

            wall, cpu = _clock(many)
            out[f"{controller}: one right-hand side, {name} [us]"] = (
                1e6 * wall / loops,
                1e6 * cpu / loops,
            )


def _opcodes(out: dict, calls: int = 500) -> None:
    """Bytecodes and Python calls per right-hand side of the fused loop (as in ``rhs``),
    counted by a tracer: the same on a busy machine as on an idle one."""
    import numpy as np

    from bbtool.sim.fused import fused

    for controller in ("state", "output"):
        loop, _, x0, _, _ = _loop_and_baseline(controller)
        system = fused(loop).plan.states_only()
        params, u, x = dict(system.params), np.zeros(system.ninputs), np.asarray(x0, float)
        system.updfcn(0.5, x, u, params)
        counts = {"opcode": 0, "call": 0}

        def tracer(frame, event, arg, counts=counts):
            frame.f_trace_opcodes = True
            if event in counts:
                counts[event] += 1
            return tracer

        times = np.linspace(0.01, 7.99, calls).tolist()
        sys.settrace(tracer)
        for t in times:
            system.updfcn(t, x, u, params)
        sys.settrace(None)
        out[f"{controller}: bytecodes, Python calls per right-hand side"] = (
            counts["opcode"] / calls,
            counts["call"] / calls,
        )


def worker(case: str, tree: Path) -> None:
    sys.path.insert(1, str(HERE))  # run.py, after the tree on PYTHONPATH
    import bbtool

    _check_tree(tree)
    out: dict = {}
    {"batch": _batch, "mc": _mc, "simulate": _simulate, "rhs": _rhs, "opcodes": _opcodes}[case](out)
    _check_tree(tree)
    out["_file"] = (bbtool.__file__, "")
    print(json.dumps(out))


# -- the driver -------------------------------------------------------------------------
def _environment(tree: Path) -> dict:
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(tree))
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _command(argv: list[str], tree: Path) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as tmp:
        cpu = _children_cpu()
        start = time.perf_counter()
        subprocess.run([sys.executable, *(a.format(tmp=tmp) for a in argv)], env=_environment(tree),
                       cwd=tmp, check=True, stdout=subprocess.DEVNULL)  # fmt: skip
        return time.perf_counter() - start, _children_cpu() - cpu


def _commands(table: dict, tree: Path) -> dict:
    return {name: _command(argv, tree) for name, argv in table.items()}


def _in_worker(case: str, tree: Path) -> dict:
    done = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--worker", case, "--tree", str(tree)],
        env=_environment(tree), cwd=tree, capture_output=True, text=True,
    )  # fmt: skip
    if done.returncode:
        raise SystemExit(f"{case} on {tree} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def measure(case: str, tree: Path) -> dict:
    if case == "startup":
        return _commands(COMMANDS, tree)
    if case == "mc_cli":
        return _commands(MC_CLI, tree)
    return _in_worker(case, tree)


def _table(results: dict, trees) -> str:
    """Medians per tree, their ratio head / base, the median of the ratios of the rounds
    (head / base CPU within one round: the pairs ran side by side) and the ratio of the
    least CPU times (the rounds least disturbed by the machine's other jobs)."""
    lines = [f"{'measure':58s} {'base wall':>10s} {'head wall':>10s} {'ratio':>6s}   "
             f"{'base CPU':>10s} {'head CPU':>10s} {'ratio':>6s} {'paired':>6s} "
             f"{'least':>6s}  n"]  # fmt: skip
    for key in results["base"]:
        if key.startswith("_"):
            continue
        med = {}
        for side in trees:
            values = results[side][key]
            med[side] = [statistics.median(v[i] for v in values) for i in (0, 1)]
        ratio = [med["head"][i] / med["base"][i] if med["base"][i] else float("nan")
                 for i in (0, 1)]  # fmt: skip
        pairs = zip(results["base"][key], results["head"][key], strict=True)
        paired = statistics.median(h[1] / b[1] if b[1] else float("nan") for b, h in pairs)
        least = min(v[1] for v in results["head"][key]) / min(v[1] for v in results["base"][key])
        lines.append(
            f"{key:58s} {med['base'][0]:10.4g} {med['head'][0]:10.4g} {ratio[0]:6.2f}   "
            f"{med['base'][1]:10.4g} {med['head'][1]:10.4g} {ratio[1]:6.2f} {paired:6.2f} "
            f"{least:6.2f}  {len(results['base'][key])}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", type=Path, help="the old source tree (its root)")
    parser.add_argument("--head", type=Path, default=HERE.parent, help="default: this tree")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--only", nargs="+", choices=CASES, default=list(CASES))
    parser.add_argument("--json", type=Path, help="also write every sample to this file")
    parser.add_argument("--from-json", type=Path, help="print the tables of a --json file")
    parser.add_argument("--worker", choices=WORKER_CASES, help=argparse.SUPPRESS)
    parser.add_argument("--tree", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        worker(args.worker, args.tree.resolve())
        return 0
    if args.from_json:
        for case, results in json.loads(args.from_json.read_text()).items():
            print(f"\n== {case}")
            print(_table(results, ("base", "head")))
        return 0
    if args.base is None:
        parser.error("--base is required")
    trees = {"base": args.base.resolve(), "head": args.head.resolve()}
    results: dict = {}
    for case in args.only:
        results[case] = {"base": {}, "head": {}}
        for k in range(args.rounds):
            order = ("base", "head") if k % 2 == 0 else ("head", "base")
            for side in order:
                print(f"{case} round {k + 1}/{args.rounds} {side} (load "
                      f"{os.getloadavg()[0]:.1f})", file=sys.stderr, flush=True)  # fmt: skip
                for key, value in measure(case, trees[side]).items():
                    results[case][side].setdefault(key, []).append(value)
        print(
            f"\n== {case}: medians of {args.rounds} rounds; load average "
            f"{os.getloadavg()[0]:.1f}; base {trees['base']}, head {trees['head']}"
        )
        print(_table(results[case], trees), flush=True)
        if args.json:
            args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
