"""The hub's back-pressure, without a network: a client that stops reading never delays the
others, gets at most one state frame queued, and is cut off (1008) when its outbox is full.

The WebSockets are fakes whose ``send`` can be made to block forever; the clock is injected.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

import pytest

from console_fakes import FakeSession
from console_fixtures import ManualClock
from formtrack.console import hub as hub_module
from formtrack.console.hub import OUTBOX, Hub

SAFETY_S = 10.0


class FakeSocket:
    """The part of Starlette's WebSocket the hub uses; ``stuck`` makes every send block."""

    def __init__(self, stuck: bool = False) -> None:
        self.incoming: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
        self.sent: list[str | bytes] = []
        self.closed: tuple[int, str] | None = None
        self.stuck = stuck
        self.got = asyncio.Event()

    def feed(self, message: dict[str, Any]) -> None:
        self.incoming.put_nowait({"type": "websocket.receive", "text": json.dumps(message)})

    async def receive(self) -> dict[str, Any]:
        return await self.incoming.get()

    async def _send(self, data: str | bytes) -> None:
        if self.stuck:
            await asyncio.Event().wait()  # a peer that never reads: blocks until cancelled
        self.sent.append(data)
        self.got.set()

    async def send_text(self, data: str) -> None:
        await self._send(data)

    async def send_bytes(self, data: bytes) -> None:
        await self._send(data)

    async def close(self, code: int = 1000, reason: str = "") -> None:
        self.closed = (code, reason)
        self.incoming.put_nowait({"type": "websocket.disconnect", "code": code})

    def texts(self) -> list[dict[str, Any]]:
        return [json.loads(m) for m in self.sent if isinstance(m, str)]

    async def pong(self, ping: Any) -> None:
        """Wait (safety net) until the pong of ``ping`` was sent."""
        async with asyncio.timeout(SAFETY_S):
            while {"type": "pong", "id": ping} not in self.texts():
                self.got.clear()
                await self.got.wait()


async def _yield_until(condition: Any) -> None:
    async with asyncio.timeout(SAFETY_S):  # a safety net, never a measurement
        while not condition():
            await asyncio.sleep(0.001)


def test_a_client_that_stops_reading_is_skipped_then_cut_off(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(hub_module, "CLOSE_GRACE_S", 0.01)

    async def scenario() -> None:
        session = FakeSession(3)
        clock = ManualClock()
        hub = Hub(session, clock)
        slow, quick = FakeSocket(stuck=True), FakeSocket()
        tasks = [asyncio.create_task(hub.serve_client(ws)) for ws in (slow, quick)]
        await _yield_until(lambda: len(hub.clients) == 2)
        slow_client = hub.clients[1]
        slow.feed({"op": "subscribe", "format": "json", "rate": 100})
        await _yield_until(lambda: slow_client.state_pending)
        for _ in range(5):  # new samples and periods: the unsent frame is not joined by others
            session.advance()
            clock.advance(0.011)
            quick.feed({"op": "ping", "id": session.seq})
            await quick.pong(session.seq)  # the quick client is served meanwhile
        assert slow_client.state_pending
        waiting = list(slow_client.outbox._queue)  # type: ignore[attr-defined]
        assert [type(i).__name__ for i in waiting].count("_State") == 1
        for i in range(OUTBOX + 2):  # every ping wants a pong it cannot take: cut off
            slow.feed({"op": "ping", "id": i})
            clock.advance(0.01)  # inside the rate limit
        await asyncio.wait_for(tasks[0], SAFETY_S)
        assert slow_client.closing and 1 not in hub.clients
        assert ("hold",) in session.calls and hub.controller is None  # it was the controller
        quick.feed({"op": "ping", "id": "still here"})
        await quick.pong("still here")
        await hub.stop()
        await asyncio.wait_for(tasks[1], SAFETY_S)
        assert quick.closed == (1001, "the console is shutting down")

    asyncio.run(scenario())


def test_the_controller_cut_off_for_not_reading_holds_the_reference(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(hub_module, "CLOSE_GRACE_S", 0.01)

    async def scenario() -> None:
        session = FakeSession(2)
        hub = Hub(session, ManualClock())
        stuck = FakeSocket(stuck=True)
        task = asyncio.create_task(hub.serve_client(stuck))
        await _yield_until(lambda: hub.controller == 1)
        stuck.feed({"op": "velocity", "vx": 0.2, "vy": 0.1})
        for i in range(OUTBOX + 1):
            stuck.feed({"op": "ping", "id": i})
        await asyncio.wait_for(task, SAFETY_S)
        assert session.call_names()[-2:] == ["velocity", "hold"]
        assert hub.controller is None
        await hub.stop()

    asyncio.run(scenario())
