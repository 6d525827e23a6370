"""Frequency responses of the error dynamics and steady states for poly-harmonic paths.

The errors are driven by the path only (the offsets' forcing cancels in e), so per axis

    Xi(s) = H(s) m(s),    H(s) = (s I - E)^-1 (F_0 + s F_1 + s^2 F_2)

with E, F of :func:`formtrack.analysis.errors.error_dynamics` (``F_0 = 0``). For a circle
``m = c + R [cos(w t + p), sin(w t + p)]`` both axes carry the same scalar response a quarter
period apart, so every ``||e_i(t)||`` and ``||delta_j(t)||`` settles to the constant
``R |H_j(i w)|``. For a general poly-harmonic path (line, lemniscate) the steady state is
``xi_ss(t) = -E^-1 F_1 v + Re sum_k X_k exp(i w_k t)``, ``X_k = H(i w_k) M_k``.

Every ``(s I - E)^-1`` is a forward substitution in the triangular order
(:meth:`~formtrack.analysis.errors.ErrorDynamics.resolvent`), ``O(q)`` on a chain.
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

#: Largest ``q * samples`` sampled by :meth:`SteadyState.peaks` at its requested resolution.
PEAK_BUDGET = 2**26
#: Fewest samples per cycle of the fastest harmonic of ``||xi(t)||^2``.
PEAK_SAMPLES_PER_CYCLE = 16
#: Samples times states per chunk of :meth:`SteadyState.peaks` (bounds its memory).
PEAK_CHUNK = 2**21
#: Newton steps that polish each sampled maximum.
PEAK_NEWTON_STEPS = 4
#: Sampled local maxima polished per state (near-equal maxima, e.g. of a figure-eight).
PEAK_CANDIDATES = 3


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
    """``H(s)`` of :func:`frequency_response` at complex points ``s (W,)``, shape ``(q, W)``.

    One forward substitution per point (:meth:`ErrorDynamics.resolvent`), ``O(q)`` on a chain.
    """
    ss = np.atleast_1d(np.asarray(s, dtype=np.complex128))
    rhs = dyn.F[:, :1] + ss[None, :] * dyn.F[:, 1:2] + (ss * ss)[None, :] * dyn.F[:, 2:3]
    return dyn.resolvent(ss, rhs)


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

        A single harmonic around zero (a circle, an ellipse) is exact: the largest singular
        value of ``[Re X, Im X]``. Several harmonics are sampled over the common period
        (``samples`` points, fewer when ``q * samples`` exceeds :data:`PEAK_BUDGET`, but at
        least :data:`PEAK_SAMPLES_PER_CYCLE` per cycle of the fastest harmonic of
        ``||xi||^2``), in chunks of states, and the :data:`PEAK_CANDIDATES` largest sampled
        local maxima of each state are polished by Newton steps on ``||xi(t)||^2``.
        Incommensurate harmonics give the triangle bound ``||constant|| + sum_k
        ||amplitude_k||`` instead.
        """
        T = self.period()
        if T is None:
            waves = _norm(np.abs(self.amplitudes)).sum(axis=0)  # (q,)
            sizes = _norm(self.constant) + waves
        elif T == 0.0:
            sizes = _norm(self.constant)
        elif self.omegas.size == 1 and not np.any(self.constant):
            sizes = _ellipse_radius(self.amplitudes[0])
        else:
            sizes = self._sampled_peaks(T, samples)
        return self._split(sizes)

    def _grid(self, t: FloatArray, rows: slice) -> FloatArray:
        """``xi(t)`` of ``rows`` at the times ``t (T,)``, shape ``(T, r, 2)``."""
        phase = np.exp(1j * self.omegas[None, :] * t[:, None])  # (T, K)
        wave = np.real(np.einsum("tk,kqa->tqa", phase, self.amplitudes[:, rows]))
        out: FloatArray = self.constant[rows] + wave
        return out

    def _pointwise(self, t: FloatArray, derivative: int) -> FloatArray:
        """``d^j/dt^j xi_i(t_i)``, one time per state, shape ``(q, 2)``."""
        factor = (1j * self.omegas) ** derivative  # (K,)
        phase = np.exp(1j * self.omegas[:, None] * t[None, :]) * factor[:, None]  # (K, q)
        out: FloatArray = np.real(np.einsum("kq,kqa->qa", phase, self.amplitudes))
        return out + self.constant if derivative == 0 else out

    def _sampled_peaks(self, period: float, samples: int) -> FloatArray:
        q = self.amplitudes.shape[1]
        cycles = round(2.0 * float(np.abs(self.omegas).max()) * period / (2.0 * np.pi))
        count = max(min(samples, PEAK_BUDGET // max(q, 1)), PEAK_SAMPLES_PER_CYCLE * cycles)
        t = np.linspace(0.0, period, count, endpoint=False)
        best = np.empty(q)
        at = np.empty((PEAK_CANDIDATES, q))
        chunk = max(1, PEAK_CHUNK // count)
        for a in range(0, q, chunk):
            rows = slice(a, min(a + chunk, q))
            norms = _norm(self._grid(t, rows))  # (T, r)
            best[rows] = norms.max(axis=0)
            # the largest local maxima of the samples (the circle of samples wraps around)
            local = (norms >= np.roll(norms, 1, axis=0)) & (norms >= np.roll(norms, -1, axis=0))
            ranked = np.argsort(np.where(local, -norms, np.inf), axis=0)
            at[:, rows] = t[ranked[: min(PEAK_CANDIDATES, count)]]
        # Newton on f(t) = ||xi(t)||^2 from each candidate: f' = 2 xi.xi',
        # f'' = 2 (xi'.xi' + xi.xi''); kept only where it climbs, within one sample spacing
        spacing = period / count
        out: FloatArray = best
        with np.errstate(all="ignore"):  # NaN steps (beyond the float range) keep the sample
            for start in at:
                t_new = start.copy()
                for _ in range(PEAK_NEWTON_STEPS):
                    x, dx, ddx = (self._pointwise(t_new, j) for j in range(3))
                    f1 = np.sum(x * dx, axis=-1)
                    f2 = np.sum(dx * dx + x * ddx, axis=-1)
                    step = np.where(f2 < 0.0, -f1 / np.where(f2 < 0.0, f2, -1.0), 0.0)
                    t_new = start + np.clip(t_new + np.nan_to_num(step) - start, -spacing, spacing)
                out = np.fmax(out, _norm(self._pointwise(t_new, 0)))
        return out

    def _split(self, sizes: FloatArray) -> Amplitudes:
        dyn = self.dynamics
        errors, deltas = dyn.to_record(np.stack([sizes, sizes], axis=-1))
        return Amplitudes(errors[:, 0], None if deltas is None else deltas[:, 0])


def _norm(x: FloatArray) -> FloatArray:
    """Euclidean norms of the planar vectors ``x (..., 2)``, without overflow (hypot)."""
    out: FloatArray = np.hypot(x[..., 0], x[..., 1])
    return out


def _ellipse_radius(amplitude: ComplexArray) -> FloatArray:
    """``(q,)`` ``max_t ||Re(X e^{i w t})||`` for ``X (q, 2)``: the largest singular value of
    the 2 x 2 matrix ``[Re X, Im X]``."""
    scale = np.abs(amplitude).max(axis=-1)  # scaled, so that squares cannot overflow
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = amplitude / np.where(scale > 0.0, scale, 1.0)[:, None]
    a, b = np.real(unit), np.imag(unit)
    fro2 = np.sum(a * a + b * b, axis=-1)
    det = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    sigma = np.sqrt(0.5 * (fro2 + np.sqrt(np.maximum(fro2 * fro2 - 4 * det * det, 0.0))))
    with np.errstate(invalid="ignore", over="ignore"):
        out: FloatArray = scale * sigma
    return out


def steady_state(formation: Formation, law: Law, harmonics: PolyHarmonic) -> SteadyState:
    """The particular (steady-state) solution of the error dynamics for a poly-harmonic path.

    Parameters
    ----------
    formation, law : the system
    harmonics : the path, ``m = constant + slope t + Re sum_k M_k e^{i w_k t}``
    """
    dyn = error_dynamics(formation, law)
    forcing = np.outer(dyn.F[:, 1], harmonics.slope)
    constant = np.zeros((dyn.size, 2))
    if np.any(forcing):  # -E^-1 F_1 v: the resolvent at s = 0
        constant = np.real(dyn.resolvent(np.zeros(2), forcing))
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
