"""Robot kinematics: point robots (eq. (1)) and unicycles (eqs. (28)-(33)).

Pure functions on arrays with robots as rows, plus two small frozen model objects that the
engines drive through one interface:

* ``outputs(states)``: the controlled points z_i (point robots: the position; unicycles:
  alpha_i of eq. (29));
* ``command(states, u_bar)``: the actuator command that makes d(outputs)/dt = u_bar
  (unicycles: the input-output linearisation of eq. (31), **without** the printed factor 1/2,
  then wheel speeds, saturation and quantisation);
* ``rates(states, command)`` for the continuous engine and ``step(states, command, dt)``, the
  exact motion over one zero-order-hold period, for the sampled engine.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from formtrack._types import BoolArray, FloatArray

#: A float or an array of them: the element-wise rules below take either.
Value = TypeVar("Value", float, FloatArray)
#: The smallest positive double: a floor that changes no positive number.
_TINY = 5e-324

# Element-wise rules, branch-free, on floats or arrays. The functions on fleets below call them
# on arrays, and the compiled kernels inline them per robot (``numba.njit(inline="always")``),
# so both run one definition. (The kernels keep their own exact arc step; see
# formtrack.sim.compiled.kernels.scalar.arc_step.)


def point_step(z: Value, u: Value, dt: float) -> Value:
    """``z + dt u``: a point robot's exact motion over a hold period (m)."""
    return z + dt * u


def linearizing_pair(
    cos_th: Value, sin_th: Value, ux: Value, uy: Value, l: float
) -> tuple[Value, Value]:
    """``(v, w) = A^-1(theta) u_bar`` of eq. (31) without its 1/2, from cos and sin of theta."""
    return cos_th * ux + sin_th * uy, (-sin_th * ux + cos_th * uy) / l


def wheel_pair(v: Value, w: Value, r: float, L: float) -> tuple[Value, Value]:
    """``(w_r, w_l)`` (rad/s) of ``(v, w)``, eqs. (32)-(33)."""
    forward = v / r
    turn = L / (2 * r) * w
    return forward + turn, forward - turn


def body_pair(wr: Value, wl: Value, r: float, L: float) -> tuple[Value, Value]:
    """``(v, w)`` of wheel speeds ``(w_r, w_l)``: the inverse of :func:`wheel_pair`."""
    return 0.5 * r * (wr + wl), r * (wr - wl) / L


def wheel_limit_scale(wr: Value, wl: Value, limit: float) -> tuple[Value, bool | BoolArray]:
    """The common factor that brings both wheels within ``limit`` (rad/s, > 0), and whether it
    binds: ``limit / peak`` above the limit, exactly 1 at or below it (also for ``limit = inf``
    and wheels at rest), ``peak = max(|w_r|, |w_l|)``. No division by zero: the kernels'
    error model raises on one."""
    peak = np.maximum(np.abs(wr), np.abs(wl))
    scale: Value = np.maximum(np.minimum(peak, limit), _TINY) / np.maximum(peak, _TINY)
    return scale, peak > limit


def round_rim_speed(wheel: Value, r: float, step: float) -> Value:
    """A wheel speed (rad/s) whose rim speed is rounded to a multiple of ``step`` (m/s)."""
    out: Value = np.rint(wheel * r / step) * step / r
    return out


def controlled_point(poses: npt.ArrayLike, l: float) -> FloatArray:
    """alpha_i = [x + l cos theta, y + l sin theta] of eq. (29), shape ``(..., n, 2)``."""
    p = np.asarray(poses, dtype=np.float64)
    th = p[..., 2]
    out = np.empty((*p.shape[:-1], 2))
    np.add(p[..., 0], l * np.cos(th), out=out[..., 0])
    np.add(p[..., 1], l * np.sin(th), out=out[..., 1])
    return out


def linearizing_command(poses: npt.ArrayLike, u_bar: npt.ArrayLike, l: float) -> FloatArray:
    """[v, w] = A^-1(theta) u_bar, so that d alpha/dt = u_bar (eq. (31) without its 1/2).

    Parameters
    ----------
    poses : (..., n, 3) ``[x, y, theta]``
    u_bar : (..., n, 2) desired velocity of alpha (m/s)
    l : offset distance of alpha ahead of the axle midpoint (m)
    """
    p = np.asarray(poses, dtype=np.float64)
    u = np.asarray(u_bar, dtype=np.float64)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    out = np.empty((*c.shape, 2))  # cheaper than np.stack on the live loop's tiny arrays
    out[..., 0], out[..., 1] = linearizing_pair(c, s, u[..., 0], u[..., 1], l)
    return out


def unicycle_rates(poses: npt.ArrayLike, vw: npt.ArrayLike) -> FloatArray:
    """d[x, y, theta]/dt of eq. (28), shape ``(..., n, 3)``."""
    p = np.asarray(poses, dtype=np.float64)
    c = np.asarray(vw, dtype=np.float64)
    th = p[..., 2]
    return np.stack([c[..., 0] * np.cos(th), c[..., 0] * np.sin(th), c[..., 1]], axis=-1)


def arc_step(poses: npt.ArrayLike, vw: npt.ArrayLike, dt: float) -> FloatArray:
    """Exact pose after ``dt`` at constant ``[v, w]``: a circular arc (a line when w = 0).

    The chord has length ``v dt sinc(w dt / 2)`` and heading ``theta + w dt / 2``; written so it
    is exact and smooth through w = 0 (no division by w).
    """
    p = np.asarray(poses, dtype=np.float64)
    c = np.asarray(vw, dtype=np.float64)
    v, w = c[..., 0], c[..., 1]
    half = 0.5 * w * dt
    chord = v * dt * np.sinc(half / np.pi)  # numpy's sinc is sin(pi x) / (pi x)
    mid = p[..., 2] + half
    return np.stack(
        [p[..., 0] + chord * np.cos(mid), p[..., 1] + chord * np.sin(mid), p[..., 2] + 2 * half],
        axis=-1,
    )


def wheel_speeds(vw: npt.ArrayLike, r: float, L: float) -> FloatArray:
    """Wheel angular speeds ``[w_r, w_l]`` (rad/s) of a differential drive.

    w_r = v / r + (L / (2 r)) w and w_l = v / r - (L / (2 r)) w (eqs. (32)-(33) print w_r and
    w_l on the right-hand sides; they mean the robot's angular velocity w).
    """
    c = np.asarray(vw, dtype=np.float64)
    out = np.empty(c.shape)
    out[..., 0], out[..., 1] = wheel_pair(c[..., 0], c[..., 1], r, L)
    return out


def body_speeds(wheels: npt.ArrayLike, r: float, L: float) -> FloatArray:
    """``[v, w]`` from wheel speeds ``[w_r, w_l]``: the inverse of :func:`wheel_speeds`."""
    ww = np.asarray(wheels, dtype=np.float64)
    out = np.empty(ww.shape)
    out[..., 0], out[..., 1] = body_pair(ww[..., 0], ww[..., 1], r, L)
    return out


def saturate_wheels(wheels: npt.ArrayLike, limit: float) -> tuple[FloatArray, BoolArray]:
    """Scale both wheels of a robot by one factor so neither exceeds ``limit`` (rad/s).

    One common factor keeps w / v, hence the path's curvature. Returns the wheels and a mask
    of the robots that were saturated.
    """
    ww = np.asarray(wheels, dtype=np.float64)
    scale, over = wheel_limit_scale(ww[..., 0], ww[..., 1], limit)
    over = np.asarray(over)
    if not np.logical_or.reduce(over, axis=None):  # nothing to scale (the usual case)
        return ww.copy(), over
    return ww * scale[..., None], over


def quantize_wheels(wheels: npt.ArrayLike, r: float, step: float = 1e-3) -> FloatArray:
    """Round each wheel's rim speed to a multiple of ``step`` m/s (the Create's 1 mm/s)."""
    return round_rim_speed(np.asarray(wheels, dtype=np.float64), r, step)


@dataclass(frozen=True)
class PointModel:
    """Point robots, dz/dt = u (eq. (1)): outputs are the positions, commands are u."""

    state_dim: int = 2

    def outputs(self, states: FloatArray) -> FloatArray:
        """The controlled points: the positions themselves."""
        return states[..., :2]

    def command(self, states: FloatArray, u_bar: FloatArray) -> tuple[FloatArray, BoolArray]:
        """The command is u_bar itself; nothing saturates."""
        return np.array(u_bar, dtype=np.float64), np.zeros(u_bar.shape[:-1], dtype=bool)

    def rates(self, states: FloatArray, command: FloatArray) -> FloatArray:
        """dz/dt = u."""
        return command

    def step(self, states: FloatArray, command: FloatArray, dt: float) -> FloatArray:
        """Exact motion over a hold period: z + u dt."""
        return point_step(states, command, dt)


@dataclass(frozen=True)
class UnicycleModel:
    """Differential-drive unicycles controlled at alpha, l ahead of the axle (Section 5).

    Parameters
    ----------
    l : offset distance of alpha (m), non-zero
    wheel_radius : r (m)
    axle_length : L, distance between the wheels (m)
    max_wheel_speed : limit on |w_r|, |w_l| (rad/s) or None
    quantize : round wheel rim speeds to integer mm/s, as the Create's Drive Direct takes
    """

    l: float
    wheel_radius: float = 0.03
    axle_length: float = 0.25
    max_wheel_speed: float | None = None
    quantize: bool = False
    state_dim: int = 3

    def outputs(self, states: FloatArray) -> FloatArray:
        """alpha_i of eq. (29)."""
        return controlled_point(states, self.l)

    def wheels(self, vw: FloatArray) -> FloatArray:
        """Wheel speeds ``[w_r, w_l]`` of commands ``[v, w]``."""
        return wheel_speeds(vw, self.wheel_radius, self.axle_length)

    def command(self, states: FloatArray, u_bar: FloatArray) -> tuple[FloatArray, BoolArray]:
        """``[v, w]`` as applied after the wheel limit and quantisation, and the saturated mask."""
        vw = linearizing_command(states, u_bar, self.l)
        if self.max_wheel_speed is None and not self.quantize:
            return vw, np.zeros(vw.shape[:-1], dtype=bool)
        vw, _, saturated = self._limited(vw)
        return vw, saturated

    def command_wheels(
        self, states: FloatArray, u_bar: FloatArray
    ) -> tuple[FloatArray, FloatArray, BoolArray]:
        """:meth:`command`, and the wheel speeds ``[w_r, w_l]`` (rad/s) that realise it (what a
        live loop sends, without converting the command back)."""
        vw = linearizing_command(states, u_bar, self.l)
        if self.max_wheel_speed is None and not self.quantize:
            return vw, self.wheels(vw), np.zeros(vw.shape[:-1], dtype=bool)
        return self._limited(vw)

    def _limited(self, vw: FloatArray) -> tuple[FloatArray, FloatArray, BoolArray]:
        """``[v, w]``, wheel speeds and saturated mask after the wheel limit and quantisation."""
        wheels = self.wheels(vw)
        if self.max_wheel_speed is not None:
            wheels, saturated = saturate_wheels(wheels, self.max_wheel_speed)
        else:
            saturated = np.zeros(vw.shape[:-1], dtype=bool)
        if self.quantize:
            wheels = quantize_wheels(wheels, self.wheel_radius)
        return body_speeds(wheels, self.wheel_radius, self.axle_length), wheels, saturated

    def rates(self, states: FloatArray, command: FloatArray) -> FloatArray:
        """Eq. (28)."""
        return unicycle_rates(states, command)

    def step(self, states: FloatArray, command: FloatArray, dt: float) -> FloatArray:
        """The exact arc over a hold period."""
        return arc_step(states, command, dt)


RobotModel = PointModel | UnicycleModel
