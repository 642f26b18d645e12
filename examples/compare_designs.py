"""Which design for the paper's maneuver?  Paper, exact LTV placement and the LQR compared.
========================================================================================


    python examples/compare_designs.py [OUT_DIR]

OUT_DIR (or BBTOOL_EXAMPLES_OUT; default: a new temporary directory) receives
``compare_designs.png``.  Runs headless in well under a minute.

1. The time-varying LQR along the nominal: k(t) = R^-1 b(t)^T P(t) from the Riccati
   differential equation, at rest equal to ``control.lqr`` of the frozen linearization.
2. The three designs on the state-feedback scenario of Figure 4 (no sweeps: quick; with
   the fraction of 100 mismatched plants on which each converges), then on the
   output-feedback scenario of Figures 5-6 with the regions of attraction of a coarse
   grid, drawn side by side.
"""

from __future__ import annotations

import os
import sys
import tempfile

import control as ct
import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

import bbtool as bb  # noqa: E402
import bbtool.studies.sweep  # noqa: E402
from bbtool.paper.ltv import input_vector, state_matrix  # noqa: E402
from bbtool.plots.studies import figure_compare  # noqa: E402
from bbtool.studies.compare import compare_designs  # noqa: E402

# %%
# The three designs
# -----------------
# The LQR against ``control.lqr`` at rest, then ``bbtool.studies.compare.compare_designs`` on the
# state-feedback and the output-feedback scenarios.


def main(out_dir: str) -> None:
    nominal = bb.NominalTrajectory()
    k = bb.StateFeedback(nominal, design="lqr")
    A, b = state_matrix(nominal, 7.0), input_vector(nominal, 7.0)
    K, _, poles = ct.lqr(A, b.reshape(4, 1), np.diag(k.weights.q), k.weights.r)
    difference = float(np.abs(k.gains(7.0) - K.ravel()).max())
    print(f"LQR gain at rest after the maneuver vs control.lqr: max |difference| = "
          f"{difference:.3g}")
    print("closed-loop poles at rest: " + ", ".join(f"{p:.3g}" for p in poles))

    state = compare_designs(bb.Scenario(controller="state"), sweep=False)
    print("state feedback (Figure 4 start):")
    for row in state.rows:
        print(f"  {row['design']:6s} converged {row['converged']!s:5s} "
              f"ISE r {row['ise_r']:.4g} m^2 s  ISE dtau {row['ise_torque']:.4g}  "
              f"max|k| {row['peak_gain_k']:.3g}  "
              f"mismatch converged {row['fraction_converged_mismatch']:.2f}")

    bbtool.studies.sweep.DEFAULT_GRIDS = {  # a coarse grid keeps the example quick
        **bbtool.studies.sweep.DEFAULT_GRIDS, "output": ((-0.2, 0.2, 9), (-0.2, 0.2, 9)),
    }
    output = compare_designs(bb.Scenario(controller="output"), mismatch=False)
    print("output feedback (Figures 5-6 start), 9 x 9 grid:")
    for row in output.rows:
        print(f"  {row['design']:6s} converged {row['converged']!s:5s} "
              f"fraction converged {row['fraction_converged']:.3f}  "
              f"max|h| {row['peak_gain_h']:.4g}")
    best = max(output.rows, key=lambda r: r["fraction_converged"])
    print(f"largest region of attraction (output feedback): {best['design']}")
    path = os.path.join(out_dir, "compare_designs.png")
    figure_compare(output).savefig(path, dpi=90)
    print(f"figure: {path}")


# %%
# Run the example
# ---------------

if __name__ == "__main__":
    target = sys.argv[1] if len(sys.argv) > 1 else os.environ.get("BBTOOL_EXAMPLES_OUT")
    main(target or tempfile.mkdtemp(prefix="bbtool-compare-"))
