"""What every console run shares: the operator's path, the inbox its loop drains at each
sample, the published frame, the events and the end (:class:`BaseSession`)."""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from formtrack._types import FloatArray
from formtrack.console.session import (
    MAX_COORDINATE,
    MAX_VELOCITY,
    SETTABLE,
    Frame,
    RunState,
    Session,
)
from formtrack.errors import ConsoleInputError, FormtrackError, ScenarioError
from formtrack.paths import Path
from formtrack.paths.operator import OperatorPath, Pausable
from formtrack.runtime.process import StopRequest
from formtrack.scenario import Scenario
from formtrack.scenario.changes import SHAPE_CHOICES, apply_change


def _finite_point(name: str, x: float, y: float, bound: float) -> tuple[float, float]:
    for axis, v in (("x", x), ("y", y)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and abs(v) <= bound):
            raise ConsoleInputError(
                f"{name}.{axis} must be a finite number within +-{bound:g}, got {v!r}"
            )
    return float(x), float(y)


class BaseSession(Session):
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

    def _wait_for_start(self, sleep: Callable[[float], None]) -> None:
        """Hold the loop until the operator starts the run (or stops or finishes it first),
        polling the inbox every 20 ms."""
        while self._state == "ready":
            self._drain(0.0)
            if self.stop_request.requested() or self.end_reason is not None:
                return
            if self._state == "ready":
                sleep(0.02)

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
