"""Decentralised runs with every agent its own process, over Zenoh on loopback: lock-step
equals the centralised sampled engine, message budgets hold, the run folder is complete and
bad transport configuration is one line before anything starts."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from formtrack.cli import main
from formtrack.errors import TransportError
from formtrack.files.yaml12 import dump_yaml
from formtrack.scenario import load_scenario
from formtrack.sim import simulate
from formtrack.workflows.records import read_trajectory_csv

pytest.importorskip("zenoh")

from formtrack.agents.launcher import agent_environment, launch, open_supervisor
from formtrack.agents.wire import Keys

LAWS = [
    ("gamma1", "exact"),
    ("gamma2", "exact"),
    ("gamma1", "approximate"),
    ("gamma2", "approximate"),
]
DT, T_FINAL = 0.05, 1.0
SAMPLES = round(T_FINAL / DT) + 1


def _spec(law: str, velocities: str, port: int | None = None) -> dict[str, Any]:
    spec: dict[str, Any] = {
        "name": f"{law}-{velocities}",
        "robots": {"initial": [[-1.0, 3.0], [2.0, 2.0], [2.0, 5.0]]},
        "formation": {"offsets": [[0.0, -4.0], [-3.0, 2.0]]},
        "path": {"type": "circle", "center": [3.0, 3.0], "radius": 1.0, "omega": 0.2},
        "control": {"law": law, "velocities": velocities, "k": 1.7, "km": 0.9, "tau": 0.35},
        "simulation": {"mode": "sampled", "dt": DT, "t_final": T_FINAL},
        "transport": {"timeout": 20.0},
    }
    if port is not None:
        spec["transport"]["listen"] = [f"tcp/127.0.0.1:{port}"]
    return spec


class Run:
    """One decentralised run: its scenario, record, message counts and stop reason."""

    def __init__(self, scenario: Any, traj: Any, communication: Any, reason: str) -> None:
        self.scenario, self.traj, self.reason = scenario, traj, reason
        self.communication = communication


def _launch(spec: dict[str, Any], folder: Path) -> Run:
    scenario = load_scenario(spec)
    path = folder / "scenario.yaml"
    path.write_text(dump_yaml(scenario.to_dict(), sort_keys=False))
    keys = Keys(str(spec["name"]))
    result = launch(scenario, path, folder, keys, open_supervisor(scenario))
    assert result.error is None, result.stop_reason
    return Run(scenario, result.trajectory, result.communication, result.stop_reason)


def _cli(spec: dict[str, Any], folder: Path) -> Run:
    """The same through ``formtrack live --decentralised``, read back from its run folder."""
    file = folder / "s.yaml"
    file.write_text(dump_yaml(spec, sort_keys=False))
    out = folder / "run"
    argv = ["live", str(file), "--decentralised", "--timing", "lockstep", "--out", str(out)]
    assert main([*argv, "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    traj = read_trajectory_csv(out / "trajectory.csv")
    return Run(load_scenario(spec), traj, metrics["communication"], metrics["stop_reason"])


#: The run that goes through the command line (and leaves its folder for the checks below).
CLI_RUN = ("gamma2", "approximate")
#: Experiment 3 (unicycles, 3 mm camera grid, Create wheel limits and mm/s commands), cut short.
EXP3_DURATION = 0.4


def _exp3(folder: Path) -> Run:
    scenario = load_scenario("paper-exp3-sampled")
    path = folder / "scenario.yaml"
    path.write_text(dump_yaml(scenario.to_dict(), sort_keys=False))
    session = open_supervisor(scenario)
    result = launch(scenario, path, folder, Keys("exp3"), session, EXP3_DURATION)
    assert result.error is None, result.stop_reason
    short = scenario.to_dict()
    short["simulation"]["t_final"] = EXP3_DURATION
    return Run(load_scenario(short), result.trajectory, result.communication, result.stop_reason)


def _tree20() -> dict[str, Any]:
    """20 robots in a binary tree (R1 leads, R_i follows R_(i // 2)), gamma2 exact."""
    spec = _spec("gamma2", "exact")
    spec["name"] = "tree20"
    spec["robots"] = {"count": 20, "layout": {"origin": [0.0, 0.0], "spacing": [0.5, 0.1]}}
    spec["formation"] = {"parents": [None, *(i // 2 for i in range(2, 21))], "repeat": [-0.4, 0.1]}
    return spec


def _remote(spec: dict[str, Any], folder: Path) -> Run:
    """Agents started by hand, as on other hosts: each its own copy of the scenario whose
    transport section says where the supervisor is; the supervisor starts none."""
    scenario = load_scenario(spec)
    session = open_supervisor(scenario)
    procs = []
    for i in (1, 2, 3):
        here = {"listen": ["tcp/127.0.0.1:0"], "connect": session.listen, "timeout": 20.0}
        mine = {**spec, "transport": here}
        file = folder / f"host{i}.yaml"
        file.write_text(dump_yaml(mine, sort_keys=False))
        argv = ["agent", str(file), "--robot", str(i), "--fleet", spec["name"], "--quiet"]
        procs.append(
            subprocess.Popen([sys.executable, "-m", "formtrack", *argv], env=agent_environment())
        )
    try:
        path = folder / "scenario.yaml"
        path.write_text(dump_yaml(scenario.to_dict(), sort_keys=False))
        keys = Keys(spec["name"])
        result = launch(scenario, path, folder, keys, session, spawn=False, start_timeout=120.0)
    finally:
        for p in procs:  # they leave when the supervisor's token goes (a safety net here)
            try:
                p.wait(60.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    assert result.error is None, result.stop_reason
    assert [p.returncode for p in procs] == [0, 0, 0]
    return Run(scenario, result.trajectory, result.communication, result.stop_reason)


def _realtime(folder: Path) -> Any:
    """gamma2 (exact) in real time with an injected 3 ms delay and a seeded 10 % loss."""
    spec = _spec("gamma2", "exact")
    spec["name"] = "realtime"
    spec["transport"] |= {"delay_ms": 3.0, "drop_rate": 0.1, "seed": 3}
    scenario = load_scenario(spec)
    path = folder / "scenario.yaml"
    path.write_text(dump_yaml(scenario.to_dict(), sort_keys=False))
    session = open_supervisor(scenario)
    return launch(scenario, path, folder, Keys("realtime"), session, timing="realtime")


def _stopped(folder: Path) -> Any:
    """A long run whose stop request (what SIGINT sets) comes after sample 10, its three
    agents packed in one process."""
    spec = _spec("gamma1", "approximate")
    spec["name"], spec["simulation"]["t_final"] = "stopped", 1000.0
    scenario = load_scenario(spec)
    path = folder / "scenario.yaml"
    path.write_text(dump_yaml(scenario.to_dict(), sort_keys=False))
    stop = threading.Event()

    def request(k: int) -> None:
        if k == 10:
            stop.set()

    session = open_supervisor(scenario)
    # The three agents in one process (each its own Zenoh session).
    keys = Keys("stopped")
    return launch(scenario, path, folder, keys, session, None, stop, None, request, per_process=3)


def _hung(folder: Path) -> Any:
    """A long gamma1 (exact) run whose robot 2 agent is SIGSTOPped at sample 10."""
    spec = _spec("gamma1", "exact")
    spec["name"], spec["simulation"]["t_final"] = "hung", 1000.0
    scenario = load_scenario(spec)
    path = folder / "scenario.yaml"
    path.write_text(dump_yaml(scenario.to_dict(), sort_keys=False))
    pids: list[int] = []

    def freeze(k: int) -> None:
        if k == 10:
            os.kill(pids[1], signal.SIGSTOP)

    return launch(
        scenario, path, folder, Keys("hung"), open_supervisor(scenario),
        on_started=pids.extend, on_sample=freeze,
    )  # fmt: skip


def _killed(folder: Path) -> Any:
    """A long gamma2 (exact) run whose robot 2 agent is SIGKILLed at sample 10."""
    spec = _spec("gamma2", "exact")
    spec["name"], spec["simulation"]["t_final"] = "killed", 1000.0
    scenario = load_scenario(spec)
    path = folder / "scenario.yaml"
    path.write_text(dump_yaml(scenario.to_dict(), sort_keys=False))
    pids: list[int] = []

    def kill(k: int) -> None:
        if k == 10:
            os.kill(pids[1], signal.SIGKILL)

    return launch(
        scenario, path, folder, Keys("killed"), open_supervisor(scenario),
        on_started=pids.extend, on_sample=kill,
    )  # fmt: skip


#: The run whose agents are started by hand, as on other hosts.
REMOTE_RUN = ("gamma1", "exact")


def _build(law: str, velocities: str, folder: Path) -> Any:
    special = {
        "exp3": _exp3, "killed": _killed, "stopped": _stopped, "realtime": _realtime,
        "hung": _hung,
        "tree20": lambda f: _launch(_tree20(), f),
    }  # fmt: skip
    if law in special:
        return special[law](folder)
    if (law, velocities) == REMOTE_RUN:
        return _remote(_spec(law, velocities), folder)
    run = _cli if (law, velocities) == CLI_RUN else _launch
    return run(_spec(law, velocities), folder)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], Any]:
    """Every decentralised run of this module, each fleet on its own keys and port (they share
    nothing but the machine): the four laws (one through the CLI, one with agents started by
    hand), Experiment 3, a killed agent, a stop request and real time at the same time, then
    the twenty agents of the tree (process start-up is the cost: a wave at a time)."""
    out: dict[tuple[str, str], Any] = {}
    errors: list[BaseException] = []
    waves = [
        [*LAWS, ("exp3", ""), ("killed", ""), ("stopped", ""), ("realtime", ""), ("hung", "")],
        [("tree20", "")],
    ]
    folders = {
        lv: tmp_path_factory.mktemp("-".join(filter(None, lv))) for wave in waves for lv in wave
    }

    def one(lv: tuple[str, str]) -> None:
        try:
            out[lv] = _build(*lv, folders[lv])
        except BaseException as exc:
            errors.append(exc)

    for wave in waves:
        threads = [threading.Thread(target=one, args=(lv,)) for lv in wave]
        for th in threads:
            th.start()
        for th in threads:
            th.join(300.0)
    assert not errors, errors
    return out


@pytest.mark.parametrize(("law", "velocities"), LAWS)
def test_lockstep_processes_equal_the_sampled_engine(
    runs: dict[tuple[str, str], Run], law: str, velocities: str
) -> None:
    """gamma1 exact ran with agents started by hand, each with its own transport section."""
    run = runs[(law, velocities)]
    assert run.reason == "completed"
    ref = simulate(run.scenario)
    assert run.traj.t.shape == ref.t.shape == (SAMPLES,)
    np.testing.assert_allclose(run.traj.states, ref.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.traj.commands, ref.commands, rtol=0, atol=1e-9)


@pytest.mark.parametrize(("law", "velocities"), LAWS)
def test_message_budgets(runs: dict[tuple[str, str], Run], law: str, velocities: str) -> None:
    agents = {a["robot"]: a for a in runs[(law, velocities)].communication["agents"]}
    exact2 = (law, velocities) == ("gamma2", "exact")
    for i in (1, 2):  # followers
        assert agents[i]["received"]["velocity"] == (SAMPLES if exact2 else 0)
        assert agents[i]["received"]["path"] == (SAMPLES if law == "gamma1" else 0)
        assert agents[i]["received"]["pose"] == 2 * SAMPLES
    for i in (2, 3):  # robots someone follows: a gamma2 (exact) parent publishes every sample
        assert agents[i]["sent"]["velocity"] == (SAMPLES if exact2 else 0)
    assert agents[3]["received"] == {
        "pose": SAMPLES, "velocity": 0, "path": SAMPLES, "cmd": 0, "status": 0
    }  # fmt: skip
    for a in agents.values():
        assert a["sent"]["cmd"] == a["sent"]["status"] == SAMPLES
        assert set(a["latency_ms"]) == {"p50", "p99", "max"}
        assert a["latency_ms"]["max"] is not None
        assert a["bytes_sent"] == SAMPLES * (32 + 88 + (32 if a["sent"]["velocity"] else 0))


def test_the_cli_writes_a_normal_run_folder(
    runs: dict[tuple[str, str], Run], tmp_path_factory: pytest.TempPathFactory
) -> None:
    out = next(tmp_path_factory.getbasetemp().glob("gamma2-approximate*")) / "run"
    names = {p.name for p in out.iterdir()}
    assert {"trajectory.csv", "metrics.json", "events.jsonl", "scenario.yaml", "agents"} <= names
    assert sorted(p.name for p in (out / "agents").iterdir()) == [
        "agent-1.log", "agent-2.log", "agent-3.log"
    ]  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["engine"] == "decentralised" and metrics["stop_reason"] == "completed"
    assert [a["robot"] for a in metrics["communication"]["agents"]] == [1, 2, 3]
    ref = simulate(runs[CLI_RUN].scenario)
    assert metrics["e_tilde"] == pytest.approx(float(ref.integrals["e_norm"]), rel=1e-9)
    events = [json.loads(line)["event"] for line in (out / "events.jsonl").read_text().splitlines()]
    assert events == ["start", "agents_started", "agents_ready", "stop"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_port_in_use_is_one_line_before_anything_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        file = tmp_path / "s.yaml"
        file.write_text(dump_yaml(_spec("gamma1", "exact", port), sort_keys=False))
        out = tmp_path / "run"
        status = main(["live", str(file), "--decentralised", "--out", str(out)])
        assert status == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Address already in use" in err
        assert err.startswith("formtrack: error: the supervisor: cannot open the Zenoh session")
        assert not out.exists()
        status = main(["agent", str(file), "--robot", "1", "--listen", f"tcp/127.0.0.1:{port}"])
        assert status == 2
        assert capsys.readouterr().err.startswith("formtrack: error: robot 1's agent: cannot open")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--robot", "4"], r"--robot must be 1\.\.3 \(the scenario's robots\), got 4"),
        (["--robot", "1", "--connect", "tcp/x"], r"--connect must give tcp/<host>:<port>"),
        (["--robot", "1", "--fleet", "a/b"], r"--fleet must be 1-64 letters"),
        (["--robot", "0"], r"--robot must be 1\.\.3 \(the scenario.s robots\), got 0"),
    ],
)
def test_bad_agent_options_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    file = tmp_path / "s.yaml"
    file.write_text(dump_yaml(_spec("gamma1", "exact"), sort_keys=False))
    assert main(["agent", str(file), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert __import__("re").search(message, err), err


def test_unicycles_of_experiment_3_equal_the_sampled_engine(runs: dict[Any, Any]) -> None:
    run = runs[("exp3", "")]
    ref = simulate(run.scenario)
    assert run.traj.t.shape == ref.t.shape == (round(EXP3_DURATION / 0.008) + 1,)
    np.testing.assert_allclose(run.traj.states, ref.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.traj.commands, ref.commands, rtol=0, atol=1e-9)


def test_a_killed_agent_stops_the_run_and_is_named(runs: dict[Any, Any]) -> None:
    result = runs[("killed", "")]
    assert isinstance(result.error, TransportError)
    assert "robot 2's agent" in result.stop_reason
    assert result.trajectory is not None and 11 <= result.trajectory.t.shape[0] < 20001
    events = [e["event"] for e in result.events]
    assert events[-1] == "stop" and "agent_killed" not in events  # the others left by themselves
    exits = {e["robot"]: e["status"] for e in result.events if e["event"] == "agent_exit"}
    assert exits[2] == -signal.SIGKILL
    reports = {a["robot"]: a for a in result.communication["agents"]}
    assert reports[2]["reported"] is False
    for i in (1, 3):  # the others sent their counts before they left
        assert reports[i]["complete"] is False and reports[i]["sent"]["cmd"] >= 10


def test_a_stop_request_ends_the_run_after_the_sample(runs: dict[Any, Any]) -> None:
    result = runs[("stopped", "")]
    started = next(e for e in result.events if e["event"] == "agents_started")
    assert len(started["pids"]) == 1  # --agents-per-process 3: one process
    assert all(a["complete"] is False for a in result.communication["agents"])
    assert result.stop_reason in ("interrupted", "interrupted (a stop signal)")
    assert result.trajectory is not None and result.trajectory.t.shape[0] in (11, 12)
    events = [e["event"] for e in result.events]
    assert "agent_killed" not in events and events[-1] == "stop"


def test_twenty_agent_processes_on_a_tree_equal_the_sampled_engine(runs: dict[Any, Any]) -> None:
    run = runs[("tree20", "")]
    assert run.scenario.is_tree and run.reason == "completed"
    ref = simulate(run.scenario)
    np.testing.assert_allclose(run.traj.states, ref.states, rtol=0, atol=1e-9)
    agents = {a["robot"]: a for a in run.communication["agents"]}
    for i in range(2, 21):  # each follower reads its parent's velocity, and only its parent's
        assert agents[i]["received"]["velocity"] == SAMPLES
    for i in range(1, 21):  # R1..R10 have followers: they publish their velocity every sample
        assert agents[i]["sent"]["velocity"] == (SAMPLES if i <= 10 else 0)


def test_realtime_processes_with_injected_delay_and_loss(runs: dict[Any, Any]) -> None:
    result = runs[("realtime", "")]
    assert result.error is None, result.stop_reason
    assert result.stop_reason == "completed" and result.trajectory.t.shape == (SAMPLES,)
    assert result.trajectory.metadata["timing"] == "realtime"
    agents = result.communication["agents"]
    received = sum(sum(a["received"].values()) for a in agents)
    lost = sum(sum(a["lost"].values()) for a in agents)
    assert 0 < lost < 0.3 * received  # the seeded 10 % (plus any real loss)
    assert all(a["sent"]["cmd"] >= 1 for a in agents)


def test_a_hung_agent_is_gone_after_the_lease_and_named(runs: dict[Any, Any]) -> None:
    """SIGSTOP: the agent's links stay open, so only Zenoh's lease (1 s) or the others'
    transport.timeout (20 s here) can tell; the run stops naming it, and the frozen process
    is killed by its pid once the others have left."""
    result = runs[("hung", "")]
    assert isinstance(result.error, TransportError)
    assert "robot 2's agent" in result.stop_reason
    killed = [e["robot"] for e in result.events if e["event"] == "agent_killed"]
    assert killed == [2]


def test_decentralised_options_without_decentralised_are_refused(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["live", "paper-exp3-sampled", "--emulate", "--timing", "realtime"]) == 2
    assert capsys.readouterr().err == (
        "formtrack: error: --timing applies to formtrack live --decentralised\n"
    )
    argv = ["live", "paper-exp3-sampled", "--decentralised", "--agents-per-process", "0"]
    assert main(argv) == 2
    assert "--agents-per-process must be >= 1, got 0" in capsys.readouterr().err
