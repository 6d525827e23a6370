"""Plain-numpy implementations of the compiled engine's work, for the benchmark's comparison.

Vectorised over robots (and batch members), one Python iteration per sample: the honest
"numpy only" way to write the same sampled-data loop (ideal sensing, the paper's chain).
"""

from __future__ import annotations

import numpy as np

from formtrack.paths import Path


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
