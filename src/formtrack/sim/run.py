"""The front door of the engines: a validated scenario in, a trajectory record out.

``simulation.engine`` picks the sampled-data implementation: ``reference`` is
:func:`formtrack.sim.sampled.simulate_sampled` (every sensing and safety feature), ``compiled``
the numba engine of :mod:`formtrack.sim.compiled.engine` (ideal or quantised sensing, no avoidance;
needs the ``fast`` extra), and ``auto`` (the default) takes the compiled engine when the
scenario is within its scope, numba is installed and the fleet has at least
:data:`COMPILED_MIN_ROBOTS` robots (below that the reference engine finishes before the compiled
kernels would load).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from formtrack._types import Trajectory
from formtrack.errors import FormtrackError
from formtrack.models import PointModel
from formtrack.safety import Avoidance
from formtrack.scenario import Scenario
from formtrack.sim.compiled import engine as compiled
from formtrack.sim.continuous import choose_solver, simulate_continuous
from formtrack.sim.exact import simulate_exact
from formtrack.sim.sampled import simulate_sampled

Progress = Callable[[float], None]
Engine = Callable[[Scenario, Progress | None], Trajectory]

#: ``engine: auto`` runs fleets of at least this many robots on the compiled engine.
COMPILED_MIN_ROBOTS = 64


def _continuous(s: Scenario, progress: Progress | None) -> Trajectory:
    sim = s.simulation
    model = s.build_model()
    method = sim.method
    path = s.build_path()
    if (
        method == "auto"
        and isinstance(model, PointModel)
        and path.harmonics() is not None
        and choose_solver(s.build_law(), sim.t_final) != "DOP853"
    ):
        # A stiff point-robot loop on a closed-form path: the exact solution is both
        # faster than an implicit solver and free of its error.
        method = "exact"
    if method == "exact":
        if not isinstance(model, PointModel):
            raise FormtrackError(
                "simulation.method 'exact' solves point robots; for unicycles the controlled "
                "points follow the same solution (run the point-robot scenario)"
            )
        return simulate_exact(
            s.build_formation(), s.build_path(), s.build_law(), s.initial_positions(), s.time_grid()
        )
    return simulate_continuous(
        s.build_formation(),
        s.build_path(),
        s.build_law(),
        s.initial_states(),
        s.time_grid(),
        model=model,
        method=sim.method,
        rtol=sim.rtol,
        atol=sim.atol,
        progress=progress,
    )


def _sampled(s: Scenario, progress: Progress | None) -> Trajectory:
    sim = s.simulation
    return simulate_sampled(
        s.build_formation(),
        s.build_path(),
        s.build_law(),
        s.initial_states(),
        sim.t_final,
        sim.dt,
        model=s.build_model(),
        sensing=s.build_sensing(),
        safety=Avoidance(s.safety.avoidance_radius, s.safety.avoidance_gain),
        output_every=round(s.output_dt / sim.dt),
        progress=progress,
    )


def _compiled(s: Scenario, progress: Progress | None) -> Trajectory:
    result = compiled.simulate_scenarios([s], record=True, progress=progress)
    return compiled.member_trajectory(result, 0, s.build_path(), s.build_model())


#: Engines by name: ``simulation.mode`` continuous, and the two sampled-data engines.
ENGINES: dict[str, Engine] = {
    "continuous": _continuous,
    "sampled": _sampled,
    "compiled": _compiled,
}


def choose_engine(scenario: Scenario, batch: int = 1) -> str:
    """The key of :data:`ENGINES` that runs ``scenario`` (``batch`` variants of it at once).

    Raises
    ------
    FormtrackError
        ``simulation.engine: compiled`` without numba installed (a one-line hint).
    """
    sim = scenario.simulation
    if sim.mode == "continuous":
        return "continuous"
    if sim.engine == "reference":
        return "sampled"
    if sim.engine == "compiled":
        if not compiled.available():
            raise FormtrackError(compiled.NUMBA_HINT)
        return "compiled"
    big = scenario.n_robots * batch >= COMPILED_MIN_ROBOTS
    if big and compiled.scenario_limits(scenario) is None and compiled.available():
        return "compiled"
    return "sampled"


def simulate(scenario: Scenario, progress: Progress | None = None) -> Trajectory:
    """Run ``scenario`` on the engine :func:`choose_engine` picks.

    Parameters
    ----------
    scenario : a validated :class:`~formtrack.scenario.Scenario`
    progress : optional callback receiving the simulated time (s) as the run advances

    Returns
    -------
    Trajectory
        With ``metadata["scenario"]`` set to the scenario's name.

    Raises
    ------
    NonFiniteError
        A state became NaN or infinite (the time, the robot and the likely cause).
    SolverBudgetError
        The continuous engine's solver used up its budget of evaluations.
    """
    # A diverging run overflows on its way to inf: no numpy warnings, the engines' finite
    # check (formtrack.sim.finite) turns the first non-finite state into one error line.
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        traj = ENGINES[choose_engine(scenario)](scenario, progress)
    return replace(traj, metadata={**traj.metadata, "scenario": scenario.name})
