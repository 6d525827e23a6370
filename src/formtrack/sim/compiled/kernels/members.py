"""The member-lane kernel: many short chains at once, batch members in the vector lanes.

A batch of the paper's scenario has 3 robots and 10^4 members. The robot-lane kernels
(:mod:`~formtrack.sim.compiled.kernels.chain`) would run a dozen loops over 3 robots per member and
sample, each too short to vectorise; here every loop runs over a block of members instead
(``L`` of them, :data:`~formtrack.sim.compiled.slots.S_BS`), the robots are the outer loop, and
the arithmetic per robot is the same as the other kernels' (and the reference's), to rounding.
So states and per-member arrays are stored transposed, members last: ``X (n, B)``.

Per sample of a block of members: the path filter; A. measure every robot; B. the law and the
true errors from the leader down (the parent's measured point and, for gamma2, its estimate or
command are those of the row above); the distance check pair by pair; the metrics; C.
actuators and the exact step. Records are not kept here (the engine uses the robot-lane kernel
when asked to record).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, prange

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
    measure_pose,
    quantize,
    sincos,
    wide_vectors,
)
from formtrack.sim.compiled.slots import (
    A_DFINAL,
    A_DINT,
    A_DLAST,
    A_EFINAL,
    A_EINT,
    A_ELAST,
    A_EMAX,
    A_SAT,
    F_ACT,
    F_APPROX,
    F_INIT,
    F_LAW,
    F_MODEL,
    F_PER_ROBOT,
    F_SAT,
    F_SQ,
    F_WQ,
    GAMMA1,
    GAMMA2,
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
    S_DIST,
    S_K0,
    S_LATE,
    S_N,
    S_OE,
    S_STEPS,
    S_W,
)  # fmt: skip


@njit(cache=True, parallel=True)
def advance_members(
    X: Any, Y: Any, TH: Any, EX: Any, EY: Any, EM: Any, OX: Any, OY: Any, M: Any, DM: Any,
    PAR: Any, FL: Any, SZ: Any, dt: float, AMP: Any, RMS: Any, AMAX: Any, D2MIN: Any, ACC: Any,
) -> None:  # fmt: skip
    """Advance every member over the window's ``W`` samples, ``L`` members per work unit.

    Shapes (members last): ``X, Y, TH, EX, EY (n, B)`` (``TH``, ``EX, EY`` may be ``(1, 1)``
    dummies when unused), ``EM (2, B)`` path-filter states, ``OX, OY (n, B)`` the offsets c_i
    of each robot's link (m; row ``n - 1``, the leader's, unused), ``M, DM (1 or B, W, 2)``
    the path and its velocity at the window's samples, ``PAR (9, B)``, ``AMP, RMS (n, B)`` or
    ``(1, 1)``, ``AMAX (B,)``, ``D2MIN (B,)`` smallest squared distance between two robots,
    ``ACC (9, B)`` the metric accumulators (rows ``A_*`` of
    :mod:`formtrack.sim.compiled.slots`).
    """
    B = X.shape[1]
    L = SZ[S_BS]
    for blk in prange((B + L - 1) // L):
        _member_block(
            blk * L, min(B, blk * L + L), X, Y, TH, EX, EY, EM, OX, OY, M, DM, PAR, FL, SZ, dt,
            AMP, RMS, AMAX, D2MIN, ACC,
        )  # fmt: skip


@njit(cache=True)
def _member_block(
    b0: int, b1: int, X: Any, Y: Any, TH: Any, EX: Any, EY: Any, EM: Any, OX: Any, OY: Any,
    M: Any, DM: Any, PAR: Any, FL: Any, SZ: Any, dt: float, AMP: Any, RMS: Any, AMAX: Any,
    D2MIN: Any, ACC: Any,
) -> None:  # fmt: skip
    """Members ``b0 .. b1 - 1`` over the window (see :func:`advance_members`)."""
    # One function (about 260 lines) on purpose, as the general tile (kernels.chain): the
    # sample loop's phases share some 25 per-lane rows, which inlined helpers would take as
    # arguments and reference-count once per sample; its formulas are kernels.formulas'.
    wide_vectors()
    n = SZ[S_N]
    k0 = SZ[S_K0]
    W = SZ[S_W]
    steps = SZ[S_STEPS]
    oe = SZ[S_OE]
    k_late = SZ[S_LATE]
    de = SZ[S_DIST]
    unicycle = FL[F_MODEL] == 1
    law = FL[F_LAW]
    approx = FL[F_APPROX] == 1
    init_meas = FL[F_INIT] == 1
    sat_on = FL[F_SAT] == 1
    wq_on = FL[F_WQ] == 1
    sq_on = FL[F_SQ] == 1
    actuated = FL[F_ACT] == 1
    per_robot = FL[F_PER_ROBOT] == 1
    g2exact = law == GAMMA2 and not approx
    g2approx = law == GAMMA2 and approx
    many_paths = M.shape[0] > 1
    nl = b1 - b0
    # Row views of the block's members, from index 0: LLVM then knows the indices are not
    # negative (numba wraps negative indices) and vectorises the loops over members.
    gk = PAR[P_K, b0:b1]
    gkm = PAR[P_KM, b0:b1]
    tau = PAR[P_TAU, b0:b1]
    ell = PAR[P_L, b0:b1]
    rad = PAR[P_R, b0:b1]
    axle = PAR[P_AXLE, b0:b1]
    lim = PAR[P_LIM, b0:b1]
    sq = PAR[P_SQ, b0:b1]
    wq = PAR[P_WQ, b0:b1]
    emx = EM[0, b0:b1]
    emy = EM[1, b0:b1]
    eint = ACC[A_EINT, b0:b1]
    elast = ACC[A_ELAST, b0:b1]
    dint = ACC[A_DINT, b0:b1]
    dlast = ACC[A_DLAST, b0:b1]
    emax = ACC[A_EMAX, b0:b1]
    efinal = ACC[A_EFINAL, b0:b1]
    dfinal = ACC[A_DFINAL, b0:b1]
    nsat = ACC[A_SAT, b0:b1]
    amax = AMAX[b0:b1]
    d2min = D2MIN[b0:b1]
    Mb = M[b0:b1] if many_paths else M
    DMb = DM[b0:b1] if many_paths else DM

    ztx = np.empty((n, nl))
    zty = np.empty((n, nl))
    ct = np.empty((n, nl))
    st = np.empty((n, nl))
    zmx = np.empty((n, nl)) if sq_on else ztx
    zmy = np.empty((n, nl)) if sq_on else zty
    cm = np.empty((n, nl)) if sq_on else ct
    sm = np.empty((n, nl)) if sq_on else st
    phx = np.empty((n, nl))
    phy = np.empty((n, nl))
    ux = np.empty((n, nl))
    uy = np.empty((n, nl))
    ee = np.empty((n, nl))
    pmx = np.empty(nl)
    pmy = np.empty(nl)
    dmx = np.empty(nl)
    dmy = np.empty(nl)
    vpx = np.empty(nl)
    vpy = np.empty(nl)
    e2 = np.empty(nl)
    d2 = np.empty(nl)
    eemax = np.empty(nl)
    sat = np.empty(nl, dtype=np.int64)
    for s in range(W):
        k = k0 + s
        el = dt if k == 0 else k * dt - (k - 1) * dt
        row = k % oe == 0
        late = row and k >= k_late
        if many_paths:
            for q in range(nl):
                pmx[q] = Mb[q, s, 0]
                pmy[q] = Mb[q, s, 1]
                dmx[q] = DMb[q, s, 0]
                dmy[q] = DMb[q, s, 1]
        else:
            pmx[:] = M[0, s, 0]
            pmy[:] = M[0, s, 1]
            dmx[:] = DM[0, s, 0]
            dmy[:] = DM[0, s, 1]
        e2[:] = 0.0
        d2[:] = 0.0
        eemax[:] = 0.0
        sat[:] = 0
        # ---- the path's velocity as the law uses it: dm/dt, or phi_m of the path filter
        if approx:
            if k == 0 and init_meas:
                emx[:] = pmx
                emy[:] = pmy
            for q in range(nl):
                emx[q], px = filter_update(emx[q], pmx[q], el, tau[q])
                emy[q], py = filter_update(emy[q], pmy[q], el, tau[q])
                vpx[q] = px
                vpy[q] = py
                dx = px - dmx[q]
                dy = py - dmy[q]
                d2[q] = dx * dx + dy * dy
        else:
            vpx[:] = dmx
            vpy[:] = dmy
        # ---- A: measure
        for i in range(n):
            xr = X[i, b0:b1]
            yr = Y[i, b0:b1]
            if unicycle:
                thr = TH[i, b0:b1]
                for q in range(nl):
                    sn, cs = sincos(thr[q])
                    ct[i, q] = cs
                    st[i, q] = sn
                    ztx[i, q] = xr[q] + ell[q] * cs
                    zty[i, q] = yr[q] + ell[q] * sn
                if sq_on:
                    for q in range(nl):
                        zmx[i, q], zmy[i, q], cm[i, q], sm[i, q] = measure_pose(
                            xr[q], yr[q], ztx[i, q], zty[i, q], ell[q], sq[q]
                        )
            else:
                ztx[i] = xr
                zty[i] = yr
                if sq_on:
                    for q in range(nl):
                        zmx[i, q] = quantize(xr[q], sq[q])
                        zmy[i, q] = quantize(yr[q], sq[q])
        if g2approx:
            # Robot 0 (R_1) has no follower: no velocity estimate.
            phx[0] = np.nan
            phy[0] = np.nan
            for i in range(1, n):
                exr = EX[i, b0:b1]
                eyr = EY[i, b0:b1]
                if k == 0 and init_meas:
                    exr[:] = zmx[i]
                    eyr[:] = zmy[i]
                for q in range(nl):
                    exr[q], phx[i, q] = filter_update(exr[q], zmx[i, q], el, tau[q])
                    eyr[q], phy[i, q] = filter_update(eyr[q], zmy[i, q], el, tau[q])
        # ---- B: the law u = -g (zm - zm_parent - c) + feed-forward, and the true errors,
        # from the leader (row n - 1, parent: the path) down.
        wrow = 0.0
        if row and per_robot:
            tk = k * dt
            tn = (k + oe) * dt if k + oe <= steps else tk
            tp = (k - oe) * dt if k >= oe else tk
            wrow = 0.5 * ((tn - tk) + (tk - tp))
        for i in range(n - 1, -1, -1):
            ampr = AMP[i, b0:b1] if per_robot else AMP[0]
            rmsr = RMS[i, b0:b1] if per_robot else RMS[0]
            if i == n - 1:
                # The leader: the path is its parent, and it feeds forward the path velocity.
                for q in range(nl):
                    ux[i, q] = tracking_command(gkm[q], zmx[i, q] - pmx[q], vpx[q])
                    uy[i, q] = tracking_command(gkm[q], zmy[i, q] - pmy[q], vpy[q])
                    etx = ztx[i, q] - pmx[q]
                    ety = zty[i, q] - pmy[q]
                    ee[i, q] = etx * etx + ety * ety
                    e2[q] += ee[i, q]
                    if g2approx and i >= 1:
                        dx = phx[i, q] - vpx[q]
                        dy = phy[i, q] - vpy[q]
                        d2[q] += dx * dx + dy * dy
            else:
                oxr = OX[i, b0:b1]
                oyr = OY[i, b0:b1]
                for q in range(nl):
                    ax = tracking_feedback(gk[q], zmx[i, q] - (zmx[i + 1, q] + oxr[q]))
                    ay = tracking_feedback(gk[q], zmy[i, q] - (zmy[i + 1, q] + oyr[q]))
                    if law == GAMMA1:
                        ax = ax + vpx[q]
                        ay = ay + vpy[q]
                    elif g2approx:
                        ax = ax + phx[i + 1, q]
                        ay = ay + phy[i + 1, q]
                    elif g2exact:
                        # u_i = u_parent + a_i
                        ax = ux[i + 1, q] + ax
                        ay = uy[i + 1, q] + ay
                    ux[i, q] = ax
                    uy[i, q] = ay
                    etx = ztx[i, q] - (ztx[i + 1, q] + oxr[q])
                    ety = zty[i, q] - (zty[i + 1, q] + oyr[q])
                    ee[i, q] = etx * etx + ety * ety
                    e2[q] += ee[i, q]
                    if g2approx and i >= 1:
                        dx = phx[i, q] - phx[i + 1, q]
                        dy = phy[i, q] - phy[i + 1, q]
                        d2[q] += dx * dx + dy * dy
            # Per-robot metrics on the rows that need them.
            if late:
                for q in range(nl):
                    eemax[q] = max(eemax[q], ee[i, q])
            if row and per_robot:
                if k >= k_late:
                    for q in range(nl):
                        ampr[q] = max(ampr[q], math.sqrt(ee[i, q]))
                for q in range(nl):
                    rmsr[q] += wrow * ee[i, q]
        # ---- distances, pair by pair (squared: the root of the smallest is taken at the end)
        if de > 0 and (k % de == 0 or k == steps):
            for i in range(n):
                xi = X[i, b0:b1]
                yi = Y[i, b0:b1]
                for i2 in range(i + 1, n):
                    xj = X[i2, b0:b1]
                    yj = Y[i2, b0:b1]
                    for q in range(nl):
                        dx = xi[q] - xj[q]
                        dy = yi[q] - yj[q]
                        d2min[q] = min(d2min[q], dx * dx + dy * dy)
        # ---- C: actuators and the exact step over the hold period
        for i in range(n):
            xr = X[i, b0:b1]
            yr = Y[i, b0:b1]
            if unicycle:
                thr = TH[i, b0:b1]
                for q in range(nl):
                    v, w = linearizing_pair(cm[i, q], sm[i, q], ux[i, q], uy[i, q], ell[q])
                    if actuated:
                        v, w, saturated = actuate(
                            v, w, rad[q], axle[q], lim[q], wq[q], sat_on, wq_on
                        )
                        sat[q] |= saturated
                    if k < steps:
                        xr[q], yr[q], thr[q] = arc_step(
                            xr[q], yr[q], thr[q], ct[i, q], st[i, q], v, w, dt
                        )
            elif k < steps:
                for q in range(nl):
                    xr[q] = point_step(xr[q], ux[i, q], dt)
                    yr[q] = point_step(yr[q], uy[i, q], dt)
        # ---- metrics of the sample (formtrack.sim.compiled.kernels.window.fold, per lane)
        h = k * dt - (k - 1) * dt
        for q in range(nl):
            e = math.sqrt(e2[q])
            d = math.sqrt(d2[q])
            if k > 0:
                eint[q] += h * (elast[q] + e) / 2.0
                dint[q] += h * (dlast[q] + d) / 2.0
            elast[q] = e
            dlast[q] = d
            if row:
                emax[q] = max(emax[q], e)
            if k == steps:
                efinal[q] = e
                dfinal[q] = d
            nsat[q] += sat[q]
            if late:
                amax[q] = max(amax[q], math.sqrt(eemax[q]))
