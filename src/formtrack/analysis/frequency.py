"""Frequency responses of the error dynamics and steady states for poly-harmonic paths.

The errors are driven by the path only (the offsets' forcing cancels in e), so per axis

    Xi(s) = H(s) m(s),    H(s) = (s I - E)^-1 (F_0 + s F_1 + s^2 F_2)

with E, F of :func:`formtrack.analysis.errors.error_dynamics` (``F_0 = 0``). For a circle
``m = c + R [cos(w t + p), sin(w t + p)]`` both axes carry the same scalar response a quarter
period apart, so every ``||e_i(t)||`` and ``||delta_j(t)||`` settles to the constant
``R |H_j(i w)|``. For a general poly-harmonic path (line, lemniscate) the steady state is
``xi_ss(t) = -E^-1 F_1 v + Re sum_k X_k exp(i w_k t)``, ``X_k = H(i w_k) M_k``.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray
from formtrack.analysis.errors import ErrorDynamics, error_dynamics
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths import Circle, PolyHarmonic
from formtrack.paths.base import ComplexArray


@dataclass(frozen=True, eq=False)
class FrequencyResponse:
    """The complex gains from one axis of m to every error state.

    Attributes
    ----------
    omegas : (W,) angular frequencies, rad/s
    gains : (q, W) complex; ``gains[j, l] = H_j(i omegas[l])`` (e in m per m, delta in m/s per m)
    labels : (q,) names, ``e1 .. en, delta.. `` as in :class:`ErrorDynamics`
    """

    omegas: FloatArray
    gains: ComplexArray
    labels: tuple[str, ...]

    def __getitem__(self, label: str) -> ComplexArray:
        """The gains of one output over frequency, shape ``(W,)``."""
        if label not in self.labels:
            raise KeyError(f"no output {label!r}; expected one of {', '.join(self.labels)}")
        out: ComplexArray = self.gains[self.labels.index(label)]
        return out


def common_period(omegas: npt.ArrayLike) -> float | None:
    """The common period (s) of harmonics at ``omegas`` (rad/s).

    0 for no harmonics; None when some ratio is not a fraction with denominator <= 64.
    """
    w = np.abs(np.atleast_1d(np.asarray(omegas, dtype=np.float64)))
    if w.size == 0:
        return 0.0
    base = float(w.min())
    x = w / base
    ratios = [Fraction(float(r)).limit_denominator(64) for r in x]
    if any(abs(float(r) - xi) > 1e-9 * xi for r, xi in zip(ratios, x, strict=True)):
        return None
    lcm_den = int(np.lcm.reduce([r.denominator for r in ratios]))
    return 2.0 * np.pi * lcm_den / base


def transfer(dyn: ErrorDynamics, s: npt.ArrayLike) -> ComplexArray:
    """``H(s)`` of :func:`frequency_response` at complex points ``s (W,)``, shape ``(q, W)``."""
    ss = np.atleast_1d(np.asarray(s, dtype=np.complex128))
    q = dyn.size
    out = np.empty((q, ss.size), dtype=np.complex128)
    eye = np.eye(q)
    for j, sj in enumerate(ss):
        rhs = dyn.F[:, 0] + sj * dyn.F[:, 1] + sj * sj * dyn.F[:, 2]
        out[:, j] = np.linalg.solve(sj * eye - dyn.E, rhs)
    return out


def frequency_response(formation: Formation, law: Law, omegas: npt.ArrayLike) -> FrequencyResponse:
    """Gains from the path (one axis) to every e_i and delta_j at ``s = i omega``.

    Parameters
    ----------
    formation, law : the system
    omegas : (W,) angular frequencies, rad/s
    """
    w = np.atleast_1d(np.asarray(omegas, dtype=np.float64))
    dyn = error_dynamics(formation, law)
    return FrequencyResponse(w, transfer(dyn, 1j * w), dyn.labels)


@dataclass(frozen=True, eq=False)
class Amplitudes:
    """Per-robot sizes of the errors, in the ``Trajectory`` layout.

    Attributes
    ----------
    errors : (n,) float array; a size of ``||e_i||`` (m)
    deltas : (n + 1,) float array or None; a size of ``||delta_j||`` (m/s) in column ``j - 1``,
        NaN where the law estimates nothing; None for exact velocities
    """

    errors: FloatArray
    deltas: FloatArray | None


@dataclass(frozen=True, eq=False)
class SteadyState:
    """The periodic steady state ``xi_ss(t) = constant + Re sum_k amplitudes[k] e^{i w_k t}``.

    Attributes
    ----------
    dynamics : the error dynamics it belongs to
    constant : (q, 2) float array
    omegas : (K,) float array, rad/s
    amplitudes : (K, q, 2) complex array
    """

    dynamics: ErrorDynamics
    constant: FloatArray
    omegas: FloatArray
    amplitudes: ComplexArray

    def at(self, t: npt.ArrayLike) -> FloatArray:
        """Error states on the steady state at times ``t (T,)``, shape ``(T, q, 2)``."""
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        phase = np.exp(1j * self.omegas[None, :] * tt[:, None])  # (T, K)
        wave = np.einsum("tk,kqa->tqa", phase, self.amplitudes)
        out: FloatArray = self.constant + np.real(wave)
        return out

    def period(self) -> float | None:
        """The common period (s) of the harmonics, 0 for none, None when incommensurate."""
        return common_period(self.omegas)

    def peaks(self, samples: int = 4096) -> Amplitudes:
        """``max_t ||e_i(t)||`` and ``max_t ||delta_j(t)||`` over one period.

        A single harmonic (a circle) has constant norms, computed exactly; several harmonics
        are sampled over the common period. Incommensurate harmonics give the triangle bound
        ``||constant|| + sum_k ||amplitude_k||`` instead.
        """
        T = self.period()
        if T is None:
            waves = np.linalg.norm(np.abs(self.amplitudes), axis=-1).sum(axis=0)  # (q,)
            sizes = np.linalg.norm(self.constant, axis=-1) + waves
            return self._split(sizes)
        t = np.linspace(0.0, T, samples, endpoint=False) if T > 0 else np.zeros(1)
        norms = np.linalg.norm(self.at(t), axis=-1)  # (T, q)
        return self._split(norms.max(axis=0))

    def _split(self, sizes: FloatArray) -> Amplitudes:
        dyn = self.dynamics
        errors, deltas = dyn.to_record(np.stack([sizes, sizes], axis=-1))
        return Amplitudes(errors[:, 0], None if deltas is None else deltas[:, 0])


def steady_state(formation: Formation, law: Law, harmonics: PolyHarmonic) -> SteadyState:
    """The particular (steady-state) solution of the error dynamics for a poly-harmonic path.

    Parameters
    ----------
    formation, law : the system
    harmonics : the path, ``m = constant + slope t + Re sum_k M_k e^{i w_k t}``
    """
    dyn = error_dynamics(formation, law)
    forcing = np.outer(dyn.F[:, 1], harmonics.slope)
    constant = np.asarray(-np.linalg.solve(dyn.E, forcing), dtype=np.float64)
    if np.any(dyn.F[:, 0]):
        raise ValueError("the error dynamics must not depend on m itself")
    H = transfer(dyn, 1j * harmonics.omegas)  # (q, K)
    amplitudes = np.einsum("qk,ka->kqa", H, harmonics.amplitudes)
    return SteadyState(dyn, constant, harmonics.omegas.copy(), amplitudes)


def circle_amplitudes(formation: Formation, law: Law, circle: Circle) -> Amplitudes:
    """Steady-state ``||e_i||`` and ``||delta_j||`` on a circle: ``R |H_j(i omega)|`` (constant).

    Parameters
    ----------
    circle : radius R (m), angular rate omega (rad/s)
    """
    dyn = error_dynamics(formation, law)
    sizes = float(circle.radius) * np.abs(transfer(dyn, 1j * float(circle.omega))[:, 0])
    errors, deltas = dyn.to_record(np.stack([sizes, sizes], axis=-1))
    return Amplitudes(errors[:, 0], None if deltas is None else deltas[:, 0])


def leader_delta_amplitude(law: Law, circle: Circle) -> float | None:
    """The steady ``||delta_(n+1)||`` on a circle, ``tau R w^2 / sqrt(1 + tau^2 w^2)``.

    From ``delta_(n+1) = (s / (tau s + 1) - s) m = -tau s^2 / (tau s + 1) m``; compare the bound
    (27), ``tau R w^2``. None for exact velocities.
    """
    if not law.approximate or law.tau is None:
        return None
    tau, R, w = float(law.tau), float(circle.radius), float(circle.omega)
    return tau * R * w * w / float(np.sqrt(1.0 + (tau * w) ** 2))
