"""``formtrack animate``: a run folder (simulated, sampled, live or recovered) as a GIF or MP4."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from formtrack.errors import FormtrackError, OutputError
from formtrack.files import os_error_line
from formtrack.plotting.animation import animate, check_output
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

    Raises
    ------
    FormtrackError
        Not a run folder, a ``trajectory.csv`` with no rows or bad times, a ``scenario.yaml``
        of another fleet size, no finite position, more than
        :data:`~formtrack.plotting.animation.MAX_FRAMES` frames, or an ``out`` that is a folder
        or cannot be written (each one line).
    """
    target = out or folder / "animation.gif"
    check_output(target)
    if not (folder / TRAJECTORY_FILE).is_file():
        raise FormtrackError(f"{folder}: not a run folder (no {TRAJECTORY_FILE})")
    traj = read_trajectory_csv(folder / TRAJECTORY_FILE)
    parents = None
    if (folder / SCENARIO_FILE).is_file():
        scenario = load_scenario(folder / SCENARIO_FILE)
        if scenario.n_robots != traj.n_robots:
            raise FormtrackError(
                f"{folder}: {SCENARIO_FILE} has {scenario.n_robots} robots but "
                f"{TRAJECTORY_FILE} has {traj.n_robots}; animate a folder of one run"
            )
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
