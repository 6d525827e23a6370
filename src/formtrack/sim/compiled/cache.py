"""Where numba keeps the compiled kernels, made ready once, on first use of the engine.

Nothing here runs on import: :func:`prepare_cache` is called by
:func:`formtrack.sim.compiled.engine.simulate_batch` before it imports
:mod:`formtrack.sim.compiled.kernels` (which defines, and locates the caches of, the kernels), and
does its work once per process.

* A read-only install (site-packages owned by another user, a container layer) cannot hold
  numba's cache beside the module; numba would then try the user-wide cache, and fail at
  import when that is not writable either. The cache then goes to a temporary folder.
* numba revalidates a cached kernel against its own source file only, but a kernel carries its
  callees compiled in: the other kernel modules, the slot constants and the formulas it inlines
  from the numpy modules (:data:`SHARED_SOURCES`). So a digest of all those sources sits beside
  numba's cache files, and the files go when it changes. (Installed copies get new files, and new
  timestamps, on every install.)

With ``NUMBA_CACHE_DIR`` set the user owns the cache and neither step runs.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
_KERNELS = _PACKAGE / "kernels"
_ROOT = _PACKAGE.parent.parent
#: The numpy modules whose element-wise formulas the kernels inline (``inline="always"``).
SHARED_SOURCES = ("estimators.py", "laws.py", "models.py", "sensing.py")
_STAMP = "formtrack-kernels.sha256"
_prepared: list[str] = []  # the cache folder, once prepared (a list: no `global` statement)


def kernel_sources() -> list[Path]:
    """Every source file compiled into the kernels (the digest covers these)."""
    return [
        *sorted(_KERNELS.glob("*.py")),
        _PACKAGE / "slots.py",
        *(_ROOT / name for name in SHARED_SOURCES),
    ]


def _writable(folder: Path) -> bool:
    target = folder if folder.exists() else folder.parent
    return os.access(target, os.W_OK)


def _drop_stale(cache: Path) -> None:
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in kernel_sources())).hexdigest()
    stamp = cache / _STAMP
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
        pass  # a cache we cannot clean is one numba cannot write either: it recompiles


def prepare_cache() -> str:
    """Make numba's cache of the kernels ready (once per process); returns its folder.

    Call before the first import of :mod:`formtrack.sim.compiled.kernels`.
    """
    if _prepared:
        return _prepared[0]
    import numba

    own = os.environ.get("NUMBA_CACHE_DIR")
    beside = _KERNELS / "__pycache__"
    if own:
        folder = own
    elif _writable(beside):
        _drop_stale(beside)
        folder = str(beside)
    else:
        fallback = Path(tempfile.gettempdir()) / "formtrack-numba-cache"
        fallback.mkdir(parents=True, exist_ok=True)
        setattr(numba.config, "CACHE_DIR", str(fallback))  # noqa: B010 (numba.config is untyped)
        folder = str(fallback)
    _prepared.append(folder)
    return folder
