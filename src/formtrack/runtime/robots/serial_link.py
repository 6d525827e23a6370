"""iRobot Create links over serial ports (pyserial): one port per robot.

Bluetooth serial adapters (the paper's set-up) show up as serial ports (``/dev/rfcomm0``,
``COM5``), so this one driver covers cables and Bluetooth. Opening a link sends Start, then
Safe or Full, and asks the robot for its OI mode: a robot that does not answer is an error at
start-up, not a silent failure mid-run. Drive Direct goes out no faster than the robot's
15 ms update period: a command that comes sooner waits (the newest one wins) until the period
has passed; a stop always goes out, after waiting out the period if it must.
"""

from __future__ import annotations

import contextlib
import os
import threading
from typing import Any, NoReturn

import numpy as np

from formtrack._types import FloatArray
from formtrack.errors import RobotLinkError
from formtrack.runtime.clock import Clock, RealClock
from formtrack.runtime.robots import oi
from formtrack.scenario.live import LinkSpec

#: Default baud rate of each robot model.
BAUD = {"create": 57600, "create2": 115200}
_LINK = LinkSpec()  # the defaults' one home: a scenario's live.robots
#: The Create's update period (s): the fastest useful command rate (``live.robots``' default).
COMMAND_INTERVAL = _LINK.command_interval
#: Seconds to wait for a sensor reply (``live.robots.reply_timeout``' default).
REPLY_TIMEOUT = _LINK.reply_timeout


def _serial_module() -> Any:
    try:
        import serial
    except ImportError:
        raise RobotLinkError(
            "the serial driver needs pyserial: pip install 'formtrack[live]'"
        ) from None
    return serial


class CreateLink:
    """The Open Interface link to one robot.

    Parameters
    ----------
    port : serial device (``/dev/rfcomm0``, ``/dev/ttyUSB0``, ``COM5``)
    robot : the robot's row (0-based; messages say ``robot + 1``)
    model : ``"create"`` (57600 baud) or ``"create2"`` (115200 baud)
    baud : override the model's baud rate
    mode : ``"safe"`` or ``"full"``
    command_interval : shortest time between two Drive Direct commands (s)
    reply_timeout : how long to wait for the robot's answer at start-up (s)
    write_timeout : a write that blocks longer than this means the link is lost (s)
    clock : the run's clock
    """

    def __init__(
        self,
        port: str,
        robot: int,
        *,
        model: str = "create",
        baud: int | None = None,
        mode: str = "safe",
        command_interval: float = COMMAND_INTERVAL,
        reply_timeout: float = REPLY_TIMEOUT,
        write_timeout: float = 0.1,
        clock: Clock | None = None,
    ) -> None:
        self.port, self.robot, self.model, self.mode = port, robot, model, mode
        self.baud = BAUD[model] if baud is None else baud
        self.command_interval = command_interval
        self._reply_timeout, self._write_timeout = reply_timeout, write_timeout
        self._clock: Clock = RealClock() if clock is None else clock
        self._serial: Any = None
        self._fd: int | None = None
        self._last_sent = -np.inf
        self._pending: tuple[int, int] | None = None
        self.bytes_written = 0
        self.commands_sent = 0
        self.commands_coalesced = 0
        self.alive = False

    @property
    def name(self) -> str:
        """``robot N on PORT`` for messages."""
        return f"robot {self.robot + 1} on {self.port}"

    def open(self) -> None:
        """Open the port, start the OI in the chosen mode and check that the robot answers."""
        serial = _serial_module()
        try:
            self._serial = serial.Serial(
                self.port,
                self.baud,
                timeout=self._reply_timeout,
                write_timeout=self._write_timeout,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise RobotLinkError(
                f"robot {self.robot + 1}: cannot open serial port {self.port} ({_reason(exc)})"
            ) from None
        self.alive = True
        fd = getattr(self._serial, "fd", None)
        self._fd = fd if isinstance(fd, int) and _nonblocking(fd) else None
        self._write(oi.start())
        self._clock.sleep_until(self._clock.now() + 0.02)  # the OI needs a moment after Start
        self._write(oi.mode(self.mode))
        self._serial.reset_input_buffer()
        self._write(oi.sensors(oi.PACKET_OI_MODE))
        try:
            reply = self._serial.read(1)
        except (serial.SerialException, OSError) as exc:
            self._fail(exc)
        if len(reply) != 1:
            self.close_port()
            raise RobotLinkError(
                f"{self.name} does not answer (no reply to the OI mode query within "
                f"{self._reply_timeout:g} s); is it switched on, paired, and at {self.baud} baud?"
            )
        got = oi.MODES.get(reply[0], str(reply[0]))
        if got != self.mode:
            self.close_port()
            raise RobotLinkError(
                f"{self.name} is in OI mode '{got}' after asking for '{self.mode}' (is it "
                "on its charger, or a wheel lifted?)"
            )

    def drive(self, right_mm_s: float, left_mm_s: float) -> None:
        """Drive Direct, at most once per ``command_interval`` (a newer command replaces a
        waiting one)."""
        self._pending = (oi.clamp_speed(right_mm_s), oi.clamp_speed(left_mm_s))
        self._send_if_due()

    def flush(self) -> None:
        """Send a waiting command if its period has come."""
        if self._pending is not None:
            self._send_if_due()

    def stop(self) -> None:
        """Zero wheel speeds now (after waiting out the update period if needed)."""
        if not self.alive:
            return
        self._clock.sleep_until(self._last_sent + self.command_interval)
        self._pending = None
        self._transmit(0, 0)

    def close(self) -> None:
        """Stop, hand the robot back (Passive mode; Stop on a Create 2) and close the port."""
        if self.alive:
            try:
                self.stop()
                self._write(oi.stop() if self.model == "create2" else oi.start())
            except RobotLinkError:
                pass
        self.close_port()

    def close_port(self) -> None:
        """Close the port without talking to the robot."""
        self.alive = False
        self._fd = None
        if self._serial is not None:
            with contextlib.suppress(OSError):
                self._serial.close()
            self._serial = None

    def _send_if_due(self) -> None:
        if self._pending is None or not self.alive:
            return
        if self._clock.now() - self._last_sent < self.command_interval - 1e-9:
            self.commands_coalesced += 1
            return
        right, left = self._pending
        self._pending = None
        self._transmit(right, left)

    def _transmit(self, right: int, left: int) -> None:
        self._write(oi.drive_direct(right, left))
        self._last_sent = self._clock.now()
        self.commands_sent += 1

    def _write(self, data: bytes) -> None:
        if self._serial is None:
            raise RobotLinkError(f"{self.name}: link is closed")
        serial = _serial_module()
        try:
            # pyserial's write with a write timeout costs a select() after every write, even
            # when the kernel took every byte; on a POSIX port the bytes go to its (non-
            # blocking) descriptor first, and only what the kernel did not take goes through
            # pyserial, timeout included.
            sent = 0
            fd = self._fd
            if fd is not None:
                with contextlib.suppress(BlockingIOError):
                    sent = os.write(fd, data)
            if sent < len(data):
                self._serial.write(data[sent:])
        except (serial.SerialException, OSError) as exc:
            self._fail(exc)
        self.bytes_written += len(data)

    def _fail(self, exc: BaseException) -> NoReturn:
        self.close_port()
        raise RobotLinkError(f"{self.name}: link lost ({_reason(exc)})") from None


def _nonblocking(fd: int) -> bool:
    """True when writes to ``fd`` never block (pyserial opens POSIX ports so)."""
    try:
        import fcntl  # POSIX only
    except ImportError:
        return False
    try:
        return bool(fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_NONBLOCK)
    except OSError:
        return False


def _reason(exc: BaseException) -> str:
    text = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
    return str(text).splitlines()[0]


class SerialFleet:
    """A :class:`~formtrack.runtime.interfaces.RobotLink` over one :class:`CreateLink` per robot.

    Thread-safe (the watchdog stops the robots from its own thread). After :meth:`stop` the
    fleet accepts no more commands: a stopped run stays stopped.
    """

    def __init__(self, links: list[CreateLink]) -> None:
        self.links = links
        self.n_robots = len(links)
        self._lock = threading.Lock()
        self.halted = False
        self.stop_errors: list[str] = []

    @classmethod
    def open(
        cls,
        ports: list[str],
        *,
        model: str = "create",
        baud: int | None = None,
        mode: str = "safe",
        command_interval: float = COMMAND_INTERVAL,
        reply_timeout: float = REPLY_TIMEOUT,
        clock: Clock | None = None,
    ) -> SerialFleet:
        """Open every robot's port in turn (closing the opened ones if one fails)."""
        links: list[CreateLink] = []
        try:
            for i, port in enumerate(ports):
                link = CreateLink(
                    port,
                    i,
                    model=model,
                    baud=baud,
                    mode=mode,
                    command_interval=command_interval,
                    reply_timeout=reply_timeout,
                    clock=clock,
                )
                link.open()
                links.append(link)
        except RobotLinkError:
            for link in links:
                link.close()
            raise
        return cls(links)

    def send(self, wheels: FloatArray) -> None:
        """Wheel rim speeds ``(n, 2)`` ``[right, left]`` (m/s), as whole mm/s."""
        mm = (np.asarray(wheels, dtype=np.float64) * 1000.0).tolist()
        with self._lock:
            if self.halted:
                return
            for link, (right, left) in zip(self.links, mm, strict=True):
                link.drive(right, left)

    def stop(self) -> None:
        """Zero wheel speeds to every robot still reachable; no commands after this."""
        with self._lock:
            self.halted = True
            for link in self.links:
                try:
                    link.stop()
                except RobotLinkError as exc:
                    self.stop_errors.append(str(exc))

    def close(self) -> None:
        """Stop every robot and close the ports."""
        self.stop()
        with self._lock:
            for link in self.links:
                link.close()
