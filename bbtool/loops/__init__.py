"""The closed loops of sec. 4 as python-control IO systems.

The plant (eq. (1)-(2)), the planner (the nominal x*(t), tau*(t)), the state feedback
(sec. 4.1) and the observer (sec. 4.2) are separate IO systems joined by signal name with
``control.interconnect`` and run by ``control.input_output_response`` (or the fused
evaluator of :mod:`bbtool.sim`):

* :mod:`~bbtool.loops.blocks` -- the controller and observer blocks;
* :mod:`~bbtool.loops.diagram` -- the ideal loops and :func:`~bbtool.loops.diagram.simulate`;
* :mod:`~bbtool.loops.rig` -- the real rig: a mismatched plant, saturation, noise, a
  disturbance torque (:func:`~bbtool.loops.rig.rig_loop`);
* :mod:`~bbtool.loops.sampled` -- the sampled-data controller and observer (zero-order
  hold), and the firmware's measurements;
* :mod:`~bbtool.loops.maneuvers` -- the loops of many maneuvers stacked into one batch
  (the maneuver atlas).

>>> import bbtool as bb
>>> loop = bb.state_feedback_loop()
>>> loop.ninputs, loop.nstates
(0, 4)
"""
