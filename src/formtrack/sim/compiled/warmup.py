"""Compiling the kernels ahead of time (``formtrack warmup``) and saying when a run will compile.

* :data:`WARMUP_STEPS`: one tiny run per layout of the engine; together they compile every
  specialisation of every kernel (the test suite's background job runs the same list);
  :func:`warm_kernels` runs them into numba's on-disk cache (where
  :func:`~formtrack.sim.compiled.cache.prepare_cache` puts it);
* :func:`kernels_cached`: whether that cache holds any kernel yet (a fresh install, or one
  whose kernel sources changed, holds none); :func:`announce_compile` logs
  :data:`COMPILE_NOTICE` on the ``formtrack.compile`` logger, once per process, when it holds
  none. A cache that holds some kernels but not the ones a run needs is not announced: the
  check errs on silence, never on saying it compiles when it does not.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from formtrack._types import FloatArray

#: Seconds a first compiled run spends compiling on the shared 2-core development machine:
#: ``formtrack run fleet-million-unicycles --metrics-only`` with an empty cache minus the same
#: run warm, 61-63 s (docs/performance.md, "Cold start"; about 28 s on a quiet machine).
COLD_COMPILE_S = 60
COMPILE_NOTICE = (
    f"compiling the fast engine once (about {COLD_COMPILE_S} s); later runs start at once"
)
LOGGER = logging.getLogger("formtrack.compile")
#: The kernel modules whose numba cache files :func:`kernels_cached` looks for.
KERNEL_MODULES = ("chain", "distance", "members", "pipeline", "point", "scalar", "window")
_announced: list[bool] = []  # once per process (a list: no `global` statement)

_OFFSETS = np.array([[0.5, -0.3], [-0.4, 0.7], [0.9, 0.2], [-0.6, -0.8]])
_Z0 = np.array([[1.9, -2.2], [-1.3, 0.4], [2.6, 1.7], [-0.8, -1.5], [0.35, 2.45]])
_POSES = np.column_stack([_Z0, [0.3, -1.2, 2.0, 0.7, -2.9]])


def kernels_cached(folder: str | Path) -> bool:
    """True when numba's cache under ``folder`` holds an index of any kernel module.

    numba names an index ``<module>.<function>-<line>.py<version>.nbi``, beside the module or,
    with a cache folder of its own (``NUMBA_CACHE_DIR``, the read-only fallback), in a
    sub-folder named after the module's folder; both are searched.
    """
    return bool(_kernel_files(folder, ".nbi"))


def announce_compile(folder: str, cached: Callable[[str], bool] | None = None) -> bool:
    """Log :data:`COMPILE_NOTICE` (level INFO, logger ``formtrack.compile``) if numba's cache
    in ``folder`` holds no kernel, at most once per process; True when it logged.

    ``cached`` answers "does the cache hold a kernel" (default :func:`kernels_cached`).
    """
    if _announced:
        return False
    _announced.append(True)
    if (kernels_cached if cached is None else cached)(folder):
        return False
    LOGGER.info(COMPILE_NOTICE)
    return True


Step = tuple[str, Callable[[], object]]


def _chains(simulate: Callable[..., Any]) -> list[Step]:
    from formtrack.laws import Law
    from formtrack.models import PointModel, UnicycleModel
    from formtrack.paths import Circle
    from formtrack.sim.compiled.tuning import Tuning

    path = Circle(np.array([2.1, -0.7]), 1.3, 0.37, 0.4)
    create = UnicycleModel(0.15, 0.03, 0.25, max_wheel_speed=14.0, quantize=True)
    law = Law("gamma2", "approximate", k=1.7, km=0.6, tau=0.3)
    run = partial(simulate, _OFFSETS, path, law)
    steps: list[Step] = []
    for record in (False, True):
        kept = "recorded" if record else "metrics"
        steps.append((f"point chain, {kept}", partial(run, _Z0, 0.1, 0.01, record=record)))
        unicycles = partial(run, _POSES, 0.1, 0.01, models=create, record=record)
        steps.append(
            (f"unicycle chain, sensor grid, {kept}", partial(unicycles, quantization=0.003))
        )
    # two chunks per member: the chain pipeline, and the fused point tile with ghost rows
    chunks = Tuning(block=2, tile=3, pipeline_min_n=4)
    for label, model, x0 in (("point", PointModel(), _Z0), ("unicycle", create, _POSES)):
        piped = partial(run, x0, 0.06, 0.01, models=model, quantization=0.003, threads=2)
        steps.append(
            (f"{label} pipeline", partial(piped, distance_every=1, tuning=chunks, record=True))
        )
    ideal = Law("gamma1", "exact", k=1.7, km=0.6)
    ghosts = Tuning(point_block=2, pipeline_min_n=4, ghost_tile=2)
    fused = partial(simulate, _OFFSETS, path, ideal, _Z0, 0.06, 0.01, threads=2, tuning=ghosts)
    steps.append(("fused point tile", fused))
    return steps


def _members_and_distances(
    simulate: Callable[..., Any], distance: Callable[..., Any]
) -> list[Step]:
    from formtrack.laws import Law
    from formtrack.models import PointModel, UnicycleModel
    from formtrack.paths import Circle
    from formtrack.sim.compiled.tuning import Tuning

    path = Circle(np.array([2.1, -0.7]), 1.3, 0.37, 0.4)
    create = UnicycleModel(0.15, 0.03, 0.25, max_wheel_speed=14.0, quantize=True)
    law = Law("gamma2", "approximate", k=1.7, km=0.6, tau=0.3)
    B = 11
    rng = np.random.default_rng(0)
    laws = [Law("gamma2", "approximate", k=1.7 + 0.1 * b, km=0.6, tau=0.3) for b in range(B)]
    lanes = Tuning(members_min_b=2, members_unit_robots=40)
    steps: list[Step] = []
    for label, model, x0 in (("point", PointModel(), _Z0), ("unicycle", create, _POSES)):
        start = x0[None] + rng.normal(0.0, 0.2, (B, *x0.shape))
        offsets = _OFFSETS[None] * np.ones((B, 1, 1))
        members = partial(simulate, offsets, [path] * B, laws, start, 0.1, 0.01)
        steps.append(
            (
                f"{label} members in lanes",
                partial(members, models=[model] * B, threads=2, tuning=lanes),
            )
        )
    n = 600  # more robots than Tuning.pairs_max_n: the hashed grid
    chain = np.tile(_OFFSETS[:1], (n - 1, 1))
    far = rng.uniform(-10, 10, (n, 2))
    steps.append(("hashed-grid distances", partial(simulate, chain, path, law, far, 0.02, 0.01)))
    p = rng.uniform(-10, 10, (3000, 2))
    steps.append(("one member's distances", partial(distance, p[:, 0].copy(), p[:, 1].copy())))
    return steps


def _member_distance(x: FloatArray, y: FloatArray) -> object:
    from formtrack.sim.compiled.engine import _kernels

    return _kernels().min_distance_member(x, y)


def warmup_steps(
    simulate: Callable[..., Any] | None = None, distance: Callable[..., Any] | None = None
) -> list[Step]:
    """The warmup's runs as ``(label, run)``: each a few samples of one layout, together every
    specialisation of every kernel.

    ``simulate`` stands for :func:`~formtrack.sim.compiled.engine.simulate_batch` and
    ``distance`` for the kernel ``min_distance_member(x, y)`` (default: them; tests pass
    recorders).
    """
    if simulate is None:
        from formtrack.sim.compiled.engine import simulate_batch

        simulate = simulate_batch
    distance = _member_distance if distance is None else distance
    return [*_chains(simulate), *_members_and_distances(simulate, distance)]


def _kernel_files(folder: str | Path, suffix: str) -> list[Path]:
    root = Path(folder)
    if not root.is_dir():
        return []
    names = tuple(f"{m}." for m in KERNEL_MODULES)
    return [p for p in root.rglob(f"*{suffix}") if p.name.startswith(names)]


def cached_kernels(folder: str | Path) -> int:
    """How many kernel specialisations numba's cache under ``folder`` holds (its ``.nbc``
    files of the kernel modules: one per signature)."""
    return len(_kernel_files(folder, ".nbc"))


def warm_kernels(
    progress: Callable[[str], None] | None = None,
    *,
    steps: list[Step] | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> str:
    """Compile every kernel specialisation into numba's cache; returns the summary line
    ``compiled N kernels in S s into <cache folder>`` (N: the specialisations the cache holds
    after the warmup, 17 for the full list).

    ``progress`` gets one line per run of :func:`warmup_steps` (``[i/m] label (S s)``);
    ``steps`` and ``clock`` replace the runs and the clock (tests).
    """
    from formtrack.errors import FormtrackError
    from formtrack.sim.compiled.cache import prepare_cache
    from formtrack.sim.compiled.engine import NUMBA_HINT, available

    if not available():
        raise FormtrackError(NUMBA_HINT)
    folder = prepare_cache()
    _announced.append(True)  # the warmup says what it compiles itself
    todo = warmup_steps() if steps is None else steps
    start = clock()
    for i, (label, run) in enumerate(todo, 1):
        began = clock()
        run()
        if progress is not None:
            progress(f"[{i}/{len(todo)}] {label} ({clock() - began:.1f} s)")
    took = clock() - start
    return f"compiled {cached_kernels(folder)} kernels in {took:.1f} s into {folder}"
