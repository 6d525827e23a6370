"""The live loop: capture -> track -> estimate -> law -> safety -> wheel commands, per frame.

Frame-driven: the pose source paces the loop (a camera delivers frames at its rate; the fake
sources sleep until clock deadlines; nothing busy-waits). Each frame runs the sampled
engine's pipeline (:mod:`formtrack.runtime.controller`), the safety checks
(:mod:`formtrack.runtime.guard`) and sends the wheel speeds; stage times, deadline misses and
dropped frames are counted (:mod:`formtrack.runtime.timing`), and everything goes to the
crash-safe log (:mod:`formtrack.runtime.runlog`) as it happens. What the loop asks of its
process (signals, real-time priority, garbage collection, CPUs) is in
:mod:`formtrack.runtime.process`.

However the run ends (its duration, Ctrl-C or SIGTERM, a safety stop, a lost link, a command
that is not finite, a log that cannot be written, an error), every robot is stopped first,
then the reason is logged and the log is closed. The result holds the run's
:class:`~formtrack.Trajectory` (the simulator's record, :mod:`formtrack.runtime.record`) and
its ``timing``; :func:`formtrack.workflows.live.write_live_run` turns them into ``trajectory.csv``
and ``metrics.json`` (the runtime layer does not import the metrics and records modules).
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from formtrack._types import BoolArray, FloatArray, Trajectory
from formtrack.controller import carry_state
from formtrack.errors import FormtrackError, OutputError, RobotLinkError, SafetyStop
from formtrack.runtime.clock import Clock
from formtrack.runtime.controller import ControllerConfig, initial_state, step
from formtrack.runtime.guard import SafetyLimits, StallWatchdog, check_frame
from formtrack.runtime.interfaces import PoseSource, RobotLink
from formtrack.runtime.process import (
    StopRequest,
    collect_in_slack,
    garbage_collected_in_slack,
    real_time_priority,
    stop_on_signals,
)
from formtrack.runtime.record import Record, record_trajectory
from formtrack.runtime.runlog import FLUSH_INTERVAL, RunLog
from formtrack.runtime.timing import Deadlines, record_timing

__all__ = [
    "Deadlines",
    "LiveFrame",
    "LiveResult",
    "LoopSettings",
    "Record",
    "StopRequest",
    "record_timing",
    "record_trajectory",
    "run_live",
    "stop_on_signals",
]

_SUM = np.add.reduce  # a ufunc reduction: ndarray.sum() has a Python wrapper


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
    flush_interval: float = FLUSH_INTERVAL
    start_timeout: float = 1.0
    priority: int | None = None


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
    watch_clock: Clock | None = None,
    retune: Retune | None = None,
    watch: Callable[[LiveFrame], None] | None = None,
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
    watch_clock : the stall watchdog's clock (default real monotonic time)
    retune : called with (run time, the controller) before each frame's control; a new
        controller and the event to log (``{"path": ..., "value": ...}``, logged as ``set``,
        or with an ``"event"`` key naming another kind) from this frame on (the operator
        console's live changes), or None
    watch : called with each controlled frame's :class:`LiveFrame` after its commands were
        sent (the console's live view); it runs in the loop, so it must be quick

    Returns
    -------
    LiveResult

    Raises
    ------
    StartInterrupted
        A stop signal arrived before the loop took over (nothing was logged, no robot moved).
    OutputError
        The log cannot be created in ``folder`` (no robot moved).
    """
    stop = StopRequest() if stop is None else stop
    stop.running()
    n = config.formation.n
    online = config.path.online
    log = RunLog(folder, n, settings.flush_interval, truth=truth is not None, reference=online)
    meta = dict(metadata or {})
    log.event("start", 0.0, n_robots=n, law=config.law.label, duration=settings.duration, **meta)

    def halt(reason: str) -> None:
        stop.set(reason)
        try:
            link.stop()
        except RobotLinkError as exc:
            log.event("stop_failed", error=str(exc))

    limits = settings.limits
    watchdog = StallWatchdog(
        limits.stall_timeout, halt, limits.first_frame_timeout, clock=watch_clock
    )
    rec = Record(segments=[(0, config)])
    error: FormtrackError | None = None
    try:
        watchdog.start()
        # np.errstate: a command that is not finite is refused (a stop), not warned about.
        with (
            real_time_priority(settings.priority),
            garbage_collected_in_slack(),
            np.errstate(all="ignore"),
        ):
            hooks = _Hooks(truth, on_frame, retune, watch)
            config = _loop(config, source, link, settings, stop, watchdog, log, rec, hooks)
    except BaseException as exc:  # every way out of the loop is a stop with a reason
        reason, error = _stop_reason(exc, rec, log)
        stop.set(reason)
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
    if error is None and log.error is not None:  # the log failed where the loop did not see it
        error = log.error
    return LiveResult(folder, traj, timing, reason, error, meta)


def _stop_reason(exc: BaseException, rec: Record, log: RunLog) -> tuple[str, FormtrackError | None]:
    """The stop reason an exception out of the loop gives, and the error to report.

    An unexpected exception (a bug) still ends the run as a stop: robots stopped, the reason
    and the traceback logged in ``events.jsonl``, metrics written, one line for the user.
    """
    if isinstance(exc, SafetyStop):
        return str(exc), exc
    if isinstance(exc, RobotLinkError):
        return f"link: {exc}", exc
    if isinstance(exc, EOFError):
        return f"end of the recording ({exc})", None
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (SIGINT)", None
    if isinstance(exc, OutputError):  # the log cannot be written (a full disk)
        at = f" after t = {rec.t[-1]:.3f} s" if rec.t else ""
        return f"output: {exc}", OutputError(f"{exc}; every robot was stopped{at}")
    if isinstance(exc, FormtrackError):
        return f"error: {exc}", exc
    if not isinstance(exc, Exception):
        raise exc  # SystemExit and the like: not the loop's to handle
    t = f"t = {rec.t[-1]:.3f} s" if rec.t else "the first frame"
    what = f"{type(exc).__name__}: {exc}".replace("\n", " ")
    log.event("crash", rec.t[-1] if rec.t else None, error=what, traceback=traceback.format_exc())
    reason = f"internal error after {t}: {what}"
    return reason, FormtrackError(
        f"the live loop stopped on an {reason}; every robot was stopped (traceback in events.jsonl)"
    )


def not_finite_reason(config: ControllerConfig, t: float, wheels: FloatArray) -> str:
    """Why the commands of the frame at ``t`` (s) are not finite, for the stop reason.

    Parameters
    ----------
    config : the controller
    t : run time of the frame (s)
    wheels : (n, 2) the wheel speeds computed (rad/s), some not finite
    """
    robot = int(np.flatnonzero(~np.isfinite(wheels).all(axis=1))[0]) + 1
    with np.errstate(all="ignore"):
        m, dm, _ = config.path.jet(np.array([t]))
    where = f"robot {robot}'s wheel speeds at t = {t:.3f} s are not finite"
    if not (np.isfinite(m).all() and np.isfinite(dm).all()):
        x, y = (float(v) for v in np.asarray(m).reshape(-1)[:2])
        return (
            f"non-finite command: {where}: the desired path is not finite there "
            f"(m = ({x:g}, {y:g}))"
        )
    return (
        f"non-finite command: {where}: the controller diverged (gains too high for the "
        f"frame period {config.period:g} s?)"
    )


#: ``retune(t, config)``: a new controller and the event that says why, or None.
Retune = Callable[[float, ControllerConfig], "tuple[ControllerConfig, dict[str, Any]] | None"]


@dataclass(frozen=True)
class _Hooks:
    """What the caller of :func:`run_live` adds to each frame."""

    truth: Callable[[float], FloatArray] | None
    on_frame: Callable[[int, float], None] | None
    retune: Retune | None
    watch: Callable[[LiveFrame], None] | None


class LiveFrame(NamedTuple):
    """One controlled frame, for :func:`run_live`'s ``watch``.

    Parameters
    ----------
    k : frame number; t : run time (s)
    config : the controller in force
    poses : (n, 3) the poses used (held where a robot was not seen)
    m, dm : (2,) the path and its velocity used
    command : (n, 2) ``[v, w]``; wheels : (n, 2) rim speeds sent (m/s)
    phi : (n, 2) velocity estimates (NaN where none); phi_m : (2,) the path's
    saturated : (n,) robots at the wheel limit
    latency : this frame's latency (s); misses, dropped, frames : counts so far
    """

    k: int
    t: float
    config: ControllerConfig
    poses: FloatArray
    m: FloatArray
    dm: FloatArray
    command: FloatArray
    wheels: FloatArray
    phi: FloatArray
    phi_m: FloatArray
    saturated: BoolArray
    latency: float
    misses: int
    dropped: int
    frames: int


def _loop(
    config: ControllerConfig,
    source: PoseSource,
    link: RobotLink,
    settings: LoopSettings,
    stop: StopRequest,
    watchdog: StallWatchdog,
    log: RunLog,
    rec: Record,
    hooks: _Hooks,
) -> ControllerConfig:
    """Run frames until a stop; return the controller in force at the end."""
    truth, on_frame, retune, watch = hooks.truth, hooks.on_frame, hooks.retune, hooks.watch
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
            config.path.advance(t)
            state = initial_state(config, t, first)
            last_seen[:] = t
        if retune is not None:
            change = retune(t, config)
            if change is not None:
                new, event = change
                state = carry_state(config, new, state)
                config = new
                rec.segments.append((rec.frames, config))
                data = dict(event)
                log.event(str(data.pop("event", "set")), t, **data)
        config.path.advance(t)
        state, out = step(config, state, t, poses)
        if not math.isfinite(_SUM(out.wheels, axis=None)):
            raise SafetyStop(not_finite_reason(config, t, out.wheels))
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
        miss = dl.missed(info.track_s, control_s, send_s, latency)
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
        if log.reference is not None or watch is not None:
            m, dm, _ = config.path.jet(t)
            log.reference_used(t, m, dm)
            if watch is not None:
                watch(
                    LiveFrame(
                        k, t, config, state.measured, m, dm, out.command, out.wheels, out.phi,
                        out.phi_m, out.saturated, latency, rec.misses, int(info.dropped),
                        rec.frames,
                    )
                )  # fmt: skip
        if truth is not None:
            log.true_poses(t, truth(t_abs))
        log.flush_if_due()
        if on_frame is not None:
            on_frame(k, t)
        collect_in_slack()
        k += 1
        if t >= settings.duration - 1e-9:
            stop.set("completed")
    return config
