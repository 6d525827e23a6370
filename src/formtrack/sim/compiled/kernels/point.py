"""The fused tile of ideal point robots: one pass per block and sample.

For point robots with an ideal sensor and gamma1 or no feed-forward (the common large-fleet
case) the measured point is the state, the parent's desired point is ``z_(i+1) + c_i``, and
the whole sample of a robot is::

    e_i = z_i - (z_(i+1) + c_i);  ||e||^2 += ||e_i||^2;  z_i <- z_i + dt (-g e_i + ff)

so one loop over the block's robots does it all, in place: walking up the chain, robot i reads
its parent's state before the parent is updated. Only the running sum of ||e_i||^2 may be
reassociated (:func:`~formtrack.sim.compiled.kernels.scalar.add_reassoc`), so LLVM vectorises
the loop while every state keeps the reference's order of operations. On output rows that need each
robot's ||e_i||^2 (per-robot metrics, the steady-state amplitude) the pass also leaves them in
a scratch row; recorded rows and the last sample take a plain path with the same arithmetic.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from formtrack.sim.compiled.kernels.formulas import point_step, tracking_command
from formtrack.sim.compiled.kernels.scalar import (
    add_reassoc,
    block_max,
    block_sum,
    unit_span,
    wide_vectors,
)
from formtrack.sim.compiled.kernels.window import finish_unit, path_velocity
from formtrack.sim.compiled.slots import (
    F_APPROX,
    F_LAW,
    F_PER_ROBOT,
    F_REC,
    GAMMA1,
    H_PHX,
    H_PHY,
    H_UX,
    H_UY,
    H_ZMX,
    H_ZMY,
    H_ZTX,
    H_ZTY,
    N_HISTORY,
    P_K,
    P_KM,
    S_BS,
    S_K0,
    S_LATE,
    S_N,
    S_OE,
    S_P,
    S_ROW0,
    S_STEPS,
    S_T,
    S_W,
)  # fmt: skip


@njit(cache=True, inline="always")
def _fused_sample(
    xs: Any, ys: Any, offx: Any, offy: Any, per_link: bool, gk: float, ffx: float, ffy: float,
    gtop: float, ptx: float, pty: float, fx_top: float, fy_top: float, dt: float, ee: Any,
    keep: bool,
) -> float:  # fmt: skip
    """One sample of a block ``xs, ys`` (views of the block's robots, from index 0 so that LLVM
    sees non-negative indices): errors, their sum of squares (returned, and each robot's in
    ``ee`` when ``keep``), the step. Inlined into :func:`point_tile`: a call would cost more
    than a short chain's whole sample."""
    acc: float = 0.0
    m1 = xs.shape[0] - 1
    if per_link:
        for q in range(m1):
            xq = xs[q]
            yq = ys[q]
            ex = xq - (xs[q + 1] + offx[q])
            ey = yq - (ys[q + 1] + offy[q])
            e2 = ex * ex + ey * ey
            acc = add_reassoc(acc, e2)
            if keep:
                ee[q] = e2
            xs[q] = point_step(xq, tracking_command(gk, ex, ffx), dt)
            ys[q] = point_step(yq, tracking_command(gk, ey, ffy), dt)
    else:
        cx = offx[0]
        cy = offy[0]
        for q in range(m1):
            xq = xs[q]
            yq = ys[q]
            ex = xq - (xs[q + 1] + cx)
            ey = yq - (ys[q + 1] + cy)
            e2 = ex * ex + ey * ey
            acc = add_reassoc(acc, e2)
            if keep:
                ee[q] = e2
            xs[q] = point_step(xq, tracking_command(gk, ex, ffx), dt)
            ys[q] = point_step(yq, tracking_command(gk, ey, ffy), dt)
    ex = xs[m1] - ptx
    ey = ys[m1] - pty
    e2 = ex * ex + ey * ey
    acc += e2
    ee[m1] = e2
    xs[m1] = point_step(xs[m1], tracking_command(gtop, ex, fx_top), dt)
    ys[m1] = point_step(ys[m1], tracking_command(gtop, ey, fy_top), dt)
    return acc


@njit(cache=True)
def ghost_history(
    G0: Any, hi: int, n: int, s0: int, s1: int, pb: int, M: Any, VP: Any, offx: Any, offy: Any,
    per_link: bool, gk: float, gkm: float, gamma1: bool, dt: float,
) -> Any:  # fmt: skip
    """The history ``(s1 - s0, 8)`` of robot ``hi`` (the parent of a chunk's top robot) over
    the tile, recomputed from the positions ``G0 (2, G)`` of robots ``hi .. hi + G - 1`` at
    the tile's start.

    Robot i at sample k + 1 depends on robot i + 1 at sample k only, so the error of an
    unknown parent above the ghost rows reaches robot ``hi`` after ``G`` samples: with
    ``G >= s1 - s0`` (or the ghost rows reaching the leader) every value it returns is exact,
    the same arithmetic on the same numbers as the chunk that owns those robots. The extra
    work is ``G`` robots per sample of the tile.
    """
    G = G0.shape[1]
    gx = G0[0].copy()
    gy = G0[1].copy()
    lead = hi + G == n
    ox = offx[hi : hi + G] if per_link else offx[:1]
    oy = offy[hi : hi + G] if per_link else offy[:1]
    scratch = np.empty(G)
    out = np.zeros((s1 - s0, N_HISTORY))
    for s in range(s0, s1):
        j = s - s0
        out[j, H_ZMX] = gx[0]
        out[j, H_ZMY] = gy[0]
        out[j, H_ZTX] = gx[0]
        out[j, H_ZTY] = gy[0]
        ffx = VP[j, 0] if gamma1 else 0.0
        ffy = VP[j, 1] if gamma1 else 0.0
        if lead:
            _fused_sample(
                gx, gy, ox, oy, per_link, gk, ffx, ffy, gkm, M[pb, s, 0], M[pb, s, 1],
                VP[j, 0], VP[j, 1], dt, scratch, False,
            )  # fmt: skip
        else:
            # The top ghost row's parent is unknown: it just holds still (outside the cone).
            _fused_sample(
                gx, gy, ox, oy, per_link, gk, ffx, ffy, 0.0, 0.0, 0.0, 0.0, 0.0, dt, scratch,
                False,
            )  # fmt: skip
    return out


@njit(cache=True)
def point_tile(u: int, tile: int, A: Any, dt: float) -> None:
    """Advance unit ``u`` over tile ``tile``: ideal point robots, gamma1 or ``none``.

    ``A``: :class:`~formtrack.sim.compiled.slots.RobotLanes`. With ``P > 1`` the chunks run side
    by side (no pipeline): chunk ``c > 0`` first recomputes the history of its parent robot
    from ``GH[u]``, the positions of the ``G <= T`` robots above it at the tile's start (see
    :func:`ghost_history`).

    One function (about 150 lines), not split: its block and sample loops share a dozen
    running values (the tile's views, the history buffers, the amplitude), and its hot pass is
    already the inlined :func:`_fused_sample`.
    """
    wide_vectors()
    X, Y, EM, OFF, M, DM, PAR, FL, SZ = A.X, A.Y, A.EM, A.OFF, A.M, A.DM, A.PAR, A.FL, A.SZ
    E2P, D2P, SATP, AMP, RMS, AMAX = A.E2P, A.D2P, A.SATP, A.AMP, A.RMS, A.AMAX
    RS, RC, RE, RD, HIST, GH, ACC = A.RS, A.RC, A.RE, A.RD, A.HIST, A.GH, A.ACC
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
    gamma1 = FL[F_LAW] == GAMMA1
    approx = FL[F_APPROX] == 1
    record = FL[F_REC] == 1
    per_robot = FL[F_PER_ROBOT] == 1

    b, c, s0, s1, lo, hi = unit_span(u, P, tile, T, W, n)
    ns = s1 - s0
    if ns <= 0 or hi <= 0:
        return
    gk = PAR[b, P_K]
    gkm = PAR[b, P_KM]
    pb = b if M.shape[0] > 1 else 0
    ob = b if OFF.shape[0] > 1 else 0
    per_link = OFF.shape[1] > 1
    offx = OFF[ob, :, 0].copy()
    offy = OFF[ob, :, 1].copy()
    xb = X[b]
    yb = Y[b]
    VP, d2l = path_velocity(u, b, c, s0, s1, k0, dt, M, DM, EM, PAR, FL, SZ, RD)
    e2l = np.zeros(ns)
    satl = np.zeros(ns, dtype=np.int64)
    width = min(BS, hi - lo)
    ee = np.empty(width)
    box = np.empty(1)
    ux = np.empty(width)
    uy = np.empty(width)
    loc_a = np.empty((ns, N_HISTORY))
    loc_b = np.empty((ns, N_HISTORY))
    top = hi
    first = True
    ampmax = AMAX[u]
    ghost = P > 1 and c > 0
    if ghost:
        G = min(GH.shape[2], n - hi)
        loc_a = ghost_history(
            GH[u, :, :G], hi, n, s0, s1, pb, M, VP, offx, offy, per_link, gk, gkm, gamma1, dt
        )
    while top > lo:
        a = max(lo, top - BS)
        nb = top - a
        m1 = nb - 1
        leader = top == n
        itop = top - 1
        ctx = offx[itop] if per_link else offx[0]
        cty = offy[itop] if per_link else offy[0]
        gtop = gkm if leader else gk
        hin = loc_a if (ghost or not first) else HIST[u, tile % 2]
        hout = loc_b
        xs = xb[a:top]
        ys = yb[a:top]
        ox = offx[a:top] if per_link else offx[:1]
        oy = offy[a:top] if per_link else offy[:1]
        amp = AMP[b, a:top] if per_robot else AMP[0]
        rms = RMS[b, a:top] if per_robot else RMS[0]
        for s in range(s0, s1):
            j = s - s0
            k = k0 + s
            vpx = VP[j, 0]
            vpy = VP[j, 1]
            # gamma1 feeds every robot the path velocity, ``none`` only the leader.
            ffx = vpx if gamma1 else 0.0
            ffy = vpy if gamma1 else 0.0
            if leader:
                ptx = M[pb, s, 0]
                pty = M[pb, s, 1]
                fx_top = vpx
                fy_top = vpy
            else:
                ptx = hin[j, H_ZMX] + ctx
                pty = hin[j, H_ZMY] + cty
                fx_top = ffx
                fy_top = ffy
            # The bottom robot's sample for the block below (measured = true point).
            hout[j, H_ZMX] = xs[0]
            hout[j, H_ZMY] = ys[0]
            hout[j, H_ZTX] = xs[0]
            hout[j, H_ZTY] = ys[0]
            hout[j, H_PHX] = 0.0
            hout[j, H_PHY] = 0.0
            hout[j, H_UX] = 0.0  # commands are passed down for gamma2 only
            hout[j, H_UY] = 0.0
            row = k % oe == 0
            if k < steps and not (row and record):
                e2l[j] += _fused_sample(
                    xs, ys, ox, oy, per_link, gk, ffx, ffy, gtop, ptx, pty, fx_top, fy_top, dt,
                    ee, row and (per_robot or k >= k_late),
                )  # fmt: skip
            else:
                # Recorded rows, and the last sample (no step): plain passes.
                for q in range(nb):
                    i = a + q
                    if q < m1:
                        cx = ox[q] if per_link else ox[0]
                        cy = oy[q] if per_link else oy[0]
                        ex = xs[q] - (xs[q + 1] + cx)
                        ey = ys[q] - (ys[q + 1] + cy)
                        ux[q] = tracking_command(gk, ex, ffx)
                        uy[q] = tracking_command(gk, ey, ffy)
                    else:
                        ex = xs[q] - ptx
                        ey = ys[q] - pty
                        ux[q] = tracking_command(gtop, ex, fx_top)
                        uy[q] = tracking_command(gtop, ey, fy_top)
                    ee[q] = ex * ex + ey * ey
                    if record and row:
                        ri = k // oe - row0
                        RE[ri, b, i, 0] = ex
                        RE[ri, b, i, 1] = ey
                        RS[ri, b, i, 0] = xs[q]
                        RS[ri, b, i, 1] = ys[q]
                        RC[ri, b, i, 0] = ux[q]
                        RC[ri, b, i, 1] = uy[q]
                        if approx:
                            RD[ri, b, i, 0] = np.nan
                            RD[ri, b, i, 1] = np.nan
                e2l[j] += block_sum(ee, nb)
                if k < steps:
                    for q in range(nb):
                        xs[q] = point_step(xs[q], ux[q], dt)
                        ys[q] = point_step(ys[q], uy[q], dt)
            # Per-robot work on output rows, from each robot's ||e_i||^2 left in ee.
            if row and k >= k_late:
                ampmax = max(ampmax, math.sqrt(block_max(ee, nb, box)))
            if row and per_robot:
                tk = k * dt
                tn = (k + oe) * dt if k + oe <= steps else tk
                tp = (k - oe) * dt if k >= oe else tk
                wrow = 0.5 * ((tn - tk) + (tk - tp))
                for q in range(nb):
                    if k >= k_late:
                        amp[q] = max(amp[q], math.sqrt(ee[q]))
                    rms[q] += wrow * ee[q]
        loc_a, loc_b = loc_b, loc_a
        first = False
        top = a
    AMAX[u] = ampmax
    finish_unit(u, b, P, s0, k0, steps, oe, dt, e2l, d2l, satl, E2P, D2P, SATP, ACC)
