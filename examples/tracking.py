"""Tracking any ball reference (section 5 of the paper): a walkthrough.
====================================================================


    python examples/tracking.py [OUT_DIR]

OUT_DIR (or BBTOOL_EXAMPLES_OUT; default: a new temporary directory) receives
``tracking_harmonic.png`` and ``tracking_waypoints.png`` (the figures of the README).

The planning of section 3 needs nothing but a smooth r*(t) with its derivatives, so
every stage after it (linearization, Silverman-Meadows checks, gains, observer, closed
loops) takes any :class:`bbtool.paper.references.Reference`:

1. harmonic: r* = 0.5 + 0.1 sin(2 (t - 2)) m, blended in during [2, 5.5] s with the
   paper's psi, tracked by the state feedback of section 4.1;
2. waypoints: 0.8 m -> 0.3 m -> 0.6 m -> 0.4 m, tracked by the output feedback of
   section 4.2 (only r measured);
3. samples: a smoothing spline through noisy samples of a curve, with its fit error;
4. min-time: the shortest rest-to-rest move 0.8 m -> 0.3 m with ``|theta*| <= 0.1 rad``,
   ``|theta*'| <= 0.35 rad/s`` and ``|tau*| <= 1.1 N m`` (bbtool.paper.min_time), against the
   shortest eq. (5) move under those limits.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

import bbtool as bb  # noqa: E402
from bbtool.files.io import save_figure  # noqa: E402
from bbtool.paper.min_time import Limits, min_time_move  # noqa: E402
from bbtool.paper.references import Harmonic, SampledReference, Waypoints  # noqa: E402
from bbtool.plots.closed_loop import plot_tracking  # noqa: E402
from bbtool.studies.scenarios import Scenario, run_scenario, run_summary  # noqa: E402


def output_directory() -> str:
    if len(sys.argv) > 1:
        return sys.argv[1]
    return os.environ.get("BBTOOL_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="bbtool-")


# %%
# One reference, one closed loop
# ------------------------------
# The nominal along the reference, the loop, the run and its tracking figure
# (``bbtool.plot_tracking``).


def track(name, reference, controller, x0, t_end, out_dir):
    scenario = Scenario(
        controller=controller,
        maneuver=bb.Maneuver(r_init=float(reference(0.0))),
        reference=reference,
        t_end=t_end,
        samples=int(round(50 * t_end)) + 1,
        x0=x0,
    )
    resp = run_scenario(scenario)
    summary = run_summary(resp)
    error = np.abs(resp.outputs["r"] - resp.outputs["r_ref"])
    late = resp.time >= t_end - 2.0
    print(
        f"{name}: {reference.describe()}\n"
        f"  {controller} feedback from x(0) = {x0}: converged {summary['converged']}, "
        f"max |r - r*| over the last 2 s = {error[late].max():.3g} m"
    )
    path = os.path.join(out_dir, f"tracking_{name}.png")
    save_figure(path, plot_tracking(resp, scenario=scenario))
    return summary


# %%
# The five references
# -------------------
# Harmonic, waypoints, samples and the min-time move, each planned and tracked.


def main() -> None:
    out_dir = output_directory()
    os.makedirs(out_dir, exist_ok=True)
    plant = bb.PlantParameters()

    # 1. a sinusoid entered smoothly; for t >= t_f it is followed exactly (periodic nominal)
    harmonic = Harmonic(r_init=0.5, amplitude=0.1, period=math.pi, t_i=2.0, t_f=5.5)
    track("harmonic", harmonic, "state", (0.55, 0.0, 0.03, 0.0), 12.0, out_dir)

    # 2. a waypoint sequence: eq. (5) moves chained, at rest between them
    waypoints = Waypoints([(1.0, 0.8), (3.5, 0.3), (6.0, 0.6), (8.5, 0.4)])
    track("waypoints", waypoints, "output", (0.85, 0.0, 0.05, 0.0), 12.0, out_dir)

    # 3. measured samples: a smoothing spline of degree 11 (derivatives for every design)
    t = np.linspace(0.0, 10.0, 501)
    rng = np.random.default_rng(1)
    r = 0.5 + 0.15 * np.tanh(t - 5.0) + 2e-5 * rng.standard_normal(t.size)
    samples = SampledReference(t, r)
    nominal = bb.NominalTrajectory(plant, samples)
    print(
        f"samples: {samples.describe()}; peak arcsin argument of eq. (6) "
        f"{nominal.peak_arcsin_argument:.3g}"
    )

    # 4. minimum time under limits on the beam angle, its rate and the torque
    limits = Limits(theta_max=0.1, theta_dot_max=0.35, tau_max=1.1)
    move = min_time_move(plant, 0.8, 0.3, 2.0, limits)
    peak = np.max(np.abs(bb.NominalTrajectory(plant, move).state(
        np.linspace(move.t_i, move.t_f, 2001))[2]))
    print(
        f"min-time: 0.8 m -> 0.3 m with |theta*| <= {limits.theta_max:g} rad (and "
        f"|theta*'| <= {limits.theta_dot_max:g} rad/s, |tau*| <= {limits.tau_max:g} N m) in "
        f"{move.duration:.4g} s (max |theta*| = {peak:.4g} rad); eq. (5) needs "
        f"{move.paper_duration:.4g} s under the same limits "
        f"({100 * (1 - move.duration / move.paper_duration):.0f}% shorter)"
    )
    print(f"figures in {out_dir}")


# %%
# Run the example
# ---------------

if __name__ == "__main__":
    main()
