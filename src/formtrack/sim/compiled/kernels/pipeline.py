"""The schedule of the robot-lane kernels: work units, tiles and the chain pipeline.

A *unit* is a chunk of one batch member's chain (``P`` chunks per member, chunk 0 holds the
leader). Units run in parallel in a pipeline: at stage ``j`` chunk ``c`` advances tile
``j - c`` (see :mod:`formtrack.sim.compiled.kernels`), reading the history chunk ``c - 1`` wrote at
stage ``j - 1``. With ``P = 1`` (small fleets, big batches) a unit is a whole member and the
batch runs in parallel.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit, prange

from formtrack.sim.compiled.kernels.chain import chain_tile
from formtrack.sim.compiled.kernels.point import point_tile
from formtrack.sim.compiled.slots import F_FUSED, S_N, S_P, S_T, S_W


@njit(cache=True, parallel=True)
def advance(A: Any, dt: float) -> None:
    """Advance every member over the window's ``W`` samples (``dt``: the sampling period, s).

    ``A`` is a :class:`~formtrack.sim.compiled.slots.RobotLanes`: every array, with its shape
    and unit, and the slots of ``FL``, ``SZ`` and ``PAR``.

    The fused point-robot tile needs no pipeline: its chunks run side by side, each first
    recomputing its parent's history from a snapshot of the robots above it
    (:func:`formtrack.sim.compiled.kernels.point.ghost_history`), taken before every tile.
    """
    SZ = A.SZ
    P = SZ[S_P]
    T = SZ[S_T]
    W = SZ[S_W]
    B = A.X.shape[0]
    U = B * P
    ntiles = (W + T - 1) // T
    fused = A.FL[F_FUSED] == 1
    side_by_side = fused and P > 1
    for stage in range(ntiles if side_by_side else ntiles + P - 1):
        if side_by_side:
            _snapshot_ghosts(A.X, A.Y, SZ, A.GH)
        for unit in prange(U):
            # One integer type for the unit index (the parallel loop's index may be unsigned),
            # so that the tiles compile once.
            u = int(np.int64(unit))
            tile = stage if side_by_side else stage - u % P
            if 0 <= tile < ntiles:
                if fused:
                    point_tile(u, tile, A, dt)
                else:
                    chain_tile(u, tile, A, dt)


@njit(cache=True, parallel=True)
def _snapshot_ghosts(X: Any, Y: Any, SZ: Any, GH: Any) -> None:
    """``GH[u] =`` the positions of the (at most ``T``) robots above chunk ``u % P > 0``."""
    n = SZ[S_N]
    P = SZ[S_P]
    csize = (n + P - 1) // P
    for unit in prange(GH.shape[0]):
        u = int(np.int64(unit))
        b = u // P
        c = u % P
        hi = n - c * csize
        if c == 0 or hi <= 0:
            continue
        G = min(GH.shape[2], n - hi)
        for q in range(G):
            GH[u, 0, q] = X[b, hi + q]
            GH[u, 1, q] = Y[b, hi + q]
