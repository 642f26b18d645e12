"""Gain designs along the nominal: what the controller and the observer multiply by.

* :mod:`~bbtool.design.gain_schedule` -- the base of every design: the design names, the
  verified gain table, the singularity check and the gain bound
  (:mod:`~bbtool.design.gain_bound`);
* :mod:`~bbtool.design.weights` -- the design names and the LQR / Kalman-Bucy weights,
  with their defaults (a light module: no scipy);
* :mod:`~bbtool.design.feedback` -- k(t) of sec. 4.1: a closed loop whose characteristic
  polynomial has constant coefficients (the paper's closed forms, exact LTV Ackermann,
  LQR);
* :mod:`~bbtool.design.observer` -- H(t) of sec. 4.2, the time-varying Luenberger
  observer (the dual designs, Kalman-Bucy);
* :mod:`~bbtool.design.riccati`, :mod:`~bbtool.design.lqr` -- the Riccati differential
  equations behind the LQR and Kalman-Bucy designs;
* :mod:`~bbtool.design.integral` -- integral action (the augmented five-state system);
* :mod:`~bbtool.design.rig_observer` -- the observer of a real rig: angle measurement,
  a disturbance state.
* :mod:`~bbtool.design.loop` -- what a closed loop is built from
  (:class:`~bbtool.design.loop.LoopDesign`) and the equations of its blocks (the law, the
  observer, the integrator, the rig's sensor and actuator), each written once.

A design reads the nominal (:mod:`bbtool.paper`) and returns tables; it builds no
python-control system.
"""
