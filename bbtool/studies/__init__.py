"""Studies: many closed-loop runs, their figures of merit, and the command line's operations.

* :mod:`~bbtool.studies.scenarios` -- one closed loop as data
  (:class:`~bbtool.studies.scenarios.Scenario`) and its run summary (Figures 4-6 are
  three scenarios);
* :mod:`~bbtool.studies.sweep` -- region-of-attraction grids of initial deviations;
* :mod:`~bbtool.studies.atlas` -- verdicts over a grid of maneuvers;
* :mod:`~bbtool.studies.compare` -- the designs side by side on one scenario;
* :mod:`~bbtool.studies.montecarlo` -- random rigs: mismatch, noise, disturbances;
* :mod:`~bbtool.studies.distributed` -- chunks, executors, checkpoints and resume:
  :class:`~bbtool.studies.distributed.RunOptions`, the ``options`` of every study;
* :mod:`~bbtool.studies.explorer` -- one loop from a few knobs (the notebook's sliders);
* :mod:`~bbtool.studies.tables` -- each operation of the command line as a function
  (``plan_table``, ``rank_table``, ``gains_table``, ``simulate_table``, ``reproduce``).
"""
