"""Inter-robot safety: the reactive collision-avoidance term and distance bookkeeping.

The paper programmed "a simple reactive control law" for avoidance without giving it; this is
one: the gradient of the potential ``gain/2 (1/d - 1/R)^2`` for every pair closer than the
safety radius R, added to the velocity command of the controlled point. It is zero outside R
(so it leaves the analysed laws untouched when robots keep their distance) and grows without
bound as d -> 0.

Neighbour searches (the avoidance pairs, the smallest distance) compare every pair of robots
up to :data:`PAIRWISE_MAX_ROBOTS` robots and use a k-d tree above: O(n log n) time and O(n)
memory instead of an ``(n, n, 2)`` array.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formtrack._types import FloatArray

#: Neighbour searches compare every pair of robots (vectorised, ``(n, n)`` arrays) up to this
#: many robots, and use a k-d tree above. The one threshold of the package: the avoidance
#: term, :func:`min_distance` and the metrics' distance search all read it.
PAIRWISE_MAX_ROBOTS = 64

#: Default strength of the avoidance term (m^3/s); ``safety.avoidance_gain`` of a scenario.
AVOIDANCE_GAIN = 0.05


@dataclass(frozen=True)
class Avoidance:
    """Reactive collision avoidance: radius R (m, 0 = off) and gain (m^3/s)."""

    radius: float = 0.0
    gain: float = AVOIDANCE_GAIN


def avoidance(z: FloatArray, radius: float, gain: float) -> FloatArray:
    """Repulsive velocity ``(n, 2)`` pushing apart pairs of points closer than ``radius``.

    Robot i gets ``sum_j gain (1/d_ij - 1/R) / d_ij^3 (z_i - z_j)`` over the robots j with
    ``d_ij = ||z_i - z_j|| < R``.

    Parameters
    ----------
    z : (n, 2) positions (m)
    radius : safety radius R (m); 0 turns the term off
    gain : strength (m^3/s)
    """
    n = z.shape[0]
    if radius <= 0 or n < 2:
        return np.zeros_like(z)
    if n > PAIRWISE_MAX_ROBOTS:
        return _avoidance_pairs(z, radius, gain)
    out = np.zeros_like(z)
    diff = z[:, None, :] - z[None, :, :]
    d = np.sqrt(np.sum(diff * diff, axis=-1))
    np.fill_diagonal(d, np.inf)
    near = d < radius
    if not near.any():
        return out
    dd = np.where(near, d, 1.0)
    mag = np.where(near, gain * (1.0 / dd - 1.0 / radius) / dd**3, 0.0)
    return np.asarray(np.sum(mag[..., None] * diff, axis=1))


def _avoidance_pairs(z: FloatArray, radius: float, gain: float) -> FloatArray:
    """:func:`avoidance` over the pairs a k-d tree finds within ``radius``: O(n) memory.

    The same terms as the dense form, summed in another order (equal to rounding)."""
    from scipy.spatial import cKDTree

    pairs = cKDTree(z).query_pairs(radius, output_type="ndarray")
    out = np.zeros_like(z)
    if pairs.shape[0] == 0:
        return out
    i, j = pairs[:, 0], pairs[:, 1]
    diff = z[i] - z[j]
    d = np.sqrt(np.sum(diff * diff, axis=-1))
    near = d < radius  # query_pairs also keeps the pairs at exactly R
    i, j, diff, d = i[near], j[near], diff[near], d[near]
    push = (gain * (1.0 / d - 1.0 / radius) / d**3)[:, None] * diff
    n = z.shape[0]
    for axis in (0, 1):
        out[:, axis] = np.bincount(i, push[:, axis], n) - np.bincount(j, push[:, axis], n)
    return out


def min_distance(positions: FloatArray) -> float:
    """Smallest distance between two robots of ``positions (n, 2)``; inf for one robot."""
    n = positions.shape[0]
    if n < 2:
        return float("inf")
    if n <= PAIRWISE_MAX_ROBOTS:
        diff = positions[:, None, :] - positions[None, :, :]
        d = np.sqrt(np.sum(diff * diff, axis=-1))
        np.fill_diagonal(d, np.inf)
        return float(d.min())
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(positions).query(positions, k=2)
    return float(dist[:, 1].min())
