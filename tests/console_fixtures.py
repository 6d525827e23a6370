"""Fixtures that serve a console on 127.0.0.1 (a free port) in a thread, for the protocol and the
browser tests (imported by conftest.py).

- ``console_server``: ``(url, session, token)`` with a :class:`~console_fakes.FakeSession` of 3
  unicycles and the real clock;
- ``console_factory``: ``start(session=None, clock=None) -> Served`` for other sessions or an
  injected clock (a :class:`ManualClock`); every console started is shut down after the test.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest

from console_fakes import FakeSession

#: Safety net only: a console that does not listen or end within this fails the test.
START_TIMEOUT_S = 20.0


class ManualClock:
    """A monotonic clock that moves only when told (``clock()`` reads it)."""

    def __init__(self, now: float = 1000.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now

    def advance(self, dt: float) -> None:
        self.now += dt


@dataclass
class Served:
    """A console served in a thread: its URL, token, session and server."""

    url: str
    token: str
    port: int
    session: Any
    server: Any
    thread: threading.Thread
    errors: list[BaseException] = field(default_factory=list)

    @property
    def ws_url(self) -> str:
        return f"ws://127.0.0.1:{self.port}/ws?token={self.token}"

    @property
    def origin(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def join(self, timeout: float = START_TIMEOUT_S) -> None:
        """Wait for ``serve()`` to return (fails the test if it does not)."""
        self.thread.join(timeout)
        if self.thread.is_alive():
            pytest.fail(f"serve() did not return within {timeout} s (safety net)")
        if self.errors:
            raise self.errors[0]


def _start(session: Any, clock: Callable[[], float] | None, token: str | None) -> Served:
    from formtrack.console.server import ConsoleServer

    kwargs: dict[str, Any] = {} if clock is None else {"clock": clock}
    server = ConsoleServer(session, "127.0.0.1", 0, token, **kwargs)
    listening = threading.Event()
    errors: list[BaseException] = []

    def run() -> None:
        try:
            server.serve(ready=lambda url: listening.set())
        except BaseException as exc:  # reported by the test thread
            errors.append(exc)
            listening.set()

    thread = threading.Thread(target=run, name="console-server", daemon=True)
    thread.start()
    if not listening.wait(START_TIMEOUT_S):
        pytest.fail(f"the console did not listen within {START_TIMEOUT_S} s (safety net)")
    if errors:
        raise errors[0]
    return Served(server.url, server.token, server.port, session, server, thread, errors)


@pytest.fixture
def console_factory() -> Iterator[Callable[..., Served]]:
    """``start(session=None, clock=None, token=None) -> Served``; all shut down afterwards."""
    started: list[Served] = []

    def start(
        session: Any = None, clock: Callable[[], float] | None = None, token: str | None = None
    ) -> Served:
        served = _start(session if session is not None else FakeSession(3), clock, token)
        started.append(served)
        return served

    yield start
    for served in started:
        if isinstance(served.session, FakeSession):
            served.session.stop_ticking()
        served.server.shutdown()
        served.join()


@pytest.fixture
def console_server(console_factory: Callable[..., Served]) -> tuple[str, FakeSession, str]:
    """``(url, session, token)``: a console of a 3-robot FakeSession on 127.0.0.1."""
    served = console_factory()
    return served.url, served.session, served.token
