"""A run folder from a run's record: ``trajectory.csv``, ``metrics.json`` and
``events.jsonl`` of live, console and decentralised runs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from formtrack._types import Trajectory


def write_record(
    traj: Trajectory | None,
    folder: Path,
    facts: dict[str, Any],
    measured: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``trajectory.csv`` (if there is a record) and ``metrics.json`` into ``folder``;
    return the metrics.

    The metrics are :func:`formtrack.metrics.compute_metrics` of ``traj`` (when it holds two
    samples or more) with ``measured`` beside them, then ``facts`` for every run. Each file is
    written to a temporary name and renamed into place.
    """
    from formtrack.metrics import compute_metrics
    from formtrack.workflows.records import (
        METRICS_FILE,
        TRAJECTORY_FILE,
        write_json,
        write_trajectory_csv,
    )

    metrics: dict[str, Any] = {}
    if traj is not None and traj.t.shape[0] > 1:
        metrics = compute_metrics(traj).to_dict() | (measured or {})
    if traj is not None:
        write_trajectory_csv(traj, folder / TRAJECTORY_FILE)  # atomic
    metrics |= facts
    write_json(metrics, folder / METRICS_FILE)  # atomic
    return metrics


def write_events(events: list[dict[str, Any]], path: Path) -> None:
    """``events.jsonl``: one JSON object a line (written whole, atomically)."""
    from formtrack.files import atomic_write_text

    atomic_write_text(path, "".join(json.dumps(e, default=str) + "\n" for e in events))


def write_live_run(result: Any) -> dict[str, Any]:
    """Write a live run's ``trajectory.csv`` and ``metrics.json`` (the simulator's format plus
    ``timing`` and ``stop_reason``) into its folder; return the metrics.

    Each file is written to a temporary name and renamed into place (a full disk leaves no
    partial file; :class:`~formtrack.errors.OutputError` names it).

    Parameters
    ----------
    result : a :class:`formtrack.runtime.loop.LiveResult`
    """
    traj = result.trajectory
    facts = {
        **result.metadata,
        "law": None if traj is None else traj.metadata.get("law"),
        "engine": "live",
        "stop_reason": result.stop_reason,
        "timing": result.timing,
    }
    measured = {"dropped_frames": result.timing["dropped_frames"]}
    return write_record(traj, result.folder, facts, measured)
