"""What an agent (or the supervisor) received, by sample, and what it counted on the way.

:class:`Inbox` keeps each record by ``(kind, robot, sample)`` until it is taken; a lock-step
agent takes the inputs of sample k only, waiting for them (never longer than its timeout).
A failure (a peer whose liveliness token went, a stop request) wakes every wait with its
reason. :class:`Meter` counts messages and bytes per kind in both directions and the latency
from the sender's time to the moment the record is used.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from formtrack._types import FloatArray
from formtrack.agents.wire import KINDS, Kind, unpack
from formtrack.errors import TransportError

Clock = Callable[[], float]


class Meter:
    """Messages and bytes sent and received per kind, the latencies of what was used, and in
    real time the records lost (dropped, or gaps in the sample indices), late (older than one
    already received, or after the deadline) and the age (samples) of the information used."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.sent = dict.fromkeys(KINDS, 0)
        self.received = dict.fromkeys(KINDS, 0)
        self.bytes_sent = 0
        self.bytes_received = 0
        self.latency: list[float] = []
        self.lost = dict.fromkeys(KINDS, 0)
        self.late = dict.fromkeys(KINDS, 0)
        self.ages: dict[str, list[int]] = {kind: [] for kind in KINDS}

    def on_lost(self, kind: Kind, count: int = 1) -> None:
        """Count ``count`` records of ``kind`` lost."""
        with self._lock:
            self.lost[kind] += count

    def on_late(self, kind: Kind) -> None:
        """Count one record of ``kind`` late."""
        with self._lock:
            self.late[kind] += 1

    def on_age(self, kind: Kind, samples: int) -> None:
        """Keep the age (samples) of one record of ``kind`` used."""
        with self._lock:
            self.ages[kind].append(samples)

    def on_send(self, kind: Kind, size: int) -> None:
        """Count one record of ``kind`` (``size`` bytes) sent."""
        with self._lock:
            self.sent[kind] += 1
            self.bytes_sent += size

    def on_receive(self, kind: Kind, size: int) -> None:
        """Count one record of ``kind`` received."""
        with self._lock:
            self.received[kind] += 1
            self.bytes_received += size

    def on_use(self, latency: float) -> None:
        """Keep one latency (s): sender's time to use."""
        with self._lock:
            self.latency.append(latency)

    def report(self, robot: int | str, duration: float) -> dict[str, Any]:
        """``communication.agents`` entry: counts, bytes, rates over ``duration`` (s of run),
        latency percentiles (ms)."""
        with self._lock:
            lat = np.array(self.latency) * 1000.0
            per_s = 1.0 / duration if duration > 0 else 0.0
            return {
                "robot": robot,
                "sent": dict(self.sent),
                "received": dict(self.received),
                "bytes_sent": self.bytes_sent,
                "bytes_received": self.bytes_received,
                "messages_per_s": {
                    "sent": sum(self.sent.values()) * per_s,
                    "received": sum(self.received.values()) * per_s,
                },
                "bytes_per_s": {
                    "sent": self.bytes_sent * per_s,
                    "received": self.bytes_received * per_s,
                },
                "latency_ms": {
                    "p50": float(np.percentile(lat, 50)) if lat.size else None,
                    "p99": float(np.percentile(lat, 99)) if lat.size else None,
                    "max": float(lat.max()) if lat.size else None,
                },
                "lost": dict(self.lost),
                "late": dict(self.late),
                "age_samples": {
                    kind: {"mean": float(np.mean(a)), "max": int(np.max(a))}
                    for kind, a in self.ages.items()
                    if a
                },
            }


class Inbox:
    """Records by ``(kind, robot, sample)``, filled by transport callbacks, taken by the loop.

    Parameters
    ----------
    meter : counts what arrives
    clock : the sender-time clock (wall time, s), for the latencies
    """

    def __init__(self, meter: Meter, clock: Clock = time.time) -> None:
        self.meter, self.clock = meter, clock
        self._cond = threading.Condition()
        self._items: dict[tuple[str, int, int], tuple[float, FloatArray]] = {}
        self.failure: str | None = None

    def deliver(self, kind: Kind, robot: int, payload: bytes) -> None:
        """A transport callback: count, decode and keep one record."""
        self.meter.on_receive(kind, len(payload))
        try:
            k, t_sent, values = unpack(kind, payload)
        except TransportError as exc:
            self.fail(str(exc))
            return
        with self._cond:
            self._items[(kind, robot, k)] = (t_sent, values)
            self._cond.notify_all()

    def fail(self, reason: str) -> None:
        """Wake every wait with ``reason`` (the first reason stays)."""
        with self._cond:
            if self.failure is None:
                self.failure = reason
            self._cond.notify_all()

    def take(self, kind: Kind, robot: int, k: int, timeout: float, who: str) -> FloatArray:
        """The values of ``kind`` from robot number ``robot`` (0: the fleet's own) for sample
        ``k``, waiting at most ``timeout`` seconds.

        Raises
        ------
        TransportError
            The record did not come in time, or the inbox failed (the reason).
        """
        key = (kind, robot, k)
        deadline = time.monotonic() + timeout
        with self._cond:
            while key not in self._items:
                if self.failure is not None:
                    raise TransportError(self.failure)
                left = deadline - time.monotonic()
                if left <= 0:
                    source = f"robot {robot}'s" if robot else "the"
                    raise TransportError(
                        f"{who}: no {kind} record from {source} {kind} source for sample {k} "
                        f"within {timeout:g} s (transport.timeout)"
                    )
                self._cond.wait(left)
            t_sent, values = self._items.pop(key)
        self.meter.on_use(self.clock() - t_sent)
        return values

    def subscriber(
        self, kind: Kind, robot_of: Callable[[str], int]
    ) -> Callable[[str, bytes], None]:
        """A transport callback that delivers records of ``kind`` under their robot number."""

        def callback(key: str, payload: bytes) -> None:
            self.deliver(kind, robot_of(key), payload)

        return callback


class Liveliness:
    """Who is alive (tokens seen), and a callback when someone watched goes away.

    Parameters
    ----------
    on_gone : called with the token's last chunk (``"3"``, ``"source"``) when it goes
    """

    def __init__(self, on_gone: Callable[[str], None] | None = None) -> None:
        self._cond = threading.Condition()
        self.alive: set[str] = set()
        self.on_gone = on_gone
        self.failure: str | None = None

    def fail(self, reason: str) -> None:
        """Wake :meth:`wait_for` with ``reason`` (the first reason stays)."""
        with self._cond:
            if self.failure is None:
                self.failure = reason
            self._cond.notify_all()

    def changed(self, key: str, alive: bool) -> None:
        """A transport liveliness callback."""
        who = key.rsplit("/", 1)[-1]
        with self._cond:
            if alive:
                self.alive.add(who)
            else:
                self.alive.discard(who)
            self._cond.notify_all()
        if not alive and self.on_gone is not None:
            self.on_gone(who)

    def wait_for(self, names: set[str], timeout: float, what: str) -> None:
        """Wait until every name in ``names`` is alive.

        Raises
        ------
        TransportError
            Some did not appear within ``timeout`` seconds (named).
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            while not names <= self.alive:
                if self.failure is not None:
                    raise TransportError(self.failure)
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = ", ".join(sorted(names - self.alive))
                    raise TransportError(
                        f"{what}: not seen within {timeout:g} s: {missing} (are they running, "
                        "and reachable through transport.listen/connect?)"
                    )
                self._cond.wait(left)

    def wait_gone(self, name: str, timeout: float) -> bool:
        """Wait until ``name`` is no longer alive; False if it still is after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while name in self.alive:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True
