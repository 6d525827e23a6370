"""A scripted console :class:`Session` for the protocol and page tests (no engine underneath).

:class:`FakeSession` publishes one :class:`Frame` per :meth:`FakeSession.advance` (or per tick of
:meth:`FakeSession.tick_every`, a background thread): the leader (the last row) sits at m(t),
which moves towards the last target, or at the last velocity, by at most ``max_speed * dt``
per sample; the followers sit at z* plus an error that decays by ``decay`` per sample. Every
call the server makes is recorded in :attr:`FakeSession.calls`, in order.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from formtrack.console.session import SETTABLE, SHAPES, Frame, RunState, Session
from formtrack.errors import ConsoleInputError

#: Offsets of the followers from the leader (m), non-unit and not axis-aligned.
OFFSETS = np.array([[-0.43, 0.29], [-0.37, -0.61], [0.52, -0.38], [-0.81, 0.17]])
DEAD_MAN_S = 0.5
HISTORY = 512
CHOICES = {
    "control.law": ("gamma1", "gamma2", "none"),
    "control.velocities": ("exact", "approximate"),
    "formation.shape": SHAPES,
}


class FakeSession(Session):
    """A deterministic console run of ``n`` robots.

    Parameters
    ----------
    n : robots (the leader is the last row)
    dt : sample period (s); run time advances by ``dt`` per sample while running
    max_speed : bound of |dm/dt| (m/s)
    start : m(0) (m)
    model : "unicycle" (wheel speeds, headings) or "point"
    drivable : the path is an operator path (else target/velocity/hold are refused)
    wheel_limit : wheel rim speed at which a robot counts as saturated (m/s)
    clock : monotonic seconds, for the dead man of :meth:`velocity` (injected in tests)
    """

    def __init__(
        self,
        n: int = 3,
        *,
        dt: float = 0.05,
        max_speed: float = 0.37,
        start: tuple[float, float] = (0.31, -0.23),
        model: str = "unicycle",
        drivable: bool = True,
        wheel_limit: float = 0.3,
        decay: float = 0.9,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.n, self.dt, self.max_speed = n, dt, max_speed
        self.model, self.drivable, self.wheel_limit, self.decay = (
            model,
            drivable,
            wheel_limit,
            decay,
        )
        self.clock = clock
        self.calls: list[tuple[Any, ...]] = []
        self.history: dict[int, Frame] = {}  # the last HISTORY frames published, by seq
        self._called = threading.Condition()
        self.params: dict[str, Any] = {
            "law": "gamma2",
            "velocities": "approximate",
            "k": 1.7,
            "km": 0.6,
            "tau": 0.3,
            "shape": "scenario",
        }
        rows = np.resize(OFFSETS, (max(n - 1, 0), 2)) * (1 + np.arange(max(n - 1, 0)) // 4)[:, None]
        self.offsets = np.vstack([rows, np.zeros((1, 2))])
        self.state: RunState = "ready"
        self.m = np.array(start, dtype=float)
        self.dm = np.zeros(2)
        self.goal: np.ndarray | None = None
        self.speed: np.ndarray | None = None
        self.speed_at = -math.inf
        self.seq = -1
        self.t = 0.0
        self.e_tilde = 0.0
        self.events: list[dict[str, Any]] = []
        self.folder = "/tmp/formtrack-fake-console-run"
        self._lock = threading.RLock()
        self._ended = threading.Event()
        self._latest: Frame | None = None
        self._ticker: threading.Thread | None = None
        self._ticking = threading.Event()
        self.advance()

    # -- what the tests read ---------------------------------------------------------------

    def _record(self, call: tuple[Any, ...]) -> None:
        with self._called:
            self.calls.append(call)
            self._called.notify_all()

    def wait_call(self, name: str, count: int = 1, timeout: float = 10.0) -> list[tuple[Any, ...]]:
        """Wait until ``count`` calls named ``name`` were recorded; those calls. ``timeout`` is
        a safety net: when it passes, the calls so far are returned (the test's assertion
        on them then fails with what was recorded)."""
        with self._called:
            self._called.wait_for(lambda: sum(c[0] == name for c in self.calls) >= count, timeout)
            return [c for c in self.calls if c[0] == name]

    # -- what the server reads ---------------------------------------------------------------

    def info(self) -> dict[str, Any]:
        self._record(("info",))
        parents = [*range(1, self.n), -1] if self.n > 1 else [-1]
        return {
            "name": "fake",
            "n": self.n,
            "model": self.model,
            "parents": parents,
            "offset_distance": 0.15 if self.model == "unicycle" else None,
            "arena": [[-3.0, -2.5], [3.0, -2.5], [3.0, 2.5], [-3.0, 2.5]],
            "view": [-3.2, -2.7, 3.2, 2.7],
            "drivable": self.drivable,
            "max_speed": self.max_speed,
            "max_accel": 0.8,
            "dt": self.dt,
            "mode": "simulated",
            "params": dict(self.params),
            "shapes": list(SHAPES),
            "settable": list(SETTABLE),
            "duration": None,
        }

    def latest(self) -> Frame | None:
        return self._latest

    def events_since(self, index: int) -> list[dict[str, Any]]:
        with self._lock:
            return list(self.events[index:])

    def wait(self, timeout: float | None = None) -> bool:
        return self._ended.wait(timeout)

    @property
    def ended(self) -> bool:
        return self._ended.is_set()

    # -- what the server drives ---------------------------------------------------------------

    def _drive_check(self, op: str) -> None:
        if not self.drivable:
            raise ConsoleInputError(
                f"{op}: path.type is 'circle'; only an operator path can be driven"
            )

    def target(self, x: float, y: float) -> None:
        self._record(("target", x, y))
        self._drive_check("target")
        with self._lock:
            self.goal, self.speed = np.array([x, y], dtype=float), None

    def velocity(self, vx: float, vy: float) -> None:
        self._record(("velocity", vx, vy))
        self._drive_check("velocity")
        with self._lock:
            self.speed, self.speed_at, self.goal = np.array([vx, vy]), self.clock(), None

    def hold(self) -> None:
        self._record(("hold",))
        self._drive_check("hold")
        with self._lock:
            self.goal, self.speed = None, None

    def start(self) -> None:
        self._record(("start",))
        self._command("running", "start")

    def pause(self) -> None:
        self._record(("pause",))
        self._command("paused", "pause")

    def stop(self, reason: str = "operator stop (console)") -> None:
        self._record(("stop", reason))
        self._end("stopped", "stop", reason=reason)

    def finish(self) -> None:
        self._record(("finish",))
        self._end("finished", "finish", reason="operator finish (console)", folder=self.folder)

    def set(self, path: str, value: Any) -> None:
        self._record(("set", path, value))
        if path not in SETTABLE:
            raise ConsoleInputError(f"set.path: must be one of {', '.join(SETTABLE)}, got {path!r}")
        key = path.split(".")[1]
        if path in CHOICES:
            if value not in CHOICES[path]:
                raise ConsoleInputError(
                    f"{path} must be one of {', '.join(CHOICES[path])}, got {value!r}"
                )
        elif not value > 0:
            raise ConsoleInputError(f"{path} must be > 0, got {value!r}")
        with self._lock:
            self.params["shape" if path == "formation.shape" else key] = value
            self._log("set", path=path, value=value)

    def _command(self, state: RunState, kind: str) -> None:
        with self._lock:
            if self.ended:
                raise ConsoleInputError(f"{kind}: the run has ended ({self.state})")
            self.state = state
            self._log(kind)

    def _end(self, state: RunState, kind: str, **data: Any) -> None:
        with self._lock:
            if self.ended:
                return
            self.state = state
            self._log(kind, **data)
            self.advance()  # the loop's last sample, with the final state
            self._ticking.clear()
            self._ended.set()

    def _log(self, kind: str, **data: Any) -> None:
        self.events.append({"event": kind, "t": round(self.t, 9), **data})

    # -- the scripted run ----------------------------------------------------------------------

    def advance(self, steps: int = 1) -> Frame:
        """Publish ``steps`` more samples (the reference moves only while running); the last."""
        with self._lock:
            for _ in range(steps):
                self._sample()
            frame = self._latest
        if frame is None:
            raise RuntimeError("no frame published")
        return frame

    def _sample(self) -> None:
        step = np.zeros(2)
        if self.state == "running" and not self.ended:
            if self.speed is not None and self.clock() - self.speed_at <= DEAD_MAN_S:
                step = self.speed * self.dt
            elif self.goal is not None:
                step = self.goal - self.m
            norm = float(np.hypot(*step))
            limit = self.max_speed * self.dt
            if norm > limit:
                step = step * (limit / norm)
            self.t += self.dt
        self.m = self.m + step
        self.dm = step / self.dt
        self.seq += 1
        rows = np.arange(self.n)
        desired = self.m + self.offsets
        errors = (
            0.1
            * (rows[:, None] + 1)
            * self.decay**self.seq
            * np.column_stack([np.cos(rows + 0.5), np.sin(rows + 0.5)])
        )
        errors[-1] = 0.0
        heading = math.atan2(self.dm[1], self.dm[0]) if np.any(self.dm) else 0.25
        poses = np.column_stack([desired + errors, np.full(self.n, heading)])
        wheels = None
        saturated = np.zeros(self.n, dtype=bool)
        if self.model == "unicycle":
            speed = float(np.hypot(*self.dm))
            wheels = np.column_stack([speed + 0.7 * errors[:, 0], speed - 0.7 * errors[:, 1]])
            saturated = np.abs(wheels).max(axis=1) >= self.wheel_limit
        else:
            poses[:, 2] = 0.0
        self.e_tilde += self.dt * float(np.hypot(errors[:, 0], errors[:, 1]).sum())
        self._latest = Frame(
            seq=self.seq,
            t=self.t,
            state=self.state,
            m=self.m.copy(),
            dm=self.dm.copy(),
            target=None if self.goal is None else self.goal.copy(),
            poses=poses,
            desired=desired,
            errors=errors,
            wheels=wheels,
            saturated=saturated,
            e_tilde=self.e_tilde,
            delta_norm=0.013 * self.decay**self.seq,
            timing={
                "frames": self.seq + 1,
                "latency_ms_p50": 1.25,
                "latency_ms_p99": 3.5,
                "deadline_misses": 0,
                "dropped_frames": None,
            },
            event=self.events[-1] if self.events else None,
        )
        self.history[self.seq] = self._latest
        self.history.pop(self.seq - HISTORY, None)

    def tick_every(self, period: float) -> None:
        """Publish a sample every ``period`` seconds from a background thread until the run
        ends or :meth:`stop_ticking` (for the browser tests, which need a live run)."""
        if self._ticker is not None:
            return
        self._ticking.set()

        def run() -> None:
            next_at = time.monotonic()
            while self._ticking.is_set() and not self.ended:
                next_at += period
                self.advance()
                time.sleep(max(0.0, next_at - time.monotonic()))

        self._ticker = threading.Thread(target=run, name="fake-session-ticks", daemon=True)
        self._ticker.start()

    def stop_ticking(self) -> None:
        """Stop the background ticks (idempotent)."""
        self._ticking.clear()
        if self._ticker is not None and self._ticker is not threading.current_thread():
            self._ticker.join(timeout=5.0)
        self._ticker = None

    def call_names(self) -> list[str]:
        """The names of the recorded calls, in order (``info`` left out)."""
        return [c[0] for c in self.calls if c[0] != "info"]
