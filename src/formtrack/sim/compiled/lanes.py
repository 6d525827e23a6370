"""How :func:`formtrack.sim.compiled.engine.simulate_batch` lays its work out on the kernels.

Two drivers, one per layout of the vector lanes (:mod:`formtrack.sim.compiled.kernels`):

* :func:`run_robot_lanes`, robots in the lanes: long chains, split into chunks that run in a
  pipeline when the batch alone cannot use the threads, and the only layout that records;
* :func:`run_member_lanes`, batch members in the lanes: many short chains, states stored
  transposed.

Both cut the run into windows of samples (bounded work buffers; the path is evaluated once per
window), call the kernels, and return the same :class:`Outcome`; its ``engine_seconds`` is the
time of the window loop, after the arrays are laid out.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from formtrack._types import FloatArray
from formtrack.paths import Path
from formtrack.sim.compiled.slots import (
    F_APPROX,
    F_FUSED,
    F_LAW,
    GAMMA2,
    N_ACC,
    N_HISTORY,
    N_SIZES,
    S_BS,
    S_DIST,
    S_K0,
    S_LATE,
    S_N,
    S_OE,
    S_P,
    S_STEPS,
    S_T,
    S_W,
    RobotLanes,
)
from formtrack.sim.compiled.tuning import Tuning


@dataclass(frozen=True, eq=False)
class Packed:
    """The packed inputs of a run (see :mod:`formtrack.sim.compiled.slots` for FL and PAR)."""

    x0: FloatArray  # (B, n, d) initial states
    OFF: FloatArray  # (1 or B, 1 or n, 2) offsets, the leader's row zero
    PAR: FloatArray  # (B, 9)
    FL: Any  # (12,) int64 flags
    paths: list[Path]
    dt: float
    steps: int
    oe: int
    late: int
    dist_every: int
    pairs: int
    block: int  # robots per cache block (robot lanes), or members per unit (member lanes)
    tuning: Tuning  # tiles, pipeline fill, ghost tiles, the bound of the work buffers


@dataclass(frozen=True, eq=False)
class Outcome:
    """What a driver leaves: final states ``X, Y, TH (B, n)`` (TH None for points), the
    accumulators ``ACC (B, 8)``, ``AMP, RMS (B, n)`` or None, the steady-state amplitude and
    the smallest distance per member, records (or None), and engine facts."""

    X: FloatArray
    Y: FloatArray
    TH: FloatArray | None
    ACC: FloatArray
    AMP: FloatArray | None
    RMS: FloatArray | None
    amax: FloatArray
    mind: FloatArray
    records: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None
    facts: dict[str, Any]


class _PathWindows:
    """The path and its velocity at a window's samples, once per distinct path object."""

    def __init__(self, paths: list[Path]) -> None:
        distinct: dict[int, int] = {}
        self.paths = paths
        self.index = np.array([distinct.setdefault(id(p), len(distinct)) for p in paths])
        self.rows = 1 if len(distinct) == 1 else len(paths)

    def __call__(self, k0: int, wk: int, dt: float) -> tuple[FloatArray, FloatArray]:
        t = np.arange(k0, k0 + wk) * dt
        M = np.empty((self.rows, wk, 2))
        DM = np.empty((self.rows, wk, 2))
        if self.rows == 1:
            M[0], DM[0], _ = self.paths[0].jet(t)
            return M, DM
        done: dict[int, int] = {}
        for b, p in enumerate(self.paths):
            src = done.setdefault(int(self.index[b]), b)
            if src != b:
                M[b], DM[b] = M[src], DM[src]
            else:
                M[b], DM[b], _ = p.jet(t)
        return M, DM


def _sizes(n: int, steps: int, oe: int, late: int, dist_every: int) -> Any:
    SZ = np.zeros(N_SIZES, dtype=np.int64)
    SZ[S_N], SZ[S_STEPS], SZ[S_OE], SZ[S_LATE], SZ[S_DIST] = n, steps, oe, late, dist_every
    return SZ


def run_robot_lanes(
    kern: Any,
    pk: Packed,
    P: int,
    record: bool,
    per_robot: bool,
    progress: Callable[[float], None] | None,
) -> Outcome:
    """Robots in the lanes; ``P`` chunks per member (a pipeline when ``P > 1``)."""
    x0 = pk.x0
    B, n, d = x0.shape
    unicycle = d == 3
    approx = pk.FL[F_APPROX] == 1
    g2approx = approx and pk.FL[F_LAW] == GAMMA2
    X = np.ascontiguousarray(x0[..., 0])
    Y = np.ascontiguousarray(x0[..., 1])
    TH = np.ascontiguousarray(x0[..., 2]) if unicycle else np.zeros((1, 1))
    EX = np.zeros((B, n)) if g2approx else np.zeros((1, 1))
    EY = np.zeros((B, n)) if g2approx else np.zeros((1, 1))
    U = B * P
    EM = np.zeros((U, 2))
    AMP = np.zeros((B, n)) if per_robot else np.zeros((1, 1))
    RMS = np.zeros((B, n)) if per_robot else np.zeros((1, 1))
    AMAX = np.zeros(U)
    MIND = np.full(B, np.inf)
    ACC = np.zeros((B, N_ACC))
    rows_total = pk.steps // pk.oe + 1
    if record:
        RS = np.full((rows_total, B, n, d), np.nan)
        RC = np.full((rows_total, B, n, 2), np.nan)
        RE = np.full((rows_total, B, n, 2), np.nan)
        RD = np.full((rows_total, B, n + 1, 2), np.nan) if approx else np.zeros((1, 1, 1, 1))
    else:
        RS = RC = RE = RD = np.zeros((1, 1, 1, 1))

    windows = _PathWindows(pk.paths)
    per_sample = 4 * windows.rows + (3 * U if P > 1 else 0)  # path rows, chunk sums
    W = max(1, min(pk.steps + 1, pk.tuning.window_bytes // (8 * per_sample)))
    de = pk.dist_every
    if de > 0 and not pk.pairs:
        W = min(W, de)
    csize = -(-n // P)
    if P == 1:
        T = W
    elif pk.FL[F_FUSED]:
        # Chunks side by side, each recomputing up to T robots above it for T samples: long
        # tiles (little memory traffic), short next to a chunk (little extra work).
        T = max(1, min(W, pk.tuning.ghost_tile, max(4, csize // 32)))
    else:
        # Pipeline tiles: short enough that filling and draining the pipeline costs little.
        T = max(4, min(pk.tuning.tile, -(-W // (pk.tuning.pipeline_fill * P))))
    HIST = np.zeros((U, 2, T, N_HISTORY))
    GH = np.zeros((U, 2, T) if P > 1 and pk.FL[F_FUSED] else (1, 2, 1))
    SZ = _sizes(n, pk.steps, pk.oe, pk.late, de)
    SZ[S_P], SZ[S_T] = P, T
    SZ[S_BS] = pk.block
    dt = float(pk.dt)
    start = time.perf_counter()
    k0 = 0
    while k0 <= pk.steps:
        wk = min(W, pk.steps + 1 - k0)
        if de > 0 and not pk.pairs and k0 % de == 0:
            kern.min_distance_batch(X, Y, MIND)
        M, DM = windows(k0, wk, dt)
        SZ[S_K0], SZ[S_W] = k0, wk
        wb = wk if P > 1 else 1
        E2P = np.zeros((U, wb))
        D2P = np.zeros((U, wb))
        SATP = np.zeros((U, wb), dtype=np.int64)
        arrays = RobotLanes(
            X=X, Y=Y, TH=TH, EX=EX, EY=EY, EM=EM, OFF=pk.OFF, M=M, DM=DM, PAR=pk.PAR, FL=pk.FL,
            SZ=SZ, E2P=E2P, D2P=D2P, SATP=SATP, AMP=AMP, RMS=RMS, AMAX=AMAX, MIND=MIND, RS=RS,
            RC=RC, RE=RE, RD=RD, HIST=HIST, GH=GH, ACC=ACC,
        )  # fmt: skip
        kern.advance(arrays, dt)
        if P > 1:
            kern.combine(E2P, D2P, SATP, P, k0, pk.steps, pk.oe, dt, ACC)
        k0 += wk
        if progress is not None:
            progress(min(k0, pk.steps) * dt)
    if de > 0 and not pk.pairs and pk.steps % de != 0:
        kern.min_distance_batch(X, Y, MIND)
    elapsed = time.perf_counter() - start
    return Outcome(
        X=X,
        Y=Y,
        TH=TH if unicycle else None,
        ACC=ACC,
        AMP=AMP if per_robot else None,
        RMS=RMS if per_robot else None,
        amax=AMAX.reshape(B, P).max(axis=1),
        mind=MIND,
        records=(RS, RC, RE, RD) if record else None,
        facts={
            "lanes": "robots",
            "chunks_per_member": P,
            "block": int(SZ[S_BS]),
            "tile": T,
            "window": W,
            "fused_point_tile": bool(pk.FL[F_FUSED]),
            "engine_seconds": elapsed,
        },
    )


def run_member_lanes(
    kern: Any, pk: Packed, per_robot: bool, progress: Callable[[float], None] | None
) -> Outcome:
    """Members in the lanes, ``pk.block`` members per work unit; no records."""
    x0 = pk.x0
    B, n, d = x0.shape
    unicycle = d == 3
    g2approx = pk.FL[F_APPROX] == 1 and pk.FL[F_LAW] == GAMMA2
    X = np.ascontiguousarray(x0[..., 0].T)
    Y = np.ascontiguousarray(x0[..., 1].T)
    TH = np.ascontiguousarray(x0[..., 2].T) if unicycle else np.zeros((1, 1))
    EX = np.zeros((n, B)) if g2approx else np.zeros((1, 1))
    EY = np.zeros((n, B)) if g2approx else np.zeros((1, 1))
    EM = np.zeros((2, B))
    OFF = pk.OFF
    OX = np.ascontiguousarray(np.broadcast_to(OFF[..., 0].T, (n, B)))
    OY = np.ascontiguousarray(np.broadcast_to(OFF[..., 1].T, (n, B)))
    AMP = np.zeros((n, B)) if per_robot else np.zeros((1, 1))
    RMS = np.zeros((n, B)) if per_robot else np.zeros((1, 1))
    AMAX = np.zeros(B)
    D2MIN = np.full(B, np.inf)
    ACC = np.zeros((N_ACC, B))
    PAR = np.ascontiguousarray(pk.PAR.T)
    windows = _PathWindows(pk.paths)
    W = max(1, min(pk.steps + 1, pk.tuning.window_bytes // (8 * 4 * windows.rows)))
    SZ = _sizes(n, pk.steps, pk.oe, pk.late, pk.dist_every)
    L = pk.block
    SZ[S_BS] = L
    dt = float(pk.dt)
    start = time.perf_counter()
    k0 = 0
    while k0 <= pk.steps:
        wk = min(W, pk.steps + 1 - k0)
        M, DM = windows(k0, wk, dt)
        SZ[S_K0], SZ[S_W] = k0, wk
        kern.advance_members(
            X, Y, TH, EX, EY, EM, OX, OY, M, DM, PAR, pk.FL, SZ, dt, AMP, RMS, AMAX, D2MIN, ACC
        )
        k0 += wk
        if progress is not None:
            progress(min(k0, pk.steps) * dt)
    elapsed = time.perf_counter() - start
    return Outcome(
        X=X.T,
        Y=Y.T,
        TH=TH.T if unicycle else None,
        ACC=np.ascontiguousarray(ACC.T),
        AMP=AMP.T if per_robot else None,
        RMS=RMS.T if per_robot else None,
        amax=AMAX,
        mind=np.sqrt(D2MIN),
        records=None,
        facts={
            "lanes": "members",
            "chunks_per_member": 1,
            "block": L,
            "tile": W,
            "window": W,
            "engine_seconds": elapsed,
        },
    )
