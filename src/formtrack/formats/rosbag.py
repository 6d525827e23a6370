"""A run as a ROS 2 bag of standard messages, written with ``rosbags`` (pure Python).

Topics (docs/formats.md): ``/tf`` (``tf2_msgs/msg/TFMessage``: world -> robot_i, and
world -> alpha_i for unicycles), per robot ``/formtrack/robot_i/pose``
(``geometry_msgs/msg/PoseStamped``), ``/formtrack/robot_i/command``
(``geometry_msgs/msg/Twist``: unicycles v in linear.x and w in angular.z, point robots u_i in
linear.x, linear.y), ``/formtrack/robot_i/error`` (``geometry_msgs/msg/PointStamped``: e_i),
``/formtrack/reference`` (``geometry_msgs/msg/PointStamped``: m(t)), ``/formtrack/path``
(``nav_msgs/msg/Path``: the whole m(t), once, latched), and ``std_msgs/msg/String`` JSON on
``/formtrack/events``, ``/formtrack/timing``, ``/formtrack/metrics``. Header stamps and bag
times are the run's sample times (since the run's start).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.stores import ros2_jazzy as ros

from formtrack._types import FloatArray
from formtrack.formats import record as r

__all__ = ["STORAGES", "write_rosbag2"]

# The ROS 2 (Jazzy) message classes, by their ROS names.
Time = ros.builtin_interfaces__msg__Time
Point = ros.geometry_msgs__msg__Point
PointStamped = ros.geometry_msgs__msg__PointStamped
Pose = ros.geometry_msgs__msg__Pose
PoseStamped = ros.geometry_msgs__msg__PoseStamped
Quaternion = ros.geometry_msgs__msg__Quaternion
Transform = ros.geometry_msgs__msg__Transform
TransformStamped = ros.geometry_msgs__msg__TransformStamped
Twist = ros.geometry_msgs__msg__Twist
Vector3 = ros.geometry_msgs__msg__Vector3
PathMsg = ros.nav_msgs__msg__Path
Header = ros.std_msgs__msg__Header
String = ros.std_msgs__msg__String
TFMessage = ros.tf2_msgs__msg__TFMessage

#: ``--storage`` names and the rosbags plugins.
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}

_INFINITE = QosTime(sec=9223372036, nsec=854775807)  # rmw's "infinite" duration


def _qos(latched: bool = False) -> Qos:
    """A reliable profile; ``latched``: transient local, so a late subscriber gets it."""
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=1 if latched else 10,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=_INFINITE,
        lifespan=_INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_INFINITE,
        avoid_ros_namespace_conventions=False,
    )


def _header(t: float, frame: str = r.WORLD) -> Header:
    sec, nsec = r.sec_nsec(t)
    return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame)


def _quaternion(theta: float) -> Quaternion:
    x, y, z, w = r.yaw_quaternion(theta)
    return Quaternion(x=x, y=y, z=z, w=w)


def _pose(t: float, x: float, y: float, theta: float) -> PoseStamped:
    return PoseStamped(
        header=_header(t),
        pose=Pose(position=Point(x=x, y=y, z=0.0), orientation=_quaternion(theta)),
    )


def _transform(t: float, child: str, x: float, y: float, theta: float) -> TransformStamped:
    return TransformStamped(
        header=_header(t),
        child_frame_id=child,
        transform=Transform(translation=Vector3(x=x, y=y, z=0.0), rotation=_quaternion(theta)),
    )


def _point(t: float, xy: FloatArray) -> PointStamped:
    x, y = xy.tolist()
    return PointStamped(header=_header(t), point=Point(x=x, y=y, z=0.0))


def _twist(command: FloatArray, unicycle: bool) -> Twist:
    """``[v, w]`` as linear.x, angular.z; a point robot's ``[ux, uy]`` as linear.x, y."""
    a, b = command[:2].tolist()
    if unicycle:
        return Twist(linear=Vector3(x=a, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=b))
    return Twist(linear=Vector3(x=a, y=b, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0))


class _Bag:
    """An open writer and its typestore; ``write`` serialises a message at a run time."""

    def __init__(self, writer: Writer):
        self.writer = writer
        self.store = get_typestore(Stores.ROS2_JAZZY)

    def topic(self, name: str, msgtype: str, latched: bool = False) -> Connection:
        return self.writer.add_connection(
            name, msgtype, typestore=self.store, offered_qos_profiles=[_qos(latched)]
        )

    def write(self, conn: Connection, t: float, msg: Any) -> None:
        data = self.store.serialize_cdr(msg, msg.__msgtype__)
        self.writer.write(conn, r.nanoseconds(t), data)

    def json(self, conn: Connection, t: float, obj: Mapping[str, Any]) -> None:
        text = json.dumps(r.clean(obj), allow_nan=False, default=str)
        self.write(conn, t, String(data=text))


def write_rosbag2(run: r.RunData, path: Path, storage: str = "mcap") -> None:
    """Write ``run`` as a ROS 2 bag (a folder: ``metadata.yaml`` and one storage file) at
    ``path``, which must not exist. ``storage``: ``"mcap"`` or ``"sqlite3"``."""
    traj = run.trajectory
    n = traj.n_robots
    writer = Writer(path, version=9, storage_plugin=STORAGES[storage])
    writer.set_custom_data("formtrack.name", run.name)
    with writer:
        bag = _Bag(writer)
        tf = bag.topic("/tf", "tf2_msgs/msg/TFMessage")
        robots = range(1, n + 1)
        pose = [
            bag.topic(r.robot_topic(i, "pose"), "geometry_msgs/msg/PoseStamped") for i in robots
        ]
        cmd = [bag.topic(r.robot_topic(i, "command"), "geometry_msgs/msg/Twist") for i in robots]
        err = [
            bag.topic(r.robot_topic(i, "error"), "geometry_msgs/msg/PointStamped") for i in robots
        ]
        ref = bag.topic("/formtrack/reference", "geometry_msgs/msg/PointStamped")
        path_topic = bag.topic(r.PATH, "nav_msgs/msg/Path", latched=True)
        t0 = float(traj.t[0])
        whole = [
            _pose(float(t), float(x), float(y), 0.0)
            for t, (x, y) in zip(traj.t, traj.reference.tolist(), strict=True)
        ]
        bag.write(path_topic, t0, PathMsg(header=_header(t0), poses=whole))
        theta = traj.states[..., 2] if run.unicycle else np.zeros(traj.states.shape[:2])
        for k in range(traj.t.shape[0]):
            t = float(traj.t[k])
            transforms = []
            for i in range(n):
                x, y = traj.states[k, i, :2].tolist()
                th = float(theta[k, i])
                if math.isfinite(x) and math.isfinite(y) and math.isfinite(th):
                    bag.write(pose[i], t, _pose(t, x, y, th))
                    transforms.append(_transform(t, r.robot_frame(i + 1), x, y, th))
                    if run.unicycle:
                        p, q = traj.outputs[k, i].tolist()
                        transforms.append(_transform(t, r.alpha_frame(i + 1), p, q, th))
                bag.write(cmd[i], t, _twist(traj.commands[k, i], run.unicycle))
                bag.write(err[i], t, _point(t, traj.errors[k, i]))
            bag.write(tf, t, TFMessage(transforms=transforms))
            bag.write(ref, t, _point(t, traj.reference[k]))
        if run.events:
            events = bag.topic(r.EVENTS, "std_msgs/msg/String")
            for e in run.events:
                bag.json(events, r.event_time(e, t0), e)
        if run.timing is not None:
            timing = bag.topic(r.TIMING, "std_msgs/msg/String")
            for t, msg in r.timing_messages(run.timing):
                bag.json(timing, t, msg)
        if run.metrics is not None:
            bag.json(bag.topic(r.METRICS, "std_msgs/msg/String"), traj.t_final, run.metrics)
