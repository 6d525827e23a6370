"""Where the chunks run: in this process, in a local process pool, or on a Dask cluster.

A scheduler takes an iterator of ``(index, variants)`` jobs and yields ``(index, rows)`` as
jobs finish, keeping only a few jobs in flight (so the variants are built chunk by chunk, not
all at once). Pool workers ignore SIGINT from the moment they start: a Ctrl-C to the process
group reaches the driver only, which stops the workers and reports one line. A Dask scheduler
is checked (address, connection) before the sweep creates anything.
"""

from __future__ import annotations

import math
import os
import re
import signal
import threading
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from multiprocessing import get_context
from typing import Any

from formtrack.errors import FormtrackError
from formtrack.scenario import parse_scenario

#: The metrics columns of ``results.csv``, after the parameter columns.
RESULT_COLUMNS = (
    "e_tilde",
    "delta_tilde",
    "final_error_norm",
    "steady_state_amplitude_max",
    "min_inter_robot_distance",
)
#: Seconds to wait for a Dask scheduler to answer.
CONNECT_TIMEOUT_S = 10.0

Job = tuple[int, list[dict[str, Any]]]
Rows = list[list[float]]

_ADDRESS = re.compile(
    r"^(?:(tcp|tls|ws|wss|ucx|inproc)://)?[A-Za-z0-9_.\-\[\]]+(?::[0-9]+)?(/\S*)?$"
)


class SweepAborted(FormtrackError):
    """The chunks could not all be run (a worker died, a cluster task failed); the chunks
    finished before are on disk, so running the same sweep again resumes it."""


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) stopped the sweep; the message says how many variants are kept."""


def run_chunk(scenarios: Sequence[Mapping[str, Any]], threads: int | None = None) -> Rows:
    """Metrics rows (:data:`RESULT_COLUMNS`) of the scenarios of one chunk, in order.

    Scenarios the compiled engine can run are batched by structure
    (:func:`formtrack.sim.compiled.engine.batch_key`); the rest go through the reference engines.
    A plain function of plain data, so it runs in another process or on a Dask worker.
    """
    from formtrack.sim import choose_engine
    from formtrack.sim.compiled.engine import batch_key, simulate_scenarios
    from formtrack.workflows.runs import batch_metrics, scenario_metrics

    parsed = [parse_scenario(dict(d)) for d in scenarios]
    rows: list[list[float] | None] = [None] * len(parsed)
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, s in enumerate(parsed):
        if choose_engine(s, batch=len(parsed)) == "compiled":
            groups.setdefault(batch_key(s), []).append(i)
        else:
            metrics, _ = scenario_metrics(s)
            rows[i] = _row(metrics.to_dict())
    for members in groups.values():
        result = simulate_scenarios([parsed[i] for i in members], threads=threads)
        for b, i in enumerate(members):
            rows[i] = _row(batch_metrics(result, b).to_dict())
    return [r for r in rows if r is not None]


def _row(m: Mapping[str, Any]) -> list[float]:
    amp = m["steady_state_amplitude"]
    amp_max = m.get("steady_state_amplitude_max", max(amp) if amp else math.nan)
    values = [m["e_tilde"], m["delta_tilde"], m["final_error_norm"], amp_max]
    values.append(m["min_inter_robot_distance"])
    return [math.nan if v is None else float(v) for v in values]


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while pool processes are spawned: they inherit SIG_IGN through exec, so
    a Ctrl-C never interrupts a worker, not even while it starts up."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    # The executor has no public way to end running tasks; its process table is stable in
    # CPython 3.9-3.13 (typeshed types it). Take it before shutdown() drops it, terminate the
    # workers so that a Ctrl-C stops at once, then let the executor reap them.
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(5.0)
    pool.shutdown(wait=True, cancel_futures=True)


class LocalScheduler:
    """Chunks in this process (``workers == 1``) or in a pool of spawned processes."""

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def run(self, jobs: Iterator[Job]) -> Iterator[tuple[int, Rows]]:
        """Run ``jobs``; yield ``(index, rows)`` as they finish."""
        if self.workers <= 1:
            for index, data in jobs:
                yield index, run_chunk(data)
            return
        threads = max(1, (os.cpu_count() or 1) // self.workers)
        # spawn, not fork: forking a process whose numba threads are running can deadlock.
        pool = ProcessPoolExecutor(
            max_workers=self.workers, mp_context=get_context("spawn"), initializer=_ignore_sigint
        )
        pending: dict[Future[Rows], int] = {}

        def submit(count: int) -> None:
            for _ in range(count):
                job = next(jobs, None)
                if job is None:
                    return
                with _sigint_ignored():
                    pending[pool.submit(run_chunk, job[1], threads)] = job[0]

        try:
            submit(2 * self.workers)
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    index = pending.pop(fut)
                    try:
                        rows = fut.result()
                    except BrokenProcessPool:
                        raise SweepAborted(
                            "a worker process died (killed, or out of memory)"
                        ) from None
                    yield index, rows
                submit(len(done))
        except BaseException:  # Ctrl-C, a dead worker, or the caller stopped early
            _stop_pool(pool)
            raise
        pool.shutdown(wait=True)

    def close(self) -> None:
        """Nothing held between runs."""


def check_address(address: str) -> None:
    """Refuse a ``--scheduler`` that is not a Dask address (``tcp://host:port``)."""
    if not _ADDRESS.match(address) or address.endswith("://"):
        shown = address.encode("unicode_escape").decode("ascii")
        raise FormtrackError(
            f"--scheduler must be a Dask scheduler address like tcp://host:8786, got {shown!r}"
        )


class DaskScheduler:
    """Chunks on a Dask cluster; connects (or fails in one line) when made."""

    def __init__(self, address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
        check_address(address)
        try:
            from dask.distributed import Client
        except ImportError:
            raise FormtrackError(
                "--scheduler needs dask.distributed: pip install 'formtrack[sweep]'"
            ) from None
        self.address = address
        try:
            self.client = Client(address, timeout=timeout)  # type: ignore[no-untyped-call]
        except (OSError, TimeoutError, ValueError) as exc:
            reason = (str(exc).splitlines() or [type(exc).__name__])[0]
            raise FormtrackError(f"--scheduler {address}: cannot connect ({reason})") from None

    def run(self, jobs: Iterator[Job]) -> Iterator[tuple[int, Rows]]:
        """Run ``jobs`` (a few per worker in flight); yield ``(index, rows)`` as they finish."""
        from dask.distributed import as_completed as dask_completed

        window = 2 * max(1, sum(self.client.nthreads().values()))  # type: ignore[no-untyped-call]
        pending: dict[Any, int] = {}
        queue = dask_completed()  # type: ignore[no-untyped-call]

        def submit(count: int) -> None:
            for _ in range(count):
                job = next(jobs, None)
                if job is None:
                    return
                fut = self.client.submit(run_chunk, job[1], pure=False)
                pending[fut] = job[0]
                queue.add(fut)  # type: ignore[no-untyped-call]

        try:
            submit(window)
            for fut in queue:
                try:
                    rows = fut.result()
                except FormtrackError:
                    raise
                except Exception as exc:  # a lost worker or a failed task, as the cluster saw it
                    raise SweepAborted(
                        f"--scheduler {self.address}: a chunk failed ({type(exc).__name__}: {exc})"
                    ) from None
                yield pending.pop(fut), rows
                submit(1)
        finally:
            for fut in pending:
                fut.cancel()

    def close(self) -> None:
        """Disconnect from the cluster."""
        self.client.close()  # type: ignore[no-untyped-call]


Scheduler = LocalScheduler | DaskScheduler


def open_scheduler(
    workers: int, address: str | None, timeout: float = CONNECT_TIMEOUT_S
) -> Scheduler:
    """A :class:`DaskScheduler` on ``address``, else a :class:`LocalScheduler`."""
    return DaskScheduler(address, timeout) if address else LocalScheduler(workers)
