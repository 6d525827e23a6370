"""The ``transport:`` section: how the agents of a decentralised run reach each other (Zenoh).

Endpoints are Zenoh locators ``<protocol>/<address>`` such as ``tcp/192.168.1.10:7447``;
they are checked here (a protocol Zenoh knows, a host and a port 0-65535) so that a typo is one
line before any process starts. A port that is already taken is found when the session opens.
"""

from __future__ import annotations

import re
from typing import Annotated, Literal

from pydantic import Field

from formtrack.errors import ScenarioError
from formtrack.scenario.specs import Count, NonNegative, Positive, _Spec

#: Zenoh's link protocols whose address is ``host:port``.
PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
#: Zenoh's link protocols whose address is a path or a device.
PATH_PROTOCOLS = ("unixsock-stream", "unixpipe", "serial", "vsock")
_HOST = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?)$")


class TransportSpec(_Spec):
    """``transport``: the agents' middleware (``formtrack live --decentralised``, ``agent``).

    Parameters
    ----------
    mode : Zenoh's session mode, ``peer`` (agents talk directly) or ``client`` (through a
        Zenoh router given in ``connect``)
    listen, connect : Zenoh endpoints to listen on and to connect to
    scouting : multicast scouting (agents on one LAN find each other without ``connect``)
    delay_ms, drop_rate, seed : an injected delay and a seeded loss on every link
    timeout : longest wait for a sample's inputs before the agent stops its robot (s)
    lease : Zenoh's lease (s): a peer silent this long is gone, its liveliness tokens with it
        (a hung agent is noticed after it; raise it for many agents on few loaded cores)
    """

    mode: Literal["peer", "client"] = "peer"
    listen: list[str] = Field(default_factory=list)
    connect: list[str] = Field(default_factory=list)
    scouting: Annotated[bool, Field(strict=True)] = False
    delay_ms: NonNegative = 0.0
    drop_rate: Annotated[float, Field(strict=True, ge=0, lt=1)] = 0.0
    seed: Count = 1
    timeout: Positive = 2.0
    lease: Annotated[float, Field(strict=True, ge=0.1, le=60)] = 1.0


def endpoint_problem(text: str, listening: bool) -> str | None:
    """Why ``text`` is not a Zenoh endpoint formtrack can use, or None."""
    proto, sep, rest = text.partition("/")
    address = rest.split("?", 1)[0].split("#", 1)[0]
    if not sep or not address:
        return "must be <protocol>/<address> (e.g. tcp/127.0.0.1:7447)"
    if proto in PATH_PROTOCOLS:
        return None
    if proto not in PORT_PROTOCOLS:
        known = ", ".join(PORT_PROTOCOLS + PATH_PROTOCOLS)
        return f"has an unknown protocol {proto!r} (one of {known})"
    host, colon, port = address.rpartition(":")
    if not colon or not host:
        return f"must give {proto}/<host>:<port>"
    if not _HOST.match(host):
        return f"has a host that does not parse ({host!r})"
    low = 0 if listening else 1
    if not (port.isdigit() and low <= int(port) <= 65535):
        return f"must end in a port {low}-65535"
    return None


def check_transport(spec: TransportSpec) -> None:
    """The rules of ``transport`` that span fields.

    Raises
    ------
    ScenarioError
        Naming the endpoint (``transport.listen[0]``), the rule and the value.
    """
    for key, endpoints in (("listen", spec.listen), ("connect", spec.connect)):
        for i, text in enumerate(endpoints):
            problem = endpoint_problem(text, listening=key == "listen")
            if problem is not None:
                raise ScenarioError(f"transport.{key}[{i}] {problem}, got {text!r}")
    if spec.mode == "client" and not spec.connect:
        raise ScenarioError(
            "transport.mode 'client' needs transport.connect (the Zenoh router to talk "
            "through), got no endpoint"
        )
