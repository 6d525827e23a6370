"""One robot's agent: it receives only what its law needs and computes its robot's command.

Robot i's agent subscribes to (:func:`formtrack.controller.robot_needs`):

* its own pose (``pose/<i>``), and its parent's (``pose/<parent>``) unless it leads;
* the path (``path``) if its law reads m(t) or dm/dt: the leader, and gamma1's followers;
* its parent's velocity (``velocity/<parent>``) for gamma2 with exact velocities;

and publishes its command (``cmd/<i>``, to its robot), its status (``status/<i>``, to the
supervisor) and, when some gamma2 (exact) follower reads it, its own command u_i as its
velocity (``velocity/<i>``) every sample: the communication overhead Section 3 speaks of.
Everything else it needs it estimates with its own filters
(:func:`formtrack.controller.robot_step`, the sampled engine's code for one robot).

Lock-step: sample k is computed when every input of sample k has arrived, so the run equals
the centralised sampled engine.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from formtrack.agents.inbox import Clock, Inbox, Liveliness, Meter
from formtrack.agents.realtime import Impairment, Latest, Received
from formtrack.agents.transport import Transport
from formtrack.agents.wire import Keys, Kind, pack, record_size
from formtrack.controller import (
    ControllerConfig,
    RobotInputs,
    RobotOutput,
    robot_initial_state,
    robot_needs,
    robot_step,
)
from formtrack.errors import TransportError

#: Longest wait for the supervisor and the agents it exchanges with to appear (s).
START_TIMEOUT = 60.0
#: Longest time a failed agent keeps its token for the supervisor to end the run (s).
FAILURE_LINGER = 2.0


@dataclass(frozen=True, eq=False)
class AgentSetup:
    """What robot ``robot``'s agent runs.

    Parameters
    ----------
    config : the controller (the scenario's formation, path, law, robot model, dt)
    robot : the robot's row (0-based; robot number ``robot + 1`` on the wire)
    keys : the fleet's key expressions
    samples : number of samples to compute (k = 0 .. samples - 1)
    timeout : longest wait for one sample's inputs (s)
    digest : the scenario's fingerprint (:func:`formtrack.agents.setup.scenario_digest`),
        told to the supervisor, which refuses an agent that runs another scenario
    timing : ``"lockstep"`` or ``"realtime"`` (:mod:`formtrack.agents.realtime`)
    impairment : the injected delay and loss where this agent receives (realtime)
    """

    config: ControllerConfig
    robot: int
    keys: Keys
    samples: int
    timeout: float
    digest: str = ""
    timing: str = "lockstep"
    impairment: Impairment | None = None

    @property
    def name(self) -> str:
        """``robot 3's agent``."""
        return f"robot {self.robot + 1}'s agent"


def _subscribe(setup: AgentSetup, transport: Transport, inbox: Inbox | Latest) -> None:
    keys, needs, me = setup.keys, robot_needs(setup.config, setup.robot), setup.robot + 1
    wanted: list[tuple[Kind, int | None]] = [("pose", me)]
    if needs.parent is not None:
        wanted.append(("pose", needs.parent + 1))
    if needs.path:
        wanted.append(("path", None))
    if needs.parent_velocity and needs.parent is not None:
        wanted.append(("velocity", needs.parent + 1))
    for kind, robot in wanted:
        transport.subscribe(keys.of(kind, robot), inbox.subscriber(kind, keys.robot_of))


def _peers(setup: AgentSetup) -> set[str]:
    """The liveliness names this agent must see before it is ready: the supervisor, and the
    agents it exchanges velocities with."""
    config, needs = setup.config, robot_needs(setup.config, setup.robot)
    names = {"source"}
    if needs.parent_velocity and needs.parent is not None:
        names.add(str(needs.parent + 1))
    if needs.publishes_velocity:
        children = np.flatnonzero(config.formation.parents == setup.robot)
        names |= {str(int(c) + 1) for c in children}
    return names


def _inputs(setup: AgentSetup, inbox: Inbox, k: int) -> RobotInputs:
    needs, me, d = robot_needs(setup.config, setup.robot), setup.robot + 1, setup.config.model
    take = inbox.take
    # Sample 0 comes once every agent is ready, which may take a while (processes start):
    # the start's patience, not a sample's.
    wait, who = (START_TIMEOUT if k == 0 else setup.timeout), setup.name
    measured = take("pose", me, k, wait, who)[: d.state_dim]
    parent = None
    if needs.parent is not None:
        parent = take("pose", needs.parent + 1, k, wait, who)[: d.state_dim]
    m = dm = None
    if needs.path:
        path = take("path", 0, k, wait, who)
        m = path[:2] if needs.path_position else None
        dm = path[2:] if needs.path_velocity else None
    v_parent = None
    if needs.parent_velocity and needs.parent is not None:
        v_parent = take("velocity", needs.parent + 1, k, wait, who)
    return RobotInputs(measured, parent, m, dm, v_parent)


class _Sender:
    def __init__(self, transport: Transport, meter: Meter, clock: Clock) -> None:
        self.transport, self.meter, self.clock = transport, meter, clock

    def send(self, key: str, kind: Kind, k: int, values: Any) -> None:
        self.transport.publish(key, pack(kind, k, self.clock(), values))
        self.meter.on_send(kind, record_size(kind))


def _status(out: RobotOutput) -> list[float]:
    return [*out.command, *out.u, *out.phi_parent, *out.phi_m, float(out.saturated)]


def run_agent(setup: AgentSetup, transport: Transport, clock: Clock = time.time) -> dict[str, Any]:
    """Run robot ``setup.robot``'s agent in lock-step until its last sample.

    Returns
    -------
    dict
        Its ``communication.agents`` entry (also published on ``report/<i>``).

    Raises
    ------
    TransportError
        The supervisor or a peer did not appear, went away, or an input did not arrive
        within the timeout (the agent publishes no command after that).
    """
    keys, me = setup.keys, setup.robot + 1
    meter = Meter()
    inbox: Inbox | Latest = Inbox(meter, clock)
    if setup.timing == "realtime":
        inbox = Latest(meter, setup.impairment)
    watched = _peers(setup)

    def gone(who: str) -> None:
        if who in watched:
            what = "the supervisor" if who == "source" else f"robot {who}'s agent"
            inbox.fail(f"{setup.name}: {what} went away (its liveliness token is gone)")

    lively = Liveliness(gone)
    try:
        return _run(setup, transport, inbox, lively, meter, clock)
    except TransportError as exc:
        # Say why, and keep the token until the supervisor has ended the run: Zenoh may carry
        # a token's end ahead of data, and the supervisor should hear the cause (a follower
        # that lost its parent names the parent) rather than see this agent go first.
        transport.publish(keys.of("failure", me), str(exc).encode())
        partial = meter.report(me, setup.samples * setup.config.period)
        transport.publish(keys.of("report", me), json.dumps(partial | {"complete": False}).encode())
        lively.wait_gone("source", FAILURE_LINGER)
        raise


def _run(
    setup: AgentSetup,
    transport: Transport,
    inbox: Inbox | Latest,
    lively: Liveliness,
    meter: Meter,
    clock: Clock,
) -> dict[str, Any]:
    config, i, keys = setup.config, setup.robot, setup.keys
    me = i + 1
    watched = _peers(setup)
    _subscribe(setup, transport, inbox)
    if isinstance(inbox, Latest):  # real time: the end of the run, however it ended
        transport.subscribe(keys.of("end"), inbox.finish)
    else:  # lock-step: an end before the last sample is the supervisor's stop
        stopped = f"{setup.name}: the supervisor ended the run"
        transport.subscribe(keys.of("end"), lambda key, payload: inbox.fail(stopped))
    transport.watch_liveliness(keys.alive("*"), lively.changed)
    transport.declare_token(keys.alive(me))
    lively.wait_for(watched, START_TIMEOUT, setup.name)
    hello = {"scenario": setup.digest, "samples": setup.samples, "timing": setup.timing}
    transport.publish(keys.of("hello", me), json.dumps(hello).encode())
    transport.declare_token(keys.ready(me))
    out = _Sender(transport, meter, clock)
    if isinstance(inbox, Latest):
        _loop_realtime(setup, inbox, out, meter, clock)
    else:
        _loop_lockstep(setup, inbox, out)
    report = meter.report(me, setup.samples * config.period)
    lively.on_gone = None  # done: who goes now is no failure
    transport.publish(keys.of("report", me), json.dumps(report).encode())
    # The supervisor ends the run once it has every report; leaving before could lose ours.
    lively.wait_gone("source", START_TIMEOUT)
    return report


def _publish(setup: AgentSetup, out: _Sender, k: int, result: RobotOutput, t: float) -> None:
    keys, me = setup.keys, setup.robot + 1
    if not np.isfinite(result.command).all():
        raise TransportError(f"{setup.name}: its command at t = {t:.3f} s is not finite")
    if robot_needs(setup.config, setup.robot).publishes_velocity:
        out.send(keys.of("velocity", me), "velocity", k, result.u)
    out.send(keys.of("cmd", me), "cmd", k, result.command)
    out.send(keys.of("status", me), "status", k, _status(result))


def _loop_lockstep(setup: AgentSetup, inbox: Inbox, out: _Sender) -> None:
    """Sample k when every input of sample k has arrived."""
    config, i = setup.config, setup.robot
    state = None
    for k in range(setup.samples):
        t = k * config.period
        inputs = _inputs(setup, inbox, k)
        if state is None:
            state = robot_initial_state(config, i, t, inputs)
        state, result = robot_step(config, i, state, t, inputs)
        _publish(setup, out, k, result, t)


def _loop_realtime(
    setup: AgentSetup, store: Latest, out: _Sender, meter: Meter, clock: Clock
) -> None:
    """On each new pose of its own robot, with the newest of the rest (never waiting)."""
    config, i, d = setup.config, setup.robot, setup.config.model.state_dim
    needs, me = robot_needs(config, i), i + 1
    parent = None if needs.parent is None else needs.parent + 1
    oldest = max(1, round(setup.timeout / config.period))  # samples an input may be old
    wanted: list[tuple[Kind, int, bool]] = [
        ("pose", parent or 0, parent is not None),
        ("path", 0, needs.path),
        ("velocity", parent or 0, needs.parent_velocity),
    ]
    state, last = None, -1
    while last < setup.samples - 1:
        patience = START_TIMEOUT if last < 0 else setup.timeout  # sample 0: the start
        own = store.newer("pose", me, last, patience, setup.name)
        if own is None:  # the supervisor ended the run (our last poses may have been lost)
            return
        last = own.k
        meter.on_use(clock() - own.t_sent)
        got: dict[Kind, Received | None]
        if state is None:  # the first sample waits for every input, as the supervisor does
            got = {
                kind: store.newer(kind, robot, -1, setup.timeout, setup.name)
                for kind, robot, used in wanted
                if used
            }
        else:
            got = {kind: store.latest(kind, robot) for kind, robot, used in wanted if used}
        for kind, rec in got.items():
            if rec is None:  # the run ended during the start, or (never) a record forgotten
                raise TransportError(f"{setup.name}: no {kind} input")
            age = own.k - rec.k
            meter.on_age(kind, age)
            if age > oldest:
                raise TransportError(
                    f"{setup.name}: its {kind} input is {age} samples old, more than "
                    f"transport.timeout {setup.timeout:g} s; it stops its robot"
                )
        path = got.get("path")
        pose_p, vel = got.get("pose"), got.get("velocity")
        inputs = RobotInputs(
            own.values[:d],
            None if pose_p is None else pose_p.values[:d],
            None if path is None or not needs.path_position else path.values[:2],
            None if path is None or not needs.path_velocity else path.values[2:],
            None if vel is None else vel.values,
        )
        t = own.k * config.period
        if state is None:
            state = robot_initial_state(config, i, t, inputs)
        state, result = robot_step(config, i, state, t, inputs)
        _publish(setup, out, own.k, result, t)
