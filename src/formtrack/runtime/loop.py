"""The live loop: capture -> track -> estimate -> law -> safety -> wheel commands, per frame.

Frame-driven: the pose source paces the loop (a camera delivers frames at its rate; the fake
sources sleep until clock deadlines; nothing busy-waits). Each frame runs the sampled
engine's pipeline (:mod:`formtrack.runtime.controller`), the safety checks
(:mod:`formtrack.runtime.guard`) and sends the wheel speeds; stage times, deadline misses and
dropped frames are counted, and everything goes to the crash-safe log
(:mod:`formtrack.runtime.runlog`) as it happens.

However the run ends (its duration, Ctrl-C or SIGTERM, a safety stop, a lost link, an
error), every robot is stopped first, then the log is closed. The result holds the run's
:class:`~formtrack.Trajectory` (the simulator's record) and its ``timing``;
:func:`formtrack.cli.live.write_live_run` turns them into ``trajectory.csv`` and
``metrics.json`` (the runtime layer does not import the metrics and records modules).
"""

from __future__ import annotations

import gc
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formtrack._types import FloatArray, Trajectory
from formtrack.errors import FormtrackError, RobotLinkError, SafetyStop
from formtrack.estimators import velocity_estimate_errors
from formtrack.runtime.controller import ControllerConfig, initial_state, step
from formtrack.runtime.guard import SafetyLimits, StallWatchdog, check_frame
from formtrack.runtime.interfaces import PoseSource, RobotLink
from formtrack.runtime.runlog import RunLog
from formtrack.safety import min_distance
from formtrack.scenario.live import DeadlinesSpec, LiveSpec

_SUM = np.add.reduce  # a ufunc reduction: ndarray.sum() has a Python wrapper


@dataclass(frozen=True)
class Deadlines:
    """Per-frame budgets in seconds: tracking, control (estimate, law, safety), sending, total.

    A scenario's ``live.deadlines`` states them in milliseconds; :meth:`from_spec` is the one
    conversion.
    """

    track: float
    control: float
    send: float
    total: float

    @classmethod
    def from_spec(cls, spec: DeadlinesSpec | None = None) -> Deadlines:
        """The budgets of ``live.deadlines`` (ms; default: its defaults) in seconds."""
        d = DeadlinesSpec() if spec is None else spec
        return cls(d.track_ms / 1e3, d.control_ms / 1e3, d.send_ms / 1e3, d.total_ms / 1e3)


@dataclass(frozen=True, eq=False)
class LoopSettings:
    """How long and how safely the loop runs.

    Parameters
    ----------
    duration : run time after the first frame (s)
    limits : the safety limits
    deadlines : the per-stage budgets
    flush_interval : longest time a log line stays unflushed (s)
    start_timeout : every robot must have been seen this long after the first frame (s)
    priority : run the loop's thread at this real-time (``SCHED_FIFO``) priority, 1-99
        (Linux; needs root, ``CAP_SYS_NICE`` or an ``ulimit -r`` allowance), or None
    """

    duration: float
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    deadlines: Deadlines = field(default_factory=Deadlines.from_spec)
    flush_interval: float = LiveSpec.model_fields["log_flush"].default
    start_timeout: float = 1.0
    priority: int | None = None


class StopRequest:
    """The first reason given to stop the run (thread- and signal-safe)."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self._lock = threading.Lock()

    def requested(self) -> bool:
        """True once a reason was given."""
        return self.reason is not None

    def set(self, reason: str) -> None:
        """Ask the loop to stop; later reasons do not replace the first."""
        with self._lock:
            if self.reason is None:
                self.reason = reason


@contextmanager
def stop_on_signals(stop: StopRequest) -> Iterator[None]:
    """While inside, SIGINT (Ctrl-C) and SIGTERM ask the loop to stop (main thread only)."""
    names = {signal.SIGINT: "interrupted (SIGINT)", signal.SIGTERM: "terminated (SIGTERM)"}
    old = {s: signal.getsignal(s) for s in names}

    def handler(signum: int, _frame: Any) -> None:
        stop.set(names[signal.Signals(signum)])

    for s in names:
        signal.signal(s, handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@dataclass(frozen=True, eq=False)
class LiveResult:
    """What a live run produced.

    Parameters
    ----------
    folder : the run folder
    trajectory : the run's record, or None if no frame was controlled
    timing : frames, latency percentiles (ms), deadline misses, dropped frames, stop reason
    stop_reason : why the run ended (``"completed"`` when its duration ran out)
    error : the error to report (a safety stop, a lost link), or None
    metadata : the facts given to :func:`run_live`
    """

    folder: Path
    trajectory: Trajectory | None
    timing: dict[str, Any]
    stop_reason: str
    error: FormtrackError | None
    metadata: dict[str, Any] = field(default_factory=dict)


@dataclass
class Record:
    """What the loop keeps of every controlled frame, for the run's :class:`Trajectory`."""

    t: list[float] = field(default_factory=list)
    poses: list[FloatArray] = field(default_factory=list)
    seen: list[FloatArray] = field(default_factory=list)
    command: list[FloatArray] = field(default_factory=list)
    phi: list[FloatArray] = field(default_factory=list)
    phi_m: list[FloatArray] = field(default_factory=list)
    latency: list[float] = field(default_factory=list)
    stages: list[FloatArray] = field(default_factory=list)
    saturated: int = 0
    misses: int = 0
    frames: int = 0


def run_live(
    config: ControllerConfig,
    source: PoseSource,
    link: RobotLink,
    folder: Path,
    settings: LoopSettings,
    *,
    stop: StopRequest | None = None,
    truth: Callable[[float], FloatArray] | None = None,
    metadata: dict[str, Any] | None = None,
    on_frame: Callable[[int, float], None] | None = None,
) -> LiveResult:
    """Run the loop until its duration, a stop request or a failure; always stop the robots.

    Parameters
    ----------
    config : the controller (formation, path, law, robot model)
    source : where poses come from
    link : where wheel speeds go
    folder : the run folder (the log is written there as the run goes)
    settings : duration, safety limits, deadlines
    stop : a stop request shared with signal handlers or other threads
    truth : for emulated runs, the robots' true poses at a clock time (logged in ``truth.csv``)
    metadata : facts to keep in ``metrics.json`` and the record (scenario name, mode)
    on_frame : called with (frame number, run time) after each frame

    Returns
    -------
    LiveResult
    """
    stop = StopRequest() if stop is None else stop
    n = config.formation.n
    log = RunLog(folder, n, settings.flush_interval, truth=truth is not None)
    meta = dict(metadata or {})
    log.event("start", 0.0, n_robots=n, law=config.law.label, duration=settings.duration, **meta)

    def halt(reason: str) -> None:
        stop.set(reason)
        try:
            link.stop()
        except RobotLinkError as exc:
            log.event("stop_failed", error=str(exc))

    limits = settings.limits
    watchdog = StallWatchdog(limits.stall_timeout, halt, limits.first_frame_timeout)
    rec = Record()
    error: FormtrackError | None = None
    try:
        watchdog.start()
        with real_time_priority(settings.priority), garbage_collected_in_slack():
            _loop(config, source, link, settings, stop, watchdog, log, rec, truth, on_frame)
    except SafetyStop as exc:
        stop.set(str(exc))
        error = exc
    except RobotLinkError as exc:
        stop.set(f"link: {exc}")
        error = exc
    except EOFError as exc:
        stop.set(f"end of the recording ({exc})")
    except KeyboardInterrupt:
        stop.set("interrupted (SIGINT)")
    except FormtrackError as exc:
        stop.set(f"error: {exc}")
        error = exc
    finally:
        watchdog.close()
        try:
            link.stop()
        except RobotLinkError as exc:
            log.event("stop_failed", error=str(exc))
    reason = stop.reason or "completed"
    if watchdog.fired is not None and error is None:
        error = SafetyStop(watchdog.fired)
    traj = record_trajectory(config, rec, meta)
    timing = record_timing(rec, int(source.info.dropped), reason)
    log.event("stop", rec.t[-1] if rec.t else None, reason=reason, frames=rec.frames)
    log.close()
    return LiveResult(folder, traj, timing, reason, error, meta)


@contextmanager
def real_time_priority(priority: int | None) -> Iterator[None]:
    """While inside, the calling thread runs under ``SCHED_FIFO`` at ``priority`` (None: as
    it is): other programs then wait while the loop works, instead of the loop waiting for
    them. The loop never spins (it blocks on the camera), so it cannot starve the machine.

    Raises
    ------
    FormtrackError
        When the system does not allow it (not Linux, or no permission).
    """
    if priority is None:
        yield
        return
    if not hasattr(os, "sched_setscheduler"):
        raise FormtrackError("real-time priority needs Linux (os.sched_setscheduler)")
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        raise FormtrackError(
            f"real-time priority {priority} not permitted: run as root, give python "
            "CAP_SYS_NICE, or allow it with an rtprio limit (ulimit -r)"
        ) from None
    except OSError as exc:
        raise FormtrackError(f"real-time priority {priority}: {exc.strerror}") from None
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, param)


@contextmanager
def garbage_collected_in_slack() -> Iterator[None]:
    """While inside, the garbage collector runs only when :func:`collect_in_slack` says so.

    CPython's collector runs whenever enough objects were allocated, in the middle of
    whatever is running: a full collection of this process (numpy, scipy, pydantic loaded)
    takes about 10 ms, ten times the loop's latency budget. So everything alive at the start
    is frozen (:func:`gc.freeze`: never scanned again), automatic collection is off, and the
    loop collects after the frame's commands went out. Restored on the way out.
    """
    enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if enabled:
            gc.enable()


def collect_in_slack() -> None:
    """Collect the generations CPython's thresholds say are due (the same schedule as the
    automatic collector), now rather than inside the next frame."""
    t0, t1, t2 = gc.get_threshold()
    c0, c1, c2 = gc.get_count()
    if c0 >= t0:
        gc.collect(2 if c1 >= t1 and c2 >= t2 else 1 if c1 >= t1 else 0)


def _loop(
    config: ControllerConfig,
    source: PoseSource,
    link: RobotLink,
    settings: LoopSettings,
    stop: StopRequest,
    watchdog: StallWatchdog,
    log: RunLog,
    rec: Record,
    truth: Callable[[float], FloatArray] | None,
    on_frame: Callable[[int, float], None] | None,
) -> None:
    n = config.formation.n
    dl = settings.deadlines
    last_seen = np.full(n, -np.inf)
    everyone = np.ones(n, dtype=bool)
    everyone.setflags(write=False)
    first = np.full((n, 3), np.nan)
    state = None
    t0: float | None = None
    k = 0
    while not stop.requested():
        t_abs, poses = source.read()
        watchdog.kick()
        if stop.requested():
            break
        t0 = t_abs if t0 is None else t0
        t = t_abs - t0
        info = source.info
        if math.isnan(_SUM(poses[:, 0])):  # somebody not seen
            seen = ~np.isnan(poses[:, 0])
            last_seen[seen] = t
        else:
            seen = everyone
            last_seen.fill(t)
        c0 = time.perf_counter_ns()
        if state is None:  # wait until every robot has been seen once
            first[seen] = poses[seen]
            missing = np.flatnonzero(np.isnan(first[:, 0]))
            if missing.size:
                if t > settings.start_timeout:
                    names = ", ".join(str(i + 1) for i in missing)
                    raise SafetyStop(
                        f"start: robot {names} not seen within {settings.start_timeout:g} s "
                        "of the first frame"
                    )
                log.frame(
                    k, t, info.index, poses, np.zeros(5), False, info.dropped, info.detections
                )
                collect_in_slack()
                k += 1
                continue
            state = initial_state(config, t, first)
            last_seen[:] = t
        state, out = step(config, state, t, poses)
        reason = check_frame(settings.limits, t, poses, last_seen, config.model.l)
        if reason is not None:
            raise SafetyStop(reason)
        c1 = time.perf_counter_ns()
        link.send(out.wheels)
        c2 = time.perf_counter_ns()
        # From the frame's arrival to the last command written (tracking, the loop's own
        # book-keeping, control and sending).
        latency = (c2 - info.ready_ns) * 1e-9
        control_s, send_s = (c1 - c0) * 1e-9, (c2 - c1) * 1e-9
        stages = np.array([info.capture_s, info.track_s, control_s, send_s])
        miss = (
            info.track_s > dl.track
            or control_s > dl.control
            or send_s > dl.send
            or latency > dl.total
        )
        rec.t.append(t)
        rec.poses.append(state.measured.copy())
        rec.seen.append(seen)
        rec.command.append(out.command)
        rec.phi.append(out.phi)
        rec.phi_m.append(out.phi_m)
        rec.latency.append(latency)
        rec.stages.append(stages)
        rec.saturated += int(out.saturated.any())
        rec.misses += int(miss)
        rec.frames += 1
        log.frame(
            k, t, info.index, poses, np.append(stages, latency), miss, info.dropped, info.detections
        )
        log.commands_sent(t, out.command, out.wheels)
        if truth is not None:
            log.true_poses(t, truth(t_abs))
        log.flush_if_due()
        if on_frame is not None:
            on_frame(k, t)
        collect_in_slack()
        k += 1
        if t >= settings.duration - 1e-9:
            stop.set("completed")


def record_trajectory(
    config: ControllerConfig, rec: Record, meta: dict[str, Any]
) -> Trajectory | None:
    """The run's :class:`Trajectory` (the simulator's record), or None without a frame."""
    if not rec.t:
        return None
    t = np.array(rec.t)
    m, dm, _ = config.path.jet(t)
    states = np.stack(rec.poses)
    outputs = config.model.outputs(states)
    commands = np.stack(rec.command)
    deltas = None
    law, formation = config.law, config.formation
    if law.approximate:
        est = law.estimated_robots(formation)
        deltas = velocity_estimate_errors(
            formation, np.stack(rec.phi), np.stack(rec.phi_m), dm, est
        )
    closest = min(min_distance(p[:, :2]) for p in states)
    return Trajectory(
        t=t,
        reference=m,
        reference_velocity=dm,
        states=states,
        outputs=outputs,
        commands=commands,
        errors=formation.errors(outputs, m),
        deltas=deltas,
        extras={
            "wheels": config.model.wheels(commands),
            "seen": np.stack(rec.seen).astype(np.float64),
            "phi": np.stack(rec.phi),
        },
        metadata={
            **meta,
            "engine": "live",
            "law": law.label,
            "dt": config.period,
            "min_inter_robot_distance": closest,
            "saturated_steps": rec.saturated,
        },
    )


def record_timing(rec: Record, dropped: int, reason: str) -> dict[str, Any]:
    """The run's ``timing``: frames, latency and stage percentiles (ms), deadline misses,
    ``dropped`` frames and the stop reason."""
    lat = np.array(rec.latency) * 1e3
    stages = np.stack(rec.stages) * 1e3 if rec.stages else np.zeros((0, 4))

    def q(x: FloatArray, p: float) -> float | None:
        return float(np.quantile(x, p)) if x.size else None

    timing: dict[str, Any] = {
        "frames": rec.frames,
        "latency_ms_p50": q(lat, 0.5),
        "latency_ms_p99": q(lat, 0.99),
        "latency_ms_max": float(lat.max()) if lat.size else None,
        "deadline_misses": rec.misses,
        "dropped_frames": dropped,
        "stop_reason": reason,
    }
    for j, name in enumerate(("capture", "track", "control", "send")):
        timing[f"{name}_ms_p50"] = q(stages[:, j], 0.5)
        timing[f"{name}_ms_p99"] = q(stages[:, j], 0.99)
    return timing
