"""The live loop end to end through the emulator: emulated Creates on real pseudo-terminals,
the real serial driver, the synthetic camera and the real tracker (no mocks).

* with ideal timing (a virtual clock, commands acting at once, perfect poses through the
  sampled engine's sensing model) a live run reproduces the sampled-data engine exactly;
* in real time, an Experiment preset converges like its simulation;
* a killed run keeps its log up to the last second, its emulated hardware exits, and
  ``formtrack recover`` rebuilds its record; an unplugged robot or a hidden one stops every
  robot, with the reason recorded; SIGTERM stops cleanly.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import patient_live_scenario

pytest.importorskip("cv2")
from formtrack.cli.live import main, write_live_run
from formtrack.errors import RobotLinkError, SafetyStop
from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.emulation.emulator import EmulatedFleet
from formtrack.runtime.emulation.world import World
from formtrack.runtime.loop import run_live
from formtrack.runtime.rig import controller_config, emulated_rig, loop_settings
from formtrack.runtime.robots.serial_link import SerialFleet
from formtrack.runtime.robots.sim_link import SimulatedLink
from formtrack.runtime.source import WorldPoseSource
from formtrack.scenario import Scenario, load_scenario, parse_scenario
from formtrack.sim import simulate
from formtrack.workflows.preflight import planned_scenario
from formtrack.workflows.records import read_trajectory_csv


def _link_log(folder: Path) -> dict[int, list[list[str]]]:
    rows = [r.split(",") for r in (folder / "link.log").read_text().splitlines()[1:]]
    out: dict[int, list[list[str]]] = {}
    for r in rows:
        out.setdefault(int(r[1]), []).append(r)
    return out


def _last_drive(rows: list[list[str]]) -> str:
    return [r for r in rows if r[3] == "drive_direct"][-1][4]


def _with_live(name: str, **live: Any) -> Scenario:
    data = load_scenario(name).to_dict()
    data["live"] = live
    return parse_scenario(data)


@pytest.mark.parametrize("name", ["paper-exp1-sampled", "paper-exp3-sampled", "paper-exp4-sampled"])
@pytest.mark.parametrize("via", ["pty", "software"])
def test_lockstep_live_run_reproduces_the_sampled_engine(
    name: str, via: str, tmp_path: Path
) -> None:
    s = load_scenario(name)
    cfg = controller_config(s)
    clock = VirtualClock()
    world = World(s.initial_states(), cfg.model.axle_length, clock.now())
    fleet = None
    if via == "pty":
        fleet = EmulatedFleet(world, clock, tmp_path, update_period=0.0)
        link: Any = SerialFleet.open(fleet.ports, command_interval=0.0, clock=clock)
        for emulated, port in zip(fleet.robots, link.links, strict=True):
            clock.add_sync(lambda e=emulated, p=port: e.wait_for(p.bytes_written))
    else:
        link = SimulatedLink(world, clock)
    source = WorldPoseSource(world, clock, 125.0, cfg.model.l, s.build_sensing())
    try:
        # the stall watchdog on a clock that never moves: lock-step has no real time to stall
        result = run_live(
            cfg, source, link, tmp_path, loop_settings(s, 2.0), watch_clock=VirtualClock()
        )
    finally:
        link.close()
        if fleet is not None:
            fleet.close()
    sim = simulate(planned_scenario(s, 2.0))
    live = result.trajectory
    assert live is not None and result.stop_reason == "completed"
    assert live.t.shape == sim.t.shape == (251,)
    np.testing.assert_allclose(live.t, sim.t, atol=1e-12)
    np.testing.assert_allclose(live.states, sim.extras["measured"], atol=1e-12)  # what it saw
    np.testing.assert_allclose(live.commands, sim.commands, atol=1e-12)  # what it sent
    np.testing.assert_allclose(world.poses_at(2.0 + 1e-9), sim.states[-1], atol=1e-12)
    if fleet is not None:
        robots = _link_log(tmp_path)
        assert all(_last_drive(rows) == "0 0" for rows in robots.values())


def test_emulated_real_time_run_converges_like_the_simulation(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code = main(
        [
            "live",
            str(patient_live_scenario(tmp_path, "paper-exp2-sampled")),
            "--emulate",
            "--duration",
            "3.5",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    timing = metrics["timing"]
    assert timing["stop_reason"] == metrics["stop_reason"] == "completed"
    for key in ("latency_ms_p50", "latency_ms_p99", "deadline_misses", "dropped_frames"):
        assert key in timing
    live = read_trajectory_csv(out / "trajectory.csv")
    # However many frames the machine's speed let through: every one controlled is in the
    # record and was sent, and the run lasted its duration in the camera's time.
    sent = np.loadtxt(out / "commands.csv", delimiter=",", skiprows=1, ndmin=2)
    assert timing["frames"] == live.t.size == sent.shape[0] > 1
    np.testing.assert_allclose(live.t, sent[:, 0], atol=1e-6)
    assert live.t[-1] >= 3.5 - 1e-9
    sim = simulate(load_scenario("paper-exp2-sampled"))
    e_live = np.sqrt((live.errors**2).sum(axis=(1, 2)))
    e_sim = np.interp(live.t, sim.t, np.sqrt((sim.errors**2).sum(axis=(1, 2))))
    assert e_live[-1] < 0.5 * e_live[0]  # converging
    np.testing.assert_allclose(e_live[live.t > 1.0], e_sim[live.t > 1.0], rtol=0.08, atol=0.01)
    for i in range(3):
        z_sim = np.stack([np.interp(live.t, sim.t, sim.outputs[:, i, j]) for j in (0, 1)], -1)
        assert np.abs(live.outputs[:, i] - z_sim).max() < 0.04
    truth = np.loadtxt(out / "truth.csv", delimiter=",", skiprows=1)
    poses = np.loadtxt(out / "poses.csv", delimiter=",", skiprows=1)
    err = [
        np.hypot(
            poses[:, 1 + 4 * i] - truth[:, 1 + 3 * i], poses[:, 2 + 4 * i] - truth[:, 2 + 3 * i]
        )
        for i in range(3)
    ]
    assert np.max(err) < 1e-3  # the tracker in the loop: under a millimetre
    robots = _link_log(out)
    assert sorted(robots) == [1, 2, 3]
    assert all(_last_drive(rows) == "0 0" for rows in robots.values())
    assert (out / "scenario.yaml").is_file() and (out / "calibration.yaml").is_file()


def _start(out: Path, duration: float) -> subprocess.Popen[bytes]:
    # a real-time run that a loaded machine pausing it does not end (its claims are not stalls)
    scenario = patient_live_scenario(out.parent, "paper-exp1-sampled")
    cmd = [sys.executable, "-m", "formtrack.cli.live", "live", str(scenario), "--emulate"]
    cmd += ["--duration", str(duration), "--out", str(out), "--quiet"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _last_complete_t(path: Path, column: int) -> float | None:
    """The time in the last complete line of a log file (None before the first)."""
    if not path.is_file():
        return None
    text = path.read_text()
    lines = text.split("\n")
    width = lines[0].count(",")
    lines = lines[1:-1]  # not the header, nor the line being written
    complete = [line for line in lines if line.count(",") == width]
    return float(complete[-1].split(",")[column]) if complete else None


def _wait_for_frames(out: Path, t_run: float, proc: subprocess.Popen[bytes]) -> float:
    """Wait (60 s at most: a safety net) until ``frames.csv`` holds a frame at ``t_run`` s
    or later; return the time of the last frame it holds."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        t = _last_complete_t(out / "frames.csv", 1)
        if t is not None and t >= t_run:
            return t
        time.sleep(0.05)
    raise AssertionError(f"the live run did not reach t = {t_run} s")


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.is_file() else []


def _alive(pid: int) -> bool:
    stat = Path(f"/proc/{pid}/stat")
    try:
        return stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited
    except (FileNotFoundError, IndexError):
        return False


def test_a_killed_run_keeps_its_log_and_formtrack_recover_rebuilds_its_record(
    tmp_path: Path,
) -> None:
    out = tmp_path / "killed"
    proc = _start(out, 30.0)
    try:
        seen = _wait_for_frames(out, 2.0, proc)  # flushed: on disk whatever happens next
        testbed = _children(proc.pid)  # the emulated robots and camera, in their own process
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        proc.kill()
    start = json.loads((out / "events.jsonl").read_text().splitlines()[0])
    assert start["event"] == "start"
    # The logs are written in the same frame and flushed on the same interval (0.2 s): each
    # keeps what it held when frames.csv was seen at `seen`, within two intervals.
    for name, column in (("poses.csv", 0), ("frames.csv", 1), ("commands.csv", 0)):
        last_t = _last_complete_t(out / name, column)
        assert last_t is not None and last_t >= seen - 0.4, name
    assert not (out / "metrics.json").exists()  # killed: no chance to finish
    deadline = time.monotonic() + 5
    while any(_alive(pid) for pid in testbed) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert testbed and not any(_alive(pid) for pid in testbed)  # it noticed, and exited
    assert len((out / "link.log").read_text().splitlines()) > 100

    cmd = [sys.executable, "-m", "formtrack", "recover", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "killed: the log ends at t = " in done.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["recovered"] is True and metrics["engine"] == "live"
    assert metrics["stop_reason"].startswith("killed: the log ends at t = ")
    # The replay is the run's own controller: it agrees with what was sent, within a 1 mm/s
    # step of one wheel (the log's rounded poses may tip a wheel speed to the next mm/s).
    assert metrics["recovered_command_mismatch"] <= 1e-3 / 0.25 + 1e-9
    assert "e_tilde" in metrics and metrics["timing"]["latency_ms_p99"] > 0
    traj = read_trajectory_csv(out / "trajectory.csv")
    poses = np.loadtxt(out / "poses.csv", delimiter=",", skiprows=1, max_rows=traj.t.size + 200)
    commands = np.loadtxt(out / "commands.csv", delimiter=",", skiprows=1, max_rows=traj.t.size)
    assert traj.t[-1] > 1.5 and metrics["timing"]["frames"] == traj.t.size
    np.testing.assert_allclose(traj.t, commands[:, 0])
    np.testing.assert_allclose(traj.commands, commands[:, 1:].reshape(-1, 3, 4)[..., :2])
    rows = np.searchsorted(poses[:, 0], traj.t)
    measured = poses[rows, 1:].reshape(-1, 3, 4)
    seen = measured[..., 3] > 0.5
    np.testing.assert_allclose(traj.states[seen], measured[..., :3][seen])
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert again.returncode == 2
    assert again.stderr.strip().endswith(
        "already has metrics.json (the run finished); --force rebuilds it"
    )


def test_sigterm_stops_every_robot_then_closes_the_log(tmp_path: Path) -> None:
    out = tmp_path / "term"
    proc = _start(out, 30.0)
    try:
        _wait_for_frames(out, 1.0, proc)
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(20)
    finally:
        proc.kill()
    assert code == 130
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stop_reason"] == "terminated (SIGTERM)"
    assert (out / "trajectory.csv").is_file()
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    assert events[-1]["event"] == "stop" and events[-1]["reason"] == "terminated (SIGTERM)"
    assert all(_last_drive(rows) == "0 0" for rows in _link_log(out).values())


class _WatchedLink:
    """The rig's :class:`SerialFleet`, noting for every ``send`` what one robot's link did:
    ``"wrote"`` a command, ``"held"`` it back (its command interval), or ``"failed"``."""

    def __init__(self, fleet: SerialFleet, robot: int) -> None:
        self._fleet, self._link = fleet, fleet.links[robot]
        self.sends: list[str] = []

    def send(self, wheels: Any) -> None:
        before = self._link.commands_sent
        try:
            self._fleet.send(wheels)
        except RobotLinkError:
            self.sends.append("failed")
            raise
        self.sends.append("wrote" if self._link.commands_sent > before else "held")

    def __getattr__(self, name: str) -> Any:
        return getattr(self._fleet, name)


def _emulated_run(
    s: Scenario, folder: Path, duration: float, separate: bool = True, watch: int | None = None
) -> tuple[Any, _WatchedLink | None]:
    rig = emulated_rig(s, folder, separate_process=separate)
    link = rig.link if watch is None else _WatchedLink(rig.link, watch)
    try:
        result = run_live(
            controller_config(s),
            rig.source,
            link,
            folder,
            loop_settings(s, duration),
            truth=rig.truth,
            watch_clock=VirtualClock(),  # these runs are about their faults, not about stalls
        )
    finally:
        rig.close()
    write_live_run(result)
    return result, (link if isinstance(link, _WatchedLink) else None)


@pytest.mark.parametrize("separate", [True, False], ids=["testbed-process", "one-process"])
def test_unplugging_a_robot_stops_every_robot_and_records_why(
    tmp_path: Path, separate: bool
) -> None:
    s = _with_live(
        "paper-exp1-sampled", emulate={"faults": [{"type": "unplug", "robot": 2, "at": 1.0}]}
    )
    result, watched = _emulated_run(s, tmp_path, 3.0, separate, watch=1)
    assert isinstance(result.error, RobotLinkError)
    assert result.stop_reason.startswith("link: robot 2 on /dev/")
    assert "link lost" in result.stop_reason
    assert (
        json.loads((tmp_path / "metrics.json").read_text())["timing"]["stop_reason"]
        == result.stop_reason
    )
    robots = _link_log(tmp_path)
    assert robots[2][-1][3] == "unplugged"
    assert _last_drive(robots[1]) == "0 0" and _last_drive(robots[3]) == "0 0"
    # Stopped at the first frame after the unplug whose command went out to robot 2, in
    # sample order, not in wall time: the camera pulls the link before its first frame at or
    # after t = 1.0 s; every frame recorded from then on is one whose command robot 2's link
    # held back (its 15 ms interval; how many depends on how late the loop ran), and the
    # send after the last of them is the one that failed, ending the run.
    t = result.trajectory.t
    assert watched is not None and t.size > 0
    assert watched.sends[-1] == "failed" and "failed" not in watched.sends[:-1]
    assert len(watched.sends) == t.size + 1  # one send per recorded frame, then the failure
    after = [what for what, when in zip(watched.sends, t, strict=False) if when >= 1.0]
    assert after == ["held"] * len(after)
    assert "wrote" in watched.sends[: t.size - len(after)]  # it drove robot 2 before


def test_a_robot_hidden_from_the_camera_trips_the_watchdog(tmp_path: Path) -> None:
    s = _with_live(
        "paper-exp1-sampled",
        safety={"watchdog_timeout": 0.2},
        emulate={"faults": [{"type": "hide", "robot": 3, "at": 1.0}]},
    )
    result, _ = _emulated_run(s, tmp_path, 3.0)
    assert isinstance(result.error, SafetyStop)
    found = re.fullmatch(
        r"watchdog: robot 3 not seen for (\d\.\d{3}) s \(live\.safety\.watchdog_timeout 0\.2 s\)",
        result.stop_reason,
    )
    assert found is not None, result.stop_reason
    unseen = float(found.group(1))
    traj = result.trajectory
    seen = traj.extras["seen"] > 0.5
    assert seen[traj.t < 0.99].all()  # everyone seen before the robot hid ...
    assert not seen[traj.t >= 1.0 + 1 / 125, 2].any()  # ... and it, never after
    # The stop came at the first frame 0.2 s after robot 3 was last seen, before 1.0 s:
    last_seen = traj.t[seen[:, 2]][-1]
    assert unseen >= 0.2 and traj.t[-1] < last_seen + unseen and last_seen < 1.0 + 1 / 125
    assert all(_last_drive(rows) == "0 0" for rows in _link_log(tmp_path).values())
    events = (tmp_path / "events.jsonl").read_text()
    assert '"reason": "watchdog: robot 3' in events


def test_preflight_refuses_a_run_that_leaves_the_arena(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    s = _with_live("paper-exp1-sampled", safety={"arena": [[0.0, 0.0], [2.4, 0.86]]})
    path = tmp_path / "s.yaml"
    path.write_text(s.to_yaml())
    code = main(["live", str(path), "--emulate", "--duration", "5", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("formtrack: error: pre-flight: predicted boundary violation: robot 1")
    assert err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_hardware_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    calib = tmp_path / "calib.yaml"
    calib.write_text(
        "image_points: [[0, 0], [100, 0], [100, 100], [0, 100]]\nworld_points: [[0, 0], [1, 0], [1, 1], [0, 1]]\n"
    )
    frames = tmp_path / "frames"
    frames.mkdir()
    import cv2

    cv2.imwrite(str(frames / "f0.png"), np.zeros((48, 64), np.uint8))
    folder = {"source": "folder", "device": str(frames)}
    cases = [
        (
            {
                "robots": {"ports": ["/dev/nope1", "/dev/nope2", "/dev/nope3"]},
                "calibration": str(calib),
                "camera": folder,
            },
            "robot 1: cannot open serial port /dev/nope1",
        ),
        (
            {"robots": {"ports": ["/dev/a", "/dev/b", "/dev/c"]}, "calibration": "missing.yaml"},
            "calibration file",
        ),
        ({"calibration": str(calib)}, "live.robots.ports is empty"),
        (
            {
                "robots": {"ports": ["/dev/a", "/dev/b", "/dev/c"]},
                "calibration": str(calib),
                "camera": {"device": "/nope.mp4"},
            },
            "camera '/nope.mp4' cannot be opened",
        ),
    ]
    for live, message in cases:
        s = _with_live("paper-exp1-sampled", **live)
        path = tmp_path / "s.yaml"
        path.write_text(s.to_yaml())
        code = main(["live", str(path), "--duration", "2", "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert code == 2, err
        assert message in err and err.count("\n") == 1, err
