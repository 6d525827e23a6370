"""A run played to Foxglove live, over the Foxglove SDK's WebSocket server.

:func:`serve` starts the server (loopback unless another host is asked for) with the run's
channels in a context of their own; :func:`play` waits for the first client to subscribe,
then logs the run's messages at their times (scaled by ``speed``), paced by monotonic
deadlines and sleep. The server keeps at most ``backlog`` messages per client and drops the
oldest beyond, so a slow client never holds the player up.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field

import foxglove
from foxglove.websocket import ChannelView, Client, ServerListener, WebSocketServer

from formtrack.errors import OutputError
from formtrack.formats import record as r
from formtrack.formats.mcap_file import Channels, log_run

__all__ = ["LOOPBACK", "LiveView", "Subscriptions", "play", "serve"]

LOOPBACK = "127.0.0.1"


class Subscriptions(ServerListener):
    """The topics clients have subscribed to so far (the server's threads tell it)."""

    def __init__(self) -> None:
        self.topics: set[str] = set()
        self.changed = threading.Condition()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        with self.changed:
            self.topics.add(channel.topic)
            self.changed.notify_all()

    def wait(self, topics: Collection[str] | None, poll: float) -> None:
        """Until a client subscribed to every one of ``topics`` (None: to any topic); the
        wait wakes every ``poll`` seconds, so Ctrl-C ends it."""
        with self.changed:
            while not (self.topics >= set(topics) if topics is not None else self.topics):
                self.changed.wait(poll)


@dataclass
class LiveView:
    """A running WebSocket server and the run's channels on it."""

    server: WebSocketServer
    channels: Channels
    subscriptions: Subscriptions = field(default_factory=Subscriptions)
    host: str = LOOPBACK

    @property
    def url(self) -> str:
        """``ws://HOST:PORT`` for Foxglove's *Open connection*."""
        host = f"[{self.host}]" if ":" in self.host else self.host  # an IPv6 address
        return f"ws://{host}:{self.server.port}"

    def stop(self) -> None:
        """Stop the server (clients are disconnected)."""
        self.server.stop()


def serve(
    n: int, unicycle: bool, host: str = LOOPBACK, port: int = 8765, backlog: int = 1024
) -> LiveView:
    """Start a Foxglove WebSocket server on ``host:port`` (0: any free port) with the channels
    of a run of ``n`` robots (docs/formats.md).

    Raises
    ------
    OutputError
        The address cannot be listened on (in use, not this machine's), in one line.
    """
    context = foxglove.Context()
    channels = Channels.open(context, n, unicycle)
    listener = Subscriptions()
    try:
        server = foxglove.start_server(
            name="formtrack",
            host=host,
            port=port,
            context=context,
            server_listener=listener,
            message_backlog_size=backlog,
        )
    except RuntimeError as exc:  # the SDK's FoxgloveError: "Failed to bind port: ..."
        reason = str(exc).removeprefix("FoxgloveError: ")
        raise OutputError(f"--foxglove {host}:{port}: {reason}") from None
    return LiveView(server, channels, listener, host)


def play(
    run: r.RunData,
    view: LiveView,
    speed: float = 1.0,
    *,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    topics: Collection[str] | None = None,
    grace: float = 1.0,
    poll: float = 0.2,
) -> None:
    """Wait for a client to subscribe (to all of ``topics``, or else to any topic, then
    ``grace`` seconds more, while Foxglove's panels subscribe to the rest), then log ``run``
    on ``view``'s channels, the messages of run time ``t`` at ``(t - t0) / speed`` seconds
    after the start. ``clock`` and ``sleep`` are injectable (a test plays at once); Ctrl-C
    ends the wait or the play."""
    view.subscriptions.wait(topics, poll)
    if grace > 0:
        sleep(grace)
    t0 = float(run.trajectory.t[0])
    start = clock()

    def pace(t: float) -> None:
        delay = start + (t - t0) / speed - clock()
        if delay > 0:
            sleep(delay)

    log_run(view.channels, run, pace)
