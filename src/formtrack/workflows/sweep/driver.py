""":func:`run_sweep`: the grid, cut into chunks, run where the scheduler says, resumably.

Order of work: the grid size and every parameter's values are checked, the scheduler is
opened (a Dask address is parsed and connected), and only then is the folder taken. Chunks
are built, run and written one by one (a few in flight); ``results.csv`` is assembled from
the verified chunk files at the end, streaming, through an atomic write.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from formtrack._types import FloatArray
from formtrack.errors import ScenarioError
from formtrack.files import atomic_output
from formtrack.scenario import Scenario
from formtrack.workflows.sweep.grammar import Param, grid_size, iter_combinations
from formtrack.workflows.sweep.patching import base_data, check_values, chunk_variants
from formtrack.workflows.sweep.scheduling import (
    CONNECT_TIMEOUT_S,
    RESULT_COLUMNS,
    Job,
    SweepAborted,
    SweepInterrupted,
    open_scheduler,
)
from formtrack.workflows.sweep.store import PLOT_FILE, RESULTS_FILE, Store, csv_bytes

Progress = Callable[[int, int], None]
#: The manifest is rewritten after every chunk up to this many chunks, else this many times.
MANIFEST_WRITES = 256


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` produced."""

    folder: Path
    results: Path
    plot: Path | None
    rows: int
    chunks_run: int
    chunks_reused: int


def _chunk(index: int, size: int, total: int) -> range:
    return range(index * size, min(total, (index + 1) * size))


def run_sweep(
    scenario: Scenario,
    params: Sequence[Param],
    folder: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    chunk_size: int | None = None,
    force: bool = False,
    plot: bool = True,
    progress: Progress | None = None,
    connect_timeout: float = CONNECT_TIMEOUT_S,
) -> SweepResult:
    """Run every combination of ``params`` on ``scenario`` and write ``folder/results.csv``.

    Parameters
    ----------
    scenario : the base scenario
    params : the swept keys and their values (:func:`parse_param`)
    folder : output folder; a folder holding the same sweep is resumed (chunks whose row
        count and checksum match the manifest are kept, the others run again)
    workers : local processes (default: the cores; 1 runs in this process)
    scheduler : address of a Dask scheduler (``tcp://host:8786``) to run the chunks on
    chunk_size : variants per job (default: the variants spread over 4 jobs per worker, at
        most 1024 per job)
    force : start over in a folder that holds another sweep (or anything else)
    plot : also write ``results.png`` (a line for one parameter, a heatmap for two)
    progress : called with (variants done, variants in all) as chunks finish
    connect_timeout : seconds to wait for the Dask scheduler

    Raises
    ------
    ScenarioError
        No parameter, too many combinations, or a combination that is not a valid scenario.
    FormtrackError
        The folder or the scheduler cannot be used (before anything is created).
    SweepAborted
        A worker died or a cluster task failed; the finished chunks are kept.
    SweepInterrupted
        Ctrl-C: pool workers ignore SIGINT and are stopped; the finished chunks are kept.
    """
    if not params:
        raise ScenarioError("a sweep needs at least one --param PATH=VALUES")
    total = grid_size(params)
    base = base_data(scenario, params)
    check_values(base, params)
    nworkers = max(1, workers if workers is not None else (os.cpu_count() or 1))
    size = chunk_size or max(1, min(1024, math.ceil(total / (4 * nworkers))))
    nchunks = math.ceil(total / size)
    definition = {
        "version": 1,
        "scenario": base,
        "params": [[p.path, list(p.values)] for p in params],
        "chunk_size": size,
    }
    runner = open_scheduler(nworkers, scheduler, connect_timeout)  # before creating anything
    try:
        store = Store(folder, definition)
        store.open(force)
        try:
            done = _run_chunks(store, runner.run, params, base, size, total, progress)
        except KeyboardInterrupt:
            kept = sum(int(entry[0]) for entry in store.chunks.values())
            raise SweepInterrupted(
                f"interrupted; {kept} of {total} variants are kept in {folder}: run the same "
                "sweep again to resume"
                if kept
                else "interrupted; nothing was kept"
            ) from None
        finally:
            if store.created:  # nothing was written: leave no trace of this run
                store.abandon()
            elif store.chunks:
                store.save()
    finally:
        runner.close()
    chunks_run = done
    names = [p.path for p in params]
    metrics = _write_results(store, names, size, total, nchunks, plot and len(params) <= 2)
    figure_path = None
    if metrics is not None:
        from formtrack.plotting.sweep import save_sweep_figure

        values = [list(p.values) for p in params]
        with atomic_output(folder / PLOT_FILE) as tmp:
            save_sweep_figure(names, values, metrics, tmp)
        figure_path = folder / PLOT_FILE
    return SweepResult(
        folder, folder / RESULTS_FILE, figure_path, total, chunks_run, nchunks - chunks_run
    )


def _run_chunks(
    store: Store,
    run: Callable[[Iterator[Job]], Iterator[tuple[int, list[list[float]]]]],
    params: Sequence[Param],
    base: dict[str, object],
    size: int,
    total: int,
    progress: Progress | None,
) -> int:
    """Run the chunks that are not verified on disk; returns how many ran."""
    nchunks = math.ceil(total / size)
    # Only chunks the manifest records can be kept: look at those, not at every chunk.
    kept = {
        i
        for i in map(int, filter(str.isdigit, store.chunks))
        if i < nchunks and store.verified(i, len(_chunk(i, size, total)))
    }
    store.chunks = {str(i): store.chunks[str(i)] for i in sorted(kept)}
    header = [*(p.path for p in params), *RESULT_COLUMNS]
    done = sum(len(_chunk(i, size, total)) for i in kept)
    if progress is not None:
        progress(done, total)
    todo = (i for i in range(nchunks) if i not in kept)
    jobs = ((i, chunk_variants(base, params, _chunk(i, size, total))) for i in todo)
    save_every = max(1, nchunks // MANIFEST_WRITES)
    try:
        for index, rows in run(jobs):
            combos = iter_combinations(params, _chunk(index, size, total))
            lines = [[*c.values(), *r] for c, r in zip(combos, rows, strict=True)]
            store.write_chunk(index, csv_bytes(header, lines), len(lines), save_every)
            done += len(rows)
            if progress is not None:
                progress(done, total)
    except SweepAborted as exc:
        raise SweepAborted(
            f"{exc}; {done} of {total} variants are kept in {store.folder}: run the same sweep "
            "again to resume"
        ) from None
    return nchunks - len(kept)


def _write_results(
    store: Store, names: list[str], size: int, total: int, nchunks: int, plot: bool
) -> dict[str, FloatArray] | None:
    """Write ``results.csv`` from the chunk files; the metrics to plot (or None)."""
    keys = list(RESULT_COLUMNS[:-1]) if len(names) == 1 else ["e_tilde"]
    metrics = {key: np.empty(total) for key in keys} if plot else None
    cols = [len(names) + RESULT_COLUMNS.index(key) for key in keys]
    with (
        atomic_output(store.folder / RESULTS_FILE) as tmp,
        tmp.open("w", newline="", encoding="utf-8") as fh,
    ):
        w = csv.writer(fh)
        w.writerow([*names, *RESULT_COLUMNS])
        for i in range(nchunks):
            start = i * size
            for j, row in enumerate(store.rows(i)):
                w.writerow(row)
                if metrics is not None:
                    for key, c in zip(keys, cols, strict=True):
                        metrics[key][start + j] = float(row[c])
    return metrics
