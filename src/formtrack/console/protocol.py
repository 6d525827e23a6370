"""The console's WebSocket protocol: client messages checked once, state frames encoded.

Pure functions, no I/O (``docs/console.md`` is the reference):

- :func:`parse_client_message` turns one text frame into one of the :data:`Op` models or
  raises :class:`ClientMessageError` (a :class:`~formtrack.errors.ConsoleInputError`) whose
  one line names the field, the rule and the value;
- :class:`RateLimit` is the per-client token bucket (an injected clock);
- :func:`encode_binary` and :func:`encode_json` turn a :class:`~formtrack.console.session.Frame`
  into the page's binary state message (``FTS1``) or a script's JSON one.
"""

from __future__ import annotations

import json
import math
import struct
import time
from collections.abc import Callable
from typing import Annotated, Any, Literal, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator

from formtrack.console.session import MAX_COORDINATE, MAX_VELOCITY, SETTABLE, SHAPES, Frame
from formtrack.errors import ConsoleInputError
from formtrack.laws import LAWS

#: The largest client message (bytes of UTF-8 text).
MAX_MESSAGE_BYTES = 4096
#: The per-client token bucket: sustained messages per second and the burst allowed.
RATE_PER_S = 200.0
BURST = 400.0
#: The state stream's rate (frames/s): default and bounds of ``subscribe``.
DEFAULT_RATE = 60.0
MIN_RATE, MAX_RATE = 1.0, 120.0
#: The binary state message: magic, and the float32 columns of each robot's row.
MAGIC = b"FTS1"
COLUMNS = ("x", "y", "theta", "zx", "zy", "ex", "ey", "w_right", "w_left")
#: Ops only the controlling client may send (``stop`` is anyone's).
CONTROL_OPS = frozenset({"target", "velocity", "hold", "start", "pause", "finish", "set"})
#: The values ``set`` takes for each path that is not a number.
SET_CHOICES: dict[str, tuple[str, ...]] = {
    "control.law": tuple(LAWS),
    "control.velocities": ("exact", "approximate"),
    "formation.shape": tuple(SHAPES),
}
SET_NUMBERS = ("control.k", "control.km", "control.tau")
MAX_SET_NUMBER = 1e6

_Coordinate = Annotated[float, Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE)]
_Speed = Annotated[float, Field(ge=-MAX_VELOCITY, le=MAX_VELOCITY)]
SetPath = Literal[
    "control.law",
    "control.velocities",
    "control.k",
    "control.km",
    "control.tau",
    "formation.shape",
]


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


class TargetOp(_Message):
    """Drive the leader's reference towards the point ``(x, y)`` (m)."""

    op: Literal["target"]
    x: _Coordinate
    y: _Coordinate


class VelocityOp(_Message):
    """Drive the reference at ``(vx, vy)`` (m/s) until the next input (dead man 0.5 s)."""

    op: Literal["velocity"]
    vx: _Speed
    vy: _Speed


class HoldOp(_Message):
    """Hold the reference still."""

    op: Literal["hold"]


class StartOp(_Message):
    """Start or resume the run."""

    op: Literal["start"]


class PauseOp(_Message):
    """Pause: the reference holds and operator inputs are ignored until ``start``."""

    op: Literal["pause"]


class StopOp(_Message):
    """Stop every robot at once (accepted from any client)."""

    op: Literal["stop"]


class FinishOp(_Message):
    """End the run normally and write the run folder."""

    op: Literal["finish"]


class TakeControlOp(_Message):
    """Become the controlling client (the controller until now becomes a watcher)."""

    op: Literal["take_control"]


class SetOp(_Message):
    """Change one of :data:`~formtrack.console.session.SETTABLE` at the next sample."""

    op: Literal["set"]
    path: SetPath
    value: Annotated[float, Field(ge=-MAX_SET_NUMBER, le=MAX_SET_NUMBER)] | str

    @model_validator(mode="after")
    def _value_fits_path(self) -> SetOp:
        choices = SET_CHOICES.get(self.path)
        if choices is not None and self.value not in choices:
            raise ValueError(f"must be one of {', '.join(choices)} for {self.path}")
        if choices is None and isinstance(self.value, str):
            raise ValueError(f"must be a number for {self.path}")
        return self


class SubscribeOp(_Message):
    """Ask for the state stream in ``format`` at most ``rate`` frames per second."""

    op: Literal["subscribe"]
    format: Literal["binary", "json"] = "binary"
    rate: Annotated[float, Field(ge=MIN_RATE, le=MAX_RATE)] = DEFAULT_RATE


class PingOp(_Message):
    """Answered by ``{"type": "pong", "id": id}``; ``id`` is a number, string, bool or null."""

    op: Literal["ping"]
    id: bool | int | float | Annotated[str, Field(max_length=256)] | None = None


Op = Annotated[
    TargetOp
    | VelocityOp
    | HoldOp
    | StartOp
    | PauseOp
    | StopOp
    | FinishOp
    | TakeControlOp
    | SetOp
    | SubscribeOp
    | PingOp,
    Field(discriminator="op"),
]
_OPS: TypeAdapter[Op] = TypeAdapter(Op)
OP_NAMES = (
    "target",
    "velocity",
    "hold",
    "start",
    "pause",
    "stop",
    "finish",
    "set",
    "take_control",
    "subscribe",
    "ping",
)
if tuple(SETTABLE) != get_args(SetPath):  # one list of settable paths (session.py's)
    raise RuntimeError("protocol.SetPath differs from session.SETTABLE")


#: The last message a flooding client gets before it is cut off (close 1008).
RATE_MESSAGE = f"rate limit: more than {RATE_PER_S:g} messages/s; closing"


def watcher_refusal(op: str) -> str:
    """The error line for a control op sent by a watching client."""
    return (
        f"{op}: refused for a client whose role is watch; only the controlling client may "
        "send it (send take_control first)"
    )


class ClientMessageError(ConsoleInputError):
    """A client message was refused; ``op`` is the message's op when it had a known one."""

    def __init__(self, message: str, op: str | None = None) -> None:
        super().__init__(message)
        self.op = op


def show(value: Any, limit: int = 40) -> str:
    """A short ``repr`` of a value for an error line (cut to ``limit`` characters)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _kind(value: Any) -> str:
    names = {dict: "object", list: "array", str: "string", bool: "boolean", type(None): "null"}
    return names.get(type(value), "number")


#: What a union field accepts, for the line when a value matches none of its types.
_UNION_RULES = {
    ("ping", "id"): "must be a number, a string of at most 256 characters, a boolean or null",
    ("set", "value"): "must be a number or a string",
}


def _field_line(op: str, message: dict[str, Any], errors: list[Any]) -> str:
    first = errors[0]
    loc = [str(p) for p in first["loc"]]
    if loc and loc[0] == op:
        loc = loc[1:]
    field = loc[0] if loc else ("value" if op == "set" else "")
    where = f"{op}.{field}" if field else op
    value = message.get(field) if field else message
    kind = first["type"]
    if kind == "extra_forbidden":
        return f"{where}: unknown field for op {op!r}, got {show(first['input'])}"
    if kind == "missing":
        return f"{where}: required field missing"
    if len(loc) > 1:  # a union field: the member whose type matched but whose rule failed
        same = [e for e in errors if [str(p) for p in e["loc"]][1:2] == [field]]
        specific = [e for e in same if not str(e["type"]).endswith("_type")]
        if not specific:
            rule = _UNION_RULES.get((op, field), "has the wrong type")
            return f"{where}: {rule}, got {show(value)}"
        first = specific[0]
    rule = str(first["msg"]).removeprefix("Value error, ")
    rule = rule.replace("Input should be", "must be").replace("String should have", "must have")
    return f"{where}: {rule}, got {show(value)}"


def decode_text(text: str | bytes) -> Any:
    """Size, UTF-8 and JSON checks of one client message; the decoded JSON value.

    Raises
    ------
    ClientMessageError
        More than :data:`MAX_MESSAGE_BYTES`, invalid UTF-8, or not JSON.
    """
    raw = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else bytes(text)
    if len(raw) > MAX_MESSAGE_BYTES:
        raise ClientMessageError(
            f"message: must be at most {MAX_MESSAGE_BYTES} bytes, got {len(raw)} bytes"
        )
    try:
        decoded = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ClientMessageError(f"message: must be valid UTF-8, got {exc.reason}") from None
    try:
        return json.loads(decoded)
    except json.JSONDecodeError as exc:
        raise ClientMessageError(
            f"message: must be valid JSON, got {exc.msg} at character {exc.pos}"
        ) from None
    except (ValueError, RecursionError) as exc:  # too many digits, too deep
        raise ClientMessageError(f"message: must be valid JSON, got {show(str(exc))}") from None


def parse_client_message(text: str | bytes) -> Op:
    """Check one client text message and return its op model.

    Parameters
    ----------
    text : the text frame (``str``, or its UTF-8 bytes)

    Returns
    -------
    One of :class:`TargetOp`, :class:`VelocityOp`, ... (``.op`` names it).

    Raises
    ------
    ClientMessageError
        The size, UTF-8, JSON, object, op or a field is wrong; the one line names the field,
        the rule and the value, e.g. ``target.x: must be a finite number, got nan``.
    """
    value = decode_text(text)
    if not isinstance(value, dict):
        raise ClientMessageError(f"message: must be a JSON object, got a JSON {_kind(value)}")
    if "op" not in value:
        raise ClientMessageError("op: required field missing")
    op = value["op"]
    if op not in OP_NAMES:
        raise ClientMessageError(f"op: must be one of {', '.join(OP_NAMES)}, got {show(op)}")
    try:
        return _OPS.validate_python(value)
    except ValidationError as exc:
        raise ClientMessageError(_field_line(op, value, exc.errors()), op=op) from None


class RateLimit:
    """A token bucket: ``rate`` messages per second sustained, bursts up to ``burst``.

    Parameters
    ----------
    rate : tokens added per second (messages/s)
    burst : bucket size (messages)
    clock : monotonic seconds (injected in tests)
    """

    def __init__(
        self,
        rate: float = RATE_PER_S,
        burst: float = BURST,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (rate > 0 and burst >= 1):
            raise ValueError(f"RateLimit needs rate > 0 and burst >= 1, got {rate}, {burst}")
        self.rate = rate
        self.burst = burst
        self._clock = clock
        self._tokens = burst
        self._last = clock()

    def allow(self) -> bool:
        """Take one token; False when the bucket is empty (the message is over the rate)."""
        now = self._clock()
        self._tokens = min(self.burst, self._tokens + max(0.0, now - self._last) * self.rate)
        self._last = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types: numpy arrays and scalars converted, non-finite floats
    as None (JSON has no NaN), tuples as lists, anything else unknown as its ``str``."""
    if value is None or isinstance(value, bool | str | int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "biu" or (value.dtype.kind == "f" and np.isfinite(value).all()):
            return value.tolist()  # the common case, without a walk over every number
        return jsonable(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return jsonable(float(value))
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return str(value)


def dumps(value: Any) -> str:
    """Compact JSON text of :func:`jsonable` ``(value)`` (never a NaN literal)."""
    try:  # plain JSON types already (encode_json's output): no walk over every number
        return json.dumps(value, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError):
        return json.dumps(jsonable(value), separators=(",", ":"), allow_nan=False)


def _pair(values: Any) -> list[float | None] | None:
    if values is None:
        return None
    return [jsonable(float(v)) for v in np.asarray(values, dtype=float).reshape(2)]


def _header(frame: Frame) -> dict[str, Any]:
    norms = frame.error_norms
    n = len(frame.poses)
    return {
        "seq": frame.seq,
        "t": frame.t,
        "state": frame.state,
        "m": _pair(frame.m),
        "dm": _pair(frame.dm),
        "target": _pair(frame.target),
        "n": n,
        "e_tilde": frame.e_tilde,
        "delta_norm": frame.delta_norm,
        "worst": frame.worst if n else None,
        "worst_error": float(norms.max()) if n else None,
        "timing": frame.timing,
        "event": frame.event,
    }


def state_block(frame: Frame) -> np.ndarray:
    """``(n, 9)`` float32 rows ``[x, y, theta, zx*, zy*, ex, ey, w_right, w_left]``
    (wheel speeds NaN for point robots), as the binary message carries them."""
    n = len(frame.poses)
    block = np.empty((n, len(COLUMNS)), dtype="<f4")
    block[:, 0:3] = frame.poses[:, 0:3]
    block[:, 3:5] = frame.desired
    block[:, 5:7] = frame.errors
    if frame.wheels is None:
        block[:, 7:9] = np.nan
    else:
        block[:, 7:9] = frame.wheels
    return block


def encode_binary(frame: Frame) -> bytes:
    """The binary state message (the page's): ``b"FTS1"``, uint32 LE header length H, H bytes
    of UTF-8 JSON header, zero padding to a multiple of 4 bytes, then ``n*9`` float32 LE
    (:func:`state_block`, robot-major) and ``n`` uint8 saturated flags (0/1)."""
    header = dumps(_header(frame)).encode("utf-8")
    pad = b"\0" * (-(8 + len(header)) % 4)
    flags = np.asarray(frame.saturated, dtype=bool).astype(np.uint8)
    size = struct.pack("<I", len(header))
    return b"".join((MAGIC, size, header, pad, state_block(frame).tobytes(), flags.tobytes()))


def decode_binary(data: bytes) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """Inverse of :func:`encode_binary`: ``(header, block (n, 9) float32, saturated (n,) bool)``
    (the reference decoder of ``docs/console.md``)."""
    if data[:4] != MAGIC:
        raise ValueError(f"not a formtrack state message (magic {data[:4]!r})")
    (size,) = struct.unpack_from("<I", data, 4)
    header = json.loads(data[8 : 8 + size].decode("utf-8"))
    offset = 8 + size + (-(8 + size) % 4)
    n = int(header["n"])
    block = np.frombuffer(data, dtype="<f4", count=n * len(COLUMNS), offset=offset)
    flags = np.frombuffer(data, dtype=np.uint8, count=n, offset=offset + block.nbytes)
    return header, block.reshape(n, len(COLUMNS)), flags.astype(bool)


def encode_json(frame: Frame) -> dict[str, Any]:
    """The JSON state message (``{"type": "state", ...}``) as plain JSON types."""
    head = _header(frame)
    message: dict[str, Any] = {
        "type": "state",
        **{k: head[k] for k in ("seq", "t", "state", "m", "dm", "target")},
        "poses": frame.poses[:, 0:3],
        "targets": frame.desired,
        "errors": frame.errors,
        "error_norms": frame.error_norms,
        "wheels": frame.wheels,
        "saturated": np.asarray(frame.saturated, dtype=bool),
        **{k: head[k] for k in ("e_tilde", "delta_norm", "worst", "worst_error", "timing")},
        "event": head["event"],
    }
    result: dict[str, Any] = jsonable(message)
    return result
