"""Termination signals as an exception, so ``finally`` blocks remove what a run staged.

Python turns SIGINT into ``KeyboardInterrupt`` but lets SIGTERM and SIGHUP kill the process
outright, leaving staging folders and temporary files behind. While
:func:`signals_as_exceptions` is active they raise :class:`Terminated` instead (a
``BaseException``, like ``KeyboardInterrupt``, so ``except Exception`` does not swallow it);
the CLI's error handler prints one line and exits with 128 + the signal number.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

#: The signals :func:`signals_as_exceptions` catches (SIGINT is KeyboardInterrupt already).
CAUGHT = (signal.SIGTERM, signal.SIGHUP)


class Terminated(BaseException):
    """The process got SIGTERM or SIGHUP while it had something to clean up."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"terminated by {signal.Signals(signum).name}")
        self.signum = signum


_pending: list[int] = []


def _raise(signum: int, frame: FrameType | None) -> None:
    raise Terminated(signum)


def _raise_pending(signum: int, frame: FrameType | None) -> None:
    if _pending:
        raise Terminated(_pending.pop())


def _redeliver(info: sys.UnraisableHookArgs) -> None:
    """A signal that landed inside a finalizer (``__del__``, a weakref callback) raised there,
    where Python prints and drops exceptions: raise it again 1 ms later, in normal code."""
    if isinstance(info.exc_value, Terminated):
        _pending[:] = [info.exc_value.signum]
        signal.setitimer(signal.ITIMER_REAL, 0.001)
        return
    sys.__unraisablehook__(info)


@contextmanager
def signals_as_exceptions() -> Iterator[None]:
    """Within the block, SIGTERM and SIGHUP raise :class:`Terminated` (main thread only).

    The previous handlers come back on exit. A signal that was ignored (``SIG_IGN``, e.g.
    SIGHUP under ``nohup``) stays ignored. A signal handled inside a finalizer, where Python
    would print and drop the exception, is raised again a millisecond later (``SIGALRM``).
    Outside the main thread (where Python cannot install handlers) this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for sig in CAUGHT:
        old = signal.getsignal(sig)
        if old is signal.SIG_IGN:
            continue
        previous[sig] = old
        signal.signal(sig, _raise)
    previous[signal.SIGALRM] = signal.signal(signal.SIGALRM, _raise_pending)
    hook, sys.unraisablehook = sys.unraisablehook, _redeliver
    try:
        yield
    finally:
        sys.unraisablehook = hook
        signal.setitimer(signal.ITIMER_REAL, 0)
        _pending.clear()
        for sig, old in previous.items():
            signal.signal(sig, old)


@contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP back during the block (a few renames that must not be
    cut in half); a signal that arrives meanwhile is delivered when the block ends."""
    held = {signal.SIGINT, *CAUGHT}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
