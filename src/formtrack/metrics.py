"""Performance metrics of a run, computed from its :class:`~formtrack.Trajectory`.

The definitions follow Section 4 of the paper:

* ``e_tilde = (1/t_f) int_0^t_f sqrt(sum_i ||e_i||^2) dt``;
* ``delta_tilde = (1/t_f) int_0^t_f ||delta_(n+1)|| dt`` for gamma1 and
  ``(1/t_f) int sqrt(sum_(i=2..n+1) ||delta_i||^2) dt`` for gamma2 (approximate velocities
  only; the record's ``deltas`` already holds just the deltas the law estimates);
* ``final_error_norm = sqrt(sum_i ||e_i(t_f)||^2)``;
* ``steady_state_amplitude[i] = max ||e_i(t)||`` over ``t >= 0.75 t_f``;
* ``min_inter_robot_distance``: the smallest distance between two robots' (x, y) (every sample
  of the sampled engine; the output grid otherwise); ``saturated_steps``: samples in which a
  wheel-speed limit scaled some robot's command.

Integrals come from the engine's own accurate integration when it recorded one
(``Trajectory.integrals``), else from the trapezoidal rule over the samples.

No NaN is ever ignored: the only values left out are the delta columns a law estimates
nothing for (NaN at every sample, by design); a NaN or inf error raises
:class:`~formtrack.errors.NonFiniteError` naming the time and the robot.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from formtrack._types import FloatArray, Trajectory
from formtrack.errors import NonFiniteError
from formtrack.geometry import fleet_norm, row_norms, unused_rows
from formtrack.safety import PAIRWISE_MAX_ROBOTS

#: Fraction of the horizon after which the steady state is measured: the one definition of the
#: window (the compiled engine's accumulators and ``formtrack analyze`` read it).
STEADY_STATE_FROM = 0.75


@dataclass(frozen=True)
class Metrics:
    """Scalar summaries of a run (JSON keys of ``metrics.json``)."""

    e_tilde: float
    delta_tilde: float | None
    final_error_norm: float
    steady_state_amplitude: list[float]
    max_error_norm: float
    rms_error: list[float]
    t_final: float
    n_robots: int
    integration: str
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``metrics.json`` (``extra`` merged at the top level)."""
        d = asdict(self)
        d.update(d.pop("extra"))
        return d


def _trapezoid(y: FloatArray, t: FloatArray) -> float:
    return float(np.trapezoid(y, t))


def compute_metrics(traj: Trajectory) -> Metrics:
    """Metrics of ``traj`` (see the module docstring for the definitions)."""
    t = traj.t
    t_f = float(t[-1] - t[0])
    _check_errors(traj)
    e_norm = fleet_norm(traj.errors)
    ints = traj.integrals
    if "e_norm" in ints:
        e_int, how = float(ints["e_norm"]), "engine"
    else:
        e_int, how = _trapezoid(e_norm, t), "trapezoid"
    delta_tilde = None
    if traj.deltas is not None:
        unused = unused_rows(traj.deltas)  # NaN by design: deltas the law does not estimate
        bad = ~np.isfinite(traj.deltas) & ~unused
        if bad.any():
            row, col, _ = np.argwhere(bad)[0]
            raise NonFiniteError(
                f"delta_{col + 1} (a velocity-estimate error) is not finite at t = "
                f"{t[row]:.6g} s (got {traj.deltas[row, col, 0]}, {traj.deltas[row, col, 1]})"
            )
        d_int = ints.get("delta_norm")
        if d_int is None:
            d_int = _trapezoid(fleet_norm(traj.deltas, skip=unused), t)
        delta_tilde = float(d_int) / t_f
    per_robot = row_norms(traj.errors)  # (T, n)
    late = t >= t[0] + STEADY_STATE_FROM * t_f
    rms = np.sqrt(np.trapezoid(per_robot**2, t, axis=0) / t_f)
    meta = traj.metadata
    if "min_inter_robot_distance" in meta:  # the engine's, over every sample
        closest = float(meta["min_inter_robot_distance"])
    else:  # over the output rows
        closest = _grid_min_distance(traj.states[..., :2])
    extra = {
        "min_inter_robot_distance": closest,
        "saturated_steps": int(meta.get("saturated_steps", 0)),
    }
    if "dropped_frames" in meta:
        extra["dropped_frames"] = int(meta["dropped_frames"])
    if how == "engine":
        how = str(meta.get("integration", "engine"))
    return Metrics(
        e_tilde=e_int / t_f,
        delta_tilde=delta_tilde,
        final_error_norm=float(e_norm[-1]),
        steady_state_amplitude=[float(a) for a in per_robot[late].max(axis=0)],
        max_error_norm=float(e_norm.max()),
        rms_error=[float(r) for r in rms],
        t_final=float(t[-1]),
        n_robots=traj.n_robots,
        integration=how,
        extra=extra,
    )


def _check_errors(traj: Trajectory) -> None:
    """Raise NonFiniteError at the first NaN or inf error or engine integral."""
    e = traj.errors
    bad = ~np.isfinite(e)
    if bad.any():
        row, robot, _ = np.argwhere(bad)[0]
        raise NonFiniteError(
            f"the error of R{robot + 1} is not finite at t = {traj.t[row]:.6g} s "
            f"(got {e[row, robot, 0]}, {e[row, robot, 1]}); the run diverged or overflowed"
        )
    for key, value in traj.integrals.items():
        if not np.isfinite(value):
            raise NonFiniteError(f"the engine's integral {key} is not finite (got {value})")


def _grid_min_distance(positions: FloatArray) -> float:
    """Smallest inter-robot distance over the samples of ``positions (T, n, 2)``."""
    T, n, _ = positions.shape
    if n < 2:
        return float("inf")
    if n > PAIRWISE_MAX_ROBOTS:  # a k-d tree per row: O(n log n), not O(n^2)
        from scipy.spatial import cKDTree

        rows = (cKDTree(p).query(p, k=2)[0][:, 1].min() for p in positions)
        return float(min(rows))
    best = np.inf
    chunk = max(1, 2_000_000 // (n * n))  # bound the (chunk, n, n) distance block
    for a in range(0, T, chunk):
        p = positions[a : a + chunk]
        d = np.sqrt(np.sum((p[:, :, None, :] - p[:, None, :, :]) ** 2, axis=-1))
        d[:, np.arange(n), np.arange(n)] = np.inf
        best = min(best, float(d.min()))
    return best
