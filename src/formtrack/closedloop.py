"""The closed loops as linear systems, built from the paper's equations (one axis).

The holonomic closed loops (1)+(4), (5), (17), (18) are linear and act on the x and y axes
alike (the paper's ``(. ⊗ I_2)``), so one axis describes them:

    dx/dt = A x + B w + f_axis,    e = C x + D w + g_axis,    w = [m, dm/dt, d2m/dt2]^T

with the state ``x = [z_1..z_n, eta_j for each robot j whose velocity is estimated, eta_m]``
(eta_m only with approximate velocities) and ``f_axis`` the offsets' constant forcing.

These matrices are derived here directly from the equations, independently of
:func:`formtrack.laws.control`, so that the exact engine built on them is a true oracle for
the simulation engines. They correct the misprints of eqs. (21)-(22)
(``docs/paper-deviations.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formtrack._types import BoolArray, FloatArray
from formtrack.formation import Formation
from formtrack.laws import Law


@dataclass(frozen=True, eq=False)
class LinearLoop:
    """One axis of a closed loop: ``x' = A x + B w + f[:, axis]``, ``e = C x + D w + g[:, axis]``.

    ``w = [m, dm/dt, d2m/dt2]`` is the path's jet on that axis.

    Attributes
    ----------
    A : (s, s), B : (s, 3), f : (s, 2), C : (n, s), D : (n, 3), g : (n, 2)
    labels : state names, e.g. ``("z1", "z2", "z3", "eta_m")``
    estimated : (n,) bool mask of the robots that carry a filter state eta_j
    """

    A: FloatArray
    B: FloatArray
    f: FloatArray
    C: FloatArray
    D: FloatArray
    g: FloatArray
    labels: tuple[str, ...]
    estimated: BoolArray
    has_path_filter: bool

    @property
    def n_states(self) -> int:
        """Number of states of one axis."""
        return int(self.A.shape[0])

    def initial_state(self, z0: FloatArray, m0: FloatArray, law: Law) -> FloatArray:
        """``(s, 2)`` initial state for robot positions ``z0 (n, 2)`` and m(0) ``(2,)``."""
        parts = [np.asarray(z0, dtype=np.float64)]
        measured = law.filter_init == "measured"
        if self.estimated.any():
            parts.append(
                z0[self.estimated] if measured else np.zeros((int(self.estimated.sum()), 2))
            )
        if self.has_path_filter:
            parts.append(
                np.asarray(m0, dtype=np.float64)[None, :] if measured else np.zeros((1, 2))
            )
        return np.vstack(parts)


def closed_loop(formation: Formation, law: Law) -> LinearLoop:
    """Build the closed loop of ``law`` on ``formation`` from eqs. (1), (4)-(5), (17)-(18)."""
    n = formation.n
    L = formation.leader
    P = formation.transfer_matrix()
    k, km = float(law.k), float(law.km)
    g = law.gains(formation)
    est = law.estimated_robots(formation)
    n_eta = int(est.sum())
    approx = law.approximate
    s = n + n_eta + (1 if approx else 0)
    iz = slice(0, n)
    eta_index = np.full(n, -1)
    eta_index[est] = n + np.arange(n_eta)
    im = s - 1

    # Tracking term of every robot: -k (z_i - z_p - c_i), and -km (z_n - m) for the leader.
    A = np.zeros((s, s))
    B = np.zeros((s, 3))
    f = np.zeros((s, 2))
    A[iz, iz] = -np.diag(g) + k * P
    B[L, 0] = km
    f[iz] = k * formation.offsets
    f[L] = 0.0

    followers = formation.followers
    if not approx:
        B[L, 1] = 1.0
        if law.name == "gamma1":
            B[followers, 1] = 1.0
        elif law.name == "gamma2":
            # u = a + P u  =>  u = (I - P)^-1 a: each follower adds its parent's velocity.
            S = np.linalg.inv(np.eye(n) - P)
            A[iz, iz] = S @ A[iz, iz]
            B[iz] = S @ B[iz]
            f[iz] = S @ f[iz]
    else:
        tau = float(law.tau)  # type: ignore[arg-type]
        # phi_m = (m - eta_m) / tau for the leader (and for gamma1's followers).
        users = np.arange(n) if law.name == "gamma1" else np.array([L])
        A[users, im] -= 1.0 / tau
        B[users, 0] += 1.0 / tau
        if law.name == "gamma2":
            # phi_p = (z_p - eta_p) / tau for each follower's parent p.
            p = formation.parents[followers]
            A[followers, p] += 1.0 / tau
            A[followers, eta_index[p]] -= 1.0 / tau
        rows = eta_index[est]
        A[rows, np.flatnonzero(est)] = 1.0 / tau
        A[rows, rows] = -1.0 / tau
        A[im, im] = -1.0 / tau
        B[im, 0] = 1.0 / tau

    C = np.zeros((n, s))
    C[:, iz] = np.eye(n) - P
    D = np.zeros((n, 3))
    D[L, 0] = -1.0
    g_off = -formation.offsets.copy()
    g_off[L] = 0.0

    labels = [f"z{i + 1}" for i in range(n)]
    labels += [f"eta{j + 1}" for j in np.flatnonzero(est)]
    if approx:
        labels.append("eta_m")
    return LinearLoop(A, B, f, C, D, g_off, tuple(labels), est, approx)
