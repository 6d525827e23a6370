"""Compiled (numba) kernels of the batched sampled-data engine.

This is the one module that re-expresses the arithmetic of :func:`formtrack.laws.control`,
:func:`formtrack.estimators.filter_step`, the robot models of :mod:`formtrack.models` and the
quantising sensor of :mod:`formtrack.sensing` as scalar loops; ``tests/test_compiled_engine.py``
proves it equal to the reference engine, to rounding, for every law. Nothing else in formtrack
imports numba, and only :mod:`formtrack.sim.compiled` imports this module.

Layout. States are structure-of-arrays, ``X, Y, TH`` each ``(B, n)`` (batch, robots), robots
in the paper's order (row ``n - 1`` is the leader R_n, row ``i`` follows row ``i + 1``).

Work units and temporal blocking. Robot ``i`` at sample ``k + 1`` needs only its own state and
its parent's state at sample ``k`` (and, for gamma2 with exact velocities, its parent's
command at sample ``k``, a recurrence down the chain). So a *block* of robots can be advanced
over a *tile* of ``T`` samples while it sits in cache, if the block above it (towards the
leader) has been advanced over the same tile first and left the history of its bottom robot
(measured point, true point, velocity estimate, command: 8 numbers per sample). A *unit* is a
chunk of one batch member's chain (``P`` chunks per member, chunk 0 holds the leader); it
walks its blocks from the top down. Units run in parallel in a pipeline: at stage ``j`` chunk
``c`` advances tile ``j - c``, reading the history chunk ``c - 1`` wrote at stage ``j - 1``.
With ``P = 1`` (small fleets, big batches) a unit is a whole member and the batch runs in
parallel. The arithmetic per robot and sample is exactly the reference engine's; only the
order of the metric sums differs.

Per sample k of a block (three passes over the block, in cache):

A. measure: true controlled point, measured point (quantised sensor), sin/cos of the true and
   measured heading; gamma2-approximate filters phi_i, eta_i (eq. (14), backward Euler);
B. law: ``u_i = -g (zm_i - zm_parent - c_i) + feed-forward`` (eqs. (4), (5), (17), (18)); the
   gamma2-exact recurrence ``u_i = u_parent + a_i`` runs in order from the top of the block;
C. metrics of the true errors, records, actuators (eq. (31) without its 1/2, wheel limit,
   wheel quantisation) and the exact step (a line, or an arc for unicycles).
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numba import njit, prange

#: Law codes of the kernels.
GAMMA1, GAMMA2, NONE = 0, 1, 2

# Flag slots of the integer flag vector FL.
F_MODEL, F_LAW, F_APPROX, F_INIT, F_SAT, F_WQ, F_SQ, F_ACT, F_REC, F_PAIRS, F_PER_ROBOT = range(11)
# Size slots of the integer size vector SZ.
S_N, S_P, S_T, S_BS, S_K0, S_W, S_STEPS, S_OE, S_LATE, S_ROW0 = range(10)
# Parameter columns of PAR (B, 9).
P_K, P_KM, P_TAU, P_L, P_R, P_AXLE, P_LIM, P_SQ, P_WQ = range(9)
# History fields (per sample of a block's bottom robot).
H_ZMX, H_ZMY, H_ZTX, H_ZTY, H_PHX, H_PHY, H_UX, H_UY = range(8)
# Scratch rows of a block (one value per robot of the block).
(R_ZMX, R_ZMY, R_ZTX, R_ZTY, R_CT, R_ST, R_CM, R_SM, R_PHX, R_PHY, R_PZX, R_PZY, R_PTX, R_PTY,
 R_FFX, R_FFY, R_UX, R_UY, R_EE, R_V, R_W, R_DLX, R_DLY) = range(23)  # fmt: skip
N_SCRATCH = 23


def _cache_is_writable() -> bool:
    here = Path(__file__).resolve().parent / "__pycache__"
    target = here if here.exists() else here.parent
    return os.access(target, os.W_OK)


# A read-only install (site-packages owned by another user, a container layer) cannot hold
# numba's cache beside the module; numba would then try the user-wide cache. Point it at a
# temporary folder when neither is writable, so `cache=True` never turns into an import error.
if not os.environ.get("NUMBA_CACHE_DIR") and not _cache_is_writable():
    _fallback = Path(tempfile.gettempdir()) / "formtrack-numba-cache"
    _fallback.mkdir(parents=True, exist_ok=True)
    setattr(numba.config, "CACHE_DIR", str(_fallback))  # noqa: B010 (numba.config is untyped)

# Cephes' minimax polynomials for sin and cos on [-pi/4, pi/4] and the three-part pi/4 of its
# Cody-Waite reduction: within 2 ulp of libm for |x| < 1e8, and written without calls or
# branches so LLVM vectorises it (the libm calls do not vectorise and cost 4-8x more here).
_S = (
    1.58962301576546568060e-10,
    -2.50507477628578072866e-8,
    2.75573136213857245213e-6,
    -1.98412698295895385996e-4,
    8.33333333332211858878e-3,
    -1.66666666666666307295e-1,
)
_C = (
    -1.13585365213876817300e-11,
    2.08757008419747316778e-9,
    -2.75573141792967388112e-7,
    2.48015872888517045348e-5,
    -1.38888888888730564116e-3,
    4.16666666666665929218e-2,
)
_DP1, _DP2, _DP3 = 7.85398125648498535156e-1, 3.77489470793079817668e-8, 2.69515142907905952645e-15
_FOPI = 1.27323954473516268615  # 4 / pi
S0, S1, S2, S3, S4, S5 = _S
C0, C1, C2, C3, C4, C5 = _C


@njit(cache=True, inline="always")
def sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)`` to within 2 ulp for |x| < 1e8 (Cephes), vectorisable."""
    ax = abs(x)
    y = np.floor(ax * _FOPI)
    q = np.int64(y)
    odd = q & 1
    q += odd
    y += odd
    z = ((ax - y * _DP1) - y * _DP2) - y * _DP3
    zz = z * z
    ps = z + z * zz * (((((S0 * zz + S1) * zz + S2) * zz + S3) * zz + S4) * zz + S5)
    pc = 1.0 - 0.5 * zz + zz * zz * (((((C0 * zz + C1) * zz + C2) * zz + C3) * zz + C4) * zz + C5)
    j = q & 7
    swap = (j & 2) != 0
    s = pc if swap else ps
    c = ps if swap else pc
    if (j & 4) != 0:
        s = -s
    if ((j + 2) & 4) != 0:
        c = -c
    if x < 0:
        s = -s
    return s, c


@njit(cache=True, inline="always")
def _quantize(x: float, step: float) -> float:
    # formtrack.sensing.quantize: np.round(x / step) * step (round half to even)
    return float(np.rint(x / step) * step)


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


@njit(cache=True, fastmath={"reassoc", "nsz"})
def _sum(a: Any, nb: int) -> float:
    # Metric sums only: reassociation lets LLVM vectorise the reduction.
    acc = 0.0
    for q in range(nb):
        acc += a[q]
    return acc


@njit(cache=True, fastmath={"reassoc", "nsz"})
def _max(a: Any, nb: int) -> float:
    acc = 0.0
    for q in range(nb):
        acc = max(acc, a[q])
    return acc


@njit(cache=True)
def _unit_tile(
    u: int,
    tile: int,
    X: Any,
    Y: Any,
    TH: Any,
    EX: Any,
    EY: Any,
    EM: Any,
    OFF: Any,
    M: Any,
    DM: Any,
    PAR: Any,
    FL: Any,
    SZ: Any,
    dt: float,
    E2P: Any,
    D2P: Any,
    SATP: Any,
    AMP: Any,
    RMS: Any,
    AMAX: Any,
    MIND: Any,
    RS: Any,
    RC: Any,
    RE: Any,
    RD: Any,
    HIST: Any,
    ACC: Any,
) -> None:
    """Advance unit ``u`` (member ``u // P``, chunk ``u % P``) over tile ``tile``."""
    n = SZ[S_N]
    P = SZ[S_P]
    T = SZ[S_T]
    BS = SZ[S_BS]
    k0 = SZ[S_K0]
    W = SZ[S_W]
    steps = SZ[S_STEPS]
    oe = SZ[S_OE]
    k_late = SZ[S_LATE]
    row0 = SZ[S_ROW0]
    unicycle = FL[F_MODEL] == 1
    law = FL[F_LAW]
    approx = FL[F_APPROX] == 1
    init_meas = FL[F_INIT] == 1
    sat_on = FL[F_SAT] == 1
    wq_on = FL[F_WQ] == 1
    sq_on = FL[F_SQ] == 1
    actuated = FL[F_ACT] == 1
    record = FL[F_REC] == 1
    pairs = FL[F_PAIRS]  # 1: every pair at every sample, 2: the hashed grid at every sample
    per_robot = FL[F_PER_ROBOT] == 1
    g2exact = law == GAMMA2 and not approx
    g2approx = law == GAMMA2 and approx

    b = u // P
    c = u % P
    s0 = tile * T
    s1 = min(W, s0 + T)
    ns = s1 - s0
    if ns <= 0:
        return
    csize = (n + P - 1) // P
    hi = n - c * csize
    lo = max(0, hi - csize)
    if hi <= 0:
        return

    gk = PAR[b, P_K]
    gkm = PAR[b, P_KM]
    tau = PAR[b, P_TAU]
    el_ = PAR[b, P_L]
    r = PAR[b, P_R]
    axle = PAR[b, P_AXLE]
    lim = PAR[b, P_LIM]
    sq = PAR[b, P_SQ]
    wq = PAR[b, P_WQ]
    pb = b if M.shape[0] > 1 else 0
    ob = b if OFF.shape[0] > 1 else 0
    per_link = OFF.shape[1] > 1
    offx = OFF[ob, :, 0].copy()
    offy = OFF[ob, :, 1].copy()
    cx0 = offx[0]
    cy0 = offy[0]
    xb = X[b]
    yb = Y[b]
    thb = TH[b] if unicycle else TH[0]
    exb = EX[b] if g2approx else EX[0]
    eyb = EY[b] if g2approx else EY[0]

    # The path's velocity as the law uses it (dm/dt, or phi_m from the unit's own copy of the
    # path filter: every unit of a member runs the same filter on the same samples).
    VP = np.empty((ns, 2))
    e2l = np.zeros(ns)
    d2l = np.zeros(ns)
    satl = np.zeros(ns, dtype=np.int64)
    for s in range(s0, s1):
        k = k0 + s
        if approx:
            el = dt if k == 0 else k * dt - (k - 1) * dt
            mx = M[pb, s, 0]
            my = M[pb, s, 1]
            if k == 0 and init_meas:
                EM[u, 0] = mx
                EM[u, 1] = my
            px = (mx - EM[u, 0]) / (tau + el)
            py = (my - EM[u, 1]) / (tau + el)
            EM[u, 0] = EM[u, 0] + el * px
            EM[u, 1] = EM[u, 1] + el * py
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

    scr = np.empty((N_SCRATCH, min(BS, hi - lo)))
    ztx, zty, ct, st = scr[R_ZTX], scr[R_ZTY], scr[R_CT], scr[R_ST]
    zmx = scr[R_ZMX] if sq_on else ztx
    zmy = scr[R_ZMY] if sq_on else zty
    cm = scr[R_CM] if sq_on else ct
    sm = scr[R_SM] if sq_on else st
    phx, phy, pzx, pzy = scr[R_PHX], scr[R_PHY], scr[R_PZX], scr[R_PZY]
    # With an ideal sensor the measured and true points coincide: one set of parents.
    ptx = scr[R_PTX] if sq_on else pzx
    pty = scr[R_PTY] if sq_on else pzy
    ux, uy, ee, sv, sw = scr[R_UX], scr[R_UY], scr[R_EE], scr[R_V], scr[R_W]
    dlx, dly = scr[R_DLX], scr[R_DLY]
    loc_a = np.empty((ns, 8))
    loc_b = np.empty((ns, 8))
    top = hi
    first = True
    ampmax = AMAX[u]
    while top > lo:
        a = max(lo, top - BS)
        nb = top - a
        m1 = nb - 1  # robots whose parent is in the block; q = m1 is the block's top robot
        leader = top == n
        itop = top - 1
        ctx = cx0 if not per_link else offx[itop]
        cty = cy0 if not per_link else offy[itop]
        gtop = gkm if leader else gk
        hin = HIST[u, tile % 2] if first else loc_a
        hout = HIST[u + 1, tile % 2] if (a == lo and c < P - 1) else loc_b
        q0 = 1 if a == 0 else 0  # robot 0 (R_1) has no follower: no velocity estimate
        for s in range(s0, s1):
            j = s - s0
            k = k0 + s
            el = dt if k == 0 else k * dt - (k - 1) * dt
            mx = M[pb, s, 0]
            my = M[pb, s, 1]
            vpx = VP[j, 0]
            vpy = VP[j, 1]
            row = k % oe == 0
            # ---- A: measure
            if unicycle:
                for q in range(nb):
                    sn, cs = sincos(thb[a + q])
                    ct[q] = cs
                    st[q] = sn
                    ztx[q] = xb[a + q] + el_ * cs
                    zty[q] = yb[a + q] + el_ * sn
                if sq_on:
                    for q in range(nb):
                        rx = _quantize(xb[a + q], sq)
                        ry = _quantize(yb[a + q], sq)
                        fx = _quantize(ztx[q], sq) - rx
                        fy = _quantize(zty[q], sq) - ry
                        h = math.sqrt(fx * fx + fy * fy)
                        cm[q] = fx / h
                        sm[q] = fy / h
                        zmx[q] = rx + el_ * cm[q]
                        zmy[q] = ry + el_ * sm[q]
            else:
                for q in range(nb):
                    ztx[q] = xb[a + q]
                    zty[q] = yb[a + q]
                if sq_on:
                    for q in range(nb):
                        zmx[q] = _quantize(ztx[q], sq)
                        zmy[q] = _quantize(zty[q], sq)
            if g2approx:
                if k == 0 and init_meas:
                    for q in range(q0, nb):
                        exb[a + q] = zmx[q]
                        eyb[a + q] = zmy[q]
                for q in range(q0, nb):
                    phx[q] = (zmx[q] - exb[a + q]) / (tau + el)
                    phy[q] = (zmy[q] - eyb[a + q]) / (tau + el)
                    exb[a + q] = exb[a + q] + el * phx[q]
                    eyb[a + q] = eyb[a + q] + el * phy[q]
                if q0 == 1:
                    phx[0] = np.nan
                    phy[0] = np.nan
            # ---- parents: desired points z_parent + c (measured and true), feed-forward
            if per_link:
                for q in range(m1):
                    pzx[q] = zmx[q + 1] + offx[a + q]
                    pzy[q] = zmy[q + 1] + offy[a + q]
            else:
                for q in range(m1):
                    pzx[q] = zmx[q + 1] + cx0
                    pzy[q] = zmy[q + 1] + cy0
            if sq_on:
                if per_link:
                    for q in range(m1):
                        ptx[q] = ztx[q + 1] + offx[a + q]
                        pty[q] = zty[q + 1] + offy[a + q]
                else:
                    for q in range(m1):
                        ptx[q] = ztx[q + 1] + cx0
                        pty[q] = zty[q + 1] + cy0
            if leader:
                pzx[m1] = mx
                pzy[m1] = my
                ptx[m1] = mx
                pty[m1] = my
            else:
                pzx[m1] = hin[j, H_ZMX] + ctx
                pzy[m1] = hin[j, H_ZMY] + cty
                if sq_on:
                    ptx[m1] = hin[j, H_ZTX] + ctx
                    pty[m1] = hin[j, H_ZTY] + cty
            # ---- B: the law, u = -g (zm - zm_parent - c) + feed-forward
            if law == GAMMA1:
                for q in range(m1):
                    ux[q] = -gk * (zmx[q] - pzx[q]) + vpx
                    uy[q] = -gk * (zmy[q] - pzy[q]) + vpy
                ux[m1] = -gtop * (zmx[m1] - pzx[m1]) + vpx
                uy[m1] = -gtop * (zmy[m1] - pzy[m1]) + vpy
            elif g2approx:
                for q in range(m1):
                    ux[q] = -gk * (zmx[q] - pzx[q]) + phx[q + 1]
                    uy[q] = -gk * (zmy[q] - pzy[q]) + phy[q + 1]
                ffx_top = vpx if leader else hin[j, H_PHX]
                ffy_top = vpy if leader else hin[j, H_PHY]
                ux[m1] = -gtop * (zmx[m1] - pzx[m1]) + ffx_top
                uy[m1] = -gtop * (zmy[m1] - pzy[m1]) + ffy_top
            else:
                for q in range(m1):
                    ux[q] = -gk * (zmx[q] - pzx[q])
                    uy[q] = -gk * (zmy[q] - pzy[q])
                ux[m1] = -gtop * (zmx[m1] - pzx[m1])
                uy[m1] = -gtop * (zmy[m1] - pzy[m1])
                if leader:
                    ux[m1] = ux[m1] + vpx
                    uy[m1] = uy[m1] + vpy
                if g2exact:
                    # u_i = u_parent + a_i, in order from the top (the leader's u is its a).
                    if not leader:
                        ux[m1] = hin[j, H_UX] + ux[m1]
                        uy[m1] = hin[j, H_UY] + uy[m1]
                    for q in range(m1 - 1, -1, -1):
                        ux[q] = ux[q + 1] + ux[q]
                        uy[q] = uy[q + 1] + uy[q]
            # The bottom robot's sample for the block below.
            hout[j, H_ZMX] = zmx[0]
            hout[j, H_ZMY] = zmy[0]
            hout[j, H_ZTX] = ztx[0]
            hout[j, H_ZTY] = zty[0]
            hout[j, H_PHX] = phx[0] if g2approx else 0.0
            hout[j, H_PHY] = phy[0] if g2approx else 0.0
            hout[j, H_UX] = ux[0]
            hout[j, H_UY] = uy[0]
            # ---- C: true errors and their metrics
            for q in range(nb):
                etx = ztx[q] - ptx[q]
                ety = zty[q] - pty[q]
                ee[q] = etx * etx + ety * ety
            e2l[j] += _sum(ee, nb)
            if row and k >= k_late:
                ampmax = max(ampmax, math.sqrt(_max(ee, nb)))
            if g2approx:
                for q in range(q0, m1):
                    dlx[q] = phx[q] - phx[q + 1]
                    dly[q] = phy[q] - phy[q + 1]
                if itop >= 1:
                    dlx[m1] = phx[m1] - (VP[j, 0] if leader else hin[j, H_PHX])
                    dly[m1] = phy[m1] - (VP[j, 1] if leader else hin[j, H_PHY])
                if q0 == 1:
                    dlx[0] = 0.0
                    dly[0] = 0.0
                d2 = 0.0
                for q in range(nb):
                    d2 += dlx[q] * dlx[q] + dly[q] * dly[q]
                d2l[j] += d2
                if q0 == 1:
                    dlx[0] = np.nan
                    dly[0] = np.nan
            if row and (per_robot or record):
                ri = k // oe - row0
                tk = k * dt
                tn = (k + oe) * dt if k + oe <= steps else tk
                tp = (k - oe) * dt if k >= oe else tk
                wrow = 0.5 * ((tn - tk) + (tk - tp))
                for q in range(nb):
                    i = a + q
                    if per_robot:
                        if k >= k_late:
                            AMP[b, i] = max(AMP[b, i], math.sqrt(ee[q]))
                        RMS[b, i] += wrow * ee[q]
                    if record:
                        RE[ri, b, i, 0] = ztx[q] - ptx[q]
                        RE[ri, b, i, 1] = zty[q] - pty[q]
                        RS[ri, b, i, 0] = xb[i]
                        RS[ri, b, i, 1] = yb[i]
                        if unicycle:
                            RS[ri, b, i, 2] = thb[i]
                        if g2approx:
                            RD[ri, b, i, 0] = dlx[q]
                            RD[ri, b, i, 1] = dly[q]
                        elif approx:
                            RD[ri, b, i, 0] = np.nan
                            RD[ri, b, i, 1] = np.nan
            if pairs == 2:
                MIND[b] = min(MIND[b], min_distance_member(xb, yb))
            elif pairs == 1:
                best = MIND[b]
                for q in range(nb):
                    for q2 in range(q + 1, nb):
                        dx = xb[a + q] - xb[a + q2]
                        dy = yb[a + q] - yb[a + q2]
                        best = min(best, math.sqrt(dx * dx + dy * dy))
                MIND[b] = best
            # ---- D: actuators and the exact step over the hold period
            if unicycle:
                for q in range(nb):
                    sv[q] = cm[q] * ux[q] + sm[q] * uy[q]
                    sw[q] = (-sm[q] * ux[q] + cm[q] * uy[q]) / el_
                if actuated:
                    saturated = 0
                    for q in range(nb):
                        wr = sv[q] / r + axle / (2 * r) * sw[q]
                        wl = sv[q] / r - axle / (2 * r) * sw[q]
                        if sat_on:
                            peak = max(abs(wr), abs(wl))
                            if peak > lim:
                                scale = lim / peak
                                wr = wr * scale
                                wl = wl * scale
                                saturated = 1
                        if wq_on:
                            wr = np.rint(wr * r / wq) * wq / r
                            wl = np.rint(wl * r / wq) * wq / r
                        sv[q] = 0.5 * r * (wr + wl)
                        sw[q] = r * (wr - wl) / axle
                    if saturated:
                        satl[j] = 1
                if record and row:
                    ri = k // oe - row0
                    for q in range(nb):
                        RC[ri, b, a + q, 0] = sv[q]
                        RC[ri, b, a + q, 1] = sw[q]
                if k < steps:
                    for q in range(nb):
                        # models.arc_step: chord v dt sinc(w dt / 2) along theta + w dt / 2
                        half = 0.5 * sw[q] * dt
                        sh, ch = sincos(half)
                        chord = sv[q] * dt * (sh / half if half != 0.0 else 1.0)
                        xb[a + q] = xb[a + q] + chord * (ct[q] * ch - st[q] * sh)
                        yb[a + q] = yb[a + q] + chord * (st[q] * ch + ct[q] * sh)
                        thb[a + q] = thb[a + q] + 2 * half
            else:
                if record and row:
                    ri = k // oe - row0
                    for q in range(nb):
                        RC[ri, b, a + q, 0] = ux[q]
                        RC[ri, b, a + q, 1] = uy[q]
                if k < steps:
                    for q in range(nb):
                        xb[a + q] = xb[a + q] + dt * ux[q]
                        yb[a + q] = yb[a + q] + dt * uy[q]
        loc_a, loc_b = loc_b, loc_a
        first = False
        top = a
    AMAX[u] = ampmax
    if P == 1:
        _fold(e2l, d2l, satl, k0 + s0, steps, oe, dt, ACC, b)
    else:
        for j in range(ns):
            E2P[u, s0 + j] = e2l[j]
            D2P[u, s0 + j] = d2l[j]
            SATP[u, s0 + j] = satl[j]


@njit(cache=True, parallel=True)
def advance(
    X: Any,
    Y: Any,
    TH: Any,
    EX: Any,
    EY: Any,
    EM: Any,
    OFF: Any,
    M: Any,
    DM: Any,
    PAR: Any,
    FL: Any,
    SZ: Any,
    dt: float,
    E2P: Any,
    D2P: Any,
    SATP: Any,
    AMP: Any,
    RMS: Any,
    AMAX: Any,
    MIND: Any,
    RS: Any,
    RC: Any,
    RE: Any,
    RD: Any,
    HIST: Any,
    ACC: Any,
) -> None:
    """Advance every member over the window's ``W`` samples (see the module docstring).

    Shapes: ``X, Y, TH, EX, EY (B, n)`` (``TH`` and ``EX, EY`` may be ``(1, 1)`` dummies when
    unused), ``EM (B P, 2)``, ``OFF (1 or B, 1 or n, 2)`` offsets c_i (m), ``M, DM (1 or B, W, 2)``
    the path and its velocity at the window's samples, ``PAR (B, 9)``, ``E2P, D2P, SATP
    (B P, W)`` per-unit sums of ||e_i||^2, ||delta_i||^2 and the saturation flag per sample,
    ``AMP, RMS (B, n)`` per-robot accumulators, ``AMAX (B P,)``, ``MIND (B,)``, records
    ``RS (R, B, n, d)``, ``RC, RE (R, B, n, 2)``, ``RD (R, B, n + 1, 2)``, ``HIST (B P, 2, T, 8)``.
    """
    P = SZ[S_P]
    T = SZ[S_T]
    W = SZ[S_W]
    B = X.shape[0]
    U = B * P
    ntiles = (W + T - 1) // T
    for stage in range(ntiles + P - 1):
        for u in prange(U):
            tile = stage - u % P
            if 0 <= tile < ntiles:
                _unit_tile(
                    u, tile, X, Y, TH, EX, EY, EM, OFF, M, DM, PAR, FL, SZ, dt,
                    E2P, D2P, SATP, AMP, RMS, AMAX, MIND, RS, RC, RE, RD, HIST, ACC,
                )  # fmt: skip


@njit(cache=True)
def _fold(
    e2: Any, d2: Any, sat: Any, k0: int, steps: int, oe: int, dt: float, ACC: Any, b: int
) -> None:
    """Fold per-sample sums of ||e_i||^2, ||delta_i||^2 and saturation flags of the samples
    ``k0, k0 + 1, ...`` into member ``b``'s metrics ``ACC[b]`` (see :func:`combine`)."""
    for j in range(e2.shape[0]):
        k = k0 + j
        e = math.sqrt(e2[j])
        d = math.sqrt(d2[j])
        if k > 0:
            # np.trapezoid(y, t): (t_k - t_(k-1)) (y_(k-1) + y_k) / 2 with t_k = k dt
            h = k * dt - (k - 1) * dt
            ACC[b, 0] += h * (ACC[b, 1] + e) / 2.0
            ACC[b, 2] += h * (ACC[b, 3] + d) / 2.0
        ACC[b, 1] = e
        ACC[b, 3] = d
        if k % oe == 0:
            ACC[b, 4] = max(ACC[b, 4], e)
        if k == steps:
            ACC[b, 5] = e
            ACC[b, 7] = d
        ACC[b, 6] += sat[j]


@njit(cache=True, parallel=True)
def combine(
    E2P: Any, D2P: Any, SATP: Any, P: int, k0: int, steps: int, oe: int, dt: float, ACC: Any
) -> None:
    """Fold a window's per-unit sums (chains split into ``P > 1`` chunks) into ``ACC (B, 9)``.

    Columns of ``ACC``: integral of ||e|| (trapezoid over every sample), last ||e||, integral of
    ||delta||, last ||delta||, max ||e|| over output rows, ||e|| at the last sample, saturated
    samples, ||delta|| at the last sample, unused.
    """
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
        _fold(e2, d2, sat, k0, steps, oe, dt, ACC, b)


@njit(cache=True, parallel=True)
def min_distance_batch(X: Any, Y: Any, MIND: Any) -> None:
    """``MIND[b] = min(MIND[b], smallest distance of member b)`` for positions ``(B, n)``."""
    for b in prange(X.shape[0]):
        MIND[b] = min(MIND[b], min_distance_member(X[b], Y[b]))


@njit(cache=True)
def sincos_array(x: Any, s: Any, c: Any) -> None:
    """``s, c = sin(x), cos(x)`` element-wise with :func:`sincos` (for tests)."""
    for i in range(x.shape[0]):
        s[i], c[i] = sincos(x[i])
