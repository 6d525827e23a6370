"""The 3D scene of a run (Foxglove ``SceneUpdate``): robot bodies, the desired positions,
the formation links, the camera's marks, the arena, trails of the robots and of m(t).

Bodies are entities in the robot frames (``frame_locked``), so they follow the transforms on
``/formtrack/tf`` between scene updates; links, trails and the arena are in ``world``.
"""

from __future__ import annotations

import math

import foxglove.messages as fm
import numpy as np

from formtrack._types import FloatArray
from formtrack.formats import record as r

#: Points kept in a trail (at the scene's rate, 20 per second: the last 20 s).
TRAIL_POINTS = 400
HEIGHT = 0.1  # m, a body's height in the scene

_BODY = fm.Color(r=0.2, g=0.45, b=0.85, a=0.9)
_LEADER = fm.Color(r=0.85, g=0.3, b=0.2, a=0.9)
_LINK = fm.Color(r=0.3, g=0.3, b=0.3, a=0.8)
_TRAIL = fm.Color(r=0.2, g=0.45, b=0.85, a=0.5)
_PATH = fm.Color(r=0.1, g=0.6, b=0.2, a=0.8)
_DESIRED = fm.Color(r=0.95, g=0.7, b=0.1, a=0.9)
_ARENA = fm.Color(r=0.5, g=0.5, b=0.5, a=1.0)
_MARK = fm.Color(r=1.0, g=1.0, b=1.0, a=1.0)
MARK_TIME_TOLERANCE = 5e-7  # s: detections.csv writes its times with 6 decimals


def _identity(z: float = 0.0) -> fm.Pose:
    return fm.Pose(
        position=fm.Vector3(x=0.0, y=0.0, z=z), orientation=fm.Quaternion(x=0, y=0, z=0, w=1)
    )


def _line(
    kind: fm.LinePrimitiveLineType, xy: FloatArray, color: fm.Color, thickness: float = 0.01
) -> fm.LinePrimitive:
    keep = np.isfinite(xy).all(axis=1)
    points = [fm.Point3(x=x, y=y, z=0.0) for x, y in xy[keep].tolist()]
    return fm.LinePrimitive(
        type=kind, pose=_identity(), thickness=thickness, points=points, color=color
    )


def _body(run: r.RunData, i: int, stamp: fm.Timestamp) -> fm.SceneEntity:
    """Robot ``i`` (0-based) in its own frame: a cylinder, a heading arrow, its label."""
    rad = run.body_radius
    leader = run.parents is not None and int(run.parents[i]) < 0
    color = _LEADER if leader else _BODY
    arrows = []
    if run.unicycle:
        arrows.append(
            fm.ArrowPrimitive(
                pose=_identity(HEIGHT),
                shaft_length=rad,
                shaft_diameter=rad / 5,
                head_length=rad / 2,
                head_diameter=rad / 2.5,
                color=fm.Color(r=1, g=1, b=1, a=1),
            )
        )
    return fm.SceneEntity(
        timestamp=stamp,
        frame_id=r.robot_frame(i + 1),
        id=f"robot_{i + 1}",
        frame_locked=True,
        cylinders=[
            fm.CylinderPrimitive(
                pose=_identity(HEIGHT / 2),
                size=fm.Vector3(x=2 * rad, y=2 * rad, z=HEIGHT),
                bottom_scale=1.0,
                top_scale=1.0,
                color=color,
            )
        ],
        arrows=arrows,
        texts=[
            fm.TextPrimitive(
                pose=_identity(HEIGHT + rad),
                billboard=True,
                font_size=14.0,
                scale_invariant=True,
                color=fm.Color(r=0, g=0, b=0, a=1),
                text=f"R{i + 1}",
            )
        ],
    )


def _world(entity_id: str, stamp: fm.Timestamp, **primitives: object) -> fm.SceneEntity:
    return fm.SceneEntity(timestamp=stamp, frame_id=r.WORLD, id=entity_id, **primitives)  # type: ignore[arg-type]


class Scene:
    """The scene updates of one run: :meth:`update` at the samples of
    :func:`~formtrack.formats.record.scene_samples`, trails built from points made once."""

    def __init__(self, run: r.RunData):
        self.run = run
        traj = run.trajectory
        self.samples = r.scene_samples(traj.t)
        tracks = [traj.states[self.samples, i, :2] for i in range(traj.n_robots)]
        tracks.append(traj.reference[self.samples])
        self._tracks = [_point_list(xy) for xy in tracks]
        marks = run.marks if run.marks is not None else np.zeros((0, 4))
        self._marks = marks[np.argsort(marks[:, 0], kind="stable")]

    def update(self, k: int) -> fm.SceneUpdate:
        """The scene at sample ``k``: every entity, replacing the previous update's."""
        run = self.run
        traj = run.trajectory
        sec, nsec = r.sec_nsec(float(traj.t[k]))
        stamp = fm.Timestamp(sec, nsec)
        entities = [_body(run, i, stamp) for i in range(traj.n_robots)]
        z = traj.outputs[k]
        desired = z - traj.errors[k]
        marks = [
            fm.SpherePrimitive(
                pose=fm.Pose(
                    position=fm.Vector3(x=x, y=y, z=0.0), orientation=fm.Quaternion(w=1.0)
                ),
                size=fm.Vector3(x=0.04, y=0.04, z=0.04),
                color=_DESIRED,
            )
            for x, y in desired[np.isfinite(desired).all(axis=1)].tolist()
        ]
        entities.append(_world("desired", stamp, spheres=marks))
        if run.parents is not None:
            followers = np.flatnonzero(run.parents >= 0)
            pairs = np.stack([z[followers], z[run.parents[followers]]], axis=1)
            ok = np.isfinite(pairs).all(axis=(1, 2))
            kind = fm.LinePrimitiveLineType.LineList
            line = _line(kind, pairs[ok].reshape(-1, 2), _LINK)
            entities.append(_world("links", stamp, lines=[line]))
        if self._marks.shape[0]:
            entities.append(_world("marks", stamp, spheres=self._marks_at(float(traj.t[k]))))
        if run.arena is not None:
            (x0, y0), (x1, y1) = run.arena
            box = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
            kind = fm.LinePrimitiveLineType.LineLoop
            entities.append(_world("arena", stamp, lines=[_line(kind, box, _ARENA, 0.02)]))
        end = int(np.searchsorted(self.samples, k, side="right"))
        begin = max(0, end - TRAIL_POINTS)
        strip = fm.LinePrimitiveLineType.LineStrip
        trails = [
            fm.LinePrimitive(
                type=strip,
                pose=_identity(),
                thickness=0.015 if j == len(self._tracks) - 1 else 0.01,
                points=[p for p in track[begin:end] if p is not None],
                color=_PATH if j == len(self._tracks) - 1 else _TRAIL,
            )
            for j, track in enumerate(self._tracks)
        ]
        entities.append(_world("trails", stamp, lines=trails))
        return fm.SceneUpdate(entities=entities)

    def _marks_at(self, t: float) -> list[fm.SpherePrimitive]:
        """The marks the camera measured in the frame at ``t`` (their file keeps 6 decimals)."""
        times = self._marks[:, 0]
        lo, hi = np.searchsorted(times, [t - MARK_TIME_TOLERANCE, t + MARK_TIME_TOLERANCE])
        return [
            fm.SpherePrimitive(
                pose=fm.Pose(
                    position=fm.Vector3(x=x, y=y, z=0.0), orientation=fm.Quaternion(w=1.0)
                ),
                size=fm.Vector3(x=d, y=d, z=0.005),
                color=_MARK,
            )
            for _, x, y, d in self._marks[lo:hi].tolist()
            if math.isfinite(x) and math.isfinite(y) and math.isfinite(d)
        ]


def _point_list(xy: FloatArray) -> list[fm.Point3 | None]:
    """A point per row of ``xy (k, 2)``, None for a row with NaN."""
    return [
        fm.Point3(x=x, y=y, z=0.0) if math.isfinite(x) and math.isfinite(y) else None
        for x, y in xy.tolist()
    ]
