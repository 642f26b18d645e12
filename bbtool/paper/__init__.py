"""The paper's mathematics, stage by stage, as plain functions of numbers and arrays.

The workflow of the paper, in the order of its sections:

1. :mod:`~bbtool.paper.model` -- the Euler-Lagrange plant, eq. (1)-(2), and
   :func:`~bbtool.paper.model.plant_system` (a ``control.NonlinearIOSystem``, a
   :class:`~bbtool.paper.systems.KernelSystem`: the python-control classes of bbtool,
   :mod:`~bbtool.paper.systems`, carry their data as declared fields);
2. :mod:`~bbtool.paper.references` -- what the ball should do: the rest-to-rest move of
   eq. (5), waypoints, harmonic and sampled references (sec. 5), and
   :mod:`~bbtool.paper.min_time` -- moves that are shortest, or best, under limits;
   :mod:`~bbtool.paper.specs` -- a reference from its name and values (what the command
   line and configuration files give);
3. :mod:`~bbtool.paper.planning` -- the flat nominal of any reference: the approximate
   angle of eq. (6) and the torque of eq. (7)
   (:class:`~bbtool.paper.planning.NominalTrajectory`);
   :mod:`~bbtool.paper.exact` and :mod:`~bbtool.paper.exact_nominal` -- the exact angle of
   eq. (4);
4. :mod:`~bbtool.paper.ltv` -- the linearization along the nominal, eq. (8);
   :mod:`~bbtool.paper.silverman` -- the Silverman-Meadows rank checks (sec. 4).

>>> import bbtool as bb
>>> nominal = bb.NominalTrajectory(bb.PlantParameters(), bb.Maneuver())
>>> [round(float(v), 12) for v in nominal.state(nominal.reference.t_f)]
[0.3, 0.0, 0.0, 0.0]
"""
