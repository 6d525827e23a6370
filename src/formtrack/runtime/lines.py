"""Crash-safe line files: written line by line and flushed at least every interval, and read
back keeping every good line.

A run that is killed loses at most the lines of the last interval (the operating system keeps
what was flushed even when the process dies). :class:`LineWriter` is thread-safe, so the loop,
the watchdog and the emulated robots can share one file; a write that fails (a full disk, a
removed drive) raises :class:`~formtrack.errors.OutputError` once, naming the file, and the
writer then drops every later line instead of failing again in every thread.

:func:`read_table` reads such a file back: the header, then every line that is a complete row
of numbers with a later time than the row before; everything else (a line cut by a kill, a
corrupted line) is skipped and counted, never the end of the reading.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from formtrack._types import FloatArray
from formtrack.errors import OutputError
from formtrack.files import os_error_line


class LineWriter:
    """Append lines to ``path``; flush when ``interval`` seconds passed since the last flush.

    Parameters
    ----------
    path : the file (created or truncated)
    header : first line, e.g. CSV column names (None for none)
    interval : longest time unflushed lines may wait (s); 0 flushes every line

    Raises
    ------
    OutputError
        The file cannot be created or written (here, or from :meth:`write` and the flushes).
    """

    def __init__(self, path: Path, header: str | None = None, interval: float = 0.2) -> None:
        self.path = path
        self.error: OutputError | None = None
        self._fh: TextIO | None = None
        self._interval = float(interval)
        self._last = time.monotonic()
        self._lock = threading.Lock()
        try:
            self._fh = open(path, "w", encoding="utf-8", newline="\n")  # noqa: SIM115
            if header is not None:
                self._fh.write(header + "\n")
                self._fh.flush()
        except OSError as exc:
            self._fail(exc)

    def write(self, line: str) -> None:
        """Append one line (without its newline); flush if the interval has passed."""
        with self._lock:
            if self._fh is None:
                return
            try:
                self._fh.write(line + "\n")
                self._flush_if_due()
            except OSError as exc:
                self._fail(exc)

    def flush_if_due(self) -> None:
        """Flush if the interval has passed (call now and then when nothing is written)."""
        with self._lock:
            if self._fh is not None:
                try:
                    self._flush_if_due()
                except OSError as exc:
                    self._fail(exc)

    def flush(self) -> None:
        """Flush now."""
        with self._lock:
            if self._fh is not None:
                try:
                    self._fh.flush()
                except OSError as exc:
                    self._fail(exc)
                self._last = time.monotonic()

    def close(self) -> None:
        """Flush and close (idempotent; never raises: a failure is kept in :attr:`error`)."""
        with self._lock:
            fh, self._fh = self._fh, None
            if fh is None:
                return
            try:
                fh.close()
            except OSError as exc:
                if self.error is None:
                    self.error = OutputError(f"live log {os_error_line(self.path, exc)}")

    def _flush_if_due(self) -> None:
        now = time.monotonic()
        if now - self._last >= self._interval and self._fh is not None:
            self._fh.flush()
            self._last = now

    def _fail(self, exc: OSError) -> None:
        """Keep the first failure, drop the file (its buffered lines cannot be written) and
        raise it as one line."""
        fh, self._fh = self._fh, None
        if fh is not None:
            with contextlib.suppress(OSError):
                fh.close()
        if self.error is None:
            self.error = OutputError(f"live log {os_error_line(self.path, exc)}")
        raise self.error


@dataclass(frozen=True, eq=False)
class Table:
    """The good rows of a line file read back (:func:`read_table`).

    Parameters
    ----------
    rows : (rows, columns) the complete, well-formed rows, in file order
    skipped : lines that were not (not numbers, wrong column count, time not increasing)
    cut : True when the last line had no newline (written when the run died; not counted
        in ``skipped``)
    first_bad : line number (1-based, the header is line 1) of the first skipped line, or 0
    """

    rows: FloatArray
    skipped: int = 0
    cut: bool = False
    first_bad: int = 0


def parse_row(line: str, columns: int) -> list[float] | None:
    """The numbers of a CSV ``line`` with exactly ``columns`` fields, or None if it is not
    one (``nan`` is a number here: the logs write unseen robots so; ``inf`` is not)."""
    fields = line.split(",")
    if len(fields) != columns:
        return None
    try:
        values = [float(v) for v in fields]
    except ValueError:
        return None
    if any(math.isinf(v) for v in values):
        return None
    return values


def read_table(text: str, columns: int, time_column: int = 0) -> Table:
    """The rows of a crash-safe CSV log (header line first): every good line, in order.

    A line is good when it has ``columns`` numbers and its time (column ``time_column``) is
    later than the last good line's; every other line is skipped and counted, and reading
    goes on after it. The last line is dropped (not counted) if the file does not end with a
    newline: the run was writing it when it died.

    Parameters
    ----------
    text : the file's content
    columns : the number of fields of a row
    time_column : the column that must increase from row to row
    """
    lines = text.split("\n")
    cut = not text.endswith("\n") and lines[-1] != ""
    body = lines[1:-1]  # the header, and the part after the last newline (empty or cut)
    rows: list[list[float]] = []
    skipped = first_bad = 0
    last = -math.inf
    for number, line in enumerate(body, start=2):
        values = parse_row(line, columns)
        if values is None or not values[time_column] > last:
            skipped += 1
            first_bad = first_bad or number
            continue
        last = values[time_column]
        rows.append(values)
    table = np.array(rows, dtype=np.float64).reshape(len(rows), columns)
    return Table(table, skipped, cut, first_bad)
