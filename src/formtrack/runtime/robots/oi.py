"""The iRobot Create Open Interface (OI): command encoding and a streaming decoder.

Byte layouts follow the Create OI specification (and the Create 2 / Roomba 600 OI, which
keeps the same opcodes): a one-byte opcode, then its data bytes; 16-bit values are signed
two's complement, high byte first.

===========  ======  ==========================================================
command      opcode  data
===========  ======  ==========================================================
Start        128     -- (OI to Passive mode)
Baud         129     baud code
Control      130     -- (original Create: same as Safe)
Safe         131     --
Full         132     --
Drive        137     velocity (mm/s, +-500), radius (mm, +-2000; 32768 straight)
Sensors      142     packet id; the robot answers with the packet's bytes
Drive Direct 145     right wheel velocity, then left (mm/s, +-500 each)
Stop         173     -- (Create 2 only: stops the OI)
===========  ======  ==========================================================
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

START, BAUD, CONTROL, SAFE, FULL, POWER = 128, 129, 130, 131, 132, 133
DRIVE, SENSORS, DRIVE_DIRECT, DRIVE_PWM, STOP = 137, 142, 145, 146, 173

#: Largest wheel speed Drive and Drive Direct accept (mm/s).
MAX_SPEED = 500
#: Sensor packet id of the OI mode (0 off, 1 passive, 2 safe, 3 full).
PACKET_OI_MODE = 35
MODES = {0: "off", 1: "passive", 2: "safe", 3: "full"}

#: Data bytes of every fixed-length opcode (Create and Create 2).
_FIXED: dict[int, tuple[str, int]] = {
    7: ("reset", 0),
    128: ("start", 0),
    129: ("baud", 1),
    130: ("control", 0),
    131: ("safe", 0),
    132: ("full", 0),
    133: ("power", 0),
    134: ("spot", 0),
    135: ("cover", 0),
    136: ("demo", 1),
    137: ("drive", 4),
    138: ("low_side_drivers", 1),
    139: ("leds", 3),
    141: ("play", 1),
    142: ("sensors", 1),
    143: ("cover_and_dock", 0),
    144: ("pwm_low_side_drivers", 3),
    145: ("drive_direct", 4),
    146: ("drive_pwm", 4),
    147: ("digital_outputs", 1),
    150: ("pause_resume_stream", 1),
    151: ("send_ir", 1),
    153: ("play_script", 0),
    154: ("show_script", 0),
    155: ("wait_time", 1),
    156: ("wait_distance", 2),
    157: ("wait_angle", 2),
    158: ("wait_event", 1),
    173: ("stop", 0),
}
#: Variable-length opcodes: name and a function of the first data byte giving the rest.
_VARIABLE: dict[int, str] = {140: "song", 148: "stream", 149: "query_list", 152: "script"}
#: Opcodes whose data are 16-bit signed pairs.
_SIGNED_PAIRS = {DRIVE, DRIVE_DIRECT, DRIVE_PWM}
_SIGNED_ONE = {156, 157}  # wait distance, wait angle

#: Sensor packet sizes of the Create OI (packets 7-42) and the groups 0-6.
PACKET_SIZES: dict[int, int] = {
    **{p: 1 for p in range(7, 19)},
    19: 2,
    20: 2,
    21: 1,
    22: 2,
    23: 2,
    24: 1,
    25: 2,
    26: 2,
    **{p: 2 for p in range(27, 32)},
    32: 1,
    33: 2,
    34: 1,
    35: 1,
    36: 1,
    37: 1,
    38: 1,
    39: 2,
    40: 2,
    41: 2,
    42: 2,
}
PACKET_GROUPS: dict[int, range] = {
    0: range(7, 27),
    1: range(7, 17),
    2: range(17, 21),
    3: range(21, 27),
    4: range(27, 35),
    5: range(35, 43),
    6: range(7, 43),
}


def clamp_speed(mm_s: float) -> int:
    """A wheel speed as Drive Direct takes it: rounded to whole mm/s, clamped to +-500."""
    return max(-MAX_SPEED, min(MAX_SPEED, round(mm_s)))


def start() -> bytes:
    """Start (128): the OI wakes up in Passive mode."""
    return bytes([START])


def mode(name: str) -> bytes:
    """Safe (131) or Full (132)."""
    if name not in ("safe", "full"):
        raise ValueError(f"mode must be 'safe' or 'full', got {name!r}")
    return bytes([SAFE if name == "safe" else FULL])


def drive_direct(right_mm_s: float, left_mm_s: float) -> bytes:
    """Drive Direct (145): right wheel then left, signed 16-bit big-endian, clamped to +-500."""
    return struct.pack(">Bhh", DRIVE_DIRECT, clamp_speed(right_mm_s), clamp_speed(left_mm_s))


def drive(velocity_mm_s: float, radius_mm: int) -> bytes:
    """Drive (137): average velocity (clamped to +-500) and turn radius (mm)."""
    radius = radius_mm if radius_mm in (32768, 32767) else max(-2000, min(2000, radius_mm))
    return struct.pack(">Bh", DRIVE, clamp_speed(velocity_mm_s)) + (radius & 0xFFFF).to_bytes(
        2, "big"
    )


def sensors(packet_id: int) -> bytes:
    """Sensors (142): ask for one packet."""
    if packet_id not in PACKET_SIZES and packet_id not in PACKET_GROUPS:
        raise ValueError(f"unknown sensor packet {packet_id}")
    return bytes([SENSORS, packet_id])


def stop() -> bytes:
    """Stop (173, Create 2): the OI stops listening (the original Create ignores it)."""
    return bytes([STOP])


def packet_size(packet_id: int) -> int:
    """Bytes of the answer to Sensors(``packet_id``); 0 for an unknown packet."""
    if packet_id in PACKET_GROUPS:
        return sum(PACKET_SIZES[p] for p in PACKET_GROUPS[packet_id])
    return PACKET_SIZES.get(packet_id, 0)


@dataclass(frozen=True)
class Command:
    """One decoded OI command.

    Parameters
    ----------
    opcode : the command byte
    name : its name (``"unknown"`` for a byte that is no opcode)
    values : its data: signed 16-bit numbers for Drive, Drive Direct, Drive PWM and the
        distance and angle waits, raw bytes otherwise
    """

    opcode: int
    name: str
    values: tuple[int, ...] = ()


def _values(opcode: int, data: bytes) -> tuple[int, ...]:
    if opcode in _SIGNED_PAIRS:
        a, b = struct.unpack(">hh", data)
        if opcode == DRIVE:  # the radius is a code, 32768 and 32767 meaning straight
            b = b & 0xFFFF if b & 0xFFFF in (32768, 32767) else b
        return (a, b)
    if opcode in _SIGNED_ONE:
        return struct.unpack(">h", data)
    return tuple(data)


class Decoder:
    """Turns a byte stream, cut anywhere, into :class:`Command` objects.

    A byte that is no opcode becomes ``Command(byte, "unknown")`` and is skipped, as the
    robot ignores it.
    """

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[Command]:
        """Add ``data`` and return the commands it completes."""
        self._buf += data
        out: list[Command] = []
        while self._buf:
            op = self._buf[0]
            need = self._length(op)
            if need is None or len(self._buf) < need + 1:
                break
            data_bytes = bytes(self._buf[1 : need + 1])
            del self._buf[: need + 1]
            if op in _FIXED:
                out.append(Command(op, _FIXED[op][0], _values(op, data_bytes)))
            elif op in _VARIABLE:
                out.append(Command(op, _VARIABLE[op], tuple(data_bytes)))
            else:
                out.append(Command(op, "unknown"))
        return out

    @property
    def pending(self) -> int:
        """Bytes of an unfinished command."""
        return len(self._buf)

    def _length(self, op: int) -> int | None:
        """Data bytes of the command at the head, or None until enough bytes are known."""
        if op in _FIXED:
            return _FIXED[op][1]
        if op not in _VARIABLE:
            return 0
        if op == 140:  # song: number, length, then length (note, duration) pairs
            return None if len(self._buf) < 3 else 2 + 2 * self._buf[2]
        return None if len(self._buf) < 2 else 1 + self._buf[1]


def decode(data: bytes) -> list[Command]:
    """Every complete command in ``data``."""
    return Decoder().feed(data)
