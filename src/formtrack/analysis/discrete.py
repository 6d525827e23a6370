"""The sampled-data closed loop of ``formtrack.sim.sampled`` as a linear recursion (one axis).

At ``t_k = k dt`` the controller measures ``y_k = z(t_k)``, updates every velocity filter
with :func:`formtrack.estimators.filter_step` (``phi_k = (y_k - eta_k) / (tau + dt)``,
``eta_(k+1) = eta_k + dt phi_k``), evaluates the law on ``(y_k, m(t_k), dm(t_k) or phi_m,k,
phi_k)`` and holds the command: ``z_(k+1) = z_k + dt u_k`` (exact for point robots).

Because the estimate is ``(y - eta) / (tau + dt)``, the command is the continuous law with tau
replaced by ``tau' = tau + dt``, and the filter update is that loop's forward-Euler step:

    x_(k+1) = (I + dt A') x_k + dt B' w_k + dt f',      A', B', f' = closed_loop(law(tau'))

with ``w_k = [m(t_k), dm(t_k), d2m(t_k)]`` (the last column of B' is zero). Its eigenvalues are
``1 - k dt`` (n - 1 times), ``1 - km dt`` and ``tau / (tau + dt)`` (once, or n times for
gamma2-approximate), so the loop is stable iff ``dt < 2 / max(k, km)`` for every law, every
n and every tau: the implicit filter never limits the period.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray
from formtrack.analysis.errors import ErrorDynamics, error_dynamics
from formtrack.analysis.frequency import Amplitudes
from formtrack.analysis.spectrum import Mode, closed_form_spectrum
from formtrack.closedloop import LinearLoop, closed_loop
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths import Circle, Path
from formtrack.paths.base import ComplexArray

MapParameter = Literal["k", "km", "tau"]


def sampled_law(law: Law, dt: float) -> Law:
    """The continuous law whose commands equal the sampled ones: tau -> tau + dt."""
    if not law.approximate or law.tau is None:
        return law
    return replace(law, tau=float(law.tau) + float(dt))


@dataclass(frozen=True, eq=False)
class DiscreteLoop:
    """One axis of the sampled loop ``x_(k+1) = Phi x_k + Gamma w_k + f[:, axis]``.

    Attributes
    ----------
    dt : sampling period (s)
    Phi : (s, s), Gamma : (s, 3), f : (s, 2)
    outputs : the error coordinates of the sampled estimates (e_i, and delta_j computed with
        ``phi = (y - eta) / (tau + dt)`` as the engine records them): ``xi_k = T x_k + Tw w_k + h``
    continuous : the continuous loop with tau + dt that the recursion steps
    """

    dt: float
    Phi: FloatArray
    Gamma: FloatArray
    f: FloatArray
    outputs: ErrorDynamics
    continuous: LinearLoop

    @property
    def n_states(self) -> int:
        """Number of states of one axis."""
        return int(self.Phi.shape[0])

    def response(self, x0: npt.ArrayLike, w: npt.ArrayLike) -> FloatArray:
        """States ``x_0 .. x_K`` for inputs ``w_0 .. w_(K-1)``.

        Parameters
        ----------
        x0 : (s, 2) initial state
        w : (K, 3, 2) path jets at ``t_0 .. t_(K-1)``

        Returns
        -------
        x : (K + 1, s, 2)
        """
        ws = np.asarray(w, dtype=np.float64)
        out = np.empty((ws.shape[0] + 1, self.n_states, 2))
        out[0] = x0
        for k in range(ws.shape[0]):
            out[k + 1] = self.Phi @ out[k] + self.Gamma @ ws[k] + self.f
        return out

    def errors(self, x: npt.ArrayLike, w: npt.ArrayLike) -> tuple[FloatArray, FloatArray | None]:
        """Errors ``(..., n, 2)`` and deltas ``(..., n + 1, 2)`` (or None) at states and jets."""
        return self.outputs.to_record(self.outputs.from_loop_state(x, w))


def discrete_loop(formation: Formation, law: Law, dt: float) -> DiscreteLoop:
    """The sampled loop of ``law`` with period ``dt`` (s); see the module docstring."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    lp = sampled_law(law, dt)
    loop = closed_loop(formation, lp)
    eye = np.eye(loop.n_states)
    return DiscreteLoop(
        float(dt), eye + dt * loop.A, dt * loop.B, dt * loop.f, error_dynamics(formation, lp), loop
    )


def discrete_spectrum(formation: Formation, law: Law, dt: float) -> tuple[Mode, ...]:
    """Closed-form eigenvalues of ``Phi``: ``1 + dt l`` for each eigenvalue l of A(tau + dt).

    That is ``1 - k dt``, ``1 - km dt`` and ``tau / (tau + dt)`` with the multiplicities of
    :func:`~formtrack.analysis.spectrum.closed_form_spectrum`.
    """
    return tuple(
        Mode(1.0 + dt * m.value, m.multiplicity, m.origin)
        for m in closed_form_spectrum(formation, sampled_law(law, dt))
    )


def spectral_radius(formation: Formation, law: Law, dt: float) -> float:
    """``max |1 - k dt|, |1 - km dt|, tau / (tau + dt)``: the closed form."""
    return float(max(abs(m.value) for m in discrete_spectrum(formation, law, dt)))


def spectral_radius_numerical(formation: Formation, law: Law, dt: float) -> float:
    """``max |eig(Phi)|`` by ``numpy.linalg.eigvals`` (Jordan blocks perturb it ~eps^(1/p))."""
    Phi = discrete_loop(formation, law, dt).Phi
    return float(np.abs(np.linalg.eigvals(Phi)).max())


def max_stable_dt(formation: Formation, law: Law) -> float:
    """Supremum of the stable sampling periods (s): ``2 / max(k, km)`` (``2 / km`` for n = 1).

    At exactly this period an eigenvalue sits at -1 (and grows polynomially on a Jordan block).
    """
    gains = [float(law.km)] + ([float(law.k)] if formation.n > 1 else [])
    return 2.0 / max(gains)


def max_stable_dt_bisection(
    formation: Formation, law: Law, hi: float | None = None, rtol: float = 1e-9
) -> float:
    """The largest stable period found by bisection on :func:`spectral_radius_numerical`.

    A numerical check of :func:`max_stable_dt`: near the boundary the eigenvalue -1 can be
    defective, so the result carries the ``eps^(1/p)`` perturbation of its Jordan block.

    Parameters
    ----------
    hi : an unstable period to start from; default 10 / min(k, km)
    rtol : relative width of the final bracket
    """
    lo = 0.0
    top = 10.0 / min(float(law.k), float(law.km)) if hi is None else float(hi)
    if _numerically_stable(formation, law, top):
        raise ValueError(f"dt = {top:g} is stable; pass a larger hi")
    while top - lo > rtol * top:
        mid = 0.5 * (lo + top)
        if _numerically_stable(formation, law, mid):
            lo = mid
        else:
            top = mid
    return lo


def _numerically_stable(formation: Formation, law: Law, dt: float) -> bool:
    """Spectral radius < 1, or exactly 1 only because the slowest mode ``1 - rate dt`` rounds
    to 1 (a gain ratio beyond 1/eps, e.g. k = 1e17 with km = 1, or tau = 1e20): without this
    the bisection would shrink towards dt = 0."""
    radius = spectral_radius_numerical(formation, law, dt)
    if radius < 1.0:
        return True
    rates = [float(law.k), float(law.km)]
    if law.approximate and law.tau is not None:
        rates.append(1.0 / (float(law.tau) + dt))
    return radius == 1.0 and 1.0 - min(rates) * dt == 1.0


def stability_map(
    formation: Formation,
    law: Law,
    parameter: MapParameter,
    values: npt.ArrayLike,
    dts: npt.ArrayLike,
    method: Literal["numerical", "closed-form"] = "numerical",
) -> FloatArray:
    """Spectral radius of the sampled loop over a grid, shape ``(V, D)``.

    Parameters
    ----------
    parameter : "k", "km" or "tau", the gain varied along the first axis
    values : (V,) values of that parameter
    dts : (D,) sampling periods (s)
    method : "numerical" (eigenvalues of Phi) or "closed-form" (:func:`spectral_radius`)

    Returns
    -------
    rho : (V, D); the loop is stable where ``rho < 1``
    """
    vals = np.asarray(values, dtype=np.float64)
    periods = np.asarray(dts, dtype=np.float64)
    out = np.empty((vals.size, periods.size))
    for a, v in enumerate(vals):
        if parameter == "k":
            lv = replace(law, k=float(v))
        elif parameter == "km":
            lv = replace(law, km=float(v))
        else:  # tau: no effect on exact velocities
            lv = replace(law, tau=float(v)) if law.approximate else law
        rho = spectral_radius_numerical if method == "numerical" else spectral_radius
        for b, dt in enumerate(periods):
            out[a, b] = rho(formation, lv, float(dt))
    return out


def discrete_transfer(dloop: DiscreteLoop, omegas: npt.ArrayLike) -> ComplexArray:
    """Gains from one axis of m to the sampled error coordinates at ``z = e^{i w dt}``.

    For ``m(t_k) = Re(M e^{i w t_k})`` the steady state is ``xi_k = Re(H M e^{i w t_k})``; see
    :func:`sampled_transfer`.

    Returns
    -------
    H : (q, W) complex
    """
    return sampled_transfer(dloop.outputs, dloop.dt, omegas)


def sampled_transfer(outputs: ErrorDynamics, dt: float, omegas: npt.ArrayLike) -> ComplexArray:
    """The sampled loop's gains in error coordinates, without the loop matrices.

    With ``xi_k = T x_k + Tw w_k + h`` (the error dynamics ``E, F, Tw`` of tau + dt), the
    recursion ``x_(k+1) = (I + dt A) x_k + dt B w_k + dt f`` and the identities ``T A = E T``,
    ``T B = F + E Tw - [0, Tw_m, Tw_dm]`` and ``T f = E h`` give
    ``xi_(k+1) = (I + dt E) xi_k + Tw (w_(k+1) - w_k) + dt F w_k - dt [0, Tw_m, Tw_dm] w_k``.
    For ``w_k = jet e^{i w t_k}``, ``jet = [1, i w, -w^2]``, that is

        H(z) = (z I - I - dt E)^-1 ((z - 1 - i w dt) Tw jet + dt F jet),

    a forward substitution at the shift ``(z - 1) / dt`` (:meth:`ErrorDynamics.resolvent`).

    Parameters
    ----------
    outputs : :func:`~formtrack.analysis.errors.error_dynamics` of :func:`sampled_law`
    dt : sampling period (s)
    omegas : (W,) rad/s

    Returns
    -------
    H : (q, W) complex
    """
    w = np.atleast_1d(np.asarray(omegas, dtype=np.float64))
    z = np.exp(1j * w * dt)
    jets = np.stack([np.ones_like(w), 1j * w, -w * w]).astype(complex)  # (3, W)
    rhs = ((z - 1.0 - 1j * w * dt) / dt)[None, :] * (outputs.Tw @ jets) + outputs.F @ jets
    return outputs.resolvent((z - 1.0) / dt, rhs)


def sampled_circle_amplitudes(
    formation: Formation, law: Law, circle: Circle, dt: float
) -> Amplitudes:
    """Steady ``||e_i(t_k)||`` and ``||delta_j(t_k)||`` of the sampled loop on a circle.

    Constant over the samples, ``R |H_j(e^{i w dt})|``, like the continuous case; with exact
    velocities they are O(dt), not zero (the held feed-forward leaves the circle's chord).
    """
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    outputs = error_dynamics(formation, sampled_law(law, dt))
    H = sampled_transfer(outputs, float(dt), [float(circle.omega)])[:, 0]
    sizes = float(circle.radius) * np.abs(H)
    errors, deltas = outputs.to_record(np.stack([sizes, sizes], axis=-1))
    return Amplitudes(errors[:, 0], None if deltas is None else deltas[:, 0])


def sampled_response(
    formation: Formation, law: Law, path: Path, z0: npt.ArrayLike, dt: float, steps: int
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """The sampled loop run for ``steps`` periods from robot positions ``z0 (n, 2)``.

    Returns
    -------
    x : (steps + 1, s, 2) loop states at t_0 .. t_steps
    errors : (steps + 1, n, 2)
    deltas : (steps + 1, n + 1, 2) or None; the estimates are those computed at each sample
        (the last row uses the filter state reached at t_steps)
    """
    dloop = discrete_loop(formation, law, dt)
    t = np.arange(steps + 1) * dt
    m, dm, ddm = path.jet(t)
    w = np.stack([m, dm, ddm], axis=-2)
    x0 = dloop.continuous.initial_state(np.asarray(z0, dtype=np.float64), m[0], law)
    x = dloop.response(x0, w[:-1])
    errors, deltas = dloop.errors(x, w)
    return x, errors, deltas
