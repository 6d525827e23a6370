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

The L1 norms are integrated exactly up to :data:`L1_EXACT_MAX_STATES` states (dense); a longer
chain keeps that for the robots near the leader and bounds the deeper ones link block by link
block (:func:`link_power_l1`, ``docs/analysis.md``, "Large chains").
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from formtrack._types import FloatArray
from formtrack.analysis.errors import ErrorDynamics, error_dynamics
from formtrack.analysis.frequency import Amplitudes, common_period
from formtrack.analysis.spectrum import decay_envelope
from formtrack.analysis.tree import ancestors, depths, top
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths import Path

#: Samples per horizon (or per period) when a path's extremes are found by sampling.
EXTREMES_SAMPLES = 20_001
#: Trapezoid steps per stretch when integrating |impulse response|.
POINTS_PER_STRETCH = 1500
#: Largest error system whose impulse responses :func:`ultimate_bounds` integrates whole.
L1_EXACT_MAX_STATES = 256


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
            return float(np.hypot(*h.slope)), 0.0
        period = common_period(h.omegas)
        if period is not None:
            span = period
    knots = getattr(path, "times", None)
    if knots is not None:
        extra = np.asarray(knots, dtype=np.float64)
        extra = extra[(extra >= 0.0) & (extra <= span)]
    t = np.concatenate([np.linspace(0.0, span, EXTREMES_SAMPLES), extra])
    with np.errstate(over="ignore", invalid="ignore"):  # a path may leave the float range
        _, dm, ddm = path.jet(t)
        speed, accel = np.hypot(dm[..., 0], dm[..., 1]), np.hypot(ddm[..., 0], ddm[..., 1])
    return float(speed.max()), float(accel.max())


def impulse_l1_norms(dyn: ErrorDynamics, formation: Formation, law: Law) -> FloatArray:
    """``(q, 2)`` L1 norms of the impulse responses from dm/dt and d2m/dt2 to each error state.

    ``h(t) = e^{E t} F`` is stepped exactly on stretches of doubling length from
    ``0.05 / fastest rate`` out past ``t_end``, where the slowest mode ``t^p e^{-rate t}`` has
    decayed by about 1e-13, with ``POINTS_PER_STRETCH`` steps each, and ``|h|`` is
    integrated by the trapezoidal rule (relative error ~1e-6). Dense: ``O(q^2)`` per step.
    """
    cols = dyn.F[:, 1:]
    out = np.zeros((dyn.size, 2))
    used = np.flatnonzero(np.any(cols, axis=0))
    if not used.size:
        return out
    rate, p = decay_envelope(formation, law)
    # in the triangular order E is lower triangular, and so is every e^{E t}
    order = dyn.order
    out[np.ix_(order, used)] = _impulse_l1(dyn.lower.toarray(), cols[np.ix_(order, used)], rate, p)
    return out


def _impulse_l1(
    A: FloatArray, B: FloatArray, rate: float, p: int, C: FloatArray | None = None
) -> FloatArray:
    """``(r, m)`` L1 norms of the impulse responses ``C e^{A t} B`` (``C`` = I by default) of a
    stable system whose slowest mode is ``t^p e^{-rate t}``; ``A`` lower triangular."""
    fastest = float(np.abs(np.diag(A)).max())
    t_end = (30.0 + 4.0 * p * (1.0 + np.log1p(p))) / rate
    # stretches [0, a], [a, 2a], [2a, 4a], ...: the step doubles from the second one on, so
    # its exponential is the square of the previous one (one expm in all); squares[j] is
    # e^{A step0 2^j}, shared by the stretches
    step = 0.05 / fastest / POINTS_PER_STRETCH
    squares = [_flush(np.tril(expm(A * step)))]
    total = np.zeros((A.shape[0] if C is None else C.shape[0], B.shape[1]))
    x = B.copy()
    reached, level = 0.0, 0
    while reached < t_end:
        h = _orbit(squares, level, x, POINTS_PER_STRETCH)  # (N + 1, q, m)
        y = h if C is None else np.einsum("rq,tqm->trm", C, h)
        total += np.trapezoid(np.abs(y), dx=step, axis=0)
        x = h[-1]
        reached += step * POINTS_PER_STRETCH
        if reached > step * POINTS_PER_STRETCH:  # from the second stretch on
            step, level = 2.0 * step, level + 1
    return total


def _orbit(squares: list[FloatArray], level: int, x: FloatArray, count: int) -> FloatArray:
    """``M^j x`` for ``j = 0 .. count`` with ``M = squares[level]``, shape
    ``(count + 1, *x.shape)``, by doubling: each doubling is one matrix product with all the
    powers so far side by side (BLAS-3). ``squares[j]`` is ``squares[0]^(2^j)``; missing ones
    are appended."""
    q = x.shape[0]
    have = x.reshape(q, 1, -1)  # have[:, j] = M^j x
    j = level
    while have.shape[1] < count + 1:
        while len(squares) <= j:
            squares.append(_flush(np.tril(squares[-1] @ squares[-1])))
        new = _flush(squares[j] @ have.reshape(q, -1)).reshape(have.shape)
        have = np.concatenate([have, new], axis=1)
        j += 1
    out: FloatArray = np.moveaxis(have[:, : count + 1], 1, 0).reshape(count + 1, *x.shape)
    return out


def _flush(a: FloatArray) -> FloatArray:
    """Zero the entries below ``1e-150`` of the largest. The far corners of ``e^{E t}`` and
    long-decayed responses are tiny, their products subnormal, and subnormal arithmetic makes
    the matrix products ten times slower; what is dropped is far below the 1e-6 of the
    trapezoidal rule."""
    top = float(np.abs(a).max(initial=0.0))
    out: FloatArray = np.where(np.abs(a) < 1e-150 * top, 0.0, a)
    return out


def link_power_l1(law: Law, links: int) -> float:
    """``||l^{*links}||_1``: the L1 norm of the impulse response of ``L(s)^links``.

    ``L = k / (s + k)`` (gamma1, none) is a positive lag, so the norm is its DC gain, 1;
    exact gamma2's link is 0. Gamma2-approximate's
    ``T(s) = 1 / (1 + tau s) * ((1 + tau k) - tau k^2 / (s + k))`` has an impulse response that
    changes sign: a cascade of ``links`` such stages (lower triangular, states ``a, b`` with
    ``a' = (u - a) / tau``, ``b' = a - k b``, output ``(1 + tau k) a - tau k^2 b``) is
    integrated like :func:`impulse_l1_norms`. By Young's inequality ``||l^{*j}||_1^(1/j)``
    decreases towards ``max_w |T(i w)|`` as j grows (1.0394 for j = 76 against 1.0354 with
    k = 1, tau = 0.05).
    """
    if law.name != "gamma2":
        return 1.0
    if not law.approximate:
        return 0.0
    k, tau = float(law.k), float(law.tau or np.nan)
    out_row = np.array([1.0 + tau * k, -tau * k * k])
    size = 2 * links
    A = np.zeros((size, size))
    for j in range(links):
        A[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = [[-1.0 / tau, 0.0], [1.0, -k]]
        if j:
            A[2 * j, 2 * j - 2 : 2 * j] = out_row / tau  # stage j's input: the last output
    B = np.zeros((size, 1))
    B[0, 0] = 1.0 / tau
    C = np.zeros((1, size))
    C[0, -2:] = out_row
    # eigenvalues -k and -1/tau, each a Jordan block of size links (2 links if they coincide)
    return float(_impulse_l1(A, B, min(k, 1.0 / tau), 2 * links - 1, C)[0, 0])


def _l1_norms(formation: Formation, law: Law, dyn: ErrorDynamics) -> FloatArray:
    """``(q, 2)`` L1 norms, or bounds on them, for :func:`ultimate_bounds`.

    Up to :data:`L1_EXACT_MAX_STATES` states: :func:`impulse_l1_norms`. Beyond: the robots
    within D links of the leader exactly (their block of the error dynamics, on its own),
    the deeper ones by ``||h_d||_1 <= ||l^{*J}||_1^b ||h_(d - bJ)||_1`` with ``J = D - 1`` and
    b the fewest blocks that reach depth D: ``e_i = L^J e_a`` for the ancestor a J links up
    (:mod:`formtrack.analysis.links`), and Young's inequality. Exact for gamma1 and the law
    without feed-forward's dm/dt input (positive lags); an over-estimate for gamma2.
    """
    if dyn.size <= L1_EXACT_MAX_STATES or not np.any(dyn.F[:, 1:]):
        return impulse_l1_norms(dyn, formation, law)
    depth = depths(formation)
    counts = np.cumsum(np.bincount(depth))  # robots within d links, d = 0, 1, ..
    fits = np.flatnonzero(2 * counts + 1 <= L1_EXACT_MAX_STATES)  # states of depth <= d
    D = int(fits[-1]) - 1 if fits.size else 0
    if D < 2:
        raise ValueError(
            f"ultimate bounds of a formation with {counts[min(3, counts.size - 1)]} robots "
            f"within 3 links of the leader are not available ({dyn.size} states; at most "
            f"{L1_EXACT_MAX_STATES} are integrated exactly)"
        )
    sub, rows = top(formation, D + 1)
    sub_dyn = error_dynamics(sub, law)
    exact = impulse_l1_norms(sub_dyn, sub, law)  # (q_sub, 2)
    J = D - 1
    with np.errstate(over="ignore"):
        blocks = np.where(depth > D, -((D - depth) // J), 0)  # ceil((d - D) / J)
        factor = link_power_l1(law, J) ** blocks
    base = ancestors(formation, blocks * J)
    position = np.full(formation.n, -1, dtype=np.int64)
    position[rows] = np.arange(rows.size)
    pos = position[base]
    out = np.zeros((dyn.size, 2))
    with np.errstate(over="ignore", invalid="ignore"):
        out[: formation.n] = factor[:, None] * exact[pos]
        est = np.flatnonzero(law.estimated_robots(formation))
        if est.size:
            sub_rank = np.full(sub.n, -1, dtype=np.int64)
            sub_est = np.flatnonzero(law.estimated_robots(sub))
            sub_rank[sub_est] = sub.n + np.arange(sub_est.size)
            out[formation.n : formation.n + est.size] = (
                factor[est, None] * exact[sub_rank[pos[est]]]
            )
    if law.approximate:
        out[-1] = exact[-1]  # delta_(n+1): the path filter, the same in the top block
    return out


def ultimate_bounds(
    formation: Formation, law: Law, speed_max: float, accel_max: float
) -> Amplitudes:
    """Ultimate bounds on ``||e_i||`` (m) and ``||delta_j||`` (m/s) for any path with
    ``sup ||dm/dt|| <= speed_max`` and ``sup ||d2m/dt2|| <= accel_max``.

    Exact laws with feed-forward have zero bounds (Proposition 1); the bound of delta_(n+1) is
    ``tau accel_max``, eq. (27). Above :data:`L1_EXACT_MAX_STATES` states the robots deeper
    than the exactly integrated top block get the (valid, for gamma2 looser) bound of
    :func:`_l1_norms`; values beyond the float range come out inf.
    """
    dyn = error_dynamics(formation, law)
    l1 = _l1_norms(formation, law, dyn)
    with np.errstate(invalid="ignore", over="ignore"):
        sizes = l1[:, 0] * speed_max + l1[:, 1] * accel_max
    errors, deltas = dyn.to_record(np.stack([sizes, sizes], axis=-1))
    return Amplitudes(errors[:, 0], None if deltas is None else deltas[:, 0])


def delta_bound(law: Law, accel_max: float) -> float | None:
    """The bound (27): ``tau sup ||d2m/dt2||`` (m/s); None for exact velocities."""
    if not law.approximate or law.tau is None:
        return None
    return float(law.tau) * float(accel_max)
