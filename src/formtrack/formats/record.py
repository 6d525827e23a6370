"""What an exported run holds, independent of the file format: :class:`RunData`, the topic
names, the JSON messages and their schemas (docs/formats.md lists them all).

Everything here is numpy and the standard library; the writers (:mod:`.mcap_file`,
:mod:`.rosbag`) turn these payloads into Foxglove or ROS messages.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formtrack._types import FloatArray, IntArray, Trajectory

#: The fixed frame of every pose.
WORLD = "world"

TF = "/formtrack/tf"
ROBOTS = "/formtrack/robots"
DESIRED = "/formtrack/desired"
PATH = "/formtrack/path"
SCENE = "/formtrack/scene"
ERRORS = "/formtrack/errors"
COMMANDS = "/formtrack/commands"
ESTIMATES = "/formtrack/estimates"
EVENTS = "/formtrack/events"
TIMING = "/formtrack/timing"
METRICS = "/formtrack/metrics"


def robot_frame(i: int) -> str:
    """Frame of robot ``i`` (1-based): its position (the axle midpoint) and heading."""
    return f"robot_{i}"


def alpha_frame(i: int) -> str:
    """Frame of unicycle ``i``'s controlled point alpha_i (eq. (29)), with its heading."""
    return f"alpha_{i}"


def robot_topic(i: int, what: str) -> str:
    """Per-robot topic ``/formtrack/robot_i/<what>`` (``pose``, ``command``, ``error``)."""
    return f"/formtrack/robot_{i}/{what}"


Arena = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True, eq=False)
class RunData:
    """One run, as an exporter writes it.

    Parameters
    ----------
    trajectory : the run's :class:`~formtrack.Trajectory` (times in s, positions in m)
    name : the scenario's name (metadata)
    parents : (n,) int array or None
        Each robot's parent row (-1 for the leader): the formation links drawn in the scene.
    arena : ((x0, y0), (x1, y1)) or None
        The live run's arena (m), drawn as a rectangle.
    body_radius : radius of a robot's body in the scene (m)
    events : the run's events (``events.jsonl`` objects, each with a time ``t`` in s or None)
    timing : columns of ``frames.csv`` (each (K,), ``t`` in s, durations in ms) or None
    metrics : ``metrics.json`` or None (written once, at the last sample time)
    marks : (K, 4) float array or None
        The camera's marks (``detections.csv``): rows ``t, x, y, diameter`` (s, m, m, m).
    metadata : strings for the MCAP file's ``formtrack`` metadata record (``source``: the folder)
    """

    trajectory: Trajectory
    name: str = ""
    parents: IntArray | None = None
    arena: Arena | None = None
    body_radius: float = 0.05
    events: tuple[Mapping[str, Any], ...] = ()
    timing: Mapping[str, FloatArray] | None = None
    metrics: Mapping[str, Any] | None = None
    marks: FloatArray | None = None
    metadata: Mapping[str, str] = field(default_factory=dict)

    @property
    def unicycle(self) -> bool:
        """True for unicycles (states ``[x, y, theta]``)."""
        return bool(self.trajectory.states.shape[-1] == 3)


def nanoseconds(t: float) -> int:
    """A sample time in seconds as integer nanoseconds (a message's log time)."""
    return round(t * 1e9)


def sec_nsec(t: float) -> tuple[int, int]:
    """A time in seconds as ``(sec, nanosec)``, ``0 <= nanosec < 10**9``."""
    return divmod(nanoseconds(t), 1_000_000_000)


def yaw_quaternion(theta: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``theta`` (rad) about the z axis."""
    return 0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)


def _numbers(a: FloatArray) -> list[float | None]:
    """A 1-D array as a JSON list, NaN as null (JSON has no NaN)."""
    return [v if math.isfinite(v) else None for v in a.tolist()]


def clean(obj: Any) -> Any:
    """``obj`` with numpy scalars made plain and non-finite numbers made None (for JSON)."""
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean(v) for v in obj]
    return obj


def _array(description: str, nullable: bool = True) -> dict[str, Any]:
    item: dict[str, Any] = {"type": ["number", "null"] if nullable else "number"}
    return {"type": "array", "items": item, "description": description}


_T = {"type": "number", "description": "sample time (s since the run's start)"}

#: JSON schemas of the JSON topics (title = the schema's name in the file).
SCHEMAS: dict[str, dict[str, Any]] = {
    ERRORS: {
        "title": "formtrack.Errors",
        "type": "object",
        "properties": {
            "t": _T,
            "ex": _array("e_i x of eq. (8), robot i at index i - 1 (m)"),
            "ey": _array("e_i y of eq. (8) (m)"),
            "norm": _array("||e_i|| (m)"),
            "total": {"type": ["number", "null"], "description": "sqrt(sum ||e_i||^2) (m)"},
        },
        "required": ["t", "ex", "ey", "norm", "total"],
    },
    COMMANDS: {
        "title": "formtrack.Commands",
        "type": "object",
        "properties": {
            "t": _T,
            "ux": _array("point robots: u_i x (m/s)"),
            "uy": _array("point robots: u_i y (m/s)"),
            "v": _array("unicycles: linear speed (m/s)"),
            "w": _array("unicycles: angular speed (rad/s)"),
            "wr": _array("unicycles: right wheel speed (rad/s)"),
            "wl": _array("unicycles: left wheel speed (rad/s)"),
        },
        "required": ["t"],
    },
    ESTIMATES: {
        "title": "formtrack.VelocityEstimateErrors",
        "type": "object",
        "properties": {
            "t": _T,
            "dx": _array("delta_j x of Section 4, j = 1..n+1 at index j - 1 (m/s)"),
            "dy": _array("delta_j y (m/s)"),
            "norm": _array("||delta_j|| (m/s)"),
            "phi_m_x": {"type": ["number", "null"], "description": "estimate of dm/dt x (m/s)"},
            "phi_m_y": {"type": ["number", "null"], "description": "estimate of dm/dt y (m/s)"},
        },
        "required": ["t", "dx", "dy", "norm"],
    },
    EVENTS: {
        "title": "formtrack.Event",
        "type": "object",
        "properties": {
            "event": {"type": "string", "description": "start, stop, warning, ..."},
            "t": {"type": ["number", "null"], "description": "run time (s)"},
        },
        "required": ["event"],
    },
    TIMING: {
        "title": "formtrack.FrameTiming",
        "type": "object",
        "properties": {"t": _T},
        "description": "one row of frames.csv: durations in ms, counts as numbers",
        "required": ["t"],
    },
    METRICS: {
        "title": "formtrack.Metrics",
        "type": "object",
        "description": "metrics.json of the run (e_tilde, delta_tilde, ...)",
    },
}


def error_message(traj: Trajectory, k: int) -> dict[str, Any]:
    """``/formtrack/errors`` at sample ``k``."""
    e = traj.errors[k]
    norm = np.hypot(e[:, 0], e[:, 1])
    total = float(np.sqrt(np.sum(norm**2)))
    return {
        "t": float(traj.t[k]),
        "ex": _numbers(e[:, 0]),
        "ey": _numbers(e[:, 1]),
        "norm": _numbers(norm),
        "total": total if math.isfinite(total) else None,
    }


def command_message(traj: Trajectory, k: int) -> dict[str, Any]:
    """``/formtrack/commands`` at sample ``k`` (point robots: ux, uy; unicycles: v, w and
    the wheel speeds, null where the engine has none)."""
    c = traj.commands[k]
    msg: dict[str, Any] = {"t": float(traj.t[k])}
    if traj.states.shape[-1] == 3:
        msg["v"], msg["w"] = _numbers(c[:, 0]), _numbers(c[:, 1])
        wheels = traj.extras.get("wheels")
        if wheels is not None:
            msg["wr"], msg["wl"] = _numbers(wheels[k, :, 0]), _numbers(wheels[k, :, 1])
    else:
        msg["ux"], msg["uy"] = _numbers(c[:, 0]), _numbers(c[:, 1])
    return msg


def estimate_message(traj: Trajectory, k: int) -> dict[str, Any] | None:
    """``/formtrack/estimates`` at sample ``k``, or None when the run estimated nothing."""
    if traj.deltas is None:
        return None
    d = traj.deltas[k]
    msg: dict[str, Any] = {
        "t": float(traj.t[k]),
        "dx": _numbers(d[:, 0]),
        "dy": _numbers(d[:, 1]),
        "norm": _numbers(np.hypot(d[:, 0], d[:, 1])),
    }
    phi_m = traj.extras.get("phi_m")
    if phi_m is not None and phi_m.shape[:1] == traj.t.shape and phi_m.ndim == 2:
        msg["phi_m_x"], msg["phi_m_y"] = _numbers(phi_m[k])
    return msg


def timing_messages(timing: Mapping[str, FloatArray]) -> Iterator[tuple[float, dict[str, Any]]]:
    """``(t, message)`` for each row of ``frames.csv``."""
    t = timing["t"]
    for r in range(t.shape[0]):
        yield float(t[r]), {name: clean(float(col[r])) for name, col in timing.items()}


def event_time(event: Mapping[str, Any], t0: float) -> float:
    """The run time of an event (``t0`` when it has none)."""
    t = event.get("t")
    return float(t) if isinstance(t, int | float) and math.isfinite(t) else t0


def scene_samples(t: FloatArray, rate: float = 20.0) -> IntArray:
    """Sample indices of the scene updates: at most ``rate`` per second, always the last."""
    if t.shape[0] == 1:
        return np.zeros(1, dtype=np.int64)
    step = max(1, round((1.0 / rate) / float(np.median(np.diff(t)))))
    idx = np.arange(0, t.shape[0], step, dtype=np.int64)
    return idx if idx[-1] == t.shape[0] - 1 else np.append(idx, t.shape[0] - 1)
