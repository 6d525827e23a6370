"""A WebSocket and HTTP client for the console tests (the ``websockets`` sync client and
``urllib``): each receive has a timeout that is a safety net, never a measurement."""

from __future__ import annotations

import itertools
import json
import struct
import urllib.error
import urllib.request
from typing import Any

import numpy as np
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from console_fixtures import Served

SAFETY_S = 10.0  # every receive: a safety net, never a measurement
_ids = itertools.count(1)


def ws_connect(served: Served, query: str | None = None, **kwargs: Any) -> ClientConnection:
    url = f"ws://127.0.0.1:{served.port}/ws" + (
        f"?token={served.token}" if query is None else query
    )
    return connect(url, open_timeout=SAFETY_S, close_timeout=SAFETY_S, max_queue=None, **kwargs)


def recv(ws: ClientConnection) -> dict[str, Any] | bytes:
    message = ws.recv(timeout=SAFETY_S)
    return message if isinstance(message, bytes) else json.loads(message)


def until(ws: ClientConnection, kind: str) -> dict[str, Any]:
    """The next JSON message of ``type`` ``kind`` (others are skipped)."""
    while True:
        message = recv(ws)
        if isinstance(message, dict) and message["type"] == kind:
            return message


def ask(ws: ClientConnection, payload: str | bytes | dict[str, Any]) -> list[dict[str, Any]]:
    """Send ``payload`` then a ping; the JSON messages (not state, not events) before the pong.
    The server handles a client's messages in order, so the answers to ``payload`` are there."""
    ws.send(json.dumps(payload) if isinstance(payload, dict) else payload)
    ping = next(_ids)
    ws.send(json.dumps({"op": "ping", "id": ping}))
    answers = []
    while True:
        message = recv(ws)
        if isinstance(message, bytes) or message["type"] in ("state", "event"):
            continue
        if message == {"type": "pong", "id": ping}:
            return answers
        answers.append(message)


def refusal(ws: ClientConnection, payload: str | bytes | dict[str, Any]) -> dict[str, Any]:
    answers = ask(ws, payload)
    assert [a["type"] for a in answers] == ["error"], answers
    return answers[0]


def http(url: str, cookie: str | None = None) -> tuple[int, dict[str, str], bytes]:
    request = urllib.request.Request(url, headers={"Cookie": cookie} if cookie else {})
    try:
        with urllib.request.urlopen(request, timeout=SAFETY_S) as response:
            return response.status, _lower(response.headers), response.read()
    except urllib.error.HTTPError as exc:
        return exc.code, _lower(exc.headers), exc.read()


def _lower(headers: Any) -> dict[str, str]:
    return {k.lower(): v for k, v in headers.items()}


def closed_code(ws: ClientConnection) -> int | None:
    """Read until the server closes; the close code it sent (None: no close frame seen)."""
    try:
        while True:
            ws.recv(timeout=SAFETY_S)
    except ConnectionClosed as exc:
        return exc.rcvd.code if exc.rcvd is not None else None


def decode_like_the_docs(data: bytes) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """The decoder of docs/console.md, written out (not protocol.decode_binary)."""
    assert data[:4] == b"FTS1"
    (size,) = struct.unpack_from("<I", data, 4)
    header = json.loads(data[8 : 8 + size])
    offset = (8 + size + 3) // 4 * 4
    n = header["n"]
    block = np.frombuffer(data, "<f4", n * 9, offset).reshape(n, 9)
    flags = np.frombuffer(data, np.uint8, n, offset + 36 * n)
    assert len(data) == offset + 37 * n
    assert set(data[8 + size : offset]) <= {0}
    return header, block, flags
