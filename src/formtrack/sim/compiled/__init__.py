"""The compiled, batched sampled-data engine (numba, the ``fast`` extra).

* :mod:`~formtrack.sim.compiled.engine`: :func:`simulate_batch` and :func:`simulate_scenarios`,
  the front of the engine;
* :mod:`~formtrack.sim.compiled.batch`: :class:`BatchResult` and the checks on a batch;
* :mod:`~formtrack.sim.compiled.lanes`: how the work is laid out on the kernels;
* :mod:`~formtrack.sim.compiled.tuning`: :class:`Tuning`, the sizes of that layout;
* :mod:`~formtrack.sim.compiled.cache`: numba's cache of the kernels, made ready on first use;
* :mod:`~formtrack.sim.compiled.slots`: the slots of the kernels' packed arguments;
* :mod:`~formtrack.sim.compiled.kernels`: the numba kernels themselves.
"""

from formtrack.sim.compiled.batch import BatchResult
from formtrack.sim.compiled.engine import available, simulate_batch, simulate_scenarios
from formtrack.sim.compiled.tuning import Tuning

__all__ = ["BatchResult", "Tuning", "available", "simulate_batch", "simulate_scenarios"]
