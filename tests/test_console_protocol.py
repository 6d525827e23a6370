"""The console's protocol: protocol.py's checks, token bucket and encoders, and every kind of
bad message sent to a real server on 127.0.0.1 (the ``websockets`` sync client): each is
answered with a one-line refusal, floods are cut off, and the run goes on.

No wall-clock assertions: the rate limit runs on an injected :class:`ManualClock`; waits are on
events (a pong after a message, a recorded session call), with timeouts only as safety nets.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from console_client import (
    SAFETY_S,
    ask,
    closed_code,
    decode_like_the_docs,
    recv,
    refusal,
    until,
    ws_connect,
)
from console_fakes import FakeSession
from console_fixtures import ManualClock
from formtrack.console import protocol as p
from formtrack.errors import ConsoleInputError

# -- protocol.py: parsing ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("message", "expected"),
    [
        ({"op": "target", "x": 1.25, "y": -3}, p.TargetOp(op="target", x=1.25, y=-3.0)),
        ({"op": "velocity", "vx": -0.3, "vy": 0.45}, p.VelocityOp(op="velocity", vx=-0.3, vy=0.45)),
        ({"op": "hold"}, p.HoldOp(op="hold")),
        ({"op": "stop"}, p.StopOp(op="stop")),
        ({"op": "take_control"}, p.TakeControlOp(op="take_control")),
        ({"op": "set", "path": "control.tau", "value": 0.2}, None),
        ({"op": "set", "path": "formation.shape", "value": "wedge"}, None),
        ({"op": "subscribe"}, p.SubscribeOp(op="subscribe", format="binary", rate=60.0)),
        ({"op": "subscribe", "format": "json", "rate": 7}, None),
        ({"op": "ping", "id": "a7"}, p.PingOp(op="ping", id="a7")),
    ],
)
def test_good_messages_parse(message: dict[str, Any], expected: Any) -> None:
    op = p.parse_client_message(json.dumps(message))
    assert op.op == message["op"]
    assert op.model_dump() == {**op.model_dump(), **message}
    if expected is not None:
        assert op == expected


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("{nope", r"^message: must be valid JSON, got Expecting property name"),
        ("[1, 2]", r"^message: must be a JSON object, got a JSON array$"),
        ('"target"', r"^message: must be a JSON object, got a JSON string$"),
        ("{}", r"^op: required field missing$"),
        ('{"op": "fly"}', r"^op: must be one of target, velocity, .*, got 'fly'$"),
        ('{"op": 7}', r"^op: must be one of .*, got 7$"),
        ('{"op": "target", "x": NaN, "y": 0}', r"^target\.x: must be a finite number, got nan$"),
        (
            '{"op": "target", "x": 0, "y": -Infinity}',
            r"^target\.y: must be a finite number, got -inf",
        ),
        ('{"op": "target", "x": 1e999, "y": 0}', r"^target\.x: must be a finite number, got inf$"),
        (
            '{"op": "target", "x": 2e6, "y": 0}',
            r"^target\.x: must be less than or equal to 1000000",
        ),
        ('{"op": "target", "x": "1", "y": 0}', r"^target\.x: must be a valid number, got '1'$"),
        ('{"op": "target", "x": true, "y": 0}', r"^target\.x: must be a valid number, got True$"),
        ('{"op": "target", "x": 1}', r"^target\.y: required field missing$"),
        ('{"op": "target", "x": 1, "y": 2, "z": 3}', r"^target\.z: unknown field for op 'target'"),
        (
            '{"op": "velocity", "vx": 0, "vy": -1e4}',
            r"^velocity\.vy: must be greater than or equal",
        ),
        ('{"op": "stop", "now": true}', r"^stop\.now: unknown field for op 'stop', got True$"),
        ('{"op": "set", "path": "control.q", "value": 1}', r"^set\.path: must be 'control\.law'"),
        (
            '{"op": "set", "path": "control.law", "value": "g3"}',
            r"^set\.value: must be one of gamma1",
        ),
        (
            '{"op": "set", "path": "control.tau", "value": "x"}',
            r"^set\.value: must be a number for",
        ),
        ('{"op": "set", "path": "control.k", "value": [1]}', r"^set\.value: must be a number or a"),
        (
            '{"op": "subscribe", "rate": 500}',
            r"^subscribe\.rate: must be less than or equal to 120",
        ),
        ('{"op": "subscribe", "format": "xml"}', r"^subscribe\.format: must be 'binary' or 'json'"),
        ('{"op": "ping", "id": {"a": 1}}', r"^ping\.id: must be a number, a string"),
        ('{"op": "ping", "id": NaN}', r"^ping\.id: must be a finite number, got nan$"),
        ("[" * 2000 + "]" * 2000, r"^message: must be valid JSON"),
        ('{"op": "ping", "id": ' + "9" * 4400 + "}", r"^message: must be at most 4096 bytes"),
    ],
)
def test_bad_messages_are_refused_naming_the_field(text: str, match: str) -> None:
    with pytest.raises(ConsoleInputError, match=match):
        p.parse_client_message(text)


def test_size_and_utf8_checks() -> None:
    big = json.dumps({"op": "ping", "id": "x" * 200}).ljust(p.MAX_MESSAGE_BYTES + 1)
    with pytest.raises(
        p.ClientMessageError, match=r"^message: must be at most 4096 bytes, got 4097"
    ):
        p.parse_client_message(big)
    wide = '{"op": "ping", "id": "' + "é" * 2040 + '"}'  # 4080 bytes: counted as UTF-8 bytes
    assert len(wide) < p.MAX_MESSAGE_BYTES < len(wide.encode())
    with pytest.raises(p.ClientMessageError, match="must be at most 4096 bytes"):
        p.parse_client_message(wide)
    with pytest.raises(p.ClientMessageError, match=r"^message: must be valid UTF-8"):
        p.parse_client_message(b'{"op": "ping", "id": "\xff"}')
    assert p.parse_client_message(b'{"op": "ping", "id": "\xc3\xa9"}') == p.PingOp(
        op="ping", id="é"
    )


def test_a_refusal_carries_its_op() -> None:
    with pytest.raises(p.ClientMessageError) as info:
        p.parse_client_message('{"op": "velocity", "vx": NaN, "vy": 0}')
    assert info.value.op == "velocity"
    with pytest.raises(p.ClientMessageError) as info:
        p.parse_client_message("[]")
    assert info.value.op is None


_in_bounds = st.floats(-p.MAX_COORDINATE, p.MAX_COORDINATE, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(x=_in_bounds, y=_in_bounds)
def test_any_finite_in_bounds_target_round_trips(x: float, y: float) -> None:
    op = p.parse_client_message(json.dumps({"op": "target", "x": x, "y": y}))
    assert isinstance(op, p.TargetOp)
    assert (op.x, op.y) == (x, y)


_bad = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf]),
    st.floats(min_value=p.MAX_COORDINATE, exclude_min=True, allow_infinity=False),
    st.floats(max_value=-p.MAX_COORDINATE, exclude_max=True, allow_infinity=False),
)


@settings(max_examples=150, deadline=None)
@given(bad=_bad, good=_in_bounds, field=st.sampled_from(["x", "y"]))
def test_any_non_finite_or_out_of_bounds_target_is_refused_naming_it(
    bad: float, good: float, field: str
) -> None:
    message = {"op": "target", "x": good, "y": good, field: bad}
    with pytest.raises(p.ClientMessageError, match=rf"^target\.{field}: must be ") as info:
        p.parse_client_message(json.dumps(message))  # NaN/Infinity literals: json's own
    assert info.value.op == "target"


_bad_speed = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf]),
    st.floats(min_value=p.MAX_VELOCITY, exclude_min=True, allow_infinity=False),
    st.floats(max_value=-p.MAX_VELOCITY, exclude_max=True, allow_infinity=False),
)


@settings(max_examples=80, deadline=None)
@given(bad=_bad_speed, field=st.sampled_from(["vx", "vy"]))
def test_any_non_finite_or_huge_velocity_is_refused_naming_it(bad: float, field: str) -> None:
    message = {"op": "velocity", "vx": 0.1, "vy": -0.2, field: bad}
    with pytest.raises(p.ClientMessageError, match=rf"^velocity\.{field}: must be "):
        p.parse_client_message(json.dumps(message))


def test_the_token_bucket() -> None:
    clock = ManualClock()
    limit = p.RateLimit(rate=200.0, burst=400.0, clock=clock)
    assert all(limit.allow() for _ in range(400))
    assert not limit.allow()
    clock.advance(0.25)  # 50 tokens back
    assert sum(limit.allow() for _ in range(80)) == 50
    clock.advance(100.0)  # never more than the burst
    assert sum(limit.allow() for _ in range(1000)) == 400


# -- protocol.py: encoders ---------------------------------------------------------------------


@pytest.mark.parametrize("model", ["unicycle", "point"])
def test_binary_frame_layout(model: str) -> None:
    session = FakeSession(5, model=model, wheel_limit=0.05)
    session.target(1.7, -0.9)
    session.start()
    frame = session.advance(4)
    data = p.encode_binary(frame)
    header, block, flags = decode_like_the_docs(data)
    assert (header["seq"], header["t"], header["state"], header["n"]) == (4, frame.t, "running", 5)
    assert header["m"] == frame.m.tolist() and header["target"] == [1.7, -0.9]
    assert header["worst"] == frame.worst
    assert header["worst_error"] == pytest.approx(frame.error_norms.max(), rel=1e-15)
    assert header["e_tilde"] == frame.e_tilde and header["timing"]["frames"] == 5
    np.testing.assert_array_equal(block[:, 0:3], frame.poses.astype(np.float32))
    np.testing.assert_array_equal(block[:, 3:5], frame.desired.astype(np.float32))
    np.testing.assert_array_equal(block[:, 5:7], frame.errors.astype(np.float32))
    if model == "unicycle":
        assert frame.wheels is not None
        np.testing.assert_array_equal(block[:, 7:9], frame.wheels.astype(np.float32))
        assert flags.any()
    else:
        assert np.isnan(block[:, 7:9]).all()
    np.testing.assert_array_equal(flags, frame.saturated.astype(np.uint8))
    h2, b2, f2 = p.decode_binary(data)
    assert h2 == header
    np.testing.assert_array_equal(b2, block)
    np.testing.assert_array_equal(f2, flags.astype(bool))


def test_json_frame_fields_and_no_nan() -> None:
    session = FakeSession(4, model="point")
    frame = session.advance(2)
    message = p.encode_json(frame)
    assert message["type"] == "state" and message["seq"] == 2
    assert message["poses"] == frame.poses.tolist()
    assert message["targets"] == frame.desired.tolist()
    assert message["errors"] == frame.errors.tolist()
    assert message["error_norms"] == frame.error_norms.tolist()
    assert message["wheels"] is None and message["saturated"] == [False] * 4
    assert message["target"] is None and message["worst"] == frame.worst
    assert message["timing"]["dropped_frames"] is None
    assert json.loads(p.dumps(message)) == message
    assert p.jsonable({"a": [math.nan, np.float32(1.5), np.int64(3)], "b": math.inf}) == {
        "a": [None, 1.5, 3],
        "b": None,
    }


# -- the server: validation --------------------------------------------------------------------


def test_bad_messages_are_answered_and_the_connection_stays(console_server: Any) -> None:
    url, session, token = console_server
    port = int(url.split(":")[2].split("/")[0])
    with connect(f"ws://127.0.0.1:{port}/ws?token={token}", open_timeout=SAFETY_S) as ws:
        hello = until(ws, "hello")
        assert hello["role"] == "control" and hello["info"]["n"] == 3
        cases = [
            ("{not json", None, "message: must be valid JSON"),
            ("[1, 2, 3]", None, "message: must be a JSON object, got a JSON array"),
            (b'{"op": "stop"}', None, "message: binary frames are not accepted"),
            ('{"op": "target", "x": NaN, "y": 1}', "target", "target.x: must be a finite number"),
            ('{"op": "target", "x": 1, "y": Infinity}', "target", "target.y: must be a finite"),
            ('{"op": "target", "x": 1e300, "y": 1}', "target", "target.x: must be less than"),
            ('{"op": "warp", "x": 1}', None, "op: must be one of"),
            ('{"op": "hold", "speed": 3}', "hold", "hold.speed: unknown field"),
            ("x" * 5000, None, "message: must be at most 4096 bytes, got 5000 bytes"),
        ]
        for payload, op, start in cases:
            error = refusal(ws, payload)
            assert error["op"] == op and error["error"].startswith(start), (payload, error)
            assert "\n" not in error["error"]
        assert ask(ws, {"op": "target", "x": 0.5, "y": -0.75}) == []
    assert ("target", 0.5, -0.75) in session.calls
    assert not session.ended


def test_a_one_mib_message_is_refused_and_others_are_served(console_factory: Any) -> None:
    served = console_factory()
    with ws_connect(served) as other, ws_connect(served) as ws:
        until(ws, "hello")
        mib = '{"op": "ping", "id": "' + "x" * ((1 << 20) - 24) + '"}'
        assert len(mib) == 1 << 20
        error = refusal(ws, mib)  # up to the transport's 1 MiB: answered, connection kept
        assert error["error"] == "message: must be at most 4096 bytes, got 1048576 bytes"
        ws.send(mib + " ")  # over the transport's limit: closed (1009, message too big)
        assert closed_code(ws) in (1009, None)
        assert ask(other, {"op": "take_control"})[-1] == {"type": "role", "role": "control"}
    assert not served.session.ended


def test_a_flooding_client_is_cut_off_and_the_run_goes_on(console_factory: Any) -> None:
    clock = ManualClock()  # frozen: 10^4 messages arrive in no time at all, far over 200/s
    served = console_factory(clock=clock)
    with ws_connect(served) as flood, ws_connect(served) as other:
        until(flood, "hello")
        assert until(other, "hello")["role"] == "watch"
        sent = 0
        with pytest.raises(ConnectionClosed) as info:
            for _ in range(10_000):
                flood.send('{"op": "target", "x": 0.25, "y": 0.5}')
                sent += 1
            while True:
                recv(flood)
        assert info.value.rcvd is not None and info.value.rcvd.code == 1008
        assert sent > p.BURST
        session = served.session
        targets = session.wait_call("target", int(p.BURST))
        assert len(targets) == p.BURST  # the bucket's burst, then cut off
        assert session.wait_call("hold")  # the controller left: the reference holds
        assert ask(other, {"op": "take_control"})[-1] == {"type": "role", "role": "control"}
        assert ask(other, {"op": "target", "x": -1.5, "y": 2.0}) == []
        assert session.calls[-1] == ("target", -1.5, 2.0) and not session.ended


def test_the_flooding_client_gets_the_rate_message_first(console_factory: Any) -> None:
    served = console_factory(clock=ManualClock())
    with ws_connect(served) as ws:
        until(ws, "hello")
        for _ in range(int(p.BURST) + 1):
            ws.send('{"op": "hold"}')
        error = until(ws, "error")
        assert error == {"type": "error", "error": p.RATE_MESSAGE, "op": None}
        assert closed_code(ws) == 1008
    assert len(served.session.wait_call("hold", int(p.BURST) + 1)) == p.BURST + 1  # +1: left


def test_session_refusals_and_failures_are_answered(console_factory: Any) -> None:
    session = FakeSession(2, drivable=False)
    served = console_factory(session)
    with ws_connect(served) as ws:
        until(ws, "hello")
        error = refusal(ws, {"op": "target", "x": 1, "y": 1})
        assert error == {
            "type": "error",
            "error": "target: path.type is 'circle'; only an operator path can be driven",
            "op": "target",
        }
        error = refusal(ws, {"op": "set", "path": "control.tau", "value": -0.2})
        assert error["error"] == "control.tau must be > 0, got -0.2" and error["op"] == "set"

        def broken(path: str, value: Any) -> None:
            raise RuntimeError("division by zero in the fake")

        session.set = broken  # type: ignore[method-assign]
        error = refusal(ws, {"op": "set", "path": "control.k", "value": 2.5})
        assert error["error"] == "set: the session failed: 'division by zero in the fake'"
        assert ask(ws, {"op": "start"}) == []
        assert session.calls[-1] == ("start",)
