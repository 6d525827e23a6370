"""Compiled (numba) kernels of the batched sampled-data engine.

These modules re-express the arithmetic of :func:`formtrack.laws.control`,
:func:`formtrack.estimators.filter_step`, the robot models of :mod:`formtrack.models` and the
quantising sensor of :mod:`formtrack.sensing` as scalar loops; ``tests/test_compiled_engine.py``
proves them equal to the reference engine, to rounding, for every law. Nothing else in
formtrack imports numba, and only :mod:`formtrack.sim.compiled.engine` imports this package.

Two layouts of the vector lanes:

* robots in the lanes, for long chains (:mod:`.pipeline`, :mod:`.chain`, :mod:`.point`).
  States are structure-of-arrays, ``X, Y, TH`` each ``(B, n)`` (batch, robots), robots in the
  paper's order (row ``n - 1`` is the leader R_n, row ``i`` follows row ``i + 1``). Robot ``i``
  at sample ``k + 1`` needs only its own state and its parent's at sample ``k`` (and, for
  gamma2 with exact velocities, its parent's command at sample ``k``, a recurrence down the
  chain). So a *block* of robots can be advanced over a *tile* of ``T`` samples while it sits
  in cache, if the block above it (towards the leader) has been advanced over the same tile
  first and left the history of its bottom robot (measured point, true point, velocity
  estimate, command: 8 numbers per sample). Units (chunks of a chain) walk their blocks from
  the top down and run in a pipeline (:mod:`.pipeline`). :mod:`.chain` handles every option;
  :mod:`.point` is one fused pass for ideal point robots, whose chunks instead run side by
  side, each recomputing the few robots above it (there the reach of a sample is one robot).
* batch members in the lanes, for many short chains (:mod:`.members`), states ``(n, B)``.

The formulas (the law, the filter, the sensor grid, kinematics, wheel limits and quantisation)
are the numpy modules' own, inlined (:mod:`.formulas`). The robot-lane kernels take their arrays
as one :class:`~formtrack.sim.compiled.slots.RobotLanes` named tuple (shapes and units there).
Helpers: :mod:`.scalar` (sin/cos, quantisers, actuators, the arc step, sums), :mod:`.window`
(the path filter and the folding of per-sample sums into metrics), :mod:`.distance` (the
smallest inter-robot distance). The slots of the packed arguments are in
:mod:`formtrack.sim.compiled.slots`.

Importing this package compiles nothing and touches no file; call
:func:`formtrack.sim.compiled.cache.prepare_cache` first (the engine does), so that numba's cache
is in a writable folder and free of stale kernels.
"""

from __future__ import annotations

from formtrack.sim.compiled.kernels.distance import min_distance_batch, min_distance_member
from formtrack.sim.compiled.kernels.members import advance_members
from formtrack.sim.compiled.kernels.pipeline import advance
from formtrack.sim.compiled.kernels.scalar import sincos
from formtrack.sim.compiled.kernels.window import combine

__all__ = [
    "advance",
    "advance_members",
    "combine",
    "min_distance_batch",
    "min_distance_member",
    "sincos",
]
