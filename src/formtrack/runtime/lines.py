"""Crash-safe line files: text appended line by line and flushed at least every interval.

A run that is killed loses at most the lines of the last interval (the operating system keeps
what was flushed even when the process dies). Thread-safe, so the loop, the watchdog and the
emulated robots can share one file.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import TextIO


class LineWriter:
    """Append lines to ``path``; flush when ``interval`` seconds passed since the last flush.

    Parameters
    ----------
    path : the file (created or truncated)
    header : first line, e.g. CSV column names (None for none)
    interval : longest time unflushed lines may wait (s); 0 flushes every line
    """

    def __init__(self, path: Path, header: str | None = None, interval: float = 0.2) -> None:
        self.path = path
        self._fh: TextIO | None = open(path, "w", encoding="utf-8", newline="\n")  # noqa: SIM115
        self._interval = float(interval)
        self._last = time.monotonic()
        self._lock = threading.Lock()
        if header is not None:
            self._fh.write(header + "\n")
            self._fh.flush()

    def write(self, line: str) -> None:
        """Append one line (without its newline); flush if the interval has passed."""
        with self._lock:
            if self._fh is None:
                return
            self._fh.write(line + "\n")
            self._flush_if_due()

    def flush_if_due(self) -> None:
        """Flush if the interval has passed (call now and then when nothing is written)."""
        with self._lock:
            if self._fh is not None:
                self._flush_if_due()

    def flush(self) -> None:
        """Flush now."""
        with self._lock:
            if self._fh is not None:
                self._fh.flush()
                self._last = time.monotonic()

    def close(self) -> None:
        """Flush and close (idempotent)."""
        with self._lock:
            if self._fh is not None:
                self._fh.flush()
                self._fh.close()
                self._fh = None

    def _flush_if_due(self) -> None:
        now = time.monotonic()
        if now - self._last >= self._interval and self._fh is not None:
            self._fh.flush()
            self._last = now
