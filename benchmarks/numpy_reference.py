"""Plain-numpy implementations of the compiled engine's work, for the benchmark's comparison.

Vectorised over robots (and batch members), one Python iteration per sample: the honest
"numpy only" way to write the same sampled-data loop (ideal sensing, the paper's chain).
:func:`verify` runs each of them and the engine on a short run and compares the numbers;
``benchmarks/run.py`` aborts before timing anything when they disagree.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from formtrack.paths import Path

#: Agreement asked of the numpy loops and the engine (relative; the sums differ in order, and
#: the unicycle arc is written with numpy's sinc here and with a polynomial sin/cos there).
RTOL = 1e-9


def point_chain(
    z: np.ndarray, c: np.ndarray, path: Path, k: float, km: float, dt: float, steps: int
) -> float:
    """gamma1, exact velocities, point robots ``z (n, 2)`` in place; returns int ||e|| dt."""
    t = np.arange(steps + 1) * dt
    m, dm, _ = path.jet(t)
    e = np.empty_like(z)
    acc, prev = 0.0, 0.0
    for s in range(steps + 1):
        e[:-1] = z[:-1] - (z[1:] + c)
        e[-1] = z[-1] - m[s]
        norm = float(np.sqrt(np.einsum("ij,ij->", e, e)))
        if s:
            acc += 0.5 * dt * (prev + norm)
        prev = norm
        if s < steps:
            u = -k * e
            u[-1] = -km * e[-1]
            u += dm[s]
            z += dt * u
    return acc


def unicycle_chain(
    p: np.ndarray, c: np.ndarray, path: Path, k: float, km: float, l: float, dt: float, steps: int
) -> float:
    """gamma1, exact velocities, unicycles ``p (n, 3)`` in place (exact arc steps)."""
    t = np.arange(steps + 1) * dt
    m, dm, _ = path.jet(t)
    acc, prev = 0.0, 0.0
    for s in range(steps + 1):
        cs, sn = np.cos(p[:, 2]), np.sin(p[:, 2])
        a = np.column_stack([p[:, 0] + l * cs, p[:, 1] + l * sn])
        e = np.empty_like(a)
        e[:-1] = a[:-1] - (a[1:] + c)
        e[-1] = a[-1] - m[s]
        norm = float(np.sqrt(np.einsum("ij,ij->", e, e)))
        if s:
            acc += 0.5 * dt * (prev + norm)
        prev = norm
        if s < steps:
            u = -k * e
            u[-1] = -km * e[-1]
            u += dm[s]
            v = cs * u[:, 0] + sn * u[:, 1]
            w = (-sn * u[:, 0] + cs * u[:, 1]) / l
            half = 0.5 * w * dt
            chord = v * dt * np.sinc(half / np.pi)
            mid = p[:, 2] + half
            p[:, 0] += chord * np.cos(mid)
            p[:, 1] += chord * np.sin(mid)
            p[:, 2] += 2 * half
    return acc


def paper_batch(
    z: np.ndarray, c: np.ndarray, path: Path, k: float, km: float, tau: float, dt: float, steps: int
) -> np.ndarray:
    """gamma1 with approximate velocities for a batch ``z (B, n, 2)``; returns e_tilde (B,)."""
    t = np.arange(steps + 1) * dt
    m, _, _ = path.jet(t)
    eta_m = np.zeros(2)
    acc = np.zeros(z.shape[0])
    prev = np.zeros(z.shape[0])
    e = np.empty_like(z)
    for s in range(steps + 1):
        phi_m = (m[s] - eta_m) / (tau + dt)
        eta_m = eta_m + dt * phi_m
        e[:, :-1] = z[:, :-1] - (z[:, 1:] + c)
        e[:, -1] = z[:, -1] - m[s]
        norm = np.sqrt(np.einsum("bij,bij->b", e, e))
        if s:
            acc += 0.5 * dt * (prev + norm)
        prev = norm
        if s < steps:
            u = -k * e
            u[:, -1] = -km * e[:, -1]
            u += phi_m
            z += dt * u
    return acc / (steps * dt)


def verify(path: Path, offset: np.ndarray, steps: int = 300, dt: float = 0.008) -> list[str]:
    """Run every loop above and the compiled engine on the same short runs; the mismatches.

    Returns an empty list when e_tilde and the final states agree to :data:`RTOL`.
    """
    from formtrack.laws import Law
    from formtrack.models import PointModel, UnicycleModel
    from formtrack.sim.compiled.engine import simulate_batch

    k, km, l, tau, n, B = 1.7, 0.6, 0.15, 0.5, 40, 6
    t_final = steps * dt
    rng = np.random.default_rng(3)
    problems: list[str] = []

    def close(what: str, got: Any, want: Any) -> None:
        got, want = np.asarray(got), np.asarray(want)
        scale = max(1.0, float(np.max(np.abs(want))))
        if got.shape != want.shape or not np.allclose(got, want, rtol=RTOL, atol=RTOL * scale):
            worst = float(np.max(np.abs(got - want))) if got.shape == want.shape else np.nan
            problems.append(f"{what}: numpy and the engine differ (max |diff| {worst:.3g})")

    g1 = Law("gamma1", "exact", k=k, km=km)
    for unicycle in (False, True):
        x0 = np.column_stack(
            [rng.normal(0, 1, (n, 2)), rng.uniform(-3, 3, n)][: 2 if unicycle else 1]
        )
        x0 = x0 if unicycle else x0[:, :2]
        model = UnicycleModel(l) if unicycle else PointModel()
        r = simulate_batch(offset, path, g1, x0, t_final, dt, models=model)
        x = x0.copy()
        if unicycle:
            acc = unicycle_chain(x, offset, path, k, km, l, dt, steps)
        else:
            acc = point_chain(x, offset, path, k, km, dt, steps)
        name = "unicycle_chain" if unicycle else "point_chain"
        close(f"{name} e_tilde", acc / t_final, r.e_tilde[0])
        close(f"{name} final states", x, r.final_states[0])
    z0 = rng.normal(0, 1, (B, 3, 2))
    c = rng.normal(0, 1, (2, 2))
    paper = Law("gamma1", "approximate", k=k, km=km, tau=tau)
    r = simulate_batch(c, path, paper, z0, t_final, dt)
    z = z0.copy()
    close("paper_batch e_tilde", paper_batch(z, c, path, k, km, tau, dt, steps), r.e_tilde)
    close("paper_batch final states", z, r.final_states)
    return problems
