"""The transport section, the wire records, and the Zenoh transport on loopback."""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from formtrack.agents.transport import LocalHub, Transport
from formtrack.agents.wire import WIDTHS, Keys, pack, record_size, unpack
from formtrack.errors import ScenarioError, TransportError
from formtrack.scenario import load_scenario

zenoh_link = pytest.importorskip("formtrack.agents.zenoh_link")


def free_port() -> int:
    """A TCP port on 127.0.0.1 nobody listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _spec(transport: dict[str, Any]) -> dict[str, Any]:
    return {
        "robots": {"initial": [[0, 0], [1, 1]]},
        "formation": {"offsets": [[0.5, 0]]},
        "path": {"type": "circle", "center": [0, 0], "radius": 1, "omega": 0.2},
        "transport": transport,
    }


def test_a_transport_section_is_read() -> None:
    s = load_scenario(
        _spec({"listen": ["tcp/127.0.0.1:7447"], "connect": ["tcp/[::1]:7448"], "timeout": 0.5})
    )
    assert s.transport is not None
    assert s.transport.mode == "peer" and not s.transport.scouting and s.transport.timeout == 0.5


@pytest.mark.parametrize(
    ("transport", "message"),
    [
        (
            {"listen": ["tcp/127.0.0.1"]},
            r"^transport\.listen\[0\] must give tcp/<host>:<port>, got",
        ),
        ({"connect": ["tcp/127.0.0.1:0"]}, r"^transport\.connect\[0\] must end in a port 1-65535"),
        ({"listen": ["tcp/127.0.0.1:99999"]}, r"must end in a port 0-65535, got 'tcp/127"),
        ({"listen": ["foo"]}, r"must be <protocol>/<address> \(e\.g\. tcp/127\.0\.0\.1:7447\)"),
        ({"connect": ["http/x:1"]}, r"^transport\.connect\[0\] has an unknown protocol 'http'"),
        ({"listen": ["tcp/bad host:1"]}, r"has a host that does not parse \('bad host'\)"),
        ({"mode": "client"}, r"^transport\.mode 'client' needs transport\.connect"),
        ({"mode": "router"}, r"^transport\.mode must be one of 'peer' or 'client', got 'router'"),
        ({"tiemout": 1}, r"^unknown key 'tiemout' in transport; did you mean 'timeout'\?$"),
        ({"drop_rate": 1.0}, r"^transport\.drop_rate must be < 1, got 1$"),
        ({"timeout": 0}, r"^transport\.timeout must be > 0, got 0$"),
        ({"lease": 0.01}, r"^transport\.lease must be >= 0\.1, got 0\.01$"),
    ],
)
def test_bad_transport_config_is_one_line(transport: dict[str, Any], message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        load_scenario(_spec(transport))


def test_records_round_trip_with_fixed_sizes() -> None:
    for kind, width in WIDTHS.items():
        values = np.arange(width) * 1.25 - 3.0
        payload = pack(kind, 123456789, 1.5e9, values)
        assert len(payload) == record_size(kind) == 16 + 8 * width
        k, t, back = unpack(kind, payload)
        assert (k, t) == (123456789, 1.5e9)
        np.testing.assert_array_equal(back, values)
    with pytest.raises(TransportError, match=r"^a pose record has 40 bytes, got 32"):
        unpack("pose", pack("cmd", 1, 0.0, np.zeros(2)))


def test_fleet_names_are_key_chunks() -> None:
    assert Keys("lab-1").of("pose", 3) == "formtrack/lab-1/pose/3"
    assert Keys("lab-1").of("path") == "formtrack/lab-1/path"
    with pytest.raises(TransportError, match=r"^--fleet must be 1-64 letters"):
        Keys("a/b")


def _exchange(a: Transport, b: Transport, wait: Callable[[threading.Event], bool]) -> None:
    """b subscribes and holds a token; a sees the token, publishes, then b's token goes."""
    got: list[tuple[str, bytes]] = []
    arrived, seen, went = threading.Event(), threading.Event(), threading.Event()

    def on_sample(key: str, payload: bytes) -> None:
        got.append((key, payload))
        arrived.set()

    def on_token(key: str, alive: bool) -> None:
        (seen if alive else went).set()

    b.subscribe("formtrack/t/pose/*", on_sample)
    token = b.declare_token("formtrack/t/alive/2")
    a.watch_liveliness("formtrack/t/alive/*", on_token)
    assert wait(seen), "the token was not seen"
    a.publish("formtrack/t/pose/7", b"\x01\x02")
    a.publish("formtrack/t/cmd/7", b"not for b")
    assert wait(arrived), "the sample did not arrive"
    token.close()
    assert wait(went), "the token's end was not seen"
    assert got == [("formtrack/t/pose/7", b"\x01\x02")]


def test_the_local_hub_delivers_and_tells_liveliness() -> None:
    hub = LocalHub()
    _exchange(hub.transport(), hub.transport(), lambda e: e.is_set())


def test_zenoh_peers_on_loopback() -> None:
    port = free_port()
    a = zenoh_link.ZenohTransport(listen=[f"tcp/127.0.0.1:{port}"])
    b = zenoh_link.ZenohTransport(listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])
    try:
        _exchange(a, b, lambda e: e.wait(10.0))
    finally:
        b.close()
        a.close()


def test_a_port_in_use_is_one_line() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(TransportError) as info:
            zenoh_link.ZenohTransport(listen=[f"tcp/127.0.0.1:{port}"], what="robot 2's agent")
    text = str(info.value)
    assert "\n" not in text and ".rs:" not in text
    assert text.startswith(
        f"robot 2's agent: cannot open the Zenoh session (peer, tcp/127.0.0.1:{port})"
    )
    assert "Address already in use" in text
