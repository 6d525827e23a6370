"""formtrack: formation tracking of mobile-robot groups with exact or approximate velocities.

The Python API in a few lines::

    import formtrack as ft
    scenario = ft.load_scenario("paper-fig5a")      # a preset, a YAML file or a dict
    traj = ft.simulate(scenario)                    # a Trajectory record
    metrics = ft.compute_metrics(traj)              # e_tilde, delta_tilde, ...
    result = ft.run_scenario(scenario, Path("out")) # the CLI's run folder

Plots live in :mod:`formtrack.plotting` (the only package that imports matplotlib).
"""

from formtrack._types import Trajectory
from formtrack.errors import FormtrackError, RobotLinkError, SafetyStop, ScenarioError

__version__ = "0.1.0"

__all__ = [
    "FormtrackError",
    "RobotLinkError",
    "SafetyStop",
    "ScenarioError",
    "Trajectory",
    "__version__",
    "compute_metrics",
    "load_scenario",
    "parse_scenario",
    "run_scenario",
    "simulate",
]


def __getattr__(name: str) -> object:
    # Lazy: `import formtrack` stays light (no scipy, no pydantic) until these are used.
    if name in ("load_scenario", "parse_scenario"):
        from formtrack import scenario

        return getattr(scenario, name)
    if name == "simulate":
        from formtrack.sim import simulate

        return simulate
    if name == "compute_metrics":
        from formtrack.metrics import compute_metrics

        return compute_metrics
    if name == "run_scenario":
        from formtrack.workflows.runs import run_scenario

        return run_scenario
    raise AttributeError(f"module 'formtrack' has no attribute {name!r}")
