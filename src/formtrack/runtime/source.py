"""Pose sources: a camera plus the tracker, or the true poses of a world (a perfect camera).

Both implement :class:`~formtrack.runtime.interfaces.PoseSource`: ``read() -> (t, poses)``
with NaN rows for robots not seen, and keep what they learnt of the frame in ``info``.
"""

from __future__ import annotations

import time

import numpy as np

from formtrack._types import FloatArray
from formtrack.runtime.camera.tracker import Tracker, TrackState
from formtrack.runtime.clock import Clock, FramePacer
from formtrack.runtime.emulation.world import World
from formtrack.runtime.interfaces import FrameSource, SourceInfo
from formtrack.sensing import Sensing, measure_poses


class CameraPoseSource:
    """Frames from a camera, poses from the mark tracker.

    Parameters
    ----------
    camera : the frame source
    tracker : the mark tracker for the run's robots
    initial : (n, 3) where the robots should be at the start (their identities)
    """

    def __init__(self, camera: FrameSource, tracker: Tracker, initial: FloatArray | None) -> None:
        self.camera, self.tracker = camera, tracker
        tracker.warm_up()
        self.n_robots = tracker.n
        self.state: TrackState = tracker.initial_state(initial)
        self.info = SourceInfo()
        self._last_index: int | None = None
        self.searches = 0

    def read(self) -> tuple[float, FloatArray]:
        """The next frame's time (s) and the poses found in it."""
        start = time.perf_counter_ns()
        frame = self.camera.read()
        got = time.perf_counter_ns()
        self.state, result = self.tracker.step(self.state, frame.image, frame.t)
        done = time.perf_counter_ns()
        gap = 0 if self._last_index is None else frame.index - self._last_index - 1
        self._last_index = frame.index
        self.searches += result.searched
        info = self.info
        info.available = frame.available
        info.capture_s = (got - start) * 1e-9
        info.track_s = (done - got) * 1e-9
        info.index = frame.index
        info.dropped += max(gap, 0)
        info.detections = result.detections
        info.ready_ns = got
        return frame.t, result.poses

    def close(self) -> None:
        """Close the camera."""
        self.camera.close()


class WorldPoseSource:
    """The true poses of a :class:`World` at frame deadlines, through the sampled engine's
    measurement model (:func:`formtrack.sensing.measure_poses`: quantisation, noise).

    With a :class:`~formtrack.runtime.clock.VirtualClock` the loop then sees exactly what the
    sampled-data engine's controller sees. (Latency and dropped frames are the real loop's own,
    so the model's ``latency_steps`` and ``drop_rate`` are not used.)

    Parameters
    ----------
    world : the robots
    clock : the run's clock
    fps : frame rate (Hz)
    offset : l (m)
    sensing : measurement model (default ideal)
    t0 : clock time of frame 0 (default: now)
    """

    def __init__(
        self,
        world: World,
        clock: Clock,
        fps: float,
        offset: float,
        sensing: Sensing | None = None,
        t0: float | None = None,
    ) -> None:
        self.world, self.clock, self.offset = world, clock, offset
        self.sensing = Sensing() if sensing is None else sensing
        self.n_robots = world.n_robots
        self.pacer = FramePacer(clock, fps, t0)
        self.info = SourceInfo()
        self._rng = np.random.default_rng(self.sensing.seed)

    def read(self) -> tuple[float, FloatArray]:
        """Wait for the next frame time; measure the poses then."""
        start = time.perf_counter_ns()
        k, t = self.pacer.wait()
        poses = measure_poses(self.world.poses_at(t), self.offset, self.sensing, self._rng)
        info = self.info
        info.available, info.index, info.dropped = self.clock.now(), k, self.pacer.dropped
        info.ready_ns = time.perf_counter_ns()
        info.capture_s = (info.ready_ns - start) * 1e-9
        return t, poses

    def close(self) -> None:
        """Nothing to release."""
