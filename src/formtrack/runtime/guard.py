"""Safety of a live run: the watchdogs, the arena boundary and the collision distance.

* :func:`check_frame` runs on every frame in the loop: a robot unseen for longer than the
  watchdog timeout, a robot outside the arena, or two robots closer than the minimum
  distance each give a stop reason;
* :class:`StallWatchdog` is a thread that stops every robot when the loop itself stops
  making progress (a camera that hangs, a stuck driver): the one stop that cannot wait for
  the loop.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np

from formtrack._types import FloatArray, IntArray
from formtrack.runtime.clock import Clock, RealClock
from formtrack.scenario.live import LiveSafetySpec

_DEFAULTS = LiveSafetySpec()
_SUM = np.add.reduce  # ufunc reductions: ndarray.min() and friends have Python wrappers
_MIN = np.minimum.reduce


@dataclass(frozen=True, eq=False)
class SafetyLimits:
    """Limits of a live run.

    Parameters
    ----------
    watchdog_timeout : longest time a robot may go unseen (s)
    stall_timeout : longest time the loop may go without a frame (s)
    first_frame_timeout : the same until the first frame has been processed and the second
        one has arrived (s): a camera's first frame, and the first pass through the loop's
        code, take longer than any later one
    arena : (2, 2) ``[[xmin, ymin], [xmax, ymax]]`` (m) that rear marks and controlled points
        must stay in, or None
    min_distance : two robots' axle midpoints closer than this stop the run (m; 0: off)

    The defaults are those of a scenario's ``live.safety``
    (:class:`~formtrack.scenario.live.LiveSafetySpec`, their one home).
    """

    watchdog_timeout: float = _DEFAULTS.watchdog_timeout
    stall_timeout: float = _DEFAULTS.stall_timeout
    first_frame_timeout: float = _DEFAULTS.first_frame_timeout
    arena: FloatArray | None = None
    min_distance: float = _DEFAULTS.min_distance


def check_frame(
    limits: SafetyLimits, t: float, poses: FloatArray, last_seen: FloatArray, l: float
) -> str | None:
    """The reason to stop at time ``t`` (s), or None.

    Parameters
    ----------
    limits : the run's limits
    t : the frame's time (s)
    poses : (n, 3) measured poses, NaN rows for robots not seen
    last_seen : (n,) time each robot was last seen (s)
    l : offset of the controlled point (m)
    """
    # Quick tests first (a few reductions); the offender is looked for only on a stop.
    if t - _MIN(last_seen) > limits.watchdog_timeout:
        unseen = t - last_seen
        worst = int(unseen.argmax())
        return (
            f"watchdog: robot {worst + 1} not seen for {unseen[worst]:.3f} s "
            f"(live.safety.watchdog_timeout {limits.watchdog_timeout:g} s)"
        )
    everyone = not math.isnan(_SUM(poses[:, 0]))
    rows = _rows(poses.shape[0]) if everyone else np.flatnonzero(~np.isnan(poses[:, 0]))
    p = poses if everyone else poses[rows]
    if limits.arena is not None and rows.size:
        rear = p[:, :2]
        alpha = np.empty_like(rear)
        np.add(rear[:, 0], l * np.cos(p[:, 2]), out=alpha[:, 0])
        np.add(rear[:, 1], l * np.sin(p[:, 2]), out=alpha[:, 1])
        lo, hi = limits.arena
        if (np.minimum(rear.min(0), alpha.min(0)) < lo).any() or (
            np.maximum(rear.max(0), alpha.max(0)) > hi
        ).any():
            for pts in (rear, alpha):
                out = np.flatnonzero(np.any((pts < lo) | (pts > hi), axis=1))
                if out.size:
                    i = out[0]
                    return (
                        f"arena: robot {rows[i] + 1} at ({pts[i, 0]:.3f}, {pts[i, 1]:.3f}) left "
                        f"live.safety.arena [[{lo[0]:g}, {lo[1]:g}], [{hi[0]:g}, {hi[1]:g}]]"
                    )
    if limits.min_distance > 0 and rows.size > 1:
        i, j = _pairs(rows.size)
        diff = p[i] - p[j]
        d = np.hypot(diff[:, 0], diff[:, 1])
        if _MIN(d) < limits.min_distance:
            q = int(d.argmin())
            a, b = sorted((int(rows[i[q]]) + 1, int(rows[j[q]]) + 1))
            return (
                f"collision risk: robots {a} and {b} are {d[q]:.3f} m apart "
                f"(live.safety.min_distance {limits.min_distance:g} m)"
            )
    return None


@cache
def _rows(n: int) -> IntArray:
    """``arange(n)``, read-only."""
    rows = np.arange(n)
    rows.setflags(write=False)
    return rows


@cache
def _pairs(n: int) -> tuple[IntArray, IntArray]:
    """Rows ``(i, j)`` of every pair ``i < j`` of ``n`` robots."""
    i, j = np.triu_indices(n, 1)
    return i, j


class StallWatchdog:
    """A thread that calls ``on_stall(reason)`` once if :meth:`kick` is not called for
    ``timeout`` seconds (it sleeps, never spins).

    Until the second kick (the first frame read, processed, and the next one read) the limit
    is ``first_timeout``: a camera takes longer to deliver its first frame, and the loop's
    first pass (first calls, caches) longer than any later one. The decision is
    :meth:`check`, a function of the clock's time (tests call it with a manual clock).

    Parameters
    ----------
    timeout : seconds without a kick that count as a stall
    on_stall : called from the watchdog's thread with the reason
    first_timeout : the limit before the second kick (default: ``timeout``)
    clock : what ``now()`` the watchdog reads (default real monotonic time)
    """

    def __init__(
        self,
        timeout: float,
        on_stall: Callable[[str], None],
        first_timeout: float | None = None,
        *,
        clock: Clock | None = None,
    ) -> None:
        self.timeout = timeout
        self.first_timeout = max(timeout, timeout if first_timeout is None else first_timeout)
        self._kicks = 0
        self._on_stall = on_stall
        self._clock: Clock = RealClock() if clock is None else clock
        self._last = self._clock.now()
        self._done = threading.Event()
        self.fired: str | None = None
        self._thread = threading.Thread(target=self._run, name="stall-watchdog", daemon=True)

    def start(self) -> None:
        """Start watching (the first kick is now)."""
        self._last = self._clock.now()
        self._thread.start()

    def kick(self) -> None:
        """The loop made progress."""
        self._last = self._clock.now()
        self._kicks += 1

    def close(self) -> None:
        """Stop watching."""
        self._done.set()
        if self._thread.is_alive():
            self._thread.join(1.0)

    def check(self) -> str | None:
        """The stall reason if the loop has been quiet too long now (calls ``on_stall`` once
        with it), else None."""
        if self.fired is not None:
            return self.fired
        quiet = self._clock.now() - self._last
        starting = self._kicks < 2
        if quiet <= (self.first_timeout if starting else self.timeout):
            return None
        if starting:
            self.fired = (
                f"stall: the loop got no frame for {quiet:.3f} s while starting "
                f"(live.safety.first_frame_timeout {self.first_timeout:g} s)"
            )
        else:
            self.fired = (
                f"stall: the loop got no frame for {quiet:.3f} s "
                f"(live.safety.stall_timeout {self.timeout:g} s)"
            )
        self._on_stall(self.fired)
        return self.fired

    def _run(self) -> None:
        while not self._done.wait(self.timeout / 4):
            if self.check() is not None:
                return
