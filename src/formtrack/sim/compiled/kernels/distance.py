"""The smallest distance between two robots of a fleet, exactly, in O(n)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _cell_hash(cx: int, cy: int, mask: int) -> int:
    return ((cx * 73856093) ^ (cy * 19349663)) & mask


@njit(cache=True, inline="always")
def _cell(v: float, vmin: float, h: float) -> int:
    return int(np.int64((v - vmin) / h))


@njit(cache=True)
def min_distance_member(x: Any, y: Any) -> float:
    """Exact smallest distance between two of the points ``(x[i], y[i])``, in O(n).

    The smallest distance between chain neighbours bounds the answer from above; with that as
    the cell size of a hashed grid, the closest pair lies in the same or adjacent cells, so each
    point only looks at 9 buckets. Hash collisions add candidates, never lose one. Extra memory:
    two int32 arrays of about n entries.
    """
    n = x.shape[0]
    if n < 2:
        return np.inf
    best2 = np.inf
    for i in range(n - 1):
        dx = x[i] - x[i + 1]
        dy = y[i] - y[i + 1]
        best2 = min(best2, dx * dx + dy * dy)
    if best2 == 0.0 or n == 2:
        return math.sqrt(best2)
    xmin = x.min()
    ymin = y.min()
    extent = max(x.max() - xmin, y.max() - ymin)
    h = max(math.sqrt(best2), extent * 2.0**-40)
    size = 1
    while size < n:
        size *= 2
    mask = size - 1
    # Counting sort by bucket; afterwards bucket k holds order[start[k + 1]:start[k + 2]].
    start = np.zeros(size + 2, dtype=np.int32)
    for i in range(n):
        start[_cell_hash(_cell(x[i], xmin, h), _cell(y[i], ymin, h), mask) + 2] += 1
    for k in range(size):
        start[k + 2] += start[k + 1]
    order = np.empty(n, dtype=np.int32)
    for i in range(n):
        k = _cell_hash(_cell(x[i], xmin, h), _cell(y[i], ymin, h), mask) + 1
        order[start[k]] = i
        start[k] += 1
    for i in range(n):
        cx = _cell(x[i], xmin, h)
        cy = _cell(y[i], ymin, h)
        local = np.inf
        for ddx in range(-1, 2):
            for ddy in range(-1, 2):
                k = _cell_hash(cx + ddx, cy + ddy, mask)
                for t in range(start[k], start[k + 1]):
                    jj = order[t]
                    if jj > i:
                        dx = x[i] - x[jj]
                        dy = y[i] - y[jj]
                        local = min(local, dx * dx + dy * dy)
        best2 = min(best2, local)
    return math.sqrt(best2)


@njit(cache=True, parallel=True)
def min_distance_batch(X: Any, Y: Any, MIND: Any) -> None:
    """``MIND[b] = min(MIND[b], smallest distance of member b)`` for positions ``(B, n)``."""
    for b in prange(X.shape[0]):
        MIND[b] = min(MIND[b], min_distance_member(X[b], Y[b]))
