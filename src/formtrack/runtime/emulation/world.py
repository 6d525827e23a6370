"""The true state of emulated differential-drive robots: what the synthetic camera films.

Each robot holds its wheel rim speeds piecewise constant; between changes it moves exactly on
an arc (:func:`formtrack.models.arc_step`, the sampled engine's zero-order-hold motion).
Wheel-speed changes may be scheduled for a later time (an emulated Create applies a command
at its next 15 ms update); the world advances lazily when someone asks where the robots are.
Thread-safe: emulated robots write from their own threads while the camera reads.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from formtrack._types import FloatArray
from formtrack.models import arc_step


@dataclass(frozen=True)
class _Change:
    t: float
    right: float
    left: float


class World:
    """Unicycles driven by wheel rim speeds.

    Parameters
    ----------
    poses : (n, 3) initial ``[x, y, theta]`` (m, rad) at time ``t0``
    axle_length : distance L between the wheels (m)
    t0 : the clock time (s) of ``poses``
    """

    def __init__(self, poses: FloatArray, axle_length: float, t0: float = 0.0) -> None:
        self._poses = np.array(poses, dtype=np.float64)
        self._n = self._poses.shape[0]
        self._L = float(axle_length)
        self._t = float(t0)
        self._wheels = np.zeros((self._n, 2))
        self._pending: list[list[_Change]] = [[] for _ in range(self._n)]
        self._lock = threading.Lock()

    @property
    def n_robots(self) -> int:
        """Number of robots."""
        return int(self._n)

    def set_wheels(self, robot: int, t: float, right: float, left: float) -> None:
        """From time ``t`` on, drive ``robot`` with rim speeds ``right``, ``left`` (m/s)."""
        with self._lock:
            self._pending[robot].append(_Change(float(t), float(right), float(left)))
            self._pending[robot].sort(key=lambda c: c.t)

    def wheels(self) -> FloatArray:
        """``(n, 2)`` rim speeds in force at the time last advanced to (m/s)."""
        with self._lock:
            return self._wheels.copy()

    def poses_at(self, t: float) -> FloatArray:
        """``(n, 3)`` poses at time ``t`` (the world never runs backwards: an earlier ``t``
        gives the poses at the latest time reached)."""
        with self._lock:
            self._advance(float(t))
            return self._poses.copy()

    def _advance(self, t: float) -> None:
        if t <= self._t:
            return
        for i in range(self._n):
            now = self._t
            queue = self._pending[i]
            while queue and queue[0].t <= t:
                change = queue.pop(0)
                if change.t > now:
                    self._poses[i] = self._move(self._poses[i], self._wheels[i], change.t - now)
                    now = change.t
                self._wheels[i] = (change.right, change.left)
            if t > now:
                self._poses[i] = self._move(self._poses[i], self._wheels[i], t - now)
        self._t = t

    def _move(self, pose: FloatArray, wheels: FloatArray, dt: float) -> FloatArray:
        vw = np.array([0.5 * (wheels[0] + wheels[1]), (wheels[0] - wheels[1]) / self._L])
        return arc_step(pose, vw, dt)
