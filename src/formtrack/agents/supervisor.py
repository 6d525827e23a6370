"""The supervisor of a decentralised run: pose source, path source and recorder.

With simulated robots the supervisor holds the world: the true states, moved exactly over
each period by the robot model (:meth:`RobotModel.step`, the sampled engine's motion) under
the commands the agents send on ``cmd/<i>``. At each sample it publishes, as the paper's
vision system and the leader's reference would:

* ``path``: m(t_k) and, when some law reads it, dm/dt(t_k) (the path source);
* ``pose/<i>`` for every robot: its measured state (the sensing model of the scenario, the
  sampled engine's :mod:`formtrack.sensing` calls in the same order, so even quantised or
  noisy sensing is the same);

then waits (lock-step) for every agent's ``cmd`` and ``status`` of that sample, records them
and moves the world. It watches every agent's liveliness token: one that goes away ends the
run with that agent named.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formtrack._types import FloatArray
from formtrack.agents.inbox import Clock, Inbox, Liveliness, Meter
from formtrack.agents.realtime import Impairment, Latest
from formtrack.agents.transport import Transport
from formtrack.agents.wire import Keys, pack, record_size
from formtrack.controller import ControllerConfig, robot_needs
from formtrack.errors import TransportError
from formtrack.models import UnicycleModel
from formtrack.sensing import Sensing, measure_points, measure_poses

#: How long a run that ends early waits for the counts of the agents still alive (s).
LAST_REPORTS = 1.0


@dataclass
class Recording:
    """What the supervisor keeps of every sample (true states, measurements, the agents'
    commands and statuses), the agents' reports and the run's events."""

    states: list[FloatArray] = field(default_factory=list)
    measured: list[FloatArray] = field(default_factory=list)
    commands: list[FloatArray] = field(default_factory=list)
    statuses: list[FloatArray] = field(default_factory=list)
    reports: dict[int, dict[str, Any]] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    source: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class SupervisorSetup:
    """What the supervisor runs.

    Parameters
    ----------
    config : the controller (formation, path, law, model, period)
    initial : (n, d) initial states
    sensing : the measurement model (ideal by default)
    keys : the fleet's keys
    samples : number of samples (k = 0 .. samples - 1)
    timeout : longest wait for one sample's commands (s)
    start_timeout : longest wait for every agent to be ready (s)
    digest : the scenario's fingerprint; an agent that reports another is refused
    timing : ``"lockstep"`` or ``"realtime"`` (:mod:`formtrack.agents.realtime`)
    impairment : the injected delay and loss where the supervisor receives (realtime)
    """

    config: ControllerConfig
    initial: FloatArray
    sensing: Sensing
    keys: Keys
    samples: int
    timeout: float
    start_timeout: float = 30.0
    digest: str = ""
    timing: str = "lockstep"
    impairment: Impairment | None = None


def _measure(config: ControllerConfig, states: FloatArray, sensing: Sensing, rng: Any) -> Any:
    model = config.model
    if isinstance(model, UnicycleModel):
        return measure_poses(states, model.l, sensing, rng)
    return measure_points(states, sensing, rng)


class Supervisor:
    """The supervisor of one run; :meth:`abort` (from any thread) ends it with a reason.

    Parameters
    ----------
    setup, transport : what to run, and through what
    rec : filled sample by sample (what was recorded stays there when the run fails)
    clock : the senders' time (s)
    """

    def __init__(
        self, setup: SupervisorSetup, transport: Transport, rec: Recording, clock: Clock = time.time
    ) -> None:
        self.setup, self.transport, self.rec, self.clock = setup, transport, rec, clock
        self.meter = Meter()
        self.inbox = Inbox(self.meter, clock)
        self.latest = Latest(self.meter, setup.impairment)
        self.ready = Liveliness()
        self.running = False
        self.failure: str | None = None

    def abort(self, reason: str) -> None:
        """End the run: every wait (for the agents, for a sample) raises ``reason``."""
        if self.failure is None:
            self.failure = reason
        self.inbox.fail(reason)
        self.latest.fail(reason)
        self.ready.fail(reason)

    def run(
        self, stop: threading.Event | None = None, on_sample: Callable[[int], None] | None = None
    ) -> str:
        """Run the world, the path and the pose sources in lock-step with the agents.

        Parameters
        ----------
        stop : set from elsewhere (a signal) to end the run after the current sample
        on_sample : called with k after sample k is recorded

        Returns
        -------
        str
            The stop reason: ``"completed"`` or ``"interrupted"``.

        Raises
        ------
        TransportError
            An agent did not start, went away, or its sample did not come within the timeout
            (or :meth:`abort` was called).
        """
        setup, transport, rec, keys = self.setup, self.transport, self.rec, self.setup.keys
        n = setup.config.formation.n
        lively = Liveliness(self._gone)
        store = self.latest if setup.timing == "realtime" else self.inbox
        for kind in ("cmd", "status"):
            transport.subscribe(keys.of(kind) + "/*", store.subscriber(kind, keys.robot_of))
        got_all = threading.Event()

        def on_report(key: str, payload: bytes) -> None:
            rec.reports[keys.robot_of(key)] = {"complete": True} | json.loads(payload)
            if len(rec.reports) == n:
                got_all.set()

        transport.subscribe(keys.of("report") + "/*", on_report)
        transport.subscribe(keys.of("failure") + "/*", self._failed)
        transport.subscribe(keys.of("hello") + "/*", self._hello)
        transport.watch_liveliness(keys.alive("*"), lively.changed)
        transport.watch_liveliness(keys.ready("*"), self.ready.changed)
        transport.declare_token(keys.alive("source"))
        self.running = True
        self.ready.wait_for({str(i + 1) for i in range(n)}, setup.start_timeout, "the agents")
        rec.events.append({"event": "agents_ready", "at": self.clock(), "robots": n})
        try:
            world = _realtime if setup.timing == "realtime" else _lockstep
            reason = world(self, stop, on_sample)
        except TransportError:
            self.running = False
            self._last_reports(lively)
            raise
        finally:
            self.running = False
        if reason != "completed":
            self._last_reports(lively)
        if reason == "completed" and not got_all.wait(setup.timeout):
            missing = sorted(set(range(1, n + 1)) - set(rec.reports))
            rec.events.append({"event": "reports_missing", "robots": missing})
        rec.source = self.meter.report("source", setup.samples * setup.config.period)
        return reason

    def _last_reports(self, lively: Liveliness) -> None:
        """A run that ends early: tell the agents (``end``) and give those still alive a
        moment to send their counts."""
        self.transport.publish(self.setup.keys.of("end"), b"")
        deadline = time.monotonic() + LAST_REPORTS
        while time.monotonic() < deadline:
            alive = {int(w) for w in lively.alive if w.isdigit()}
            if alive <= set(self.rec.reports):
                return
            time.sleep(0.01)

    def _hello(self, key: str, payload: bytes) -> None:
        """An agent says which scenario and how many samples it runs: they must be ours."""
        robot, setup = self.setup.keys.robot_of(key), self.setup
        try:
            hello = json.loads(payload)
            theirs = (str(hello["scenario"]), int(hello["samples"]), str(hello["timing"]))
        except (ValueError, KeyError, TypeError):
            self.abort(f"robot {robot}'s agent sent a hello that does not parse")
            return
        if theirs[0] != setup.digest:
            self.abort(
                f"robot {robot}'s agent runs another scenario (fingerprint {theirs[0][:12]}, "
                f"this run's {setup.digest[:12]}); give every agent the same file"
            )
        elif theirs[2] != setup.timing:
            self.abort(f"robot {robot}'s agent runs --timing {theirs[2]}, this run {setup.timing}")
        elif theirs[1] != setup.samples:
            self.abort(
                f"robot {robot}'s agent runs {theirs[1]} samples, this run {setup.samples}; give "
                "every agent the same --duration"
            )

    def _failed(self, key: str, payload: bytes) -> None:
        robot = self.setup.keys.robot_of(key)
        reason = payload.decode(errors="replace")
        self.rec.events.append({"event": "agent_failed", "robot": robot, "reason": reason})
        self.abort(reason)

    def _gone(self, who: str) -> None:
        if self.running and who.isdigit():
            self.rec.events.append({"event": "agent_gone", "robot": int(who), "at": self.clock()})
            self.abort(f"robot {who}'s agent went away (its liveliness token is gone)")


def run_supervisor(
    setup: SupervisorSetup,
    transport: Transport,
    rec: Recording,
    clock: Clock = time.time,
    stop: threading.Event | None = None,
) -> str:
    """:meth:`Supervisor.run` of a new :class:`Supervisor`."""
    return Supervisor(setup, transport, rec, clock).run(stop)


def _lockstep(
    sup: Supervisor, stop: threading.Event | None, on_sample: Callable[[int], None] | None
) -> str:
    setup, rec, inbox = sup.setup, sup.rec, sup.inbox
    config = setup.config
    n, model, dt = config.formation.n, config.model, config.period
    rng = np.random.default_rng(setup.sensing.seed)
    dm_read = any(robot_needs(config, i).path_velocity for i in range(n))
    states = np.array(setup.initial, dtype=np.float64)
    for k in range(setup.samples):
        if stop is not None and stop.is_set():
            return "interrupted"
        t = k * dt
        measured = _publish_sample(sup, k, states, rng, dm_read)
        commands = np.empty((n, 2))
        statuses = np.empty((n, 9))
        for i in range(n):
            commands[i] = inbox.take("cmd", i + 1, k, setup.timeout, "the supervisor")
            statuses[i] = inbox.take("status", i + 1, k, setup.timeout, "the supervisor")
        rec.states.append(states)
        rec.measured.append(measured)
        rec.commands.append(commands)
        rec.statuses.append(statuses)
        if on_sample is not None:
            on_sample(k)
        if k < setup.samples - 1:
            states = model.step(states, commands, dt)
            if not np.isfinite(states).all():
                bad = int(np.flatnonzero(~np.isfinite(states).all(axis=1))[0]) + 1
                raise TransportError(f"robot {bad}'s state is not finite at t = {t + dt:.3f} s")
    return "completed"


def _publish_sample(sup: Supervisor, k: int, states: FloatArray, rng: Any, dm_read: bool) -> Any:
    """The path and every measured pose of sample ``k``; returns the measured states."""
    setup, transport, meter, clock = sup.setup, sup.transport, sup.meter, sup.clock
    config, keys = setup.config, setup.keys
    m, dm, _ = config.path.jet(k * config.period)
    path = np.concatenate([m, dm if dm_read else np.full(2, np.nan)])
    transport.publish(keys.of("path"), pack("path", k, clock(), path))
    meter.on_send("path", record_size("path"))
    measured = _measure(config, states, setup.sensing, rng)
    pose = np.full(3, np.nan)
    for i in range(config.formation.n):
        pose[: config.model.state_dim] = measured[i]
        transport.publish(keys.of("pose", i + 1), pack("pose", k, clock(), pose))
        meter.on_send("pose", record_size("pose"))
    return measured


def _realtime(
    sup: Supervisor, stop: threading.Event | None, on_sample: Callable[[int], None] | None
) -> str:
    """The world on its own clock: tick at dt, the newest commands by half a period later."""
    setup, rec, meter, store = sup.setup, sup.rec, sup.meter, sup.latest
    config = setup.config
    n, model, dt = config.formation.n, config.model, config.period
    rng = np.random.default_rng(setup.sensing.seed)
    dm_read = any(robot_needs(config, i).path_velocity for i in range(n))
    states = np.array(setup.initial, dtype=np.float64)
    commands = np.zeros((n, 2))  # a robot stands until its agent's first command
    statuses = np.full((n, 9), np.nan)
    used = np.full(n, -1)
    oldest = max(1, round(setup.timeout / dt))
    tick = time.monotonic()
    for k in range(setup.samples):
        if stop is not None and stop.is_set():
            return "interrupted"
        time.sleep(max(0.0, tick - time.monotonic()))
        measured = _publish_sample(sup, k, states, rng, dm_read)
        if k == 0:  # the start in lock-step: every agent's first command, then the clock
            for i in range(n):
                store.newer("cmd", i + 1, -1, setup.timeout, "the supervisor")
                store.newer("status", i + 1, -1, setup.timeout, "the supervisor")
            tick = time.monotonic()
        time.sleep(max(0.0, tick + dt / 2 - time.monotonic()))  # the command deadline
        if sup.failure is not None:
            raise TransportError(sup.failure)
        for i in range(n):
            cmd, status = store.latest("cmd", i + 1), store.latest("status", i + 1)
            if cmd is not None and cmd.k > used[i]:
                commands[i], used[i] = cmd.values, cmd.k
            if status is not None:
                statuses[i] = status.values
            if used[i] < k:
                meter.on_late("cmd")  # this sample's command missed the deadline
            if used[i] >= 0:
                meter.on_age("cmd", k - int(used[i]))
            if k - used[i] > oldest:
                raise TransportError(
                    f"robot {i + 1}'s agent sent no command for {setup.timeout:g} s "
                    "(transport.timeout)"
                )
        rec.states.append(states)
        rec.measured.append(measured)
        rec.commands.append(commands.copy())
        rec.statuses.append(statuses.copy())
        if on_sample is not None:
            on_sample(k)
        if k < setup.samples - 1:
            states = model.step(states, commands, dt)
        tick += dt
    sup.transport.publish(setup.keys.of("end"), b"")  # agents whose last poses were lost
    return "completed"
