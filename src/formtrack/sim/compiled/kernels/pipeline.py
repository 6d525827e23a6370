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
def advance(
    X: Any, Y: Any, TH: Any, EX: Any, EY: Any, EM: Any, OFF: Any, M: Any, DM: Any, PAR: Any,
    FL: Any, SZ: Any, dt: float, E2P: Any, D2P: Any, SATP: Any, AMP: Any, RMS: Any, AMAX: Any,
    MIND: Any, RS: Any, RC: Any, RE: Any, RD: Any, HIST: Any, GH: Any, ACC: Any,
) -> None:  # fmt: skip
    """Advance every member over the window's ``W`` samples.

    Shapes: ``X, Y, TH, EX, EY (B, n)`` (``TH`` and ``EX, EY`` may be ``(1, 1)`` dummies when
    unused), ``EM (B P, 2)``, ``OFF (1 or B, 1 or n, 2)`` offsets c_i (m), ``M, DM (1 or B, W, 2)``
    the path and its velocity at the window's samples, ``PAR (B, 9)``, ``E2P, D2P, SATP
    (B P, W)`` per-unit sums of ||e_i||^2, ||delta_i||^2 and the saturation flag per sample,
    ``AMP, RMS (B, n)`` per-robot accumulators, ``AMAX (B P,)``, ``MIND (B,)``, records
    ``RS (R, B, n, d)``, ``RC, RE (R, B, n, 2)``, ``RD (R, B, n + 1, 2)``, ``HIST (B P, 2, T, 8)``,
    ``GH (B P, 2, T)`` the ghost rows of the fused tile, ``ACC (B, 8)`` the metric
    accumulators. Slots of ``FL``, ``SZ`` and ``PAR``: :mod:`formtrack.sim.compiled.slots`.

    The fused point-robot tile needs no pipeline: its chunks run side by side, each first
    recomputing its parent's history from a snapshot of the robots above it
    (:func:`formtrack.sim.compiled.kernels.point.ghost_history`), taken before every tile.
    """
    P = SZ[S_P]
    T = SZ[S_T]
    W = SZ[S_W]
    B = X.shape[0]
    U = B * P
    ntiles = (W + T - 1) // T
    fused = FL[F_FUSED] == 1
    side_by_side = fused and P > 1
    for stage in range(ntiles if side_by_side else ntiles + P - 1):
        if side_by_side:
            _snapshot_ghosts(X, Y, SZ, GH)
        for unit in prange(U):
            # One integer type for the unit index (the parallel loop's index may be unsigned),
            # so that the tiles compile once.
            u = int(np.int64(unit))
            tile = stage if side_by_side else stage - u % P
            if 0 <= tile < ntiles:
                if fused:
                    point_tile(
                        u, tile, X, Y, EM, OFF, M, DM, PAR, FL, SZ, dt, E2P, D2P, SATP, AMP,
                        RMS, AMAX, RS, RC, RE, RD, HIST, GH, ACC,
                    )  # fmt: skip
                else:
                    chain_tile(
                        u, tile, X, Y, TH, EX, EY, EM, OFF, M, DM, PAR, FL, SZ, dt, E2P, D2P,
                        SATP, AMP, RMS, AMAX, MIND, RS, RC, RE, RD, HIST, ACC,
                    )  # fmt: skip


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
