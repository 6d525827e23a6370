"""``formtrack export``: a run folder (simulated, sampled, live, console, recovered) as an
MCAP file of Foxglove messages or a ROS 2 bag (docs/formats.md).

The folder's ``trajectory.csv`` is the run; ``scenario.yaml`` (when present) gives the
formation links, the arena and the robots' size; ``events.jsonl``, ``frames.csv``,
``metrics.json`` and ``detections.csv`` (when present) go along as events, frame timing, the
final metrics and the camera's marks.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from formtrack._types import FloatArray, Trajectory
from formtrack.errors import FormtrackError, OutputError
from formtrack.files import atomic_output, check_writable, claim_folder, os_error_line
from formtrack.formats import FORMATS, RunData, require, write_mcap, write_rosbag2
from formtrack.scenario import Scenario, load_scenario
from formtrack.scenario.specs import UnicycleRobotsSpec
from formtrack.workflows.records import (
    METRICS_FILE,
    SCENARIO_FILE,
    TRAJECTORY_FILE,
    read_trajectory_csv,
)

__all__ = [
    "STORAGES",
    "default_output",
    "export_run",
    "read_run",
    "run_data",
    "stream_run",
    "write_run_mcap",
]

#: ``--storage`` of a ROS 2 bag.
STORAGES = ("mcap", "sqlite3")
EVENTS_FILE = "events.jsonl"
FRAMES_FILE = "frames.csv"
DETECTIONS_FILE = "detections.csv"


def default_output(folder: Path, to: str) -> Path:
    """``RUN_DIR/run.mcap`` or the bag folder ``RUN_DIR/rosbag2``."""
    return folder / ("run.mcap" if to == "mcap" else "rosbag2")


def read_run(folder: Path) -> RunData:
    """The run in ``folder`` as :class:`~formtrack.formats.RunData`.

    Raises
    ------
    FormtrackError
        No such folder, not a run folder (no ``trajectory.csv``), a ``trajectory.csv`` that
        does not parse, a ``scenario.yaml`` that does not load or is of another fleet size.
    """
    _check_folder(folder)
    traj = read_trajectory_csv(folder / TRAJECTORY_FILE)
    scenario = None
    if (folder / SCENARIO_FILE).is_file():
        scenario = load_scenario(folder / SCENARIO_FILE)
        if scenario.n_robots != traj.n_robots:
            raise FormtrackError(
                f"{folder}: {SCENARIO_FILE} has {scenario.n_robots} robots but "
                f"{TRAJECTORY_FILE} has {traj.n_robots}; export a folder of one run"
            )
    return run_data(
        traj,
        scenario,
        name=folder.name,
        events=tuple(_events(folder / EVENTS_FILE)),
        timing=_frames(folder / FRAMES_FILE),
        metrics=_metrics(folder / METRICS_FILE),
        marks=_marks(folder / DETECTIONS_FILE),
        source=str(folder),
    )


def run_data(
    traj: Trajectory,
    scenario: Scenario | None,
    *,
    name: str = "",
    events: tuple[Mapping[str, Any], ...] = (),
    timing: Mapping[str, FloatArray] | None = None,
    metrics: Mapping[str, Any] | None = None,
    marks: FloatArray | None = None,
    source: str = "",
) -> RunData:
    """``traj`` with what ``scenario`` (of the same fleet) tells an exporter: the formation's
    parents (its links), the live arena, the robots' size."""
    parents, arena, radius = None, None, 0.05
    if scenario is not None:
        name = scenario.name or name
        parents = scenario.build_formation().parents
        if scenario.live is not None and scenario.live.safety.arena is not None:
            (x0, y0), (x1, y1) = scenario.live.safety.arena
            arena = ((float(x0), float(y0)), (float(x1), float(y1)))
        if isinstance(scenario.robots, UnicycleRobotsSpec):  # a Create: 1.35 wheel bases across
            radius = 0.675 * float(scenario.robots.axle_length)
    return RunData(
        traj,
        name=name,
        parents=parents,
        arena=arena,
        body_radius=radius,
        events=events,
        timing=timing,
        metrics=metrics,
        marks=marks,
        metadata={"source": source} if source else {},
    )


def write_run_mcap(
    traj: Trajectory, scenario: Scenario, metrics: Mapping[str, Any], path: Path
) -> None:
    """A simulated run's MCAP (``formtrack run --mcap``), from the run in memory: it has the
    velocity-estimate errors that ``trajectory.csv`` does not keep. Written atomically."""
    run = run_data(traj, scenario, metrics=metrics)
    with atomic_output(path) as tmp:
        write_mcap(run, tmp)


def _check_folder(folder: Path) -> None:
    if not folder.is_dir():
        raise FormtrackError(f"RUN_DIR {folder}: no such folder")
    if not (folder / TRAJECTORY_FILE).is_file():
        raise FormtrackError(f"RUN_DIR {folder}: not a run folder (no {TRAJECTORY_FILE})")


def _events(path: Path) -> list[dict[str, Any]]:
    """The objects of ``events.jsonl``; a line that does not parse (the last line of a killed
    run) is left out."""
    if not path.is_file():
        return []
    out = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            obj = json.loads(line)
        except ValueError:
            continue
        if isinstance(obj, dict):
            out.append(obj)
    return out


def _marks(path: Path) -> FloatArray | None:
    """``t, x, y, diameter`` of every mark in ``detections.csv`` (K, 4), or None."""
    table = _frames(path)
    if table is None or not {"x", "y", "diameter"} <= table.keys():
        return None
    return np.stack([table[c] for c in ("t", "x", "y", "diameter")], axis=1)


def _frames(path: Path) -> dict[str, FloatArray] | None:
    """The columns of a live log's CSV file (``frames.csv``, ``detections.csv``; complete
    rows only), or None."""
    if not path.is_file():
        return None
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    if not lines:
        return None
    header = lines[0].split(",")
    rows = []
    for line in lines[1:]:
        cells = line.split(",")
        try:
            row = [float(c) for c in cells]
        except ValueError:
            continue
        if len(row) == len(header) and math.isfinite(row[header.index("t")]):
            rows.append(row)
    if "t" not in header or not rows:
        return None
    table = np.array(rows)
    return {name: table[:, j] for j, name in enumerate(header)}


def _metrics(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def export_run(
    folder: Path,
    to: str,
    out: Path | None = None,
    *,
    storage: str = "mcap",
    force: bool = False,
) -> Path:
    """Export the run in ``folder`` and return the path written.

    Parameters
    ----------
    folder : a run folder (one with ``trajectory.csv``)
    to : ``"mcap"`` (one file) or ``"rosbag2"`` (a bag folder)
    out : the output (default :func:`default_output`)
    storage : a bag's storage, ``"mcap"`` or ``"sqlite3"``
    force : replace an existing output

    The output appears whole or not at all: it is written under a temporary name beside the
    target and renamed into place.

    Raises
    ------
    FormtrackError
        A bad ``to`` or ``storage``, a missing extra, a bad folder (see :func:`read_run`),
        an existing output without ``force``, or an output that cannot be written.
    """
    if to not in FORMATS:
        raise FormtrackError(f"--to must be one of {', '.join(FORMATS)}, got {to!r}")
    if storage not in STORAGES:
        raise FormtrackError(f"--storage must be one of {', '.join(STORAGES)}, got {storage!r}")
    require("foxglove" if to == "mcap" else "rosbags", f"export --to {to}")
    _check_folder(folder)
    target = out if out is not None else default_output(folder, to)
    _refuse_existing(target, to, force)
    run = read_run(folder)
    if to == "mcap":
        try:  # as a bag's folder, the file's folder is made when missing
            target.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"--out {os_error_line(target.parent, exc)}") from None
        with atomic_output(target) as tmp:
            write_mcap(run, tmp)
        return target
    with claim_folder(target, force, what="--out", refusal=_REFUSAL) as stage:
        # The bag writer names its storage file after its folder and creates that folder
        # itself: write it under the target's name inside the staging folder, then lift it.
        inner = stage / Path(os.path.abspath(target)).name
        write_rosbag2(run, inner, storage)
        for f in inner.iterdir():
            f.rename(stage / f.name)
        inner.rmdir()
    return target


_REFUSAL = "exists; pass --force to replace it"


def _refuse_existing(target: Path, to: str, force: bool) -> None:
    """Refuse, before any work, an output that cannot be written or exists without ``force``."""
    kind = "file" if to == "mcap" else "folder"
    check_writable(target, what="--out", kind=kind)
    exists = target.is_file() or (target.is_dir() and any(target.iterdir()))
    if exists and not force:
        raise OutputError(f"--out {target}: {_REFUSAL}")


def stream_run(
    run: RunData,
    host: str,
    port: int,
    speed: float = 1.0,
    announce: Callable[[str], None] | None = None,
) -> None:
    """Play ``run`` to Foxglove over a WebSocket server on ``host:port``, in real time times
    ``speed``, once a client subscribes (``announce(url)`` is told where to connect); the
    server stops when the run has been played (``formtrack run --foxglove``).

    Raises
    ------
    FormtrackError
        The formats extra is missing, or the address cannot be listened on.
    """
    require("foxglove", "--foxglove")
    from formtrack.formats.stream import play, serve

    view = serve(run.trajectory.n_robots, run.unicycle, host, port)
    try:
        if announce is not None:
            announce(view.url)
        play(run, view, speed)
    finally:
        view.stop()
