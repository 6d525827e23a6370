"""Agents and supervisor in one process over the in-process transport: the lock-step run is
the centralised sampled engine, sample for sample, and each law's traffic is what it needs."""

from __future__ import annotations

import contextlib
import threading
from typing import Any

import numpy as np
import pytest

from formtrack.agents.agent import run_agent
from formtrack.agents.record import recording_trajectory
from formtrack.agents.setup import agent_setup, supervisor_setup
from formtrack.agents.supervisor import Recording, run_supervisor
from formtrack.agents.transport import LocalHub, key_matcher
from formtrack.agents.wire import Keys
from formtrack.scenario import load_scenario
from formtrack.sim import simulate


def _scenario(law: str, velocities: str, unicycle: bool = False, tree: bool = False) -> Any:
    initial = [[0.2, -0.3], [1.9, 2.4], [3.1, 0.8], [2.2, 4.6]]
    robots: dict[str, Any] = {"initial": initial}
    if unicycle:
        robots = {"model": "unicycle", "initial": [[*p, 0.3 * i] for i, p in enumerate(initial)]}
    formation: dict[str, Any] = {"offsets": [[0.4, -1.1], [1.3, 0.2], [-0.7, -0.6]]}
    if tree:
        formation["parents"] = [4, 4, 1, None]
    return load_scenario(
        {
            "robots": robots,
            "formation": formation,
            "path": {"type": "circle", "center": [3.0, 3.0], "radius": 1.3, "omega": 0.23},
            "control": {"law": law, "velocities": velocities, "k": 1.7, "km": 0.9, "tau": 0.35},
            "simulation": {"mode": "sampled", "dt": 0.05, "t_final": 2.0},
            "sensing": {"quantization": 0.003},
        }
    )


def _run(scenario: Any) -> tuple[Recording, Any]:
    hub, keys = LocalHub(), Keys("test")
    rec = Recording()
    errors: list[BaseException] = []
    reports: dict[int, Any] = {}

    def agent(i: int) -> None:
        try:
            reports[i] = run_agent(agent_setup(scenario, i, keys), hub.transport())
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=agent, args=(i,)) for i in range(1, scenario.n_robots + 1)]
    for th in threads:
        th.start()
    source = hub.transport()
    try:
        reason = run_supervisor(supervisor_setup(scenario, keys), source, rec)
    finally:
        source.close()
    for th in threads:
        th.join(10.0)
    assert not errors, errors
    assert reason == "completed"
    return rec, recording_trajectory(supervisor_setup(scenario, keys).config, rec, {})


LAWS = [
    ("gamma1", "exact"),
    ("gamma2", "exact"),
    ("gamma1", "approximate"),
    ("gamma2", "approximate"),
]


@pytest.mark.parametrize(("law", "velocities"), LAWS)
@pytest.mark.parametrize("shape", ["chain-points", "tree-unicycles"])
def test_lockstep_equals_the_sampled_engine(law: str, velocities: str, shape: str) -> None:
    scenario = _scenario(law, velocities, unicycle="unicycles" in shape, tree="tree" in shape)
    _, traj = _run(scenario)
    ref = simulate(scenario)
    np.testing.assert_allclose(traj.states, ref.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(traj.commands, ref.commands, rtol=0, atol=1e-9)
    if velocities == "approximate":
        np.testing.assert_allclose(traj.deltas, ref.deltas, rtol=0, atol=1e-9)
    assert traj.integrals["e_norm"] == pytest.approx(ref.integrals["e_norm"], rel=1e-12)


def test_each_law_receives_what_it_needs_and_nothing_else() -> None:
    samples = 41
    for law, velocities in LAWS:
        rec, _ = _run(_scenario(law, velocities))
        got = {r["robot"]: r for r in rec.reports.values()}
        followers = (1, 2, 3)
        for i in followers:
            velocity = got[i]["received"]["velocity"]
            path = got[i]["received"]["path"]
            assert got[i]["received"]["pose"] == 2 * samples  # its own and its parent's
            assert velocity == (samples if (law, velocities) == ("gamma2", "exact") else 0)
            assert path == (samples if law == "gamma1" else 0)
        # gamma2 exact: a robot someone follows publishes its velocity every sample
        for i in (2, 3, 4):
            want = samples if (law, velocities) == ("gamma2", "exact") else 0
            assert got[i]["sent"]["velocity"] == want
        assert got[4]["received"]["path"] == samples and got[4]["received"]["pose"] == samples
        assert got[1]["sent"]["velocity"] == 0  # nobody follows R1


def test_key_expressions_match_as_zenoh_does() -> None:
    assert key_matcher("formtrack/f/pose/*").match("formtrack/f/pose/12")
    assert not key_matcher("formtrack/f/pose/*").match("formtrack/f/pose/1/x")
    assert key_matcher("formtrack/**").match("formtrack/f/pose/1")


def test_an_agent_on_another_scenario_is_refused_by_name(monkeypatch: pytest.MonkeyPatch) -> None:
    from formtrack.agents import agent
    from formtrack.errors import TransportError

    # An agent that starts after the refused run has ended waits for a supervisor that is
    # gone: let it give up soon.
    monkeypatch.setattr(agent, "START_TIMEOUT", 1.0)

    hub, keys = LocalHub(), Keys("test")
    scenario = _scenario("gamma1", "exact")
    other = scenario.to_dict()
    other["control"]["k"] = 1.8
    threads = [
        threading.Thread(
            target=lambda s=s, i=i: _quietly(run_agent, agent_setup(s, i, keys), hub.transport()),
        )
        for i, s in ((1, scenario), (2, scenario), (3, scenario), (4, load_scenario(other)))
    ]
    for th in threads:
        th.start()
    source = hub.transport()
    try:
        with pytest.raises(TransportError, match=r"^robot 4's agent runs another scenario"):
            run_supervisor(supervisor_setup(scenario, keys), source, Recording())
    finally:
        source.close()
    for th in threads:
        th.join(10.0)


def _quietly(f: Any, *args: Any) -> None:
    """Run ``f``; the agents of a refused run fail (their supervisor went away), as expected."""
    with contextlib.suppress(Exception):
        f(*args)


def test_impaired_lockstep_is_refused() -> None:
    from formtrack.agents.setup import check_decentralised
    from formtrack.errors import ScenarioError

    spec = _scenario("gamma1", "exact").to_dict()
    spec["transport"] = {"drop_rate": 0.1}
    with pytest.raises(ScenarioError, match=r"^transport\.drop_rate applies to --timing realtime"):
        check_decentralised(load_scenario(spec), "lockstep")
    check_decentralised(load_scenario(spec), "realtime")


def test_realtime_with_injected_loss_counts_it() -> None:
    """Real time on the in-process transport: every process on its own clock, a seeded 30 %
    loss where each receives. The run completes; what was lost, late and how old the inputs
    were is counted (statistics of the seeded loss, not timings)."""
    spec = _scenario("gamma2", "approximate").to_dict()
    spec["simulation"]["t_final"] = 1.0
    spec["transport"] = {"drop_rate": 0.3, "seed": 7}
    scenario = load_scenario(spec)
    hub, keys = LocalHub(), Keys("rt")
    reports: dict[int, Any] = {}
    errors: list[BaseException] = []

    def agent(i: int) -> None:
        try:
            setup = agent_setup(scenario, i, keys, None, "realtime")
            reports[i] = run_agent(setup, hub.transport())
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=agent, args=(i,)) for i in range(1, 5)]
    for th in threads:
        th.start()
    rec, source = Recording(), hub.transport()
    try:
        setup = supervisor_setup(scenario, keys, None, "realtime")
        assert run_supervisor(setup, source, rec) == "completed"
    finally:
        source.close()
    for th in threads:
        th.join(10.0)
    assert not errors, errors
    traj = recording_trajectory(setup.config, rec, {})
    assert traj is not None and traj.t.shape == (21,) and np.isfinite(traj.states).all()
    received = sum(sum(r["received"].values()) for r in reports.values())
    lost = sum(sum(r["lost"].values()) for r in reports.values())
    assert received > 150 and 0.15 * received < lost < 0.45 * received
    for i, r in reports.items():
        assert set(r["lost"]) == set(r["late"]) == {"pose", "velocity", "path", "cmd", "status"}
        used = "path" if i == 4 else "pose"  # the leader reads the path, followers a parent
        assert r["age_samples"][used]["max"] >= 0
    assert rec.source["age_samples"]["cmd"]["max"] >= 0
