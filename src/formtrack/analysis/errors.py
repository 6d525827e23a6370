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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray, IntArray
from formtrack.closedloop import LinearLoop, closed_loop
from formtrack.formation import Formation
from formtrack.laws import Law


@dataclass(frozen=True, eq=False)
class ErrorDynamics:
    """One axis of the error dynamics ``xi' = E xi + F w`` of eqs. (9), (10), (23)-(26).

    Attributes
    ----------
    E : (q, q) float array, 1/s
    F : (q, 3) float array; the input columns for m, dm/dt and d2m/dt2 (the m column is zero)
    T : (q, s) float array; ``xi = T x + Tw w + h[:, axis]`` for the loop state ``x``
    Tw : (q, 3) float array
    h : (q, 2) float array; constant part per axis (the offsets in e)
    labels : names of the error states, ``("e1", .., "en", "delta2", .., "delta{n+1}")``
    n : number of robots
    delta_columns : (q - n,) int array; the column of each delta in a ``Trajectory.deltas``
        record (column ``j - 1`` holds the paper's delta_j)
    order : (q,) int array; a permutation with ``E[order][:, order]`` lower triangular
        (for gamma2: delta_(n+1), e_n, delta_n, e_(n-1), .., delta_2, e_1)
    """

    E: FloatArray
    F: FloatArray
    T: FloatArray
    Tw: FloatArray
    h: FloatArray
    labels: tuple[str, ...]
    n: int
    delta_columns: IntArray
    order: IntArray

    @property
    def size(self) -> int:
        """Number of error states q of one axis."""
        return int(self.E.shape[0])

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
        out: FloatArray = (
            np.einsum("ij,...jk->...ik", self.T, xs)
            + np.einsum("ij,...jk->...ik", self.Tw, ws)
            + self.h
        )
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


def error_dynamics(formation: Formation, law: Law) -> ErrorDynamics:
    """Build the error dynamics (23)-(26) (and (9), (10), Remark 2) of ``law`` on ``formation``.

    Parameters
    ----------
    formation : the leader-rooted tree (the paper's chain or any other)
    law : the control law with its gains

    Returns
    -------
    ErrorDynamics
        One axis; the planar system is ``E ⊗ I_2``.
    """
    loop = closed_loop(formation, law)
    n = formation.n
    L = formation.leader
    P = formation.transfer_matrix()
    G = np.diag(law.gains(formation))
    lead = np.zeros(n)
    lead[L] = 1.0
    children_of_leader = P @ lead  # 1 on the rows that follow the leader
    est = loop.estimated if law.approximate else np.zeros(n, dtype=bool)
    est_rows = np.flatnonzero(est)
    n_est = est_rows.size
    q = n + (n_est + 1 if law.approximate else 0)
    rank = np.full(n, -1)
    rank[est_rows] = n + np.arange(n_est)
    last = q - 1

    E = np.zeros((q, q))
    F = np.zeros((q, 3))
    E[:n, :n] = -G if (law.name == "gamma2" and not law.approximate) else -(np.eye(n) - P) @ G
    if law.name == "none":
        F[:n, 1] = -children_of_leader
    if law.approximate:
        tau = _tau(law)
        E[last, last] = -1.0 / tau
        F[last, 2] = -1.0
        E[L, last] += 1.0
        if law.name == "none":
            E[:n, last] -= children_of_leader
        if law.name == "gamma2":
            followers = formation.followers
            E[followers, rank[formation.parents[followers]]] += 1.0
            for j in est_rows:
                E[rank[j]] = E[j] / tau
                E[rank[j], rank[j]] -= 1.0 / tau
                F[rank[j]] = F[j] / tau

    T, Tw, h = _state_map(formation, law, loop, rank, q)
    labels = [f"e{i + 1}" for i in range(n)]
    labels += [f"delta{j + 1}" for j in est_rows]
    if law.approximate:
        labels.append(f"delta{n + 1}")
    delta_columns = np.append(est_rows, n) if law.approximate else np.zeros(0, dtype=np.int64)
    order = _triangular_order(formation, rank, last if law.approximate else -1)
    return ErrorDynamics(E, F, T, Tw, h, tuple(labels), n, delta_columns.astype(np.int64), order)


def _tau(law: Law) -> float:
    if law.tau is None:
        raise ValueError(f"{law.label} has no tau")
    return float(law.tau)


def _state_map(
    formation: Formation, law: Law, loop: LinearLoop, rank: IntArray, q: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``xi = T x + Tw w + h``: e from the loop's outputs, delta from the filter estimates."""
    n = formation.n
    s = loop.n_states
    T = np.zeros((q, s))
    Tw = np.zeros((q, 3))
    h = np.zeros((q, 2))
    T[:n] = loop.C
    Tw[:n] = loop.D
    h[:n] = loop.g
    if not law.approximate:
        return T, Tw, h
    tau = _tau(law)
    im = s - 1
    eta_col = np.full(n, -1)
    eta_col[loop.estimated] = n + np.arange(int(loop.estimated.sum()))
    # delta_(n+1) = phi_m - dm = (m - eta_m) / tau - dm
    T[q - 1, im] = -1.0 / tau
    Tw[q - 1, :2] = [1.0 / tau, -1.0]
    for j in np.flatnonzero(rank >= 0):
        r = rank[j]
        # phi_j = (z_j - eta_j) / tau ...
        T[r, j] += 1.0 / tau
        T[r, eta_col[j]] -= 1.0 / tau
        p = int(formation.parents[j])
        if p < 0:  # ... minus phi_m for the leader
            T[r, im] += 1.0 / tau
            Tw[r, 0] -= 1.0 / tau
        else:  # ... minus the parent's estimate phi_p
            T[r, p] -= 1.0 / tau
            T[r, eta_col[p]] += 1.0 / tau
    return T, Tw, h


def _triangular_order(formation: Formation, rank: IntArray, last: int) -> IntArray:
    """Leader first, then each depth level: e_i followed by delta_i (after delta_(n+1))."""
    order: list[int] = [last] if last >= 0 else []
    for level in formation.levels:
        for i in level:
            order.append(int(i))
            if rank[i] >= 0:
                order.append(int(rank[i]))
    return np.asarray(order, dtype=np.int64)
