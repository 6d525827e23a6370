"""Clocks that pace the live loop: real monotonic time, or virtual time for lock-step runs.

The loop, the links, the emulated robots and the synthetic camera all read one clock, so the
same code runs in real time (``time.monotonic()`` deadlines and ``time.sleep``, never a busy
wait) or in virtual time, where sleeping first lets the emulated hardware finish its work and
then jumps to the deadline: a lock-step run with ideal timing.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Protocol


class Clock(Protocol):
    """What the runtime needs of time: read it, and sleep until a deadline."""

    def now(self) -> float:
        """Seconds on a monotonic scale."""
        ...

    def sleep_until(self, deadline: float) -> None:
        """Return at (or just after) ``deadline``; at once if it has passed."""
        ...


class RealClock:
    """Wall time: ``time.monotonic()`` and ``time.sleep`` (no busy wait)."""

    def now(self) -> float:
        """``time.monotonic()``."""
        return time.monotonic()

    def sleep_until(self, deadline: float) -> None:
        """Sleep until ``deadline`` (monotonic seconds)."""
        remaining = deadline - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)


class VirtualClock:
    """Virtual time that moves only when someone sleeps.

    ``sleep_until`` first calls every sync hook (each waits until an emulated device has
    consumed what was sent to it), then sets the time to the deadline. Commands sent at t_k
    therefore take effect at t_k exactly, as in the sampled-data engine.

    Parameters
    ----------
    start : the initial time (s)
    """

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._lock = threading.Lock()
        self._hooks: list[Callable[[], None]] = []

    def add_sync(self, hook: Callable[[], None]) -> None:
        """Call ``hook`` before every jump in time."""
        self._hooks.append(hook)

    def now(self) -> float:
        """The current virtual time (s)."""
        with self._lock:
            return self._t

    def sleep_until(self, deadline: float) -> None:
        """Let the emulated devices settle, then jump to ``deadline`` (never backwards)."""
        for hook in self._hooks:
            hook()
        with self._lock:
            self._t = max(self._t, float(deadline))


class FramePacer:
    """Frame deadlines ``t0 + k / fps`` for sources that make their own frames.

    :meth:`wait` sleeps until the next deadline. A caller that comes back more than one period
    late has missed frames: the pacer skips to the latest deadline that has passed and counts
    the skipped ones as dropped, as a camera's ring buffer would overwrite them.

    Parameters
    ----------
    clock : the run's clock
    fps : frames per second
    t0 : time of frame 0 (default: the first call of :meth:`wait`)
    """

    def __init__(self, clock: Clock, fps: float, t0: float | None = None) -> None:
        self.clock = clock
        self.period = 1.0 / fps
        self._t0 = t0
        self.index = -1
        self.dropped = 0

    @property
    def t0(self) -> float:
        """Time of frame 0 (s): the given one, else the time of the first :meth:`wait`."""
        if self._t0 is None:
            self._t0 = self.clock.now()
        return self._t0

    def wait(self) -> tuple[int, float]:
        """Sleep until the next frame's deadline; return its index and time (s)."""
        k = self.index + 1
        behind = int((self.clock.now() - self.t0) / self.period + 1e-9)
        if behind > k:
            self.dropped += behind - k
            k = behind
        deadline = self.t0 + k * self.period
        self.clock.sleep_until(deadline)
        self.index = k
        return k, deadline
