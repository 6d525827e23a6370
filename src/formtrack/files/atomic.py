"""Atomic replacement of one file, and a one-line account of an ``OSError``."""

from __future__ import annotations

import functools
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from formtrack.errors import FormtrackError, OutputError


def os_error_line(path: Path | str, exc: OSError) -> str:
    """``path: reason`` on one line (``strerror`` when the OS gave one, never a traceback)."""
    if isinstance(exc, FormtrackError):  # already one line that names its path
        return str(exc)
    return f"{_one_line(str(path))}: {_reason(exc)}"


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


def check_writable(target: Path, *, what: str = "output", kind: str = "any") -> None:
    """Refuse, before any work, a ``target`` that formtrack could not create or replace.

    ``target`` is a file or folder to be written. Its nearest existing ancestor must be a
    folder that this process may write into (tried for real: ``access`` says yes to root on a
    read-only mount). ``kind`` says what ``target`` will be: ``"file"`` refuses an existing
    folder; ``"folder"`` refuses an existing file and checks the folder's parent (where a new
    folder is swapped in); ``"any"`` checks inside an existing folder.
    Raises :class:`~formtrack.errors.OutputError` naming the path and the reason.
    """
    target = Path(target)
    shown = _one_line(str(target))
    if kind == "file" and target.is_dir():
        raise OutputError(f"{what} {shown}: is a folder, not a file")
    if kind == "folder" and target.exists() and not target.is_dir():
        raise OutputError(f"{what} {shown}: exists and is not a folder")
    if kind == "any" and target.is_dir():
        folder = target
    else:
        folder = Path(os.path.abspath(target)).parent
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
        if not folder.is_dir():
            raise OutputError(f"{what} {shown}: {_one_line(str(folder))} is not a folder")
    try:  # the real test: create and remove a file
        fd, name = tempfile.mkstemp(prefix=".formtrack-probe-", dir=folder)
    except OSError as exc:
        raise OutputError(
            f"{what} {shown}: {_one_line(str(folder))} is not writable ({_reason(exc)})"
        ) from None
    os.close(fd)
    os.unlink(name)


def _reason(exc: OSError) -> str:
    return _one_line(exc.strerror or exc.__class__.__name__).lower()


@contextmanager
def atomic_output(target: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success rename it onto ``target``.

    On any exception (or a signal turned into one) the temporary file is removed and
    ``target`` is left as it was. ``OSError`` becomes :class:`~formtrack.errors.OutputError`
    naming ``target``. The new file gets the permissions a plain ``open`` would give it.
    """
    target = Path(target)
    try:
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    except OSError as exc:
        raise OutputError(os_error_line(target, exc)) from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except OSError as exc:
        raise OutputError(os_error_line(target, exc)) from None
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_text(target: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``target`` atomically (see :func:`atomic_output`)."""
    with atomic_output(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_bytes(target: Path, data: bytes) -> None:
    """Write ``data`` to ``target`` atomically (see :func:`atomic_output`)."""
    with atomic_output(target) as tmp:
        tmp.write_bytes(data)


@functools.cache
def _umask() -> int:
    # os.umask can only be read by setting it; do that once, not on every write of a live run.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
