"""The error coordinates of the proofs of Propositions 1 and 2: eqs. (9), (10), (23)-(26).

Per axis (the paper's matrices before ``⊗ I_2``) the error state is

    xi = [e_1 .. e_n, delta_j for each robot j whose velocity is estimated, delta_(n+1)]

(``delta`` only with approximate velocities; for the paper's chain under gamma2 the deltas are
delta_2 .. delta_(n+1), as in eq. (26)), and it obeys

    d xi/dt = E xi + F w,        w = [m, dm/dt, d2m/dt2]^T  (one axis of the path's jet).

The matrices are written here from the laws, for any leader-rooted tree (``P`` the parent map,
``G = diag(k, .., km)`` the tracking gains, ``1_L`` the leader's unit vector):

* every law: ``e' = (I - P) u - 1_L dm`` because ``e = (I - P) z - c - 1_L m``;
* gamma1 (4)/(17): ``e' = -(I - P) G e + 1_L delta_(n+1)`` (eqs. (9) and (23));
* gamma2 exact (5): ``e' = -G e`` (eq. (10)); gamma2 approximate (18):
  ``e' = -(I - P) G e + P delta + 1_L delta_(n+1)`` and, for an estimated robot j,
  ``delta_j' = (e_j' - delta_j) / tau`` (eq. (25));
* no feed-forward (Remark 2): ``e' = -(I - P) G e - P 1_L (dm or phi_m) + 1_L (phi_m - dm)``;
* always ``delta_(n+1)' = -delta_(n+1) / tau - d2m/dt2``.

The state map ``xi = T x + Tw w + h[:, axis]`` from the closed loop of
:func:`formtrack.closedloop.closed_loop` is built alongside, so ``E = T A T^-1`` can be checked
and simulated loop states turned into error coordinates.

Both are built sparse, straight from the laws (a robot's row has at most four entries), so a
chain of 10^6 robots costs well under a second; :attr:`ErrorDynamics.E` and ``.T`` are their
dense views for small systems. In the triangular order ``E`` is lower triangular with a
narrow band on a chain, and :meth:`ErrorDynamics.resolvent` solves ``(s I - E) x = b`` by
forward substitution: LAPACK's banded triangular solve (``tbtrs``, ``O(q)``) when the band
is narrow, SuperLU's sparse triangular solve otherwise (wide trees).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.linalg import lapack
from scipy.sparse.linalg import spsolve_triangular

from formtrack._types import FloatArray, IntArray
from formtrack.analysis.tree import level_order
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths.base import ComplexArray

#: Dense views (:attr:`ErrorDynamics.E`, ``.T``) larger than this many entries are refused.
DENSE_VIEW_MAX_ENTRIES = 10**8
#: Widest band (sub-diagonals in the triangular order) solved with LAPACK's banded solver.
BAND_MAX = 16


@dataclass(frozen=True, eq=False)
class ErrorDynamics:
    """One axis of the error dynamics ``xi' = E xi + F w`` of eqs. (9), (10), (23)-(26).

    Attributes
    ----------
    E_sparse : (q, q) ``scipy.sparse.csr_array``, 1/s; :attr:`E` is its dense view
    F : (q, 3) float array; the input columns for m, dm/dt and d2m/dt2 (the m column is zero)
    T_sparse : (q, s) ``scipy.sparse.csr_array``; ``xi = T x + Tw w + h[:, axis]`` for the
        loop state ``x`` (:attr:`T` is its dense view)
    Tw : (q, 3) float array
    h : (q, 2) float array; constant part per axis (the offsets in e)
    n : number of robots
    delta_columns : (q - n,) int array; the column of each delta in a ``Trajectory.deltas``
        record (column ``j - 1`` holds the paper's delta_j)
    order : (q,) int array; a permutation with ``E[order][:, order]`` lower triangular
        (for gamma2: delta_(n+1), e_n, delta_n, e_(n-1), .., delta_2, e_1)
    """

    E_sparse: Any
    F: FloatArray
    T_sparse: Any
    Tw: FloatArray
    h: FloatArray
    n: int
    delta_columns: IntArray
    order: IntArray

    @property
    def size(self) -> int:
        """Number of error states q of one axis."""
        return int(self.E_sparse.shape[0])

    @cached_property
    def labels(self) -> tuple[str, ...]:
        """Names of the error states, ``("e1", .., "en", "delta2", .., "delta{n+1}")``."""
        errors = [f"e{i + 1}" for i in range(self.n)]
        return (*errors, *(f"delta{j + 1}" for j in self.delta_columns.tolist()))

    # E and T are the paper's names, kept from when they were plain fields
    @property
    def E(self) -> FloatArray:  # noqa: N802
        """``(q, q)`` dense E (1/s); refused above :data:`DENSE_VIEW_MAX_ENTRIES` entries."""
        return _dense(self.E_sparse, "E")

    @property
    def T(self) -> FloatArray:  # noqa: N802
        """``(q, s)`` dense state map T; refused above :data:`DENSE_VIEW_MAX_ENTRIES` entries."""
        return _dense(self.T_sparse, "T")

    @cached_property
    def lower(self) -> Any:
        """``E[order][:, order]`` as a CSR array: lower triangular."""
        return self.E_sparse[self.order][:, self.order].tocsr()

    @cached_property
    def _band(self) -> tuple[ComplexArray, FloatArray] | None:
        """LAPACK lower band storage of ``-E[order][:, order]`` and its diagonal, or None when
        the band is wider than :data:`BAND_MAX`."""
        coo = self.lower.tocoo()
        width = int((coo.row - coo.col).max(initial=0))
        if width > BAND_MAX:
            return None
        band = np.zeros((width + 1, self.size), dtype=np.complex128)
        band[coo.row - coo.col, coo.col] = -coo.data  # ab[i - j, j] = A[i, j]
        return band, band[0].real.copy()

    def resolvent(self, shifts: npt.ArrayLike, rhs: npt.ArrayLike) -> ComplexArray:
        """Solve ``(s_j I - E) x_j = b_j`` for each shift by forward substitution.

        Parameters
        ----------
        shifts : (W,) complex
        rhs : (q,) one right-hand side for every shift, or (q, W) one per shift

        Returns
        -------
        x : (q, W) complex; values beyond the float range come out inf or NaN (no warning)
        """
        s = np.atleast_1d(np.asarray(shifts, dtype=np.complex128))
        b = np.asarray(rhs, dtype=np.complex128)
        if b.shape not in ((self.size,), (self.size, s.size)):
            raise ValueError(
                f"rhs must be ({self.size},) or ({self.size}, {s.size}), got {b.shape}"
            )
        if b.ndim == 1:
            b = np.broadcast_to(b[:, None], (b.shape[0], s.size))
        out = np.empty((self.size, s.size), dtype=np.complex128)
        band = self._band
        ab = None if band is None else band[0].copy()  # this call's own; the cache is shared
        with np.errstate(all="ignore"):
            for j, sj in enumerate(s):
                rhs_j = np.ascontiguousarray(b[self.order, j])
                if band is None or ab is None:
                    eye = sp.identity(self.size, dtype=np.complex128, format="csr")
                    m = (sj * eye - self.lower).tocsr()
                    x = spsolve_triangular(m, rhs_j, lower=True)
                else:
                    ab[0] = band[1] + sj
                    x, info = lapack.ztbtrs(ab, rhs_j, uplo="L")
                    if info != 0:
                        raise np.linalg.LinAlgError(f"s I - E is singular at s = {sj}")
                out[self.order, j] = np.ravel(x)
        return out

    def from_loop_state(self, x: npt.ArrayLike, w: npt.ArrayLike) -> FloatArray:
        """Error state from loop states.

        Parameters
        ----------
        x : (..., s, 2) loop states (columns: x and y axes)
        w : (..., 3, 2) path jets ``[m, dm, ddm]`` at the same instants

        Returns
        -------
        xi : (..., q, 2)
        """
        xs = np.asarray(x, dtype=np.float64)
        ws = np.asarray(w, dtype=np.float64)
        s = xs.shape[-2]
        flat = np.moveaxis(xs, -2, 0).reshape(s, -1)
        tx = np.moveaxis((self.T_sparse @ flat).reshape(self.size, *xs.shape[:-2], 2), 0, -2)
        out: FloatArray = tx + np.einsum("ij,...jk->...ik", self.Tw, ws) + self.h
        return out

    def to_record(self, xi: npt.ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        """Split error states into the ``Trajectory`` layout.

        Parameters
        ----------
        xi : (..., q, 2)

        Returns
        -------
        errors : (..., n, 2)
        deltas : (..., n + 1, 2) with NaN in the columns the law does not estimate, or None
            for exact velocities
        """
        a = np.asarray(xi, dtype=np.float64)
        n = self.n
        if self.size == n:
            return a[..., :n, :].copy(), None
        deltas = np.full((*a.shape[:-2], n + 1, 2), np.nan)
        deltas[..., self.delta_columns, :] = a[..., n:, :]
        return a[..., :n, :].copy(), deltas


def _dense(matrix: Any, name: str) -> FloatArray:
    rows, cols = matrix.shape
    if rows * cols > DENSE_VIEW_MAX_ENTRIES:
        raise ValueError(
            f"a dense {name} of {rows} x {cols} entries is too large; use {name}_sparse"
        )
    out: FloatArray = matrix.toarray()
    return out


class _Triplets:
    """Sparse entries collected as (row, column, value) arrays; duplicates add up."""

    def __init__(self) -> None:
        self.rows: list[IntArray] = []
        self.cols: list[IntArray] = []
        self.vals: list[FloatArray] = []

    def add(self, rows: npt.ArrayLike, cols: npt.ArrayLike, vals: npt.ArrayLike) -> None:
        r, c, v = np.broadcast_arrays(
            np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64),
            np.asarray(vals, dtype=np.float64),
        )  # fmt: skip
        self.rows.append(r.ravel())
        self.cols.append(c.ravel())
        self.vals.append(v.ravel())

    def arrays(self) -> tuple[IntArray, IntArray, FloatArray]:
        return np.concatenate(self.rows), np.concatenate(self.cols), np.concatenate(self.vals)

    def matrix(self, shape: tuple[int, int]) -> Any:
        r, c, v = self.arrays()
        return sp.coo_array((v, (r, c)), shape=shape).tocsr()


@lru_cache(maxsize=8)
def error_dynamics(formation: Formation, law: Law) -> ErrorDynamics:
    """Build the error dynamics (23)-(26) (and (9), (10), Remark 2) of ``law`` on ``formation``.

    The last few results are cached (formations and laws are immutable; the arrays of the
    result are read-only), because one analysis asks for the same system many times.

    Parameters
    ----------
    formation : the leader-rooted tree (the paper's chain or any other)
    law : the control law with its gains

    Returns
    -------
    ErrorDynamics
        One axis; the planar system is ``E ⊗ I_2``.
    """
    n = formation.n
    L = formation.leader
    parents = formation.parents
    f = formation.followers
    pf = parents[f]
    g = law.gains(formation)
    leader_children = f[pf == L]
    est = law.estimated_robots(formation)
    est_rows = np.flatnonzero(est)
    n_est = est_rows.size
    q = n + (n_est + 1 if law.approximate else 0)
    rank = np.full(n, -1, dtype=np.int64)
    rank[est_rows] = n + np.arange(n_est)
    last = q - 1

    # e' = -(I - P) G e (+ ...): -g_i on the diagonal, +g_parent beside it; eq. (10): -G e
    e_rows = _Triplets()
    e_rows.add(np.arange(n), np.arange(n), -g)
    if not (law.name == "gamma2" and not law.approximate):
        e_rows.add(f, pf, g[pf])
    F = np.zeros((q, 3))
    if law.name == "none":
        F[leader_children, 1] = -1.0
    other = _Triplets()
    if law.approximate:
        tau = _tau(law)
        other.add(last, last, -1.0 / tau)  # delta_(n+1)' = -delta_(n+1)/tau - d2m/dt2
        F[last, 2] = -1.0
        e_rows.add(L, last, 1.0)
        if law.name == "none":
            e_rows.add(leader_children, last, -1.0)
        if law.name == "gamma2":
            e_rows.add(f, rank[pf], 1.0)  # e_i' holds its parent's delta
            # delta_j' = (e_j' - delta_j) / tau: e_j's row over tau
            r, c, v = e_rows.arrays()
            mine = est[r]
            other.add(rank[r[mine]], c[mine], v[mine] / tau)
            other.add(rank[est_rows], rank[est_rows], -1.0 / tau)
            F[rank[est_rows]] = F[est_rows] / tau
    E = _join(e_rows, other).matrix((q, q))

    T, Tw, h = _state_map(formation, law, rank, q)
    columns: IntArray = np.append(est_rows, n).astype(np.int64)
    delta_columns = columns if law.approximate else np.zeros(0, dtype=np.int64)
    order = _triangular_order(formation, rank, last if law.approximate else -1)
    for a in (F, Tw, h, delta_columns, order):
        a.setflags(write=False)  # the result is cached and shared
    return ErrorDynamics(E, F, T, Tw, h, n, delta_columns, order)


def _join(a: _Triplets, b: _Triplets) -> _Triplets:
    out = _Triplets()
    out.rows, out.cols, out.vals = a.rows + b.rows, a.cols + b.cols, a.vals + b.vals
    return out


def _tau(law: Law) -> float:
    if law.tau is None:
        raise ValueError(f"{law.label} has no tau")
    return float(law.tau)


def _state_map(
    formation: Formation, law: Law, rank: IntArray, q: int
) -> tuple[Any, FloatArray, FloatArray]:
    """``xi = T x + Tw w + h`` for the loop state ``x = [z, eta.., eta_m]`` of
    :func:`formtrack.closedloop.closed_loop`: e from the positions, delta from the filters."""
    n = formation.n
    L = formation.leader
    f = formation.followers
    pf = formation.parents[f]
    est_rows = np.flatnonzero(rank >= 0)
    s = n + est_rows.size + (1 if law.approximate else 0)
    t = _Triplets()
    # e = (I - P) z - c - 1_L m
    t.add(np.arange(n), np.arange(n), 1.0)
    t.add(f, pf, -1.0)
    Tw = np.zeros((q, 3))
    Tw[L, 0] = -1.0
    h = np.zeros((q, 2))
    h[:n] = -formation.offsets
    h[L] = 0.0
    if law.approximate:
        tau = _tau(law)
        im = s - 1
        eta_col = np.full(n, -1, dtype=np.int64)
        eta_col[est_rows] = n + np.arange(est_rows.size)
        # delta_(n+1) = phi_m - dm = (m - eta_m) / tau - dm
        t.add(q - 1, im, -1.0 / tau)
        Tw[q - 1, :2] = [1.0 / tau, -1.0]
        # delta_j = phi_j - (phi of its parent, or phi_m for the leader),
        # phi_j = (z_j - eta_j) / tau
        r = rank[est_rows]
        t.add(r, est_rows, 1.0 / tau)
        t.add(r, eta_col[est_rows], -1.0 / tau)
        p = formation.parents[est_rows]
        top, below = p < 0, p >= 0
        t.add(r[top], im, 1.0 / tau)
        Tw[r[top], 0] -= 1.0 / tau
        t.add(r[below], p[below], -1.0 / tau)
        t.add(r[below], eta_col[p[below]], 1.0 / tau)
    return t.matrix((q, s)), Tw, h


def _triangular_order(formation: Formation, rank: IntArray, last: int) -> IntArray:
    """Leader first, then each depth level: e_i followed by delta_i (after delta_(n+1))."""
    rows = level_order(formation)
    pairs = np.stack([rows, rank[rows]], axis=1).ravel()
    order = pairs[pairs >= 0]
    if last >= 0:
        order = np.concatenate([[last], order])
    out: IntArray = order.astype(np.int64)
    return out
