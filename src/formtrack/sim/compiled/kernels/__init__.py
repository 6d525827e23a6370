"""Compiled (numba) kernels of the batched sampled-data engine.

These modules re-express the arithmetic of :func:`formtrack.laws.control`,
:func:`formtrack.estimators.filter_step`, the robot models of :mod:`formtrack.models` and the
quantising sensor of :mod:`formtrack.sensing` as scalar loops; ``tests/test_compiled_engine.py``
proves them equal to the reference engine, to rounding, for every law. Nothing else in
formtrack imports numba, and only :mod:`formtrack.sim.compiled.engine` imports this package.

Two layouts of the vector lanes:

* robots in the lanes, for long chains (:mod:`.pipeline`, :mod:`.chain`, :mod:`.point`).
  States are structure-of-arrays, ``X, Y, TH`` each ``(B, n)`` (batch, robots), robots in the
  paper's order (row ``n - 1`` is the leader R_n, row ``i`` follows row ``i + 1``). Robot ``i``
  at sample ``k + 1`` needs only its own state and its parent's at sample ``k`` (and, for
  gamma2 with exact velocities, its parent's command at sample ``k``, a recurrence down the
  chain). So a *block* of robots can be advanced over a *tile* of ``T`` samples while it sits
  in cache, if the block above it (towards the leader) has been advanced over the same tile
  first and left the history of its bottom robot (measured point, true point, velocity
  estimate, command: 8 numbers per sample). Units (chunks of a chain) walk their blocks from
  the top down and run in a pipeline (:mod:`.pipeline`). :mod:`.chain` handles every option;
  :mod:`.point` is one fused pass for ideal point robots, whose chunks instead run side by
  side, each recomputing the few robots above it (there the reach of a sample is one robot).
* batch members in the lanes, for many short chains (:mod:`.members`), states ``(n, B)``.

Helpers: :mod:`.scalar` (sin/cos, quantisers, actuators, the arc step, sums), :mod:`.window`
(the path filter and the folding of per-sample sums into metrics), :mod:`.distance` (the
smallest inter-robot distance). The slots of the packed arguments are in
:mod:`formtrack.sim.compiled.slots`.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numba

_HERE = Path(__file__).resolve().parent


def _cache_is_writable() -> bool:
    here = _HERE / "__pycache__"
    target = here if here.exists() else here.parent
    return os.access(target, os.W_OK)


def _drop_stale_caches() -> None:
    # numba revalidates a cached kernel against its own source file only, and a kernel carries
    # its callees (and the slot constants) compiled in: after an edit of another module of the
    # package it would load stale code. So a digest of all the sources sits beside numba's
    # cache files, and the files go when it changes. (Installed copies get new files, and new
    # timestamps, on every install.)
    cache = _HERE / "__pycache__"
    sources = [*sorted(_HERE.glob("*.py")), _HERE.parent / "slots.py"]
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()
    stamp = cache / "formtrack-kernels.sha256"
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for f in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            f.unlink(missing_ok=True)
        stamp.write_text(digest)
    except OSError:
        pass


# A read-only install (site-packages owned by another user, a container layer) cannot hold
# numba's cache beside the module; numba would then try the user-wide cache. Point it at a
# temporary folder when neither is writable, so `cache=True` never turns into an import error.
# This runs before the submodules below define (and locate the caches of) their kernels.
if not os.environ.get("NUMBA_CACHE_DIR") and not _cache_is_writable():
    _fallback = Path(tempfile.gettempdir()) / "formtrack-numba-cache"
    _fallback.mkdir(parents=True, exist_ok=True)
    setattr(numba.config, "CACHE_DIR", str(_fallback))  # noqa: B010 (numba.config is untyped)
elif not os.environ.get("NUMBA_CACHE_DIR"):
    _drop_stale_caches()

from formtrack.sim.compiled.kernels.distance import min_distance_batch, min_distance_member  # noqa: E402
from formtrack.sim.compiled.kernels.members import advance_members  # noqa: E402
from formtrack.sim.compiled.kernels.pipeline import advance  # noqa: E402
from formtrack.sim.compiled.kernels.scalar import sincos, sincos_array  # noqa: E402
from formtrack.sim.compiled.kernels.window import combine  # noqa: E402

__all__ = [
    "advance",
    "advance_members",
    "combine",
    "min_distance_batch",
    "min_distance_member",
    "sincos",
    "sincos_array",
]
