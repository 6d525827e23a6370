"""Compile the compiled engine's kernels into numba's on-disk cache, in a process of its own.

A cold compile of the kernels takes about a minute, and the tests of the compiled engine paid
it in the middle of the run. ``conftest.py`` starts this script (:class:`Warmup`) when a run
includes those tests (:data:`USERS`), so the kernels compile on the machine's other core
while the first modules run; a test in :data:`USERS` waits for it, then loads the kernels from
the cache (the same folder: this process imports the same formtrack and makes the cache ready
the same way). It is not niced: on a busy machine a test waiting for it would wait longer than
it would take to compile the kernels itself. numba writes its cache files atomically; if this
script fails, the tests compile the kernels themselves, as before, and the summary says so.

:func:`warm` runs each kernel's specialisation once, on a few steps: the point and unicycle
robot lanes with and without a record, two chunks per member, the member lanes and the
hashed-grid minimum distance. Nothing it computes is checked here; the tests check the kernels.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from formtrack.laws import Law
from formtrack.models import PointModel, UnicycleModel
from formtrack.paths import Circle
from formtrack.sim.compiled import Tuning, simulate_batch
from formtrack.sim.compiled.cache import prepare_cache

OFFSETS = np.array([[0.5, -0.3], [-0.4, 0.7], [0.9, 0.2], [-0.6, -0.8]])
Z0 = np.array([[1.9, -2.2], [-1.3, 0.4], [2.6, 1.7], [-0.8, -1.5], [0.35, 2.45]])
POSES = np.column_stack([Z0, [0.3, -1.2, 2.0, 0.7, -2.9]])
PATH = Circle(np.array([2.1, -0.7]), 1.3, 0.37, 0.4)
CREATE = UnicycleModel(0.15, 0.03, 0.25, max_wheel_speed=14.0, quantize=True)


def warm() -> None:
    """Run every kernel once (a few steps each)."""
    law = Law("gamma2", "approximate", k=1.7, km=0.6, tau=0.3)
    for record in (False, True):
        simulate_batch(OFFSETS, PATH, law, Z0, 0.1, 0.01, record=record)
        simulate_batch(
            OFFSETS, PATH, law, POSES, 0.1, 0.01, models=CREATE, quantization=0.003, record=record
        )
    # two chunks per member: the chain pipeline, and the fused point tile with ghost rows
    for model, x0 in ((PointModel(), Z0), (CREATE, POSES)):
        simulate_batch(
            OFFSETS, PATH, law, x0, 0.06, 0.01, models=model, quantization=0.003, threads=2,
            distance_every=1, tuning=Tuning(block=2, tile=3, pipeline_min_n=4), record=True,
        )  # fmt: skip
    ideal = Law("gamma1", "exact", k=1.7, km=0.6)
    simulate_batch(
        OFFSETS, PATH, ideal, Z0, 0.06, 0.01, threads=2,
        tuning=Tuning(point_block=2, pipeline_min_n=4, ghost_tile=2),
    )  # fmt: skip
    B = 11
    rng = np.random.default_rng(0)
    for model in (PointModel(), CREATE):
        x0 = Z0 if isinstance(model, PointModel) else POSES
        simulate_batch(
            OFFSETS[None] * np.ones((B, 1, 1)),
            [PATH] * B,
            [Law("gamma2", "approximate", k=1.7 + 0.1 * b, km=0.6, tau=0.3) for b in range(B)],
            x0[None] + rng.normal(0.0, 0.2, (B, *x0.shape)),
            0.1,
            0.01,
            models=[model] * B,
            threads=2,
            tuning=Tuning(members_min_b=2, members_unit_robots=40),
        )
    n = 600  # more robots than Tuning.pairs_max_n: the hashed grid
    chain = np.tile(OFFSETS[:1], (n - 1, 1))
    simulate_batch(chain, PATH, law, rng.uniform(-10, 10, (n, 2)), 0.02, 0.01)
    prepare_cache()
    from formtrack.sim.compiled.kernels import min_distance_member

    p = rng.uniform(-10, 10, (3000, 2))
    min_distance_member(p[:, 0].copy(), p[:, 1].copy())


#: Test modules that run the compiled kernels -> the part of a test name that does ("": all).
USERS = {
    "test_bad_input_numbers.py": "compiled",
    "test_compiled_engine.py": "",
    "test_fleet_scenarios.py": "",
    "test_per_robot_metrics.py": "",
}


def might_use_kernels(path: Path) -> bool:
    """True for a folder holding a module of :data:`USERS`, or for such a module."""
    if path.is_dir():
        return any((path / name).is_file() for name in USERS)
    return path.name in USERS


def uses_kernels(path: Path, name: str) -> bool:
    """True for a test of :data:`USERS` (``path`` its file, ``name`` the test's name)."""
    part = USERS.get(path.name)
    return part is not None and part in name


class Warmup:
    """This script running in the background, started once per test run."""

    def __init__(self) -> None:
        self._log = tempfile.TemporaryFile()  # noqa: SIM115 (open while the script runs)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
        self._proc = subprocess.Popen(
            [sys.executable, __file__],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
        )
        self.waited = 0.0

    def wait(self) -> None:
        """Block until the kernels are compiled (or the script failed: then return too)."""
        if self._proc.poll() is None:
            start = time.monotonic()
            try:
                self._proc.wait(timeout=900)  # a safety net: a cold compile takes a minute or two
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            self.waited += time.monotonic() - start

    def stop(self) -> str | None:
        """End the script if it still runs; a line for the run's summary, if it failed."""
        with self._log:
            if self._proc.poll() is None:
                self._proc.kill()
                self._proc.wait()
                return None
            if self._proc.returncode == 0:
                return None
            self._log.seek(0)
            tail = self._log.read().decode(errors="replace").strip().splitlines()[-1:]
        return f"numba warm-up failed (exit {self._proc.returncode}): {' '.join(tail)}"


if __name__ == "__main__":
    warm()
