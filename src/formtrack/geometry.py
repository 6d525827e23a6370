"""Small geometric helpers on arrays shaped ``(..., n, 2)``."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray


def fleet_norm(x: npt.ArrayLike) -> FloatArray:
    """sqrt(sum_i ||x_i||^2) over the last two axes, ignoring NaN rows.

    The norm of a stacked error vector: ``fleet_norm(e)`` is the integrand of e_tilde.
    """
    a = np.asarray(x, dtype=np.float64)
    out: FloatArray = np.sqrt(np.nansum(a * a, axis=(-2, -1)))
    return out


def row_norms(x: npt.ArrayLike) -> FloatArray:
    """||x_i|| for every row, shape ``x.shape[:-1]``."""
    a = np.asarray(x, dtype=np.float64)
    out: FloatArray = np.sqrt(np.sum(a * a, axis=-1))
    return out


def wrap_angle(theta: npt.ArrayLike) -> FloatArray:
    """Angles wrapped to [-pi, pi)."""
    return np.mod(np.asarray(theta, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
