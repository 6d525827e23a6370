"""Closed-form marching paths: circle, line, lemniscate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray
from formtrack.paths.base import Path, PolyHarmonic


def _vec(v: npt.ArrayLike) -> FloatArray:
    return np.asarray(v, dtype=np.float64).reshape(2)


@dataclass(frozen=True, eq=False)
class Circle(Path):
    """m(t) = center + radius [cos(omega t + phase), sin(omega t + phase)].

    Counter-clockwise for omega > 0. The paper's Fig. 3 path is
    ``Circle(center=[3, 3], radius=1, omega=0.2)``.

    Parameters
    ----------
    center : (2,) m
    radius : m
    omega : rad/s
    phase : rad
    """

    center: FloatArray
    radius: float
    omega: float
    phase: float = 0.0

    def harmonics(self) -> PolyHarmonic:
        amp = self.radius * np.exp(1j * self.phase) * np.array([1.0, -1j])
        if self.omega == 0.0:
            return PolyHarmonic(
                _vec(self.center) + np.real(amp),
                np.zeros(2),
                np.zeros(0),
                np.zeros((0, 2), complex),
            )
        return PolyHarmonic(_vec(self.center), np.zeros(2), np.array([self.omega]), amp[None, :])

    def jet(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        th = self.omega * np.asarray(t, dtype=np.float64) + self.phase
        c, s = np.cos(th)[..., None], np.sin(th)[..., None]
        r, w = self.radius, self.omega
        ring = np.concatenate([c, s], axis=-1)
        tangent = np.concatenate([-s, c], axis=-1)
        return _vec(self.center) + r * ring, r * w * tangent, -r * w * w * ring


@dataclass(frozen=True, eq=False)
class Line(Path):
    """m(t) = start + velocity t: constant marching velocity, zero acceleration."""

    start: FloatArray
    velocity: FloatArray

    def harmonics(self) -> PolyHarmonic:
        return PolyHarmonic(
            _vec(self.start), _vec(self.velocity), np.zeros(0), np.zeros((0, 2), complex)
        )

    def jet(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        tt = np.asarray(t, dtype=np.float64)[..., None]
        v = _vec(self.velocity)
        ones = np.ones_like(tt)
        return _vec(self.start) + v * tt, v * ones, np.zeros((*tt.shape[:-1], 2))


@dataclass(frozen=True, eq=False)
class Lemniscate(Path):
    """Figure-eight (lemniscate of Gerono): m(t) = center + size [sin(w t), sin(w t) cos(w t)].

    Starts at the center heading along +x (for omega > 0); one lap takes 2 pi / omega.
    """

    center: FloatArray
    size: float
    omega: float

    def harmonics(self) -> PolyHarmonic:
        s, w = self.size, self.omega
        amps = np.array([[-1j * s, 0.0], [0.0, -0.5j * s]])
        if w == 0.0:
            return PolyHarmonic(
                _vec(self.center), np.zeros(2), np.zeros(0), np.zeros((0, 2), complex)
            )
        return PolyHarmonic(_vec(self.center), np.zeros(2), np.array([w, 2.0 * w]), amps)

    def jet(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        th = self.omega * np.asarray(t, dtype=np.float64)
        s, w = self.size, self.omega
        s1, c1 = np.sin(th), np.cos(th)
        s2, c2 = np.sin(2 * th), np.cos(2 * th)
        m = np.stack([s * s1, 0.5 * s * s2], axis=-1)
        dm = np.stack([s * w * c1, s * w * c2], axis=-1)
        ddm = np.stack([-s * w * w * s1, -2.0 * s * w * w * s2], axis=-1)
        return _vec(self.center) + m, dm, ddm
