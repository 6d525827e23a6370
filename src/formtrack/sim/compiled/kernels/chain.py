"""The general tile: one block of a chain's robots over a tile of samples, every option.

Robots are the vector lanes (see :mod:`formtrack.sim.compiled.kernels`). Per sample k of a block, in
cache, a few passes over the block's robots:

A. measure: true controlled point, measured point (quantised sensor), sin/cos of the true and
   measured heading; gamma2-approximate filters phi_i, eta_i (eq. (14), backward Euler);
B. law: ``u_i = -g (zm_i - zm_parent - c_i) + feed-forward`` (eqs. (4), (5), (17), (18)); the
   gamma2-exact recurrence ``u_i = u_parent + a_i`` runs in order from the top of the block;
C. metrics of the true errors, records, in-kernel distance checks;
D. actuators (eq. (31) without its 1/2, wheel limit, wheel quantisation) and the exact step
   (a line, or an arc for unicycles).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from formtrack.sim.compiled.kernels.distance import min_distance_member
from formtrack.sim.compiled.kernels.formulas import (
    filter_update,
    linearizing_pair,
    point_step,
    tracking_command,
    tracking_feedback,
)
from formtrack.sim.compiled.kernels.scalar import (
    actuate,
    arc_step,
    block_max,
    block_sum,
    measure_pose,
    quantize,
    sincos,
    unit_span,
    wide_vectors,
)
from formtrack.sim.compiled.kernels.window import finish_unit, path_velocity
from formtrack.sim.compiled.slots import (
    F_ACT,
    F_APPROX,
    F_INIT,
    F_LAW,
    F_MODEL,
    F_PAIRS,
    F_PER_ROBOT,
    F_REC,
    F_SAT,
    F_SQ,
    F_WQ,
    GAMMA1,
    GAMMA2,
    H_PHX,
    H_PHY,
    H_UX,
    H_UY,
    H_ZMX,
    H_ZMY,
    H_ZTX,
    H_ZTY,
    N_HISTORY,
    P_AXLE,
    P_K,
    P_KM,
    P_L,
    P_LIM,
    P_R,
    P_SQ,
    P_TAU,
    P_WQ,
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

# Scratch rows of a block (one value per robot of the block).
(R_ZMX, R_ZMY, R_ZTX, R_ZTY, R_CT, R_ST, R_CM, R_SM, R_PHX, R_PHY, R_PZX, R_PZY, R_PTX, R_PTY,
 R_UX, R_UY, R_EE, R_V, R_W, R_DLX, R_DLY) = range(21)  # fmt: skip
N_SCRATCH = 21


@njit(cache=True, inline="always")
def _keep_row(
    A: Any, b: int, a: int, nb: int, k: int, ri: int, dt: float, steps: int, oe: int,
    k_late: int, per_robot: bool, record: bool, unicycle: bool, approx: bool, g2approx: bool,
    ee: Any, ztx: Any, zty: Any, ptx: Any, pty: Any, xs: Any, ys: Any, ths: Any, dlx: Any,
    dly: Any,
) -> None:  # fmt: skip
    """C''. On an output row: per-robot amplitude and RMS weight, and the records ``ri``."""
    AMP, RMS, RE, RS, RD = A.AMP, A.RMS, A.RE, A.RS, A.RD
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
            RS[ri, b, i, 0] = xs[q]
            RS[ri, b, i, 1] = ys[q]
            if unicycle:
                RS[ri, b, i, 2] = ths[q]
            if g2approx:
                RD[ri, b, i, 0] = dlx[q]
                RD[ri, b, i, 1] = dly[q]
            elif approx:
                RD[ri, b, i, 0] = np.nan
                RD[ri, b, i, 1] = np.nan


@njit(cache=True, inline="always")
def _pair_distance(nb: int, xs: Any, ys: Any, best: float) -> float:
    """The smallest distance between two of the block's robots, or ``best`` (m)."""
    for q in range(nb):
        for q2 in range(q + 1, nb):
            dx = xs[q] - xs[q2]
            dy = ys[q] - ys[q2]
            best = min(best, math.sqrt(dx * dx + dy * dy))
    return best


@njit(cache=True)
def chain_tile(u: int, tile: int, A: Any, dt: float) -> None:
    """Advance unit ``u`` (member ``u // P``, chunk ``u % P``) over tile ``tile``.

    ``A``: :class:`~formtrack.sim.compiled.slots.RobotLanes`. The phases A-D of the module's
    docstring run per block and sample; the formulas are :mod:`.formulas`' (the numpy modules'
    own rules, inlined), the cold phases (output rows, pair distances) are inlined helpers.
    """
    # One function (about 250 lines) on purpose: the hot phases A-D of the sample loop, split
    # into inlined helpers (tried: measure, filters, parents, law, actuate-and-step), took the
    # block's ~20 scratch rows as arguments, and each call then counted references to every
    # view once per sample, about 10% slower on 10^4 robots (gamma2). The loop stays in place.
    wide_vectors()
    X, Y, TH, EX, EY, EM, OFF, M, DM = A.X, A.Y, A.TH, A.EX, A.EY, A.EM, A.OFF, A.M, A.DM
    PAR, FL, SZ, E2P, D2P, SATP = A.PAR, A.FL, A.SZ, A.E2P, A.D2P, A.SATP
    AMAX, MIND, RC, RD, HIST, ACC = A.AMAX, A.MIND, A.RC, A.RD, A.HIST, A.ACC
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

    b, c, s0, s1, lo, hi = unit_span(u, P, tile, T, W, n)
    ns = s1 - s0
    if ns <= 0 or hi <= 0:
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
    VP, d2l = path_velocity(u, b, c, s0, s1, k0, dt, M, DM, EM, PAR, FL, SZ, RD)
    e2l = np.zeros(ns)
    satl = np.zeros(ns, dtype=np.int64)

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
    box = np.empty(1)
    loc_a = np.empty((ns, N_HISTORY))
    loc_b = np.empty((ns, N_HISTORY))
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
        # Views of the block from index 0: LLVM then knows the indices are not negative
        # (numba wraps negative indices), and vectorises the loops.
        xs = xb[a:top]
        ys = yb[a:top]
        ths = thb[a:top] if unicycle else thb
        exs = exb[a:top] if g2approx else exb
        eys = eyb[a:top] if g2approx else eyb
        ox = offx[a:top] if per_link else offx
        oy = offy[a:top] if per_link else offy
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
                    sn, cs = sincos(ths[q])
                    ct[q] = cs
                    st[q] = sn
                    ztx[q] = xs[q] + el_ * cs
                    zty[q] = ys[q] + el_ * sn
                if sq_on:
                    for q in range(nb):
                        zmx[q], zmy[q], cm[q], sm[q] = measure_pose(
                            xs[q], ys[q], ztx[q], zty[q], el_, sq
                        )
            else:
                for q in range(nb):
                    ztx[q] = xs[q]
                    zty[q] = ys[q]
                if sq_on:
                    for q in range(nb):
                        zmx[q] = quantize(ztx[q], sq)
                        zmy[q] = quantize(zty[q], sq)
            if g2approx:
                if k == 0 and init_meas:
                    for q in range(q0, nb):
                        exs[q] = zmx[q]
                        eys[q] = zmy[q]
                for q in range(q0, nb):
                    exs[q], phx[q] = filter_update(exs[q], zmx[q], el, tau)
                    eys[q], phy[q] = filter_update(eys[q], zmy[q], el, tau)
                if q0 == 1:
                    phx[0] = np.nan
                    phy[0] = np.nan
            # ---- parents: desired points z_parent + c (measured and true), feed-forward
            if per_link:
                for q in range(m1):
                    pzx[q] = zmx[q + 1] + ox[q]
                    pzy[q] = zmy[q + 1] + oy[q]
            else:
                for q in range(m1):
                    pzx[q] = zmx[q + 1] + cx0
                    pzy[q] = zmy[q + 1] + cy0
            if sq_on:
                if per_link:
                    for q in range(m1):
                        ptx[q] = ztx[q + 1] + ox[q]
                        pty[q] = zty[q + 1] + oy[q]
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
                    ux[q] = tracking_command(gk, zmx[q] - pzx[q], vpx)
                    uy[q] = tracking_command(gk, zmy[q] - pzy[q], vpy)
                ux[m1] = tracking_command(gtop, zmx[m1] - pzx[m1], vpx)
                uy[m1] = tracking_command(gtop, zmy[m1] - pzy[m1], vpy)
            elif g2approx:
                for q in range(m1):
                    ux[q] = tracking_command(gk, zmx[q] - pzx[q], phx[q + 1])
                    uy[q] = tracking_command(gk, zmy[q] - pzy[q], phy[q + 1])
                ffx_top = vpx if leader else hin[j, H_PHX]
                ffy_top = vpy if leader else hin[j, H_PHY]
                ux[m1] = tracking_command(gtop, zmx[m1] - pzx[m1], ffx_top)
                uy[m1] = tracking_command(gtop, zmy[m1] - pzy[m1], ffy_top)
            else:
                for q in range(m1):
                    ux[q] = tracking_feedback(gk, zmx[q] - pzx[q])
                    uy[q] = tracking_feedback(gk, zmy[q] - pzy[q])
                ux[m1] = tracking_feedback(gtop, zmx[m1] - pzx[m1])
                uy[m1] = tracking_feedback(gtop, zmy[m1] - pzy[m1])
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
            e2l[j] += block_sum(ee, nb)
            if row and k >= k_late:
                ampmax = max(ampmax, math.sqrt(block_max(ee, nb, box)))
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
                _keep_row(
                    A, b, a, nb, k, k // oe - row0, dt, steps, oe, k_late, per_robot, record,
                    unicycle, approx, g2approx, ee, ztx, zty, ptx, pty, xs, ys, ths, dlx, dly,
                )  # fmt: skip
            if pairs == 2:
                MIND[b] = min(MIND[b], min_distance_member(xb, yb))
            elif pairs == 1:
                MIND[b] = _pair_distance(nb, xs, ys, MIND[b])
            # ---- D: actuators and the exact step over the hold period
            if unicycle:
                for q in range(nb):
                    sv[q], sw[q] = linearizing_pair(cm[q], sm[q], ux[q], uy[q], el_)
                if actuated:
                    saturated = 0
                    for q in range(nb):
                        sv[q], sw[q], sat = actuate(sv[q], sw[q], r, axle, lim, wq, sat_on, wq_on)
                        saturated |= sat
                    if saturated:
                        satl[j] = 1
                if record and row:
                    ri = k // oe - row0
                    for q in range(nb):
                        RC[ri, b, a + q, 0] = sv[q]
                        RC[ri, b, a + q, 1] = sw[q]
                if k < steps:
                    for q in range(nb):
                        xs[q], ys[q], ths[q] = arc_step(
                            xs[q], ys[q], ths[q], ct[q], st[q], sv[q], sw[q], dt
                        )
            else:
                if record and row:
                    ri = k // oe - row0
                    for q in range(nb):
                        RC[ri, b, a + q, 0] = ux[q]
                        RC[ri, b, a + q, 1] = uy[q]
                if k < steps:
                    for q in range(nb):
                        xs[q] = point_step(xs[q], ux[q], dt)
                        ys[q] = point_step(ys[q], uy[q], dt)
        loc_a, loc_b = loc_b, loc_a
        first = False
        top = a
    AMAX[u] = ampmax
    finish_unit(u, b, P, s0, k0, steps, oe, dt, e2l, d2l, satl, E2P, D2P, SATP, ACC)
