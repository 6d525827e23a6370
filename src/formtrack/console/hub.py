"""The console's WebSocket clients: roles, validated commands, the state and event streams.

One :class:`Hub` per served :class:`~formtrack.console.session.Session`, living in the
server's asyncio loop. It never waits on the session: session methods return at once, the
state stream polls :meth:`Session.latest` from each client's own task, and only
:meth:`Session.wait` runs, in a worker thread, to notice the end of the run.

Each client has a bounded outbox and one writer task, so a slow client never delays the
others: its state frames are skipped while the previous one is still unsent, and a client
that stops reading altogether is cut off (close 1008).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, MutableMapping
from dataclasses import dataclass, field
from typing import Any, Literal

from starlette.websockets import WebSocket

from formtrack.console import protocol as p
from formtrack.console.session import Frame, Session
from formtrack.errors import ConsoleInputError

LOG = logging.getLogger("formtrack.console")

Role = Literal["control", "watch"]
#: Messages waiting for a client before it counts as not reading (and is cut off).
OUTBOX = 256
#: How often new session events are looked for (s), and the ``session.wait`` slice (s).
EVENT_POLL_S = 0.05
END_POLL_S = 0.2
#: How long a closing client's writer may take to send its last messages (s).
CLOSE_GRACE_S = 2.0
PROTOCOL_VERSION = 1
#: Refusals logged as warnings per client (a flood of bad messages must not flood the log).
LOGGED_REFUSALS = 20


@dataclass(frozen=True)
class _Close:
    code: int
    reason: str


@dataclass(frozen=True)
class _State:
    data: str | bytes


_Item = str | bytes | _Close | _State


@dataclass(eq=False)
class Client:
    """One WebSocket client: its role, subscription, token bucket and outbox."""

    id: int
    ws: WebSocket
    role: Role
    limit: p.RateLimit
    outbox: asyncio.Queue[_Item] = field(default_factory=lambda: asyncio.Queue(OUTBOX))
    format: Literal["binary", "json"] = "binary"
    rate: float = p.DEFAULT_RATE
    stream: asyncio.Task[None] | None = None
    writer: asyncio.Task[None] | None = None
    state_pending: bool = False
    closing: bool = False
    refusals: int = 0


class Hub:
    """The clients of one console and what they may ask of the session.

    Parameters
    ----------
    session : the run served
    clock : monotonic seconds for the rate limits and the state stream's pacing (injected in
        tests; real sleeps only decide how often the clock is looked at)
    """

    def __init__(self, session: Session, clock: Callable[[], float] = time.monotonic) -> None:
        self.session = session
        self.clock = clock
        self.clients: dict[int, Client] = {}
        self.controller: int | None = None
        self.ended = False
        #: Called (in the loop) once every client was sent ``end`` after the run ended.
        self.on_end: list[Callable[[], None]] = []
        self._next_id = 1
        self._events_seen = 0
        self._reason: str | None = None
        self._folder: str | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._cache: dict[str, tuple[Frame, str | bytes]] = {}

    # -- life cycle -------------------------------------------------------------------------

    def start(self) -> None:
        """Start the event pump and the end watch (idempotent; needs a running loop)."""
        if not self._tasks:
            self._tasks = [
                asyncio.create_task(self._pump_events_forever()),
                asyncio.create_task(self._watch_end()),
            ]

    async def stop(self, code: int = 1001, reason: str = "the console is shutting down") -> None:
        """Close every client with ``code`` and stop the hub's tasks."""
        await self._close_all(None, code, reason)
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._tasks = []

    async def _watch_end(self) -> None:
        while not await self._ended_now():
            pass
        self._pump_events()
        self.ended = True
        await self._close_all(self.end_message(), 1000, "the run has ended")
        for callback in self.on_end:
            callback()

    async def _ended_now(self) -> bool:
        try:
            return await asyncio.to_thread(self.session.wait, END_POLL_S)
        except Exception:  # a broken wait must not hide the end: look at `ended` instead
            LOG.exception("session.wait() failed")
            await asyncio.sleep(END_POLL_S)
            try:
                return bool(self.session.ended)
            except Exception:
                return False

    async def _close_all(self, last: dict[str, Any] | None, code: int, reason: str) -> None:
        clients = list(self.clients.values())
        for client in clients:
            if last is not None:
                self._send(client, last)
            self._close(client, code, reason)
        writers = [c.writer for c in clients if c.writer is not None]
        if writers:
            await asyncio.wait(writers, timeout=CLOSE_GRACE_S)

    def end_message(self) -> dict[str, Any]:
        """``{"type": "end", "state", "reason", "folder"}`` of the ended run."""
        frame = self.session.latest()
        ended = frame is not None and frame.state in ("stopped", "finished")
        state = frame.state if frame is not None and ended else "stopped"
        return {"type": "end", "state": state, "reason": self._reason, "folder": self._folder}

    # -- events -----------------------------------------------------------------------------

    async def _pump_events_forever(self) -> None:
        while True:
            self._pump_events()
            await asyncio.sleep(EVENT_POLL_S)

    def _pump_events(self) -> None:
        try:
            new = self.session.events_since(self._events_seen)
        except Exception:
            LOG.exception("session.events_since(%d) failed", self._events_seen)
            return
        self._events_seen += len(new)
        for event in new:
            if isinstance(event, dict):
                self._reason = str(event["reason"]) if event.get("reason") else self._reason
                self._folder = str(event["folder"]) if event.get("folder") else self._folder
            for client in list(self.clients.values()):
                self._send(client, {"type": "event", "event": event})

    # -- one client -------------------------------------------------------------------------

    async def serve_client(self, ws: WebSocket) -> None:
        """Serve one accepted WebSocket until it disconnects or is cut off."""
        self.start()
        client = self._join(ws)
        client.writer = asyncio.create_task(self._write(client))
        try:
            if self.ended:
                self._send(client, self.end_message())
                self._close(client, 1000, "the run has ended")
            else:
                self._hello(client)
            while not client.closing:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    break
                if not client.limit.allow():
                    self._refuse(client, p.RATE_MESSAGE, None)
                    self._close(client, 1008, "rate limit")
                    break
                self._on_message(client, message)
        except Exception:  # whatever happened to this connection, the others go on
            LOG.exception("client %d: connection failed", client.id)
        finally:
            await self._leave(client)

    def _join(self, ws: WebSocket) -> Client:
        role: Role = "control" if self.controller is None else "watch"
        client = Client(self._next_id, ws, role, p.RateLimit(clock=self.clock))
        self._next_id += 1
        self.clients[client.id] = client
        if role == "control":
            self.controller = client.id
        LOG.info("client %d connected (%s)", client.id, role)
        return client

    def _hello(self, client: Client) -> None:
        try:
            info = self.session.info()
        except Exception:
            LOG.exception("session.info() failed")
            info = {}
        hello = {"type": "hello", "version": PROTOCOL_VERSION, "role": client.role}
        self._send(client, {**hello, "client": client.id, "info": info})

    async def _leave(self, client: Client) -> None:
        self.clients.pop(client.id, None)
        if self.controller == client.id:  # at once: a lost controller never leaves it driving
            self.controller = None
            LOG.info("controlling client %d left; the reference holds", client.id)
            if not self.ended:
                self._hold()
        else:
            LOG.info("client %d left", client.id)
        if client.stream is not None:
            client.stream.cancel()
        if client.writer is not None:
            if client.closing:  # let it send its last messages and the close frame
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(asyncio.shield(client.writer), CLOSE_GRACE_S)
            client.writer.cancel()
        client.closing = True

    # -- sending ----------------------------------------------------------------------------

    async def _write(self, client: Client) -> None:
        ws = client.ws
        try:
            while True:
                item = await client.outbox.get()
                if isinstance(item, _Close):
                    await ws.close(item.code, item.reason)
                    return
                data = item.data if isinstance(item, _State) else item
                if isinstance(data, bytes):
                    await ws.send_bytes(data)
                else:
                    await ws.send_text(data)
                if isinstance(item, _State):
                    client.state_pending = False
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # the peer went away; _leave cleans up
            LOG.debug("client %d: send failed: %s", client.id, exc)

    def _offer(self, client: Client, item: _Item) -> None:
        if client.closing:
            return
        try:
            client.outbox.put_nowait(item)
        except asyncio.QueueFull:
            LOG.warning("client %d is not reading its messages; cut off", client.id)
            while not client.outbox.empty():
                client.outbox.get_nowait()
            self._close(client, 1008, "not reading")

    def _send(self, client: Client, message: dict[str, Any]) -> None:
        self._offer(client, p.dumps(message))

    def _close(self, client: Client, code: int, reason: str) -> None:
        if not client.closing:
            self._offer(client, _Close(code, reason))
            client.closing = True

    def _refuse(self, client: Client, line: str, op: str | None) -> None:
        client.refusals += 1
        if client.refusals <= LOGGED_REFUSALS:
            LOG.warning("client %d: refused: %s", client.id, line)
            if client.refusals == LOGGED_REFUSALS:
                LOG.warning("client %d: further refusals are logged at debug level", client.id)
        else:
            LOG.debug("client %d: refused: %s", client.id, line)
        self._send(client, {"type": "error", "error": line, "op": op})

    # -- receiving --------------------------------------------------------------------------

    def _on_message(self, client: Client, message: MutableMapping[str, Any]) -> None:
        if message.get("bytes") is not None:
            self._refuse(client, "message: binary frames are not accepted; send JSON text", None)
            return
        try:
            op = p.parse_client_message(message.get("text") or "")
        except p.ClientMessageError as exc:
            self._refuse(client, str(exc), exc.op)
            return
        if op.op in p.CONTROL_OPS and self.controller != client.id:
            self._refuse(client, p.watcher_refusal(op.op), op.op)
            return
        self._dispatch(client, op)

    def _dispatch(self, client: Client, op: p.Op) -> None:
        s = self.session
        match op:
            case p.PingOp():
                self._send(client, {"type": "pong", "id": op.id})
            case p.SubscribeOp():
                client.format, client.rate = op.format, op.rate
                if client.stream is None:
                    client.stream = asyncio.create_task(self._stream(client))
            case p.TakeControlOp():
                self._take_control(client)
            case p.StopOp():
                reason = f"operator stop (console client {client.id})"
                self._call(client, "stop", lambda: s.stop(reason))
            case p.TargetOp():
                self._call(client, "target", lambda: s.target(op.x, op.y))
            case p.VelocityOp():
                self._call(client, "velocity", lambda: s.velocity(op.vx, op.vy))
            case p.SetOp():
                self._call(client, "set", lambda: s.set(op.path, op.value))
            case p.HoldOp() | p.StartOp() | p.PauseOp() | p.FinishOp():
                self._call(client, op.op, getattr(s, op.op))

    def _call(self, client: Client, op: str, call: Callable[[], None]) -> None:
        try:
            call()
        except ConsoleInputError as exc:
            self._refuse(client, str(exc), op)
        except Exception as exc:  # a bug in the session must not take the server down
            LOG.exception("client %d: session.%s failed", client.id, op)
            self._refuse(client, f"{op}: the session failed: {p.show(str(exc), 200)}", op)

    def _hold(self) -> None:
        """Hold the reference on the server's own account (no client asked: nobody to answer)."""
        try:
            self.session.hold()
        except ConsoleInputError as exc:  # e.g. a path that cannot be driven: nothing to hold
            LOG.debug("session.hold() refused: %s", exc)
        except Exception:
            LOG.exception("session.hold() failed")

    def _take_control(self, client: Client) -> None:
        old = self.controller
        if old != client.id:
            self.controller, client.role = client.id, "control"
            previous = self.clients.get(old) if old is not None else None
            if previous is not None:
                previous.role = "watch"
                self._send(previous, {"type": "role", "role": "watch"})
                # The old controller may have been driving: hold until the new one drives.
                self._hold()
            LOG.info("client %d takes control (from %s)", client.id, old)
        self._send(client, {"type": "role", "role": "control"})

    # -- the state stream -------------------------------------------------------------------

    def encoded(self, frame: Frame, fmt: str) -> str | bytes:
        """The frame's state message in ``fmt`` (encoded once per frame for all clients)."""
        cached = self._cache.get(fmt)
        if cached is not None and cached[0] is frame:
            return cached[1]
        data: str | bytes
        data = p.encode_binary(frame) if fmt == "binary" else p.dumps(p.encode_json(frame))
        self._cache[fmt] = (frame, data)
        return data

    async def _stream(self, client: Client) -> None:
        """Send the latest frame at most ``rate`` times per second of :attr:`clock`, and
        only when its ``seq`` changed (never faster than the samples)."""
        last_seq: int | None = None
        last_sent = -math.inf
        while not client.closing:
            period = 1.0 / client.rate
            wait = last_sent + period - self.clock()
            if wait > 0:
                await asyncio.sleep(min(wait, period))
                continue
            fresh = self._fresh_state(client, last_seq)
            if fresh is None:
                await asyncio.sleep(period)
                continue
            client.state_pending = True
            last_seq, data = fresh
            self._offer(client, _State(data))
            last_sent = self.clock()

    def _fresh_state(self, client: Client, last_seq: int | None) -> tuple[int, str | bytes] | None:
        """``(seq, message)`` of the latest frame if it is new and the client is ready."""
        try:
            frame = self.session.latest()
            if frame is None or frame.seq == last_seq or client.state_pending:
                return None
            return frame.seq, self.encoded(frame, client.format)
        except Exception:
            LOG.exception("client %d: the state could not be read or encoded", client.id)
            return None
