"""The leader-rooted tree seen from the leader: depths, ancestors and its top levels.

Everything here is vectorised by pointer jumping, ``O(n log n)``: a chain of 10^6 robots takes
milliseconds. (:attr:`formtrack.formation.Formation.levels` walks one level per step, which is
``O(n^2)`` on a chain, so the analysis does not use it.)
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import numpy.typing as npt

from formtrack._types import IntArray
from formtrack.formation import Formation


def _up(formation: Formation) -> IntArray:
    """Each robot's parent row, the leader pointing at itself."""
    p = formation.parents
    out: IntArray = np.where(p < 0, np.arange(p.size), p).astype(np.int64)
    return out


@lru_cache(maxsize=8)
def depths(formation: Formation) -> IntArray:
    """``(n,)`` number of links from each robot up to the leader (0 for the leader); cached,
    read-only."""
    up = _up(formation)
    depth = (formation.parents >= 0).astype(np.int64)
    # invariant: depth[i] is the number of links from i up to up[i]
    while np.any(up != up[up]):
        depth = depth + depth[up]
        up = up[up]
    depth.setflags(write=False)
    return depth


def level_order(formation: Formation) -> IntArray:
    """Rows sorted by depth, ascending rows within a depth (``concatenate(levels)``)."""
    out: IntArray = np.argsort(depths(formation), kind="stable").astype(np.int64)
    return out


def ancestors(formation: Formation, steps: npt.ArrayLike) -> IntArray:
    """``(n,)`` the robot ``steps[i]`` links above robot ``i`` (binary lifting).

    Parameters
    ----------
    steps : (n,) int array, ``0 <= steps[i] <= depth[i]`` (larger values stop at the leader)
    """
    k = np.broadcast_to(np.asarray(steps, dtype=np.int64), formation.parents.shape).copy()
    if np.any(k < 0):
        raise ValueError("steps must be >= 0")
    out = np.arange(formation.n, dtype=np.int64)
    jump = _up(formation)
    while np.any(k):
        odd = (k & 1).astype(bool)
        out[odd] = jump[out[odd]]
        k >>= 1
        jump = jump[jump]
    return out


def top(formation: Formation, depth: int) -> tuple[Formation, IntArray]:
    """The robots within ``depth`` links of the leader, as a formation of their own.

    Their error dynamics are a block of the full ones: in the triangular order of
    :class:`~formtrack.analysis.errors.ErrorDynamics` no state depends on deeper robots, except
    that a robot at the cut has no followers here (gamma2 then estimates no velocity for it).

    Returns
    -------
    sub : the formation of those robots (same offsets, rows in increasing order)
    rows : (m,) int array; row ``j`` of ``sub`` is row ``rows[j]`` of ``formation``
    """
    rows = np.flatnonzero(depths(formation) <= depth).astype(np.int64)
    index = np.full(formation.n, -1, dtype=np.int64)
    index[rows] = np.arange(rows.size)
    p = formation.parents[rows]
    parents = np.where(p >= 0, index[np.maximum(p, 0)], -1)
    return Formation(parents, formation.offsets[rows]), rows
