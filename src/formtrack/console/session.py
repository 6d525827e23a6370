"""The run behind the console: what the page and the WebSocket protocol drive and watch.

A :class:`Session` runs one scenario in its own thread (simulated robots paced by the clock,
emulated Creates, or real robots) and exposes a small thread-safe API that never blocks the
control loop: operator inputs and commands are put into a queue or a slot that the loop reads
at its next sample; the loop publishes each sample's state as an immutable :class:`Frame`
that readers take without a lock (:meth:`Session.latest`).
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any, Literal

import numpy as np

from formtrack._types import BoolArray, FloatArray, Trajectory
from formtrack.controller import ControllerConfig
from formtrack.errors import ConsoleInputError, FormtrackError, ScenarioError
from formtrack.estimators import velocity_estimate_errors
from formtrack.geometry import fleet_norm
from formtrack.models import UnicycleModel
from formtrack.paths import Path
from formtrack.paths.operator import OperatorPath, Pausable
from formtrack.runtime.controller import ControllerConfig as RtControllerConfig
from formtrack.runtime.loop import LiveFrame, LiveResult, LoopSettings, run_live
from formtrack.runtime.process import StopRequest, real_time_priority
from formtrack.runtime.rig import Rig, controller_config
from formtrack.safety import Avoidance
from formtrack.scenario import Scenario
from formtrack.scenario.changes import SETTABLE as SETTABLE
from formtrack.scenario.changes import SHAPE_CHOICES, apply_change
from formtrack.sim.sampled import Sample, SampledRun

#: The states a console run goes through: ``ready`` (nothing moves until ``start``),
#: ``running``, ``paused`` (the reference holds still; the followers keep the formation),
#: ``stopped`` (every robot stopped by ``stop`` or a safety rule; the run folder is closed),
#: ``finished`` (``finish`` or the duration: the run folder is complete).
RunState = Literal["ready", "running", "paused", "stopped", "finished"]
RUN_STATES: tuple[RunState, ...] = ("ready", "running", "paused", "stopped", "finished")

#: The formation shapes the page's menu offers (the scenario's own offsets first).
SHAPES = SHAPE_CHOICES
#: Largest |x|, |y| of a target (m) and |vx|, |vy| of a velocity (m/s) a session accepts.
MAX_COORDINATE = 1e6
MAX_VELOCITY = 1e3


@dataclass(frozen=True, eq=False)
class Frame:
    """The state of one sample, as published to the page (immutable once published).

    Parameters
    ----------
    seq : sample number (0, 1, ...), increasing
    t : run time (s) of the sample
    state : the run state
    m, dm : (2,) the marching path m(t) and dm/dt used at this sample (m, m/s)
    target : (2,) the operator's target point (m), or None
    poses : (n, 3) measured or simulated ``[x, y, theta]`` (theta 0 for point robots)
    desired : (n, 2) the desired positions z_i* of eq. (2) (m)
    errors : (n, 2) the formation errors e_i (m)
    wheels : (n, 2) wheel rim speeds ``[right, left]`` sent (m/s), or None (point robots)
    saturated : (n,) robots whose wheels were at their limit
    e_tilde : the run's e_tilde so far (integral of the fleet error norm, m s)
    delta_norm : the fleet norm of the velocity-estimate errors now (m/s), or None
    timing : loop timing so far: ``frames``, ``latency_ms_p50``, ``latency_ms_p99``,
        ``deadline_misses``, ``dropped_frames`` (None where not measured)
    event : the last event logged (a dict as in ``events.jsonl``), or None
    """

    seq: int
    t: float
    state: RunState
    m: FloatArray
    dm: FloatArray
    target: FloatArray | None
    poses: FloatArray
    desired: FloatArray
    errors: FloatArray
    wheels: FloatArray | None
    saturated: BoolArray
    e_tilde: float
    delta_norm: float | None
    timing: dict[str, float | int | None] = field(default_factory=dict)
    event: dict[str, Any] | None = None

    @property
    def error_norms(self) -> FloatArray:
        """``(n,)`` ||e_i|| (m)."""
        return np.asarray(np.hypot(self.errors[:, 0], self.errors[:, 1]))

    @property
    def worst(self) -> int:
        """Row of the robot with the largest ||e_i||."""
        return int(np.argmax(self.error_norms))


class Session(ABC):
    """A console run, driven from another thread. Every method returns at once.

    Operator inputs (:meth:`target`, :meth:`velocity`, :meth:`hold`) and commands are applied
    at the loop's next sample. A method given a value it cannot use raises
    :class:`~formtrack.errors.ConsoleInputError` naming the field, the rule and the value.
    """

    @abstractmethod
    def info(self) -> dict[str, Any]:
        """What a page needs once: ``name``, ``n``, ``model`` ("point" or "unicycle"),
        ``parents`` (row of each robot's parent, -1 for the leader), ``offset_distance`` (m,
        unicycles), ``arena`` (polygon ``[[x, y], ...]`` or None), ``view`` (``[xmin, ymin,
        xmax, ymax]`` to draw), ``drivable`` (the path is an operator path), ``max_speed``,
        ``max_accel``, ``dt``, ``mode`` ("simulated", "emulated" or "hardware"),
        ``params`` (``law``, ``velocities``, ``k``, ``km``, ``tau``, ``shape``), ``shapes``,
        ``settable``, ``duration``."""

    @abstractmethod
    def latest(self) -> Frame | None:
        """The last published frame (None before the first sample)."""

    @abstractmethod
    def target(self, x: float, y: float) -> None:
        """Drive the leader's reference towards the point ``(x, y)`` (m)."""

    @abstractmethod
    def velocity(self, vx: float, vy: float) -> None:
        """Drive the reference at ``(vx, vy)`` (m/s, clipped to ``max_speed``) until the next
        input, :meth:`hold`, or 0.5 s without a new one (the dead man)."""

    @abstractmethod
    def hold(self) -> None:
        """Hold the reference still (it brakes within ``max_accel``)."""

    @abstractmethod
    def start(self) -> None:
        """Start the run (or resume it after :meth:`pause`)."""

    @abstractmethod
    def pause(self) -> None:
        """Hold the reference and ignore operator inputs until :meth:`start`."""

    @abstractmethod
    def stop(self, reason: str = "operator stop (console)") -> None:
        """Stop every robot at once, log the reason and close the run (as Ctrl-C does)."""

    @abstractmethod
    def finish(self) -> None:
        """End the run normally: stop the robots, write the complete run folder."""

    @abstractmethod
    def set(self, path: str, value: Any) -> None:
        """Change one of :data:`SETTABLE` at the next sample (logged in ``events.jsonl``)."""

    @abstractmethod
    def events_since(self, index: int) -> list[dict[str, Any]]:
        """Events logged after the first ``index`` ones (``events.jsonl`` lines as dicts)."""

    @abstractmethod
    def wait(self, timeout: float | None = None) -> bool:
        """Block until the run has ended (True) or ``timeout`` passed (False)."""

    @property
    @abstractmethod
    def ended(self) -> bool:
        """True once the run has ended (stopped or finished) and its folder is closed."""


# The runs behind the console.


def _finite_point(name: str, x: float, y: float, bound: float) -> tuple[float, float]:
    for axis, v in (("x", x), ("y", y)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and abs(v) <= bound):
            raise ConsoleInputError(
                f"{name}.{axis} must be a finite number within +-{bound:g}, got {v!r}"
            )
    return float(x), float(y)


class _Base(Session):
    """What every console run shares: the operator's path, the inbox the loop drains at
    each sample, the published frame, the events and the end.

    Parameters
    ----------
    scenario : the validated scenario
    folder : the run folder (claimed by the caller)
    duration : run time after start (s), or None until ``finish``
    mode : "simulated", "emulated" or "hardware"
    """

    def __init__(
        self, scenario: Scenario, folder: FsPath, duration: float | None, mode: str
    ) -> None:
        self.original = scenario
        self.folder = folder
        #: The folder named to the operator (the final one, where ``folder`` is a staging one).
        self.report_folder = folder
        self.duration = duration
        self.mode = mode
        path = scenario.build_path()
        # An operator path holds by itself; any other is wrapped so that pause can hold it.
        self.path: Path = path if isinstance(path, OperatorPath) else Pausable(path)
        self.stop_request = StopRequest()
        self._pending = scenario  # the scenario once every accepted change is applied
        self._inbox: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self._state: RunState = "ready"
        self._latest: Frame | None = None
        self._events: list[dict[str, Any]] = []
        self._ended = threading.Event()
        self._info = self._make_info()
        self.exit_status = 0
        self.error: FormtrackError | None = None
        self.end_reason: str | None = None
        self.e_tilde = 0.0
        self._last_norm: float | None = None
        self._last_t = 0.0

    # The API (any thread).

    def info(self) -> dict[str, Any]:
        return self._info

    def latest(self) -> Frame | None:
        return self._latest

    @property
    def drivable(self) -> bool:
        """True when the leader's path is an operator path."""
        return isinstance(self.path, OperatorPath)

    def _operator(self) -> OperatorPath:
        if not isinstance(self.path, OperatorPath):
            kind = self.original.path.type
            raise ConsoleInputError(
                f"path.type is '{kind}', not 'operator': the leader follows its path and "
                "cannot be driven (watch, pause and stop still work)"
            )
        if self._state in ("paused", "stopped", "finished"):
            raise ConsoleInputError(f"the run is {self._state}: the reference holds still")
        return self.path

    def target(self, x: float, y: float) -> None:
        px, py = _finite_point("target", x, y, MAX_COORDINATE)
        self._operator().steer_to(px, py)

    def velocity(self, vx: float, vy: float) -> None:
        px, py = _finite_point("velocity", vx, vy, MAX_VELOCITY)
        self._operator().steer_at(px, py)

    def hold(self) -> None:
        if isinstance(self.path, OperatorPath):
            self.path.hold()
            self._event("hold", self._last_t)

    def start(self) -> None:
        self._inbox.put(("start", None))

    def pause(self) -> None:
        self._inbox.put(("pause", None))

    def stop(self, reason: str = "operator stop (console)") -> None:
        if not self.ended:
            self._event("stop", self._last_t, reason=reason)
        self.stop_request.set(reason)
        self._inbox.put(("stop", reason))

    def finish(self) -> None:
        self._inbox.put(("finish", None))

    def set(self, path: str, value: Any) -> None:
        try:
            new = apply_change(self._pending, self.original, path, value)
        except ScenarioError as exc:
            raise ConsoleInputError(str(exc)) from None
        self._pending = new
        self._inbox.put(("set", (path, value, new)))

    def events_since(self, index: int) -> list[dict[str, Any]]:
        return self._events[index:]

    def wait(self, timeout: float | None = None) -> bool:
        return self._ended.wait(timeout)

    @property
    def ended(self) -> bool:
        return self._ended.is_set()

    @property
    def state(self) -> RunState:
        """The run state now."""
        return self._state

    # The loop's side.

    def _event(self, kind: str, t: float | None, **data: Any) -> dict[str, Any]:
        record = {"event": kind, "t": t, "wall_time": time.time(), **data}
        self._events.append(record)
        return record

    def _make_info(self) -> dict[str, Any]:
        s = self.original
        model = s.robots.model
        formation = s.build_formation()
        arena = None
        if s.live is not None and s.live.safety.arena is not None:
            (x0, y0), (x1, y1) = s.live.safety.arena  # a box: the polygon of its corners
            arena = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
        c = s.control
        path = self.path
        return {
            "name": s.name,
            "n": s.n_robots,
            "model": model,
            "parents": formation.parents.tolist(),
            "offset_distance": getattr(s.robots, "offset_distance", 0.0),
            "arena": arena,
            "view": _view(s, arena),
            "drivable": isinstance(path, OperatorPath),
            "max_speed": path.max_speed if isinstance(path, OperatorPath) else None,
            "max_accel": path.max_accel if isinstance(path, OperatorPath) else None,
            "dt": self._period(),
            "mode": self.mode,
            "params": {
                "law": c.law, "velocities": c.velocities, "k": c.k, "km": c.km, "tau": c.tau,
                "shape": "scenario",
            },
            "shapes": list(SHAPE_CHOICES),
            "settable": list(SETTABLE),
            "duration": self.duration,
        }  # fmt: skip

    def _period(self) -> float:
        return self.original.simulation.dt

    def _drain(self, t: float) -> tuple[Scenario | None, list[tuple[str, Any]]]:
        """Apply the inbox at the sample at ``t``: run-state commands now; the last scenario
        change (if any) and the changes made, for the caller to put into force."""
        changed: Scenario | None = None
        made: list[tuple[str, Any]] = []
        while True:
            try:
                op, arg = self._inbox.get_nowait()
            except queue.Empty:
                return changed, made
            if op == "start" and self._state in ("ready", "paused"):
                self._state = "running"
                if isinstance(self.path, Pausable):
                    self.path.resume()
                self._event("start" if not made and t == 0 else "resume", t)
            elif op == "pause" and self._state == "running":
                self._state = "paused"
                if isinstance(self.path, OperatorPath):
                    self.path.hold()
                elif isinstance(self.path, Pausable):
                    self.path.suspend()
                self._event("pause", t)
            elif op == "finish":
                self.end_reason = self.end_reason or "finished by the operator (console)"
            elif op == "set":
                path, value, changed = arg
                made.append((path, value))
                self._event("set", t, path=path, value=value)

    def _account(self, t: float, norm: float) -> float:
        """Add the fleet error norm at ``t`` to the running e_tilde (trapezoids)."""
        if self._last_norm is not None:
            self.e_tilde += 0.5 * (self._last_norm + norm) * (t - self._last_t)
        self._last_norm, self._last_t = norm, t
        return self.e_tilde

    def _end(self, state: RunState, reason: str) -> None:
        self._state = state
        self.end_reason = reason
        self._event("end", self._last_t, state=state, reason=reason, folder=str(self.report_folder))
        latest = self._latest
        if latest is not None:
            self._latest = dataclasses.replace(latest, seq=latest.seq + 1, state=state)
        self._ended.set()


#: Without an arena, the view of a run an operator drives reaches this far (m) beyond the
#: robots and the path's start: room to drive before the page has to widen its view.
DRIVING_ROOM = 1.5


def _view(s: Scenario, arena: list[list[float]] | None) -> list[float]:
    """``[xmin, ymin, xmax, ymax]`` to draw: the arena, or the robots and the path's start
    with a margin (:data:`DRIVING_ROOM` at least when the path is an operator's)."""
    if arena is not None:
        a = np.asarray(arena, dtype=np.float64)
        lo, hi = a.min(axis=0), a.max(axis=0)
    else:
        pts = s.initial_positions()
        m0 = np.asarray(s.build_path().jet(0.0)[0]).reshape(1, 2)
        allp = np.vstack([pts, m0])
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        pad = max(0.5, 0.25 * float(np.max(hi - lo)))
        if s.path.type == "operator":
            pad = max(pad, DRIVING_ROOM)
        lo, hi = lo - pad, hi + pad
    return [float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])]


def _poses(states: FloatArray) -> FloatArray:
    if states.shape[1] == 3:
        return states
    return np.column_stack([states, np.zeros(states.shape[0])])


class SimSession(_Base):
    """Simulated robots in real time: the sampled engine's loop (:class:`SampledRun`, the
    same code as ``formtrack run``), one sample per ``dt / speed`` seconds of the clock.

    Parameters
    ----------
    scenario, folder, duration : as :class:`Session`'s
    speed : simulated seconds per second of the clock (1: real time)
    clock, sleep : the pacing clock (s) and how to wait on it (injectable for tests)
    priority : run the loop's thread at this real-time (``SCHED_FIFO``) priority, or None
    """

    def __init__(
        self,
        scenario: Scenario,
        folder: FsPath,
        duration: float | None = None,
        speed: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        priority: int | None = None,
    ) -> None:
        super().__init__(scenario, folder, duration, "simulated")
        self.speed = speed
        self.priority = priority
        self._clock, self._sleep = clock, sleep
        self.current = scenario
        self.config = self._config(scenario)
        steps = round(duration / scenario.simulation.dt) if duration is not None else 0
        self.run = SampledRun(
            self.config, scenario.initial_states(), scenario.build_sensing(), 1, steps
        )
        self.late = 0
        self.changes = 0
        self.trajectory: Trajectory | None = None
        self._seq = 0
        self._publish_initial()

    def _config(self, s: Scenario) -> ControllerConfig:
        return ControllerConfig(
            s.build_formation(), self.path, s.build_law(), s.build_model(), s.simulation.dt,
            Avoidance(s.safety.avoidance_radius, s.safety.avoidance_gain),
            s.sensing.comm_delay_steps,
        )  # fmt: skip

    def _publish_initial(self) -> None:
        cfg = self.config
        states = self.run.states
        m, dm, _ = self.path.jet(0.0)
        z = cfg.model.outputs(states)
        n = cfg.formation.n
        self._latest = Frame(
            0, 0.0, "ready", np.asarray(m), np.asarray(dm), self._target(), _poses(states),
            cfg.formation.desired(z, m), cfg.formation.errors(z, m), None,
            np.zeros(n, dtype=bool), 0.0, None, self._timing(),
        )  # fmt: skip

    def _target(self) -> FloatArray | None:
        return self.path.target if isinstance(self.path, OperatorPath) else None

    def _timing(self) -> dict[str, float | int | None]:
        return {
            "frames": self.run.k,
            "latency_ms_p50": None,
            "latency_ms_p99": None,
            "deadline_misses": self.late,
            "dropped_frames": self.run.dropped,
        }

    def _publish(self, smp: Sample) -> None:
        cfg = self.config
        model = cfg.model
        z = model.outputs(smp.states)
        norm = float(fleet_norm(smp.errors))
        e_tilde = self._account(smp.t, norm)
        delta = None
        if smp.deltas is not None:
            skip = ~np.append(cfg.estimated, True)
            delta = float(fleet_norm(smp.deltas, skip=skip))
        wheels = None
        if smp.wheels is not None and isinstance(model, UnicycleModel):
            wheels = smp.wheels * model.wheel_radius
        self._seq += 1
        self._latest = Frame(
            self._seq, smp.t, self._state, np.asarray(smp.m), np.asarray(smp.dm),
            self._target(), _poses(smp.states), cfg.formation.desired(z, smp.m), smp.errors,
            wheels, np.asarray(smp.saturated, dtype=bool), e_tilde, delta, self._timing(),
            self._events[-1] if self._events else None,
        )  # fmt: skip

    def run_loop(self) -> None:
        """Run until finish, stop or the duration (call in the session's thread)."""
        try:
            while self._state == "ready":
                self._drain(0.0)
                if self.stop_request.requested() or self.end_reason is not None:
                    break
                if self._state == "ready":
                    self._sleep(0.02)
            with real_time_priority(self.priority):
                self._paced()
        except FormtrackError as exc:  # a diverging run: its robots stop where they are
            self.error = exc
            self.stop_request.set(f"error: {exc}")
        finally:
            self.trajectory = self.run.trajectory() if self.run.k > 0 else None
            stop = self.stop_request.reason
            if stop is not None:
                self.exit_status = 2 if self.error is not None else 0
                self._end("stopped", stop)
            else:
                self._end("finished", self.end_reason or "completed")

    def _paced(self) -> None:
        start = self._clock()
        run = self.run
        while not self.stop_request.requested() and self.end_reason is None:
            t = run.t
            changed, made = self._drain(t)
            if changed is not None:
                self.current = changed
                self.config = self._config(changed)
                run.retune(self.config)
                self.changes += len(made)
            if self.stop_request.requested() or self.end_reason is not None:
                break
            smp = run.sample()
            self._publish(smp)
            if self.duration is not None and smp.t >= self.duration - 1e-9:
                self.end_reason = "completed"
                break
            run.move()
            due = start + run.t / self.speed
            now = self._clock()
            if now < due:
                self._sleep(due - now)
            else:
                self.late += 1


class LiveSession(_Base):
    """Emulated or real robots: the live loop (:func:`formtrack.runtime.loop.run_live`, the
    same code as ``formtrack live``), with the console's changes put in force between frames.

    Parameters
    ----------
    scenario, folder, duration : as :class:`Session`'s
    rig : the pose source and the robot link (emulated or hardware)
    settings : the loop's settings (its duration is the console's, or unbounded)
    mode : "emulated" or "hardware"
    metadata : facts for ``metrics.json``
    """

    def __init__(
        self,
        scenario: Scenario,
        folder: FsPath,
        duration: float | None,
        rig: Rig,
        settings: LoopSettings,
        mode: str,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(scenario, folder, duration, mode)
        self.rig = rig
        self.settings = settings
        self.metadata = dict(metadata or {})
        self.config = dataclasses.replace(controller_config(scenario), path=self.path)
        self.result: LiveResult | None = None
        self._seq = 0
        self._window: deque[float] = deque(maxlen=512)
        self._timing: tuple[float, float] | None = None
        states = scenario.initial_states()
        m, dm, _ = self.path.jet(0.0)
        z = self.config.model.outputs(states)
        f = self.config.formation
        self._latest = Frame(
            0, 0.0, "ready", np.asarray(m), np.asarray(dm), self._target(), states,
            f.desired(z, m), f.errors(z, m), None, np.zeros(f.n, dtype=bool), 0.0, None, {},
        )  # fmt: skip

    def _period(self) -> float:
        from formtrack.runtime.rig import frame_rate

        return 1.0 / frame_rate(self.original)

    def _target(self) -> FloatArray | None:
        return self.path.target if isinstance(self.path, OperatorPath) else None

    def _retune(
        self, t: float, config: RtControllerConfig
    ) -> tuple[RtControllerConfig, dict[str, Any]] | None:
        before = len(self._events)
        changed, made = self._drain(t)
        if self.end_reason is not None:
            self.stop_request.set(self.end_reason)
        if changed is not None:
            new = dataclasses.replace(controller_config(changed), path=self.path)
            path, value = made[-1]
            return new, {"path": path, "value": value}
        news = self._events[before:]
        if news:
            data = {k: v for k, v in news[-1].items() if k not in ("t", "wall_time")}
            return config, data
        return None

    def _watch(self, fr: LiveFrame) -> None:
        cfg = fr.config
        z = cfg.model.outputs(fr.poses)
        errors = cfg.formation.errors(z, fr.m)
        e_tilde = self._account(fr.t, float(fleet_norm(errors)))
        self._window.append(fr.latency * 1e3)
        if fr.k % 16 == 0 or self._timing is None:  # percentiles now and then: the loop's time
            lat = np.asarray(self._window)
            self._timing = (float(np.percentile(lat, 50)), float(np.percentile(lat, 99)))
        p50, p99 = self._timing
        delta = None
        if cfg.law.approximate:
            deltas = velocity_estimate_errors(cfg.formation, fr.phi, fr.phi_m, fr.dm, cfg.estimated)
            delta = float(fleet_norm(deltas, skip=~np.append(cfg.estimated, True)))
        self._seq += 1
        self._latest = Frame(
            self._seq, fr.t, self._state, fr.m, fr.dm, self._target(), fr.poses.copy(),
            cfg.formation.desired(z, fr.m), errors, fr.wheels.copy(), fr.saturated.copy(),
            e_tilde, delta,
            {"frames": fr.frames, "latency_ms_p50": p50, "latency_ms_p99": p99,
             "deadline_misses": fr.misses, "dropped_frames": fr.dropped},
            self._events[-1] if self._events else None,
        )  # fmt: skip

    def run_loop(self) -> None:
        """Wait for start, run the live loop until finish, stop, a fault or the duration."""
        try:
            while self._state == "ready":
                self._drain(0.0)
                if self.stop_request.requested() or self.end_reason is not None:
                    break
                if self._state == "ready":
                    time.sleep(0.02)
            if self._state == "running":
                self.result = run_live(
                    self.config, self.rig.source, self.rig.link, self.folder, self.settings,
                    stop=self.stop_request,
                    truth=self.rig.truth if self.mode == "emulated" else None,
                    metadata=self.metadata, retune=self._retune, watch=self._watch,
                )  # fmt: skip
        finally:
            try:
                self.rig.link.stop()
            except FormtrackError as exc:
                self._event("stop_failed", self._last_t, error=str(exc))
            result = self.result
            reason = result.stop_reason if result is not None else self.stop_request.reason
            if result is not None and result.error is not None:
                self.error = result.error
                self.exit_status = 2
            finished = reason is not None and (
                reason == "completed" or reason.startswith("finished")
            )
            self._end("finished" if finished else "stopped", reason or "stopped before start")
