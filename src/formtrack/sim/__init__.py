"""Simulation engines. Each returns a :class:`formtrack.Trajectory`.

* :func:`simulate_continuous`: the closed loop integrated by ``scipy.integrate.solve_ivp``;
* :func:`simulate_exact`: the closed-form solution of the linear closed loop (matrix
  exponential plus the particular solution of a poly-harmonic path): the test oracle;
* :func:`formtrack.sim.sampled.simulate_sampled`: the reference sampled-data engine;
* :func:`formtrack.sim.compiled.simulate_batch`: the compiled, batched sampled-data engine
  (numba, the ``fast`` extra) for large fleets and batches of variants.

:func:`simulate` is the front door that takes a validated scenario.
"""

from formtrack.sim.continuous import simulate_continuous
from formtrack.sim.exact import linear_response, simulate_exact
from formtrack.sim.run import ENGINES, choose_engine, simulate

__all__ = [
    "ENGINES",
    "choose_engine",
    "linear_response",
    "simulate",
    "simulate_continuous",
    "simulate_exact",
]
