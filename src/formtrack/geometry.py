"""Small geometric helpers on arrays shaped ``(..., n, 2)``."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray


def fleet_norm(x: npt.ArrayLike, skip: npt.ArrayLike | None = None) -> FloatArray:
    """sqrt(sum_i ||x_i||^2) over the last two axes; NaN and inf propagate.

    The norm of a stacked error vector: ``fleet_norm(e)`` is the integrand of e_tilde.

    Parameters
    ----------
    x : (..., n, 2) array
    skip : (n,) or (n, 2) bool mask of rows (or entries) left out by design (the deltas a law
        does not estimate, which :func:`formtrack.estimators.velocity_estimate_errors` fills
        with NaN), or None. Only those are left out: a NaN anywhere else makes the norm NaN.
    """
    a = np.asarray(x, dtype=np.float64)
    sq = a * a
    if skip is not None:
        mask = np.asarray(skip, dtype=bool)
        sq = np.where(mask[:, None] if mask.ndim == 1 else mask, 0.0, sq)
    out: FloatArray = np.sqrt(np.sum(sq, axis=(-2, -1)))
    return out


def unused_rows(x: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """``(n, 2)`` mask of the entries of ``x (T, n, 2)`` that are NaN at every sample: the
    deltas a law estimates nothing for (by design), as opposed to a value that became NaN."""
    a = np.asarray(x, dtype=np.float64)
    out: npt.NDArray[np.bool_] = np.asarray(np.isnan(a).all(axis=0))
    return out


def row_norms(x: npt.ArrayLike) -> FloatArray:
    """||x_i|| for every row, shape ``x.shape[:-1]``."""
    a = np.asarray(x, dtype=np.float64)
    out: FloatArray = np.sqrt(np.sum(a * a, axis=-1))
    return out


def wrap_angle(theta: npt.ArrayLike) -> FloatArray:
    """Angles wrapped to [-pi, pi)."""
    return np.mod(np.asarray(theta, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
