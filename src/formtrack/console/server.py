"""The console's web server: a Starlette application under uvicorn.

- :func:`console_app` builds the application for one :class:`~formtrack.console.session.Session`:
  the page (``static/``), ``/info`` and the WebSocket ``/ws`` (:mod:`formtrack.console.hub`);
  every HTTP and WebSocket request needs the token (``?token=`` or the HttpOnly cookie), a
  WebSocket from a foreign ``Origin`` is refused, and every response carries the security
  headers of ``docs/console.md``;
- :func:`serve` (or :class:`ConsoleServer`) runs it with uvicorn in the calling thread until the
  run ends, without touching signal handlers (the caller owns SIGINT/SIGTERM and calls
  ``session.stop()``).
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import re
import secrets
import socket
import threading
import time
from collections.abc import AsyncIterator, Callable, Generator, Iterable
from importlib import resources
from pathlib import Path

import uvicorn
from starlette.applications import Starlette
from starlette.datastructures import MutableHeaders
from starlette.middleware import Middleware
from starlette.requests import HTTPConnection, Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.types import ASGIApp, Message, Receive, Scope, Send
from starlette.websockets import WebSocket

from formtrack.console import DEFAULT_HOST
from formtrack.console.hub import Hub
from formtrack.console.protocol import jsonable
from formtrack.console.session import Session
from formtrack.errors import ConsoleInputError

LOG = logging.getLogger("formtrack.console")

COOKIE = "formtrack_console"
#: Headers of every HTTP response (nothing loads from elsewhere, nothing is cached).
SECURITY_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "Content-Security-Policy": (
        "default-src 'self'; connect-src 'self' ws: ; img-src 'self' data:; frame-ancestors 'none'"
    ),
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
}
REFUSED = "formtrack console: missing or wrong token; open the URL that formtrack console printed\n"
#: The largest WebSocket message the transport reads (1 MiB): anything longer than 4096 bytes
#: up to it is answered with an error; a longer one closes the connection (code 1009).
WS_MAX_SIZE = 1 << 20
TOKEN_RULE = re.compile(r"[A-Za-z0-9_-]{16,256}")
#: WebSocket keepalive (s): a peer that vanished without closing (a laptop lid, a lost network)
#: is noticed within about PING_INTERVAL_S + PING_TIMEOUT_S, and a lost controller then holds.
PING_INTERVAL_S = 2.5
PING_TIMEOUT_S = 5.0
#: How long uvicorn may take to close the last connections when it stops (s).
SHUTDOWN_GRACE_S = 3.0


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and the loopback addresses (``127.0.0.0/8``, ``::1``)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_host(host: str, token_given: bool) -> None:
    """Refuse to serve beyond this machine without an explicit token.

    Raises
    ------
    ConsoleInputError
        ``host`` is not a loopback address and no token was given.
    """
    if not is_loopback(host) and not token_given:
        raise ConsoleInputError(
            f"--host {host} is not a loopback address; give --token to serve beyond this machine"
        )


def check_token(token: str) -> None:
    """A token must be 16 to 256 characters of ``A-Z a-z 0-9 _ -`` (safe in a URL).

    Raises
    ------
    ConsoleInputError
        It is not.
    """
    if not TOKEN_RULE.fullmatch(token):
        raise ConsoleInputError(
            "--token must be 16 to 256 characters of A-Z a-z 0-9 _ -, "
            f"got {len(token)} characters{'' if token.isascii() else ' (not ASCII)'}"
        )


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def console_url(host: str, port: int, token: str) -> str:
    """The URL the console prints: ``http://HOST:PORT/?token=TOKEN``."""
    return f"http://{_url_host(host)}:{port}/?token={token}"


def origins_of(host: str, port: int, extra: Iterable[str] = ()) -> frozenset[str]:
    """The WebSocket ``Origin`` values accepted: the console's own ``http://HOST:PORT``, and
    the loopback names when bound to loopback, plus ``extra``."""
    hosts = {_url_host(host)}
    if is_loopback(host):
        hosts |= {"127.0.0.1", "localhost", "[::1]"}
    own = {f"http://{h}:{port}".lower() for h in hosts}
    return frozenset(own | {o.lower().rstrip("/") for o in extra})


def _token_ok(given: str | None, token: str) -> bool:
    return given is not None and secrets.compare_digest(given.encode(), token.encode())


def _given_token(scope: Scope) -> tuple[str | None, bool]:
    """The request's token (the query's first, else the cookie's) and whether it was the query."""
    request = HTTPConnection(scope)
    query = request.query_params.get("token")
    return (query, True) if query is not None else (request.cookies.get(COOKIE), False)


class _Guard:
    """ASGI middleware: the token on every HTTP request, the security headers on every
    response, the cookie set on a good ``GET /?token=``. WebSockets pass to their route."""

    def __init__(self, app: ASGIApp, token: str) -> None:
        self.app = app
        self.token = token

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given, from_query = _given_token(scope)
        set_cookie = from_query and scope["path"] == "/"

        async def send_secured(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in SECURITY_HEADERS.items():
                    headers[name] = value
                if set_cookie:
                    headers.append(
                        "set-cookie", f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
                    )
            await send(message)

        if not _token_ok(given, self.token):
            LOG.warning(
                "HTTP %s %s refused: %s token",
                scope["method"],
                scope["path"],
                "wrong" if given else "no",
            )
            set_cookie = False
            await PlainTextResponse(REFUSED, status_code=403)(scope, receive, send_secured)
            return
        await self.app(scope, receive, send_secured)


def static_folder() -> Path:
    """The page's folder inside the package (``formtrack/console/static``)."""
    return Path(str(resources.files("formtrack.console").joinpath("static")))


def console_app(
    session: Session,
    token: str,
    *,
    host: str,
    port: int,
    clock: Callable[[], float] = time.monotonic,
    origins: Iterable[str] = (),
) -> Starlette:
    """The console's ASGI application for ``session``.

    Parameters
    ----------
    session : the run served
    token : the token every request must carry
    host, port : the address as printed (the accepted WebSocket ``Origin`` is built from them)
    clock : monotonic seconds for the rate limits and the state stream (injected in tests)
    origins : further ``Origin`` values to accept (e.g. ``http://192.168.1.5:8000``)

    Returns
    -------
    The Starlette app; its ``state.hub`` is the :class:`~formtrack.console.hub.Hub`.
    """
    hub = Hub(session, clock)
    allowed = origins_of(host, port, origins)
    wildcard = is_wildcard(host)
    folder = static_folder()

    async def index(request: Request) -> Response:
        page = folder / "index.html"
        if not page.is_file():
            return PlainTextResponse("formtrack console: the page is not installed\n", 404)
        return FileResponse(page, media_type="text/html")

    async def info(request: Request) -> Response:
        try:
            return JSONResponse(jsonable(session.info()))
        except Exception:
            LOG.exception("session.info() failed")
            return PlainTextResponse("formtrack console: session.info() failed\n", 500)

    async def ws(websocket: WebSocket) -> None:
        refusal = websocket_refusal(websocket, token, allowed, port, wildcard)
        if refusal is not None:
            LOG.warning("WebSocket refused: %s", refusal)
            if "websocket.http.response" in websocket.scope.get("extensions", {}):
                await websocket.send_denial_response(PlainTextResponse(refusal + "\n", 403))
            else:
                await websocket.close(1008, "refused")
            return
        await websocket.accept()
        await hub.serve_client(websocket)

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        hub.start()
        try:
            yield
        finally:
            await hub.stop()

    routes = [
        Route("/", index),
        Route("/info", info),
        WebSocketRoute("/ws", ws),
        Mount("/static", StaticFiles(directory=folder) if folder.is_dir() else _missing),
    ]
    app = Starlette(routes=routes, middleware=[Middleware(_Guard, token=token)], lifespan=lifespan)
    app.state.hub = hub
    return app


async def _missing(scope: Scope, receive: Receive, send: Send) -> None:
    missing = PlainTextResponse("formtrack console: the page is not installed\n", 404)
    await missing(scope, receive, send)


def is_wildcard(host: str) -> bool:
    """True for the addresses that mean every interface (``0.0.0.0``, ``::``)."""
    try:
        return ipaddress.ip_address(host.strip("[]")).is_unspecified
    except ValueError:
        return False


def websocket_refusal(
    websocket: WebSocket, token: str, allowed: frozenset[str], port: int, wildcard: bool
) -> str | None:
    """Why the WebSocket must be refused (a missing or wrong token, a foreign ``Origin``), or
    None to accept it."""
    given, _ = _given_token(websocket.scope)
    if not _token_ok(given, token):
        return f"{'wrong' if given else 'no'} token; open the URL that formtrack console printed"
    origin = websocket.headers.get("origin")
    if origin is None:
        return None
    origin = origin.lower().rstrip("/")
    if origin in allowed:
        return None
    # Bound to every interface the console has no single name: the page's own origin is then
    # the address it was loaded from, i.e. the Host it connects to (on our port).
    host = websocket.headers.get("host", "").lower()
    if wildcard and origin == f"http://{host}" and host.rpartition(":")[2] == str(port):
        return None
    return f"Origin {origin[:100]!r} is not this console's; refused"


class _Uvicorn(uvicorn.Server):
    """uvicorn without its signal handlers (the caller owns SIGINT/SIGTERM), telling ``ready``
    once the socket listens."""

    def __init__(self, config: uvicorn.Config, ready: Callable[[], None]) -> None:
        super().__init__(config)
        self._ready = ready

    def install_signal_handlers(self) -> None:  # uvicorn < 0.29
        return

    @contextlib.contextmanager
    def capture_signals(self) -> Generator[None, None, None]:
        yield

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        await super().startup(sockets=sockets)
        if self.started:
            self._ready()


def _listen(host: str, port: int) -> socket.socket:
    try:
        family, kind, proto, _, address = socket.getaddrinfo(
            host.strip("[]"), port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )[0]
        sock = socket.socket(family, kind, proto)
    except OSError as exc:
        raise ConsoleInputError(f"--host {host}: cannot listen there ({exc})") from None
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        sock.listen(64)
    except OSError as exc:
        sock.close()
        raise ConsoleInputError(
            f"--port {port}: cannot listen on {host}:{port} ({exc.strerror or exc})"
        ) from None
    return sock


class ConsoleServer:
    """The console served with uvicorn; :meth:`serve` blocks, :meth:`shutdown` (any thread)
    ends it early.

    Parameters
    ----------
    session : the run served
    host, port : where to listen (port 0: a free port, see :attr:`port` once listening)
    token : the token, or None for ``secrets.token_urlsafe(24)``
    clock, origins : as :func:`console_app`

    Raises
    ------
    ConsoleInputError
        A non-loopback ``host`` without a token, or a token that is not URL-safe.
    """

    def __init__(
        self,
        session: Session,
        host: str = DEFAULT_HOST,
        port: int = 0,
        token: str | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        origins: Iterable[str] = (),
    ) -> None:
        check_host(host, token is not None)
        if token is not None:
            check_token(token)
        self.session = session
        self.host = host
        self.port = port
        self.token = token if token is not None else secrets.token_urlsafe(24)
        self._clock = clock
        self._origins = tuple(origins)
        self._server: _Uvicorn | None = None
        self._hub: Hub | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._lock = threading.Lock()
        self._stop_requested = False

    @property
    def url(self) -> str:
        """``http://HOST:PORT/?token=TOKEN`` (the port is the bound one once listening)."""
        return console_url(self.host, self.port, self.token)

    def serve(self, ready: Callable[[str], None] | None = None) -> None:
        """Listen, call ``ready(url)``, serve until the run ended (every client was sent
        ``end``) or :meth:`shutdown`; then return. Runs uvicorn in the calling thread."""
        sock = _listen(self.host, self.port)
        self.port = int(sock.getsockname()[1])
        app = console_app(
            self.session,
            self.token,
            host=self.host,
            port=self.port,
            clock=self._clock,
            origins=self._origins,
        )
        config = uvicorn.Config(
            app,
            loop="asyncio",
            http="h11",
            ws="websockets-sansio",
            ws_max_size=WS_MAX_SIZE,
            ws_per_message_deflate=False,
            ws_ping_interval=PING_INTERVAL_S,
            ws_ping_timeout=PING_TIMEOUT_S,
            lifespan="on",
            log_config=None,
            access_log=False,
            timeout_graceful_shutdown=int(SHUTDOWN_GRACE_S),
        )

        def started() -> None:
            self._loop = asyncio.get_running_loop()
            LOG.info("console listening on http://%s:%d/", _url_host(self.host), self.port)
            if ready is not None:
                ready(self.url)
            with self._lock:
                if self._stop_requested:
                    self._exit()

        server = _Uvicorn(config, started)
        self._server = server
        self._hub = app.state.hub
        self._hub.on_end.append(self._exit)
        try:
            server.run(sockets=[sock])
        finally:
            sock.close()

    def _exit(self) -> None:
        if self._server is not None:
            self._server.should_exit = True

    def shutdown(self) -> None:
        """Close every client (1001) and make :meth:`serve` return (thread-safe)."""
        with self._lock:
            self._stop_requested = True
            loop, hub = self._loop, self._hub
        if loop is None or hub is None or loop.is_closed():
            return

        async def close() -> None:
            await hub.stop()
            self._exit()

        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            asyncio.run_coroutine_threadsafe(close(), loop)


def serve(
    session: Session,
    host: str = DEFAULT_HOST,
    port: int = 0,
    token: str | None = None,
    *,
    ready: Callable[[str], None] | None = None,
) -> None:
    """Serve the console of ``session`` in the calling thread until the run has ended.

    Parameters
    ----------
    session : the run served
    host, port : where to listen (port 0: a free port)
    token : the token, or None for a random one (``secrets.token_urlsafe(24)``)
    ready : called with ``http://HOST:PORT/?token=TOKEN`` once the socket listens

    Raises
    ------
    ConsoleInputError
        A non-loopback ``host`` without a token, a token that is not URL-safe, or an address
        that cannot be listened on.
    """
    ConsoleServer(session, host, port, token).serve(ready)
