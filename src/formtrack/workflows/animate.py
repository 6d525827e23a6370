"""``formtrack animate``: a run folder (simulated, sampled, live or recovered) as a GIF or MP4."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from formtrack.errors import FormtrackError, OutputError
from formtrack.files import check_writable, os_error_line
from formtrack.plotting.animation import animate
from formtrack.scenario import load_scenario
from formtrack.workflows.records import SCENARIO_FILE, TRAJECTORY_FILE, read_trajectory_csv


def animate_run(
    folder: Path,
    out: Path | None = None,
    *,
    fps: float = 20.0,
    speed: float = 4.0,
    trail: float = 8.0,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Animate the run in ``folder`` (a ``formtrack run`` or live-run folder).

    The output (default ``folder/animation.gif``) is checked before any work (an existing
    folder, a read-only place, a parent that is a file are one-line errors) and written under
    a temporary name renamed into place, so a failure leaves no partial file.
    """
    target = out or folder / "animation.gif"
    check_writable(target, what="--out" if out is not None else "output", kind="file")
    if not (folder / TRAJECTORY_FILE).is_file():
        raise FormtrackError(f"{folder}: not a run folder (no {TRAJECTORY_FILE})")
    traj = read_trajectory_csv(folder / TRAJECTORY_FILE)
    parents = None
    if (folder / SCENARIO_FILE).is_file():
        scenario = load_scenario(folder / SCENARIO_FILE)
        parents = scenario.build_formation().parents
        meta = {"scenario": scenario.name, "law": scenario.build_law().label}
        traj = replace(traj, metadata={**traj.metadata, **meta})
    try:
        return animate(
            traj, target, parents=parents, fps=fps, speed=speed, trail=trail, progress=progress
        )
    except OutputError:
        raise
    except OSError as exc:  # a full disk or a vanished folder while the frames are written
        raise OutputError(os_error_line(target, exc)) from None
