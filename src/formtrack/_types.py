"""Array aliases and the one result record, :class:`Trajectory`, that every engine returns.

Conventions (docs/api.md, "The trajectory record"): robots are rows, ``positions`` are
``(n, 2)``, unicycle ``poses`` are ``(n, 3)`` as ``[x, y, theta]``, time series put time first:
``(T, n, ...)``. Robot ``i`` of the paper (1-based, ``R_n`` the leader) is row ``i - 1``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A formation-tracking run sampled on a time grid: simulated or recorded on robots.

    Parameters
    ----------
    t : (T,) float array
        Sample times in seconds, increasing.
    reference : (T, 2) float array
        The marching path m(t) in metres.
    reference_velocity : (T, 2) float array
        dm/dt in m/s (exact, from the path).
    states : (T, n, s) float array
        Robot states: ``[x, y]`` for point robots (s = 2), ``[x, y, theta]`` for unicycles.
    outputs : (T, n, 2) float array
        The controlled points z_i (point robots: the position; unicycles: alpha_i of eq. (29)).
    commands : (T, n, c) float array
        The command computed from the sample at ``t``: u_i (m/s) for point robots,
        ``[v, w]`` for unicycles.
    errors : (T, n, 2) float array
        e_i = z_i - z_i* of eq. (8); the leader's row is z_n - m(t).
    deltas : (T, n + 1, 2) float array or None
        Velocity-estimate errors of Section 4, column ``j - 1`` holding the paper's delta_j:
        delta_i = phi_i - phi_parent(i), delta_n = phi_n - phi_m, delta_(n+1) = phi_m - dm/dt.
        Columns the law does not estimate are NaN (gamma1 estimates only delta_(n+1)).
        ``None`` for exact velocities.
    integrals : mapping of str to float
        Accurately integrated quantities the engine measured itself (``"e_norm"``: the integral
        of sqrt(sum ||e_i||^2); ``"delta_norm"``: the integral of the delta norm). Metrics prefer
        these to a quadrature over the output grid.
    extras : mapping of str to array
        Engine-specific series (e.g. ``"phi"``, ``"phi_m"``), each with time first.
    metadata : mapping
        Free-form facts: scenario name, engine, solver statistics, parameters.
    """

    t: FloatArray
    reference: FloatArray
    reference_velocity: FloatArray
    states: FloatArray
    outputs: FloatArray
    commands: FloatArray
    errors: FloatArray
    deltas: FloatArray | None = None
    integrals: Mapping[str, float] = field(default_factory=dict)
    extras: Mapping[str, FloatArray] = field(default_factory=dict)
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        T = self.t.shape[0]
        if self.t.ndim != 1:
            raise ValueError(f"Trajectory.t must be 1-D, got shape {self.t.shape}")
        n = self.outputs.shape[1]
        expected = {
            "reference": (T, 2),
            "reference_velocity": (T, 2),
            "outputs": (T, n, 2),
            "errors": (T, n, 2),
        }
        for name, shape in expected.items():
            got = getattr(self, name).shape
            if got != shape:
                raise ValueError(f"Trajectory.{name} has shape {got}; expected {shape}")
        for name in ("states", "commands"):
            got = getattr(self, name).shape
            if got[:2] != (T, n) or len(got) != 3:
                raise ValueError(f"Trajectory.{name} has shape {got}; expected ({T}, {n}, ...)")
        if self.deltas is not None and self.deltas.shape != (T, n + 1, 2):
            raise ValueError(
                f"Trajectory.deltas has shape {self.deltas.shape}; expected {(T, n + 1, 2)}"
            )

    @property
    def n_robots(self) -> int:
        """Number of robots n (the leader is the last row)."""
        return int(self.outputs.shape[1])

    @property
    def t_final(self) -> float:
        """Last sample time in seconds."""
        return float(self.t[-1])
