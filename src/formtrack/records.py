"""Reading and writing run records: ``trajectory.csv``, ``metrics.json``, ``scenario.yaml``.

``trajectory.csv`` (a contract other tools read): columns ``t, mx, my``, then for each robot
i = 1..n ``x{i}, y{i}, ex{i}, ey{i}`` (e_i of eq. (8)), then the commands ``ux{i}, uy{i}``
of every robot. One row per output time, numbers with 17 significant digits so a reader
gets the doubles back exactly.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from formtrack._types import FloatArray, Trajectory
from formtrack.errors import FormtrackError

TRAJECTORY_FILE = "trajectory.csv"
METRICS_FILE = "metrics.json"
SCENARIO_FILE = "scenario.yaml"


def trajectory_columns(n: int) -> list[str]:
    """Column names of ``trajectory.csv`` for ``n`` point robots."""
    cols = ["t", "mx", "my"]
    for i in range(1, n + 1):
        cols += [f"x{i}", f"y{i}", f"ex{i}", f"ey{i}"]
    for i in range(1, n + 1):
        cols += [f"ux{i}", f"uy{i}"]
    return cols


def trajectory_table(traj: Trajectory) -> tuple[list[str], FloatArray]:
    """The columns and the ``(T, columns)`` table of ``trajectory.csv``."""
    n = traj.n_robots
    T = traj.t.shape[0]
    per_robot = np.concatenate([traj.states[..., :2], traj.errors], axis=-1)  # (T, n, 4)
    table = np.concatenate(
        [
            traj.t[:, None],
            traj.reference,
            per_robot.reshape(T, 4 * n),
            traj.commands[..., :2].reshape(T, 2 * n),
        ],
        axis=1,
    )
    return trajectory_columns(n), table


def write_trajectory_csv(traj: Trajectory, path: Path) -> None:
    """Write ``trajectory.csv`` (see the module docstring for the columns)."""
    cols, table = trajectory_table(traj)
    np.savetxt(path, table, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")


def read_trajectory_csv(path: Path) -> Trajectory:
    """Read a ``trajectory.csv`` back into a :class:`Trajectory` (point-robot columns).

    ``reference_velocity`` is not stored in the file and is rebuilt by finite differences;
    ``deltas`` are not stored and come back as None.
    """
    try:
        with open(path, encoding="utf-8") as fh:
            header = fh.readline().strip().split(",")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise FormtrackError(f"{path}: not a readable trajectory.csv ({exc})") from None
    col = {name: j for j, name in enumerate(header)}
    n = sum(1 for name in header if name.startswith("ex"))
    if header[:3] != ["t", "mx", "my"] or n == 0:
        raise FormtrackError(f"{path}: missing the columns t, mx, my, x1, y1, ex1, ey1, ...")

    def block(names: list[str]) -> FloatArray:
        return np.stack(
            [data[:, col[c]] if c in col else np.full(len(data), np.nan) for c in names], -1
        )

    t = data[:, 0]
    m = data[:, 1:3]
    xy = np.stack([block([f"x{i}", f"y{i}"]) for i in range(1, n + 1)], axis=1)
    e = np.stack([block([f"ex{i}", f"ey{i}"]) for i in range(1, n + 1)], axis=1)
    u = np.stack([block([f"ux{i}", f"uy{i}"]) for i in range(1, n + 1)], axis=1)
    dm = np.gradient(m, t, axis=0) if len(t) > 1 else np.zeros_like(m)
    return Trajectory(t, m, dm, xy, xy.copy(), u, e, metadata={"source": str(path)})


def _clean(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    return obj


def write_json(data: Mapping[str, Any], path: Path) -> None:
    """Write ``data`` as indented JSON; non-finite numbers become null (JSON has no NaN)."""
    path.write_text(json.dumps(_clean(data), indent=2) + "\n", encoding="utf-8")
