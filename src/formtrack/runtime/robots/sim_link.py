"""A pure-software robot link: wheel speeds go straight into a :class:`World`.

The counterpart of :class:`~formtrack.runtime.robots.serial_link.SerialFleet` for runs without
robots or emulated ports; with :class:`~formtrack.runtime.source.WorldPoseSource` and a
:class:`~formtrack.runtime.clock.VirtualClock` it reproduces the sampled-data engine.
"""

from __future__ import annotations

import threading

import numpy as np

from formtrack._types import FloatArray
from formtrack.runtime.clock import Clock
from formtrack.runtime.emulation.world import World

#: The Create's wheel speed limit (m/s).
MAX_RIM_SPEED = 0.5


class SimulatedLink:
    """Drive a :class:`World` directly, with the Create's +-0.5 m/s and 1 mm/s steps.

    Parameters
    ----------
    world : the robots
    clock : the run's clock; a command takes effect at the time it is sent
    quantize : round rim speeds to whole mm/s, as Drive Direct does
    """

    def __init__(self, world: World, clock: Clock, quantize: bool = True) -> None:
        self.world, self.clock, self.quantize = world, clock, quantize
        self.n_robots = world.n_robots
        self.halted = False
        self._lock = threading.Lock()

    def send(self, wheels: FloatArray) -> None:
        """Wheel rim speeds ``(n, 2)`` ``[right, left]`` (m/s)."""
        w = np.clip(np.asarray(wheels, dtype=np.float64), -MAX_RIM_SPEED, MAX_RIM_SPEED)
        if self.quantize:
            w = np.round(w * 1000.0) / 1000.0
        with self._lock:
            if self.halted:
                return
            t = self.clock.now()
            for i, (right, left) in enumerate(w):
                self.world.set_wheels(i, t, right, left)

    def stop(self) -> None:
        """Zero wheel speeds; no commands after this."""
        with self._lock:
            self.halted = True
            t = self.clock.now()
            for i in range(self.n_robots):
                self.world.set_wheels(i, t, 0.0, 0.0)

    def close(self) -> None:
        """Stop."""
        self.stop()
