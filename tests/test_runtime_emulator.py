"""Emulated Creates on real pseudo-terminals, driven by the real serial driver (pyserial)."""

from __future__ import annotations

import os
import pty
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from formtrack.errors import RobotLinkError
from formtrack.runtime.clock import RealClock
from formtrack.runtime.emulation.emulator import LINK_LOG, EmulatedFleet
from formtrack.runtime.emulation.world import World
from formtrack.runtime.robots import oi
from formtrack.runtime.robots.serial_link import CreateLink, SerialFleet

L = 0.258  # the Create's wheel separation (m), non-unit on purpose


def _log(folder: Path) -> list[list[str]]:
    lines = (folder / LINK_LOG).read_text().splitlines()
    assert lines[0] == "t,robot,opcode,name,values,note"
    return [line.split(",") for line in lines[1:]]


@pytest.fixture
def rig(tmp_path: Path):  # type: ignore[no-untyped-def]
    clock = RealClock()
    t0 = clock.now()
    world = World(np.array([[0.3, -0.2, 0.4], [1.1, 0.7, -1.3]]), L, t0)
    fleet = EmulatedFleet(world, clock, tmp_path, origin=t0, axle_length=L, flush_interval=0.0)
    yield world, fleet, clock, tmp_path
    fleet.close()


def test_handshake_then_drive_direct_moves_the_robot(rig) -> None:  # type: ignore[no-untyped-def]
    world, fleet, clock, folder = rig
    link = SerialFleet.open(fleet.ports, clock=clock)
    assert [r.mode for r in fleet.robots] == ["safe", "safe"]
    start = clock.now()
    link.send(np.array([[0.2, 0.2], [0.15, -0.15]]))
    time.sleep(0.3)
    link.stop()
    time.sleep(0.05)
    end = clock.now()
    poses = world.poses_at(end)
    moved = np.hypot(*(poses[0, :2] - [0.3, -0.2]))
    assert 0.2 * 0.25 < moved < 0.2 * (end - start) + 1e-3  # ~0.06 m in the 0.3 s driven
    np.testing.assert_allclose(poses[1, :2], [1.1, 0.7], atol=1e-12)  # turning in place
    assert poses[1, 2] > -1.3 + 0.2  # right faster than left: counter-clockwise
    rows = _log(folder)
    r1 = [(r[2], r[3], r[4]) for r in rows if r[1] == "1"]
    assert r1[:3] == [("128", "start", ""), ("131", "safe", ""), ("142", "sensors", "35")]
    assert r1[3] == ("145", "drive_direct", "200 200")
    assert r1[-1] == ("145", "drive_direct", "0 0")
    link.close()


def test_commands_take_effect_at_the_next_15_ms_update(rig) -> None:  # type: ignore[no-untyped-def]
    world, fleet, clock, _ = rig
    link = SerialFleet.open(fleet.ports, clock=clock)
    origin = fleet.robots[0]._origin
    link.links[0].drive(300, 300)
    sent = clock.now()
    time.sleep(0.05)
    tick = origin + np.ceil((sent - origin) / 0.015) * 0.015
    later = clock.now()
    x = world.poses_at(later)[0]
    travelled = np.hypot(x[0] - 0.3, x[1] + 0.2)
    assert travelled == pytest.approx(0.3 * (later - tick), abs=0.3 * 0.004)
    link.close()


def test_wheel_speeds_are_clamped_and_ignored_in_passive_mode(rig) -> None:  # type: ignore[no-untyped-def]
    world, fleet, clock, folder = rig
    port = serial.Serial(fleet.ports[0], 57600, timeout=1.0)
    raw = bytes([145, 0x03, 0xE8, 0xFC, 0x18])  # 1000, -1000 mm/s: beyond the limit
    port.write(bytes([128]) + raw)  # Passive mode: drive ignored
    time.sleep(0.05)
    assert np.all(world.wheels()[0] == 0)
    port.write(bytes([132]) + raw)  # Full mode
    time.sleep(0.05)
    world.poses_at(clock.now())
    np.testing.assert_array_equal(world.wheels()[0], [0.5, -0.5])
    port.write(oi.sensors(35) + oi.sensors(41))
    reply = port.read(3)
    assert reply == bytes([3, 0x01, 0xF4])  # full mode, requested right velocity 500
    port.close()
    notes = [r[5] for r in _log(folder) if r[3] == "drive_direct"]
    assert notes == ["ignored in passive mode", ""]


def test_the_link_never_sends_faster_than_the_update_period(rig) -> None:  # type: ignore[no-untyped-def]
    _, fleet, clock, folder = rig
    link = CreateLink(fleet.ports[0], 0, clock=clock)
    link.open()
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end:
        link.drive(100, 100)
        time.sleep(0.004)
    link.close()
    times = [float(r[0]) for r in _log(folder) if r[3] == "drive_direct" and r[1] == "1"]
    assert len(times) >= 10
    assert np.diff(times).min() >= 0.015 - 0.002  # reception times, within scheduling noise
    assert link.commands_coalesced > 0


def test_unplugging_a_robot_fails_its_link_and_the_others_stop(rig) -> None:  # type: ignore[no-untyped-def]
    _, fleet, clock, folder = rig
    link = SerialFleet.open(fleet.ports, clock=clock)
    link.send(np.array([[0.1, 0.1], [0.1, 0.1]]))
    time.sleep(0.03)
    fleet.unplug(1)
    with pytest.raises(RobotLinkError, match=r"robot 2 on /dev/.*: link lost"):
        for _ in range(10):
            link.send(np.array([[0.1, 0.1], [0.1, 0.1]]))
            time.sleep(0.016)
    link.stop()
    time.sleep(0.05)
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
