"""The decentralised commands: ``formtrack agent`` and ``formtrack live --decentralised``.

``cli.build_parser`` calls :func:`add_agent_parser`; ``formtrack live --decentralised``
(:mod:`formtrack.cli.live`) calls :func:`run_decentralised`. Zenoh is imported inside the
commands; every user error is one line and exit status 2, before any robot moves.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import signal
import threading
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

from formtrack.cli._common import positive
from formtrack.errors import ScenarioError

#: How long a supervisor waits for agents started by hand on other hosts (s).
REMOTE_START = 600.0


def _fleet(args: argparse.Namespace, scenario: Any) -> Any:
    from formtrack.agents.wire import Keys

    if args.fleet is not None:
        return Keys(args.fleet)
    name = re.sub(r"[^A-Za-z0-9_-]+", "-", scenario.name or "fleet").strip("-")[:64]
    return Keys(name or "fleet")


def _endpoints(flag: str, given: list[str] | None, listening: bool) -> list[str] | None:
    from formtrack.scenario.transport import endpoint_problem

    for text in given or []:
        problem = endpoint_problem(text, listening)
        if problem is not None:
            raise ScenarioError(f"{flag} {problem}, got {text!r}")
    return given


def _cmd_agent(args: argparse.Namespace) -> int:
    from formtrack.agents.agent import run_agent
    from formtrack.agents.setup import agent_setup, check_decentralised, transport_spec
    from formtrack.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    check_decentralised(scenario, args.timing)
    keys = _fleet(args, scenario)
    if len(set(args.robot)) != len(args.robot):
        raise ScenarioError(f"--robot lists a robot twice, got {args.robot}")
    setups = [agent_setup(scenario, r, keys, args.duration, args.timing) for r in args.robot]
    spec = transport_spec(scenario)
    listen = _endpoints("--listen", args.listen, True) or spec.listen
    connect = _endpoints("--connect", args.connect, False) or spec.connect
    from formtrack.agents.zenoh_link import ZenohTransport

    # Each agent its own session (they talk only through Zenoh, in one process or not); all
    # are opened before any runs, so a port in use stops them all before anything moves.
    transports: list[Any] = []
    try:
        for setup in setups:
            mode = args.mode or spec.mode
            name = setup.name
            transports.append(
                ZenohTransport(mode, listen, connect, spec.scouting, name, spec.lease)
            )
        reports = _run_agents(run_agent, setups, transports)
    finally:
        for transport in transports:
            transport.close()
    if not args.quiet:
        for report in reports:
            print(json.dumps(report))
    return 0


def _run_agents(run: Any, setups: list[Any], transports: list[Any]) -> list[Any]:
    """Run the agents, one a thread; the first failure is the command's."""
    if len(setups) == 1:
        return [run(setups[0], transports[0])]
    results: dict[int, Any] = {}
    errors: list[BaseException] = []

    def one(j: int) -> None:
        try:
            results[j] = run(setups[j], transports[j])
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=one, args=(j,)) for j in range(len(setups))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    if errors:
        raise errors[0]
    return [results[j] for j in range(len(setups))]


def _new_folder(out: Path | None, name: str) -> Path:
    from formtrack.files import hold_folder

    if out is None:
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        out = Path("runs") / f"decentralised-{name}-{stamp}"
    hold_folder(out, refusal="exists and is not an empty folder; a live log is never overwritten")
    return out


def run_decentralised(args: argparse.Namespace) -> int:
    """``formtrack live SCENARIO --decentralised``: the supervisor, one agent process per
    robot, and a normal run folder (``trajectory.csv``, ``metrics.json`` with
    ``communication``, ``events.jsonl``, ``agents/agent-<i>.log``)."""
    from formtrack.agents.launcher import launch, open_supervisor
    from formtrack.agents.setup import check_decentralised
    from formtrack.files import atomic_write_text, check_writable
    from formtrack.scenario import load_scenario

    if args.emulate:
        raise ScenarioError(
            "--decentralised --emulate is not built yet (the agents drive simulated robots); "
            "leave out --emulate"
        )
    args.timing = args.timing or "lockstep"
    if args.agents_per_process is None:
        args.agents_per_process = 1
    scenario = load_scenario(args.scenario)
    check_decentralised(scenario, args.timing)
    keys = _fleet(args, scenario)
    if args.agents_per_process < 1:
        raise ScenarioError(f"--agents-per-process must be >= 1, got {args.agents_per_process}")
    if args.remote_agents and (scenario.transport is None or not scenario.transport.listen):
        raise ScenarioError(
            "--remote-agents needs transport.listen in the scenario (an endpoint the agents' "
            "hosts reach, e.g. tcp/0.0.0.0:7447), got none"
        )
    session = open_supervisor(scenario)  # a port in use: one line, before any folder
    try:
        folder = _new_folder(args.out, keys.fleet)
        check_writable(folder, what="--out")
        folder.mkdir(parents=True, exist_ok=True)
        scenario_file = folder / "scenario.yaml"
        atomic_write_text(scenario_file, scenario.to_yaml())
    except BaseException:
        session.transport.close()
        raise
    stop = threading.Event()
    if args.remote_agents:
        where = " ".join(f"--connect {e}" for e in session.listen)
        print(
            f"waiting for {scenario.n_robots} agents: on each robot's host run "
            f"formtrack agent SCENARIO --robot I --fleet {keys.fleet} {where} "
            "(with that host's reachable address)",
            flush=True,
        )
    local = not args.remote_agents
    with _stop_on_signals(stop):
        result = launch(
            scenario, scenario_file, folder, keys, session, args.duration, stop,
            spawn=local, start_timeout=60.0 if local else REMOTE_START, timing=args.timing,
            per_process=args.agents_per_process,
        )  # fmt: skip
    metrics = _write_run(result, folder)
    if not args.quiet:
        print(_summary(metrics, folder))
    if stop.is_set():
        return 130
    if result.error is not None:
        raise result.error
    return 0


@contextlib.contextmanager
def _stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """SIGINT and SIGTERM end the run after the current sample (the folder is still written).
    Off the main thread (a test calling the CLI from a thread) signals stay as they are."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def handler(signum: int, frame: Any) -> None:
        stop.set()

    for s in previous:
        signal.signal(s, handler)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _write_run(result: Any, folder: Path) -> dict[str, Any]:
    from formtrack.workflows.live import write_events, write_record

    traj = result.trajectory
    facts: dict[str, Any] = {}
    if traj is not None:
        facts = {k: traj.metadata.get(k) for k in ("scenario", "law", "mode", "timing")}
    facts |= {
        "engine": "decentralised",
        "stop_reason": result.stop_reason,
        "communication": result.communication,
    }
    metrics = write_record(traj, folder, facts)
    write_events(result.events, folder / "events.jsonl")
    return metrics


def _summary(metrics: dict[str, Any], folder: Path) -> str:
    agents = metrics["communication"]["agents"]
    sent = sum(sum(a["sent"].values()) for a in agents)
    got = sum(sum(a["received"].values()) for a in agents)
    rows = [
        ("stop_reason", str(metrics["stop_reason"])),
        ("agents", f"{len(agents)} ({sent} messages sent, {got} received)"),
        ("e_tilde", f"{metrics['e_tilde']:.6g}" if "e_tilde" in metrics else "-"),
        ("wrote", str(folder)),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


DECENTRALISED_ONLY = ("timing", "fleet", "agents_per_process", "remote_agents")


def refuse_decentralised_options(args: argparse.Namespace) -> None:
    """``formtrack live`` without ``--decentralised``: its options are an error, not ignored.

    Raises
    ------
    ScenarioError
        Naming the first such option given.
    """
    for key in DECENTRALISED_ONLY:
        if getattr(args, key, None) not in (None, False):
            flag = "--" + key.replace("_", "-")
            raise ScenarioError(f"{flag} applies to formtrack live --decentralised")


def add_decentralised_options(parser: argparse.ArgumentParser) -> None:
    """``--decentralised``, ``--timing`` and ``--fleet`` of ``formtrack live``."""
    parser.add_argument(
        "--decentralised",
        action="store_true",
        help="one agent process per robot over Zenoh (docs/decentralised.md)",
    )
    parser.add_argument(
        "--timing",
        choices=["lockstep", "realtime"],
        default=None,
        help="lockstep: each sample when its inputs arrived; realtime: each on its own clock",
    )
    parser.add_argument("--fleet", default=None, help="the fleet's key chunk (default its name)")
    parser.add_argument(
        "--agents-per-process",
        type=int,
        default=None,
        metavar="K",
        help="pack K agents into each process (each keeps its own Zenoh session)",
    )
    parser.add_argument(
        "--remote-agents",
        action="store_true",
        help="start no agent here: wait for `formtrack agent` on other hosts (transport.listen)",
    )


def add_agent_parser(sub: Any) -> None:
    """Add ``agent`` to the ``formtrack`` sub-parsers."""
    ag = sub.add_parser("agent", help="run robot I's agent of a decentralised run")
    ag.add_argument("scenario", help="scenario YAML file or preset name")
    ag.add_argument(
        "--robot",
        type=int,
        action="append",
        required=True,
        metavar="I",
        help="robot number 1..n (repeat it to run several agents in this process)",
    )
    ag.add_argument("--fleet", default=None, help="the fleet's key chunk (default its name)")
    ag.add_argument("--listen", action="append", metavar="ENDPOINT", help="e.g. tcp/0.0.0.0:7447")
    ag.add_argument("--connect", action="append", metavar="ENDPOINT", help="e.g. tcp/host:7447")
    ag.add_argument("--mode", choices=["peer", "client"], default=None)
    ag.add_argument("--duration", type=positive, default=None, help="seconds (default t_final)")
    ag.add_argument("--timing", choices=["lockstep", "realtime"], default="lockstep")
    ag.add_argument("--quiet", action="store_true")
    ag.set_defaults(func=_cmd_agent)
