"""Slow, self-contained work that tests need, started in the background at the start of a run.

Two parts of the suite cost about a minute of one core each and need nothing from the tests:
compiling the compiled engine's kernels (numba, cold) and ``formtrack reproduce`` (the paper's
figures, Table 1 and the report). ``conftest.py`` runs them as :class:`Job` processes, one
after the other, on the machine's other core while the first modules run; a test that needs a
job waits for it (:meth:`Background.wait_for`):

* ``kernels``: this script's :func:`warm_kernels` runs each kernel's specialisation once, on a
  few steps (the runs of ``formtrack warmup``), into numba's on-disk cache (the same folder as the tests': this process imports
  the same formtrack and makes the cache ready the same way); the tests of :data:`KERNEL_USERS`
  then load the kernels from the cache. numba writes its cache files atomically; if the job
  fails, the tests compile the kernels themselves, as before, and the summary says so.
* ``reproduce``: ``formtrack reproduce --out FOLDER --quiet`` as a user runs it; the module
  fixture of ``test_reproduce.py`` checks that folder (and fails with the command's output if
  it failed).

A job whose first user would be the run's first test is not started (nothing would run beside
it: the tests do the work themselves, as before). A job runs at the lowest priority (nice 19)
with one BLAS thread, so it takes only CPU time the tests leave idle (a test's multi-threaded
BLAS call is not held up by it); a test that waits for a job gives it its priority back (when
the system allows; else the job still has the core the waiting test left idle).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path


def warm_kernels() -> None:
    """Run every kernel of the compiled engine once (a few steps each): ``formtrack warmup``'s
    list, :func:`formtrack.sim.compiled.warmup.warmup_steps`."""
    from formtrack.sim.compiled.warmup import warm_kernels as warm

    print(warm(print), flush=True)


#: Test modules that run the compiled kernels -> the part of a test name that does ("": all).
KERNEL_USERS = {
    "test_bad_input_numbers.py": "compiled",
    "test_compiled_engine.py": "",
    "test_fleet_scenarios.py": "",
    "test_per_robot_metrics.py": "",
}
REPRODUCE_USERS = {"test_reproduce.py": ""}


def _users(table: dict[str, str]) -> Callable[[Path, str], bool]:
    def uses(path: Path, name: str) -> bool:
        part = table.get(path.name)
        return part is not None and part in name

    return uses


class Job:
    """One background process; ``uses(path, name)`` tells the tests that need it."""

    def __init__(self, name: str, argv: list[str], modules: dict[str, str]) -> None:
        self.name, self.argv, self.modules = name, argv, modules
        self.uses = _users(modules)
        self.proc: subprocess.Popen[bytes] | None = None
        self._log = tempfile.TemporaryFile()  # noqa: SIM115 (open while the job runs)

    def start(self) -> None:
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(p for p in sys.path if p),
            "OPENBLAS_NUM_THREADS": "1",
        }
        self.proc = subprocess.Popen(
            self.argv, env=env, stdin=subprocess.DEVNULL, stdout=self._log,
            stderr=subprocess.STDOUT,
        )  # fmt: skip
        self._priority(19)

    def _priority(self, nice: int) -> None:
        """Set the job's niceness (its threads are made later, and inherit it)."""
        assert self.proc is not None
        with contextlib.suppress(OSError):  # gone already, or not ours to raise
            os.setpriority(os.PRIO_PROCESS, self.proc.pid, nice)

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait(self) -> int:
        """Block until the job ends (900 s at most: a safety net, it then fails); its status."""
        if self.proc is None:
            self.start()
        assert self.proc is not None
        if self.proc.poll() is None:
            self._priority(0)  # a test is waiting: the job is the work now
        try:
            return self.proc.wait(timeout=900)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()

    def output(self) -> str:
        self._log.seek(0)
        return self._log.read().decode(errors="replace")

    def stop(self) -> str | None:
        """Kill the job if it still runs; a line for the run's summary if it failed."""
        with self._log:
            if self.proc is None:
                return None
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
                return None
            if self.proc.returncode == 0:
                return None
            tail = " ".join(self.output().strip().splitlines()[-1:])
        return f"background job {self.name} failed (exit {self.proc.returncode}): {tail}"


class Background:
    """The run's jobs, run one after the other (the machine has two cores)."""

    def __init__(self, numba: bool) -> None:
        self.folder = Path(tempfile.mkdtemp(prefix="formtrack-tests-"))
        self.reproduction = self.folder / "reproduce"
        self.jobs: list[Job] = []
        if numba:
            self.jobs.append(Job("kernels", [sys.executable, __file__], KERNEL_USERS))
        self.jobs.append(
            Job(
                "reproduce",
                [sys.executable, "-m", "formtrack", "reproduce", "--out", str(self.reproduction),
                 "--quiet"],
                REPRODUCE_USERS,
            )
        )  # fmt: skip
        self.waited = 0.0

    def might_run(self, path: Path) -> bool:
        """True if the tests in ``path`` (a folder or a module) may need a job."""
        names = {name for job in self.jobs for name in job.modules}
        if path.is_dir():
            return any((path / name).is_file() for name in names)
        return path.name in names

    def select(self, items: list[tuple[Path, str]]) -> None:
        """Keep the jobs whose users run, and not first; start the first of them."""
        kept = []
        for job in self.jobs:
            first = next((i for i, (p, n) in enumerate(items) if job.uses(p, n)), None)
            if first:  # None: no user; 0: the run starts with one
                kept.append(job)
            else:
                job.stop()
        self.jobs = kept
        self.advance()

    def advance(self) -> None:
        """Start the next job once the one before it has ended."""
        for job in self.jobs:
            if job.proc is None:
                job.start()
                return
            if job.running():
                return

    def wait_for(self, path: Path, name: str) -> Job | None:
        """Wait for the job the test ``name`` in ``path`` needs (None: it needs none)."""
        for job in self.jobs:
            if job.uses(path, name):
                start = time.monotonic()
                job.wait()
                self.waited += time.monotonic() - start
                self.advance()
                return job
        return None

    def close(self) -> list[str]:
        """Stop every job and remove the folder; a summary line per failed job."""
        lines = [line for job in self.jobs if (line := job.stop()) is not None]
        shutil.rmtree(self.folder, ignore_errors=True)
        return lines


if __name__ == "__main__":
    warm_kernels()
