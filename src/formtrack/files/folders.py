"""Run folders that hold exactly one run: a claim per folder, staged writes, whole-folder swaps.

:func:`claim_folder` is the one way formtrack takes an output folder (``run``, ``run
--metrics-only``, ``reproduce``, live and track logs):

1. It checks the folder can be written, before any work.
2. It takes an exclusive lock, ``fcntl.flock`` on a lock file beside the folder
   (``.NAME.lock``, holding the pid), for the whole command. A second writer is refused in one
   line naming the holder's pid, instead of both writing into one mixed folder.
3. A folder that exists and is not empty is refused unless ``force``; with ``force`` the WHOLE
   folder is replaced, never some of its files.
4. With ``staging`` (the default) the caller writes into a hidden sibling,
   ``.NAME.staging-XXXX``; on success the old folder is renamed away, the new one renamed in,
   and the old one deleted, so readers see the old run or the new one, never a mix. On an
   exception, or SIGTERM/SIGHUP/SIGINT (turned into exceptions meanwhile), the staging folder
   is removed. Leftovers of a process killed with SIGKILL are removed by the next claim.
   Without ``staging`` (a live log, written as it happens) the folder itself is created.

Folders get the permissions the umask gives (``tempfile.mkdtemp`` would make them 0700).
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import fcntl
import os
import re
import secrets
import shutil
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

from formtrack.errors import OutputError
from formtrack.files.atomic import check_writable, os_error_line
from formtrack.files.signals import signals_as_exceptions, signals_deferred

_STAGING = "staging"
_OLD = "old"


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


def lock_path(folder: Path) -> Path:
    """The lock file of ``folder``: ``.NAME.lock`` beside it."""
    folder = Path(os.path.abspath(folder))
    return folder.parent / f".{folder.name}.lock"


def folder_in_use(folder: Path) -> int | None:
    """The pid of the process holding ``folder``, or None if no process holds it."""
    try:
        fd = os.open(lock_path(folder), os.O_RDWR)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return _holder(fd)
    finally:
        os.close(fd)
    return None


def _holder(fd: int) -> int:
    try:
        return int(os.pread(fd, 32, 0).decode("ascii", "replace").strip() or 0)
    except (OSError, ValueError):
        return 0


def _lock(folder: Path, shown: str, what: str) -> int:
    """An fd holding the exclusive lock of ``folder`` (refuse if another process holds it)."""
    path = lock_path(folder)
    for _ in range(10):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)
        except OSError as exc:
            raise OutputError(f"{what} {os_error_line(shown, exc)}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            pid = _holder(fd)
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise OutputError(f"{what} {os_error_line(shown, exc)}") from None
            who = f"pid {pid}" if pid else "another process"
            raise OutputError(
                f"{what} {shown}: in use by another formtrack run ({who}); wait for it to "
                "finish or choose another folder"
            ) from None
        # The previous holder may have unlinked the file between our open and our lock:
        # then we hold a lock nobody else can see, so take the file that is there now.
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            except OSError as exc:  # a full disk: the pid is only for messages, but say so
                _unlock(folder, fd)
                raise OutputError(f"{what} {os_error_line(shown, exc)}") from None
            return fd
        os.close(fd)
    raise OutputError(f"{what} {shown}: could not be locked (its lock file keeps changing)")


def _unlock(folder: Path, fd: int) -> None:
    with contextlib.suppress(OSError):  # unlink while holding the lock (see _lock)
        lock_path(folder).unlink(missing_ok=True)
    os.close(fd)


def _remove_leftovers(folder: Path) -> None:
    """Staging and old folders of a killed earlier claim (we hold the lock: nobody owns them)."""
    prefix = f".{folder.name}."
    try:
        siblings = list(folder.parent.iterdir())
    except OSError:
        return
    ours = re.compile(rf"{re.escape(prefix)}(?:{_STAGING}|{_OLD})-[0-9a-f]{{8}}")
    for p in siblings:
        if ours.fullmatch(p.name) and p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)


def _sibling(folder: Path, kind: str) -> Path:
    return folder.parent / f".{folder.name}.{kind}-{secrets.token_hex(4)}"


def _check_existing(folder: Path, shown: str, what: str, force: bool, refusal: str) -> None:
    if folder.is_symlink():  # replacing it would replace the link, not the folder it names
        raise OutputError(f"{what} {shown}: is a symbolic link; give the folder it points to")
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{what} {shown}: exists and is not a folder")
    if not folder.is_dir():
        return
    cwd = Path.cwd()
    if cwd == folder or folder in cwd.parents:
        raise OutputError(f"{what} {shown}: holds the current folder; it cannot be replaced")
    if os.path.ismount(folder):
        raise OutputError(f"{what} {shown}: is a mount point and cannot be replaced")
    try:
        empty = not any(folder.iterdir())
    except OSError as exc:
        raise OutputError(f"{what} {os_error_line(shown, exc)}") from None
    if not empty and not force:
        raise OutputError(f"{what} {shown}: {refusal}")
    # The old folder is removed at the swap: it must be writable (not immutable, say).
    check_writable(folder, what=what, kind="any")


def _user_path(filename: object, stage: Path, shown: str) -> str:
    """The path a user knows for a file in the staging folder (``--out`` plus its name)."""
    name = os.fsdecode(filename) if isinstance(filename, str | bytes) else ""
    if name and os.path.abspath(name).startswith(str(stage)):
        rest = os.path.relpath(os.path.abspath(name), stage)
        return shown if rest == "." else os.path.join(shown, rest)
    return name or shown


def _swap_in(staging: Path, folder: Path, shown: str, what: str) -> None:
    """Put ``staging`` where ``folder`` is: rename the old one away, the new one in, delete old."""
    old: Path | None = None
    with signals_deferred():
        try:
            if folder.is_dir():
                if any(folder.iterdir()):
                    old = _sibling(folder, _OLD)
                    folder.rename(old)
                else:
                    folder.rmdir()
            try:
                staging.rename(folder)
            except OSError:
                if old is not None:
                    old.rename(folder)
                raise
        except OSError as exc:
            raise OutputError(f"{what} {os_error_line(shown, exc)}") from None
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextmanager
def claim_folder(
    folder: Path,
    force: bool = False,
    *,
    what: str = "--out",
    staging: bool = True,
    refusal: str = "folder exists and is not empty; pass --force to replace the whole folder",
) -> Iterator[Path]:
    """Hold ``folder`` for the block and yield the folder to write into (see the module).

    Parameters
    ----------
    folder : the output folder
    force : replace a non-empty ``folder`` (the whole folder)
    what : how messages name the folder (the option a user gave it with)
    staging : write into a hidden sibling swapped in on success (False: write in place)
    refusal : the message (after ``what folder:``) refusing a non-empty folder without ``force``

    Raises
    ------
    OutputError
        One line naming the folder: not writable, in use (with the holder's pid), exists and
        is not a folder, not empty without ``force``; or any OS error of the swap.
    """
    shown = _one_line(str(folder))
    folder = Path(os.path.abspath(folder))
    if folder.name in ("", ".", ".."):
        raise OutputError(f"{what} {shown}: cannot be a run folder")
    check_writable(folder, what=what, kind="folder")
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{what} {os_error_line(folder.parent, exc)}") from None
    fd = _lock(folder, shown, what)
    try:
        _check_existing(folder, shown, what, force, refusal)
        _remove_leftovers(folder)
        if not staging:
            created = not folder.exists()
            try:
                folder.mkdir(exist_ok=True)
            except OSError as exc:
                raise OutputError(f"{what} {os_error_line(shown, exc)}") from None
            try:
                yield folder
            finally:
                if created:  # a command that failed before writing leaves nothing behind
                    with contextlib.suppress(OSError):
                        folder.rmdir()  # only if still empty
            return
        stage = _sibling(folder, _STAGING)
        try:
            with signals_as_exceptions():
                stage.mkdir()  # mode 0o777 less the umask
                try:
                    yield stage
                    _swap_in(stage, folder, shown, what)
                finally:
                    shutil.rmtree(stage, ignore_errors=True)
        except OutputError as exc:  # name the folder the user gave, not the staging one
            raise OutputError(str(exc).replace(str(stage), shown)) from None
        except OSError as exc:
            where = _user_path(exc.filename, stage, shown)
            raise OutputError(os_error_line(where, exc)) from None
    finally:
        _unlock(folder, fd)


_held = ExitStack()
atexit.register(_held.close)


def release_held_folders() -> None:
    """End the claims of :func:`hold_folder` (the CLI does at the end of every command)."""
    _held.close()


def hold_folder(
    folder: Path,
    *,
    what: str = "--out",
    refusal: str = "exists and is not an empty folder; it is never overwritten",
) -> Path:
    """Claim the empty or new ``folder`` in place until :func:`release_held_folders` or the
    end of the process (a live log, written by several parts of the runtime as it happens).
    A folder this created and nobody wrote into is removed on release.

    Raises
    ------
    OutputError
        As :func:`claim_folder`; a non-empty folder is always refused.
    """
    return _held.enter_context(
        claim_folder(folder, False, what=what, staging=False, refusal=refusal)
    )
