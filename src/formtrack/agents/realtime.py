"""``--timing realtime``: every process on its own clock, with whatever arrived last.

The supervisor ticks at dt on its monotonic clock (deadlines and sleep, never a busy wait):
at tick k it publishes the path and the measured poses of sample k, waits until half a period
later (the command deadline), applies to each robot the newest command it has received (a
command computed from sample k applies over [t_k, t_k+1), as the sampled engine's zero
computation time; one that misses the deadline counts as late and the previous command holds)
and moves the world. An agent computes on each new pose of its own robot, with the newest
parent pose, path and parent velocity it has (their age in samples is measured), and never
waits for them; inputs older than ``transport.timeout`` stop it.

Injected impairments (``transport.delay_ms``, ``transport.drop_rate``, seeded per receiver)
apply where a record is received: a dropped record is counted lost, a delayed one becomes
visible ``delay_ms`` after it arrived.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from formtrack._types import FloatArray
from formtrack.agents.inbox import Meter
from formtrack.agents.wire import Kind, unpack
from formtrack.errors import TransportError


@dataclass(frozen=True)
class Impairment:
    """An injected delay (s) and a loss probability, drawn from ``seed`` for one receiver."""

    delay: float = 0.0
    drop_rate: float = 0.0
    seed: int = 1
    receiver: int = 0


@dataclass(frozen=True)
class Received:
    """One record as received: its sample index, sender time and values."""

    k: int
    t_sent: float
    values: FloatArray


class Latest:
    """The newest records by ``(kind, robot)``, after the injected impairment.

    Parameters
    ----------
    meter : counts arrivals, losses (drops and gaps) and late records
    impairment : the injected delay and loss at this receiver
    """

    def __init__(self, meter: Meter, impairment: Impairment | None = None) -> None:
        self.meter = meter
        self.impair = impairment or Impairment()
        self._rng = np.random.default_rng([self.impair.seed, self.impair.receiver])
        self._cond = threading.Condition()
        self._recent: dict[tuple[str, int], deque[tuple[float, Received]]] = {}
        self._highest: dict[tuple[str, int], int] = {}
        self.failure: str | None = None
        self.finished = False

    def finish(self, key: str = "", payload: bytes = b"") -> None:
        """The supervisor ended the run (a transport callback): waits return None."""
        with self._cond:
            self.finished = True
            self._cond.notify_all()

    def deliver(self, kind: Kind, robot: int, payload: bytes) -> None:
        """A transport callback: count, maybe drop, keep with its release time."""
        self.meter.on_receive(kind, len(payload))
        try:
            k, t_sent, values = unpack(kind, payload)
        except TransportError as exc:
            self.fail(str(exc))
            return
        key = (kind, robot)
        # Sample 0 is the start, in lock-step (every process waits for it): never impaired.
        dropped = k > 0 and self.impair.drop_rate > 0 and self._rng.random() < self.impair.drop_rate
        release = time.monotonic() + (self.impair.delay if k > 0 else 0.0)
        with self._cond:
            top = self._highest.get(key, -1)
            if k <= top:
                self.meter.on_late(kind)
                return
            if top >= 0 and k > top + 1:  # records that never came (injected drops are not)
                self.meter.on_lost(kind, k - top - 1)
            self._highest[key] = k
            if dropped:
                self.meter.on_lost(kind)
                return
            self._recent.setdefault(key, deque(maxlen=256)).append(
                (release, Received(k, t_sent, values))
            )
            self._cond.notify_all()

    def fail(self, reason: str) -> None:
        """Wake every wait with ``reason``."""
        with self._cond:
            if self.failure is None:
                self.failure = reason
            self._cond.notify_all()

    def latest(self, kind: Kind, robot: int) -> Received | None:
        """The newest record released by now, or None."""
        now = time.monotonic()
        with self._cond:
            for release, rec in reversed(self._recent.get((kind, robot), ())):
                if release <= now:
                    return rec
        return None

    def newer(self, kind: Kind, robot: int, than: int, timeout: float, who: str) -> Received | None:
        """Wait for a record with a sample index above ``than`` (None: the run has ended).

        Raises
        ------
        TransportError
            None within ``timeout`` s, or a failure.
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                if self.failure is not None:
                    raise TransportError(self.failure)
                now = time.monotonic()
                queue = self._recent.get((kind, robot), ())
                ready = [r for rel, r in queue if rel <= now and r.k > than]
                if ready:
                    return ready[-1]
                if self.finished:
                    return None
                waiting = [rel for rel, r in queue if r.k > than]
                left = deadline - now
                if left <= 0:
                    raise TransportError(
                        f"{who}: no new {kind} record of robot {robot} within {timeout:g} s "
                        "(transport.timeout)"
                    )
                self._cond.wait(min([left, *(max(rel - now, 1e-4) for rel in waiting)]))

    def subscriber(
        self, kind: Kind, robot_of: Callable[[str], int]
    ) -> Callable[[str, bytes], None]:
        """A transport callback delivering records of ``kind`` under their robot number."""

        def callback(key: str, payload: bytes) -> None:
            self.deliver(kind, robot_of(key), payload)

        return callback
