"""The live loop's timing: per-stage deadlines, and the run's latency statistics.

The loop measures, for every controlled frame, the capture, tracking, control and sending
times and the latency from the frame's arrival to the last command written
(:class:`~formtrack.runtime.record.Record` keeps them); :func:`record_timing` turns them into
the ``timing`` section of ``metrics.json``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from formtrack._types import FloatArray
from formtrack.runtime.record import Record
from formtrack.scenario.live import DeadlinesSpec

#: The stages timed in every frame, in the order of ``Record.stages`` columns.
STAGES = ("capture", "track", "control", "send")


@dataclass(frozen=True)
class Deadlines:
    """Per-frame budgets in seconds: tracking, control (estimate, law, safety), sending, total.

    A scenario's ``live.deadlines`` states them in milliseconds; :meth:`from_spec` is the one
    conversion.
    """

    track: float
    control: float
    send: float
    total: float

    @classmethod
    def from_spec(cls, spec: DeadlinesSpec | None = None) -> Deadlines:
        """The budgets of ``live.deadlines`` (ms; default: its defaults) in seconds."""
        d = DeadlinesSpec() if spec is None else spec
        return cls(d.track_ms / 1e3, d.control_ms / 1e3, d.send_ms / 1e3, d.total_ms / 1e3)

    def missed(self, track_s: float, control_s: float, send_s: float, latency_s: float) -> bool:
        """True when a stage (or the whole frame) took longer than its budget (all in s)."""
        return (
            track_s > self.track
            or control_s > self.control
            or send_s > self.send
            or latency_s > self.total
        )


def record_timing(rec: Record, dropped: int, reason: str) -> dict[str, Any]:
    """The run's ``timing``: frames, latency and stage percentiles (ms; None without a
    frame), deadline misses, ``dropped`` frames (never read) and the stop ``reason``."""
    lat = np.array(rec.latency) * 1e3
    stages = np.stack(rec.stages) * 1e3 if rec.stages else np.zeros((0, len(STAGES)))

    def q(x: FloatArray, p: float) -> float | None:
        return float(np.quantile(x, p)) if x.size else None

    timing: dict[str, Any] = {
        "frames": rec.frames,
        "latency_ms_p50": q(lat, 0.5),
        "latency_ms_p99": q(lat, 0.99),
        "latency_ms_max": float(lat.max()) if lat.size else None,
        "deadline_misses": rec.misses,
        "dropped_frames": dropped,
        "stop_reason": reason,
    }
    for j, name in enumerate(STAGES):
        timing[f"{name}_ms_p50"] = q(stages[:, j], 0.5)
        timing[f"{name}_ms_p99"] = q(stages[:, j], 0.99)
    return timing
