"""A live run's folder: ``trajectory.csv`` and ``metrics.json`` from its result."""

from __future__ import annotations

from typing import Any


def write_live_run(result: Any) -> dict[str, Any]:
    """Write a live run's ``trajectory.csv`` and ``metrics.json`` (the simulator's format plus
    ``timing`` and ``stop_reason``) into its folder; return the metrics.

    Each file is written to a temporary name and renamed into place (a full disk leaves no
    partial file; :class:`~formtrack.errors.OutputError` names it).

    Parameters
    ----------
    result : a :class:`formtrack.runtime.loop.LiveResult`
    """
    from formtrack.metrics import compute_metrics
    from formtrack.workflows.records import (
        METRICS_FILE,
        TRAJECTORY_FILE,
        write_json,
        write_trajectory_csv,
    )

    traj = result.trajectory
    metrics: dict[str, Any] = {}
    if traj is not None and traj.t.shape[0] > 1:
        metrics = compute_metrics(traj).to_dict()
        metrics["dropped_frames"] = result.timing["dropped_frames"]
    if traj is not None:
        write_trajectory_csv(traj, result.folder / TRAJECTORY_FILE)  # atomic
    metrics |= {
        **result.metadata,
        "law": None if traj is None else traj.metadata.get("law"),
        "engine": "live",
        "stop_reason": result.stop_reason,
        "timing": result.timing,
    }
    write_json(metrics, result.folder / METRICS_FILE)  # atomic
    return metrics
