"""What a command does, end to end: a validated scenario in, a finished run folder out.

* :mod:`~formtrack.workflows.runs`: ``formtrack run`` (simulate, measure, write, draw);
* :mod:`~formtrack.workflows.records`: the files of a run folder (trajectory CSV, JSON);
* :mod:`~formtrack.workflows.sweep`: ``formtrack sweep`` (parameter grids over a pool or cluster);
* :mod:`~formtrack.workflows.preflight`: simulating a planned live run before robots move;
* :mod:`~formtrack.workflows.experiments`: Experiments 1-4 of the paper (Figs. 8-12);
* :mod:`~formtrack.workflows.reproduce`: ``formtrack reproduce`` (every figure, Table 1,
  the report).

Only this package and :mod:`formtrack.cli` see both the engines (:mod:`formtrack.sim`) and
the real-time platform (:mod:`formtrack.runtime`).
"""
