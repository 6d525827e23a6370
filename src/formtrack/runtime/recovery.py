"""Rebuilding a live run's record from its crash-safe log, when the run could not finish it.

A run that is killed (SIGKILL, a power cut, a crash) leaves its log files
(:mod:`formtrack.runtime.runlog`), flushed at least every ``live.log_flush`` seconds, but
no ``trajectory.csv`` or ``metrics.json``. :func:`recover_run` rebuilds the
:class:`~formtrack.runtime.loop.LiveResult` from them, and ``formtrack recover DIR`` writes
the two files as the run would have:

* the log ends where the first of ``poses.csv``, ``commands.csv`` and ``frames.csv`` ends (the
  files are flushed independently, so each may have lost a different last fraction of a
  second; a line cut by the kill is dropped);
* a bad line anywhere (not numbers, the wrong number of fields, a time that does not
  increase; in ``events.jsonl``, a line that is not a JSON object) is skipped and counted in
  ``recovered_skipped_lines``, and the rest is kept: a frame without its ``poses.csv`` line is
  left out of the replay, one without its ``commands.csv`` line takes the replayed command,
  one without its ``frames.csv`` line has no timing;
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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from formtrack._types import FloatArray
from formtrack.controller import carry_state
from formtrack.errors import FormtrackError, ScenarioError
from formtrack.files import os_error_line
from formtrack.paths.operator import Recorded
from formtrack.runtime.controller import ControllerConfig, initial_state, step
from formtrack.runtime.lines import Table, read_table
from formtrack.runtime.loop import LiveResult
from formtrack.runtime.record import Record, record_trajectory
from formtrack.runtime.rig import controller_config
from formtrack.runtime.runlog import REFERENCE_FILE
from formtrack.runtime.timing import record_timing
from formtrack.scenario import Scenario, load_scenario
from formtrack.scenario.changes import apply_change

#: Columns of ``frames.csv`` (:data:`formtrack.runtime.runlog.FRAME_COLUMNS`) used here.
_T, _LATENCY, _MISS, _DROPPED = 1, 8, 9, 10
_STAGES = slice(4, 8)
_FRAME_COLUMNS = 11


def _read(path: Path) -> str:
    """The text of a log file (one-line errors; undecodable bytes become bad lines)."""
    if not path.is_file():
        raise FormtrackError(f"{path}: missing; not the folder of a live run")
    try:
        return path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise FormtrackError(os_error_line(path, exc)) from None


def _table(path: Path, columns: int, time_column: int = 0) -> Table:
    """The good rows of a CSV log file (see :func:`formtrack.runtime.lines.read_table`)."""
    text = _read(path)
    header = text.split("\n", 1)[0]
    if header.count(",") != columns - 1:
        raise FormtrackError(
            f"{path}: the header has {header.count(',') + 1} columns, expected {columns}; "
            "not a log written by formtrack live for this scenario"
        )
    return read_table(text, columns, time_column)


def events_of(text: str) -> tuple[list[dict[str, Any]], int]:
    """The events of an ``events.jsonl`` text, and how many lines were not JSON objects
    (a last line without its newline, cut by the kill, is not counted)."""
    lines = text.split("\n")
    last = lines.pop()  # "" after the final newline, else the cut line
    events: list[dict[str, Any]] = []
    bad = 0
    for line in lines:
        try:
            event = json.loads(line)
        except ValueError:  # JSONDecodeError, and numbers too large to be read
            event = None
        if isinstance(event, dict):
            events.append(event)
        else:
            bad += 1
    if last:
        try:
            event = json.loads(last)
        except ValueError:
            event = None
        if isinstance(event, dict):
            events.append(event)
    return events, bad


@dataclass
class _Logs:
    """The run's logs, indexed by frame time (the six decimals every log writes)."""

    poses: FloatArray
    commands: dict[float, FloatArray]
    timing: dict[float, FloatArray]
    end: float
    dropped: int
    skipped: dict[str, int] = field(default_factory=dict)


def _logs(folder: Path, n: int) -> _Logs:
    tables = {
        "poses.csv": _table(folder / "poses.csv", 1 + 4 * n),
        "commands.csv": _table(folder / "commands.csv", 1 + 4 * n),
        "frames.csv": _table(folder / "frames.csv", _FRAME_COLUMNS, _T),
    }
    poses, sent, frames = (tables[k].rows for k in tables)
    ends = [float(r[-1, c]) for r, c in ((poses, 0), (sent, 0), (frames, _T)) if r.shape[0]]
    return _Logs(
        poses=poses,
        commands={float(row[0]): row[1:].reshape(n, 4)[:, :2] for row in sent},
        timing={float(row[_T]): row for row in frames},
        end=min(ends) if len(ends) == len(tables) else -np.inf,
        dropped=int(frames[-1, _DROPPED]) if frames.shape[0] else 0,
        skipped={k: t.skipped for k, t in tables.items() if t.skipped},
    )


def recover_run(folder: Path) -> LiveResult:
    """The result of the live run logged in ``folder``, rebuilt from its log files.

    Parameters
    ----------
    folder : the run folder (``scenario.yaml``, ``poses.csv``, ``commands.csv``,
        ``frames.csv``, ``events.jsonl``)

    Returns
    -------
    LiveResult
        ``metadata`` adds ``recovered`` (True), ``recovered_command_mismatch`` (m/s,
        rad/s) and ``recovered_skipped_lines`` (bad lines skipped, per file; empty if none).
    """
    if not (folder / "scenario.yaml").is_file():
        raise FormtrackError(f"{folder}: no scenario.yaml; not the folder of a live run")
    scenario = load_scenario(folder / "scenario.yaml")
    config = controller_config(scenario)
    reference = folder / REFERENCE_FILE
    if reference.is_file():  # a path made online: the m(t) each frame used
        ref = _table(reference, 5).rows
        if ref.shape[0]:
            config = replace(config, path=Recorded(ref[:, 0], ref[:, 1:3], ref[:, 3:5]))
    n = config.formation.n
    logs = _logs(folder, n)
    events_path = folder / "events.jsonl"
    events, bad_events = events_of(_read(events_path)) if events_path.is_file() else ([], 0)
    if bad_events:
        logs.skipped["events.jsonl"] = bad_events
    changes = [e for e in events if e.get("event") == "set" and isinstance(e.get("t"), float)]
    rec, mismatch = _replay(config, logs, _Changes(scenario, changes))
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
    meta |= {
        "recovered": True,
        "recovered_command_mismatch": mismatch,
        "recovered_skipped_lines": logs.skipped,
    }
    return LiveResult(
        folder,
        record_trajectory(rec.segments[-1][1], rec, meta),
        record_timing(rec, logs.dropped, reason),
        reason,
        None,
        meta,
    )


@dataclass
class _Changes:
    """The ``set`` events of a console run, put into force at their frames as the loop did."""

    original: Scenario
    events: list[dict[str, Any]]
    current: Scenario | None = None

    def due(self, t: float, config: ControllerConfig) -> ControllerConfig | None:
        """The controller after the changes logged at or before ``t``, or None."""
        changed = None
        # Frame times are logged with 6 decimals, events' with every digit: the event of a
        # frame is due at that frame's logged time within half the last decimal.
        while self.events and float(self.events[0]["t"]) <= t + 5e-7:
            e = self.events.pop(0)
            try:
                self.current = apply_change(
                    self.current or self.original, self.original, str(e["path"]), e["value"]
                )
            except (ScenarioError, KeyError):
                continue  # not a change the console could have made: the loop did not either
            changed = replace(controller_config(self.current), path=config.path)
        return changed


def _replay(config: ControllerConfig, logs: _Logs, changes: _Changes) -> tuple[Record, float]:
    """Replay the logged poses through the run's controller, as the loop did; return the
    record and the largest difference between the logged and the replayed commands."""
    n = config.formation.n
    rec = Record(segments=[(0, config)])
    first = np.full((n, 3), np.nan)
    state = None
    mismatch = 0.0
    for row in logs.poses:
        t = float(row[0])
        if t > logs.end:
            break  # a log ends here
        table = row[1:].reshape(n, 4)
        if state is None and t not in logs.commands:  # still waiting for every robot
            seen = table[:, 3] > 0.5
            first[seen] = table[seen, :3]
            continue
        poses = np.where(table[:, 3:4] > 0.5, table[:, :3], np.nan)
        seen = ~np.isnan(poses[:, 0])
        if state is None:
            first[seen] = poses[seen]
            state = initial_state(config, t, first)
        new = changes.due(t, config)
        if new is not None:
            state, config = carry_state(config, new, state), new
            rec.segments.append((rec.frames, config))
        state, out = step(config, state, t, poses)
        command = logs.commands.get(t)
        if command is None:  # its commands.csv line was bad: what the controller computes
            command = out.command
        mismatch = max(mismatch, float(np.abs(command - out.command).max()))
        rec.t.append(t)
        rec.poses.append(state.measured.copy())
        rec.seen.append(seen)
        rec.command.append(command)
        rec.phi.append(out.phi)
        rec.phi_m.append(out.phi_m)
        rec.saturated += int(out.saturated.any())
        rec.frames += 1
        f = logs.timing.get(t)
        if f is not None:  # its frames.csv line was bad: no timing for this frame
            rec.latency.append(float(f[_LATENCY]) / 1e3)
            rec.stages.append(f[_STAGES] / 1e3)
            rec.misses += int(f[_MISS])
    return rec, mismatch
