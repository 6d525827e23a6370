"""The agents' middleware behind a small interface, and an in-process fake of it.

A :class:`Transport` publishes byte payloads on keys, subscribes callbacks to key expressions
(``*`` one chunk, ``**`` any number, as in Zenoh) and holds liveliness tokens whose appearance
and disappearance others can watch. :class:`ZenohTransport` (:mod:`formtrack.agents.zenoh_link`)
is the real one; :class:`LocalHub` connects any number of :class:`LocalTransport` in one process
for unit tests. The agents' code never knows which it talks through.
"""

from __future__ import annotations

import itertools
import re
import threading
from collections.abc import Callable
from typing import Protocol

#: ``callback(key, payload)`` for a published sample.
OnSample = Callable[[str, bytes], None]
#: ``callback(key, alive)`` when a liveliness token appears (True) or goes (False).
OnLiveliness = Callable[[str, bool], None]


class Handle(Protocol):
    """A subscription or a token: ``close()`` ends it."""

    def close(self) -> None:
        """Undeclare it."""
        ...


class Transport(Protocol):
    """Publish, subscribe, liveliness."""

    def publish(self, key: str, payload: bytes) -> None:
        """Send ``payload`` on ``key`` (no wildcards)."""
        ...

    def subscribe(self, key_expr: str, callback: OnSample) -> Handle:
        """Call ``callback`` (on the transport's thread) for every sample matching
        ``key_expr``."""
        ...

    def declare_token(self, key: str) -> Handle:
        """Hold a liveliness token on ``key`` until closed (or the process dies)."""
        ...

    def watch_liveliness(self, key_expr: str, callback: OnLiveliness) -> Handle:
        """Call ``callback`` for the tokens matching ``key_expr``: those alive now, then every
        change."""
        ...

    def close(self) -> None:
        """Close the session (its tokens go with it)."""
        ...


def key_matcher(key_expr: str) -> re.Pattern[str]:
    """A regular expression for a key expression: ``*`` one chunk, ``**`` any chunks."""
    parts = []
    for chunk in key_expr.split("/"):
        if chunk == "**":
            parts.append("(?:[^/]+(?:/[^/]+)*)?")
        elif chunk == "*":
            parts.append("[^/]+")
        else:
            parts.append(re.escape(chunk))
    pattern = "/".join(parts).replace("/(?:[^/]+(?:/[^/]+)*)?", "(?:/[^/]+)*")
    return re.compile(f"^{pattern}$")


class _Closer:
    def __init__(self, action: Callable[[], None]) -> None:
        self._action: Callable[[], None] | None = action

    def close(self) -> None:
        action, self._action = self._action, None
        if action is not None:
            action()


class LocalHub:
    """Where :class:`LocalTransport` sessions of one process meet (delivery is synchronous,
    in the publisher's thread, in publication order)."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._subs: dict[int, tuple[re.Pattern[str], OnSample]] = {}
        self._watchers: dict[int, tuple[re.Pattern[str], OnLiveliness]] = {}
        self._tokens: dict[str, int] = {}
        self._ids = itertools.count()

    def transport(self) -> LocalTransport:
        """A new session on this hub."""
        return LocalTransport(self)

    def publish(self, key: str, payload: bytes) -> None:
        """Deliver ``payload`` to every subscription matching ``key``."""
        with self._lock:
            targets = [cb for pat, cb in self._subs.values() if pat.match(key)]
        for cb in targets:
            cb(key, payload)

    def subscribe(self, key_expr: str, callback: OnSample) -> Handle:
        """Subscribe ``callback`` to ``key_expr``."""
        ident = next(self._ids)
        with self._lock:
            self._subs[ident] = (key_matcher(key_expr), callback)
        return _Closer(lambda: self._forget(ident))

    def declare_token(self, key: str) -> Handle:
        """Hold a token on ``key``: watchers see it appear now and go when it is closed."""
        with self._lock:
            self._tokens[key] = self._tokens.get(key, 0) + 1
        self._tell(key, True)

        def drop() -> None:
            with self._lock:
                self._tokens[key] -= 1
                gone = self._tokens[key] == 0
                if gone:
                    del self._tokens[key]
            if gone:
                self._tell(key, False)

        return _Closer(drop)

    def watch_liveliness(self, key_expr: str, callback: OnLiveliness) -> Handle:
        """Watch tokens matching ``key_expr`` (those alive now first)."""
        pat = key_matcher(key_expr)
        ident = next(self._ids)
        with self._lock:
            self._watchers[ident] = (pat, callback)
            alive = [k for k in self._tokens if pat.match(k)]
        for k in alive:
            callback(k, True)
        return _Closer(lambda: self._forget(ident))

    def _tell(self, key: str, alive: bool) -> None:
        with self._lock:
            watchers = [cb for pat, cb in self._watchers.values() if pat.match(key)]
        for cb in watchers:
            cb(key, alive)

    def _forget(self, ident: int) -> None:
        with self._lock:
            self._subs.pop(ident, None)
            self._watchers.pop(ident, None)


class LocalTransport:
    """One session on a :class:`LocalHub`; closing it drops its tokens and subscriptions."""

    def __init__(self, hub: LocalHub) -> None:
        self.hub = hub
        self._handles: list[Handle] = []

    def publish(self, key: str, payload: bytes) -> None:
        """Deliver ``payload`` to every matching subscription of the hub."""
        self.hub.publish(key, bytes(payload))

    def subscribe(self, key_expr: str, callback: OnSample) -> Handle:
        """Subscribe ``callback`` to ``key_expr``."""
        return self._keep(self.hub.subscribe(key_expr, callback))

    def declare_token(self, key: str) -> Handle:
        """Hold a token on ``key``."""
        return self._keep(self.hub.declare_token(key))

    def watch_liveliness(self, key_expr: str, callback: OnLiveliness) -> Handle:
        """Watch tokens matching ``key_expr`` (those alive now first)."""
        return self._keep(self.hub.watch_liveliness(key_expr, callback))

    def close(self) -> None:
        """Drop every token and subscription of this session."""
        handles, self._handles = self._handles, []
        for h in reversed(handles):
            h.close()

    def _keep(self, handle: Handle) -> Handle:
        self._handles.append(handle)
        return handle
