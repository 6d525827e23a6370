"""What goes on the wire: key expressions and the small fixed binary records.

Keys (robots numbered 1..n as the paper's R_i)::

    formtrack/<fleet>/pose/<i>      the measured state of R_i (pose source)
    formtrack/<fleet>/velocity/<i>  R_i's command u_i, for its gamma2 (exact) followers
    formtrack/<fleet>/path          m(t) and dm/dt (path source)
    formtrack/<fleet>/cmd/<i>       R_i's actuator command (to its robot)
    formtrack/<fleet>/status/<i>    what R_i's agent computed (to the supervisor)
    formtrack/<fleet>/report/<i>    R_i's agent's message counts at its end (JSON)
    formtrack/<fleet>/failure/<i>   why R_i's agent stopped early (UTF-8 text)
    formtrack/<fleet>/hello/<i>     R_i's agent's scenario fingerprint, samples, timing (JSON)
    formtrack/<fleet>/end           the supervisor's end of a real-time run (empty)
    formtrack/<fleet>/alive/<who>   liveliness: an agent (``<i>``) or the supervisor (``source``)
    formtrack/<fleet>/ready/<who>   liveliness: subscribed and connected, ready for sample 0

Every sample record is little-endian: the sample index k (uint64), the sender's time (float64,
s, wall clock: comparable across hosts with synchronised clocks), then a fixed number of
float64 values per kind (:data:`WIDTHS`): pose ``x, y, theta`` (theta NaN for point robots),
velocity ``ux, uy``, path ``mx, my, dmx, dmy`` (dm NaN when no law on the fleet may read it),
cmd the command (``u`` or ``[v, w]``), status ``command (2), u (2), phi_parent (2),
phi_m (2), saturated``.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from typing import Literal

import numpy as np

from formtrack._types import FloatArray
from formtrack.errors import TransportError

Kind = Literal["pose", "velocity", "path", "cmd", "status"]
#: The sample kinds a run counts (``cmd`` is the robot link's; the supervisor counts it).
KINDS: tuple[Kind, ...] = ("pose", "velocity", "path", "cmd", "status")
WIDTHS: dict[Kind, int] = {"pose": 3, "velocity": 2, "path": 4, "cmd": 2, "status": 9}
HEADER = struct.Struct("<Qd")
_RECORDS = {kind: struct.Struct(f"<Qd{w}d") for kind, w in WIDTHS.items()}
FLEET_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def record_size(kind: Kind) -> int:
    """Bytes of one record of ``kind``."""
    return _RECORDS[kind].size


def pack(kind: Kind, k: int, t: float, values: FloatArray) -> bytes:
    """The record of ``kind`` for sample ``k`` sent at time ``t`` (s)."""
    return _RECORDS[kind].pack(k, t, *np.asarray(values, dtype=np.float64).reshape(-1))


def unpack(kind: Kind, payload: bytes) -> tuple[int, float, FloatArray]:
    """``(k, t_sent, values)`` of a record of ``kind``.

    Raises
    ------
    TransportError
        The payload is not a record of that kind (its size says so).
    """
    rec = _RECORDS[kind]
    if len(payload) != rec.size:
        raise TransportError(
            f"a {kind} record has {rec.size} bytes, got {len(payload)} (another program on "
            "the fleet's keys?)"
        )
    k, t, *values = rec.unpack(payload)
    return int(k), float(t), np.array(values)


@dataclass(frozen=True)
class Keys:
    """The key expressions of one fleet.

    Raises
    ------
    TransportError
        A fleet name that is not 1-64 letters, digits, ``_`` or ``-``.
    """

    fleet: str

    def __post_init__(self) -> None:
        if not FLEET_NAME.match(self.fleet):
            raise TransportError(
                f"--fleet must be 1-64 letters, digits, '_' or '-' (a Zenoh key chunk), got "
                f"{self.fleet!r}"
            )

    @property
    def root(self) -> str:
        """``formtrack/<fleet>``."""
        return f"formtrack/{self.fleet}"

    def of(self, kind: str, robot: int | None = None) -> str:
        """The key of ``kind`` for robot number ``robot`` (1-based), or the fleet's own."""
        return f"{self.root}/{kind}" if robot is None else f"{self.root}/{kind}/{robot}"

    def alive(self, who: int | str) -> str:
        """The liveliness key of an agent (robot number) or of the supervisor (``"source"``)."""
        return f"{self.root}/alive/{who}"

    def ready(self, who: int | str) -> str:
        """The key of the token an agent holds once it is ready for sample 0."""
        return f"{self.root}/ready/{who}"

    def robot_of(self, key: str) -> int:
        """The robot number at the end of ``key`` (``.../pose/3`` -> 3), or 0."""
        tail = key.rsplit("/", 1)[-1]
        return int(tail) if tail.isdigit() else 0
