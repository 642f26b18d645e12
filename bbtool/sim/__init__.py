"""Simulation engines: how the closed loops of sec. 4 are integrated, one run or thousands.

What is integrated is the plant of eq. (1)-(2) under the control law of sec. 4.1 (and
the observer of sec. 4.2), as :mod:`bbtool.loops` builds it; this layer only decides how
to step it in time, and when a run has left the model's domain.

One run.  :func:`bbtool.loops.diagram.simulate` fuses the loop's ``control.interconnect``
into one ``control.nlsys`` (:mod:`bbtool.sim.fused`: each block evaluated once per
right-hand side, in dependency order), runs ``control.input_output_response`` on it
with a terminal divergence event (:mod:`bbtool.sim.divergence`) and returns a
:class:`~bbtool.sim.response.LoopResponse` (:mod:`bbtool.sim.response`), a
``control.TimeResponseData`` that says whether and where the run diverged.

Many runs of one loop (sweeps, comparisons).
:func:`bbtool.sim.batch.simulate_batch` integrates a batch of initial states at once
with scipy's Dormand-Prince 5(4) pair (:mod:`bbtool.sim.dopri`), on a common verified
step grid (:mod:`bbtool.sim.grid`) or with each member's own step control
(:mod:`bbtool.sim.members`).  A member's result is the same bit for bit alone or in any
batch.  Every batch engine returns one result type,
:class:`~bbtool.sim.result.BatchResponse` (:mod:`bbtool.sim.result`; member ``i`` as a
single run: ``response(i)``).  The maneuver atlas stacks the loops of many maneuvers into
one such batch (:mod:`bbtool.loops.maneuvers`, a layer up: it builds loops).

The convergence verdict holds between output samples: :mod:`bbtool.sim.window` bounds the
tracking error over every solver step of the settling window, exactly.

Runs with sampled inputs (noise, disturbances, a real rig, sampled-data control).
:func:`bbtool.sim.fixed_step.simulate_on_grid` takes one classical RK4 step per input
interval, for a batch of members each with its own inputs and plant; it is one stepper
of the fixed-step driver :func:`bbtool.sim.stepper.run_fixed_steps` (:mod:`bbtool.sim.stepper`:
samples on each step's cubic Hermite interpolant, exits, stops, window bounds, compaction),
whose other stepper is the sampled-data loop of :mod:`bbtool.loops.sampled`.  On a batch, a
loop's right-hand side is evaluated in place by code generated from its blocks' own
equations (:mod:`bbtool.sim.inplace`: nothing restated, nothing checked at run time).

Every engine stops a run by the one criterion of :mod:`bbtool.sim.divergence`: the ball
left the beam, the beam reached vertical, or the state is not finite.

A batch of three Figure 4 runs (state feedback, poles at -2), the first again alone, and
as a single adaptive run:

>>> import numpy as np, bbtool as bb
>>> from bbtool.sim.batch import batch_initial_states, simulate_batch
>>> nominal = bb.NominalTrajectory(bb.PlantParameters(), bb.Maneuver())
>>> loop = bb.state_feedback_loop(nominal, feedback=bb.StateFeedback(nominal))
>>> x0 = [[0.9, 0.0, 0.1, 0.0], [0.85, 0.0, 0.0, 0.0], [0.7, 0.0, -0.1, 0.0]]
>>> t = np.linspace(0.0, 8.0, 9)
>>> batch = simulate_batch(loop, t, batch_initial_states(loop, nominal, x0))
>>> alone = simulate_batch(loop, t, batch_initial_states(loop, nominal, x0[:1]))
>>> bool(np.array_equal(batch.output("r")[0], alone.output("r")[0]))
True
>>> batch.diverged.tolist(), np.round(batch.output("r")[:, -1], 3).tolist()
([False, False, False], [0.3, 0.3, 0.3])
>>> single = bb.simulate(loop, t, bb.initial_state(loop, nominal, x0=x0[0]))
>>> bool(np.max(np.abs(single.outputs["r"] - batch.output("r")[0])) < 1e-6)
True
"""
