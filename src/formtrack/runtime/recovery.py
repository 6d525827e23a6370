"""Rebuilding a live run's record from its crash-safe log, when the run could not finish it.

A run that is killed (SIGKILL, a power cut, a crash) leaves its log files
(:mod:`formtrack.runtime.runlog`), flushed at least every ``live.log_flush`` seconds, but
no ``trajectory.csv`` or ``metrics.json``. :func:`recover_run` rebuilds the
:class:`~formtrack.runtime.loop.LiveResult` from them, and ``formtrack recover DIR`` writes
the two files as the run would have:

* the frames kept are those every log has a complete line for (the files are flushed
  independently, so each may have lost a different last fraction of a second; a line cut by
  the kill is dropped);
* the measured poses (``poses.csv``) are replayed through the run's own controller
  (:mod:`formtrack.runtime.controller`, from ``scenario.yaml``), from the frame where every
  robot had been seen, as the loop did: that restores the held poses of unseen robots and
  the filters' estimates, which the log does not keep. The commands are the ones logged
  (what was sent); ``recovered_command_mismatch`` in the metadata is the largest difference
  between them and the replayed ones: zero, or a 1 mm/s step of one wheel where the log's
  six decimals tipped a wheel speed to the next mm/s (a larger value means the log and
  ``scenario.yaml`` do not belong together);
* timing comes from ``frames.csv``; the stop reason from ``events.jsonl``, or says that the
  run ended without one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from formtrack._types import FloatArray
from formtrack.errors import FormtrackError
from formtrack.runtime.controller import initial_state, step
from formtrack.runtime.loop import LiveResult, Record, record_timing, record_trajectory
from formtrack.runtime.rig import controller_config
from formtrack.scenario import load_scenario

#: Columns of ``frames.csv`` (:data:`formtrack.runtime.runlog.FRAME_COLUMNS`) used here.
_LATENCY, _MISS, _DROPPED = 8, 9, 10
_STAGES = slice(4, 8)


def _table(path: Path, columns: int) -> FloatArray:
    """The complete data lines of a CSV log file as a ``(rows, columns)`` array."""
    if not path.is_file():
        raise FormtrackError(f"{path}: missing; not the folder of a live run")
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")[1:]
    if not text.endswith("\n"):
        lines = lines[:-1]  # the line the run was writing when it died
    rows = [line for line in lines if line and line.count(",") == columns - 1]
    if not rows:
        return np.zeros((0, columns))
    try:
        return np.loadtxt(rows, delimiter=",", ndmin=2)
    except ValueError:
        raise FormtrackError(f"{path}: not a log written by formtrack live") from None


def _events(path: Path) -> list[dict[str, Any]]:
    events = []
    if path.is_file():
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                events.append(json.loads(line))
            except json.JSONDecodeError:
                break  # cut by the kill
    return events


def recover_run(folder: Path) -> LiveResult:
    """The result of the live run logged in ``folder``, rebuilt from its log files.

    Parameters
    ----------
    folder : the run folder (``scenario.yaml``, ``poses.csv``, ``commands.csv``,
        ``frames.csv``, ``events.jsonl``)

    Returns
    -------
    LiveResult
        ``metadata`` adds ``recovered`` (True) and ``recovered_command_mismatch`` (m/s,
        rad/s).
    """
    if not (folder / "scenario.yaml").is_file():
        raise FormtrackError(f"{folder}: no scenario.yaml; not the folder of a live run")
    config = controller_config(load_scenario(folder / "scenario.yaml"))
    n = config.formation.n
    logged = _table(folder / "poses.csv", 1 + 4 * n)
    sent = _table(folder / "commands.csv", 1 + 4 * n)
    frames = _table(folder / "frames.csv", 11)
    events = _events(folder / "events.jsonl")
    # Frames are matched by their time, written with the same six decimals everywhere.
    commands = {float(row[0]): row[1:].reshape(n, 4)[:, :2] for row in sent}
    timing = {float(row[1]): row for row in frames}
    rec = Record()
    first = np.full((n, 3), np.nan)
    state = None
    mismatch = 0.0
    for row in logged:
        t = float(row[0])
        if t not in commands or t not in timing:
            if state is None:  # still waiting for every robot to be seen once
                table = row[1:].reshape(n, 4)
                seen = table[:, 3] > 0.5
                first[seen] = table[seen, :3]
                continue
            break  # a log ends here
        table = row[1:].reshape(n, 4)
        poses = np.where(table[:, 3:4] > 0.5, table[:, :3], np.nan)
        seen = ~np.isnan(poses[:, 0])
        if state is None:
            first[seen] = poses[seen]
            state = initial_state(config, t, first)
        state, out = step(config, state, t, poses)
        command = commands[t]
        mismatch = max(mismatch, float(np.abs(command - out.command).max()))
        f = timing[t]
        rec.t.append(t)
        rec.poses.append(state.measured.copy())
        rec.seen.append(seen)
        rec.command.append(command)
        rec.phi.append(out.phi)
        rec.phi_m.append(out.phi_m)
        rec.latency.append(float(f[_LATENCY]) / 1e3)
        rec.stages.append(f[_STAGES] / 1e3)
        rec.saturated += int(out.saturated.any())
        rec.misses += int(f[_MISS])
        rec.frames += 1
    if not rec.t:
        raise FormtrackError(f"{folder}: the log holds no controlled frame; nothing to recover")
    start = next((e for e in events if e.get("event") == "start"), {})
    stop = next((e for e in reversed(events) if e.get("event") == "stop"), None)
    reason = (
        str(stop.get("reason"))
        if stop is not None
        else f"killed: the log ends at t = {rec.t[-1]:.3f} s (rebuilt by formtrack recover)"
    )
    skip = {"event", "t", "wall_time", "n_robots", "law", "duration"}
    meta: dict[str, Any] = {k: v for k, v in start.items() if k not in skip}
    meta |= {"recovered": True, "recovered_command_mismatch": mismatch}
    dropped = int(frames[-1, _DROPPED]) if frames.shape[0] else 0
    return LiveResult(
        folder,
        record_trajectory(config, rec, meta),
        record_timing(rec, dropped, reason),
        reason,
        None,
        meta,
    )
