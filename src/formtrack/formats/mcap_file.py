"""A run as Foxglove messages in an MCAP file, written with the Foxglove SDK.

The channels live in their own :class:`foxglove.Context`, so an export never mixes with
another sink of the process (a live server, say); the same :class:`Channels` can feed any
sink of that context. Log times are the run's sample times (ns since the run's start).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import foxglove
import foxglove.channels as fc
import foxglove.messages as fm
import numpy as np

from formtrack._types import FloatArray
from formtrack.formats import record as r
from formtrack.formats.scene import Scene

__all__ = ["Channels", "log_run", "write_mcap"]


def _timestamp(t: float) -> fm.Timestamp:
    sec, nsec = r.sec_nsec(t)
    return fm.Timestamp(sec, nsec)


def _pose(x: float, y: float, theta: float) -> fm.Pose:
    qx, qy, qz, qw = r.yaw_quaternion(theta)
    return fm.Pose(
        position=fm.Vector3(x=x, y=y, z=0.0),
        orientation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw),
    )


def _json_channel(topic: str, context: foxglove.Context) -> foxglove.Channel:
    schema = r.SCHEMAS[topic]
    data = json.dumps(schema).encode()
    return foxglove.Channel(
        topic,
        schema=foxglove.Schema(name=schema["title"], encoding="jsonschema", data=data),
        message_encoding="json",
        context=context,
    )


def _log_json(
    channel: foxglove.Channel, msg: Mapping[str, Any], t: float, clean: bool = True
) -> None:
    """``msg`` as JSON at run time ``t``; ``clean=False`` for a message made JSON-ready (the
    per-sample ones: plain floats, None for NaN)."""
    data = json.dumps(r.clean(msg) if clean else msg, allow_nan=False, default=str).encode()
    channel.log(data, log_time=r.nanoseconds(t))


@dataclass
class Channels:
    """The Foxglove channels of one run (docs/formats.md)."""

    context: foxglove.Context
    n: int
    unicycle: bool
    tf: fc.FrameTransformsChannel
    poses: list[fc.PoseInFrameChannel]
    robots: fc.PosesInFrameChannel
    desired: fc.PosesInFrameChannel
    path: fc.PosesInFrameChannel
    scene: fc.SceneUpdateChannel
    errors: foxglove.Channel
    commands: foxglove.Channel
    estimates: foxglove.Channel
    events: foxglove.Channel
    timing: foxglove.Channel
    metrics: foxglove.Channel

    @classmethod
    def open(cls, context: foxglove.Context, n: int, unicycle: bool) -> Channels:
        """Create every channel in ``context`` for ``n`` robots."""
        ctx = context
        return cls(
            ctx,
            n,
            unicycle,
            tf=fc.FrameTransformsChannel(r.TF, context=ctx),
            poses=[
                fc.PoseInFrameChannel(r.robot_topic(i, "pose"), context=ctx)
                for i in range(1, n + 1)
            ],
            robots=fc.PosesInFrameChannel(r.ROBOTS, context=ctx),
            desired=fc.PosesInFrameChannel(r.DESIRED, context=ctx),
            path=fc.PosesInFrameChannel(r.PATH, context=ctx),
            scene=fc.SceneUpdateChannel(r.SCENE, context=ctx),
            errors=_json_channel(r.ERRORS, ctx),
            commands=_json_channel(r.COMMANDS, ctx),
            estimates=_json_channel(r.ESTIMATES, ctx),
            events=_json_channel(r.EVENTS, ctx),
            timing=_json_channel(r.TIMING, ctx),
            metrics=_json_channel(r.METRICS, ctx),
        )

    def log_sample(self, run: r.RunData, k: int, scene: Scene | None = None) -> None:
        """Log sample ``k`` of ``run`` on every per-sample channel (and ``scene``'s update)."""
        traj = run.trajectory
        t = float(traj.t[k])
        ns = r.nanoseconds(t)
        stamp = _timestamp(t)
        xy = traj.states[k, :, :2]
        theta = traj.states[k, :, 2] if self.unicycle else np.zeros(self.n)
        seen = np.isfinite(xy).all(axis=1) & np.isfinite(theta)
        transforms: list[fm.FrameTransform] = []
        poses: list[fm.Pose] = []
        for i in np.flatnonzero(seen).tolist():
            x, y, th = float(xy[i, 0]), float(xy[i, 1]), float(theta[i])
            pose = _pose(x, y, th)
            transforms.append(_transform(stamp, r.robot_frame(i + 1), x, y, th))
            if self.unicycle:
                p, q = traj.outputs[k, i].tolist()
                transforms.append(_transform(stamp, r.alpha_frame(i + 1), p, q, th))
            self.poses[i].log(
                fm.PoseInFrame(timestamp=stamp, frame_id=r.WORLD, pose=pose), log_time=ns
            )
            poses.append(pose)
        self.tf.log(fm.FrameTransforms(transforms=transforms), log_time=ns)
        self.robots.log(_poses(stamp, poses), log_time=ns)
        desired = traj.outputs[k] - traj.errors[k]  # z_i* of eq. (2)
        self.desired.log(_poses(stamp, _points(desired)), log_time=ns)
        self.path.log(_poses(stamp, _points(traj.reference[k][None])), log_time=ns)
        _log_json(self.errors, r.error_message(traj, k), t, clean=False)
        _log_json(self.commands, r.command_message(traj, k), t, clean=False)
        estimate = r.estimate_message(traj, k)
        if estimate is not None:
            _log_json(self.estimates, estimate, t, clean=False)
        if scene is not None:
            self.scene.log(scene.update(k), log_time=ns)

    def log_event(self, event: Mapping[str, Any], t: float) -> None:
        """Log one event at run time ``t`` (s)."""
        _log_json(self.events, event, t)

    def log_timing(self, msg: Mapping[str, Any], t: float) -> None:
        """Log one frame's timing at run time ``t`` (s)."""
        _log_json(self.timing, msg, t)

    def log_metrics(self, metrics: Mapping[str, Any], t: float) -> None:
        """Log the run's final metrics at ``t`` (s)."""
        _log_json(self.metrics, metrics, t)


def _transform(
    stamp: fm.Timestamp, child: str, x: float, y: float, theta: float
) -> fm.FrameTransform:
    qx, qy, qz, qw = r.yaw_quaternion(theta)
    return fm.FrameTransform(
        timestamp=stamp,
        parent_frame_id=r.WORLD,
        child_frame_id=child,
        translation=fm.Vector3(x=x, y=y, z=0.0),
        rotation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw),
    )


def _points(xy: FloatArray) -> list[fm.Pose]:
    """Poses with identity orientation at the finite rows of ``xy (k, 2)``."""
    keep = np.isfinite(xy).all(axis=1)
    return [_pose(float(x), float(y), 0.0) for x, y in xy[keep].tolist()]


def _poses(stamp: fm.Timestamp, poses: list[fm.Pose]) -> fm.PosesInFrame:
    return fm.PosesInFrame(timestamp=stamp, frame_id=r.WORLD, poses=poses)


def log_run(
    channels: Channels, run: r.RunData, pace: Callable[[float], None] | None = None
) -> None:
    """Log all of ``run`` on ``channels`` in time order: events and frame timings between the
    samples they fall among, the metrics at the last sample time. ``pace(t)`` is called
    before the messages of run time ``t`` (s) are logged (a player waits there)."""
    traj = run.trajectory
    t0 = float(traj.t[0])
    events = sorted(run.events, key=lambda e: r.event_time(e, t0))
    timing = list(r.timing_messages(run.timing)) if run.timing is not None else []
    scene = Scene(run)
    at = set(scene.samples.tolist())
    ev = tm = 0
    for k in range(traj.t.shape[0]):
        t = float(traj.t[k])
        if pace is not None:
            pace(t)
        while ev < len(events) and r.event_time(events[ev], t0) <= t:
            channels.log_event(events[ev], r.event_time(events[ev], t0))
            ev += 1
        while tm < len(timing) and timing[tm][0] <= t:
            channels.log_timing(timing[tm][1], timing[tm][0])
            tm += 1
        channels.log_sample(run, k, scene if k in at else None)
    for e in events[ev:]:
        channels.log_event(e, r.event_time(e, t0))
    for t, msg in timing[tm:]:
        channels.log_timing(msg, t)
    if run.metrics is not None:
        channels.log_metrics(run.metrics, max(traj.t_final, t0))


def write_mcap(run: r.RunData, path: Path) -> None:
    """Write ``run`` to the MCAP file ``path`` (created or replaced: give a temporary name,
    see :func:`formtrack.files.atomic_output`), messages in time order (:func:`log_run`)."""
    traj = run.trajectory
    ctx = foxglove.Context()
    writer = foxglove.open_mcap(path, allow_overwrite=True, context=ctx)
    try:
        meta = {"name": run.name, "robots": str(traj.n_robots), **run.metadata}
        writer.write_metadata("formtrack", {k: str(v) for k, v in meta.items()})
        log_run(Channels.open(ctx, traj.n_robots, run.unicycle), run)
    finally:
        writer.close()
