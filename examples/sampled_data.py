"""The largest controller sample time that still converges (bbtool.sampled).
=========================================================================


    python examples/sampled_data.py

Runs the scenarios of Figure 4 (state feedback) and Figure 5 (output feedback) with the
controller -- and the observer, discretized by forward Euler -- in discrete time at
period Ts with a zero-order hold on tau, the plant in continuous time, for decreasing
Ts, and reports for each controller the largest Ts of the list whose run converges
(by the convergence criterion of ``bbtool simulate``: the tracking errors stay within
tolerance over the last second).
"""

from __future__ import annotations

import bbtool as bb
from bbtool.sampled import simulate_sampled

SAMPLE_TIMES = (0.2, 0.1, 0.05, 0.02, 0.01, 0.005)


def largest_converging(controller: str) -> float | None:
    scenario = bb.Scenario(controller=controller)
    for ts in SAMPLE_TIMES:
        resp = simulate_sampled(scenario, ts)
        summary = bb.run_summary(resp)
        state = "diverged" if resp.diverged else (
            "converged" if summary["converged"] else "not converged"
        )
        print(f"{controller} feedback, Ts = {ts:g} s: {state}, final |r - r*| = "
              f"{abs(summary['tracking_error_final'][0]):.3g} m")
        if summary["converged"]:
            return ts
    return None


if __name__ == "__main__":
    for controller in ("state", "output"):
        ts = largest_converging(controller)
        shown = "none of the list" if ts is None else f"{ts:g} s"
        print(f"largest converging sample time, {controller} feedback: {shown}")
