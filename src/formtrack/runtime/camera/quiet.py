"""C libraries kept off stderr: OpenCV and libpng print warnings ("libpng error: Read Error",
"imread_: can't read header") to file descriptor 2, beside formtrack's one-line error.

:func:`captured_stderr` points fd 2 at a temporary file around such a call and hands back
what the library said, so the caller can put it in its own one-line error or drop it.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager, suppress

_LOCK = threading.Lock()  # fd 2 is one per process: one redirection at a time


class Captured:
    """What a library wrote to fd 2 inside :func:`captured_stderr` (set on exit)."""

    text: str = ""

    def line(self) -> str:
        """The first non-empty line of :attr:`text` (or ``""``), for an error message."""
        return next((s.strip() for s in self.text.splitlines() if s.strip()), "")


@contextmanager
def captured_stderr() -> Iterator[Captured]:
    """Redirect file descriptor 2 to a temporary file for the ``with`` block.

    Python's own ``sys.stderr`` is flushed first, so nothing already written is lost; the
    descriptor is restored on every path (also on an exception).
    """
    out = Captured()
    with _LOCK, tempfile.TemporaryFile() as sink:
        with suppress(AttributeError, OSError, ValueError):  # no, or a closed, sys.stderr
            sys.stderr.flush()
        saved = os.dup(2)
        try:
            os.dup2(sink.fileno(), 2)
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            out.text = sink.read(4096).decode("utf-8", "replace")
