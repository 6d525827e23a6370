"""Inter-robot safety: the reactive collision-avoidance term and distance bookkeeping.

The paper programmed "a simple reactive control law" for avoidance without giving it; this is
one: the gradient of the potential ``gain/2 (1/d - 1/R)^2`` for every pair closer than the
safety radius R, added to the velocity command of the controlled point. It is zero outside R
(so it leaves the analysed laws untouched when robots keep their distance) and grows without
bound as d -> 0.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from formtrack._types import FloatArray

# Above this many robots the pairwise matrix gives way to a k-d tree.
_PAIRWISE_LIMIT = 256


def avoidance(z: FloatArray, radius: float, gain: float) -> FloatArray:
    """Repulsive velocity ``(n, 2)`` pushing apart pairs of points closer than ``radius``.

    Parameters
    ----------
    z : (n, 2) positions (m)
    radius : safety radius R (m); 0 turns the term off
    gain : strength (m^3/s)
    """
    n = z.shape[0]
    out = np.zeros_like(z)
    if radius <= 0 or n < 2:
        return out
    diff = z[:, None, :] - z[None, :, :]
    d = np.sqrt(np.sum(diff * diff, axis=-1))
    np.fill_diagonal(d, np.inf)
    near = d < radius
    if not near.any():
        return out
    dd = np.where(near, d, 1.0)
    mag = np.where(near, gain * (1.0 / dd - 1.0 / radius) / dd**3, 0.0)
    return np.asarray(np.sum(mag[..., None] * diff, axis=1))


def min_distance(positions: FloatArray) -> float:
    """Smallest distance between two robots of ``positions (n, 2)``; inf for one robot."""
    n = positions.shape[0]
    if n < 2:
        return float("inf")
    if n <= _PAIRWISE_LIMIT:
        diff = positions[:, None, :] - positions[None, :, :]
        d = np.sqrt(np.sum(diff * diff, axis=-1))
        np.fill_diagonal(d, np.inf)
        return float(d.min())
    dist, _ = cKDTree(positions).query(positions, k=2)
    return float(dist[:, 1].min())
