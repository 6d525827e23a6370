"""Paths made online by an operator, and paths recorded from a run.

The paper (Section 2) lets a human operator "control the displacement of the leader
remotely": the marching path m(t) is then made as the run goes and has no derivative known in
advance. :class:`OperatorPath` turns the operator's inputs (a target point, or a velocity)
into a feasible m(t) with a reference shaper (:func:`shape_step`): over each sample period the
reference moves with a constant acceleration, |dm/dt| <= ``max_speed`` and |d2m/dt2| <=
``max_accel`` at all times. Every sample used is kept, and :meth:`OperatorPath.recorded` gives
the run's m(t) as a :class:`Recorded` path that reproduces it exactly, so the operator's run
can be replayed offline.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray
from formtrack.paths.base import Path

if TYPE_CHECKING:  # scipy.interpolate takes 0.6 s to import: only a Recorded path needs it
    from scipy.interpolate import CubicHermiteSpline

#: Seconds a velocity input stays in force without a new one (the dead man).
DEADMAN_S = 0.5
_FIRST_CAPACITY = 1024

InputKind = Literal["hold", "velocity", "target"]


class OperatorInput(NamedTuple):
    """The operator's last input.

    Parameters
    ----------
    kind : ``"hold"`` (stand still), ``"velocity"`` (move at ``value`` m/s) or ``"target"``
        (go to the point ``value``, m)
    value : (2,) the velocity or the point
    stamp : the input clock's time when it was given (s)
    """

    kind: InputKind
    value: tuple[float, float]
    stamp: float


HOLD = OperatorInput("hold", (0.0, 0.0), -math.inf)


def _clip_norm(v: FloatArray, limit: float) -> FloatArray:
    norm = float(np.hypot(v[0], v[1]))
    return v * (limit / norm) if norm > limit else v


def desired_velocity(
    m: FloatArray,
    v: FloatArray,
    command: OperatorInput,
    h: float,
    max_speed: float,
    max_accel: float,
) -> FloatArray:
    """The velocity the shaper steers towards at the end of the next period: the input's, or
    towards the target the fastest speed that can still stop there.

    For a target at distance d, with v_a the velocity's component towards it, the end speed s
    is the least of ``max_speed``; the braking curve of the shaper's own motion (a stop at
    ``max_accel`` from s covers s^2 / (2 a) exactly, and this period covers h (v_a + s) / 2,
    so s^2 + a h s <= 2 a (d - h v_a / 2)); and ``d / h - v_a / 2``, the two-period landing
    (this period ends there, the next one stops exactly on the target). The reference so
    lands on the target at rest, overshooting on the way by at most about ``max_accel h^2``
    where the acceleration limit cuts a turn of the curve.

    Parameters
    ----------
    m, v : (2,) the reference and its velocity now (m, m/s)
    command : the operator's input
    h : the period to the next sample (s), > 0
    max_speed, max_accel : the limits (m/s, m/s^2)
    """
    if command.kind == "velocity":
        return _clip_norm(np.array(command.value, dtype=np.float64), max_speed)
    if command.kind == "target":
        d = np.array(command.value, dtype=np.float64) - m
        dist = float(np.hypot(d[0], d[1]))
        if dist == 0.0:
            return np.zeros(2)
        u = d / dist
        v_a = float(u[0] * v[0] + u[1] * v[1])
        room = max(dist - 0.5 * h * v_a, 0.0)
        ah = max_accel * h
        curve = 0.5 * (math.sqrt(ah * ah + 8.0 * max_accel * room) - ah)
        speed = max(0.0, min(max_speed, curve, dist / h - 0.5 * v_a))
        return u * speed
    return np.zeros(2)


def shape_step(
    m: FloatArray,
    v: FloatArray,
    command: OperatorInput,
    h: float,
    max_speed: float,
    max_accel: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One period of the reference shaper: constant acceleration towards the desired velocity.

    The acceleration is ``(v_des - v) / h`` clipped to ``max_accel``; the new velocity lies on
    the segment from ``v`` to ``v_des`` (both within ``max_speed``, so it is too, and so is
    every velocity in between: the norm is convex). Reaching ``v_des`` within the period
    lands on it exactly.

    Parameters
    ----------
    m, v : (2,) the reference and its velocity at the start of the period (m, m/s)
    command : the operator's input
    h : the period (s), > 0
    max_speed, max_accel : the limits (m/s, m/s^2), > 0

    Returns
    -------
    m_next, v_next, a : (2,) the reference and its velocity at the end, the acceleration
    """
    target_v = desired_velocity(m, v, command, h, max_speed, max_accel)
    dv = target_v - v
    if float(np.hypot(dv[0], dv[1])) <= max_accel * h:
        v_next = target_v
    else:
        v_next = v + _clip_norm(dv / h, max_accel) * h
        v_next = _clip_norm(v_next, max_speed)  # rounding only
    a = (v_next - v) / h
    m_next = m + 0.5 * h * (v + v_next)  # = m + v h + a h^2 / 2
    return m_next, v_next, a


@dataclass(frozen=True, eq=False)
class Recorded(Path):
    """A recorded m(t): samples ``points`` (and ``velocities``) at ``times``.

    With velocities the path is the cubic Hermite interpolant: exact at every sample, C1, and
    exactly the shaper's m(t) between samples (a constant-acceleration segment is a quadratic,
    which the Hermite cubic reproduces). Without them it is piecewise linear (dm/dt is each
    segment's slope). Before the first and after the last sample the path holds its end point.

    Parameters
    ----------
    times : (K,) float array, strictly increasing (s)
    points : (K, 2) float array (m)
    velocities : (K, 2) float array (m/s), or None
    """

    times: FloatArray
    points: FloatArray
    velocities: FloatArray | None = None
    _spline: CubicHermiteSpline | None = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=np.float64)
        points = np.asarray(self.points, dtype=np.float64).reshape(-1, 2)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "points", points)
        if self.velocities is not None:
            vel = np.asarray(self.velocities, dtype=np.float64).reshape(-1, 2)
            object.__setattr__(self, "velocities", vel)
            if times.shape[0] > 1:
                from scipy.interpolate import CubicHermiteSpline

                spline = CubicHermiteSpline(times, points, vel, axis=0)
                object.__setattr__(self, "_spline", spline)

    def jet(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        tt = np.asarray(t, dtype=np.float64)
        t0, t1 = float(self.times[0]), float(self.times[-1])
        tc = np.clip(tt, t0, t1)
        outside = ((tt < t0) | (tt > t1))[..., None]
        if self.times.shape[0] == 1:
            m = np.broadcast_to(self.points[0], (*tt.shape, 2)).copy()
            return m, np.zeros_like(m), np.zeros_like(m)
        if self._spline is not None:
            sp = self._spline
            m, dm, ddm = sp(tc), sp(tc, 1), sp(tc, 2)
        else:
            k = np.clip(np.searchsorted(self.times, tc, side="right") - 1, 0, len(self.times) - 2)
            h = self.times[k + 1] - self.times[k]
            slope = (self.points[k + 1] - self.points[k]) / h[..., None]
            m = self.points[k] + slope * (tc - self.times[k])[..., None]
            dm, ddm = slope, np.zeros_like(slope)
        dm = np.where(outside, 0.0, dm)
        ddm = np.where(outside, 0.0, ddm)
        return m, dm, ddm


class OperatorPath(Path):
    """m(t) made online from an operator's inputs, with |dm/dt| and |d2m/dt2| bounded.

    The loop that runs the controller calls :meth:`advance` with each sample's time before it
    evaluates the path there; inputs (:meth:`steer_to`, :meth:`steer_at`, :meth:`hold`) may come
    from any thread and take effect at the next :meth:`advance`. Without input the reference
    holds still; a velocity input lapses after ``deadman`` seconds of the input clock without a
    new one (the reference then brakes to rest).

    :meth:`jet` gives the recorded m(t): the shaper's piecewise-quadratic path through every
    sample so far (exact, to rounding, at the samples themselves), continued at constant
    velocity after the last.

    Parameters
    ----------
    start : (2,) the reference at t = 0 (m)
    max_speed, max_accel : bounds on |dm/dt| (m/s) and |d2m/dt2| (m/s^2), > 0
    deadman : seconds a velocity input stays in force
    clock : the input clock (s), default :func:`time.monotonic`
    """

    online = True

    def __init__(
        self,
        start: npt.ArrayLike,
        max_speed: float,
        max_accel: float,
        deadman: float = DEADMAN_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.start = np.asarray(start, dtype=np.float64).reshape(2)
        self.max_speed = float(max_speed)
        self.max_accel = float(max_accel)
        self.deadman = float(deadman)
        self._clock = clock
        self._input = HOLD
        # The record: times (K,) and points, velocities, accelerations (K, 2), in arrays that
        # double when full (appending is O(1), reading the record needs no copy); the last
        # sample's acceleration is 0 (constant velocity after it).
        self._n = 1
        self._times = np.zeros(_FIRST_CAPACITY)
        self._kin = np.zeros((_FIRST_CAPACITY, 3, 2))  # [m, dm, ddm] per sample
        self._kin[0, 0] = self.start

    # Inputs (any thread: each replaces one immutable tuple).

    def steer_to(self, x: float, y: float) -> None:
        """Drive the reference to the point ``(x, y)`` (m)."""
        self._input = OperatorInput("target", (float(x), float(y)), self._clock())

    def steer_at(self, vx: float, vy: float) -> None:
        """Drive the reference at ``(vx, vy)`` (m/s; clipped to ``max_speed``)."""
        self._input = OperatorInput("velocity", (float(vx), float(vy)), self._clock())

    def hold(self) -> None:
        """Hold the reference still (it brakes within ``max_accel``)."""
        self._input = OperatorInput("hold", (0.0, 0.0), self._clock())

    @property
    def input(self) -> OperatorInput:
        """The operator's last input."""
        return self._input

    @property
    def target(self) -> FloatArray | None:
        """The target point being driven to (m), or None."""
        cmd = self._input
        return np.array(cmd.value) if cmd.kind == "target" else None

    # The loop's side.

    def advance(self, t: float) -> None:
        """Shape the reference up to time ``t`` (s); a time not after the last sample is a
        no-op (the same sample evaluated twice)."""
        last = float(self._times[self._n - 1])
        if not t > last:
            return
        cmd = self._input
        if cmd.kind == "velocity" and self._clock() - cmd.stamp > self.deadman:
            cmd = HOLD
        h = t - last
        m, v, a = shape_step(
            self._kin[self._n - 1, 0],
            self._kin[self._n - 1, 1],
            cmd,
            h,
            self.max_speed,
            self.max_accel,
        )
        n = self._n
        if n == self._times.shape[0]:
            self._times = np.concatenate([self._times, np.zeros(n)])
            self._kin = np.concatenate([self._kin, np.zeros_like(self._kin)])
        self._kin[n - 1, 2] = a
        self._times[n] = t
        self._kin[n, 0], self._kin[n, 1] = m, v
        self._n = n + 1

    @property
    def samples(self) -> int:
        """Samples recorded so far (the first, at t = 0, included)."""
        return self._n

    def _record(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        n = self._n
        kin = self._kin[:n]
        return self._times[:n], kin[:, 0], kin[:, 1], kin[:, 2]

    def jet(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        times, points, vel, acc = self._record()
        tt = np.asarray(t, dtype=np.float64)
        k = np.clip(np.searchsorted(times, tt, side="right") - 1, 0, None)
        s = np.maximum(tt - times[k], 0.0)[..., None]
        a = acc[k]
        m = points[k] + vel[k] * s + 0.5 * a * s * s
        dm = vel[k] + a * s
        return m, dm, np.broadcast_to(a, m.shape).copy()

    def recorded(self) -> Recorded:
        """Every sample so far as a :class:`Recorded` path (cubic Hermite: exact)."""
        times, points, vel, _ = self._record()
        return Recorded(times.copy(), points.copy(), vel.copy())


class Pausable(Path):
    """A path known in advance that an operator can pause: while paused the reference holds
    still where it was (dm/dt = 0), and on resuming it goes on from there (its own time runs
    only while not paused). The pauses are kept, so :meth:`jet` gives the m(t) that was used.

    :meth:`suspend` and :meth:`resume` may come from any thread; they take effect at the next
    :meth:`advance` (a sample's time).

    Parameters
    ----------
    path : the scenario's path
    """

    online = True

    def __init__(self, path: Path) -> None:
        self.path = path
        self._want = False
        self._pauses: list[list[float]] = []  # [start, end] run times; end inf while paused

    def suspend(self) -> None:
        """Hold the reference from the next sample on."""
        self._want = True

    def resume(self) -> None:
        """Let the reference go on from the next sample on."""
        self._want = False

    @property
    def paused_ever(self) -> bool:
        """True once a pause has taken effect."""
        return bool(self._pauses)

    def advance(self, t: float) -> None:
        open_ = bool(self._pauses) and math.isinf(self._pauses[-1][1])
        if self._want and not open_:
            self._pauses.append([float(t), math.inf])
        elif not self._want and open_:
            self._pauses[-1][1] = float(t)

    def _own_time(self, t: FloatArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """The path's own time at run times ``t`` and where the reference was held."""
        own = t.copy()
        held = np.zeros(t.shape, dtype=bool)
        for start, end in self._pauses:  # own time = run time less the time spent paused
            held |= (t >= start) & (t < end)
            own = own - np.clip(t - start, 0.0, end - start)
        return own, held

    def jet(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        tt = np.asarray(t, dtype=np.float64)
        own, held = self._own_time(tt)
        m, dm, ddm = self.path.jet(own)
        still = held[..., None]
        return m, np.where(still, 0.0, dm), np.where(still, 0.0, ddm)
