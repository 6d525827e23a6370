"""Parameter sweeps: the cartesian product of scenario variants, run in resumable chunks.

``formtrack sweep SCENARIO --param control.tau=0.005:0.5:12:log --param control.k=1,2`` runs
every combination of the values of each ``--param`` (a dotted scenario key) and writes one
row per combination to ``results.csv``: the parameter columns, then :data:`RESULT_COLUMNS`.

Variants are cut into chunks; each chunk is one job (a batch of the compiled engine when the
scenarios allow it, else the reference engines one by one). Jobs run in the calling process,
in a local process pool, or on a Dask cluster (``dask.distributed``, the ``sweep`` extra). Each
finished chunk is written to ``chunks/`` at once and recorded (row count, checksum) in
``sweep.json``, so an interrupted sweep resumes where it stopped: verified chunks are not run
again, damaged ones are.

* :mod:`~formtrack.workflows.sweep.grammar`: ``--param`` values and the grid;
* :mod:`~formtrack.workflows.sweep.patching`: scenario variants, chunk by chunk;
* :mod:`~formtrack.workflows.sweep.scheduling`: process pool or Dask cluster;
* :mod:`~formtrack.workflows.sweep.store`: manifest, chunk files, ``results.csv``;
* :mod:`~formtrack.workflows.sweep.driver`: :func:`run_sweep`.

The figure is :func:`formtrack.plotting.sweep.save_sweep_figure`.
"""

from formtrack.workflows.sweep.driver import SweepResult, run_sweep
from formtrack.workflows.sweep.grammar import (
    MAX_COMBINATIONS,
    Param,
    Value,
    combination,
    combinations,
    grid_size,
    iter_combinations,
    parse_param,
    parse_values,
)
from formtrack.workflows.sweep.patching import apply, chunk_variants, variants
from formtrack.workflows.sweep.scheduling import (
    RESULT_COLUMNS,
    SweepAborted,
    SweepInterrupted,
    run_chunk,
)
from formtrack.workflows.sweep.store import CHUNKS_DIR, MANIFEST_FILE, PLOT_FILE, RESULTS_FILE

__all__ = [
    "CHUNKS_DIR",
    "MANIFEST_FILE",
    "MAX_COMBINATIONS",
    "PLOT_FILE",
    "RESULTS_FILE",
    "RESULT_COLUMNS",
    "Param",
    "SweepAborted",
    "SweepInterrupted",
    "SweepResult",
    "Value",
    "apply",
    "chunk_variants",
    "combination",
    "combinations",
    "grid_size",
    "iter_combinations",
    "parse_param",
    "parse_values",
    "run_chunk",
    "run_sweep",
    "variants",
]
