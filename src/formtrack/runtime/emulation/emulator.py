"""Hardware-in-the-loop emulation of iRobot Creates on pseudo-terminals.

Each :class:`EmulatedCreate` owns a pty pair: the real serial driver opens the slave side as
it would open ``/dev/rfcomm0``, and a thread per robot reads the master side byte for byte,
decodes the Open Interface (:mod:`formtrack.runtime.robots.oi`) and acts as the robot would:

* modes: Start puts the OI in Passive; Safe/Full (and Control) enable the actuators; drive
  commands in Off or Passive mode are ignored, as on the robot;
* Drive Direct and Drive set the wheel rim speeds, clamped to +-500 mm/s, which take effect at
  the robot's next update (every 15 ms), and the robot moves in the shared
  :class:`~formtrack.runtime.emulation.world.World`;
* Sensors is answered (OI mode, requested velocities, battery; the rest zero).

Every command received is appended to ``link.log`` (``t, robot, opcode, name, values,
note``; t in seconds since the run's origin, robots numbered from 1). :meth:`unplug` closes
the robot's pty, as when a Bluetooth adapter is pulled: writes to the port then fail, and the
robot keeps its last wheel speeds (the OI has no link watchdog).
"""

from __future__ import annotations

import contextlib
import math
import os
import pty
import select
import struct
import threading
import tty
from pathlib import Path

from formtrack.errors import OutputError
from formtrack.runtime.clock import Clock
from formtrack.runtime.emulation.world import World
from formtrack.runtime.lines import LineWriter
from formtrack.runtime.robots import oi
from formtrack.runtime.runlog import FLUSH_INTERVAL

#: The Create's update period (s): commands take effect at the next update.
UPDATE_PERIOD = 0.015
LINK_LOG = "link.log"
LINK_LOG_HEADER = "t,robot,opcode,name,values,note"


class EmulatedCreate:
    """One emulated Create on a pseudo-terminal.

    Parameters
    ----------
    robot : row of the robot (0-based; logged as ``robot + 1``)
    world : where the robot moves
    clock : the run's clock
    log : the shared ``link.log`` writer
    origin : clock time (s) that ``link.log`` counts from
    model : ``"create"`` or ``"create2"`` (Create 2 also knows Stop, 173)
    update_period : seconds between the robot's updates (0: commands act at once)
    axle_length : wheel separation L (m), for the Drive command's radius
    """

    def __init__(
        self,
        robot: int,
        world: World,
        clock: Clock,
        log: LineWriter,
        origin: float = 0.0,
        model: str = "create",
        update_period: float = UPDATE_PERIOD,
        axle_length: float = 0.25,
    ) -> None:
        self.robot = robot
        self.model = model
        self.mode = "off"
        self._world, self._clock, self._log = world, clock, log
        self._origin, self._period, self._L = origin, update_period, axle_length
        self._decoder = oi.Decoder()
        self._requested = (0, 0, 0, 32768)  # right, left (Drive Direct), velocity, radius
        self._master, self._slave = pty.openpty()
        tty.setraw(self._slave)  # no echo or line editing before the driver configures it
        self.port = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._cond = threading.Condition()
        self._received = 0
        self._busy = False
        self.unplugged = False
        self._thread = threading.Thread(target=self._run, name=f"create-{robot + 1}", daemon=True)
        self._thread.start()

    def wait_for(self, total_bytes: int, timeout: float = 2.0) -> None:
        """Block until ``total_bytes`` bytes have been received and acted on (lock-step runs)."""
        with self._cond:
            self._cond.wait_for(
                lambda: (self._received >= total_bytes and not self._busy) or self.unplugged,
                timeout,
            )

    def unplug(self) -> None:
        """Close the pty: the port goes dead; the robot keeps its last wheel speeds."""
        self._shutdown("pty closed")

    def close(self) -> None:
        """Close the pty at the end of a run (not logged as an unplug)."""
        self._shutdown(None)

    def _shutdown(self, note: str | None) -> None:
        if self.unplugged:
            return
        with self._cond:
            self.unplugged = True
            self._cond.notify_all()
        os.write(self._wake_w, b"x")
        self._thread.join(2.0)
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            os.close(fd)
        if note is not None:
            self._write_log("", "unplugged", "", note)

    # ------------------------------------------------------------------ the robot's thread

    def _run(self) -> None:
        while True:
            try:
                ready, _, _ = select.select([self._master, self._wake_r], [], [])
            except (OSError, ValueError):
                return
            if self._wake_r in ready:
                return
            with self._cond:
                self._busy = True
            try:
                data = os.read(self._master, 4096)
            except OSError:
                data = b""
            now = self._clock.now()
            for cmd in self._decoder.feed(data):
                self._act(cmd, now)
            with self._cond:
                self._received += len(data)
                self._busy = False
                self._cond.notify_all()
            if not data:
                return

    def _act(self, cmd: oi.Command, now: float) -> None:
        note = ""
        if cmd.opcode == oi.START:
            self.mode = "passive"
        elif cmd.opcode in (oi.SAFE, oi.CONTROL):
            note = "" if self.mode != "off" else "ignored: send Start first"
            self.mode = "safe" if self.mode != "off" else "off"
        elif cmd.opcode == oi.FULL:
            note = "" if self.mode != "off" else "ignored: send Start first"
            self.mode = "full" if self.mode != "off" else "off"
        elif cmd.opcode == oi.STOP:
            if self.model == "create2":
                self.mode = "off"
                self._drive(0, 0, now)
            else:
                note = "not an opcode of the original Create"
        elif cmd.opcode in (oi.DRIVE_DIRECT, oi.DRIVE):
            if self.mode in ("safe", "full"):
                right, left = (
                    cmd.values if cmd.opcode == oi.DRIVE_DIRECT else self._arc(*cmd.values)
                )
                self._drive(right, left, now)
                if cmd.opcode == oi.DRIVE:
                    self._requested = (right, left, cmd.values[0], cmd.values[1])
            else:
                note = f"ignored in {self.mode} mode"
        elif cmd.opcode == oi.SENSORS:
            self._answer(cmd.values[0])
        elif cmd.name == "unknown":
            note = "not an opcode"
        values = " ".join(str(v) for v in cmd.values)
        self._write_log(str(cmd.opcode), cmd.name, values, note, now)

    def _drive(self, right: int, left: int, now: float) -> None:
        right, left = oi.clamp_speed(right), oi.clamp_speed(left)
        self._requested = (right, left, *self._requested[2:])
        self._world.set_wheels(self.robot, self._effective(now), right / 1000.0, left / 1000.0)

    def _effective(self, now: float) -> float:
        """The robot's next update at or after ``now``."""
        if self._period <= 0:
            return now
        ticks = math.ceil((now - self._origin) / self._period - 1e-9)
        return self._origin + ticks * self._period

    def _arc(self, velocity: int, radius: int) -> tuple[int, int]:
        """Wheel speeds of Drive(velocity, radius) (mm/s, mm)."""
        if radius in (32768, 32767):
            return velocity, velocity
        if radius == -1:
            return -velocity, velocity
        if radius == 1:
            return velocity, -velocity
        half = 500.0 * self._L  # L/2 in mm
        right = round(velocity * (radius + half) / radius)
        return right, round(velocity * (radius - half) / radius)

    def _answer(self, packet: int) -> None:
        ids = oi.PACKET_GROUPS.get(packet, range(packet, packet + 1))
        out = b"".join(self._packet(p) for p in ids if p in oi.PACKET_SIZES)
        if out:
            os.write(self._master, out)

    def _packet(self, packet: int) -> bytes:
        codes = {"off": 0, "passive": 1, "safe": 2, "full": 3}
        right, left, velocity, radius = self._requested
        signed = {41: right, 42: left, 39: velocity, 22: 16000, 25: 2500, 26: 2700}
        if packet == oi.PACKET_OI_MODE:
            return bytes([codes[self.mode]])
        if packet == 40:
            return (radius & 0xFFFF).to_bytes(2, "big")
        if packet in signed:
            return struct.pack(">h", signed[packet])
        return bytes(oi.PACKET_SIZES[packet])

    def _write_log(
        self, opcode: str, name: str, values: str, note: str, now: float | None = None
    ) -> None:
        t = (self._clock.now() if now is None else now) - self._origin
        with contextlib.suppress(OutputError):  # a full disk: the loop reports its own log
            self._log.write(f"{t:.6f},{self.robot + 1},{opcode},{name},{values},{note}")


class EmulatedFleet:
    """n emulated Creates sharing one world and one ``link.log``.

    Parameters
    ----------
    world : the robots' world (its row i is robot i)
    clock : the run's clock
    folder : where ``link.log`` goes
    origin : clock time (s) that ``link.log`` counts from
    model : ``"create"`` or ``"create2"``
    update_period : the robots' update period (s)
    axle_length : wheel separation (m)
    flush_interval : longest time a ``link.log`` line waits before it is flushed (s)
    """

    def __init__(
        self,
        world: World,
        clock: Clock,
        folder: Path,
        origin: float = 0.0,
        model: str = "create",
        update_period: float = UPDATE_PERIOD,
        axle_length: float = 0.25,
        flush_interval: float = FLUSH_INTERVAL,
    ) -> None:
        self.log = LineWriter(folder / LINK_LOG, LINK_LOG_HEADER, flush_interval)
        self.robots = [
            EmulatedCreate(i, world, clock, self.log, origin, model, update_period, axle_length)
            for i in range(world.n_robots)
        ]

    @property
    def ports(self) -> list[str]:
        """The serial device of each robot, to open with the real driver."""
        return [r.port for r in self.robots]

    def unplug(self, robot: int) -> None:
        """Pull robot ``robot``'s (0-based) link."""
        self.robots[robot].unplug()

    def close(self) -> None:
        """Close every pty and ``link.log``."""
        for r in self.robots:
            r.close()
        self.log.close()
