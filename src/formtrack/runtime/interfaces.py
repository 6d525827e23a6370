"""The small interfaces behind which hardware sits, and the records they exchange.

* :class:`PoseSource`: ``read() -> (t, poses)``; poses ``(n, 3)`` as ``[x, y, theta]`` in
  metres and radians, a row of NaN for a robot that was not seen (never an invented pose).
* :class:`FrameSource`: a camera; ``read() -> Frame``.
* :class:`RobotLink`: ``send(wheels)`` with wheel rim speeds ``(n, 2)`` as
  ``[right, left]`` in m/s, ``stop()`` (zero wheel speeds to every robot), ``close()``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray

UInt8Array = npt.NDArray[np.uint8]


@dataclass(frozen=True, eq=False)
class Frame:
    """One camera image.

    Parameters
    ----------
    t : capture time (s) on the run's clock (the source's timestamp, or index / fps)
    image : (h, w) uint8 grey image
    index : frame number as counted by the source (gaps are dropped frames)
    available : clock time (s) at which the frame reached the program
    """

    t: float
    image: UInt8Array
    index: int
    available: float


@dataclass
class SourceInfo:
    """What a pose source learnt about its last frame (for timing and logs).

    One record per source, updated in place frame after frame (nothing is allocated for it
    in the loop).

    Parameters
    ----------
    available : clock time (s) at which the last frame reached the program
    capture_s : time spent in the camera's read, waiting included (s)
    track_s : time spent finding the poses in the frame (s)
    index : the frame's number
    dropped : frames lost so far (counted from gaps in the frame numbers)
    detections : (k, 5) marks found: ``[u, v, x, y, diameter]`` (pixels, metres)
    ready_ns : ``time.perf_counter_ns()`` when the frame became available: where the
        loop's frame-to-command latency starts
    """

    available: float = 0.0
    capture_s: float = 0.0
    track_s: float = 0.0
    index: int = 0
    dropped: int = 0
    detections: FloatArray = field(default_factory=lambda: np.zeros((0, 5)))
    ready_ns: int = 0


class FrameSource(Protocol):
    """A camera: frames paced by the camera itself (or by clock deadlines for a fake)."""

    fps: float

    def read(self) -> Frame:
        """The next frame; raises :class:`~formtrack.errors.FormtrackError` when none comes."""
        ...

    def close(self) -> None:
        """Release the device."""
        ...


class PoseSource(Protocol):
    """Where the loop gets robot poses."""

    n_robots: int
    info: SourceInfo

    def read(self) -> tuple[float, FloatArray]:
        """``(t, poses)``: the capture time (s) and ``(n, 3)`` poses, NaN rows for unseen."""
        ...

    def close(self) -> None:
        """Release the camera."""
        ...


class RobotLink(Protocol):
    """How the loop drives the robots."""

    n_robots: int

    def send(self, wheels: FloatArray) -> None:
        """Command wheel rim speeds ``(n, 2)`` ``[right, left]`` (m/s)."""
        ...

    def stop(self) -> None:
        """Zero wheel speeds to every robot that can still be reached."""
        ...

    def close(self) -> None:
        """Stop and release the links."""
        ...
