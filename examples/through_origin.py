"""Maneuvers through the origin r = 0 (section 5 of the paper), end to end.
========================================================================


    python examples/through_origin.py [OUT_DIR]

OUT_DIR (or BBTOOL_EXAMPLES_OUT; default: a new temporary directory) receives
``through_origin.png``.

The approximate design (eq. (6)-(8), sections 4.1-4.2) never divides by r*, and along
r* = 0.8 m -> -0.3 m the linearization stays uniformly controllable and observable
(Silverman-Meadows); the state feedback converges from its default x(0).

Why the output feedback from the default scenario (x(0) = (0.85, 0, 0.05, 0), x_hat(0)
= x*(0), observer poles -5, t_end = 8 s) does not converge: the observer starts 5 cm
and 0.05 rad off, the controller acts on that wrong estimate during [0, t_i], and the
ball reaches t_i = 2 s about 0.1 m off the nominal (the same for r_final = +0.3 m).  A
move that ends on the same side shrinks that deviation during [t_i, t_f] (7 mm left at
t_f for r_final = +0.3 m, as for a 1.4 m -> 0.3 m move of the same length); the move
through the origin does not (0.10 m left at t_f), and with the poles at -2 the 2.5 s
until t_end leave 3 cm.  Measured choices that work: ``--t-end 11`` (settled over the
last second; at 10 s 2 mm are left but the ball still moves), or
faster observer poles ``--observer-poles -8 -8 -8 -8`` (the ball reaches t_i closer,
1 mm left at 8 s): what is needed is to start the move close to the nominal.  The exact
planner of eq. (4) divides by r* and keeps refusing such maneuvers.
"""

from __future__ import annotations

import os
import sys
import tempfile

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

import bbtool as bb  # noqa: E402
from bbtool.base.errors import InfeasibleManeuverError  # noqa: E402
from bbtool.files.io import save_figure  # noqa: E402
from bbtool.paper.exact import exact_angle  # noqa: E402
from bbtool.paper.references import Waypoints  # noqa: E402
from bbtool.plots.closed_loop import plot_tracking  # noqa: E402
from bbtool.studies.scenarios import Scenario, run_scenario, run_summary  # noqa: E402
from bbtool.studies.tables import rank_columns  # noqa: E402


def output_directory() -> str:
    if len(sys.argv) > 1:
        return sys.argv[1]
    return os.environ.get("BBTOOL_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="bbtool-")


# %%
# Helpers and the runs
# --------------------
# The tracking error at a time, then every variant of the move through r = 0.


def error_at(resp, t: float) -> float:
    k = int(np.searchsorted(resp.time, t))
    return float(abs(resp.outputs["r"][k] - resp.outputs["r_ref"][k]))


def main() -> None:
    out_dir = output_directory()
    os.makedirs(out_dir, exist_ok=True)
    plant = bb.PlantParameters()
    crossing = bb.Maneuver(r_final=-0.3)

    nominal = bb.NominalTrajectory(plant, crossing)
    _, ctrb, obsv = rank_columns(nominal, np.linspace(0.0, 8.0, 801))
    print(
        f"r* 0.8 m -> -0.3 m: Silverman-Meadows min rank ctrb {ctrb.min_rank}, "
        f"obsv {obsv.min_rank} (uniformly controllable and observable)"
    )
    try:
        exact_angle(plant, crossing, np.array([3.0]))
    except InfeasibleManeuverError as exc:
        print(f"eq. (4) refuses it: {str(exc)[:60]}...")

    state = run_summary(run_scenario(Scenario("state", maneuver=crossing)))
    print(f"state feedback, default x(0): converged {state['converged']}")
    runs = {}
    for label, options in [
        ("default (t_end 8 s)", {}),
        ("t_end 11 s", {"t_end": 11.0, "samples": 1101}),
        ("observer poles -8", {"observer_poles": (-8.0, -8.0, -8.0, -8.0)}),
    ]:
        for r_final in (0.3, -0.3):
            scenario = Scenario("output", maneuver=crossing.replace(r_final=r_final), **options)
            resp = run_scenario(scenario)
            runs[label, r_final] = resp
            print(
                f"output feedback, {label}, r_final {r_final:+g} m: |r - r*| at t_i = 2 s "
                f"{error_at(resp, 2.0):.3g} m, at t_f {error_at(resp, 5.5):.3g} m, at t_end "
                f"{error_at(resp, resp.time[-1]):.3g} m; converged "
                f"{run_summary(resp)['converged']}"
            )

    # resting at the origin itself: a waypoint sequence 0.8 -> -0.3 -> 0 m
    to_zero = Waypoints([(2.0, 0.8), (5.5, -0.3), (9.0, 0.0)])
    scenario = Scenario("output", reference=to_zero, t_end=13.0, samples=651)
    resp = run_scenario(scenario)
    print(
        f"output feedback to rest at r = 0 ({to_zero.describe()}): converged "
        f"{run_summary(resp)['converged']}, final |r| = {abs(resp.outputs['r'][-1]):.3g} m"
    )
    save_figure(
        os.path.join(out_dir, "through_origin.png"), plot_tracking(resp, scenario=scenario)
    )


# %%
# Run the example
# ---------------

if __name__ == "__main__":
    main()
