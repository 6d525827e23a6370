"""From a scenario to what its agents and its supervisor run, and what a decentralised run
cannot do yet (refused in one line before anything starts)."""

from __future__ import annotations

import hashlib
import json

from formtrack.agents.agent import AgentSetup
from formtrack.agents.realtime import Impairment
from formtrack.agents.supervisor import SupervisorSetup
from formtrack.agents.wire import Keys
from formtrack.controller import ControllerConfig
from formtrack.errors import ScenarioError
from formtrack.scenario import Scenario
from formtrack.scenario.transport import TransportSpec

TIMINGS = ("lockstep", "realtime")


def transport_spec(scenario: Scenario) -> TransportSpec:
    """The scenario's ``transport`` section, or the defaults."""
    return scenario.transport if scenario.transport is not None else TransportSpec()


def check_decentralised(scenario: Scenario, timing: str) -> None:
    """Refuse what the decentralised runtime does not do (yet), naming the field.

    Raises
    ------
    ScenarioError
        Avoidance (it needs every robot's position), sensing latency, dropped frames or a
        communication delay in sensing (a transport has its own), an injected transport delay
        or loss in lock-step (it would wait for what is dropped), or an unknown timing.
    """
    if timing not in TIMINGS:
        raise ScenarioError(f"--timing must be one of {', '.join(TIMINGS)}, got {timing!r}")
    if scenario.safety.avoidance_radius != 0:
        raise ScenarioError(
            "safety.avoidance_radius must be 0 for a decentralised run (the avoidance term reads "
            f"every robot's position), got {scenario.safety.avoidance_radius:g}"
        )
    for key in ("latency_steps", "drop_rate", "comm_delay_steps"):
        value = getattr(scenario.sensing, key)
        if value != 0:
            raise ScenarioError(
                f"sensing.{key} must be 0 for a decentralised run (the transport carries the "
                f"delays and losses: transport.delay_ms, transport.drop_rate), got {value:g}"
            )
    spec = transport_spec(scenario)
    for key in ("delay_ms", "drop_rate"):
        value = getattr(spec, key)
        if value != 0 and timing == "lockstep":
            raise ScenarioError(
                f"transport.{key} applies to --timing realtime (a lock-step run waits for every "
                f"input), got {value:g}"
            )


def scenario_digest(scenario: Scenario) -> str:
    """SHA-256 of the resolved scenario without its ``transport`` section (each host has its
    own endpoints) and ``name``: what every agent of one run must share."""
    data = scenario.to_dict()
    for key in ("transport", "name", "description"):
        data.pop(key, None)
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def controller_config(scenario: Scenario) -> ControllerConfig:
    """The controller every agent runs its robot's row of (no avoidance, no delay)."""
    return ControllerConfig(
        scenario.build_formation(),
        scenario.build_path(),
        scenario.build_law(),
        scenario.build_model(),
        scenario.simulation.dt,
    )


def sample_count(scenario: Scenario, duration: float | None) -> int:
    """Samples k = 0 .. K of a run of ``duration`` seconds (default ``simulation.t_final``)."""
    d = scenario.simulation.t_final if duration is None else duration
    return round(d / scenario.simulation.dt) + 1


def impairment(scenario: Scenario, receiver: int) -> Impairment:
    """The injected delay and loss of ``transport`` where robot ``receiver`` (0: the
    supervisor) receives."""
    spec = transport_spec(scenario)
    return Impairment(spec.delay_ms / 1000.0, spec.drop_rate, spec.seed, receiver)


def agent_setup(
    scenario: Scenario,
    robot: int,
    keys: Keys,
    duration: float | None = None,
    timing: str = "lockstep",
) -> AgentSetup:
    """Robot number ``robot`` (1-based)'s agent.

    Raises
    ------
    ScenarioError
        ``--robot`` outside 1..n.
    """
    n = scenario.n_robots
    if not 1 <= robot <= n:
        raise ScenarioError(f"--robot must be 1..{n} (the scenario's robots), got {robot}")
    config = controller_config(scenario)
    timeout = transport_spec(scenario).timeout
    samples = sample_count(scenario, duration)
    digest = scenario_digest(scenario)
    return AgentSetup(
        config, robot - 1, keys, samples, timeout, digest, timing, impairment(scenario, robot)
    )


def supervisor_setup(
    scenario: Scenario, keys: Keys, duration: float | None = None, timing: str = "lockstep"
) -> SupervisorSetup:
    """The supervisor of the scenario's run."""
    return SupervisorSetup(
        controller_config(scenario),
        scenario.initial_states(),
        scenario.build_sensing(),
        keys,
        sample_count(scenario, duration),
        transport_spec(scenario).timeout,
        digest=scenario_digest(scenario),
        timing=timing,
        impairment=impairment(scenario, 0),
    )
