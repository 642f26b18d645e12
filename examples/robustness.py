"""Model mismatch with and without integral action (bbtool.loops.rig, bbtool.design.integral).
===========================================================================================


    python examples/robustness.py [OUT_DIR]

OUT_DIR (or BBTOOL_EXAMPLES_OUT; default: a new temporary directory) receives
``integral_action.png``.  The paper's state feedback (poles all at -2) is designed for
m = 0.11 kg and run on a ball of 0.105 kg (-5 %) and of 0.12 kg (+9 %), on [0, 15] s:
without integral action the wrong gravity compensation tau* = m g r* leaves the ball
far from r_final = 0.3 m; with it (``integral_pole=-3``, the integral of r - r* as a
fifth state) both runs converge.
"""

from __future__ import annotations

import os
import sys
import tempfile

import matplotlib

matplotlib.use("Agg")

from matplotlib.figure import Figure  # noqa: E402

import bbtool as bb  # noqa: E402
from bbtool.loops.rig import Rig  # noqa: E402

# %%
# Designed for 0.11 kg, run on other balls
# ----------------------------------------
# The rig loop of ``bbtool.loops.rig`` runs the design on the actual plant, with and without
# the integral state.


def main(out_dir: str) -> None:
    fig = Figure(figsize=(10, 4), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, m in zip(axes, (0.105, 0.12), strict=True):
        rig = Rig(actual=bb.PlantParameters(m=m))
        for pole, style in ((None, "tab:red"), (-3.0, "tab:blue")):
            scenario = bb.Scenario(rig=rig, t_end=15.0, samples=1501, integral_pole=pole)
            resp = bb.run_scenario(scenario)
            label = "without integral action" if pole is None else "integral action, P = -3"
            ax.plot(resp.time, resp.outputs["r"], color=style, label=label)
            print(
                f"actual m = {m:g} kg, {label}: r(15 s) = {resp.outputs['r'][-1]:.4f} m, "
                f"converged {bb.run_summary(resp)['converged']}"
            )
        ax.plot(resp.time, resp.outputs["r_ref"], "k--", lw=1, label="r* (design)")
        ax.set_title(f"design m = 0.11 kg, actual m = {m:g} kg")
        ax.set_xlabel("t [s]")
        ax.set_ylim(-0.2, 1.2)
    axes[0].set_ylabel("r [m]")
    axes[0].legend(loc="upper right")
    path = os.path.join(out_dir, "integral_action.png")
    fig.savefig(path, dpi=100)
    print(f"wrote {path}")


# %%
# Run the example
# ---------------

if __name__ == "__main__":
    target = (
        sys.argv[1] if len(sys.argv) > 1
        else os.environ.get("BBTOOL_EXAMPLES_OUT") or tempfile.mkdtemp()
    )
    main(target)
