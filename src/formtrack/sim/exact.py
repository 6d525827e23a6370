"""The exact solution of the linear closed loops for poly-harmonic paths.

For ``x' = A x + B w(t) + f`` with ``w = [m, dm, ddm]`` and
``m(t) = p0 + p1 t + Re sum_k M_k e^{i w_k t}`` (circle, line, lemniscate), the particular
solution is ``x_p(t) = r0 + r1 t + Re sum_k X_k e^{i w_k t}`` with
``r1 = -A^-1 B0 p1``, ``r0 = A^-1 (r1 - q0)``,
``X_k = (i w_k I - A)^-1 (B0 + i w_k B1 - w_k^2 B2) M_k``, and
``x(t) = x_p(t) + e^{A t} (x(0) - x_p(0))`` (variation of constants). ``A`` is Hurwitz for
every law here, so it is invertible.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import numpy.typing as npt
from scipy.integrate import quad_vec
from scipy.linalg import expm

from formtrack._types import FloatArray, Trajectory
from formtrack.closedloop import LinearLoop, closed_loop
from formtrack.errors import FormtrackError
from formtrack.estimators import dirty_derivative, velocity_estimate_errors
from formtrack.formation import Formation
from formtrack.geometry import fleet_norm
from formtrack.laws import Law
from formtrack.paths import Path, PolyHarmonic
from formtrack.sim.finite import Loop, check_state


def _particular(loop: LinearLoop, h: PolyHarmonic) -> Callable[[FloatArray], FloatArray]:
    A, B = loop.A, loop.B
    s = loop.n_states
    r0 = np.zeros((s, 2))
    r1 = np.zeros((s, 2))
    X = np.zeros((h.omegas.shape[0], s, 2), dtype=complex)
    for a in range(2):
        q0 = B[:, 0] * h.constant[a] + B[:, 1] * h.slope[a] + loop.f[:, a]
        q1 = B[:, 0] * h.slope[a]
        r1[:, a] = -np.linalg.solve(A, q1)
        r0[:, a] = np.linalg.solve(A, r1[:, a] - q0)
        for j, w in enumerate(h.omegas):
            hw = (B[:, 0] + 1j * w * B[:, 1] - w * w * B[:, 2]) * h.amplitudes[j, a]
            X[j, :, a] = np.linalg.solve(1j * w * np.eye(s) - A, hw)

    def xp(t: FloatArray) -> FloatArray:
        tt = np.asarray(t, dtype=np.float64)[..., None, None]
        phase = np.exp(1j * h.omegas[:, None, None] * tt[..., None])  # (..., K, 1, 1)
        out: FloatArray = r0 + r1 * tt + np.real((X * phase).sum(axis=-3))
        return out

    return xp


def linear_response(
    loop: LinearLoop, harmonics: PolyHarmonic, x0: FloatArray, t: npt.ArrayLike
) -> FloatArray:
    """Exact state ``x(t)`` of ``loop`` driven by ``harmonics``, shape ``(T, s, 2)``.

    Parameters
    ----------
    loop : the one-axis closed loop
    harmonics : the path in poly-harmonic form
    x0 : (s, 2) initial state (columns: x and y axes)
    t : (T,) times (s); ``t[0]`` need not be 0
    """
    tt = np.asarray(t, dtype=np.float64)
    xp = _particular(loop, harmonics)
    x_h0 = np.asarray(x0, dtype=np.float64) - xp(np.zeros(()))
    steps = np.diff(tt)
    out = np.empty((tt.shape[0], loop.n_states, 2))
    h = (tt[-1] - tt[0]) / max(tt.shape[0] - 1, 1)
    if tt.shape[0] > 1 and np.allclose(steps, h, rtol=1e-9, atol=0.0):
        # Uniform grid (linspace jitters its steps by ~N eps): one matrix exponential, then
        # powers of it.
        E = expm(loop.A * h)
        xh = expm(loop.A * tt[0]) @ x_h0
        for j in range(tt.shape[0]):
            out[j] = xh
            xh = E @ xh
    else:
        for j, tj in enumerate(tt):
            out[j] = expm(loop.A * tj) @ x_h0
    return out + xp(tt)


def simulate_exact(
    formation: Formation,
    path: Path,
    law: Law,
    z0: FloatArray,
    t: npt.ArrayLike,
    integrals: bool = True,
) -> Trajectory:
    """Closed-form trajectory of a point-robot formation (the test oracle).

    Parameters
    ----------
    formation, path, law
        The system; ``path`` must have a poly-harmonic form (circle, line, lemniscate).
    z0 : (n, 2) initial positions (m)
    t : (T,) output times (s)
    integrals : bool
        Also integrate the e_tilde and delta_tilde integrands by adaptive quadrature of the
        closed form (accurate even for the millisecond start-up transient of a small tau).
    """
    h = path.harmonics()
    if h is None:
        raise FormtrackError(
            f"the exact engine needs a circle, line or lemniscate path, not {type(path).__name__}"
        )
    tt = np.asarray(t, dtype=np.float64)
    loop = closed_loop(formation, law)
    m0 = path.jet(0.0)[0]
    x0 = loop.initial_state(np.asarray(z0, dtype=np.float64), m0, law)
    with np.errstate(all="ignore"):  # an overflow is reported by check_state
        X = linear_response(loop, h, x0, tt)
    check_state(tt, X[:, : formation.n], Loop(formation, law, path))
    traj = _record(loop, formation, path, law, tt, X)
    if not integrals:
        return traj
    xp = _particular(loop, h)
    x_h0 = x0 - xp(np.zeros(()))
    unestimated = ~np.append(loop.estimated, True)  # delta rows NaN by design

    def integrand(s: float) -> FloatArray:
        Xs = (expm(loop.A * s) @ x_h0 + xp(np.asarray(s)))[None]
        r = _record(loop, formation, path, law, np.array([s]), Xs)
        dn = 0.0 if r.deltas is None else float(fleet_norm(r.deltas, skip=unestimated)[0])
        return np.array([float(fleet_norm(r.errors)[0]), dn])

    t_f = float(tt[-1])
    fast = 1.0 / float(np.max(-np.real(np.linalg.eigvals(loop.A))))
    points = [p for p in (fast, 5 * fast, 20 * fast) if p < t_f]
    res, _err = quad_vec(integrand, float(tt[0]), t_f, epsabs=1e-11, epsrel=1e-10, points=points)
    ints = {"e_norm": float(res[0])}
    if law.approximate:
        ints["delta_norm"] = float(res[1])
    return replace(traj, integrals=ints)


def _record(
    loop: LinearLoop,
    formation: Formation,
    path: Path,
    law: Law,
    t: FloatArray,
    X: FloatArray,
) -> Trajectory:
    n = formation.n
    m, dm, ddm = path.jet(t)
    W = np.stack([m, dm, ddm], axis=-2)  # (T, 3, 2)
    Xdot = np.einsum("ij,tjk->tik", loop.A, X) + np.einsum("ij,tjk->tik", loop.B, W) + loop.f
    z = X[:, :n, :]
    u = Xdot[:, :n, :]
    e = np.einsum("ij,tjk->tik", loop.C, X) + np.einsum("ij,tjk->tik", loop.D, W) + loop.g
    deltas = None
    extras: dict[str, FloatArray] = {}
    if law.approximate:
        tau = float(law.tau)  # type: ignore[arg-type]
        phi_m = dirty_derivative(m, X[:, -1, :], tau)
        phi = np.full_like(z, np.nan)
        phi[:, loop.estimated, :] = dirty_derivative(
            z[:, loop.estimated, :], X[:, n : n + int(loop.estimated.sum()), :], tau
        )
        deltas = velocity_estimate_errors(formation, phi, phi_m, dm, loop.estimated)
        extras = {"phi": phi, "phi_m": phi_m}
    return Trajectory(
        t=t,
        reference=m,
        reference_velocity=dm,
        states=z.copy(),
        outputs=z.copy(),
        commands=u,
        errors=e,
        deltas=deltas,
        extras=extras,
        metadata={"engine": "exact", "solver": "closed form", "law": law.label},
    )
