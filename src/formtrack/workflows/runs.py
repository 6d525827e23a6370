"""A run on disk: a scenario in, a folder with the trajectory, metrics, scenario and figures out.

The folder is claimed before the simulation (:func:`formtrack.files.claim_folder`: a lock for
the whole run, so a second writer is refused in one line), assembled in a hidden sibling and
swapped into place only when everything is written, so a failed or interrupted run (also by
SIGTERM) leaves no half-written output, and a run folder always holds exactly one run. An
existing non-empty folder is never touched unless ``force`` is set, and then it is replaced
as a whole.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import datetime
from pathlib import Path
from typing import Any

from formtrack._types import Trajectory
from formtrack.errors import FormtrackError, OutputError
from formtrack.files import atomic_write_text, check_writable, claim_folder
from formtrack.files.folders import lock_path
from formtrack.metrics import Metrics, compute_metrics
from formtrack.scenario import Scenario
from formtrack.sim import choose_engine, simulate
from formtrack.sim.compiled.batch import BatchResult
from formtrack.workflows.records import (
    METRICS_FILE,
    SCENARIO_FILE,
    TRAJECTORY_FILE,
    write_json,
    write_trajectory_csv,
)

FIGURES_DIR = "figures"
#: Above this many robots the per-robot metrics go to :data:`PER_ROBOT_FILE`, not metrics.json.
PER_ROBOT_JSON_MAX_N = 10_000
PER_ROBOT_FILE = "metrics_per_robot.csv"
#: The per-robot lists of :class:`~formtrack.metrics.Metrics`, in the side file's column order.
PER_ROBOT_KEYS = ("steady_state_amplitude", "rms_error")


@dataclass(frozen=True)
class RunResult:
    """What :func:`run_scenario` produced."""

    folder: Path
    scenario: Scenario
    trajectory: Trajectory
    metrics: Metrics
    wall_time: float


def default_folder(scenario: Scenario, root: Path = Path("runs")) -> Path:
    """A new folder under ``root`` named after the scenario and the time."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    # A scenario's name is free text: keep it to one safe path component.
    label = re.sub(r"[^A-Za-z0-9._-]+", "-", scenario.name or "run").strip("-.") or "run"
    base = root / f"{label[:80]}-{stamp}"
    folder, k = base, 2
    while folder.exists() or lock_path(folder).exists():
        folder, k = Path(f"{base}-{k}"), k + 1
    return folder


def check_output_folder(folder: Path, force: bool) -> None:
    """Refuse, before any work, an output folder formtrack could not claim: one that exists and
    is not a folder, holds anything (unless ``force``), or whose parent cannot be written.

    :func:`formtrack.files.claim_folder` checks the same again under its lock.
    """
    shown = str(folder).replace("\r", "\\r").replace("\n", "\\n")
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"--out {shown}: exists and is not a folder")
    if folder.is_dir() and any(folder.iterdir()) and not force:
        raise OutputError(
            f"--out {shown}: folder exists and is not empty; pass --force to replace the "
            "whole folder"
        )
    check_writable(folder, what="--out", kind="folder")


#: Most robot-rows (output rows x robots) a run folder's ``trajectory.csv`` may hold: about
#: 1.2 GB of arrays and 3 GB of CSV for unicycles. Larger runs use ``--metrics-only``.
MAX_RECORD_ROBOT_ROWS = 10_000_000


def check_record_size(scenario: Scenario) -> None:
    """Refuse a run whose trajectory record would not fit a run folder (a clear error before
    any work, instead of running out of memory at the end)."""
    rows = round(scenario.simulation.t_final / scenario.output_dt) + 1
    n = scenario.n_robots
    if rows * n > MAX_RECORD_ROBOT_ROWS:
        raise FormtrackError(
            f"the trajectory would hold {rows} rows x {n} robots = {rows * n:.3g} robot-rows, "
            f"more than a run folder takes ({MAX_RECORD_ROBOT_ROWS:.0e}); run with "
            "--metrics-only, or raise simulation.output_dt"
        )


def run_scenario(
    scenario: Scenario,
    folder: Path | None = None,
    *,
    figures: bool = True,
    force: bool = False,
    progress: Callable[[float], None] | None = None,
    mcap: bool = False,
) -> RunResult:
    """Simulate ``scenario`` and write its run folder.

    Parameters
    ----------
    scenario : a validated scenario
    folder : where to write; default :func:`default_folder`
    figures : also write ``figures/`` (workspace, errors, summary PNGs)
    force : replace a non-empty existing folder (the whole folder)
    progress : callback with the simulated time, for a progress bar
    mcap : also write ``run.mcap`` (:func:`formtrack.workflows.export.write_run_mcap`)
    """
    if mcap:
        from formtrack.formats import require

        require("foxglove", "--mcap")
    check_record_size(scenario)
    folder = default_folder(scenario) if folder is None else folder
    with claim_folder(folder, force) as staging:
        start = time.perf_counter()
        traj = simulate(scenario, progress)
        wall = time.perf_counter() - start
        metrics = compute_metrics(traj)
        write_trajectory_csv(traj, staging / TRAJECTORY_FILE)
        info = {
            **metrics.to_dict(),
            "scenario": scenario.name,
            "law": traj.metadata.get("law"),
            "engine": traj.metadata.get("engine"),
            "solver": traj.metadata.get("solver"),
            "wall_time_s": wall,
        }
        write_json(write_per_robot(info, staging), staging / METRICS_FILE)
        atomic_write_text(staging / SCENARIO_FILE, scenario.to_yaml())
        if mcap:
            from formtrack.workflows.export import write_run_mcap

            write_run_mcap(traj, scenario, info, staging / "run.mcap")
        if figures:
            from formtrack.plotting.figures import save_run_figures

            save_run_figures(traj, staging / FIGURES_DIR)
    return RunResult(folder, scenario, traj, metrics, wall)


def write_per_robot(info: dict[str, Any], folder: Path) -> dict[str, Any]:
    """``info`` for metrics.json, with the per-robot lists moved to a side file when large.

    Up to :data:`PER_ROBOT_JSON_MAX_N` robots ``info`` is returned as it is. Above, the lists
    of :data:`PER_ROBOT_KEYS` are written to ``folder / PER_ROBOT_FILE`` (columns ``robot``
    (1..n) and the keys, floats as Python's shortest round-trip repr) and replaced in the
    returned dict by ``"per_robot": PER_ROBOT_FILE``.
    """
    columns = [info.get(key) for key in PER_ROBOT_KEYS]
    lists = [c for c in columns if isinstance(c, list)]
    if len(lists) < len(columns) or len(lists[0]) <= PER_ROBOT_JSON_MAX_N:
        return info
    lines = [",".join(("robot", *PER_ROBOT_KEYS))]
    lines += [
        ",".join([str(i), *map(repr, row)]) for i, row in enumerate(zip(*lists, strict=True), 1)
    ]
    atomic_write_text(folder / PER_ROBOT_FILE, "\n".join(lines) + "\n")
    out = {k: v for k, v in info.items() if k not in PER_ROBOT_KEYS}
    out["per_robot"] = PER_ROBOT_FILE
    return out


@dataclass(frozen=True)
class MetricsResult:
    """What :func:`run_metrics` produced: ``metrics.json`` only, no trajectory."""

    folder: Path
    scenario: Scenario
    metrics: Metrics
    engine: str
    wall_time: float


def batch_metrics(result: BatchResult, b: int = 0) -> Metrics:
    """Member ``b`` of a compiled batch run as :class:`~formtrack.metrics.Metrics`.

    ``result`` must hold the per-robot metrics (the engine's default); the largest amplitude
    is also in ``extra["steady_state_amplitude_max"]``.
    """
    amp = result.steady_state_amplitude
    rms = result.rms_error
    if amp is None or rms is None:
        raise ValueError("batch_metrics needs a batch run with per_robot=True")
    dt_ = result.delta_tilde
    return Metrics(
        e_tilde=float(result.e_tilde[b]),
        delta_tilde=None if dt_ is None else float(dt_[b]),
        final_error_norm=float(result.final_error_norm[b]),
        steady_state_amplitude=amp[b].tolist(),
        max_error_norm=float(result.max_error_norm[b]),
        rms_error=rms[b].tolist(),
        t_final=result.t_final,
        n_robots=result.n_robots,
        integration="trapezoid over every sample",
        extra={
            "min_inter_robot_distance": float(result.min_inter_robot_distance[b]),
            "saturated_steps": int(result.saturated_steps[b]),
            "dropped_frames": 0,
            "steady_state_amplitude_max": float(result.steady_state_amplitude_max[b]),
            "min_distance_every": int(result.metadata["min_distance_every"]),
        },
    )


def scenario_metrics(
    scenario: Scenario, progress: Callable[[float], None] | None = None
) -> tuple[Metrics, str]:
    """The metrics of ``scenario`` and the engine that ran it, storing no trajectory.

    The compiled engine accumulates the metrics on the fly; the others simulate a trajectory
    and reduce it with :func:`~formtrack.metrics.compute_metrics`.
    """
    engine = choose_engine(scenario)
    if engine == "compiled":
        from formtrack.sim.compiled.engine import simulate_scenarios

        return batch_metrics(simulate_scenarios([scenario], progress=progress)), engine
    metrics = compute_metrics(simulate(scenario, progress))
    amp = metrics.steady_state_amplitude
    extra = {**metrics.extra, "steady_state_amplitude_max": max(amp) if amp else 0.0}
    return replace(metrics, extra=extra), engine


def run_metrics(
    scenario: Scenario,
    folder: Path | None = None,
    *,
    force: bool = False,
    progress: Callable[[float], None] | None = None,
) -> MetricsResult:
    """Simulate ``scenario`` and write only ``metrics.json`` into ``folder`` (``--metrics-only``).

    For very large fleets: with the compiled engine nothing of size (time x robots) is stored.
    """
    folder = default_folder(scenario) if folder is None else folder
    with claim_folder(folder, force) as staging:
        start = time.perf_counter()
        metrics, engine = scenario_metrics(scenario, progress)
        wall = time.perf_counter() - start
        info = {
            **metrics.to_dict(),
            "scenario": scenario.name,
            "law": scenario.build_law().label,
            "engine": engine,
            "wall_time_s": wall,
        }
        write_json(write_per_robot(info, staging), staging / METRICS_FILE)
    return MetricsResult(folder, scenario, metrics, engine, wall)
