"""A decentralised run on one machine: the supervisor here, one agent process per robot.

:func:`launch` opens the supervisor's Zenoh session first (a port in use or an endpoint Zenoh
refuses is one line before any agent starts), starts ``formtrack agent SCENARIO --robot i``
for every robot (each listens on a loopback port of its own choosing and connects to the
supervisor; Zenoh's gossip connects the agents to each other), runs the lock-step supervisor
and collects every agent's report. However the run ends, the supervisor's session closes
(the agents see its token go and leave) and an agent still running after a grace period is
killed by its process id. Each agent's output goes to ``agents/agent-<i>.log`` in the run
folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from formtrack._types import Trajectory
from formtrack.agents.record import recording_trajectory
from formtrack.agents.setup import supervisor_setup, transport_spec
from formtrack.agents.supervisor import Recording, Supervisor
from formtrack.agents.transport import Transport
from formtrack.agents.wire import KINDS, Keys
from formtrack.errors import FormtrackError, TransportError
from formtrack.scenario import Scenario

#: Tries at a free loopback port for the supervisor.
ATTEMPTS = 5
#: How long agents get to leave after the supervisor closed (s) before they are killed.
GRACE = 5.0


@dataclass
class LaunchResult:
    """What a decentralised run produced.

    Parameters
    ----------
    trajectory : the run's record (None if no sample was completed)
    communication : ``{"agents": [...], "source": {...}}``, the message counts
    stop_reason : ``"completed"``, ``"interrupted"`` or the failure
    error : the error to report, or None
    events : the run's events, in order
    """

    trajectory: Trajectory | None
    communication: dict[str, Any]
    stop_reason: str
    error: FormtrackError | None
    events: list[dict[str, Any]] = field(default_factory=list)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def local_endpoint(endpoint: str) -> str:
    """Where an agent on this machine reaches a listening endpoint (``0.0.0.0`` -> loopback)."""
    return endpoint.replace("/0.0.0.0:", "/127.0.0.1:").replace("/[::]:", "/[::1]:")


def _idle(robot: int) -> dict[str, Any]:
    return {
        "robot": robot,
        "sent": dict.fromkeys(KINDS, 0),
        "received": dict.fromkeys(KINDS, 0),
        "bytes_sent": 0,
        "bytes_received": 0,
        "latency_ms": {"p50": None, "p99": None, "max": None},
        "complete": False,
        "reported": False,
    }


def _who(group: list[int]) -> str:
    """``robot 3's agent`` or ``the agents of robots 4-6``, and its log file."""
    if len(group) == 1:
        return f"robot {group[0]}'s agent"
    return f"the agents of robots {group[0]}-{group[-1]}"


def _log_name(group: list[int]) -> str:
    return f"agent-{group[0]}.log" if len(group) == 1 else f"agents-{group[0]}-{group[-1]}.log"


def _watch(
    procs: list[subprocess.Popen[bytes]],
    groups: list[list[int]],
    sup: Supervisor,
    done: threading.Event,
    stop: threading.Event | None,
) -> None:
    """Abort the run when an agent process ends before the supervisor is done, or on a stop
    request (which also ends a wait for the agents to start)."""
    while not done.wait(0.05):
        if stop is not None and stop.is_set():
            sup.abort("interrupted (a stop signal)")
            return
        for group, p in zip(groups, procs, strict=True):
            rc = p.poll()
            if rc is not None and not done.is_set():
                log = f"agents/{_log_name(group)}"
                sup.abort(f"{_who(group)} exited with status {rc} (see {log})")
                return


@dataclass
class SupervisorSession:
    """The supervisor's open transport and the endpoints it listens on."""

    transport: Transport
    listen: list[str]


def open_supervisor(scenario: Scenario) -> SupervisorSession:
    """The supervisor's Zenoh session: ``transport.listen`` (default a free loopback port).

    Raises
    ------
    TransportError
        It cannot open (a port in use, an endpoint Zenoh refuses): one line, nothing started.
    """
    from formtrack.agents.zenoh_link import ZenohTransport

    spec = transport_spec(scenario)

    def session(listen: list[str]) -> SupervisorSession:
        what = "the supervisor"
        return SupervisorSession(
            ZenohTransport(spec.mode, listen, spec.connect, spec.scouting, what, spec.lease),
            listen,
        )

    if spec.listen:
        return session(list(spec.listen))
    # A port of our choosing: another program (an agent's own port 0) may take it between the
    # probe and the bind, so a few tries.
    for _ in range(ATTEMPTS - 1):
        with contextlib.suppress(TransportError):
            return session([f"tcp/127.0.0.1:{free_port()}"])
    return session([f"tcp/127.0.0.1:{free_port()}"])


def launch(
    scenario: Scenario,
    scenario_file: Path,
    folder: Path,
    keys: Keys,
    session: SupervisorSession,
    duration: float | None = None,
    stop: threading.Event | None = None,
    on_started: Callable[[list[int]], None] | None = None,
    on_sample: Callable[[int], None] | None = None,
    spawn: bool = True,
    start_timeout: float = 60.0,
    timing: str = "lockstep",
    per_process: int = 1,
) -> LaunchResult:
    """Run ``scenario`` decentralised: one agent process per robot (or per ``per_process``).

    Parameters
    ----------
    scenario : the validated scenario
    scenario_file : its file as the agents load it (the run folder's ``scenario.yaml``)
    folder : the run folder (``agents/`` gets the agents' logs)
    keys : the fleet's keys
    session : the supervisor's session (:func:`open_supervisor`); closed at the end
    duration : run time (s), default ``simulation.t_final``
    stop : set (by a signal) to end the run after the current sample
    on_started : called with the agents' process ids (robot order) once they are started
    on_sample : called with k after each sample
    spawn : start the agents here; False: they run elsewhere (``formtrack agent`` on other
        hosts, connecting to the supervisor's endpoints) and the supervisor waits for them
    start_timeout : longest wait for every agent to be ready (s)
    timing : ``"lockstep"`` or ``"realtime"``
    per_process : agents per process (robots in order; each agent keeps its own Zenoh
        session, so they still talk only through Zenoh)
    """
    transport, listen = session.transport, session.listen
    setup = dataclasses.replace(
        supervisor_setup(scenario, keys, duration, timing), start_timeout=start_timeout
    )
    rec = Recording()
    sup = Supervisor(setup, transport, rec)
    logs_dir = folder / "agents"
    logs_dir.mkdir(parents=True, exist_ok=True)
    connect = [local_endpoint(e) for e in listen]
    procs: list[subprocess.Popen[bytes]] = []
    groups: list[list[int]] = []
    logs: list[IO[bytes]] = []
    done = threading.Event()
    reason, error = "completed", None
    rec.events.append({"event": "start", "at": time.time(), "robots": scenario.n_robots})
    try:
        robots = list(range(1, scenario.n_robots + 1)) if spawn else []
        groups = [robots[j : j + per_process] for j in range(0, len(robots), per_process)]
        for group in groups:
            logs.append(open(logs_dir / _log_name(group), "wb"))  # noqa: SIM115 - closed below
            cmd = [sys.executable, "-m", "formtrack", "agent", str(scenario_file)]
            cmd += [a for r in group for a in ("--robot", str(r))]
            cmd += ["--fleet", keys.fleet, "--listen", "tcp/127.0.0.1:0", "--timing", timing]
            cmd += [a for e in connect for a in ("--connect", e)]
            if duration is not None:
                cmd += ["--duration", repr(duration)]
            procs.append(
                # A session of their own: a Ctrl-C in the terminal reaches the launcher only,
                # which ends the run; the agents leave when the supervisor's token goes.
                subprocess.Popen(
                    cmd,
                    stdout=logs[-1],
                    stderr=subprocess.STDOUT,
                    env=agent_environment(),
                    start_new_session=True,
                )
            )
        rec.events.append({"event": "agents_started", "pids": [p.pid for p in procs]})
        if on_started is not None:
            on_started([p.pid for p in procs])
        watch = (procs, groups, sup, done, stop)
        threading.Thread(target=_watch, args=watch, daemon=True).start()
        reason = sup.run(stop, on_sample)
    except TransportError as exc:
        reason, error = str(exc), exc
    finally:
        done.set()
        transport.close()
        _reap(procs, groups, rec)
        for log in logs:
            log.close()
    rec.events.append({"event": "stop", "at": time.time(), "reason": reason})
    agents = [rec.reports.get(i, _idle(i)) for i in range(1, scenario.n_robots + 1)]
    meta = {"scenario": scenario.name, "mode": "decentralised", "timing": timing}
    traj = recording_trajectory(setup.config, rec, meta)
    communication = {"agents": agents, "source": rec.source}
    return LaunchResult(traj, communication, reason, error, rec.events)


def agent_environment() -> dict[str, str]:
    """The agents' environment: this one, with this formtrack first on the path."""
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join([src, *filter(None, [env.get("PYTHONPATH")])])
    return env


def _reap(procs: list[subprocess.Popen[bytes]], groups: list[list[int]], rec: Recording) -> None:
    """Wait for the agents to leave; kill (by pid) those still running after the grace."""
    deadline = time.monotonic() + GRACE
    for group, p in zip(groups, procs, strict=False):
        who = {"robot": group[0]} | ({"robots": group} if len(group) > 1 else {})
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            rec.events.append({"event": "agent_killed", **who, "at": time.time()})
        if p.returncode not in (0, None):
            rec.events.append({"event": "agent_exit", **who, "status": p.returncode})
