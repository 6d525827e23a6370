"""What a work unit does around its tile: the path filter, and folding sums into metrics.

Every unit of a member runs its own copy of the path's velocity filter over the tile's samples
(the same filter on the same samples, so the copies agree), and leaves per-sample sums of
||e_i||^2, ||delta_i||^2 and a saturation flag. With one unit per member they are folded into
the member's metrics at once (:func:`fold`); a chain split into chunks adds its chunks' sums
first (:func:`combine`). The metrics are the reference's: the trapezoid over every sample of
``sqrt(sum_i ||e_i||^2)`` (:mod:`formtrack.metrics`); only the order of the sums differs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, prange

from formtrack.sim.compiled.kernels.formulas import filter_update
from formtrack.sim.compiled.slots import (
    A_DFINAL,
    A_DINT,
    A_DLAST,
    A_EFINAL,
    A_EINT,
    A_ELAST,
    A_EMAX,
    A_SAT,
    F_APPROX,
    F_INIT,
    F_REC,
    P_TAU,
    S_N,
    S_OE,
    S_ROW0,
)


@njit(cache=True)
def path_velocity(
    u: int, b: int, c: int, s0: int, s1: int, k0: int, dt: float, M: Any, DM: Any, EM: Any,
    PAR: Any, FL: Any, SZ: Any, RD: Any,
) -> tuple[Any, Any]:  # fmt: skip
    """The path velocity the law uses at the samples ``s0 .. s1 - 1`` of the window.

    dm/dt (exact velocities), or phi_m of the path filter (eq. (14), backward Euler) whose
    state ``EM[u]`` the unit carries. Returns ``VP (s1 - s0, 2)`` and the per-sample
    ||delta||^2 of the leader's estimate (chunk 0 only; it also records the leader's delta on
    output rows).
    """
    approx = FL[F_APPROX] == 1
    init_meas = FL[F_INIT] == 1
    record = FL[F_REC] == 1
    n = SZ[S_N]
    oe = SZ[S_OE]
    row0 = SZ[S_ROW0]
    tau = PAR[b, P_TAU]
    pb = b if M.shape[0] > 1 else 0
    ns = s1 - s0
    VP = np.empty((ns, 2))
    d2l = np.zeros(ns)
    for s in range(s0, s1):
        k = k0 + s
        if approx:
            el = dt if k == 0 else k * dt - (k - 1) * dt
            mx = M[pb, s, 0]
            my = M[pb, s, 1]
            if k == 0 and init_meas:
                EM[u, 0] = mx
                EM[u, 1] = my
            EM[u, 0], px = filter_update(EM[u, 0], mx, el, tau)
            EM[u, 1], py = filter_update(EM[u, 1], my, el, tau)
            VP[s - s0, 0] = px
            VP[s - s0, 1] = py
            if c == 0:
                dx = px - DM[pb, s, 0]
                dy = py - DM[pb, s, 1]
                d2l[s - s0] += dx * dx + dy * dy
                if record and k % oe == 0:
                    RD[k // oe - row0, b, n, 0] = dx
                    RD[k // oe - row0, b, n, 1] = dy
        else:
            VP[s - s0, 0] = DM[pb, s, 0]
            VP[s - s0, 1] = DM[pb, s, 1]
    return VP, d2l


@njit(cache=True)
def fold(
    e2: Any, d2: Any, sat: Any, k0: int, steps: int, oe: int, dt: float, ACC: Any, b: int
) -> None:
    """Fold per-sample sums of ||e_i||^2, ||delta_i||^2 and saturation flags of the samples
    ``k0, k0 + 1, ...`` into member ``b``'s metrics ``ACC[b]`` (columns: ``A_*`` of
    :mod:`formtrack.sim.compiled.slots`)."""
    for j in range(e2.shape[0]):
        k = k0 + j
        e = math.sqrt(e2[j])
        d = math.sqrt(d2[j])
        if k > 0:
            # np.trapezoid(y, t): (t_k - t_(k-1)) (y_(k-1) + y_k) / 2 with t_k = k dt
            h = k * dt - (k - 1) * dt
            ACC[b, A_EINT] += h * (ACC[b, A_ELAST] + e) / 2.0
            ACC[b, A_DINT] += h * (ACC[b, A_DLAST] + d) / 2.0
        ACC[b, A_ELAST] = e
        ACC[b, A_DLAST] = d
        if k % oe == 0:
            ACC[b, A_EMAX] = max(ACC[b, A_EMAX], e)
        if k == steps:
            ACC[b, A_EFINAL] = e
            ACC[b, A_DFINAL] = d
        ACC[b, A_SAT] += sat[j]


@njit(cache=True)
def finish_unit(
    u: int, b: int, P: int, s0: int, k0: int, steps: int, oe: int, dt: float, e2l: Any,
    d2l: Any, satl: Any, E2P: Any, D2P: Any, SATP: Any, ACC: Any,
) -> None:  # fmt: skip
    """Fold a unit's per-sample sums at once (``P == 1``) or leave them for :func:`combine`."""
    if P == 1:
        fold(e2l, d2l, satl, k0 + s0, steps, oe, dt, ACC, b)
    else:
        for j in range(e2l.shape[0]):
            E2P[u, s0 + j] = e2l[j]
            D2P[u, s0 + j] = d2l[j]
            SATP[u, s0 + j] = satl[j]


@njit(cache=True, parallel=True)
def combine(
    E2P: Any, D2P: Any, SATP: Any, P: int, k0: int, steps: int, oe: int, dt: float, ACC: Any
) -> None:
    """Fold a window's per-unit sums (chains split into ``P > 1`` chunks) into ``ACC (B, 8)``."""
    B = ACC.shape[0]
    W = E2P.shape[1]
    for b in prange(B):
        e2 = np.zeros(W)
        d2 = np.zeros(W)
        sat = np.zeros(W, dtype=np.int64)
        for c in range(P):
            for s in range(W):
                e2[s] += E2P[b * P + c, s]
                d2[s] += D2P[b * P + c, s]
                sat[s] = max(sat[s], SATP[b * P + c, s])
        fold(e2, d2, sat, k0, steps, oe, dt, ACC, b)
