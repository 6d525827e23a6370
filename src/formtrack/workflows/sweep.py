"""Parameter sweeps: the cartesian product of scenario variants, run in resumable chunks.

``formtrack sweep SCENARIO --param control.tau=0.005:0.5:12:log --param control.k=1,2`` runs
every combination of the values of each ``--param`` (a dotted scenario key) and writes one
row per combination to ``results.csv``: the parameter columns, then :data:`RESULT_COLUMNS`.

Variants are cut into chunks; each chunk is one job (a batch of the compiled engine when the
scenarios allow it, else the reference engines one by one). Jobs run in the calling process,
in a local process pool, or on a Dask cluster (``dask.distributed``, the ``sweep`` extra). Each
finished chunk is written to ``chunks/`` at once, so an interrupted sweep resumes where it
stopped: chunks already on disk are not run again.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import shutil
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from itertools import product
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from formtrack.errors import FormtrackError, ScenarioError
from formtrack.scenario import Scenario, parse_scenario

#: The metrics columns of ``results.csv``, after the parameter columns.
RESULT_COLUMNS = (
    "e_tilde",
    "delta_tilde",
    "final_error_norm",
    "steady_state_amplitude_max",
    "min_inter_robot_distance",
)
RESULTS_FILE = "results.csv"
PLOT_FILE = "results.png"
MANIFEST_FILE = "sweep.json"
CHUNKS_DIR = "chunks"
#: Most combinations one sweep may ask for.
MAX_COMBINATIONS = 10_000_000

Value = float | int | str | bool


class SweepAborted(FormtrackError):
    """The chunks could not all be run (a worker died, a cluster task failed); the chunks
    finished before are on disk, so running the same sweep again resumes it."""


@dataclass(frozen=True)
class Param:
    """One ``--param PATH=VALUES``: a dotted scenario key and the values it takes."""

    path: str
    values: tuple[Value, ...]


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ScenarioError(f"{where}: values must be finite, got {text}")
    return value


def _scalar(text: str) -> Value:
    t = text.strip()
    low = t.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(t)
    except ValueError:
        pass
    try:
        value = float(t)
    except ValueError:
        return t
    return int(value) if value.is_integer() and "e" not in low and "." not in t else value


def _tidy(value: float) -> Value:
    # Whole numbers become ints so strict integer fields (robots.count) accept them.
    return int(value) if float(value).is_integer() and abs(value) < 2**53 else float(value)


def parse_values(text: str, where: str = "--param") -> tuple[Value, ...]:
    """The values of ``v1,v2,...``, ``start:stop:num`` or ``start:stop:num:log``.

    ``start:stop:num`` is ``numpy.linspace(start, stop, num)``; with ``:log`` it is
    ``numpy.geomspace`` (start and stop > 0). Whole numbers come back as ints.

    Raises
    ------
    ScenarioError
        One line naming ``where``, the rule and the bad text.
    """
    t = text.strip()
    if not t:
        raise ScenarioError(f"{where}: no values given (expected v1,v2,... or start:stop:num)")
    if ":" in t:
        parts = t.split(":")
        if len(parts) not in (3, 4):
            raise ScenarioError(
                f"{where}: a range is start:stop:num or start:stop:num:log, got {text!r}"
            )
        start, stop = _number(parts[0], where), _number(parts[1], where)
        num = _number(parts[2], where)
        if not num.is_integer() or num < 1:
            raise ScenarioError(f"{where}: num must be a whole number >= 1, got {parts[2]}")
        if len(parts) == 4:
            if parts[3].strip() != "log":
                raise ScenarioError(f"{where}: unknown spacing {parts[3]!r}; expected 'log'")
            if start <= 0 or stop <= 0:
                raise ScenarioError(
                    f"{where}: log spacing needs start and stop > 0, got {parts[0]}:{parts[1]}"
                )
            grid = np.geomspace(start, stop, int(num))
        else:
            grid = np.linspace(start, stop, int(num))
        return tuple(_tidy(float(v)) for v in grid)
    items = [p.strip() for p in t.split(",")]
    if any(not p for p in items):
        raise ScenarioError(f"{where}: empty value in the list {text!r}")
    return tuple(_scalar(p) for p in items)


def parse_param(text: str) -> Param:
    """A :class:`Param` from ``PATH=VALUES`` (``control.tau=0.1,0.2``)."""
    path, sep, values = text.partition("=")
    path = path.strip()
    if not sep or not path:
        raise ScenarioError(f"--param needs PATH=VALUES (e.g. control.tau=0.1,0.5), got {text!r}")
    if any(not part.isidentifier() for part in path.split(".")):
        raise ScenarioError(
            f"--param {path}: PATH must be a dotted scenario key like control.tau, got {path!r}"
        )
    return Param(path, parse_values(values, f"--param {path}"))


def combinations(params: Sequence[Param]) -> list[dict[str, Value]]:
    """The cartesian product of the parameters' values, the last parameter varying fastest."""
    seen: set[str] = set()
    for p in params:
        if p.path in seen:
            raise ScenarioError(f"--param {p.path} is given twice; give each key once")
        seen.add(p.path)
    total = math.prod(len(p.values) for p in params)
    if total > MAX_COMBINATIONS:
        raise ScenarioError(f"the sweep has {total} combinations; at most {MAX_COMBINATIONS}")
    return [dict(zip([p.path for p in params], combo, strict=True)) for combo in product(
        *[p.values for p in params]
    )]  # fmt: skip


def apply(data: Mapping[str, Any], combo: Mapping[str, Value]) -> dict[str, Any]:
    """A deep copy of scenario ``data`` with each dotted key of ``combo`` set."""
    out = copy.deepcopy(dict(data))
    for path, value in combo.items():
        node = out
        keys = path.split(".")
        for key in keys[:-1]:
            nxt = node.get(key)
            if not isinstance(nxt, dict):
                nxt = {}
                node[key] = nxt
            node = nxt
        node[keys[-1]] = value
        if keys == ["robots", "count"]:
            node.pop("initial", None)
        if keys == ["formation", "repeat"]:
            node.pop("offsets", None)
    return out


def _base_data(scenario: Scenario, params: Sequence[Param]) -> dict[str, Any]:
    data = scenario.to_dict()
    # Resolved nulls would block a swept robots.count or formation.repeat: drop them.
    for section in ("robots", "formation"):
        data[section] = {k: v for k, v in data[section].items() if v is not None}
    sim = data["simulation"]
    swept = {p.path for p in params}
    if "simulation.dt" in swept and sim["mode"] == "sampled" and sim["output_dt"] == sim["dt"]:
        sim.pop("output_dt")  # the default output grid follows the swept dt
    return data


def variants(scenario: Scenario, params: Sequence[Param]) -> list[dict[str, Any]]:
    """The validated scenario data of every combination (plain dicts, ready to send).

    Raises
    ------
    ScenarioError
        Naming the first combination that makes an invalid scenario.
    """
    base = _base_data(scenario, params)
    out = []
    for combo in combinations(params):
        data = apply(base, combo)
        try:
            parse_scenario(data)
        except ScenarioError as exc:
            shown = ", ".join(f"{k}={v}" for k, v in combo.items())
            raise ScenarioError(f"--param {shown}: {exc}") from None
        out.append(data)
    return out


def run_chunk(
    scenarios: Sequence[Mapping[str, Any]], threads: int | None = None
) -> list[list[float]]:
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


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` produced."""

    folder: Path
    results: Path
    plot: Path | None
    rows: int
    chunks_run: int
    chunks_reused: int


Progress = Callable[[int, int], None]


def _chunks(total: int, size: int) -> list[range]:
    return [range(a, min(total, a + size)) for a in range(0, total, size)]


def _chunk_file(folder: Path, index: int) -> Path:
    return folder / CHUNKS_DIR / f"chunk-{index:06d}.csv"


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow([repr(v) if isinstance(v, float) else v for v in row])
    tmp.replace(path)


def _read_rows(path: Path) -> list[list[str]]:
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.reader(fh))[1:]


def _prepare(folder: Path, manifest: dict[str, Any], force: bool) -> None:
    mf = folder / MANIFEST_FILE
    if folder.exists() and not folder.is_dir():
        raise FormtrackError(f"--out {folder}: exists and is not a folder")
    if mf.exists():
        if force:
            shutil.rmtree(folder / CHUNKS_DIR, ignore_errors=True)
        elif json.loads(mf.read_text(encoding="utf-8")) != manifest:
            raise FormtrackError(
                f"--out {folder}: holds a different sweep (scenario, parameters or chunk size); "
                "use another folder, or pass --force to start over"
            )
    elif folder.is_dir() and any(folder.iterdir()) and not force:
        raise FormtrackError(
            f"--out {folder}: folder exists and is not a sweep; pass --force to use it anyway"
        )
    (folder / CHUNKS_DIR).mkdir(parents=True, exist_ok=True)
    mf.write_text(json.dumps(manifest, indent=1), encoding="utf-8")


def _local_jobs(
    payloads: list[tuple[int, list[dict[str, Any]]]], workers: int
) -> Iterator[tuple[int, list[list[float]]]]:
    if workers <= 1:
        for index, data in payloads:
            yield index, run_chunk(data)
        return
    threads = max(1, (os.cpu_count() or 1) // workers)
    # spawn, not fork: forking a process whose numba threads are running can deadlock.
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futures: dict[Future[list[list[float]]], int] = {
            pool.submit(run_chunk, data, threads): index for index, data in payloads
        }
        for fut in as_completed(futures):
            try:
                rows = fut.result()
            except BrokenProcessPool:
                for other in futures:
                    other.cancel()
                raise SweepAborted("a worker process died (killed, or out of memory)") from None
            yield futures[fut], rows


def _dask_jobs(
    payloads: list[tuple[int, list[dict[str, Any]]]], scheduler: str
) -> Iterator[tuple[int, list[list[float]]]]:
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise FormtrackError(
            "--scheduler needs dask.distributed: pip install 'formtrack[sweep]'"
        ) from None
    try:
        client = Client(scheduler, timeout=10)  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError) as exc:
        raise FormtrackError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    try:
        futures = {client.submit(run_chunk, data, pure=False): index for index, data in payloads}
        for fut in dask_completed(list(futures)):  # type: ignore[no-untyped-call]
            try:
                rows = fut.result()
            except FormtrackError:
                raise
            except Exception as exc:  # a lost worker or a failed task, as the cluster saw it
                raise SweepAborted(
                    f"--scheduler {scheduler}: a chunk failed ({type(exc).__name__}: {exc})"
                ) from None
            yield futures[fut], rows
    finally:
        client.close()  # type: ignore[no-untyped-call]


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
) -> SweepResult:
    """Run every combination of ``params`` on ``scenario`` and write ``folder/results.csv``.

    Parameters
    ----------
    scenario : the base scenario
    params : the swept keys and their values (:func:`parse_param`)
    folder : output folder; a folder holding the same sweep is resumed
    workers : local processes (default: the cores; 1 runs in this process)
    scheduler : address of a Dask scheduler (``tcp://host:8786``) to run the chunks on
    chunk_size : variants per job (default: the variants spread over 4 jobs per worker, at
        most 1024 per job)
    force : start over in a folder that holds another sweep (or anything else)
    plot : also write ``results.png`` (a line for one parameter, a heatmap for two)
    progress : called with (variants done, variants in all) as chunks finish
    """
    if not params:
        raise ScenarioError("a sweep needs at least one --param PATH=VALUES")
    data = variants(scenario, params)
    total = len(data)
    nworkers = max(1, workers if workers is not None else (os.cpu_count() or 1))
    size = chunk_size or max(1, min(1024, math.ceil(total / (4 * nworkers))))
    manifest = {
        "version": 1,
        "scenario": _base_data(scenario, params),
        "params": [[p.path, list(p.values)] for p in params],
        "chunk_size": size,
    }
    _prepare(folder, manifest, force)
    chunks = _chunks(total, size)
    todo = [(i, [data[j] for j in chunks[i]]) for i in range(len(chunks))]
    todo = [(i, d) for i, d in todo if not _chunk_file(folder, i).exists()]
    names = [p.path for p in params]
    header = [*names, *RESULT_COLUMNS]
    combos = combinations(params)
    done = total - sum(len(chunks[i]) for i, _ in todo)
    if progress is not None:
        progress(done, total)
    jobs = _dask_jobs(todo, scheduler) if scheduler else _local_jobs(todo, nworkers)
    try:
        for index, rows in jobs:
            lines = [[*combos[j].values(), *r] for j, r in zip(chunks[index], rows, strict=True)]
            _write_csv(_chunk_file(folder, index), header, lines)
            done += len(rows)
            if progress is not None:
                progress(done, total)
    except SweepAborted as exc:
        raise SweepAborted(
            f"{exc}; {done} of {total} variants are kept in {folder}: run the same sweep "
            "again to resume"
        ) from None
    table: list[list[str]] = []
    for i in range(len(chunks)):
        table += _read_rows(_chunk_file(folder, i))
    results = folder / RESULTS_FILE
    _write_csv(results, header, table)
    figure_path = None
    if plot and len(params) <= 2:
        from formtrack.plotting.sweep import save_sweep_figure

        k = len(names)
        metrics = {
            key: np.array([float(r[k + c]) for r in table]) for c, key in enumerate(RESULT_COLUMNS)
        }
        metrics.pop("min_inter_robot_distance")
        values = [list(p.values) for p in params]
        figure_path = save_sweep_figure(names, values, metrics, folder / PLOT_FILE)
    return SweepResult(folder, results, figure_path, total, len(todo), len(chunks) - len(todo))
