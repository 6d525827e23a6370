"""The front door of the engines: a validated scenario in, a trajectory record out."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from formtrack._types import Trajectory
from formtrack.scenario import Scenario
from formtrack.sim.continuous import simulate_continuous
from formtrack.sim.exact import simulate_exact

Engine = Callable[[Scenario, Callable[[float], None] | None], Trajectory]


def _continuous(s: Scenario, progress: Callable[[float], None] | None) -> Trajectory:
    sim = s.simulation
    if sim.method == "exact":
        return simulate_exact(
            s.build_formation(), s.build_path(), s.build_law(), s.initial_positions(), s.time_grid()
        )
    return simulate_continuous(
        s.build_formation(),
        s.build_path(),
        s.build_law(),
        s.initial_positions(),
        s.time_grid(),
        method=sim.method,
        rtol=sim.rtol,
        atol=sim.atol,
        progress=progress,
    )


#: Engines by ``simulation.mode``.
ENGINES: dict[str, Engine] = {"continuous": _continuous}


def simulate(scenario: Scenario, progress: Callable[[float], None] | None = None) -> Trajectory:
    """Run ``scenario`` on the engine its ``simulation.mode`` names.

    Parameters
    ----------
    scenario : a validated :class:`~formtrack.scenario.Scenario`
    progress : optional callback receiving the simulated time (s) as the run advances

    Returns
    -------
    Trajectory
        With ``metadata["scenario"]`` set to the scenario's name.
    """
    traj = ENGINES[scenario.simulation.mode](scenario, progress)
    return replace(traj, metadata={**traj.metadata, "scenario": scenario.name})
