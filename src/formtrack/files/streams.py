"""stderr stays one line: newline escaping, and native libraries' messages held back.

libpng, libjpeg and OpenCV write warnings straight to file descriptor 2 ("libpng warning:
iCCP: known incorrect sRGB profile", "[ WARN:0] ... imread_('x'): can't open/read file"),
below Python's ``sys.stderr``, so neither ``warnings`` nor ``contextlib.redirect_stderr``
sees them. :func:`quiet_native_stderr` points fd 2 at a temporary file for a block and hands
the text back to the caller, who decides (formtrack's commands drop it: their own error says
what went wrong).
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass

#: Most bytes of held-back native stderr kept for the caller.
MAX_CAPTURED_BYTES = 64 * 1024


def one_line(text: str) -> str:
    r"""``text`` with CR and LF escaped (``\r``, ``\n``): one line whatever a path holds."""
    return text.replace("\r", "\\r").replace("\n", "\\n")


@dataclass
class NativeStderr:
    """What native code wrote to fd 2 during :func:`quiet_native_stderr` (filled on exit)."""

    text: str = ""

    def last_line(self) -> str:
        """The last non-empty line, or ``""`` (to re-emit one line, if a caller wants to)."""
        lines = [line.strip() for line in self.text.splitlines() if line.strip()]
        return lines[-1] if lines else ""


@contextmanager
def quiet_native_stderr() -> Iterator[NativeStderr]:
    """Send file descriptor 2 to a temporary file during the block; yield what it caught.

    Wrap calls into native libraries that print to stderr (``cv2.imread``, ``cv2.VideoCapture``).
    Python's own ``sys.stderr`` writes fd 2 too, so they are held back as well; fd 2 is
    process-wide, so keep the block short and free of progress bars. If fd 2 is closed the
    block runs unchanged.

    Examples
    --------
    >>> with quiet_native_stderr() as noise:
    ...     image = cv2.imread(path)  # doctest: +SKIP
    """
    caught = NativeStderr()
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield caught
        return
    try:
        with tempfile.TemporaryFile() as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                yield caught
            finally:
                with suppress(OSError, ValueError):
                    sys.stderr.flush()
                os.dup2(saved, 2)
                tmp.seek(0)
                caught.text = tmp.read(MAX_CAPTURED_BYTES).decode("utf-8", "replace")
    finally:
        os.close(saved)
