"""The log of a live run, written as it goes: a killed run loses at most the last interval.

Files in the run folder (CSV with a header line; times in seconds since the first frame;
robots numbered from 1 as in ``trajectory.csv``):

* ``frames.csv``: ``k, t, index, seen, capture_ms, track_ms, control_ms, send_ms,
  latency_ms, miss, dropped`` (latency: frame available to commands written);
* ``poses.csv``: ``t, x{i}, y{i}, theta{i}, seen{i}`` (what the camera measured; the same
  format as ``formtrack track``);
* ``commands.csv``: ``t, v{i}, w{i}, right{i}, left{i}`` (m/s, rad/s, wheel rim m/s);
* ``detections.csv``: ``t, u, v, x, y, diameter`` (every mark measured: pixels, m);
* ``events.jsonl``: one JSON object a line (start, stop, warnings), flushed at once;
* ``truth.csv`` (emulated runs): the emulated robots' true ``x{i}, y{i}, theta{i}``;
* ``reference.csv`` (a path made online, by an operator): ``t, mx, my, dmx, dmy``, the
  m(t) and dm/dt each frame used (m, m/s), for :mod:`formtrack.runtime.recovery`.

A file that cannot be written (a full disk) raises :class:`~formtrack.errors.OutputError`
from the frame's write, in the loop, which then stops every robot; events never raise (the
watchdog's thread and the stop path write them), and :attr:`RunLog.error` keeps the first
failure of any file.
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from formtrack._types import FloatArray
from formtrack.errors import OutputError
from formtrack.files import os_error_line
from formtrack.runtime.lines import LineWriter
from formtrack.scenario.live import LiveSpec

#: Seconds between flushes of the crash-safe logs (``live.log_flush``' default).
FLUSH_INTERVAL = LiveSpec.model_fields["log_flush"].default

FRAME_COLUMNS = "k,t,index,seen,capture_ms,track_ms,control_ms,send_ms,latency_ms,miss,dropped"


REFERENCE_COLUMNS = "t,mx,my,dmx,dmy"
REFERENCE_FILE = "reference.csv"


def pose_columns(n: int) -> str:
    """Header of ``poses.csv`` for ``n`` robots."""
    return "t," + ",".join(f"x{i},y{i},theta{i},seen{i}" for i in range(1, n + 1))


def _row(values: FloatArray) -> str:
    return ",".join(f"{v:.6f}" if v == v else "nan" for v in values.tolist())


class RunLog:
    """The live run's log files in ``folder`` (see the module docstring).

    Parameters
    ----------
    folder : the run folder (created)
    n : number of robots
    flush_interval : longest time a line stays unflushed (s)
    truth : also write ``truth.csv``
    reference : also write ``reference.csv``
    """

    def __init__(
        self,
        folder: Path,
        n: int,
        flush_interval: float = FLUSH_INTERVAL,
        truth: bool = False,
        reference: bool = False,
    ):
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"live log {os_error_line(folder, exc)}") from None
        self.folder, self.n = folder, n
        iv = flush_interval
        robots = range(1, n + 1)
        self.frames = LineWriter(folder / "frames.csv", FRAME_COLUMNS, iv)
        self.poses = LineWriter(folder / "poses.csv", pose_columns(n), iv)
        self.commands = LineWriter(
            folder / "commands.csv",
            "t," + ",".join(f"v{i},w{i},right{i},left{i}" for i in robots),
            iv,
        )
        self.detections = LineWriter(folder / "detections.csv", "t,u,v,x,y,diameter", iv)
        self.events = LineWriter(folder / "events.jsonl", None, 0.0)
        self.truth = (
            LineWriter(
                folder / "truth.csv", "t," + ",".join(f"x{i},y{i},theta{i}" for i in robots), iv
            )
            if truth
            else None
        )
        self.reference = (
            LineWriter(folder / REFERENCE_FILE, REFERENCE_COLUMNS, iv) if reference else None
        )

    def event(self, kind: str, t: float | None = None, **data: Any) -> None:
        """Append an event (flushed at once; never raises, see :attr:`error`)."""
        record = {"event": kind, "t": t, "wall_time": time.time(), **data}
        with contextlib.suppress(OutputError):  # kept in self.events.error
            self.events.write(json.dumps(record, default=str))

    @property
    def error(self) -> OutputError | None:
        """The first write failure of any of the files, or None."""
        return next((w.error for w in self._writers() if w.error is not None), None)

    def frame(
        self,
        k: int,
        t: float,
        index: int,
        poses: FloatArray,
        timing: FloatArray,
        miss: bool,
        dropped: int,
        detections: FloatArray,
    ) -> None:
        """One frame's timing, poses and detections.

        Parameters
        ----------
        timing : (5,) capture, track, control, send, latency (s)
        """
        seen = ~np.isnan(poses[:, 0])
        ms = _row(np.asarray(timing) * 1e3)
        self.frames.write(f"{k},{t:.6f},{index},{int(seen.sum())},{ms},{int(miss)},{dropped}")
        table = np.column_stack([poses, seen.astype(float)]).ravel()
        self.poses.write(f"{t:.6f}," + _row(table))
        for det in detections:
            self.detections.write(f"{t:.6f}," + _row(det))

    def commands_sent(self, t: float, command: FloatArray, wheels: FloatArray) -> None:
        """The commands of the frame at ``t``: ``[v, w]`` and wheel rim speeds (n, 2) each."""
        self.commands.write(f"{t:.6f}," + _row(np.concatenate([command, wheels], 1).ravel()))

    def true_poses(self, t: float, poses: FloatArray) -> None:
        """The emulated robots' true poses at ``t``."""
        if self.truth is not None:
            self.truth.write(f"{t:.6f}," + _row(poses.ravel()))

    def reference_used(self, t: float, m: FloatArray, dm: FloatArray) -> None:
        """The path ``m (2,)`` and ``dm (2,)`` the frame at ``t`` used (written with 9
        decimals: nanometres, and nm/s)."""
        if self.reference is not None:
            values = np.concatenate([np.ravel(m), np.ravel(dm)]).tolist()
            self.reference.write(f"{t:.9f}," + ",".join(f"{v:.9f}" for v in values))

    def flush_if_due(self) -> None:
        """Flush every file whose interval has passed."""
        for w in self._writers():
            w.flush_if_due()

    def close(self) -> None:
        """Flush and close every file."""
        for w in self._writers():
            w.close()

    def _writers(self) -> list[LineWriter]:
        ws = [self.frames, self.poses, self.commands, self.detections, self.events]
        extra = [w for w in (self.truth, self.reference) if w is not None]
        return ws + extra
