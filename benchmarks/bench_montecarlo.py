"""Monte Carlo benchmark: runs with mismatch and noise against today's noiseless batch.

Run from the repository root::

    python benchmarks/bench_montecarlo.py                 # 10,000 runs, 3 repeats
    python benchmarks/bench_montecarlo.py --runs 1000 --repeats 1

Two cases, timed in the same process (median over the repeats, after an untimed
warm-up on a few runs):

* ``baseline``: :func:`bbtool.sim.batch.simulate_batch` of the state-feedback loop of
  Figure 4 from ``--runs`` initial states (the noiseless batch: adaptive RK45, no
  inputs, the design plant), as ``bbtool sweep`` runs it;
* ``montecarlo``: :func:`bbtool.studies.montecarlo.run_montecarlo` of the same loop on ``--runs``
  rigs with ``m=10% J=10% JB=10% R=5%`` and 1 mm of measurement noise every 1 ms, in
  chunks of ``--chunk-size`` runs (RK4 on the noise grid, 8,000 steps of 4 stages, the
  in-place rig right-hand side; the noise streamed, r(t) of every run kept);
* ``sampled`` (with ``--sample-time TS``): the same study with the sampled-data
  controller at period TS (:func:`bbtool.loops.sampled.simulate_sampled_batch`: the discrete
  law at the ticks, the plant by RK4 on 1 ms substeps);
* ``output_sampled`` and ``rig_output`` (with ``--rig``): the output-feedback study of
  today (paper design, r measured, sampled at ``--sample-time``, default 10 ms) and the
  rig's firmware (:mod:`bbtool.design.rig_observer`: design lqr, r and theta measured, the
  disturbance observer, a delay of one sample, a 4096-count encoder), the same spreads
  and noise, t_end 12 s; their per-run ratio is printed too;
* ``rhs_floor`` (with ``--floor``): the rig loop's right-hand side alone
  (:class:`bbtool.sim.inplace.InPlaceRHS`), evaluated 4 x (number of noise intervals) times on
  batches of the chunk size, as many batches as the study has chunks: the cost no
  integrator on the noise grid can go below.

Printed: the median wall-clock and CPU (process) time of each, the cost per run and the
ratio of the per-run costs, and the peak resident memory of the process.  On a shared
machine the CPU time is the steadier figure.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--noise-dt", type=float, default=1e-3)
    parser.add_argument("--chunk-size", type=int, default=None)
    parser.add_argument("--sample-time", type=float, default=None)
    parser.add_argument("--floor", action="store_true")
    parser.add_argument("--rig", action="store_true")
    args = parser.parse_args(argv)

    import bbtool as bb
    from bbtool.loops.rig import Rig
    from bbtool.sim.batch import batch_initial_states, simulate_batch
    from bbtool.studies.montecarlo import CHUNK_SIZE, MonteCarlo, parse_spread, run_montecarlo

    nominal = bb.NominalTrajectory()
    loop = bb.state_feedback_loop(nominal)
    rng = np.random.default_rng(0)
    x0 = np.tile([0.9, 0.0, 0.1, 0.0], (args.runs, 1))
    x0[:, 0] += rng.uniform(-0.05, 0.05, args.runs)
    X0 = batch_initial_states(loop, nominal, x0)
    T = np.linspace(0, 8, 801)

    spreads = tuple(parse_spread(s) for s in ("m=10%", "J=10%", "JB=10%", "R=5%"))
    scenario = bb.Scenario(rig=Rig(noise_std=1e-3, noise_dt=args.noise_dt))

    def baseline():
        simulate_batch(loop, T, X0)

    chunk = args.chunk_size or CHUNK_SIZE

    def montecarlo():
        run_montecarlo(
            MonteCarlo(scenario, runs=args.runs, spreads=spreads, seed=1, chunk_size=chunk)
        )

    def sampled():
        run_montecarlo(
            MonteCarlo(scenario, runs=args.runs, spreads=spreads, seed=1, chunk_size=chunk,
                       sample_time=args.sample_time)
        )

    def rhs_floor():
        from bbtool.loops.diagram import initial_state
        from bbtool.loops.rig import rig_loop
        from bbtool.sim.fused import fused
        from bbtool.sim.inplace import in_place_rhs
        from bbtool.studies.montecarlo import _designs

        study = MonteCarlo(scenario, runs=args.runs, spreads=spreads, seed=1)
        rig_nominal = scenario.nominal()
        rig = rig_loop(rig_nominal, study.rig, "state", *_designs(scenario, rig_nominal))
        plan = fused(rig).plan
        params = plan.loop.params
        state = initial_state(rig, rig_nominal, scenario.plant_x0)
        steps = int(round(8.0 / args.noise_dt))
        for lo in range(0, args.runs, chunk):
            size = min(chunk, args.runs - lo)
            members = {**params, **study.plants(np.arange(lo, lo + size))}
            rhs = in_place_rhs(plan, members, size)
            Y = np.repeat(state[:, None], size, axis=1)
            out, u = np.empty_like(Y), np.zeros((2, size))
            for i in range(4 * steps):
                rhs(i * 0.25 * args.noise_dt, Y, u, out)

    from bbtool.design.lqr import KalmanWeights

    rig_ts = args.sample_time or 0.01
    output_scenario = bb.Scenario(controller="output", t_end=12.0,
                                  rig=Rig(noise_std=1e-3, noise_dt=args.noise_dt))
    firmware_scenario = bb.Scenario(
        controller="output", design="lqr", measure=("r", "theta"), disturbance_observer=True,
        kalman_weights=KalmanWeights(v=(0.1, 0.03)), t_end=12.0,
        rig=Rig(noise_std=1e-3, noise_dt=args.noise_dt, delay=1,
                angle_resolution=0.0015339808),
    )

    def output_sampled():
        run_montecarlo(MonteCarlo(output_scenario, runs=args.runs, spreads=spreads, seed=1,
                                  chunk_size=chunk, sample_time=rig_ts))

    def rig_output():
        run_montecarlo(MonteCarlo(firmware_scenario, runs=args.runs, spreads=spreads, seed=1,
                                  chunk_size=chunk, sample_time=rig_ts))

    cases = [("baseline", baseline), ("montecarlo", montecarlo)]
    if args.rig:
        cases += [("output_sampled", output_sampled), ("rig_output", rig_output)]
    if args.sample_time is not None:
        cases.append(("sampled", sampled))
    if args.floor:
        cases.append(("rhs_floor", rhs_floor))
    simulate_batch(loop, T, X0[:8])  # warm-up
    run_montecarlo(MonteCarlo(scenario, runs=4, spreads=spreads, seed=1))
    times = {name: [] for name, _ in cases}
    cpu = {name: [] for name, _ in cases}
    for _ in range(args.repeats):
        for name, fn in cases:
            start, start_cpu = time.perf_counter(), time.process_time()
            fn()
            times[name].append(time.perf_counter() - start)
            cpu[name].append(time.process_time() - start_cpu)
    median = {k: statistics.median(v) for k, v in times.items()}
    median_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    print(f"montecarlo chunks of {chunk} runs")
    for name, value in median.items():
        print(
            f"{name:11s} {args.runs} runs: median {value:8.2f} s wall "
            f"(min {min(times[name]):.2f}, max {max(times[name]):.2f}), "
            f"{median_cpu[name]:8.2f} s CPU; {1e3 * value / args.runs:.3f} ms per run wall, "
            f"{1e3 * median_cpu[name] / args.runs:.3f} ms per run CPU"
        )
    for name, _ in cases[1:]:
        print(
            f"ratio {name} / baseline per run: {median[name] / median['baseline']:.2f} "
            f"wall, {median_cpu[name] / median_cpu['baseline']:.2f} CPU"
        )
    if args.rig:
        print(
            "ratio rig_output / output_sampled per run: "
            f"{median['rig_output'] / median['output_sampled']:.2f} wall, "
            f"{median_cpu['rig_output'] / median_cpu['output_sampled']:.2f} CPU"
        )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory: {peak:.0f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
