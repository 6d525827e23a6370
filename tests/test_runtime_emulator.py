"""Emulated Creates on real pseudo-terminals, driven by the real serial driver (pyserial).

Time is virtual (:class:`~formtrack.runtime.clock.VirtualClock`): before each jump the clock
waits until every emulated robot has received and acted on what was written to its port (event
ordering, not sleeping), so every time below is exact and nothing depends on the machine's
speed.
"""

from __future__ import annotations

import math
import os
import pty
from pathlib import Path

import numpy as np
import pytest
import serial

from formtrack.errors import RobotLinkError
from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.emulation.emulator import LINK_LOG, UPDATE_PERIOD, EmulatedFleet
from formtrack.runtime.emulation.world import World
from formtrack.runtime.robots import oi
from formtrack.runtime.robots.serial_link import CreateLink, SerialFleet

L = 0.258  # the Create's wheel separation (m), non-unit on purpose
START = np.array([[0.3, -0.2, 0.4], [1.1, 0.7, -1.3]])


def _log(folder: Path) -> list[list[str]]:
    lines = (folder / LINK_LOG).read_text().splitlines()
    assert lines[0] == "t,robot,opcode,name,values,note"
    return [line.split(",") for line in lines[1:]]


def _tick(t: float) -> float:
    """The emulated robot's first update at or after ``t`` (origin 0)."""
    return math.ceil(t / UPDATE_PERIOD - 1e-9) * UPDATE_PERIOD


def _synced(fleet: EmulatedFleet, links: list[CreateLink], clock: VirtualClock) -> None:
    """Make every jump of ``clock`` wait until each robot has acted on what its link wrote."""
    for emulated, link in zip(fleet.robots, links, strict=True):
        clock.add_sync(lambda e=emulated, p=link: e.wait_for(p.bytes_written))


@pytest.fixture
def rig(tmp_path: Path):  # type: ignore[no-untyped-def]
    clock = VirtualClock(0.0)
    world = World(START.copy(), L, clock.now())
    fleet = EmulatedFleet(world, clock, tmp_path, origin=0.0, axle_length=L, flush_interval=0.0)
    yield world, fleet, clock, tmp_path
    fleet.close()


def test_handshake_then_drive_direct_moves_the_robot(rig) -> None:  # type: ignore[no-untyped-def]
    world, fleet, clock, folder = rig
    link = SerialFleet.open(fleet.ports, clock=clock)
    _synced(fleet, link.links, clock)
    assert [r.mode for r in fleet.robots] == ["safe", "safe"]
    start = clock.now()
    link.send(np.array([[0.2, 0.2], [0.15, -0.15]]))
    clock.sleep_until(start + 0.3)
    stopped = clock.now()
    link.stop()
    clock.sleep_until(stopped + 0.05)
    poses = world.poses_at(clock.now())
    driven = _tick(stopped) - _tick(start)  # both commands act at the next 15 ms update
    moved = np.hypot(*(poses[0, :2] - START[0, :2]))
    assert moved == pytest.approx(0.2 * driven, abs=1e-12)
    np.testing.assert_allclose(poses[0, 2], START[0, 2], atol=1e-12)  # straight ahead
    np.testing.assert_allclose(poses[1, :2], START[1, :2], atol=1e-12)  # turning in place
    assert poses[1, 2] == pytest.approx(START[1, 2] + 0.3 / L * driven, abs=1e-12)
    rows = _log(folder)
    r1 = [(r[2], r[3], r[4]) for r in rows if r[1] == "1"]
    assert r1[:3] == [("128", "start", ""), ("131", "safe", ""), ("142", "sensors", "35")]
    assert r1[3] == ("145", "drive_direct", "200 200")
    assert r1[-1] == ("145", "drive_direct", "0 0")
    link.close()


@pytest.mark.parametrize("offset", [0.0, 0.004, 0.0149, 0.015])
def test_commands_take_effect_at_the_next_15_ms_update(rig, offset: float) -> None:  # type: ignore[no-untyped-def]
    world, fleet, clock, _ = rig
    link = SerialFleet.open(fleet.ports, clock=clock)
    _synced(fleet, link.links, clock)
    clock.sleep_until(0.06 + offset)
    sent = clock.now()
    link.links[0].drive(300, 300)
    clock.sleep_until(sent + 0.05)
    later = clock.now()
    x = world.poses_at(later)[0]
    travelled = np.hypot(x[0] - START[0, 0], x[1] - START[0, 1])
    assert travelled == pytest.approx(0.3 * (later - _tick(sent)), abs=1e-12)
    link.close()


def test_wheel_speeds_are_clamped_and_ignored_in_passive_mode(rig) -> None:  # type: ignore[no-untyped-def]
    world, fleet, clock, folder = rig
    robot = fleet.robots[0]
    port = serial.Serial(fleet.ports[0], 57600, timeout=1.0)
    raw = bytes([145, 0x03, 0xE8, 0xFC, 0x18])  # 1000, -1000 mm/s: beyond the limit
    written = port.write(bytes([128]) + raw) or 0  # Passive mode: drive ignored
    robot.wait_for(written)
    clock.sleep_until(clock.now() + 0.05)
    world.poses_at(clock.now())
    assert np.all(world.wheels()[0] == 0)
    written += port.write(bytes([132]) + raw) or 0  # Full mode
    robot.wait_for(written)
    clock.sleep_until(clock.now() + 0.05)
    world.poses_at(clock.now())
    np.testing.assert_array_equal(world.wheels()[0], [0.5, -0.5])
    port.write(oi.sensors(35) + oi.sensors(41))
    reply = port.read(3)
    assert reply == bytes([3, 0x01, 0xF4])  # full mode, requested right velocity 500
    port.close()
    notes = [r[5] for r in _log(folder) if r[3] == "drive_direct"]
    assert notes == ["ignored in passive mode", ""]


@pytest.mark.parametrize("every", [0.004, 0.007, 0.015, 0.02])
def test_the_link_never_sends_faster_than_the_update_period(rig, every: float) -> None:  # type: ignore[no-untyped-def]
    _, fleet, clock, folder = rig
    link = CreateLink(fleet.ports[0], 0, clock=clock)
    link.open()
    _synced(fleet, [link, CreateLink(fleet.ports[1], 1, clock=clock)], clock)
    drives = 60
    for _ in range(drives):
        link.drive(100, 100)
        clock.sleep_until(clock.now() + every)
    link.close()
    fleet.robots[0].wait_for(link.bytes_written)
    times = [float(r[0]) for r in _log(folder) if r[3] == "drive_direct" and r[1] == "1"]
    gaps = np.diff(times[:-1])  # the last one is close()'s stop, after the interval
    # Received when sent (the clock waits for the robot): the first drive whose period has
    # come goes out, the others in between are coalesced.
    expected = math.ceil(0.015 / every - 1e-9) * every
    np.testing.assert_allclose(gaps, expected, atol=2e-6)  # the log's six decimals
    assert link.commands_sent == len(times)
    assert link.commands_coalesced == drives - (len(times) - 1)


def test_unplugging_a_robot_fails_its_link_and_the_others_stop(rig) -> None:  # type: ignore[no-untyped-def]
    _, fleet, clock, folder = rig
    link = SerialFleet.open(fleet.ports, clock=clock)
    _synced(fleet, link.links, clock)
    link.send(np.array([[0.1, 0.1], [0.1, 0.1]]))
    clock.sleep_until(clock.now() + 0.03)
    fleet.unplug(1)
    with pytest.raises(RobotLinkError, match=r"robot 2 on /dev/.*: link lost"):
        for _ in range(10):
            link.send(np.array([[0.1, 0.1], [0.1, 0.1]]))
            clock.sleep_until(clock.now() + 0.016)
    link.stop()
    clock.sleep_until(clock.now() + 0.05)
    rows = _log(folder)
    assert [r[3] for r in rows if r[1] == "2"][-1] == "unplugged"
    last1 = [r for r in rows if r[1] == "1" and r[3] == "drive_direct"][-1]
    assert last1[4] == "0 0"
    link.close()


def test_a_missing_port_is_a_one_line_link_error() -> None:
    with pytest.raises(RobotLinkError, match=r"^robot 1: cannot open serial port /dev/nope0 \("):
        SerialFleet.open(["/dev/nope0"])


def test_a_robot_that_does_not_answer_is_an_error_at_start() -> None:
    master, slave = pty.openpty()  # a port with nothing behind it
    try:
        with pytest.raises(RobotLinkError, match=r"does not answer .* switched on, paired"):
            SerialFleet.open([os.ttyname(slave)], reply_timeout=0.2)
    finally:
        os.close(master)
        os.close(slave)
