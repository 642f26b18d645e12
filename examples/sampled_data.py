"""The largest controller sample time that still converges (bbtool.loops.sampled).
===============================================================================


    python examples/sampled_data.py [OUT_DIR]

Runs the scenarios of Figure 4 (state feedback) and Figure 5 (output feedback) with the
controller -- and the observer, discretized by forward Euler -- in discrete time at
period Ts with a zero-order hold on tau, the plant in continuous time, for decreasing
Ts, and reports for each controller the largest Ts of the list whose run converges
(by the convergence criterion of ``bbtool simulate``: the tracking errors stay within
tolerance over the last second).  OUT_DIR (or BBTOOL_EXAMPLES_OUT; default: a new
temporary directory) receives ``sampled_data.png``, the tracking errors of every run.
"""

from __future__ import annotations

import os
import sys
import tempfile

import matplotlib

matplotlib.use("Agg")

from matplotlib.figure import Figure  # noqa: E402

import bbtool as bb  # noqa: E402
from bbtool.loops.sampled import simulate_sampled  # noqa: E402

SAMPLE_TIMES = (0.2, 0.1, 0.05, 0.02, 0.01, 0.005)


def output_directory() -> str:
    if len(sys.argv) > 1:
        path = sys.argv[1]
    else:
        path = os.environ.get("BBTOOL_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="bbtool-")
    os.makedirs(path, exist_ok=True)
    return path


# %%
# One controller, decreasing sample times
# ---------------------------------------
# Each run is the sampled-data loop of ``bbtool simulate --sample-time TS``; the
# search stops at the first (largest) sample time whose run converges.


def largest_converging(controller: str, runs: dict) -> float | None:
    scenario = bb.Scenario(controller=controller)
    for ts in SAMPLE_TIMES:
        resp = simulate_sampled(scenario, ts)
        runs[ts] = resp
        summary = bb.run_summary(resp)
        state = "diverged" if resp.diverged else (
            "converged" if summary["converged"] else "not converged"
        )
        print(f"{controller} feedback, Ts = {ts:g} s: {state}, final |r - r*| = "
              f"{abs(summary['tracking_error_final'][0]):.3g} m")
        if summary["converged"]:
            return ts
    return None


# %%
# The tracking error of every run
# -------------------------------
# r - r* [m] over time, one axes per controller; a diverged run ends where the ball left
# the beam.


def draw(runs: dict) -> Figure:
    fig = Figure(figsize=(9, 4.5), layout="constrained")
    for ax, (controller, by_ts) in zip(fig.subplots(1, 2, sharey=True), runs.items(),
                                       strict=True):
        for ts, resp in by_ts.items():
            ax.plot(resp.time, resp.outputs["r"] - resp.outputs["r_ref"], label=f"Ts = {ts:g} s")
        ax.set_title(f"{controller} feedback, sampled controller")
        ax.set_xlabel("t [s]")
        ax.set_ylim(-0.3, 0.3)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.axes[0].set_ylabel("r - r* [m]")
    return fig


# %%
# Run both controllers
# --------------------

if __name__ == "__main__":
    runs: dict = {"state": {}, "output": {}}
    for controller in ("state", "output"):
        ts = largest_converging(controller, runs[controller])
        shown = "none of the list" if ts is None else f"{ts:g} s"
        print(f"largest converging sample time, {controller} feedback: {shown}")
    path = os.path.join(output_directory(), "sampled_data.png")
    draw(runs).savefig(path, dpi=90)
    print(f"wrote {os.path.basename(path)}")
