"""Reading a file a user named: regular files only, bounded in size, one-line errors.

A scenario, calibration file or sweep manifest is whatever path a user typed: a FIFO would
block ``open`` forever, ``/dev/zero`` would fill memory, a 2 GB log would be parsed for
minutes. :func:`read_user_text` opens without blocking, refuses anything but a regular file,
and reads at most ``max_bytes`` (files in ``/proc`` report size 0, so the limit is enforced on
what is read, not on what ``stat`` says).
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from formtrack.errors import FormtrackError, ScenarioError

#: Largest user file formtrack reads (a scenario of 10^5 explicit robots is about 4 MiB).
MAX_USER_FILE_BYTES = 16 * 1024 * 1024

_KINDS = {
    stat.S_IFDIR: "a directory",
    stat.S_IFIFO: "a FIFO (named pipe)",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFSOCK: "a socket",
}


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


def read_user_bytes(
    path: Path | str,
    what: str = "file",
    max_bytes: int = MAX_USER_FILE_BYTES,
    *,
    error: type[FormtrackError] = ScenarioError,
) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` of them.

    Parameters
    ----------
    path : the file a user named
    what : what the file is, for messages (``"calibration file"``; empty: the path alone)
    max_bytes : refuse a longer file
    error : the exception to raise (a :class:`~formtrack.errors.FormtrackError` subclass)

    Raises
    ------
    error
        One line naming the path and the reason: missing, not a regular file, too large,
        unreadable.
    """
    label = f"{what} {_one_line(str(path))}" if what else _one_line(str(path))
    try:
        # O_NONBLOCK: opening a FIFO with no writer would otherwise wait forever.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        if exc.errno == errno.ENOENT:
            raise error(f"{label}: no such file") from None
        if exc.errno == errno.ENXIO:  # a socket, or a FIFO on some systems
            raise error(f"{label}: is not a regular file") from None
        raise error(f"{label}: cannot be read ({_reason(exc)})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = _KINDS.get(stat.S_IFMT(mode), "not a regular file")
            raise error(f"{label}: is {kind}, not a regular file")
        os.set_blocking(fd, True)
        chunks: list[bytes] = []
        size = 0
        while size <= max_bytes:
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > max_bytes:
            raise error(f"{label}: is larger than {_size(max_bytes)}, the most formtrack reads")
        return b"".join(chunks)
    except OSError as exc:
        raise error(f"{label}: cannot be read ({_reason(exc)})") from None
    finally:
        os.close(fd)


def read_user_text(
    path: Path | str,
    what: str = "file",
    max_bytes: int = MAX_USER_FILE_BYTES,
    *,
    error: type[FormtrackError] = ScenarioError,
) -> str:
    """The UTF-8 text of the regular file ``path`` (see :func:`read_user_bytes`).

    Raises
    ------
    error
        As :func:`read_user_bytes`, and ``<what> <path>: is not UTF-8 text``.
    """
    data = read_user_bytes(path, what, max_bytes, error=error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        label = f"{what} {_one_line(str(path))}" if what else _one_line(str(path))
        raise error(f"{label}: is not UTF-8 text") from None


def _size(n: int) -> str:
    return f"{n / 2**20:g} MiB" if n >= 2**20 else f"{n} bytes"


def _reason(exc: OSError) -> str:
    return _one_line(exc.strerror or exc.__class__.__name__).lower()
