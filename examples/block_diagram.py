"""Block diagrams by hand, and swapping blocks
===========================================

Build the closed loops of section 4 by hand from bbtool's blocks, then swap blocks.

    python examples/block_diagram.py [OUT_DIR]

OUT_DIR (or the environment variable BBTOOL_EXAMPLES_OUT; default: a new temporary
directory) receives ``block_diagram.png``.  Runs headless in a few seconds.

1. The state-feedback loop (section 4.1) and the output-feedback loop (section 4.2) are
   joined with ``control.interconnect`` from the plant, planner, controller and observer
   blocks, by signal name, and checked against ``bbtool.state_feedback_loop`` /
   ``bbtool.output_feedback_loop``.
2. The controller block is replaced by a *saturating* one that wraps the same
   time-varying law, tau = sat(tau* - k(t)^T (x - x*)), with ``|tau - tau*|`` limited: with
   0.06 N m the loop still converges, with 0.05 N m the ball runs off the beam.
3. The planner (and the gains designed along it) is replaced by one built on the
   degree-9 member of the psi family (``Maneuver(smoothness=4)``) instead of eq. (5).
"""

from __future__ import annotations

import os
import sys
import tempfile

import control as ct
import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import bbtool as bb  # noqa: E402
from bbtool.loops.blocks import (  # noqa: E402
    HAT_SIGNALS,
    NOMINAL_SIGNALS,
    STATE_NAMES,
    observer_block,
    planner_system,
    plant_system,
    state_feedback_block,
)

OUTPUTS = [*STATE_NAMES, "tau", *NOMINAL_SIGNALS]
X0 = (0.9, 0.0, 0.1, 0.0)  # the default initial state of Figure 4
TIMES = np.linspace(0.0, 8.0, 401)
#: Largest correction |tau - tau*| the saturating controller may apply [N m]: enough
#: (the unsaturated loop asks for up to 0.095 N m), and too little.
CORRECTION_LIMIT = 0.06
TOO_LITTLE = 0.05


def output_directory() -> str:
    if len(sys.argv) > 1:
        path = sys.argv[1]
    else:
        path = os.environ.get("BBTOOL_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="bbtool-")
    os.makedirs(path, exist_ok=True)
    return path


# %%
# The loops by hand
# -----------------
# The plant, the planner and the controller (and the observer) are joined by signal
# name with ``control.interconnect``, without ``bbtool.loops.diagram``.


def by_hand_state_loop(nominal, feedback, controller=None):
    """plant + planner + controller, joined by signal name (no bbtool.loops.diagram involved)."""
    blocks = [
        plant_system(nominal.plant),
        planner_system(nominal),
        controller or state_feedback_block(feedback),
    ]
    return ct.interconnect(blocks, inplist=[], outlist=OUTPUTS, outputs=OUTPUTS, name="by_hand")


def by_hand_output_loop(nominal, feedback, observer):
    blocks = [
        plant_system(nominal.plant),
        planner_system(nominal),
        observer_block(observer),  # measures r and tau
        state_feedback_block(feedback, measured=HAT_SIGNALS),  # fed with the estimate
    ]
    outputs = OUTPUTS + list(HAT_SIGNALS)
    return ct.interconnect(blocks, inplist=[], outlist=outputs, outputs=outputs)


# %%
# Swapping the controller
# -----------------------
# A controller block of our own: the same time-varying law with its correction
# ``|tau - tau*|`` clipped.


def saturating_controller(feedback, limit):
    """The state-feedback block with its correction tau - tau* clipped to [-limit, limit]."""
    law = state_feedback_block(feedback)

    def outfcn(t, x, u, params):
        tau = law.output(t, [], u)  # tau* - k^T (x - x*)
        tau_star = u[8]  # the inputs are (r, r_dot, theta, theta_dot, *NOMINAL_SIGNALS)
        return np.clip(tau, tau_star - limit, tau_star + limit)

    return ct.nlsys(
        None, outfcn, inputs=law.input_labels, outputs=["tau"], name="saturating_controller"
    )


def summary(resp):
    s = bb.run_summary(resp)
    return s["tracking_error_final"][0], s["max_abs_tau"], s["converged"]


# %%
# Run everything
# --------------
# Compare the hand-built loops with bbtool's, run the saturating controllers and the
# degree-9 planner, and draw the responses.


def main() -> int:
    out = output_directory()
    nominal = bb.NominalTrajectory()
    feedback = bb.StateFeedback(nominal, poles=(-2, -2, -2, -2))
    observer = bb.ObserverGains(nominal, poles=(-5, -5, -5, -5))

    # 1. by hand == bbtool's own loops
    loop = by_hand_state_loop(nominal, feedback)
    resp = bb.simulate(loop, TIMES, bb.initial_state(loop, nominal, X0))
    ref_loop = bb.state_feedback_loop(nominal, feedback=feedback)
    ref = bb.simulate(ref_loop, TIMES, bb.initial_state(ref_loop, nominal, X0))
    diff = max(np.max(np.abs(resp.outputs[k] - ref.outputs[k])) for k in OUTPUTS)
    print(f"state loop by hand vs bbtool.state_feedback_loop: max |difference| = {diff:.3g}")

    oloop = by_hand_output_loop(nominal, feedback, observer)
    x0_out = (0.85, 0.0, 0.05, 0.0)
    oresp = bb.simulate(oloop, TIMES, bb.initial_state(oloop, nominal, x0_out))
    oref_loop = bb.output_feedback_loop(nominal, feedback=feedback, observer=observer)
    oref = bb.simulate(oref_loop, TIMES, bb.initial_state(oref_loop, nominal, x0_out))
    odiff = max(np.max(np.abs(oresp.outputs[k] - oref.outputs[k])) for k in oloop.output_labels)
    print(f"output loop by hand vs bbtool.output_feedback_loop: max |difference| = {odiff:.3g}")

    # 2. swap the controller for a saturating one
    sat_loop = by_hand_state_loop(
        nominal, feedback, controller=saturating_controller(feedback, CORRECTION_LIMIT)
    )
    sat = bb.simulate(sat_loop, TIMES, bb.initial_state(sat_loop, nominal, X0))
    correction = np.max(np.abs(sat.outputs["tau"] - sat.outputs["tau_ref"]))
    print(
        f"saturating controller: max |tau - tau*| = {correction:.4f} N m "
        f"(limit {CORRECTION_LIMIT} N m; unsaturated "
        f"{np.max(np.abs(resp.outputs['tau'] - resp.outputs['tau_ref'])):.4f} N m)"
    )

    # ... with too little authority the ball runs off the beam: simulate stops the run
    # when |r| reaches the beam half-length (the plant's, 1 m; here a 2 m beam)
    weak_loop = by_hand_state_loop(
        nominal, feedback, controller=saturating_controller(feedback, TOO_LITTLE)
    )
    weak = bb.simulate(weak_loop, TIMES, bb.initial_state(weak_loop, nominal, X0), beam_length=2.0)
    print(f"saturating controller with limit {TOO_LITTLE} N m: {weak.divergence}")

    # 3. swap the planner (and the gains designed along it)
    smooth = bb.NominalTrajectory(nominal.plant, bb.Maneuver(smoothness=4))
    smooth_loop = by_hand_state_loop(smooth, bb.StateFeedback(smooth, poles=(-2,) * 4))
    smooth_resp = bb.simulate(smooth_loop, TIMES, bb.initial_state(smooth_loop, smooth, X0))

    print(f"{'loop':28s} {'final r - r* [m]':>17s} {'max |tau| [N m]':>16s} converged")
    for name, r in (
        ("paper (eq. (5) planner)", resp),
        ("saturated correction", sat),
        ("degree-9 planner", smooth_resp),
    ):
        e, tau, ok = summary(r)
        print(f"{name:28s} {e:17.3e} {tau:16.4f} {ok}")

    fig = Figure(figsize=(8, 6))
    ax_r, ax_tau = fig.subplots(2, 1, sharex=True)
    for name, r, style in (
        ("paper planner", resp, "-"),
        ("saturated", sat, "--"),
        ("degree-9 planner", smooth_resp, ":"),
    ):
        ax_r.plot(r.time, r.outputs["r"], style, label=name)
        ax_tau.plot(r.time, r.outputs["tau"], style, label=name)
    ax_r.plot(resp.time, resp.outputs["r_ref"], color="0.5", lw=0.8, label="nominal r* of eq. (5)")
    ax_r.set_ylabel("r [m]")
    ax_tau.set_ylabel("tau [N m]")
    ax_tau.set_xlabel("t [s]")
    for ax in (ax_r, ax_tau):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Swapping blocks of the state-feedback loop (section 4.1)")
    path = os.path.join(out, "block_diagram.png")
    fig.savefig(path)
    print(f"wrote {path}")
    return 0


# %%
# Run the example
# ---------------

if __name__ == "__main__":
    status = main()
    if status:  # exit only on failure: the docs gallery runs this file in-process
        sys.exit(status)
