"""The console's server: the token on HTTP and WebSocket requests (query and cookie), the
Origin check, the security headers, roles, the state stream's pacing, events, the end of the run
and serve() returning; check_host and check_token.

No wall-clock assertions: the state stream's pacing runs on an injected :class:`ManualClock`;
waits are on events, with timeouts only as safety nets.
"""

from __future__ import annotations

import json
import os
import signal
import threading
from typing import Any

import numpy as np
import pytest
from starlette.websockets import WebSocket
from websockets.exceptions import InvalidStatus

from console_client import (
    SAFETY_S,
    ask,
    closed_code,
    decode_like_the_docs,
    http,
    recv,
    refusal,
    until,
    ws_connect,
)
from console_fakes import FakeSession
from console_fixtures import ManualClock
from formtrack.console import protocol as p
from formtrack.console.server import (
    ConsoleServer,
    check_host,
    check_token,
    console_url,
    is_wildcard,
    origins_of,
    serve,
    websocket_refusal,
)
from formtrack.errors import ConsoleInputError

# -- the server: HTTP --------------------------------------------------------------------------


def test_http_needs_the_token(console_factory: Any) -> None:
    served = console_factory()
    base = f"http://127.0.0.1:{served.port}"
    for url in (base + "/", base + "/?token=wrong", base + "/info", base + "/static/console.js"):
        status, headers, body = http(url)
        assert status == 403, url
        assert body.decode().count("\n") == 1 and "token" in body.decode()
        assert headers["x-content-type-options"] == "nosniff"
        assert "set-cookie" not in headers
    assert http(base + "/info", cookie="formtrack_console=wrong")[0] == 403
    # a wrong token in the query is refused even with a good cookie
    assert http(base + "/?token=bad", cookie=f"formtrack_console={served.token}")[0] == 403


def test_http_with_the_token_sets_the_cookie_and_the_headers(console_factory: Any) -> None:
    served = console_factory()
    status, headers, body = http(served.url)
    assert status == 200 and b"<" in body
    cookie = headers["set-cookie"]
    assert cookie.startswith(f"formtrack_console={served.token};")
    assert {"HttpOnly", "SameSite=Strict", "Path=/"} <= {c.strip() for c in cookie.split(";")}
    assert headers["cache-control"] == "no-store"
    assert headers["referrer-policy"] == "no-referrer"
    assert headers["content-security-policy"].startswith(
        "default-src 'self'; connect-src 'self' ws: ; img-src 'self' data:"
    )
    jar = f"formtrack_console={served.token}"
    status, headers, body = http(f"http://127.0.0.1:{served.port}/info", cookie=jar)
    assert status == 200 and headers["cache-control"] == "no-store"
    assert json.loads(body) == served.session.info()
    status, _, _ = http(f"http://127.0.0.1:{served.port}/static/nothing-here.js", cookie=jar)
    assert status == 404


# -- the server: WebSocket admission -----------------------------------------------------------


def test_websocket_needs_the_token(console_factory: Any) -> None:
    served = console_factory()
    for query in ("", "?token=", "?token=wrong" + served.token):
        with pytest.raises(InvalidStatus) as info:
            ws_connect(served, query)
        assert info.value.response.status_code == 403
        assert b"token" in info.value.response.body
    cookie = {"Cookie": f"formtrack_console={served.token}"}
    with ws_connect(served, "", additional_headers=cookie) as ws:
        assert until(ws, "hello")["role"] == "control"


def test_websocket_origin(console_factory: Any) -> None:
    served = console_factory()
    for origin in ("http://evil.example", f"http://127.0.0.1:{served.port + 1}", "null"):
        with pytest.raises(InvalidStatus) as info:
            ws_connect(served, origin=origin)
        assert info.value.response.status_code == 403
        assert b"Origin" in info.value.response.body
    for origin in (served.origin, f"http://localhost:{served.port}"):
        with ws_connect(served, origin=origin) as ws:
            assert until(ws, "hello")["version"] == 1
    assert origins_of("10.1.2.3", 8000) == {"http://10.1.2.3:8000"}
    assert "http://[::1]:81" in origins_of("::1", 81)


# -- the server: roles -------------------------------------------------------------------------


def test_two_clients_one_controls(console_factory: Any) -> None:
    served = console_factory()
    session = served.session
    with ws_connect(served) as first, ws_connect(served) as second:
        hello1, hello2 = until(first, "hello"), until(second, "hello")
        assert (hello1["role"], hello2["role"]) == ("control", "watch")
        assert hello1["client"] != hello2["client"]
        for op in ({"op": "target", "x": 1, "y": 2}, {"op": "start"}, {"op": "finish"}):
            error = refusal(second, op)
            assert error["op"] == op["op"] and "role is watch" in error["error"]
        assert ask(first, {"op": "target", "x": 0.8, "y": -0.6}) == []
        assert ask(second, {"op": "take_control"}) == [{"type": "role", "role": "control"}]
        assert until(first, "role") == {"type": "role", "role": "watch"}
        assert "role is watch" in refusal(first, {"op": "velocity", "vx": 0.1, "vy": 0})["error"]
        assert ask(second, {"op": "velocity", "vx": 0.2, "vy": -0.1}) == []
    names = [c for c in session.call_names() if c != "hold"]
    assert names == ["target", "velocity"]
    assert session.calls[session.calls.index(("target", 0.8, -0.6)) + 1] == ("hold",)


def test_the_controller_leaving_holds_the_reference(console_factory: Any) -> None:
    served = console_factory()
    session = served.session
    with ws_connect(served) as first:
        assert until(first, "hello")["role"] == "control"
        with ws_connect(served) as controller:
            assert until(controller, "hello")["role"] == "watch"
            assert ask(controller, {"op": "take_control"})[-1]["role"] == "control"
            assert ask(controller, {"op": "velocity", "vx": 0.3, "vy": 0.1}) == []
            holds = len(session.wait_call("hold"))  # taking control from `first` held once
        assert len(session.wait_call("hold", holds + 1)) == holds + 1
        assert session.calls[-1] == ("hold",)
        # control passed to nobody: `first` watches until it takes control again
        assert until(first, "role") == {"type": "role", "role": "watch"}
        assert "role is watch" in refusal(first, {"op": "hold"})["error"]
        assert ask(first, {"op": "take_control"})[-1]["role"] == "control"


def test_stop_is_accepted_from_a_watcher_and_ends_the_run(console_factory: Any) -> None:
    served = console_factory()
    with ws_connect(served) as controller, ws_connect(served) as watcher:
        until(controller, "hello")
        until(watcher, "hello")
        watcher.send(json.dumps({"op": "stop"}))
        for ws in (controller, watcher):
            event = until(ws, "event")
            assert event["event"]["event"] == "stop"
            end = until(ws, "end")
            assert end["state"] == "stopped" and "console client 2" in end["reason"]
            assert closed_code(ws) == 1000
    served.join()
    assert served.session.calls[-1] == ("stop", "operator stop (console client 2)")


# -- the server: the state stream --------------------------------------------------------------


def test_json_state_has_the_frame_fields(console_factory: Any) -> None:
    served = console_factory()
    session = served.session
    with ws_connect(served) as ws:
        until(ws, "hello")
        ws.send(json.dumps({"op": "subscribe", "format": "json", "rate": 30}))
        state = until(ws, "state")
        frame = session.history[state["seq"]]
        assert state == p.encode_json(frame)
        assert {"t", "poses", "m", "targets", "errors", "state", "wheels", "saturated"} <= set(
            state
        )


def test_binary_state_decodes_to_the_frame(console_factory: Any) -> None:
    session = FakeSession(6, wheel_limit=0.02)
    session.target(-1.1, 0.7)
    session.start()
    session.advance(3)
    served = console_factory(session)
    with ws_connect(served) as ws:
        until(ws, "hello")
        ws.send(json.dumps({"op": "subscribe"}))
        while not isinstance(data := recv(ws), bytes):
            pass
        header, block, flags = decode_like_the_docs(data)
        frame = session.history[header["seq"]]
        assert frame.wheels is not None
        rows = np.column_stack([frame.poses, frame.desired, frame.errors, frame.wheels])
        np.testing.assert_array_equal(block, rows.astype(np.float32))
        np.testing.assert_array_equal(flags.astype(bool), frame.saturated)
        assert header["m"] == frame.m.tolist() and header["state"] == "running"


def test_state_is_sent_at_most_at_the_rate_and_once_per_sample(console_factory: Any) -> None:
    clock = ManualClock()
    served = console_factory(clock=clock)
    session = served.session
    rate = 8.0
    with ws_connect(served) as ws:
        until(ws, "hello")
        ws.send(json.dumps({"op": "subscribe", "format": "json", "rate": rate}))
        seqs = [until(ws, "state")["seq"]]
        for steps in (5, 1, 3):
            session.advance(steps)  # new samples, but the clock stands still: nothing sent
            assert ask(ws, {"op": "ping"}) == [{"type": "pong", "id": None}]
            clock.advance(1.0 / rate)  # one period: exactly one frame, the newest sample
            seqs.append(until(ws, "state")["seq"])
        clock.advance(10.0 / rate)  # ten periods without a new sample: nothing to send
        session.advance(2)
        clock.advance(1.0 / rate)
        seqs.append(until(ws, "state")["seq"])
    assert seqs == [0, 5, 6, 9, 11]


# -- the server: events and the end ------------------------------------------------------------


def test_events_and_finish_end_the_run_and_serve_returns(console_factory: Any) -> None:
    served = console_factory()
    with ws_connect(served) as ws:
        until(ws, "hello")
        assert ask(ws, {"op": "set", "path": "control.tau", "value": 0.2}) == []
        event = until(ws, "event")["event"]
        assert (event["event"], event["path"], event["value"]) == ("set", "control.tau", 0.2)
        ws.send(json.dumps({"op": "finish"}))
        end = until(ws, "end")
        assert end == {
            "type": "end",
            "state": "finished",
            "reason": "operator finish (console)",
            "folder": served.session.folder,
        }
        assert closed_code(ws) == 1000
    served.join()


def test_serve_returns_after_the_session_ends() -> None:
    session = FakeSession(2)
    urls: list[str] = []
    listening = threading.Event()

    def ready(url: str) -> None:
        urls.append(url)
        listening.set()

    thread = threading.Thread(target=serve, args=(session,), kwargs={"ready": ready}, daemon=True)
    thread.start()
    assert listening.wait(SAFETY_S), "serve() did not call ready (safety net)"
    (url,) = urls
    assert url.startswith("http://127.0.0.1:") and "/?token=" in url
    assert len(url.split("token=")[1]) == 32  # secrets.token_urlsafe(24)
    assert http(url)[0] == 200
    session.stop("test over")
    thread.join(SAFETY_S)
    assert not thread.is_alive(), "serve() did not return after the session ended"


def test_shutdown_ends_serve_with_clients_connected(console_factory: Any) -> None:
    served = console_factory(token="a-token-set-by-the-operator")
    assert served.url.endswith("/?token=a-token-set-by-the-operator")
    with ws_connect(served) as ws:
        until(ws, "hello")
        served.server.shutdown()
        assert closed_code(ws) == 1001
    served.join()
    assert not served.session.ended


# -- hosts and tokens --------------------------------------------------------------------------


def test_check_host() -> None:
    for host in ("127.0.0.1", "127.4.5.6", "localhost", "::1", "[::1]"):
        check_host(host, token_given=False)
    check_host("0.0.0.0", token_given=True)
    with pytest.raises(
        ConsoleInputError,
        match=r"^--host 0\.0\.0\.0 is not a loopback address; give --token to serve beyond this",
    ):
        check_host("0.0.0.0", token_given=False)
    with pytest.raises(ConsoleInputError, match=r"^--host lab-pc is not a loopback address"):
        ConsoleServer(FakeSession(1), host="lab-pc")


def test_check_token_and_the_url() -> None:
    check_token("abcdefghijklmnop")
    with pytest.raises(ConsoleInputError, match=r"^--token must be 16 to 256 characters .* got 5"):
        check_token("short")
    with pytest.raises(ConsoleInputError, match=r"got 17 characters$"):
        check_token("has a space in it")
    assert console_url("::1", 8123, "t" * 16) == f"http://[::1]:8123/?token={'t' * 16}"


def test_a_port_in_use_is_one_line(console_factory: Any) -> None:
    served = console_factory()
    with pytest.raises(ConsoleInputError, match=rf"^--port {served.port}: cannot listen on 127"):
        ConsoleServer(FakeSession(1), port=served.port).serve()


def test_serve_leaves_the_signals_to_its_caller() -> None:
    """serve() in the main thread: SIGINT reaches the caller's handler (which stops the session,
    as the CLI does), uvicorn installs none, and serve() returns."""
    session = FakeSession(2)
    previous = signal.getsignal(signal.SIGINT)
    mine = lambda signum, frame: session.stop("SIGINT (the caller's handler)")  # noqa: E731
    signal.signal(signal.SIGINT, mine)
    try:

        def interrupt(url: str) -> None:
            assert signal.getsignal(signal.SIGINT) is mine
            threading.Timer(0.0, os.kill, (os.getpid(), signal.SIGINT)).start()

        serve(session, ready=interrupt)
        assert signal.getsignal(signal.SIGINT) is mine
    finally:
        signal.signal(signal.SIGINT, previous)
    assert session.calls[-1] == ("stop", "SIGINT (the caller's handler)")


def _scope(headers: dict[str, str], query: str) -> dict[str, Any]:
    return {
        "type": "websocket",
        "path": "/ws",
        "query_string": query.encode(),
        "headers": [(k.lower().encode(), v.encode()) for k, v in headers.items()],
    }


def test_origin_rules_of_a_console_bound_to_every_interface() -> None:
    """With --host 0.0.0.0 (and a token) the page's origin is the address it was loaded from,
    the Host it connects to; anything else is still refused. Checked on request scopes: no
    socket is opened beyond 127.0.0.1 in the tests."""
    token = "t0k3n-of-the-lab-run"
    allowed = origins_of("0.0.0.0", 8421)

    def check(origin: str, host: str, wildcard: bool = True, query: str = "token=" + token) -> Any:
        ws = WebSocket(_scope({"Origin": origin, "Host": host}, query), _never, _never)
        return websocket_refusal(ws, token, allowed, 8421, wildcard)

    assert check("http://192.168.1.5:8421", "192.168.1.5:8421") is None
    assert check("http://0.0.0.0:8421", "0.0.0.0:8421") is None
    assert "not this console's" in check("http://evil.example", "192.168.1.5:8421")
    assert "not this console's" in check("http://192.168.1.5:9000", "192.168.1.5:9000")
    assert "not this console's" in check("http://192.168.1.5:8421", "192.168.1.5:8421", False)
    assert "wrong token" in check("http://192.168.1.5:8421", "192.168.1.5:8421", query="token=x")
    assert is_wildcard("0.0.0.0") and is_wildcard("::") and not is_wildcard("127.0.0.1")


async def _never(*args: Any) -> Any:
    raise AssertionError("the refusal check sends and receives nothing")
