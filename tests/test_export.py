"""``formtrack export``: every sample of a run folder's ``trajectory.csv`` comes back, to the
last bit, from the MCAP file (read with ``mcap`` and ``mcap-protobuf-support``) and from the
ROS 2 bag (read with ``rosbags``), for point robots, sampled unicycles and a live run; bad
input is one line, exit status 2, nothing written."""

from __future__ import annotations

import json
import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("foxglove")
pytest.importorskip("rosbags")
pytest.importorskip("mcap_protobuf")
import yaml
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from formtrack._types import Trajectory
from formtrack.cli import main
from formtrack.formats import record
from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.emulation.world import World
from formtrack.runtime.loop import run_live
from formtrack.runtime.rig import controller_config, loop_settings
from formtrack.runtime.robots.sim_link import SimulatedLink
from formtrack.runtime.source import WorldPoseSource
from formtrack.scenario import Scenario, load_scenario, parse_scenario
from formtrack.workflows.export import export_run
from formtrack.workflows.live import write_live_run
from formtrack.workflows.records import read_trajectory_csv
from formtrack.workflows.runs import run_scenario

ARENA = [[-0.7, -0.4], [3.1, 2.3]]


def _scenario(name: str, t_final: float, **changes: Any) -> Scenario:
    data = load_scenario(name).to_dict()
    data["simulation"]["t_final"] = t_final
    data["control"].update(k=1.7, km=0.6)
    data.update(changes)
    return parse_scenario(data)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A point-robot run (gamma2, approximate velocities), a sampled unicycle run, and a
    lock-step emulated live run with an arena and its logs (events, frames, metrics)."""
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for key, name, t_final in [
        ("points", "paper-fig5b", 2.5),
        ("unicycles", "paper-exp3-sampled", 1.6),
    ]:
        s = _scenario(name, t_final)
        out[key] = run_scenario(s, root / key, figures=False).folder
    s = _scenario("paper-exp1-sampled", 1.2, live={"safety": {"arena": ARENA}})
    folder = root / "live"
    cfg = controller_config(s)
    clock = VirtualClock()
    world = World(s.initial_states(), cfg.model.axle_length, clock.now())
    link = SimulatedLink(world, clock)
    source = WorldPoseSource(world, clock, 125.0, cfg.model.l, s.build_sensing())
    try:
        result = run_live(
            cfg, source, link, folder, loop_settings(s, 1.2), watch_clock=VirtualClock()
        )
    finally:
        link.close()
    write_live_run(result)
    (folder / "scenario.yaml").write_text(s.to_yaml())
    out["live"] = folder
    return out


KINDS = ["points", "unicycles", "live"]


def _mcap(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, str]]:
    """Messages by topic as ``(log_time, decoded)`` and each topic's schema name."""
    decode = DecoderFactory()
    by_topic: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    schemas = {}
    with open(path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            assert schema is not None
            schemas[channel.topic] = schema.name
            if channel.message_encoding == "json":
                value: Any = json.loads(message.data)
            else:
                decoder = decode.decoder_for(channel.message_encoding, schema)
                assert decoder is not None
                value = decoder(message.data)
            by_topic[channel.topic].append((message.log_time, value))
    return by_topic, schemas


def _ns(traj: Trajectory) -> list[int]:
    return [round(float(t) * 1e9) for t in traj.t]


def _stamp_ns(stamp: Any) -> int:
    nanos = stamp.nanos if hasattr(stamp, "nanos") else stamp.nanosec
    return int(stamp.seconds if hasattr(stamp, "seconds") else stamp.sec) * 10**9 + int(nanos)


def _heading(q: Any) -> float:
    return 2 * math.atan2(q.z, q.w)


def _same_angle(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(np.angle(np.exp(1j * (a - b))), 0.0, atol=1e-14)


def _json_values(values: list[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


@pytest.mark.parametrize("kind", KINDS)
def test_the_mcap_file_holds_every_sample_exactly(
    kind: str, runs: dict[str, Path], tmp_path: Path
) -> None:
    folder = runs[kind]
    out = export_run(folder, "mcap", tmp_path / "new" / "run.mcap")  # its folder made
    traj = read_trajectory_csv(folder / "trajectory.csv")
    T, n = traj.t.shape[0], traj.n_robots
    unicycle = traj.states.shape[-1] == 3
    msgs, schemas = _mcap(out)
    ns = _ns(traj)
    for i in range(n):
        topic = f"/formtrack/robot_{i + 1}/pose"
        assert schemas[topic] == "foxglove.PoseInFrame"
        got = msgs[topic]
        assert [t for t, _ in got] == ns and [_stamp_ns(m.timestamp) for _, m in got] == ns
        xy = np.array([[m.pose.position.x, m.pose.position.y] for _, m in got])
        np.testing.assert_array_equal(xy, traj.states[:, i, :2])
        assert all(m.frame_id == "world" for _, m in got)
        if unicycle:
            _same_angle(
                np.array([_heading(m.pose.orientation) for _, m in got]), traj.states[:, i, 2]
            )
    assert schemas["/formtrack/tf"] == "foxglove.FrameTransforms"
    tf = msgs["/formtrack/tf"]
    assert len(tf) == T
    for k, (_, m) in enumerate(tf):
        frames = {f.child_frame_id: f for f in m.transforms}
        assert all(f.parent_frame_id == "world" for f in m.transforms)
        for i in range(n):
            robot = frames[f"robot_{i + 1}"].translation
            assert (robot.x, robot.y) == tuple(traj.states[k, i, :2])
            if unicycle:
                alpha = frames[f"alpha_{i + 1}"].translation
                assert (alpha.x, alpha.y) == tuple(traj.outputs[k, i])
        assert len(frames) == (2 * n if unicycle else n)
    for topic, expected in [
        ("/formtrack/path", traj.reference[:, None]),
        ("/formtrack/desired", traj.outputs - traj.errors),
        ("/formtrack/robots", traj.states[..., :2]),
    ]:
        assert schemas[topic] == "foxglove.PosesInFrame"
        got = np.array([[[p.position.x, p.position.y] for p in m.poses] for _, m in msgs[topic]])
        np.testing.assert_array_equal(got, expected)
    errors = [m for _, m in msgs["/formtrack/errors"]]
    assert schemas["/formtrack/errors"] == "formtrack.Errors" and len(errors) == T
    np.testing.assert_array_equal([m["t"] for m in errors], traj.t)
    np.testing.assert_array_equal([m["ex"] for m in errors], traj.errors[..., 0])
    np.testing.assert_array_equal([m["ey"] for m in errors], traj.errors[..., 1])
    np.testing.assert_allclose(
        [m["norm"] for m in errors], np.hypot(*np.moveaxis(traj.errors, -1, 0)), rtol=1e-15
    )
    commands = [m for _, m in msgs["/formtrack/commands"]]
    assert len(commands) == T
    names = ["v", "w", "wr", "wl"] if unicycle else ["ux", "uy"]
    table = (
        np.concatenate([traj.commands[..., :2], traj.extras["wheels"]], -1)
        if unicycle
        else traj.commands
    )
    for j, name in enumerate(names):
        got = np.array([_json_values(m[name]) for m in commands])
        np.testing.assert_array_equal(got, table[..., j])
    scene = msgs["/formtrack/scene"]
    assert schemas["/formtrack/scene"] == "foxglove.SceneUpdate"
    assert [t for t, _ in scene] == [ns[k] for k in record.scene_samples(traj.t)]
    ids = {e.id for e in scene[-1][1].entities}
    assert {f"robot_{i + 1}" for i in range(n)} | {"links", "trails", "desired"} <= ids
    assert ("arena" in ids) == (kind == "live")
    metrics = json.loads((folder / "metrics.json").read_text())
    assert [m for _, m in msgs["/formtrack/metrics"]] == [metrics]


def test_a_live_run_keeps_its_events_and_frame_timing(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    folder = runs["live"]
    msgs, schemas = _mcap(export_run(folder, "mcap", tmp_path / "run.mcap"))
    events = [json.loads(line) for line in (folder / "events.jsonl").read_text().splitlines()]
    assert [m for _, m in msgs["/formtrack/events"]] == events
    assert [t for t, _ in msgs["/formtrack/events"]] == [round(e["t"] * 1e9) for e in events]
    frames = np.loadtxt(folder / "frames.csv", delimiter=",", skiprows=1, ndmin=2)
    timing = [m for _, m in msgs["/formtrack/timing"]]
    assert len(timing) == frames.shape[0] > 10
    np.testing.assert_array_equal([m["t"] for m in timing], frames[:, 1])
    np.testing.assert_array_equal([m["latency_ms"] for m in timing], frames[:, 8])
    assert schemas["/formtrack/timing"] == "formtrack.FrameTiming"


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("kind", KINDS)
def test_the_ros2_bag_holds_every_sample_exactly(
    kind: str, storage: str, runs: dict[str, Path], tmp_path: Path
) -> None:
    folder = runs[kind]
    out = export_run(folder, "rosbag2", tmp_path / "bag", storage=storage)
    traj = read_trajectory_csv(folder / "trajectory.csv")
    T, n = traj.t.shape[0], traj.n_robots
    unicycle = traj.states.shape[-1] == 3
    ns = _ns(traj)
    store = get_typestore(Stores.ROS2_JAZZY)
    by_topic: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with Reader(out) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            by_topic[conn.topic].append((stamp, store.deserialize_cdr(raw, conn.msgtype)))
    for i in range(1, n + 1):
        assert types[f"/formtrack/robot_{i}/pose"] == "geometry_msgs/msg/PoseStamped"
        assert types[f"/formtrack/robot_{i}/command"] == "geometry_msgs/msg/Twist"
        assert types[f"/formtrack/robot_{i}/error"] == "geometry_msgs/msg/PointStamped"
    assert types["/formtrack/path"] == "nav_msgs/msg/Path"
    assert types["/tf"] == "tf2_msgs/msg/TFMessage"
    for i in range(n):
        poses = by_topic[f"/formtrack/robot_{i + 1}/pose"]
        assert [t for t, _ in poses] == ns == [_stamp_ns(m.header.stamp) for _, m in poses]
        xy = np.array([[m.pose.position.x, m.pose.position.y] for _, m in poses])
        np.testing.assert_array_equal(xy, traj.states[:, i, :2])
        if unicycle:
            _same_angle(
                np.array([_heading(m.pose.orientation) for _, m in poses]), traj.states[:, i, 2]
            )
        twist = [m for _, m in by_topic[f"/formtrack/robot_{i + 1}/command"]]
        second = [m.angular.z if unicycle else m.linear.y for m in twist]
        np.testing.assert_array_equal(
            np.array([[m.linear.x for m in twist], second]).T, traj.commands[:, i, :2]
        )
        errors = [m for _, m in by_topic[f"/formtrack/robot_{i + 1}/error"]]
        np.testing.assert_array_equal([[m.point.x, m.point.y] for m in errors], traj.errors[:, i])
        assert [_stamp_ns(m.header.stamp) for m in errors] == ns
    reference = [m for _, m in by_topic["/formtrack/reference"]]
    np.testing.assert_array_equal([[m.point.x, m.point.y] for m in reference], traj.reference)
    ((_, path),) = by_topic["/formtrack/path"]
    np.testing.assert_array_equal(
        [[p.pose.position.x, p.pose.position.y] for p in path.poses], traj.reference
    )
    assert [_stamp_ns(p.header.stamp) for p in path.poses] == ns
    assert len(by_topic["/tf"]) == T
    if kind == "live":
        lines = (folder / "events.jsonl").read_text().splitlines()
        assert [json.loads(m.data) for _, m in by_topic["/formtrack/events"]] == [
            json.loads(x) for x in lines
        ]
    _check_metadata(out, storage, {t: len(m) for t, m in by_topic.items()})


def _check_metadata(bag: Path, storage: str, counts: dict[str, int]) -> None:
    """The fields ``ros2 bag info`` reads, filled in."""
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == storage
    assert [(bag / p).is_file() for p in info["relative_file_paths"]] == [True]
    assert info["relative_file_paths"][0].startswith(bag.name)  # named after the bag
    assert info["message_count"] == sum(counts.values())
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {name: t["message_count"] for name, t in topics.items()} == counts
    for t in topics.values():
        meta = t["topic_metadata"]
        assert meta["serialization_format"] == "cdr" and meta["type"].count("/msg/") == 1
        (qos,) = meta["offered_qos_profiles"]
        assert qos["reliability"] == "reliable" and qos["history"] == "keep_last"
        assert qos["durability"] == (
            "transient_local" if meta["name"] == "/formtrack/path" else "volatile"
        )


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.parent.iterdir()) + sorted(
        p.name for p in folder.iterdir()
    )


@pytest.mark.parametrize("to", ["mcap", "rosbag2"])
def test_bad_input_is_one_line_and_writes_nothing(
    to: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    garbled = tmp_path / "garbled"
    garbled.mkdir()
    (garbled / "trajectory.csv").write_text("t,mx,my,x1,y1,ex1,ey1,ux1,uy1\n0,1,2,3\n")
    backwards = tmp_path / "backwards"
    backwards.mkdir()
    (backwards / "trajectory.csv").write_text(
        "t,mx,my,x1,y1,ex1,ey1,ux1,uy1\n0.5,1,2,3,4,5,6,7,8\n0.25,1,2,3,4,5,6,7,8\n"
    )
    cases = [
        (tmp_path / "nowhere", "no such folder"),
        (empty, "not a run folder"),
        (garbled, "columns"),
        (backwards, "t must increase"),
    ]
    before = _listing(empty)
    for folder, why in cases:
        assert main(["export", str(folder), "--to", to]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("formtrack: error:") and why in err, err
    assert _listing(empty) == before
    assert sorted(p.name for p in garbled.iterdir()) == ["trajectory.csv"]


@pytest.mark.parametrize("to", ["mcap", "rosbag2"])
def test_an_existing_output_is_kept_without_force(
    to: str, runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / ("x.mcap" if to == "mcap" else "bag")
    if to == "mcap":
        out.write_text("keep me")
    else:
        out.mkdir()
        (out / "keep").write_text("keep me")
    args = ["export", str(runs["points"]), "--to", to, "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pass --force" in err
    kept = out if to == "mcap" else out / "keep"
    assert kept.read_text() == "keep me"
    assert main([*args, "--force", "--quiet"]) == 0
    assert capsys.readouterr() == ("", "")
    assert not (out / "keep").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no temporary left


def test_a_scenario_of_another_fleet_is_refused(
    tmp_path: Path, runs: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "mixed"
    folder.mkdir()
    (folder / "trajectory.csv").write_bytes((runs["points"] / "trajectory.csv").read_bytes())
    (folder / "scenario.yaml").write_text(load_scenario("fleet-10k-gamma2").to_yaml())
    assert main(["export", str(folder), "--to", "mcap"]) == 2
    assert "has 10000 robots but trajectory.csv has 3" in capsys.readouterr().err
    assert not (folder / "run.mcap").exists()


def test_without_the_formats_extra_the_command_names_it(
    runs: dict[str, Path], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for module, to in [("foxglove", "mcap"), ("rosbags", "rosbag2")]:
        with monkeypatch.context() as m:
            m.setitem(sys.modules, module, None)  # import raises ImportError
            assert main(["export", str(runs["points"]), "--to", to]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "pip install 'formtrack[formats]'" in err and module in err


def _panels(node: Any) -> list[str]:
    return [node] if isinstance(node, str) else _panels(node["first"]) + _panels(node["second"])


def test_the_shipped_foxglove_layout_shows_exported_topics(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    layout = json.loads((Path(__file__).parents[1] / "docs" / "foxglove-layout.json").read_text())
    panels = _panels(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    assert {p.split("!")[0] for p in panels} >= {"3D", "Plot"}
    written: set[str] = set()
    for kind in KINDS:
        written |= set(_mcap(export_run(runs[kind], "mcap", tmp_path / f"{kind}.mcap"))[0])
    for panel, config in layout["configById"].items():
        if panel.startswith("3D!"):
            assert config["followTf"] == "world"
            assert set(config["topics"]) <= written
        for series in config.get("paths", []):
            topic, _, field = series["value"].partition(".")
            assert topic in written and field.split("[")[0] in record.SCHEMAS[topic]["properties"]
        if "topicPath" in config:
            assert config["topicPath"] in written


@given(st.floats(0.0, 1e6))
def test_a_time_splits_into_seconds_and_nanoseconds(t: float) -> None:
    sec, nsec = record.sec_nsec(t)
    assert 0 <= nsec < 10**9 and sec * 10**9 + nsec == record.nanoseconds(t)
    assert abs(sec + nsec * 1e-9 - t) <= 1e-9 + 1e-15 * t


@given(st.floats(-50.0, 50.0))
def test_a_heading_survives_its_quaternion(theta: float) -> None:
    x, y, z, w = record.yaw_quaternion(theta)
    assert x == y == 0.0 and math.isclose(z * z + w * w, 1.0, rel_tol=1e-15)
    assert abs(math.remainder(2 * math.atan2(z, w) - theta, 2 * math.pi)) < 1e-13


def test_run_mcap_writes_the_run_with_its_velocity_estimates(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    s = _scenario("paper-fig5b", 1.5)
    result = run_scenario(s, tmp_path / "run", figures=False, mcap=True)
    traj = result.trajectory
    assert traj.deltas is not None
    msgs, schemas = _mcap(result.folder / "run.mcap")
    estimates = [m for _, m in msgs["/formtrack/estimates"]]
    assert schemas["/formtrack/estimates"] == "formtrack.VelocityEstimateErrors"
    assert [t for t, _ in msgs["/formtrack/estimates"]] == _ns(traj)
    np.testing.assert_array_equal([_json_values(m["dx"]) for m in estimates], traj.deltas[..., 0])
    np.testing.assert_array_equal([_json_values(m["dy"]) for m in estimates], traj.deltas[..., 1])
    csv = read_trajectory_csv(result.folder / "trajectory.csv")
    for i in range(csv.n_robots):
        xy = [
            [m.pose.position.x, m.pose.position.y]
            for _, m in msgs[f"/formtrack/robot_{i + 1}/pose"]
        ]
        np.testing.assert_array_equal(xy, csv.states[:, i])
    assert (
        main(["run", "paper-fig5a", "--metrics-only", "--mcap", "--out", str(tmp_path / "m")]) == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--mcap" in err and not (tmp_path / "m").exists()


def test_a_robot_the_camera_lost_has_no_pose_while_lost(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    folder = tmp_path / "lost"
    folder.mkdir()
    lines = (runs["live"] / "trajectory.csv").read_text().splitlines()
    header = lines[0].split(",")
    lost = [header.index(c) for c in ("x2", "y2", "theta2", "p2", "q2")]
    rows = [line.split(",") for line in lines[1:]]
    for row in rows[5:9]:
        for j in lost:
            row[j] = "nan"
    (folder / "trajectory.csv").write_text(
        "\n".join([lines[0], *(",".join(r) for r in rows)]) + "\n"
    )
    traj = read_trajectory_csv(folder / "trajectory.csv")
    msgs, _ = _mcap(export_run(folder, "mcap"))
    seen = [ns for ns, ok in zip(_ns(traj), np.isfinite(traj.states[:, 1, 0]), strict=True) if ok]
    assert [t for t, _ in msgs["/formtrack/robot_2/pose"]] == seen and len(seen) == len(rows) - 4
    assert [len(m.poses) for _, m in msgs["/formtrack/robots"]][4:10] == [3, 2, 2, 2, 2, 3]
    frames = [{f.child_frame_id for f in m.transforms} for _, m in msgs["/formtrack/tf"]]
    assert "robot_2" not in frames[6] and "robot_2" in frames[9]
    assert msgs["/formtrack/errors"][6][1]["ex"][1] is not None  # the error is the CSV's
    # the camera's marks of a frame are drawn at that frame (detections.csv: 6 decimals)
    assert not any(e.id == "marks" for _, m in msgs["/formtrack/scene"] for e in m.entities)
    k = int(record.scene_samples(traj.t)[3])
    marks = [
        [traj.t[k], 1.25, -0.5, 0.06],
        [traj.t[k], 0.75, 2.0, 0.05],
        [traj.t[k + 1], 9.0, 9.0, 0.06],
    ]
    found = [f"{t:.6f},0,0,{x},{y},{d}" for t, x, y, d in marks]
    text = "\n".join(["t,u,v,x,y,diameter", *found, "0.5,1,2"])  # a cut last line too
    (folder / "detections.csv").write_text(text + "\n")
    scene = [m for _, m in _mcap(export_run(folder, "mcap", force=True))[0]["/formtrack/scene"]]
    drawn = [
        [(s.pose.position.x, s.pose.position.y, s.size.x) for s in e.spheres]
        for m in scene
        for e in m.entities
        if e.id == "marks"
    ]
    assert drawn[3] == [(1.25, -0.5, 0.06), (0.75, 2.0, 0.05)]
    assert all(d == [] for j, d in enumerate(drawn) if j != 3)
    with Reader(export_run(folder, "rosbag2")) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/formtrack/robot_2/pose"] == len(seen) and counts[
        "/formtrack/robot_1/pose"
    ] == len(rows)
