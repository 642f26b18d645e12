"""bbtool benchmarks: median wall-clock time of each case and its ratio to a baseline.

Run from the repository root::

    python benchmarks/run.py                 # every case, 7 repeats each
    python benchmarks/run.py --repeats 3     # quicker
    python benchmarks/run.py --only state batch --json

Each case is timed ``--repeats`` times after one untimed warm-up call (imports, caches,
table construction are set-up, not timed); the table shows the median, min-max and the
ratio to its baseline *measured in the same run*:

* ``baseline``: a hand-written, monolithic ``scipy.integrate.solve_ivp`` of the same
  closed loop (same RK45 solver, rtol 1e-8, atol 1e-10, the same 801 evaluation times
  and divergence event), written for speed with plain floats; it reads the nominal and
  the gains from the same verified tables (``Schedule.__call__``), and computes the
  output columns (tau, nominal) afterwards, vectorized.
* ``interconnected``: the design's path, ``simulate(loop, fast=False)``: the
  ``control.interconnect`` loop through ``control.input_output_response``.
* ``fused``: ``simulate(loop)``: :func:`bbtool.sim.fused.fuse` of the same loop (one
  ``ct.nlsys``), through ``input_output_response``.
* ``floor``: the baseline's own right-hand side wrapped as a ``ct.nlsys`` (outputs =
  states) through ``input_output_response``: the least any ``nlsys`` path can cost,
  i.e. the price of ``input_output_response`` itself.  The row ``fused against floor``
  is the fused row's ratio to it (target 1.15: bbtool's own overhead; note that
  ``simulate`` also evaluates the run at its summary times, 916 samples against the
  floor's 801, and checks the full divergence criterion).

Cases with an absolute target (exact planner, Silverman-Meadows report, batch, reproduce)
show the ratio to that target.  Targets are those of the performance issue, for a
2-core machine.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent
for _path in (str(ROOT), str(HERE)):  # "python benchmarks/run.py" without installing
    if _path not in sys.path:
        sys.path.insert(0, _path)

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

RTOL, ATOL = 1e-8, 1e-10


@dataclass
class Row:
    name: str
    times: list = field(default_factory=list)
    baseline: str | None = None  # name of the row this one is compared with
    target: float | None = None  # ratio target (with baseline) or seconds (without)
    note: str = ""
    skipped: str | None = None

    @property
    def median(self) -> float:
        return statistics.median(self.times)


def interleaved(fns: dict, repeats: int) -> dict[str, list[float]]:
    """Time several functions round-robin (one warm-up each), so that a machine whose load
    changes during the benchmark (other jobs on the 2 cores) affects them alike."""
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return times


def timed(fn, repeats: int, warmup: bool = True) -> list[float]:
    if warmup:
        fn()
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


# -- hand-written baselines ---------------------------------------------------------------
def divergence_event(theta_limit: float = math.pi / 2):
    isfinite = math.isfinite

    def event(t, y):
        r, rd, th, thd = y[:4].tolist()
        if not (isfinite(r) and isfinite(rd) and isfinite(th) and isfinite(thd)):
            return -1.0
        return theta_limit - abs(th)

    event.terminal = True
    event.direction = 0
    return event


def state_baseline(nominal, feedback, timepts, x0):
    """Section 4.1 closed loop as one plain-float function; returns a run() closure."""
    ns, ks = nominal.schedule, feedback.schedule
    p = nominal.plant
    m, g, M, JJ = p.m, p.g, p.translational_inertia, p.J + p.J_B
    mg = m * g
    sin, cos = math.sin, math.cos

    def rhs(t, x):
        r, rd, th, thd = x.tolist()
        rr, rrd, thr, thdr, taur = ns(t).tolist()
        k1, k2, k3, k4 = ks(t).tolist()
        tau = taur - k1 * (r - rr) - k2 * (rd - rrd) - k3 * (th - thr) - k4 * (thd - thdr)
        return [
            rd,
            (m * r * thd * thd - mg * sin(th)) / M,
            thd,
            (tau - 2.0 * m * r * rd * thd - mg * r * cos(th)) / (m * r * r + JJ),
        ]

    event = divergence_event()
    y0 = np.asarray(x0, dtype=float)

    def run():
        sol = solve_ivp(
            rhs, (timepts[0], timepts[-1]), y0, method="RK45", rtol=RTOL, atol=ATOL,
            t_eval=timepts, events=[event],
        )  # fmt: skip
        ref = ns.values(sol.t)
        k = ks.values(sol.t)
        tau = ref[:, 4] - np.einsum("nk,kn->n", k, sol.y - ref[:, :4].T)
        return sol, np.vstack([sol.y, tau, ref.T])

    return rhs, run


def output_baseline(nominal, feedback, observer, entries, timepts, x0):
    """Section 4.2 closed loop (plant + observer) as one plain-float function."""
    ns, ks, hs, es = nominal.schedule, feedback.schedule, observer.schedule, entries
    p = nominal.plant
    m, g, M, JJ = p.m, p.g, p.translational_inertia, p.J + p.J_B
    mg = m * g
    sin, cos = math.sin, math.cos

    def rhs(t, x):
        r, rd, th, thd, e0, e1, e2, e3 = x.tolist()
        rr, rrd, thr, thdr, taur = ns(t).tolist()
        k1, k2, k3, k4 = ks(t).tolist()
        h1, h2, h3, h4 = hs(t).tolist()
        a21, a23, a24, a41, a42, a43, a44, b4 = es(t).tolist()
        tau = taur - k1 * e0 - k2 * e1 - k3 * e2 - k4 * e3
        innovation = r - rr - e0
        return [
            rd,
            (m * r * thd * thd - mg * sin(th)) / M,
            thd,
            (tau - 2.0 * m * r * rd * thd - mg * r * cos(th)) / (m * r * r + JJ),
            e1 + h1 * innovation,
            a21 * e0 + a23 * e2 + a24 * e3 + h2 * innovation,
            e3 + h3 * innovation,
            a41 * e0 + a42 * e1 + a43 * e2 + a44 * e3 + b4 * (tau - taur) + h4 * innovation,
        ]

    event = divergence_event()
    y0 = np.asarray(x0, dtype=float)

    def run():
        sol = solve_ivp(
            rhs, (timepts[0], timepts[-1]), y0, method="RK45", rtol=RTOL, atol=ATOL,
            t_eval=timepts, events=[event],
        )  # fmt: skip
        ref = ns.values(sol.t)
        k = ks.values(sol.t)
        tau = ref[:, 4] - np.einsum("nk,kn->n", k, sol.y[4:])
        return sol, np.vstack([sol.y[:4], tau, ref.T, ref[:, :4].T + sol.y[4:]])

    return rhs, run


def floor_run(rhs, nstates, timepts, x0):
    """The baseline's right-hand side as a ct.nlsys through input_output_response."""
    import control as ct

    names = [f"x{i}" for i in range(nstates)]
    system = ct.nlsys(lambda t, x, u, params: rhs(t, x), None, inputs=0, states=names)
    event = divergence_event()

    def run():
        return ct.input_output_response(
            system, timepts, 0, x0, evaluation_times=timepts, solve_ivp_method="RK45",
            solve_ivp_kwargs={"rtol": RTOL, "atol": ATOL, "events": [event]},
        )  # fmt: skip

    return run


# -- cases --------------------------------------------------------------------------------
def closed_loop_cases(controller: str, repeats: int, checks: dict) -> list[Row]:
    from bbtool.design.feedback import StateFeedback
    from bbtool.design.observer import ObserverGains
    from bbtool.loops.blocks import linearization_schedule
    from bbtool.loops.diagram import initial_state, simulate
    from bbtool.sim.fused import fuse
    from bbtool.studies.scenarios import Scenario

    sc = Scenario(controller=controller)
    nominal = sc.nominal()
    loop = sc.loop(nominal)
    T = sc.timepts
    x0 = initial_state(loop, nominal, sc.plant_x0, sc.xhat0)
    feedback = StateFeedback(nominal, sc.poles, sc.design)
    if controller == "state":
        rhs, base = state_baseline(nominal, feedback, T, x0)
    else:
        observer = ObserverGains(nominal, sc.observer_poles, sc.design)
        rhs, base = output_baseline(
            nominal, feedback, observer, linearization_schedule(nominal), T, x0
        )
    floor = floor_run(rhs, loop.nstates, T, x0)

    # agreement of the paths (printed with the table)
    ref = simulate(loop, T, x0, fast=False)
    fast_resp = simulate(loop, T, x0)
    fused_resp = simulate(fuse(loop), T, x0, fast=False)
    _, base_out = base()
    checks[f"{controller}: max |fused - interconnected| (outputs)"] = float(
        max(np.abs(fast_resp.outputs - ref.outputs).max(),
            np.abs(fused_resp.outputs - ref.outputs).max())
    )  # fmt: skip
    checks[f"{controller}: max |baseline - interconnected| (outputs)"] = float(
        np.abs(base_out - ref.outputs).max()
    )

    prefix = f"{controller} feedback"
    label = "Fig. 4" if controller == "state" else "Fig. 5-6"
    base_name = f"{prefix}: baseline solve_ivp"
    times = interleaved(
        {
            "baseline": base,
            "interconnected": lambda: simulate(loop, T, x0, fast=False),
            "fused": lambda: simulate(loop, T, x0),
            "floor": floor,
        },
        repeats,
    )
    return [
        Row(base_name, times["baseline"], note=f"{label}, plain floats"),
        Row(
            f"{prefix}: interconnected",
            times["interconnected"],
            baseline=base_name,
            target=2.5,
            note="design path: interconnect + input_output_response",
        ),
        Row(
            f"{prefix}: fused (default)",
            times["fused"],
            baseline=base_name,
            target=1.3,
            note="bbtool.sim.fused.fuse + input_output_response",
        ),
        Row(
            f"{prefix}: floor nlsys",
            times["floor"],
            baseline=base_name,
            note="baseline RHS as ct.nlsys: input_output_response's own cost",
        ),
        Row(
            f"{prefix}: fused against floor",
            times["fused"],
            baseline=f"{prefix}: floor nlsys",
            target=1.15,
            note="the fused row again: bbtool's own cost over input_output_response",
        ),
    ]


def batch_cases(repeats: int, checks: dict, runs: int = 1000) -> list[Row]:
    from bbtool.design.feedback import StateFeedback
    from bbtool.loops.diagram import simulate
    from bbtool.sim.batch import batch_initial_states, simulate_batch
    from bbtool.studies.scenarios import Scenario

    rows = []
    # deviations inside the 1 m beam (r*(0) = 0.8 m): r0 +-0.1 m, theta0 +-0.1 rad
    for controller, spread in (("state", (0.1, 0.1)), ("output", (0.05, 0.05))):
        sc = Scenario(controller=controller)
        nominal = sc.nominal()
        loop = sc.loop(nominal)
        T = sc.timepts
        rng = np.random.default_rng(2024)
        x = np.tile(nominal.state(0.0), (runs, 1))
        x[:, 0] += rng.uniform(-spread[0], spread[0], runs)
        x[:, 2] += rng.uniform(-spread[1], spread[1], runs)
        X0 = batch_initial_states(loop, nominal, x)
        res = simulate_batch(loop, T, X0)
        worst = 0.0
        for i in range(5):
            single = simulate(loop, T, X0[i])
            n = single.states.shape[1]
            worst = max(worst, float(np.nanmax(np.abs(single.states - res.states[i][:, :n]))))
        checks[f"batch {controller}: max |batch - single| over 5 members"] = worst
        checks[f"batch {controller}: diverged members"] = int(res.diverged.sum())
        checks[f"batch {controller}: members that failed a grid step"] = int(res.left_grid.sum())
        name = f"batch {runs} {controller}-feedback runs"
        times = interleaved(
            {
                "grid": lambda loop=loop, T=T, X0=X0: simulate_batch(loop, T, X0),
                "member": lambda loop=loop, T=T, X0=X0: simulate_batch(
                    loop, T, X0, steps="member"
                ),
            },
            max(1, repeats // 2),
        )
        rows.append(
            Row(
                name,
                times["grid"],
                target=2.0 if controller == "state" else None,
                note=f"801 samples, r0 +-{spread[0]:g} m, theta0 +-{spread[1]:g} rad around "
                f"x*(0); common grid of {res.grid.size - 1} steps, "
                f"{int(res.left_grid.sum())} members refined a grid step",
            )
        )
        rows.append(
            Row(
                f"{name}, steps='member'",
                times["member"],
                baseline=name,
                note=f"each member's own step control (the grid run: {res.attempts} rounds)",
            )
        )
        if controller == "state":
            feedback = StateFeedback(nominal, sc.poles, sc.design)
            sample = []
            for i in range(10):
                _, base = state_baseline(nominal, feedback, T, X0[i])
                sample.extend(timed(base, 1, warmup=False))
            est = statistics.median(sample) * runs
            rows.append(
                Row(
                    f"{runs} x baseline solve_ivp (estimated)",
                    [est],
                    note=f"median of 10 single runs x {runs}",
                )
            )
            grid_row = rows[-3]
            grid_row.note += f"; {statistics.median(grid_row.times) / est:.3f} x the estimate"
    return rows


def _sweep_on_two_processes(scenario, r0, theta0):
    """The sweep on a pool of two worker processes (chunks of half the grid each)."""
    from concurrent.futures import ProcessPoolExecutor

    from bbtool.studies.distributed import RunOptions
    from bbtool.studies.sweep import run_sweep

    with ProcessPoolExecutor(max_workers=2) as pool:
        half = -(-(r0.size * theta0.size) // 2)
        return run_sweep(scenario, r0, theta0, options=RunOptions(chunk_size=half, executor=pool))


def sweep_cases(repeats: int, checks: dict) -> list[Row]:
    from bbtool.studies.scenarios import Scenario
    from bbtool.studies.sweep import grid_axis, run_sweep

    rows = []
    sc = Scenario()
    for n in (32, 64):
        r0, th0 = grid_axis(-0.6, 0.6, n, "r0"), grid_axis(-0.8, 0.8, n, "theta0")
        times = interleaved(
            {
                "one": lambda r0=r0, th0=th0: run_sweep(sc, r0, th0),
                "two": lambda r0=r0, th0=th0: _sweep_on_two_processes(sc, r0, th0),
            },
            max(1, repeats // 2),
        )
        one, two = times["one"], times["two"]
        rows.append(Row(f"sweep {n * n} runs, 1 process", one, note="state feedback"))
        rows.append(
            Row(
                f"sweep {n * n} runs, 2 processes",
                two,
                baseline=f"sweep {n * n} runs, 1 process",
                note="forked workers; ratio < 1 means it pays",
            )
        )
    return rows


def silverman_case(repeats: int) -> list[Row]:
    from bbtool.paper.ltv import BallBeamLTV
    from bbtool.paper.planning import NominalTrajectory
    from bbtool.paper.silverman import controllability_report, observability_report

    model = BallBeamLTV(NominalTrajectory())
    t = np.linspace(0.0, 8.0, 1000)

    def both():
        controllability_report(model, t)
        observability_report(model, t)

    return [
        Row(
            "Silverman-Meadows reports, 1000 t",
            timed(both, repeats),
            target=0.5,
            note="controllability + observability",
        )
    ]


def exact_case(repeats: int) -> list[Row]:
    name = "exact planner eq. (4)"
    if (importlib.util.find_spec("bbtool.paper.exact") is None
            or not (HERE / "bench_exact.py").exists()):
        return [Row(name,
                    skipped="bbtool/paper/exact.py or benchmarks/bench_exact.py not available")]
    try:
        bench_exact = importlib.import_module("bench_exact")
        result = bench_exact.run(repeats=repeats)
    except Exception as exc:  # noqa: BLE001 - report, do not abort the other cases
        return [Row(name, skipped=f"bench_exact.run failed: {type(exc).__name__}: {exc}")]
    times = result.get("times") if isinstance(result, dict) else None
    if not times and isinstance(result, dict):
        times = [result[k] for k in ("median", "median_s", "seconds") if k in result][:1]
    if not times:
        return [Row(name, skipped=f"bench_exact.run returned no times: {result!r}")]
    extra = {k: v for k, v in result.items() if k not in ("times",)}
    return [Row(name, list(map(float, times)), target=0.5, note=f"bench_exact: {extra}")]


def reproduce_case(repeats: int) -> list[Row]:
    name = "bbtool reproduce (new process)"
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT))
    probe = subprocess.run(
        [sys.executable, "-m", "bbtool", "reproduce", "--help"],
        capture_output=True, text=True, env=env, cwd=ROOT,
    )  # fmt: skip
    if probe.returncode != 0:
        return [Row(name, skipped="not available ('bbtool reproduce --help' fails)")]
    times = []
    for _ in range(max(1, min(3, repeats))):
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            done = subprocess.run(
                [sys.executable, "-m", "bbtool", "reproduce", "--out", out],
                capture_output=True, text=True, env=env, cwd=ROOT,
            )  # fmt: skip
            times.append(time.perf_counter() - start)
        if done.returncode != 0:
            last = (done.stderr.strip().splitlines() or ["?"])[-1]
            return [Row(name, skipped=f"failed with status {done.returncode}: {last}")]
    return [Row(name, times, target=10.0, note="wall clock incl. interpreter start")]


CASES = {
    "state": lambda r, c: closed_loop_cases("state", r, c),
    "output": lambda r, c: closed_loop_cases("output", r, c),
    "exact": lambda r, c: exact_case(r),
    "silverman": lambda r, c: silverman_case(r),
    "batch": batch_cases,
    "sweep": sweep_cases,
    "reproduce": lambda r, c: reproduce_case(r),
}


def _fmt(seconds: float) -> str:
    return f"{seconds * 1e3:9.1f} ms" if seconds < 10 else f"{seconds:9.2f} s "


def report(rows: list[Row], checks: dict) -> str:
    by_name = {row.name: row for row in rows}
    lines = [
        f"{'case':44s} {'median':>12s} {'min - max':>23s} {'ratio':>8s} {'target':>8s}  note",
        "-" * 120,
    ]
    for row in rows:
        if row.skipped:
            lines.append(f"{row.name:44s} {'skipped':>12s} {'':23s} {'':8s} {'':8s}  {row.skipped}")
            continue
        span = f"{_fmt(min(row.times)).strip()} - {_fmt(max(row.times)).strip()}"
        ratio, target, status = "", "", ""
        if row.baseline is not None:
            r = row.median / by_name[row.baseline].median
            ratio = f"{r:.2f}x"
            if row.target is not None:
                target = f"<={row.target:g}x"
                status = " ok" if r <= row.target else " MISS"
        elif row.target is not None:
            r = row.median / row.target
            ratio = f"{r:.2f}"
            target = f"{row.target:g} s"
            status = " ok" if r <= 1 else " MISS"
        lines.append(
            f"{row.name:44s} {_fmt(row.median):>12s} {span:>23s} {ratio:>8s} {target:>8s}"
            f"{status:5s} {row.note}"
        )
    if checks:
        lines.append("")
        lines.append("agreement checks:")
        for key, value in checks.items():
            lines.append(f"  {key:62s} {value:.3g}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per case (default 7)")
    parser.add_argument("--only", nargs="+", choices=list(CASES), help="run only these cases")
    parser.add_argument("--json", action="store_true", help="also print the rows as JSON")
    args = parser.parse_args(argv)
    rows: list[Row] = []
    checks: dict = {}
    for key in args.only or list(CASES):
        print(f"running {key} ...", file=sys.stderr, flush=True)
        rows.extend(CASES[key](max(1, args.repeats), checks))
    print(f"bbtool benchmarks: {args.repeats} repeats, median; {os.cpu_count()} cpus; "
          f"load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    print(report(rows, checks))
    if args.json:
        print(
            json.dumps(
                [
                    {"case": r.name, "times": r.times, "baseline": r.baseline,
                     "target": r.target, "skipped": r.skipped, "note": r.note}
                    for r in rows
                ],
                indent=1,
            )
        )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
