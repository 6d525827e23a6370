"""The :class:`~formtrack.agents.transport.Transport` over Zenoh (``eclipse-zenoh``).

The only module of formtrack that imports ``zenoh`` (the ``agents`` extra). A session is a
peer (agents talk directly; peers learn each other's endpoints from the ones they connect to,
Zenoh's gossip) or a client of a Zenoh router; multicast scouting is off unless
``transport.scouting`` is on. Zenoh's own errors (a port in use, an endpoint it refuses)
become one-line :class:`~formtrack.errors.TransportError` when the session opens, before any
robot moves.
"""

from __future__ import annotations

import contextlib
import json
import re
import threading
from collections.abc import Sequence
from typing import Any

from formtrack.agents.transport import Handle, OnLiveliness, OnSample
from formtrack.errors import FormtrackError, TransportError

_HINT = "install the agents extra: pip install 'formtrack[agents]'"
#: Zenoh's lease (ms): a peer silent this long is gone (its liveliness tokens with it).
LEASE_MS = 1000


def _zenoh() -> Any:
    try:
        import zenoh
    except ImportError:
        raise FormtrackError(f"the decentralised runtime needs eclipse-zenoh; {_HINT}") from None
    return zenoh


def _reason(exc: BaseException) -> str:
    """Zenoh's message without its source locations (`` at /root/.cargo/...rs:61.``)."""
    text = re.sub(r" at /\S+?\.rs:\d+\.?", "", str(exc))
    text = re.sub(r"\[(\S+): ", r"\1: ", text).replace(".]", "").rstrip("]. ")
    return " ".join(text.split())


class ZenohTransport:
    """A Zenoh session.

    Parameters
    ----------
    mode : ``"peer"`` or ``"client"``
    listen, connect : Zenoh endpoints (``tcp/127.0.0.1:7447``)
    scouting : multicast scouting on
    what : who opens it, for the error message (``"robot 2's agent"``)
    lease : Zenoh's lease (s; ``transport.lease``)

    Raises
    ------
    TransportError
        The session cannot open (a port in use, an endpoint Zenoh refuses), on one line.
    """

    def __init__(
        self,
        mode: str = "peer",
        listen: Sequence[str] = (),
        connect: Sequence[str] = (),
        scouting: bool = False,
        what: str = "transport",
        lease: float = LEASE_MS / 1000.0,
    ) -> None:
        zenoh = _zenoh()
        with contextlib.suppress(Exception):  # already initialised in this process
            zenoh.init_log_from_env_or("error")
        conf = zenoh.Config()
        try:
            conf.insert_json5("mode", json.dumps(mode))
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
            conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(scouting)))
            # A hung peer (SIGSTOP, a frozen computer) is declared gone after the lease (1 s by
            # default; Zenoh's own is 10 s); a killed one is seen at once (its links close).
            conf.insert_json5("transport/link/tx/lease", json.dumps(round(lease * 1000)))
            conf.insert_json5("transport/link/tx/keep_alive", json.dumps(4))
            self._session = zenoh.open(conf)
        except zenoh.ZError as exc:
            where = ", ".join(listen) or ", ".join(connect) or "no endpoint"
            raise TransportError(
                f"{what}: cannot open the Zenoh session ({mode}, {where}): {_reason(exc)}"
            ) from None
        self._zenoh = zenoh
        self._publishers: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._handles: list[Any] = []

    def publish(self, key: str, payload: bytes) -> None:
        """Put ``payload`` on ``key`` (one declared publisher per key)."""
        pub = self._publishers.get(key)
        if pub is None:
            with self._lock:
                pub = self._publishers.setdefault(key, self._session.declare_publisher(key))
        pub.put(payload)

    def subscribe(self, key_expr: str, callback: OnSample) -> Handle:
        """Subscribe ``callback(key, payload)`` to ``key_expr``."""

        def deliver(sample: Any) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())

        return self._keep(self._session.declare_subscriber(key_expr, deliver))

    def declare_token(self, key: str) -> Handle:
        """A liveliness token on ``key``."""
        return self._keep(self._session.liveliness().declare_token(key))

    def watch_liveliness(self, key_expr: str, callback: OnLiveliness) -> Handle:
        """Tokens matching ``key_expr``, those alive now first (Zenoh's ``history``)."""
        put = self._zenoh.SampleKind.PUT

        def deliver(sample: Any) -> None:
            callback(str(sample.key_expr), sample.kind == put)

        sub = self._session.liveliness().declare_subscriber(key_expr, deliver, history=True)
        return self._keep(sub)

    def close(self) -> None:
        """Undeclare everything and close the session."""
        handles, self._handles = self._handles, []
        for h in reversed(handles):
            with contextlib.suppress(Exception):  # the session may already be closing
                h.undeclare()
        self._session.close()

    def _keep(self, entity: Any) -> Handle:
        self._handles.append(entity)
        return _Undeclare(entity)


class _Undeclare:
    def __init__(self, entity: Any) -> None:
        self._entity: Any = entity

    def close(self) -> None:
        entity, self._entity = self._entity, None
        if entity is not None:
            with contextlib.suppress(Exception):  # already undeclared with its session
                entity.undeclare()
