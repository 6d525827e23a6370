"""Is a path usable over a horizon: finite and bounded m, dm/dt and d2m/dt2 on a fine grid.

A path that leaves the float range (``exp(exp(exp(t)))``), is undefined (``sqrt(t - 100)``,
``log(t)`` at t = 0) or has a pole (``1/(t - 5)``) makes every engine fail in its own way: NaN
states, an adaptive solver that shrinks its step forever. :func:`path_problem` finds it before
the run, for every path type, by evaluating the jet on a grid fine enough that a pole between
two samples still shows as an acceleration beyond :data:`MAX_PATH_VALUE`.
"""

from __future__ import annotations

import math

import numpy as np

from formtrack.paths.base import Path

#: Largest |m| (m), |dm/dt| (m/s) and |d2m/dt2| (m/s^2) a path may reach: at 1e9 m a float's
#: spacing is 1e-7 m, so formation errors keep sub-micron precision.
MAX_PATH_VALUE = 1e9
#: Grid spacing aimed at (s), within MIN_SAMPLES..MAX_SAMPLES points over the horizon.
SAMPLE_SPACING = 1e-3
MIN_SAMPLES = 2**14 + 1
MAX_SAMPLES = 2**20 + 1
_CHUNK = 2**14
_QUANTITIES = (("{a}(t)", "m"), ("d{a}/dt", "m/s"), ("d2{a}/dt2", "m/s^2"))


def path_samples(t_final: float) -> int:
    """Number of grid points :func:`path_problem` uses over ``[0, t_final]``."""
    want = math.ceil(t_final / SAMPLE_SPACING) + 1 if math.isfinite(t_final) else MAX_SAMPLES
    return int(min(MAX_SAMPLES, max(MIN_SAMPLES, want)))


def path_problem(path: Path, t_final: float, limit: float = MAX_PATH_VALUE) -> str | None:
    """Why ``path`` cannot be run over ``[0, t_final]``, or None when it can.

    Parameters
    ----------
    path : any :class:`~formtrack.paths.Path`
    t_final : horizon (s), > 0
    limit : bound on each of |m|, |dm/dt|, |d2m/dt2| (per axis)

    Returns
    -------
    str or None
        One line naming the quantity, the time and the value, e.g.
        ``x(t) is not finite at t = 0 s (got -inf)``.
    """
    t = np.linspace(0.0, float(t_final), path_samples(t_final))
    for a in range(0, t.shape[0], _CHUNK):
        tt = t[a : a + _CHUNK]
        with np.errstate(all="ignore"):
            jet = np.stack([np.asarray(q, dtype=np.float64) for q in path.jet(tt)], axis=1)
        jet = jet.reshape(tt.shape[0], 3, 2)  # (samples, m/dm/ddm, axis)
        finite = np.isfinite(jet)
        wrong = ~finite | (np.abs(np.where(finite, jet, 0.0)) > limit)
        if not wrong.any():
            continue
        row, quantity, axis = np.argwhere(wrong)[0]  # the earliest sample first
        name, unit = _QUANTITIES[quantity]
        what = name.format(a="xy"[axis])
        value, at = float(jet[row, quantity, axis]), float(tt[row])
        if not finite[row, quantity, axis]:
            return f"{what} is not finite at t = {at:g} s (got {value})"
        return (
            f"|{what}| reaches {abs(value):.3g} {unit} at t = {at:g} s; at most {limit:g} "
            "(a pole, or a path too large or too fast)"
        )
    return None
