"""The decentralised runtime: one agent per robot over a middleware (Zenoh), issue 12.

* :mod:`~formtrack.agents.transport`: the :class:`Transport` interface and an in-process fake;
  :mod:`~formtrack.agents.zenoh_link` the Zenoh one (the only module importing ``zenoh``);
* :mod:`~formtrack.agents.wire`: key expressions and the binary records;
* :mod:`~formtrack.agents.inbox`: what arrived, by sample (lock-step), and the counts;
  :mod:`~formtrack.agents.realtime`: the newest of each input, injected delay and loss;
* :mod:`~formtrack.agents.agent`: robot i's agent (what its law needs, nothing more);
* :mod:`~formtrack.agents.supervisor`: the pose source, path source and recorder;
* :mod:`~formtrack.agents.record`: the run's Trajectory; :mod:`~formtrack.agents.setup` from a
  scenario to the setups; :mod:`~formtrack.agents.launcher` the processes of a run.

Layer L5: the agents step robots with the controller of L2 (as ``sim/`` does) and will drive
robot links and logs of ``runtime/`` (L4); they never import ``sim/``. See
``docs/decentralised.md``.
"""
