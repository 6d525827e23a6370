"""What the live run asks of its process: stop signals, real-time priority, GC policy, CPUs.

* :class:`StopRequest` and :func:`stop_on_signals`: SIGINT (Ctrl-C) and SIGTERM ask the loop
  to stop (it stops every robot first). Installed before anything starts: a signal that
  arrives while the run is still starting (the emulated test bed coming up, the robots'
  ports opening) raises :class:`StartInterrupted` out of whatever was waiting, so the start-up
  code releases what it holds (shared memory, child processes, ports) on its way out; from
  the loop's first frame on, a signal only sets the request (:meth:`StopRequest.running`);
* :func:`real_time_priority`: the loop's thread under ``SCHED_FIFO``;
* :func:`garbage_collected_in_slack` and :func:`collect_in_slack`: the garbage collector runs
  between frames, never inside one;
* :func:`split_cpus` and :class:`PinnedThread`: the loop's thread kept off the CPU that the
  emulated test bed runs on.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from formtrack.errors import FormtrackError

#: The stop signals and the reason each gives.
SIGNAL_REASONS = {
    signal.SIGINT: "interrupted (SIGINT)",
    signal.SIGTERM: "terminated (SIGTERM)",
}


class StartInterrupted(KeyboardInterrupt):
    """A stop signal arrived before the loop's first frame (raised from the handler).

    A :class:`KeyboardInterrupt`, so every ``except BaseException`` clean-up on the way out
    (the test bed, the ports) runs, and nothing that catches :class:`Exception` swallows it.

    Parameters
    ----------
    reason : ``"interrupted (SIGINT)"`` or ``"terminated (SIGTERM)"``
    """

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class StopRequest:
    """The first reason given to stop the run (thread- and signal-safe).

    Parameters
    ----------
    starting : until :meth:`running` is called, a stop signal raises
        :class:`StartInterrupted` (see :func:`stop_on_signals`)
    """

    def __init__(self, *, starting: bool = False) -> None:
        self.reason: str | None = None
        self.starting = starting
        self._lock = threading.Lock()

    def requested(self) -> bool:
        """True once a reason was given."""
        return self.reason is not None

    def set(self, reason: str) -> None:
        """Ask the loop to stop; later reasons do not replace the first."""
        with self._lock:
            if self.reason is None:
                self.reason = reason

    def running(self) -> None:
        """The loop has taken over: from now on a signal only sets the request.

        Raises :class:`StartInterrupted` if a signal already arrived (before any robot moved).
        """
        self.starting = False
        if self.reason is not None and self.reason in SIGNAL_REASONS.values():
            raise StartInterrupted(self.reason)


@contextmanager
def stop_on_signals(stop: StopRequest) -> Iterator[StopRequest]:
    """While inside, SIGINT and SIGTERM ask the loop to stop (main thread only).

    While ``stop.starting``, the handler also raises :class:`StartInterrupted`.
    """
    old = {s: signal.getsignal(s) for s in SIGNAL_REASONS}

    def handler(signum: int, _frame: Any) -> None:
        reason = SIGNAL_REASONS[signal.Signals(signum)]
        stop.set(reason)
        if stop.starting:
            stop.starting = False  # once: the clean-up on the way out is not interrupted
            raise StartInterrupted(reason)

    for s in SIGNAL_REASONS:
        signal.signal(s, handler)
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextmanager
def real_time_priority(priority: int | None) -> Iterator[None]:
    """While inside, the calling thread runs under ``SCHED_FIFO`` at ``priority`` (None: as
    it is): other programs then wait while the loop works, instead of the loop waiting for
    them. The loop never spins (it blocks on the camera), so it cannot starve the machine.

    Raises
    ------
    FormtrackError
        When the system does not allow it (not Linux, or no permission).
    """
    if priority is None:
        yield
        return
    if not hasattr(os, "sched_setscheduler"):
        raise FormtrackError("real-time priority needs Linux (os.sched_setscheduler)")
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        raise FormtrackError(
            f"real-time priority {priority} not permitted: run as root, give python "
            "CAP_SYS_NICE, or allow it with an rtprio limit (ulimit -r)"
        ) from None
    except OSError as exc:
        raise FormtrackError(f"real-time priority {priority}: {exc.strerror}") from None
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, param)


@contextmanager
def garbage_collected_in_slack() -> Iterator[None]:
    """While inside, the garbage collector runs only when :func:`collect_in_slack` says so.

    CPython's collector runs whenever enough objects were allocated, in the middle of
    whatever is running: a full collection of this process (numpy, scipy, pydantic loaded)
    takes about 10 ms, ten times the loop's latency budget. So everything alive at the start
    is frozen (:func:`gc.freeze`: never scanned again), automatic collection is off, and the
    loop collects after the frame's commands went out. Restored on the way out.
    """
    enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if enabled:
            gc.enable()


def collect_in_slack() -> None:
    """Collect the generations CPython's thresholds say are due (the same schedule as the
    automatic collector), now rather than inside the next frame."""
    t0, t1, t2 = gc.get_threshold()
    c0, c1, c2 = gc.get_count()
    if c0 >= t0:
        gc.collect(2 if c1 >= t1 and c2 >= t2 else 1 if c1 >= t1 else 0)


def split_cpus() -> tuple[set[int], set[int]] | None:
    """CPUs for the loop and for the test bed: the last CPU this process may use for the test
    bed, the others for the loop; None with one CPU (or where affinity cannot be set)."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None
    return set(cpus[:-1]), {cpus[-1]}


def set_cpus(cpus: set[int]) -> bool:
    """Run the calling thread on ``cpus``; False where the system refuses (only a speed-up)."""
    if not hasattr(os, "sched_setaffinity"):
        return False
    try:
        os.sched_setaffinity(0, cpus)
    except OSError:
        return False
    return True


class PinnedThread:
    """Keep the calling thread on ``cpus`` until :meth:`restore` (which any thread may call).

    Parameters
    ----------
    cpus : the CPUs the thread may use
    """

    def __init__(self, cpus: set[int]) -> None:
        self._before = os.sched_getaffinity(0)
        self._thread = threading.get_native_id()
        self.pinned = set_cpus(cpus)

    def restore(self) -> None:
        """Give the thread its CPUs back (idempotent; the thread may be gone)."""
        if self.pinned:
            self.pinned = False
            with contextlib.suppress(OSError):
                os.sched_setaffinity(self._thread, self._before)
