"""Reading and writing run records: ``trajectory.csv``, ``metrics.json``, ``scenario.yaml``.

``trajectory.csv`` (a contract other tools read): columns ``t, mx, my``, then for each robot
i = 1..n ``x{i}, y{i}, ex{i}, ey{i}`` (e_i of eq. (8); for unicycles x, y is the axle
midpoint and e_i the error of the controlled point alpha_i), then, for point robots, the
commands ``ux{i}, uy{i}`` of every robot, or for unicycles ``theta{i}, p{i}, q{i}, v{i},
w{i}, wr{i}, wl{i}`` (heading, alpha_i, linear and angular speed, wheel speeds). One row per
output time, numbers with 17 significant digits so a reader gets the doubles back exactly.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from formtrack._types import FloatArray, Trajectory
from formtrack.errors import FormtrackError
from formtrack.files import atomic_output, atomic_write_text

TRAJECTORY_FILE = "trajectory.csv"
METRICS_FILE = "metrics.json"
SCENARIO_FILE = "scenario.yaml"


UNICYCLE_FIELDS = ("theta", "p", "q", "v", "w", "wr", "wl")


def trajectory_columns(n: int, unicycle: bool = False) -> list[str]:
    """Column names of ``trajectory.csv`` for ``n`` point robots or unicycles."""
    cols = ["t", "mx", "my"]
    for i in range(1, n + 1):
        cols += [f"x{i}", f"y{i}", f"ex{i}", f"ey{i}"]
    if unicycle:
        for i in range(1, n + 1):
            cols += [f"{name}{i}" for name in UNICYCLE_FIELDS]
    else:
        for i in range(1, n + 1):
            cols += [f"ux{i}", f"uy{i}"]
    return cols


def trajectory_table(traj: Trajectory) -> tuple[list[str], FloatArray]:
    """The columns and the ``(T, columns)`` table of ``trajectory.csv``."""
    n = traj.n_robots
    T = traj.t.shape[0]
    unicycle = traj.states.shape[-1] == 3
    per_robot = np.concatenate([traj.states[..., :2], traj.errors], axis=-1)  # (T, n, 4)
    parts = [traj.t[:, None], traj.reference, per_robot.reshape(T, 4 * n)]
    if unicycle:
        wheels = traj.extras.get("wheels", np.full((T, n, 2), np.nan))
        extra = np.concatenate(
            [traj.states[..., 2:3], traj.outputs, traj.commands[..., :2], wheels], axis=-1
        )  # (T, n, 7) in the order of UNICYCLE_FIELDS
        parts.append(extra.reshape(T, 7 * n))
    else:
        parts.append(traj.commands[..., :2].reshape(T, 2 * n))
    return trajectory_columns(n, unicycle), np.concatenate(parts, axis=1)


def write_trajectory_csv(traj: Trajectory, path: Path) -> None:
    """Write ``trajectory.csv`` (see the module docstring for the columns), atomically: a full
    disk or a signal leaves the old file or none, never a partial one (``OutputError``)."""
    cols, table = trajectory_table(traj)
    with atomic_output(path) as tmp:
        np.savetxt(tmp, table, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")


def read_trajectory_csv(path: Path) -> Trajectory:
    """Read a ``trajectory.csv`` back into a :class:`Trajectory` (point robots or unicycles).

    ``reference_velocity`` is not stored in the file and is rebuilt by finite differences;
    ``deltas`` are not stored and come back as None.
    """
    try:
        with open(path, encoding="utf-8") as fh:
            header = fh.readline().strip().split(",")
        with warnings.catch_warnings():  # "input contained no data": refused below, one line
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise FormtrackError(f"{path}: not a readable trajectory.csv ({exc})") from None
    col = {name: j for j, name in enumerate(header)}
    n = sum(1 for name in header if name.startswith("ex"))
    if header[:3] != ["t", "mx", "my"] or n == 0:
        raise FormtrackError(f"{path}: missing the columns t, mx, my, x1, y1, ex1, ey1, ...")
    _check_rows(path, header, data)

    def block(names: list[str]) -> FloatArray:
        return np.stack(
            [data[:, col[c]] if c in col else np.full(len(data), np.nan) for c in names], -1
        )

    def robots(fields: list[str]) -> FloatArray:
        return np.stack([block([f"{f}{i}" for f in fields]) for i in range(1, n + 1)], axis=1)

    t = data[:, 0]
    m = data[:, 1:3]
    e = robots(["ex", "ey"])
    dm = np.gradient(m, t, axis=0) if len(t) > 1 else np.zeros_like(m)
    meta = {"source": str(path)}
    if "theta1" in col:
        states = robots(["x", "y", "theta"])
        extras = {"wheels": robots(["wr", "wl"])}
        return Trajectory(
            t,
            m,
            dm,
            states,
            robots(["p", "q"]),
            robots(["v", "w"]),
            e,
            extras=extras,
            metadata=meta,
        )
    xy = robots(["x", "y"])
    return Trajectory(t, m, dm, xy, xy.copy(), robots(["ux", "uy"]), e, metadata=meta)


def _check_rows(path: Path, header: list[str], data: FloatArray) -> None:
    """Refuse a table a Trajectory cannot hold: no rows, rows that do not match the header,
    times that are not finite and increasing (positions may be NaN: a lost robot)."""
    if data.size == 0:
        raise FormtrackError(f"{path}: holds a header but no rows")
    if data.shape[1] != len(header):
        raise FormtrackError(
            f"{path}: the header has {len(header)} columns but the rows have {data.shape[1]}"
        )
    t = data[:, 0]
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise FormtrackError(f"{path}: t must be finite, got {t[bad[0]]} in row {bad[0] + 1}")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = back[0] + 1
        raise FormtrackError(
            f"{path}: t must increase, got {t[k]:.17g} after {t[k - 1]:.17g} in row {k + 1}"
        )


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
    """Write ``data`` as indented JSON, atomically; non-finite numbers become null (JSON has
    no NaN)."""
    atomic_write_text(path, json.dumps(_clean(data), indent=2) + "\n")
