"""The run behind the console: what the page and the WebSocket protocol drive and watch.

A :class:`Session` runs one scenario in its own thread (simulated robots paced by the clock,
emulated Creates, or real robots) and exposes a small thread-safe API that never blocks the
control loop: operator inputs and commands are put into a queue or a slot that the loop reads
at its next sample; the loop publishes each sample's state as an immutable :class:`Frame`
that readers take without a lock (:meth:`Session.latest`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from formtrack._types import BoolArray, FloatArray
from formtrack.scenario.changes import SETTABLE as SETTABLE
from formtrack.scenario.changes import SHAPE_CHOICES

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
