"""Velocity estimation from positions by the filter g(s) = s / (tau s + 1), eqs. (11)-(16).

The filter is realised by its state eta (eq. (14)): ``d eta/dt = (x - eta) / tau`` and the
estimate is ``phi = (x - eta) / tau``, so ``d eta/dt = phi``. (Eq. (16) prints
``d phi/dt = (z - eta) / tau``, i.e. the same right-hand side as eta; the derivation above it
gives ``phi = (z - eta) / tau`` as an output, not a state; see ``docs/paper-deviations.md``.)
"""

from __future__ import annotations

from typing import Literal, TypeVar

import numpy as np
import numpy.typing as npt

from formtrack._types import BoolArray, FloatArray
from formtrack.formation import Formation

FilterInit = Literal["zero", "measured"]
#: A float or an array of them: the element-wise rules below take either.
Value = TypeVar("Value", float, FloatArray)


def filter_update(eta: Value, signal: Value, dt: float, tau: float) -> tuple[Value, Value]:
    """The rule of :func:`filter_step`, element by element: ``(eta_next, phi)``.

    ``phi = (x - eta) / (tau + dt)`` and ``eta_next = eta + dt phi``. Branch-free, on floats or
    arrays: :func:`filter_step` calls it on arrays, and the compiled kernels inline it per robot
    (``numba.njit(inline="always")``), so both run this one definition.
    """
    phi = (signal - eta) / (tau + dt)
    return eta + dt * phi, phi


def dirty_derivative(signal: npt.ArrayLike, eta: npt.ArrayLike, tau: float) -> FloatArray:
    """The estimate phi = (x - eta) / tau, which is also d eta/dt.

    Parameters
    ----------
    signal : (..., d) array, the filtered signal x (m)
    eta : (..., d) array, the filter state (m)
    tau : float, the filter time constant (s), > 0
    """
    return (np.asarray(signal, dtype=np.float64) - np.asarray(eta, dtype=np.float64)) / tau


def filter_step(
    eta: npt.ArrayLike, signal: npt.ArrayLike, dt: float, tau: float
) -> tuple[FloatArray, FloatArray]:
    """One sample of the discrete filter the sampled-data engines use.

    Backward-Euler (implicit) discretisation of ``d eta/dt = (x - eta) / tau`` at period dt::

        phi_k     = (x_k - eta_k) / (tau + dt)
        eta_(k+1) = eta_k + dt phi_k  =  (tau eta_k + dt x_k) / (tau + dt)

    It converges to the continuous filter as dt -> 0 (first order), is stable for every
    tau, dt > 0, and for tau << dt it becomes the backward difference (x_k - x_(k-1)) / dt
    instead of blowing up (an exact zero-order-hold discretisation would return
    (x_k - x_(k-1)) / tau there). See ``docs/sampled.md``.

    Parameters
    ----------
    eta : (..., d) filter state before this sample (m)
    signal : (..., d) the sample x_k (m)
    dt : sampling period (s), > 0
    tau : filter time constant (s), > 0

    Returns
    -------
    eta_next, phi : the state for the next sample and the estimate phi_k (m/s)
    """
    return filter_update(
        np.asarray(eta, dtype=np.float64), np.asarray(signal, dtype=np.float64), dt, tau
    )


def initial_filter_state(signal0: npt.ArrayLike, init: FilterInit) -> FloatArray:
    """eta(0): zero (the filter starts empty and kicks) or the measured signal (no kick)."""
    s = np.asarray(signal0, dtype=np.float64)
    return np.zeros_like(s) if init == "zero" else s.copy()


def velocity_estimate_errors(
    formation: Formation,
    phi: FloatArray | None,
    phi_m: FloatArray,
    dm: FloatArray,
    estimated: BoolArray,
) -> FloatArray:
    """The delta variables of Section 4, shape ``(..., n + 1, 2)``.

    Column ``j - 1`` holds the paper's delta_j: for a robot whose velocity is estimated,
    ``delta_i = phi_i - phi_parent(i)`` (``phi_m`` for the leader's parent), and the last
    column is ``delta_(n+1) = phi_m - dm/dt``. Columns of robots not estimated are NaN.

    Parameters
    ----------
    phi : (..., n, 2) array or None; estimates of the robots' velocities
    phi_m : (..., 2) array; estimate of dm/dt
    dm : (..., 2) array; the exact dm/dt
    estimated : (n,) bool mask of the robots whose velocity is estimated
    """
    phi_m = np.asarray(phi_m, dtype=np.float64)
    lead = phi_m.shape[:-1]
    n = formation.n
    out = np.full((*lead, n + 1, 2), np.nan)
    out[..., n, :] = phi_m - dm
    if phi is not None and estimated.any():
        parent_phi = formation.parent_values(phi, phi_m)
        out[..., :n, :][..., estimated, :] = (phi - parent_phi)[..., estimated, :]
    return out
