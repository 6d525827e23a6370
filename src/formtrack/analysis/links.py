"""Below the leader's children every link of the chain is the same filter ``L(s)``.

Take a follower ``i`` whose parent ``p`` is itself a follower. Its rows of eqs. (23)-(26) are
``e_i' = -k e_i + k e_p`` (+ ``delta_p`` for gamma2-approximate), and every robot whose
velocity is estimated has ``delta_p' = (e_p' - delta_p) / tau``, so
``delta_p = s / (tau s + 1) e_p``. Neither the path nor a velocity disturbance on the leader
enters these rows (they enter the leader's, its children's and delta_(n+1)'s only). Hence

    e_i = L(s) e_p,   L(s) = k / (s + k)                          gamma1, none
                      L(s) = (k + (1 + tau k) s) / ((1 + tau s)(k + s))   gamma2-approximate
                      L(s) = 0                                     gamma2-exact (eq. (10))

and a robot at depth ``d >= 1`` (links to the leader) has ``e_i = L^(d-1) e_a`` with ``a`` its
ancestor at depth 1. The responses of a chain of any length, or of any leader-rooted tree,
follow from the small system of the leader and its children (:func:`chain_response`), in
``O(n)`` per frequency, and the ratio ``|e_i / e_p|`` of a deeper follower is exactly ``|L|``
however far ``L^(d-1)`` grows or shrinks (``|L|^d`` leaves the float range on long chains).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from formtrack._types import BoolArray, FloatArray, IntArray
from formtrack.analysis.errors import ErrorDynamics, error_dynamics
from formtrack.analysis.tree import ancestors, depths, top
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths.base import ComplexArray

Kind = Literal["path", "leader"]


def link_transfer(law: Law, s: npt.ArrayLike) -> ComplexArray:
    """``L(s)``: the error of a follower per unit error of its parent, a follower too."""
    ss = np.asarray(s, dtype=np.complex128)
    k = float(law.k)
    if law.name == "gamma2":
        if not law.approximate:
            out: ComplexArray = np.zeros_like(ss)
            return out
        tau = float(law.tau or np.nan)
        return (k + (1.0 + tau * k) * ss) / ((1.0 + tau * ss) * (k + ss))
    return k / (ss + k)


def estimate_transfer(law: Law, s: npt.ArrayLike) -> ComplexArray:
    """``delta_j / e_j = s / (tau s + 1)`` for every robot j whose velocity is estimated."""
    ss = np.asarray(s, dtype=np.complex128)
    out: ComplexArray = ss / (float(law.tau or np.nan) * ss + 1.0)
    return out


def input_column(dyn: ErrorDynamics, leader: int, s: complex, kind: Kind) -> ComplexArray:
    """``(q,)`` how one excitation enters ``xi' = E xi + b``, at the complex frequency ``s``.

    ``"path"``: the path's jet ``F_0 + s F_1 + s^2 F_2``; ``"leader"``: a velocity disturbance
    ``d`` on the leader, ``z_L' = u_L + d``, which enters through the state map, ``T[:, L] d``.
    """
    if kind == "path":
        out: ComplexArray = (dyn.F[:, 0] + s * dyn.F[:, 1] + s * s * dyn.F[:, 2]).astype(complex)
        return out
    col: ComplexArray = dyn.T_sparse[:, [leader]].toarray()[:, 0].astype(complex)
    return col


@dataclass(frozen=True, eq=False)
class ChainResponse:
    """Responses of every robot to one excitation, kept as the top block and the link.

    Attributes
    ----------
    omegas : (W,) rad/s
    excitation : "path" or "leader"
    link : (W,) complex, ``L(i omega)``
    top_rows : (t,) rows of the leader and its children
    top_errors : (t, W) complex, their e responses (m per m of path, or m per m/s of d)
    path_delta : (W,) complex, delta_(n+1)'s response, or None for exact velocities
    depth : (n,) links from each robot to the leader
    anchor : (n,) the position in ``top_rows`` of each robot's ancestor at depth 1 (the robot
        itself at depth <= 1)
    estimated : (n,) bool, the robots whose velocity the law estimates
    law : the law (for ``s / (tau s + 1)``)
    """

    omegas: FloatArray
    excitation: Kind
    link: ComplexArray
    top_rows: IntArray
    top_errors: ComplexArray
    path_delta: ComplexArray | None
    depth: IntArray
    anchor: IntArray
    estimated: BoolArray
    law: Law

    @property
    def n(self) -> int:
        """Number of robots."""
        return int(self.depth.size)

    def _rows(self, rows: npt.ArrayLike | None) -> IntArray:
        out: IntArray = np.arange(self.n) if rows is None else np.asarray(rows, dtype=np.int64)
        return out

    def errors(self, rows: npt.ArrayLike | None = None) -> ComplexArray:
        """``(r, W)`` e responses of ``rows`` (all robots by default): ``L^(d-1) e_a``.

        Beyond the float range they come out inf or NaN; use :meth:`ratios` for growth.
        """
        r = self._rows(rows)
        power = np.maximum(self.depth[r] - 1, 0)[:, None]
        with np.errstate(all="ignore"):
            out: ComplexArray = self.top_errors[self.anchor[r]] * self.link[None, :] ** power
        return out

    def deltas(self, rows: npt.ArrayLike | None = None) -> ComplexArray:
        """``(r, W)`` delta responses ``s / (tau s + 1) e_j`` of the estimated robots in
        ``rows`` (NaN for the others)."""
        r = self._rows(rows)
        g = estimate_transfer(self.law, 1j * self.omegas)
        with np.errstate(all="ignore"):
            out = self.errors(r) * g[None, :]
        out[~self.estimated[r]] = np.nan
        return out

    def phases(self, rows: npt.ArrayLike | None = None, deltas: bool = False) -> FloatArray:
        """``(r, W)`` unwrapped phases (rad) of the e (or delta) responses of ``rows``:
        ``arg e_a + (d - 1) arg L`` with each term unwrapped over the frequencies, which a
        deep robot's own phase, many turns between grid points, cannot be."""
        r = self._rows(rows)
        with np.errstate(all="ignore"):
            top = np.unwrap(np.angle(self.top_errors), axis=1)
            link = np.unwrap(np.angle(self.link))
            out: FloatArray = (
                top[self.anchor[r]] + np.maximum(self.depth[r] - 1, 0)[:, None] * link[None, :]
            )
            if deltas:
                g = estimate_transfer(self.law, 1j * self.omegas)
                out = out + np.unwrap(np.angle(g))[None, :]
                out[~self.estimated[r]] = np.nan
        return out

    def _parent_zero(self, rows: IntArray) -> BoolArray:
        """``(r, W)`` True where the parent's response is exactly zero (and for the leader)."""
        d = self.depth[rows]
        zero_top = self.top_errors == 0.0
        leader = int(np.flatnonzero(self.depth[self.top_rows] == 0)[0])
        out = np.where((d == 1)[:, None], zero_top[leader][None, :], zero_top[self.anchor[rows]])
        out |= ((d >= 3)[:, None]) & (self.link == 0.0)[None, :]
        out[d == 0] = True
        flags: BoolArray = out
        return flags

    def ratios(self, rows: npt.ArrayLike | None = None) -> FloatArray:
        """``(r, W)`` ``|e_i / e_parent(i)|``: ``|L|`` below depth 1, from the top block at
        depth 1; NaN for the leader and where the parent's response is exactly zero."""
        r = self._rows(rows)
        d = self.depth[r]
        out = np.broadcast_to(np.abs(self.link), (r.size, self.omegas.size)).copy()
        one = d == 1
        if one.any():
            leader = int(np.flatnonzero(self.depth[self.top_rows] == 0)[0])
            num = np.abs(self.top_errors[self.anchor[r[one]]])
            den = np.abs(self.top_errors[leader])
            out[one] = num / np.where(den > 0.0, den, 1.0)[None, :]
        out[self._parent_zero(r)] = np.nan
        return out

    def peak_ratios(self) -> FloatArray:
        """``(n,)`` largest ratio over the frequencies per robot (NaN for the leader or where no
        ratio is defined), without forming the ``(n, W)`` array: robots below depth 1 share
        the value of their depth and anchor class."""
        d = self.depth
        t = self.top_rows.size
        # robots below depth 1 share the peak of their class (depth 2 or >= 3, anchor): one
        # representative each; robots at depth <= 1 stand for themselves
        cls = np.where(d <= 1, 2 * t + np.arange(self.n), 2 * self.anchor + (d >= 3))
        deep = np.flatnonzero(d > 1)
        rep = np.full(2 * t, -1, dtype=np.int64)
        rep[cls[deep][::-1]] = deep[::-1]  # the first robot of each class
        rows = np.r_[rep[rep >= 0], np.flatnonzero(d <= 1)]
        ratios = self.ratios(rows)
        best = np.where(np.isnan(ratios), -np.inf, ratios).max(axis=1)
        peak = np.where(np.isfinite(best), best, np.nan)
        by_class = np.full(2 * t + self.n, np.nan)
        by_class[cls[rows]] = peak
        out: FloatArray = by_class[cls]
        return out


def chain_response(
    formation: Formation, law: Law, omegas: npt.ArrayLike, excitation: Kind
) -> ChainResponse:
    """The responses of every robot to the path or to a leader disturbance at ``i omegas``.

    The leader and its children are solved exactly (:meth:`ErrorDynamics.resolvent` on their
    own error dynamics, a block of the full ones); deeper robots follow by the link.
    """
    w = np.atleast_1d(np.asarray(omegas, dtype=np.float64))
    sub, rows = top(formation, 1)
    dyn = error_dynamics(sub, law)
    s = 1j * w
    rhs = np.stack([input_column(dyn, sub.leader, complex(sj), excitation) for sj in s], axis=1)
    x = dyn.resolvent(s, rhs)
    depth = depths(formation)
    anc = ancestors(formation, np.maximum(depth - 1, 0))
    position = np.full(formation.n, -1, dtype=np.int64)
    position[rows] = np.arange(rows.size)
    return ChainResponse(
        omegas=w,
        excitation=excitation,
        link=link_transfer(law, s),
        top_rows=rows,
        top_errors=x[: sub.n],
        path_delta=x[dyn.size - 1] if law.approximate else None,
        depth=depth,
        anchor=position[anc],
        estimated=law.estimated_robots(formation),
        law=law,
    )
