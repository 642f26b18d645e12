"""Silverman-Meadows rank checks
=============================

Silverman-Meadows controllability and observability checks (section 4 of the paper).

    python examples/rank_checks.py [OUT_DIR]

OUT_DIR (or BBTOOL_EXAMPLES_OUT; default: a new temporary directory) receives
``rank_checks.png``.  Runs headless in a few seconds.

1. The ball and beam linearized along the paper's nominal, eq. (8): the Silverman-Meadows
   matrices C(t) = [b, (A - d/dt) b, ...] and O(t) have full rank at every t.
2. Two textbook LTV systems on which the frozen-time Kalman test (``control.ctrb`` of
   (A(t), b(t)) at each t) and the Silverman-Meadows test disagree:

   * A = [[0, -w], [w, 0]], b(t) = (cos wt, sin wt): every frozen pair is controllable,
     yet (A - d/dt) b = 0, so the system is *not* controllable: it is the uncontrollable
     z' = (u, 0) seen in coordinates rotating at w (a Lyapunov transformation).
   * A = 0, b(t) = (1, t): every frozen pair is uncontrollable (A b = 0), yet
     [b, -b'] = [[1, 0], [t, -1]] is invertible: the system is controllable (two
     independent input directions over any interval).

   and their duals for observability.
"""

from __future__ import annotations

import os
import sys
import tempfile

import control as ct
import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import sympy as sp  # noqa: E402

import bbtool as bb  # noqa: E402
from bbtool.paper.silverman import (  # noqa: E402
    SympyLTV,
    controllability_report,
    frozen_kalman_matrix,
    frozen_observability_matrix,
    observability_report,
    uniform_rank,
)
from bbtool.plots.closed_loop import figure_rank  # noqa: E402
from bbtool.studies.tables import rank_columns, rank_verdicts  # noqa: E402


def output_directory() -> str:
    if len(sys.argv) > 1:
        path = sys.argv[1]
    else:
        path = os.environ.get("BBTOOL_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="bbtool-")
    os.makedirs(path, exist_ok=True)
    return path


# %%
# The two tests
# -------------
# The frozen-time Kalman rank (``control.ctrb`` / ``control.obsv`` of the pair at each t)
# against the Silverman-Meadows rank of section 4.


def frozen_ranks(model, t, kind: str) -> np.ndarray:
    """Rank of the frozen-time Kalman matrix at each time (what control.ctrb/obsv give)."""
    A = model.A_derivatives(t, 0)[0]
    if kind == "ctrb":
        M = frozen_kalman_matrix(A, model.b_derivatives(t, 0)[0])
    else:
        M = frozen_observability_matrix(A, model.c_derivatives(t, 0)[0])
    return np.linalg.matrix_rank(M)


def compare(name: str, model, t) -> dict:
    """Frozen-time Kalman ranks against the Silverman-Meadows verdicts on [t[0], t[-1]]
    (the same function that decides ``bbtool rank``)."""
    ctrb = controllability_report(model, t).report
    obsv = observability_report(model, t).report
    verdicts = [uniform_rank(model, t[0], t[-1], kind) for kind in ("controllability",
                                                                      "observability")]
    result = {
        "frozen_ctrb": int(np.min(frozen_ranks(model, t, "ctrb"))),
        "sm_ctrb": ctrb.min_rank,
        "frozen_obsv": int(np.min(frozen_ranks(model, t, "obsv"))),
        "sm_obsv": obsv.min_rank,
        "controllable": verdicts[0].uniform,
        "observable": verdicts[1].uniform,
    }
    print(
        f"{name:34s} frozen Kalman rank ctrb {result['frozen_ctrb']} obsv "
        f"{result['frozen_obsv']} | Silverman-Meadows rank ctrb {result['sm_ctrb']} obsv "
        f"{result['sm_obsv']} -> controllable {result['controllable']}, observable "
        f"{result['observable']}"
    )
    return result


# %%
# The ball and beam and the two textbook systems
# ----------------------------------------------
# Every system is checked by both tests; the figure draws the ranks over time.


def main() -> int:
    out = output_directory()
    t_grid = np.linspace(0.0, 8.0, 400)

    # 1. the ball and beam along the paper's nominal
    nominal = bb.NominalTrajectory()
    model = bb.BallBeamLTV(nominal)
    ball_beam = compare("ball and beam, eq. (8)", model, t_grid)
    # the frozen test agrees with control.ctrb at one time
    A0, b0 = model.A_derivatives(3.0, 0)[0], model.b_derivatives(3.0, 0)[0]
    kalman = np.linalg.matrix_rank(ct.ctrb(A0, b0.reshape(-1, 1)))
    print(f"  control.ctrb rank of the frozen pair at t = 3 s: {kalman}")

    # 2. textbook systems where the two tests disagree (sympy expressions in t)
    t = sp.symbols("t", real=True)
    w = sp.Integer(2)
    rotating = SympyLTV(
        A=[[0, -w], [w, 0]],
        b=[sp.cos(w * t), sp.sin(w * t)],
        c=[sp.cos(w * t), sp.sin(w * t)],  # dual: c (A + d/dt) = 0 as well
        t=t,
    )
    ramp = SympyLTV(A=[[0, 0], [0, 0]], b=[1, t], c=[1, t], t=t)
    grid = np.linspace(0.0, 3.0, 200)
    rot = compare("rotating b(t), constant A", rotating, grid)
    rmp = compare("A = 0, b(t) = (1, t)", ramp, grid)

    disagree = [
        rot["frozen_ctrb"] == 2 and not rot["controllable"],
        rmp["frozen_ctrb"] == 1 and rmp["controllable"],
        rot["frozen_obsv"] == 2 and not rot["observable"],
        rmp["frozen_obsv"] == 1 and rmp["observable"],
    ]
    print(f"frozen-time test and Silverman-Meadows disagree as expected: {all(disagree)}")
    print(
        f"ball and beam uniformly controllable: {ball_beam['controllable']}, "
        f"observable: {ball_beam['observable']}"
    )

    _, ctrb, obsv = rank_columns(nominal, t_grid)
    fig = figure_rank(t_grid, ctrb, obsv, maneuver=nominal.maneuver,
                      verdicts=rank_verdicts(nominal, t_grid[-1]))
    path = os.path.join(out, "rank_checks.png")
    fig.savefig(path)
    print(f"wrote {path}")
    return 0 if all(disagree) and ball_beam["controllable"] and ball_beam["observable"] else 1


# %%
# Run the example
# ---------------

if __name__ == "__main__":
    status = main()
    if status:  # exit only on failure: the docs gallery runs this file in-process
        sys.exit(status)
