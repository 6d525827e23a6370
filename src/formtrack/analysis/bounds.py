"""Ultimate bounds of the errors from bounds on the path's velocity and acceleration, eq. (27).

The error dynamics are a stable linear filter of dm/dt (only without feed-forward) and of
d2m/dt2, the same scalar filter on both axes. With ``h_j`` the impulse response from an input
to the error state j and ``||.||`` the Euclidean norm in the plane,

    limsup ||xi_j(t)|| <= ||h_j^dm||_1 sup ||dm/dt|| + ||h_j^ddm||_1 sup ||d2m/dt2||

(Young's inequality). For delta_(n+1), ``h = -exp(-t/tau)``, whose L1 norm is tau: this is the
bound (27), ``|delta_(n+1)| <= tau sup |d2m/dt2|``, as an ultimate bound (the paper writes
it pointwise in t, which holds only when |d2m/dt2| is constant, e.g. on a circle). For gamma1
every impulse response is a chain of positive first-order lags, so ``||h||_1`` is the DC gain:
``||e_i|| <= tau A / k`` for the followers and ``tau A / km`` for the leader.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from formtrack._types import FloatArray
from formtrack.analysis.errors import ErrorDynamics, error_dynamics
from formtrack.analysis.frequency import Amplitudes, common_period
from formtrack.analysis.spectrum import decay_envelope
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths import Path

#: Samples per horizon (or per period) when a path's extremes are found by sampling.
EXTREMES_SAMPLES = 20_001
#: Trapezoid steps per stretch when integrating |impulse response|.
POINTS_PER_STRETCH = 1500


def path_extremes(path: Path, t_final: float) -> tuple[float, float]:
    """``sup ||dm/dt||`` (m/s) and ``sup ||d2m/dt2||`` (m/s^2) of a path, by sampling.

    A poly-harmonic path (circle, line, lemniscate) is sampled over one common period of its
    harmonics (its norms repeat; a line is exact); any other path over ``[0, t_final]`` with
    ``EXTREMES_SAMPLES`` points plus its knots, if it has ``times`` (waypoint splines, whose
    acceleration is piecewise linear between knots).
    """
    h = path.harmonics()
    span = float(t_final)
    extra = np.zeros(0)
    if h is not None:
        if h.omegas.size == 0:
            return float(np.linalg.norm(h.slope)), 0.0
        period = common_period(h.omegas)
        if period is not None:
            span = period
    knots = getattr(path, "times", None)
    if knots is not None:
        extra = np.asarray(knots, dtype=np.float64)
        extra = extra[(extra >= 0.0) & (extra <= span)]
    t = np.concatenate([np.linspace(0.0, span, EXTREMES_SAMPLES), extra])
    _, dm, ddm = path.jet(t)
    return float(np.linalg.norm(dm, axis=-1).max()), float(np.linalg.norm(ddm, axis=-1).max())


def impulse_l1_norms(dyn: ErrorDynamics, formation: Formation, law: Law) -> FloatArray:
    """``(q, 2)`` L1 norms of the impulse responses from dm/dt and d2m/dt2 to each error state.

    ``h(t) = e^{E t} F`` is stepped exactly on stretches of doubling length from
    ``0.05 / fastest rate`` out past ``t_end``, where the slowest mode ``t^p e^{-rate t}`` has
    decayed by about 1e-13, with ``POINTS_PER_STRETCH`` steps each, and ``|h|`` is
    integrated by the trapezoidal rule (relative error ~1e-6).
    """
    cols = dyn.F[:, 1:]
    if not np.any(cols):
        return np.zeros((dyn.size, 2))
    rate, p = decay_envelope(formation, law)
    fastest = float(np.abs(np.diag(dyn.E)).max())
    t_end = (30.0 + 4.0 * p * (1.0 + np.log1p(p))) / rate
    # stretches [0, a], [a, 2a], [2a, 4a], ...: the step doubles from the second one on, so
    # its exponential is the square of the previous one (one expm in all)
    step = 0.05 / fastest / POINTS_PER_STRETCH
    E_step = expm(dyn.E * step)
    total = np.zeros_like(cols)
    x = cols.copy()
    reached, first = 0.0, True
    while reached < t_end:
        h = _orbit(E_step, x, POINTS_PER_STRETCH)  # (N + 1, q, 2)
        total += np.trapezoid(np.abs(h), dx=step, axis=0)
        x = h[-1]
        reached += step * POINTS_PER_STRETCH
        if not first:
            step, E_step = 2.0 * step, E_step @ E_step
        first = False
    out: FloatArray = total
    return out


def _orbit(M: FloatArray, x: FloatArray, count: int) -> FloatArray:
    """``M^j x`` for ``j = 0 .. count``, shape ``(count + 1, *x.shape)``, by doubling."""
    block = x[None]
    power = M
    while block.shape[0] < count + 1:
        block = np.concatenate([block, np.matmul(power, block)])
        power = power @ power
    out: FloatArray = block[: count + 1]
    return out


def ultimate_bounds(
    formation: Formation, law: Law, speed_max: float, accel_max: float
) -> Amplitudes:
    """Ultimate bounds on ``||e_i||`` (m) and ``||delta_j||`` (m/s) for any path with
    ``sup ||dm/dt|| <= speed_max`` and ``sup ||d2m/dt2|| <= accel_max``.

    Exact laws with feed-forward have zero bounds (Proposition 1); the bound of delta_(n+1) is
    ``tau accel_max``, eq. (27).
    """
    dyn = error_dynamics(formation, law)
    l1 = impulse_l1_norms(dyn, formation, law)
    sizes = l1[:, 0] * speed_max + l1[:, 1] * accel_max
    errors, deltas = dyn.to_record(np.stack([sizes, sizes], axis=-1))
    return Amplitudes(errors[:, 0], None if deltas is None else deltas[:, 0])


def delta_bound(law: Law, accel_max: float) -> float | None:
    """The bound (27): ``tau sup ||d2m/dt2||`` (m/s); None for exact velocities."""
    if not law.approximate or law.tau is None:
        return None
    return float(law.tau) * float(accel_max)
