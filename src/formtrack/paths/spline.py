"""Waypoint paths: a C2 cubic spline through timed points, with exact derivatives."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray
from formtrack.paths.base import Path

if TYPE_CHECKING:  # scipy.interpolate takes 0.6 s to import: only a Waypoints path needs it
    from scipy.interpolate import CubicSpline

SplineEnds = Literal["natural", "clamped", "periodic"]


@dataclass(frozen=True, eq=False)
class Waypoints(Path):
    """A cubic spline through ``points`` at ``times``.

    Outside ``[times[0], times[-1]]`` the path continues so that it stays as smooth as the
    spline: ``natural`` ends (zero curvature) continue along the end tangent at constant
    velocity, which keeps m(t) C2 everywhere; ``clamped`` ends (zero velocity) hold the end
    point (C1: the acceleration jumps to zero); ``periodic`` repeats (C2; needs the first and
    last points equal).

    Parameters
    ----------
    times : (K,) float array, strictly increasing (s)
    points : (K, 2) float array (m)
    ends : {"natural", "clamped", "periodic"}
    """

    times: FloatArray
    points: FloatArray
    ends: SplineEnds = "natural"
    _spline: CubicSpline = field(init=False, repr=False)

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=np.float64)
        points = np.asarray(self.points, dtype=np.float64)
        from scipy.interpolate import CubicSpline

        bc = "clamped" if self.ends == "clamped" else self.ends
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "_spline", CubicSpline(times, points, axis=0, bc_type=bc))

    def jet(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        t0, t1 = float(self.times[0]), float(self.times[-1])
        tt = np.asarray(t, dtype=np.float64)
        sp = self._spline
        if self.ends == "periodic":
            ts = t0 + np.mod(tt - t0, t1 - t0)
            return sp(ts), sp(ts, 1), sp(ts, 2)
        tc = np.clip(tt, t0, t1)
        m, dm, ddm = sp(tc), sp(tc, 1), sp(tc, 2)
        outside = ((tt < t0) | (tt > t1))[..., None]
        if self.ends == "natural":
            m = m + dm * (tt - tc)[..., None]
        else:
            dm = np.where(outside, 0.0, dm)
        ddm = np.where(outside, 0.0, ddm)
        return m, dm, ddm
